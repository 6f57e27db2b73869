"""Batched MuJoCo-Warp simulation of N worlds, sharded over worker processes.

MuJoCo-Warp's CPU kernels run on one thread and two threads in one process crash, so the worlds
are split into `nshards` contiguous shards, one worker process each (default: one per core on
the CPU, one on a GPU). Each worker owns ONE mujoco_warp Model whose per-world fields
(world.PER_WORLD_FIELDS) hold a row per world: changing a world's design or terrain rewrites its
rows, no recompilation. Inputs and outputs travel through shared memory; the pipes carry only
small commands, so the main process adds little on top of the physics.

Frame layout (all float32, world-major):
  qpos (N, nq), qvel (N, nv)      free joint first: base pos, quat (w, x, y, z) | lin vel (world), ang vel (base)
  foot_pos (N, 4, 3)              world positions of the foot bodies, canonical leg order
  body_pos, body_quat             (N, nbody, 3 | 4) every body's world pose (traces, rendering)
  contact (N, 13)                 1 where the body touches the world (penetrating contact), for
                                  4 feet, base, 4 thighs, 4 shanks (mjcf.ModelIndex.contact_bodies;
                                  a modular thigh or shank: any of its segments, contact_slots)
  torque (N, 12)                  actuator forces after the clip (N m)
  heights (N, nscan)              terrain height under each scan point (m, world z; heightmap.NO_SURFACE over a pit)
  foot_ground (N, 4, 5)           terrain height under each foot, then FOOT_PROBE m ahead/behind/left/right
                                  (a spread among them marks an edge)
  ncon (N,)                       most contacts the world had in one physics step of the last step() (peak
                                  over its substeps)
  nefc (N,)                       most constraint rows the world asked for in one physics step (peak over
                                  the substeps; counted past njmax, so nefc > njmax means rows were dropped)
  overflow (N,)                   CAPACITY_OVERFLOW bits of mujoco_warp's OverflowType raised in any
                                  substep of the last step(): 0 = nothing was dropped
Capacity (see CAPACITY): njmax rows per world (BatchedSim.njmax); one contact pool per shard shared
by its worlds (BatchedSim.pool_size, use in BatchedSim.pool_peak).
"""

from __future__ import annotations

import dataclasses
import inspect
import multiprocessing as mp
import os
import traceback
from multiprocessing import shared_memory

import numpy as np

from physics.engines import DEPLOY_SOLVER_ENGINES, ENGINES
from physics.heightmap import WorldGeoms, surface_height
from physics.mjcf import model_index
from physics.robot import Quadruped
from physics.terrain import TerrainParams
from physics.world import (
    PER_WORLD_FIELDS,
    PhysicsParams,
    WorldSpec,
    design_dim,
    nominal_design,
    per_world_fields,
    spawn_qpos,
    world_model,
)

# Constraint capacity. What mujoco_warp 4.0 (io.make_data, collision_driver, constraint, forward) does:
# - contacts: ONE pool of naconmax entries per Data (make_data: nconmax * nworld unless naconmax is
#   given), filled through one atomic counter d.nacon (shape (1,), all worlds together;
#   contact.worldid says whose a contact is), so a world may hold more than nconmax while the
#   shard's total fits. The broadphase's candidate pairs (d.ncollision, one counter) and the CCD
#   (heightfield) contacts use pools of the same size. Counters keep counting past the pool; what
#   does not fit is dropped, and the step's _next_time kernel ORs BROADPHASE / NARROWPHASE into
#   d.overflow of EVERY world of the Data when ncollision / nacon > naconmax.
# - constraint rows: per world, d.nefc (nworld,), counted by atomic adds that go on past njmax;
#   rows at index >= njmax are dropped and NEFC is ORed into d.overflow[world]. Pyramidal cones
#   (mjcf.SimOptions) give 2 (condim - 1) = 4 rows per condim-3 contact, plus one row per joint at
#   or past its limit (12 limited hinges); no friction-loss or equality rows in these models.
# - d.overflow (nworld,) is sticky (only reset_data clears it): step() zeroes it before its
#   substeps. It also carries ITERATIONS / LS_ITERATIONS (the solver stopped at its iteration
#   limit: routine with CG 4), no capacity problem, masked out by CAPACITY_OVERFLOW.
# Sizes per layout, from eval.contacts.contact_worst_case (the 16 corner designs of {0.6, 1.4}^4
# and xi = 1; dropped upright / on the side / upside down / nose down, holding the default pose or
# drawing joint targets over the whole joint range; lite3 seeds 0-3, anymal_like seed 0):
#   flat    most 10 contacts, 40 rows in a world (lite3 on its side; anymal_like 37)
#   parkour most 18 contacts, 72 rows (lite3 seeds: 49, 72, 60, 56: slit walls, gap edges, stairs;
#           anymal_like 60)
#   rough   most 45 contacts, 187 rows (anymal_like upside down on the `steps` heightfield; lite3
#           146, 154, 146, 146); a heightfield pair gives up to 4 contacts. A STANDING lite3 on
#           `steps` already needs 44 rows: the old njmax 32 dropped rows in normal rough walking.
# njmax = 1.3-1.6 x the worst. The pool holds nconmax per world - mean use at most 6.5 broadphase
# pairs and 4.2 contacts per world with EVERY world fallen and flailing (2.6-3.8 standing) - plus
# njmax // 4, so that one world alone can fill its rows with contacts (small shards).
# Cost (CG 4, 1024 worlds, one core of a shared machine, vs the old 8/32): parkour 16/96 +11%,
# rough 16/192 +24%, 16/256 +32%; nconmax 8 -> 16 at njmax 96: +2.5%.
# The HFIELD bit (seen with anymal_like's trunk on `steps`) is mujoco_warp's per-pair limit of
# MJ_MAXCONPAIR = 50 heightfield prisms, not a size set here.
CAPACITY = {"flat": (16, 64), "parkour": (16, 96), "rough": (16, 256)}  # layout -> (nconmax, njmax)
CAPACITY_OVERFLOW = 0b111111  # OverflowType NEFC | NJMAX_NNZ | BROADPHASE | NARROWPHASE | CCD | HFIELD


