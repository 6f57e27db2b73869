"""Parametric quadruped: URDF -> a small kinematic/inertial description -> morph(xi).

A design is xi = [front thigh, front shank, hind thigh, hind shank], each a length scale in
[0.6, 1.4] applied symmetrically to the left and right legs (seed 000).

Scaling law of `morph` (documented in the README):
  * a segment of scale s is stretched by s along its own axis u (the unit vector from its joint to
    the next joint down the leg). Every point p of the link maps to A p with A = 1 + (s - 1) u u^T.
  * mass is proportional to length at constant cross-section: m' = s m.
  * the centre of mass moves with the stretch: c' = A c.
  * the central second-moment matrix S = tr(I)/2 * 1 - I transforms as S' = s A S A^T (mass factor
    s, geometry A), and the inertia is rebuilt from it: I' = tr(S') * 1 - S'. This is exact for any
    mass distribution under the stretch, so a rod's transverse inertia grows ~ s^3 and its axial
    inertia ~ s.
  * geometry moves with A; a capsule or box whose axis is u gets its length scaled by s; spheres
    (feet) only move.
PD gains follow the cubic eta(xi) = a xi^3 + b xi^2 + c xi + d of seed 000: the joint that swings
a segment takes that segment's eta (hip abduction and hip pitch: thigh, knee: shank).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from xml.etree import ElementTree
from typing import Literal

import numpy as np

XI_LOW = 0.6
XI_HIGH = 1.4
XI_NAMES = ("front_thigh", "front_shank", "hind_thigh", "hind_shank")
LEGS = ("FL", "FR", "HL", "HR")  # canonical leg order everywhere in the project


class RobotDescriptionError(ValueError):
    """A URDF or name map that cannot describe a 12-DoF quadruped."""


class DesignError(ValueError):
    """An xi outside the design space or of the wrong shape."""


@dataclasses.dataclass(frozen=True)
class LegNames:
    """Names of one leg's links and joints in the robot's own URDF."""

    hip_joint: str  # abduction, base -> hip link
    thigh_joint: str  # hip pitch, hip link -> thigh link
    knee_joint: str  # thigh link -> shank link
    hip: str
    thigh: str
    shank: str
    foot: str  # a link fixed to the shank at the foot contact point


@dataclasses.dataclass(frozen=True)
class NameMap:
    """Which URDF links/joints play which role; keys of `legs` are the canonical FL, FR, HL, HR."""

    base: str
    legs: dict[str, LegNames]

    @staticmethod
    def from_dict(data: dict) -> "NameMap":
        try:
            legs = {leg: LegNames(**data["legs"][leg]) for leg in LEGS}
            return NameMap(base=data["base"], legs=legs)
        except (KeyError, TypeError) as err:
            raise RobotDescriptionError(
                f"name map must have 'base' and 'legs' with {LEGS}, each with fields "
                f"{[f.name for f in dataclasses.fields(LegNames)]}: {err}"
            ) from None


@dataclasses.dataclass(frozen=True)
class Shape:
    kind: Literal["box", "capsule", "sphere"]
    pos: np.ndarray  # (3,) in the link frame
    rot: np.ndarray  # (3, 3) in the link frame
    size: tuple[float, ...]  # box: full extents (3); capsule: (radius, cylinder length); sphere: (radius,)


@dataclasses.dataclass(frozen=True)
class Link:
    name: str
    mass: float
    com: np.ndarray  # (3,) in the link frame
    inertia: np.ndarray  # (3, 3) about the CoM, link-frame axes
    shapes: tuple[Shape, ...]


@dataclasses.dataclass(frozen=True)
class Joint:
    name: str
    kind: Literal["revolute", "fixed"]
    parent: str
    child: str
    pos: np.ndarray  # (3,) child frame origin in the parent frame
    rot: np.ndarray  # (3, 3)
    axis: np.ndarray  # (3,) in the child frame
    lower: float
    upper: float
    effort: float
    velocity: float


@dataclasses.dataclass(frozen=True)
class Quadruped:
    """A 12-DoF quadruped description; `xi` records the design it was morphed to."""

    name: str
    names: NameMap
    links: dict[str, Link]
    joints: tuple[Joint, ...]  # parent before child
    xi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def joint(self, name: str) -> Joint:
        return next(j for j in self.joints if j.name == name)

    def actuated_joints(self) -> list[str]:
        """The 12 joints in canonical order: per leg FL, FR, HL, HR: hip, thigh, knee."""
        return [n for leg in LEGS for n in _leg_joint_names(self.names.legs[leg])]

    def segment_length(self, leg: str, segment: Literal["thigh", "shank"]) -> float:
        leg_names = self.names.legs[leg]
        if segment == "thigh":
            return float(np.linalg.norm(self.joint(leg_names.knee_joint).pos))
        return float(np.linalg.norm(_foot_joint(self, leg_names).pos))

    def total_mass(self) -> float:
        return float(sum(link.mass for link in self.links.values()))


def _leg_joint_names(leg: LegNames) -> tuple[str, str, str]:
    return (leg.hip_joint, leg.thigh_joint, leg.knee_joint)


def _foot_joint(robot: Quadruped, leg: LegNames) -> Joint:
    return next(j for j in robot.joints if j.child == leg.foot)


# ---------------------------------------------------------------------------------------------
# Loading
#
# As MuJoCo's URDF compiler reads a robot: a missing <origin> is the identity, and chains of links
# joined by fixed joints are fused into the first moving link above them (fusestatic). A missing
# <inertial> is mass 0 (MuJoCo's inertiafromgeom="false"; its default would weigh the collision
# shapes), and a moving link left without mass after the fusion is an error. Only the mapped feet
# stay links: the foot is the shank's end point, which morph moves.

ELONGATED = 2.5  # a mesh whose longest box extent is this many times the next becomes a capsule
_Z_TO_AXIS = (  # (3, 3) rotations taking a capsule's own z axis to the mesh's x, y, z axis
    np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
    np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    np.eye(3),
)


def load_urdf(path: str | Path, names: NameMap) -> Quadruped:
    """Parses a URDF with yourdfpy, fuses fixed-joint chains and checks it against the name map.

    The map's base is the root; links above it are ignored. Map entries naming a fused link are
    resolved to the link it was fused into, so the returned robot's `names` may differ from `names`.
    """
    path = Path(path)
    urdf = _read_urdf(path)
    links = {link.name: _link_from_urdf(link, path) for link in urdf.robot.links}
    joints = [_joint_from_urdf(j) for j in urdf.robot.joints]
    _check_mapped_joints_move(joints, names)
    feet = {names.legs[leg].foot for leg in LEGS}
    links, fused, owner = _fuse_fixed(links, _topological(joints, names.base), keep=feet)
    robot = Quadruped(urdf.robot.name, _resolve_names(names, owner), links, tuple(fused))
    check_name_map(robot)
    for name in [robot.names.base] + [j.child for j in fused if j.kind != "fixed"]:
        if links[name].mass <= 0:  # what fixed links fused into it counts
            raise RobotDescriptionError(
                f"{path}: link {name!r} moves but has no mass (no <inertial>): MuJoCo refuses a massless moving "
                "body, or with inertiafromgeom weighs its collision shapes at water density; give it an <inertial>")
    return robot


def _read_urdf(path: Path):
    """The yourdfpy URDF at `path`, meshes not loaded; RobotDescriptionError if unreadable."""
    import yourdfpy  # imported here: only loading needs it

    if not path.is_file():
        raise RobotDescriptionError(f"URDF not found: {path}")
    try:  # yourdfpy silently recovers from broken XML, so check it strictly first
        ElementTree.parse(path)
    except ElementTree.ParseError as err:
        raise RobotDescriptionError(f"malformed URDF {path}: {err}") from None
    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    except Exception as err:  # yourdfpy raises a zoo of lxml / attribute errors
        raise RobotDescriptionError(f"malformed URDF {path}: {err}") from None
    if urdf.robot is None or not urdf.robot.links:
        raise RobotDescriptionError(f"malformed URDF {path}: no links")
    return urdf


def _pose(origin) -> tuple[np.ndarray, np.ndarray]:
    """(pos (3,), rot (3, 3)) of a yourdfpy (4, 4) origin; a missing <origin> is the identity."""
    if origin is None:
        return np.zeros(3), np.eye(3)
    return origin[:3, 3].copy(), origin[:3, :3].copy()


def _link_from_urdf(link, path: Path) -> Link:
    """A Link with its inertial (mass 0 without <inertial>) and primitive collision shapes."""
    inertial = link.inertial
    if inertial is None:
        mass, com, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
    elif inertial.mass is None or inertial.inertia is None:
        raise RobotDescriptionError(f"{path}: link {link.name!r}: <inertial> needs <mass> and <inertia>")
    else:
        mass = float(inertial.mass)
        if inertial.origin is None:
            com, inertia = np.zeros(3), np.asarray(inertial.inertia, dtype=float).copy()
        else:
            rot = inertial.origin[:3, :3]
            com = inertial.origin[:3, 3].copy()
            inertia = rot @ np.asarray(inertial.inertia) @ rot.T
        if not mass >= 0:
            raise RobotDescriptionError(f"{path}: link {link.name!r} has mass {mass}")
    shapes = tuple(_shape_from_urdf(c, link.name, path) for c in link.collisions)
    return Link(link.name, mass, com, inertia, shapes)


def _joint_from_urdf(j) -> Joint:
    """A Joint; limits default to [-pi, pi], effort and velocity to 0; fixed joints' axes are unused."""
    if j.type not in ("revolute", "continuous", "fixed"):
        raise RobotDescriptionError(f"joint {j.name!r} has unsupported type {j.type!r}")
    kind = "fixed" if j.type == "fixed" else "revolute"
    limit = j.limit
    lower = float(limit.lower) if limit is not None and limit.lower is not None else -np.pi
    upper = float(limit.upper) if limit is not None and limit.upper is not None else np.pi
    effort = float(limit.effort) if limit is not None and limit.effort is not None else 0.0
    velocity = float(limit.velocity) if limit is not None and limit.velocity is not None else 0.0
    axis = np.array([1.0, 0.0, 0.0])  # URDF's default axis
    if kind == "revolute" and j.axis is not None:
        axis = np.asarray(j.axis, dtype=float)
        if not np.linalg.norm(axis) > 1e-12:
            raise RobotDescriptionError(f"joint {j.name!r} has a zero axis")
    pos, rot = _pose(j.origin)
    return Joint(j.name, kind, j.parent, j.child, pos, rot, axis / np.linalg.norm(axis), lower, upper, effort, velocity)


