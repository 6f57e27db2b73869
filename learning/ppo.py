"""PPO (rsl_rl flavour) in JAX: GAE with a configurable discount, clipped surrogate, clipped
value loss, entropy bonus, grad-norm clip, adaptive-KL learning rate, running normalisation.

Shapes: T = steps per rollout, B = worlds. `done[t]` = the episode ended after step t
(terminated or truncated); `truncated[t]` = it ended by time-out, where the value is bootstrapped.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import optax
from flax import struct

from learning import networks
from learning.networks import ActorCritic, NetworkConfig


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Defaults: rsl_rl / legged_gym, except gamma (seed 000's gamma_reg = 0.98 in pre-training)."""

    gamma: float = 0.98  # discount regularisation; 0.99 is the standard value
    lam: float = 0.95
    clip: float = 0.2
    value_clip: bool = True
    value_coef: float = 1.0
    entropy_coef: float = 0.01
    learning_rate: float = 1e-3
    schedule: str = "adaptive"  # "adaptive" (KL) or "fixed"
    desired_kl: float = 0.01
    max_grad_norm: float = 1.0
    epochs: int = 5
    minibatches: int = 4
    unroll: int = 24  # steps per world per iteration
    # the action std is held at or above this after every optimiser step (Robot Parkour Learning's
    # clip_min_std, 0.2 for its skills, with entropy_coef 0); None: no floor (rsl_rl)
    min_std: float | None = None


NORMALIZE_CLIP = 5.0  # sigma


@struct.dataclass
class RunningStats:
    """Welford running mean/variance of an input vector."""

    mean: jnp.ndarray
    var: jnp.ndarray
    count: jnp.ndarray

    @staticmethod
    def zeros(dim: int) -> "RunningStats":
        return RunningStats(jnp.zeros(dim), jnp.ones(dim), jnp.asarray(1e-4))

    def update(self, x: jnp.ndarray) -> "RunningStats":
        x = x.reshape(-1, x.shape[-1])
        n = x.shape[0]
        mean, var = x.mean(0), x.var(0)
        delta = mean - self.mean
        total = self.count + n
        new_mean = self.mean + delta * n / total
        m2 = self.var * self.count + var * n + delta**2 * self.count * n / total
        return RunningStats(new_mean, m2 / total, total)

    def normalize(self, x: jnp.ndarray) -> jnp.ndarray:
        return jnp.clip((x - self.mean) / jnp.sqrt(self.var + 1e-8), -NORMALIZE_CLIP, NORMALIZE_CLIP)


@struct.dataclass
class TrainState:
    params: dict
    opt_state: optax.OptState
    actor_stats: RunningStats
    critic_stats: RunningStats
    learning_rate: jnp.ndarray
    key: jnp.ndarray
    iteration: jnp.ndarray


@struct.dataclass
class Rollout:
    """One iteration's data, [T, B, ...]; inputs already normalised as the policy saw them."""

    actor_x: jnp.ndarray
    critic_x: jnp.ndarray
    action: jnp.ndarray
    log_prob: jnp.ndarray
    value: jnp.ndarray
    mean: jnp.ndarray
    reward: jnp.ndarray
    done: jnp.ndarray
    truncated: jnp.ndarray
    prev_done: jnp.ndarray  # done of the step before: step t starts an episode (GRU carry zeroed)
    h0: tuple  # hidden state entering the rollout, ([B, H], [B, H])
    log_std: jnp.ndarray  # (A,) the policy's log std while collecting


def make_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
    return optax.chain(
        optax.clip_by_global_norm(cfg.max_grad_norm),
        optax.inject_hyperparams(optax.adam)(learning_rate=cfg.learning_rate),
    )


def init_state(cfg: PPOConfig, net: NetworkConfig, obs_dims: dict[str, int], key) -> TrainState:
    key, sub = jax.random.split(key)
    params = networks.init_params(net, obs_dims, sub)
    return TrainState(
        params=params,
        opt_state=make_optimizer(cfg).init(params),
        actor_stats=RunningStats.zeros(networks.vector_dim(obs_dims, net.actor_obs)),
        critic_stats=RunningStats.zeros(networks.vector_dim(obs_dims, net.critic_obs)),
        learning_rate=jnp.asarray(cfg.learning_rate),
        key=key,
        iteration=jnp.asarray(0),
    )


# ---------------------------------------------------------------------------------------------
# Losses


