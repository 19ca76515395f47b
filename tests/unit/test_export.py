"""policy.onnx: onnxruntime computes what torch does, the file passes the contract, and every
broken file is refused with a message naming the fault; the contract imports without torch."""

import json
import subprocess
import sys

import numpy as np
import onnx
import onnxruntime
import pytest

from flightstack.core.layout import CONTROL_PERIOD_S, OBSERVATION, OBSERVATION_WITH_RANGE
from flightstack.core.policyfile import (
    KEY_CONTROL_PERIOD,
    KEY_OBSERVATION,
    KEY_TRAINING,
    PolicyFileError,
    check_policy,
    check_policy_model,
    without_subnormals,
)
from training import policy as pl
from training.export import export_policy

TRAINING = {"task": "cylinder", "model_error": "mass", "variant": "mpc-surrogate",
            "iterations": 5, "seed": 3, "commit": "0123abc"}


@pytest.fixture(scope="module")
def network():
    """A small trained network with a nonlinear fit (so every layer matters)."""
    rng = np.random.default_rng(0)
    o = rng.normal(0, 1, (500, OBSERVATION.size)) * rng.uniform(0.1, 3, OBSERVATION.size)
    u = 790 + 50 * np.tanh(o[:, :4] + o[:, 30:34])
    net = pl.PolicyNetwork((40, 40), seed=1)
    net.fit_normalization(o, u)
    pl.train_policy(net, o, u, np.tile(1e-3 * np.eye(4), (500, 1, 1)), np.ones(500),
                    batches=300, seed=2)
    return net


@pytest.fixture(scope="module")
def exported(network, tmp_path_factory):
    return export_policy(network, tmp_path_factory.mktemp("export") / "policy.onnx", TRAINING)


@pytest.mark.parametrize("batch", [1, 7])
def test_onnxruntime_matches_torch(network, exported, batch):
    rng = np.random.default_rng(batch)
    o = (network.observation_mean.numpy()
         + rng.normal(0, 2, (batch, OBSERVATION.size)) / network.observation_scale.numpy())
    o = o.astype(np.float32)
    session = onnxruntime.InferenceSession(str(exported), providers=["CPUExecutionProvider"])
    out = session.run(["rotor_speed_rad_s"], {"observation": o})[0]
    assert out.dtype == np.float32 and out.shape == (batch, 4)
    # Equal to a few float32 steps at the output's size: the two libraries order their sums
    # differently, and one step of float32 at 700 rad/s is 6.1e-5 rad/s.
    reference = pl.predict(network, o).astype(np.float32)
    assert np.all(np.abs(out - reference) <= 4 * np.spacing(np.abs(reference)))
    assert np.ptp(out) > 1.0  # the observations do change the output


def test_clamp_and_normalization_are_in_the_graph(network, exported):
    session = onnxruntime.InferenceSession(str(exported), providers=["CPUExecutionProvider"])
    far = np.tile(network.observation_mean.numpy(), (2, 1)).astype(np.float32)
    far[0, :30], far[1, :30] = 1e4, -1e4
    out = session.run(None, {"observation": far})[0]
    assert out.min() == 100.0 and out.max() == 1100.0
    assert np.array_equal(out, pl.predict(network, far))


