"""Configuration of the batched env: tasks, command ranges, domain randomisation, curriculum."""

from __future__ import annotations

import dataclasses
from typing import Literal

from physics.depth import DepthConfig
from physics import rewards
from physics.ftg import ACTION_DIM as FTG_ACTION_DIM
from physics.ftg import FTGConfig
from physics.mjcf import SimOptions
from physics.modular import ModularConfig
from physics.scene import SceneConfig
from physics.sim import ScanConfig
from physics.terrain import Obstacle, ObstacleRanges

TASK_OBSTACLES = {
    "walk": (Obstacle.FLAT,),
    "long_jump": (Obstacle.GAP,),
    "high_jump": (Obstacle.BOX,),
    "multi": (Obstacle.GAP, Obstacle.BOX),
    "leap": (Obstacle.GAP,),
    "climb": (Obstacle.BOX,),
    "crawl": (Obstacle.BAR,),
    "tilt": (Obstacle.SLIT,),
    "stairs": (Obstacle.STAIRS,),
    "run": (Obstacle.FLAT,),
    # seed 001's distillation track: every skill's obstacle (and flat ground for `run`)
    "parkour": (Obstacle.FLAT, Obstacle.GAP, Obstacle.BOX, Obstacle.BAR, Obstacle.SLIT),
}


def task_layout(task: str) -> str | None:
    """The scene layout a task runs on: obstacle tasks on the parkour track, `run` (seed 001's
    fifth skill: fast forward running, no obstacle) on the rough layout's heightfields; None for
    walk, which runs on any layout."""
    if task == "walk":
        return None
    return "rough" if task == "run" else "parkour"

# what a policy action is (physics.env.BatchedEnv.step): joint-position offsets from the default
# pose, or seed 002's foot trajectory generator (physics.ftg); the action's size
ACTION_DIMS = {"joint": 12, "ftg": FTG_ACTION_DIM}


@dataclasses.dataclass(frozen=True)
class CommandRanges:
    """Uniform ranges of the commands sampled at reset (walk); parkour tasks use vx only."""

    vx: tuple[float, float] = (0.0, 1.0)
    vy: tuple[float, float] = (-0.3, 0.3)
    yaw: tuple[float, float] = (-0.5, 0.5)


@dataclasses.dataclass(frozen=True)
class DomainRandomization:
    """Seed 000 Table 1: spatial (each world its own xi, resampled at reset), temporal (one xi
    for all worlds at a time, redrawn every `temporal_period` policy steps), none (fixed_xi).

    In modular worlds (EnvConfig.modular) the design is the genes (6N,) instead, front then hind:
    spatial and temporal draw every gene uniformly within physics.modular.gene_bounds (xi_low and
    xi_high do not apply; ModularConfig bounds the genes), none takes fixed_genes (default: the
    base robot's legs), and `designs` hold genes."""

    mode: Literal["spatial", "temporal", "none"] = "spatial"
    # temporal: every `temporal_period` policy steps all worlds take a new shared design; the
    # change ends every episode as a time-out (done and truncated: GAE bootstraps, the GRU
    # resets, the episode counts in the metrics, the curriculum does not demote for it)
    xi_low: float = 0.6
    xi_high: float = 1.4
    fixed_xi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # the design when mode == none
    # modular worlds, mode none: their genes (6N,) [front l1, theta1, k1, ..., hind ...]; None:
    # physics.modular.default_genes (the base robot's legs)
    fixed_genes: tuple[float, ...] | None = None
    # mode none: world i has designs[i % len(designs)] instead (many designs scored in one batch);
    # each a design vector of physics.world.design_dim entries (xi (4,), or genes (6N,))
    designs: tuple[tuple[float, ...], ...] = ()
    temporal_period: int = 250
    friction: tuple[float, float] | None = (0.6, 1.25)  # None: off
    added_mass: tuple[float, float] | None = (-0.5, 1.5)  # kg on the base
    com_offset: float = 0.0  # m, uniform per axis
    push_interval_s: float = 0.0  # 0: no pushes
    push_velocity: float = 0.5  # m/s, uniform per horizontal axis


@dataclasses.dataclass(frozen=True)
class Terminations:
    """What ends an episode as a fall (not a time-out). The default is the walking set (legged_gym
    style: base contact, tilt, base too low). Parkour tasks use PARKOUR_TERMINATIONS, crawl and
    tilt SQUEEZE_TERMINATIONS (learning.recipes.Skill.terminations)."""

    max_tilt_deg: float | None = 60.0  # base z axis from vertical; None: off
    max_roll_pitch: float | None = None  # rad, |roll| or |pitch| beyond it (Extreme Parkour: 1.5)
    base_contact: bool = True  # the base touching the world
    min_base_height: float | None = 0.08  # m above the lowest ground under the feet; None: off
    pit_z: float = -0.25  # m, world z below which the base is in a pit (both sets)


# Extreme Parkour's check_termination: roll or pitch beyond 1.5 rad, or below the floor. Knees,
# shanks or the base touching a box edge is part of climbing and must not end the episode.
PARKOUR_TERMINATIONS = Terminations(max_tilt_deg=None, max_roll_pitch=1.5, base_contact=False, min_base_height=None)
# Robot Parkour Learning's crawl and tilt: the same, and the trunk touching the world ends the
# episode (the bar or a wall: the skill is to pass without it; feet and legs may touch)
SQUEEZE_TERMINATIONS = dataclasses.replace(PARKOUR_TERMINATIONS, base_contact=True)


