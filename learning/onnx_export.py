"""A policy's actor as ONNX for deployment: the deterministic action of `ppo.act` on one step.

Inputs: one float32 tensor per actor observation group, named by the group, [batch, dim]
(`policy.obs_dims`), and for a GRU policy `h` [batch, H], the hidden state (zeros at the first
step of an episode). Outputs: `action` [batch, A] (the policy's mean) and for a GRU `h_out`.
For a joint-action policy (A = 12) the robot takes default_pose + action_scale * clip(action,
+-action_clip) as joint targets, as `cli export-policy`'s sidecar states; an FTG policy's actions
(A = 16) need seed 002's generator and IK (physics.ftg), which are not in the graph, so `cli
export-policy` refuses it. The running normaliser is part of the graph. The JSON sidecar states the
observation layout, scales, the robot's default pose, action scale and the control rate.

A depth student's image group (`depth`, [batch, 48 * 64], the depth pipeline's output in
[0, 1]: physics.depth) passes the normaliser by and its encoder is in the graph: Conv (valid),
MaxPool, LeakyRelu per layer, then a dense layer, the latent joining the normalised vector
groups where networks.ActorCritic puts it.

Built from plain ops (MatMul, Add, Elu, Sigmoid, Tanh, Mul, Sub, Div, Sqrt, Clip, Concat; Conv,
MaxPool, LeakyRelu, Transpose, Reshape for an image), each line the formula of the Flax layer it
mirrors (learning.networks: Dense, ELU, GRUCell, ImageEncoder).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from learning import networks
from learning.checkpoint import Policy
from learning.ppo import NORMALIZE_CLIP


class OnnxExportError(ValueError):
    """A policy this exporter cannot write (more than one image group)."""


def export_actor(policy: Policy, out: str | Path, sidecar: dict | None = None) -> tuple[Path, Path]:
    """Writes `out` (.onnx) and `out` with .json (the sidecar); returns both paths."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    net = policy.network
    images = networks.image_groups(net.actor_obs)
    if len(images) > 1:
        raise OnnxExportError(f"the actor reads {len(images)} image groups {images}: one image encoder is exported")
    params = policy.params["params"]
    nodes, inits = [], []

    def const(name, value, dtype=np.float32):
        inits.append(numpy_helper.from_array(np.asarray(value, dtype), name))
        return name

    def op(kind, inputs, name, **attrs):
        nodes.append(helper.make_node(kind, inputs, [name], name=name, **attrs))
        return name

    def dense(x, layer, name):  # x @ kernel + bias
        y = op("MatMul", [x, const(f"{name}.kernel", layer["kernel"])], f"{name}.matmul")
        return op("Add", [y, const(f"{name}.bias", layer["bias"])], name) if "bias" in layer else y

    groups = list(net.actor_obs)
    graph_inputs = [helper.make_tensor_value_info(g, TensorProto.FLOAT, ["batch", policy.obs_dims[g]]) for g in groups]
    vector = list(networks.vector_groups(net.actor_obs))
    x = op("Concat", vector, "obs", axis=1) if len(vector) > 1 else vector[0]
    # the running normaliser: clip((x - mean) / sqrt(var + 1e-8), +-5)
    stats = policy.actor_stats
    centred = op("Sub", [x, const("norm.mean", stats.mean)], "norm.centred")
    scale = op("Sqrt", [op("Add", [const("norm.var", stats.var), const("norm.eps", 1e-8)], "norm.var_eps")], "norm.std")
    x = op("Clip", [op("Div", [centred, scale], "norm.scaled"), const("norm.lo", -NORMALIZE_CLIP), const("norm.hi", NORMALIZE_CLIP)],
           "norm.out")
    if images:  # networks.ImageEncoder, NCHW: a single channel's [N, h, w, 1] is [N, 1, h, w] in memory
        enc = params["actor_image"]
        y = op("Reshape", [images[0], const("image.shape", [-1, 1, *net.image_hw], np.int64)], "image.nchw")
        for k, (kernel, pool) in enumerate(zip(net.image_kernels, net.image_pools)):
            conv = enc[f"Conv_{k}"]  # kernel [kh, kw, C, O] -> ONNX's [O, C, kh, kw]
            y = op("Conv", [y, const(f"image.{k}.kernel", np.transpose(conv["kernel"], (3, 2, 0, 1))),
                            const(f"image.{k}.bias", conv["bias"])], f"image.{k}.conv", kernel_shape=[kernel, kernel])
            if pool > 1:  # floor mode: the rows and columns past the last whole block dropped, as max_pool does
                y = op("MaxPool", [y], f"image.{k}.pool", kernel_shape=[pool, pool], strides=[pool, pool])
            y = op("LeakyRelu", [y], f"image.{k}.act", alpha=0.01)
        # the dense layer reads Flax's NHWC flattening
        y = op("Reshape", [op("Transpose", [y], "image.nhwc", perm=[0, 2, 3, 1]), const("image.flat", [0, -1], np.int64)],
               "image.flatten")
        latent = op("LeakyRelu", [dense(y, enc["Dense_0"], "image.dense")], "image.latent", alpha=0.01)
        x = op("Concat", [x, latent], "actor_in", axis=1)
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
