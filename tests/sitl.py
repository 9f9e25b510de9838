"""Test access to a ``mintime sim`` vehicle process on free loopback ports.

The launcher is the product's own (``bridge.sitl_process``, which ``mintime demo`` uses),
so the tests start the vehicle exactly as a user's demo does.
"""

from __future__ import annotations

import math
import select
import subprocess
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as m

from bridge.px4_modes import HOLD, LAND, OFFBOARD, TAKEOFF  # the modes' one source
from bridge.sitl_process import SitlProcess, free_udp_port, start_sitl

Vehicle = SitlProcess


def start_vehicle(*extra: str, speedup: float = 10.0, gcs: bool = True,
                  timeout_s: float = 60.0) -> SitlProcess:
    """Start ``mintime sim`` for a test (GCS link on by default)."""
    return start_sitl(*extra, speedup=speedup, gcs=gcs, timeout_s=timeout_s)


def stop_client(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """End a client program that reads commands from stdin (MAVProxy): close its stdin
    (EOF makes it exit), then kill it if it has not within ``timeout_s``."""
    if proc.poll() is not None:
        return
    proc.stdin.close()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=timeout_s)


def read_until(stream, needle: str, timeout_s: float, lines: list[str] | None = None) -> bool:
    """Read a child's output line by line until one contains ``needle`` (bounded wait)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([stream], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        line = stream.readline()
        if not line:
            break
        if lines is not None:
            lines.append(line)
        if needle in line:
            return True
    return False




class Client:
    """A pymavlink GCS-like client (sysid 245, compid 190, as MAVSDK)."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245,
                                               source_component=190, dialect="common")
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        # udpin learns where the vehicle is from its first datagram, as any GCS does.
        assert self.conn.wait_heartbeat(timeout=20) is not None, "no heartbeat from vehicle"

    def close(self) -> None:
        self.conn.close()

    def wait(self, msg_type: str, timeout_s: float = 10.0, cond=lambda msg: True):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=msg_type, blocking=True,
                                       timeout=max(0.01, deadline - time.monotonic()))
            if msg is not None and cond(msg):
                return msg
        return None

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(self, cmd: int, *params: float, target=(1, 1), timeout_s: float = 3.0):
        p = list(params) + [math.nan] * (7 - len(params))
        self.conn.mav.command_long_send(target[0], target[1], cmd, 0, *p)
        return self.wait("COMMAND_ACK", timeout_s, lambda a: a.command == cmd)

    def setpoint(self, type_mask: int, frame: int = 1, pos=(0, 0, 0), vel=(0, 0, 0),
                 acc=(0, 0, 0), yaw=0.0, yaw_rate=0.0) -> None:
        self.conn.mav.set_position_target_local_ned_send(0, 1, 1, frame, type_mask, *pos, *vel,
                                                          *acc, yaw, yaw_rate)

    def mode(self, timeout_s: float = 5.0, want: int | None = None):
        hb = self.wait("HEARTBEAT", timeout_s,
                       lambda h: h.get_srcComponent() == 1 and (want is None
                                                                or h.custom_mode == want))
        return hb


def wait_ready(client: Client, timeout_s: float = 30.0) -> None:
    """Until the vehicle says it is ready to arm (SYS_STATUS pre-arm check)."""
    st = client.wait("SYS_STATUS", timeout_s,
                     lambda s: s.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK)
    assert st is not None, "vehicle never became ready to arm"


__all__ = ["HOLD", "LAND", "OFFBOARD", "TAKEOFF", "Client", "Vehicle", "free_udp_port",
           "read_until", "start_vehicle", "wait_ready"]
