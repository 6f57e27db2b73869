"""fitness(xi) = fine-tune the pre-trained policy at xi, then the mean cumulative reward of M
robots with that design (seed 000), or their obstacle success rate, or seed 003's F, measured
under the search's evaluation condition (learning.conditions.EvalCondition). The design is what
the policy reads: leg scales xi, or a modular-leg policy's genes (learning.recipes.design_fields).
Every evaluation has its own fine-tune run folder, so a search killed mid-evaluation resumes that
fine-tune instead of starting it again, and only a folder that fine-tunes the same starting
policy for the same design.

Objectives (FitnessConfig.objective, one definition each in objective_value):
  return   seed 000: the mean cumulative reward of the M robots;
  success  the fraction that crossed / climbed the obstacle;
  seed003  seed 003's F = w1 speed + w2 stability + w3 energy efficiency (Section 2.1), its three
           metrics as learning.evaluate.seed003_metrics defines them over the M robots' episodes
           (speed m/s, stability s^2/rad, efficiency m/J), weights FitnessConfig.weights; seed 003
           scores on fractal-noise terrain (SEED003_TERRAIN, design.run.SearchConfig's default
           ground for this objective), averaged over its trials (the M robots).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Literal

import numpy as np

from learning import checkpoint
from learning.conditions import EvalCondition
from learning.evaluate import run_episodes, seed003_metrics
from learning.recipes import (Recipe, condition_env, env_config, finetune_recipe, recipe_design,
                              stated_condition, train_config, with_defaults)
from learning.train import to_jsonable, train
from physics.env import BatchedEnv
from physics.episode import obstacle_sizes
from physics.robot import DesignError

CHECKPOINT_EVERY = 10  # fine-tune iterations between checkpoints: what a kill can cost
FITNESS_SEED = 1000  # episode seeds offset from cfg.seed: the scoring episodes
FRESH_SEED = 5000  # fresh episodes (confirmation, zero-shot): seeds the scoring never used
OBJECTIVES = ("return", "success", "seed003")
SEED003_TERRAIN = "fractal"  # seed 003's ground (Section 4: fractal-noise heightmaps)


@dataclasses.dataclass(frozen=True)
class FitnessConfig:
    """How one design is scored. No defaults: design.run.SearchConfig.fitness_config() holds the
    search's, once."""

    checkpoint: str  # the pre-trained policy every fine-tune starts from
    task: str
    finetune_iterations: int  # 0: score the pre-trained policy itself
    finetune_nworld: int
    eval_robots: int  # M robots, one episode each
    condition: EvalCondition  # of the scoring episodes; its obstacle size and ground are the fine-tune's too
    objective: Literal["return", "success", "seed003"]  # return: seed 000; success: crossed/climbed; seed003: F
    weights: tuple[float, float, float]  # seed003: F's (w1, w2, w3) of speed, stability, energy efficiency
    seed: int
    device: str
    nshards: int | None  # worker processes of each fine-tune's and scoring's env; None: one per core


