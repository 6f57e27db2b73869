"""Parallel search: batch BO, rounds that a rerun proposes again, Ray tasks recorded exactly once."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import test_design
from test_design import _peak

from design import record
from design.optimizers import GPBO, MIN_UNIT_DISTANCE, GeneticAlgorithm, GridSearch, RandomSearch, _distinct
from design.search import search
from design.space import DesignSpace

SPACE = DesignSpace()


def _searched(path):
    return [e for e in record.load(path) if e["role"] == "search"]


def _bo():
    return GPBO(SPACE, seed=0, initial=2, restarts=2, raw_samples=32)  # round 0 from Sobol, then the GP


def test_batch_bo_proposes_q_distinct_designs_inside_the_box():
    xs = SPACE.sample(np.random.default_rng(0), 6)
    ys = np.array([_peak(x) for x in xs])
    known = (np.ones((1, 4)), np.array([_peak(np.ones(4))]))
    batch = _bo().suggest_batch(xs, ys, 3, known)
    assert batch.shape == (3, 4)
    unit = SPACE.to_unit(batch)
    assert np.all((unit >= 0) & (unit <= 1))
    seen = np.concatenate([SPACE.to_unit(xs), SPACE.to_unit(known[0]), unit])
    gaps = np.linalg.norm(seen[:, None] - seen[None], axis=-1)[np.triu_indices(len(seen), 1)]
    assert gaps.min() >= MIN_UNIT_DISTANCE  # no batch-mate repeats another or an evaluated design
    # a batch landing twice on one corner (and on a seen design) is made distinct, reproducibly
    corner = np.array([[1.0, 0.0, 1.0, 1.0], [1.0, 0.0, 1.0, 1.0], [0.5, 0.5, 0.5, 0.5]])
    fixed = _distinct(corner, corner[2:], np.random.default_rng(1))
    np.testing.assert_array_equal(fixed[0], corner[0])
    assert np.linalg.norm(fixed[1] - fixed[0]) > MIN_UNIT_DISTANCE and np.all((fixed >= 0) & (fixed <= 1))
    assert np.linalg.norm(fixed[2] - corner[2]) > MIN_UNIT_DISTANCE
    np.testing.assert_array_equal(fixed, _distinct(corner, corner[2:], np.random.default_rng(1)))


def test_other_optimizers_batch_their_next_suggestions():
    """Random and grid: a batch of q is their next q sequential suggestions; GA: the next children
    of the generation, fewer at its end."""
    xs = SPACE.sample(np.random.default_rng(0), 5)
    ys = np.array([_peak(x) for x in xs])
    for opt in (RandomSearch(SPACE, seed=2), GridSearch(SPACE, levels=2, seed=2)):
        after = [opt.suggest(np.zeros((n, 4)), np.zeros(n)) for n in range(5, 8)]
        np.testing.assert_array_equal(opt.suggest_batch(xs, ys, 3), np.stack(after))
    ga = GeneticAlgorithm(SPACE, seed=2, population=4)
    np.testing.assert_array_equal(ga.suggest_batch(xs, ys, 3), ga.generation(xs, ys, 1)[1:4])
    assert len(ga.suggest_batch(xs[:3], ys[:3], 3)) == 1  # the rest of generation 0


def test_an_interrupted_ga_round_is_finished_by_the_rerun(tmp_path):
    """In-process rounds of a GA (rounds cut at generation ends): a fitness interrupted in a round
    and a rerun give the record of an uninterrupted search, only the missing slots evaluated."""
    calls = []

    def fitness(xi, index):
        calls.append(index)
        if len(calls) == 7:
            raise KeyboardInterrupt  # the 7th evaluation: slot 1 of round 2
        return {"fitness": _peak(xi)}

    ga = GeneticAlgorithm(SPACE, seed=4, population=4)
    with pytest.raises(KeyboardInterrupt):
        search(fitness, SPACE, ga, 9, tmp_path / "killed.jsonl", parallel=3)
    assert [(e["round"], e["slot"], e["batch"]) for e in _searched(tmp_path / "killed.jsonl")] == [
        (0, 0, 3), (0, 1, 3), (0, 2, 3), (1, 0, 1), (2, 0, 3)]  # generations of 4 in rounds of <= 3
    calls.clear()
    search(fitness, SPACE, ga, 9, tmp_path / "killed.jsonl", parallel=3)
    search(lambda xi, i: {"fitness": _peak(xi)}, SPACE, ga, 9, tmp_path / "straight.jsonl", parallel=3)
    resumed, straight = record.load(tmp_path / "killed.jsonl"), record.load(tmp_path / "straight.jsonl")
    keys = ("index", "role", "xi", "fitness", "round", "slot", "batch")
    assert [{k: e.get(k) for k in keys} for e in resumed] == [{k: e.get(k) for k in keys} for e in straight]
    assert calls == [6, 7, 8, 9]  # the interrupted slot again, then the rest: none twice


@pytest.fixture(scope="module")
def cluster():
    """A local Ray cluster of 2 workers; they get this module and _peak's by value (tests/ is
    not on their path)."""
    import ray

    from design.parallel import ray_cluster

    for module in (sys.modules[__name__], test_design):
        ray.cloudpickle.register_pickle_by_value(module)
    with ray_cluster(num_cpus=2):
        yield


def test_ray_search_records_each_design_once(cluster, tmp_path):
    from design.parallel import ray_map

    def fitness(xi, index):
        return {"fitness": _peak(xi), "pid": os.getpid()}

    out = search(fitness, SPACE, _bo(), 4, tmp_path / "record.jsonl", parallel=2, mapper=ray_map)
    entries = record.load(tmp_path / "record.jsonl")
    assert [e["role"] for e in entries] == ["default"] + ["search"] * 4 and out["evaluations"] == 4
    assert sorted(e["index"] for e in entries) == list(range(5))
    assert sorted((e["round"], e["slot"]) for e in entries[1:]) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert len({tuple(e["xi"]) for e in entries}) == 5  # distinct designs, the default among them
    assert all(e["pid"] != os.getpid() for e in entries)  # evaluated by Ray workers, not here


def test_a_worker_killed_mid_evaluation_is_retried_and_recorded_once(cluster, tmp_path):
    from design.parallel import ray_map

    def fitness(xi, index):
        (tmp_path / f"attempt_{index}_{len(list(tmp_path.glob(f'attempt_{index}_*')))}").touch()
        if index == 2 and not (tmp_path / "killed").exists():
            (tmp_path / "killed").touch()
            os._exit(1)  # the worker process dies mid-evaluation
        return {"fitness": _peak(xi)}

    search(fitness, SPACE, RandomSearch(SPACE, seed=3), 4, tmp_path / "record.jsonl", parallel=2, mapper=ray_map)
    entries = record.load(tmp_path / "record.jsonl")
    assert (tmp_path / "killed").exists() and len(list(tmp_path.glob("attempt_2_*"))) == 2  # ran again
    assert sorted(e["index"] for e in entries) == list(range(5))  # once each, none lost
    straight = tmp_path / "straight.jsonl"
    search(lambda xi, i: {"fitness": _peak(xi)}, SPACE, RandomSearch(SPACE, seed=3), 4, straight, parallel=2)
    assert sorted(map(tuple, (e["xi"] for e in entries))) == sorted(map(tuple, (e["xi"] for e in record.load(straight))))


def test_a_killed_driver_resumes_its_round_with_the_same_designs(cluster, tmp_path):
    """The driver stops after 3 of 4 results (mid round 1 of batch BO); the rerun proposes round 1
    again from the record, evaluates only its missing slot, and ends with an uninterrupted
    search's evaluations."""
    from design.parallel import ray_map

    def fitness_of(run):
        def fitness(xi, index):
            (tmp_path / f"call_{run}_{index}").touch()
            return {"fitness": _peak(xi)}
        return fitness

    def stop_after_3(count, entry, summary):
        if count == 3:
            raise KeyboardInterrupt

    path = tmp_path / "record.jsonl"
    with pytest.raises(KeyboardInterrupt):
        search(fitness_of("killed"), SPACE, _bo(), 4, path, parallel=2, mapper=ray_map, progress=stop_after_3)
    assert len(_searched(path)) == 3
    missing = ({3, 4} - {e["index"] for e in _searched(path)}).pop()
    search(fitness_of("rerun"), SPACE, _bo(), 4, path, parallel=2, mapper=ray_map)
    assert sorted(p.name for p in tmp_path.glob("call_rerun_*")) == [f"call_rerun_{missing}"]
    straight = tmp_path / "straight.jsonl"
    search(fitness_of("straight"), SPACE, _bo(), 4, straight, parallel=2, mapper=ray_map)

    def evaluations(p):
        return sorted((e["index"], e.get("round"), e.get("slot"), tuple(e["xi"]), e["fitness"]) for e in record.load(p))

    assert evaluations(path) == evaluations(straight)


def test_a_sequential_search_does_not_import_ray(tmp_path):
    code = f"""
import sys
import cli.main, design.run
from design.optimizers import GridSearch
from design.search import search
from design.space import DesignSpace
from design import record
search(lambda xi, i: {{"fitness": float(xi.sum())}}, DesignSpace(), GridSearch(DesignSpace()), 3, {str(tmp_path / 'r.jsonl')!r})
assert "ray" not in sys.modules, "ray imported"
assert all("round" not in e for e in record.load({str(tmp_path / 'r.jsonl')!r}))
"""
    run = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=300,
                         cwd=Path(__file__).parents[1])
    assert run.returncode == 0, run.stderr[-2000:]


@pytest.mark.parametrize("flags, message", [
    (["--parallel", "0"], "error: parallel must be at least 1 (designs evaluated at once), got 0"),
    (["--ray", "HEAD:6379"], "error: a Ray cluster (HEAD:6379) needs parallel 2 or more"),
])
def test_cli_search_refuses_bad_parallel_flags(tmp_path, capsys, flags, message):
    from cli.main import main

    assert main(["search", "--out", str(tmp_path / "s"), *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1
    assert not (tmp_path / "s").exists()  # refused before any work
