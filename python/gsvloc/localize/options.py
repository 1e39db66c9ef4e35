"""The inputs of :func:`gsvloc.localize_frame`: its prior, panoramas given in memory, and its options."""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol

import numpy as np

from gsvloc import _core
from gsvloc._options import Options, check_number, fail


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
            check_real("Prior", name, getattr(self, name), low, high)
        if self.heading_deg is not None:
            check_real("Prior", "heading_deg", self.heading_deg, -1e6, 1e6)
        check_real("Prior", "position_sigma_m", self.position_sigma_m, 0.0, 1e7, low_open=True)
        check_real("Prior", "heading_sigma_deg", self.heading_sigma_deg, 0.0, 1e6, low_open=True)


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


class PanoramaLike(Protocol):
    """A panorama in a sequence given to :func:`gsvloc.localize_frame` (:class:`Panorama`,
    :class:`gsvloc.StoredPanorama`, ...): the attributes it must have.

    It must also have ``image`` (an array, see :class:`Panorama`) or ``image_path``, and it
    may have ``alt_m``, ``pitch_deg`` and ``roll_deg`` (absent or None: unknown altitude,
    level). Those are looked up with ``getattr``, so the protocol cannot require them.
    ``heading_deg`` None: the panorama is passed over (see :func:`gsvloc.estimate_pano_headings`).

    Convention:
        As :class:`Panorama`.
    """

    @property
    def pano_id(self) -> str: ...

    @property
    def lat_deg(self) -> float: ...

    @property
    def lon_deg(self) -> float: ...

    @property
    def heading_deg(self) -> float | None: ...


class _StageOptions(Protocol):
    """What LocalizeOptions uses of the core's option classes."""

    def check(self) -> None: ...

    def to_dict(self) -> dict[str, Any]: ...



def _sift_defaults() -> _core.SiftOptions:
    return _core.SiftOptions(max_features=4000, root_sift=True)


def _matching_defaults() -> _core.MatchOptions:
    # The ratio test is loose (0.9) because the mutual check and K-VLD follow it.
    return _core.MatchOptions(ratio=0.9, cross_check=True)


def _bundle_defaults() -> _core.BundleOptions:
    # Tuned for phone frames against views of real panoramas: a panorama prior (Street View headings are a few
    # degrees off), its position part robust (a Cauchy loss at 1 sigma: a panorama whose metadata is metres off
    # goes where its rays put it instead of dragging the phone), wider rotation bounds, 1.5 px observations, a
    # first Tukey stage at 3 c and stricter acceptance. The covariance takes the image noise from the fit: 1.5 px
    # is a conservative sigma for the solve's weights and Tukey cut, and the inliers' residuals are often half that.
    return _core.BundleOptions(rotation_bound_deg=10.0, pano_position_sigma_m=1.0, pano_heading_sigma_deg=3.0,
                               pano_position_cauchy_sigmas=1.0, pixel_sigma_px=1.5, initial_scale=3.0, min_inliers=8,
                               max_position_sigma_m=3.0, scale_covariance=True)


# The core's options nested in LocalizeOptions: field -> (class, the defaults localize_frame starts from).
STAGE_OPTIONS: dict[str, tuple[type[_StageOptions], Callable[[], _StageOptions]]] = {
    "sift": (_core.SiftOptions, _sift_defaults), "matching": (_core.MatchOptions, _matching_defaults),
    "kvld": (_core.KvldOptions, _core.KvldOptions), "bundle": (_core.BundleOptions, _bundle_defaults)}

# Fields that live in a nested stage's options now: old name -> where it is.
MOVED = {"max_features": "sift.max_features", "root_sift": "sift.root_sift", "ratio": "matching.ratio",
         "cross_check": "matching.cross_check", "pixel_sigma_px": "bundle.pixel_sigma_px",
         "position_bound_m": "bundle.position_bound_m", "rotation_bound_deg": "bundle.rotation_bound_deg",
         "pano_position_sigma_m": "bundle.pano_position_sigma_m",
         "pano_heading_sigma_deg": "bundle.pano_heading_sigma_deg", "tukey_c": "bundle.tukey_c",
         "tukey_stages": "bundle.num_stages", "tukey_initial_scale": "bundle.initial_scale",
         "linear_solver": "bundle.linear_solver", "min_inliers": "bundle.min_inliers",
         "max_position_sigma_m": "bundle.max_position_sigma_m"}


