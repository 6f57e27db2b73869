"""One evaluation condition and one recipe builder for every evaluation; the CLI's user errors.

The wiring tests replace the simulator by a recorder of the env configs it is asked for (no
world is built), so they check which env every command measures in, fast.
"""

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from learning import checkpoint
from learning.conditions import CODESIGN_CONDITION, ConditionError, EvalCondition
from learning.evaluate import Episodes
from learning.recipes import Recipe, UnknownTaskError, check_task, condition_env, env_config, finetune_recipe
from physics.robot import DesignError

JUMP = "assets/policies/jump-pretrained"
WALK = "assets/policies/walk-pretrained"
XI = (1.2, 0.8, 1.1, 0.9)


def test_condition_env_sets_command_randomisation_length_and_obstacle():
    recipe = Recipe(task="long_jump", nworld=4096, dr="spatial")
    training = env_config(recipe)
    assert training.commands.vx == (0.8, 1.5) and training.dr.friction is not None  # what training samples
    cond = EvalCondition(command_vx=1.1, episode_s=3.0, friction_dr=True, obstacle_size=0.45, obstacle_start=(2.0, 2.2))
    env = condition_env(recipe, cond, XI, 7)
    assert env.nworld == 7 and env.episode_s == 3.0 and env.obstacle_start == (2.0, 2.2)
    assert env.commands.vx == (1.1, 1.1) and env.commands.vy == (0.0, 0.0) and env.commands.yaw == (0.0, 0.0)
    assert env.dr.mode == "none" and env.dr.fixed_xi == XI
    assert env.dr.friction == training.dr.friction and env.dr.added_mass is None
    assert env.obstacles.gap == (0.45, 0.45) and env.difficulty == 1.0 and not env.curriculum.enabled
    plain = condition_env(recipe, EvalCondition(), XI, 7)  # defaults: 0.8 m/s, no randomisation, hardest level
    assert plain.commands.vx == (0.8, 0.8) and plain.dr.friction is None and plain.dr.added_mass is None
    assert plain.episode_s == training.episode_s and plain.obstacles == training.obstacles
    training_like = condition_env(recipe, EvalCondition(command_vx=None, friction_dr=True, mass_dr=True), XI, 7)
    assert training_like.commands == training.commands and training_like.dr.added_mass == training.dr.added_mass
    tuned = finetune_recipe(recipe, XI, 64, 5, obstacle_size=0.6)  # the search's default scores on its fine-tune env
    assert condition_env(tuned, CODESIGN_CONDITION, XI, 64) == env_config(tuned)
    with pytest.raises(ConditionError, match="obstacle size"):
        condition_env(recipe, EvalCondition(obstacle_size=2.0), XI, 7)
    round_trip = EvalCondition.from_dict(json.loads(json.dumps(cond.to_dict())))
    assert round_trip == cond


def test_recipe_from_record_restores_tuples_and_drops_unknown_keys():
    stored = {"task": "long_jump", "xi": [1.2, 0.8, 1.1, 0.9], "nworld": 64, "a_key_of_another_version": 3}
    recipe = Recipe.from_record(stored)
    assert recipe.xi == XI and isinstance(recipe.xi, tuple) and recipe.nworld == 64
    meta = checkpoint.load_policy(JUMP).meta
    assert Recipe.from_record(meta["recipe"]).task == "long_jump"
    tuned = finetune_recipe(Recipe.from_record(meta["recipe"]), XI, 32, 7, obstacle_size=0.6)
    assert (tuned.dr, tuned.xi, tuned.gamma, tuned.hardest, tuned.obstacle_size, tuned.iterations) == ("none", XI, 0.99, True, 0.6, 7)


def test_unknown_task_is_a_user_error_and_still_a_key_error():
    with pytest.raises(UnknownTaskError, match="unknown task 'backflip'") as err:
        check_task("backflip")
    assert isinstance(err.value, KeyError) and str(err.value).startswith("unknown task")
    with pytest.raises(KeyError):
        Recipe(task="backflip").validate()


