"""The onboard policy: ``policy.onnx`` checked against its contract, then run on one observation.

``OnnxPolicy.load(path)`` refuses a file that breaks the policy-file contract (docs/design.md §5,
``flightstack.core.policyfile``: PolicyFileError naming the file and the fault) and opens one
onnxruntime CPU session with one intra-op and one inter-op thread, sequential execution, all
graph optimizations. Calling the policy on one observation o (``layout.size``: 40, or 41 with
the downward range) returns the commanded rotor speeds (4,) rad/s, by one of two backends:

- ``numba``: when the graph is the exported MLP, ``deploy.compiled`` runs its arithmetic in one
  compiled kernel, after checking it against this session on a few hundred observations
  (``CompiledPolicy.verify``; any difference above 1e-3 rad/s and the session is used).
- ``onnxruntime``: otherwise (or when asked). The observation is copied into a preallocated
  float32 (1, layout.size) buffer that an IOBinding binds as the input OrtValue, the output
  is bound to a preallocated (1, 4) OrtValue, and ``run_with_iobinding`` runs the graph
  without building a feed, validating names or allocating outputs: of onnxruntime's public
  ways to run one observation, the fastest measured (``mpcgps bench deploy`` compares them).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import onnx
import onnxruntime

from deploy.compiled import CompiledPolicy, UnsupportedGraph
from flightstack.core.layout import CONTROL, ObservationLayout
from flightstack.core.policyfile import INPUT_NAME, OUTPUT_NAME, check_policy

log = logging.getLogger(__name__)

VERIFY_SEED = 0
"""Seed of the observations the compiled kernel is checked on against onnxruntime."""


def session_options() -> onnxruntime.SessionOptions:
    """One thread each for intra- and inter-op work, sequential, every graph optimization.

    One observation per step is far too little work to share: a thread pool only adds
    wake-up latency and competes with the link for the core.
    """
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
    return options


class OnnxPolicy:
    """A contract-checked policy.onnx, ready to be called on one observation at a time.

    Create it with ``OnnxPolicy.load``.
    """

    def __init__(self, path: Path, training: dict, layout: ObservationLayout,
                 session: onnxruntime.InferenceSession, compiled: CompiledPolicy | None):
        self.path = path
        """The policy file."""
        self.training = training
        """The file's training record (task, model error, variant, iterations, seed, commit)."""
        self.layout = layout
        """The observation the policy reads (from the file's metadata)."""
        self.session = session
        """The onnxruntime session."""
        self.backend = "onnxruntime" if compiled is None else "numba"
        """What computes the network: 'numba' (deploy.compiled) or 'onnxruntime'."""
        self._input = np.zeros((1, layout.size), dtype=np.float32)
        self._output = np.zeros((1, CONTROL.size), dtype=np.float32)
        self._binding = session.io_binding()
        self._binding.bind_ortvalue_input(
            INPUT_NAME, onnxruntime.OrtValue.ortvalue_from_numpy(self._input))
        self._binding.bind_ortvalue_output(
            OUTPUT_NAME, onnxruntime.OrtValue.ortvalue_from_numpy(self._output))
        self._run = session.run_with_iobinding
        self._call = self._onnxruntime if compiled is None else compiled

    @classmethod
    def load(cls, path: str | os.PathLike, *, compiled: bool = True) -> OnnxPolicy:
        """Check the file against the contract (PolicyFileError), open its session, use the
        compiled kernel if ``compiled`` and it supports and matches the graph, and run the
        policy once, so the first control step does not pay for lazy set-up."""
        training, layout = check_policy(path)
        session = onnxruntime.InferenceSession(str(path), session_options(),
                                               providers=["CPUExecutionProvider"])
        kernel = _verified_kernel(path, session) if compiled else None
        policy = cls(Path(path), training, layout, session, kernel)
        policy(np.zeros(layout.size))
        log.info("policy %s: %s", path, policy.backend)
        return policy

    def __call__(self, o: np.ndarray) -> np.ndarray:
        """Rotor speeds (4,) float32, rad/s, motors 1..4, for one observation o (layout.size,).

        The values may be non-finite if the network is; the caller checks.
        """
        return self._call(o)

    def _onnxruntime(self, o: np.ndarray) -> np.ndarray:
        """The session through the IOBinding (module docstring)."""
        self._input[0] = o
        self._run(self._binding)
        return self._output[0].copy()


def _verified_kernel(path: str | os.PathLike, session) -> CompiledPolicy | None:
    """The compiled kernel of the graph, checked against the session; None (logged) if the
    graph is not the exported MLP or the two disagree."""
    try:
        kernel = CompiledPolicy.from_onnx(onnx.load(str(path)))
        worst = kernel.verify(session, np.random.default_rng(VERIFY_SEED))
    except UnsupportedGraph as exc:
        log.info("policy %s: onnxruntime (no compiled kernel: %s)", path, exc)
        return None
    log.debug("policy %s: compiled kernel within %.2g rad/s of onnxruntime", path, worst)
    return kernel
