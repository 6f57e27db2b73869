"""README result blocks and model cards are generated from result files, never typed."""

import json
import subprocess
from pathlib import Path

from eval.report import ALWAYS, init_chain, command_code, render, stale_note, update_readme, write_model_card, write_result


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
    assert "From `cli demo` at git " in text
    assert text.startswith("intro\n") and "outro\n" in text and "kept" in text  # a block without a file stays


def test_a_result_records_the_simulator_and_learning_versions(tmp_path):
    """pyproject.toml pins ranges: a result says which mujoco / mujoco-warp / jax measured it, and
    its rendered line shows them; a record written before it did renders as it did."""
    from importlib import metadata

    record = json.loads(write_result(tmp_path / "r.json", {"x": 1.0}, command="cli demo").read_text())
    assert record["packages"]["mujoco"] == metadata.version("mujoco")
    assert record["packages"]["mujoco-warp"] == metadata.version("mujoco-warp")
    assert record["packages"]["jax"] == metadata.version("jax")
    assert f"MuJoCo {metadata.version('mujoco')}, MuJoCo-Warp {metadata.version('mujoco-warp')}" in render(record)
    old = {k: v for k, v in record.items() if k != "packages"}
    assert render(old).endswith(f"on {record['machine']}.")


def _policy(path, env_steps, hours, init=None, solver="cg4"):
    path.mkdir(parents=True)
    (path / "network.json").write_text(json.dumps({"network": {}, "meta": {"recipe": {"solver": solver}}}))
    training = {"command": "cli pretrain", "git_commit": "abc", "iterations": 10, "env_steps": env_steps,
                "wall_time_h": hours, "machine": "test", "final_episode_return": 1.0, "final_episode_length": 2.0,
                "final_level_mean": 0.5, "network": {"actor_obs": ["proprio"], "actor_hidden": [8], "critic_obs": ["proprio"],
                                                     "critic_hidden": [8], "gru_size": 0},
                "init": init, "rewards": {}}
    (path / "training.json").write_text(json.dumps(training))
    return path


def test_the_starting_policy_counts_its_own_chain(tmp_path):
    walk = _policy(tmp_path / "walk", 100, 1.0)
    jump = _policy(tmp_path / "jump", 40, 0.5, init=init_chain(["cli", "pretrain", "--init", str(walk)]))
    assert init_chain(["cli", "pretrain", "--init", str(jump)]) == {"policy": str(jump), "command": "cli pretrain",
                                                                 "env_steps": 140, "wall_time_h": 1.5}
    assert init_chain(["cli", "pretrain"]) is None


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
    init = init_chain(["cli", "pretrain", "--init", str(run / "checkpoint")])
    assert init == {"policy": str(run / "checkpoint"), "command": f"cli pretrain --init {walk}",
                    "env_steps": 120, "wall_time_h": 1.2}


def test_a_ship_reads_the_chain_recorded_when_the_run_started(tmp_path):
    """A run records its starting policy's chain at its start (cli pretrain's config "init"):
    the policy re-shipped under the same name by then, the run's card still names what it started
    from; a run from before the record reads its --init as it is now."""
    from flax import serialization

    from eval.report import run_training

    old = _policy(tmp_path / "climb", 100, 1.0)
    run = tmp_path / "runs" / "climb-more"
    (run / "checkpoint").mkdir(parents=True)
    config = {"command": [".venv/bin/cli", "pretrain", "--init", str(old)], "init": init_chain(["--init", str(old)])}
    (run / "config.json").write_text(json.dumps(config))
    (run / "metrics.jsonl").write_text(json.dumps({"iteration": 1, "env_steps": 10, "train/iteration_s": 36.0}) + "\n")
    (run / "checkpoint" / "network.json").write_text(json.dumps({"network": {}, "meta": {}}))
    (run / "checkpoint" / "train_state.msgpack").write_bytes(
        serialization.msgpack_serialize({"iteration": 1, "learning_rate": 1e-3}))
    training = json.loads((old / "training.json").read_text())
    (old / "training.json").write_text(json.dumps({**training, "env_steps": 999, "command": "cli pretrain --re-shipped"}))
    assert run_training(run / "checkpoint")["init"] == {"policy": str(old), "command": "cli pretrain", "env_steps": 100,
                                                        "wall_time_h": 1.0}
    del config["init"]
    (run / "config.json").write_text(json.dumps(config))
    assert run_training(run / "checkpoint")["init"]["env_steps"] == 999


