"""Batched env: domain-randomisation modes, resets, terminations, observation groups, rewards."""

from types import SimpleNamespace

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
    # the track group: the base's world y from the spawn's centre line, and its yaw
    track, qpos = np.asarray(env.observe(state)["track"]), np.asarray(state.frame.qpos)
    w, x, y, z = qpos[:, 3:7].T
    np.testing.assert_allclose(track[:, 0], qpos[:, 1] - np.asarray(state.origin)[:, 1], atol=1e-6)
    np.testing.assert_allclose(track[:, 1], np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)), atol=1e-5)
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


def test_temporal_dr_shares_one_design_that_changes_at_an_episode_boundary():
    """Seed 000's temporal DR: one design for every world at a time; its change ends every
    episode as a time-out (done + truncated, so GAE bootstraps and the GRU resets), the episode
    reaches last_return/last_length (the metrics) and flags `cut` (the curriculum skips it)."""
    with make(DomainRandomization(mode="temporal", temporal_period=3)) as env:
        state = env.reset(jax.random.PRNGKey(0))
        first = np.asarray(state.xi)
        assert np.allclose(first, first[0])
        for k in range(3):
            state = env.step(state, np.zeros((N, 12)))
            if k < 2:
                assert not np.asarray(state.done).any()
        assert np.asarray(state.done).all() and np.asarray(state.truncated).all() and np.asarray(state.cut).all()
        assert (np.asarray(state.last_length) == 3).all()
        second = np.asarray(state.xi)
        assert np.allclose(second, second[0]) and not np.allclose(second[0], first[0])
        assert (np.asarray(state.step) == 0).all()  # everyone restarted with the new design
        state = env.step(state, np.zeros((N, 12)))
        assert not np.asarray(state.cut).any()
        for k in range(2):  # every world falls on the next period's last step: the design still changes
            if k == 1:
                qpos = env.sim.buf["qpos"].copy()
                qpos[:, 3:7] = [0.0, 1.0, 0.0, 0.0]
                env.sim.buf["reset_qpos"][:] = qpos
                env.sim.buf["reset_qvel"][:] = 0
                env.sim.reset(np.arange(N))
            state = env.step(state, np.zeros((N, 12)))
        assert np.asarray(state.done).all() and not np.asarray(state.cut).any()  # falls, not cuts
        third = np.asarray(state.xi)
        assert np.allclose(third, third[0]) and not np.allclose(third[0], second[0])


def test_staggered_first_episodes_time_out_apart_as_cuts():
    """reset(stagger=True): world i's first episode starts r_i steps into its time limit, so the
    worlds time out apart; that episode is `cut` (no level moves on it), the next ones are whole
    and not cut; the rest of the reset is what an unstaggered one draws."""
    with make(DomainRandomization(mode="none"), episode_s=0.1) as env:
        plain = env.reset(jax.random.PRNGKey(3))
        state = env.reset(jax.random.PRNGKey(3), stagger=True)
        r = np.asarray(state.step)
        assert ((r >= 0) & (r < env.max_steps)).all() and len(set(r.tolist())) > 1
        assert (np.asarray(state.cut) == (r > 0)).all() and not np.asarray(plain.cut).any()
        np.testing.assert_array_equal(np.asarray(state.command), np.asarray(plain.command))
        ended_at = np.full(N, -1)
        for k in range(1, 2 * env.max_steps + 1):
            state = env.step(state, np.zeros((N, 12)))
            done = np.asarray(state.done)
            first = done & (ended_at < 0)
            assert (np.asarray(state.cut)[first] == (r > 0)[first]).all()  # the first end: cut unless it started at 0
            assert not np.asarray(state.cut)[done & ~first].any()  # a whole episode: not cut
            ended_at[first] = k
        np.testing.assert_array_equal(ended_at, env.max_steps - r)


def test_a_cut_episode_is_not_demoted():
    import jax.numpy as jnp

    from physics.env_config import CurriculumConfig
    from physics.episode import next_level

    cfg = EnvConfig(task="long_jump", curriculum=CurriculumConfig(levels=9))
    state = SimpleNamespace(level=jnp.array([3, 3, 3]), succeeded=jnp.array([False, False, True]),
                            cut=jnp.array([True, False, True]), origin=jnp.zeros((3, 2)),
                            frame=SimpleNamespace(qpos=jnp.zeros((3, 7))))
    assert next_level(cfg, state, jnp.ones(3, bool)).tolist() == [3, 2, 4]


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
        assert calm < 0.2 and (pushed > 0.05).all() and np.asarray(state.pushed).all()


