"""Deploy benchmark (``mpcgps bench deploy``): what the policy costs against the MPC it replaces.

In one run, on one machine:

- the MPC step latency as flown (``benchmarks.mpc``'s in-the-loop measurement: the true airframe
  in process under the receding-horizon MPC, H = 20), for the tracking and the task cost;
- the latency of one policy evaluation, batch 1 (observation float32 [1, 40] in, rotor speeds
  [1, 4] out, numpy arrays at both ends), for the policy file as exported
  (flightstack/core/policyfile.py): onnxruntime by each of its calling methods (one thread,
  sequential execution, every graph optimization), torch eager, and a numpy reference of the
  same network (its weights read from the ONNX initializers), the floor of Python overhead;
- the deploy process's message-in -> command-out latency and its policy call, read from the
  timing JSON of two short flights (``mpcgps deploy --timing-json``): one in lockstep, the
  benchmark's hot loop, and one in real time, the cost as a flight sees it (one step every
  50 ms of wall time, so every step starts with cold caches and a sleeping process);
- the ratio MPC / policy, median over median.

Every latency is sampled one call at a time with ``time.perf_counter_ns`` (a monotonic clock):
``sample_latency_ns`` returns one int64 nanosecond count per call, ``summarize_ns`` their median
and p99 in µs. Each method runs ``reps`` repetitions, the methods taking turns, so a busy
neighbour on the shared machine hits them alike; a row's median (p10, p90) is over the
repetitions' medians (or p99s).
"""

from __future__ import annotations

import contextlib
import gc
import json
import logging
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from benchmarks import mpc
from benchmarks.stats import Row, ratio_row
from flightstack.core import codec
from flightstack.core.commandprotocol import command
from flightstack.core.errors import ConfigError
from flightstack.launch import launch_vehicle
from flightstack.processes import stop_process

if TYPE_CHECKING:
    from deploy.compiled import CompiledPolicy

log = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parent.parent
"""The repository (cwd of the child processes, home of tests/data and deploy/)."""
DEFAULT_POLICY = REPO_ROOT / "tests" / "data" / "policy_cylinder.onnx"
"""The policy timed by default: the cylinder run's exported policy, kept with the tests."""
NS_PER_US = 1000.0
"""Nanoseconds per microsecond."""
PARITY_TOLERANCE_RAD_S = 1e-3
"""Largest |method − onnxruntime run| accepted, rad/s: the export's parity tolerance
(training/export.py); a rebuilt network outside it is not the same network."""
POLICY_TARGET_US = 10.0
"""Policy inference median target, µs."""
DEPLOY_LOOP_TARGET_US = 300.0
"""Deploy loop message-in -> command-out median target, µs."""
RATIO_TARGET = 100.0
"""MPC step / policy inference target, median over median."""
SECTION_POLICY = "deploy: policy inference, batch 1, one thread"
SECTION_MPC = "deploy: MPC step in the loop (benchmarks.mpc)"
SECTION_LOOP = "deploy: deploy loop"


@dataclass(frozen=True)
class DeployBenchConfig:
    """Sizes of the deploy benchmark."""

    policy_path: Path = DEFAULT_POLICY
    """The policy file timed (policy contract, flightstack/core/policyfile.py)."""
    reps: int = 10
    """Repetitions per inference method, the methods taking turns."""
    calls_per_rep: int = 5000
    """Calls timed per repetition (reps × calls_per_rep in all)."""
    warmup_calls: int = 2000
    """Untimed calls of each method before its first repetition."""
    rep_warmup_calls: int = 100
    """Untimed calls before every repetition (caches after the other methods ran)."""
    mpc: mpc.MpcConfig = field(default_factory=mpc.MpcConfig)
    """Conditions and steps of the MPC in-the-loop measurement (as benchmarks.mpc)."""
    deploy_flight: bool = True
    """Fly the deploy process for the message-in -> command-out row."""
    deploy_condition: int = 7
    """Cylinder condition the deploy flight is reset to (groundstation/conditions.py)."""
    deploy_max_duration_s: float = 5.0
    """The deploy process's --max-duration in lockstep."""
    realtime_max_duration_s: float = 10.0
    """The deploy process's --max-duration in the real-time flight (wall seconds as well)."""
    deploy_timeout_s: float = 120.0
    """Wall-time limit of the deploy flight, s (vehicle start-up and deploy start-up included)."""

    def __post_init__(self) -> None:
        for name in ("reps", "calls_per_rep"):
            if getattr(self, name) < 1:
                raise ConfigError(f"DeployBenchConfig.{name} must be >= 1, got "
                                  f"{getattr(self, name)}")
        for name in ("warmup_calls", "rep_warmup_calls"):
            if getattr(self, name) < 0:
                raise ConfigError(f"DeployBenchConfig.{name} must be >= 0, got "
                                  f"{getattr(self, name)}")
        if not self.deploy_max_duration_s > 0 or not self.deploy_timeout_s > 0:
            raise ConfigError("DeployBenchConfig: deploy_max_duration_s and deploy_timeout_s "
                              "must be > 0")


