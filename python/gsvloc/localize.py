"""Localize one phone frame against nearby Street View panoramas.

:func:`localize_frame` chains the stages of the pipeline:

1. panoramas near the prior (a :class:`~gsvloc.PanoramaStore` query, or the
   nearest of a list);
2. a virtual view of each panorama (``gsvloc.backproject``) with the frame's
   orientation (the prior heading, rounded) and focal length, over a window
   shifted to where that panorama sees what the frame sees (:func:`view_window`),
   so a facade facing the frame looks in the view as in the frame; and its SIFT
   (RootSIFT) features. Both are cached per (panorama, heading, window, camera,
   feature settings), in memory and in the store, so that a view is computed
   once, not once per frame;
3. SIFT features of the frame, FLANN matching (ratio test, mutual check) against
   every view and K-VLD filtering;
4. tracks: each frame feature with the panoramas it was matched in, as unit
   bearings on the panoramas' spheres; n ("min common panoramas") is fixed, or
   chosen per frame ("auto": the largest n with enough tracks, smaller while the
   geometry fails) and reported in ``FrameResult.min_common_panoramas``;
5. the pose, by one of two strategies:

   - ``"fixed"``: triangulate the tracks seen in at least ``n`` panoramas with
     the panorama poses held at their metadata, PnP (RANSAC, then refinement),
     then a local bundle adjustment with the panoramas fixed (points and phone
     refined, Tukey loss) that also gives the covariance;
   - ``"bundle"``: the full local bundle adjustment in Ceres, panorama poses
     bounded around their metadata with an optional Gaussian prior, phone pose
     free, points from 8-point essential matrices (see ``gsvloc.LocalBundle``);
     where the direct Tukey solve gives no pose, a graduated one (Tukey's c
     shrinking to 3) is tried. A pose is kept only when half its tracks are
     inliers and its horizontal 1-sigma is at most ``max_position_sigma_m``.

6. the camera centre converted from the local ENU frame to WGS-84.

A failure at any stage is a :class:`FrameResult` with a ``status`` other than
``"ok"`` and a ``message``, never an exception and never a made-up pose. Bad
arguments (wrong types, shapes, dtypes, NaN) raise ``ValueError``/``TypeError``.

Convention:
    WGS-84 (lat_deg, lon_deg, alt_m); a local ENU frame (metres) about
    ``FrameResult.enu_origin``; headings clockwise from true north. The camera
    orientation follows the virtual-camera convention: ``enu_from_cam =
    gsvloc.enu_from_virtual_cam(heading_deg, pitch_deg, roll_deg)`` with OpenCV
    camera axes (x right, y down, z forward). See docs/conventions.md.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from gsvloc import _core
from gsvloc._options import Options, check_number, fail
from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.io import InputError, grey_image, read_image

STATUSES = ("ok", "no_panorama_in_range", "too_few_matches", "too_few_tracks", "degenerate_geometry",
            "solver_failed", "too_few_inliers", "implausible_solution")

# Version of the cached view and feature layout; bump to invalidate old caches.
_VIEW_CACHE_VERSION = 2


@dataclass(frozen=True)
class Prior:
    """What is known of the phone's pose before the frame: the EKF's estimate, or GPS.

    Args:
        lat_deg, lon_deg: WGS-84 position.
        heading_deg: heading of the camera's optical axis, clockwise from north, or
            None when unknown (views are then searched over all headings).
        position_sigma_m: 1-sigma horizontal uncertainty of the position, > 0.
        heading_sigma_deg: 1-sigma uncertainty of the heading, > 0.
    """

    lat_deg: float
    lon_deg: float
    heading_deg: float | None = None
    position_sigma_m: float = 10.0
    heading_sigma_deg: float = 10.0

    def __post_init__(self) -> None:
        for name, low, high in (("lat_deg", -90.0, 90.0), ("lon_deg", -180.0, 180.0)):
            _check_real("Prior", name, getattr(self, name), low, high)
        if self.heading_deg is not None:
            _check_real("Prior", "heading_deg", self.heading_deg, -1e6, 1e6)
        _check_real("Prior", "position_sigma_m", self.position_sigma_m, 0.0, 1e7, low_open=True)
        _check_real("Prior", "heading_sigma_deg", self.heading_sigma_deg, 0.0, 1e6, low_open=True)


@dataclass(frozen=True)
class Panorama:
    """A panorama given in memory (or by file) with its metadata, for :func:`localize_frame`.

    ``image`` is an HxWx3 (BGR) or HxW uint8 equirectangular image; give it or
    ``image_path``. ``alt_m`` may be None (Street View metadata has none).

    Convention:
        As :class:`gsvloc.StoredPanorama`: WGS-84 degrees and metres, ``heading_deg`` of
        the centre column clockwise from north, pitch and roll as in docs/dataset-format.md.
    """

    pano_id: str
    lat_deg: float
    lon_deg: float
    heading_deg: float
    alt_m: float | None = None
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    image: np.ndarray | None = field(default=None, repr=False, compare=False)
    image_path: Path | None = None


@dataclass(frozen=True)
class LocalizeOptions(Options):
    """Options of :func:`localize_frame`. Build from kwargs or :meth:`from_dict`.

    Convention:
        Metres, degrees and pixels as the field names say.
    """

    method: str = "bundle"  # "bundle" (full local BA) or "fixed" (fixed-pose BA with PnP)
    # n: a track must be matched in at least n panoramas ("fixed" needs 2 rays). "auto" chooses n per frame:
    # the largest n with auto_min_tracks tracks, then smaller n while the geometry fails, down to auto_lowest_n.
    min_common_panoramas: int | str = "auto"
    auto_min_tracks: int = 20  # tracks the n chosen by "auto" needs
    # The smallest n "auto" tries ("bundle"; "fixed" needs 2). 1 answers more frames, but on real repeated
    # facades it also gave confident wrong answers (3 of 37 ok results > 3 m off on Frankfurt), so 2.
    auto_lowest_n: int = 2
    num_panoramas: int = 4  # panoramas used, nearest the prior first
    search_radius_m: float = 50.0  # m, panoramas further from the prior are not used
    heading_step_deg: float = 10.0  # deg, view headings are rounded to this step (so views are reused)
    # Views (see view_window and view_camera): the frame's orientation, a window where the content is.
    view_near_m: float = 6.0  # m, the nearest content a view must cover; 0: the frame's field of view only
    view_margin_deg: float = 10.0  # deg, added to every side of a view's window
    view_hfov_deg: float = 90.0  # deg, a view's width when no position is known (heading search)
    max_view_off_axis_deg: float = 70.0  # deg, a view's window ends this far off its axis
    max_view_width_px: int = 2048  # px, a wider window gets a lower focal length
    view_focal_scale: float = 1.0  # view focal / the phone's focal
    heading_search_step_deg: float = 45.0  # deg, views tried when the heading is unknown or very uncertain
    max_heading_sigma_deg: float = 30.0  # deg, a prior heading less certain than this is searched
    # Features and matching.
    max_features: int = 4000  # SIFT features per image
    root_sift: bool = True  # RootSIFT descriptors (Hellinger distance)
    ratio: float = 0.9  # Lowe's ratio test (with the mutual check and K-VLD after it)
    cross_check: bool = True  # keep only mutual nearest neighbours
    kvld: Mapping[str, Any] | None = None  # gsvloc.KvldOptions fields; None: the reference defaults
    min_matches: int = 8  # K-VLD matches a panorama needs to be used
    # pair_check: each panorama's K-VLD matches are checked against one relative pose (5-point RANSAC on the
    # frame and the view, see _pair_inliers): only the matches that fit it are kept, and a panorama whose pose
    # turns the view more than pair_max_rotation_deg plus the prior heading's uncertainty (3 sigma, or half the
    # search step) away from the expected is dropped. Off by default: on the Frankfurt forward and backward
    # queries it gave 54 of 70 ok (52 without), median 0.26 m (0.30), but p90 1.21 m (0.87), and on the
    # simulated drive the fixed-pose strategy's 75th percentile rose from 0.28 to 0.34 m; it does not make n = 1
    # safe on repeated facades either.
    pair_check: bool = False
    pair_threshold_px: float = 2.0  # px in the frame, Sampson distance of the pair's RANSAC
    pair_keep_px: float = 4.0  # px in the frame, Sampson distance of the matches kept
    pair_max_rotation_deg: float = 10.0  # deg, on top of the heading's uncertainty (tilt, pano heading error)
    # Geometry.
    pixel_sigma_px: float = 1.5  # px, observation sigma in the frame and in the views
    position_bound_m: float = 5.0  # m, bound on each coordinate of a panorama's centre change ("bundle")
    rotation_bound_deg: float = 10.0  # deg, bound on each coordinate of its rotation change ("bundle")
    pano_position_sigma_m: float = 1.0  # m, Gaussian prior on panorama centres; 0: none (the paper's BA)
    pano_heading_sigma_deg: float = 3.0  # deg, Gaussian prior on panorama headings; 0: none
    use_prior_position: bool = True  # the prior's position enters the BA as a Gaussian (sigma from the Prior)
    tukey_c: float = 3.0  # Tukey biweight constant, in sigmas
    tukey_stages: int = 1  # graduated robustness: solves with c shrinking from c * tukey_initial_scale to c
    tukey_initial_scale: float = 3.0  # the first stage's c, in units of tukey_c
    fallback_tukey_stages: int = 2  # where that gives no pose, solve again with these stages; 0: no second solve
    fallback_tukey_initial_scale: float = 4.0
    linear_solver: str = "dense_schur"  # Ceres linear solver
    solver: str = "ceres"  # "ceres", or "scipy": least_squares on the same problem (comparison only; no covariance)
    min_inliers: int = 8  # inlier tracks a pose needs
    # At n = 1 nothing triangulates a point from the panoramas alone: the centre comes from the directions in
    # which at least two panoramas see the frame, so two of them must each have this many inliers.
    min_pano_inliers: int = 8
    min_inlier_ratio: float = 0.3  # a pose that most tracks disagree with is not trusted
    max_rms_reprojection_px: float = 6.0  # px, a worse fit is not a pose
    max_position_sigma_m: float = 3.0  # m, a centre whose largest 1-sigma exceeds this is not pinned down
    num_threads: int = 0  # feature and K-VLD threads; 0: OpenMP's default
    seed: int = 0  # RANSAC and FLANN seed; results are deterministic
    cache_views: bool = True  # keep views and features in memory (and in a store's feature cache)

    def check(self) -> None:
        if self.method not in ("bundle", "fixed"):
            fail(self, "method", "must be 'bundle' or 'fixed'")
        if self.solver not in ("ceres", "scipy"):
            fail(self, "solver", "must be 'ceres' or 'scipy'")
        if self.min_common_panoramas != "auto":
            check_number(self, "min_common_panoramas", low=1, integer=True)
        check_number(self, "auto_min_tracks", low=3, integer=True)
        check_number(self, "auto_lowest_n", low=1, integer=True)
        check_number(self, "num_panoramas", low=1, high=64, integer=True)
        if self.min_common_panoramas != "auto" and self.min_common_panoramas > self.num_panoramas:
            fail(self, "min_common_panoramas", f"must be at most num_panoramas ({self.num_panoramas})")
        check_number(self, "search_radius_m", low=0.0, low_open=True)
        check_number(self, "heading_step_deg", low=0.0, high=90.0, low_open=True)
        check_number(self, "view_near_m", low=0.0)
        check_number(self, "view_margin_deg", low=0.0, high=45.0)
        check_number(self, "view_hfov_deg", low=10.0, high=150.0)
        check_number(self, "max_view_off_axis_deg", low=10.0, high=85.0)
        check_number(self, "max_view_width_px", low=64, high=8192, integer=True)
        check_number(self, "view_focal_scale", low=0.1, high=4.0)
        check_number(self, "heading_search_step_deg", low=1.0, high=180.0)
        check_number(self, "max_heading_sigma_deg", low=0.0)
        check_number(self, "max_features", low=16, integer=True)
        check_number(self, "ratio", low=0.0, high=1.0, low_open=True)
        for name in ("root_sift", "cross_check"):
            if not isinstance(getattr(self, name), bool):
                fail(self, name, "must be a bool")
        if self.kvld is not None and not isinstance(self.kvld, (Mapping, _core.KvldOptions)):
            fail(self, "kvld", "must be a mapping of gsvloc.KvldOptions fields, a KvldOptions or None")
        check_number(self, "min_matches", low=8, integer=True)
        if not isinstance(self.pair_check, bool):
            fail(self, "pair_check", "must be a bool")
        check_number(self, "pair_threshold_px", low=0.0, low_open=True)
        check_number(self, "pair_keep_px", low=0.0, low_open=True)
        check_number(self, "pair_max_rotation_deg", low=0.0, high=180.0)
        check_number(self, "pixel_sigma_px", low=0.0, low_open=True)
        check_number(self, "position_bound_m", low=0.0)
        check_number(self, "rotation_bound_deg", low=0.0, high=90.0)
        check_number(self, "pano_position_sigma_m", low=0.0)
        check_number(self, "pano_heading_sigma_deg", low=0.0)
        if not isinstance(self.use_prior_position, bool):
            fail(self, "use_prior_position", "must be a bool")
        check_number(self, "tukey_c", low=0.0, low_open=True)
        check_number(self, "tukey_stages", low=1, high=10, integer=True)
        check_number(self, "tukey_initial_scale", low=1.0)
        check_number(self, "fallback_tukey_stages", low=0, high=10, integer=True)
        check_number(self, "fallback_tukey_initial_scale", low=1.0)
        _core.BundleOptions(linear_solver=self.linear_solver)  # raises ValueError naming the choices
        check_number(self, "min_inliers", low=3, integer=True)
        check_number(self, "min_pano_inliers", low=1, integer=True)
        check_number(self, "min_inlier_ratio", low=0.0, high=1.0)
        check_number(self, "max_rms_reprojection_px", low=0.0, low_open=True)
        check_number(self, "max_position_sigma_m", low=0.0, low_open=True)
        check_number(self, "num_threads", low=0, high=256, integer=True)
        check_number(self, "seed", low=0, high=2**32 - 1, integer=True)

    def kvld_options(self) -> _core.KvldOptions:
        """A new KvldOptions from ``kvld`` (never the caller's object) with this ``num_threads``."""
        values = self.kvld or {}
        if isinstance(values, _core.KvldOptions):
            values = {name: getattr(values, name) for name in dir(values)
                      if not name.startswith("_") and name != "check"}
        return _core.KvldOptions(**{**dict(values), "num_threads": self.num_threads})


@dataclass(frozen=True)
class PanoramaUse:
    """What one panorama contributed to a frame's result."""

    pano_id: str
    distance_m: float  # m, from the prior
    view_heading_deg: float  # deg, heading of its virtual view
    num_matches: int  # putative matches (ratio test)
    num_kvld: int  # matches K-VLD kept
    num_tracks: int  # tracks of the geometry that it observes
    num_inliers: int  # of those, inliers of the final pose
    num_verified: int = 0  # K-VLD matches that its pair's relative pose kept (all of them without pair_check)


@dataclass(frozen=True)
class FrameResult:
    """The localization of one frame.

    Attributes:
        status: one of :data:`STATUSES`; the pose fields are NaN unless it is "ok".
        message: why a frame failed ("" when ok).
        lat_deg, lon_deg, alt_m: camera centre, WGS-84 (alt_m NaN when no panorama
            had an altitude).
        heading_deg, pitch_deg, roll_deg: camera orientation, virtual-camera convention.
        center_enu: (3,) camera centre in the local frame ``enu_origin``, metres.
        enu_from_cam: (3, 3) camera rotation (OpenCV axes) in that frame.
        position_covariance: (3, 3) ENU covariance of the centre, m^2 (Ceres covariance
            estimation; NaN where it could not be computed). With the pano prior it
            includes the panoramas' uncertainty; otherwise it is conditional on them.
        enu_origin: the local ENU frame of ``center_enu``.
        method, min_common_panoramas: what was run.
        panoramas: per panorama used, its matches and inliers.
        num_tracks, num_inliers: tracks in the geometry and inliers of the pose.
        rms_reprojection_px: phone-frame RMS reprojection error of the inliers.
        timings_ms: per stage ("panoramas", "views", "frame_features", "matching",
            "kvld", "geometry", "total").
    """

    status: str
    message: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    center_enu: np.ndarray
    enu_from_cam: np.ndarray
    position_covariance: np.ndarray
    enu_origin: LocalFrame | None
    method: str
    min_common_panoramas: int
    panoramas: tuple[PanoramaUse, ...]
    num_tracks: int
    num_inliers: int
    rms_reprojection_px: float
    timings_ms: dict[str, float]

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def position_sigma_m(self) -> float:
        """Horizontal 1-sigma uncertainty, m: sqrt of the mean of the E and N variances (NaN if unknown)."""
        return float(math.sqrt(0.5 * (self.position_covariance[0, 0] + self.position_covariance[1, 1])))


# ----------------------------------------------------------------------------- views


@dataclass
class _View:
    """A panorama's virtual view: grey image, its K-VLD pyramid and features."""

    heading_deg: float
    camera: _core.Camera  # the view's own pinhole intrinsics
    image: np.ndarray
    features: _core.Features
    pyramid: _core.KvldPyramid | None = None
    xy: np.ndarray = field(init=False, repr=False)  # (N, 2) float64 keypoint pixels
    first_of_location: np.ndarray = field(init=False, repr=False)  # see _first_of_each_location

    def __post_init__(self) -> None:
        self.xy = self.features.xy.astype(np.float64)
        self.first_of_location = _first_of_each_location(self.xy)

    def kvld_pyramid(self, num_threads: int) -> _core.KvldPyramid:
        if self.pyramid is None:
            self.pyramid = _core.KvldPyramid(self.image, num_threads=num_threads)
        return self.pyramid


class _ViewCache:
    """A bounded in-memory LRU of panorama views, shared by the frames of a process."""

    def __init__(self, max_entries: int = 256) -> None:
        self.max_entries = max_entries
        self._entries: OrderedDict[tuple, _View] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple) -> _View | None:
        with self._lock:
            view = self._entries.get(key)
            if view is not None:
                self._entries.move_to_end(key)
            return view

    def put(self, key: tuple, view: _View) -> None:
        with self._lock:
            self._entries[key] = view
            self._entries.move_to_end(key)
            while len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()


