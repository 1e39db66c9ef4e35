"""The inputs of :func:`gsvloc.localize_frame`: its prior, panoramas given in memory, and its options."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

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


MATCHING_FIELDS = ("num_panoramas", "search_radius_m", "heading_step_deg", "view_near_m", "view_margin_deg",
                   "view_hfov_deg", "max_view_off_axis_deg", "max_view_width_px", "view_focal_scale",
                   "heading_search_step_deg", "max_heading_sigma_deg", "max_features", "root_sift", "ratio",
                   "cross_check", "kvld", "min_matches", "pair_check", "pair_threshold_px", "pair_keep_px",
                   "pair_max_rotation_deg", "num_threads", "seed",
                   "cache_views")


def check_real(owner: str, name: str, value, low: float, high: float, low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or \
            not math.isfinite(float(value)):
        raise ValueError(f"{owner}: {name} must be a finite number (got {value!r})")
    v = float(value)
    if v < low or v > high or (low_open and v == low):
        raise ValueError(f"{owner}: {name} must be in {'(' if low_open else '['}{low}, {high}] (got {value!r})")
    return v

