"""The panoramas near a frame and their virtual views: windows, intrinsics, rendering and the view cache."""

from __future__ import annotations

import hashlib
import math
import os
import re
import threading
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from gsvloc import _core
from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.io import InputError, check_panorama_size, grey_image, read_image
from gsvloc.localize.options import LocalizeOptions, PanoramaLike, Prior, check_real

if TYPE_CHECKING:
    from gsvloc.store import PanoramaStore, StoredPanorama

# Version of the cached view and feature layout; bump to invalidate old caches.
_VIEW_CACHE_VERSION = 2


@dataclass
class View:
    """A panorama's virtual view: grey image, its K-VLD pyramid and features."""

    heading_deg: float
    camera: _core.Camera  # the view's own pinhole intrinsics
    image: np.ndarray
    features: _core.Features
    pyramid: _core.KvldPyramid | None = None
    # The features with the FLANN forests matching builds in them, kept while the view is cached.
    index: _core.MatchIndex = field(init=False, repr=False)
    xy: np.ndarray = field(init=False, repr=False)  # (N, 2) float64 keypoint pixels
    first_of_location: np.ndarray = field(init=False, repr=False)  # see first_of_each_location
    # K-VLD matches with other views, by id(other view): (other view, (K, 2) int64 matches)
    pair_matches: dict[int, tuple[Any, np.ndarray]] = field(init=False, repr=False, default_factory=dict)
    # Cached views are shared by the threads of a process: the pyramid is built once.
    _pyramid_lock: threading.Lock = field(init=False, repr=False, compare=False, default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.index = _core.MatchIndex(self.features)
        self.features = self.index.features  # one copy of the features: the index's
        self.xy = self.features.xy.astype(np.float64)
        self.first_of_location = first_of_each_location(self.xy)

    def kvld_pyramid(self, num_threads: int) -> _core.KvldPyramid:
        with self._pyramid_lock:
            if self.pyramid is None:
                self.pyramid = _core.KvldPyramid(self.image, num_threads=num_threads)
            return self.pyramid


class ViewCache:
    """A bounded in-memory LRU of panorama views, shared by the frames of a process."""

    def __init__(self, max_entries: int = 256) -> None:
        self.max_entries = max_entries
        self._entries: OrderedDict[tuple, View] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple) -> View | None:
        with self._lock:
            view = self._entries.get(key)
            if view is not None:
                self._entries.move_to_end(key)
            return view

    def put(self, key: tuple, view: View) -> None:
        with self._lock:
            self._entries[key] = view
            self._entries.move_to_end(key)
            while len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()


VIEWS = ViewCache()

# Where this process's views came from: "memory" (the LRU above), "store" (a store's cache) or "rendered".
# Views are rendered in several threads at once (LocalizeOptions.panorama_workers): count under the lock.
VIEW_COUNTS: Counter[str] = Counter()
_VIEW_COUNTS_LOCK = threading.Lock()


def _count_view(origin: str) -> None:
    with _VIEW_COUNTS_LOCK:
        VIEW_COUNTS[origin] += 1


def clear_view_cache() -> None:
    """Forget the views kept in memory (the store's feature cache is left as it is)."""
    VIEWS.clear()


def view_counts() -> dict[str, int]:
    """How many views this process took from memory, from a store's cache and rendered (with their
    features extracted), since it started: ``{"memory": m, "store": s, "rendered": r}``."""
    with _VIEW_COUNTS_LOCK:
        return {name: VIEW_COUNTS[name] for name in ("memory", "store", "rendered")}


