"""Design optimisers. Each is a pure `suggest(history) -> xi`: the next design from the designs
and fitnesses evaluated so far, seeded by (seed, number evaluated), so a resumed search asks
for exactly what the killed one would have asked for next; and a pure
`suggest_batch(history, q) -> (<= q) xi`, the next round of a parallel search (design.search).
Each works in its DesignSpace's unit cube, of any dimension: the 4 leg scales xi, or a modular
space's genes (design.space.ModularSpace; the grid only where k^D stays small).

GP-BO: BoTorch's SingleTaskGP on gpytorch (Matern-5/2 kernel with one lengthscale per input,
learned Gaussian noise, inputs normalised to the unit cube, outcomes standardised), marginal
likelihood fitted each step, log expected improvement maximised by multi-start L-BFGS; a batch
maximises q-point log noisy expected improvement (qLogNEI) jointly over its q designs.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Protocol

import numpy as np

from design.space import DesignSpace

MIN_UNIT_DISTANCE = 1e-3  # two designs closer than this in the unit cube are one design (0.0008 in xi)
Known = tuple[np.ndarray, np.ndarray]  # (k, D) designs and (k,) fitnesses evaluated outside the search


class Optimizer(Protocol):
    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """(D,) the next design after the searched (n, D) xs with fitnesses (n,) ys (D: the
        space's dimension, 4 leg scales or a modular space's genes)."""
        ...

    def suggest_batch(self, xs: np.ndarray, ys: np.ndarray, q: int, known: Known | None = None) -> np.ndarray:
        """(m, D), 1 <= m <= q: the next round's designs after (xs, ys). m < q only where the
        optimiser's own structure ends a batch early (a GA generation); asking again for m
        gives the same m designs. `known`: evaluations outside the search (the default design),
        data for a model of the fitness; the other optimisers ignore it."""
        ...


@dataclasses.dataclass(frozen=True)
class RandomSearch:
    space: DesignSpace
    seed: int = 0

    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        return self._at(len(xs))

    def suggest_batch(self, xs: np.ndarray, ys: np.ndarray, q: int, known: Known | None = None) -> np.ndarray:
        return np.stack([self._at(len(xs) + k) for k in range(q)])  # the next q sequential suggestions

    def _at(self, n: int) -> np.ndarray:
        return self.space.sample(np.random.default_rng([self.seed, n]), 1)[0]


@dataclasses.dataclass(frozen=True)
class GridSearch:
    """Walks a k^D grid in a seeded random order (so a short budget still spreads out)."""

    space: DesignSpace
    levels: int = 3
    seed: int = 0

    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        return self.suggest_batch(xs, ys, 1)[0]

    def suggest_batch(self, xs: np.ndarray, ys: np.ndarray, q: int, known: Known | None = None) -> np.ndarray:
        grid = self.space.grid(self.levels)
        order = np.random.default_rng(self.seed).permutation(len(grid))
        return grid[order[(len(xs) + np.arange(q)) % len(grid)]]


@dataclasses.dataclass(frozen=True)
class GPBO:
    space: DesignSpace
    seed: int = 0
    initial: int = 5  # Sobol designs before the GP takes over
    acquisition: Literal["logei", "ucb"] = "logei"
    ucb_beta: float = 2.0
    restarts: int = 8
    raw_samples: int = 256

    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        import torch
        from botorch.acquisition import LogExpectedImprovement, UpperConfidenceBound
        from botorch.optim import optimize_acqf

        if len(xs) < self.initial:
            return self.space.from_unit(self._sobol(len(xs) + 1)[len(xs)])
        torch.manual_seed(self.seed * 1000 + len(xs))
        model = fit_gp(self.space.to_unit(xs), np.asarray(ys, float))
        if self.acquisition == "logei":
            acq = LogExpectedImprovement(model, best_f=torch.as_tensor(np.max(ys), dtype=torch.float64))
        else:
            acq = UpperConfidenceBound(model, beta=self.ucb_beta)
        bounds = torch.tensor([[0.0] * self.space.dim, [1.0] * self.space.dim], dtype=torch.float64)
        best, _ = optimize_acqf(acq, bounds=bounds, q=1, num_restarts=self.restarts, raw_samples=self.raw_samples,
                                options={"seed": self.seed * 1000 + len(xs)})
        return self.space.from_unit(best.detach().numpy()[0])

    def suggest_batch(self, xs: np.ndarray, ys: np.ndarray, q: int, known: Known | None = None) -> np.ndarray:
        """A round of q: Sobol designs while fewer than `initial` are searched, then the q-batch
        maximising qLogNEI under a GP of every evaluation (`known`, the default, included);
        a design repeating an evaluated one or a batch-mate is redrawn at random (seeded)."""
        import torch
        from botorch.acquisition import qLogNoisyExpectedImprovement
        from botorch.optim import optimize_acqf

        n = len(xs)
        if n < self.initial:  # the whole round from the Sobol sequence, as the sequential search starts
            return self.space.from_unit(self._sobol(n + q)[n : n + q])
        if known is not None:
            xs, ys = np.concatenate([xs, known[0]]), np.concatenate([ys, known[1]])
        seed = self.seed * 1000 + n
        torch.manual_seed(seed)  # the GP fit's restarts and qLogNEI's quasi-MC base samples
        unit = self.space.to_unit(xs)
        model = fit_gp(unit, np.asarray(ys, float))
        acq = qLogNoisyExpectedImprovement(model, X_baseline=torch.as_tensor(unit, dtype=torch.float64))
        bounds = torch.tensor([[0.0] * self.space.dim, [1.0] * self.space.dim], dtype=torch.float64)
        batch, _ = optimize_acqf(acq, bounds=bounds, q=q, num_restarts=self.restarts, raw_samples=self.raw_samples,
                                 options={"seed": seed})
        return self.space.from_unit(_distinct(batch.detach().numpy(), unit, np.random.default_rng([self.seed, n])))

    def _sobol(self, m: int) -> np.ndarray:
        """(>= m, D) the first points of the seeded scrambled Sobol sequence in the unit cube."""
        from scipy.stats import qmc

        # at least 8, a power of 2 (Sobol's balance): the sequential search's first 8 points
        return qmc.Sobol(self.space.dim, scramble=True, seed=self.seed).random_base2(max(3, int(np.ceil(np.log2(m)))))


@dataclasses.dataclass(frozen=True)
class GeneticAlgorithm:
    """Seed 003's GA in the sequential `suggest` form: generations of `population` designs; the
    first is uniform random, each next one is bred from the previous generation plus the `elite`
    best designs evaluated so far (elitism without re-evaluating them): tournament selection,
    uniform crossover with probability `crossover`, Gaussian mutation of std `mutation` in the
    unit cube (clipped to it). A generation is a pure function of (seed, its index, the history
    before it), so a resumed search breeds the same children."""

    space: DesignSpace
    seed: int = 0
    population: int = 8
    crossover: float = 0.8
    mutation: float = 0.1
    elite: int = 2
    tournament: int = 2

    def generation(self, xs: np.ndarray, ys: np.ndarray, g: int) -> np.ndarray:
        """(population, D) designs of generation g (needs the g * population evaluated before it)."""
        p = self.population
        rng = np.random.default_rng([self.seed, g])
        if g == 0:
            return self.space.sample(rng, p)
        xs, ys = np.asarray(xs, float)[: g * p], np.asarray(ys, float)[: g * p]
        best = np.argsort(-ys, kind="stable")[: self.elite]
        pool_x = np.concatenate([self.space.to_unit(xs[(g - 1) * p :]), self.space.to_unit(xs[best])])
        pool_y = np.concatenate([ys[(g - 1) * p :], ys[best]])

        def pick():
            entrants = rng.integers(0, len(pool_x), self.tournament)
            return pool_x[entrants[np.argmax(pool_y[entrants])]]

        children = []
        for _ in range(p):
            a, b = pick(), pick()
            child = np.where(rng.uniform(size=a.shape) < 0.5, a, b) if rng.uniform() < self.crossover else a.copy()
            children.append(np.clip(child + rng.normal(0.0, self.mutation, size=a.shape), 0.0, 1.0))
        return self.space.from_unit(np.stack(children))

    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        g, k = divmod(len(xs), self.population)
        return self.generation(xs, ys, g)[k]

    def suggest_batch(self, xs: np.ndarray, ys: np.ndarray, q: int, known: Known | None = None) -> np.ndarray:
        """The next q children of the current generation, fewer at its end (the next one needs
        all of it evaluated)."""
        g, k = divmod(len(xs), self.population)
        return self.generation(xs, ys, g)[k : k + q]


def _distinct(batch: np.ndarray, seen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The (q, D) unit-cube batch, where a design closer than MIN_UNIT_DISTANCE to a seen one or
    to an earlier batch-mate is redrawn uniformly (the acquisition's maximum can sit on one
    corner twice)."""
    kept = list(seen)
    out = []
    for u in batch:
        while kept and np.min(np.linalg.norm(np.asarray(kept) - u, axis=1)) < MIN_UNIT_DISTANCE:
            u = rng.uniform(size=u.shape)
        kept.append(u)
        out.append(u)
    return np.stack(out)


def fit_gp(unit_x: np.ndarray, y: np.ndarray):
    """SingleTaskGP (Matern-5/2 ARD, learned noise, standardised outcomes) fitted by marginal likelihood."""
    import torch
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Standardize
    from gpytorch.kernels import MaternKernel, ScaleKernel
    from gpytorch.mlls import ExactMarginalLogLikelihood

    x = torch.as_tensor(unit_x, dtype=torch.float64)  # already normalised to the unit cube
    t = torch.as_tensor(y, dtype=torch.float64).reshape(-1, 1)
    kernel = ScaleKernel(MaternKernel(nu=2.5, ard_num_dims=x.shape[-1]))
    model = SingleTaskGP(x, t, covar_module=kernel, outcome_transform=Standardize(m=1))
    fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
    return model


OPTIMIZERS = {"bo": GPBO, "random": RandomSearch, "grid": GridSearch, "ga": GeneticAlgorithm}


def make(name: str, space: DesignSpace, seed: int, **kw) -> Optimizer:
    if name not in OPTIMIZERS:
        raise KeyError(f"unknown optimizer {name!r}; known: {sorted(OPTIMIZERS)}")
    return OPTIMIZERS[name](space=space, seed=seed, **kw)
