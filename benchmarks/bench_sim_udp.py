"""Benchmark ``mintime sim`` over UDP: the highest ``--speedup`` at which it serves a client.

Usage (from the repo root; run by hand, outside the test suite)::

    python benchmarks/bench_sim_udp.py                      # search, then 3 confirmation runs
    python benchmarks/bench_sim_udp.py --runs 5 --max-speedup 100
    python benchmarks/bench_sim_udp.py --speedups 30,50     # just these trials
    python benchmarks/bench_sim.py --udp                    # the same, after the headless case

What it measures: the real vehicle process, started as ``tests/sitl.py``
starts it (``python -m tools.cli sim --quiet --speedup X --api-port 0 --api-remote-port
P --no-gcs`` from the repo root, P the client's own loopback port, never a PX4 default
port), serving one streaming client on its API link with every telemetry stream at its
default rate. The client does what an offboard program does: it waits for a heartbeat,
sends a GCS heartbeat (and one per wall second from then on), waits for the pre-arm bit,
arms, takes off, streams SET_POSITION_TARGET_LOCAL_NED (a position hold at the take-off
height) and switches to OFFBOARD; then, hovering in OFFBOARD, it counts every datagram
the vehicle sends over a measurement window.

A speedup *holds* if, over the window,

* every stream whose default API-link rate (``sim/mavlink/telemetry.py`` STREAMS) is
  at least 1 Hz arrives within 5 % of that rate, in simulated time;
* the simulation keeps pace with the wall clock: simulated span / wall span is at
  least 0.95 × the requested speedup (the server slips its clock when it cannot keep
  up, ``lag_s`` in ``sim/mavlink/server.py``; its telemetry is scheduled on the
  simulation clock, so rates alone would not show it);
* the vehicle stays in OFFBOARD (every heartbeat in the window says so).

Choices:

* Rates are counted with a plain socket, not pymavlink: the message id is read from each
  MAVLink 2 header (bytes 7..9) and counted; the server packs several frames back to back
  into one datagram, as PX4 does, so each datagram is walked frame by frame. pymavlink
  (``mavutil``) does the handshake and decodes the few messages the set-up waits for.
  The client is Python too, so it must not be the bottleneck: its socket gets a 4 MB
  receive buffer, and each line reports the client's CPU share, the datagrams the
  kernel dropped on the client's socket (``/proc/net/udp``) and the CPU share of
  everything else on the machine (``other_cpu_share``, from ``/proc/stat``) over the
  window, so a client-bound or contended result shows as such.
* The client blocks in ``select`` between reads, as MAVSDK and pymavlink do, so every
  burst of telemetry wakes it; the vehicle pays for that wake-up inside ``sendto``.
  ``--client-poll-ms`` makes it sleep and poll instead, to see the vehicle's cost
  without it.
* Simulated time comes from the messages themselves: the latest ATTITUDE
  ``time_boot_ms`` or HIGHRES_IMU ``time_usec`` stamps every frame that follows it
  (at most 20 ms of simulated time stale). A stream's rate is (n - 1) / (simulated
  time of its last - of its first message), free of the off-by-one of n / window.
* The window ends once it spans at least ``MIN_WINDOW_SIM_S`` (20 s) of simulated time
  and ``MIN_WINDOW_WALL_S`` (4 s) of wall time (so the CPU counters, 10 ms ticks, are
  precise), or after ``MAX_WINDOW_WALL_S`` (15 s) of wall time, whichever comes first.
* Client pacing: setpoints go out at ``--setpoint-hz`` (default 20) per *simulated*
  second, paced on the vehicle's own clock as its telemetry reports it (one whenever
  that clock has advanced 50 ms), i.e. about 20 × speedup per wall second. A fixed
  wall rate cannot work: COM_OF_LOSS_T is 1 s of simulated time, 10 ms of wall time at
  100×, and a vehicle that loses its setpoint stream leaves OFFBOARD; pacing on the
  requested speedup instead would load a vehicle that has fallen behind with more
  setpoints per simulated second than one that keeps up. The setpoints are
  pre-encoded, so the stream costs the client almost nothing; the vehicle parses and
  applies each one, and that cost is part of what is measured.
* CPU: the vehicle process's utime + stime (``/proc/<pid>/stat``) over the window,
  reported per simulated second (``cpu_ms_per_sim_s``) and per message the client
  received (``cpu_us_per_message``: all of the vehicle's work, simulation included,
  divided by the messages it sent). ``marginal_cpu_us_per_message`` subtracts the bare
  simulation's cost (``headless_cpu_ms_per_sim_s``, measured in-process once per run as
  benchmarks/bench_sim.py's headless case does) first: what serving costs per message,
  setpoint input and the server loop included. ``cpu_bound_speedup_est`` = 1000 /
  ``cpu_ms_per_sim_s``, the speedup one free core would sustain at that cost; the cost
  per simulated second falls as the speedup rises (more ticks per loop iteration), so
  the estimate is best near saturation.

Search: speedups from ``DEFAULT_LADDER`` up to ``--max-speedup``, one run each,
stopping at the first that fails twice in a row (one retry, two if the failure was
``contended``: the rest of the machine left the vehicle less than a whole CPU);
then one geometric midpoint between the best holding and the first failing speedup;
then ``runs`` confirmation runs at the best (medians reported; it is confirmed if at
least half hold, else the next lower holding speedup is confirmed instead). Output: one
JSON line per trial (``case`` "udp"), one per confirmation (``phase`` "confirm", the
medians) and a summary (``case`` "udp_summary"). Figures are from a shared, noisy
machine: read ``other_cpu_share`` before believing a failure.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import select
import socket
import statistics
import sys
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from benchmarks.hover import TAKEOFF_ALT_M, airborne  # noqa: E402
from bridge.px4_modes import HOLD, OFFBOARD  # noqa: E402
from bridge.sitl_process import SitlProcess, start_sitl  # noqa: E402
from sim.mavlink.telemetry import STREAMS  # noqa: E402

TARGET_SPEEDUP = 50.0
RATE_TOLERANCE = 0.05          # each stream within 5 % of its default rate
PACE_TOLERANCE = 0.95          # simulated / wall >= 0.95 x speedup
MIN_CHECKED_HZ = 1.0           # streams slower than this are reported, not judged
MIN_WINDOW_SIM_S = 20.0
MIN_WINDOW_WALL_S = 4.0
MAX_WINDOW_WALL_S = 15.0
WARMUP_SIM_S = 2.0             # in OFFBOARD before the window opens
DEFAULT_SETPOINT_HZ = 20.0     # per simulated second
SETUP_TIMEOUT_S = 60.0         # wall seconds for start-up, arming, take-off, OFFBOARD
DEFAULT_LADDER = (5, 10, 20, 30, 40, 50, 60, 75, 100, 125, 150, 200, 300)
DEFAULT_MAX_SPEEDUP = 300.0
RCVBUF_BYTES = 4 << 20

POSITION_ONLY_MASK = 2552      # position + yaw, as MAVSDK's set_position_ned
CLK_TCK = os.sysconf("SC_CLK_TCK")

#: streams the client expects on the API link: msgid -> default Hz
DEFAULT_HZ = {mid: api_hz for mid, (_b, api_hz, _g) in STREAMS.items() if api_hz > 0}
ID_ATTITUDE, ID_HIGHRES_IMU, ID_HEARTBEAT = (m.MAVLINK_MSG_ID_ATTITUDE,
                                             m.MAVLINK_MSG_ID_HIGHRES_IMU,
                                             m.MAVLINK_MSG_ID_HEARTBEAT)


def _name(mid: int) -> str:
    cls = m.mavlink_map.get(mid)
    return cls.msgname if cls is not None else str(mid)


# -- the vehicle process ------------------------------------------------------------------


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, in seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _system_busy_s() -> float:
    """CPU seconds all CPUs spent busy since boot (``/proc/stat``: all but idle, iowait)."""
    with open("/proc/stat") as f:
        ticks = [int(x) for x in f.readline().split()[1:9]]
    return (sum(ticks) - ticks[3] - ticks[4]) / CLK_TCK


def _socket_drops(port: int) -> int | None:
    """Datagrams the kernel dropped for our socket on 127.0.0.1:port (``/proc/net/udp``)."""
    local = f"0100007F:{port:04X}"
    try:
        with open("/proc/net/udp") as f:
            for line in f:
                fields = line.split()
                if len(fields) > 12 and fields[1] == local:
                    return int(fields[-1])
    except (OSError, ValueError):
        pass
    return None


def _start_vehicle(speedup: float, client_port: int,
                   python_args: tuple[str, ...] = ()) -> SitlProcess:
    """``mintime sim`` through the product's launcher (``bridge.sitl_process``), sending
    to the client's port (the client binds it first, so there is no race for it), with
    PX4's own 1 s ``COM_OF_LOSS_T``: the client streams without pause."""
    return start_sitl("--param", "COM_OF_LOSS_T=1", speedup=speedup,
                      api_client_port=client_port, python_args=python_args)


