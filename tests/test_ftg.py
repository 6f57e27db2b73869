"""Seed 002's setting: the foot trajectory generator and leg IK (physics.ftg), its reward (Table
III), and both as options of the env, the recipe and the CLI."""

import dataclasses
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from physics import ftg
from physics.mjcf import model_index, robot_spec
from physics.rewards import SEED002_REWARDS, TERMS, Transition, compute
from physics.robot import morph
from physics.robots import get

DESIGNS = np.array([[1.0, 1.0, 1.0, 1.0], [0.6, 1.4, 1.4, 0.6], [1.4, 0.6, 0.6, 1.4], [0.8, 1.2, 1.1, 0.7]], np.float32)


def test_phases_advance_at_base_plus_offset_frequency_and_wrap():
    cfg = ftg.FTGConfig(base_freq=1.0, freq_scale=0.5)
    state = ftg.FTGState.start(cfg, 1)  # trot: (0, pi, pi, 0)
    offsets = jnp.array([[0.0, 1.0, -2.0, -4.0]])  # 1, 1.5, 0 Hz; 1 - 2 = -1 Hz is held at 0
    for _ in range(60):  # 1.2 s at dt 0.02
        state = ftg.advance(cfg, state, offsets, 0.02)
    # 1 Hz: 2.4 pi -> 0.4 pi (one wrap); 1.5 Hz from pi: 4.6 pi -> 0.6 pi (two wraps); 0 Hz: unmoved
    np.testing.assert_allclose(np.asarray(state.phase[0]), [0.4 * np.pi, 0.6 * np.pi, np.pi, 0.0], atol=1e-4)
    np.testing.assert_allclose(np.asarray(state.freq[0]), [1.0, 1.5, 0.0, 0.0])
    assert float(state.phase.max()) < 2 * np.pi


def test_swing_height_is_lee_et_al_cubic():
    phases = jnp.array([0.0, 0.5 * np.pi, np.pi, 1.25 * np.pi, 1.5 * np.pi, 1.75 * np.pi, 2 * np.pi - 1e-6])
    # k = 2 (phi - pi) / pi: -2k^3 + 3k^2 on [0, 1] (k = 0.5: 0.5), 2k^3 - 9k^2 + 12k - 4 on [1, 2]
    expected = 0.1 * np.array([0.0, 0.0, 0.0, 0.5, 1.0, 0.5, 0.0])
    np.testing.assert_allclose(np.asarray(ftg.swing_height(phases, 0.1)), expected, atol=1e-6)


def _joints_near_default(cfg, rng, n):
    """(n, 12) angles around the default pose, on its knee branch: reachable feet by construction."""
    q = np.tile(cfg.default_pose, 4)[None] + rng.uniform(-0.35, 0.35, (n, 12))
    return q.astype(np.float32)


@pytest.mark.parametrize("name", ["lite3", "anymal_like"])
def test_inverse_kinematics_round_trip_and_native_mujoco_feet(name):
    cfg = get(name)
    robot = cfg.load()
    legs = ftg.LegGeometry.of(robot, cfg.default_pose)
    q = _joints_near_default(cfg, np.random.default_rng(0), len(DESIGNS))
    xi = jnp.asarray(DESIGNS)
    targets = ftg.forward(legs, xi, jnp.asarray(q))
    solved = ftg.inverse(legs, xi, targets)
    np.testing.assert_allclose(np.asarray(ftg.forward(legs, xi, solved)), np.asarray(targets), atol=1e-5)
    np.testing.assert_allclose(np.asarray(solved), q, atol=1e-4)  # the default pose's branch
    for i, design in enumerate(DESIGNS):  # native MuJoCo's feet at the IK's joints, base at the origin
        model = robot_spec(morph(robot, design.astype(float)), cfg).compile()
        data, index = mujoco.MjData(model), model_index(model, robot)
        data.qpos[index.joint_qpos] = np.asarray(solved[i])
        mujoco.mj_kinematics(model, data)
        feet = data.xpos[index.foot_bodies] - data.xpos[index.base_body]
        np.testing.assert_allclose(feet, np.asarray(targets[i]), atol=1e-5)


