"""Seed 002 Fig. 6: the MAML meta-policy vs a naive multi-task policy (one PPO policy under
spatial design DR) vs specialists (PPO on one design each, one per held-out design), the same
env-step budget per policy; each adapts at the held-out designs by the same inner step
(learning.meta.adaptation_rewards), and the result is the mean reward per env step before and
after 1, 5 and 20 adaptation steps.

All three read the design (the actor's `design` group): seed 002's policy is design-conditioned.
The robot and ground are the preset's walking task; the reward and action space are seed 002's by
default (Preset.maml_reward: Table III's four terms; Preset.maml_action_space: Table I's foot
trajectory generator with residuals, physics.ftg).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from eval.ablate.common import Preset, curve, random_designs, train_arm
from learning.recipes import Recipe

HELD_OUT_SEED = 11  # the held-out designs (a draw of their own, not the meta-training's)
REPORTED_STEPS = (0, 1, 5, 20)  # seed 002 Fig. 6's adaptation steps
WARMUP_ROLLOUTS = 5  # 2.4 s of every episode before step 0: past the start from rest (adaptation_rewards)


def recipes(preset: Preset) -> dict[str, Recipe]:
    """Every policy of the comparison, with the same env steps each (a meta iteration collects
    twice)."""
    base = Recipe(task="walk", robot=preset.maml_robot, layout=preset.layout, nworld=preset.maml_nworld, seed=0,
                  checkpoint_every=preset.checkpoint_every, nshards=preset.nshards, actor_design=True,
                  reward=preset.maml_reward, action_space=preset.maml_action_space)
    meta_iterations = max(1, preset.maml_env_steps // (2 * base.nworld * base.unroll))
    ppo_iterations = 2 * meta_iterations  # the same env steps exactly
    out = {"meta": dataclasses.replace(base, algo="maml", iterations=meta_iterations, meta_designs=preset.maml_meta_designs),
           "naive": dataclasses.replace(base, dr="spatial", iterations=ppo_iterations)}
    for k, xi in enumerate(held_out(preset)):
        out[f"specialist{k}"] = dataclasses.replace(base, dr="none", xi=tuple(float(v) for v in xi), iterations=ppo_iterations)
    return out


def held_out(preset: Preset) -> np.ndarray:
    return random_designs(preset.maml_held_out, HELD_OUT_SEED)


def adaptation(ckpt: Path, recipe: Recipe, xi, preset: Preset, cache: Path, inner_lr: float | None = None) -> list[float]:
    """learning.meta.adaptation_rewards of the policy at `ckpt` at design xi (the training env
    of `recipe` at xi, preset.maml_eval_nworld worlds that start spread over every curriculum
    level of its ground, the same initial levels for every policy: a walking curriculum from the
    start would hold them all on level 0, the flat plane), after WARMUP_ROLLOUTS; inner_lr: another step size
    than meta-training's (0: the no-adaptation control). Cached in `cache` by weights and setting."""
    from learning.checkpoint import load_policy
    from learning.meta import adaptation_rewards
    from learning.meta import meta_config
    from learning.recipes import env_config, train_config
    from learning.train import to_jsonable
    from physics.env import BatchedEnv

    at = dataclasses.replace(recipe, algo="ppo", dr="none", xi=tuple(float(v) for v in xi), nworld=preset.maml_eval_nworld,
                             curriculum_start="all")
    mcfg = meta_config(dataclasses.replace(recipe, algo="maml"))
    step = mcfg.maml if inner_lr is None else dataclasses.replace(mcfg.maml, inner_lr=inner_lr)
    # the whole setting: the env's recipe, the step, its count and the warm-up
    what = json.dumps([to_jsonable(at), preset.maml_adapt_steps, dataclasses.asdict(step), WARMUP_ROLLOUTS]).encode()
    key = hashlib.sha256(what + (Path(ckpt) / "policy.msgpack").read_bytes()).hexdigest()[:16]
    file = Path(cache) / f"adapt-{key}.json"
    if file.is_file():
        return json.loads(file.read_text())["rewards"]
    with BatchedEnv(env_config(at)) as env:
        rewards = adaptation_rewards(load_policy(ckpt), env, train_config(at).ppo, step, preset.maml_adapt_steps,
                                     warmup=WARMUP_ROLLOUTS)
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_suffix(".tmp")
    tmp.write_text(json.dumps({"checkpoint": str(ckpt), "xi": list(at.xi), "rewards": rewards}))
    tmp.replace(file)
    return rewards