class _Recorder:
    """Stands in for physics.env.BatchedEnv: records each config, builds nothing."""

    configs: list = []

    def __init__(self, cfg):
        self.cfg = cfg
        _Recorder.configs.append(cfg)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _fake_episodes(policy, env, seed=0, on_step=None):
    n = env.cfg.nworld
    rng = np.random.default_rng(seed)
    values = {"returns": rng.normal(5.0, 1.0, n), "survived": np.ones(n, bool), "success": rng.random(n) < 0.5,
              "obstacle_x": np.tile([2.0, 2.6], (n, 1)), "duration_s": np.full(n, 1.0), "constraints": {}}
    return Episodes(**{f.name: values.get(f.name, np.zeros(n)) for f in dataclasses.fields(Episodes)})


@pytest.fixture
def recorder(monkeypatch):
    import design.fitness
    import eval.jump
    import eval.rollout

    _Recorder.configs = []
    for module in (eval.rollout, eval.jump, design.fitness):
        monkeypatch.setattr(module, "BatchedEnv", _Recorder)
        monkeypatch.setattr(module, "run_episodes", _fake_episodes)
    return _Recorder.configs


def test_eval_table_fitness_and_fresh_episodes_measure_in_one_condition(recorder):
    """`cli eval`, `cli eval --table`, the search's fitness and its fresh episodes all measure in
    condition_env(policy's recipe, the condition, xi, worlds); each result states the condition."""
    from design.fitness import FitnessConfig, finetune_fitness, fresh_episodes
    from eval.jump import sweep
    from eval.rollout import EvalConfig, evaluate

    cond = EvalCondition(command_vx=1.3, episode_s=2.0, mass_dr=True)
    base = Recipe.from_record(checkpoint.load_policy(JUMP).meta["recipe"])
    cfg = EvalConfig(task="long_jump", xi=XI, episodes=5, condition=dataclasses.replace(cond, obstacle_size=0.5))
    result = evaluate(JUMP, cfg)
    assert recorder[-1] == condition_env(base, cfg.condition, XI, 5)
    assert result["condition"]["command_vx"] == 1.3 and result["condition"]["obstacle_size"] == 0.5
    assert result["condition"]["episode_s"] == 2.0 and result["condition"]["mass_dr"] is True
    assert result["condition"]["commands"] == {"vx": [1.3, 1.3], "vy": [0.0, 0.0], "yaw": [0.0, 0.0]}

    recorder.clear()
    table = sweep(JUMP, dataclasses.replace(cfg, condition=cond), sizes=(0.3, 0.7))
    # one env for the table: 5 worlds per size, world i at size i % 2
    assert recorder == [dataclasses.replace(condition_env(base, cond, XI, 10), obstacle_sizes=(0.3, 0.7))]
    assert table["condition"]["command_vx"] == 1.3 and table["condition"]["obstacle_size"] is None

    recorder.clear()
    fit = FitnessConfig(checkpoint=JUMP, task="long_jump", finetune_iterations=0, finetune_nworld=16, eval_robots=6,
                        condition=dataclasses.replace(cond, obstacle_size=0.6), objective="return",
                        weights=(1.0, 1.0, 1.0), seed=0, device="cpu", nshards=None)
    scored = finetune_fitness(fit, np.asarray(XI), "unused")
    tuned = finetune_recipe(base, XI, 16, 0, obstacle_size=0.6, task="long_jump", checkpoint_every=10)
    assert recorder == [condition_env(tuned, fit.condition, XI, 6)]
    assert scored["condition"]["command_vx"] == 1.3 and scored["metrics"]["obstacle_size_m"] == {"gap": 0.6}

    recorder.clear()
    fresh = fresh_episodes(fit, np.asarray(XI), {"a": JUMP, "b": JUMP}, 9)
    assert recorder == [condition_env(tuned, fit.condition, XI, 6)]  # one env for both policies
    assert fresh["a"]["robots"] == 12 and fresh["a"]["seeds"] == fresh["b"]["seeds"]
    assert fresh["a"]["mean_return"] == fresh["b"]["mean_return"]  # the same episodes (same seeds)


