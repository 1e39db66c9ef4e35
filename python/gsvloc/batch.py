"""Many drives at once: :func:`localize_batch` and ``gsvloc batch``.

Each drive is localized as ``gsvloc run`` does it (:func:`gsvloc.commands.run_drive`,
that is :func:`gsvloc.localize_sequence`) by a worker: a local process (the default
engine, ``"processes"``: fresh interpreters that import gsvloc, and not the caller's
``__main__``, each sent one drive at a time) or a Ray task (``"ray"``, the optional extra
``pip install gsvloc[ray]``: a local Ray started for the batch, or a running
cluster given its address). Both engines run the same function on the same
inputs, so the outputs are those of ``gsvloc run``, byte for byte (:func:`compare_runs` lists where
two run folders differ).

The output folder ``out_dir`` holds::

    <name>/              one drive's run folder, as `gsvloc run --out <name>` writes it
    batch.json           every drive's status, reason, metrics and timings, and the batch's throughput
    batch.csv, batch.md  the combined table (one row per drive)
    .partial-<name>-...  a drive being written: renamed to <name> once complete
    .batch.lock          held while a batch writes here (a second batch on the folder is refused)

A drive is written into a temporary folder beside its final one and renamed into
place when its run is complete (an atomic rename, on the same file system), so a
folder ``<name>`` is always a whole run. A drive that fails (a bad file, an
exception) is recorded with its reason and the others go on. A worker that dies
(killed, out of memory, a crash in native code) has its drive retried, up to
``retries`` more times, in a new worker. A second batch with the same
``out_dir`` resumes: drives whose folder holds a complete run (a ``summary.json``
not marked interrupted, with every file it lists) are skipped, the others run,
and temporary folders left by an interrupted batch are removed first.

Workers open the panorama store read-only (``PanoramaStore(read_only=True)``:
views are not cached into it); nothing but the batch's own process writes into
``out_dir``'s top level. On a cluster, the store, the drives and ``out_dir``
must be at the same paths on every node (a shared file system), and gsvloc
installed there; the workers then open the store ``immutable`` as well (no
locks, no shared memory, which SQLite's write-ahead log cannot share between
hosts), once the batch's process has checkpointed it, and nothing may write
the store while the batch runs.

Convention:
    Times are wall-clock seconds; ``drives_per_min`` and ``frames_per_s`` count
    the drives run (and their frames) in this batch over its wall time, skipped
    drives left out. Metrics are those of each drive's ``summary.json`` (metres,
    horizontal: the distance to the ground-truth polyline and the time-aligned APE).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import multiprocessing
import multiprocessing.connection
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
import uuid
from collections import deque
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from gsvloc.io import InputError, write_bytes_atomic, write_json_atomic

ENGINES = ("processes", "ray")
DEFAULT_RETRIES = 1
RAY_INSTALL_HINT = "pip install gsvloc[ray]"
# Fault injection for the tests of the fault handling: "kill:NAME[:ROWS]" makes the worker running drive NAME
# kill itself (SIGKILL) on its first attempt once ROWS rows (default 20) of frames.csv are written;
# "raise:NAME" makes that drive raise an exception in the worker.
FAULT_ENV = "GSVLOC_BATCH_FAULT"
STATUSES = ("ok", "failed", "skipped")
PARTIAL_PREFIX = ".partial-"
BATCH_FILES = ("batch.json", "batch.csv", "batch.md")
LOCK_NAME = ".batch.lock"
TABLE_COLUMNS = ["drive", "status", "frames", "fused_rmse_m", "fused_ape_m", "gps_rmse_m", "streetview_rmse_m",
                 "streetview_ok", "wall_s", "attempts", "worker", "reason"]


# ---------------------------------------------------------------------------------------------- drives


@dataclass(frozen=True)
class BatchDrive:
    """One drive of a batch: its output folder's name under ``out_dir`` and its dataset or segment folder."""

    name: str
    path: Path