@dataclass(frozen=True)
class LocalizeOptions(Options):
    """Options of :func:`localize_frame`. Build from kwargs or :meth:`from_dict`.

    Each stage of the core keeps its own options class, nested here under one name:
    ``sift`` (:class:`gsvloc.SiftOptions`), ``matching`` (:class:`gsvloc.MatchOptions`),
    ``kvld`` (:class:`gsvloc.KvldOptions`) and ``bundle`` (:class:`gsvloc.BundleOptions`).
    Give one as an instance (used as it is, copied) or as a dict of its fields (applied
    over the defaults below), e.g. ``LocalizeOptions(bundle={"tukey_c": 4.0})``. The
    defaults of ``sift``, ``matching`` and ``bundle`` differ from the classes' own (which
    are Lowe's and the paper's): RootSIFT; ratio 0.9 with the mutual check;
    ``rotation_bound_deg`` 10, ``pano_position_sigma_m`` 1 under a Cauchy loss
    (``pano_position_cauchy_sigmas`` 1), ``pano_heading_sigma_deg`` 3,
    ``pixel_sigma_px`` 1.5, ``initial_scale`` 3, ``min_inliers`` 8,
    ``max_position_sigma_m`` 3 and ``scale_covariance`` on (the covariance weighs the
    image observations with the noise their residuals show, the priors as given).
    ``sift.num_threads`` (1) stays the user's: more
    threads cut the frame into strips, whose keypoints near a cut differ.

    Set per frame, and so refused in the nested options when they differ from the class
    defaults: ``num_threads`` and ``seed`` of matching and K-VLD (this class's
    ``num_threads`` and ``seed`` serve every stage), the bundle's ``seed``,
    ``fix_panoramas`` (``method="fixed"``) and ``bearing_sigma_rad`` (the bundle's
    ``pixel_sigma_px`` over the phone focal, as the views share it).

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
    # Features and matching: SIFT, FLANN with the ratio test, then K-VLD.
    sift: _core.SiftOptions = field(default_factory=_sift_defaults)
    matching: _core.MatchOptions = field(default_factory=_matching_defaults)
    kvld: _core.KvldOptions = field(default_factory=_core.KvldOptions)  # the reference's defaults
    min_matches: int = 8  # K-VLD matches a panorama needs to be used
    # pair_check: each panorama's K-VLD matches are checked against one relative pose (5-point RANSAC on the
    # frame and the view, see _pair_inliers): only the matches that fit it are kept, and a panorama whose pose
    # turns the view more than pair_max_rotation_deg plus the prior heading's uncertainty (3 sigma, or half the
    # search step) away from the expected is dropped. Off by default: on the Frankfurt forward and backward
    # queries it gave 54 of 70 ok (52 without), median 0.26 m (0.30), but p90 1.21 m (0.87), and on the
    # simulated drive the fixed-pose strategy's 75th percentile rose from 0.28 to 0.34 m; it does not make n = 1
    # safe on repeated facades either.
    pair_check: bool = False
    # pano_tracks: a panorama with frame matches is also matched to the other panoramas' views, and a frame feature
    # gains the observations its match reaches there (see matching._chained_matches). Off by default: on Frankfurt
    # sideways queries (90 deg, every 3rd) it gave 1 of 12 ok (0 without), on the forward and backward ones 22 of 24
    # (23 without) with p90 0.75 m (1.23 m), for about 1 s more per frame of pano-to-pano matching.
    pano_tracks: bool = False
    pair_threshold_px: float = 2.0  # px in the frame, Sampson distance of the pair's RANSAC
    pair_keep_px: float = 4.0  # px in the frame, Sampson distance of the matches kept
    pair_max_rotation_deg: float = 10.0  # deg, on top of the heading's uncertainty (tilt, pano heading error)
    # Geometry: the local bundle (its min_inliers is also the tracks a pose needs, its max_position_sigma_m
    # also bounds the horizontal 1-sigma).
    bundle: _core.BundleOptions = field(default_factory=_bundle_defaults)
    use_prior_position: bool = True  # the prior's position enters the BA as a Gaussian (sigma from the Prior)
    # Where the bundle's solve gives no pose, solve again with graduated robustness (these stages, the first
    # at this scale times tukey_c); 0: no second solve.
    fallback_tukey_stages: int = 2
    fallback_tukey_initial_scale: float = 4.0
    solver: str = "ceres"  # "ceres", or "scipy": least_squares on the same problem (comparison only; no covariance)
    # At n = 1 nothing triangulates a point from the panoramas alone: the centre comes from the directions in
    # which at least two panoramas see the frame, so two of them must each have this many inliers.
    min_pano_inliers: int = 8
    min_inlier_ratio: float = 0.3  # a pose that most tracks disagree with is not trusted
    # A second pose among the tracks the pose left out (repeated facades: the same windows one bay along the
    # street). It needs bundle.min_inliers inliers and must lie farther than competing_min_separation sigmas
    # of the two poses' covariances; then the result names it (competing_center_enu), the pose with more
    # inliers is the result, and FrameResult.ambiguity_covariance() holds both. False: not searched.
    competing_pose: bool = True
    competing_min_separation: float = 3.0
    max_rms_reprojection_px: float = 6.0  # px, a worse fit is not a pose
    num_threads: int = 0  # threads of the views, matching and K-VLD; 0: OpenMP's default
    # Panoramas whose views, matching and K-VLD run at once, in threads (the frame's SIFT beside them), each
    # panorama's native calls on one thread; the results are the same whatever the count. 0: as many as
    # num_threads stands for (num_threads, else OMP_NUM_THREADS, else the CPUs this process may use); 1: one
    # panorama after another, each on num_threads threads.
    panorama_workers: int = 0
    seed: int = 0  # RANSAC and FLANN seed; results are deterministic
    cache_views: bool = True  # keep views and features in memory (and in a store's feature cache)

    def __new__(cls, *args, **kwargs):
        for key in kwargs:
            if key in MOVED:
                raise TypeError(f"{cls.__name__}: {key!r} is now {MOVED[key]!r} "
                                f"(e.g. {cls.__name__}({MOVED[key].split('.')[0]}={{{MOVED[key].split('.')[1]!r}: ...}}))")
        return super().__new__(cls, *args, **kwargs)

    def __post_init__(self) -> None:
        for name, (kind, defaults) in STAGE_OPTIONS.items():
            value = getattr(self, name)
            if value is None:
                value = defaults()
            elif isinstance(value, Mapping):
                value = kind(**{**defaults().to_dict(), **dict(value)})  # TypeError names an unknown key
            elif isinstance(value, kind):
                value = copy.copy(value)  # never the caller's object
            else:
                raise TypeError(f"LocalizeOptions: {name} must be a gsvloc.{kind.__name__}, a dict of its fields "
                                f"or None (got {type(value).__name__})")
            object.__setattr__(self, name, value)

    def check(self) -> None:
        if self.method not in ("bundle", "fixed"):
            fail(self, "method", "must be 'bundle' or 'fixed'")
        if self.solver not in ("ceres", "scipy"):
            fail(self, "solver", "must be 'ceres' or 'scipy'")
        n_common = self.min_common_panoramas
        if n_common != "auto":
            check_number(self, "min_common_panoramas", low=1, integer=True)
        check_number(self, "auto_min_tracks", low=3, integer=True)
        check_number(self, "auto_lowest_n", low=1, integer=True)
        check_number(self, "num_panoramas", low=1, high=64, integer=True)
        if not isinstance(n_common, str) and n_common > self.num_panoramas:  # an integer, checked above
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
        check_number(self, "min_matches", low=8, integer=True)
        if not isinstance(self.pair_check, bool):
            fail(self, "pair_check", "must be a bool")
        if not isinstance(self.pano_tracks, bool):
            fail(self, "pano_tracks", "must be a bool")
        check_number(self, "pair_threshold_px", low=0.0, low_open=True)
        check_number(self, "pair_keep_px", low=0.0, low_open=True)
        check_number(self, "pair_max_rotation_deg", low=0.0, high=180.0)
        if not isinstance(self.use_prior_position, bool):
            fail(self, "use_prior_position", "must be a bool")
        check_number(self, "fallback_tukey_stages", low=0, high=10, integer=True)
        check_number(self, "fallback_tukey_initial_scale", low=1.0)
        check_number(self, "min_pano_inliers", low=1, integer=True)
        check_number(self, "min_inlier_ratio", low=0.0, high=1.0)
        if not isinstance(self.competing_pose, bool):
            fail(self, "competing_pose", "must be a bool")
        check_number(self, "competing_min_separation", low=0.0)
        check_number(self, "max_rms_reprojection_px", low=0.0, low_open=True)
        check_number(self, "num_threads", low=0, high=256, integer=True)
        check_number(self, "panorama_workers", low=0, high=256, integer=True)
        check_number(self, "seed", low=0, high=2**31 - 1, integer=True)
        for name in STAGE_OPTIONS:
            try:
                getattr(self, name).check()
            except ValueError as exc:
                raise ValueError(f"LocalizeOptions.{name}: {exc}") from None
        if self.sift.max_features < 16:
            fail(self, "sift", "must keep at least 16 features (max_features)")
        if self.bundle.min_inliers < 3:
            fail(self, "bundle", "must need at least 3 inliers (min_inliers)")
        set_per_frame = [("matching", "num_threads"), ("matching", "seed"), ("kvld", "num_threads"),
                         ("bundle", "seed"), ("bundle", "fix_panoramas"), ("bundle", "bearing_sigma_rad")]
        for name, key in set_per_frame:
            default = getattr(STAGE_OPTIONS[name][0](), key)
            if getattr(getattr(self, name), key) != default:
                fail(self, name, f"sets {key}, which localize_frame sets per frame (from "
                     f"{'method' if key == 'fix_panoramas' else 'bundle.pixel_sigma_px' if key == 'bearing_sigma_rad' else key})")

    def panorama_worker_count(self) -> int:
        """The threads that :attr:`panorama_workers` stands for (>= 1; 1: the panoramas one after another)."""
        if self.panorama_workers:
            return self.panorama_workers
        if self.num_threads:
            return self.num_threads
        return openmp_default_threads()

    def matching_options(self) -> _core.MatchOptions:
        """A copy of ``matching`` with this call's threads and seed."""
        return _replaced(self.matching, num_threads=self.num_threads, seed=self.seed)

    def kvld_options(self) -> _core.KvldOptions:
        """A copy of ``kvld`` with this call's threads."""
        return _replaced(self.kvld, num_threads=self.num_threads)

    def bundle_options(self, camera: _core.Camera) -> _core.BundleOptions:
        """A copy of ``bundle`` for a frame of ``camera``: the method, the seed and the bearing sigma set."""
        return _replaced(self.bundle, bearing_sigma_rad=self.bundle.pixel_sigma_px / camera.fx,
                         fix_panoramas=self.method == "fixed", seed=self.seed)