def test_model_card_lists_the_sweep_and_the_paper_figure(tmp_path):
    policy = _policy(tmp_path / "climb", 40, 0.5)
    table = [{"size_m": 0.2, "success_rate": 0.75, "episodes": 8, "mean_return": 3.0},
             {"size_m": 0.3, "success_rate": 0.25, "episodes": 8, "mean_return": 1.0}]
    write_result(policy / "eval" / "high.json", {"task": "high_jump", "xi": [1.0] * 4, "jump_height_m": 0.2, "table": table},
                 command="cli eval --table")
    card = write_model_card(policy).read_text()
    assert "| 0.20 | 75.0% | 8 | 3.00 |" in card and "| 0.30 | 25.0% | 8 | 1.00 |" in card
    assert "**0.20 m** (seed 000 Table 3: 0.55 m co-designed, 0.47 m default structure)" in card
    assert "may be better" not in card  # 0.3 m was failed, so 0.2 m is the figure


def test_model_card_reads_a_crawl_sweep_as_smaller_is_harder(tmp_path):
    """A record names its figure (eval.jump.SWEEPS): a bar clearance table's is the smallest
    clearance passed, with no seed 000 figure beside it."""
    from eval.jump import SWEEPS

    policy = _policy(tmp_path / "crawl", 40, 0.5)
    table = [{"size_m": 0.3, "success_rate": 0.9, "episodes": 8, "mean_return": 3.0},
             {"size_m": 0.22, "success_rate": 0.6, "episodes": 8, "mean_return": 2.0}]
    crawl = SWEEPS["crawl"]
    assert crawl.hardest(crawl.sizes, [0.3, 0.22]) == 0.22
    write_result(policy / "eval" / "crawl.json", {"task": "crawl", "xi": [1.0] * 4, crawl.figure: 0.22, "figure": crawl.figure,
                                                  "size_label": crawl.label, "table": table}, command="cli eval --table")
    card = write_model_card(policy).read_text()
    assert "| bar clearance (m) | success |" in card and "(smallest size with success >= 50%): **0.22 m**;" in card
    assert "seed 000" not in card and "may be better" in card  # 0.22 m, the hardest of the sweep, passed


def test_a_students_card_sets_each_sweep_beside_its_teachers_under_the_same_conditions(tmp_path):
    """Issue 14's bar, on the card: per size, teacher minus student success in points, and
    whether the student is within 10 points everywhere; a teacher table under other conditions
    (another command) is not compared."""
    teacher = _policy(tmp_path / "leap-teacher", 40, 0.5)
    student = _policy(tmp_path / "student", 10, 0.2)
    training = json.loads((student / "training.json").read_text())
    (student / "training.json").write_text(json.dumps({**training, "distilled_from": [str(teacher)]}))

    def sweep(path, rates, command=1.25):
        table = [{"size_m": w, "success_rate": r, "episodes": 8, "mean_return": 1.0} for w, r in zip((0.4, 0.6), rates)]
        write_result(path, {"task": "leap", "xi": [1.0] * 4, "jump_distance_m": 0.4, "figure": "jump_distance_m",
                            "size_label": "gap width (m)", "table": table, "condition": {"command_vx": command}},
                     command="cli eval --table")

    sweep(teacher / "eval" / "leap.json", (1.0, 0.75))
    sweep(student / "eval" / "leap.json", (0.875, 0.375))
    card = write_model_card(student, repo=tmp_path).read_text()
    assert "### Student vs teacher: leap at xi = (1, 1, 1, 1)" in card
    assert "| 0.40 | 100.0% | 87.5% | +12.5 |" in card and "| 0.60 | 75.0% | 37.5% | +37.5 |" in card
    assert "Largest gap +37.5 points: within 10 at every size unmet, never worse than 20 unmet." in card
    sweep(student / "eval" / "leap.json", (0.875, 0.75))
    assert "+12.5 points: within 10 at every size unmet, never worse than 20 met." in write_model_card(student, repo=tmp_path).read_text()
    sweep(student / "eval" / "leap.json", (1.0, 0.875))
    card = write_model_card(student, repo=tmp_path).read_text()
    assert "within 10 at every size met, never worse than 20 met." in card and "Not the same physics" not in card
    sweep(student / "eval" / "leap.json", (1.0, 0.75), command=0.8)
    assert "No teacher table of the same task" in write_model_card(student, repo=tmp_path).read_text()
    # another solver is the one condition compared across, and said
    record = json.loads((teacher / "eval" / "leap.json").read_text())
    record["result"]["condition"]["solver"] = "elliptic"
    (teacher / "eval" / "leap.json").write_text(json.dumps(record))
    sweep(student / "eval" / "leap.json", (1.0, 0.875))
    assert "Not the same physics: the teacher under solver `elliptic`, the student under `cg4`." in \
        write_model_card(student, repo=tmp_path).read_text()
    # a teacher re-shipped since the distillation started is not compared
    (teacher / "training.json").write_text(json.dumps({**json.loads((teacher / "training.json").read_text()),
                                                       "command": "cli pretrain --again"}))
    (student / "training.json").write_text(json.dumps({**training, "distilled_from": [str(teacher)],
                                                       "teacher_chains": [{"command": "cli pretrain"}]}))
    card = write_model_card(student, repo=tmp_path).read_text()
    assert "No teacher evaluations to compare with: `" in card and "now holds another policy" in card
    # a policy's own tables are not its teacher's (a student re-shipped under its teacher's name),
    # and a card of a policy that was not distilled has no such section
    (student / "training.json").write_text(json.dumps({**training, "distilled_from": [str(student)]}))
    assert "| teacher success |" not in write_model_card(student, repo=tmp_path).read_text()
    assert "Student vs teacher" not in write_model_card(teacher, repo=tmp_path).read_text()


