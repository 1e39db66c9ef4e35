"""Repeated facades: a second, competing pose among a fix's outlier tracks, and the filter's gates along and
across the track that keep such a fix from pulling the state one facade bay along the street."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import gsvloc
from gsvloc import fusion
from gsvloc.fusion import measurements
from gsvloc.fusion.state import POSITION
from gsvloc.fusion.update import UpdateReport
from gsvloc.localize import LocalizeOptions, Prior
from gsvloc.localize.matching import Tracks
from gsvloc.localize.pose import solve
from gsvloc.localize.result import PanoramaUse
from gsvloc.localize.views import Nearby
from gsvloc.outputs import update_consistency

pytestmark = pytest.mark.unit

CAMERA = gsvloc.Camera(500.0, 500.0, 320.0, 240.0, 640, 480)
PANO_X_M = (-10.0, 0.0, 10.0, 20.0)  # panoramas along a street that runs east, at y = 0
FRAME_CENTER = np.array([3.0, 0.5, 1.5])  # the phone camera, looking north at the facades
BAY_M = 3.0  # the window bay: the repeated facade's matches agree on a pose this far east


def _pixels(points: np.ndarray, center: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (with 0.5 px noise) of ``points`` seen by the camera at ``center`` looking north; and which are in view."""
    cam_from_enu = gsvloc.enu_from_virtual_cam(0.0, 0.0, 0.0).T
    p = (points - center) @ cam_from_enu.T
    uv = np.column_stack([CAMERA.fx * p[:, 0] / p[:, 2] + CAMERA.cx, CAMERA.fy * p[:, 1] / p[:, 2] + CAMERA.cy])
    uv += rng.normal(0.0, 0.5, uv.shape)
    inside = (p[:, 2] > 1.0) & (uv[:, 0] > 0) & (uv[:, 0] < CAMERA.width) & (uv[:, 1] > 0) & (uv[:, 1] < CAMERA.height)
    return uv, inside


def _tracks(num_true: int, num_shifted: int, seed: int = 0) -> Tracks:
    """Tracks of a frame in four panoramas: ``num_true`` matches of the true pose and ``num_shifted`` matches of
    a facade whose windows repeat, each matched one bay along in the frame (consistent with a pose one bay east)."""
    rng = np.random.default_rng(seed)
    centers = np.array([[x, 0.0, 2.5] for x in PANO_X_M])
    rotations = np.repeat(np.eye(3)[None], len(centers), axis=0)
    xy, obs_frame, obs_pano, obs_bearing = [], [], [], []
    for count, shift in ((num_true, 0.0), (num_shifted, BAY_M)):
        kept = 0
        while kept < count:
            point = np.array([rng.uniform(-6.0, 14.0), rng.uniform(9.0, 16.0), rng.uniform(0.5, 9.0)])
            # The frame sees the point where the true camera sees the point one bay back: a pose one bay east.
            uv, inside = _pixels(point[None] - [shift, 0.0, 0.0], FRAME_CENTER, rng)
            if not inside[0]:
                continue
            feature = len(xy)
            xy.append(uv[0])
            for p, c in enumerate(centers):
                d = point - c
                obs_frame.append(feature)
                obs_pano.append(p)
                obs_bearing.append(d / np.linalg.norm(d))
            kept += 1
    origin = gsvloc.LocalFrame(50.11, 8.68, 0.0)
    lat, lon, _ = origin.to_geodetic(FRAME_CENTER)
    prior = Prior(float(lat), float(lon), 0.0, 5.0, 5.0)
    panoramas = [(SimpleNamespace(pano_id=f"p{p}"), float(np.linalg.norm(c[:2] - FRAME_CENTER[:2])))
                 for p, c in enumerate(centers)]
    nearby = Nearby(prior, 50.0, panoramas, 0, origin, True, centers, rotations)
    uses = tuple(PanoramaUse(f"p{p}", d, 0.0, 0, 0, 0, 0) for p, (_, d) in enumerate(panoramas))
    return Tracks(CAMERA, nearby, uses, SimpleNamespace(xy=np.array(xy, np.float32)), np.array(obs_frame),
                  np.array(obs_pano), np.array(obs_bearing), {"geometry": 0.0})


OPTIONS = LocalizeOptions(min_common_panoramas=2, use_prior_position=False)


