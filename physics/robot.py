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


def load_urdf(path: str | Path, names: NameMap) -> Quadruped:
    """Parses a URDF with yourdfpy and checks it against the name map."""
    import yourdfpy  # imported here: only loading needs it

    path = Path(path)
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

    links = {}
    for link in urdf.robot.links:
        if link.inertial is None:
            mass, com, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
        else:
            rot = link.inertial.origin[:3, :3]
            mass = float(link.inertial.mass)
            com = link.inertial.origin[:3, 3].copy()
            inertia = rot @ np.asarray(link.inertial.inertia) @ rot.T
        shapes = tuple(s for c in link.collisions if (s := _shape_from_urdf(c, link.name, path)) is not None)
        links[link.name] = Link(link.name, mass, com, inertia, shapes)

    joints = []
    for j in urdf.robot.joints:
        if j.type not in ("revolute", "continuous", "fixed"):
            raise RobotDescriptionError(f"joint {j.name!r} has unsupported type {j.type!r}")
        kind = "fixed" if j.type == "fixed" else "revolute"
        limit = j.limit
        lower = float(limit.lower) if limit is not None and limit.lower is not None else -np.pi
        upper = float(limit.upper) if limit is not None and limit.upper is not None else np.pi
        effort = float(limit.effort) if limit is not None and limit.effort is not None else 0.0
        velocity = float(limit.velocity) if limit is not None and limit.velocity is not None else 0.0
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        joints.append(
            Joint(j.name, kind, j.parent, j.child, j.origin[:3, 3].copy(), j.origin[:3, :3].copy(),
                  axis / np.linalg.norm(axis), lower, upper, effort, velocity)
        )
    robot = Quadruped(urdf.robot.name, names, links, tuple(_topological(joints, names.base)))
    check_name_map(robot)
    return robot


def _shape_from_urdf(collision, link_name: str, path: Path) -> Shape | None:
    g = collision.geometry
    pos, rot = collision.origin[:3, 3].copy(), collision.origin[:3, :3].copy()
    if g.box is not None:
        return Shape("box", pos, rot, tuple(float(v) for v in g.box.size))
    if g.cylinder is not None:
        # Cylinders become capsules: cheaper and smoother contacts (MuJoCo's cylinder collisions
        # go through the general convex path).
        return Shape("capsule", pos, rot, (float(g.cylinder.radius), float(g.cylinder.length)))
    if g.sphere is not None:
        return Shape("sphere", pos, rot, (float(g.sphere.radius),))
    raise RobotDescriptionError(
        f"{path}: link {link_name!r} has mesh collision geometry; use boxes, cylinders and spheres"
    )


def _topological(joints: list[Joint], base: str) -> list[Joint]:
    ordered, frontier = [], [base]
    while frontier:
        parent = frontier.pop(0)
        for j in joints:
            if j.parent == parent:
                ordered.append(j)
                frontier.append(j.child)
    return ordered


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


def leg_scales(xi: np.ndarray, leg: str) -> tuple[float, float]:
    """(thigh scale, shank scale) of a canonical leg."""
    return (float(xi[0]), float(xi[1])) if leg[0] == "F" else (float(xi[2]), float(xi[3]))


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