def _stop_vehicle(vehicle: SitlProcess) -> str:
    """Stop the vehicle; returns the last line it printed."""
    lines = [ln for ln in vehicle.stop().splitlines() if ln.strip()]
    return lines[-1].strip() if lines else ""


# -- the client ----------------------------------------------------------------------------


class _Timeout(RuntimeError):
    pass


class StreamingClient:
    """An offboard client on a raw socket: counts datagrams, decodes only what it waits for."""

    def __init__(self, setpoint_hz: float, poll_ms: float = 0.0) -> None:
        self.poll_s = poll_ms / 1e3
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=245,
                                               source_component=190, dialect="common")
        self.sock: socket.socket = self.conn.port
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        self.port = self.sock.getsockname()[1]
        self.vehicle: tuple[str, int] | None = None
        self.parser = m.MAVLink(None)
        self.parser.robust_parsing = True
        self._sp_period_us = round(1e6 / setpoint_hz)
        self.streaming = False
        self._setpoints = self._encode_setpoints()
        self._sp_i = 0
        self._next_sp_us = 0
        self._next_hb = 0.0
        self.setpoints_sent = 0
        self.late_setpoints = 0
        # What the set-up waits for, from decoded messages.
        self.clock_us = -1          # simulated time of the latest ATTITUDE / HIGHRES_IMU
        self.custom_mode = -1
        self.armed = False
        self.prearm = False
        self.z_m = math.nan
        self.acks: dict[int, int] = {}
        # Window statistics: msgid -> [count, first clock_us, last clock_us]
        self.counting = False
        self.stats: dict[int, list[int]] = {}
        self.datagrams = 0
        self.frames = 0
        self.not_mavlink2 = 0
        self.non_offboard_heartbeats = 0

    def close(self) -> None:
        self.conn.close()

    def _encode_setpoints(self) -> list[bytes]:
        enc = m.MAVLink(None, srcSystem=245, srcComponent=190)
        frames = []
        for seq in range(256):
            enc.seq = seq
            msg = m.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, m.MAV_FRAME_LOCAL_NED, POSITION_ONLY_MASK, 0.0, 0.0, -TAKEOFF_ALT_M,
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            frames.append(bytes(msg.pack(enc)))
        return frames

    # -- sending --------------------------------------------------------------------------

    def _send_raw(self, buf: bytes) -> None:
        with contextlib.suppress(OSError):  # e.g. ECONNREFUSED once the vehicle is gone
            self.sock.sendto(buf, self.vehicle)

    def heartbeat(self) -> None:
        self._send_raw(self.conn.mav.heartbeat_encode(
            m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(self.conn.mav))
        self.conn.mav.seq = (self.conn.mav.seq + 1) % 256

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [math.nan] * (7 - len(params))  # NaN: unset, as PX4 reads it
        self.acks.pop(cmd, None)
        self._send_raw(self.conn.mav.command_long_encode(1, 1, cmd, 0, *p).pack(self.conn.mav))
        self.conn.mav.seq = (self.conn.mav.seq + 1) % 256

    def _timers(self, now: float) -> None:
        if now >= self._next_hb:
            self.heartbeat()
            self._next_hb = now + 1.0
        # Setpoints paced on the vehicle's clock, as read from its telemetry.
        if self.streaming and self.clock_us >= self._next_sp_us:
            self._send_raw(self._setpoints[self._sp_i])
            self._sp_i = (self._sp_i + 1) & 0xFF
            self.setpoints_sent += 1
            if self.clock_us - self._next_sp_us > 1_000_000:  # far behind: start afresh
                self.late_setpoints += 1
                self._next_sp_us = self.clock_us + self._sp_period_us
            else:  # one per pass: a clock that jumped is caught up without a burst
                self._next_sp_us += self._sp_period_us

    # -- receiving ------------------------------------------------------------------------

    _DECODE = frozenset((m.MAVLINK_MSG_ID_HEARTBEAT, m.MAVLINK_MSG_ID_SYS_STATUS,
                         m.MAVLINK_MSG_ID_COMMAND_ACK, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED))

    def _decode(self, data: bytes) -> None:
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a frame we cannot decode is only not waited on
            return
        for msg in msgs:
            mid = msg.get_msgId()
            if mid == m.MAVLINK_MSG_ID_HEARTBEAT:
                self.custom_mode = msg.custom_mode
                self.armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
            elif mid == m.MAVLINK_MSG_ID_SYS_STATUS:
                self.prearm = bool(msg.onboard_control_sensors_health
                                   & m.MAV_SYS_STATUS_PREARM_CHECK)
            elif mid == m.MAVLINK_MSG_ID_COMMAND_ACK:
                self.acks[msg.command] = msg.result
            elif mid == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                self.z_m = msg.z

    def _drain(self, limit: int = 64) -> None:
        """Read what is waiting (bounded, so setpoints are never starved).

        The server packs the frames of one tick into a datagram, as PX4 does: each
        datagram is walked frame by frame.
        """
        recv = self.sock.recv
        stats = self.stats
        counting = self.counting
        decode = self._DECODE
        for _ in range(limit):
            try:
                data = recv(65535)
            except BlockingIOError:
                return
            except OSError:
                continue  # ICMP error from an earlier send
            if counting:
                self.datagrams += 1
            off, size = 0, len(data)
            while off + 12 <= size and data[off] == 0xFD:
                plen = data[off + 1]
                end = off + 12 + plen + (13 if data[off + 2] & 1 else 0)  # 1: signed
                mid = data[off + 7] | data[off + 8] << 8 | data[off + 9] << 16
                pay = off + 10
                if mid == ID_ATTITUDE:
                    self.clock_us = 1000 * int.from_bytes(data[pay:pay + min(4, plen)], "little")
                elif mid == ID_HIGHRES_IMU:
                    self.clock_us = int.from_bytes(data[pay:pay + min(8, plen)], "little")
                if counting:
                    self.frames += 1
                    st = stats.get(mid)
                    if st is None:
                        stats[mid] = [1, self.clock_us, self.clock_us]
                    else:
                        st[0] += 1
                        st[2] = self.clock_us
                    if mid == ID_HEARTBEAT and int.from_bytes(
                            data[pay:pay + min(4, plen)], "little") != OFFBOARD:
                        self.non_offboard_heartbeats += 1
                elif mid in decode:
                    self._decode(data[off:end])
                off = end
            if off != size:
                self.not_mavlink2 += 1  # not MAVLink 2, or a frame cut short

    def pump(self, until, timeout_s: float, what: str) -> None:
        """Serve (timers, input) until ``until()`` is true; raise _Timeout after timeout_s."""
        deadline = time.monotonic() + timeout_s
        self.sock.setblocking(False)
        while True:
            self._drain()
            now = time.monotonic()
            self._timers(now)
            if until():
                return
            if now > deadline:
                raise _Timeout(f"timed out waiting for {what}")
            wait = self._next_hb - now
            if self.poll_s > 0:      # a polling client: the vehicle's sends wake nobody
                time.sleep(self.poll_s)
            elif wait > 0:           # a blocking client, as MAVSDK and pymavlink are
                select.select([self.sock], [], [], min(wait, 0.05))

    # -- the flight -------------------------------------------------------------------------

    def connect(self, vehicle_port: int, timeout_s: float) -> None:
        self.vehicle = ("127.0.0.1", vehicle_port)
        if self.conn.wait_heartbeat(timeout=timeout_s) is None:
            raise _Timeout("no heartbeat from the vehicle")
        self.heartbeat()
        self._next_hb = time.monotonic() + 1.0

    def _command_until(self, cmd: int, params: tuple[float, ...], deadline: float) -> None:
        for _ in range(20):
            self.command(cmd, *params)
            with contextlib.suppress(_Timeout):
                self.pump(lambda: cmd in self.acks, 1.0, f"ack of command {cmd}")
            if self.acks.get(cmd) == m.MAV_RESULT_ACCEPTED:
                return
            if time.monotonic() > deadline:
                break
            time.sleep(0.05)
        raise _Timeout(f"command {cmd} not accepted: result {self.acks.get(cmd)}")

    def fly_to_offboard(self, timeout_s: float) -> None:
        """Arm, take off, start the setpoint stream, enter OFFBOARD, settle."""
        deadline = time.monotonic() + timeout_s

        def left() -> float:
            return max(0.1, deadline - time.monotonic())

        self.pump(lambda: self.prearm, left(), "the pre-arm bit")
        self._command_until(m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), deadline)
        self._command_until(m.MAV_CMD_NAV_TAKEOFF, (), deadline)
        self.pump(lambda: self.armed and self.custom_mode == HOLD
                  and self.z_m < -(TAKEOFF_ALT_M - 0.3), left(), "take-off to HOLD")
        self.streaming = True
        self._next_sp_us = self.clock_us
        sim0 = self.clock_us
        self.pump(lambda: self.clock_us - sim0 > 200_000, left(), "setpoints in force")
        self._command_until(m.MAV_CMD_DO_SET_MODE, (float(1 | 128), 6.0, 0.0), deadline)
        self.pump(lambda: self.custom_mode == OFFBOARD, left(), "OFFBOARD")
        sim0, wall0 = self.clock_us, time.monotonic()
        self.pump(lambda: self.clock_us - sim0 >= WARMUP_SIM_S * 1e6
                  and time.monotonic() - wall0 >= 0.3, left(), "warm-up")

    def measure(self, pid: int) -> dict:
        """Count every datagram over the window; the vehicle's CPU over the same wall span."""
        self.stats.clear()
        self.datagrams = self.frames = self.not_mavlink2 = self.non_offboard_heartbeats = 0
        self._drain(100_000)  # start from an empty socket
        rcv0 = _socket_drops(self.port)
        sent0, late0 = self.setpoints_sent, self.late_setpoints
        cpu0, own0, busy0 = _cpu_s(pid), time.process_time(), _system_busy_s()
        wall0, sim0 = time.monotonic(), self.clock_us
        self.counting = True

        def done() -> bool:
            wall = time.monotonic() - wall0
            return wall >= MAX_WINDOW_WALL_S or (
                wall >= MIN_WINDOW_WALL_S and self.clock_us - sim0 >= MIN_WINDOW_SIM_S * 1e6)

        try:
            self.pump(done, MAX_WINDOW_WALL_S + 5.0, "the window")
        finally:
            self.counting = False
        wall1, sim1 = time.monotonic(), self.clock_us
        cpu1, own1, busy1 = _cpu_s(pid), time.process_time(), _system_busy_s()
        rcv1 = _socket_drops(self.port)
        wall_s, sim_s = wall1 - wall0, (sim1 - sim0) / 1e6
        return {"wall_s": wall_s, "sim_s": sim_s, "vehicle_cpu_s": cpu1 - cpu0,
                "client_cpu_s": own1 - own0, "system_busy_s": busy1 - busy0,
                "stats": {k: list(v) for k, v in self.stats.items()},
                "datagrams": self.datagrams, "frames": self.frames,
                "not_mavlink2": self.not_mavlink2,
                "non_offboard_heartbeats": self.non_offboard_heartbeats,
                "socket_drops": None if rcv0 is None or rcv1 is None else rcv1 - rcv0,
                "setpoints": self.setpoints_sent - sent0,
                "late_setpoints": self.late_setpoints - late0}


