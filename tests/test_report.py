"""README result blocks and model cards are generated from result files, never typed."""

import json

from eval.report import _init_of, update_readme, write_model_card, write_result


def test_readme_block_is_rewritten_from_its_result_file(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- result:demo -->\nold figure 1.0\n<!-- /result:demo -->\noutro\n"
                      "<!-- result:absent -->\nkept\n<!-- /result:absent -->\n")
    table = [{"size_m": 0.3, "success_rate": 1.0}, {"size_m": 0.6, "success_rate": 0.25}]
    write_result(tmp_path / "results" / "demo.json", {"best_fitness": 9.957, "best_xi": [1.0, 0.5], "table": table},
                 command="cli demo")
    assert update_readme(readme, tmp_path / "results") == ["demo"]
    text = readme.read_text()
    assert "| size_m | success_rate |\n|---|---|\n| 0.300 | 1.000 |\n| 0.600 | 0.250 |" in text
    assert "old figure" not in text and "| best_fitness | 9.957 |" in text and "| best_xi | 1, 0.5 |" in text
    assert "From `cli demo` on " in text
    assert text.startswith("intro\n") and "outro\n" in text and "kept" in text  # a block without a file stays


def _policy(path, env_steps, hours, init=None):
    path.mkdir(parents=True)
    training = {"command": "cli pretrain", "git_commit": "abc", "iterations": 10, "env_steps": env_steps,
                "wall_time_h": hours, "machine": "test", "final_episode_return": 1.0, "final_episode_length": 2.0,
                "final_level_mean": 0.5, "network": {"actor_obs": ["proprio"], "actor_hidden": [8], "critic_obs": ["proprio"],
                                                     "critic_hidden": [8], "gru_size": 0},
                "init": init, "rewards": {}}
    (path / "training.json").write_text(json.dumps(training))
    return path


def test_the_starting_policy_counts_its_own_chain(tmp_path):
    walk = _policy(tmp_path / "walk", 100, 1.0)
    jump = _policy(tmp_path / "jump", 40, 0.5, init=_init_of(["cli", "pretrain", "--init", str(walk)]))
    assert _init_of(["cli", "pretrain", "--init", str(jump)]) == {"policy": str(jump), "env_steps": 140, "wall_time_h": 1.5}
    assert _init_of(["cli", "pretrain"]) is None


def test_a_run_checkpoint_as_starting_policy_counts_up_to_its_iteration(tmp_path):
    """`--init runs/X/checkpoint`: the chain is read from the run's config and metrics, up to
    the checkpoint's iteration (later metrics lines were not in it)."""
    from flax import serialization

    walk = _policy(tmp_path / "walk", 100, 1.0)
    run = tmp_path / "runs" / "jump"
    (run / "checkpoint").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"command": [".venv/bin/cli", "pretrain", "--init", str(walk)]}))
    rows = [{"iteration": i, "env_steps": 10 * i, "train/iteration_s": 360.0} for i in (1, 2, 3)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (run / "checkpoint" / "network.json").write_text(json.dumps({"network": {}, "meta": {}}))
    state = {"iteration": 2, "learning_rate": 1e-3}
    (run / "checkpoint" / "train_state.msgpack").write_bytes(serialization.msgpack_serialize(state))
    init = _init_of(["cli", "pretrain", "--init", str(run / "checkpoint")])
    assert init == {"policy": str(run / "checkpoint"), "command": f"cli pretrain --init {walk}",
                    "env_steps": 120, "wall_time_h": 1.2}


def test_model_card_lists_the_sweep_and_the_paper_figure(tmp_path):
    policy = _policy(tmp_path / "climb", 40, 0.5)
    table = [{"size_m": 0.2, "success_rate": 0.75, "episodes": 8, "mean_return": 3.0},
             {"size_m": 0.3, "success_rate": 0.25, "episodes": 8, "mean_return": 1.0}]
    write_result(policy / "eval" / "high.json", {"task": "high_jump", "xi": [1.0] * 4, "jump_height_m": 0.2, "table": table},
                 command="cli eval --table")
    card = write_model_card(policy).read_text()
    assert "| 0.20 | 75.0% | 8 | 3.00 |" in card and "| 0.30 | 25.0% | 8 | 1.00 |" in card
    assert "**0.20 m** (seed 000 Table 3: 0.55 m co-designed, 0.47 m default structure)" in card
    assert "may be higher" not in card  # 0.3 m was failed, so 0.2 m is the figure
