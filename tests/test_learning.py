"""GAE, PPO loss, GRU resets, checkpoints, reproducibility and a learning test on a toy task."""

import dataclasses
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
    first = jnp.array([[False, False], [False, False], [True, False]])  # world 0: a new episode at step 2
    mean, _, _ = model.apply(params, x, x, first, h0)
    # world 0 starts an episode at step 2, so step 2 must equal a fresh run on x[2] from a zero carry
    fresh, _, _ = model.apply(params, x[2:, :1], x[2:, :1], jnp.zeros((1, 1), bool), networks.initial_hidden(net, 1))
    np.testing.assert_allclose(np.asarray(mean[2, 0]), np.asarray(fresh[0, 0]), rtol=1e-5)
    # world 1 did not reset: its step 2 depends on its history
    cont, _, _ = model.apply(params, x[2:, 1:], x[2:, 1:], jnp.zeros((1, 1), bool), networks.initial_hidden(net, 1))
    assert not np.allclose(np.asarray(mean[2, 1]), np.asarray(cont[0, 0]))


def test_elu_has_the_values_and_derivative_of_the_textbook_elu():
    """networks.elu reuses its output for the derivative: check both against the definition
    (x for x > 0, e^x - 1 below; derivative 1 and e^x) at hand-picked points and a dense grid."""
    x = np.array([-20.0, -3.0, -1.0, -1e-3, 0.0, 1e-3, 0.5, 7.0], np.float32)
    expected = np.where(x > 0, x, np.expm1(x))
    slope = np.where(x > 0, 1.0, np.exp(x))
    np.testing.assert_allclose(np.asarray(networks.elu(jnp.asarray(x))), expected, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.asarray(jax.vmap(jax.grad(networks.elu))(jnp.asarray(x))), slope, rtol=1e-6, atol=1e-7)
    grid = jnp.linspace(-30.0, 5.0, 10001)
    np.testing.assert_array_equal(np.asarray(jax.vmap(jax.grad(networks.elu))(grid)),
                                  np.asarray(jax.vmap(jax.grad(jax.nn.elu))(grid)))


def test_a_network_maps_every_step_and_world_alone():
    """The MLP heads run on the flattened [T*B, D] rows: each output must equal that row on its own."""
    net = NetworkConfig(actor_obs=("o",), critic_obs=("o",), actor_hidden=(8, 8), critic_hidden=(8,), action_dim=2)
    params = networks.init_params(net, {"o": 3}, jax.random.PRNGKey(1))
    model = ActorCritic(net)
    x = jax.random.normal(jax.random.PRNGKey(2), (4, 5, 3))
    mean, value, _ = model.apply(params, x, x, jnp.zeros((4, 5), bool), networks.initial_hidden(net, 5))
    assert mean.shape == (4, 5, 2) and value.shape == (4, 5)
    one, v1, _ = model.apply(params, x[2:3, 3:4], x[2:3, 3:4], jnp.zeros((1, 1), bool), networks.initial_hidden(net, 1))
    np.testing.assert_allclose(np.asarray(mean[2, 3]), np.asarray(one[0, 0]), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(value[2, 3]), np.asarray(v1[0, 0]), rtol=1e-5, atol=1e-7)


GRU_NET = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio", "privileged"), actor_hidden=(16,),
                        critic_hidden=(16,), gru_size=8, action_dim=1)


