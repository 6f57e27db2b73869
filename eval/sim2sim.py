"""Sim2sim (seed 001 5.1, Tables 2-3): the same evaluation in the training simulator and in native
MuJoCo, side by side, with the drop in points.

The policy, observations, rewards, success check and condition are the same in both columns
(physics.native runs behind the env's simulator interface); only the engine differs
(EvalCondition.engine): MuJoCo-Warp with the training solver, then native C MuJoCo with a
deployment-grade solver and ray-cast perception ("mujoco"), or the native physics with the
training engine's analytic height scan ("mujoco-analytic", the perception swap: if the drop
stays, it is the physics; if it goes, the perception), or native MuJoCo with the training
solver's settings ("mujoco-training-solver", the solver swap: of a physics drop, what the
deployment solver's settings cause and what MuJoCo-Warp against C MuJoCo).
"""

from __future__ import annotations

import dataclasses

from eval.jump import sweep
from eval.rollout import EvalConfig, evaluate

# per-episode rates compared in points; velocity in m/s
RATES = ("survival_rate", "success_rate")


def _on(cfg: EvalConfig, engine: str) -> EvalConfig:
    return dataclasses.replace(cfg, condition=dataclasses.replace(cfg.condition, engine=engine))


def compare(checkpoint_dir: str, cfg: EvalConfig) -> dict:
    """`cli eval` in the training engine and in cfg.condition.engine: the latter's result, with
    "training_engine" (the former's figures) and "drop_points" (training minus native, in
    percentage points for rates, m/s for the forward velocity)."""
    train = evaluate(checkpoint_dir, dataclasses.replace(_on(cfg, "warp"), rerun=None))  # --rerun traces the native leg
    native = evaluate(checkpoint_dir, cfg)
    keys = [k for k in (*RATES, "forward_velocity_mps") if k in train]
    drop = {k: round((100.0 if k in RATES else 1.0) * (train[k] - native[k]), 6) for k in keys}
    return {**native, "training_engine": {k: train[k] for k in keys}, "drop_points": drop}


def compare_table(checkpoint_dir: str, cfg: EvalConfig) -> dict:
    """eval.jump.sweep in both engines: the native sweep, each row with "success_rate_train" and
    "drop_points", and the training engine's figure as "<figure>_train"."""
    train = sweep(checkpoint_dir, _on(cfg, "warp"))
    native = sweep(checkpoint_dir, cfg)
    rows = []
    for a, b in zip(train["table"], native["table"], strict=True):
        rows.append({**b, "success_rate_train": a["success_rate"],
                     "drop_points": round(100.0 * (a["success_rate"] - b["success_rate"]), 6)})
    figure = native["figure"]
    return {**native, "table": rows, f"{figure}_train": train[figure]}


def format_compare_table(result: dict) -> str:
    engine = result["condition"]["engine"]
    lines = [f"| {result['size_label']} | success (training sim) | success ({engine}) | drop (points) | episodes |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['size_m']:.2f} | {100 * r['success_rate_train']:.1f}% | {100 * r['success_rate']:.1f}% | "
              f"{r['drop_points']:+.1f} | {r['episodes']} |" for r in result["table"]]
    return "\n".join(lines)