def test_joint_targets_hold_the_default_pose_in_stance_and_lift_the_foot_in_swing():
    cfg = get("anymal_like")
    legs = ftg.LegGeometry.of(cfg.load(), cfg.default_pose)
    fcfg = ftg.FTGConfig(swing_height=0.08)
    low, high = jnp.full(12, -np.pi), jnp.full(12, np.pi)
    xi = jnp.asarray(DESIGNS[1:2])
    phase = jnp.array([[0.5 * np.pi, 1.5 * np.pi, 0.2, 1.25 * np.pi]])  # stance, apex, stance, half-way up
    q = ftg.joint_targets(fcfg, legs, low, high, phase, xi, jnp.zeros((1, 16)))
    default = np.tile(cfg.default_pose, 4).reshape(4, 3)
    np.testing.assert_allclose(np.asarray(q).reshape(4, 3)[[0, 2]], default[[0, 2]], atol=1e-5)
    stance = ftg.forward(legs, xi, jnp.asarray(default.reshape(1, 12), jnp.float32))
    lift = np.asarray(ftg.forward(legs, xi, q) - stance)[0]
    np.testing.assert_allclose(lift, [[0, 0, 0], [0, 0, 0.08], [0, 0, 0], [0, 0, 0.04]], atol=1e-5)
    residual = jnp.zeros((1, 4, 4)).at[0, 2, 1:].set(jnp.array([0.4, -0.2, 1.0])).reshape(1, 16)
    moved = ftg.forward(legs, xi, ftg.joint_targets(fcfg, legs, low, high, phase, xi, residual)) - stance
    np.testing.assert_allclose(np.asarray(moved)[0, 2], fcfg.residual_scale * np.array([0.4, -0.2, 1.0]), atol=1e-5)
    clipped = np.asarray(ftg.joint_targets(fcfg, legs, low, jnp.full(12, 0.25), phase, xi, jnp.zeros((1, 16))))
    assert clipped.max() == 0.25 and np.all(clipped[0, 1::3] == 0.25)  # thighs (~0.6 rad) held at the limit


def _transition(n, **values):
    """A Transition of n worlds: zeros except `values`."""
    fields = {f.name: jnp.zeros((n, 3)) for f in dataclasses.fields(Transition)}
    return Transition(**{**fields, **{k: jnp.asarray(v, jnp.float32) for k, v in values.items()}})


def test_seed002_reward_on_a_hand_made_transition():
    t = _transition(2, command=[[1.0, 0.0, 0.5], [0.0, 0.0, 0.0]], lin_vel=[[0.5, 0.2, 0.1], [0.0, 0.0, 0.0]],
                    ang_vel=[[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]], terminated=[1.0, 0.0])
    reward, terms = compute(t, SEED002_REWARDS, 0.02)
    assert set(terms) == {"seed002_lin_vel", "seed002_yaw_rate", "seed002_lin_vel_z", "seed002_ang_vel_xy"}
    # |(1, 0) - (0.5, 0.2)|^2 = 0.29, (0.5 - 0.3)^2 = 0.04, 0.1^2 = 0.01, 0.1^2 + 0.2^2 = 0.05
    r = 0.5 * np.exp(-1.5 * 0.29) + 0.2 * np.exp(-2.0 * 0.04) + 0.1 * np.exp(-1.5 * 0.01) + 0.1 * np.exp(-1.5 * 0.05)
    np.testing.assert_allclose(np.asarray(reward), [0.02 * r, 0.02 * 0.9], rtol=1e-6)  # a fall costs nothing extra
    np.testing.assert_allclose(float(terms["seed002_yaw_rate"][0]), 0.02 * 0.2 * np.exp(-0.08), rtol=1e-6)


def test_tilt_roll_pays_a_roll_inside_the_slit_and_charges_it_outside():
    """Robot Parkour Learning's tilt_cond on hand-made gravity vectors: rolled 30 deg (gravity
    (0, -0.5, -0.866) in the base frame) inside the slit earns 30 deg in rad, outside costs it,
    upright is 0 either way, and a roll past 90 deg counts as 90."""
    from physics.rewards import RewardScales

    g = [[0.0, -0.5, -np.sqrt(0.75)], [0.0, 0.5, -np.sqrt(0.75)], [0.0, 0.0, -1.0], [0.0, -1.0, 0.2]]
    t = _transition(4, gravity=g, in_slit=[1.0, 0.0, 1.0, 1.0])
    reward, terms = compute(t, RewardScales(**{**{k: 0.0 for k in TERMS}, "tilt_roll": 8e-3}, only_positive=False), 0.02)
    np.testing.assert_allclose(np.asarray(terms["tilt_roll"]) / (8e-3 * 0.02), [np.pi / 6, -np.pi / 6, 0.0, np.pi / 2],
                               atol=1e-6)


