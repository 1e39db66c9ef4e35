"""Monocular visual odometry: FAST, KLT with a forward-backward check, Nister's 5-point RANSAC, recoverPose.

The RANSAC model, the essential matrix of one minimal sample, is then refined on
all its inliers: Levenberg-Marquardt on the Sampson distances in pixels, over the
rotation and the unit translation, re-selecting the inliers until they settle
(:func:`refine_relative_motion`). Corners are FAST corners above a low intensity
threshold, the strongest of each cell of a grid, so that low-contrast parts of the
image (asphalt, shaded walls) hold tracks too.

The scale of each step, which one camera cannot observe, comes from another
source: the norm of the AR (ARKit) translation between the two frames'
timestamps, interpolated (:func:`translation_norm_between`), as in the paper.

Convention:
    OpenCV camera axes (x right, y down, z forward). ``cam_b_from_cam_a``
    maps camera-a coordinates into camera b: ``p_b = R p_a + t``. A pose
    ``world_from_cam`` maps camera coordinates into the VO world, which is the
    first frame's camera frame. Quaternions are (w, x, y, z). Times in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from gsvloc import _core
from gsvloc._options import Options, check_number
from gsvloc.geometry import quat_wxyz_from_rotation, rotation_from_quat_wxyz, skew
from gsvloc.io import grey_image
from gsvloc.types import PoseSeries

VO_STATUSES = ("ok", "too_few_features", "too_few_tracks", "no_motion", "degenerate_geometry", "too_few_inliers",
               "no_scale")


@dataclass(frozen=True)
class VoOptions(Options):
    """Options of the visual odometry. Build from kwargs or :meth:`from_dict`.

    Convention:
        Pixels as the field names say.
    """

    max_corners: int = 2000  # FAST corners kept per detection (strongest, spread over a grid)
    # FAST intensity threshold: only a floor, since each grid cell keeps its strongest corners; low, so that
    # low-contrast cells hold corners too (the forward-backward check drops those that do not track)
    fast_threshold: int = 3
    grid: int = 8  # detection grid cells per side; each keeps max_corners / grid^2 corners
    min_tracks: int = 300  # re-detect when fewer tracks survive
    klt_window_px: int = 21  # KLT window side
    klt_levels: int = 3  # KLT pyramid levels
    max_fb_error_px: float = 1.0  # forward-backward disagreement of a kept track
    ransac_threshold_px: float = 1.0  # Sampson distance of an inlier, in RANSAC and in the refinement
    confidence: float = 0.999  # RANSAC confidence
    # rounds of least squares on all inliers, each re-selecting them (0: the RANSAC model as it is)
    max_refine_rounds: int = 10
    min_inliers: int = 20  # fewer essential-matrix inliers is a failed step
    min_flow_px: float = 0.5  # median track motion below this is "no_motion" (no baseline)

    def check(self) -> None:
        check_number(self, "max_corners", low=8, integer=True)
        check_number(self, "fast_threshold", low=1, high=255, integer=True)
        check_number(self, "grid", low=1, high=64, integer=True)
        check_number(self, "min_tracks", low=5, integer=True)
        check_number(self, "klt_window_px", low=3, high=101, integer=True)
        check_number(self, "klt_levels", low=0, high=8, integer=True)
        check_number(self, "max_fb_error_px", low=0.0, low_open=True)
        check_number(self, "ransac_threshold_px", low=0.0, low_open=True)
        check_number(self, "confidence", low=0.0, high=1.0, low_open=True, high_open=True)
        check_number(self, "max_refine_rounds", low=0, integer=True)
        check_number(self, "min_inliers", low=5, integer=True)
        check_number(self, "min_flow_px", low=0.0)


@dataclass(frozen=True)
class RelativeMotion:
    """The motion between two frames.

    Attributes:
        status: one of :data:`VO_STATUSES`; the motion is meaningful only when "ok".
        rotation: (3, 3) ``cam_b_from_cam_a`` rotation.
        translation_dir: (3,) unit translation of ``cam_b_from_cam_a`` (scale unknown).
        num_tracks: tracks that passed the forward-backward check.
        num_inliers: inliers of the (refined) motion that also passed recoverPose's cheirality test.
        median_flow_px: median track motion.
    """

    status: str
    rotation: np.ndarray
    translation_dir: np.ndarray
    num_tracks: int
    num_inliers: int
    median_flow_px: float

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def _grey(image: np.ndarray, fn: str, name: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.size == 0 or not (
            image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3, 4))):
        got = f"{image.dtype} with shape {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise ValueError(f"{fn}: {name} must be a non-empty HxW or HxWxC (C = 1, 3 or 4) uint8 image (got {got})")
    return grey_image(image)


def _options(options) -> VoOptions:
    return VoOptions.coerce(options, "vo")


def detect_corners(grey: np.ndarray, options: VoOptions, mask: np.ndarray | None = None) -> np.ndarray:
    """FAST corners, the strongest of each grid cell, as an (N, 2) float32 array."""
    detector = cv2.FastFeatureDetector.create(threshold=options.fast_threshold, nonmaxSuppression=True)
    keypoints = detector.detect(grey, mask)
    if not keypoints:
        return np.zeros((0, 2), np.float32)
    xy = np.array([k.pt for k in keypoints], np.float32)
    response = np.array([k.response for k in keypoints], np.float32)
    h, w = grey.shape
    cell = (np.minimum((xy[:, 1] * options.grid / h).astype(int), options.grid - 1) * options.grid
            + np.minimum((xy[:, 0] * options.grid / w).astype(int), options.grid - 1))
    per_cell = max(1, options.max_corners // (options.grid * options.grid))
    order = np.lexsort((-response, cell))
    cell_sorted = cell[order]
    rank = np.arange(len(order)) - np.searchsorted(cell_sorted, cell_sorted)
    return xy[order[rank < per_cell]]


def track(grey_a: np.ndarray, grey_b: np.ndarray, xy_a: np.ndarray, options: VoOptions
          ) -> tuple[np.ndarray, np.ndarray]:
    """KLT tracks of ``xy_a`` from a to b with a forward-backward check: (kept mask, xy_b)."""
    if len(xy_a) == 0:
        return np.zeros(0, bool), np.zeros((0, 2), np.float32)
    window = (options.klt_window_px, options.klt_window_px)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    p0 = xy_a.reshape(-1, 1, 2).astype(np.float32)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(grey_a, grey_b, p0, None, winSize=window, maxLevel=options.klt_levels,
                                          criteria=criteria)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(grey_b, grey_a, p1, None, winSize=window, maxLevel=options.klt_levels,
                                            criteria=criteria)
    fb = np.linalg.norm(back.reshape(-1, 2) - xy_a, axis=1)
    xy_b = p1.reshape(-1, 2)
    h, w = grey_b.shape
    inside = (xy_b[:, 0] >= 0) & (xy_b[:, 0] <= w - 1) & (xy_b[:, 1] >= 0) & (xy_b[:, 1] <= h - 1)
    kept = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb <= options.max_fb_error_px) & inside
    return kept, xy_b


def _rays(xy: np.ndarray, camera: _core.Camera) -> np.ndarray:
    """(N, 3) normalised homogeneous rays ``((x - cx) / fx, (y - cy) / fy, 1)`` of pixels."""
    return np.column_stack([(xy[:, 0] - camera.cx) / camera.fx, (xy[:, 1] - camera.cy) / camera.fy,
                            np.ones(len(xy))])


def _sampson(essential: np.ndarray, rays_a: np.ndarray, rays_b: np.ndarray, inv_focal: np.ndarray):
    """The epipolar residual ``rb^T E ra``, its Sampson denominator in pixels^-2, ``E ra`` and ``E^T rb``."""
    ea = rays_a @ essential.T
    eb = rays_b @ essential
    numerator = np.einsum("ij,ij->i", rays_b, ea)
    denominator = np.maximum(np.sum((ea[:, :2] * inv_focal) ** 2 + (eb[:, :2] * inv_focal) ** 2, axis=1), 1e-300)
    return numerator, denominator, ea, eb


def sampson_distance_px(rotation: np.ndarray, translation_dir: np.ndarray, xy_a: np.ndarray, xy_b: np.ndarray,
                        camera: _core.Camera) -> np.ndarray:
    """Signed Sampson distances, in pixels, of tracks to the epipolar geometry of a motion.

    Convention:
        ``rotation`` and ``translation_dir`` of ``cam_b_from_cam_a``; ``xy_a``, ``xy_b``
        (N, 2) pixels; the distance is the first-order distance of ``(xy_a, xy_b)``
        to the nearest pair that satisfies ``rb^T [t]x R ra = 0`` (as OpenCV's RANSAC
        scores essential matrices), with each axis scaled by its own focal length.
    """
    inv_focal = np.array([1.0 / camera.fx, 1.0 / camera.fy])
    numerator, denominator, _, _ = _sampson(skew(translation_dir) @ rotation, _rays(xy_a, camera),
                                            _rays(xy_b, camera), inv_focal)
    return numerator / np.sqrt(denominator)


def refine_relative_motion(rotation: np.ndarray, translation_dir: np.ndarray, xy_a: np.ndarray, xy_b: np.ndarray,
                           camera: _core.Camera, max_error_px: float = 1.0, max_rounds: int = 10
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refine a relative motion on all its inliers: least squares on the Sampson distances (C++).

    Each round selects the tracks within ``max_error_px`` of the current motion and
    minimises the sum of their squared Sampson distances (Levenberg-Marquardt over the
    rotation and the unit translation, 5 degrees of freedom, analytic Jacobians); rounds
    stop when the inliers no longer change. RANSAC's model comes from one minimal sample of 5 tracks:
    this is the step that makes every inlier count.

    Args:
        rotation, translation_dir: the starting ``cam_b_from_cam_a`` (e.g. RANSAC's).
        xy_a, xy_b: (N, 2) pixels of the tracks in images a and b.
        camera: the pinhole intrinsics.
        max_error_px: Sampson distance of an inlier, pixels.
        max_rounds: at most this many rounds (0: none).

    Returns:
        ``(rotation, translation_dir, inliers)``: the refined motion (a unit translation)
        and the (N,) bool mask of its inliers. The start comes back unchanged when it
        scores better than the refined motion (the truncated squared Sampson distances
        of all tracks, RANSAC's MSAC score), or has fewer than 5 inliers.

    Raises:
        ValueError: a rotation that is not 3x3, a translation that is not a non-zero
            3-vector, tracks that are not two (N, 2) arrays of the same N (all finite),
            a threshold that is not positive or a negative number of rounds.

    Convention:
        ``cam_b_from_cam_a``: ``p_b = R p_a + t``, OpenCV camera axes; pixels as
        :func:`sampson_distance_px` measures them; float64 results.
    """
    r = np.asarray(rotation, np.float64)
    t = np.asarray(translation_dir, np.float64)
    xy_a, xy_b = np.asarray(xy_a, np.float64), np.asarray(xy_b, np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f"refine_relative_motion: rotation must be a finite 3x3 matrix (got shape {r.shape})")
    if t.shape != (3,) or not np.all(np.isfinite(t)) or not np.linalg.norm(t) > 0:
        raise ValueError(f"refine_relative_motion: translation_dir must be a finite non-zero 3-vector (got {t!r})")
    if xy_a.ndim != 2 or xy_a.shape[1:] != (2,) or xy_b.shape != xy_a.shape or not (
            np.all(np.isfinite(xy_a)) and np.all(np.isfinite(xy_b))):
        raise ValueError(f"refine_relative_motion: xy_a and xy_b must be finite (N, 2) arrays of the same N "
                         f"(got {xy_a.shape} and {xy_b.shape})")
    if not max_error_px > 0 or int(max_rounds) != max_rounds or max_rounds < 0:
        raise ValueError(f"refine_relative_motion: max_error_px must be > 0 and max_rounds an integer >= 0 "
                         f"(got {max_error_px!r} and {max_rounds!r})")
    refined_r, refined_t, inliers = _core.refine_relative_motion(r, t, xy_a, xy_b, camera, float(max_error_px),
                                                                 int(max_rounds))
    return np.asarray(refined_r), np.asarray(refined_t), np.asarray(inliers, bool)