def test_update_recomputes_what_a_gru_policy_collected():
    """Before any update, the log-probs and values that the PPO loss recomputes over a collected
    rollout equal the ones recorded while acting, episode resets included (a GRU reset one step
    late in the update fails this at the steps after each reset)."""
    from learning.train import Collector, collect

    env = PointMassEnv(nworld=8, horizon=7)  # episodes end inside the 20-step rollout
    state = ppo.init_state(PPOConfig(), GRU_NET, env.obs_dims, jax.random.PRNGKey(0))
    c = Collector(env.reset(jax.random.PRNGKey(1)), networks.initial_hidden(GRU_NET, env.nworld), jnp.zeros(env.nworld, bool))
    act = jax.jit(lambda s, o, h, k: ppo.observe_and_act(GRU_NET, s, o, h, k))
    for _ in range(2):  # the second rollout starts mid-episode, with a carried hidden state
        state, rollout, _, c, _ = collect(env, GRU_NET, 20, act, state, c)
    assert np.asarray(rollout.prev_done).sum() >= env.nworld * 2
    log_prob, value, _ = ppo.recompute(state.params, ActorCritic(GRU_NET), rollout)
    np.testing.assert_allclose(np.asarray(log_prob), np.asarray(rollout.log_prob), atol=1e-5)
    np.testing.assert_allclose(np.asarray(value), np.asarray(rollout.value), atol=1e-5)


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


def test_the_std_floor_holds_the_action_noise(tmp_path):
    """min_std (Robot Parkour Learning's clip_min_std) keeps the action std at or above it through
    every update; without it the same run's std falls below (so the floor is what holds it); a
    run whose start is below the floor starts at it (no first-update jump for the KL to punish)."""
    _, free = _toy_train(tmp_path, 8, name="free", entropy_coef=0.0)
    _, held = _toy_train(tmp_path, 8, name="held", entropy_coef=0.0, min_std=0.99)
    assert min(h["train/action_std"] for h in free) < 0.98
    stds = [h["train/action_std"] for h in held]
    assert min(stds) == pytest.approx(0.99, abs=1e-5) and all(v >= 0.99 - 1e-5 for v in stds)
    # the net starts at std 1; a jump to 3 in the first update would be a KL of ~0.65 per step
    _, low = _toy_train(tmp_path, 1, name="low", entropy_coef=0.0, min_std=3.0)
    assert low[0]["train/action_std"] >= 3.0 - 1e-4 and low[0]["loss/kl"] < 0.2


def test_seeded_runs_reproduce(tmp_path):
    _, a = _toy_train(tmp_path, 3, seed=3, name="a")
    _, b = _toy_train(tmp_path, 3, seed=3, name="b")
    _, c = _toy_train(tmp_path, 3, seed=4, name="c")
    key = "train/episode_return"  # (absent from an iteration where only staggered episodes ended)
    assert [h.get(key) for h in a] == [h.get(key) for h in b]
    assert [h.get(key) for h in a] != [h.get(key) for h in c]


def test_normaliser_clips_almost_nothing_after_the_first_iteration(tmp_path):
    """Reset frames have zero velocity: normalisers seeded from one of them (sigma ~1e-4) and
    updated from already-clipped inputs kept ~all velocity inputs at the 5-sigma clip."""
    _, history = _toy_train(tmp_path, 3)
    for row in history[1:]:
        assert row["train/actor_input_clip_fraction"] < 0.03, row
        assert row["train/critic_input_clip_fraction"] < 0.03, row


RESUME_TOL = 1e-6  # float32 on one CPU: a resumed run is the same computation


def test_resume_continues_exactly(tmp_path):
    """A run killed after its iteration-5 checkpoint and resumed equals the uninterrupted run:
    metrics of every iteration and the final parameters (the env's episodes, the policy's
    hidden state, the optimiser, normalisers and RNG all continue)."""
    _, straight = _toy_train(tmp_path, 10, name="straight")
    _, first = _toy_train(tmp_path, 5, name="split")
    env = PointMassEnv()
    cfg = TrainConfig(iterations=10, checkpoint_every=5, network=TOY_NET,
                      ppo=PPOConfig(unroll=50, gamma=0.98, minibatches=2, epochs=5, learning_rate=3e-3))
    state, resumed = train(env, env.nworld, cfg, tmp_path / "split", resume=True)
    assert int(state.iteration) == 10
    assert [r["iteration"] for r in read_metrics(tmp_path / "split")] == list(range(1, 11))
    resumes = json.loads((tmp_path / "split" / "config.json").read_text())["resumes"]  # the later part's provenance
    assert [r["from_iteration"] for r in resumes] == [5] and "git_commit" in resumes[0] and resumes[0]["command"]
    assert "changes" not in resumes[0]  # the same settings (the iteration target aside)
    timing = ("train/steps_per_s", "train/collect_steps_per_s", "train/env_steps_per_s", "train/iteration_s")
    for a, b in zip(straight, first + resumed):
        assert set(a) == set(b)
        for k in set(a) - set(timing):
            assert b[k] == pytest.approx(a[k], rel=RESUME_TOL, abs=RESUME_TOL), (a["iteration"], k)
    end_straight = checkpoint.load_policy(tmp_path / "straight" / "checkpoint")
    end_split = checkpoint.load_policy(tmp_path / "split" / "checkpoint")
    for a, b in zip(jax.tree.leaves(end_straight.params), jax.tree.leaves(end_split.params)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=RESUME_TOL, atol=RESUME_TOL)