_VIEWS = _ViewCache()


def clear_view_cache() -> None:
    """Forget the views kept in memory (the store's feature cache is left as it is)."""
    _VIEWS.clear()


def _view_key(camera: _core.Camera, heading_deg: float, window_deg: tuple[float, float], pano_heading_deg: float,
              options: LocalizeOptions) -> str:
    """The cache key of a view: it depends on the panorama's heading metadata as well as on the view."""
    return (f"view-v{_VIEW_CACHE_VERSION}/sift{options.max_features}{'r' if options.root_sift else ''}/h{heading_deg:.3f}/ph{pano_heading_deg:.6f}/"
            f"w{window_deg[0]:g},{window_deg[1]:g}/m{options.view_margin_deg:g}/s{options.view_focal_scale:g}/"
            f"max{options.max_view_width_px}/{camera.width}x{camera.height}/f{camera.fx:.4f},{camera.fy:.4f}/"
            f"c{camera.cx:.4f},{camera.cy:.4f}")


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
    half = 0.5 * camera.hfov_deg
    angles = [-half, half]
    if pano_center_enu is not None and options.view_near_m > 0:
        for off in (-half, 0.0, half):
            a = math.radians(heading_deg + off)
            d = options.view_near_m * np.array([math.sin(a), math.cos(a)]) - np.asarray(pano_center_enu)[:2]
            angles.append(float(wrap_deg(math.degrees(math.atan2(d[0], d[1])) - heading_deg)))
    else:
        angles += [-0.5 * options.view_hfov_deg, 0.5 * options.view_hfov_deg]
    step, limit = options.heading_step_deg, options.max_view_off_axis_deg
    left = max(math.floor((min(angles) - options.view_margin_deg) / step) * step, -limit)
    right = min(math.ceil((max(angles) + options.view_margin_deg) / step) * step, limit)
    return float(left), float(right)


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


