"""Lockstep flights: the vehicle and the companion in one process, on the vehicle's clock.

The vehicle is the ``mintime sim`` one (``sim.mavlink.server.VehicleServer`` over a
``Simulation``), its API link a ``MemoryLink``; the companion is the bridge's own flight
code (``bridge.session.fly_session``) on a ``LockstepTransport``. They exchange real
MAVLink 2 bytes, the frames the UDP path carries (signed when a key is set), and
nothing else. The companion's clock is the vehicle's: when the bridge waits for a
message or a timeout, the simulation steps (in batches of ``MAX_BATCH_S`` of vehicle
time, as the UDP vehicle steps between two input polls) until a datagram is out or the
wait is over. So:

- the companion's computation (planning, logging, analysing what arrived) costs no
  vehicle time: a lockstep flight is what a companion infinitely fast beside the
  vehicle would fly, whatever this machine's speed or load;
- a flight repeats exactly: the same mission, seed and options give the same messages
  (their log times are ``EPOCH_US`` plus vehicle time) and the same analysis;
- it runs as fast as the CPU goes: no pacing, no sleeping.

This module joins ``sim`` and ``bridge``, which never import each other: ``tools/`` is
the only package besides the tests that imports both.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

from pymavlink.dialects.v20 import common as mavlink2

from planner.geodetic import Home
from planner.mavlink_dialect import plan_ids_dialect
from sim.mavlink.memory_link import MemoryLink
from sim.mavlink.server import COMPONENT_ID, MAX_BATCH_S, SYSTEM_ID, ServerConfig, VehicleServer
from sim.simulation import SimConfig, Simulation

#: The Unix time at vehicle time 0 in a lockstep flight (2026-01-01T00:00:00Z): its
#: SYSTEM_TIME and its log's message times, fixed so that two runs are the same.
EPOCH_US = 1_767_225_600_000_000


class VehicleTimeLimit(RuntimeError):
    """The flight ran past its vehicle-time limit (``LockstepVehicle.time_limit_s``)."""


class LockstepVehicle:
    """The simulated vehicle, served on an in-memory API link and stepped on demand."""

    def __init__(self, profile: str = "mocap", seed: int = 0,
                 params: Iterable[tuple[str, float]] = (),
                 wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 gust_std_m_s: float = 0.0, airframe: str = "iris",
                 signing_key: bytes | None = None, home: Home | None = None,
                 time_limit_s: float | None = None) -> None:
        """ValueError on a bad option or a parameter the vehicle refuses. Past
        ``time_limit_s`` of vehicle time, ``advance`` raises VehicleTimeLimit."""
        self.time_limit_s = time_limit_s
        #: what the flight's log records of this vehicle (``describe``)
        self._options = {"profile": profile, "seed": seed, "airframe": airframe,
                         "wind_ned_m_s": ",".join(f"{c:g}" for c in wind_ned_m_s),
                         "gust_std_m_s": gust_std_m_s,
                         "params": ",".join(f"{n}={v:g}" for n, v in params)}
        self.sim = Simulation(SimConfig(airframe=airframe, sensor_profile=profile, seed=seed,
                                        wind_ned_m_s=tuple(wind_ned_m_s),
                                        gust_std_m_s=gust_std_m_s))
        self.api = MemoryLink("api", SYSTEM_ID, COMPONENT_ID, signing_key)
        self.server = VehicleServer(self.sim, ServerConfig(
            home=home or Home(), signing_key=signing_key, gcs=False, unix_epoch_us=EPOCH_US),
            links=[self.api])
        for name, value in params:
            refused = self.server.params.set(name, value)
            if refused:
                raise ValueError(f"parameter {name}={value:g}: {refused}")
        rate = self.sim.config.physics_rate_hz
        self._rate = rate
        self._batch = max(1, round(MAX_BATCH_S * rate))

    @property
    def t_s(self) -> float:
        """Vehicle time (s)."""
        return self.sim.t_s

    def describe(self) -> dict:
        """The options this vehicle was built with, for the log's metadata: with the
        plan, what flies the same flight again."""
        return {"lockstep": True, **self._options}

    def advance(self, timeout_s: float) -> None:
        """Handle the input delivered so far; then step until a datagram is out or
        ``timeout_s`` of vehicle time (at least one tick) has passed."""
        server, api, sim = self.server, self.api, self.sim
        if self.time_limit_s is not None and sim.t_s > self.time_limit_s:
            raise VehicleTimeLimit(f"still flying after the vehicle-time limit of "
                                   f"{self.time_limit_s:g} s")
        server.poll()
        if api.outbox:
            return
        end_tick = sim.tick + max(1, math.ceil(timeout_s * self._rate - 1e-9))
        batch, step = self._batch, server.step
        while sim.tick < end_tick:
            for _ in range(min(batch, end_tick - sim.tick)):
                step()
            server.poll()
            if api.outbox:
                return

    def close(self) -> None:
        self.server.close()


class _ToVehicle:
    """The file pymavlink's encoder writes to: each write is one datagram delivered."""

    def __init__(self, link: MemoryLink) -> None:
        self._deliver = link.deliver

    def write(self, data: bytes) -> None:
        self._deliver(data)


