"""The drive simulator end to end: determinism, the dataset it writes, geometric consistency."""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import gsvloc
from gsvloc import cli
from gsvloc.dataset import Dataset
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions
from gsvloc.sim.world import distance_to_polyline

from conftest import SHARED_DATA

pytestmark = [pytest.mark.integration, pytest.mark.cli, pytest.mark.realdata]

# A short drive with small images, quick enough for a test.
SMALL = SimulationOptions(seed=7, route=RouteOptions(length_m=200.0), pano_width=512, frame_width=160,
                          frame_height=120, frame_rate_hz=2.0, frame_format=".png", pano_format=".png")


def digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def small_drive(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "drive"
    report = simulate(out, SMALL, progress=False, photo_dir=SHARED_DATA)
    return report, Dataset.open(out)


def test_same_seed_gives_the_same_files(small_drive, tmp_path):
    report, _ = small_drive
    again = simulate(tmp_path / "again", SMALL, progress=False, photo_dir=SHARED_DATA)
    assert digest(report.path) == digest(again.path)
    other = simulate(tmp_path / "other", dataclasses.replace(SMALL, seed=8), progress=False, photo_dir=SHARED_DATA)
    assert digest(other.path)["frames.csv"] != digest(report.path)["frames.csv"] or \
        digest(other.path)["gps.csv"] != digest(report.path)["gps.csv"]


def test_dataset_matches_the_configuration(small_drive):
    report, ds = small_drive
    assert ds.camera == gsvloc.Camera.from_fov(60.0, 160, 120)
    assert ds.num_frames == report.num_frames == len(ds.ground_truth)
    np.testing.assert_allclose(np.diff([f.t_s for f in ds.frames]), 0.5)
    assert len(ds.panoramas) == report.num_panoramas == int(np.ceil(report.length_m / 10.0))
    assert ds.panorama_image(0).shape == (256, 512, 3)
    assert ds.frame_image(3).shape == (120, 160, 3)
    assert np.median(np.diff(ds.imu.t_s)) == pytest.approx(0.01)
    assert np.median(np.diff(ds.gps.t_s)) == pytest.approx(1.0)
    assert len(ds.arkit) == ds.num_frames
    # The route: a polyline of about the configured length, and the drive stays on it.
    enu = ds.enu_origin.to_enu(ds.polyline[:, 0], ds.polyline[:, 1])
    assert np.sum(np.linalg.norm(np.diff(enu[:, :2], axis=0), axis=1)) == pytest.approx(200.0, rel=0.05)
    # Both textures kinds are present.
    kinds = {f["kind"] for f in report.world.facades}
    assert kinds == {"photo", "windows"}
    # Noisy metadata differs from the truth by about the configured amounts.
    truth = ds.panoramas_truth
    t_enu = ds.enu_origin.to_enu([r.lat_deg for r in truth.records], [r.lon_deg for r in truth.records])
    n_enu = ds.enu_origin.to_enu([r.lat_deg for r in ds.panoramas], [r.lon_deg for r in ds.panoramas])
    err = np.linalg.norm((n_enu - t_enu)[:, :2], axis=1)[~truth.outlier]
    assert 0.2 < np.sqrt(np.mean(err ** 2)) < 1.5  # 0.5 m per axis: 0.71 m RMS
    assert [r.pano_id for r in truth.records] == [r.pano_id for r in ds.panoramas]


def sample_bilinear(image: np.ndarray, u: np.ndarray, v: np.ndarray, wrap: bool) -> np.ndarray:
    h, w = image.shape[:2]
    x0, y0 = np.floor(u).astype(int), np.floor(v).astype(int)
    ax, ay = (u - x0)[:, None], (v - y0)[:, None]
    xs = [x0 % w, (x0 + 1) % w] if wrap else [np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)]
    ys = [np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)]
    img = image.astype(np.float64)
    top = img[ys[0], xs[0]] * (1 - ax) + img[ys[0], xs[1]] * ax
    bottom = img[ys[1], xs[0]] * (1 - ax) + img[ys[1], xs[1]] * ax
    return top * (1 - ay) + bottom * ay


