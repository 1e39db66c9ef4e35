"""Fetching panoramas along a route into a store: :func:`fetch_along` and its options and report.

The steps, for any :class:`~gsvloc.fetch.sources.PanoramaSource`:

1. **Look up** the source at every sample of the route (:meth:`Route.samples`), within
   ``radius_m``; with ``history``, add each found panorama's other capture dates.
   Panoramas are deduplicated by id and kept only within ``radius_m`` of a sample
   (the samples lie on the route, at most ``spacing_m`` apart).
2. **Skip** what is done: a pano id already in the store is not fetched again; one
   whose image is already in the panorama folder (listed in its ``panoramas.csv``,
   decoding, 2:1) is imported without downloading.
3. **Download** the others at ``zoom``: complete the metadata by id where needed (and
   fetch the depth map), download the equirectangular image, **validate** it (decodes
   with OpenCV, 2:1 within a pixel, at least ``min_width_px`` wide) and write it as
   ``<pano_id>.jpg`` (its depth as ``<pano_id>.depth.npz``) into the folder, atomically.
4. **Import** every ``import_every`` panoramas, through the store's own importer
   (:meth:`gsvloc.PanoramaStore.import_folder` on the folder's ``panoramas.csv``, only
   the new ids), then cache each depth map in the store under :data:`DEPTH_KEY`.

Every lookup, metadata and download call to the source waits for the minimum interval
``1 / rate_hz`` since the previous one (``history`` and ``depth`` read what those
calls answered, so they do not wait unless retried), and a call that fails with a network error (see :func:`is_transient`) is
retried after ``backoff_s``, ``2 backoff_s``, ``4 backoff_s``, ... (at most
``max_backoff_s``) up to ``max_retries`` times. A failure of one lookup or panorama is
a row of the report and the fetch goes on; the report is written at the end (also
when interrupted) as ``fetch_report.csv`` in the folder.

The panorama folder is ``<store stem>_panoramas/`` beside the store file
(:func:`panorama_folder`): ``city.sqlite`` keeps its images in ``city_panoramas/``. Its
``panoramas.csv`` is in the import format (docs/dataset-format.md), so the folder can
also be imported elsewhere with ``gsvloc import OTHER.sqlite city_panoramas``.

Convention:
    Metres, degrees and seconds as the names say; metadata in gsvloc's conventions
    (docs/conventions.md; each source converts its own, see
    :mod:`gsvloc.fetch.streetview`). Depth maps: (h, w) float32 metres along each ray,
    +inf where there is no surface, in the image's layout.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from gsvloc._options import Options, check_number, fail
from gsvloc.fetch.route import Route, ecef_ground, read_route
from gsvloc.fetch.sources import SOURCES, PanoramaSource, SourcePanorama, make_source
from gsvloc.io import InputError, write_bytes_atomic
from gsvloc.progress import Progress
from gsvloc.report import write_csv_atomic
from gsvloc.types import PANORAMA_COLUMNS

DEPTH_KEY = "depth-v1"
"""Store cache key of a fetched depth map: ``{"depth_m": (h, w) float32}`` (see :func:`read_depth`)."""

MANIFEST_NAME = "panoramas.csv"
REPORT_NAME = "fetch_report.csv"
REPORT_COLUMNS = ("pano_id", "sample", "stage", "status", "message")
STAGES = ("lookup", "history", "metadata", "download", "validate", "depth", "import")
_DEPTH_SUFFIX = ".depth.npz"
_SAFE_ID = re.compile(r"[A-Za-z0-9_\-]+")

_sleep = time.sleep  # module attributes, looked up at each call, so that tests can replace them
_monotonic = time.monotonic


@dataclass(frozen=True)
class FetchOptions(Options):
    """How :func:`fetch_along` fetches. Build from kwargs or :meth:`from_dict`.

    Convention:
        Metres, seconds, pixels and hertz as the field names say.
    """

    radius_m: float = 30.0  # m, lookup radius around each sample; panoramas farther from the route are dropped
    spacing_m: float = 10.0  # m, between samples along the route (the grid step of a bounding box)
    source: str = "streetview"  # a name of gsvloc.fetch.SOURCES
    history: bool = False  # also fetch the other capture dates of each panorama found
    zoom: int = 3  # image size level, 0 (smallest) .. 5; the source gives its largest where it has less
    depth: bool = True  # keep the source's depth map where it has one
    rate_hz: float = 2.0  # at most this many calls to the source per second
    max_retries: int = 4  # retries of a call that failed with a network error
    backoff_s: float = 1.0  # s, wait before the first retry; doubled for each further one
    max_backoff_s: float = 60.0  # s, longest wait between retries
    min_width_px: int = 256  # px, a narrower image is rejected
    jpeg_quality: int = 95  # quality of the JPEG a downloaded image is written as, 1..100
    import_every: int = 50  # panoramas per import transaction

    def check(self) -> None:
        check_number(self, "radius_m", low=0.0, low_open=True)
        check_number(self, "spacing_m", low=0.0, low_open=True)
        if self.source not in SOURCES:
            fail(self, "source", f"must be one of {', '.join(sorted(SOURCES))}")
        for name in ("history", "depth"):
            if not isinstance(getattr(self, name), bool):
                fail(self, name, "must be a bool")
        check_number(self, "zoom", low=0, high=7, integer=True)
        check_number(self, "rate_hz", low=0.0, low_open=True)
        check_number(self, "max_retries", low=0, high=20, integer=True)
        check_number(self, "backoff_s", low=0.0)
        check_number(self, "max_backoff_s", low=0.0)
        check_number(self, "min_width_px", low=1, integer=True)
        check_number(self, "jpeg_quality", low=1, high=100, integer=True)
        check_number(self, "import_every", low=1, integer=True)


@dataclass(frozen=True)
class FetchRow:
    """One row of the fetch report: what happened to one panorama, or to one failed lookup.

    ``status`` is "fetched" (downloaded and imported), "on_disk" (imported from an image
    already in the folder), "in_store" (already in the store; nothing done),
    "out_of_radius" (found, but farther than ``radius_m`` from the route) or "failed"
    (``stage`` says where, ``message`` why). ``sample`` is the index of the route
    sample whose lookup found the panorama (or failed).
    """

    pano_id: str
    sample: int | None
    stage: str
    status: str
    message: str = ""


@dataclass(frozen=True)
class FetchReport:
    """What one :func:`fetch_along` did.

    Attributes:
        store: the store file; folder: the panorama folder; report_path: its fetch_report.csv.
        samples: route samples looked up; samples_without_panorama: those that found none.
        found: distinct panoramas found (history included); kept: those within ``radius_m``.
        rows: one :class:`FetchRow` per panorama found and per failed lookup, in order.
        counts: rows by status; failures: failed rows by stage.
        depth_kept: depth maps cached in the store by this run.
        no_heading: imported panoramas whose source gave no heading (see
            :meth:`gsvloc.PanoramaStore.estimate_headings`).
        interrupted: the fetch was stopped before the end (what was done is kept).

    Convention:
        Counts are panoramas, except ``samples*``.
    """

    store: str
    folder: str
    report_path: str
    samples: int = 0
    samples_without_panorama: int = 0
    found: int = 0
    kept: int = 0
    rows: tuple[FetchRow, ...] = ()
    depth_kept: int = 0
    no_heading: int = 0
    interrupted: bool = False
    counts: dict[str, int] = field(default_factory=dict)
    failures: dict[str, int] = field(default_factory=dict)

    @property
    def fetched(self) -> int:
        return self.counts.get("fetched", 0)

    @property
    def failed(self) -> int:
        return self.counts.get("failed", 0)

    def __str__(self) -> str:
        c = self.counts
        failures = (" (" + ", ".join(f"{stage}: {n}" for stage, n in sorted(self.failures.items())) + ")"
                    if self.failures else "")
        text = (f"{self.store}: {self.samples} samples ({self.samples_without_panorama} without a panorama), "
                f"{self.found} panoramas found, {self.kept} within the radius; {c.get('fetched', 0)} fetched, "
                f"{c.get('on_disk', 0)} imported from disk, {c.get('in_store', 0)} already in the store, "
                f"{c.get('failed', 0)} failed{failures}; {self.depth_kept} depth maps kept")
        if self.no_heading:
            text += f"; {self.no_heading} without heading"
        if self.interrupted:
            text += "; interrupted"
        return text + f"\n  images: {self.folder}\n  report: {self.report_path}"


def panorama_folder(store_path: str | os.PathLike) -> Path:
    """The folder :func:`fetch_along` writes a store's panoramas into: ``<stem>_panoramas`` beside it."""
    path = Path(os.path.abspath(store_path))
    return path.parent / f"{path.stem}_panoramas"


