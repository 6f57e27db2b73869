"""Jump metrics (seed 000 Table 3): success per obstacle size, jump distance and height.

Success per episode is learning.evaluate.JumpTracker's (crossed the gap / on top of the box,
upright for 1 s). Jump distance (height) = the largest gap (box) with a success rate of at least
50% in the sweep.
"""

from __future__ import annotations

import dataclasses

from learning import checkpoint
from learning.evaluate import run_episodes
from physics.env import BatchedEnv
from physics.env_config import CommandRanges, DomainRandomization
from physics.robot import validate_xi
from physics.terrain import ObstacleRanges

GAP_WIDTHS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
BOX_HEIGHTS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)


def sweep(checkpoint_dir: str, task: str, xi, episodes: int, recipe_env, seed: int = 0, sizes=None) -> dict:
    """Success rate per size for long_jump (gap widths) or high_jump (box heights)."""
    if task not in ("long_jump", "high_jump"):
        raise KeyError(f"the size table is for long_jump or high_jump, got {task!r}")
    xi = validate_xi(xi)
    policy = checkpoint.load_policy(checkpoint_dir)
    sizes = sizes or (GAP_WIDTHS if task == "long_jump" else BOX_HEIGHTS)
    rows = []
    for size in sizes:
        ranges = ObstacleRanges(gap=(size, size)) if task == "long_jump" else ObstacleRanges(box=(size, size))
        cfg = dataclasses.replace(
            recipe_env, nworld=episodes, obstacles=ranges, difficulty=1.0,
            dr=DomainRandomization(mode="none", fixed_xi=tuple(float(v) for v in xi), friction=None, added_mass=None),
            commands=CommandRanges(vx=(1.0, 1.0), vy=(0.0, 0.0), yaw=(0.0, 0.0)),
        )
        with BatchedEnv(cfg) as env:
            ep = run_episodes(policy, env, seed)
        rows.append({"size_m": size, "success_rate": float(ep.success.mean()), "episodes": episodes,
                     "mean_return": float(ep.returns.mean())})
    passed = [r["size_m"] for r in rows if r["success_rate"] >= 0.5]
    key = "jump_distance_m" if task == "long_jump" else "jump_height_m"
    return {"task": task, "xi": [float(v) for v in xi], key: max(passed) if passed else 0.0, "table": rows}


def format_table(result: dict) -> str:
    label = "gap width (m)" if result["task"] == "long_jump" else "box height (m)"
    lines = [f"| {label} | success | episodes |", "|---|---|---|"]
    lines += [f"| {r['size_m']:.2f} | {100 * r['success_rate']:.1f}% | {r['episodes']} |" for r in result["table"]]
    return "\n".join(lines)