def colour_agreement(ds: Dataset, scene, frame: int, heading_error_deg: float = 0.0) -> float:
    """Correlation between frame pixels and the same 3D points in the nearest panorama.

    Uses only what is on disk (ground truth, true panorama poses, images) plus the scene to
    find the 3D point each frame pixel sees.
    """
    gt = ds.ground_truth
    centre = ds.enu_origin.to_enu(gt.lat_deg[frame], gt.lon_deg[frame], gt.alt_m[frame])
    enu_from_cam = gsvloc.enu_from_virtual_cam(gt.heading_deg[frame], gt.pitch_deg[frame], gt.roll_deg[frame])
    cam = ds.camera
    ys, xs = np.mgrid[4:cam.height - 4:3, 4:cam.width - 4:3]
    rays = np.stack([(xs - cam.cx) / cam.fx, (ys - cam.cy) / cam.fy, np.ones_like(xs, float)], -1).reshape(-1, 3)
    dirs = rays @ enu_from_cam.T
    dist, _ = scene.intersect(np.repeat(centre[None], len(dirs), 0), dirs)
    hit = np.isfinite(dist) & (dist < 60)
    points = centre + dirs[hit] / np.linalg.norm(dirs[hit], axis=1, keepdims=True) * dist[hit, None]
    records = ds.panoramas_truth.records
    p_enu = ds.enu_origin.to_enu([r.lat_deg for r in records], [r.lon_deg for r in records],
                                 [r.alt_m for r in records])
    k = int(np.argmin(np.linalg.norm(p_enu - centre, axis=1)))
    pano = ds.panorama_image(records[k].pano_id)
    # Only points the panorama sees unoccluded.
    to_points = points - p_enu[k]
    pano_dist, _ = scene.intersect(np.repeat(p_enu[k][None], len(points), 0), to_points)
    visible = np.abs(pano_dist - np.linalg.norm(to_points, axis=1)) < 0.05
    heading = records[k].heading_deg + heading_error_deg
    uv = gsvloc.pano_pixel_from_enu_direction(to_points[visible], pano.shape[1], pano.shape[0], heading)
    pano_colour = sample_bilinear(pano, uv[:, 0], uv[:, 1], wrap=True)
    frame_colour = ds.frame_image(frame)[ys.ravel()[hit][visible], xs.ravel()[hit][visible]].astype(float)
    assert visible.sum() > 200
    # Correlation of the grey levels: uniform areas (asphalt, sky-less walls) agree under
    # any pose; texture only agrees where the geometry does.
    a, b = pano_colour.mean(axis=1), frame_colour.mean(axis=1)
    return float(np.corrcoef(a, b)[0, 1])


def test_frames_and_panoramas_agree_geometrically(small_drive):
    """Points seen by a frame (at its ground-truth pose) look the same in the nearest panorama."""
    report, ds = small_drive
    for frame in (ds.num_frames // 4, ds.num_frames // 2, 3 * ds.num_frames // 4):
        good = colour_agreement(ds, report.world.scene, frame)
        wrong = colour_agreement(ds, report.world.scene, frame, heading_error_deg=2.0)
        # Different distances blur textures differently, so agreement is not perfect; a
        # heading error of 2 deg must be clearly worse.
        assert good > 0.9, (frame, good)
        assert wrong < good - 0.1, (frame, good, wrong)


def test_the_street_goes_on_past_the_route_but_the_route_does_not(small_drive):
    """The scene continues past both ends (the last frame sees a street); the route's polyline, the ground truth
    and the panoramas stay on the route."""
    report, ds = small_drive
    lead_m = SMALL.camera_forward_m
    enu = ds.enu_origin.to_enu(ds.polyline[:, 0], ds.polyline[:, 1])[:, :2]
    length_m = np.sum(np.linalg.norm(np.diff(enu, axis=0), axis=1))
    assert report.length_m - 0.05 <= length_m <= report.length_m + lead_m + 0.05  # the camera may lead the car
    gt = ds.ground_truth
    cam = ds.enu_origin.to_enu(gt.lat_deg, gt.lon_deg, gt.alt_m)[:, :2]
    assert distance_to_polyline(cam, enu).max() < lead_m + 0.01
    truth = ds.panoramas_truth.records
    p_enu = ds.enu_origin.to_enu([r.lat_deg for r in truth], [r.lon_deg for r in truth])[:, :2]
    assert distance_to_polyline(p_enu, enu).max() <= SMALL.pano_lateral_offset_m + 0.01
    # The polyline is the camera's path: it carries on by the camera's lead past the route's end, so the truth
    # lies on it to the last frame (a turn's chord aside), and a perfect estimate has no error by its metric.
    assert distance_to_polyline(cam, enu).max() < 0.1
    assert distance_to_polyline(cam[-1:], enu)[0] < 0.01
    # The street's continuations start at the route's ends and reach street_extension_m past them.
    extension_m = SMALL.world.street_extension_m
    for street in report.world.extensions:
        assert distance_to_polyline(street[:1], enu)[0] < 0.01
        assert np.linalg.norm(street[-1] - street[0]) == pytest.approx(extension_m)
        assert distance_to_polyline(street[-1:], enu)[0] > extension_m - lead_m - 0.05
    features = [len(gsvloc.extract_features(ds.frame_image(i))) for i in range(ds.num_frames)]
    assert features[-1] >= max(20, 0.3 * np.median(features)), features


def test_bad_options():
    with pytest.raises(ValueError, match="pano_width must be even"):
        simulate("/nonexistent", dataclasses.replace(SMALL, pano_width=513), progress=False)
    with pytest.raises(TypeError, match="closest field is 'pano_width'"):
        SimulationOptions(pano_widht=512)
    with pytest.raises(ValueError, match="frame_format"):
        dataclasses.replace(SMALL, frame_format=".bmp").check()


def test_missing_photos_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="none of"):
        simulate(tmp_path / "x", SMALL, progress=False, photo_dir=tmp_path)


