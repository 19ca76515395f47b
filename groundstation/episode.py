"""One instrumented flight in lockstep: reset, hand over to a controller, record, land.

``fly_episode`` drives a vehicle whose API link is ``instrumented`` and in ``--lockstep``
(docs/design.md §2-3):

1. reset the vehicle to the start (MAV_CMD_USER_1: it is then held in the air, disarmed);
2. answer a few frames with the hover command so that the offboard stream is present
   (OFFBOARD needs a valid command within the last second of simulated time);
3. DO_SET_MODE OFFBOARD and arm, which releases the vehicle;
4. for t = 0..steps-1: x_t from the frame's ODOMETRY, o_t from its onboard messages, the
   controller's linear-Gaussian policy at (t, x_t), u_t ~ N(K x_t + k, noise_scale² Quu⁻¹)
   clipped to the rotor range, sent stamped with the frame's time;
5. land and wait for the disarm (or, after a crash, reset onto the ground at the start).

Every frame the episode reads is answered, so the vehicle is never left waiting: the next
episode on the same client finds the following frame already on its way. The controller is
told about the start (``Controller.start``) before the vehicle is touched, so slow planning
there does not stall the lockstep mid-flight.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from flightstack.autopilot.cascade import CascadedController, Gains, Setpoint
from flightstack.core import codec, modes
from flightstack.core.codec import ROTOR_SPEED_OFFSET_RAD_S, ROTOR_SPEED_SCALE_RAD_S, mavlink
from flightstack.core.layout import CONTROL, STATE
from flightstack.core.params import QuadrotorParams, iris_plus
from groundstation.client import Frame, VehicleClient, VehicleError, VehicleLost
from groundstation.rollout import Rollout, RolloutMeta

log = logging.getLogger(__name__)

PREFLIGHT_FRAMES = 3
"""Frames answered with the hover command between the reset and OFFBOARD."""
LAND_MAX_STEPS = 400
"""Control steps (20 s) allowed for landing and the automatic disarm."""
ROTOR_MIN_RAD_S = ROTOR_SPEED_OFFSET_RAD_S
"""Lowest rotor speed a motor command can ask for (c = 0)."""
ROTOR_MAX_RAD_S = ROTOR_SPEED_OFFSET_RAD_S + ROTOR_SPEED_SCALE_RAD_S
"""Highest rotor speed a motor command can ask for (c = 1)."""
HOLD_QUU = 1e4
"""Diagonal of the baseline's Quu: exploration std 1/sqrt(1e4) = 0.01 rad/s per unit noise."""
LOGGED_FAILURES = 3
"""Controller failures logged as warnings per episode (the rest at debug level)."""


class EpisodeError(RuntimeError):
    """The vehicle refused a step of the episode protocol (reset, mode, arm)."""


@dataclass(frozen=True)
class StartState:
    """Where an episode starts: the vehicle is placed here, level, and released by arming."""

    p_ned_m: tuple[float, float, float]
    """Position in the world's local NED frame (down negative in the air), m."""
    yaw_rad: float = 0.0
    """Heading, rad (0 = north, positive clockwise seen from above)."""
    v_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Initial velocity, local NED, m/s."""

    def reset_params(self) -> tuple[float, ...]:
        """The seven MAV_CMD_USER_1 params: north, east, down (m), yaw (deg), v NED (m/s).

        The inverse of ``codec.decode_reset_command``.
        """
        return codec.reset_command(self.p_ned_m, self.yaw_rad, self.v_ned_m_s)


@dataclass(frozen=True, eq=False)
class LinearGaussian:
    """A controller at one step: u ~ N(K x + k, Quu⁻¹), absolute form (u, x not deviations),
    like the GPS code's LinearGaussianPolicy with covariance Quu⁻¹ (docs/algorithm.md §2.4)."""

    K: np.ndarray
    """(4, 13) feedback gain on the state x."""
    k: np.ndarray
    """(4,) offset, rad/s: the mean at x = 0."""
    Quu: np.ndarray
    """(4, 4) symmetric positive definite control Hessian; the covariance is its inverse."""

    def mean(self, x: np.ndarray) -> np.ndarray:
        """K x + k (4,)."""
        return self.K @ x + self.k

    def checked(self) -> LinearGaussian:
        """Itself as float arrays; ValueError if a shape is wrong or a value not finite."""
        K, k, Quu = (np.asarray(a, dtype=np.float64) for a in (self.K, self.k, self.Quu))
        for name, value, shape in (("K", K, (CONTROL.size, STATE.size)),
                                   ("k", k, (CONTROL.size,)),
                                   ("Quu", Quu, (CONTROL.size, CONTROL.size))):
            if value.shape != shape:
                raise ValueError(f"{name} has shape {value.shape}, expected {shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} is not finite")
        return LinearGaussian(K, k, Quu)


