"""learning.camera_scan: the camera's view of the height scan as an observation group (hand values
of a fake env whose scan reads the step it was taken at), and a scan policy started on it."""

import types

import numpy as np
import pytest

from learning.networks import NetworkConfig


class _FakeEnv:
    """Two worlds; world 1's episode ends at global step 20 (it restarts at episode step 0). Its
    scan reads the global step it was taken at."""

    def __init__(self, depth_cfg=None):
        from physics.sim import ScanConfig

        self.cfg = types.SimpleNamespace(depth=depth_cfg, scan=ScanConfig())
        self.dt = 0.02
        self.obs_dims = {"proprio": 3, "height_scan": len(self.cfg.scan.points())}

    def _state(self, step, total, done):
        import jax.numpy as jnp

        return types.SimpleNamespace(step=jnp.asarray(step), total_steps=jnp.asarray(total), done=jnp.asarray(done))

    def reset(self, key, levels=None, stagger=False):
        return self._state([0, 0], 0, [False, False])

    def step(self, state, action):
        total = int(state.total_steps) + 1
        step = np.asarray(state.step) + 1
        done = [False, total == 20]
        if done[1]:
            step[1] = 0
        return self._state(step, total, done)

    def snapshot(self, state):
        return {"state": {"step": state.step, "total_steps": state.total_steps, "done": state.done}}

    def restore(self, snapshot):
        s = snapshot["state"]
        return self._state(s["step"], s["total_steps"], s["done"])

    def observe(self, state):
        import jax.numpy as jnp

        n = self.obs_dims["height_scan"]
        return {"proprio": jnp.zeros((2, 3)), "height_scan": jnp.full((2, n), float(state.total_steps))}


def test_the_camera_scan_is_the_scan_of_the_step_its_frame_would_be_taken_at():
    """CameraScanEnv without a renderer: frames at the camera's 10 Hz after every 5th step, a
    world's view the scan of the newest frame at least its latency old (world 0: 0.22 s, world
    1: 0.20 s), the rows nearer than 0.75 m zeroed; an episode start sees its first scan until a
    frame of the new episode is old enough; the other groups are the env's."""
    import jax.numpy as jnp

    from learning.camera_scan import GROUP, CameraScanEnv

    env = CameraScanEnv(_FakeEnv())
    near = env.cfg.scan.points()[:, 0] < 0.75
    assert env.obs_dims[GROUP] == env.obs_dims["height_scan"] and 0 < near.sum() < len(near)
    state = env.reset(None)
    env._clock.stream = env._clock.stream.replace(latency=jnp.asarray([0.22, 0.20]))
    seen = {0: np.asarray(env.observe(state)[GROUP])}
    for g in range(1, 37):
        state = env.step(state, None)
        if g == 20:  # world 1's new episode drew a latency: set it as the hand values take it
            env._clock.stream = env._clock.stream.replace(latency=jnp.asarray([0.22, 0.20]))
        obs = env.observe(state)
        seen[g] = np.asarray(obs[GROUP])
        assert np.all(np.asarray(obs["height_scan"]) == g)
    assert all(np.all(s[:, near] == 0) for s in seen.values())
    # world 0: frames at steps 5, 10, ...; step g shows the newest at or before g - 11 (the start's below 5)
    assert [seen[g][0, -1] for g in (0, 10, 11, 15, 16, 25, 30, 31)] == [0, 0, 0, 0, 5, 10, 15, 20]
    # world 1: step 15-19 show step 5's; from 20 its new episode shows its first scan (20) until a
    # frame of it is 0.2 s old: 30 shows 20's (taken at the start), 35 the one taken at 25
    assert [seen[g][1, -1] for g in (15, 19, 20, 29, 30, 35, 36)] == [5, 5, 20, 20, 20, 25, 25]
    with pytest.raises(RuntimeError, match="last reset, step or restore"):
        env.observe(env.env.reset(None))


