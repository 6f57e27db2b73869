"""Pre-training ablations (seed 000 Table 1 and Fig. 1): arms that differ in one recipe knob,
each trained from scratch with the same budget and seeds, all scored over the same random
designs (common.score). Two spreads and tests: over the designs (mean over seeds per design;
Welch and paired t-tests against the reference arm: with 100 designs almost any steady gap is
significant, and the std says how much the designs differ) and over the seeds (each seed's mean
over the designs; a Welch test over seeds, seed 000's kind of test by its own figures, weak with
two seeds). Every arm's learning curve is the reward rate (common.reward_rate) on its own
curriculum, so a faster learner on harder ground can read lower: the curriculum level is kept
beside it."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from eval.ablate.common import REWARD_RATE, Preset, checkpoint_iteration, curve, paired_p, random_designs, score, summary, train_arm, welch_p
from learning.recipes import Recipe


def run_arms(name: str, out: Path, preset: Preset, arms: dict[str, dict], reference: str, paper: dict,
             progress: Callable[[str], None] | None = None, shared: dict[str, Callable[[int], Path]] | None = None) -> dict:
    """arms: arm name -> Recipe fields it sets (walking pre-training on preset.layout). shared: arm
    -> the folder of seed s's run of the same recipe in another ablation, taken where that run is
    finished and its recipe equal (train_arm checks it), instead of training it again."""
    designs = random_designs(preset.designs)
    results = {}
    for arm, fields in arms.items():
        per_seed, curves, levels, folders = [], {}, {}, {}
        for seed in preset.seeds:
            recipe = Recipe(task="walk", layout=preset.layout, nworld=preset.nworld, iterations=preset.iterations,
                            seed=seed, checkpoint_every=preset.checkpoint_every, nshards=preset.nshards, **fields)
            own = out / f"{arm}-seed{seed}"
            # this ablation's own run where it has one (a rerun keeps what it scored before)
            folder = own if (own / "checkpoint").is_dir() else _shared_folder(shared, arm, seed, recipe) or own
            if progress:
                progress(f"{name}: {arm}, seed {seed}" + ("" if folder.parent == out else f" (from {folder})"))
            ckpt = train_arm(recipe, folder)
            per_seed.append(score(ckpt, recipe, designs, preset.episodes, folder, seed=seed, episode_s=preset.score_episode_s))
            curves[str(seed)] = curve(folder)
            levels[str(seed)] = curve(folder, "env/level_mean")
            folders[str(seed)] = str(folder)
        seed_means = [float(np.mean(s)) for s in per_seed]
        results[arm] = {**summary(np.mean(per_seed, axis=0)), "recipe": fields, "curves": curves, "level_curves": levels,
                        "folders": folders, "seed_means": [round(v, 4) for v in seed_means],
                        "seed_std": round(float(np.std(seed_means, ddof=1)), 4) if len(seed_means) > 1 else None}
    others = [arm for arm in arms if arm != reference]
    ref = results[reference]
    p = {arm: welch_p(ref["per_design"], results[arm]["per_design"]) for arm in others}
    paired = {arm: paired_p(ref["per_design"], results[arm]["per_design"]) for arm in others}
    over_seeds = {arm: welch_p(ref["seed_means"], results[arm]["seed_means"]) for arm in others}
    return {"ablation": name, "preset": dataclasses.asdict(preset), "budget": preset.budget(), "arms": results,
            f"welch_p_vs_{reference}": p, f"paired_p_vs_{reference}": paired, f"seed_welch_p_vs_{reference}": over_seeds,
            "paper": paper, "curve": REWARD_RATE,
            "spread": "std over the designs (mean over seeds per design); seed_std: over the seeds' means over the designs",
            "score": (f"return of one {preset.score_episode_s:g} s episode per design (common.SCORE_CONDITION), the mean over "
                      "the preset's episodes per design and seed, then over seeds")}


def _shared_folder(shared: dict[str, Callable[[int], Path]] | None, arm: str, seed: int, recipe: Recipe) -> Path | None:
    """Another ablation's finished run of this arm's recipe and seed, or None (see run_arms)."""
    folder = shared[arm](seed) if shared and arm in shared else None
    if folder is None or not (folder / "checkpoint").is_dir():
        return None
    if checkpoint_iteration(folder / "checkpoint") != recipe.iterations:
        return None  # unfinished (it may be training now, under its own ablation), or another budget
    try:
        train_arm(recipe, folder)  # finished: checks the recipe and trains nothing
    except ValueError:  # another recipe (another preset)
        return None
    return folder


def dr(out: Path, preset: Preset, progress=None) -> dict:
    """Seed 000 Table 1: spatial vs temporal vs no design randomisation. The temporal arm's
    design changes end every world's episode (a time-out, bootstrapped), so its episodes last
    at most DomainRandomization.temporal_period steps and its curriculum (walk 4 m to be promoted) climbs
    less: its level curve shows it. The scoring ground is flat for every arm."""
    return run_arms("dr", out, preset, {"spatial": {"dr": "spatial"}, "temporal": {"dr": "temporal"}, "none": {"dr": "none"}},
                    "spatial", {"spatial": [15.58, 0.67], "temporal": [3.51, 0.30], "none": [9.91, 0.37],
                                "p_vs_spatial": {"temporal": 4.42e-05, "none": 4.55e-04}}, progress)


def gamma(out: Path, preset: Preset, progress=None) -> dict:
    """Seed 000 Fig. 1: discount regularisation gamma_reg = 0.98 vs the standard 0.99. The 0.98
    arm is dr's spatial arm (the same recipe): a finished dr run at runs/ablate/dr-<preset>
    beside this ablation's folder is scored, not trained again. Activation regularisation (the
    paper's other arm) is not built."""
    dr_out = out.parent / f"dr-{preset.name}"
    return run_arms("gamma", out, preset, {"0.98": {"gamma": 0.98}, "0.99": {"gamma": 0.99}}, "0.98",
                    {"claim": "0.98 learns faster and ends higher than 0.99 across designs"}, progress,
                    shared={"0.98": lambda seed: dr_out / f"spatial-seed{seed}"})
