"""The batched MuJoCo-Warp model against native MuJoCo compiling each design alone."""

import mujoco
import numpy as np
import pytest

from eval.contacts import drop_qpos
from physics.mjcf import SimOptions
from physics.scene import SceneConfig
from physics.sim import BatchedSim, ScanConfig, SimError
from physics.terrain import TerrainParams
from physics.world import PER_WORLD_FIELDS, PhysicsParams, WorldSpec, spawn_qpos, world_model

DESIGNS = np.array([[1.0, 1.0, 1.0, 1.0], [0.6, 0.6, 0.6, 0.6], [1.4, 1.4, 1.4, 1.4], [0.6, 1.4, 1.2, 0.8]])
STEPS = 50
QPOS_TOL = 1e-5  # float32 kernels vs float64 native, converged solver, 50 steps with contacts (measured 4e-7)
CONVERGED = SimOptions(solver="newton", iterations=50, ls_iterations=50)
CONTACT_STEPS = 50
CONTACT_SUBSTEPS = 4  # as the env: 50 steps = 1 s, time to land and settle
CONTACT_SEED = 2
CONTACT_QPOS_TOL = 5e-5  # fallen robots, 50 x 4 steps: measured 7e-6; old nconmax 8 / njmax 32: 9e-3 - 4e-2


@pytest.fixture(scope="module")
def flat_sim(lite3):
    cfg, _ = lite3
    world = WorldSpec(cfg, SceneConfig(layout="flat"), CONVERGED)
    sim = BatchedSim(world, len(DESIGNS), ScanConfig(), nshards=2)
    sim.configure(np.arange(len(DESIGNS)), DESIGNS, TerrainParams.flat(len(DESIGNS)))
    yield world, sim
    sim.close()


