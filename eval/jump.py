"""Jump metrics (seed 000 Table 3): success per obstacle size, jump distance and height.

Long jump: an episode succeeds when the base has passed the far edge of the gap by 0.3 m with
every foot beyond it, and stays upright (tilt < 37 deg) for 1 s. High jump: when every foot
stands on the box top and the base is upright for 1 s. Jump distance (height) = the largest
gap (box) with a success rate of at least 50% in the sweep.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from learning import checkpoint
from learning.evaluate import run_episodes
from physics.env import BatchedEnv, CommandRanges, DomainRandomization
from physics.robot import validate_xi
from physics.terrain import ObstacleRanges

GAP_WIDTHS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
BOX_HEIGHTS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
HOLD_S = 1.0
UPRIGHT = -0.8  # gravity z in the base frame


class JumpTracker:
    """on_step callback of learning.evaluate.run_episodes: success per world, first episode."""

    def __init__(self, task: str, nworld: int, dt: float):
        self.task, self.dt = task, dt
        self.held = np.zeros(nworld)
        self.success = np.zeros(nworld, bool)

    def __call__(self, state, active):
        qpos = np.asarray(state.frame.qpos)
        x, y = qpos[:, 4], qpos[:, 5]
        gravity_z = -(1 - 2 * (x * x + y * y))  # R^T (0, 0, -1), z component
        upright = gravity_z < UPRIGHT
        rel_x = qpos[:, 0] - np.asarray(state.origin[:, 0])
        feet_x = np.asarray(state.frame.foot_pos[..., 0]) - np.asarray(state.origin[:, 0])[:, None]
        start, size = np.asarray(state.start), np.asarray(state.size)
        if self.task == "long_jump":
            far = start + size
            there = (rel_x > far + 0.3) & (feet_x.min(1) > far)
        else:
            ground = np.asarray(state.frame.foot_ground[..., 0])
            there = (ground.min(1) > size - 0.02) & (rel_x > start) & (rel_x < start + 1.5)
        ok = there & upright & active & ~np.asarray(state.done)
        self.held = np.where(ok, self.held + self.dt, 0.0)
        self.success |= self.held >= HOLD_S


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
            tracker = JumpTracker(task, episodes, env.dt)
            ep = run_episodes(policy, env, seed, on_step=tracker)
        rows.append({"size_m": size, "success_rate": float(tracker.success.mean()), "episodes": episodes,
                     "mean_return": float(ep.returns.mean())})
    passed = [r["size_m"] for r in rows if r["success_rate"] >= 0.5]
    key = "jump_distance_m" if task == "long_jump" else "jump_height_m"
    return {"task": task, "xi": [float(v) for v in xi], key: max(passed) if passed else 0.0, "table": rows}


def format_table(result: dict) -> str:
    label = "gap width (m)" if result["task"] == "long_jump" else "box height (m)"
    lines = [f"| {label} | success | episodes |", "|---|---|---|"]
    lines += [f"| {r['size_m']:.2f} | {100 * r['success_rate']:.1f}% | {r['episodes']} |" for r in result["table"]]
    return "\n".join(lines)