class Controller(Protocol):
    """What ``fly_episode`` asks of a controller (the MPC, an offline iLQG solution, ...)."""

    def start(self, start: StartState) -> None:
        """Prepare for an episode from ``start`` (called before the vehicle is reset)."""

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        """The linear-Gaussian controller for step ``t_index`` at state x (13,)."""


class BuiltinHoldController:
    """The simple baseline, NOT the MPC: the vehicle's own cascaded position hold.

    It wraps ``flightstack.autopilot.cascade.CascadedController`` on the nominal IRIS+ and holds the
    start position and heading. Its policy is deterministic — K = 0, k = the cascaded
    controller's rotor speeds at x — with Quu = HOLD_QUU I, so sampled noise is small. It
    runs once per 0.05 s step (the vehicle's built-in modes run it at 100 Hz), so its
    attitude-rate loop is softened for the slower rate.
    """

    def __init__(self, params: QuadrotorParams | None = None, quu_diag: float = HOLD_QUU,
                 gains: Gains | None = None):
        self.params = params or iris_plus()
        """Nominal model the cascaded controller mixes with."""
        self.gains = gains or Gains(rate=12.0)
        """Loop gains (rate loop 12/s: 0.6 per 20 Hz step)."""
        self.quu = quu_diag * np.eye(CONTROL.size)
        """The reported control Hessian."""
        self._controller = CascadedController(self.params, self.gains)
        self._setpoint: Setpoint | None = None

    def start(self, start: StartState) -> None:
        """Hold the start position and heading."""
        self._setpoint = Setpoint(np.array(start.p_ned_m, dtype=np.float64), start.yaw_rad)

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        """K = 0, k = the cascaded controller's rotor speeds at x."""
        if self._setpoint is None:
            raise RuntimeError("BuiltinHoldController.policy before start()")
        speeds = self._controller.rotor_speeds(np.asarray(x, dtype=np.float64), self._setpoint)
        return LinearGaussian(np.zeros((CONTROL.size, STATE.size)), speeds, self.quu)


def sample_control(policy: LinearGaussian, x: np.ndarray, z: np.ndarray,
                   noise_scale: float) -> np.ndarray:
    """u = K x + k + noise_scale L⁻ᵀ z with Quu = L Lᵀ (so cov = noise_scale² Quu⁻¹), clipped
    to [ROTOR_MIN_RAD_S, ROTOR_MAX_RAD_S]; z (4,) standard normal. LinAlgError if Quu is not
    positive definite, ValueError if the result is not finite."""
    u = policy.mean(x)
    if noise_scale > 0:
        chol = np.linalg.cholesky(policy.Quu)
        u = u + noise_scale * np.linalg.solve(chol.T, z)
    if not np.all(np.isfinite(u)):
        raise ValueError(f"control not finite: {u}")
    return np.clip(u, ROTOR_MIN_RAD_S, ROTOR_MAX_RAD_S)


