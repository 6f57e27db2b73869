"""Modular-leg worlds in the batched simulation (WorldSpec.modular): every model array a design
changes is a per-world field, and a batch of different modular designs steps like native MuJoCo
compiling each design alone."""

import dataclasses

import mujoco
import numpy as np
import pytest

from physics.mjcf import SimOptions, model_index
from physics.modular import ModularConfig, default_genes, gene_bounds, passive_joints
from physics.robot import LEGS, DesignError
from physics.scene import SceneConfig
from physics.sim import BatchedSim, ScanConfig, contact_slots
from physics.terrain import Obstacle, TerrainParams
from physics.world import (
    PER_WORLD_FIELDS,
    PhysicsParams,
    WorldSpec,
    design_dim,
    nominal_design,
    per_world_fields,
    spawn_qpos,
    world_model,
)

MODULAR = ModularConfig(n_segments=5)
CONVERGED = SimOptions(solver="newton", iterations=50, ls_iterations=50)  # as tests/test_batch_vs_native.py
QPOS_TOL = 1e-5  # tests/test_batch_vs_native.py's batch-vs-native tolerance (float32 kernels vs float64 native)
STEPS = 60  # 0.3 s: dropped 1 cm onto the floor, landed, the springs loaded
NWORLD = 4


def _designs(robot) -> np.ndarray:
    """(4, 30) flat genes: the default legs, two random designs with soft springs and bends, and
    the default again (with physical randomisation in the test). Front and hind rows differ."""
    low, high = gene_bounds(robot, MODULAR)
    rng = np.random.default_rng(0)
    out = [default_genes(robot, MODULAR)]
    for k_range in ((20.0, 80.0), (60.0, 200.0)):
        genes = rng.uniform(low, high)
        genes[:, 1::3] *= 0.6  # bends within 0.18 rad: the robot stays on its feet
        genes[:, 2::3] = rng.uniform(*k_range, genes[:, 2::3].shape)
        out.append(genes)
    out.append(default_genes(robot, MODULAR))
    return np.stack([g.ravel() for g in out])


PHYSICS = [PhysicsParams(), PhysicsParams(), PhysicsParams(friction=0.8), PhysicsParams(1.2, 1.5, (0.02, 0.0, -0.01))]


@pytest.fixture(scope="module")
def modular_sim(lite3):
    cfg, robot = lite3
    world = WorldSpec(cfg, SceneConfig(layout="flat"), CONVERGED, modular=MODULAR)
    designs = _designs(robot)
    sim = BatchedSim(world, NWORLD, ScanConfig(), nshards=2)
    sim.configure(np.arange(NWORLD), designs, TerrainParams.flat(NWORLD), PHYSICS)
    yield world, sim, designs
    sim.close()


def _array_diff(a: mujoco.MjModel, b: mujoco.MjModel) -> set[str]:
    """Names of the model arrays that differ between two compiled models of one topology."""
    out = set()
    for name in dir(a):
        va = getattr(a, name) if not name.startswith("_") else None
        if isinstance(va, np.ndarray):
            vb = getattr(b, name)
            assert va.shape == vb.shape, f"{name}: the designs changed the topology"
            if not np.array_equal(va, vb):
                out.add(name)
    return out