def _shape_from_urdf(collision, link_name: str, path: Path) -> Shape:
    g = collision.geometry
    pos, rot = _pose(collision.origin)
    if g.box is not None:
        return Shape("box", pos, rot, tuple(float(v) for v in g.box.size))
    if g.cylinder is not None:
        # Cylinders become capsules: cheaper and smoother contacts (MuJoCo's cylinder collisions
        # go through the general convex path).
        return Shape("capsule", pos, rot, (float(g.cylinder.radius), float(g.cylinder.length)))
    if g.sphere is not None:
        return Shape("sphere", pos, rot, (float(g.sphere.radius),))
    if g.mesh is not None:
        return _mesh_shape(g.mesh, pos, rot, link_name, path)
    raise RobotDescriptionError(f"{path}: link {link_name!r} has a collision without box, cylinder, sphere or mesh")


def _mesh_shape(mesh, pos: np.ndarray, rot: np.ndarray, link_name: str, path: Path) -> Shape:
    """The primitive fitted to a mesh's bounding box (scale applied), posed like the mesh."""
    file = _mesh_file(mesh.filename, path)
    if file is None:
        raise RobotDescriptionError(
            f"{path}: link {link_name!r}: mesh file {mesh.filename!r} not found (looked relative to {path.parent})"
        )
    try:
        lo, hi = _mesh_bounds(str(file), file.stat().st_mtime_ns)
    except ValueError as err:
        raise RobotDescriptionError(f"{path}: link {link_name!r}: cannot read mesh {file}: {err}") from None
    scale = np.broadcast_to(np.asarray(1.0 if mesh.scale is None else mesh.scale, dtype=float), (3,))
    lo, hi = np.minimum(lo * scale, hi * scale), np.maximum(lo * scale, hi * scale)  # a negative scale mirrors
    return _fit_primitive(lo, hi, pos, rot)


