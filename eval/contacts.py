"""Worst-case contact and constraint-row counts per world, to size physics.sim's capacities.

mujoco_warp drops what does not fit (contacts past the shard's pool, rows past njmax per world).
This drops robots in contact-rich states - on a gap edge, on stairs, on a platform edge, across a
bar or the slit walls, on every heightfield, on flat ground upright / on the side / upside down /
nose down - with the corner designs of the design box, and reports the most contacts and rows any
world needed, with capacities generous enough that nothing is dropped (the result's `overflow`
counts worlds that lost something: 0 for exact figures). physics.sim.CAPACITY quotes its figures.

    from eval.contacts import contact_worst_case
    from physics.robots import get
    contact_worst_case(get("lite3"), "parkour")   # -> {"rows": [...], "max_ncon": ..., ...}

It starts a simulation worker process: call it under `if __name__ == "__main__":` in a script.
"""

from __future__ import annotations

import dataclasses
import itertools

import mujoco
import numpy as np

from physics.heightmap import ALL_WORLD, WorldGeoms, surface_height
from physics.mjcf import SimOptions, model_index
from physics.robots import RobotConfig
from physics.scene import SceneConfig
from physics.sim import BatchedSim, ScanConfig
from physics.terrain import Obstacle, TerrainParams
from physics.world import WorldSpec, spawn_qpos, world_model