def _view_key(camera: _core.Camera, heading_deg: float, window_deg: tuple[float, float], pano_heading_deg: float,
              options: LocalizeOptions) -> str:
    """The cache key of a view: it depends on the panorama's heading metadata as well as on the view."""
    sift = options.sift
    return (f"view-v{_VIEW_CACHE_VERSION}/sift{sift.max_features}{'r' if sift.root_sift else ''}"
            f"o{sift.num_octave_layers}c{sift.contrast_threshold:g}e{sift.edge_threshold:g}s{sift.sigma:g}/"
            f"h{heading_deg:.3f}/ph{pano_heading_deg:.6f}/"
            f"w{window_deg[0]:g},{window_deg[1]:g}/m{options.view_margin_deg:g}/s{options.view_focal_scale:g}/"
            f"max{options.max_view_width_px}/{camera.width}x{camera.height}/f{camera.fx:.4f},{camera.fy:.4f}/"
            f"c{camera.cx:.4f},{camera.cy:.4f}")


# The parts of a view key that vary with the frame (its heading and window); the rest names the settings.
_PER_FRAME_PART = re.compile(r"^[hw]-?[0-9]")


def _view_settings(key: str) -> str | None:
    """The settings a view's key names (version, features, margins, camera, panorama heading): the key
    without its heading and window; None for a key that is not a view's."""
    if not key.startswith("view-v"):
        return None
    return "/".join(part for part in key.split("/") if not _PER_FRAME_PART.match(part))


def view_heading(heading_deg: float, options: LocalizeOptions) -> float:
    """The heading a frame's views are rendered at: its heading rounded to ``heading_step_deg``, in [0, 360)."""
    return (round(float(heading_deg) / options.heading_step_deg) * options.heading_step_deg) % 360.0


def view_window(camera: _core.Camera, pano_center_enu: np.ndarray | None, heading_deg: float,
                options: LocalizeOptions) -> tuple[float, float]:
    """The horizontal window of a panorama's view, in degrees off the view's axis (left, right).

    A view keeps the frame's orientation (its axis at the frame's heading), so that a
    facade facing the frame appears in it as in the frame, shifted and scaled but not
    foreshortened. Its window spans the directions in which the panorama sees what
    the frame sees: the frame's field of view at infinity, and the points
    ``view_near_m`` in front of the prior along the frame's edge and centre rays,
    widened by ``view_margin_deg`` and rounded out to ``heading_step_deg`` (so that
    views are reused). Without a panorama centre (None) the window is the frame's
    field of view widened to ``view_hfov_deg``.

    Convention:
        ``pano_center_enu`` in the local ENU frame whose origin is the prior; degrees,
        positive to the right of the axis, each within +-``max_view_off_axis_deg``.
    """
    if pano_center_enu is None or options.view_near_m <= 0:
        half = 0.5 * camera.hfov_deg
        angles = [-half, half, -0.5 * options.view_hfov_deg, 0.5 * options.view_hfov_deg]
        step, limit = options.heading_step_deg, options.max_view_off_axis_deg
        left = max(math.floor((min(angles) - options.view_margin_deg) / step) * step, -limit)
        right = min(math.ceil((max(angles) + options.view_margin_deg) / step) * step, limit)
        return float(left), float(right)
    left, right = view_windows(camera, np.asarray(pano_center_enu, np.float64).reshape(1, -1), heading_deg,
                               options)[0]
    return float(left), float(right)


def view_windows(camera: _core.Camera, pano_centers_enu: np.ndarray, heading_deg: float,
                 options: LocalizeOptions) -> np.ndarray:
    """:func:`view_window` of many panorama centres at once (what it computes for each, with a centre).

    Args:
        pano_centers_enu: (N, 2) or (N, 3) panorama centres in the ENU frame about the prior, metres.

    Returns:
        (N, 2) float64 windows (left, right), degrees off the view's axis.
    """
    centers = np.asarray(pano_centers_enu, np.float64)
    half = 0.5 * camera.hfov_deg
    angles = [np.full(len(centers), -half), np.full(len(centers), half)]
    if options.view_near_m > 0:
        for off in (-half, 0.0, half):
            a = math.radians(heading_deg + off)
            d = options.view_near_m * np.array([math.sin(a), math.cos(a)]) - centers[:, :2]
            angles.append(wrap_deg(np.degrees(np.arctan2(d[:, 0], d[:, 1])) - heading_deg))
    else:
        angles += [np.full(len(centers), -0.5 * options.view_hfov_deg),
                   np.full(len(centers), 0.5 * options.view_hfov_deg)]
    stacked = np.stack(angles, axis=1)
    step, limit = options.heading_step_deg, options.max_view_off_axis_deg
    left = np.maximum(np.floor((stacked.min(axis=1) - options.view_margin_deg) / step) * step, -limit)
    right = np.minimum(np.ceil((stacked.max(axis=1) + options.view_margin_deg) / step) * step, limit)
    return np.column_stack((left, right)).astype(np.float64)


