"""Seed 003's search over modular legs: a modular policy fine-tuned and scored at one genes
vector (learning.recipes.design_fields), the fitness F = w1 speed + w2 stability + w3 energy
efficiency (design.fitness, objective "seed003") on fractal-noise terrain, and `cli search`
over the genes (GA, BO or random) with its durable, resumable record.

No world is built: the search's wiring tests replace the simulator by a recorder of the env
configs it is asked for, with episodes made from the design each env holds."""

import contextlib
import dataclasses
import io
import json
import re
import shutil

import numpy as np
import pytest

from design import record
from design.fitness import _metrics, objective_value
from design.optimizers import GeneticAlgorithm
from design.search import search
from design.space import ModularSpace
from learning.conditions import CODESIGN_CONDITION, ConditionError, EvalCondition
from learning.evaluate import Episodes
from learning.recipes import Recipe, condition_env, env_config, finetune_recipe, recipe_design, with_defaults
from learning.train import to_jsonable
from physics.modular import ModularConfig, default_genes, gene_bounds, validate_genes
from physics.robot import DesignError
from tests.test_eval import _Recorder  # stands in for BatchedEnv: records each config

MODULAR = ModularConfig(n_segments=5)
WALK = "assets/policies/walk-pretrained"  # walk on the rough layout; its copy below reads modular legs


def _recipe() -> Recipe:
    return Recipe(layout="rough", modular_segments=5, actor_design=True)


def test_a_modular_recipe_holds_genes_and_refuses_bad_ones(lite3):
    robot = lite3[1]
    r = _recipe()
    low, high = gene_bounds(robot, MODULAR)
    genes = low + 0.25 * (high - low)  # (2, 15) front, hind: a quarter up every range
    tuned = finetune_recipe(r, genes, 8, 3, terrain="fractal")
    assert tuned.genes == tuple(genes.ravel()) and tuned.xi == r.xi and tuned.dr == "none"
    env = env_config(tuned)
    assert env.dr.fixed_genes == tuned.genes and env.modular == MODULAR
    assert env.terrain_levels == (1, 2)  # the rough layout's two fractal heightfields (levels 1, 2)
    # the record round trip: config.json / checkpoint meta -> the same recipe
    assert Recipe.from_record(json.loads(json.dumps(to_jsonable(tuned)))) == tuned
    # one chromosome for every leg (3N), (6N,) front then hind, (2, 3N): the same genes
    shared = finetune_recipe(r, genes[0], 8, 3)
    assert shared.genes == tuple(np.concatenate([genes[0], genes[0]]))
    assert finetune_recipe(r, genes.ravel(), 8, 3).genes == tuned.genes
    assert recipe_design(r) == tuple(default_genes(robot, MODULAR).ravel())  # none given: the base legs
    # scoring: every world the genes, on the condition's ground; a condition that leaves
    # everything to the recipe is the fine-tune's env itself
    scored = condition_env(tuned, EvalCondition(terrain="fractal"), genes, 6)
    assert scored.dr.fixed_genes == tuned.genes and scored.terrain_levels == (1, 2) and scored.nworld == 6
    search_like = dataclasses.replace(CODESIGN_CONDITION, terrain="fractal")
    tuned = finetune_recipe(r, genes, 6, 3, obstacle_size=0.6, terrain="fractal")
    assert condition_env(tuned, search_like, genes, 6) == env_config(tuned)
    assert condition_env(tuned, EvalCondition(), genes, 6).terrain_levels == ()  # no ground: the hardest level

    bad = genes.copy()
    bad[1, 3 * 2 + 2] = 1e4  # hind k3
    for design, message in [(bad, r"hind k3 = 10000 is outside \[10, 400\]"),
                            (np.r_[genes[0], 0.1], r"15 genes .* or 30 front then hind, got shape \(16,\)"),
                            ((1.0, 1.0, 1.0, 1.0), "leg scales xi, which a modular-leg policy does not read"),
                            ("l1", "genes, numbers")]:
        with pytest.raises(DesignError, match=message):
            finetune_recipe(r, design, 8, 3)
        with pytest.raises(DesignError, match=message):
            condition_env(r, EvalCondition(), design, 2)
    with pytest.raises(DesignError, match="genes are the design of a modular-leg recipe"):
        Recipe(genes=tuple(genes.ravel())).validate()
    with pytest.raises(DesignError, match="are 30 numbers"):
        dataclasses.replace(r, genes=(0.1,) * 15).validate()
    with pytest.raises(ConditionError, match="not a ground of the 'flat' layout; known: \\['flat'\\]"):
        condition_env(dataclasses.replace(r, layout="flat"), EvalCondition(terrain="fractal"), genes, 2)
    with pytest.raises(ValueError, match="known: \\['flat', 'fractal', 'hills', 'steps'\\]"):
        finetune_recipe(r, genes, 8, 3, terrain="lava")
    # the xi path: records of before these fields read as they did, xi recipes hold no genes
    old = {k: v for k, v in to_jsonable(finetune_recipe(Recipe(), (1.2, 0.8, 1.1, 0.9), 8, 3)).items()
           if k not in ("genes", "terrain")}
    assert Recipe.from_record(old) == finetune_recipe(Recipe(), (1.2, 0.8, 1.1, 0.9), 8, 3)
    assert with_defaults(old)["genes"] is None and env_config(Recipe.from_record(old)).dr.fixed_genes is None


