"""One policy step's bookkeeping and the respawn of worlds, as pure functions of (config,
state, simulator frame): rewards, terminations, curriculum levels, resampled designs and
terrains, the waypoint. physics.env.BatchedEnv jits them and drives the simulator.

Conventions: `done` = terminated or truncated; `truncated` = time-out only (bootstrap the value
there).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from physics import ftg, penetration, rewards
from physics.env_config import TASK_OBSTACLES, EnvConfig
from physics.env_state import (EnvState, Frame, Statics, base_kinematics, lateral_offset, proprioception, roll_pitch,
                               wrap_angle, yaw_of)
from physics.scene import PLATFORM_LENGTH
from physics.terrain import Obstacle, obstacle_size

# Obstacle success, the one definition (curriculum, training metrics, evaluation tables, search):
# the robot is on the far side of its obstacle, upright, for SUCCESS_HOLD_S without a break.
SUCCESS_HOLD_S = 0.5  # s; all four feet on the 1.5 m platform lasts ~0.7 s at 1.5 m/s, the top command
SUCCESS_UPRIGHT = -0.8  # gravity z in the base frame (tilt < 37 deg)
GAP_BASE_BEYOND = 0.3  # m past the far edge, every foot beyond it too
BOX_TOP_TOLERANCE = 0.02  # m: ground under each foot within this of the box top
PAST_END = 0.3  # m: the base past the far end of a bar or of the slit's walls
OTHER_BEYOND = 2.0  # m past the obstacle start (stairs)
RUN_SPEED_FRACTION = 0.75  # flat ground: of the commanded distance, by the time-out (issue 12's run target)


def on_far_side(kind, start, size, rel_x, feet_rel_x, feet_ground, feet_z, gravity_z,
                platform_length: float = PLATFORM_LENGTH, soft: bool = False):
    """(N,) bool: the success condition at one instant. kind, start, size (N,) of the world's
    obstacle, rel_x (N,) base x from the spawn, feet_rel_x / feet_ground / feet_z (N, 4) feet x
    from the spawn, ground height under them and their height, gravity_z (N,); the scene's
    platform length and softness. Gap: base GAP_BASE_BEYOND past the far edge and every foot
    beyond it; box: every foot over the top and up there (a soft box's top is also under the
    feet of a robot walking through it), or for a soft box, which cannot be stood on, across it
    like a gap (the penetration curriculum tells over from through); bar and slit: the base past
    a bar's or the slit walls' far end (PAST_END), stairs OTHER_BEYOND past the start; never on
    flat ground. Always upright."""
    def beyond(far):
        return (rel_x > far + GAP_BASE_BEYOND) & (feet_rel_x.min(axis=1) > far)

    across = beyond(start + size)
    feet_on_platform = (feet_rel_x.min(axis=1) > start) & (feet_rel_x.max(axis=1) < start + platform_length)
    top = size - BOX_TOP_TOLERANCE
    on_top = (feet_ground.min(axis=1) > top) & (feet_z.min(axis=1) > top) & feet_on_platform
    if soft:
        on_top = beyond(start + platform_length)
    crawled = (kind == int(Obstacle.BAR)) | (kind == int(Obstacle.SLIT))
    past = rel_x > start + jnp.where(crawled, penetration.extent(kind, size) + PAST_END, OTHER_BEYOND)
    there = jnp.where(kind == int(Obstacle.GAP), across,
                      jnp.where(kind == int(Obstacle.BOX), on_top, (kind != int(Obstacle.FLAT)) & past))
    return there & (gravity_z < SUCCESS_UPRIGHT)


def in_slit(kind, start, size, feet_rel_x):
    """(N,) bool: the robot is engaging its slit, some foot between the walls (kind, start, size
    (N,), feet_rel_x (N, 4) from the spawn): from the front feet's entry to the hind feet's exit,
    the span in which the tilt skill's roll is paid (rewards.tilt_roll)."""
    return ((kind == int(Obstacle.SLIT)) & (feet_rel_x.max(axis=1) >= start)
            & (feet_rel_x.min(axis=1) <= start + penetration.extent(kind, size)))


