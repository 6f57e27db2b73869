"""Reward terms: small pure functions of a `Transition`, combined by named scales from config.

Each term returns (N,) per second; the env multiplies by scale * policy dt (legged_gym's
convention), so scales read as rates and do not change with the control frequency. Logged as
`reward/<name>`.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """What the reward terms see of one policy step. Shapes: N worlds, J = 12 joints, F = 4 feet,
    A = the env's action size (12 joint offsets, or 16 with seed 002's FTG: EnvConfig.action_dim)."""

    command: jnp.ndarray  # (N, 3) vx, vy (m/s, base frame), yaw rate (rad/s)
    lin_vel: jnp.ndarray  # (N, 3) base frame
    ang_vel: jnp.ndarray  # (N, 3) base frame
    gravity: jnp.ndarray  # (N, 3) unit gravity in the base frame
    joint_vel: jnp.ndarray  # (N, J)
    joint_acc: jnp.ndarray  # (N, J) finite difference over the policy step
    torque: jnp.ndarray  # (N, J)
    action: jnp.ndarray  # (N, A)
    prev_action: jnp.ndarray  # (N, A)
    foot_contact: jnp.ndarray  # (N, F) bool
    first_contact: jnp.ndarray  # (N, F) bool, touched down this step
    air_time: jnp.ndarray  # (N, F) s in the air before this touchdown
    foot_clearance: jnp.ndarray  # (N, F) m above the ground under the foot
    foot_speed_xy: jnp.ndarray  # (N, F) m/s
    foot_on_edge: jnp.ndarray  # (N, F) bool, in contact with terrain height changing under it
    body_contacts: jnp.ndarray  # (N,) number of thigh/shank bodies touching the world
    goal_dir: jnp.ndarray  # (N, 2) unit vector to the next waypoint (world frame), command dir for walk
    world_vel_xy: jnp.ndarray  # (N, 2)
    heading_error: jnp.ndarray  # (N,) yaw error to the goal direction, rad
    terminated: jnp.ndarray  # (N,) bool, fell (not a timeout)
    penetration_depth: jnp.ndarray  # (N,) physics.penetration: sum_p depth_p (|v_p| + 1e-3); 0 off
    penetration_volume: jnp.ndarray  # (N,) sum_p 1[p inside] (|v_p| + 1e-3)
    in_slit: jnp.ndarray  # (N,) bool, engaging the tilt obstacle (physics.episode.in_slit)
    lateral_offset: jnp.ndarray  # (N,) m, base y from the track's centre line (world frame)
    yaw: jnp.ndarray  # (N,) rad, base yaw (the track runs along +x)


def lin_vel_error(t: Transition) -> jnp.ndarray:
    """(N,) |v_xy,cmd - v_xy|^2 (m^2/s^2, base frame)."""
    return jnp.sum((t.command[:, :2] - t.lin_vel[:, :2]) ** 2, axis=1)


def yaw_rate_error(t: Transition) -> jnp.ndarray:
    """(N,) (w_z,cmd - w_z)^2 (rad^2/s^2)."""
    return (t.command[:, 2] - t.ang_vel[:, 2]) ** 2


def tracking_lin_vel(t: Transition) -> jnp.ndarray:
    return jnp.exp(-lin_vel_error(t) / 0.25)


def tracking_ang_vel(t: Transition) -> jnp.ndarray:
    return jnp.exp(-yaw_rate_error(t) / 0.25)


# Seed 002's reward (Table III): R = 0.5 r_v + 0.2 r_w + 0.1 r_vstab + 0.1 r_wstab, all four
# exp kernels in (0, 1]. The table prints r_w = exp(-2.0 (w_z,target - w_z)) without a square:
# read as squared (the form of its r_v and of legged_gym's tracking), since an unsquared error
# is unbounded and pays for turning the wrong way.
def seed002_lin_vel(t: Transition) -> jnp.ndarray:
    """r_v = exp(-1.5 |v_xy,target - v_xy|^2)."""
    return jnp.exp(-1.5 * lin_vel_error(t))


def seed002_yaw_rate(t: Transition) -> jnp.ndarray:
    """r_w = exp(-2.0 (w_z,target - w_z)^2)."""
    return jnp.exp(-2.0 * yaw_rate_error(t))


def seed002_lin_vel_z(t: Transition) -> jnp.ndarray:
    """r_vstability = exp(-1.5 v_z^2): no bobbing of the base."""
    return jnp.exp(-1.5 * lin_vel_z(t))


def seed002_ang_vel_xy(t: Transition) -> jnp.ndarray:
    """r_wstability = exp(-1.5 |w_xy|^2): no rolling or pitching of the base."""
    return jnp.exp(-1.5 * ang_vel_xy(t))


def tracking_goal_vel(t: Transition) -> jnp.ndarray:
    """Extreme Parkour's goal tracking: speed towards the waypoint, capped at the command."""
    speed = jnp.sum(t.goal_dir * t.world_vel_xy, axis=1)
    target = jnp.maximum(jnp.abs(t.command[:, 0]), 1e-3)
    return jnp.minimum(speed, target) / target


