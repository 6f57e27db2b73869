"""Design space, GP posterior, BO vs random, the durable record and the search loop."""

import json

import numpy as np
import pytest

from design import record
from design.optimizers import GPBO, GridSearch, RandomSearch, fit_gp, make
from design.search import search
from design.space import DesignSpace, crural_index
from physics.robot import DesignError


def test_space_bounds_grid_and_crural_index():
    space = DesignSpace()
    assert space.grid(3).shape == (81, 4)
    np.testing.assert_allclose(space.from_unit(space.to_unit([0.7, 1.0, 1.3, 1.1])), [0.7, 1.0, 1.3, 1.1])
    np.testing.assert_allclose(crural_index([1, 1, 1, 1]), [105.0, 105.0])
    np.testing.assert_allclose(crural_index([1.0, 1.2, 0.8, 1.0]), [126.0, 131.25])
    with pytest.raises(DesignError, match="inverted bounds for hind_thigh"):
        DesignSpace(low=(0.6, 0.6, 1.2, 0.6), high=(1.4, 1.4, 0.9, 1.4))
    with pytest.raises(DesignError, match="leave"):
        DesignSpace(low=(0.5, 0.6, 0.6, 0.6))
    with pytest.raises(KeyError, match="known"):
        make("annealing", space, 0)


def test_gp_posterior_on_a_1d_toy_against_the_closed_form():
    """Posterior mean/variance of the fitted GP equal m + k*^T (K + s2 I)^-1 (y - m) computed by
    hand with the GP's own fitted hyperparameters (Matern-5/2, standardised outcomes)."""
    import torch

    x = np.array([[0.1], [0.4], [0.7], [0.9]])
    y = np.sin(6 * x[:, 0])
    model = fit_gp(x, y)
    ls = float(model.covar_module.base_kernel.lengthscale.detach().reshape(-1)[0])
    out = float(model.covar_module.outputscale.detach())
    noise = float(model.likelihood.noise.detach().reshape(-1)[0])
    const = float(model.mean_module.constant.detach())  # learned prior mean (standardised units)

    def matern52(a, b):
        r = np.abs(a[:, None, 0] - b[None, :, 0]) / ls
        return out * (1 + np.sqrt(5) * r + 5 * r**2 / 3) * np.exp(-np.sqrt(5) * r)

    mu, sd = y.mean(), y.std(ddof=1)
    z = (y - mu) / sd
    q = np.array([[0.55]])
    k_inv = np.linalg.inv(matern52(x, x) + noise * np.eye(4))
    mean = const + matern52(q, x) @ k_inv @ (z - const)
    var = matern52(q, q) - matern52(q, x) @ k_inv @ matern52(x, q)
    post = model.posterior(torch.tensor(q, dtype=torch.float64))
    assert float(post.mean) == pytest.approx(mu + sd * mean[0], rel=1e-4)
    assert float(post.variance) == pytest.approx(sd**2 * var[0, 0], rel=1e-3)
    # and it interpolates the data where the noise is small
    assert float(model.posterior(torch.tensor(x[1:2], dtype=torch.float64)).mean) == pytest.approx(y[1], abs=0.1)


def _peak(xi):
    """Synthetic fitness with its maximum 0 at (1.25, 0.7, 1.2, 1.1)."""
    return -float(np.sum(((np.asarray(xi) - np.array([1.25, 0.7, 1.2, 1.1])) / 0.4) ** 2))


def test_bo_beats_random_search(tmp_path):
    space = DesignSpace()
    budget, gaps = 16, []
    for seed in range(4):
        results = {}
        for name, opt in {"bo": GPBO(space, seed=seed, restarts=2, raw_samples=64), "random": RandomSearch(space, seed=seed)}.items():
            out = search(lambda xi, i: {"fitness": _peak(xi)}, space, opt, budget, tmp_path / f"{name}{seed}.jsonl", with_default=False)
            results[name] = out["best_fitness"]
        gaps.append(results["bo"] - results["random"])
    assert np.mean(gaps) > 0.3, gaps  # BO's best is closer to the optimum 0 ...
    assert sum(g > 0 for g in gaps) >= 3, gaps  # ... for most seeds


