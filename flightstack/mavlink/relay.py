"""A fault-injecting UDP relay between a vehicle's link and its client, for tests and benchmarks.

The vehicle sends to the relay's ``vehicle_side`` port (give it as the vehicle's remote port);
the relay passes each datagram on to the client's port from its ``client_side`` socket, and
what the client answers back to the vehicle. With client port 0 the client is whoever sends to
``client_side`` (a client that binds a port the OS picks and speaks first, as deploy with
``--vehicle-port``); until then the vehicle's datagrams are dropped.

On the way each datagram may be dropped, duplicated, held back behind the next one
(reordered), delayed, or have one byte flipped (corrupted), at the rates of a ``Faults``, drawn
from one seeded generator per direction, so a run is repeatable in what it does to each
direction's n-th datagram, however the two directions interleave (not in when the kernel
delivers it).
"""

from __future__ import annotations

import heapq
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Faults:
    """What happens to each datagram, as probabilities (and a delay)."""

    drop: float = 0.0
    """Lost."""
    duplicate: float = 0.0
    """Delivered twice."""
    reorder: float = 0.0
    """Held back and delivered after the next datagram of the same direction."""
    corrupt: float = 0.0
    """One random byte flipped."""
    delay_s: float = 0.0
    """Added to every delivery."""
    jitter_s: float = 0.0
    """Uniform extra delay in [0, jitter_s)."""


@dataclass
class RelayCounts:
    """What the relay did, per direction and kind."""

    passed: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    by_direction: dict = field(default_factory=lambda: {"to_client": 0, "to_vehicle": 0})


class Relay:
    """Two loopback sockets and a thread passing datagrams between them (module docstring)."""

    def __init__(self, client_port: int, faults: Faults, seed: int = 0,
                 host: str = "127.0.0.1") -> None:
        self.faults = faults
        self.counts = RelayCounts()
        self._rngs = {direction: np.random.default_rng([seed, index])
                      for index, direction in enumerate(("to_client", "to_vehicle"))}
        self._client: tuple[str, int] | None = (host, client_port) if client_port else None
        self._vehicle: tuple[str, int] | None = None
        self._vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_side.bind((host, 0))
        self._client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._client_side.bind((host, 0))
        self._held: dict[str, tuple[socket.socket, tuple, bytes] | None] = {
            "to_client": None, "to_vehicle": None}
        self._queue: list[tuple[float, int, socket.socket, tuple, bytes]] = []
        self._order = 0
        self._running = True
        self._thread = threading.Thread(target=self._serve, daemon=True)

    @property
    def vehicle_side(self) -> int:
        """The port the vehicle sends its link to."""
        return self._vehicle_side.getsockname()[1]

    @property
    def client_side(self) -> int:
        """The port the client's datagrams to the vehicle go to."""
        return self._client_side.getsockname()[1]

    def __enter__(self) -> Relay:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._running = False
        self._thread.join(2.0)
        self._vehicle_side.close()
        self._client_side.close()

    def _serve(self) -> None:
        sockets = [self._vehicle_side, self._client_side]
        while self._running:
            wait = 0.05
            if self._queue:
                wait = max(0.0, min(wait, self._queue[0][0] - time.monotonic()))
            ready = select.select(sockets, [], [], wait)[0]
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self._vehicle_side:
                    self._vehicle = addr
                    if self._client is not None:
                        self._pass("to_client", self._client_side, self._client, data)
                    continue
                if self._client is None:
                    self._client = addr
                if self._vehicle is not None:
                    self._pass("to_vehicle", self._vehicle_side, self._vehicle, data)
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, out, to, data = heapq.heappop(self._queue)
                try:
                    out.sendto(data, to)
                except OSError:
                    pass

    def _pass(self, direction: str, out: socket.socket, to: tuple, data: bytes) -> None:
        """Apply the faults to one datagram and schedule what is left of it."""
        f, rng, counts = self.faults, self._rngs[direction], self.counts
        counts.by_direction[direction] += 1
        if rng.random() < f.drop:
            counts.dropped += 1
            return
        if rng.random() < f.corrupt and data:
            buf = bytearray(data)
            buf[int(rng.integers(len(buf)))] ^= 1 << int(rng.integers(8))
            data = bytes(buf)
            counts.corrupted += 1
        copies = 2 if rng.random() < f.duplicate else 1
        counts.duplicated += copies - 1
        held = self._held[direction]
        if held is None and rng.random() < f.reorder:
            self._held[direction] = (out, to, data)
            counts.reordered += 1
            return
        for _ in range(copies):
            self._schedule(rng, out, to, data)
        if held is not None:
            self._held[direction] = None
            self._schedule(rng, *held)
        counts.passed += 1

    def _schedule(self, rng: np.random.Generator, out: socket.socket, to: tuple,
                  data: bytes) -> None:
        """Queue one delivery after the delay and a jitter drawn from its direction's ``rng``."""
        delay = self.faults.delay_s + rng.random() * self.faults.jitter_s
        self._order += 1
        heapq.heappush(self._queue, (time.monotonic() + delay, self._order, out, to, data))