def gae(reward, value, done, truncated, last_value, gamma: float, lam: float):
    """Generalised advantage estimation (seed 000: A^gamma and delta^gamma with gamma_reg).

    reward, value, done, truncated: [T, B]; last_value: [B] (value of the observation after the
    last step). Time-outs bootstrap with gamma * V(s_t) (rsl_rl). Returns (advantages, returns).
    """
    reward = reward + gamma * value * truncated
    not_done = 1.0 - done.astype(reward.dtype)
    next_value = jnp.concatenate([value[1:], last_value[None]], axis=0)
    delta = reward + gamma * next_value * not_done - value

    def back(carry, inputs):
        d, nd = inputs
        adv = d + gamma * lam * nd * carry
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(last_value), (delta, not_done), reverse=True)
    return adv, adv + value


def recompute(params, model: ActorCritic, batch: Rollout):
    """The policy's log-prob of the collected actions, its value and mean, [T, b] each, on the
    stored inputs with the GRU reset where collection reset it (a step after a done)."""
    mean, value, _ = model.apply(params, batch.actor_x, batch.critic_x, batch.prev_done, batch.h0)
    return networks.gaussian_log_prob(mean, params["params"]["log_std"], batch.action), value, mean


def critic_loss(cfg: PPOConfig, value, collected_value, returns):
    """The value loss, clipped around the values collected with (rsl_rl) when cfg.value_clip."""
    if not cfg.value_clip:
        return jnp.mean((value - returns) ** 2)
    v_clipped = collected_value + jnp.clip(value - collected_value, -cfg.clip, cfg.clip)
    return jnp.mean(jnp.maximum((value - returns) ** 2, (v_clipped - returns) ** 2))


LR_BOUNDS = (1e-5, 1e-2)  # the adaptive schedule's range (rsl_rl)


def adapt_learning_rate(cfg: PPOConfig, lr, kl):
    """rsl_rl's adaptive-KL rule: /1.5 above 2 x desired_kl, x1.5 below half of it, in LR_BOUNDS."""
    if cfg.schedule != "adaptive":
        return lr
    lr = jnp.where(kl > 2 * cfg.desired_kl, lr / 1.5, jnp.where(kl < cfg.desired_kl / 2, lr * 1.5, lr))
    return jnp.clip(lr, *LR_BOUNDS)


def start_learning_rate(cfg: PPOConfig) -> float:
    """The learning rate of a run that starts from a trained policy (--init, a fine-tune): the
    adaptive schedule's floor, which the schedule raises x1.5 a minibatch while the KL stays under
    half its target (the working rate within the first iteration). Its optimiser is fresh, and a
    fresh Adam's first steps move every weight by the whole rate (m / sqrt(v) = +-1): started at
    the rate the policy's training had reached (2e-4-4e-4) the first iteration's KL was 2.5-7.6,
    at a distillation's 1e-3 35-119, with 82-95 % of the samples clipped (runs/tilt-hard8,
    tilt-hard9, climb-gru-s-ppo, session 23): a distilled climb GRU passing 78 % of its boxes
    under its own noise fell to 0-11 % and spent 20 iterations relearning."""
    return LR_BOUNDS[0] if cfg.schedule == "adaptive" else cfg.learning_rate


def ppo_loss(params, model: ActorCritic, cfg: PPOConfig, batch: Rollout, advantages, returns):
    """Returns (loss, metrics) over a minibatch of whole sequences [T, b]."""
    log_prob, value, mean = recompute(params, model, batch)
    log_std = params["params"]["log_std"]
    ratio = jnp.exp(log_prob - batch.log_prob)
    surrogate = -advantages * ratio
    clipped = -advantages * jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip)
    policy_loss = jnp.mean(jnp.maximum(surrogate, clipped))
    value_loss = critic_loss(cfg, value, batch.value, returns)
    entropy = networks.gaussian_entropy(log_std)
    loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
    kl = jnp.mean(networks.gaussian_kl(batch.mean, batch.log_std, mean, log_std))
    return loss, {
        "loss/policy": policy_loss,
        "loss/value": value_loss,
        "loss/entropy": entropy,
        "loss/kl": jax.lax.stop_gradient(kl),
        "loss/clip_fraction": jnp.mean(jnp.abs(ratio - 1) > cfg.clip),
    }


# ---------------------------------------------------------------------------------------------
# Acting and updating


def act(net: NetworkConfig, state: TrainState, obs: dict, h, key, deterministic: bool = False):
    """One policy step for B worlds: returns action, log_prob, value, mean, h', actor_x, critic_x.
    h must already be zero for worlds starting an episode."""
    model = ActorCritic(net)
    actor_x = networks.inputs(obs, net.actor_obs, state.actor_stats)
    critic_x = networks.inputs(obs, net.critic_obs, state.critic_stats)
    no_reset = jnp.zeros((1, actor_x.shape[0]), bool)
    mean, value, h = model.apply(state.params, actor_x[None], critic_x[None], no_reset, h)
    mean, value = mean[0], value[0]
    log_std = state.params["params"]["log_std"]
    noise = jax.random.normal(key, mean.shape)
    action = mean if deterministic else mean + jnp.exp(log_std) * noise
    return action, networks.gaussian_log_prob(mean, log_std, action), value, mean, h, actor_x, critic_x


