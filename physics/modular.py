"""Modular legs (seed 003): each leg a chain of N segments with a length, a bend and a stiffness.

A design is one chromosome per leg pair, genes = [l1, theta1, k1, ..., lN, thetaN, kN]:
  * l_i (m): segment i's length. The first `n_thigh` segments form the actuated thigh (hip pitch
    at the root of segment 1) and the rest the shank (knee at the root of segment n_thigh + 1),
    so the robot keeps its 12 motors and their names.
  * theta_i (rad): the rest bend of segment i relative to the one before it, about the knee's
    pitch axis (theta > 0 bends the way a positive knee angle swings the shank). At all joint
    angles zero the leg is a planar chain: segment i points along the accumulated bend
    phi_i = theta_1 + ... + theta_i from the base robot's thigh direction.
  * k_i (N m / rad): stiffness of the passive spring-damper hinge at segment i's root. The roots
    of the thigh and of the shank are the actuated joints, so k_1 and k_{n_thigh + 1} are unused
    genes (kept so the chromosome is the seed's 3N).
The bend is baked into the child body's orientation (springref 0), not put in springref: the
rest pose is then qpos = 0 for every passive joint, so the env's reset (qpos0 plus the default
pose on the 12 motors) starts at rest, qpos_spring needs no per-world row, and a bend at an
actuated root (theta_1, theta_{n_thigh + 1}) is treated like every other bend.

Segments follow the base robot's segment they replace: mass per length of the original thigh or
shank, a capsule of its radius, the inertia of a solid cylinder (so the mass distribution is
uniform, unlike the base's motor-heavy thigh); the base's foot ends the last segment.
Genes are (3N,) for all four legs or (2, 3N) for (front, hind).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np

from physics.mjcf import SimOptions, robot_spec
from physics.robot import LEGS, XI_HIGH, XI_LOW, DesignError, Joint, Link, Quadruped, RobotDescriptionError, Shape
from physics.robots import RobotConfig

MIN_SEGMENTS, MAX_SEGMENTS = 5, 10  # seed 003's N
PAIRS = ("front", "hind")


@dataclasses.dataclass(frozen=True)
class ModularConfig:
    """How modular legs are built and bounded; the genes say the segments."""

    n_segments: int = 6  # N, segments per leg
    n_thigh: int | None = None  # segments in the thigh; default N // 2
    length_scale: tuple[float, float] = (XI_LOW, XI_HIGH)  # l_i bounds, x (base segment length / its segments)
    max_bend: float = 0.3  # rad, |theta_i| bound
    stiffness: tuple[float, float] = (10.0, 400.0)  # N m / rad, k_i bounds
    # A passive hinge has no rotor: this armature only keeps the explicit spring stable at the
    # timestep (dt * sqrt(k_max / armature) <= 1, checked). It slows the springs' vibration,
    # not their static compliance tau / k.
    armature: float = 0.01  # kg m^2
    damping_ratio: float = 0.5  # damping = 2 zeta sqrt(k M0), M0 the hinge's inertia at rest
    passive_range: float = 0.6  # rad, hard stop either side of the rest bend

    def __post_init__(self):
        for name, value in (("n_segments", self.n_segments), ("n_thigh", self.n_thigh)):
            if not _is_int(value) and not (name == "n_thigh" and value is None):
                raise DesignError(f"{name} must be a whole number, got {value!r}")
        if not MIN_SEGMENTS <= self.n_segments <= MAX_SEGMENTS:
            raise DesignError(f"a modular leg has {MIN_SEGMENTS} to {MAX_SEGMENTS} segments, got {self.n_segments}")
        if not 1 <= self.thigh_segments <= self.n_segments - 1:
            raise DesignError(f"n_thigh must leave the thigh and the shank a segment each, got {self.n_thigh} "
                              f"of {self.n_segments}")
        for name in ("length_scale", "stiffness"):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)) or len(value) != 2 or not all(map(_is_number, value)):
                raise DesignError(f"{name} must be two numbers (low, high), got {value!r}")
            lo, hi = value
            if not 0 < lo < hi:
                raise DesignError(f"{name} bounds must be 0 < low < high, got ({lo:g}, {hi:g})")
        for name, positive in (("max_bend", True), ("armature", True), ("damping_ratio", False), ("passive_range", True)):
            value = getattr(self, name)
            if not _is_number(value) or not (value > 0 if positive else value >= 0):
                raise DesignError(f"{name} must be a {'positive' if positive else 'non-negative'} number, got {value!r}")
        if XI_LOW * (1 - 1e-9) > self.length_scale[0] or self.length_scale[1] > XI_HIGH * (1 + 1e-9):
            raise DesignError(f"length_scale {self.length_scale} leaves the xi range [{XI_LOW}, {XI_HIGH}]")

    @property
    def thigh_segments(self) -> int:
        return self.n_thigh if self.n_thigh is not None else self.n_segments // 2

    def check_stable(self, options: SimOptions) -> None:
        """Raises DesignError if the stiffest allowed spring is unstable at the timestep."""
        ratio = options.timestep * np.sqrt(self.stiffness[1] / self.armature)
        if ratio > 1.0:
            raise DesignError(f"stiffness up to {self.stiffness[1]:g} N m/rad with passive armature {self.armature:g} "
                              f"kg m^2 is unstable at timestep {options.timestep:g} s (dt sqrt(k/a) = {ratio:.2f} > 1)")


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_number(value) -> bool:
    """A finite real number (not a bool, not a string)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and np.isfinite(value)