def test_search_default_scores_on_the_fine_tune_env(recorder, monkeypatch, tmp_path):
    """Under the search's default condition (the fine-tune's training commands and DR) the
    scoring episodes run on the fine-tune's env: one env per design, not two."""
    import design.fitness
    from design.fitness import FitnessConfig, finetune_fitness

    def fake_train(env, nworld, cfg, run_dir, **kw):
        shutil.copytree(JUMP, run_dir / "checkpoint")

    monkeypatch.setattr(design.fitness, "train", fake_train)
    fit = FitnessConfig(checkpoint=JUMP, task="long_jump", finetune_iterations=2, finetune_nworld=6, eval_robots=6,
                        condition=CODESIGN_CONDITION, objective="success", weights=(1.0, 1.0, 1.0), seed=0,
                        device="cpu", nshards=None)
    scored = finetune_fitness(fit, np.asarray(XI), tmp_path / "eval_001")
    base = Recipe.from_record(checkpoint.load_policy(JUMP).meta["recipe"])
    assert recorder == [env_config(finetune_recipe(base, XI, 6, 2, obstacle_size=0.6, task="long_jump"))]
    assert scored["condition"]["commands"]["vx"] == [0.8, 1.5] and scored["condition"]["friction_dr"] is True
    assert scored["fitness"] == scored["metrics"]["success_rate"]
    # a Ray task's fine-tune runs its envs in the shards it is given (design.run: one per task)
    from design.fitness import recipe_for

    assert recipe_for(dataclasses.replace(fit, nshards=1), np.asarray(XI)).nshards == 1
    assert recipe_for(fit, np.asarray(XI)).nshards is None


def test_a_skill_teacher_is_fine_tuned_under_its_own_skill():
    """`cli search --task high_jump` starts from the climb teacher (design.run.START_POLICIES): its
    fine-tunes keep the climb skill, whose observation groups the policy reads (the high_jump
    task's are proprioception and the scan only, which the fine-tune's init refused), at the
    search's box; a teacher of a skill that meets no box is refused with a DesignError."""
    from design.fitness import FitnessConfig, recipe_for
    from design.run import start_policy
    from learning.recipes import train_config

    climb = start_policy("high_jump")
    fit = FitnessConfig(checkpoint=climb, task="high_jump", finetune_iterations=2, finetune_nworld=6, eval_robots=6,
                        condition=dataclasses.replace(CODESIGN_CONDITION, obstacle_size=0.4), objective="return",
                        weights=(1.0, 1.0, 1.0), seed=0, device="cpu", nshards=None)
    recipe = recipe_for(fit, np.asarray(XI))
    assert (recipe.task, recipe.obstacle_size, recipe.xi, recipe.dr) == ("climb", 0.4, XI, "none")
    stored = json.loads((Path(climb) / "network.json").read_text())["network"]
    assert list(train_config(recipe).network.actor_obs) == stored["actor_obs"]
    with pytest.raises(DesignError, match="meets no box"):
        recipe_for(dataclasses.replace(fit, checkpoint="assets/policies/leap-teacher"), np.asarray(XI))
    # the long jump starts from the leap teacher, fine-tuned as leap at the search's gap
    leap = dataclasses.replace(fit, checkpoint=start_policy("long_jump"), task="long_jump",
                               condition=dataclasses.replace(CODESIGN_CONDITION, obstacle_size=0.6))
    assert (recipe_for(leap, np.asarray(XI)).task, recipe_for(leap, np.asarray(XI)).obstacle_size) == ("leap", 0.6)
    # a policy that is no skill teacher takes the search's task (the jump policy on the mixed track)
    assert start_policy("multi") == JUMP
    assert recipe_for(dataclasses.replace(fit, checkpoint=JUMP, task="multi"), np.asarray(XI)).task == "multi"


