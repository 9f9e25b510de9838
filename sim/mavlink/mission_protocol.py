"""The MAVLink mission protocol on the vehicle: mission, fence and rally-point upload,
download, clear, current item and progress (https://mavlink.io/en/services/mission.html),
as PX4's ``mavlink_mission.cpp`` answers it.

Upload (GCS → vehicle), for ``mission_type`` MISSION (0), FENCE (1) and RALLY (2)::

    MISSION_COUNT(n) → MISSION_REQUEST_INT(0) → MISSION_ITEM_INT(0) → ... → MISSION_ACK

Requests, ACKs and counts go to the exact sysid/compid of the client, on its link (MAVProxy
ignores messages addressed to 0/0). Each item is checked as it arrives
(``sim/mavlink/mission_convert.py``); the first refusal ends the upload with its
``MAV_MISSION_RESULT``. The plan in force changes only when an upload is complete and every
item valid: then it is converted around the vehicle's home and handed to the vehicle
(``Vehicle.load_mission`` / ``load_fence``) with its id (a CRC-32 of the items, as PX4;
an unchanged plan is not reloaded). Until then, and after any failure, the old plan stays.

- Timing (the spec's defaults, on the vehicle's clock ``sim.t_s``, checked every server
  step): an item not received ``ITEM_TIMEOUT_S`` (250 ms) after its request is requested
  again, up to ``MAX_RETRIES`` (5) times; after that (1.5 s of silence) the vehicle gives
  up by itself (STATUSTEXT and MISSION_ACK OPERATION_CANCELLED). An item out of sequence
  is dropped and the expected one requested again (the spec: recoverable, not an error);
  one beyond the announced count ends the upload with MAV_MISSION_INVALID_SEQUENCE.
- One upload at a time, vehicle-wide. A MISSION_COUNT from another client meanwhile gets
  MAV_MISSION_ERROR and the upload in progress goes on: that is what PX4 answers
  (``handle_mission_count``: "Request from another partner while receiving"), not
  MAV_MISSION_DENIED. The same client repeating its MISSION_COUNT before item 0 arrived
  restarts the upload (its first request was lost); later, it gets MAV_MISSION_ERROR.
- More than ``MAX_ITEMS`` items (2000 mission; 64 fence and 32 rally points, PX4 SITL's
  limits, measured: ``docs/px4-wire.md``): MAV_MISSION_NO_SPACE. A count of 0 clears the
  plan (accepted). Any other type: MAV_MISSION_UNSUPPORTED.
- RALLY points (``NAV_RALLY_POINT`` items in a global frame) are stored, downloaded and
  cleared as PX4 does, and their id goes in MISSION_CURRENT's ``rally_points_id``; the
  vehicle does not fly to them (its RTL returns home).
- The last item sent again after the final ACK (the ACK was lost) gets the ACK again.

Download (vehicle → GCS): MISSION_REQUEST_LIST → MISSION_COUNT (with ``opaque_id``) →
MISSION_REQUEST_INT / MISSION_REQUEST (either; the answer is always MISSION_ITEM_INT, with
the ``_INT`` frame aliases, as PX4) → the client's MISSION_ACK. Requests are answered in
any order and several may be in flight (MAVProxy asks for up to 5 at once), from the
plan as it was at the client's MISSION_REQUEST_LIST. A request for a seq that does not
exist: MAV_MISSION_INVALID_SEQUENCE.

MISSION_CLEAR_ALL clears one type (MAV_MISSION_TYPE_ALL, 255: all three);
MISSION_SET_CURRENT goes to ``Vehicle.set_mission_current`` and is answered by a
MISSION_CURRENT on every link (a STATUSTEXT if refused). MISSION_CURRENT (``seq``,
``total``, ``mission_state`` and MAVLink 2's ``mission_id``, ``fence_id``,
``rally_points_id``, built with the generated dialect of ``planner/mavlink_dialect.py``) is a
1 Hz telemetry stream on every link (``telemetry.STREAMS``); MISSION_ITEM_REACHED goes to
every link once for each seq the navigator appends to ``Vehicle.reached``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as m

from planner.mavlink_dialect import plan_ids_dialect
from sim.mavlink import mission_convert as conv
from sim.mavlink.link import MavlinkLink
from sim.mavlink.mission_convert import FENCE, MISSION, RALLY, ItemError, WireItem
from sim.mission_items import FenceAreas, NavItem
from sim.modes import FlightMode

MAX_MISSION_ITEMS = 2000
MAX_FENCE_ITEMS = 64      # PX4's DM_KEY_FENCE_POINTS_MAX
MAX_RALLY_ITEMS = 32      # PX4's DM_KEY_SAFE_POINTS_MAX
MAX_ITEMS = {MISSION: MAX_MISSION_ITEMS, FENCE: MAX_FENCE_ITEMS, RALLY: MAX_RALLY_ITEMS}
ITEM_TIMEOUT_S = 0.25   # vehicle s before an item is requested again (the spec's default)
MAX_RETRIES = 5         # requests again before the vehicle gives up (the spec's default)
MAX_DOWNLOADS = 16      # clients whose download snapshot is kept at once
UINT16_MAX = 65535      # MISSION_CURRENT.total with no mission (the spec, as PX4)
NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally points"}

#: the mission protocol's messages, by id (the server hands them to ``handle``)
MESSAGE_IDS = (m.MAVLINK_MSG_ID_MISSION_COUNT, m.MAVLINK_MSG_ID_MISSION_ITEM_INT,
               m.MAVLINK_MSG_ID_MISSION_ITEM, m.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
               m.MAVLINK_MSG_ID_MISSION_REQUEST_INT, m.MAVLINK_MSG_ID_MISSION_REQUEST,
               m.MAVLINK_MSG_ID_MISSION_ACK, m.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
               m.MAVLINK_MSG_ID_MISSION_SET_CURRENT)

Partner = tuple[MavlinkLink, int, int]   # (link, sysid, compid) of a client


@dataclass
class StoredPlan:
    """A plan in force: its items as uploaded and its opaque id (0: none)."""

    items: tuple[WireItem, ...] = ()
    plan_id: int = 0


@dataclass
class Upload:
    """An upload in progress (vehicle times in s)."""

    partner: Partner
    mission_type: int
    count: int
    next_seq: int = 0
    items: list[WireItem] = field(default_factory=list)
    nav: list[NavItem] = field(default_factory=list)
    requested_at_s: float = 0.0
    retries: int = 0


class MissionProtocol:
    """The vehicle's end of the mission protocol, for one ``VehicleServer``."""

    def __init__(self, server) -> None:
        self.server = server
        self.dialect = plan_ids_dialect()
        self.plans = {MISSION: StoredPlan(), FENCE: StoredPlan(), RALLY: StoredPlan()}
        self.upload: Upload | None = None
        self.reached_sent = 0   # entries of vehicle.reached already announced
        self._downloads: dict[tuple, tuple[WireItem, ...]] = {}
        self._last_upload: tuple | None = None   # (partner, type, last seq, plan id)
        self._handlers = {
            m.MAVLINK_MSG_ID_MISSION_COUNT: self._on_count,
            m.MAVLINK_MSG_ID_MISSION_ITEM_INT: self._on_item,
            m.MAVLINK_MSG_ID_MISSION_ITEM: self._on_item,
            m.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_request_list,
            m.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_request,
            m.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_request,
            m.MAVLINK_MSG_ID_MISSION_ACK: self._on_ack,
            m.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_clear_all,
            m.MAVLINK_MSG_ID_MISSION_SET_CURRENT: self._on_set_current,
        }

    # -- what the server calls ----------------------------------------------------------

    def handle(self, link: MavlinkLink, msg) -> None:
        """One mission-protocol message from a client on ``link``."""
        self._handlers[msg.get_msgId()](link, msg)

    def tick(self) -> None:
        """Upload timeouts and MISSION_ITEM_REACHED: what falls due on the vehicle's clock.

        The server's step calls it when there is something to do: an upload in progress
        (``upload``) or entries of ``Vehicle.reached`` not yet announced (``reached_sent``).
        """
        up = self.upload
        if up is not None and self.server.sim.t_s - up.requested_at_s >= ITEM_TIMEOUT_S:
            if up.retries >= MAX_RETRIES:
                self._end_upload(m.MAV_MISSION_OPERATION_CANCELLED,
                                 f"upload timed out at item {up.next_seq}")
            else:
                up.retries += 1
                self._request(up)
        reached = self.server.sim.vehicle.reached
        if len(reached) < self.reached_sent:   # a new list (a new mission)
            self.reached_sent = 0
        while self.reached_sent < len(reached):
            self.server._send_all(m.MAVLink_mission_item_reached_message(
                reached[self.reached_sent]))
            self.reached_sent += 1

    def mission_current(self):
        """MISSION_CURRENT now, with the plan ids (MAVLink 2 extension fields) and, as PX4,
        ``mission_mode`` 1 in Mission mode, 2 (suspended) otherwise."""
        v = self.server.sim.vehicle
        total = len(self.plans[MISSION].items)
        return self.dialect.MAVLink_mission_current_message(
            v.mission_seq, total if total else UINT16_MAX, int(v.mission_state),
            1 if v.status.mode is FlightMode.MISSION else 2, v.mission_id, v.fence_id,
            self.plans[RALLY].plan_id)

    # -- sending ------------------------------------------------------------------------

    def _ack(self, partner: Partner, result: int, mission_type: int, opaque_id: int = 0) -> None:
        link, sysid, compid = partner
        link.send(self.dialect.MAVLink_mission_ack_message(sysid, compid, result, mission_type,
                                                           opaque_id))

    def _request(self, up: Upload) -> None:
        link, sysid, compid = up.partner
        link.send(m.MAVLink_mission_request_int_message(sysid, compid, up.next_seq,
                                                        up.mission_type))
        up.requested_at_s = self.server.sim.t_s

    def _refuse(self, text: str) -> None:
        self.server.statustext(text, m.MAV_SEVERITY_WARNING)

    def _broadcast_current(self) -> None:
        self.server._send_all(self.mission_current())

    # -- upload -------------------------------------------------------------------------

    def _on_count(self, link: MavlinkLink, msg) -> None:
        partner = (link, msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        up = self.upload
        if up is not None:
            if up.partner == partner and up.next_seq == 0:
                self.upload = None   # our first request was lost: start again
            else:
                self._ack(partner, m.MAV_MISSION_ERROR, mtype)
                self._refuse("mission upload refused: another in progress"
                             if up.partner != partner else "mission upload busy")
                return
        if mtype not in MAX_ITEMS:
            self._ack(partner, m.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if msg.count > MAX_ITEMS[mtype]:
            self._ack(partner, m.MAV_MISSION_NO_SPACE, mtype)
            self._refuse(f"{NAMES[mtype]}: {msg.count} items, at most {MAX_ITEMS[mtype]}")
            return
        if msg.count == 0:
            self._clear(mtype)
            self._ack(partner, m.MAV_MISSION_ACCEPTED, mtype)
            return
        self.upload = Upload(partner, mtype, msg.count)
        self._request(self.upload)

    def _on_item(self, link: MavlinkLink, msg) -> None:
        partner = (link, msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        up = self.upload
        if up is None or up.partner != partner:
            last = self._last_upload
            if up is None and last is not None and last[:3] == (partner, mtype, msg.seq):
                self._ack(partner, m.MAV_MISSION_ACCEPTED, mtype, last[3])  # ACK was lost
            else:
                self._ack(partner, m.MAV_MISSION_ERROR, mtype)
            return
        if mtype != up.mission_type:
            self._ack(partner, m.MAV_MISSION_ERROR, mtype)
            return
        if msg.seq >= up.count:
            self._end_upload(m.MAV_MISSION_INVALID_SEQUENCE,
                             f"item {msg.seq} beyond the {up.count} announced")
            return
        if msg.seq != up.next_seq:   # out of sequence: dropped, the expected one asked again
            up.retries = 0
            self._request(up)
            return
        try:
            item = conv.wire_item(msg)
            if mtype == MISSION:
                nav = conv.nav_item(item, self.server.home)
            elif mtype == FENCE:
                conv.check_fence_item(item)
            else:
                conv.check_rally_item(item)
        except ItemError as exc:
            self._end_upload(exc.result, exc.reason)
            return
        up.items.append(item)
        if mtype == MISSION:
            up.nav.append(nav)
        up.next_seq += 1
        up.retries = 0
        if up.next_seq < up.count:
            self._request(up)
        else:
            self._complete(up)

    def _complete(self, up: Upload) -> None:
        items = tuple(up.items)
        fence = None
        if up.mission_type == FENCE:
            try:
                fence = conv.fence_areas(items, self.server.home)
            except ItemError as exc:
                self._end_upload(exc.result, exc.reason)
                return
        new_id = conv.plan_id(items)
        if new_id != self.plans[up.mission_type].plan_id:   # unchanged: not reloaded (PX4)
            vehicle = self.server.sim.vehicle
            try:
                if fence is not None:
                    vehicle.load_fence(fence, new_id)
                elif up.mission_type == MISSION:
                    vehicle.load_mission(tuple(up.nav), new_id)
                    current = [it.seq for it in items if it.current]
                    if current and current[0] != vehicle.mission_seq:
                        vehicle.set_mission_current(current[0])
            except Exception as exc:  # noqa: BLE001 - a refusal is an answer, not a crash
                self._end_upload(m.MAV_MISSION_ERROR, f"not loaded: {exc}")
                return
            self.plans[up.mission_type] = StoredPlan(items, new_id)
            self._downloads.clear()
        self.upload = None
        self._last_upload = (up.partner, up.mission_type, up.count - 1, new_id)
        self._ack(up.partner, m.MAV_MISSION_ACCEPTED, up.mission_type, new_id)
        self._broadcast_current()

    def _end_upload(self, result: int, reason: str) -> None:
        """End the upload in progress without touching the plan in force."""
        up = self.upload
        self.upload = None
        self._ack(up.partner, result, up.mission_type)
        self._refuse(f"{NAMES[up.mission_type]}: {reason}")

    # -- download -----------------------------------------------------------------------

    @staticmethod
    def _download_key(partner: Partner, mtype: int) -> tuple:
        link, sysid, compid = partner
        return (link.name, sysid, compid, mtype)

    def _download_plan(self, link: MavlinkLink, msg):
        """(partner, mission type, stored plan) of a download request, or None when the
        type is not kept (answered UNSUPPORTED)."""
        partner = (link, msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        plan = self.plans.get(mtype)
        if plan is None:
            self._ack(partner, m.MAV_MISSION_UNSUPPORTED, mtype)
            return None
        return partner, mtype, plan

    def _on_request_list(self, link: MavlinkLink, msg) -> None:
        found = self._download_plan(link, msg)
        if found is None:
            return
        partner, mtype, plan = found
        if len(self._downloads) >= MAX_DOWNLOADS:
            self._downloads.pop(next(iter(self._downloads)))
        self._downloads[self._download_key(partner, mtype)] = plan.items
        link.send(self.dialect.MAVLink_mission_count_message(
            partner[1], partner[2], len(plan.items), mtype, plan.plan_id))

    def _on_request(self, link: MavlinkLink, msg) -> None:
        found = self._download_plan(link, msg)
        if found is None:
            return
        partner, mtype, plan = found
        key = self._download_key(partner, mtype)
        items = self._downloads.get(key, plan.items)
        if not 0 <= msg.seq < len(items):
            self._downloads.pop(key, None)
            self._ack(partner, m.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[msg.seq]
        # PX4 marks the item whose seq is the mission's current one, in any plan type.
        current = int(it.seq == self.server.sim.vehicle.mission_seq)
        link.send(m.MAVLink_mission_item_int_message(
            partner[1], partner[2], it.seq, conv.download_frame(it.frame), it.command, current,
            it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
            mtype))

    def _on_ack(self, link: MavlinkLink, msg) -> None:
        partner = (link, msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        up = self.upload
        if up is not None and up.partner == partner and up.mission_type == mtype:
            self.upload = None   # the client cancels its upload (any ACK it sends us)
            self._refuse(f"{NAMES[mtype]}: upload cancelled by the client")
            return
        self._downloads.pop(self._download_key(partner, mtype), None)   # download done

    # -- clear, current -----------------------------------------------------------------

    def _clear(self, mtype: int) -> None:
        self.plans[mtype] = StoredPlan()
        self._downloads.clear()
        vehicle = self.server.sim.vehicle
        if mtype == MISSION:
            vehicle.load_mission((), 0)
        elif mtype == FENCE:
            vehicle.load_fence(FenceAreas(), 0)
        self._broadcast_current()

    def _on_clear_all(self, link: MavlinkLink, msg) -> None:
        partner = (link, msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        if mtype not in MAX_ITEMS and mtype != conv.ALL:
            self._ack(partner, m.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if self.upload is not None:   # PX4 ignores it while busy; say so
            self._ack(partner, m.MAV_MISSION_ERROR, mtype)
            self._refuse("mission clear refused: upload in progress")
            return
        for t in (MISSION, FENCE, RALLY) if mtype == conv.ALL else (mtype,):
            self._clear(t)
        self._ack(partner, m.MAV_MISSION_ACCEPTED, mtype)

    def _on_set_current(self, _link: MavlinkLink, msg) -> None:
        res = self.server.sim.vehicle.set_mission_current(msg.seq)
        if not res.accepted:
            self._refuse(f"mission: {res.reason}")
        self._broadcast_current()