@dataclass
class _Record:
    """Per-step lists of the flight so far."""

    t: list = field(default_factory=list)
    x: list = field(default_factory=list)
    o: list = field(default_factory=list)
    u: list = field(default_factory=list)
    K: list = field(default_factory=list)
    k: list = field(default_factory=list)
    Quu: list = field(default_factory=list)
    fallback: list = field(default_factory=list)

    def add(self, frame: Frame, u, policy: LinearGaussian, fallback: bool) -> None:
        self.t.append(frame.t_s)
        self.x.append(frame.x)
        self.o.append(frame.o)
        self.u.append(u)
        self.K.append(policy.K)
        self.k.append(policy.k)
        self.Quu.append(policy.Quu)
        self.fallback.append(fallback)

    def rollout(self, meta: RolloutMeta, **flags) -> Rollout:
        return Rollout.from_steps(self.t, self.x, self.o, self.u, self.K, self.k, self.Quu,
                                  self.fallback, meta, **flags)


def fly_episode(vehicle: VehicleClient, controller: Controller, start: StartState, steps: int,
                rng: np.random.Generator, noise_scale: float = 1.0,
                meta: RolloutMeta | None = None, *,
                params: QuadrotorParams | None = None) -> Rollout:
    """Fly one episode of ``steps`` control steps from ``start``; the recorded rollout.

    A crash (STATUSTEXT ``CRASH:``) ends it with crashed=True and the steps before it; a
    vehicle that vanishes (VehicleLost) or leaves OFFBOARD ends it with complete=False. A
    controller that raises or returns a non-finite or malformed policy is logged and the
    nominal hover speed sqrt(m g / 4 k_f) of ``params`` (default the nominal IRIS+) is sent
    instead (``fallback`` marks those steps). Raises EpisodeError when the vehicle refuses
    the reset, OFFBOARD or arming.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if not (math.isfinite(noise_scale) and noise_scale >= 0):
        raise ValueError(f"noise_scale must be finite and >= 0, got {noise_scale}")
    meta = meta or RolloutMeta()
    params = params or iris_plus()
    hover = np.full(CONTROL.size, params.hover_speed_rad_s)
    hover_policy = LinearGaussian(np.zeros((CONTROL.size, STATE.size)), hover,
                                  HOLD_QUU * np.eye(CONTROL.size))
    wall0 = time.monotonic()
    record = _Record()
    controller.start(start)
    try:
        frame = _take_off(vehicle, start, hover)
    except VehicleLost as exc:
        log.error("episode: %s before the flight", exc)
        return record.rollout(meta, complete=False)

    crashed, complete, crash_text = False, True, ""
    failures = 0
    try:
        for t_index in range(steps):
            if t_index > 0:
                frame = vehicle.next_frame()
                crash_text = _crash_of(frame)
                if crash_text:
                    crashed = True
                    break
                if frame.heartbeats and not (frame.armed and _offboard(frame.custom_mode)):
                    log.error("episode: the vehicle left armed OFFBOARD at step %d (mode %#x, "
                              "armed %s); last texts %s", t_index, frame.custom_mode,
                              frame.armed, list(vehicle.recent_texts)[-3:])
                    vehicle.send_rotor_speeds(frame.time_usec, hover)  # never leave it waiting
                    complete = False
                    break
            z = rng.standard_normal(CONTROL.size)
            try:
                policy = controller.policy(t_index, frame.x.copy()).checked()
                u = sample_control(policy, frame.x, z, noise_scale)
                fallback = False
            except Exception as exc:  # any controller failure: hover instead, never a NaN
                failures += 1
                level = logging.WARNING if failures <= LOGGED_FAILURES else logging.DEBUG
                log.log(level, "episode: controller failed at step %d (%s: %s); sending hover",
                        t_index, type(exc).__name__, exc)
                policy, u, fallback = hover_policy, hover.copy(), True
            vehicle.send_rotor_speeds(frame.time_usec, u)
            record.add(frame, u, policy, fallback)
    except VehicleError as exc:
        log.error("episode: %s after %d steps", exc, len(record.t))
        complete = False
        if isinstance(exc, VehicleLost):
            return _finish(record, meta, wall0, failures, crashed=False, complete=False,
                           crash_text="")

    try:
        if crashed:
            _reset_on_ground(vehicle, start, frame, hover)
        else:
            _land(vehicle, start, hover)
    except VehicleError as exc:
        log.error("episode: after the flight: %s", exc)
    return _finish(record, meta, wall0, failures, crashed=crashed, complete=complete,
                   crash_text=crash_text)


def _finish(record: _Record, meta: RolloutMeta, wall0: float, failures: int,
            **flags) -> Rollout:
    """The rollout, with a one-line summary in the log."""
    rollout = record.rollout(meta, **flags)
    log.info("episode: %d steps in %.2f s wall, crashed %s, complete %s, %d controller "
             "failures", rollout.steps, time.monotonic() - wall0, rollout.crashed,
             rollout.complete, failures)
    return rollout


def _offboard(custom_mode: int) -> bool:
    """PX4 custom mode is OFFBOARD."""
    return modes.mode_from_custom(custom_mode)[0] == modes.MAIN_OFFBOARD


def _crash_of(frame: Frame) -> str:
    """The crash report of a frame: its CRASH text, or a note if only the heartbeat says so."""
    if frame.crash_text:
        return frame.crash_text
    if frame.heartbeats and frame.system_status == mavlink.MAV_STATE_EMERGENCY:
        return "CRASH: (system_status EMERGENCY, no text received)"
    return ""


def _expect(vehicle: VehicleClient, what: str, cmd: int, *params: float) -> None:
    """A command that must be accepted; EpisodeError with the vehicle's reason otherwise."""
    result = vehicle.command(cmd, *params)
    if result != mavlink.MAV_RESULT_ACCEPTED:
        reason = vehicle.recent_texts[-1] if vehicle.recent_texts else "no reason given"
        raise EpisodeError(f"vehicle {vehicle.system_id} refused {what} (MAV_RESULT {result}): "
                           f"{reason}")


