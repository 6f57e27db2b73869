"""Jueying Lite3-like quadruped (seed 000): thigh 0.200 m, shank 0.210 m, about 12.4 kg.

Figures and their sources: assets/robots/lite3/README.md.
"""

from physics.robot import LegNames, NameMap
from physics.robots import ASSETS, DepthCamera, RobotConfig

NAMES = NameMap(
    base="TORSO",
    legs={
        leg: LegNames(
            hip_joint=f"{leg}_HipX_joint",
            thigh_joint=f"{leg}_HipY_joint",
            knee_joint=f"{leg}_Knee_joint",
            hip=f"{leg}_HIP",
            thigh=f"{leg}_THIGH",
            shank=f"{leg}_SHANK",
            foot=f"{leg}_FOOT",
        )
        for leg in ("FL", "FR", "HL", "HR")
    },
)

CONFIG = RobotConfig(
    name="lite3",
    urdf=ASSETS / "robots" / "lite3" / "lite3.urdf",
    names=NAMES,
    default_pose=(0.0, 0.8, -1.5),
    kp=(30.0, 30.0, 30.0),
    kd=(0.8, 0.8, 0.8),
    # eta(1) = 1, eta(0.6) = 0.64, eta(1.4) = 1.44: (1 + xi)^2 / 4, gains grow with the lever arm
    # and the segment mass it carries. Seed 000 tunes these by hand and does not publish them.
    eta_coeffs=(0.0, 0.25, 0.5, 0.25),
    torque_scale=1.0,
    armature=0.01,
    joint_damping=0.05,
    foot_friction=1.0,
    action_scale=0.25,
    camera=DepthCamera(pos=(0.19, 0.0, 0.03)),  # trunk box 0.35 x 0.184 x 0.08 m: 1.5 cm ahead of its face
)
