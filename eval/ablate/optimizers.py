"""GA vs BO vs random search over the leg scales xi on the same evaluation budget (seed 003's
genetic algorithm beside seed 000's GP-BO): each optimiser runs `cli search` itself
(design.run.run_search) for the same task, fitness (fine-tune then score), condition and number
of designs, once per seed; the seed sets both the optimiser's draws and the fine-tunes'.

Per optimiser: the best fitness found after each evaluation (mean and range over seeds), the
final best (mean +- std over seeds), a Welch p of each vs BO (two seeds: a weak test) and, per
seed, its confirmed best minus BO's (paired: the seed's searches share their seeds). A
search's best is the largest of its noisy evaluations, which favours an optimiser that samples
near its best often (BO, the GA): each best design is therefore measured again on fresh episodes
(design.run's confirmation, CONFIRM_EPISODES robots or the preset's search robots if fewer; the
default design too), and that figure
is tabled beside it. Whichever wins is what the table says: no optimiser is tuned here beyond
its defaults (design.optimizers). At a budget of a few generations the GA is near random search
by construction; the result states its generations.

Each search is its own folder (<optimiser>-seed<k>), so a killed ablation resumes its searches.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from design import record
from design.optimizers import GeneticAlgorithm
from design.run import run_search
from design.search import summarize
from eval.ablate.codesign import _search_block, search_config
from eval.ablate.common import Preset, welch_p

OPTIMIZERS = ("bo", "ga", "random")
CONFIRM_EPISODES = 256  # fresh robots that measure each search's best design (and the default) again
REFERENCE = "bo"  # seed 000's optimiser: every other one is tested against it


def optimizers(out: Path, preset: Preset, progress=None) -> dict:
    """The optimisers' searches and their best-so-far curves at the preset's search budget."""
    arms, block = {}, None
    confirm = min(CONFIRM_EPISODES, preset.search_robots)
    for opt in OPTIMIZERS:
        runs = []
        for seed in preset.optimizer_seeds:
            cfg = search_config(preset, preset.optimizer_task, out / f"{opt}-seed{seed}", optimizer=opt, seed=seed,
                                confirm_episodes=confirm)
            block = {k: v for k, v in _search_block(cfg).items() if k != "folder"}
            if progress:
                progress(f"optimizers: {opt}, seed {seed}, {cfg.budget} designs of {cfg.task}")
            final = run_search(cfg)
            entries = record.load(cfg.out / "record.jsonl")
            runs.append({"seed": seed, "folder": str(cfg.out), "best_xi": final["best_xi"],
                         "best_fitness": round(float(final["best_fitness"]), 4),
                         "default_fitness": round(float(final["default_fitness"]), 4),
                         # fresh episodes of the best and the default design's fine-tuned policies
                         "best_confirmed": _round(final.get("best_finetuned_mean_return")),
                         "default_confirmed": _round(final.get("default_finetuned_mean_return")),
                         # the best fitness after each evaluation, the default design not counted
                         "best_so_far": [round(float(v), 4) for v in summarize(entries)["best_so_far"]]})
        best = np.array([r["best_fitness"] for r in runs])
        confirmed = [r["best_confirmed"] for r in runs]
        arms[opt] = {"runs": runs, "mean": round(float(best.mean()), 4),
                     "std": round(float(best.std(ddof=1)), 4) if len(best) > 1 else None,
                     # every seed's best measured again, or none
                     "confirmed_mean": None if None in confirmed else round(float(np.mean(confirmed)), 4)}
    ref = [r["best_fitness"] for r in arms[REFERENCE]["runs"]]
    for opt, arm in arms.items():
        p = welch_p([r["best_fitness"] for r in arm["runs"]], ref) if opt != REFERENCE else None
        arm["welch_p_vs_bo"] = None if p is None else round(p, 4)
        # paired by seed on the fresh-episode figures: a search's maximum is optimistic, and the
        # searches of one seed share fine-tune and scoring seeds, so they are not independent samples
        if opt != REFERENCE:
            pairs = [(r["best_confirmed"], b["best_confirmed"]) for r, b in zip(arm["runs"], arms[REFERENCE]["runs"])]
            arm["confirmed_minus_bo"] = (None if any(None in q for q in pairs)
                                         else [round(a - b, 4) for a, b in pairs])
    budget = {**preset.search_budget_of(grid=False), "seeds_per_optimizer": len(preset.optimizer_seeds)}
    budget.pop("table_episodes_per_size", None)  # no jump tables here
    budget["confirm_episodes"] = confirm
    budget["ga_population"] = GeneticAlgorithm.population
    budget["ga_generations"] = round(preset.search_budget / GeneticAlgorithm.population, 2)  # the first one random
    return {"ablation": "optimizers", "preset": dataclasses.asdict(preset), "budget": budget, "task": preset.optimizer_task,
            "search": block, "optimizers": arms,
            "paper": {"claim": "seed 003 evolves modular legs by a GA and reports no comparison with BO; "
                               "seed 000 searches xi by GP-BO"}}


def _round(v):
    return None if v is None else round(float(v), 4)