# -- one trial ---------------------------------------------------------------------------


def _judge(speedup: float, raw: dict, headless_ms: float | None = None) -> dict:
    sim_s, wall_s = raw["sim_s"], raw["wall_s"]
    rates, errors = {}, {}
    for mid, hz in sorted(DEFAULT_HZ.items(), key=lambda kv: -kv[1]):
        count, first_us, last_us = raw["stats"].get(mid, (0, 0, 0))
        span = (last_us - first_us) / 1e6
        rate = (count - 1) / span if count >= 2 and span > 0 else 0.0
        rates[_name(mid)] = round(rate, 3)
        errors[_name(mid)] = (100.0 * abs(rate - hz) / hz, hz)
    checked = {k: e for k, (e, hz) in errors.items() if hz >= MIN_CHECKED_HZ}
    worst = max(checked, key=checked.get)
    sim_per_wall = sim_s / wall_s if wall_s > 0 else 0.0
    messages = raw["frames"]
    cpu = raw["vehicle_cpu_s"]
    rates_ok = all(e <= 100 * RATE_TOLERANCE for e in checked.values())
    pace_ok = sim_per_wall >= PACE_TOLERANCE * speedup
    offboard_ok = raw["non_offboard_heartbeats"] == 0
    return {
        "holds": bool(rates_ok and pace_ok and offboard_ok),
        "sim_per_wall": round(sim_per_wall, 2),
        "pace_ratio": round(sim_per_wall / speedup, 3),
        "cpu_ms_per_sim_s": round(1e3 * cpu / sim_s, 2) if sim_s > 0 else None,
        "cpu_us_per_message": round(1e6 * cpu / messages, 1) if messages else None,
        "marginal_cpu_us_per_message": None if headless_ms is None or not messages else
        round(1e3 * (1e3 * cpu - headless_ms * sim_s) / messages, 1),
        "messages_per_wall_s": round(messages / wall_s, 1) if wall_s > 0 else 0.0,
        "messages_per_sim_s": round(messages / sim_s, 1) if sim_s > 0 else 0.0,
        "messages_per_datagram": round(messages / raw["datagrams"], 2) if raw["datagrams"]
        else None,
        "not_mavlink2_datagrams": raw["not_mavlink2"],
        "worst_stream_error_pct": round(checked[worst], 2),
        "worst_stream": worst,
        "rates_ok": rates_ok, "pace_ok": pace_ok, "offboard_held": offboard_ok,
        "cpu_bound_speedup_est": round(sim_s / cpu, 1) if cpu > 0 and sim_s > 0 else None,
        "vehicle_cpu_share": round(cpu / wall_s, 3) if wall_s > 0 else None,
        "client_cpu_share": round(raw["client_cpu_s"] / wall_s, 3) if wall_s > 0 else None,
        "other_cpu_share": round(max(0.0, raw["system_busy_s"] - cpu - raw["client_cpu_s"])
                                 / wall_s, 3) if wall_s > 0 else None,
        "cpus": os.cpu_count(),
        # Contended: the others left the vehicle less than one whole CPU.
        "contended": wall_s > 0 and (raw["system_busy_s"] - cpu) / wall_s
        > (os.cpu_count() or 1) - 1 - 0.1,
        "client_socket_drops": raw["socket_drops"],
        "window_sim_s": round(sim_s, 2), "window_wall_s": round(wall_s, 2),
        "setpoints_per_sim_s": round(raw["setpoints"] / sim_s, 1) if sim_s > 0 else 0.0,
        "late_setpoints": raw["late_setpoints"],
        "rates_hz": rates,
    }


