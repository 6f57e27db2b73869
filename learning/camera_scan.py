"""The height scan as the head depth camera would show it, an observation group of its own
("camera_scan") for policies that must see the ground the way a depth student does: the scan of
the step the frame it would see was taken (frames at 10 Hz, the newest at least the camera's
latency old, 0.20-0.26 s drawn per episode: physics.depth's rule), the rows nearer than x m ahead
of the base zeroed, out of the camera's view. A PPO teacher that reads it (`cli pretrain
--camera-scan`) learns by reward to remember the gap it saw and to act ahead of a late view,
which a student distilled from a full-scan teacher (learning.distill, scan_view "camera") did
not learn from labels (issue 14, sessions 34-36); its depth student then only has to read each
frame, with no memory of its own to learn.

No camera is rendered: the view needs only when frames would be taken. CameraScanEnv keeps,
beside the wrapped env, a frame-time stream (physics.depth.DepthStream with 1x1 frames) and the
scans of the last steps; a renderer's stream, where the env has one, is its own.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from learning import checkpoint
from learning.networks import NetworkConfig
from physics import depth
from physics.depth import DepthConfig, DepthStream

GROUP = "camera_scan"  # the observation group
SCAN = "height_scan"  # the env's group it is a view of
CAMERA_SCAN_X = 0.75  # m ahead of the base: nearer rows are out of view (the floor shows from 0.74 m)


def scan_view(cam: DepthConfig, dt: float, near: np.ndarray) -> Callable:
    """A jitted view(step, stream, scan, scans, ramp=1.0) -> (scans, seen): step (N,) the worlds'
    episode steps, stream their frame times (DepthStream: time (N, K) s, latency (N,) s), scan
    (N, S) the env's scan now, scans (N, k, S) the scans of the last k policy steps newest first
    (None: none yet, every world as at its episode start), ramp the share of each world's latency
    the view keeps; near (S,) bool, the rows out of view. seen (N, S): the scan of the step the
    frame a world sees was taken (physics.depth.observe's rule run on the frames' times), zero
    where near; scans the history with this step's scan first."""
    k = int(np.ceil((cam.latency_s[1] + cam.period_s) / dt - 1e-9)) + 1  # the oldest frame a world may show, in steps
    near = jnp.asarray(near)

    @jax.jit
    def view(step, stream, scan, scans, ramp=1.0):
        fresh = jnp.repeat(scan[:, None], k, axis=1)
        if scans is not None:  # an episode's first step: nothing older exists (depth.start: nor in the camera)
            fresh = jnp.where((step == 0)[:, None, None], fresh, jnp.concatenate([scan[:, None], scans[:, :-1]], axis=1))
        t = step * dt
        taken = depth.observe(stream.replace(frames=stream.time[:, :, None, None], latency=stream.latency * ramp), t)[:, 0, 0]
        age = jnp.clip(jnp.round((t - taken) / dt).astype(jnp.int32), 0, k - 1)
        seen = jnp.take_along_axis(fresh, age[:, None, None], axis=1)[:, 0]
        return fresh, jnp.where(near, 0.0, seen)

    return view


# what a robot with a depth camera knows besides the view: its joints, IMU and last actions (and
# their history), and its own leg lengths; not the env's privileged groups (the obstacle, the
# track, the true velocity and physical parameters)
ROBOT_GROUPS = ("proprio", "history", "design")


def camera_network(net: NetworkConfig, robot_only: bool = False) -> NetworkConfig:
    """net with its actor reading the camera's view where it read the scan (the same columns, so
    a scan policy's weights read the view as they read the scan); the critic keeps the env's
    scan (a privileged critic). robot_only: refuse an actor that reads more than ROBOT_GROUPS
    and the scan (a privileged teacher's: its view would be no camera's)."""
    if SCAN not in net.actor_obs:
        raise ValueError(f"the camera's view replaces the actor's {SCAN!r}: this actor reads {net.actor_obs}")
    extra = [g for g in net.actor_obs if g not in (*ROBOT_GROUPS, SCAN)]
    if robot_only and extra:
        raise ValueError(f"its actor reads privileged groups {extra}: start from a scan-eyed student "
                         f"(cli distill --scan-eyes), whose actor reads {ROBOT_GROUPS} and the scan only")
    return dataclasses.replace(net, actor_obs=tuple(GROUP if g == SCAN else g for g in net.actor_obs))


FLAT_VAR = 1e-6  # a normaliser variance no scan input of real ground has (heights vary by cm at least)


def check_start(policy: checkpoint.Policy) -> None:
    """Raises ValueError unless `policy` can start a camera-scan run: its actor reads the scan and
    nothing privileged (camera_network's robot_only)."""
    camera_network(policy.network, robot_only=True)