@pytest.mark.slow
def test_pushes_fire_in_a_realistic_batch_while_other_worlds_reset():
    """4096 worlds: some world resets in nearly every step of a real run; pushes must still fire
    for the worlds whose time has come (they were skipped on any step with a reset)."""
    n = 4096
    dr = DomainRandomization(mode="none", push_interval_s=0.04, push_velocity=1.0, friction=None, added_mass=None)
    with BatchedEnv(EnvConfig(nworld=n, nshards=2, scene=SceneConfig(layout="flat"), dr=dr)) as env:
        state = env.reset(jax.random.PRNGKey(0))
        for k in range(2):
            qpos = env.sim.buf["qpos"].copy()  # world 0 upside down: it falls and resets this step
            qpos[0, 2] += 0.3
            qpos[0, 3:7] = [0.0, 1.0, 0.0, 0.0]
            env.sim.buf["reset_qpos"][0] = qpos[0]
            env.sim.buf["reset_qvel"][0] = 0
            env.sim.reset([0])
            state = env.step(state, np.zeros((n, 12)))
            assert bool(np.asarray(state.done)[0])
        pushed = np.asarray(state.pushed)
        assert not pushed[0] and pushed[1:].mean() > 0.99
        speed = np.abs(np.asarray(state.frame.qvel[1:, :2])).max(axis=1)
        assert np.median(speed) > 0.3


def test_parkour_terminations_allow_what_climbing_needs():
    """Walking ends an episode when the base touches the world or tilts past 60 deg; parkour
    tasks (Extreme Parkour) only at |roll| or |pitch| > 1.5 rad or in a pit; crawl and tilt
    (Robot Parkour Learning) also when the trunk touches the world (the bar, a wall)."""
    import dataclasses

    import jax.numpy as jnp

    from learning.recipes import Recipe, env_config
    from physics.env_config import PARKOUR_TERMINATIONS
    from physics.env_state import Frame, base_kinematics
    from physics.episode import fell_over
    from physics.terrain import Obstacle

    def frame(z, tilt, base_contact):
        q = jnp.array([[0.0, 0.0, z, np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0]])
        contact = jnp.zeros((1, 13)).at[0, 4].set(float(base_contact))
        f = Frame(q, jnp.zeros((1, 18)), jnp.zeros((1, 4, 3)), contact, jnp.zeros((1, 12)), jnp.zeros((1, 1)),
                  jnp.zeros((1, 4, 5)))
        return f, base_kinematics(f)[2]

    walk, jump = env_config(Recipe(task="walk")), env_config(Recipe(task="long_jump"))
    crawl = env_config(Recipe(task="crawl"))
    assert jump.terminations == PARKOUR_TERMINATIONS and env_config(Recipe(task="climb")).terminations == PARKOUR_TERMINATIONS
    assert env_config(Recipe(task="tilt", soft=True)).terminations == crawl.terminations
    assert env_config(Recipe(task="run")).terminations == walk.terminations  # a robot down on rough ground fell
    cases = {  # (base z, roll, base contact): (walk fell, parkour fell, crawl fell)
        (0.3, 0.0, False): (False, False, False),
        (0.3, 0.0, True): (True, False, True),  # base on a box edge / against the bar
        (0.3, np.deg2rad(70), False): (True, False, False),  # strongly tilted while climbing / in the slit
        (0.3, 1.6, False): (True, True, True),
        (-0.3, 0.0, False): (True, True, True),  # into the pit
    }
    # the distillation track: each world's obstacle kind ends its episode as its skill would
    track = env_config(Recipe(task="parkour"))
    on = {"walk": (track, Obstacle.FLAT), "jump": (track, Obstacle.GAP), "crawl": (track, Obstacle.BAR)}
    for (z, tilt, contact), expected in cases.items():
        f, gravity = frame(z, tilt, contact)
        no_kind = jnp.zeros(1, jnp.int32)
        got = tuple(bool(fell_over(cfg, f, gravity, jnp.zeros(1), no_kind)[0]) for cfg in (walk, jump, crawl))
        assert got == expected, ((z, tilt, contact), got)
        got = tuple(bool(fell_over(cfg, f, gravity, jnp.zeros(1), jnp.full(1, int(kind)))[0]) for cfg, kind in on.values())
        assert got == expected, ((z, tilt, contact), "track", got)
    low = dataclasses.replace(walk.terminations, min_base_height=0.5)
    f, gravity = frame(0.3, 0.0, False)
    assert bool(fell_over(dataclasses.replace(walk, terminations=low), f, gravity, jnp.zeros(1), jnp.zeros(1, jnp.int32))[0])