# ---- the timing machinery -------------------------------------------------------------------

def sample_latency_ns(call: Callable[[], object], calls: int, warmup: int = 0,
                      clock: Callable[[], int] = time.perf_counter_ns) -> np.ndarray:
    """Wall time of each of ``calls`` calls of ``call()``, int64 ns, shape (calls,).

    ``warmup`` untimed calls come first. Each sample is two clock reads around one call, so it
    includes one clock read (about 0.1-0.2 µs here; the "timer" row shows it). ValueError if a
    sample is negative: the clock is not monotonic.
    """
    if calls < 1 or warmup < 0:
        raise ValueError(f"sample_latency_ns: calls must be >= 1 and warmup >= 0, got {calls}, "
                         f"{warmup}")
    for _ in range(warmup):
        call()
    samples = np.empty(calls, dtype=np.int64)
    for i in range(calls):
        t0 = clock()
        call()
        samples[i] = clock() - t0
    if (samples < 0).any():
        raise ValueError(f"sample_latency_ns: {int((samples < 0).sum())} negative samples; the "
                         "clock is not monotonic")
    return samples


class LatencySummary(NamedTuple):
    """Median and p99 of one batch of samples."""

    median_us: float
    """Median, µs."""
    p99_us: float
    """99th percentile, µs: linear interpolation (benchmarks.stats.percentile) for samples
    taken here, the nearest rank for the deploy process's own figure (deploy/timing.py)."""
    calls: int
    """Number of samples."""


def ns_to_us(ns):
    """Nanoseconds to microseconds (float, or float64 array)."""
    return np.asarray(ns, dtype=np.float64) / NS_PER_US


def summarize_ns(samples_ns: Sequence[int] | np.ndarray) -> LatencySummary:
    """Median and p99 (µs) of nanosecond samples; ValueError if there are none."""
    us = ns_to_us(samples_ns)
    if us.size == 0:
        raise ValueError("summarize_ns: no samples")
    return LatencySummary(float(np.median(us)), float(np.percentile(us, 99)), int(us.size))


def latency_rows(name: str, summaries: Sequence[LatencySummary], section: str, note: str,
                 target_us: float | None = None) -> list[Row]:
    """A median row and a p99 row (µs), one sample per repetition; the target on the median."""
    return [
        Row(f"{name}: median", "µs", [s.median_us for s in summaries], target=target_us,
            higher_is_better=False, section=section, note=note),
        Row(f"{name}: p99", "µs", [s.p99_us for s in summaries], section=section, note=note),
    ]


def interleaved_summaries(calls: dict[str, Callable[[], object]], reps: int, calls_per_rep: int,
                          warmup: int, rep_warmup: int) -> dict[str, list[LatencySummary]]:
    """Per method, one LatencySummary per repetition; the methods take turns every repetition.

    Each method is warmed up with ``warmup`` calls before the first repetition, and with
    ``rep_warmup`` calls before each; a young-generation collection precedes every repetition.
    """
    for call in calls.values():
        for _ in range(warmup):
            call()
    out: dict[str, list[LatencySummary]] = {name: [] for name in calls}
    for _ in range(reps):
        for name, call in calls.items():
            gc.collect(0)
            out[name].append(summarize_ns(sample_latency_ns(call, calls_per_rep, rep_warmup)))
    return out


def not_measured_row(what: str, reason: str, section: str, note: str = "") -> Row:
    """A row without samples (median nan, no target) whose name says why it was not measured."""
    return Row(f"{what}: not measured: {reason}", "µs", [], section=section, note=note)


def median_ratio_row(name: str, num: Row, den: Row, target: float | None = None,
                     note: str = "") -> Row:
    """ratio_row of the two rows' medians (one sample each), with an optional >= target."""
    row = ratio_row(name, Row(num.name, num.unit, [num.median]),
                    Row(den.name, den.unit, [den.median]), note)
    return replace(row, target=target) if target is not None else row


