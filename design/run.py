"""`cli search` as a function: optimiser + fine-tune fitness + record + plots in one folder.

The design space is the starting policy's: the 4 leg scales xi, or for a policy trained across
modular legs (`cli pretrain --modular-segments N`) its genes (design.space.ModularSpace: seed
003's one chromosome for every leg, or front and hind apart); the best modular design is also
written as a design file (best_design.json, `cli export --modular`).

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
from design.fitness import (OBJECTIVES, SEED003_TERRAIN, FitnessConfig, checkpoint_sha256, finetune_fitness,
                            finetuned_checkpoint, fresh_episodes, fresh_seeds, objective_value, policy_recipe,
                            scoring_condition)
from design.optimizers import make
from design.search import next_index, search
from design.space import DesignSpace, ModularSpace
from learning.checkpoint import load_policy
from learning.conditions import CODESIGN_CONDITION, EvalCondition
from learning.evaluate import SEED003_METRICS
from learning.recipes import PAPER_FINETUNE_ITERATIONS, check_task, modular_config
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
    # of every scored episode; its obstacle size and ground are the fine-tune's
    condition: EvalCondition = CODESIGN_CONDITION
    # return (seed 000), success, or seed003: F = w1 speed + w2 stability + w3 energy efficiency
    # (design.fitness), on the condition's ground, by default SEED003_TERRAIN (fractal noise)
    objective: Literal["return", "success", "seed003"] = "return"
    # seed003: (w1, w2, w3); seed 003 states none, so its plain sum
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # a modular-leg policy: search the front and the hind pair's genes apart (6N), not seed 003's
    # one chromosome (3N) for every leg
    separate_pairs: bool = False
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
                             condition=self.condition, objective=self.objective, weights=tuple(self.weights),
                             seed=self.seed, device=self.device, nshards=None)

    def validate(self) -> "SearchConfig":
        """Raises on bad input before any work: unknown task, budget < 1, bad condition, objective,
        weights or checkpoint, a grid or pair option the policy's design space has not, corrupt
        record. Resolves the checkpoint's default and objective seed003's default ground."""
        check_task(self.task)
        self.condition.validate()
        if self.objective not in OBJECTIVES:
            raise DesignError(f"unknown objective {self.objective!r}; known: {', '.join(OBJECTIVES)}")
        weights = tuple(self.weights)
        if len(weights) != 3 or not all(isinstance(w, (int, float)) and np.isfinite(w) for w in weights):
            raise DesignError(f"weights are 3 finite numbers (speed, stability, energy efficiency), got {self.weights}")
        if self.objective != "seed003" and weights != SearchConfig.weights:
            raise DesignError(f"weights {weights} are those of objective seed003's F; objective {self.objective!r} "
                              "has none")
        if self.confirm_episodes < 0:
            raise DesignError(f"confirm episodes must be >= 0, got {self.confirm_episodes}")
        if self.total() < 1:
            raise DesignError(f"budget must be at least 1, got {self.budget}")
        if self.parallel < 1:
            raise DesignError(f"parallel must be at least 1 (designs evaluated at once), got {self.parallel}")
        if self.ray is not None and self.parallel == 1:
            raise DesignError(f"a Ray cluster ({self.ray}) needs parallel 2 or more: parallel 1 evaluates one "
                              "design at a time, here, without Ray")
        condition = self.condition
        if self.objective == "seed003" and condition.terrain is None:
            condition = dataclasses.replace(condition, terrain=SEED003_TERRAIN)
        resolved = dataclasses.replace(self, checkpoint=self.checkpoint or start_policy(self.task), condition=condition)
        modular = modular_config(policy_recipe(resolved.fitness_config()))  # its recipe, not yet its weights
        if modular is None and self.separate_pairs:
            raise DesignError(f"separate pairs are a search over modular-leg genes; {resolved.checkpoint} reads leg "
                              "scales xi (a policy of `cli pretrain --modular-segments N` reads genes)")
        if modular is not None and self.grid is not None:
            raise DesignError(f"a grid walks the {self.grid}^4 leg scales; {resolved.checkpoint} is a modular-leg "
                              f"policy, whose {3 * modular.n_segments} genes a grid cannot cover: use optimizer ga, "
                              "bo or random")
        scoring_condition(resolved.fitness_config())  # a condition or ground the policy's task and layout have not
        load_policy(resolved.checkpoint)
        record.load(Path(self.out) / "record.jsonl")  # a corrupt record stops here, untouched
        return resolved


# What a search fine-tunes per design unless told: the long jump from the leap teacher (jump
# distance 0.90 m at the default design; the jump policy's is 0.50 m), the high jump from the
# climb teacher (the one policy that climbs boxes), each fine-tuned under its own skill
# (learning.recipes.skill_task); the mixed track, which no teacher meets whole, from the jump policy.
START_POLICIES = {"long_jump": "assets/policies/leap-teacher", "high_jump": "assets/policies/climb-teacher"}


def start_policy(task: str) -> str:
    return START_POLICIES.get(task, "assets/policies/jump-pretrained")


def design_space(cfg: SearchConfig) -> DesignSpace:
    """The space the search works in: leg scales xi, or the genes of the policy's modular legs
    (its recipe's robot and segments; one chromosome for every leg unless separate_pairs)."""
    from physics.robots import get

    base = policy_recipe(cfg.fitness_config())
    modular = modular_config(base)
    if modular is None:
        return DesignSpace()
    return ModularSpace.of(get(base.robot).load(), modular, separate=cfg.separate_pairs)


def search_identity(cfg: SearchConfig) -> dict:
    """What a search's record means: the starting policy's content, the task, the objective, the
    scoring condition (obstacle size included) and every other setting of the fitness or the
    optimiser; seed003's weights and a modular space's genes and bounds where they apply. A
    rerun into the same folder must match it (a larger budget extends the search)."""
    fit = cfg.fitness_config()
    space = design_space(cfg)
    extra = {"weights": list(cfg.weights)} if cfg.objective == "seed003" else {}
    if isinstance(space, ModularSpace):
        extra["space"] = {"genes": list(space.names), "low": list(space.low), "high": list(space.high)}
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
        **extra,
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
    space = design_space(cfg)
    optimizer = "grid" if cfg.grid is not None else cfg.optimizer
    opt = make(optimizer, space, cfg.seed, **({"levels": cfg.grid} if cfg.grid is not None else {}))
    fit_cfg = cfg.fitness_config()
    condition = scoring_condition(fit_cfg)
    finetunes = out / "finetunes"
    cluster, mapper = contextlib.nullcontext(), None
    if cfg.parallel > 1:
        from design.parallel import ray_cluster, ray_map  # Ray is imported by a parallel search only

        # absolute paths: a Ray worker's working directory need not be this one
        # and one shard each: a task holds one CPU, so its envs run in one process (one per core
        # in every task put `parallel` x cores processes on the cores)
        fit_cfg = dataclasses.replace(fit_cfg, checkpoint=str(Path(cfg.checkpoint).resolve()), nshards=1)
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
    seed003 = SEED003_METRICS if cfg.objective == "seed003" else ()  # F's terms, stated beside it
    for name, entry in (("best", best), ("default", default)):
        metrics = entry.get("metrics", {})
        final[f"{name}_success_rate"] = metrics.get("success_rate")
        final[f"{name}_episodes"] = metrics.get("robots")
        for key in seed003:
            final[f"{name}_{key}"] = metrics.get(key)
    if isinstance(space, ModularSpace) and best:
        final["best_design"] = str(_write_design(space, modular_config(policy_recipe(fit_cfg)), best["xi"],
                                                 out / "best_design.json"))
    final["condition"] = condition
    final["finetune_iterations"] = cfg.finetune_iterations
    final["paper_finetune_iterations"] = PAPER_FINETUNE_ITERATIONS
    if cfg.confirm_episodes > 0:
        for name, entry in (("best", best), ("default", default)):
            measured = _fresh(fit_cfg, cfg.confirm_episodes, entry, path, condition)
            for role, label in (("zero_shot", "zero_shot"), ("confirm", "finetuned")):
                for key in ("success_rate", "success_rate_se", "mean_return", "mean_return_se", *seed003):
                    final[f"{name}_{label}_{key}"] = measured[role][key]
                if seed003:
                    final[f"{name}_{label}_fitness"] = objective_value(cfg.objective, measured[role], cfg.weights)
        final["confirm_episodes"] = measured["confirm"]["robots"]  # the same episodes for all four
        entries = record.load(path)
    final["evaluation_wall_min"] = round(sum(e.get("wall_s", 0.0) for e in entries) / 60, 2)  # fresh episodes included
    (out / "summary.json").write_text(json.dumps({**final, "task": cfg.task, "optimizer": optimizer}, indent=2))
    return final


def _write_design(space: ModularSpace, modular, vector, path: Path) -> Path:
    """A modular design file (physics.modular.load_design: `cli export --modular`) of a vector of
    the space: its genes (2, 3N) front and hind, and the segments they are read with."""
    design = {"genes": space.genes(vector).tolist(), "n_segments": modular.n_segments,
              "n_thigh": modular.thigh_segments}
    path.write_text(json.dumps(design, indent=2))
    return path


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
                             "fitness": objective_value(fit_cfg.objective, measured[role], fit_cfg.weights),
                             "metrics": measured[role],
                             "condition": condition, "policy": str(policies[role]), "wall_s": wall})
    return {**found, **measured}
