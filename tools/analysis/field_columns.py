"""One channel's declared fields as typed columns, for a reader that decodes each message
itself (``tlog_reader``): what ``Topic.columns`` and ``Topic.values`` give from the
payload's JSON, without the JSON.

A field kept here is stored in its MAVLink type (``float`` as float32, ``uint32_t`` as
uint32, ...: pymavlink's values are those types' exactly), only the declared elements
of an array field, so a channel costs a few bytes per value instead of its JSON. What
comes back is what the JSON the bridge writes (``bridge.schemas.mavlink_json``) would
have given, to the last bit: NaN and ±inf are JSON's null (``columns``: NaN;
``values``: None), a field the message lacks, or an array of another length than
declared, is missing (NaN / None).

A field that was not declared is not here: asking for it raises ``PayloadsNotKept``,
never answers NaN.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable

import numpy as np

#: MAVLink field type -> ``array`` typecode holding its values exactly
TYPECODES = {"float": "f", "double": "d", "int8_t": "b", "uint8_t": "B", "int16_t": "h",
             "uint16_t": "H", "int32_t": "i", "uint32_t": "I", "int64_t": "q",
             "uint64_t": "Q"}


def specs(fields: Iterable) -> list[tuple[str, int, tuple]]:
    """Column specs as ``Topic.columns`` takes them, each as (name, n, picks): a name is
    (name, 0, ()); ``(name, n)`` is (name, n, 0..n-1); ``(name, n, picks)`` itself."""
    return [(f, 0, ()) if isinstance(f, str) else
            (f[0], int(f[1]), tuple(int(k) for k in f[2]) if len(f) > 2
             else tuple(range(int(f[1]))))
            for f in fields]


def keys(fields: Iterable) -> list:
    """The stored columns of column specs (``specs``): a name is itself, an array's
    element k is ``(name, n, k)``."""
    out: list = []
    for name, n, picks in specs(fields):
        out += [(name, n, k) for k in picks] if n else [name]
    return out


class NotDeclared(LookupError):
    """A column asked of a channel that was kept without it."""


class FieldColumns:
    """Append pymavlink messages of one type; read declared columns back.

    ``fields``: column specs (``keys``); each becomes one typed array, filled with the
    message's value, or marked missing for the channel when its message type has no such
    field (or an array of another length).
    """

    __slots__ = ("_keys", "_arrays", "_missing", "_float", "count")

    def __init__(self, fields: Iterable) -> None:
        self._keys = list(dict.fromkeys(keys(fields)))
        self._arrays: dict = {}      # key -> array / numpy array once finished
        self._missing: set = set()   # declared, but not in the message type
        self._float: set = set()     # keys of float fields (non-finite is JSON's null)
        self.count = 0

    def _start(self, msg) -> None:
        types = dict(zip(msg.fieldnames, msg.fieldtypes, strict=True))
        attrs = msg.__dict__
        for key in self._keys:
            name = key if isinstance(key, str) else key[0]
            value = attrs.get(name) if name in types else None
            kind = types.get(name, "char")
            shaped = (isinstance(value, (int, float)) and not isinstance(value, bool)
                      if isinstance(key, str) else
                      isinstance(value, list) and len(value) == key[1])
            if kind not in TYPECODES or not shaped:
                self._missing.add(key)
                continue
            self._arrays[key] = array(TYPECODES[kind])
            if kind in ("float", "double"):
                self._float.add(key)

    def append(self, msg) -> None:
        """One message (pymavlink's, of this channel's type)."""
        if not self.count:
            self._start(msg)
        attrs = msg.__dict__
        for key, a in self._arrays.items():
            if type(key) is str:
                a.append(attrs[key])
            else:
                a.append(attrs[key[0]][key[2]])
        self.count += 1

    def finish(self) -> None:
        self._arrays = {k: np.frombuffer(a, a.typecode) if len(a) else np.zeros(0, a.typecode)
                        for k, a in self._arrays.items()}

    def __len__(self) -> int:
        return self.count

    @property
    def nbytes(self) -> int:
        return sum(a.itemsize * len(a) for a in self._arrays.values())

    def _len(self, rows) -> int:
        """How many messages ``rows`` (a bool mask, or None: all) selects."""
        return self.count if rows is None else int(np.count_nonzero(rows))

    def _column(self, key, rows) -> np.ndarray:
        """[N'] float: one declared column at ``rows`` (a bool mask or None: all)."""
        if key in self._missing:
            return np.full(self._len(rows), math.nan)
        if key not in self._arrays:
            raise NotDeclared(key)
        a = self._arrays[key]
        col = (a if rows is None else a[rows]).astype(np.float64)
        if key in self._float:
            col[~np.isfinite(col)] = math.nan
        return col

    def columns(self, fields, rows=None) -> np.ndarray:
        """[N, k] float as ``Topic.columns(*fields)``; ``rows``: the messages kept (a bool
        mask), None for all. NotDeclared for a column not kept."""
        ks = keys(fields)
        out = np.empty((self._len(rows), len(ks)))
        for j, key in enumerate(ks):
            out[:, j] = self._column(key, rows)
        return out

    def values(self, name: str, rows=None) -> list:
        """Field ``name`` of every message as the JSON decodes it (None where absent, or
        not finite); NotDeclared if not kept."""
        if name in self._missing:
            return [None] * self._len(rows)
        if name not in self._arrays:
            raise NotDeclared(name)
        a = self._arrays[name]
        out = (a if rows is None else a[rows]).tolist()
        if name in self._float:
            out = [v if math.isfinite(v) else None for v in out]
        return out