def _git(repo, *args) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo,
                          capture_output=True, text=True, check=True).stdout.strip()


def _commit(repo, path, text) -> str:
    (repo / path).parent.mkdir(parents=True, exist_ok=True)
    (repo / path).write_text(text)
    _git(repo, "add", path)
    _git(repo, "commit", "-q", "-m", f"change {path}")
    return _git(repo, "rev-parse", "HEAD")


def _repo(tmp_path, monkeypatch):
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))  # never fall back on an enclosing repo
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    return repo


def test_write_result_records_the_commit_and_whether_the_tree_was_dirty(tmp_path, monkeypatch):
    repo = _repo(tmp_path, monkeypatch)
    head = _commit(repo, "physics/sim.py", "a = 1\n")
    (repo / "notes.txt").write_text("untracked: changes no figure\n")
    clean = json.loads(write_result(tmp_path / "clean.json", {"x": 1.0}, "cli demo", repo=repo).read_text())
    assert (clean["git_commit"], clean["git_dirty"]) == (head, False)
    _commit(repo, "assets/policies/walk/eval/xi_1.json", "{}\n")
    head = _commit(repo, "README.md", "# r\n")
    (repo / "assets/policies/walk/eval/xi_1.json").write_text('{"x": 2}\n')  # an earlier result of the series
    (repo / "README.md").write_text("# r2\n")
    assert json.loads(write_result(tmp_path / "c2.json", {"x": 1.0}, "cli demo", repo=repo).read_text())["git_dirty"] is False
    (repo / "physics" / "sim.py").write_text("a = 2\n")
    dirty = json.loads(write_result(tmp_path / "dirty.json", {"x": 1.0}, "cli demo", repo=repo).read_text())
    assert (dirty["git_commit"], dirty["git_dirty"]) == (head, True)
    assert f"From `cli demo` at git {head[:7]} (dirty tree) on " in render(dirty)
    (tmp_path / "bare").mkdir()
    none = json.loads(write_result(tmp_path / "none.json", {"x": 1.0}, "cli demo", repo=tmp_path / "bare").read_text())
    assert (none["git_commit"], none["git_dirty"]) == ("unknown", None)


