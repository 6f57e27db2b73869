"""Writes the two shipped quadruped URDFs from a small table of figures.

Run `python assets/robots/make_urdf.py` after changing a figure; the URDFs are committed so
nothing at run time depends on this script. The two robots use different naming conventions
(Lite3: FL_HipX_joint / FL_THIGH, ANYmal-like: LF_HAA / LF_thigh) so that the name map in each
robot's constants module is really exercised.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path


@dataclasses.dataclass(frozen=True)
class QuadrupedFigures:
    robot_name: str
    base_link: str
    base_size: tuple[float, float, float]  # box [x, y, z] m
    base_mass: float
    hip_offset: tuple[float, float]  # (x, y) of the hip-abduction joint from the base centre
    thigh_offset_y: float  # hip-abduction axis to hip-pitch joint, lateral
    thigh_length: float
    shank_length: float
    hip_mass: float
    thigh_mass: float
    shank_mass: float
    foot_mass: float
    thigh_radius: float
    shank_radius: float
    foot_radius: float
    hip_range: tuple[float, float]
    thigh_range: tuple[float, float]
    knee_range: tuple[float, float]
    hip_effort: float
    thigh_effort: float
    knee_effort: float
    hip_velocity: float
    knee_velocity: float
    leg_names: dict[str, str]  # canonical leg (FL, FR, HL, HR) -> robot's prefix
    link_pattern: dict[str, str]  # part -> format string with {leg}
    joint_pattern: dict[str, str]


LITE3 = QuadrupedFigures(
    robot_name="lite3",
    base_link="TORSO",
    base_size=(0.35, 0.184, 0.08),
    base_mass=6.0,
    hip_offset=(0.1745, 0.062),
    thigh_offset_y=0.0985,
    thigh_length=0.200,
    shank_length=0.210,
    hip_mass=0.55,
    thigh_mass=0.86,
    shank_mass=0.15,
    foot_mass=0.03,
    thigh_radius=0.022,
    shank_radius=0.016,
    foot_radius=0.022,
    hip_range=(-0.523, 0.523),
    thigh_range=(-0.314, 2.670),
    knee_range=(-2.792, -0.524),
    hip_effort=24.0,
    thigh_effort=24.0,
    knee_effort=36.0,
    hip_velocity=26.2,
    knee_velocity=17.3,
    leg_names={"FL": "FL", "FR": "FR", "HL": "HL", "HR": "HR"},
    link_pattern={"hip": "{leg}_HIP", "thigh": "{leg}_THIGH", "shank": "{leg}_SHANK", "foot": "{leg}_FOOT"},
    joint_pattern={
        "hip": "{leg}_HipX_joint",
        "thigh": "{leg}_HipY_joint",
        "knee": "{leg}_Knee_joint",
        "foot": "{leg}_Foot_fixed",
    },
)

ANYMAL_LIKE = QuadrupedFigures(
    robot_name="anymal_like",
    base_link="base",
    base_size=(0.53, 0.27, 0.20),
    base_mass=19.0,
    hip_offset=(0.277, 0.116),
    thigh_offset_y=0.0635,
    thigh_length=0.350,
    shank_length=0.350,
    hip_mass=1.4,
    thigh_mass=1.6,
    shank_mass=0.5,
    foot_mass=0.1,
    thigh_radius=0.04,
    shank_radius=0.03,
    foot_radius=0.03,
    hip_range=(-0.72, 0.49),
    thigh_range=(-0.9, 2.6),
    knee_range=(-2.7, -0.3),
    hip_effort=80.0,
    thigh_effort=80.0,
    knee_effort=80.0,
    hip_velocity=7.5,
    knee_velocity=7.5,
    leg_names={"FL": "LF", "FR": "RF", "HL": "LH", "HR": "RH"},
    link_pattern={"hip": "{leg}_hip", "thigh": "{leg}_thigh", "shank": "{leg}_shank", "foot": "{leg}_foot"},
    joint_pattern={"hip": "{leg}_HAA", "thigh": "{leg}_HFE", "knee": "{leg}_KFE", "foot": "{leg}_foot_fixed"},
)


def _box_inertia(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, z = size
    return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)


def _rod_inertia(mass: float, radius: float, length: float) -> tuple[float, float, float]:
    """Solid cylinder along z."""
    perp = mass * (3 * radius * radius + length * length) / 12
    return (perp, perp, mass * radius * radius / 2)


def _inertial(mass: float, xyz: tuple[float, float, float], diag: tuple[float, float, float]) -> str:
    ixx, iyy, izz = diag
    return (
        f'    <inertial>\n      <origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.6g}"/>\n'
        f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>\n'
        f"    </inertial>\n"
    )


def _shape(kind: str, xyz: tuple[float, float, float], geometry: str) -> str:
    origin = f'<origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" rpy="0 0 0"/>'
    return f"    <{kind}>\n      {origin}\n      <geometry>{geometry}</geometry>\n    </{kind}>\n"


def _link(name: str, inertial: str, shapes: list[tuple[tuple[float, float, float], str]]) -> str:
    body = "".join(_shape(kind, xyz, g) for xyz, g in shapes for kind in ("visual", "collision"))
    return f'  <link name="{name}">\n{inertial}{body}  </link>\n'


def _joint(name: str, kind: str, parent: str, child: str, xyz, axis=None, limit=None) -> str:
    lines = [f'  <joint name="{name}" type="{kind}">']
    lines.append(f'    <origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" rpy="0 0 0"/>')
    lines.append(f'    <parent link="{parent}"/>\n    <child link="{child}"/>')
    if axis is not None:
        lines.append(f'    <axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>')
    if limit is not None:
        lo, hi, effort, velocity = limit
        lines.append(f'    <limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="{velocity}"/>')
    lines.append("  </joint>\n")
    return "\n".join(lines)


def make_urdf(f: QuadrupedFigures) -> str:
    parts = [f'<?xml version="1.0"?>\n<robot name="{f.robot_name}">\n']
    bx, by, bz = f.base_size
    parts.append(
        _link(
            f.base_link,
            _inertial(f.base_mass, (0, 0, 0), _box_inertia(f.base_mass, f.base_size)),
            [((0, 0, 0), f'<box size="{bx} {by} {bz}"/>')],
        )
    )
    for leg, prefix in f.leg_names.items():
        sx = 1.0 if leg[0] == "F" else -1.0
        sy = 1.0 if leg[1] == "L" else -1.0
        link = {part: pat.format(leg=prefix) for part, pat in f.link_pattern.items()}
        joint = {part: pat.format(leg=prefix) for part, pat in f.joint_pattern.items()}
        # Hip: a motor housing, no collision geometry (keeps contacts cheap).
        parts.append(_link(link["hip"], _inertial(f.hip_mass, (0, sy * 0.03, 0), (4e-4, 6e-4, 4e-4)), []))
        thigh_com = (0.0, 0.0, -0.25 * f.thigh_length)
        thigh_cyl = f.thigh_length - 2 * f.thigh_radius
        parts.append(
            _link(
                link["thigh"],
                _inertial(f.thigh_mass, thigh_com, _rod_inertia(f.thigh_mass, f.thigh_radius, f.thigh_length)),
                [((0, 0, -0.5 * f.thigh_length), f'<cylinder radius="{f.thigh_radius}" length="{thigh_cyl:.6g}"/>')],
            )
        )
        shank_cyl = f.shank_length - f.shank_radius - f.foot_radius
        parts.append(
            _link(
                link["shank"],
                _inertial(
                    f.shank_mass, (0, 0, -0.5 * f.shank_length), _rod_inertia(f.shank_mass, f.shank_radius, f.shank_length)
                ),
                [((0, 0, -0.5 * f.shank_length), f'<cylinder radius="{f.shank_radius}" length="{shank_cyl:.6g}"/>')],
            )
        )
        foot_i = 0.4 * f.foot_mass * f.foot_radius**2
        parts.append(
            _link(
                link["foot"],
                _inertial(f.foot_mass, (0, 0, 0), (foot_i, foot_i, foot_i)),
                [((0, 0, 0), f'<sphere radius="{f.foot_radius}"/>')],
            )
        )
        hx, hy = f.hip_offset
        parts.append(
            _joint(
                joint["hip"],
                "revolute",
                f.base_link,
                link["hip"],
                (sx * hx, sy * hy, 0),
                (1, 0, 0),
                (*f.hip_range, f.hip_effort, f.hip_velocity),
            )
        )
        parts.append(
            _joint(
                joint["thigh"],
                "revolute",
                link["hip"],
                link["thigh"],
                (0, sy * f.thigh_offset_y, 0),
                (0, 1, 0),
                (*f.thigh_range, f.thigh_effort, f.hip_velocity),
            )
        )
        parts.append(
            _joint(
                joint["knee"],
                "revolute",
                link["thigh"],
                link["shank"],
                (0, 0, -f.thigh_length),
                (0, 1, 0),
                (*f.knee_range, f.knee_effort, f.knee_velocity),
            )
        )
        parts.append(_joint(joint["foot"], "fixed", link["shank"], link["foot"], (0, 0, -f.shank_length)))
    parts.append("</robot>\n")
    return "".join(parts)


if __name__ == "__main__":
    here = Path(__file__).parent
    for figures in (LITE3, ANYMAL_LIKE):
        out = here / figures.robot_name / f"{figures.robot_name}.urdf"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(make_urdf(figures))
        print("wrote", out)
