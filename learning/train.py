"""The PPO training loop over any batched env with the physics.env interface.

The env's physics runs in worker processes, so the rollout is a Python loop around one jitted
`act` per step; GAE and all epochs/minibatches of the update are one jitted call per
iteration. Python does only logging and checkpoints at iteration boundaries.

Run folder (durable; `resume` continues exactly from the latest checkpoint):
  config.json     every config, git commit, command line
  metrics.jsonl   one line per iteration: train/..., loss/..., reward/..., env/...
  checkpoint      link to the latest checkpoint-<iteration>/ (learning.checkpoint format, with the
                  collector), every `checkpoint_every` iterations
  checkpoints/iter_NNNNNN/  kept snapshots
  curve.png       learning curve
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Callable, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from flax import serialization, struct

from learning import checkpoint, networks, ppo
from learning.run_folder import git_state
from learning.networks import NetworkConfig
from learning.ppo import PPOConfig, TrainState


class BatchedEnvLike(Protocol):
    obs_dims: dict
    dt: float

    def reset(self, key, levels=None, stagger=False): ...
    def step(self, state, action): ...
    def observe(self, state) -> dict: ...


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    iterations: int = 1500
    checkpoint_every: int = 25
    keep_every: int = 250  # also keep a snapshot every this many iterations
    seed: int = 0
    init_std: float | None = None  # with init_policy: the action noise restarts at this std
    ppo: PPOConfig = PPOConfig()
    network: NetworkConfig = NetworkConfig()


def machine() -> str:
    import os
    import platform

    return f"{platform.machine()}, {len(os.sched_getaffinity(0))} cores, {platform.processor() or 'cpu'}"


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


@struct.dataclass
class Collector:
    """What carries from one rollout to the next: the env's state, the policy's hidden state and
    which worlds start an episode at the next step. Saved with every checkpoint, so a resumed run
    continues the same episodes (an env without `snapshot`/`restore` restarts them)."""

    env_state: object
    h: tuple  # ([B, H], [B, H]), zero where an episode starts
    prev_done: jnp.ndarray  # [B] the last step ended an episode
    # [B] the world's episodes are whole ones: its staggered first one (start_collector) has
    # ended. The training metrics count only those (a staggered episode's return is partial, its
    # length counts the steps it skipped); None: every world (an unstaggered start)
    settled: jnp.ndarray | None = None


def collect(env: BatchedEnvLike, net: NetworkConfig, unroll: int, act, state: TrainState, c: Collector):
    """One rollout of `unroll` steps of every world with the training-time policy (its
    normalisers follow every step). Returns (state, rollout, last_value, collector, info) with
    info = per-step episode ends, summed reward terms and the time spent inside env.step."""
    steps, episode_ends, term_sums = [], [], {}
    env_state, h, prev_done, h0 = c.env_state, c.h, c.prev_done, c.h
    settled = c.settled if c.settled is not None else jnp.ones_like(prev_done)
    key = state.key
    env_time = 0.0  # inside env.step (physics + resets): the env-only share of this iteration
    for _ in range(unroll):
        key, sub = jax.random.split(key)
        state, (action, log_prob, value, mean, h, actor_x, critic_x) = act(state, env.observe(env_state), h, sub)
        action = jax.block_until_ready(action)
        t_env = time.perf_counter()
        env_state = jax.block_until_ready(env.step(env_state, action))
        env_time += time.perf_counter() - t_env
        done = env_state.done
        h = tuple(jnp.where(done[:, None], 0.0, x) for x in h)  # the next step starts an episode
        steps.append((actor_x, critic_x, action, log_prob, value, mean, env_state.reward, done, env_state.truncated, prev_done))
        prev_done = done
        episode_ends.append((done & settled, env_state.last_return, env_state.last_length,
                             getattr(env_state, "last_success", jnp.zeros_like(done)),
                             getattr(env_state, "last_penetration", jnp.zeros((done.shape[0], 2)))))
        settled = settled | done
        for name, v in env_state.terms.items():
            term_sums[name] = term_sums.get(name, 0.0) + jnp.mean(v)
    # the bootstrap value uses the statistics the last step was normalised with, no update
    _, _, last_value, _, _, _, _ = ppo.act(net, state, env.observe(env_state), h, key)
    rollout = ppo.Rollout(*[jnp.stack(col) for col in zip(*steps)], h0=h0, log_std=state.params["params"]["log_std"])
    info = {"episode_ends": episode_ends, "term_sums": term_sums, "env_time": env_time}
    return state.replace(key=key), rollout, last_value, Collector(env_state, h, prev_done, settled), info


def start_collector(env: BatchedEnvLike, nworld: int, net: NetworkConfig, key, levels=None,
                    stagger: bool = False) -> Collector:
    """stagger: the worlds' first episodes end at staggered times (BatchedEnv.reset); they are
    `cut` and left out of the training metrics (Collector.settled)."""
    env_state = env.reset(key, levels=levels if levels is not None and len(levels) == nworld else None, stagger=stagger)
    return Collector(env_state, networks.initial_hidden(net, nworld), jnp.zeros(nworld, bool),
                     ~getattr(env_state, "cut", jnp.zeros(nworld, bool)) if stagger else None)


# what a resume may set without training otherwise: its iteration target and checkpoint cadence
BOOKKEEPING = tuple(f"{part}.{k}" for part in ("train", "distill") for k in ("iterations", "checkpoint_every", "keep_every"))


def config_changes(old: dict, new: dict, prefix: str = "") -> dict:
    """{dotted key: [old, new]} of the settings that differ, bookkeeping aside; a setting or group
    that one side does not record at all (a config from before it existed) is not compared: its
    absence says nothing about the value it had."""
    changes = {}
    for key in sorted(set(old) & set(new)):
        name, a, b = prefix + key, old.get(key), new.get(key)
        if name in BOOKKEEPING:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            changes.update(config_changes(a, b, name + "."))
        elif a != b:
            changes[name] = [a, b]
    return changes


def record_resume(run: Path, iteration: int, settings: dict, config_record: dict | None = None) -> None:
    """Appends the part of a run resumed at `iteration` to its config.json's "resumes": the
    command, code and machine it runs on, its `settings` (top-level groups as the record's, e.g.
    "train"), the env group of `config_record` where it has one, and what they change against
    the part before ("changes")."""
    path = run / "config.json"
    if not path.is_file():
        return
    record = json.loads(path.read_text())
    if config_record and "env" in config_record:
        settings = {**settings, "env": config_record["env"]}
    settings = json.loads(json.dumps(settings))
    entry = {"command": sys.argv, **git_state(), "machine": machine(), "from_iteration": iteration}
    before = next((r["settings"] for r in reversed(record.get("resumes", [])) if "settings" in r),
                  {k: record[k] for k in settings if k in record})
    changed = config_changes(before, settings)
    if changed:  # what the code of this part trains with that the part before did not
        entry["changes"] = changed
    entry["settings"] = settings
    record.setdefault("resumes", []).append(entry)
    path.write_text(json.dumps(record, indent=2))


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
    start_key = jax.random.PRNGKey(cfg.seed + 1)
    if resume:
        if run is None or not (run / "checkpoint").is_dir():
            raise checkpoint.CheckpointError(f"nothing to resume in {run}: no checkpoint/ folder")
        state, levels = checkpoint.load_train_state(run / "checkpoint", state, env.obs_dims)
        truncate_metrics(run, int(state.iteration))
        collector = resume_collector(env, nworld, net, run / "checkpoint", start_key, int(state.iteration), levels,
                                     stagger=True)
    else:
        if init_policy is not None:
            policy = checkpoint.load_policy(init_policy)
            checkpoint.added_groups(policy, net, env.obs_dims)  # refuse before writing anything
            state = state.replace(learning_rate=jnp.asarray(ppo.start_learning_rate(pcfg), jnp.float32))
        collector = start_collector(env, nworld, net, jax.random.fold_in(start_key, 0), stagger=True)
        if init_policy is not None:
            policy = checkpoint.widen(policy, net, env.obs_dims, env.observe(collector.env_state))
            params = policy.params
            if cfg.init_std is not None:
                log_std = jnp.full_like(params["params"]["log_std"], jnp.log(cfg.init_std))
                params = {**params, "params": {**params["params"], "log_std": log_std}}
            state = state.replace(params=params, actor_stats=policy.actor_stats, critic_stats=policy.critic_stats)
    # a start (or a run resumed by code with a floor) below the std floor starts at it: the first
    # update would otherwise jump it there and its KL throttle the learning rate for the iteration
    state = state.replace(params=ppo.floor_std(pcfg, state.params))
    if run is not None:
        run.mkdir(parents=True, exist_ok=True)
        if not resume:
            record = {"train": to_jsonable(cfg), **git_state(), "command": sys.argv, "machine": machine(),
                      **(config_record or {})}
            (run / "config.json").write_text(json.dumps(record, indent=2))
            truncate_metrics(run, 0)  # rows of an earlier start that never reached a checkpoint
        else:
            record_resume(run, int(state.iteration), {"train": to_jsonable(cfg)}, config_record)

    act = jax.jit(functools.partial(ppo.observe_and_act, net))
    update = jax.jit(functools.partial(ppo.update, pcfg, net))
    history = []
    env_steps_per_iter = nworld * pcfg.unroll
    for it in range(int(state.iteration), cfg.iterations):
        t0 = time.perf_counter()
        state, rollout, last_value, collector, info = collect(env, net, pcfg.unroll, act, state, collector)
        collect_time = time.perf_counter() - t0
        state, metrics = update(state, rollout, last_value)
        jax.block_until_ready(state.params)
        total_time = time.perf_counter() - t0
        env_state = collector.env_state
        row = {"iteration": it + 1, "env_steps": (it + 1) * env_steps_per_iter}
        row.update({k: float(v) for k, v in metrics.items()})
        row["train/steps_per_s"] = env_steps_per_iter / total_time
        row["train/collect_steps_per_s"] = env_steps_per_iter / collect_time
        row["train/env_steps_per_s"] = env_steps_per_iter / info["env_time"]
        row["train/iteration_s"] = total_time
        ends, returns, lengths, success, penetration = (np.asarray(jnp.stack(c)) for c in zip(*info["episode_ends"]))
        if ends.any():
            row["train/episode_return"] = float(returns[ends].mean())
            row["train/episode_length"] = float(lengths[ends].mean())
            if getattr(env, "cfg", None) is not None and env.cfg.task != "walk":
                row["env/success_rate"] = float(success[ends].mean())  # physics.episode's one definition
            if getattr(env, "cfg", None) is not None and env.cfg.rewards.penetration():
                # the curriculum's measures: the episode's sums per metre of obstacle passed; the
                # median, since an episode that penetrates after passing ~0 m gives ~1e13 (seen)
                row["env/penetration_depth_per_m"] = float(np.median(penetration[ends][:, 0]))
                row["env/penetration_volume_per_m"] = float(np.median(penetration[ends][:, 1]))
        for name, total in info["term_sums"].items():
            row[f"reward/{name}"] = float(total) / pcfg.unroll
        if hasattr(env, "rollout_metrics"):
            row.update(env.rollout_metrics())
        if hasattr(env_state, "level"):
            row["env/level_mean"] = float(jnp.mean(env_state.level))
        history.append(row)
        if run is not None:
            with open(run / "metrics.jsonl", "a") as f:
                f.write(json.dumps(row) + "\n")
            last = it + 1 == cfg.iterations
            if (it + 1) % cfg.checkpoint_every == 0 or last:
                levels = np.asarray(env_state.level) if hasattr(env_state, "level") else None
                extra = {"collector.msgpack": collector_bytes(env, collector)}
                checkpoint.save(run / "checkpoint", state, net, env.obs_dims, meta or {}, levels, extra)
                if (it + 1) % cfg.keep_every == 0 or last:
                    checkpoint.save(run / "checkpoints" / f"iter_{it + 1:06d}", state, net, env.obs_dims, meta or {}, levels,
                                    link=False)
                plot_curve(run)
        if progress is not None:
            progress(it + 1, row)
    return state, history


def collector_bytes(env: BatchedEnvLike, c: Collector) -> bytes | None:
    """The collector as bytes, or None for an env that cannot snapshot its state."""
    if not hasattr(env, "snapshot"):
        return None
    out = {"env": env.snapshot(c.env_state), "h": c.h, "prev_done": c.prev_done}
    if c.settled is not None:
        out["settled"] = c.settled
    return serialization.to_bytes(jax.device_get(out))


def resume_collector(env: BatchedEnvLike, nworld: int, net: NetworkConfig, ckpt: Path, start_key, iteration: int,
                      levels, stagger: bool = False) -> Collector:
    """The saved collector when the checkpoint has one of this many worlds; otherwise fresh
    episodes (with the saved curriculum levels, staggered as the run started) from a key of the
    iteration."""
    fresh = start_collector(env, nworld, net, jax.random.fold_in(start_key, iteration), levels, stagger=stagger)
    file = ckpt / "collector.msgpack"
    if not (hasattr(env, "restore") and file.is_file()):
        return fresh
    target = {"env": env.snapshot(fresh.env_state), "h": fresh.h, "prev_done": fresh.prev_done}
    try:  # from_bytes checks the tree, not the shapes: those are compared leaf by leaf
        stored = serialization.msgpack_restore(file.read_bytes())
        settled = stored.pop("settled", None)  # absent: written unstaggered, or before staggering
        state = stored.get("env", {}).get("state", {})
        # written before EnvState had the camera stream or the FTG phases: the fresh ones (empty
        # without a camera, unused with joint actions) continue the episodes
        for name in ("depth", "ftg"):
            if isinstance(state, dict) and name not in state and hasattr(fresh.env_state, name):
                state[name] = serialization.to_state_dict(getattr(fresh.env_state, name))
        raw = serialization.from_state_dict(target, stored)
        same = all(np.shape(a) == np.shape(b) for a, b in zip(jax.tree.leaves(raw), jax.tree.leaves(target)))
        same &= settled is None or np.shape(settled) == (nworld,)
    except (ValueError, KeyError, TypeError):
        same = False
    if not same:
        warnings.warn(f"{file} is of another env (number of worlds, observation or state layout): "
                      "the resumed run starts fresh episodes")
        return fresh
    return Collector(env.restore(raw["env"]), tuple(jnp.asarray(x) for x in raw["h"]), jnp.asarray(raw["prev_done"]),
                     None if settled is None else jnp.asarray(settled, bool))


def truncate_metrics(run: Path, iteration: int) -> None:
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
