"""The env over modular-leg worlds (EnvConfig.modular, seed 003): designs are genes (6N,), drawn
under the design DR within their bounds; the simulator holds each world's genes; the `design`
group is the genes normalised to [-1, 1], the privileged group their effective xi; `cli pretrain
--modular-segments` trains across them. The N = 5 structure and solver options of
tests/test_modular_sim.py, so the simulator compiles nothing new."""

import contextlib
import dataclasses
import io
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from physics import episode
from physics.env import BatchedEnv
from physics.env_config import DomainRandomization, EnvConfig
from physics.env_state import GeneLayout, Statics, design_xi
from physics.mjcf import SimOptions
from physics.modular import (
    ModularConfig,
    base_lengths,
    default_genes,
    effective_xi,
    gene_bounds,
    modular_robot,
    normalised_genes,
    passive_joints,
    validate_genes,
)
from physics.penetration import BodyPoints
from physics.rewards import RewardScales
from physics.robot import DesignError
from physics.scene import SceneConfig
from physics.world import world_model

MODULAR = ModularConfig(n_segments=5)  # tests/test_modular_sim.py's legs
CONVERGED = SimOptions(solver="newton", iterations=50, ls_iterations=50)  # and its solver: the same kernels
D = 30
N = 4
STEPS = 5  # the episode's length: every world resets at step 5, drawing new genes


def _config(**kw) -> EnvConfig:
    return EnvConfig(nworld=N, nshards=2, scene=SceneConfig(layout="flat"), options=CONVERGED, modular=MODULAR,
                     episode_s=STEPS * 0.02, **kw)


@pytest.fixture(scope="module")
def env():
    with BatchedEnv(_config()) as e:
        yield e


def _flat_bounds(robot) -> np.ndarray:
    return gene_bounds(robot, MODULAR).reshape(2, -1)  # (2, D) low, high; front then hind


def _statics(robot) -> Statics:
    """Statics for the pure design functions (only `genes` is read by them)."""
    zeros = jnp.zeros(12)
    return Statics(zeros, zeros.astype(int), zeros.astype(int), jnp.zeros(4), BodyPoints.none(),
                   GeneLayout.of(robot, MODULAR))


def _check_sim_holds(env, genes: np.ndarray) -> None:
    """Each world's passive hinges have exactly its genes' stiffnesses (per-world jnt_stiffness)."""
    template = world_model(env.world, env.sim.nominal, genes[0])
    n_t = MODULAR.thigh_segments
    names = passive_joints(MODULAR)
    ids = np.array([template.joint(j).id for j in names])
    for i, row in enumerate(genes):
        rows = row.reshape(2, -1, 3)  # (front | hind, segment, (l, theta, k))
        expected = [rows[0 if j[0] == "F" else 1, int(j[-1]) + (n_t if "_shank_" in j else 0), 2] for j in names]
        np.testing.assert_allclose(env.sim.get_fields(i)["jnt_stiffness"][ids], expected, rtol=1e-6,
                                   err_msg=f"world {i}")


def _check_observations(env, state) -> None:
    """The design group is the normalised genes; the privileged group the effective xi (the one
    modular_robot gives the PD gains) and eta of it."""
    robot = env.sim.nominal
    genes = np.asarray(state.xi, float)
    obs = {k: np.asarray(v) for k, v in env.observe(state).items()}
    assert {k: v.shape for k, v in obs.items()} == {k: (N, d) for k, d in env.obs_dims.items()}
    assert env.obs_dims["design"] == D
    low, high = _flat_bounds(robot)
    np.testing.assert_allclose(obs["design"], 2 * (genes - low) / (high - low) - 1, atol=2e-5)  # by hand
    np.testing.assert_allclose(normalised_genes(genes, np.stack([low, high])), obs["design"], atol=2e-5)
    assert obs["design"].min() >= -1.0 and obs["design"].max() <= 1.0
    xi = np.array([np.asarray(modular_robot(robot, g.reshape(2, -1), MODULAR)[0].xi) / np.asarray(robot.xi)
                   for g in genes])
    assert not np.allclose(xi, 1.0)  # the lengths differ from the base robot's
    np.testing.assert_allclose(obs["privileged"][:, 4:8], xi, rtol=1e-5)
    c = env.world.robot.eta_coeffs
    np.testing.assert_allclose(obs["privileged"][:, 9:13], ((c[0] * xi + c[1]) * xi + c[2]) * xi + c[3], rtol=1e-4)


