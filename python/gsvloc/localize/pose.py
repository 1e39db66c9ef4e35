"""The pose of a frame from its tracks: n per frame, the two strategies' solves and the acceptance tests."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from gsvloc import _core
from gsvloc.localize.matching import Tracks
from gsvloc.localize.options import LocalizeOptions
from gsvloc.localize.result import FrameResult, failed_result, virtual_cam_angles


def _track_counts(m: Tracks) -> np.ndarray:
    """For each n = 1, 2, ...: how many tracks are matched in at least n panoramas (index n - 1)."""
    if len(m.obs_frame) == 0:
        return np.zeros(0, np.int64)
    _, per_track = np.unique(m.obs_frame, return_counts=True)
    return np.array([int(np.sum(per_track >= n)) for n in range(1, int(per_track.max()) + 1)])


def solve(m: Tracks, options: LocalizeOptions) -> FrameResult:
    """One variant's geometry on the shared matches, with n fixed or chosen per frame ("auto")."""
    n_common = options.min_common_panoramas
    if n_common != "auto":  # an integer (LocalizeOptions.check)
        return _solve_n(m, options, max(int(n_common), 2 if options.method == "fixed" else 1))
    lowest = max(options.auto_lowest_n, 2 if options.method == "fixed" else 1)
    counts = _track_counts(m)
    need = max(options.auto_min_tracks, options.bundle.min_inliers)
    enough = [n for n in range(lowest, len(counts) + 1) if counts[n - 1] >= need]
    if not enough:
        n = max(lowest, min(len(counts), 2))
        return _solve_n(m, options, n, f" (no n has {need} tracks; matched in >= 1, 2, ... panoramas: "
                        f"{', '.join(str(c) for c in counts) or 'none'})")
    result = _solve_n(m, options, max(enough))
    for n in range(max(enough) - 1, lowest - 1, -1):
        if result.ok:
            break
        result = _solve_n(m, options, n)
    return result


