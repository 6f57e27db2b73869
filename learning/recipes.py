"""Named training recipes: the env + PPO + network configs of pre-training and fine-tuning.

The CLI records the recipe arguments in the run's config.json; `--resume` rebuilds the same
configs from them, so a resumed run is the run that was started.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from learning.networks import NetworkConfig
from learning.ppo import PPOConfig
from learning.train import TrainConfig
from physics.env_config import TASK_OBSTACLES, CommandRanges, CurriculumConfig, DomainRandomization, EnvConfig
from physics.rewards import RewardScales
from physics.scene import SceneConfig
from physics.sim import ScanConfig
from physics.terrain import ObstacleRanges


@dataclasses.dataclass(frozen=True)
class Recipe:
    """The knobs a user turns; everything else has a documented default in its config."""

    task: str = "walk"
    robot: str = "lite3"
    layout: Literal["flat", "rough", "parkour"] = "rough"
    nworld: int = 4096
    iterations: int = 1500
    dr: Literal["spatial", "temporal", "none"] = "spatial"
    xi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # the design when dr == none
    gamma: float = 0.98
    unroll: int = 24
    network: Literal["mlp", "gru"] = "mlp"
    actor_design: bool = False  # the actor observes xi too (seed 000's state includes the structure)
    seed: int = 0
    checkpoint_every: int = 25
    hardest: bool = False  # every world at the hardest curriculum level (fine-tuning)
    scan_forward: float = 1.2  # m, height-scan range ahead of the base
    episode_s: float | None = None  # None: 20 s walking, 8 s on an obstacle track
    obstacle_size: float | None = None  # m: one gap width / box height for every world; None: by level
    device: str = "cpu"
    nshards: int | None = None

    def validate(self) -> "Recipe":
        if self.task not in TASK_OBSTACLES:
            raise KeyError(f"unknown task {self.task!r}; known tasks: {sorted(TASK_OBSTACLES)}")
        if self.task != "walk" and self.layout != "parkour":
            return dataclasses.replace(self, layout="parkour")
        return self


# Obstacle tasks (seed 000 / Extreme Parkour): track the waypoint beyond the obstacle at the
# commanded speed and face it, stay off edges; the walking set minus velocity tracking. No alive
# bonus and a small fall penalty: with the walking set's (alive 1, fall -1) the walking policy
# learned within 40 iterations to stop at the gap edge (measured: 0% success at 0.275 m, down
# from 22%), since standing paid more than a jump that succeeds one time in five.
PARKOUR_REWARDS = RewardScales(
    tracking_lin_vel=0.0,
    tracking_ang_vel=0.0,
    tracking_goal_vel=1.5,
    tracking_yaw=0.5,
    lin_vel_z=-1.0,
    feet_edge=-1.0,
    feet_air_time=0.0,
    action_rate=-0.05,
    alive=0.0,
    termination=-10.0,
)
PARKOUR_COMMANDS = CommandRanges(vx=(0.8, 1.5), vy=(0.0, 0.0), yaw=(0.0, 0.0))


def env_config(r: Recipe) -> EnvConfig:
    r = r.validate()
    levels = 5 if r.task == "walk" else 9  # walk: flat + 4 heightfields; gaps 0.1-0.8 m in 8.75 cm steps
    curriculum = CurriculumConfig(enabled=not r.hardest, levels=levels, init_max_level=0 if r.task == "walk" else levels // 2)
    return EnvConfig(
        task=r.task,
        robot=r.robot,
        scene=SceneConfig(layout=r.layout),
        nworld=r.nworld,
        episode_s=r.episode_s or (20.0 if r.task == "walk" else 8.0),
        commands=CommandRanges() if r.task == "walk" else PARKOUR_COMMANDS,
        rewards=RewardScales() if r.task == "walk" else PARKOUR_REWARDS,
        dr=DomainRandomization(mode=r.dr, fixed_xi=tuple(r.xi)),
        curriculum=curriculum,
        difficulty=1.0 if r.hardest else None,
        obstacles=ObstacleRanges() if r.obstacle_size is None else ObstacleRanges().fixed(r.obstacle_size),
        scan=ScanConfig(x_max=r.scan_forward),
        device=r.device,
        nshards=r.nshards,
        seed=r.seed,
    )


def train_config(r: Recipe) -> TrainConfig:
    gru = r.network == "gru"
    net = NetworkConfig(gru_size=128 if gru else 0, actor_hidden=(128, 64) if gru else (256, 128, 64),
                        actor_obs=("proprio", "height_scan") + (("design",) if r.actor_design else ()))
    return TrainConfig(
        iterations=r.iterations,
        checkpoint_every=r.checkpoint_every,
        seed=r.seed,
        ppo=PPOConfig(gamma=r.gamma, unroll=r.unroll),
        network=net,
    )