def contact_pool(nconmax: int, njmax: int, nworld: int) -> int:
    """naconmax of a shard of `nworld` worlds (see CAPACITY)."""
    return nconmax * nworld + njmax // 4


FOOT_PROBE = 0.05
FOOT_PROBE_XY = np.array([[0, 0], [FOOT_PROBE, 0], [-FOOT_PROBE, 0], [0, FOOT_PROBE], [0, -FOOT_PROBE]], float)


@dataclasses.dataclass(frozen=True)
class ScanConfig:
    """Height-scan grid in the base's yaw frame (Extreme Parkour: 12 x 11 dots, x -0.45..1.2 m)."""

    x_min: float = -0.45
    x_max: float = 1.2  # forward range (a longer reach at this row spacing: learning.recipes.scan_config)
    nx: int = 12
    y_half: float = 0.75
    ny: int = 11
    enabled: bool = True

    def points(self) -> np.ndarray:
        """(nscan, 2) offsets; empty when disabled."""
        if not self.enabled:
            return np.zeros((0, 2))
        xs, ys = np.linspace(self.x_min, self.x_max, self.nx), np.linspace(-self.y_half, self.y_half, self.ny)
        return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)


class SimError(RuntimeError):
    """A simulation worker failed; the message carries its traceback."""


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) as (w, x, y, z)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def contact_slots(model, index) -> np.ndarray:
    """(nbody,) each body's column of the contact flags (index.contact_bodies), -1 if unreported.
    A body below a reported thigh or shank that is not reported itself (the further segments of
    a modular leg: FL_thigh_s1, ...) reports into that thigh's or shank's column, so a modular
    leg's contacts keep the 13-column layout; base robots have no such bodies."""
    slots = np.full(model.nbody, -1)
    slots[index.contact_bodies] = np.arange(len(index.contact_bodies))
    links = set(range(5, len(index.contact_bodies)))  # the columns after 4 feet and the base
    for body in range(1, model.nbody):  # MuJoCo numbers parents before children
        parent = slots[model.body_parentid[body]]
        if slots[body] < 0 and parent in links:
            slots[body] = parent
    return slots


def default_nshards(device: str) -> int:
    return max(1, len(os.sched_getaffinity(0))) if device == "cpu" else 1


