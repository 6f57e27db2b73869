"""`cli search` as a function: optimiser + fine-tune fitness + record + plots in one folder."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Callable

from design import plots, record
from design.fitness import FitnessConfig, finetune_fitness
from design.optimizers import make
from design.search import search
from design.space import DesignSpace
from learning.checkpoint import load_policy
from physics.env import TASK_OBSTACLES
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
        if self.total() < 1:
            raise DesignError(f"budget must be at least 1, got {self.budget}")
        load_policy(self.checkpoint)
        record.load(Path(self.out) / "record.jsonl")  # a corrupt record stops here, untouched
        return self


def _check_same_search(cfg: SearchConfig, path: Path) -> None:
    """A rerun must be the same search (a larger budget extends it): its record would otherwise
    mix two fitness definitions."""
    settings = {k: str(v) for k, v in dataclasses.asdict(cfg).items() if k not in ("out", "budget", "device")}
    if path.is_file():
        stored = json.loads(path.read_text())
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
                            obstacle_size=cfg.obstacle_size, seed=cfg.seed,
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
    final["evaluation_wall_min"] = round(sum(e.get("wall_s", 0.0) for e in entries) / 60, 2)  # default included
    (out / "summary.json").write_text(json.dumps({**final, "task": cfg.task, "optimizer": optimizer}, indent=2))
    return final
