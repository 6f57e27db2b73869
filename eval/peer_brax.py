"""The peer a user would pick instead: brax PPO on MJX, timed on our exported model.

Runs in its own venv (brax pins its own JAX; eval.peer creates it), so it imports nothing of
this package: `python peer_brax.py CONFIG.json OUT.json`. The env is written to brax's recipe
for a joystick quadruped (brax.envs.PipelineEnv on the MJX backend, like brax's and
Playground's Go1/Barkour examples): PD position targets default_pose + action_scale * action
through the model's own actuators, 4 physics steps per policy step, velocity-tracking reward
with the usual penalties, a fall ends the episode. brax's ppo.train runs with the batch, unroll,
epochs, minibatches and network widths of ours; its own `training/sps` (policy steps per second
of a training epoch: rollout + update, compile excluded from all but the first) is the figure.

CONFIG keys: model (MJCF path), qpos0 (spawn qpos), default_pose (12), action_scale, nworld,
unroll, minibatches, epochs, policy_hidden, value_hidden, steps_per_epoch (training steps per
timed epoch), epochs_timed, physics_steps (timed MJX steps of the raw physics), seed.
"""

from __future__ import annotations

import json
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
from brax import math
from brax.envs.base import PipelineEnv, State
from brax.io import mjcf
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo
from flax import linen
from mujoco import mjx


class Joystick(PipelineEnv):
    """Velocity tracking on flat ground; obs (48,): base linear and angular velocity and gravity
    in the base frame, command (vx, vy, yaw rate), joint angles minus the default pose, joint
    velocities, last action."""

    def __init__(self, model: mujoco.MjModel, qpos0, default_pose, action_scale: float):
        super().__init__(mjcf.load_model(model), backend="mjx", n_frames=4)
        self.qpos0 = jnp.asarray(qpos0)
        self.default = jnp.asarray(default_pose)
        self.scale = action_scale

    def reset(self, rng) -> State:
        key, k1, k2, k3 = jax.random.split(rng, 4)
        command = jnp.stack([jax.random.uniform(k1, minval=0.0, maxval=1.0),
                             jax.random.uniform(k2, minval=-0.3, maxval=0.3),
                             jax.random.uniform(k3, minval=-0.5, maxval=0.5)])
        ps = self.pipeline_init(self.qpos0, jnp.zeros(self.sys.nv))
        info = {"command": command, "last_action": jnp.zeros(12), "rng": key}
        zero = jnp.zeros(())
        return State(ps, self._obs(ps, info), zero, zero, {}, info)

    def step(self, state: State, action) -> State:
        ps = self.pipeline_step(state.pipeline_state, self.default + self.scale * action)
        info = {**state.info, "last_action": action}
        obs = self._obs(ps, info)
        quat = ps.qpos[3:7]
        lin = math.rotate(ps.qvel[0:3], math.quat_inv(quat))
        ang = ps.qvel[3:6]
        up = math.rotate(jnp.array([0.0, 0.0, -1.0]), math.quat_inv(quat))
        cmd = info["command"]
        reward = (1.5 * jnp.exp(-jnp.sum((cmd[:2] - lin[:2]) ** 2) / 0.25)
                  + 0.5 * jnp.exp(-((cmd[2] - ang[2]) ** 2) / 0.25)
                  - 2.0 * lin[2] ** 2 - 0.05 * jnp.sum(ang[:2] ** 2) - 1.0 * jnp.sum(up[:2] ** 2)
                  - 1e-5 * jnp.sum(ps.qfrc_actuator[6:] ** 2)
                  - 0.01 * jnp.sum((action - state.info["last_action"]) ** 2) + 1.0) * self.dt
        done = ((up[2] > -0.5) | (ps.qpos[2] < 0.08)).astype(jnp.float32)
        return state.replace(pipeline_state=ps, obs=obs, reward=reward, done=done, info=info)

    def _obs(self, ps, info):
        inv = math.quat_inv(ps.qpos[3:7])
        return jnp.concatenate([math.rotate(ps.qvel[0:3], inv), ps.qvel[3:6],
                                math.rotate(jnp.array([0.0, 0.0, -1.0]), inv), info["command"],
                                ps.qpos[7:] - self.default, ps.qvel[6:], info["last_action"]])


def physics_rate(model: mujoco.MjModel, qpos0, nworld: int, steps: int) -> float:
    """Raw MJX physics steps/s (all worlds) of mjx.step vmapped over nworld worlds."""
    mx = mjx.put_model(model)
    d = mjx.make_data(mx).replace(qpos=jnp.asarray(qpos0))
    batch = jax.vmap(lambda _: d)(jnp.arange(nworld))
    step = jax.jit(jax.vmap(lambda dd: mjx.step(mx, dd)))
    for _ in range(2):  # compile, then once more: the first output's pytree is not the input's
        batch = jax.block_until_ready(step(batch))
    t0 = time.perf_counter()
    for _ in range(steps):
        batch = step(batch)
    jax.block_until_ready(batch)
    return nworld * steps / (time.perf_counter() - t0)


def main(config_path: str, out_path: str) -> None:
    c = json.loads(open(config_path).read())
    model = mujoco.MjModel.from_xml_path(c["model"])
    env = Joystick(model, c["qpos0"], c["default_pose"], c["action_scale"])
    per_training_step = c["nworld"] * c["unroll"]  # batch_size * num_minibatches = nworld
    epochs = c["epochs_timed"] + 1  # brax's first epoch includes the compile
    sps = []
    network = lambda obs, act, **kw: ppo_networks.make_ppo_networks(  # noqa: E731
        obs, act, policy_hidden_layer_sizes=tuple(c["policy_hidden"]),
        value_hidden_layer_sizes=tuple(c["value_hidden"]), activation=linen.elu, **kw)
    t0 = time.perf_counter()
    ppo.train(
        env, num_timesteps=epochs * c["steps_per_epoch"] * per_training_step, num_evals=epochs + 1,
        run_evals=False, num_envs=c["nworld"], episode_length=1000, unroll_length=c["unroll"],
        batch_size=c["nworld"] // c["minibatches"], num_minibatches=c["minibatches"],
        num_updates_per_batch=c["epochs"], learning_rate=1e-3, entropy_cost=0.01, discounting=0.99,
        normalize_observations=True, max_grad_norm=1.0, clipping_epsilon=0.2, network_factory=network,
        seed=c["seed"], progress_fn=lambda step, metrics: sps.append(float(metrics["training/sps"])),
    )
    wall = time.perf_counter() - t0
    result = {
        "peer_train_steps_per_s": round(sum(sps[1:]) / len(sps[1:]), 1),
        "peer_first_epoch_steps_per_s": round(sps[0], 1),
        "peer_physics_steps_per_s": round(physics_rate(model, c["qpos0"], c["nworld"], c["physics_steps"]), 1),
        "peer_wall_s": round(wall, 1),
        "peer_obs_dim": int(env.observation_size),
        "peer_versions": {"brax": __import__("brax").__version__, "jax": jax.__version__,
                          "mujoco": mujoco.__version__, "mujoco_mjx": _version("mujoco-mjx")},
    }
    open(out_path, "w").write(json.dumps(result, indent=2) + "\n")


def _version(dist: str) -> str:
    from importlib.metadata import version

    return version(dist)


if __name__ == "__main__":
    main(*sys.argv[1:3])
