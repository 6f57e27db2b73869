"""Throughput benchmarks: batched env vs native MuJoCo on the same exported model."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import jax
import mujoco
import numpy as np
from mujoco import rollout

from physics.env import BatchedEnv
from physics.env_config import DomainRandomization, EnvConfig
from physics.mjcf import model_index
from physics.scene import SceneConfig
from physics.sim import ScanConfig, default_nshards
from physics.world import WorldSpec, spawn_qpos, world_spec


@dataclasses.dataclass(frozen=True)
class SimBenchConfig:
    nworld: int = 4096  # worlds of the batched env (measured best on 2 cores: README)
    policy_steps: int = 40  # timed policy steps (each = substeps physics steps of every world)
    warmup_steps: int = 5
    native_trajectories: int = 512
    native_steps: int = 800  # physics steps per native trajectory
    native_repeats: int = 3  # best of: the native figure is the conservative one for the ratio
    robot: str = "lite3"
    device: str = "cpu"
    scan: bool = True  # include the height scan the walking policy reads
    seed: int = 0
    # also timed, in the same run, against the flat layout: (layout, task) pairs
    other_layouts: tuple[tuple[str, str], ...] = (("parkour", "multi"), ("rough", "walk"))


def bench_sim(cfg: SimBenchConfig) -> dict:
    """Physics steps/s of the batched env (flat scene, default design, random actions, all
    shards) and of `mujoco.rollout` with nthread = cores on the same model, in one run; then the
    env on the other layouts (parkour: every world at a gap or a box by its curriculum level;
    rough: heightfields), each as a ratio to the flat figure."""
    flat, shards, world, nominal, substeps = _env_rate(cfg, "flat", "walk")
    native_steps_per_s, nthread = bench_native(world, nominal, cfg)
    result = {
        "env_steps_per_s": round(flat, 1),
        "env_policy_steps_per_s": round(flat / substeps, 1),
        "native_steps_per_s": round(native_steps_per_s, 1),
        "ratio": round(flat / native_steps_per_s, 4),
    }
    for layout, task in cfg.other_layouts:
        rate = _env_rate(cfg, layout, task)[0]
        result[f"{layout}_env_steps_per_s"] = round(rate, 1)
        result[f"{layout}_vs_flat"] = round(rate / flat, 4)
    return result | {
        "nworld": cfg.nworld,
        "shards": shards,
        "native_nthread": nthread,
        "device": cfg.device,
        "solver": dataclasses.asdict(EnvConfig().options),
        "height_scan": cfg.scan,
    }


def _env_rate(cfg: SimBenchConfig, layout: str, task: str):
    """Physics steps/s of BatchedEnv.step on `layout` with random actions (DR off, default
    design); returns (rate, shards, world, nominal, substeps per policy step)."""
    env_cfg = EnvConfig(
        task=task,
        robot=cfg.robot,
        nworld=cfg.nworld,
        scene=SceneConfig(layout=layout),
        dr=DomainRandomization(mode="none", friction=None, added_mass=None),
        scan=ScanConfig(enabled=cfg.scan),
        device=cfg.device,
        seed=cfg.seed,
    )
    rng = np.random.default_rng(cfg.seed)
    with BatchedEnv(env_cfg) as env:
        state = env.reset(jax.random.PRNGKey(cfg.seed))
        actions = rng.normal(size=(cfg.warmup_steps + cfg.policy_steps, cfg.nworld, 12)).astype(np.float32) * 0.5
        for a in actions[: cfg.warmup_steps]:
            state = env.step(state, a)
        jax.block_until_ready(state.reward)
        t0 = time.perf_counter()
        for a in actions[cfg.warmup_steps :]:
            state = env.step(state, a)
        jax.block_until_ready(state.reward)
        env_time = time.perf_counter() - t0
        rate = cfg.nworld * env_cfg.substeps * cfg.policy_steps / env_time
        return rate, len(env.sim.shards), env.world, env.sim.nominal, env_cfg.substeps


def bench_native(world: WorldSpec, nominal, cfg: SimBenchConfig) -> tuple[float, int]:
    """mujoco.rollout over the exported MJCF of the default design, random PD targets held for
    4 physics steps like the env's policy."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.xml"
        spec = world_spec(world, nominal, np.ones(4))
        spec.compile()
        path.write_text(spec.to_xml())
        model = mujoco.MjModel.from_xml_path(str(path))
    nthread = default_nshards("cpu")
    data = mujoco.MjData(model)
    data.qpos[:] = spawn_qpos(model, world, None)
    mujoco.mj_forward(model, data)
    kind = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(model, kind))
    mujoco.mj_getState(model, data, state, kind)
    n, t = cfg.native_trajectories, cfg.native_steps
    rng = np.random.default_rng(cfg.seed)
    targets = data.qpos[model_index(model, nominal).joint_qpos] + 0.125 * rng.normal(size=(n, t // 4, 12))
    ctrl = np.repeat(targets, 4, axis=1)
    initial = np.repeat(state[None], n, axis=0)
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with rollout.Rollout(nthread=nthread) as r:
        r.rollout([model] * n, datas, initial, ctrl[:, :8])  # warm-up
        elapsed = float("inf")
        for _ in range(cfg.native_repeats):
            t0 = time.perf_counter()
            r.rollout([model] * n, datas, initial, ctrl)
            elapsed = min(elapsed, time.perf_counter() - t0)
    return n * ctrl.shape[1] / elapsed, nthread


@dataclasses.dataclass(frozen=True)
class TrainBenchConfig:
    nworld: int = 4096
    iterations: int = 4  # the first (JIT compile) is not timed
    device: str = "cpu"
    seed: int = 0
    # start from this policy (steady-state training: a random policy falls every second and
    # turns the rollout into a benchmark of resets); None: random initialisation
    init_policy: str | None = "assets/policies/walk-pretrained"


def bench_train(cfg: TrainBenchConfig) -> dict:
    """End-to-end PPO throughput (rollout with inference + update) and env-only throughput,
    the time inside env.step (physics, rewards, resets) in the same iterations.
    learning_overhead_ratio = train / env-only = the share of wall time spent in the env."""
    from learning.recipes import Recipe, env_config, train_config
    from learning.train import train

    recipe = Recipe(layout="flat", nworld=cfg.nworld, iterations=cfg.iterations, seed=cfg.seed, device=cfg.device)
    train_cfg = train_config(recipe)
    init = cfg.init_policy if cfg.init_policy and Path(cfg.init_policy).is_dir() else None
    with BatchedEnv(env_config(recipe)) as env:
        _, history = train(env, cfg.nworld, train_cfg, run_dir=None, init_policy=init)
    timed = history[1:]
    rate = {k: float(np.mean([h[f"train/{k}"] for h in timed])) for k in ("steps_per_s", "collect_steps_per_s", "env_steps_per_s")}
    # seconds per iteration: inside env.step, the rest of the rollout (act), the update
    steps = cfg.nworld * train_cfg.ppo.unroll
    env_s = steps / rate["env_steps_per_s"]
    act_s = steps / rate["collect_steps_per_s"] - env_s
    update_s = steps / rate["steps_per_s"] - steps / rate["collect_steps_per_s"]
    flop = update_flop(train_cfg, env.obs_dims, cfg.nworld)
    roof = gemm_roof()
    return {
        "train_steps_per_s": round(rate["steps_per_s"], 1),
        "collect_steps_per_s": round(rate["collect_steps_per_s"], 1),
        "env_only_steps_per_s": round(rate["env_steps_per_s"], 1),
        "learning_overhead_ratio": round(rate["steps_per_s"] / rate["env_steps_per_s"], 4),
        "iteration_s": {"env": round(env_s, 3), "act": round(act_s, 3), "update": round(update_s, 3)},
        # the update against what this machine's matrix multiply can do at best
        "update_gflop": round(flop / 1e9, 1),
        "update_gflop_per_s": round(flop / 1e9 / update_s, 1),
        "gemm_roof_gflop_per_s": round(roof / 1e9, 1),
        # the ratio if the update ran at the GEMM roof, act and env unchanged: the most that
        # speeding up the update without changing what is learned could reach
        "learning_overhead_ratio_at_gemm_roof": round(env_s / (env_s + act_s + flop / roof), 4),
        "nworld": cfg.nworld,
        "unroll": train_cfg.ppo.unroll,
        "policy": init or "random initialisation",
        "network": f"actor {train_cfg.network.actor_hidden}, critic {train_cfg.network.critic_hidden}",
        "ppo": f"{train_cfg.ppo.epochs} epochs x {train_cfg.ppo.minibatches} minibatches",
        "device": cfg.device,
    }


def update_flop(train_cfg, obs_dims: dict, nworld: int) -> float:
    """Floating-point operations of one PPO update (epochs x minibatches gradient steps of
    learning.ppo.ppo_loss on [unroll, nworld / minibatches] sequences), as XLA counts them in
    the compiled gradient (its cost analysis; the optimiser's few elementwise ops left out)."""
    import functools

    import jax.numpy as jnp

    from learning import networks, ppo

    p, net = train_cfg.ppo, train_cfg.network
    if net.gru_size or networks.image_groups(net.actor_obs + net.critic_obs):
        # XLA's cost analysis counts a scan's body once, and the image columns need their own shapes
        raise ValueError("update_flop counts MLP networks on vector observations only")
    state = ppo.init_state(p, net, obs_dims, jax.random.PRNGKey(0))
    t, b = p.unroll, nworld // p.minibatches
    zeros = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float32)  # noqa: E731
    flags = jax.ShapeDtypeStruct((t, b), bool)
    batch = ppo.Rollout(
        actor_x=zeros(t, b, networks.vector_dim(obs_dims, net.actor_obs)),
        critic_x=zeros(t, b, networks.vector_dim(obs_dims, net.critic_obs)),
        action=zeros(t, b, net.action_dim), log_prob=zeros(t, b), value=zeros(t, b), mean=zeros(t, b, net.action_dim),
        reward=zeros(t, b), done=flags, truncated=flags, prev_done=flags,
        h0=jax.tree.map(lambda h: zeros(*h.shape), networks.initial_hidden(net, b)), log_std=zeros(net.action_dim),
    )
    grad = jax.value_and_grad(functools.partial(ppo.ppo_loss, model=networks.ActorCritic(net), cfg=p), has_aux=True)
    cost = jax.jit(grad).lower(state.params, batch=batch, advantages=zeros(t, b), returns=zeros(t, b)).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost["flops"]) * p.epochs * p.minibatches


