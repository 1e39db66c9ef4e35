"""Evaluation: horizontal error against a ground-truth polyline, error statistics, and APE.

:func:`evaluate_run` computes a run's metrics per source of estimates, as
``gsvloc evaluate`` writes them. Two metrics are provided:

- :func:`polyline_errors`, the paper's metric: the horizontal distance from each
  estimated position to the driven route, a dense WGS-84 polyline. It needs no
  time stamps, so it judges where a fix lies, not when.
- :func:`ape`, absolute position error against a timed reference trajectory,
  computed as evo's ``evo_ape`` computes its default metric (the translation
  part): nearest-timestamp association, then an optional alignment (none,
  SE(3), Sim(3), origin), then the distance in 3-D or, projected onto the
  east/north plane after the alignment, horizontally
  (``evo_ape --project_to_plane xy``). :func:`ape_summary` gives both figures.
- :func:`along_cross_track_errors`, the signed cross-track and along-track
  components of the error against the ground-truth polyline.

Convention:
    Distances, positions and translations are metres. Local metric work is in
    ENU (x east, y north, z up) about a stated :class:`gsvloc.geo.LocalFrame`;
    geodetic input is (lat_deg, lon_deg) on WGS-84. Times are seconds
    (``t_s``) on one clock shared by the estimate and the reference. Arrays
    are float64; indices are int64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from gsvloc.geo import LocalFrame
from gsvloc.types import GeoPositions

ALIGNMENTS = ("none", "se3", "sim3", "origin")
PLANES = ("xy",)  # what ape(project_to_plane=) takes: evo's --project_to_plane xy (east/north in ENU)
APE_MAX_DT_S = 0.01  # nearest-timestamp association of the APE, seconds: evo's default --t_max_diff
POLYLINE_METRIC = "distance from each estimate to the nearest segment of the ground-truth polyline, metres"

# Point-segment pairs evaluated at once by distance_to_polyline. A chunk holds about six
# float64 arrays of this many elements (~25 MB), whatever N and M are.
_CHUNK_PAIRS = 1 << 19

_ALIGNMENT_NAMES = {
    "none": "none",
    "se3": "se3 (Umeyama)",
    "sim3": "sim3 (Umeyama with scale)",
    "origin": "origin (translation of the first matched pair)",
}


# ---------------------------------------------------------------------------------------------
# Distance to a polyline


def _finite_2d(owner: str, name: str, value, columns: tuple[int, ...], rows: str) -> np.ndarray:
    """``value`` as a float64 (rows, C) array with C in ``columns`` and finite entries, or ValueError."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] not in columns:
        want = " or ".join(f"({rows}, {c})" for c in columns)
        raise ValueError(f"{owner}: {name} must have shape {want} (got {array.shape})")
    bad = np.flatnonzero(~np.isfinite(array).all(axis=1))
    if bad.size:
        raise ValueError(f"{owner}: {name} must be finite (row {bad[0]} is {array[bad[0]].tolist()})")
    return array


