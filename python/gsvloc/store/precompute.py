"""Precompute a store's views: render, once, the views that :func:`gsvloc.localize_frame` looks up.

``localize_frame`` renders a view per nearby panorama and caches it with its features
in the store under a key of (panorama heading, view heading, window, camera, feature
settings) (:mod:`gsvloc.localize.views`). The view heading is the frame's heading
rounded to ``heading_step_deg``; the window depends on where the frame is relative to
the panorama. Neither is known before a drive, so :func:`precompute` plans, for each
panorama, the views of frames driving along its street both ways:

* the street's direction is the panorama's heading (a Street View panorama's centre
  column faces the capture car's direction of travel), and the frames' headings are
  that direction and its opposite, each spread by ``heading_spread_deg`` and rounded as
  ``localize_frame`` rounds them (``headings="all"``: every ``heading_step_deg``);
* the frames stand every ``along_step_m`` from ``-along_m`` to ``+along_m`` along the
  street from the panorama, at each lateral offset of ``across_m``;
* at each view heading, a window is planned when at least ``min_share`` of those
  positions give it (the most frequent is always planned): the window is computed by
  the function ``localize_frame`` uses (:func:`~gsvloc.localize.views.view_windows`), so
  the planned keys are exactly those a frame at such a position looks up.

The share of all positions and headings whose view is planned is the plan's
``coverage`` (reported); a frame elsewhere (across the street, turning) renders its
view when it needs it, as without a precompute.

A run is resumable: a panorama whose planned keys are all in the cache is skipped
without reading its image; a missing key is rendered; entries of the panorama's views
made with other settings (another camera, other feature or view options, another
panorama heading, an older cache version) are stale and deleted when its new views are
written, in the same transaction, so an interrupted run keeps every panorama it wrote.
Views are rendered in worker processes (``workers``, default the CPUs this process may
use); only the calling process writes to the store.

Convention:
    Headings clockwise from true north, degrees; metres along and to the right of the
    direction of travel; the camera is the phone's (``gsvloc.Camera``, pixels).
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import os
import time
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from gsvloc import _core
from gsvloc._options import Options, check_number, fail
from gsvloc.io import InputError, check_panorama_size, read_image
from gsvloc.localize.options import LocalizeOptions
from gsvloc.localize.views import (_view_key, _view_settings, render_view, view_arrays, view_heading,
                                   view_windows)
from gsvloc.progress import Progress
from gsvloc.store.database import CacheStats, EncodedArrays, PanoramaStore, StoredPanorama, encode_arrays

DEFAULT_CAMERA = _core.Camera.from_fov(60.0, 640, 480)
"""The camera a precompute plans for when given none: the simulator's phone, 640x480 with a 60 deg
horizontal field of view (docs/dataset-format.md's example)."""

_HEADING_SAMPLE_DEG = 0.5  # the spread of frame headings is sampled at this step
_KEEP = "keep"


@dataclass(frozen=True)
class PrecomputeOptions(Options):
    """Which views :func:`precompute` renders per panorama (see :mod:`gsvloc.store.precompute`).

    Convention:
        Metres along and to the right of the direction of travel; degrees.
    """

    headings: str = "street"  # "street": along the panorama's heading both ways; "all": every heading step
    # deg, frame headings within this of the street's direction (each way): a prior's heading error; a street
    # within this of a rounding boundary (heading_step_deg) gets both rounded view headings
    heading_spread_deg: float = 3.0
    along_m: float = 20.0  # m, frames from -along_m to +along_m along the street from the panorama
    along_step_m: float = 1.0  # m, between the frame positions along the street
    # m, lateral offsets of the frames to the right of their direction: lanes, and a prior a few metres off
    across_m: tuple[float, ...] = (-4.0, -2.0, 0.0, 2.0, 4.0)
    min_share: float = 0.1  # a window is planned where at least this share of the positions give it

    def check(self) -> None:
        if self.headings not in ("street", "all"):
            fail(self, "headings", "must be 'street' or 'all'")
        check_number(self, "heading_spread_deg", low=0.0, high=90.0)
        check_number(self, "along_m", low=0.0, high=1000.0)
        check_number(self, "along_step_m", low=0.0, low_open=True)
        if self.along_m / self.along_step_m > 10_000:
            fail(self, "along_step_m", "gives more than 10000 positions along the street")
        across = self.across_m
        if not isinstance(across, (tuple, list)) or not across or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and abs(v) <= 100.0
                for v in across):
            fail(self, "across_m", "must be a non-empty sequence of finite offsets within 100 m")
        check_number(self, "min_share", low=0.0, high=1.0)


