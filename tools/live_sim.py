"""Run the simulated vehicle as a MAVLink server on UDP loopback (like PX4 SITL), and with
``--live [HOST:]PORT`` serve it to Foxglove as it flies: for whoever flies it from their
own companion code.

Without ``--live`` this is ``sim.cli`` as it is. With it, a ``bridge.live_view.LiveView``
(the Foxglove WebSocket protocol, subprotocol ``foxglove.sdk.v1``) is fed from the
vehicle's own loop by ``VehicleTap`` (``VehicleServer.observer``): the estimate's pose
``/vehicle/pose`` and the truth's ``/vehicle/truth_pose`` (``foxglove.PoseInFrame``,
frame ``ned``), the estimate on a map ``/vehicle/location`` (``foxglove.LocationFix``) and
the vehicle's events ``/vehicle/events`` (``foxglove.Log``), stamped with the vehicle's
clock: the channels of a flight log, so ``tools/foxglove/mintime-layout.json`` shows it.
This module joins ``sim`` and ``bridge``, which never import each other.
"""

from __future__ import annotations

import argparse
import math
import sys

from bridge.cli import add_live_argument
from sim import cli as sim_cli

#: the vehicle's event severities as foxglove.Log levels (1 debug .. 5 fatal)
_LEVELS = {"info": 2, "warning": 3, "critical": 4}
_POSE = "foxglove.PoseInFrame"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sim_cli.add_arguments(parser)
    add_live_argument(parser, "the vehicle (its estimate, truth, location and events)")


class VehicleTap:
    """``VehicleServer.observer`` publishing the vehicle to a live view: the poses every
    ``pose_period_s`` of vehicle time, the location every ``location_period_s``, each
    event as it happens. A value not finite skips that message (its schema has numbers
    there)."""

    def __init__(self, view, pose_period_s: float = 0.02, location_period_s: float = 0.2) -> None:
        from bridge.schemas import FOXGLOVE

        self._view = view
        self._pose_us = max(1, round(pose_period_s * 1e6))
        self._location_us = max(1, round(location_period_s * 1e6))
        self._next_pose_us = 0
        self._next_location_us = 0
        self._events = 0
        self._schemas = {name: FOXGLOVE[name] for name in
                         (_POSE, "foxglove.LocationFix", "foxglove.Log")}
        #: messages skipped: a value not finite
        self.skipped = 0

    def __call__(self, server) -> None:
        sim = server.sim
        t_us = sim.time_us
        if t_us >= self._next_pose_us:
            self._next_pose_us = t_us + self._pose_us
            self._poses(server, t_us * 1000)
        if len(sim.vehicle.events) > self._events:
            self._vehicle_events(sim.vehicle.events, t_us * 1000)

    def _poses(self, server, t_ns: int) -> None:
        from sim.attitude import quat_from_rotation

        sim = server.sim
        est = sim.ekf.estimate()
        truth = sim.truth()
        self._pose("/vehicle/pose", est.pos_ned_m, est.q, t_ns)
        self._pose("/vehicle/truth_pose", truth.pos_ned_m, quat_from_rotation(truth.rotation),
                   t_ns)
        if t_ns // 1000 >= self._next_location_us:
            self._next_location_us = t_ns // 1000 + self._location_us
            self._location(server.home.to_global(*est.pos_ned_m), t_ns)

    def _pose(self, topic: str, pos_ned_m, q_wxyz, t_ns: int) -> None:
        from bridge.schemas import foxglove_time, pose

        values = (*pos_ned_m, *q_wxyz)
        if not all(map(math.isfinite, values)):
            self.skipped += 1
            return
        n, e, d, *q = map(float, values)
        self._view.publish(topic, _POSE, self._schemas[_POSE],
                           {"timestamp": foxglove_time(t_ns), "frame_id": "ned",
                            "pose": pose(n, e, d, q)}, t_ns)

    def _location(self, lat_lon_alt, t_ns: int) -> None:
        from bridge.foxglove_schemas import location_fix

        if not all(map(math.isfinite, lat_lon_alt)):
            self.skipped += 1
            return
        self._view.publish("/vehicle/location", "foxglove.LocationFix",
                           self._schemas["foxglove.LocationFix"],
                           location_fix(*lat_lon_alt, t_ns), t_ns)

    def _vehicle_events(self, events, t_ns: int) -> None:
        from bridge.schemas import foxglove_time

        for ev in events[self._events:]:
            stamp = min(t_ns, max(0, int(ev.t_s * 1e9)))
            self._view.publish("/vehicle/events", "foxglove.Log",
                               self._schemas["foxglove.Log"],
                               {"timestamp": foxglove_time(stamp),
                                "level": _LEVELS.get(ev.severity, 2), "message": ev.text,
                                "name": "vehicle", "file": "", "line": 0}, stamp)
        self._events = len(events)


def run(args: argparse.Namespace) -> int:
    """``mintime sim``; with ``--live``, its live view open (exit 2, one line, when its
    port is taken) until the vehicle stops."""
    if args.live is None:
        return sim_cli.run(args)
    from bridge.cli import open_live_view

    try:
        view = open_live_view(args.live, "mintime sim")
    except OSError as exc:   # bridge.live_view.LiveViewError: the port is taken
        print(f"mintime sim: error: {exc}", file=sys.stderr)
        return 2
    try:
        return sim_cli.run(args, observer=VehicleTap(view))
    finally:
        view.close()
