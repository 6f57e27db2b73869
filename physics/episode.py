"""One policy step's bookkeeping and the respawn of worlds, as pure functions of (config,
state, simulator frame): rewards, terminations, curriculum levels, resampled designs and
terrains, the waypoint. physics.env.BatchedEnv jits them and drives the simulator.

Conventions: `done` = terminated or truncated; `truncated` = time-out only (bootstrap the value
there).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from physics import rewards
from physics.env_config import TASK_OBSTACLES, EnvConfig
from physics.env_state import EnvState, Frame, Statics, base_kinematics, proprioception, wrap_angle, yaw_of
from physics.terrain import Obstacle, obstacle_size

def transition(cfg: EnvConfig, st: Statics, dt: float, max_steps: int, state: EnvState, frame: Frame, action):
    """Reward, termination and bookkeeping of one policy step (before any reset)."""
    lin_vel, ang_vel, gravity = base_kinematics(frame)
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


def sample(cfg: EnvConfig, key, n: int, level, shared_xi):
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


def next_level(cfg: EnvConfig, state: EnvState, mask):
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
    else:  # a staircase on success: each world settles near the size it crosses half the time
        up = crossed(state, base[:, 0])
        down = ~up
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


def assemble(cfg: EnvConfig, st: Statics, state: EnvState, new: dict, size, mask, level, frame: Frame) -> EnvState:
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
