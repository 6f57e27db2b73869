"""The depth image a vision policy sees (seed 001 / Robot Parkour Learning's pipeline), one code
path for the batched simulator's and native MuJoCo's renders (physics.camera).

    raw (..., 60, 106) m, 0 = nothing hit
      -> a miss is the far clip (fill_misses) -> noise (stereo-like, optional; a camera's
      invalid pixels read 0) -> clip to [0, 1.5] m -> crop 15 px left, 11 right -> resize to
      (48, 64) -> / 1.5: image (..., 48, 64) in [0, 1] (image; the reference's order)
    frames every `period_s` (10 Hz); a world sees the newest frame at least its latency old
    (0.20-0.26 s, drawn per episode): DepthStream.

All functions are pure JAX on explicit state.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class DepthConfig:
    crop: tuple[int, int, int, int] = (0, 0, 15, 11)  # top, bottom, left, right pixels of the render
    size: tuple[int, int] = (48, 64)  # (height, width) the policy sees
    far_m: float = 1.5  # clip; misses and anything farther read as 1
    period_s: float = 0.1  # a new frame every 0.1 s (10 Hz)
    latency_s: tuple[float, float] = (0.20, 0.26)  # per episode, uniform
    # stereo-camera noise on the raw depth (m): Gaussian, its std by distance, and thin vertical
    # stripes of a wrong value (the reference's "full block artifacts", 3 px wide)
    noise: bool = True
    noise_std_near: float = 0.02
    noise_std_far: float = 0.08
    noise_far_m: float = 2.0
    stripe_prob: float = 0.008  # per frame
    stripe_width: int = 3
    stripe_values: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 3.0)

    def history(self) -> int:
        """Frames a stream keeps: enough that the newest one at least latency_max old is kept."""
        return int(math.ceil(self.latency_s[1] / self.period_s - 1e-9)) + 1


def fill_misses(raw: jnp.ndarray, cfg: DepthConfig = DepthConfig()) -> jnp.ndarray:
    """A render (..., H, W) in m with its misses (0: nothing hit) at the far clip."""
    raw = jnp.asarray(raw, jnp.float32)
    return jnp.where(raw <= 0.0, cfg.far_m, raw)


def image(depth_m: jnp.ndarray, cfg: DepthConfig = DepthConfig()) -> jnp.ndarray:
    """Depth (..., H, W) in m -> the policy's image (..., *cfg.size) in [0, 1]: clip, crop,
    resize, scale (clipped first, so an edge against a far background interpolates to the clip)."""
    clipped = jnp.clip(jnp.asarray(depth_m, jnp.float32), 0.0, cfg.far_m)
    top, bottom, left, right = cfg.crop
    h, w = clipped.shape[-2:]
    cropped = clipped[..., top : h - bottom, left : w - right]
    resized = jax.image.resize(cropped, (*clipped.shape[:-2], *cfg.size), method="linear", antialias=False)
    return jnp.clip(resized, 0.0, cfg.far_m) / cfg.far_m


def process(raw: jnp.ndarray, cfg: DepthConfig = DepthConfig()) -> jnp.ndarray:
    """raw render (..., H, W) in m (0 = miss) -> (..., *cfg.size) in [0, 1], without noise."""
    return image(fill_misses(raw, cfg), cfg)


def add_noise(key, depth_m: jnp.ndarray, cfg: DepthConfig = DepthConfig()) -> jnp.ndarray:
    """Depth (N, H, W) m (misses filled) with stereo-like noise (unchanged when cfg.noise is
    off); a stripe's value 0 is a camera's invalid reading, which the image shows as near."""
    raw = jnp.asarray(depth_m, jnp.float32)
    if not cfg.noise:
        return raw
    k_gauss, k_stripe, k_col, k_val = jax.random.split(key, 4)
    std = jnp.where(raw > cfg.noise_far_m, cfg.noise_std_far, cfg.noise_std_near)
    noisy = jnp.maximum(raw + std * jax.random.normal(k_gauss, raw.shape), 1e-3)
    n, _, w = raw.shape
    has = jax.random.uniform(k_stripe, (n,)) < cfg.stripe_prob
    col = jax.random.randint(k_col, (n,), 0, w - cfg.stripe_width + 1)
    value = jnp.asarray(cfg.stripe_values)[jax.random.randint(k_val, (n,), 0, len(cfg.stripe_values))]
    cols = jnp.arange(w)
    in_stripe = has[:, None] & (cols[None] >= col[:, None]) & (cols[None] < col[:, None] + cfg.stripe_width)
    return jnp.where(in_stripe[:, None, :], value[:, None, None], noisy)


@struct.dataclass
class DepthStream:
    """The last frames of every world and when they were taken: frames (N, K, h, w) newest
    first, time (N, K) s of episode time, latency (N,) s."""

    frames: jnp.ndarray
    time: jnp.ndarray
    latency: jnp.ndarray

    @staticmethod
    def zeros(n: int, cfg: DepthConfig = DepthConfig()) -> "DepthStream":
        k = cfg.history()
        return DepthStream(jnp.ones((n, k, *cfg.size)), jnp.zeros((n, k)), jnp.full((n,), cfg.latency_s[0]))


def start(stream: DepthStream, mask: jnp.ndarray, frame: jnp.ndarray, key, cfg: DepthConfig = DepthConfig()) -> DepthStream:
    """Worlds in mask (N,) start an episode: every slot holds `frame` (N, h, w) taken at time 0
    (nothing older exists), and a new latency is drawn."""
    k = stream.frames.shape[1]
    latency = jax.random.uniform(key, mask.shape, minval=cfg.latency_s[0], maxval=cfg.latency_s[1])
    m = mask[:, None, None, None]
    return DepthStream(
        frames=jnp.where(m, jnp.repeat(frame[:, None], k, axis=1), stream.frames),
        time=jnp.where(mask[:, None], 0.0, stream.time),
        latency=jnp.where(mask, latency, stream.latency),
    )


def push(stream: DepthStream, frame: jnp.ndarray, t: jnp.ndarray) -> DepthStream:
    """Every world takes a new frame (N, h, w) at its episode time t (N,) (the camera runs in all)."""
    frames = jnp.concatenate([frame[:, None], stream.frames[:, :-1]], axis=1)
    time = jnp.concatenate([t[:, None], stream.time[:, :-1]], axis=1)
    return stream.replace(frames=frames, time=time)


def frame(key, raw: jnp.ndarray, cfg: DepthConfig = DepthConfig()) -> jnp.ndarray:
    """The image (N, *cfg.size) of a render raw (N, H, W): misses far, noise, then the image."""
    return image(add_noise(key, fill_misses(raw, cfg), cfg), cfg)


def observe(stream: DepthStream, t: jnp.ndarray) -> jnp.ndarray:
    """(N, h, w): per world the newest frame taken at least its latency before t (N,); the
    oldest kept frame when none is that old (the first frames of an episode)."""
    old_enough = stream.time <= (t - stream.latency)[:, None] + 1e-6
    k = stream.frames.shape[1]
    index = jnp.where(old_enough.any(axis=1), jnp.argmax(old_enough, axis=1), k - 1)
    return jnp.take_along_axis(stream.frames, index[:, None, None, None], axis=1)[:, 0]
