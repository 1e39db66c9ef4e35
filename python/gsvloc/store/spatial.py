"""The store's spatial index: ECEF ground points and the look-ups behind ``PanoramaStore.near``.

Both indexes answer the same question, "which panoramas may lie within ``reach`` metres
of an ECEF point", with candidate arrays (row ids, pano ids, ECEF points); the exact
distance test and the ordering are common to both. The R*Tree lives in the store file
(table ``panorama_rtree``); the k-d tree is built in memory from the stored points.

Convention:
    ECEF metres of each position projected to zero ellipsoidal height on WGS-84;
    distances are straight-line chords between such points (see :mod:`gsvloc.store`).
"""

from __future__ import annotations

import math
import sqlite3

import numpy as np
import pymap3d

from gsvloc.store.schema import _RTREE_CANDIDATES

_FIRST_RADIUS_M = 64.0  # first radius of the expanding k-nearest search
_RADIUS_GROWTH = 4.0
_MAX_CHORD_M = 2.0 * 6378137.0 + 1.0  # above the largest chord between two ground points
_CANDIDATE_MARGIN_M = 1e-3  # widens index look-ups beyond the exact radius against rounding
_TIE_RESOLUTION_M = 1e-6  # distances equal to this resolution are ties, ordered by pano_id

Candidates = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(row ids int64 (n,), pano ids str (n,), ECEF metres (n, 3)) of index hits."""


def _ecef_ground(lat_deg, lon_deg) -> np.ndarray:
    """ECEF coordinates in metres, shape (..., 3), of positions at zero ellipsoidal height."""
    lat = np.asarray(lat_deg, dtype=np.float64)
    x, y, z = pymap3d.geodetic2ecef(lat, np.asarray(lon_deg, dtype=np.float64), np.zeros_like(lat), deg=True)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def _candidate_arrays(rows: list[tuple]) -> Candidates:
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0, dtype=str), np.zeros((0, 3))
    ids, pano_ids, x, y, z = zip(*rows)
    return np.array(ids, np.int64), np.array(pano_ids, dtype=str), np.column_stack((x, y, z))


def _check_query_number(name: str, value, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not lo <= float(value) <= hi:  # NaN fails the comparison too
        span = f">= {lo:g}" if hi == math.inf else f"in [{lo:g}, {hi:g}]"
        raise ValueError(f"PanoramaStore.near: {name} must be a number {span} (got {value!r})")
    return float(value)


def _rtree_candidates(conn: sqlite3.Connection, query: np.ndarray, reach: float) -> Candidates:
    """The panoramas whose R*Tree box meets the cube of half-side ``reach`` about ``query``."""
    bounds = [v for q in query for v in (q + reach, q - reach)]
    rows = conn.execute(_RTREE_CANDIDATES, bounds).fetchall()
    return _candidate_arrays(rows)


def _build_kdtree(conn: sqlite3.Connection) -> tuple:
    """(cKDTree or None when empty, ids, pano_ids, ecef) of every stored panorama."""
    try:
        from scipy.spatial import cKDTree
    except ImportError:
        raise ImportError("PanoramaStore: this SQLite has no R*Tree module and SciPy, the fallback "
                          "spatial index, is not installed (pip install scipy)") from None
    ids, pano_ids, ecef = _candidate_arrays(conn.execute(
        "SELECT id, pano_id, ecef_x_m, ecef_y_m, ecef_z_m FROM panoramas").fetchall())
    return cKDTree(ecef) if len(ids) else None, ids, pano_ids, ecef


def _kdtree_candidates(kdtree: tuple, query: np.ndarray, reach: float) -> Candidates:
    """The panoramas of ``kdtree`` (as :func:`_build_kdtree` makes it) within ``reach`` of ``query``."""
    tree, ids, pano_ids, ecef = kdtree
    hits = np.asarray(tree.query_ball_point(query, reach) if tree is not None else [], dtype=np.int64)
    return ids[hits], pano_ids[hits], ecef[hits]


def _keep_within(candidates: Candidates, query: np.ndarray, radius_m: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ids, pano_ids, distance_m) of those ``candidates`` within ``radius_m`` of ``query``."""
    ids, pano_ids, ecef = candidates
    distance_m = np.sqrt(np.sum((ecef - query) ** 2, axis=1))
    keep = distance_m <= radius_m
    return ids[keep], pano_ids[keep], distance_m[keep]


def _nearest_first(pano_ids: np.ndarray, distance_m: np.ndarray, k: int | None) -> np.ndarray:
    """Indices of the ``k`` nearest (all for None), ties at the micrometre ordered by pano_id."""
    return np.lexsort((pano_ids, np.round(distance_m / _TIE_RESOLUTION_M)))[:k]