def test_record_append_and_resume_after_a_kill(tmp_path):
    path = tmp_path / "record.jsonl"
    space = DesignSpace()
    calls = []

    def fitness(xi, index):
        calls.append(index)
        if len(calls) == 4:
            raise KeyboardInterrupt  # killed while evaluating the 4th design
        return {"fitness": _peak(xi), "seed": index}

    with pytest.raises(KeyboardInterrupt):
        search(fitness, space, RandomSearch(space, seed=1), 6, path)
    assert [e["index"] for e in record.load(path)] == [0, 1, 2]  # default + 2 searched, all kept
    with open(path, "a") as f:
        f.write('{"index": 3, "xi": [1, 1')  # a write cut short by the kill
    out = search(fitness, space, RandomSearch(space, seed=1), 6, path)
    entries = record.load(path)
    assert [e["index"] for e in entries] == list(range(7)) and out["evaluations"] == 6
    assert sum(e["role"] == "default" for e in entries) == 1
    # the resumed search proposes what an uninterrupted one would have
    straight = tmp_path / "straight.jsonl"
    search(lambda xi, i: {"fitness": _peak(xi)}, space, RandomSearch(space, seed=1), 6, straight)
    assert [e["xi"] for e in record.load(straight)] == [e["xi"] for e in entries]


def test_bad_input_loses_no_record(tmp_path):
    path = tmp_path / "record.jsonl"
    space = DesignSpace()
    search(lambda xi, i: {"fitness": 1.0}, space, GridSearch(space, seed=0), 2, path)
    before = path.read_text()
    with pytest.raises(DesignError, match="budget must be at least 1"):
        search(lambda xi, i: {"fitness": 1.0}, space, GridSearch(space), 0, path)
    lines = before.splitlines()
    path.write_text(lines[0] + "\n" + "{not json}\n" + "\n".join(lines[1:]) + "\n")
    corrupt = path.read_text()
    with pytest.raises(record.RecordError, match="line 2 is corrupt"):
        search(lambda xi, i: {"fitness": 1.0}, space, GridSearch(space), 3, path)
    assert path.read_text() == corrupt
    path.write_text(before + json.dumps({"index": 9, "xi": [1, 1, 1, 1]}) + "\n")
    with pytest.raises(record.RecordError, match="lacks"):
        record.load(path)


def test_rerun_with_other_settings_is_refused(tmp_path):
    """The record of a search holds one fitness definition: a rerun into the same folder with
    another fine-tune budget or gap stops before any work and leaves the folder as it was."""
    from design.run import SearchConfig, _check_same_search, run_search

    cfg = SearchConfig(out=tmp_path, checkpoint="assets/policies/walk-pretrained", budget=3)
    _check_same_search(cfg, tmp_path / "search.json")
    (tmp_path / "record.jsonl").write_text(json.dumps({"index": 0, "role": "default", "xi": [1, 1, 1, 1], "fitness": 2.0}) + "\n")
    before = {p.name: p.read_text() for p in tmp_path.iterdir()}
    other = SearchConfig(out=tmp_path, checkpoint="assets/policies/walk-pretrained", budget=3, finetune_iterations=7)
    with pytest.raises(DesignError, match="finetune_iterations: 5 -> 7"):
        run_search(other)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == before


def test_rerun_is_refused_for_another_checkpoint_content_or_condition(tmp_path):
    """A search's identity is its starting policy's content (not its path), task, objective and
    scoring condition: the same folder with retrained weights at the same path, another command
    or an old search.json that did not record them is refused before any work."""
    import dataclasses
    import shutil

    from design.run import SearchConfig, _check_same_search, run_search

    start = tmp_path / "policy"
    shutil.copytree("assets/policies/jump-pretrained", start)
    out = tmp_path / "search"
    out.mkdir()
    cfg = SearchConfig(out=out, checkpoint=str(start), budget=3)
    _check_same_search(cfg, out / "search.json")
    stored = json.loads((out / "search.json").read_text())
    assert stored["condition"]["command_vx"] is None and stored["condition"]["obstacle_size"] == 0.6
    assert stored["condition"]["commands"]["vx"] == [0.8, 1.5]  # the fine-tune's training range, stated
    _check_same_search(dataclasses.replace(cfg, budget=9, confirm_episodes=7), out / "search.json")  # extends it
    faster = dataclasses.replace(cfg, condition=dataclasses.replace(cfg.condition, command_vx=1.0))
    with pytest.raises(DesignError, match="condition: "):
        run_search(faster)
    header = json.loads((start / "network.json").read_text())
    header["meta"]["final_learning_rate"] = 1e-4  # retrained in place: same path, other content
    (start / "network.json").write_text(json.dumps(header))
    with pytest.raises(DesignError, match="checkpoint_sha256: "):
        run_search(cfg)
    (out / "search.json").write_text(json.dumps({"task": "long_jump", "checkpoint": str(start)}))  # an older version's
    with pytest.raises(DesignError, match="recorded before its starting checkpoint's content"):
        run_search(cfg)


