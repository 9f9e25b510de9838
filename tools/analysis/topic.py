"""One channel of a flight log as columns: times as int64 arrays (kept as their steps,
``delta_column``), payloads compressed (or, from a tlog, only the fields read, as typed
columns: ``field_columns``), decoded only into the columns a consumer asks for.

The readers (``log_reader`` for our MCAP, ``tlog_reader``) append one message at a time
and :meth:`Topic.finish` turns what was gathered into numpy arrays. A channel whose
payloads nobody reads costs only its times (``keep_payloads=False``); one that is read is
decoded (JSON) on each read, straight into float arrays (:meth:`Topic.columns`), never
kept as a list of dicts. A payload that is not JSON decodes as ``{}`` (every value
missing), one that is JSON but not an object as ``{"value": ...}``.

For the vehicle's MAVLink channels (``/mavlink/in/*``) each message's source is kept as
well (:class:`Sources`: the ``_src`` and ``_seq`` the bridge adds, ``bridge.schemas``), so
the link's figures (rates, loss) and the filter of other systems' messages read no
payload.
"""

from __future__ import annotations

import math
import re
from array import array
from collections.abc import Iterator
from itertools import compress

import numpy as np
import orjson

from tools.analysis.delta_column import DeltaColumn
from tools.analysis.field_columns import FieldColumns, NotDeclared, specs
from tools.analysis.payload_store import PayloadStore

#: the MAVLink channels whose messages carry a source (the vehicle's side of the link)
MAVLINK_IN = "/mavlink/in/"
#: a logged MAVLink message's source system, as the bridge writes it: the first
#: ``"_src": [`` in the payload
SRC_TEXT = re.compile(rb'"_src":\s*\[\s*(\d+)\s*,')
#: the largest number ``Sources`` keeps in its arrays (int32); bigger ones are odd
_SMALL = 2 ** 31 - 1
#: ``Sources.named`` when the payload names no source; ``Sources.system`` when the
#: decoded ``_src`` is not a pair of integers (the value is in ``Sources.odd``)
NONE = -1