def test_every_command_keeps_a_skill_teacher_on_its_skill(capsys):
    """One rule (learning.recipes.skill_task) for the search's fine-tunes, `cli finetune` and
    `cli eval`: the climb teacher asked for high_jump is fine-tuned and measured as climb (the
    result says what was asked), an obstacle skill asked to walk or to meet an obstacle it never
    saw is refused with a message and exit status 2, and a policy of no skill takes the task."""
    import cli.main
    from eval.rollout import EvalConfig, eval_recipe
    from learning.recipes import SkillTaskError, skill_task

    climb = "assets/policies/climb-teacher"
    base = Recipe.from_record(checkpoint.load_meta(climb)["recipe"])
    assert finetune_recipe(base, XI, 6, 2, obstacle_size=0.5, task="high_jump").task == "climb"
    assert finetune_recipe(base, XI, 6, 2).task == "climb"
    assert eval_recipe(checkpoint.load_policy(climb), EvalConfig(task="high_jump")).task == "climb"
    assert (skill_task("leap", "long_jump"), skill_task("run", "walk"), skill_task("multi", "high_jump")) == \
        ("leap", "run", "high_jump")
    with pytest.raises(SkillTaskError, match="meets no flat ground of task 'walk'"):
        skill_task("climb", "walk")
    with pytest.raises(SkillTaskError, match="meets no gap obstacle"):
        finetune_recipe(base, XI, 6, 2, task="long_jump")
    assert cli.main.main(["eval", "--checkpoint", "assets/policies/leap-teacher", "--task", "high_jump"]) == 2
    assert "'leap' skill's teacher, which meets no box obstacle of task 'high_jump'" in capsys.readouterr().err
    assert cli.main.main(["eval", "--checkpoint", climb]) == 2  # --task walk by default
    assert "meets no flat ground" in capsys.readouterr().err


def test_the_search_has_one_set_of_defaults():
    from design.fitness import FitnessConfig
    from design.run import SearchConfig

    with pytest.raises(TypeError):
        FitnessConfig(checkpoint=JUMP)  # no defaults of its own: the search's are SearchConfig's
    cfg = SearchConfig()
    fit = cfg.fitness_config()
    assert (fit.finetune_iterations, fit.finetune_nworld, fit.eval_robots) == (cfg.finetune_iterations, cfg.finetune_nworld,
                                                                               cfg.finetune_nworld)
    assert fit.condition == cfg.condition == CODESIGN_CONDITION
    assert CODESIGN_CONDITION.obstacle_size == 0.6 and CODESIGN_CONDITION.command_vx is None


def test_internal_key_error_is_a_traceback_and_bad_input_a_message(monkeypatch, tmp_path, capsys):
    import cli.main

    def broken(x: int = 1) -> None:
        """A command whose code has a bug."""
        {}["missing"]

    monkeypatch.setattr(cli.main, "COMMANDS", {"broken": broken, "eval": cli.main.evaluate})
    with pytest.raises(KeyError, match="missing"):
        cli.main.main(["broken"])
    assert cli.main.main(["eval", "--checkpoint", JUMP, "--task", "backflip"]) == 2
    assert "error: unknown task 'backflip'" in capsys.readouterr().err
    assert cli.main.main(["eval", "--checkpoint", JUMP, "--task", "long_jump", "--size", "3"]) == 2
    assert "obstacle size must be in (0, 1.5] m" in capsys.readouterr().err
    assert cli.main.main(["eval", "--checkpoint", str(tmp_path / "none")]) == 2
    assert "checkpoint folder not found" in capsys.readouterr().err


