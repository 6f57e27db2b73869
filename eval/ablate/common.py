"""What every ablation shares: presets (budgets), resumable training arms, the score of a
policy over one fixed set of random designs, and the statistics.

An ablation's folder holds one run folder per arm and seed (learning.train's: config.json,
metrics.jsonl, checkpoint/), and beside each a score-<key>.json once it has been scored; a
killed ablation rerun with the same preset trains on from the checkpoints and reuses the scores.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np

from learning.conditions import EvalCondition
from learning.recipes import Recipe, condition_env, env_config, train_config, with_defaults
from learning.train import read_metrics, to_jsonable, train


@dataclasses.dataclass(frozen=True)
class Preset:
    """An ablation's budget. `cpu` fits this 2-core machine, `full` is the paper's size (a GPU)."""

    name: str
    nworld: int  # worlds while training
    iterations: int  # PPO iterations per pre-training arm
    seeds: tuple[int, ...]  # training seeds per arm
    designs: int  # random designs every arm is scored on (one fixed draw, DESIGN_SEED)
    episodes: int  # episodes per design and seed
    layout: str  # the pre-training ground
    finetune_iterations: int  # per design, fine-tune and scratch alike
    finetune_designs: int  # designs of the fine-tune vs scratch comparison
    checkpoint_every: int = 10
    score_episode_s: float = 20.0  # s, the scoring episodes (SCORE_CONDITION's walking episode)
    nshards: int | None = None  # simulator worker processes (None: one per core)
    # the searches of grid, crural and codesign (cli search's fitness; defaults: the main job's)
    search_checkpoint: str | None = None  # None: design.run.start_policy of each task
    search_budget: int = 20  # designs per codesign search, the default design not counted
    search_iterations: int = 5  # fine-tune PPO iterations per design
    search_nworld: int = 512
    search_robots: int = 512  # robots scoring each design
    search_episode_s: float | None = None  # None: the task's episode
    grid_levels: int = 3  # seed 000 Fig. 3: 3^4 = 81 designs
    codesign_tasks: tuple[str, ...] = ("long_jump", "high_jump", "multi")
    table_episodes: int = 16  # per size of a jump table
    table_size_count: int | None = None  # the first sizes of each jump table (None: all)
    # seed 002's comparison (eval/ablate/maml.py): meta vs naive vs specialists
    maml_robot: str = "anymal_like"  # seed 002's robot
    maml_nworld: int = 1024
    maml_env_steps: int = 6_000_000  # per policy
    maml_meta_designs: int = 8
    maml_held_out: int = 3  # held-out designs, a specialist each
    maml_adapt_steps: int = 20
    maml_eval_nworld: int = 256
    maml_reward: str = "seed002"  # Table III (learning.recipes.Recipe.reward; "task": the walking set)
    maml_action_space: str = "ftg"  # Table I's foot trajectory generator ("joint": joint offsets)
    # seed 001's leap study (eval/ablate/leap.py): three arms from one start, one seed each
    leap_init: str = "assets/policies/jump-pretrained"
    leap_nworld: int = 4096
    leap_iterations: int = 100  # ~10M env steps per arm: about 25 min of both cores each
    # soft stage vs hard only (eval/ablate/soft.py): (soft, then hard) iterations against their
    # sum in hard dynamics, both from one start
    soft_skill: str = "climb"
    soft_init: str = "assets/policies/walk-pretrained"
    soft_nworld: int = 4096
    soft_iterations: tuple[int, int] = (80, 80)  # 7.9M env steps per stage: the cpu pre-training arms' ~15M per arm

    # GA vs BO vs random over xi (eval/ablate/optimizers.py): the codesign searches' budget and
    # fitness, for one task, per optimiser and seed
    optimizer_task: str = "long_jump"  # the main job's
    optimizer_seeds: tuple[int, ...] = (0, 1)

    def table_sizes(self, task: str) -> tuple[float, ...]:
        from eval.jump import SWEEPS

        return SWEEPS[task].sizes[: self.table_size_count]

    def budget(self) -> dict:
        return {"env_steps_per_arm_and_seed": self.nworld * self.iterations * 24,
                "finetune_env_steps_per_design": self.nworld * self.finetune_iterations * 24,
                "designs_scored": self.designs, "episodes_per_design_and_seed": self.episodes,
                "seeds": list(self.seeds)}

    def search_budget_of(self, grid: bool) -> dict:
        """The budget of grid / crural (grid=True) or codesign's searches."""
        designs = {"grid_designs": self.grid_levels**4} if grid else {"designs_per_search": self.search_budget}
        return {**designs, "finetune_env_steps_per_design": self.search_nworld * self.search_iterations * 24,
                "robots_per_design": self.search_robots,
                **({} if grid else {"table_episodes_per_size": self.table_episodes})}