def test_centre_line_terms_charge_the_offset_and_the_yaw():
    """Robot Parkour Learning's tilt soft stage: |y - y_track| and |yaw|, by hand."""
    from physics.rewards import RewardScales

    t = _transition(3, lateral_offset=[0.2, -0.05, 0.0], yaw=[0.0, -0.4, 3.0])
    scales = RewardScales(**{**{k: 0.0 for k in TERMS}, "lin_pos_y": -0.5, "yaw_abs": -0.5}, only_positive=False)
    reward, terms = compute(t, scales, 0.02)
    np.testing.assert_allclose(np.asarray(terms["lin_pos_y"]), -0.5 * 0.02 * np.array([0.2, 0.05, 0.0]), atol=1e-8)
    np.testing.assert_allclose(np.asarray(terms["yaw_abs"]), -0.5 * 0.02 * np.array([0.0, 0.4, 3.0]), atol=1e-7)
    np.testing.assert_allclose(np.asarray(reward), -0.01 * np.array([0.2, 0.45, 3.0]), atol=1e-7)


def test_recipe_options_and_their_errors(tmp_path):
    from cli.main import UserError, pretrain
    from learning.recipes import Recipe, env_config, train_config

    r = Recipe(task="walk", layout="flat", reward="seed002", action_space="ftg")
    env = env_config(r)
    assert env.rewards == SEED002_REWARDS and env.action_space == "ftg" and env.action_dim == 16
    net = train_config(r).network
    assert net.action_dim == 16 and "ftg" in net.actor_obs and "ftg" in net.critic_obs
    old = Recipe.from_record({"task": "walk", "layout": "flat"})  # recorded before the fields existed
    assert (old.reward, old.action_space) == ("task", "joint")
    assert train_config(old).network.action_dim == 12 and env_config(old).rewards == env_config(Recipe(layout="flat")).rewards
    for field, bad in (("reward", "seed003"), ("action_space", "torque")):
        with pytest.raises(ValueError, match="unknown"):
            dataclasses.replace(r, **{field: bad}).validate()
        with pytest.raises(UserError, match=f"unknown {field.replace('_', ' ')} '{bad}'"):
            pretrain(out=tmp_path / field, **{field: bad})


def test_ablate_maml_presets_train_seed002s_setting():
    from eval.ablate.common import PRESETS
    from eval.ablate.maml import recipes

    for preset in PRESETS.values():
        assert {(r.reward, r.action_space) for r in recipes(preset).values()} == {("seed002", "ftg")}


N = 6  # tests/test_env.py's model (lite3, flat, 6 worlds in 2 shards): compiled once


@pytest.fixture(scope="module")
def ftg_env():
    from physics.env import BatchedEnv
    from physics.env_config import DomainRandomization, EnvConfig
    from physics.scene import SceneConfig

    cfg = EnvConfig(nworld=N, nshards=2, scene=SceneConfig(layout="flat"), dr=DomainRandomization(mode="spatial"),
                    action_space="ftg", rewards=SEED002_REWARDS)
    with BatchedEnv(cfg) as env:
        yield env


def test_env_steps_ftg_actions_and_observes_the_phases(ftg_env):
    env = ftg_env
    state = env.reset(jax.random.PRNGKey(0))
    obs = env.observe(state)
    assert {k: v.shape for k, v in obs.items()} == {k: (N, d) for k, d in env.obs_dims.items()}
    start = np.array(env.cfg.ftg.initial_phase)
    np.testing.assert_allclose(np.asarray(obs["ftg"])[:, :8], np.tile(np.r_[np.sin(start), np.cos(start)], (N, 1)), atol=1e-6)
    assert env.action_dim == 16 and obs["proprio"].shape == (N, 3 + 3 + 12 + 12 + 16 + 3)
    state = env.step(state, np.zeros((N, 16)))
    phase = (start + 2 * np.pi * env.cfg.ftg.base_freq * env.dt) % (2 * np.pi)
    np.testing.assert_allclose(np.asarray(state.ftg.phase), np.tile(phase, (N, 1)), atol=1e-5)
    np.testing.assert_allclose(np.asarray(env.observe(state)["ftg"])[:, :4], np.sin(np.tile(phase, (N, 1))), atol=1e-5)
    # the PD targets put each world's feet at its own design's stance, lifted by the swing height
    legs = ftg.LegGeometry.of(env.sim.nominal, get("lite3").default_pose)
    xi = jnp.asarray(state.xi)
    stance = ftg.forward(legs, xi, jnp.broadcast_to(legs.default.reshape(12), (N, 12)))
    lift = ftg.forward(legs, xi, jnp.asarray(env.sim.buf["ctrl"], jnp.float32)) - stance
    np.testing.assert_allclose(np.asarray(lift)[..., 2], np.asarray(ftg.swing_height(jnp.tile(phase, (N, 1)), 0.1)), atol=1e-5)
    assert set(state.terms) == set(SEED002_REWARDS.active()) and not np.asarray(state.done).any()
    rng = np.random.default_rng(0)
    for _ in range(3):
        state = env.step(state, rng.normal(0, 0.5, (N, 16)))
    assert np.all(np.isfinite(np.asarray(state.reward))) and np.asarray(state.reward).min() > 0