def world_vel_l2norm(t: Transition) -> jnp.ndarray:
    """Robot Parkour Learning's velocity term: |v_xy - v_cmd goal_dir| (m/s, not squared)."""
    target = t.command[:, 0:1] * t.goal_dir
    return jnp.linalg.norm(t.world_vel_xy - target, axis=1)


def tracking_yaw(t: Transition) -> jnp.ndarray:
    return jnp.exp(-jnp.abs(t.heading_error))


def lin_vel_z(t: Transition) -> jnp.ndarray:
    return t.lin_vel[:, 2] ** 2


def ang_vel_xy(t: Transition) -> jnp.ndarray:
    return jnp.sum(t.ang_vel[:, :2] ** 2, axis=1)


def orientation(t: Transition) -> jnp.ndarray:
    return jnp.sum(t.gravity[:, :2] ** 2, axis=1)


def torques(t: Transition) -> jnp.ndarray:
    return jnp.sum(t.torque**2, axis=1)


def energy(t: Transition) -> jnp.ndarray:
    """Mechanical power |tau . qdot| (W); seed 003's energy efficiency divides distance by its integral."""
    return jnp.sum(jnp.abs(t.torque * t.joint_vel), axis=1)


def dof_acc(t: Transition) -> jnp.ndarray:
    return jnp.sum(t.joint_acc**2, axis=1)


def action_rate(t: Transition) -> jnp.ndarray:
    return jnp.sum((t.action - t.prev_action) ** 2, axis=1)


def collision(t: Transition) -> jnp.ndarray:
    return t.body_contacts


def feet_air_time(t: Transition) -> jnp.ndarray:
    """legged_gym: reward steps longer than 0.25 s, only while commanded to move."""
    moving = jnp.linalg.norm(t.command[:, :2], axis=1) > 0.1
    return jnp.sum((t.air_time - 0.25) * t.first_contact, axis=1) * moving


def foot_clearance(t: Transition) -> jnp.ndarray:
    """Penalise swinging feet that skim the ground: (0.06 m - clearance)_+ weighted by foot speed."""
    low = jnp.maximum(0.06 - t.foot_clearance, 0.0)
    return jnp.sum(low * t.foot_speed_xy * (~t.foot_contact), axis=1)


def feet_edge(t: Transition) -> jnp.ndarray:
    return jnp.sum(t.foot_on_edge, axis=1).astype(jnp.float32)


def penetrate_depth(t: Transition) -> jnp.ndarray:
    """Soft dynamics (seed 001): how deep and how fast the body goes through the obstacle."""
    return t.penetration_depth


def penetrate_volume(t: Transition) -> jnp.ndarray:
    return t.penetration_volume


def tilt_roll(t: Transition) -> jnp.ndarray:
    """(N,) |roll| (rad, up to pi/2) between the slit's walls, -|roll| elsewhere: Robot Parkour
    Learning's tilt_cond, a positive scale asks for a roll in the slit only."""
    roll = jnp.minimum(jnp.arctan2(jnp.abs(t.gravity[:, 1]), -t.gravity[:, 2]), jnp.pi / 2)
    return jnp.where(t.in_slit, roll, -roll)


def lin_pos_y(t: Transition) -> jnp.ndarray:
    """(N,) |y - y_track| (m): Robot Parkour Learning's centre-line term (its tilt teachers)."""
    return jnp.abs(t.lateral_offset)