class _Source:
    """Uniform access to the panoramas of a store or of a list."""

    def __init__(self, panoramas) -> None:
        from gsvloc.store import PanoramaStore  # the store module imports this one's users

        self.store = panoramas if isinstance(panoramas, PanoramaStore) else None
        if self.store is None:
            if isinstance(panoramas, (str, bytes, Path)) or not isinstance(panoramas, Sequence):
                raise TypeError("localize_frame: panoramas must be a PanoramaStore or a sequence of panoramas "
                                f"(got {type(panoramas).__name__})")
            for i, p in enumerate(panoramas):
                for name in ("pano_id", "lat_deg", "lon_deg", "heading_deg"):
                    if not hasattr(p, name):
                        raise TypeError(f"localize_frame: panoramas[{i}] has no {name} (got {type(p).__name__})")
                if getattr(p, "image", None) is None and getattr(p, "image_path", None) is None:
                    raise ValueError(f"localize_frame: panoramas[{i}] ({p.pano_id}) has neither image nor image_path")
                for name in ("lat_deg", "lon_deg") + (("heading_deg",) if p.heading_deg is not None else ()):
                    _check_real("localize_frame", f"panoramas[{i}].{name}", getattr(p, name), -1e6, 1e6)
            self.items = list(panoramas)
            self.tag = ("list",)
        else:
            self.tag = ("store", str(panoramas.path))

    def near(self, lat_deg: float, lon_deg: float, radius_m: float, k: int) -> tuple[list[tuple[Any, float]], int]:
        """The k nearest panoramas with a heading within radius_m, and how many without one were passed over."""
        if self.store is not None:
            found = [(p, p.distance_m) for p in self.store.near(lat_deg, lon_deg, radius_m=radius_m)]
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

    def image(self, pano) -> np.ndarray:
        if self.store is not None:
            return self.store.image(pano.pano_id)
        if getattr(pano, "image", None) is not None:
            return np.asarray(pano.image)
        return read_image(pano.image_path)

    def view(self, pano, camera: _core.Camera, heading_deg: float, window_deg: tuple[float, float],
             options: LocalizeOptions) -> _View:
        key = _view_key(camera, heading_deg, window_deg, float(pano.heading_deg), options)
        memory_key = (*self.tag, pano.pano_id, _image_identity(pano), key)
        if options.cache_views:
            view = _VIEWS.get(memory_key)
            if view is not None:
                return view
            if self.store is not None:
                cached = self.store.get_features(pano.pano_id, key)
                if isinstance(cached, dict) and {"image", "xy", "scale", "orientation_rad", "response",
                                                 "descriptors", "intrinsics"} <= cached.keys():
                    fx, fy, cx, cy, w, h = cached["intrinsics"].tolist()
                    view = _View(heading_deg, _core.Camera(fx, fy, cx, cy, int(w), int(h)), cached["image"],
                                 _core.Features(
                        cached["xy"], cached["scale"], cached["orientation_rad"], cached["response"],
                        cached["descriptors"]))
                    _VIEWS.put(memory_key, view)
                    return view
        pano_image = self.image(pano)
        cam = view_camera(camera, window_deg, options)
        rendered = _core.backproject(pano_image, cam, heading_deg, 0.0, 0.0, float(pano.heading_deg),
                                     num_threads=options.num_threads)
        grey = grey_image(rendered)
        features = _core.extract_features(grey, max_features=options.max_features, root_sift=options.root_sift)
        view = _View(heading_deg, cam, grey, features)
        if options.cache_views:
            _VIEWS.put(memory_key, view)
            if self.store is not None:
                self.store.put_features(pano.pano_id, key, {
                    "intrinsics": np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height]),
                    "image": grey, "xy": features.xy, "scale": features.scale,
                    "orientation_rad": features.orientation_rad, "response": features.response,
                    "descriptors": features.descriptors})
        return view