def flat_critic_scan(policy: checkpoint.Policy) -> np.ndarray:
    """The critic input columns of `policy`'s scan whose normaliser never varied (variance below
    FLAT_VAR): a critic that read the camera's view, whose near rows are always zero."""
    from learning.distill import critic_columns  # distill imports this module

    if SCAN not in policy.network.critic_obs:
        return np.zeros(0, int)
    cols = critic_columns(policy.network, policy.obs_dims, (SCAN,))
    return cols[np.asarray(policy.critic_stats.var)[cols] < FLAT_VAR]


def revive_critic_scan(policy: checkpoint.Policy) -> tuple[checkpoint.Policy, int]:
    """The policy with its critic ready for the env's scan where it only ever saw the view's zeros
    (flat_critic_scan): those inputs get zero first-layer weights (the MLP's, or the GRU's three
    input kernels) and the median normaliser mean and variance of the scan's other inputs. Under
    their old statistics the env's scan would sit at the normaliser's clip; normalised they were
    0, so their weights never learnt and the value is the same as before for any scan there.
    Returns (policy, how many inputs were revived)."""
    from learning.distill import critic_columns

    flat = flat_critic_scan(policy)
    if not len(flat):
        return policy, 0
    stats = policy.critic_stats
    cols = critic_columns(policy.network, policy.obs_dims, (SCAN,))
    live = np.setdiff1d(cols, flat)
    if not len(live):
        raise ValueError("every one of its critic's scan inputs never varied: no statistics to start them from")
    mean = jnp.asarray(stats.mean).at[flat].set(float(np.median(np.asarray(stats.mean)[live])))
    var = jnp.asarray(stats.var).at[flat].set(float(np.median(np.asarray(stats.var)[live])))
    params = jax.tree_util.tree_map(lambda x: x, policy.params)  # a copy to edit
    inner = params["params"]
    if policy.network.gru_size:
        cell = inner["critic_rnn"]["Scan_ResetGRU_0"]["GRUCell_0"]
        layers = [(cell, k) for k in ("ir", "iz", "in")]
    else:
        layers = [(inner["critic"], "Dense_0")]
    for owner, name in layers:
        owner[name] = {**owner[name], "kernel": jnp.asarray(owner[name]["kernel"]).at[flat].set(0.0)}
    return policy.replace(params=params, critic_stats=stats.replace(mean=mean, var=var)), int(len(flat))


def camera_start(policy_dir: str | Path, out: str | Path) -> Path:
    """Writes to `out` the policy at `policy_dir` with its actor reading the camera's view in the
    scan's place (camera_network): the same weights and normalisers, so it starts a camera-scan
    run acting as the scan policy would on the view (check_start first); a critic that read the
    view is made ready for the env's scan (revive_critic_scan, the count in the meta). Returns `out`."""
    policy = checkpoint.load_policy(policy_dir)
    check_start(policy)
    policy, revived = revive_critic_scan(policy)
    net = camera_network(policy.network)
    dims = {**policy.obs_dims, GROUP: policy.obs_dims[SCAN]}
    meta = {**policy.meta, "camera_start_of": str(policy_dir), "camera_start_revived_critic_inputs": revived}
    checkpoint.save(out, checkpoint.policy_as_state(policy), net, dims, meta, link=False)
    return Path(out)


class FrameClock:
    """When the frames of a camera that nothing renders would be taken: a frame-time stream
    (physics.depth.DepthStream with 1x1 frames) on physics.env's camera clock, a frame for every
    world after each step whose global step count is a multiple of the camera period, a world's
    episode start restarting its stream with a new latency (physics.depth.start). A view of the
    scan (scan_view) needs only these times: no render."""

    def __init__(self, cam: DepthConfig, dt: float, seed: int = 0):
        self.every = int(round(cam.period_s / dt))
        if self.every < 1 or abs(self.every * dt - cam.period_s) > 1e-9:
            raise ValueError(f"the camera period {cam.period_s} s is not a multiple of the policy step {dt} s")
        self.dt, self.cfg = dt, dataclasses.replace(cam, size=(1, 1))
        self._start = jax.jit(functools.partial(depth.start, cfg=self.cfg))
        self._push = jax.jit(depth.push)
        self.key = jax.random.PRNGKey(seed)
        self.stream: DepthStream | None = None

    def start(self, mask: jnp.ndarray) -> DepthStream:
        """Worlds in mask (N,) bool start their episodes' frame times; returns the stream."""
        n = mask.shape[0]
        if self.stream is None:
            self.stream = DepthStream.zeros(n, self.cfg)
        self.key, sub = jax.random.split(self.key)
        self.stream = self._start(self.stream, mask, jnp.zeros((n, 1, 1)), sub)
        return self.stream

    def after_step(self, state) -> DepthStream:
        """The stream after the env step that returned `state` (its total_steps, step and done)."""
        if int(state.total_steps) % self.every == 0:
            # a world that just reset took this frame in its old episode: start() replaces it
            self.stream = self._push(self.stream, jnp.zeros((state.done.shape[0], 1, 1)),
                                     jnp.asarray(state.step * self.dt, jnp.float32))
        if bool(jnp.any(state.done)):
            self.start(state.done)
        return self.stream

    def state_dict(self) -> dict:
        """What a checkpoint keeps to go on with the same frame times and latency draws."""
        return {"key": self.key, "time": self.stream.time, "latency": self.stream.latency}

    def load(self, saved: dict) -> None:
        time = jnp.asarray(saved["time"])
        self.key = jnp.asarray(saved["key"], jnp.uint32)
        self.stream = DepthStream.zeros(time.shape[0], self.cfg).replace(time=time, latency=jnp.asarray(saved["latency"]))


