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

# Before jax is imported anywhere: XLA's CPU scheduler deadlocked under vmap with >= 256 worlds.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_enable_concurrency_optimized_scheduler=false")
os.environ.setdefault("WARP_CACHE_PATH", str(Path.home() / ".cache" / "warp"))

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


COMMANDS = {"export": export, "bench": bench, "report": report}


def main(argv: list[str] | None = None) -> int:
    from physics.robot import DesignError, RobotDescriptionError

    argv = sys.argv[1:] if argv is None else argv
    try:
        tyro.extras.subcommand_cli_from_dict(COMMANDS, args=argv, prog="cli")
    except (UserError, DesignError, RobotDescriptionError, KeyError, ValueError, FileNotFoundError) as err:
        message = err.args[0] if err.args else str(err)
        print(f"error: {message}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
