"""MAML pre-training (seed 002 Algorithm 1) on a batched env: a design-conditioned meta-policy.

One outer iteration, with M designs side by side (world i runs design i % M):
  1. collect `unroll` steps with theta                                   (the inner data)
  2. theta'_m = theta - alpha grad L_pg(theta; inner data of design m)   (learning.maml.adapt, vmapped)
  3. collect `unroll` more steps of the same episodes, world i acting with theta'_{i % M}
  4. `epochs` Adam steps on the meta objective mean_m L_ppo(adapt(theta; inner_m); outer_m),
     second order through the adaptation unless MAMLConfig.first_order (learning.maml)
The PPO loss (learning.ppo.ppo_loss: clipped surrogate against the log-probs theta'_m collected
with, clipped value loss, entropy) is the outer loss; the critic is not adapted (the inner
vanilla policy gradient does not reach it) and also fits the inner data's returns. The outer
learning rate follows the same adaptive-KL rule as PPO.

A design set is kept for `keep` outer iterations (its episodes run on across them; meta_config
makes a set last at least one episode), then M new designs are drawn uniformly from the env's DR
box and the env is rebuilt with the curriculum levels the worlds had reached. The checkpoint is
an ordinary policy (learning.checkpoint), so eval, finetune and search read it like any other
(zero-shot: they do not adapt it).

Where this differs from seed 002's Algorithm 1 / Finn et al.'s MAML-RL, and why: a design set
serves `keep` outer updates, not one (seconds-long episodes need more steps than one update's
2 x unroll, and a rebuilt env restarts them); the outer data D' continues the inner data's
episodes instead of fresh ones; the outer step is PPO-clip with epochs and an adaptive-KL rate
(Finn et al.: TRPO); the inner advantages are GAE on a learned critic, normalised per design
(Finn et al.: a linear baseline); the designs are the four leg scales xi.

Shapes: T = unroll, B = worlds, M = designs, b = B / M worlds per design.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from learning import checkpoint, maml, networks, ppo
from learning.maml import MAMLConfig
from learning.networks import ActorCritic
from learning.ppo import Rollout, TrainState
from learning.recipes import Recipe, env_config
from physics.env_config import EnvConfig
from learning.run_folder import git_state
from learning.train import (TrainConfig, collect, collector_bytes, machine, plot_curve, resume_collector,
                            start_collector, to_jsonable, truncate_metrics)


@dataclasses.dataclass(frozen=True)
class MetaConfig:
    designs: int = 8  # M per outer iteration (seed 002 samples a batch of designs per update)
    keep: int = 10  # outer iterations one design set is kept before M new ones are drawn
    # Adam steps on the meta objective per outer iteration (full batch): PPO's 5 passes over the
    # data (its 5 epochs x 4 minibatches are 20 steps of a quarter each)
    epochs: int = 5
    maml: MAMLConfig = MAMLConfig()
    xi_low: float = 0.6
    xi_high: float = 1.4


def meta_config(r: Recipe) -> MetaConfig:
    """learning.meta's config of a maml recipe: designs drawn from the pre-training box, a set
    kept for at least one episode (a walking episode is 1000 steps, 21 outer iterations)."""
    env = env_config(r)
    episode_steps = int(round(env.episode_s / (env.options.timestep * env.substeps)))
    keep = max(MetaConfig.keep, -(-episode_steps // (2 * r.unroll)))
    return MetaConfig(designs=r.meta_designs, keep=keep, maml=MAMLConfig(inner_lr=r.inner_lr, first_order=r.first_order),
                      xi_low=env.dr.xi_low, xi_high=env.dr.xi_high)


def design_env(r: Recipe, designs) -> EnvConfig:
    """env_config(r) with world i at designs[i % len(designs)] (no design DR)."""
    env = env_config(r)
    return dataclasses.replace(env, dr=dataclasses.replace(env.dr, mode="none", designs=tuple(map(tuple, designs))))


def blocks(x: jnp.ndarray, m: int, axis: int = 0) -> jnp.ndarray:
    """World axis `axis` of x (size B, world i of design i % m) -> a leading design axis:
    [..., B, ...] -> [m, ..., B / m, ...]."""
    x = jnp.moveaxis(x, axis, 0)
    x = x.reshape(x.shape[0] // m, m, *x.shape[1:])  # [b, m, ...]: world i = (i // m, i % m)
    return jnp.moveaxis(jnp.moveaxis(x, 1, 0), 1, axis + 1)


def unblocks(x: jnp.ndarray, axis: int = 0) -> jnp.ndarray:
    """Inverse of `blocks`: [m, ..., b, ...] (world axis at axis + 1) -> [..., B, ...]."""
    x = jnp.moveaxis(jnp.moveaxis(x, axis + 1, 0), 1, 1)  # [b, m, ...]
    return jnp.moveaxis(x.reshape(x.shape[0] * x.shape[1], *x.shape[2:]), 0, axis)


def design_set(cfg: MetaConfig, seed: int, index: int) -> tuple[tuple[float, ...], ...]:
    """The `index`-th set of M designs of a run (a pure function of the seed: resume draws the same)."""
    rng = np.random.default_rng([seed, index])
    return tuple(tuple(float(v) for v in row) for row in rng.uniform(cfg.xi_low, cfg.xi_high, (cfg.designs, 4)))


def _rollout_blocks(r: Rollout, m: int) -> Rollout:
    """A rollout [T, B, ...] as per-design rollouts [m, T, b, ...] (h0 [m, b, H], log_std [m, A])."""
    log_std = r.log_std if r.log_std.ndim == 2 else jnp.broadcast_to(r.log_std, (m, *r.log_std.shape))
    fields = {f.name: blocks(getattr(r, f.name), m, axis=1) for f in dataclasses.fields(r) if f.name not in ("h0", "log_std")}
    return Rollout(**fields, h0=tuple(blocks(h, m) for h in r.h0), log_std=log_std)


def _advantages(pcfg, r: Rollout, last_value, m: int):
    """GAE per world, normalised per design (each design is a task): ([m, T, b], [m, T, b])."""
    adv, ret = ppo.gae(r.reward, r.value, r.done, r.truncated, last_value, pcfg.gamma, pcfg.lam)
    adv, ret = blocks(adv, m, axis=1), blocks(ret, m, axis=1)
    mean = adv.mean(axis=(1, 2), keepdims=True)
    std = adv.std(axis=(1, 2), keepdims=True)
    return (adv - mean) / (std + 1e-8), ret


def _inner_batch(r: Rollout, adv) -> dict:
    """learning.maml.pg_loss's batch of one design (fields of a per-design rollout)."""
    return {"actor_x": r.actor_x, "critic_x": r.critic_x, "action": r.action, "advantage": adv,
            "prev_done": r.prev_done, "h0": r.h0}


