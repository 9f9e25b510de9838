"""The MAVLink dialect with the mission protocol's plan ids, made by pymavlink's own mavgen
(the companion's copy: the vehicle has the same in ``sim/mavlink/dialect.py``; the two
share no code, as the rest of ``sim`` and ``bridge``, and meet on the wire, where a test
checks that both patch files are the same).

pymavlink 2.4.50's generated ``common`` predates MAVLink 2's plan-id extension fields:
``MISSION_CURRENT.mission_id / fence_id / rally_points_id`` and ``opaque_id`` in
``MISSION_COUNT`` and ``MISSION_ACK`` (https://mavlink.io/en/services/mission.html,
"Detecting Mission/Plan Changes"). Rather than packing those bytes by hand, this module
gives mavgen what it needs to generate them: pymavlink's own ``common.xml`` (the one its
shipped ``common.py`` was generated from) with the messages of ``plan_ids.xml`` put in
place of those of the same name, and imports the result.

The dialect is a superset of pymavlink's ``common``: every other message, enum and
constant is generated from the same XML, and the three messages keep their base fields,
order and CRC_EXTRA (``patched_common_xml`` refuses anything else), so their frames
interoperate with any parser; an older one just ignores the extension bytes. The rest of
``bridge`` keeps using ``pymavlink.dialects.v20.common`` for what it builds; its transports parse
with this one, so that MISSION_CURRENT arrives with its ids.

Generated once per set of inputs (the XML files, ``plan_ids.xml``, pymavlink's version and
``GENERATOR_VERSION``), into a per-user cache directory keyed by a hash of those inputs:
``$MINTIME_CACHE_DIR``, else ``$XDG_CACHE_HOME/mintime/mavlink``, else
``~/.cache/mintime/mavlink`` (the system temporary directory if none is writable). The
module and its byte code (a hash-checked ``.pyc``, so that it is valid whoever wrote it)
are written to a temporary directory beside it and renamed into place, so processes that
generate it at the same time (Dask workers) never see half a file. Generating takes
~0.5 s; importing a cached one ~0.1 s.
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

#: what ``plan_ids_dialect`` patches pymavlink's common.xml with
PATCH_XML = Path(__file__).with_name("plan_ids.xml")
#: what it adds to it: the events and component-metadata messages (the companion's side
#: only: it reads PX4's EVENTs, ``bridge.px4_events``; the vehicle sends none)
ADDED_XML = Path(__file__).with_name("px4_events.xml")
#: part of the cache key: bump it when the way the dialect is made changes
GENERATOR_VERSION = 2
DIALECT_NAME = "mintime_common"


class DialectError(RuntimeError):
    """The plan-id dialect could not be made (a bad patch, mavgen failed, no cache)."""


def base_xml_dir() -> Path:
    """pymavlink's MAVLink 2 message definitions (``common.xml`` and what it includes)."""
    return Path(pymavlink.__file__).parent / "dialects" / "v20"


def _fields(message: ET.Element) -> list[tuple[str, str | None, str | None]]:
    return [(el.tag, el.get("type"), el.get("name")) for el in message
            if el.tag in ("field", "extensions")]


def patched_common_xml(base_dir: Path, patch_xml: Path, added_xml: Path | None = None) -> bytes:
    """``base_dir/common.xml`` with each message of ``patch_xml`` in place of its namesake,
    the messages of ``added_xml`` added, and its ``<include>`` made absolute (so that
    mavgen finds ``standard.xml`` from anywhere). DialectError if a patched message does
    not extend its base message with extension fields only (the condition for an
    unchanged CRC_EXTRA and wire layout), or an added one has the name or id of one there."""
    try:
        tree = ET.parse(base_dir / "common.xml")
        patch = ET.parse(patch_xml).getroot()
        extra = ET.parse(added_xml).getroot() if added_xml is not None else None
    except (OSError, ET.ParseError) as exc:
        raise DialectError(f"cannot read the dialect's XML: {exc}") from exc
    root = tree.getroot()
    for inc in root.iter("include"):
        inc.text = str((base_dir / (inc.text or "").strip()).resolve())
    messages = root.find("messages")
    by_name = {msg.get("name"): (i, msg) for i, msg in enumerate(messages)}
    for new in patch.iter("message"):
        name = new.get("name")
        if name not in by_name:
            raise DialectError(f"{patch_xml.name}: {name} is not a message of common.xml")
        i, old = by_name[name]
        old_f, new_f = _fields(old), _fields(new)
        added = new_f[len(old_f):]
        extensions = ("extensions", None, None)
        if new.get("id") != old.get("id") or new_f[:len(old_f)] != old_f or (
                added and extensions not in old_f and added[0] != extensions):
            raise DialectError(f"{patch_xml.name}: {name} must keep the base message's id and "
                               "fields and add extension fields only")
        messages[i] = new
    ids = {msg.get("id") for msg in messages}
    for new in [] if extra is None else extra.iter("message"):
        if new.get("name") in by_name or new.get("id") in ids:
            raise DialectError(f"{added_xml.name}: {new.get('name')} (id {new.get('id')}) "
                               "is in common.xml already")
        messages.append(new)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def _cache_key(base_dir: Path, *patches: Path) -> str:
    """A hash of every input, read as bytes: what a process that finds the dialect in
    the cache pays (not parsing common.xml, which only generating needs)."""
    h = hashlib.sha256()
    h.update(f"{GENERATOR_VERSION} {getattr(pymavlink, '__version__', '?')}\n".encode())
    for path in (base_dir / "common.xml", *patches,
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
    name = f"{DIALECT_NAME}_{_cache_key(base_dir, PATCH_XML, ADDED_XML)}.py"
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
                xml = patched_common_xml(base_dir, PATCH_XML, ADDED_XML)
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
    ``opaque_id``): a generated pymavlink dialect module, imported once per process.
    DialectError if it cannot be made."""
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