def test_a_block_measured_before_the_last_physics_change_is_marked_stale(tmp_path, monkeypatch):
    repo = _repo(tmp_path, monkeypatch)
    first = _commit(repo, "physics/sim.py", "a = 1\n")
    write_result(tmp_path / "results" / "old.json", {"x": 1.0}, "cli old", repo=repo)
    second = _commit(repo, "physics/sim.py", "a = 2\n")
    write_result(tmp_path / "results" / "new.json", {"x": 2.0}, "cli new", repo=repo)
    _commit(repo, "docs/notes.md", "b = 1\n")  # not code a figure depends on: the new block stays current
    unrecorded = {"command": "cli u", "machine": "m", "result": {"x": 3.0}}  # a result file older than the fields
    (tmp_path / "results" / "unrecorded.json").write_text(json.dumps(unrecorded))
    readme = tmp_path / "README.md"
    readme.write_text("".join(f"<!-- result:{n} -->\n<!-- /result:{n} -->\n" for n in ("old", "new", "unrecorded")))
    update_readme(readme, tmp_path / "results", repo=repo)
    text = readme.read_text()
    block = {n: text.split(f"<!-- result:{n} -->")[1].split(f"<!-- /result:{n} -->")[0]
             for n in ("old", "new", "unrecorded")}
    assert (f"**Stale:** measured at {first[:7]}, before the last change of the code it runs (physics/sim.py at "
            f"{second[:7]}); re-run the command.") in block["old"]
    assert "Stale" not in block["new"] and f"at git {second[:7]} (clean tree)" in block["new"]
    assert "**Stale:** no commit recorded" in block["unrecorded"]
    assert "at git unknown (dirty: unknown)" in block["unrecorded"]
    (repo / "physics" / "sim.py").write_text("a = 3\n")  # measured with uncommitted edits: its commit says nothing
    dirty = json.loads(write_result(tmp_path / "dirty.json", {"x": 1.0}, "cli d", repo=repo).read_text())
    assert "uncommitted changes" in stale_note(dirty, repo=repo)


def test_model_card_shows_the_git_state_of_training_and_of_each_evaluation(tmp_path):
    policy = _policy(tmp_path / "walk", 40, 0.5, solver="elliptic")  # training.json older than git_dirty
    record = {"command": "cli eval", "git_commit": "f" * 40, "git_dirty": True, "machine": "m",
              "result": {"task": "walk", "xi": [1.0] * 4, "episodes": 8, "survival_rate": 1.0,
                         "forward_velocity_mps": 1.0, "command_velocity_mps": 1.0}}
    (policy / "eval").mkdir()
    (policy / "eval" / "walk.json").write_text(json.dumps(record))
    card = write_model_card(policy).read_text()
    assert "- command: `cli pretrain` at git abc (dirty: unknown)" in card
    assert "| git fffffff (dirty tree) |" in card
    training = json.loads((policy / "training.json").read_text())
    training["resumes"] = [{"command": "cli pretrain --resume runs/w --iterations 20", "git_commit": "d" * 40,
                            "git_dirty": False, "from_iteration": 10},
                           {"command": "cli pretrain --resume runs/w --iterations 30", "git_commit": "e" * 40,
                            "git_dirty": False, "from_iteration": 20,
                            "train_changes": {"ppo.entropy_coef": [0.01, 0.0], "ppo.min_std": [None, 0.2]}},
                           {"command": "cli pretrain --resume runs/w --iterations 40", "git_commit": "a" * 40,
                            "git_dirty": False, "from_iteration": 30, "changes": {"env.obstacles.gap": [[0.2, 0.8], [0.2, 1.0]]}}]
    (policy / "training.json").write_text(json.dumps(training))
    card = write_model_card(policy).read_text()
    assert "- resumed from iteration 10: `cli pretrain --resume runs/w --iterations 20` at git ddddddd (clean tree)\n" in card
    assert ("- resumed from iteration 20: `cli pretrain --resume runs/w --iterations 30` at git eeeeeee (clean tree); "
            "trained on with train.ppo.entropy_coef 0.01 -> 0.0, train.ppo.min_std None -> 0.2") in card
    assert "at git aaaaaaa (clean tree); trained on with env.obstacles.gap [0.2, 0.8] -> [0.2, 1.0]" in card
    # the physics it learnt in, from its recipe (physics.mjcf.SOLVERS)
    assert "- training simulator: MuJoCo-Warp, solver `elliptic` (CG, 4 iterations, elliptic cones, euler, 5 ms)" in card


REPO_ROOT = Path(__file__).resolve().parents[1]

