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
                                  4 feet, base, 4 thighs, 4 shanks (mjcf.ModelIndex.contact_bodies)
  torque (N, 12)                  actuator forces after the clip (N m)
  heights (N, nscan)              terrain height under each scan point (m, world z; heightmap.NO_SURFACE over a pit)
  foot_ground (N, 4, 5)           terrain height under each foot, then FOOT_PROBE m ahead/behind/left/right
                                  (a spread among them marks an edge)
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import traceback
from multiprocessing import shared_memory

import numpy as np

from physics.heightmap import WorldGeoms, surface_height
from physics.mjcf import model_index
from physics.robot import Quadruped
from physics.terrain import TerrainParams
from physics.world import PER_WORLD_FIELDS, PhysicsParams, WorldSpec, per_world_fields, spawn_qpos, world_model

FOOT_PROBE = 0.05
FOOT_PROBE_XY = np.array([[0, 0], [FOOT_PROBE, 0], [-FOOT_PROBE, 0], [0, FOOT_PROBE], [0, -FOOT_PROBE]], float)


@dataclasses.dataclass(frozen=True)
class ScanConfig:
    """Height-scan grid in the base's yaw frame (Extreme Parkour: 12 x 11 dots, x -0.45..1.2 m)."""

    x_min: float = -0.45
    x_max: float = 1.2  # forward range; the parkour study compares 1.51 and 3.51 m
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
        nconmax: int = 8,
        njmax: int = 32,
    ):
        self.world, self.nworld, self.scan, self.device = world, nworld, scan, device
        self.nominal = world.robot.load()
        template = world_model(world, self.nominal, np.ones(4))
        self.index = model_index(template, self.nominal)
        self.nq, self.nv = template.nq, template.nv
        nscan = len(scan.points())
        shapes = {
            "ctrl": (nworld, template.nu),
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
        }
        self._shm = {k: shared_memory.SharedMemory(create=True, size=max(4, 4 * int(np.prod(s)))) for k, s in shapes.items()}
        self.buf = {k: np.ndarray(s, np.float32, buffer=self._shm[k].buf) for k, s in shapes.items()}
        nshards = nshards or default_nshards(device)
        nshards = max(1, min(nshards, nworld))
        bounds = np.linspace(0, nworld, nshards + 1).astype(int)
        self.shards = list(zip(bounds[:-1], bounds[1:]))
        ctx = mp.get_context("spawn")
        self._conns, self._procs = [], []
        names = {k: (v.name, shapes[k]) for k, v in self._shm.items()}
        for lo, hi in self.shards:
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker,
                args=(world, self.nominal, int(lo), int(hi), names, scan, device, nconmax, njmax, child),
                daemon=True,
            )
            proc.start()
            self._conns.append(parent)
            self._procs.append(proc)
        self._gather()  # waits until every worker has built its model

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
        """Gives worlds `ids` the designs xi (len(ids), 4), terrain rows and physics parameters;
        fills self.buf['spawn'][ids]."""
        ids = np.asarray(ids, dtype=int)
        xi = np.asarray(xi, dtype=float).reshape(len(ids), 4)
        physics = physics if physics is not None else [PhysicsParams()] * len(ids)
        msgs = [
            ("configure", (ids[m], xi[m], terrain.take(m), [p for p, keep in zip(physics, m) if keep]))
            for m in self._split(ids)
        ]
        self._broadcast(msgs)

    def step(self, substeps: int) -> None:
        """Steps every world `substeps` physics steps with buf['ctrl'] held. Outputs land in self.buf."""
        self._broadcast([("step", (substeps,))] * len(self.shards))

    def respawn(self, ids, xi: np.ndarray, terrain: TerrainParams, physics: list[PhysicsParams], joint_noise: np.ndarray) -> None:
        """configure() + a fresh episode standing at the spawn pose (+ joint_noise (len(ids), 12))
        in one round trip: what the env does for every world that finished."""
        ids = np.asarray(ids, dtype=int)
        xi = np.asarray(xi, dtype=float).reshape(len(ids), 4)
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

    def close(self) -> None:
        for conn, proc in zip(self._conns, self._procs):
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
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