def _mesh_file(filename: str, urdf: Path) -> Path | None:
    """The file a mesh filename names, or None: package://PKG/REST is looked for as PKG/REST or
    REST in the URDF's folder and each folder above it (nearest first); file:// and plain names
    are taken relative to the URDF's folder (absolute names as they are)."""
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        folders = [urdf.parent, *urdf.parent.parents]
        candidates = [c for f in folders for c in (f / package / rest, f / rest)]
    else:
        candidates = [urdf.parent / filename.removeprefix("file://")]
    return next((c for c in candidates if c.is_file()), None)


@functools.lru_cache(maxsize=256)
def _mesh_bounds(file: str, mtime_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) corners of a mesh file's bounding box in its own frame; ValueError if
    unreadable or empty. Cached: a robot names each leg's mesh four times; mtime_ns keys edits."""
    import trimesh  # comes with yourdfpy; only mesh collisions need it

    try:
        mesh = trimesh.load(file, force="mesh")
    except Exception as err:  # trimesh raises many kinds for a file it cannot parse
        raise ValueError(str(err) or type(err).__name__) from None
    vertices = np.asarray(getattr(mesh, "vertices", ()), dtype=float).reshape(-1, 3)
    if not len(vertices) or not np.all(np.isfinite(vertices)):
        raise ValueError("no finite vertices")
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    lo.flags.writeable = hi.flags.writeable = False  # shared by every caller through the cache
    return lo, hi