def maml(out: Path, preset: Preset, progress=None) -> dict:
    """Train (resumably) every policy, adapt each at the held-out designs, compare."""
    plan, designs = recipes(preset), held_out(preset)
    from learning.meta import meta_config
    from learning.train import to_jsonable

    ckpts = {}
    for name, recipe in plan.items():
        if progress:
            progress(f"maml: training {name}")
        ckpts[name] = train_arm(recipe, out / name)
    steps = [k for k in REPORTED_STEPS if k <= preset.maml_adapt_steps]
    per_design = []
    for k, xi in enumerate(designs):
        if progress:
            progress(f"maml: adapting at held-out design {k}")
        row = {"xi": [round(float(v), 4) for v in xi]}
        for arm, name in (("meta", "meta"), ("naive", "naive"), ("specialist", f"specialist{k}")):
            rewards = adaptation(ckpts[name], plan[name], xi, preset, out)
            control = adaptation(ckpts[name], plan[name], xi, preset, out, inner_lr=0.0)
            row[arm] = {"rewards": [round(r, 5) for r in rewards], "control": [round(r, 5) for r in control],
                        **{f"after_{s}": round(rewards[s], 5) for s in steps}}
        per_design.append(row)
    mean = {arm: {f"after_{s}": round(float(np.mean([r[arm][f"after_{s}"] for r in per_design])), 5) for s in steps}
            for arm in ("meta", "naive", "specialist")}
    control = {arm: {f"after_{s}": round(float(np.mean([r[arm]["control"][s] for r in per_design])), 5) for s in steps}
               for arm in ("meta", "naive", "specialist")}
    at = max(s for s in steps if s <= 5)  # the targets' step (5; fewer in a small preset)
    m = mean["meta"][f"after_{at}"]
    # only the meta-policy was trained to take the inner step: for the PPO-trained naive policy
    # and the specialists it may hurt, so each is judged by the better of its adapted and its
    # unadapted (control) rewards at that step
    ref = {arm: _better(per_design, arm, at) for arm in ("naive", "specialist")}
    n, s = ref["naive"]["mean"], ref["specialist"]["mean"]
    # the specialists are trained for their design: their own unadapted reward, and their best over k
    s0 = mean["specialist"]["after_0"]
    s_best = max(float(np.mean([r["specialist"]["rewards"][k] for r in per_design])) for k in range(preset.maml_adapt_steps + 1))
    meta_at = [r["meta"]["rewards"][at] for r in per_design]
    gap = _gap(m, s)
    mcfg = meta_config(plan["meta"])
    return {
        "ablation": "maml", "preset": dataclasses.asdict(preset), "budget": maml_budget(preset, plan),
        "meta_learning": {**to_jsonable(mcfg), "second_order": not mcfg.maml.first_order,
                          "inner_data": "the outer epochs after the first re-adapt on the inner data collected "
                                        "with the iteration's starting weights (no importance weights)"},
        "held_out": per_design, "mean": mean, "control_mean": control, "compared_at_step": at,
        "references": ref,
        # per held-out design, meta minus the reference (the same design, the same episodes' start)
        "meta_minus_naive": [round(a - b, 5) for a, b in zip(meta_at, ref["naive"]["per_design"])],
        "meta_minus_specialist": [round(a - b, 5) for a, b in zip(meta_at, ref["specialist"]["per_design"])],
        "meta_beats_naive": m > n, "meta_vs_specialist": gap, "meta_vs_specialist_unadapted": _gap(m, s0),
        "meta_vs_specialist_best": _gap(m, s_best), "warmup_rollouts": WARMUP_ROLLOUTS,
        "targets": {"meta_beats_naive": m > n, "meta_within_10pct_of_specialists": gap is not None and gap >= -0.1,
                    "designs": len(per_design),
                    "note": "one 24-step rollout per design and step, no interval: a sign over few designs"},
        # the meta loop (learning.meta) logs no reward terms: episode returns, for every arm alike
        "curves": {name: curve(out / name, "train/episode_return") for name in plan}, "curve": "training episode return",
        "reward": "mean training reward per env step of the rollout after k adaptation steps (learning.meta)",
        "setting": (f"{preset.maml_robot} walking ({preset.layout} layout), reward {preset.maml_reward}, action space "
                    f"{preset.maml_action_space}, design-conditioned actors; adaptation in each policy's training env "
                    f"at the held-out design, {preset.maml_eval_nworld} worlds starting spread over every level of its ground, "
                    f"after {WARMUP_ROLLOUTS} rollouts of warm-up; control: the same without adaptation (step size 0); "
                    f"the held-out designs are unseen draws from the training box [0.6, 1.4]^4 (seed {HELD_OUT_SEED}), "
                    "not designs outside it"),
        "paper": {"claim": "after a few adaptation steps the meta-policy beats the naive multi-task policy and nears "
                           "the specialists (seed 002 Fig. 6)", "target": "meta >= naive and within 10 % of specialists at 5"},
    }


def _better(per_design: list[dict], arm: str, step: int) -> dict:
    """An arm's reward at `step`: adapted or unadapted (control), whichever has the larger mean
    over the designs."""
    adapted = [r[arm]["rewards"][step] for r in per_design]
    control = [r[arm]["control"][step] for r in per_design]
    use = "adapted" if np.mean(adapted) >= np.mean(control) else "control"
    values = adapted if use == "adapted" else control
    return {"uses": use, "mean": round(float(np.mean(values)), 5), "per_design": [round(float(v), 5) for v in values]}


def _gap(value: float, ref: float) -> float | None:
    """(value - ref) / |ref|, the meta-policy's relative distance to a reference reward."""
    return round((value - ref) / abs(ref), 4) if ref else None


def maml_budget(preset: Preset, plan: dict[str, Recipe]) -> dict:
    from learning.meta import meta_config
    from learning.recipes import train_config

    steps = {name: r.nworld * r.unroll * r.iterations * (2 if r.algo == "maml" else 1) for name, r in plan.items()}
    mcfg = meta_config(plan["meta"])
    # a design set serves `keep` outer iterations (learning.meta): the meta-policy trains on far
    # fewer designs than the naive policy, which draws one per episode
    distinct = -(-plan["meta"].iterations // mcfg.keep) * mcfg.designs
    ppo = {name: train_config(r).ppo for name, r in plan.items()}
    updates = {name: r.iterations * (meta_config(r).epochs if r.algo == "maml" else ppo[name].epochs * ppo[name].minibatches)
               for name, r in plan.items()}
    return {"env_steps_per_policy": steps, "optimizer_steps_per_policy": updates,
            "meta_designs_per_iteration": preset.maml_meta_designs, "meta_design_set_kept_iterations": mcfg.keep,
            "meta_training_designs": distinct,
            "held_out_designs": preset.maml_held_out, "adaptation_steps": preset.maml_adapt_steps,
            "adaptation_worlds": preset.maml_eval_nworld}
