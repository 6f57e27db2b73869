"""Actor-critic networks (Flax): MLP or GRU torso, diagonal Gaussian policy, value head.

Observations arrive as a dict of named groups; a network reads the groups its config names,
concatenated in that order (asymmetric actor-critic: the critic may read privileged groups).
Recurrent networks carry a hidden state per world, reset where `done`, and are trained by
truncated BPTT over the rollout (sequences [T, B]).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


# Observation groups read as images (physics.depth's (h, w) frames flattened): a CNN encodes
# them, the running normaliser leaves them alone (a pixel that is nearly always far has nearly
# no variance, so a near obstacle there would sit at the 5-sigma clip), and they come last in a
# network's input vector.
IMAGE_GROUPS = ("depth",)


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Architecture; saved beside every checkpoint so it loads without the training code."""

    actor_obs: tuple[str, ...] = ("proprio", "height_scan")
    critic_obs: tuple[str, ...] = ("proprio", "height_scan", "explicit_privileged", "privileged")
    actor_hidden: tuple[int, ...] = (256, 128, 64)
    critic_hidden: tuple[int, ...] = (256, 128, 64)
    gru_size: int = 0  # > 0: a GRU of this size before the actor MLP (and critic MLP)
    activation: str = "elu"
    init_noise_std: float = 1.0
    action_dim: int = 12
    # the image encoder of seed 001's student (used when an observation group is an image):
    # conv channels, kernels, max-pool strides, LeakyReLU, then a dense latent
    image_hw: tuple[int, int] = (48, 64)
    image_channels: tuple[int, ...] = (16, 32, 32)
    image_kernels: tuple[int, ...] = (5, 4, 3)
    image_pools: tuple[int, ...] = (2, 2, 1)
    image_latent: int = 128


@jax.custom_jvp
def elu(x):
    """ELU (alpha 1), the same values as nn.elu. The custom JVP is one select on the output
    (d elu = 1 for x > 0, elu(x) + 1 otherwise); autodiff through nn.elu's where/expm1 adds
    selects per element, and the activations were ~10 % of the PPO update on the CPU."""
    return jnp.where(x > 0, x, jnp.expm1(jnp.minimum(x, 0.0)))


@elu.defjvp
def _elu_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = elu(x)
    return y, dx * jnp.where(x > 0, 1.0, y + 1.0)


ACTIVATIONS = {"elu": elu, "relu": nn.relu, "tanh": nn.tanh}


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    activation: str = "elu"
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x):
        act = ACTIVATIONS[self.activation]
        for width in self.hidden:
            x = act(nn.Dense(width, kernel_init=nn.initializers.orthogonal(jnp.sqrt(2.0)))(x))
        return nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(self.out_scale))(x)


