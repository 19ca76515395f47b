"""The compiled fast path of the exported policy graph (deploy/compiled.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper

from deploy.compiled import CompiledPolicy, UnsupportedGraph

DATA = Path(__file__).resolve().parents[1] / "data"


def session(path):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("name", ["policy_cylinder.onnx", "policy_hallway.onnx"])
def test_compiled_equals_onnxruntime_on_trained_policies(name):
    path = DATA / name
    policy = CompiledPolicy.from_onnx(onnx.load(path))
    worst = policy.verify(session(path), np.random.default_rng(1), samples=512)
    assert worst <= 1e-3
    o = np.zeros((1, 40), np.float32)
    o[0, :30] = 100.0  # far outside the training data: clamping is in the graph
    expected = session(path).run(None, {"observation": o})[0][0]
    assert np.allclose(policy(o[0]), expected, atol=1e-3)


def test_non_finite_observations_give_nan_like_the_graph():
    policy = CompiledPolicy.from_onnx(onnx.load(DATA / "policy_cylinder.onnx"))
    o = np.zeros(40, np.float32)
    o[33] = 1.0
    assert np.all(np.isfinite(policy(o)))
    for bad in (np.nan, np.inf):
        o[3] = bad
        assert np.all(np.isnan(policy(o)))


def test_other_graphs_are_refused():
    x = helper.make_tensor_value_info("observation", TensorProto.FLOAT, [None, 40])
    y = helper.make_tensor_value_info("rotor_speed_rad_s", TensorProto.FLOAT, [None, 40])
    graph = helper.make_graph([helper.make_node("Tanh", ["observation"], ["rotor_speed_rad_s"])],
                              "g", [x], [y])
    with pytest.raises(UnsupportedGraph, match="not the exported MLP"):
        CompiledPolicy.from_onnx(helper.make_model(graph))


def subnormal_count(a: np.ndarray) -> int:
    a = np.asarray(a, dtype=np.float32)
    return int(np.sum((a != 0) & (np.abs(a) < np.finfo(np.float32).tiny)))


def test_subnormal_parameters_fly_as_zero():
    """The cylinder policy (exported before the export flushed them) holds subnormal weights;
    the kernel's parameters hold none, and its outputs still match onnxruntime's."""
    model = onnx.load(DATA / "policy_cylinder.onnx")
    in_file = sum(subnormal_count(onnx.numpy_helper.to_array(t)) for t in model.graph.initializer)
    assert in_file > 0
    policy = CompiledPolicy.from_onnx(model)
    assert subnormal_count(policy._flat) == 0
    assert sum(subnormal_count(w) for w in policy.weights) == 0
    assert policy.verify(session(DATA / "policy_cylinder.onnx"), np.random.default_rng(2)) <= 1e-3