def gene_names(n_segments: int) -> list[str]:
    return [f"{g}{i}" for i in range(1, n_segments + 1) for g in ("l", "theta", "k")]


def passive_joints(cfg: ModularConfig) -> list[str]:
    """Names of the 4 (N - 2) passive hinges, per leg FL, FR, HL, HR: thigh p1.., shank p1..."""
    n_shank = cfg.n_segments - cfg.thigh_segments
    return [f"{leg}_{part}_p{k}" for leg in LEGS for part, n in (("thigh", cfg.thigh_segments), ("shank", n_shank))
            for k in range(1, n)]


def _segment_axes(robot: Quadruped, leg: str) -> tuple[tuple[np.ndarray, np.ndarray, float], ...]:
    """((u, a, L) of the thigh, of the shank): the unit direction down the segment and the pitch
    axis, both (3,) in the segment's own frame, and the base length (m)."""
    ln = robot.names.legs[leg]
    knee = robot.joint(ln.knee_joint)
    foot = next(j for j in robot.joints if j.child == ln.foot)
    out = []
    for part, end, axis in (("thigh", knee.pos, knee.rot @ knee.axis), ("shank", foot.pos, knee.axis)):
        length = float(np.linalg.norm(end))
        u = end / length
        if abs(float(u @ axis)) > 1e-6:
            raise RobotDescriptionError(f"{leg} {part}: the knee axis is not perpendicular to the segment, so a "
                                        "modular leg cannot bend in one plane")
        out.append((u, axis, length))
    return tuple(out)


def nominal_lengths(robot: Quadruped, cfg: ModularConfig = ModularConfig()) -> np.ndarray:
    """(2, N) front and hind segment lengths (m) that split the base thigh and shank equally."""
    n_t, n_s = cfg.thigh_segments, cfg.n_segments - cfg.thigh_segments
    rows = []
    for leg in ("FL", "HL"):
        (_, _, thigh), (_, _, shank) = _segment_axes(robot, leg)
        rows.append([thigh / n_t] * n_t + [shank / n_s] * n_s)
    return np.array(rows)


def gene_bounds(robot: Quadruped, cfg: ModularConfig = ModularConfig()) -> np.ndarray:
    """(2, 2, 3N) [low, high] x [front, hind] x genes. Each l_i lies in length_scale x its nominal
    length, so the thigh's and the shank's totals stay in the xi range of the base lengths."""
    out = np.zeros((2, 2, 3 * cfg.n_segments))
    for side in (0, 1):
        out[side, :, 0::3] = cfg.length_scale[side] * nominal_lengths(robot, cfg)
        out[side, :, 1::3] = (-cfg.max_bend, cfg.max_bend)[side]
        out[side, :, 2::3] = cfg.stiffness[side]
    return out


