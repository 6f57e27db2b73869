"""Robot registry: one constants module per robot, looked up by name."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from physics.robot import NameMap, Quadruped, load_urdf

ASSETS = Path(__file__).resolve().parents[2] / "assets"


@dataclasses.dataclass(frozen=True)
class DepthCamera:
    """The head depth camera, fixed to the base (seed 001 / Robot Parkour Learning's A1: 106 x 60
    pixels, horizontal field of view 85-88 deg, 0-5 deg pitched down; a RealSense D435's
    87 deg here). MuJoCo's camera takes the vertical field of view: `fovy_deg`."""

    pos: tuple[float, float, float]  # m, in the base frame; just ahead of the trunk's front face
    pitch_deg: float = 5.0  # down from the base's forward axis
    hfov_deg: float = 87.0
    width: int = 106
    height: int = 60

    @property
    def fovy_deg(self) -> float:
        half = np.arctan(np.tan(np.radians(self.hfov_deg) / 2) * self.height / self.width)
        return float(np.degrees(2 * half))

    def rotation(self) -> np.ndarray:
        """(3, 3) camera axes in the base frame, as columns: MuJoCo's camera looks along its -z
        with +y up; here -z is the forward axis pitched down, x points to the robot's right."""
        c, s = np.cos(np.radians(self.pitch_deg)), np.sin(np.radians(self.pitch_deg))
        return np.array([[0.0, s, -c], [-1.0, 0.0, 0.0], [0.0, c, s]])


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Everything robot-specific that is not in the URDF."""

    name: str
    urdf: Path
    names: NameMap
    default_pose: tuple[float, float, float]  # (hip, thigh, knee) rad, the same for every leg
    kp: tuple[float, float, float]  # nominal PD gains (hip, thigh, knee), N m / rad
    kd: tuple[float, float, float]  # N m s / rad
    eta_coeffs: tuple[float, float, float, float]  # (a, b, c, d) of eta(xi) = a xi^3 + b xi^2 + c xi + d
    torque_scale: float  # alpha of seed 000: tau = clip(alpha * PD, +-tau_max)
    armature: float  # reflected rotor inertia per joint, kg m^2
    joint_damping: float
    foot_friction: float
    action_scale: float  # q* = default_pose + action_scale * action, rad
    camera: DepthCamera

    def load(self) -> Quadruped:
        return load_urdf(self.urdf, self.names)


def registry() -> dict[str, RobotConfig]:
    from physics.robots import anymal_like, lite3

    return {lite3.CONFIG.name: lite3.CONFIG, anymal_like.CONFIG.name: anymal_like.CONFIG}


def get(name: str) -> RobotConfig:
    """A built-in robot by name, or a robot file (`*.toml`, physics.robots.robot_file) by path."""
    if name.endswith(".toml"):
        from physics.robots.robot_file import load_robot_file

        return load_robot_file(name)
    robots = registry()
    if name not in robots:
        raise KeyError(f"unknown robot {name!r}; known robots: {sorted(robots)}")
    return robots[name]