def test_with_a_renderer_the_camera_scan_follows_its_frames():
    """An env that renders keeps the frames' times in its state (state.depth): the view reads
    those. Here every frame was taken at time 0 with no latency, so 19 steps in a world shows the
    oldest scan the view keeps (18 steps back: step 1's), where its own clock would show step 5's."""
    import jax
    import jax.numpy as jnp

    from learning.camera_scan import GROUP, CameraScanEnv
    from physics import depth
    from physics.depth import DepthConfig, DepthStream

    cam = DepthConfig(size=(2, 2))
    stream = depth.start(DepthStream.zeros(2, cam), jnp.ones(2, bool), jnp.zeros((2, 2, 2)), jax.random.PRNGKey(0), cam)
    stream = stream.replace(latency=jnp.zeros(2))

    class Rendering(_FakeEnv):
        def _state(self, step, total, done):
            return types.SimpleNamespace(**vars(super()._state(step, total, done)), depth=stream)

    env = CameraScanEnv(Rendering(cam))
    far = env.cfg.scan.points()[:, 0] >= 0.75
    state = env.reset(None)
    for _ in range(19):  # before world 1's episode ends
        state = env.step(state, None)
    assert np.all(np.asarray(env.observe(state)[GROUP])[:, far] == 1.0)


def test_a_scan_policy_started_on_the_camera_scan_acts_on_the_view_as_on_the_scan(tmp_path):
    """camera_start: the same weights with the actor reading the view in the scan's place: its
    action on a view equals the scan policy's on that scan, its value the scan policy's on the
    env's scan (the critic keeps it)."""
    import jax
    import jax.numpy as jnp

    from learning import checkpoint, networks, ppo
    from learning.camera_scan import GROUP, camera_start

    dims = {"proprio": 45, "height_scan": 12}
    net = NetworkConfig(actor_obs=("proprio", "height_scan"), critic_obs=("proprio", "height_scan"), gru_size=8,
                        actor_hidden=(16,), critic_hidden=(16,))
    rng = np.random.default_rng(0)
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    stats = lambda n: ppo.RunningStats(jnp.asarray(rng.normal(size=n), jnp.float32),  # noqa: E731
                                       jnp.asarray(rng.uniform(0.5, 2.0, n), jnp.float32), jnp.asarray(100.0))
    state = state.replace(actor_stats=stats(57), critic_stats=stats(57))
    checkpoint.save(tmp_path / "scan", state, net, dims, {})
    started = checkpoint.load_policy(camera_start(tmp_path / "scan", tmp_path / "cam"))
    assert started.network.actor_obs == ("proprio", GROUP) and started.network.critic_obs == net.critic_obs
    scan_policy = checkpoint.load_policy(tmp_path / "scan")
    obs = {"proprio": jnp.asarray(rng.random((5, 45)), jnp.float32), "height_scan": jnp.asarray(rng.random((5, 12)), jnp.float32)}
    view = jnp.asarray(rng.random((5, 12)), jnp.float32)
    h = networks.initial_hidden(net, 5)
    key = jax.random.PRNGKey(1)
    got = ppo.act(started.network, checkpoint.policy_as_state(started), {**obs, GROUP: view}, h, key, deterministic=True)
    on_view = ppo.act(net, checkpoint.policy_as_state(scan_policy), {**obs, "height_scan": view}, h, key, deterministic=True)
    on_scan = ppo.act(net, checkpoint.policy_as_state(scan_policy), obs, h, key, deterministic=True)
    np.testing.assert_allclose(np.asarray(got[0]), np.asarray(on_view[0]), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.asarray(got[2]), np.asarray(on_scan[2]), rtol=1e-6, atol=1e-7)
    assert not np.allclose(np.asarray(on_view[0]), np.asarray(on_scan[0]))


