"""Batched locomotion / parkour env over BatchedSim: pure transition functions on explicit state.

    env = BatchedEnv(EnvConfig(...))
    state = env.reset(key)                 # EnvState pytree
    obs = env.observe(state)               # dict of named observation groups, each (N, dim)
    state = env.step(state, action)        # action (N, A) in [-clip, clip]; state.reward, .done

A = cfg.action_dim: 12 joint-position offsets (action_space "joint"), or seed 002's foot
trajectory generator's 16 (action_space "ftg", physics.ftg: per leg a frequency offset and a foot
position residual, joint targets by inverse kinematics of each world's own design).

A world's design (EnvState.xi, (N, D), D = physics.world.design_dim) is its leg scales xi (4,),
or with cfg.modular seed 003's modular-leg genes (6N,), front then hind (physics.modular): the
`design` observation group is then the genes normalised to [-1, 1], the privileged group reads
their effective xi. Modular worlds take joint actions and hard dynamics only (the FTG's inverse
kinematics and the soft-dynamics sample points assume straight two-segment legs).

Everything after the physics (rewards, terminations, observations, curriculum, resampling of
designs at reset: physics.episode, physics.env_state) is a jitted pure function of EnvState and
the simulator's output frame. The only side effect is the simulator itself, whose per-world
designs/terrains are always the ones recorded in the state (xi, terrain, physics fields).

Policy dt = substeps * timestep. After a done the state already holds the reset world.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from physics import depth, episode, ftg
from physics.depth import DepthConfig, DepthStream
from physics.env_config import ACTION_DIMS, TASK_OBSTACLES, EnvConfig, task_layout
from physics.env_state import PRIVILEGED_DIM, EnvState, Frame, GeneLayout, Statics, observe, proprio_dim
from physics.modular import validate_genes
from physics.penetration import BodyPoints, body_points
from physics.robots import get as get_robot
from physics.sim import BatchedSim
from physics.terrain import Obstacle, TerrainParams, obstacle_size
from physics.world import PhysicsParams, WorldSpec, design_dim, nominal_design


class BatchedEnv:
    """Owns the simulator; every method maps explicit state to new state."""

    def __init__(self, cfg: EnvConfig):
        if cfg.task not in TASK_OBSTACLES:
            raise KeyError(f"unknown task {cfg.task!r}; known tasks: {sorted(TASK_OBSTACLES)}")
        needs = task_layout(cfg.task)
        if needs is not None and cfg.scene.layout != needs:
            raise ValueError(f"task {cfg.task!r} needs scene layout {needs!r}, got {cfg.scene.layout!r}")
        if cfg.action_space not in ACTION_DIMS:
            raise KeyError(f"unknown action space {cfg.action_space!r}; known: {sorted(ACTION_DIMS)}")
        self.cfg = cfg
        robot = get_robot(cfg.robot)
        # the FTG's leg model is checked before the simulator's workers start (a robot it cannot
        # drive is bad input, physics.robot.RobotDescriptionError)
        legs = ftg.LegGeometry.of(robot.load(), robot.default_pose) if cfg.action_space == "ftg" else None
        self.world = WorldSpec(robot, cfg.scene, cfg.options, modular=cfg.modular)
        if cfg.modular is None and cfg.dr.fixed_genes is not None:
            raise ValueError("dr.fixed_genes is the design of modular worlds (EnvConfig.modular); use dr.fixed_xi")
        genes = _check_designs(cfg, self.world, robot.load()) if cfg.modular is not None else None
        self.sim = BatchedSim(self.world, cfg.nworld, cfg.scan, cfg.nshards, cfg.device, engine=cfg.engine,
                              camera=cfg.depth is not None)
        idx = self.sim.index
        self.statics = Statics(
            default_pose=jnp.asarray(np.tile(robot.default_pose, 4), jnp.float32),
            joint_qpos=jnp.asarray(idx.joint_qpos),
            joint_dof=jnp.asarray(idx.joint_dof),
            eta_coeffs=jnp.asarray(robot.eta_coeffs, jnp.float32),
            points=body_points(self.sim.nominal) if cfg.rewards.penetration() else BodyPoints.none(),
            genes=genes,
        )
        self.design_dim = design_dim(self.world)
        self._links = idx.contact_bodies[4:] if cfg.rewards.penetration() else idx.contact_bodies[:0]
        self.default_pose = np.tile(robot.default_pose, 4).astype(np.float32)
        self.action_scale = robot.action_scale
        self.joint_low, self.joint_high = idx.joint_lower.astype(np.float32), idx.joint_upper.astype(np.float32)
        self.dt = cfg.options.timestep * cfg.substeps
        self.max_steps = int(round(cfg.episode_s / self.dt))  # the longest episode (kind_conditions: of any kind)
        if any(c.episode_s > cfg.episode_s for c in cfg.kind_conditions):
            raise ValueError(f"episode_s {cfg.episode_s} s is shorter than a kind's episode: "
                             f"{[c.episode_s for c in cfg.kind_conditions]}")
        self.action_dim = cfg.action_dim
        self.obs_dims = {
            "proprio": proprio_dim(cfg),
            "explicit_privileged": 3,
            "privileged": PRIVILEGED_DIM,
            "height_scan": len(cfg.scan.points()),
            "history": proprio_dim(cfg) * cfg.history,
            "design": self.design_dim,
            "obstacle": 2 + len(Obstacle) + 2,
            "track": 2,
        }
        if cfg.action_space == "ftg":
            self.obs_dims["ftg"] = ftg.OBS_DIM
            limits = (jnp.asarray(self.joint_low), jnp.asarray(self.joint_high))
            self._ftg_step = jax.jit(functools.partial(ftg.step, cfg.ftg, legs, *limits, self.dt))
            self._ftg_targets = jax.jit(functools.partial(ftg.joint_targets, cfg.ftg, legs, *limits))
        if cfg.depth is not None:
            self.obs_dims["depth"] = int(np.prod(cfg.depth.size))
            self._depth_every = max(1, int(round(cfg.depth.period_s / self.dt)))  # policy steps per frame
            if abs(self._depth_every * self.dt - cfg.depth.period_s) > 1e-9:  # the stream's history assumes it
                raise ValueError(f"the camera period {cfg.depth.period_s} s is not a multiple of the policy step {self.dt} s")
            self._depth_frame = jax.jit(functools.partial(depth.frame, cfg=cfg.depth))
            self._depth_push = jax.jit(depth.push)
            self._depth_start = jax.jit(functools.partial(depth.start, cfg=cfg.depth))
        self._transition = jax.jit(functools.partial(episode.transition, cfg, self.statics, self.dt, self.max_steps))
        self._observe = jax.jit(functools.partial(observe, cfg, self.statics))
        self._sample = jax.jit(functools.partial(episode.sample, cfg, self.statics), static_argnums=(1,))
        self._next_level = jax.jit(functools.partial(episode.next_level, cfg))
        self._assemble = jax.jit(functools.partial(episode.assemble, cfg, self.statics))
        self._usage = _Usage()
        # actuation latency: whole policy steps late, then substeps late within the step; the
        # targets still in flight are the actuators' state, kept here beside the simulator's
        latency = cfg.action_latency_s / cfg.options.timestep
        if latency < 0 or abs(latency - round(latency)) > 1e-6:
            raise ValueError(f"action latency must be a multiple of the {cfg.options.timestep} s timestep, got {cfg.action_latency_s}")
        self._late_steps, self._late_substeps = divmod(int(round(latency)), cfg.substeps)
        self._in_flight = np.zeros((cfg.nworld, self._late_steps + 2, 12), np.float32)  # oldest first

    # -- public API -----------------------------------------------------------------------
    def reset(self, key, levels=None, stagger: bool = False) -> EnvState:
        """Fresh episodes in every world; `levels` (N,) restores curriculum levels (resume).
        stagger: each world's first episode starts a uniform number of steps in [0, max_steps)
        into its time limit (rsl_rl's init_at_random_ep_len), so that the worlds do not all time
        out in one iteration and no PPO batch holds one phase of the episode only; those episodes
        are `cut` (their end moves no curriculum level)."""
        n, cfg = self.cfg.nworld, self.cfg
        key, k_level, k_xi, k_sample = jax.random.split(key, 4)
        if levels is not None:
            level = jnp.asarray(levels, jnp.int32).reshape(n)
        else:
            level = jax.random.randint(k_level, (n,), 0, cfg.curriculum.init_max_level + 1)
        shared_xi = episode.shared_design(cfg, self.statics, k_xi)
        zeros = jnp.zeros((n,))
        nominal = jnp.asarray(nominal_design(self.world, self.sim.nominal), jnp.float32)
        state = EnvState(
            key=key,
            frame=self._frame(),
            xi=jnp.broadcast_to(nominal, (n, self.design_dim)),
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
            action=jnp.zeros((n, cfg.action_dim)),
            prev_action=jnp.zeros((n, cfg.action_dim)),
            prev_joint_vel=jnp.zeros((n, 12)),
            prev_foot_pos=jnp.zeros((n, 4, 3)),
            air_time=jnp.zeros((n, 4)),
            history=jnp.zeros((n, cfg.history, proprio_dim(cfg))),
            step=jnp.zeros(n, jnp.int32),
            total_steps=jnp.zeros((), jnp.int32),
            shared_xi=shared_xi,
            reward=zeros,
            terms={k: zeros for k in cfg.rewards.active()},
            done=jnp.ones(n, bool),
            truncated=jnp.zeros(n, bool),
            cut=jnp.zeros(n, bool),
            pushed=jnp.zeros(n, bool),
            success_hold=zeros,
            succeeded=jnp.zeros(n, bool),
            last_success=jnp.zeros(n, bool),
            episode_return=zeros,
            last_return=zeros,
            last_length=jnp.zeros(n, jnp.int32),
            last_progress=zeros,
            points=jnp.zeros((n, len(self.statics.points), 3)),
            episode_penetration=jnp.zeros((n, 2)),
            last_penetration=jnp.zeros((n, 2)),
            depth=DepthStream.zeros(n, cfg.depth or DepthConfig(size=(0, 0))),  # h = w = 0 without a camera
            ftg=ftg.FTGState.start(cfg.ftg, n),
        )
        state = self._reset_worlds(state, np.arange(n), k_sample, update_curriculum=False)
        if stagger:  # its own stream: an unstaggered reset draws what it always drew
            limit = episode.kind_steps(cfg, self.dt)[state.obstacle] if cfg.kind_conditions else self.max_steps
            step = jax.random.randint(jax.random.fold_in(key, 1), (n,), 0, limit)
            state = state.replace(step=step, cut=step > 0)
        return state

    def observe(self, state: EnvState) -> dict[str, jnp.ndarray]:
        return self._observe(state)

    def targets(self, action) -> np.ndarray:
        """Joint position targets q* = default + scale * clip(action), within the joint range
        (action_space "joint"; the FTG's targets depend on the state: physics.ftg)."""
        a = np.clip(np.asarray(action, np.float32), -self.cfg.action_clip, self.cfg.action_clip)
        return np.clip(self.default_pose + self.action_scale * a, self.joint_low, self.joint_high)

    def step(self, state: EnvState, action) -> EnvState:
        action = jnp.clip(jnp.asarray(action, jnp.float32), -self.cfg.action_clip, self.cfg.action_clip)
        if self.cfg.action_space == "ftg":  # the phases advance, then the feet's targets through the IK
            phases, targets = self._ftg_step(state.ftg, state.xi, action)
            state, targets = state.replace(ftg=phases), np.asarray(targets)
        else:
            targets = self.targets(action)
        if self._late_steps or self._late_substeps:
            self._in_flight[:, :-1] = self._in_flight[:, 1:]
            self._in_flight[:, -1] = targets
            a = self._late_steps
            self.sim.buf["ctrl"][:] = self._in_flight[:, -1 - a]  # issued `a` steps ago
            self.sim.buf["ctrl_prev"][:] = self._in_flight[:, -2 - a]
        else:  # training: no queue in the hot path
            self.sim.buf["ctrl"][:] = targets
        self.sim.step(self.cfg.substeps, hold=self._late_substeps)
        self._usage.add(self.sim)
        state = self._transition(state, self._frame(), action)
        if self.cfg.depth is not None and int(state.total_steps) % self._depth_every == 0:
            state = self._render(state)
        done = np.asarray(state.done)
        if bool(episode.temporal_cut(self.cfg, state.total_steps)):  # temporal DR: the next episodes share a new design
            key, sub = jax.random.split(state.key)
            state = state.replace(key=key, shared_xi=episode.shared_design(self.cfg, self.statics, sub))
        ids = np.flatnonzero(done)
        if ids.size:
            key, sub = jax.random.split(state.key)
            state = self._reset_worlds(state.replace(key=key), ids, sub)
        if self.cfg.dr.push_interval_s > 0:  # worlds mid-episode; a world that just reset is not pushed
            state = self._maybe_push(state, done)
        return state

    def _render(self, state: EnvState) -> EnvState:
        """A camera frame for every world at its pose after this step, taken at its episode time."""
        self.sim.render_depth()
        key, sub = jax.random.split(state.key)
        image = self._depth_frame(sub, jnp.asarray(self.sim.buf["depth"]))
        return state.replace(key=key, depth=self._depth_push(state.depth, image, state.step * self.dt))

    def rollout_metrics(self) -> dict[str, float]:
        """Constraint capacity use since the last call (training logs it every iteration, `cli
        eval` per evaluation): the most contacts and constraint rows one world needed in one
        physics step, the capacities, and in how many (world, step) pairs something was dropped."""
        return self._usage.flush(self.sim)

    def snapshot(self, state: EnvState) -> dict:
        """What a checkpoint saves to continue these episodes: the state (every world's design,
        terrain, physical parameters, qpos and qvel) and the solver's warm start."""
        return {"state": state, "warmstart": self.sim.warmstart()}

    def restore(self, snapshot: dict) -> EnvState:
        """The simulator set to a snapshot's worlds; returns the env state."""
        state, n = snapshot["state"], self.cfg.nworld
        ids = np.arange(n)
        terrain = TerrainParams(obstacle=np.asarray(state.obstacle), size=np.asarray(state.size),
                                start=np.asarray(state.start), rough=np.asarray(state.rough))
        physics = [PhysicsParams(float(f), float(m), tuple(float(v) for v in c)) for f, m, c in
                   zip(np.asarray(state.friction), np.asarray(state.added_mass), np.asarray(state.com_offset))]
        self.sim.configure(ids, np.asarray(state.xi), terrain, physics)
        self.sim.buf["reset_qpos"][:] = np.asarray(state.frame.qpos)
        self.sim.buf["reset_qvel"][:] = np.asarray(state.frame.qvel)
        self.sim.reset(ids)
        self.sim.set_warmstart(np.asarray(snapshot["warmstart"]))
        if self.cfg.action_space == "ftg":  # (latency runs only) the last step's targets
            held = np.asarray(self._ftg_targets(state.ftg.phase, state.xi, state.action))
        else:
            held = self.targets(np.asarray(state.action))
        self._in_flight[:] = held[:, None]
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
        links = self._links
        return Frame(*(jnp.asarray(b[k]) for k in ("qpos", "qvel", "foot_pos", "contact", "torque", "heights", "foot_ground")),
                     link_pos=jnp.asarray(b["body_pos"][:, links]), link_quat=jnp.asarray(b["body_quat"][:, links]))

    def _reset_worlds(self, state: EnvState, ids: np.ndarray, key, update_curriculum: bool = True) -> EnvState:
        n, cfg = self.cfg.nworld, self.cfg
        mask_np = np.zeros(n, bool)
        mask_np[ids] = True
        mask = jnp.asarray(mask_np)
        level = self._next_level(state, mask) if update_curriculum else state.level
        new = self._sample(key, n, level, state.shared_xi)
        size = obstacle_size(np.asarray(new["obstacle"]), np.asarray(new["difficulty"]), cfg.obstacles)
        if cfg.obstacle_sizes:  # a size table side by side: world i at sizes[i % len], flat ground stays 0
            table = np.asarray(cfg.obstacle_sizes, float)[np.arange(n) % len(cfg.obstacle_sizes)]
            size = np.where(np.asarray(new["obstacle"]) != int(Obstacle.FLAT), table, 0.0)
        size = jnp.asarray(size, jnp.float32)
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
        # a fresh episode holds its spawn pose (the workers' ctrl), with nothing in flight
        self._in_flight[ids] = self.sim.buf["reset_qpos"][ids][:, None, self.sim.index.joint_qpos]
        state = self._assemble(state, new, size, mask, level, self._frame())
        if self.cfg.depth is not None:  # no frame of the new episode yet: far everywhere until the first is old enough
            key, sub = jax.random.split(state.key)
            blank = jnp.ones((n, *self.cfg.depth.size))
            state = state.replace(key=key, depth=self._depth_start(state.depth, mask, blank, sub))
        return state

    def _maybe_push(self, state: EnvState, reset: np.ndarray) -> EnvState:
        """Every push_interval_s of its episode a world gets a random horizontal velocity kick
        (legged_gym's push_robots), unless it reset in this step."""
        period = max(1, int(round(self.cfg.dr.push_interval_s / self.dt)))
        step = np.asarray(state.step)
        due = np.flatnonzero((step % period == 0) & (step > 0) & ~reset)
        if due.size == 0:
            return state
        key, sub = jax.random.split(state.key)
        kick = np.asarray(jax.random.uniform(sub, (due.size, 2), minval=-1.0, maxval=1.0)) * self.cfg.dr.push_velocity
        b = self.sim.buf
        b["reset_qpos"][due] = b["qpos"][due]
        b["reset_qvel"][due] = b["qvel"][due]
        b["reset_qvel"][due, 0:2] += kick
        self.sim.set_state(due)
        pushed = np.zeros(self.cfg.nworld, bool)
        pushed[due] = True
        return state.replace(key=key, frame=self._frame(), pushed=jnp.asarray(pushed))


def _check_designs(cfg: EnvConfig, world: WorldSpec, nominal) -> GeneLayout:
    """The GeneLayout of a modular env, once its config is checked: joint actions, no soft-dynamics
    terms, and every given design (dr.fixed_genes, dr.designs) a valid genes vector of 6N entries;
    raises ValueError (physics.robot.DesignError for a bad gene) before any simulator starts."""
    if cfg.action_space == "ftg":
        raise ValueError("modular legs (EnvConfig.modular) cannot use action space 'ftg': the foot trajectory "
                         "generator's inverse kinematics assumes straight two-segment legs; use action space 'joint'")
    if cfg.rewards.penetration():
        raise ValueError("modular legs (EnvConfig.modular) do not support the soft-dynamics penetration terms yet: "
                         "their sample points (physics.penetration) follow straight thighs and shanks; "
                         "set penetrate_depth and penetrate_volume to 0")
    dim = design_dim(world)
    given = ([("fixed_genes", cfg.dr.fixed_genes)] if cfg.dr.fixed_genes is not None else []) + \
        [(f"designs[{i}]", d) for i, d in enumerate(cfg.dr.designs)]
    for name, design in given:
        if len(design) != dim:
            raise ValueError(f"dr.{name} of a modular world must be {dim} genes (front, hind x "
                             f"{cfg.modular.n_segments} segments x (l, theta, k)), got {len(design)}")
        validate_genes(np.reshape(design, (2, -1)), nominal, cfg.modular)
    return GeneLayout.of(nominal, cfg.modular)


class _Usage:
    """Running peaks of the simulator's per-step capacity counters (physics.sim ncon/nefc/overflow)."""

    def __init__(self):
        self.ncon = self.nefc = self.overflow = self.world_steps = 0

    def add(self, sim: BatchedSim) -> None:
        b = sim.buf
        self.ncon = max(self.ncon, int(b["ncon"].max()))
        self.nefc = max(self.nefc, int(b["nefc"].max()))
        self.overflow += int(np.count_nonzero(sim.overflowed()))
        self.world_steps += len(b["ncon"])

    def flush(self, sim: BatchedSim) -> dict[str, float]:
        out = {"env/contacts_max": float(self.ncon), "env/constraint_rows_max": float(self.nefc),
               "env/nconmax": float(sim.nconmax), "env/njmax": float(sim.njmax),
               "env/overflow_world_steps": float(self.overflow), "env/world_steps": float(self.world_steps)}
        self.__init__()
        return out
