"""The ULog reader on damaged files, as a killed logger, a bad card or another tool leave
them: cut at every byte of a stretch and at random, bytes flipped at random, a format
definition that lies about its messages, a message header that lies about its size.
Never a traceback (a log is analysed, or refused in one line: ``LogFileError``), never a
hang (each test runs under a deadline), and what was read before the damage is kept.

The log is the v1.14 flight of ``px4_ulog_shapes`` (153 kB, 2282 data messages), written
by pyulog's writer; ``ulog_writer.records`` frames it independently of the reader.
"""

from __future__ import annotations

import contextlib
import json
import random
import signal
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from px4_ulog_shapes import flight
from ulog_writer import records, write_ulog

from tools.analysis.log_format import LogFileError
from tools.analysis.summary import analyze
from tools.analysis.ulog_reader import read_ulog

ROOT = Path(__file__).resolve().parents[1]
DATA = ord("D")
#: the most a test here may take (s of wall time): past it, a hang
DEADLINE_S = 60


class Hang(BaseException):
    """A block ran past its deadline (a BaseException: no ``except Exception`` in the
    reader or the analysis takes it for a damaged log)."""


@contextlib.contextmanager
def deadline(seconds: int = DEADLINE_S):
    """Fail the test (``Hang``) if the block runs ``seconds`` or more."""
    def expired(_signum, _frame):
        raise Hang(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> tuple[bytes, list[tuple[int, int, int]], dict[str, int]]:
    """The log's bytes, its records (offset, size, type) and each topic's data messages."""
    spec = flight("v1.14")
    path = write_ulog(tmp_path_factory.mktemp("ulog") / "flight.ulg", spec)
    data = path.read_bytes()
    return data, records(data), {t.name: len(t.columns["timestamp"]) for t in spec.topics}


def _data_before(recs, offset: int) -> int:
    """Data messages wholly before byte ``offset``."""
    return sum(1 for at, size, kind in recs if kind == DATA and at + size <= offset)


def _analysed(path: Path) -> dict | None:
    """The figures of ``path`` as --json prints them, or None where it is refused."""
    try:
        r = analyze(path).result
    except LogFileError as exc:
        assert "\n" not in str(exc)
        return None
    json.dumps(r, allow_nan=False)
    return r


def test_cut_at_every_byte_of_a_stretch(log, tmp_path):
    """Cut inside a message (its header included): partial, read to that message's start,
    every data message before it kept; cut between messages: whole."""
    data, recs, _ = log
    path = tmp_path / "cut.ulg"
    ends = {at + size for at, size, _ in recs}
    second = [at for at, _, kind in recs if kind == DATA][1]
    with deadline():
        for cut in range(second, second + 300):
            path.write_bytes(data[:cut])
            _, rec = read_ulog(path)
            start = max(at for at, _, _ in recs if at <= cut)
            assert rec.complete == (cut in ends), cut
            assert rec.bytes_read == (cut if cut in ends else start), cut
            assert rec.messages == _data_before(recs, cut), cut
            assert rec.complete or f"at byte {start} of {cut}" in rec.stopped_at, cut


@pytest.mark.slow
def test_cut_at_random(log, tmp_path):
    """Analysed as far as it goes; refused in one line where no data message is whole."""
    data, recs, _ = log
    rng = random.Random(29)
    path = tmp_path / "cut.ulg"
    with deadline():
        for cut in sorted(rng.sample(range(1, len(data)), 100)):
            path.write_bytes(data[:cut])
            r = _analysed(path)
            whole = _data_before(recs, cut)
            assert (r is None) == (whole == 0), cut
            assert r is None or r["messages"] == whole, cut


@pytest.mark.slow
@pytest.mark.parametrize("region", ["anywhere", "definitions"])
def test_flipped_bytes(log, tmp_path, region):
    """One to four bits flipped after the magic, anywhere in the file or in its header and
    definitions (and the first data messages): analysed, or refused in one line where the
    flip sets an incompatibility flag the format says a reader must refuse or no data
    message is whole before it; every data message before the first flip kept."""
    data, recs, _ = log
    flags = next(at for at, _, kind in recs if kind == ord("B"))
    incompat = range(flags + 3 + 8, flags + 3 + 16)
    first_data = next(at for at, _, kind in recs if kind == DATA)
    span = range(7, len(data) if region == "anywhere" else first_data + 200)
    rng = random.Random(26)
    path = tmp_path / "flipped.ulg"
    analysed = 0
    with deadline():
        for case in range(150):
            damaged = bytearray(data)
            spots = sorted(rng.sample(span, rng.randint(1, 4)))
            for at in spots:
                damaged[at] ^= 1 << rng.randrange(8)
            path.write_bytes(damaged)
            r = _analysed(path)
            assert r is not None or any(at in incompat for at in spots) or \
                _data_before(recs, spots[0]) == 0, (case, spots)
            assert r is None or r["messages"] >= _data_before(recs, spots[0]), (case, spots)
            analysed += r is not None
    assert analysed > 100


def _figures(path: Path, topics) -> tuple | None:
    """What a read of ``path`` says of the whole file (None: refused)."""
    try:
        ulog, rec = read_ulog(path, topics)
    except LogFileError as exc:
        return ("refused", str(exc))
    return (rec.messages, rec.complete, rec.stopped_at, rec.bytes_read, rec.notes,
            ulog.last_timestamp, ulog.file_corruption)


@pytest.mark.slow
def test_a_filtered_read_says_what_a_whole_read_says(tmp_path):
    """Loading only the topics the analysis reads (``ulog_flight.TOPICS``), the file's
    figures (messages, duration, where it is cut, corruption) are a whole read's, on the
    log as written, cut anywhere and with bits flipped anywhere: the topics left out are
    counted as pyulog would have read them."""
    import numpy as np
    from ulog_writer import Topic

    from tools.analysis.ulog_flight import TOPICS

    spec = flight("v1.14")
    t = spec.topics[0].columns["timestamp"]
    stamps = np.linspace(int(t[0]), int(t[-1]), 600).astype(np.uint64)
    spec.topics.append(Topic("sensor_combined", "uint64_t timestamp;float gyro_rad[3];",
                             {"timestamp": stamps, **{f"gyro_rad[{i}]": np.full(600, 0.1 * i,
                                                                                 np.float32)
                                                      for i in range(3)}}))
    spec.topics.append(Topic("parameter_update", "uint64_t timestamp;uint32_t instance;",
                             {"timestamp": np.array([int(t[-1]) + 5_000_000], np.uint64)}))
    assert {tp.name for tp in spec.topics} - TOPICS == {"sensor_combined", "parameter_update"}
    data = write_ulog(tmp_path / "with_more.ulg", spec).read_bytes()
    rng = random.Random(31)
    path = tmp_path / "damaged.ulg"
    cases = [bytes(data)] + [data[:cut] for cut in rng.sample(range(1, len(data)), 40)]
    for _ in range(120):
        damaged = bytearray(data)
        for at in rng.sample(range(7, len(data)), rng.randint(1, 4)):
            damaged[at] ^= 1 << rng.randrange(8)
        cases.append(bytes(damaged))
    refused = 0
    with deadline():
        for k, case in enumerate(cases):
            path.write_bytes(case)
            whole = _figures(path, None)
            assert _figures(path, TOPICS) == whole, k
            refused += whole[0] == "refused"
    assert refused < len(cases) // 2


def test_a_flipped_bit_in_a_formats_size(log, tmp_path):
    """The first format's size 32 bytes off: pyulog reads on misframed, through the data
    as if it were definitions, to a corrupt message cut by the file's end (which it
    would step back over and read its way to again, forever): refused in one line, as
    nothing was logged that it can frame, at once."""
    data, recs, _ = log
    first_format = next(at for at, _, kind in recs if kind == ord("F"))
    damaged = bytearray(data)
    damaged[first_format] ^= 1 << 5
    path = tmp_path / "format-size.ulg"
    path.write_bytes(damaged)
    with deadline(), pytest.raises(LogFileError, match="no data messages"):
        read_ulog(path)


def _lying_format(data: bytes, recs, topic: str, fields: str) -> bytes:
    """``data`` with ``topic``'s format definition replaced by ``fields``."""
    at, size = next((at, size) for at, size, kind in recs if kind == ord("F") and
                    data[at + 3:].startswith(f"{topic}:".encode()))
    body = f"{topic}:{fields}".encode()
    return data[:at] + struct.pack("<HB", len(body), ord("F")) + body + data[at + size:]


LP = "vehicle_local_position"
_LP_FIELDS = flight("v1.14").topics[0].fields


@pytest.mark.parametrize("lie", [
    _LP_FIELDS + "float extra;",                                    # longer than its data
    _LP_FIELDS.replace("float evv;", ""),                           # shorter
    _LP_FIELDS.replace("uint64_t timestamp;", "uint32_t timestamp;"),
    _LP_FIELDS.replace("uint64_t timestamp;", "uint64_t stamp;"),   # no timestamp
    _LP_FIELDS.replace("float x;", f"{LP} x;"),                     # contains itself
    _LP_FIELDS.replace("float x;", "inner x;"),                     # a type never defined
    _LP_FIELDS.replace("float x;", "float[70000] x;"),              # an impossible array
    _LP_FIELDS.replace("float x;", "float x;float x;"),             # a field twice
    "",                                                             # no fields
], ids=["longer", "shorter", "stamp32", "no-stamp", "itself", "undefined", "array",
        "twice", "empty"])
def test_a_definition_that_lies_about_its_messages(log, tmp_path, lie):
    """Its topic's messages are skipped as corrupt, every other topic's are kept, and the
    analysis names what it lost."""
    data, recs, counts = log
    path = tmp_path / "lying.ulg"
    path.write_bytes(_lying_format(data, recs, LP, lie))
    with deadline():
        ulog, rec = read_ulog(path)
        r = _analysed(path)
    assert {d.name: len(d.data["timestamp"]) for d in ulog.data_list} == {
        k: n for k, n in counts.items() if k != LP}
    assert rec.complete and any("corrupt" in n for n in rec.notes)
    assert r["messages"] == sum(counts.values()) - counts[LP]
    assert LP in r["missing"]["estimate"] and r["flight"]["max_tilt_deg"] is not None


@pytest.mark.parametrize("formats", [{"a": "b x;", "b": "a y;"},
                                     {"a": "b[65535] x;", "b": "float[65535] y;"}],
                         ids=["each-other", "too-many-fields"])
def test_formats_that_contain_each_other_or_nest_too_deep(log, tmp_path, formats):
    """A field of a nested format that contains the first one again, or arrays of arrays
    of billions of fields: that topic is refused, not followed."""
    data, recs, counts = log
    lied = _lying_format(data, recs, LP, _LP_FIELDS.replace("float x;", "a x;"))
    extra = b"".join(struct.pack("<HB", len(f"{k}:{v}"), ord("F")) + f"{k}:{v}".encode()
                     for k, v in formats.items())
    at = next(at for at, _, kind in recs if kind == ord("F"))
    path = tmp_path / "nested.ulg"
    path.write_bytes(lied[:at] + extra + lied[at:])
    with deadline():
        ulog, rec = read_ulog(path)
    assert LP not in {d.name for d in ulog.data_list} and rec.complete
    assert rec.messages == sum(counts.values()) - counts[LP]


def _size_lie(log, tmp_path, size: int, share: float = 0.5) -> tuple[dict, int, int]:
    """The log with the data message at ``share`` of the file saying it is ``size`` bytes
    long (negative: that much shorter than it is): (its figures, that message's offset,
    the data messages before it)."""
    data, recs, _ = log
    at, n = next((at, n) for at, n, kind in recs if kind == DATA and at >= share * len(data))
    claim = n - 3 + size if size < 0 else size
    path = tmp_path / "size.ulg"
    path.write_bytes(data[:at] + struct.pack("<H", claim) + data[at + 2:])
    with deadline():
        r = _analysed(path)
    return r, at, _data_before(recs, at)


@pytest.mark.parametrize("size", [0, 1, 2, 10, -4])
def test_a_message_that_says_it_is_shorter(log, tmp_path, size):
    """Skipped as corrupt; the messages before it kept, and the reader finds the framing
    again after it."""
    r, _, before = _size_lie(log, tmp_path, size)
    assert r["messages"] > before and any("corrupt" in x for x in r["reader_notes"])
    assert r["complete"] or "damaged message's size" in r["stopped_at"]


def test_a_message_that_says_it_runs_into_the_next(log, tmp_path):
    """It swallows the messages after it (skipped as corrupt); those before are kept."""
    r, _, before = _size_lie(log, tmp_path, 9999)
    assert r["messages"] >= before and any("corrupt" in x for x in r["reader_notes"])
    assert r["complete"] or "damaged message's size" in r["stopped_at"]


def test_a_message_that_says_it_runs_past_the_end(log, tmp_path):
    """The file reads as cut at that message (a cut file looks the same)."""
    r, at, before = _size_lie(log, tmp_path, 65535, share=0.9)
    assert at + 65535 > len(log[0])
    assert r["complete"] is False and f"at byte {at} of" in r["stopped_at"]
    assert r["messages"] == before


@pytest.mark.slow
def test_the_command_line_on_damaged_logs(log, tmp_path):
    """One line on stderr and exit 2 where refused, 'partial log' where cut; no traceback."""
    data, recs, _ = log
    flags = next(at for at, _, kind in recs if kind == ord("B"))
    refused = bytearray(data)
    refused[flags + 3 + 8] |= 0x02             # an incompatibility flag no reader knows
    cut = data[:len(data) // 2 + 5]
    for name, content, code in (("refused", bytes(refused), 2), ("cut", cut, 0)):
        path = tmp_path / f"{name}.ulg"
        path.write_bytes(content)
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "analyze", str(path)],
                              cwd=ROOT, capture_output=True, text=True, timeout=DEADLINE_S)
        assert proc.returncode == code, (name, proc.stderr)
        assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, name
        assert ("incompatible flag" if code else "partial log") in proc.stderr, name