def test_a_repeated_facade_gives_a_second_competing_pose():
    result = solve(_tracks(40, 25), OPTIONS)
    assert result.ok, result.message
    assert result.ambiguous and "ambiguous" in result.message
    # The pose with more inliers is the result, the repeated facade's the competitor.
    assert np.linalg.norm(result.center_enu - FRAME_CENTER) < 0.3
    assert np.linalg.norm(result.competing_center_enu - (FRAME_CENTER + [BAY_M, 0.0, 0.0])) < 0.3
    assert result.num_inliers >= 35 and 20 <= result.competing_num_inliers <= 25
    assert result.num_tracks == 65
    # Its covariance holds both poses: about a bay along the street, the solver's across it.
    c = result.ambiguity_covariance()
    assert math.sqrt(c[0, 0]) > 0.9 * BAY_M
    assert c[1, 1] == pytest.approx(result.position_covariance[1, 1], abs=0.01)
    assert "a second pose" in result.summary()
    round_trip = type(result).from_dict(result.to_dict())
    assert np.allclose(round_trip.competing_center_enu, result.competing_center_enu)
    # Without the search, or without a second set of matches, nothing competes.
    assert not solve(_tracks(40, 25), LocalizeOptions(min_common_panoramas=2, use_prior_position=False,
                                                      competing_pose=False)).ambiguous
    clean = solve(_tracks(40, 0), OPTIONS)
    assert clean.ok and not clean.ambiguous
    assert np.all(np.isnan(clean.competing_center_enu))
    assert np.allclose(clean.ambiguity_covariance(), clean.position_covariance)


def test_the_pose_with_more_inliers_wins_whichever_the_solve_found_first():
    result = solve(_tracks(20, 45, seed=1), OPTIONS)
    assert result.ok and result.ambiguous
    assert np.linalg.norm(result.center_enu - (FRAME_CENTER + [BAY_M, 0.0, 0.0])) < 0.3
    assert np.linalg.norm(result.competing_center_enu - FRAME_CENTER) < 0.3
    assert result.num_inliers > result.competing_num_inliers


def _filter_on_a_street(sigma_m: float = 0.3) -> fusion.InsEkf:
    """A filter driving north at 10 m/s at the origin, its position known to ``sigma_m``."""
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.array([0.0, 10.0, 0.0]), 0.0)
    ekf.covariance[POSITION, :] = ekf.covariance[:, POSITION] = 0.0
    ekf.covariance[POSITION, POSITION] = np.eye(3) * sigma_m ** 2
    return ekf


def _fix(ekf, offset_m, sigma_m: float, **kwargs) -> UpdateReport:
    cov = np.diag([sigma_m ** 2, sigma_m ** 2, 4.0])
    camera = np.asarray(offset_m, float)
    return ekf.update_streetview(camera, np.eye(3), cov, np.eye(3), np.zeros(3), **kwargs)


def test_a_fix_one_bay_along_the_track_is_rejected_by_its_along_track_gate():
    # 3.5 m ahead along the street with a 0.9 m fix sigma: the joint 3-dof gate (NIS 13.6 < 16.3) lets it pass.
    joint = _filter_on_a_street()
    report = _fix(joint, [0.0, 3.5, 0.0], 0.9)
    assert report.accepted and report.dof == 3
    along = _filter_on_a_street()
    report = _fix(along, [0.0, 3.5, 0.0], 0.9, track_gates=True)
    assert not report.accepted and report.reason.startswith("along-track gate")
    assert np.allclose(along.position_m, 0.0)
    # The same offset across the track is caught by the cross-track gate; a fix that fits passes both.
    assert _fix(_filter_on_a_street(), [3.5, 0.0, 0.0], 0.9, track_gates=True).reason.startswith("cross-track gate")
    assert _fix(_filter_on_a_street(), [0.4, 0.5, 0.0], 0.9, track_gates=True).accepted


def test_an_ambiguous_fix_moves_the_state_across_the_track_only():
    ekf = _filter_on_a_street(sigma_m=1.0)
    # A fix 3 m ahead and 1 m to the right, with a competing pose a bay behind it, along the street.
    fix = np.array([1.0, 3.0, 0.0])
    solver = np.diag([0.2 ** 2, 0.2 ** 2, 1.0])
    d = np.array([0.0, -BAY_M, 0.0])
    report = ekf.update_streetview(fix, np.eye(3), solver + np.outer(d, d), np.eye(3), np.zeros(3), track_gates=True)
    assert report.accepted
    assert abs(ekf.position_m[1]) < 0.5 * 3.0  # along: less than half of the way (1.0 m^2 against ~9 m^2)
    assert ekf.position_m[0] == pytest.approx(1.0, abs=0.1)  # across: nearly all of it