@pytest.mark.parametrize("modular", [None, MODULAR], ids=["xi", "modular"])
def test_every_array_a_design_changes_is_per_world(lite3, modular):
    """Two designs (+ physical randomisation, + another obstacle) compiled by native MuJoCo: each
    model array that differs is a '*'-batched mujoco_warp Model field listed in PER_WORLD_FIELDS,
    or one mujoco_warp does not have, or dof_length (unbatched in mujoco_warp, read only by island
    sleeping, which these models leave off). Anything else would be silently shared by all worlds."""
    from mujoco_warp._src import types

    cfg, robot = lite3
    world = WorldSpec(cfg, SceneConfig(layout="parkour"), modular=modular)
    if modular is None:
        designs = np.ones(4), np.array([0.6, 1.4, 1.2, 0.8])
    else:
        designs = nominal_design(world, robot), _designs(robot)[1]
    terrain = TerrainParams(np.array([int(Obstacle.FLAT), int(Obstacle.BOX)]), np.array([0.0, 0.3]),
                            np.array([2.0, -0.7]), np.full(2, -1))
    a = world_model(world, robot, designs[0], terrain.row(0), hfield_data=False)
    b = world_model(world, robot, designs[1], terrain.row(1), PHYSICS[3], hfield_data=False)
    warp = {f.name: f.type for f in dataclasses.fields(types.Model)}
    batched = {n for n, t in warp.items() if getattr(t, "shape", ())[:1] == ("*",)}
    assert set(PER_WORLD_FIELDS) <= batched, set(PER_WORLD_FIELDS) - batched
    changed = _array_diff(a, b)
    assert not a.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP
    unlisted = {n for n in changed if n in warp and n not in PER_WORLD_FIELDS} - {"dof_length"}
    assert not unlisted, f"arrays the design changes but the batch shares: {sorted(unlisted)}"
    if modular is not None:
        assert {"jnt_stiffness", "dof_damping"} <= changed  # the springs really differ


def test_design_dim_and_bad_genes(lite3):
    cfg, robot = lite3
    world = WorldSpec(cfg, SceneConfig(layout="flat"), modular=MODULAR)
    assert design_dim(world) == 30 and design_dim(WorldSpec(cfg, SceneConfig(layout="flat"))) == 4
    with pytest.raises(DesignError, match="30 genes"):
        world_model(world, robot, np.ones(4))
    bad = nominal_design(world, robot)
    bad[2] = 1e4  # front k1 far above the stiffness bound
    with pytest.raises(DesignError, match="front k1"):
        world_model(world, robot, bad)


def test_contact_slots_cover_every_segment(lite3):
    """Each further segment of a modular thigh or shank reports into its thigh's or shank's
    column; the base robot's slots are exactly its contact bodies."""
    cfg, robot = lite3
    for modular in (None, MODULAR):
        world = WorldSpec(cfg, SceneConfig(layout="flat"), modular=modular)
        model = world_model(world, robot, nominal_design(world, robot))
        index = model_index(model, robot)
        slots = contact_slots(model, index)
        reported = np.flatnonzero(slots >= 0)
        if modular is None:
            np.testing.assert_array_equal(reported, np.sort(index.contact_bodies))
            continue
        assert len(reported) == 4 * (MODULAR.n_segments + 1) + 1  # every segment, feet, base
        for k, leg in enumerate(LEGS):
            names = robot.names.legs[leg]
            for part, column, n in (("thigh", 5 + k, MODULAR.thigh_segments),
                                    ("shank", 9 + k, MODULAR.n_segments - MODULAR.thigh_segments)):
                assert index.contact_bodies[column] == model.body(getattr(names, part)).id
                for s in range(1, n):
                    assert slots[model.body(f"{leg}_{part}_s{s}").id] == column