def view_camera(camera: _core.Camera, window_deg: tuple[float, float], options: LocalizeOptions) -> _core.Camera:
    """The pinhole intrinsics of a panorama's view over ``window_deg`` (see :func:`view_window`).

    The focal length is the phone's times ``view_focal_scale``, so that a facade facing
    the frame has the same scale in the view as in the frame (a real 2048-wide
    panorama is then upsampled about 2x, which still matched better than views at
    the panorama's own resolution); it is lowered where the window would be wider
    than ``max_view_width_px``. The principal point is shifted so that the image spans
    the window; the vertical field of view is the phone's plus ``view_margin_deg``.

    Convention:
        Pixels; square pixels; the principal point need not lie inside the image.
    """
    t_left, t_right = (math.tan(math.radians(a)) for a in window_deg)
    f = min(options.view_focal_scale * camera.fx, options.max_view_width_px / (t_right - t_left))
    vfov = min(camera.vfov_deg + options.view_margin_deg, 150.0)
    width = max(16, int(math.ceil(f * (t_right - t_left))))
    height = max(16, int(round(2.0 * f * math.tan(math.radians(vfov) / 2.0))))
    return _core.Camera(f, f, -f * t_left, 0.5 * (height - 1), width, height)


class PanoramaSource:
    """Uniform access to the panoramas of a store or of a list."""

    def __init__(self, panoramas: PanoramaStore | Sequence[PanoramaLike]) -> None:
        from gsvloc.store import PanoramaStore  # the store module imports this package's users

        self.store: PanoramaStore | None = panoramas if isinstance(panoramas, PanoramaStore) else None
        self.tag: tuple[str, ...]
        if isinstance(panoramas, PanoramaStore):
            self.tag = ("store", str(panoramas.path))
        else:
            if isinstance(panoramas, (str, bytes, Path)) or not isinstance(panoramas, Sequence):
                raise TypeError("localize_frame: panoramas must be a PanoramaStore or a sequence of panoramas "
                                f"(got {type(panoramas).__name__})")
            for i, p in enumerate(panoramas):
                for name in ("pano_id", "lat_deg", "lon_deg", "heading_deg"):
                    if not hasattr(p, name):
                        raise TypeError(f"localize_frame: panoramas[{i}] has no {name} (got {type(p).__name__})")
                image = getattr(p, "image", None)
                if image is None and getattr(p, "image_path", None) is None:
                    raise ValueError(f"localize_frame: panoramas[{i}] ({p.pano_id}) has neither image nor image_path")
                if image is not None:
                    check_panorama_size("localize_frame", f"panoramas[{i}].image ({p.pano_id})", np.asarray(image))
                for name in ("lat_deg", "lon_deg") + (("heading_deg",) if p.heading_deg is not None else ()):
                    check_real("localize_frame", f"panoramas[{i}].{name}", getattr(p, name), -1e6, 1e6)
            self.items: list[PanoramaLike] = list(panoramas)
            self.tag = ("list",)

    def near(self, lat_deg: float, lon_deg: float, radius_m: float, k: int
             ) -> tuple[list[tuple[PanoramaLike, float]], int]:
        """The k nearest panoramas with a heading within radius_m, and how many without one were passed over."""
        found: list[tuple[PanoramaLike, float]]
        if self.store is not None:
            found = [(p, _distance_m(p)) for p in self.store.near(lat_deg, lon_deg, radius_m=radius_m)]
        elif not self.items:
            found = []
        else:
            frame = LocalFrame(lat_deg, lon_deg)
            enu = frame.to_enu([p.lat_deg for p in self.items], [p.lon_deg for p in self.items])
            d = np.hypot(enu[:, 0], enu[:, 1])
            order = np.argsort(d, kind="stable")
            found = [(self.items[i], float(d[i])) for i in order if d[i] <= radius_m]
        usable = [(p, d) for p, d in found if p.heading_deg is not None]
        return usable[:k], len(found) - len(usable)

    def image(self, pano: PanoramaLike) -> np.ndarray:
        """The panorama's pixels; InputError where they cannot be read or are too small to use.

        A store's panorama is read from the ``image_path`` its query returned, so that
        this touches no SQLite connection and may run in any thread.
        """
        if self.store is not None:
            try:
                image = read_image(getattr(pano, "image_path"))
            except InputError as exc:  # as PanoramaStore.image says it
                raise InputError(f"PanoramaStore.image: panorama {pano.pano_id!r}: {exc}") from None
        elif getattr(pano, "image", None) is not None:
            return np.asarray(getattr(pano, "image"))  # checked by __init__
        else:
            image = read_image(getattr(pano, "image_path"))  # __init__ checked that it has one of the two
        check_panorama_size("localize_frame", f"the image of panorama {pano.pano_id}", image)
        return image

    def view(self, pano: PanoramaLike, camera: _core.Camera, heading_deg: float, window_deg: tuple[float, float],
             options: LocalizeOptions) -> View:
        """The panorama's view: :meth:`lookup`, then :meth:`render` and :meth:`keep` where no cache held it."""
        found = self.lookup(pano, camera, heading_deg, window_deg, options)
        if found.view is not None:
            return found.view
        view = self.render(pano, camera, heading_deg, window_deg, options)
        self.keep(pano, found, view)
        return view

    def lookup(self, pano: PanoramaLike, camera: _core.Camera, heading_deg: float, window_deg: tuple[float, float],
               options: LocalizeOptions) -> ViewLookup:
        """The view from the memory cache, or else from the store's cache (counted in :func:`view_counts`).

        Reads the store: call it from the thread that opened the store (a
        :class:`~gsvloc.PanoramaStore` is one SQLite connection, for that thread).
        """
        key = _view_key(camera, heading_deg, window_deg, heading_of(pano), options)
        # The pixels' digest is only worth its cost when the view may be cached.
        memory_key = (*self.tag, pano.pano_id, image_identity(pano), key) if options.cache_views else None
        if memory_key is not None:
            view = VIEWS.get(memory_key)
            if view is not None:
                _count_view("memory")
                return ViewLookup(key, memory_key, view)
            if self.store is not None:
                view = view_from_arrays(self.store.get_cached(pano.pano_id, key), heading_deg)
                if view is not None:
                    _count_view("store")
                    VIEWS.put(memory_key, view)
                    return ViewLookup(key, memory_key, view)
        return ViewLookup(key, memory_key, None)

    def render(self, pano: PanoramaLike, camera: _core.Camera, heading_deg: float, window_deg: tuple[float, float],
               options: LocalizeOptions) -> View:
        """The view rendered from the panorama's image (see :func:`render_view`); touches no store, so any
        thread may call it. InputError/ValueError where the image cannot be used."""
        return render_view(self.image(pano), camera, heading_deg, window_deg, heading_of(pano), options)

    def keep(self, pano: PanoramaLike, found: ViewLookup, view: View) -> None:
        """Cache a view that :meth:`render` made for ``found``, in memory and in the store (from the store's
        thread, as :meth:`lookup`)."""
        if found.memory_key is None:
            return
        VIEWS.put(found.memory_key, view)
        if self.store is not None:  # skipped (and counted) while another connection keeps it locked
            self.store.try_put_cached(pano.pano_id, found.key, view_arrays(view))


