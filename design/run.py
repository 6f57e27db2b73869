"""`cli search` as a function: optimiser + fine-tune fitness + record + plots in one folder."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Callable, Literal

import numpy as np

from design import plots, record
from design.fitness import FitnessConfig, confirm, finetune_fitness, objective_value
from design.optimizers import make
from design.search import search
from design.space import DesignSpace
from learning.checkpoint import load_policy
from physics.env_config import TASK_OBSTACLES
from physics.robot import DesignError


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    task: str = "long_jump"
    budget: int = 20
    out: Path = Path("runs/search")
    optimizer: str = "bo"
    checkpoint: str = "assets/policies/jump-pretrained"
    finetune_iterations: int = 5
    finetune_nworld: int = 512
    eval_robots: int = 512
    obstacle_size: float | None = 0.6  # m, the gap/box of fine-tuning and fitness; None: hardest level
    objective: Literal["return", "success"] = "return"
    confirm_episodes: int = 0  # fresh episodes re-measuring the best and the default design at the end
    grid: int | None = None  # evaluate the grid^4 designs and draw the heatmap
    seed: int = 0
    device: str = "cpu"

    def total(self) -> int:
        return self.grid**4 if self.grid is not None else self.budget

    def validate(self) -> "SearchConfig":
        """Raises on bad input before any work: unknown task, budget < 1, bad checkpoint, corrupt record."""
        if self.task not in TASK_OBSTACLES:
            raise KeyError(f"unknown task {self.task!r}; known tasks: {sorted(TASK_OBSTACLES)}")
        if self.obstacle_size is not None and not 0.0 < self.obstacle_size <= 1.5:
            raise DesignError(f"obstacle size must be in (0, 1.5] m, got {self.obstacle_size}")
        if self.confirm_episodes < 0:
            raise DesignError(f"confirm episodes must be >= 0, got {self.confirm_episodes}")
        if self.total() < 1:
            raise DesignError(f"budget must be at least 1, got {self.budget}")
        load_policy(self.checkpoint)
        record.load(Path(self.out) / "record.jsonl")  # a corrupt record stops here, untouched
        return self


def _check_same_search(cfg: SearchConfig, path: Path) -> None:
    """A rerun must be the same search (a larger budget extends it): its record would otherwise
    mix two fitness definitions."""
    ignored = ("out", "budget", "device", "confirm_episodes")
    settings = {k: str(v) for k, v in dataclasses.asdict(cfg).items() if k not in ignored}
    if path.is_file():
        defaults = {f.name: str(f.default) for f in dataclasses.fields(SearchConfig)}
        stored = {**defaults, **json.loads(path.read_text())}  # a setting added later had its default
        changed = {k: (stored.get(k), v) for k, v in settings.items() if stored.get(k) != v}
        if changed:
            detail = ", ".join(f"{k}: {a} -> {b}" for k, (a, b) in changed.items())
            raise DesignError(f"{path.parent} holds a search with other settings ({detail}); use another --out")
    else:
        path.write_text(json.dumps(settings, indent=2))


def run_search(cfg: SearchConfig, progress: Callable | None = None) -> dict:
    cfg.validate()
    out = Path(cfg.out)
    path = out / "record.jsonl"
    out.mkdir(parents=True, exist_ok=True)
    _check_same_search(cfg, out / "search.json")
    space = DesignSpace()
    optimizer = "grid" if cfg.grid is not None else cfg.optimizer
    opt = make(optimizer, space, cfg.seed, **({"levels": cfg.grid} if cfg.grid is not None else {}))
    fit_cfg = FitnessConfig(checkpoint=cfg.checkpoint, task=cfg.task, finetune_iterations=cfg.finetune_iterations,
                            finetune_nworld=cfg.finetune_nworld, eval_robots=cfg.eval_robots,
                            obstacle_size=cfg.obstacle_size, objective=cfg.objective, seed=cfg.seed,
                            device=cfg.device)

    def fitness(xi, index):
        return finetune_fitness(fit_cfg, xi, out / "finetunes" / f"eval_{index:03d}")

    summary = search(fitness, space, opt, cfg.total(), path, progress=progress)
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
    if cfg.confirm_episodes > 0:
        for name, entry in (("best", best), ("default", default)):
            metrics = _confirmed(fit_cfg, cfg.confirm_episodes, entry, path)
            final[f"confirm_{name}_success_rate"] = metrics["success_rate"]
            final[f"confirm_{name}_success_rate_se"] = metrics["success_rate_se"]
            final[f"confirm_{name}_mean_return"] = metrics["mean_return"]
        final["confirm_episodes"] = metrics["robots"]
        entries = record.load(path)
    final["evaluation_wall_min"] = round(sum(e.get("wall_s", 0.0) for e in entries) / 60, 2)  # default and confirmations included
    (out / "summary.json").write_text(json.dumps({**final, "task": cfg.task, "optimizer": optimizer}, indent=2))
    return final


def _confirmed(fit_cfg: FitnessConfig, episodes: int, entry: dict, path: Path) -> dict:
    """The re-measured metrics of one evaluated design, recorded with role "confirm" (a rerun
    reads them back instead of measuring again)."""
    entries = record.load(path)
    for e in entries:
        if e.get("role") == "confirm" and e["xi"] == entry["xi"] and e["metrics"]["robots"] >= episodes:
            return e["metrics"]
    t0 = time.perf_counter()
    metrics = confirm(fit_cfg, np.asarray(entry["xi"], float), Path(entry["run"]), episodes)
    record.append(path, {"index": len(entries), "role": "confirm", "xi": entry["xi"],
                         "fitness": objective_value(fit_cfg.objective, metrics),
                         "metrics": metrics, "of_index": entry["index"], "wall_s": round(time.perf_counter() - t0, 3)})
    return metrics