@dataclasses.dataclass(frozen=True)
class KindCondition:
    """What a world whose obstacle is `kind` runs under on a mixed track (seed 001's
    distillation track: each world meets its obstacle on the conditions its skill teacher was
    trained on, learning.recipes.parkour_track)."""

    kind: int  # physics.terrain.Obstacle
    vx: tuple[float, float]  # m/s, the forward command's range
    start: tuple[float, float]  # m from the spawn to the obstacle
    episode_s: float
    terminations: Terminations


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """Per-world difficulty levels. Walking (legged_gym): promote a world that went far, demote
    one that did not. Obstacle tasks: promote a world that succeeded (physics.episode.
    success_update), demote one that did not (a world left at a size it always fails gives PPO
    no success to learn from). An episode cut by a temporal-DR design change never demotes."""

    enabled: bool = True
    levels: int = 5  # walk on the rough layout: level 0 flat, k >= 1 heightfield k-1; obstacles: sizes evenly spaced
    init_max_level: int = 0
    promote_distance: float = 4.0  # m walked (walk)
    demote_fraction: float = 0.5  # of the commanded distance (walk)
    # soft dynamics (seed 001): an obstacle world is promoted only if its episode's summed
    # penetration (depth, volume) terms per metre of obstacle passed both stayed under
    # `penetration_harder`, demoted if either went above `penetration_easier` (the reference's
    # thresholds per skill; None: success alone decides)
    penetration_harder: tuple[float, float] | None = None
    penetration_easier: tuple[float, float] | None = None


def ground_levels(scene: SceneConfig, terrain: str) -> tuple[int, ...]:
    """The curriculum levels (EnvConfig.terrain_levels) of a walking ground: "flat" level 0, or
    on the rough layout the levels of its heightfields made by the generator `terrain`
    (physics.terrain.HEIGHTFIELDS; level k >= 1 raises heightfield k - 1, physics.episode.sample),
    e.g. seed 003's "fractal": (1, 2) of the default heightfields. Raises ValueError naming the
    grounds the scene has."""
    if terrain == "flat":
        levels = (0,)
    elif scene.layout == "rough":
        levels = tuple(k + 1 for k, (kind, _, _) in enumerate(scene.heightfields) if kind == terrain)
    else:
        levels = ()
    if not levels:
        known = ["flat"] + (sorted({kind for kind, _, _ in scene.heightfields}) if scene.layout == "rough" else [])
        raise ValueError(f"terrain {terrain!r} is not a ground of the {scene.layout!r} layout; known: {known}")
    return levels


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    task: str = "walk"
    robot: str = "lite3"
    scene: SceneConfig = SceneConfig(layout="flat")
    nworld: int = 1024
    substeps: int = 4  # 50 Hz policy over 200 Hz PD
    episode_s: float = 20.0
    action_clip: float = 5.0
    commands: CommandRanges = CommandRanges()
    dr: DomainRandomization = DomainRandomization()
    curriculum: CurriculumConfig = CurriculumConfig()
    obstacles: ObstacleRanges = ObstacleRanges()
    obstacle_start: tuple[float, float] = (1.5, 2.5)  # m ahead of the spawn
    terminations: Terminations = Terminations()
    difficulty: float | None = None  # fixes obstacle difficulty (eval, fine-tune); None: from level
    # m: world i's obstacle has size obstacle_sizes[i % len] whatever its kind or level (a whole
    # size table in one batch, eval.jump.sweep); (): sizes from `obstacles` and the difficulty
    obstacle_sizes: tuple[float, ...] = ()
    # world i is at curriculum level terrain_levels[i % len] whatever its curriculum (the rough
    # layout's terrains side by side, eval.jump.sweep of `run`); (): levels from the curriculum
    terrain_levels: tuple[int, ...] = ()
    scan: ScanConfig = ScanConfig()
    history: int = 5  # proprioceptive frames kept
    rewards: rewards.RewardScales = rewards.RewardScales()
    options: SimOptions = SimOptions()
    device: str = "cpu"
    nshards: int | None = None
    seed: int = 0
    engine: str = "warp"  # physics.engines.ENGINES: MuJoCo-Warp (training) or native MuJoCo (sim2sim)
    # s from a policy action to the PD targets taking it, a multiple of the physics timestep
    # (a sim2sim shift condition, seed 001 5.1; physics.env.BatchedEnv.step)
    action_latency_s: float = 0.0
    # the head depth camera (seed 001's student): None = no camera; else the `depth` observation
    # group (N, h * w), physics.depth's pipeline, rendered every depth.period_s
    depth: DepthConfig | None = None
    # m: the obstacle group shows the obstacle only within this distance of its near edge (seed
    # 001's leap study: 1.51 vs 3.51 m, the height scan's rows reaching to the last at or before it); None: always
    perception_m: float | None = None
    action_space: str = "joint"  # a key of ACTION_DIMS
    ftg: FTGConfig = FTGConfig()  # action_space "ftg": the generator's constants
    # seed 003's modular legs (physics.modular): designs are genes (6N,) instead of xi (4,), and
    # EnvState.xi holds them (physics.world.design_dim); None: leg scales xi
    modular: ModularConfig | None = None
    # per obstacle kind, its command range, obstacle start, episode length and terminations in
    # place of commands.vx / obstacle_start / episode_s / terminations (a kind not listed keeps
    # those); episode_s must then be the longest of them (BatchedEnv.max_steps). (): one set for all
    kind_conditions: tuple[KindCondition, ...] = ()

    @property
    def action_dim(self) -> int:
        return ACTION_DIMS[self.action_space]
