"""Does the soft stage help? (seed 001's two-stage skill learning, issue 12.) One skill trained
from the same start with the same env-step budget two ways: soft dynamics (obstacles without
collision, the penetration penalty, its own size range) for part of the budget and then hard
dynamics for the rest, against hard dynamics for the whole budget; each policy's success per
obstacle size at the default design in hard dynamics (eval.jump.sweep, one condition for both),
and both training curves as the size at the mean curriculum level. One seed per arm (the paper
reports one policy each).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from eval.ablate.common import Preset, curve, table_condition, train_arm
from learning.checkpoint import load_meta
from learning.recipes import SKILLS, Recipe, env_config
from physics.env_config import TASK_OBSTACLES
from physics.terrain import Obstacle, obstacle_size


def _level_curve(folder: Path, recipe: Recipe, offset: int = 0) -> list[tuple[int, float]]:
    """(env steps + offset, obstacle size in m at the mean curriculum level) per iteration."""
    cfg = env_config(recipe)
    kind = int(_kinds(recipe.task)[0])
    top = cfg.curriculum.levels - 1
    return [(s + offset, round(float(obstacle_size(kind, level / top, cfg.obstacles)), 4))
            for s, level in curve(folder, "env/level_mean")]


def _kinds(task: str):
    return [k for k in TASK_OBSTACLES[task] if k != Obstacle.FLAT]


def soft(out: Path, preset: Preset, progress=None) -> dict:
    from eval.jump import SWEEPS, sweep
    from eval.rollout import EvalConfig

    skill, init = preset.soft_skill, Path(preset.soft_init)
    if not SKILLS[skill].soft_stage:
        raise ValueError(f"{skill} has no soft stage (learning.recipes.SKILLS)")
    base = Recipe.from_record(load_meta(init).get("recipe", {}))  # a missing start fails here
    n_soft, n_hard = preset.soft_iterations
    common = dict(task=skill, robot=base.robot, nworld=preset.soft_nworld, gamma=0.99, seed=0,
                  checkpoint_every=preset.checkpoint_every, nshards=preset.nshards, solver=base.solver)
    soft_recipe = Recipe(**common, soft=True, iterations=n_soft)
    two_stage = Recipe(**common, iterations=n_hard)
    hard_only = Recipe(**common, iterations=n_soft + n_hard)
    steps = lambda r: r.nworld * r.iterations * r.unroll  # noqa: E731

    if progress:
        progress(f"soft: {skill}, soft stage")
    soft_ckpt = train_arm(soft_recipe, out / "soft_stage", init=init)
    if progress:
        progress(f"soft: {skill}, hard stage after the soft one")
    arms = {"soft_then_hard": train_arm(two_stage, out / "soft_then_hard", init=soft_ckpt)}
    if progress:
        progress(f"soft: {skill}, hard dynamics only")
    arms["hard_only"] = train_arm(hard_only, out / "hard_only", init=init)

    sizes = SWEEPS[skill].sizes[: preset.table_size_count]
    condition = table_condition(hard_only)  # the skill's speeds (climb: 1.15 m/s), both arms alike
    columns = {}
    for arm, ckpt in arms.items():
        table = sweep(str(ckpt), EvalConfig(task=skill, episodes=preset.table_episodes, condition=condition), sizes=sizes)
        stages = ([{"stage": "soft", "curve": _level_curve(out / "soft_stage", soft_recipe)},
                   {"stage": "hard", "curve": _level_curve(out / arm, two_stage, offset=steps(soft_recipe))}]
                  if arm == "soft_then_hard" else [{"stage": "hard", "curve": _level_curve(out / arm, hard_only)}])
        columns[arm] = {"success_rate": [r["success_rate"] for r in table["table"]], "table": table["table"],
                        SWEEPS[skill].figure: table[SWEEPS[skill].figure], "stages": stages}
    return {"ablation": "soft", "skill": skill, "preset": dataclasses.asdict(preset), "init": str(init),
            "sizes_m": list(sizes), "size_label": SWEEPS[skill].label, "figure": SWEEPS[skill].figure,
            "budget": {"env_steps_per_arm": steps(hard_only), "soft_stage_env_steps": steps(soft_recipe),
                       "seeds_per_arm": 1, "episodes_per_size": preset.table_episodes, "start": str(init)},
            "soft_sizes_m": list(getattr(env_config(soft_recipe).obstacles, _kinds(skill)[0].name.lower())),
            "hard_sizes_m": list(getattr(env_config(hard_only).obstacles, _kinds(skill)[0].name.lower())),
            "condition": dataclasses.asdict(condition), "columns": columns,
            "claim": "seed 001: the soft stage lets the skill be learnt where hard dynamics alone stall",
            # what a second run from a checkpoint brings with it, beside the soft dynamics
            "differences": "the hard stage after the soft one starts its curriculum on the easiest sizes again, with a "
                           "fresh optimiser at the schedule's floor rate (as the hard-only arm starts), and a second "
                           "staggered first episode per world"}
