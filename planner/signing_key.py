"""MAVLink 2 signing keys as given on a command line (``--signing-key``): the one reading
of the vehicle (``mintime sim``) and the companion (``mintime fly``), so that the same
text signs both ends of a link.

A key is the 32-byte secret as 64 hex digits, or a passphrase hashed with SHA-256 as
MAVProxy's ``signing setup PASSPHRASE`` does, so the same key also works for MAVProxy
(https://mavlink.io/en/guide/message_signing.html). Whitespace around it is ignored.
"""

from __future__ import annotations

import hashlib
import re


def parse_signing_key(text: str) -> bytes:
    """The 32-byte secret of ``text``: 64 hex digits (either case) taken as the secret,
    anything else as a UTF-8 passphrase and hashed with SHA-256. ValueError ("signing key
    is empty") if ``text`` is empty or whitespace only: hashed, it would be a key that
    everyone knows."""
    text = text.strip()
    if not text:
        raise ValueError("signing key is empty")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()
