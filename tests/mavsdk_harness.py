"""MAVSDK-Python (``mavsdk_grpc`` with its bundled ``mavsdk_server``) against the real vehicle
process: the helpers the client tests share.

``mavsdk_drone`` starts ``mavsdk_server`` on the vehicle's API link and yields a connected
``System``; ``first`` and ``samples_for`` read telemetry streams with bounded waits (a timeout
fails the test, showing the last sample seen).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import subprocess
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import mavsdk_grpc  # noqa: E402
from mavsdk_grpc import System  # noqa: E402

from tests.vehicle_process import recv_until, stop_process, wait_heartbeat  # noqa: E402

HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
"""PX4 SITL's default home; the cylinder world starts at the local origin (0, 0)."""
MAVSDK_SERVER = Path(mavsdk_grpc.__file__).parent / "bin" / "mavsdk_server"
"""The mavsdk_server v4.0.5 binary shipped with mavsdk-grpc."""


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that nobody holds right now (for mavsdk_server's gRPC)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def vehicle_up(vehicle, timeout_s: float = 60.0) -> None:
    """Wait until the vehicle is up and its simulated clock runs (t >= 0.5 s).

    The first HEARTBEAT goes out before the first physics step, and numba compiles the step
    kernels on that step when its cache is stale; waiting for the clock keeps that compile
    out of the client's timeouts. Listens on the GCS link and releases its port again, so the
    client under test binds it (or the API port) alone.
    """
    conn = vehicle.gcs()
    try:
        wait_heartbeat(conn, timeout_s)
        running = recv_until(conn, lambda m: m.time_boot_ms >= 500, timeout_s,
                             types="GLOBAL_POSITION_INT")
        assert running is not None, f"simulated clock not running after {timeout_s} s"
    finally:
        conn.close()


# ---- MAVSDK-Python ---------------------------------------------------------------------------


async def first(stream, timeout_s: float, what: str, predicate=lambda sample: True):
    """The first sample of an MAVSDK telemetry stream satisfying predicate, within timeout_s.

    On timeout the AssertionError shows the last sample seen, so a stream that arrives but
    never satisfies the predicate is told apart from one that never arrives.
    """
    last = []

    async def _scan():
        async with contextlib.aclosing(stream) as samples:
            async for sample in samples:
                last[:] = [sample]
                if predicate(sample):
                    return sample
        raise AssertionError(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(_scan(), timeout_s)
    except TimeoutError:
        raise AssertionError(f"{what}: nothing within {timeout_s} s; last sample "
                             f"{last[0] if last else None}") from None


async def samples_for(stream, duration_s: float) -> list:
    """Every sample of a telemetry stream during duration_s of wall time."""
    out = []

    async def _collect():
        async with contextlib.aclosing(stream) as samples:
            async for sample in samples:
                out.append(sample)

    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(_collect(), duration_s)
    return out


@contextlib.asynccontextmanager
async def mavsdk_drone(vehicle, log_path: Path):
    """A System connected through a fresh mavsdk_server on the vehicle's API link.

    The server's output goes to log_path and is printed when the block fails.
    """
    grpc_port = free_tcp_port()
    with open(log_path, "wb") as out:
        server = subprocess.Popen(
            [str(MAVSDK_SERVER), "-p", str(grpc_port), f"udpin://0.0.0.0:{vehicle.api_port}"],
            stdout=out, stderr=subprocess.STDOUT)
    try:
        drone = System(mavsdk_server_address="localhost", port=grpc_port)
        # mavsdk_server opens its gRPC service only once it has found the autopilot.
        await asyncio.wait_for(drone.connect(), 20.0)
        await first(drone.core.connection_state(), 15.0, "connection_state",
                    lambda s: s.is_connected)
        yield drone
    except BaseException:
        print(log_path.read_text(errors="replace")[-4000:])
        raise
    finally:
        stop_process(server)