PRESETS = {
    # end to end in well under a minute per ablation (the tests run it)
    "smoke": Preset("smoke", nworld=16, iterations=2, seeds=(0,), designs=3, episodes=1, layout="flat",
                    finetune_iterations=2, finetune_designs=1, checkpoint_every=1, score_episode_s=0.5, nshards=1,
                    search_budget=1, search_iterations=1, search_nworld=8, search_robots=4, search_episode_s=0.5,
                    grid_levels=2, codesign_tasks=("long_jump",), table_episodes=2, table_size_count=2,
                    maml_nworld=8, maml_env_steps=2 * 8 * 24, maml_meta_designs=2, maml_held_out=1, maml_adapt_steps=1,
                    maml_eval_nworld=4, leap_nworld=16, leap_iterations=1, soft_nworld=16, soft_iterations=(1, 1),
                    optimizer_seeds=(0, 1)),
    # ~15M env steps per pre-training arm: about an hour of both cores each
    "cpu": Preset("cpu", nworld=4096, iterations=150, seeds=(0, 1), designs=100, episodes=2, layout="rough",
                  finetune_iterations=60, finetune_designs=3),
    # seed 000: 8192 robots, fine-tunes of 400 iterations
    "full": Preset("full", nworld=8192, iterations=1500, seeds=(0, 1, 2), designs=100, episodes=10, layout="rough",
                   finetune_iterations=400, finetune_designs=3, search_budget=50, search_iterations=400,
                   search_nworld=8192, search_robots=1024, table_episodes=64, maml_nworld=4096,
                   maml_env_steps=100_000_000, maml_held_out=5, maml_eval_nworld=1024, leap_nworld=8192,
                   leap_iterations=1000, soft_nworld=8192, soft_iterations=(1000, 1000)),
}

DESIGN_SEED = 2024  # the one draw of random designs every arm of every ablation is scored on
SCORE_CONDITION = EvalCondition(command_vx=0.8, layout="flat")  # walking at 0.8 m/s on flat ground, 20 s


def random_designs(n: int, seed: int = DESIGN_SEED) -> np.ndarray:
    """(n, 4) leg scales uniform in [0.6, 1.4]^4 (the pre-training range)."""
    return np.random.default_rng(seed).uniform(0.6, 1.4, size=(n, 4))


def table_condition(recipe: Recipe) -> EvalCondition:
    """The condition of every ablation's size table (codesign, leap, soft): one command at the
    middle of the forward speeds `recipe` trains at (the leap skill's 1.0-1.5 m/s: 1.25, its
    card's; climb's 0.8-1.5: 1.15), no randomisation, every arm and design alike. cli eval's
    fixed 0.8 m/s is below the leap skill's range: the default design's leap fine-tune measured
    there passed 38 % of 0.3 m gaps and 69 % of 0.8 m ones (runs/ablate/codesign-cpu, session 27)."""
    low, high = env_config(recipe).commands.vx
    return EvalCondition(command_vx=round((low + high) / 2, 4))


def checkpoint_iteration(ckpt: Path) -> int:
    """The iteration a run's checkpoint folder holds (its own: metrics rows are written before
    the checkpoint they lead to)."""
    from flax import serialization

    return int(serialization.msgpack_restore((ckpt / "train_state.msgpack").read_bytes())["iteration"])


def train_arm(recipe: Recipe, folder: Path, init: Path | None = None) -> Path:
    """Trains `recipe` in `folder` up to recipe.iterations (resuming a checkpoint there);
    returns its checkpoint folder."""
    from physics.env import BatchedEnv

    recipe = recipe.validate()
    ckpt = folder / "checkpoint"
    if ckpt.is_dir():
        # a field added since it was written: its default
        stored = with_defaults(json.loads((folder / "config.json").read_text()).get("recipe", {}))
        mine = dict(to_jsonable(recipe), iterations=None)
        if dict(stored, iterations=None) != mine:
            raise ValueError(f"{folder} holds a run of another recipe (another preset?); use another --out")
        if checkpoint_iteration(ckpt) >= recipe.iterations:
            return ckpt
    env_cfg = env_config(recipe)
    if recipe.algo == "maml":
        from learning.meta import train_meta
        from learning.meta import design_env, meta_config

        if init is not None:
            raise ValueError("a maml arm starts from scratch")
        train_meta(lambda designs: BatchedEnv(design_env(recipe, designs)), recipe.nworld, train_config(recipe),
                   meta_config(recipe), folder, resume=ckpt.is_dir(),
                   config_record={"recipe": to_jsonable(recipe), "env": to_jsonable(env_cfg)},
                   meta={"recipe": to_jsonable(recipe)})
        return ckpt
    with BatchedEnv(env_cfg) as env:
        train(env, recipe.nworld, train_config(recipe), folder, resume=ckpt.is_dir(),
              init_policy=None if ckpt.is_dir() else init,
              config_record={"recipe": to_jsonable(recipe), "env": to_jsonable(env_cfg)},
              meta={"recipe": to_jsonable(recipe)})
    return ckpt