def _image_identity(pano) -> Any:
    image = getattr(pano, "image", None)
    if image is not None:
        return ("array", id(image))
    return ("file", str(getattr(pano, "image_path", "")))


# ----------------------------------------------------------------------------- helpers


def _check_real(owner: str, name: str, value, low: float, high: float, low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or \
            not math.isfinite(float(value)):
        raise ValueError(f"{owner}: {name} must be a finite number (got {value!r})")
    v = float(value)
    if v < low or v > high or (low_open and v == low):
        raise ValueError(f"{owner}: {name} must be in {'(' if low_open else '['}{low}, {high}] (got {value!r})")
    return v


def virtual_cam_angles(enu_from_cam: np.ndarray) -> tuple[float, float, float]:
    """(heading_deg, pitch_deg, roll_deg) with ``enu_from_virtual_cam(h, p, r) == enu_from_cam``.

    Convention:
        The inverse of :func:`gsvloc.enu_from_virtual_cam`; heading in [0, 360), pitch in
        [-90, 90], roll in [-180, 180).
    """
    r = np.asarray(enu_from_cam, dtype=np.float64)
    forward = r[:, 2]
    heading = math.degrees(math.atan2(forward[0], forward[1])) % 360.0
    pitch = math.degrees(math.asin(float(np.clip(forward[2], -1.0, 1.0))))
    level = _core.enu_from_virtual_cam(heading, pitch, 0.0)
    m = level.T @ r
    roll = float(wrap_deg(math.degrees(math.atan2(m[1, 0], m[0, 0]))))
    return heading, pitch, roll


def _check_frame(frame, camera: _core.Camera) -> np.ndarray:
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"localize_frame: frame must be a numpy.ndarray (got {type(frame).__name__})")
    ok = frame.dtype == np.uint8 and (frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] in (1, 3, 4)))
    if not ok or frame.size == 0:
        raise ValueError("localize_frame: frame must be a non-empty HxW or HxWxC (C = 1, 3 or 4) uint8 image "
                         f"(got {frame.dtype} with shape {frame.shape})")
    if frame.shape[:2] != (camera.height, camera.width):
        raise ValueError(f"localize_frame: frame is {frame.shape[1]}x{frame.shape[0]} but the camera is "
                         f"{camera.width}x{camera.height}")
    return grey_image(frame)


