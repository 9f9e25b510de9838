"""The one MAVLink dialect of the vehicle (``sim``) and the companion (``bridge``):
pymavlink's ``common`` with the messages of ``mavlink_dialect.xml``, made by pymavlink's
own mavgen and imported as a module (``plan_ids_dialect``).

pymavlink 2.4.50's generated ``common`` predates MAVLink 2's plan-id extension fields
(``MISSION_CURRENT.mission_id / fence_id / rally_points_id`` and ``opaque_id`` in
``MISSION_COUNT`` and ``MISSION_ACK``, https://mavlink.io/en/services/mission.html,
"Detecting Mission/Plan Changes") and has no events or component-metadata messages
(``EVENT``, ``COMPONENT_METADATA``, ..., https://mavlink.io/en/services/events.html).
Rather than packing those bytes by hand, this module gives mavgen pymavlink's own
``common.xml`` (the one its shipped ``common.py`` was generated from) with each message
of ``mavlink_dialect.xml`` put in place of its namesake, or added when it has none.

The dialect is a superset of pymavlink's ``common``: every other message, enum and
constant is generated from the same XML, and the three patched messages keep their base
fields, order and CRC_EXTRA (``patched_common_xml`` refuses anything else), so their
frames interoperate with any parser; an older one just ignores the extension bytes.
Code that builds other messages keeps using ``pymavlink.dialects.v20.common``; the
messages with the ids are built, and the companion's links parsed, with this one.

Generated once per set of inputs (pymavlink's XML files, ``mavlink_dialect.xml``,
pymavlink's version and ``GENERATOR_VERSION``), into a per-user cache directory keyed by
a hash of those inputs: ``$MINTIME_CACHE_DIR``, else ``$XDG_CACHE_HOME/mintime/mavlink``,
else ``~/.cache/mintime/mavlink`` (the system temporary directory if none is writable):
mavgen runs once, later processes only import. The module and its byte code (a
hash-checked ``.pyc``, so that it is valid whoever wrote it) are written to a temporary
directory beside it and renamed into place, so processes that generate it at the same
time (Dask workers) never see half a file.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import io
import os
import py_compile
import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from types import ModuleType

import pymavlink

#: what ``plan_ids_dialect`` patches pymavlink's common.xml with: messages that replace
#: their namesakes (extension fields added) and messages added to it
PATCH_XML = Path(__file__).with_name("mavlink_dialect.xml")
#: part of the cache key: bump it when the way the dialect is made changes
GENERATOR_VERSION = 3
DIALECT_NAME = "mintime_common"


class DialectError(RuntimeError):
    """The dialect could not be made (a bad patch, mavgen failed, no writable cache)."""


def base_xml_dir() -> Path:
    """pymavlink's MAVLink 2 message definitions (``common.xml`` and what it includes)."""
    return Path(pymavlink.__file__).parent / "dialects" / "v20"


def _fields(message: ET.Element) -> list[tuple[str, str | None, str | None]]:
    return [(el.tag, el.get("type"), el.get("name")) for el in message
            if el.tag in ("field", "extensions")]


def _included_ids(root: ET.Element, where: Path, seen: set[Path]) -> set[str]:
    """The message ids of the files ``root`` (a file in ``where``) includes, and of theirs."""
    ids: set[str] = set()
    for inc in root.iter("include"):
        path = (where / (inc.text or "").strip()).resolve()
        if path in seen:
            continue
        seen.add(path)
        included = ET.parse(path).getroot()
        ids |= {msg.get("id") for msg in included.iter("message")}
        ids |= _included_ids(included, path.parent, seen)
    return ids


def patched_common_xml(base_dir: Path, patch_xml: Path) -> bytes:
    """``base_dir/common.xml`` with each message of ``patch_xml`` in place of its namesake
    (or added, when common.xml has none of that name), and its ``<include>`` made absolute
    (so that mavgen finds ``standard.xml`` from anywhere). DialectError if a replacement
    does not extend its base message with extension fields only (the condition for an
    unchanged CRC_EXTRA and wire layout), or an addition has the id of a message there or
    in what it includes."""
    try:
        tree = ET.parse(base_dir / "common.xml")
        patch = ET.parse(patch_xml).getroot()
        root = tree.getroot()
        ids = _included_ids(root, base_dir, set())
        for inc in root.iter("include"):
            inc.text = str((base_dir / (inc.text or "").strip()).resolve())
    except (OSError, ET.ParseError) as exc:
        raise DialectError(f"cannot read the dialect's XML: {exc}") from exc
    messages = root.find("messages")
    by_name = {msg.get("name"): (i, msg) for i, msg in enumerate(messages)}
    ids |= {msg.get("id") for msg in messages}
    extensions = ("extensions", None, None)
    for new in patch.iter("message"):
        name = new.get("name")
        if name not in by_name:
            if new.get("id") in ids:
                raise DialectError(f"{patch_xml.name}: {name} has the id {new.get('id')} "
                                   "of a message of common.xml or its includes")
            messages.append(new)
            ids.add(new.get("id"))
            continue
        i, old = by_name[name]
        old_f, new_f = _fields(old), _fields(new)
        added = new_f[len(old_f):]
        if new.get("id") != old.get("id") or new_f[:len(old_f)] != old_f or (
                added and extensions not in old_f and added[0] != extensions):
            raise DialectError(f"{patch_xml.name}: {name} must keep the base message's id and "
                               "fields and add extension fields only")
        messages[i] = new
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def _cache_key(base_dir: Path, patch_xml: Path) -> str:
    """A hash of every input, read as bytes: what a process that finds the dialect in
    the cache pays (not parsing common.xml, which only generating needs)."""
    h = hashlib.sha256()
    h.update(f"{GENERATOR_VERSION} {getattr(pymavlink, '__version__', '?')}\n".encode())
    for path in (base_dir / "common.xml", patch_xml,
                 base_dir / "standard.xml", base_dir / "minimal.xml"):  # and its includes
        if path.exists():
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dirs() -> list[Path]:
    """Where the generated dialect may live, the preferred first."""
    env = os.environ.get("MINTIME_CACHE_DIR")
    if env:
        return [Path(env)]
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    user = os.getuid() if hasattr(os, "getuid") else os.getlogin()
    return [base / "mintime" / "mavlink",
            Path(tempfile.gettempdir()) / f"mintime-{user}" / "mavlink"]


