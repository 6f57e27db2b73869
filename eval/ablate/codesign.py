"""Seed 000's co-design results, run through `cli search` itself (design.run.run_search):

- `grid` (Fig. 3): the k^4 full-factorial grid of designs, each fine-tuned from the pre-trained
  policy and scored (the search's fitness); the heatmap.
- `crural` (Sec. V): the grid's designs split by crural index (100 x shank / thigh, the front and
  hind pairs averaged) above and below 100; fitness mean +- std of each side and a Welch t-test
  (paper: 29.18 +- 2.02 vs 27.90 +- 1.76, p = 0.027, multi-task).
- `codesign` (Tables 2-3): a BO search per jump task; the best and the default design, each with
  its own fine-tuned policy from the search, through `cli eval --table`'s sweep (eval.jump) at the
  middle of the policy's training speeds (table_condition): jump distance (gaps) and jump height
  (boxes). Paper Table 3: the co-designed robot 1.00 m / 0.55 m,
  Extreme Parkour's policy on the standard robot 0.87 m / 0.47 m; the issue's target: the best
  design >= 10 % over the default one, both through the same pipeline.

Each search is its own folder under the ablation's, so a killed ablation resumes the search.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from design import record
from design.fitness import finetuned_checkpoint, policy_recipe
from design.run import SearchConfig, run_search, start_policy
from design.space import crural_index, segment_lengths
from eval.ablate.common import Preset, table_condition, welch_p
from learning.conditions import CODESIGN_CONDITION
from learning.recipes import skill_task
from learning.run_folder import git_state

GRID_TASK = "multi"  # seed 000 reads the crural index off its multi-task designs
# the search's scoring obstacle per task, where its start policy (design.run.start_policy) is at
# its limit at the default design, so that a better design can score higher: the leap teacher's
# jump distance is 0.90 m (the main search's 0.6 m gap it passed in 99-100 % at 8 of its first 9
# designs, whose returns then differ by the gait alone), the climb teacher passes 0.45 m boxes and at xi = 1.2 0.5 m
# (its card); the mixed track at a size the jump policy meets
SEARCH_SIZES = {"long_jump": 0.9, "high_jump": 0.5, "multi": 0.5}
TABLES = {"long_jump": ("long_jump",), "high_jump": ("high_jump",), "multi": ("long_jump", "high_jump")}


def search_config(preset: Preset, task: str, out: Path, **fields) -> SearchConfig:
    """The search an ablation runs for `task` at the preset's budget (no fresh-episode
    confirmation of its best design unless `fields` sets confirm_episodes)."""
    condition = dataclasses.replace(CODESIGN_CONDITION, obstacle_size=SEARCH_SIZES[task],
                                    episode_s=preset.search_episode_s)
    checkpoint = preset.search_checkpoint or start_policy(task)
    return SearchConfig(task=task, budget=preset.search_budget, out=out, checkpoint=checkpoint,
                        finetune_iterations=preset.search_iterations, finetune_nworld=preset.search_nworld,
                        eval_robots=preset.search_robots, condition=condition, **{"confirm_episodes": 0, **fields})


def _grid_entries(out: Path, preset: Preset, progress=None) -> tuple[SearchConfig, list[dict]]:
    cfg = search_config(preset, GRID_TASK, out / "grid", grid=preset.grid_levels)
    if progress:
        progress(f"grid: {cfg.total()} designs of task {GRID_TASK}")
    run_search(cfg)
    return cfg, [e for e in record.load(out / "grid" / "record.jsonl") if e.get("role") == "search"]


def _search_block(cfg: SearchConfig) -> dict:
    return {"task": cfg.task, "checkpoint": cfg.checkpoint, "finetune_iterations": cfg.finetune_iterations,
            "finetune_nworld": cfg.finetune_nworld, "eval_robots": cfg.eval_robots,
            "condition": cfg.condition.to_dict(), "folder": str(cfg.out)}


def grid(out: Path, preset: Preset, progress=None) -> dict:
    """Seed 000 Fig. 3: every design of the grid fine-tuned and scored."""
    cfg, entries = _grid_entries(out, preset, progress)
    fitness = np.array([e["fitness"] for e in entries])
    best = entries[int(np.argmax(fitness))]
    return {"ablation": "grid", "preset": dataclasses.asdict(preset), "budget": preset.search_budget_of(grid=True),
            "search": _search_block(cfg), "levels": preset.grid_levels,
            "designs": [{"xi": e["xi"], "fitness": round(e["fitness"], 4)} for e in entries],
            "best_xi": best["xi"], "best_fitness": round(best["fitness"], 4),
            "mean_fitness": round(float(fitness.mean()), 4), "std_fitness": round(float(fitness.std(ddof=1)), 4),
            "heatmap": str(cfg.out / "heatmap.png"),
            "paper": {"claim": "fine-tuning scores highest across all 81 structures (vs PCODP, EAT)"}}


def crural_split(entries: list[dict], robot: str = "lite3") -> dict:
    """Designs' fitness split by the robot's crural index (robot_crural_index, the robot's own
    segment lengths) > 100 vs < 100 (== 100 in neither); mean, std, count of each and
    the Welch p-value. Also each pair's own split, and how many designs have both pairs on one side."""
    thigh, shank = segment_lengths(robot)
    xi = np.array([e["xi"] for e in entries], float)
    fitness = np.array([e["fitness"] for e in entries])
    pairs = crural_index(xi, thigh, shank)  # (n, 2): front, hind
    above, below = _sides(pairs)
    return {**_split(robot_crural_index(xi, thigh, shank), fitness),
            "by_pair": {"front": _split(pairs[:, 0], fitness), "hind": _split(pairs[:, 1], fitness)},
            "both_pairs": {"above_100": int(np.sum(np.all(above, axis=1))), "below_100": int(np.sum(np.all(below, axis=1)))}}