def test_cli_pretrain_camera_scan_starts_from_a_scan_policy_and_resumes(tmp_path):
    """`cli pretrain --camera-scan --init P`: the run's actor reads the view where P's read the
    scan, the config and checkpoint record it, and a resume goes on with it; a start without
    --init or from a privileged teacher is refused."""
    import json

    from learning.camera_scan import GROUP
    from learning.checkpoint import load_policy
    from learning.train import read_metrics
    from tests.test_cli_train import PRETRAIN, _in_process, _refused

    run, walk = tmp_path / "cam", "assets/policies/walk-pretrained"
    result = _in_process(*PRETRAIN, "--camera-scan", "--init", walk, "--iterations", "1", "--out", str(run))
    assert result.returncode == 0, result.stderr[-2000:]
    result = _in_process("pretrain", "--resume", str(run), "--iterations", "2")
    assert result.returncode == 0, result.stderr[-2000:]
    policy = load_policy(run / "checkpoint")
    assert policy.network.actor_obs == ("proprio", GROUP) and "height_scan" in policy.network.critic_obs
    assert policy.meta["camera_scan"] == {"x": 0.75} and GROUP in policy.obs_dims
    config = json.loads((run / "config.json").read_text())
    assert config["camera_scan"] == {"x": 0.75} and len(config["resumes"]) == 1
    assert [r["iteration"] for r in read_metrics(run)] == [1, 2]
    assert "pass --init" in _refused(*PRETRAIN, "--camera-scan", "--out", str(tmp_path / "x"))
    assert "privileged groups" in _refused(*PRETRAIN, "--camera-scan", "--init", "assets/policies/run-teacher",
                                          "--out", str(tmp_path / "y"))


@pytest.mark.parametrize("gru_size", [0, 8])
def test_a_critic_that_read_the_view_starts_ready_for_the_envs_scan_with_the_same_values(tmp_path, gru_size):
    """camera_start of a student whose critic read the camera's view (5 scan inputs never varied,
    their normalised value 0): those inputs get zero first-layer weights and the median statistics
    of the scan's other inputs, so the value on the env's scan (anything there) is the old value
    with them at their old mean; the actor and every other input are untouched. A start without
    flat inputs is unchanged."""
    import jax
    import jax.numpy as jnp

    from learning import checkpoint, networks, ppo
    from learning.camera_scan import GROUP, camera_start

    dims = {"proprio": 45, "height_scan": 12}
    net = NetworkConfig(actor_obs=("proprio", "height_scan"), critic_obs=("proprio", "height_scan"), actor_hidden=(16,),
                        critic_hidden=(16,), gru_size=gru_size)
    rng = np.random.default_rng(0)
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    mean = jnp.asarray(rng.normal(size=57), jnp.float32).at[45:50].set(0.0)
    var = jnp.asarray(rng.uniform(0.5, 2.0, 57), jnp.float32).at[45:50].set(1e-11)  # 5 scan rows flat
    for name, v in (("flat", var), ("ground", var.at[45:50].set(1.0))):
        checkpoint.save(tmp_path / name, state.replace(critic_stats=state.critic_stats.replace(mean=mean, var=v)), net, dims, {})
    old = checkpoint.load_policy(tmp_path / "flat")
    new = checkpoint.load_policy(camera_start(tmp_path / "flat", tmp_path / "cam"))
    assert new.meta["camera_start_revived_critic_inputs"] == 5
    np.testing.assert_allclose(np.asarray(new.critic_stats.mean[45:50]), np.median(np.asarray(mean[50:57])), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(new.critic_stats.var[45:50]), np.median(np.asarray(var[50:57])), rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(new.critic_stats.var[50:]), np.asarray(var[50:]))
    obs = {"proprio": jnp.asarray(rng.random((5, 45)), jnp.float32), "height_scan": jnp.asarray(rng.random((5, 12)), jnp.float32)}
    h, key = networks.initial_hidden(net, 5), jax.random.PRNGKey(1)
    got = ppo.act(new.network, checkpoint.policy_as_state(new), {**obs, GROUP: obs["height_scan"]}, h, key, deterministic=True)
    as_seen = {**obs, "height_scan": obs["height_scan"].at[:, :5].set(0.0)}  # the old critic's view: zero there
    before = ppo.act(net, checkpoint.policy_as_state(old), as_seen, h, key, deterministic=True)
    np.testing.assert_allclose(np.asarray(got[2]), np.asarray(before[2]), rtol=1e-5, atol=1e-6)  # the value
    on_scan = ppo.act(net, checkpoint.policy_as_state(old), obs, h, key, deterministic=True)
    np.testing.assert_allclose(np.asarray(got[0]), np.asarray(on_scan[0]), rtol=1e-6, atol=1e-7)  # the actor's mean
    assert not np.allclose(np.asarray(on_scan[2]), np.asarray(before[2]))  # the old critic saturated on the env's scan
    kept = checkpoint.load_policy(camera_start(tmp_path / "ground", tmp_path / "cam2"))
    assert kept.meta["camera_start_revived_critic_inputs"] == 0
    np.testing.assert_array_equal(np.asarray(kept.critic_stats.var), np.asarray(var.at[45:50].set(1.0)))