def distance_to_polyline(points, polyline, *, chunk_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point to a piecewise-linear polyline.

    Each point is projected onto every segment, the projection clamped to the
    segment's ends, and the nearest of those projections is kept. A point beyond
    the route's ends is therefore measured to the end vertex.

    Args:
        points: (N, 2) positions (east, north), metres; N may be 0.
        polyline: (M, 2) vertices (east, north), metres, M >= 1, in route
            order. M == 1 is a single point. Repeated vertices are allowed
            (a zero-length segment is its vertex).
        chunk_size: points per chunk; by default chosen so that a chunk holds
            about 2**19 point-segment pairs, which bounds memory for N and M of
            1e4 and more. Results do not depend on it.

    Returns:
        ``(distances_m, segment_index)``: (N,) float64 distances and (N,) int64
        indices ``i`` of the nearest segment, from ``polyline[i]`` to
        ``polyline[i + 1]`` (always 0 when M == 1). Where several segments are
        equally near (a point on a shared vertex), the lowest index wins.

    Raises:
        ValueError: for a wrong shape, M == 0, non-finite values or a chunk_size < 1.

    Convention:
        Local ENU metres; only the two horizontal axes are used.
    """
    owner = "distance_to_polyline"
    points = _finite_2d(owner, "points", points, (2,), "N")
    polyline = _finite_2d(owner, "polyline", polyline, (2,), "M")
    if len(polyline) == 0:
        raise ValueError(f"{owner}: polyline must have at least one vertex (got shape {polyline.shape})")
    if chunk_size is not None and (not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1):
        raise ValueError(f"{owner}: chunk_size must be a positive integer (got {chunk_size!r})")

    start = polyline[:-1] if len(polyline) > 1 else polyline
    delta = np.diff(polyline, axis=0) if len(polyline) > 1 else np.zeros((1, 2))
    length2 = np.einsum("ij,ij->i", delta, delta)
    inv_length2 = np.divide(1.0, length2, out=np.zeros_like(length2), where=length2 > 0)
    n_segments = len(start)
    step = int(chunk_size) if chunk_size is not None else max(1, _CHUNK_PAIRS // n_segments)

    distances = np.empty(len(points))
    index = np.empty(len(points), dtype=np.int64)
    ax, ay = start[:, 0], start[:, 1]
    dx, dy = delta[:, 0], delta[:, 1]
    end = polyline[1:] if len(polyline) > 1 else polyline
    bx, by = end[:, 0], end[:, 1]
    for lo in range(0, len(points), step):
        chunk = points[lo:lo + step]
        wx = chunk[:, :1] - ax  # (c, S): from each segment's start to each point
        wy = chunk[:, 1:] - ay
        t = np.clip((wx * dx + wy * dy) * inv_length2, 0.0, 1.0)
        wx -= t * dx  # now from each clamped projection to the point
        wy -= t * dy
        # Past a segment's end, measure from the end vertex itself: the same numbers as from
        # the next segment's start, so a tie at a shared vertex is exact and goes to the lower index.
        at_end = t >= 1.0
        np.subtract(chunk[:, :1], bx, out=wx, where=at_end)
        np.subtract(chunk[:, 1:], by, out=wy, where=at_end)
        d2 = wx * wx + wy * wy
        best = np.argmin(d2, axis=1)
        rows = np.arange(len(chunk))
        distances[lo:lo + step] = np.sqrt(d2[rows, best])
        index[lo:lo + step] = best
    return distances, index


def polyline_errors(lat_deg, lon_deg, polyline_lat_lon_deg, frame: LocalFrame | None = None) -> np.ndarray:
    """Horizontal distance from WGS-84 estimates to a WGS-84 ground-truth polyline (the paper's metric).

    Estimates and vertices are mapped into one local ENU frame and
    :func:`distance_to_polyline` is applied to their east/north coordinates;
    height plays no part. Over a route of a few kilometres the tangent plane's
    distortion is far below a centimetre.

    Args:
        lat_deg: (N,) estimated latitudes, degrees. A NaN (a frame that was not
            localized) gives a NaN error rather than an exception.
        lon_deg: (N,) estimated longitudes, degrees; NaN as for ``lat_deg``.
        polyline_lat_lon_deg: (M, 2) route vertices (lat_deg, lon_deg), M >= 1, finite.
        frame: the ENU frame of the computation; by default a
            :class:`~gsvloc.geo.LocalFrame` at the polyline's first vertex (height 0).

    Returns:
        (N,) float64 horizontal errors, metres; NaN where either coordinate of the
        estimate is NaN or infinite.

    Raises:
        ValueError: for wrong shapes, a non-finite or out-of-range vertex, or a
            finite estimate with latitude outside [-90, 90] or longitude outside [-180, 180].

    Convention:
        Geodetic order (lat, lon) on WGS-84; errors in metres, horizontal only.
    """
    owner = "polyline_errors"
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    if lat.ndim != 1 or lon.shape != lat.shape:
        raise ValueError(f"{owner}: lat_deg and lon_deg must both have shape (N,) "
                         f"(got {lat.shape} and {lon.shape})")
    vertices = _finite_2d(owner, "polyline_lat_lon_deg", polyline_lat_lon_deg, (2,), "M")
    if len(vertices) == 0:
        raise ValueError(f"{owner}: polyline_lat_lon_deg must have at least one vertex (got shape (0, 2))")
    _check_lat_lon(owner, "polyline_lat_lon_deg", vertices[:, 0], vertices[:, 1])
    ok = np.isfinite(lat) & np.isfinite(lon)
    _check_lat_lon(owner, "lat_deg/lon_deg", lat[ok], lon[ok], np.flatnonzero(ok))
    if frame is None:
        frame = LocalFrame(float(vertices[0, 0]), float(vertices[0, 1]))
    route_en = frame.to_enu(vertices[:, 0], vertices[:, 1])[:, :2]
    errors = np.full(lat.shape, np.nan)
    if ok.any():
        errors[ok] = distance_to_polyline(frame.to_enu(lat[ok], lon[ok])[:, :2], route_en)[0]
    return errors


def _project_onto_polyline(points: np.ndarray, polyline: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(station_m, cross_m) of finite (N, 2) points on a finite (M, 2) polyline (see along_cross_track_errors)."""
    _, index = distance_to_polyline(points, polyline)
    if len(polyline) == 1:
        offset = points - polyline[0]
        return np.zeros(len(points)), np.hypot(offset[:, 0], offset[:, 1])
    delta = np.diff(polyline, axis=0)
    length = np.hypot(delta[:, 0], delta[:, 1])
    start_station = np.concatenate([[0.0], np.cumsum(length)])[:-1]
    d = delta[index]
    length2 = length[index] ** 2
    w = points - polyline[index]
    fraction = np.clip(np.divide(np.einsum("ij,ij->i", w, d), length2, out=np.zeros(len(points)),
                                 where=length2 > 0), 0.0, 1.0)
    offset = w - fraction[:, None] * d
    side = np.sign(d[:, 0] * offset[:, 1] - d[:, 1] * offset[:, 0])  # z of direction x offset: + on the left
    cross = np.where(side < 0, -1.0, 1.0) * np.hypot(offset[:, 0], offset[:, 1])
    return start_station[index] + fraction * length[index], cross


def along_cross_track_errors(points, polyline, t_s=None, truth_t=None,
                             truth_points=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed cross-track and along-track errors of estimates against the ground-truth polyline.

    Each estimate is projected onto the polyline as :func:`distance_to_polyline`
    projects it (the nearest segment, the projection clamped to its ends):

    - ``station_m``: the distance along the polyline, from its first vertex, to
      the estimate's projection;
    - ``cross_m``: the signed distance from that projection to the estimate,
      positive to the left of the polyline's direction (the order of its
      vertices), negative to the right. ``abs(cross_m)`` is the distance of
      :func:`distance_to_polyline`, the paper's metric;
    - ``along_m``: where along the road the estimate is, against where the
      truth was at the same time: ``station_m`` minus the station of the
      truth's position at ``t_s`` (``truth_points`` interpolated linearly in
      time, projected in the same way). Positive is ahead of the truth,
      negative behind. A route that passes one place twice may snap the two
      projections onto different passes.

    Args:
        points: (N, 2) estimated positions (east, north), metres; a row with a
            NaN gives NaN in every output.
        polyline: (M, 2) vertices (east, north), metres, M >= 1, finite, in route order.
        t_s: (N,) times of the estimates, seconds, or None.
        truth_t: (K,) times of the truth, seconds on the estimates' clock,
            finite and strictly increasing, or None.
        truth_points: (K, 2) or (K, 3) truth positions (east, north[, up]),
            metres, or None; only east and north are used.

    Returns:
        ``(station_m, cross_m, along_m)``, each (N,) float64. ``along_m`` is NaN
        without a timed truth and where ``t_s`` lies outside ``truth_t``'s span.

    Raises:
        ValueError: for wrong shapes, a bad polyline, non-finite or
            non-increasing truth times, or only some of ``t_s``, ``truth_t`` and
            ``truth_points`` given.

    Convention:
        Local ENU metres, x east, y north; only the two horizontal axes are
        used. "Left" is counter-clockwise from the direction of travel seen
        from above (ENU is right-handed with z up).
    """
    owner = "along_cross_track_errors"
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{owner}: points must have shape (N, 2) (got {p.shape})")
    route = _finite_2d(owner, "polyline", polyline, (2,), "M")
    if len(route) == 0:
        raise ValueError(f"{owner}: polyline must have at least one vertex (got shape {route.shape})")
    given = [v is not None for v in (t_s, truth_t, truth_points)]
    if any(given) and not all(given):
        raise ValueError(f"{owner}: t_s, truth_t and truth_points must be given together or not at all")
    station = np.full(len(p), np.nan)
    cross = np.full(len(p), np.nan)
    along = np.full(len(p), np.nan)
    ok = np.isfinite(p).all(axis=1)
    if ok.any():
        station[ok], cross[ok] = _project_onto_polyline(p[ok], route)
    if not all(given):
        return station, cross, along
    t = np.asarray(t_s, dtype=np.float64)
    if t.shape != (len(p),):
        raise ValueError(f"{owner}: t_s must have shape ({len(p)},), one time per point (got {t.shape})")
    t_truth = _times(owner, "truth_t", truth_t)
    truth = _finite_2d(owner, "truth_points", truth_points, (2, 3), "K")
    if len(truth) != len(t_truth):
        raise ValueError(f"{owner}: truth_points must have one row per truth_t ({len(t_truth)}) "
                         f"(got {len(truth)})")
    if len(t_truth) == 0:
        return station, cross, along
    truth_now = np.column_stack([np.interp(t, t_truth, truth[:, k], left=np.nan, right=np.nan) for k in (0, 1)])
    both = ok & np.isfinite(truth_now).all(axis=1)
    if both.any():
        truth_station, _ = _project_onto_polyline(truth_now[both], route)
        along[both] = station[both] - truth_station
    return station, cross, along


def _check_lat_lon(owner: str, name: str, lat: np.ndarray, lon: np.ndarray, rows: np.ndarray | None = None) -> None:
    bad = np.flatnonzero((np.abs(lat) > 90.0) | (np.abs(lon) > 180.0))
    if bad.size:
        i = int(bad[0])
        row = i if rows is None else int(rows[i])
        raise ValueError(f"{owner}: {name} row {row} is ({lat[i]}, {lon[i]}); "
                         "expected latitude in [-90, 90] and longitude in [-180, 180]")


# ---------------------------------------------------------------------------------------------
# Statistics


@dataclass(frozen=True)
class ErrorStats:
    """Summary statistics of a set of errors.

    Attributes:
        count: number of errors used (NaN entries excluded).
        rmse_m: root mean square, ``sqrt(mean(err ** 2))``.
        mean_m: arithmetic mean.
        median_m: median.
        std_m: population standard deviation (ddof = 0, as evo reports it).
        max_m: maximum.

    Every field but ``count`` is NaN when ``count`` is 0.
    """

    count: int
    rmse_m: float
    mean_m: float
    median_m: float
    std_m: float
    max_m: float

    def to_dict(self) -> dict:
        """The fields as a dict of Python numbers; NaN becomes None, so json.dumps writes valid JSON (null)."""
        out: dict = {"count": int(self.count)}
        for name in ("rmse_m", "mean_m", "median_m", "std_m", "max_m"):
            value = float(getattr(self, name))
            out[name] = None if math.isnan(value) else value
        return out


def error_stats(errors) -> ErrorStats:
    """Statistics of ``errors``, ignoring NaN entries.

    RMSE is ``sqrt(mean(err ** 2))``. The paper's printed formula leaves out the
    square (it reads ``sqrt(mean(err))``); that is not a root mean square, nor in
    metres, so the standard definition is used here.

    Args:
        errors: array-like of errors in metres, any shape (flattened). NaN
            entries (frames without an estimate) are skipped; infinities are kept
            and propagate.

    Returns:
        An :class:`ErrorStats`; with no non-NaN entry, count 0 and NaN fields.
    """
    e = np.asarray(errors, dtype=np.float64).ravel()
    e = e[~np.isnan(e)]
    if e.size == 0:
        nan = math.nan
        return ErrorStats(0, nan, nan, nan, nan, nan)
    return ErrorStats(
        count=int(e.size),
        rmse_m=float(np.sqrt(np.mean(e * e))),
        mean_m=float(np.mean(e)),
        median_m=float(np.median(e)),
        std_m=float(np.std(e)),
        max_m=float(np.max(e)),
    )


# ---------------------------------------------------------------------------------------------
# Absolute position error (evo_ape, translation part, in 3-D or projected onto the xy plane)


@dataclass(frozen=True, eq=False)
class ApeResult:
    """The outcome of :func:`ape`.

    Attributes:
        stats: statistics of ``errors_m``.
        errors_m: (K,) distance of each matched estimate, after alignment, to its reference sample:
            in D dimensions, or in x and y alone when ``plane`` is "xy".
        est_index: (K,) int64 index of each matched estimate into the inputs ``t_est``/``p_est``.
        ref_index: (K,) int64 index of its reference sample into ``t_ref``/``p_ref``.
        alignment: "none", "se3", "sim3" or "origin".
        max_dt_s: the association tolerance used, seconds.
        rotation: (D, D) rotation of the alignment (identity unless se3/sim3).
        translation_m: (D,) translation of the alignment, metres.
        scale: scale of the alignment (1 unless sim3).
        aligned_position_m: (K, D) matched estimates after alignment.
        plane: "xy" when the errors were measured after projecting onto the xy plane, else None.

    Convention:
        The alignment maps the estimate's frame into the reference's:
        ``p_ref ~= scale * rotation @ p_est + translation_m`` (a ``ref_from_est``
        similarity). D is 2 or 3, that of the inputs.
    """

    stats: ErrorStats
    errors_m: np.ndarray
    est_index: np.ndarray
    ref_index: np.ndarray
    alignment: str
    max_dt_s: float
    rotation: np.ndarray
    translation_m: np.ndarray
    scale: float
    aligned_position_m: np.ndarray
    plane: str | None = None

    @property
    def kind(self) -> str:
        """"horizontal" (projected onto the xy plane, or 2-D input) or "3d"."""
        return "horizontal" if self.plane == "xy" or self.aligned_position_m.shape[1] == 2 else "3d"

    def describe(self) -> str:
        """One line saying what was computed, for a report or a plot title."""
        what = ("horizontal APE (east/north, metres; evo_ape --project_to_plane xy)" if self.kind == "horizontal"
                else "3-D APE (metres; evo_ape's translation part)")
        return (f"{what}, nearest-timestamp association within {self.max_dt_s:g} s, "
                f"alignment: {_ALIGNMENT_NAMES[self.alignment]}")


def _times(owner: str, name: str, value) -> np.ndarray:
    t = np.asarray(value, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"{owner}: {name} must have shape (N,) (got {t.shape})")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"{owner}: {name}[{bad[0]}] is not finite ({t[bad[0]]})")
    step = np.flatnonzero(np.diff(t) <= 0)
    if step.size:
        i = int(step[0]) + 1
        raise ValueError(f"{owner}: {name} must increase strictly ({name}[{i}] = {t[i]} after {t[i - 1]})")
    return t


def _positions(owner: str, name: str, value, n: int, t_name: str, dim: int | None) -> np.ndarray:
    p = np.asarray(value, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] != n or p.shape[1] not in (2, 3) or (dim is not None and p.shape[1] != dim):
        want = f"({n}, {dim})" if dim is not None else f"({n}, 2) or ({n}, 3)"
        raise ValueError(f"{owner}: {name} must have shape {want}, one row per {t_name} (got {p.shape})")
    return p


def _nearest_in_time(t_query: np.ndarray, t_target: np.ndarray, max_dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices (query, target) of each query time and its nearest target time, where within max_dt_s.

    Both arrays increase strictly. An exact tie goes to the earlier target, as
    np.argmin over the differences does in evo.
    """
    if len(t_query) == 0 or len(t_target) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    right = np.searchsorted(t_target, t_query)
    left = np.clip(right - 1, 0, len(t_target) - 1)
    right = np.clip(right, 0, len(t_target) - 1)
    dt_left = np.abs(t_target[left] - t_query)
    dt_right = np.abs(t_target[right] - t_query)
    nearest = np.where(dt_right < dt_left, right, left)
    ok = np.minimum(dt_left, dt_right) <= max_dt_s
    return np.flatnonzero(ok).astype(np.int64), nearest[ok].astype(np.int64)


def umeyama(source, target, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity taking ``source`` points onto ``target`` points (Umeyama, PAMI 1991).

    Minimises ``sum_i |target_i - (scale * rotation @ source_i + translation)|^2``
    over proper rotations (det = +1; a reflection is never returned), a
    translation and, when ``with_scale``, a scale.

    Args:
        source: (K, D) points, D = 2 or 3, K >= 1.
        target: (K, D) corresponding points.
        with_scale: also fit a scale; otherwise scale is 1.

    Returns:
        ``(rotation (D, D), translation (D,), scale)``, a ``target_from_source`` similarity.

    Raises:
        ValueError: for mismatched shapes, or ``with_scale`` with all source points equal.
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] not in (2, 3) or dst.shape != src.shape or len(src) == 0:
        raise ValueError(f"umeyama: source and target must both have shape (K, 2) or (K, 3), K >= 1 "
                         f"(got {src.shape} and {dst.shape})")
    mean_src = src.mean(axis=0)
    mean_dst = dst.mean(axis=0)
    src_c = src - mean_src
    dst_c = dst - mean_dst
    covariance = dst_c.T @ src_c / len(src)
    u, singular, vt = np.linalg.svd(covariance)
    sign = np.ones(src.shape[1])
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[-1] = -1.0  # the best orthogonal matrix is a reflection: take the best rotation instead
    rotation = (u * sign) @ vt
    scale = 1.0
    if with_scale:
        variance = float(np.mean(np.einsum("ij,ij->i", src_c, src_c)))
        if not variance > 0.0:
            raise ValueError("umeyama: with_scale needs source points that are not all equal")
        scale = float(np.dot(singular, sign) / variance)
    translation = mean_dst - scale * rotation @ mean_src
    return rotation, translation, scale


def ape(t_est, p_est, t_ref, p_ref, *, alignment: str = "none", max_dt_s: float = 0.01,
        project_to_plane: str | None = None) -> ApeResult:
    """Absolute position error of an estimated trajectory, as evo's ``evo_ape`` computes its translation part.

    1. Association, as evo's ``sync.associate_trajectories``: each sample of the
       shorter trajectory (the estimate when both have the same length) is paired
       with the sample of the other nearest in time, and kept if they differ by at
       most ``max_dt_s`` (evo's default ``--t_max_diff`` is 0.01 s). There is no
       interpolation. Estimates with a non-finite position are dropped first.
    2. Alignment of the matched estimates onto the matched reference samples:

       - ``"none"``: none (evo_ape's default);
       - ``"se3"``: Umeyama rigid alignment (``evo_ape --align``);
       - ``"sim3"``: Umeyama with scale (``evo_ape --align --correct_scale``);
       - ``"origin"``: a translation making the first matched pair coincide
         (``--align_origin``; evo also rotates by the first poses' orientations,
         which positions alone do not carry).
    3. Projection, with ``project_to_plane="xy"``: as ``evo_ape
       --project_to_plane xy``, both trajectories are projected onto the xy
       plane *after* the alignment, which evo computes on the full positions
       (``evo/main_ape.py``: "Projection is done after potential 3D alignment &
       transformation steps"). So for (N, 3) inputs the alignment is a 3-D
       Umeyama fit and only the errors are horizontal; that differs from
       fitting in 2-D on (N, 2) inputs.
    4. Errors: the Euclidean distance of each aligned estimate to its reference
       sample, in 3-D for (N, 3) inputs (in x and y alone when projected) and
       2-D for (N, 2) inputs.

    Args:
        t_est: (N,) estimate times, seconds, finite and strictly increasing.
        p_est: (N, D) estimated positions, metres, D = 2 or 3; NaN rows are dropped.
        t_ref: (M,) reference times, seconds, finite and strictly increasing.
        p_ref: (M, D) reference positions, metres, finite.
        alignment: "none", "se3", "sim3" or "origin".
        max_dt_s: largest time difference of an associated pair, seconds, >= 0.
        project_to_plane: None (errors in all D dimensions) or "xy" (errors in
            x and y after the alignment; ENU's east/north).

    Returns:
        An :class:`ApeResult`.

    Raises:
        ValueError: for wrong shapes, non-finite or non-increasing times, a
            non-finite reference, an unknown alignment or plane, a bad ``max_dt_s``,
            no associated pair, or "sim3" with all matched estimates at one point.

    Convention:
        Metres and seconds; both trajectories in one metric frame (e.g. ENU)
        unless an alignment is asked for. The result's alignment is ``ref_from_est``.
    """
    owner = "ape"
    if alignment not in ALIGNMENTS:
        raise ValueError(f"{owner}: alignment must be one of {', '.join(ALIGNMENTS)} (got {alignment!r})")
    if project_to_plane is not None and project_to_plane not in PLANES:
        raise ValueError(f"{owner}: project_to_plane must be None or one of {', '.join(PLANES)} "
                         f"(got {project_to_plane!r})")
    max_dt = float(max_dt_s)
    if not (math.isfinite(max_dt) and max_dt >= 0.0):
        raise ValueError(f"{owner}: max_dt_s must be finite and >= 0 (got {max_dt_s!r})")
    t_est = _times(owner, "t_est", t_est)
    t_ref = _times(owner, "t_ref", t_ref)
    p_est = _positions(owner, "p_est", p_est, len(t_est), "t_est", None)
    p_ref = _positions(owner, "p_ref", p_ref, len(t_ref), "t_ref", p_est.shape[1])
    bad = np.flatnonzero(~np.isfinite(p_ref).all(axis=1))
    if bad.size:
        raise ValueError(f"{owner}: p_ref must be finite (row {bad[0]} is {p_ref[bad[0]].tolist()})")

    valid = np.flatnonzero(np.isfinite(p_est).all(axis=1))
    t_valid = t_est[valid]
    if len(t_valid) > len(t_ref):
        ref_index, k = _nearest_in_time(t_ref, t_valid, max_dt)
    else:
        k, ref_index = _nearest_in_time(t_valid, t_ref, max_dt)
    est_index = valid[k]
    if len(est_index) == 0:
        raise ValueError(f"{owner}: no estimate (of {len(valid)} with a finite position) lies within "
                         f"max_dt_s={max_dt:g} s of a reference sample; do t_est and t_ref share one clock?")

    est = p_est[est_index]
    ref = p_ref[ref_index]
    dim = est.shape[1]
    rotation, translation, scale = np.eye(dim), np.zeros(dim), 1.0
    if alignment in ("se3", "sim3"):
        try:
            rotation, translation, scale = umeyama(est, ref, with_scale=alignment == "sim3")
        except ValueError:
            raise ValueError(f"{owner}: alignment 'sim3' needs matched estimates that are not all at one point "
                             f"({len(est)} matched)") from None
    elif alignment == "origin":
        translation = ref[0] - est[0]
    aligned = scale * est @ rotation.T + translation
    difference = aligned - ref
    if project_to_plane == "xy":
        difference = difference[:, :2]  # evo zeroes z of both trajectories: the same distances
    errors = np.linalg.norm(difference, axis=1)
    return ApeResult(
        stats=error_stats(errors),
        errors_m=errors,
        est_index=est_index,
        ref_index=ref_index,
        alignment=alignment,
        max_dt_s=max_dt,
        rotation=rotation,
        translation_m=translation,
        scale=float(scale),
        aligned_position_m=aligned,
        plane=project_to_plane,
    )


def ape_summary(t_s, position_m, truth_t, truth_m, *, alignment: str = "none",
                max_dt_s: float = APE_MAX_DT_S) -> dict:
    """:func:`ape` as a JSON-ready dict: the horizontal figure and, for 3-D positions, the 3-D one.

    - ``"horizontal"``: the error in east/north. For (N, 3) positions it is
      evo's ``evo_ape tum ref est [--align [--correct_scale]] --project_to_plane xy``:
      the alignment is fitted in 3-D, then both are projected onto the xy plane
      (:func:`ape` with ``project_to_plane="xy"``). With alignment "none" or
      "origin" the height plays no part, so the horizontal figure is computed
      on the first two columns and an estimate with a NaN height still counts.
      For (N, 2) positions it is :func:`ape` in 2-D.
    - ``"3d"`` (for (N, 3) positions only): the error in 3-D, evo's default
      ``evo_ape tum ref est [--align ...]``. Estimates with a NaN height are left out.

    Each holds the figures of :meth:`ErrorStats.to_dict` (``count``, ``rmse_m``,
    ``mean_m``, ``median_m``, ``std_m``, ``max_m``). Where :func:`ape` refuses
    its input (e.g. no estimate within ``max_dt_s`` of a truth time: two
    clocks), the whole dict holds ``error``, the message, instead; where only
    the 3-D figure is refused, ``"3d"`` holds ``error``.

    Returns:
        ``{"description": str, "horizontal": {...}, "3d": {...}}``, or ``{"error": str}``.

    Convention:
        As :func:`ape`: metres and seconds, one frame (ENU: x east, y north,
        z up) and one clock for both.
    """
    position = np.asarray(position_m, dtype=np.float64)
    truth = np.asarray(truth_m, dtype=np.float64)
    three_d = position.ndim == 2 and position.shape[1] == 3 and truth.ndim == 2 and truth.shape[1] == 3
    try:
        if three_d and alignment in ("se3", "sim3"):
            horizontal = ape(t_s, position, truth_t, truth, alignment=alignment, max_dt_s=max_dt_s,
                             project_to_plane="xy")
        elif three_d:
            horizontal = ape(t_s, position[:, :2], truth_t, truth[:, :2], alignment=alignment, max_dt_s=max_dt_s)
        else:
            horizontal = ape(t_s, position, truth_t, truth, alignment=alignment, max_dt_s=max_dt_s)
    except ValueError as exc:
        return {"error": str(exc)}
    summary: dict = {"description": _ape_description(horizontal, three_d),
                     "horizontal": horizontal.stats.to_dict()}
    if three_d:
        try:
            summary["3d"] = ape(t_s, position, truth_t, truth, alignment=alignment, max_dt_s=max_dt_s).stats.to_dict()
        except ValueError as exc:
            summary["3d"] = {"error": str(exc)}
    return summary


def _ape_description(result: ApeResult, three_d: bool) -> str:
    text = (f"APE as evo_ape computes its translation part: nearest-timestamp association within "
            f"{result.max_dt_s:g} s, alignment: {_ALIGNMENT_NAMES[result.alignment]}")
    if result.alignment in ("se3", "sim3") and three_d:
        text += " fitted on the 3-D positions"
    text += "; horizontal: the distance in east/north after the alignment (evo_ape --project_to_plane xy)"
    if three_d:
        text += "; 3d: the distance in 3-D (evo_ape's default)"
    return text


def evaluate_run(estimates: Mapping[str, GeoPositions], polyline_lat_lon_deg, frame: LocalFrame, *,
                 truth_t=None, truth_enu=None, alignment: str = "none", max_dt_s: float = APE_MAX_DT_S) -> dict:
    """A run's metrics per source of estimates, as a JSON-ready dict (``gsvloc evaluate``).

    For each source, in the order of ``estimates``:

    - ``"polyline"`` (where a polyline is given): :func:`error_stats` of
      :func:`polyline_errors`, the paper's metric (:data:`POLYLINE_METRIC`);
    - ``"ape"`` (where timestamped truth is given and the source has an estimate):
      :func:`ape_summary` of the positions against the truth's,
      nearest-timestamp association within ``max_dt_s`` and ``alignment``:
      ``"horizontal"`` and, with a 3-D truth, ``"3d"``.

    Args:
        estimates: ``{source: GeoPositions}``, e.g. :func:`gsvloc.readers.read_run_estimates`.
            A NaN latitude or longitude gives no error. A NaN height is taken as 0
            for the east/north coordinates; such an estimate counts in the horizontal
            APE (except with a 3-D "se3"/"sim3" alignment) but not in the 3-D one.
        polyline_lat_lon_deg: (M, 2) ground-truth route (lat_deg, lon_deg), or None.
        frame: the local ENU frame of ``truth_enu`` and of the polyline distances.
        truth_t: (K,) times of the ground truth, seconds, on the estimates' clock, or None.
        truth_enu: (K, 3) or (K, 2) ground-truth positions in ENU about ``frame``, metres, or None.
        alignment: the APE's alignment, one of :data:`ALIGNMENTS`.
        max_dt_s: the APE's association tolerance, seconds.

    Returns:
        ``{source: {"polyline": {...}, "ape": {...}}}`` of Python numbers, NaN as None.

    Raises:
        ValueError: an unknown alignment, ``truth_t`` without ``truth_enu`` (or the
            reverse) or a ``truth_enu`` of the wrong shape, or a bad polyline or
            estimate for :func:`polyline_errors`. A clock problem of the APE is
            reported in its entry (``error``), not raised.

    Convention:
        WGS-84 (lat_deg, lon_deg, alt_m) estimates, ENU about ``frame`` for the
        truth; metres and seconds. The polyline errors are horizontal; the APE
        is horizontal and 3-D.
    """
    owner = "evaluate_run"
    if alignment not in ALIGNMENTS:
        raise ValueError(f"{owner}: alignment must be one of {', '.join(ALIGNMENTS)} (got {alignment!r})")
    if (truth_t is None) != (truth_enu is None):
        raise ValueError(f"{owner}: truth_t and truth_enu must be given together (got "
                         f"{'truth_t' if truth_enu is None else 'truth_enu'} alone)")
    truth_en = None
    if truth_enu is not None:
        truth_en = np.asarray(truth_enu, dtype=np.float64)
        if truth_en.ndim != 2 or truth_en.shape[1] not in (2, 3):
            raise ValueError(f"{owner}: truth_enu must have shape (K, 2) or (K, 3) (got {truth_en.shape})")
    sources = {}
    for source, est in estimates.items():
        entry = {}
        if polyline_lat_lon_deg is not None:
            entry["polyline"] = error_stats(polyline_errors(est.lat_deg, est.lon_deg, polyline_lat_lon_deg,
                                                            frame)).to_dict()
        if truth_en is not None and len(est):
            alt = np.asarray(est.alt_m, dtype=np.float64)
            enu = frame.to_enu(est.lat_deg, est.lon_deg, np.nan_to_num(alt)).reshape(-1, 3)
            enu[np.isnan(alt), 2] = np.nan
            entry["ape"] = ape_summary(est.t_s, enu[:, :truth_en.shape[1]], truth_t, truth_en,
                                       alignment=alignment, max_dt_s=max_dt_s)
        sources[source] = entry
    return sources


def evaluation_lines(sources: Mapping[str, dict], alignment: str = "none") -> list[str]:
    """One line per source of :func:`evaluate_run`'s result: the polyline figures and the APE RMSEs."""
    lines = []
    for source, entry in sources.items():
        p = entry.get("polyline", {"count": 0})
        line = f"{source:<10} {p['count']:5d} estimates"
        if p["count"]:
            line += (f": RMSE {p['rmse_m']:.2f} m, mean {p['mean_m']:.2f}, median {p['median_m']:.2f}, "
                     f"std {p['std_m']:.2f}, max {p['max_m']:.2f}")
        figures = entry.get("ape", {})
        horizontal, three_d = figures.get("horizontal", {}), figures.get("3d", {})
        if horizontal.get("count"):
            line += f"; APE ({alignment}) horizontal RMSE {horizontal['rmse_m']:.2f} m"
            if three_d.get("count"):
                line += f", 3-D {three_d['rmse_m']:.2f} m"
        lines.append(line)
    return lines