VIEW_META = "scan_view"  # a checkpoint's meta: {"x": m} where its actor read the view in the scan's place


def for_policy(policy: checkpoint.Policy, env, seed: int = 0):
    """`env` as `policy`'s actor saw the ground in training: a camera-scan policy (its actor reads
    GROUP; `cli pretrain --camera-scan`, meta "camera_scan") gets GROUP, a student distilled on
    the camera's view of the scan (learning.distill, scan_view "camera": meta VIEW_META) the view
    in the scan's place (its critic then reads the view too, what no evaluation uses), each with
    the x its run used; any other policy gets `env` itself."""
    if GROUP in policy.network.actor_obs:
        return CameraScanEnv(env, policy.meta.get("camera_scan", {}).get("x", CAMERA_SCAN_X), seed=seed)
    if VIEW_META in policy.meta and SCAN in policy.network.actor_obs:
        return CameraScanEnv(env, policy.meta[VIEW_META]["x"], seed=seed, into=SCAN)
    return env


class CameraScanEnv:
    """A BatchedEnv (physics.env) whose observations also hold GROUP (or, into=SCAN, hold it in
    the scan's place), the scan as the camera
    would show it (scan_view), for the state its last reset, step or restore returned. Its frame
    times: the renderer's stream where the env renders (state.depth), else its own (frames at
    the env's camera rate, taken after a step as the renderer's are, a latency drawn per episode).
    Its snapshot keeps the view's clock and scan history: a restored env goes on exactly.
    Everything else is the wrapped env's."""

    def __init__(self, env, x: float = CAMERA_SCAN_X, cam: DepthConfig | None = None, seed: int = 0, into: str = GROUP):
        if into not in (GROUP, SCAN):
            raise ValueError(f"the view goes into {GROUP!r} or {SCAN!r}, got {into!r}")
        self.env, self._into = env, into
        self.cam = cam or env.cfg.depth or DepthConfig()
        self.obs_dims = {**env.obs_dims, into: env.obs_dims[SCAN]}
        self._renders = getattr(env.cfg, "depth", None) is not None
        self._clock = FrameClock(self.cam, env.dt, seed)
        self._view = scan_view(self.cam, env.dt, env.cfg.scan.points()[:, 0] < x)
        self._last = self._obs = self._scans = self._before = None

    def __getattr__(self, name):  # dt, cfg, rollout_metrics, close, ...
        return getattr(self.env, name)

    def _see(self, state):
        obs = self.env.observe(state)
        stream = state.depth if self._renders else self._clock.stream
        before = self._scans
        self._scans, seen = self._view(state.step, stream, obs[SCAN], before)
        # the history this view was made from (none yet: the view repeated this scan, as _scans holds)
        self._before = self._scans if before is None else before
        self._last, self._obs = state, {**obs, self._into: seen}
        return state

    def reset(self, key, levels=None, stagger=False):
        state = self.env.reset(key, levels=levels, stagger=stagger)
        self._scans = None
        self._clock.start(jnp.ones(state.done.shape, bool))
        return self._see(state)

    def snapshot(self, state) -> dict:
        """The wrapped env's snapshot of `state` (the last one returned) with the view's own state:
        its frame clock and the scan history the last view was made from, so that a restored env
        sees as this one goes on to (an exact resume)."""
        if state is not self._last:
            raise RuntimeError("CameraScanEnv snapshots the state its last reset, step or restore returned")
        return {**self.env.snapshot(state), "camera_scan": {"clock": self._clock.state_dict(), "scans": self._before}}

    def restore(self, snapshot):
        """A snapshot's worlds; one without the view's state (written before it was kept) sees as at
        an episode start."""
        saved = snapshot.get("camera_scan")
        state = self.env.restore({k: v for k, v in snapshot.items() if k != "camera_scan"})
        if saved is None:
            self._scans = None
            self._clock.start(jnp.ones(state.done.shape, bool))
        else:
            self._clock.load(saved["clock"])
            self._scans = jnp.asarray(saved["scans"])
        return self._see(state)

    def step(self, state, action):
        state = self.env.step(state, action)
        if not self._renders:
            self._clock.after_step(state)
        return self._see(state)

    def observe(self, state) -> dict:
        if state is not self._last:
            raise RuntimeError("CameraScanEnv observes the state its last reset, step or restore returned")
        return self._obs