def test_a_resume_under_other_settings_records_them(tmp_path):
    """A run resumed by code that trains it otherwise (here: a std floor) says so in its config."""
    _toy_train(tmp_path, 5, name="run")
    env = PointMassEnv()
    cfg = TrainConfig(iterations=6, checkpoint_every=5, network=TOY_NET,
                      ppo=PPOConfig(unroll=50, gamma=0.98, minibatches=2, epochs=5, learning_rate=3e-3, min_std=0.5))
    train(env, env.nworld, cfg, tmp_path / "run", resume=True, config_record={"env": {"obstacle": [0.2, 1.0]}})
    (resume,) = json.loads((tmp_path / "run" / "config.json").read_text())["resumes"]
    # the first part recorded no env settings: only the training settings compare
    assert resume["changes"] == {"train.ppo.min_std": [None, 0.5]}
    # a second resume compares with the part before it, and its env with that part's; its
    # cadence is bookkeeping
    train(env, env.nworld, dataclasses.replace(cfg, iterations=7, checkpoint_every=1), tmp_path / "run", resume=True,
          config_record={"env": {"obstacle": [0.2, 0.8]}})
    second = json.loads((tmp_path / "run" / "config.json").read_text())["resumes"][1]
    assert second["changes"] == {"env.obstacle": [[0.2, 1.0], [0.2, 0.8]]}


def test_checkpoint_is_never_missing_and_a_fresh_start_drops_stale_rows(tmp_path):
    """`checkpoint` is a link swapped in one rename to the newest complete folder (the old one
    removed); a fresh start in a folder whose earlier run died before any checkpoint does not
    append to its metric rows."""
    run = tmp_path / "run"
    _toy_train(tmp_path, 10)
    assert (run / "checkpoint").is_symlink() and (run / "checkpoint").resolve().name == "checkpoint-000010"
    assert sorted(p.name for p in run.iterdir() if p.name.startswith("checkpoint-") or p.name == "checkpoint") == ["checkpoint", "checkpoint-000010"]
    run2 = tmp_path / "run2"
    run2.mkdir()
    (run2 / "metrics.jsonl").write_text(json.dumps({"iteration": 1, "env_steps": 1}) + "\n")
    _toy_train(tmp_path, 2, name="run2")
    assert [r["iteration"] for r in read_metrics(run2)] == [1, 2]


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