def _replaced(options, **values):
    out = copy.copy(options)
    for key, value in values.items():
        setattr(out, key, value)
    return out


MATCHING_FIELDS = ("num_panoramas", "search_radius_m", "heading_step_deg", "view_near_m", "view_margin_deg",
                   "view_hfov_deg", "max_view_off_axis_deg", "max_view_width_px", "view_focal_scale",
                   "heading_search_step_deg", "max_heading_sigma_deg", "sift", "matching", "kvld", "min_matches",
                   "pair_check", "pano_tracks", "pair_threshold_px", "pair_keep_px", "pair_max_rotation_deg",
                   "num_threads", "panorama_workers", "seed", "cache_views")


def openmp_default_threads() -> int:
    """The threads OpenMP's loops get by default: the first count in ``OMP_NUM_THREADS``, else the CPUs this
    process may run on."""
    first = os.environ.get("OMP_NUM_THREADS", "").split(",")[0].strip()
    if first.isdigit() and int(first) > 0:
        return int(first)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def check_real(owner: str, name: str, value, low: float, high: float, low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or \
            not math.isfinite(float(value)):
        raise ValueError(f"{owner}: {name} must be a finite number (got {value!r})")
    v = float(value)
    if v < low or v > high or (low_open and v == low):
        raise ValueError(f"{owner}: {name} must be in {'(' if low_open else '['}{low}, {high}] (got {value!r})")
    return v