def _pano_rotation(pano) -> np.ndarray:
    return _core.enu_from_pano(float(pano.heading_deg), float(getattr(pano, "pitch_deg", 0.0) or 0.0),
                               float(getattr(pano, "roll_deg", 0.0) or 0.0))


# ----------------------------------------------------------------------------- the frame


def localize_frame(frame: np.ndarray, panoramas, camera: _core.Camera, prior: Prior | None = None,
                   options: LocalizeOptions | Mapping[str, Any] | None = None) -> FrameResult:
    """Localize one phone frame against the panoramas near its prior.

    Args:
        frame: the phone image, HxW or HxWxC (BGR/BGRA) uint8, of the camera's size.
        panoramas: a :class:`gsvloc.PanoramaStore` (queried near the prior) or a
            sequence of panoramas with metadata (:class:`Panorama`,
            :class:`gsvloc.StoredPanorama`, ...).
        camera: the phone camera's intrinsics (``gsvloc.Camera``).
        prior: the EKF's estimate or a GPS fix. Without one (lists only) the frame
            is localized near the panoramas given, with the heading searched.
        options: :class:`LocalizeOptions`, a dict of its fields, or None.

    Returns:
        A :class:`FrameResult`; ``status`` says whether it holds a pose.

    Raises:
        ValueError: a malformed frame, camera, prior or option value.
        TypeError: arguments of the wrong type, an unknown option.

    Convention:
        See the module docstring.
    """
    return localize_frame_variants(frame, panoramas, camera, prior, [options])[0]


# The options that shape matching (panoramas, views, features, K-VLD); the others only shape the geometry.
MATCHING_FIELDS = ("num_panoramas", "search_radius_m", "heading_step_deg", "view_near_m", "view_margin_deg",
                   "view_hfov_deg", "max_view_off_axis_deg", "max_view_width_px", "view_focal_scale",
                   "heading_search_step_deg", "max_heading_sigma_deg", "max_features", "root_sift", "ratio",
                   "cross_check", "kvld", "min_matches", "pair_check", "pair_threshold_px", "pair_keep_px",
                   "pair_max_rotation_deg", "num_threads", "seed",
                   "cache_views")