def test_finetune_starts_at_the_schedules_floor(tmp_path):
    """A run from a trained policy starts its adaptive learning rate at the schedule's floor and
    the schedule raises it within the first iteration. Started at the rate its source's training
    had reached (here the cap, 1e-2) the fresh optimiser's first steps moved a policy whose
    noise is 0.05 by a KL of 3.0 in the first iteration (measured); from the floor, 0.002."""
    state, _ = _toy_train(tmp_path, 20, name="pre")
    saved = checkpoint.load_policy(tmp_path / "pre" / "checkpoint")
    assert saved.meta["final_learning_rate"] == pytest.approx(float(state.learning_rate))  # recorded for the card
    env = PointMassEnv()
    cfg = TrainConfig(iterations=0, network=TOY_NET, ppo=PPOConfig(unroll=50, minibatches=2, learning_rate=5e-2))
    tuned, _ = train(env, env.nworld, cfg, None, init_policy=tmp_path / "pre" / "checkpoint")
    assert float(tuned.learning_rate) == pytest.approx(ppo.LR_BOUNDS[0])
    _, (first,) = train(env, env.nworld, dataclasses.replace(cfg, iterations=1, init_std=0.05), None,
                        init_policy=tmp_path / "pre" / "checkpoint")
    assert first["loss/kl"] < 0.05, first["loss/kl"]
    assert first["train/learning_rate"] > 10 * ppo.LR_BOUNDS[0]
    fixed = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, schedule="fixed"))
    assert float(train(env, env.nworld, fixed, None, init_policy=tmp_path / "pre" / "checkpoint")[0].learning_rate) == pytest.approx(5e-2)
    # the same weights, and the policy's own noise unless init_std restarts it (a new skill)
    np.testing.assert_allclose(np.asarray(tuned.params["params"]["log_std"]), np.asarray(saved.params["params"]["log_std"]))
    noisy, _ = train(env, env.nworld, dataclasses.replace(cfg, init_std=0.5), None, init_policy=tmp_path / "pre" / "checkpoint")
    np.testing.assert_allclose(np.asarray(noisy.params["params"]["log_std"]), np.log(0.5), rtol=1e-6)
    same = jax.tree.leaves({k: v for k, v in noisy.params["params"].items() if k != "log_std"})
    for a, b in zip(same, jax.tree.leaves({k: v for k, v in saved.params["params"].items() if k != "log_std"})):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_policy_starts_a_run_whose_actor_and_critic_read_more_groups(tmp_path):
    """--actor-design from a policy without it, or a skill's obstacle groups from the walking
    policy: the widened actor acts and the widened critic values exactly as the old ones (zero
    weights for the new inputs), the new inputs' normaliser comes from the first observation;
    any other architecture change is refused."""
    import dataclasses

    narrow = dataclasses.replace(TOY_NET, critic_obs=("proprio",))
    env = PointMassEnv()
    train(env, env.nworld, TrainConfig(iterations=3, network=narrow, ppo=PPOConfig(unroll=50, minibatches=2)), tmp_path / "pre")
    old = checkpoint.load_policy(tmp_path / "pre" / "checkpoint")
    wide = dataclasses.replace(TOY_NET, actor_obs=("proprio", "privileged"))  # and the critic reads "privileged"
    state, _ = train(env, env.nworld, TrainConfig(iterations=0, network=wide, ppo=PPOConfig(unroll=50, minibatches=2)),
                     None, init_policy=tmp_path / "pre" / "checkpoint")
    obs = env.observe(env.reset(jax.random.PRNGKey(3)))
    h = networks.initial_hidden(TOY_NET, env.nworld)
    key = jax.random.PRNGKey(0)
    before = ppo.act(narrow, checkpoint.policy_as_state(old), obs, h, key, deterministic=True)
    after = ppo.act(wide, state, obs, h, key, deterministic=True)
    np.testing.assert_allclose(np.asarray(after[0]), np.asarray(before[0]), atol=1e-6)  # the actions
    np.testing.assert_allclose(np.asarray(after[2]), np.asarray(before[2]), atol=1e-6)  # the values
    assert np.asarray(before[2]).std() > 0  # a value that reads its inputs
    first = np.asarray(env.observe(env.reset(jax.random.fold_in(jax.random.PRNGKey(1), 0)))["privileged"])  # train()'s reset
    assert float(state.actor_stats.mean[-1]) == pytest.approx(first.mean(), abs=1e-5)
    # its variance at least a fresh normaliser's 1: the first observation's spread (~1/3 here;
    # 0 for a velocity at rest) is no guide to an episode's, and the inherited count would hold
    # a small one so that every later value sat at the clip
    assert float(state.actor_stats.var[-1]) == pytest.approx(max(first.var(), checkpoint.NEW_INPUT_VAR), rel=1e-4)
    assert float(state.critic_stats.mean[-1]) == pytest.approx(first.mean(), abs=1e-5)
    params = {"params": {"actor": {"Dense_0": {"kernel": jnp.ones((2, 3))}}}}
    x = jnp.array([[0.0, 1.0], [0.0, 5.0]])  # no spread, and a variance of 4
    _, stats = checkpoint._insert_inputs(params, ppo.RunningStats.zeros(2), "actor", 0, 2, x, checkpoint.NEW_INPUT_VAR)
    np.testing.assert_allclose(np.asarray(stats.var), [1.0, 1.0, 1.0, 4.0])  # the old two, then the new
    np.testing.assert_allclose(np.asarray(stats.mean), [0.0, 0.0, 0.0, 3.0])
    with pytest.raises(checkpoint.CheckpointError, match="trained with network"):
        other = dataclasses.replace(TOY_NET, actor_hidden=(16, 16))
        train(env, env.nworld, TrainConfig(iterations=0, network=other), None, init_policy=tmp_path / "pre" / "checkpoint")


