"""MAVLink 2 signing keys: a 32-byte secret as 64 hex digits, or a passphrase.

A passphrase is hashed with SHA-256, as MAVProxy's ``signing setup PASSPHRASE`` does,
so the same ``--signing-key`` works for ``mintime sim``, ``mintime fly`` and MAVProxy.
"""

from __future__ import annotations

import hashlib
import re

#: Messages accepted unsigned on a signed link (as PX4 does).
UNSIGNED_ALLOWED = frozenset({0, 109})  # HEARTBEAT, RADIO_STATUS


def parse_signing_key(text: str) -> bytes:
    """The 32-byte secret for a hex key or a passphrase (ValueError if empty)."""
    text = text.strip()
    if not text:
        raise ValueError("signing key is empty")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()
