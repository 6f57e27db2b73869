"""Evaluation rollouts of a checkpoint on the same physics as training.

Each world runs one episode at a fixed design and command; a world that falls before the
time-out counts as not surviving. Figures per world are taken over its first episode only.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from learning import checkpoint
from learning.evaluate import run_episodes
from learning.recipes import Recipe, env_config
from physics.env import BatchedEnv
from physics.env_config import CommandRanges, DomainRandomization
from physics.episode import obstacle_sizes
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
    obstacle_size: float | None = None  # m, overrides the difficulty's size
    seed: int = 0
    device: str = "cpu"
    rerun: str | None = None  # write a Rerun recording of the first worlds here


def eval_env_config(checkpoint_dir: str, cfg: EvalConfig):
    """The env a checkpoint was trained on, set to one design, a fixed command, DR off."""
    xi = validate_xi(cfg.xi)
    policy = checkpoint.load_policy(checkpoint_dir)
    recipe = Recipe(**{k: v for k, v in policy.meta.get("recipe", {}).items() if k in Recipe.__dataclass_fields__})
    recipe = dataclasses.replace(
        recipe, task=cfg.task, layout=cfg.layout if cfg.task == "walk" else "parkour", nworld=cfg.episodes, dr="none",
        xi=tuple(float(v) for v in xi), device=cfg.device, nshards=None, hardest=True,
        obstacle_size=cfg.obstacle_size,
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
    return policy, env_cfg


def evaluate(checkpoint_dir: str, cfg: EvalConfig) -> dict:
    xi = validate_xi(cfg.xi)
    v = cfg.command_vx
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
        "command_velocity_mps": v,
        "mean_return": float(ep.returns.mean()),
        "mean_episode_s": float(ep.duration_s.mean()),
        "distance_m": float(distance.mean()),
        "stability": float(np.mean(ep.stability)),
        "energy_efficiency_m_per_j": float(np.sum(np.maximum(distance, 0)) / max(float(np.sum(ep.energy_j)), 1e-9)),
        **obstacle,
    }
