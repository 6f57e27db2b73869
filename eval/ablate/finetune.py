"""Seed 000 Fig. 2: fine-tuning the pre-trained policy at a design vs training from scratch on
that design, the same recipe (design, terrain, gamma) and iterations each; the env steps each
takes to go 90 % of the way from the lower first return to the better final one (training
episode returns), their ratio (paper: fine-tuning needs ~6.67 % of scratch's), and the zero-shot
score of the pre-trained policy (0 iterations)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from eval.ablate.common import Preset, curve, random_designs, score, train_arm
from learning.checkpoint import load_policy
from learning.recipes import FINETUNE_GAMMA, Recipe, finetune_recipe

DESIGN_SEED = 7  # the fine-tune designs (a draw of their own)


def steps_to(points: list[tuple[int, float]], target: float) -> int | None:
    """Env steps of the first iteration whose return reaches target (None: never)."""
    return next((s for s, r in points if r >= target), None)


def finetune(out: Path, preset: Preset, policy: Path = Path("assets/policies/walk-pretrained"), progress=None) -> dict:
    base = Recipe.from_record(load_policy(policy).meta.get("recipe", {}))
    designs = random_designs(preset.finetune_designs, DESIGN_SEED)
    rows = []
    for k, xi in enumerate(designs):
        tuned = dataclasses.replace(finetune_recipe(base, xi, preset.nworld, preset.finetune_iterations,
                                                    checkpoint_every=preset.checkpoint_every), nshards=preset.nshards)
        scratch = tuned  # the same task; only the start differs
        if progress:
            progress(f"finetune: design {k}")
        f_dir, s_dir = out / f"design{k}-finetune", out / f"design{k}-scratch"
        zero = float(score(Path(policy), tuned, xi[None], preset.episodes, out, episode_s=preset.score_episode_s)[0])
        f_ckpt = train_arm(tuned, f_dir, init=Path(policy))
        s_ckpt = train_arm(scratch, s_dir)
        f_curve, s_curve = curve(f_dir), curve(s_dir)
        curves = [c for c in (f_curve, s_curve) if c]  # no episode may have ended in a tiny budget
        target = None
        if curves:
            low, best = min(c[0][1] for c in curves), max(c[-1][1] for c in curves)
            target = low + 0.9 * (best - low)
        f_steps, s_steps = (steps_to(c, target) if target is not None else None for c in (f_curve, s_curve))
        rows.append({
            "xi": [round(float(v), 4) for v in xi],
            "zero_shot_score": zero,
            "finetune_score": float(score(f_ckpt, tuned, xi[None], preset.episodes, f_dir, episode_s=preset.score_episode_s)[0]),
            "scratch_score": float(score(s_ckpt, scratch, xi[None], preset.episodes, s_dir, episode_s=preset.score_episode_s)[0]),
            "target_return": round(target, 4) if target is not None else None,
            "finetune_steps_to_target": f_steps, "scratch_steps_to_target": s_steps,
            "ratio": round(f_steps / s_steps, 4) if f_steps is not None and s_steps else None,
            "curves": {"finetune": f_curve, "scratch": s_curve},
        })
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    return {"ablation": "finetune", "preset": dataclasses.asdict(preset), "budget": preset.budget(), "policy": str(policy),
            "gamma": FINETUNE_GAMMA, "designs": rows, "mean_ratio": round(float(np.mean(ratios)), 4) if ratios else None,
            "paper": {"ratio": 0.0667}}
