"""Seed 002's action space (Table I): a foot trajectory generator (FTG) per leg plus foot-position
residuals, turned into PD joint targets by the legs' analytic inverse kinematics (after Lee et
al. 2020, "Learning quadrupedal locomotion over challenging terrain"). Pure jax.numpy.

Action a (N, ACTION_DIM = 16): per leg in canonical order (FL, FR, HL, HR) [f_i, r_x, r_y, r_z]. Each step:

    nu_i  = max(f0 + freq_scale * f_i, 0)                      Hz, never backwards
    phi_i = (phi_i + 2 pi nu_i dt) mod 2 pi
    p_i*  = stance_i(xi) + (0, 0, F(phi_i)) + residual_scale * r_i     base frame, m
    q_i*  = clip(IK_i(p_i*; xi), joint range)

stance_i(xi) is the foot at the default pose with the world's own segment lengths; F is Lee et
al.'s cubic swing (stance for phi in [0, pi), swing in [pi, 2 pi)). Table I's eight joint-angle
rows have no counterpart: the joint targets are the IK's.

Leg model (LegGeometry.of checks it): every joint frame has the base's orientation at q = 0;
hip abduction about x at `hip`, hip pitch about y at `offset` in the hip frame, knee pitch
about y; thigh vector t (hip pitch -> knee) and shank vector s (knee -> foot), stretched by the
design's thigh / shank scale (physics.robot.morph). A rotation about y keeps y components, so
the y parts of o, t, s make one lateral offset and the pitch chain is a planar two-link arm.

Shapes: N worlds, 4 legs, J = 12 joints (hip, thigh, knee per leg).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from flax import struct

from physics.robot import LEGS, Quadruped, RobotDescriptionError, leg_scale_columns

TWO_PI = 2 * np.pi
ACTION_DIM = len(LEGS) * (1 + 3)  # per leg a frequency offset and a 3-D foot residual
OBS_DIM = 4 + 4 + 4 + 1  # the `ftg` observation group: sin, cos of the phases, frequencies, f0
# (4,) each: xi's column scaling each leg's thigh and shank, for a batch of designs
THIGH_XI, SHANK_XI = np.array([leg_scale_columns(leg) for leg in LEGS]).T


@dataclasses.dataclass(frozen=True)
class FTGConfig:
    """The generator's constants (Lee et al. 2020: f0 = 1.25 Hz, trotting phase offsets)."""

    base_freq: float = 1.25  # f0, Hz
    freq_scale: float = 0.5  # Hz per unit of the frequency action
    residual_scale: float = 0.05  # m per unit of a residual action
    swing_height: float = 0.1  # m, the swing apex
    initial_phase: tuple[float, float, float, float] = (0.0, np.pi, np.pi, 0.0)  # FL, FR, HL, HR: trot


@struct.dataclass
class FTGState:
    phase: jnp.ndarray  # (N, 4) rad in [0, 2 pi)
    freq: jnp.ndarray  # (N, 4) Hz, each leg's frequency f0 + f_i of the last step

    @staticmethod
    def start(cfg: FTGConfig, n: int) -> FTGState:
        """Phases of a fresh episode, at the base frequency."""
        return FTGState(jnp.broadcast_to(jnp.asarray(cfg.initial_phase, jnp.float32), (n, 4)),
                        jnp.full((n, 4), cfg.base_freq, jnp.float32))