def test_env_resets_the_phases_of_a_fallen_world(ftg_env):
    env = ftg_env
    state = env.reset(jax.random.PRNGKey(1))
    state = env.step(state, np.zeros((N, 16)))
    qpos = env.sim.buf["qpos"].copy()
    qpos[0, 2] += 0.3
    qpos[0, 3:7] = [0.0, 1.0, 0.0, 0.0]  # upside down
    env.sim.buf["reset_qpos"][0], env.sim.buf["reset_qvel"][0] = qpos[0], 0
    env.sim.reset([0])
    before = np.asarray(state.ftg.phase)
    state = env.step(state, np.zeros((N, 16)))
    assert np.asarray(state.done)[0] and not np.asarray(state.done)[1:].any()
    np.testing.assert_allclose(np.asarray(state.ftg.phase)[0], env.cfg.ftg.initial_phase, atol=1e-6)
    advanced = (before[1:] + 2 * np.pi * env.cfg.ftg.base_freq * env.dt) % (2 * np.pi)
    np.testing.assert_allclose(np.asarray(state.ftg.phase)[1:], advanced, atol=1e-5)


def test_action_size_and_xi_columns_come_from_their_definitions():
    from physics.env_config import ACTION_DIMS
    from physics.robot import LEGS, leg_scale_columns

    assert ACTION_DIMS["ftg"] == ftg.ACTION_DIM == 4 * (1 + 3)
    assert [(int(t), int(s)) for t, s in zip(ftg.THIGH_XI, ftg.SHANK_XI)] == [leg_scale_columns(leg) for leg in LEGS]


def _rotated_foot_robot(tmp_path):
    """lite3 with FL's foot frame pitched 0.3 rad: a robot the FTG's IK cannot drive."""
    import shutil

    shutil.copy("assets/robots/lite3/robot.toml", tmp_path / "robot.toml")
    urdf = Path("assets/robots/lite3/lite3.urdf").read_text()
    fixed = urdf.index('<joint name="FL_Foot_fixed"')
    origin = urdf.index('rpy="0 0 0"', fixed)
    (tmp_path / "lite3.urdf").write_text(urdf[:origin] + 'rpy="0 0.3 0"' + urdf[origin + len('rpy="0 0 0"'):])
    return tmp_path / "robot.toml"


def test_a_robot_the_ik_cannot_drive_is_refused_before_the_simulator_starts(tmp_path, monkeypatch, capsys):
    import physics.env
    from cli.main import main
    from physics.env import BatchedEnv
    from physics.env_config import EnvConfig
    from physics.robot import RobotDescriptionError
    from physics.scene import SceneConfig

    toml = _rotated_foot_robot(tmp_path)
    with pytest.raises(RobotDescriptionError, match="FL_Foot_fixed is rotated"):
        ftg.LegGeometry.of(get(str(toml)).load(), get("lite3").default_pose)

    def no_sim(*args, **kwargs):
        raise AssertionError("the simulator's workers were started")

    monkeypatch.setattr(physics.env, "BatchedSim", no_sim)
    with pytest.raises(RobotDescriptionError, match="unrotated foot frame"):
        BatchedEnv(EnvConfig(robot=str(toml), nworld=2, scene=SceneConfig(layout="flat"), action_space="ftg"))
    out = tmp_path / "run"
    args = ["pretrain", "--robot", str(toml), "--layout", "flat", "--nworld", "4", "--out", str(out)]
    assert main([*args, "--action-space", "ftg"]) == 2
    assert "FL_Foot_fixed is rotated (use --action-space joint" in capsys.readouterr().err
    assert not out.exists()


