"""The vehicle's MAVLink mission protocol: mission and fence upload, download,
clear, current item, progress; the plan-id dialect; real clients (MAVSDK, MAVProxy).

The fast tests drive a ``VehicleServer`` over real MAVLink 2 bytes on in-memory links, a
pymavlink encoder and parser (the generated plan-id dialect) on the client side; the
vehicle is stepped, so every timeout is measured on its simulation clock.
"""

from __future__ import annotations

import asyncio
import math
import os
import select
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as m
from sitl import start_vehicle, stop_client

from planner.geodetic import Home
from planner.mavlink_dialect import PATCH_XML, patched_common_xml, plan_ids_dialect
from sim.mavlink import mission_protocol as mp
from sim.mavlink.memory_link import MemoryLink
from sim.mavlink.server import MAX_BATCH_S, ServerConfig, VehicleServer
from sim.mission_items import FenceAreas, MissionState, NavKind
from sim.simulation import SimConfig, Simulation

pytestmark = pytest.mark.realtime  # against the wall clock (tests/conftest.py)

D = plan_ids_dialect()
HOME = Home()
MISSION, FENCE, RALLY = (m.MAV_MISSION_TYPE_MISSION, m.MAV_MISSION_TYPE_FENCE,
                         m.MAV_MISSION_TYPE_RALLY)
REL = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = math.nan


class _Deliver:
    def __init__(self, link: MemoryLink) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        self.link.deliver(data)


class Client:
    """A ground station on one of the bench's links (its own sysid/compid)."""

    def __init__(self, bench: Bench, link: MemoryLink, sysid: int, compid: int) -> None:
        self.bench, self.sysid, self.compid = bench, sysid, compid
        self.mav = D.MAVLink(_Deliver(link), srcSystem=sysid, srcComponent=compid)
        self.inbox: list = []

    def send(self, msg) -> None:
        self.mav.send(msg)

    def take(self, mtype: str, cond=lambda msg: True):
        for i, msg in enumerate(self.inbox):
            if msg.get_type() == mtype and cond(msg):
                return self.inbox.pop(i)
        return None

    def wait(self, mtype: str, timeout_s: float = 2.0, cond=lambda msg: True):
        """The first ``mtype`` (meeting ``cond``) within ``timeout_s`` of vehicle time."""
        end = self.bench.sim.t_s + timeout_s
        while True:
            self.bench.pump()
            msg = self.take(mtype, cond)
            if msg is not None or self.bench.sim.t_s >= end:
                return msg
            self.bench.run(MAX_BATCH_S)

    def waits(self, types: tuple[str, ...], timeout_s: float = 2.0):
        end = self.bench.sim.t_s + timeout_s
        while True:
            self.bench.pump()
            for i, msg in enumerate(self.inbox):
                if msg.get_type() in types:
                    return self.inbox.pop(i)
            if self.bench.sim.t_s >= end:
                return None
            self.bench.run(MAX_BATCH_S)


class Bench:
    """A vehicle on two in-memory links ("api", "gcs"); telemetry other than
    MISSION_CURRENT and STATUSTEXT is switched off to keep the tests quick."""

    def __init__(self) -> None:
        self.sim = Simulation(SimConfig(seed=1))
        self.links = [MemoryLink("api"), MemoryLink("gcs")]
        self.server = VehicleServer(self.sim, ServerConfig(home=HOME, unix_epoch_us=0),
                                    links=self.links)
        for streams in self.server.streams.values():
            for mid, stream in streams.items():
                if mid != m.MAVLINK_MSG_ID_MISSION_CURRENT:
                    stream.interval_us = -1
        self.parsers = {lk.name: D.MAVLink(None) for lk in self.links}
        self.clients: list[Client] = []

    @property
    def vehicle(self):
        return self.sim.vehicle

    def client(self, link: str = "api", sysid: int = 245, compid: int = 190) -> Client:
        c = Client(self, next(lk for lk in self.links if lk.name == link), sysid, compid)
        self.clients.append(c)
        return c

    def pump(self) -> None:
        """Handle what the clients sent; hand each client what is addressed to it."""
        self.server.poll()
        for link in self.links:
            parser = self.parsers[link.name]
            while link.outbox:
                for msg in parser.parse_buffer(link.outbox.popleft()) or []:
                    ts = getattr(msg, "target_system", 0)
                    tc = getattr(msg, "target_component", 0)
                    for c in self.clients:
                        if c.mav.file.link is link and ts in (0, c.sysid) \
                                and tc in (0, c.compid):
                            c.inbox.append(msg)

    def run(self, seconds: float) -> None:
        for _ in range(max(1, round(seconds * self.sim.config.physics_rate_hz))):
            self.server.step()
        self.pump()

    def close(self) -> None:
        self.server.close()


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def item(seq: int, command: int = m.MAV_CMD_NAV_WAYPOINT, lat: float = 47.3978,
         lon: float = 8.5457, alt: float = 10.0, frame: int = REL, p=(0.0, 0.0, 0.0, NAN),
         current: int = 0, mission_type: int = MISSION, target=(1, 1)):
    """A MISSION_ITEM_INT (lat/lon in degrees here, degE7 on the wire, truncated as
    MAVProxy writes them)."""
    x = int(lat * 1e7) if math.isfinite(lat) else 2**31 - 1
    y = int(lon * 1e7) if math.isfinite(lon) else 2**31 - 1
    return m.MAVLink_mission_item_int_message(*target, seq, frame, command, current, 1, *p, x,
                                              y, alt, mission_type)