class BatchedSim:
    """N worlds, each with its own design and terrain, in sharded MuJoCo-Warp models."""

    def __init__(
        self,
        world: WorldSpec,
        nworld: int,
        scan: ScanConfig = ScanConfig(),
        nshards: int | None = None,
        device: str = "cpu",
        nconmax: int | None = None,
        njmax: int | None = None,
        engine: str = "warp",
        camera: bool = False,
    ):
        """nconmax: contacts per world in each shard's shared pool, njmax: constraint rows per
        world; None takes the layout's CAPACITY. engine: one of physics.engines.ENGINES.
        camera: the workers can render the head depth camera (render_depth, buf['depth'])."""
        if engine not in ENGINES:
            raise ValueError(f"unknown engine {engine!r}; known: {ENGINES}")
        if engine in DEPLOY_SOLVER_ENGINES:
            from physics.native import DEPLOY_OPTIONS

            world = dataclasses.replace(world, options=dataclasses.replace(DEPLOY_OPTIONS, timestep=world.options.timestep))
        self.world, self.nworld, self.scan, self.device, self.engine = world, nworld, scan, device, engine
        self.camera = camera
        if camera and engine != "warp":
            from physics.camera import use_egl

            use_egl()  # the spawned workers inherit it before they import mujoco
        default_ncon, default_nj = CAPACITY[world.scene.layout]
        self.nconmax = default_ncon if nconmax is None else int(nconmax)
        self.njmax = default_nj if njmax is None else int(njmax)
        nconmax, njmax = self.nconmax, self.njmax
        self.nominal = world.robot.load()
        template = world_model(world, self.nominal, nominal_design(world, self.nominal))
        self.index = model_index(template, self.nominal)
        self.nq, self.nv = template.nq, template.nv
        nscan = len(scan.points())
        shapes = {
            "ctrl": (nworld, template.nu),
            "ctrl_prev": (nworld, template.nu),  # held for the first `hold` substeps (actuation latency)
            "reset_qpos": (nworld, self.nq),
            "reset_qvel": (nworld, self.nv),
            "spawn": (nworld, self.nq),
            "qpos": (nworld, self.nq),
            "qvel": (nworld, self.nv),
            "foot_pos": (nworld, 4, 3),
            "body_pos": (nworld, template.nbody, 3),
            "body_quat": (nworld, template.nbody, 4),
            "contact": (nworld, len(self.index.contact_bodies)),
            "torque": (nworld, template.nu),
            "heights": (nworld, nscan),
            "foot_ground": (nworld, 4, 5),
            "ncon": (nworld,),
            "nefc": (nworld,),
            "overflow": (nworld,),
        }
        if camera:
            from physics.camera import resolution

            shapes["depth"] = (nworld, *resolution(template))  # raw depth (m), 0 = nothing hit
        self._shm = {k: shared_memory.SharedMemory(create=True, size=max(4, 4 * int(np.prod(s)))) for k, s in shapes.items()}
        self.buf = {k: np.ndarray(s, np.float32, buffer=self._shm[k].buf) for k, s in shapes.items()}
        nshards = nshards or default_nshards("cpu" if engine != "warp" else device)  # native MuJoCo runs on the CPU
        nshards = max(1, min(nshards, nworld))
        bounds = np.linspace(0, nworld, nshards + 1).astype(int)
        self.shards = list(zip(bounds[:-1], bounds[1:]))
        # (nshards,) contact / broadphase-pair pool of each shard and (nshards, 2) the peak use of
        # the last step() [broadphase pairs, contacts], counted past the pool like mujoco_warp does
        self.pool_size = np.array([contact_pool(nconmax, njmax, hi - lo) for lo, hi in self.shards])
        self.pool_peak = np.zeros((len(self.shards), 2), int)
        names = {k: (v.name, shapes[k]) for k, v in self._shm.items()}
        self._procs, self._conns = [], []
        try:
            for lo, hi in self.shards:
                proc, conn = _take_worker()
                self._procs.append(proc)
                self._conns.append(conn)
                conn.send(("build", (world, self.nominal, int(lo), int(hi), names, scan, device, nconmax, njmax, engine,
                                     camera)))
            self._gather()  # waits until every worker has built its model
        except BaseException:
            self._close(keep_workers=False)
            raise

    # -- commands -------------------------------------------------------------------------
    def _broadcast(self, per_shard: list) -> list:
        for conn, msg in zip(self._conns, per_shard):
            conn.send(msg)
        return self._gather()

    def _gather(self) -> list:
        out = []
        for conn in self._conns:
            try:
                status, payload = conn.recv()
            except EOFError:
                raise SimError("a simulation worker died (see its output above)") from None
            if status == "error":
                raise SimError(payload)
            out.append(payload)
        return out

    def _split(self, ids: np.ndarray):
        ids = np.asarray(ids, dtype=int)
        return [(ids >= lo) & (ids < hi) for lo, hi in self.shards]

    def configure(self, ids, xi: np.ndarray, terrain: TerrainParams, physics: list[PhysicsParams] | None = None) -> None:
        """Gives worlds `ids` the designs xi (len(ids), design_dim(world)) - leg scales or modular
        genes -, terrain rows and physics parameters; fills self.buf['spawn'][ids]."""
        ids = np.asarray(ids, dtype=int)
        xi = np.asarray(xi, dtype=float).reshape(len(ids), design_dim(self.world))
        physics = physics if physics is not None else [PhysicsParams()] * len(ids)
        msgs = [
            ("configure", (ids[m], xi[m], terrain.take(m), [p for p, keep in zip(physics, m) if keep]))
            for m in self._split(ids)
        ]
        self._broadcast(msgs)

    def step(self, substeps: int, hold: int = 0) -> None:
        """Steps every world `substeps` physics steps, buf['ctrl_prev'] held for the first `hold`
        of them (an actuation latency) and buf['ctrl'] for the rest. Outputs land in self.buf
        (with the capacity use ncon / nefc / overflow of these substeps) and self.pool_peak."""
        if not 0 <= hold < substeps:
            raise ValueError(f"hold must be in [0, {substeps}) substeps, got {hold}")
        self.pool_peak = np.array(self._broadcast([("step", (substeps, hold))] * len(self.shards)), int)

    def render_depth(self) -> None:
        """Every world's head-camera depth at its current pose into buf['depth'] (N, h, w), m,
        0 where nothing was hit (physics.camera). Each shard renders all its worlds: call it
        at the camera's rate, not every step."""
        if not self.camera:
            raise RuntimeError("this simulator was made without camera=True")
        self._broadcast([("render_depth", ())] * len(self.shards))

    def overflowed(self) -> np.ndarray:
        """(N,) bool: the world lost contacts or constraint rows in the last step() (capacity too small)."""
        return self.buf["overflow"] != 0

    def respawn(self, ids, xi: np.ndarray, terrain: TerrainParams, physics: list[PhysicsParams], joint_noise: np.ndarray) -> None:
        """configure() + a fresh episode standing at the spawn pose (+ joint_noise (len(ids), 12))
        in one round trip: what the env does for every world that finished. xi as in configure()."""
        ids = np.asarray(ids, dtype=int)
        xi = np.asarray(xi, dtype=float).reshape(len(ids), design_dim(self.world))
        msgs = [
            ("respawn", (ids[m], xi[m], terrain.take(m), [p for p, keep in zip(physics, m) if keep], joint_noise[m]))
            for m in self._split(ids)
        ]
        self._broadcast(msgs)

    def reset(self, ids) -> None:
        """Fresh episodes for worlds `ids` from the buf['reset_qpos'/'reset_qvel'] rows."""
        ids = np.asarray(ids, dtype=int)
        self._broadcast([("write_state", (ids[m], True)) for m in self._split(ids)])

    def set_state(self, ids) -> None:
        """Overwrites qpos/qvel of worlds `ids` with the reset rows mid-episode (pushes)."""
        ids = np.asarray(ids, dtype=int)
        self._broadcast([("write_state", (ids[m], False)) for m in self._split(ids)])

    def get_fields(self, world_id: int) -> dict[str, np.ndarray]:
        """The batched model's per-world fields of one world (for tests and checks)."""
        shard = next(k for k, (lo, hi) in enumerate(self.shards) if lo <= world_id < hi)
        self._conns[shard].send(("fields", world_id))
        status, payload = self._conns[shard].recv()
        if status == "error":
            raise SimError(payload)
        return payload

    def warmstart(self) -> np.ndarray:
        """(N, nv) the solver's warm start (qacc of the last step): saved with a checkpoint, since
        an unconverged solver (CG, 4 iterations) continues differently from zero."""
        return np.concatenate(self._broadcast([("get_warmstart", ())] * len(self.shards)), axis=0)

    def set_warmstart(self, warm: np.ndarray) -> None:
        warm = np.asarray(warm, np.float32)
        self._broadcast([("set_warmstart", (warm[lo:hi],)) for lo, hi in self.shards])

    def close(self) -> None:
        """Ends the shards; their worker processes go back to this process's idle pool."""
        self._close(keep_workers=True)

    def _close(self, keep_workers: bool) -> None:
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for conn, proc in zip(self._conns, self._procs):
            released = False
            try:
                released = conn.poll(10) and conn.recv() == ("ok", "released")
            except Exception:  # a dead worker, or a reply cut short by an interrupt: it is ended below
                pass
            _give_back_worker(proc, conn, keep=keep_workers and released)
        self._conns, self._procs = [], []
        for shm in self._shm.values():
            shm.close()
            shm.unlink()
        self._shm = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        if getattr(self, "_shm", None):
            self.close()


