"""Batched env: domain-randomisation modes, resets, terminations, observation groups, rewards."""

import jax
import numpy as np
import pytest

from physics.env import BatchedEnv
from physics.env_config import DomainRandomization, EnvConfig
from physics.scene import SceneConfig

N = 6


def make(dr: DomainRandomization, **kw) -> BatchedEnv:
    return BatchedEnv(EnvConfig(nworld=N, nshards=2, scene=SceneConfig(layout="flat"), dr=dr, **kw))


@pytest.fixture(scope="module")
def spatial():
    with make(DomainRandomization(mode="spatial")) as env:
        yield env


def test_spatial_dr_gives_each_world_its_own_design(spatial):
    env = spatial
    state = env.reset(jax.random.PRNGKey(0))
    xi = np.asarray(state.xi)
    assert xi.shape == (N, 4) and xi.min() >= 0.6 and xi.max() <= 1.4
    assert len({tuple(row) for row in xi.round(6)}) == N
    for i in (0, N - 1):  # the simulator holds exactly these designs
        fields = env.sim.get_fields(i)
        foot = env.sim.index.foot_bodies[0]
        assert np.linalg.norm(fields["body_pos"][foot]) == pytest.approx(0.21 * xi[i, 1], rel=1e-5)
    # resampled at reset
    again = env.reset(jax.random.PRNGKey(1))
    assert not np.allclose(np.asarray(again.xi), xi)


def test_observation_groups_and_reward_terms(spatial):
    env = spatial
    state = env.reset(jax.random.PRNGKey(0))
    obs = env.observe(state)
    assert {k: v.shape for k, v in obs.items()} == {k: (N, d) for k, d in env.obs_dims.items()}
    state = env.step(state, np.zeros((N, 12)))
    assert set(state.terms) == set(env.cfg.rewards.active())
    for name, value in state.terms.items():
        assert np.all(np.isfinite(np.asarray(value))), name
    terms = {k: np.asarray(v) for k, v in state.terms.items()}
    expected = np.maximum(sum(v for k, v in terms.items() if k != "termination"), 0.0) + terms["termination"]
    np.testing.assert_allclose(np.asarray(state.reward), expected, rtol=1e-5, atol=1e-7)
    # standing still in the default pose: alive, no fall
    assert not np.asarray(state.done).any()
    assert np.asarray(state.terms["alive"]) == pytest.approx(env.cfg.rewards.alive * env.dt)


def test_fall_terminates_and_resets(spatial):
    env = spatial
    state = env.reset(jax.random.PRNGKey(0))
    qpos = env.sim.buf["qpos"].copy()
    qpos[0, 2] += 0.3
    qpos[0, 3:7] = [0.0, 1.0, 0.0, 0.0]  # upside down
    env.sim.buf["reset_qpos"][0] = qpos[0]
    env.sim.buf["reset_qvel"][0] = 0
    env.sim.reset([0])
    state = env.step(state, np.zeros((N, 12)))
    done, truncated = np.asarray(state.done), np.asarray(state.truncated)
    assert done[0] and not truncated[0] and not done[1:].any()
    assert np.asarray(state.terms["termination"])[0] < 0
    assert np.asarray(state.step)[0] == 0  # already the fresh episode
    assert np.asarray(state.frame.qpos)[0, 3] > 0.99  # upright again


def test_timeout_truncates():
    with make(DomainRandomization(mode="none"), episode_s=0.1) as env:
        state = env.reset(jax.random.PRNGKey(0))
        np.testing.assert_allclose(np.asarray(state.xi), 1.0)
        for _ in range(env.max_steps):
            state = env.step(state, np.zeros((N, 12)))
        assert np.asarray(state.truncated).all() and np.asarray(state.done).all()
        assert (np.asarray(state.last_length) == env.max_steps).all()


def test_temporal_dr_shares_one_design_that_changes():
    with make(DomainRandomization(mode="temporal", temporal_period=3)) as env:
        state = env.reset(jax.random.PRNGKey(0))
        first = np.asarray(state.xi)
        assert np.allclose(first, first[0])
        for _ in range(3):
            state = env.step(state, np.zeros((N, 12)))
        second = np.asarray(state.xi)
        assert np.allclose(second, second[0]) and not np.allclose(second[0], first[0])
        assert (np.asarray(state.step) == 0).all()  # everyone restarted with the new design


