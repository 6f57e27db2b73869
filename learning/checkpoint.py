"""Checkpoints: a policy that loads without the training code, plus the state to resume.

A checkpoint folder holds
  network.json        NetworkConfig, observation dims, env facts the policy needs (format 1)
  policy.msgpack      params + observation normalisers (flax.serialization)
  train_state.msgpack optimiser state, learning rate, RNG key, iteration, curriculum levels
                      (only for resuming; inference ignores it)
  collector.msgpack   the env's state, hidden states and episode starts (resuming the same episodes)
A run's `checkpoint` is a symbolic link to the newest complete `checkpoint-<iteration>` folder,
swapped in one rename: a kill never leaves a half checkpoint nor a moment without one.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization, struct

from learning import networks
from learning.networks import NetworkConfig
from learning.ppo import RunningStats, TrainState

FORMAT = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or from another network."""


@struct.dataclass
class Policy:
    """What inference needs: act with `learning.ppo.act(policy.network, policy.as_state(), ...)`."""

    network: NetworkConfig = struct.field(pytree_node=False)
    obs_dims: dict = struct.field(pytree_node=False)
    meta: dict = struct.field(pytree_node=False)
    params: dict
    actor_stats: RunningStats
    critic_stats: RunningStats


def save(path: str | Path, state: TrainState, network: NetworkConfig, obs_dims: dict, meta: dict, env_levels=None,
         extra: dict[str, bytes | None] | None = None, link: bool = True) -> Path:
    """Writes the checkpoint `path` atomically. link (a run's rolling checkpoint/): a complete
    folder `path.name + "-<iteration>"` beside it, then `path`, a symbolic link, swapped to it in
    one rename, so at every moment `path` is a whole checkpoint. Otherwise (a kept snapshot)
    the complete folder is renamed to `path`. `extra`: more files (name -> bytes; None skips)."""
    path = Path(path)
    final = path.with_name(f"{path.name}-{int(state.iteration):06d}") if link else path
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    # the rate the learning ended at, for the model card; a run from the policy starts at the
    # adaptive schedule's floor (ppo.start_learning_rate), not at this
    meta = {**meta, "final_learning_rate": float(state.learning_rate)}
    header = {"format": FORMAT, "network": dataclasses.asdict(network), "obs_dims": obs_dims, "meta": meta}
    (tmp / "network.json").write_text(json.dumps(header, indent=2))
    policy = {"params": state.params, "actor_stats": state.actor_stats, "critic_stats": state.critic_stats}
    (tmp / "policy.msgpack").write_bytes(serialization.to_bytes(jax.device_get(policy)))
    train = {
        "opt_state": state.opt_state,
        "learning_rate": state.learning_rate,
        "key": state.key,
        "iteration": state.iteration,
        "env_levels": np.asarray(env_levels if env_levels is not None else np.zeros(0, np.int32)),
    }
    (tmp / "train_state.msgpack").write_bytes(serialization.to_bytes(jax.device_get(train)))
    for name, data in (extra or {}).items():
        if data is not None:
            (tmp / name).write_bytes(data)
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    if not link:
        return path
    previous = path.resolve() if path.is_symlink() else None
    if path.is_dir() and not path.is_symlink():  # a folder from before links: replaced once, kept aside
        path.rename(path.with_name(path.name + ".old"))
    link = path.with_name(path.name + ".link")
    link.unlink(missing_ok=True)
    link.symlink_to(final.name)
    link.replace(path)  # atomic: readers see the old or the new checkpoint, never none
    if previous is not None and previous != final.resolve():
        shutil.rmtree(previous, ignore_errors=True)
    shutil.rmtree(path.with_name(path.name + ".old"), ignore_errors=True)
    return path


def _header(path: Path) -> dict:
    if not path.is_dir():
        raise CheckpointError(f"checkpoint folder not found: {path}")
    file = path / "network.json"
    if not file.is_file():
        raise CheckpointError(f"{file} is missing: not a checkpoint folder")
    try:
        header = json.loads(file.read_text())
        network = NetworkConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in header["network"].items()})
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise CheckpointError(f"{file} is corrupt: {err}") from None
    if header.get("format") != FORMAT:
        raise CheckpointError(f"{file} has format {header.get('format')}, expected {FORMAT}")
    header["network"] = network
    return header


def _restore(template, file: Path):
    if not file.is_file():
        raise CheckpointError(f"{file} is missing")
    try:
        raw = serialization.msgpack_restore(file.read_bytes())
    except Exception as err:  # msgpack raises several unrelated types on garbage
        raise CheckpointError(f"{file} is corrupt: {err}") from None
    expected = jax.tree_util.tree_flatten_with_path(serialization.to_state_dict(template))[0]
    got = dict(jax.tree_util.tree_flatten_with_path(raw)[0])
    for key_path, leaf in expected:
        name = jax.tree_util.keystr(key_path)
        if key_path not in got:
            raise CheckpointError(f"{file}: {name} is missing (a checkpoint of another network?)")
        if np.shape(got[key_path]) != np.shape(leaf):
            raise CheckpointError(
                f"{file}: {name} has shape {np.shape(got[key_path])}, the network in network.json needs {np.shape(leaf)}"
            )
    return serialization.from_state_dict(template, raw)