def motion_from_tracks(xy_a: np.ndarray, xy_b: np.ndarray, camera: _core.Camera, options: VoOptions
                       ) -> tuple[RelativeMotion, np.ndarray]:
    """Nister 5-point RANSAC (OpenCV), its refinement on all inliers and recoverPose: (motion, inlier mask).

    The inliers are those of the refined motion that recoverPose's cheirality test
    puts in front of both cameras, within 50 baselines.
    """
    eye, zero = np.eye(3), np.zeros(3)
    n = len(xy_a)
    flow = float(np.median(np.linalg.norm(xy_b - xy_a, axis=1))) if n else 0.0

    def result(status: str, r=eye, t=zero, inliers=0, mask=None):
        return RelativeMotion(status, r, t, n, inliers, flow), (np.zeros(n, bool) if mask is None else mask)

    if n < options.min_inliers:
        return result("too_few_tracks")
    if flow < options.min_flow_px:
        return result("no_motion")
    k = camera.K
    pa, pb = xy_a.astype(np.float64), xy_b.astype(np.float64)
    e, mask = cv2.findEssentialMat(pa, pb, k, cv2.RANSAC, options.confidence, options.ransac_threshold_px)
    if e is None or e.shape != (3, 3) or mask is None:
        return result("degenerate_geometry")
    count, r, t, pose_mask = cv2.recoverPose(e, pa, pb, k, mask=mask.copy())
    finite = np.all(np.isfinite(r)) and np.all(np.isfinite(t)) and np.linalg.norm(t) > 0
    if options.max_refine_rounds > 0 and count >= options.min_inliers and finite:
        r, t, refined = refine_relative_motion(r, t.reshape(3), pa, pb, camera, options.ransac_threshold_px,
                                               options.max_refine_rounds)
        # The refined essential matrix's pose in front of the cameras (recoverPose picks it among the four).
        count, r, t, pose_mask = cv2.recoverPose(skew(t) @ r, pa, pb, k,
                                                 mask=refined.astype(np.uint8).reshape(-1, 1))
    inlier = pose_mask.reshape(-1) > 0
    if count < options.min_inliers:
        return result("too_few_inliers", inliers=int(count), mask=inlier)
    t = t.reshape(3)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(t))) or np.linalg.norm(t) == 0:
        return result("degenerate_geometry")
    return result("ok", r, t / np.linalg.norm(t), int(count), inlier)