def test_seed002_reward_is_for_walking_without_soft_dynamics(tmp_path, monkeypatch, capsys):
    from types import SimpleNamespace

    import learning.checkpoint
    from cli.main import main
    from learning.recipes import Recipe, finetune_recipe

    for r, what in ((Recipe(task="long_jump", reward="seed002"), "not for task 'long_jump'"),
                    (Recipe(task="climb", soft=True, reward="seed002"), "not for task 'climb' with soft dynamics")):
        with pytest.raises(ValueError, match=f"reward 'seed002' is a walking reward .*{what}"):
            r.validate()
    Recipe(task="walk", reward="seed002").validate()
    with pytest.raises(ValueError, match="walking reward"):  # a seed002 walking policy fine-tuned for a jump
        finetune_recipe(Recipe(reward="seed002"), (1.0, 1.0, 1.0, 1.0), 8, 1, task="long_jump")
    assert main(["pretrain", "--task", "climb", "--soft", "--reward", "seed002", "--out", str(tmp_path / "a")]) == 2
    assert "error: reward 'seed002' is a walking reward" in capsys.readouterr().err
    walker = SimpleNamespace(meta={"recipe": {"task": "walk", "layout": "flat", "reward": "seed002"}})
    monkeypatch.setattr(learning.checkpoint, "load_policy", lambda path: walker)
    assert main(["finetune", "--checkpoint", "x", "--xi", "1,1,1,1", "--task", "long_jump",
                 "--out", str(tmp_path / "b")]) == 2
    assert "walking reward" in capsys.readouterr().err and not (tmp_path / "b").exists()


def test_export_policy_refuses_an_ftg_policy(tmp_path, monkeypatch, capsys):
    from types import SimpleNamespace

    import learning.checkpoint
    from cli.main import main

    policy = SimpleNamespace(meta={"recipe": {"task": "walk", "layout": "flat", "reward": "seed002",
                                              "action_space": "ftg"}})
    monkeypatch.setattr(learning.checkpoint, "load_policy", lambda path: policy)
    onnx = tmp_path / "policy.onnx"
    assert main(["export-policy", "--checkpoint", "x", "--onnx", str(onnx)]) == 2
    err = capsys.readouterr().err
    assert "action space 'ftg'" in err and "not part of the ONNX graph" in err
    assert not onnx.exists() and not onnx.with_suffix(".json").exists()


def test_latency_queues_the_ik_targets(ftg_env):
    """One policy step of actuation latency: the PD takes the previous step's FTG + IK targets."""
    from physics.env import BatchedEnv

    cfg = dataclasses.replace(ftg_env.cfg, action_latency_s=ftg_env.dt)
    legs = ftg.LegGeometry.of(get("lite3").load(), get("lite3").default_pose)
    rng = np.random.default_rng(1)
    with BatchedEnv(cfg) as env:
        limits = (jnp.asarray(env.joint_low), jnp.asarray(env.joint_high))
        state = env.reset(jax.random.PRNGKey(2))
        issued = []
        for _ in range(2):
            action = rng.uniform(-0.3, 0.3, (N, 16)).astype(np.float32)
            state = env.step(state, action)
            assert not np.asarray(state.done).any()
            issued.append(np.asarray(ftg.joint_targets(cfg.ftg, legs, *limits, state.ftg.phase, state.xi, action)))
            np.testing.assert_allclose(env._in_flight[:, -1], issued[-1], atol=1e-6)  # the newest in flight
        np.testing.assert_allclose(env.sim.buf["ctrl"], issued[0], atol=1e-6)  # issued one step ago


def test_a_collector_saved_before_the_ftg_phases_resumes(ftg_env, tmp_path):
    """learning.train.resume_collector: a checkpoint's env state without the `ftg` entry (written
    before the field) continues its episodes, with fresh phases."""
    from flax import serialization

    from learning.networks import NetworkConfig
    from learning.train import collector_bytes, resume_collector, start_collector

    env = ftg_env
    net = NetworkConfig(action_dim=16, actor_obs=("proprio", "ftg"), critic_obs=("proprio", "ftg"))
    collector = start_collector(env, N, net, jax.random.PRNGKey(3))
    state = env.step(collector.env_state, np.zeros((N, 16)))
    saved = serialization.msgpack_restore(collector_bytes(env, collector.replace(env_state=state)))
    del saved["env"]["state"]["ftg"]
    (tmp_path / "collector.msgpack").write_bytes(serialization.msgpack_serialize(saved))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not "of another env"
        resumed = resume_collector(env, N, net, tmp_path, jax.random.PRNGKey(4), 1, None)
    np.testing.assert_array_equal(np.asarray(resumed.env_state.frame.qpos), np.asarray(state.frame.qpos))
    np.testing.assert_allclose(env.sim.buf["qpos"], np.asarray(state.frame.qpos), atol=1e-6)  # the saved episodes
    np.testing.assert_allclose(np.asarray(resumed.env_state.ftg.phase), np.tile(env.cfg.ftg.initial_phase, (N, 1)),
                               atol=1e-6)
