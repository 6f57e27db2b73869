"""DAgger: a student policy learns a teacher's actions on the states it visits (seed 001's
distillation of the skill teachers; Extreme Parkour's, with the student always driving).

Every iteration rolls every world `unroll` steps. With skill teachers, a world's teacher is the
one whose task has the obstacle kind the world is engaging (its recipe's task in
physics.env_config.TASK_OBSTACLES; on the parkour track a world has one obstacle). A world is
driven by the teacher with
probability teacher_prob * teacher_decay^iteration, drawn when its episode starts (Robot Parkour
Learning: 1 and 1 - 1/2000; Extreme Parkour: 0, the student always drives), otherwise by the
student (a draw of its policy or its mean: student_action); either way the teacher's action on
that state is the label. The metrics keep the student's own episodes apart (episode_metrics).
The student is an ActorCritic of its own (MLP or GRU, its own observation groups and
normalisers): its actor
minimises the squared error to the labels over whole sequences (truncated BPTT from the
rollout's entering hidden state, as PPO's update), its critic regresses the rollout's GAE
returns, and its exploration noise is the teacher's (or, started from a student, that
student's), so the result starts PPO as it is
(`cli pretrain --init`). The run folder and its resume are learning.train's (config.json,
metrics.jsonl, checkpoint/ with the collector), plus the teacher's hidden state, which worlds
it drives and (aux_coef > 0) the auxiliary head's weights and Adam state (distill.msgpack).

A depth student can be made in two phases (Extreme Parkour's: a policy that reads the height
scan, then a depth encoder learnt in the scan's place). Phase 1 distils the teacher into the
depth student's network with the scan for eyes (scan_eyes), cheap: no CNN (and no camera, but
for the camera's view of the scan: DistillConfig.scan_view). Phase 2
starts the depth student from it (start_from_scan_student): its image latent is as wide as the
scan and stands for it, so every weight but the encoder's is the scan student's, and the
encoder regresses the normalised scan of the frames it sees (latent_coef) beside the DAgger loss.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization

from learning import camera_scan, checkpoint, networks, ppo
from learning.networks import ActorCritic, NetworkConfig
from learning.run_folder import git_state
from learning.train import (BatchedEnvLike, Collector, collector_bytes, plot_curve, record_resume, resume_collector, start_collector,
                            to_jsonable, truncate_metrics)
from physics.depth import DepthConfig
from physics.env_config import TASK_OBSTACLES
from physics.terrain import Obstacle


STUDENT_ACTIONS = ("sample", "mean")  # DistillConfig.student_action
SCAN_VIEWS = ("full", "camera")  # DistillConfig.scan_view
CRITIC_SCANS = ("view", "env")  # DistillConfig.critic_scan


@dataclasses.dataclass(frozen=True)
class DistillConfig:
    iterations: int = 100
    checkpoint_every: int = 10
    seed: int = 0
    unroll: int = 24  # steps per world per iteration
    epochs: int = 5
    minibatches: int = 4
    learning_rate: float = 1e-3
    max_grad_norm: float = 1.0
    teacher_prob: float = 1.0  # the teacher drives a world's episode with this probability at iteration 0 ...
    teacher_decay: float = 1.0 - 1.0 / 2000.0  # ... times this per iteration
    gamma: float = 0.98  # the critic's returns
    lam: float = 0.95
    value_coef: float = 1.0
    network: NetworkConfig = NetworkConfig()  # the student's
    # how the student drives its worlds: "sample", a draw of its Gaussian policy (its log_std is
    # the teacher's), as Robot Parkour Learning's TPPO (PPO's act; the labels are the teacher's
    # means); "mean", its mean (runs before session 22). A student that never drove under noise
    # is no start for PPO: the climb GRU distilled by its mean passed 2-6 % of its training
    # episodes once PPO sampled at the teacher's std 0.39, 40-50 % at std 0.2 (runs/climb-gru-ppo,
    # climb-gru-ppo2, session 22)
    student_action: str = "sample"
    # an auxiliary loss (0: off): a head on the student's actor GRU features regresses these
    # critic groups (normalised), i.e. what the teacher knew and the depth camera must give: the
    # ground ahead and under the robot, and its velocity. Extreme Parkour defines the same idea
    # for its depth encoder, a regression of the teacher's scan latent (update_depth_encoder),
    # which its released learn_vision leaves off
    aux_coef: float = 0.0
    aux_groups: tuple[str, ...] = ("height_scan", "explicit_privileged")  # vector groups only
    aux_hidden: tuple[int, ...] = (128,)  # the head's hidden widths (ELU, the student's activation)
    # phase 2 of a two-phase depth student (0: off): the image latent of each distinct frame
    # regresses the critic's normalised height scan at the step the frame first shows, plus
    # SCAN_LATENT_OFFSET (start_from_scan_student); the latent must be as wide as the scan
    latent_coef: float = 0.0
    # the run's first iterations whose updates move only the image encoder: a phase-2 student's
    # other weights are the scan student's, and the action error of a latent that does not read
    # the scan yet would pull them away from what they learnt
    encoder_warmup: int = 0
    # the height scan the student's actor (and, critic_scan "view", its critic) reads: "full",
    # the env's; "camera", as the depth camera would show it (camera_view): the scan of the time
    # the depth frame it sees was taken (10 Hz, 0.20-0.26 s latency), the rows nearer than
    # camera_scan_x m zeroed, out of its view (at the default design's standing pose the floor
    # shows from 0.55 m ahead of the camera, 0.74 m ahead of the base, to 1.66 m, where the 1.5 m
    # clip cuts it). A scan student that reads it has to remember the gap it saw, as a depth
    # student has, and the latent of a depth student started from it regresses a scan each frame
    # shows. The teachers read the env's.
    scan_view: str = "full"
    camera_scan_x: float = 0.75
    # a curriculum on the camera view's latency: over the run's first latency_ramp iterations it
    # grows from 0 (the newest frame's scan) to each world's camera latency (0: from the start)
    latency_ramp: int = 0
    # with scan_view "camera", the scan the student's critic reads: "view", the actor's (a depth
    # student's latent_coef then regresses the scan its frame shows); "env", the env's scan now,
    # as a privileged critic's (asymmetric actor-critic), so that aux_coef's head regresses the
    # ground under and ahead of the robot now from what the actor remembers of its view
    critic_scan: str = "view"
    # DAgger's aggregated dataset, bounded: each update draws its minibatches (of the same size and
    # count as without) from this iteration's rollout and the buffer - 1 before it, their labels
    # and returns as collected. A rare state (the few steps of a take-off at a gap in an 8 s
    # episode) then meets the updates buffer times as often; 1: this rollout only (before session 39)
    buffer: int = 1

    def __post_init__(self):
        object.__setattr__(self, "aux_groups", tuple(self.aux_groups))  # a resumed config reads lists
        object.__setattr__(self, "aux_hidden", tuple(self.aux_hidden))
        if self.aux_coef < 0 or self.latent_coef < 0:
            raise ValueError(f"aux_coef and latent_coef must be >= 0, got {self.aux_coef} and {self.latent_coef}")
        if self.latent_coef and not (networks.image_groups(self.network.actor_obs)
                                     and "height_scan" in networks.vector_groups(self.network.critic_obs)):
            raise ValueError("the latent loss needs a student whose actor sees an image and whose critic reads the height scan")
        if self.aux_coef and not self.network.gru_size:
            raise ValueError("the auxiliary loss reads the student's GRU features: it needs a GRU student")
        if self.aux_coef and not set(self.aux_groups) <= set(networks.vector_groups(self.network.critic_obs)):
            raise ValueError(f"aux_groups {self.aux_groups} must be vector critic groups of the student "
                             f"({networks.vector_groups(self.network.critic_obs)})")
        if self.encoder_warmup and not networks.image_groups(self.network.actor_obs):
            raise ValueError("encoder_warmup trains the image encoder alone: the student's actor sees no image")
        if self.latency_ramp < 0 or (self.latency_ramp and self.scan_view != "camera"):
            raise ValueError(f"latency_ramp (>= 0) ramps the camera view's latency: it needs scan_view 'camera', "
                             f"got {self.latency_ramp} with {self.scan_view!r}")
        if self.scan_view not in SCAN_VIEWS:
            raise ValueError(f"scan_view must be one of {SCAN_VIEWS}, got {self.scan_view!r}")
        if self.critic_scan not in CRITIC_SCANS or (self.critic_scan == "env" and self.scan_view != "camera"):
            raise ValueError(f"critic_scan must be one of {CRITIC_SCANS} ('env' with scan_view 'camera': the full view's "
                             f"critic reads the env's already), got {self.critic_scan!r} with {self.scan_view!r}")
        if self.critic_scan == "env" and self.latent_coef:
            raise ValueError("the latent loss regresses the scan its frame shows, the critic's: it needs critic_scan 'view'")
        if self.student_action not in STUDENT_ACTIONS:
            raise ValueError(f"student_action must be one of {STUDENT_ACTIONS}, got {self.student_action!r}")
        if self.unroll < 1:
            raise ValueError(f"unroll must be >= 1, got {self.unroll}")
        if self.buffer < 1:
            raise ValueError(f"buffer (rollouts an update draws from) must be >= 1, got {self.buffer}")
        if self.epochs < 1 or self.minibatches < 1:
            raise ValueError(f"epochs and minibatches must be >= 1, got {self.epochs} and {self.minibatches}")
        if not (0.0 <= self.teacher_prob <= 1.0 and 0.0 <= self.teacher_decay <= 1.0):
            raise ValueError(f"teacher_prob and teacher_decay must be in [0, 1], "
                             f"got {self.teacher_prob}, {self.teacher_decay}")

    def teacher_share(self, iteration) -> jnp.ndarray:
        return self.teacher_prob * self.teacher_decay ** jnp.asarray(iteration, jnp.float32)


def _optimizer(cfg: DistillConfig):
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.learning_rate))


# the latent's reading of the normalised scan (>= -NORMALIZE_CLIP): latent = scan + offset >= 0,
# what a LeakyReLU latent gives
SCAN_LATENT_OFFSET = ppo.NORMALIZE_CLIP


def _captures(names: tuple[str, ...]):
    """capture_intermediates' filter: the outputs of ActorCritic's submodules of these names
    (setup's: actor_rnn, the actor GRU's features; actor_image, the image latent)."""
    return lambda module, method: module.name in names and method == "__call__"


def scan_eyes(net: NetworkConfig) -> NetworkConfig:
    """Phase 1's student: the depth student's GRU network `net` with the height scan where its
    image's latent goes, i.e. its last vector group (networks.inputs puts the image last)."""
    if not net.gru_size or not networks.image_groups(net.actor_obs):
        raise ValueError("a two-phase student is a GRU student whose actor sees an image (--network gru --vision)")
    return dataclasses.replace(net, actor_obs=networks.vector_groups(net.actor_obs) + ("height_scan",))


