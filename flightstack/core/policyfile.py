"""The policy file contract: what ``policy.onnx`` must contain to fly (docs/design.md §5).

One input ``observation`` float32 [N, 40] (docs/design.md §4, in the order of OBSERVATION.names;
[N, 41] for the ``paper+range`` layout, layout.OBSERVATION_WITH_RANGE), one
output ``rotor_speed_rad_s`` float32 [N, 4] (motors 1..4), the batch N dynamic, default-domain
opset >= 17, and four metadata_props: the observation and action names, the control period
and a JSON record of the training run. The deploy process refuses any file that does not
match, so a network trained for another observation layout or control rate never flies.

This module needs only the ``onnx`` package: the onboard process imports it, and imports
neither torch nor the ``training`` package (docs/design.md §7).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import onnx
from google.protobuf.message import DecodeError

from flightstack.core.layout import (
    CONTROL,
    CONTROL_PERIOD_S,
    OBSERVATION,
    OBSERVATION_WITH_RANGE,
    OBSERVATIONS,
    ObservationLayout,
)

INPUT_NAME = "observation"
"""The graph's only input: observations (N, 40) float32."""
OUTPUT_NAME = "rotor_speed_rad_s"
"""The graph's only output: commanded rotor speeds (N, 4) float32, rad/s, motor order."""
MIN_OPSET = 17
"""Lowest default-domain opset accepted (docs/design.md §5)."""
KEY_OBSERVATION = "mpcgps.observation"
"""Metadata key: the observation layout's names, comma-separated (they say which layout)."""
KEY_ACTION = "mpcgps.action"
"""Metadata key: CONTROL.names, comma-separated."""
KEY_CONTROL_PERIOD = "mpcgps.control_period_s"
"""Metadata key: repr of CONTROL_PERIOD_S, s."""
KEY_TRAINING = "mpcgps.training"
"""Metadata key: JSON object with the TRAINING_FIELDS."""
TRAINING_FIELDS: dict[str, type] = {
    "task": str, "model_error": str, "variant": str, "iterations": int, "seed": int,
    "commit": str,
}
"""The training record's keys and their JSON types, all required, no others allowed."""


def without_subnormals(a: np.ndarray) -> np.ndarray:
    """float32 ``a`` with its subnormal entries (0 < |a| < 1.18e-38) set to zero (a copy).

    Training leaves some weights that small (weight decay drives unused ones toward zero), and
    on x86 every multiplication by one takes a microcode assist, enough to slow the onboard
    kernel markedly (docs/decisions.md §26). What they add to a rotor speed is below 1e-36 rad/s.
    """
    a = np.array(a, dtype=np.float32)
    a[np.abs(a) < np.finfo(np.float32).tiny] = 0.0
    return a


class PolicyFileError(ValueError):
    """A policy file or model breaks the contract; the message names the file and the fault."""


def policy_metadata(training: dict,
                    layout: ObservationLayout = OBSERVATION) -> dict[str, str]:
    """The four metadata_props of a policy trained as described by ``training`` on
    observations of ``layout``.

    ``training`` must hold exactly TRAINING_FIELDS with their types (PolicyFileError
    otherwise), so a file written from it passes check_policy_model.
    """
    check_training_record(training, "training metadata")
    return {
        KEY_OBSERVATION: ",".join(layout.names),
        KEY_ACTION: ",".join(CONTROL.names),
        KEY_CONTROL_PERIOD: repr(CONTROL_PERIOD_S),
        KEY_TRAINING: json.dumps(training, sort_keys=True),
    }


