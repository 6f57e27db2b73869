"""fitness(xi) = fine-tune the pre-trained policy at xi, then the mean cumulative reward of M
robots with that design (seed 000), or their obstacle success rate. Every evaluation has its own
fine-tune run folder, so a search killed mid-evaluation resumes that fine-tune instead of
starting it again.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Literal

import numpy as np

from learning import checkpoint
from learning.evaluate import run_episodes
from learning.recipes import Recipe, env_config, train_config
from learning.train import to_jsonable, train
from physics.env import BatchedEnv
from physics.episode import obstacle_sizes


@dataclasses.dataclass(frozen=True)
class FitnessConfig:
    checkpoint: str
    task: str = "long_jump"
    finetune_iterations: int = 30
    finetune_nworld: int = 512
    eval_robots: int = 64
    obstacle_size: float | None = None  # m; None: the hardest level of the task's range
    objective: Literal["return", "success"] = "return"  # return: seed 000; success: crossed/climbed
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
        policy = finetuned_policy(cfg, run_dir)
        if eval_recipe.nworld == recipe.nworld:
            ep = run_episodes(policy, env, seed=cfg.seed + 1000)
    if ep is None:
        with BatchedEnv(env_config(eval_recipe)) as env:
            ep = run_episodes(policy, env, seed=cfg.seed + 1000)
    metrics = _metrics([ep])
    return {
        "fitness": objective_value(cfg.objective, metrics),
        "metrics": {
            **metrics,
            "obstacle_size_m": obstacle_sizes(env_config(eval_recipe)),
            "finetune_env_steps": cfg.finetune_iterations * recipe.nworld * train_config(recipe).ppo.unroll,
        },
        "seed": cfg.seed,
        "run": str(run_dir),
    }


def objective_value(objective: str, metrics: dict) -> float:
    """The fitness a metrics dict (of _metrics) gives under `objective`."""
    return metrics["success_rate"] if objective == "success" else metrics["mean_return"]


def finetuned_policy(cfg: FitnessConfig, run_dir: Path) -> checkpoint.Policy:
    return checkpoint.load_policy(Path(run_dir) / "checkpoint" if cfg.finetune_iterations > 0 else cfg.checkpoint)


def confirm(cfg: FitnessConfig, xi: np.ndarray, run_dir: Path, episodes: int) -> dict:
    """Fresh episodes (seeds the search never used) of the policy fine-tuned in `run_dir`: the
    search picks its best on noisy scores, so its comparison with the default is re-measured."""
    recipe = recipe_for(cfg, xi, cfg.eval_robots, 0)
    policy = finetuned_policy(cfg, run_dir)
    rounds = max(1, math.ceil(episodes / cfg.eval_robots))
    with BatchedEnv(env_config(recipe)) as env:
        eps = [run_episodes(policy, env, seed=cfg.seed + 5000 + 17 * r) for r in range(rounds)]
    return _metrics(eps)


def _metrics(eps: list) -> dict:
    """Pooled over episode sets; standard errors treat episodes as independent."""
    returns = np.concatenate([e.returns for e in eps])
    per_set = [e.outcomes() for e in eps]
    outcomes = {k: float(np.mean([o[k] for o in per_set])) for k in per_set[0]}
    success = np.concatenate([e.success for e in eps]).astype(float)
    n = len(returns)
    return {
        "mean_return": float(returns.mean()),
        "success_rate": float(success.mean()),  # crossed / climbed (learning.evaluate.JumpTracker)
        "success_rate_se": float(np.sqrt(success.mean() * (1 - success.mean()) / n)),
        "survival_rate": float(np.concatenate([e.survived for e in eps]).mean()),
        "distance_m": float(np.mean(np.concatenate([e.end_x - e.start_x for e in eps]))),
        "outcomes": outcomes,
        "robots": n,
    }
