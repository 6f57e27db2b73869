"""Evaluation rollouts of a checkpoint on the same physics as training.

Each world runs one episode at a fixed design (leg scales xi, or a modular-leg policy's genes)
under one evaluation condition
(learning.conditions.EvalCondition: command, episode length, friction / mass randomisation,
obstacle size and start); a world that falls before the time-out counts as not surviving.
Figures per world are taken over its first episode only.
"""

from __future__ import annotations

import dataclasses

from learning import checkpoint
from learning.conditions import EvalCondition
from learning.evaluate import run_episodes, seed003_metrics
from learning.recipes import Recipe, condition_env, skill_task, stated_condition
from physics.env import BatchedEnv
from physics.episode import obstacle_sizes
from physics.robot import validate_xi


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    task: str = "walk"
    xi: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    # a modular-leg policy's design instead of xi: genes (3N,) for every leg or (6N,) front then
    # hind (learning.recipes.design_fields); None: xi
    genes: tuple[float, ...] | None = None
    episodes: int = 16  # worlds, one episode each
    condition: EvalCondition = EvalCondition()
    seed: int = 0
    device: str = "cpu"
    rerun: str | None = None  # write a Rerun recording of the first worlds here


def eval_recipe(policy: checkpoint.Policy, cfg: EvalConfig) -> Recipe:
    """The recipe the policy was trained with, set to the evaluated task (a skill teacher keeps
    its skill where it meets the task's obstacles: learning.recipes.skill_task) and device, on hard
    dynamics: a soft-stage policy (seed 001) is measured where it must work, with real collisions."""
    base = Recipe.from_record(policy.meta.get("recipe", {}))
    return dataclasses.replace(base, task=skill_task(base.task, cfg.task), device=cfg.device, nshards=None,
                               soft=False).validate()


def eval_env_config(checkpoint_dir: str, cfg: EvalConfig):
    """(policy, env config): the env the checkpoint was trained on under cfg.condition at cfg.xi
    (or cfg.genes)."""
    policy = checkpoint.load_policy(checkpoint_dir)
    design = cfg.xi if cfg.genes is None else cfg.genes
    return policy, condition_env(eval_recipe(policy, cfg), cfg.condition, design, cfg.episodes)


def evaluate(checkpoint_dir: str, cfg: EvalConfig) -> dict:
    design = {"xi": [float(x) for x in validate_xi(cfg.xi)]} if cfg.genes is None else {}
    policy, env_cfg = eval_env_config(checkpoint_dir, cfg)
    if cfg.genes is not None:  # as the env holds them: (6N,) front then hind
        design = {"genes": [float(g) for g in env_cfg.dr.fixed_genes]}
    with BatchedEnv(env_cfg) as env:
        tracer = None
        if cfg.rerun is not None:
            from eval.trace import Tracer

            tracer = Tracer(env, cfg.rerun)
        ep = run_episodes(policy, env, cfg.seed, on_step=tracer)
        if tracer is not None:
            tracer.close()
    distance = ep.progress_m
    seed003 = seed003_metrics([ep])  # one definition, the search's objective "seed003" too
    recipe = eval_recipe(policy, cfg)
    if recipe.task == "walk":
        obstacle = {}
    elif recipe.task == "run":  # flat ground: success is the pace to the time-out, no obstacle to fall at
        obstacle = {"success_rate": float(ep.success.mean()), "speed_fraction": float(ep.speed_fraction().mean())}
    else:
        obstacle = {"success_rate": float(ep.success.mean()), "outcomes": ep.outcomes(),
                    "obstacle_size_m": obstacle_sizes(env_cfg)}
    return {
        "task": recipe.task,
        **({"requested_task": cfg.task} if cfg.task != recipe.task else {}),  # a skill teacher kept its skill
        **design,
        "episodes": cfg.episodes,
        "survival_rate": float(ep.survived.mean()),
        "forward_velocity_mps": seed003["speed_m_s"],
        "command_velocity_mps": cfg.condition.command_vx,
        "mean_return": float(ep.returns.mean()),
        "mean_episode_s": float(ep.duration_s.mean()),
        "distance_m": float(distance.mean()),
        "stability": seed003["stability"],
        "energy_efficiency_m_per_j": seed003["energy_efficiency_m_per_j"],
        **obstacle,
        "constraints": ep.constraints,  # capacity use; overflow_world_steps > 0: contacts or rows were dropped
        "condition": stated_condition(recipe, cfg.condition),
    }
