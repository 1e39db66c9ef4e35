"""The ray-cast renderer: frames and panoramas of one scene agree with projection."""

from __future__ import annotations

import numpy as np
import pytest

import gsvloc
from gsvloc import _core, reference

pytestmark = [pytest.mark.bindings]


def marker_scene(centres: np.ndarray) -> _core.Scene:
    """Grey ground and walls with a small pure-red square marker centred on each point.

    Each marker faces south (normal -y), 0.4 m wide, on its own backing wall.
    """
    scene = _core.Scene()
    grey = scene.add_texture(np.full((8, 8, 3), 120, np.uint8))
    red = scene.add_texture(np.dstack([np.zeros((8, 8)), np.zeros((8, 8)), np.full((8, 8), 255)]).astype(np.uint8))
    scene.add_quad([-200, -200, 0], [400, 0, 0], [0, 400, 0], grey)
    for c in centres:
        scene.add_quad(c + [-3.0, 0.01, -3.0], [6.0, 0, 0], [0, 0, 6.0], grey)  # backing wall behind
        scene.add_quad(c + [-0.2, 0.0, -0.2], [0.4, 0, 0], [0, 0, 0.4], red)
    return scene


def red_centroid(image: np.ndarray) -> np.ndarray:
    mask = (image[..., 2] > 200) & (image[..., 1] < 60) & (image[..., 0] < 60)
    assert mask.sum() > 20, "marker not visible"
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


MARKERS = np.array([[0.0, 15.0, 3.0], [-6.0, 20.0, 6.0], [7.0, 12.0, 1.5]])


@pytest.mark.parametrize("index", range(len(MARKERS)))
def test_marker_appears_where_projection_says_in_a_frame(index):
    scene = marker_scene(MARKERS[index: index + 1])
    camera = gsvloc.Camera.from_fov(60.0, 640, 480)
    center = np.array([0.5, 0.0, 1.3])
    heading, pitch, roll = 8.0, 4.0, -3.0
    enu_from_cam = gsvloc.enu_from_virtual_cam(heading, pitch, roll)
    image = scene.render_pinhole(camera, enu_from_cam, center)
    p_cam = enu_from_cam.T @ (MARKERS[index] - center)
    want = camera.K @ (p_cam / p_cam[2])
    # A square's pixel centroid sits on its projected centre up to perspective (< 0.3 px here).
    np.testing.assert_allclose(red_centroid(image), want[:2], atol=0.3)


@pytest.mark.parametrize("pano_heading, width", [(0.0, 4096), (37.0, 2048), (-150.0, 8192)])
def test_same_markers_appear_where_projection_says_in_a_panorama(pano_heading, width):
    scene = marker_scene(MARKERS)
    height = width // 2
    center = np.array([1.0, 2.0, 2.5])
    pano = scene.render_panorama(width, height, center, pano_heading)
    for marker in MARKERS:
        u, v = gsvloc.pano_pixel_from_enu_direction(marker - center, width, height, pano_heading)
        # Look only in a window around the prediction (the other markers are elsewhere).
        half = width // 64
        x0, y0 = int(u) - half, int(v) - half
        window = np.roll(pano, -x0, axis=1)[y0: y0 + 2 * half + 1, :2 * half + 1]
        found = red_centroid(window) + [x0, y0]
        found[0] = (found[0] + width) % width
        assert abs(found[0] - u) < 0.5 and abs(found[1] - v) < 0.5, (marker, found, (u, v))


def test_frame_and_panorama_depth_agree_on_shared_points():
    """A point seen by a frame pixel is seen by the panorama at the projected pixel, at the right range."""
    scene = marker_scene(MARKERS)
    camera = gsvloc.Camera.from_fov(70.0, 160, 120)
    frame_center = np.array([0.0, 0.0, 1.3])
    enu_from_cam = gsvloc.enu_from_virtual_cam(5.0, 3.0, 0.0)
    _, depth = scene.render_pinhole(camera, enu_from_cam, frame_center, depth=True)
    rays = reference.camera_rays(camera) @ enu_from_cam.T
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    points = frame_center + rays * depth[..., None]
    finite = np.isfinite(depth)
    pano_center = np.array([2.0, -1.0, 2.5])
    width, height = 2048, 1024
    _, pano_depth = scene.render_panorama(width, height, pano_center, 20.0, depth=True)
    sample = points[finite][::37]
    uv = gsvloc.pano_pixel_from_enu_direction(sample - pano_center, width, height, 20.0)
    col = np.round(uv[:, 0]).astype(int) % width
    row = np.clip(np.round(uv[:, 1]).astype(int), 0, height - 1)
    want = np.linalg.norm(sample - pano_center, axis=1)
    got = pano_depth[row, col]
    # Nearest-pixel sampling moves the ray by up to half a pixel: allow that much range change,
    # and skip points the panorama sees occluded or at a depth edge.
    close = np.abs(got - want) < 0.02 * want + 0.05
    assert close.mean() > 0.95


def test_render_rejects_bad_input():
    scene = marker_scene(MARKERS[:1])
    camera = gsvloc.Camera.from_fov(60.0, 32, 24)
    with pytest.raises(ValueError, match="rotation"):
        scene.render_pinhole(camera, np.eye(3) * 2, [0, 0, 1])
    with pytest.raises(ValueError, match="finite"):
        scene.render_pinhole(camera, np.eye(3), [0, np.nan, 1])
    with pytest.raises(ValueError, match="positive"):
        scene.render_panorama(0, 10, [0, 0, 1])
    with pytest.raises(ValueError, match="HxWx3 uint8"):
        scene.add_texture(np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match="orthogonal"):
        scene.add_quad([0, 0, 0], [1, 0, 0], [1, 1, 0], 0)
    with pytest.raises(ValueError, match="does not exist"):
        scene.add_quad([0, 0, 0], [1, 0, 0], [0, 1, 0], 99)
    with pytest.raises(ValueError, match="num_threads"):
        scene.render_panorama(8, 4, [0, 0, 1], num_threads=-1)


def test_rendering_is_deterministic_and_thread_count_free():
    scene = marker_scene(MARKERS)
    camera = gsvloc.Camera.from_fov(60.0, 200, 150)
    r = gsvloc.enu_from_virtual_cam(0, 0, 0)
    one = scene.render_pinhole(camera, r, [0, 0, 1.3], num_threads=1)
    two = scene.render_pinhole(camera, r, [0, 0, 1.3], num_threads=2)
    np.testing.assert_array_equal(one, two)


def test_scene_rejects_coordinates_that_would_overflow():
    scene = _core.Scene()
    tex = scene.add_texture(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="within 1e7 m"):
        scene.add_quad([1e308, 10, 0], [1, 0, 0], [0, 0, 1], tex)
    with pytest.raises(ValueError, match="within 1e7 m"):
        scene.add_quad([0, 10, 0], [1e200, 0, 0], [0, 0, 1e200], tex)
    assert scene.num_quads == 0
    distance, quad = scene.intersect([[0, 0, 0]], [[0, 1, 0]])
    assert np.isinf(distance[0]) and quad[0] == -1