def robot_crural_index(xi, thigh, shank) -> np.ndarray:
    """xi (..., 4) -> (...,): 100 x the summed shank over the summed thigh lengths, front and hind
    ((front, hind) nominal lengths, m): one index for the whole robot, where a mean of the pairs'
    ratios (design.space.crural_index) would count a long-shanked front pair over a short-shanked
    hind one as above 100. (Here, not in design.space: every edit there stales the search's result.)"""
    xi = np.asarray(xi, float)
    return 100.0 * (shank[0] * xi[..., 1] + shank[1] * xi[..., 3]) / (thigh[0] * xi[..., 0] + thigh[1] * xi[..., 2])


def _sides(index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(above 100, below 100) masks of crural indices; exactly 100 is on neither side."""
    return index > 100 + 1e-9, index < 100 - 1e-9


def _split(index: np.ndarray, fitness: np.ndarray) -> dict:
    above, below = _sides(index)
    sides = {"above_100": fitness[above], "below_100": fitness[below]}
    out = {k: {"mean": round(float(v.mean()), 4) if len(v) else None,
               "std": round(float(v.std(ddof=1)), 4) if len(v) > 1 else None, "designs": len(v)}
           for k, v in sides.items()}
    out["welch_p"] = welch_p(sides["above_100"], sides["below_100"])
    return out


def crural(out: Path, preset: Preset, progress=None) -> dict:
    """Seed 000 Sec. V: crural index > 100 vs < 100, from the grid (run here if not yet)."""
    from learning.checkpoint import load_policy

    cfg, entries = _grid_entries(out, preset, progress)
    robot = load_policy(cfg.checkpoint).meta.get("recipe", {}).get("robot", "lite3")
    thigh, shank = segment_lengths(robot)
    at_one = float(robot_crural_index([1.0] * 4, thigh, shank))
    return {"ablation": "crural", "preset": dataclasses.asdict(preset), "budget": preset.search_budget_of(grid=True),
            "search": _search_block(cfg), **crural_split(entries, robot),
            "index": f"100 x summed shank / summed thigh lengths, front and hind ({robot} at xi = 1: {at_one:.1f})",
            "paper": {"above_100": [29.177, 2.02], "below_100": [27.898, 1.76], "welch_p": 0.027}}


def _cached_sweep(file: Path, policy: Path, xi, task: str, preset: Preset) -> dict:
    """eval.jump.sweep of `policy` at xi, kept in `file` (a rerun after a kill reads it back while
    the policy's weights, the design and the table are the same)."""
    from design.fitness import checkpoint_sha256
    from eval.jump import sweep
    from eval.rollout import EvalConfig, eval_recipe
    from learning.checkpoint import load_policy

    condition = table_condition(eval_recipe(load_policy(policy), EvalConfig(task=task)))
    cfg = EvalConfig(task=task, xi=tuple(xi), episodes=preset.table_episodes, condition=condition)
    key = json.loads(json.dumps({"policy_sha256": checkpoint_sha256(policy), "eval": dataclasses.asdict(cfg),
                                 "sizes": list(preset.table_sizes(task)), "git": git_state().get("git_commit")}))
    try:
        stored = json.loads(file.read_text())
        if stored["key"] == key:
            return stored["sweep"]
    except (OSError, json.JSONDecodeError, KeyError):  # absent, or cut by a kill: sweep again
        pass
    swept = sweep(str(policy), cfg, sizes=preset.table_sizes(task))
    tmp = file.with_suffix(".tmp")
    tmp.write_text(json.dumps({"key": key, "sweep": swept}))
    os.replace(tmp, file)
    return swept


def codesign(out: Path, preset: Preset, progress=None) -> dict:
    """Seed 000 Tables 2-3: per task a BO search; its best vs the default design, each with the
    policy its fine-tune gave, through the jump sweep (cli eval --table)."""

    rows = {}
    for task in preset.codesign_tasks:
        cfg = search_config(preset, task, out / task)
        if progress:
            progress(f"codesign: search for {task}, {cfg.budget} designs")
        final = run_search(cfg)
        entries = [e for e in record.load(out / task / "record.jsonl") if e.get("role") in ("search", "default")]
        default = next(e for e in entries if e["role"] == "default")
        best = max(entries, key=lambda e: e["fitness"])  # the default itself when no searched design beats it
        designs = {}
        policy_task = policy_recipe(cfg.fitness_config()).task  # a skill teacher's tables are its skill's
        for name, entry in (("best", best), ("default", default)):
            policy = finetuned_checkpoint(cfg.fitness_config(), Path(entry["run"]))
            tables = {}
            for table_task in TABLES[task]:
                if progress:
                    progress(f"codesign: {task}, {name} design, {table_task} table")
                tables[table_task] = _cached_sweep(out / task / f"table-{name}-{table_task}.json", policy, entry["xi"],
                                                   skill_task(policy_task, table_task), preset)
            designs[name] = {"xi": entry["xi"], "fitness": round(entry["fitness"], 4), "policy": str(policy),
                             **{t["figure"]: t[t["figure"]] for t in tables.values()}, "tables": tables}
        gains = {}
        for figure in sorted({k for d in designs.values() for k in d if k.startswith("jump_")}):
            b, d = designs["best"][figure], designs["default"][figure]
            gains[figure] = round(b / d - 1, 4) if d else None  # relative gain; None: the default passes no size
        rows[task] = {"search": _search_block(cfg), "best_is_default": best is default,
                      "best_searched_fitness": round(final["best_fitness"], 4),
                      "default_fitness": round(final["default_fitness"], 4), "designs": designs, "relative_gain": gains}
    return {"ablation": "codesign", "preset": dataclasses.asdict(preset), "budget": preset.search_budget_of(grid=False),
            "tasks": rows,
            "paper": {"best": {"jump_distance_m": 1.00, "jump_height_m": 0.55},
                      "extreme_parkour": {"jump_distance_m": 0.87, "jump_height_m": 0.47},
                      "reward": {"long_jump": 28.23, "high_jump": 29.06}}}
