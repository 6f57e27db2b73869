"""DAgger (learning.distill) on the toy task: a GRU student that drives from the start learns the
PPO teacher's behaviour, the teacher drives as often as its schedule says, and a resumed
distillation equals the uninterrupted one."""

import dataclasses
import json

import numpy as np
import pytest

from learning.distill import DistillConfig, distill, episode_metrics
from learning.networks import NetworkConfig
from learning.toy import PointMassEnv
from learning.train import read_metrics
from physics.terrain import Obstacle
from tests.test_learning import RESUME_TOL, _toy_train

STUDENT = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio", "privileged"), actor_hidden=(32,),
                        critic_hidden=(32,), gru_size=16, action_dim=1)


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    root = tmp_path_factory.mktemp("teacher")
    _, history = _toy_train(root, 40)
    assert np.mean([h["train/episode_return"] for h in history[-5:]]) > 38
    return root / "run" / "checkpoint"


def jax_key(seed: int):
    import jax

    return jax.random.PRNGKey(seed)


def _distill(teacher, run, iterations, resume=False, **kw):
    env = PointMassEnv()
    cfg = DistillConfig(iterations=iterations, checkpoint_every=5, unroll=50, minibatches=2, learning_rate=3e-3,
                        network=STUDENT, **kw)
    distill(env, env.nworld, cfg, teacher, run, resume=resume)
    return read_metrics(run)


def test_student_driving_from_the_start_learns_the_teacher(teacher, tmp_path):
    """Extreme Parkour's DAgger (the student always drives): the student's own episodes go from
    the untrained ~20 to the teacher's level, the action error falls tenfold."""
    rows = _distill(teacher, tmp_path / "s", 20, teacher_prob=0.0)
    assert all(r["distill/teacher_share"] == 0.0 for r in rows)
    assert all(r["train/student_episode_return"] == r["train/episode_return"] for r in rows if "train/episode_return" in r)
    first, last = rows[0], rows[-1]
    assert first["train/episode_return"] < 30
    assert np.mean([r["train/episode_return"] for r in rows[-3:]]) > 38
    assert last["distill/action_loss"] < first["distill/action_loss"] / 10


def test_student_drives_by_a_sample_of_its_policy(teacher, tmp_path):
    """Robot Parkour Learning's TPPO: where the student drives, it acts by a draw of its Gaussian
    (the teacher's std), so a student that PPO continues has driven under that noise; "mean"
    drives by its mean. Same seed, same untrained student: only the drawn noise tells them apart."""
    rows = {mode: _distill(teacher, tmp_path / mode, 1, teacher_prob=0.0, student_action=mode)[0]
            for mode in ("sample", "mean")}
    assert rows["sample"]["distill/action_loss"] != pytest.approx(rows["mean"]["distill/action_loss"], rel=1e-3)
    again = _distill(teacher, tmp_path / "mean-again", 1, teacher_prob=0.0, student_action="mean")[0]
    assert again["distill/action_loss"] == pytest.approx(rows["mean"]["distill/action_loss"], rel=1e-5)
    with pytest.raises(ValueError, match="student_action"):
        DistillConfig(student_action="argmax")
    with pytest.raises(ValueError, match="epochs and minibatches"):
        DistillConfig(epochs=0)
    with pytest.raises(ValueError, match="teacher_prob"):
        DistillConfig(teacher_prob=1.5)


def test_teacher_share_follows_its_schedule(teacher, tmp_path):
    cfg = DistillConfig(teacher_prob=1.0, teacher_decay=0.5)
    assert float(cfg.teacher_share(3)) == pytest.approx(0.125)
    rows = _distill(teacher, tmp_path / "t", 3, teacher_prob=1.0, teacher_decay=1.0)
    assert all(r["distill/teacher_share"] == 1.0 for r in rows)  # every episode driven by the teacher
    assert not any("train/student_episode_return" in r for r in rows)  # so none is the student's


def test_the_students_own_episodes_are_counted_apart_per_obstacle():
    """Hand values: 3 steps x 4 worlds; the teacher drives world 0, which succeeds; the student
    drives worlds 1-3 (a gap failed, a gap passed, a box passed); world 3's box ends twice."""
    done = np.array([[1, 0, 0, 0], [0, 1, 1, 1], [0, 0, 0, 1]], bool)
    success = np.array([[1, 0, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]], float)
    returns = np.array([[10.0, 0, 0, 0], [0, 2.0, 6.0, 4.0], [0, 0, 0, 8.0]])
    lengths = returns * 10
    student = np.broadcast_to(np.array([False, True, True, True]), done.shape)
    kind = np.broadcast_to(np.array([int(Obstacle.GAP), int(Obstacle.GAP), int(Obstacle.GAP), int(Obstacle.BOX)]),
                           done.shape)
    m = episode_metrics(done, returns, lengths, success, student, kind, task="parkour")
    assert m["train/episode_return"] == pytest.approx(6.0) and m["env/success_rate"] == pytest.approx(0.8)
    assert m["train/student_episode_return"] == pytest.approx(5.0) and m["train/student_episodes"] == 4
    assert m["env/student_success_rate"] == pytest.approx(0.75)
    assert m["env/student_success/gap"] == pytest.approx(0.5) and m["env/student_success/box"] == pytest.approx(1.0)
    assert "env/student_success/bar" not in m  # no episode of its own to average
    leap = episode_metrics(done, returns, lengths, success, student, kind, task="leap")  # one kind: no split
    assert not any(k.startswith("env/student_success/") for k in leap)
    assert "env/success_rate" not in episode_metrics(done, returns, lengths, success, student, kind, task="walk")


def test_resumed_distillation_equals_the_uninterrupted_one(teacher, tmp_path):
    straight = _distill(teacher, tmp_path / "a", 7, teacher_prob=0.5, teacher_decay=0.9)
    _distill(teacher, tmp_path / "b", 5, teacher_prob=0.5, teacher_decay=0.9)
    resumed = _distill(teacher, tmp_path / "b", 7, resume=True, teacher_prob=0.5, teacher_decay=0.9)
    assert [r["iteration"] for r in resumed] == list(range(1, 8))
    # the later part's provenance, as a resumed PPO run's (its model card lists each part)
    parts = json.loads((tmp_path / "b" / "config.json").read_text())["resumes"]
    assert [p["from_iteration"] for p in parts] == [5] and "git_commit" in parts[0] and "changes" not in parts[0]
    for a, b in zip(straight, resumed):
        for k in {k for k in a if not k.endswith("_s")}:  # all but wall-clock times and rates
            assert b[k] == pytest.approx(a[k], rel=RESUME_TOL, abs=RESUME_TOL), (a["iteration"], k)