# Base orientations (w, x, y, z): a fallen robot touches with trunk, thighs and shanks at once.
POSES = {
    "upright": (1.0, 0.0, 0.0, 0.0),
    "side": (np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0),  # rolled 90 deg
    "upside_down": (0.0, 1.0, 0.0, 0.0),
    "nose_down": (np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0),  # pitched 90 deg
}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One terrain under the robot (a TerrainParams row); the robot is dropped at the origin."""

    name: str
    obstacle: int = int(Obstacle.FLAT)
    size: float = 0.0
    start: float = 2.0  # m from the robot to the obstacle's near edge
    rough: int = -1


SCENARIOS = {
    "flat": (Scenario("flat"),),
    "rough": tuple(Scenario(f"hfield{k}", rough=k) for k in range(4)),
    "parkour": (
        Scenario("gap_edges_0.3", int(Obstacle.GAP), 0.3, -0.15),  # bridging both edges
        Scenario("gap_edge_0.8", int(Obstacle.GAP), 0.8, 0.0),  # half over the pit
        Scenario("stairs_0.15", int(Obstacle.STAIRS), 0.15, -0.3),
        Scenario("stairs_0.06", int(Obstacle.STAIRS), 0.06, -0.15),
        Scenario("box_edge_0.3", int(Obstacle.BOX), 0.3, 0.0),
        Scenario("bar_top", int(Obstacle.BAR), 0.3, -0.1),  # dropped across the bar (box edges)
        Scenario("slit_walls", int(Obstacle.SLIT), 0.26, -0.5),  # across the tops of both walls
        Scenario("flat", int(Obstacle.FLAT)),
    ),
}


def corner_designs(lo: float = 0.6, hi: float = 1.4) -> np.ndarray:
    """(17, 4): the 16 corners of the xi box and xi = 1."""
    return np.array([*itertools.product((lo, hi), repeat=4), (1.0, 1.0, 1.0, 1.0)])


def drop_qpos(world: WorldSpec, nominal, xi, terrain: dict, pose: str, joints=None, clearance: float = 0.03) -> np.ndarray:
    """(nq,) qpos at the origin in `pose` with `joints` (12,) (default: the default pose), its
    lowest geom (bounding sphere) `clearance` above the highest terrain within 0.6 m (upright with
    the default pose: standing just above it)."""
    model = world_model(world, nominal, xi, terrain, hfield_data=True)
    qpos = spawn_qpos(model, world, None)
    qpos[3:7] = POSES[pose]
    if joints is not None:
        qpos[model_index(model, nominal).joint_qpos] = joints
    xs = np.linspace(-0.6, 0.6, 25)
    px, py = (a.ravel()[None] for a in np.meshgrid(xs, xs))
    top = float(surface_height(WorldGeoms.of(model, ALL_WORLD), model.geom_pos[None], model.geom_size[None], px, py).max())
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    data.qpos[2] = 0.0
    mujoco.mj_kinematics(model, data)
    robot = model.body_weldid[model.geom_bodyid] != 0
    lowest = float((data.geom_xpos[robot, 2] - model.geom_rbound[robot]).min())
    if pose == "upright" and joints is None:  # feet just above the top (their spheres, not the capsules' bounds)
        qpos[2] = spawn_qpos(model, world, None)[2] + max(top, 0.0)
    else:
        qpos[2] = top - lowest + clearance
    return qpos


def contact_worst_case(
    robot: RobotConfig,
    layout: str,
    scenarios=None,
    designs: np.ndarray | None = None,
    poses=tuple(POSES),
    steps: int = 150,
    substeps: int = 4,
    options: SimOptions = SimOptions(),
    nconmax: int | None = 64,
    njmax: int | None = 256,
    seed: int = 0,
) -> dict:
    """Most contacts / constraint rows per world over `steps` env steps of every
    (scenario, pose, design, control) world, in one BatchedSim (one shard) of the layout.

    Control: half the worlds hold the default pose, half draw joint targets uniformly over the
    joint range every step (flailing, joints into their limits). nconmax / njmax: generous by
    default, so nothing is dropped; None checks physics.sim.CAPACITY's sizes instead.

    Returns {"rows": [per (scenario, pose): max_ncon, max_nefc, design of the max], "max_ncon",
    "max_nefc" (over all worlds and physics steps), "pool_per_world" (peak of the shard's
    broadphase pairs and contacts / nworld, what nconmax must hold when every world is in such a
    state), "overflow" (worlds that lost something: must be 0 for the figures to be exact),
    "overflow_bits" (the OverflowType bits they raised)}.
    """
    scenarios = SCENARIOS[layout] if scenarios is None else scenarios
    designs = corner_designs() if designs is None else np.asarray(designs, float)
    world = WorldSpec(robot, SceneConfig(layout=layout), options)
    nominal = robot.load()
    cases = [(s, p, k, c) for s in scenarios for p in poses for k in range(len(designs)) for c in ("hold", "flail")]
    n = len(cases)
    terrain = TerrainParams(
        np.array([s.obstacle for s, *_ in cases]), np.array([s.size for s, *_ in cases]),
        np.array([s.start for s, *_ in cases]), np.array([s.rough for s, *_ in cases]),
    )
    xi = designs[[k for _, _, k, _ in cases]]
    rng = np.random.default_rng(seed)
    ncon, nefc = np.zeros(n, int), np.zeros(n, int)
    pool = np.zeros(2)
    overflow = np.zeros(n, int)  # OverflowType bits (physics.sim.CAPACITY_OVERFLOW)
    with BatchedSim(world, n, ScanConfig(enabled=False), nshards=1, nconmax=nconmax, njmax=njmax) as sim:
        capacity = {"nconmax": sim.nconmax, "njmax": sim.njmax, "pool": int(sim.pool_size[0])}
        sim.configure(np.arange(n), xi, terrain)
        lower, upper = sim.index.joint_lower, sim.index.joint_upper
        q0 = np.stack([drop_qpos(world, nominal, xi[i], terrain.row(i), p) for i, (_, p, _, _) in enumerate(cases)])
        sim.buf["reset_qpos"][:] = q0
        sim.buf["reset_qvel"][:] = 0.0
        sim.reset(np.arange(n))
        flail = np.array([c == "flail" for *_, c in cases])
        hold = np.tile(robot.default_pose, 4)
        for _ in range(steps):
            ctrl = np.where(flail[:, None], rng.uniform(lower, upper, (n, 12)), hold)
            sim.buf["ctrl"][:] = ctrl
            sim.step(substeps)
            ncon = np.maximum(ncon, sim.buf["ncon"].astype(int))
            nefc = np.maximum(nefc, sim.buf["nefc"].astype(int))
            overflow |= sim.buf["overflow"].astype(int)
            pool = np.maximum(pool, sim.pool_peak[0] / n)
    rows = []
    for s in scenarios:
        for p in poses:
            idx = [i for i, (cs, cp, _, _) in enumerate(cases) if cs is s and cp == p]
            worst = idx[int(np.argmax(nefc[idx]))]
            rows.append({
                "layout": layout, "scenario": s.name, "pose": p,
                "max_ncon": int(ncon[idx].max()), "max_nefc": int(nefc[idx].max()),
                "xi_of_max_nefc": [float(v) for v in xi[worst]], "control_of_max_nefc": cases[worst][3],
            })
    return {
        "rows": rows,
        "max_ncon": int(ncon.max()),
        "max_nefc": int(nefc.max()),
        "pool_per_world": {"broadphase": float(pool[0]), "contacts": float(pool[1])},
        "overflow": int((overflow != 0).sum()),
        "overflow_bits": int(np.bitwise_or.reduce(overflow)),
        "nworld": n,
        "capacity": capacity,
    }