# ---------------------------------------------------------------------------------------------
# Worker process


def attach(names: dict, lo: int, hi: int) -> tuple[dict, dict]:
    """(shared memory handles, buffers of rows [lo, hi)) of a worker, from BatchedSim's names."""
    shm = {k: shared_memory.SharedMemory(name=name) for k, (name, _) in names.items()}
    return shm, {k: np.ndarray(shape, np.float32, buffer=shm[k].buf)[lo:hi] for k, (_, shape) in names.items()}


# Idle workers of this process: a worker has paid for its start (a spawned interpreter that
# imports warp and mujoco_warp, ~3 s of a ~5 s BatchedSim start) and builds any number of
# shards, one after the other, each from scratch: a search, a fine-tune-then-evaluate or the
# test suite makes many short-lived BatchedSims. MUJOCO_GL is read when a worker imports mujoco,
# so a worker only serves sims made under the MUJOCO_GL it was started with.
_IDLE: list[tuple] = []  # (process, connection, MUJOCO_GL at its start)
MAX_IDLE = 2 * max(1, len(os.sched_getaffinity(0)))  # two sims' worth of CPU shards


def _take_worker():
    gl = os.environ.get("MUJOCO_GL")
    while _IDLE:
        proc, conn, started_gl = _IDLE.pop()
        if started_gl == gl and proc.is_alive():
            return proc, conn
        _give_back_worker(proc, conn, keep=False)
    parent, child = mp.get_context("spawn").Pipe()
    proc = mp.get_context("spawn").Process(target=_worker, args=(child,), daemon=True)
    proc.start()
    child.close()  # the worker holds its end: a dead worker is an EOFError here, not a hang
    proc.mujoco_gl = gl
    return proc, parent


