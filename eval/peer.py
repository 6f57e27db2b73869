"""`cli bench peer`: our end-to-end PPO throughput next to brax PPO on MJX, in one run.

brax pins its own JAX, so the peer runs in a venv of its own (created on first use, reused
after) from eval/peer_brax.py, on the MJCF our exporter writes for the default design. Both
sides get the same batch (worlds x unroll), PPO epochs and minibatches and network widths, on
the same machine, one after the other with nothing else running.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from eval.bench import TrainBenchConfig, bench_train
from physics.robots import get
from physics.scene import SceneConfig
from physics.world import WorldSpec, spawn_qpos, world_spec

# brax 0.14.2 (the newest) pulls mujoco-mjx, flax and optax; it calls jax.device_put_replicated,
# which JAX 0.10 removed, so JAX is pinned to the last release that has it
PEER_REQUIREMENTS = ("brax==0.14.2", "jax==0.9.2", "jaxlib==0.9.2")
PEER_SCRIPT = Path(__file__).with_name("peer_brax.py")


@dataclasses.dataclass(frozen=True)
class PeerBenchConfig:
    nworld: int = 4096  # unroll, PPO epochs / minibatches and widths: ours (learning.recipes)
    steps_per_epoch: int = 2  # PPO iterations per timed brax epoch
    epochs_timed: int = 2  # after brax's first epoch, which includes the compile
    physics_steps: int = 20  # timed raw MJX steps
    venv: str = str(Path.home() / ".cache" / "legcodesign" / "peer-brax")
    ours: bool = True  # also run `cli bench train` in the same run and report the ratio
    seed: int = 0


def peer_python(venv: str | Path) -> Path:
    """The peer venv's python, creating the venv and installing brax first where it is missing."""
    venv = Path(venv)
    python = venv / "bin" / "python"
    marker = venv / "requirements.txt"
    if python.exists() and marker.exists() and marker.read_text().split() == list(PEER_REQUIREMENTS):
        return python
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "-q", *PEER_REQUIREMENTS], check=True)
    marker.write_text("\n".join(PEER_REQUIREMENTS) + "\n")
    return python


def bench_peer(cfg: PeerBenchConfig) -> dict:
    """brax PPO on MJX (policy steps/s of its timed epochs, and raw MJX physics steps/s), then
    ours (`bench_train` at the same batch) and their ratio. Alike: worlds, unroll, 4 physics steps
    per policy step, PPO epochs and minibatches, network widths, model and solver. Not alike, and
    each in the peer's favour: its observation is 48 numbers (ours: proprioception, a 132-point
    height scan that our env computes, privileged groups for the critic), its reward is shorter,
    and it has no curriculum, domain randomisation or respawn of designs."""
    python = peer_python(cfg.venv)
    robot = get("lite3")
    world = WorldSpec(robot=robot, scene=SceneConfig(layout="flat"))
    nominal = robot.load()
    with tempfile.TemporaryDirectory() as tmp:
        spec = world_spec(world, nominal, np.ones(4))
        model = spec.compile()
        xml = Path(tmp) / "lite3.xml"
        xml.write_text(spec.to_xml())
        from learning.recipes import Recipe, train_config

        train = train_config(Recipe())
        net, ppo = train.network, train.ppo
        config = {
            "model": str(xml), "qpos0": spawn_qpos(model, world, None).tolist(),
            "default_pose": list(robot.default_pose) * 4, "action_scale": robot.action_scale,
            "nworld": cfg.nworld, "unroll": ppo.unroll, "minibatches": ppo.minibatches, "epochs": ppo.epochs,
            "policy_hidden": list(net.actor_hidden), "value_hidden": list(net.critic_hidden),
            "steps_per_epoch": cfg.steps_per_epoch, "epochs_timed": cfg.epochs_timed,
            "physics_steps": cfg.physics_steps, "seed": cfg.seed,
        }
        (Path(tmp) / "config.json").write_text(json.dumps(config))
        out = Path(tmp) / "peer.json"
        # jit(vmap(mjx.step)) over >= 256 worlds deadlocked XLA's CPU runtime without this flag
        env = {**os.environ, "XLA_FLAGS": "--xla_cpu_enable_concurrency_optimized_scheduler=false"}
        subprocess.run([str(python), str(PEER_SCRIPT), str(Path(tmp) / "config.json"), str(out)], check=True, env=env)
        peer = json.loads(out.read_text())
    result = {**peer, "nworld": cfg.nworld, "unroll": ppo.unroll, "ppo": f"{ppo.epochs} epochs x {ppo.minibatches} minibatches",
              "network": f"actor {tuple(net.actor_hidden)}, critic {tuple(net.critic_hidden)}"}
    if cfg.ours:
        ours = bench_train(TrainBenchConfig(nworld=cfg.nworld))
        result |= {"train_steps_per_s": ours["train_steps_per_s"], "env_only_steps_per_s": ours["env_only_steps_per_s"],
                   "policy": ours["policy"],
                   "ratio_to_peer": round(ours["train_steps_per_s"] / peer["peer_train_steps_per_s"], 3)}
    return result
