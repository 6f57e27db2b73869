"""Scripted ablations (issue 15) at their smoke preset: end to end, the result's shape, and a
rerun after a kill trains on where the arms stopped and reuses what was scored."""

import dataclasses
import json
import os

import numpy as np
import pytest

from eval.ablate import PRESETS
from eval.ablate.common import curve, reward_rate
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
        # the curve is the reward rate: one point per iteration, ended episodes or not
        assert a["curves"]["0"] == [(r["env_steps"], round(reward_rate(r), 6)) for r in rows]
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
    assert result["arms"]["0.98"]["level_curves"]["0"] == [(r["env_steps"], round(r["env/level_mean"], 6)) for r in
                                                          read_metrics(out / "0.98-seed0")]
    assert set(result["seed_welch_p_vs_0.98"]) == {"0.99"} and len(result["arms"]["0.99"]["seed_means"]) == len(preset.seeds)
    # the 0.98 arm is dr's spatial arm: a finished one beside it is taken, not trained again
    dr_arm = tmp_path / f"dr-{preset.name}" / "spatial-seed0"
    dr_arm.parent.mkdir()
    shutil.move(out / "0.98-seed0", dr_arm)
    shared = gamma(out, preset)
    assert not (out / "0.98-seed0").exists() and shared["arms"]["0.98"]["folders"] == {"0": str(dr_arm)}
    assert shared["arms"]["0.98"]["per_design"] == result["arms"]["0.98"]["per_design"]
    # an unfinished one (it may be training now) is not
    longer = gamma(out, dataclasses.replace(preset, iterations=preset.iterations + 1))
    assert longer["arms"]["0.98"]["folders"] == {"0": str(out / "0.98-seed0")} and len(read_metrics(dr_arm)) == 2


def test_dr_ablation_has_seed_000s_three_arms(monkeypatch, tmp_path):
    seen = {}
    monkeypatch.setattr(pretrain_arms, "run_arms", lambda name, out, preset, arms, ref, paper, progress=None:
                        seen.update(name=name, arms=arms, ref=ref, paper=paper))
    pretrain_arms.dr(tmp_path, PRESETS["smoke"])
    assert seen["arms"] == {"spatial": {"dr": "spatial"}, "temporal": {"dr": "temporal"}, "none": {"dr": "none"}}
    assert seen["ref"] == "spatial" and seen["paper"]["temporal"] == [3.51, 0.30]
    from learning.recipes import Recipe

    assert Recipe(dr="spatial") == Recipe(gamma=0.98)  # gamma's 0.98 arm is this spatial arm (run_arms' shared)


def test_finetune_ablation_counts_steps_to_the_target(tmp_path):
    assert steps_to([(100, 1.0), (200, 5.0), (300, 9.5)], 9.0) == 300
    assert steps_to([(100, 1.0)], 9.0) is None
    folder = tmp_path / "m"
    folder.mkdir()
    rows = [{"iteration": 1, "env_steps": 96, "reward/alive": 0.5, "reward/energy": -0.25, "train/episode_return": 9.0},
            {"iteration": 2, "env_steps": 192, "reward/alive": 0.75, "reward/energy": -0.125}]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert curve(folder) == [(96, 0.25), (192, 0.625)]  # every iteration, whether an episode ended or not
    assert curve(folder, "train/episode_return") == [(96, 9.0)]  # a key: the rows that log it
    assert reward_rate({"env_steps": 1, "train/episode_return": 9.0}) is None
    res = finetune(tmp_path / "ft", PRESETS["smoke"])
    (row,) = res["designs"]
    assert len(row["xi"]) == 4 and np.isfinite(row["zero_shot_score"]) and np.isfinite(row["finetune_score"])
    f, s = row["curves"]["finetune"], row["curves"]["scratch"]
    low, best = min(f[0][1], s[0][1]), max(f[-1][1], s[-1][1])
    assert row["target_reward_per_step"] == round(low + 0.9 * (best - low), 6)
    if row["finetune_steps_to_target"] is not None:  # the bound: over scratch's steps, or its whole run
        assert row["ratio_at_most"] == round(row["finetune_steps_to_target"] / (row["scratch_steps_to_target"] or s[-1][0]), 4)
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