@dataclass(frozen=True)
class PlannedView:
    """One view of a panorama's plan: the view heading, its window and its cache key.

    Convention:
        Degrees: the heading clockwise from north, the window (left, right) off the view's axis.
    """

    heading_deg: float
    window_deg: tuple[float, float]
    key: str


@dataclass(frozen=True)
class PanoramaPlan:
    """The views planned for one panorama and the share of the sampled frames whose view they are."""

    pano_id: str
    views: tuple[PlannedView, ...]
    coverage: float


def plan_views(panorama, camera: _core.Camera | None = None, options: LocalizeOptions | Mapping | None = None,
               plan: PrecomputeOptions | Mapping | None = None) -> PanoramaPlan:
    """The views of ``panorama`` that :func:`precompute` renders (see :mod:`gsvloc.store.precompute`).

    Args:
        panorama: anything with ``pano_id`` and ``heading_deg`` (e.g. a :class:`gsvloc.StoredPanorama`);
            one without a heading gets no views (``localize_frame`` passes it over).
        camera: the phone camera; None: :data:`DEFAULT_CAMERA`.
        options: the :class:`gsvloc.LocalizeOptions` the drives are localized with.
        plan: :class:`PrecomputeOptions`.

    Returns:
        The :class:`PanoramaPlan`, views sorted by heading and window.
    """
    camera = _check_camera(camera, "plan_views")
    options = LocalizeOptions.coerce(options, "plan_views")
    plan = PrecomputeOptions.coerce(plan, "plan_views")
    return _plan(panorama, camera, options, plan)


def _plan(panorama, camera: _core.Camera, options: LocalizeOptions, plan: PrecomputeOptions) -> PanoramaPlan:
    if panorama.heading_deg is None:
        return PanoramaPlan(panorama.pano_id, (), 0.0)
    pano_heading = float(panorama.heading_deg)
    along = np.arange(-plan.along_m, plan.along_m + 1e-9, plan.along_step_m)
    across = np.asarray(plan.across_m, np.float64)
    t, lateral = (a.reshape(-1) for a in np.meshgrid(along, across, indexing="ij"))
    num_spread = int(math.ceil(2.0 * plan.heading_spread_deg / _HEADING_SAMPLE_DEG)) + 1
    spread = np.linspace(-plan.heading_spread_deg, plan.heading_spread_deg, num_spread)
    # Per direction of travel: the panorama's centre in the ENU frame about each frame, and the view headings.
    cases: dict[float, list[np.ndarray]] = {}
    for direction in (pano_heading, pano_heading + 180.0):
        a = math.radians(direction)
        forward, right = np.array([math.sin(a), math.cos(a)]), np.array([math.cos(a), -math.sin(a)])
        centers = -(t[:, None] * forward + lateral[:, None] * right)
        if plan.headings == "street":
            headings = {view_heading(direction + d, options) for d in spread}
        else:
            step = options.heading_step_deg
            headings = {view_heading(k * step, options) for k in range(int(math.ceil(360.0 / step)))}
        for h in headings:
            cases.setdefault(h, []).append(centers)
    views, covered, total = [], 0, 0
    for heading in sorted(cases):
        windows = view_windows(camera, np.concatenate(cases[heading]), heading, options)
        found, counts = np.unique(windows, axis=0, return_counts=True)
        keep = (counts >= plan.min_share * len(windows)) | (counts == counts.max())
        covered += int(counts[keep].sum())
        total += len(windows)
        for (left, right), kept in zip(found.tolist(), keep):
            if kept:
                window = (float(left), float(right))
                views.append(PlannedView(heading, window, _view_key(camera, heading, window, pano_heading, options)))
    return PanoramaPlan(panorama.pano_id, tuple(views), covered / total if total else 0.0)