@dataclass(frozen=True, eq=False)
class ViewLookup:
    """What :meth:`PanoramaSource.lookup` found of a view: its cache keys, and the view where a cache held it."""

    key: str  # the store's key (see _view_key)
    memory_key: tuple | None  # the memory cache's key; None when views are not cached
    view: View | None  # None: to be rendered


def render_view(pano_image: np.ndarray, camera: _core.Camera, heading_deg: float, window_deg: tuple[float, float],
                pano_heading_deg: float, options: LocalizeOptions) -> View:
    """A panorama's view (see :func:`view_window` and :func:`view_camera`) rendered grey, with its features.

    Counted as "rendered" in :func:`view_counts`.

    Convention:
        ``pano_image`` as :func:`gsvloc.backproject` takes it; headings clockwise from north, degrees.
    """
    cam = view_camera(camera, window_deg, options)
    rendered = _core.backproject(pano_image, cam, heading_deg, 0.0, 0.0, pano_heading_deg,
                                 num_threads=options.num_threads)
    grey = grey_image(rendered)
    features = _core.extract_features(grey, options.sift)
    _count_view("rendered")
    return View(heading_deg, cam, grey, features)


_VIEW_ARRAYS = frozenset({"image", "xy", "scale", "orientation_rad", "response", "descriptors", "intrinsics"})


