"""The MAVLink mission protocol, client side: download (and upload) a vehicle's mission
or fence as a ground station does (https://mavlink.io/en/services/mission.html).

Download: MISSION_REQUEST_LIST → MISSION_COUNT → MISSION_REQUEST_INT per item →
MISSION_ITEM_INT → our MISSION_ACK. Upload: MISSION_COUNT → the vehicle's
MISSION_REQUEST_INT per item → our MISSION_ITEM_INT → its MISSION_ACK. Every step is
resent after ``RETRY_S`` of the link's clock (wall time, or vehicle time in lockstep),
up to ``RETRIES`` times, as MAVSDK does (0.5 s, 5 tries); a vehicle that answers with
an error result ends the transfer with that result named.

Items come back as :class:`planner.mission_items.MissionItem` (degrees, metres), the
form every mission source is converted from.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as m

from bridge.link_errors import LinkError
from bridge.vehicle_link import AUTOPILOT_COMPONENT, VehicleLink
from planner.mission_items import MissionItem

RETRY_S = 0.5
RETRIES = 5
MISSION, FENCE = m.MAV_MISSION_TYPE_MISSION, m.MAV_MISSION_TYPE_FENCE
RESULT_NAMES = {k: v.name for k, v in m.enums["MAV_MISSION_RESULT"].items()}


class MissionTransferError(LinkError):
    """A transfer the vehicle refused or never completed."""


def _for_us(link: VehicleLink, msg) -> bool:
    tc = getattr(msg, "target_component", 0)
    return tc in (0, link.transport.mav.srcComponent)


def _wait(link: VehicleLink, kinds: tuple[str, ...], match, timeout_s: float):
    """The first mission message of ``kinds`` for which ``match(msg)``, or None."""
    deadline = link.monotonic() + timeout_s
    while True:
        inbox = link.mission_inbox
        while inbox:
            msg = inbox.popleft()
            if msg.get_type() in kinds and _for_us(link, msg) and match(msg):
                return msg
        remaining = deadline - link.monotonic()
        if remaining <= 0:
            return None
        link.poll(min(remaining, 0.05))


def _request(link: VehicleLink, request, kinds: tuple[str, ...], match):
    """Send ``request`` and wait for its answer, resent every ``RETRY_S`` up to
    ``RETRIES`` times; the answer, or None."""
    for _ in range(RETRIES):
        link.send(request)
        reply = _wait(link, kinds, match, RETRY_S)
        if reply is not None:
            return reply
    return None


def _ack_error(msg, mission_type: int, what: str) -> None:
    if msg.get_type() == "MISSION_ACK" and msg.type != m.MAV_MISSION_ACCEPTED and \
            getattr(msg, "mission_type", 0) == mission_type:
        raise MissionTransferError(f"{what}: the vehicle answered "
                                   f"{RESULT_NAMES.get(msg.type, msg.type)}")


def download(link: VehicleLink, mission_type: int = MISSION) -> list[MissionItem]:
    """The vehicle's stored mission (or fence, or rally points) as items."""
    what = f"downloading the {'fence' if mission_type == FENCE else 'mission'}"
    tgt = (link.target, AUTOPILOT_COMPONENT)
    link.mission_inbox.clear()
    count_msg = _request(link, m.MAVLink_mission_request_list_message(*tgt, mission_type),
                         ("MISSION_COUNT", "MISSION_ACK"),
                         lambda msg: getattr(msg, "mission_type", 0) == mission_type)
    if count_msg is None:
        raise MissionTransferError(f"{what}: no MISSION_COUNT after {RETRIES} requests")
    _ack_error(count_msg, mission_type, what)
    if count_msg.get_type() == "MISSION_ACK":
        raise MissionTransferError(f"{what}: the vehicle answered with an ACK, no count")
    items = []
    for seq in range(count_msg.count):
        item = _request(link, m.MAVLink_mission_request_int_message(*tgt, seq, mission_type),
                        ("MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"),
                        lambda msg, s=seq: msg.get_type() == "MISSION_ACK" or msg.seq == s)
        if item is None:
            raise MissionTransferError(f"{what}: item {seq} of {count_msg.count} never came")
        _ack_error(item, mission_type, what)
        items.append(_item(item, mission_type))
    link.send(m.MAVLink_mission_ack_message(*tgt, m.MAV_MISSION_ACCEPTED, mission_type))
    return items


def _item(msg, mission_type: int) -> MissionItem:
    if msg.get_type() == "MISSION_ITEM_INT":
        lat = math.nan if msg.x == INT32_MAX else msg.x * 1e-7
        lon = math.nan if msg.y == INT32_MAX else msg.y * 1e-7
    else:
        lat, lon = float(msg.x), float(msg.y)
    return MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3,
                       msg.param4, lat, lon, msg.z, msg.autocontinue, mission_type)


def upload(link: VehicleLink, items: list[MissionItem], mission_type: int = MISSION) -> None:
    """Store ``items`` on the vehicle (replacing its mission or fence)."""
    what = f"uploading the {'fence' if mission_type == FENCE else 'mission'}"
    tgt = (link.target, AUTOPILOT_COMPONENT)
    link.mission_inbox.clear()
    link.send(m.MAVLink_mission_count_message(*tgt, len(items), mission_type))
    tries, asked = 0, False
    while True:
        msg = _wait(link, ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"),
                    lambda msg: getattr(msg, "mission_type", 0) == mission_type, RETRY_S)
        if msg is None:
            tries += 1
            if tries >= RETRIES:
                raise MissionTransferError(f"{what}: the vehicle stopped asking for items")
            if not asked:  # the count itself may have been lost
                link.send(m.MAVLink_mission_count_message(*tgt, len(items), mission_type))
            continue
        tries, asked = 0, True
        if msg.get_type() == "MISSION_ACK":
            _ack_error(msg, mission_type, what)
            return
        if not 0 <= msg.seq < len(items):
            raise MissionTransferError(f"{what}: the vehicle asked for item {msg.seq} of "
                                       f"{len(items)}")
        it = items[msg.seq]
        link.send(m.MAVLink_mission_item_int_message(
            *tgt, msg.seq, it.frame, it.command, int(msg.seq == 0), it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, _scaled(it.lat_deg),
            _scaled(it.lon_deg), it.alt_m, mission_type))


#: MISSION_ITEM_INT's x/y for "not set" (a LAND "here"): the float item's NaN
INT32_MAX = 2**31 - 1


def _scaled(deg: float) -> int:
    return int(round(deg * 1e7)) if math.isfinite(deg) else INT32_MAX