@dataclass(frozen=True)
class PrecomputeReport:
    """What one :func:`precompute` did.

    ``panoramas`` counts those considered; of them ``computed`` had views rendered now
    (``views`` in all), ``already_done`` had every planned view in the cache, ``no_heading``
    have no heading (no views: ``localize_frame`` passes them over), and ``failed`` maps a
    pano id to why its image could not be used. ``stale_dropped`` counts the cache entries
    of other settings deleted, ``evicted`` those evicted during the run to keep the cache
    under its limit (views this run wrote among them when the limit is too small for the
    plan). ``planned_views`` and ``coverage`` are per panorama with a heading, means.

    Convention:
        Seconds; panoramas per second over the whole run (skips included).
    """

    store: str
    panoramas: int = 0
    computed: int = 0
    views: int = 0
    already_done: int = 0
    no_heading: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    stale_dropped: int = 0
    evicted: int = 0
    planned_views: float = 0.0
    coverage: float = 0.0
    workers: int = 1
    elapsed_s: float = 0.0
    cache: CacheStats | None = None

    @property
    def panoramas_per_s(self) -> float:
        """Panoramas whose views were rendered, per second of the run."""
        return self.computed / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def __str__(self) -> str:
        lines = [f"{self.store}: {self.panoramas} panoramas: {self.computed} computed ({self.views} views), "
                 f"{self.already_done} already done, {self.no_heading} without heading, {len(self.failed)} failed; "
                 f"{self.stale_dropped} stale entries dropped, {self.evicted} evicted",
                 f"plan: {self.planned_views:.1f} views per panorama, covering {100 * self.coverage:.0f} % of the "
                 f"frames sampled along the streets",
                 f"{self.elapsed_s:.1f} s with {self.workers} worker(s): {self.panoramas_per_s:.2f} panoramas/s, "
                 f"{self.views / self.elapsed_s if self.elapsed_s > 0 else 0.0:.2f} views/s"]
        if self.cache is not None:
            lines.append(str(self.cache))
            if self.evicted and self.cache.limit_bytes is not None:
                lines.append(f"the cache's limit ({self.cache.limit_bytes / 1e6:,.0f} MB) evicted {self.evicted} "
                             f"entries during the run: raise it (--cache-limit-mb) to keep every view")
        lines += [f"  failed {pano_id}: {why}" for pano_id, why in sorted(self.failed.items())[:10]]
        if len(self.failed) > 10:
            lines.append(f"  ... and {len(self.failed) - 10} more")
        return "\n".join(lines)