def adapted_params(net, mcfg: MAMLConfig, params, inner: Rollout, adv):
    """theta'_m for every design: params with a leading [m] axis."""
    model = ActorCritic(net)
    loss = lambda p, batch: maml.pg_loss(p, model, batch)  # noqa: E731
    return jax.vmap(lambda r, a: maml.adapt(params, loss, _inner_batch(r, a), mcfg))(inner, adv)


def observe_and_act_adapted(net, m: int, state: TrainState, obs: dict, h, key, adapted):
    """learning.ppo.observe_and_act with world i acting by adapted[i % m] ([m]-stacked params)."""
    state = ppo.follow_inputs(net, state, obs)
    model = ActorCritic(net)
    actor_x = networks.inputs(obs, net.actor_obs, state.actor_stats)
    critic_x = networks.inputs(obs, net.critic_obs, state.critic_stats)
    no_reset = jnp.zeros((1, actor_x.shape[0] // m), bool)

    def one(p, a, c, hm):
        mean, value, h_new = model.apply(p, a[None], c[None], no_reset, hm)
        return mean[0], value[0], h_new

    mean, value, h = jax.vmap(one)(adapted, blocks(actor_x, m), blocks(critic_x, m), tuple(blocks(x, m) for x in h))
    mean, value, h = unblocks(mean), unblocks(value), tuple(unblocks(x) for x in h)
    log_std = unblocks(jnp.broadcast_to(adapted["params"]["log_std"][:, None], (m, actor_x.shape[0] // m, mean.shape[-1])))
    action = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    return state, (action, networks.gaussian_log_prob(mean, log_std, action), value, mean, h, actor_x, critic_x)


def meta_loss(params, net, pcfg, mcfg: MAMLConfig, inner: Rollout, inner_adv, inner_ret, outer: Rollout, outer_adv,
              outer_ret):
    """mean_m ppo_loss(adapt(params; inner_m); outer_m) + the critic's clipped value loss on the
    inner data (its returns), (loss, metrics)."""
    model = ActorCritic(net)
    pg = lambda p, batch: maml.pg_loss(p, model, batch)  # noqa: E731

    def one(r_in, a_in, r_out, a_out, ret_out):
        adapted = maml.adapt(params, pg, _inner_batch(r_in, a_in), mcfg)
        return ppo.ppo_loss(adapted, model, pcfg, r_out, a_out, ret_out)

    losses, metrics = jax.vmap(one)(inner, inner_adv, outer, outer_adv, outer_ret)

    def inner_value(r, ret):
        _, value, _ = ppo.recompute(params, model, r)
        return ppo.critic_loss(pcfg, value, r.value, ret)

    value_inner = jnp.mean(jax.vmap(inner_value)(inner, inner_ret))
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["loss/value_inner"] = value_inner
    return jnp.mean(losses) + pcfg.value_coef * value_inner, metrics


def meta_update(pcfg, mcfg: MetaConfig, net, state: TrainState, inner: Rollout, inner_last, outer: Rollout, outer_last):
    """`mcfg.epochs` Adam steps on the meta objective (adaptive-KL rate as ppo.update)."""
    m = mcfg.designs
    inner_adv, inner_ret = _advantages(pcfg, inner, inner_last, m)
    outer_adv, outer_ret = _advantages(pcfg, outer, outer_last, m)
    inner_b, outer_b = _rollout_blocks(inner, m), _rollout_blocks(outer, m)
    optimizer = ppo.make_optimizer(pcfg)
    grad_fn = jax.value_and_grad(meta_loss, has_aux=True)

    def epoch(carry, k):
        params, opt_state, lr = carry
        (_, metrics), grads = grad_fn(params, net, pcfg, mcfg.maml, inner_b, inner_adv, inner_ret, outer_b, outer_adv,
                                      outer_ret)
        # from the KL the earlier epochs made (epoch 0's is 0 by construction)
        lr = jnp.where(k > 0, ppo.adapt_learning_rate(pcfg, lr, metrics["loss/kl"]), lr)
        opt_state[1].hyperparams["learning_rate"] = lr
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (ppo.floor_std(pcfg, optax.apply_updates(params, updates)), opt_state, lr), metrics

    (params, opt_state, lr), metrics = jax.lax.scan(epoch, (state.params, state.opt_state, state.learning_rate),
                                                    jnp.arange(mcfg.epochs))
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["train/learning_rate"] = lr
    metrics["train/action_std"] = jnp.mean(jnp.exp(params["params"]["log_std"]))
    metrics["meta/inner_reward"] = inner.reward.mean()  # per step, theta
    metrics["meta/outer_reward"] = outer.reward.mean()  # per step, theta'_m
    return state.replace(params=params, opt_state=opt_state, learning_rate=lr, iteration=state.iteration + 1), metrics


def train_meta(
    make_env: Callable,
    nworld: int,
    cfg: TrainConfig,
    mcfg: MetaConfig,
    run_dir: str | Path | None,
    config_record: dict | None = None,
    resume: bool = False,
    progress: Callable[[int, dict], None] | None = None,
    meta: dict | None = None,
) -> tuple[TrainState, list[dict]]:
    """cfg.iterations outer iterations in total (resuming counts the ones done). make_env(designs)
    -> an env (physics.env interface, closed here) whose world i has designs[i % len(designs)].
    Run folder as learning.train's; env_steps count both collections of every iteration."""
    if nworld % mcfg.designs:
        raise ValueError(f"{nworld} worlds do not split into {mcfg.designs} designs")
    run = Path(run_dir) if run_dir is not None else None
    net, pcfg = cfg.network, cfg.ppo
    act = jax.jit(functools.partial(ppo.observe_and_act, net))
    act_adapted = jax.jit(functools.partial(observe_and_act_adapted, net, mcfg.designs))
    adapt = jax.jit(functools.partial(_adapt_from_rollout, pcfg, mcfg, net))
    update = jax.jit(functools.partial(meta_update, pcfg, mcfg, net))
    start_key = jax.random.PRNGKey(cfg.seed + 1)
    env, history, block = None, [], -1
    try:
        env = make_env(design_set(mcfg, cfg.seed, 0))
        state = ppo.init_state(pcfg, net, env.obs_dims, jax.random.PRNGKey(cfg.seed))
        collector, levels = None, None
        if resume:
            if run is None or not (run / "checkpoint").is_dir():
                raise checkpoint.CheckpointError(f"nothing to resume in {run}: no checkpoint/ folder")
            stored = json.loads((run / "config.json").read_text()).get("meta_learning") if (run / "config.json").is_file() else None
            mine = json.loads(json.dumps(to_jsonable(mcfg)))
            if stored is not None and stored != mine:  # e.g. another number of meta epochs: not the same run
                raise ValueError(f"{run} was trained with other meta-learning settings ({stored}) than these ({mine}); "
                                 "use another run folder")
            state, levels = checkpoint.load_train_state(run / "checkpoint", state, env.obs_dims)
            truncate_metrics(run, int(state.iteration))
        elif run is not None:
            run.mkdir(parents=True, exist_ok=True)
            record = {"train": to_jsonable(cfg), "meta_learning": to_jsonable(mcfg), **git_state(), "command": sys.argv,
                      "machine": machine(), **(config_record or {})}
            (run / "config.json").write_text(json.dumps(record, indent=2))
            truncate_metrics(run, 0)
        steps_per_iter = 2 * nworld * pcfg.unroll
        for it in range(int(state.iteration), cfg.iterations):
            if it // mcfg.keep != block:  # a new design set: its env, its episodes
                if collector is not None and hasattr(collector.env_state, "level"):
                    levels = np.asarray(collector.env_state.level)  # the curriculum goes on with the new designs
                if block >= 0 or it // mcfg.keep > 0:  # (the env made above has set 0)
                    env.close()
                    env = make_env(design_set(mcfg, cfg.seed, it // mcfg.keep))
                block = it // mcfg.keep
                if resume and it == int(state.iteration) and it % mcfg.keep:
                    collector = resume_collector(env, nworld, net, run / "checkpoint", start_key, it, levels)
                else:
                    collector = start_collector(env, nworld, net, jax.random.fold_in(start_key, block), levels)
            state, inner, inner_last, collector, info_in = collect(env, net, pcfg.unroll, act, state, collector)
            adapted = adapt(state.params, inner, inner_last)
            state, outer, outer_last, collector, info_out = collect(
                env, net, pcfg.unroll, functools.partial(act_adapted, adapted=adapted), state, collector)
            outer = outer.replace(log_std=adapted["params"]["log_std"])
            state, metrics = update(state, inner, inner_last, outer, outer_last)
            row = {"iteration": it + 1, "env_steps": (it + 1) * steps_per_iter,
                   "meta/designs": [list(x) for x in design_set(mcfg, cfg.seed, block)]}
            row.update({k: float(v) for k, v in metrics.items()})
            row["meta/adaptation_gain"] = row["meta/outer_reward"] - row["meta/inner_reward"]
            ends, returns, lengths = (np.concatenate([np.asarray(e[k]) for info in (info_in, info_out)
                                                      for e in info["episode_ends"]]) for k in range(3))
            if ends.any():
                row["train/episode_return"] = float(returns[ends].mean())
                row["train/episode_length"] = float(lengths[ends].mean())
            history.append(row)
            if run is not None:
                with open(run / "metrics.jsonl", "a") as f:
                    f.write(json.dumps(row) + "\n")
                if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations:
                    env_state = collector.env_state
                    levels = np.asarray(env_state.level) if hasattr(env_state, "level") else None
                    checkpoint.save(run / "checkpoint", state, net, env.obs_dims, meta or {}, levels,
                                    {"collector.msgpack": collector_bytes(env, collector)})
                    if (it + 1) % cfg.keep_every == 0 or it + 1 == cfg.iterations:
                        checkpoint.save(run / "checkpoints" / f"iter_{it + 1:06d}", state, net, env.obs_dims, meta or {},
                                        levels, link=False)
                    plot_curve(run)
            if progress is not None:
                progress(it + 1, row)
    finally:
        if env is not None:
            env.close()
    return state, history


def _adapt_from_rollout(pcfg, mcfg: MetaConfig, net, params, inner: Rollout, inner_last):
    adv, _ = _advantages(pcfg, inner, inner_last, mcfg.designs)
    return adapted_params(net, mcfg.maml, params, _rollout_blocks(inner, mcfg.designs), adv)


def adaptation_rewards(policy, env, pcfg, maml_cfg: MAMLConfig, steps: int, seed: int = 0, warmup: int = 0) -> list[float]:
    """(steps + 1,) mean reward per env step after k = 0..steps adaptation steps, with every world
    of `env` at the held-out design: step k collects `pcfg.unroll` steps of every world with
    theta_k (the same fresh-then-continuing episodes throughout, normalisers following as in
    meta-training), records their mean reward and takes meta-training's inner step on them
    (vanilla policy gradient, GAE advantages normalised, alpha = maml_cfg.inner_lr). Any policy
    (meta, naive, specialist) adapts the same way, so the curves compare like with like.
    warmup: rollouts with theta_0 before k = 0, neither recorded nor adapted on: the episodes
    start at rest, so without them step k is also the k-th stretch of the episode (the start's
    lower reward would read as adaptation). inner_lr 0 gives that time-only control curve."""
    net = policy.network
    state = ppo.init_state(pcfg, net, env.obs_dims, jax.random.PRNGKey(seed))
    state = state.replace(params=policy.params, actor_stats=policy.actor_stats, critic_stats=policy.critic_stats)
    act = jax.jit(functools.partial(ppo.observe_and_act, net))
    model = ActorCritic(net)
    pg = lambda p, batch: maml.pg_loss(p, model, batch)  # noqa: E731

    @jax.jit
    def step(params, r: Rollout, last_value):
        adv, _ = _advantages(pcfg, r, last_value, 1)
        one = _rollout_blocks(r, 1)
        return maml.adapt(params, pg, _inner_batch(jax.tree.map(lambda x: x[0], one), adv[0]), maml_cfg)

    nworld = env.cfg.nworld if hasattr(env, "cfg") else env.nworld
    collector = start_collector(env, nworld, net, jax.random.PRNGKey(seed + 1))
    for _ in range(warmup):
        state, _, _, collector, _ = collect(env, net, pcfg.unroll, act, state, collector)
    rewards = []
    for k in range(steps + 1):
        state, r, last, collector, _ = collect(env, net, pcfg.unroll, act, state, collector)
        rewards.append(float(r.reward.mean()))
        if k < steps:
            state = state.replace(params=step(state.params, r, last))
    return rewards