def test_ga_operators_elitism_and_that_it_climbs():
    """Seed 003's GA: crossover genes come from the two parents, mutation has the stated std,
    the elite survive as parents, a generation depends only on the history before it, and the
    population's fitness rises on a smooth peak (beating its random first generation)."""
    from design.optimizers import GeneticAlgorithm

    space = DesignSpace()
    ga = GeneticAlgorithm(space, seed=3, population=8, mutation=0.0, crossover=1.0)
    xs = space.sample(np.random.default_rng(0), 8)
    ys = np.array([_peak(x) for x in xs])
    children = space.to_unit(ga.generation(xs, ys, 1))
    parents = space.to_unit(xs)
    for child in children:  # each gene is some parent's gene (no mutation)
        assert all(np.any(np.isclose(parents[:, j], child[j])) for j in range(4))
    mutated = GeneticAlgorithm(space, seed=3, population=400, mutation=0.1, crossover=0.0, tournament=1)
    middle = np.ones((400, 4))  # every parent the middle of the range: unit 0.5, far from the clip
    kids = space.to_unit(mutated.generation(middle, np.zeros(400), 1))
    assert abs(np.std(kids - 0.5) - 0.1) < 0.01 and abs(np.mean(kids - 0.5)) < 0.01
    # the same history, the same suggestion (a resumed search); the next generation needs only the past
    full = GeneticAlgorithm(space, seed=5)
    hist_x = space.sample(np.random.default_rng(2), 11)
    hist_y = np.array([_peak(x) for x in hist_x])
    np.testing.assert_array_equal(full.suggest(hist_x, hist_y), full.suggest(hist_x.copy(), hist_y.copy()))
    np.testing.assert_array_equal(full.generation(hist_x, hist_y, 1), full.generation(hist_x[:8], hist_y[:8], 1))
    # it climbs: 6 generations of 8
    xs, ys = np.zeros((0, 4)), np.zeros(0)
    for _ in range(48):
        x = full.suggest(xs, ys)
        xs, ys = np.vstack([xs, x]), np.append(ys, _peak(x))
    means = ys.reshape(6, 8).mean(axis=1)
    assert means[-1] > means[0] + 0.2 and ys[-8:].max() >= ys[:8].max()


def test_crural_index_uses_the_robots_own_segment_lengths():
    from design.space import segment_lengths

    assert segment_lengths("lite3") == ((0.2, 0.2), (0.21, 0.21))
    thigh, shank = segment_lengths("anymal_like")  # thigh = shank = 0.35 m (seed 002)
    np.testing.assert_allclose(crural_index([1, 1, 1, 1], thigh, shank), [100.0, 100.0])
    np.testing.assert_allclose(crural_index([1.0, 1.2, 0.8, 1.0], (0.2, 0.25), (0.21, 0.2)), [126.0, 100.0])


def test_jump_searches_start_from_the_skill_teachers(tmp_path):
    from design.run import SearchConfig

    assert SearchConfig(task="high_jump", out=tmp_path).validate().checkpoint == "assets/policies/climb-teacher"
    assert SearchConfig(task="long_jump", out=tmp_path).validate().checkpoint == "assets/policies/leap-teacher"
    assert SearchConfig(task="multi", out=tmp_path).validate().checkpoint == "assets/policies/jump-pretrained"
    given = "assets/policies/walk-pretrained"
    assert SearchConfig(task="high_jump", out=tmp_path, checkpoint=given).validate().checkpoint == given


def test_finetune_folder_written_before_a_recipe_field_still_resumes(tmp_path):
    """A fine-tune folder recorded before Recipe had `reward` / `action_space` reads them as their
    defaults (learning.recipes.with_defaults): resumed; a stored other value is still refused."""
    from design.fitness import check_finetune_folder, finetune_identity
    from learning.recipes import Recipe, finetune_recipe

    identity = finetune_identity(finetune_recipe(Recipe(), (1.2, 0.8, 1.1, 0.9), 8, 3), "assets/policies/walk-pretrained")
    old = {k: v for k, v in identity["recipe"].items() if k not in ("reward", "action_space")}
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"finetune_of": {**identity, "recipe": old}}))
    check_finetune_folder(tmp_path, identity)
    config.write_text(json.dumps({"finetune_of": {**identity, "recipe": {**old, "reward": "seed002"}}}))
    with pytest.raises(DesignError, match="other settings \\(reward: seed002 -> task\\)"):
        check_finetune_folder(tmp_path, identity)