def check_scan_student(net: NetworkConfig, scan: checkpoint.Policy) -> None:
    """Refuses (ValueError) a phase-2 start unless `scan` is the depth student `net` with the scan
    for eyes (any image_latent: it reads no image) and net's latent is as wide as the scan."""
    if dataclasses.replace(scan_eyes(net), image_latent=scan.network.image_latent) != scan.network:
        raise ValueError(f"the scan student's network {scan.network} is not this depth student's with the scan "
                         f"for eyes: {scan_eyes(net)}")
    if net.image_latent != scan.obs_dims.get("height_scan"):
        raise ValueError(f"the depth student's image latent ({net.image_latent}) must be as wide as the scan "
                         f"({scan.obs_dims.get('height_scan')})")


def _gru_cell(tree: dict) -> dict:
    """The GRUCell's parameters (ir, iz, in: the input's; hr, hz, hn: the carry's) inside a
    networks.Recurrent's parameter tree."""
    while "ir" not in tree:
        (tree,) = tree.values()
    return tree


def start_from_scan_student(template: ppo.TrainState, net: NetworkConfig, scan: checkpoint.Policy) -> ppo.TrainState:
    """Phase 2's start: the depth student (`net`, template its fresh state) with every weight but
    its image encoder's, its noise and its normalisers the scan-eyed student's (scan_eyes(net),
    any image_latent), so that it acts as that student does where its latent [B, S] equals the
    normalised scan + SCAN_LATENT_OFFSET: the offset is folded into the actor GRU's input biases,
    and the actor's normaliser drops the scan's columns (the image is not normalised). The latent
    loss's targets are the scan normalised by the critic's stats, which equal the actor's where
    both followed the same observations (asserted); phase 2 goes on updating them, a drift of
    the scan's statistics between the phases' data that the GRU's weights do not follow."""
    check_scan_student(net, scan)
    n = net.image_latent
    scan_cols = critic_columns(scan.network, scan.obs_dims, ("height_scan",))
    if not (np.allclose(scan.actor_stats.mean[-n:], scan.critic_stats.mean[scan_cols], atol=1e-5)
            and np.allclose(scan.actor_stats.var[-n:], scan.critic_stats.var[scan_cols], rtol=1e-4)):
        raise ValueError("the scan student's actor and critic normalise the scan differently: the latent's targets "
                         "would not be what its GRU read")
    params = jax.tree.map(jnp.asarray, scan.params)
    encoder = template.params["params"]["actor_image"]
    # a fresh encoder's latent is ~0.1 +- 0.2, a scan 5 sigma below its mean (a pit everywhere):
    # its last layer's bias at the offset makes it read about the mean scan
    last = max((k for k in encoder if k.startswith("Dense_")), key=lambda k: int(k.split("_")[1]))
    params["params"]["actor_image"] = {**encoder, last: {**encoder[last], "bias": jnp.full_like(encoder[last]["bias"],
                                                                                                 SCAN_LATENT_OFFSET)}}
    shapes = lambda p: jax.tree.map(jnp.shape, p)  # noqa: E731
    if shapes(params) != shapes(template.params):
        raise ValueError("the scan student's weights do not fit the depth student's")
    cell = _gru_cell(params["params"]["actor_rnn"])
    for gate in ("ir", "iz", "in"):  # scan = latent - offset: W [x, scan] + b = W [x, latent] + (b - offset W's latent rows)
        kernel, bias = cell[gate]["kernel"], cell[gate]["bias"]
        cell[gate] = {**cell[gate], "bias": bias - SCAN_LATENT_OFFSET * kernel[-n:].sum(axis=0)}
    a = scan.actor_stats
    return template.replace(params=params, actor_stats=ppo.RunningStats(jnp.asarray(a.mean[:-n]), jnp.asarray(a.var[:-n]),
                                                                         jnp.asarray(a.count)),
                            critic_stats=jax.tree.map(jnp.asarray, scan.critic_stats))