def test_correlated_fixes_are_weighed_as_fewer_independent_ones():
    assert measurements.correlation_inflation(math.inf, 10.0) == 1.0  # a first fix
    assert measurements.correlation_inflation(5.0, 0.0) == 1.0  # taken as independent
    rho = math.exp(-0.5)
    assert measurements.correlation_inflation(5.0, 10.0) == pytest.approx((1 + rho) / (1 - rho))
    assert measurements.correlation_inflation(0.0, 10.0) == pytest.approx(measurements.correlation_inflation(0.1, 10.0))
    assert measurements.correlation_inflation(0.0, 10.0) > 100.0  # a standstill: nearly nothing new
    # The gain weighs with the inflated noise, the gate tests the fix's own.
    a, b = _filter_on_a_street(1.0), _filter_on_a_street(1.0)
    ra = _fix(a, [0.0, 1.0, 0.0], 0.5)
    rb = _fix(b, [0.0, 1.0, 0.0], 0.5, inflation=4.0)
    assert ra.accepted and rb.accepted and rb.nis == pytest.approx(ra.nis)
    assert 0.0 < b.position_m[1] < a.position_m[1]
    # 1.0 / (1.0 + 0.25) of the way against 1.0 / (1.0 + 1.0)
    assert a.position_m[1] == pytest.approx(0.8, abs=0.01) and b.position_m[1] == pytest.approx(0.5, abs=0.01)


def test_a_fix_that_fits_badly_within_the_gate_pulls_less_under_student_t_noise():
    # The same fix, Gaussian and Student-t (3 dof): where it fits (NIS within its dimension) the two updates are
    # the same; a fix 4 m off, its sigma and the state's 1 m, passes the gate (NIS 8.0 < 16.3) but, with t noise,
    # is weighed with its noise (3 + 8) / (3 + 3) times larger and moves the state less.
    for offset, same in (([0.3, 0.4, 0.0], True), ([0.0, 4.0, 0.0], False)):
        a, b = _filter_on_a_street(1.0), _filter_on_a_street(1.0)
        ra = _fix(a, offset, 1.0)
        rb = _fix(b, offset, 1.0, robust_dof=3.0)
        assert ra.accepted and rb.accepted and rb.nis == ra.nis
        if same:
            assert ra.nis < 3 and np.array_equal(a.position_m, b.position_m)
            assert np.array_equal(a.covariance, b.covariance)
        else:
            assert ra.nis == pytest.approx(8.0)
            assert 0.0 < b.position_m[1] < a.position_m[1]
            # 4 m times 1 / (1 + 1) of the way against 1 / (1 + 11 / 6)
            assert a.position_m[1] == pytest.approx(2.0, abs=0.02) and b.position_m[1] == pytest.approx(24 / 17, abs=0.02)
            assert np.linalg.eigvalsh(b.covariance[POSITION, POSITION] - a.covariance[POSITION, POSITION]).min() > 0
    # Refused before the fix touches the state: no panorama offset is added for it.
    ekf = _filter_on_a_street(1.0)
    with pytest.raises(ValueError, match="robust_dof"):
        _fix(ekf, [0.0, 0.0, 0.0], 1.0, robust_dof=-1.0, panoramas=(("a", np.eye(3)),), pano_sigma_m=0.5)
    assert not ekf.panorama_ids


def test_consistency_of_the_updates_is_summarised_per_kind():
    # NIS values spread exactly as chi2(2) (its quantiles: -2 ln(1 - p)), then four times too large.
    chi2_2 = -2.0 * np.log(1.0 - (np.arange(400) + 0.5) / 400)
    reports = [UpdateReport(float(i), "streetview", float(v), True, dof=2) for i, v in enumerate(chi2_2)]
    reports += [UpdateReport(400.0, "streetview", 40.0, False, dof=2, reason="along-track gate: nis 20 > 10.8")]
    reports += [UpdateReport(float(i), "gps", float(v), True, dof=2) for i, v in enumerate(4.0 * chi2_2[::8])]
    summary = update_consistency(reports)
    sv, gps = summary["streetview"], summary["gps"]
    assert sv["accepted"] == 400 and sv["rejected"] == 1 and sv["rejected_by"] == {"along-track gate": 1}
    low, high = sv["band_per_dof"]
    assert low < 1.0 < high and low < sv["nis_per_dof"] < high  # consistent
    assert sv["in_gate_fraction"] == pytest.approx(0.95, abs=0.03)
    assert gps["nis_per_dof"] > gps["band_per_dof"][1]  # four times too confident: outside the band