def plan_a():
    return [item(0, m.MAV_CMD_NAV_TAKEOFF, 47.397742, 8.545594, 5.0, current=1),
            item(1, lat=47.3979, lon=8.5459, alt=8.0, p=(2.0, 1.5, 0.0, 90.0)),
            item(2, m.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0, m.MAV_FRAME_MISSION, (1.0, 3.0, -1, 0)),
            item(3, lat=47.3976, lon=8.5452, alt=6.0),
            item(4, m.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, m.MAV_FRAME_MISSION,
                 (0.0, 0.0, 0.0, 0.0))]


def upload(client: Client, items, mission_type: int = MISSION, count: int | None = None):
    """Upload as a GCS does (each item on request); the vehicle's final MISSION_ACK."""
    n = len(items) if count is None else count
    client.send(m.MAVLink_mission_count_message(1, 1, n, mission_type))
    while True:
        msg = client.waits(("MISSION_REQUEST_INT", "MISSION_ACK"), 3.0)
        assert msg is not None, "the vehicle neither requested an item nor answered"
        if msg.get_type() == "MISSION_ACK":
            return msg
        assert msg.mission_type == mission_type
        client.send(items[msg.seq])


def download(client: Client, mission_type: int = MISSION, at_once: bool = False):
    """(MISSION_COUNT, items) downloaded as MAVSDK does (one request at a time) or as
    MAVProxy does (every request at once, here in reverse order)."""
    client.send(m.MAVLink_mission_request_list_message(1, 1, mission_type))
    count = client.wait("MISSION_COUNT")
    assert count is not None and count.mission_type == mission_type
    got = {}
    seqs = list(range(count.count))
    if at_once:
        for seq in reversed(seqs):
            client.send(m.MAVLink_mission_request_int_message(1, 1, seq, mission_type))
    for seq in seqs:
        if not at_once:
            client.send(m.MAVLink_mission_request_int_message(1, 1, seq, mission_type))
        msg = client.wait("MISSION_ITEM_INT", cond=lambda it, s=seq: it.seq == s)
        assert msg is not None, f"no item {seq}"
        got[seq] = msg
    client.send(m.MAVLink_mission_ack_message(1, 1, m.MAV_MISSION_ACCEPTED, mission_type))
    return count, [got[s] for s in seqs]


WIRE_FIELDS = ("seq", "frame", "command", "autocontinue", "param1", "param2", "param3",
               "param4", "x", "y", "z", "mission_type")


def same_item(a, b) -> bool:
    for f in WIRE_FIELDS:
        va, vb = getattr(a, f), getattr(b, f)
        if not (va == vb or (isinstance(va, float) and math.isnan(va) and math.isnan(vb))):
            return False
    return True


# -- upload, download --------------------------------------------------------------------

def test_upload_then_download_returns_the_items_unchanged(bench):
    gcs = bench.client()
    ack = upload(gcs, plan_a())
    assert ack.type == m.MAV_MISSION_ACCEPTED and ack.mission_type == MISSION
    assert ack.target_system == 245 and ack.target_component == 190
    v = bench.vehicle
    assert ack.opaque_id != 0 and v.mission_id == ack.opaque_id
    assert [it.kind for it in v.mission] == [NavKind.TAKEOFF, NavKind.WAYPOINT,
                                            NavKind.CHANGE_SPEED, NavKind.WAYPOINT,
                                            NavKind.RTL]
    assert [it.seq for it in v.mission] == [0, 1, 2, 3, 4]
    wp = v.mission[1]
    src = plan_a()[1]
    n, e, d = HOME.to_local(src.x * 1e-7, src.y * 1e-7, HOME.alt_m + 8.0)
    assert wp.pos_ned_m == pytest.approx((n, e, d), abs=1e-9) and d == pytest.approx(-8.0)
    assert (wp.hold_s, wp.acceptance_m) == (2.0, 1.5)
    assert wp.yaw_rad == pytest.approx(math.pi / 2)
    assert v.mission[0].pos_ned_m[2] == pytest.approx(-5.0)
    assert v.mission[2].speed_m_s == 3.0 and v.mission[3].yaw_rad is None
    assert v.mission_state is MissionState.NOT_STARTED

    for at_once in (False, True):
        count, items = download(gcs, at_once=at_once)
        assert count.count == 5 and count.opaque_id == ack.opaque_id
        assert all(same_item(a, b) for a, b in zip(items, plan_a(), strict=True))
        assert [it.current for it in items] == [1, 0, 0, 0, 0]
        assert all(it.target_system == 245 and it.target_component == 190 for it in items)


def test_float_items_and_the_wpl_home_item_are_kept_and_returned_as_int_frames(bench):
    """A QGC WPL file's line 0 is home, sent as an ordinary waypoint in frame 0 (AMSL);
    float MISSION_ITEMs (PX4 accepts them) come back as MISSION_ITEM_INT, _INT frames."""
    gcs = bench.client()
    items = [m.MAVLink_mission_item_message(1, 1, 0, m.MAV_FRAME_GLOBAL, 16, 0, 1, 0, 0, 0, 0,
                                            HOME.lat_deg, HOME.lon_deg, HOME.alt_m, MISSION),
             m.MAVLink_mission_item_message(1, 1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 1, 1,
                                            0, 0, 0, NAN, 47.3979, 8.5459, 7.0, MISSION)]
    assert upload(gcs, items).type == m.MAV_MISSION_ACCEPTED
    home_wp, wp = bench.vehicle.mission
    assert home_wp.pos_ned_m == pytest.approx((0.0, 0.0, 0.0), abs=0.5)  # float32: 0.4 m
    assert wp.pos_ned_m[2] == pytest.approx(-7.0)
    _, got = download(gcs)
    assert [it.frame for it in got] == [m.MAV_FRAME_GLOBAL_INT, REL]
    lat32 = struct.unpack("<f", struct.pack("<f", HOME.lat_deg))[0]   # what the wire carried
    assert got[0].x == round(lat32 * 1e7)
    assert got[1].z == 7.0 and math.isnan(got[1].param4)


