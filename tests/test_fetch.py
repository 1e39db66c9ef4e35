"""gsvloc.fetch and ``gsvloc fetch``: routes, the Street View source on fakes of streetlevel, resume, failures.

No test touches the network: streetlevel's ``find_panorama``, ``find_panorama_by_id`` and
``get_panorama`` are replaced by a fake street whose answers are streetlevel's own data
classes, filled as its parser (streetlevel/streetview/parse.py) fills real answers.
"""

from __future__ import annotations

import copy
import csv
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import requests
from PIL import Image

import gsvloc
import gsvloc.fetch as fetch
from gsvloc import _core, cli
from gsvloc.fetch import runner
from gsvloc.geo import LocalFrame
from gsvloc.io import InputError
from gsvloc.store import PanoramaStore

from conftest import SHARED_DATA

streetview = pytest.importorskip("streetlevel.streetview")
from streetlevel.dataclasses import Size  # noqa: E402
from streetlevel.streetview import StreetViewPanorama  # noqa: E402
from streetlevel.streetview.panorama import CaptureDate, DepthMap  # noqa: E402

pytestmark = [pytest.mark.unit]

ORIGIN = LocalFrame(48.137, 11.575)  # a street in Munich, running east
FAST = {"rate_hz": 1e6, "backoff_s": 0.0, "zoom": 0}


def geodetic(east_m: float, north_m: float) -> tuple[float, float]:
    lat, lon, _ = ORIGIN.to_geodetic(np.array([east_m, north_m, 0.0]))
    return float(lat), float(lon)


def enu(lat_deg, lon_deg) -> np.ndarray:
    return ORIGIN.to_enu(lat_deg, lon_deg, 0.0)


# ------------------------------------------------------------------------ the fake street


def depth_map(seed: int) -> DepthMap:
    """A small depth map as streetlevel's parser returns it: (h, w) float64 metres, -1 for the sky."""
    data = np.random.default_rng(seed).uniform(2.0, 40.0, (8, 16))
    data[:3] = -1.0
    return DepthMap(16, 8, data)


def image_of(pano_id: str, size: Size) -> Image.Image:
    seed = sum(pano_id.encode())
    pixels = np.random.default_rng(seed).integers(0, 256, (size.y, size.x, 3), dtype=np.uint8)
    return Image.fromarray(pixels, "RGB")


class FakeStreet:
    """Panoramas every 10 m along the route, 2 m north of it, each with one older capture.

    ``full[id]`` is what find_panorama_by_id answers (with image sizes); the radius search
    answers the same record with its ``historical`` list, whose entries carry only what
    parse.py reads for "other" panoramas: id, position, elevation, angles and the date.
    """

    def __init__(self, n: int = 6, spacing_m: float = 10.0, north_m: float = 2.0) -> None:
        self.full: dict[str, StreetViewPanorama] = {}
        self.current: list[str] = []
        for i in range(n):
            lat, lon = geodetic(spacing_m * i, north_m)
            pano = self._pano(f"svPano{i:02d}", lat, lon, heading=90.0 + i, tilt=91.5, roll=-0.8,
                              elevation=520.0 + i, date=CaptureDate(2023, 6))
            old_lat, old_lon = geodetic(spacing_m * i + 0.3, north_m)
            old = self._pano(f"svOld{i:02d}", old_lat, old_lon, heading=270.0 - i, tilt=89.0, roll=0.5,
                             elevation=519.0 + i, date=CaptureDate(2015, 8))
            self.full[pano.id], self.full[old.id] = pano, old
            self.current.append(pano.id)
        self.calls = {"find": 0, "by_id": 0, "get": 0}
        self.gets: list[str] = []
        self.find_errors: list[BaseException] = []  # raised (in order) by the next find_panorama calls
        self.get_errors: dict[str, list[BaseException]] = {}  # per pano id, raised by its next get_panorama calls
        self.broken_images: dict[str, Image.Image] = {}  # pano id -> the image get_panorama answers instead
        self.loose_radius_m: float | None = None  # a server that answers beyond the radius asked for

    @staticmethod
    def _pano(pano_id, lat, lon, *, heading, tilt, roll, elevation, date) -> StreetViewPanorama:
        return StreetViewPanorama(id=pano_id, lat=lat, lon=lon, heading=math.radians(heading),
                                  pitch=math.radians(90 - tilt), roll=math.radians(roll), elevation=elevation,
                                  date=date, tile_size=Size(512, 512), image_sizes=[Size(256, 128), Size(512, 256)],
                                  source="launch", country_code="DE", copyright_message="© 2023 Google")

    def add(self, pano: StreetViewPanorama) -> None:
        self.full[pano.id] = pano
        self.current.append(pano.id)

    def install(self, monkeypatch) -> FakeStreet:
        monkeypatch.setattr(streetview, "find_panorama", self.find_panorama)
        monkeypatch.setattr(streetview, "find_panorama_by_id", self.find_panorama_by_id)
        monkeypatch.setattr(streetview, "get_panorama", self.get_panorama)
        return self

    def find_panorama(self, lat, lon, radius=50, locale="en", search_third_party=False, session=None):
        self.calls["find"] += 1
        if self.find_errors:
            raise self.find_errors.pop(0)
        reach = self.loose_radius_m if self.loose_radius_m is not None else radius
        here = enu(lat, lon)
        best = min(self.current, key=lambda i: np.linalg.norm(enu(self.full[i].lat, self.full[i].lon) - here))
        if np.linalg.norm(enu(self.full[best].lat, self.full[best].lon) - here) > reach:
            return None
        answer = copy.copy(self.full[best])  # a radius answer: no depth, the other dates listed
        old = self.full.get(best.replace("svPano", "svOld")) if best.startswith("svPano") else None
        answer.historical = []
        if old is not None:
            answer.historical = [StreetViewPanorama(id=old.id, lat=old.lat, lon=old.lon, elevation=old.elevation,
                                                    heading=old.heading, pitch=old.pitch, roll=old.roll,
                                                    date=CaptureDate(old.date.year, old.date.month))]
        return answer

    def find_panorama_by_id(self, panoid, download_depth=False, locale="en", session=None):
        self.calls["by_id"] += 1
        if panoid not in self.full:
            return None
        answer = copy.copy(self.full[panoid])
        answer.historical = []
        if download_depth:
            answer.depth = depth_map(sum(panoid.encode()))
        return answer

    def get_panorama(self, pano, zoom=5):
        self.calls["get"] += 1
        self.gets.append(pano.id)
        errors = self.get_errors.get(pano.id)
        if errors:
            error = errors.pop(0)
            if getattr(error, "_forever", False):
                errors.append(error)
            raise error
        if pano.id in self.broken_images:
            return self.broken_images[pano.id]
        assert pano.image_sizes, "get_panorama needs the image sizes (a by-id or radius answer)"
        return image_of(pano.id, pano.image_sizes[max(0, min(zoom, len(pano.image_sizes) - 1))])