def pace(rel_x, command_vx, elapsed_s):
    """Forward distance from the spawn (m) over the commanded one (command_vx m/s for elapsed_s),
    arrays of numpy or jax alike: the one measure of keeping up the commanded speed."""
    return rel_x / (command_vx * elapsed_s + 1e-9)


def ran_the_course(kind, rel_x, command_vx, elapsed_s, timed_out):
    """(N,) bool: success on flat ground (`run`, seed 001's fifth skill), the other half of the
    one definition: the episode reached its own time-out without a fall (`timed_out`) at a pace
    (rel_x m from the spawn after elapsed_s) of at least RUN_SPEED_FRACTION. Never for a world
    with an obstacle."""
    return (kind == int(Obstacle.FLAT)) & timed_out & (pace(rel_x, command_vx, elapsed_s) >= RUN_SPEED_FRACTION)


def success_update(there, fell, hold, succeeded, dt: float):
    """(hold, succeeded) after one step: the time the condition `there` (N,) has held without a
    break (a fall breaks it), and the episode's latched success."""
    hold = jnp.where(there & ~fell, hold + dt, 0.0)
    return hold, succeeded | (hold >= SUCCESS_HOLD_S - 1e-6)


def temporal_cut(cfg: EnvConfig, total_steps) -> jnp.ndarray:
    """() bool: temporal DR changes the shared design after this many env steps in total."""
    if cfg.dr.mode != "temporal":
        return jnp.asarray(False)
    return total_steps % cfg.dr.temporal_period == 0


def fell_over(cfg: EnvConfig, frame: Frame, gravity, base_ground, obstacle) -> jnp.ndarray:
    """(N,) bool: the episode ends in a fall under cfg.terminations, or under the terminations of
    the world's obstacle kind (obstacle (N,) int) where cfg.kind_conditions lists it."""
    fell = _fell(cfg.terminations, frame, gravity, base_ground)
    for c in cfg.kind_conditions:
        fell = jnp.where(obstacle == int(c.kind), _fell(c.terminations, frame, gravity, base_ground), fell)
    return fell


