"""Named training recipes: the env + PPO + network configs of pre-training and fine-tuning, and
the env of an evaluation condition.

The CLI records the recipe arguments in the run's config.json (and a checkpoint's meta);
`Recipe.from_record` rebuilds the same recipe from them, so a resumed run is the run that was
started and an evaluation sees the env its policy was trained on. `finetune_recipe` is the one
fine-tuning recipe (`cli finetune` and the search's fitness); `condition_env` the one env of an
evaluation condition (`cli eval`, its size tables, the search's fitness and re-measurements).
Both take the design the policy reads: leg scales xi (4,), or for a modular-leg recipe
(seed 003) its genes (`design_fields`).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from learning.conditions import ConditionError, EvalCondition
from learning.networks import NetworkConfig
from learning.ppo import PPOConfig
from learning.train import TrainConfig, to_jsonable
from physics.depth import DepthConfig
from physics.env_config import (ACTION_DIMS, PARKOUR_TERMINATIONS, SQUEEZE_TERMINATIONS, TASK_OBSTACLES, CommandRanges,
                                CurriculumConfig, DomainRandomization, EnvConfig, KindCondition, Terminations, ground_levels,
                                task_layout)
from physics.mjcf import DEFAULT_SOLVER, SOLVERS
from physics.modular import ModularConfig, default_genes, validate_genes
from physics.rewards import REWARD_SETS, RewardScales
from physics.robot import DesignError, validate_xi
from physics.scene import SceneConfig
from physics.sim import ScanConfig
from physics.terrain import RANGE_FIELDS, Obstacle, ObstacleRanges


# seed 000 fine-tunes each design for ~400 PPO iterations: `cli finetune`'s default (the search's
# own, shorter budget is design.run.SearchConfig.finetune_iterations)
PAPER_FINETUNE_ITERATIONS = 400
FINETUNE_GAMMA = 0.99  # fine-tuning drops pre-training's discount regularisation (0.98)


class UnknownTaskError(KeyError):
    """A task name that is not in physics.env_config.TASK_OBSTACLES: bad input, which the CLI
    prints as one line. A KeyError, as the lookup it stands for, so callers catching that work."""

    def __str__(self) -> str:  # KeyError's would quote the message
        return str(self.args[0]) if self.args else ""


def check_task(task: str) -> str:
    if task not in TASK_OBSTACLES:
        raise UnknownTaskError(f"unknown task {task!r}; known tasks: {sorted(TASK_OBSTACLES)}")
    return task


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
    gru_size: int = 128  # the skill teachers of seed 001: 256
    soft: bool = False  # skills: the soft-dynamics stage (obstacles do not collide, penetration pays)
    actor_design: bool = False  # the actor observes xi too (seed 000's state includes the structure)
    seed: int = 0
    checkpoint_every: int = 25
    hardest: bool = False  # every world at the hardest curriculum level (fine-tuning)
    scan_forward: float = 1.2  # m, height-scan range ahead of the base
    episode_s: float | None = None  # None: 20 s walking, 8 s on an obstacle track, a skill's own (SKILLS)
    obstacle_size: float | None = None  # m: one gap width / box height for every world; None: by level
    device: str = "cpu"
    nshards: int | None = None
    init_std: float | None = None  # started from another policy: its action noise restarts at this std
    vision: bool = False  # seed 001's student: the actor sees proprioception and the depth camera only
    # seed 001's leap study: how far ahead the obstacle group shows the obstacle and the scan reaches
    # (its last row at or before it: scan_grid) (m); None: scan_forward
    perception_m: float | None = None
    # where the worlds' curriculum levels start: "easiest" (levels 0-2; walking: 0), "all" (spread
    # over every level: a fine-tune of a policy that passes most sizes already, which a staircase
    # from the bottom climbs one level per episode); None: the task's rule. Recorded before: None
    curriculum_start: str | None = None
    # the height scan at another reach (perception_m, scan_forward): "spacing" keeps the default's
    # row spacing and changes the number of rows (scan_config); "rows12" spreads the default's 12
    # rows over the reach, as every recipe did before 7d199e5 (a record of then with another reach
    # reads as "rows12": `_recorded`)
    scan_grid: str = "spacing"
    energy: float | None = None  # the energy penalty's scale (seed 001's leap study lowers it); None: the task's
    # the fall penalty's scale (per step it happens, x dt once; seed 001's leap study raises it);
    # None: the task's. Recorded before this field: None
    termination: float | None = None
    algo: Literal["ppo", "maml"] = "ppo"  # maml: seed 002's meta-policy (learning.meta), designs side by side
    meta_designs: int = 8  # maml: designs per outer iteration (world i runs design i % meta_designs)
    inner_lr: float = 0.05  # maml: the adaptation step alpha
    first_order: bool = False  # maml: drop the adaptation's second-order term (FOMAML)
    # "task": the task's own reward scales; a key of physics.rewards.REWARD_SETS instead (seed002:
    # seed 002 Table III); a recipe recorded before this field reads as "task"
    reward: str = "task"
    # "joint" (joint-position offsets) | "ftg" (seed 002 Table I: foot trajectory generator + IK,
    # physics.ftg; the actor and critic also read its `ftg` group); recorded before: "joint"
    action_space: str = "joint"
    # seed 003's modular legs (physics.modular): this many segments per leg, the designs genes
    # (6N,) front then hind, drawn under `dr` within their bounds (physics.env_config.
    # DomainRandomization); None: leg scales xi. Recorded before these fields: None
    modular_segments: int | None = None
    modular_thigh: int | None = None  # segments in the thigh; None: modular_segments // 2
    # a modular recipe's design when dr == none: genes (6N,) front then hind (finetune_recipe,
    # condition_env: design_fields); None: the base robot's legs. Recorded before: None
    genes: tuple[float, ...] | None = None
    # walking tasks (walk, run): every world on this ground whatever its level, "flat" or the rough
    # layout's heightfields of one generator ("fractal": seed 003's fitness), worlds spread over
    # them (physics.env_config.ground_levels); None: the curriculum's level. Recorded before: None
    terrain: str | None = None
    # the simulator's solver settings in training, a key of physics.mjcf.SOLVERS ("cg4": CG 4
    # iterations, pyramidal cones, Euler); evaluation in the training simulator uses the same.
    # Recorded before this field: "cg4"
    solver: str = DEFAULT_SOLVER

    def validate(self) -> "Recipe":
        check_task(self.task)
        modular = modular_config(self)  # a bad segment count fails here (physics.robot.DesignError)
        if modular is not None:
            # the FTG's inverse kinematics and the soft stage's sample points assume straight
            # two-segment legs; MAML draws xi designs (learning.meta)
            clash = {"action space 'ftg'": self.action_space == "ftg", "soft dynamics": self.soft,
                     "algo 'maml'": self.algo == "maml"}
            bad = [name for name, on in clash.items() if on]
            if bad:
                raise ValueError(f"modular legs (modular_segments {self.modular_segments}) do not support "
                                 f"{' or '.join(bad)} yet")
            if self.genes is not None and len(self.genes) != 6 * modular.n_segments:
                raise DesignError(f"genes of modular legs with {modular.n_segments} segments are "
                                  f"{6 * modular.n_segments} numbers (front, hind x (l, theta, k) per segment), "
                                  f"got {len(self.genes)}")
        elif self.genes is not None:
            raise DesignError("genes are the design of a modular-leg recipe (modular_segments); this recipe's "
                              "design is the leg scales xi")
        if self.curriculum_start not in (None, *CURRICULUM_STARTS):
            raise ValueError(f"unknown curriculum start {self.curriculum_start!r}; known: {list(CURRICULUM_STARTS)}")
        if self.scan_grid not in SCAN_GRIDS:
            raise ValueError(f"unknown scan grid {self.scan_grid!r}; known: {list(SCAN_GRIDS)}")
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; known: {sorted(SOLVERS)}")
        if self.reward != "task" and self.reward not in REWARD_SETS:
            raise ValueError(f"unknown reward {self.reward!r}; known: {['task', *sorted(REWARD_SETS)]}")
        if self.action_space not in ACTION_DIMS:
            raise ValueError(f"unknown action space {self.action_space!r}; known: {sorted(ACTION_DIMS)}")
        if self.reward != "task" and (self.task != "walk" or self.soft):
            # a named set replaces the task's own terms whole: an obstacle task's waypoint tracking
            # and the soft stage's penetration terms would be gone
            raise ValueError(f"reward {self.reward!r} is a walking reward (seed 002 Table III): only for task 'walk' "
                             f"without soft dynamics, not for task {self.task!r}{' with soft dynamics' if self.soft else ''}; "
                             "use reward 'task'")
        if self.soft and self.task not in SOFT_SKILLS:
            raise ValueError(f"soft dynamics is a stage of the parkour skills {sorted(SOFT_SKILLS)}, not of {self.task!r}")
        layout = task_layout(self.task)
        if self.terrain is not None:
            if self.task not in ("walk", "run"):
                raise ValueError(f"terrain {self.terrain!r} is the ground of the walking tasks (walk, run), not of "
                                 f"task {self.task!r}, whose track has obstacles")
            ground_levels(SceneConfig(layout=layout or self.layout), self.terrain)  # a ground the layout has
        if layout is not None and self.layout != layout:
            return dataclasses.replace(self, layout=layout)
        return self

    @classmethod
    def from_record(cls, stored: dict) -> "Recipe":
        """The recipe a run's config.json or a checkpoint's meta recorded (`to_jsonable(recipe)`):
        JSON lists become tuples again; keys this version does not know (a recipe written by
        another version) are dropped, and fields it lacks take their defaults."""
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in _recorded(stored).items() if k in known})


def modular_config(r: Recipe) -> ModularConfig | None:
    """The recipe's modular-leg config (EnvConfig.modular), or None for leg scales xi; raises
    physics.robot.DesignError for a segment count out of range or a thigh without a segment count."""
    if r.modular_segments is None:
        if r.modular_thigh is not None:
            raise DesignError(f"modular_thigh {r.modular_thigh} needs modular_segments (the segments per leg)")
        return None
    return ModularConfig(n_segments=r.modular_segments, n_thigh=r.modular_thigh)


def design_fields(r: Recipe, design) -> dict:
    """The recipe fields that set `r`'s design (with dr == none): {"xi": 4 floats} of leg scales
    (physics.robot.validate_xi), or for a modular-leg recipe {"genes": 6N floats}, front then hind,
    from genes (3N,) for every leg, (6N,) front then hind or (2, 3N) (physics.modular.
    validate_genes: bounds of the recipe's robot and segments). Raises DesignError naming the
    problem: a wrong length, a gene out of its bounds."""
    modular = modular_config(r)
    if modular is None:
        return {"xi": tuple(float(v) for v in validate_xi(design))}
    n = 3 * modular.n_segments
    try:
        genes = np.asarray(design, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"the design of a modular-leg policy is genes, numbers; got {design!r}") from None
    if genes.shape == (2 * n,):
        genes = genes.reshape(2, n)
    if genes.shape not in ((n,), (2, n)):
        raise DesignError(f"a design of this modular-leg policy ({modular.n_segments} segments) is {n} genes "
                          f"[l1, theta1, k1, ...] for every leg or {2 * n} front then hind, got shape {genes.shape}"
                          + ("; 4 numbers are leg scales xi, which a modular-leg policy does not read (give its genes)"
                             if genes.shape == (4,) else ""))
    valid = validate_genes(genes, _robot(r), modular)  # (2, 3N)
    return {"genes": tuple(float(v) for v in valid.ravel())}


def recipe_design(r: Recipe) -> tuple[float, ...]:
    """The design a recipe holds for dr == none: its xi, or a modular recipe's genes (6N,) (the
    base robot's legs, physics.modular.default_genes, where it names none)."""
    modular = modular_config(r)
    if modular is None:
        return tuple(r.xi)
    if r.genes is not None:
        return tuple(r.genes)
    return tuple(float(v) for v in default_genes(_robot(r), modular).ravel())


def _robot(r: Recipe):
    """The recipe's robot (physics.robot.Quadruped), for the genes' bounds."""
    from physics.robots import get

    return get(r.robot).load()


def with_defaults(stored: dict) -> dict:
    """A recorded recipe (`to_jsonable(recipe)`, as in a config.json) with the fields it lacks set to
    Recipe()'s defaults: a record written before a field existed reads as that field's default, or
    as what it meant then (`_recorded`; as in Recipe.from_record), so comparing it with a recipe of
    today sees a change only where there is one."""
    return {**to_jsonable(Recipe()), **_recorded(stored)}


SCAN_GRIDS = ("spacing", "rows12")  # Recipe.scan_grid


def _recorded(stored: dict) -> dict:
    """A recipe record with the fields whose absence meant something other than today's default:
    a scan at another reach recorded before `scan_grid` had 12 rows spread over it."""
    reach = stored.get("perception_m") or stored.get("scan_forward", Recipe.scan_forward)
    if "scan_grid" not in stored and reach != Recipe.scan_forward:
        return {**stored, "scan_grid": "rows12"}
    return stored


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


# Robot Parkour Learning's skill rewards (legged_robot_field, A1 configs): alive +2, the velocity
# error |v - v_cmd| at -1, the yaw rate weakly tracked, energy; no clip at zero, no fall penalty
# (a fall forfeits the alive bonus). Its dof- and torque-limit terms have no counterpart here;
# the smoothing terms are the walking set's.
SKILL_REWARDS = RewardScales(
    tracking_lin_vel=0.0, tracking_ang_vel=0.05, world_vel_l2norm=-1.0, lin_vel_z=0.0, ang_vel_xy=0.0,
    orientation=0.0, torques=-1e-5, energy=-1e-3, collision=0.0, feet_air_time=0.0, foot_clearance=0.0,
    alive=2.0, termination=0.0, only_positive=False,
)


@dataclasses.dataclass(frozen=True)
class Skill:
    """One skill of seed 001: its commands, obstacle sizes per stage, rewards, and the soft
    stage's penetration scale and curriculum thresholds (the reference's per-skill values)."""

    commands: CommandRanges
    obstacles: ObstacleRanges  # hard stage
    soft_obstacles: ObstacleRanges
    rewards: RewardScales = SKILL_REWARDS
    # the soft stage's reward scales where they differ from the hard stage's `rewards` (the
    # penetration terms apart: `penetration`); None: `rewards`
    soft_rewards: RewardScales | None = None
    penetration: float = -1e-2  # both penetration terms, soft stage only
    # the episode's (depth, volume) sums per metre of obstacle passed: promote only below both,
    # demote above either (physics.episode.next_level)
    penetration_harder: tuple[float, float] = (300.0, 9000.0)
    penetration_easier: tuple[float, float] = (5000.0, 10000.0)
    # soft stage's box length (m): a soft box cannot be stood on, so the stage is to get over a
    # short one (the reference's climb blocks are 0.1-0.2 m deep); None: the scene's platform
    soft_platform: float | None = None
    soft_stage: bool = True  # False: trained on hard dynamics only (`run`: it has no obstacle)
    episode_s: float | None = None  # None: an obstacle track's 8 s
    obstacle_start: tuple[float, float] | None = None  # m ahead of the spawn; None: the track's run-up
    # the hard stage starts worlds on every size, not the easiest three: with 10-13 s episodes a
    # staircase from the bottom climbs ~1 level per 20 iterations (a hard stage needs the soft
    # stage to have got up its staircase first: its curve's level). The soft stage always climbs
    # the staircase: started on every size, most worlds sat under bars far too low, where walking
    # on pays the whole trunk's penetration and stopping in front is the better return
    # (runs/crawl-soft099, session 14)
    hard_all_levels: bool = False
    terminations: Terminations = PARKOUR_TERMINATIONS
    # PPO's entropy coefficient and action-std floor: the reference's skill PPO (a1_*_config:
    # entropy_coef 0, clip_min_std 0.2, every obstacle skill); None: PPOConfig's (rsl_rl's 0.01, none)
    entropy: float | None = 0.0
    min_std: float | None = 0.2


def _cmd(lo, hi) -> CommandRanges:
    return CommandRanges(vx=(lo, hi), vy=(0.0, 0.0), yaw=(0.0, 0.0))


SKILLS = {
    # soft climb from 0.1 m, not the reference's 0.2: from a 0.2 m soft box (0.5 m long) the
    # walking start learnt to stop in front of it (82 iterations, runs/climb-soft, session 8):
    # at gamma 0.98 walking through cost more than the tracking it gave up
    # hard climb from 0.05 m, below the tables' 0.1 m: the walking policy clears 0.05 m 7 times
    # in 16 and is stuck in front of 0.1 m every time, where a hard-only run from it found no
    # success in 40 iterations (runs/climb-hard099, session 9); 0.05 m steps make the first levels
    "climb": Skill(_cmd(0.8, 1.5), ObstacleRanges(box=(0.05, 0.5)), ObstacleRanges(box=(0.1, 0.6)),
                   penetration_harder=(1000.0, 8000.0), penetration_easier=(1600.0, 12000.0), soft_platform=0.15),
    # leap to 1.0 m as the reference's later a1_leap_config (an earlier one: 0.8 m): seed 000's
    # 0.87 m jump distance is not reachable on a staircase that stops at 0.8 m
    "leap": Skill(_cmd(1.0, 1.5), ObstacleRanges(gap=(0.2, 1.0)), ObstacleRanges(gap=(0.2, 1.0)),
                  rewards=dataclasses.replace(SKILL_REWARDS, collision=-0.5)),
    # crawl and tilt are slow (from 0.3 m/s): no run-up, the obstacle 1.0-1.5 m out, and episodes
    # long enough for the slowest command to pass the bar / the 1.5 m walls with the hold to spare
    # (8 s from 2.5 m out left half the worlds no way to succeed: runs/crawl-soft099, session 14)
    # Crawl promotes below 3x the
    # reference's (10, 1500): its normaliser sums the bar depths of every row from the track's
    # border to the robot, 2-10x the passed length, so its thresholds were that much looser
    # than they read; with the honest normaliser the soft crawl oscillated across (10, 1500) at
    # level 4-5 (0.335-0.31 m: depth 5-380, volume 1.3k-23k per m; runs/crawl-soft-stair)
    "crawl": Skill(_cmd(0.3, 0.8), ObstacleRanges(), ObstacleRanges(),
                   rewards=dataclasses.replace(SKILL_REWARDS, energy=-1e-2), penetration=-6e-2,
                   penetration_harder=(30.0, 4500.0), penetration_easier=(400.0, 10000.0),
                   episode_s=10.0, obstacle_start=(1.0, 1.5), hard_all_levels=True, terminations=SQUEEZE_TERMINATIONS),
    # tilt's soft stage pays the roll in the slit 90x the hard stage's 8e-3, on half the alive
    # bonus, as the reference's first tilt teacher (a1_tilt_config's load_run chain: Aug08
    # "rAlive1_pPenV5e-3_pPenD5e-3_rTilt7e-1", virtual terrain; its 8e-3 runs fine-tune from it):
    # at 8e-3 (0.003/s for a 20 deg roll beside alive's 2/s) a soft stage learnt no roll in 70
    # iterations (runs/tilt-soft4, session 19)
    # slits from 0.48 m, not the reference's 0.40: Lite3's legs stand 0.35 m wide (sample points
    # at |y| <= 0.176 m at rest), A1's ~0.30, so 0.40 m left a walking Lite3 2.5 cm a side and
    # the soft stage sat at the easiest size paying ~60k penetration volume per metre (runs/
    # tilt-soft5, session 20); 0.48 m gives the reference's ~5 cm
    # the soft stage also holds the centre line as the Aug08 run ("pPosY0.50_pYaw0.50"), which
    # the track group makes observable (a 0.48 m slit leaves Lite3 ~6 cm a side; without it the
    # robots drifted 7-18 cm off the line inside: runs/tilt-soft6, tilt-soft7, session 20)
    # the hard stage keeps the centre-line terms: with the reference's hard rewards alone (alive
    # 2, tilt 8e-3) the soft stage's policy drifted off the line again and passed no slit after
    # 30 iterations (runs/tilt-hard8, session 21)
    "tilt": Skill(_cmd(0.3, 0.6), ObstacleRanges(), ObstacleRanges(),
                  rewards=dataclasses.replace(SKILL_REWARDS, tilt_roll=8e-3, lin_pos_y=-0.5, yaw_abs=-0.5),
                  soft_rewards=dataclasses.replace(SKILL_REWARDS, tilt_roll=0.7, alive=1.0, lin_pos_y=-0.5, yaw_abs=-0.5),
                  penetration=-5e-3, penetration_harder=(100.0, 4000.0),
                  penetration_easier=(300.0, 10000.0), episode_s=13.0, obstacle_start=(1.0, 1.5),
                  hard_all_levels=True, terminations=SQUEEZE_TERMINATIONS),
    # run (seed 001: trained directly on hard dynamics): forward at 0.8-1.5 m/s over the rough
    # layout's terrains under the success staircase (physics.episode.ran_the_course), 6 s so
    # that 1.5 m/s stays on the 9 m of heightfield ahead (RUN_HFIELD_AHEAD)
    # running falls like walking (base contact, tilt): a robot down on rough ground has not survived;
    # it learns with the walking PPO (the reference's run is its walking base policy's config)
    "run": Skill(_cmd(0.8, 1.5), ObstacleRanges(), ObstacleRanges(), soft_stage=False, episode_s=6.0,
                 terminations=Terminations(), entropy=None, min_std=None),
}
SOFT_SKILLS = tuple(k for k, v in SKILLS.items() if v.soft_stage)


class SkillTaskError(ValueError):
    """A skill teacher asked to work on a task its skill does not meet (bad input)."""


def skill_task(policy_task: str, task: str) -> str:
    """The task a policy trained on `policy_task` is fine-tuned and measured under when asked for
    `task`: that task, except for a skill teacher (seed 001), which reads its skill's observation
    groups (the privileged obstacle, the track) and is paid its skill's rewards: it keeps its skill
    where the skill meets every obstacle of `task` (the climb teacher for high_jump: boxes; the
    leap teacher for long_jump: gaps). Raises SkillTaskError for a skill that does not (the leap
    teacher for boxes, an obstacle skill for flat ground)."""
    check_task(task)
    if policy_task not in SKILLS or policy_task == task:
        return task
    missing = set(TASK_OBSTACLES[task]) - set(TASK_OBSTACLES[policy_task])
    if missing:
        names = " or ".join(sorted("flat ground" if o == Obstacle.FLAT else f"{o.name.lower()} obstacle" for o in missing))
        raise SkillTaskError(f"the policy is the {policy_task!r} skill's teacher, which meets no {names} of task {task!r}: "
                             f"start from a policy trained for {task!r} (--checkpoint)")
    return policy_task


TRACK_EPISODE_S = 8.0  # an obstacle track's episode where its skill sets none
TRACK_START = EnvConfig.obstacle_start  # and its run-up


def parkour_track() -> tuple[ObstacleRanges, tuple[KindCondition, ...]]:
    """Seed 001's distillation track: each world meets its obstacle kind at its skill's hard-stage
    sizes, commands, obstacle start, episode length and terminations (the conditions its teacher
    was trained on; `run` is the flat ground)."""
    sizes, conditions = {}, []
    for name, skill in SKILLS.items():
        for kind in TASK_OBSTACLES[name]:
            if kind in RANGE_FIELDS:
                field = RANGE_FIELDS[kind]
                sizes[field] = getattr(skill.obstacles, field)
            conditions.append(KindCondition(kind=int(kind), vx=skill.commands.vx, start=skill.obstacle_start or TRACK_START,
                                            episode_s=skill.episode_s or TRACK_EPISODE_S, terminations=skill.terminations))
    return ObstacleRanges(**sizes), tuple(conditions)


CURRICULUM_STARTS = ("easiest", "all")  # Recipe.curriculum_start
RUN_HFIELD_AHEAD = 4.0  # m: `run` spawns 1 m inside the near edge of its 10 m heightfield


def scan_config(reach: float) -> ScanConfig:
    """The height scan reaching `reach` m ahead at the default grid's row spacing (0.15 m): the
    default's rows, then rows ahead up to the last at or before `reach` (fewer rows for a shorter
    reach). Only the number of rows changes, so a policy trained on the default scan starts a
    longer-range run acting exactly as before (learning.checkpoint.widen), and a longer reach is
    not a coarser scan (seed 001's leap study compares reach, not resolution)."""
    base = ScanConfig()
    if reach == base.x_max:
        return base
    spacing = (base.x_max - base.x_min) / (base.nx - 1)
    rows = int(np.floor((reach - base.x_min) / spacing + 1e-6)) + 1
    if rows < 2:
        raise ValueError(f"a height scan reaching {reach} m has no row ahead of the base's {base.x_min} m")
    return dataclasses.replace(base, x_max=base.x_min + (rows - 1) * spacing, nx=rows)


def env_config(r: Recipe) -> EnvConfig:
    r = r.validate()
    # the rough layout (walk, run): flat + 4 heightfields; obstacles: gaps 0.1-0.8 m in 8.75 cm steps
    levels = 5 if r.task in ("walk", "run") else 9
    curriculum = CurriculumConfig(enabled=not r.hardest, levels=levels, init_max_level=0 if r.task == "walk" else levels // 2)
    commands = CommandRanges() if r.task == "walk" else PARKOUR_COMMANDS
    rewards = RewardScales() if r.task == "walk" else PARKOUR_REWARDS
    obstacles = ObstacleRanges()
    scene = SceneConfig(layout=r.layout, soft=r.soft)
    start = TRACK_START
    if r.task in SKILLS:
        skill = SKILLS[r.task]
        commands, rewards = skill.commands, skill.rewards
        obstacles = skill.soft_obstacles if r.soft else skill.obstacles
        # start on the easiest sizes (the reference: levels 0-2 of 20): a world started on a size
        # it cannot pass learns to stop in front of it, and an 8 s episode moves a world one level
        curriculum = dataclasses.replace(curriculum, init_max_level=levels - 1 if skill.hard_all_levels and not r.soft else 2)
        if r.soft:
            rewards = dataclasses.replace(skill.soft_rewards or rewards, penetrate_depth=skill.penetration, penetrate_volume=skill.penetration)
            curriculum = dataclasses.replace(curriculum, penetration_harder=skill.penetration_harder,
                                             penetration_easier=skill.penetration_easier)
            if skill.soft_platform is not None:
                scene = dataclasses.replace(scene, platform_length=skill.soft_platform)
        if r.task == "run":
            scene = dataclasses.replace(scene, hfield_ahead=RUN_HFIELD_AHEAD)
        if skill.obstacle_start is not None:
            start = skill.obstacle_start
    if r.curriculum_start is not None:
        curriculum = dataclasses.replace(curriculum, init_max_level=levels - 1 if r.curriculum_start == "all"
                                         else 0 if r.task == "walk" else 2)
    kinds = ()
    if r.task == "parkour":  # seed 001's distillation track: every kind on its skill's conditions
        obstacles, kinds = parkour_track()
        if r.episode_s:  # a stated episode length is every kind's
            kinds = tuple(dataclasses.replace(k, episode_s=r.episode_s) for k in kinds)
    if r.reward != "task":
        rewards = REWARD_SETS[r.reward]
    if r.energy is not None:
        rewards = dataclasses.replace(rewards, energy=r.energy)
    if r.termination is not None:
        rewards = dataclasses.replace(rewards, termination=r.termination)
    reach = r.scan_forward if r.perception_m is None else r.perception_m
    return EnvConfig(
        depth=DepthConfig() if r.vision else None,
        perception_m=r.perception_m,
        task=r.task,
        robot=r.robot,
        scene=scene,
        nworld=r.nworld,
        episode_s=(r.episode_s or (SKILLS[r.task].episode_s if r.task in SKILLS else None)
                   or max((c.episode_s for c in kinds), default=None) or (20.0 if r.task == "walk" else TRACK_EPISODE_S)),
        kind_conditions=kinds,
        obstacle_start=start,
        commands=commands,
        rewards=rewards,
        terminations=(Terminations() if r.task == "walk" else
                      SKILLS[r.task].terminations if r.task in SKILLS else PARKOUR_TERMINATIONS),
        dr=DomainRandomization(mode=r.dr, fixed_xi=tuple(r.xi), fixed_genes=r.genes),
        curriculum=curriculum,
        difficulty=1.0 if r.hardest else None,
        obstacles=obstacles if r.obstacle_size is None else obstacles.fixed(r.obstacle_size),
        terrain_levels=() if r.terrain is None else ground_levels(scene, r.terrain),
        scan=(scan_config(reach) if r.scan_grid == "spacing" else ScanConfig(x_max=reach)),
        device=r.device,
        nshards=r.nshards,
        seed=r.seed,
        action_space=r.action_space,
        modular=modular_config(r),
        options=SOLVERS[r.solver],
    )


def finetune_recipe(base: Recipe, design, nworld: int, iterations: int, obstacle_size: float | None = None,
                    task: str | None = None, gamma: float = FINETUNE_GAMMA, seed: int = 0, device: str = "cpu",
                    checkpoint_every: int | None = None, terrain: str | None = None) -> Recipe:
    """Fine-tuning of the policy trained with `base` for one design (seed 000): design DR off
    (every world the design: leg scales xi, or a modular-leg policy's genes, design_fields), the
    hardest curriculum level or one obstacle size or, walking, one ground (`terrain`), gamma
    0.99, hard dynamics (a soft-stage policy is fine-tuned where it must work), under `task`
    (default the policy's; a skill teacher keeps its skill: skill_task). The env's other
    training randomisation (commands, friction, added mass) stays as it was."""
    return dataclasses.replace(
        base, task=skill_task(base.task, task or base.task), nworld=nworld, iterations=iterations, dr="none", soft=False,
        **design_fields(base, design), terrain=terrain, gamma=gamma, hardest=True, obstacle_size=obstacle_size,
        seed=seed, device=device, nshards=None, checkpoint_every=checkpoint_every or base.checkpoint_every,
        init_std=None,  # a fine-tune keeps the noise the policy converged to
        algo="ppo",  # a meta-policy is fine-tuned (adapted) by PPO like any other
    ).validate()


def condition_env(recipe: Recipe, condition: EvalCondition, design, nworld: int) -> EnvConfig:
    """The env that measures a policy trained with `recipe` (its task, robot, rewards, scan) under
    `condition` at one design (leg scales xi (4,), or a modular-leg recipe's genes: design_fields),
    with `nworld` worlds, one episode each: every world has the design (no design DR), the
    hardest level or the condition's obstacle size or ground, the condition's command for every
    world (or the training ranges), friction / added mass drawn from the training ranges only
    where the condition says so, its episode length and obstacle start where it sets them. A
    condition that leaves everything to the recipe gives `env_config(recipe)` of a fine-tune
    recipe exactly (design.fitness then scores on the fine-tune's env)."""
    c = condition.validate()
    r = dataclasses.replace(
        recipe, nworld=nworld, dr="none", **design_fields(recipe, design), hardest=True, terrain=None,
        obstacle_size=c.obstacle_size, episode_s=c.episode_s or recipe.episode_s, layout=c.layout or recipe.layout,
    ).validate()
    if c.terrain is not None:
        try:  # a ground the task walks on and the layout has
            r = dataclasses.replace(r, terrain=c.terrain).validate()
        except ValueError as err:
            raise ConditionError(str(err)) from None
    env = env_config(r)
    friction = env.dr.friction if c.friction_dr else None if c.friction is None else (float(c.friction),) * 2
    dr = dataclasses.replace(env.dr, friction=friction, added_mass=env.dr.added_mass if c.mass_dr else None)
    commands = env.commands
    if c.command_vx is not None:
        commands = CommandRanges(vx=(float(c.command_vx),) * 2, vy=(0.0, 0.0), yaw=(0.0, 0.0))
    start = env.obstacle_start if c.obstacle_start is None else tuple(float(v) for v in c.obstacle_start)
    # a mixed track's kinds keep their skills' command and start unless the condition sets them
    kinds = tuple(dataclasses.replace(k, vx=commands.vx if c.command_vx is not None else k.vx,
                                      start=start if c.obstacle_start is not None else k.start) for k in env.kind_conditions)
    scene = env.scene
    if c.terrain_noise_m:
        if scene.layout != "parkour":
            raise ConditionError(f"terrain noise is a shift of the parkour layout's floor, not of {scene.layout!r}")
        scene = dataclasses.replace(scene, floor_noise=float(c.terrain_noise_m))
    return dataclasses.replace(env, dr=dr, commands=commands, obstacle_start=start, engine=c.engine,
                               action_latency_s=float(c.latency_s), scene=scene, kind_conditions=kinds)


def stated_condition(recipe: Recipe, condition: EvalCondition) -> dict:
    """What a result states it was measured under (JSON): `condition` with the values it leaves
    to the recipe filled in (episode length, obstacle start, layout) and the command ranges it
    gave ("commands": vx, vy, yaw, each [low, high]), and the training simulator's solver settings
    where they are not the default cg4 ("solver": Recipe.solver, which the warp engine and
    mujoco-training-solver run; unstated for cg4, so records from before the key, searches to
    resume among them, state the same condition)."""
    env = condition_env(recipe, condition, recipe_design(recipe), 1)
    resolved = dataclasses.replace(condition, episode_s=float(env.episode_s), layout=env.scene.layout,
                                   obstacle_start=tuple(float(v) for v in env.obstacle_start))
    commands = {k: [float(v) for v in getattr(env.commands, k)] for k in ("vx", "vy", "yaw")}
    solver = {} if recipe.solver == DEFAULT_SOLVER else {"solver": recipe.solver}
    # a mixed track: what each obstacle kind ran under (the fields above are those of no kind)
    kinds = {"kinds": {Obstacle(k.kind).name.lower(): {"vx": list(k.vx), "obstacle_start": list(k.start),
                                                       "episode_s": k.episode_s} for k in env.kind_conditions}}
    return {**resolved.to_dict(), "commands": commands, **solver, **(kinds if env.kind_conditions else {})}


def skill_ppo(task: str) -> dict:
    """The PPOConfig fields a skill sets (its entropy coefficient and std floor); {} for the others."""
    skill = SKILLS.get(task)
    if skill is None:
        return {}
    return {k: v for k, v in (("entropy_coef", skill.entropy), ("min_std", skill.min_std)) if v is not None}


def train_config(r: Recipe) -> TrainConfig:
    gru = r.network == "gru"
    # skill teachers (seed 001) read the privileged obstacle and physics groups too, and where
    # they are on the track (appended last: policies shipped before it start runs that read it)
    teacher = ("obstacle", "explicit_privileged", "privileged", "track") if r.task in SKILLS else ()
    # and so does their critic: the scan sees neither a bar nor the slit's walls, and a value
    # blind to the obstacle cannot see the penalty or the roll ahead
    critic = NetworkConfig.critic_obs + (("obstacle", "track") if r.task in SKILLS else ())
    net = NetworkConfig(gru_size=r.gru_size if gru else 0, actor_hidden=(128, 64) if gru else (256, 128, 64),
                        actor_obs=("proprio", "height_scan") + teacher + (("design",) if r.actor_design else ()),
                        critic_obs=critic)
    if r.vision:  # Robot Parkour Learning's student: CNN latent + proprioception -> GRU -> [512, 256, 128]
        net = dataclasses.replace(net, actor_obs=("proprio",) + (("design",) if r.actor_design else ()) + ("depth",),
                                  actor_hidden=(512, 256, 128))
    if r.action_space != "joint":  # the generator's phases are part of the state (seed 002 Table II)
        net = dataclasses.replace(net, action_dim=ACTION_DIMS[r.action_space], actor_obs=net.actor_obs + ("ftg",),
                                  critic_obs=net.critic_obs + ("ftg",))
    return TrainConfig(
        iterations=r.iterations,
        checkpoint_every=r.checkpoint_every,
        seed=r.seed,
        init_std=r.init_std,
        ppo=PPOConfig(gamma=r.gamma, unroll=r.unroll, **skill_ppo(r.task)),
        network=net,
    )