def check_training_record(training: object, source: str) -> dict:
    """``training`` itself if it is a dict of exactly TRAINING_FIELDS with their types.

    bool is refused where an int is expected (JSON true is not an iteration count).
    """
    if not isinstance(training, dict):
        raise PolicyFileError(f"{source}: '{KEY_TRAINING}' must be a JSON object, got "
                              f"{type(training).__name__}")
    missing = [k for k in TRAINING_FIELDS if k not in training]
    unknown = sorted(k for k in training if k not in TRAINING_FIELDS)
    if missing or unknown:
        raise PolicyFileError(f"{source}: '{KEY_TRAINING}' is missing keys {missing} and has "
                              f"unknown keys {unknown}; expected {list(TRAINING_FIELDS)}")
    for key, kind in TRAINING_FIELDS.items():
        value = training[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise PolicyFileError(f"{source}: '{KEY_TRAINING}' field '{key}' must be "
                                  f"{kind.__name__}, got {value!r}")
    return training


def check_policy_model(model: str | os.PathLike | onnx.ModelProto) -> dict:
    """Check a policy file (or an in-memory model) against the contract; its training record.

    Raises PolicyFileError naming the file and the first fault: missing file, a directory
    (the policy.onnx in it named), not ONNX or corrupt, opset < 17, wrong input/output names,
    types or shapes, a metadata key missing or different from this build's layouts (an
    observation asking for a sensor the onboard link does not carry is named), a malformed
    training record.
    """
    return check_policy(model)[0]


def check_policy(model: str | os.PathLike | onnx.ModelProto) -> tuple[dict, ObservationLayout]:
    """check_policy_model's record and the observation layout the policy reads."""
    proto, source = _load(model)
    _check_opset(proto, source)
    props = _metadata(proto, source)
    layout = _observation_layout(props[KEY_OBSERVATION], source)
    graph = proto.graph
    _check_tensor(_only(graph.input, "input", INPUT_NAME, source, graph), layout.size, source)
    _check_tensor(_only(graph.output, "output", OUTPUT_NAME, source, graph), CONTROL.size,
                  source)
    return _check_metadata(props, source), layout


def _observation_layout(value: str, source: str) -> ObservationLayout:
    """The layout whose names the metadata lists; PolicyFileError naming an input no onboard
    message carries, or the first difference from the nearest layout."""
    names = tuple(value.split(","))
    for layout in OBSERVATIONS.values():
        if names == layout.names:
            return layout
    known = {n for layout in OBSERVATIONS.values() for n in layout.names}
    unknown = [n for n in names if n not in known]
    if unknown:
        carried = ", ".join(OBSERVATION_WITH_RANGE.sources)
        raise PolicyFileError(f"{source}: the policy's observation asks for {unknown[0]!r}, "
                              f"which the onboard link does not carry (it carries {carried})")
    nearest = min(OBSERVATIONS.values(), key=lambda layout: abs(len(layout.names) - len(names)))
    raise PolicyFileError(_difference(names, nearest.names, KEY_OBSERVATION, source))


def _load(model: str | os.PathLike | onnx.ModelProto) -> tuple[onnx.ModelProto, str]:
    """(model, name for messages), loaded from a path if needed and passed by onnx.checker. A
    directory given for the file (a run folder, most likely: docs/design.md §5) is said to be
    one, with the policy.onnx it holds named as the file meant."""
    if isinstance(model, onnx.ModelProto):
        proto, source = model, "<in-memory policy model>"
    else:
        source = str(model)
        if Path(model).is_dir():
            inside = Path(model) / "policy.onnx"
            raise PolicyFileError(f"{source}: is a directory, not a policy file" + (
                f"; did you mean {inside}?" if inside.is_file()
                else " (it holds no policy.onnx)"))
        if not Path(model).is_file():
            raise PolicyFileError(f"{source}: no such policy file")
        try:
            proto = onnx.load(source)
        except (DecodeError, OSError, ValueError) as exc:
            raise PolicyFileError(f"{source}: not an ONNX file or corrupt ({exc})") from exc
    try:
        onnx.checker.check_model(proto, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PolicyFileError(f"{source}: not a valid ONNX model or corrupt ({first})") from exc
    return proto, source


def _check_opset(proto: onnx.ModelProto, source: str) -> None:
    """The default ("" or "ai.onnx") domain's opset is at least MIN_OPSET."""
    versions = [o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")]
    if not versions or max(versions) < MIN_OPSET:
        found = max(versions) if versions else "none"
        raise PolicyFileError(f"{source}: opset {found}, need >= {MIN_OPSET}")


def _only(values, kind: str, name: str, source: str, graph: onnx.GraphProto):
    """The graph's single (non-initializer) input or output, which must be called ``name``."""
    initializers = {i.name for i in graph.initializer}
    found = [v for v in values if v.name not in initializers]
    names = [v.name for v in found]
    if names != [name]:
        raise PolicyFileError(f"{source}: graph {kind}s are {names}, expected ['{name}']")
    return found[0]


def _check_tensor(value: onnx.ValueInfoProto, width: int, source: str) -> None:
    """float32 [N, width] with N dynamic (a named or unnamed dimension, not a number)."""
    tensor = value.type.tensor_type
    if not value.type.HasField("tensor_type") or tensor.elem_type != onnx.TensorProto.FLOAT:
        kind = onnx.TensorProto.DataType.Name(tensor.elem_type) if tensor.elem_type else "none"
        raise PolicyFileError(f"{source}: '{value.name}' has element type {kind}, expected "
                              "FLOAT (float32)")
    dims = [d.dim_param or (d.dim_value if d.HasField("dim_value") else "?")
            for d in tensor.shape.dim]
    batch_dynamic = len(dims) == 2 and not tensor.shape.dim[0].HasField("dim_value")
    if not batch_dynamic or tensor.shape.dim[1].dim_value != width:
        raise PolicyFileError(f"{source}: '{value.name}' has shape {dims}, expected "
                              f"[N, {width}] with a dynamic batch N")


def _metadata(proto: onnx.ModelProto, source: str) -> dict[str, str]:
    """The metadata_props by key: each once, the four keys all present."""
    props: dict[str, str] = {}
    for p in proto.metadata_props:
        if p.key in props:
            raise PolicyFileError(f"{source}: metadata key '{p.key}' appears twice")
        props[p.key] = p.value
    missing = [k for k in (KEY_OBSERVATION, KEY_ACTION, KEY_CONTROL_PERIOD, KEY_TRAINING)
               if k not in props]
    if missing:
        raise PolicyFileError(f"{source}: metadata keys {missing} missing")
    return props


def _check_metadata(props: dict[str, str], source: str) -> dict:
    """The action names and control period equal to this build's; the training record."""
    _check_names(props[KEY_ACTION], CONTROL.names, KEY_ACTION, source)
    _check_period(props[KEY_CONTROL_PERIOD], source)
    try:
        training = json.loads(props[KEY_TRAINING])
    except json.JSONDecodeError as exc:
        raise PolicyFileError(f"{source}: '{KEY_TRAINING}' is not valid JSON ({exc})") from exc
    return check_training_record(training, source)


def _check_names(value: str, expected: tuple[str, ...], key: str, source: str) -> None:
    """A comma-separated name list equal to ``expected``; the message shows the first change."""
    names = tuple(value.split(","))
    if names != expected:
        raise PolicyFileError(_difference(names, expected, key, source))


def _difference(names: tuple[str, ...], expected: tuple[str, ...], key: str, source: str) -> str:
    """The message for a name list that differs from ``expected``: its first change."""
    first = next((i for i, (a, b) in enumerate(zip(names, expected, strict=False)) if a != b),
                 min(len(names), len(expected)))
    got = names[first] if first < len(names) else "<end>"
    want = expected[first] if first < len(expected) else "<end>"
    return (f"{source}: '{key}' lists {len(names)} names, expected {len(expected)}; first "
            f"difference at {first}: {got!r} != {want!r}")


def _check_period(value: str, source: str) -> None:
    """The control period the policy was trained at equals CONTROL_PERIOD_S (as a number)."""
    try:
        period_s = float(value)
    except ValueError:
        period_s = math.nan
    if not math.isclose(period_s, CONTROL_PERIOD_S, rel_tol=1e-9):
        raise PolicyFileError(f"{source}: '{KEY_CONTROL_PERIOD}' is {value!r}, this build "
                              f"controls every {CONTROL_PERIOD_S!r} s")