def test_mission_messages_to_the_mission_planner_component_are_taken(bench):
    """PX4 also takes mission messages addressed to MAV_COMP_ID_MISSIONPLANNER (190)."""
    gcs = bench.client()
    gcs.send(m.MAVLink_mission_request_list_message(1, m.MAV_COMP_ID_MISSIONPLANNER, MISSION))
    assert gcs.wait("MISSION_COUNT").count == 0
    gcs.send(m.MAVLink_mission_request_list_message(1, 2, MISSION))   # another component's
    assert gcs.wait("MISSION_COUNT", 0.1) is None


def test_a_lost_final_ack_is_sent_again(bench):
    gcs = bench.client()
    items = plan_a()
    ack = upload(gcs, items)
    gcs.send(items[-1])   # the GCS did not get the ACK and sends the last item again
    again = gcs.wait("MISSION_ACK")
    assert again.type == m.MAV_MISSION_ACCEPTED and again.opaque_id == ack.opaque_id


def test_zero_items_clears_and_capacity_and_types_are_enforced(bench):
    gcs = bench.client()
    upload(gcs, plan_a())
    old = bench.vehicle.mission
    for mtype, count, result in ((MISSION, 10_000, m.MAV_MISSION_NO_SPACE),
                                 (MISSION, mp.MAX_MISSION_ITEMS + 1, m.MAV_MISSION_NO_SPACE),
                                 (FENCE, mp.MAX_FENCE_ITEMS + 1, m.MAV_MISSION_NO_SPACE),
                                 (RALLY, mp.MAX_RALLY_ITEMS + 1, m.MAV_MISSION_NO_SPACE),
                                 (7, 3, m.MAV_MISSION_UNSUPPORTED)):
        gcs.send(m.MAVLink_mission_count_message(1, 1, count, mtype))
        ack = gcs.wait("MISSION_ACK")
        assert (ack.type, ack.mission_type) == (result, mtype)
        assert bench.vehicle.mission == old and bench.server.missions.upload is None
    ack = upload(gcs, [])
    assert ack.type == m.MAV_MISSION_ACCEPTED and ack.opaque_id == 0
    assert bench.vehicle.mission == () and bench.vehicle.mission_id == 0
    assert bench.vehicle.mission_state is MissionState.NO_MISSION
    count, items = download(gcs)
    assert count.count == 0 and items == []


BAD_ITEMS = [  # (what, the item replacing plan_a()'s item 1, the result)
    ("unknown command", item(1, 31000), m.MAV_MISSION_UNSUPPORTED),
    ("loiter unsupported", item(1, m.MAV_CMD_NAV_LOITER_UNLIM), m.MAV_MISSION_UNSUPPORTED),
    ("fence item in a mission", item(1, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION),
     m.MAV_MISSION_UNSUPPORTED),
    ("local frame", item(1, frame=m.MAV_FRAME_LOCAL_NED), m.MAV_MISSION_UNSUPPORTED_FRAME),
    ("waypoint in the mission frame", item(1, frame=m.MAV_FRAME_MISSION),
     m.MAV_MISSION_UNSUPPORTED_FRAME),
    ("latitude out of range", item(1, lat=95.0), m.MAV_MISSION_INVALID_PARAM5_X),
    ("longitude out of range", item(1, lon=-181.0), m.MAV_MISSION_INVALID_PARAM6_Y),
    ("altitude NaN", item(1, alt=NAN), m.MAV_MISSION_INVALID_PARAM7),
    ("altitude infinite", item(1, alt=math.inf), m.MAV_MISSION_INVALID_PARAM7),
    ("negative hold", item(1, p=(-1.0, 0.0, 0.0, NAN)), m.MAV_MISSION_INVALID_PARAM1),
    ("infinite acceptance", item(1, p=(0.0, math.inf, 0.0, NAN)),
     m.MAV_MISSION_INVALID_PARAM2),
    ("infinite yaw", item(1, p=(0.0, 0.0, 0.0, math.inf)), m.MAV_MISSION_INVALID_PARAM4),
    ("takeoff without a position", item(1, m.MAV_CMD_NAV_TAKEOFF, NAN, NAN),
     m.MAV_MISSION_INVALID_PARAM5_X),
    ("speed zero", item(1, m.MAV_CMD_DO_CHANGE_SPEED, frame=m.MAV_FRAME_MISSION,
                        p=(1.0, 0.0, -1.0, 0.0)), m.MAV_MISSION_INVALID_PARAM2),
    ("climb speed", item(1, m.MAV_CMD_DO_CHANGE_SPEED, frame=m.MAV_FRAME_MISSION,
                         p=(2.0, 1.0, -1.0, 0.0)), m.MAV_MISSION_INVALID_PARAM1),
    ("float item, NaN altitude", m.MAVLink_mission_item_message(
        1, 1, 1, REL - 3, 16, 0, 1, 0, 0, 0, 0, 47.4, 8.5, NAN, MISSION),
     m.MAV_MISSION_INVALID_PARAM7),
    ("float item, latitude 1e30", m.MAVLink_mission_item_message(
        1, 1, 1, REL - 3, 16, 0, 1, 0, 0, 0, 0, 1e30, 8.5, 5.0, MISSION),
     m.MAV_MISSION_INVALID_PARAM5_X),
    ("float item in an _INT frame", m.MAVLink_mission_item_message(
        1, 1, 1, REL, 16, 0, 1, 0, 0, 0, 0, 47.4, 8.5, 5.0, MISSION),
     m.MAV_MISSION_UNSUPPORTED_FRAME),
]


