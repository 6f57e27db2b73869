"""A robot of your own as a TOML file (`--robot my_robot.toml`): the URDF, its name map and the
constants a RobotConfig holds, checked with messages that name the key. The built-in robots are
written the same way in assets/robots/<name>/robot.toml (tests/test_robot.py checks that each
equals its constants module).

    name = "my_dog"
    urdf = "my_dog.urdf"                 # relative to this file
    names = "map.json"                   # or a [names] table: base + legs.FL/FR/HL/HR
    default_pose = [0.0, 0.8, -1.5]      # rad (hip, thigh, knee), every leg
    kp = [30.0, 30.0, 30.0]              # N m / rad
    kd = [0.8, 0.8, 0.8]                 # N m s / rad
    eta_coeffs = [0.0, 0.25, 0.5, 0.25]  # gains scale by eta(xi) = a xi^3 + b xi^2 + c xi + d
    action_scale = 0.25                  # rad per unit action
    [camera]                             # the head depth camera, base frame
    pos = [0.19, 0.0, 0.03]

Optional: torque_scale (1.0), armature (0.01 kg m^2), joint_damping (0.05), foot_friction (1.0),
camera.pitch_deg / hfov_deg / width / height (physics.robots.DepthCamera's defaults).
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

from physics.robot import NameMap, RobotDescriptionError

REQUIRED = ("name", "urdf", "names", "default_pose", "kp", "kd", "eta_coeffs", "action_scale", "camera")
OPTIONAL = {"torque_scale": 1.0, "armature": 0.01, "joint_damping": 0.05, "foot_friction": 1.0}
VECTORS = {"default_pose": 3, "kp": 3, "kd": 3, "eta_coeffs": 4}


def _floats(path: Path, key: str, value, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n or not all(isinstance(v, (int, float)) for v in value):
        raise RobotDescriptionError(f"{path}: {key} must be a list of {n} numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _number(path: Path, key: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (positive and not value > 0) or value < 0:
        raise RobotDescriptionError(f"{path}: {key} must be a {'positive' if positive else 'non-negative'} number, "
                                    f"got {value!r}")
    return float(value)


def _parsed(file: Path, parse, error: type[Exception], what: str, fmt: str):
    """parse(text of `file`); a missing or unparsable file is a RobotDescriptionError naming it."""
    try:
        return parse(file.read_text())
    except FileNotFoundError:
        raise RobotDescriptionError(f"{what} {file} not found") from None
    except error as err:
        raise RobotDescriptionError(f"{what} {file} is not valid {fmt}: {err}") from None


def _names(path: Path, value) -> NameMap:
    if isinstance(value, str):
        value = _parsed(path.parent / value, json.loads, json.JSONDecodeError, f"{path}: name map", "JSON")
    if not isinstance(value, dict):
        raise RobotDescriptionError(f"{path}: names must be a JSON file name or a table, got {value!r}")
    return NameMap.from_dict(value)


def _camera(path: Path, value):
    from physics.robots import DepthCamera

    if not isinstance(value, dict) or "pos" not in value:
        raise RobotDescriptionError(f"{path}: [camera] needs pos = [x, y, z] (m, in the base frame)")
    fields = {f.name for f in dataclasses.fields(DepthCamera)}
    unknown = sorted(set(value) - fields)
    if unknown:
        raise RobotDescriptionError(f"{path}: unknown camera keys {unknown}; known: {sorted(fields)}")
    cam = {"pos": _floats(path, "camera.pos", value["pos"], 3)}
    for key in ("pitch_deg", "hfov_deg"):
        if key in value:
            cam[key] = _number(path, f"camera.{key}", value[key], positive=key == "hfov_deg")
    for key in ("width", "height"):
        if key in value:
            if not isinstance(value[key], int) or value[key] < 8:
                raise RobotDescriptionError(f"{path}: camera.{key} must be an integer >= 8, got {value[key]!r}")
            cam[key] = value[key]
    return DepthCamera(**cam)


def load_robot_file(path: str | Path):
    """The RobotConfig a robot TOML file describes (its URDF is parsed here too, so a bad one
    fails now, naming what is wrong)."""
    from physics.robots import RobotConfig

    path = Path(path)
    data = _parsed(path, tomllib.loads, tomllib.TOMLDecodeError, "robot file", "TOML")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise RobotDescriptionError(f"{path}: missing keys {missing}")
    unknown = sorted(set(data) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise RobotDescriptionError(f"{path}: unknown keys {unknown}; known: {sorted([*REQUIRED, *OPTIONAL])}")
    if not isinstance(data["name"], str) or not data["name"]:
        raise RobotDescriptionError(f"{path}: name must be a non-empty string")
    urdf = (path.parent / str(data["urdf"])).resolve()
    if not urdf.is_file():
        raise RobotDescriptionError(f"{path}: URDF {urdf} not found")
    optional = {k: _number(path, k, data.get(k, default)) for k, default in OPTIONAL.items()}
    cfg = RobotConfig(
        name=data["name"], urdf=urdf, names=_names(path, data["names"]),
        **{k: _floats(path, k, data[k], n) for k, n in VECTORS.items()},
        action_scale=_number(path, "action_scale", data["action_scale"], positive=True),
        camera=_camera(path, data["camera"]), **optional,
    )
    cfg.load()  # the URDF against the name map
    return cfg