@struct.dataclass
class LegGeometry:
    """The nominal legs (xi = 1) in the base frame; (4, 3) each, canonical leg order."""

    hip: jnp.ndarray  # hip abduction joint position
    offset: jnp.ndarray  # hip pitch joint in the hip frame
    thigh: jnp.ndarray  # t: knee in the thigh frame
    shank: jnp.ndarray  # s: foot in the shank frame
    default: jnp.ndarray  # (4, 3) default joint angles
    knee_sign: jnp.ndarray  # (4,) +-1: which IK branch the default pose is on

    @staticmethod
    def of(robot: Quadruped, default_pose) -> LegGeometry:
        """From a nominal robot; RobotDescriptionError when its legs are not of the model above."""
        joints = {j.name: j for j in robot.joints}
        rows = []
        for leg in LEGS:
            n = robot.names.legs[leg]
            chain = [joints[n.hip_joint], joints[n.thigh_joint], joints[n.knee_joint]]
            foot = next(j for j in robot.joints if j.child == n.foot)
            for joint, axis in zip(chain, np.eye(3)[[0, 1, 1]]):
                if not np.allclose(joint.axis, axis) or not np.allclose(joint.rot, np.eye(3)):
                    frame = "an unrotated" if np.allclose(joint.rot, np.eye(3)) else "a rotated"
                    raise RobotDescriptionError(
                        f"the FTG's inverse kinematics needs {leg}'s joints about x, y, y with unrotated frames; "
                        f"{joint.name} has axis {joint.axis.tolist()} and {frame} frame (use --action-space joint "
                        "with this robot)")
            if not np.allclose(foot.rot, np.eye(3)):
                raise RobotDescriptionError(f"the FTG's inverse kinematics needs an unrotated foot frame, {foot.name} is "
                                            "rotated (use --action-space joint with this robot)")
            rows.append([chain[0].pos, chain[1].pos, chain[2].pos, foot.pos])
        hip, offset, thigh, shank = (jnp.asarray(np.stack(r), jnp.float32) for r in zip(*rows))
        default = jnp.asarray(np.tile(np.asarray(default_pose, np.float32), (4, 1)))
        knee = default[:, 2] + _pitch_angle(shank) - _pitch_angle(thigh)
        return LegGeometry(hip, offset, thigh, shank, default, jnp.where(knee > 0, 1.0, -1.0))


def _pitch_angle(v):
    """a with v_xz = R_y(a) (0, -|v_xz|): the angle of a vector from straight down, about y."""
    return jnp.arctan2(-v[..., 0], -v[..., 2])


def _ry(a, x, z):
    """(x, z) rotated by a about y."""
    c, s = jnp.cos(a), jnp.sin(a)
    return x * c + z * s, -x * s + z * c


def _segments(geom: LegGeometry, xi):
    """(t, s) (N, 4, 3): the thigh and shank vectors of each world's design xi (N, 4)."""
    return geom.thigh * xi[:, THIGH_XI, None], geom.shank * xi[:, SHANK_XI, None]


def forward(geom: LegGeometry, xi, q) -> jnp.ndarray:
    """(N, 4, 3) feet in the base frame at joint angles q (N, J) of designs xi (N, 4)."""
    t, s = _segments(geom, xi)
    q = q.reshape(-1, 4, 3)
    q0, q1, q2 = q[..., 0], q[..., 1], q[..., 2]
    sx, sz = _ry(q2, s[..., 0], s[..., 2])
    x, z = _ry(q1, t[..., 0] + sx, t[..., 2] + sz)
    x, z = x + geom.offset[:, 0], z + geom.offset[:, 2]
    y = geom.offset[:, 1] + t[..., 1] + s[..., 1]
    c, sn = jnp.cos(q0), jnp.sin(q0)
    return geom.hip + jnp.stack([x, c * y - sn * z, sn * y + c * z], axis=-1)