def _episodes(distance, duration, stability, energy) -> Episodes:
    n = len(distance)
    return Episodes(returns=np.zeros(n), survived=np.ones(n, bool), duration_s=np.asarray(duration, float),
                    end_x=1.0 + np.asarray(distance, float), progress_m=np.asarray(distance, float),
                    energy_j=np.asarray(energy, float), stability=np.asarray(stability, float),
                    success=np.zeros(n, bool), obstacle_x=np.zeros((n, 2)))


def test_seed003_fitness_on_hand_made_episodes():
    """F = w1 speed + w2 stability + w3 efficiency: speed the mean of distance / duration, stability
    the mean of the episodes' own, efficiency the forward distance (a backward one counts 0) over
    the energy, both summed; pooled over episode sets as one set."""
    a = _episodes(distance=[3.0, -1.0], duration=[6.0, 2.0], stability=[0.02, 0.04], energy=[10.0, 20.0])
    b = _episodes(distance=[2.0], duration=[1.0], stability=[0.06], energy=[10.0])
    m = _metrics([a], "seed003")
    assert m["speed_m_s"] == pytest.approx(0.0)  # (0.5 - 0.5) / 2
    assert m["stability"] == pytest.approx(0.03)
    assert m["energy_efficiency_m_per_j"] == pytest.approx(3.0 / 30.0)
    assert objective_value("seed003", m, (2.0, 10.0, 5.0)) == pytest.approx(2 * 0.0 + 10 * 0.03 + 5 * 0.1)
    pooled = _metrics([a, b], "seed003")  # speeds 0.5, -0.5, 2; stabilities .02, .04, .06; 5 m / 40 J
    assert (pooled["speed_m_s"], pooled["stability"], pooled["energy_efficiency_m_per_j"]) == pytest.approx(
        (2.0 / 3.0, 0.04, 5.0 / 40.0))
    assert objective_value("seed003", pooled, (1.0, 0.0, 0.0)) == pytest.approx(2.0 / 3.0)
    # the other objectives ignore the weights; their metrics carry no seed 003 terms
    assert "speed_m_s" not in _metrics([a], "return")
    assert objective_value("return", m, (2.0, 10.0, 5.0)) == m["mean_return"] == 0.0