def _give_back_worker(proc, conn, keep: bool) -> None:
    """Back to the idle pool (keep: it released its shard cleanly), else ended."""
    if keep and proc.is_alive() and len(_IDLE) < MAX_IDLE:
        _IDLE.append((proc, conn, proc.mujoco_gl))
        return
    try:
        conn.send(("exit", None))
    except (BrokenPipeError, OSError):
        pass
    proc.join(timeout=5)
    if proc.is_alive():
        proc.kill()
        proc.join(timeout=5)
    conn.close()


def _worker(conn):
    """A worker process: builds a shard on ("build", args), serves its commands until
    ("close", _), releases it and waits for the next build; ("exit", _) ends it."""
    while True:
        try:
            cmd, arg = conn.recv()
        except EOFError:  # the main process is gone
            return
        if cmd == "exit":
            return
        if cmd == "close":  # no shard (its build failed): nothing to release
            conn.send(("ok", "released"))
            continue
        try:
            shard = _build_shard(*arg)
            conn.send(("ok", None))
        except Exception:
            conn.send(("error", traceback.format_exc()))
            continue
        try:
            while True:
                cmd, arg = conn.recv()
                if cmd == "close":
                    break
                try:
                    conn.send(("ok", getattr(shard, cmd)(*([arg] if cmd == "fields" else arg))))
                except Exception:
                    conn.send(("error", traceback.format_exc()))
        except EOFError:
            return
        finally:
            shard.release()
            del shard
        conn.send(("ok", "released"))


def _build_shard(world: WorldSpec, nominal: Quadruped, lo, hi, names, scan, device, nconmax, njmax, engine, camera):
    if engine == "warp":
        return _Shard(world, nominal, lo, hi, names, scan, device, nconmax, njmax, camera)
    from physics.native import NativeShard  # the native ENGINES

    return NativeShard(world, nominal, lo, hi, names, scan, "analytic" if engine.endswith("analytic") else "ray", camera)


class ShardCommands:
    """What every kind of shard (this module's _Shard, physics.native.NativeShard) does the same
    way on top of its own configure / write_state."""

    def respawn(self, ids, xi, terrain: TerrainParams, physics, joint_noise):
        """configure() + a fresh episode at the spawn pose (+ joint_noise) for worlds `ids`."""
        self.configure(ids, xi, terrain, physics)
        rows = np.asarray(ids, dtype=int) - self.lo
        self.buf["reset_qpos"][rows] = self.buf["spawn"][rows]
        self.buf["reset_qpos"][rows[:, None], self.index.joint_qpos] += joint_noise  # passive joints start at rest
        self.buf["reset_qvel"][rows] = 0.0
        self.write_state(ids, True)


