"""The head depth camera and the depth pipeline (issue 14): hand values of the pipeline, the
latency stream, and the batched renderer against native MuJoCo's and against the planar depth
of a box face computed by hand."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from physics import depth
from physics.depth import DepthConfig, DepthStream
from physics.robots import get as get_robot
from physics.scene import SceneConfig
from physics.sim import BatchedSim, ScanConfig
from physics.terrain import Obstacle, TerrainParams
from physics.world import WorldSpec
from physics.env_config import EnvConfig


def test_pipeline_clips_normalises_crops_and_maps_a_miss_to_far():
    cfg = DepthConfig()
    raw = np.full((2, 60, 106), 0.75, np.float32)
    raw[1] = 0.0  # nothing hit anywhere
    out = np.asarray(depth.process(raw, cfg))
    assert out.shape == (2, 48, 64)
    np.testing.assert_allclose(out[0], 0.5, atol=1e-6)  # 0.75 m of the 1.5 m clip
    np.testing.assert_allclose(out[1], 1.0)  # a miss reads as the far clip, not as 0 m
    far = np.full((1, 60, 106), 3.0, np.float32)
    np.testing.assert_allclose(np.asarray(depth.process(far, cfg)), 1.0)  # beyond the clip
    # the crop drops 15 columns on the left and 11 on the right of the render
    cropped = np.full((1, 60, 106), 0.9, np.float32)
    cropped[..., :15], cropped[..., -11:] = 0.3, 0.1
    np.testing.assert_allclose(np.asarray(depth.process(cropped, cfg)), 0.6, atol=1e-6)
    cropped[..., 15] = 0.3  # the first kept column shows
    assert np.asarray(depth.process(cropped, cfg))[0, :, 0].max() < 0.6 - 1e-3


def test_stream_shows_the_newest_frame_at_least_the_latency_old():
    cfg = DepthConfig()
    assert cfg.history() == 4  # latency up to 0.26 s at 10 Hz
    n = 2
    s = DepthStream.zeros(n, cfg)
    frame = lambda v: jnp.full((n, *cfg.size), v)  # noqa: E731
    s = depth.start(s, jnp.ones(n, bool), frame(0.0), jax.random.PRNGKey(0), cfg)
    assert np.all((np.asarray(s.latency) >= 0.2) & (np.asarray(s.latency) <= 0.26))
    s = s.replace(latency=jnp.array([0.20, 0.26]))
    for k in range(1, 6):  # frames of value k at t = 0.1 k
        s = depth.push(s, frame(float(k)), jnp.full(n, 0.1 * k))
    # at t = 0.52: world 0 (0.20 s late) sees the frame of t <= 0.32 -> 0.3; world 1 (0.26 s) t <= 0.26 -> 0.2
    seen = np.asarray(depth.observe(s, jnp.full(n, 0.52)))[:, 0, 0]
    np.testing.assert_allclose(seen, [3.0, 2.0])
    # a world that starts an episode sees its first frame until a frame is old enough
    s = depth.start(s, jnp.array([True, False]), frame(9.0), jax.random.PRNGKey(1), cfg)
    s = depth.push(s, frame(10.0), jnp.array([0.1, 0.6]))
    seen = np.asarray(depth.observe(s, jnp.array([0.1, 0.6])))[:, 0, 0]
    np.testing.assert_allclose(seen, [9.0, 3.0])


def test_noise_has_the_stated_std_and_stripes_of_the_stated_width():
    cfg = DepthConfig(stripe_prob=0.0)
    raw = np.full((64, 60, 106), 1.0, np.float32)
    raw[:, :10] = 0.0  # nothing hit: far, before the noise
    noisy = np.asarray(depth.add_noise(jax.random.PRNGKey(0), np.asarray(depth.fill_misses(raw, cfg)), cfg))
    assert abs(noisy[:, 10:].std() - cfg.noise_std_near) < 1e-3 and abs(noisy[:, 10:].mean() - 1.0) < 1e-3
    assert np.all(np.asarray(depth.frame(jax.random.PRNGKey(0), raw, cfg))[:, :5] > 0.95)  # a miss reads far
    assert np.array_equal(np.asarray(depth.add_noise(jax.random.PRNGKey(0), raw, DepthConfig(noise=False))), raw)
    striped_cfg = DepthConfig(stripe_prob=1.0, noise_std_near=0.0, noise_std_far=0.0)
    striped = np.asarray(depth.add_noise(jax.random.PRNGKey(1), np.full((16, 60, 106), 1.0, np.float32), striped_cfg))
    for frame in striped:  # one stripe per frame: exactly stripe_width whole columns off 1.0, adjacent
        cols = np.flatnonzero(np.any(frame != 1.0, axis=0))
        values = set(frame[:, cols].ravel().tolist()) if cols.size else {1.0}
        assert values <= set(striped_cfg.stripe_values)
        if 1.0 in striped_cfg.stripe_values and cols.size == 0:
            continue  # the stripe drew the value 1.0
        assert cols.size == striped_cfg.stripe_width and np.all(np.diff(cols) == 1)
        assert np.all(frame[:, cols] == frame[0, cols[0]])


STARTS = (0.8, 1.2)  # m from the spawn point to the box face, one world each


@functools.lru_cache(maxsize=None)
def _render(engine: str):
    """(raw depth (2, h, w), base heights (2,)) of two robots standing at their spawn pose in
    front of a 0.5 m box, rendered by `engine`."""
    world = WorldSpec(get_robot("lite3"), SceneConfig(layout="parkour"), EnvConfig().options)
    terrain = TerrainParams(obstacle=np.full(2, int(Obstacle.BOX)), size=np.full(2, 0.5), start=np.array(STARTS),
                            rough=np.full(2, -1))
    with BatchedSim(world, 2, ScanConfig(enabled=False), nshards=1, engine=engine, camera=True) as sim:
        sim.configure(np.arange(2), np.ones((2, 4)), terrain)
        sim.buf["reset_qpos"][:] = sim.buf["spawn"]
        sim.buf["reset_qvel"][:] = 0.0
        sim.reset(np.arange(2))
        sim.buf["ctrl"][:] = sim.buf["spawn"][:, 7:]
        sim.step(1)  # the camera's pose comes from the kinematics inside a step
        sim.render_depth()
        return sim.buf["depth"].copy(), sim.buf["spawn"][:, 2].copy()


@pytest.mark.parametrize("engine", ["warp", "mujoco"])
def test_camera_sees_a_box_face_at_its_hand_computed_depth(engine):
    cam = get_robot("lite3").camera
    raw, base_z = _render(engine)
    h, w = raw.shape[1:]
    assert (h, w) == (cam.height, cam.width)
    p = np.radians(cam.pitch_deg)
    y = (h / 2 - (np.arange(h) + 0.5)) * 2 * np.tan(np.radians(cam.fovy_deg) / 2) / h  # row height at unit depth
    for k, start in enumerate(STARTS):
        # the face x = start: a ray of row y runs (cos p + y sin p) forward per metre of depth
        expected = (start - cam.pos[0]) / (np.cos(p) + np.sin(p) * y)
        z_hit = base_z[k] + cam.pos[2] + expected * (np.cos(p) * y - np.sin(p))
        rows = (z_hit > 0.02) & (z_hit < 0.48)  # rows that meet the face, not the floor or over the top
        assert rows.sum() > 10
        np.testing.assert_allclose(raw[k, rows, w // 2], expected[rows], atol=2e-3)
        assert np.all(raw[k, 0] == 0.0)  # the top row looks over the box into nothing: a miss


def test_batched_and_native_depth_images_agree_within_a_centimetre():
    far = DepthConfig().far_m
    a, b = (np.asarray(depth.process(_render(engine)[0])) * far for engine in ("warp", "mujoco"))
    assert np.abs(a - b).max() < 0.01
    assert np.any(a == far) and np.any(a < 0.5 * far)  # both misses and near surfaces are in view


def test_env_observes_the_camera_at_its_rate_and_latency():
    """The `depth` group: far everywhere until the episode's first frame is a latency old, then
    the box ahead; frames every depth.period_s (5 policy steps)."""
    from physics.env import BatchedEnv
    from physics.env_config import DomainRandomization
    from learning.recipes import Recipe, env_config

    base = env_config(Recipe(task="climb", nworld=2, obstacle_size=0.4, dr="none", nshards=1))
    cfg = dataclasses.replace(base, depth=DepthConfig(noise=False), obstacle_start=(0.8, 0.8),
                              dr=DomainRandomization(mode="none", friction=None, added_mass=None))
    with BatchedEnv(cfg) as env:
        assert env.obs_dims["depth"] == 48 * 64
        state = env.reset(jax.random.PRNGKey(0))
        hold = np.zeros((2, 12), np.float32)
        seen, frames = [], []
        for _ in range(20):
            state = env.step(state, hold)
            seen.append(np.asarray(env.observe(state)["depth"]).reshape(2, 48, 64))
            frames.append(np.asarray(state.depth.time[:, 0]))
    t = np.array([float(k + 1) * env.dt for k in range(20)])
    latency = np.asarray(state.depth.latency)
    for w in range(2):
        first = np.flatnonzero(np.array(frames)[:, w] > 0)[0]  # the episode's first frame was taken at step `first`
        visible = t >= t[first] + latency[w] - 1e-6
        assert (~visible).sum() >= 10 and visible.sum() >= 3
        assert all(np.all(seen[k][w] == 1.0) for k in np.flatnonzero(~visible))  # blank before
        assert all(seen[k][w].min() < 0.8 for k in np.flatnonzero(visible))  # the 0.4 m box 0.6 m ahead
    times = np.unique(np.array(frames)[:, 0])
    np.testing.assert_allclose(np.diff(times[times > 0]), 5 * env.dt, atol=1e-6)