@pytest.mark.parametrize("bad,result", [b[1:] for b in BAD_ITEMS], ids=[b[0] for b in BAD_ITEMS])
def test_a_bad_item_is_refused_and_the_old_mission_stays(bench, bad, result):
    gcs = bench.client()
    first = upload(gcs, plan_a()[:2])
    old, old_id = bench.vehicle.mission, bench.vehicle.mission_id
    items = plan_a()
    items[1] = bad
    ack = upload(gcs, items)
    assert (ack.type, ack.mission_type, ack.opaque_id) == (result, MISSION, 0)
    assert bench.vehicle.mission == old and bench.vehicle.mission_id == old_id == first.opaque_id
    assert bench.server.missions.upload is None
    count, got = download(gcs)
    assert count.count == 2 and same_item(got[1], plan_a()[1])
    assert gcs.wait("STATUSTEXT", 0.1) is not None   # and the reason, in words


def test_a_plan_the_vehicle_refuses_to_load_is_not_stored(bench, monkeypatch):
    gcs = bench.client()
    first = upload(gcs, plan_a()[:2])

    def refuse(items, mission_id):
        raise RuntimeError("navigator busy")

    monkeypatch.setattr(bench.vehicle, "load_mission", refuse)
    ack = upload(gcs, plan_a())
    assert ack.type == m.MAV_MISSION_ERROR and bench.vehicle.mission_id == first.opaque_id
    count, _ = download(gcs)
    assert (count.count, count.opaque_id) == (2, first.opaque_id)


def test_nan_position_on_a_waypoint_or_landing_means_here(bench):
    gcs = bench.client()
    items = [item(0, lat=NAN, lon=NAN, alt=4.0),
             item(1, m.MAV_CMD_NAV_LAND, NAN, NAN, NAN)]
    assert upload(gcs, items).type == m.MAV_MISSION_ACCEPTED
    wp, land = bench.vehicle.mission
    assert wp.pos_ned_m is None and land.pos_ned_m is None and land.kind is NavKind.LAND


def test_items_out_of_sequence_are_requested_again(bench):
    gcs = bench.client()
    items = plan_a()[:3]
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, MISSION))
    assert gcs.wait("MISSION_REQUEST_INT").seq == 0
    gcs.send(items[1])                             # ahead of the request: dropped
    assert gcs.wait("MISSION_REQUEST_INT").seq == 0
    gcs.send(items[0])
    assert gcs.wait("MISSION_REQUEST_INT").seq == 1
    gcs.send(items[0])                             # a duplicate: dropped
    assert gcs.wait("MISSION_REQUEST_INT").seq == 1
    gcs.send(items[1])
    assert gcs.wait("MISSION_REQUEST_INT").seq == 2
    gcs.send(item(7))                              # beyond the count: the upload ends
    ack = gcs.wait("MISSION_ACK")
    assert ack.type == m.MAV_MISSION_INVALID_SEQUENCE and bench.vehicle.mission == ()


def test_an_abandoned_upload_is_given_up_on_the_vehicle_clock(bench):
    gcs = bench.client()
    upload(gcs, plan_a()[:2])
    old_id = bench.vehicle.mission_id
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, MISSION))
    assert gcs.wait("MISSION_REQUEST_INT").seq == 0
    gcs.send(plan_a()[0])
    first = gcs.wait("MISSION_REQUEST_INT")
    t0 = bench.sim.t_s
    assert first.seq == 1
    times = []
    while (msg := gcs.waits(("MISSION_REQUEST_INT", "MISSION_ACK"), 3.0)) is not None:
        times.append(bench.sim.t_s - t0)
        if msg.get_type() == "MISSION_ACK":
            break
        assert msg.seq == 1
    assert msg.type == m.MAV_MISSION_OPERATION_CANCELLED
    assert len(times) == mp.MAX_RETRIES + 1   # 5 requests again, then the give-up
    assert times[0] == pytest.approx(mp.ITEM_TIMEOUT_S, abs=0.02)
    assert times[-1] == pytest.approx((mp.MAX_RETRIES + 1) * mp.ITEM_TIMEOUT_S, abs=0.03)
    assert bench.vehicle.mission_id == old_id and len(bench.vehicle.mission) == 2
    assert bench.server.missions.upload is None
    assert upload(gcs, plan_a()).type == m.MAV_MISSION_ACCEPTED   # and the next one works