@pytest.mark.slow
def test_resume_on_the_physics_continues_the_same_episodes(tmp_path):
    """On the batched MuJoCo-Warp env a resumed run continues the saved episodes (designs,
    terrains, qpos/qvel, the solver's warm start, hidden state): its metrics equal the
    uninterrupted run's (measured bit-identical on the CPU; without the warm start the value
    loss differed by 4% one iteration after the resume)."""
    from learning.recipes import Recipe, env_config, train_config
    from physics.env import BatchedEnv

    recipe = Recipe(layout="flat", nworld=16, iterations=4, checkpoint_every=2, unroll=8, nshards=2)
    cfg = train_config(recipe)
    with BatchedEnv(env_config(recipe)) as env:
        _, straight = train(env, 16, cfg, tmp_path / "straight")
    with BatchedEnv(env_config(recipe)) as env:
        train(env, 16, dataclasses.replace(cfg, iterations=2), tmp_path / "split")
    with BatchedEnv(env_config(recipe)) as env:  # a new process's env: nothing carried over but the files
        _, resumed = train(env, 16, cfg, tmp_path / "split", resume=True)
    for row in straight:  # the capacity use reaches the metrics; nothing dropped on flat ground
        assert row["env/overflow_world_steps"] == 0 and 0 < row["env/constraint_rows_max"] <= row["env/njmax"]
    timing = ("train/steps_per_s", "train/collect_steps_per_s", "train/env_steps_per_s", "train/iteration_s")
    for a, b in zip(straight[2:], resumed):
        assert set(a) == set(b)
        for k in set(a) - set(timing):
            assert b[k] == pytest.approx(a[k], rel=RESUME_TOL, abs=RESUME_TOL), (a["iteration"], k, a[k], b[k])
    end_straight = checkpoint.load_policy(tmp_path / "straight" / "checkpoint")
    end_split = checkpoint.load_policy(tmp_path / "split" / "checkpoint")
    for a, b in zip(jax.tree.leaves(end_straight.params), jax.tree.leaves(end_split.params)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=RESUME_TOL, atol=RESUME_TOL)


def test_update_flop_count_is_the_hand_counted_dense_layers():
    """bench train's roof analysis divides the update's FLOPs (XLA's count) by its time: the count
    must be the dense layers' multiply-adds, forward plus backward (weight gradients of every
    layer, input gradients of all but the first), x 2 FLOP, over epochs x samples."""
    from eval.bench import update_flop

    net = NetworkConfig(actor_obs=("proprio", "height_scan"), critic_obs=("proprio", "height_scan", "privileged"),
                        actor_hidden=(32, 16), critic_hidden=(24,), action_dim=12)
    cfg = TrainConfig(ppo=PPOConfig(epochs=3, minibatches=2, unroll=8), network=net)
    dims = {"proprio": 45, "height_scan": 20, "privileged": 13}

    def dense(widths):
        layers = list(zip(widths[:-1], widths[1:]))
        forward = sum(a * b for a, b in layers)
        return forward + forward + sum(a * b for a, b in layers[1:])

    per_sample = 2 * (dense([65, 32, 16, 12]) + dense([78, 24, 1]))
    hand = per_sample * 8 * 64 * 3  # unroll x worlds x epochs
    assert 1.0 <= update_flop(cfg, dims, 64) / hand < 1.1  # the rest: activations, losses, reductions


