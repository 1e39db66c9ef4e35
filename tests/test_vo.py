"""Monocular VO on real KITTI frames against their ground truth; AR-pose interpolation and scale."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import gsvloc
from gsvloc import vo
from gsvloc.readers import rotation_from_quat_wxyz

from conftest import SHARED_DATA, shared_file

pytestmark = [pytest.mark.integration, pytest.mark.realdata]

KITTI = SHARED_DATA / "kitti06"
# Rectified intrinsics of KITTI sequences 04-12 (both the grey and the colour camera).
CAMERA = gsvloc.Camera(707.0912, 707.0912, 601.8873, 183.1104, 1226, 370)


@pytest.fixture(scope="module")
def truth():
    return gsvloc.read_kitti_poses(shared_file(KITTI / "poses.txt"), shared_file(KITTI / "times.txt"))


def image(camera: str, i: int) -> np.ndarray:
    out = cv2.imread(str(shared_file(KITTI / f"{camera}_{i:06d}.png")), cv2.IMREAD_UNCHANGED)
    assert out is not None
    return out


def cam_b_from_cam_a(truth, a: int, b: int):
    ra, rb = rotation_from_quat_wxyz(truth.quat_wxyz[a]), rotation_from_quat_wxyz(truth.quat_wxyz[b])
    return rb.T @ ra, rb.T @ (truth.position_m[a] - truth.position_m[b])


def angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def direction_error_deg(t: np.ndarray, t_truth: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(t @ t_truth / (np.linalg.norm(t) * np.linalg.norm(t_truth)), -1, 1))))


def plain_opencv_recipe(image_a: np.ndarray, image_b: np.ndarray):
    """What a user writes first: FAST and KLT with OpenCV's defaults, 5-point RANSAC (0.999, 1 px), recoverPose."""
    grey_a, grey_b = (cv2.cvtColor(i, cv2.COLOR_BGR2GRAY) if i.ndim == 3 else i for i in (image_a, image_b))
    p0 = cv2.KeyPoint_convert(cv2.FastFeatureDetector.create().detect(grey_a)).reshape(-1, 1, 2).astype(np.float32)
    p1, status, _ = cv2.calcOpticalFlowPyrLK(grey_a, grey_b, p0, None)
    tracked = status.reshape(-1) == 1
    a, b = p0.reshape(-1, 2)[tracked].astype(np.float64), p1.reshape(-1, 2)[tracked].astype(np.float64)
    e, mask = cv2.findEssentialMat(a, b, CAMERA.K, method=cv2.RANSAC, prob=0.999, threshold=1.0)
    _, r, t, _ = cv2.recoverPose(e, a, b, CAMERA.K, mask=mask)
    return r, t.reshape(3)


# Every pair of the shared KITTI frames: consecutive frames of both cameras and the 2-frame gap.
KITTI_PAIRS = [("image_0", 12, 13), ("image_2", 12, 13), ("image_2", 13, 14), ("image_2", 12, 14)]


@pytest.mark.parametrize("camera,a,b", KITTI_PAIRS)
def test_relative_motion_meets_the_vo_limits_on_every_kitti_pair(truth, camera, a, b):
    image_a, image_b = image(camera, a), image(camera, b)
    motion = vo.relative_motion(image_a, image_b, CAMERA)
    assert motion.status == "ok"
    r, t = cam_b_from_cam_a(truth, a, b)
    rotation_err, direction_err = angle_deg(motion.rotation.T @ r), direction_error_deg(motion.translation_dir, t)
    assert rotation_err < 0.1
    assert direction_err < 0.8
    # At least as good as the plain recipe on the translation direction, the error that VO gets wrong.
    r_plain, t_plain = plain_opencv_recipe(image_a, image_b)
    plain_direction_err = direction_error_deg(t_plain, t)
    assert direction_err <= plain_direction_err, (direction_err, plain_direction_err)
    assert np.linalg.norm(motion.translation_dir) == pytest.approx(1.0)
    assert motion.num_inliers >= 100 and motion.num_inliers <= motion.num_tracks


def test_the_two_kitti_cameras_agree_with_each_other(truth):
    # The grey and the colour camera see the same motion 12 -> 13 through different sensors: their estimates agree
    # far better than either agrees with the ground truth (GNSS/INS, about 1 cm over the 1.19 m step).
    grey = vo.relative_motion(image("image_0", 12), image("image_0", 13), CAMERA)
    colour = vo.relative_motion(image("image_2", 12), image("image_2", 13), CAMERA)
    assert angle_deg(grey.rotation.T @ colour.rotation) < 0.02
    assert direction_error_deg(grey.translation_dir, colour.translation_dir) < 0.2