def read_drive_list(path: str | os.PathLike) -> list[Path]:
    """The drives listed in a text file: one folder per line; blank lines and ``#`` comments are skipped.

    A relative path is relative to the list file's folder.

    Raises:
        InputError: the file cannot be read or decoded.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"read_drive_list: cannot read {path} ({exc})") from None
    drives = []
    for line in text.splitlines():
        entry = line.strip()
        if entry and not entry.startswith("#"):
            drive = Path(entry).expanduser()
            drives.append(drive if drive.is_absolute() else path.parent / drive)
    return drives


def collect_drives(drives: Iterable[str | os.PathLike]) -> list[BatchDrive]:
    """Drives from folders and list files, each with a unique output name.

    Each entry is a drive folder (a gsvloc dataset or a comma2k19 segment) or a
    text file listing drive folders (:func:`read_drive_list`). A path that does not
    exist is kept as a drive (it fails with its reason when run). A drive listed
    twice is taken once. The name is the folder's name with characters other than
    letters, digits, ``.``, ``_`` and ``-`` replaced by ``_``; where two drives
    would share a name, each of them gets 8 hex digits of its absolute path's
    SHA-1 appended, so names do not depend on the order of the list.

    Returns:
        The drives in the order given, paths absolute.
    """
    paths: list[Path] = []
    for entry in drives:
        path = Path(entry).expanduser()
        paths.extend(read_drive_list(path) if path.is_file() else [path])
    unique = list(dict.fromkeys(Path(os.path.abspath(p)) for p in paths))
    bases = [_safe_name(p.name) for p in unique]
    counts: dict[str, int] = {}
    for base in bases:
        counts[base] = counts.get(base, 0) + 1
    named = []
    for path, base in zip(unique, bases):
        if counts[base] > 1:
            base = f"{base}-{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"
        named.append(BatchDrive(base, path))
    return named


def _safe_name(text: str) -> str:
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._")
    if not name or name in BATCH_FILES:
        name = f"drive_{name}" if name else "drive"
    return name


def complete_run(folder: str | os.PathLike) -> dict | None:
    """The ``summary.json`` of a complete run in ``folder``, or None.

    Complete: the summary parses, is not marked interrupted, and every file it lists exists.
    """
    folder = Path(folder)
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(summary, dict) or summary.get("interrupted") is not False:
        return None
    files = summary.get("files")
    if not isinstance(files, dict) or not all(isinstance(f, str) and (folder / f).is_file() for f in files.values()):
        return None
    return summary


def drive_metrics(summary: Mapping[str, Any]) -> dict:
    """What ``batch.json`` keeps of a run's ``summary.json``: frames, and per source its rows, statuses, errors.

    Per source with rows: ``rows``, ``ok``, ``statuses``, ``rmse_m`` and ``count`` (the
    distance to the ground-truth polyline), ``ape_rmse_m`` (horizontal time-aligned APE)
    and ``ape_3d_rmse_m``; None where the drive has no truth. ``updates`` counts the
    filter's accepted and rejected updates per kind. ``fused_rmse_m`` and
    ``fused_ape_m`` repeat the fused track's figures.
    """
    sources = {}
    for source, entry in (summary.get("sources") or {}).items():
        if not entry.get("rows"):
            continue
        error, ape = entry.get("error") or {}, entry.get("ape") or {}
        sources[source] = {"rows": entry["rows"], "ok": entry.get("statuses", {}).get("ok", 0),
                           "statuses": entry.get("statuses", {}), "rmse_m": error.get("rmse_m"),
                           "count": error.get("count"), "ape_rmse_m": (ape.get("horizontal") or {}).get("rmse_m"),
                           "ape_3d_rmse_m": (ape.get("3d") or {}).get("rmse_m")}
    fused = sources.get("fused", {})
    return {"frames": summary.get("frames_processed"), "num_frames": summary.get("num_frames"),
            "fused_rmse_m": fused.get("rmse_m"), "fused_ape_m": fused.get("ape_rmse_m"), "sources": sources,
            "updates": summary.get("updates", {}), "filter_started_from": summary.get("filter_started_from")}


def compare_runs(run: str | os.PathLike, reference: str | os.PathLike, *, rtol: float = 1e-9,
                 max_listed: int = 5) -> list[str]:
    """How two run folders' ``frames.csv`` and ``updates.csv`` differ (empty: they agree).

    Rows must match one to one; text cells (source, status, message) and integers
    exactly, numbers to ``rtol`` (relative, with the same absolute floor); NaN (an
    empty cell) equals NaN. ``rtol=0`` asks for equal numbers.

    Two runs of one drive on one machine, with the same build, options and store, write
    the same bytes (``gsvloc run`` in any process, or a batch's workers). Runs with
    other builds (another Ceres, SuiteSparse or BLAS), on other CPUs or with another
    version of gsvloc may differ in the last bits of a street-view fix's covariance,
    which the filter carries into every later row (about 1e-15 relative); comparing
    with ``rtol`` tells that from a real change.

    Returns:
        At most ``max_listed`` lines per file, each naming the row, the column and both values.
    """
    out = []
    for name in ("frames.csv", "updates.csv"):
        a, b = (Path(folder) / name for folder in (run, reference))
        if a.read_bytes() == b.read_bytes():
            continue
        with open(a, newline="") as fa, open(b, newline="") as fb:
            rows_a, rows_b = list(csv.reader(fa)), list(csv.reader(fb))
        found: list[str] = []
        if len(rows_a) != len(rows_b) or rows_a[:1] != rows_b[:1]:
            found.append(f"{name}: {len(rows_a) - 1} rows against {len(rows_b) - 1}, or other columns")
        header = rows_a[0] if rows_a else []
        for i, (ra, rb) in enumerate(zip(rows_a[1:], rows_b[1:]), start=2):
            for column, x, y in zip(header, ra, rb):
                if x != y and not _close(x, y, rtol):
                    found.append(f"{name} line {i}, {column}: {x!r} against {y!r}")
            if len(found) >= max_listed:
                break
        out.extend(found[:max_listed])
    return out


def _close(x: str, y: str, rtol: float) -> bool:
    try:
        u, v = float(x or "nan"), float(y or "nan")
    except ValueError:
        return False
    if math.isnan(u) or math.isnan(v):
        return math.isnan(u) and math.isnan(v)
    return abs(u - v) <= rtol * max(1.0, abs(u), abs(v))


# ---------------------------------------------------------------------------------------------- results


@dataclass
class DriveOutcome:
    """What became of one drive of a batch.

    Attributes:
        name: its folder's name under the batch's ``out_dir``.
        path: the drive's dataset or segment folder.
        status: "ok" (run now), "failed" (``reason`` says why) or "skipped" (a
            complete run was already there); "pending" while the batch runs, and
            in an interrupted batch's ``batch.json``.
        reason: why it failed, or why it was skipped.
        attempts: runs started (more than 1 where a worker died and it was retried).
        errors: the reason of each attempt that did not succeed.
        traceback: where the exception of a failed drive was raised (the worker's traceback).
        metrics: :func:`drive_metrics` of its summary (ok and skipped drives).
        timings: ``wall_s`` (the worker's time for the drive: opening, localizing,
            writing), ``localize_s`` (the run's own ``elapsed_s``), ``worker`` (host and
            process id); a skipped drive keeps those of the batch that ran it, when known.
    """

    name: str
    path: Path
    status: str = "pending"
    reason: str = ""
    attempts: int = 0
    errors: list[str] = field(default_factory=list)
    traceback: str = ""
    metrics: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.metrics.get("frames") or 0)

    def to_dict(self, out_dir: Path) -> dict:
        return {"name": self.name, "path": str(self.path), "status": self.status, "reason": self.reason,
                "out_dir": str(out_dir / self.name) if self.status in ("ok", "skipped") else None,
                "attempts": self.attempts, "errors": list(self.errors), "traceback": self.traceback or None,
                "metrics": self.metrics, "timings": self.timings}

    def table_row(self) -> dict:
        sources = self.metrics.get("sources", {})
        streetview = sources.get("streetview")
        return {"drive": self.name, "status": self.status, "frames": self.metrics.get("frames"),
                "fused_rmse_m": self.metrics.get("fused_rmse_m"), "fused_ape_m": self.metrics.get("fused_ape_m"),
                "gps_rmse_m": sources.get("gps", {}).get("rmse_m"),
                "streetview_rmse_m": streetview.get("rmse_m") if streetview else None,
                "streetview_ok": f"{streetview['ok']}/{streetview['rows']}" if streetview else None,
                "wall_s": self.timings.get("wall_s"), "attempts": self.attempts,
                "worker": self.timings.get("worker"), "reason": self.reason}


@dataclass
class BatchReport:
    """What :func:`localize_batch` did: one :class:`DriveOutcome` per drive, and the batch's figures.

    Attributes:
        out_dir: the batch's folder.
        engine: "processes" or "ray".
        workers: the workers it ran (processes, or Ray tasks at once).
        drives: per drive, in the order given.
        elapsed_s: the batch's wall time, from the start to the last drive.
        interrupted: the batch was interrupted (KeyboardInterrupt) before every drive ran.
        stale_removed: temporary folders of an earlier, interrupted batch removed at the start.
    """

    out_dir: Path
    engine: str
    workers: int
    drives: list[DriveOutcome]
    elapsed_s: float = 0.0
    interrupted: bool = False
    stale_removed: int = 0
    address: str | None = None
    retries: int = DEFAULT_RETRIES
    started_utc: str = ""
    options: dict = field(default_factory=dict)
    store: str | None = None
    store_immutable: bool = False

    def of(self, status: str) -> list[DriveOutcome]:
        return [d for d in self.drives if d.status == status]

    @property
    def ok(self) -> bool:
        """Every drive is done: ok or skipped."""
        return not self.interrupted and all(d.status in ("ok", "skipped") for d in self.drives)

    def counts(self) -> dict[str, int]:
        counts = {s: 0 for s in STATUSES}
        for d in self.drives:
            counts[d.status] = counts.get(d.status, 0) + 1
        return counts

    def throughput(self) -> dict:
        """Drives and frames run in this batch (ok ones) per minute and per second of its wall time."""
        ran = self.of("ok")
        frames = sum(d.frames for d in ran)
        t = self.elapsed_s
        return {"drives": len(ran), "frames": frames, "elapsed_s": t,
                "drives_per_min": 60.0 * len(ran) / t if t > 0 else None,
                "frames_per_s": frames / t if t > 0 else None}

    def table(self) -> list[dict]:
        """One row per drive: :data:`TABLE_COLUMNS`."""
        return [d.table_row() for d in self.drives]

    def markdown(self) -> str:
        """The combined table as markdown (what ``gsvloc batch`` prints and writes as batch.md)."""
        header = ["drive", "status", "frames", "fused RMSE m", "fused APE m", "GPS RMSE m", "SV RMSE m", "SV ok",
                  "wall s", "attempts", "worker", "reason"]
        lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
        for row in self.table():
            lines.append("| " + " | ".join(_cell(row[c]).replace("|", "/") for c in TABLE_COLUMNS) + " |")
        return "\n".join(lines)

    def csv(self) -> str:
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(TABLE_COLUMNS)
        for row in self.table():
            writer.writerow(["" if row[c] is None else row[c] for c in TABLE_COLUMNS])
        return out.getvalue()

    def lines(self) -> list[str]:
        """The table and one line of totals (what ``gsvloc batch`` prints)."""
        counts, speed = self.counts(), self.throughput()
        rate = (f" ({speed['drives_per_min']:.2f} drives/min, {speed['frames_per_s']:.1f} frames/s)"
                if speed["drives"] and speed["drives_per_min"] is not None else "")
        state = "interrupted: " if self.interrupted else ""
        return [self.markdown(), "",
                f"{state}{len(self.drives)} drives: {counts['ok']} ok, {counts['failed']} failed, "
                f"{counts['skipped']} skipped in {self.elapsed_s:.1f} s{rate}, {self.engine} x {self.workers} "
                f"-> {self.out_dir / 'batch.json'}"]

    def __str__(self) -> str:
        return "\n".join(self.lines())

    def to_dict(self) -> dict:
        """The content of ``batch.json``."""
        return {"format": "gsvloc-batch-1", "out_dir": str(self.out_dir), "store": self.store,
                "store_opened": "read-only, immutable" if self.store_immutable else "read-only",
                "engine": self.engine, "address": self.address, "workers": self.workers, "retries": self.retries,
                "started_utc": self.started_utc, "elapsed_s": self.elapsed_s, "interrupted": self.interrupted,
                "stale_removed": self.stale_removed, "counts": self.counts(), "throughput": self.throughput(),
                "options": self.options, "drives": [d.to_dict(self.out_dir) for d in self.drives]}

    def write(self) -> None:
        """Write batch.json, batch.csv and batch.md into ``out_dir`` (each atomically)."""
        from gsvloc.io import json_value

        write_json_atomic(self.out_dir / "batch.json", json_value(self.to_dict()))
        write_bytes_atomic(self.out_dir / "batch.csv", self.csv().encode())
        write_bytes_atomic(self.out_dir / "batch.md", (self.markdown() + "\n").encode())


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.3f}" if abs(value) < 100 else f"{value:.1f}"
    return str(value)


# ---------------------------------------------------------------------------------------------- the worker


def _run_task(task: dict) -> dict:
    """One attempt at one drive, in a worker: ``run_drive`` into the task's temporary folder.

    Never raises: an exception is returned as a failure with its reason (and the
    temporary folder removed). Runs in processes (:func:`_process_worker`) and in
    Ray tasks alike.
    """
    from gsvloc.commands import run_drive

    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    tmp = Path(task["tmp_dir"])
    fault = task.get("fault") or ""
    try:
        if fault.startswith("raise"):
            raise RuntimeError(f"{FAULT_ENV}: an exception raised in the worker for drive {task['name']}")
        if fault.startswith("kill"):
            _kill_after_rows(tmp / "frames.csv", int(fault.split(":")[1]) if ":" in fault else 20)
        store = Path(task["store"]) if task["store"] is not None else None
        result = run_drive(Path(task["path"]), tmp, task["values"], store=store, time_base=task["time_base"],
                           store_read_only=True, store_immutable=task.get("store_immutable", False))
        if fault.startswith("kill"):  # the drive ended before the rows: die now, before reporting it
            os.kill(os.getpid(), signal.SIGKILL)
        summary = result.summary
        return {"status": "ok", "metrics": drive_metrics(summary), "wall_s": time.perf_counter() - t0,
                "localize_s": summary.get("elapsed_s"), "worker": worker}
    except Exception as exc:  # a failed drive is a result; the others go on
        shutil.rmtree(tmp, ignore_errors=True)
        reason = " ".join(f"{type(exc).__name__}: {exc}".split())
        return {"status": "failed", "reason": reason, "traceback": traceback.format_exc(limit=8),
                "wall_s": time.perf_counter() - t0, "worker": worker}


def _kill_after_rows(frames_csv: Path, rows: int) -> None:
    """SIGKILL this process once ``frames_csv`` holds ``rows`` rows (a fault for the tests)."""
    def watch() -> None:
        while True:
            try:
                written = frames_csv.read_bytes().count(b"\n") - 1
            except OSError:
                written = 0
            if written >= rows:
                os.kill(os.getpid(), signal.SIGKILL)
            time.sleep(0.005)

    threading.Thread(target=watch, daemon=True, name="gsvloc-batch-fault").start()


def _worker_main(fd: int, parent_pid: int) -> None:
    """A worker process: runs the tasks sent over the socket ``fd``, one at a time, until it is sent None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the batch's process handles Ctrl-C and stops the workers
    _die_with_parent(parent_pid)
    conn = multiprocessing.connection.Connection(fd)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        conn.send(_run_task(task))


def _die_with_parent(parent_pid: int) -> None:
    """On Linux, have this process killed when the batch's process dies, so that no worker goes on writing."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            return
    if os.getppid() != parent_pid:  # it died before that
        os._exit(1)


# The worker's command line: a fresh interpreter that imports only gsvloc (not the caller's __main__, as
# multiprocessing's spawn would), with the caller's sys.path.
_WORKER_CODE = ("import json, sys; sys.path[:0] = json.loads(sys.argv[3]); "
                "from gsvloc.batch import _worker_main; _worker_main(int(sys.argv[1]), int(sys.argv[2]))")


# ---------------------------------------------------------------------------------------------- engines


class _Crash:
    """A worker that died with a task (retried), or a task its engine could not run."""

    def __init__(self, reason: str, retry: bool = True) -> None:
        self.reason, self.retry = reason, retry


class _Worker:
    """One local worker process and the connection (a socket pair) it takes tasks and returns results over.

    Unless the environment sets ``OMP_NUM_THREADS``, the worker's OpenMP loops get ``threads`` threads (as
    Ray does for its tasks), so that the workers together do not oversubscribe the CPUs.
    """

    def __init__(self, threads: int) -> None:
        ours, theirs = socket.socketpair()
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", str(threads))
        with theirs:
            self.process = subprocess.Popen(
                [sys.executable, "-c", _WORKER_CODE, str(theirs.fileno()), str(os.getpid()), json.dumps(sys.path)],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, env=env)
        self.conn = multiprocessing.connection.Connection(ours.detach())
        self.task: dict | None = None

    def exit_reason(self) -> str:
        try:
            code = self.process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = self.process.wait()
        return _exit_reason(code)

    def stop(self, force: bool) -> None:
        if force:
            self.process.kill()
        else:
            with contextlib.suppress(OSError):
                self.conn.send(None)
        try:
            self.process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.conn.close()


class _ProcessEngine:
    """Local worker processes, each sent one task at a time."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.threads = max(1, default_workers() // workers)
        self.idle = [_Worker(self.threads) for _ in range(workers)]
        self.busy: list[_Worker] = []

    def capacity(self) -> int:
        return len(self.idle)

    def running(self) -> int:
        return len(self.busy)

    def submit(self, task: dict) -> None:
        worker = self.idle.pop()
        try:
            worker.conn.send(task)
        except OSError:  # the idle worker is gone: a new one takes the task
            worker.stop(force=True)
            worker = _Worker(self.threads)
            worker.conn.send(task)
        worker.task = task
        self.busy.append(worker)

    def wait(self) -> list[tuple[dict, dict | _Crash]]:
        ready = set(multiprocessing.connection.wait([w.conn for w in self.busy]))
        done: list[tuple[dict, dict | _Crash]] = []
        for worker in [w for w in self.busy if w.conn in ready]:
            self.busy.remove(worker)
            task, worker.task = worker.task, None
            assert task is not None
            try:
                result = worker.conn.recv()
            except (EOFError, OSError, ValueError):  # it died: the socket closed (or a message was cut)
                result = None
            if isinstance(result, dict):
                self.idle.append(worker)
                done.append((task, result))
                continue
            done.append((task, _Crash(f"the worker process died ({worker.exit_reason()})")))
            worker.conn.close()
            self.idle.append(_Worker(self.threads))
        return done

    def close(self, force: bool = False) -> None:
        for worker in self.idle + self.busy:
            worker.stop(force)
        self.idle, self.busy = [], []


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def import_ray():
    """``import ray``, or ImportError saying how to install it (:data:`RAY_INSTALL_HINT`)."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"the ray engine needs Ray, which is not installed ({exc}): {RAY_INSTALL_HINT}") from None
    return ray


class _RayEngine:
    """Ray tasks: on a local Ray started here (``num_cpus=workers``), one already initialized, or a cluster."""

    def __init__(self, workers: int | None, address: str | None) -> None:
        ray = self.ray = import_ray()
        self.started = False
        if not ray.is_initialized():
            if address is not None:
                ray.init(address=address)
            else:
                ray.init(num_cpus=workers, include_dashboard=False)
            self.started = True
        if workers is None:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.workers = workers
        self.remote = ray.remote(num_cpus=1, max_retries=0)(_run_task)  # retried here, counted per drive
        self.refs: dict[Any, dict] = {}

    def capacity(self) -> int:
        return self.workers - len(self.refs)

    def running(self) -> int:
        return len(self.refs)

    def submit(self, task: dict) -> None:
        self.refs[self.remote.remote(task)] = task

    def wait(self) -> list[tuple[dict, dict | _Crash]]:
        ray = self.ray
        ready, _ = ray.wait(list(self.refs), num_returns=1)
        ready, _ = ray.wait(list(self.refs), num_returns=len(self.refs), timeout=0) if len(self.refs) > 1 else \
            (ready, None)
        done: list[tuple[dict, dict | _Crash]] = []
        for ref in ready:
            task = self.refs.pop(ref)
            try:
                done.append((task, ray.get(ref)))
            except ray.exceptions.RayTaskError as exc:  # the task raised outside run_drive: retrying cannot help
                done.append((task, _Crash(_first_line(exc), retry=False)))
            except ray.exceptions.RayError as exc:  # the worker or its node died
                done.append((task, _Crash(f"the Ray worker died ({type(exc).__name__}: {_first_line(exc)})")))
        return done

    def close(self, force: bool = False) -> None:
        if force:
            for ref in self.refs:
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref, force=True)
        self.refs = {}
        if self.started:
            self.ray.shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# ---------------------------------------------------------------------------------------------- the batch


def default_workers() -> int:
    """The CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _fault_for(name: str) -> str | None:
    """The fault :data:`FAULT_ENV` asks for drive ``name``: "kill[:ROWS]", "raise", or None."""
    text = os.environ.get(FAULT_ENV, "")
    kind, _, rest = text.partition(":")
    target, _, rows = rest.partition(":")
    if kind in ("kill", "raise") and target == name:
        return f"{kind}:{rows}" if rows else kind
    return None


@contextlib.contextmanager
def _lock(out_dir: Path):
    """Hold ``out_dir/.batch.lock`` (flock) for the block: one batch at a time writes a folder."""
    with open(out_dir / LOCK_NAME, "a+") as lock:
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            yield
            return
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(f"localize_batch: another gsvloc batch is writing into {out_dir}") from None
        try:
            yield
        finally:
            fcntl.flock(lock.fileno(), fcntl.LOCK_UN)


def _options_values(options) -> dict:
    """SequenceOptions fields as a dict (what run_drive takes), checked here so that bad options fail at once."""
    from gsvloc.commands import _options_from_dict
    from gsvloc.sequence import SequenceOptions

    if options is None:
        values: dict = {}
    elif isinstance(options, SequenceOptions):
        values = options.to_dict()
    elif isinstance(options, Mapping):
        values = dict(options)
    else:
        raise TypeError(f"localize_batch: options must be a SequenceOptions, a dict or None "
                        f"(got {type(options).__name__})")
    _options_from_dict(SequenceOptions, values).check()
    return values


def _checkpoint(store: Path) -> None:
    """Empty the store's write-ahead log into its file, where it holds changes (for immutable readers)."""
    wal = store.with_name(store.name + "-wal")
    if store.is_file() and wal.is_file() and wal.stat().st_size > 0:
        from gsvloc.store import PanoramaStore

        with PanoramaStore(store) as writable:
            writable.checkpoint()


def _previous_timings(out_dir: Path) -> dict[str, dict]:
    """Per drive name, the timings an earlier batch.json in ``out_dir`` recorded for a drive it ran."""
    try:
        previous = json.loads((out_dir / "batch.json").read_text(encoding="utf-8"))
        return {d["name"]: d.get("timings") or {} for d in previous.get("drives", [])
                if d.get("status") == "ok" and isinstance(d.get("name"), str)}
    except (OSError, ValueError, AttributeError, KeyError, TypeError):
        return {}


def localize_batch(drives: Iterable[str | os.PathLike] | str | os.PathLike, store: str | os.PathLike | None,
                   out_dir: str | os.PathLike, *, engine: str = "processes", workers: int | None = None,
                   address: str | None = None, options=None, retries: int = DEFAULT_RETRIES,
                   time_base: str = "start", immutable_store: bool | None = None,
                   log: Callable[[str], None] | None = None) -> BatchReport:
    """Localize many drives, each into its own folder under ``out_dir``, as ``gsvloc run`` would.

    Args:
        drives: drive folders (gsvloc datasets or comma2k19 segments) and text files
            listing them, one per line (:func:`collect_drives`); or one such path.
        store: the SQLite panorama store every drive is localized against, opened
            read-only by the workers; None: each drive's own panoramas.
        out_dir: the batch's folder (created if missing). Drives whose folder there
            already holds a complete run are skipped.
        engine: "processes" (local worker processes) or "ray" (Ray tasks; needs the
            ``ray`` extra).
        workers: worker processes, or Ray tasks at once; None: the CPU count (Ray on a
            cluster: the cluster's CPUs). A local Ray is started with ``num_cpus=workers``.
        address: the Ray cluster to connect to (``ray.init(address=...)``, e.g. "auto"
            or "ray://head:10001"); None starts a local Ray unless one is initialized.
        options: :class:`gsvloc.SequenceOptions` or a dict of its fields, for every drive.
        retries: how many more times a drive is run after its worker died.
        time_base: how ``options``' times count (:func:`gsvloc.commands.run_drive`).
        immutable_store: workers open the store ``immutable`` too (no locks, no shared
            memory: for workers on other hosts than the store's, on a network file
            system), after this process checkpoints its write-ahead log; nothing may
            write the store during the batch. None: with a Ray cluster's ``address``.
        log: called with a line as each drive finishes.

    Returns:
        The :class:`BatchReport`, also written as ``batch.json``, ``batch.csv`` and
        ``batch.md`` (``batch.json`` after every drive).

    Raises:
        ImportError: engine "ray" without Ray installed (the message says ``pip install gsvloc[ray]``).
        InputError: no such store, a damaged store, an unreadable drive list, or
            another batch writing into ``out_dir``.
        ValueError, TypeError: a bad engine, worker count, retry count or option.
        KeyboardInterrupt: after stopping the workers and writing ``batch.json``
            (``interrupted``: true); the next batch resumes.
    """
    if engine not in ENGINES:
        raise ValueError(f"localize_batch: engine must be one of {', '.join(ENGINES)} (got {engine!r})")
    if engine == "ray":
        import_ray()
    elif address is not None:
        raise ValueError("localize_batch: address is for engine='ray'")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"localize_batch: workers must be a positive integer or None (got {workers!r})")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"localize_batch: retries must be an integer >= 0 (got {retries!r})")
    values = _options_values(options)
    if isinstance(drives, (str, os.PathLike)):
        drives = [drives]
    batch = collect_drives(drives)
    store_path = Path(os.path.abspath(store)) if store is not None else None
    immutable = immutable_store if immutable_store is not None else (engine == "ray" and address is not None)
    if store_path is not None:
        from gsvloc.commands import open_store

        if immutable:
            _checkpoint(store_path)
        with open_store(store_path, read_only=True, immutable=immutable):  # fail now, not once per drive
            pass
    out = Path(os.path.abspath(out_dir))
    out.mkdir(parents=True, exist_ok=True)
    say = log or (lambda line: None)
    with _lock(out):
        stale = [p for p in out.glob(PARTIAL_PREFIX + "*")]
        for p in stale:
            shutil.rmtree(p, ignore_errors=True)
        report = BatchReport(out, engine, workers or 0, [DriveOutcome(d.name, d.path) for d in batch],
                             stale_removed=len(stale), address=address, retries=retries,
                             started_utc=datetime.now(timezone.utc).isoformat(timespec="seconds"),
                             options=values, store=str(store_path) if store_path is not None else None,
                             store_immutable=immutable)
        previous = _previous_timings(out)
        todo = []
        for outcome in report.drives:
            summary = complete_run(out / outcome.name)
            if summary is not None:
                outcome.status, outcome.reason = "skipped", "already done"
                outcome.metrics = drive_metrics(summary)
                outcome.timings = previous.get(outcome.name, {})
                say(f"{outcome.name}: skipped (already done)")
            else:
                todo.append(outcome)
        count = min(workers or default_workers(), max(1, len(todo)))
        report.workers = count
        start = time.perf_counter()
        report.write()
        if todo:
            try:
                _run(report, todo, count, engine, address, workers, retries,
                     {"store": str(store_path) if store_path is not None else None, "values": values,
                      "time_base": time_base, "store_immutable": immutable}, start, say)
            except KeyboardInterrupt:
                report.interrupted = True
                report.elapsed_s = time.perf_counter() - start
                report.write()
                raise
        report.elapsed_s = time.perf_counter() - start
        report.write()
    return report


