"""``--signing-key`` is read by one parser (``planner.signing_key``), for the vehicle
(``mintime sim``) and the companion (``mintime fly``) alike."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest

from planner.signing_key import parse_signing_key


@pytest.mark.parametrize("text", ["00" * 32, "AbCd" * 16, "  " + "ab" * 32 + "\n"])
def test_64_hex_digits_are_the_secret(text):
    assert parse_signing_key(text) == bytes.fromhex(text.strip())


@pytest.mark.parametrize("text", ["correct horse", "  padded  ", "0" * 63, "0" * 65,
                                  "g" * 64, "clé"])
def test_anything_else_is_a_passphrase_hashed_as_mavproxy_does(text):
    key = parse_signing_key(text)
    assert key == hashlib.sha256(text.strip().encode("utf-8")).digest() and len(key) == 32


@pytest.mark.parametrize("text", ["", " ", "\t\n  "])
def test_a_key_of_whitespace_only_is_refused(text):
    with pytest.raises(ValueError, match="^signing key is empty$"):
        parse_signing_key(text)


def test_both_sides_read_it_with_the_one_parser():
    from bridge.cli import parse_key
    from sim.mavlink import signing

    assert signing.parse_signing_key is parse_signing_key
    for text in ["00" * 32, "AbCd" * 16, "correct horse", "  padded  ", "0" * 63]:
        assert parse_key(text) == parse_signing_key(text)
    assert parse_key(None) is None


@pytest.mark.parametrize("command", ["fly", "sim"])
def test_the_cli_refuses_a_whitespace_key_before_starting(command):
    args = (["fly", "fast_2d", "--url", "udpin:127.0.0.1:9"] if command == "fly"
            else ["sim", "--instance", "97"])
    run = subprocess.run([sys.executable, "-m", "tools.cli", *args, "--signing-key", "   "],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith(f"mintime {command}: error: --signing-key: ")
    assert last.endswith("signing key is empty"), last
