"""Terrain: heightfield generators and per-world obstacle parameters.

Obstacles (seed 000/001 and Extreme Parkour's terrain.py) are a FIXED geom layout whose sizes and
positions change per world; a difficulty d in [0, 1] maps to obstacle size. Rough ground comes
from shared heightfields (fractal noise of seed 003, hills and steps of seed 002).
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np


class Obstacle(enum.IntEnum):
    """What stands on the track of one world (one kind per world)."""

    FLAT = 0
    GAP = 1  # long jump / leap: a missing stretch of floor
    BOX = 2  # high jump / climb: a platform to get onto
    BAR = 3  # crawl: an overhead bar
    SLIT = 4  # tilt: a narrow passage between two walls
    STAIRS = 5


@dataclasses.dataclass(frozen=True)
class ObstacleRanges:
    """size = low + (high - low) * d. Defaults: Extreme Parkour gap 0.1 + 0.7 d, box 0.1 + 0.5 d,
    Robot Parkour Learning crawl 0.25-0.5 m (lower is harder) and tilt 0.24-0.40 m; Lite3's legs
    stand 0.35 m wide (A1's ~0.30), so its slit runs 0.48 -> 0.26 m."""

    gap: tuple[float, float] = (0.1, 0.8)
    box: tuple[float, float] = (0.1, 0.6)
    bar: tuple[float, float] = (0.45, 0.22)  # clearance under the bar
    slit: tuple[float, float] = (0.48, 0.26)
    stairs: tuple[float, float] = (0.03, 0.15)  # step rise

    def fixed(self, size: float) -> "ObstacleRanges":
        """Every obstacle kind at this one size (m), whatever the difficulty."""
        return ObstacleRanges(**{f.name: (size, size) for f in dataclasses.fields(self)})


# the ObstacleRanges field of each sized obstacle kind (FLAT has none)
RANGE_FIELDS = {Obstacle.GAP: "gap", Obstacle.BOX: "box", Obstacle.BAR: "bar", Obstacle.SLIT: "slit", Obstacle.STAIRS: "stairs"}


def obstacle_size(kind: np.ndarray, difficulty: np.ndarray, ranges: ObstacleRanges = ObstacleRanges()) -> np.ndarray:
    """Obstacle size in metres for each world, shape like `kind`; 0 for FLAT."""
    kind = np.asarray(kind)
    d = np.clip(np.asarray(difficulty, dtype=float), 0.0, 1.0)
    size = np.zeros(np.broadcast(kind, d).shape)
    for k, name in RANGE_FIELDS.items():
        lo, hi = getattr(ranges, name)
        size = np.where(kind == k, lo + (hi - lo) * d, size)
    return size


@dataclasses.dataclass(frozen=True)
class TerrainParams:
    """Per-world terrain, arrays of shape (N,). `rough` indexes SceneConfig.heightfields (-1: none)."""

    obstacle: np.ndarray  # int, Obstacle
    size: np.ndarray  # m, see obstacle_size
    start: np.ndarray  # m, distance from the spawn point to the obstacle's near edge
    rough: np.ndarray  # int

    @staticmethod
    def flat(n: int) -> "TerrainParams":
        return TerrainParams(np.zeros(n, int), np.zeros(n), np.full(n, 2.0), np.full(n, -1, int))

    def __len__(self) -> int:
        return len(self.obstacle)

    def take(self, idx) -> "TerrainParams":
        return TerrainParams(*(np.asarray(getattr(self, f.name))[idx] for f in dataclasses.fields(self)))

    def row(self, i: int) -> dict:
        return {f.name: np.asarray(getattr(self, f.name))[i].item() for f in dataclasses.fields(self)}


# ---------------------------------------------------------------------------------------------
# Heightfields, values in [0, 1] (MuJoCo scales them by the hfield's elevation size).


def fractal_noise(n: int, seed: int, octaves: int = 5, persistence: float = 0.5, base_cells: int = 4) -> np.ndarray:
    """Value-noise fBm (seed 003's fractal terrain): sum of bilinearly upsampled random grids,
    octave k with 2^k base_cells cells and amplitude persistence^k. Returns (n, n) in [0, 1]."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, n))
    for k in range(octaves):
        cells = base_cells * 2**k
        grid = rng.uniform(size=(cells + 1, cells + 1))
        out += persistence**k * _bilinear(grid, n)
    return _unit(out)


def hills(n: int, seed: int, count: int = 12, width: float = 0.12) -> np.ndarray:
    """Smooth Gaussian hills (seed 002), widths as a fraction of the field."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 1, n)
    xx, yy = np.meshgrid(x, x, indexing="ij")
    out = np.zeros((n, n))
    for cx, cy, h in rng.uniform(size=(count, 3)):
        out += (0.5 + 0.5 * h) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * width**2))
    return _unit(out)


def steps(n: int, seed: int, cell: int = 8) -> np.ndarray:
    """Random square steps (seed 002): piecewise-constant blocks of `cell` samples."""
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(size=(n // cell + 1, n // cell + 1))
    return _unit(np.kron(blocks, np.ones((cell, cell)))[:n, :n])


HEIGHTFIELDS = {"fractal": fractal_noise, "hills": hills, "steps": steps}


def _bilinear(grid: np.ndarray, n: int) -> np.ndarray:
    cells = grid.shape[0] - 1
    t = np.linspace(0, cells, n)
    i = np.minimum(t.astype(int), cells - 1)
    f = t - i
    rows = grid[i] * (1 - f)[:, None] + grid[i + 1] * f[:, None]
    return rows[:, i] * (1 - f)[None, :] + rows[:, i + 1] * f[None, :]


def _unit(a: np.ndarray) -> np.ndarray:
    lo, hi = a.min(), a.max()
    return (a - lo) / (hi - lo) if hi > lo else np.zeros_like(a)
