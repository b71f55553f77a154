"""Tiny ONNX graphs with known outputs, built by the tests themselves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def constant_yolo_model(
    path: Path,
    output0: np.ndarray,
    output1: np.ndarray,
    input_hw=(64, 64),
    names=None,
    metadata=True,
) -> Path:
    """A model whose outputs are fixed arrays (plus 0 x the input, so the input is used)."""
    h, w = input_hw
    names = names if names is not None else {0: "person", 1: "chair"}
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])
    outs = []
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], axes=[1, 2, 3], keepdims=1),
        helper.make_node("Mul", ["m", "zero"], ["m0"]),
        helper.make_node("Reshape", ["m0", "shape3"], ["m3"]),
        helper.make_node("Add", ["c0", "m3"], ["output0"]),
        helper.make_node("Add", ["c1", "m0"], ["output1"]),
    ]
    inits = [
        numpy_helper.from_array(np.zeros((1, 1, 1, 1), np.float32), "zero"),
        numpy_helper.from_array(np.array([1, 1, 1], np.int64), "shape3"),
        numpy_helper.from_array(output0.astype(np.float32), "c0"),
        numpy_helper.from_array(output1.astype(np.float32), "c1"),
    ]
    outs = [
        helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(output0.shape)),
        helper.make_tensor_value_info("output1", TensorProto.FLOAT, list(output1.shape)),
    ]
    graph = helper.make_graph(nodes, "tiny_yolo", [x], outs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if metadata:
        for k, v in {
            "names": repr(names),
            "imgsz": repr([h, w]),
            "stride": "32",
            "task": "segment",
        }.items():
            model.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def single_output_model(path: Path) -> Path:
    """A valid ONNX model that is not a segmentation export (one output)."""
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 32, 32])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, 32, 32])
    graph = helper.make_graph([helper.make_node("Relu", ["images"], ["y"])], "relu", [x], [y])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def float_conv_model(path: Path, seed: int = 0) -> Path:
    """Two stacked convolutions with bias, float32, input (1, 3, 16, 16)."""
    rng = np.random.default_rng(seed)
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 16, 16])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 6, 8, 8])
    inits = [
        numpy_helper.from_array(rng.normal(0, 0.3, (8, 3, 3, 3)).astype(np.float32), "w1"),
        numpy_helper.from_array(rng.normal(0, 0.1, 8).astype(np.float32), "b1"),
        numpy_helper.from_array(rng.normal(0, 0.3, (6, 8, 3, 3)).astype(np.float32), "w2"),
        numpy_helper.from_array(rng.normal(0, 0.1, 6).astype(np.float32), "b2"),
    ]
    nodes = [
        helper.make_node("Conv", ["x", "w1", "b1"], ["h"], pads=[1, 1, 1, 1], strides=[2, 2]),
        helper.make_node("Relu", ["h"], ["hr"]),
        helper.make_node("Conv", ["hr", "w2", "b2"], ["y"], pads=[1, 1, 1, 1]),
    ]
    graph = helper.make_graph(nodes, "convs", [x], [y], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path
