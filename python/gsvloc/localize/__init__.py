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
     inliers and its horizontal 1-sigma is at most ``bundle.max_position_sigma_m``.

6. the camera centre converted from the local ENU frame to WGS-84.

Steps 2 and 3 run for several panoramas at once, in ``LocalizeOptions.panorama_workers``
threads (by default as many as ``num_threads`` stands for), with the frame's SIFT
beside the first views, and each panorama's native calls on one thread; the caches
(in memory and the store's) are read and written in the calling thread. The result
is the same as with one panorama after another (``panorama_workers=1``), bit for bit.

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

import dataclasses
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from gsvloc import _core
from gsvloc.io import InputError, grey_image
from gsvloc.localize.matching import FrameFeatures, ViewMatcher, build_tracks, frame_digest, match_panoramas
from gsvloc.localize.options import MATCHING_FIELDS, LocalizeOptions, Panorama, PanoramaLike, Prior
from gsvloc.localize.pose import solve
from gsvloc.localize.result import STATUSES, FrameResult, PanoramaUse, failed_result, virtual_cam_angles, with_skipped
from gsvloc.localize.views import (PanoramaSource, clear_view_cache, find_panoramas, frame_view_keys, view_camera,
                                   view_counts, view_window)

if TYPE_CHECKING:
    from gsvloc.store import PanoramaStore

__all__ = ["MATCHING_FIELDS", "STATUSES", "FrameFeatures", "FrameResult", "LocalizeOptions", "Panorama", "PanoramaLike",
           "PanoramaUse", "Prior", "clear_view_cache", "extract_frame_features", "frame_view_keys", "localize_frame",
           "localize_frame_variants", "view_camera", "view_counts", "view_window", "virtual_cam_angles"]


def extract_frame_features(frame: np.ndarray, camera: _core.Camera,
                           options: LocalizeOptions | Mapping[str, Any] | None = None) -> FrameFeatures:
    """The frame's SIFT features and K-VLD pyramid, as :func:`localize_frame` extracts them.

    Pass them to :func:`localize_frame` as ``features`` to have them extracted
    elsewhere, e.g. on a thread ahead of the call (:func:`gsvloc.localize_sequence`
    does so). The result is then the same bit for bit; ``timings_ms["frame_features"]``
    is the extraction's time, wherever it ran.

    Args:
        frame, camera, options: as :func:`localize_frame` (``options.sift`` and
            ``options.num_threads`` are used).

    Raises:
        ValueError, TypeError: as :func:`localize_frame` for the frame, camera or options.
    """
    if not isinstance(camera, _core.Camera):
        raise TypeError(f"extract_frame_features: camera must be a gsvloc.Camera (got {type(camera).__name__})")
    return FrameFeatures.extract(_check_frame(frame, camera), LocalizeOptions.coerce(options, "extract_frame_features"))


def localize_frame(frame: np.ndarray, panoramas: PanoramaStore | Sequence[PanoramaLike], camera: _core.Camera,
                   prior: Prior | None = None,
                   options: LocalizeOptions | Mapping[str, Any] | None = None, *,
                   features: FrameFeatures | None = None) -> FrameResult:
    """Localize one phone frame against the panoramas near its prior.

    Args:
        frame: the phone image, HxW or HxWxC (BGR/BGRA) uint8, of the camera's size.
        panoramas: a :class:`gsvloc.PanoramaStore` (queried near the prior) or a
            sequence of panoramas with metadata (:class:`Panorama`,
            :class:`gsvloc.StoredPanorama`, ...: see :class:`PanoramaLike`).
        camera: the phone camera's intrinsics (``gsvloc.Camera``).
        prior: the EKF's estimate or a GPS fix. Without one (lists only) the frame
            is localized near the panoramas given, with the heading searched.
        options: :class:`LocalizeOptions`, a dict of its fields, or None.
        features: this frame's :func:`extract_frame_features` under these
            options' SIFT, or None to extract them here.

    Returns:
        A :class:`FrameResult`; ``status`` says whether it holds a pose.

    Raises:
        ValueError: a malformed frame, camera, prior or option value; ``features``
            of another frame or other SIFT options.
        TypeError: arguments of the wrong type, an unknown option.

    Convention:
        See the module docstring.
    """
    return localize_frame_variants(frame, panoramas, camera, prior, [options], features=features)[0]




def localize_frame_variants(frame: np.ndarray, panoramas: PanoramaStore | Sequence[PanoramaLike],
                            camera: _core.Camera, prior: Prior | None,
                            variants: Sequence[LocalizeOptions | Mapping[str, Any] | None], *,
                            features: FrameFeatures | None = None) -> list[FrameResult]:
    """:func:`localize_frame` under several geometry options, with one matching stage.

    The panoramas, views, frame features, FLANN matches and K-VLD are computed once;
    each variant then selects its tracks (``min_common_panoramas``) and solves its own
    geometry (``method``, ``solver``, bounds, priors, ...). This is how the paper's
    Table II compares strategies on the same matches.

    Args:
        frame, panoramas, camera, prior, features: as :func:`localize_frame`.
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
    grey, all_options, source = _check_arguments(frame, panoramas, camera, prior, variants)
    options = all_options[0]  # the matching stage's
    if features is not None:
        _check_features(features, grey, options)

    def failed(status: str, message: str, origin=None, uses=()) -> list[FrameResult]:
        return [failed_result(o, timings, t_start, status, message, origin, uses) for o in all_options]

    # 1. Panoramas near the prior.
    t0 = time.perf_counter()
    if prior is None and not source.items:
        return failed("no_panorama_in_range", "no panoramas were given")
    try:
        nearby = find_panoramas(source, prior, options)
    except InputError as exc:  # a gsvloc.store.StoreError: locked beyond its busy timeout, or damaged
        if source.store is None:
            raise
        return failed("store_unavailable", str(exc))
    timings["panoramas"] = (time.perf_counter() - t0) * 1e3
    if not nearby.panoramas:
        note = (f" with a heading ({nearby.num_headingless} without one: estimate their headings with "
                "gsvloc.estimate_pano_headings or PanoramaStore.estimate_headings)") if nearby.num_headingless else ""
        return failed("no_panorama_in_range", f"no panorama within {nearby.radius_m:g} m of the prior{note}")

    # 2-3. The frame's features; each panorama's view, matched and filtered. With several panorama workers the
    # frame's features are extracted in the pool while the first views are rendered, and checked afterwards.
    def too_few_features(features: FrameFeatures) -> list[FrameResult] | None:
        timings["frame_features"] = features.extract_ms
        count = len(features.features)
        return None if count >= options.min_matches else failed(
            "too_few_matches", f"the frame has only {count} features (need {options.min_matches})", nearby.origin)

    workers = options.panorama_worker_count()
    pool = ThreadPoolExecutor(workers, thread_name_prefix="gsvloc-panorama") if workers > 1 else None
    try:
        frame_features: FrameFeatures | Future[FrameFeatures]
        if pool is None or features is not None:
            frame_features = features if features is not None else FrameFeatures.extract(grey, options)
            if (failure := too_few_features(frame_features)) is not None:
                return failure
        else:
            frame_features = pool.submit(FrameFeatures.extract, grey, dataclasses.replace(options, num_threads=1))
        matcher = ViewMatcher(source, camera, frame_features, options, timings, pool)
        matched = match_panoramas(matcher, nearby, options)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    if pool is not None and features is None and (failure := too_few_features(matcher.frame)) is not None:
        return failure

    # 4. Tracks.
    tracks = build_tracks(matched, nearby, matcher, options, t_start)
    if len(tracks.obs_frame) == 0:
        found = ", ".join(f"{u.num_matches}/{u.num_kvld}" for u in tracks.uses)
        return [with_skipped(r, matcher.unreadable) for r in failed(
            "too_few_matches", f"no panorama kept {options.min_matches} or more matches after K-VLD "
            f"(ratio-test/K-VLD matches per panorama: {found})", nearby.origin, tracks.uses)]

    # 5-6. Each variant's pose, in WGS-84; every result names the panoramas skipped.
    return [with_skipped(solve(tracks, o), matcher.unreadable) for o in all_options]


def _check_arguments(frame, panoramas, camera, prior, variants) -> tuple[np.ndarray, list[LocalizeOptions],
                                                                         PanoramaSource]:
    """The grey frame, every variant's options and the panoramas' source; raises on bad arguments."""
    if not isinstance(camera, _core.Camera):
        raise TypeError(f"localize_frame: camera must be a gsvloc.Camera (got {type(camera).__name__})")
    grey = _check_frame(frame, camera)
    all_options = [LocalizeOptions.coerce(v, "localize_frame") for v in variants]
    if not all_options:
        raise ValueError("localize_frame_variants: variants must hold at least one set of options")
    first = _matching_values(all_options[0])
    for other in all_options[1:]:
        values = _matching_values(other)
        differ = [key for key, value in first.items() if values[key] != value]
        if differ:
            raise ValueError(f"localize_frame_variants: variants must agree on the matching options (they differ "
                             f"in {', '.join(differ)})")
    if prior is not None and not isinstance(prior, Prior):
        raise TypeError(f"localize_frame: prior must be a gsvloc.Prior or None (got {type(prior).__name__})")
    source = PanoramaSource(panoramas)
    if prior is None and source.store is not None:
        raise ValueError("localize_frame: a PanoramaStore needs a prior to search near")
    return grey, all_options, source


def _check_features(features, grey: np.ndarray, options: LocalizeOptions) -> None:
    """Raise unless ``features`` are this frame's, extracted with these SIFT options."""
    if not isinstance(features, FrameFeatures):
        raise TypeError(f"localize_frame: features must come from gsvloc.localize.extract_frame_features or be None "
                        f"(got {type(features).__name__})")
    if features.digest != frame_digest(grey):
        raise ValueError("localize_frame: features were extracted from another frame")
    if features.sift != options.sift.to_dict():
        differ = sorted(k for k, v in options.sift.to_dict().items() if features.sift.get(k) != v)
        raise ValueError(f"localize_frame: features were extracted with other SIFT options (they differ in "
                         f"{', '.join(differ)})")


def _matching_values(options: LocalizeOptions) -> dict[str, Any]:
    """The :data:`MATCHING_FIELDS` of ``options``, a nested stage's fields as ``"sift.max_features"``."""
    values: dict[str, Any] = {}
    for name in MATCHING_FIELDS:
        value = getattr(options, name)
        nested = value.to_dict() if hasattr(value, "to_dict") else None
        values.update({f"{name}.{k}": v for k, v in nested.items()} if nested is not None else {name: value})
    return values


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