def test_evaluation_shows_each_policy_the_scan_it_read_in_training():
    """camera_scan.for_policy, what cli eval wraps its env with: a camera-scan policy (actor reads
    GROUP) gets GROUP beside the env's scan; a student distilled on the camera's view
    (learning.distill.view_meta in its meta) gets the view in the scan's place, at its x; any
    other scan policy gets the env itself."""
    from learning.camera_scan import GROUP, CameraScanEnv, camera_network, for_policy
    from learning.distill import DistillConfig, view_meta

    net = NetworkConfig(actor_obs=("proprio", "height_scan"), critic_obs=("proprio", "height_scan"))
    assert view_meta(DistillConfig(network=net)) == {}
    meta = view_meta(DistillConfig(network=net, scan_view="camera", camera_scan_x=0.9))
    assert meta == {"scan_view": {"x": 0.9}}

    def policy(network, meta):
        return types.SimpleNamespace(network=network, meta=meta)

    raw = _FakeEnv()
    assert for_policy(policy(net, {}), raw) is raw
    cam = for_policy(policy(camera_network(net), {"camera_scan": {"x": 0.6}}), raw)
    assert isinstance(cam, CameraScanEnv) and set(cam.obs_dims) == {"proprio", "height_scan", GROUP}
    view = for_policy(policy(net, meta), raw)
    assert isinstance(view, CameraScanEnv) and view.obs_dims == raw.obs_dims
    state = view.reset(None)
    for _ in range(15):
        state = view.step(state, None)
    scan = np.asarray(view.observe(state)["height_scan"])
    near = raw.cfg.scan.points()[:, 0] < 0.9
    assert np.all(scan[:, near] == 0) and np.all(scan[:, ~near] < 15)  # out of view, and a late frame's
    with pytest.raises(ValueError, match="goes into"):
        CameraScanEnv(raw, into="depth")


def test_a_restored_camera_scan_env_goes_on_seeing_as_the_unbroken_one():
    """CameraScanEnv.snapshot keeps the view's frame clock (its latency draws too) and scan
    history: an env restored from a snapshot taken at step 12 shows, step by step, what the
    unbroken env shows, through world 1's episode end at 20 (a new latency drawn); a snapshot
    without them (an older checkpoint) restarts the view as at an episode start."""
    import jax
    from flax import serialization

    from learning.camera_scan import GROUP, CameraScanEnv

    env = CameraScanEnv(_FakeEnv(), seed=3)
    state = env.reset(None)
    for _ in range(12):
        state = env.step(state, None)
    # through bytes, as a checkpoint's collector.msgpack
    snap = serialization.msgpack_restore(serialization.to_bytes(jax.device_get(env.snapshot(state))))
    with pytest.raises(RuntimeError, match="snapshots the state"):
        env.snapshot(env.env.reset(None))
    other = CameraScanEnv(_FakeEnv(), seed=9)
    other.reset(None)
    again = other.restore(snap)
    np.testing.assert_array_equal(np.asarray(other.observe(again)[GROUP]), np.asarray(env.observe(state)[GROUP]))
    shown, late = [], []
    for _ in range(12, 30):
        state, again = env.step(state, None), other.step(again, None)
        shown.append(np.asarray(env.observe(state)[GROUP]))
        np.testing.assert_array_equal(np.asarray(other.observe(again)[GROUP]), shown[-1])
    assert len({float(v[1, -1]) for v in shown}) > 2  # the view moved on, past world 1's new episode
    fresh = CameraScanEnv(_FakeEnv(), seed=3)
    fresh.reset(None)
    plain = fresh.restore({"state": snap["state"]})
    seen = np.asarray(fresh.observe(plain)[GROUP])
    assert np.all(seen[:, ~(fresh.cfg.scan.points()[:, 0] < 0.75)] == 12)  # as at a start: this step's scan