def test_spatial_dr_draws_genes_per_world_that_the_sim_holds_and_observes(env):
    """Reset: every world its own genes within gene_bounds, the simulator's stiffnesses are theirs,
    the observations read them; after STEPS steps every world's episode ends and new genes are
    drawn, which the simulator then holds."""
    robot = env.sim.nominal
    low, high = _flat_bounds(robot)
    state = env.reset(jax.random.PRNGKey(0))
    genes = np.asarray(state.xi, float)
    assert genes.shape == (N, D) and np.asarray(state.shared_xi).shape == (D,)
    assert (genes >= low).all() and (genes <= high).all()
    for g in genes:
        validate_genes(g.reshape(2, -1), robot, MODULAR)  # the float32 genes stay in bounds
    assert len({tuple(row) for row in genes.round(6)}) == N
    assert genes[:, 2::3].std(axis=0).min() > 10.0  # stiffness spread over worlds, each gene on its own
    assert (genes[:, 1::3] < 0).any() and (genes[:, 1::3] > 0).any()  # bends both ways
    _check_sim_holds(env, genes)
    _check_observations(env, state)

    for step in range(STEPS):
        state = env.step(state, np.zeros((N, 12), np.float32))
        assert np.isfinite(np.asarray(state.reward)).all()
        if step < STEPS - 1:
            np.testing.assert_array_equal(np.asarray(state.xi), genes.astype(np.float32))
    assert (np.asarray(state.step) == 0).all() and (np.asarray(state.last_length) == STEPS).all()  # all reset
    after = np.asarray(state.xi, float)
    assert not np.isclose(after, genes).all(axis=1).any()  # every world redrew its genes
    _check_sim_holds(env, after)
    _check_observations(env, state)


def test_design_modes_mirror_those_of_xi(lite3):
    """Temporal: one shared genes vector in every world; none: the base legs, fixed_genes, or
    designs[i % len]; a design at a bound stays within it in float32 (the simulator's check)."""
    robot = lite3[1]
    st = _statics(robot)
    low, high = _flat_bounds(robot)
    key = jax.random.PRNGKey(3)

    def draw(**dr):
        c = _config(dr=DomainRandomization(**dr))
        shared = episode.shared_design(c, st, key)
        return np.asarray(shared, float), np.asarray(episode.sample_designs(c, st, jax.random.PRNGKey(4), 5, shared), float)

    shared, temporal = draw(mode="temporal")
    assert shared.shape == (D,) and (shared >= low).all() and (shared <= high).all()
    np.testing.assert_array_equal(temporal, np.broadcast_to(shared, (5, D)))
    _, nominal = draw(mode="none")
    np.testing.assert_allclose(nominal, np.broadcast_to(default_genes(robot, MODULAR).ravel(), (5, D)), rtol=1e-6)
    edge = high.copy()  # every gene at its upper bound: theta 0.3 rounds up in float32
    _, fixed = draw(mode="none", fixed_genes=tuple(edge))
    assert (fixed <= high).all() and np.allclose(fixed, edge, rtol=1e-6)
    validate_genes(fixed[0].reshape(2, -1), robot, MODULAR)
    designs = (tuple(low), tuple(nominal[0]))
    _, side_by_side = draw(mode="none", designs=designs)
    np.testing.assert_allclose(side_by_side, np.array(designs)[np.arange(5) % 2], rtol=1e-6)
    assert (side_by_side >= low).all()
    _, spatial = draw(mode="spatial")
    assert (spatial >= low).all() and (spatial <= high).all() and len({tuple(r) for r in spatial}) == 5


def test_effective_xi_is_modular_robots_in_numpy_and_jax(lite3):
    """One definition: modular_robot's xi (the PD gains') and the env's jnp effective xi agree."""
    robot = lite3[1]
    rng = np.random.default_rng(0)
    low, high = _flat_bounds(robot)
    genes = rng.uniform(low, high, (3, D))
    expected = np.array([np.asarray(modular_robot(robot, g.reshape(2, -1), MODULAR)[0].xi) / np.asarray(robot.xi)
                         for g in genes])
    lengths, n_t = base_lengths(robot), MODULAR.thigh_segments
    np.testing.assert_allclose(effective_xi(genes, lengths, n_t), expected, rtol=1e-12)
    np.testing.assert_allclose(design_xi(_statics(robot), jnp.asarray(genes, jnp.float32)), expected, rtol=1e-5)
    front_thigh = genes[:, 0:3 * n_t:3].sum(axis=1) / lengths[0, 0]  # by hand: front l1 + l2 over the base thigh
    np.testing.assert_allclose(expected[:, 0], front_thigh, rtol=1e-12)
    np.testing.assert_allclose(effective_xi(default_genes(robot, MODULAR).ravel(), lengths, n_t), np.ones(4), rtol=1e-12)