def read_depth(store, pano_id: str) -> np.ndarray | None:
    """The depth map kept for ``pano_id``, or None when it has none.

    Reads the store's cache (:data:`DEPTH_KEY`), else the ``<pano_id>.depth.npz`` beside
    the panorama's image (the cache entry goes when the panorama's heading is set).

    Args:
        store: an open :class:`gsvloc.PanoramaStore`.
        pano_id: a stored panorama.

    Returns:
        (h, w) float32 metres along each pixel's ray, +inf where there is no surface.

    Raises:
        KeyError: no such panorama.

    Convention:
        The depth map's rows and columns cover the sphere as the image's do (row 0 at the
        zenith, docs/conventions.md), at the depth map's own resolution.
    """
    cached = store.get_cached(pano_id, DEPTH_KEY)
    if isinstance(cached, dict) and "depth_m" in cached:
        return cached["depth_m"]
    path = _depth_path(Path(store.get(pano_id).image_path))
    if path.is_file():
        with np.load(path, allow_pickle=False) as npz:
            return npz["depth_m"]
    return None


def is_transient(exc: BaseException) -> bool:
    """Whether ``exc`` is a network failure worth retrying.

    True for timeouts and connection errors, ``requests`` exceptions (an HTTP error only
    for status 429 or 5xx; malformed URLs never), ``aiohttp`` client errors (a response
    error only for 429 or 5xx), an invalid JSON body (a server's error page) and any
    exception carrying an HTTP ``status``/``status_code`` of 429 or 5xx.
    """
    if isinstance(exc, (TimeoutError, ConnectionError)):
        return True
    verdict = _requests_transient(exc)
    if verdict is None:
        verdict = _aiohttp_transient(exc)
    if verdict is not None:
        return verdict
    if isinstance(exc, json.JSONDecodeError):
        return True
    status = getattr(exc, "status", None) or getattr(exc, "status_code", None)
    return isinstance(status, int) and not isinstance(status, bool) and (status == 429 or 500 <= status < 600)


