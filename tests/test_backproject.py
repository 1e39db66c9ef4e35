"""gsvloc.backproject and the panorama geometry against the documented conventions."""

from __future__ import annotations

import pickle
import sys
import threading

import numpy as np
import pytest

import gsvloc
from gsvloc import reference

pytestmark = [pytest.mark.bindings, pytest.mark.realdata]

# (heading_deg, pitch_deg, roll_deg, pano_heading_deg): straight ahead, off-axis,
# across the seam, pitched, rolled, and everything at once.
POSES = [
    (0.0, 0.0, 0.0, 0.0),
    (123.4, 0.0, 0.0, 0.0),
    (180.0, 0.0, 0.0, 0.0),
    (-179.9, 5.0, 0.0, 0.0),
    (45.0, 25.0, 0.0, 0.0),
    (300.0, -30.0, 0.0, 0.0),
    (90.0, 0.0, 20.0, 0.0),
    (-60.0, 12.0, -35.0, 77.0),
]


def direction_pano(width: int, height: int, pano_heading_deg: float = 0.0) -> np.ndarray:
    """float32 panorama whose pixels hold the unit ENU direction of their own centre."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    dirs = gsvloc.enu_direction_from_pano_pixel(uv, width, height, pano_heading_deg)
    return dirs.reshape(height, width, 3).astype(np.float32)


def view_directions(camera, heading_deg, pitch_deg, roll_deg) -> np.ndarray:
    dirs = reference.camera_rays(camera) @ reference.enu_from_virtual_cam(heading_deg, pitch_deg, roll_deg).T
    return dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


# --- Against the independent NumPy implementation ------------------------------------------


@pytest.mark.parametrize("pose", POSES)
def test_matches_numpy_reference_on_the_real_panorama(taipei_small, pose):
    camera = gsvloc.Camera.from_fov(75.0, 320, 240)
    got = gsvloc.backproject(taipei_small, camera, *pose)
    want = reference.backproject(taipei_small, camera, *pose)
    assert got.shape == (240, 320, 3) and got.dtype == np.uint8
    diff = np.abs(got.astype(int) - want.astype(int))
    # Coordinates agree to ~1e-4 px, so only values at a rounding boundary may differ, by one.
    assert diff.max() <= 1
    assert np.mean(diff > 0) < 0.002


def test_matches_numpy_reference_at_full_size(taipei_pano):
    camera = gsvloc.Camera.from_fov(90.0, 480, 270)
    for pose in [(33.0, 4.0, 0.0, 0.0), (181.0, -8.0, 3.0, 12.0)]:
        got = gsvloc.backproject(taipei_pano, camera, *pose)
        want = reference.backproject(taipei_pano, camera, *pose)
        diff = np.abs(got.astype(int) - want.astype(int))
        assert diff.max() <= 1
        assert np.mean(diff > 0) < 0.002


@pytest.mark.parametrize("pose", POSES[::2])
def test_float32_matches_numpy_reference(taipei_small, pose):
    pano = taipei_small.astype(np.float32) / 255.0
    camera = gsvloc.Camera.from_fov(60.0, 200, 150)
    got = gsvloc.backproject(pano, camera, *pose)
    want = reference.backproject(pano, camera, *pose)
    assert got.dtype == np.float32
    # A coordinate error of 2e-4 px times the steepest image gradient (1 per px).
    np.testing.assert_allclose(got, want, atol=2e-4, rtol=0)


# --- Every output pixel sees its own ray -----------------------------------------------------


@pytest.mark.parametrize("pose", POSES)
def test_every_pixel_sees_its_ray(pose):
    heading, pitch, roll, pano_heading = pose
    pano = direction_pano(2048, 1024, pano_heading)
    camera = gsvloc.Camera.from_fov(70.0, 161, 121)
    got = gsvloc.backproject(pano, camera, heading, pitch, roll, pano_heading)
    err = angle_deg(got.astype(np.float64), view_directions(camera, heading, pitch, roll))
    # One panorama pixel is 0.18 deg; blending neighbouring directions errs by ~1e-4 deg.
    assert err.max() < 1e-3


def test_centre_pixel_looks_along_heading_and_pitch():
    pano = direction_pano(2048, 1024)
    camera = gsvloc.Camera.from_fov(60.0, 101, 81)  # odd sizes: an exact centre pixel
    for heading, pitch in [(0.0, 0.0), (90.0, 0.0), (200.0, 30.0), (-45.0, -20.0)]:
        centre = gsvloc.backproject(pano, camera, heading, pitch)[40, 50].astype(np.float64)
        h, p = np.radians(heading), np.radians(pitch)
        forward = np.array([np.sin(h) * np.cos(p), np.cos(h) * np.cos(p), np.sin(p)])
        assert angle_deg(centre, forward) < 1e-3
        # Positive pitch looks up.
        assert np.sign(centre[2]) == np.sign(pitch) or pitch == 0.0


def test_roll_sign():
    """With positive roll the pixel above the centre sees a direction to the camera's right."""
    pano = direction_pano(2048, 1024)
    camera = gsvloc.Camera.from_fov(60.0, 101, 81)
    heading = 30.0
    right = np.array([np.cos(np.radians(heading)), -np.sin(np.radians(heading)), 0.0])
    for roll in (10.0, -10.0):
        above = gsvloc.backproject(pano, camera, heading, 0.0, roll)[10, 50].astype(np.float64)
        assert np.sign(above @ right) == np.sign(roll)
        # The ray (0, -t, 1) becomes (t sin r, -t cos r, 1) in the camera frame.
        t = 30.0 / camera.fy
        r = np.radians(roll)
        ray = np.array([t * np.sin(r), -t * np.cos(r), 1.0])
        want = reference.enu_from_virtual_cam(heading, 0.0, 0.0) @ ray
        assert angle_deg(above, want) < 1e-3


