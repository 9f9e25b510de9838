"""The bridge and the vehicle read ``--signing-key`` the same way."""

from __future__ import annotations

import subprocess
import sys

import pytest

from bridge.cli import parse_key
from sim.mavlink.signing import parse_signing_key


@pytest.mark.parametrize("text", ["00" * 32, "AbCd" * 16, "correct horse", "  padded  ",
                                  "0" * 63])
def test_a_key_is_the_same_secret_for_the_bridge_and_the_vehicle(text):
    assert parse_key(text) == parse_signing_key(text)
    assert len(parse_key(text)) == 32


@pytest.mark.parametrize("text", [" ", "\t\n  "])
def test_a_key_of_whitespace_only_is_refused_by_both(text):
    with pytest.raises(ValueError, match="empty"):
        parse_signing_key(text)
    with pytest.raises(ValueError, match="empty"):
        parse_key(text)


def test_fly_refuses_a_whitespace_key_before_connecting():
    run = subprocess.run([sys.executable, "-m", "tools.cli", "fly", "fast_2d", "--url",
                          "udpin:127.0.0.1:9", "--signing-key", "   "],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1] == \
        "mintime fly: error: --signing-key: the signing key is empty"
