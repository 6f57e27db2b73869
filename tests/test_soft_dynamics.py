"""Soft dynamics (seed 001): penetration depth by hand, sample points against C MuJoCo's geoms,
soft obstacles that do not collide while hard ones do (batched and native)."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from physics import penetration
from physics.penetration import LEAP_CLEARANCE, REFERENCE_LINK_POINTS, body_points, world_points
from physics.scene import BAR_LENGTH, PLATFORM_LENGTH, SLIT_LENGTH, SceneConfig
from physics.sim import BatchedSim, ScanConfig
from physics.terrain import Obstacle, TerrainParams
from physics.world import WorldSpec, world_model

START = 2.0


def _depth(kind, size, points):
    rel = jnp.asarray([points], jnp.float32)  # (1, P, 3), relative to the spawn
    return np.asarray(penetration.depth(jnp.asarray([int(kind)]), jnp.asarray([START]), jnp.asarray([size]), rel))[0]


def test_penetration_depth_by_hand():
    # box 0.4 m tall over [2, 3.5]: inside 0.3 deep; before it, beyond it, above it: 0
    d = _depth(Obstacle.BOX, 0.4, [[2.5, 0, 0.1], [1.9, 0, 0.1], [START + PLATFORM_LENGTH + 0.01, 0, 0.1], [2.5, 0, 0.45]])
    np.testing.assert_allclose(d, [0.3, 0.0, 0.0, 0.0], atol=1e-6)
    # bar with its underside at 0.3 m over [2, 2.2]: a point at 0.35 m under it is 0.05 in
    d = _depth(Obstacle.BAR, 0.3, [[2.1, 0, 0.35], [2.1, 0, 0.25], [START + BAR_LENGTH + 0.01, 0, 0.35]])
    np.testing.assert_allclose(d, [0.05, 0.0, 0.0], atol=1e-6)
    # slit 0.3 m wide over [2, 3.5]: 0.05 into a wall on either side
    d = _depth(Obstacle.SLIT, 0.3, [[2.5, 0.2, 0.2], [2.5, -0.2, 0.2], [2.5, 0.1, 0.2], [START + SLIT_LENGTH + 0.01, 0.2, 0.2]])
    np.testing.assert_allclose(d, [0.05, 0.05, 0.0, 0.0], atol=1e-6)
    # gap 0.5 m: lower than LEAP_CLEARANCE over it
    d = _depth(Obstacle.GAP, 0.5, [[2.2, 0, 0.05], [2.2, 0, LEAP_CLEARANCE + 0.01], [2.6, 0, 0.05]])
    np.testing.assert_allclose(d, [LEAP_CLEARANCE - 0.05, 0.0, 0.0], atol=1e-6)
    assert not np.any(_depth(Obstacle.FLAT, 0.0, [[2.5, 0, 0.0]]))


def test_passed_depth_by_hand():
    """How far the furthest point got into the obstacle, at most its extent: the curriculum's
    per-metre normalisation (a gap's extent is its width, the box the scene's platform)."""
    kinds = jnp.asarray([int(Obstacle.BOX), int(Obstacle.BOX), int(Obstacle.GAP), int(Obstacle.BAR), int(Obstacle.FLAT)])
    furthest = [START + 0.3, START - 0.5, START + 2.0, START + 0.1, START + 1.0]
    rel = jnp.asarray([[[x, 0.0, 0.1], [x - 0.4, 0.0, 0.1]] for x in furthest], jnp.float32)  # (5, 2, 3)
    got = penetration.passed_depth(kinds, jnp.full(5, START), jnp.asarray([0.4, 0.4, 0.5, 0.3, 0.0]), rel, platform_length=1.5)
    np.testing.assert_allclose(got, [0.3, 0.0, 0.5, 0.1, 0.0], atol=1e-6)


def test_penalties_by_hand():
    """Two points of weight 3, one 0.1 m inside moving 1 m/s, one outside at rest: depth
    3 x 0.1 (1 + 1e-3), volume 3 (1 + 1e-3)."""
    d = jnp.asarray([[0.1, 0.0]])
    before = jnp.zeros((1, 2, 3))
    now = jnp.asarray([[[0.02, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    depth, volume = penetration.penalties(d, now, before, 0.02, jnp.full(2, 3.0))
    np.testing.assert_allclose(depth, [3 * 0.1 * (1 + 1e-3)], rtol=1e-5)
    np.testing.assert_allclose(volume, [3 * (1 + 1e-3)], rtol=1e-5)


def test_each_link_weighs_as_many_points_as_in_the_reference(lite3):
    pts = body_points(lite3[1])
    per_link = np.bincount(pts.link, weights=np.asarray(pts.weight), minlength=penetration.NLINKS)
    np.testing.assert_allclose(per_link, REFERENCE_LINK_POINTS, rtol=1e-5)


def _inside_geom(model, data, g, p) -> bool:
    local = data.geom_xmat[g].reshape(3, 3).T @ (p - data.geom_xpos[g])
    size = model.geom_size[g]
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
        return bool(np.all(np.abs(local) <= size + 1e-6))
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
        z = np.clip(local[2], -size[1], size[1])
        return bool(np.linalg.norm(local - [0, 0, z]) <= size[0] + 1e-6)
    return bool(np.linalg.norm(local) <= size[0] + 1e-6)


@pytest.mark.parametrize("xi", [(1.0, 1.0, 1.0, 1.0), (1.4, 0.6, 0.7, 1.3)])
def test_sample_points_lie_inside_their_links_in_mujoco(lite3, xi):
    """Every point, stretched with the design and posed by the body frames, lies inside a
    collision geom of its own body in the natively compiled model of that design."""
    cfg, nominal = lite3
    world = WorldSpec(cfg, SceneConfig(layout="flat"))
    model = world_model(world, nominal, np.asarray(xi))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[:] = model.qpos0
    data.qpos[:3] = [0.3, -0.2, 0.5]
    quat = rng.normal(size=4)
    data.qpos[3:7] = quat / np.linalg.norm(quat)
    data.qpos[7:] = np.tile(cfg.default_pose, 4) + rng.uniform(-0.4, 0.4, 12)
    mujoco.mj_kinematics(model, data)
    from physics.mjcf import model_index

    links = model_index(model, nominal).contact_bodies[4:]
    pts = body_points(nominal)
    assert len(pts) > 200 and set(pts.link) == set(range(penetration.NLINKS))
    world_pts = np.asarray(world_points(pts, jnp.asarray([xi], jnp.float32), jnp.asarray(data.xpos[links][None]),
                                        jnp.asarray(data.xquat[links][None])))[0]
    for p, link in zip(world_pts, pts.link):
        body = links[link]
        geoms = np.flatnonzero(model.geom_bodyid == body)
        assert any(_inside_geom(model, data, g, p) for g in geoms), (link, p)


def test_soft_obstacles_do_not_collide_and_hard_ones_do(lite3):
    """A robot dropped onto a 0.3 m platform stands on it when it is hard and falls through to
    the floor when it is soft; the gap's pit is there in both (its floors stay hard); batched
    as native."""
    cfg, nominal = lite3
    kinds = np.array([int(Obstacle.BOX), int(Obstacle.GAP)])
    terrain = TerrainParams(kinds, np.array([0.3, 0.8]), np.array([-0.7, -0.4]), np.full(2, -1))
    z = {}
    for soft in (False, True):
        world = WorldSpec(cfg, SceneConfig(layout="parkour", soft=soft))
        sim = BatchedSim(world, 2, ScanConfig(), nshards=1)
        try:
            sim.configure(np.arange(2), np.ones((2, 4)), terrain)
            q = sim.buf["spawn"].copy()
            q[:, 2] += 0.32
            sim.buf["reset_qpos"][:] = q
            sim.buf["reset_qvel"][:] = 0.0
            sim.reset(np.arange(2))
            sim.buf["ctrl"][:] = q[:, 7:]
            for _ in range(100):
                sim.step(1)
            z[soft] = sim.buf["qpos"][:, 2].copy()
            scan_top = sim.buf["heights"][0].max()  # the scan sees the platform, soft or hard
        finally:
            sim.close()
        assert scan_top == pytest.approx(0.3, abs=1e-5)
        for i in range(2):
            model = world_model(world, nominal, np.ones(4), terrain.row(i))
            data = mujoco.MjData(model)
            data.qpos[:] = q[i]
            data.ctrl[:] = q[i, 7:]
            for _ in range(100):
                mujoco.mj_step(model, data)
            assert z[soft][i] == pytest.approx(data.qpos[2], abs=0.03), (soft, i, z[soft][i], data.qpos[2])
    assert z[False][0] > 0.5  # on the hard platform (top 0.3 m)
    assert 0.1 < z[True][0] < 0.4  # through the soft one, standing on the floor
    assert z[False][1] < -0.5 and z[True][1] < -0.5  # in the pit either way


def test_soft_climb_env_prices_the_box_and_its_curriculum_reads_penetration():
    """In the env (soft climb, a 0.4 m box), a robot spawned with its hind legs in the box pays both penetration terms
    from its first step, one 5 m before it pays nothing, one standing past it succeeds after the
    hold (a soft box is crossed, not stood on); a world that succeeded is promoted only if its
    episode's penetration stayed under the skill's threshold, and demoted above the other."""
    from physics.episode import SUCCESS_HOLD_S
    import dataclasses

    import jax

    from learning.recipes import SKILLS, Recipe, env_config
    from physics.env import BatchedEnv

    base = env_config(Recipe(task="climb", soft=True, nworld=2, nshards=1))
    assert base.scene.soft and base.scene.platform_length == SKILLS["climb"].soft_platform
    # where the stages start their worlds: every soft stage and hard climb on the easiest three
    # sizes, hard crawl and tilt on every size
    assert base.curriculum.init_max_level == 2 == env_config(Recipe(task="climb")).curriculum.init_max_level
    for task in ("crawl", "tilt"):
        soft, hard = (env_config(Recipe(task=task, soft=soft)).curriculum for soft in (True, False))
        assert soft.init_max_level == 2 and hard.init_max_level == hard.levels - 1
    for start, inside in ((-0.25, True), (5.0, False), (-1.5, False)):
        cfg = dataclasses.replace(base, obstacle_start=(start, start), obstacles=base.obstacles.fixed(0.4))
        with BatchedEnv(cfg) as env:
            state = env.step(env.reset(jax.random.PRNGKey(0)), np.zeros((2, 12), np.float32))
            depth, volume = np.asarray(state.terms["penetrate_depth"]), np.asarray(state.terms["penetrate_volume"])
            assert state.points.shape == (2, len(env.statics.points), 3)
            if inside:
                assert np.all(depth < 0) and np.all(volume < 0)
                summed = np.asarray(state.episode_penetration)  # (depth, volume), raw
                assert np.all(summed > 0)
                # the episode ends at the next step: its sums per metre passed, the whole 0.15 m
                # box (the trunk's front is past it), are what the curriculum reads
                state = env.step(state.replace(step=jnp.full(2, env.max_steps - 1)), np.zeros((2, 12), np.float32))
                assert np.all(np.asarray(state.done))
                scale = SKILLS["climb"].penetration * env.dt
                raw = np.stack([np.asarray(state.terms[k]) / scale for k in ("penetrate_depth", "penetrate_volume")], 1)
                np.testing.assert_allclose(np.asarray(state.last_penetration), (summed + raw) / cfg.scene.platform_length,
                                           rtol=1e-4)
            elif start < 0:  # the box is behind the robot: across it, standing, from the first step
                for _ in range(round(SUCCESS_HOLD_S / env.dt)):
                    state = env.step(state, np.zeros((2, 12), np.float32))
                assert np.all(np.asarray(state.succeeded)) and not np.any(np.asarray(state.done))
            else:
                assert not np.any(depth) and not np.any(volume)
                harder, easier = (np.asarray(t) for t in (SKILLS["climb"].penetration_harder, SKILLS["climb"].penetration_easier))
                low, high, between = harder / 2, easier * 2, (harder + easier) / 2
                mixed = np.array([low[0], high[1]])  # little depth, too much volume: the volume gate decides
                cases = [(True, low, 5), (True, high, 3), (True, between, 4), (False, low, 3), (True, mixed, 3),
                         (True, np.array([low[0], between[1]]), 4)]  # (succeeded, per-metre sums, level)
                for succeeded, pen, level in cases:
                    done = state.replace(succeeded=jnp.full(2, succeeded), level=jnp.full(2, 4),
                                         last_penetration=jnp.tile(jnp.asarray(pen, jnp.float32), (2, 1)))
                    np.testing.assert_array_equal(env._next_level(done, jnp.ones(2, bool)), [level] * 2, str((succeeded, pen)))


def test_a_skill_soft_stage_takes_its_own_reward_scales_and_the_hard_stage_its_skill_ones():
    """Tilt's soft stage pays the roll in the slit at 0.7 on an alive bonus of 1 (the reference's
    first tilt teacher) with both penetration terms at the skill's scale; its hard stage pays the
    roll at 8e-3 on alive 2 and prices no penetration; a skill without soft scales (climb) keeps
    its hard rewards in the soft stage, penetration apart."""
    from learning.recipes import SKILLS, Recipe, env_config

    soft, hard = (env_config(Recipe(task="tilt", soft=s)).rewards for s in (True, False))
    assert (soft.tilt_roll, soft.alive, hard.tilt_roll, hard.alive) == (0.7, 1.0, 8e-3, 2.0)
    assert soft.penetrate_depth == soft.penetrate_volume == SKILLS["tilt"].penetration < 0
    assert hard.penetrate_depth == hard.penetrate_volume == 0.0 and not hard.penetration()
    climb_soft, climb_hard = (env_config(Recipe(task="climb", soft=s)).rewards for s in (True, False))
    assert climb_soft.alive == climb_hard.alive and climb_soft.energy == climb_hard.energy
    assert climb_soft.penetrate_depth == SKILLS["climb"].penetration and climb_hard.penetrate_depth == 0.0