def test_per_world_fields_equal_native(flat_sim):
    world, sim = flat_sim
    for i, xi in enumerate(DESIGNS):
        native = world_model(world, sim.nominal, xi)
        batched = sim.get_fields(i)
        for name in PER_WORLD_FIELDS:
            expected = np.asarray(getattr(native, name)).reshape(batched[name].shape)  # warp: aabb as (ngeom, 2, 3)
            np.testing.assert_allclose(batched[name], expected, rtol=1e-6, atol=1e-7, err_msg=name)
        body = lambda n: mujoco.mj_name2id(native, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        assert np.linalg.norm(batched["body_pos"][body("FL_FOOT")]) == pytest.approx(0.21 * xi[1], rel=1e-6)
        assert np.linalg.norm(batched["body_pos"][body("HR_SHANK")]) == pytest.approx(0.20 * xi[2], rel=1e-6)
        assert batched["body_subtreemass"][body("TORSO")] == pytest.approx(native.body_subtreemass[body("TORSO")], rel=1e-6)
    # designs really differ between worlds of the one model
    assert not np.allclose(sim.get_fields(1)["body_mass"], sim.get_fields(2)["body_mass"])


def test_trajectories_match_native(flat_sim):
    world, sim = flat_sim
    rng = np.random.default_rng(0)
    n = len(DESIGNS)
    qpos0 = np.stack([spawn_qpos(world_model(world, sim.nominal, xi), world, None) for xi in DESIGNS])
    qpos0[:, 7:] += rng.uniform(-0.1, 0.1, (n, 12))
    sim.buf["reset_qpos"][:] = qpos0
    sim.buf["reset_qvel"][:] = 0
    sim.reset(np.arange(n))
    ctrl = qpos0[:, 7:][:, None] + 0.2 * rng.standard_normal((n, STEPS, 12))
    for t in range(STEPS):
        sim.buf["ctrl"][:] = ctrl[:, t]
        sim.step(1)
    batched = sim.buf["qpos"].copy()
    for i, xi in enumerate(DESIGNS):
        model = world_model(world, sim.nominal, xi)
        data = mujoco.MjData(model)
        data.qpos[:] = sim.buf["reset_qpos"][i]  # the float32 the batch started from
        for t in range(STEPS):
            data.ctrl[:] = ctrl[i, t].astype(np.float32)
            mujoco.mj_step(model, data)
        err = np.abs(batched[i] - data.qpos).max()
        assert err < QPOS_TOL, f"design {xi}: max |qpos - native| = {err:.2e}"
        assert data.qpos[2] > 0.1  # it did not fall through the floor: contacts were active


def test_respawn_of_some_worlds_leaves_the_others_alone(flat_sim):
    """A reset uploads and gathers only its own rows: the respawned world has its new design's
    fields and native foot positions at the spawn pose; the other worlds keep their state."""
    world, sim = flat_sim
    sim.buf["ctrl"][:] = np.tile(world.robot.default_pose, 4)
    sim.step(2)
    before = {k: sim.buf[k].copy() for k in ("qpos", "foot_pos", "heights", "foot_ground")}
    xi = np.array([[1.3, 0.7, 0.9, 1.1]])
    sim.respawn(np.array([1]), xi, TerrainParams.flat(1), [PhysicsParams()], np.zeros((1, 12)))
    native = world_model(world, sim.nominal, xi[0])
    data = mujoco.MjData(native)
    data.qpos[:] = spawn_qpos(native, world, None)
    mujoco.mj_kinematics(native, data)
    feet = [mujoco.mj_name2id(native, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_FOOT") for leg in ("FL", "FR", "HL", "HR")]
    np.testing.assert_allclose(sim.buf["qpos"][1], data.qpos, atol=1e-6)
    np.testing.assert_allclose(sim.buf["foot_pos"][1], data.xpos[feet], atol=1e-5)
    np.testing.assert_allclose(sim.buf["foot_ground"][1], 0.0, atol=1e-6)  # flat floor under every foot probe
    np.testing.assert_allclose(sim.get_fields(1)["body_mass"], native.body_mass, rtol=1e-6)
    for k, v in before.items():
        others = [0, 2, 3]
        np.testing.assert_array_equal(sim.buf[k][others], v[others], err_msg=k)
    # restore world 1's design for the module's other tests
    sim.configure(np.array([1]), DESIGNS[1:2], TerrainParams.flat(1))


def test_obstacles_are_where_the_physics_collides(lite3):
    """A robot dropped onto a 0.3 m platform stands on it, one over a 0.8 m gap falls into the
    pit, in the batched model as in native MuJoCo - also after a world is switched to another
    obstacle. (mujoco_warp computes world geoms' poses once from the template; before
    physics.sim placed them per world, every world collided with a flat floor.)"""
    from physics.terrain import Obstacle

    cfg, _ = lite3
    world = WorldSpec(cfg, SceneConfig(layout="parkour"))
    kinds = np.array([int(Obstacle.BOX), int(Obstacle.GAP), int(Obstacle.FLAT)])
    terrain = TerrainParams(kinds, np.array([0.3, 0.8, 0.0]), np.array([-0.7, -0.4, 2.0]), np.full(3, -1))
    sim = BatchedSim(world, 3, ScanConfig(), nshards=1)
    try:
        sim.configure(np.arange(3), np.ones((3, 4)), terrain)
        # world 2 switches from flat ground to the platform, as a respawn would
        sim.configure(np.array([2]), np.ones((1, 4)), terrain.take(np.array([0])))
        lift = np.array([0.32, 0.0, 0.32])  # start just above the platform top
        q = sim.buf["spawn"].copy()
        q[:, 2] += lift
        sim.buf["reset_qpos"][:] = q
        sim.buf["reset_qvel"][:] = 0.0
        sim.reset(np.arange(3))
        sim.buf["ctrl"][:] = q[:, 7:]
        for _ in range(100):
            sim.step(1)
        batched_z = sim.buf["qpos"][:, 2].copy()
    finally:
        sim.close()
    for i, row in enumerate([terrain.row(0), terrain.row(1), terrain.row(0)]):
        model = world_model(world, sim.nominal, np.ones(4), row)
        data = mujoco.MjData(model)
        data.qpos[:] = q[i]
        data.ctrl[:] = q[i, 7:]
        for _ in range(100):
            mujoco.mj_step(model, data)
        assert batched_z[i] == pytest.approx(data.qpos[2], abs=0.03), (i, batched_z[i], data.qpos[2])
    assert batched_z[0] > 0.5 and batched_z[2] > 0.5  # on the platform (top 0.3 m)
    assert batched_z[1] < -0.5  # in the pit


def test_contact_rich_states_match_native_without_overflow(flat_sim):
    """Robots dropped on their side with folded legs, under random PD targets around the fold,
    touch the floor with trunk, thighs, shanks and feet: up to 10 contacts, 40 constraint rows in
    a world, beyond the old njmax of 32 (and, with 2 worlds per shard, the old pool of 8 contacts
    per world). With the default capacities (sim.CAPACITY) the sim reports no overflow and the
    trajectories match native MuJoCo, which has no capacity limit.
    (Flat ground: MuJoCo-Warp's box-box contacts differ from native's - 36 vs 32 rows for one
    robot upside down across a gap's edges - so fallen robots on parkour boxes part from native
    by ~1e-3 in 25 steps whatever the capacity.)"""
    world, sim = flat_sim
    n = len(DESIGNS)
    rng = np.random.default_rng(CONTACT_SEED)
    folded = np.tile([0.0, 1.6, -2.6], 4)  # hip, thigh, knee: thighs and shanks against the trunk
    q0 = np.stack([drop_qpos(world, sim.nominal, xi, TerrainParams.flat(1).row(0), "side", folded) for xi in DESIGNS])
    q0 = q0.astype(np.float32)  # what the batch starts from
    sim.buf["reset_qpos"][:] = q0
    sim.buf["reset_qvel"][:] = 0.0
    sim.reset(np.arange(n))
    ctrl = folded + 0.1 * rng.standard_normal((n, CONTACT_STEPS, 12))
    peak_nefc, peak_ncon, overflow = np.zeros(n), np.zeros(n), np.zeros(n, int)
    for t in range(CONTACT_STEPS):
        sim.buf["ctrl"][:] = ctrl[:, t]
        sim.step(CONTACT_SUBSTEPS)
        peak_nefc = np.maximum(peak_nefc, sim.buf["nefc"])
        peak_ncon = np.maximum(peak_ncon, sim.buf["ncon"])
        overflow |= sim.buf["overflow"].astype(int)
        assert (sim.pool_peak <= sim.pool_size[:, None]).all(), (sim.pool_peak, sim.pool_size)
    assert not overflow.any(), f"capacity overflow (mujoco_warp OverflowType bits) per world: {overflow}"
    assert (peak_nefc <= sim.njmax).all()
    assert peak_nefc.max() > 32, peak_nefc  # the states need more rows than the old njmax (measured 36-40)
    batched = sim.buf["qpos"].copy()
    for i, xi in enumerate(DESIGNS):
        model = world_model(world, sim.nominal, xi)
        data = mujoco.MjData(model)
        data.qpos[:] = q0[i]
        peak = 0
        for t in range(CONTACT_STEPS):
            data.ctrl[:] = ctrl[i, t].astype(np.float32)
            for _ in range(CONTACT_SUBSTEPS):
                mujoco.mj_step(model, data)
                peak = max(peak, data.nefc)
        err = np.abs(batched[i] - data.qpos).max()
        assert peak == peak_nefc[i]  # the same constraint rows as native at their peak
        assert err < CONTACT_QPOS_TOL, f"design {xi}: max |qpos - native| = {err:.2e}"


GRAVCOMP_XML = """<mujoco><option timestep="0.005"/><worldbody>
  <body name="arm" pos="0 0 1" gravcomp="0.5"><joint name="hinge" type="hinge" axis="0 1 0" damping="0.1"/>
    <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05" mass="1"/></body>
</worldbody></mujoco>"""


def _warp_step(model: mujoco.MjModel, qpos: np.ndarray, steps: int):
    import mujoco_warp as mjw
    import warp as wp

    with wp.ScopedDevice("cpu"):
        data = mujoco.MjData(model)
        data.qpos[:] = qpos
        m, d = mjw.put_model(model), mjw.put_data(model, data, nworld=1)
        m.opt.warn_overflow = 0
        for _ in range(steps):
            mjw.step(m, d)
        return d.qpos.numpy()[0].copy(), d.qfrc_gravcomp.numpy()[0].copy()


def test_gravcomp_kernel_is_skipped_only_where_no_body_has_gravcomp(lite3):
    """physics.sim.skip_unused_gravcomp: the robot steps bit for bit as with mujoco_warp's own
    kernel; a model with gravcomp gets the kernel back and the force native MuJoCo computes."""
    from mujoco_warp._src import passive

    from physics.sim import _noop_gravity_kernel, skip_unused_gravcomp

    cfg, _ = lite3
    world = WorldSpec(cfg, SceneConfig(layout="flat"), SimOptions())
    robot = world_model(world, cfg.load(), np.ones(4))
    qpos = spawn_qpos(robot, world, None)
    qpos[2] += 0.05  # falls onto the floor: contacts and joint damping in the steps
    original = passive._gravity_force
    try:
        reference, _ = _warp_step(robot, qpos, 20)
        assert skip_unused_gravcomp(robot)
        assert passive._gravity_force is not original
        launched = []
        launch = passive.wp.launch

        def recording(kernel, *args, **kwargs):
            launched.append(kernel)
            return launch(kernel, *args, **kwargs)

        passive.wp.launch = recording
        try:
            skipped, gravcomp = _warp_step(robot, qpos, 20)
        finally:
            passive.wp.launch = launch
        # the step went through passive() and launched the no-op in place of mujoco_warp's kernel
        assert launched.count(_noop_gravity_kernel()) == 20 and original(False) not in launched
        np.testing.assert_array_equal(skipped, reference)
        assert not gravcomp.any()

        arm = mujoco.MjModel.from_xml_string(GRAVCOMP_XML)
        assert not skip_unused_gravcomp(arm)
        assert passive._gravity_force is original
        native = mujoco.MjData(arm)
        native.qpos[:] = 0.3
        mujoco.mj_forward(arm, native)
        _, warp_gravcomp = _warp_step(arm, np.array([0.3]), 1)  # step() computes passive forces
        assert abs(native.qfrc_gravcomp[0]) > 1.0
        np.testing.assert_allclose(warp_gravcomp, native.qfrc_gravcomp, rtol=1e-2)
    finally:
        passive._gravity_force = original


def _short_run(sim, steps=10):
    n = sim.nworld
    sim.configure(np.arange(n), DESIGNS, TerrainParams.flat(n))
    sim.buf["reset_qpos"][:] = sim.buf["spawn"]
    sim.buf["reset_qvel"][:] = 0
    sim.reset(np.arange(n))
    rng = np.random.default_rng(3)
    for _ in range(steps):
        sim.buf["ctrl"][:] = sim.buf["reset_qpos"][:, 7:] + 0.3 * rng.standard_normal((n, 12))
        sim.step(4)
    return sim.buf["qpos"].copy(), sim.buf["qvel"].copy()


def test_a_reused_worker_simulates_exactly_like_a_fresh_one(lite3):
    """physics.sim keeps workers between BatchedSims: the second sim takes the first's processes,
    builds its shards from scratch and must step bit for bit like the first; a sim whose build
    fails in the workers raises and hands no broken worker on."""
    cfg, _ = lite3
    world = WorldSpec(cfg, SceneConfig(layout="flat"), SimOptions())
    with BatchedSim(world, len(DESIGNS), ScanConfig(), nshards=2) as first:
        pids = {p.pid for p in first._procs}
        expected = _short_run(first)
    with BatchedSim(world, len(DESIGNS), ScanConfig(), nshards=2) as second:
        assert {p.pid for p in second._procs} == pids
        reused = _short_run(second)
    with pytest.raises(SimError, match="cuda"):
        BatchedSim(world, len(DESIGNS), ScanConfig(), nshards=2, device="cuda:7")  # no such device here
    with BatchedSim(world, len(DESIGNS), ScanConfig(), nshards=2) as third:
        assert not {p.pid for p in third._procs} & pids  # the failed build's workers were ended
        fresh = _short_run(third)
    for e, r, f in zip(expected, reused, fresh):
        np.testing.assert_array_equal(r, e)
        np.testing.assert_array_equal(f, e)