def test_sequence_with_ar_scale_follows_the_ground_truth(truth):
    # The ground truth plays the AR poses: only its translation norms are used, as scale.
    odometry = vo.VisualOdometry(CAMERA, scale=truth)
    steps = [odometry.add(image("image_2", i), float(truth.t_s[i])) for i in (12, 13, 14)]
    assert [s.status for s in steps] == ["ok", "ok", "ok"]
    r0 = rotation_from_quat_wxyz(truth.quat_wxyz[12])
    for step, i in zip(steps, (12, 13, 14)):
        expected = r0.T @ (truth.position_m[i] - truth.position_m[12])  # in the first camera's frame
        assert np.linalg.norm(step.center_m - expected) < 0.1
        assert angle_deg(step.world_from_cam.T @ (r0.T @ rotation_from_quat_wxyz(truth.quat_wxyz[i]))) < 0.3
    assert steps[2].scale_m == pytest.approx(np.linalg.norm(truth.position_m[14] - truth.position_m[13]))
    poses = vo.poses_from_steps(steps)
    assert poses.position_m.shape == (3, 3)


def test_failures_are_statuses_and_bad_input_raises():
    grey = image("image_0", 12)
    blank = np.zeros_like(grey)
    assert vo.relative_motion(blank, blank, CAMERA).status == "too_few_features"
    assert vo.relative_motion(grey, grey, CAMERA).status == "no_motion"
    noise = np.random.default_rng(0).integers(0, 256, grey.shape, dtype=np.uint8)
    assert vo.relative_motion(grey, noise, CAMERA).status != "ok"
    with pytest.raises(ValueError, match="uint8"):
        vo.relative_motion(grey.astype(np.float32), grey, CAMERA)
    with pytest.raises(ValueError, match="camera is 1226x370"):
        vo.relative_motion(grey[:100], grey[:100], CAMERA)
    with pytest.raises(TypeError, match="closest field is 'min_inliers'"):
        vo.relative_motion(grey, grey, CAMERA, {"min_inlier": 3})
    odometry = vo.VisualOdometry(CAMERA)
    odometry.add(grey, 1.0)
    with pytest.raises(ValueError, match="increase"):
        odometry.add(grey, 1.0)
    step = odometry.add(blank, 2.0)  # nothing to track: a status, and the pose stays
    assert step.status != "ok" and np.allclose(step.center_m, 0.0)


def test_interpolate_poses_slerps():
    rz = lambda deg: np.array([[np.cos(np.radians(deg)), -np.sin(np.radians(deg)), 0],  # noqa: E731
                               [np.sin(np.radians(deg)), np.cos(np.radians(deg)), 0], [0, 0, 1]])
    q = gsvloc.readers.quat_wxyz_from_rotation(np.stack([rz(0.0), rz(90.0), rz(-170.0)]))
    series = gsvloc.types.PoseSeries(np.array([0.0, 1.0, 2.0]), np.array([[0, 0, 0], [2, 0, 0], [2, 4, 0.0]]), q)
    position, quat = vo.interpolate_poses(series, [0.0, 0.25, 1.0, 1.5])
    np.testing.assert_allclose(position, [[0, 0, 0], [0.5, 0, 0], [2, 0, 0], [2, 2, 0]], atol=1e-12)
    rotations = rotation_from_quat_wxyz(quat)
    np.testing.assert_allclose(rotations[1], rz(22.5), atol=1e-12)
    np.testing.assert_allclose(rotations[2], rz(90.0), atol=1e-12)
    # 90 -> -170 deg is 100 deg the short way round (through 180), halfway at 140.
    np.testing.assert_allclose(rotations[3], rz(140.0), atol=1e-12)
    assert vo.translation_norm_between(series, 0.0, 1.5) == pytest.approx(np.hypot(2.0, 2.0))
    with pytest.raises(ValueError, match="within"):
        vo.interpolate_poses(series, [2.5])
    with pytest.raises(ValueError, match="within"):
        vo.interpolate_poses(series, [np.nan])


def test_ar_scale_from_the_real_arkit_log():
    arkit = gsvloc.read_arkit_logger(shared_file(SHARED_DATA / "arkit" / "ARKit_camera_pose.txt"))
    t = arkit.t_s
    mid = 0.5 * (t[100] + t[101])
    norm = vo.translation_norm_between(arkit, t[100], mid)
    assert norm == pytest.approx(0.5 * np.linalg.norm(arkit.position_m[101] - arkit.position_m[100]), rel=1e-9)
    whole = vo.translation_norm_between(arkit, t[0], t[-1])
    assert whole == pytest.approx(np.linalg.norm(arkit.position_m[-1] - arkit.position_m[0]), rel=1e-12)