class _Shard(ShardCommands):
    """Worlds [lo, hi) of the batch in one mujoco_warp Model/Data."""

    def __init__(self, world, nominal, lo, hi, names, scan: ScanConfig, device, nconmax, njmax, camera=False):
        import warp as wp

        wp.config.quiet = True
        wp.config.log_level = 30  # warnings only: no per-module load lines
        import mujoco_warp as mjw

        self.wp, self.mjw = wp, mjw
        self.world, self.nominal, self.lo, self.hi = world, nominal, lo, hi
        self.n = n = hi - lo
        self.shm, self.buf = attach(names, lo, hi)
        template = world_model(world, nominal, nominal_design(world, nominal), TerrainParams.flat(1).row(0))
        self.index = model_index(template, nominal)
        self.host = {k: np.repeat(v[None], n, axis=0) for k, v in per_world_fields(template).items()}
        spawn = spawn_qpos(template, world, TerrainParams.flat(1).row(0))
        self.buf["spawn"][:] = spawn
        self.buf["reset_qpos"][:] = spawn
        self.buf["reset_qvel"][:] = 0
        self.device = wp.get_device(device)
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(template, batch_sizes={f: n for f in PER_WORLD_FIELDS})
            skip_unused_gravcomp(template)
            self.m.opt.warn_overflow = 0
            self.d = mjw.make_data(template, nworld=n, nconmax=nconmax, njmax=njmax,
                                   naconmax=contact_pool(nconmax, njmax, n))
            self.naconmax = int(self.d.naconmax)
            self._count_contacts, self._fold_peaks = _usage_kernels(wp)
            self.contacts_now = wp.zeros(n, dtype=int)  # this substep's contacts per world
            self.peak_ncon = wp.zeros(n, dtype=int)
            self.peak_nefc = wp.zeros(n, dtype=int)
            self.peak_pool = wp.zeros(2, dtype=int)  # [broadphase pairs, contacts] of the shard
            self.static_geoms = np.flatnonzero(template.body_weldid[template.geom_bodyid] == 0)
            self._upload_fields()
            self.scan = scan.points()
            self.geoms = WorldGeoms.of(template)
            self.geom_body = template.geom_bodyid.copy()
            self.slot_of_body = contact_slots(template, self.index)
            self.write_state(np.arange(lo, hi), True)
            if camera:
                from physics.camera import WarpDepth

                self.depth = WarpDepth(mjw, template, self.m, self.d, n)

    def render_depth(self):
        with self.wp.ScopedDevice(self.device):
            self.buf["depth"][:] = self.depth.render()

    def _upload_fields(self, rows=None):
        """Copy host fields to the device model: all worlds, or only `rows` (a reset touches a
        few worlds; the whole set is ~15 MB at 2048 worlds)."""
        for name, value in self.host.items():
            array = getattr(self.m, name)
            if rows is None:
                array.assign(value)
            elif value.size:
                self._assign_rows(array, rows, value[rows])
        self._place_static_geoms(slice(None) if rows is None else np.asarray(rows, dtype=int))

    def _assign_rows(self, array, rows, values):
        """array[rows] = values (len(rows), ...) on the device. On the CPU one indexed write into
        the array's memory (numpy() aliases it there): per-row assigns cost ~75 us a field."""
        rows = np.asarray(rows, dtype=int)
        if self.device.is_cpu:
            view = array.numpy()
            view[rows] = values.reshape(len(rows), *view.shape[1:])
        else:
            for k, r in enumerate(map(int, rows)):  # numpy ints break warp's slice pointer
                array[r : r + 1].assign(values[k : k + 1])

    def _place_static_geoms(self, rows):
        """World-body geoms' poses in Data from the per-world geom_pos/geom_quat. mujoco_warp
        computes static geoms' geom_xpos/geom_xmat once, in make_data, from the template, and
        collides against those: without this every world's obstacles and heightfields would
        stay where the template has them (a flat floor) for the physics, while the height scan
        and the native models saw them moved. Poses of the robot's geoms are left at zero
        here: kinematics, which runs before any collision, writes them."""
        g = self.static_geoms
        ngeom = self.host["geom_pos"].shape[1]
        pos, quat = self.host["geom_pos"][rows][:, g], self.host["geom_quat"][rows][:, g]
        xpos = np.zeros((len(pos), ngeom, 3), np.float32)
        xmat = np.zeros((len(pos), ngeom, 3, 3), np.float32)
        xpos[:, g], xmat[:, g] = pos, quat_to_mat(quat)
        if isinstance(rows, slice):
            self.d.geom_xpos.assign(xpos)
            self.d.geom_xmat.assign(xmat)
        else:
            self._assign_rows(self.d.geom_xpos, rows, xpos)
            self._assign_rows(self.d.geom_xmat, rows, xmat)

    def configure(self, ids, xi, terrain: TerrainParams, physics):
        for k, world_id in enumerate(ids):
            row = terrain.row(k)
            model = world_model(self.world, self.nominal, xi[k], row, physics[k], hfield_data=False)
            i = world_id - self.lo
            for name, value in per_world_fields(model).items():
                self.host[name][i] = value
            self.buf["spawn"][i] = spawn_qpos(model, self.world, row)
        if len(ids):
            with self.wp.ScopedDevice(self.device):
                self._upload_fields(np.asarray(ids) - self.lo)

    def write_state(self, ids, fresh: bool):
        """qpos/qvel rows from the reset buffers; a fresh episode also clears the solver warm
        start and holds the new joint positions as PD targets."""
        rows = np.asarray(ids, dtype=int) - self.lo
        if rows.size == 0:
            return
        d = self.d
        with self.wp.ScopedDevice(self.device):
            qpos, qvel = d.qpos.numpy(), d.qvel.numpy()
            qpos[rows] = self.buf["reset_qpos"][rows]
            qvel[rows] = self.buf["reset_qvel"][rows]
            d.qpos.assign(qpos)
            d.qvel.assign(qvel)
            if fresh:
                warm = d.qacc_warmstart.numpy()
                warm[rows] = 0.0
                d.qacc_warmstart.assign(warm)
                ctrl = d.ctrl.numpy()
                ctrl[rows] = qpos[rows][:, self.index.joint_qpos]
                d.ctrl.assign(ctrl)
            self.mjw.kinematics(self.m, d)
            self._publish(qpos, qvel, rows)
            if fresh:
                self.buf["contact"][rows] = 0
                self.buf["torque"][rows] = 0

    def get_warmstart(self):
        with self.wp.ScopedDevice(self.device):
            return self.d.qacc_warmstart.numpy().copy()

    def set_warmstart(self, warm):
        with self.wp.ScopedDevice(self.device):
            self.d.qacc_warmstart.assign(warm)

    def fields(self, world_id):
        """Read back from the device model, so tests see what the kernels see; "opt": the
        shard's solver settings (solver, cone, integrator, iterations), as the native shards'."""
        i = world_id - self.lo
        opt = self.m.opt
        with self.wp.ScopedDevice(self.device):
            return {**{k: getattr(self.m, k).numpy()[i].copy() for k in self.host},
                    "opt": (int(opt.solver), int(opt.cone), int(opt.integrator), int(opt.iterations))}

    def step(self, substeps, hold=0):
        """Returns [broadphase pairs, contacts] of the shard's pool, peak over the substeps."""
        wp, d = self.wp, self.d
        with wp.ScopedDevice(self.device):
            d.ctrl.assign(self.buf["ctrl_prev" if hold else "ctrl"])
            d.overflow.zero_()  # sticky in mujoco_warp
            for counter in (self.peak_ncon, self.peak_nefc, self.peak_pool):
                counter.zero_()
            for k in range(substeps):
                if hold and k == hold:
                    d.ctrl.assign(self.buf["ctrl"])
                self.mjw.step(self.m, d)
                # peaks on the device: two small launches per substep, no host sync
                wp.launch(self._count_contacts, dim=self.naconmax, inputs=[d.nacon, self.naconmax, d.contact.worldid],
                          outputs=[self.contacts_now])
                wp.launch(self._fold_peaks, dim=self.n, inputs=[d.nefc, d.nacon, d.ncollision],
                          outputs=[self.contacts_now, self.peak_ncon, self.peak_nefc, self.peak_pool])
            self._publish(d.qpos.numpy(), d.qvel.numpy())
            self.buf["contact"][:] = self._contacts()
            self.buf["torque"][:] = d.actuator_force.numpy()
            self.buf["ncon"][:] = self.peak_ncon.numpy()
            self.buf["nefc"][:] = self.peak_nefc.numpy()
            self.buf["overflow"][:] = d.overflow.numpy() & CAPACITY_OVERFLOW
            return [int(v) for v in self.peak_pool.numpy()]

    def _publish(self, qpos, qvel, rows=slice(None)):
        """Device positions and velocities -> shared buffers (with body poses and the height
        scan), for all worlds after a step or `rows` after a reset."""
        b, d = self.buf, self.d
        b["qpos"][rows] = qpos[rows]
        b["qvel"][rows] = qvel[rows]
        xpos = d.xpos.numpy()[rows]
        b["body_pos"][rows] = xpos
        b["body_quat"][rows] = d.xquat.numpy()[rows]
        b["foot_pos"][rows] = xpos[:, self.index.foot_bodies]
        self._scan(qpos, rows)

    def _contacts(self) -> np.ndarray:
        """(n, 13) flags from the contact list of the last physics step (cheaper than touch
        sensors, which cost ~6% of the Warp step)."""
        d = self.d
        count = min(int(d.nacon.numpy()[0]), self.naconmax)  # nacon counts past the pool
        out = np.zeros((self.n, len(self.index.contact_bodies)), np.float32)
        if count == 0:
            return out
        geom = d.contact.geom.numpy()[:count]
        world = d.contact.worldid.numpy()[:count]
        touching = d.contact.dist.numpy()[:count] < 0.0
        slot = self.slot_of_body[self.geom_body[geom]]  # (count, 2), -1 for world / unreported
        for side in range(2):
            keep = touching & (slot[:, side] >= 0)
            out[world[keep], slot[keep, side]] = 1.0
        return out

    def _scan(self, qpos, rows):
        qpos, foot_pos = qpos[rows], self.buf["foot_pos"][rows]
        n = len(qpos)
        base = qpos[:, 0:3]
        w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        px = base[:, 0:1] + c * self.scan[None, :, 0] - s * self.scan[None, :, 1]
        py = base[:, 1:2] + s * self.scan[None, :, 0] + c * self.scan[None, :, 1]
        fx = (foot_pos[..., 0:1] + FOOT_PROBE_XY[:, 0]).reshape(n, -1)
        fy = (foot_pos[..., 1:2] + FOOT_PROBE_XY[:, 1]).reshape(n, -1)
        px = np.concatenate([px, fx], axis=1)
        py = np.concatenate([py, fy], axis=1)
        height = surface_height(self.geoms, self.host["geom_pos"][rows], self.host["geom_size"][rows], px, py)
        nscan = len(self.scan)
        self.buf["heights"][rows] = height[:, :nscan]
        self.buf["foot_ground"][rows] = height[:, nscan:].reshape(n, 4, 5)

    def release(self):
        for shm in self.shm.values():
            shm.close()