def test_distillation_track_gives_each_kind_its_skills_conditions():
    """On `parkour` a world's command, obstacle start, time limit and size range are those of the
    skill whose obstacle it has (its teacher's training conditions); a task of one kind draws what
    it drew before the kinds had conditions."""
    import functools

    import jax.numpy as jnp

    from learning.conditions import EvalCondition
    from learning.recipes import SKILLS, Recipe, condition_env, env_config, stated_condition
    from physics import episode
    from physics.env_config import TASK_OBSTACLES
    from physics.env_state import Statics
    from physics.penetration import BodyPoints
    from physics.terrain import Obstacle

    zeros = jnp.zeros(12)
    st = Statics(zeros, zeros.astype(int), zeros.astype(int), jnp.zeros(4), BodyPoints.none())
    track = env_config(Recipe(task="parkour"))
    n = 4000
    new = episode.sample(track, st, jax.random.PRNGKey(0), n, jnp.zeros(n, jnp.int32), jnp.ones(4))
    steps = np.asarray(episode.kind_steps(track, 0.02))
    assert track.episode_s == 13.0 and steps[Obstacle.SLIT] == 650 and steps[Obstacle.FLAT] == 300
    kinds = np.asarray(new["obstacle"])
    for name, skill in SKILLS.items():
        (kind,) = TASK_OBSTACLES[name]
        mine = kinds == kind
        assert mine.sum() > n / 10, name  # every kind is on the track
        vx, start = np.asarray(new["command"])[mine, 0], np.asarray(new["start"])[mine]
        lo, hi = skill.commands.vx
        assert lo <= vx.min() and vx.max() <= hi and vx.max() - vx.min() > 0.9 * (hi - lo), name
        lo, hi = skill.obstacle_start or track.obstacle_start
        assert lo <= start.min() and start.max() <= hi, name
        assert steps[kind] == round((skill.episode_s or 8.0) / 0.02), name
    assert track.obstacles.bar == SKILLS["crawl"].obstacles.bar and track.obstacles.gap == SKILLS["leap"].obstacles.gap
    # an evaluation condition that sets the command, start or length sets it for every kind
    recipe = Recipe(task="parkour")
    set_all = condition_env(recipe, EvalCondition(command_vx=0.5, obstacle_start=(2.0, 2.0), episode_s=9.0), np.ones(4), 8)
    assert {(k.vx, k.start, k.episode_s) for k in set_all.kind_conditions} == {((0.5, 0.5), (2.0, 2.0), 9.0)}
    left = condition_env(recipe, EvalCondition(command_vx=None), np.ones(4), 8)
    assert left.kind_conditions == track.kind_conditions
    stated = stated_condition(recipe, EvalCondition(command_vx=None))
    assert stated["kinds"]["bar"] == {"vx": [0.3, 0.8], "obstacle_start": [1.0, 1.5], "episode_s": 10.0}
    # a one-kind task is untouched: the same draws as a plain uniform of its ranges, jitted too
    leap = env_config(Recipe(task="leap"))
    assert leap.kind_conditions == () and "kinds" not in stated_condition(Recipe(task="leap"), EvalCondition())
    sample = jax.jit(functools.partial(episode.sample, leap, st), static_argnums=(1,))  # as BatchedEnv runs it
    one = sample(jax.random.PRNGKey(0), 64, jnp.zeros(64, jnp.int32), jnp.ones(4))
    keys = jax.random.split(jax.random.PRNGKey(0), 12)
    np.testing.assert_array_equal(one["start"], jax.random.uniform(keys[2], (64,), minval=1.5, maxval=2.5))
    np.testing.assert_array_equal(one["command"][:, 0], jax.random.uniform(keys[6], (64,), minval=1.0, maxval=1.5))


def test_recipes_pick_task_rewards_and_layout():
    from learning.recipes import Recipe, env_config, train_config

    walk, jump = env_config(Recipe(task="walk")), env_config(Recipe(task="long_jump"))
    assert walk.rewards.tracking_lin_vel > 0 and walk.rewards.tracking_goal_vel == 0
    assert jump.rewards.tracking_goal_vel > 0 and jump.rewards.tracking_yaw > 0 and jump.rewards.feet_edge < 0
    assert jump.scene.layout == "parkour" and jump.commands.vx[0] > 0
    with pytest.raises(KeyError, match="known tasks"):
        env_config(Recipe(task="moonwalk"))
    # the reference trains every obstacle skill without an entropy bonus and with the std held at
    # >= 0.2; walking, running and the jump tasks keep rsl_rl's
    ppo = {t: train_config(Recipe(task=t)).ppo for t in ("walk", "run", "long_jump", "climb", "leap", "crawl", "tilt")}
    assert {t: (p.entropy_coef, p.min_std) for t, p in ppo.items()} == {
        "walk": (0.01, None), "run": (0.01, None), "long_jump": (0.01, None),
        "climb": (0.0, 0.2), "leap": (0.0, 0.2), "crawl": (0.0, 0.2), "tilt": (0.0, 0.2)}