class LockstepTransport:
    """``bridge.transport.Transport`` to a ``LockstepVehicle``: its clock is the
    vehicle's, and a wait steps the vehicle."""

    paced = False
    url = "lockstep"

    def __init__(self, vehicle: LockstepVehicle, system_id: int = 1,
                 component_id: int = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER) -> None:
        self.vehicle = vehicle
        self.mav = plan_ids_dialect().MAVLink(_ToVehicle(vehicle.api), srcSystem=system_id,
                                              srcComponent=component_id)
        self.mav.robust_parsing = True
        self._outbox = vehicle.api.outbox
        self._sim = vehicle.sim

    def monotonic(self) -> float:
        return self._sim.t_s

    def time_ns(self) -> int:
        return EPOCH_US * 1000 + self._sim.time_us * 1000

    def wait(self, timeout_s: float) -> None:
        self.vehicle.advance(timeout_s)

    def read(self) -> tuple[list, float] | None:
        outbox = self._outbox
        while outbox:
            try:
                msgs = self.mav.parse_buffer(outbox.popleft()) or []
            except Exception:  # noqa: BLE001 - pymavlink raises bare errors on odd input
                msgs = []
            if msgs:
                return msgs, self._sim.t_s
        return None

    def setup_signing(self, key: bytes) -> None:
        signing = self.mav.signing
        signing.secret_key = key
        signing.sign_outgoing = True
        signing.link_id = 0
        signing.allow_unsigned_callback = lambda _m, msg_id: msg_id == 0
        signing.timestamp = int((time.time() - 1420070400) * 100_000)

    def close(self) -> None:
        self.vehicle.close()


def fly_lockstep(trajectory, log_path, vehicle: LockstepVehicle, config=None,
                 mission_name: str = "", mission_source: str = "", mission_text: str = "",
                 extra_metadata: dict | None = None, argv: list[str] | None = None,
                 signing_key: bytes | None = None, prepare=None, live=None):
    """``bridge.session.fly_session`` of ``trajectory`` on ``vehicle`` in lockstep: the
    ``SessionResult``; the log's metadata carries ``vehicle.describe()``. Raises what
    the vehicle raises (VehicleTimeLimit). With ``trajectory`` None, ``prepare(link)``
    makes the plan once the vehicle is found (``bridge.vehicle_mission``). ``live``: a
    ``bridge.live_view.LiveView`` the flight is served to (the caller closes it)."""
    from bridge.fly_config import FlyConfig
    from bridge.session import fly_session

    return fly_session(trajectory, "lockstep", log_path, config or FlyConfig(), mission_name,
                       mission_source, mission_text, signing_key=signing_key, argv=argv,
                       extra_metadata={**vehicle.describe(), **(extra_metadata or {})},
                       transport=LockstepTransport(vehicle), prepare=prepare, live=live)