def ms_row_as_us(row: Row) -> Row:
    """The same row with its samples in µs (for ratios against the policy rows)."""
    if row.unit != "ms":
        raise ValueError(f"ms_row_as_us: row '{row.name}' is in {row.unit}")
    return Row(row.name, "µs", [v * NS_PER_US for v in row.samples], section=row.section)


# ---- the network, as the deploy kernel reads it from the policy file --------------------------

def numpy_policy(p: CompiledPolicy) -> Callable[[np.ndarray], np.ndarray]:
    """The forward in numpy, float32, straight-line (o (1, 40) -> u (1, 4) rad/s), on the
    parameters deploy.compiled read from the file."""
    mean, scale = p.mean, p.scale
    layers = [(np.ascontiguousarray(w.T), b) for w, b in zip(p.weights, p.biases, strict=True)]
    hidden, (w_out, b_out) = layers[:-1], layers[-1]
    a_mean, a_scale = p.action_mean, p.action_scale
    lo, hi = np.float32(p.low), np.float32(p.high)

    def forward(o: np.ndarray) -> np.ndarray:
        h = (o - mean) * scale
        for w, b in hidden:
            h = np.maximum(h @ w + b, 0.0)
        return np.minimum(np.maximum(a_mean + a_scale * (h @ w_out + b_out), lo), hi)

    return forward


def torch_policy(p: CompiledPolicy):
    """The forward as torch eager (nn.Sequential of nn.Linear and nn.ReLU, as PolicyNetwork)."""
    import torch

    layers = []
    for w, b in zip(p.weights, p.biases, strict=True):
        linear = torch.nn.Linear(w.shape[1], w.shape[0])
        with torch.no_grad():
            linear.weight.copy_(torch.from_numpy(w.copy()))
            linear.bias.copy_(torch.from_numpy(b.copy()))
        layers += [linear, torch.nn.ReLU()]
    body = torch.nn.Sequential(*layers[:-1]).eval()
    mean, scale, a_mean, a_scale = (torch.from_numpy(a.copy()) for a in (
        p.mean, p.scale, p.action_mean, p.action_scale))
    lo, hi = p.low, p.high

    def forward(o):
        return torch.clamp(a_mean + a_scale * body((o - mean) * scale), lo, hi)

    return forward


# ---- onnxruntime calling methods ------------------------------------------------------------

def ort_session(path: str | os.PathLike):
    """An InferenceSession on the CPU with the deploy process's options (deploy.policy)."""
    import onnxruntime as ort

    from deploy.policy import session_options

    options = session_options()
    options.log_severity_level = 3
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def ort_methods(session, observation: np.ndarray) -> dict[str, Callable[[], np.ndarray]]:
    """onnxruntime's calling methods, each a call: copy of ``observation`` in, rotor speeds out.

    - ``run``: ``session.run([output], {input: observation})``, a new array out;
    - ``run_with_iobinding``: input and output OrtValues over preallocated arrays, bound once;
      the observation is copied into the input array, the output array is written in place;
    - ``run_with_ort_values``: the input OrtValue over a preallocated array, OrtValues out
      (``.numpy()`` of the output);
    - ``run_with_ortvaluevector``: preallocated feed and fetch OrtValueVectors, written in place.
    """
    import onnxruntime as ort
    from onnxruntime.capi import _pybind_state as C

    in_name = session.get_inputs()[0].name
    out_name = session.get_outputs()[0].name
    width = session.get_outputs()[0].shape[1]
    x_buf = np.zeros_like(observation, dtype=np.float32)
    y_buf = np.zeros((observation.shape[0], width), dtype=np.float32)
    x_val = ort.OrtValue.ortvalue_from_numpy(x_buf)
    y_val = ort.OrtValue.ortvalue_from_numpy(y_buf)
    binding = session.io_binding()
    binding.bind_ortvalue_input(in_name, x_val)
    binding.bind_ortvalue_output(out_name, y_val)
    feeds, fetches = C.OrtValueVector(), C.OrtValueVector()
    feeds.push_back(x_val._ortvalue)
    fetches.push_back(y_val._ortvalue)
    devices = [C.OrtDevice(C.OrtDevice.cpu(), C.OrtDevice.default_memory(), 0)]
    run_options = ort.RunOptions()
    in_names, out_names = [in_name], [out_name]

    def run() -> np.ndarray:
        return session.run(out_names, {in_name: observation})[0]

    def iobinding() -> np.ndarray:
        np.copyto(x_buf, observation)
        session.run_with_iobinding(binding)
        return y_buf

    def ort_values() -> np.ndarray:
        np.copyto(x_buf, observation)
        return session.run_with_ort_values(out_names, {in_name: x_val})[0].numpy()

    def ortvaluevector() -> np.ndarray:
        np.copyto(x_buf, observation)
        session.run_with_ortvaluevector(run_options, in_names, feeds, out_names, fetches, devices)
        return y_buf

    return {"run": run, "run_with_iobinding": iobinding, "run_with_ort_values": ort_values,
            "run_with_ortvaluevector": ortvaluevector}


