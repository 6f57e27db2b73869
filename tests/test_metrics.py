"""Jump success tracking on hand-made states (no simulation)."""

from types import SimpleNamespace

import numpy as np

from eval.jump import format_table
from learning.evaluate import HOLD_S, Episodes, JumpTracker
from physics.terrain import Obstacle


def _state(base_x, base_z, feet_x, feet_ground, tilt=0.0, done=False, kind=Obstacle.GAP):
    q = np.array([[base_x, 0.0, base_z, np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0]])
    feet = np.stack([np.array(feet_x), np.zeros(4), np.full(4, 0.02)], -1)[None]
    return SimpleNamespace(
        frame=SimpleNamespace(qpos=q, foot_pos=feet, foot_ground=np.repeat(np.array(feet_ground)[None, :, None], 5, -1)),
        origin=np.zeros((1, 2)), start=np.array([2.0]), size=np.array([0.5]), done=np.array([done]),
        obstacle=np.array([int(kind)]),
    )


def test_long_jump_needs_crossing_and_a_second_upright():
    dt = 0.02
    t = JumpTracker(1, dt)
    steps = int(HOLD_S / dt)
    for _ in range(steps - 1):  # across the gap (far edge 2.5 m) but one step short of 1 s
        t(_state(2.9, 0.3, [2.7, 2.7, 2.6, 2.6], [0, 0, 0, 0]), np.array([True]))
    assert not t.success[0]
    t(_state(2.9, 0.3, [2.7, 2.7, 2.6, 2.6], [0, 0, 0, 0]), np.array([True]))
    assert t.success[0]
    # tipped over after landing: no success
    t = JumpTracker(1, dt)
    for _ in range(2 * steps):
        t(_state(2.9, 0.3, [2.7, 2.7, 2.6, 2.6], [0, 0, 0, 0], tilt=1.2), np.array([True]))
    assert not t.success[0]
    # a hind foot still over the gap: not yet across
    t = JumpTracker(1, dt)
    for _ in range(2 * steps):
        t(_state(2.9, 0.3, [2.7, 2.7, 2.6, 2.4], [0, 0, 0, -1]), np.array([True]))
    assert not t.success[0]


def test_high_jump_needs_all_feet_on_top():
    dt = 0.02
    steps = int(HOLD_S / dt) + 1
    on_top, one_off = JumpTracker(1, dt), JumpTracker(1, dt)
    for _ in range(steps):
        on_top(_state(2.6, 0.8, [2.8, 2.8, 2.4, 2.4], [0.5, 0.5, 0.5, 0.5], kind=Obstacle.BOX), np.array([True]))
        one_off(_state(2.6, 0.8, [2.8, 2.8, 2.4, 1.9], [0.5, 0.5, 0.5, 0.0], kind=Obstacle.BOX), np.array([True]))
    assert on_top.success[0] and not one_off.success[0]


def test_flat_ground_never_counts_as_a_jump():
    dt = 0.02
    t = JumpTracker(1, dt)
    for _ in range(int(3 * HOLD_S / dt)):
        t(_state(2.9, 0.3, [2.7, 2.7, 2.6, 2.6], [0, 0, 0, 0], kind=Obstacle.FLAT), np.array([True]))
    assert not t.success[0]


def test_outcomes_split_failures_by_where_they_ended():
    """Four worlds with a gap from 2.0 to 2.5 m: crossed; fell in it; fell 1 m before it; stood
    at its edge until the time-out."""
    n = 4
    ep = Episodes(returns=np.zeros(n), survived=np.array([True, False, False, True]), duration_s=np.ones(n),
                  start_x=np.zeros(n), end_x=np.array([4.0, 2.2, 1.0, 1.8]), energy_j=np.ones(n),
                  stability=np.ones(n), success=np.array([True, False, False, False]),
                  obstacle_x=np.tile([2.0, 2.5], (n, 1)))
    assert ep.outcomes() == {"success": 0.25, "fell_at_obstacle": 0.25, "fell_elsewhere": 0.25, "stuck": 0.25}
    t = JumpTracker(1, 0.02)
    t(_state(1.0, 0.3, [1.1, 1.1, 0.9, 0.9], [0, 0, 0, 0]), np.array([True]))
    assert t.obstacle_x.tolist() == [[2.0, 2.5]]  # origin 0 + start 2.0, + size 0.5


def test_table_format():
    text = format_table({"task": "long_jump", "table": [{"size_m": 0.3, "success_rate": 0.75, "episodes": 8}]})
    assert "| 0.30 | 75.0% | 8 |" in text
