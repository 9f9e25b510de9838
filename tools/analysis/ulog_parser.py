"""pyulog's ULog parser, made to read on past every message it cannot parse.

pyulog reads a log message by message; a message it cannot parse (an IndexError,
KeyError or ValueError in its handler) is counted as corruption and it reads on. Three
kinds of damage stop it instead, or hold it:

- a message shorter than the fixed part of its type (a data message of 0 or 1 bytes, a
  dropout that is not 2 bytes, a text message without its stamp) raises
  ``struct.error``, which pyulog takes for the end of the file: the rest of the file is
  silently not read;
- a subscription to a format without a ``uint64_t timestamp`` field: each of its data
  messages raises ``struct.error`` likewise (pyulog reads the stamp past the record);
- a format that contains itself, directly or through another (RecursionError), or whose
  nested arrays flatten to more fields than a message can carry (a loop over billions of
  fields).

:class:`KeepReadingULog` turns each into the ValueError pyulog's reader catches: the
message, or the subscription and with it its topic, is counted as corruption
(``file_corruption``) and the rest of the file is read.

Read with a topic filter (pyulog's ``message_name_filter_list``: the topics the analysis
reads), pyulog drops the other topics' data messages unlooked-at: its last timestamp and
the count of data messages would then be the kept topics' only. :class:`KeepReadingULog`
takes each such message as pyulog takes a kept one (the same size checks, the same
corruption, its timestamp into ``last_timestamp``) and counts it in ``skipped_messages``,
keeping none of its data: the figures are those of an unfiltered read.

And one loop: in the definitions, pyulog steps through a corrupt message one byte at a
time (it seeks back over the body it read, less one byte), even when that body was cut
short by the file's end: it then seeks back before the message and reads it again,
forever. A corrupt message that reaches the file's end is skipped instead: the file ends
there.
"""

from __future__ import annotations

import struct

from pyulog import ULog

#: the most fields a message can carry: its body is at most 65535 bytes, a field 1 byte
MAX_FIELDS = 65535


def _refusing(cls: type) -> type:
    """``cls`` whose construction turns ``struct.error`` into ValueError."""

    class Refusing(cls):
        def __init__(self, *args, **kwargs) -> None:
            try:
                super().__init__(*args, **kwargs)
            except struct.error as exc:
                raise ValueError(f"a message too short for its type ({exc})") from None

    Refusing.__name__ = Refusing.__qualname__ = cls.__name__
    return Refusing


def flat_fields(formats: dict, name: str, inside: frozenset[str] = frozenset()) -> int:
    """How many fields format ``name`` flattens to (nested formats and arrays expanded);
    ValueError for a format inside itself or one over ``MAX_FIELDS`` (KeyError for a
    format the log does not define, as pyulog raises)."""
    if name in inside:
        raise ValueError(f"format {name!r} contains itself")
    count = 0
    for type_name, array_size, _ in formats[name].fields:
        each = 1 if type_name in ULog._UNPACK_TYPES else \
            flat_fields(formats, type_name, inside | {name})
        count += max(array_size, 1) * each
        if count > MAX_FIELDS:
            raise ValueError(f"format {name!r} flattens to more than {MAX_FIELDS} fields")
    return count


class _Subscription(ULog._MessageAddLogged):
    """A subscription whose every data message can be read: its format flattens to at
    most ``MAX_FIELDS`` fields and has a ``uint64_t timestamp``."""

    def __init__(self, data, header, message_formats) -> None:
        flat_fields(message_formats, ULog.parse_string(data[3:]))
        super().__init__(data, header, message_formats)
        stamp = [f.type_str for f in self.field_data if f.field_name == "timestamp"]
        if stamp != ["uint64_t"]:
            raise ValueError(f"topic {self.message_name!r} has no uint64_t timestamp")


class _Data(ULog._MessageData):
    def initialize(self, data, header, subscriptions, ulog_object) -> bool:
        try:
            msg_id, = ULog._unpack_ushort(data[:2])
            latest = ulog_object.latest_subscriptions.get(msg_id)
            if latest is not None and subscriptions.get(msg_id) is not latest:
                # the id's latest subscription is one the filter left out (pyulog keeps
                # an earlier one it kept, or none): unfiltered, pyulog would read it
                return self._skip(data, latest, ulog_object)
            return super().initialize(data, header, subscriptions, ulog_object)
        except struct.error as exc:
            raise ValueError(f"a data message too short ({exc})") from None

    def _skip(self, data, subscription, ulog_object) -> bool:
        """A data message of a topic the filter leaves out, taken as pyulog takes a kept
        one (its size against the format, its timestamp) and only counted; True if
        corrupt."""
        size = len(data) - 2
        if size < subscription.dtype.itemsize or size > subscription.max_data_size:
            self.timestamp = 0
            return True
        at = subscription.timestamp_offset + 2
        self.timestamp, = ULog._unpack_uint64(data[at:at + 8])
        ulog_object.skipped_messages += 1
        return False


class KeepReadingULog(ULog):
    """pyulog's ``ULog``, reading on past the damage the module docstring lists; with
    ``message_name_filter_list``, the other topics' data messages counted in
    ``skipped_messages`` (module docstring)."""

    def __init__(self, *args, **kwargs) -> None:
        #: data messages of the topics the filter left out, taken as pyulog would have
        self.skipped_messages = 0
        #: msg_id -> its latest subscription, while the file is read (kept or not)
        self.latest_subscriptions: dict[int, _Subscription] = {}
        latest = self.latest_subscriptions

        class Noted(_Subscription):
            def __init__(sub, data, header, message_formats) -> None:  # noqa: N805
                super().__init__(data, header, message_formats)
                latest[sub.msg_id] = sub

        self._MessageAddLogged = Noted
        super().__init__(*args, **kwargs)
        latest.clear()   # read; the kept topics' data is pyulog's

    def _check_packet_corruption(self, header) -> bool:
        corrupt = super()._check_packet_corruption(header)
        return corrupt and not self._at_end()

    def _at_end(self) -> bool:
        """The file is read to its end (a message's body reached it)."""
        f = self._file_handle
        at = f.tell()
        end = f.seek(0, 2)
        f.seek(at)
        return at >= end

    _MessageInfo = _refusing(ULog._MessageInfo)
    _MessageParameterDefault = _refusing(ULog._MessageParameterDefault)
    _MessageAddLogged = _Subscription
    _MessageData = _Data
    MessageLogging = _refusing(ULog.MessageLogging)
    MessageLoggingTagged = _refusing(ULog.MessageLoggingTagged)
    MessageDropout = _refusing(ULog.MessageDropout)