def _fell(term, frame: Frame, gravity, base_ground) -> jnp.ndarray:
    base = frame.qpos[:, 0:3]
    fell = base[:, 2] < term.pit_z  # into a pit
    if term.max_tilt_deg is not None:
        fell |= gravity[:, 2] > -jnp.cos(jnp.deg2rad(term.max_tilt_deg))
    if term.max_roll_pitch is not None:
        roll, pitch = roll_pitch(frame.qpos[:, 3:7])
        fell |= (jnp.abs(roll) > term.max_roll_pitch) | (jnp.abs(pitch) > term.max_roll_pitch)
    if term.base_contact:
        fell |= frame.contact[:, 4] > 0.5
    if term.min_base_height is not None:
        fell |= base[:, 2] - base_ground < term.min_base_height
    return fell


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
    fell = fell_over(cfg, frame, gravity, base_ground, state.obstacle)
    if cfg.kind_conditions:  # each world's own time limit (a mixed track)
        max_steps = kind_steps(cfg, dt)[state.obstacle]
    step = state.step + 1
    total_steps = state.total_steps + 1
    temporal = temporal_cut(cfg, total_steps) & jnp.ones_like(fell)
    timeout = (step >= max_steps) | temporal  # a design change ends the episode as a time-out
    # cut holds through an episode that began part-way (a staggered first one, BatchedEnv.reset:
    # cut from its start); a respawned one starts at step 0, where the last episode's flag ends
    cut = (state.cut & (state.step > 0)) | temporal
    terminated = fell
    truncated = timeout & ~fell
    rel_x, feet_rel_x = base[:, 0] - state.origin[:, 0], frame.foot_pos[..., 0] - state.origin[:, 0:1]
    there = on_far_side(state.obstacle, state.start, state.size, rel_x, feet_rel_x, ground, frame.foot_pos[..., 2], gravity[:, 2],
                        cfg.scene.platform_length, cfg.scene.soft)
    success_hold, succeeded = success_update(there, fell, state.success_hold, state.succeeded, dt)
    if cfg.task != "walk":  # flat ground of an obstacle task (`run`): kept up the pace to the time-out
        # the episode's own time-out, not a temporal-DR cut
        succeeded |= ran_the_course(state.obstacle, base[:, 0] - state.origin[:, 0], state.command[:, 0],
                                    step * dt, (step >= max_steps) & ~fell)

    points = body_points_now(st, state.xi, frame)
    rel = points - jnp.concatenate([state.origin, jnp.zeros((state.origin.shape[0], 1))], 1)[:, None]
    if points.shape[1]:
        depth = penetration.depth(state.obstacle, state.start, state.size, rel, cfg.scene.platform_length)
        pen_depth, pen_volume = penetration.penalties(depth, points, state.points, dt, st.points.weight)
    else:
        pen_depth = pen_volume = jnp.zeros_like(base[:, 0])
    episode_penetration = state.episode_penetration + jnp.stack([pen_depth, pen_volume], axis=1)
    per_metre = episode_penetration  # zeros without the soft terms
    if points.shape[1]:  # the curriculum's measure (the reference's): the sums per metre of obstacle passed
        passed = penetration.passed_depth(state.obstacle, state.start, state.size, rel, cfg.scene.platform_length)
        per_metre = episode_penetration / (passed[:, None] + 1e-12)

    goal_vec = state.goal - base[:, :2]
    goal_dir = goal_vec / jnp.maximum(jnp.linalg.norm(goal_vec, axis=1, keepdims=True), 1e-6)
    yaw = yaw_of(frame.qpos[:, 3:7])
    heading_error = wrap_angle(jnp.arctan2(goal_dir[:, 1], goal_dir[:, 0]) - yaw)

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
        penetration_depth=pen_depth,
        penetration_volume=pen_volume,
        in_slit=in_slit(state.obstacle, state.start, state.size, feet_rel_x),
        lateral_offset=lateral_offset(frame, state.origin),
        yaw=yaw,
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
        total_steps=total_steps,
        reward=reward,
        terms=terms,
        done=done,
        truncated=truncated,
        cut=cut & ~fell,
        pushed=jnp.zeros_like(done),
        success_hold=success_hold,
        succeeded=succeeded,
        last_success=jnp.where(done, succeeded, state.last_success),
        episode_return=episode_return,
        last_return=jnp.where(done, episode_return, state.last_return),
        last_length=jnp.where(done, step, state.last_length),
        last_progress=jnp.where(done, progress, state.last_progress),
        points=points,
        episode_penetration=episode_penetration,
        last_penetration=jnp.where(done[:, None], per_metre, state.last_penetration),
    )


def body_points_now(st: Statics, xi, frame: Frame) -> jnp.ndarray:
    """(N, P, 3) world positions of the soft-dynamics sample points (P = 0 when they are off)."""
    if len(st.points) == 0:
        return jnp.zeros((frame.qpos.shape[0], 0, 3))
    return penetration.world_points(st.points, xi, frame.link_pos, frame.link_quat)


def _uniform(key, shape, lo_hi):
    return jax.random.uniform(key, shape, minval=lo_hi[0], maxval=lo_hi[1])


def kind_steps(cfg: EnvConfig, dt: float) -> jnp.ndarray:
    """(len(Obstacle),) int: a world's episode length in policy steps by its obstacle kind."""
    steps = [int(round(cfg.episode_s / dt))] * len(Obstacle)
    for c in cfg.kind_conditions:
        steps[int(c.kind)] = int(round(c.episode_s / dt))
    return jnp.asarray(steps, jnp.int32)