def _solve_n(m: Tracks, options: LocalizeOptions, n_min: int, note: str = "", compete: bool = True) -> FrameResult:
    """One variant's tracks (those matched in at least ``n_min`` panoramas) and geometry.

    With ``compete`` (and ``options.competing_pose``), a pose is followed by the search
    for a second one among its outlier tracks (:func:`_with_competitor`).
    """
    camera, near, frame_features = m.camera, m.nearby, m.frame_features
    prior, origin, radius = near.prior, near.origin, near.radius_m
    pano_centers, pano_rotations = near.centers_enu, near.rotations
    uses = list(m.uses)  # each variant fills in its own track and inlier counts
    timings = dict(m.timings)
    t_start, known_alt = m.t_start, near.known_alt

    def failed(status: str, message: str, origin=None, uses=(), num_tracks=0) -> FrameResult:
        return failed_result(options, timings, t_start, status, message, origin, uses, num_tracks, n_min)

    obs_frame, obs_pano, obs_bearing = m.obs_frame, m.obs_pano, m.obs_bearing
    frame_ids, obs_track = np.unique(obs_frame, return_inverse=True)
    counts = np.bincount(obs_track, minlength=len(frame_ids))
    keep_track = counts >= n_min
    keep_obs = keep_track[obs_track]
    new_index = np.cumsum(keep_track) - 1
    frame_ids = frame_ids[keep_track]
    obs_track = new_index[obs_track[keep_obs]]
    obs_pano, obs_bearing = obs_pano[keep_obs], obs_bearing[keep_obs]
    uses = [dataclasses.replace(u, num_tracks=int(np.sum(obs_pano == p))) for p, u in enumerate(uses)]
    if len(frame_ids) < options.bundle.min_inliers:
        return failed("too_few_tracks", f"{len(frame_ids)} tracks are matched in at least {n_min} panoramas "
                      f"(need {options.bundle.min_inliers}){note}", origin, uses, len(frame_ids))

    # 5. Geometry.
    t0 = time.perf_counter()
    pixels = frame_features.xy[frame_ids].astype(np.float64)
    prior_center = np.zeros(3)
    prior_sigma = prior.position_sigma_m if options.use_prior_position else 0.0
    bundle = _core.LocalBundle(camera, pano_centers, pano_rotations, pixels, obs_track, obs_pano, obs_bearing,
                               prior_center, prior_sigma)
    bundle_options = options.bundle_options(camera)
    fixed = options.method == "fixed"
    init = bundle.initialize_from_panoramas(bundle_options) if fixed else bundle.initialize(bundle_options)
    if init.status != "ok":
        timings["geometry"] = (time.perf_counter() - t0) * 1e3
        return failed(init.status, f"{options.method} initialisation: {init.status}", origin, uses,
                      len(frame_ids))
    # A direct robust solve first; where it gives no pose, graduated robustness (Tukey's c shrinking from
    # fallback_tukey_initial_scale * c), which pulls in a start that is several sigmas off.
    attempts = [(bundle_options.num_stages, bundle_options.initial_scale)]
    if options.fallback_tukey_stages > 0 and options.solver == "ceres":  # SciPy: the same single solve, compared
        attempts.append((options.fallback_tukey_stages, options.fallback_tukey_initial_scale))
    for stages, scale in attempts:
        bundle_options.num_stages, bundle_options.initial_scale = stages, scale
        solved, failure = _attempt(m, options, bundle, init, bundle_options, n_min, pixels, obs_track, obs_pano,
                                   obs_bearing, prior_center, prior_sigma)
        if failure is None:
            break
    timings["geometry"] = (time.perf_counter() - t0) * 1e3
    solved_ok = solved is not None and solved.status == "ok"
    uses = [dataclasses.replace(u, num_inliers=int(solved.pano_inliers[p]) if solved_ok else 0)
            for p, u in enumerate(uses)]
    if failure is not None:
        return failed(*failure, origin, uses, len(frame_ids))
    center = solved.center_enu
    nearest = float(np.min(np.linalg.norm(pano_centers[:, :2] - center[:2], axis=1)))
    if nearest > options.search_radius_m or np.linalg.norm(center[:2]) > radius + 3 * prior.position_sigma_m:
        return failed("implausible_solution", f"the solution lies {nearest:.1f} m from the nearest panorama",
                      origin, uses, len(frame_ids))

    # 6. To WGS-84.
    lat, lon, alt = origin.to_geodetic(center)
    heading_deg, pitch_deg, roll_deg = virtual_cam_angles(solved.enu_from_cam)
    timings["total"] = (time.perf_counter() - t_start) * 1e3
    result = FrameResult(
        status="ok", message="", lat_deg=float(lat), lon_deg=float(lon),
        alt_m=float(alt) if known_alt else math.nan, heading_deg=heading_deg, pitch_deg=pitch_deg,
        roll_deg=roll_deg, center_enu=center.copy(), enu_from_cam=solved.enu_from_cam.copy(),
        position_covariance=solved.center_covariance.copy(), enu_origin=origin, method=options.method,
        min_common_panoramas=n_min, panoramas=tuple(uses), num_tracks=len(frame_ids),
        num_inliers=int(solved.num_inliers), rms_reprojection_px=float(solved.rms_reprojection_px),
        timings_ms=dict(timings), pano_center_sensitivity=_sensitivity(solved, len(uses)),
        variance_factor=float(getattr(solved, "variance_factor", math.nan)))
    if not (compete and options.competing_pose):
        return result
    return _with_competitor(m, options, n_min, result, frame_ids[~np.asarray(solved.inlier, bool)])


