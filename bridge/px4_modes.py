"""PX4's flight modes as the companion sees them on the wire: the one place they are named.

PX4 packs its mode into HEARTBEAT's ``custom_mode`` as ``main << 16 | sub << 24`` and
takes a new one from ``MAV_CMD_DO_SET_MODE`` (param1 ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``,
param2 the main mode, param3 the sub mode). The numbers are PX4's
(``src/modules/commander/px4_custom_mode.h``), under the names pymavlink's ``px4_map``
gives them (kept here so that reading a mode does not import ``mavutil``, whose import
loads pymavlink's every-dialect module, 9 MB); the names shown to people are
QGroundControl's (``LOITER`` is "HOLD"). Reading a mode imports nothing of pymavlink:
the analysis of a PX4 ULog names modes with this module and never loads pymavlink's
``common`` (about 10 MB resident).
"""

from __future__ import annotations

_MAIN_AUTO = 4   # PX4_CUSTOM_MAIN_MODE_AUTO
#: PX4's modes: name -> (main mode, sub mode)
PX4_MODES = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "ACRO": (5, 0),
    "OFFBOARD": (6, 0), "STABILIZED": (7, 0), "RATTITUDE": (8, 0),
    "TAKEOFF": (_MAIN_AUTO, 2), "LOITER": (_MAIN_AUTO, 3), "MISSION": (_MAIN_AUTO, 4),
    "RTL": (_MAIN_AUTO, 5), "LAND": (_MAIN_AUTO, 6), "RTGS": (_MAIN_AUTO, 7),
    "FOLLOWME": (_MAIN_AUTO, 8),
}
#: QGroundControl's names for PX4_MODES's entries
_SHOWN = {"LOITER": "HOLD"}


def custom_mode(name: str) -> int:
    """HEARTBEAT.custom_mode of PX4 mode ``name`` (a ``PX4_MODES`` key)."""
    main, sub = PX4_MODES[name]
    return main << 16 | sub << 24


def set_mode_params(name: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1..3 that switch a PX4 vehicle to ``name``."""
    from pymavlink.dialects.v20 import common as m  # here: only commanding needs it

    main, sub = PX4_MODES[name]
    return m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub


OFFBOARD = custom_mode("OFFBOARD")
HOLD = custom_mode("LOITER")
LAND = custom_mode("LAND")
TAKEOFF = custom_mode("TAKEOFF")
MISSION = custom_mode("MISSION")
RTL = custom_mode("RTL")

MODE_NAMES = {custom_mode(name): _SHOWN.get(name, name) for name in PX4_MODES}
MODE_NAMES[_MAIN_AUTO << 16 | 1 << 24] = "READY"   # PX4_CUSTOM_SUB_MODE_AUTO_READY


def mode_name(mode: int) -> str:
    """The PX4 mode a HEARTBEAT's ``custom_mode`` names, as a person reads it."""
    return MODE_NAMES.get(mode, f"custom_mode {mode}")
