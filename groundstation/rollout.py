"""One recorded flight: states, observations, controls and the controller that chose them.

docs/design.md §5 fixes the file: an ``.npz`` written atomically (a temporary file in the same
folder, then ``os.replace``), so a reader never sees half a rollout. Arrays are indexed by
control step t = 0..T-1: at step t the ground station saw the frame stamped ``t[t]`` with state
``x[t]`` and observation ``o[t]``, and answered it with ``u[t]`` drawn from
N(K[t] x[t] + k[t], Quu[t]^-1) (scaled by the episode's noise scale). A step that ended in a
crash is not recorded: the frame after the last recorded step is the first one that reported
the crash.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from flightstack.core.files import atomic_write
from flightstack.core.layout import CONTROL, STATE
from flightstack.core.layout import OBSERVATION_WITH_RANGE as RECORDED

FORMAT = "mpcgps-rollout/1"
"""Stored under the key ``format``; a file with another value is refused."""


@dataclass(frozen=True)
class RolloutMeta:
    """What a rollout was flown for: the labels stored with its arrays."""

    condition: int = 0
    """Index of the initial condition (start state) in the training set."""
    sample: int = 0
    """Index of this rollout among the samples of its condition and iteration."""
    iteration: int = 0
    """GPS iteration that flew it (0 before the first policy)."""
    model_error: str = "none"
    """The vehicle's model-error scenario: none, mass, rotor-bias or perturbed."""
    world: str = "cylinder"
    """World name or file the vehicle flew in."""
    cost: str = ""
    """Which cost the controller optimized (e.g. 'task', 'surrogate'); free text."""


