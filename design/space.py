"""The design space: xi = [front thigh, front shank, hind thigh, hind shank] in a box."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from physics.robot import XI_HIGH, XI_LOW, XI_NAMES, DesignError


@dataclasses.dataclass(frozen=True)
class DesignSpace:
    low: tuple[float, float, float, float] = (XI_LOW,) * 4
    high: tuple[float, float, float, float] = (XI_HIGH,) * 4

    def __post_init__(self):
        lo, hi = np.asarray(self.low, float), np.asarray(self.high, float)
        if lo.shape != (4,) or hi.shape != (4,):
            raise DesignError(f"bounds need 4 entries {XI_NAMES}")
        for name, a, b in zip(XI_NAMES, lo, hi):
            if not a < b:
                raise DesignError(f"inverted bounds for {name}: low {a:g} >= high {b:g}")
            if a < XI_LOW - 1e-9 or b > XI_HIGH + 1e-9:
                raise DesignError(f"bounds for {name} [{a:g}, {b:g}] leave [{XI_LOW}, {XI_HIGH}]")

    @property
    def bounds(self) -> np.ndarray:
        """(2, 4): low, high."""
        return np.array([self.low, self.high], float)

    def to_unit(self, xi) -> np.ndarray:
        lo, hi = self.bounds
        return (np.asarray(xi, float) - lo) / (hi - lo)

    def from_unit(self, u) -> np.ndarray:
        lo, hi = self.bounds
        return lo + np.clip(np.asarray(u, float), 0.0, 1.0) * (hi - lo)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.from_unit(rng.uniform(size=(n, 4)))

    def grid(self, k: int) -> np.ndarray:
        """(k^4, 4) full-factorial grid, corners included (seed 000 Fig. 3: k = 3, 81 designs)."""
        if k < 2:
            raise DesignError(f"grid needs at least 2 levels per axis, got {k}")
        axes = [np.linspace(a, b, k) for a, b in zip(self.low, self.high)]
        return np.array(list(itertools.product(*axes)))


def crural_index(xi, thigh_length=0.200, shank_length=0.210) -> np.ndarray:
    """100 x shank / thigh for the front and hind leg pairs, (..., 2), with the robot's nominal
    segment lengths (m; one for both pairs or (front, hind)). Lite3's defaults: 105 at xi = 1."""
    xi = np.asarray(xi, float)
    thigh, shank = np.broadcast_to(thigh_length, 2), np.broadcast_to(shank_length, 2)
    front = 100.0 * shank[0] * xi[..., 1] / (thigh[0] * xi[..., 0])
    hind = 100.0 * shank[1] * xi[..., 3] / (thigh[1] * xi[..., 2])
    return np.stack([front, hind], axis=-1)


def segment_lengths(robot: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """((front, hind) thigh, (front, hind) shank) nominal lengths (m) of a robot (physics.robots)."""
    from physics.robots import get

    q = get(robot).load()
    return tuple(tuple(q.segment_length(leg, seg) for leg in ("FL", "HL")) for seg in ("thigh", "shank"))
