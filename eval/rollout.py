"""Evaluation rollouts of a checkpoint on the same physics as training.

Each world runs one episode at a fixed design and command; a world that falls before the
time-out counts as not surviving. Figures per world are taken over its first episode only.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from learning import checkpoint, networks, ppo
from learning.recipes import Recipe, env_config
from physics.env import BatchedEnv, CommandRanges, DomainRandomization
from physics.robot import validate_xi


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    task: str = "walk"
    xi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    episodes: int = 16
    command_vx: float = 0.8  # m/s forward
    episode_s: float = 20.0
    layout: str = "flat"
    difficulty: float | None = None  # obstacle difficulty (jump tasks); None: hardest
    seed: int = 0
    device: str = "cpu"


def evaluate(checkpoint_dir: str, cfg: EvalConfig) -> dict:
    xi = validate_xi(cfg.xi)
    policy = checkpoint.load_policy(checkpoint_dir)
    recipe = Recipe(**{k: v for k, v in policy.meta.get("recipe", {}).items() if k in Recipe.__dataclass_fields__})
    recipe = dataclasses.replace(
        recipe, task=cfg.task, layout=cfg.layout if cfg.task == "walk" else "parkour", nworld=cfg.episodes, dr="none",
        xi=tuple(float(v) for v in xi), device=cfg.device, nshards=None, hardest=True,
    )
    env_cfg = env_config(recipe)
    v = cfg.command_vx
    env_cfg = dataclasses.replace(
        env_cfg,
        episode_s=cfg.episode_s,
        commands=CommandRanges(vx=(v, v), vy=(0.0, 0.0), yaw=(0.0, 0.0)),
        dr=DomainRandomization(mode="none", fixed_xi=tuple(float(x) for x in xi), friction=None, added_mass=None),
        difficulty=1.0 if cfg.difficulty is None else cfg.difficulty,
    )
    with BatchedEnv(env_cfg) as env:
        if env.obs_dims != policy.obs_dims:
            raise checkpoint.CheckpointError(f"checkpoint observes {policy.obs_dims}, this env provides {env.obs_dims}")
        state_view = checkpoint.policy_as_state(policy)
        act = jax.jit(lambda s, o, h, k: ppo.act(policy.network, s, o, h, k, deterministic=True))
        env_state = env.reset(jax.random.PRNGKey(cfg.seed))
        n = cfg.episodes
        h = networks.initial_hidden(policy.network, n)
        alive = np.ones(n, bool)
        finished = np.zeros(n, bool)
        returns = np.zeros(n)
        start_x = np.asarray(env_state.frame.qpos[:, 0]).copy()
        end_x = start_x.copy()
        steps = np.zeros(n)
        energy = np.zeros(n)
        key = jax.random.PRNGKey(cfg.seed + 1)
        for _ in range(env.max_steps):
            obs = env.observe(env_state)
            action, *_rest, h, _, _ = act(state_view, obs, h, key)
            before_x = np.asarray(env_state.frame.qpos[:, 0])
            env_state = env.step(env_state, action)
            done = np.asarray(env_state.done)
            active = ~finished
            returns[active] += np.asarray(env_state.reward)[active]
            steps[active] += 1
            power = np.abs(np.asarray(env_state.frame.torque) * np.asarray(env_state.frame.qvel[:, 6:])).sum(1)
            energy[active] += power[active] * env.dt
            x_now = np.where(done, before_x, np.asarray(env_state.frame.qpos[:, 0]))
            end_x[active] = x_now[active]
            fell = done & ~np.asarray(env_state.truncated)
            alive[active & fell] = False
            finished |= done
            h = tuple(jnp.where(jnp.asarray(done)[:, None], 0.0, x) for x in h)
            if finished.all():
                break
    duration = steps * env.dt
    distance = end_x - start_x
    return {
        "task": cfg.task,
        "xi": [float(x) for x in xi],
        "episodes": n,
        "survival_rate": float(alive.mean()),
        "forward_velocity_mps": float(np.mean(distance / np.maximum(duration, 1e-9))),
        "command_velocity_mps": v,
        "mean_return": float(returns.mean()),
        "mean_episode_s": float(duration.mean()),
        "distance_m": float(distance.mean()),
        "energy_efficiency_m_per_j": float(np.sum(np.maximum(distance, 0)) / max(np.sum(energy), 1e-9)),
    }