def aux_head(cfg: DistillConfig, out: int) -> networks.MLP:
    """The auxiliary head: GRU features [N, H] -> [N, out]."""
    return networks.MLP(cfg.aux_hidden, out, cfg.network.activation)


def aux_columns(cfg: DistillConfig, obs_dims: dict[str, int]) -> np.ndarray:
    """(D_aux,) int32: the critic input's columns of cfg.aux_groups."""
    return critic_columns(cfg.network, obs_dims, cfg.aux_groups)


def critic_columns(net: NetworkConfig, obs_dims: dict[str, int], groups: tuple[str, ...]) -> np.ndarray:
    """(D,) int32: the columns of `groups` in net's critic input (networks.inputs: the vector
    groups in critic_obs order, each its obs_dims wide, then the images)."""
    start, cols = 0, []
    for name in networks.vector_groups(net.critic_obs):
        if name in groups:
            cols.extend(range(start, start + obs_dims[name]))
        start += obs_dims[name]
    return np.asarray(cols, np.int32)


def loss(params, aux_params, model: ActorCritic, cfg: DistillConfig, batch: dict, aux_cols=None, latent_cols=None):
    """(loss, metrics) over a minibatch of whole sequences [T, b]: squared action error to the
    teacher's labels plus value_coef x the critic's squared error to the returns, plus (aux_params
    given) aux_coef x the auxiliary head's squared error to the critic's aux_cols (D_aux,) columns,
    plus (latent_cols given: the scan's columns) latent_coef x latent_loss."""
    args = (batch["actor_x"], batch["critic_x"], batch["prev_done"], batch["h0"])
    names = (("actor_rnn",) if aux_params is not None else ()) + (("actor_image",) if latent_cols is not None else ())
    if names:
        (mean, value, _), inter = model.apply(params, *args, capture_intermediates=_captures(names), mutable=["intermediates"])
        inter = inter["intermediates"]
    else:
        mean, value, _ = model.apply(params, *args)
    if aux_params is not None:
        features = inter["actor_rnn"]["__call__"][0][0]  # Recurrent's (features [T, b, H], h_T)
        target = jnp.take(batch["critic_x"], aux_cols, axis=-1)
        pred = aux_head(cfg, target.shape[-1]).apply(aux_params, features.reshape(-1, features.shape[-1]))
        aux_loss = jnp.mean((pred.reshape(target.shape) - target) ** 2)
    action_loss = jnp.mean(jnp.sum((mean - batch["label"]) ** 2, axis=-1))
    value_loss = jnp.mean((value - batch["returns"]) ** 2)
    metrics = {"distill/action_loss": action_loss, "distill/value_loss": value_loss}
    total = action_loss + cfg.value_coef * value_loss
    if aux_params is not None:
        metrics["distill/aux_loss"] = aux_loss
        total = total + cfg.aux_coef * aux_loss
    if latent_cols is not None:
        img = batch["actor_x"][..., -_image_columns(cfg.network):]
        metrics["distill/latent_loss"] = latent_loss(inter["actor_image"]["__call__"][0], img,
                                                     jnp.take(batch["critic_x"], latent_cols, axis=-1), model.sequence_frames)
        total = total + cfg.latent_coef * metrics["distill/latent_loss"]
    return total, metrics