def localize_frame_variants(frame: np.ndarray, panoramas, camera: _core.Camera, prior: Prior | None,
                            variants: Sequence[LocalizeOptions | Mapping[str, Any] | None]) -> list[FrameResult]:
    """:func:`localize_frame` under several geometry options, with one matching stage.

    The panoramas, views, frame features, FLANN matches and K-VLD are computed once;
    each variant then selects its tracks (``min_common_panoramas``) and solves its own
    geometry (``method``, ``solver``, bounds, priors, ...). This is how the paper's
    Table II compares strategies on the same matches.

    Args:
        frame, panoramas, camera, prior: as :func:`localize_frame`.
        variants: one :class:`LocalizeOptions` (or dict, or None) per result. They must
            agree on :data:`MATCHING_FIELDS`.

    Returns:
        One :class:`FrameResult` per variant, in order. Each one's ``timings_ms`` holds
        the shared matching stages and its own geometry; its "total" is the time since
        the call began.

    Raises:
        ValueError: as :func:`localize_frame`; no variant; variants that differ in a
            matching field.
        TypeError: as :func:`localize_frame`.
    """
    t_start = time.perf_counter()
    timings = {k: 0.0 for k in ("panoramas", "views", "frame_features", "matching", "kvld", "geometry")}
    if not isinstance(camera, _core.Camera):
        raise TypeError(f"localize_frame: camera must be a gsvloc.Camera (got {type(camera).__name__})")
    grey = _check_frame(frame, camera)
    all_options = [LocalizeOptions.coerce(v, "localize_frame") for v in variants]
    if not all_options:
        raise ValueError("localize_frame_variants: variants must hold at least one set of options")
    options = all_options[0]  # the matching stage's
    for other in all_options[1:]:
        differ = [name for name in MATCHING_FIELDS if getattr(other, name) != getattr(options, name)]
        if differ:
            raise ValueError(f"localize_frame_variants: variants must agree on the matching options (they differ "
                             f"in {', '.join(differ)})")
    if prior is not None and not isinstance(prior, Prior):
        raise TypeError(f"localize_frame: prior must be a gsvloc.Prior or None (got {type(prior).__name__})")
    source = _Source(panoramas)
    if prior is None and source.store is not None:
        raise ValueError("localize_frame: a PanoramaStore needs a prior to search near")

    def failed(status: str, message: str, origin=None, uses=(), num_tracks=0) -> list[FrameResult]:
        return [_failed(o, timings, t_start, status, message, origin, uses, num_tracks) for o in all_options]

    # 1. Panoramas near the prior.
    t0 = time.perf_counter()
    if prior is None:
        if not source.items:
            return failed("no_panorama_in_range", "no panoramas were given")
        lat = float(np.mean([p.lat_deg for p in source.items]))
        lon = float(np.mean([p.lon_deg for p in source.items]))
        spread = LocalFrame(lat, lon).to_enu([p.lat_deg for p in source.items], [p.lon_deg for p in source.items])
        prior = Prior(lat, lon, None, max(float(np.max(np.hypot(spread[:, 0], spread[:, 1]))), 1.0), 180.0)
        radius = math.inf
    else:
        radius = options.search_radius_m
    nearby, headingless = source.near(prior.lat_deg, prior.lon_deg, radius, options.num_panoramas)
    timings["panoramas"] = (time.perf_counter() - t0) * 1e3
    if not nearby:
        note = (f" with a heading ({headingless} without one: estimate their headings with "
                "gsvloc.estimate_pano_headings or PanoramaStore.estimate_headings)") if headingless else ""
        return failed("no_panorama_in_range", f"no panorama within {radius:g} m of the prior{note}")

    known_alt = [p.alt_m for p, _ in nearby if getattr(p, "alt_m", None) is not None and math.isfinite(p.alt_m)]
    origin_alt = float(np.mean(known_alt)) if known_alt else 0.0
    origin = LocalFrame(prior.lat_deg, prior.lon_deg, origin_alt)
    pano_centers = np.array([origin.to_enu(p.lat_deg, p.lon_deg,
                                           p.alt_m if getattr(p, "alt_m", None) is not None else origin_alt)
                             for p, _ in nearby]).reshape(-1, 3)
    pano_rotations = np.stack([_pano_rotation(p) for p, _ in nearby])

    # 2-3. Frame features, then views, matches and K-VLD per panorama.
    t0 = time.perf_counter()
    frame_features = _core.extract_features(grey, max_features=options.max_features, root_sift=options.root_sift)
    frame_pyramid = _core.KvldPyramid(grey, num_threads=options.num_threads)
    timings["frame_features"] = (time.perf_counter() - t0) * 1e3
    if len(frame_features) < options.min_matches:
        return failed("too_few_matches", f"the frame has only {len(frame_features)} features "
                      f"(need {options.min_matches})", origin)
    kvld_options = options.kvld_options()
    unreadable: dict[str, str] = {}

    def match(pano, heading: float, window: tuple[float, float]) -> tuple[_View, int, np.ndarray]:
        t = time.perf_counter()
        try:
            view = source.view(pano, camera, heading, window, options)
        except (InputError, ValueError) as exc:  # a missing or corrupt image: the panorama is skipped
            unreadable[pano.pano_id] = str(exc)
            return None, 0, np.zeros((0, 2), np.int64)
        finally:
            timings["views"] += (time.perf_counter() - t) * 1e3
        if len(view.features) < 2:
            return view, 0, np.zeros((0, 2), np.int64)
        t = time.perf_counter()
        matches = _core.match_features(frame_features, view.features, options.ratio,
                                       cross_check=options.cross_check, seed=options.seed,
                                       num_threads=options.num_threads)
        timings["matching"] += (time.perf_counter() - t) * 1e3
        if len(matches) < options.min_matches:
            return view, len(matches), np.zeros((0, 2), np.int64)
        t = time.perf_counter()
        kept = _core.kvld_filter(frame_pyramid, view.kvld_pyramid(options.num_threads), frame_features,
                                 view.features, matches, kvld_options).kept
        timings["kvld"] += (time.perf_counter() - t) * 1e3
        return view, len(matches), matches.indices[kept]

    heading = prior.heading_deg
    searched: dict[float, tuple] = {}
    if heading is None or prior.heading_sigma_deg > options.max_heading_sigma_deg:
        # Unknown heading: try views of the nearest panorama all around, keep the best.
        step = options.heading_search_step_deg
        window = view_window(camera, None, 0.0, options)
        best = None
        for h in np.arange(0.0, 360.0, step):
            result = match(nearby[0][0], float(h), window)
            searched[float(h)] = result
            if best is None or len(result[2]) > len(searched[best][2]):
                best = float(h)
        heading = best

    view_heading = (round(float(heading) / options.heading_step_deg) * options.heading_step_deg) % 360.0
    uses, per_pano = [], []
    for i, (pano, distance) in enumerate(nearby):
        if i == 0 and view_heading in searched:
            view, num_matches, kept = searched[view_heading]
        else:
            window = view_window(camera, pano_centers[i], view_heading, options)
            view, num_matches, kept = match(pano, view_heading, window)
        per_pano.append((view, kept))
        uses.append([pano.pano_id, float(distance), view_heading, num_matches, len(kept), 0, 0, len(kept)])

    # 4. Tracks: frame feature -> (panorama, bearing in its own frame).
    obs_frame, obs_pano, obs_bearing = [], [], []
    # SIFT repeats a keypoint once per dominant orientation: one track per frame
    # location, one frame feature per view location.
    frame_first = _first_of_each_location(frame_features.xy)
    # The heading's uncertainty that a pair's rotation may show, on top of pair_max_rotation_deg.
    heading_slack = 0.5 * options.heading_search_step_deg if searched else 3.0 * prior.heading_sigma_deg
    enu_from_frame = _core.enu_from_virtual_cam(float(heading), 0.0, 0.0)
    for p, (view, kept) in enumerate(per_pano):
        if len(kept):
            kept = kept[frame_first[kept[:, 0]] == kept[:, 0]]
            kept = kept[np.unique(view.first_of_location[kept[:, 1]], return_index=True)[1]]
        if options.pair_check and len(kept) >= options.min_matches:
            kept = kept[_pair_inliers(camera, frame_features.xy[kept[:, 0]], view, view.xy[kept[:, 1]],
                                      enu_from_frame, options.pair_max_rotation_deg + heading_slack, options)]
        uses[p][7] = len(kept)
        if len(kept) < options.min_matches:
            continue
        xy, vc = view.xy[kept[:, 1]], view.camera
        rays = np.c_[(xy[:, 0] - vc.cx) / vc.fx, (xy[:, 1] - vc.cy) / vc.fy, np.ones(len(xy))]
        view_cam = _core.enu_from_virtual_cam(view.heading_deg, 0.0, 0.0)
        pano_from_view = _core.enu_from_pano(float(nearby[p][0].heading_deg)).T @ view_cam
        bearings = rays @ pano_from_view.T
        bearings /= np.linalg.norm(bearings, axis=1, keepdims=True)
        obs_frame.append(kept[:, 0])
        obs_pano.append(np.full(len(kept), p))
        obs_bearing.append(bearings)
    if not obs_frame:
        note = "".join(f"; {k}: {v}" for k, v in unreadable.items())
        found = ", ".join(f"{u[3]}/{u[4]}" for u in uses)
        return failed("too_few_matches", f"no panorama kept {options.min_matches} or more matches after K-VLD "
                      f"(ratio-test/K-VLD matches per panorama: {found})" + note, origin, _uses(uses))
    obs_frame = np.concatenate(obs_frame)
    obs_pano = np.concatenate(obs_pano)
    obs_bearing = np.concatenate(obs_bearing)
    matched = _Matched(camera, prior, radius, origin, bool(known_alt), pano_centers, pano_rotations, len(nearby),
                       uses, frame_features, obs_frame, obs_pano, obs_bearing, timings, t_start)
    return [_solve(matched, o) for o in all_options]