def test_pitch_moves_the_horizon():
    pano = direction_pano(2048, 1024)
    camera = gsvloc.Camera.from_fov(60.0, 101, 81)
    level = gsvloc.backproject(pano, camera, 0.0, 0.0)
    up = gsvloc.backproject(pano, camera, 0.0, 10.0)
    # Looking level, the horizon runs through the centre row; looking up it moves down the image.
    assert abs(level[40, 50, 2]) < 1e-4
    assert np.all(np.diff(up[:, 50, 2]) < 0)  # elevation falls from top to bottom
    horizon_row = np.argmin(np.abs(up[:, 50, 2]))
    assert horizon_row > 40


# --- Round trips and symmetries ----------------------------------------------------------------


def assert_equal_up_to_rounding(a: np.ndarray, b: np.ndarray) -> None:
    diff = np.abs(a.astype(int) - b.astype(int))
    assert diff.max() <= 1
    assert np.mean(diff > 0) < 0.001


def test_heading_plus_360_is_the_same_view(taipei_small):
    camera = gsvloc.Camera.from_fov(90.0, 256, 192)
    a = gsvloc.backproject(taipei_small, camera, 37.0, 5.0, 2.0, 10.0)
    assert_equal_up_to_rounding(a, gsvloc.backproject(taipei_small, camera, 37.0 + 360.0, 5.0, 2.0, 10.0))
    assert_equal_up_to_rounding(a, gsvloc.backproject(taipei_small, camera, 37.0 - 720.0, 5.0, 2.0, 10.0))
    assert_equal_up_to_rounding(a, gsvloc.backproject(taipei_small, camera, 37.0, 5.0, 2.0, 10.0 + 360.0))
    # Only the relative heading matters.
    assert_equal_up_to_rounding(a, gsvloc.backproject(taipei_small, camera, 27.0, 5.0, 2.0, 0.0))


