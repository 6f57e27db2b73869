"""Evaluation rollouts of a checkpoint on the same physics as training.

Each world runs one episode at a fixed design under one evaluation condition
(learning.conditions.EvalCondition: command, episode length, friction / mass randomisation,
obstacle size and start); a world that falls before the time-out counts as not surviving.
Figures per world are taken over its first episode only.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from learning import checkpoint
from learning.conditions import EvalCondition
from learning.evaluate import run_episodes
from learning.recipes import Recipe, condition_env, stated_condition
from physics.env import BatchedEnv
from physics.episode import obstacle_sizes
from physics.robot import validate_xi


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    task: str = "walk"
    xi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    episodes: int = 16  # worlds, one episode each
    condition: EvalCondition = EvalCondition()
    seed: int = 0
    device: str = "cpu"
    rerun: str | None = None  # write a Rerun recording of the first worlds here


def eval_recipe(policy: checkpoint.Policy, cfg: EvalConfig) -> Recipe:
    """The recipe the policy was trained with, set to the evaluated task and device, on hard
    dynamics: a soft-stage policy (seed 001) is measured where it must work, with real collisions."""
    return dataclasses.replace(Recipe.from_record(policy.meta.get("recipe", {})), task=cfg.task, device=cfg.device,
                               nshards=None, soft=False).validate()


def eval_env_config(checkpoint_dir: str, cfg: EvalConfig):
    """(policy, env config): the env the checkpoint was trained on under cfg.condition at cfg.xi."""
    policy = checkpoint.load_policy(checkpoint_dir)
    return policy, condition_env(eval_recipe(policy, cfg), cfg.condition, cfg.xi, cfg.episodes)


def evaluate(checkpoint_dir: str, cfg: EvalConfig) -> dict:
    xi = validate_xi(cfg.xi)
    policy, env_cfg = eval_env_config(checkpoint_dir, cfg)
    with BatchedEnv(env_cfg) as env:
        tracer = None
        if cfg.rerun is not None:
            from eval.trace import Tracer

            tracer = Tracer(env, cfg.rerun)
        ep = run_episodes(policy, env, cfg.seed, on_step=tracer)
        if tracer is not None:
            tracer.close()
    distance = ep.end_x - ep.start_x
    obstacle = {} if cfg.task == "walk" else {
        "success_rate": float(ep.success.mean()),
        "outcomes": ep.outcomes(),
        "obstacle_size_m": obstacle_sizes(env_cfg),
    }
    return {
        "task": cfg.task,
        "xi": [float(x) for x in xi],
        "episodes": cfg.episodes,
        "survival_rate": float(ep.survived.mean()),
        "forward_velocity_mps": float(np.mean(distance / np.maximum(ep.duration_s, 1e-9))),
        "command_velocity_mps": cfg.condition.command_vx,
        "mean_return": float(ep.returns.mean()),
        "mean_episode_s": float(ep.duration_s.mean()),
        "distance_m": float(distance.mean()),
        "stability": float(np.mean(ep.stability)),
        "energy_efficiency_m_per_j": float(np.sum(np.maximum(distance, 0)) / max(float(np.sum(ep.energy_j)), 1e-9)),
        **obstacle,
        "constraints": ep.constraints,  # capacity use; overflow_world_steps > 0: contacts or rows were dropped
        "condition": stated_condition(eval_recipe(policy, cfg), cfg.condition),
    }
