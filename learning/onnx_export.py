"""A policy's actor as ONNX for deployment: the deterministic action of `ppo.act` on one step.

Inputs: one float32 tensor per actor observation group, named by the group, [batch, dim]
(`policy.obs_dims`), and for a GRU policy `h` [batch, H], the hidden state (zeros at the first
step of an episode). Outputs: `action` [batch, A] (the policy's mean) and for a GRU `h_out`.
For a joint-action policy (A = 12) the robot takes default_pose + action_scale * clip(action,
+-action_clip) as joint targets, as `cli export-policy`'s sidecar states; an FTG policy's actions
(A = 16) need seed 002's generator and IK (physics.ftg), which are not in the graph, so `cli
export-policy` refuses it. The running normaliser is part of the graph. The JSON sidecar states the
observation layout, scales, the robot's default pose, action scale and the control rate.

Built from plain ops (MatMul, Add, Elu, Sigmoid, Tanh, Mul, Sub, Div, Sqrt, Clip, Concat), each
line the formula of the Flax layer it mirrors (learning.networks: Dense, ELU, GRUCell).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from learning import networks
from learning.checkpoint import Policy
from learning.ppo import NORMALIZE_CLIP


class OnnxExportError(ValueError):
    """A policy this exporter cannot write (an image encoder)."""


def export_actor(policy: Policy, out: str | Path, sidecar: dict | None = None) -> tuple[Path, Path]:
    """Writes `out` (.onnx) and `out` with .json (the sidecar); returns both paths."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    net = policy.network
    if networks.image_groups(net.actor_obs):
        raise OnnxExportError(f"the actor reads images {networks.image_groups(net.actor_obs)}: its CNN is not exported yet")
    params = policy.params["params"]
    nodes, inits = [], []

    def const(name, value):
        inits.append(numpy_helper.from_array(np.asarray(value, np.float32), name))
        return name

    def op(kind, inputs, name, **attrs):
        nodes.append(helper.make_node(kind, inputs, [name], name=name, **attrs))
        return name

    def dense(x, layer, name):  # x @ kernel + bias
        y = op("MatMul", [x, const(f"{name}.kernel", layer["kernel"])], f"{name}.matmul")
        return op("Add", [y, const(f"{name}.bias", layer["bias"])], name) if "bias" in layer else y

    groups = list(net.actor_obs)
    graph_inputs = [helper.make_tensor_value_info(g, TensorProto.FLOAT, ["batch", policy.obs_dims[g]]) for g in groups]
    x = op("Concat", groups, "obs", axis=1) if len(groups) > 1 else groups[0]
    # the running normaliser: clip((x - mean) / sqrt(var + 1e-8), +-5)
    stats = policy.actor_stats
    centred = op("Sub", [x, const("norm.mean", stats.mean)], "norm.centred")
    scale = op("Sqrt", [op("Add", [const("norm.var", stats.var), const("norm.eps", 1e-8)], "norm.var_eps")], "norm.std")
    x = op("Clip", [op("Div", [centred, scale], "norm.scaled"), const("norm.lo", -NORMALIZE_CLIP), const("norm.hi", NORMALIZE_CLIP)],
           "norm.out")
    outputs = []
    if net.gru_size:
        graph_inputs.append(helper.make_tensor_value_info("h", TensorProto.FLOAT, ["batch", net.gru_size]))
        cell = params["actor_rnn"]["Scan_ResetGRU_0"]["GRUCell_0"]
        r = op("Sigmoid", [op("Add", [dense(x, cell["ir"], "gru.ir"), dense("h", cell["hr"], "gru.hr")], "gru.r_pre")], "gru.r")
        z = op("Sigmoid", [op("Add", [dense(x, cell["iz"], "gru.iz"), dense("h", cell["hz"], "gru.hz")], "gru.z_pre")], "gru.z")
        n = op("Tanh", [op("Add", [dense(x, cell["in"], "gru.in"), op("Mul", [r, dense("h", cell["hn"], "gru.hn")], "gru.rhn")],
                           "gru.n_pre")], "gru.n")
        # h' = (1 - z) n + z h = n + z (h - n)
        h_out = op("Add", [n, op("Mul", [z, op("Sub", ["h", n], "gru.h_minus_n")], "gru.z_mix")], "h_out")
        outputs.append(helper.make_tensor_value_info(h_out, TensorProto.FLOAT, ["batch", net.gru_size]))
        x = h_out
    actor = params["actor"]
    for k in range(len(net.actor_hidden)):
        x = dense(x, actor[f"Dense_{k}"], f"actor.{k}")
        x = op({"elu": "Elu", "relu": "Relu", "tanh": "Tanh"}[net.activation], [x], f"actor.{k}.act")
    action = dense(x, actor[f"Dense_{len(net.actor_hidden)}"], "action")
    outputs.insert(0, helper.make_tensor_value_info(action, TensorProto.FLOAT, ["batch", net.action_dim]))
    graph = helper.make_graph(nodes, "actor", graph_inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="legcodesign")
    onnx.checker.check_model(model)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, out)
    side = out.with_suffix(".json")
    layout = {"inputs": [{"name": g, "dim": int(policy.obs_dims[g])} for g in groups]
              + ([{"name": "h", "dim": net.gru_size, "note": "zeros at an episode's first step; feed h_out back"}] if net.gru_size else []),
              "outputs": ["action"] + (["h_out"] if net.gru_size else []),
              "network": json.loads(json.dumps(net.__dict__, default=list))}
    side.write_text(json.dumps({**layout, **(sidecar or {})}, indent=2) + "\n")
    return out, side
