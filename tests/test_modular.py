"""Modular legs (seed 003): chain geometry, springs, masses and actuators in the compiled MuJoCo
model, the gene bounds and unit cube, the default design against the base robot, and the CLI."""

import json
import re

import mujoco
import numpy as np
import pytest

from design.optimizers import GeneticAlgorithm
from design.space import DesignSpace, ModularSpace
from physics.mjcf import SimOptions, model_index, robot_spec
from physics.modular import (
    ModularConfig,
    default_genes,
    gene_bounds,
    modular_robot,
    modular_spec,
    passive_joints,
    validate_genes,
)
from physics.robot import LEGS, DesignError
from physics.robots import get


def _random_genes(robot, cfg, seed=0):
    low, high = gene_bounds(robot, cfg)
    return np.random.default_rng(seed).uniform(low, high)  # (2, 3N): front and hind differ


def _chain_bodies(leg, cfg, names):
    """Body names from the hip pitch joint to the foot, segment roots in order, then the foot."""
    n_t = cfg.thigh_segments
    return ([names.legs[leg].thigh] + [f"{leg}_thigh_s{k}" for k in range(1, n_t)] + [names.legs[leg].shank]
            + [f"{leg}_shank_s{k}" for k in range(1, cfg.n_segments - n_t)] + [names.legs[leg].foot])