def skip_unused_gravcomp(template) -> bool:
    """mujoco_warp 4.0's passive() launches its gravity-compensation kernel over (nworld, nbody,
    nv) threads in every physics step whether or not any body has gravcomp (3.x checked
    m.ngravcomp first); on the CPU those threads are ~8% of the step for a quadruped. When no
    body of `template` has gravcomp (body_gravcomp is not a per-world field, so no world
    differs), swap the kernel for one that does nothing: passive() has just zeroed
    qfrc_gravcomp, which is exactly what the skipped kernel leaves. The swap is process-wide:
    a worker simulates one model, and a model with gravcomp puts the original back. Returns
    whether the kernel is skipped now."""
    from mujoco_warp._src import passive

    current = getattr(passive, "_gravity_force", None)
    if current is None:
        return False
    original = getattr(current, "original", current)
    if np.any(template.body_gravcomp != 0) or "body_gravcomp" in PER_WORLD_FIELDS:
        passive._gravity_force = original
        return False
    if list(inspect.signature(original(False).func).parameters) != _GRAVITY_FORCE_ARGS:
        return False  # a mujoco_warp whose kernel differs: leave it alone

    def no_gravcomp(deterministic: bool = False):
        return _noop_gravity_kernel()

    no_gravcomp.original = original
    passive._gravity_force = no_gravcomp
    return True