def test_a_second_uploader_is_refused_while_one_is_in_progress(bench):
    """PX4 answers a MISSION_COUNT from another client with MAV_MISSION_ERROR, and the
    upload in progress goes on."""
    a, b = bench.client("api"), bench.client("gcs", 255, 230)
    items = plan_a()
    a.send(m.MAVLink_mission_count_message(1, 1, len(items), MISSION))
    req = a.wait("MISSION_REQUEST_INT")
    b.send(m.MAVLink_mission_count_message(1, 1, 2, MISSION))
    refused = b.wait("MISSION_ACK")
    assert (refused.type, refused.target_system, refused.target_component) == \
        (m.MAV_MISSION_ERROR, 255, 230)
    b.send(items[0])                               # not its upload: refused, ignored
    assert b.wait("MISSION_ACK").type == m.MAV_MISSION_ERROR
    b.send(m.MAVLink_mission_clear_all_message(1, 1, MISSION))
    assert b.wait("MISSION_ACK").type == m.MAV_MISSION_ERROR
    while req is not None:
        a.send(items[req.seq])
        req = a.waits(("MISSION_REQUEST_INT", "MISSION_ACK"))
        if req.get_type() == "MISSION_ACK":
            assert req.type == m.MAV_MISSION_ACCEPTED
            break
    assert len(bench.vehicle.mission) == len(items)
    assert not [msg for msg in b.inbox if msg.get_type() == "MISSION_REQUEST_INT"]


def test_a_client_can_cancel_its_upload(bench):
    gcs = bench.client()
    gcs.send(m.MAVLink_mission_count_message(1, 1, 3, MISSION))
    assert gcs.wait("MISSION_REQUEST_INT") is not None
    gcs.send(m.MAVLink_mission_ack_message(1, 1, m.MAV_MISSION_OPERATION_CANCELLED, MISSION))
    bench.run(0.05)
    assert bench.server.missions.upload is None and bench.vehicle.mission == ()


def test_a_request_for_an_item_that_does_not_exist(bench):
    gcs = bench.client()
    upload(gcs, plan_a()[:2])
    gcs.send(m.MAVLink_mission_request_int_message(1, 1, 2, MISSION))
    ack = gcs.wait("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_INVALID_SEQUENCE, MISSION)
    gcs.send(m.MAVLink_mission_request_list_message(1, 1, 7))   # no such mission type
    assert gcs.wait("MISSION_ACK").type == m.MAV_MISSION_UNSUPPORTED
    gcs.send(m.MAVLink_mission_request_message(1, 1, 1, MISSION))   # float request: _INT item
    assert same_item(gcs.wait("MISSION_ITEM_INT"), plan_a()[1])


# -- fence -------------------------------------------------------------------------------

def fence_items(polygon_count: int = 4):
    corners = [(47.3985, 8.5448), (47.3985, 8.5465), (47.3970, 8.5465), (47.3970, 8.5448)]
    items = [item(i, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, lat, lon, 0.0,
                  p=(polygon_count, 0, 0, 0), mission_type=FENCE)
             for i, (lat, lon) in enumerate(corners)]
    items.append(item(4, m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 47.3978, 8.5457, 0.0,
                      p=(7.5, 0, 0, 0), mission_type=FENCE))
    return items


def test_fence_upload_becomes_fence_areas_in_local_ned(bench):
    gcs = bench.client()
    upload(gcs, plan_a())
    mission_id = bench.vehicle.mission_id
    ack = upload(gcs, fence_items(), FENCE)
    assert ack.type == m.MAV_MISSION_ACCEPTED and ack.mission_type == FENCE
    fence = bench.vehicle.fence
    assert bench.vehicle.fence_id == ack.opaque_id != 0
    (poly,), (circle,) = fence.polygons, fence.circles
    assert poly.inclusion and not circle.inclusion and circle.radius_m == 7.5
    for (n, e), src in zip(poly.vertices_ne_m, fence_items()[:4], strict=True):
        want = HOME.to_local(src.x * 1e-7, src.y * 1e-7, HOME.alt_m)
        assert (n, e) == pytest.approx(want[:2], abs=1e-9)
    assert poly.vertices_ne_m[0][0] > 70 and poly.vertices_ne_m[0][1] < -50   # NW corner
    assert circle.center_ne_m == pytest.approx(HOME.to_local(47.3978, 8.5457, 0)[:2], abs=0.02)
    assert bench.vehicle.mission_id == mission_id   # the mission is another plan
    count, got = download(gcs, FENCE, at_once=True)
    assert count.opaque_id == ack.opaque_id
    assert all(same_item(a, b) for a, b in zip(got, fence_items(), strict=True))


@pytest.mark.parametrize("items,result", [
    (fence_items(5)[:4], m.MAV_MISSION_INVALID),            # 5 vertices announced, 4 sent
    (fence_items(2), m.MAV_MISSION_INVALID_PARAM1),         # a polygon needs 3
    ([item(0, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, p=(-1, 0, 0, 0), mission_type=FENCE)],
     m.MAV_MISSION_INVALID_PARAM1),
    ([item(0, m.MAV_CMD_NAV_WAYPOINT, mission_type=FENCE)], m.MAV_MISSION_UNSUPPORTED),
    ([item(0, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, frame=m.MAV_FRAME_MISSION,
           p=(5, 0, 0, 0), mission_type=FENCE)], m.MAV_MISSION_UNSUPPORTED_FRAME),
    ([item(0, m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, lat=-91, p=(5, 0, 0, 0),
           mission_type=FENCE)], m.MAV_MISSION_INVALID_PARAM5_X),
], ids=["short polygon", "two vertices", "negative radius", "waypoint", "mission frame",
        "latitude"])
def test_a_bad_fence_is_refused_and_the_old_fence_stays(bench, items, result):
    gcs = bench.client()
    upload(gcs, fence_items(), FENCE)
    old, old_id = bench.vehicle.fence, bench.vehicle.fence_id
    ack = upload(gcs, items, FENCE)
    assert (ack.type, ack.mission_type) == (result, FENCE)
    assert bench.vehicle.fence == old and bench.vehicle.fence_id == old_id


# -- rally points ------------------------------------------------------------------------

def rally_items():
    return [item(0, m.MAV_CMD_NAV_RALLY_POINT, 47.3986, 8.5456, 15.0, mission_type=RALLY),
            item(1, m.MAV_CMD_NAV_RALLY_POINT, 47.3977, 8.5469, 20.0, mission_type=RALLY)]


def test_rally_points_are_stored_downloaded_and_reported_as_px4_does(bench):
    """PX4 accepts a RALLY plan (mission_type 2), returns it on download, and streams its
    id in MISSION_CURRENT.rally_points_id (recorded: tests/data/px4_onboard_stream.json)."""
    gcs = bench.client()
    upload(gcs, plan_a())
    mission = bench.vehicle.mission
    ack = upload(gcs, rally_items(), RALLY)
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_ACCEPTED, RALLY)
    assert ack.opaque_id != 0
    assert bench.vehicle.mission == mission   # the mission is untouched
    count, items = download(gcs, RALLY)
    assert (count.count, count.mission_type, count.opaque_id) == (2, RALLY, ack.opaque_id)
    assert all(same_item(got, sent) for got, sent in zip(items, rally_items(), strict=True))
    assert [it.mission_type for it in items] == [RALLY, RALLY]
    gcs.inbox.clear()
    cur = gcs.wait("MISSION_CURRENT", 1.5)
    assert cur.rally_points_id == ack.opaque_id and cur.mission_id == bench.vehicle.mission_id
    assert cur.mission_mode == 2   # not in Mission mode ("suspended"), as PX4 reports it
    # A waypoint is not a rally point; nor is a rally point without a position.
    bad = rally_items()
    bad[1] = item(1, m.MAV_CMD_NAV_WAYPOINT, 47.3977, 8.5469, 20.0, mission_type=RALLY)
    assert upload(gcs, bad, RALLY).type == m.MAV_MISSION_UNSUPPORTED
    assert download(gcs, RALLY)[0].opaque_id == ack.opaque_id   # the old points stay
    assert upload(gcs, [], RALLY).type == m.MAV_MISSION_ACCEPTED
    gcs.inbox.clear()
    assert gcs.wait("MISSION_CURRENT", 1.5).rally_points_id == 0


