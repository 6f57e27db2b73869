"""`cli pretrain` killed and resumed; `cli eval` / `cli finetune` / `cli search` on its checkpoint; bad
input. Real processes where a kill or the exit status is the point, `cli.main.main` in this process
elsewhere (the same code without an interpreter start-up per call)."""

import contextlib
import io
import json
import math
import signal
import subprocess
import sys
import time

import pytest

from learning.train import read_metrics

PRETRAIN = ["pretrain", "--nworld", "16", "--layout", "flat", "--checkpoint-every", "1"]


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True, timeout=timeout)


def _in_process(*args) -> subprocess.CompletedProcess:
    """`cli.main.main` in this process (no interpreter start-up), read back like `_cli`."""
    from cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(args))
    return subprocess.CompletedProcess(args, status, out.getvalue(), err.getvalue())


def _refused(*args) -> str:
    """Bad input, checked in this process: exit status 2; its message is returned.
    test_bad_input_exits_nonzero checks one case through a real process."""
    result = _in_process(*args)
    assert result.returncode == 2, result.stderr[-2000:]
    return result.stderr


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "walk"
    proc = subprocess.Popen([sys.executable, "-m", "cli", *PRETRAIN, "--iterations", "50", "--out", str(run)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 400
    while time.time() < deadline and len(read_metrics(run)) < 2:
        time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(read_metrics(run))
    assert 2 <= done_before < 50
    result = _cli("pretrain", "--resume", str(run), "--iterations", str(done_before + 2))
    assert result.returncode == 0, result.stderr[-2000:]
    return run, done_before


def test_resume_continues_from_the_saved_iteration(killed_and_resumed):
    run, done_before = killed_and_resumed
    iterations = [r["iteration"] for r in read_metrics(run)]
    assert iterations == list(range(1, done_before + 3))  # each exactly once, none lost
    header = json.loads((run / "checkpoint" / "network.json").read_text())
    assert header["meta"]["recipe"]["nworld"] == 16
    assert (run / "config.json").is_file() and (run / "curve.png").is_file()


def test_eval_and_finetune_on_the_checkpoint(killed_and_resumed, tmp_path):
    run, _ = killed_and_resumed
    result = _in_process("eval", "--checkpoint", str(run / "checkpoint"), "--xi", "0.6,1.4,1.2,0.8", "--episodes", "2",
                  "--episode-s", "0.5", "--command", "0.5", "--json")
    assert result.returncode == 0, result.stderr[-2000:]
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["constraints"]["env/overflow_world_steps"] == 0 and out["constraints"]["env/constraint_rows_max"] > 0
    assert out["xi"] == [0.6, 1.4, 1.2, 0.8] and 0.0 <= out["survival_rate"] <= 1.0
    for key in ("forward_velocity_mps", "command_velocity_mps", "mean_return"):
        assert key in out
    assert out["command_velocity_mps"] == 0.5  # the condition it was measured under, stated
    assert out["condition"] == {"command_vx": 0.5, "episode_s": 0.5, "friction_dr": False, "mass_dr": False,
                                "obstacle_size": None, "obstacle_start": [1.5, 2.5], "layout": "flat",
                                "commands": {"vx": [0.5, 0.5], "vy": [0.0, 0.0], "yaw": [0.0, 0.0]}}
    ft = tmp_path / "ft"
    result = _in_process("finetune", "--checkpoint", str(run / "checkpoint"), "--xi", "1.2,1.2,1.2,1.2", "--iterations", "1",
                  "--nworld", "8", "--out", str(ft))
    assert result.returncode == 0, result.stderr[-2000:]
    config = json.loads((ft / "config.json").read_text())
    assert config["recipe"]["dr"] == "none" and config["recipe"]["xi"] == [1.2, 1.2, 1.2, 1.2]
    assert config["env"]["difficulty"] == 1.0
    # a rerun into the folder of another design is refused, naming both
    again = _refused("finetune", "--checkpoint", str(run / "checkpoint"), "--xi", "1.3,1.2,1.2,1.2", "--iterations",
                     "2", "--nworld", "8", "--out", str(ft))
    assert "(1.2, 1.2, 1.2, 1.2), not of xi = (1.3, 1.2, 1.2, 1.2)" in again


def test_bad_input_exits_nonzero(tmp_path):
    result = _cli("eval", "--checkpoint", str(tmp_path / "none"), "--json")
    assert result.returncode == 2 and "checkpoint folder not found" in result.stderr
    assert "unknown task 'backflip'" in _refused("pretrain", "--task", "backflip", "--out", str(tmp_path / "x"),
                                                 "--iterations", "1")
    assert "front_thigh = 1.5" in _refused("finetune", "--checkpoint", str(tmp_path), "--xi", "1.5,1,1,1")
    assert "checkpoint folder not found" in _refused("distill", "--teacher", str(tmp_path / "none"), "--out",
                                                     str(tmp_path / "d"))
    assert "no distillation config.json" in _refused("distill", "--teacher", "assets/policies/walk-pretrained",
                                                     "--resume", str(tmp_path))
    assert "pass one of them" in _refused("distill", "--init", "assets/policies/walk-pretrained", "--resume", str(tmp_path))
    assert "epochs and minibatches must be >= 1" in _refused("distill", "--teacher", "assets/policies/walk-pretrained",
                                                             "--epochs", "0", "--out", str(tmp_path / "d"))
    assert "--minibatches must divide --nworld 16" in _refused("distill", "--teacher", "assets/policies/walk-pretrained",
                                                          "--nworld", "16", "--minibatches", "3", "--out", str(tmp_path / "d"))
    assert "checkpoint folder not found" in _refused("distill", "--teacher", "assets/policies/walk-pretrained", "--init",
                                                     str(tmp_path / "none"), "--out", str(tmp_path / "d"))
    assert "is another network than the student's" in _refused("distill", "--teacher", "assets/policies/walk-pretrained",
                                                               "--init", "assets/policies/walk-pretrained", "--network",
                                                               "gru", "--out", str(tmp_path / "d"))
    w = "assets/policies/walk-pretrained"
    assert "drop --vision" in _refused("distill", "--teacher", w, "--scan-eyes", "--vision", "--out", str(tmp_path / "d"))
    assert "add --vision" in _refused("distill", "--teacher", w, "--from-scan", w, "--out", str(tmp_path / "d"))
    assert "not both" in _refused("distill", "--teacher", w, "--from-scan", w, "--init", w, "--vision", "--out",
                                  str(tmp_path / "d"))
    assert "needs scan_view 'camera'" in _refused("distill", "--teacher", w, "--latency-ramp", "10", "--out", str(tmp_path / "d"))
    assert "critic_scan must be" in _refused("distill", "--teacher", w, "--critic-scan", "env", "--out", str(tmp_path / "d"))
    assert "unroll must be >= 1" in _refused("distill", "--teacher", w, "--unroll", "0", "--out", str(tmp_path / "d"))
    assert "add it" in _refused("distill", "--teacher", w, "--vision", "--latent-coef", "1", "--out", str(tmp_path / "d"))
    # --init takes the latent loss only from a phase-2 depth student (its latent as wide as the scan)
    assert "(or --init of one): add it" in _refused("distill", "--teacher", w, "--vision", "--init", w, "--latent-coef", "1",
                                                    "--out", str(tmp_path / "d"))
    assert "a GRU student" in _refused("distill", "--teacher", w, "--scan-eyes", "--network", "mlp", "--out", str(tmp_path / "d"))
    # a teacher is no scan student: refused before any world is built
    assert f"--from-scan {w}: the scan student's network" in _refused("distill", "--teacher", w, "--from-scan", w, "--vision",
                                                                       "--out", str(tmp_path / "d"))
    # phase 2 reads the scan the way its phase-1 student did (its checkpoint's view, learning.distill.view_meta)
    import shutil

    viewed = tmp_path / "viewed"
    shutil.copytree(w, viewed)
    header = json.loads((viewed / "network.json").read_text())
    (viewed / "network.json").write_text(json.dumps({**header, "meta": {**header["meta"], "scan_view": {"x": 0.75}}}))
    assert "give phase 2 the same (--scan-view camera --camera-scan-x 0.75)" in _refused(
        "distill", "--teacher", w, "--from-scan", str(viewed), "--vision", "--out", str(tmp_path / "d"))
    assert "give phase 2 the same" in _refused("distill", "--teacher", w, "--from-scan", str(viewed), "--vision",
                                               "--scan-view", "camera", "--camera-scan-x", "0.6", "--out", str(tmp_path / "d"))
    assert "the scan student's network" in _refused("distill", "--teacher", w, "--from-scan", str(viewed), "--vision",
                                                    "--scan-view", "camera", "--out", str(tmp_path / "d"))
    assert "latency must be a multiple of 0.005 s" in _refused("eval", "--checkpoint",
                                                               "assets/policies/walk-pretrained", "--latency",
                                                               "0.003", "--json")


def test_search_killed_and_rerun_records_each_evaluation_once(killed_and_resumed, tmp_path):
    run, _ = killed_and_resumed
    out = tmp_path / "search"
    args = ["search", "--task", "long_jump", "--budget", "2", "--out", str(out), "--checkpoint", str(run / "checkpoint"),
            "--finetune-iterations", "1", "--finetune-nworld", "8", "--eval-robots", "4", "--optimizer", "random",
            "--command", "0.9", "--episode-s", "1.0", "--confirm-episodes", "4"]
    proc = subprocess.Popen([sys.executable, "-m", "cli", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    record = out / "record.jsonl"
    deadline = time.time() + 500
    while time.time() < deadline and not (record.is_file() and record.read_text().count("\n") >= 1):
        time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert record.read_text().count("\n") >= 1
    result = _in_process(*args)
    assert result.returncode == 0, result.stderr[-2000:]
    final = json.loads(result.stdout.strip().splitlines()[-1])
    assert final["evaluations"] == 2 and len(final["best_xi"]) == 4
    entries = [json.loads(line) for line in record.read_text().splitlines()]
    roles = [e["role"] for e in entries]
    assert sorted(e["index"] for e in entries) == list(range(7))  # default + 2, then 4 fresh-episode sets, each once
    assert roles[:3].count("default") == 1 and roles[:3].count("search") == 2
    assert roles.count("zero_shot") == 2 and roles.count("confirm") == 2  # best and default, each policy
    assert all({"xi", "fitness", "metrics", "seed", "run", "wall_s"} <= set(e) for e in entries[:3])
    assert all(e["condition"]["command_vx"] == 0.9 and e["condition"]["episode_s"] == 1.0 for e in entries)
    assert final["condition"]["command_vx"] == 0.9 and final["condition"]["obstacle_size"] == 0.6
    assert json.loads((out / "summary.json").read_text())["condition"] == final["condition"]
    # what fine-tuning adds: zero-shot and fine-tuned on the same fresh episodes
    assert final["finetune_iterations"] == 1 and final["paper_finetune_iterations"] == 400
    assert final["confirm_episodes"] == 4
    for design in ("best", "default"):
        for policy in ("zero_shot", "finetuned"):
            for key in ("success_rate", "success_rate_se", "mean_return", "mean_return_se"):
                assert isinstance(final[f"{design}_{policy}_{key}"], float), (design, policy, key)
    fresh = {(e["role"], tuple(e["xi"])): e for e in entries[3:]}
    for xi in {tuple(e["xi"]) for e in entries[3:]}:
        assert fresh[("zero_shot", xi)]["metrics"]["seeds"] == fresh[("confirm", xi)]["metrics"]["seeds"]
    assert (out / "convergence.png").is_file()
    # more fresh episodes are measured once; a rerun reads them back
    for _ in range(2):
        result = _in_process(*args, "--confirm-episodes", "6")
        assert result.returncode == 0, result.stderr[-2000:]
        confirmed = json.loads(result.stdout.strip().splitlines()[-1])
        assert confirmed["confirm_episodes"] == 8  # two rounds of the 4 evaluation robots
        assert 0.0 <= confirmed["best_finetuned_success_rate"] <= 1.0
        roles = [json.loads(line)["role"] for line in record.read_text().splitlines()]
        assert roles.count("confirm") == 4 and roles.count("zero_shot") == 4 and len(roles) == 11
    # another condition is another search
    assert "condition: " in _refused(*[a if a != "0.9" else "1.0" for a in args])
    # bad input: budget 0 and a corrupt record keep what is saved
    before = record.read_text()
    assert "budget must be at least 1" in _refused(*args[:4], "0", *args[5:])
    record.write_text(before + "{broken\n")
    assert "line 12 is corrupt" in _refused(*args)
    assert record.read_text() == before + "{broken\n"


def test_jump_table(killed_and_resumed):
    run, _ = killed_and_resumed
    result = _in_process("eval", "--checkpoint", str(run / "checkpoint"), "--task", "long_jump", "--table", "--episodes", "2",
                  "--episode-s", "0.3", "--command", "0.6")
    assert result.returncode == 0, result.stderr[-2000:]
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["condition"]["command_vx"] == 0.6 and out["condition"]["episode_s"] == 0.3  # --command honoured
    assert [r["size_m"] for r in out["table"]] == [0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    assert "| gap width (m) | success | survival | speed / command | episodes |" in result.stdout
    assert 0.0 <= out["jump_distance_m"] <= 0.9


def test_rerun_recording_reads_back(killed_and_resumed, tmp_path):
    from eval.trace import entity_paths

    run, _ = killed_and_resumed
    path = tmp_path / "walk.rrd"
    result = _in_process("eval", "--checkpoint", str(run / "checkpoint"), "--episodes", "2", "--episode-s", "0.2",
                  "--rerun", str(path), "--json")
    assert result.returncode == 0, result.stderr[-2000:]
    paths = entity_paths(path)
    for expected in ("/world0/robot/TORSO", "/world0/robot/FL_FOOT", "/world0/terrain" , "/world0/velocity/command",
                     "/world0/velocity/actual", "/world0/reward/alive", "/world0/contacts", "/world1/robot/HR_SHANK"):
        assert any(p.startswith(expected) for p in paths), (expected, paths[:20])


def test_maml_pretrain_resumes_and_its_checkpoint_is_an_ordinary_policy(tmp_path):
    """`cli pretrain --algo maml` on the real env: designs side by side (world i has design
    i % meta-designs), a checkpoint that `cli eval` reads (resume: tests/test_maml.py)."""
    out = tmp_path / "maml"
    args = ["pretrain", "--algo", "maml", "--layout", "flat", "--nworld", "8", "--meta-designs", "2", "--iterations", "1",
            "--checkpoint-every", "1", "--actor-design", "--first-order", "--out", str(out)]
    result = _in_process(*args)
    assert result.returncode == 0, result.stderr[-2000:]
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1] and rows[0]["env_steps"] == 2 * 8 * 24  # two collections
    assert len(rows[0]["meta/designs"]) == 2 and len(set(map(tuple, rows[0]["meta/designs"]))) == 2
    assert math.isfinite(rows[0]["meta/outer_reward"]) and math.isfinite(rows[0]["loss/kl"])
    assert json.loads((out / "config.json").read_text())["recipe"]["algo"] == "maml"
    result = _in_process("eval", "--checkpoint", str(out / "checkpoint"), "--episodes", "2", "--episode-s", "0.3", "--json")
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout.strip().splitlines()[-1])["episodes"] == 2
    assert "divide --nworld 9" in _refused(*args[:6], "9", *args[7:])
    assert "--init is not supported" in _refused(*args, "--init", "assets/policies/walk-pretrained")
