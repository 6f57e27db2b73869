"""The actor exported as ONNX acts as the JAX policy does (onnxruntime, 1e-5), MLP and GRU,
with its normaliser inside the graph."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from learning import networks, ppo
from learning.checkpoint import Policy
from learning.networks import NetworkConfig
from learning.onnx_export import OnnxExportError, export_actor
from learning.ppo import RunningStats

DIMS = {"proprio": 45, "height_scan": 132, "explicit_privileged": 3, "privileged": 13}


def _policy(net: NetworkConfig) -> Policy:
    state = ppo.init_state(ppo.PPOConfig(), net, DIMS, jax.random.PRNGKey(0))
    k1, k2 = jax.random.split(jax.random.PRNGKey(5))
    d = state.actor_stats.mean.shape[0]
    stats = RunningStats(jax.random.normal(k1, (d,)), jnp.exp(jax.random.normal(k2, (d,))), jnp.asarray(100.0))
    return Policy(net, DIMS, {}, state.params, stats, state.critic_stats)


@pytest.mark.parametrize("gru", [0, 16])
def test_onnx_actor_matches_the_jax_policy(tmp_path, gru):
    import onnxruntime

    net = NetworkConfig(gru_size=gru, actor_hidden=(64, 32) if gru else (256, 128, 64))
    policy = _policy(net)
    path, side = export_actor(policy, tmp_path / "policy.onnx", {"robot": "lite3"})
    assert json.loads(side.read_text())["inputs"][0] == {"name": "proprio", "dim": 45}
    session = onnxruntime.InferenceSession(str(path))
    rng = np.random.default_rng(0)
    obs = {g: (3.0 * rng.normal(size=(5, d))).astype(np.float32) for g, d in DIMS.items()}  # some inputs at the clip
    h = networks.initial_hidden(net, 5)
    h = (jnp.asarray(rng.normal(size=h[0].shape), jnp.float32), h[1]) if gru else h
    view = ppo.TrainState(policy.params, None, policy.actor_stats, policy.critic_stats, jnp.asarray(0.0), jax.random.PRNGKey(0),
                          jnp.asarray(0))
    action, _, _, _, h_next, _, _ = ppo.act(net, view, {k: jnp.asarray(v) for k, v in obs.items()}, h, jax.random.PRNGKey(1),
                                            deterministic=True)
    feed = {g: obs[g] for g in net.actor_obs} | ({"h": np.asarray(h[0])} if gru else {})
    out = session.run(None, feed)
    np.testing.assert_allclose(out[0], np.asarray(action), atol=1e-5, rtol=1e-5)
    if gru:
        np.testing.assert_allclose(out[1], np.asarray(h_next[0]), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("gru", [0, 16])
def test_a_depth_students_actor_with_its_image_encoder_matches_the_jax_policy(tmp_path, gru):
    """The image group passes the normaliser by and the CNN (conv, max-pool, LeakyReLU, dense)
    is in the graph: the ONNX actor acts as ppo.act on the student's inputs."""
    import onnxruntime

    net = NetworkConfig(actor_obs=("proprio", "depth"), gru_size=gru, actor_hidden=(64, 32))
    dims = {**DIMS, "depth": 48 * 64}
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    k1, k2 = jax.random.split(jax.random.PRNGKey(5))
    d = state.actor_stats.mean.shape[0]
    stats = RunningStats(jax.random.normal(k1, (d,)), jnp.exp(jax.random.normal(k2, (d,))), jnp.asarray(100.0))
    policy = Policy(net, dims, {}, state.params, stats, state.critic_stats)
    path, side = export_actor(policy, tmp_path / "student.onnx")
    assert [i["name"] for i in json.loads(side.read_text())["inputs"]] == ["proprio", "depth"] + (["h"] if gru else [])
    rng = np.random.default_rng(1)
    obs = {g: (3.0 * rng.normal(size=(4, d))).astype(np.float32) for g, d in DIMS.items()}  # the critic's too
    obs["depth"] = rng.random((4, 48 * 64)).astype(np.float32)
    h = networks.initial_hidden(net, 4)
    h = (jnp.asarray(rng.normal(size=h[0].shape), jnp.float32), h[1]) if gru else h
    view = ppo.TrainState(policy.params, None, policy.actor_stats, policy.critic_stats, jnp.asarray(0.0),
                          jax.random.PRNGKey(0), jnp.asarray(0))
    action, _, _, _, h_next, _, _ = ppo.act(net, view, {k: jnp.asarray(v) for k, v in obs.items()}, h,
                                            jax.random.PRNGKey(1), deterministic=True)
    feed = {g: obs[g] for g in net.actor_obs} | ({"h": np.asarray(h[0])} if gru else {})
    out = onnxruntime.InferenceSession(str(path)).run(None, feed)
    np.testing.assert_allclose(out[0], np.asarray(action), atol=1e-5, rtol=1e-5)
    if gru:
        np.testing.assert_allclose(out[1], np.asarray(h_next[0]), atol=1e-5, rtol=1e-5)


def test_two_image_groups_are_refused_by_name(monkeypatch):
    monkeypatch.setattr(networks, "IMAGE_GROUPS", ("depth", "height_scan"))
    net = NetworkConfig(actor_obs=("proprio", "height_scan", "depth"))
    policy = Policy(net, {**DIMS, "depth": 48 * 64}, {}, {"params": {}}, None, None)
    with pytest.raises(OnnxExportError, match="2 image groups"):
        export_actor(policy, "/tmp/never.onnx")


def test_cli_export_of_the_shipped_depth_student_states_its_camera_and_pipeline(tmp_path):
    """`cli export-policy` of the shipped depth student: the ONNX inputs are its actor's groups, and
    the sidecar states the camera (render size, field of view, pose), the pipeline that turns the
    render into the `depth` input, and apart from it the noise that only training adds."""
    import contextlib
    import io

    import onnxruntime

    from cli.main import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["export-policy", "--checkpoint", "assets/policies/parkour-student", "--onnx",
                     str(tmp_path / "student.onnx")]) == 0
    side = json.loads((tmp_path / "student.json").read_text())
    assert [i["name"] for i in side["inputs"]] == ["proprio", "depth", "h"]
    assert (side["camera"]["width"], side["camera"]["height"], side["camera"]["hfov_deg"]) == (106, 60, 87.0)
    assert side["depth_pipeline"]["size"] == [48, 64] and "noise_std_near" not in side["depth_pipeline"]
    assert side["depth_training_noise"]["noise"] is True
    session = onnxruntime.InferenceSession(str(tmp_path / "student.onnx"))
    assert [i.name for i in session.get_inputs()] == ["proprio", "depth", "h"]