# -- clear, current, progress -------------------------------------------------------------

def test_clear_all_per_type_and_for_all(bench):
    gcs = bench.client()
    upload(gcs, plan_a())
    upload(gcs, fence_items(), FENCE)
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, FENCE))
    assert gcs.wait("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert bench.vehicle.fence == FenceAreas() and bench.vehicle.fence_id == 0
    assert len(bench.vehicle.mission) == 5
    upload(gcs, fence_items(), FENCE)
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, m.MAV_MISSION_TYPE_ALL))
    ack = gcs.wait("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_ACCEPTED, m.MAV_MISSION_TYPE_ALL)
    assert bench.vehicle.mission == () and bench.vehicle.fence == FenceAreas()
    assert (bench.vehicle.mission_id, bench.vehicle.fence_id) == (0, 0)
    upload(gcs, rally_items(), RALLY)
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, RALLY))
    ack = gcs.wait("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_ACCEPTED, RALLY)
    assert bench.server.missions.plans[RALLY].items == ()
    upload(gcs, rally_items(), RALLY)
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, m.MAV_MISSION_TYPE_ALL))
    assert gcs.wait("MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert download(gcs, RALLY)[0].count == 0
    gcs.send(m.MAVLink_mission_clear_all_message(1, 1, 7))
    assert gcs.wait("MISSION_ACK").type == m.MAV_MISSION_UNSUPPORTED


def test_mission_current_streams_the_plan_ids(bench):
    """MISSION_CURRENT at 1 Hz on every link, decoded with the generated dialect: its
    mission_id and fence_id change with every new plan and match the upload's ACK."""
    api, gcs = bench.client("api"), bench.client("gcs", 255, 230)
    first = gcs.wait("MISSION_CURRENT", 1.5)
    assert (first.mission_id, first.fence_id, first.total) == (0, 0, mp.UINT16_MAX)
    assert first.mission_state == MissionState.NO_MISSION
    t0 = bench.sim.t_s
    assert gcs.wait("MISSION_CURRENT", 1.5) is not None
    assert bench.sim.t_s - t0 == pytest.approx(1.0, abs=0.05)
    ids = []
    for plan in (plan_a(), plan_a()[:3]):
        ack = upload(api, plan)
        api.inbox.clear()
        cur = api.wait("MISSION_CURRENT", 1.5)
        assert (cur.mission_id, cur.total) == (ack.opaque_id, len(plan))
        assert cur.mission_state == MissionState.NOT_STARTED
        ids.append(cur.mission_id)
    assert ids[0] != ids[1] and 0 not in ids
    assert upload(api, plan_a()).opaque_id == ids[0]   # the same plan: the same id
    fence = upload(api, fence_items(), FENCE)
    gcs.inbox.clear()
    cur = gcs.wait("MISSION_CURRENT", 1.5)
    assert (cur.mission_id, cur.fence_id, cur.rally_points_id) == (ids[0], fence.opaque_id, 0)


def test_set_current_and_items_reached(bench):
    gcs = bench.client()
    upload(gcs, plan_a())
    gcs.inbox.clear()
    gcs.send(m.MAVLink_mission_set_current_message(1, 1, 3))
    cur = gcs.wait("MISSION_CURRENT", 0.1)
    assert cur.seq == 3 and bench.vehicle.mission_seq == 3
    gcs.send(m.MAVLink_mission_set_current_message(1, 1, 42))
    cur = gcs.wait("MISSION_CURRENT", 0.1)
    assert cur.seq == 3 and b"42" in gcs.wait("STATUSTEXT", 0.1).text.encode()
    bench.vehicle.reached.extend([0, 1])   # what the navigator appends
    bench.run(0.01)
    bench.vehicle.reached.append(3)
    bench.run(0.5)
    reached = [msg.seq for msg in gcs.inbox if msg.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 3]


# -- the dialect ------------------------------------------------------------------------

def test_the_dialect_is_pymavlinks_common_plus_the_plan_ids_and_the_events():
    # Every message the base dialect defines, by id (not by attribute name: other
    # modules, pymavlink's own mavwp among them, add aliases to ``common`` at import),
    # and the events and component-metadata messages PX4 sends, added.
    assert set(D.mavlink_map) - set(m.mavlink_map) == {397, 410, 411, 412, 413}
    assert set(m.mavlink_map) <= set(D.mavlink_map)
    assert [D.mavlink_map[i].msgname for i in (397, 410, 411, 412, 413)] == [
        "COMPONENT_METADATA", "EVENT", "CURRENT_EVENT_SEQUENCE", "REQUEST_EVENT",
        "RESPONSE_EVENT_ERROR"]
    for mid, base in m.mavlink_map.items():
        gen, name = D.mavlink_map[mid], base.__name__
        assert gen.crc_extra == base.crc_extra and gen.id == base.id, name
        assert gen.fieldnames[:len(base.fieldnames)] == base.fieldnames, name
        if gen.fieldnames != base.fieldnames:
            assert name in ("MAVLink_mission_current_message", "MAVLink_mission_ack_message",
                            "MAVLink_mission_count_message"), name
    assert D.MAVLink_mission_current_message.fieldnames[-3:] == [
        "mission_id", "fence_id", "rally_points_id"]
    assert D.MAVLink_mission_ack_message.fieldnames[-1] == "opaque_id"
    assert D.MAVLink_mission_count_message.fieldnames[-1] == "opaque_id"
    # The plain dialect still reads the new frames (it ignores the extension bytes).
    enc = D.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = D.MAVLink_mission_ack_message(245, 190, 0, 1, 0xDEADBEEF).pack(enc)
    (plain,) = m.MAVLink(None).parse_buffer(frame)
    assert (plain.type, plain.mission_type) == (0, 1)


def test_the_patch_refuses_a_message_that_would_change_the_wire(tmp_path):
    from planner.mavlink_dialect import DialectError, base_xml_dir
    bad = PATCH_XML.read_text().replace('<field type="uint16_t" name="seq">',
                                        '<field type="uint32_t" name="seq">')
    path = tmp_path / "bad.xml"
    path.write_text(bad)
    with pytest.raises(DialectError, match="MISSION_CURRENT"):
        patched_common_xml(base_xml_dir(), path)


def test_the_patch_refuses_an_added_message_with_the_id_of_one_in_common(tmp_path):
    from planner.mavlink_dialect import DialectError, base_xml_dir
    bad = PATCH_XML.read_text().replace('<message id="410" name="EVENT">',
                                        '<message id="0" name="EVENT">')
    path = tmp_path / "bad.xml"
    path.write_text(bad)
    with pytest.raises(DialectError, match="EVENT has the id 0"):
        patched_common_xml(base_xml_dir(), path)


@pytest.mark.slow
def test_processes_generating_the_dialect_at_once_share_one_file(tmp_path):
    """Two fresh processes, one empty cache: both import a complete dialect (the atomic
    rename), and one file is left."""
    env = dict(os.environ, MINTIME_CACHE_DIR=str(tmp_path))
    code = ("from planner.mavlink_dialect import plan_ids_dialect as d; "
            "print(d().MAVLink_mission_current_message.fieldnames[-1])")
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              text=True, cwd=Path(__file__).parents[1]) for _ in range(2)]
    outs = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert outs == ["rally_points_id"] * 2 and [p.returncode for p in procs] == [0, 0]
    assert len(list(tmp_path.glob("*.py"))) == 1 and not list(tmp_path.glob(".gen-*"))