def _by_kind(key, obstacle, default: tuple[float, float], ranges: dict) -> jnp.ndarray:
    """(N,) uniform draws, each from its world's kind's range in `ranges` ({kind: (lo, hi)}) or
    from `default`: the same draws as _uniform(key, (N,), default) where no kind is listed."""
    lo, hi = (jnp.asarray([ranges.get(k, default)[i] for k in range(len(Obstacle))], jnp.float32) for i in (0, 1))
    return jax.random.uniform(key, obstacle.shape, minval=lo[obstacle], maxval=hi[obstacle])


def shared_design(cfg: EnvConfig, st: Statics, key) -> jnp.ndarray:
    """(D,) a design for every world at once (temporal DR): xi ~ U(xi_low, xi_high)^4, or modular
    genes uniform within their bounds."""
    if st.genes is None:
        return jax.random.uniform(key, (4,), minval=cfg.dr.xi_low, maxval=cfg.dr.xi_high)
    return st.genes.uniform(key, ())


def sample_designs(cfg: EnvConfig, st: Statics, key, n: int, shared_xi) -> jnp.ndarray:
    """(n, D) designs under cfg.dr (D = physics.world.design_dim): spatial draws one per world
    (xi ~ U(xi_low, xi_high)^4, or each gene uniform within its bounds), temporal repeats
    shared_xi (D,), none gives world i designs[i % len] or the fixed design (fixed_xi, or for
    modular worlds fixed_genes, by default the base robot's legs)."""
    dr = cfg.dr
    if st.genes is not None:  # modular genes, kept within their bounds in float32
        if dr.mode == "spatial":
            return st.genes.uniform(key, (n,))
        if dr.mode == "temporal":
            return jnp.broadcast_to(shared_xi, (n, st.genes.dim))
        if dr.designs:
            return st.genes.clip(jnp.asarray(dr.designs, jnp.float32)[jnp.arange(n) % len(dr.designs)])
        fixed = st.genes.nominal if dr.fixed_genes is None else jnp.asarray(dr.fixed_genes, jnp.float32)
        return jnp.broadcast_to(st.genes.clip(fixed), (n, st.genes.dim))
    if dr.mode == "spatial":
        return _uniform(key, (n, 4), (dr.xi_low, dr.xi_high))
    if dr.mode == "temporal":
        return jnp.broadcast_to(shared_xi, (n, 4))
    if dr.designs:
        return jnp.asarray(dr.designs, jnp.float32)[jnp.arange(n) % len(dr.designs)]
    return jnp.broadcast_to(jnp.asarray(dr.fixed_xi, jnp.float32), (n, 4))