def latent_loss(latent, img, scan, max_frames: int | None):
    """The image latent's mean squared error to scan + SCAN_LATENT_OFFSET over the distinct
    frames of a sequence batch: img [T, b, P], scan [T, b, S] (normalised), latent the image
    encoder's output in ActorCritic, [T * b, S] of every step time-major, or (max_frames set,
    networks._encode_sequence) [max_frames, S] of the frames in world-major order of first
    showing, padded. A frame's target is the scan at the step it first shows: with the env's
    scan, its latency after the frame was taken (the ground where the robot is now); with the
    camera's view (DistillConfig.scan_view), the frame's own. (A frame carried
    over from the rollout before counts again, against a later step's scan: frame_starts marks
    every sequence's first step.)"""
    new = networks.frame_starts(img)  # [T, b]
    target = scan + SCAN_LATENT_OFFSET
    if max_frames is None:
        err, weight = jnp.sum((latent - target.reshape(latent.shape)) ** 2, axis=-1), new.reshape(-1)
    else:  # the rows of networks._encode_sequence's encoder batch
        new = jnp.swapaxes(new, 0, 1).reshape(-1)
        starts = jnp.nonzero(new, size=max_frames, fill_value=0)[0]
        err = jnp.sum((latent - jnp.swapaxes(target, 0, 1).reshape(-1, target.shape[-1])[starts]) ** 2, axis=-1)
        weight = jnp.arange(max_frames) < jnp.sum(new)
    return jnp.sum(err * weight) / (jnp.maximum(jnp.sum(weight), 1) * target.shape[-1])


DATASET = ("actor_x", "critic_x", "prev_done", "label", "returns")  # a rollout's training data [T, B, ...], and h0


def dataset(cfg: DistillConfig, rollout: dict, last_value) -> dict:
    """What an update learns from in a rollout (collect's): DATASET's arrays [T, B, ...], the
    critic's GAE returns among them (the values as collected), and h0, the GRU state entering it."""
    _, returns = ppo.gae(rollout["reward"], rollout["value"], rollout["done"], rollout["truncated"], last_value,
                         cfg.gamma, cfg.lam)
    return {k: rollout[k] for k in DATASET[:-1]} | {"returns": returns, "h0": rollout["h0"]}


def update(cfg: DistillConfig, state: ppo.TrainState, rollout: dict, last_value, frames: int | None = None, aux=None,
           aux_cols=None, latent_cols=None, past: tuple = ()):
    """Epochs x minibatches over whole sequences (minibatches split the worlds). frames (static):
    a bound on the distinct depth frames of any minibatch (networks.sequence_frames), which the
    student's image encoder then runs on instead of every step's image. aux: the auxiliary head's
    {"params", "opt_state"} (cfg.aux_coef > 0; its own Adam) and aux_cols (D_aux,) its target
    columns (aux_columns), or None. latent_cols: the scan's columns of the critic input (critic_columns;
    cfg.latent_coef > 0). past: earlier rollouts' dataset()s (DistillConfig.buffer), whose worlds
    the minibatches draw from beside this rollout's; a minibatch keeps this rollout's B //
    minibatches worlds, so an update costs the same whatever the buffer holds.
    Returns (state, aux, metrics)."""
    model = ActorCritic(cfg.network, sequence_frames=frames)
    optimizer = _optimizer(cfg)
    sets = (dataset(cfg, rollout, last_value),) + tuple(past)
    data = {k: jnp.concatenate([d[k] for d in sets], axis=1) for k in DATASET}
    h0 = tuple(jnp.concatenate(hs, axis=0) for hs in zip(*(d["h0"] for d in sets)))
    batch = data["actor_x"].shape[1]
    mb = rollout["actor_x"].shape[1] // cfg.minibatches
    grad_fn = jax.value_and_grad(functools.partial(loss, model=model, cfg=cfg, aux_cols=aux_cols, latent_cols=latent_cols),
                                 argnums=(0, 1), has_aux=True)
    # XLA's CPU backend runs a convolution's gradient ~10x slower inside a rolled loop than as
    # straight-line code (a 16-world minibatch of the depth student: 8.7 s vs 0.7 s): a network
    # with an image encoder loops over its epochs and minibatches in python (the same steps,
    # compiled longer; lax.scan's unroll leaves a 1-long scan a while loop, ~30x slower, session 28)
    scan = _python_scan if networks.image_groups(cfg.network.actor_obs + cfg.network.critic_obs) else jax.lax.scan

    def minibatch_step(carry, idx):
        params, opt_state, aux_params, aux_opt = carry
        sub = {k: jnp.take(v, idx, axis=1) for k, v in data.items()}
        sub["h0"] = tuple(jnp.take(h, idx, axis=0) for h in h0)
        (_, metrics), (grads, aux_grads) = grad_fn(params, aux_params, batch=sub)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        if cfg.encoder_warmup:
            # the other weights' steps are held, not their gradients: Adam estimates their moments
            # meanwhile. Held at zero gradients, their moments stayed zero, so the first step after
            # the warm-up moved each weight by the whole learning rate (m / sqrt(v) = +-1), and the
            # scan student's action loss jumped from 0.54 to 9.6 in that iteration (runs/ph2-ep5
            # iteration 21, session 37)
            warm = state.iteration < cfg.encoder_warmup
            updates = jax.tree_util.tree_map_with_path(
                lambda path, u: u if "actor_image" in jax.tree_util.keystr(path) else jnp.where(warm, 0.0, u), updates)
        if aux_params is not None:
            aux_updates, aux_opt = optimizer.update(aux_grads, aux_opt, aux_params)
            aux_params = optax.apply_updates(aux_params, aux_updates)
        return (optax.apply_updates(params, updates), opt_state, aux_params, aux_opt), metrics

    def epoch(carry, key):
        perm = jax.random.permutation(key, batch)[: mb * cfg.minibatches].reshape(cfg.minibatches, mb)
        return scan(minibatch_step, carry, perm)

    key, sub = jax.random.split(state.key)
    start = (state.params, state.opt_state) + ((None, None) if aux is None else (aux["params"], aux["opt_state"]))
    (params, opt_state, aux_params, aux_opt), metrics = scan(epoch, start, jax.random.split(sub, cfg.epochs))
    metrics = jax.tree.map(jnp.mean, metrics)
    state = state.replace(params=params, opt_state=opt_state, key=key, iteration=state.iteration + 1)
    return state, (None if aux is None else {"params": aux_params, "opt_state": aux_opt}), metrics