def relative_motion(image_a: np.ndarray, image_b: np.ndarray, camera: _core.Camera,
                    options: VoOptions | dict | None = None) -> RelativeMotion:
    """The camera motion from image a to image b.

    FAST corners in a, KLT tracks into b with a forward-backward check, Nister's
    5-point RANSAC essential matrix (OpenCV), its refinement on all inliers
    (:func:`refine_relative_motion`) and recoverPose's cheirality test.

    Args:
        image_a, image_b: uint8 images (grey, BGR or BGRA) of the camera's size.
        camera: the pinhole intrinsics (``gsvloc.Camera``); images are undistorted.
        options: :class:`VoOptions`, a dict of its fields, or None.

    Returns:
        A :class:`RelativeMotion`: ``rotation`` and ``translation_dir`` of
        ``cam_b_from_cam_a``; failures are a status.

    Raises:
        ValueError: images of the wrong type, shape or size.
    """
    options = _options(options)
    grey_a = _grey(image_a, "relative_motion", "image_a")
    grey_b = _grey(image_b, "relative_motion", "image_b")
    for name, g in (("image_a", grey_a), ("image_b", grey_b)):
        if g.shape != (camera.height, camera.width):
            raise ValueError(f"relative_motion: {name} is {g.shape[1]}x{g.shape[0]} but the camera is "
                             f"{camera.width}x{camera.height}")
    corners = detect_corners(grey_a, options)
    if len(corners) < options.min_inliers:
        return RelativeMotion("too_few_features", np.eye(3), np.zeros(3), 0, 0, 0.0)
    kept, xy_b = track(grey_a, grey_b, corners, options)
    return motion_from_tracks(corners[kept], xy_b[kept], camera, options)[0]


