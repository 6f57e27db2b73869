"""Pre-training ablations (seed 000 Table 1 and Fig. 1): arms that differ in one recipe knob,
each trained from scratch with the same budget and seeds, all scored over the same random
designs (common.score); mean +- std over designs, Welch t-tests against the reference arm, and
every arm's learning curve (the reward rate, common.reward_rate)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from eval.ablate.common import REWARD_RATE, Preset, curve, paired_p, random_designs, score, summary, train_arm, welch_p
from learning.recipes import Recipe


def run_arms(name: str, out: Path, preset: Preset, arms: dict[str, dict], reference: str, paper: dict,
             progress: Callable[[str], None] | None = None) -> dict:
    """arms: arm name -> Recipe fields it sets (walking pre-training on preset.layout)."""
    designs = random_designs(preset.designs)
    results = {}
    for arm, fields in arms.items():
        per_seed, curves = [], {}
        for seed in preset.seeds:
            folder = out / f"{arm}-seed{seed}"
            if progress:
                progress(f"{name}: {arm}, seed {seed}")
            recipe = Recipe(task="walk", layout=preset.layout, nworld=preset.nworld, iterations=preset.iterations,
                            seed=seed, checkpoint_every=preset.checkpoint_every, nshards=preset.nshards, **fields)
            ckpt = train_arm(recipe, folder)
            per_seed.append(score(ckpt, recipe, designs, preset.episodes, folder, seed=seed, episode_s=preset.score_episode_s))
            curves[str(seed)] = curve(folder)
        results[arm] = {**summary(np.mean(per_seed, axis=0)), "recipe": fields, "curves": curves}
    others = [arm for arm in arms if arm != reference]
    p = {arm: welch_p(results[reference]["per_design"], results[arm]["per_design"]) for arm in others}
    paired = {arm: paired_p(results[reference]["per_design"], results[arm]["per_design"]) for arm in others}
    return {"ablation": name, "preset": dataclasses.asdict(preset), "budget": preset.budget(), "arms": results,
            f"welch_p_vs_{reference}": p, f"paired_p_vs_{reference}": paired, "paper": paper, "curve": REWARD_RATE,
            "spread": "std over the designs (the paper's +- may be over seeds)",
            "score": "mean return per design of one episode per seed and episode (common.SCORE_CONDITION)"}


def dr(out: Path, preset: Preset, progress=None) -> dict:
    """Seed 000 Table 1: spatial vs temporal vs no design randomisation."""
    return run_arms("dr", out, preset, {"spatial": {"dr": "spatial"}, "temporal": {"dr": "temporal"}, "none": {"dr": "none"}},
                    "spatial", {"spatial": [15.58, 0.67], "temporal": [3.51, 0.30], "none": [9.91, None]}, progress)


def gamma(out: Path, preset: Preset, progress=None) -> dict:
    """Seed 000 Fig. 1: discount regularisation gamma_reg = 0.98 vs the standard 0.99."""
    return run_arms("gamma", out, preset, {"0.98": {"gamma": 0.98}, "0.99": {"gamma": 0.99}}, "0.98",
                    {"claim": "0.98 learns faster and ends higher than 0.99 across designs"}, progress)
