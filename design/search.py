"""The search loop: optimiser proposes xi, fitness evaluates it, the record keeps it.

`fitness(xi, index) -> dict` must return at least {"fitness": float}; anything else it returns
(metrics, run path, seed) is recorded. The default design (1, 1, 1, 1) is evaluated with the
same budget as a reference, recorded with role "default". Entries of other roles (design.run's
fresh-episode re-measurements "confirm" and "zero_shot") are neither searched nor the default.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from design import record
from design.optimizers import Optimizer
from design.space import DesignSpace
from physics.robot import DesignError

DEFAULT_XI = (1.0, 1.0, 1.0, 1.0)


def search(
    fitness: Callable[[np.ndarray, int], dict],
    space: DesignSpace,
    optimizer: Optimizer,
    budget: int,
    record_path: str | Path,
    with_default: bool = True,
    progress: Callable[[int, dict, dict], None] | None = None,
) -> dict:
    """Runs until `budget` searched designs are recorded (resuming from the record)."""
    if budget < 1:
        raise DesignError(f"budget must be at least 1, got {budget}")
    entries = record.load(record_path)
    searched = [e for e in entries if e.get("role", "search") == "search"]
    if with_default and not any(e.get("role") == "default" for e in entries):
        entries.append(_evaluate(fitness, np.asarray(DEFAULT_XI), len(entries), "default", record_path))
    while len(searched) < budget:
        xs = np.array([e["xi"] for e in searched]).reshape(-1, 4)
        ys = np.array([e["fitness"] for e in searched], float)
        xi = optimizer.suggest(xs, ys)
        entry = _evaluate(fitness, xi, len(entries), "search", record_path)
        entries.append(entry)
        searched.append(entry)
        if progress is not None:
            progress(len(searched), entry, summarize(entries))
    return summarize(entries)


def _evaluate(fitness, xi: np.ndarray, index: int, role: str, record_path) -> dict:
    t0 = time.perf_counter()
    result = dict(fitness(np.asarray(xi, float), index))
    entry = {"index": index, "role": role, "xi": [float(v) for v in xi], **result, "wall_s": round(time.perf_counter() - t0, 3)}
    entry["fitness"] = float(entry["fitness"])
    record.append(record_path, entry)
    return entry


def summarize(entries: list[dict]) -> dict:
    searched = [e for e in entries if e.get("role", "search") == "search"]
    default = next((e for e in entries if e.get("role") == "default"), None)
    best = max(searched, key=lambda e: e["fitness"]) if searched else None
    return {
        "best_xi": best["xi"] if best else None,
        "best_fitness": best["fitness"] if best else None,
        "default_fitness": default["fitness"] if default else None,
        "evaluations": len(searched),
        "best_so_far": list(np.maximum.accumulate([e["fitness"] for e in searched])) if searched else [],
    }