# ----------------------------------------------------------------------------- AR poses


def interpolate_poses(series: PoseSeries, t_s) -> tuple[np.ndarray, np.ndarray]:
    """Poses of a series at times ``t_s``: positions interpolated linearly, rotations by slerp.

    Args:
        series: timestamped ``world_from_sensor`` poses (strictly increasing ``t_s``).
        t_s: (N,) times within ``[series.t_s[0], series.t_s[-1]]``.

    Returns:
        ``(position_m (N, 3), quat_wxyz (N, 4))``.

    Raises:
        ValueError: a time outside the series, NaN, or a series of fewer than 2 poses.
    """
    t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
    if len(series.t_s) < 2:
        raise ValueError(f"interpolate_poses: the series needs at least 2 poses (got {len(series.t_s)})")
    if not np.all(np.isfinite(t)) or t.min(initial=series.t_s[0]) < series.t_s[0] or \
            t.max(initial=series.t_s[-1]) > series.t_s[-1]:
        raise ValueError(f"interpolate_poses: times must be finite and within [{series.t_s[0]}, {series.t_s[-1]}] "
                         f"(got [{t.min(initial=np.nan)}, {t.max(initial=np.nan)}])")
    i = np.clip(np.searchsorted(series.t_s, t, side="right") - 1, 0, len(series.t_s) - 2)
    t0, t1 = series.t_s[i], series.t_s[i + 1]
    u = ((t - t0) / (t1 - t0))[:, None]
    position = series.position_m[i] * (1 - u) + series.position_m[i + 1] * u
    q0, q1 = series.quat_wxyz[i], series.quat_wxyz[i + 1]
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # the shorter arc
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-8
    sin = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1 - u, np.sin((1 - u) * theta) / sin)
    w1 = np.where(small, u, np.sin(u * theta) / sin)
    quat = w0 * q0 + w1 * q1
    return position, quat / np.linalg.norm(quat, axis=1, keepdims=True)