def test_what_modular_worlds_do_not_support_is_refused_before_a_sim_starts(lite3):
    bad = default_genes(lite3[1], MODULAR).ravel()
    bad[2] = 1e4  # front k1 far above the stiffness bound
    with pytest.raises(ValueError, match="cannot use action space 'ftg'"):
        BatchedEnv(_config(action_space="ftg"))
    with pytest.raises(ValueError, match="penetration terms"):
        BatchedEnv(_config(rewards=RewardScales(penetrate_depth=-1e-2)))
    with pytest.raises(ValueError, match="must be 30 genes"):
        BatchedEnv(_config(dr=DomainRandomization(mode="none", designs=((1.0,) * 4,))))
    with pytest.raises(DesignError, match="front k1"):
        BatchedEnv(_config(dr=DomainRandomization(mode="none", fixed_genes=tuple(bad))))
    with pytest.raises(ValueError, match="fixed_genes is the design of modular worlds"):
        BatchedEnv(dataclasses.replace(_config(dr=DomainRandomization(fixed_genes=(0.0,) * D)), modular=None))


def test_recipe_fields():
    from learning.recipes import Recipe, env_config

    assert Recipe.from_record({"task": "walk"}).modular_segments is None  # recorded before the fields
    assert env_config(Recipe()).modular is None
    r = Recipe(layout="flat", modular_segments=5)
    assert env_config(r).modular == MODULAR
    assert env_config(Recipe(modular_segments=6, modular_thigh=2)).modular == ModularConfig(n_segments=6, n_thigh=2)
    for bad, match in (({"action_space": "ftg"}, "action space 'ftg'"), ({"algo": "maml"}, "algo 'maml'"),
                       ({"task": "climb", "soft": True}, "soft dynamics")):
        with pytest.raises(ValueError, match=match):
            dataclasses.replace(r, **bad).validate()
    with pytest.raises(DesignError, match="5 to 10 segments"):
        Recipe(modular_segments=4).validate()
    with pytest.raises(DesignError, match="needs modular_segments"):
        Recipe(modular_thigh=2).validate()


def _cli(*args) -> tuple[int, str]:
    from cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(args))
    return status, err.getvalue()


def test_cli_pretrain_across_modular_designs(tmp_path, lite3):
    """`cli pretrain --modular-segments 5`: one iteration, a checkpoint of a design-conditioned
    policy reading the 30 normalised genes; its recipe records the segments. `cli eval --genes`
    measures it at one design (every world those genes, seed 003's metrics); leg scales xi are
    refused, naming the genes it reads."""
    from learning.checkpoint import load_policy

    out = tmp_path / "modular"
    status, err = _cli("pretrain", "--modular-segments", "5", "--layout", "flat", "--nworld", "8", "--iterations", "1",
                       "--checkpoint-every", "1", "--actor-design", "--out", str(out))
    assert status == 0, err[-2000:]
    policy = load_policy(out / "checkpoint")
    assert policy.obs_dims["design"] == D and "design" in policy.network.actor_obs
    assert policy.meta["recipe"]["modular_segments"] == 5
    config = json.loads((out / "config.json").read_text())
    assert config["env"]["modular"]["n_segments"] == 5 and config["recipe"]["dr"] == "spatial"
    status, err = _cli("eval", "--checkpoint", str(out / "checkpoint"), "--episodes", "1")
    assert status == 2 and "4 numbers are leg scales xi, which a modular-leg policy does not read" in err
    from cli.main import main

    genes = np.random.default_rng(5).uniform(*_flat_bounds(lite3[1]))  # (30,) front then hind
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = main(["eval", "--checkpoint", str(out / "checkpoint"), "--genes", ",".join(map(str, genes)),
                       "--episodes", "2", "--episode-s", "0.1", "--json"])
    assert status == 0
    result = json.loads(printed.getvalue().splitlines()[-1])
    np.testing.assert_allclose(result["genes"], genes, rtol=1e-12)
    assert result["episodes"] == 2 and np.isfinite([result["stability"], result["forward_velocity_mps"]]).all()
    assert result["energy_efficiency_m_per_j"] >= 0.0 and result["condition"]["layout"] == "flat"
    status, err = _cli("pretrain", "--modular-segments", "11", "--out", str(tmp_path / "bad"))
    assert status == 2 and "5 to 10 segments" in err