# -- real clients -----------------------------------------------------------------------

async def _mavsdk_mission_raw(port: int, items_in) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.plugins.mission_raw import MissionItem

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    out = {}
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "MAVSDK found no autopilot"
        raw = MissionRawAsync(system)
        items = [MissionItem(it.seq, it.frame, it.command, it.current, it.autocontinue,
                             it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                             it.mission_type) for it in items_in]
        await asyncio.wait_for(raw.upload_mission(items), 20)
        out["down"] = await asyncio.wait_for(raw.download_mission(), 20)
        await asyncio.wait_for(raw.clear_mission(), 20)
        out["after_clear"] = await asyncio.wait_for(raw.download_mission(), 20)
    return out


@pytest.mark.slow
def test_mavsdk_mission_raw_uploads_downloads_and_clears():
    pytest.importorskip("mavsdk")
    v = start_vehicle(speedup=1.0, gcs=False)
    try:
        plan = plan_a()
        plan[1] = item(1, lat=47.3979, lon=8.5459, alt=8.0, p=(2.0, 1.5, 0.0, 90.0))
        out = asyncio.run(asyncio.wait_for(_mavsdk_mission_raw(v.api_client_port, plan), 120))
    finally:
        v.stop()
    down = out["down"]
    assert len(down) == len(plan)
    for got, want in zip(down, plan, strict=True):
        assert (got.seq, got.frame, got.command, got.x, got.y) == \
            (want.seq, want.frame, want.command, want.x, want.y)
        assert got.z == pytest.approx(want.z) and got.param1 == pytest.approx(want.param1)
        assert got.param2 == pytest.approx(want.param2)
    assert out["after_clear"] == []


