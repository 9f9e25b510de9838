"""How the companion's link reaches the vehicle, and whose clock it keeps.

``VehicleLink`` talks MAVLink 2 through a *transport*: something that sends the frames
its ``mav`` encodes, hands back the frames that arrived (one datagram at a time, with
the arrival time), waits for input, and owns the clock the link's timeouts and the
vehicle-clock estimate count in. Two exist:

- ``PymavlinkTransport``: a pymavlink connection (``udpin:``, ``udpout:``, ``tcp:``,
  serial), on the wall clock (``time.monotonic``); datagrams on UDP are timed by the
  kernel's arrival stamp (SO_TIMESTAMPNS). What ``mintime fly`` and the demo use.
- ``tools.lockstep.LockstepTransport``: the vehicle in the same process, its frames in
  memory, and the clock *is* the vehicle's: ``wait`` steps the simulation instead of
  sleeping, so the companion's own computation costs no vehicle time. It lives in
  ``tools/`` because it joins ``sim`` and ``bridge``, which never import each other.

The flight code is the same over both; it reads time only through the link
(``VehicleLink.monotonic``, ``VehicleLink.time_ns``).
"""

from __future__ import annotations

import select
import socket
import struct
import sys
import time
from typing import Protocol

from planner.mavlink_dialect import import_mavutil, plan_ids_dialect

mavutil = import_mavutil()   # MAVLink 2, without the dialects nothing here reads


class Transport(Protocol):
    """What ``VehicleLink`` needs of a way to the vehicle."""

    #: pymavlink MAVLink object: ``mav.send(msg)`` encodes (sequence, signing) and sends
    mav: object
    #: True when the vehicle runs on its own against the wall clock (a UDP SITL, a real
    #: vehicle): the pace can fall behind, so the start-up check measures it. False in
    #: lockstep, where the vehicle only moves when the companion waits.
    paced: bool
    #: where the vehicle is, for messages (``udpin:127.0.0.1:14540``, ``lockstep``)
    url: str

    def monotonic(self) -> float:
        """The link's clock (s): what timeouts, arrival times and waits count in."""

    def time_ns(self) -> int:
        """The log's time stamp (ns since the Unix epoch) for something happening now."""

    def wait(self, timeout_s: float) -> None:
        """Return when input may be waiting, or after ``timeout_s`` of the link's clock."""

    def read(self) -> tuple[list, float] | None:
        """The messages of one datagram and their arrival (link clock, s); None if none."""

    def setup_signing(self, key: bytes) -> None:
        """Sign what ``mav`` sends with ``key``; accept unsigned heartbeats only."""

    def close(self) -> None:
        """Release the transport."""


class PymavlinkTransport:
    """A pymavlink connection on the wall clock."""

    paced = True

    def __init__(self, url: str, system_id: int, component_id: int) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=system_id,
                                               source_component=component_id,
                                               dialect="common", autoreconnect=False)
        # Parse with the one dialect (``planner.mavlink_dialect``: common plus the
        # mission protocol's extension fields and PX4's events), so MISSION_CURRENT
        # carries mission_id and EVENT is decoded.
        self.conn.mav = plan_ids_dialect().MAVLink(self.conn, srcSystem=system_id,
                                                   srcComponent=component_id)
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        self.url = url
        #: the kernel stamps datagrams on arrival (UDP on Linux); None: stamped when read
        self._timestamps = _enable_timestamps(self.conn)

    def monotonic(self) -> float:
        return time.monotonic()

    def time_ns(self) -> int:
        return time.time_ns()

    def wait(self, timeout_s: float) -> None:
        try:
            select.select([self.conn.fd], [], [], timeout_s)
        except (OSError, ValueError, TypeError):
            time.sleep(min(timeout_s, 0.01))  # no pollable descriptor on this kind

    def read(self) -> tuple[list, float] | None:
        """One datagram's messages and the kernel's arrival stamp of it.

        On UDP the arrival is the kernel's receive stamp (SO_TIMESTAMPNS), not the time
        Python got round to reading: a bridge that falls behind the vehicle's telemetry
        reads old messages, and stamped with the time of reading they would tell the
        vehicle clock (``VehicleClock``) that the vehicle is as far behind, and every
        setpoint would be indexed that late into the plan. Other link kinds (TCP, serial)
        are read through pymavlink, stamped when read."""
        conn = self.conn
        if self._timestamps is None:
            try:
                msg = conn.recv_match(blocking=False)
            except (OSError, ConnectionError):
                return None  # e.g. ICMP "refused" on udpout before the vehicle is up
            return None if msg is None else ([msg], time.monotonic())
        while True:
            try:
                data, ancillary, _flags, addr = conn.port.recvmsg(65535, _CMSG_SPACE)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:
                return None  # ICMP "refused" on udpout before the vehicle is up
            arrival = None
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(value) >= 16:
                    sec, nsec = _TIMESPEC.unpack_from(value)
                    # the kernel's stamp is CLOCK_REALTIME; the link's clock is monotonic
                    arrival = sec + nsec * 1e-9 - (time.time() - time.monotonic())
            if arrival is None:
                arrival = time.monotonic()
            if conn.udp_server:  # pymavlink's udpin answers whoever spoke (its write())
                conn.clients.add(addr)
                conn.clients_last_alive[addr] = time.time()
            try:
                msgs = conn.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - pymavlink raises bare errors on odd input
                msgs = []
            if msgs:
                return msgs, arrival

    def setup_signing(self, key: bytes) -> None:
        self.conn.setup_signing(key, sign_outgoing=True,
                                allow_unsigned_callback=lambda _m, msg_id: msg_id == 0)

    def close(self) -> None:
        self.conn.close()


#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS), which Python's socket module does not name
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")
_CMSG_SPACE = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0


def _enable_timestamps(conn) -> bool | None:
    """Ask the kernel to stamp each UDP datagram on arrival; None where it cannot."""
    if not sys.platform.startswith("linux") or not isinstance(conn, mavutil.mavudp) \
            or not _CMSG_SPACE:
        return None
    try:
        conn.port.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return None
    return True
