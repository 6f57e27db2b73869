"""Scripted ablations (issue 15) at their smoke preset: end to end, the result's shape, and a
rerun after a kill trains on where the arms stopped and reuses what was scored."""

import json
import os

import numpy as np
import pytest

from eval.ablate import PRESETS
from eval.ablate.finetune import finetune, steps_to
from eval.ablate import pretrain_arms
from eval.ablate.pretrain_arms import gamma
from learning.train import read_metrics


def test_pretraining_ablation_runs_end_to_end_and_resumes(tmp_path):
    """gamma's two arms (dr's three run the same code, see the next test)."""
    import dataclasses
    import shutil

    preset = PRESETS["smoke"]
    out = tmp_path / "gamma"
    # killed after every arm's first iteration, and before the last arm started
    gamma(out, dataclasses.replace(preset, iterations=1))
    shutil.rmtree(out / "0.99-seed0")
    first_row = (out / "0.98-seed0" / "metrics.jsonl").read_text().splitlines()[0]
    result = gamma(out, preset)
    assert set(result["arms"]) == {"0.98", "0.99"}
    for arm, a in result["arms"].items():
        rows = read_metrics(out / f"{arm}-seed0")
        assert [r["iteration"] for r in rows] == [1, 2]  # resumed from iteration 1, or trained from scratch
        assert len(a["per_design"]) == preset.designs and np.isfinite(a["mean"])
        assert a["mean"] == pytest.approx(np.mean(a["per_design"]), abs=1e-4)
    assert (out / "0.98-seed0" / "metrics.jsonl").read_text().splitlines()[0] == first_row
    assert set(result["welch_p_vs_0.98"]) == set(result["paired_p_vs_0.98"]) == {"0.99"}
    assert result["budget"]["env_steps_per_arm_and_seed"] == preset.nworld * preset.iterations * 24
    # a rerun of the finished ablation trains nothing and scores from the cache
    scores = {f: f.stat().st_mtime_ns for f in out.glob("*/score-*.json")}
    again = gamma(out, preset)
    assert {f: f.stat().st_mtime_ns for f in out.glob("*/score-*.json")} == scores
    assert all(again["arms"][a]["per_design"] == result["arms"][a]["per_design"] for a in result["arms"])
    with pytest.raises(ValueError, match="another recipe"):  # the folder of another preset's arms
        gamma(out, dataclasses.replace(preset, nworld=8))


def test_dr_ablation_has_seed_000s_three_arms(monkeypatch, tmp_path):
    seen = {}
    monkeypatch.setattr(pretrain_arms, "run_arms", lambda name, out, preset, arms, ref, paper, progress=None:
                        seen.update(name=name, arms=arms, ref=ref, paper=paper))
    pretrain_arms.dr(tmp_path, PRESETS["smoke"])
    assert seen["arms"] == {"spatial": {"dr": "spatial"}, "temporal": {"dr": "temporal"}, "none": {"dr": "none"}}
    assert seen["ref"] == "spatial" and seen["paper"]["temporal"] == [3.51, 0.30]


def test_finetune_ablation_counts_steps_to_the_target(tmp_path):
    assert steps_to([(100, 1.0), (200, 5.0), (300, 9.5)], 9.0) == 300
    assert steps_to([(100, 1.0)], 9.0) is None
    res = finetune(tmp_path / "ft", PRESETS["smoke"])
    (row,) = res["designs"]
    assert len(row["xi"]) == 4 and np.isfinite(row["zero_shot_score"]) and np.isfinite(row["finetune_score"])
    assert os.path.isdir(tmp_path / "ft" / "design0-finetune" / "checkpoint")
    json.dumps(res)  # a result file


def test_results_page_is_regenerated_byte_for_byte_from_the_result_files(tmp_path):
    """docs/results.md comes from results/ablate_*.json alone: the same files, the same page,
    each table beside the paper's figure with its preset, command and commit."""
    from eval.report import write_result
    from eval.results_page import write_results_page

    arms = {arm: {"mean": m, "std": 0.5, "per_design": [m - 0.5, m + 0.5], "recipe": {"dr": arm},
                  "curves": {"0": [[24, 1.0], [48, m]]}} for arm, m in (("spatial", 12.0), ("temporal", 3.0), ("none", 8.0))}
    result = {"ablation": "dr", "preset": {"name": "cpu"}, "budget": {"env_steps_per_arm_and_seed": 100},
              "arms": arms, "welch_p_vs_spatial": {"temporal": 0.001, "none": 0.02},
              "paired_p_vs_spatial": {"temporal": 0.0001, "none": 0.01},
              "paper": {"spatial": [15.58, 0.67], "temporal": [3.51, 0.30], "none": [9.91, None]}}
    results = tmp_path / "results"
    write_result(results / "ablate_dr.json", result, command="cli ablate dr --preset cpu",
                 git={"git_commit": "abc1234def", "git_dirty": False})
    page = write_results_page(results, tmp_path / "docs", repo=tmp_path)
    text = page.read_text()
    assert "| temporal | 3.000 ± 0.500 | 0.001 | 0.0001 | 3.51 ± 0.3 |" in text and "15.58 ± 0.67" in text
    assert "cli ablate dr --preset cpu" in text and "git abc1234 (clean tree)" in text
    assert (tmp_path / "docs" / "ablate_dr.png").is_file()
    assert write_results_page(results, tmp_path / "docs", repo=tmp_path).read_text() == text
    assert write_results_page(tmp_path / "none", tmp_path / "docs2") is None