def test_batched_modular_worlds_match_native(modular_sim):
    """Four modular designs in one batch (two shards), dropped 1 cm onto the floor holding the
    default pose: qpos (passive hinges included) matches native MuJoCo of each design alone; the
    passive hinges deflect under the load; stiffness per world is the genes'."""
    world, sim, designs = modular_sim
    n_t = MODULAR.thigh_segments
    passive = passive_joints(MODULAR)
    template = world_model(world, sim.nominal, designs[0])
    passive_ids = np.array([template.joint(j).id for j in passive])
    passive_qpos = template.jnt_qposadr[passive_ids]
    for i, genes in enumerate(designs):
        fields = sim.get_fields(i)
        native = per_world_fields(world_model(world, sim.nominal, genes, None, PHYSICS[i]))
        for name in PER_WORLD_FIELDS:
            np.testing.assert_allclose(fields[name], native[name].reshape(fields[name].shape), rtol=1e-6, atol=1e-7,
                                       err_msg=f"world {i} {name}")
        rows = genes.reshape(2, -1, 3)  # (front | hind, segment, (l, theta, k))
        expected = [rows[0 if j[0] == "F" else 1, int(j[-1]) + (n_t if "_shank_" in j else 0), 2] for j in passive]
        np.testing.assert_allclose(fields["jnt_stiffness"][passive_ids], expected, rtol=1e-6)
        assert (fields["dof_damping"][template.jnt_dofadr[passive_ids]] > 0).all()
    assert not np.allclose(sim.get_fields(1)["jnt_stiffness"], sim.get_fields(2)["jnt_stiffness"])

    spawn = sim.buf["spawn"].copy()
    np.testing.assert_array_equal(spawn[:, passive_qpos], 0.0)  # passive hinges at their rest bend
    np.testing.assert_allclose(spawn[:, sim.index.joint_qpos], np.tile(world.robot.default_pose, (NWORLD, 4)))
    sim.buf["reset_qpos"][:] = spawn
    sim.buf["reset_qvel"][:] = 0.0
    sim.reset(np.arange(NWORLD))
    ctrl = spawn[:, sim.index.joint_qpos]
    sim.buf["ctrl"][:] = ctrl
    for _ in range(STEPS):
        sim.step(1)
    batched = sim.buf["qpos"].copy()
    for i, genes in enumerate(designs):
        model = world_model(world, sim.nominal, genes, None, PHYSICS[i])
        data = mujoco.MjData(model)
        data.qpos[:] = sim.buf["reset_qpos"][i]  # the float32 the batch started from
        data.ctrl[:] = ctrl[i].astype(np.float32)
        for _ in range(STEPS):
            mujoco.mj_step(model, data)
        err = np.abs(batched[i] - data.qpos).max()
        assert err < QPOS_TOL, f"world {i}: max |qpos - native| = {err:.2e}"
        assert data.qpos[2] > 0.1  # standing on the floor: contacts were active
    deflection = np.abs(batched[:, passive_qpos]).max(axis=1)
    assert (deflection > 1e-3).all(), deflection
    assert deflection[1] > 3 * deflection[0], deflection  # the soft springs give more than the stiffest


def test_configure_one_world_changes_only_it(modular_sim):
    """configure() of one world (second shard) writes its fields and spawn row only; a respawn's
    joint noise lands on the 12 motors, the passive hinges start at rest."""
    world, sim, designs = modular_sim
    before = [sim.get_fields(i) for i in range(NWORLD)]
    spawn = sim.buf["spawn"].copy()
    new = designs[1][None]
    try:
        sim.configure(np.array([2]), new, TerrainParams.flat(1))
        native = per_world_fields(world_model(world, sim.nominal, new[0]))
        after = sim.get_fields(2)
        for name in PER_WORLD_FIELDS:
            np.testing.assert_allclose(after[name], native[name].reshape(after[name].shape), rtol=1e-6, atol=1e-7,
                                       err_msg=name)
        assert not np.array_equal(after["jnt_stiffness"], before[2]["jnt_stiffness"])
        for i in (0, 1, 3):
            for name, value in before[i].items():
                np.testing.assert_array_equal(sim.get_fields(i)[name], value, err_msg=f"world {i} {name}")
            np.testing.assert_array_equal(sim.buf["spawn"][i], spawn[i])
        np.testing.assert_allclose(sim.buf["spawn"][2], spawn_qpos(world_model(world, sim.nominal, new[0]), world, None),
                                   atol=1e-6)

        noise = np.random.default_rng(1).uniform(-0.1, 0.1, (1, 12))
        sim.respawn(np.array([3]), designs[3][None], TerrainParams.flat(1), [PHYSICS[3]], noise)
        expected = spawn[3].copy()
        expected[sim.index.joint_qpos] += noise[0]
        np.testing.assert_allclose(sim.buf["reset_qpos"][3], expected, atol=1e-6)
        np.testing.assert_allclose(sim.buf["qpos"][3], expected, atol=1e-6)
    finally:
        sim.configure(np.arange(NWORLD), designs, TerrainParams.flat(NWORLD), PHYSICS)
