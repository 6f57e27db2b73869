"""The evaluation condition: what every scored episode set is measured under.

One definition shared by `cli eval` (eval.rollout), the size tables (eval.jump), the search's
fitness and its fresh-episode re-measurements (design.fitness): the commanded speed, the episode
length, whether friction and added mass are randomised, the obstacle's size and where it
starts, the walking ground. The design (leg scales xi, or a modular-leg policy's genes) and the
number of episodes are passed beside it. The env config of a condition is built in one place,
`learning.recipes.condition_env`; every result JSON states the condition it was measured under
(`"condition"`: `learning.recipes.stated_condition`, the condition with its defaults resolved and
the command ranges it gave).

This module imports nothing heavy, so the CLI reads its defaults at start-up.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from physics.engines import ENGINES


# keys added later, and their defaults (stated only when set: see EvalCondition.to_dict)
SINCE_SIM2SIM = {"engine": "warp", "friction": None, "latency_s": 0.0, "terrain_noise_m": 0.0, "terrain": None}


class ConditionError(ValueError):
    """A condition that cannot be measured (bad speed, size, length or start): a user error."""


@dataclasses.dataclass(frozen=True)
class EvalCondition:
    """What an evaluation's episodes are measured under. Fine-tuning may train with its own
    commands and randomisation; the episodes that score a policy use this."""

    command_vx: float | None = 0.8  # m/s, one forward command for every world (vy = yaw = 0); None: the training ranges
    episode_s: float | None = None  # s; None: the recipe's (20 s walking, 8 s on an obstacle track; a skill's own)
    friction_dr: bool = False  # friction drawn from the training range (DomainRandomization.friction); off: nominal
    mass_dr: bool = False  # added base mass drawn from the training range; off: none
    obstacle_size: float | None = None  # m, gap width / box height of every world; None: the hardest training level
    obstacle_start: tuple[float, float] | None = None  # m ahead of the spawn, uniform; None: the env's default
    layout: Literal["flat", "rough", "parkour"] | None = None  # walking ground; None: the recipe's (obstacles: parkour)
    engine: str = "warp"  # physics.engines.ENGINES: the training simulator, or native MuJoCo (sim2sim)
    # shift conditions (seed 001 5.1): every world's friction multiplier (None: nominal, or the
    # training range with friction_dr), and an actuation latency (s, a multiple of 5 ms)
    friction: float | None = None
    latency_s: float = 0.0
    terrain_noise_m: float = 0.0  # parkour: undulations of this height on the floor (scene.SceneConfig.floor_noise)
    # walking tasks (walk, run): the ground every world walks on, "flat" or the rough layout's
    # heightfields of one generator (seed 003: "fractal"), worlds spread over them
    # (physics.env_config.ground_levels); its fine-tune trains there too. None: the hardest level
    terrain: str | None = None

    def validate(self) -> "EvalCondition":
        if self.command_vx is not None and not (math.isfinite(self.command_vx) and 0.0 <= self.command_vx <= 3.0):
            raise ConditionError(f"command speed must be in [0, 3] m/s, got {self.command_vx}")
        if self.episode_s is not None and not 0.0 < self.episode_s <= 120.0:
            raise ConditionError(f"episode length must be in (0, 120] s, got {self.episode_s}")
        if self.obstacle_size is not None and not 0.0 < self.obstacle_size <= 1.5:
            raise ConditionError(f"obstacle size must be in (0, 1.5] m, got {self.obstacle_size}")
        if self.friction is not None and not (math.isfinite(self.friction) and 0.0 < self.friction <= 3.0):
            raise ConditionError(f"friction multiplier must be in (0, 3], got {self.friction}")
        if self.friction is not None and self.friction_dr:
            raise ConditionError("a fixed friction and friction randomisation exclude each other")
        if not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 0.5) or abs(self.latency_s / 0.005 - round(self.latency_s / 0.005)) > 1e-6:
            raise ConditionError(f"latency must be a multiple of 0.005 s in [0, 0.5], got {self.latency_s}")
        if not (math.isfinite(self.terrain_noise_m) and 0.0 <= self.terrain_noise_m <= 0.1):
            raise ConditionError(f"terrain noise must be in [0, 0.1] m, got {self.terrain_noise_m}")
        if self.terrain is not None and (not isinstance(self.terrain, str) or not self.terrain):
            raise ConditionError(f"terrain must be a ground's name ('flat', 'fractal', ...), got {self.terrain!r}")
        if self.engine not in ENGINES:
            raise ConditionError(f"unknown engine {self.engine!r}; known: {', '.join(ENGINES)}")
        if self.obstacle_start is not None:
            low, high = self.obstacle_start
            if not 0.0 <= low <= high:
                raise ConditionError(f"obstacle start must be 0 <= low <= high m, got {self.obstacle_start}")
        return self

    def to_dict(self) -> dict:
        """JSON form, as result files and the search record state it."""
        d = dataclasses.asdict(self)
        d["obstacle_start"] = list(self.obstacle_start) if self.obstacle_start is not None else None
        # stated only when set: records from before these keys (searches to resume, their
        # fresh-measurement caches) state the same condition as today's defaults
        for key, default in SINCE_SIM2SIM.items():
            if d[key] == default:
                del d[key]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "EvalCondition":
        """From to_dict() or a stated condition (its extra keys, e.g. the command ranges, dropped)."""
        known = {f.name for f in dataclasses.fields(cls)}
        start = d.get("obstacle_start")
        return cls(**{**{k: v for k, v in d.items() if k in known}, "obstacle_start": tuple(start) if start is not None else None})


# The co-design search's scoring condition (design.run.SearchConfig's default; `cli search`'s
# flags start from it): the 0.6 m gap of the co-design target under the fine-tune's own
# training commands (0.8-1.5 m/s) and friction / added-mass randomisation. Why: (1) seed 000's
# fitness is the mean return of the fine-tuned robots in the env they were fine-tuned in, and a
# design is then scored on the range of speeds and grounds its policy is trained for, not on one
# of them; (2) that env is the fine-tune's, so scoring reuses it: a separate scoring env costs
# ~10-15 s per design to build and compile here, ~5 min over the 21 fine-tunes of the main job,
# which would take it past 30 min. `cli eval --table` measures at a fixed 0.8 m/s without
# randomisation (EvalCondition()); `cli search --command 0.8 --no-friction-dr --no-mass-dr`
# scores under that condition instead, at that cost.
CODESIGN_CONDITION = EvalCondition(command_vx=None, friction_dr=True, mass_dr=True, obstacle_size=0.6)