def _requests_transient(exc: BaseException) -> bool | None:
    """is_transient for a ``requests`` exception; None for any other exception."""
    try:
        import requests
    except ImportError:  # pragma: no cover - requests comes with streetlevel
        return None
    if not isinstance(exc, requests.exceptions.RequestException):
        return None
    if isinstance(exc, (requests.exceptions.InvalidURL, requests.exceptions.MissingSchema,
                        requests.exceptions.InvalidSchema)):
        return False
    status = getattr(getattr(exc, "response", None), "status_code", None)
    if isinstance(exc, requests.exceptions.HTTPError) and isinstance(status, int):
        return status == 429 or status >= 500
    return True


def _aiohttp_transient(exc: BaseException) -> bool | None:
    """is_transient for an ``aiohttp`` exception; None for any other exception."""
    try:
        import aiohttp
    except ImportError:  # pragma: no cover - aiohttp comes with streetlevel
        return None
    if isinstance(exc, aiohttp.ClientResponseError):
        return exc.status == 429 or exc.status >= 500
    if isinstance(exc, aiohttp.ClientError):
        return True
    return None


class _Failed(Exception):
    """One item failed at one stage; the message goes into the report."""


class _Caller:
    """Calls the source: a minimum interval between calls, retries with exponential backoff."""

    def __init__(self, options: FetchOptions) -> None:
        self.interval_s = 1.0 / options.rate_hz
        self.options = options
        self.last_s: float | None = None
        self.retries = 0

    def __call__(self, function: Callable, *args, limited: bool = True, **kwargs):
        attempt = 0
        while True:
            if limited or attempt:
                if self.last_s is not None:
                    wait_s = self.last_s + self.interval_s - _monotonic()
                    if wait_s > 0:
                        _sleep(wait_s)
                self.last_s = _monotonic()
            try:
                return function(*args, **kwargs)
            except Exception as exc:
                what = f"{type(exc).__name__}: {exc}".strip()
                if not is_transient(exc):
                    raise _Failed(what) from exc
                if attempt >= self.options.max_retries:
                    raise _Failed(f"network error, gave up after {attempt + 1} attempt(s): {what}") from exc
                _sleep(min(self.options.max_backoff_s, self.options.backoff_s * 2.0 ** attempt))
                attempt += 1
                self.retries += 1