def _python_scan(f, carry, xs):
    """lax.scan's contract (f(carry, x) -> (carry, y); ys stacked) as a python loop over xs'
    leading axis: straight-line code once traced."""
    ys = []
    for x in xs:
        carry, y = f(carry, x)
        ys.append(y)
    return carry, jax.tree.map(lambda *v: jnp.stack(v), *ys)


def teacher_table(tasks: list[str]) -> np.ndarray:
    """(len(Obstacle),) int: the index of the teacher (by its task) for each obstacle kind, -1
    for none. A lone walking teacher takes every kind (a generalist, e.g. distilled into a GRU);
    a skill teacher only its own; a kind claimed by two teachers is an error."""
    if tasks == ["walk"]:
        return np.zeros(len(Obstacle), int)
    table = np.full(len(Obstacle), -1)
    for k, task in enumerate(tasks):
        for kind in TASK_OBSTACLES[task]:
            if table[kind] >= 0:
                raise ValueError(f"teachers {tasks[table[kind]]!r} and {task!r} both claim obstacle {Obstacle(kind).name}")
            table[kind] = k
    return table


# the rollout's last value, compiled: run op by op, a depth student's encoder and GRU took ~11 % of
# a distillation's wall time (256 worlds, session 26)
_act = jax.jit(ppo.act, static_argnums=0)


def _image_columns(net: NetworkConfig) -> int:
    """How many trailing columns of the actor's input are image pixels (networks.inputs); 0: none."""
    return len(networks.image_groups(net.actor_obs)) * net.image_hw[0] * net.image_hw[1]


def student_actor(net: NetworkConfig) -> Callable:
    """The student's training-time act (ppo.observe_and_act's values, to float rounding) with a
    cache of its depth latent: (state, obs, h, key, cache, critic_obs=None) -> (state, act's
    outputs, cache), cache = (image [B, P], latent [B, L]) of the last step, or None; the critic
    (and its normaliser) reads critic_obs where given (DistillConfig.critic_scan), else obs. The
    camera refreshes at 10 Hz, so a world's image changes every 5th policy step; the image
    encoder runs only on the worlds whose image changed since the cache's step (every world
    without a cache), in a batch of a power of two from 16 up to B (one compile per size), and
    the others keep their latent. A cache holds the latents of the params that built it: start
    from None whenever they change (collect does at every rollout). Encoding 256 images was ~85 %
    of a 256-world depth student's act (~0.27 of 0.31 s, 2 busy cores, session 30). A student
    without an image has no cache (None)."""
    n_image = _image_columns(net)
    # the same parameters without the encoder: its GRU reads the latent where the image was
    core = ActorCritic(dataclasses.replace(net, actor_obs=networks.vector_groups(net.actor_obs)))

    @jax.jit
    def inputs(state, obs, critic_obs):
        state = state.replace(actor_stats=ppo.follow_inputs(net, state, obs).actor_stats,
                              critic_stats=ppo.follow_inputs(net, state, critic_obs).critic_stats)
        return state, networks.inputs(obs, net.actor_obs, state.actor_stats), networks.inputs(critic_obs, net.critic_obs, state.critic_stats)

    encode = jax.jit(lambda params, img: ActorCritic(net).apply(params, img, method=lambda m, x: m.actor_image(x)))

    @jax.jit
    def act(state, actor_x, critic_x, latent, h, key):
        x = actor_x if latent is None else jnp.concatenate([actor_x[:, :-n_image], latent], axis=-1)
        mean, value, h = core.apply(state.params, x[None], critic_x[None], jnp.zeros((1, x.shape[0]), bool), h)
        mean, value, log_std = mean[0], value[0], state.params["params"]["log_std"]
        action = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)  # ppo.act's draw
        return action, networks.gaussian_log_prob(mean, log_std, action), value, mean, h

    def step(state, obs, h, key, cache, critic_obs=None):
        state, actor_x, critic_x = inputs(state, obs, obs if critic_obs is None else critic_obs)
        if not n_image:
            return state, (*act(state, actor_x, critic_x, None, h, key), actor_x, critic_x), None
        img = actor_x[:, -n_image:]
        if cache is None:
            latent = encode(state.params, img)
        else:
            old, latent = cache
            idx = np.flatnonzero(np.asarray(jnp.any(img != old, axis=-1)))
            if len(idx):
                size = min(len(img), 1 << max(int(np.ceil(np.log2(len(idx)))), 4))
                idx = np.concatenate([idx, np.full(size - len(idx), len(img))])  # padding: out of range, dropped
                latent = latent.at[idx].set(encode(state.params, img[np.minimum(idx, len(img) - 1)]), mode="drop")
        action, log_prob, value, mean, h = act(state, actor_x, critic_x, latent, h, key)
        return state, (action, log_prob, value, mean, h, actor_x, critic_x), (img, latent)

    return step


def view_meta(cfg: DistillConfig) -> dict:
    """What a checkpoint's meta says of the scan its actor read (learning.camera_scan.for_policy
    evaluates it on the same): the camera's view from camera_scan_x m, or nothing (the env's)."""
    if cfg.scan_view != "camera" or "height_scan" not in cfg.network.actor_obs:
        return {}
    return {camera_scan.VIEW_META: {"x": cfg.camera_scan_x}}


def camera_view(cfg: DistillConfig, env: BatchedEnvLike) -> Callable:
    """The student's height scan as the camera would show it (cfg.scan_view "camera"): a function
    (step, stream, obs, scans, ramp) -> (scans, obs with that scan) of the env state's episode
    steps (N,) and depth stream (physics.depth.DepthStream), ramp the share of each world's
    latency the view keeps (DistillConfig.latency_ramp), scans [N, K, S] the raw scans of the
    last K policy steps, newest first (None: none yet, every world as at its episode start). The
    frame a world's image shows was taken at its episode time physics.depth.observe picks (the
    stream's own rule, run on the frames' times): its scan is the one of that step
    (learning.camera_scan.scan_view, the camera-scan teachers' view too)."""
    cam = env.cfg.depth or DepthConfig()  # without one: a FrameClock's frame times (distill)
    core = camera_scan.scan_view(cam, env.dt, env.cfg.scan.points()[:, 0] < cfg.camera_scan_x)

    def view(step, stream, obs, scans, ramp=1.0):
        scans, seen = core(step, stream, obs["height_scan"], scans, ramp)
        return scans, {**obs, "height_scan": seen}

    return view


