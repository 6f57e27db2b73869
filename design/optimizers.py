"""Design optimisers. Each is a pure `suggest(history) -> xi`: the next design from the designs
and fitnesses evaluated so far, seeded by (seed, number evaluated), so a resumed search asks
for exactly what the killed one would have asked for next.

GP-BO: BoTorch's SingleTaskGP on gpytorch (Matern-5/2 kernel with one lengthscale per input,
learned Gaussian noise, inputs normalised to the unit cube, outcomes standardised), marginal
likelihood fitted each step, log expected improvement maximised by multi-start L-BFGS.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Protocol

import numpy as np

from design.space import DesignSpace


class Optimizer(Protocol):
    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class RandomSearch:
    space: DesignSpace
    seed: int = 0

    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        rng = np.random.default_rng([self.seed, len(xs)])
        return self.space.sample(rng, 1)[0]


@dataclasses.dataclass(frozen=True)
class GridSearch:
    """Walks a k^4 grid in a seeded random order (so a short budget still spreads out)."""

    space: DesignSpace
    levels: int = 3
    seed: int = 0

    def suggest(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        grid = self.space.grid(self.levels)
        order = np.random.default_rng(self.seed).permutation(len(grid))
        return grid[order[len(xs) % len(grid)]]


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
            from scipy.stats import qmc

            points = qmc.Sobol(4, scramble=True, seed=self.seed).random(8)[: self.initial]  # 8: a power of 2
            return self.space.from_unit(points[len(xs)])
        torch.manual_seed(self.seed * 1000 + len(xs))
        model = fit_gp(self.space.to_unit(xs), np.asarray(ys, float))
        if self.acquisition == "logei":
            acq = LogExpectedImprovement(model, best_f=torch.as_tensor(np.max(ys), dtype=torch.float64))
        else:
            acq = UpperConfidenceBound(model, beta=self.ucb_beta)
        bounds = torch.tensor([[0.0] * 4, [1.0] * 4], dtype=torch.float64)
        best, _ = optimize_acqf(acq, bounds=bounds, q=1, num_restarts=self.restarts, raw_samples=self.raw_samples,
                                options={"seed": self.seed * 1000 + len(xs)})
        return self.space.from_unit(best.detach().numpy()[0])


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
        """(population, 4) designs of generation g (needs the g * population evaluated before it)."""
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