_GRAVITY_FORCE_ARGS = ["opt_gravity", "body_parentid", "body_rootid", "body_mass", "body_gravcomp", "dof_bodyid",
                       "body_isdofancestor", "xipos_in", "subtree_com_in", "cdof_in", "qfrc_gravcomp_out"]
_NOOP = None


def _noop_gravity_kernel():
    global _NOOP
    if _NOOP is None:
        import warp as wp

        @wp.kernel(module="unique", enable_backward=False)
        def noop(opt_gravity: wp.array(dtype=wp.vec3), body_parentid: wp.array(dtype=int), body_rootid: wp.array(dtype=int),
                 body_mass: wp.array2d(dtype=float), body_gravcomp: wp.array2d(dtype=float), dof_bodyid: wp.array(dtype=int),
                 body_isdofancestor: wp.array2d(dtype=int), xipos_in: wp.array2d(dtype=wp.vec3),
                 subtree_com_in: wp.array2d(dtype=wp.vec3), cdof_in: wp.array2d(dtype=wp.spatial_vector),
                 qfrc_gravcomp_out: wp.array2d(dtype=float)):
            wp.tid()  # (names wp in the body: warp resolves the string annotations through it)

        _NOOP = noop
    return _NOOP


_KERNELS = None


def _usage_kernels(wp):
    """Warp kernels that keep per-world peaks of contacts and constraint rows over substeps (built
    in the worker: the main process never imports warp)."""
    global _KERNELS
    if _KERNELS is not None:
        return _KERNELS

    @wp.kernel(module="unique", enable_backward=False)
    def count_contacts(nacon: wp.array(dtype=int), naconmax: int, worldid: wp.array(dtype=int), count: wp.array(dtype=int)):
        cid = wp.tid()
        if cid < wp.min(nacon[0], naconmax):
            wp.atomic_add(count, worldid[cid], 1)

    @wp.kernel(module="unique", enable_backward=False)
    def fold_peaks(nefc: wp.array(dtype=int), nacon: wp.array(dtype=int), ncollision: wp.array(dtype=int),
                   count: wp.array(dtype=int), peak_ncon: wp.array(dtype=int), peak_nefc: wp.array(dtype=int),
                   peak_pool: wp.array(dtype=int)):
        w = wp.tid()
        peak_ncon[w] = wp.max(peak_ncon[w], count[w])
        peak_nefc[w] = wp.max(peak_nefc[w], nefc[w])
        count[w] = 0
        if w == 0:
            peak_pool[0] = wp.max(peak_pool[0], ncollision[0])
            peak_pool[1] = wp.max(peak_pool[1], nacon[0])

    _KERNELS = (count_contacts, fold_peaks)
    return _KERNELS