def _pair_inliers(camera: _core.Camera, frame_xy: np.ndarray, view: _View, view_xy: np.ndarray,
                  enu_from_frame: np.ndarray, max_rotation_deg: float, options: LocalizeOptions) -> np.ndarray:
    """The matches of one frame-view pair that agree on one relative pose (a boolean mask).

    5-point RANSAC (OpenCV) on normalised coordinates at ``pair_threshold_px`` in the
    frame and ``recoverPose`` give the pose; the matches kept are those within
    ``pair_keep_px`` (Sampson distance, frame pixels) of it. On planar facades a
    minimal-sample model fits the dominant plane best, so the model is found at the
    strict threshold and the matches are judged at the loose one (the bundle's robust
    loss then weighs them). All False when fewer than ``min_matches`` agree, or when the
    pose turns the view more than ``max_rotation_deg`` away from the rotation that the
    prior heading (``enu_from_frame``, level) and the view's heading imply: on repeated
    facades K-VLD passes whole groups of matches one window over, whose consensus is
    small or rotated.
    """
    none = np.zeros(len(frame_xy), bool)
    if len(frame_xy) < max(options.min_matches, 5):
        return none
    vc = view.camera
    a = np.c_[(frame_xy[:, 0] - camera.cx) / camera.fx, (frame_xy[:, 1] - camera.cy) / camera.fy]
    b = np.c_[(view_xy[:, 0] - vc.cx) / vc.fx, (view_xy[:, 1] - vc.cy) / vc.fy]
    essential, inliers = cv2.findEssentialMat(a, b, np.eye(3), method=cv2.RANSAC, prob=0.999,
                                              threshold=options.pair_threshold_px / camera.fx, maxIters=2000)
    if essential is None or inliers is None or inliers.sum() < options.min_matches:
        return none
    # Several solutions come stacked: the first is the one with the most inliers.
    good, view_from_cam, t, _ = cv2.recoverPose(essential[:3], a, b, np.eye(3), mask=inliers.copy())
    if good < options.min_matches:
        return none
    # x_view = R x_frame + t. Expected R: the view's camera from the frame's, both level.
    expected = _core.enu_from_virtual_cam(view.heading_deg, 0.0, 0.0).T @ enu_from_frame
    cos_angle = (np.trace(view_from_cam.T @ expected) - 1.0) / 2.0
    if math.degrees(math.acos(float(np.clip(cos_angle, -1.0, 1.0)))) > max_rotation_deg:
        return none
    t = t.reshape(3)
    e = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ view_from_cam
    x1, x2 = np.c_[a, np.ones(len(a))], np.c_[b, np.ones(len(b))]
    e1, et2 = x1 @ e.T, x2 @ e  # E x1 and E^T x2, per row
    sampson = np.sum(x2 * e1, axis=1) ** 2 / (e1[:, 0] ** 2 + e1[:, 1] ** 2 + et2[:, 0] ** 2 + et2[:, 1] ** 2)
    kept = np.sqrt(sampson) * camera.fx < options.pair_keep_px
    return kept if kept.sum() >= options.min_matches else none


@dataclass(frozen=True, eq=False)
class _Matched:
    """What the matching stage of :func:`localize_frame_variants` hands to each variant's geometry."""

    camera: _core.Camera
    prior: Prior
    radius: float
    origin: LocalFrame
    known_alt: bool
    pano_centers: np.ndarray
    pano_rotations: np.ndarray
    num_panoramas: int
    uses: list[list]
    frame_features: Any
    obs_frame: np.ndarray
    obs_pano: np.ndarray
    obs_bearing: np.ndarray
    timings: dict[str, float]
    t_start: float


def _failed(options: LocalizeOptions, timings: dict[str, float], t_start: float, status: str, message: str,
            origin=None, uses=(), num_tracks: int = 0, n: int | None = None) -> FrameResult:
    """A FrameResult without a pose."""
    timings = {**timings, "total": (time.perf_counter() - t_start) * 1e3}
    nan3 = np.full(3, np.nan)
    if n is None:
        n = options.min_common_panoramas if options.min_common_panoramas != "auto" else 0
    return FrameResult(status, message, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, nan3,
                       np.full((3, 3), np.nan), np.full((3, 3), np.nan), origin, options.method,
                       n, tuple(uses), num_tracks, 0, math.nan, timings)


def _track_counts(m: _Matched) -> np.ndarray:
    """For each n = 1, 2, ...: how many tracks are matched in at least n panoramas (index n - 1)."""
    if len(m.obs_frame) == 0:
        return np.zeros(0, np.int64)
    _, per_track = np.unique(m.obs_frame, return_counts=True)
    return np.array([int(np.sum(per_track >= n)) for n in range(1, int(per_track.max()) + 1)])


def _solve(m: _Matched, options: LocalizeOptions) -> FrameResult:
    """One variant's geometry on the shared matches, with n fixed or chosen per frame ("auto")."""
    if options.min_common_panoramas != "auto":
        return _solve_n(m, options, max(options.min_common_panoramas, 2 if options.method == "fixed" else 1))
    lowest = max(options.auto_lowest_n, 2 if options.method == "fixed" else 1)
    counts = _track_counts(m)
    need = max(options.auto_min_tracks, options.min_inliers)
    enough = [n for n in range(lowest, len(counts) + 1) if counts[n - 1] >= need]
    if not enough:
        n = max(lowest, min(len(counts), 2))
        return _solve_n(m, options, n, f" (no n has {need} tracks; matched in >= 1, 2, ... panoramas: "
                        f"{', '.join(str(c) for c in counts) or 'none'})")
    result = None
    for n in range(max(enough), lowest - 1, -1):
        result = _solve_n(m, options, n)
        if result.ok:
            break
    return result