def test_ga_over_genes_suggests_valid_genes_and_resumes_from_its_record(lite3, tmp_path):
    """The GA in a ModularSpace: every design it proposes is a valid chromosome for every leg, the
    default entry is the base robot's legs; a search killed mid-evaluation resumes from its record
    with the designs an uninterrupted one evaluates; a record of another space is refused."""
    robot = lite3[1]
    space = ModularSpace.of(robot, MODULAR)
    target = space.to_unit(space.sample(np.random.default_rng(7), 1)[0])
    calls = []

    def score(genes, index):
        validate_genes(space.genes(genes), robot, MODULAR)
        return {"fitness": -float(np.sum((space.to_unit(genes) - target) ** 2))}

    def fitness(genes, index):
        calls.append(index)
        if len(calls) == 6:
            raise KeyboardInterrupt  # killed while evaluating the 6th design
        return score(genes, index)

    ga = GeneticAlgorithm(space, seed=2, population=4)
    path = tmp_path / "record.jsonl"
    with pytest.raises(KeyboardInterrupt):
        search(fitness, space, ga, 9, path)
    assert [e["index"] for e in record.load(path)] == [0, 1, 2, 3, 4]
    calls.clear()
    out = search(fitness, space, ga, 9, path)
    assert calls == [5, 6, 7, 8, 9] and out["evaluations"] == 9  # the killed one again, then the rest
    entries = record.load(path)
    straight = tmp_path / "straight.jsonl"
    search(score, space, ga, 9, straight)
    assert [e["xi"] for e in record.load(straight)] == [e["xi"] for e in entries]
    assert entries[0]["role"] == "default" and entries[0]["xi"] == list(default_genes(robot, MODULAR)[0])
    for e in entries:
        assert len(e["xi"]) == 15
        validate_genes(space.genes(e["xi"]), robot, MODULAR)
    assert len({tuple(e["xi"]) for e in entries}) == 10
    with pytest.raises(record.RecordError, match="designs of 15 entries .* not of this search's 30"):
        search(fitness, ModularSpace.of(robot, MODULAR, separate=True), ga, 9, path)


def test_bo_and_random_over_genes_propose_valid_genes(lite3):
    """The same genes for the comparison: BO (its Sobol start and a GP step) and random search
    propose chromosomes within every gene's bounds, in the space's D."""
    from design.optimizers import GPBO, RandomSearch

    robot = lite3[1]
    space = ModularSpace.of(robot, MODULAR)
    xs = space.sample(np.random.default_rng(3), 3)
    ys = -np.sum((space.to_unit(xs) - 0.3) ** 2, axis=1)
    bo = GPBO(space, seed=1, initial=2, restarts=1, raw_samples=8)
    proposed = [bo.suggest(xs[:1], ys[:1]), bo.suggest(xs, ys), RandomSearch(space, seed=1).suggest(xs, ys)]
    for v in proposed:
        assert v.shape == (15,)
        validate_genes(space.genes(v), robot, MODULAR)
    assert len({tuple(np.round(v, 9)) for v in proposed}) == len(proposed)


def _design_episodes(policy, env, seed=0, on_step=None):
    """Episodes whose speed is 10 l1 m/s (the front l1 gene of the env's genes), stability 0.5 and
    100 J each: F = 10 l1 w1 + 0.5 w2 + 0.1 l1 w3."""
    n, l1 = env.cfg.nworld, env.cfg.dr.fixed_genes[0]
    return _episodes(distance=np.full(n, 10.0 * l1), duration=np.ones(n), stability=np.full(n, 0.5),
                     energy=np.full(n, 100.0))


@pytest.fixture
def modular_policy(tmp_path, monkeypatch):
    """A copy of the walking policy whose recipe reads 5-segment modular legs (only the recipe is
    read: no world is built), with the simulator and training replaced."""
    import design.fitness

    start = tmp_path / "modular"
    shutil.copytree(WALK, start)
    header = json.loads((start / "network.json").read_text())
    header["meta"]["recipe"].update(modular_segments=5, actor_design=True)
    (start / "network.json").write_text(json.dumps(header))

    def fake_train(env, nworld, cfg, run_dir, **kw):
        shutil.copytree(start, run_dir / "checkpoint")

    _Recorder.configs = []
    monkeypatch.setattr(design.fitness, "BatchedEnv", _Recorder)
    monkeypatch.setattr(design.fitness, "run_episodes", _design_episodes)
    monkeypatch.setattr(design.fitness, "train", fake_train)
    return start


def _cli(*args) -> tuple[int, str, str]:
    from cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(args))
    return status, out.getvalue(), err.getvalue()