def validate_image(data: bytes, min_width_px: int = 256) -> tuple[int, int]:
    """Check an encoded panorama: it decodes, is 2:1 (within one pixel) and at least ``min_width_px`` wide.

    Returns:
        ``(width_px, height_px)``.

    Raises:
        ValueError: saying what is wrong with it.
    """
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if image is None or image.size == 0:
        raise ValueError(f"the image does not decode ({len(data)} bytes; corrupt, truncated or not an image)")
    height, width = image.shape[:2]
    if abs(width - 2 * height) > 1:
        raise ValueError(f"the image is {width}x{height}, not 2:1 (not an equirectangular panorama)")
    if width < min_width_px:
        raise ValueError(f"the image is {width}x{height}, narrower than min_width_px={min_width_px}")
    return width, height


def fetch_along(store, route: Route | str | os.PathLike, options: FetchOptions | dict | None = None, *,
                source: PanoramaSource | None = None, folder: str | os.PathLike | None = None,
                progress: bool = True) -> FetchReport:
    """Fetch the panoramas along ``route`` into ``store`` (``gsvloc fetch``).

    See the module docstring for the steps. A second run over the same route fetches
    only what the first did not (failures, and panoramas new at the source).

    Args:
        store: the store file (created when missing) or an open :class:`gsvloc.PanoramaStore`.
        route: a :class:`~gsvloc.fetch.route.Route` or anything :func:`read_route` reads
            (a drive or comma2k19 folder, a .gpx, .geojson or gps .csv file, ``bbox:S,W,N,E``).
        options: :class:`FetchOptions`, a dict of its fields, or None (defaults).
        source: the panorama source; default: ``make_source(options.source)``.
        folder: where the images go; default :func:`panorama_folder` of the store.
        progress: show progress (a bar on a terminal, a line every 10 % otherwise).

    Returns:
        The :class:`FetchReport` (also written as ``fetch_report.csv`` in the folder).

    Raises:
        InputError: an unreadable route, store or panorama folder manifest.
        ValueError: invalid options.
        ImportError: the source's library is missing (``pip install gsvloc[fetch]``).

    Convention:
        As the module docstring.
    """
    options = FetchOptions.coerce(options, "fetch_along")
    route = route if isinstance(route, Route) else read_route(route)
    samples = route.samples(options.spacing_m)
    if source is None:
        source = make_source(options.source, jpeg_quality=options.jpeg_quality)
    from gsvloc.store import PanoramaStore

    owned = not isinstance(store, PanoramaStore)
    db = PanoramaStore(store) if owned else store
    try:
        folder_path = Path(os.path.abspath(folder)) if folder is not None else panorama_folder(db.path)
        run = _Run(db, folder_path, source, options, progress)
        return run.execute(samples)
    finally:
        if owned:
            db.close()


