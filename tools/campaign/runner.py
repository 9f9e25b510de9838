"""Run a campaign on Dask, one task per flight, and keep every result as it comes.

The engine is ``dask.distributed``: an embedded ``LocalCluster`` of worker processes
(one thread each: a flight is pure-Python CPU work) on 127.0.0.1, or an existing cluster
given by its scheduler's address. The plan is made once, here, and shipped to the
workers (``Client.scatter``); each task is ``tools.campaign.flight.fly_case``.

The campaign folder (``--out``) holds ``campaign.json`` (which campaign it is),
``results/ID.json`` (one per finished flight, written atomically: a killed campaign
resumes with the same command and flies only what is missing) and ``flights/ID/`` (the
logs kept). A folder holding another campaign is refused rather than mixed.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tools.campaign.spec import CampaignSpec, SpecError

#: how long an address given with --scheduler may take to answer: with the start-up
#: before it, an unreachable scheduler is refused within 10 s
CONNECT_TIMEOUT_S = 5.0


class SchedulerError(RuntimeError):
    """The scheduler given by address does not answer."""


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader sees all of it or nothing."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


@dataclass
class CampaignDir:
    """The campaign's folder and what it holds."""

    root: Path
    spec: CampaignSpec

    @property
    def results(self) -> Path:
        return self.root / "results"

    def prepare(self) -> None:
        """Create the folder, or check it holds this campaign (SpecError if another)."""
        self.root.mkdir(parents=True, exist_ok=True)
        marker = self.root / "campaign.json"
        fp = self.spec.fingerprint()
        if marker.exists():
            try:
                held = json.loads(marker.read_text()).get("fingerprint")
            except (OSError, ValueError):
                held = None
            if held != fp:
                raise SpecError(f"{self.root}: holds another campaign (fingerprint {held}, "
                                f"this one is {fp}); give another --out")
            return
        write_atomic(marker, json.dumps({
            "fingerprint": fp, "spec": str(self.spec.path), "mission": self.spec.mission_ref,
            "method": self.spec.method, "flights": self.spec.size,
            "spec_text": self.spec.path.read_text(encoding="utf-8")
            if self.spec.path.exists() else ""}, indent=2).encode())

    def done(self) -> set[str]:
        return {p.stem for p in self.results.glob("*.json")} if self.results.exists() \
            else set()

    def record(self, row: dict) -> dict:
        """Keep one finished flight: its log (if it came back), then its row."""
        log = row.pop("log_bytes", None)
        if log is not None:
            path = self.root / "flights" / row["flight_id"] / "flight.mcap"
            write_atomic(path, log)
            row["log"] = str(path.relative_to(self.root))
        else:
            row["log"] = None
        write_atomic(self.results / f"{row['flight_id']}.json",
                     json.dumps(row, allow_nan=False, default=_json_default).encode())
        return row

    def rows(self) -> list[dict]:
        """Every recorded row, in the campaign's order."""
        out = []
        for case in self.spec.cases():
            p = self.results / f"{case.flight_id}.json"
            if p.exists():
                out.append(json.loads(p.read_text()))
        return out


def _json_default(v):
    if hasattr(v, "item"):
        return v.item()
    raise TypeError(f"not JSON: {type(v).__name__}")


def connect(scheduler: str | None, workers: int,
            connect_timeout_s: float = CONNECT_TIMEOUT_S):
    """A Dask client: to ``scheduler`` (SchedulerError within ``connect_timeout_s`` if it
    does not answer), or to a new LocalCluster of ``workers`` processes on 127.0.0.1."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=connect_timeout_s, set_as_default=False), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(f"the Dask scheduler at {scheduler} does not answer within "
                                 f"{connect_timeout_s:g} s: {exc}") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster, set_as_default=False), cluster


def run_campaign(spec: CampaignSpec, out: Path, workers: int, scheduler: str | None,
                 keep_logs: bool, progress,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S) -> tuple[list[dict], bool]:
    """Fly what is missing; (every row, in order; whether it was interrupted)."""
    from distributed import as_completed

    from bridge.cli import load_plan
    from tools.campaign.flight import fly_case

    folder = CampaignDir(out, spec)
    folder.prepare()
    done = folder.done()
    todo = [c for c in spec.cases() if c.flight_id not in done]
    progress.start(spec.size, spec.size - len(todo))
    if not todo:
        return folder.rows(), False
    client = cluster = None
    interrupted = False
    futures = []
    try:
        # The cluster first: a scheduler that does not answer is said before the plan
        # is made, not after.
        client, cluster = connect(scheduler, workers, connect_timeout_s)
        traj, name, _source, _text, _plan = load_plan(spec.mission_ref, spec.method, None)
        [shipped] = client.scatter([traj], broadcast=True)
        fp = spec.fingerprint()
        futures = [client.submit(fly_case, case, shipped, name, spec.vehicle_time_limit_s,
                                 keep_logs, spec.replan_latency_s, spec.stream_rates,
                                 key=f"flight-{fp}-{case.flight_id}", pure=False)
                   for case in todo]
        by_key = {f.key: case for f, case in zip(futures, todo, strict=True)}
        for fut in as_completed(futures, loop=client.loop):
            case = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - a worker died under it, say
                row = {**case.as_row(), "status": "error",
                       "error": f"the task failed on the cluster: {type(exc).__name__}: {exc}"}
            progress.flight(folder.record(row))
    except KeyboardInterrupt:
        interrupted = True
        if client is not None:
            client.cancel(futures)
    finally:
        _close(client, cluster)
    progress.finish()
    return folder.rows(), interrupted


def _close(client, cluster) -> None:
    try:
        if client is not None:
            client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=10)
    except Exception as exc:  # noqa: BLE001 - closing must not hide the results
        print(f"mintime campaign: warning: closing the cluster: {exc}", file=sys.stderr)


class Progress:
    """Flights done/total, failures, rate and ETA: one redrawn bar on a terminal, a
    plain line every ``every_s`` seconds (and at the end) otherwise."""

    def __init__(self, stream=sys.stderr, every_s: float = 10.0) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.every_s = every_s

    def start(self, total: int, done: int) -> None:
        self.total, self.done, self.failed = total, done, 0
        self.resumed = done
        self.t0 = self._last = time.monotonic()
        if done:
            self._line(f"resuming: {done} of {total} flights already done")

    def flight(self, row: dict) -> None:
        self.done += 1
        if row.get("status") != "ok":
            self.failed += 1
        now = time.monotonic()
        if self.tty or now - self._last >= self.every_s or self.done == self.total:
            self._last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        flown = self.done - self.resumed
        rate = flown / max(now - self.t0, 1e-9)
        left = self.total - self.done
        eta = f"{left / rate / 60:.1f} min" if rate > 0 else "?"
        text = (f"{self.done}/{self.total} flights, {self.failed} not ok, "
                f"{rate * 3600:.0f} flights/h, ETA {eta}")
        if self.tty:
            width = 30
            filled = int(width * self.done / max(self.total, 1))
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text}   ")
            self.stream.flush()
        else:
            self._line(text)

    def _line(self, text: str) -> None:
        if self.tty:
            self.stream.write("\n")
        print(f"[campaign] {text}", file=self.stream, flush=True)

    def finish(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