def _fake_fitness(cfg, xi, run_dir):
    """A fitness known in closed form (the grid's real fine-tunes are the search's, tested in
    test_cli_train): longer shanks than thighs score higher."""
    import pathlib

    pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
    return {"fitness": float(xi[1] + xi[3] - xi[0] - xi[2]), "metrics": {}, "run": str(run_dir)}


def _fake_fresh(cfg, xi, policies, episodes):
    """design.fitness.fresh_episodes in closed form: every policy scores half _fake_fitness."""
    from design.fitness import fresh_seeds

    value = float(xi[1] + xi[3] - xi[0] - xi[2]) / 2
    metrics = {"success_rate": 0.0, "success_rate_se": 0.0, "mean_return": value, "mean_return_se": 0.0,
               "robots": episodes, "seeds": fresh_seeds(cfg, episodes)[1]}
    return {name: dict(metrics) for name in policies}


def test_grid_and_crural_split_the_full_factorial_grid(monkeypatch, tmp_path):
    from design import record
    from design import run as design_run
    from eval.ablate.codesign import crural, grid

    monkeypatch.setattr(design_run, "finetune_fitness", _fake_fitness)
    preset = PRESETS["smoke"]
    res = grid(tmp_path, preset)
    assert len(res["designs"]) == 16 and res["best_xi"] == [0.6, 1.4, 0.6, 1.4]
    assert res["best_fitness"] == pytest.approx(1.6) and (tmp_path / "grid" / "heatmap.png").is_file()
    # killed after 5 designs: the rerun evaluates only the other 11
    path = tmp_path / "grid" / "record.jsonl"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:6]) + "\n")  # the default and 5 grid designs
    calls = []
    monkeypatch.setattr(design_run, "finetune_fitness", lambda c, xi, d: calls.append(xi) or _fake_fitness(c, xi, d))
    cr = crural(tmp_path, preset)
    assert len(calls) == 11 and len(record.load(path)) == 17
    # by hand: Lite3's thighs are 0.200 m, its shanks 0.210 m (front and hind alike)
    xs = np.array([[a, b, c, d] for a in (0.6, 1.4) for b in (0.6, 1.4) for c in (0.6, 1.4) for d in (0.6, 1.4)])
    index = 105 * (xs[:, 1] + xs[:, 3]) / (xs[:, 0] + xs[:, 2])
    front = 105 * xs[:, 1] / xs[:, 0]
    fit = xs[:, 1] + xs[:, 3] - xs[:, 0] - xs[:, 2]
    assert cr["above_100"]["designs"] == int((index > 100).sum()) and cr["below_100"]["designs"] == int((index < 100).sum())
    assert cr["above_100"]["mean"] == pytest.approx(fit[index > 100].mean(), abs=1e-4)
    assert cr["below_100"]["std"] == pytest.approx(fit[index < 100].std(ddof=1), abs=1e-4)
    assert 0 <= cr["welch_p"] < 0.05  # the closed form favours long shanks
    assert cr["by_pair"]["front"]["above_100"]["designs"] == int((front > 100).sum())
    assert cr["by_pair"]["front"]["below_100"]["mean"] == pytest.approx(fit[front < 100].mean(), abs=1e-4)
    both = (front > 100) & (xs[:, 3] / xs[:, 2] > 100 / 105)
    assert cr["both_pairs"]["above_100"] == int(both.sum())
    json.dumps(res), json.dumps(cr)


def test_crural_index_is_the_whole_robots_summed_lengths():
    from eval.ablate.codesign import crural_split

    # front 100 x 0.21 / 0.12 = 175, hind 100 x 0.126 / 0.28 = 45: their mean (110) is above 100,
    # the robot's (100 x 0.336 / 0.4 = 84) below
    entries = [{"xi": [0.6, 1.0, 1.4, 0.6], "fitness": 1.0}, {"xi": [1.0, 1.2, 1.0, 1.2], "fitness": 3.0},
               {"xi": [1.0, 1.0, 1.0, 1.0], "fitness": 2.0}]
    cr = crural_split(entries)
    assert cr["below_100"]["designs"] == 1 and cr["below_100"]["mean"] == 1.0
    assert cr["above_100"]["designs"] == 2 and cr["above_100"]["mean"] == 2.5  # 105 at xi = 1: above
    assert cr["by_pair"]["front"]["above_100"]["designs"] == 3 and cr["by_pair"]["hind"]["below_100"]["designs"] == 1
    assert cr["both_pairs"] == {"above_100": 2, "below_100": 0}


