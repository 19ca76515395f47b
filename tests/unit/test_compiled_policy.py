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


def test_a_gemm_without_bias_is_left_to_onnxruntime(tmp_path):
    """The export's node types with other operands (no Gemm bias): no compiled kernel, and
    the deploy policy runs the file with onnxruntime instead of failing."""
    from deploy.policy import OnnxPolicy
    from flightstack.core.policyfile import policy_metadata

    rng = np.random.default_rng(0)
    f = TensorProto.FLOAT
    init = [helper.make_tensor(name, f, a.shape, a.ravel()) for name, a in (
        ("mean", np.zeros(40, np.float32)), ("scale", np.ones(40, np.float32)),
        ("w", rng.normal(0, 0.1, (4, 40)).astype(np.float32)),
        ("a_scale", np.full(4, 10.0, np.float32)), ("a_mean", np.full(4, 800.0, np.float32)),
        ("lo", np.array(100.0, np.float32)), ("hi", np.array(1100.0, np.float32)))]
    nodes = [helper.make_node("Sub", ["observation", "mean"], ["z0"]),
             helper.make_node("Mul", ["z0", "scale"], ["z1"]),
             helper.make_node("Gemm", ["z1", "w"], ["h"], transB=1),
             helper.make_node("Mul", ["h", "a_scale"], ["h1"]),
             helper.make_node("Add", ["h1", "a_mean"], ["h2"]),
             helper.make_node("Clip", ["h2", "lo", "hi"], ["rotor_speed_rad_s"])]
    graph = helper.make_graph(nodes, "no_bias", [
        helper.make_tensor_value_info("observation", f, [None, 40])], [
        helper.make_tensor_value_info("rotor_speed_rad_s", f, [None, 4])], init)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    for key, value in policy_metadata({"task": "cylinder", "model_error": "none",
                                       "variant": "test", "iterations": 1, "seed": 0,
                                       "commit": "0" * 40}).items():
        model.metadata_props.add(key=key, value=value)
    path = tmp_path / "no_bias.onnx"
    onnx.save(model, path)
    with pytest.raises(UnsupportedGraph, match="operands"):
        CompiledPolicy.from_onnx(model)
    policy = OnnxPolicy.load(path)
    assert policy.backend == "onnxruntime"
    o = rng.uniform(0, 5, 40).astype(np.float32)
    w = onnx.numpy_helper.to_array(init[2])
    assert np.allclose(policy(o), np.clip(800.0 + 10.0 * (w @ o), 100.0, 1100.0), atol=1e-2)
