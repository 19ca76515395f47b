"""The control allocation: the collective thrust and body torque the rate loop asks for, as rotor
speeds, and what a motor failure takes out of it (PX4's src/modules/control_allocator).

The effectiveness matrix M maps the squared rotor speeds to [T, tau_x, tau_y, tau_z] of the
nominal airframe (per rotor: thrust k_f, roll -y k_f, pitch x k_f, yaw spin k_m k_f; thrust
along body -z, rotor drag left to the feedback). The allocation is its pseudo-inverse, as PX4's
ControlAllocationPseudoInverse (for a square M, the quad's, its exact inverse: the numbers the
paper's path has always flown), with yaw last, as PX4's allocation and attitude control give up
yaw first: thrust, roll and pitch by the pseudo-inverse of their rows, yaw by what their null
space leaves; the squared speeds clipped to the rotors' limits. A hexarotor X without a motor
and its opposite keeps thrust, roll and pitch but no yaw of its own (its yaw row lies in the
span of the other three: ``yaw_lost``), so the attitude loop then flies the present heading.

The vehicle desaturates as PX4's ControlAllocationSequentialDesaturation does for its
``MC_AIRMODE``. 0 (PX4's default) mixes thrust, roll and pitch, lowers the thrust (never
raises it) to bring saturated rotors back within their limits, then reduces roll and then pitch
where they still saturate, then adds yaw, reduced where it saturates (the rotors' upper limit
widened by MINIMUM_YAW_MARGIN for it), and lowers the thrust if still needed: a full yaw stick
cannot take the roll and pitch away, as a plain clip lets it. 1 (roll/pitch) moves the thrust,
up or down, to keep roll and pitch, then adds yaw as 0 does; 2 (roll/pitch/yaw) mixes all
four, moves the thrust, then reduces yaw. The ground station's own cascade (its warm start and
hold baseline, on the paper's path) clips each rotor instead (``CLIP``), as it always has.

Motor failures (``CA_FAILURE_MODE``, as ControlAllocator::check_for_motor_failures): above 0,
the first failed motor the failure detector reports, when it is the only one, is removed from
the effectiveness (its column zero) together with its opposite (the rotor nearest its
reflection through the centre: PX4 main's "remove failed motor and stop its opposite", which
its MAVSDK suite's hexarotor test expects; PX4 1.15 to 1.17 removed the failed motor alone),
and both stop. The removal holds until the detector reports no failure ("Restoring all
motors"); 0 ignores the reports.

What the allocation could not give (``unallocated``: the torque asked less the torque its
clipped rotor speeds give by its own effectiveness, as ControlAllocator publishes
control_allocator_status.unallocated_torque) tells the rate loop's integrator which way not to
wind up (MulticopterRateControl's saturation status). A motor that stops unseen (failure
injection's WRONG) is not known here: the allocation counts on its torque.
"""

from __future__ import annotations

import numpy as np

from flightstack.core.params import QuadrotorParams

IGNORE = 0
"""CA_FAILURE_MODE: motor failures are not handled."""
AIRMODE_DISABLED, AIRMODE_RP, AIRMODE_RPY = 0, 1, 2
"""MC_AIRMODE's values."""
CLIP = -1
"""No MC_AIRMODE value: each rotor clipped to its limits, nothing desaturated (the ground
station's cascade)."""
MINIMUM_YAW_MARGIN = 0.15
"""Share of the rotors' range above their upper limit that yaw may use before it is reduced
(PX4's ControlAllocationSequentialDesaturation)."""


def effectiveness(params: QuadrotorParams) -> np.ndarray:
    """M (4 x N): [T, tau_x, tau_y, tau_z] = M @ w^2 of the airframe's rotors (FRD)."""
    kf, km = params.thrust_coefficient, params.moment_constant_m
    m = np.zeros((4, params.rotor_count))
    for i, (rx, ry, _rz) in enumerate(params.rotor_positions_frd_m):
        m[0, i] = kf
        m[1, i] = -ry * kf
        m[2, i] = rx * kf
        m[3, i] = params.rotor_spin[i] * km * kf
    return m


UNALLOCATED_EPSILON_NM = 1e-9
"""Torque left unallocated below this counts as allocated (rounding)."""
YAW_AUTHORITY = 1e-9
"""Below this share of its squared norm, the yaw row has no part outside the span of the
thrust, roll and pitch rows: yaw cannot be allocated on its own."""


def allocation_matrix(m: np.ndarray) -> tuple[np.ndarray, bool]:
    """(A, yaw lost): w^2 = A @ [T, tau] for effectiveness m (module docstring). A is m's
    inverse when square and regular; else the thrust, roll and pitch rows' pseudo-inverse
    (a removed motor's zero column gives a zero row) plus yaw along the rows' null space,
    which for a full-rank m is its pseudo-inverse."""
    if m.shape[0] == m.shape[1] and np.linalg.matrix_rank(m) == m.shape[0]:
        return np.linalg.inv(m), False
    first = np.linalg.pinv(m[:3])
    yaw = m[3]
    free = yaw - yaw @ first @ m[:3]
    authority = float(free @ yaw)
    lost = authority <= YAW_AUTHORITY * float(yaw @ yaw)
    direction = np.zeros(m.shape[1]) if lost else free / authority
    a = np.empty((m.shape[1], 4))
    a[:, :3] = first - np.outer(direction, yaw @ first)
    a[:, 3] = direction
    a[~m.any(axis=0)] = 0.0  # a removed motor's row exactly (the desaturation skips it)
    return a, lost


