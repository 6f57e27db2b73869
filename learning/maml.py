"""MAML (seed 002 Algorithm 1): a design-conditioned meta-policy whose few adaptation steps on a
new design work well, the meta-gradient taken through the adaptation.

    theta'_m = theta - alpha * grad L_inner(theta; data_m collected with theta)   (per design m)
    meta objective = mean_m L_outer(theta'_m(theta); data'_m collected with theta'_m)
    theta <- optimiser step on grad_theta of the meta objective

Second order by default (jax.grad through jax.grad: the adaptation's Hessian term is in the
meta-gradient); `first_order` drops it (FOMAML: grad L_outer at theta'_m, cheaper, what a large
network on this CPU may need). The M designs are a leading axis of the data, vmapped. As in
Finn et al.'s MAML-RL, the dependence of the inner rollouts' distribution on theta is not
differentiated (ProMP's correction is not used).

Losses: `pg_loss` (vanilla policy gradient, the inner step) and learning.ppo.ppo_loss (the outer,
its ratio against the log-probs the adapted policy collected with).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from learning import networks
from learning.networks import ActorCritic


@dataclasses.dataclass(frozen=True)
class MAMLConfig:
    inner_lr: float = 0.05  # alpha
    inner_steps: int = 1  # gradient steps of the adaptation (each on the same inner data)
    first_order: bool = False


def adapt(params, loss: Callable, batch, cfg: MAMLConfig):
    """theta' after cfg.inner_steps steps of gradient descent on loss(params, batch)."""
    for _ in range(cfg.inner_steps):
        grads = jax.grad(loss)(params, batch)
        if cfg.first_order:
            grads = jax.lax.stop_gradient(grads)
        params = jax.tree.map(lambda p, g: p - cfg.inner_lr * g, params, grads)
    return params


def meta_objective(params, inner_loss: Callable, outer_loss: Callable, inner_batches, outer_batches, cfg: MAMLConfig):
    """mean over designs m of outer_loss(adapt(params, inner_m), outer_m); batches carry the
    design axis first (pytrees of [M, ...])."""
    def one(inner, outer):
        return outer_loss(adapt(params, inner_loss, inner, cfg), outer)

    return jnp.mean(jax.vmap(one)(inner_batches, outer_batches))


def meta_gradient(params, inner_loss: Callable, outer_loss: Callable, inner_batches, outer_batches, cfg: MAMLConfig):
    """(meta objective, its gradient with respect to params)."""
    return jax.value_and_grad(meta_objective)(params, inner_loss, outer_loss, inner_batches, outer_batches, cfg)


def pg_loss(params, model: ActorCritic, batch: dict):
    """-mean(log pi(a|s) * A) over one design's data: actor_x, critic_x [T, B, D], action [T, B, A],
    advantage [T, B], prev_done [T, B], h0 (the GRU state entering the rollout)."""
    mean, _, _ = model.apply(params, batch["actor_x"], batch["critic_x"], batch["prev_done"], batch["h0"])
    log_prob = networks.gaussian_log_prob(mean, params["params"]["log_std"], batch["action"])
    return -jnp.mean(log_prob * batch["advantage"])