def _sensitivity(solved, num_panoramas: int) -> np.ndarray:
    """The solve's (P, 3, 3) ``pano_center_sensitivity`` when it has a finite one for every panorama, else (0, 3, 3)."""
    j = np.asarray(getattr(solved, "pano_center_sensitivity", np.zeros((0, 3, 3))), np.float64)
    if j.shape != (num_panoramas, 3, 3) or not np.all(np.isfinite(j)):
        return np.zeros((0, 3, 3))
    return j.copy()


def _with_competitor(m: Tracks, options: LocalizeOptions, n_min: int, result: FrameResult,
                     outliers: np.ndarray) -> FrameResult:
    """``result`` with the second pose that its outlier tracks support, when there is one.

    Repeated facades give two sets of matches that each agree on a pose, one bay
    apart along the street. The outlier tracks (frame features ``outliers``) are
    solved on their own, with the same n and checks. When their pose has more
    inliers, the first solve ended in the weaker minimum and theirs is the result.
    The other pose competes when it is farther than ``options.competing_min_separation``
    sigmas of the two covariances together: it is then the result's
    ``competing_center_enu``, and the message says so.
    """
    if len(outliers) < options.bundle.min_inliers:
        return result
    t0 = time.perf_counter()
    keep = np.isin(m.obs_frame, outliers)
    rest = dataclasses.replace(m, obs_frame=m.obs_frame[keep], obs_pano=m.obs_pano[keep],
                               obs_bearing=m.obs_bearing[keep])
    other = _solve_n(rest, options, n_min, compete=False)
    spent = (time.perf_counter() - t0) * 1e3
    timings = {**result.timings_ms, "geometry": result.timings_ms.get("geometry", 0.0) + spent,
               "total": result.timings_ms.get("total", 0.0) + spent}
    if not other.ok:
        return dataclasses.replace(result, timings_ms=timings)
    first, second = (result, other) if result.num_inliers >= other.num_inliers else (other, result)
    first = dataclasses.replace(first, num_tracks=result.num_tracks, timings_ms=timings)  # every track of this n
    d = second.center_enu - first.center_enu
    with np.errstate(invalid="ignore"):
        c = result.position_covariance + other.position_covariance
    try:
        separation = float(np.sqrt(d @ np.linalg.solve(c, d)))
    except np.linalg.LinAlgError:
        separation = math.inf
    if not separation > options.competing_min_separation:  # the same pose (NaN: no covariance to tell)
        return first
    message = (f"ambiguous: a second pose {float(np.linalg.norm(d)):.2f} m away holds {second.num_inliers} "
               f"inliers (this one {first.num_inliers})")
    return dataclasses.replace(first, message=message, competing_center_enu=second.center_enu.copy(),
                               competing_num_inliers=int(second.num_inliers))


def _attempt(m: Tracks, options: LocalizeOptions, bundle, init, bundle_options, n_min: int, pixels, obs_track,
             obs_pano, obs_bearing, prior_center, prior_sigma) -> tuple[Any, tuple[str, str] | None]:
    """One solve of a variant's geometry and its checks: (solution, None) or (solution, (status, message))."""
    camera, pano_centers, pano_rotations = m.camera, m.nearby.centers_enu, m.nearby.rotations
    if options.solver == "scipy":
        from gsvloc.baseline import BundleProblem, solve_pose_scipy

        problem = BundleProblem(camera, pano_centers, pano_rotations, pixels, obs_track, obs_pano, obs_bearing,
                                prior_center, prior_sigma)
        solved = solve_pose_scipy(problem, init, bundle_options)
    else:
        solved = bundle.solve_from(init, bundle_options)
    if solved.status != "ok":
        return solved, (solved.status, f"local bundle: {solved.status} ({solved.num_inliers} inliers)")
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
        if sigma > options.bundle.max_position_sigma_m:
            return solved, ("degenerate_geometry", f"the data does not pin the position down: its largest "
                            f"horizontal 1-sigma is {sigma:.1f} m (at most {options.bundle.max_position_sigma_m:g} m)")
    return solved, None

