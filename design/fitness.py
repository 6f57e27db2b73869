"""fitness(xi) = fine-tune the pre-trained policy at xi, then the mean cumulative reward of M
robots with that design (seed 000). Every evaluation has its own fine-tune run folder, so a
search killed mid-evaluation resumes that fine-tune instead of starting it again.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from learning import checkpoint
from learning.evaluate import run_episodes
from learning.recipes import Recipe, env_config, train_config
from learning.train import to_jsonable, train
from physics.env import BatchedEnv, obstacle_sizes


@dataclasses.dataclass(frozen=True)
class FitnessConfig:
    checkpoint: str
    task: str = "long_jump"
    finetune_iterations: int = 30
    finetune_nworld: int = 512
    eval_robots: int = 64
    obstacle_size: float | None = None  # m; None: the hardest level of the task's range
    seed: int = 0
    device: str = "cpu"


def recipe_for(cfg: FitnessConfig, xi, nworld: int, iterations: int) -> Recipe:
    policy_meta = checkpoint.load_policy(cfg.checkpoint).meta
    stored = {k: tuple(v) if isinstance(v, list) else v for k, v in policy_meta.get("recipe", {}).items()}
    base = Recipe(**{k: v for k, v in stored.items() if k in Recipe.__dataclass_fields__})
    return dataclasses.replace(
        base, task=cfg.task, nworld=nworld, iterations=iterations, dr="none", xi=tuple(float(v) for v in xi),
        gamma=0.99, hardest=True, seed=cfg.seed, device=cfg.device, nshards=None, checkpoint_every=10,
        obstacle_size=cfg.obstacle_size,
    ).validate()


def finetune_fitness(cfg: FitnessConfig, xi: np.ndarray, run_dir: Path) -> dict:
    """Fine-tune at xi in `run_dir` (resumed if it holds a checkpoint), then one episode per
    robot; the fine-tune env serves the episodes too when eval_robots == finetune_nworld."""
    run_dir = Path(run_dir)
    recipe = recipe_for(cfg, xi, cfg.finetune_nworld, cfg.finetune_iterations)
    eval_recipe = dataclasses.replace(recipe, nworld=cfg.eval_robots)
    ep = None
    with BatchedEnv(env_config(recipe)) as env:
        if cfg.finetune_iterations > 0:
            resume = (run_dir / "checkpoint").is_dir()
            train(env, recipe.nworld, train_config(recipe), run_dir, config_record={"recipe": to_jsonable(recipe)},
                  resume=resume, init_policy=None if resume else cfg.checkpoint, meta={"recipe": to_jsonable(recipe)})
            policy = checkpoint.load_policy(run_dir / "checkpoint")
        else:
            policy = checkpoint.load_policy(cfg.checkpoint)
        if eval_recipe.nworld == recipe.nworld:
            ep = run_episodes(policy, env, seed=cfg.seed + 1000)
    if ep is None:
        with BatchedEnv(env_config(eval_recipe)) as env:
            ep = run_episodes(policy, env, seed=cfg.seed + 1000)
    return {
        "fitness": float(ep.returns.mean()),
        "metrics": {
            "survival_rate": float(ep.survived.mean()),
            "success_rate": float(ep.success.mean()),  # crossed / climbed (learning.evaluate.JumpTracker)
            "obstacle_size_m": obstacle_sizes(env_config(eval_recipe)),
            "distance_m": float(np.mean(ep.end_x - ep.start_x)),
            "robots": cfg.eval_robots,
            "finetune_env_steps": cfg.finetune_iterations * recipe.nworld * train_config(recipe).ppo.unroll,
        },
        "seed": cfg.seed,
        "run": str(run_dir),
    }