def test_exported_file_passes_the_contract(exported):
    assert check_policy_model(exported) == TRAINING
    model = onnx.load(exported)
    props = {p.key: p.value for p in model.metadata_props}
    assert props[KEY_OBSERVATION].split(",") == list(OBSERVATION.names)
    assert float(props[KEY_CONTROL_PERIOD]) == CONTROL_PERIOD_S
    assert json.loads(props[KEY_TRAINING]) == TRAINING
    assert [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")] == [17]
    assert model.graph.input[0].type.tensor_type.shape.dim[0].dim_param


def edited(path, edit):
    """The model at path after edit(model) (in place)."""
    model = onnx.load(path)
    edit(model)
    return model


def set_prop(key, value):
    def edit(model):
        for p in model.metadata_props:
            if p.key == key:
                p.value = value
    return edit


def drop_prop(key):
    def edit(model):
        keep = [p for p in model.metadata_props if p.key != key]
        del model.metadata_props[:]
        model.metadata_props.extend(keep)
    return edit


def rename_input(model):
    for node in model.graph.node:
        node.input[:] = ["obs" if i == "observation" else i for i in node.input]
    model.graph.input[0].name = "obs"


def fixed_batch(model):
    for value in (model.graph.input[0], model.graph.output[0]):
        value.type.tensor_type.shape.dim[0].dim_value = 1


def old_opset(model):
    model.opset_import[0].version = 16


RENAMED = ",".join(("range_0_m", "range_2_m", "range_1_m") + OBSERVATION.names[3:])
TRAINING_NO_SEED = json.dumps({k: v for k, v in TRAINING.items() if k != "seed"})


@pytest.mark.parametrize("edit, message", [
    (drop_prop(KEY_TRAINING), r"metadata keys \['mpcgps.training'\] missing"),
    (drop_prop(KEY_OBSERVATION), r"metadata keys \['mpcgps.observation'\] missing"),
    (set_prop(KEY_OBSERVATION, RENAMED),
     r"'mpcgps.observation' .* first difference at 1: 'range_2_m' != 'range_1_m'"),
    (set_prop(KEY_OBSERVATION, ",".join(OBSERVATION.names[:39])),
     r"'mpcgps.observation' lists 39 names, expected 40"),
    (set_prop(KEY_CONTROL_PERIOD, "0.1"), r"'mpcgps.control_period_s' is '0.1'"),
    (set_prop(KEY_TRAINING, "{not json"), r"'mpcgps.training' is not valid JSON"),
    (set_prop(KEY_TRAINING, TRAINING_NO_SEED), r"'mpcgps.training' is missing keys \['seed'\]"),
    (rename_input, r"graph inputs are \['obs'\], expected \['observation'\]"),
    (fixed_batch, r"'observation' has shape \[1, 40\], expected \[N, 40\] with a dynamic"),
    (old_opset, r"opset 16, need >= 17"),
])
def test_broken_models_are_refused(exported, tmp_path, edit, message):
    model = edited(exported, edit)
    with pytest.raises(PolicyFileError, match=message):
        check_policy_model(model)
    onnx.save(model, tmp_path / "broken.onnx")
    with pytest.raises(PolicyFileError, match=f"broken.onnx: {message}"):
        check_policy_model(tmp_path / "broken.onnx")


def test_truncated_and_missing_files_are_refused(exported, tmp_path):
    data = exported.read_bytes()
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(data[:len(data) // 2])
    with pytest.raises(PolicyFileError, match="truncated.onnx: not an ONNX file or corrupt"):
        check_policy_model(truncated)
    with pytest.raises(PolicyFileError, match="nowhere.onnx: no such policy file"):
        check_policy_model(tmp_path / "nowhere.onnx")


def test_a_failed_export_leaves_the_old_file(network, exported, tmp_path):
    target = tmp_path / "policy.onnx"
    target.write_bytes(exported.read_bytes())
    with pytest.raises(PolicyFileError, match="missing keys \\['commit'\\]"):
        export_policy(network, target, {k: v for k, v in TRAINING.items() if k != "commit"})
    assert target.read_bytes() == exported.read_bytes()
    with pytest.raises(RuntimeError, match="no fitted normalization"):
        export_policy(pl.PolicyNetwork(), target, TRAINING)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.onnx"]


def test_the_contract_imports_without_torch():
    code = ("import flightstack.core.policyfile, sys; "
            "assert 'torch' not in sys.modules and 'training' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_without_subnormals_zeroes_those_alone():
    tiny = np.finfo(np.float32).tiny
    a = np.array([0.0, -0.0, tiny, -tiny, tiny / 4, -tiny / 1000, 1e-30, -0.5, 1100.0],
                 dtype=np.float32)
    out = without_subnormals(a)
    assert out.dtype == np.float32 and out is not a
    assert out.tolist() == [0.0, 0.0, tiny, -tiny, 0.0, 0.0, a[6], -0.5, 1100.0]
    assert a[4] != 0  # the input is left as it was


def test_the_export_writes_no_subnormal_parameter(network, tmp_path):
    """A weight driven into the subnormal range (as weight decay does) is exported as zero,
    and the file still agrees with torch."""
    import torch

    first = next(m for m in network.body if isinstance(m, torch.nn.Linear))
    with torch.no_grad():
        saved = first.weight[0, :3].clone()
        first.weight[0, :3] = torch.tensor([1e-39, -3e-42, 2e-38])
    try:
        path = export_policy(network, tmp_path / "policy.onnx", TRAINING)
    finally:
        with torch.no_grad():
            first.weight[0, :3] = saved
    tiny = np.finfo(np.float32).tiny
    for tensor in onnx.load(path).graph.initializer:
        a = onnx.numpy_helper.to_array(tensor)
        assert not np.any((a != 0) & (np.abs(a) < tiny)), tensor.name
    weights = {t.name: onnx.numpy_helper.to_array(t) for t in onnx.load(path).graph.initializer}
    row = next(w for name, w in weights.items() if name.endswith("weight"))[0, :3]
    assert row.tolist() == [0.0, 0.0, np.float32(2e-38)]


def test_a_network_of_the_range_layout_exports_a_file_that_says_so(tmp_path):
    rng = np.random.default_rng(5)
    o = rng.normal(0, 1, (300, OBSERVATION_WITH_RANGE.size))
    u = 790 + 30 * np.tanh(o[:, 40:41] + o[:, :4])
    net = pl.PolicyNetwork((16,), seed=1, layout=OBSERVATION_WITH_RANGE)
    net.fit_normalization(o, u)
    path = export_policy(net, tmp_path / "range.onnx", TRAINING)
    training, layout = check_policy(path)
    assert layout is OBSERVATION_WITH_RANGE and training == TRAINING
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert session.get_inputs()[0].shape[1] == 41
    probe = o[:5].astype(np.float32)
    moved = probe.copy()
    moved[:, 40] += 1.0
    assert not np.allclose(session.run(None, {"observation": probe})[0],
                           session.run(None, {"observation": moved})[0])  # reads the range
    assert check_policy(export_policy(network_of_paper_layout(), tmp_path / "p.onnx",
                                      TRAINING))[1] is OBSERVATION


def network_of_paper_layout():
    rng = np.random.default_rng(6)
    o = rng.normal(0, 1, (100, OBSERVATION.size))
    net = pl.PolicyNetwork((8,), seed=2)
    net.fit_normalization(o, 790 + o[:, :4])
    return net