def test_seam_is_continuous(taipei_small):
    """Rolling the panorama by half its width and turning its heading by 180 deg changes nothing."""
    width = taipei_small.shape[1]
    rolled = np.roll(taipei_small, width // 2, axis=1)
    camera = gsvloc.Camera.from_fov(90.0, 256, 192)
    for heading in (180.0, -179.5, 0.0, 95.0):  # the first two straddle the original seam
        a = gsvloc.backproject(taipei_small, camera, heading, 0.0, 0.0, 0.0)
        b = gsvloc.backproject(rolled, camera, heading, 0.0, 0.0, 180.0)
        assert_equal_up_to_rounding(a, b)


def test_uint8_and_float32_agree(taipei_small):
    camera = gsvloc.Camera.from_fov(80.0, 200, 160)
    as_u8 = gsvloc.backproject(taipei_small, camera, 150.0, -10.0, 5.0)
    as_f32 = gsvloc.backproject(taipei_small.astype(np.float32), camera, 150.0, -10.0, 5.0)
    assert_equal_up_to_rounding(as_u8, np.floor(as_f32 + 0.5).astype(np.uint8))


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_channels_are_independent(taipei_small, dtype):
    bgra = np.dstack([taipei_small, taipei_small[..., :1] // 2]).astype(dtype)
    camera = gsvloc.Camera.from_fov(70.0, 120, 90)
    pose = (250.0, 8.0, -4.0, 20.0)
    out4 = gsvloc.backproject(bgra, camera, *pose)
    out3 = gsvloc.backproject(np.ascontiguousarray(bgra[..., :3]), camera, *pose)
    assert out4.shape == (90, 120, 4) and out3.shape == (90, 120, 3)
    for c in range(4):
        plane = np.ascontiguousarray(bgra[..., c])
        single = gsvloc.backproject(plane, camera, *pose)
        assert single.shape == (90, 120)
        np.testing.assert_array_equal(out4[..., c], single)
        if c < 3:
            np.testing.assert_array_equal(out3[..., c], single)
    keepdim = gsvloc.backproject(plane[..., None], camera, *pose)
    assert keepdim.shape == (90, 120, 1)
    np.testing.assert_array_equal(keepdim[..., 0], single)


@pytest.mark.parametrize(
    "make_view",
    [
        lambda p: p[:, ::-1],  # negative column stride
        lambda p: p[::-1],  # negative row stride
        lambda p: p[..., ::-1],  # BGR -> RGB, negative channel stride
        lambda p: p[::2, ::2],  # every other pixel
        lambda p: np.asfortranarray(p),
        lambda p: p[10:-10, 5:-5],  # padded rows
        lambda p: np.broadcast_to(p[:1], p.shape),  # zero row stride, read-only
    ],
    ids=["flip-cols", "flip-rows", "rgb", "step2", "fortran", "crop", "broadcast"],
)
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_any_strides(taipei_small, make_view, dtype):
    view = make_view(taipei_small.astype(dtype))
    assert not view.flags.c_contiguous
    camera = gsvloc.Camera.from_fov(90.0, 100, 80)
    got = gsvloc.backproject(view, camera, 170.0, 3.0, 1.0, 5.0)
    want = gsvloc.backproject(np.ascontiguousarray(view), camera, 170.0, 3.0, 1.0, 5.0)
    np.testing.assert_array_equal(got, want)


def test_unaligned_strides_are_copied(taipei_small):
    """float32 strides that are not a whole number of elements go through a copy."""
    pano = np.ascontiguousarray(taipei_small[:256, :512, 0], dtype=np.float32)
    raw = np.zeros(pano.nbytes + 1, dtype=np.uint8)
    odd = np.ndarray(pano.shape, dtype=np.float32, buffer=raw, offset=1, strides=pano.strides)
    odd[...] = pano
    camera = gsvloc.Camera.from_fov(60.0, 64, 48)
    np.testing.assert_array_equal(gsvloc.backproject(odd, camera, 10.0), gsvloc.backproject(pano, camera, 10.0))


def test_non_2_to_1_panorama_is_accepted(taipei_small):
    wide = np.ascontiguousarray(taipei_small[:, :, 0][::2])  # 2048 x 512: 4:1
    camera = gsvloc.Camera.from_fov(60.0, 80, 60)
    got = gsvloc.backproject(wide, camera, 45.0, 10.0)
    assert_equal_up_to_rounding(got, reference.backproject(wide, camera, 45.0, 10.0))


def test_thread_count_does_not_change_the_result(taipei_small):
    camera = gsvloc.Camera.from_fov(90.0, 333, 211)
    one = gsvloc.backproject(taipei_small, camera, 12.0, 3.0, num_threads=1)
    two = gsvloc.backproject(taipei_small, camera, 12.0, 3.0, num_threads=2)
    many = gsvloc.backproject(taipei_small, camera, 12.0, 3.0, num_threads=7)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(one, many)


def test_releases_the_gil(taipei_pano):
    """Another Python thread runs while backproject renders.

    A C-implemented profile hook (print into a StringIO) records the worker's c_call and
    c_return events without running Python bytecode, so the main thread can tell whether it
    ran while the worker was inside backproject.
    """
    import functools
    import io

    log = io.StringIO()
    camera = gsvloc.Camera.from_fov(90.0, 3000, 3000)
    done = threading.Event()

    def work():
        sys.setprofile(functools.partial(print, file=log))
        try:
            gsvloc.backproject(taipei_pano, camera, 0.0, num_threads=1)
        finally:
            sys.setprofile(None)
            done.set()

    worker = threading.Thread(target=work)
    worker.start()
    saw_inside = False
    while not done.is_set():
        text = log.getvalue()
        if "backproject" in text:
            calls = text.count("c_call")
            returns = text.count("c_return")
            if "c_call" in text.rsplit("\n", 2)[-2] and calls > returns:
                saw_inside = True
                break
    worker.join()
    assert saw_inside, "the main thread never ran while backproject was rendering"


# --- Bad input ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cam() -> gsvloc.Camera:
    return gsvloc.Camera.from_fov(60.0, 32, 24)


@pytest.mark.parametrize(
    "pano, fragment",
    [
        (np.zeros((8, 16), np.float64), "float64 with shape (8, 16)"),
        (np.zeros((8, 16, 4, 2), np.uint8), "uint8 with shape (8, 16, 4, 2)"),
        (np.zeros((8, 16, 3), np.int16), "int16"),
        (np.zeros((8, 16), bool), "bool"),
        (np.zeros((16,), np.uint8), "shape (16,)"),
        (np.zeros((8, 16, 2), np.uint8), "shape (8, 16, 2)"),
        (np.zeros((8, 16, 5), np.float32), "shape (8, 16, 5)"),
        (np.zeros((8, 16), ">f4"), ">f4"),
        (np.zeros((0, 16, 3), np.uint8), "empty"),
        (np.zeros((8, 0), np.float32), "empty"),
        ([[0, 1], [2, 3]], "numpy.ndarray (got list)"),
    ],
)
def test_bad_panoramas_raise_value_error(cam, pano, fragment):
    with pytest.raises(ValueError, match="backproject") as info:
        gsvloc.backproject(pano, cam, 0.0)
    assert fragment in str(info.value)
    if fragment not in ("empty",) and "ndarray" not in fragment:
        assert "expected" in str(info.value) or "must be" in str(info.value)


@pytest.mark.parametrize("name", ["heading_deg", "pitch_deg", "roll_deg", "pano_heading_deg"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_angles_raise(cam, name, value):
    kwargs = {"heading_deg": 0.0, name: value}
    with pytest.raises(ValueError, match=f"backproject: {name} must be finite"):
        gsvloc.backproject(np.zeros((8, 16), np.uint8), cam, **kwargs)


@pytest.mark.parametrize("threads", [-1, 257, 100000])
def test_bad_thread_count_raises(cam, threads):
    with pytest.raises(ValueError, match=r"num_threads must be in \[0, 256\]"):
        gsvloc.backproject(np.zeros((8, 16), np.uint8), cam, 0.0, num_threads=threads)


@pytest.mark.parametrize(
    "args, fragment",
    [
        ((1e-39, 1.0, 0.0, 0.0, 4, 4), "fx and fy must be in [1e-6, 1e12]"),  # rays overflow float32
        ((1.0, 1.0, 1e39, 0.0, 4, 4), "|cx|, |cy| at most 1e9"),
        ((1.0, 1.0, 0.0, 0.0, 2**31, 1), "width and height must be in [1, 65536]"),
        ((1.0, 1.0, 0.0, 0.0, 2**29, 1), "width and height must be in [1, 65536]"),
    ],
)
def test_extreme_cameras_are_rejected(args, fragment):
    with pytest.raises(ValueError) as info:
        gsvloc.Camera(*args)
    assert fragment in str(info.value)


def test_extreme_fov_is_rejected():
    with pytest.raises(ValueError, match="Camera.from_fov"):
        gsvloc.Camera.from_fov(1e-306, 640, 480)  # fx would be infinite


# --- Camera ----------------------------------------------------------------------------------------


def test_camera_from_fov():
    camera = gsvloc.Camera.from_fov(90.0, 640, 480)
    assert camera.fx == pytest.approx(320.0) and camera.fy == camera.fx
    assert (camera.cx, camera.cy) == (319.5, 239.5)
    assert (camera.width, camera.height) == (640, 480)
    assert camera.hfov_deg == pytest.approx(90.0)
    assert camera.vfov_deg == pytest.approx(2 * np.degrees(np.arctan(240 / 320)))
    np.testing.assert_allclose(camera.K, [[camera.fx, 0, 319.5], [0, camera.fy, 239.5], [0, 0, 1]])


def test_camera_value_semantics():
    camera = gsvloc.Camera(500.0, 510.0, 320.0, 240.0, 640, 480)
    assert camera == gsvloc.Camera(500.0, 510.0, 320.0, 240.0, 640, 480)
    assert camera != gsvloc.Camera(500.0, 510.0, 320.0, 241.0, 640, 480)
    assert hash(camera) == hash(gsvloc.Camera(500.0, 510.0, 320.0, 240.0, 640, 480))
    assert pickle.loads(pickle.dumps(camera)) == camera
    assert eval(repr(camera), {"Camera": gsvloc.Camera}) == camera
    with pytest.raises(AttributeError):
        camera.fx = 1.0


@pytest.mark.parametrize(
    "args, fragment",
    [
        ((0.0, 500.0, 320.0, 240.0, 640, 480), "fx and fy must be positive"),
        ((500.0, -1.0, 320.0, 240.0, 640, 480), "fx and fy must be positive"),
        ((500.0, 500.0, float("nan"), 240.0, 640, 480), "must be finite"),
        ((float("inf"), 500.0, 320.0, 240.0, 640, 480), "must be finite"),
        ((500.0, 500.0, 320.0, 240.0, 0, 480), "width and height must be positive (got 0x480)"),
        ((500.0, 500.0, 320.0, 240.0, 640, -2), "width and height must be positive (got 640x-2)"),
    ],
)
def test_bad_cameras_raise(args, fragment):
    with pytest.raises(ValueError, match="Camera") as info:
        gsvloc.Camera(*args)
    assert fragment in str(info.value)


@pytest.mark.parametrize("args", [(0.0, 640, 480), (180.0, 640, 480), (-5.0, 640, 480), (float("nan"), 640, 480),
                                  (90.0, 0, 480), (90.0, 640, -1)])
def test_bad_fov_raises(args):
    with pytest.raises(ValueError, match="Camera.from_fov"):
        gsvloc.Camera.from_fov(*args)


# --- Geometry helpers --------------------------------------------------------------------------------


def test_enu_from_virtual_cam_matches_reference():
    for pose in POSES:
        np.testing.assert_allclose(gsvloc.enu_from_virtual_cam(*pose[:3]), reference.enu_from_virtual_cam(*pose[:3]),
                                   atol=1e-14)


def test_pano_pixel_round_trip():
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(1000, 3))
    for pano_heading in (0.0, 33.3, -170.0, 725.0):
        uv = gsvloc.pano_pixel_from_enu_direction(dirs, 4096, 2048, pano_heading)
        ru, rv = reference.pano_pixel_from_enu_direction(dirs, 4096, 2048, pano_heading)
        np.testing.assert_allclose(uv, np.stack([ru, rv], axis=1), atol=1e-9)
        assert np.all((uv[:, 0] >= -0.5) & (uv[:, 0] < 4095.5))
        back = gsvloc.enu_direction_from_pano_pixel(uv, 4096, 2048, pano_heading)
        assert angle_deg(back, dirs).max() < 1e-9
    assert gsvloc.pano_pixel_from_enu_direction([0.0, 1.0, 0.0], 2000, 1000).shape == (2,)
    np.testing.assert_allclose(gsvloc.pano_pixel_from_enu_direction([1.0, 0.0, 0.0], 2000, 1000), [1499.5, 499.5])


@pytest.mark.parametrize(
    "call, fragment",
    [
        (lambda: gsvloc.pano_pixel_from_enu_direction(np.zeros((4, 2)), 100, 50), "dirs_enu must have shape (N, 3)"),
        (lambda: gsvloc.pano_pixel_from_enu_direction([0.0, 0.0, 0.0], 100, 50), "finite and non-zero"),
        (lambda: gsvloc.pano_pixel_from_enu_direction([np.nan, 1.0, 0.0], 100, 50), "finite and non-zero"),
        (lambda: gsvloc.pano_pixel_from_enu_direction([0.0, 1.0, 0.0], 0, 50), "must be positive"),
        (lambda: gsvloc.enu_direction_from_pano_pixel(np.zeros((3, 3)), 100, 50), "uv must have shape (N, 2)"),
        (lambda: gsvloc.enu_direction_from_pano_pixel([np.inf, 1.0], 100, 50), "must be finite"),
        (lambda: gsvloc.enu_direction_from_pano_pixel(["a", "b"], 100, 50), "convertible"),
        (lambda: gsvloc.enu_from_virtual_cam(np.nan), "heading_deg must be finite"),
        (lambda: gsvloc.enu_from_pano(np.nan), "enu_from_pano: heading_deg must be finite"),
    ],
)
def test_geometry_helpers_reject_bad_input(call, fragment):
    with pytest.raises(ValueError) as info:
        call()
    assert fragment in str(info.value)


def test_worked_example_in_the_conventions_page():
    """docs/conventions.md walks one pixel through the formulas; keep it true."""
    camera = gsvloc.Camera.from_fov(90, 640, 480)
    ray = [(479.5 - camera.cx) / camera.fx, (79.5 - camera.cy) / camera.fy, 1.0]
    enu_from_cam = gsvloc.enu_from_virtual_cam(75, 10, 0)
    d = enu_from_cam @ ray
    np.testing.assert_allclose(enu_from_cam[:, 0], [0.2588, -0.9659, 0], atol=1e-4)
    np.testing.assert_allclose(enu_from_cam[:, 1], [0.1677, 0.0449, -0.9848], atol=1e-4)
    np.testing.assert_allclose(enu_from_cam[:, 2], [0.9513, 0.2549, 0.1736], atol=1e-4)
    np.testing.assert_allclose(d, [0.9968, -0.2505, 0.6661], atol=1e-4)
    np.testing.assert_allclose(gsvloc.pano_pixel_from_enu_direction(d, 2048, 1024, 30.0), [1445.099, 324.081],
                               atol=1e-3)
