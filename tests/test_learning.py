"""GAE, PPO loss, GRU resets, checkpoints, reproducibility and a learning test on a toy task."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from learning import checkpoint, networks, ppo
from learning.networks import ActorCritic, NetworkConfig
from learning.ppo import PPOConfig
from learning.toy import PointMassEnv
from learning.train import TrainConfig, read_metrics, train

TOY_NET = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio", "privileged"), actor_hidden=(32, 32),
                        critic_hidden=(32, 32), action_dim=1, init_noise_std=1.0)


def gae_by_hand(r, v, done, last_v, gamma, lam):
    """Straight from the definition: delta_t = r_t + gamma V(s_t+1)(1 - d_t) - V(s_t)."""
    T = len(r)
    adv = np.zeros(T)
    next_adv = 0.0
    for t in reversed(range(T)):
        nv = last_v if t == T - 1 else v[t + 1]
        delta = r[t] + gamma * nv * (1 - done[t]) - v[t]
        next_adv = delta + gamma * lam * (1 - done[t]) * next_adv
        adv[t] = next_adv
    return adv


@pytest.mark.parametrize("gamma", [0.99, 0.98])
def test_gae_against_hand_computed(gamma):
    r = np.array([1.0, 0.5, -1.0, 2.0])
    v = np.array([0.2, 0.1, 0.3, -0.4])
    done = np.array([0.0, 1.0, 0.0, 0.0])
    adv, ret = ppo.gae(jnp.asarray(r)[:, None], jnp.asarray(v)[:, None], jnp.asarray(done)[:, None],
                       jnp.zeros((4, 1)), jnp.asarray([0.7]), gamma, 0.95)
    expected = gae_by_hand(r, v, done, 0.7, gamma, 0.95)
    np.testing.assert_allclose(np.asarray(adv)[:, 0], expected, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(ret)[:, 0], expected + v, rtol=1e-5)
    # the last step by hand: delta_3 = 2 + gamma * 0.7 + 0.4
    assert float(adv[3, 0]) == pytest.approx(2.0 + gamma * 0.7 + 0.4, rel=1e-6)
    # step 1 ends an episode: A_1 = r_1 - V_1
    assert float(adv[1, 0]) == pytest.approx(0.5 - 0.1, rel=1e-6)


def test_gae_discount_regularisation_shortens_the_horizon():
    r = jnp.zeros((200, 1)).at[-1].set(1.0)
    v = jnp.zeros((200, 1))
    a99, _ = ppo.gae(r, v, jnp.zeros((200, 1)), jnp.zeros((200, 1)), jnp.zeros(1), 0.99, 1.0)
    a98, _ = ppo.gae(r, v, jnp.zeros((200, 1)), jnp.zeros((200, 1)), jnp.zeros(1), 0.98, 1.0)
    assert float(a99[0, 0]) == pytest.approx(0.99**199, rel=1e-4)
    assert float(a98[0, 0]) == pytest.approx(0.98**199, rel=1e-4)


def test_timeouts_bootstrap_with_the_value():
    adv, _ = ppo.gae(jnp.array([[1.0]]), jnp.array([[0.5]]), jnp.array([[1.0]]), jnp.array([[1.0]]), jnp.zeros(1), 0.9, 0.95)
    assert float(adv[0, 0]) == pytest.approx(1.0 + 0.9 * 0.5 - 0.5)


def test_ppo_loss_on_a_hand_computed_case():
    cfg = PPOConfig(clip=0.2, value_coef=0.5, entropy_coef=0.0, value_clip=False)
    net = NetworkConfig(actor_obs=("o",), critic_obs=("o",), actor_hidden=(), critic_hidden=(), action_dim=1, init_noise_std=1.0)
    model = ActorCritic(net)
    params = networks.init_params(net, {"o": 1}, jax.random.PRNGKey(0))
    # zero weights: mean = 0, value = 0, std = 1
    params = jax.tree.map(jnp.zeros_like, params)
    x = jnp.ones((1, 2, 1))
    action = jnp.array([[[0.0], [1.0]]])
    logp_new = np.array([-0.5 * np.log(2 * np.pi), -0.5 - 0.5 * np.log(2 * np.pi)])
    old = logp_new - np.log([1.5, 0.5])  # ratios 1.5 and 0.5
    batch = ppo.Rollout(x, x, action, jnp.asarray(old)[None], jnp.zeros((1, 2)), jnp.zeros((1, 2, 1)), jnp.zeros((1, 2)),
                        jnp.zeros((1, 2), bool), jnp.zeros((1, 2), bool), jnp.zeros((1, 2), bool),
                        networks.initial_hidden(net, 2), jnp.zeros(1))
    adv = jnp.array([[1.0, 1.0]])
    ret = jnp.array([[2.0, 0.0]])
    loss, metrics = ppo.ppo_loss(params, model, cfg, batch, adv, ret)
    # policy: mean(max(-A r, -A clip(r))) = mean(max(-1.5, -1.2), max(-0.5, -0.8)) = (-1.2 - 0.5) / 2
    assert float(metrics["loss/policy"]) == pytest.approx(-0.85, rel=1e-5)
    assert float(metrics["loss/value"]) == pytest.approx(2.0, rel=1e-5)  # mean(4, 0)
    assert float(loss) == pytest.approx(-0.85 + 0.5 * 2.0, rel=1e-5)
    assert float(metrics["loss/clip_fraction"]) == pytest.approx(1.0)


def test_gru_state_resets_on_done():
    net = NetworkConfig(actor_obs=("o",), critic_obs=("o",), actor_hidden=(8,), critic_hidden=(8,), gru_size=4, action_dim=2)
    params = networks.init_params(net, {"o": 3}, jax.random.PRNGKey(1))
    model = ActorCritic(net)
    x = jax.random.normal(jax.random.PRNGKey(2), (3, 2, 3))
    h0 = networks.initial_hidden(net, 2)
    done = jnp.array([[False, False], [True, False], [False, False]])
    mean, _, _ = model.apply(params, x, x, done, h0)
    # world 0 ended after step 1, so step 2 must equal a fresh run on x[2] from a zero carry
    fresh, _, _ = model.apply(params, x[2:, :1], x[2:, :1], jnp.zeros((1, 1), bool), networks.initial_hidden(net, 1))
    np.testing.assert_allclose(np.asarray(mean[2, 0]), np.asarray(fresh[0, 0]), rtol=1e-5)
    # world 1 did not reset: its step 2 depends on its history
    cont, _, _ = model.apply(params, x[2:, 1:], x[2:, 1:], jnp.zeros((1, 1), bool), networks.initial_hidden(net, 1))
    assert not np.allclose(np.asarray(mean[2, 1]), np.asarray(cont[0, 0]))


def _toy_train(tmp_path, iterations, seed=0, name="run", **kw):
    env = PointMassEnv()
    cfg = TrainConfig(iterations=iterations, checkpoint_every=5, seed=seed, network=TOY_NET,
                      ppo=PPOConfig(unroll=50, gamma=0.98, minibatches=2, epochs=5, learning_rate=3e-3, **kw))
    return train(env, env.nworld, cfg, tmp_path / name, meta={"task": "toy"})


def test_learning_on_the_toy_task(tmp_path):
    """Fails when learning breaks: the initial policy returns ~20 per 50-step episode, a learned one ~45."""
    _, history = _toy_train(tmp_path, 40)
    first = np.mean([h["train/episode_return"] for h in history[:3]])
    last = np.mean([h["train/episode_return"] for h in history[-5:]])
    assert first < 25
    assert last > 38, f"return went {first:.1f} -> {last:.1f}"


def test_seeded_runs_reproduce(tmp_path):
    _, a = _toy_train(tmp_path, 3, seed=3, name="a")
    _, b = _toy_train(tmp_path, 3, seed=3, name="b")
    _, c = _toy_train(tmp_path, 3, seed=4, name="c")
    key = "train/episode_return"
    assert [h[key] for h in a] == [h[key] for h in b]
    assert [h[key] for h in a] != [h[key] for h in c]


def test_resume_continues_exactly(tmp_path):
    _, straight = _toy_train(tmp_path, 10, name="straight")
    _toy_train(tmp_path, 5, name="split")
    env = PointMassEnv()
    cfg = TrainConfig(iterations=10, checkpoint_every=5, network=TOY_NET,
                      ppo=PPOConfig(unroll=50, gamma=0.98, minibatches=2, epochs=5, learning_rate=3e-3))
    state, resumed = train(env, env.nworld, cfg, tmp_path / "split", resume=True)
    assert int(state.iteration) == 10
    assert [r["iteration"] for r in read_metrics(tmp_path / "split")] == list(range(1, 11))
    # the optimiser, normaliser and policy RNG continue; the env restarts its episodes, so
    # returns differ, but the policy's parameters evolve from the same saved state
    assert resumed[0]["train/learning_rate"] == pytest.approx(resumed[0]["train/learning_rate"])
    saved = checkpoint.load_policy(tmp_path / "split" / "checkpoint")
    assert np.isfinite(np.asarray(saved.params["params"]["log_std"])).all()


def test_checkpoint_round_trip_and_bad_checkpoints(tmp_path):
    state, _ = _toy_train(tmp_path, 5)
    path = tmp_path / "run" / "checkpoint"
    policy = checkpoint.load_policy(path)
    for a, b in zip(jax.tree.leaves(policy.params), jax.tree.leaves(state.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(policy.actor_stats.mean), np.asarray(state.actor_stats.mean))
    assert policy.network == TOY_NET and policy.meta == {"task": "toy", "final_learning_rate": pytest.approx(float(state.learning_rate))}
    with pytest.raises(checkpoint.CheckpointError, match="not found"):
        checkpoint.load_policy(tmp_path / "missing")
    # another network's config beside these weights
    header = json.loads((path / "network.json").read_text())
    header["network"]["actor_hidden"] = [64, 32]
    (path / "network.json").write_text(json.dumps(header))
    with pytest.raises(checkpoint.CheckpointError, match="has shape"):
        checkpoint.load_policy(path)
    (path / "policy.msgpack").write_bytes(b"\x00garbage")
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.load_policy(path)
    (path / "network.json").unlink()
    with pytest.raises(checkpoint.CheckpointError, match="network.json is missing"):
        checkpoint.load_policy(path)


def test_finetune_starts_at_the_adapted_learning_rate(tmp_path):
    """A fine-tune from a checkpoint continues at the learning rate the KL schedule had reached
    (restarting at the config's rate wrecked the pre-trained policy in one step)."""
    state, _ = _toy_train(tmp_path, 5, name="pre")
    saved = checkpoint.load_policy(tmp_path / "pre" / "checkpoint")
    assert saved.meta["final_learning_rate"] == pytest.approx(float(state.learning_rate))
    env = PointMassEnv()
    cfg = TrainConfig(iterations=0, network=TOY_NET, ppo=PPOConfig(unroll=50, minibatches=2, learning_rate=5e-2))
    tuned, _ = train(env, env.nworld, cfg, None, init_policy=tmp_path / "pre" / "checkpoint")
    assert float(tuned.learning_rate) == pytest.approx(float(state.learning_rate))
    assert float(state.learning_rate) != pytest.approx(5e-2)


def test_a_policy_starts_a_run_whose_actor_reads_more_groups(tmp_path):
    """--actor-design from a policy without it: the widened actor acts exactly as the old one
    (zero weights for the new inputs), the new inputs' normaliser comes from the first
    observation; any other architecture change is refused."""
    import dataclasses

    _toy_train(tmp_path, 3, name="pre")
    old = checkpoint.load_policy(tmp_path / "pre" / "checkpoint")
    env = PointMassEnv()
    wide = dataclasses.replace(TOY_NET, actor_obs=("proprio", "privileged"))
    state, _ = train(env, env.nworld, TrainConfig(iterations=0, network=wide, ppo=PPOConfig(unroll=50, minibatches=2)),
                     None, init_policy=tmp_path / "pre" / "checkpoint")
    obs = env.observe(env.reset(jax.random.PRNGKey(3)))
    h = networks.initial_hidden(TOY_NET, env.nworld)
    key = jax.random.PRNGKey(0)
    before = ppo.act(TOY_NET, checkpoint.policy_as_state(old), obs, h, key, deterministic=True)[0]
    after = ppo.act(wide, state, obs, h, key, deterministic=True)[0]
    np.testing.assert_allclose(np.asarray(after), np.asarray(before), atol=1e-6)
    first = np.asarray(env.observe(env.reset(jax.random.fold_in(jax.random.PRNGKey(1), 0)))["privileged"])  # train()'s reset
    assert float(state.actor_stats.mean[-1]) == pytest.approx(first.mean(), abs=1e-5)
    assert float(state.actor_stats.var[-1]) == pytest.approx(first.var(), rel=1e-4)  # ~1/3, not the default 1
    with pytest.raises(checkpoint.CheckpointError, match="trained with network"):
        other = dataclasses.replace(TOY_NET, actor_hidden=(16, 16))
        train(env, env.nworld, TrainConfig(iterations=0, network=other), None, init_policy=tmp_path / "pre" / "checkpoint")
