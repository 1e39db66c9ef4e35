"""What :func:`gsvloc.localize_frame` returns: a :class:`FrameResult` per frame."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from gsvloc import _core
from gsvloc.geo import LocalFrame, wrap_deg

STATUSES = ("ok", "no_panorama_in_range", "too_few_matches", "too_few_tracks", "initialization_failed",
            "degenerate_geometry", "solver_failed", "too_few_inliers", "implausible_solution")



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



def failed_result(options, timings: dict[str, float], t_start: float, status: str, message: str,
                  origin: LocalFrame | None = None, uses=(), num_tracks: int = 0, n: int | None = None) -> FrameResult:
    """A FrameResult without a pose (its "total" timing is the time since ``t_start``)."""
    if n is None:
        n = options.min_common_panoramas if options.min_common_panoramas != "auto" else 0
    return FrameResult(
        status=status, message=message, lat_deg=math.nan, lon_deg=math.nan, alt_m=math.nan, heading_deg=math.nan,
        pitch_deg=math.nan, roll_deg=math.nan, center_enu=np.full(3, np.nan), enu_from_cam=np.full((3, 3), np.nan),
        position_covariance=np.full((3, 3), np.nan), enu_origin=origin, method=options.method,
        min_common_panoramas=n, panoramas=tuple(uses), num_tracks=num_tracks, num_inliers=0,
        rms_reprojection_px=math.nan, timings_ms={**timings, "total": (time.perf_counter() - t_start) * 1e3})
