"""A cheap pure-JAX task with the physics.env interface, for tests of the learning code.

Point mass on a line: observe (position error, velocity), act with a force, reward
exp(-4 err^2) - 0.01 a^2 per step. The initial policy scores about 0.4 per step, a learned
one about 0.9. Episodes last `horizon` steps (a time-out, `truncated`).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ToyState:
    key: jnp.ndarray
    pos: jnp.ndarray
    vel: jnp.ndarray
    target: jnp.ndarray
    step: jnp.ndarray
    reward: jnp.ndarray
    done: jnp.ndarray
    truncated: jnp.ndarray
    terms: dict
    episode_return: jnp.ndarray
    last_return: jnp.ndarray
    last_length: jnp.ndarray
    cut: jnp.ndarray  # the episode began part-way (a staggered start, as physics.env's)


@dataclasses.dataclass(frozen=True)
class PointMassEnv:
    nworld: int = 64
    horizon: int = 50
    dt: float = 0.1
    obs_dims = {"proprio": 2, "privileged": 1}

    def _fresh(self, key, n):
        k1, k2 = jax.random.split(key)
        return jax.random.uniform(k1, (n,), minval=-1, maxval=1), jax.random.uniform(k2, (n,), minval=-1, maxval=1)

    def reset(self, key, levels=None, stagger=False) -> ToyState:
        """stagger: first episodes start part-way into their horizon (physics.env.BatchedEnv.reset)."""
        step = (jax.random.randint(jax.random.fold_in(key, 1), (self.nworld,), 0, self.horizon) if stagger
                else jnp.zeros(self.nworld, jnp.int32))
        key, sub = jax.random.split(key)
        pos, target = self._fresh(sub, self.nworld)
        z = jnp.zeros(self.nworld)
        return ToyState(key, pos, z, target, step, z, jnp.zeros(self.nworld, bool),
                        jnp.zeros(self.nworld, bool), {"track": z, "effort": z}, z, z, jnp.zeros(self.nworld, jnp.int32),
                        step > 0)

    @functools.partial(jax.jit, static_argnums=0)
    def step(self, s: ToyState, action) -> ToyState:
        force = jnp.clip(action[:, 0], -3, 3)
        vel = 0.9 * s.vel + self.dt * force
        pos = s.pos + self.dt * vel
        track = jnp.exp(-((pos - s.target) ** 2) * 4)
        effort = -0.01 * force**2
        reward = track + effort
        step = s.step + 1
        done = step >= self.horizon
        ret = s.episode_return + reward
        key, sub = jax.random.split(s.key)
        new_pos, new_target = self._fresh(sub, self.nworld)
        return s.replace(
            key=key,
            pos=jnp.where(done, new_pos, pos),
            vel=jnp.where(done, 0.0, vel),
            target=jnp.where(done, new_target, s.target),
            step=jnp.where(done, 0, step),
            reward=reward,
            done=done,
            truncated=done,
            terms={"track": track, "effort": effort},
            episode_return=jnp.where(done, 0.0, ret),
            last_return=jnp.where(done, ret, s.last_return),
            last_length=jnp.where(done, step, s.last_length),
            cut=s.cut & (s.step > 0),  # held to the episode's end, dropped once the next one starts
        )

    def close(self) -> None:  # nothing to release (physics.env's BatchedEnv owns worker processes)
        pass

    def snapshot(self, s: ToyState) -> ToyState:
        """The whole env state is the pytree: saved as it is with a checkpoint."""
        return s

    def restore(self, s: ToyState) -> ToyState:
        return s

    def observe(self, s: ToyState) -> dict:
        return {"proprio": jnp.stack([s.target - s.pos, s.vel], 1), "privileged": s.target[:, None]}


@dataclasses.dataclass(frozen=True)
class HiddenGoalEnv(PointMassEnv):
    """The point mass with a goal per design that the actor does not see (the critic does, as
    `privileged`): world i goes to goals[i % len(goals)], found only through the reward. A 1-D
    version of MAML's 2-D navigation: one policy cannot serve all goals, one adaptation step on
    a goal's data can. `of_designs` maps learning.meta's leg-scale designs to goals."""

    goals: tuple[float, ...] = (0.0,)
    obs_dims = {"proprio": 2, "privileged": 1}

    @classmethod
    def of_designs(cls, designs, nworld: int = 64, horizon: int = 50) -> "HiddenGoalEnv":
        return cls(nworld=nworld, horizon=horizon, goals=tuple(2.5 * (float(d[0]) - 1.0) for d in designs))

    def _fresh(self, key, n):
        goals = jnp.asarray(self.goals, jnp.float32)[jnp.arange(n) % len(self.goals)]
        return jax.random.uniform(key, (n,), minval=-1, maxval=1), goals

    def observe(self, s: ToyState) -> dict:
        return {"proprio": jnp.stack([s.pos, s.vel], 1), "privileged": s.target[:, None]}
