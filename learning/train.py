"""The PPO training loop over any batched env with the physics.env interface.

The env's physics runs in worker processes, so the rollout is a Python loop around one jitted
`act` per step; GAE and all epochs/minibatches of the update are one jitted call per
iteration. Python does only logging and checkpoints at iteration boundaries.

Run folder (durable; `resume` continues exactly from the latest checkpoint):
  config.json     every config, git commit, command line
  metrics.jsonl   one line per iteration: train/..., loss/..., reward/..., env/...
  checkpoint/     latest (learning.checkpoint format), every `checkpoint_every` iterations
  checkpoints/iter_NNNNNN/  kept snapshots
  curve.png       learning curve
"""

from __future__ import annotations

import dataclasses
import functools
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from learning import checkpoint, networks, ppo
from learning.networks import NetworkConfig
from learning.ppo import PPOConfig, TrainState


class BatchedEnvLike(Protocol):
    obs_dims: dict
    dt: float

    def reset(self, key, levels=None): ...
    def step(self, state, action): ...
    def observe(self, state) -> dict: ...


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    iterations: int = 1500
    checkpoint_every: int = 25
    keep_every: int = 250  # also keep a snapshot every this many iterations
    seed: int = 0
    ppo: PPOConfig = PPOConfig()
    network: NetworkConfig = NetworkConfig()


def _machine() -> str:
    import os
    import platform

    return f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores, {platform.processor() or 'cpu'}"


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def to_jsonable(x):
    if dataclasses.is_dataclass(x):
        return {f.name: to_jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, dict):
        return {k: to_jsonable(v) for k, v in x.items()}
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, (np.generic, np.ndarray)):
        return x.tolist()
    return x


def train(
    env: BatchedEnvLike,
    nworld: int,
    cfg: TrainConfig,
    run_dir: str | Path | None,
    config_record: dict | None = None,
    resume: bool = False,
    init_policy: str | Path | None = None,
    progress: Callable[[int, dict], None] | None = None,
    meta: dict | None = None,
) -> tuple[TrainState, list[dict]]:
    """Trains cfg.iterations iterations in total (resuming counts the ones done).

    init_policy: start from these weights and normalisers (fine-tuning), fresh optimiser.
    Returns the final state and the metrics of the iterations run in this call.
    """
    run = Path(run_dir) if run_dir is not None else None
    net, pcfg = cfg.network, cfg.ppo
    state = ppo.init_state(pcfg, net, env.obs_dims, jax.random.PRNGKey(cfg.seed))
    levels = None
    if resume:
        if run is None or not (run / "checkpoint").is_dir():
            raise checkpoint.CheckpointError(f"nothing to resume in {run}: no checkpoint/ folder")
        state, levels = checkpoint.load_train_state(run / "checkpoint", state)
        _truncate_metrics(run, int(state.iteration))
    elif init_policy is not None:
        policy = checkpoint.load_policy(init_policy)
        checkpoint.added_actor_groups(policy, net, env.obs_dims)  # refuse before writing anything
        if "final_learning_rate" in policy.meta:  # continue at the rate the KL schedule had reached
            state = state.replace(learning_rate=jnp.asarray(policy.meta["final_learning_rate"], jnp.float32))
    if run is not None:
        run.mkdir(parents=True, exist_ok=True)
        if not resume:
            record = {"train": to_jsonable(cfg), "git_commit": git_commit(), "command": sys.argv, "machine": _machine(),
                      **(config_record or {})}
            (run / "config.json").write_text(json.dumps(record, indent=2))

    act = jax.jit(functools.partial(ppo.act, net))
    update = jax.jit(functools.partial(ppo.update, pcfg, net))
    stats_update = jax.jit(lambda s, x: s.update(x))
    start = int(state.iteration)
    env_key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed + 1), start)
    env_state = env.reset(env_key, levels=levels if levels is not None and len(levels) == nworld else None)
    if not resume and init_policy is not None:
        policy = checkpoint.widen_actor(policy, net, env.obs_dims, env.observe(env_state))
        state = state.replace(params=policy.params, actor_stats=policy.actor_stats, critic_stats=policy.critic_stats)
    if not resume and init_policy is None:  # normalisers start from the first observation
        first = env.observe(env_state)
        state = state.replace(
            actor_stats=stats_update(state.actor_stats, networks.concat_groups(first, net.actor_obs)),
            critic_stats=stats_update(state.critic_stats, networks.concat_groups(first, net.critic_obs)),
        )
    h = networks.initial_hidden(net, nworld)
    prev_done = jnp.zeros(nworld, bool)
    history = []
    env_steps_per_iter = nworld * pcfg.unroll
    for it in range(start, cfg.iterations):
        t0 = time.perf_counter()
        steps = []
        h0 = h
        key = state.key
        episode_ends = []  # (done, last_return, last_length) per step, read once after the rollout
        term_sums: dict = {}
        env_time = 0.0  # inside env.step (physics + resets): the env-only share of this iteration
        for _ in range(pcfg.unroll):
            key, sub = jax.random.split(key)
            obs = env.observe(env_state)
            action, log_prob, value, mean, h, actor_x, critic_x = act(state, obs, h, sub)
            action = jax.block_until_ready(action)
            t_env = time.perf_counter()
            env_state = jax.block_until_ready(env.step(env_state, action))
            env_time += time.perf_counter() - t_env
            done = env_state.done
            h = tuple(jnp.where(done[:, None], 0.0, x) for x in h)
            steps.append((actor_x, critic_x, action, log_prob, value, mean, env_state.reward, done, env_state.truncated, prev_done))
            prev_done = done
            episode_ends.append((done, env_state.last_return, env_state.last_length))
            for name, v in env_state.terms.items():
                term_sums[name] = term_sums.get(name, 0.0) + jnp.mean(v)
        collect_time = time.perf_counter() - t0
        last_obs = env.observe(env_state)
        _, _, last_value, _, _, _, _ = act(state, last_obs, h, key)
        cols = [jnp.stack(c) for c in zip(*steps)]
        rollout = ppo.Rollout(*cols, h0=h0, log_std=state.params["params"]["log_std"])
        state = state.replace(key=key)
        state, metrics = update(state, rollout, last_value)
        # normalisers follow the data; the next rollout uses the new statistics
        state = _update_stats(state, rollout, stats_update)
        jax.block_until_ready(state.params)
        total_time = time.perf_counter() - t0
        row = {"iteration": it + 1, "env_steps": (it + 1) * env_steps_per_iter}
        row.update({k: float(v) for k, v in metrics.items()})
        row["train/steps_per_s"] = env_steps_per_iter / total_time
        row["train/collect_steps_per_s"] = env_steps_per_iter / collect_time
        row["train/env_steps_per_s"] = env_steps_per_iter / env_time
        row["train/iteration_s"] = total_time
        ends, returns, lengths = (np.asarray(jnp.stack(c)) for c in zip(*episode_ends))
        if ends.any():
            row["train/episode_return"] = float(returns[ends].mean())
            row["train/episode_length"] = float(lengths[ends].mean())
        for name, total in term_sums.items():
            row[f"reward/{name}"] = float(total) / pcfg.unroll
        if hasattr(env_state, "level"):
            row["env/level_mean"] = float(jnp.mean(env_state.level))
        history.append(row)
        if run is not None:
            with open(run / "metrics.jsonl", "a") as f:
                f.write(json.dumps(row) + "\n")
            last = it + 1 == cfg.iterations
            if (it + 1) % cfg.checkpoint_every == 0 or last:
                levels = np.asarray(env_state.level) if hasattr(env_state, "level") else None
                checkpoint.save(run / "checkpoint", state, net, env.obs_dims, meta or {}, levels)
                if (it + 1) % cfg.keep_every == 0 or last:
                    checkpoint.save(run / "checkpoints" / f"iter_{it + 1:06d}", state, net, env.obs_dims, meta or {}, levels)
                plot_curve(run)
        if progress is not None:
            progress(it + 1, row)
    return state, history