def yaw_abs(t: Transition) -> jnp.ndarray:
    """(N,) |yaw| (rad): facing along the track."""
    return jnp.abs(t.yaw)


def alive(t: Transition) -> jnp.ndarray:
    return jnp.ones_like(t.command[:, 0])


def termination(t: Transition) -> jnp.ndarray:
    return t.terminated.astype(jnp.float32)


TERMS: dict[str, Callable[[Transition], jnp.ndarray]] = {
    f.__name__: f
    for f in (
        tracking_lin_vel,
        tracking_ang_vel,
        seed002_lin_vel,
        seed002_yaw_rate,
        seed002_lin_vel_z,
        seed002_ang_vel_xy,
        tracking_goal_vel,
        world_vel_l2norm,
        tracking_yaw,
        lin_vel_z,
        ang_vel_xy,
        orientation,
        torques,
        energy,
        dof_acc,
        action_rate,
        collision,
        feet_air_time,
        foot_clearance,
        feet_edge,
        penetrate_depth,
        penetrate_volume,
        tilt_roll,
        lin_pos_y,
        yaw_abs,
        alive,
        termination,
    )
}


@dataclasses.dataclass(frozen=True)
class RewardScales:
    """Scale per term (per second; 0 disables). Defaults: legged_gym's walking set, plus an alive
    bonus and a termination penalty so that falling always costs future reward (the lunge trap)."""

    tracking_lin_vel: float = 1.5
    tracking_ang_vel: float = 0.5
    seed002_lin_vel: float = 0.0
    seed002_yaw_rate: float = 0.0
    seed002_lin_vel_z: float = 0.0
    seed002_ang_vel_xy: float = 0.0
    tracking_goal_vel: float = 0.0
    world_vel_l2norm: float = 0.0
    tracking_yaw: float = 0.0
    lin_vel_z: float = -2.0
    ang_vel_xy: float = -0.05
    orientation: float = -1.0
    torques: float = -1e-5
    energy: float = -1e-3
    dof_acc: float = -2.5e-7
    action_rate: float = -0.01
    collision: float = -0.5
    feet_air_time: float = 1.0
    foot_clearance: float = -1.0
    feet_edge: float = 0.0
    penetrate_depth: float = 0.0  # soft stage only (nonzero: the env samples body points)
    penetrate_volume: float = 0.0
    tilt_roll: float = 0.0  # the tilt skill's (Robot Parkour Learning: 8e-3)
    lin_pos_y: float = 0.0  # the tilt soft stage's centre line (Robot Parkour Learning: -0.5)
    yaw_abs: float = 0.0
    alive: float = 1.0  # with the tracking terms, keeps a standing robot's step reward above the clip
    termination: float = -50.0  # per step it happens (x dt = -1 once)
    # legged_gym's only_positive_rewards: the step reward before the termination penalty is
    # clipped at 0, so living never costs reward and a fall always does (no early-exit trap
    # while the penalties dominate at the start of training).
    only_positive: bool = True

    def penetration(self) -> bool:
        return self.penetrate_depth != 0.0 or self.penetrate_volume != 0.0

    def active(self) -> dict[str, float]:
        return {k: v for k, v in dataclasses.asdict(self).items() if k in TERMS and v != 0.0}


# Seed 002 Table III alone: its four terms at its weights (as rates: the step reward is R * dt,
# a constant factor), nothing else - no alive bonus or fall penalty (a fall ends the reward).
SEED002_REWARDS = RewardScales(
    **{**{name: 0.0 for name in TERMS},
       "seed002_lin_vel": 0.5, "seed002_yaw_rate": 0.2, "seed002_lin_vel_z": 0.1, "seed002_ang_vel_xy": 0.1},
    only_positive=False,  # every term is positive: the clip would change nothing
)
# named reward sets a recipe can pick instead of its task's own (learning.recipes.Recipe.reward)
REWARD_SETS = {"seed002": SEED002_REWARDS}


def compute(t: Transition, scales: RewardScales, dt: float) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
    """Total reward (N,) and each scaled term (N,)."""
    terms = {name: TERMS[name](t) * (scale * dt) for name, scale in scales.active().items()}
    total = sum(v for k, v in terms.items() if k != "termination")
    if scales.only_positive:
        total = jnp.maximum(total, 0.0)
    return total + terms.get("termination", 0.0), terms
