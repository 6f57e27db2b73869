"""Batched locomotion / parkour env over BatchedSim: pure transition functions on explicit state.

    env = BatchedEnv(EnvConfig(...))
    state = env.reset(key)                 # EnvState pytree
    obs = env.observe(state)               # dict of named observation groups, each (N, dim)
    state = env.step(state, action)        # action (N, 12) in [-clip, clip]; state.reward, .done

Everything after the physics (rewards, terminations, observations, curriculum, resampling of
designs at reset) is a jitted pure function of EnvState and the simulator's output frame. The
only side effect is the simulator itself, whose per-world designs/terrains are always the ones
recorded in the state (xi, terrain, physics fields).

Conventions: N worlds, J = 12 joints in canonical order (FL, FR, HL, HR x hip, thigh, knee),
policy dt = substeps * timestep. `done` = terminated or truncated; `truncated` = time-out only
(bootstrap the value there); after a done the state already holds the reset world.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from physics import rewards
from physics.mjcf import SimOptions
from physics.robots import get as get_robot
from physics.scene import SceneConfig
from physics.sim import BatchedSim, ScanConfig
from physics.terrain import Obstacle, ObstacleRanges, TerrainParams, obstacle_size
from physics.world import PhysicsParams, WorldSpec

TASK_OBSTACLES = {
    "walk": (Obstacle.FLAT,),
    "long_jump": (Obstacle.GAP,),
    "high_jump": (Obstacle.BOX,),
    "multi": (Obstacle.GAP, Obstacle.BOX),
    "leap": (Obstacle.GAP,),
    "climb": (Obstacle.BOX,),
    "crawl": (Obstacle.BAR,),
    "tilt": (Obstacle.SLIT,),
    "stairs": (Obstacle.STAIRS,),
    "run": (Obstacle.FLAT,),
}


@dataclasses.dataclass(frozen=True)
class CommandRanges:
    """Uniform ranges of the commands sampled at reset (walk); parkour tasks use vx only."""

    vx: tuple[float, float] = (0.0, 1.0)
    vy: tuple[float, float] = (-0.3, 0.3)
    yaw: tuple[float, float] = (-0.5, 0.5)


@dataclasses.dataclass(frozen=True)
class DomainRandomization:
    """Seed 000 Table 1: spatial (each world its own xi, resampled at reset), temporal (one xi
    for all worlds, redrawn every `temporal_period` policy steps with all worlds reset), none."""

    mode: Literal["spatial", "temporal", "none"] = "spatial"
    xi_low: float = 0.6
    xi_high: float = 1.4
    fixed_xi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # the design when mode == none
    temporal_period: int = 250
    friction: tuple[float, float] | None = (0.6, 1.25)  # None: off
    added_mass: tuple[float, float] | None = (-0.5, 1.5)  # kg on the base
    com_offset: float = 0.0  # m, uniform per axis
    push_interval_s: float = 0.0  # 0: no pushes
    push_velocity: float = 0.5  # m/s, uniform per horizontal axis


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """legged_gym-style terrain curriculum: promote a world that went far, demote one that did not."""

    enabled: bool = True
    levels: int = 5  # walk on the rough layout: level 0 flat, k >= 1 heightfield k-1
    init_max_level: int = 0
    promote_distance: float = 4.0  # m walked (walk)
    demote_fraction: float = 0.5  # of the commanded distance (walk)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    task: str = "walk"
    robot: str = "lite3"
    scene: SceneConfig = SceneConfig(layout="flat")
    nworld: int = 1024
    substeps: int = 4  # 50 Hz policy over 200 Hz PD
    episode_s: float = 20.0
    action_clip: float = 5.0
    commands: CommandRanges = CommandRanges()
    dr: DomainRandomization = DomainRandomization()
    curriculum: CurriculumConfig = CurriculumConfig()
    obstacles: ObstacleRanges = ObstacleRanges()
    obstacle_start: tuple[float, float] = (1.5, 2.5)  # m ahead of the spawn
    difficulty: float | None = None  # fixes obstacle difficulty (eval, fine-tune); None: from level
    scan: ScanConfig = ScanConfig()
    history: int = 5  # proprioceptive frames kept
    rewards: rewards.RewardScales = rewards.RewardScales()
    options: SimOptions = SimOptions()
    device: str = "cpu"
    nshards: int | None = None
    seed: int = 0


PROPRIO_DIM = 3 + 3 + 12 + 12 + 12 + 3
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


@struct.dataclass
class EnvState:
    key: jnp.ndarray
    frame: Frame
    xi: jnp.ndarray  # (N, 4)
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
    action: jnp.ndarray  # (N, J) last action
    prev_action: jnp.ndarray  # (N, J)
    prev_joint_vel: jnp.ndarray  # (N, J)
    prev_foot_pos: jnp.ndarray  # (N, 4, 3)
    air_time: jnp.ndarray  # (N, 4)
    history: jnp.ndarray  # (N, H, PROPRIO_DIM), newest last
    step: jnp.ndarray  # (N,) int, policy steps into the episode
    total_steps: jnp.ndarray  # () int
    shared_xi: jnp.ndarray  # (4,) temporal DR's design
    reward: jnp.ndarray  # (N,)
    terms: dict  # name -> (N,) scaled reward terms of the last step
    done: jnp.ndarray  # (N,) bool
    truncated: jnp.ndarray  # (N,) bool
    episode_return: jnp.ndarray  # (N,) running sum of reward
    last_return: jnp.ndarray  # (N,) return of the last finished episode per world
    last_length: jnp.ndarray  # (N,) its length in steps
    last_progress: jnp.ndarray  # (N,) its distance along the track (m)


# ---------------------------------------------------------------------------------------------
# Rigid-body helpers


def quat_rotate_inverse(q: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
    """R(q)^T v for quaternions q (..., 4) as (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    return v * (2 * w**2 - 1) - 2 * w * jnp.cross(u, v) + 2 * u * jnp.sum(u * v, axis=-1, keepdims=True)


def yaw_of(q: jnp.ndarray) -> jnp.ndarray:
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def wrap_angle(a):
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


# ---------------------------------------------------------------------------------------------
# Pure functions of (config, state)


@struct.dataclass
class Statics:
    """Per-robot constants the pure functions need (arrays, so they trace as constants)."""

    default_pose: jnp.ndarray  # (J,)
    joint_qpos: jnp.ndarray  # (J,) int
    joint_dof: jnp.ndarray  # (J,) int
    eta_coeffs: jnp.ndarray  # (4,)


def _base_kinematics(frame: Frame):
    q = frame.qpos[:, 3:7]
    lin_vel = quat_rotate_inverse(q, frame.qvel[:, 0:3])
    ang_vel = frame.qvel[:, 3:6]  # free-joint angular velocity is already in the base frame
    gravity = quat_rotate_inverse(q, jnp.broadcast_to(jnp.array([0.0, 0.0, -1.0]), lin_vel.shape))
    return lin_vel, ang_vel, gravity


def proprioception(cfg: EnvConfig, st: Statics, frame: Frame, action, command) -> jnp.ndarray:
    """(N, PROPRIO_DIM): ang vel, gravity, joint pos - default, joint vel, last action, command."""
    _, ang_vel, gravity = _base_kinematics(frame)
    q = frame.qpos[:, st.joint_qpos] - st.default_pose
    qd = frame.qvel[:, st.joint_dof]
    cmd = command * jnp.array([2.0, 2.0, 0.25])
    return jnp.concatenate([ang_vel * 0.25, gravity, q, qd * 0.05, action, cmd], axis=1)


def observe(cfg: EnvConfig, st: Statics, state: EnvState) -> dict[str, jnp.ndarray]:
    """Named observation groups, each (N, dim)."""
    frame = state.frame
    lin_vel, _, _ = _base_kinematics(frame)
    eta = ((st.eta_coeffs[0] * state.xi + st.eta_coeffs[1]) * state.xi + st.eta_coeffs[2]) * state.xi + st.eta_coeffs[3]
    privileged = jnp.concatenate(
        [state.added_mass[:, None], state.com_offset * 10.0, state.xi, state.friction[:, None], eta], axis=1
    )
    heights = jnp.clip(frame.qpos[:, 2:3] - 0.3 - frame.heights, -1.0, 1.0)
    goal_rel = state.goal - frame.qpos[:, :2]
    yaw = yaw_of(frame.qpos[:, 3:7])
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    goal_base = jnp.stack([c * goal_rel[:, 0] + s * goal_rel[:, 1], -s * goal_rel[:, 0] + c * goal_rel[:, 1]], axis=1)
    obstacle = jax.nn.one_hot(state.obstacle, len(Obstacle))
    to_obstacle = (state.origin[:, 0] + state.start - frame.qpos[:, 0])[:, None]
    return {
        "proprio": state.history[:, -1],
        "explicit_privileged": lin_vel * 2.0,
        "privileged": privileged,
        "height_scan": heights,
        "history": state.history.reshape(state.history.shape[0], -1),
        # Teacher inputs of the parkour study: goal, obstacle type, size, distance to it.
        "obstacle": jnp.concatenate([goal_base / 5.0, obstacle, state.size[:, None], to_obstacle / 5.0], axis=1),
    }


def _transition(cfg: EnvConfig, st: Statics, dt: float, max_steps: int, state: EnvState, frame: Frame, action):
    """Reward, termination and bookkeeping of one policy step (before any reset)."""
    lin_vel, ang_vel, gravity = _base_kinematics(frame)
    joint_vel = frame.qvel[:, st.joint_dof]
    contact = frame.contact[:, :4] > 0.5
    was_contact = state.air_time == 0.0
    first_contact = contact & ~was_contact
    air_time = jnp.where(contact, 0.0, state.air_time + dt)
    air_before = state.air_time + dt
    ground = frame.foot_ground[..., 0]
    clearance = frame.foot_pos[..., 2] - ground
    foot_speed = jnp.linalg.norm((frame.foot_pos - state.prev_foot_pos)[..., :2], axis=-1) / dt
    edge = (frame.foot_ground.max(-1) - frame.foot_ground.min(-1)) > 0.04
    body_contacts = jnp.sum(frame.contact[:, 5:], axis=1)  # thighs and shanks

    base = frame.qpos[:, 0:3]
    # ground under the robot: the lowest of the four feet's ground heights, so a box ahead or
    # a foot already on a platform never counts as the base being low
    base_ground = ground.min(axis=1)
    fell = (
        (gravity[:, 2] > -0.5)
        | (frame.contact[:, 4] > 0.5)  # base touches the world
        | (base[:, 2] < -0.25)  # into a pit
        | (base[:, 2] - base_ground < 0.08)
    )
    step = state.step + 1
    timeout = step >= max_steps
    terminated = fell
    truncated = timeout & ~fell

    goal_vec = state.goal - base[:, :2]
    goal_dir = goal_vec / jnp.maximum(jnp.linalg.norm(goal_vec, axis=1, keepdims=True), 1e-6)
    heading_error = wrap_angle(jnp.arctan2(goal_dir[:, 1], goal_dir[:, 0]) - yaw_of(frame.qpos[:, 3:7]))

    t = rewards.Transition(
        command=state.command,
        lin_vel=lin_vel,
        ang_vel=ang_vel,
        gravity=gravity,
        joint_vel=joint_vel,
        joint_acc=(joint_vel - state.prev_joint_vel) / dt,
        torque=frame.torque,
        action=action,
        prev_action=state.action,
        foot_contact=contact,
        first_contact=first_contact,
        air_time=jnp.where(first_contact, air_before, 0.0),
        foot_clearance=clearance,
        foot_speed_xy=foot_speed,
        foot_on_edge=edge & contact,
        body_contacts=body_contacts,
        goal_dir=goal_dir,
        world_vel_xy=frame.qvel[:, 0:2],
        heading_error=heading_error,
        terminated=terminated,
    )
    reward, terms = rewards.compute(t, cfg.rewards, dt)
    proprio = proprioception(cfg, st, frame, action, state.command)
    history = jnp.concatenate([state.history[:, 1:], proprio[:, None]], axis=1)
    done = terminated | timeout
    episode_return = state.episode_return + reward
    progress = base[:, 0] - state.origin[:, 0]
    return state.replace(
        frame=frame,
        action=action,
        prev_action=state.action,
        prev_joint_vel=joint_vel,
        prev_foot_pos=frame.foot_pos,
        air_time=air_time,
        history=history,
        step=step,
        total_steps=state.total_steps + 1,
        reward=reward,
        terms=terms,
        done=done,
        truncated=truncated,
        episode_return=episode_return,
        last_return=jnp.where(done, episode_return, state.last_return),
        last_length=jnp.where(done, step, state.last_length),
        last_progress=jnp.where(done, progress, state.last_progress),
    )


def _uniform(key, shape, lo_hi):
    return jax.random.uniform(key, shape, minval=lo_hi[0], maxval=lo_hi[1])


def _sample(cfg: EnvConfig, key, n: int, level, shared_xi):
    """New world parameters for all n worlds (the caller keeps them only where a world resets)."""
    ks = jax.random.split(key, 12)
    dr = cfg.dr
    if dr.mode == "spatial":
        xi = _uniform(ks[0], (n, 4), (dr.xi_low, dr.xi_high))
    elif dr.mode == "temporal":
        xi = jnp.broadcast_to(shared_xi, (n, 4))
    else:
        xi = jnp.broadcast_to(jnp.asarray(dr.fixed_xi, jnp.float32), (n, 4))
    kinds = jnp.asarray([int(k) for k in TASK_OBSTACLES[cfg.task]])
    obstacle = kinds[jax.random.randint(ks[1], (n,), 0, len(kinds))]
    levels = max(cfg.curriculum.levels, 2)
    if cfg.difficulty is not None:  # fixed difficulty (fine-tuning, evaluation) overrides the level
        level = jnp.full((n,), round(cfg.difficulty * (levels - 1)), jnp.int32)
    difficulty = level / (levels - 1)
    start = _uniform(ks[2], (n,), cfg.obstacle_start)
    if cfg.scene.layout == "rough":
        rough = jnp.where(level > 0, jnp.minimum(level - 1, len(cfg.scene.heightfields) - 1), -1)
    else:
        rough = jnp.full((n,), -1)
    friction = _uniform(ks[3], (n,), dr.friction) if dr.friction else jnp.ones(n)
    added_mass = _uniform(ks[4], (n,), dr.added_mass) if dr.added_mass else jnp.zeros(n)
    com = _uniform(ks[5], (n, 3), (-dr.com_offset, dr.com_offset)) if dr.com_offset else jnp.zeros((n, 3))
    c = cfg.commands
    command = jnp.stack([_uniform(ks[6], (n,), c.vx), _uniform(ks[7], (n,), c.vy), _uniform(ks[8], (n,), c.yaw)], 1)
    parkour = cfg.task != "walk"
    if parkour:
        command = command.at[:, 1:].set(0.0)
    joint_noise = _uniform(ks[9], (n, 12), (-0.1, 0.1))
    return dict(xi=xi, obstacle=obstacle, difficulty=difficulty, start=start, rough=rough, friction=friction,
                added_mass=added_mass, com_offset=com, command=command, joint_noise=joint_noise)


def _next_level(cfg: EnvConfig, state: EnvState, mask):
    """Curriculum update for worlds in `mask` that just finished an episode."""
    if not cfg.curriculum.enabled or cfg.difficulty is not None:
        return state.level
    cur = cfg.curriculum
    base = state.frame.qpos[:, :2]
    if cfg.task == "walk":
        walked = jnp.linalg.norm(base - state.origin, axis=1)
        target = jnp.linalg.norm(state.command[:, :2], axis=1) * cfg.episode_s
        up = walked > cur.promote_distance
        down = (walked < cur.demote_fraction * target) & ~up
    else:
        up = crossed(state, base[:, 0])
        down = base[:, 0] < state.origin[:, 0] + state.start
    level = state.level + up.astype(jnp.int32) - down.astype(jnp.int32)
    level = jnp.clip(level, 0, cur.levels - 1)
    return jnp.where(mask, level, state.level)


def obstacle_sizes(cfg: EnvConfig) -> dict[str, float]:
    """{obstacle kind: size in m} at the config's fixed difficulty (1 when it follows levels)."""
    d = 1.0 if cfg.difficulty is None else cfg.difficulty
    kinds = [k for k in TASK_OBSTACLES[cfg.task] if k != Obstacle.FLAT]
    return {k.name.lower(): round(float(obstacle_size(int(k), d, cfg.obstacles)), 4) for k in kinds}


GOAL_AHEAD = 8.0  # m past the obstacle: the waypoint of obstacle tasks stays ahead all episode


def crossed(state: EnvState, base_x) -> jnp.ndarray:
    """(N,) bool: the robot got past its obstacle (gap: 1 m beyond the far edge; box: 1 m onto
    the 1.5 m platform; others: 2 m past the start)."""
    rel = base_x - state.origin[:, 0]
    beyond = jnp.where(state.obstacle == int(Obstacle.GAP), state.size + 1.0,
                       jnp.where(state.obstacle == int(Obstacle.BOX), 1.0, 2.0))
    return rel > state.start + beyond


def _assemble(cfg: EnvConfig, st: Statics, state: EnvState, new: dict, size, mask, level, frame: Frame) -> EnvState:
    """State of the worlds in `mask` after their respawn (the new frame); the others unchanged."""
    n = mask.shape[0]
    pick = lambda a, b: jnp.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
    origin = frame.qpos[:, :2]
    ahead = 100.0 if cfg.task == "walk" else new["start"] + size + GOAL_AHEAD
    goal = origin + jnp.stack([jnp.broadcast_to(ahead, (n,)), jnp.zeros(n)], 1)
    zero_action = jnp.zeros((n, 12))
    proprio = proprioception(cfg, st, frame, zero_action, new["command"])
    history = jnp.broadcast_to(proprio[:, None], state.history.shape)
    return state.replace(
        frame=frame,
        xi=pick(new["xi"], state.xi),
        level=level,
        obstacle=pick(new["obstacle"], state.obstacle),
        size=pick(size, state.size),
        start=pick(new["start"], state.start),
        rough=pick(new["rough"], state.rough),
        friction=pick(new["friction"], state.friction),
        added_mass=pick(new["added_mass"], state.added_mass),
        com_offset=pick(new["com_offset"], state.com_offset),
        command=pick(new["command"], state.command),
        origin=pick(origin, state.origin),
        goal=pick(goal, state.goal),
        action=pick(zero_action, state.action),
        prev_action=pick(zero_action, state.prev_action),
        prev_joint_vel=pick(jnp.zeros((n, 12)), state.prev_joint_vel),
        prev_foot_pos=pick(frame.foot_pos, state.prev_foot_pos),
        air_time=pick(jnp.zeros((n, 4)), state.air_time),
        history=pick(history, state.history),
        step=pick(jnp.zeros(n, jnp.int32), state.step),
        episode_return=pick(jnp.zeros(n), state.episode_return),
    )


class BatchedEnv:
    """Owns the simulator; every method maps explicit state to new state."""

    def __init__(self, cfg: EnvConfig):
        if cfg.task not in TASK_OBSTACLES:
            raise KeyError(f"unknown task {cfg.task!r}; known tasks: {sorted(TASK_OBSTACLES)}")
        if cfg.task != "walk" and cfg.scene.layout != "parkour":
            raise ValueError(f"task {cfg.task!r} needs scene layout 'parkour', got {cfg.scene.layout!r}")
        self.cfg = cfg
        robot = get_robot(cfg.robot)
        self.world = WorldSpec(robot, cfg.scene, cfg.options)
        self.sim = BatchedSim(self.world, cfg.nworld, cfg.scan, cfg.nshards, cfg.device)
        idx = self.sim.index
        self.statics = Statics(
            default_pose=jnp.asarray(np.tile(robot.default_pose, 4), jnp.float32),
            joint_qpos=jnp.asarray(idx.joint_qpos),
            joint_dof=jnp.asarray(idx.joint_dof),
            eta_coeffs=jnp.asarray(robot.eta_coeffs, jnp.float32),
        )
        self.default_pose = np.tile(robot.default_pose, 4).astype(np.float32)
        self.action_scale = robot.action_scale
        self.joint_low, self.joint_high = idx.joint_lower.astype(np.float32), idx.joint_upper.astype(np.float32)
        self.dt = cfg.options.timestep * cfg.substeps
        self.max_steps = int(round(cfg.episode_s / self.dt))
        self.obs_dims = {
            "proprio": PROPRIO_DIM,
            "explicit_privileged": 3,
            "privileged": PRIVILEGED_DIM,
            "height_scan": len(cfg.scan.points()),
            "history": PROPRIO_DIM * cfg.history,
            "obstacle": 2 + len(Obstacle) + 2,
        }
        self._transition = jax.jit(functools.partial(_transition, cfg, self.statics, self.dt, self.max_steps))
        self._observe = jax.jit(functools.partial(observe, cfg, self.statics))
        self._sample = jax.jit(functools.partial(_sample, cfg), static_argnums=(1,))
        self._next_level = jax.jit(functools.partial(_next_level, cfg))
        self._assemble = jax.jit(functools.partial(_assemble, cfg, self.statics))

    # -- public API -----------------------------------------------------------------------
    def reset(self, key, levels=None) -> EnvState:
        """Fresh episodes in every world; `levels` (N,) restores curriculum levels (resume)."""
        n, cfg = self.cfg.nworld, self.cfg
        key, k_level, k_xi, k_sample = jax.random.split(key, 4)
        if levels is not None:
            level = jnp.asarray(levels, jnp.int32).reshape(n)
        else:
            level = jax.random.randint(k_level, (n,), 0, cfg.curriculum.init_max_level + 1)
        shared_xi = jax.random.uniform(k_xi, (4,), minval=cfg.dr.xi_low, maxval=cfg.dr.xi_high)
        zeros = jnp.zeros((n,))
        state = EnvState(
            key=key,
            frame=self._frame(),
            xi=jnp.ones((n, 4)),
            level=level,
            obstacle=jnp.zeros(n, jnp.int32),
            size=zeros,
            start=zeros,
            rough=jnp.full(n, -1),
            friction=jnp.ones(n),
            added_mass=zeros,
            com_offset=jnp.zeros((n, 3)),
            command=jnp.zeros((n, 3)),
            origin=jnp.zeros((n, 2)),
            goal=jnp.zeros((n, 2)),
            action=jnp.zeros((n, 12)),
            prev_action=jnp.zeros((n, 12)),
            prev_joint_vel=jnp.zeros((n, 12)),
            prev_foot_pos=jnp.zeros((n, 4, 3)),
            air_time=jnp.zeros((n, 4)),
            history=jnp.zeros((n, cfg.history, PROPRIO_DIM)),
            step=jnp.zeros(n, jnp.int32),
            total_steps=jnp.zeros((), jnp.int32),
            shared_xi=shared_xi,
            reward=zeros,
            terms={k: zeros for k in cfg.rewards.active()},
            done=jnp.ones(n, bool),
            truncated=jnp.zeros(n, bool),
            episode_return=zeros,
            last_return=zeros,
            last_length=jnp.zeros(n, jnp.int32),
            last_progress=zeros,
        )
        return self._reset_worlds(state, np.arange(n), k_sample, update_curriculum=False)

    def observe(self, state: EnvState) -> dict[str, jnp.ndarray]:
        return self._observe(state)

    def targets(self, action) -> np.ndarray:
        """Joint position targets q* = default + scale * clip(action), within the joint range."""
        a = np.clip(np.asarray(action, np.float32), -self.cfg.action_clip, self.cfg.action_clip)
        return np.clip(self.default_pose + self.action_scale * a, self.joint_low, self.joint_high)

    def step(self, state: EnvState, action) -> EnvState:
        action = jnp.clip(jnp.asarray(action, jnp.float32), -self.cfg.action_clip, self.cfg.action_clip)
        self.sim.buf["ctrl"][:] = self.targets(action)
        self.sim.step(self.cfg.substeps)
        state = self._transition(state, self._frame(), action)
        done = np.asarray(state.done)
        temporal = self.cfg.dr.mode == "temporal" and int(state.total_steps) % self.cfg.dr.temporal_period == 0
        if temporal:  # a new shared design: every world restarts with it
            key, sub = jax.random.split(state.key)
            shared = jax.random.uniform(sub, (4,), minval=self.cfg.dr.xi_low, maxval=self.cfg.dr.xi_high)
            state = state.replace(key=key, shared_xi=shared)
            done = np.ones_like(done)
        ids = np.flatnonzero(done)
        if ids.size:
            key, sub = jax.random.split(state.key)
            state = self._reset_worlds(state.replace(key=key), ids, sub)
        elif self.cfg.dr.push_interval_s > 0:
            state = self._maybe_push(state)
        return state

    def close(self) -> None:
        self.sim.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- internals ------------------------------------------------------------------------
    def _frame(self) -> Frame:
        b = self.sim.buf
        return Frame(*(jnp.asarray(b[k]) for k in ("qpos", "qvel", "foot_pos", "contact", "torque", "heights", "foot_ground")))

    def _reset_worlds(self, state: EnvState, ids: np.ndarray, key, update_curriculum: bool = True) -> EnvState:
        n, cfg = self.cfg.nworld, self.cfg
        mask_np = np.zeros(n, bool)
        mask_np[ids] = True
        mask = jnp.asarray(mask_np)
        level = self._next_level(state, mask) if update_curriculum else state.level
        new = self._sample(key, n, level, state.shared_xi)
        size = jnp.asarray(obstacle_size(np.asarray(new["obstacle"]), np.asarray(new["difficulty"]), cfg.obstacles), jnp.float32)
        xi = np.asarray(new["xi"])[ids]
        terrain = TerrainParams(
            obstacle=np.asarray(new["obstacle"])[ids],
            size=np.asarray(size)[ids],
            start=np.asarray(new["start"])[ids],
            rough=np.asarray(new["rough"])[ids],
        )
        physics = [
            PhysicsParams(float(f), float(m), tuple(float(v) for v in c))
            for f, m, c in zip(np.asarray(new["friction"])[ids], np.asarray(new["added_mass"])[ids], np.asarray(new["com_offset"])[ids])
        ]
        self.sim.respawn(ids, xi, terrain, physics, np.asarray(new["joint_noise"])[ids])
        return self._assemble(state, new, size, mask, level, self._frame())

    def _maybe_push(self, state: EnvState) -> EnvState:
        period = max(1, int(round(self.cfg.dr.push_interval_s / self.dt)))
        due = np.flatnonzero((np.asarray(state.step) % period) == 0)
        if due.size == 0:
            return state
        rng = np.random.default_rng(int(state.total_steps))
        b = self.sim.buf
        b["reset_qpos"][due] = b["qpos"][due]
        b["reset_qvel"][due] = b["qvel"][due]
        b["reset_qvel"][due, 0:2] += rng.uniform(-1, 1, (due.size, 2)) * self.cfg.dr.push_velocity
        self.sim.set_state(due)
        return state.replace(frame=self._frame())