def test_finetune_folder_of_another_design_or_checkpoint_is_refused(tmp_path):
    """A fine-tune resumes only its own folder: the same design, task, size and starting
    policy (content, not path); refused before any world is built."""
    from design.fitness import FitnessConfig, finetune_fitness, finetune_identity, recipe_for

    start = tmp_path / "start"
    shutil.copytree(JUMP, start)
    fit = FitnessConfig(checkpoint=str(start), task="long_jump", finetune_iterations=3, finetune_nworld=8, eval_robots=4,
                        condition=CODESIGN_CONDITION, objective="return", weights=(1.0, 1.0, 1.0), seed=0, device="cpu", nshards=None)
    run = tmp_path / "eval_001"
    shutil.copytree(JUMP, run / "checkpoint")
    other = (1.0, 1.0, 1.0, 1.0)
    (run / "config.json").write_text(json.dumps({"finetune_of": finetune_identity(recipe_for(fit, other), start)}))
    with pytest.raises(DesignError, match=r"xi = \(1.0, 1.0, 1.0, 1.0\), not of xi = \(1.2, 0.8, 1.1, 0.9\)"):
        finetune_fitness(fit, np.asarray(XI), run)
    (run / "config.json").write_text(json.dumps({"finetune_of": finetune_identity(recipe_for(fit, XI), start)}))
    header = json.loads((start / "network.json").read_text())
    header["meta"]["final_learning_rate"] = 1e-4  # other weights' content at the same path
    (start / "network.json").write_text(json.dumps(header))
    with pytest.raises(DesignError, match="was fine-tuned from a checkpoint with sha256"):
        finetune_fitness(fit, np.asarray(XI), run)
    (run / "config.json").write_text(json.dumps({"recipe": {}}))  # a folder that does not say
    with pytest.raises(DesignError, match="does not say what it fine-tunes"):
        finetune_fitness(fit, np.asarray(XI), run)


def test_the_peer_script_imports_nothing_of_this_package():
    """eval/peer_brax.py runs in brax's own venv (eval.peer), where this package is not installed:
    every import must be the standard library or the peer's packages."""
    import ast

    from eval.peer import PEER_SCRIPT

    tree = ast.parse(PEER_SCRIPT.read_text())
    roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    roots |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    ours = {"physics", "learning", "design", "eval", "cli"}
    assert roots and not roots & ours, roots & ours
    assert {"brax", "jax", "mujoco"} <= roots


def test_a_soft_stage_policy_is_evaluated_on_hard_dynamics():
    """Seed 001's targets are under real collisions: `cli eval` and the tables of a policy trained
    on soft obstacles measure it with them hard, also on a task without a soft stage."""
    from types import SimpleNamespace

    from eval.rollout import EvalConfig, eval_recipe
    from learning.recipes import env_config

    soft = SimpleNamespace(meta={"recipe": {"task": "climb", "soft": True, "layout": "parkour"}})
    for task in ("climb", "high_jump"):
        recipe = eval_recipe(soft, EvalConfig(task=task))
        env = env_config(recipe)
        assert not recipe.soft and not env.scene.soft and not env.rewards.penetration()
    # and fine-tuned there too (the search's per-design fine-tunes)
    tuned = finetune_recipe(Recipe.from_record(soft.meta["recipe"]), XI, 8, 1)
    assert not tuned.soft and not env_config(tuned).scene.soft


def test_skill_sweeps_set_each_size_and_take_the_hardest_passed(monkeypatch):
    """eval.jump.sweep for crawl (smaller is harder) and leap: every row's env has that bar
    clearance / gap width, the figure is the hardest size passed, and a crawl sweep nothing passed
    has no figure (0 would read as the best)."""
    import contextlib
    from types import SimpleNamespace

    from eval import jump
    from eval.rollout import EvalConfig

    seen = []

    @contextlib.contextmanager
    def fake_env(cfg):
        seen.append(cfg)
        yield cfg

    def fake_episodes(policy, env, seed):
        sizes = np.asarray(env.obstacle_sizes)[np.arange(env.nworld) % len(env.obstacle_sizes)]  # world i's size
        return SimpleNamespace(success=(sizes >= rule[0]).astype(float), returns=np.zeros(env.nworld), constraints={},
                               survived=np.ones(env.nworld, bool), speed_fraction=lambda: np.ones(env.nworld))

    monkeypatch.setattr(jump, "BatchedEnv", fake_env)
    monkeypatch.setattr(jump, "run_episodes", fake_episodes)
    rule = [0.3]  # passes at clearances >= 0.3 m
    crawl = jump.sweep(JUMP, EvalConfig(task="crawl", episodes=4))
    assert [(c.obstacle_sizes, c.nworld) for c in seen] == [(jump.BAR_CLEARANCES, 4 * len(jump.BAR_CLEARANCES))]
    assert crawl["min_clearance_m"] == 0.3 and crawl["figure"] == "min_clearance_m"
    assert [r["success_rate"] for r in crawl["table"]] == [1.0 if s >= 0.3 else 0.0 for s in jump.BAR_CLEARANCES]
    rule[0] = 9.0
    assert jump.sweep(JUMP, EvalConfig(task="crawl", episodes=4))["min_clearance_m"] is None
    rule[0] = 0.0
    seen.clear()
    leap = jump.sweep(JUMP, EvalConfig(task="leap", episodes=4), sizes=(0.4, 0.5))
    assert leap["jump_distance_m"] == 0.5 and [c.obstacle_sizes for c in seen] == [(0.4, 0.5)]


