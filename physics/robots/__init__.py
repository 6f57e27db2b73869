"""Robot registry: one constants module per robot, looked up by name."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from physics.robot import NameMap, Quadruped, load_urdf

ASSETS = Path(__file__).resolve().parents[2] / "assets"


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

    def load(self) -> Quadruped:
        return load_urdf(self.urdf, self.names)


def registry() -> dict[str, RobotConfig]:
    from physics.robots import anymal_like, lite3

    return {lite3.CONFIG.name: lite3.CONFIG, anymal_like.CONFIG.name: anymal_like.CONFIG}


def get(name: str) -> RobotConfig:
    robots = registry()
    if name not in robots:
        raise KeyError(f"unknown robot {name!r}; known robots: {sorted(robots)}")
    return robots[name]