def collect(env: BatchedEnvLike, cfg: DistillConfig, acts, state, c: Collector, th, drives, scans=None, clock=None):
    """One rollout of `unroll` steps; returns (state, rollout, last_value, collector, th, drives, info).
    acts: the student's act (student_actor) and the teachers' (obs, th, kinds) -> (labels, th).
    th: every teacher's hidden state; a world's label is its own teacher's action (acts[1]).
    info["ends"]: per step, episode_metrics' (done, return, length, success, student, kind), each
    [nworld], of the episodes that ended at that step. cfg.scan_view "camera": the student reads
    camera_view's scan (acts[2]) and its critic the view or the env's scan (cfg.critic_scan), scans
    the view's history (None at the start), info["scans"] the next's; its frame times are the
    env's camera's (the renderer's stream), or where the env renders nothing `clock`'s
    (learning.camera_scan.FrameClock, advanced here after every step)."""
    student_act, teacher_act = acts[:2]
    view = acts[2] if len(acts) > 2 else None
    frame_times = (lambda s: s.depth) if clock is None else (lambda s: clock.stream)  # the view's frames' times
    ramp = jnp.minimum(1.0, state.iteration / cfg.latency_ramp) if cfg.latency_ramp else 1.0
    net = cfg.network
    env_state, h, prev_done, h0 = c.env_state, c.h, c.prev_done, c.h
    key = state.key
    cols = {k: [] for k in ("actor_x", "critic_x", "label", "value", "reward", "done", "truncated", "prev_done")}
    ends, driven = [], []
    share = cfg.teacher_share(state.iteration)
    # where the time goes (s, summed over the steps): the env (observe incl. rendering, step), the
    # student's and the teachers' forward passes, each waited for before the next starts
    times = {"env": 0.0, "student": 0.0, "teachers": 0.0}
    cache = None  # the student's depth latents (student_actor): the update before changed the encoder
    for _ in range(cfg.unroll):
        key, k_act, k_draw = jax.random.split(key, 3)
        t = time.perf_counter()
        obs = jax.block_until_ready(env.observe(env_state))
        seen = obs
        if view is not None:
            scans, seen = view(env_state.step, frame_times(env_state), obs, scans, ramp)
        t_obs = time.perf_counter()
        critic_obs = (obs,) if cfg.critic_scan == "env" else ()  # the privileged critic's scan
        state, (sample, _, value, mean, h, actor_x, critic_x), cache = student_act(state, seen, h, k_act, cache, *critic_obs)
        jax.block_until_ready(sample)
        t_student = time.perf_counter()
        obstacle = getattr(env_state, "obstacle", None)
        kinds = jnp.zeros(h[0].shape[0], jnp.int32) if obstacle is None else obstacle
        label, th = jax.block_until_ready(teacher_act(obs, th, kinds))
        t_teachers = time.perf_counter()
        own = sample if cfg.student_action == "sample" else mean
        env_state = jax.block_until_ready(env.step(env_state, jnp.where(drives[:, None], label, own)))
        if clock is not None:
            clock.after_step(env_state)
        times["env"] += (t_obs - t) + (time.perf_counter() - t_teachers)
        times["student"] += t_student - t_obs
        times["teachers"] += t_teachers - t_student
        done = env_state.done
        h = tuple(jnp.where(done[:, None], 0.0, x) for x in h)
        th = jax.tree.map(lambda x: jnp.where(done[:, None], 0.0, x), th)
        driven.append(jnp.mean(drives))
        student = ~drives  # who drove the episode that may have just ended (before the new draw)
        drives = jnp.where(done, jax.random.uniform(k_draw, done.shape) < share, drives)  # drawn per episode
        for name, v in (("actor_x", actor_x), ("critic_x", critic_x), ("label", label), ("value", value),
                        ("reward", env_state.reward), ("done", done), ("truncated", env_state.truncated),
                        ("prev_done", prev_done)):
            cols[name].append(v)
        prev_done = done
        ends.append((done, env_state.last_return, env_state.last_length, getattr(env_state, "last_success", jnp.zeros_like(done)),
                     student, kinds))
    obs = env.observe(env_state)
    if view is not None and cfg.critic_scan == "view":  # the critic's input: the last value is its
        obs = view(env_state.step, frame_times(env_state), obs, scans, ramp)[1]
    _, _, last_value, _, _, _, _ = _act(net, state, obs, h, key)
    rollout = {k: jnp.stack(v) for k, v in cols.items()} | {"h0": h0}
    info = {"ends": ends, "teacher_share": float(jnp.mean(jnp.stack(driven))), "times": times, "scans": scans}
    return state.replace(key=key), rollout, last_value, Collector(env_state, h, prev_done), th, drives, info