def test_codesign_searches_and_sweeps_best_and_default(tmp_path):
    from eval.ablate.codesign import codesign

    preset = PRESETS["smoke"]
    res = codesign(tmp_path / "cd", preset)
    (row,) = res["tasks"].values()
    assert set(row["designs"]) == {"best", "default"} and row["designs"]["default"]["xi"] == [1.0, 1.0, 1.0, 1.0]
    for d in row["designs"].values():
        (table,) = d["tables"].values()
        assert [r["size_m"] for r in table["table"]] == [0.3, 0.4] and "jump_distance_m" in d
        assert table["condition"]["command_vx"] == 1.25  # the leap skill's 1.0-1.5 m/s, not cli eval's 0.8
    assert set(row["relative_gain"]) == {"jump_distance_m"}
    assert res["budget"]["designs_per_search"] == 1
    again = codesign(tmp_path / "cd", preset)  # a rerun reads the search back
    assert again["tasks"]["long_jump"]["designs"]["best"]["xi"] == row["designs"]["best"]["xi"]
    json.dumps(res)


def test_results_page_has_the_codesign_tables(tmp_path):
    from eval.report import write_result
    from eval.results_page import write_results_page

    git = {"git_commit": "abc1234def", "git_dirty": False}
    search = {"task": "multi", "checkpoint": "assets/policies/jump-pretrained", "finetune_iterations": 5, "eval_robots": 512}
    xs = [[a, b, 1.0, 1.0] for a in (0.6, 1.4) for b in (0.6, 1.4)]
    grid = {"ablation": "grid", "preset": {"name": "cpu"}, "budget": {"grid_designs": 4}, "search": search, "levels": 2,
            "designs": [{"xi": x, "fitness": float(k)} for k, x in enumerate(xs)], "best_xi": xs[-1], "best_fitness": 3.0,
            "mean_fitness": 1.5, "std_fitness": 1.29, "paper": {"claim": "c"}}
    crural = {"ablation": "crural", "preset": {"name": "cpu"}, "budget": {}, "search": search, "index": "i",
              "above_100": {"mean": 29.0, "std": 2.0, "designs": 40}, "below_100": {"mean": 27.5, "std": 1.5, "designs": 30},
              "welch_p": 0.01, "paper": {"above_100": [29.177, 2.02], "below_100": [27.898, 1.76], "welch_p": 0.027}}
    design = {"xi": [1.0] * 4, "fitness": 4.0, "jump_distance_m": 0.5}
    codesign = {"ablation": "codesign", "preset": {"name": "cpu"}, "budget": {},
                "tasks": {"long_jump": {"designs": {"best": {**design, "jump_distance_m": 0.6}, "default": design},
                                        "relative_gain": {"jump_distance_m": 0.2}}},
                "paper": {"best": {"jump_distance_m": 1.0, "jump_height_m": 0.55},
                          "extreme_parkour": {"jump_distance_m": 0.87, "jump_height_m": 0.47}}}
    for res in (grid, crural, codesign):
        write_result(tmp_path / "results" / f"ablate_{res['ablation']}.json", res, command=f"cli ablate {res['ablation']}", git=git)
    text = write_results_page(tmp_path / "results", tmp_path / "docs", repo=tmp_path).read_text()
    assert "| 1.40, 1.40, 1.00, 1.00 | 3.000 | 1.500 ± 1.290 |" in text
    assert "| > 100 | 40 | 29.000 ± 2.000 | 29.177 ± 2.02 |" in text and "Welch p = 0.010 (paper: 0.027)" in text
    assert "| long_jump | best | 1.00, 1.00, 1.00, 1.00 | 4.000 | 0.600 | – |" in text
    assert "| long_jump | best vs default | | | jump_distance_m +20 % | |" in text
    for name in ("grid", "crural", "codesign"):
        assert (tmp_path / "docs" / f"ablate_{name}.png").is_file()