def translation_norm_between(series: PoseSeries, t0_s: float, t1_s: float) -> float:
    """The norm of the series' translation between two times (interpolated): a VO step's scale, metres."""
    position, _ = interpolate_poses(series, [t0_s, t1_s])
    return float(np.linalg.norm(position[1] - position[0]))


# ----------------------------------------------------------------------------- sequences


@dataclass(frozen=True)
class VoStep:
    """One frame of :class:`VisualOdometry`.

    Attributes:
        t_s: the frame's time.
        status: the step's status (the first frame is "ok" at the identity).
        world_from_cam: (3, 3) rotation and ``center_m`` (3,) position of the camera
            in the VO world (the first camera frame), metres when a scale was given.
        motion: the :class:`RelativeMotion` from the previous frame (None for the first).
        scale_m: the step's translation norm used (NaN without a scale source).
    """

    t_s: float
    status: str
    world_from_cam: np.ndarray
    center_m: np.ndarray
    motion: RelativeMotion | None
    scale_m: float

    def quat_wxyz(self) -> np.ndarray:
        return quat_wxyz_from_rotation(self.world_from_cam)


class VisualOdometry:
    """Frame-to-frame monocular VO that accumulates poses.

    Tracks persist across frames and are re-detected (FAST, away from existing
    tracks) when fewer than ``min_tracks`` survive. A failed step keeps the last
    pose (and says so in its status); the next step restarts from the new frame.

    Args:
        camera: the pinhole intrinsics.
        scale: a :class:`~gsvloc.types.PoseSeries` (AR poses) whose translation norm
            between two frames' times scales the step, or None (unit steps, status
            "no_scale" where the AR series does not cover a step).
        options: :class:`VoOptions`, a dict, or None.
    """

    def __init__(self, camera: _core.Camera, scale: PoseSeries | None = None,
                 options: VoOptions | dict | None = None) -> None:
        if not isinstance(camera, _core.Camera):
            raise TypeError(f"VisualOdometry: camera must be a gsvloc.Camera (got {type(camera).__name__})")
        if scale is not None and not isinstance(scale, PoseSeries):
            raise TypeError(f"VisualOdometry: scale must be a PoseSeries or None (got {type(scale).__name__})")
        self.camera = camera
        self.scale = scale
        self.options = _options(options)
        self._grey: np.ndarray | None = None
        self._xy = np.zeros((0, 2), np.float32)
        self._t: float | None = None
        self._rotation = np.eye(3)
        self._center = np.zeros(3)

    def add(self, image: np.ndarray, t_s: float) -> VoStep:
        """Process the next frame (``t_s`` strictly increasing) and return its pose."""
        grey = _grey(image, "VisualOdometry.add", "image")
        if grey.shape != (self.camera.height, self.camera.width):
            raise ValueError(f"VisualOdometry.add: image is {grey.shape[1]}x{grey.shape[0]} but the camera is "
                             f"{self.camera.width}x{self.camera.height}")
        if not math.isfinite(t_s) or (self._t is not None and t_s <= self._t):
            raise ValueError(f"VisualOdometry.add: t_s must be finite and increase (got {t_s} after {self._t})")
        if self._grey is None or self._t is None:  # the first frame (both are set together)
            self._start(grey, t_s)
            return VoStep(t_s, "ok", self._rotation.copy(), self._center.copy(), None, math.nan)
        options = self.options
        kept, xy_b = track(self._grey, grey, self._xy, options)
        motion, inliers = motion_from_tracks(self._xy[kept], xy_b[kept], self.camera, options)
        status, scale = motion.status, math.nan
        if motion.ok:
            if self.scale is not None:
                try:
                    scale = translation_norm_between(self.scale, self._t, t_s)
                except ValueError:
                    status = "no_scale"
            if status == "ok":
                step = 1.0 if math.isnan(scale) else scale
                # world_from_cam_b = world_from_cam_a * cam_a_from_cam_b
                self._center = self._center + self._rotation @ (-motion.rotation.T @ (motion.translation_dir * step))
                self._rotation = self._rotation @ motion.rotation.T
        survivors = xy_b[kept][inliers] if motion.ok else xy_b[kept]
        self._grey, self._t, self._xy = grey, t_s, survivors.astype(np.float32)
        if len(self._xy) < options.min_tracks:
            self._redetect(grey)
        return VoStep(t_s, status, self._rotation.copy(), self._center.copy(), motion, scale)

    def _start(self, grey: np.ndarray, t_s: float) -> None:
        self._grey, self._t = grey, t_s
        self._xy = detect_corners(grey, self.options)

    def _redetect(self, grey: np.ndarray) -> None:
        """Add corners of ``grey`` (the latest frame) away from the tracked points."""
        mask = np.full(grey.shape, 255, np.uint8)
        for x, y in self._xy.astype(int):
            cv2.circle(mask, (int(x), int(y)), 8, 0, -1)
        fresh = detect_corners(grey, self.options, mask)
        self._xy = np.concatenate([self._xy, fresh]).astype(np.float32)


def poses_from_steps(steps: list[VoStep], frame: str = "vo") -> PoseSeries:
    """The accumulated poses of VO steps as a :class:`~gsvloc.types.PoseSeries`."""
    return PoseSeries(np.array([s.t_s for s in steps]), np.array([s.center_m for s in steps]),
                      np.array([s.quat_wxyz() for s in steps]), frame=frame)


__all__ = ["RelativeMotion", "VO_STATUSES", "VisualOdometry", "VoOptions", "VoStep", "detect_corners",
           "interpolate_poses", "motion_from_tracks", "poses_from_steps", "refine_relative_motion",
           "relative_motion", "rotation_from_quat_wxyz", "sampson_distance_px", "track",
           "translation_norm_between"]