def _worker(world: WorldSpec, nominal: Quadruped, lo, hi, names, scan, device, nconmax, njmax, conn):
    try:
        shard = _Shard(world, nominal, lo, hi, names, scan, device, nconmax, njmax)
        conn.send(("ok", None))
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        cmd, arg = conn.recv()
        if cmd == "close":
            break
        try:
            conn.send(("ok", getattr(shard, cmd)(*([arg] if cmd == "fields" else arg))))
        except Exception:
            conn.send(("error", traceback.format_exc()))
    shard.release()


class _Shard:
    """Worlds [lo, hi) of the batch in one mujoco_warp Model/Data."""

    def __init__(self, world, nominal, lo, hi, names, scan: ScanConfig, device, nconmax, njmax):
        import warp as wp

        wp.config.quiet = True
        wp.config.log_level = 30  # warnings only: no per-module load lines
        import mujoco_warp as mjw

        self.wp, self.mjw = wp, mjw
        self.world, self.nominal, self.lo, self.hi = world, nominal, lo, hi
        self.n = n = hi - lo
        self.shm = {k: shared_memory.SharedMemory(name=name) for k, (name, _) in names.items()}
        self.buf = {k: np.ndarray(shape, np.float32, buffer=self.shm[k].buf)[lo:hi] for k, (_, shape) in names.items()}
        template = world_model(world, nominal, np.ones(4), TerrainParams.flat(1).row(0))
        self.index = model_index(template, nominal)
        self.host = {k: np.repeat(v[None], n, axis=0) for k, v in per_world_fields(template).items()}
        spawn = spawn_qpos(template, world, TerrainParams.flat(1).row(0))
        self.buf["spawn"][:] = spawn
        self.buf["reset_qpos"][:] = spawn
        self.buf["reset_qvel"][:] = 0
        self.device = wp.get_device(device)
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(template, batch_sizes={f: n for f in PER_WORLD_FIELDS})
            self.m.opt.warn_overflow = 0
            self.d = mjw.make_data(template, nworld=n, nconmax=nconmax, njmax=njmax)
            self.static_geoms = np.flatnonzero(template.body_weldid[template.geom_bodyid] == 0)
            self._upload_fields()
            self.scan = scan.points()
            self.geoms = WorldGeoms.of(template)
            self.geom_body = template.geom_bodyid.copy()
            self.slot_of_body = np.full(template.nbody, -1)
            self.slot_of_body[self.index.contact_bodies] = np.arange(len(self.index.contact_bodies))
            self.write_state(np.arange(lo, hi), True)

    def _upload_fields(self, rows=None):
        """Copy host fields to the device model: all worlds, or only `rows` (a reset touches a
        few worlds; the whole set is ~15 MB at 2048 worlds)."""
        for name, value in self.host.items():
            array = getattr(self.m, name)
            if rows is None:
                array.assign(value)
            elif value.size:
                for r in map(int, rows):  # numpy ints break warp's slice pointer
                    array[r : r + 1].assign(value[r : r + 1])
        self._place_static_geoms(slice(None) if rows is None else np.asarray(rows, dtype=int))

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
            for k, r in enumerate(map(int, rows)):  # numpy ints break warp's slice pointer
                self.d.geom_xpos[r : r + 1].assign(xpos[k : k + 1])
                self.d.geom_xmat[r : r + 1].assign(xmat[k : k + 1])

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

    def respawn(self, ids, xi, terrain: TerrainParams, physics, joint_noise):
        self.configure(ids, xi, terrain, physics)
        rows = np.asarray(ids) - self.lo
        self.buf["reset_qpos"][rows] = self.buf["spawn"][rows]
        self.buf["reset_qpos"][rows, 7:] += joint_noise
        self.buf["reset_qvel"][rows] = 0.0
        self.write_state(ids, True)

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

    def fields(self, world_id):
        """Read back from the device model, so tests see what the kernels see."""
        i = world_id - self.lo
        with self.wp.ScopedDevice(self.device):
            return {k: getattr(self.m, k).numpy()[i].copy() for k in self.host}

    def step(self, substeps):
        with self.wp.ScopedDevice(self.device):
            self.d.ctrl.assign(self.buf["ctrl"])
            for _ in range(substeps):
                self.mjw.step(self.m, self.d)
            self._publish(self.d.qpos.numpy(), self.d.qvel.numpy())
            self.buf["contact"][:] = self._contacts()
            self.buf["torque"][:] = self.d.actuator_force.numpy()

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
        count = int(d.nacon.numpy()[0])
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