def test_cli_search_over_genes_scores_seed003_f_on_fractal_terrain(modular_policy, lite3, tmp_path):
    """`cli search --optimizer ga --objective seed003` of a modular policy: the space is its genes,
    each design fine-tuned and scored on the fractal heightfields in one env holding its genes,
    the fitness F with the flags' weights; a rerun with a larger budget extends the record, one
    with other weights is refused; the best design is a design file `cli export` reads."""
    from physics.modular import load_design

    out = tmp_path / "search"
    flags = ["search", "--task", "walk", "--checkpoint", str(modular_policy), "--optimizer", "ga", "--objective",
             "seed003", "--speed-weight", "1", "--stability-weight", "0.5", "--efficiency-weight", "2",
             "--finetune-iterations", "1", "--finetune-nworld", "4", "--confirm-episodes", "0", "--out", str(out)]
    status, stdout, err = _cli(*flags, "--budget", "3")
    assert status == 0, err[-2000:]
    entries = record.load(out / "record.jsonl")
    assert [e["role"] for e in entries] == ["default", "search", "search", "search"]
    space = ModularSpace.of(lite3[1], MODULAR)
    assert len(_Recorder.configs) == 4  # one env per design: the fine-tune's scores it
    for e, env in zip(entries, _Recorder.configs):
        genes = space.genes(e["xi"])
        validate_genes(genes, lite3[1], MODULAR)
        assert env.modular == MODULAR and env.dr.mode == "none" and env.dr.fixed_genes == pytest.approx(genes.ravel())
        assert env.terrain_levels == (1, 2) and env.difficulty == 1.0  # fractal noise, both heightfields
        l1 = e["xi"][0]
        assert e["fitness"] == pytest.approx(10 * l1 * 1 + 0.5 * 0.5 + 0.1 * l1 * 2)
        assert e["metrics"]["speed_m_s"] == pytest.approx(10 * l1) and e["condition"]["terrain"] == "fractal"
    assert entries[0]["xi"] == list(space.default)
    final = json.loads(stdout.splitlines()[-1])
    best = max(entries[1:], key=lambda e: e["fitness"])
    assert final["best_xi"] == best["xi"] and final["best_speed_m_s"] == pytest.approx(10 * best["xi"][0])
    genes, cfg = load_design(final["best_design"])
    np.testing.assert_allclose(genes, space.genes(best["xi"]))
    assert cfg.thigh_segments == 2 and dataclasses.replace(cfg, n_thigh=None) == MODULAR
    identity = json.loads((out / "search.json").read_text())
    assert identity["weights"] == [1.0, 0.5, 2.0] and len(identity["space"]["genes"]) == 15

    _Recorder.configs.clear()
    status, _, err = _cli(*flags, "--budget", "4")
    assert status == 0, err[-2000:]
    assert len(record.load(out / "record.jsonl")) == 5 and len(_Recorder.configs) == 1  # only the new design
    before = (out / "record.jsonl").read_text()
    status, _, err = _cli(*[f if f != "0.5" else "0.7" for f in flags], "--budget", "4")
    assert status == 2 and "weights: [1.0, 0.5, 2.0] -> [1.0, 0.7, 2.0]" in err
    assert (out / "record.jsonl").read_text() == before


def test_what_a_search_over_genes_does_not_support_is_refused(modular_policy, tmp_path):
    base = ["--task", "walk", "--out", str(tmp_path / "s"), "--budget", "1"]
    cases = [
        (["search", "--checkpoint", str(modular_policy), "--grid", "3", *base], "whose 15 genes a grid cannot cover"),
        (["search", "--checkpoint", WALK, "--separate-pairs", *base],
         "separate pairs are a search over modular-leg genes"),
        (["search", "--checkpoint", WALK, "--speed-weight", "2", *base], "objective 'return' has none"),
        (["search", "--checkpoint", str(modular_policy), "--objective", "seed003", "--terrain", "lava", *base],
         "terrain 'lava' is not a ground of the 'rough' layout"),
        (["finetune", "--checkpoint", str(modular_policy), "--genes", "0.1,0.0", "--out", str(tmp_path / "f")],
         r"15 genes \[l1, theta1, k1, ...\] for every leg or 30 front then hind, got shape \(2,\)"),
        (["finetune", "--checkpoint", str(modular_policy), "--xi", "1,1,1,1", "--out", str(tmp_path / "f")],
         "4 numbers are leg scales xi"),
        (["finetune", "--checkpoint", str(modular_policy), "--out", str(tmp_path / "f")], "give one of --xi"),
        (["eval", "--checkpoint", str(modular_policy), "--genes", "0.1", "--table"], "--table of a modular-leg design"),
    ]
    for args, message in cases:
        status, _, err = _cli(*args)
        assert status == 2 and len(err.splitlines()) == 1, (args, err[-2000:])
        assert re.search(message, err), (args, err)
    assert not (tmp_path / "f").exists()