# ---- the parts ------------------------------------------------------------------------------

def parity_batch(p: CompiledPolicy, n: int = 64, seed: int = 0) -> np.ndarray:
    """(n, 40) float32 observations, uniform within the training mean ± 3 std per component."""
    rng = np.random.default_rng(seed)
    std = 1.0 / p.scale
    return (p.mean + std * rng.uniform(-3.0, 3.0, (n, std.size))).astype(np.float32)


def policy_rows(config: DeployBenchConfig) -> tuple[list[Row], Row]:
    """The inference rows and the deploy process's own policy call's median row."""
    path = Path(config.policy_path)
    import onnx

    from deploy.compiled import CompiledPolicy
    from flightstack.core.policyfile import check_policy_model

    check_policy_model(path)
    arrays = CompiledPolicy.from_onnx(onnx.load(str(path)))
    observation = arrays.mean.reshape(1, -1).astype(np.float32)
    session = ort_session(path)
    ort_calls = ort_methods(session, observation)
    reference = ort_calls["run"]().copy()
    calls: dict[str, Callable[[], object]] = {f"onnxruntime {k}": v for k, v in ort_calls.items()}
    from deploy.policy import OnnxPolicy

    onboard = OnnxPolicy.load(path)
    deployed = f"deploy policy ({onboard.backend} backend, as mpcgps deploy flies it)"
    calls[deployed] = lambda: onboard(observation[0])
    forward_np = numpy_policy(arrays)
    calls["numpy reference"] = lambda: forward_np(observation)
    torch_threads = None
    try:
        import torch
    except ImportError:
        torch = None
    if torch is not None:
        torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)
        forward_t = torch_policy(arrays)
        calls["torch eager"] = lambda: forward_t(torch.from_numpy(observation)).numpy()
    calls["timer (empty call)"] = lambda: None
    try:
        context = torch.inference_mode() if torch is not None else contextlib.nullcontext()
        with context:
            # Every method at the timed observation, and the rebuilt networks on a batch.
            worst = max(float(np.max(np.abs(np.asarray(call()) - reference)))
                        for name, call in calls.items() if not name.startswith("timer"))
            batch = parity_batch(arrays)
            expected = session.run(None, {session.get_inputs()[0].name: batch})[0]
            rebuilt = [forward_np(batch)]
            if torch is not None:
                rebuilt.append(forward_t(torch.from_numpy(batch)).numpy())
            worst = max(worst, *(float(np.max(np.abs(u - expected))) for u in rebuilt))
            if worst > PARITY_TOLERANCE_RAD_S:
                raise RuntimeError(f"deploy benchmark: a method disagrees with onnxruntime run "
                                   f"by {worst:.3g} rad/s (> {PARITY_TOLERANCE_RAD_S})")
            log.info("policy inference: %d methods × %d × %d calls ...", len(calls),
                     config.reps, config.calls_per_rep)
            summaries = interleaved_summaries(calls, config.reps, config.calls_per_rep,
                                              config.warmup_calls, config.rep_warmup_calls)
    finally:
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
    note = (f"{path.name} ({path}): {config.reps} reps × {config.calls_per_rep} calls after "
            f"{config.warmup_calls} warm-up, methods in turn; time.perf_counter_ns around each "
            "call; float32 [1, 40] numpy in, [1, 4] out (torch: from_numpy and .numpy() "
            f"included); outputs agree with onnxruntime run within {worst:.1e} rad/s at the "
            f"timed observation (the training mean) and {len(batch)} more")
    ort_names = [n for n in calls if n.startswith("onnxruntime")]
    fastest = min(ort_names, key=lambda n: float(np.median([s.median_us
                                                            for s in summaries[n]])))
    rows: list[Row] = []
    deployed_row = None
    for name in calls:
        # The target is the onboard inference: what the deploy process calls each step.
        target = POLICY_TARGET_US if name == deployed else None
        label = f"{name} (fastest onnxruntime call)" if name == fastest else name
        if name == "torch eager":
            label += f" (torch {torch.__version__}, 1 thread, inference_mode)"
        pair = latency_rows(label, summaries[name], SECTION_POLICY, note, target)
        rows += pair
        if name == deployed:
            deployed_row = pair[0]
    if torch is None:
        rows.append(not_measured_row("torch eager", "torch not installed", SECTION_POLICY))
    return rows, deployed_row