def distill(env: BatchedEnvLike, nworld: int, cfg: DistillConfig, teacher_dirs, run_dir: str | Path,
            resume: bool = False, config_record: dict | None = None, meta: dict | None = None,
            progress: Callable[[int, dict], None] | None = None, init_policy: str | Path | None = None,
            scan_start: str | Path | None = None) -> ppo.TrainState:
    """Distils the teacher(s) at `teacher_dirs` (a folder or a list; several: one per skill, see
    teacher_table) into cfg.network for cfg.iterations iterations in total (resuming counts the
    ones done). init_policy: the student starts from this checkpoint's weights, noise and
    normalisers (a shipped student distilled on; cfg.network's architecture), fresh optimiser,
    iteration 0 (the teacher's share restarts at cfg.teacher_prob). scan_start: a depth student's
    phase 2 starts from this scan-eyed student's checkpoint (start_from_scan_student), fresh
    optimiser, iteration 0. Returns the student's final state."""
    run = Path(run_dir)
    teacher_dirs = [teacher_dirs] if isinstance(teacher_dirs, (str, Path)) else list(teacher_dirs)
    teachers = [checkpoint.load_policy(d) for d in teacher_dirs]
    for t in teachers:
        checkpoint.check_inputs(t, env.obs_dims)
    table = teacher_table([t.meta.get("recipe", {}).get("task", "walk") for t in teachers])
    kinds = TASK_OBSTACLES[env.cfg.task] if getattr(env, "cfg", None) is not None else ()
    missing = [Obstacle(k).name for k in kinds if table[k] < 0]
    if missing:
        raise ValueError(f"no teacher for obstacles {missing} of task {env.cfg.task!r}")
    teacher = teachers[0]  # whose exploration noise the student takes
    teacher_states = [checkpoint.policy_as_state(t) for t in teachers]
    net = cfg.network
    template = ppo.init_state(ppo.PPOConfig(learning_rate=cfg.learning_rate), net, env.obs_dims, jax.random.PRNGKey(cfg.seed))
    params = jax.tree.map(lambda x: x, template.params)
    params["params"]["log_std"] = jnp.asarray(teacher.params["params"]["log_std"], jnp.float32)  # the teacher's noise
    if init_policy is not None and not resume:
        start = checkpoint.load_policy(init_policy)
        if start.network != net:
            raise ValueError(f"{init_policy} is another network than the student's: {start.network} vs {net}")
        checkpoint.check_inputs(start, env.obs_dims)
        params = jax.tree.map(jnp.asarray, start.params)
        template = template.replace(actor_stats=jax.tree.map(jnp.asarray, start.actor_stats),
                                    critic_stats=jax.tree.map(jnp.asarray, start.critic_stats))
    if scan_start is not None and not resume:
        if init_policy is not None:
            raise ValueError("a student starts from an earlier student (init_policy) or from a scan student, not both")
        scan = checkpoint.load_policy(scan_start)
        checkpoint.check_inputs(scan, env.obs_dims)
        template = start_from_scan_student(template, net, scan)
        params = template.params
    state = template.replace(params=params, opt_state=_optimizer(cfg).init(params))
    if init_policy is not None and not resume and (Path(init_policy) / "distill.msgpack").is_file():
        # an earlier distillation's checkpoint: its Adam moments go on with its weights (a fresh
        # Adam's first step moves every weight by the whole learning rate: runs/ph2-ep5-spike)
        state = state.replace(opt_state=checkpoint.load_train_state(init_policy, state, env.obs_dims)[0].opt_state)
    latent_cols = None
    if cfg.latent_coef:
        if net.image_latent != env.obs_dims.get("height_scan"):
            raise ValueError(f"the latent loss regresses the height scan: the image latent ({net.image_latent}) "
                             f"must be as wide ({env.obs_dims.get('height_scan')})")
        latent_cols = jnp.asarray(critic_columns(net, env.obs_dims, ("height_scan",)))
    start_key = jax.random.PRNGKey(cfg.seed + 1)
    th = [networks.initial_hidden(t.network, nworld) for t in teachers]
    drives = jnp.asarray(np.random.default_rng(cfg.seed).uniform(size=nworld) < cfg.teacher_prob)
    aux, aux_cols, scans, past, saved_clock = None, None, None, [], None
    if cfg.aux_coef:  # a fresh head (a started-from student's too), saved beside th and drives
        aux_cols = jnp.asarray(aux_columns(cfg, env.obs_dims))
        aux_params = aux_head(cfg, len(aux_cols)).init(jax.random.PRNGKey(cfg.seed + 2), jnp.zeros((1, net.gru_size)))
        aux = {"params": aux_params, "opt_state": _optimizer(cfg).init(aux_params)}
    if resume:
        if not (run / "checkpoint").is_dir():
            raise checkpoint.CheckpointError(f"nothing to resume in {run}: no checkpoint/ folder")
        state, levels = checkpoint.load_train_state(run / "checkpoint", state, env.obs_dims)
        truncate_metrics(run, int(state.iteration))
        collector = resume_collector(env, nworld, net, run / "checkpoint", start_key, int(state.iteration), levels)
        record_resume(run, int(state.iteration), {"distill": to_jsonable(cfg)}, config_record)
        extra = run / "checkpoint" / "distill.msgpack"
        if extra.is_file():
            raw = serialization.msgpack_restore(extra.read_bytes())
            if len(teachers) == 1 and isinstance(raw["th"], dict) and "0" in raw["th"] and not isinstance(raw["th"]["0"], dict):
                raw["th"] = {"0": raw["th"]}  # written by the one-teacher version: th was one hidden state
            if "scans" in raw:  # the camera view's scan history
                scans = jnp.asarray(raw.pop("scans"))
            saved_clock = raw.pop("clock", None)
            saved = jax.tree.map(jnp.asarray, serialization.from_state_dict(_extra_state(th, drives, aux), raw))
            th, drives, aux = saved["th"], saved["drives"], saved.get("aux")
        past = load_buffer(run / "checkpoint") if cfg.buffer > 1 else []
    else:
        if (run / "checkpoint").exists():
            raise checkpoint.CheckpointError(f"{run} already holds a run; resume it or pick another folder")
        run.mkdir(parents=True, exist_ok=True)
        record = {"distill": to_jsonable(cfg), "teachers": [str(d) for d in teacher_dirs], **git_state(), "command": sys.argv,
                  **(config_record or {})}
        (run / "config.json").write_text(json.dumps(record, indent=2))
        truncate_metrics(run, 0)
        collector = start_collector(env, nworld, net, jax.random.fold_in(start_key, 0))

    clock = None
    if cfg.scan_view == "camera" and getattr(env.cfg, "depth", None) is None:
        # nothing renders (a scan student, phase 1): the view's frame times from a clock of its own
        clock = camera_scan.FrameClock(DepthConfig(), env.dt, seed=cfg.seed + 3)
        if resume and saved_clock is not None:
            clock.load(saved_clock)
        else:  # a fresh run, or a resumed one that kept no clock: every world's frames start now
            clock.start(jnp.ones(nworld, bool))
    acts = (student_actor(net),
            jax.jit(functools.partial(_teachers_act, [t.network for t in teachers], teacher_states, jnp.asarray(table))))
    if cfg.scan_view == "camera":
        acts += (camera_view(cfg, env),)
    step = jax.jit(functools.partial(update, cfg), static_argnames="frames")
    keep = jax.jit(functools.partial(dataset, cfg))
    n_image = _image_columns(net)
    steps_per_iter = nworld * cfg.unroll
    for it in range(int(state.iteration), cfg.iterations):
        t0 = time.perf_counter()
        state, rollout, last_value, collector, th, drives, info = collect(env, cfg, acts, state, collector, th, drives,
                                                                          scans, clock)
        scans = info["scans"]
        frames = None
        if n_image:  # the bound over every world a minibatch may draw, the buffer's too
            img = jnp.concatenate([d["actor_x"][..., -n_image:] for d in (rollout, *past)], axis=1)
            frames = networks.sequence_frames(img, nworld // cfg.minibatches)
            del img
        t_update = time.perf_counter()
        drawn = 1 + len(past)
        state, aux, metrics = step(state, rollout, last_value, frames=frames, aux=aux, aux_cols=aux_cols,
                                   latent_cols=latent_cols, past=tuple(past))
        jax.block_until_ready(state.params)
        if cfg.buffer > 1:
            past = [keep(rollout, last_value)] + past[: cfg.buffer - 2]
        t_end = time.perf_counter()
        row = {"iteration": it + 1, "env_steps": (it + 1) * steps_per_iter, **{k: float(v) for k, v in metrics.items()},
               "distill/buffer_rollouts": drawn,
               "distill/teacher_share": info["teacher_share"], "train/steps_per_s": steps_per_iter / (t_end - t0),
               "train/iteration_s": t_end - t0, "train/update_s": t_end - t_update,
               **{f"train/{k}_s": v for k, v in info["times"].items()}}
        task = env.cfg.task if getattr(env, "cfg", None) is not None else "walk"
        row |= episode_metrics(*(np.asarray(jnp.stack(c)) for c in zip(*info["ends"])), task=task)
        if hasattr(collector.env_state, "level"):
            row["env/level_mean"] = float(jnp.mean(collector.env_state.level))
        with open(run / "metrics.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations:
            levels = np.asarray(collector.env_state.level) if hasattr(collector.env_state, "level") else None
            extra = {"collector.msgpack": collector_bytes(env, collector),
                     "distill.msgpack": serialization.to_bytes(jax.device_get(_extra_state(th, drives, aux, scans, clock)))}
            if cfg.buffer > 1:  # the next update's past: a resumed run draws from the same worlds
                extra[BUFFER_FILE] = serialization.to_bytes(jax.device_get({str(i): d for i, d in enumerate(past)}))
            checkpoint.save(run / "checkpoint", state, net, env.obs_dims, {**(meta or {}), **view_meta(cfg)}, levels, extra)
            plot_curve(run)
        if progress is not None:
            progress(it + 1, row)
    return state


BUFFER_FILE = "buffer.msgpack"  # a checkpoint's DistillConfig.buffer: the rollouts' dataset()s, newest first


def load_buffer(folder: Path) -> list[dict]:
    """The dataset()s a checkpoint's next update draws from beside its own rollout (none where
    the run kept none yet)."""
    path = Path(folder) / BUFFER_FILE
    if not path.is_file():
        return []
    raw = serialization.msgpack_restore(path.read_bytes())
    sets = [raw[str(i)] for i in range(len(raw))]
    return [{k: jnp.asarray(d[k]) for k in DATASET} | {"h0": tuple(jnp.asarray(d["h0"][str(j)]) for j in range(len(d["h0"])))}
            for d in sets]


def _extra_state(th, drives, aux, scans=None, clock=None) -> dict:
    """What distill.msgpack holds: the teachers' hidden states, who drives, the auxiliary head's
    weights and Adam state (its columns follow from the config), the camera view's scans and,
    where nothing renders, its frame clock (camera_scan.FrameClock.state_dict)."""
    return ({"th": th, "drives": drives} | ({} if aux is None else {"aux": aux}) | ({} if scans is None else {"scans": scans})
            | ({} if clock is None else {"clock": clock.state_dict()}))


def episode_metrics(done, returns, lengths, success, student, kind, task: str) -> dict:
    """The iteration's ended episodes ([T, nworld] each): return, length and (obstacle tasks)
    success over all of them, and over those the student drove, which is DAgger's own measure of
    progress (a teacher-driven episode succeeds whatever the student learnt); on a track of
    several obstacle kinds also the student's success per kind (`kind`: the ended episode's
    obstacle). Keys without an episode to average are left out."""
    rows, obstacle_task = {}, task != "walk"
    own = done & student
    if done.any():
        rows["train/episode_return"] = float(returns[done].mean())
        rows["train/episode_length"] = float(lengths[done].mean())
        if obstacle_task:
            rows["env/success_rate"] = float(success[done].mean())
    if own.any():
        rows["train/student_episode_return"] = float(returns[own].mean())
        rows["train/student_episodes"] = int(own.sum())
        if obstacle_task:
            rows["env/student_success_rate"] = float(success[own].mean())
            if len(TASK_OBSTACLES.get(task, ())) > 1:
                for k in np.unique(kind[own]):
                    rows[f"env/student_success/{Obstacle(int(k)).name.lower()}"] = float(success[own & (kind == k)].mean())
    return rows


def _teacher_act(net: NetworkConfig, state: ppo.TrainState, obs: dict, h):
    """The teacher's mean action on obs (its own groups and frozen normalisers) and its new hidden state."""
    action, _, _, _, h, _, _ = ppo.act(net, state, obs, h, jax.random.PRNGKey(0), deterministic=True)
    return action, h


def _teachers_act(nets, states, table, obs: dict, hs, obstacle):
    """Every teacher's action on every world; each world takes its own teacher's (table[obstacle])."""
    out = [_teacher_act(n, s, obs, h) for n, s, h in zip(nets, states, hs)]
    return pick_labels(jnp.stack([a for a, _ in out]), table, obstacle), [h for _, h in out]


def pick_labels(actions, table, obstacle):
    """actions [K, N, A] of K teachers, table (kinds,) teacher per obstacle kind, obstacle (N,)
    -> [N, A]: each world's own teacher's action."""
    pick = jnp.take(table, obstacle)
    return jnp.take_along_axis(actions, pick[None, :, None], axis=0)[0]
