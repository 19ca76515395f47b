"""The MAVLink backend: the environment's vehicle as a lockstep SITL vehicle process, flown
over its instrumented API link as the ground station flies it (docs/design.md §9).

At the first reset the backend binds a port the OS picks, writes the episode's world as a
world file and starts ``python -m flightstack --world FILE --api-link instrumented --lockstep``
with the environment's ``--model-error`` and ``--sensor-noise`` through the one launcher
(flightstack/launch.py), on ports the OS picks, sending its API link to that port; it talks
to it with the ground station's client (groundstation/client.py). Each reset follows
groundstation/episode.py's protocol: SIM_SEED set to the episode's noise seed (the vehicle
seeds its sensors from it at every reset, so the episode draws the noise the in-process
backend draws), MAV_CMD_USER_1 to the start, ``PREFLIGHT_FRAMES`` frames answered with the
hover command, DO_SET_MODE OFFBOARD, arm; each step is one SET_ACTUATOR_CONTROL_TARGET
stamped with the waiting frame's time. The observation is the frame's onboard messages
(``observation_from_messages``, as deploy builds it), the state its ODOMETRY (float32 on the
wire), a crash the vehicle's ``CRASH:`` text.

A vehicle flies the world it was started with: a world reaches a vehicle only as the file
its command line names (docs/design.md §1), and the vehicle process has no message that
replaces it. So an episode in another world (another name or seed: a forest's training
episodes, every test-split episode) stops the vehicle by pid and starts a new one on the
new world's file; episodes in the same world (a task's training starts) fly one vehicle.

The frame the vehicle waits on is always answered by the backend's next message (the next
step, or the next reset's first preflight answer), so a vehicle is never left waiting: after
a crash (the vehicle frozen, disarmed) or the cap the next reset places it again directly.
The vehicle waits for its controller forever (``--lockstep-silence 0``): an agent that
pauses between steps (a gradient update) finds the vehicle where it left it.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import numpy as np

from flightstack.core import codec, modes
from flightstack.core.codec import mavlink
from flightstack.core.layout import ObservationLayout
from flightstack.core.scenario import Scenario
from flightstack.core.worldfile import save_world
from flightstack.launch import LaunchedVehicle, launch_vehicle
from groundstation.client import Frame, VehicleClient, VehicleError
from groundstation.episode import PREFLIGHT_FRAMES
from training.envs.backends import Observed
from training.envs.episodes import EpisodeStart

START_TIMEOUT_S = 60.0
"""A fresh vehicle must bind its links, and then send its first HEARTBEAT, within this."""
STOP_TIMEOUT_S = 5.0
"""SIGTERM, then SIGKILL after this."""
CRASH_TEXT = re.compile(r"CRASH: (?P<reason>.*?)(?: t=[-0-9.]+ s)?")
"""The vehicle's crash report: the airframe's reason, then the vehicle's clock, which runs on
across episodes and is dropped (the in-process backend's reason is the airframe's)."""


class MavlinkBackend:
    """A lockstep vehicle process over the instrumented API link (module docstring)."""

    def __init__(self, scenario: Scenario, layout: ObservationLayout):
        self._scenario = scenario
        self._layout = layout
        self._hover = np.full(4, scenario.nominal_params.hover_speed_rad_s)
        self._dir: tempfile.TemporaryDirectory | None = None
        self._vehicle: LaunchedVehicle | None = None
        self._client: VehicleClient | None = None
        self._world: tuple[str, int] | None = None
        self._frame: Frame | None = None
        self._crash = ""

    def reset(self, start: EpisodeStart) -> Observed:
        """The vehicle of the episode's world (started or restarted), its noise seeded,
        placed, the preflight frames answered, OFFBOARD, armed. ValueError when the vehicle
        refuses the start, RuntimeError when it cannot start or refuses a step."""
        if self._world != (start.world_name, start.world_seed):
            self._stop()
            self._start(start)
        client = self._client
        client.set_parameter("SIM_SEED", start.noise_seed, integer=True)
        if not self._accepted(codec.MAV_CMD_RESET, *start.start.reset_params()):
            raise ValueError(self._reason())
        for _ in range(PREFLIGHT_FRAMES):
            self._answer(self._hover)
        if not self._accepted(mavlink.MAV_CMD_DO_SET_MODE,
                              mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.MAIN_OFFBOARD):
            raise RuntimeError(f"the vehicle refused OFFBOARD: {self._reason()}")
        if not self._accepted(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0):
            raise RuntimeError(f"the vehicle refused arming: {self._reason()}")
        self._crash = ""
        return self._observed()

    def step(self, rotor_speed_rad_s: np.ndarray) -> Observed:
        """The motor command for the waiting frame; the next frame. RuntimeError when the
        vehicle leaves armed OFFBOARD without a crash (a failsafe the in-process backend does
        not fly)."""
        self._answer(rotor_speed_rad_s)
        frame = self._frame
        if frame.crash_text and not self._crash:
            self._crash = CRASH_TEXT.fullmatch(frame.crash_text).group("reason")
        flying = (frame.armed and modes.mode_from_custom(frame.custom_mode)[0]
                  == modes.MAIN_OFFBOARD)
        if frame.heartbeats and not (flying or self._crash):
            raise RuntimeError(f"the vehicle left armed OFFBOARD: {self._reason()}")
        return self._observed()

    def close(self) -> None:
        """Stop the vehicle by pid, close the link, remove the world file and the log."""
        self._stop()

    def _start(self, start: EpisodeStart) -> None:
        """Bind, start the vehicle on the episode's world, wait for its first frame."""
        self._dir = tempfile.TemporaryDirectory(prefix="mpcgps-env-")
        folder = Path(self._dir.name)
        world_path = save_world(start.world, folder / "world.json")
        s = self._scenario
        client = self._client = VehicleClient.bind(0)
        args = ["--world", str(world_path), "--model-error", s.model_error.name,
                "--sensor-noise", f"{s.sensor_noise!r}", "--api-link", "instrumented",
                "--lockstep", "--lockstep-silence", "0", "--no-tlog", "--gcs-remote-port", "0",
                "--api-remote-port", str(client.port)]
        try:
            self._vehicle = launch_vehicle(args, folder / "vehicle.log",
                                           timeout_s=START_TIMEOUT_S)
            client.wait_for_vehicle(START_TIMEOUT_S)
            self._frame = client.next_frame()
        except (RuntimeError, TimeoutError, VehicleError) as exc:
            self._stop()
            raise RuntimeError(f"backend 'mavlink': {exc}") from None
        self._world = (start.world_name, start.world_seed)

    def _stop(self) -> None:
        """Close the link, stop the vehicle by pid, remove its folder (idempotent)."""
        if self._client is not None:
            self._client.close()
        if self._vehicle is not None:
            self._vehicle.stop(STOP_TIMEOUT_S)
        if self._dir is not None:
            self._dir.cleanup()
        self._client = self._vehicle = self._dir = self._world = self._frame = None

    def _answer(self, rotor_speed_rad_s: np.ndarray) -> None:
        """Answer the waiting frame with rotor speeds; the next frame waits."""
        self._client.send_rotor_speeds(self._frame.time_usec, rotor_speed_rad_s)
        self._frame = self._client.next_frame()

    def _accepted(self, cmd: int, *params: float) -> bool:
        """The vehicle accepted the command."""
        return self._client.command(cmd, *params) == mavlink.MAV_RESULT_ACCEPTED

    def _reason(self) -> str:
        """The vehicle's latest text (why it refused)."""
        texts = self._client.recent_texts
        return texts[-1] if texts else "no reason given"

    def _observed(self) -> Observed:
        frame = self._frame
        return Observed(frame.o[:self._layout.size].copy(), frame.x.copy(), bool(self._crash),
                        self._crash)