def checkpoint_sha256(path: str | Path) -> str:
    """The content identity of a policy: sha256 of its network.json and policy.msgpack (a folder
    can be moved or overwritten; a search must know which weights it started from)."""
    digest = hashlib.sha256()
    for name in ("network.json", "policy.msgpack"):
        file = Path(path) / name
        if not file.is_file():
            raise checkpoint.CheckpointError(f"{file} is missing: not a checkpoint folder")
        digest.update(name.encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()


def policy_recipe(cfg: FitnessConfig) -> Recipe:
    """The recipe the pre-trained policy was trained with (its checkpoint's meta)."""
    return Recipe.from_record(checkpoint.load_meta(cfg.checkpoint).get("recipe", {}))


def recipe_for(cfg: FitnessConfig, xi, iterations: int | None = None) -> Recipe:
    """The fine-tune recipe of design xi (leg scales, or a modular policy's genes): the pre-trained
    policy's recipe, fine-tuned at the condition's obstacle size or ground under the search's task
    (a skill teacher keeps its skill: learning.recipes.skill_task)."""
    base = policy_recipe(cfg)
    try:
        recipe = finetune_recipe(base, xi, cfg.finetune_nworld, cfg.finetune_iterations if iterations is None else iterations,
                                 obstacle_size=cfg.condition.obstacle_size, task=cfg.task, seed=cfg.seed, device=cfg.device,
                                 checkpoint_every=CHECKPOINT_EVERY, terrain=cfg.condition.terrain)
        return dataclasses.replace(recipe, nshards=cfg.nshards)
    except DesignError:
        raise
    except ValueError as err:  # the policy's recipe does not fit the task (Recipe.validate)
        raise DesignError(f"cannot fine-tune {cfg.checkpoint} for task {cfg.task!r}: {err}") from None


def scoring_condition(cfg: FitnessConfig) -> dict:
    """The condition the scores are measured under, its defaults resolved, as records state it."""
    return stated_condition(recipe_for(cfg, recipe_design(policy_recipe(cfg))), cfg.condition)


def finetune_identity(recipe: Recipe, init_checkpoint: str | Path) -> dict:
    """What a fine-tune folder must match to be resumed: the starting policy's content and the
    recipe (design, task, size, ...) but not its length, device or checkpoint interval."""
    ignored = ("iterations", "device", "nshards", "checkpoint_every")
    return {"init_sha256": checkpoint_sha256(init_checkpoint),
            "recipe": {k: v for k, v in to_jsonable(recipe).items() if k not in ignored}}


def check_finetune_folder(run_dir: Path, identity: dict) -> None:
    """Raises DesignError unless `run_dir` holds a fine-tune with this identity (its config.json
    `finetune_of`): a folder of another design, task or starting policy is never resumed."""
    config = Path(run_dir) / "config.json"
    try:
        stored = json.loads(config.read_text()).get("finetune_of")
    except (OSError, json.JSONDecodeError):
        stored = None
    if not isinstance(stored, dict) or not isinstance(stored.get("recipe"), dict):
        raise DesignError(f"{run_dir} holds a checkpoint but {config} does not say what it fine-tunes; "
                          "remove the folder or use another --out")
    was, now = with_defaults(stored["recipe"]), identity["recipe"]  # a field added since: its default
    for key in ("xi", "genes"):  # the design (a modular policy's: genes)
        if was.get(key) != now[key]:
            raise DesignError(f"{run_dir} holds a fine-tune of {key} = {tuple(was.get(key) or ())}, not of {key} = "
                              f"{tuple(now[key] or ())}; remove the folder or use another --out")
    if stored.get("init_sha256") != identity["init_sha256"]:
        raise DesignError(f"{run_dir} was fine-tuned from a checkpoint with sha256 {stored.get('init_sha256')}, "
                          f"not from this one ({identity['init_sha256']}); remove the folder or use another --out")
    changed = {k: (was.get(k), v) for k, v in now.items() if was.get(k) != v}
    if changed:
        detail = ", ".join(f"{k}: {a} -> {b}" for k, (a, b) in changed.items())
        raise DesignError(f"{run_dir} holds a fine-tune with other settings ({detail}); remove it or use another --out")


def finetune_fitness(cfg: FitnessConfig, xi: np.ndarray, run_dir: Path) -> dict:
    """Fine-tune at xi in `run_dir` (resumed if it holds a checkpoint of the same fine-tune),
    then one episode per robot under cfg.condition."""
    run_dir = Path(run_dir)
    recipe = recipe_for(cfg, xi)
    train_env, score_env = env_config(recipe), condition_env(recipe, cfg.condition, xi, cfg.eval_robots)
    ep = None
    if cfg.finetune_iterations > 0:
        identity = finetune_identity(recipe, cfg.checkpoint)
        resume = (run_dir / "checkpoint").is_dir()
        if resume:
            check_finetune_folder(run_dir, identity)  # before any world is built
        record = {"recipe": to_jsonable(recipe), "finetune_of": identity}
        with BatchedEnv(train_env) as env:  # trains with the recipe's commands and DR
            train(env, recipe.nworld, train_config(recipe), run_dir, config_record=record, resume=resume,
                  init_policy=None if resume else cfg.checkpoint, meta={"recipe": to_jsonable(recipe)})
            if score_env == train_env:  # the condition is the training one: no second env to build
                ep = run_episodes(checkpoint.load_policy(finetuned_checkpoint(cfg, run_dir)), env,
                                  seed=cfg.seed + FITNESS_SEED)
    if ep is None:
        with BatchedEnv(score_env) as env:
            ep = run_episodes(checkpoint.load_policy(finetuned_checkpoint(cfg, run_dir)), env, seed=cfg.seed + FITNESS_SEED)
    metrics = _metrics([ep], cfg.objective)
    return {
        "fitness": objective_value(cfg.objective, metrics, cfg.weights),
        "metrics": {
            **metrics,
            "obstacle_size_m": obstacle_sizes(score_env),
            "finetune_env_steps": cfg.finetune_iterations * recipe.nworld * train_config(recipe).ppo.unroll,
        },
        "condition": stated_condition(recipe, cfg.condition),
        "seed": cfg.seed,
        "run": str(run_dir),
    }


def objective_value(objective: str, metrics: dict, weights: tuple[float, float, float]) -> float:
    """The fitness a metrics dict (of _metrics) gives under `objective` (see the module's
    docstring); `weights` (w1, w2, w3) weigh seed003's F = w1 speed + w2 stability + w3 energy
    efficiency, the other objectives ignore them."""
    if objective == "seed003":
        w1, w2, w3 = weights
        return w1 * metrics["speed_m_s"] + w2 * metrics["stability"] + w3 * metrics["energy_efficiency_m_per_j"]
    return metrics["success_rate"] if objective == "success" else metrics["mean_return"]


def finetuned_checkpoint(cfg: FitnessConfig, run_dir: Path) -> Path:
    """The policy a design was scored with: its fine-tune's, or the pre-trained one (0 iterations)."""
    return Path(run_dir) / "checkpoint" if cfg.finetune_iterations > 0 else Path(cfg.checkpoint)


def fresh_seeds(cfg: FitnessConfig, episodes: int) -> tuple[int, list[int]]:
    """(worlds, one seed per round) of `episodes` fresh episodes: rounds of at most eval_robots
    worlds, seeds the scoring never used; the same for every policy and design."""
    nworld = max(1, min(episodes, cfg.eval_robots))
    rounds = max(1, math.ceil(episodes / nworld))
    return nworld, [cfg.seed + FRESH_SEED + 17 * r for r in range(rounds)]


def fresh_episodes(cfg: FitnessConfig, xi: np.ndarray, policies: dict[str, str | Path], episodes: int) -> dict[str, dict]:
    """Each policy (name -> checkpoint folder) on the same fresh episodes at xi under
    cfg.condition: one env, the same seeds, so the differences are the policies'. The search
    picks its best on noisy scores, so its comparisons are re-measured here. name -> metrics."""
    nworld, seeds = fresh_seeds(cfg, episodes)
    out = {}
    with BatchedEnv(condition_env(recipe_for(cfg, xi, 0), cfg.condition, xi, nworld)) as env:
        for name, path in policies.items():
            policy = checkpoint.load_policy(path)
            out[name] = {**_metrics([run_episodes(policy, env, seed=s) for s in seeds], cfg.objective), "seeds": seeds}
    return out


def _metrics(eps: list, objective: str) -> dict:
    """Pooled over episode sets; standard errors treat episodes as independent. Objective
    seed003 adds its three metrics (learning.evaluate.seed003_metrics)."""
    returns = np.concatenate([e.returns for e in eps])
    per_set = [e.outcomes() for e in eps]
    outcomes = {k: float(np.mean([o[k] for o in per_set])) for k in per_set[0]}
    success = np.concatenate([e.success for e in eps]).astype(float)
    n = len(returns)
    usage = [e.constraints for e in eps if e.constraints]
    constraints = {"overflow_world_steps": sum(u["env/overflow_world_steps"] for u in usage),
                   "constraint_rows_max": max(u["env/constraint_rows_max"] for u in usage)} if usage else {}
    return {
        **constraints,
        "mean_return": float(returns.mean()),
        "mean_return_se": float(returns.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0,
        "success_rate": float(success.mean()),  # crossed / climbed (learning.evaluate)
        "success_rate_se": float(np.sqrt(success.mean() * (1 - success.mean()) / n)),
        "survival_rate": float(np.concatenate([e.survived for e in eps]).mean()),
        "distance_m": float(np.mean(np.concatenate([e.progress_m for e in eps]))),
        "outcomes": outcomes,
        "robots": n,
        **(seed003_metrics(eps) if objective == "seed003" else {}),
    }
