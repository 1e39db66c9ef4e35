"""VO geometry on synthetic tracks: the Sampson distance, the refinement on all inliers, corners in low contrast."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import gsvloc
from gsvloc import vo
from gsvloc.geometry import exp_so3, skew

pytestmark = [pytest.mark.unit]

# Unequal focal lengths, so that a normalisation by one focal length would show.
CAMERA = gsvloc.Camera(500.0, 540.0, 321.0, 239.0, 640, 480)


def angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def direction_deg(t: np.ndarray, u: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(t @ u / (np.linalg.norm(t) * np.linalg.norm(u)), -1.0, 1.0))))


def street(rng, num_points=500, noise_px=0.5, outlier_fraction=0.15):
    """Tracks of a forward step with a slight turn: points 4-60 m ahead, pixel noise, gross outliers.

    Returns (rotation, unit translation) of cam_b_from_cam_a, xy_a, xy_b and the outlier mask.
    """
    rotation = exp_so3(np.radians([0.3, 2.0, 0.1]))
    centre_b = np.array([0.05, 0.02, 1.0])  # camera b's centre in camera a, metres
    translation = -rotation @ centre_b
    k = CAMERA.K
    xy_a, xy_b = [], []
    while len(xy_a) < num_points:
        depth = rng.uniform(4.0, 60.0)
        pixel = rng.uniform([0, 0], [CAMERA.width, CAMERA.height])
        p_a = depth * np.linalg.solve(k, [pixel[0], pixel[1], 1.0])
        p_b = rotation @ p_a + translation
        if p_b[2] <= 0.5:
            continue
        uv = (k @ p_b)[:2] / p_b[2]
        if not (0 <= uv[0] < CAMERA.width and 0 <= uv[1] < CAMERA.height):
            continue
        xy_a.append(pixel)
        xy_b.append(uv)
    xy_a = np.array(xy_a) + rng.normal(0.0, noise_px, (num_points, 2))
    xy_b = np.array(xy_b) + rng.normal(0.0, noise_px, (num_points, 2))
    outlier = rng.random(num_points) < outlier_fraction
    xy_b[outlier] += rng.uniform(-40.0, 40.0, (int(outlier.sum()), 2))
    return rotation, translation / np.linalg.norm(translation), xy_a, xy_b, outlier


def test_sampson_distance_is_the_textbook_one_in_pixels():
    rng = np.random.default_rng(0)
    rotation, t, xy_a, xy_b, outlier = street(rng, num_points=200)
    got = vo.sampson_distance_px(rotation, t, xy_a, xy_b, CAMERA)
    # Hartley and Zisserman (11.9) on the fundamental matrix, in pixels.
    k_inv = np.linalg.inv(CAMERA.K)
    f = k_inv.T @ skew(t) @ rotation @ k_inv
    xa = np.column_stack([xy_a, np.ones(len(xy_a))])
    xb = np.column_stack([xy_b, np.ones(len(xy_b))])
    fx, ftx = xa @ f.T, xb @ f
    expected = np.sum(xb * fx, axis=1) / np.sqrt(fx[:, 0] ** 2 + fx[:, 1] ** 2 + ftx[:, 0] ** 2 + ftx[:, 1] ** 2)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    # In pixels: with 0.5 px of noise on each coordinate, the distance of a true track is 0.5 px RMS (one of the
    # four noise directions leaves the epipolar constraint).
    rms = np.sqrt(np.mean(got[~outlier] ** 2))
    assert 0.4 < rms < 0.6


def test_refinement_converges_from_a_poor_start_and_drops_the_outliers():
    rng = np.random.default_rng(1)
    rotation, t, xy_a, xy_b, outlier = street(rng)
    start_r = exp_so3(np.radians([0.5, -0.4, 0.3])) @ rotation
    start_t = t + np.array([0.06, -0.04, 0.0])  # about 4 degrees off
    start_t /= np.linalg.norm(start_t)
    r, t_est, inliers = vo.refine_relative_motion(start_r, start_t, xy_a, xy_b, CAMERA, max_error_px=1.0, max_rounds=10)
    assert angle_deg(r.T @ rotation) < 0.05
    assert direction_deg(t_est, t) < 1.0
    assert np.linalg.norm(t_est) == pytest.approx(1.0)
    assert inliers.dtype == bool and inliers.shape == (len(xy_a),)
    # The inliers are those of the true motion (a gross outlier can land near its epipolar line: that one stays).
    true_inliers = np.abs(vo.sampson_distance_px(rotation, t, xy_a, xy_b, CAMERA)) <= 1.0
    assert np.mean(inliers == true_inliers) > 0.95  # tracks near 1 px may fall either side
    assert np.count_nonzero(inliers & outlier) < 0.1 * np.count_nonzero(outlier)
    # Without rounds the start comes back as it is.
    r0, t0, _ = vo.refine_relative_motion(start_r, start_t, xy_a, xy_b, CAMERA, max_rounds=0)
    np.testing.assert_allclose(r0, start_r)
    np.testing.assert_allclose(t0, start_t)


def test_refinement_rejects_bad_input():
    rotation, t, xy_a, xy_b, _ = street(np.random.default_rng(3), num_points=20)
    with pytest.raises(ValueError, match="refine_relative_motion: rotation"):
        vo.refine_relative_motion(rotation[:2], t, xy_a, xy_b, CAMERA)
    with pytest.raises(ValueError, match="translation_dir"):
        vo.refine_relative_motion(rotation, np.zeros(3), xy_a, xy_b, CAMERA)
    with pytest.raises(ValueError, match="same N"):
        vo.refine_relative_motion(rotation, t, xy_a, xy_b[:-1], CAMERA)
    bad = xy_b.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        vo.refine_relative_motion(rotation, t, xy_a, bad, CAMERA)
    with pytest.raises(ValueError, match="max_error_px"):
        vo.refine_relative_motion(rotation, t, xy_a, xy_b, CAMERA, max_error_px=0.0)
    with pytest.raises(ValueError, match="max_rounds"):
        vo.refine_relative_motion(rotation, t, xy_a, xy_b, CAMERA, max_rounds=-1)
    with pytest.raises(ValueError, match="max_refine_rounds"):
        vo.VoOptions(max_refine_rounds=-1).check()


def test_refined_motion_is_more_accurate_than_ransacs_minimal_sample():
    rotation_err = {0: [], 10: []}
    direction_err = {0: [], 10: []}
    for seed in range(12):
        rotation, t, xy_a, xy_b, _ = street(np.random.default_rng(100 + seed))
        for rounds in (0, 10):
            motion, mask = vo.motion_from_tracks(xy_a.astype(np.float32), xy_b.astype(np.float32), CAMERA,
                                                 vo.VoOptions(max_refine_rounds=rounds))
            assert motion.ok and mask.shape == (len(xy_a),) and motion.num_inliers == np.count_nonzero(mask)
            rotation_err[rounds].append(angle_deg(motion.rotation.T @ rotation))
            direction_err[rounds].append(direction_deg(motion.translation_dir, t))
    assert np.median(direction_err[10]) < 0.7 * np.median(direction_err[0])
    assert np.median(rotation_err[10]) < np.median(rotation_err[0])
    assert max(direction_err[10]) < 1.5


def test_corners_reach_low_contrast_cells():
    # Left half: a texture at a tenth of the contrast of the right half (asphalt in shade beside a lit facade).
    rng = np.random.default_rng(2)
    texture = cv2.GaussianBlur(rng.normal(0.0, 1.0, (480, 640)), (0, 0), 1.5)
    contrast = np.where(np.arange(640) < 320, 4.0, 40.0)  # grey levels (standard deviation)
    image = np.clip(128.0 + texture / texture.std() * contrast, 0, 255).astype(np.uint8)
    options = vo.VoOptions()
    corners = vo.detect_corners(image, options)
    assert 0.9 * options.max_corners <= len(corners) <= options.max_corners
    # Each grid cell keeps its strongest corners: the dim half holds its share (a FAST threshold of 20 finds none).
    assert np.count_nonzero(corners[:, 0] < 320) >= 0.4 * len(corners)
