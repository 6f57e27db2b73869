"""GA vs BO vs random search over the leg scales xi on the same evaluation budget (seed 003's
genetic algorithm beside seed 000's GP-BO): each optimiser runs `cli search` itself
(design.run.run_search) for the same task, fitness (fine-tune then score), condition and number
of designs, once per seed; the seed sets both the optimiser's draws and the fine-tunes'.

Per optimiser: the best fitness found after each evaluation (mean and range over seeds), the
final best (mean +- std over seeds) and a Welch p of each vs BO. Whichever wins is what the
table says: no optimiser is tuned here beyond its defaults (design.optimizers).

Each search is its own folder (<optimiser>-seed<k>), so a killed ablation resumes its searches.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from design import record
from design.run import run_search
from design.search import summarize
from eval.ablate.codesign import _search_block, search_config
from eval.ablate.common import Preset, welch_p

OPTIMIZERS = ("bo", "ga", "random")
REFERENCE = "bo"  # seed 000's optimiser: every other one is tested against it


def optimizers(out: Path, preset: Preset, progress=None) -> dict:
    """The optimisers' searches and their best-so-far curves at the preset's search budget."""
    arms, block = {}, None
    for opt in OPTIMIZERS:
        runs = []
        for seed in preset.optimizer_seeds:
            cfg = search_config(preset, preset.optimizer_task, out / f"{opt}-seed{seed}", optimizer=opt, seed=seed)
            block = {k: v for k, v in _search_block(cfg).items() if k != "folder"}
            if progress:
                progress(f"optimizers: {opt}, seed {seed}, {cfg.budget} designs of {cfg.task}")
            final = run_search(cfg)
            entries = record.load(cfg.out / "record.jsonl")
            runs.append({"seed": seed, "folder": str(cfg.out), "best_xi": final["best_xi"],
                         "best_fitness": round(float(final["best_fitness"]), 4),
                         "default_fitness": round(float(final["default_fitness"]), 4),
                         # the best fitness after each evaluation, the default design not counted
                         "best_so_far": [round(float(v), 4) for v in summarize(entries)["best_so_far"]]})
        best = np.array([r["best_fitness"] for r in runs])
        arms[opt] = {"runs": runs, "mean": round(float(best.mean()), 4),
                     "std": round(float(best.std(ddof=1)), 4) if len(best) > 1 else None}
    ref = [r["best_fitness"] for r in arms[REFERENCE]["runs"]]
    for opt, arm in arms.items():
        p = welch_p([r["best_fitness"] for r in arm["runs"]], ref) if opt != REFERENCE else None
        arm["welch_p_vs_bo"] = None if p is None else round(p, 4)
    budget = {**preset.search_budget_of(grid=False), "seeds_per_optimizer": len(preset.optimizer_seeds)}
    budget.pop("table_episodes_per_size", None)  # no jump tables here
    return {"ablation": "optimizers", "preset": dataclasses.asdict(preset), "budget": budget, "task": preset.optimizer_task,
            "search": block, "optimizers": arms,
            "paper": {"claim": "seed 003 evolves modular legs by a GA and reports no comparison with BO; "
                               "seed 000 searches xi by GP-BO"}}