def base_lengths(robot: Quadruped) -> np.ndarray:
    """(2, 2) [front, hind] x [thigh, shank] base segment lengths (m) that the genes' totals are
    measured against (the FL and HL legs; the right legs mirror them)."""
    return np.array([[length for _, _, length in _segment_axes(robot, leg)] for leg in ("FL", "HL")])


def effective_xi(genes, lengths, n_thigh: int):
    """(..., 4) the leg scales of modular legs, in xi's order (front thigh, front shank, hind thigh,
    hind shank): each pair's total thigh (first n_thigh segments) and shank length over the base's.

    genes: (..., 6N) flat front then hind [l1, theta1, k1, ...] (numpy or jax; the result is the
    same kind); lengths: (2, 2) from base_lengths. modular_robot's xi (the PD gains' eta) is the
    base robot's xi times this; the env's privileged observation reads it."""
    xp = genes.__array_namespace__()  # numpy or jax.numpy: this module imports no jax
    seg = genes.reshape(*genes.shape[:-1], 2, -1)[..., 0::3]  # (..., 2, N) segment lengths
    totals = xp.stack([seg[..., :n_thigh].sum(-1), seg[..., n_thigh:].sum(-1)], axis=-1)  # (..., 2, 2)
    return (totals / lengths).reshape(*genes.shape[:-1], 4)


def normalised_genes(genes, bounds):
    """genes (..., D) mapped affinely onto [-1, 1] by bounds (2, D) [low, high] (the env's
    `design` observation of a modular world); numpy or jax in, the same kind out."""
    low, high = bounds[0], bounds[1]
    return 2.0 * (genes - low) / (high - low) - 1.0


def default_genes(robot: Quadruped, cfg: ModularConfig = ModularConfig()) -> np.ndarray:
    """(2, 3N) the base robot's legs: equal segments, straight, the stiffest springs."""
    genes = np.zeros((2, 3 * cfg.n_segments))
    genes[:, 0::3] = nominal_lengths(robot, cfg)
    genes[:, 2::3] = cfg.stiffness[1]
    return genes