def _run(report: BatchReport, todo: list[DriveOutcome], count: int, engine_name: str, address: str | None,
         workers: int | None, retries: int, common: dict, start: float, say: Callable[[str], None]) -> None:
    """Run ``todo`` on the engine until each is ok or failed, writing batch.json after each drive."""
    out = report.out_dir
    if engine_name == "ray":
        engine: _ProcessEngine | _RayEngine = _RayEngine(count if workers is not None or address is None else None,
                                                         address)
        report.workers = engine.workers
    else:
        engine = _ProcessEngine(count)
    queue = deque(todo)
    by_name = {d.name: d for d in todo}
    force = True
    try:
        while queue or engine.running():
            while queue and engine.capacity() > 0:
                outcome = queue.popleft()
                outcome.attempts += 1
                tmp = out / f"{PARTIAL_PREFIX}{outcome.name}-{outcome.attempts}-{uuid.uuid4().hex[:8]}"
                engine.submit({**common, "name": outcome.name, "path": str(outcome.path), "tmp_dir": str(tmp),
                               "attempt": outcome.attempts,
                               "fault": _fault_for(outcome.name) if outcome.attempts == 1 else None})
            for task, result in engine.wait():
                outcome = by_name[task["name"]]
                tmp = Path(task["tmp_dir"])
                if isinstance(result, _Crash):
                    shutil.rmtree(tmp, ignore_errors=True)
                    outcome.errors.append(result.reason)
                    if result.retry and outcome.attempts <= retries:
                        say(f"{outcome.name}: {result.reason}; retrying (attempt {outcome.attempts + 1})")
                        queue.append(outcome)
                        continue
                    outcome.status = "failed"
                    outcome.reason = result.reason + (f" ({outcome.attempts} attempts)" if outcome.attempts > 1
                                                      else "")
                elif result["status"] == "ok":
                    _move_into_place(tmp, out / outcome.name)
                    outcome.status, outcome.metrics = "ok", result["metrics"]
                    outcome.timings = {"wall_s": result["wall_s"], "localize_s": result.get("localize_s"),
                                       "worker": result["worker"]}
                else:
                    shutil.rmtree(tmp, ignore_errors=True)
                    outcome.status, outcome.reason = "failed", result["reason"]
                    outcome.errors.append(result["reason"])
                    outcome.traceback = result.get("traceback", "")
                    outcome.timings = {"wall_s": result["wall_s"], "worker": result["worker"]}
                report.elapsed_s = time.perf_counter() - start
                report.write()
                say(_outcome_line(outcome))
        force = False
    finally:
        engine.close(force=force)
        for p in out.glob(PARTIAL_PREFIX + "*"):  # the drives in flight when interrupted
            shutil.rmtree(p, ignore_errors=True)