def headless_cpu_ms_per_sim_s(seconds: float = 20.0, repeats: int = 3) -> float:
    """CPU per simulated second of the bare simulation hovering (no server), in-process.

    The baseline that ``marginal_cpu_us_per_message`` subtracts: as benchmarks/bench_sim.py's
    headless case, the mocap profile hovering in HOLD after take-off.
    """
    sim = airborne("mocap", seed=0)
    costs = []
    for _ in range(repeats):
        t0 = time.process_time()
        sim.run_for(seconds)
        costs.append(1e3 * (time.process_time() - t0) / seconds)
    return statistics.median(costs)


def trial(speedup: float, setpoint_hz: float = DEFAULT_SETPOINT_HZ,
          python_args: tuple[str, ...] = (), headless_ms: float | None = None,
          client_poll_ms: float = 0.0) -> dict:
    """One vehicle process at ``speedup``, one streaming client, one measurement window.

    ``python_args`` go to the vehicle's interpreter before ``-m tools.cli`` (e.g.
    ``("-m", "cProfile", "-o", "/tmp/vehicle.prof")`` to profile it).
    """
    client = StreamingClient(setpoint_hz, client_poll_ms)
    out = {"case": "udp", "speedup": speedup}
    vehicle = None
    t0 = time.monotonic()
    try:
        vehicle = _start_vehicle(speedup, client.port, python_args)
        client.connect(vehicle.api_port, 30.0)
        client.fly_to_offboard(SETUP_TIMEOUT_S)
        out.update(_judge(speedup, client.measure(vehicle.proc.pid), headless_ms))
    except (_Timeout, RuntimeError, OSError) as exc:
        out.update(holds=False, error=str(exc))
    finally:
        client.close()
        if vehicle is not None:
            out["vehicle_exit"] = _stop_vehicle(vehicle)
        out["trial_wall_s"] = round(time.monotonic() - t0, 1)
    return out