def test_training_staggers_the_first_episodes_and_logs_whole_ones_only():
    """train() starts the worlds part-way into their first episodes (BatchedEnv.reset's stagger),
    so they end apart; those partial episodes are left out of the logged return and length."""
    from learning.train import start_collector

    seen = []

    class Recording(PointMassEnv):
        def reset(self, key, levels=None, stagger=False):
            seen.append(stagger)
            return super().reset(key, levels, stagger)

    env = Recording(nworld=64, horizon=10)
    cfg = TrainConfig(iterations=1, network=TOY_NET, ppo=PPOConfig(unroll=10, minibatches=2, epochs=1))
    _, history = train(env, env.nworld, cfg, None)
    assert seen == [True]
    c = start_collector(env, env.nworld, TOY_NET, jax.random.PRNGKey(cfg.seed + 1), stagger=True)
    r = np.asarray(c.env_state.step)
    assert len(set(r.tolist())) > 3 and (np.asarray(c.settled) == (r == 0)).all()
    # in 10 steps every world ends its (staggered) first episode once; only those from step 0 are whole
    assert history[0]["train/episode_length"] == 10.0


@pytest.mark.parametrize("gru", [0, 8])
def test_a_longer_height_scan_widens_actor_and_critic_without_changing_them(gru):
    """A policy started on a longer scan (rows appended ahead: learning.recipes.scan_config)
    whose actor also reads a new group (the leap study's start: both at once) acts and values
    exactly as before, through an MLP or a GRU first layer; the new entries' normalisers come
    from the first observation, the new scan rows' variance at least the old rows' median; a
    group that shrank, or one not extendable that grew, is refused."""
    net = NetworkConfig(actor_obs=("proprio", "height_scan", "obstacle"), critic_obs=("proprio", "height_scan", "privileged"),
                        actor_hidden=(16,), critic_hidden=(16,), gru_size=gru, action_dim=3)
    new_net = dataclasses.replace(net, actor_obs=(*net.actor_obs, "design"))
    dims = {"proprio": 5, "height_scan": 6, "obstacle": 2, "privileged": 3}
    state = ppo.init_state(PPOConfig(), net, dims, jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)
    # stats that are not the identity, so a misplaced statistic would show
    stats = {side: ppo.RunningStats(jnp.asarray(rng.normal(size=n), jnp.float32), jnp.asarray(rng.uniform(0.5, 2, n), jnp.float32),
                                    jnp.asarray(10.0)) for side, n in (("actor", 13), ("critic", 14))}
    old = checkpoint.Policy(network=net, obs_dims=dims, meta={}, params=state.params, actor_stats=stats["actor"],
                            critic_stats=stats["critic"])
    new_dims = {**dims, "height_scan": 10, "design": 2}
    obs = {k: jnp.asarray(rng.normal(size=(7, n)), jnp.float32) for k, n in new_dims.items()}
    obs["height_scan"] = obs["height_scan"].at[:, 6:].set(0.25)  # flat ground ahead at the first observation
    wide = checkpoint.widen(old, new_net, new_dims, obs)
    assert wide.obs_dims["height_scan"] == 10 and wide.actor_stats.mean.shape == (19,) and wide.critic_stats.mean.shape == (18,)
    np.testing.assert_allclose(np.asarray(wide.actor_stats.mean[11:15]), 0.25, rtol=1e-6)
    floor = float(np.median(np.asarray(stats["actor"].var[5:11])))
    np.testing.assert_allclose(np.asarray(wide.actor_stats.var[11:15]), floor, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(wide.actor_stats.mean[15:17]), np.asarray(stats["actor"].mean[11:]))  # obstacle
    np.testing.assert_allclose(np.asarray(wide.actor_stats.mean[17:]), np.asarray(obs["design"].mean(0)), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(wide.critic_stats.mean[15:]), np.asarray(stats["critic"].mean[11:]))  # privileged
    h = networks.initial_hidden(net, 7)
    key = jax.random.PRNGKey(1)
    before = ppo.act(net, checkpoint.policy_as_state(old), {**obs, "height_scan": obs["height_scan"][:, :6]}, h, key, True)
    moved = {**obs, "height_scan": jnp.concatenate([obs["height_scan"][:, :6], obs["height_scan"][:, 6:] + 0.3], 1)}
    after = ppo.act(new_net, checkpoint.policy_as_state(wide), moved, h, key, True)
    for i in (2, 3):  # value, mean action: the new rows (here changed since) and the design read at zero weight
        np.testing.assert_allclose(np.asarray(after[i]), np.asarray(before[i]), atol=1e-6)
    with pytest.raises(checkpoint.CheckpointError, match="height_scan: 6 -> 4"):
        checkpoint.widen(old, net, {**dims, "height_scan": 4}, obs)
    with pytest.raises(checkpoint.CheckpointError, match="privileged: 3 -> 4"):
        checkpoint.widen(old, net, {**dims, "privileged": 4}, obs)