def test_cli_simulate_errors_are_clean(tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "file").write_text("x")
    exe = [sys.executable, "-m", "gsvloc"]
    proc = subprocess.run(exe + ["simulate", str(tmp_path / "busy"), "--length-m", "200"], capture_output=True,
                          text=True)
    assert proc.returncode == 2 and "not an empty folder" in proc.stderr and "Traceback" not in proc.stderr
    bad = tmp_path / "opts.json"
    bad.write_text('{"pano_widht": 10}')
    proc = subprocess.run(exe + ["simulate", str(tmp_path / "o"), "--options", str(bad)], capture_output=True,
                          text=True)
    assert proc.returncode == 2 and "pano_width" in proc.stderr


@pytest.mark.parametrize("length_m", ["150", "84"])
def test_cli_simulates_short_drives_with_the_default_route(tmp_path, length_m):
    """``gsvloc simulate --length-m 150`` once failed: the default straights did not fit. 84 m is the shortest."""
    small = tmp_path / "small.json"
    small.write_text('{"pano_width": 512, "frame_width": 160, "frame_height": 120, "frame_rate_hz": 1.0}')
    out = tmp_path / "drive"
    assert cli.main(["simulate", str(out), "--length-m", length_m, "--options", str(small), "--photos",
                     str(SHARED_DATA), "-q"]) == 0
    ds = Dataset.open(out)
    enu = ds.enu_origin.to_enu(ds.polyline[:, 0], ds.polyline[:, 1])
    assert np.sum(np.linalg.norm(np.diff(enu[:, :2], axis=0), axis=1)) == pytest.approx(float(length_m), rel=0.02)
    assert ds.num_frames > 0 and abs(len(ds.panoramas) - float(length_m) / 10.0) <= 1.0


def test_cli_simulate_a_route_too_short_is_a_one_line_error(tmp_path, capsys):
    assert cli.main(["simulate", str(tmp_path / "drive"), "--length-m", "60", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "length_m is too short" in err and "give length_m >= 83.9" in err
    assert not (tmp_path / "drive" / "dataset.json").exists()


def test_cli_import_into_a_store(small_drive, tmp_path):
    report, ds = small_drive
    exe = [sys.executable, "-m", "gsvloc"]
    store_path = tmp_path / "panos.sqlite"
    proc = subprocess.run(exe + ["import", str(store_path), str(report.path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert f"{len(ds.panoramas)} imported" in proc.stdout
    with gsvloc.PanoramaStore(store_path) as store:
        assert len(store) == len(ds.panoramas)
        first = ds.panoramas[0]
        nearest = store.near(first.lat_deg, first.lon_deg, radius_m=None, k=1)
        assert nearest[0].pano_id == first.pano_id and nearest[0].distance_m < 1e-3
    proc = subprocess.run(exe + ["import", str(store_path), str(tmp_path / "missing")], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_an_interrupted_simulation_keeps_what_it_wrote(tmp_path):
    """Killed mid-run, the folder still opens and lists the frames written so far."""
    import os
    import signal
    import time

    out = tmp_path / "killed"
    code = (
        "import dataclasses, sys\n"
        "sys.path.insert(0, %r)\n"
        "from test_simulate import SMALL, SHARED_DATA\n"
        "import gsvloc.sim.simulate as sim\n"
        "sim._CHECKPOINT_FRAMES = 10\n"
        "sim.simulate(%r, dataclasses.replace(SMALL, frame_rate_hz=10.0), progress=False, photo_dir=SHARED_DATA)\n"
    ) % (str(Path(__file__).parent), str(out))
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (out / "frames.csv").exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no checkpoint written"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    ds = Dataset.open(out)
    assert ds.num_frames >= 10
    assert len(ds.panoramas) > 0  # the panoramas, written before the frames, are complete
    for i in range(ds.num_frames):
        assert ds.frame_image(i).shape == (120, 160, 3)
    # Every file under its final name is complete, listed or not; a kill during a write can only
    # leave a hidden temporary behind, which no reader looks at.
    for path in out.rglob("*"):
        if path.name.endswith(".tmp"):
            assert path.name.startswith(".")
        elif path.suffix == ".png":
            assert cv2.imread(str(path)) is not None, path
