"""The search loop: optimiser proposes xi, fitness evaluates it, the record keeps it.

xi is a design vector of the search's DesignSpace: the 4 leg scales, or a modular space's genes
(design.space.ModularSpace), recorded under "xi" either way. `fitness(xi, index) -> dict` must
return at least {"fitness": float}; anything else it returns (metrics, run path, seed) is
recorded. The space's default design ((1, 1, 1, 1); the base robot's legs) is evaluated with
the same budget as a reference, recorded with role "default". Entries of other roles (design.run's
fresh-episode re-measurements "confirm" and "zero_shot") are neither searched nor the default.

A parallel search (`parallel` q > 1) runs in rounds. Round r's designs are
`optimizer.suggest_batch(history, q)`, the history being the searched entries of the rounds
before it in (round, slot) order, so a round is a pure function of the record and the seed
whatever order its results came back in. Its evaluations go out together through `mapper`
(design.parallel.ray_map: Ray tasks) and the driver records each as it returns, with its
round, its slot and the round's size. Slot k's index is the round's first index + k, reserved
when the round starts: a rerun proposes an unfinished round again and evaluates only its
missing slots, under the indices the killed run gave them (a fine-tune folder named by index
resumes).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from design import record
from design.optimizers import Optimizer
from design.space import DesignSpace
from physics.robot import DesignError

Job = tuple[int, np.ndarray]  # (record index, xi) of one evaluation
# (fitness, jobs) -> (index, result, wall_s) of every job once, in any order
Mapper = Callable[[Callable[[np.ndarray, int], dict], list[Job]], Iterable[tuple[int, dict, float]]]


def search(
    fitness: Callable[[np.ndarray, int], dict],
    space: DesignSpace,
    optimizer: Optimizer,
    budget: int,
    record_path: str | Path,
    with_default: bool = True,
    progress: Callable[[int, dict, dict], None] | None = None,
    parallel: int = 1,
    mapper: Mapper | None = None,
) -> dict:
    """Runs until `budget` searched designs are recorded (resuming from the record). `parallel`
    q > 1: in rounds of q designs evaluated through `mapper` (default: here, one by one)."""
    if budget < 1:
        raise DesignError(f"budget must be at least 1, got {budget}")
    if parallel < 1:
        raise DesignError(f"parallel must be at least 1, got {parallel}")
    if parallel > 1:
        return _search_rounds(fitness, space, optimizer, budget, record_path, parallel, with_default, progress,
                              mapper or evaluate_here)
    entries = _load(record_path, space)
    searched = [e for e in entries if e.get("role", "search") == "search"]
    if with_default and not any(e.get("role") == "default" for e in entries):
        entries.append(_evaluate(fitness, np.asarray(space.default), next_index(entries), "default", record_path))
    while len(searched) < budget:
        xs = np.array([e["xi"] for e in searched]).reshape(-1, space.dim)
        ys = np.array([e["fitness"] for e in searched], float)
        xi = optimizer.suggest(xs, ys)
        entry = _evaluate(fitness, xi, next_index(entries), "search", record_path)
        entries.append(entry)
        searched.append(entry)
        if progress is not None:
            progress(len(searched), entry, summarize(entries))
    return summarize(entries)


def _search_rounds(fitness, space: DesignSpace, optimizer: Optimizer, budget: int, record_path, q: int,
                   with_default: bool, progress, mapper: Mapper) -> dict:
    entries = _load(record_path, space)
    if with_default and not any(e.get("role") == "default" for e in entries):
        [(index, result, wall)] = list(mapper(fitness, [(next_index(entries), np.asarray(space.default))]))
        entries.append(_entry(index, "default", space.default, result, wall))
        record.append(record_path, entries[-1])
    default = next((e for e in entries if e.get("role") == "default"), None)
    known = None if default is None else (np.array([default["xi"]]), np.array([default["fitness"]]))
    searched = [e for e in entries if e.get("role", "search") == "search"]
    while len(searched) < budget:
        r, first, size, done = _open_round(searched, q, next_index(entries))
        history = _history(searched, first)
        xs = np.array([e["xi"] for e in history]).reshape(-1, space.dim)
        ys = np.array([e["fitness"] for e in history], float)
        designs = optimizer.suggest_batch(xs, ys, size, known)
        size = len(designs)  # a GA generation's end can cut a new round short
        used = {e["index"] for e in entries}
        slots = {}  # index -> slot
        for k in [k for k in range(size) if k not in done][: budget - len(searched)]:
            index = first + k if first + k not in used else max(used) + 1  # taken meanwhile by another role
            used.add(index)
            slots[index] = k
        for index, result, wall in mapper(fitness, [(i, designs[k]) for i, k in slots.items()]):
            k = slots.pop(index)  # a KeyError here is a mapper that returned a job twice
            entry = _entry(index, "search", designs[k], result, wall, round=r, slot=k, batch=size)
            record.append(record_path, entry)
            entries.append(entry)
            searched.append(entry)
            if progress is not None:
                progress(len(searched), entry, summarize(entries))
    return summarize(entries)


def _load(record_path, space: DesignSpace) -> list[dict]:
    """The record's entries; raises RecordError if it holds designs of another space's size."""
    entries = record.load(record_path)
    other = next((e for e in entries if len(e["xi"]) != space.dim), None)
    if other is not None:
        raise record.RecordError(f"{record_path} holds designs of {len(other['xi'])} entries (index {other['index']}), "
                                 f"not of this search's {space.dim} ({', '.join(space.names[:3])}, ...)")
    return entries


def _round_starts(searched: list[dict]) -> dict[int, int]:
    """round -> its first index (a slot whose index was taken got a later one: the minimum)."""
    starts: dict[int, int] = {}
    for e in searched:
        if "round" in e:
            start = e["index"] - e["slot"]
            starts[e["round"]] = min(starts.get(e["round"], start), start)
    return starts


def _open_round(searched: list[dict], q: int, free: int) -> tuple[int, int, int, set[int]]:
    """(round, its first index, its size, its recorded slots) to run: the last round if
    unfinished, else a new one of q starting at index `free`."""
    starts = _round_starts(searched)
    if starts:
        r = max(starts)
        last = [e for e in searched if e.get("round") == r]
        if len(last) < last[0]["batch"]:
            return r, starts[r], last[0]["batch"], {e["slot"] for e in last}
        return r + 1, free, q, set()
    return 0, free, q, set()


def _history(searched: list[dict], before: int) -> list[dict]:
    """The searched entries a round starting at index `before` is proposed from, in proposal
    order: rounds by their first index, each by slot; a sequential entry is a round of one."""
    starts = _round_starts(searched)

    def key(e):
        return (starts[e["round"]], e["slot"]) if "round" in e else (e["index"], 0)

    return sorted((e for e in searched if key(e)[0] < before), key=key)


def evaluate_here(fitness, jobs: list[Job]):
    """The Mapper without workers: each job in this process, in order."""
    for index, xi in jobs:
        yield index, *timed(fitness, xi, index)


def timed(fitness, xi, index: int) -> tuple[dict, float]:
    """fitness(xi, index) and its wall time in s (measured where it runs)."""
    t0 = time.perf_counter()
    result = dict(fitness(np.asarray(xi, float), index))
    return result, round(time.perf_counter() - t0, 3)


def next_index(entries: list[dict]) -> int:
    """The index of the next record entry: after the largest (a killed round leaves reserved gaps)."""
    return max((e["index"] for e in entries), default=-1) + 1


def _evaluate(fitness, xi: np.ndarray, index: int, role: str, record_path) -> dict:
    entry = _entry(index, role, xi, *timed(fitness, xi, index))
    record.append(record_path, entry)
    return entry


def _entry(index: int, role: str, xi, result: dict, wall: float, **round_fields) -> dict:
    entry = {"index": index, "role": role, "xi": [float(v) for v in xi], **round_fields, **result, "wall_s": wall}
    entry["fitness"] = float(entry["fitness"])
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