def view_arrays(view: View) -> dict[str, np.ndarray]:
    """What the store caches of a view (the arrays :func:`view_from_arrays` reads back)."""
    cam, features = view.camera, view.features
    return {"intrinsics": np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height]),
            "image": view.image, "xy": features.xy, "scale": features.scale,
            "orientation_rad": features.orientation_rad, "response": features.response,
            "descriptors": features.descriptors}


def view_from_arrays(cached: Any, heading_deg: float) -> View | None:
    """The view a store's cache entry (see :func:`view_arrays`) holds, or None where it holds none."""
    if not isinstance(cached, dict) or not _VIEW_ARRAYS <= cached.keys():
        return None
    fx, fy, cx, cy, w, h = cached["intrinsics"].tolist()
    return View(heading_deg, _core.Camera(fx, fy, cx, cy, int(w), int(h)), cached["image"],
                _core.Features(cached["xy"], cached["scale"], cached["orientation_rad"], cached["response"],
                               cached["descriptors"]))


def frame_view_keys(panoramas: PanoramaStore | Sequence[PanoramaLike], camera: _core.Camera, prior: Prior,
                    options: LocalizeOptions | None = None) -> list[tuple[str, str]]:
    """The (pano_id, cache key) of each view that :func:`gsvloc.localize_frame` looks up for a frame
    with ``prior`` (whose heading is known and certain enough not to be searched), nearest panorama first.

    Nothing is rendered or read: this is how a precomputed cache is checked against drives.
    """
    options = LocalizeOptions.coerce(options, "frame_view_keys")
    if prior.heading_deg is None or prior.heading_sigma_deg > options.max_heading_sigma_deg:
        raise ValueError("frame_view_keys: the prior's heading must be known and within max_heading_sigma_deg "
                         "(a searched heading's views are not known in advance)")
    nearby = find_panoramas(PanoramaSource(panoramas), prior, options)
    heading = view_heading(prior.heading_deg, options)
    windows = view_windows(camera, nearby.centers_enu, heading, options)
    return [(pano.pano_id, _view_key(camera, heading, (float(w[0]), float(w[1])), heading_of(pano), options))
            for (pano, _), w in zip(nearby.panoramas, windows)]


def _distance_m(pano: StoredPanorama) -> float:
    """The distance that PanoramaStore.near set on one of its results."""
    if pano.distance_m is None:  # pragma: no cover - near() sets it on every result
        raise RuntimeError(f"PanoramaStore.near returned {pano.pano_id} without its distance")
    return float(pano.distance_m)


def heading_of(pano: PanoramaLike) -> float:
    """The heading of a panorama that :meth:`PanoramaSource.near` returned (it passes over those without one)."""
    if pano.heading_deg is None:
        raise TypeError(f"localize_frame: panorama {pano.pano_id} has no heading_deg")
    return float(pano.heading_deg)


