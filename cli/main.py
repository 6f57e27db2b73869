"""`cli <command>`: argument parsing and display only; each command calls into a layer.

Commands: export, bench {sim,train,peer}, pretrain, finetune, eval, search (as they exist).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import sys
from pathlib import Path
from typing import Annotated, Literal

# No XLA_FLAGS here: --xla_cpu_enable_concurrency_optimized_scheduler=false (needed only for
# jit(vmap(mjx.step)), which this project does not run: physics is MuJoCo-Warp) slowed the PPO
# update by 20%.
os.environ.setdefault("WARP_CACHE_PATH", str(Path.home() / ".cache" / "warp"))
# XLA executables persist too: every env of a search (one per fine-tune) jits the same functions.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path.home() / ".cache" / "jax"))
# most of an eval's jits compile in 0.1-1 s: below the default threshold (1 s) they are compiled again
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")

import tyro  # noqa: E402

from learning.conditions import CODESIGN_CONDITION, EvalCondition  # noqa: E402  (light: the flags' defaults)
from physics.engines import ENGINES, SOLVER_NAMES  # noqa: E402  (imports nothing)


class UserError(Exception):
    """Bad input: printed as one line, exit status 2."""


def _robot(name: str):
    """The RobotConfig of --robot (a built-in name or a .toml robot file); bad input is a UserError."""
    from physics.robots import get

    try:
        return get(name)
    except KeyError as err:
        raise UserError(err.args[0]) from None


def export(
    out: Path,
    xi: str | None = None,
    robot: str = "lite3",
    urdf: Path | None = None,
    names: Path | None = None,
    modular: Path | None = None,
    genes: str | None = None,
) -> None:
    """Write the robot morphed to design xi as MJCF (.xml) or URDF (.urdf), or with modular legs
    (seed 003, physics/modular.py) as MJCF.

    Args:
        xi: design 'front_thigh,front_shank,hind_thigh,hind_shank', each in [0.6, 1.4].
        out: output path ending in .xml or .urdf.
        robot: a built-in robot (lite3, anymal_like) or a robot file my_robot.toml (URDF, name
            map, pose, gains, eta, action scale, camera: physics/robots/robot_file.py).
        urdf: another 12-DoF quadruped URDF (needs --names), with --robot's constants.
        names: JSON name map for --urdf ({"base": ..., "legs": {"FL": {...}, ...}}).
        modular: a modular-leg design JSON ({"genes": [l1, theta1, k1, ...] or [[front], [hind]],
            optional ModularConfig fields such as "n_thigh"}), instead of --xi.
        genes: the modular genes 'l1,theta1,k1,...' for every leg (m, rad, N m/rad), instead of --xi.
    """
    from physics.robot import NameMap, load_urdf, parse_xi
    from physics.scene import SceneConfig
    from physics.world import WorldSpec, export as write

    if sum(v is not None for v in (xi, modular, genes)) != 1:
        raise UserError("give one of --xi (leg scales), --modular design.json or --genes (modular legs)")
    design = parse_xi(xi) if xi is not None else None
    if Path(out).suffix not in (".xml", ".urdf"):
        raise UserError(f"--out must end in .xml (MJCF) or .urdf, got {Path(out).name!r}")
    cfg = _robot(robot)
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
    if design is None:
        from physics.modular import export_modular, load_design

        if genes is not None:
            modular = {"genes": _parse_genes(genes)}
        layout, leg_cfg = load_design(modular)
        path = export_modular(nominal, cfg, layout, leg_cfg, out)
        print(json.dumps({"out": str(path), "genes": layout.tolist(), "robot": nominal.name}))
        return
    path = write(WorldSpec(cfg, SceneConfig(layout="flat")), nominal, design, out)
    print(json.dumps({"out": str(path), "xi": design.tolist(), "robot": nominal.name}))


def bench(
    target: Annotated[Literal["sim", "train", "peer", "render"], tyro.conf.Positional],
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
    nworld: int | None = None,
    policy_steps: int = 40,
    scan: bool = True,
    device: str = "cpu",
    out: Path | None = None,
) -> None:
    """Throughput benchmarks; the last printed line is one JSON object.

    Args:
        target: 'sim' (batched env vs native MuJoCo), 'train' (PPO end to end vs env only) or
            'peer' (brax PPO on MJX, in a venv of its own made on first use, then ours: the ratio)
            or 'render' (the head depth camera's frames/s vs physics steps/s on the parkour track).
        json_output: print only the JSON line.
        nworld: worlds of the batched env (default 4096; render: 256, the distillation's).
        policy_steps: timed policy steps.
        scan: include the height scan.
        device: Warp device ('cpu', 'cuda:0').
        out: also write the JSON here (results/bench_<target>.json feeds `cli report`).
    """
    if target == "render":
        from eval.bench import RenderBenchConfig, bench_render

        result = bench_render(RenderBenchConfig(nworld=nworld or 256, device=device))
    elif target == "sim":
        from eval.bench import SimBenchConfig, bench_sim

        nworld = nworld or 4096
        result = bench_sim(SimBenchConfig(nworld=nworld, policy_steps=policy_steps, scan=scan, device=device))
    elif target == "train":
        from eval.bench import TrainBenchConfig, bench_train

        nworld = nworld or 4096
        result = bench_train(TrainBenchConfig(nworld=nworld, device=device))
    else:
        if device != "cpu":
            raise UserError("bench peer runs on the CPU (the peer venv installs CPU JAX); drop --device")
        from eval.peer import PeerBenchConfig, bench_peer

        nworld = nworld or 4096
        result = bench_peer(PeerBenchConfig(nworld=nworld))
    if out is not None:
        _record(out, result)
    if not json_output:
        for k, v in result.items():
            print(f"{k:>24}: {v}")
    print(json.dumps(result))


def report(readme: Path = Path("README.md"), results: Path = Path("results"),
           policies: Path = Path("assets/policies")) -> None:
    """Regenerate the README's result blocks from results/*.json, every shipped policy's model
    card from its training.json and eval/*.json, and docs/results.md from results/ablate_*.json
    (never typed by hand; stale ones flagged).

    Args:
        readme: the file with <!-- result:NAME --> ... <!-- /result:NAME --> blocks.
        results: folder of NAME.json files written by the commands.
        policies: folder of shipped policies (each with training.json).
    """
    from eval.report import update_readme, write_model_card
    from eval.results_page import write_results_page

    if not Path(readme).is_file():
        raise UserError(f"{readme} not found")
    changed = update_readme(readme, results)
    cards = sorted(str(write_model_card(p.parent)) for p in Path(policies).glob("*/training.json"))
    page = write_results_page(results, Path(readme).parent / "docs")
    print(json.dumps({"updated": changed, "model_cards": cards, "results_page": str(page) if page else None}))


def _parse_genes(text: str) -> list[float]:
    """--genes 'l1,theta1,k1,...' as numbers; their count and bounds are checked where they are used."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise UserError(f"--genes must be comma-separated numbers, got {text!r}") from None


def _run_training(recipe, out: Path, resume: bool, init_policy: Path | None, label: str,
                  record: dict | None = None, camera_scan_x: float | None = None) -> None:
    """camera_scan_x: the actor reads the camera's view of the scan (learning.camera_scan) with
    the rows nearer than this out of view; its network is init_policy's (a new run) or the run's."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from learning import camera_scan
    from learning.checkpoint import load_policy
    from learning.recipes import env_config, train_config
    from learning.train import to_jsonable, train
    from physics.env import BatchedEnv

    recipe = recipe.validate()
    env_cfg, train_cfg = env_config(recipe), train_config(recipe)
    if recipe.algo == "maml":
        _run_meta_training(recipe, out, resume, label)
        return
    wrap = (lambda env: env) if camera_scan_x is None else (lambda env: camera_scan.CameraScanEnv(env, camera_scan_x, seed=recipe.seed))
    if camera_scan_x is not None:
        if resume:
            net = load_policy(out / "checkpoint").network
        else:
            out.mkdir(parents=True, exist_ok=True)
            init_policy = camera_scan.camera_start(init_policy, out / "camera-start")
            net = load_policy(init_policy).network
        train_cfg = dataclasses.replace(train_cfg, network=net)
        record = {**(record or {}), "camera_scan": {"x": camera_scan_x}}
    with BatchedEnv(env_cfg) as base, Progress(
        TextColumn(f"[bold]{label}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
    ) as bar:
        task = bar.add_task(label, total=train_cfg.iterations, info="starting")
        env = wrap(base)

        def progress(it, row):
            info = (
                f"{row['train/steps_per_s']:.0f} steps/s  return {row.get('train/episode_return', float('nan')):.2f}  "
                f"len {row.get('train/episode_length', float('nan')):.0f}  level {row.get('env/level_mean', 0):.2f}"
            )
            bar.update(task, completed=it, info=info)

        state, _ = train(
            env, recipe.nworld, train_cfg, out,
            config_record={"recipe": to_jsonable(recipe), "env": to_jsonable(env_cfg), **(record or {})},
            resume=resume, init_policy=init_policy, progress=progress,
            meta={"recipe": to_jsonable(recipe), **({} if camera_scan_x is None else {"camera_scan": {"x": camera_scan_x}})},
        )
    print(json.dumps({"run": str(out), "iterations": int(state.iteration), "checkpoint": str(out / "checkpoint")}))


def _run_meta_training(recipe, out: Path, resume: bool, label: str) -> None:
    from learning.meta import train_meta
    from learning.meta import design_env, meta_config
    from learning.recipes import env_config, train_config
    from learning.train import to_jsonable
    from physics.env import BatchedEnv

    mcfg = meta_config(recipe)

    def progress(it, row):
        print(f"{label} {it}/{recipe.iterations}  reward/step before {row['meta/inner_reward']:.3f} "
              f"after adaptation {row['meta/outer_reward']:.3f}", file=sys.stderr, flush=True)

    state, _ = train_meta(lambda designs: BatchedEnv(design_env(recipe, designs)), recipe.nworld, train_config(recipe),
                          mcfg, out, config_record={"recipe": to_jsonable(recipe), "env": to_jsonable(env_config(recipe))},
                          resume=resume, progress=progress, meta={"recipe": to_jsonable(recipe)})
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
    return Recipe.from_record(stored)


def pretrain(
    out: Path = Path("runs/pretrain"),
    task: str = "walk",
    layout: Literal["flat", "rough", "parkour"] = "rough",
    nworld: int = 4096,
    iterations: int = 1500,
    dr: Literal["spatial", "temporal", "none"] = "spatial",
    gamma: float = 0.98,
    network: Literal["mlp", "gru"] = "mlp",
    gru_size: int = 128,
    soft: bool = False,
    actor_design: bool = False,
    seed: int = 0,
    checkpoint_every: int = 25,
    resume: Path | None = None,
    init: Path | None = None,
    init_std: float | None = None,
    perception: float | None = None,
    energy: float | None = None,
    curriculum_start: Literal["easiest", "all"] | None = None,
    robot: str = "lite3",
    algo: Literal["ppo", "maml"] = "ppo",
    meta_designs: int = 8,
    inner_lr: float = 0.05,
    first_order: bool = False,
    reward: str = "task",
    action_space: str = "joint",
    modular_segments: int | None = None,
    modular_thigh: int | None = None,
    solver: Literal[SOLVER_NAMES] | None = None,
    camera_scan: bool = False,
    camera_scan_x: float = 0.75,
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
        gru_size: GRU width (seed 001's skill teachers: 256).
        soft: skills with obstacles (climb, leap, crawl, tilt; run trains on hard dynamics only): the soft-dynamics stage - obstacles do not
            collide and a penetration penalty pays instead; train the hard stage after it with
            --init from this run's checkpoint.
        actor_design: the actor observes the leg scales xi too (a design-conditioned policy;
            with --init from a policy without them, their first-layer weights start at zero).
        seed: RNG seed.
        checkpoint_every: iterations between checkpoints.
        resume: continue this run folder from its latest checkpoint (its own config).
        init: start from this policy's weights and normalisers (e.g. walking -> jumping).
        init_std: with --init, restart the policy's action noise at this std (a new skill needs
            exploration that a converged walker's ~0.2 no longer gives); default: the policy's own.
        perception: m, how far ahead the obstacle observation and the height scan reach (seed
            001's leap study: 1.51 vs 3.51; the scan's rows at its 0.15 m spacing, the last at or
            before the reach); default: the scan's 1.2 m, the obstacle always known.
        energy: the energy penalty's scale (seed 001 lowers it for long leaps); default the task's.
        curriculum_start: where the worlds' levels start: easiest (levels 0-2; walking 0) | all (spread over
            every level: continuing a policy that passes most sizes, which a staircase from the
            bottom climbs one level per episode); default the task's (skills: easiest, crawl and
            tilt's hard stage all).
        robot: a built-in robot (lite3, anymal_like) or a robot file my_robot.toml
            (physics/robots/robot_file.py); the checkpoint records it, so eval, finetune and
            search of this policy use the same robot (a file: at the same path).
        algo: ppo (one policy under design DR) | maml (seed 002's meta-policy, learning.meta:
            per outer iteration meta-designs designs side by side, an adaptation step each,
            the meta-gradient through it; --iterations counts outer iterations).
        meta_designs: maml: designs per outer iteration (must divide nworld).
        inner_lr: maml: the adaptation step size alpha.
        first_order: maml: first-order MAML (no second-order term through the adaptation).
        reward: task (the task's own reward terms) | seed002 (seed 002 Table III: velocity and
            yaw-rate tracking, base stability; physics.rewards.SEED002_REWARDS).
        action_space: joint (joint-position offsets) | ftg (seed 002 Table I: per leg a
            frequency offset and a foot-position residual of a foot trajectory generator, joint
            targets by inverse kinematics; physics.ftg).
        modular_segments: seed 003's modular legs (physics.modular) with this many segments per
            leg (5-10): the designs are genes [l, theta, k] per segment, front and hind, drawn
            under --dr within their bounds (--dr none: the base robot's legs); --actor-design
            reads them normalised to [-1, 1]. Joint actions and hard dynamics only. Fine-tune
            and evaluate such a policy at one design with `cli finetune/eval --genes`, search its
            genes with `cli search --optimizer ga --objective seed003` (seed 003).
        modular_thigh: with --modular-segments, the segments of the thigh (default half).
        solver: the training simulator's solver settings (physics.mjcf.SOLVERS): cg4 (CG 4
            iterations, pyramidal cones, Euler; the fastest), elliptic (the same with elliptic
            friction cones), deploy (the sim2sim engine's Newton, elliptic, implicitfast).
            Default: the --init policy's, else cg4. Fine-tuning, search and evaluation in the
            training simulator keep the policy's.
        camera_scan: the actor reads the height scan as the head camera would show it (the
            "camera_scan" group, learning.camera_scan: the scan of the time the 10 Hz frame it
            would see was taken, 0.20-0.26 s late, the near rows out of view), the critic the
            env's; needs --init, a scan-eyed student (`cli distill --scan-eyes`), whose network
            the run keeps with the view in the scan's place. Its depth student need not remember.
        camera_scan_x: with --camera-scan, the rows nearer than this (m ahead of the base) are
            out of view.
        device: Warp device.
    """
    from eval.report import init_chain
    from learning.checkpoint import load_meta, load_policy
    from learning.recipes import DEFAULT_SOLVER, Recipe

    if resume is not None:
        recipe = dataclasses.replace(_recipe_of_run(resume), iterations=iterations)
        stored = json.loads((resume / "config.json").read_text()).get("camera_scan")
        _run_training(recipe, resume, True, None, "pretrain", camera_scan_x=None if stored is None else stored["x"])
        return
    if solver is None:  # a fine-tune of a skill keeps the physics it was learnt in
        solver = Recipe.from_record(load_meta(init).get("recipe", {})).solver if init is not None else DEFAULT_SOLVER
    recipe = Recipe(task=task, layout=layout, nworld=nworld, iterations=iterations, dr=dr, gamma=gamma,
                    network=network, gru_size=gru_size, soft=soft, actor_design=actor_design, seed=seed,
                    checkpoint_every=checkpoint_every, device=device, init_std=init_std, perception_m=perception,
                    energy=energy, curriculum_start=curriculum_start, robot=robot, algo=algo, meta_designs=meta_designs, inner_lr=inner_lr,
                    first_order=first_order, reward=reward, action_space=action_space,
                    modular_segments=modular_segments, modular_thigh=modular_thigh, solver=solver)
    _robot(robot)  # a bad robot file fails here, naming the key
    if perception is not None and not 0.3 <= perception <= 5.0:
        raise UserError(f"perception range must be in [0.3, 5] m, got {perception}")
    if algo == "maml" and dr != "spatial":
        raise UserError("--dr is not an option of --algo maml: its designs are drawn per design set (learning.meta)")
    if algo == "maml" and init is not None:
        raise UserError("--init is not supported with --algo maml: a meta-policy starts from scratch")
    if algo == "maml" and (meta_designs < 1 or nworld % meta_designs):
        raise UserError(f"--meta-designs must be at least 1 and divide --nworld {nworld}, got {meta_designs}")
    if init_std is not None and (init is None or init_std <= 0):
        raise UserError("--init-std needs --init and a positive std")
    if camera_scan and init is None:
        raise UserError("--camera-scan starts from a scan policy: pass --init, a scan-eyed student (cli distill --scan-eyes)")
    try:
        recipe.validate()
    except ValueError as err:
        raise UserError(str(err)) from None
    if (out / "checkpoint").exists():
        raise UserError(f"{out} already holds a run; pass --resume {out} or another --out")
    if init is not None:
        start = load_policy(init)  # a missing or corrupt checkpoint fails before any world is built
        if camera_scan:
            from learning.camera_scan import check_start

            try:
                check_start(start)
            except ValueError as err:
                raise UserError(f"--init {init}: {err}") from None
            # the run trains the start's network: its recipe says so (the flags' would not)
            recipe = dataclasses.replace(recipe, network="gru" if start.network.gru_size else "mlp",
                                         gru_size=start.network.gru_size or recipe.gru_size)
    # the starting policy's chain as it is now: a later ship reads this, not whatever --init's
    # path holds by then (a policy re-shipped under the same name, another working directory)
    _run_training(recipe, out, False, init, "pretrain", record={"init": init_chain(["--init", str(init)])} if init else None,
                  camera_scan_x=camera_scan_x if camera_scan else None)


def distill(
    teachers: Annotated[tuple[Path, ...], tyro.conf.arg(aliases=("--teacher",))] = (),
    out: Path = Path("runs/distill"),
    task: str | None = None,
    network: Literal["mlp", "gru"] = "gru",
    gru_size: int = 256,
    vision: bool = False,
    nworld: int = 4096,
    iterations: int = 100,
    teacher_prob: float = 1.0,
    teacher_decay: float = 1.0 - 1.0 / 2000.0,
    learning_rate: float = 1e-3,
    epochs: int = 5,
    minibatches: int = 4,
    unroll: int = 24,
    student_action: Literal["sample", "mean"] = "sample",
    aux_coef: float = 0.0,
    scan_eyes: bool = False,
    from_scan: Path | None = None,
    latent_coef: float = 0.0,
    scan_view: Literal["full", "camera"] = "full",
    camera_scan_x: float = 0.75,
    latency_ramp: int = 0,
    critic_scan: Literal["view", "env"] = "view",
    encoder_warmup: int = 0,
    buffer: int = 1,
    seed: int = 0,
    checkpoint_every: int = 10,
    resume: Path | None = None,
    init: Path | None = None,
    device: str = "cpu",
) -> None:
    """Distil teacher policies into a student by DAgger (learning.distill): e.g. the MLP walking
    policy into a GRU one that PPO then continues (`cli pretrain --init OUT/checkpoint --network gru`),
    or the skill teachers into one depth-camera student (--teachers ... --task parkour --vision).

    Args:
        teachers: the teachers' checkpoint folders (--teacher for one); several: each world's
            teacher is the one whose task has the world's obstacle.
        out: run folder (config.json, metrics.jsonl, checkpoint/).
        task: the env's task; default the first teacher's (its recipe: layout, DR, rewards).
        network: the student's network, mlp | gru.
        gru_size: the student's GRU width.
        vision: the student sees proprioception and the head depth camera only (seed 001).
        nworld: parallel worlds.
        iterations: DAgger iterations in total (a resumed run counts the ones done).
        teacher_prob: probability that the teacher drives a world's episode at iteration 0 (0: the
            student always drives, Extreme Parkour; 1: Robot Parkour Learning).
        teacher_decay: that probability's factor per iteration (RPL: 1 - 1/2000).
        learning_rate: Adam step size.
        epochs: passes over each rollout (the update's share of a depth student's wall time
            grows with it: ~75 % at 5, session 28).
        minibatches: minibatches per pass (they split the worlds; nworld must divide evenly).
        unroll: steps per world per iteration, the GRU's backpropagation window (Robot Parkour
            Learning's distillation: 48).
        student_action: where the student drives, it acts by a sample of its Gaussian policy (the
            teacher's std; Robot Parkour Learning), so PPO can continue it, or by its mean.
        aux_coef: weight of an auxiliary loss (0: off): a head on the student's GRU features
            regresses the critic's height scan and base velocity, the geometry the depth camera
            must give (Extreme Parkour defines a scan-latent regression for its depth encoder).
        scan_eyes: phase 1 of a two-phase depth student: the --vision student's network with the
            height scan in place of the depth image, trained without the CNN (and without a camera
            but for --scan-view camera).
        from_scan: phase 2: a --vision student that starts from this scan-eyed student (its
            GRU, heads, noise and normalisers; its image latent as wide as the scan, standing
            for it), so that only its image encoder starts fresh.
        latent_coef: with --from-scan, weight of the image latent's regression to the height scan.
        scan_view: the height scan the student and its critic read: full, the env's; camera, as the
            depth camera would show it (the scan of the time its frame was taken, the rows out of
            its view zeroed; a phase-1 scan student renders nothing: the frames' times come from a
            clock on the camera's rate, learning.camera_scan.FrameClock). Give both phases the same.
        camera_scan_x: with --scan-view camera, the rows nearer than this (m ahead of the base) are
            out of view (the floor shows from 0.74 m at the default design; below -0.45: every row).
        latency_ramp: with --scan-view camera, a curriculum: the view's latency grows from 0 to the
            camera's over the run's first N iterations.
        critic_scan: with --scan-view camera, the scan the critic reads: view, the actor's; env,
            the env's now (a privileged critic; --aux-coef then regresses it from the actor's GRU).
        encoder_warmup: the first iterations move only the image encoder (with --from-scan: the
            scan student's weights wait for a latent that reads the scan).
        buffer: each update draws its minibatches (same size and count) from this iteration's
            rollout and the buffer - 1 before it (DAgger's aggregated dataset, bounded; kept in the
            checkpoint, so a resume draws from the same worlds).
        seed: RNG seed.
        checkpoint_every: iterations between checkpoints.
        resume: continue this run folder from its latest checkpoint (its own config).
        init: a new run's student starts from this policy (e.g. a shipped student distilled on:
            the same network flags), with a fresh optimiser and the teacher's share restarting.
        device: Warp device.
    """
    from eval.report import init_chain
    from learning.checkpoint import load_policy
    from learning.camera_scan import VIEW_META
    from learning.distill import DistillConfig, check_scan_student, distill as run_distill, scan_eyes as scan_eyes_of
    from learning.recipes import Recipe, env_config, train_config
    from learning.train import to_jsonable
    from physics.env import BatchedEnv

    if resume is not None and (init is not None or from_scan is not None):
        raise UserError("--init and --from-scan start a new distillation, --resume continues one: pass one of them")
    if init is not None and from_scan is not None:
        raise UserError("a student starts from --init or from --from-scan, not both")
    if scan_eyes and vision:
        raise UserError("--scan-eyes is the student without a camera (phase 1): drop --vision")
    if from_scan is not None and not vision:
        raise UserError("--from-scan starts a depth student (phase 2): add --vision")
    if resume is not None:
        stored = json.loads((resume / "config.json").read_text()) if (resume / "config.json").is_file() else None
        if stored is None or "distill" not in stored:
            raise UserError(f"cannot resume {resume}: no distillation config.json there")
        recipe, out = _recipe_of_run(resume), resume
        teachers = tuple(Path(t) for t in stored.get("teachers", [stored.get("teacher")]))
        d = {"student_action": "mean", **stored["distill"]}  # a run from before the field drove by its mean
        # the run's own network (a scan-eyed or phase-2 student's is not its recipe's)
        net = load_policy(resume / "checkpoint").network if (resume / "checkpoint").is_dir() else train_config(recipe).network
        try:
            cfg = DistillConfig(**{**{k: v for k, v in d.items() if k != "network"}, "iterations": iterations,
                                   "network": net})
        except ValueError as err:
            raise UserError(f"cannot resume {resume}: {err}") from None
    else:
        if (out / "checkpoint").exists():
            raise UserError(f"{out} already holds a run; pass --resume {out} or another --out")
        if not teachers:
            raise UserError("name the teacher(s): --teachers DIR [DIR ...]")
        policy = load_policy(teachers[0])
        for t in teachers[1:]:
            load_policy(t)  # a missing or corrupt checkpoint fails before any world is built
        start = load_policy(init) if init is not None else None  # the same, for the student's start
        # a phase-2 depth student (its image latent as wide as the scan: start_from_scan_student)
        # goes on with its own network, its latent still standing for the scan
        phase2 = (start is not None and "depth" in start.network.actor_obs
                  and start.network.image_latent == start.obs_dims.get("height_scan"))
        if latent_coef and from_scan is None and not phase2:
            raise UserError("--latent-coef regresses the latent of a student started --from-scan (or --init of one): add it")
        scan = load_policy(from_scan) if from_scan is not None else None
        if scan is not None and VIEW_META in scan.meta:  # written by learning.distill.view_meta
            seen = scan.meta[VIEW_META]["x"]
            if scan_view != "camera" or abs(seen - camera_scan_x) > 1e-9:
                raise UserError(f"--from-scan {from_scan} read the camera's view of the scan from {seen} m: give phase 2 "
                                f"the same (--scan-view camera --camera-scan-x {seen}), its latent stands for that scan")
        base = Recipe.from_record(policy.meta.get("recipe", {}))
        try:
            recipe = dataclasses.replace(base, task=task or base.task, network=network, gru_size=gru_size, nworld=nworld,
                                         vision=vision, init_std=None,
                                         iterations=iterations, seed=seed, checkpoint_every=checkpoint_every,
                                         device=device, nshards=None).validate()
        except ValueError as err:
            raise UserError(str(err)) from None
        net = train_config(recipe).network
        try:  # the two-phase student's networks (learning.distill.scan_eyes), checked before any world is built
            if scan_eyes:
                net = scan_eyes_of(train_config(dataclasses.replace(recipe, vision=True)).network)
            if scan is not None:
                net = dataclasses.replace(net, image_latent=scan.obs_dims.get("height_scan", 0))
                check_scan_student(net, scan)
        except ValueError as err:
            raise UserError(f"{err}" if scan is None else f"--from-scan {from_scan}: {err}") from None
        if phase2:
            net = start.network
        try:  # DistillConfig checks its own fields (epochs, minibatches, the teacher's share)
            cfg = DistillConfig(iterations=iterations, checkpoint_every=checkpoint_every, seed=seed, teacher_prob=teacher_prob,
                                teacher_decay=teacher_decay, learning_rate=learning_rate, network=net,
                                student_action=student_action, epochs=epochs, minibatches=minibatches, unroll=unroll,
                                aux_coef=aux_coef, latent_coef=latent_coef, scan_view=scan_view, camera_scan_x=camera_scan_x,
                                latency_ramp=latency_ramp, critic_scan=critic_scan,
                                encoder_warmup=encoder_warmup, buffer=buffer)
        except ValueError as err:
            raise UserError(str(err)) from None
        if nworld % minibatches:
            raise UserError(f"--minibatches must divide --nworld {nworld}, got {minibatches}")
        if start is not None and start.network != cfg.network:
            raise UserError(f"--init {init} is another network than the student's ({start.network} vs {cfg.network})")
    with BatchedEnv(env_config(recipe)) as env:
        try:
            # each teacher's chain as it is now (cli pretrain's "init"): a teacher re-shipped under
            # its name by this student leaves the student's card naming what it learnt from
            chains = {"teacher_chains": [init_chain(["--init", str(t)]) for t in teachers]} if resume is None else {}
            if resume is None and (init or from_scan) is not None:  # a scan student's training counts as a start's
                chains["init"] = init_chain(["--init", str(init or from_scan)])
            state = run_distill(env, recipe.nworld, cfg, teachers, out, resume=resume is not None, init_policy=init,
                                scan_start=from_scan if resume is None else None,
                                config_record={"recipe": to_jsonable(recipe), **chains}, meta={"recipe": to_jsonable(recipe)},
                                progress=lambda it, row: print(json.dumps({k: row[k] for k in row if not k.startswith("loss")}),
                                                               flush=True))
        except ValueError as err:  # teachers that do not cover the task's obstacles
            raise UserError(str(err)) from None
    print(json.dumps({"run": str(out), "iterations": int(state.iteration), "checkpoint": str(out / "checkpoint")}))


def finetune(
    checkpoint: Path,
    xi: str | None = None,
    genes: str | None = None,
    out: Path | None = None,
    task: str | None = None,
    iterations: int | None = None,
    nworld: int = 1024,
    gamma: float | None = None,
    size: float | None = None,
    terrain: str | None = None,
    seed: int = 0,
    device: str = "cpu",
) -> None:
    """Fine-tune a pre-trained policy for one design: DR off, hardest curriculum level.

    Args:
        checkpoint: pre-trained checkpoint folder.
        xi: the design 'a,b,c,d' (leg scales).
        genes: instead of --xi, the design of a modular-leg policy (`cli pretrain
            --modular-segments N`): 'l1,theta1,k1,...' (m, rad, N m/rad), 3N for every leg or 6N
            front then hind, each within its bounds.
        out: run folder (default runs/finetune-<xi>, or runs/finetune-genes-<hash of the genes>).
        task: task (default: the checkpoint's).
        iterations: PPO iterations (default: seed 000's ~400, learning.recipes.PAPER_FINETUNE_ITERATIONS).
        nworld: parallel worlds, all with this design.
        gamma: discount while fine-tuning (default learning.recipes.FINETUNE_GAMMA, 0.99).
        size: obstacle size, m (gap width / box height); default the hardest level.
        terrain: walking tasks: the ground, flat or the rough layout's heightfields of one
            generator (fractal, hills, steps; seed 003: fractal); default the hardest level.
        seed: RNG seed.
        device: Warp device.
    """
    import hashlib

    from design.fitness import check_finetune_folder, finetune_identity
    from learning.checkpoint import load_policy
    from learning.recipes import FINETUNE_GAMMA, PAPER_FINETUNE_ITERATIONS, Recipe, finetune_recipe
    from physics.robot import DesignError, parse_xi

    if (xi is None) == (genes is None):
        raise UserError("give one of --xi (leg scales) or --genes (the design of a modular-leg policy)")
    design = parse_xi(xi) if xi is not None else _parse_genes(genes)
    if size is not None and not 0.0 < size <= 1.5:
        raise UserError(f"--size must be in (0, 1.5] m, got {size}")
    policy = load_policy(checkpoint)
    try:
        recipe = finetune_recipe(Recipe.from_record(policy.meta.get("recipe", {})), design,
                                 nworld, PAPER_FINETUNE_ITERATIONS if iterations is None else iterations,
                                 obstacle_size=size, task=task, gamma=FINETUNE_GAMMA if gamma is None else gamma,
                                 seed=seed, device=device, terrain=terrain)
    except DesignError:  # a design the policy does not read (its own message)
        raise
    except ValueError as err:  # the policy's recipe does not fit --task (learning.recipes.Recipe.validate)
        raise UserError(f"cannot fine-tune {checkpoint} for this task: {err}") from None
    if xi is not None:
        name = "finetune-" + "_".join(f"{v:.3f}" for v in design)
    else:
        name = "finetune-genes-" + hashlib.sha256(json.dumps(recipe.genes).encode()).hexdigest()[:10]
    out = out or Path("runs") / name
    identity = finetune_identity(recipe, checkpoint)
    resume = (out / "checkpoint").exists()
    if resume:
        check_finetune_folder(out, identity)  # only the same fine-tune continues
    _run_training(recipe, out, resume, checkpoint, "finetune", record={"finetune_of": identity})


def evaluate(
    checkpoint: Path,
    task: str = "walk",
    xi: str = "1,1,1,1",
    genes: str | None = None,
    episodes: int = 16,
    command: float = EvalCondition.command_vx,
    episode_s: float | None = None,
    layout: Literal["flat", "rough", "parkour"] = "flat",
    size: float | None = None,
    friction_dr: bool = False,
    mass_dr: bool = False,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
    table: bool = False,
    engine: Literal[ENGINES] = "warp",
    friction: float | None = None,
    latency: float = 0.0,
    terrain_noise: float = 0.0,
    terrain: str | None = None,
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
        genes: instead of --xi, the design of a modular-leg policy: 'l1,theta1,k1,...' (3N for
            every leg or 6N front then hind); not with --table or a native --engine yet.
        episodes: episodes (one world each).
        command: forward velocity command of every episode, m/s (the table's rows too).
        episode_s: episode length, s (default 20 walking, 8 on an obstacle track, as in training).
        layout: scene layout for walk.
        size: obstacle size, m (gap width / box height); default the hardest training level.
        friction_dr: draw each world's friction from the training range (default: nominal).
        mass_dr: draw each world's added base mass from the training range (default: none).
        json_output: print only the JSON line.
        table: success rate per obstacle size (eval.jump.SWEEPS): gap widths for long_jump / leap, box
            heights for high_jump / climb, bar clearances for crawl, slit widths for tilt, the rough
            layout's terrains for run (success = kept 75% of the commanded pace to the time-out); and the figure.
        engine: warp: the training simulator; mujoco: sim2sim, the same evaluation in the training simulator
            and in native MuJoCo (deployment solver, ray-cast height scan) side by side with the drop in points;
            mujoco-analytic: native physics with the training engine's height scan (the perception swap);
            mujoco-training-solver: native MuJoCo with the training solver settings (the solver swap).
        friction: every world's friction multiplier (a shift condition; default nominal).
        latency: actuation latency, s, a multiple of 0.005 (a shift condition).
        terrain_noise: height (m) of undulations on the parkour floor (a shift condition).
        terrain: walking tasks: the ground, flat or the rough layout's heightfields of one
            generator (fractal, hills, steps; seed 003: fractal) with --layout rough; default the
            hardest level.
        rerun: write a Rerun recording (.rrd) of the first two episodes.
        out: also record the result here (e.g. assets/policies/NAME/eval/xi_1_1_1_1.json, read by the model card).
        seed: RNG seed.
        device: Warp device.
    """
    from eval.rollout import EvalConfig, evaluate as run_eval
    from learning.recipes import check_task
    from physics.robot import parse_xi

    design = parse_xi(xi)
    check_task(task)
    if table and terrain is not None:
        raise UserError("--table sets each row's ground itself (the run table: the rough layout's terrains); "
                        "drop --terrain")
    if genes is not None and (table or engine != "warp"):
        raise UserError(f"{'--table' if table else f'--engine {engine}'} of a modular-leg design (--genes) is not "
                        "supported yet: the size tables and sim2sim take leg scales xi; evaluate it without")
    condition = EvalCondition(command_vx=command, episode_s=episode_s, friction_dr=friction_dr, mass_dr=mass_dr,
                              obstacle_size=size, layout=layout, engine=engine, friction=friction,
                              latency_s=latency, terrain_noise_m=terrain_noise, terrain=terrain).validate()
    cfg = EvalConfig(task=task, xi=tuple(design.tolist()), episodes=episodes, condition=condition, seed=seed,
                     device=device, rerun=str(rerun) if rerun is not None else None,
                     genes=None if genes is None else tuple(_parse_genes(genes)))
    if table:
        from eval.jump import TABLE_TASKS, format_table, sweep

        if task not in TABLE_TASKS:
            raise UserError(f"--table is for --task {' or '.join(TABLE_TASKS)}, got {task!r}")
        if engine == "warp":
            result = sweep(str(checkpoint), cfg)
            if not json_output:
                print(format_table(result))
        else:
            from eval.sim2sim import compare_table, format_compare_table

            result = compare_table(str(checkpoint), cfg)
            if not json_output:
                print(format_compare_table(result))
    elif engine != "warp":
        from eval.sim2sim import compare

        result = compare(str(checkpoint), cfg)
    else:
        result = run_eval(str(checkpoint), cfg)
    if out is not None:
        from eval.report import write_model_card

        _record(out, result)
        if (out.parent.parent / "training.json").is_file():
            write_model_card(out.parent.parent)
    if not json_output:
        for k, v in result.items():
            print(f"{k:>28}: {v}")
    print(json.dumps(result))


def ablate(
    name: Annotated[Literal["dr", "gamma", "finetune", "grid", "crural", "codesign", "maml", "leap", "soft", "optimizers"],
                    tyro.conf.Positional],
    out: Path | None = None,
    preset: Literal["smoke", "cpu", "full"] = "cpu",
    result: Path | None = None,
    json_output: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Run one of seed 000's ablations (eval.ablate), resumable: rerun the same command after a
    kill and it trains on from the arms' checkpoints and reuses their scores.

    Args:
        name: dr (Table 1: spatial / temporal / no design randomisation), gamma (Fig. 1: 0.98 vs
            0.99), finetune (Fig. 2: fine-tuning vs scratch per design, and zero-shot), grid
            (Fig. 3: the 3^4 designs fine-tuned and scored, heatmap), crural (crural index > 100
            vs < 100, from the grid: run in the grid's folder), codesign (Tables 2-3: a search
            per jump task, best vs default design through the jump tables), maml (seed 002 Fig. 6:
            the meta-policy vs naive multi-task vs specialists, the same env steps each, rewards
            after 0, 1, 5, 20 adaptation steps at held-out designs), leap (seed 001 Table 1: the
            leap skill from one start with perception 1.51 m, 3.51 m, 3.51 m + a lower energy
            weight, success per gap 0.4-0.7 m), soft (seed 001's two stages: a skill trained soft then
            hard vs hard only from one start with the same env steps, success per size in hard dynamics),
            optimizers (GA vs BO vs random over xi: `cli search` with each, the same task, fitness and
            number of designs per seed; the best fitness after each evaluation, Welch p vs BO).
        out: the ablation's folder (one run folder per arm and seed); default runs/ablate/NAME-PRESET.
        preset: budget: smoke (seconds, for tests), cpu (this 2-core machine), full (the paper's, a GPU).
        result: the result JSON; default results/ablate_NAME.json (smoke: OUT/result-NAME.json).
        json_output: print only the JSON line.
    """
    from eval.ablate import PRESETS, ablations

    # crural reads the grid's designs: the same folder, so either command resumes the other's work
    out = out or Path("runs/ablate") / f"{'grid' if name == 'crural' else name}-{preset}"
    result = result or (out / f"result-{name}.json" if preset == "smoke" else Path("results") / f"ablate_{name}.json")
    try:
        res = ablations()[name](out, PRESETS[preset], progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    except ValueError as err:  # a folder of another preset's arms
        raise UserError(str(err)) from None
    _record(result, res)
    if not json_output:
        print(f"{name} ({preset}): written to {result}")
    print(json.dumps({k: v for k, v in res.items() if k not in ("arms", "designs", "held_out", "curves")}
                     | {"result": str(result)}))


def export_policy(checkpoint: Path, onnx: Path = Path("policy.onnx")) -> None:
    """Write a policy's actor (MLP or GRU, with its normaliser; a depth student's image encoder
    too) as ONNX, with a JSON sidecar beside it: observation layout and scales, default pose,
    action scale and clip, control rate, the depth camera and pipeline a depth student reads.
    Joint-action policies only (an FTG policy's generator and IK are not in the graph).

    Args:
        checkpoint: checkpoint folder (assets/policies/<name> or a run's checkpoint/).
        onnx: the .onnx file to write (the sidecar: the same name with .json).
    """
    from learning.checkpoint import load_policy
    from learning.onnx_export import OnnxExportError, export_actor
    from learning.recipes import Recipe, env_config
    from physics.robots import get as get_robot

    policy = load_policy(checkpoint)
    recipe = Recipe.from_record(policy.meta.get("recipe", {}))
    if recipe.action_space != "joint":
        raise UserError(f"{checkpoint} is a policy of action space {recipe.action_space!r}: its actions drive seed 002's "
                        "foot trajectory generator, whose phases and inverse kinematics (physics.ftg) turn them into "
                        "joint targets, and those are not part of the ONNX graph; only joint-action policies export")
    env, robot = env_config(recipe), get_robot(recipe.robot)
    sidecar = {
        "robot": robot.name, "checkpoint": str(checkpoint),
        "control_dt_s": env.options.timestep * env.substeps,
        "joint_order": "FL, FR, HL, HR x (hip, thigh, knee)",
        "default_pose_rad": list(robot.default_pose) * 4, "action_scale": robot.action_scale, "action_clip": env.action_clip,
        "targets": "q* = default_pose + action_scale * clip(action, -action_clip, action_clip), PD at the robot's gains",
        "proprio": "ang_vel_base * 0.25 (3), gravity_base (3), q - default (12), qd * 0.05 (12), last action (12), "
                   "command * (2, 2, 0.25) (3)",
        "height_scan": "clip(base_z - 0.3 - terrain_z, -1, 1) at the scan points (base yaw frame), row by row from "
                       "the back (x_min to x_max), y from -y_half to y_half fastest",
        "height_scan_grid": dataclasses.asdict(env.scan),
    }
    if "depth" in policy.network.actor_obs and env.depth is not None:
        pipeline = dataclasses.asdict(env.depth)
        noise = [k for k in pipeline if k == "noise" or k.startswith(("noise_", "stripe_"))]
        sidecar["depth"] = ("the head camera's planar depth (m) at camera's width x height, misses at far_m, "
                            "clipped to [0, far_m], cropped (top, bottom, left, right px), resized to size and divided "
                            "by far_m, row-major; a new frame every period_s, seen latency_s old (physics.depth); "
                            "depth_training_noise: the stereo noise training added to the raw depth, not for a robot")
        sidecar["camera"] = dataclasses.asdict(robot.camera) | {"fovy_deg": robot.camera.fovy_deg,
                                                                 "frame": "pos in the base frame (m), pitched down"}
        sidecar["depth_pipeline"] = {k: v for k, v in pipeline.items() if k not in noise}
        sidecar["depth_training_noise"] = {k: pipeline[k] for k in noise}
    try:
        model, side = export_actor(policy, onnx, sidecar)
    except OnnxExportError as err:
        raise UserError(str(err)) from None
    print(json.dumps({"onnx": str(model), "sidecar": str(side)}))


def ship(run: Path, name: str, dest: Path = Path("assets/policies")) -> None:
    """Copy a run's latest policy (no optimiser state) to DEST/NAME with a model card.

    Args:
        run: run folder of `cli pretrain` / `cli finetune`.
        name: policy name, e.g. walk-pretrained.
        dest: where shipped policies live.
    """
    from eval.report import ship_policy

    try:
        path = ship_policy(run, dest / name)
    except FileNotFoundError as err:  # the run folder lacks a file a shipped policy needs
        raise UserError(f"cannot ship {run}: {err}") from None
    print(json.dumps({"policy": str(path)}))


def search(
    task: str = "long_jump",
    budget: int = 20,
    out: Path = Path("runs/search"),
    optimizer: Literal["bo", "random", "grid", "ga"] = "bo",
    checkpoint: Path | None = None,
    finetune_iterations: int | None = None,
    finetune_nworld: int | None = None,
    eval_robots: int | None = None,
    size: float | None = CODESIGN_CONDITION.obstacle_size,
    command: float | None = CODESIGN_CONDITION.command_vx,
    episode_s: float | None = CODESIGN_CONDITION.episode_s,
    friction_dr: bool = CODESIGN_CONDITION.friction_dr,
    mass_dr: bool = CODESIGN_CONDITION.mass_dr,
    objective: Literal["return", "success", "seed003"] = "return",
    speed_weight: float | None = None,
    stability_weight: float | None = None,
    efficiency_weight: float | None = None,
    terrain: str | None = None,
    separate_pairs: bool = False,
    confirm_episodes: int | None = None,
    grid: int | None = None,
    seed: int = 0,
    device: str = "cpu",
    parallel: int = 1,
    ray: str | None = None,
    result: Path | None = None,
) -> None:
    """GP-BO (or random/grid/GA) over leg scales, or over the genes of a modular-leg policy;
    fitness = mean return (or success rate, or seed 003's F) after fine-tuning at the design.

    Seed 003: `cli search --task walk --checkpoint MODULAR --optimizer ga --objective seed003`
    with a policy of `cli pretrain --modular-segments N --actor-design` on the rough layout: each
    chromosome [l1, theta1, k1, ...] (one for every leg; --separate-pairs: front and hind) is
    fine-tuned and scored by F on fractal-noise terrain; --optimizer bo or random search the same
    genes under the same budget, for comparison.

    Args:
        task: long_jump | high_jump | multi | walk | ...
        budget: designs to evaluate (the default design is evaluated once more, as reference).
        out: search folder: record.jsonl (durable, resumable), fine-tune runs, plots, summary.json
            (a modular search: best_design.json too, for `cli export --modular`).
        optimizer: bo | random | grid | ga (seed 003's genetic algorithm: generations of 8,
            uniform crossover 0.8, Gaussian mutation 0.1 of the range, 2 elites). The design
            space is the checkpoint's: leg scales xi, or a modular-leg policy's genes (not grid).
        checkpoint: the pre-trained policy.
        finetune_iterations: PPO iterations per candidate (default design.run.SearchConfig's, 5:
            the whole search stays under 30 minutes on a 2-core CPU; seed 000: ~400).
        finetune_nworld: worlds while fine-tuning (default SearchConfig's, 512).
        eval_robots: robots M whose mean cumulative reward is the fitness, one episode each
            (default: the fine-tune's worlds).
        size: obstacle size of fine-tuning and fitness, m (gap width / box height); 0.6 m is the
            gap of the co-design target; pass None for the hardest curriculum level.
        command: one forward command for every scored episode, m/s; None (default): the
            fine-tune's training range (0.8-1.5 m/s), and the fine-tune's env scores the design
            (learning.conditions.CODESIGN_CONDITION says why). `--command 0.8 --no-friction-dr
            --no-mass-dr` scores under `cli eval --table`'s condition (a second env per design).
        episode_s: length of the scored episodes, s (default: the task's training length).
        friction_dr: scored episodes draw friction from the training range, as fine-tuning does.
        mass_dr: scored episodes draw added base mass from the training range, as fine-tuning does.
        objective: fitness = mean cumulative reward (return, seed 000), obstacle success rate, or
            seed003: F = w1 speed (m/s) + w2 stability (1 / mean |roll, pitch angular
            acceleration|, s^2/rad) + w3 energy efficiency (m/J) over the scored episodes
            (design.fitness, learning.evaluate.seed003_metrics).
        speed_weight: seed003: w1 (default design.run.SearchConfig's, 1).
        stability_weight: seed003: w2 (default 1).
        efficiency_weight: seed003: w3 (default 1).
        terrain: walking tasks: the ground of fine-tuning and scoring, flat or the rough layout's
            heightfields of one generator (fractal, hills, steps), worlds spread over them;
            default: fractal with --objective seed003 (seed 003's fractal-noise terrain), else the
            hardest curriculum level.
        separate_pairs: a modular-leg policy: the front and the hind pair's genes apart (6N)
            instead of seed 003's one chromosome (3N) for every leg.
        confirm_episodes: at the end, re-measure the best and the default design on this many
            fresh episodes each, with the fine-tuned and with the pre-trained policy on the same
            episodes (the best was picked on noisy scores; what fine-tuning adds); 0: skip
            (default SearchConfig's, 256).
        grid: evaluate the full grid^4 designs instead and draw the heatmap (seed 000 Fig. 3).
        seed: RNG seed of the optimiser and the fine-tunes.
        device: Warp device.
        parallel: designs evaluated at once, each a Ray task (a fine-tune and its scoring; on
            a GPU device one GPU each): rounds of batch BO (qLogNEI, the default design among
            its data) or the optimiser's next designs, recorded as they finish; a rerun finishes
            an interrupted round. 1 (default): one after another in this process, without Ray.
        ray: address of a running Ray cluster (HEAD:6379, from `ray start --head`) for
            --parallel; default: a local cluster of this machine's cores. The search folder
            must be on a file system every node shares, at the same path.
        result: also write the final JSON here with the command (results/NAME.json feeds `cli report`).
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from design.run import SearchConfig, run_search

    condition = dataclasses.replace(CODESIGN_CONDITION, command_vx=command, obstacle_size=size, episode_s=episode_s,
                                    friction_dr=friction_dr, mass_dr=mass_dr, terrain=terrain)
    given = {"finetune_iterations": finetune_iterations, "finetune_nworld": finetune_nworld,
             "eval_robots": eval_robots, "confirm_episodes": confirm_episodes}
    flags = (speed_weight, stability_weight, efficiency_weight)
    if any(w is not None for w in flags):  # each weight not given: SearchConfig's
        given["weights"] = tuple(SearchConfig.weights[k] if w is None else w for k, w in enumerate(flags))
    cfg = SearchConfig(task=task, budget=budget, out=out, optimizer=optimizer, checkpoint=checkpoint and str(checkpoint),
                       condition=condition, objective=objective, grid=grid, seed=seed, device=device,
                       parallel=parallel, ray=ray, separate_pairs=separate_pairs,
                       **{k: v for k, v in given.items() if v is not None}).validate()  # None: SearchConfig's default
    with Progress(TextColumn("[bold]search"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn()) as bar:
        job = bar.add_task("search", total=cfg.total(), info="")

        def progress(count, entry, summary):
            bar.update(job, completed=count, info=f"last {entry['fitness']:.2f}  best {summary['best_fitness']:.2f}")

        final = run_search(cfg, progress)
    if result is not None:
        _record(result, final)
    print(json.dumps(final))


COMMANDS = {
    "ablate": ablate,
    "export-policy": export_policy,
    "search": search,
    "ship": ship,
    "export": export,
    "bench": bench,
    "report": report,
    "pretrain": pretrain,
    "finetune": finetune,
    "distill": distill,
    "eval": evaluate,
}


_STARTED: dict = {}  # main()'s command line and the git state when it began


def _record(path: Path, result: dict) -> None:
    """Writes a result file with the command and the git state of the run's start, not of its
    end: commits made while a long run goes on did not run in it."""
    from eval.report import write_result

    write_result(path, result, command=_STARTED.get("command") or shlex.join(["cli", *sys.argv[1:]]),
                 git=_STARTED.get("git"))


def user_errors() -> tuple[type[Exception], ...]:
    """Bad input, printed as `error: ...` with exit status 2; anything else is a bug and raises
    with its traceback."""
    from design.record import RecordError
    from learning.checkpoint import CheckpointError
    from learning.conditions import ConditionError
    from learning.recipes import SkillTaskError, UnknownTaskError
    from physics.robot import DesignError, RobotDescriptionError

    return (UserError, DesignError, RobotDescriptionError, CheckpointError, RecordError, UnknownTaskError, ConditionError,
            SkillTaskError)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    from learning.run_folder import git_state

    _STARTED.update(command=shlex.join(["cli", *argv]), git=git_state())
    try:
        tyro.extras.subcommand_cli_from_dict(COMMANDS, args=argv, prog="cli")
    except user_errors() as err:
        message = err.args[0] if err.args else str(err)
        print(f"error: {message}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