def load_meta(path: str | Path) -> dict:
    """A checkpoint's meta (its recipe, ...) from network.json, without restoring the weights
    (load_policy checks those)."""
    return _header(Path(path))["meta"]


def load_policy(path: str | Path) -> Policy:
    path = Path(path)
    header = _header(path)
    net, dims = header["network"], header["obs_dims"]
    template = {  # the parameters' structure and shapes only (eval_shape: no network is run)
        "params": jax.eval_shape(lambda: networks.init_params(net, dims, jax.random.PRNGKey(0))),
        "actor_stats": RunningStats.zeros(networks.vector_dim(dims, net.actor_obs)),
        "critic_stats": RunningStats.zeros(networks.vector_dim(dims, net.critic_obs)),
    }
    restored = _restore(template, path / "policy.msgpack")
    return Policy(net, dims, header["meta"], restored["params"], restored["actor_stats"], restored["critic_stats"])


def load_train_state(path: str | Path, template: TrainState, obs_dims: dict | None = None) -> tuple[TrainState, np.ndarray]:
    """Full training state for resuming, and the saved curriculum levels; with `obs_dims` (the
    env's), a checkpoint whose observation groups differ is refused here (check_inputs), not
    as a shape error deep in the first update."""
    path = Path(path)
    policy = load_policy(path)
    if obs_dims is not None:
        check_inputs(policy, obs_dims)
    train_template = {
        "opt_state": template.opt_state,
        "learning_rate": template.learning_rate,
        "key": template.key,
        "iteration": template.iteration,
        "env_levels": np.zeros(0, np.int32),
    }
    file = path / "train_state.msgpack"
    if not file.is_file():
        raise CheckpointError(f"{file} is missing")
    raw = serialization.msgpack_restore(file.read_bytes())
    levels = np.asarray(raw.pop("env_levels"))
    train_template.pop("env_levels")
    train = serialization.from_state_dict(train_template, raw)
    state = template.replace(
        params=policy.params,
        actor_stats=policy.actor_stats,
        critic_stats=policy.critic_stats,
        opt_state=train["opt_state"],
        learning_rate=jnp.asarray(train["learning_rate"]),
        key=jnp.asarray(train["key"]),
        iteration=jnp.asarray(train["iteration"]),
    )
    return state, levels


def policy_as_state(policy: Policy) -> TrainState:
    """A TrainState view of a policy, enough for learning.ppo.act."""
    return TrainState(
        params=policy.params,
        opt_state=None,
        actor_stats=policy.actor_stats,
        critic_stats=policy.critic_stats,
        learning_rate=jnp.asarray(0.0),
        key=jax.random.PRNGKey(0),
        iteration=jnp.asarray(0),
    )


# Groups that may grow at their end with their old entries keeping their meaning, so that a
# policy can start a run that reads the longer group (zero weights on the new entries): the height
# scan's points run row by row from behind the base forward, so a longer reach at the same row
# spacing (learning.recipes.scan_config) appends its new rows after the old ones.
EXTENDABLE_GROUPS = ("height_scan",)


def grown_groups(policy: Policy, obs_dims: dict) -> dict[str, tuple[int, int]]:
    """{group: (the policy's size, obs_dims' size)} for the groups of EXTENDABLE_GROUPS the policy
    reads that obs_dims holds longer."""
    names = set(policy.network.actor_obs) | set(policy.network.critic_obs)
    return {n: (policy.obs_dims[n], obs_dims[n]) for n in sorted(names)
            if n in EXTENDABLE_GROUPS and n in policy.obs_dims and isinstance(obs_dims.get(n), int)
            and obs_dims[n] > policy.obs_dims[n]}


def check_inputs(policy: Policy, obs_dims: dict, extendable: bool = False) -> None:
    """The env provides every observation group the policy reads, with the same sizes (with
    `extendable`, a group of EXTENDABLE_GROUPS may be longer: a start that widens the policy)."""
    grown = grown_groups(policy, obs_dims) if extendable else {}
    wrong = {n: (policy.obs_dims.get(n), obs_dims.get(n)) for n in set(policy.network.actor_obs) | set(policy.network.critic_obs)
             if policy.obs_dims.get(n) != obs_dims.get(n) and n not in grown}
    if wrong:
        detail = ", ".join(f"{n}: {a} -> {b}" for n, (a, b) in sorted(wrong.items()))
        raise CheckpointError(f"the checkpoint's observation groups differ from this env's ({detail})")