def test_a_buffered_distillation_draws_from_its_last_rollouts_and_resumes_exactly(teacher, tmp_path):
    """DistillConfig.buffer = 3: the updates draw from up to 3 rollouts (1, 2, 3, 3, ...); the
    first update, with nothing buffered yet, is the plain run's, the later ones are not; a run
    killed at a checkpoint and resumed equals the uninterrupted one (the buffer is in the checkpoint)."""
    kw = dict(teacher_prob=0.5, teacher_decay=0.9, buffer=3)
    straight = _distill(teacher, tmp_path / "a", 7, **kw)
    assert [r["distill/buffer_rollouts"] for r in straight] == [1, 2, 3, 3, 3, 3, 3]
    plain = _distill(teacher, tmp_path / "p", 2, teacher_prob=0.5, teacher_decay=0.9)
    assert plain[0]["distill/action_loss"] == pytest.approx(straight[0]["distill/action_loss"], rel=1e-6)
    assert plain[1]["distill/action_loss"] != pytest.approx(straight[1]["distill/action_loss"], rel=1e-4)
    _distill(teacher, tmp_path / "b", 5, **kw)
    resumed = _distill(teacher, tmp_path / "b", 7, resume=True, **kw)
    for a, b in zip(straight, resumed):
        for k in {k for k in a if not k.endswith("_s")}:
            assert b[k] == pytest.approx(a[k], rel=RESUME_TOL, abs=RESUME_TOL), (a["iteration"], k)
    with pytest.raises(ValueError, match="buffer"):
        DistillConfig(buffer=0)


def test_a_buffered_update_learns_the_earlier_rollouts_labels_at_the_same_minibatch_size():
    """Hand values: a fresh student's means are ~0; this rollout's labels are 0, the buffered
    one's 2 on each of 12 joints (squared error 48 a step). Alone, the loss is the student's ~0;
    with the buffer, a minibatch of B / minibatches worlds drawn from both holds buffered worlds,
    and over the epochs the mean loss nears half of 48."""
    import functools

    import jax
    import jax.numpy as jnp

    from learning import distill as dagger
    from learning import networks, ppo

    t, b = 4, 8
    net = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio",), actor_hidden=(8,), critic_hidden=(8,),
                        gru_size=8, action_dim=12)
    cfg = DistillConfig(network=net, epochs=8, minibatches=2, learning_rate=1e-9, buffer=2)
    state = ppo.init_state(ppo.PPOConfig(), net, {"proprio": 3}, jax.random.PRNGKey(0))
    state = state.replace(opt_state=dagger._optimizer(cfg).init(state.params))
    z = functools.partial(jnp.zeros, (t, b))
    rollout = {"actor_x": jnp.zeros((t, b, 3)), "critic_x": jnp.zeros((t, b, 3)), "label": jnp.zeros((t, b, 12)),
               "prev_done": z(bool), "done": z(bool), "truncated": z(bool), "value": z(), "reward": z(),
               "h0": networks.initial_hidden(net, b)}
    old = dagger.dataset(cfg, {**rollout, "label": jnp.full((t, b, 12), 2.0)}, jnp.zeros(b))
    alone = dagger.update(cfg, state, rollout, jnp.zeros(b))[2]["distill/action_loss"]
    both = dagger.update(cfg, state, rollout, jnp.zeros(b), past=(old,))[2]["distill/action_loss"]
    assert float(alone) < 1.0
    assert 12.0 < float(both) < 36.0
    # a minibatch keeps this rollout's size: B / minibatches worlds, not (B + buffered) / minibatches
    text = jax.jit(functools.partial(dagger.update, cfg)).lower(state, rollout, jnp.zeros(b), past=(old,)).as_text()
    assert f"tensor<{t}x{b // 2}x12xf32>" in text and f"tensor<{t}x{2 * b}x12xf32>" in text


def test_an_auxiliary_head_learns_its_critic_group_shapes_the_student_and_resumes(teacher, tmp_path):
    """aux_coef > 0: a head on the student's GRU features regresses a critic group (here the
    student's own proprio, which its GRU reads, so any student can learn it): its loss falls;
    the student itself learns from it (the same seed without it gives other losses, which it
    could not if the gradient stopped at the head); a resumed run equals the uninterrupted one."""
    kw = dict(teacher_prob=0.5, teacher_decay=0.9, aux_coef=1.0, aux_groups=("proprio",))
    straight = _distill(teacher, tmp_path / "a", 7, **kw)
    assert straight[-1]["distill/aux_loss"] < straight[0]["distill/aux_loss"] / 3
    _distill(teacher, tmp_path / "b", 5, **kw)
    resumed = _distill(teacher, tmp_path / "b", 7, resume=True, **kw)
    for a, b in zip(straight, resumed):
        for k in {k for k in a if not k.endswith("_s")}:
            assert b[k] == pytest.approx(a[k], rel=RESUME_TOL, abs=RESUME_TOL), (a["iteration"], k)
    plain = _distill(teacher, tmp_path / "c", 1, teacher_prob=0.5, teacher_decay=0.9)[0]
    assert "distill/aux_loss" not in plain
    assert plain["distill/action_loss"] != pytest.approx(straight[0]["distill/action_loss"], rel=1e-6)
    with pytest.raises(ValueError, match="needs a GRU student"):
        DistillConfig(aux_coef=1.0, network=dataclasses.replace(STUDENT, gru_size=0))
    with pytest.raises(ValueError, match="must be vector critic groups"):
        DistillConfig(aux_coef=1.0, aux_groups=("depth",), network=STUDENT)


def test_the_auxiliary_targets_are_the_named_groups_columns_of_the_critic_input():
    """Hand values: critic proprio (2), height_scan (3), explicit_privileged (1), privileged (2),
    then an image, which networks.inputs puts last whatever its place in critic_obs."""
    from learning.distill import aux_columns
    net = NetworkConfig(actor_obs=("proprio",), gru_size=16,
                        critic_obs=("depth", "proprio", "height_scan", "explicit_privileged", "privileged"))
    dims = {"depth": 48 * 64, "proprio": 2, "height_scan": 3, "explicit_privileged": 1, "privileged": 2}
    cfg = DistillConfig(aux_coef=1.0, network=net)
    assert aux_columns(cfg, dims).tolist() == [2, 3, 4, 5]
    assert aux_columns(dataclasses.replace(cfg, aux_groups=("privileged",)), dims).tolist() == [6, 7]