# -- the search ----------------------------------------------------------------------------


def _median(values):
    values = [v for v in values if v is not None]
    return round(statistics.median(values), 3) if values else None


def _confirm(speedup: float, runs: int, setpoint_hz: float, headless_ms: float | None,
             client_poll_ms: float) -> dict:
    trials = [trial(speedup, setpoint_hz, headless_ms=headless_ms,
                    client_poll_ms=client_poll_ms) for _ in range(runs)]
    held = sum(t["holds"] for t in trials)
    keys = ("sim_per_wall", "pace_ratio", "cpu_ms_per_sim_s", "cpu_us_per_message",
            "marginal_cpu_us_per_message", "messages_per_wall_s", "worst_stream_error_pct",
            "cpu_bound_speedup_est", "vehicle_cpu_share", "client_cpu_share",
            "other_cpu_share")
    out = {"case": "udp", "phase": "confirm", "speedup": speedup, "runs": runs,
           "holds": 2 * held >= runs, "runs_holding": held}
    out.update({k: _median([t.get(k) for t in trials]) for k in keys})
    worst = [t for t in trials if "worst_stream" in t]
    if worst:
        w = max(worst, key=lambda t: t["worst_stream_error_pct"])
        out["worst_stream"] = w["worst_stream"]
    out["errors"] = [t["error"] for t in trials if "error" in t]
    out["per_run"] = [{k: t.get(k) for k in ("holds", "sim_per_wall", "cpu_us_per_message",
                                              "worst_stream_error_pct", "worst_stream")}
                      for t in trials]
    return out


