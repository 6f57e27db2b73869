"""Seed 001's leap study (its Table 1): the leap skill trained three ways from the same start
with the same budget - the baseline (obstacle and height scan reaching 1.51 m ahead), a longer
range (3.51 m), and the longer range with a lower energy weight and a fall penalty - and each policy's success per
gap width at the default design (eval.jump.sweep, one evaluation condition for all three),
beside the paper's columns. One seed per arm at every preset (the paper reports one policy each).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from eval.ablate.common import Preset, curve, table_condition, train_arm
from learning.checkpoint import load_meta
from learning.recipes import PARKOUR_REWARDS, SKILLS, Recipe, env_config

STUDY_GAPS = (0.4, 0.5, 0.6, 0.7)  # m, the paper's rows
# the paper lowers the energy weight and raises the penalty for failing the leap (values
# unstated): a tenth of the skill's energy weight, and the obstacle tasks' fall penalty (the
# skill reward has none: a fall only forfeits the alive bonus)
LOW_ENERGY = SKILLS["leap"].rewards.energy / 10
FALL_PENALTY = PARKOUR_REWARDS.termination
ARMS = {
    "baseline": {"perception_m": 1.51},
    "range": {"perception_m": 3.51},
    "range_energy": {"perception_m": 3.51, "energy": LOW_ENERGY, "termination": FALL_PENALTY},
}
# success (%) per gap width: baseline / observation-enhanced / + reward-tuned
PAPER = {"baseline": [100.0, 50.0, 0.0, 0.0], "range": [100.0, 88.33, 28.33, 0.0],
         "range_energy": [100.0, 93.33, 76.67, 13.33]}


def leap(out: Path, preset: Preset, progress=None) -> dict:
    from eval.jump import sweep
    from eval.rollout import EvalConfig

    init = Path(preset.leap_init)
    base = Recipe.from_record(load_meta(init).get("recipe", {}))  # a missing start fails here
    columns = {}
    for arm, fields in ARMS.items():
        if progress:
            progress(f"leap: {arm}")
        folder = out / arm
        recipe = Recipe(task="leap", robot=base.robot, nworld=preset.leap_nworld, iterations=preset.leap_iterations,
                        gamma=0.99, seed=0, checkpoint_every=preset.checkpoint_every, nshards=preset.nshards,
                        solver=base.solver, **fields)
        ckpt = train_arm(recipe, folder, init=init)
        condition = table_condition(recipe)  # the leap skill's 1.0-1.5 m/s: 1.25 m/s
        table = sweep(str(ckpt), EvalConfig(task="leap", episodes=preset.table_episodes, condition=condition),
                      sizes=STUDY_GAPS[: preset.table_size_count])
        scan = env_config(recipe).scan
        columns[arm] = {"recipe": fields, "success_rate": [r["success_rate"] for r in table["table"]],
                        "jump_distance_m": table["jump_distance_m"], "table": table["table"],
                        # the training success rate: the arms' returns differ by their energy terms
                        "curve": curve(folder, "env/success_rate"),
                        # the scan keeps the start's row spacing and adds rows ahead
                        # (learning.recipes.scan_config): a longer reach, not a coarser scan, and
                        # every arm starts acting as its start (learning.checkpoint.widen)
                        "scan_spacing_m": round((scan.x_max - scan.x_min) / (scan.nx - 1), 4),
                        "scan_rows": scan.nx, "scan_reach_m": round(scan.x_max, 4)}
    gaps = list(STUDY_GAPS[: preset.table_size_count])
    return {"ablation": "leap", "preset": dataclasses.asdict(preset), "init": str(init), "gaps_m": gaps,
            "budget": {"env_steps_per_arm": preset.leap_nworld * preset.leap_iterations * recipe.unroll, "seeds_per_arm": 1,
                       "episodes_per_gap": preset.table_episodes, "start": str(init)},
            "condition": dataclasses.asdict(condition), "columns": columns,
            "paper": {arm: v[: len(gaps)] for arm, v in PAPER.items()}}
