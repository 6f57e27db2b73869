"""Scripted ablations (issue 15) at their smoke preset: end to end, the result's shape, and a
rerun after a kill trains on where the arms stopped and reuses what was scored."""

import json
import os

import numpy as np

from eval.ablate import PRESETS
from eval.ablate.finetune import finetune, steps_to
from eval.ablate.pretrain_arms import dr
from learning.train import read_metrics


def test_dr_ablation_runs_end_to_end_and_resumes(tmp_path):
    preset = PRESETS["smoke"]
    out = tmp_path / "dr"
    first = dr(out, preset)
    assert set(first["arms"]) == {"spatial", "temporal", "none"}
    for arm in first["arms"].values():
        assert len(arm["per_design"]) == preset.designs and np.isfinite(arm["mean"])
        assert arm["mean"] == np.mean(arm["per_design"]).round(4)
    assert set(first["welch_p_vs_spatial"]) == {"temporal", "none"}
    assert first["budget"]["env_steps_per_arm_and_seed"] == preset.nworld * preset.iterations * 24
    # a kill during the last arm: its run folder lost, the middle arm's score not yet written
    import shutil

    shutil.rmtree(out / "none-seed0")
    for f in (out / "temporal-seed0").glob("score-*.json"):
        f.unlink()
    spatial_rows = (out / "spatial-seed0" / "metrics.jsonl").read_text()
    again = dr(out, preset)
    assert (out / "spatial-seed0" / "metrics.jsonl").read_text() == spatial_rows  # not trained again
    assert len(read_metrics(out / "none-seed0")) == preset.iterations
    for arm in ("spatial", "temporal"):  # same weights, same episodes: the same scores
        assert again["arms"][arm]["per_design"] == first["arms"][arm]["per_design"]


def test_finetune_ablation_counts_steps_to_the_target(tmp_path):
    assert steps_to([(100, 1.0), (200, 5.0), (300, 9.5)], 9.0) == 300
    assert steps_to([(100, 1.0)], 9.0) is None
    res = finetune(tmp_path / "ft", PRESETS["smoke"])
    (row,) = res["designs"]
    assert len(row["xi"]) == 4 and np.isfinite(row["zero_shot_score"]) and np.isfinite(row["finetune_score"])
    assert os.path.isdir(tmp_path / "ft" / "design0-finetune" / "checkpoint")
    json.dumps(res)  # a result file
