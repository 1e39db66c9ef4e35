"""Procedural facades, the simulator's textures without photographs: determinism, shape, features, the fallback;
the street scene they stand in, which goes on past both ends of the route."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

import gsvloc
import gsvloc.sim.world as world_module
from gsvloc import cli
from gsvloc.dataset import Dataset
from gsvloc.demo import _reusable_drive
from gsvloc.sim.facades import MAX_SIDE_PX, PX_PER_M, facade_px_per_m, procedural_facade
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions, drive, make_route
from gsvloc.sim.world import (MARKING_LIFT_M, PHOTO_DIR_ENV, PROCEDURAL, WorldOptions, build_world, street_extensions,
                              texture_source, window_bay)

pytestmark = [pytest.mark.unit]


def facade(seed: int, width_m: float = 12.0, height_m: float = 15.0, px_per_m: float = PX_PER_M) -> np.ndarray:
    return procedural_facade(np.random.default_rng(seed), width_m, height_m, px_per_m)


@pytest.fixture(scope="module")
def facades() -> dict[int, np.ndarray]:
    return {seed: facade(seed) for seed in (0, 1)}


def test_the_same_seed_draws_the_same_facade(facades):
    np.testing.assert_array_equal(facade(0), facades[0])


def test_other_seeds_draw_other_facades(facades):
    assert np.abs(facades[0].astype(int) - facades[1].astype(int)).mean() > 20
    # Not only the colours: the layout differs too (edges in other places).
    edges = [cv2.Canny(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), 50, 150) > 0 for f in facades.values()]
    assert (edges[0] & edges[1]).sum() < 0.5 * min(edges[0].sum(), edges[1].sum())


@pytest.mark.parametrize("width_m, height_m, px_per_m", [(12.0, 15.0, 48.0), (24.0, 6.0, 40.0), (8.0, 30.0, 32.0),
                                                         (13.37, 7.77, 21.5), (3.0, 2.5, 48.0), (0.2, 0.2, 10.0)])
def test_the_requested_size_in_bgr_uint8(width_m, height_m, px_per_m):
    image = procedural_facade(np.random.default_rng(5), width_m, height_m, px_per_m)
    expected = (max(16, round(height_m * px_per_m)), max(16, round(width_m * px_per_m)), 3)
    assert image.shape == expected and image.dtype == np.uint8 and image.flags.c_contiguous
    assert image.std() > 5  # drawn, not blank


@pytest.mark.parametrize("name, bad", [("width_m", 0.0), ("height_m", -3.0), ("px_per_m", float("nan")),
                                       ("width_m", float("inf"))])
def test_bad_sizes_are_refused(name, bad):
    args = {"width_m": 10.0, "height_m": 10.0, "px_per_m": 20.0, name: bad}
    with pytest.raises(ValueError, match=f"procedural_facade: {name} must be a positive number"):
        procedural_facade(np.random.default_rng(0), **args)


def test_large_facades_are_drawn_at_a_lower_resolution():
    assert facade_px_per_m(8.0, 6.0) == PX_PER_M
    p = facade_px_per_m(24.0, 60.0)
    assert p < PX_PER_M and round(60.0 * p) <= MAX_SIDE_PX


def test_sift_finds_many_keypoints(facades):
    for seed, image in facades.items():
        assert len(gsvloc.extract_features(image)) > 800, seed  # a 576 x 720 px facade


def located_matches(full: np.ndarray, scale: float = 0.75) -> tuple[int, int]:
    """(features of a view, its matches that land where the view came from) for the centre of ``full``
    seen from further away (scaled by ``scale``), matched back into all of ``full`` with the ratio test."""
    h, w = full.shape[:2]
    x0, y0 = w // 4, h // 3
    crop = full[y0: y0 + h // 3, x0: x0 + w // 2]
    view = cv2.resize(crop, (int(crop.shape[1] * scale), int(crop.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    fa, fb = gsvloc.extract_features(view), gsvloc.extract_features(full)
    matches = gsvloc.match_features(fa, fb)
    ia, ib = matches.indices[:, 0], matches.indices[:, 1]
    where = fa.xy[ia] / scale + [x0, y0]
    return len(fa), int((np.linalg.norm(where - fb.xy[ib], axis=1) < 4.0).sum())


def test_a_view_of_a_facade_matches_it_where_it_is(facades):
    """A part of a facade, seen smaller, finds its own place: the windows repeat but the details do not."""
    for seed, image in facades.items():
        num_view, located = located_matches(image)
        assert located >= 60 and located >= 0.3 * num_view, (seed, num_view, located)
    # A window grid that repeats exactly, as the other facades of the scene, finds almost nothing.
    bay, _, _ = window_bay(np.random.default_rng(0))
    _, located = located_matches(np.tile(bay, (5, 4, 1)))
    assert located < 10


def test_facades_do_not_match_each_other(facades):
    fa, fb = (gsvloc.extract_features(f) for f in facades.values())
    assert len(gsvloc.match_features(fa, fb)) < 0.15 * min(len(fa), len(fb))


STREET = np.column_stack([np.linspace(0.0, 120.0, 61), np.zeros(61)])  # a straight 120 m road, west to east


def test_a_world_without_photographs_has_procedural_facades():
    options = WorldOptions(photo_facade_fraction=0.5)
    world = build_world(STREET, np.random.default_rng(3), None, options)
    kinds = [f["kind"] for f in world.facades]
    assert world.texture_source == PROCEDURAL
    assert set(kinds) == {PROCEDURAL, "windows"}
    assert world.num_procedural_textures == kinds.count(PROCEDURAL) and world.num_photo_textures == 0
    again = build_world(STREET, np.random.default_rng(3), None, options)
    assert again.facades == world.facades and again.scene.num_quads == world.scene.num_quads
    with pytest.raises(ValueError, match="build_world: photos must hold at least one photograph"):
        build_world(STREET, np.random.default_rng(3), [], options)


def ground_under(scene, points_xy: np.ndarray) -> np.ndarray:
    """Height of the first surface under each (N, 2) point, seen from 1 m up (m)."""
    origins = np.column_stack([points_xy, np.ones(len(points_xy))])
    distance, _ = scene.intersect(origins, np.tile([0.0, 0.0, -1.0], (len(points_xy), 1)))
    return 1.0 - distance


@pytest.mark.parametrize("extension_m", [80.0, 25.0])
def test_the_street_goes_on_past_both_ends_of_the_route(extension_m):
    options = WorldOptions(photo_facade_fraction=0.0, street_extension_m=extension_m)  # window grids: quick to draw
    world = build_world(STREET, np.random.default_rng(3), None, options)
    before, after = world.extensions
    np.testing.assert_allclose(before[[0, -1]], [[0.0, 0.0], [-extension_m, 0.0]], atol=1e-9)
    np.testing.assert_allclose(after[[0, -1]], [[120.0, 0.0], [120.0 + extension_m, 0.0]], atol=1e-9)
    # Road and sidewalks (above the ground) reach extension_m past each end, and no further.
    half_width_m = options.road_width_m / 2 + options.sidewalk_width_m - 0.5
    for y in (0.0, half_width_m, -half_width_m):
        x = np.concatenate([np.linspace(-extension_m + 0.5, -0.5, 20), np.linspace(120.5, 119.5 + extension_m, 20)])
        paved = ground_under(world.scene, np.column_stack([x, np.full_like(x, y)]))
        assert np.all((paved > 0.004) & (paved <= MARKING_LIFT_M + 1e-6)), y
        beyond = ground_under(world.scene, np.array([[-extension_m - 1.0, y], [121.0 + extension_m, y]]))
        np.testing.assert_allclose(beyond, 0.0, atol=1e-9)
    # The centre line goes on, dash after dash.
    x = np.arange(120.0, 120.0 + extension_m - 8.0, 0.25)
    marked = ground_under(world.scene, np.column_stack([x, np.zeros_like(x)])) > MARKING_LIFT_M - 1e-6
    assert 0.2 < marked.mean() < 0.6
    # Buildings line both continuations on both sides, up to about their ends; the route's are kept.
    for part, lo, hi in (("before_start", -extension_m - 24.0, 0.0), ("after_end", 120.0, 120.0 + extension_m + 24.0)):
        fronts = [f for f in world.facades if f["part"] == part]
        for y_sign in (-1.0, 1.0):
            xs = [x for f in fronts if np.sign(f["left"][1]) == y_sign for x in (f["left"][0], f["right"][0])]
            assert xs and lo <= min(xs) and max(xs) <= hi, (part, y_sign)
            assert max(xs) - min(xs) > extension_m - 30.0, (part, y_sign)
        assert all(options.road_width_m / 2 + options.sidewalk_width_m <= abs(f["left"][1]) for f in fronts)
    alone = build_world(STREET, np.random.default_rng(3), None, dataclasses.replace(options, street_extension_m=0.0))
    assert alone.extensions == [] and {f["part"] for f in alone.facades} == {"route"}
    assert [f for f in world.facades if f["part"] == "route"] == alone.facades
    np.testing.assert_allclose(ground_under(alone.scene, np.array([[121.0, 0.0], [-1.0, 0.0]])), 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="WorldOptions: street_extension_m must be >= 0"):
        WorldOptions(street_extension_m=-1.0).check()


def test_street_extensions_follow_the_end_tangents():
    bend = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 1.0], [2.0, 3.0]])
    before, after = street_extensions(bend, 10.0, spacing_m=2.0)
    assert len(before) == len(after) == 6
    np.testing.assert_allclose(before[-1], [-10.0 / np.sqrt(2), -10.0 / np.sqrt(2)])
    np.testing.assert_allclose(after[-1], [2.0, 13.0])
    with pytest.raises(ValueError, match="street_extensions: polyline_enu must be"):
        street_extensions(bend[:1], 10.0)


def feature_counts(options: WorldOptions) -> dict[str, int]:
    """SIFT features of 160 x 120 frames of a short simulated drive: at its start looking back, in its middle and
    at its end looking ahead."""
    rng = np.random.default_rng(11)
    route_options = RouteOptions(length_m=84.0)
    route = make_route(route_options, rng)
    trajectory = drive(route, route_options, rng)
    world = build_world(route.polyline_enu, np.random.default_rng(12), None, options, stop_s=list(route.stop_s))
    state = trajectory.state_at(np.array([0.0, trajectory.duration_s / 2, trajectory.duration_s]))
    camera_enu = state.position_enu + state.enu_from_body() @ np.array([1.0, 0.0, -1.3])  # as simulate()
    camera = gsvloc.Camera.from_fov(60.0, 160, 120)
    counts = {}
    for i, (name, turn_deg) in enumerate((("start, looking back", 180.0), ("middle", 0.0), ("end", 0.0))):
        enu_from_cam = gsvloc.enu_from_virtual_cam((state.heading_deg[i] + turn_deg) % 360.0, -2.0, 0.0)
        image = world.scene.render_pinhole(camera, enu_from_cam, camera_enu[i])
        counts[name] = len(gsvloc.extract_features(image))
    return counts


def test_the_first_and_last_frames_look_down_a_street():
    """At either end of the drive the camera sees a street as in its middle, not the void past the route."""
    counts = feature_counts(WorldOptions())
    for name in ("start, looking back", "end"):
        assert counts[name] >= max(20, 0.3 * counts["middle"]), counts
    # Without the street's continuations the ends are empty: the measure tells the two apart.
    bare = feature_counts(WorldOptions(street_extension_m=0.0))
    for name in ("start, looking back", "end"):
        assert bare[name] < 0.1 * bare["middle"], bare


@pytest.fixture
def no_photographs(monkeypatch):
    """As in an empty folder with an installed wheel: no ../shared/data, no $GSVLOC_PHOTO_DIR."""
    monkeypatch.delenv(PHOTO_DIR_ENV, raising=False)
    monkeypatch.setattr(world_module, "default_photo_dir", lambda: None)


def test_texture_source_falls_back_only_when_nothing_was_given(no_photographs, monkeypatch, tmp_path):
    assert texture_source() == (PROCEDURAL, None)
    assert texture_source(PROCEDURAL) == (PROCEDURAL, None)
    # A folder that was asked for but holds no photographs is an error, never a silent fallback.
    with pytest.raises(ValueError, match="none of .* found under photo_dir"):
        texture_source(tmp_path)
    with pytest.raises(ValueError, match="is not a folder"):
        texture_source(tmp_path / "missing")
    with pytest.raises(ValueError, match="is not a folder"):
        texture_source(Path(PROCEDURAL))  # a Path is a folder, even one named "procedural"
    monkeypatch.setenv(PHOTO_DIR_ENV, str(tmp_path))
    with pytest.raises(ValueError, match=f"found under \\${PHOTO_DIR_ENV}"):
        texture_source()
    monkeypatch.setenv(PHOTO_DIR_ENV, PROCEDURAL)
    assert texture_source() == (PROCEDURAL, None)
    photo = tmp_path / world_module.PHOTO_FILES[1]
    photo.parent.mkdir(parents=True)
    cv2.imwrite(str(photo), facade(2, 4.0, 3.0, 16.0))
    assert texture_source(tmp_path) == ("photos", tmp_path)


TINY = SimulationOptions(seed=3, route=RouteOptions(length_m=84.0), pano_width=128, frame_width=64, frame_height=48,
                         frame_rate_hz=0.5, frame_format=".png", pano_format=".png")


def test_simulate_without_photographs_draws_the_facades_and_says_so(no_photographs, tmp_path, caplog):
    lines: list[str] = []
    report = simulate(tmp_path / "drive", TINY, progress=False, log=lines.append)
    assert report.world.texture_source == PROCEDURAL
    assert {f["kind"] for f in report.world.facades} <= {PROCEDURAL, "windows"}
    assert len([line for line in lines if line.startswith("textures: procedural facades")]) == 1
    assert Dataset.open(report.path).meta["generator"]["textures"] == {"source": PROCEDURAL}
    # Without a log callback the line goes to the module's logger.
    with caplog.at_level(logging.INFO, logger="gsvloc.sim.simulate"):
        simulate(tmp_path / "quiet", TINY, progress=False)
    assert [r.getMessage() for r in caplog.records if r.getMessage().startswith("textures:")] == [
        next(line for line in lines if line.startswith("textures:"))]
    # Asked for, procedural facades need no such line.
    lines.clear()
    simulate(tmp_path / "asked", TINY, progress=False, photo_dir=PROCEDURAL, log=lines.append)
    assert not [line for line in lines if line.startswith("textures:")]
    # The demo reuses such a drive only for procedural facades, never in place of photographs.
    assert _reusable_drive(tmp_path / "asked", TINY, PROCEDURAL)
    with pytest.raises(FileExistsError, match="holds the drive with procedural facade textures, not photos"):
        _reusable_drive(tmp_path / "asked", TINY, "photos")


@pytest.mark.cli
def test_cli_simulate_photos_procedural(tmp_path, capsys):
    options = tmp_path / "tiny.json"
    options.write_text(json.dumps({"pano_width": 128, "frame_width": 64, "frame_height": 48, "frame_rate_hz": 0.5}))
    out = tmp_path / "drive"
    assert cli.main(["simulate", str(out), "--length-m", "84", "--options", str(options), "--photos", "procedural"]) == 0
    assert "(facade textures: procedural)" in capsys.readouterr().out
    assert Dataset.open(out).meta["generator"]["textures"] == {"source": PROCEDURAL}
    # A folder that holds no photographs is a one-line error, before any simulation.
    assert cli.main(["simulate", str(tmp_path / "other"), "--photos", str(tmp_path / "none"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is not a folder" in err and "'procedural'" in err
    assert not (tmp_path / "other").exists()
    assert cli.main(["demo", "--out", str(tmp_path / "demo"), "--photos", str(tmp_path), "-q"]) == 2
    assert "none of" in capsys.readouterr().err and not (tmp_path / "demo").exists()