class _Run:
    """The state of one fetch: the caller, the manifest, the pending imports and the report rows."""

    def __init__(self, store, folder: Path, source: PanoramaSource, options: FetchOptions, progress: bool) -> None:
        self.store, self.folder, self.source, self.options, self.progress = store, folder, source, options, progress
        self.call = _Caller(options)
        self.manifest_path = folder / MANIFEST_NAME
        self.manifest = _read_manifest(self.manifest_path)
        self.rows: list[FetchRow] = []
        self.pending: list[tuple[str, int | None, str]] = []  # (pano_id, sample, status) to import
        self.depth_kept = 0
        self.no_heading = 0

    def execute(self, samples: np.ndarray) -> FetchReport:
        found: dict[str, tuple[SourcePanorama, int]] = {}
        kept: list[tuple[SourcePanorama, int]] = []
        empty, interrupted = 0, False
        try:
            empty = self._look_up(samples, found)
            kept = self._within_radius(samples, found)
            self.folder.mkdir(parents=True, exist_ok=True)
            with Progress(len(kept), "fetch: panoramas", "pano", enabled=self.progress) as bar:
                for panorama, sample in kept:
                    self._fetch_one(panorama, sample)
                    if len(self.pending) >= self.options.import_every:
                        self._import_pending()
                    bar.update()
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            self._import_pending()
            report = self._report(len(samples), empty, len(found), len(kept), interrupted)
        return report

    # ------------------------------------------------------------------------------ lookups

    def _look_up(self, samples: np.ndarray, found: dict[str, tuple[SourcePanorama, int]]) -> int:
        empty = 0
        with Progress(len(samples), "fetch: lookups", "sample", enabled=self.progress) as bar:
            for i, (lat, lon) in enumerate(samples):
                try:
                    panoramas = self.call(self.source.find, float(lat), float(lon), self.options.radius_m)
                except _Failed as exc:
                    self.rows.append(FetchRow("", i, "lookup", "failed",
                                              f"sample ({lat:.7f}, {lon:.7f}): {exc}"))
                    bar.update()
                    continue
                empty += not panoramas
                for panorama in panoramas:
                    if panorama.pano_id in found:
                        continue
                    found[panorama.pano_id] = (panorama, i)
                    if self.options.history:
                        try:
                            others = self.call(self.source.history, panorama, limited=False)
                        except _Failed as exc:
                            self.rows.append(FetchRow(panorama.pano_id, i, "history", "failed", str(exc)))
                            others = []
                        for other in others:
                            found.setdefault(other.pano_id, (other, i))
                bar.update()
        return empty

    def _within_radius(self, samples: np.ndarray, found: dict) -> list[tuple[SourcePanorama, int]]:
        if not found:
            return []
        from scipy.spatial import cKDTree

        tree = cKDTree(ecef_ground(samples[:, 0], samples[:, 1]))
        panoramas = [p for p, _ in found.values()]
        distance_m, _ = tree.query(ecef_ground([p.lat_deg for p in panoramas], [p.lon_deg for p in panoramas]))
        kept = []
        for (panorama, sample), d in zip(found.values(), np.atleast_1d(distance_m)):
            if d <= self.options.radius_m:
                kept.append((panorama, sample))
            else:
                self.rows.append(FetchRow(panorama.pano_id, sample, "lookup", "out_of_radius",
                                          f"{d:.1f} m from the route (radius_m={self.options.radius_m:g})"))
        return kept

    # ---------------------------------------------------------------------------- one panorama

    def _fetch_one(self, panorama: SourcePanorama, sample: int) -> None:
        pano_id = panorama.pano_id
        if pano_id in self.store:
            self.rows.append(FetchRow(pano_id, sample, "lookup", "in_store"))
            return
        stage = "metadata"
        try:
            if pano_id in self.manifest and _valid_file(self.folder / self.manifest[pano_id]["file"],
                                                        self.options.min_width_px):
                self.pending.append((pano_id, sample, "on_disk"))
                return
            if not pano_id or any(c in pano_id for c in ",\r\n"):
                raise _Failed(f"pano id {pano_id!r} has a comma or newline")
            resolved = self.call(self.source.resolve, panorama, depth=self.options.depth)
            stage = "download"
            data = self.call(self.source.download, resolved, self.options.zoom)
            stage = "validate"
            try:
                validate_image(data, self.options.min_width_px)
            except ValueError as exc:
                raise _Failed(str(exc)) from None
            file = _file_name(pano_id)
            stage = "depth"
            depth = self.call(self.source.depth, resolved, limited=False) if self.options.depth else None
            if depth is not None:
                buffer = io.BytesIO()
                np.savez(buffer, depth_m=np.asarray(depth, np.float32))
                write_bytes_atomic(_depth_path(self.folder / file), buffer.getvalue(), durable=False)
            stage = "download"
            write_bytes_atomic(self.folder / file, data, durable=False)
            self.manifest[pano_id] = _manifest_row(resolved, file)
            self.pending.append((pano_id, sample, "fetched"))
        except _Failed as exc:
            self.rows.append(FetchRow(pano_id, sample, stage, "failed", str(exc)))
        except Exception as exc:  # a failure of this panorama (e.g. a full disk) is a row, not the end
            self.rows.append(FetchRow(pano_id, sample, stage, "failed", f"{type(exc).__name__}: {exc}"))

    def _import_pending(self) -> None:
        if not self.pending:
            return
        batch, self.pending = self.pending, []
        ids = [pano_id for pano_id, _, _ in batch]
        try:
            write_csv_atomic(self.manifest_path, PANORAMA_COLUMNS,
                             ([row[c] for c in PANORAMA_COLUMNS] for row in self.manifest.values()))
            self.store.import_folder(self.manifest_path, pano_ids=ids, missing_heading="estimate")
        except (InputError, OSError) as exc:
            self.rows.extend(FetchRow(pano_id, sample, "import", "failed", str(exc)) for pano_id, sample, _ in batch)
            return
        for pano_id, sample, status in batch:
            message = ""
            if not self.manifest[pano_id]["heading_deg"]:
                self.no_heading += 1
                message = "no heading from the source"
            depth_file = _depth_path(self.folder / self.manifest[pano_id]["file"])
            if self.options.depth and depth_file.is_file():
                try:
                    with np.load(depth_file, allow_pickle=False) as npz:
                        self.store.put_cached(pano_id, DEPTH_KEY, {"depth_m": npz["depth_m"]})
                    self.depth_kept += 1
                except (OSError, ValueError, KeyError) as exc:
                    self.rows.append(FetchRow(pano_id, sample, "depth", "failed",
                                              f"{depth_file}: {type(exc).__name__}: {exc}"))
            self.rows.append(FetchRow(pano_id, sample, "import", status, message))

    # ------------------------------------------------------------------------------ report

    def _report(self, samples: int, empty: int, found: int, kept: int, interrupted: bool) -> FetchReport:
        report_path = self.folder / REPORT_NAME
        counts = Counter(r.status for r in self.rows)
        failures = Counter(r.stage for r in self.rows if r.status == "failed")
        write_csv_atomic(report_path, REPORT_COLUMNS,
                         ([r.pano_id, r.sample, r.stage, r.status, r.message] for r in self.rows))
        return FetchReport(store=str(self.store.path), folder=str(self.folder), report_path=str(report_path),
                           samples=samples, samples_without_panorama=empty, found=found, kept=kept,
                           rows=tuple(self.rows), depth_kept=self.depth_kept, no_heading=self.no_heading,
                           interrupted=interrupted, counts=dict(counts), failures=dict(failures))


