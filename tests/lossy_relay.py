"""A lossy UDP link on loopback: drops a share of datagrams, delays the rest.

Sits between a companion and a vehicle: the vehicle sends to ``vehicle_side`` port,
the companion listens on ``companion_port`` and answers the relay, which forwards to
the vehicle. Seeded, so a run's losses repeat.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time


class LossyRelay(threading.Thread):
    def __init__(self, companion_port: int, drop: float = 0.2, max_delay_s: float = 0.05,
                 seed: int = 7) -> None:
        super().__init__(daemon=True)
        self.to_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_vehicle.bind(("127.0.0.1", 0))     # the vehicle sends here
        self.to_companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_companion.bind(("127.0.0.1", 0))   # the companion answers here
        self.companion = ("127.0.0.1", companion_port)
        self.vehicle: tuple[str, int] | None = None
        self.drop, self.max_delay_s = drop, max_delay_s
        self.rng = random.Random(seed)
        self.queue: list[tuple[float, int, socket.socket, bytes, tuple]] = []
        self.forwarded = self.dropped = 0
        self._n = 0
        self._halt = threading.Event()

    @property
    def vehicle_side_port(self) -> int:
        return self.to_vehicle.getsockname()[1]

    def _push(self, sock, data, dest) -> None:
        if self.rng.random() < self.drop:
            self.dropped += 1
            return
        self._n += 1
        heapq.heappush(self.queue, (time.monotonic() + self.rng.uniform(0, self.max_delay_s),
                                    self._n, sock, data, dest))

    def run(self) -> None:
        socks = [self.to_vehicle, self.to_companion]
        while not self._halt.is_set():
            timeout = 0.005
            if self.queue:
                timeout = max(0.0, min(timeout, self.queue[0][0] - time.monotonic()))
            ready, _, _ = select.select(socks, [], [], timeout)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.to_vehicle:       # from the vehicle, to the companion
                    self.vehicle = addr
                    self._push(self.to_companion, data, self.companion)
                elif self.vehicle is not None:  # from the companion, to the vehicle
                    self._push(self.to_vehicle, data, self.vehicle)
            now = time.monotonic()
            while self.queue and self.queue[0][0] <= now:
                _, _, sock, data, dest = heapq.heappop(self.queue)
                try:
                    sock.sendto(data, dest)
                    self.forwarded += 1
                except OSError:
                    pass

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)
        self.to_vehicle.close()
        self.to_companion.close()