def validate_genes(genes, robot: Quadruped, cfg: ModularConfig = ModularConfig()) -> np.ndarray:
    """genes as a (2, 3N) float array (front, hind), inside the bounds; raises DesignError naming
    the bad gene. A gene off its bound by float32 rounding (1e-6 relative) passes, clipped."""
    n = 3 * cfg.n_segments
    try:
        arr = np.asarray(genes, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"modular genes must be {n} numbers [l1, theta1, k1, ...], got {genes!r}") from None
    if arr.shape not in ((n,), (2, n)):
        raise DesignError(f"modular genes must have shape ({n},) for every leg or (2, {n}) for front, hind "
                          f"({cfg.n_segments} segments x (l, theta, k)), got {arr.shape}")
    arr = np.broadcast_to(arr, (2, n)).copy()
    names = gene_names(cfg.n_segments)
    if not np.all(np.isfinite(arr)):
        p, i = np.argwhere(~np.isfinite(arr))[0]
        raise DesignError(f"modular gene {PAIRS[p]} {names[i]} must be finite, got {arr[p, i]}")
    low, high = gene_bounds(robot, cfg)
    # a bound that went through float32 (an env's fixed_genes, a record) is off by ~1e-7 of it
    tol = 1e-6 * np.maximum(1.0, np.maximum(np.abs(low), np.abs(high)))
    bad = (arr < low - tol) | (arr > high + tol)
    if bad.any():
        p, i = np.argwhere(bad)[0]
        raise DesignError(f"modular gene {PAIRS[p]} {names[i]} = {arr[p, i]:g} is outside "
                          f"[{low[p, i]:g}, {high[p, i]:g}]")
    return np.clip(arr, low, high)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` about the unit `axis` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _segment_radius(link: Link, u: np.ndarray) -> float:
    """The base segment's capsule radius along u, else that of the solid cylinder of its inertia."""
    radii = [s.size[0] for s in link.shapes if s.kind == "capsule" and abs(float(s.rot[:, 2] @ u)) > 1 - 1e-6]
    return max(radii) if radii else float(np.sqrt(2 * (u @ link.inertia @ u) / link.mass))


def _segment_link(name: str, mass: float, radius: float, length: float, u: np.ndarray) -> Link:
    """A solid cylinder from the body origin to length * u, its capsule ending at both joints (a
    segment shorter than its diameter keeps a quarter-length cylinder; robot geoms never collide
    with each other, so overlapping caps are harmless)."""
    perp, axial = mass * (3 * radius**2 + length**2) / 12, mass * radius**2 / 2
    inertia = perp * (np.eye(3) - np.outer(u, u)) + axial * np.outer(u, u)
    z = np.array([0.0, 0.0, 1.0])  # the capsule's own axis, turned onto u
    rot = np.eye(3) if np.allclose(u, z) else _rotation_between(z, u)
    half = max(0.5 * length - radius, 0.25 * length)
    return Link(name, mass, 0.5 * length * u, inertia, (Shape("capsule", 0.5 * length * u, rot, (radius, 2 * half)),))


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking unit a to unit b (b != a)."""
    axis = np.cross(a, b)
    if np.linalg.norm(axis) < 1e-12:  # opposite: half a turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    return _rotation(axis / np.linalg.norm(axis), float(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def _chain(root: Joint, base: Link, u, a, base_length: float, segs: np.ndarray, leg: str, part: str,
           cfg: ModularConfig) -> tuple[list[Joint], dict[str, Link], dict[str, float]]:
    """One actuated group (thigh or shank) as a chain of segments. `root` is the actuated joint into
    it, already attached where it belongs; segs (n, 3) rows (l, theta, k). Returns the joints
    (parent before child), the links, and the passive joints' stiffnesses."""
    joints, links, stiffness = [], {}, {}
    radius, per_length = _segment_radius(base, u), base.mass / base_length
    parent, pos = root.parent, root.pos
    for k, (length, theta, stiff) in enumerate(segs):
        bend = _rotation(a, theta)
        if k == 0:  # the actuated root keeps its body name; its axis stays put in the world
            name = base.name
            joints.append(dataclasses.replace(root, pos=pos, rot=root.rot @ bend, axis=bend.T @ root.axis))
        else:
            name = f"{leg}_{part}_s{k}"
            joints.append(Joint(f"{leg}_{part}_p{k}", "revolute", parent, name, pos, bend, a,
                                -cfg.passive_range, cfg.passive_range, 0.0, 0.0))
            stiffness[joints[-1].name] = float(stiff)
        links[name] = _segment_link(name, per_length * length, radius, length, u)
        parent, pos = name, length * u
    return joints, links, stiffness


def modular_robot(robot: Quadruped, genes, cfg: ModularConfig = ModularConfig()) -> tuple[Quadruped, dict[str, float]]:
    """(the base robot with modular legs, passive joint name -> stiffness N m / rad). Its xi is
    the total thigh and shank length over the base's, for the PD gains' eta(xi)."""
    genes = validate_genes(genes, robot, cfg)
    links, stiffness, replace, xi = dict(robot.links), {}, {}, np.array(robot.xi, dtype=float)
    n_t = cfg.thigh_segments
    for leg in LEGS:
        ln, row = robot.names.legs[leg], genes[0 if leg[0] == "F" else 1].reshape(-1, 3)
        (u_t, a_t, thigh), (u_s, a_s, shank) = _segment_axes(robot, leg)
        knee, foot = robot.joint(ln.knee_joint), next(j for j in robot.joints if j.child == ln.foot)
        t_joints, t_links, t_k = _chain(robot.joint(ln.thigh_joint), robot.links[ln.thigh], u_t, a_t, thigh,
                                        row[:n_t], leg, "thigh", cfg)
        tip = dataclasses.replace(knee, parent=t_joints[-1].child, pos=row[n_t - 1, 0] * u_t)
        s_joints, s_links, s_k = _chain(tip, robot.links[ln.shank], u_s, a_s, shank, row[n_t:], leg, "shank", cfg)
        replace[ln.thigh_joint], replace[ln.knee_joint] = t_joints, s_joints
        replace[foot.name] = [dataclasses.replace(foot, parent=s_joints[-1].child, pos=row[-1, 0] * u_s)]
        links.update(t_links | s_links)
        stiffness.update(t_k | s_k)
    xi = xi * effective_xi(genes.ravel(), base_lengths(robot), n_t)  # xi's entries are per leg pair
    joints = tuple(j for joint in robot.joints for j in replace.get(joint.name, [joint]))
    return dataclasses.replace(robot, links=links, joints=joints, xi=tuple(float(v) for v in xi)), stiffness


def modular_spec(robot: Quadruped, robot_cfg: RobotConfig, genes, cfg: ModularConfig = ModularConfig(),
                 options: SimOptions = SimOptions()) -> mujoco.MjSpec:
    """An MjSpec of the base robot with modular legs (robot_spec's, plus the passive hinges'
    springs); the 12 actuated joints and actuators keep their names."""
    cfg.check_stable(options)
    legs, stiffness = modular_robot(robot, genes, cfg)
    spec = robot_spec(legs, robot_cfg, options)
    for name, k in stiffness.items():
        joint = spec.joint(name)
        joint.stiffness = [k, 0.0, 0.0]
        joint.armature = cfg.armature
    model = spec.compile()  # dof_M0: each hinge's inertia at the rest pose, for its damping ratio
    for name, k in stiffness.items():
        m0 = float(model.dof_M0[model.jnt_dofadr[model.joint(name).id]])
        spec.joint(name).damping = [2 * cfg.damping_ratio * np.sqrt(k * m0), 0.0, 0.0]
    return spec


def load_design(data: dict | str | Path) -> tuple[np.ndarray, ModularConfig]:
    """(genes, config) of a design JSON {"genes": [...] or [[front], [hind]], "n_thigh": 3, ...}:
    any ModularConfig field may be given; n_segments defaults to the genes' length / 3."""
    where = "modular design"
    if not isinstance(data, dict):
        where = f"modular design {data}"
        try:
            data = json.loads(Path(data).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise DesignError(f"cannot read {where}: {err}") from None
        if not isinstance(data, dict):
            raise DesignError(f'{where} must be a JSON object {{"genes": [...], ...}}, got a {type(data).__name__}')
    fields = {f.name for f in dataclasses.fields(ModularConfig)}
    unknown = sorted(set(data) - fields - {"genes"})
    if "genes" not in data or unknown:
        raise DesignError(f"{where} needs 'genes' and may set {sorted(fields)}; got keys {sorted(data)}")
    try:
        genes = np.atleast_1d(np.asarray(data["genes"], dtype=float))
    except (TypeError, ValueError):
        raise DesignError(f"{where}: modular genes must be numbers, got {data['genes']!r}") from None
    given = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in fields}
    if "n_segments" not in given and (genes.shape[-1] % 3 or genes.shape[-1] == 0):
        raise DesignError(f"{where}: modular genes come in threes (l, theta, k) per segment, got {genes.shape[-1]} "
                          "numbers")
    try:  # every field is checked there, naming the key
        return genes, ModularConfig(**{"n_segments": genes.shape[-1] // 3, **given})
    except DesignError as err:
        raise DesignError(f"{where}: {err}") from None


def export_modular(robot: Quadruped, robot_cfg: RobotConfig, genes, cfg: ModularConfig, out: str | Path,
                   options: SimOptions = SimOptions()) -> Path:
    """Writes the modular robot on a flat floor as MJCF; URDF has no joint springs, so .xml only."""
    from physics.scene import SceneConfig, add_scene

    out = Path(out)
    if out.suffix != ".xml":
        raise DesignError(f"a modular robot exports as MJCF (.xml): URDF cannot hold its joint springs, "
                          f"got {out.name!r}")
    spec = modular_spec(robot, robot_cfg, genes, cfg, options)
    add_scene(spec, SceneConfig(layout="flat"))
    spec.compile()
    out.write_text(spec.to_xml())
    return out