def test_run_sweep_sets_terrain_levels_and_reports_survival_and_pace(monkeypatch):
    """`cli eval --task run --table`: the rows are the rough layout's levels side by side (world i
    at level i % 5), each with success, survival and forward distance over the commanded one; no
    level passed gives no figure (level 0 would read as flat ground passed)."""
    import contextlib

    from eval import jump
    from eval.rollout import EvalConfig
    from learning.evaluate import Episodes

    seen, passes = [], [2]

    @contextlib.contextmanager
    def fake_env(cfg):
        seen.append(cfg)
        yield cfg

    def fake_episodes(policy, env, seed):
        level = np.asarray(env.terrain_levels)[np.arange(env.nworld) % len(env.terrain_levels)]
        n = env.nworld
        return Episodes(returns=np.zeros(n), survived=level <= 3, duration_s=np.full(n, 6.0),
                        end_x=np.zeros(n), energy_j=np.ones(n), stability=np.ones(n),
                        success=level <= passes[0], obstacle_x=np.zeros((n, 2)), command_vx=np.full(n, 1.0),
                        progress_m=np.where(level <= passes[0], 6.0, 3.0))

    monkeypatch.setattr(jump, "BatchedEnv", fake_env)
    monkeypatch.setattr(jump, "run_episodes", fake_episodes)
    run = jump.sweep(JUMP, EvalConfig(task="run", episodes=3))
    assert [(c.terrain_levels, c.obstacle_sizes, c.scene.layout, c.nworld) for c in seen] == [
        (jump.TERRAIN_LEVELS, (), "rough", 15)]
    assert run["hardest_terrain_level"] == 2
    assert [r["survival_rate"] for r in run["table"]] == [1.0, 1.0, 1.0, 1.0, 0.0]
    np.testing.assert_allclose([r["speed_fraction"] for r in run["table"]], [1.0, 1.0, 1.0, 0.5, 0.5])
    # the figure reads the sizes swept, in their order: levels 0 and 3 swept, 0 passed -> 0
    # (read against TERRAIN_LEVELS, 3 would follow the unswept 1 and 2: no figure)
    assert jump.sweep(JUMP, EvalConfig(task="run", episodes=3), sizes=(0, 3))["hardest_terrain_level"] == 0
    passes[0] = 3
    assert jump.sweep(JUMP, EvalConfig(task="run", episodes=3), sizes=(0, 3))["hardest_terrain_level"] == 3
    passes[0] = -1
    assert jump.sweep(JUMP, EvalConfig(task="run", episodes=3))["hardest_terrain_level"] is None


def test_run_recipe_is_hard_dynamics_on_the_rough_layout():
    from learning.recipes import RUN_HFIELD_AHEAD, SKILLS, env_config

    recipe = Recipe(task="run", layout="parkour").validate()
    env = env_config(recipe)
    assert recipe.layout == "rough" and env.scene.layout == "rough" and env.scene.hfield_ahead == RUN_HFIELD_AHEAD
    assert env.curriculum.levels == 5 and env.episode_s == SKILLS["run"].episode_s and env.commands.vx == (0.8, 1.5)
    assert env.terminations.base_contact and not env.rewards.penetration()
    # 1.5 m/s for the episode stays on the heightfield ahead of the spawn
    assert 1.5 * env.episode_s <= RUN_HFIELD_AHEAD + env.scene.hfield_half_extent
    with pytest.raises(ValueError, match="soft dynamics"):
        Recipe(task="run", soft=True).validate()
