"""ANYmal-like quadruped (seed 002): thigh = shank = 0.350 m, about 31 kg, LF/RF/LH/RH naming.

Written by us to prove that the name map carries another 12-DoF URDF; see its README.
"""

from physics.robot import LegNames, NameMap
from physics.robots import ASSETS, DepthCamera, RobotConfig

_PREFIX = {"FL": "LF", "FR": "RF", "HL": "LH", "HR": "RH"}

NAMES = NameMap(
    base="base",
    legs={
        leg: LegNames(
            hip_joint=f"{p}_HAA",
            thigh_joint=f"{p}_HFE",
            knee_joint=f"{p}_KFE",
            hip=f"{p}_hip",
            thigh=f"{p}_thigh",
            shank=f"{p}_shank",
            foot=f"{p}_foot",
        )
        for leg, p in _PREFIX.items()
    },
)

CONFIG = RobotConfig(
    name="anymal_like",
    urdf=ASSETS / "robots" / "anymal_like" / "anymal_like.urdf",
    names=NAMES,
    default_pose=(0.0, 0.6, -1.2),
    kp=(80.0, 80.0, 80.0),
    kd=(2.0, 2.0, 2.0),
    eta_coeffs=(0.0, 0.25, 0.5, 0.25),
    torque_scale=1.0,
    armature=0.05,
    joint_damping=0.1,
    foot_friction=1.0,
    action_scale=0.25,
    camera=DepthCamera(pos=(0.28, 0.0, 0.05)),  # trunk box 0.53 x 0.27 x 0.2 m: 1.5 cm ahead of its face
)
