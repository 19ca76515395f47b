"""The exported policy graph compiled to one numba kernel: the onboard fast path.

onnxruntime's Python call costs several times the arithmetic of this 40 → 40 → 40 → 4
network, however it is called (plain run, IOBinding, OrtValue vectors; ``mpcgps bench
deploy`` compares them; docs/decisions.md §26). ``CompiledPolicy.from_onnx`` reads the
graph that ``training.export`` writes — (o − mean) · scale, then Gemm + Relu layers, a last
Gemm, · action_scale + action_mean, Clip — and runs exactly that arithmetic in float32 in a
compiled loop. It refuses any other graph (the caller then uses onnxruntime), and it is
checked against onnxruntime on random and recorded-range observations before it flies
(``verify``): the same file, the same numbers to float32 rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import onnx
from numba import njit
from onnx import numpy_helper

from flightstack.core.layout import CONTROL, OBSERVATION, OBSERVATIONS
from flightstack.core.policyfile import without_subnormals

TOLERANCE_RAD_S = 1e-3
"""Largest difference from onnxruntime accepted by ``verify`` (float32 at ~1000 rad/s is
6e-5 apart; summation order differs between the two)."""


class UnsupportedGraph(ValueError):
    """The ONNX graph is not the exported MLP this module compiles."""


@dataclass(frozen=True, eq=False)
class CompiledPolicy:
    """The network's parameters as float32 arrays and the compiled forward pass."""

    mean: np.ndarray
    scale: np.ndarray
    weights: tuple[np.ndarray, ...]
    """Per layer (out, in), as Gemm with transB = 1 stores them."""
    biases: tuple[np.ndarray, ...]
    action_scale: np.ndarray
    action_mean: np.ndarray
    low: float
    high: float

    @classmethod
    def from_onnx(cls, model: onnx.ModelProto) -> CompiledPolicy:
        """Read the exported graph's parameters; UnsupportedGraph for any other graph.

        Subnormal parameters become zero (policyfile.without_subnormals: files exported
        before the export flushed them fly at the same speed). A graph of the right node
        types whose operands are not the export's (a Gemm without a bias, a Clip without
        bounds) is unsupported too, never an error: onnxruntime then runs it."""
        try:
            return cls._read(model)
        except UnsupportedGraph:
            raise
        except (IndexError, KeyError, StopIteration, TypeError, ValueError) as exc:
            raise UnsupportedGraph(f"operands unlike the export's: {exc!r}") from exc

    @classmethod
    def _read(cls, model: onnx.ModelProto) -> CompiledPolicy:
        """from_onnx's work, which may fail on any graph that is not the export's."""
        init = {t.name: without_subnormals(numpy_helper.to_array(t))
                for t in model.graph.initializer}
        nodes = list(model.graph.node)
        consts = {}
        for node in nodes:
            if node.op_type == "Constant":
                consts[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
        ops = [n for n in nodes if n.op_type != "Constant"]
        kinds = [n.op_type for n in ops]
        if len(kinds) < 6 or kinds[:2] != ["Sub", "Mul"] or kinds[-3:] != ["Mul", "Add", "Clip"]:
            raise UnsupportedGraph(f"not the exported MLP: {kinds}")
        body = kinds[2:-3]
        if body[-1] != "Gemm" or body[:-1] != ["Gemm", "Relu"] * ((len(body) - 1) // 2):
            raise UnsupportedGraph(f"not Gemm/Relu layers: {body}")
        weights, biases = [], []
        for node in ops[2:-3]:
            if node.op_type != "Gemm":
                continue
            attrs = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
            if attrs.get("transB") != 1 or attrs.get("alpha", 1.0) != 1.0 or \
                    attrs.get("beta", 1.0) != 1.0 or attrs.get("transA", 0) != 0:
                raise UnsupportedGraph(f"Gemm attributes {attrs}")
            weights.append(np.ascontiguousarray(init[node.input[1]]))
            biases.append(np.ascontiguousarray(init[node.input[2]]))

        def operand(node, index):
            name = node.input[index]
            return init[name] if name in init else consts.get(name)

        sub, mul, out_mul, out_add, clip = ops[0], ops[1], ops[-3], ops[-2], ops[-1]
        mean, scale = operand(sub, 1), operand(mul, 1)
        action_scale = next(v for v in (operand(out_mul, 0), operand(out_mul, 1)) if v is not None)
        action_mean = next(v for v in (operand(out_add, 0), operand(out_add, 1)) if v is not None)
        low, high = (float(np.asarray(operand(clip, i))) for i in (1, 2))
        sizes = [w.shape for w in weights]
        if (mean is None or scale is None or mean.ndim != 1
                or mean.shape[0] not in [layout.size for layout in OBSERVATIONS.values()]
                or sizes[0][1] != mean.shape[0] or sizes[-1][0] != CONTROL.size
                or any(a[0] != b[1] for a, b in zip(sizes, sizes[1:], strict=False))):
            raise UnsupportedGraph(f"unexpected shapes: layers {sizes}")
        return cls(mean.astype(np.float32), scale.astype(np.float32), tuple(weights),
                   tuple(biases), action_scale.astype(np.float32).reshape(CONTROL.size),
                   action_mean.astype(np.float32).reshape(CONTROL.size), low, high)

    def __post_init__(self) -> None:
        # One flat float32 parameter array and the layer sizes: two arguments instead of
        # eleven halve numba's per-call dispatch cost, which is most of the call here.
        parts = [self.mean, self.scale]
        for w, b in zip(self.weights, self.biases, strict=True):
            parts += [w.ravel(), b]
        parts += [self.action_scale, self.action_mean, np.array([self.low, self.high])]
        dims = [self.weights[0].shape[1]] + [w.shape[0] for w in self.weights]
        object.__setattr__(self, "_flat", np.concatenate(parts).astype(np.float32))
        object.__setattr__(self, "_dims", np.array(dims, dtype=np.int64))
        object.__setattr__(self, "_out", np.empty(CONTROL.size, dtype=np.float32))
        object.__setattr__(self, "_scratch", np.empty(2 * max(dims), dtype=np.float32))

    def __call__(self, o: np.ndarray) -> np.ndarray:
        """Rotor speeds (4,) float32 for one observation o (40,) or (41,) (a new array).

        A non-finite observation gives NaN speeds, as the ONNX graph would.
        """
        _forward(np.asarray(o, dtype=np.float32), self._flat, self._dims, self._scratch,
                 self._out)
        return self._out.copy()

    def verify(self, session, rng: np.random.Generator, samples: int = 256) -> float:
        """Largest |compiled − onnxruntime| over observations like the sensors give (ranges
        in [0, 5] m, speeds within ±3 m/s, unit quaternions, rates within ±2 rad/s, a
        downward range in [0, 5] m if the layout has one); UnsupportedGraph if above
        TOLERANCE_RAD_S."""
        o = np.empty((samples, self.mean.shape[0]), dtype=np.float32)
        o[:, OBSERVATION.size:] = rng.uniform(0.0, 5.0, (samples, o.shape[1] - OBSERVATION.size))
        o[:, OBSERVATION.ranges] = rng.uniform(0.0, 5.0, (samples, 30))
        o[:, OBSERVATION.v_ned] = rng.uniform(-3.0, 3.0, (samples, 3))
        q = rng.normal(size=(samples, 4)) * [1.0, 0.2, 0.2, 0.2] + [3.0, 0.0, 0.0, 0.0]
        o[:, OBSERVATION.q_wxyz] = q / np.linalg.norm(q, axis=1, keepdims=True)
        o[:, OBSERVATION.w_frd] = rng.uniform(-2.0, 2.0, (samples, 3))
        reference = session.run(None, {session.get_inputs()[0].name: o})[0]
        compiled = np.array([self(row) for row in o])
        worst = float(np.max(np.abs(compiled - reference)))
        if not worst <= TOLERANCE_RAD_S:
            raise UnsupportedGraph(f"compiled graph differs from onnxruntime by {worst:.3g} "
                                   f"rad/s")
        return worst


@njit(cache=True)
def _finite(x):
    """Every entry of the float32 array x is finite, read from the exponent bits: integer
    arithmetic, so it holds inside a fastmath kernel too (which may fold float tests away)."""
    bits = x.view(np.int32)
    for v in bits:
        if v & 0x7F800000 == 0x7F800000:
            return False
    return True


@njit(cache=True, fastmath=True, error_model="numpy")
def _forward(o, flat, dims, scratch, out):
    """The exported graph's arithmetic in float32 (module docstring), parameters packed as
    CompiledPolicy.__post_init__ lays them out. Relu keeps a NaN (as onnxruntime does).

    fastmath lets the dot products vectorize (it reorders their sums; ``verify`` bounds the
    effect) and assumes finite numbers, so the input is checked first by ``_finite``."""
    n_in = dims[0]
    if not _finite(o):
        for i in range(out.shape[0]):
            out[i] = np.nan
        return
    width = scratch.shape[0] // 2
    x = scratch[:width]
    y = scratch[width:]
    for j in range(n_in):
        x[j] = (o[j] - flat[j]) * flat[n_in + j]
    at = 2 * n_in
    layers = dims.shape[0] - 1
    for layer in range(layers):
        rows, cols = dims[layer + 1], dims[layer]
        bias = at + rows * cols
        for i in range(rows):
            s = flat[bias + i]
            for j in range(cols):
                s += flat[at + i * cols + j] * x[j]
            y[i] = s if layer == layers - 1 or not s <= 0 else np.float32(0.0)
        at = bias + rows
        x, y = y, x
    n_out = dims[layers]
    low, high = flat[at + 2 * n_out], flat[at + 2 * n_out + 1]
    for i in range(n_out):
        u = flat[at + n_out + i] + flat[at + i] * x[i]
        if u < low:  # like ONNX Clip: a NaN stays NaN (the watchdog sees it)
            u = low
        elif u > high:
            u = high
        out[i] = u