def test_maml_comparison_gives_each_policy_the_same_env_steps_and_adapts_all_alike(tmp_path, monkeypatch):
    """Seed 002 Fig. 6 at the smoke preset: meta (maml), naive (spatial DR) and one specialist
    trained, each adapted at the held-out design; a rerun reads the adaptations back."""
    from eval.ablate.maml import maml, recipes

    preset = PRESETS["smoke"]
    plan = recipes(preset)
    assert set(plan) == {"meta", "naive", "specialist0"} and plan["meta"].algo == "maml"
    assert all(r.actor_design for r in plan.values()) and plan["specialist0"].dr == "none"
    res = maml(tmp_path / "maml", preset)
    trained = {name: read_metrics(tmp_path / "maml" / name)[-1]["env_steps"] for name in plan}
    assert len(set(trained.values())) == 1 and trained == res["budget"]["env_steps_per_policy"], trained
    (row,) = res["held_out"]
    for arm in ("meta", "naive", "specialist"):
        assert len(row[arm]["rewards"]) == preset.maml_adapt_steps + 1 and set(res["mean"][arm]) == {"after_0", "after_1"}
    np.testing.assert_allclose(plan["specialist0"].xi, row["xi"], atol=1e-4)
    files = sorted((tmp_path / "maml").glob("adapt-*.json"))
    assert len(files) == 6  # adapted and the step-size-0 control, per policy
    stamp = [f.stat().st_mtime_ns for f in files]
    meta_iters, ppo_iters = plan["meta"].iterations, plan["naive"].iterations
    assert res["budget"]["optimizer_steps_per_policy"] == {"meta": meta_iters * 5, "naive": ppo_iters * 20,
                                                           "specialist0": ppo_iters * 20}
    # the control is the warmed-up stretch of the same episodes: without the warm-up, its last steps
    import eval.ablate.maml as maml_module

    warm = maml_module.WARMUP_ROLLOUTS
    monkeypatch.setattr(maml_module, "WARMUP_ROLLOUTS", 0)
    cold = maml_module.adaptation(tmp_path / "maml" / "naive" / "checkpoint", plan["naive"], maml_module.held_out(preset)[0],
                                  dataclasses.replace(preset, maml_adapt_steps=preset.maml_adapt_steps + warm),
                                  tmp_path / "cold", inner_lr=0.0)
    np.testing.assert_allclose(cold[warm:], row["naive"]["control"], atol=2e-5)
    assert res["meta_vs_specialist_unadapted"] is not None and "control_mean" in res
    # naive and specialists are judged by the better of adapted and unadapted at the compared step
    at = res["compared_at_step"]
    for arm in ("naive", "specialist"):
        ref = res["references"][arm]
        better = max(res["mean"][arm][f"after_{at}"], res["control_mean"][arm][f"after_{at}"])
        assert ref["mean"] == pytest.approx(better, abs=1e-5)
        assert ref["per_design"] == [row[arm]["rewards" if ref["uses"] == "adapted" else "control"][at]]
    assert res["meta_minus_naive"] == [pytest.approx(row["meta"]["rewards"][at] - res["references"]["naive"]["mean"], abs=1e-5)]
    assert res["targets"]["meta_beats_naive"] == (res["mean"]["meta"][f"after_{at}"] > res["references"]["naive"]["mean"])
    from learning.meta import meta_config

    keep = meta_config(plan["meta"]).keep
    assert res["budget"]["meta_training_designs"] == -(-meta_iters // keep) * preset.maml_meta_designs
    assert res["meta_learning"]["second_order"] is True and res["meta_learning"]["keep"] == keep
    monkeypatch.setattr(maml_module, "WARMUP_ROLLOUTS", warm)
    assert maml(tmp_path / "maml", preset)["held_out"] == res["held_out"]
    assert [f.stat().st_mtime_ns for f in files] == stamp  # read back, not measured again
    json.dumps(res)


def test_results_page_has_the_maml_table(tmp_path):
    from eval.report import write_result
    from eval.results_page import write_results_page

    row = {"xi": [1.0] * 4, **{arm: {"rewards": [0.1, 0.2 + d, 0.3 + d], "after_0": 0.1, "after_1": 0.2 + d}
                                for arm, d in (("meta", 0.05), ("naive", 0.0), ("specialist", 0.1))}}
    res = {"ablation": "maml", "preset": {"name": "cpu"}, "budget": {"held_out_designs": 1}, "held_out": [row],
           "mean": {arm: {"after_0": row[arm]["after_0"], "after_1": row[arm]["after_1"]} for arm in ("meta", "naive", "specialist")},
           "compared_at_step": 1, "meta_beats_naive": True, "meta_vs_specialist": -0.1667, "setting": "anymal_like",
           "paper": {"claim": "c"}}
    write_result(tmp_path / "results" / "ablate_maml.json", res, command="cli ablate maml",
                 git={"git_commit": "abc1234def", "git_dirty": False})
    text = write_results_page(tmp_path / "results", tmp_path / "docs", repo=tmp_path).read_text()
    assert "| meta | 0.100 | 0.250 |" in text and "| specialist | 0.100 | 0.300 |" in text
    assert "beats the naive policy and is -16.670 % from the specialists" in text
    # a result with the references and targets states them
    res = {**res, "references": {arm: {"uses": "control", "mean": 0.2, "per_design": [0.2]} for arm in ("naive", "specialist")},
           "meta_minus_naive": [0.05], "meta_minus_specialist": [-0.05],
           "targets": {"meta_beats_naive": True, "meta_within_10pct_of_specialists": False, "designs": 1, "note": "n"},
           "budget": {"held_out_designs": 1, "meta_training_designs": 48, "meta_designs_per_iteration": 8,
                      "meta_design_set_kept_iterations": 21}}
    write_result(tmp_path / "results" / "ablate_maml.json", res, command="cli ablate maml",
                 git={"git_commit": "abc1234def", "git_dirty": False})
    text = write_results_page(tmp_path / "results", tmp_path / "docs", repo=tmp_path).read_text()
    assert "naive: control, specialists: control" in text and "meta minus naive: 0.050" in text
    assert "Targets: meta beats naive met, within 10 % of the specialists not met" in text
    assert "trained on 48 designs (8 at a time, each set kept 21 outer iterations)" in text
    assert (tmp_path / "docs" / "ablate_maml.png").is_file()


def test_an_arm_recorded_before_a_recipe_field_is_resumed(tmp_path):
    """train_arm reads a stored recipe's missing fields as their defaults (learning.recipes.with_defaults):
    a finished arm written before `reward` / `action_space` is reused; another value is refused."""
    from flax import serialization

    from eval.ablate.common import train_arm
    from learning.recipes import Recipe
    from learning.train import to_jsonable

    recipe = Recipe(layout="flat", nworld=8, iterations=5)
    (tmp_path / "checkpoint").mkdir()
    (tmp_path / "checkpoint" / "train_state.msgpack").write_bytes(serialization.msgpack_serialize({"iteration": 5}))
    old = {k: v for k, v in to_jsonable(recipe).items() if k not in ("reward", "action_space")}
    (tmp_path / "config.json").write_text(json.dumps({"recipe": old}))
    assert train_arm(recipe, tmp_path) == tmp_path / "checkpoint"  # finished: nothing to train
    (tmp_path / "config.json").write_text(json.dumps({"recipe": {**old, "action_space": "ftg"}}))
    with pytest.raises(ValueError, match="another recipe"):
        train_arm(recipe, tmp_path)


def _fake_arms(monkeypatch, study, rates: dict, figure: str, below: float = 1e9):
    """The study's training and sweeps replaced: arms are recorded (recipe, folder name, start),
    sweeps give each arm's rate (by its folder) at sizes under `below`, 0 above."""
    import eval.jump

    trained, swept = [], []

    def fake_train(recipe, folder, init=None):
        trained.append((recipe, folder.name, init))
        return folder / "checkpoint"

    def fake_sweep(ckpt, cfg, sizes=None):
        swept.append((ckpt, cfg, sizes))
        rate = rates[ckpt.split("/")[-2]]
        return {"table": [{"size_m": s, "success_rate": rate if s < below else 0.0} for s in sizes], figure: 0.5}

    monkeypatch.setattr(study, "train_arm", fake_train)
    monkeypatch.setattr(eval.jump, "sweep", fake_sweep)
    return trained, swept


def test_leap_study_trains_three_arms_from_one_start_and_sweeps_each_alike(monkeypatch, tmp_path):
    """Seed 001 Table 1: baseline (1.51 m), longer range (3.51 m), longer range + lower energy;
    the same start, budget and evaluation condition for all; the success rows in gap order."""
    from eval.ablate import leap as study

    trained, swept = _fake_arms(monkeypatch, study, {"baseline": 0.5, "range": 0.75, "range_energy": 1.0},
                                "jump_distance_m", below=0.55)
    preset = PRESETS["smoke"]
    result = study.leap(tmp_path, preset)
    assert [name for _, name, _ in trained] == ["baseline", "range", "range_energy"]
    recipes = [r for r, _, _ in trained]
    assert [r.perception_m for r in recipes] == [1.51, 3.51, 3.51]
    assert [r.energy for r in recipes] == [None, None, study.LOW_ENERGY] and study.LOW_ENERGY < 0
    assert [r.termination for r in recipes] == [None, None, study.FALL_PENALTY] and study.FALL_PENALTY < 0
    assert len({dataclasses.replace(r, perception_m=None, energy=None, termination=None) for r in recipes}) == 1
    assert recipes[0].task == "leap"
    # a longer reach is more rows at the start's 0.15 m spacing, not a coarser scan
    assert [c["scan_spacing_m"] for c in result["columns"].values()] == [0.15] * 3
    assert [(c["scan_rows"], c["scan_reach_m"]) for c in result["columns"].values()] == [(14, 1.5), (27, 3.45), (27, 3.45)]
    assert {str(i) for _, _, i in trained} == {preset.leap_init}
    assert len({(c.condition, c.xi, c.episodes, s) for _, c, s in swept}) == 1 and swept[0][1].condition.command_vx == 1.25
    assert result["gaps_m"] == [0.4, 0.5][: preset.table_size_count]
    assert result["columns"]["range"]["success_rate"] == [0.75, 0.75]
    assert result["paper"]["range_energy"] == [100.0, 93.33]


def test_results_page_has_the_leap_table(tmp_path):
    from eval.report import write_result
    from eval.results_page import write_results_page

    col = lambda r: {"recipe": {"perception_m": 1.51}, "success_rate": r, "jump_distance_m": 0.4,  # noqa: E731
                     "curve": [(0, 1.0), (100, 2.0)]}
    res = {"ablation": "leap", "preset": {"name": "cpu"}, "budget": {"env_steps_per_arm": 100, "episodes_per_gap": 16},
           "gaps_m": [0.4, 0.5], "condition": {"command_vx": 1.25},
           "columns": {"baseline": col([1.0, 0.25]), "range": col([1.0, 0.5])},
           "paper": {"baseline": [100.0, 50.0], "range": [100.0, 88.33]}}
    write_result(tmp_path / "results" / "ablate_leap.json", res, command="cli ablate leap",
                 git={"git_commit": "abc1234def", "git_dirty": False})
    text = write_results_page(tmp_path / "results", tmp_path / "docs", repo=tmp_path).read_text()
    assert "| 0.50 | 25.0% | 50.0% | 50.0% | 88.3% |" in text and "baseline 0.400 m" in text
    assert (tmp_path / "docs" / "ablate_leap.png").is_file()


def test_soft_study_gives_both_arms_the_same_budget_from_one_start(monkeypatch, tmp_path):
    """Soft then hard vs hard only: the soft stage's checkpoint starts the hard stage, the hard-only
    arm trains the two stages' iterations together from the same start, both swept alike in hard
    dynamics."""
    from eval.ablate import soft as study

    trained, swept = _fake_arms(monkeypatch, study, {"soft_then_hard": 0.75, "hard_only": 0.25}, "jump_height_m")
    preset = dataclasses.replace(PRESETS["smoke"], soft_iterations=(3, 2))
    result = study.soft(tmp_path, preset)
    assert [name for _, name, _ in trained] == ["soft_stage", "soft_then_hard", "hard_only"]
    (soft_r, _, start), (hard_r, _, from_soft), (only_r, _, start2) = trained
    assert soft_r.soft and not hard_r.soft and not only_r.soft and soft_r.task == hard_r.task == only_r.task == "climb"
    assert str(start) == str(start2) == preset.soft_init and from_soft == tmp_path / "soft_stage" / "checkpoint"
    assert soft_r.iterations + hard_r.iterations == only_r.iterations == 5
    assert dataclasses.replace(hard_r, iterations=0) == dataclasses.replace(only_r, iterations=0)
    assert len({(c.condition, c.xi, c.episodes, s) for _, c, s in swept}) == 1
    assert swept[0][1].condition.command_vx == 1.15  # the middle of climb's 0.8-1.5 m/s
    assert result["budget"]["env_steps_per_arm"] == 5 * preset.soft_nworld * only_r.unroll
    assert result["soft_sizes_m"] == [0.1, 0.6] and result["hard_sizes_m"] == [0.05, 0.5]
    assert result["columns"]["hard_only"]["success_rate"] == [0.25] * len(result["sizes_m"])


def test_soft_study_curves_are_sizes_at_the_mean_level(tmp_path):
    """A mean level of 4 of climb's 9 levels is the middle of the stage's box range."""
    from eval.ablate.soft import _level_curve
    from learning.recipes import Recipe

    (tmp_path / "metrics.jsonl").write_text('{"env_steps": 10, "env/level_mean": 4.0}\n{"env_steps": 20, "env/level_mean": 8.0}\n')
    assert _level_curve(tmp_path, Recipe(task="climb", soft=True), offset=5) == [(15, 0.35), (25, 0.6)]
    assert _level_curve(tmp_path, Recipe(task="climb")) == [(10, 0.275), (20, 0.5)]


def test_results_page_has_the_soft_table(tmp_path):
    from eval.report import write_result
    from eval.results_page import write_results_page

    col = lambda r, stages: {"success_rate": r, "jump_height_m": 0.3, "stages": stages}  # noqa: E731
    res = {"ablation": "soft", "skill": "climb", "init": "assets/policies/walk-pretrained", "preset": {"name": "cpu"},
           "sizes_m": [0.2, 0.3], "size_label": "box height (m)", "figure": "jump_height_m",
           "budget": {"env_steps_per_arm": 200, "soft_stage_env_steps": 100, "seeds_per_arm": 1, "episodes_per_size": 16},
           "soft_sizes_m": [0.1, 0.6], "hard_sizes_m": [0.05, 0.5], "claim": "soft helps",
           "columns": {"soft_then_hard": col([1.0, 0.5], [{"stage": "soft", "curve": [[0, 0.1], [100, 0.3]]},
                                                          {"stage": "hard", "curve": [[100, 0.1], [200, 0.2]]}]),
                       "hard_only": col([0.5, 0.0], [{"stage": "hard", "curve": [[0, 0.05], [200, 0.1]]}])}}
    write_result(tmp_path / "results" / "ablate_soft.json", res, command="cli ablate soft",
                 git={"git_commit": "abc1234def", "git_dirty": False})
    text = write_results_page(tmp_path / "results", tmp_path / "docs", repo=tmp_path).read_text()
    assert "| 0.30 | 50.0% | 0.0% |" in text and "soft_then_hard 0.300 m" in text and "100 of them in soft" in text
    assert "(hard dynamics): soft_then_hard 0.200 m, hard_only 0.100 m" in text
    assert (tmp_path / "docs" / "ablate_soft.png").is_file()


def test_the_skill_teachers_card_carries_the_soft_study(tmp_path):
    """Only the card of the study's skill (climb-teacher for a climb study) shows its table."""
    import json

    from eval.report import write_model_card, write_result

    res = {"ablation": "soft", "skill": "climb", "init": "walk", "sizes_m": [0.2], "size_label": "box height (m)",
           "figure": "jump_height_m", "budget": {"env_steps_per_arm": 2, "soft_stage_env_steps": 1, "episodes_per_size": 4},
           "soft_sizes_m": [0.1, 0.6], "hard_sizes_m": [0.05, 0.5], "claim": "c",
           "columns": {"soft_then_hard": {"success_rate": [0.75], "jump_height_m": 0.2, "stages": []},
                       "hard_only": {"success_rate": [0.0], "jump_height_m": 0.0, "stages": []}}}
    write_result(tmp_path / "results" / "ablate_soft.json", res, command="cli ablate soft",
                 git={"git_commit": "abc1234def", "git_dirty": False})
    training = {"command": "cli pretrain", "iterations": 1, "env_steps": 1, "wall_time_h": 0.1, "machine": "m",
                "final_episode_return": 1, "final_episode_length": 1, "final_level_mean": 1,
                "network": {"actor_obs": [], "actor_hidden": [], "critic_obs": [], "critic_hidden": [], "gru_size": 0}}
    cards = {}
    for name in ("climb-teacher", "leap-teacher"):
        d = tmp_path / "assets" / "policies" / name
        d.mkdir(parents=True)
        (d / "training.json").write_text(json.dumps(training))
        (d / "network.json").write_text(json.dumps({"meta": {"recipe": {}}}))
        cards[name] = write_model_card(d).read_text()
    assert "| 0.20 | 75.0% | 0.0% |" in cards["climb-teacher"] and "cli ablate soft" in cards["climb-teacher"]
    assert "ablate soft" not in cards["leap-teacher"]


def test_optimizer_comparison_gives_each_optimiser_the_same_searches_and_resumes(monkeypatch, tmp_path):
    """GA, BO and random each search the same task for the same designs per seed; the curves are
    the best fitness so far; a killed search evaluates only what it had not; the page has the table."""
    from design import record
    from design import run as design_run
    from eval.ablate.optimizers import OPTIMIZERS, optimizers
    from eval.results_page import write_results_page

    monkeypatch.setattr(design_run, "finetune_fitness", _fake_fitness)
    monkeypatch.setattr(design_run, "fresh_episodes", _fake_fresh)
    preset = dataclasses.replace(PRESETS["smoke"], search_budget=10)  # past the GA's first generation of 8
    res = optimizers(tmp_path, preset)
    assert tuple(res["optimizers"]) == OPTIMIZERS and res["task"] == preset.optimizer_task
    for opt, arm in res["optimizers"].items():
        assert [r["seed"] for r in arm["runs"]] == list(preset.optimizer_seeds)
        for r in arm["runs"]:
            entries = record.load(tmp_path / f"{opt}-seed{r['seed']}" / "record.jsonl")
            searched = [e["fitness"] for e in entries if e.get("role", "search") == "search"]
            assert len(searched) == 10 and r["best_so_far"] == pytest.approx(np.maximum.accumulate(searched), abs=1e-4)
            assert r["best_fitness"] == pytest.approx(max(searched), abs=1e-4) and r["default_fitness"] == 0.0
            # the best and the default design measured again on fresh episodes (here: half the closed form)
            assert r["best_confirmed"] == pytest.approx(r["best_fitness"] / 2, abs=1e-4) and r["default_confirmed"] == 0.0
        best = [r["best_fitness"] for r in arm["runs"]]
        assert arm["confirmed_mean"] == pytest.approx(np.mean(best) / 2, abs=1e-4)
        assert arm["mean"] == pytest.approx(np.mean(best), abs=1e-4) and arm["std"] == pytest.approx(np.std(best, ddof=1), abs=1e-4)
    assert res["optimizers"]["bo"]["welch_p_vs_bo"] is None and res["budget"]["seeds_per_optimizer"] == 2
    bo = [r["best_confirmed"] for r in res["optimizers"]["bo"]["runs"]]
    for opt in ("ga", "random"):  # paired by seed, on the fresh-episode figures
        mine = [r["best_confirmed"] for r in res["optimizers"][opt]["runs"]]
        assert res["optimizers"][opt]["confirmed_minus_bo"] == pytest.approx([a - b for a, b in zip(mine, bo)], abs=1e-4)
    # the GA's first generation shares the random search's draws (one seed); its second is bred
    ga, rand = (record.load(tmp_path / f"{o}-seed0" / "record.jsonl") for o in ("ga", "random"))
    xi = {o: [e["xi"] for e in entries if e.get("role", "search") == "search"] for o, entries in (("ga", ga), ("random", rand))}
    assert xi["ga"][0] == xi["random"][0] and xi["ga"][8:] != xi["random"][8:]
    # one search killed in its second generation: the rerun evaluates its last one only
    path = tmp_path / "ga-seed1" / "record.jsonl"
    path.write_text("\n".join(path.read_text().splitlines()[:10]) + "\n")  # the default and 9 designs
    calls = []
    monkeypatch.setattr(design_run, "finetune_fitness", lambda c, xi, d: calls.append(xi) or _fake_fitness(c, xi, d))
    again = optimizers(tmp_path, preset)
    assert len(calls) == 1 and again["optimizers"] == res["optimizers"]
    json.dumps(res)
    results = tmp_path / "results"
    results.mkdir()
    (results / "ablate_optimizers.json").write_text(json.dumps(
        {"command": "cli ablate optimizers --preset smoke", "git_commit": "abc1234", "git_dirty": False, "machine": "m",
         "result": res}))
    text = write_results_page(results, tmp_path / "docs").read_text()
    assert "| ga |" in text and "Welch p vs bo" in text and (tmp_path / "docs" / "ablate_optimizers.png").is_file()
    assert "each seed's best minus bo's of the same seed" in text


def test_welch_p_is_none_without_a_test():
    from eval.ablate.common import welch_p

    assert welch_p([1.0], [1.0, 2.0]) is None and welch_p([1.0, 1.0], [1.0, 1.0]) is None  # too few / no spread
    assert 0.0 < welch_p([1.0, 2.0, 3.0], [4.0, 5.0, 6.5]) < 0.05