def _solve_n(m: _Matched, options: LocalizeOptions, n_min: int, note: str = "") -> FrameResult:
    """One variant's tracks (those matched in at least ``n_min`` panoramas) and geometry."""
    camera, prior, origin, radius = m.camera, m.prior, m.origin, m.radius
    pano_centers, pano_rotations, frame_features = m.pano_centers, m.pano_rotations, m.frame_features
    uses = [list(row) for row in m.uses]  # each variant fills in its own track and inlier counts
    timings = dict(m.timings)
    t_start, known_alt = m.t_start, m.known_alt

    def failed(status: str, message: str, origin=None, uses=(), num_tracks=0) -> FrameResult:
        return _failed(options, timings, t_start, status, message, origin, uses, num_tracks, n_min)

    obs_frame, obs_pano, obs_bearing = m.obs_frame, m.obs_pano, m.obs_bearing
    frame_ids, obs_track = np.unique(obs_frame, return_inverse=True)
    counts = np.bincount(obs_track, minlength=len(frame_ids))
    keep_track = counts >= n_min
    keep_obs = keep_track[obs_track]
    new_index = np.cumsum(keep_track) - 1
    frame_ids = frame_ids[keep_track]
    obs_track = new_index[obs_track[keep_obs]]
    obs_pano, obs_bearing = obs_pano[keep_obs], obs_bearing[keep_obs]
    for p in range(m.num_panoramas):
        uses[p][5] = int(np.sum(obs_pano == p))
    if len(frame_ids) < options.min_inliers:
        return failed("too_few_tracks", f"{len(frame_ids)} tracks are matched in at least {n_min} panoramas "
                      f"(need {options.min_inliers}){note}", origin, _uses(uses), len(frame_ids))

    # 5. Geometry.
    t0 = time.perf_counter()
    pixels = frame_features.xy[frame_ids].astype(np.float64)
    prior_center = np.zeros(3)
    prior_sigma = prior.position_sigma_m if options.use_prior_position else 0.0
    bundle = _core.LocalBundle(camera, pano_centers, pano_rotations, pixels, obs_track, obs_pano, obs_bearing,
                               prior_center, prior_sigma)
    bundle_options = _core.BundleOptions(
        position_bound_m=options.position_bound_m, rotation_bound_deg=options.rotation_bound_deg,
        pano_position_sigma_m=options.pano_position_sigma_m, pano_heading_sigma_deg=options.pano_heading_sigma_deg,
        pixel_sigma_px=options.pixel_sigma_px, bearing_sigma_rad=options.pixel_sigma_px / camera.fx,
        tukey_c=options.tukey_c, num_stages=options.tukey_stages, initial_scale=options.tukey_initial_scale,
        linear_solver=options.linear_solver, min_inliers=options.min_inliers,
        max_position_sigma_m=options.max_position_sigma_m,
        seed=options.seed, fix_panoramas=options.method == "fixed")
    fixed = options.method == "fixed"
    init = bundle.initialize_from_panoramas(bundle_options) if fixed else bundle.initialize(bundle_options)
    if init.status != "ok":
        timings["geometry"] = (time.perf_counter() - t0) * 1e3
        status = "degenerate_geometry" if init.status == "initialization_failed" else "too_few_tracks"
        return failed(status, f"{options.method} initialisation: {init.status}", origin, _uses(uses),
                      len(frame_ids))
    # A direct robust solve first; where it gives no pose, graduated robustness (Tukey's c shrinking from
    # fallback_tukey_initial_scale * c), which pulls in a start that is several sigmas off.
    attempts = [(options.tukey_stages, options.tukey_initial_scale)]
    if options.fallback_tukey_stages > 0 and options.solver == "ceres":  # SciPy: the same single solve, compared
        attempts.append((options.fallback_tukey_stages, options.fallback_tukey_initial_scale))
    for stages, scale in attempts:
        bundle_options.num_stages, bundle_options.initial_scale = stages, scale
        solved, failure = _attempt(m, options, bundle, init, bundle_options, n_min, pixels, obs_track, obs_pano,
                                   obs_bearing, prior_center, prior_sigma)
        if failure is None:
            break
    timings["geometry"] = (time.perf_counter() - t0) * 1e3
    for p in range(m.num_panoramas):
        uses[p][6] = int(solved.pano_inliers[p]) if solved is not None and solved.status == "ok" else 0
    if failure is not None:
        return failed(*failure, origin, _uses(uses), len(frame_ids))
    center = solved.center_enu
    nearest = float(np.min(np.linalg.norm(pano_centers[:, :2] - center[:2], axis=1)))
    if nearest > options.search_radius_m or np.linalg.norm(center[:2]) > radius + 3 * prior.position_sigma_m:
        return failed("implausible_solution", f"the solution lies {nearest:.1f} m from the nearest panorama",
                      origin, _uses(uses), len(frame_ids))

    # 6. To WGS-84.
    lat, lon, alt = origin.to_geodetic(center)
    heading_deg, pitch_deg, roll_deg = virtual_cam_angles(solved.enu_from_cam)
    timings["total"] = (time.perf_counter() - t_start) * 1e3
    return FrameResult(
        "ok", "", float(lat), float(lon), float(alt) if known_alt else math.nan, heading_deg, pitch_deg, roll_deg,
        center.copy(), solved.enu_from_cam.copy(), solved.center_covariance.copy(), origin, options.method,
        n_min, _uses(uses), len(frame_ids), int(solved.num_inliers),
        float(solved.rms_reprojection_px), dict(timings))


def _attempt(m: _Matched, options: LocalizeOptions, bundle, init, bundle_options, n_min: int, pixels, obs_track,
             obs_pano, obs_bearing, prior_center, prior_sigma) -> tuple[Any, tuple[str, str] | None]:
    """One solve of a variant's geometry and its checks: (solution, None) or (solution, (status, message))."""
    camera, pano_centers, pano_rotations = m.camera, m.pano_centers, m.pano_rotations
    if options.solver == "scipy":
        from gsvloc.baseline import BundleProblem, solve_pose_scipy

        problem = BundleProblem(camera, pano_centers, pano_rotations, pixels, obs_track, obs_pano, obs_bearing,
                                prior_center, prior_sigma)
        solved = solve_pose_scipy(problem, init, bundle_options)
    else:
        solved = bundle.solve_from(init, bundle_options)
    if solved.status != "ok":
        status = {"too_few_tracks": "too_few_tracks", "solver_failed": "solver_failed",
                  "degenerate": "degenerate_geometry"}.get(solved.status, "too_few_inliers")
        return solved, (status, f"local bundle: {solved.status} ({solved.num_inliers} inliers)")
    tracks = len(solved.inlier)
    if solved.num_inliers < options.min_inlier_ratio * tracks:
        return solved, ("too_few_inliers", f"{solved.num_inliers} of {tracks} tracks are inliers (need "
                        f"{options.min_inlier_ratio:.0%}): the matches do not agree on one pose")
    supporting = int(np.sum(np.asarray(solved.pano_inliers) >= options.min_pano_inliers))
    if n_min == 1 and supporting < 2:
        return solved, ("degenerate_geometry", f"at n = 1 two panoramas need {options.min_pano_inliers} inliers "
                        f"each (inliers per panorama: {', '.join(str(int(i)) for i in solved.pano_inliers)})")
    if solved.rms_reprojection_px > options.max_rms_reprojection_px:
        return solved, ("implausible_solution", f"RMS reprojection error {solved.rms_reprojection_px:.2f} px "
                        f"exceeds {options.max_rms_reprojection_px:g} px")
    if options.solver == "ceres":
        horizontal = solved.center_covariance[:2, :2]
        if not np.all(np.isfinite(horizontal)):
            return solved, ("degenerate_geometry", "the position covariance could not be computed")
        sigma = float(np.sqrt(max(np.linalg.eigvalsh(horizontal)[-1], 0.0)))
        if sigma > options.max_position_sigma_m:
            return solved, ("degenerate_geometry", f"the data does not pin the position down: its largest "
                            f"horizontal 1-sigma is {sigma:.1f} m (at most {options.max_position_sigma_m:g} m)")
    return solved, None


def _first_of_each_location(xy: np.ndarray) -> np.ndarray:
    """For each feature, the index of the first feature at the same pixel location (to 1/100 px)."""
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    _, first, inverse = np.unique(np.round(np.asarray(xy, np.float64) * 100.0), axis=0, return_index=True,
                                  return_inverse=True)
    return first[inverse.reshape(-1)]


def _uses(rows: list[list]) -> tuple[PanoramaUse, ...]:
    return tuple(PanoramaUse(*row) for row in rows)