def test_a_distillation_started_from_a_student_goes_on_from_what_it_learnt(teacher, tmp_path):
    """`cli distill --init`: a new run whose student starts from an earlier student's checkpoint
    (weights, noise, normalisers; an earlier distillation's Adam moments) begins at that student's
    action error, not a fresh one's; a student of another network is refused by name."""
    fresh = _distill(teacher, tmp_path / "first", 10, teacher_prob=0.0)
    env = PointMassEnv()
    cfg = DistillConfig(iterations=1, checkpoint_every=5, unroll=50, minibatches=2, learning_rate=3e-3, network=STUDENT,
                        teacher_prob=0.0)
    distill(env, env.nworld, cfg, teacher, tmp_path / "on", init_policy=tmp_path / "first" / "checkpoint")
    on = read_metrics(tmp_path / "on")
    assert on[0]["distill/action_loss"] < fresh[0]["distill/action_loss"] / 5
    assert on[0]["distill/action_loss"] < 2 * fresh[-1]["distill/action_loss"]
    # the moments go on: a fresh Adam's first steps move every weight by ~the learning rate (here
    # the restored moments move the weights 0.65x as far in the iteration; equal without them)
    import shutil

    import jax

    from learning.checkpoint import load_policy

    bare = tmp_path / "bare"
    shutil.copytree(tmp_path / "first" / "checkpoint", bare)
    (bare / "distill.msgpack").unlink()  # not a distillation's checkpoint: a fresh optimiser
    distill(env, env.nworld, cfg, teacher, tmp_path / "fresh-adam", init_policy=bare)
    start = load_policy(bare).params

    def moved(run):
        now = load_policy(tmp_path / run / "checkpoint").params
        return float(np.mean([np.abs(np.asarray(a) - np.asarray(b)).mean()
                              for a, b in zip(jax.tree.leaves(now), jax.tree.leaves(start))]))

    assert moved("on") < 0.8 * moved("fresh-adam"), (moved("on"), moved("fresh-adam"))
    other = dataclasses.replace(cfg, network=dataclasses.replace(STUDENT, gru_size=8))
    with pytest.raises(ValueError, match="another network"):
        distill(env, env.nworld, other, teacher, tmp_path / "other", init_policy=tmp_path / "first" / "checkpoint")


def test_each_world_learns_from_the_teacher_of_its_obstacle():
    """Skill teachers split the parkour track by obstacle kind (their recipes' tasks)."""
    from learning.distill import pick_labels, teacher_table
    from physics.terrain import Obstacle

    table = teacher_table(["leap", "climb", "run"])
    assert table[Obstacle.GAP] == 0 and table[Obstacle.BOX] == 1 and table[Obstacle.FLAT] == 2
    assert table[Obstacle.BAR] == -1  # nobody crawls: distill() refuses a track that has bars
    assert np.all(teacher_table(["walk"]) == 0)  # a lone walking teacher takes every world
    assert list(np.flatnonzero(teacher_table(["leap"]) >= 0)) == [Obstacle.GAP]  # a lone skill teacher only its own
    with pytest.raises(ValueError, match="both claim"):
        teacher_table(["leap", "long_jump"])
    actions = np.stack([np.full((3, 12), k, np.float32) for k in range(3)])  # teacher k says k
    worlds = np.array([int(Obstacle.BOX), int(Obstacle.FLAT), int(Obstacle.GAP)])
    np.testing.assert_array_equal(np.asarray(pick_labels(actions, table, worlds))[:, 0], [1, 2, 0])


def test_a_depth_student_keeps_images_out_of_the_normaliser_and_loads_without_training_code(tmp_path):
    """Seed 001's student: CNN [16, 32, 32] / [5, 4, 3] / pools [2, 2, 1] -> 128 latent with
    proprioception into a GRU; the image passes raw (a near obstacle in a rarely-near pixel is
    not clipped at 5 sigma), and its checkpoint loads as any other (learning.checkpoint)."""
    import jax
    import jax.numpy as jnp

    from learning import checkpoint, networks, ppo
    from learning.networks import NetworkConfig

    dims = {"proprio": 45, "depth": 48 * 64, "privileged": 13}
    net = NetworkConfig(actor_obs=("proprio", "depth"), critic_obs=("proprio", "privileged"), gru_size=32, actor_hidden=(32,))
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    enc = state.params["params"]["actor_image"]
    assert [enc[f"Conv_{i}"]["kernel"].shape for i in range(3)] == [(5, 5, 1, 16), (4, 4, 16, 32), (3, 3, 32, 32)]
    # 48x64 -conv5-> 44x60 -pool2-> 22x30 -conv4-> 19x27 -pool2-> 9x13 -conv3-> 7x11 x 32 channels
    assert enc["Dense_0"]["kernel"].shape == (7 * 11 * 32, 128)
    assert state.actor_stats.mean.shape == (45,)  # proprioception only
    obs = {"proprio": jnp.ones((4, 45)), "depth": jnp.full((4, 48 * 64), 0.25), "privileged": jnp.zeros((4, 13))}
    state, out = ppo.observe_and_act(net, state, obs, networks.initial_hidden(net, 4), jax.random.PRNGKey(1))
    actor_x = np.asarray(out[5])
    assert actor_x.shape == (4, 45 + 48 * 64) and np.all(actor_x[:, 45:] == 0.25)
    checkpoint.save(tmp_path / "student", state, net, dims, {})
    loaded = checkpoint.load_policy(tmp_path / "student")
    again = ppo.act(net, checkpoint.policy_as_state(loaded), obs, networks.initial_hidden(net, 4), jax.random.PRNGKey(1),
                    deterministic=True)[0]
    mean = ppo.act(net, state, obs, networks.initial_hidden(net, 4), jax.random.PRNGKey(1), deterministic=True)[0]
    np.testing.assert_allclose(np.asarray(again), np.asarray(mean), atol=1e-6)