def observe_and_act(net: NetworkConfig, state: TrainState, obs: dict, h, key):
    """Training-time `act`: the normalisers first take in this step's raw inputs (rsl_rl's
    empirical normalisation), then the policy acts on them normalised. Normalising with stats
    seeded by one reset frame (joint velocities all zero) clipped ~99% of those inputs at 5
    sigma for the first iterations. Returns (state with new stats, act's outputs)."""
    state = follow_inputs(net, state, obs)
    return state, act(net, state, obs, h, key)


def follow_inputs(net: NetworkConfig, state: TrainState, obs: dict) -> TrainState:
    """The actor's and critic's normalisers take in this step's raw inputs."""
    return state.replace(
        actor_stats=state.actor_stats.update(networks.concat_groups(obs, networks.vector_groups(net.actor_obs))),
        critic_stats=state.critic_stats.update(networks.concat_groups(obs, networks.vector_groups(net.critic_obs))),
    )


def clip_fraction(x: jnp.ndarray, limit: float = NORMALIZE_CLIP) -> jnp.ndarray:
    """The largest, over input dimensions, fraction of samples of x [..., D] at the clip."""
    return jnp.max(jnp.mean(jnp.abs(x.reshape(-1, x.shape[-1])) >= limit * (1 - 1e-6), axis=0))


def floor_std(cfg: PPOConfig, params):
    """params with the action std raised to cfg.min_std where it is below (log space); as they
    are without a floor."""
    if cfg.min_std is None:
        return params
    log_std = jnp.maximum(params["params"]["log_std"], jnp.log(cfg.min_std))
    return {**params, "params": {**params["params"], "log_std": log_std}}


def update(cfg: PPOConfig, net: NetworkConfig, state: TrainState, rollout: Rollout, last_value):
    """Epochs x minibatches of PPO over whole sequences (minibatches split the worlds)."""
    model = ActorCritic(net)
    optimizer = make_optimizer(cfg)
    advantages, returns = gae(rollout.reward, rollout.value, rollout.done, rollout.truncated, last_value, cfg.gamma, cfg.lam)
    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    batch = rollout.actor_x.shape[1]
    mb = batch // cfg.minibatches
    grad_fn = jax.value_and_grad(functools.partial(ppo_loss, model=model, cfg=cfg), has_aux=True)

    def minibatch_step(carry, idx):
        params, opt_state, lr = carry
        take = lambda x: jnp.take(x, idx, axis=1)  # noqa: E731
        sub = Rollout(
            actor_x=take(rollout.actor_x),
            critic_x=take(rollout.critic_x),
            action=take(rollout.action),
            log_prob=take(rollout.log_prob),
            value=take(rollout.value),
            mean=take(rollout.mean),
            reward=take(rollout.reward),
            done=take(rollout.done),
            truncated=take(rollout.truncated),
            prev_done=take(rollout.prev_done),
            h0=tuple(jnp.take(h, idx, axis=0) for h in rollout.h0),
            log_std=rollout.log_std,
        )
        (_, metrics), grads = grad_fn(params, batch=sub, advantages=take(advantages), returns=take(returns))
        lr = adapt_learning_rate(cfg, lr, metrics["loss/kl"])
        opt_state[1].hyperparams["learning_rate"] = lr
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = floor_std(cfg, optax.apply_updates(params, updates))
        return (params, opt_state, lr), metrics

    def epoch(carry, key):
        perm = jax.random.permutation(key, batch)[: mb * cfg.minibatches].reshape(cfg.minibatches, mb)
        return jax.lax.scan(minibatch_step, carry, perm)

    key, sub = jax.random.split(state.key)
    (params, opt_state, lr), metrics = jax.lax.scan(
        epoch, (state.params, state.opt_state, state.learning_rate), jax.random.split(sub, cfg.epochs)
    )
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["train/learning_rate"] = lr
    metrics["train/action_std"] = jnp.mean(jnp.exp(params["params"]["log_std"]))
    metrics["train/value_mean"] = rollout.value.mean()
    metrics["train/actor_input_clip_fraction"] = clip_fraction(rollout.actor_x)
    metrics["train/critic_input_clip_fraction"] = clip_fraction(rollout.critic_x)
    state = state.replace(params=params, opt_state=opt_state, learning_rate=lr, key=key, iteration=state.iteration + 1)
    return state, metrics