def gemm_roof(n: int = 2048, repeats: int = 5) -> float:
    """FLOP/s of this machine's best case for the update: one large float32 matrix multiply in
    XLA on all cores (best of `repeats`)."""
    import jax.numpy as jnp

    a = jnp.ones((n, n), jnp.float32)
    mm = jax.jit(lambda x: x @ x)
    mm(a).block_until_ready()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        mm(a).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n**3 / best


@dataclasses.dataclass(frozen=True)
class RenderBenchConfig:
    nworld: int = 256  # Robot Parkour Learning distils with 256 worlds
    steps: int = 20  # timed policy steps and timed renders, alternating
    robot: str = "lite3"
    device: str = "cpu"
    seed: int = 0


def bench_render(cfg: RenderBenchConfig) -> dict:
    """The head camera against the physics on the parkour track (every world at a gap or a box),
    in one run: render + pipeline (physics.depth.frame: noise, crop, resize) per frame vs one
    policy step of physics. At the camera's 10 Hz a frame comes every depth.period_s / dt policy
    steps: render_share = that frame's cost over the cost of those steps with it."""
    from learning.recipes import Recipe, env_config
    from physics import depth as depth_camera
    from physics.depth import DepthConfig

    depth_cfg = DepthConfig()
    env_cfg = dataclasses.replace(
        env_config(Recipe(task="multi", robot=cfg.robot, nworld=cfg.nworld, dr="none", device=cfg.device, seed=cfg.seed)),
        depth=depth_cfg,
    )
    rng = np.random.default_rng(cfg.seed)
    with BatchedEnv(env_cfg) as env:
        state = env.reset(jax.random.PRNGKey(cfg.seed))
        frame = jax.jit(depth_camera.frame, static_argnums=2)
        key = jax.random.PRNGKey(cfg.seed)
        step_time = render_time = 0.0
        for k in range(cfg.steps + 1):  # the first of each is warm-up (compile)
            actions = (rng.normal(size=(cfg.nworld, 12)) * 0.5).astype(np.float32)
            t0 = time.perf_counter()
            env.sim.buf["ctrl"][:] = env.targets(actions)
            env.sim.step(env_cfg.substeps)
            t1 = time.perf_counter()
            env.sim.render_depth()
            image = jax.block_until_ready(frame(key, jax.numpy.asarray(env.sim.buf["depth"]), depth_cfg))
            t2 = time.perf_counter()
            if k:
                step_time += t1 - t0
                render_time += t2 - t1
        h, w = env.sim.buf["depth"].shape[1:]
        dt = env.dt
    per_step, per_frame = step_time / cfg.steps, render_time / cfg.steps
    steps_per_frame = depth_cfg.period_s / dt
    return {
        "render_frames_per_s": round(cfg.nworld / per_frame, 1),
        "physics_policy_steps_per_s": round(cfg.nworld / per_step, 1),
        "render_share": round(per_frame / (per_frame + steps_per_frame * per_step), 4),
        "render_resolution": f"{w}x{h}",
        "image": f"{image.shape[2]}x{image.shape[1]}",
        "frames_per_s_of_camera": round(1.0 / depth_cfg.period_s, 1),
        "nworld": cfg.nworld,
        "shards": len(env.sim.shards),
        "device": cfg.device,
    }