def max_pool(x, p: int):
    """x [N, H, W, C] -> [N, H // p, W // p, C]: the maximum of each p x p block (nn.max_pool
    with window = stride = p and VALID padding, the same values). A max over reshaped axes:
    its gradient is a mask, where XLA's CPU backend runs nn.max_pool's select-and-scatter gradient
    ~2x slower than the whole rest of the encoder's (a 6144-image minibatch: 45 s vs 20 s)."""
    n, h, w, c = x.shape
    x = x[:, : h // p * p, : w // p * p]
    return x.reshape(n, h // p, p, w // p, p, c).max(axis=(2, 4))


class ImageEncoder(nn.Module):
    """Depth frames x [N, h * w] in [0, 1] -> latent [N, latent]: conv (valid) -> max-pool ->
    LeakyReLU per layer, then one dense layer."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, x):
        c = self.cfg
        x = x.reshape(x.shape[0], *c.image_hw, 1)
        for ch, k, p in zip(c.image_channels, c.image_kernels, c.image_pools):
            x = nn.Conv(ch, (k, k), padding="VALID")(x)
            if p > 1:
                x = max_pool(x, p)
            x = nn.leaky_relu(x)
        return nn.leaky_relu(nn.Dense(c.image_latent)(x.reshape(x.shape[0], -1)))


def _encode_sequence(encoder, img, max_frames: int):
    """img [T, B, P] -> latent [T, B, L], the encoder run on the batch's distinct frames only:
    the camera refreshes at 10 Hz, so a frame stays in the observation for 5 policy steps and a
    world's 24-step sequence holds 5-6 of them. A step shows the frame of the last step of its
    world whose image differed from the one before (equal images have equal latents: the same
    function, values and gradients). max_frames: at least the batch's distinct frames
    (sequence_frames), a static bound on the encoder's batch."""
    t, b, p = img.shape
    new = jnp.swapaxes(frame_starts(img), 0, 1).reshape(-1)  # world-major: a world's frames are consecutive
    frame_of_step = jnp.cumsum(new) - 1  # [B * T]: the frame each step shows
    starts = jnp.nonzero(new, size=max_frames, fill_value=0)[0]  # [K]: the steps where the frames appear
    flat = jnp.swapaxes(img, 0, 1).reshape(-1, p)  # [B * T, P]
    latent = encoder(flat[starts])[frame_of_step]  # [B * T, L]
    return jnp.swapaxes(latent.reshape(b, t, -1), 0, 1)


def frame_starts(img):
    """img [T, B, P] -> [T, B] bool: step t shows another image than step t - 1 (t = 0: always)."""
    return jnp.concatenate([jnp.ones((1, img.shape[1]), bool), jnp.any(img[1:] != img[:-1], axis=-1)], axis=0)


def sequence_frames(img: np.ndarray, worlds: int, multiple: int = 512) -> int | None:
    """A bound on the distinct frames of any `worlds` of the sequence batch img [T, B, P] (the
    most-changing worlds' frames summed), rounded up to `multiple` so that the update compiles
    once for most rollouts; None where it saves nothing (every step encoded)."""
    per_world = np.sort(np.asarray(frame_starts(img)).sum(axis=0))[::-1]
    bound = -(-int(per_world[:worlds].sum()) // multiple) * multiple
    return bound if bound < img.shape[0] * worlds else None


class _ResetGRU(nn.Module):
    size: int

    @nn.compact
    def __call__(self, carry, inputs):
        x, first = inputs
        # zero the carry *before* the step that starts an episode: the same rule as collection,
        # which zeroes h after a done, so the update sees exactly what the policy saw
        carry = jnp.where(first[:, None], 0.0, carry)
        carry, y = nn.GRUCell(features=self.size)(carry, x)
        return carry, y


class Recurrent(nn.Module):
    """GRU over time with resets: x [T, B, D], first [T, B] (first[t]: step t is the first of an
    episode, i.e. the previous step ended one, so the carry entering step t is zero), h0 [B, H]
    -> (features [T, B, H], h_T)."""

    size: int

    @nn.compact
    def __call__(self, x, first, h0):
        scan = nn.scan(_ResetGRU, variable_broadcast="params", split_rngs={"params": False})
        h, ys = scan(self.size)(h0, (x, first))
        return ys, h


class ActorCritic(nn.Module):
    cfg: NetworkConfig
    # a bound on the distinct depth frames of the actor's sequence batch it is applied to
    # (sequence_frames): the update encodes those only; None: every step's image
    sequence_frames: int | None = None

    def setup(self):
        c = self.cfg
        self.actor = MLP(c.actor_hidden, c.action_dim, c.activation, out_scale=0.01)
        self.critic = MLP(c.critic_hidden, 1, c.activation, out_scale=1.0)
        # float32, not weakly typed: the first update's output would otherwise differ in type from
        # its input and recompile the update in the second iteration
        self.log_std = self.param("log_std", lambda _: jnp.full((c.action_dim,), jnp.log(c.init_noise_std), jnp.float32))
        if c.gru_size:
            self.actor_rnn = Recurrent(c.gru_size)
            self.critic_rnn = Recurrent(c.gru_size)
        if image_groups(c.actor_obs):
            self.actor_image = ImageEncoder(c)
        if image_groups(c.critic_obs):
            self.critic_image = ImageEncoder(c)

    def __call__(self, actor_x, critic_x, first, h0):
        """actor_x [T, B, Da], critic_x [T, B, Dc], first [T, B] (step t starts an episode),
        h0 (actor [B, H], critic [B, H]) -> mean [T, B, A], value [T, B], h_T. An input with
        image groups ends with them (networks.inputs): they are encoded first."""
        c = self.cfg
        if image_groups(c.actor_obs):
            actor_x = _encode(self.actor_image, actor_x, len(image_groups(c.actor_obs)) * _pixels(c), self.sequence_frames)
        if image_groups(c.critic_obs):
            critic_x = _encode(self.critic_image, critic_x, len(image_groups(c.critic_obs)) * _pixels(c))
        if self.cfg.gru_size:
            actor_x, ha = self.actor_rnn(actor_x, first, h0[0])
            critic_x, hc = self.critic_rnn(critic_x, first, h0[1])
            h = (ha, hc)
        else:
            h = h0
        return _flat(self.actor, actor_x), _flat(self.critic, critic_x)[..., 0], h


def _flat(mlp, x):
    """mlp over x [..., D] as one [N, D] matrix: XLA's CPU matmuls (and their gradients, which
    contract over every leading dimension) run ~1.3x faster on 2-D operands."""
    y = mlp(x.reshape(-1, x.shape[-1]))
    return y.reshape(*x.shape[:-1], y.shape[-1])  # not -1: an empty batch has no size to infer


def _pixels(cfg: NetworkConfig) -> int:
    return cfg.image_hw[0] * cfg.image_hw[1]


def _encode(encoder, x, n_image: int, max_frames: int | None = None):
    """x [..., D] whose last n_image entries are one image -> [..., D - n_image + latent]; a
    sequence batch [T, B, D] with max_frames set encodes each of its distinct frames once
    (_encode_sequence)."""
    lead = x.shape[:-1]
    vec, img = x[..., : x.shape[-1] - n_image], x[..., x.shape[-1] - n_image :]
    if max_frames is not None and img.ndim == 3:
        latent = _encode_sequence(encoder, img, max_frames)
    else:
        latent = encoder(img.reshape(-1, n_image))
    return jnp.concatenate([vec, latent.reshape(*lead, latent.shape[-1])], axis=-1)  # not -1: an empty batch


def image_groups(names: Sequence[str]) -> tuple[str, ...]:
    return tuple(n for n in names if n in IMAGE_GROUPS)


def vector_groups(names: Sequence[str]) -> tuple[str, ...]:
    """The groups of `names` the running normaliser takes in (all but the images), in order."""
    return tuple(n for n in names if n not in IMAGE_GROUPS)


def vector_dim(obs_dims: dict[str, int], names: Sequence[str]) -> int:
    return sum(obs_dims[n] for n in vector_groups(names))


def inputs(obs: dict, names: Sequence[str], stats) -> jnp.ndarray:
    """A network's input [B, D]: its vector groups normalised by `stats` (ppo.RunningStats),
    then its image groups as they are."""
    x = stats.normalize(concat_groups(obs, vector_groups(names)))
    images = image_groups(names)
    return jnp.concatenate([x, concat_groups(obs, images)], axis=-1) if images else x


def initial_hidden(cfg: NetworkConfig, batch: int):
    size = max(cfg.gru_size, 1)
    return (jnp.zeros((batch, size)), jnp.zeros((batch, size)))


def concat_groups(obs: dict, names: Sequence[str]) -> jnp.ndarray:
    missing = [n for n in names if n not in obs]
    if missing:
        raise KeyError(f"observation groups {missing} are not provided; available: {sorted(obs)}")
    return jnp.concatenate([obs[n] for n in names], axis=-1)


def init_params(cfg: NetworkConfig, obs_dims: dict[str, int], key):
    for names in (cfg.actor_obs, cfg.critic_obs):
        images = image_groups(names)
        if len(images) > 1 or any(obs_dims[g] != _pixels(cfg) for g in images):
            raise ValueError(f"image groups {images} must be one image of {cfg.image_hw} pixels, "
                             f"got {[obs_dims[g] for g in images]}")
    da = sum(obs_dims[n] for n in cfg.actor_obs)
    dc = sum(obs_dims[n] for n in cfg.critic_obs)
    model = ActorCritic(cfg)
    return model.init(key, jnp.zeros((1, 1, da)), jnp.zeros((1, 1, dc)), jnp.zeros((1, 1), bool), initial_hidden(cfg, 1))


def gaussian_log_prob(mean, log_std, action):
    return jnp.sum(-0.5 * ((action - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


def gaussian_entropy(log_std):
    return jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e))


def gaussian_kl(mean_old, log_std_old, mean_new, log_std_new):
    """KL(old || new) per sample, summed over action dimensions."""
    var_old, var_new = jnp.exp(2 * log_std_old), jnp.exp(2 * log_std_new)
    return jnp.sum(log_std_new - log_std_old + (var_old + (mean_old - mean_new) ** 2) / (2 * var_new) - 0.5, axis=-1)