def added_groups(policy: Policy, net: NetworkConfig, obs_dims: dict) -> dict[str, tuple[str, ...]]:
    """{"actor": groups, "critic": groups}: what `net`'s actor and critic read beyond the policy's
    (appended after them); raises unless the policy can start a run of `net`: same architecture
    otherwise, same input sizes (or longer ones of EXTENDABLE_GROUPS)."""
    old = policy.network
    extra = {"actor": net.actor_obs[len(old.actor_obs):], "critic": net.critic_obs[len(old.critic_obs):]}
    if (net.actor_obs[: len(old.actor_obs)] != old.actor_obs or net.critic_obs[: len(old.critic_obs)] != old.critic_obs
            or dataclasses.replace(net, actor_obs=old.actor_obs, critic_obs=old.critic_obs) != old):
        raise CheckpointError(f"the starting policy was trained with network {old}; this run has {net}")
    check_inputs(policy, obs_dims, extendable=True)
    images = networks.image_groups(extra["actor"] + extra["critic"])
    if images:
        raise CheckpointError(f"a policy cannot start reading images {images}: distil a student instead (cli distill)")
    missing = [n for n in extra["actor"] + extra["critic"] if n not in obs_dims]
    if missing:
        raise CheckpointError(f"observation groups {missing} are not provided; available: {sorted(obs_dims)}")
    return extra


NEW_INPUT_VAR = 1.0  # a fresh normaliser's variance (learning.ppo.RunningStats.zeros)


def new_input_var(group_var) -> float:
    """The least normaliser variance of a widened policy's new input entries: that of the group
    they extend (the median of its old entries' variances, `group_var`), or a fresh normaliser's
    (NEW_INPUT_VAR: the groups are scaled to O(1) by hand) for a new group (None).

    Why a floor at all: the spread at the first observation is no guide to an episode's (the scan
    ahead of a spawn is flat ground; velocity and track offset are 0 in every world, the goal and
    obstacle distance within a std of 0.05 of their 5 m unit), and under the inherited count the
    running update cannot correct a small variance: inputs sat at the normaliser's clip 70-80 % of
    the time (runs/tilt-soft8's first iterations, session 21)."""
    return NEW_INPUT_VAR if group_var is None else float(jnp.median(group_var))


def widen(policy: Policy, net: NetworkConfig, obs_dims: dict, first_obs: dict) -> Policy:
    """The policy as the start of a run that reads more: actor and critic groups appended (e.g.
    "design", a skill's "obstacle") and groups of EXTENDABLE_GROUPS grown at their end (e.g. a
    longer height scan), in actor and critic. The new inputs get zero weights in the first layer
    (the MLP's, or the GRU's input kernels), so the policy acts and values exactly as before
    until it learns to use them, and normaliser statistics from `first_obs` (N, ...) groups
    (the variance at least `new_input_var`'s)."""
    extra = added_groups(policy, net, obs_dims)
    grown = grown_groups(policy, obs_dims)
    if not any(extra.values()) and not grown:
        return policy
    params = jax.tree_util.tree_map(lambda x: x, policy.params)  # a copy to edit
    stats = {"actor": policy.actor_stats, "critic": policy.critic_stats}
    for side, names in (("actor", policy.network.actor_obs), ("critic", policy.network.critic_obs)):
        names = networks.vector_groups(names)  # images come last: the vector offsets hold
        ends = np.cumsum([policy.obs_dims[n] for n in names])
        for name, end in reversed(list(zip(names, ends))):  # the last first: earlier offsets hold
            if name in grown:
                old_n, new_n = grown[name]
                x = jnp.reshape(first_obs[name][..., old_n:new_n], (-1, new_n - old_n))
                floor = new_input_var(stats[side].var[int(end) - old_n:int(end)])
                params, stats[side] = _insert_inputs(params, stats[side], side, net.gru_size, int(end), x, floor)
    for side, names in extra.items():
        if not names:
            continue
        x = networks.concat_groups(first_obs, names)
        x = x.reshape(-1, x.shape[-1])
        params, stats[side] = _insert_inputs(params, stats[side], side, net.gru_size, int(stats[side].mean.shape[0]), x,
                                             var_floor=new_input_var(None))
    dims = {**policy.obs_dims, **{n: obs_dims[n] for n in (*extra["actor"], *extra["critic"], *grown)}}
    return policy.replace(network=net, obs_dims=dims, params=params, actor_stats=stats["actor"], critic_stats=stats["critic"])



def _insert_inputs(params, stats: RunningStats, side: str, gru_size: int, at: int, x, var_floor: float = 1e-6):
    """Zero first-layer rows for new input entries at vector offset `at` of `side`'s input, and
    their normaliser statistics from samples x [N, n] (the variance at least var_floor)."""
    n = x.shape[-1]
    inner = params["params"]
    if gru_size:  # the GRU reads the input: its three input kernels
        cell = inner[f"{side}_rnn"]["Scan_ResetGRU_0"]["GRUCell_0"]
        layers = [(cell, k) for k in ("ir", "iz", "in")]
    else:
        layers = [(inner[side], "Dense_0")]
    for owner, name in layers:
        kernel = owner[name]["kernel"]
        owner[name] = {**owner[name], "kernel": jnp.concatenate([kernel[:at], jnp.zeros((n, kernel.shape[1]), kernel.dtype),
                                                                  kernel[at:]], axis=0)}
    stats = RunningStats(jnp.concatenate([stats.mean[:at], x.mean(0), stats.mean[at:]]),
                         jnp.concatenate([stats.var[:at], jnp.maximum(x.var(0), var_floor), stats.var[at:]]), stats.count)
    return params, stats