def mpc_rows(config: mpc.MpcConfig) -> dict[str, list[Row]]:
    """Per cost ('tracking', 'task'): MPC step median and p99 rows (ms), measured as
    benchmarks.mpc does (``in_the_loop``: one repetition per condition)."""
    measured = mpc.in_the_loop(config)
    note = (f"benchmarks.mpc in the loop: cylinder conditions {list(config.conditions)}, "
            f"{config.steps} steps each, true airframe in process, one repetition per condition")
    return {name: [
        Row(f"MPC step, {name} cost, H = 20: median", "ms", measured.median_ms[name],
            target=1.0, higher_is_better=False, section=SECTION_MPC,
            note=f"{note}; crashes: {measured.crashes[name]} of {len(config.conditions)}"),
        Row(f"MPC step, {name} cost, H = 20: p99", "ms", measured.p99_ms[name], target=3.0,
            higher_is_better=False, section=SECTION_MPC, note=note),
    ] for name in ("tracking", "task")}


# ---- the deploy loop ------------------------------------------------------------------------

def loop_latency_from_timing(summary: dict,
                             name: str = "message_in_to_command_out_us") -> LatencySummary:
    """A latency's median and p99 (µs) from the deploy process's JSON summary (deploy/runner.py:
    ``timing.message_in_to_command_out_us`` or ``timing.inference_us``, with count, median_us,
    p99_us; its p99 is the nearest rank, deploy/timing.py). ValueError naming what is
    missing."""
    try:
        figures = summary["timing"][name]
        return LatencySummary(float(figures["median_us"]), float(figures["p99_us"]),
                              int(figures["count"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"deploy summary without timing.{name} "
                         f"{{count, median_us, p99_us}}: {exc!r}") from exc


def _tail(path: Path, chars: int = 1500) -> str:
    """The end of a log file ('' if missing)."""
    try:
        return path.read_text(errors="replace")[-chars:]
    except OSError:
        return ""


def fly_deploy(config: DeployBenchConfig, workdir: Path, lockstep: bool = True) -> dict:
    """One flight of the deploy process, in lockstep or in real time; its timing JSON.

    The vehicle (``python -m flightstack --api-link onboard [--lockstep] --world cylinder``)
    runs on ports it picks (flightstack.launch), its API link without a remote; on the GCS link
    it is reset into the air at the configured condition (MAV_CMD_USER_1, acknowledged); then
    ``deploy`` runs with ``--policy F --vehicle-port P --takeover [--lockstep] --max-duration D
    --timing-json PATH``. Both processes are stopped by pid. RuntimeError naming the step that
    failed.
    """
    mode = ["--lockstep"] if lockstep else []
    duration_s = config.deploy_max_duration_s if lockstep else config.realtime_max_duration_s
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from flightstack.core.registry import WORLDS
    from groundstation.conditions import conditions

    instance = 0
    timing_path = workdir / "timing.json"
    deadline = time.monotonic() + config.deploy_timeout_s
    vehicle = deployer = gcs = None
    vehicle_log, deploy_log = workdir / "vehicle.log", workdir / "deploy.log"
    try:
        # Every socket on a port the OS picks: the evaluator's GCS socket bound first, the
        # vehicle's own reported by the launcher, deploy's chosen when it says HEARTBEAT.
        gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
        vehicle = launch_vehicle(["--instance", str(instance), "--api-link", "onboard",
                                  *mode, "--world", "cylinder", "--gcs-remote-port",
                                  str(gcs.port.getsockname()[1]), "--api-remote-port", "0",
                                  "--no-tlog"], vehicle_log)
        deploy_cmd = [sys.executable, "-m", "deploy", "--policy", str(config.policy_path),
                      "--instance", str(instance), "--vehicle-port", str(vehicle.api_port),
                      "--takeover", *mode, "--max-duration", f"{duration_s:g}",
                      "--timing-json", str(timing_path)]
        if gcs.wait_heartbeat(timeout=max(1.0, deadline - time.monotonic())) is None:
            raise RuntimeError(f"no vehicle HEARTBEAT on the GCS link; vehicle log:\n"
                               f"{_tail(vehicle_log)}")
        condition = conditions(WORLDS["cylinder"])[config.deploy_condition]
        params = codec.reset_command(condition.p_ned_m, condition.yaw_rad, condition.v_ned_m_s)
        ack = command(gcs, 1 + instance, codec.MAV_CMD_RESET, *params,
                      timeout_s=min(10.0, max(1.0, deadline - time.monotonic())))
        if ack is None or ack.result != 0:
            raise RuntimeError(f"reset not accepted ({ack})")
        with open(deploy_log, "ab") as out:
            deployer = subprocess.Popen(deploy_cmd, stdout=out, stderr=subprocess.STDOUT)
        try:
            code = deployer.wait(max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"deploy still running after {config.deploy_timeout_s:g} s; log:"
                               f"\n{_tail(deploy_log)}") from exc
        if code != 0:
            raise RuntimeError(f"deploy exited with {code}; log:\n{_tail(deploy_log)}")
        try:
            return json.loads(timing_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RuntimeError(f"no readable timing JSON at {timing_path} ({exc})") from exc
    finally:
        stop_process(deployer)
        if vehicle is not None:
            vehicle.stop()
        if gcs is not None:
            gcs.close()


def deploy_loop_rows(config: DeployBenchConfig) -> list[Row]:
    """Message-in -> command-out median and p99 rows of the lockstep flight, and the real-time
    flight's message-in -> command-out and policy call as a flight sees them; or one row per
    flight saying why it was not measured."""
    rows = []
    for lockstep in (True, False):
        what = ("deploy loop, message-in → command-out" if lockstep else
                "real-time flight, message-in → command-out")
        if not config.deploy_flight:
            rows.append(not_measured_row(what, "deploy flight disabled", SECTION_LOOP))
            continue
        with tempfile.TemporaryDirectory(prefix="mpcgps-bench-deploy-") as tmp:
            try:
                timing = fly_deploy(config, Path(tmp), lockstep)
                loop = loop_latency_from_timing(timing)
                call = loop_latency_from_timing(timing, "inference_us")
            except (RuntimeError, ValueError) as exc:
                log.warning("deploy flight: %s", exc)
                first = str(exc).splitlines()[0]
                rows.append(not_measured_row(what, first[:80], SECTION_LOOP, str(exc)[:400]))
                continue
        seconds = config.deploy_max_duration_s if lockstep else config.realtime_max_duration_s
        note = (f"deploy process's timing JSON, {'lockstep' if lockstep else 'real-time'} "
                f"flight of {seconds:g} s from cylinder condition {config.deploy_condition} "
                f"({loop.calls or 'unknown number of'} steps, the policy "
                f"{timing.get('policy_backend', '?')})")
        rows += latency_rows(what, [loop], SECTION_LOOP, note,
                             DEPLOY_LOOP_TARGET_US if lockstep else None)
        if not lockstep:
            rows += latency_rows("real-time flight, policy call", [call], SECTION_LOOP, note)
    return rows


def run(config: DeployBenchConfig) -> list[Row]:
    """Rows: policy inference per method, MPC step per cost, the deploy loop, the ratios."""
    rows, deployed = policy_rows(config)
    log.info("MPC in the loop (benchmarks.mpc) ...")
    mpc_by_cost = mpc_rows(config.mpc)
    for pair in mpc_by_cost.values():
        rows += pair
    log.info("deploy loop ...")
    loop = deploy_loop_rows(config)
    rows += loop
    policy_name = deployed.name.removesuffix(": median")
    for cost, target in (("tracking", RATIO_TARGET), ("task", None)):
        rows.append(median_ratio_row(
            f"MPC step ({cost} cost) / policy inference", ms_row_as_us(mpc_by_cost[cost][0]),
            deployed, target, f"median over median: MPC step, {cost} cost / {policy_name}"))
    if not math.isnan(loop[0].median):
        rows.append(median_ratio_row("deploy loop / policy inference", loop[0], deployed,
                                     note=f"median over median: deploy loop / {policy_name}"))
    return rows