CLI = """
import json

def bench(target):
    from eval.bench import run
    from eval.report import write_result
    run()

def search(out):
    from design.search import go
    _helper()

def _helper():
    from eval.tables import table

COMMANDS = {"bench": bench, "search": search}
"""


def test_a_result_is_stale_only_when_code_its_command_runs_changed(tmp_path, monkeypatch):
    """command_code follows the subcommand's imports (function bodies, the cli helpers it calls,
    modules importing modules, a script named by file) and the policy it reads; a change
    elsewhere leaves the result current, a change inside makes it stale."""
    repo = _repo(tmp_path, monkeypatch)
    _commit(repo, "cli/main.py", CLI)
    _commit(repo, "eval/bench.py", "from physics import sim\nSCRIPT = \"peer.py\"\n")
    _commit(repo, "eval/peer.py", "")
    _commit(repo, "eval/report.py", "def page():\n    from design import search\n")  # recording: not followed
    _commit(repo, "eval/tables.py", "")
    _commit(repo, "physics/__init__.py", "")
    _commit(repo, "physics/sim.py", "from .robot import x\n")
    _commit(repo, "physics/robot.py", "")
    _commit(repo, "design/search.py", "")
    _commit(repo, "assets/policies/p/policy.msgpack", "w")
    _commit(repo, "assets/policies/p/MODEL_CARD.md", "card")
    bench = command_code("cli bench sim --checkpoint assets/policies/p --out results/b.json --result results/c.json", repo)
    assert set(bench) == {"cli/main.py", "eval/bench.py", "eval/peer.py", "physics/__init__.py", "physics/sim.py",
                          "physics/robot.py", "assets/policies/p/policy.msgpack", *ALWAYS}
    assert set(command_code("cli search --out d", repo)) >= {"design/search.py", "eval/tables.py"}
    assert command_code("cli unknown", repo) is None and command_code("python x.py", repo) is None
    result = json.loads(write_result(tmp_path / "b.json", {"x": 1.0}, "cli bench sim --checkpoint assets/policies/p",
                                     repo=repo).read_text())
    for path in ("design/search.py", "eval/report.py", "eval/tables.py", "assets/policies/p/MODEL_CARD.md"):
        _commit(repo, path, "changed\n")
        assert stale_note(result, repo) is None, path
    _commit(repo, "physics/robot.py", "changed\n")
    assert "physics/robot.py at" in stale_note(result, repo)
    # a side branch that changed the code, merged after a later measurement, still stales it
    current = json.loads(write_result(tmp_path / "c.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    _git(repo, "checkout", "-q", "-b", "side", result["git_commit"])
    _commit(repo, "physics/sim.py", "side\n")
    _git(repo, "checkout", "-q", "-")
    _commit(repo, "design/search.py", "newer, outside the closure\n")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "merge", "-q", "--no-edit", "side")
    assert "physics/sim.py at" in stale_note(current, repo)
    # a command that cannot be split, and an input outside the repository
    assert command_code("cli bench it's", repo) is None
    assert "/tmp" not in " ".join(command_code(f"cli bench sim --checkpoint {tmp_path}", repo))
    assert command_code("cli bench sim", REPO_ROOT) is not None
    real = set(command_code("cli bench sim --json", REPO_ROOT))
    assert {"eval/bench.py", "physics/sim.py", "learning/train.py", "cli/main.py"} <= real
    assert not real & {"design/search.py", "eval/report.py", "eval/jump.py"}
    assert "eval/peer_brax.py" in command_code("cli bench peer", REPO_ROOT)
    assert "design/search.py" in command_code("cli search --task long_jump", REPO_ROOT)
    # a policy a module names by path (a default start) counts; shipping another one does not
    _commit(repo, "eval/bench.py", "from physics import sim\nSCRIPT = \"peer.py\"\nSTART = \"assets/policies/p\"\n")
    _commit(repo, "assets/policies/q/policy.msgpack", "w")
    plain = json.loads(write_result(tmp_path / "d.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    assert "assets/policies/p/policy.msgpack" in command_code("cli bench sim", repo)
    _commit(repo, "assets/policies/q/policy.msgpack", "another policy shipped")
    assert stale_note(plain, repo) is None
    _commit(repo, "assets/policies/p/policy.msgpack", "retrained")
    assert "assets/policies/p/policy.msgpack at" in stale_note(plain, repo)


def test_cli_report_rewrites_the_readme_and_every_model_card(tmp_path, capsys):
    from cli.main import report

    policy = _policy(tmp_path / "policies" / "walk", 40, 0.5)
    (tmp_path / "README.md").write_text("<!-- result:none -->\n<!-- /result:none -->\n")
    (tmp_path / "results").mkdir()
    report(tmp_path / "README.md", tmp_path / "results", tmp_path / "policies")
    assert (policy / "MODEL_CARD.md").read_text().startswith("# walk")
    assert json.loads(capsys.readouterr().out)["model_cards"] == [str(policy / "MODEL_CARD.md")]


def test_cli_main_counts_only_by_the_part_a_subcommand_runs(tmp_path, monkeypatch):
    """An edit to another subcommand's function, or to a docstring or the layout, leaves a result
    current; an edit to the subcommand's own function or a helper it calls, or to the module's
    top level, stales it."""
    repo = _repo(tmp_path, monkeypatch)
    _commit(repo, "cli/main.py", CLI)
    _commit(repo, "eval/bench.py", "")
    _commit(repo, "design/search.py", "")
    _commit(repo, "eval/tables.py", "")
    result = json.loads(write_result(tmp_path / "b.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    edits = [CLI.replace("_helper()\n", "_helper()\n    x = 1\n", 1),  # search's body
             CLI.replace("def bench(target):\n", 'def bench(target):\n    """Help text."""\n\n\n'),  # docstring, layout
             CLI.replace("def _helper():", "def _helper():\n    y = 2")]  # a helper bench does not call
    for text in edits:
        _commit(repo, "cli/main.py", text)
        assert stale_note(result, repo) is None, text
    _commit(repo, "cli/main.py", edits[-1].replace("    run()", "    run(1)"))
    assert "cli/main.py at" in stale_note(result, repo)
    # main(), which the module level calls, runs under every subcommand; a helper named as a callback counts
    base = edits[-1].replace("    run()", "    run(1)") + "\ndef main():\n    pass\n\nif __name__ == '__main__':\n    main()\n"
    _commit(repo, "cli/main.py", base)
    result = json.loads(write_result(tmp_path / "m.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    _commit(repo, "cli/main.py", base.replace("def main():\n    pass", "def main():\n    print(1)"))
    assert "cli/main.py at" in stale_note(result, repo)
    base = base.replace("    run(1)", "    run(cb=_helper)")
    _commit(repo, "cli/main.py", base)
    result = json.loads(write_result(tmp_path / "n.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    _commit(repo, "cli/main.py", base.replace("def _helper():\n    y = 2", "def _helper():\n    y = 3"))
    assert "cli/main.py at" in stale_note(result, repo)
    result = json.loads(write_result(tmp_path / "c.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    _commit(repo, "cli/main.py", "import os\n" + edits[-1])  # module level: every subcommand
    assert "cli/main.py at" in stale_note(result, repo)


def test_a_pin_edit_stales_a_result_only_where_its_versions_fall_outside(tmp_path, monkeypatch):
    """pyproject.toml counts by what a clean install would run: a new dependency, or a narrower
    range that still holds the recorded version, leaves a result current; a range that excludes
    it, a removed pin, new extras, a changed range of a package the record does not name, or any
    edit outside the dependencies (the Python range, the entry point) stales it."""
    repo = _repo(tmp_path, monkeypatch)
    _commit(repo, "cli/main.py", CLI)
    _commit(repo, "eval/bench.py", "")

    def pyproject(*deps, python=">=3.11", script="cli.main:main"):
        return (f"[project]\nname = 'x'\nrequires-python = '{python}'\ndependencies = [\n"
                + "".join(f"  {d!r},\n" for d in deps) + f"]\n[project.scripts]\ncli = '{script}'\n")

    base = ("mujoco-warp>=3", "numpy", "rich>=13")
    _commit(repo, "pyproject.toml", pyproject(*base))
    result = json.loads(write_result(tmp_path / "b.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    ran = result["packages"]["mujoco-warp"]
    major, minor = (int(p) for p in ran.split(".")[:2])
    current = [(*base, "packaging>=23"),  # a dependency: no version of what ran changes
               (f"mujoco_warp>={ran},<{major}.{minor + 1}", "numpy", "rich>=13", "packaging>=23")]  # narrower, holds it
    for deps in current:
        _commit(repo, "pyproject.toml", pyproject(*deps) + "# a comment\n")
        assert stale_note(result, repo) is None, deps
    stale = [pyproject(f"mujoco-warp>={major}.{minor + 1}", "numpy", "rich>=13", "packaging>=23"),  # excludes it
             pyproject("mujoco-warp>=3", "rich>=13", "packaging>=23"),  # numpy's pin went
             pyproject("mujoco-warp[viewer]>=3", "numpy", "rich>=13", "packaging>=23"),  # extras pull in more
             pyproject("mujoco-warp>=3", "numpy", "rich>=14", "packaging>=23"),  # a package the record does not name
             pyproject("mujoco-warp>=3", "numpy", "rich>=13", "packaging>=23", python=">=3.12"),
             pyproject("mujoco-warp>=3", "numpy", "rich>=13", "packaging>=23", script="cli.other:main")]
    for text in stale:
        fresh = json.loads(write_result(tmp_path / "f.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
        _commit(repo, "pyproject.toml", text)
        assert "pyproject.toml at" in stale_note(fresh, repo), text
        _commit(repo, "pyproject.toml", pyproject(*base, "packaging>=23"))  # back: the edit still counts
        assert "pyproject.toml at" in stale_note(fresh, repo), text
    fresh = json.loads(write_result(tmp_path / "f.json", {"x": 1.0}, "cli bench sim", repo=repo).read_text())
    older = {**fresh, "packages": {}}  # a record that does not say what it ran with
    _commit(repo, "pyproject.toml", pyproject("mujoco-warp>=3,<99", "numpy", "rich>=13", "packaging>=23"))
    assert "pyproject.toml at" in stale_note(older, repo) and stale_note(fresh, repo) is None


ABLATE_CLI = """
def ablate(name):
    from eval.ablate import ablations
    ablations()[name]()

COMMANDS = {"ablate": ablate}
"""

ABLATIONS = """
from eval.ablate.common import PRESETS


def ablations():
    from eval.ablate.first import one
    from eval.ablate.second import two, three

    return {"one": one, "two": two, "three": three}
"""


def test_an_ablation_counts_only_its_own_module_of_the_dispatch(tmp_path, monkeypatch):
    """`cli ablate NAME` runs eval.ablate.ablations()[NAME]: an edit to another ablation's module
    leaves the result current; its own module, the shared one or the dispatching file stale it."""
    repo = _repo(tmp_path, monkeypatch)
    _commit(repo, "cli/main.py", ABLATE_CLI)
    _commit(repo, "eval/ablate/__init__.py", ABLATIONS)
    for name in ("common", "first", "second"):
        _commit(repo, f"eval/ablate/{name}.py", "")
    assert {"eval/ablate/first.py", "eval/ablate/common.py"} <= set(command_code("cli ablate one", repo))
    assert "eval/ablate/second.py" not in command_code("cli ablate one", repo)
    assert "eval/ablate/second.py" in command_code("cli ablate three", repo)
    assert "eval/ablate/second.py" in command_code("cli ablate unknown", repo)  # not in the dict: all of them
    wrapped = ABLATIONS.replace('return {"one": one,', 'import functools\n    one_ = functools.partial(one)\n    return {"one": one_,')
    _commit(repo, "eval/ablate/__init__.py", wrapped)  # bound by no import: every module counts
    assert {"eval/ablate/first.py", "eval/ablate/second.py"} <= set(command_code("cli ablate one", repo))
    _commit(repo, "eval/ablate/__init__.py", ABLATIONS)
    result = json.loads(write_result(tmp_path / "a.json", {"x": 1.0}, "cli ablate one --preset cpu", repo=repo).read_text())
    _commit(repo, "eval/ablate/second.py", "changed\n")
    assert stale_note(result, repo) is None
    for path in ("eval/ablate/first.py", "eval/ablate/common.py"):
        fresh = json.loads(write_result(tmp_path / "a.json", {"x": 1.0}, "cli ablate one", repo=repo).read_text())
        _commit(repo, path, "changed\n")
        assert f"{path} at" in stale_note(fresh, repo), path
