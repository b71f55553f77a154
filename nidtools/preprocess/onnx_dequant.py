"""Rewrite dynamically quantised convolutions to float convolutions, in memory.

onnxruntime's dynamic quantisation turns every ``Conv`` into::

    x ──DynamicQuantizeLinear──► x_q, x_scale, x_zp
    ConvInteger(x_q, W_q, x_zp, W_zp) ──Cast(float)──► Mul(·, x_scale * W_scale) ──► y

On a CPU without VNNI, ``ConvInteger`` is several times slower than a float
``Conv``. Since ``(x_q - x_zp) * x_scale ≈ x``, the chain equals
``Conv(x, (W_q - W_zp) * W_scale)``: the same int8 weights, dequantised once at
load time, with float activations (no activation rounding, so it is also closer to
the original float network). The file on disk is never changed.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import onnx
from onnx import helper, numpy_helper

_CONV_ATTRS = ("auto_pad", "dilations", "group", "kernel_shape", "pads", "strides")


def _prune_dead(graph: onnx.GraphProto) -> None:
    """Drop nodes whose outputs nobody reads, then initializers nobody reads."""
    graph_outputs = {o.name for o in graph.output}
    while True:
        used = {name for node in graph.node for name in node.input} | graph_outputs
        dead = [n for n in graph.node if not any(o in used for o in n.output if o)]
        if not dead:
            break
        for node in dead:
            graph.node.remove(node)
    used = {name for node in graph.node for name in node.input} | graph_outputs
    for init in [i for i in graph.initializer if i.name not in used]:
        graph.initializer.remove(init)


def dequantize_conv_integer(model: onnx.ModelProto) -> tuple[onnx.ModelProto, int]:
    """Return a copy of ``model`` with each matching ConvInteger chain as a float Conv.

    A ConvInteger that is not in the pattern above (activation not from
    DynamicQuantizeLinear, weights not constant, other consumers) is left as it is.

    Returns:
        ``(model, n_rewritten)``.
    """
    model = onnx.ModelProto.FromString(model.SerializeToString())
    graph = model.graph
    nodes = list(graph.node)  # one Python object per node, so indices stay meaningful
    inits = {i.name: i for i in graph.initializer}
    producer = {o: k for k, n in enumerate(nodes) for o in n.output}
    consumers: dict[str, list[int]] = defaultdict(list)
    for k, n in enumerate(nodes):
        for name in n.input:
            consumers[name].append(k)
    replacements: dict[int, onnx.NodeProto] = {}  # index of the scaling Mul -> new Conv
    removed: set[int] = set()
    for k_ci, ci in enumerate(nodes):
        if ci.op_type != "ConvInteger":
            continue
        x_q, w_q = ci.input[0], ci.input[1]
        w_zp_name = ci.input[3] if len(ci.input) > 3 else ""
        dql = nodes[producer[x_q]] if x_q in producer else None
        if dql is None or dql.op_type != "DynamicQuantizeLinear" or w_q not in inits:
            continue
        if w_zp_name and w_zp_name not in inits:
            continue
        k_cast = consumers.get(ci.output[0], [])
        if len(k_cast) != 1 or nodes[k_cast[0]].op_type != "Cast":
            continue
        cast = nodes[k_cast[0]]
        k_mul = consumers.get(cast.output[0], [])
        if len(k_mul) != 1 or nodes[k_mul[0]].op_type != "Mul":
            continue
        mul = nodes[k_mul[0]]
        scale_name = next((i for i in mul.input if i != cast.output[0]), "")
        scale_node = nodes[producer[scale_name]] if scale_name in producer else None
        if (
            scale_node is None
            or scale_node.op_type != "Mul"
            or dql.output[1] not in scale_node.input
        ):
            continue
        w_scale_name = next((i for i in scale_node.input if i != dql.output[1]), "")
        if w_scale_name not in inits:
            continue
        w_int = numpy_helper.to_array(inits[w_q]).astype(np.float32)
        per_channel = (-1,) + (1,) * (w_int.ndim - 1)

        def broadcast(a: np.ndarray, shape: tuple[int, ...] = per_channel) -> np.ndarray:
            return a.reshape(shape) if a.size > 1 else a.reshape(())

        w_zp = (
            broadcast(numpy_helper.to_array(inits[w_zp_name]).astype(np.float32))
            if w_zp_name
            else np.float32(0)
        )
        w_scale = broadcast(numpy_helper.to_array(inits[w_scale_name]).astype(np.float32))
        w_name = f"{w_q}__dequantized"
        graph.initializer.append(
            numpy_helper.from_array(((w_int - w_zp) * w_scale).astype(np.float32), w_name)
        )
        conv = helper.make_node(
            "Conv",
            [dql.input[0], w_name],
            [mul.output[0]],
            name=f"{ci.name or 'ConvInteger'}__float{k_ci}",
        )
        conv.attribute.extend(a for a in ci.attribute if a.name in _CONV_ATTRS)
        replacements[k_mul[0]] = conv
        removed.update({k_ci, k_cast[0]})
    if replacements:
        new_nodes = [replacements.get(k, n) for k, n in enumerate(nodes) if k not in removed]
        del graph.node[:]
        graph.node.extend(new_nodes)
        _prune_dead(graph)
    return model, len(replacements)
