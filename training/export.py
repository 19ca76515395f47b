"""Export the trained network as ``policy.onnx`` (docs/design.md §5; core/policyfile.py).

The graph is the network's ``forward``: standardization, the ReLU layers, the output scaling
and the rotor-speed clamp, so the deploy process needs nothing but onnxruntime. The file is
built and checked in memory (contract and agreement with torch), written atomically, and
checked again as read back from disk.

torch 2.13 exports with torch.export (``dynamo=True``) only through ``onnxscript``, which this
project does not install; the TorchScript exporter (``dynamo=False``) needs nothing more. It is
deprecated, so if a later torch drops it, build the nine-node graph with ``onnx.helper``.
"""

from __future__ import annotations

import io
import logging
import warnings
from pathlib import Path

import numpy as np
import onnx
import onnxruntime
import torch
from onnx import numpy_helper

from flightstack.core.files import atomic_write
from flightstack.core.policyfile import (
    INPUT_NAME,
    MIN_OPSET,
    OUTPUT_NAME,
    check_policy_model,
    policy_metadata,
    without_subnormals,
)
from training.policy import PolicyNetwork, predict

log = logging.getLogger(__name__)

PARITY_TOLERANCE_RAD_S = 1e-3
"""Largest |onnxruntime − torch| accepted at export, rad/s: a few float32 ulps at 1100 rad/s
(6e-5 each), far below anything a motor resolves, far above any exporter bug."""
PARITY_SAMPLES = 64
"""Observations compared at export: the training mean ± 3 std per component."""


def export_policy(network: PolicyNetwork, path: str | Path, training_meta: dict) -> Path:
    """Write ``network`` to ``path`` as a policy file; the path.

    ``training_meta`` holds task, model_error, variant, iterations, seed and commit
    (policyfile.TRAINING_FIELDS). PolicyFileError if the result breaks the contract,
    RuntimeError if the network is unfitted or onnxruntime disagrees with torch; a failed
    export leaves any existing file untouched.
    """
    if not bool(network.fitted):
        raise RuntimeError("export_policy: the network has no fitted normalization")
    model = onnx_model(network)
    return write_policy(model, policy_metadata(training_meta, network.layout), path,
                        lambda data: _check_parity(network, data))


def write_policy(model: onnx.ModelProto, metadata: dict[str, str], path: str | Path,
                 check_parity) -> Path:
    """Add metadata (policyfile.policy_metadata) to model, check it against the contract,
    call check_parity(serialized bytes) (RuntimeError there stops the export), write it
    atomically to path and check the file as read back; the path."""
    path = Path(path)
    for key, value in metadata.items():
        model.metadata_props.add(key=key, value=value)
    check_policy_model(model)
    data = model.SerializeToString()
    check_parity(data)
    atomic_write(path, lambda f: f.write(data))
    check_policy_model(path)
    log.info("exported the policy to %s (%d bytes)", path, len(data))
    return path


def onnx_model(network: PolicyNetwork) -> onnx.ModelProto:
    """The network's forward as an ONNX graph (module_onnx)."""
    return module_onnx(network, network.observation_mean.detach().reshape(1, -1).clone())


def module_onnx(module: torch.nn.Module, example: torch.Tensor) -> onnx.ModelProto:
    """A module mapping observations (N, width) to rotor speeds (N, 4) as an ONNX graph with
    the policy file's input and output names, opset MIN_OPSET, batch dimension dynamic,
    traced at example (1, width); its subnormal parameters zero (policyfile.without_subnormals:
    they slow every runtime on x86 and change nothing)."""
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        # The exporter's own deprecation notice: see the module docstring.
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        torch.onnx.export(module, (example,), buffer, dynamo=False, opset_version=MIN_OPSET,
                          input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}})
    model = onnx.load_from_string(buffer.getvalue())
    model.producer_name = "mpcgps"
    for tensor in model.graph.initializer:
        if tensor.data_type == onnx.TensorProto.FLOAT:
            tensor.CopyFrom(numpy_helper.from_array(without_subnormals(
                numpy_helper.to_array(tensor)), tensor.name))
    return model


def _check_parity(network: PolicyNetwork, data: bytes) -> None:
    """RuntimeError unless onnxruntime's outputs match torch's within PARITY_TOLERANCE_RAD_S."""
    generator = np.random.default_rng(0)
    mean = network.observation_mean.numpy()
    std = 1.0 / network.observation_scale.numpy()
    o = (mean + std * generator.uniform(-3.0, 3.0, (PARITY_SAMPLES, network.layout.size)))
    o = o.astype(np.float32)
    session = onnxruntime.InferenceSession(data, providers=["CPUExecutionProvider"])
    exported = session.run([OUTPUT_NAME], {INPUT_NAME: o})[0]
    error = float(np.max(np.abs(exported - predict(network, o))))
    if not error <= PARITY_TOLERANCE_RAD_S:
        raise RuntimeError(f"export_policy: onnxruntime differs from torch by {error:.3g} "
                           f"rad/s (tolerance {PARITY_TOLERANCE_RAD_S})")