def _fit_primitive(lo: np.ndarray, hi: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> Shape:
    """A box filling the (3,) lo..hi box of a mesh posed at (pos, rot); a capsule along its longest
    axis instead when that is ELONGATED times the next (radius: half the larger cross extent; total
    length: the longest extent, as MuJoCo's fitaabb fits a capsule to a mesh)."""
    extent, centre = hi - lo, pos + rot @ (0.5 * (lo + hi))
    k = int(np.argmax(extent))
    cross = max(extent[i] for i in range(3) if i != k)
    if extent[k] < ELONGATED * cross:
        return Shape("box", centre, rot.copy(), tuple(float(v) for v in extent))
    radius = 0.5 * float(cross)
    return Shape("capsule", centre, rot @ _Z_TO_AXIS[k], (radius, float(extent[k]) - 2 * radius))


def _check_mapped_joints_move(joints: list[Joint], names: NameMap) -> None:
    """A mapped joint that is fixed would vanish in the fusion: name it here instead."""
    kinds = {j.name: j.kind for j in joints}
    for leg in LEGS:
        for joint_name in _leg_joint_names(names.legs[leg]):
            if kinds.get(joint_name) == "fixed":
                raise RobotDescriptionError(f"{leg} joint {joint_name!r} must be revolute")


def _topological(joints: list[Joint], base: str) -> list[Joint]:
    """The joints below `base`, parent before child (breadth first, in URDF order)."""
    ordered, frontier, seen = [], [base], {base}
    while frontier:
        parent = frontier.pop(0)
        for j in joints:
            if j.parent == parent:
                if j.child in seen:  # a loop or a second parent would make the BFS run forever
                    raise RobotDescriptionError(f"link {j.child!r} of joint {j.name!r} already has a parent")
                seen.add(j.child)
                ordered.append(j)
                frontier.append(j.child)
    return ordered


def _fuse_fixed(
    links: dict[str, Link], joints: list[Joint], keep: set[str]
) -> tuple[dict[str, Link], list[Joint], dict[str, str]]:
    """Fuses each link on a fixed joint (unless in `keep`) into the link above it, as MuJoCo's
    fusestatic: masses, CoMs and inertias combine, shapes and later joints' origins compose with
    the fixed transforms. `joints` must be parent before child.

    Returns (links without the fused ones, the remaining joints, owner: link name -> the link it
    now belongs to, for every link reached).
    """
    links = dict(links)
    owner = {}  # link -> (owning link, pos (3,), rot (3, 3) of the link's frame in the owner's)
    out = []
    for j in joints:
        if j.child not in links:
            raise RobotDescriptionError(
                f"joint {j.name!r} names child link {j.child!r}, which the URDF does not define"
            )
        body, p_pos, p_rot = owner.get(j.parent, (j.parent, None, None))
        if p_pos is not None:  # compose only where a fusion happened: untouched joints stay bit-exact
            j = dataclasses.replace(j, parent=body, pos=p_pos + p_rot @ j.pos, rot=p_rot @ j.rot)
        if j.kind == "fixed" and j.child not in keep:
            links[body] = _merge_link(links[body], links.pop(j.child), j.pos, j.rot)
            owner[j.child] = (body, j.pos, j.rot)
        else:
            out.append(j)
    resolved = {name: body for name, (body, _, _) in owner.items()}
    return links, out, resolved


def _merge_link(body: Link, part: Link, pos: np.ndarray, rot: np.ndarray) -> Link:
    """`body` with `part` (whose frame is at pos (3,), rot (3, 3) in body's) fused into it:
    mass added, CoM mass-weighted, both inertias moved to the new CoM (parallel-axis theorem)."""
    part_com = pos + rot @ part.com
    mass = body.mass + part.mass
    com = (body.mass * body.com + part.mass * part_com) / mass if mass > 0 else body.com.copy()
    inertia = body.inertia + _parallel_axis(body.mass, body.com - com)
    inertia = inertia + rot @ part.inertia @ rot.T + _parallel_axis(part.mass, part_com - com)
    shapes = tuple(dataclasses.replace(s, pos=pos + rot @ s.pos, rot=rot @ s.rot) for s in part.shapes)
    return dataclasses.replace(body, mass=mass, com=com, inertia=inertia, shapes=body.shapes + shapes)


def _parallel_axis(mass: float, offset: np.ndarray) -> np.ndarray:
    """(3, 3) inertia a point mass adds about a point `offset` (3,) away from it."""
    return mass * (float(offset @ offset) * np.eye(3) - np.outer(offset, offset))


def _resolve_names(names: NameMap, owner: dict[str, str]) -> NameMap:
    """The name map with each link that was fused replaced by the link it was fused into."""
    def resolve(name: str) -> str:
        return owner.get(name, name)

    legs = {
        leg: dataclasses.replace(ln, hip=resolve(ln.hip), thigh=resolve(ln.thigh), shank=resolve(ln.shank))
        for leg, ln in names.legs.items()
    }
    return NameMap(base=resolve(names.base), legs=legs)


def check_name_map(robot: Quadruped) -> None:
    """Raises RobotDescriptionError naming the first link/joint the map gets wrong."""
    names = robot.names
    if names.base not in robot.links:
        raise RobotDescriptionError(f"base link {names.base!r} of the name map is not in the URDF")
    if any(j.child == names.base for j in robot.joints):
        raise RobotDescriptionError(f"base link {names.base!r} is not the URDF's root")
    by_name = {j.name: j for j in robot.joints}
    for leg, ln in names.legs.items():
        for part in ("hip", "thigh", "shank", "foot"):
            if getattr(ln, part) not in robot.links:
                raise RobotDescriptionError(f"{leg} {part} link {getattr(ln, part)!r} is not in the URDF")
        chain = ((ln.hip_joint, names.base, ln.hip), (ln.thigh_joint, ln.hip, ln.thigh), (ln.knee_joint, ln.thigh, ln.shank))
        for joint_name, parent, child in chain:
            joint = by_name.get(joint_name)
            if joint is None:
                raise RobotDescriptionError(f"{leg} joint {joint_name!r} is not in the URDF")
            if (joint.parent, joint.child) != (parent, child):
                raise RobotDescriptionError(
                    f"{leg} joint {joint_name!r} connects {joint.parent!r} -> {joint.child!r}, "
                    f"the name map expects {parent!r} -> {child!r}"
                )
            if joint.kind != "revolute":
                raise RobotDescriptionError(f"{leg} joint {joint_name!r} must be revolute")
        foot = [j for j in robot.joints if j.child == ln.foot]
        if not foot or foot[0].parent != ln.shank or foot[0].kind != "fixed":
            raise RobotDescriptionError(f"{leg} foot link {ln.foot!r} must be fixed to shank {ln.shank!r}")
    if len(robot.actuated_joints()) != len({*robot.actuated_joints()}):
        raise RobotDescriptionError("the name map uses a joint for two roles")
    revolute = [j.name for j in robot.joints if j.kind == "revolute"]
    extra = sorted(set(revolute) - set(robot.actuated_joints()))
    if extra:
        raise RobotDescriptionError(f"URDF has revolute joints the name map does not assign: {extra}")


# ---------------------------------------------------------------------------------------------
# Designs


def validate_xi(xi) -> np.ndarray:
    """Returns xi as a float array of shape (4,) or (N, 4); raises DesignError naming the problem."""
    try:
        arr = np.asarray(xi, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"xi must be 4 numbers {XI_NAMES}, got {xi!r}") from None
    if arr.shape[-1:] != (4,) or arr.ndim > 2:
        raise DesignError(f"xi must have 4 entries {XI_NAMES}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DesignError(f"xi must be finite, got {arr.tolist()}")
    bad = (arr < XI_LOW - 1e-9) | (arr > XI_HIGH + 1e-9)
    if bad.any():
        idx = np.argwhere(bad)[0]
        name = XI_NAMES[idx[-1]]
        raise DesignError(f"xi {name} = {arr[tuple(idx)]:g} is outside [{XI_LOW}, {XI_HIGH}]")
    return arr


def parse_xi(text: str) -> np.ndarray:
    """Parses 'a,b,c,d' (the CLI form) into a validated xi."""
    parts = [p for p in text.replace(" ", "").split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise DesignError(f"xi must be 4 comma-separated numbers, got {text!r}") from None
    if len(values) != 4:
        raise DesignError(f"xi must have 4 comma-separated numbers {XI_NAMES}, got {len(values)} in {text!r}")
    return validate_xi(values)


def leg_scale_columns(leg: str) -> tuple[int, int]:
    """xi's (thigh, shank) columns of a canonical leg: the front pair's or the hind pair's."""
    return (0, 1) if leg[0] == "F" else (2, 3)


def leg_scales(xi: np.ndarray, leg: str) -> tuple[float, float]:
    """(thigh scale, shank scale) of a canonical leg."""
    thigh, shank = leg_scale_columns(leg)
    return float(xi[thigh]), float(xi[shank])


def eta(xi, coeffs: tuple[float, float, float, float]) -> np.ndarray:
    """PD-gain scale eta = a xi^3 + b xi^2 + c xi + d (seed 000), elementwise."""
    a, b, c, d = coeffs
    x = np.asarray(xi, dtype=float)
    return ((a * x + b) * x + c) * x + d


def joint_gain_scales(xi: np.ndarray, coeffs: tuple[float, float, float, float]) -> np.ndarray:
    """(12,) eta per actuated joint in canonical order (hip, thigh, knee per leg)."""
    out = []
    for leg in LEGS:
        thigh, shank = leg_scales(xi, leg)
        out += [eta(thigh, coeffs), eta(thigh, coeffs), eta(shank, coeffs)]
    return np.asarray(out)


def _stretch(axis: np.ndarray, s: float) -> np.ndarray:
    u = axis / np.linalg.norm(axis)
    return np.eye(3) + (s - 1.0) * np.outer(u, u)


def _stretch_link(link: Link, axis: np.ndarray, s: float) -> Link:
    a = _stretch(axis, s)
    second_moment = 0.5 * np.trace(link.inertia) * np.eye(3) - link.inertia
    second_moment = s * a @ second_moment @ a.T
    inertia = np.trace(second_moment) * np.eye(3) - second_moment
    shapes = []
    u = axis / np.linalg.norm(axis)
    for shape in link.shapes:
        size = shape.size
        along = abs(float(shape.rot[:, 2] @ u)) > 1 - 1e-6  # shape's own z axis along the segment
        if shape.kind == "capsule" and along:
            size = (size[0], size[1] * s)
        elif shape.kind == "box":
            local_u = np.abs(shape.rot.T @ u)
            k = int(np.argmax(local_u))
            if local_u[k] > 1 - 1e-6:
                size = tuple(v * s if i == k else v for i, v in enumerate(size))
        shapes.append(dataclasses.replace(shape, pos=a @ shape.pos, size=size))
    return dataclasses.replace(link, mass=link.mass * s, com=a @ link.com, inertia=inertia, shapes=tuple(shapes))


def morph(robot: Quadruped, xi) -> Quadruped:
    """The robot with leg segments scaled by xi (relative to `robot` as given, usually nominal)."""
    xi = validate_xi(xi)
    if xi.ndim != 1:
        raise DesignError("morph takes one design; map it over a batch")
    links = dict(robot.links)
    joints = {j.name: j for j in robot.joints}
    for leg in LEGS:
        ln = robot.names.legs[leg]
        s_thigh, s_shank = leg_scales(xi, leg)
        knee = joints[ln.knee_joint]
        foot = _foot_joint(robot, ln)
        links[ln.thigh] = _stretch_link(links[ln.thigh], knee.pos, s_thigh)
        links[ln.shank] = _stretch_link(links[ln.shank], foot.pos, s_shank)
        joints[knee.name] = dataclasses.replace(knee, pos=knee.pos * s_thigh)
        joints[foot.name] = dataclasses.replace(foot, pos=foot.pos * s_shank)
    scaled = tuple(float(v) * float(b) for v, b in zip(xi, robot.xi))
    return dataclasses.replace(robot, links=links, joints=tuple(joints[j.name] for j in robot.joints), xi=scaled)
