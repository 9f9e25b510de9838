"""MAV_RESULT, the vehicle's answer to a command (COMMAND_ACK.result), by name: how a
refusal is said to the user and in the log's timeline.

The names are pymavlink's own (``MAV_RESULT_DENIED`` → ``DENIED``), so a result added to
MAVLink's common.xml is named without a change here. This module imports only pymavlink,
so the analysis reads it without loading the link.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as m

#: MAV_RESULT value → its name without the ``MAV_RESULT_`` prefix
RESULT_NAMES: dict[int, str] = {
    value: entry.name.removeprefix("MAV_RESULT_")
    for value, entry in m.enums["MAV_RESULT"].items() if entry.name != "MAV_RESULT_ENUM_END"}
