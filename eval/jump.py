"""Jump metrics (seed 000 Table 3): success per obstacle size, jump distance and height.

Success per episode is the env's one definition (physics.episode.on_far_side, upright, held
SUCCESS_HOLD_S). Jump distance (height) = the largest gap (box) with a success rate of at least 50% in the
sweep. Every row is measured under the same evaluation condition (`cli eval`'s: command,
episode length, randomisation), its obstacle size set to the row's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from eval.rollout import eval_recipe
from learning import checkpoint
from learning.evaluate import run_episodes
from learning.recipes import condition_env, stated_condition
from physics.env import BatchedEnv
from physics.robot import validate_xi

GAP_WIDTHS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
LEAP_GAPS = GAP_WIDTHS + (1.0,)  # the leap skill trains to 1.0 m (learning.recipes.SKILLS)
# 0.45 m between 0.4 and 0.5: the default design's climb passes 0.4 and fails 0.5, seed 000's 0.47 lies between
BOX_HEIGHTS = (0.2, 0.3, 0.4, 0.45, 0.5, 0.6, 0.7)
BAR_CLEARANCES = (0.45, 0.4, 0.35, 0.3, 0.26, 0.22)  # lower is harder
SLIT_WIDTHS = (0.48, 0.44, 0.4, 0.36, 0.32, 0.3, 0.28, 0.26)  # narrower is harder
# run: the rough layout's levels, 0 flat ground, k the (k-1)-th heightfield of
# physics.scene.SceneConfig.heightfields (fractal 4 cm, fractal 8 cm, hills 12 cm, steps 6 cm)
TERRAIN_LEVELS = (0, 1, 2, 3, 4)


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A task's size table: the sizes, what a size is, and its figure: the hardest size passed
    (success >= 50%), the largest for gaps and boxes, the smallest for bars and slits."""

    sizes: tuple[float, ...]
    label: str
    figure: str
    # (the sizes swept in order, those passed) -> the figure
    hardest: Callable[[Sequence[float], Iterable[float]], float] = lambda sizes, passed: max(passed)
    # the figure when no size passes: a jump of 0 m; no clearance, width or terrain (0 would read
    # as the best bar, or as flat ground passed)
    none_passed: float | None = 0.0


def smallest(sizes, passed):
    return min(passed)


def all_up_to(sizes, passed):
    """The last of `sizes` with it and every size before it passed (None: the first failed)."""
    last = None
    for size in sizes:
        if size not in passed:
            break
        last = size
    return last


SWEEPS = {
    "long_jump": Sweep(GAP_WIDTHS, "gap width (m)", "jump_distance_m"),
    "leap": Sweep(LEAP_GAPS, "gap width (m)", "jump_distance_m"),
    "high_jump": Sweep(BOX_HEIGHTS, "box height (m)", "jump_height_m"),
    "climb": Sweep(BOX_HEIGHTS, "box height (m)", "jump_height_m"),
    "crawl": Sweep(BAR_CLEARANCES, "bar clearance (m)", "min_clearance_m", smallest, None),
    "tilt": Sweep(SLIT_WIDTHS, "slit width (m)", "min_width_m", smallest, None),
    # the levels are not ordered by roughness (hills 12 cm before steps 6 cm): the figure is the
    # last level of the first run of passed ones, so a 4 with 3 failed cannot be read
    "run": Sweep(TERRAIN_LEVELS, "terrain level (0 flat, 1-4 heightfields)", "hardest_terrain_level", all_up_to, None),
}
TABLE_TASKS = tuple(SWEEPS)


def sweep(checkpoint_dir: str, cfg, sizes=None) -> dict:
    """Success rate per size for a task of SWEEPS (gap widths, box heights, bar clearances, slit
    widths), cfg an eval.rollout.EvalConfig (task, xi, episodes per size, condition, seed,
    device). The record names its figure and size label, so a model card reads it as it is."""
    if cfg.task not in SWEEPS:
        raise ValueError(f"the size table is for {TABLE_TASKS}, got {cfg.task!r}")
    xi = validate_xi(cfg.xi)
    policy = checkpoint.load_policy(checkpoint_dir)
    recipe = eval_recipe(policy, cfg)
    table = SWEEPS[recipe.task]  # a skill teacher's table is its skill's (leap: gaps up to 1.0 m)
    sizes = sizes or table.sizes
    # one env for the whole table: world i has size i % len(sizes), cfg.episodes worlds per size
    # (an env per size cost ~10 s of start-up each, more than its episodes)
    condition = dataclasses.replace(cfg.condition, obstacle_size=None)  # each row's size_m instead
    env_cfg = condition_env(recipe, condition, xi, cfg.episodes * len(sizes))
    if recipe.task == "run":  # the rows are terrains, not obstacle sizes
        env_cfg = dataclasses.replace(env_cfg, terrain_levels=tuple(int(s) for s in sizes))
    else:
        env_cfg = dataclasses.replace(env_cfg, obstacle_sizes=tuple(float(s) for s in sizes))
    with BatchedEnv(env_cfg) as env:
        ep = run_episodes(policy, env, cfg.seed)
    row_of = np.arange(env_cfg.nworld) % len(sizes)
    speed = ep.speed_fraction()
    rows = [{"size_m": size, "success_rate": float(ep.success[row_of == k].mean()), "episodes": cfg.episodes,
             "mean_return": float(ep.returns[row_of == k].mean()),
             "survival_rate": float(ep.survived[row_of == k].mean()),
             "speed_fraction": float(speed[row_of == k].mean())} for k, size in enumerate(sizes)]
    passed = [r["size_m"] for r in rows if r["success_rate"] >= 0.5]
    return {"task": recipe.task, **({"requested_task": cfg.task} if cfg.task != recipe.task else {}),
            "xi": [float(v) for v in xi],
            table.figure: table.hardest(tuple(sizes), passed) if passed else table.none_passed,
            "figure": table.figure, "size_label": table.label, "table": rows,
            "overflow_world_steps": ep.constraints.get("env/overflow_world_steps"),  # of the whole table
            "condition": stated_condition(recipe, condition)}


def format_table(result: dict) -> str:
    label = result.get("size_label") or ("gap width (m)" if result["task"] == "long_jump" else "box height (m)")
    lines = [f"| {label} | success | survival | speed / command | episodes |", "|---|---|---|---|---|"]
    lines += [f"| {r['size_m']:.2f} | {100 * r['success_rate']:.1f}% | {_pct(r.get('survival_rate'))} | "
              f"{_pct(r.get('speed_fraction'))} | {r['episodes']} |" for r in result["table"]]
    return "\n".join(lines)


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"