def number(v) -> float:
    """A payload value as a float: an int or float (not a bool); anything else NaN."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return math.nan


def integer(v, default: int | None = None) -> int | None:
    """A payload value as an int (not a bool), else ``default``."""
    return v if isinstance(v, int) and not isinstance(v, bool) else default


def decode(data) -> dict:
    """A payload as a dict: ``{}`` if it is not JSON, ``{"value": v}`` if not an object."""
    try:
        value = orjson.loads(data)
    except (ValueError, UnicodeDecodeError):
        return {}
    return value if isinstance(value, dict) else {"value": value}


def source_of(d: dict) -> tuple:
    """The (system, component) a decoded MAVLink payload came from; (0, 0) if unknown."""
    src = d.get("_src")
    return tuple(src) if isinstance(src, list) and len(src) == 2 else (0, 0)


def _small(v) -> int | None:
    """``v`` as an int32 if it equals one (an int, a bool, an integral float), else None."""
    if isinstance(v, float):
        if not v.is_integer():
            return None
        v = int(v)
    elif not isinstance(v, int):
        return None
    return int(v) if -_SMALL <= v <= _SMALL else None


def narrow(a: np.ndarray) -> np.ndarray:
    """``a`` (integers) as int16 or int32 where its values fit (a MAVLink system id, a
    record index), else as it is: what a column costs when its numbers are small."""
    if not len(a) or a.dtype.itemsize <= 2:
        return a
    lo, hi = int(a.min()), int(a.max())
    for dtype in (np.int16, np.int32):
        info = np.iinfo(dtype)
        if a.dtype.itemsize > info.bits // 8 and info.min <= lo and hi <= info.max:
            return a.astype(dtype)
    return a


class Sources:
    """Per message of a ``/mavlink/in/*`` channel, where it came from.

    ``named``: the system the payload's text names first (``SRC_TEXT``), NONE without
    one; ``system``, ``component``: the decoded ``_src`` pair (``source_of``; NONE when
    it is not a pair of int32 numbers: the pair is then in ``odd``, by message index);
    ``seq``: the decoded ``_seq`` when an int in 0..255, else NONE. Numbers too big for
    int32 in ``named`` are in ``odd_named``.
    """

    __slots__ = ("named", "system", "component", "seq", "odd", "odd_named")

    def __init__(self) -> None:
        self.named, self.system, self.component = array("i"), array("i"), array("i")
        self.seq = array("h")
        self.odd: dict[int, tuple] = {}
        self.odd_named: dict[int, int] = {}

    def append_payload(self, data) -> None:
        found = SRC_TEXT.search(data)
        named = NONE if found is None else int(found.group(1))
        d = decode(data)
        seq = d.get("_seq")
        self.append(named, source_of(d), seq if isinstance(seq, int) and 0 <= seq <= 255
                    else NONE)

    def append(self, named: int, src: tuple, seq: int) -> None:
        """One message: the system its text names (NONE: none), its source pair, its
        MAVLink sequence number (NONE: none)."""
        k = len(self.seq)
        if named > _SMALL:
            self.odd_named[k] = named
            named = _SMALL
        self.named.append(named)
        a, b = src
        if not (type(a) is int and type(b) is int and -_SMALL <= a <= _SMALL
                and -_SMALL <= b <= _SMALL):   # the bridge's: two small ints
            a, b = _small(a), _small(b)
            if a is None or b is None:
                self.odd[k] = src
                a = b = NONE
        self.system.append(a)
        self.component.append(b)
        self.seq.append(seq)

    def finish(self) -> None:
        for name in ("named", "system", "component", "seq"):
            setattr(self, name, narrow(np.frombuffer(getattr(self, name),
                                                     np.int32 if name != "seq" else np.int16)))

    def select(self, keep: np.ndarray) -> None:
        """Keep the messages where ``keep`` [N] (bool) is set."""
        new = np.cumsum(keep) - 1
        for name in ("named", "system", "component", "seq"):
            setattr(self, name, getattr(self, name)[keep])
        self.odd = {int(new[k]): v for k, v in self.odd.items() if keep[k]}
        self.odd_named = {int(new[k]): v for k, v in self.odd_named.items() if keep[k]}

    def named_in(self, systems: tuple) -> np.ndarray:
        """[N] bool: the payload names no system, or one of ``systems``."""
        out = self.named == NONE
        for s in systems:
            s64 = _small(s)
            if s64 is not None:
                out |= self.named == s64
        for k, v in self.odd_named.items():
            out[k] = v in systems
        return out

    def source_is(self, src: tuple) -> np.ndarray:
        """[N] bool: the decoded ``_src`` equals ``src`` (as ``source_of(d) == src``)."""
        a, b = (_small(src[0]), _small(src[1])) if len(src) == 2 else (None, None)
        if a is None or b is None:   # no pair of integers equals it
            out = np.zeros(len(self.system), bool)
        else:
            out = (self.system == a) & (self.component == b)
        for k, v in self.odd.items():
            out[k] = v == src
        return out


class _Packed:
    """A ``Topic``'s int64 column (``log_ns``, ``publish_ns``, ``sequence``), kept as a
    :class:`~tools.analysis.delta_column.DeltaColumn`: reading it gives the array (a new
    one on each read), setting it packs it again; None stays None."""

    def __set_name__(self, owner, name: str) -> None:
        self.slot = f"_packed_{name}"

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        packed = getattr(obj, self.slot)
        return None if packed is None else packed.array()

    def __set__(self, obj, value) -> None:
        setattr(obj, self.slot, None if value is None else DeltaColumn(value))


class Topic:
    """One channel's messages in file order.

    ``log_ns``, ``publish_ns``, ``sequence`` (the MCAP record sequence: the bridge
    numbers every message it writes, receipt order): int64 arrays [N], kept packed (each
    read unpacks a new one: read once per use, not per element); ``sources``:
    :class:`Sources` for a ``/mavlink/in/*`` channel, else None. Payloads are read with
    :meth:`rows`, :meth:`columns`, :meth:`values`; a channel read without its payloads
    kept raises :class:`PayloadsNotKept`.

    ``fields``: keep, in place of the payloads, only these fields of each message as
    typed columns (:class:`~tools.analysis.field_columns.FieldColumns`; the messages are
    appended as pymavlink's, ``message=``): :meth:`columns` and :meth:`values` then read
    them, and anything else raises PayloadsNotKept.
    """

    log_ns = _Packed()
    publish_ns = _Packed()
    sequence = _Packed()

    def __init__(self, topic: str, schema: str, encoding: str, keep_payloads: bool = True,
                 compressor=None, fields=None) -> None:
        self.topic, self.schema, self.encoding = topic, schema, encoding
        self._log, self._pub, self._seq = array("q"), array("q"), array("q")
        self.log_ns = self.publish_ns = self.sequence = np.zeros(0, np.int64)
        self.fields: FieldColumns | None = FieldColumns(fields) \
            if keep_payloads and fields is not None else None
        self.payloads: PayloadStore | None = PayloadStore(compressor) \
            if keep_payloads and self.fields is None else None
        self.sources: Sources | None = Sources() if topic.startswith(MAVLINK_IN) else None
        self._visible: np.ndarray | None = None   # over the stored payloads; None: all
        self._finished = False
        self._released_payloads = False

    def append(self, log_ns: int, publish_ns: int, sequence: int, data: bytes | None,
               source: tuple | None = None, message=None) -> None:
        """One message; ``data`` its payload (may be None when payloads are not kept and
        ``source`` is given); ``source``: (named, (system, component), seq) as
        :meth:`Sources.append` takes it, else read from ``data``; ``message``: the
        pymavlink message, for a channel that keeps ``fields``."""
        self._log.append(log_ns)
        self._pub.append(publish_ns)
        self._seq.append(sequence)
        if self.payloads is not None:
            self.payloads.append(data)
        elif self.fields is not None:
            self.fields.append(message)
        if self.sources is not None:
            if source is None:
                self.sources.append_payload(data)
            else:
                self.sources.append(*source)

    def finish(self) -> Topic:
        """Done appending: the times become arrays, pending payloads are compressed."""
        if not self._finished:
            self.log_ns = np.frombuffer(self._log, np.int64)
            self.publish_ns = np.frombuffer(self._pub, np.int64)
            self.sequence = np.frombuffer(self._seq, np.int64)
            self._log = self._pub = self._seq = None   # packed: the appended arrays go
            if self.payloads is not None:
                self.payloads.finish()
            if self.fields is not None:
                self.fields.finish()
            if self.sources is not None:
                self.sources.finish()
            self._finished = True
        return self

    def __len__(self) -> int:
        if not self._finished:
            return len(self._log)
        if self._packed_log_ns is None:
            raise PayloadsNotKept(f"{self.topic}: released once the figures were computed "
                                  "(RecoveredLog.release)")
        return len(self._packed_log_ns)

    def release(self) -> None:
        """Let go of the payloads, the times and the sources: the channel is done with
        (``RecoveredLog.release``). Its payloads then raise PayloadsNotKept, its times
        are None."""
        self.payloads = self.fields = self.sources = self._visible = None
        self.log_ns = self.publish_ns = self.sequence = None
        self._log = self._pub = self._seq = None

    def release_payloads(self) -> None:
        """Let go of the payloads (or kept fields) only: the times and sources stay. A
        read of the payloads afterwards raises PayloadsNotKept."""
        if self.payloads is not None or self.fields is not None:
            self.payloads = self.fields = None
            self._released_payloads = True

    def select(self, keep: np.ndarray) -> None:
        """Keep only the messages where ``keep`` [N] (bool) is set."""
        keep = np.asarray(keep, bool)
        self.log_ns, self.publish_ns, self.sequence = (
            self.log_ns[keep], self.publish_ns[keep], self.sequence[keep])
        if self.sources is not None:
            self.sources.select(keep)
        if self._visible is None:
            self._visible = keep.copy()
        else:
            visible = self._visible.copy()
            visible[np.flatnonzero(visible)] = keep
            self._visible = visible

    def raw(self) -> Iterator[bytes]:
        """The payloads as stored (bytes), one per message."""
        if self.payloads is None:
            if self._released_payloads:
                raise PayloadsNotKept(f"{self.topic}: its payloads were let go once its "
                                      "series were built (RecoveredLog.release_payloads)")
            if self.fields is not None:
                raise PayloadsNotKept(f"{self.topic}: only the columns of the fields the "
                                      "figures read were kept when the log was read "
                                      "(flight_data.FIELDS), not its payloads")
            raise PayloadsNotKept(f"{self.topic}: its payloads were not kept when the log "
                                  "was read (read_log's keep)")
        if self._visible is None:
            return iter(self.payloads)
        return compress(self.payloads, self._visible)

    def rows(self) -> Iterator[dict]:
        """The payloads decoded (``decode``), one dict per message, none of them kept."""
        return map(decode, self.raw())

    def decoded(self) -> list[dict]:
        """The payloads as a list of dicts: for a small channel (it holds them all)."""
        return list(self.rows())

    def values(self, name: str) -> list:
        """Field ``name`` of every message as decoded (None where absent)."""
        if self.fields is not None:
            try:
                return self.fields.values(name, self._visible)
            except NotDeclared:
                raise self._not_declared(name) from None
        return [d.get(name) for d in self.rows()]

    def _not_declared(self, column) -> PayloadsNotKept:
        return PayloadsNotKept(f"{self.topic}: {column!r} was not kept when the log was "
                               "read: only the fields the figures read were "
                               "(flight_data.FIELDS)")

    def columns(self, *fields) -> np.ndarray:
        """[N, k] float: a field name gives one column (``number``: NaN unless an int or
        float), a pair (name, n) gives n: a list of exactly n values, each a ``number``,
        else n NaN; a triple (name, n, picks) only the elements ``picks`` of such a list."""
        if self.fields is not None:
            try:
                return self.fields.columns(fields, self._visible)
            except NotDeclared as exc:
                raise self._not_declared(exc.args[0]) from None
        spec = specs(fields)
        width = sum(len(picks) if n else 1 for _, n, picks in spec)
        out = np.empty((len(self), width))
        nan = math.nan
        block: list[list[float]] = []
        at = 0
        for d in self.rows():
            row = []
            for name, n, picks in spec:
                v = d.get(name)
                if not n:
                    row.append(float(v) if isinstance(v, (int, float))
                               and not isinstance(v, bool) else nan)
                elif isinstance(v, list) and len(v) == n:
                    row += [number(v[k]) for k in picks]
                else:
                    row += [nan] * len(picks)
            block.append(row)
            if len(block) == _BLOCK_ROWS:
                out[at:at + len(block)] = block
                at += len(block)
                block = []
        if block:
            out[at:at + len(block)] = block
        return out


#: rows converted to floats at a time (bounds the Python floats alive at once)
_BLOCK_ROWS = 4096


class PayloadsNotKept(LookupError):
    """A channel's payloads were asked for but not kept when the log was read."""
