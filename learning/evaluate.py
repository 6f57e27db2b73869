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
from physics.episode import pace
from physics.penetration import extent


@dataclasses.dataclass
class Episodes:
    """Per-world figures of each world's first episode, arrays (N,)."""

    returns: np.ndarray
    survived: np.ndarray  # reached the time-out without a fall
    duration_s: np.ndarray
    end_x: np.ndarray  # world x where the episode ended (where it fell: Episodes.outcomes)
    energy_j: np.ndarray  # integral of sum |tau * qdot|
    stability: np.ndarray  # seed 003: 1 / mean |roll/pitch angular acceleration| (s^2/rad)
    success: np.ndarray  # the env's last_success: cleared the obstacle, or on flat ground (run) kept the pace
    obstacle_x: np.ndarray  # (N, 2) world x of the obstacle's start and far end (start = end on flat)
    # the env's forward distance from the spawn at the episode's end (EnvState.last_progress): the
    # one forward-distance measure (pace, seed 003's speed and efficiency, distance_m)
    progress_m: np.ndarray
    constraints: dict = dataclasses.field(default_factory=dict)  # the env's rollout_metrics over these episodes
    command_vx: np.ndarray | None = None  # m/s, the episode's forward command

    def speed_fraction(self) -> np.ndarray:
        """(N,) the episode's pace (physics.episode.pace: progress over command_vx x duration), the
        measure the flat-ground success is judged by."""
        return pace(self.progress_m, self.command_vx, self.duration_s)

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


SEED003_METRICS = ("speed_m_s", "stability", "energy_efficiency_m_per_j")  # seed003_metrics' keys


def seed003_metrics(eps: list[Episodes]) -> dict[str, float]:
    """Seed 003's performance metrics (Section 3) over the episodes of one or more sets pooled:

    * speed_m_s, "average forward velocity over a simulated traversal": per episode its forward
      distance (progress_m) over its duration, averaged over the episodes (a fall ends an
      episode, so a fallen robot's speed is that of the way it went);
    * stability, "the inverse of the roll and pitch angular acceleration": per episode 1 / the
      mean over its steps of |d(roll, pitch rate)/dt| (Episodes.stability, s^2/rad; the paper's
      "rad/s^3" reads as a slip), averaged over the episodes;
    * energy_efficiency_m_per_j, "distance traveled per unit of energy consumed": the episodes'
      forward distance (a backward one counts 0) over their energy, integral of sum |tau qdot|
      over the 12 motors (J), both summed over the episodes.

    `cli eval` (eval.rollout) reports these; design.fitness's objective "seed003" weighs them."""
    distance = np.concatenate([e.progress_m for e in eps])
    duration = np.concatenate([e.duration_s for e in eps])
    energy = float(np.sum(np.concatenate([e.energy_j for e in eps])))
    speed = float(np.mean(distance / np.maximum(duration, 1e-9)))
    stability = float(np.mean(np.concatenate([e.stability for e in eps])))
    efficiency = float(np.sum(np.maximum(distance, 0)) / max(energy, 1e-9))
    return dict(zip(SEED003_METRICS, (speed, stability, efficiency)))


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
    end_x = np.asarray(state.frame.qpos[:, 0]).copy()
    key = jax.random.PRNGKey(seed + 1)
    success = np.zeros(n, bool)
    begin = np.asarray(state.origin[:, 0] + state.start)  # the first episode's obstacle
    length = np.asarray(extent(state.obstacle, state.size, env.cfg.scene.platform_length))  # a gap's width, the walls' 1.5 m
    obstacle_x = np.stack([begin, begin + length], axis=1)
    command_vx = np.asarray(state.command[:, 0]).copy()
    progress = np.zeros(n)
    joint_dof = np.asarray(env.statics.joint_dof)  # the 12 motors' dofs (modular legs add passive ones)
    for _ in range(env.max_steps):
        action, _, _, _, h, _, _ = act(view, env.observe(state), h, key)
        before_x = np.asarray(state.frame.qpos[:, 0])
        before_w = np.asarray(state.frame.qvel[:, 3:5])
        state = env.step(state, action)
        done = np.asarray(state.done)
        active = ~finished
        success[active & done] = np.asarray(state.last_success)[active & done]
        progress[active & done] = np.asarray(state.last_progress)[active & done]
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
    return Episodes(returns=returns, survived=survived, duration_s=steps * env.dt, end_x=end_x, energy_j=energy,
                    stability=stability, success=success, obstacle_x=obstacle_x, progress_m=progress,
                    constraints=usage(), command_vx=command_vx)