def iter_udp_cases(runs: int, max_speedup: float = DEFAULT_MAX_SPEEDUP,
                   speedups: list[float] | None = None,
                   setpoint_hz: float = DEFAULT_SETPOINT_HZ,
                   client_poll_ms: float = 0.0) -> Iterator[dict]:
    """Yield one dict per trial, per confirmation and a final summary (see module doc)."""
    t_start = time.monotonic()
    headless_ms = headless_cpu_ms_per_sim_s()

    def run(s: float, phase: str) -> dict:
        return dict(trial(s, setpoint_hz, headless_ms=headless_ms,
                          client_poll_ms=client_poll_ms), phase=phase)

    explicit = speedups is not None
    ladder = sorted(speedups) if explicit else [s for s in DEFAULT_LADDER if s <= max_speedup]
    holding: list[float] = []
    by_speedup: dict[float, dict] = {}
    first_fail = None
    for s in ladder:
        res = run(s, "search")
        retries = 0
        while not res["holds"] and not explicit and retries < (2 if res.get("contended") else 1):
            yield dict(res, note="retrying")
            retries += 1
            res = run(s, "search")
        yield res
        by_speedup[s] = res
        if res["holds"]:
            holding.append(s)
        elif not explicit:
            first_fail = s
            break
    if not explicit and holding and first_fail is not None and first_fail / holding[-1] > 1.15:
        mid = float(round(math.sqrt(holding[-1] * first_fail)))
        if holding[-1] < mid < first_fail:
            res = run(mid, "refine")
            yield res
            by_speedup[mid] = res
            if res["holds"]:
                holding.append(mid)
                holding.sort()
    best, confirm = None, None
    for s in sorted(holding, reverse=True)[:3]:
        if runs < 1:
            best = s
            break
        confirm = _confirm(s, runs, setpoint_hz, headless_ms, client_poll_ms)
        yield confirm
        if confirm["holds"]:
            best = s
            break
    # Figures at the best speedup: the confirmation's medians, else its search trial.
    src = confirm if confirm is not None and confirm["speedup"] == best else \
        by_speedup.get(best, {})
    yield {"case": "udp_summary", "highest_holding_speedup": best,
           **{k: src.get(k) for k in ("cpu_us_per_message", "marginal_cpu_us_per_message",
                                      "cpu_ms_per_sim_s", "sim_per_wall",
                                      "worst_stream_error_pct", "cpu_bound_speedup_est",
                                      "vehicle_cpu_share", "other_cpu_share")},
           "headless_cpu_ms_per_sim_s": round(headless_ms, 2),
           "first_failing_speedup": first_fail, "confirmation_runs": runs,
           "target": TARGET_SPEEDUP, "met": best is not None and best >= TARGET_SPEEDUP,
           "setpoint_hz_sim": setpoint_hz, "client_poll_ms": client_poll_ms,
           "bench_wall_s": round(time.monotonic() - t_start, 1)}


