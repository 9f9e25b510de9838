"""PX4's flight modes as the companion sees them on the wire: the one place they are named.

PX4 packs its mode into HEARTBEAT's ``custom_mode`` as ``main << 16 | sub << 24`` and
takes a new one from ``MAV_CMD_DO_SET_MODE`` (param1 ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``,
param2 the main mode, param3 the sub mode). The numbers are pymavlink's ``px4_map``; the
names shown to people are QGroundControl's (``LOITER`` is "HOLD").
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as m

#: QGroundControl's names for pymavlink's px4_map entries
_SHOWN = {"LOITER": "HOLD"}


def custom_mode(name: str) -> int:
    """HEARTBEAT.custom_mode of PX4 mode ``name`` (a pymavlink px4_map key)."""
    _, main, sub = mavutil.px4_map[name]
    return main << 16 | sub << 24


def set_mode_params(name: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1..3 that switch a PX4 vehicle to ``name``."""
    _, main, sub = mavutil.px4_map[name]
    return m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub


OFFBOARD = custom_mode("OFFBOARD")
HOLD = custom_mode("LOITER")
LAND = custom_mode("LAND")
TAKEOFF = custom_mode("TAKEOFF")
MISSION = custom_mode("MISSION")
RTL = custom_mode("RTL")

MODE_NAMES = {custom_mode(name): _SHOWN.get(name, name) for name in mavutil.px4_map}
MODE_NAMES[mavutil.PX4_CUSTOM_MAIN_MODE_AUTO << 16
           | mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY << 24] = "READY"  # not in px4_map


def mode_name(mode: int) -> str:
    """The PX4 mode a HEARTBEAT's ``custom_mode`` names, as a person reads it."""
    return MODE_NAMES.get(mode, f"custom_mode {mode}")
