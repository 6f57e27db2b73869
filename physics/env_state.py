"""The env's explicit state (EnvState pytree), the simulator's output Frame, and the
observations read off them: pure functions, jitted by physics.env.BatchedEnv.

Conventions: N worlds, J = 12 joints in canonical order (FL, FR, HL, HR x hip, thigh, knee),
A = cfg.action_dim policy actions (12 joint offsets, or 16 with seed 002's FTG), D the length
of a world's design vector (physics.world.design_dim): 4 leg scales xi, or in modular worlds
(cfg.modular) 6N genes, front then hind, whose effective xi (4,) the privileged group reads.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from physics.env_config import EnvConfig
from physics import depth as depth_camera
from physics import ftg, modular
from physics.depth import DepthStream
from physics.modular import ModularConfig
from physics.penetration import BodyPoints
from physics.robot import Quadruped
from physics.terrain import Obstacle

PRIVILEGED_DIM = 1 + 3 + 4 + 1 + 4


@struct.dataclass
class Frame:
    """Simulator output (see physics.sim), as arrays."""

    qpos: jnp.ndarray
    qvel: jnp.ndarray
    foot_pos: jnp.ndarray
    contact: jnp.ndarray
    torque: jnp.ndarray
    heights: jnp.ndarray
    foot_ground: jnp.ndarray
    # world poses of base, thighs, shanks (penetration.NLINKS), (N, L, 3 | 4); L = 0 when the
    # soft-dynamics terms are off
    link_pos: jnp.ndarray | None = None
    link_quat: jnp.ndarray | None = None


@struct.dataclass
class EnvState:
    key: jnp.ndarray
    frame: Frame
    xi: jnp.ndarray  # (N, D) each world's design vector: leg scales, or modular genes (design_xi: its xi)
    level: jnp.ndarray  # (N,) int
    obstacle: jnp.ndarray  # (N,) int
    size: jnp.ndarray  # (N,) m
    start: jnp.ndarray  # (N,) m
    rough: jnp.ndarray  # (N,) int
    friction: jnp.ndarray  # (N,)
    added_mass: jnp.ndarray  # (N,)
    com_offset: jnp.ndarray  # (N, 3)
    command: jnp.ndarray  # (N, 3)
    origin: jnp.ndarray  # (N, 2) spawn xy
    goal: jnp.ndarray  # (N, 2) waypoint xy (far ahead for walk)
    action: jnp.ndarray  # (N, A) last action
    prev_action: jnp.ndarray  # (N, A)
    prev_joint_vel: jnp.ndarray  # (N, J)
    prev_foot_pos: jnp.ndarray  # (N, 4, 3)
    air_time: jnp.ndarray  # (N, 4)
    history: jnp.ndarray  # (N, H, proprio_dim(cfg)), newest last
    step: jnp.ndarray  # (N,) int, policy steps into the episode
    total_steps: jnp.ndarray  # () int
    shared_xi: jnp.ndarray  # (D,) temporal DR's design
    reward: jnp.ndarray  # (N,)
    terms: dict  # name -> (N,) scaled reward terms of the last step
    done: jnp.ndarray  # (N,) bool
    truncated: jnp.ndarray  # (N,) bool
    # (N,) bool, the episode's end says nothing against its level: a temporal-DR design change
    # ended it (a time-out), or it began part-way (a staggered first episode, BatchedEnv.reset)
    cut: jnp.ndarray
    pushed: jnp.ndarray  # (N,) bool, pushed at this step (DR pushes)
    success_hold: jnp.ndarray  # (N,) s the success condition has held without a break
    succeeded: jnp.ndarray  # (N,) bool, this episode cleared its obstacle (latched)
    last_success: jnp.ndarray  # (N,) bool, the last finished episode per world succeeded
    episode_return: jnp.ndarray  # (N,) running sum of reward
    last_return: jnp.ndarray  # (N,) return of the last finished episode per world
    last_length: jnp.ndarray  # (N,) its length in steps
    last_progress: jnp.ndarray  # (N,) its distance along the track (m)
    points: jnp.ndarray  # (N, P, 3) body sample points after the last step (P = 0: soft terms off)
    episode_penetration: jnp.ndarray  # (N, 2) sums of the penetration (depth, volume) terms over the episode
    last_penetration: jnp.ndarray  # (N, 2) the last finished episode's sums per metre of obstacle passed
    depth: DepthStream  # the head camera's recent frames (h = w = 0 without a camera)
    ftg: ftg.FTGState  # the foot trajectory generator's phases (action_space "ftg"; unused otherwise)


# ---------------------------------------------------------------------------------------------
# Rigid-body helpers


def quat_rotate_inverse(q: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
    """R(q)^T v for quaternions q (..., 4) as (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    return v * (2 * w**2 - 1) - 2 * w * jnp.cross(u, v) + 2 * u * jnp.sum(u * v, axis=-1, keepdims=True)


def yaw_of(q: jnp.ndarray) -> jnp.ndarray:
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def roll_pitch(q: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Roll and pitch (rad, ZYX Euler angles) of quaternions (..., 4) as (w, x, y, z)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def wrap_angle(a):
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


@struct.dataclass
class GeneLayout:
    """What the env needs to draw, read and observe the genes of a modular world, D = 6N of them
    (front then hind, physics.world.design_dim): constants of the robot and its ModularConfig."""

    bounds: jnp.ndarray  # (2, D) [low, high] gene_bounds in float32, each rounded inwards
    nominal: jnp.ndarray  # (D,) default_genes: the base robot's legs
    lengths: jnp.ndarray  # (2, 2) base_lengths
    n_thigh: int = struct.field(pytree_node=False, default=1)

    @staticmethod
    def of(robot: Quadruped, cfg: ModularConfig) -> GeneLayout:
        bounds = modular.gene_bounds(robot, cfg).reshape(2, -1)
        inward = bounds.astype(np.float32)  # a float32 gene at a rounded bound would fail validate_genes
        inward[0] = np.where(inward[0] < bounds[0], np.nextafter(inward[0], np.float32(np.inf)), inward[0])
        inward[1] = np.where(inward[1] > bounds[1], np.nextafter(inward[1], np.float32(-np.inf)), inward[1])
        return GeneLayout(jnp.asarray(inward), jnp.asarray(modular.default_genes(robot, cfg).ravel(), jnp.float32),
                          jnp.asarray(modular.base_lengths(robot), jnp.float32), cfg.thigh_segments)

    @property
    def dim(self) -> int:
        return self.bounds.shape[1]

    def xi(self, genes: jnp.ndarray) -> jnp.ndarray:
        """(..., 4) physics.modular.effective_xi of genes (..., D)."""
        return modular.effective_xi(genes, self.lengths, self.n_thigh)

    def observe(self, genes: jnp.ndarray) -> jnp.ndarray:
        """(..., D) physics.modular.normalised_genes: every gene on [-1, 1] across its bounds."""
        return modular.normalised_genes(genes, self.bounds)

    def clip(self, genes: jnp.ndarray) -> jnp.ndarray:
        """genes (..., D) within the bounds (a design given in float64 may round out of them)."""
        return jnp.clip(genes, self.bounds[0], self.bounds[1])

    def uniform(self, key, shape: tuple[int, ...]) -> jnp.ndarray:
        """(*shape, D) genes drawn uniformly within the bounds, each independently."""
        drawn = jax.random.uniform(key, (*shape, self.dim), minval=self.bounds[0], maxval=self.bounds[1])
        return self.clip(drawn)


@struct.dataclass
class Statics:
    """Per-robot constants the pure functions need (arrays, so they trace as constants)."""

    default_pose: jnp.ndarray  # (J,)
    joint_qpos: jnp.ndarray  # (J,) int
    joint_dof: jnp.ndarray  # (J,) int
    eta_coeffs: jnp.ndarray  # (4,)
    points: BodyPoints  # body sample points for the soft-dynamics terms (empty when off)
    genes: GeneLayout | None = None  # modular worlds: their genes' bounds and meaning; None: designs are xi


def design_xi(st: Statics, design: jnp.ndarray) -> jnp.ndarray:
    """(N, 4) the leg scales of designs (N, D): xi itself, or modular genes' effective xi (each
    pair's total thigh and shank length over the base's, what the PD gains' eta reads)."""
    return design if st.genes is None else st.genes.xi(design)


def design_observation(st: Statics, design: jnp.ndarray) -> jnp.ndarray:
    """(N, D) the `design` group: xi as it is (about 1), or modular genes normalised to [-1, 1]
    across their bounds (lengths in m, bends in rad and stiffnesses in N m/rad share no scale)."""
    return design if st.genes is None else st.genes.observe(design)


def base_kinematics(frame: Frame):
    q = frame.qpos[:, 3:7]
    lin_vel = quat_rotate_inverse(q, frame.qvel[:, 0:3])
    ang_vel = frame.qvel[:, 3:6]  # free-joint angular velocity is already in the base frame
    gravity = quat_rotate_inverse(q, jnp.broadcast_to(jnp.array([0.0, 0.0, -1.0]), lin_vel.shape))
    return lin_vel, ang_vel, gravity


def proprio_dim(cfg: EnvConfig) -> int:
    return 3 + 3 + 12 + 12 + cfg.action_dim + 3


def proprioception(cfg: EnvConfig, st: Statics, frame: Frame, action, command) -> jnp.ndarray:
    """(N, proprio_dim(cfg)): ang vel, gravity, joint pos - default, joint vel, last action (A), command."""
    _, ang_vel, gravity = base_kinematics(frame)
    q = frame.qpos[:, st.joint_qpos] - st.default_pose
    qd = frame.qvel[:, st.joint_dof]
    cmd = command * jnp.array([2.0, 2.0, 0.25])
    return jnp.concatenate([ang_vel * 0.25, gravity, q, qd * 0.05, action, cmd], axis=1)


def observe(cfg: EnvConfig, st: Statics, state: EnvState) -> dict[str, jnp.ndarray]:
    """Named observation groups, each (N, dim)."""
    frame = state.frame
    lin_vel, _, _ = base_kinematics(frame)
    xi = design_xi(st, state.xi)  # (N, 4) leg scales, also of modular legs
    eta = ((st.eta_coeffs[0] * xi + st.eta_coeffs[1]) * xi + st.eta_coeffs[2]) * xi + st.eta_coeffs[3]
    privileged = jnp.concatenate(
        [state.added_mass[:, None], state.com_offset * 10.0, xi, state.friction[:, None], eta], axis=1
    )
    heights = jnp.clip(frame.qpos[:, 2:3] - 0.3 - frame.heights, -1.0, 1.0)
    goal_rel = state.goal - frame.qpos[:, :2]
    yaw = yaw_of(frame.qpos[:, 3:7])
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    goal_base = jnp.stack([c * goal_rel[:, 0] + s * goal_rel[:, 1], -s * goal_rel[:, 0] + c * goal_rel[:, 1]], axis=1)
    to_obstacle = state.origin[:, 0] + state.start - frame.qpos[:, 0]
    optional = {}  # groups of options that are on
    if cfg.action_space == "ftg":  # seed 002 Table II: the generator's phases and frequencies
        optional["ftg"] = ftg.observation(cfg.ftg, state.ftg)
    if cfg.depth is not None:  # the frame at least the camera latency old, flattened
        image = depth_camera.observe(state.depth, state.step * (cfg.options.timestep * cfg.substeps))
        optional["depth"] = image.reshape(image.shape[0], -1)
    return optional | {
        "proprio": state.history[:, -1],
        "explicit_privileged": lin_vel * 2.0,
        "privileged": privileged,
        "height_scan": heights,
        "history": state.history.reshape(state.history.shape[0], -1),
        "design": design_observation(st, state.xi),  # the design: known to the controller of a built robot
        # Teacher inputs of the parkour study: goal, obstacle type, size, distance to it.
        "obstacle": obstacle_group(goal_base, state.obstacle, state.size, to_obstacle, cfg.perception_m),
        "track": track_group(lateral_offset(frame, state.origin), yaw),
    }


TRACK_SEEN_M = 1.0  # m: the track group's lateral offset is clipped to this


def lateral_offset(frame: Frame, origin) -> jnp.ndarray:
    """(N,) m: the base's offset from its track's centre line (world +y from the track origin
    (N, 2)); the obstacles are centred on the line."""
    return frame.qpos[:, 1] - origin[:, 1]


def track_group(lateral, yaw) -> jnp.ndarray:
    """(N, 2): where the robot is on its track - the base's offset from the centre line (m, world
    +y; the obstacles are centred on it: a slit's walls stand at +-size/2) and its yaw (rad).
    Robot Parkour Learning's teachers read both (side-wall distances and base pose); without
    them the offset is not observable (the goal vector mixes it with the yaw) and no reward can
    keep a robot centred in a slit."""
    return jnp.stack([jnp.clip(lateral, -TRACK_SEEN_M, TRACK_SEEN_M), yaw], axis=1)


GOAL_SEEN_M = 12.0  # m: the obstacle group's goal vector is clipped to this length


def obstacle_group(goal_base, kind, size, to_obstacle, perception_m: float | None) -> jnp.ndarray:
    """(N, 2 + len(Obstacle) + 2): the goal in the base frame / 5 m, then what the robot knows of
    its obstacle - type one-hot, size (m), distance to its near edge / 5 m - all zero while the
    near edge is more than perception_m ahead (seed 001's perception range; None: always known)."""
    known = jnp.ones_like(to_obstacle) if perception_m is None else (to_obstacle <= perception_m).astype(jnp.float32)
    # flat ground has no near edge: its distance would be the unused obstacle start, noise
    to_obstacle = jnp.where(kind == int(Obstacle.FLAT), 0.0, to_obstacle)
    what = jnp.concatenate([jax.nn.one_hot(kind, len(Obstacle)), size[:, None], to_obstacle[:, None] / 5.0], axis=1)
    # the waypoint of flat ground is out of reach (100 m); seen no further than an obstacle
    # task's ever is at its spawn (<= 2.5 + 1.0 + 8 m), so both read on one scale
    far = jnp.linalg.norm(goal_base, axis=1, keepdims=True)
    goal_base = goal_base * jnp.minimum(1.0, GOAL_SEEN_M / jnp.maximum(far, 1e-6))
    return jnp.concatenate([goal_base / 5.0, what * known[:, None]], axis=1)