def _take_off(vehicle: VehicleClient, start: StartState, hover: np.ndarray) -> Frame:
    """Reset to the start, stream hover commands, OFFBOARD, arm; the first frame to fly."""
    frame = vehicle.next_frame()
    _expect(vehicle, "the reset", codec.MAV_CMD_RESET, *start.reset_params())
    for _ in range(PREFLIGHT_FRAMES):
        vehicle.send_rotor_speeds(frame.time_usec, hover)
        frame = vehicle.next_frame()
    _expect(vehicle, "OFFBOARD", mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.MAIN_OFFBOARD)
    _expect(vehicle, "arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    return frame


def _reset_on_ground(vehicle: VehicleClient, start: StartState, frame: Frame,
                     hover: np.ndarray) -> None:
    """After a crash: reset onto the ground below the start (disarmed), answer the frame."""
    ground = StartState((start.p_ned_m[0], start.p_ned_m[1], 0.0), start.yaw_rad)
    _expect(vehicle, "the reset onto the ground", codec.MAV_CMD_RESET, *ground.reset_params())
    vehicle.send_rotor_speeds(frame.time_usec, hover)


def _land(vehicle: VehicleClient, start: StartState, hover: np.ndarray) -> None:
    """NAV_LAND, then answer frames until a HEARTBEAT shows disarmed (LAND_MAX_STEPS)."""
    _expect(vehicle, "landing", mavlink.MAV_CMD_NAV_LAND)
    for _ in range(LAND_MAX_STEPS):
        frame = vehicle.next_frame()
        if _crash_of(frame):
            log.error("episode: crashed while landing: %s", _crash_of(frame))
            _reset_on_ground(vehicle, start, frame, hover)
            return
        vehicle.send_rotor_speeds(frame.time_usec, hover)
        if frame.heartbeats and not frame.armed:
            return
    log.error("episode: not disarmed %d steps after LAND; resetting onto the ground",
              LAND_MAX_STEPS)
    frame = vehicle.next_frame()
    _reset_on_ground(vehicle, start, frame, hover)
