"""Start and stop the real PX4 SITL firmware (PX4's SIH quadrotor, headless).

The firmware is PX4's, built for Linux with its ``run-sih.sh``, and is not part of this
repository: it is looked for in ``$MINTIME_PX4_SITL``, else in ``../shared/px4-sitl``
relative to the repository root (the one place outside the repository the project
reads). This module starts it as that script does
(``PX4_SYS_AUTOSTART=10040``, the SIH simulator, a fresh working directory per start,
parameters through ``PX4_PARAM_<NAME>``), but as a child process this module owns: its
own process group, stopped by its own id, every wait bounded.

A copy whose module links were flattened into plain files (``bin/px4-param`` holding the
three bytes ``px4``, without execute bits, as a read-only copy of a build tree can be)
cannot run its start-up script: ``runnable_tree`` then lays a runnable tree beside it in
a cache folder, the ``px4`` binary copied and each ``px4-<module>`` a link to it again.

Ports, as PX4 SITL plans them for instance N: PX4 sends its onboard (offboard API) link
to ``127.0.0.1:14540+N`` and listens on ``14580+N``; its GCS link listens on
``18570+N``; its system id is N+1 (``MAV_SYS_ID``). Above instance 9 every instance
sends its onboard link to 14549 (PX4's ``px4-rc.mavlink``: "use the same ports for more
than 10 instances"), so a companion reaches instance N > 9 by sending to it first
(``udpout:127.0.0.1:14580+N``: PX4 then answers the sender). ``python -m tools.px4_sitl
-i N`` runs one in the foreground for a person.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: where the firmware is looked for, after ``$MINTIME_PX4_SITL``: ``../shared/px4-sitl``
#: relative to the repository root, outside the repository
DEFAULT_LOCATIONS = (Path(__file__).resolve().parents[1].parent / "shared" / "px4-sitl",)
#: the UDP ports (local) PX4 SITL instance N binds, as bases to add N to, and what each is
_BOUND_PORTS = {14580: "onboard link", 18570: "GCS link", 14280: "payload link",
                13030: "gimbal link", 19450: "SIH display link"}
#: PX4's console line once its start-up script has run every module
READY_LINE = "Startup script returned"


class Px4SitlError(RuntimeError):
    """PX4 SITL is not here, cannot start, or did not come up."""


def find_px4_sitl() -> Path | None:
    """The PX4 SITL folder (with ``bin/px4`` and ``etc/``), or None."""
    env = os.environ.get("MINTIME_PX4_SITL")
    for place in ([Path(env)] if env else []) + list(DEFAULT_LOCATIONS):
        if (place / "bin" / "px4").is_file() and (place / "etc").is_dir():
            return place
    return None


def _flattened_links(bin_dir: Path) -> list[Path]:
    """``px4-<module>`` files that should be links to ``px4`` but are plain files."""
    out = []
    for path in sorted(bin_dir.glob("px4-*")):
        if path.is_symlink() or os.access(path, os.X_OK):
            continue
        with contextlib.suppress(OSError):
            if path.stat().st_size <= 16 and path.read_bytes().strip() == b"px4":
                out.append(path)
    return out


def runnable_tree(source: Path, cache: Path | None = None) -> Path:
    """A PX4 SITL tree whose start-up script can run: ``source`` itself when its module
    links work, else a copy in ``cache`` (default ``$XDG_CACHE_HOME/mintime``) made once
    per firmware binary, atomically (a half-made copy is never used)."""
    bin_dir = source / "bin"
    if not _flattened_links(bin_dir):
        return source
    binary = bin_dir / "px4"
    st = binary.stat()
    key = hashlib.sha256(f"{binary.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode())
    cache = cache or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "mintime"
    tree = cache / f"px4-sitl-{key.hexdigest()[:16]}"
    if (tree / "bin" / "px4").is_file():
        return tree
    cache.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=tree.name + ".", dir=cache))
    try:
        (tmp / "bin").mkdir()
        shutil.copy2(binary, tmp / "bin" / "px4")
        (tmp / "bin" / "px4").chmod(0o755)
        flattened = {p.name for p in _flattened_links(bin_dir)}
        for path in bin_dir.iterdir():
            if path.name == "px4":
                continue
            if path.name in flattened:
                (tmp / "bin" / path.name).symlink_to("px4")
            else:
                shutil.copy2(path, tmp / "bin" / path.name)
        (tmp / "etc").symlink_to(source.resolve() / "etc")
        try:
            tmp.rename(tree)
        except OSError:   # another process made it first: theirs is as good
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tree


def onboard_remote_port(instance: int) -> int:
    """The port PX4 SITL instance ``instance`` sends its onboard link to: 14540+N, and
    14549 for every instance above 9 (``px4-rc.mavlink``)."""
    return 14540 + instance if instance <= 9 else 14549


def ports_taken(instance: int, companion: bool = True) -> list[str]:
    """The UDP ports of PX4 SITL instance ``instance`` in use on 127.0.0.1 now, each
    named (``"18571 (GCS link, 18570+1)"``): those it binds and (``companion``) the one a
    companion listens on for it (14540+N; none above 9, where the companion sends first)."""
    ports = [(base + instance, f"{name}, {base}+{instance}")
             for base, name in _BOUND_PORTS.items()]
    if companion and instance <= 9:
        ports.append((14540 + instance, f"companion link, 14540+{instance}"))
    taken = []
    for port, what in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                taken.append(f"{port} ({what})")
    return taken


def ports_free(instance: int, companion: bool = True) -> bool:
    """Whether the UDP ports PX4 SITL instance ``instance`` binds, and (``companion``)
    the port a companion listens on for it (14540+N, up to instance 9), are free on
    127.0.0.1 now."""
    return not ports_taken(instance, companion)


@dataclass
class Px4Sitl:
    """A running PX4 SITL instance."""

    proc: subprocess.Popen
    instance: int
    workdir: Path
    speed_factor: float

    @property
    def system_id(self) -> int:
        return self.instance + 1

    @property
    def url(self) -> str:
        """How a companion reaches its onboard link: listening on 14540+N, or above
        instance 9 (where every instance sends to 14549) sending to its 14580+N."""
        if self.instance <= 9:
            return f"udpin:127.0.0.1:{onboard_remote_port(self.instance)}"
        return f"udpout:127.0.0.1:{14580 + self.instance}"

    @property
    def console(self) -> Path:
        return self.workdir / "px4.log"

    def console_text(self) -> str:
        try:
            return self.console.read_text(errors="replace")
        except OSError:
            return ""

    def ulogs(self) -> list[Path]:
        """PX4's own ULogs of this run, oldest first."""
        return sorted((self.workdir / "log").glob("*/*.ulg"))

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGTERM (PX4 exits on it, closing its ULog), then SIGKILL of its process group
        after ``timeout_s``; returns the exit status."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.terminate()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=timeout_s)
        return self.proc.returncode

    def __enter__(self) -> Px4Sitl:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_px4(instance: int = 0, speed_factor: float | None = None,
              params: dict[str, float | int] | None = None, workdir: Path | None = None,
              source: Path | None = None, timeout_s: float = 30.0) -> Px4Sitl:
    """Start PX4 SITL instance ``instance`` (SIH quadrotor) and wait (bounded) until its
    start-up script has run. ``params``: PX4 parameters set at start (as ``run-sih.sh
    -p``); ``workdir``: its working directory (default: a new temporary one), where its
    console (``px4.log``), parameters and ULogs (``log/``) stay. Px4SitlError when the
    firmware is missing, the instance's ports are taken, or it does not come up."""
    source = source or find_px4_sitl()
    if source is None:
        raise Px4SitlError("PX4 SITL not found: set MINTIME_PX4_SITL to the px4-sitl "
                           f"folder (looked in {', '.join(map(str, DEFAULT_LOCATIONS))})")
    taken = ports_taken(instance, companion=False)   # a companion may be listening already
    if taken:
        raise Px4SitlError(f"PX4 SITL instance {instance}: UDP port{'s' * (len(taken) > 1)} "
                           f"{', '.join(taken)} in use on 127.0.0.1")
    tree = runnable_tree(Path(source))
    workdir = Path(workdir) if workdir is not None else \
        Path(tempfile.mkdtemp(prefix=f"px4-sih-{instance}."))
    workdir.mkdir(parents=True, exist_ok=True)
    workdir = workdir.resolve()
    etc = workdir / "etc"
    if etc.is_symlink() or etc.exists():
        etc.unlink()
    etc.symlink_to(tree.resolve() / "etc")
    env = dict(os.environ, PX4_SYS_AUTOSTART="10040", PX4_SIMULATOR="sihsim",
               PX4_SIM_MODEL="sihsim_quadx")
    if speed_factor is not None and speed_factor != 1.0:
        env["PX4_SIM_SPEED_FACTOR"] = f"{speed_factor:g}"
    for name, value in (params or {}).items():
        env[f"PX4_PARAM_{name}"] = f"{value:g}" if isinstance(value, float) else str(value)
    with open(workdir / "px4.log", "wb") as console:
        proc = subprocess.Popen([str(tree / "bin" / "px4"), "-d", "-i", str(instance),
                                 str(workdir)], cwd=workdir, env=env, stdin=subprocess.DEVNULL,
                                stdout=console, stderr=subprocess.STDOUT,
                                start_new_session=True)
    px4 = Px4Sitl(proc, instance, workdir, speed_factor or 1.0)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        text = px4.console_text()
        if READY_LINE in text:
            if "Startup script returned successfully" not in text:
                px4.stop()
                raise Px4SitlError(f"PX4 SITL instance {instance}: its start-up script "
                                   f"failed (console {px4.console}):\n{_tail(text)}")
            return px4
        if proc.poll() is not None:
            raise Px4SitlError(f"PX4 SITL instance {instance} exited ({proc.returncode}) "
                               f"while starting (console {px4.console}):\n{_tail(text)}")
        time.sleep(0.05)   # polling its console file: there is nothing to wait on
    px4.stop()
    raise Px4SitlError(f"PX4 SITL instance {instance} did not finish starting within "
                       f"{timeout_s:g} s (console {px4.console}):\n{_tail(px4.console_text())}")


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def _tail(text: str, lines: int = 15) -> str:
    return "\n".join(text.splitlines()[-lines:])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.px4_sitl", description=__doc__
                                     .split("\n\n")[0])
    parser.add_argument("-i", "--instance", type=int, default=0)
    parser.add_argument("-s", "--speed-factor", type=float, default=None)
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("-w", "--workdir", type=Path, default=None)
    args = parser.parse_args(argv)
    params = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            parser.error(f"-p wants NAME=VALUE, got {item!r}")
        params[name] = value
    try:
        px4 = start_px4(args.instance, args.speed_factor, params, args.workdir)
    except Px4SitlError as exc:
        print(f"px4_sitl: {exc}", file=sys.stderr)
        return 2
    print(f"PX4 SITL instance {px4.instance} (system {px4.system_id}) running: companion "
          f"URL {px4.url}, console {px4.console}; Ctrl-C stops it", flush=True)
    # PX4 runs in its own session (so that stop() can end its whole group): SIGTERM to
    # this process must stop it too, not orphan it.
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        px4.proc.wait()
    except KeyboardInterrupt:
        pass
    finally:
        px4.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
