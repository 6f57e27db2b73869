"""Jump metrics (seed 000 Table 3): success per obstacle size, jump distance and height.

Success per episode is the env's one definition (physics.episode.on_far_side, upright, held
SUCCESS_HOLD_S). Jump distance (height) = the largest gap (box) with a success rate of at least 50% in the
sweep. Every row is measured under the same evaluation condition (`cli eval`'s: command,
episode length, randomisation), its obstacle size set to the row's.
"""

from __future__ import annotations

import dataclasses

from eval.rollout import eval_recipe
from learning import checkpoint
from learning.evaluate import run_episodes
from learning.recipes import condition_env, stated_condition
from physics.env import BatchedEnv
from physics.robot import validate_xi

GAP_WIDTHS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
BOX_HEIGHTS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
TABLE_TASKS = ("long_jump", "high_jump")


def sweep(checkpoint_dir: str, cfg, sizes=None) -> dict:
    """Success rate per size for long_jump (gap widths) or high_jump (box heights), cfg an
    eval.rollout.EvalConfig (task, xi, episodes per size, condition, seed, device)."""
    if cfg.task not in TABLE_TASKS:
        raise ValueError(f"the size table is for {TABLE_TASKS}, got {cfg.task!r}")
    xi = validate_xi(cfg.xi)
    policy = checkpoint.load_policy(checkpoint_dir)
    recipe = eval_recipe(policy, cfg)
    sizes = sizes or (GAP_WIDTHS if cfg.task == "long_jump" else BOX_HEIGHTS)
    rows = []
    for size in sizes:
        env_cfg = condition_env(recipe, dataclasses.replace(cfg.condition, obstacle_size=size), xi, cfg.episodes)
        with BatchedEnv(env_cfg) as env:
            ep = run_episodes(policy, env, cfg.seed)
        rows.append({"size_m": size, "success_rate": float(ep.success.mean()), "episodes": cfg.episodes,
                     "overflow_world_steps": ep.constraints.get("env/overflow_world_steps"),
                     "mean_return": float(ep.returns.mean())})
    passed = [r["size_m"] for r in rows if r["success_rate"] >= 0.5]
    key = "jump_distance_m" if cfg.task == "long_jump" else "jump_height_m"
    condition = stated_condition(recipe, dataclasses.replace(cfg.condition, obstacle_size=None))
    return {"task": cfg.task, "xi": [float(v) for v in xi], key: max(passed) if passed else 0.0, "table": rows,
            "condition": condition}  # obstacle_size None: each row's size_m


def format_table(result: dict) -> str:
    label = "gap width (m)" if result["task"] == "long_jump" else "box height (m)"
    lines = [f"| {label} | success | episodes |", "|---|---|---|"]
    lines += [f"| {r['size_m']:.2f} | {100 * r['success_rate']:.1f}% | {r['episodes']} |" for r in result["table"]]
    return "\n".join(lines)