def test_obstacle_curriculum_is_a_staircase_on_success():
    """A world that succeeded (physics.episode's one definition) moves one size up, one that
    did not (fell in, or stopped short) one down, clipped to the levels; worlds still running
    keep theirs."""
    import dataclasses

    import jax.numpy as jnp

    from physics.env_config import CurriculumConfig
    from physics.episode import next_level

    cfg = EnvConfig(task="long_jump", curriculum=CurriculumConfig(levels=9))
    state = SimpleNamespace(
        origin=jnp.zeros((6, 2)), level=jnp.array([3, 3, 0, 8, 5, 5]),
        succeeded=jnp.array([True, False, False, True, True, False]), cut=jnp.zeros(6, bool),
        frame=SimpleNamespace(qpos=jnp.zeros((6, 7))),
    )
    finished = jnp.array([True, True, True, True, False, False])
    assert next_level(cfg, state, finished).tolist() == [4, 2, 0, 8, 5, 5]
    fixed = dataclasses.replace(cfg, difficulty=1.0)  # fine-tuning / evaluation: levels stay put
    assert next_level(fixed, state, finished).tolist() == [3, 3, 0, 8, 5, 5]


def test_obstacle_group_shows_the_obstacle_only_within_the_perception_range():
    """Seed 001's leap study: the teacher knows its obstacle (type, size, distance) only once the
    near edge is within the perception range; the goal is always known."""
    import jax.numpy as jnp

    from physics.env_state import obstacle_group
    from physics.terrain import Obstacle

    goal = jnp.array([[5.0, 0.0], [5.0, 0.0]])
    kind, size, dist = jnp.array([int(Obstacle.GAP)] * 2), jnp.array([0.6, 0.6]), jnp.array([2.0, 1.0])
    near = np.asarray(obstacle_group(goal, kind, size, dist, 1.51))
    far = np.asarray(obstacle_group(goal, kind, size, dist, 3.51))
    always = np.asarray(obstacle_group(goal, kind, size, dist, None))
    assert near.shape == (2, 2 + len(Obstacle) + 2)
    np.testing.assert_allclose(near[:, :2], 1.0 * np.array([[1.0, 0.0]] * 2))  # goal / 5 m, always
    assert np.all(near[0, 2:] == 0.0)  # 2.0 m ahead: beyond 1.51 m, unknown
    np.testing.assert_allclose(near[1, 2:], [0, 1, 0, 0, 0, 0, 0.6, 0.2], atol=1e-6)  # one-hot GAP, 0.6 m, 1.0 / 5
    np.testing.assert_allclose(far, always)


def test_track_group_clips_the_offset_and_keeps_the_yaw():
    import jax.numpy as jnp

    from physics.env_state import TRACK_SEEN_M, track_group

    got = np.asarray(track_group(jnp.array([0.12, -3.0]), jnp.array([0.3, -2.0])))
    np.testing.assert_allclose(got, [[0.12, 0.3], [-TRACK_SEEN_M, -2.0]], atol=1e-7)


def test_a_size_table_runs_side_by_side():
    """obstacle_sizes: world i's obstacle at sizes[i % len] whatever the level (eval.jump.sweep's
    one env per table), kept through a reset of one world."""
    import dataclasses

    from learning.recipes import Recipe, env_config

    cfg = env_config(Recipe(task="long_jump", nworld=4, nshards=1))
    cfg = dataclasses.replace(cfg, obstacle_sizes=(0.3, 0.7), difficulty=0.0)
    with BatchedEnv(cfg) as env:
        state = env.reset(jax.random.PRNGKey(0))
        np.testing.assert_allclose(np.asarray(state.size), [0.3, 0.7, 0.3, 0.7], atol=1e-6)
        state = env._reset_worlds(state, np.array([1]), jax.random.PRNGKey(1))
        np.testing.assert_allclose(np.asarray(state.size), [0.3, 0.7, 0.3, 0.7], atol=1e-6)