def sample(cfg: EnvConfig, st: Statics, key, n: int, level, shared_xi):
    """New world parameters for all n worlds (the caller keeps them only where a world resets);
    xi: (n, D) designs (sample_designs)."""
    ks = jax.random.split(key, 12)
    dr = cfg.dr
    xi = sample_designs(cfg, st, ks[0], n, shared_xi)
    kinds = jnp.asarray([int(k) for k in TASK_OBSTACLES[cfg.task]])
    obstacle = kinds[jax.random.randint(ks[1], (n,), 0, len(kinds))]
    levels = max(cfg.curriculum.levels, 2)
    if cfg.difficulty is not None:  # fixed difficulty (fine-tuning, evaluation) overrides the level
        level = jnp.full((n,), round(cfg.difficulty * (levels - 1)), jnp.int32)
    if cfg.terrain_levels:  # the terrains side by side (an evaluation table of `run`)
        level = jnp.asarray(cfg.terrain_levels, jnp.int32)[jnp.arange(n) % len(cfg.terrain_levels)]
    difficulty = level / (levels - 1)
    start = _by_kind(ks[2], obstacle, cfg.obstacle_start, {int(c.kind): c.start for c in cfg.kind_conditions})
    if cfg.scene.layout == "rough":
        rough = jnp.where(level > 0, jnp.minimum(level - 1, len(cfg.scene.heightfields) - 1), -1)
    else:
        rough = jnp.full((n,), -1)
    friction = _uniform(ks[3], (n,), dr.friction) if dr.friction else jnp.ones(n)
    added_mass = _uniform(ks[4], (n,), dr.added_mass) if dr.added_mass else jnp.zeros(n)
    com = _uniform(ks[5], (n, 3), (-dr.com_offset, dr.com_offset)) if dr.com_offset else jnp.zeros((n, 3))
    c = cfg.commands
    vx = _by_kind(ks[6], obstacle, c.vx, {int(k.kind): k.vx for k in cfg.kind_conditions})
    command = jnp.stack([vx, _uniform(ks[7], (n,), c.vy), _uniform(ks[8], (n,), c.yaw)], 1)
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
    else:  # a staircase on success: each world settles near the size it clears half the time
        up = state.succeeded
        down = ~up
        if cur.penetration_harder is not None:  # (depth, volume) per metre of obstacle passed
            up &= jnp.all(state.last_penetration < jnp.asarray(cur.penetration_harder), axis=1)
        if cur.penetration_easier is not None:
            down |= jnp.any(state.last_penetration > jnp.asarray(cur.penetration_easier), axis=1)
        down &= ~up
    down &= ~state.cut  # an episode cut short (a design change, a staggered start) says nothing against its level
    level = state.level + up.astype(jnp.int32) - down.astype(jnp.int32)
    level = jnp.clip(level, 0, cur.levels - 1)
    return jnp.where(mask, level, state.level)


def obstacle_sizes(cfg: EnvConfig) -> dict[str, float]:
    """{obstacle kind: size in m} at the config's fixed difficulty (1 when it follows levels)."""
    if cfg.obstacle_sizes:  # sizes per world: no one size per kind to state
        raise ValueError("obstacle_sizes sets a size per world; read them from the env state")
    d = 1.0 if cfg.difficulty is None else cfg.difficulty
    kinds = [k for k in TASK_OBSTACLES[cfg.task] if k != Obstacle.FLAT]
    return {k.name.lower(): round(float(obstacle_size(int(k), d, cfg.obstacles)), 4) for k in kinds}


GOAL_AHEAD = 8.0  # m past the obstacle: the waypoint of obstacle tasks stays ahead all episode


def assemble(cfg: EnvConfig, st: Statics, state: EnvState, new: dict, size, mask, level, frame: Frame) -> EnvState:
    """State of the worlds in `mask` after their respawn (the new frame); the others unchanged."""
    n = mask.shape[0]
    pick = lambda a, b: jnp.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
    origin = frame.qpos[:, :2]
    # walking and flat-ground running (`run`, the parkour track's flat worlds): a waypoint no
    # episode reaches; an obstacle: GOAL_AHEAD past it
    flat = (new["obstacle"] == int(Obstacle.FLAT)) | (cfg.task == "walk")
    ahead = jnp.where(flat, 100.0, new["start"] + size + GOAL_AHEAD)
    goal = origin + jnp.stack([jnp.broadcast_to(ahead, (n,)), jnp.zeros(n)], 1)
    zero_action = jnp.zeros((n, cfg.action_dim))
    phases = ftg.FTGState.start(cfg.ftg, n)  # a fresh episode's generator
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
        success_hold=pick(jnp.zeros(n), state.success_hold),
        succeeded=pick(jnp.zeros(n, bool), state.succeeded),
        episode_return=pick(jnp.zeros(n), state.episode_return),
        points=pick(body_points_now(st, pick(new["xi"], state.xi), frame), state.points),
        episode_penetration=pick(jnp.zeros((n, 2)), state.episode_penetration),
        ftg=ftg.FTGState(pick(phases.phase, state.ftg.phase), pick(phases.freq, state.ftg.freq)),
    )
