"""`cli <command>`: argument parsing and display only; each command calls into a layer.

Commands: export, bench {sim,train}, pretrain, finetune, eval, search (as they exist).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Annotated, Literal

# No XLA_FLAGS here: --xla_cpu_enable_concurrency_optimized_scheduler=false (needed only for
# jit(vmap(mjx.step)), which this project does not run: physics is MuJoCo-Warp) slowed the PPO
# update by 20%.
os.environ.setdefault("WARP_CACHE_PATH", str(Path.home() / ".cache" / "warp"))
# XLA executables persist too: every env of a search (one per fine-tune) jits the same functions.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path.home() / ".cache" / "jax"))

import tyro  # noqa: E402


class UserError(Exception):
    """Bad input: printed as one line, exit status 2."""


def export(
    xi: str,
    out: Path,
    robot: str = "lite3",
    urdf: Path | None = None,
    names: Path | None = None,
) -> None:
    """Write the robot morphed to design xi as MJCF (.xml) or URDF (.urdf).

    Args:
        xi: design 'front_thigh,front_shank,hind_thigh,hind_shank', each in [0.6, 1.4].
        out: output path ending in .xml or .urdf.
        robot: registered robot whose constants (gains, pose) to use.
        urdf: another 12-DoF quadruped URDF (needs --names).
        names: JSON name map for --urdf ({"base": ..., "legs": {"FL": {...}, ...}}).
    """
    from physics.robot import NameMap, load_urdf, parse_xi
    from physics.robots import get
    from physics.scene import SceneConfig
    from physics.world import WorldSpec, export as write

    design = parse_xi(xi)
    cfg = get(robot)
    if urdf is not None:
        if names is None:
            raise UserError("--urdf needs --names, a JSON name map")
        try:
            name_map = NameMap.from_dict(json.loads(Path(names).read_text()))
        except (OSError, json.JSONDecodeError) as err:
            raise UserError(f"cannot read name map {names}: {err}") from None
        cfg = dataclasses.replace(cfg, urdf=Path(urdf), names=name_map)
        nominal = load_urdf(urdf, name_map)
    else:
        nominal = cfg.load()
    path = write(WorldSpec(cfg, SceneConfig(layout="flat")), nominal, design, out)
    print(json.dumps({"out": str(path), "xi": design.tolist(), "robot": nominal.name}))


def bench(
    target: Annotated[Literal["sim", "train"], tyro.conf.Positional],
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
    nworld: int = 4096,
    policy_steps: int = 40,
    scan: bool = True,
    device: str = "cpu",
    out: Path | None = None,
) -> None:
    """Throughput benchmarks; the last printed line is one JSON object.

    Args:
        target: 'sim' (batched env vs native MuJoCo) or 'train' (PPO end to end vs env only).
        json_output: print only the JSON line.
        nworld: worlds of the batched env.
        policy_steps: timed policy steps.
        scan: include the height scan.
        device: Warp device ('cpu', 'cuda:0').
        out: also write the JSON here (results/bench_<target>.json feeds `cli report`).
    """
    if target == "sim":
        from eval.bench import SimBenchConfig, bench_sim

        result = bench_sim(SimBenchConfig(nworld=nworld, policy_steps=policy_steps, scan=scan, device=device))
    else:
        from eval.bench import TrainBenchConfig, bench_train

        result = bench_train(TrainBenchConfig(nworld=nworld, device=device))
    if out is not None:
        from eval.report import write_result

        write_result(out, result, command=" ".join(["cli", *sys.argv[1:]]))
    if not json_output:
        for k, v in result.items():
            print(f"{k:>24}: {v}")
    print(json.dumps(result))


def report(readme: Path = Path("README.md"), results: Path = Path("results")) -> None:
    """Regenerate the README's result blocks from results/*.json (never typed by hand).

    Args:
        readme: the file with <!-- result:NAME --> ... <!-- /result:NAME --> blocks.
        results: folder of NAME.json files written by the commands.
    """
    from eval.report import update_readme

    changed = update_readme(readme, results)
    print(json.dumps({"updated": changed}))


def _run_training(recipe, out: Path, resume: bool, init_policy: Path | None, label: str) -> None:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from learning.recipes import env_config, train_config
    from learning.train import to_jsonable, train
    from physics.env import BatchedEnv

    recipe = recipe.validate()
    env_cfg, train_cfg = env_config(recipe), train_config(recipe)
    with BatchedEnv(env_cfg) as env, Progress(
        TextColumn(f"[bold]{label}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
    ) as bar:
        task = bar.add_task(label, total=train_cfg.iterations, info="starting")

        def progress(it, row):
            info = (
                f"{row['train/steps_per_s']:.0f} steps/s  return {row.get('train/episode_return', float('nan')):.2f}  "
                f"len {row.get('train/episode_length', float('nan')):.0f}  level {row.get('env/level_mean', 0):.2f}"
            )
            bar.update(task, completed=it, info=info)

        state, _ = train(
            env, recipe.nworld, train_cfg, out,
            config_record={"recipe": to_jsonable(recipe), "env": to_jsonable(env_cfg)},
            resume=resume, init_policy=init_policy, progress=progress,
            meta={"recipe": to_jsonable(recipe)},
        )
    print(json.dumps({"run": str(out), "iterations": int(state.iteration), "checkpoint": str(out / "checkpoint")}))


def _recipe_of_run(run: Path):
    from learning.recipes import Recipe

    config = run / "config.json"
    if not config.is_file():
        raise UserError(f"cannot resume {run}: {config} is missing")
    try:
        stored = json.loads(config.read_text())["recipe"]
    except (json.JSONDecodeError, KeyError) as err:
        raise UserError(f"cannot resume {run}: {config} is corrupt ({err})") from None
    return Recipe(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items()})


def pretrain(
    out: Path = Path("runs/pretrain"),
    task: str = "walk",
    layout: Literal["flat", "rough", "parkour"] = "rough",
    nworld: int = 4096,
    iterations: int = 1500,
    dr: Literal["spatial", "temporal", "none"] = "spatial",
    gamma: float = 0.98,
    network: Literal["mlp", "gru"] = "mlp",
    actor_design: bool = False,
    seed: int = 0,
    checkpoint_every: int = 25,
    resume: Path | None = None,
    init: Path | None = None,
    device: str = "cpu",
) -> None:
    """Pre-train one policy across leg scales (spatial DR over xi ~ U(0.6, 1.4)^4, gamma_reg).

    Args:
        out: run folder (config.json, metrics.jsonl, checkpoint/, curve.png).
        task: walk | long_jump | high_jump | multi | leap | climb | crawl | tilt | stairs | run.
        layout: scene layout for walk (rough: flat + heightfields under the curriculum).
        nworld: parallel worlds.
        iterations: PPO iterations in total (a resumed run counts the ones done).
        dr: spatial | temporal | none (seed 000 Table 1).
        gamma: discount; 0.98 = discount regularisation, 0.99 standard.
        network: mlp | gru.
        actor_design: the actor observes the leg scales xi too (a design-conditioned policy;
            with --init from a policy without them, their first-layer weights start at zero).
        seed: RNG seed.
        checkpoint_every: iterations between checkpoints.
        resume: continue this run folder from its latest checkpoint (its own config).
        init: start from this policy's weights and normalisers (e.g. walking -> jumping).
        device: Warp device.
    """
    from learning.checkpoint import load_policy
    from learning.recipes import Recipe

    if resume is not None:
        recipe = dataclasses.replace(_recipe_of_run(resume), iterations=iterations)
        _run_training(recipe, resume, True, None, "pretrain")
        return
    recipe = Recipe(task=task, layout=layout, nworld=nworld, iterations=iterations, dr=dr, gamma=gamma,
                    network=network, actor_design=actor_design, seed=seed, checkpoint_every=checkpoint_every, device=device)
    if (out / "checkpoint").exists():
        raise UserError(f"{out} already holds a run; pass --resume {out} or another --out")
    if init is not None:
        load_policy(init)  # a missing or corrupt checkpoint fails before any world is built
    _run_training(recipe, out, False, init, "pretrain")


def finetune(
    checkpoint: Path,
    xi: str,
    out: Path | None = None,
    task: str | None = None,
    iterations: int = 400,
    nworld: int = 1024,
    gamma: float = 0.99,
    size: float | None = None,
    seed: int = 0,
    device: str = "cpu",
) -> None:
    """Fine-tune a pre-trained policy for one design: DR off, hardest curriculum level.

    Args:
        checkpoint: pre-trained checkpoint folder.
        xi: the design 'a,b,c,d'.
        out: run folder (default runs/finetune-<xi>).
        task: task (default: the checkpoint's).
        iterations: PPO iterations (seed 000: ~400).
        nworld: parallel worlds, all with this design.
        gamma: discount while fine-tuning.
        size: obstacle size, m (gap width / box height); default the hardest level.
        seed: RNG seed.
        device: Warp device.
    """
    from learning.checkpoint import load_policy
    from physics.robot import parse_xi

    design = parse_xi(xi)
    policy = load_policy(checkpoint)
    base = _recipe_from_meta(policy.meta)
    recipe = dataclasses.replace(
        base, task=task or base.task, nworld=nworld, iterations=iterations, dr="none",
        xi=tuple(float(v) for v in design), gamma=gamma, seed=seed, hardest=True, device=device,
        obstacle_size=size,
    )
    out = out or Path("runs") / ("finetune-" + "_".join(f"{v:.3f}" for v in design))
    _run_training(recipe, out, (out / "checkpoint").exists(), checkpoint, "finetune")


def _recipe_from_meta(meta: dict):
    from learning.recipes import Recipe

    stored = meta.get("recipe", {})
    return Recipe(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k in Recipe.__dataclass_fields__})


def evaluate(
    checkpoint: Path,
    task: str = "walk",
    xi: str = "1,1,1,1",
    episodes: int = 16,
    command: float = 0.8,
    episode_s: float | None = None,
    layout: str = "flat",
    size: float | None = None,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
    table: bool = False,
    rerun: Path | None = None,
    out: Path | None = None,
    seed: int = 0,
    device: str = "cpu",
) -> None:
    """Evaluate a checkpoint at one design; the last printed line is JSON.

    Args:
        checkpoint: checkpoint folder (assets/policies/<name> or a run's checkpoint/).
        task: walk | long_jump | high_jump | ...
        xi: design 'a,b,c,d'.
        episodes: episodes (one world each).
        command: forward velocity command, m/s.
        episode_s: episode length, s (default 20 walking, 8 on an obstacle track, as in training).
        layout: scene layout for walk.
        size: obstacle size, m (gap width / box height); default the hardest training level.
        json_output: print only the JSON line.
        table: long_jump / high_jump: success rate per gap width (0.3-0.9 m) / box height (0.2-0.7 m).
        rerun: write a Rerun recording (.rrd) of the first two episodes.
        out: also record the result here (e.g. assets/policies/NAME/eval/xi_1_1_1_1.json, read by the model card).
        seed: RNG seed.
        device: Warp device.
    """
    from eval.rollout import EvalConfig, evaluate as run_eval
    from physics.robot import parse_xi

    design = parse_xi(xi)
    if size is not None and not 0.0 < size <= 1.5:
        raise UserError(f"--size must be in (0, 1.5] m, got {size}")
    cfg = EvalConfig(task=task, xi=tuple(design.tolist()), episodes=episodes, command_vx=command,
                     episode_s=episode_s or (20.0 if task == "walk" else 8.0), layout=layout,
                     obstacle_size=size, seed=seed, device=device,
                     rerun=str(rerun) if rerun is not None else None)
    if table:
        from eval.jump import format_table, sweep
        from eval.rollout import eval_env_config

        _, env_cfg = eval_env_config(str(checkpoint), cfg)
        result = sweep(str(checkpoint), task, design, episodes, env_cfg, seed)
        if not json_output:
            print(format_table(result))
    else:
        result = run_eval(str(checkpoint), cfg)
    if out is not None:
        from eval.report import write_model_card, write_result

        write_result(out, result, command=" ".join(["cli", *sys.argv[1:]]))
        if (out.parent.parent / "training.json").is_file():
            write_model_card(out.parent.parent)
    if not json_output:
        for k, v in result.items():
            print(f"{k:>28}: {v}")
    print(json.dumps(result))


def ship(run: Path, name: str, dest: Path = Path("assets/policies")) -> None:
    """Copy a run's latest policy (no optimiser state) to DEST/NAME with a model card.

    Args:
        run: run folder of `cli pretrain` / `cli finetune`.
        name: policy name, e.g. walk-pretrained.
        dest: where shipped policies live.
    """
    from eval.report import ship_policy

    path = ship_policy(run, dest / name)
    print(json.dumps({"policy": str(path)}))


def search(
    task: str = "long_jump",
    budget: int = 20,
    out: Path = Path("runs/search"),
    optimizer: Literal["bo", "random", "grid"] = "bo",
    checkpoint: Path = Path("assets/policies/jump-pretrained"),
    finetune_iterations: int = 5,
    finetune_nworld: int = 512,
    eval_robots: int | None = None,
    size: float | None = 0.6,
    objective: Literal["return", "success"] = "return",
    confirm_episodes: int = 0,
    grid: int | None = None,
    seed: int = 0,
    device: str = "cpu",
    result: Path | None = None,
) -> None:
    """GP-BO (or random/grid) over leg scales; fitness = mean return (or success rate) after fine-tuning at xi.

    Args:
        task: long_jump | high_jump | multi | walk | ...
        budget: designs to evaluate (the default design is evaluated once more, as reference).
        out: search folder: record.jsonl (durable, resumable), fine-tune runs, plots, summary.json.
        optimizer: bo | random | grid.
        checkpoint: the pre-trained policy.
        finetune_iterations: PPO iterations per candidate (seed 000: ~400; the default keeps the
            whole search under 30 minutes on a 2-core CPU).
        finetune_nworld: worlds while fine-tuning.
        eval_robots: robots M whose mean cumulative reward is the fitness (default: the
            fine-tune's worlds, one episode each, on the same env).
        size: obstacle size of fine-tuning and fitness, m (gap width / box height); 0.6 m is the
            gap of the co-design target; pass None for the hardest curriculum level.
        objective: fitness = mean cumulative reward (return, seed 000) or obstacle success rate.
        confirm_episodes: at the end, re-measure the best and the default design on this many
            fresh episodes each (the best was picked on noisy scores); 0: skip.
        grid: evaluate the full grid^4 designs instead and draw the heatmap (seed 000 Fig. 3).
        seed: RNG seed of the optimiser and the fine-tunes.
        device: Warp device.
        result: also write the final JSON here with the command (results/NAME.json feeds `cli report`).
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from design.run import SearchConfig, run_search

    cfg = SearchConfig(task=task, budget=budget, out=out, optimizer=optimizer, checkpoint=str(checkpoint),
                       finetune_iterations=finetune_iterations, finetune_nworld=finetune_nworld,
                       eval_robots=eval_robots or finetune_nworld, obstacle_size=size, objective=objective,
                       confirm_episodes=confirm_episodes, grid=grid, seed=seed, device=device).validate()
    with Progress(TextColumn("[bold]search"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn()) as bar:
        job = bar.add_task("search", total=cfg.total(), info="")

        def progress(count, entry, summary):
            bar.update(job, completed=count, info=f"last {entry['fitness']:.2f}  best {summary['best_fitness']:.2f}")

        final = run_search(cfg, progress)
    if result is not None:
        from eval.report import write_result

        write_result(result, final, command=" ".join(["cli", *sys.argv[1:]]))
    print(json.dumps(final))


COMMANDS = {
    "search": search,
    "ship": ship,
    "export": export,
    "bench": bench,
    "report": report,
    "pretrain": pretrain,
    "finetune": finetune,
    "eval": evaluate,
}


def main(argv: list[str] | None = None) -> int:
    from design.record import RecordError
    from learning.checkpoint import CheckpointError
    from physics.robot import DesignError, RobotDescriptionError

    argv = sys.argv[1:] if argv is None else argv
    try:
        tyro.extras.subcommand_cli_from_dict(COMMANDS, args=argv, prog="cli")
    except (UserError, DesignError, RobotDescriptionError, CheckpointError, RecordError, KeyError, ValueError, FileNotFoundError) as err:
        message = err.args[0] if err.args else str(err)
        print(f"error: {message}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
