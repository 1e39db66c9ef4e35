"""The local bundle adjustment in SciPy: the baseline that gsvloc._core.LocalBundle is checked against.

The same objective as the Ceres solve of ``gsvloc._core.LocalBundle`` (cpp/src/local_bundle.cc),
written the way a Python user would write it: vectorised NumPy residuals and
``scipy.optimize.least_squares`` (method "trf" with the panoramas' box bounds and
finite-difference Jacobians, grouped by the block sparsity unless that is switched off).
It exists for tests/test_baseline.py and bench/bench_bundle.py; use LocalBundle in real
work. Nothing in gsvloc imports this module; it needs SciPy (the "test" extra).

Convention:
    World is local ENU (x east, y north, z up), metres. Phone camera in OpenCV axes
    (x right, y down, z forward); rotations are (3, 3) matrices named ``a_from_b``.
    A panorama's change from its metadata is the 6-vector [r (3), dc (3)]:
    enu_from_pano = Exp(r) @ enu_from_pano_meta, centre = centre_meta + dc, with r an
    ENU rotation vector in radians (its up component is minus the heading change).
    Bearings are unit directions in a panorama's own frame (centre column north,
    row 0 zenith). Arrays are float64; pixels (M, 2), observations (K,) and (K, 3).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.sparse

from gsvloc import _core
from gsvloc.geometry import exp_so3, nearest_rotation

_MIN_DEPTH_FLOOR_M = 1e-3  # SolveLocalBundle drops points nearer than max(min_depth_m, this).
_MIN_PROJECTION_DEPTH_M = 1e-6  # PhonePixelCost fails (a rejected step) at or below this depth.


# ---------------------------------------------------------------------------
# Problem and validation
# ---------------------------------------------------------------------------


def _float_array(value, fn: str, name: str, shape: tuple, what: str) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (-1 matches any length)."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{fn}: {name} must be {what} (got {type(value).__name__})") from None
    if a.ndim != len(shape) or any(s not in (-1, n) for s, n in zip(shape, a.shape)):
        raise ValueError(f"{fn}: {name} must be {what} (got shape {a.shape})")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{fn}: {name} is not finite")
    return a


def _rotations(value, fn: str, name: str, shape: tuple, what: str) -> np.ndarray:
    """``value`` as float64 rotation matrices (orthonormal to 1e-6, determinant +1)."""
    r = _float_array(value, fn, name, shape, what)
    stack = r.reshape(-1, 3, 3)
    gram = np.einsum("nji,njk->nik", stack, stack)
    bad = np.flatnonzero((np.abs(gram - np.eye(3)).max(axis=(1, 2)) > 1e-6) | (np.linalg.det(stack) < 0.0))
    if bad.size:
        where = f"{name}[{bad[0]}]" if r.ndim == 3 else name
        raise ValueError(f"{fn}: {where} must be a rotation matrix")
    return r


@dataclass(frozen=True, eq=False)
class BundleProblem:
    """One phone frame's local bundle: the arguments of gsvloc._core.LocalBundle, validated.

    Args:
        camera: the phone camera (gsvloc.Camera).
        pano_centers_enu: (P, 3) panorama centres from the metadata, ENU metres.
        enu_from_pano: (P, 3, 3) panorama rotations from the metadata.
        pixels: (M, 2) phone-frame pixel of each track (OpenCV pixel coordinates).
        obs_track, obs_pano: (K,) track and panorama of each panorama observation.
        obs_bearings: (K, 3) unit direction of each observation in its panorama's frame.
        prior_center_enu: (3,) the phone's prior centre, ENU metres.
        prior_position_sigma_m: > 0 adds a Gaussian prior on the phone's E and N; 0: none.

    Raises:
        ValueError: on a shape, a non-finite value, a non-rotation, a non-unit bearing,
            an index out of range or a panorama named twice by one track.

    Convention:
        As the module: ENU metres about one origin for every input, OpenCV camera axes,
        bearings in the panorama's own frame. Arrays are stored as float64 / int64 copies.
    """

    camera: _core.Camera
    pano_centers_enu: np.ndarray
    enu_from_pano: np.ndarray
    pixels: np.ndarray
    obs_track: np.ndarray
    obs_pano: np.ndarray
    obs_bearings: np.ndarray
    prior_center_enu: np.ndarray
    prior_position_sigma_m: float = 0.0

    def __post_init__(self) -> None:
        fn = "BundleProblem"
        if not all(hasattr(self.camera, k) for k in ("fx", "fy", "cx", "cy")):
            raise ValueError(f"{fn}: camera must be a gsvloc.Camera (got {type(self.camera).__name__})")
        centers = _float_array(self.pano_centers_enu, fn, "pano_centers_enu", (-1, 3), "a (P, 3) float array")
        num_panos = len(centers)
        rotations = _rotations(self.enu_from_pano, fn, "enu_from_pano", (num_panos, 3, 3),
                               f"a (P, 3, 3) float array with P = {num_panos}")
        pixels = _float_array(self.pixels, fn, "pixels", (-1, 2), "an (M, 2) float array")
        bearings = _float_array(self.obs_bearings, fn, "obs_bearings", (-1, 3), "a (K, 3) float array")
        k = len(bearings)
        norms = np.linalg.norm(bearings, axis=1)
        off = np.flatnonzero(np.abs(norms - 1.0) > 1e-6)
        if off.size:
            i = int(off[0])
            raise ValueError(f"{fn}: obs_bearings[{i}] is not a unit vector (norm {norms[i]:.6g})")
        index = {}
        for name, count in (("obs_track", len(pixels)), ("obs_pano", num_panos)):
            a = np.asarray(getattr(self, name))
            if a.shape != (k,) or (k and not np.issubdtype(a.dtype, np.integer)):
                raise ValueError(f"{fn}: {name} must be a ({k},) integer array like obs_bearings "
                                 f"(got {a.dtype} with shape {a.shape})")
            a = a.astype(np.int64)
            out = np.flatnonzero((a < 0) | (a >= count))
            if out.size:
                raise ValueError(f"{fn}: {name}[{out[0]}] = {a[out[0]]} is out of range [0, {count})")
            index[name] = a
        pairs = index["obs_track"] * max(num_panos, 1) + index["obs_pano"]
        unique, counts = np.unique(pairs, return_counts=True)
        if np.any(counts > 1):
            twice = unique[np.argmax(counts > 1)]
            raise ValueError(f"{fn}: track {twice // max(num_panos, 1)} names panorama "
                             f"{twice % max(num_panos, 1)} twice")
        prior = _float_array(self.prior_center_enu, fn, "prior_center_enu", (3,), "a (3,) float array")
        sigma = self.prior_position_sigma_m
        if not (isinstance(sigma, (int, float, np.floating, np.integer)) and math.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"{fn}: prior_position_sigma_m must be finite and >= 0 (got {sigma!r})")
        for name, value in (("pano_centers_enu", centers), ("enu_from_pano", rotations), ("pixels", pixels),
                            ("obs_track", index["obs_track"]), ("obs_pano", index["obs_pano"]),
                            ("obs_bearings", bearings), ("prior_center_enu", prior),
                            ("prior_position_sigma_m", float(sigma))):
            object.__setattr__(self, name, value.copy() if isinstance(value, np.ndarray) else value)

    @property
    def num_panoramas(self) -> int:
        return len(self.pano_centers_enu)

    @property
    def num_tracks(self) -> int:
        return len(self.pixels)

    def local_bundle(self) -> _core.LocalBundle:
        """The same problem as a gsvloc._core.LocalBundle (the Ceres solver)."""
        return _core.LocalBundle(self.camera, self.pano_centers_enu, self.enu_from_pano, self.pixels, self.obs_track,
                                 self.obs_pano, self.obs_bearings, self.prior_center_enu, self.prior_position_sigma_m)


def _options(options, fn: str) -> _core.BundleOptions:
    """BundleOptions from an instance, a dict of its fields or None; ValueError if invalid."""
    if options is None:
        options = _core.BundleOptions()
    elif isinstance(options, dict):
        options = _core.BundleOptions(**options)  # TypeError names an unknown key
    elif not isinstance(options, _core.BundleOptions):
        raise ValueError(f"{fn}: options must be a gsvloc._core.BundleOptions, a dict or None "
                         f"(got {type(options).__name__})")
    try:
        options.check()
    except ValueError as exc:
        raise ValueError(f"{fn}: {exc}") from None
    return options


# ---------------------------------------------------------------------------
# The objective
# ---------------------------------------------------------------------------


def tangent_basis(bearings: np.ndarray) -> np.ndarray:
    """(K, 3, 2) two unit vectors orthogonal to each (K, 3) unit bearing and to each other.

    Convention:
        The same basis as the C++ TangentBasis: e1 = b x a / |b x a| with a the axis of the
        smallest |component| of b (first such axis on ties), e2 = b x e1.
    """
    b = np.asarray(bearings, dtype=np.float64)
    axis = np.zeros_like(b)
    axis[np.arange(len(b)), np.argmin(np.abs(b), axis=1)] = 1.0
    e1 = np.cross(b, axis)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return np.stack([e1, np.cross(b, e1)], axis=2)


def angular_residual(directions: np.ndarray, bearings: np.ndarray, tangents: np.ndarray) -> np.ndarray:
    """(K, 2) angle between each direction and its bearing, as a vector in the bearing's tangent plane.

    Convention:
        The norm is the angle in radians, in [0, pi] (also for directions behind the bearing);
        the components are along tangents[:, :, 0] and tangents[:, :, 1] (tangent_basis).
    """
    along = np.einsum("ki,ki->k", directions, bearings)
    e = np.einsum("ki,kij->kj", directions, tangents)
    across = np.sqrt(np.sum(e * e, axis=1) + 1e-300)
    return e * (np.arctan2(across, along) / across)[:, None]


def tukey_rho(s: np.ndarray, a: float) -> np.ndarray:
    """Ceres' TukeyLoss(a) of squared norms s: a^2/3 (1 - (1 - s/a^2)^3) up to a^2, a^2/3 beyond."""
    x = np.minimum(np.asarray(s, dtype=np.float64) / (a * a), 1.0)
    return a * a / 3.0 * (1.0 - (1.0 - x) ** 3)