def inverse(geom: LegGeometry, xi, feet) -> jnp.ndarray:
    """(N, J) joint angles putting the feet (N, 4, 3, base frame) where asked, on the default
    pose's knee branch. Out of reach: the leg stretched towards the target (no joint limits)."""
    t, s = _segments(geom, xi)
    d = feet - geom.hip
    lateral = geom.offset[:, 1] + t[..., 1] + s[..., 1]
    h = -jnp.sqrt(jnp.maximum(d[..., 1] ** 2 + d[..., 2] ** 2 - lateral**2, 0.0))  # foot below the hip
    q0 = jnp.arctan2(d[..., 2], d[..., 1]) - jnp.arctan2(h, lateral)
    x, z = d[..., 0] - geom.offset[:, 0], h - geom.offset[:, 2]
    l1, l2 = jnp.hypot(t[..., 0], t[..., 2]), jnp.hypot(s[..., 0], s[..., 2])
    cos_knee = (x**2 + z**2 - l1**2 - l2**2) / (2 * l1 * l2)
    knee = geom.knee_sign * jnp.arccos(jnp.clip(cos_knee, -1.0, 1.0))  # the relative angle of the segments
    vx, vz = -l2 * jnp.sin(knee), -l1 - l2 * jnp.cos(knee)
    theta = jnp.arctan2(-x, -z) - jnp.arctan2(-vx, -vz)  # thigh from straight down
    bt, bs = _pitch_angle(t), _pitch_angle(s)
    q = jnp.stack([q0, theta - bt, knee - bs + bt], axis=-1)
    return ((q + jnp.pi) % TWO_PI - jnp.pi).reshape(-1, 12)


def swing_height(phase, height: float):
    """Lee et al.'s foot height F(phi) (same shape as phase): 0 in stance [0, pi), in swing a
    cubic up to `height` at 3 pi / 2 and back, with zero velocity at lift-off, apex, touch-down."""
    k = 2 * (phase - jnp.pi) / jnp.pi
    up = -2 * k**3 + 3 * k**2
    down = 2 * k**3 - 9 * k**2 + 12 * k - 4
    return height * jnp.where(k < 0, 0.0, jnp.where(k <= 1, up, down))


def advance(cfg: FTGConfig, state: FTGState, freq_action, dt: float) -> FTGState:
    """Phases one policy step of dt s on, at frequencies f0 + freq_scale * freq_action (N, 4)."""
    freq = jnp.maximum(cfg.base_freq + cfg.freq_scale * freq_action, 0.0)
    return FTGState(jnp.mod(state.phase + TWO_PI * freq * dt, TWO_PI), freq)


def foot_targets(cfg: FTGConfig, geom: LegGeometry, phase, xi, residual) -> jnp.ndarray:
    """(N, 4, 3) base-frame foot targets: stance + swing height at phase (N, 4) + residual
    actions (N, 4, 3)."""
    stance = forward(geom, xi, jnp.broadcast_to(geom.default.reshape(12), (xi.shape[0], 12)))
    lift = jnp.stack([jnp.zeros_like(phase), jnp.zeros_like(phase), swing_height(phase, cfg.swing_height)], -1)
    return stance + lift + cfg.residual_scale * residual


def joint_targets(cfg: FTGConfig, geom: LegGeometry, low, high, phase, xi, action) -> jnp.ndarray:
    """(N, J) PD targets within the joint range [low, high] (J,) of action (N, ACTION_DIM) at phase (N, 4)."""
    feet = foot_targets(cfg, geom, phase, xi, action.reshape(-1, 4, 4)[..., 1:])
    return jnp.clip(inverse(geom, xi, feet), low, high)


def step(cfg: FTGConfig, geom: LegGeometry, low, high, dt: float, state: FTGState, xi, action):
    """(the advanced FTGState, (N, J) PD targets) of one policy step of action (N, ACTION_DIM)."""
    state = advance(cfg, state, action.reshape(-1, 4, 4)[..., 0], dt)
    return state, joint_targets(cfg, geom, low, high, state.phase, xi, action)


def observation(cfg: FTGConfig, state: FTGState) -> jnp.ndarray:
    """(N, OBS_DIM) seed 002 Table II's FTG inputs: sin and cos of the phases, the legs' frequencies,
    the base frequency."""
    n = state.phase.shape[0]
    return jnp.concatenate([jnp.sin(state.phase), jnp.cos(state.phase), state.freq,
                            jnp.full((n, 1), cfg.base_freq, jnp.float32)], axis=1)