def test_the_update_encodes_each_distinct_depth_frame_once_with_the_same_values_and_gradients():
    """A frame stays in the observation for 5 steps (10 Hz camera, 50 Hz policy): the update
    encodes a sequence batch's distinct frames only (networks.sequence_frames bounds them), and
    the student's actions, values and gradients equal those of encoding every step's image; a
    reset's extra frame and an unchanged frame read right. The max-pool by reshape equals
    nn.max_pool."""
    import flax.linen as nn
    import jax
    import jax.numpy as jnp

    from learning import networks
    from learning.networks import ActorCritic, NetworkConfig

    rng = np.random.default_rng(0)
    y = jnp.asarray(rng.random((3, 45, 61, 4)), jnp.float32)
    np.testing.assert_array_equal(networks.max_pool(y, 2), nn.max_pool(y, (2, 2), strides=(2, 2)))
    t, b, p = 24, 6, 48 * 64
    held = np.take_along_axis(rng.random((7, b, p)), ((np.arange(t)[:, None] + np.arange(b)[None] % 5) // 5)[..., None], 0)
    held[9, 2] = rng.random(p)  # an episode start's frame between two refreshes
    held[:, 5] = held[0, 5]  # a world whose image never changes
    frames = networks.sequence_frames(held, worlds=b, multiple=8)
    # phases 0-4: 5, 5, 6, 6, 6 frames; world 2 two more (its odd frame, then the held one again); world 5 one
    assert np.asarray(networks.frame_starts(held)).sum(axis=0).tolist() == [5, 5, 8, 6, 6, 1] and frames == 32
    assert networks.sequence_frames(rng.random((t, b, p)), worlds=b) is None  # a new image every step: no saving
    net = NetworkConfig(actor_obs=("proprio", "depth"), critic_obs=("proprio",), gru_size=16, actor_hidden=(32,),
                        critic_hidden=(32,))
    x = jnp.asarray(np.concatenate([rng.random((t, b, 45)), held], -1), jnp.float32)
    critic_x, first = jnp.asarray(rng.random((t, b, 45)), jnp.float32), jnp.zeros((t, b), bool).at[9, 2].set(True)
    h0 = networks.initial_hidden(net, b)
    params = ActorCritic(net).init(jax.random.PRNGKey(0), x, critic_x, first, h0)

    def run(frames):
        def f(params):
            mean, value, _ = ActorCritic(net, sequence_frames=frames).apply(params, x, critic_x, first, h0)
            return jnp.sum(jnp.sin(mean)) + jnp.sum(value), (mean, value)
        return jax.grad(f, has_aux=True)(params)

    (grads, (mean, value)), (grads_all, (mean_all, value_all)) = run(frames), run(None)
    np.testing.assert_allclose(mean, mean_all, atol=1e-6)
    np.testing.assert_allclose(value, value_all, atol=1e-6)
    # float32 sums in another order: the first conv kernel's gradient adds ~1e5 products (1.4e-5 of
    # its largest entry on an AMD EPYC, under 1e-5 elsewhere); a frame read wrong moves it by O(1)
    for g, g_all in zip(jax.tree.leaves(grads), jax.tree.leaves(grads_all)):
        np.testing.assert_allclose(g, g_all, atol=1e-4 * float(np.abs(g_all).max()) + 1e-7)


def test_a_distillation_ships_with_its_teachers_on_the_card(teacher, tmp_path):
    from eval.report import ship_policy

    _distill(teacher, tmp_path / "d", 2, teacher_prob=0.0)
    dest = ship_policy(tmp_path / "d", tmp_path / "shipped" / "student")
    training = json.loads((dest / "training.json").read_text())
    assert training["distilled_from"] == [str(teacher)] and training["iterations"] == 2 and training["wall_time_h"] > 0
    # the teacher's own training rides along (a run folder's checkpoint: its 40 iterations)
    chain = training["teacher_chains"][0]
    assert chain["policy"] == str(teacher) and chain["env_steps"] == read_metrics(teacher.parent)[-1]["env_steps"] > 0
    card = (dest / "MODEL_CARD.md").read_text()
    assert "DAgger iterations: 2" in card and f"`{teacher}` ({chain['env_steps']:,} env steps" in card


@pytest.mark.parametrize("epochs", [1, 2])
def test_a_depth_students_update_runs_its_minibatches_as_straight_line_code(epochs):
    """XLA's CPU backend ran the encoder's convolution gradient ~10x slower inside a rolled loop
    (a 16-world minibatch of the depth student: 8.7 s vs 0.7 s), so distill.update unrolls its
    epochs and minibatches for a network with an image: its program has two loops fewer than
    the same update of a vector-only student. One epoch too (an unrolled 1-long lax.scan ran the
    update ~30x slower than python loops, session 28)."""
    import functools

    import jax
    import jax.numpy as jnp

    from learning import distill as dagger
    from learning import networks, ppo

    t, b = 4, 4
    dims = {"proprio": 45, "depth": 48 * 64}

    def loops(net):
        cfg = DistillConfig(network=net, epochs=epochs, minibatches=2)
        state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
        state = state.replace(opt_state=dagger._optimizer(cfg).init(state.params))
        da, dc = (sum(dims[g] for g in names) for names in (net.actor_obs, net.critic_obs))
        z = functools.partial(jnp.zeros, (t, b))
        rollout = {"actor_x": jnp.zeros((t, b, da)), "critic_x": jnp.zeros((t, b, dc)), "label": jnp.zeros((t, b, 12)),
                   "prev_done": z(bool), "done": z(bool), "truncated": z(bool), "value": z(), "reward": z(),
                   "h0": networks.initial_hidden(net, b)}
        text = jax.jit(functools.partial(dagger.update, cfg)).lower(state, rollout, jnp.zeros(b)).as_text()
        return text.count("stablehlo.while")

    vector = NetworkConfig(actor_obs=("proprio",), critic_obs=("proprio",), actor_hidden=(32,), critic_hidden=(32,))
    # the loops both keep: GAE's backward scan and the minibatch permutation's
    assert loops(vector) - loops(dataclasses.replace(vector, actor_obs=("proprio", "depth"))) == 2


def test_a_world_changes_driver_only_where_its_episode_ends_and_its_end_is_the_drivers():
    """learning.distill.collect on a scripted env (4 worlds x 5 steps; the teacher says +1, the
    student -1): worlds 0-1 start student-driven, 2-3 teacher-driven; world 0's episode ends at
    step 1 and world 2's at step 2. The driver is redrawn only at those ends (teacher_prob 1: the
    teacher takes over, 0: the student), the ended episode is scored as the old driver's, and
    every step's label is the teacher's, whoever drove it."""
    import jax
    import jax.numpy as jnp
    from flax import struct

    from learning import networks, ppo
    from learning.distill import collect
    from learning.train import Collector

    @struct.dataclass
    class S:
        t: jnp.ndarray
        done: jnp.ndarray
        reward: jnp.ndarray
        truncated: jnp.ndarray
        last_return: jnp.ndarray
        last_length: jnp.ndarray

    ends_at = np.zeros((5, 4), bool)
    ends_at[1, 0] = ends_at[2, 2] = True

    class Scripted:
        obs_dims = {"proprio": 2, "privileged": 1}

        def __init__(self):
            self.applied = []

        def observe(self, s):
            return {"proprio": jnp.zeros((4, 2)), "privileged": jnp.zeros((4, 1))}

        def step(self, s, action):
            self.applied.append(np.asarray(action)[:, 0])
            z = jnp.zeros(4)
            return S(s.t + 1, jnp.asarray(ends_at[int(s.t)]), z, jnp.zeros(4, bool), z, z)

    caches = []  # what each call is given: None at a rollout's start, then the call before's

    def student_act(state, obs, h, key, cache):
        caches.append(cache)
        a = -jnp.ones((4, 1))
        return state, (a, jnp.zeros(4), jnp.zeros(4), a, h, jnp.zeros((4, 2)), jnp.zeros((4, 3))), len(caches)

    def teacher_act(obs, th, kinds):
        return jnp.ones((4, 1)), th

    state = ppo.init_state(ppo.PPOConfig(), STUDENT, Scripted.obs_dims, jax.random.PRNGKey(0))
    s0 = S(jnp.asarray(0), jnp.zeros(4, bool), jnp.zeros(4), jnp.zeros(4, bool), jnp.zeros(4), jnp.zeros(4))
    first = jnp.asarray([False, False, True, True])
    expected = {1.0: [[-1, -1, 1, 1], [-1, -1, 1, 1], [1, -1, 1, 1], [1, -1, 1, 1], [1, -1, 1, 1]],
                0.0: [[-1, -1, 1, 1], [-1, -1, 1, 1], [-1, -1, 1, 1], [-1, -1, -1, 1], [-1, -1, -1, 1]]}
    for prob, applied in expected.items():
        env = Scripted()
        cfg = DistillConfig(unroll=5, teacher_prob=prob, teacher_decay=1.0, network=STUDENT)
        c = Collector(s0, networks.initial_hidden(STUDENT, 4), jnp.zeros(4, bool))
        _, rollout, _, _, _, drives, info = collect(env, cfg, (student_act, teacher_act), state, c, None, first)
        np.testing.assert_array_equal(np.stack(env.applied), applied, err_msg=f"teacher_prob {prob}")
        np.testing.assert_array_equal(np.asarray(rollout["label"])[..., 0], np.ones((5, 4)))
        np.testing.assert_array_equal(np.asarray(drives), np.asarray(applied[-1]) > 0)
        done, student = (np.stack([np.asarray(e[i]) for e in info["ends"]]) for i in (0, 4))
        np.testing.assert_array_equal(done, ends_at)
        assert student[1, 0] and not student[2, 2]  # world 0's episode was the student's, world 2's the teacher's
        assert info["teacher_share"] == pytest.approx(np.mean(np.asarray(applied) > 0))
        n = len(caches)  # the rollout starts without a cache, then each step gets the one before's
        assert caches[-5:] == [None, n - 4, n - 3, n - 2, n - 1]


def test_the_students_act_encodes_only_the_changed_depth_images_with_the_same_outputs():
    """learning.distill.student_actor over 12 steps of 20 worlds whose images change at staggered
    steps (a 10 Hz camera at 50 Hz), one world never: its actions, values, hidden states and
    normalisers equal ppo.observe_and_act's at every step (to float rounding: the encoder's
    batches differ), and a latent is encoded again only where the image changed."""
    import jax
    import jax.numpy as jnp

    from learning import networks, ppo
    from learning.distill import student_actor

    rng = np.random.default_rng(0)
    dims = {"proprio": 45, "depth": 48 * 64, "privileged": 3}
    net = NetworkConfig(actor_obs=("proprio", "depth"), critic_obs=("proprio", "privileged"), gru_size=16,
                        actor_hidden=(32,), critic_hidden=(32,))
    t, b = 12, 20  # 20 worlds: 4 change per step, encoded as a batch of 16 (< 20)
    held = np.take_along_axis(rng.random((4, b, 48 * 64)), ((np.arange(t)[:, None] + np.arange(b)[None] % 5) // 5)[..., None], 0)
    held[:, 5] = held[0, 5]  # never changes
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    cached, plain = student_actor(net), jax.jit(lambda s, o, h, k: ppo.observe_and_act(net, s, o, h, k))
    s1, s2, h1, h2, cache = state, state, networks.initial_hidden(net, b), networks.initial_hidden(net, b), None
    for k in range(t):
        obs = {"proprio": jnp.asarray(rng.random((b, 45)), jnp.float32), "depth": jnp.asarray(held[k], jnp.float32),
               "privileged": jnp.asarray(rng.random((b, 3)), jnp.float32)}
        key = jax.random.PRNGKey(k)
        s1, out1, cache = cached(s1, obs, h1, key, cache)
        s2, out2 = plain(s2, obs, h2, key)
        for a, c in zip(jax.tree.leaves(out1), jax.tree.leaves(out2)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-5, atol=1e-6, err_msg=f"step {k}")
        h1, h2 = out1[4], out2[4]
    np.testing.assert_allclose(np.asarray(s1.actor_stats.mean), np.asarray(s2.actor_stats.mean), rtol=1e-6)
    # an unchanged image keeps its cached latent, a changed one is encoded again: with world 0's
    # and 5's cached latents spoilt and only world 0's image new, world 5 alone acts otherwise
    img, latent = cache
    obs["depth"] = obs["depth"].at[0].set(jnp.asarray(rng.random(48 * 64), jnp.float32))
    _, out1, _ = cached(s1, obs, h1, key, (img, latent.at[jnp.asarray([0, 5])].set(0.0)))
    _, out2 = plain(s1, obs, h1, key)
    gap = np.abs(np.asarray(out1[3]) - np.asarray(out2[3])).max(axis=-1)
    assert gap[5] > 1e-4 and np.all(np.delete(gap, 5) < 1e-5), gap


def test_a_students_critic_can_read_another_scan_than_its_actor():
    """student_actor with critic_obs (DistillConfig.critic_scan "env"): the actor's outputs and
    normaliser are ppo.observe_and_act's on the actor's obs, the critic's (value, input, hidden
    state, normaliser) its on critic_obs; a scan student without an image as one with."""
    import jax
    import jax.numpy as jnp

    from learning import networks, ppo
    from learning.distill import student_actor

    rng = np.random.default_rng(1)
    dims = {"proprio": 45, "height_scan": 12, "privileged": 3}
    net = NetworkConfig(actor_obs=("proprio", "height_scan"), critic_obs=("proprio", "height_scan", "privileged"),
                        gru_size=16, actor_hidden=(32,), critic_hidden=(32,))
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    step, plain = student_actor(net), jax.jit(lambda s, o, h, k: ppo.observe_and_act(net, s, o, h, k))
    s1, sa, sc = state, state, state
    h1 = ha = hc = networks.initial_hidden(net, 6)
    for k in range(4):
        obs = {g: jnp.asarray(rng.random((6, d)), jnp.float32) for g, d in dims.items()}
        env = {**obs, "height_scan": obs["height_scan"] + 1.0}  # the critic's scan differs from the actor's
        key = jax.random.PRNGKey(k)
        s1, out, cache = step(s1, obs, h1, key, None, env)
        sa, on_actor = plain(sa, obs, ha, key)
        sc, on_critic = plain(sc, env, hc, key)
        assert cache is None
        for i in (0, 1, 3, 5):  # action, log_prob, mean, actor_x
            np.testing.assert_allclose(np.asarray(out[i]), np.asarray(on_actor[i]), rtol=1e-5, atol=1e-6)
        for i in (2, 6):  # value, critic_x
            np.testing.assert_allclose(np.asarray(out[i]), np.asarray(on_critic[i]), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(out[4][0]), np.asarray(on_actor[4][0]), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(out[4][1]), np.asarray(on_critic[4][1]), rtol=1e-5, atol=1e-6)
        assert not np.allclose(np.asarray(on_actor[6]), np.asarray(on_critic[6]))
        h1 = ha = hc = out[4]  # both references go on from the student's hidden state
    np.testing.assert_allclose(np.asarray(s1.actor_stats.mean), np.asarray(sa.actor_stats.mean), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s1.critic_stats.mean), np.asarray(sc.critic_stats.mean), rtol=1e-6)
    with pytest.raises(ValueError, match="critic_scan"):
        DistillConfig(critic_scan="env")  # the full view: the critic reads the env's already
    with pytest.raises(ValueError, match="critic_scan 'view'"):
        DistillConfig(network=NetworkConfig(actor_obs=("proprio", "depth"), critic_obs=("proprio", "height_scan")),
                      scan_view="camera", critic_scan="env", latent_coef=1.0)


def _scan_and_depth_students(tmp_path):
    """A random scan-eyed student (normalisers of random mean and spread, saved and loaded as a
    checkpoint) and the depth student's network it fits: the scan 20 wide, so its latent too."""
    import jax
    import jax.numpy as jnp

    from learning import checkpoint, ppo
    from learning.distill import scan_eyes

    dims = {"proprio": 45, "height_scan": 20, "privileged": 13, "depth": 48 * 64}
    net = NetworkConfig(actor_obs=("proprio", "depth"), critic_obs=("proprio", "height_scan", "privileged"), gru_size=16,
                        actor_hidden=(32,), critic_hidden=(32,), image_latent=20)
    scan_net = dataclasses.replace(scan_eyes(net), image_latent=128)  # its latent width is unused: no image
    assert scan_net.actor_obs == ("proprio", "height_scan")
    rng = np.random.default_rng(0)
    state = ppo.init_state(ppo.PPOConfig(), scan_net, dims, jax.random.PRNGKey(3))
    stats = lambda n: ppo.RunningStats(jnp.asarray(rng.normal(size=n), jnp.float32),  # noqa: E731
                                       jnp.asarray(rng.uniform(0.5, 2.0, n), jnp.float32), jnp.asarray(100.0))
    actor, critic = stats(65), stats(78)  # both follow the same scan: its columns alike
    critic = critic.replace(mean=critic.mean.at[45:65].set(actor.mean[45:]), var=critic.var.at[45:65].set(actor.var[45:]))
    state = state.replace(actor_stats=actor, critic_stats=critic)
    checkpoint.save(tmp_path / "scan", state, scan_net, dims, {})
    return net, dims, checkpoint.load_policy(tmp_path / "scan")


def test_a_depth_student_started_from_a_scan_student_acts_as_it_where_its_latent_reads_the_scan(tmp_path):
    """Phase 2 of the two-phase student: every weight but the image encoder's is the scan
    student's, the offset folded into the GRU's input biases, so that fed the normalised scan +
    SCAN_LATENT_OFFSET where its image latent goes, the depth student's GRU, actions and values
    are the scan student's over several steps; the actor's normaliser is the scan student's less
    the scan columns. A student of another network is refused."""
    import jax
    import jax.numpy as jnp

    from learning import networks, ppo
    from learning.distill import SCAN_LATENT_OFFSET, scan_eyes, start_from_scan_student
    from learning.networks import ActorCritic

    net, dims, scan = _scan_and_depth_students(tmp_path)
    template = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(5))
    state = start_from_scan_student(template, net, scan)
    np.testing.assert_array_equal(state.actor_stats.mean, scan.actor_stats.mean[:45])
    np.testing.assert_array_equal(state.params["params"]["log_std"], scan.params["params"]["log_std"])
    encoder, fresh = state.params["params"]["actor_image"], template.params["params"]["actor_image"]
    np.testing.assert_array_equal(encoder["Conv_0"]["kernel"], fresh["Conv_0"]["kernel"])
    np.testing.assert_array_equal(encoder["Dense_0"]["kernel"], fresh["Dense_0"]["kernel"])
    assert np.all(np.asarray(encoder["Dense_0"]["bias"]) == SCAN_LATENT_OFFSET)  # a fresh latent reads about the mean scan
    core = jax.jit(ActorCritic(dataclasses.replace(net, actor_obs=("proprio",))).apply)  # as distill.student_actor runs it
    scan_apply = jax.jit(ActorCritic(scan.network).apply)
    rng = np.random.default_rng(1)
    h_scan = h_depth = networks.initial_hidden(net, 8)
    first = jnp.zeros((1, 8), bool)
    for _ in range(4):
        obs = {k: jnp.asarray(rng.normal(size=(8, d)), jnp.float32) for k, d in dims.items() if k != "depth"}
        xs = networks.inputs(obs, scan.network.actor_obs, scan.actor_stats)
        xc = networks.inputs(obs, net.critic_obs, scan.critic_stats)
        xd = jnp.concatenate([networks.inputs(obs, ("proprio",), state.actor_stats), xs[:, 45:] + SCAN_LATENT_OFFSET], -1)
        mean_s, value_s, h_scan = scan_apply(scan.params, xs[None], xc[None], first, h_scan)
        xc = networks.inputs(obs, net.critic_obs, state.critic_stats)
        mean_d, value_d, h_depth = core(state.params, xd[None], xc[None], first, h_depth)
        np.testing.assert_allclose(mean_d, mean_s, atol=1e-5)
        np.testing.assert_allclose(value_d, value_s, atol=1e-5)
        np.testing.assert_allclose(h_depth[0], h_scan[0], atol=1e-5)
    assert np.abs(np.asarray(h_scan[0])).max() > 0.1  # the GRU's state is not trivially equal
    with pytest.raises(ValueError, match="not this depth student's"):
        start_from_scan_student(template, dataclasses.replace(net, gru_size=8), scan)
    with pytest.raises(ValueError, match="as wide as the scan"):
        start_from_scan_student(template, dataclasses.replace(net, image_latent=128), scan)
    with pytest.raises(ValueError, match="normalise the scan differently"):
        start_from_scan_student(template, net, scan.replace(critic_stats=scan.critic_stats.replace(
            mean=scan.critic_stats.mean + 0.1)))
    # the image's latent goes last whatever follows it in the actor's groups
    ftg = dataclasses.replace(net, actor_obs=("proprio", "depth", "ftg"))
    assert scan_eyes(ftg).actor_obs == ("proprio", "ftg", "height_scan")


def test_the_latent_loss_reads_each_distinct_frame_once_against_the_scan_where_it_first_shows():
    """latent_loss: the squared error of each distinct frame's latent to the normalised scan +
    offset at the step the frame first shows, the same whether the update encodes every step's
    image or the distinct frames only (networks.sequence_frames), and equal to the hand sum."""
    import functools

    import jax
    import jax.numpy as jnp

    from learning import distill as dagger
    from learning.distill import SCAN_LATENT_OFFSET
    from learning.networks import ActorCritic

    rng = np.random.default_rng(2)
    t, b, p, s = 12, 4, 48 * 64, 20
    held = np.take_along_axis(rng.random((4, b, p)), ((np.arange(t)[:, None] + np.arange(b)[None]) // 5)[..., None], 0)
    held[7, 1] = rng.random(p)  # an episode start's frame between two refreshes
    net = NetworkConfig(actor_obs=("proprio", "depth"), critic_obs=("proprio", "height_scan"), gru_size=16,
                        actor_hidden=(32,), critic_hidden=(32,), image_latent=s)
    cfg = DistillConfig(network=net, latent_coef=1.0)
    scan = rng.normal(size=(t, b, s))
    batch = {"actor_x": jnp.asarray(np.concatenate([rng.random((t, b, 45)), held], -1), jnp.float32),
             "critic_x": jnp.asarray(np.concatenate([rng.random((t, b, 45)), scan], -1), jnp.float32),
             "prev_done": jnp.zeros((t, b), bool), "label": jnp.zeros((t, b, 12)), "returns": jnp.zeros((t, b))}
    batch["h0"] = (jnp.zeros((b, 16)), jnp.zeros((b, 16)))
    params = ActorCritic(net).init(jax.random.PRNGKey(0), batch["actor_x"], batch["critic_x"], batch["prev_done"], batch["h0"])
    latent_cols = jnp.arange(45, 45 + s)
    frames = dagger.networks.sequence_frames(held, worlds=b, multiple=4)
    assert frames == 16  # 14 distinct frames, padded
    got = {f: float(dagger.loss(params, None, ActorCritic(net, sequence_frames=f), cfg, batch, latent_cols=latent_cols)[1]
                    ["distill/latent_loss"]) for f in (None, frames)}
    encode = functools.partial(ActorCritic(net).apply, params, method=lambda m, x: m.actor_image(x))
    errors = [np.sum((np.asarray(encode(jnp.asarray(held[i, w][None], jnp.float32)))[0] - scan[i, w] - SCAN_LATENT_OFFSET) ** 2)
              for i in range(t) for w in range(b) if i == 0 or np.any(held[i, w] != held[i - 1, w])]
    assert len(errors) == 3 + 5 + 3 + 3  # world 1: its 3 frames, the odd one and the held one again after it
    hand = np.sum(errors) / (len(errors) * s)
    assert got[None] == pytest.approx(hand, rel=1e-5) and got[frames] == pytest.approx(hand, rel=1e-5)
    # it enters the loss by latent_coef: the total moves by the coefficient's share of it
    total = {c: float(dagger.loss(params, None, ActorCritic(net, sequence_frames=frames), dataclasses.replace(cfg, latent_coef=c),
                                  batch, latent_cols=latent_cols)[0]) for c in (1.0, 3.0)}
    assert total[3.0] - total[1.0] == pytest.approx(2 * hand, rel=1e-4)


def test_the_camera_view_of_the_scan_is_the_scan_of_the_time_the_shown_frame_was_taken():
    """scan_view "camera": a world reads the scan of the step its depth image's frame was taken
    (10 Hz frames, the newest at least its latency old: physics.depth's rule), the rows nearer
    than camera_scan_x zeroed; an episode start has only its first step's scan. Hand values with
    a scan that reads the number of the step it was taken at."""
    import types

    import jax.numpy as jnp

    from learning.distill import camera_view
    from physics import depth
    from physics.depth import DepthConfig, DepthStream
    from physics.sim import ScanConfig

    cam, scan_cfg = DepthConfig(size=(2, 2)), ScanConfig()
    env = types.SimpleNamespace(cfg=types.SimpleNamespace(depth=cam, scan=scan_cfg), dt=0.02)
    view = camera_view(DistillConfig(scan_view="camera"), env)
    near = scan_cfg.points()[:, 0] < 0.75
    assert near.sum() == 8 * 11  # rows -0.45 .. 0.6 m
    n, frame = 2, jnp.zeros((2, 2, 2))
    stream = depth.start(DepthStream.zeros(n, cam), jnp.ones(n, bool), frame, jax_key(0), cam)
    stream = stream.replace(latency=jnp.asarray([0.22, 0.20]))
    steps, scans, seen = np.zeros(n, int), None, {}
    for g in range(37):
        if g == 20:  # world 1's episode ends: it starts again, its camera too
            steps[1] = 0
            stream = depth.start(stream, jnp.asarray([False, True]), frame, jax_key(1), cam)
            stream = stream.replace(latency=jnp.asarray([0.22, 0.20]))
        elif g and g % 5 == 0:  # the env renders every 5th step, at the worlds' episode times
            stream = depth.push(stream, frame, jnp.asarray(steps * 0.02, jnp.float32))
        obs = {"height_scan": jnp.full((n, len(near)), float(g))}
        if g == 36:  # a latency ramp at 0: the newest frame's scan, step 35's
            newest = np.asarray(view(jnp.asarray(steps), stream, obs, scans, 0.0)[1]["height_scan"])
        scans, out = view(jnp.asarray(steps), stream, obs, scans)
        seen[g] = np.asarray(out["height_scan"])
        steps = steps + 1
    assert np.all(seen[7][:, near] == 0)
    # world 0 (latency 0.22 s): at step 11 the newest frame >= 0.22 s old is step 0's; 16: step 5's; 25: step 10's
    assert [seen[g][0, -1] for g in (0, 10, 11, 15, 16, 25, 30)] == [0, 0, 0, 0, 5, 10, 15]
    # world 1 (0.20 s): steps 15-19 show step 5's frame; its new episode (from step 20) shows its first step's
    # until a frame is 0.2 s old (step 30 shows step 20's, 10 steps in), then step 25's at 36
    assert [seen[g][1, -1] for g in (15, 19, 20, 29, 30, 35, 36)] == [5, 5, 20, 20, 20, 25, 25]
    assert newest[:, -1].tolist() == [35, 35]


def test_an_encoder_warmup_moves_only_the_image_encoder_until_it_ends():
    """encoder_warmup: an update before the warm-up's end moves the image encoder's weights and
    no other (the GRU, the heads, the critic); the first after it moves them all. Adam's moments
    of the held weights follow their gradients meanwhile, so that first step is not a fresh
    Adam's (every weight by the whole learning rate)."""
    import functools

    import jax
    import jax.numpy as jnp

    from learning import distill as dagger
    from learning import networks, ppo

    t, b = 6, 4
    dims = {"proprio": 45, "depth": 48 * 64}
    net = NetworkConfig(actor_obs=("proprio", "depth"), critic_obs=("proprio",), gru_size=8, actor_hidden=(16,),
                        critic_hidden=(16,))
    cfg = DistillConfig(network=net, epochs=1, minibatches=1, encoder_warmup=2)
    state = ppo.init_state(ppo.PPOConfig(), net, dims, jax.random.PRNGKey(0))
    state = state.replace(opt_state=dagger._optimizer(cfg).init(state.params))
    rng = np.random.default_rng(0)
    z = functools.partial(jnp.zeros, (t, b))
    rollout = {"actor_x": jnp.asarray(rng.random((t, b, 45 + 48 * 64)), jnp.float32),
               "critic_x": jnp.asarray(rng.random((t, b, 45)), jnp.float32),
               "label": jnp.asarray(rng.normal(size=(t, b, 12)), jnp.float32), "prev_done": z(bool), "done": z(bool),
               "truncated": z(bool), "value": z(), "reward": jnp.asarray(rng.random((t, b)), jnp.float32),
               "h0": networks.initial_hidden(net, b)}
    update = jax.jit(functools.partial(dagger.update, cfg))

    def moved(before, after):
        return {k: bool(any(np.any(np.asarray(x) != np.asarray(y)) for x, y in zip(jax.tree.leaves(before["params"][k]),
                                                                                   jax.tree.leaves(after["params"][k]))))
                for k in before["params"]}

    for it in range(3):
        new, _, _ = update(state, rollout, jnp.zeros(b))
        change = moved(state.params, new.params)
        assert change["actor_image"]
        assert not change["log_std"]  # the teacher's noise: no loss reads it
        assert all(change[k] == (it >= 2) for k in change if k not in ("actor_image", "log_std")), (it, change)
        second_moments = [leaf for path, leaf in jax.tree_util.tree_leaves_with_path(new.opt_state)
                          if "nu" in jax.tree_util.keystr(path) and "actor_rnn" in jax.tree_util.keystr(path)]
        assert second_moments and all(float(jnp.max(v)) > 0 for v in second_moments), it
        state = new


def _scan_toy_env():
    """The toy point mass at 50 Hz with a height scan that shows how far its target is (every
    point alike) and no camera: a phase-1 scan student's env, whose view's frame times come
    from a FrameClock (physics.env's global step count as total_steps)."""
    import types

    import jax.numpy as jnp
    from flax import struct

    from learning.toy import ToyState
    from physics.sim import ScanConfig

    scan = ScanConfig()
    n_scan = len(scan.points())

    @struct.dataclass
    class ScanState(ToyState):
        total_steps: jnp.ndarray = 0

    @dataclasses.dataclass(frozen=True)
    class ScanToyEnv(PointMassEnv):
        dt: float = 0.02
        horizon: int = 60
        obs_dims = {"proprio": 2, "privileged": 1, "height_scan": n_scan}
        cfg = types.SimpleNamespace(depth=None, scan=scan, task="walk")

        def reset(self, key, levels=None, stagger=False):
            s = super().reset(key, levels, stagger)
            return ScanState(**{f.name: getattr(s, f.name) for f in dataclasses.fields(s)}, total_steps=jnp.asarray(0))

        def step(self, s, action):
            return super().step(s, action).replace(total_steps=s.total_steps + 1)

        def observe(self, s):
            return {**super().observe(s), "height_scan": jnp.repeat((s.target - s.pos)[:, None], n_scan, axis=1)}

    return ScanToyEnv()


def test_a_scan_student_on_the_camera_view_needs_no_render_and_resumes_exactly(teacher, tmp_path):
    """scan_view "camera" in an env without a camera (a phase-1 scan student): the view's frame
    times come from a camera_scan.FrameClock, kept in the checkpoint, so a resumed run equals
    the uninterrupted one; the checkpoint's meta says the actor read the view (view_meta)."""
    from learning import checkpoint

    net = NetworkConfig(actor_obs=("proprio", "height_scan"), critic_obs=("proprio", "height_scan", "privileged"),
                        actor_hidden=(32,), critic_hidden=(32,), gru_size=16, action_dim=1)

    def run(folder, iterations, resume=False):
        env = _scan_toy_env()
        cfg = DistillConfig(iterations=iterations, checkpoint_every=5, unroll=50, minibatches=2, network=net,
                            teacher_prob=0.5, teacher_decay=0.9, scan_view="camera", camera_scan_x=0.0)
        distill(env, env.nworld, cfg, teacher, folder, resume=resume)
        return read_metrics(folder)

    straight = run(tmp_path / "a", 7)
    run(tmp_path / "b", 5)
    resumed = run(tmp_path / "b", 7, resume=True)
    for a, b in zip(straight, resumed):
        for k in {k for k in a if not k.endswith("_s")}:
            assert b[k] == pytest.approx(a[k], rel=RESUME_TOL, abs=RESUME_TOL), (a["iteration"], k)
    assert checkpoint.load_policy(tmp_path / "b" / "checkpoint").meta["scan_view"] == {"x": 0.0}