def score(ckpt: Path, recipe: Recipe, designs: np.ndarray, episodes: int, cache: Path, seed: int = 0,
          episode_s: float = 20.0) -> np.ndarray:
    """(len(designs),) mean return of the policy at `ckpt` per design over `episodes` episodes
    each, all designs side by side in one batch (world i has design i % n), under
    SCORE_CONDITION. Cached in the folder `cache`, keyed by the weights and the episodes."""
    from learning.checkpoint import load_policy
    from learning.evaluate import run_episodes
    from physics.env import BatchedEnv

    designs = np.asarray(designs, float)
    condition = dataclasses.replace(SCORE_CONDITION, episode_s=episode_s)
    what = json.dumps([designs.round(6).tolist(), episodes, seed, condition.to_dict()]).encode()
    key = hashlib.sha256(what + (Path(ckpt) / "policy.msgpack").read_bytes()).hexdigest()[:16]
    file = Path(cache) / f"score-{key}.json"
    if file.is_file():
        return np.asarray(json.loads(file.read_text())["per_design"])
    n = len(designs)
    env_cfg = dataclasses.replace(condition_env(recipe, condition, np.ones(4), n * episodes), nshards=recipe.nshards)
    env_cfg = dataclasses.replace(env_cfg, dr=dataclasses.replace(env_cfg.dr, designs=tuple(map(tuple, designs.tolist()))))
    with BatchedEnv(env_cfg) as env:
        returns = run_episodes(load_policy(ckpt), env, seed=seed).returns
    per_design = returns.reshape(episodes, n).mean(axis=0)
    Path(cache).mkdir(parents=True, exist_ok=True)
    file.write_text(json.dumps({"checkpoint": str(ckpt), "per_design": per_design.tolist()}))
    return per_design


def summary(per_design: np.ndarray) -> dict:
    return {"mean": round(float(np.mean(per_design)), 4), "std": round(float(np.std(per_design, ddof=1)), 4)
            if len(per_design) > 1 else 0.0, "per_design": [round(float(v), 4) for v in per_design]}


def welch_p(a, b) -> float | None:
    """Two-sided Welch t-test p-value of a vs b (None with fewer than 2 values each, or when
    neither sample has any spread)."""
    from scipy import stats

    if len(a) < 2 or len(b) < 2:
        return None
    p = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
    return None if np.isnan(p) else p  # both without spread: no test (NaN is not JSON)


def paired_p(a, b) -> float | None:
    """Two-sided paired t-test p-value of a vs b over the same designs (the stronger test here:
    every arm is scored on the same draw)."""
    from scipy import stats

    if len(a) < 2 or len(a) != len(b):
        return None
    p = float(stats.ttest_rel(a, b).pvalue)
    return None if np.isnan(p) else p  # differences without spread: no test (NaN is not JSON)


REWARD_RATE = "sum of the scaled reward terms per policy step of each iteration's rollout"


def reward_rate(row: dict) -> float | None:
    """The sum of an iteration's logged reward terms (each the mean per policy step of one scaled
    term over its rollout), None where the row logs none. Every iteration has one, unlike the
    training episodes' return, which is logged only when episodes end: a 20 s episode of a policy
    that does not fall ends ~42 iterations into a run. It is the reward before the walking
    reward's clip at zero, which PPO's reward has."""
    terms = [v for k, v in row.items() if k.startswith("reward/")]
    return sum(terms) if terms else None


def curve(folder: Path, metric: str | Callable[[dict], float | None] = reward_rate) -> list[tuple[int, float]]:
    """(env steps, a training metric) per iteration of a run folder that logs it: a metrics key or
    a function of the row; by default the reward rate."""
    read = metric if callable(metric) else (lambda row: row.get(metric))
    return [(r["env_steps"], round(v, 6)) for r in read_metrics(folder) if (v := read(r)) is not None]