def _tukey_weight(s: np.ndarray, a: float) -> np.ndarray:
    """sqrt(rho(s) / s): scales a block whose squared norm is s to squared norm rho(s)."""
    x = s / (a * a)
    # rho(s)/s = 1 - x + x^2/3 inside (exact, no 0/0 at s = 0); a^2 / (3 s) beyond.
    return np.sqrt(np.where(x <= 1.0, 1.0 - x + x * x / 3.0, 1.0 / (3.0 * np.maximum(x, 1.0))))


def _cauchy_weight(s: np.ndarray, a: float) -> np.ndarray:
    """sqrt(rho(s) / s) of Ceres' CauchyLoss(a), rho(s) = a^2 log(1 + s / a^2); 1 at s = 0."""
    x = s / (a * a)
    safe = np.where(x > 1e-12, x, 1.0)
    return np.sqrt(np.where(x > 1e-12, np.log1p(safe) / safe, 1.0 - 0.5 * x))


class _Objective:
    """The Ceres residual blocks of SolveLocalBundle over a flat parameter vector.

    x = [phi (3), C (3), free pano coordinates, used points (3 each, unless fix_points)],
    with cam_from_enu = Exp(phi) @ cam_from_enu0 and C the phone centre about ``origin``
    (the panoramas' centroid, as in the C++).
    """

    def __init__(self, problem: BundleProblem, enu_from_cam, center_enu, points_enu, used, options):
        cam = problem.camera
        self.fx, self.fy, self.cx, self.cy = cam.fx, cam.fy, cam.cx, cam.cy
        self.options = options
        num_panos = problem.num_panoramas
        self.origin = problem.pano_centers_enu.mean(axis=0) if num_panos else np.array(center_enu, dtype=np.float64)
        self.pano_centers = problem.pano_centers_enu - self.origin
        self.pano_from_enu_meta = np.transpose(problem.enu_from_pano, (0, 2, 1))
        self.cam_from_enu0 = enu_from_cam.T
        self.center0 = center_enu - self.origin
        self.points0 = points_enu - self.origin
        self.used = used
        self.used_index = np.flatnonzero(used)
        slot = np.full(problem.num_tracks, -1)
        slot[self.used_index] = np.arange(len(self.used_index))
        keep = used[problem.obs_track]
        self.obs_slot = slot[problem.obs_track[keep]]
        self.obs_pano = problem.obs_pano[keep]
        self.bearings = problem.obs_bearings[keep]
        self.tangents = tangent_basis(self.bearings)
        self.pixels = problem.pixels[self.used_index]
        self.observed = np.zeros(num_panos, dtype=bool)
        self.observed[self.obs_pano] = True

        # Free pano coordinates: observed panoramas, not fixed, with a bound > 0.
        rot_bound = math.radians(options.rotation_bound_deg)
        bound6 = np.array([rot_bound] * 3 + [options.position_bound_m] * 3)
        free = np.zeros((num_panos, 6), dtype=bool)
        if not options.fix_panoramas:
            free[self.observed] = bound6 > 0.0
        self.free_pano = free
        self.num_free_pano = int(free.sum())
        self.fix_points = bool(options.fix_points)
        self.num_points = 0 if self.fix_points else len(self.used_index)
        self.n = 6 + self.num_free_pano + 3 * self.num_points
        self.lower = np.full(self.n, -np.inf)
        self.upper = np.full(self.n, np.inf)
        self.lower[6:6 + self.num_free_pano] = -np.broadcast_to(bound6, free.shape)[free]
        self.upper[6:6 + self.num_free_pano] = np.broadcast_to(bound6, free.shape)[free]

        # Pano prior: coordinate-wise weights (PanoPriorCost), on the free coordinates with weight > 0.
        self.prior_weights = np.zeros(6)
        if options.pano_position_sigma_m > 0.0 or options.pano_heading_sigma_deg > 0.0:
            self.prior_weights[:2] = 1.0 / math.radians(options.pano_tilt_sigma_deg)
            if options.pano_heading_sigma_deg > 0.0:
                self.prior_weights[2] = 1.0 / math.radians(options.pano_heading_sigma_deg)
            if options.pano_position_sigma_m > 0.0:
                self.prior_weights[3:] = 1.0 / options.pano_position_sigma_m
        self.prior_mask = free & (self.prior_weights > 0.0)
        # The position prior's Cauchy loss (PanoPriorCost's position block under CauchyLoss), 0: Gaussian.
        self.cauchy = options.pano_position_cauchy_sigmas if options.pano_position_sigma_m > 0.0 else 0.0
        self.phone_prior_sigma = problem.prior_position_sigma_m
        self.phone_prior = problem.prior_center_enu - self.origin
        self.pixel_sigma = options.pixel_sigma_px
        self.bearing_sigma = options.bearing_sigma_rad

    # -- parameters ---------------------------------------------------------
    def x0(self) -> np.ndarray:
        x = np.zeros(self.n)
        x[3:6] = self.center0
        if not self.fix_points:
            x[6 + self.num_free_pano:] = self.points0[self.used_index].ravel()
        return x

    def unpack(self, x: np.ndarray):
        cam_from_enu = exp_so3(x[:3]) @ self.cam_from_enu0
        deltas = np.zeros(self.free_pano.shape)
        deltas[self.free_pano] = x[6:6 + self.num_free_pano]
        if self.fix_points:
            points = self.points0[self.used_index]
        else:
            points = x[6 + self.num_free_pano:].reshape(-1, 3)
        return cam_from_enu, x[3:6], deltas, points

    # -- residual blocks (whitened, before the robust loss) ------------------
    def blocks(self, cam_from_enu, center, deltas, points):
        """Phone (U, 2) and panorama (K', 2) whitened residuals, and the Gaussian prior residuals."""
        p = (points - center) @ cam_from_enu.T
        in_front = p[:, 2] > _MIN_PROJECTION_DEPTH_M
        z = np.where(in_front, p[:, 2], 1.0)
        phone = np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)
        phone = (phone - self.pixels) / self.pixel_sigma
        phone[~in_front] = np.nan  # Ceres: the cost function fails and the step is rejected.
        pano_from_enu = self.pano_from_enu_meta @ exp_so3(-deltas[:, :3])
        v = points[self.obs_slot] - (self.pano_centers + deltas[:, 3:])[self.obs_pano]
        directions = np.einsum("kij,kj->ki", pano_from_enu[self.obs_pano], v)
        pano = angular_residual(directions, self.bearings, self.tangents) / self.bearing_sigma
        weighted = deltas * self.prior_weights
        if self.cauchy > 0.0:
            position = np.where(self.prior_mask[:, 3:], weighted[:, 3:], 0.0)
            weighted[:, 3:] *= _cauchy_weight(np.sum(position * position, axis=1), self.cauchy)[:, None]
        priors = [weighted[self.prior_mask]]
        if self.phone_prior_sigma > 0.0:
            priors.append((center[:2] - self.phone_prior[:2]) / self.phone_prior_sigma)
        return phone, pano, np.concatenate(priors)

    def residuals(self, x: np.ndarray, tukey_a: float) -> np.ndarray:
        """Residuals whose 1/2 squared norm is the Ceres cost: robust blocks scaled by sqrt(rho(s)/s)."""
        phone, pano, priors = self.blocks(*self.unpack(x))
        robust = np.concatenate([phone, pano])
        robust = robust * _tukey_weight(np.sum(robust * robust, axis=1), tukey_a)[:, None]
        return np.concatenate([robust.ravel(), priors])

    def cost(self, x: np.ndarray, tukey_a: float) -> float:
        f = self.residuals(x, tukey_a)
        return 0.5 * float(f @ f) if np.all(np.isfinite(f)) else math.inf

    def sparsity(self) -> scipy.sparse.csr_matrix:
        """Which parameters each residual depends on (the block structure)."""
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        u = len(self.used_index)
        point_cols = None if self.fix_points else 6 + self.num_free_pano + 3 * np.arange(u)[:, None] + np.arange(3)
        # Phone blocks: phi, C and the block's point.
        phone_rows = 2 * np.arange(u)[:, None] + np.arange(2)
        for r in range(2):
            blocks = [np.tile(np.arange(6), (u, 1))]
            if point_cols is not None:
                blocks.append(point_cols)
            phone_cols = np.hstack(blocks)
            rows.append(np.repeat(phone_rows[:, r], phone_cols.shape[1]))
            cols.append(phone_cols.ravel())
        # Panorama blocks: the panorama's free coordinates and the point.
        pano_cols = np.full(self.free_pano.shape, -1)
        pano_cols[self.free_pano] = 6 + np.arange(self.num_free_pano)
        k = len(self.obs_slot)
        obs_rows = 2 * u + 2 * np.arange(k)[:, None] + np.arange(2)
        own = pano_cols[self.obs_pano]
        if point_cols is not None:
            own = np.hstack([own, point_cols[self.obs_slot]])
        for r in range(2):
            rr = np.repeat(obs_rows[:, r], own.shape[1])
            keep = own.ravel() >= 0
            rows.append(rr[keep])
            cols.append(own.ravel()[keep])
        # Priors: one coordinate each; under the Cauchy loss a position coordinate's row depends on the
        # panorama's whole position block.
        start = 2 * u + 2 * k
        prior_cols = pano_cols[self.prior_mask]
        if self.cauchy > 0.0:
            row = start
            for p, c in zip(*np.nonzero(self.prior_mask)):
                own_cols = pano_cols[p, 3:][self.prior_mask[p, 3:]] if c >= 3 else np.array([pano_cols[p, c]])
                rows.append(np.full(len(own_cols), row))
                cols.append(own_cols)
                row += 1
        else:
            rows.append(start + np.arange(len(prior_cols)))
            cols.append(prior_cols)
        if self.phone_prior_sigma > 0.0:
            rows.append(start + len(prior_cols) + np.arange(2))
            cols.append(np.array([3, 4]))
        m = start + len(prior_cols) + (2 if self.phone_prior_sigma > 0.0 else 0)
        all_rows, all_cols = np.concatenate(rows), np.concatenate(cols)
        return scipy.sparse.csr_matrix((np.ones(len(all_rows)), (all_rows, all_cols)), shape=(m, self.n))