@pytest.mark.parametrize("n, n_thigh", [(5, None), (10, 4)])
def test_zero_pose_is_the_planar_chain_of_the_genes(lite3, n, n_thigh):
    """At every joint angle zero, each segment root and the foot sit where the hand-summed chain
    of l_i along the accumulated bends phi_i puts them (lite3's thigh points down -z, pitch about +y)."""
    rcfg, robot = lite3
    cfg = ModularConfig(n_segments=n, n_thigh=n_thigh)
    genes = _random_genes(robot, cfg)
    model = modular_spec(robot, rcfg, genes, cfg).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    for leg in LEGS:
        l, theta = genes[0 if leg[0] == "F" else 1].reshape(-1, 3)[:, :2].T
        phi = np.cumsum(theta)
        steps = l[:, None] * np.stack([-np.sin(phi), np.zeros(n), -np.cos(phi)], axis=1)
        points = [data.xpos[model.body(b).id] for b in _chain_bodies(leg, cfg, robot.names)]
        expected = points[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
        np.testing.assert_allclose(points, expected, atol=1e-9, err_msg=leg)


def test_springs_match_the_genes_and_settle_at_tau_over_k(lite3):
    """jnt_stiffness holds the genes' k, the rest pose is qpos 0 (bends baked into the bodies),
    and a passive hinge under a constant torque tau settles at tau / k (no gravity, floating)."""
    rcfg, robot = lite3
    cfg = ModularConfig()
    genes = _random_genes(robot, cfg, seed=1)
    model = modular_spec(robot, rcfg, genes, cfg).compile()
    n_t = cfg.thigh_segments
    for leg in LEGS:
        k = genes[0 if leg[0] == "F" else 1, 2::3]
        for part, first in (("thigh", 0), ("shank", n_t)):
            n_part = n_t if part == "thigh" else cfg.n_segments - n_t
            for i in range(1, n_part):
                j = model.joint(f"{leg}_{part}_p{i}")
                assert model.jnt_stiffness[j.id] == pytest.approx(k[first + i]), j.name
                assert model.qpos_spring[model.jnt_qposadr[j.id]] == 0.0
                assert model.dof_damping[model.jnt_dofadr[j.id]] > 0
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    loads = {"FL_thigh_p1": 4.0, "HR_shank_p2": -3.0}  # N m
    for name, tau in loads.items():
        data.qfrc_applied[model.jnt_dofadr[model.joint(name).id]] = tau
    for _ in range(1000):
        mujoco.mj_step(model, data)
    for name, tau in loads.items():
        j = model.joint(name).id
        deflection = data.qpos[model.jnt_qposadr[j]]
        assert deflection == pytest.approx(tau / model.jnt_stiffness[j], rel=0.02), name


def test_masses_inertias_and_the_twelve_motors(lite3):
    rcfg, robot = lite3
    cfg = ModularConfig(n_segments=7)
    genes = _random_genes(robot, cfg, seed=2)
    model = modular_spec(robot, rcfg, genes, cfg).compile()
    # mass per length of lite3's thigh (0.86 kg / 0.200 m) and shank (0.15 kg / 0.210 m), 2 legs a pair
    lengths = genes[:, 0::3]
    n_t = cfg.thigh_segments
    legs_mass = 2 * (0.86 / 0.200 * lengths[:, :n_t].sum() + 0.15 / 0.210 * lengths[:, n_t:].sum())
    assert model.body_mass.sum() == pytest.approx(12.36 - 4 * (0.86 + 0.15) + legs_mass, abs=1e-9)
    seg = model.body("HL_shank_s2").id  # a solid cylinder of the shank's radius 0.016 m
    m, l, r = 0.15 / 0.210 * genes[1, 3 * (n_t + 2)], genes[1, 3 * (n_t + 2)], 0.016
    assert model.body_mass[seg] == pytest.approx(m)
    perp, axial = m * (3 * r**2 + l**2) / 12, m * r**2 / 2
    np.testing.assert_allclose(np.sort(model.body_inertia[seg]), np.sort([axial, perp, perp]))

    assert model.nu == 12 and model.njnt == 1 + 12 + 4 * (cfg.n_segments - 2)
    assert [model.actuator(a).name for a in range(12)] == robot.actuated_joints()
    assert [model.joint(model.actuator_trnid[a, 0]).name for a in range(12)] == robot.actuated_joints()
    quad, stiffness = modular_robot(robot, genes, cfg)
    assert sorted(stiffness) == sorted(passive_joints(cfg))
    idx = model_index(model, quad)  # the env's index finds the 12 motors by name
    assert len(set(idx.joint_qpos.tolist())) == 12 and min(idx.joint_qpos) >= 7


@pytest.mark.parametrize("name", ["lite3", "anymal_like"])
def test_default_design_is_the_base_robot(name):
    """Equal straight segments reproduce the base's foot positions at the default pose, its mass
    and (xi = 1) its PD gains."""
    rcfg = get(name)
    robot = rcfg.load()
    base = robot_spec(robot, rcfg).compile()
    mod = modular_spec(robot, rcfg, default_genes(robot)).compile()
    feet = []
    for model, quad in ((base, robot), (mod, modular_robot(robot, default_genes(robot))[0])):
        data = mujoco.MjData(model)
        data.qpos[model_index(model, quad).joint_qpos] = np.tile(rcfg.default_pose, 4)
        mujoco.mj_kinematics(model, data)
        feet.append(data.xpos[[model.body(robot.names.legs[leg].foot).id for leg in LEGS]])
    assert np.abs(feet[1] - feet[0]).max() < 1e-9
    assert mod.body_mass.sum() == pytest.approx(base.body_mass.sum())
    np.testing.assert_allclose(mod.actuator_gainprm, base.actuator_gainprm)


def test_bounds_unit_cube_and_bad_genes(lite3):
    _, robot = lite3
    cfg = ModularConfig()
    low, high = gene_bounds(robot, cfg)
    n_t = cfg.thigh_segments
    for side, scale in ((low, 0.6), (high, 1.4)):  # the totals span the xi range of 0.200 / 0.210 m
        assert side[0, 0:3 * n_t:3].sum() == pytest.approx(scale * 0.200)
        assert side[1, 3 * n_t::3].sum() == pytest.approx(scale * 0.210)
    assert (low[:, 1::3], high[:, 2::3]) == (pytest.approx(-0.3), pytest.approx(400.0))

    space = ModularSpace.of(robot, cfg)
    genes = _random_genes(robot, cfg)[0]
    np.testing.assert_allclose(space.from_unit(space.to_unit(genes)), genes)
    np.testing.assert_allclose(space.to_unit(space.low), 0.0)
    np.testing.assert_allclose(space.to_unit(space.high), 1.0)
    ga = GeneticAlgorithm(space=space, seed=0, population=4)
    first = ga.generation(np.empty((0, 18)), np.empty(0), 0)
    second = ga.generation(first, np.arange(4.0), 1)
    for g in np.concatenate([first, second]):
        validate_genes(g, robot, cfg)
        np.testing.assert_array_equal(validate_genes(space.genes(g), robot, cfg), [g, g])
    assert isinstance(space, DesignSpace) and space.dim == 18 and space.names[:3] == ("l1", "theta1", "k1")
    separate = ModularSpace.of(robot, cfg, separate=True)  # front then hind
    assert separate.bounds.shape == (2, 36) and separate.names[18] == "hind l1"
    np.testing.assert_allclose(separate.genes(separate.low), low)
    np.testing.assert_allclose(separate.genes(separate.high), high)
    for v in separate.sample(np.random.default_rng(1), 8):
        genes = validate_genes(separate.genes(v), robot, cfg)  # the (6N,) vector as (2, 3N)
        np.testing.assert_allclose(genes.ravel(), v)
        np.testing.assert_allclose(separate.from_unit(separate.to_unit(v)), v)
    with pytest.raises(DesignError, match="has 36 entries"):
        separate.genes(genes[0])

    bad = default_genes(robot, cfg)[0]
    cases = [(np.r_[bad, 1.0], r"shape \(18,\)"), (np.where(np.arange(18) == 7, 0.5, bad), "front theta3 = 0.5"),
             (np.where(np.arange(18) == 17, 1e4, bad), r"front k6 = 10000 is outside \[10, 400\]"),
             (np.where(np.arange(18) == 0, np.nan, bad), "l1 must be finite"),
             (np.stack([bad, np.where(np.arange(18) == 9, 0.5, bad)]), "hind l4 = 0.5")]
    for genes, fragment in cases:
        with pytest.raises(DesignError, match=fragment):
            validate_genes(genes, robot, cfg)
    # the bounds as float32 (an env's fixed_genes) pass, back inside them
    for bound in (low, high):
        np.testing.assert_allclose(validate_genes(bound.astype(np.float32), robot, cfg), bound)
        assert np.all(validate_genes(bound.astype(np.float32), robot, cfg) >= low)
        assert np.all(validate_genes(bound.astype(np.float32), robot, cfg) <= high)
    for kw, fragment in [({"n_segments": 4}, "5 to 10 segments"), ({"n_thigh": 6}, "n_thigh"),
                         ({"length_scale": (0.5, 1.4)}, "leaves the xi range")]:
        with pytest.raises(DesignError, match=fragment):
            ModularConfig(**kw)
    with pytest.raises(DesignError, match="unstable at timestep"):
        ModularConfig(armature=1e-4).check_stable(SimOptions())


def test_cli_export_modular(tmp_path, lite3, capsys):
    from cli.main import main

    _, robot = lite3
    cfg = ModularConfig(n_segments=5, n_thigh=2)
    genes = _random_genes(robot, cfg, seed=3)
    design = tmp_path / "design.json"
    design.write_text(json.dumps({"genes": genes.tolist(), "n_thigh": 2}))
    out = tmp_path / "robot.xml"
    assert main(["export", "--modular", str(design), "--out", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    stiffness = model.jnt_stiffness[model.joint("HL_shank_p2").id]
    assert stiffness == pytest.approx(genes[1, 3 * 4 + 2], rel=1e-5)  # to_xml writes 6 digits
    assert model.nu == 12 and model.ngeom > 1 + 4 * (5 + 1)  # the flat floor too

    out.write_text("keep me")
    flat = ",".join(str(v) for v in np.where(np.arange(15) == 4, 1.0, genes[0]))  # theta2 = 1 rad
    assert main(["export", "--genes", flat, "--out", str(out)]) == 2
    assert "front theta2 = 1 is outside" in capsys.readouterr().err and out.read_text() == "keep me"
    assert main(["export", "--modular", str(design), "--out", str(tmp_path / "r.urdf")]) == 2
    assert "URDF cannot hold its joint springs" in capsys.readouterr().err


@pytest.mark.parametrize("bad, message", [
    ({"n_segments": "6"}, "n_segments must be a whole number, got '6'"),
    ({"n_segments": 6.0}, "n_segments must be a whole number, got 6.0"),
    ({"n_thigh": 2.5}, "n_thigh must be a whole number"),
    ({"stiffness": [10]}, r"stiffness must be two numbers \(low, high\), got \(10,\)"),
    ({"stiffness": [400, 10]}, r"stiffness bounds must be 0 < low < high, got \(400, 10\)"),
    ({"length_scale": [0.8, 0.7]}, "length_scale bounds must be 0 < low < high"),
    ({"armature": 0.0}, "armature must be a positive number, got 0.0"),
    ({"armature": -0.01}, "armature must be a positive number"),
    ({"damping_ratio": -1}, "damping_ratio must be a non-negative number, got -1"),
    ({"passive_range": -0.1}, "passive_range must be a positive number"),
    ({"max_bend": -0.3}, "max_bend must be a positive number"),
    ([0.1] * 18, "must be a JSON object"),
])
def test_cli_export_refuses_a_bad_modular_config(tmp_path, lite3, capsys, bad, message):
    """Bad design-file values: exit status 2 with a message naming the key, no file written."""
    from cli.main import main

    _, robot = lite3
    genes = default_genes(robot, ModularConfig())[0].tolist()
    design = tmp_path / "bad.json"
    design.write_text(json.dumps(bad if isinstance(bad, list) else {"genes": genes, **bad}))
    out = tmp_path / "robot.xml"
    out.write_text("keep me")
    assert main(["export", "--modular", str(design), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: modular design {design}") and len(err.splitlines()) == 1, err
    assert re.search(message, err), err
    assert out.read_text() == "keep me"
