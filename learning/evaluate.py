"""Policy rollouts for evaluation: one episode per world, deterministic actions.

Lives in `learning` because the design layer's fitness needs it too (eval imports it for the
richer metrics). Works with any env of the physics.env interface.

Obstacle success is the env's (physics.episode.on_far_side / success_update: on the far side
of the obstacle, upright, for SUCCESS_HOLD_S), the same definition the curriculum and the
training metrics use.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from learning import checkpoint, networks, ppo


@dataclasses.dataclass
class Episodes:
    """Per-world figures of each world's first episode, arrays (N,)."""

    returns: np.ndarray
    survived: np.ndarray  # reached the time-out without a fall
    duration_s: np.ndarray
    start_x: np.ndarray
    end_x: np.ndarray
    energy_j: np.ndarray  # integral of sum |tau * qdot|
    stability: np.ndarray  # seed 003: 1 / mean |roll/pitch angular acceleration| (s^2/rad)
    success: np.ndarray  # the env's last_success: cleared the obstacle, or on flat ground (run) kept the pace
    obstacle_x: np.ndarray  # (N, 2) world x of the obstacle's start and far end (start = end on flat)
    constraints: dict = dataclasses.field(default_factory=dict)  # the env's rollout_metrics over these episodes
    command_vx: np.ndarray | None = None  # m/s, the episode's forward command

    def speed_fraction(self) -> np.ndarray:
        """(N,) forward distance over the commanded distance (command_vx x duration)."""
        return (self.end_x - self.start_x) / np.maximum(self.command_vx * self.duration_s, 1e-9)

    def outcomes(self) -> dict[str, float]:
        """Obstacle episodes by outcome, fractions summing to 1: crossed, fell at the obstacle
        (ended within 0.5 m of it), fell elsewhere, or survived without crossing (stuck)."""
        fell = ~self.survived & ~self.success
        near = (self.end_x > self.obstacle_x[:, 0] - 0.5) & (self.end_x < self.obstacle_x[:, 1] + 0.5)
        return {
            "success": float(self.success.mean()),
            "fell_at_obstacle": float((fell & near).mean()),
            "fell_elsewhere": float((fell & ~near).mean()),
            "stuck": float((self.survived & ~self.success).mean()),
        }


def run_episodes(policy: checkpoint.Policy, env, seed: int = 0,
                 on_step: Callable[[object, np.ndarray], None] | None = None) -> Episodes:
    """Rolls every world until its first episode ends (or the env's time-out)."""
    n = env.cfg.nworld
    checkpoint.check_inputs(policy, env.obs_dims)
    view = checkpoint.policy_as_state(policy)
    act = jax.jit(lambda s, o, h, k: ppo.act(policy.network, s, o, h, k, deterministic=True))
    state = env.reset(jax.random.PRNGKey(seed))
    usage = getattr(env, "rollout_metrics", dict)
    usage()  # drop what earlier steps (training, other episode sets) counted
    h = networks.initial_hidden(policy.network, n)
    finished = np.zeros(n, bool)
    survived = np.ones(n, bool)
    returns, steps, energy, ang_acc = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    start_x = np.asarray(state.frame.qpos[:, 0]).copy()
    end_x = start_x.copy()
    key = jax.random.PRNGKey(seed + 1)
    success = np.zeros(n, bool)
    begin = np.asarray(state.origin[:, 0] + state.start)  # the first episode's obstacle
    obstacle_x = np.stack([begin, begin + np.asarray(state.size)], axis=1)
    command_vx = np.asarray(state.command[:, 0]).copy()
    joint_dof = np.asarray(env.statics.joint_dof)  # the 12 motors' dofs (modular legs add passive ones)
    for _ in range(env.max_steps):
        action, _, _, _, h, _, _ = act(view, env.observe(state), h, key)
        before_x = np.asarray(state.frame.qpos[:, 0])
        before_w = np.asarray(state.frame.qvel[:, 3:5])
        state = env.step(state, action)
        done = np.asarray(state.done)
        active = ~finished
        success[active & done] = np.asarray(state.last_success)[active & done]
        if on_step is not None:
            on_step(state, active)
        returns[active] += np.asarray(state.reward)[active]
        steps[active] += 1
        power = np.abs(np.asarray(state.frame.torque) * np.asarray(state.frame.qvel)[:, joint_dof]).sum(1)
        energy[active] += power[active] * env.dt
        alpha = np.linalg.norm(np.asarray(state.frame.qvel[:, 3:5]) - before_w, axis=1) / env.dt
        ang_acc[active & ~done] += alpha[active & ~done]
        x_now = np.where(done, before_x, np.asarray(state.frame.qpos[:, 0]))  # done rows are already reset
        end_x[active] = x_now[active]
        survived[active & done & ~np.asarray(state.truncated)] = False
        finished |= done
        h = tuple(jnp.where(jnp.asarray(done)[:, None], 0.0, x) for x in h)
        if finished.all():
            break
    stability = 1.0 / np.maximum(ang_acc / np.maximum(steps, 1), 1e-9)
    return Episodes(returns, survived, steps * env.dt, start_x, end_x, energy, stability, success, obstacle_x, usage(), command_vx)