def _used_tracks(problem: BundleProblem, enu_from_cam, center_enu, points_enu, valid, options) -> np.ndarray:
    """Tracks that enter the problem, by SolveLocalBundle's rule."""
    observed = np.bincount(problem.obs_track, minlength=problem.num_tracks) > 0
    finite = np.all(np.isfinite(points_enu), axis=1)
    depth = np.where(finite, (np.where(finite[:, None], points_enu, 0.0) - center_enu) @ enu_from_cam[:, 2], -np.inf)
    return valid & finite & observed & (depth >= max(options.min_depth_m, _MIN_DEPTH_FLOOR_M))


def _check_state(problem: BundleProblem, enu_from_cam, center_enu, points_enu, valid, fn: str, valid_name="valid"):
    if not isinstance(problem, BundleProblem):
        raise ValueError(f"{fn}: problem must be a gsvloc.baseline.BundleProblem (got {type(problem).__name__})")
    r = _rotations(enu_from_cam, fn, "enu_from_cam", (3, 3), "a (3, 3) float array")
    r = nearest_rotation(r)  # as the C++ normalises its quaternion
    c = _float_array(center_enu, fn, "center_enu", (3,), "a (3,) float array")
    m = problem.num_tracks
    try:
        points = np.asarray(points_enu, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{fn}: points_enu must be an (M, 3) float array (got {type(points_enu).__name__})") from None
    if points.shape != (m, 3):
        raise ValueError(f"{fn}: points_enu must be ({m}, 3), one point per track (got shape {points.shape})")
    if valid is None:
        valid = np.ones(m, dtype=bool)
    valid = np.asarray(valid)
    if valid.shape != (m,) or valid.dtype != np.bool_:
        raise ValueError(f"{fn}: {valid_name} must be a ({m},) bool array, one flag per track "
                         f"(got {valid.dtype} with shape {valid.shape})")
    return r, c, points, valid


def _stage_constants(options) -> list[float]:
    """Tukey constant of each stage, as SolveLocalBundle's graduated schedule."""
    n = options.num_stages
    fracs = [0.0] if n == 1 else [1.0 - k / (n - 1) for k in range(n)]
    return [options.tukey_c * options.initial_scale ** f for f in fracs]


# ---------------------------------------------------------------------------
# Public entry points
# ---------------------------------------------------------------------------


@dataclass
class ScipyBundleResult:
    """The local bundle as solved by scipy.optimize.least_squares.

    Convention:
        center_enu (3,) ENU metres; enu_from_cam (3, 3) (OpenCV camera axes);
        pano_deltas (P, 6) [ENU rotation vector (rad), centre change (m)], zero for
        panoramas that are fixed or seen by no used track; points_enu (M, 3) ENU metres
        (the initial value where unused); used (M,) bool, the tracks in the problem.
        cost and initial_cost: Ceres' definition (1/2 sum rho over the robust blocks plus
        1/2 the squared prior residuals) with the last stage's Tukey constant, at the end
        and the start of the last stage; comparable with BundleResult.final_cost and
        initial_cost. nfev: every residual evaluation, finite differences included
        (least_squares' own nfev leaves those out); njev: Jacobian evaluations. status and
        message: least_squares' (1 to 4 converged, 0 max_nfev reached) of the last stage.
        time_s: wall time of the least_squares calls.
    """

    center_enu: np.ndarray
    enu_from_cam: np.ndarray
    pano_deltas: np.ndarray
    points_enu: np.ndarray
    used: np.ndarray
    cost: float
    initial_cost: float
    nfev: int
    njev: int
    status: int
    message: str
    time_s: float = field(default=0.0)


def local_bundle_cost(problem: BundleProblem, enu_from_cam, center_enu, pano_deltas, points_enu, used,
                      options=None) -> float:
    """The Ceres cost of the local bundle at given parameter values.

    Args:
        problem: the bundle (BundleProblem).
        enu_from_cam: (3, 3) phone rotation; center_enu: (3,) phone centre, ENU metres.
        pano_deltas: (P, 6) panorama changes [r (rad), dc (m)], as BundleResult.pano_deltas.
        points_enu: (M, 3) one point per track; used: (M,) bool, the tracks in the problem
            (BundleResult.used).
        options: gsvloc._core.BundleOptions, a dict of its fields, or None (defaults).

    Returns:
        1/2 sum of Tukey's rho (constant tukey_c) over the phone and panorama blocks of the
        used tracks, plus 1/2 the squared pano and phone prior residuals: what Ceres reports
        as final_cost for these values when num_stages is 1. inf when a used point is at or
        behind the phone's image plane (where Ceres' cost function fails).

    Raises:
        ValueError: on malformed inputs or options.

    Convention:
        As the module. Deltas of fixed or unobserved panoramas are ignored, like the
        parameters Ceres holds constant.
    """
    fn = "local_bundle_cost"
    options = _options(options, fn)
    r, c, points, used = _check_state(problem, enu_from_cam, center_enu, points_enu, used, fn, "used")
    deltas = _float_array(pano_deltas, fn, "pano_deltas", (problem.num_panoramas, 6),
                          f"a ({problem.num_panoramas}, 6) float array")
    if not np.all(np.isfinite(points[used])):
        raise ValueError(f"{fn}: points_enu of the used tracks are not finite")
    objective = _Objective(problem, r, c, np.where(used[:, None], points, 0.0), used, options)
    x = objective.x0()
    x[6:6 + objective.num_free_pano] = deltas[objective.free_pano]
    return objective.cost(x, options.tukey_c)


def solve_local_bundle_scipy(problem: BundleProblem, enu_from_cam, center_enu, points_enu, valid=None,
                             options=None, *, jac_sparsity: bool = True, ftol: float = 1e-10,
                             xtol: float = 1e-10, gtol: float = 1e-10, x_scale="jac", tr_options=None,
                             max_nfev: int | None = None) -> ScipyBundleResult:
    """Solve the local bundle with scipy.optimize.least_squares (trf, bounds, finite differences).

    The objective is the Ceres one of LocalBundle.solve, block for block: each robust block
    (a phone pixel pair, a panorama bearing) is returned scaled by sqrt(rho(s)/s), s its
    squared whitened norm, so that least_squares' 1/2 |f|^2 is Ceres' 1/2 sum rho; the
    Gaussian priors are plain residuals. The phone rotation is a rotation vector phi with
    cam_from_enu = Exp(phi) @ cam_from_enu_initial; the panorama changes carry the box
    bounds. Graduated robustness (num_stages > 1) runs the same Tukey schedule, one
    least_squares call per stage. A trial point that puts a used point behind the phone
    gives NaN residuals, which trf rejects with a smaller trust region, as Ceres rejects
    the step when its cost function fails.

    Args:
        problem: the bundle (BundleProblem).
        enu_from_cam: (3, 3) initial phone rotation; center_enu: (3,) initial centre, ENU metres.
        points_enu: (M, 3) one initial point per track; valid: (M,) bool, the tracks to use
            (all when None). Tracks nearer than options.min_depth_m (at least 1 mm) to the
            initial phone are dropped, as LocalBundle.solve does.
        options: gsvloc._core.BundleOptions, a dict of its fields, or None (defaults).
            Used: the bounds, sigmas, priors, tukey_c, initial_scale, num_stages,
            fix_panoramas, fix_points and min_depth_m; the Ceres-only fields
            (linear_solver, max_iterations, num_threads, compute_covariance, ...) are ignored.
        jac_sparsity: pass the block structure to least_squares (grouped finite differences,
            sparse Jacobian, LSMR trust-region steps); False: dense finite differences and
            exact (SVD) steps.
        ftol, xtol, gtol, x_scale, max_nfev: least_squares' own, per stage. The tolerances
            default to Ceres' 1e-10 and max_nfev None to least_squares' 100 n.
        tr_options: least_squares' own; None gives LSMR atol = btol = 1e-12 with
            jac_sparsity (nothing for the dense solver). With least_squares' defaults
            (x_scale 1, LSMR tolerances 1e-6) the sparse solve creeps: on the 120-track
            synthetic_bundle it stops at max_nfev, 1 % above Ceres' cost.

    Returns:
        ScipyBundleResult.

    Raises:
        ValueError: on malformed inputs or options, or when no track is usable.

    Convention:
        As the module and ScipyBundleResult.
    """
    fn = "solve_local_bundle_scipy"
    options = _options(options, fn)
    r, c, points, valid = _check_state(problem, enu_from_cam, center_enu, points_enu, valid, fn)
    used = _used_tracks(problem, r, c, points, valid, options)
    if not used.any():
        raise ValueError(f"{fn}: no track is usable (valid, finite, seen by a panorama and at least "
                         f"max(min_depth_m, 1 mm) in front of the initial phone)")
    objective = _Objective(problem, r, c, np.where(used[:, None], points, 0.0), used, options)
    sparsity = objective.sparsity() if jac_sparsity else None
    if tr_options is None:
        tr_options = {"atol": 1e-12, "btol": 1e-12} if jac_sparsity else {}
    calls = [0]

    def fun(x, a):
        calls[0] += 1
        return objective.residuals(x, a)

    x = objective.x0()
    njev, elapsed, initial_cost, res = 0, 0.0, 0.0, None
    for a in _stage_constants(options):
        initial_cost = objective.cost(x, a)
        start = time.perf_counter()
        res = scipy.optimize.least_squares(fun, x, method="trf", bounds=(objective.lower, objective.upper),
                                           jac_sparsity=sparsity, ftol=ftol, xtol=xtol, gtol=gtol,
                                           x_scale=x_scale, tr_options=dict(tr_options), max_nfev=max_nfev,
                                           args=(a,))
        elapsed += time.perf_counter() - start
        x = res.x
        njev += int(res.njev or 0)
    assert res is not None  # options.check() asks for 1 to 10 stages
    cam_from_enu, center, deltas, solved_points = objective.unpack(x)
    out_points = points.copy()
    out_points[objective.used_index] = solved_points + objective.origin
    return ScipyBundleResult(center_enu=center + objective.origin, enu_from_cam=cam_from_enu.T, pano_deltas=deltas,
                             points_enu=out_points, used=used, cost=float(res.cost), initial_cost=initial_cost,
                             nfev=calls[0], njev=njev, status=int(res.status), message=str(res.message),
                             time_s=elapsed)


@dataclass(frozen=True, eq=False)
class ScipyPose:
    """A SciPy solve summarised with the fields of gsvloc._core.BundleResult that localize_frame reads.

    ``center_covariance`` is NaN (least_squares gives none); ``inlier`` marks the used
    tracks whose phone residual is within ``tukey_c`` sigmas; ``pano_inliers`` counts the
    inlier tracks each panorama observes.
    """

    status: str
    center_enu: np.ndarray
    enu_from_cam: np.ndarray
    center_covariance: np.ndarray
    inlier: np.ndarray
    pano_inliers: np.ndarray
    num_inliers: int
    rms_reprojection_px: float
    time_s: float


def solve_pose_scipy(problem: BundleProblem, init, options=None) -> ScipyPose:
    """The local bundle from a LocalBundle initialisation, solved by least_squares, as a pose.

    This is the SciPy column of the paper's Table II: the same problem and the same start
    as ``LocalBundle.solve_from(init, options)``, another solver.

    Args:
        problem: the bundle (BundleProblem).
        init: a gsvloc._core.BundleInit (``initialize()`` or ``initialize_from_panoramas()``).
        options: gsvloc._core.BundleOptions, a dict of its fields, or None.

    Returns:
        A :class:`ScipyPose` whose status is "ok", "too_few_inliers" or "solver_failed".
    """
    options = _options(options, "solve_pose_scipy")
    nan3 = np.full((3, 3), np.nan)
    try:
        solved = solve_local_bundle_scipy(problem, init.enu_from_cam, init.center_enu, init.points_enu, init.valid,
                                          options)
    except ValueError:
        return ScipyPose("too_few_inliers", np.full(3, np.nan), nan3, nan3, np.zeros(problem.num_tracks, bool),
                         np.zeros(problem.num_panoramas, np.int32), 0, math.nan, 0.0)
    if solved.status < 0 or not np.all(np.isfinite(solved.center_enu)):
        return ScipyPose("solver_failed", solved.center_enu, solved.enu_from_cam, nan3,
                         np.zeros(problem.num_tracks, bool), np.zeros(problem.num_panoramas, np.int32), 0, math.nan,
                         solved.time_s)
    cam = problem.camera
    cam_from_enu = solved.enu_from_cam.T
    p = (solved.points_enu - solved.center_enu) @ cam_from_enu.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.column_stack([cam.fx * p[:, 0] / p[:, 2] + cam.cx, cam.fy * p[:, 1] / p[:, 2] + cam.cy])
    err = np.linalg.norm(uv - problem.pixels, axis=1)
    inlier = solved.used & (p[:, 2] > 0) & (err <= options.tukey_c * options.pixel_sigma_px)
    pano_inliers = np.bincount(problem.obs_pano[inlier[problem.obs_track]],
                               minlength=problem.num_panoramas).astype(np.int32)
    count = int(inlier.sum())
    rms = float(np.sqrt(np.mean(err[inlier] ** 2))) if count else math.nan
    status = "ok" if count >= options.min_inliers else "too_few_inliers"
    return ScipyPose(status, solved.center_enu, solved.enu_from_cam, nan3, inlier, pano_inliers, count, rms,
                     solved.time_s)


# ---------------------------------------------------------------------------
# The synthetic street that the test and the benchmark compare on
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SyntheticBundle:
    """A synthetic local bundle and its ground truth (synthetic_bundle()).

    Convention:
        problem holds noisy metadata, noisy pixels and bearings and outlier pixels;
        center_enu (3,), enu_from_cam (3, 3), points_enu (M, 3), pano_centers_enu (P, 3)
        and enu_from_pano (P, 3, 3) are the truth; outlier (M,) marks the tracks whose
        phone pixel was replaced by a uniform random one.
    """

    problem: BundleProblem
    center_enu: np.ndarray
    enu_from_cam: np.ndarray
    points_enu: np.ndarray
    pano_centers_enu: np.ndarray
    enu_from_pano: np.ndarray
    outlier: np.ndarray


def synthetic_bundle(num_tracks: int = 120, seed: int = 0, *, pano_position_noise_m: float = 0.5,
                     pano_heading_noise_deg: float = 1.0, pixel_noise_px: float = 0.5,
                     bearing_noise_rad: float = 5e-4, outlier_fraction: float = 0.15,
                     prior_offset_enu=(3.0, -2.0, 0.0), prior_position_sigma_m: float = 5.0) -> SyntheticBundle:
    """A street of facades seen by a phone and four panoramas, with noisy metadata.

    Facade points lie 8.5 to 9.5 m either side of a street running north, 12 to 45 m ahead
    and 0.5 to 12 m up. Panoramas 2.5 m up at northings -15, -5, 5 and 15 m see the points
    more than 2 m ahead of them; a 640x480 phone (60 deg hfov) at (0.2, 0, 1.3) looks north.
    The first num_tracks points in the phone's view become tracks.

    Args:
        num_tracks: tracks to generate (> 0).
        seed: NumPy random seed; the problem is a pure function of the arguments.
        pano_position_noise_m, pano_heading_noise_deg: sigma of the metadata errors (E, N
            and heading; up, pitch and roll are exact).
        pixel_noise_px, bearing_noise_rad: sigma of the observation noise.
        outlier_fraction: fraction of tracks whose phone pixel is uniform in the image.
        prior_offset_enu, prior_position_sigma_m: the phone prior's offset from the truth
            (ENU metres) and its sigma.

    Returns:
        SyntheticBundle.

    Convention:
        As the module; headings in degrees clockwise from true north.
    """
    if not (isinstance(num_tracks, (int, np.integer)) and num_tracks > 0):
        raise ValueError(f"synthetic_bundle: num_tracks must be a positive integer (got {num_tracks!r})")
    rng = np.random.default_rng(seed)
    camera = _core.Camera.from_fov(60.0, 640, 480)
    center = np.array([0.2, 0.0, 1.3])
    enu_from_cam = _core.enu_from_virtual_cam(2.0, -1.0, 0.5)
    points = np.zeros((0, 3))
    pixels = np.zeros((0, 2))
    while len(points) < num_tracks:
        n = 4 * num_tracks
        side = np.where(rng.random(n) < 0.5, -9.0, 9.0)
        pool = np.c_[side + rng.uniform(-0.5, 0.5, n), rng.uniform(12.0, 45.0, n), rng.uniform(0.5, 12.0, n)]
        p_cam = (pool - center) @ enu_from_cam
        px = p_cam[:, :2] / p_cam[:, 2:] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
        seen = ((p_cam[:, 2] > 0) & (px[:, 0] >= 0) & (px[:, 0] < camera.width) & (px[:, 1] >= 0)
                & (px[:, 1] < camera.height))
        points, pixels = np.vstack([points, pool[seen]]), np.vstack([pixels, px[seen]])
    points, pixels = points[:num_tracks], pixels[:num_tracks] + rng.normal(0.0, pixel_noise_px, (num_tracks, 2))
    outlier = rng.random(num_tracks) < outlier_fraction
    pixels[outlier] = rng.uniform([0.0, 0.0], [camera.width, camera.height], (int(outlier.sum()), 2))

    pano_centers = np.array([[0.0, -15.0, 2.5], [0.5, -5.0, 2.5], [-0.8, 5.0, 2.5], [0.3, 15.0, 2.5]])
    headings = np.array([0.0, 3.0, 358.0, 1.0])
    enu_from_pano = np.stack([_core.enu_from_pano(h) for h in headings])
    obs_track, obs_pano, obs_bearings = [], [], []
    for j in range(len(pano_centers)):
        ahead = np.flatnonzero(points[:, 1] - pano_centers[j, 1] > 2.0)
        d = (points[ahead] - pano_centers[j]) @ enu_from_pano[j]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d += rng.normal(0.0, bearing_noise_rad, d.shape)
        obs_track.append(ahead)
        obs_pano.append(np.full(len(ahead), j))
        obs_bearings.append(d / np.linalg.norm(d, axis=1, keepdims=True))
    order = np.argsort(np.concatenate(obs_track), kind="stable")
    meta_centers = pano_centers + np.c_[rng.normal(0.0, pano_position_noise_m, (len(pano_centers), 2)),
                                        np.zeros(len(pano_centers))]
    meta_headings = headings + rng.normal(0.0, pano_heading_noise_deg, len(headings))
    problem = BundleProblem(camera=camera, pano_centers_enu=meta_centers,
                            enu_from_pano=np.stack([_core.enu_from_pano(h) for h in meta_headings]),
                            pixels=pixels, obs_track=np.concatenate(obs_track)[order],
                            obs_pano=np.concatenate(obs_pano)[order], obs_bearings=np.concatenate(obs_bearings)[order],
                            prior_center_enu=center + np.asarray(prior_offset_enu, dtype=np.float64),
                            prior_position_sigma_m=prior_position_sigma_m)
    return SyntheticBundle(problem=problem, center_enu=center, enu_from_cam=enu_from_cam, points_enu=points,
                           pano_centers_enu=pano_centers, enu_from_pano=enu_from_pano, outlier=outlier)