def opposite_rotor(params: QuadrotorParams, i: int) -> int:
    """The rotor whose hub is nearest rotor i's reflection through the centre (horizontal)."""
    x, y, _ = params.rotor_positions_frd_m[i]
    return min((j for j in range(params.rotor_count) if j != i),
               key=lambda j: (params.rotor_positions_frd_m[j][0] + x) ** 2
               + (params.rotor_positions_frd_m[j][1] + y) ** 2)


class ControlAllocator:
    """Rotor speeds for a thrust and torque over the rotors the failures leave (module
    docstring)."""

    def __init__(self, nominal: QuadrotorParams) -> None:
        self.params = nominal
        self._effectiveness = effectiveness(nominal)
        self._mix, self.yaw_lost = allocation_matrix(self._effectiveness)
        """``yaw_lost``: the rotors left cannot yaw the airframe on their own."""
        self._lo = nominal.min_speed_rad_s ** 2
        self._hi = nominal.max_speed_rad_s ** 2
        self.removed = (False,) * nominal.rotor_count
        """The motors taken out of the allocation and stopped, in motor order."""
        self.airmode = CLIP
        """MC_AIRMODE, as the vehicle's flight control last read it; CLIP until then."""
        self._allocated = self._effectiveness
        """The effectiveness the allocation counts on: without the removed motors' columns."""
        self.unallocated = np.zeros(3)
        """Body torque (FRD, N m) the latest ``mix`` asked for and could not give: each axis
        0 where it was given (module docstring)."""

    def update(self, mode: float, failed: tuple[bool, ...]) -> str:
        """The failure detector's motor failures (motor order) under CA_FAILURE_MODE ``mode``;
        what changed, for the vehicle to log ('' nothing)."""
        if mode <= IGNORE:
            return ""
        if any(failed):
            if any(self.removed) or sum(failed) != 1:
                return ""
            motor = failed.index(True)
            pair = (motor, opposite_rotor(self.params, motor))
            self.removed = tuple(i in pair for i in range(self.params.rotor_count))
            m = self._effectiveness.copy()
            m[:, list(pair)] = 0.0
            self._mix, self.yaw_lost = allocation_matrix(m)
            self._allocated = m
            return (f"Removing motor {motor + 1} from allocation, stopping its opposite "
                    f"motor {pair[1] + 1}")
        return self.restore()

    def restore(self) -> str:
        """Every motor back in the allocation; what changed ('' nothing)."""
        if not any(self.removed):
            return ""
        self.removed = (False,) * self.params.rotor_count
        self._mix, self.yaw_lost = allocation_matrix(self._effectiveness)
        self._allocated = self._effectiveness
        return "Restoring all motors"

    def mix(self, thrust_n: float, torque_frd_nm) -> np.ndarray:
        """Rotor speeds for a collective thrust and body torque (squared speeds desaturated by
        the airmode, then clipped; a removed motor's is the lower limit, the step stops it)."""
        squared = self._mix @ np.concatenate([[thrust_n], torque_frd_nm])
        if self.airmode == CLIP or (squared.min() >= self._lo and squared.max() <= self._hi):
            return self._speeds(squared, torque_frd_nm)  # within the limits: nothing to move
        thrust, yaw = self._mix[:, 0], self._mix[:, 3]
        if self.airmode == AIRMODE_RPY:
            self._desaturate(squared, thrust, self._hi)
            self._desaturate(squared, yaw, self._hi)
            return self._speeds(squared, torque_frd_nm)
        squared = self._mix[:, :3] @ np.array([thrust_n, torque_frd_nm[0], torque_frd_nm[1]])
        if self.airmode == AIRMODE_DISABLED:
            self._desaturate(squared, thrust, self._hi, reduce_only=True)
            self._desaturate(squared, self._mix[:, 1], self._hi)
            self._desaturate(squared, self._mix[:, 2], self._hi)
        else:
            self._desaturate(squared, thrust, self._hi)
        squared += yaw * torque_frd_nm[2]
        self._desaturate(squared, yaw, self._hi + (self._hi - self._lo) * MINIMUM_YAW_MARGIN)
        self._desaturate(squared, thrust, self._hi, reduce_only=True)
        return self._speeds(squared, torque_frd_nm)

    def _speeds(self, squared: np.ndarray, torque_frd_nm) -> np.ndarray:
        """The rotor speeds of squared speeds clipped to the limits; ``unallocated`` of the
        torque they give."""
        clipped = np.clip(squared, self._lo, self._hi)
        left = np.asarray(torque_frd_nm, dtype=float) - self._allocated[1:] @ clipped
        left[np.abs(left) <= UNALLOCATED_EPSILON_NM] = 0.0
        self.unallocated = left
        return np.sqrt(clipped)

    def _desaturate(self, squared: np.ndarray, direction: np.ndarray, hi: float,
                    reduce_only: bool = False) -> None:
        """Move ``squared`` along ``direction`` toward the limits [lo, hi], in place: the gain
        that brings the worst rotors back, then half that of what is left, as PX4's
        desaturateActuators (``reduce_only``: never along +direction)."""
        gain = _desaturation_gain(squared, direction, self._lo, hi)
        if reduce_only and gain > 0.0:
            return
        squared += gain * direction
        squared += 0.5 * _desaturation_gain(squared, direction, self._lo, hi) * direction


def _desaturation_gain(u: np.ndarray, d: np.ndarray, lo: float, hi: float) -> float:
    """The gain k of u + k d that brings the rotors below lo and above hi back to them
    (PX4's computeDesaturationGain: the sum of the most negative and most positive)."""
    k_min = k_max = 0.0
    for ui, di in zip(u.tolist(), d.tolist(), strict=True):
        if di == 0.0 or lo <= ui <= hi:
            continue
        k = ((lo if ui < lo else hi) - ui) / di
        k_min, k_max = min(k_min, k), max(k_max, k)
    return k_min + k_max