def precompute(store_path: str | os.PathLike, camera: _core.Camera | None = None,
               options: LocalizeOptions | Mapping | None = None, plan: PrecomputeOptions | Mapping | None = None, *,
               workers: int | None = None, progress: bool = True, pano_ids: Sequence[str] | None = None,
               cache_limit_bytes: int | None | str = _KEEP, busy_timeout_s: float | None = None) -> PrecomputeReport:
    """Render the planned views of every panorama of a store into its cache (``gsvloc precompute``).

    See :mod:`gsvloc.store.precompute` for the plan, the resumption and the stale entries.

    Args:
        store_path: an existing store.
        camera: the phone camera the drives are recorded with; None: :data:`DEFAULT_CAMERA`.
        options: the :class:`gsvloc.LocalizeOptions` they are localized with (the view and
            feature settings are in the keys).
        plan: :class:`PrecomputeOptions`, a dict of its fields or None.
        workers: processes rendering views, >= 1; None: the CPUs this process may use. With
            1 the views are rendered in this process.
        progress: a progress bar (tqdm on a terminal, lines elsewhere).
        pano_ids: only these panoramas; None: all.
        cache_limit_bytes: first record this cache limit in the store
            (:meth:`PanoramaStore.set_cache_limit`; None: no limit); "keep" leaves it.
        busy_timeout_s: as :class:`PanoramaStore`.

    Returns:
        The :class:`PrecomputeReport`.

    Raises:
        InputError: no store at ``store_path``, or an unknown pano id.
        ValueError, TypeError: bad options, camera or workers.
        StoreLockedError: another connection kept the store locked beyond the busy timeout.
    """
    camera = _check_camera(camera, "precompute")
    options = LocalizeOptions.coerce(options, "precompute")
    plan = PrecomputeOptions.coerce(plan, "precompute")
    if workers is None:
        workers = _available_cpus()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"precompute: workers must be a positive integer or None (got {workers!r})")
    if not Path(store_path).is_file():
        raise InputError(f"precompute: no such panorama store: {store_path}")
    t0 = time.perf_counter()
    counts: Counter[str] = Counter()
    failed: dict[str, str] = {}
    sums = {"views": 0.0, "coverage": 0.0}
    with PanoramaStore(store_path, busy_timeout_s=busy_timeout_s) as store:
        if cache_limit_bytes != _KEEP:
            store.set_cache_limit(None if cache_limit_bytes is None else int(cache_limit_bytes))
        evictions_before = store.cache_evictions
        if pano_ids is not None:
            wanted = sorted(set(pano_ids))
            absent = [p for p in wanted if p not in store]
            if absent:
                raise InputError(f"precompute: {store.path} has no panorama {', '.join(map(repr, absent[:5]))}"
                                 f"{' ...' if len(absent) > 5 else ''}")
            panoramas: Iterator[StoredPanorama] = (store.get(p) for p in wanted)
            total = len(wanted)
        else:
            panoramas, total = store.iter_panoramas(), len(store)
        worker_options = dataclasses.replace(options, num_threads=1) if workers > 1 else options

        def tasks() -> Iterator[tuple[tuple, list[str]]]:
            """(render task, stale keys) of each panorama with views to render; the others are settled here."""
            for pano in panoramas:
                counts["panoramas"] += 1
                if pano.heading_deg is None:
                    counts["no_heading"] += 1
                    bar.update()
                    continue
                planned = _plan(pano, camera, options, plan)
                sums["views"] += len(planned.views)
                sums["coverage"] += planned.coverage
                existing = store.cached_keys(pano.pano_id)
                settings = _view_settings(planned.views[0].key) if planned.views else None
                stale = [k for k in existing if _view_settings(k) not in (None, settings)]
                have = set(existing)
                missing = [(v.heading_deg, v.window_deg, v.key) for v in planned.views if v.key not in have]
                if not missing:
                    if stale:
                        counts["stale_dropped"] += store.replace_cached(pano.pano_id, {}, stale)
                    counts["already_done"] += 1
                    bar.update()
                    continue
                yield (pano.pano_id, str(pano.image_path), float(pano.heading_deg), camera, worker_options,
                       missing), stale

        def store_result(result: tuple[str, list[tuple[str, bytes]], str | None], stale: list[str]) -> None:
            pano_id, views, error = result
            if error is not None:
                failed[pano_id] = error
            else:
                counts["stale_dropped"] += store.replace_cached(
                    pano_id, {key: EncodedArrays(blob) for key, blob in views}, stale)
                counts["computed"] += 1
                counts["views"] += len(views)
            bar.update()

        with Progress(total, "precompute", "pano", enabled=progress) as bar:
            if workers == 1:
                for task, stale in tasks():
                    store_result(_render_panorama(task), stale)
            else:
                _run_pool(tasks(), store_result, workers)
        with_heading = counts["panoramas"] - counts["no_heading"]
        return PrecomputeReport(
            store=str(store.path), panoramas=counts["panoramas"], computed=counts["computed"], views=counts["views"],
            already_done=counts["already_done"], no_heading=counts["no_heading"], failed=failed,
            stale_dropped=counts["stale_dropped"], evicted=store.cache_evictions - evictions_before,
            planned_views=sums["views"] / with_heading if with_heading else 0.0,
            coverage=sums["coverage"] / with_heading if with_heading else 0.0, workers=workers,
            elapsed_s=time.perf_counter() - t0, cache=store.cache_stats())