def image_identity(pano: PanoramaLike) -> tuple[Any, ...]:
    """What a panorama's views depend on besides its metadata: its pixels.

    An image in memory is known by a SHA-1 of its bytes (with its shape and dtype),
    so that an array changed in place or a new array at a recycled address never
    finds the views of another image; a file by its path, size and modification
    time. (About 4 ms for a 2048x1024 colour image.)
    """
    image = getattr(pano, "image", None)
    if image is not None:
        image = np.ascontiguousarray(image)
        return ("array", image.shape, image.dtype.str, hashlib.sha1(image.data).hexdigest())
    path = getattr(pano, "image_path", None)
    if path is not None:
        try:
            stat = os.stat(path)
            return ("file", str(path), stat.st_size, stat.st_mtime_ns)
        except (OSError, TypeError):
            pass
    return ("file", str(path))


def pano_rotation(pano: PanoramaLike) -> np.ndarray:
    return _core.enu_from_pano(heading_of(pano), float(getattr(pano, "pitch_deg", 0.0) or 0.0),
                               float(getattr(pano, "roll_deg", 0.0) or 0.0))



def first_of_each_location(xy: np.ndarray) -> np.ndarray:
    """For each feature, the index of the first feature at the same pixel location (to 1/100 px)."""
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    _, first, inverse = np.unique(np.round(np.asarray(xy, np.float64) * 100.0), axis=0, return_index=True,
                                  return_inverse=True)
    return first[inverse.reshape(-1)]



@dataclass(frozen=True, eq=False)
class Nearby:
    """The panoramas a frame is localized against, in the local frame about its prior."""

    prior: Prior  # the caller's, or one spanning the panoramas given when there was none
    radius_m: float  # the search radius (inf without a prior)
    panoramas: list[tuple[PanoramaLike, float]]  # (panorama, distance from the prior in m), nearest first
    num_headingless: int  # panoramas in range passed over for want of a heading
    origin: LocalFrame  # ENU origin: the prior's position, at the panoramas' mean altitude (0 if none has one)
    known_alt: bool  # some panorama has an altitude
    centers_enu: np.ndarray  # (P, 3) m
    rotations: np.ndarray  # (P, 3, 3) enu_from_pano from the metadata, tilt included


def find_panoramas(source: PanoramaSource, prior: Prior | None, options: LocalizeOptions) -> Nearby:
    """The ``num_panoramas`` panoramas with a heading nearest the prior, within ``search_radius_m``.

    Without a prior (lists only) every panorama given is in range, and the prior is
    their mean position with a sigma that spans them and the heading unknown.
    """
    if prior is None:
        lat = float(np.mean([p.lat_deg for p in source.items])) if source.items else 0.0
        lon = float(np.mean([p.lon_deg for p in source.items])) if source.items else 0.0
        spread = LocalFrame(lat, lon).to_enu([p.lat_deg for p in source.items], [p.lon_deg for p in source.items])
        sigma = max(float(np.max(np.hypot(spread[:, 0], spread[:, 1]))), 1.0) if source.items else 1.0
        prior = Prior(lat, lon, None, sigma, 180.0)
        radius = math.inf
    else:
        radius = options.search_radius_m
    found, headingless = source.near(prior.lat_deg, prior.lon_deg, radius, options.num_panoramas)
    alts = [getattr(p, "alt_m", None) for p, _ in found]
    known_alt = [a for a in alts if a is not None and math.isfinite(a)]
    origin_alt = float(np.mean(known_alt)) if known_alt else 0.0
    origin = LocalFrame(prior.lat_deg, prior.lon_deg, origin_alt)
    centers = np.array([origin.to_enu(p.lat_deg, p.lon_deg, a if a is not None else origin_alt)
                        for (p, _), a in zip(found, alts)]).reshape(-1, 3)
    rotations = np.stack([pano_rotation(p) for p, _ in found]) if found else np.zeros((0, 3, 3))
    return Nearby(prior, radius, found, headingless, origin, bool(known_alt), centers, rotations)