# ---------------------------------------------------------------------------------- the folder


def _file_name(pano_id: str) -> str:
    if _SAFE_ID.fullmatch(pano_id):
        return f"{pano_id}.jpg"
    import hashlib

    return f"pano-{hashlib.sha256(pano_id.encode()).hexdigest()[:20]}.jpg"


def _depth_path(image_path: Path) -> Path:
    return image_path.with_name(image_path.stem + _DEPTH_SUFFIX)


def _valid_file(path: Path, min_width_px: int) -> bool:
    try:
        validate_image(path.read_bytes(), min_width_px)
        return True
    except (OSError, ValueError):
        return False


def _number(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else repr(float(value))


def _manifest_row(panorama: SourcePanorama, file: str) -> dict[str, str]:
    return {"pano_id": panorama.pano_id, "file": file, "lat_deg": _number(panorama.lat_deg),
            "lon_deg": _number(panorama.lon_deg), "alt_m": _number(panorama.alt_m),
            "heading_deg": _number(panorama.heading_deg), "pitch_deg": _number(panorama.pitch_deg),
            "roll_deg": _number(panorama.roll_deg), "captured": panorama.captured}


def _read_manifest(path: Path) -> dict[str, dict[str, str]]:
    """The rows of an existing folder's panoramas.csv (read and checked by the store's reader)."""
    if not path.is_file():
        return {}
    from gsvloc.store import read_metadata

    rows = {}
    for r in read_metadata(path, missing_heading="estimate"):
        rows[r.pano_id] = {"pano_id": r.pano_id, "file": os.path.relpath(r.image_path, path.parent),
                           "lat_deg": _number(r.lat_deg), "lon_deg": _number(r.lon_deg), "alt_m": _number(r.alt_m),
                           "heading_deg": _number(r.heading_deg), "pitch_deg": _number(r.pitch_deg),
                           "roll_deg": _number(r.roll_deg), "captured": r.captured}
    return rows

