"""Evaluation metrics: distance to a polyline, the paper's geodetic error, error statistics, APE and a run's metrics.

Expected values are worked out by hand in the comments.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gsvloc import cli
from gsvloc.evaluate import (
    POLYLINE_METRIC,
    ErrorStats,
    along_cross_track_errors,
    ape,
    ape_summary,
    distance_to_polyline,
    error_stats,
    evaluate_run,
    evaluation_lines,
    polyline_errors,
    umeyama,
)
from gsvloc.geo import LocalFrame
from gsvloc.readers import read_comma2k19, read_run_estimates
from gsvloc.sequence import open_drive
from gsvloc.types import GeoPositions

from conftest import SHARED_DATA

pytestmark = [pytest.mark.unit]

ELL = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]  # east 10 m, then north 10 m


def _one(point, polyline):
    d, i = distance_to_polyline([point], polyline)
    return float(d[0]), int(i[0])


# ---------------------------------------------------------------------------------------------
# distance_to_polyline


def test_point_beyond_a_segment_end_is_measured_to_the_end_vertex():
    # (13, 4) lies past (10, 0) along the segment: the distance is |(3, 4)| = 5.
    assert _one([13.0, 4.0], [[0.0, 0.0], [10.0, 0.0]]) == (pytest.approx(5.0), 0)


def test_point_on_a_vertex_is_at_zero_and_the_lower_segment_wins_the_tie():
    assert _one([10.0, 0.0], ELL) == (0.0, 0)
    assert _one([10.0, 10.0], ELL) == (0.0, 1)
    assert _one([0.0, 0.0], ELL) == (0.0, 0)


def test_point_before_the_first_segment_is_measured_to_the_first_vertex():
    # (-3, -4) projects before (0, 0): distance |(-3, -4)| = 5.
    assert _one([-3.0, -4.0], ELL) == (pytest.approx(5.0), 0)


def test_one_segment_polyline_gives_the_perpendicular_distance():
    # The segment (0, 0)-(8, 6) has direction (0.8, 0.6) and normal (-0.6, 0.8); the point
    # (4, 3) + 5 * (-0.6, 0.8) = (1, 7) is 5 m off the segment's middle.
    assert _one([1.0, 7.0], [[0.0, 0.0], [8.0, 6.0]]) == (pytest.approx(5.0), 0)
    assert _one([4.0, 2.0], [[0.0, 0.0], [10.0, 0.0]]) == (pytest.approx(2.0), 0)


def test_single_point_polyline_is_a_point():
    d, i = distance_to_polyline([[4.0, 5.0], [1.0, 1.0], [-2.0, 1.0]], [[1.0, 1.0]])
    assert d.tolist() == pytest.approx([5.0, 0.0, 3.0])
    assert i.tolist() == [0, 0, 0]


def test_repeated_vertices_are_allowed():
    d, i = distance_to_polyline([[5.0, 3.0], [12.0, 5.0]], [[0.0, 0.0], [0.0, 0.0], [10.0, 0.0], [10.0, 0.0]])
    assert d.tolist() == pytest.approx([3.0, math.hypot(2.0, 5.0)])
    assert i.tolist() == [1, 1]  # segment 0 and 2 have zero length; the ties go to segment 1


def test_nearest_segment_need_not_touch_the_nearest_vertex():
    # The point (0, 0) is 2 m from the vertex (0, -2), whose two segments also come within
    # 2 m; the long first segment from (-50, 1) to (50, 1) passes 1 m away, with both its
    # vertices ~50 m off. A nearest-vertex shortcut would answer 2.
    polyline = [[-50.0, 1.0], [50.0, 1.0], [50.0, -2.0], [0.0, -2.0], [0.0, -50.0]]
    assert _one([0.0, 0.0], polyline) == (pytest.approx(1.0), 0)


def _brute_force(points, polyline):
    """Point by point, segment by segment, with scalar arithmetic."""
    distances, index = [], []
    for px, py in points:
        best = (math.inf, -1)
        for s in range(max(1, len(polyline) - 1)):
            ax, ay = polyline[s]
            bx, by = polyline[s + 1] if len(polyline) > 1 else polyline[s]
            dx, dy = bx - ax, by - ay
            length2 = dx * dx + dy * dy
            t = 0.0 if length2 == 0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / length2))
            ex, ey = (px - bx, py - by) if t == 1.0 else (px - (ax + t * dx), py - (ay + t * dy))
            d2 = ex * ex + ey * ey
            if d2 < best[0]:  # strict: a tie keeps the lower segment
                best = (d2, s)
        distances.append(math.sqrt(best[0]))
        index.append(best[1])
    return np.array(distances), np.array(index)


def test_chunked_result_equals_a_brute_force_loop():
    rng = np.random.default_rng(7)
    polyline = np.cumsum(rng.normal(0.0, 5.0, size=(60, 2)), axis=0)
    points = rng.uniform(polyline.min(0) - 20, polyline.max(0) + 20, size=(700, 2))
    want_d, want_i = _brute_force(points.tolist(), polyline.tolist())
    for chunk_size in (None, 1, 7, 700, 10_000):
        d, i = distance_to_polyline(points, polyline, chunk_size=chunk_size)
        np.testing.assert_allclose(d, want_d, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(i, want_i)


def test_default_chunking_of_a_large_input_equals_a_segment_by_segment_minimum():
    # N = 20000 points against M = 400 vertices is 8e6 pairs: several default chunks.
    rng = np.random.default_rng(11)
    polyline = np.cumsum(rng.normal(0.0, 3.0, size=(400, 2)), axis=0)
    points = rng.uniform(polyline.min(0), polyline.max(0), size=(20_000, 2))
    d, i = distance_to_polyline(points, polyline)
    want = np.full(len(points), np.inf)
    for a, b in zip(polyline[:-1], polyline[1:]):
        t = np.clip((points - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        want = np.minimum(want, np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1))
    np.testing.assert_allclose(d, want, rtol=0, atol=1e-9)
    assert i.dtype == np.int64 and i.min() >= 0 and i.max() <= 398


def test_no_points_gives_empty_results():
    d, i = distance_to_polyline(np.zeros((0, 2)), ELL)
    assert d.shape == (0,) and i.shape == (0,)


@pytest.mark.parametrize(("points", "polyline", "message"), [
    (np.zeros(2), ELL, r"points must have shape \(N, 2\) \(got \(2,\)\)"),
    (np.zeros((3, 3)), ELL, r"points must have shape \(N, 2\)"),
    (np.zeros((3, 2)), np.zeros((0, 2)), r"polyline must have at least one vertex \(got shape \(0, 2\)\)"),
    (np.zeros((3, 2)), np.zeros((4, 3)), r"polyline must have shape \(M, 2\)"),
    ([[0.0, 0.0], [np.nan, 1.0]], ELL, r"points must be finite \(row 1"),
    ([[0.0, 0.0]], [[0.0, 0.0], [np.inf, 0.0]], r"polyline must be finite \(row 1"),
])
def test_bad_input_raises_a_clear_error(points, polyline, message):
    with pytest.raises(ValueError, match="distance_to_polyline: " + message):
        distance_to_polyline(points, polyline)


def test_bad_chunk_size_raises():
    with pytest.raises(ValueError, match="chunk_size"):
        distance_to_polyline([[0.0, 0.0]], ELL, chunk_size=0)


# ---------------------------------------------------------------------------------------------
# polyline_errors


MERIDIAN = np.column_stack([np.linspace(48.0, 48.01, 11), np.full(11, 11.0)])  # ~1.1 km due north


def test_geodetic_error_of_a_known_displacement():
    # A point 10 m east of the meridian route, made in the ENU frame of a route point.
    lat, lon, _ = LocalFrame(48.005, 11.0).to_geodetic([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    errors = polyline_errors(lat, lon, MERIDIAN)
    assert errors.tolist() == pytest.approx([10.0, 0.0, 3.0], abs=1e-3)
    given = polyline_errors(lat, lon, MERIDIAN, frame=LocalFrame(48.004, 11.001))
    assert given.tolist() == pytest.approx([10.0, 0.0, 3.0], abs=1e-3)


def test_geodetic_error_beyond_the_route_end():
    # 30 m north of the last vertex and 40 m east: 50 m to the end vertex.
    lat, lon, _ = LocalFrame(48.01, 11.0).to_geodetic([[40.0, 30.0]])
    assert polyline_errors(lat, lon, MERIDIAN)[0] == pytest.approx(50.0, abs=1e-3)


def test_nan_estimates_give_nan_errors():
    lat, lon, _ = LocalFrame(48.005, 11.0).to_geodetic([[10.0, 0.0]])
    errors = polyline_errors([np.nan, lat[0], lat[0]], [11.0, lon[0], np.nan], MERIDIAN)
    assert np.isnan(errors[0]) and np.isnan(errors[2])
    assert errors[1] == pytest.approx(10.0, abs=1e-3)
    assert np.isnan(polyline_errors([np.nan], [np.nan], MERIDIAN)).all()


def test_polyline_errors_rejects_bad_input():
    with pytest.raises(ValueError, match=r"polyline_errors: lat_deg and lon_deg must both have shape \(N,\)"):
        polyline_errors([48.0, 48.0], [11.0], MERIDIAN)
    with pytest.raises(ValueError, match=r"polyline_errors: polyline_lat_lon_deg must be finite"):
        polyline_errors([48.0], [11.0], [[48.0, 11.0], [np.nan, 11.0]])
    with pytest.raises(ValueError, match=r"polyline_errors: lat_deg/lon_deg row 1 is \(95.0, 11.0\)"):
        polyline_errors([48.0, 95.0], [11.0, 11.0], MERIDIAN)


# ---------------------------------------------------------------------------------------------
# error_stats


def test_error_stats_of_three_and_four():
    # rmse = sqrt((9 + 16) / 2) = sqrt(12.5); mean = median = 3.5; std = 0.5 (ddof 0).
    for errors in ([3.0, 4.0], [np.nan, 3.0, np.nan, 4.0]):
        stats = error_stats(errors)
        assert stats == ErrorStats(count=2, rmse_m=pytest.approx(math.sqrt(12.5)), mean_m=pytest.approx(3.5),
                                   median_m=pytest.approx(3.5), std_m=pytest.approx(0.5), max_m=4.0)


def test_error_stats_uses_the_square_in_rmse():
    # sqrt(mean(err^2)) of [1, 9] is sqrt(41) ~ 6.4; the paper's printed sqrt(mean(err)) would give sqrt(5).
    assert error_stats([1.0, 9.0]).rmse_m == pytest.approx(math.sqrt(41.0))


def test_error_stats_of_nothing_is_nan():
    for errors in ([], [np.nan, np.nan]):
        stats = error_stats(errors)
        assert stats.count == 0
        assert all(math.isnan(v) for v in (stats.rmse_m, stats.mean_m, stats.median_m, stats.std_m, stats.max_m))
        assert stats.to_dict() == {"count": 0, "rmse_m": None, "mean_m": None, "median_m": None, "std_m": None,
                                   "max_m": None}


def test_error_stats_to_dict_holds_python_numbers():
    d = error_stats(np.array([3.0, 4.0], dtype=np.float32)).to_dict()
    assert d == {"count": 2, "rmse_m": pytest.approx(math.sqrt(12.5)), "mean_m": 3.5, "median_m": 3.5,
                 "std_m": 0.5, "max_m": 4.0}
    assert all(type(v) in (int, float) for v in d.values())


# ---------------------------------------------------------------------------------------------
# umeyama and ape


def _rotation(axis, angle_rad):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1 - math.cos(angle_rad)) * k @ k


@pytest.fixture()
def reference():
    rng = np.random.default_rng(3)
    t_ref = np.arange(200) * 0.1
    p_ref = np.cumsum(rng.normal(0.0, 1.0, size=(200, 3)), axis=0)
    return t_ref, p_ref


@pytest.mark.parametrize("alignment", ["none", "se3", "sim3", "origin"])
def test_ape_of_identical_trajectories_is_zero(reference, alignment):
    t, p = reference
    result = ape(t, p, t, p, alignment=alignment)
    assert result.stats.count == 200
    assert result.stats.max_m == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_array_equal(result.est_index, np.arange(200))
    np.testing.assert_array_equal(result.ref_index, np.arange(200))


def test_ape_se3_removes_a_rigid_motion(reference):
    t, p_ref = reference
    rotation = _rotation([1.0, 2.0, 3.0], 0.7)
    p_est = p_ref @ rotation.T + [100.0, -50.0, 3.0]
    assert ape(t, p_est, t, p_ref).stats.mean_m > 50.0
    result = ape(t, p_est, t, p_ref, alignment="se3")
    assert result.stats.max_m == pytest.approx(0.0, abs=1e-8)
    np.testing.assert_allclose(result.rotation, rotation.T, atol=1e-10)  # ref_from_est undoes it
    np.testing.assert_allclose(result.aligned_position_m, p_ref, atol=1e-8)
    assert result.scale == 1.0


def test_ape_sim3_alone_removes_a_scale(reference):
    t, p_ref = reference
    p_est = 0.5 * p_ref @ _rotation([0.0, 0.0, 1.0], 1.0).T + [5.0, 5.0, 0.0]
    assert ape(t, p_est, t, p_ref, alignment="se3").stats.rmse_m > 1.0
    result = ape(t, p_est, t, p_ref, alignment="sim3")
    assert result.stats.max_m == pytest.approx(0.0, abs=1e-8)
    assert result.scale == pytest.approx(2.0)


def test_ape_origin_translates_the_first_matched_pair(reference):
    t, p_ref = reference
    shift = np.array([1.0, -2.0, 3.0])
    result = ape(t[5:], p_ref[5:] + shift, t, p_ref, alignment="origin")
    assert result.stats.max_m == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(result.translation_m, -shift)
    assert result.ref_index[0] == 5


def test_se3_never_returns_a_reflection(reference):
    _, p_ref = reference
    mirrored = p_ref * [-1.0, 1.0, 1.0]
    rotation, _, _ = umeyama(mirrored, p_ref)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)


def test_umeyama_hand_example_in_2d():
    # A unit square turned 90 degrees counter-clockwise and moved by (1, 2).
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    turned = square @ np.array([[0.0, -1.0], [1.0, 0.0]]).T + [1.0, 2.0]
    rotation, translation, scale = umeyama(square, turned, with_scale=True)
    np.testing.assert_allclose(rotation, [[0.0, -1.0], [1.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(translation, [1.0, 2.0], atol=1e-12)
    assert scale == pytest.approx(1.0)


def test_ape_in_2d_uses_planar_distances():
    t = np.array([0.0, 1.0, 2.0])
    p_ref = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    result = ape(t, p_ref + [3.0, 4.0], t, p_ref)
    assert result.errors_m.tolist() == pytest.approx([5.0, 5.0, 5.0])
    assert result.rotation.shape == (2, 2) and result.translation_m.shape == (2,)


def test_association_keeps_only_pairs_within_max_dt():
    t_ref = np.arange(11.0)  # 0, 1, ..., 10 s
    p_ref = np.column_stack([t_ref, np.zeros(11), np.zeros(11)])
    t_est = np.array([0.005, 1.5, 3.0, 7.02, 9.99])
    p_est = np.column_stack([t_est, np.ones(5), np.zeros(5)])
    result = ape(t_est, p_est, t_ref, p_ref)
    # 1.5 is 0.5 s from a sample and 7.02 is 0.02 s off; 0.005, 3.0 and 9.99 are within 0.01 s.
    assert result.est_index.tolist() == [0, 2, 4]
    assert result.ref_index.tolist() == [0, 3, 10]
    assert result.errors_m.tolist() == pytest.approx([math.hypot(0.005, 1.0), 1.0, math.hypot(0.01, 1.0)])
    wide = ape(t_est, p_est, t_ref, p_ref, max_dt_s=0.5)
    assert wide.est_index.tolist() == [0, 1, 2, 3, 4]
    assert wide.ref_index.tolist() == [0, 1, 3, 7, 10]  # 1.5 is halfway: the earlier sample, as evo's argmin


def test_association_iterates_the_shorter_trajectory_as_evo():
    # With more estimates than reference samples, each reference sample takes its nearest estimate.
    t_est = np.arange(0.0, 2.001, 0.004)
    p_est = np.zeros((len(t_est), 3))
    t_ref = np.array([0.5, 1.0011])
    result = ape(t_est, p_est, t_ref, np.zeros((2, 3)))
    assert result.ref_index.tolist() == [0, 1]
    assert t_est[result.est_index].tolist() == pytest.approx([0.5, 1.0])


def test_nan_estimates_are_dropped_before_association(reference):
    t, p = reference
    p_est = p.copy()
    p_est[[3, 10]] = np.nan
    result = ape(t, p_est, t, p, alignment="se3")
    assert result.stats.count == 198
    assert 3 not in result.est_index and 10 not in result.est_index
    assert result.stats.max_m == pytest.approx(0.0, abs=1e-9)


def test_describe_names_the_alignment(reference):
    t, p = reference
    assert ape(t, p, t, p, alignment="se3").describe() == (
        "3-D APE (metres; evo_ape's translation part), nearest-timestamp association within 0.01 s, "
        "alignment: se3 (Umeyama)")
    assert ape(t, p, t, p, project_to_plane="xy").describe().startswith(
        "horizontal APE (east/north, metres; evo_ape --project_to_plane xy)")
    assert ape(t, p[:, :2], t, p[:, :2]).kind == "horizontal" and ape(t, p, t, p).kind == "3d"
    assert "sim3 (Umeyama with scale)" in ape(t, p, t, p, alignment="sim3", max_dt_s=0.05).describe()
    assert "within 0.05 s" in ape(t, p, t, p, max_dt_s=0.05).describe()
    assert ape(t, p, t, p).describe().endswith("alignment: none")


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"p_est": np.zeros((4, 3))}, r"p_est must have shape \(5, 2\) or \(5, 3\)"),
    ({"p_est": np.zeros((5, 4))}, r"p_est must have shape \(5, 2\) or \(5, 3\)"),
    ({"p_ref": np.zeros((5, 2))}, r"p_ref must have shape \(5, 3\)"),
    ({"t_est": np.zeros((5, 1))}, r"t_est must have shape \(N,\)"),
    ({"t_est": [0.0, 1.0, 1.0, 2.0, 3.0]}, r"t_est must increase strictly \(t_est\[2\] = 1.0 after 1.0\)"),
    ({"t_ref": [0.0, 1.0, np.nan, 3.0, 4.0]}, r"t_ref\[2\] is not finite"),
    ({"p_ref": np.full((5, 3), np.nan)}, r"p_ref must be finite \(row 0"),
    ({"alignment": "SE3"}, r"alignment must be one of none, se3, sim3, origin \(got 'SE3'\)"),
    ({"max_dt_s": -1.0}, r"max_dt_s must be finite and >= 0"),
    ({"project_to_plane": "xz"}, r"project_to_plane must be None or one of xy \(got 'xz'\)"),
    ({"t_ref": np.arange(5.0) + 100.0}, r"no estimate \(of 5 with a finite position\) lies within"),
])
def test_ape_rejects_bad_input(kwargs, message):
    args = {"t_est": np.arange(5.0), "p_est": np.zeros((5, 3)), "t_ref": np.arange(5.0), "p_ref": np.zeros((5, 3))}
    args.update(kwargs)
    alignment = args.pop("alignment", "none")
    max_dt_s = args.pop("max_dt_s", 0.01)
    plane = args.pop("project_to_plane", None)
    with pytest.raises(ValueError, match="ape: " + message):
        ape(**args, alignment=alignment, max_dt_s=max_dt_s, project_to_plane=plane)


# ---------------------------------------------------------------------------------------------
# ape against evo's procedure, computed independently


def _evo_ape_rmse(t_ref, p_ref, t_est, p_est, align: bool, correct_scale: bool, project_xy: bool) -> float:
    """``evo_ape tum ref est [--align [--correct_scale]] [--project_to_plane xy]``, step by step as evo 1.x does it.

    evo/core/sync.py matching_time_indices: for each stamp of the shorter trajectory, the argmin of
    the time differences to the longer one, kept within 0.01 s. evo/core/geometry.py
    umeyama_alignment on the full 3-D positions (m x n matrices, outer-product sum). evo/main_ape.py:
    "Projection is done after potential 3D alignment & transformation steps" (trajectory.project
    zeroes z of every pose of both trajectories). metrics.APE translation_part: the norm of each
    position difference. Written with loops and 4x4 poses, independently of gsvloc.evaluate.
    """
    short_is_est = len(t_est) <= len(t_ref)
    t_short, t_long = (t_est, t_ref) if short_is_est else (t_ref, t_est)
    pairs = []
    for i, stamp in enumerate(t_short):
        diffs = np.abs(np.asarray(t_long) - stamp)
        j = int(np.argmin(diffs))
        if diffs[j] <= 0.01:
            pairs.append((i, j))
    est_ids = [i if short_is_est else j for i, j in pairs]
    ref_ids = [j if short_is_est else i for i, j in pairs]
    x = np.asarray(p_est)[est_ids].T  # 3 x n: the estimate (evo's traj_est.positions_xyz.T)
    y = np.asarray(p_ref)[ref_ids].T
    poses = []
    for column in x.T:
        pose = np.eye(4)
        pose[:3, 3] = column
        poses.append(pose)
    if align:
        m, n = x.shape
        mean_x, mean_y = x.mean(axis=1), y.mean(axis=1)
        sigma_x = 1.0 / n * np.linalg.norm(x - mean_x[:, None]) ** 2
        outer_sum = np.zeros((m, m))
        for k in range(n):
            outer_sum += np.outer(y[:, k] - mean_y, x[:, k] - mean_x)
        u, d, v = np.linalg.svd(outer_sum / n)
        s = np.eye(m)
        if np.linalg.det(u) * np.linalg.det(v) < 0.0:
            s[m - 1, m - 1] = -1
        r = u @ s @ v
        c = 1.0 / sigma_x * np.trace(np.diag(d) @ s) if correct_scale else 1.0
        t = mean_y - c * r @ mean_x
        transform = np.eye(4)
        transform[:3, :3], transform[:3, 3] = r, t
        for pose in poses:
            pose[:3, 3] *= c  # PosePath3D.scale, then transform (left-multiplied)
        poses = [transform @ pose for pose in poses]
    ref_positions = y.T.copy()
    est_positions = np.array([pose[:3, 3] for pose in poses])
    if project_xy:
        ref_positions[:, 2] = 0.0
        est_positions[:, 2] = 0.0
    errors = [np.linalg.norm(e - r) for e, r in zip(est_positions, ref_positions)]
    return float(np.sqrt(np.mean(np.square(errors))))


@pytest.fixture()
def hilly_drive():
    """A 60 s drive at 20 Hz over a road that climbs 8 m, and an estimate tilted, shifted, noisy and on 10 Hz."""
    rng = np.random.default_rng(11)
    t_ref = np.arange(0.0, 60.0, 0.05)
    s = 15.0 * t_ref
    p_ref = np.column_stack([s, 40.0 * np.sin(s / 300.0), 8.0 * np.sin(s / 450.0)])
    t_est = t_ref[::2] + rng.uniform(-0.004, 0.004, len(t_ref[::2]))
    tilt = _rotation([1.0, -0.5, 0.2], 0.05)  # about 3 degrees: the heights leak into east/north
    p_est = (p_ref[::2] @ tilt.T + [1.5, -2.0, 0.7]) * 1.002 + rng.normal(0.0, 0.3, (len(t_est), 3))
    return t_ref, p_ref, t_est, p_est


@pytest.mark.parametrize(("alignment", "align", "correct_scale"),
                         [("none", False, False), ("se3", True, False), ("sim3", True, True)])
def test_ape_summary_matches_evo_procedure_to_the_millimetre(hilly_drive, alignment, align, correct_scale):
    t_ref, p_ref, t_est, p_est = hilly_drive
    summary = ape_summary(t_est, p_est, t_ref, p_ref, alignment=alignment)
    assert summary["horizontal"]["count"] == summary["3d"]["count"] == len(t_est)
    horizontal = _evo_ape_rmse(t_ref, p_ref, t_est, p_est, align, correct_scale, project_xy=True)
    three_d = _evo_ape_rmse(t_ref, p_ref, t_est, p_est, align, correct_scale, project_xy=False)
    assert summary["horizontal"]["rmse_m"] == pytest.approx(horizontal, abs=1e-6)
    assert summary["3d"]["rmse_m"] == pytest.approx(three_d, abs=1e-6)
    assert summary["3d"]["rmse_m"] > summary["horizontal"]["rmse_m"]
    if align:
        # evo fits in 3-D and projects afterwards: a fit on east/north alone differs by millimetres here.
        planar = ape(t_est, p_est[:, :2], t_ref, p_ref[:, :2], alignment=alignment).stats.rmse_m
        assert abs(planar - horizontal) > 1e-3
        assert "fitted on the 3-D positions" in summary["description"]


def test_ape_summary_of_planar_positions_has_no_3d_figure(hilly_drive):
    t_ref, p_ref, t_est, p_est = hilly_drive
    summary = ape_summary(t_est, p_est[:, :2], t_ref, p_ref[:, :2], alignment="se3")
    assert set(summary) == {"description", "horizontal"}
    assert summary["horizontal"]["rmse_m"] == pytest.approx(
        ape(t_est, p_est[:, :2], t_ref, p_ref[:, :2], alignment="se3").stats.rmse_m)
    assert ape_summary(t_est + 100.0, p_est, t_ref, p_ref).keys() == {"error"}


# ---------------------------------------------------------------------------------------------
# along_cross_track_errors


def test_cross_track_is_signed_left_positive_and_along_track_compares_with_the_truth_at_that_time():
    east = [[0.0, 0.0], [100.0, 0.0]]  # a road east: left is north
    truth_t, truth = [0.0, 10.0], [[0.0, 0.0], [100.0, 0.0]]  # 10 m/s
    points = [[12.0, 2.0], [12.0, -3.0], [7.5, 0.0], [50.0, 1.0]]
    t_s = [1.0, 1.0, 1.0, 20.0]  # the truth is at 10 m at 1 s; 20 s is past its end
    station, cross, along = along_cross_track_errors(points, east, t_s, truth_t, truth)
    assert station.tolist() == pytest.approx([12.0, 12.0, 7.5, 50.0])
    assert cross.tolist() == pytest.approx([2.0, -3.0, 0.0, 1.0])
    assert along[:3].tolist() == pytest.approx([2.0, 2.0, -2.5])  # ahead, ahead, behind
    assert math.isnan(along[3])
    # Driving west along the same line, left is south.
    _, cross_west, _ = along_cross_track_errors(points, east[::-1])
    assert cross_west.tolist() == pytest.approx([-2.0, 3.0, 0.0, -1.0])


def test_cross_track_magnitude_is_the_distance_to_the_polyline():
    rng = np.random.default_rng(2)
    polyline = np.cumsum(rng.normal(0.0, 10.0, (30, 2)), axis=0)
    points = polyline[rng.integers(0, 30, 200)] + rng.normal(0.0, 5.0, (200, 2))
    station, cross, along = along_cross_track_errors(points, polyline)
    np.testing.assert_allclose(np.abs(cross), distance_to_polyline(points, polyline)[0], atol=1e-9)
    length = np.sum(np.hypot(*np.diff(polyline, axis=0).T))
    assert np.all((station >= 0.0) & (station <= length + 1e-9)) and np.isnan(along).all()


def test_along_track_on_an_ell_counts_the_arc_length_round_the_corner():
    # Truth at the corner (10, 0) at t = 1; the estimate is 3 m up the second leg then.
    station, cross, along = along_cross_track_errors([[10.5, 3.0]], ELL, [1.0], [0.0, 1.0, 2.0],
                                                     [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    assert station.tolist() == pytest.approx([13.0])
    assert cross.tolist() == pytest.approx([-0.5])  # east of a road heading north: its right
    assert along.tolist() == pytest.approx([3.0])


def test_along_cross_track_errors_handles_nan_and_rejects_bad_input():
    station, cross, along = along_cross_track_errors([[1.0, 1.0], [np.nan, 0.0]], ELL, [0.0, 0.0], [0.0, 1.0],
                                                     [[0.0, 0.0, 5.0], [10.0, 0.0, 5.0]])
    assert cross[0] == pytest.approx(1.0) and along[0] == pytest.approx(1.0)
    assert np.isnan([station[1], cross[1], along[1]]).all()
    with pytest.raises(ValueError, match=r"along_cross_track_errors: points must have shape \(N, 2\)"):
        along_cross_track_errors(np.zeros((2, 3)), ELL)
    with pytest.raises(ValueError, match="t_s, truth_t and truth_points must be given together"):
        along_cross_track_errors([[0.0, 0.0]], ELL, t_s=[0.0])
    with pytest.raises(ValueError, match=r"truth_t must increase strictly"):
        along_cross_track_errors([[0.0, 0.0]], ELL, [0.0], [1.0, 0.0], [[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match=r"truth_points must have one row per truth_t \(2\) \(got 1\)"):
        along_cross_track_errors([[0.0, 0.0]], ELL, [0.0], [0.0, 1.0], [[0.0, 0.0]])


def test_ape_sim3_of_a_single_point_raises():
    with pytest.raises(ValueError, match="ape: alignment 'sim3' needs matched estimates that are not all at one"):
        ape([0.0], [[1.0, 2.0, 3.0]], [0.0], [[0.0, 0.0, 0.0]], alignment="sim3")


# ---------------------------------------------------------------------------------------------
# evaluate_run: a run's metrics per source

RUN_FRAME = LocalFrame(48.0, 11.0, 500.0)
ROUTE = np.column_stack(RUN_FRAME.to_geodetic(np.array([[0.0, 0.0], [100.0, 0.0]]))[:2])  # 100 m east
TRUTH_T = [0.0, 1.0, 2.0]
TRUTH_ENU = [[10.0, 0.0, 0.0], [50.0, 0.0, 0.0], [90.0, 0.0, 0.0]]  # on the route


def _estimates(t_s, enu) -> GeoPositions:
    lat, lon, alt = RUN_FRAME.to_geodetic(np.asarray(enu, dtype=np.float64).reshape(-1, 3))
    return GeoPositions(t_s, lat, lon, alt)


def test_evaluate_run_of_a_known_small_case():
    estimates = {"fused": _estimates([0.0, 1.0], [[10.0, 3.0, 0.0], [50.0, -4.0, 0.0]]),
                 "late": _estimates([100.0], [[90.0, 1.0, 0.0]]),  # another clock: no truth time within 0.01 s
                 "empty": _estimates([], np.zeros((0, 3)))}
    sources = evaluate_run(estimates, ROUTE, RUN_FRAME, truth_t=TRUTH_T, truth_enu=TRUTH_ENU)
    assert list(sources) == ["fused", "late", "empty"]
    # Errors 3 and 4 m, to the route and to the truth at the same times alike:
    # RMSE sqrt((9 + 16) / 2), mean 3.5, median 3.5, std 0.5, max 4.
    figures = {"count": 2, "rmse_m": math.sqrt(12.5), "mean_m": 3.5, "median_m": 3.5, "std_m": 0.5, "max_m": 4.0}
    fused = sources["fused"]
    assert set(fused) == {"polyline", "ape"}
    assert fused["polyline"] == pytest.approx(figures, abs=1e-6)
    assert set(fused["ape"]) == {"description", "horizontal", "3d"}
    assert fused["ape"]["horizontal"] == pytest.approx(figures, abs=1e-6)
    assert fused["ape"]["3d"] == pytest.approx(figures, abs=1e-6)  # at the truth's height: the same
    assert "within 0.01 s, alignment: none" in fused["ape"]["description"]
    assert sources["late"]["polyline"]["max_m"] == pytest.approx(1.0, abs=1e-6)
    assert set(sources["late"]["ape"]) == {"error"} and "max_dt_s=0.01 s" in sources["late"]["ape"]["error"]
    assert sources["empty"] == {"polyline": error_stats([]).to_dict()}  # no estimate: no APE


def test_evaluate_run_alignment_tolerance_and_optional_truth():
    estimates = {"fused": _estimates([0.0, 1.0], [[10.0, 3.0, 0.0], [50.0, -4.0, 0.0]])}
    # origin: shift by (0, -3) so the first pair coincides; the second is then 7 m off.
    aligned = evaluate_run(estimates, ROUTE, RUN_FRAME, truth_t=TRUTH_T, truth_enu=TRUTH_ENU, alignment="origin")
    assert aligned["fused"]["ape"]["horizontal"]["rmse_m"] == pytest.approx(math.sqrt(49.0 / 2.0), abs=1e-6)
    shifted = {"fused": _estimates([0.05, 1.05], [[10.0, 3.0, 0.0], [50.0, -4.0, 0.0]])}
    assert "error" in evaluate_run(shifted, ROUTE, RUN_FRAME, truth_t=TRUTH_T, truth_enu=TRUTH_ENU)["fused"]["ape"]
    assert evaluate_run(shifted, ROUTE, RUN_FRAME, truth_t=TRUTH_T, truth_enu=TRUTH_ENU,
                        max_dt_s=0.1)["fused"]["ape"]["horizontal"]["count"] == 2
    assert set(evaluate_run(estimates, ROUTE, RUN_FRAME)["fused"]) == {"polyline"}
    assert set(evaluate_run(estimates, None, RUN_FRAME, truth_t=TRUTH_T, truth_enu=TRUTH_ENU)["fused"]) == {"ape"}


def test_evaluate_run_counts_an_unknown_height_in_the_horizontal_ape_only():
    known = _estimates([0.0, 1.0], [[10.0, 3.0, 0.0], [50.0, -4.0, 0.0]])
    zero, unknown = (GeoPositions(known.t_s, known.lat_deg, known.lon_deg, np.full(2, h)) for h in (0.0, np.nan))
    runs = [evaluate_run({"s": e}, ROUTE, RUN_FRAME, truth_t=TRUTH_T, truth_enu=TRUTH_ENU) for e in (zero, unknown)]
    assert runs[0]["s"]["polyline"] == runs[1]["s"]["polyline"]
    assert runs[0]["s"]["ape"]["horizontal"] == runs[1]["s"]["ape"]["horizontal"]
    assert runs[0]["s"]["ape"]["3d"]["count"] == 2 and set(runs[1]["s"]["ape"]["3d"]) == {"error"}


def test_evaluate_run_rejects_bad_input():
    estimates = {"fused": _estimates([0.0], [[10.0, 3.0, 0.0]])}
    with pytest.raises(ValueError, match="evaluate_run: alignment must be one of none, se3, sim3, origin"):
        evaluate_run(estimates, ROUTE, RUN_FRAME, alignment="SE3")
    with pytest.raises(ValueError, match="evaluate_run: truth_t and truth_enu must be given together"):
        evaluate_run(estimates, ROUTE, RUN_FRAME, truth_t=TRUTH_T)
    with pytest.raises(ValueError, match=r"evaluate_run: truth_enu must have shape \(K, 2\) or \(K, 3\)"):
        evaluate_run(estimates, ROUTE, RUN_FRAME, truth_t=TRUTH_T, truth_enu=[0.0, 1.0, 2.0])


def test_evaluation_lines_print_the_polyline_figures_and_the_ape():
    estimates = {"fused": _estimates([0.0, 1.0], [[10.0, 3.0, 0.0], [50.0, -4.0, 0.0]]),
                 "empty": _estimates([], np.zeros((0, 3)))}
    sources = evaluate_run(estimates, ROUTE, RUN_FRAME, truth_t=TRUTH_T, truth_enu=TRUTH_ENU)
    assert evaluation_lines(sources, "none") == [
        "fused          2 estimates: RMSE 3.54 m, mean 3.50, median 3.50, std 0.50, max 4.00; "
        "APE (none) horizontal RMSE 3.54 m, 3-D 3.54 m",
        "empty          0 estimates"]


@pytest.mark.cli
@pytest.mark.realdata
@pytest.mark.parametrize("alignment", ["none", "se3"])
def test_cli_evaluate_writes_and_prints_what_evaluate_run_computes(tmp_path, capsys, alignment):
    segment_dir = SHARED_DATA / "comma2k19" / "segment"
    segment = read_comma2k19(segment_dir)
    reference = segment.reference
    enu = reference.position_enu(segment.frame)[::10]
    rng = np.random.default_rng(7)
    rows = ["frame,t_s,source,status,lat_deg,lon_deg,alt_m,message"]
    for i, (t, p) in enumerate(zip(reference.t_s[::10].tolist(), enu)):
        for source, sigma_m, status in (("fused", 0.5, "ok" if i % 7 else "coasting"),
                                        ("gps", 2.0, "dropped" if i % 5 == 0 else "ok")):
            lat, lon, alt = segment.frame.to_geodetic(p + rng.normal(0.0, sigma_m, 3))
            rows.append(f"{i},{t!r},{source},{status},{float(lat)!r},{float(lon)!r},{float(alt)!r},")
        rows.append(f"{i},{t!r},streetview,too_few_matches,,,,no fix")
    frames = tmp_path / "frames.csv"
    frames.write_text("\n".join(rows) + "\n")

    assert cli.main(["evaluate", str(tmp_path), "--truth", str(segment_dir), "--align", alignment]) == 0
    written = json.loads((tmp_path / "evaluation.json").read_text())
    drive = open_drive(segment_dir)
    polyline = np.column_stack(drive.frame.to_geodetic(drive.polyline_enu)[:2])
    sources = evaluate_run(read_run_estimates(frames), polyline, drive.frame, truth_t=drive.truth_t,
                           truth_enu=drive.truth_enu, alignment=alignment)
    assert written == {"run": str(frames), "truth": str(segment_dir), "metric": POLYLINE_METRIC,
                       "sources": json.loads(json.dumps(sources))}
    assert list(sources) == ["fused", "gps"]  # no street-view fix: no entry
    assert sources["gps"]["polyline"]["count"] == len(enu) - len(enu[::5])
    printed = capsys.readouterr().out.splitlines()
    assert printed == evaluation_lines(sources, alignment) + [f"-> {tmp_path / 'evaluation.json'}"]