def _run_pool(tasks: Iterator[tuple[tuple, list[str]]], store_result, workers: int) -> None:
    """Render ``tasks`` in ``workers`` processes, at most two per worker in flight, storing each result here."""
    pending: dict[Future, list[str]] = {}
    with _single_threaded_children():
        executor = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        for task, stale in tasks:
            with _single_threaded_children():  # the first submission starts the workers
                pending[executor.submit(_render_panorama, task)] = stale
            while len(pending) >= 2 * workers:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    store_result(future.result(), pending.pop(future))
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                store_result(future.result(), pending.pop(future))
    except BaseException:
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    executor.shutdown(wait=True)


@contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Worker processes started in the block run OpenMP and OpenCV on one thread each (one worker per CPU)."""
    names = ("OMP_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")
    saved = {name: os.environ.get(name) for name in names}
    os.environ.update({name: "1" for name in names})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _render_panorama(task: tuple) -> tuple[str, list[tuple[str, bytes]], str | None]:
    """In a worker: render a panorama's missing views. Returns (pano_id, [(key, encoded view)], error or None)."""
    pano_id, image_path, pano_heading_deg, camera, options, views = task
    try:
        image = read_image(image_path)
        check_panorama_size("precompute", f"the image of panorama {pano_id}", image)
    except InputError as exc:
        return pano_id, [], str(exc)
    out = []
    for heading_deg, window_deg, key in views:
        view = render_view(image, camera, heading_deg, window_deg, pano_heading_deg, options)
        out.append((key, bytes(encode_arrays(view_arrays(view)))))
    return pano_id, out, None




def _available_cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _check_camera(camera, owner: str) -> _core.Camera:
    if camera is None:
        return DEFAULT_CAMERA
    if not isinstance(camera, _core.Camera):
        raise TypeError(f"{owner}: camera must be a gsvloc.Camera or None (got {type(camera).__name__})")
    return camera


def read_camera(path: str | os.PathLike) -> _core.Camera:
    """The phone camera of a dataset folder (its dataset.json), or of a JSON file holding either a
    ``camera`` object or the fields themselves: ``fx``, ``fy``, ``cx``, ``cy``, ``width``, ``height``.

    Raises:
        InputError: a missing or malformed file, naming it and the key.

    Convention:
        OpenCV pinhole intrinsics in pixels, as docs/dataset-format.md's ``camera``.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "dataset.json"
    try:
        values = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"no such file: {path}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path} line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    if isinstance(values, dict) and isinstance(values.get("camera"), dict):
        values, where = values["camera"], "camera."
    else:
        where = ""
    if not isinstance(values, dict):
        raise InputError(f"{path}: expected a JSON object with the camera's fx, fy, cx, cy, width and height")
    numbers = []
    for name in ("fx", "fy", "cx", "cy", "width", "height"):
        value = values.get(name)
        integer = name in ("width", "height")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
            raise InputError(f"{path}, key {where}{name}: expected {'an integer' if integer else 'a number'} "
                             f"(got {value!r})")
        numbers.append(value)
    try:
        return _core.Camera(*numbers)
    except ValueError as exc:
        raise InputError(f"{path}, key {where.rstrip('.') or 'camera'}: {exc}") from None


def localize_options_from(values: Mapping[str, Any]) -> LocalizeOptions:
    """LocalizeOptions from a dict of its fields, or from SequenceOptions fields (as ``gsvloc run --options``
    takes them) through their ``localize`` group; an unknown field is the user's error (InputError)."""
    try:
        if isinstance(values.get("localize"), Mapping):
            from gsvloc.sequence import SequenceOptions

            return SequenceOptions.from_dict(values).localize
        return LocalizeOptions.from_dict(values)
    except TypeError as exc:
        raise InputError(str(exc)) from None


__all__ = ["DEFAULT_CAMERA", "PanoramaPlan", "PlannedView", "PrecomputeOptions", "PrecomputeReport",
           "localize_options_from", "plan_views", "precompute", "read_camera"]