def udp_cases(runs: int, **kwargs) -> list[dict]:
    """All the UDP benchmark lines (``benchmarks/bench_sim.py --udp``); ``runs`` confirmations."""
    return list(iter_udp_cases(runs, **kwargs))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3,
                    help="confirmation runs at the best speedup (default 3)")
    ap.add_argument("--max-speedup", type=float, default=DEFAULT_MAX_SPEEDUP,
                    help=f"top of the search ladder (default {DEFAULT_MAX_SPEEDUP:g})")
    ap.add_argument("--speedups", type=lambda s: [float(x) for x in s.split(",")],
                    help="comma-separated speedups to try instead of the search ladder")
    ap.add_argument("--setpoint-hz", type=float, default=DEFAULT_SETPOINT_HZ,
                    help="setpoint stream per simulated second (default 20)")
    ap.add_argument("--client-poll-ms", type=float, default=0.0,
                    help="client sleeps this long between reads instead of blocking in "
                         "select (default 0: blocking, as real clients)")
    args = ap.parse_args(argv)
    print(f"# python {sys.version.split()[0]}; UDP case; shared machine", file=sys.stderr)
    for line in iter_udp_cases(args.runs, args.max_speedup, args.speedups, args.setpoint_hz,
                               args.client_poll_ms):
        print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
