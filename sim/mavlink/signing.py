"""MAVLink 2 signing on the vehicle's links: what is accepted unsigned. The key itself is
read by ``planner.signing_key.parse_signing_key``, as the companion reads it.
"""

from __future__ import annotations

from planner.signing_key import parse_signing_key

__all__ = ["UNSIGNED_ALLOWED", "parse_signing_key"]

#: Messages accepted unsigned on a signed link (as PX4 does).
UNSIGNED_ALLOWED = frozenset({0, 109})  # HEARTBEAT, RADIO_STATUS