def test_a_longer_scan_reach_adds_rows_at_the_same_spacing():
    """scan_config: the default reach is the default scan exactly; 3.51 m keeps the default's 12
    rows (the same points) and adds 15 ahead, the last at or before the reach; 1.51 m two."""
    from learning.recipes import Recipe, env_config, scan_config
    from physics.sim import ScanConfig

    assert scan_config(1.2) == ScanConfig()
    base = ScanConfig().points()
    for reach, rows, last in ((3.51, 27, 3.45), (1.51, 14, 1.5), (0.9, 10, 0.9)):
        scan = scan_config(reach)
        assert scan.nx == rows and scan.x_max == pytest.approx(last) and scan.x_max <= reach + 1e-9
        points = scan.points()
        np.testing.assert_allclose(points[: min(len(points), len(base))], base[: min(len(points), len(base))], atol=1e-12)
        assert np.allclose(np.diff(np.unique(points[:, 0])), 0.15)
    assert env_config(Recipe(task="leap", perception_m=3.51)).scan.nx == 27
    # a run recorded before scan_grid at another reach rebuilds its own scan: 12 rows over 3.51 m
    from learning.recipes import with_defaults
    from learning.train import to_jsonable

    old = Recipe.from_record({"task": "leap", "perception_m": 3.51})
    assert old.scan_grid == "rows12" and env_config(old).scan == ScanConfig(x_max=3.51)
    assert with_defaults({"task": "leap", "perception_m": 3.51})["scan_grid"] == "rows12"
    # ... while one at the default reach reads as today's (no change to resume or compare)
    assert Recipe.from_record({"task": "leap"}) == Recipe(task="leap")
    assert with_defaults({"task": "leap"}) == to_jsonable(Recipe(task="leap"))
    with pytest.raises(ValueError, match="no row ahead"):
        scan_config(-0.4)


def test_curriculum_start_overrides_the_task_rule():
    """--curriculum-start: all spreads a skill's worlds over every level (a fine-tune of a
    policy that passes most sizes), easiest starts them at 0-2 (walking 0); default the task's."""
    from learning.recipes import Recipe, env_config

    start = lambda **kw: env_config(Recipe(**kw)).curriculum.init_max_level  # noqa: E731
    assert start(task="leap") == 2 and start(task="leap", curriculum_start="all") == 8
    assert start(task="crawl") == 8 and start(task="crawl", curriculum_start="easiest") == 2
    assert start(task="walk") == 0 and start(task="walk", curriculum_start="all") == 4
    with pytest.raises(ValueError, match="unknown curriculum start 'top'"):
        Recipe(task="leap", curriculum_start="top").validate()
