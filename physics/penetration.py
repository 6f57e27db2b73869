"""Soft dynamics (Robot Parkour Learning, seed 001): how deep the robot is inside its obstacle.

In the soft stage the obstacles do not collide (scene.SceneConfig.soft) and the policy pays
instead for every sample point of its trunk, thighs and shanks that is inside one:
  penetrate_depth  = sum_p d_p (|v_p| + 1e-3),   penetrate_volume = sum_p 1[p inside] (|v_p| + 1e-3)
with d_p the analytic depth per obstacle kind, as the reference's barrier_track (climb: below the
box top over the box; crawl: above the bar's underside under the bar; tilt: beyond the slit's
half width between the walls; leap: below LEAP_CLEARANCE over the gap). The points are grids
inside the links' collision shapes in the link frames, stretched with the design like the links.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from physics.robot import LEGS, Quadruped, _foot_joint
from physics.scene import BAR_LENGTH, PLATFORM_LENGTH, SLIT_LENGTH
from physics.terrain import Obstacle

LEAP_CLEARANCE = 0.12  # m: points over a gap lower than this are "in" it (the reference's leap height)
NLINKS = 9  # base, thighs FL FR HL HR, shanks FL FR HL HR (mjcf.ModelIndex.contact_bodies[4:])
# The reference samples 2,909 points on an A1 (base 17x5x5, each thigh 27x5x4, each calf 9x3x3)
# and its scales (-1e-2) are for sums over them; each point here weighs its link's reference count
# over its own, so the sums, and the scales and thresholds, carry over whatever grid is used.
REFERENCE_LINK_POINTS = (425,) + (540,) * 4 + (81,) * 4
REFERENCE_POINTS = sum(REFERENCE_LINK_POINTS)


@struct.dataclass
class BodyPoints:
    """Sample points of the nominal robot, P in all, grouped by link (P = 0: not computed)."""

    local: jnp.ndarray  # (P, 3) in the frame of their link, link 0's first
    axis: jnp.ndarray  # (NLINKS, 3) unit segment axis the design stretches (link frame); 0 on the base
    scale: jnp.ndarray  # (NLINKS,) int: the xi entry that stretches the link; -1 on the base
    weight: jnp.ndarray  # (P,) REFERENCE_LINK_POINTS of its link / points of its link here
    counts: tuple[int, ...] = struct.field(pytree_node=False, default=())  # points per link

    def __len__(self) -> int:
        return sum(self.counts)

    @property
    def link(self) -> np.ndarray:
        """(P,) the link of each point."""
        return np.repeat(np.arange(len(self.counts)), self.counts)

    @staticmethod
    def none() -> "BodyPoints":
        return BodyPoints(jnp.zeros((0, 3)), jnp.zeros((0, 3)), jnp.zeros(0, jnp.int32), jnp.zeros(0), ())


def _shape_grid(shape, along: int, across: int) -> np.ndarray:
    """(K, 3) points inside one collision shape, in its link's frame."""
    if shape.kind == "box":
        half = np.asarray(shape.size) / 2
        counts = [across] * 3
        counts[int(np.argmax(half))] = along
        axes = [np.linspace(-0.8, 0.8, c) * h for c, h in zip(counts, half)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    elif shape.kind == "capsule":
        r, length = shape.size
        z = np.linspace(-1.0, 1.0, along) * (length / 2 + 0.5 * r)
        ring = np.array([[0, 0], [0.6 * r, 0], [-0.6 * r, 0], [0, 0.6 * r], [0, -0.6 * r]])
        grid = np.array([[x, y, zz] for zz in z for x, y in ring])
    else:  # sphere
        grid = np.zeros((1, 3))
    return shape.pos + grid @ shape.rot.T


def body_points(robot: Quadruped, along: int = 7, across: int = 3) -> BodyPoints:
    """Grids inside the collision shapes of the base, thighs and shanks of the nominal robot."""
    links = [(robot.names.base, np.zeros(3), -1)]
    joints = {j.name: j for j in robot.joints}
    for leg in LEGS:
        ln = robot.names.legs[leg]
        links.append((ln.thigh, joints[ln.knee_joint].pos, 0 if leg[0] == "F" else 2))
    for leg in LEGS:
        ln = robot.names.legs[leg]
        links.append((ln.shank, _foot_joint(robot, ln).pos, 1 if leg[0] == "F" else 3))
    local, axis, scale = [], [], []
    for name, seg, xi_index in links:
        shapes = robot.links[name].shapes
        local.append(np.concatenate([_shape_grid(s, along, across) for s in shapes]) if shapes else np.zeros((0, 3)))
        axis.append(seg / np.linalg.norm(seg) if xi_index >= 0 else np.zeros(3))
        scale.append(xi_index)
    counts = tuple(len(p) for p in local)
    weight = np.concatenate([np.full(c, ref / max(c, 1)) for c, ref in zip(counts, REFERENCE_LINK_POINTS)])
    return BodyPoints(jnp.asarray(np.concatenate(local), jnp.float32), jnp.asarray(np.array(axis), jnp.float32),
                      jnp.asarray(scale, jnp.int32), jnp.asarray(weight, jnp.float32), counts)


def world_points(points: BodyPoints, xi, link_pos, link_quat) -> jnp.ndarray:
    """(N, P, 3) world positions. xi (N, 4); link_pos (N, NLINKS, 3), link_quat (N, NLINKS, 4) (w, x, y, z).
    One small matrix product per link (its points share a frame and a stretch)."""
    rot = _matrix(link_quat)  # (N, L, 3, 3)
    out, lo = [], 0
    for k, count in enumerate(points.counts):
        local, u = points.local[lo : lo + count], points.axis[k]
        lo += count
        s = jnp.where(points.scale[k] >= 0, xi[:, jnp.maximum(points.scale[k], 0)], 1.0)  # (N,)
        along = (local @ u)[None, :, None] * u  # (1, K, 3): the component the design stretches
        stretched = local[None] + (s - 1.0)[:, None, None] * along  # robot._stretch
        out.append(link_pos[:, k, None, :] + jnp.einsum("nij,nkj->nki", rot[:, k], stretched))
    return jnp.concatenate(out, axis=1)


def _matrix(q):
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (w, x, y, z)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def extent(kind, size, platform_length: float = PLATFORM_LENGTH) -> jnp.ndarray:
    """(N,) length (m) along the track of each world's obstacle: a gap its width, the box, bar and
    walls their scene lengths; 0 on flat ground."""
    out = jnp.where(kind == int(Obstacle.GAP), size, 0.0)
    out = jnp.where(kind == int(Obstacle.BOX), platform_length, out)
    out = jnp.where(kind == int(Obstacle.BAR), BAR_LENGTH, out)
    return jnp.where(kind == int(Obstacle.SLIT), SLIT_LENGTH, out)


def passed_depth(kind, start, size, rel, platform_length: float = PLATFORM_LENGTH) -> jnp.ndarray:
    """(N,) how far (m) into its obstacle the furthest sample point has got, at most the
    obstacle's extent: the reference's curriculum divides an episode's penetration by it, so the
    thresholds are per metre of obstacle passed. rel (N, P, 3) as in `depth`."""
    furthest = rel[..., 0].max(axis=1) if rel.shape[1] else jnp.zeros_like(start)
    return jnp.clip(furthest - start, 0.0, extent(kind, size, platform_length))


def depth(kind, start, size, rel, platform_length: float = PLATFORM_LENGTH) -> jnp.ndarray:
    """(N, P) depth (m, >= 0; 0 outside) of points inside their world's obstacle.

    kind, start, size: (N,) the obstacle (start: its near edge, m along the track from the spawn).
    rel: (N, P, 3) points relative to the spawn (x along the track, y across, z world height).
    """
    x = rel[..., 0] - start[:, None]
    y, z = rel[..., 1], rel[..., 2]
    size_ = size[:, None]
    k = kind[:, None]
    over = (x >= 0.0) & (x <= extent(kind, size, platform_length)[:, None])
    gap = jnp.where(over & (z < LEAP_CLEARANCE), LEAP_CLEARANCE - z, 0.0)
    box = jnp.where(over & (z < size_), size_ - z, 0.0)
    bar = jnp.where(over & (z > size_), z - size_, 0.0)
    slit = jnp.where(over & (jnp.abs(y) > size_ / 2), jnp.abs(y) - size_ / 2, 0.0)
    out = jnp.where(k == int(Obstacle.GAP), gap, 0.0)
    out = jnp.where(k == int(Obstacle.BOX), box, out)
    out = jnp.where(k == int(Obstacle.BAR), bar, out)
    return jnp.where(k == int(Obstacle.SLIT), slit, out)


def penalties(d, points_now, points_before, dt: float, weight) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(depth, volume) terms (N,), weighted sums over the points (weight (P,): BodyPoints.weight).
    d (N, P) from `depth`; the point speeds are finite differences over the policy step (the
    reference uses the rigid-body velocity of the point; the same to first order)."""
    speed = (jnp.linalg.norm(points_now - points_before, axis=-1) / dt + 1e-3) * weight
    return jnp.sum(d * speed, 1), jnp.sum((d > 0.0) * speed, 1)
