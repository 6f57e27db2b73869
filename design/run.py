"""`cli search` as a function: optimiser + fine-tune fitness + record + plots in one folder.

At the end the best and the default design are re-measured on fresh episodes under the search's
condition, each with its fine-tuned policy (role "confirm" in the record) and with the
pre-trained policy itself (role "zero_shot"), on the same episodes: what fine-tuning adds. A
rerun reads these back instead of measuring again.

With `parallel` > 1 the evaluations are Ray tasks (design.parallel) in rounds (design.search),
on a local Ray cluster or the one at `ray`; with 1, Ray is not imported.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import time
from pathlib import Path
from typing import Callable, Literal

import numpy as np

from design import plots, record
from design.fitness import (FitnessConfig, checkpoint_sha256, finetune_fitness, finetuned_checkpoint, fresh_episodes,
                            fresh_seeds, objective_value, scoring_condition)
from design.optimizers import make
from design.search import next_index, search
from design.space import DesignSpace
from learning.checkpoint import load_policy
from learning.conditions import CODESIGN_CONDITION, EvalCondition
from learning.recipes import PAPER_FINETUNE_ITERATIONS, check_task
from physics.robot import DesignError

# role of a fresh-episode measurement in the record -> which policy it measures
FRESH_ROLES = {"zero_shot": "pre-trained policy, no fine-tune", "confirm": "the design's fine-tuned policy"}


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """The search's settings and their defaults (the one place for them: `cli search` passes
    only what it is given)."""

    task: str = "long_jump"
    budget: int = 20
    out: Path = Path("runs/search")
    optimizer: str = "bo"
    checkpoint: str | None = None  # the policy fine-tuned per design; None: start_policy(task)
    # PPO iterations per candidate; seed 000 fine-tunes PAPER_FINETUNE_ITERATIONS (400), 5 keep
    # the main job (21 fine-tunes) under 30 minutes on a 2-core CPU
    finetune_iterations: int = 5
    finetune_nworld: int = 512
    eval_robots: int | None = None  # robots scoring each design, one episode each; None: finetune_nworld
    condition: EvalCondition = CODESIGN_CONDITION  # of every scored episode; its obstacle size is the fine-tune's
    objective: Literal["return", "success"] = "return"
    # fresh episodes re-measuring the best and the default design, fine-tuned and zero-shot, at
    # the end (0: skip); 256 cost ~2 minutes of the main job and give a standard error of <= 3%
    confirm_episodes: int = 256
    grid: int | None = None  # evaluate the grid^4 designs and draw the heatmap
    seed: int = 0
    device: str = "cpu"
    # designs evaluated at once, each a Ray task (design.parallel), in rounds of batch BO (qLogNEI)
    # or the optimiser's next `parallel` designs; 1: one after another in this process, no Ray
    parallel: int = 1
    ray: str | None = None  # a Ray cluster's address ("HEAD:6379"); None: start one on this machine

    def total(self) -> int:
        return self.grid**4 if self.grid is not None else self.budget

    def fitness_config(self) -> FitnessConfig:
        return FitnessConfig(checkpoint=self.checkpoint, task=self.task, finetune_iterations=self.finetune_iterations,
                             finetune_nworld=self.finetune_nworld, eval_robots=self.eval_robots or self.finetune_nworld,
                             condition=self.condition, objective=self.objective, seed=self.seed, device=self.device)

    def validate(self) -> "SearchConfig":
        """Raises on bad input before any work: unknown task, budget < 1, bad condition or
        checkpoint, corrupt record."""
        check_task(self.task)
        self.condition.validate()
        if self.confirm_episodes < 0:
            raise DesignError(f"confirm episodes must be >= 0, got {self.confirm_episodes}")
        if self.total() < 1:
            raise DesignError(f"budget must be at least 1, got {self.budget}")
        if self.parallel < 1:
            raise DesignError(f"parallel must be at least 1 (designs evaluated at once), got {self.parallel}")
        if self.ray is not None and self.parallel == 1:
            raise DesignError(f"a Ray cluster ({self.ray}) needs parallel 2 or more: parallel 1 evaluates one "
                              "design at a time, here, without Ray")
        resolved = dataclasses.replace(self, checkpoint=self.checkpoint or start_policy(self.task))
        load_policy(resolved.checkpoint)
        record.load(Path(self.out) / "record.jsonl")  # a corrupt record stops here, untouched
        return resolved


# What a search fine-tunes per design unless told: the high jump starts from the climb teacher
# (the one policy that climbs boxes; the jump policy climbs none), every other task from the jump policy.
START_POLICIES = {"high_jump": "assets/policies/climb-teacher"}


def start_policy(task: str) -> str:
    return START_POLICIES.get(task, "assets/policies/jump-pretrained")


def search_identity(cfg: SearchConfig) -> dict:
    """What a search's record means: the starting policy's content, the task, the objective, the
    scoring condition (obstacle size included) and every other setting of the fitness or the
    optimiser. A rerun into the same folder must match it (a larger budget extends the search)."""
    fit = cfg.fitness_config()
    return {
        "checkpoint_sha256": checkpoint_sha256(cfg.checkpoint),
        "task": cfg.task,
        "objective": cfg.objective,
        "condition": scoring_condition(fit),
        "finetune_iterations": cfg.finetune_iterations,
        "finetune_nworld": cfg.finetune_nworld,
        "eval_robots": fit.eval_robots,
        "optimizer": "grid" if cfg.grid is not None else cfg.optimizer,
        "grid": cfg.grid,
        "seed": cfg.seed,
    }


def _check_same_search(cfg: SearchConfig, path: Path) -> None:
    """A rerun must be the same search: its record would otherwise mix two fitness definitions.
    The first run writes search.json (the identity, and the checkpoint's path for the reader)."""
    identity = json.loads(json.dumps(search_identity(cfg)))  # as JSON reads it back
    if not path.is_file():
        record_file = path.parent / "record.jsonl"
        if record_file.is_file() and record_file.read_text().strip():  # evaluations of an unknown search
            raise DesignError(f"{record_file} holds evaluations but {path} is missing, so what they measured "
                              "is unknown; use another --out")
        path.write_text(json.dumps({**identity, "checkpoint": str(cfg.checkpoint)}, indent=2))
        return
    stored = json.loads(path.read_text())
    if "checkpoint_sha256" not in stored:
        raise DesignError(f"{path.parent} holds a search recorded before its starting checkpoint's content and "
                          "evaluation condition were (its fitness may be another); use another --out")
    changed = {k: (stored.get(k), v) for k, v in identity.items() if stored.get(k) != v}
    if changed:
        detail = ", ".join(f"{k}: {a} -> {b}" for k, (a, b) in changed.items())
        raise DesignError(f"{path.parent} holds a search with other settings ({detail}); use another --out")


def run_search(cfg: SearchConfig, progress: Callable | None = None) -> dict:
    cfg = cfg.validate()
    out = Path(cfg.out)
    path = out / "record.jsonl"
    out.mkdir(parents=True, exist_ok=True)
    _check_same_search(cfg, out / "search.json")
    space = DesignSpace()
    optimizer = "grid" if cfg.grid is not None else cfg.optimizer
    opt = make(optimizer, space, cfg.seed, **({"levels": cfg.grid} if cfg.grid is not None else {}))
    fit_cfg = cfg.fitness_config()
    condition = scoring_condition(fit_cfg)
    finetunes = out / "finetunes"
    cluster, mapper = contextlib.nullcontext(), None
    if cfg.parallel > 1:
        from design.parallel import ray_cluster, ray_map  # Ray is imported by a parallel search only

        # absolute paths: a Ray worker's working directory need not be this one
        fit_cfg = dataclasses.replace(fit_cfg, checkpoint=str(Path(cfg.checkpoint).resolve()))
        finetunes = finetunes.resolve()
        cluster = ray_cluster(cfg.ray)
        mapper = functools.partial(ray_map, num_gpus=0 if cfg.device == "cpu" else 1)  # a GPU per fine-tune

    def fitness(xi, index):
        return finetune_fitness(fit_cfg, xi, finetunes / f"eval_{index:03d}")

    with cluster:
        summary = search(fitness, space, opt, cfg.total(), path, progress=progress, parallel=cfg.parallel, mapper=mapper)
    entries = record.load(path)
    plots.convergence(entries, out / "convergence.png", optimizer)
    if cfg.grid is not None:
        plots.heatmap(entries, cfg.grid, out / "heatmap.png")
    final = {k: summary[k] for k in ("best_xi", "best_fitness", "default_fitness", "evaluations")}
    best = next((e for e in entries if e.get("role", "search") == "search" and e["xi"] == summary["best_xi"]), {})
    default = next((e for e in entries if e.get("role") == "default"), {})
    for name, entry in (("best", best), ("default", default)):
        metrics = entry.get("metrics", {})
        final[f"{name}_success_rate"] = metrics.get("success_rate")
        final[f"{name}_episodes"] = metrics.get("robots")
    final["condition"] = condition
    final["finetune_iterations"] = cfg.finetune_iterations
    final["paper_finetune_iterations"] = PAPER_FINETUNE_ITERATIONS
    if cfg.confirm_episodes > 0:
        for name, entry in (("best", best), ("default", default)):
            measured = _fresh(fit_cfg, cfg.confirm_episodes, entry, path, condition)
            for role, label in (("zero_shot", "zero_shot"), ("confirm", "finetuned")):
                for key in ("success_rate", "success_rate_se", "mean_return", "mean_return_se"):
                    final[f"{name}_{label}_{key}"] = measured[role][key]
        final["confirm_episodes"] = measured["confirm"]["robots"]  # the same episodes for all four
        entries = record.load(path)
    final["evaluation_wall_min"] = round(sum(e.get("wall_s", 0.0) for e in entries) / 60, 2)  # fresh episodes included
    (out / "summary.json").write_text(json.dumps({**final, "task": cfg.task, "optimizer": optimizer}, indent=2))
    return final


def _fresh(fit_cfg: FitnessConfig, episodes: int, entry: dict, path: Path, condition: dict) -> dict[str, dict]:
    """role -> metrics of one evaluated design on fresh episodes: "confirm" its fine-tuned policy,
    "zero_shot" the pre-trained one, the same episodes for both; each recorded with its role
    (a rerun reads them back instead of measuring again)."""
    _, seeds = fresh_seeds(fit_cfg, episodes)
    entries = record.load(path)
    found = {}
    for e in entries:
        if (e.get("role") in FRESH_ROLES and e["xi"] == entry["xi"] and e.get("condition") == condition
                and e["metrics"].get("seeds") == seeds):
            found.setdefault(e["role"], e["metrics"])
    missing = [role for role in FRESH_ROLES if role not in found]
    if not missing:
        return found
    policies = {"zero_shot": Path(fit_cfg.checkpoint), "confirm": finetuned_checkpoint(fit_cfg, Path(entry["run"]))}
    t0 = time.perf_counter()
    measured = fresh_episodes(fit_cfg, np.asarray(entry["xi"], float), {r: policies[r] for r in missing}, episodes)
    wall = round((time.perf_counter() - t0) / len(missing), 3)
    for role in missing:
        index = next_index(record.load(path))
        record.append(path, {"index": index, "role": role, "xi": entry["xi"], "of_index": entry["index"],
                             "fitness": objective_value(fit_cfg.objective, measured[role]), "metrics": measured[role],
                             "condition": condition, "policy": str(policies[role]), "wall_s": wall})
    return {**found, **measured}
