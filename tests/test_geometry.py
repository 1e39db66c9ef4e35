"""Pose-stage geometry through the bindings: triangulation from panoramas, camera pose from points."""

from __future__ import annotations

import numpy as np
import pytest

import gsvloc

pytestmark = [pytest.mark.bindings]


def pano_bearings(points, center, heading_deg, width=2048, noise_px=0.0, rng=None):
    """Bearings (panorama frame) of ENU points, through pixel coordinates like a real detection."""
    uv = gsvloc.pano_pixel_from_enu_direction(points - center, width, width // 2, heading_deg)
    if noise_px:
        uv = uv + rng.normal(0.0, noise_px, uv.shape)
    return gsvloc.enu_direction_from_pano_pixel(uv, width, width // 2, 0.0)


def test_triangulate_then_localize_a_frame():
    rng = np.random.default_rng(0)
    # Facade points on both sides of a street running north, two panoramas 10 m apart.
    n = 80
    side = np.where(rng.random(n) < 0.5, -9.0, 9.0)
    points = np.c_[side + rng.uniform(-0.5, 0.5, n), rng.uniform(15, 45, n), rng.uniform(0.5, 12, n)]
    centers = np.array([[0.5, 0.0, 2.5], [-0.8, 10.0, 2.5]])
    headings = np.array([3.0, 358.0])
    rotations = np.stack([gsvloc.enu_from_pano(h) for h in headings])
    bearings = [pano_bearings(points, c, h, noise_px=0.3, rng=rng) for c, h in zip(centers, headings)]
    triangulated = []
    for i in range(n):
        t = gsvloc.triangulate_from_panoramas(centers, rotations, np.stack([bearings[0][i], bearings[1][i]]))
        assert t.status == "ok", t.status
        triangulated.append(t.point_enu)
    triangulated = np.array(triangulated)
    err = np.linalg.norm(triangulated - points, axis=1)
    assert np.median(err) < 0.3
    # A phone camera between the panoramas sees the same points.
    camera = gsvloc.Camera.from_fov(60.0, 640, 480)
    center = np.array([0.2, 5.0, 1.3])
    enu_from_cam = gsvloc.enu_from_virtual_cam(2.0, -1.0, 0.5)
    p_cam = (points - center) @ enu_from_cam
    pixels = (p_cam[:, :2] / p_cam[:, 2:]) * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    visible = (p_cam[:, 2] > 0) & (pixels[:, 0] >= 0) & (pixels[:, 0] < 640) & (pixels[:, 1] >= 0) & (pixels[:, 1] < 480)
    assert visible.sum() > 20
    result = gsvloc.estimate_camera_pose(triangulated[visible], pixels[visible], camera)
    assert result.status == "ok"
    assert np.linalg.norm(result.center_enu - center) < 0.5
    angle = np.degrees(np.arccos(np.clip((np.trace(result.enu_from_cam.T @ enu_from_cam) - 1) / 2, -1, 1)))
    assert angle < 1.0
    assert result.rms_reprojection_px < 3.0


def test_bad_geometry_is_a_status_not_an_exception():
    centers = np.array([[0.0, 0.0, 2.5], [0.01, 0.0, 2.5]])
    rotations = np.stack([np.eye(3), np.eye(3)])
    far = np.array([0.0, 500.0, 0.0])
    bearings = np.stack([(far - c) / np.linalg.norm(far - c) for c in centers])
    assert gsvloc.triangulate_from_panoramas(centers, rotations, bearings).status == "low_parallax"
    camera = gsvloc.Camera.from_fov(60.0, 640, 480)
    assert gsvloc.estimate_camera_pose(np.zeros((3, 3)), np.zeros((3, 2)), camera).status == "too_few_points"
    line = np.c_[np.zeros(20), np.arange(20.0) + 10, np.zeros(20)]
    assert gsvloc.estimate_camera_pose(line, np.c_[np.full(20, 320.0), np.arange(20.0) * 5], camera).status != "ok"


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="same N"):
        gsvloc.triangulate_from_panoramas(np.zeros((2, 3)), np.stack([np.eye(3)] * 3), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="rotation matrix"):
        gsvloc.triangulate_from_panoramas(np.zeros((2, 3)), np.stack([np.eye(3) * 2] * 2), np.eye(3)[:2])
    with pytest.raises(ValueError, match="unit vector"):
        gsvloc.triangulate_from_panoramas(np.zeros((2, 3)), np.stack([np.eye(3)] * 2), np.ones((2, 3)))
    camera = gsvloc.Camera.from_fov(60.0, 640, 480)
    with pytest.raises(ValueError, match="same N"):
        gsvloc.estimate_camera_pose(np.zeros((5, 3)), np.zeros((4, 2)), camera)
    with pytest.raises(ValueError, match="not finite"):
        gsvloc.estimate_camera_pose(np.full((8, 3), np.nan), np.zeros((8, 2)), camera)
    with pytest.raises(ValueError, match="confidence"):
        gsvloc.estimate_camera_pose(np.zeros((8, 3)), np.zeros((8, 2)), camera, gsvloc.PnpOptions(confidence=1.0))


def test_local_frame_agrees_with_an_independent_geodesy_library():
    import pymap3d

    frame = gsvloc.LocalFrame(50.1109, 8.6821, 112.0)  # Frankfurt
    rng = np.random.default_rng(0)
    lat = 50.1109 + rng.normal(0.0, 0.02, 500)
    lon = 8.6821 + rng.normal(0.0, 0.02, 500)
    alt = rng.normal(100.0, 20.0, 500)
    enu = frame.to_enu(lat, lon, alt)
    reference = np.stack(pymap3d.geodetic2enu(lat, lon, alt, 50.1109, 8.6821, 112.0, deg=True), axis=-1)
    np.testing.assert_allclose(enu, reference, atol=1e-6)
    back = frame.to_geodetic(enu)
    np.testing.assert_allclose(back[0], lat, atol=1e-10)
    np.testing.assert_allclose(back[1], lon, atol=1e-10)
    np.testing.assert_allclose(back[2], alt, atol=1e-6)
    ecef = gsvloc._core.ecef_from_geodetic(np.column_stack([lat, lon, alt]))
    np.testing.assert_allclose(ecef, np.stack(pymap3d.geodetic2ecef(lat, lon, alt, deg=True), axis=-1), atol=1e-6)
    np.testing.assert_allclose(gsvloc._core.geodetic_from_ecef(ecef)[:, 0], lat, atol=1e-10)
    # Shapes follow the inputs; an unknown position stays unknown; a latitude beyond the pole is an error.
    assert frame.to_enu(50.0, 8.0).shape == (3,) and frame.to_enu(lat.reshape(20, 25), lon.reshape(20, 25)).shape \
        == (20, 25, 3)
    assert frame.to_geodetic(np.zeros((0, 2)))[0].shape == (0,)
    assert np.isnan(frame.to_enu(np.nan, 8.0)).all()
    with pytest.raises(ValueError, match="latitude must be in"):
        frame.to_enu(91.0, 8.0)