def _move_into_place(tmp: Path, final: Path) -> None:
    """Rename a complete run folder to its final name, replacing an incomplete folder there."""
    if final.exists():  # not a complete run (those are skipped): an incomplete one, replaced
        aside = final.with_name(f"{PARTIAL_PREFIX}{final.name}-replaced-{uuid.uuid4().hex[:8]}")
        os.rename(final, aside)
        shutil.rmtree(aside, ignore_errors=True)
    os.rename(tmp, final)


def _outcome_line(outcome: DriveOutcome) -> str:
    if outcome.status != "ok":
        return f"{outcome.name}: {outcome.status}: {outcome.reason}"
    rmse = outcome.metrics.get("fused_rmse_m")
    figure = f", fused RMSE {rmse:.2f} m" if isinstance(rmse, (int, float)) else ""
    return (f"{outcome.name}: ok, {outcome.frames} frames in {outcome.timings.get('wall_s', 0.0):.1f} s"
            f"{figure} ({outcome.timings.get('worker')})")


__all__ = ["BatchDrive", "BatchReport", "DEFAULT_RETRIES", "DriveOutcome", "ENGINES", "FAULT_ENV",
           "RAY_INSTALL_HINT", "collect_drives", "compare_runs", "complete_run", "default_workers", "drive_metrics",
           "import_ray", "localize_batch", "read_drive_list"]
