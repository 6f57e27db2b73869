"""MAML's meta-gradient (seed 002) against the hand-derived one on quadratic tasks and against
central finite differences through a policy network's adaptation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from learning import networks
from learning.maml import MAMLConfig, meta_gradient, meta_objective, pg_loss
from learning.networks import ActorCritic, NetworkConfig


def _quad(theta, batch):
    a, b = batch
    return jnp.sum((a @ theta - b) ** 2)


def test_meta_gradient_of_quadratic_tasks_is_the_hand_derived_one():
    """L_m(t) = |A t - b|^2: t' = t - 2 alpha A_in^T (A_in t - b_in), and the meta-gradient is
    (I - 2 alpha A_in^T A_in) grad L_out(t') (second order) or grad L_out(t') (first order)."""
    with jax.enable_x64(True):
        rng = np.random.default_rng(0)
        m, alpha = 3, 0.05
        a_in, a_out = rng.normal(size=(m, 5, 4)), rng.normal(size=(m, 5, 4))
        b_in, b_out = rng.normal(size=(m, 5)), rng.normal(size=(m, 5))
        theta = rng.normal(size=4)
        expected_second, expected_first = np.zeros(4), np.zeros(4)
        for k in range(m):
            adapted = theta - 2 * alpha * a_in[k].T @ (a_in[k] @ theta - b_in[k])
            g_out = 2 * a_out[k].T @ (a_out[k] @ adapted - b_out[k])
            expected_first += g_out / m
            expected_second += (np.eye(4) - 2 * alpha * a_in[k].T @ a_in[k]) @ g_out / m
        for first_order, expected in ((False, expected_second), (True, expected_first)):
            cfg = MAMLConfig(inner_lr=alpha, first_order=first_order)
            _, g = meta_gradient(jnp.asarray(theta), _quad, _quad, (jnp.asarray(a_in), jnp.asarray(b_in)),
                                 (jnp.asarray(a_out), jnp.asarray(b_out)), cfg)
            np.testing.assert_allclose(np.asarray(g), expected, rtol=1e-10)
        assert np.abs(expected_second - expected_first).max() > 1e-3  # the Hessian term matters here


def test_meta_gradient_through_a_policy_matches_finite_differences():
    with jax.enable_x64(True):
        net = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio",), actor_hidden=(8,), critic_hidden=(8,), action_dim=3)
        model = ActorCritic(net)
        params = jax.tree.map(lambda x: x.astype(jnp.float64),
                              networks.init_params(net, {"proprio": 5}, jax.random.PRNGKey(0)))
        rng = np.random.default_rng(1)
        m, t, b = 2, 3, 4

        def batch():
            return {"actor_x": jnp.asarray(rng.normal(size=(m, t, b, 5))), "critic_x": jnp.asarray(rng.normal(size=(m, t, b, 5))),
                    "action": jnp.asarray(rng.normal(size=(m, t, b, 3))), "advantage": jnp.asarray(rng.normal(size=(m, t, b))),
                    "prev_done": jnp.zeros((m, t, b), bool), "h0": (jnp.zeros((m, b, 1)), jnp.zeros((m, b, 1)))}

        inner, outer = batch(), batch()
        loss = lambda p, d: pg_loss(p, model, d)  # noqa: E731
        cfg = MAMLConfig(inner_lr=0.1, inner_steps=2)
        _, grads = meta_gradient(params, loss, loss, inner, outer, cfg)
        objective = jax.jit(lambda p: meta_objective(p, loss, loss, inner, outer, cfg))
        leaves, tree = jax.tree.flatten(params)
        flat_grads = jax.tree.leaves(grads)
        eps = 1e-6
        for i in (0, len(leaves) - 1):  # a weight of the first layer and log_std
            idx = (0,) * leaves[i].ndim
            plus = [x.at[idx].add(eps) if j == i else x for j, x in enumerate(leaves)]
            minus = [x.at[idx].add(-eps) if j == i else x for j, x in enumerate(leaves)]
            f = lambda ls: float(objective(jax.tree.unflatten(tree, ls)))  # noqa: E731
            fd = (f(plus) - f(minus)) / (2 * eps)
            np.testing.assert_allclose(float(flat_grads[i][idx]), fd, rtol=1e-5, atol=1e-9)


def test_blocks_put_world_i_in_design_i_mod_m():
    from learning.meta import blocks, unblocks

    x = jnp.arange(3 * 12).reshape(3, 12)  # [T, B]: world i of design i % 4
    b = blocks(x, 4, axis=1)  # [m, T, b]
    assert b.shape == (4, 3, 3)
    for i in range(12):
        np.testing.assert_array_equal(b[i % 4, :, i // 4], x[:, i])
    np.testing.assert_array_equal(unblocks(b, axis=1), x)


def _hidden_goal_run(tmp_path, iterations, resume=False, first_order=False, epochs=4):
    from learning.meta import MetaConfig, train_meta
    from learning.ppo import PPOConfig
    from learning.toy import HiddenGoalEnv
    from learning.train import TrainConfig

    net = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio", "privileged"), actor_hidden=(32, 32),
                        critic_hidden=(32, 32), action_dim=1, init_noise_std=0.5)
    cfg = TrainConfig(iterations=iterations, checkpoint_every=2, seed=3, network=net,
                      ppo=PPOConfig(unroll=50, gamma=0.95, learning_rate=3e-3, schedule="fixed"))
    mcfg = MetaConfig(designs=4, keep=3, epochs=epochs, maml=MAMLConfig(inner_lr=0.5, first_order=first_order))
    return train_meta(lambda designs: HiddenGoalEnv.of_designs(designs, nworld=64, horizon=50), 64, cfg, mcfg,
                      tmp_path, resume=resume)


def test_meta_training_makes_one_adaptation_step_pay(tmp_path):
    """HiddenGoalEnv: each design's goal is seen only through the reward. Meta-training must
    raise the reward after the adaptation step, and the step must pay (after > before). This
    checks the loop end to end (no adaptation, inner_lr 0: the reward after falls, the gain
    stays ~0); the meta-gradient itself is checked against finite differences above."""
    _, history = _hidden_goal_run(tmp_path / "run", 24)
    first = np.mean([h["meta/outer_reward"] for h in history[:3]])
    last = np.mean([h["meta/outer_reward"] for h in history[-3:]])
    gain = np.mean([h["meta/adaptation_gain"] for h in history[-6:]])
    assert last > first + 0.05, (first, last)
    assert gain > 0.01, gain


def test_meta_training_resumes_exactly(tmp_path):
    """Killed after iteration 2 (mid design set: keep 3) or 3 (at the set change) and resumed
    to 4 equals 4 straight."""
    straight, _ = _hidden_goal_run(tmp_path / "straight", 4)
    for cut in (2, 3):
        _hidden_goal_run(tmp_path / f"cut{cut}", cut)
        resumed, history = _hidden_goal_run(tmp_path / f"cut{cut}", 4, resume=True)
        assert [h["iteration"] for h in history] == list(range(cut + 1, 5))
        for a, b in zip(jax.tree.leaves(straight.params), jax.tree.leaves(resumed.params)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="other meta-learning settings"):  # not the run it was
        _hidden_goal_run(tmp_path / "cut2", 5, resume=True, epochs=5)