WPL = """QGC WPL 110
0\t0\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.3977420\t8.5455940\t488.000000\t1
1\t1\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t47.3977420\t8.5455940\t5.000000\t1
2\t0\t3\t16\t0.000000\t2.000000\t0.000000\t0.000000\t47.3979000\t8.5459000\t8.000000\t1
3\t0\t2\t20\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1
"""

FENCE_WPL = """QGC WPL 110
0\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t47.3985000\t8.5448000\t0.000000\t1
1\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t47.3985000\t8.5465000\t0.000000\t1
2\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t47.3970000\t8.5465000\t0.000000\t1
3\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t47.3970000\t8.5448000\t0.000000\t1
4\t0\t0\t5004\t7.500000\t0.000000\t0.000000\t0.000000\t47.3978000\t8.5457000\t0.000000\t1
"""


class _Lines:
    """A child's output as lines, read from its pipe with ``os.read`` (not a buffered
    text reader: a select on the pipe would miss lines already in the reader's buffer,
    and MAVProxy prints a listing in one burst)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.fd = proc.stdout.fileno()
        self.lines: list[str] = []
        self._partial = b""

    def until(self, needle: str, times: int = 1, start: int | None = None,
              timeout_s: float = 20.0) -> None:
        """Read until ``needle`` is in ``times`` lines from line ``start`` on (bounded)."""
        start = len(self.lines) if start is None else start
        deadline = time.monotonic() + timeout_s
        while sum(needle in line for line in self.lines[start:]) < times:
            left = deadline - time.monotonic()
            ready = select.select([self.fd], [], [], max(0.0, left))[0] if left > 0 else []
            chunk = os.read(self.fd, 65536) if ready else b""
            assert chunk, f"no {needle!r} x{times}:\n" + "".join(self.lines[-30:])
            *done, self._partial = (self._partial + chunk).split(b"\n")
            self.lines += [line.decode(errors="replace") + "\n" for line in done]


def _mavproxy(port: int, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
         "--no-state", "--nowait", "--cmd=set param_ftp 0"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
        cwd=cwd, bufsize=0)


def _ask(proc: subprocess.Popen, out: _Lines, command: str, needle: str,
         times: int = 1) -> list[str]:
    """Send MAVProxy a command; read until ``needle`` is in ``times`` lines of its answer,
    which it returns."""
    start = len(out.lines)
    proc.stdin.write(command.encode() + b"\n")
    out.until(needle, times, start)
    return out.lines[start:]


def _pymavlink_download(port: int, mission_type: int) -> list:
    """The items stored on the vehicle, downloaded on the other (API) link by pymavlink."""
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=246,
                                      source_component=190, dialect="common")
    try:
        assert conn.wait_heartbeat(timeout=20) is not None
        conn.mav.mission_request_list_send(1, 1, mission_type)
        count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
        items = []
        for seq in range(count.count):
            conn.mav.mission_request_int_send(1, 1, seq, mission_type)
            items.append(conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5))
        conn.mav.mission_ack_send(1, 1, 0, mission_type)
        return items
    finally:
        conn.close()


@pytest.mark.slow
def test_mavproxy_wp_load_list_and_fence_load(tmp_path):
    pytest.importorskip("MAVProxy")
    (tmp_path / "mission.txt").write_text(WPL)
    (tmp_path / "fence.txt").write_text(FENCE_WPL)
    v = start_vehicle(speedup=1.0)
    proc = _mavproxy(v.gcs_client_port, tmp_path)
    out = _Lines(proc)
    try:
        out.until("Received", timeout_s=60)  # the parameters: MAVProxy is ready
        _ask(proc, out, "wp load mission.txt", "Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        listed = [line for line in _ask(proc, out, "wp list", " p1=", 4) if " p1=" in line]
        _ask(proc, out, "fence load fence.txt", "Got MISSION_ACK: TYPE_FENCE: ACCEPTED")
        _ask(proc, out, "fence list", " p1=", 5)
        mission = _pymavlink_download(v.api_client_port, MISSION)
        fence = _pymavlink_download(v.api_client_port, FENCE)
    finally:
        stop_client(proc)
        v.stop()
    # MAVProxy's own list (command, frame, lat, lon, alt) of what it downloaded
    assert [line.split()[-11:-6] for line in listed] == [
        ["16", "5", "47.3977420000", "8.5455940000", "488.000000"],
        ["22", "6", "47.3977420000", "8.5455940000", "5.000000"],
        ["16", "6", "47.3979000000", "8.5459000000", "8.000000"],
        ["20", "2", "0.0000000000", "0.0000000000", "0.000000"]], "".join(listed)
    assert [(it.command, it.frame) for it in mission] == [(16, 5), (22, 6), (16, 6), (20, 2)]
    assert [(it.x, it.y) for it in mission[:3]] == [(473977420, 85455940)] * 2 + [
        (473979000, 85459000)]
    assert mission[0].z == 488.0 and mission[2].param2 == 2.0
    assert [it.command for it in fence] == [5001] * 4 + [5004]
    assert fence[4].param1 == 7.5 and fence[0].param1 == 4.0
