"""Seed 000 Fig. 2: fine-tuning the pre-trained policy at a design vs training from scratch on
that design, the same recipe (design, terrain, gamma) and iterations each; the env steps each
takes to go 90 % of the way from the lower first reward rate to the better final one, their
ratio (paper: fine-tuning needs ~6.67 % of scratch's; where scratch never gets there, the ratio
is at most fine-tuning's steps over scratch's whole run), and the zero-shot score of the
pre-trained policy (0 iterations).

The curves are the reward rate (common.reward_rate), not the training episodes' returns: a
return is logged only when an episode ends, so the pre-trained arm's return curve began
with its few falls and "reached" the target when its first whole episodes did, at the same
4.13M env steps at every design (this ablation's first result, df415ae). The resolution is one
iteration, and every world starts at its spawn in the first (a lower rate for a while): a
fine-tune at the target from its second iteration and a scratch run short of it at the end say
the ratio is at most 2 / iterations, a bound the budget sets, not a measured ratio."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from eval.ablate.common import REWARD_RATE, Preset, curve, random_designs, score, train_arm
from learning.checkpoint import load_policy
from learning.recipes import FINETUNE_GAMMA, Recipe, finetune_recipe

DESIGN_SEED = 7  # the fine-tune designs (a draw of their own)


def steps_to(points: list[tuple[int, float]], target: float) -> int | None:
    """Env steps of the first iteration whose value reaches target (None: never)."""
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
        if not f_curve or not s_curve:
            raise ValueError(f"{f_dir} or {s_dir} logged no iteration: a preset of at least one fine-tune iteration")
        low, best = min(f_curve[0][1], s_curve[0][1]), max(f_curve[-1][1], s_curve[-1][1])
        target = low + 0.9 * (best - low)
        f_steps, s_steps = steps_to(f_curve, target), steps_to(s_curve, target)
        # scratch short of the target: it needs more than its whole run, so the ratio is at most this
        bound = f_steps / (s_steps or s_curve[-1][0]) if f_steps is not None else None
        rows.append({
            "xi": [round(float(v), 4) for v in xi],
            "zero_shot_score": zero,
            "finetune_score": float(score(f_ckpt, tuned, xi[None], preset.episodes, f_dir, episode_s=preset.score_episode_s)[0]),
            "scratch_score": float(score(s_ckpt, scratch, xi[None], preset.episodes, s_dir, episode_s=preset.score_episode_s)[0]),
            "target_reward_per_step": round(target, 6),
            "finetune_steps_to_target": f_steps, "scratch_steps_to_target": s_steps,
            "ratio": round(f_steps / s_steps, 4) if f_steps is not None and s_steps else None,
            "ratio_at_most": round(bound, 4) if bound is not None else None,
            "curves": {"finetune": f_curve, "scratch": s_curve},
        })
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    bounds = [r["ratio_at_most"] for r in rows]
    return {"ablation": "finetune", "preset": dataclasses.asdict(preset), "budget": preset.budget(), "policy": str(policy),
            "gamma": FINETUNE_GAMMA, "curve": REWARD_RATE, "designs": rows,
            "mean_ratio": round(float(np.mean(ratios)), 4) if ratios else None,
            # the largest over designs (None where a fine-tune never reached the target)
            "ratio_at_most": None if None in bounds or not bounds else max(bounds),
            "paper": {"ratio": 0.0667}}