@dataclass(frozen=True, eq=False)
class Rollout:
    """A flight of T control steps (arrays float64 unless noted)."""

    t: np.ndarray
    """(T,) frame stamps, simulated seconds since the vehicle's boot."""
    x: np.ndarray
    """(T, 13) state from ODOMETRY (motion capture): p_ned_m, v_ned_m_s, q_wxyz, w_frd_rad_s."""
    o: np.ndarray
    """(T, 41) observation from the same frame's onboard messages: the paper's 40-D policy
    observation (docs/design.md §4), then the downward range (layout.OBSERVATION_WITH_RANGE)."""
    u: np.ndarray
    """(T, 4) rotor speeds sent, rad/s, motors 1..4; always finite, within [100, 1100]."""
    K: np.ndarray
    """(T, 4, 13) feedback gain of the linear-Gaussian controller, mean u = K x + k."""
    k: np.ndarray
    """(T, 4) offset of the controller's mean, rad/s (absolute form, not a deviation)."""
    Quu: np.ndarray
    """(T, 4, 4) control Hessian; the controller's covariance is Quu^-1."""
    fallback: np.ndarray
    """(T,) bool: the controller failed at this step and the nominal hover speed was sent."""
    condition: int = 0
    """Index of the initial condition."""
    sample: int = 0
    """Index of this sample within its condition."""
    iteration: int = 0
    """GPS iteration that flew it."""
    crashed: bool = False
    """The vehicle reported ``CRASH:`` and the flight stopped there."""
    complete: bool = True
    """False when the flight ended early for any reason but a crash (the vehicle vanished
    or left OFFBOARD): the steps recorded are valid, the rest were never flown."""
    model_error: str = "none"
    """The model-error scenario of the vehicle."""
    world: str = "cylinder"
    """World name or file."""
    cost: str = ""
    """The cost the controller optimized."""
    crash_text: str = ""
    """The vehicle's ``CRASH: ...`` STATUSTEXT, '' when it did not crash."""

    def __post_init__(self):
        check_shapes(self)

    @property
    def steps(self) -> int:
        """T, the number of recorded control steps."""
        return int(self.t.shape[0])

    @classmethod
    def empty(cls, meta: RolloutMeta, **flags) -> Rollout:
        """A rollout with no steps (the vehicle was lost before the first one)."""
        return cls.from_steps([], [], [], [], [], [], [], [], meta, **flags)

    @classmethod
    def from_steps(cls, t, x, o, u, K, k, Quu, fallback, meta: RolloutMeta,
                   **flags) -> Rollout:
        """Stack per-step lists into arrays; ``flags`` sets crashed, complete, crash_text."""
        def stack(values, shape, dtype=np.float64):
            if len(values) == 0:
                return np.zeros((0, *shape), dtype=dtype)
            return np.asarray(np.stack(values), dtype=dtype)

        return cls(t=stack(t, ()), x=stack(x, (STATE.size,)), o=stack(o, (RECORDED.size,)),
                   u=stack(u, (CONTROL.size,)), K=stack(K, (CONTROL.size, STATE.size)),
                   k=stack(k, (CONTROL.size,)), Quu=stack(Quu, (CONTROL.size, CONTROL.size)),
                   fallback=stack(fallback, (), bool), condition=meta.condition,
                   sample=meta.sample, iteration=meta.iteration, model_error=meta.model_error,
                   world=meta.world, cost=meta.cost, **flags)

    # ---- files -------------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the ``.npz`` atomically: temporary file in the same folder, then os.replace."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self)}
        arrays = {name: np.asarray(value) for name, value in arrays.items()}
        arrays["format"] = np.asarray(FORMAT)
        return atomic_write(Path(path), lambda f: np.savez(f, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> Rollout:
        """Read and validate a rollout; ValueError names the file and the faulty field."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                stored = {name: data[name] for name in data.files}
        except FileNotFoundError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a readable rollout .npz ({exc})") from exc
        fmt = stored.pop("format", None)
        if fmt is None or fmt.shape != () or str(fmt) != FORMAT:
            raise ValueError(f"{path}: field 'format' must be {FORMAT!r}, got "
                             f"{None if fmt is None else str(fmt)!r}")
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in stored]
        if missing:
            raise ValueError(f"{path}: missing field '{missing[0]}'")
        unknown = sorted(set(stored) - set(names))
        if unknown:
            raise ValueError(f"{path}: unknown field '{unknown[0]}'")
        values = {}
        for f in fields(cls):
            value = stored[f.name]
            if f.name in _SCALARS:
                kind = _SCALARS[f.name]
                if value.shape != () or not _scalar_ok(value, kind):
                    raise ValueError(f"{path}: field '{f.name}' must be a scalar {kind.__name__},"
                                     f" got {value.dtype} with shape {value.shape}")
                values[f.name] = kind(value.item())
            else:
                values[f.name] = value
        try:
            return cls(**values)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc


_SCALARS = {"condition": int, "sample": int, "iteration": int, "crashed": bool,
            "complete": bool, "model_error": str, "world": str, "cost": str, "crash_text": str}
"""Scalar fields and their Python types."""


def _scalar_ok(value: np.ndarray, kind: type) -> bool:
    """A 0-d array of the right kind (bool, integer or string)."""
    if kind is bool:
        return value.dtype == np.bool_
    if kind is int:
        return np.issubdtype(value.dtype, np.integer)
    return value.dtype.kind == "U"


def check_shapes(rollout: Rollout) -> None:
    """ValueError naming the first array whose shape or dtype does not fit T."""
    t = np.asarray(rollout.t)
    if t.ndim != 1:
        raise ValueError(f"field 't' must have shape (T,), got {t.shape}")
    n = t.shape[0]
    expected = {
        "t": (n,), "x": (n, STATE.size), "o": (n, RECORDED.size), "u": (n, CONTROL.size),
        "K": (n, CONTROL.size, STATE.size), "k": (n, CONTROL.size),
        "Quu": (n, CONTROL.size, CONTROL.size), "fallback": (n,),
    }
    for name, shape in expected.items():
        value = getattr(rollout, name)
        if not isinstance(value, np.ndarray):
            raise ValueError(f"field '{name}' must be an array, got {type(value).__name__}")
        if value.shape != shape:
            raise ValueError(f"field '{name}' must have shape {shape} for T={n}, "
                             f"got {value.shape}")
        wanted, word = (np.bool_, "bool") if name == "fallback" else (np.floating, "float")
        if not np.issubdtype(value.dtype, wanted):
            raise ValueError(f"field '{name}' must be {word}, got {value.dtype}")
    if not np.all(np.isfinite(rollout.u)):
        raise ValueError("field 'u' holds non-finite rotor speeds")