def _generate(xml: bytes, out_dir: Path, final_py: Path) -> None:
    """Generate the dialect into ``out_dir`` and rename it to ``final_py`` (atomically,
    byte code first: a ``.py`` in place is always complete and has its ``.pyc``)."""
    from pymavlink.generator import mavgen

    xml_path = out_dir / f"{DIALECT_NAME}.xml"
    xml_path.write_bytes(xml)
    opts = mavgen.Opts(str(out_dir / DIALECT_NAME), wire_protocol="2.0", language="Python3",
                       validate=False)
    chatter = io.StringIO()  # mavgen prints its progress
    try:
        with contextlib.redirect_stdout(chatter):
            ok = mavgen.mavgen(opts, [str(xml_path)])
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - mavgen exits on some errors
        raise DialectError(f"mavgen failed: {exc!r}; {chatter.getvalue()[-300:]}") from exc
    py = out_dir / f"{DIALECT_NAME}.py"
    if not ok or not py.exists():
        raise DialectError(f"mavgen failed: {chatter.getvalue()[-300:]}")
    pyc = out_dir / f"{DIALECT_NAME}.pyc"
    py_compile.compile(str(py), cfile=str(pyc), dfile=str(final_py), doraise=True,
                       invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
    final_pyc = Path(importlib.util.cache_from_source(str(final_py)))
    final_pyc.parent.mkdir(parents=True, exist_ok=True)
    os.replace(pyc, final_pyc)
    os.replace(py, final_py)


def generated_dialect_path() -> Path:
    """The generated dialect's ``.py`` in the cache, generated first if it is not there."""
    base_dir = base_xml_dir()
    name = f"{DIALECT_NAME}_{_cache_key(base_dir, PATCH_XML)}.py"
    xml = None
    errors = []
    for cache in cache_dirs():
        final_py = cache / name
        if final_py.exists():
            return final_py
        try:
            cache.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=".gen-", dir=cache))
        except OSError as exc:
            errors.append(f"{cache}: {exc}")
            continue
        try:
            if xml is None:
                xml = patched_common_xml(base_dir, PATCH_XML)
            _generate(xml, tmp, final_py)
        except OSError as exc:
            errors.append(f"{cache}: {exc}")
            continue
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return final_py
    raise DialectError("no writable cache directory for the MAVLink dialect: "
                       + "; ".join(errors))


@functools.cache
def plan_ids_dialect() -> ModuleType:
    """pymavlink's ``common`` with the plan-id extension fields (``MISSION_CURRENT``
    ``mission_id``/``fence_id``/``rally_points_id``, ``MISSION_COUNT``/``MISSION_ACK``
    ``opaque_id``) and the events and component-metadata messages (``EVENT``,
    ``CURRENT_EVENT_SEQUENCE``, ``REQUEST_EVENT``, ``RESPONSE_EVENT_ERROR``,
    ``COMPONENT_METADATA``): a generated pymavlink dialect module, imported once per
    process. DialectError if it cannot be made."""
    path = generated_dialect_path()
    module_name = f"_{path.stem}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise DialectError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[module_name]
        raise DialectError(f"cannot import {path}: {exc!r}") from exc
    return module


#: what pymavlink's ``mavutil`` imports at its own import, in a ``try``, only so that
#: PyInstaller bundles it: MAVLink 1's ``all`` dialect
_BUNDLED_DIALECT = "pymavlink.dialects.v10.all"


def import_mavutil() -> ModuleType:
    """pymavlink's ``mavutil``, imported for MAVLink 2 with ``common`` as its default
    dialect, the base of ``plan_ids_dialect`` (every link here parses with that one).

    Imported plainly, ``mavutil`` loads MAVLink 1's and MAVLink 2's ``all`` dialects,
    about 8 MB of a process that never reads them (the bridge, ``mintime analyze`` of a
    tlog). ``MAVLINK20`` is set (as pymavlink's own tools do, before the import: it is
    how ``mavutil`` picks the wire protocol of its connections); ``MAVLINK_DIALECT`` is
    ``common`` for the import only, and either is kept where the environment already
    sets it. A process that imported ``mavutil`` before gets it as it is."""
    if "pymavlink.mavutil" in sys.modules:
        return sys.modules["pymavlink.mavutil"]
    os.environ.setdefault("MAVLINK20", "1")
    dialect = os.environ.get("MAVLINK_DIALECT")
    bundled = _BUNDLED_DIALECT not in sys.modules
    if dialect is None:
        os.environ["MAVLINK_DIALECT"] = "common"
    if bundled:
        sys.modules[_BUNDLED_DIALECT] = None   # its import then fails, which mavutil allows
    try:
        return importlib.import_module("pymavlink.mavutil")
    finally:
        if bundled and sys.modules.get(_BUNDLED_DIALECT, False) is None:
            del sys.modules[_BUNDLED_DIALECT]
        if dialect is None:
            del os.environ["MAVLINK_DIALECT"]