def forever(error: BaseException) -> BaseException:
    error._forever = True
    return error


def street_route(tmp_path: Path, length_m: float = 50.0) -> Path:
    """A GeoJSON LineString along the street (north = 0)."""
    a, b = geodetic(0.0, 0.0), geodetic(length_m, 0.0)
    path = tmp_path / "route.geojson"
    path.write_text('{"type": "LineString", "coordinates": [[%r, %r], [%r, %r]]}' % (a[1], a[0], b[1], b[0]))
    return path


@pytest.fixture(autouse=True)
def no_network(monkeypatch):
    """Any attempt to open a network connection fails the test."""
    import socket

    def refuse(self, *args, **kwargs):
        raise AssertionError("a test of gsvloc.fetch tried to use the network")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket.socket, "connect_ex", refuse)


@pytest.fixture
def street(monkeypatch) -> FakeStreet:
    return FakeStreet().install(monkeypatch)


def report_rows(report) -> list[dict]:
    with open(report.report_path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------- routes


def spacing_along(points: np.ndarray) -> np.ndarray:
    e = enu(points[:, 0], points[:, 1])
    return np.hypot(*np.diff(e[:, :2], axis=0).T)


def test_a_line_is_sampled_every_spacing_along_its_length_ends_included():
    vertices = np.array([geodetic(0, 0), geodetic(95, 0), geodetic(95, 40)])
    samples = fetch.Route(lines=(vertices,)).samples(10.0)
    e = enu(samples[:, 0], samples[:, 1])
    np.testing.assert_allclose(e[0, :2], [0, 0], atol=1e-6)
    np.testing.assert_allclose(e[-1, :2], [95, 40], atol=1e-6)
    assert len(samples) == 15  # 0, 10, ..., 130 along the path, then the end at 135
    # Along the path every sample is 10 m from the previous one: on the first leg, around the
    # corner (5 m before it, 5 m after it: a 7.07 m chord) and up the second leg.
    along = np.where(e[:, 1] < 1e-6, e[:, 0], 95 + e[:, 1])
    np.testing.assert_allclose(np.diff(along)[:-1], 10.0, atol=1e-3)
    assert np.diff(along)[-1] == pytest.approx(5.0, abs=1e-3)
    on_path = (np.abs(e[:, 1]) < 1e-3) | (np.abs(e[:, 0] - 95) < 1e-3)
    assert on_path.all()
    assert len(fetch.Route(lines=(vertices,)).samples(50.0)) == 4  # 0, 50, 100, end


def test_samples_closer_than_half_the_spacing_are_dropped():
    # Standing still (GPS jitter) and coming back along the same street look nothing up twice.
    jitter = np.array([geodetic(0.3 * (i % 2), 0.2 * (i % 3)) for i in range(50)])
    assert len(fetch.Route(lines=(jitter,)).samples(10.0)) == 1
    there_and_back = np.array([geodetic(0, 0), geodetic(100, 0), geodetic(0, 0)])
    assert len(fetch.Route(lines=(there_and_back,)).samples(10.0)) == 11


def test_bbox_is_covered_by_a_grid_at_the_spacing():
    south, west = geodetic(0, 0)
    north, east = geodetic(0, 95)[0], geodetic(95, 0)[1]
    route = fetch.read_route(f"bbox:{south},{west},{north},{east}")
    assert route.bbox_deg == (south, west, north, east)
    samples = route.samples(10.0)
    e = enu(samples[:, 0], samples[:, 1])
    assert len(samples) == 11 * 11
    assert e[:, 0].min() == pytest.approx(0, abs=1e-6) and e[:, 0].max() == pytest.approx(95, abs=0.01)
    assert e[:, 1].min() == pytest.approx(0, abs=1e-6) and e[:, 1].max() == pytest.approx(95, abs=0.01)
    # Every point of the box is within half a diagonal step of a sample.
    from scipy.spatial import cKDTree

    probe = np.random.default_rng(0).uniform(0, 95, (500, 2))
    d, _ = cKDTree(e[:, :2]).query(probe)
    assert d.max() <= 10.0 / math.sqrt(2) + 1e-6
    assert len(route.samples(50.0)) == 9


def test_bbox_across_the_antimeridian_and_bad_boxes():
    route = fetch.read_route("bbox:-17.001,179.9995,-17.0,-179.9995")
    samples = route.samples(20.0)
    assert samples[:, 1].min() >= -180 and samples[:, 1].max() < 180
    assert ((samples[:, 1] > 179.99) | (samples[:, 1] < -179.99)).all()
    assert len(samples) > 10
    for text, fragment in (("bbox:1,2,3", "four numbers"), ("bbox:3,2,1,4", "south"),
                           ("bbox:1,200,2,3", "longitudes"), ("bbox:a,b,c,d", "four numbers")):
        with pytest.raises(InputError, match=fragment):
            fetch.read_route(text)
    with pytest.raises(ValueError, match="more than"):
        fetch.read_route("bbox:0,0,10,10").samples(1.0)
    with pytest.raises(ValueError, match="spacing_m must be a positive"):
        route.samples(0.0)


def test_gpx_tracks_and_routes_are_read_with_any_namespace(tmp_path):
    a, b, c = geodetic(0, 0), geodetic(50, 0), geodetic(50, 30)
    gpx = tmp_path / "drive.gpx"
    gpx.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
  <trk><name>t</name>
    <trkseg><trkpt lat="{a[0]}" lon="{a[1]}"><ele>520</ele></trkpt><trkpt lat="{b[0]}" lon="{b[1]}"/></trkseg>
    <trkseg><trkpt lat="{c[0]}" lon="{c[1]}"/></trkseg>
  </trk>
  <rte><rtept lat="{b[0]}" lon="{b[1]}"/><rtept lat="{c[0]}" lon="{c[1]}"/></rte>
</gpx>""")
    route = fetch.read_route(gpx)
    assert [len(line) for line in route.lines] == [2, 1, 2]
    np.testing.assert_allclose(route.lines[0][1], b)
    samples = route.samples(10.0)
    e = enu(samples[:, 0], samples[:, 1])
    # 0..50 east (6), the single point (50, 30), then 50 north 0..30 minus what the thinning drops
    assert len(samples) == 6 + 1 + 2
    np.testing.assert_allclose(spacing_along(samples[:6]), 10.0, atol=1e-3)
    assert np.isclose(e[6, :2], [50, 30], atol=1e-3).all()
    bad = tmp_path / "bad.gpx"
    bad.write_text('<gpx><trk><trkseg><trkpt lat="91" lon="0"/></trkseg></trk></gpx>')
    with pytest.raises(InputError, match=r"lat='91'"):
        fetch.read_route(bad)
    bad.write_text('<gpx><trk>\n<trkseg></trk></gpx>')
    with pytest.raises(InputError, match="line 2"):
        fetch.read_route(bad)


def test_geojson_features_and_bare_geometries(tmp_path):
    a, b, c = geodetic(0, 0), geodetic(30, 0), geodetic(0, 60)
    collection = tmp_path / "track.geojson"
    collection.write_text(f"""{{"type": "FeatureCollection", "features": [
        {{"type": "Feature", "properties": {{}}, "geometry": {{"type": "LineString",
          "coordinates": [[{a[1]}, {a[0]}, 520.0], [{b[1]}, {b[0]}]]}}}},
        {{"type": "Feature", "properties": {{}}, "geometry": {{"type": "Point", "coordinates": [{c[1]}, {c[0]}]}}}},
        {{"type": "Feature", "properties": {{}}, "geometry": null}}]}}""")
    samples = fetch.read_route(collection).samples(10.0)
    e = enu(samples[:, 0], samples[:, 1])
    np.testing.assert_allclose(e[:, :2], [[0, 0], [10, 0], [20, 0], [30, 0], [0, 60]], atol=1e-3)
    bare = tmp_path / "multi.json"
    bare.write_text(f'{{"type": "MultiLineString", "coordinates": [[[{a[1]}, {a[0]}], [{b[1]}, {b[0]}]], '
                    f'[[{c[1]}, {c[0]}], [{a[1]}, {a[0]}]]]}}')
    assert [len(line) for line in fetch.read_route(bare).lines] == [2, 2]
    bare.write_text('{"type": "Polygon", "coordinates": []}')
    with pytest.raises(InputError, match="Polygon"):
        fetch.read_route(bare)
    bare.write_text('{"type": "LineString", "coordinates": [[11.5, 95.0]]}')
    with pytest.raises(InputError, match=r"coordinates\[0\]"):
        fetch.read_route(bare)


def test_drive_folders_gps_csv_and_comma2k19_segments_are_routes(tmp_path):
    from gsvloc.dataset import DatasetWriter
    from gsvloc.types import GpsFixes

    points = np.array([geodetic(5.0 * i, 0.0) for i in range(21)])
    gps = GpsFixes(t_s=np.arange(21.0), lat_deg=points[:, 0], lon_deg=points[:, 1], alt_m=np.full(21, 520.0),
                   horizontal_accuracy_m=np.full(21, 3.0))
    writer = DatasetWriter(tmp_path / "drive", camera=gsvloc.Camera.from_fov(60.0, 64, 48), enu_origin=ORIGIN,
                           rates_hz={"gps": 1.0})
    writer.write_gps(gps)
    route = fetch.read_route(tmp_path / "drive")
    np.testing.assert_allclose(route.lines[0], points)
    assert len(route.samples(10.0)) == 11
    only_gps = tmp_path / "gps_only"
    only_gps.mkdir()
    (only_gps / "gps.csv").write_bytes((tmp_path / "drive" / "gps.csv").read_bytes())
    np.testing.assert_allclose(fetch.read_route(only_gps).lines[0], points)
    np.testing.assert_allclose(fetch.read_route(only_gps / "gps.csv").lines[0], points)
    with pytest.raises(InputError, match="neither a drive folder"):
        fetch.read_route(tmp_path)
    with pytest.raises(InputError, match="no such route"):
        fetch.read_route(tmp_path / "missing.gpx")


@pytest.mark.realdata
def test_a_comma2k19_segment_is_followed_along_its_reference():
    segment = SHARED_DATA / "comma2k19" / "segment"
    if not segment.is_dir():
        pytest.fail(f"shared test data is missing: {segment}")
    from gsvloc.readers import read_comma2k19

    reference = read_comma2k19(segment).reference
    route = fetch.read_route(segment)
    np.testing.assert_allclose(route.lines[0], np.column_stack([reference.lat_deg, reference.lon_deg]))
    samples = route.samples(10.0)
    frame = LocalFrame(float(reference.lat_deg[0]), float(reference.lon_deg[0]))
    e = frame.to_enu(samples[:, 0], samples[:, 1], 0.0)
    steps = np.hypot(*np.diff(e[:, :2], axis=0).T)
    assert len(samples) > 20 and steps.max() <= 10.0 + 1e-6 and np.median(steps) > 9.0


# --------------------------------------------------------------------- metadata conversion


def test_google_angles_map_onto_gsvloc_conventions():
    assert fetch.angles_from_google(-10.0, 94.0, 5.0) == (350.0, 4.0, 5.0)
    assert fetch.angles_from_google(None, None, None) == (None, 0.0, 0.0)
    # streetlevel: heading = radians(h), pitch = radians(90 - tilt), roll = radians(r)
    h, p, r = fetch.angles_from_streetlevel(math.radians(37.0), math.radians(90 - 94.0), math.radians(-3.0))
    assert (h, p, r) == pytest.approx((37.0, 4.0, -3.0))


def marker_panorama(directions: list[np.ndarray], heading_deg, pitch_deg, roll_deg, width=2048):
    """Render a panorama at the origin with a red square 10 m away along each ENU direction."""
    scene = _core.Scene()
    red = scene.add_texture(np.dstack([np.zeros((8, 8)), np.zeros((8, 8)), np.full((8, 8), 255)]).astype(np.uint8))
    for d in directions:
        d = d / np.linalg.norm(d)
        u = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(u, d)
        scene.add_quad(10.0 * d - 0.25 * u - 0.25 * v, 0.5 * u, 0.5 * v, red)
    return scene.render_panorama(width, width // 2, [0.0, 0.0, 0.0], heading_deg, pitch_deg, roll_deg)


def red_centroid_near(image: np.ndarray, uv: np.ndarray, half: int = 40) -> np.ndarray:
    x0, y0 = int(round(uv[0])) - half, int(round(uv[1])) - half
    window = image[y0: y0 + 2 * half + 1, x0: x0 + 2 * half + 1]
    mask = (window[..., 2] > 200) & (window[..., 1] < 60) & (window[..., 0] < 60)
    assert mask.sum() > 20, f"no marker near {uv}"
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean() + x0, ys.mean() + y0])


def unit(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.sin(a), math.cos(e) * math.cos(a), math.sin(e)])


@pytest.mark.bindings
@pytest.mark.parametrize("google", [(37.0, 94.0, 0.0), (200.0, 90.0, 6.0), (300.0, 86.5, -4.0)])
def test_converted_street_view_angles_put_known_directions_on_the_right_pixels(google):
    """The truth is Google's own description of a panorama, built without gsvloc's conventions.

    Google's heading is the compass direction of the image's centre column, its tilt the
    elevation of the centre plus 90, and a positive roll lowers the image's right side:
    the direction seen by the pixel a quarter turn right of the centre (u = 3W/4) is the
    centre's level right-hand direction turned down by the roll about the centre ray.
    """
    heading, tilt, roll = google
    pano = StreetViewPanorama(id="t", lat=48.1, lon=11.5, heading=math.radians(heading),
                              pitch=math.radians(90 - tilt), roll=math.radians(roll))  # as parse.py fills it
    record = fetch.StreetViewSource().record(pano)
    width, height = 2048, 1024
    centre = unit(heading, tilt - 90.0)
    level_right = np.array([math.cos(math.radians(heading)), -math.sin(math.radians(heading)), 0.0])
    level_right -= centre * (level_right @ centre)
    level_right /= np.linalg.norm(level_right)
    up = np.cross(level_right, centre)
    right = math.cos(math.radians(roll)) * level_right - math.sin(math.radians(roll)) * up
    expected = {"centre": (centre, np.array([width / 2 - 0.5, height / 2 - 0.5])),
                "right": (right, np.array([3 * width / 4 - 0.5, height / 2 - 0.5]))}
    enu_from_pano = gsvloc.enu_from_pano(record.heading_deg, record.pitch_deg, record.roll_deg)
    for name, (direction, pixel) in expected.items():
        uv = gsvloc.pano_pixel_from_enu_direction(enu_from_pano.T @ direction, width, height, 0.0)
        np.testing.assert_allclose(uv, pixel, atol=1e-6, err_msg=name)
    image = marker_panorama([centre, right], record.heading_deg, record.pitch_deg, record.roll_deg, width)
    for name, (direction, pixel) in expected.items():
        np.testing.assert_allclose(red_centroid_near(image, pixel), pixel, atol=0.5, err_msg=name)


# ---------------------------------------------------------------------------- the fetch


def test_fetch_imports_the_panoramas_along_the_route_with_their_metadata(tmp_path, street):
    store_path = tmp_path / "city.sqlite"
    report = fetch.fetch_along(store_path, street_route(tmp_path), FAST, progress=False)
    folder = tmp_path / "city_panoramas"
    assert report.folder == str(folder) and Path(report.report_path) == folder / "fetch_report.csv"
    assert report.samples == 6 and report.found == 6 and report.kept == 6
    assert report.fetched == 6 and report.failed == 0 and report.depth_kept == 6
    assert sorted(street.gets) == street.current  # each downloaded once (deduplicated by id)
    with PanoramaStore(store_path) as store:
        assert len(store) == 6
        for i, pano_id in enumerate(street.current):
            p = store.get(pano_id)
            truth = street.full[pano_id]
            assert (p.lat_deg, p.lon_deg) == pytest.approx((truth.lat, truth.lon), abs=1e-12)
            assert p.alt_m == pytest.approx(520.0 + i)
            assert p.heading_deg == pytest.approx(90.0 + i)
            assert p.pitch_deg == pytest.approx(1.5)  # tilt 91.5
            assert p.roll_deg == pytest.approx(-0.8)
            assert p.captured == "2023-06"
            assert p.image_path == folder / f"{pano_id}.jpg"
            assert (p.width_px, p.height_px) == (256, 128)
            assert cv2.imread(str(p.image_path)).shape == (128, 256, 3)
            want = np.where(depth_map(sum(pano_id.encode())).data < 0, np.inf, depth_map(sum(pano_id.encode())).data)
            depth = fetch.read_depth(store, pano_id)
            assert depth.dtype == np.float32 and depth.shape == (8, 16)
            np.testing.assert_allclose(depth, want.astype(np.float32))
            assert store.has_cached(pano_id, fetch.DEPTH_KEY)
    rows = report_rows(report)
    assert [r["status"] for r in rows] == ["fetched"] * 6
    assert {r["pano_id"] for r in rows} == set(street.current)
    # The folder is a panorama folder in the import format: importable elsewhere as it is.
    with PanoramaStore(tmp_path / "other.sqlite") as other:
        other.import_folder(folder)
        assert sorted(p.pano_id for p in other.all()) == street.current


def test_a_second_run_fetches_nothing_new_and_duplicates_nothing(tmp_path, street):
    store_path, route = tmp_path / "city.sqlite", street_route(tmp_path)
    fetch.fetch_along(store_path, route, FAST, progress=False)
    manifest = (tmp_path / "city_panoramas" / "panoramas.csv").read_text()
    gets = street.calls["get"]
    again = fetch.fetch_along(store_path, route, FAST, progress=False)
    assert street.calls["get"] == gets
    assert again.fetched == 0 and again.counts == {"in_store": 6}
    with PanoramaStore(store_path) as store:
        assert len(store) == 6
    assert (tmp_path / "city_panoramas" / "panoramas.csv").read_text() == manifest


def test_images_already_on_disk_are_imported_without_downloading_and_bad_ones_again(tmp_path, street):
    store_path, route = tmp_path / "city.sqlite", street_route(tmp_path)
    fetch.fetch_along(store_path, route, FAST, progress=False)
    folder = tmp_path / "city_panoramas"
    data = (folder / "svPano02.jpg").read_bytes()
    (folder / "svPano02.jpg").write_bytes(data[: len(data) // 3])  # truncated: must be fetched again
    for name in ("city.sqlite", "city.sqlite-wal", "city.sqlite-shm"):
        (tmp_path / name).unlink(missing_ok=True)
    street.gets.clear()
    report = fetch.fetch_along(store_path, route, FAST, progress=False)
    assert street.gets == ["svPano02"]
    assert report.counts == {"on_disk": 5, "fetched": 1}
    with PanoramaStore(store_path) as store:
        assert len(store) == 6
        assert fetch.read_depth(store, "svPano04").shape == (8, 16)  # the depth file is imported too


def test_an_interrupted_fetch_keeps_what_it_downloaded_and_the_next_run_finishes(tmp_path, street):
    store_path, route = tmp_path / "city.sqlite", street_route(tmp_path)
    street.get_errors["svPano03"] = [KeyboardInterrupt()]
    with pytest.raises(KeyboardInterrupt):
        fetch.fetch_along(store_path, route, FAST, progress=False)
    with PanoramaStore(store_path) as store:
        assert sorted(p.pano_id for p in store.all()) == ["svPano00", "svPano01", "svPano02"]
    with open(tmp_path / "city_panoramas" / "fetch_report.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["status"] for r in rows] == ["fetched"] * 3
    street.gets.clear()
    report = fetch.fetch_along(store_path, route, FAST, progress=False)
    assert street.gets == ["svPano03", "svPano04", "svPano05"]
    assert report.counts == {"in_store": 3, "fetched": 3}


def test_history_brings_the_other_capture_dates(tmp_path, street):
    store_path = tmp_path / "city.sqlite"
    report = fetch.fetch_along(store_path, street_route(tmp_path), {**FAST, "history": True}, progress=False)
    assert report.found == 12 and report.fetched == 12
    with PanoramaStore(store_path) as store:
        assert len(store) == 12
        old = store.get("svOld03")
        assert old.captured == "2015-08"
        assert old.heading_deg == pytest.approx(267.0) and old.pitch_deg == pytest.approx(-1.0)
        assert old.roll_deg == pytest.approx(0.5) and old.alt_m == pytest.approx(522.0)
        near = store.near(*geodetic(30.0, 2.0), radius_m=1.0)
        assert sorted(p.captured for p in near) == ["2015-08", "2023-06"]


def test_without_depth_no_depth_is_asked_for_or_kept(tmp_path, street):
    store_path = tmp_path / "city.sqlite"
    report = fetch.fetch_along(store_path, street_route(tmp_path), {**FAST, "depth": False}, progress=False)
    assert report.fetched == 6 and report.depth_kept == 0
    assert street.calls["by_id"] == 0  # the radius answers are complete for downloading
    with PanoramaStore(store_path) as store:
        assert fetch.read_depth(store, "svPano00") is None


def test_panoramas_farther_than_the_radius_from_the_route_are_not_fetched(tmp_path, monkeypatch):
    street = FakeStreet(n=0)
    lat, lon = geodetic(20.0, 45.0)
    street.add(FakeStreet._pano("svFar", lat, lon, heading=0.0, tilt=90.0, roll=0.0, elevation=500.0,
                                date=CaptureDate(2020, 1)))
    street.loose_radius_m = 100.0
    street.install(monkeypatch)
    report = fetch.fetch_along(tmp_path / "s.sqlite", street_route(tmp_path), FAST, progress=False)
    assert report.found == 1 and report.kept == 0 and street.calls["get"] == 0
    assert report.rows[0].status == "out_of_radius" and "45.0 m from the route" in report.rows[0].message


def test_a_network_error_is_retried_with_backoff_then_succeeds(tmp_path, street, monkeypatch):
    sleeps = []
    monkeypatch.setattr(runner, "_sleep", sleeps.append)
    street.find_errors = [requests.exceptions.ConnectionError("reset"), requests.exceptions.Timeout("slow")]
    street.get_errors["svPano01"] = [requests.exceptions.HTTPError("503", response=_response(503))]
    report = fetch.fetch_along(tmp_path / "s.sqlite", street_route(tmp_path),
                               {**FAST, "backoff_s": 0.5, "max_backoff_s": 0.75}, progress=False)
    assert report.fetched == 6 and report.failed == 0
    assert [s for s in sleeps if s >= 0.1] == [0.5, 0.75, 0.5]  # 0.5, then doubled but capped; then the 503
    assert street.calls["find"] == 6 + 2


def test_a_call_that_keeps_failing_is_a_report_row_and_the_rest_goes_on(tmp_path, street, monkeypatch):
    monkeypatch.setattr(runner, "_sleep", lambda s: None)
    street.get_errors["svPano03"] = [forever(requests.exceptions.ConnectionError("no route to host"))]
    street.get_errors["svPano04"] = [requests.exceptions.HTTPError("404", response=_response(404))]
    report = fetch.fetch_along(tmp_path / "s.sqlite", street_route(tmp_path), {**FAST, "max_retries": 2},
                               progress=False)
    assert report.fetched == 4 and report.failed == 2 and report.failures == {"download": 2}
    assert street.gets.count("svPano03") == 3  # the first try and two retries
    assert street.gets.count("svPano04") == 1  # a 404 is not retried
    rows = {r["pano_id"]: r for r in report_rows(report)}
    assert rows["svPano03"]["stage"] == "download" and rows["svPano03"]["status"] == "failed"
    assert "gave up after 3 attempt(s)" in rows["svPano03"]["message"] and "no route to host" in rows["svPano03"][
        "message"]
    assert rows["svPano04"]["status"] == "failed" and "HTTPError" in rows["svPano04"]["message"]
    with PanoramaStore(tmp_path / "s.sqlite") as store:
        assert "svPano03" not in store and "svPano04" not in store and len(store) == 4
    assert not (tmp_path / "s_panoramas" / "svPano03.jpg").exists()
    # A failed lookup is a row too, naming the sample.
    street.find_errors = [requests.exceptions.ConnectionError("down")] * 3
    again = fetch.fetch_along(tmp_path / "s.sqlite", street_route(tmp_path), {**FAST, "max_retries": 2},
                              progress=False)
    lookup = [r for r in again.rows if r.stage == "lookup" and r.status == "failed"]
    assert len(lookup) == 1 and lookup[0].sample == 0 and "sample (" in lookup[0].message


def test_invalid_images_are_rejected_not_imported(tmp_path, street):
    street.broken_images["svPano02"] = Image.new("RGB", (300, 100))
    street.broken_images["svPano05"] = Image.new("RGB", (64, 32))
    report = fetch.fetch_along(tmp_path / "s.sqlite", street_route(tmp_path), FAST, progress=False)
    assert report.fetched == 4 and report.failures == {"validate": 2}
    messages = {r.pano_id: r.message for r in report.rows if r.status == "failed"}
    assert "300x100, not 2:1" in messages["svPano02"]
    assert "narrower than min_width_px=256" in messages["svPano05"]
    with PanoramaStore(tmp_path / "s.sqlite") as store:
        assert "svPano02" not in store and "svPano05" not in store
    assert not (tmp_path / "s_panoramas" / "svPano02.jpg").exists()


def test_validate_image_and_is_transient():
    ok, buf = cv2.imencode(".jpg", np.zeros((64, 128, 3), np.uint8))
    assert fetch.validate_image(buf.tobytes(), 64) == (128, 64)
    with pytest.raises(ValueError, match="does not decode"):
        fetch.validate_image(b"\xff\xd8 not really a jpeg", 64)
    with pytest.raises(ValueError, match="does not decode"):
        fetch.validate_image(b"", 64)
    import aiohttp

    assert fetch.is_transient(requests.exceptions.ConnectionError())
    assert fetch.is_transient(requests.exceptions.HTTPError(response=_response(429)))
    assert fetch.is_transient(requests.exceptions.HTTPError(response=_response(502)))
    assert not fetch.is_transient(requests.exceptions.HTTPError(response=_response(403)))
    assert not fetch.is_transient(requests.exceptions.MissingSchema())
    assert fetch.is_transient(TimeoutError())
    assert fetch.is_transient(aiohttp.ClientConnectionError())
    assert fetch.is_transient(aiohttp.ClientResponseError(None, (), status=500))
    assert not fetch.is_transient(aiohttp.ClientResponseError(None, (), status=404))
    assert not fetch.is_transient(ValueError("parse"))
    assert not fetch.is_transient(IndexError())


def test_calls_are_rate_limited(tmp_path, street, monkeypatch):
    clock = [1000.0]
    monkeypatch.setattr(runner, "_monotonic", lambda: clock[0])
    monkeypatch.setattr(runner, "_sleep", lambda s: clock.__setitem__(0, clock[0] + s))
    times = []
    find = street.find_panorama

    def timed(*args, **kwargs):
        times.append(clock[0])
        clock[0] += 0.01  # the call itself takes 10 ms
        return find(*args, **kwargs)

    monkeypatch.setattr(streetview, "find_panorama", timed)
    fetch.fetch_along(tmp_path / "s.sqlite", street_route(tmp_path), {**FAST, "rate_hz": 4.0}, progress=False)
    np.testing.assert_allclose(np.diff(times), 0.25)


def test_options_are_checked():
    with pytest.raises(TypeError, match="closest field is 'radius_m'"):
        fetch.FetchOptions(radius=3)
    for bad in ({"radius_m": 0}, {"spacing_m": -1}, {"zoom": 9}, {"rate_hz": 0}, {"source": "bing"},
                {"history": 1}, {"jpeg_quality": 0}):
        with pytest.raises(ValueError, match=f"FetchOptions.{next(iter(bad))}"):
            fetch.FetchOptions(**bad).check()
    assert fetch.FetchOptions.from_dict({"history": True}).history is True


def test_the_source_interface_is_what_the_runner_uses(tmp_path):
    """A source is any object with the five methods: here one without a network library at all."""
    lat, lon = geodetic(10.0, 1.0)
    ok, buf = cv2.imencode(".png", np.full((128, 256, 3), 90, np.uint8))

    class Plain:
        name = "plain"

        def find(self, lat_deg, lon_deg, radius_m):
            return [fetch.SourcePanorama("plain1", lat, lon, None, None, 2.0, 0.0, "2020-02", "plain")]

        def history(self, panorama):
            return []

        def resolve(self, panorama, *, depth):
            return panorama

        def download(self, panorama, zoom):
            return buf.tobytes()

        def depth(self, panorama):
            return None

    assert isinstance(Plain(), fetch.PanoramaSource)
    report = fetch.fetch_along(tmp_path / "p.sqlite", street_route(tmp_path, 20.0), FAST, source=Plain(),
                               progress=False)
    assert report.fetched == 1 and report.no_heading == 1
    with PanoramaStore(tmp_path / "p.sqlite") as store:
        p = store.get("plain1")
        assert p.heading_deg is None and p.alt_m is None and p.pitch_deg == 2.0 and p.captured == "2020-02"


def test_import_folder_can_import_only_some_ids(tmp_path):
    ok, buf = cv2.imencode(".jpg", np.zeros((32, 64, 3), np.uint8))
    lines = ["pano_id,file,lat_deg,lon_deg,heading_deg"]
    for i in range(3):
        (tmp_path / f"p{i}.jpg").write_bytes(buf.tobytes())
        lines.append(f"p{i},p{i}.jpg,48.1,11.{i},{i}")
    (tmp_path / "panoramas.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "p2.jpg").write_bytes(b"broken, but not imported")
    with PanoramaStore(tmp_path / "s.sqlite") as store:
        report = store.import_folder(tmp_path, pano_ids=["p0", "p1"])
        assert report.imported == 2 and sorted(p.pano_id for p in store.all()) == ["p0", "p1"]
        with pytest.raises(InputError, match="no record of pano_id"):
            store.import_folder(tmp_path, pano_ids=["p9"])


def _response(status: int) -> requests.Response:
    response = requests.Response()
    response.status_code = status
    return response


# ------------------------------------------------------------------------------ the CLI


@pytest.mark.cli
def test_cli_fetch_end_to_end(tmp_path, street, capsys):
    a, b = geodetic(0.0, 0.0), geodetic(50.0, 0.0)
    gpx = tmp_path / "drive.gpx"
    gpx.write_text(f'<gpx xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg><trkpt lat="{a[0]}" lon="{a[1]}"/>'
                   f'<trkpt lat="{b[0]}" lon="{b[1]}"/></trkseg></trk></gpx>')
    store = tmp_path / "city.sqlite"
    args = ["fetch", str(store), "--along", str(gpx), "--zoom", "0", "--rate-hz", "1000", "--history"]
    assert cli.main(args) == cli.EXIT_OK
    out = capsys.readouterr().out
    assert "12 fetched" in out and "0 failed" in out and "fetch_report.csv" in out
    with PanoramaStore(store) as db:
        assert len(db) == 12
    assert cli.main(args + ["--quiet"]) == cli.EXIT_OK
    assert capsys.readouterr().out == ""
    with PanoramaStore(store) as db:
        assert len(db) == 12
    assert cli.main(["fetch", str(store), "--along", "bbox:1,2"]) == cli.EXIT_USER_ERROR
    assert "four numbers" in capsys.readouterr().err
    assert cli.main(["fetch", str(store), "--along", str(gpx), "--radius-m", "-1"]) == cli.EXIT_USER_ERROR
    assert "FetchOptions.radius_m" in capsys.readouterr().err


@pytest.mark.cli
def test_cli_fetch_without_streetlevel_says_how_to_install(tmp_path, monkeypatch, capsys):
    for name in [m for m in sys.modules if m == "streetlevel" or m.startswith("streetlevel.")]:
        monkeypatch.setitem(sys.modules, name, None)
    code = cli.main(["fetch", str(tmp_path / "s.sqlite"), "--along", str(street_route(tmp_path))])
    assert code == cli.EXIT_USER_ERROR
    assert "pip install gsvloc[fetch]" in capsys.readouterr().err


@pytest.mark.cli
def test_gsvloc_imports_without_streetlevel():
    blocker = ("import sys, importlib.abc\n"
               "class Block(importlib.abc.MetaPathFinder):\n"
               "    def find_spec(self, name, path, target=None):\n"
               "        if name.split('.')[0] in ('streetlevel', 'aiohttp'):\n"
               "            raise ImportError('No module named ' + name)\n"
               "sys.meta_path.insert(0, Block())\n"
               "import gsvloc, gsvloc.cli, gsvloc.fetch\n"
               "print('streetlevel' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", blocker], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"