def test_unknown_task():
    with pytest.raises(KeyError, match="known tasks"):
        BatchedEnv(EnvConfig(task="backflip"))


def test_pushes_change_the_base_velocity():
    dr = DomainRandomization(mode="none", push_interval_s=0.04, push_velocity=1.0)
    with make(dr) as env:
        state = env.reset(jax.random.PRNGKey(0))
        state = env.step(state, np.zeros((N, 12)))  # step 1: no push yet
        calm = np.abs(np.asarray(state.frame.qvel[:, :2])).max()
        state = env.step(state, np.zeros((N, 12)))  # step 2: every world is pushed
        pushed = np.abs(np.asarray(state.frame.qvel[:, :2])).max(axis=1)
        assert calm < 0.2 and (pushed > 0.05).all()


def test_recipes_pick_task_rewards_and_layout():
    from learning.recipes import Recipe, env_config

    walk, jump = env_config(Recipe(task="walk")), env_config(Recipe(task="long_jump"))
    assert walk.rewards.tracking_lin_vel > 0 and walk.rewards.tracking_goal_vel == 0
    assert jump.rewards.tracking_goal_vel > 0 and jump.rewards.tracking_yaw > 0 and jump.rewards.feet_edge < 0
    assert jump.scene.layout == "parkour" and jump.commands.vx[0] > 0
    with pytest.raises(KeyError, match="known tasks"):
        env_config(Recipe(task="moonwalk"))


def test_crossing_an_obstacle_is_judged_from_its_far_side():
    """Curriculum promotion on obstacle tracks: past a gap only 1 m beyond its far edge, onto a
    box 1 m along its top."""
    from types import SimpleNamespace

    import jax.numpy as jnp

    from physics.episode import crossed
    from physics.terrain import Obstacle

    state = SimpleNamespace(
        origin=jnp.zeros((4, 2)), start=jnp.full(4, 2.0), size=jnp.array([0.6, 0.6, 0.4, 0.4]),
        obstacle=jnp.array([int(Obstacle.GAP), int(Obstacle.GAP), int(Obstacle.BOX), int(Obstacle.BOX)]),
    )
    base_x = jnp.array([3.5, 3.7, 2.9, 3.1])  # gap far edge at 2.6 m: 0.9 / 1.1 m past; box: 0.9 / 1.1 m on
    assert crossed(state, base_x).tolist() == [False, True, False, True]


def test_obstacle_curriculum_is_a_staircase_on_success():
    """A world that crossed moves one size up, one that did not (fell in, or stopped short) one
    down, clipped to the levels; worlds still running keep theirs."""
    import dataclasses
    from types import SimpleNamespace

    import jax.numpy as jnp

    from physics.env_config import CurriculumConfig
    from physics.episode import next_level
    from physics.terrain import Obstacle

    cfg = EnvConfig(task="long_jump", curriculum=CurriculumConfig(levels=9))
    base_x = jnp.array([3.7, 2.3, 1.0, 3.7, 3.7, 1.0])  # crossed, in the gap, short, crossed (top), crossed, short
    state = SimpleNamespace(
        origin=jnp.zeros((6, 2)), start=jnp.full(6, 2.0), size=jnp.full(6, 0.6),
        obstacle=jnp.full(6, int(Obstacle.GAP)), level=jnp.array([3, 3, 0, 8, 5, 5]),
        frame=SimpleNamespace(qpos=jnp.stack([base_x, jnp.zeros(6)], 1)),
    )
    finished = jnp.array([True, True, True, True, False, False])
    assert next_level(cfg, state, finished).tolist() == [4, 2, 0, 8, 5, 5]
    fixed = dataclasses.replace(cfg, difficulty=1.0)  # fine-tuning / evaluation: levels stay put
    assert next_level(fixed, state, finished).tolist() == [3, 3, 0, 8, 5, 5]
