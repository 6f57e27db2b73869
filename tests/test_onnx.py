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


def test_an_image_actor_is_refused_by_name():
    net = NetworkConfig(actor_obs=("proprio", "depth"))
    dims = {**DIMS, "depth": 48 * 64}
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    policy = Policy(net, dims, {}, state.params, state.actor_stats, state.critic_stats)
    with pytest.raises(OnnxExportError, match="depth"):
        export_actor(policy, "/tmp/never.onnx")