def _update_stats(state: TrainState, rollout: ppo.Rollout, stats_update) -> TrainState:
    """Update the running normalisers with this rollout's raw inputs (recovered from the stored
    normalised ones with the statistics they were normalised with; clipping at 5 sigma loses
    only outliers)."""
    a, c = state.actor_stats, state.critic_stats
    raw_actor = rollout.actor_x * jnp.sqrt(a.var + 1e-8) + a.mean
    raw_critic = rollout.critic_x * jnp.sqrt(c.var + 1e-8) + c.mean
    return state.replace(actor_stats=stats_update(a, raw_actor), critic_stats=stats_update(c, raw_critic))


def _truncate_metrics(run: Path, iteration: int) -> None:
    """Drop metric rows past the checkpoint (a kill between the two writes would repeat them)."""
    rows = [r for r in read_metrics(run) if r["iteration"] <= iteration]
    tmp = run / "metrics.jsonl.tmp"
    tmp.write_text("".join(json.dumps(r) + "\n" for r in rows))
    tmp.replace(run / "metrics.jsonl")


def read_metrics(run_dir: str | Path) -> list[dict]:
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            rows.append(json.loads(line))
    return rows


def plot_curve(run_dir: str | Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in read_metrics(run_dir) if "train/episode_return" in r]
    if not rows:
        return None
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    steps = [r["env_steps"] / 1e6 for r in rows]
    ax[0].plot(steps, [r["train/episode_return"] for r in rows])
    ax[0].set_xlabel("env steps (M)")
    ax[0].set_ylabel("episode return")
    ax[1].plot(steps, [r["train/episode_length"] for r in rows])
    ax[1].set_xlabel("env steps (M)")
    ax[1].set_ylabel("episode length (steps)")
    fig.tight_layout()
    out = Path(run_dir) / "curve.png"
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
