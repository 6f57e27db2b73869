"""The design space: xi = [front thigh, front shank, hind thigh, hind shank] in a box (or
modular-leg genes in one, ModularSpace)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from physics.robot import XI_HIGH, XI_LOW, XI_NAMES, DesignError


@dataclasses.dataclass(frozen=True)
class DesignSpace:
    """A box of design vectors in which the optimisers work in the unit cube. By default seed
    000's xi in [0.6, 1.4]^4; ModularSpace is the same box over modular-leg genes."""

    low: tuple[float, ...] = (XI_LOW,) * 4
    high: tuple[float, ...] = (XI_HIGH,) * 4
    names: tuple[str, ...] = XI_NAMES  # one per entry, for messages
    within: tuple[float, float] | None = (XI_LOW, XI_HIGH)  # every bound must lie in it; None: any
    # the reference design a search evaluates beside its own (design.search): the nominal robot
    default: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self):
        lo, hi = np.asarray(self.low, float), np.asarray(self.high, float)
        if lo.shape != (len(self.names),) or hi.shape != lo.shape:
            raise DesignError(f"bounds need {len(self.names)} entries {tuple(self.names)}")
        for name, a, b in zip(self.names, lo, hi):
            if not a < b:
                raise DesignError(f"inverted bounds for {name}: low {a:g} >= high {b:g}")
            if self.within is not None and (a < self.within[0] - 1e-9 or b > self.within[1] + 1e-9):
                raise DesignError(f"bounds for {name} [{a:g}, {b:g}] leave [{self.within[0]}, {self.within[1]}]")
        if len(self.default) != len(self.names):
            raise DesignError(f"the default design needs {len(self.names)} entries, got {len(self.default)}")

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def bounds(self) -> np.ndarray:
        """(2, D): low, high."""
        return np.array([self.low, self.high], float)

    def to_unit(self, xi) -> np.ndarray:
        lo, hi = self.bounds
        return (np.asarray(xi, float) - lo) / (hi - lo)

    def from_unit(self, u) -> np.ndarray:
        lo, hi = self.bounds
        return lo + np.clip(np.asarray(u, float), 0.0, 1.0) * (hi - lo)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.from_unit(rng.uniform(size=(n, self.dim)))

    def grid(self, k: int) -> np.ndarray:
        """(k^D, D) full-factorial grid, corners included (seed 000 Fig. 3: k = 3, 81 designs)."""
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


@dataclasses.dataclass(frozen=True)
class ModularSpace(DesignSpace):
    """Modular-leg genes (physics.modular) as a DesignSpace: a flat (3N,) chromosome for every leg
    (seed 003's chromosome of one leg), or (6N,) front then hind with `separate`; `genes` gives a
    vector in validate_genes' layout. Its default is the base robot's legs (default_genes)."""

    within: tuple[float, float] | None = None  # the genes' own bounds (physics.modular.gene_bounds)
    separate: bool = False

    @staticmethod
    def of(robot, cfg=None, separate: bool = False) -> ModularSpace:
        """The space of `robot` (a physics.robot.Quadruped) under a physics.modular.ModularConfig;
        shared genes must fit the front and the hind bounds both."""
        from physics.modular import PAIRS, ModularConfig, default_genes, gene_bounds, gene_names

        cfg = cfg or ModularConfig()
        low, high = gene_bounds(robot, cfg)  # (2, 3N) each
        names = gene_names(cfg.n_segments)
        default = default_genes(robot, cfg)
        if separate:
            names = [f"{pair} {g}" for pair in PAIRS for g in names]
        else:
            low, high = low.max(axis=0), high.min(axis=0)
            if not np.allclose(default[0], default[1]):
                raise DesignError("the base robot's front and hind legs differ, so one chromosome for every leg "
                                  "cannot hold its default legs; search the front and hind genes separately")
            default = default[0]
        return ModularSpace(tuple(low.ravel().tolist()), tuple(high.ravel().tolist()), tuple(names),
                            default=tuple(default.ravel().tolist()), separate=separate)

    def genes(self, vector) -> np.ndarray:
        """(2, 3N) front and hind genes (physics.modular.validate_genes' layout) of a (D,) vector."""
        v = np.asarray(vector, float)
        if v.shape != (self.dim,):
            raise DesignError(f"a vector of this modular space has {self.dim} entries, got shape {v.shape}")
        return v.reshape(2, -1) if self.separate else np.stack([v, v])
