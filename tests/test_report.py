"""Report writers: TUM round trip and quaternion order, GeoJSON/GPX/KML structure, CSV cells, atomicity."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import types
import xml.etree.ElementTree as ET
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

import gsvloc.io
from gsvloc.geo import LocalFrame
from gsvloc.io import InputError
from gsvloc.report import (
    GPX_NAMESPACE,
    KML_NAMESPACE,
    KML_STYLES,
    Track,
    gpx_segments,
    read_tum,
    read_tum_origin,
    write_csv_atomic,
    write_geojson,
    write_gpx,
    write_kml,
    write_tum,
)

pytestmark = [pytest.mark.unit]

GPX = "{" + GPX_NAMESPACE + "}"
KML = "{" + KML_NAMESPACE + "}"


def _data_lines(path):
    return [line for line in path.read_text().splitlines() if line and not line.startswith("#")]


# ---------------------------------------------------------------------------------------------
# TUM


def test_tum_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(5)
    t = np.array([0.1, 1.0 / 3.0, 1.7e9 + 0.123456789, 1.7e9 + 1.0])
    position = rng.normal(0.0, 1000.0, size=(4, 3))
    quat = rng.normal(size=(4, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    path = write_tum(tmp_path / "traj.tum", t, position, quat)
    t2, position2, quat2 = read_tum(path)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(position2, position)
    np.testing.assert_array_equal(quat2, quat)


def test_tum_lines_have_evo_layout_and_xyzw_order(tmp_path):
    # (w, x, y, z) = (0, 0, 0, 1) is written x y z w: "... 0 0 1 0" at the end of the line.
    path = write_tum(tmp_path / "traj.txt", [1.5], [[1.0, 2.0, 3.0]], [[0.0, 0.0, 0.0, 1.0]])
    text = path.read_text()
    assert text.splitlines()[0] == "# timestamp tx ty tz qx qy qz qw"
    (line,) = _data_lines(path)
    assert line == "1.5 1.0 2.0 3.0 0.0 0.0 1.0 0.0"  # single spaces, as evo's reader splits on " "
    assert [float(v) for v in line.split(" ")[-4:]] == [0.0, 0.0, 1.0, 0.0]
    assert read_tum(path)[2].tolist() == [[0.0, 0.0, 0.0, 1.0]]


def test_tum_without_orientation_writes_the_identity(tmp_path):
    path = write_tum(tmp_path / "traj.txt", [0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert all(line.endswith(" 0.0 0.0 0.0 1.0") for line in _data_lines(path))
    assert read_tum(path)[2].tolist() == [[1.0, 0.0, 0.0, 0.0]] * 2


def test_tum_skips_rows_without_a_position(tmp_path):
    position = [[0.0, 0.0, 0.0], [np.nan, 1.0, 2.0], [2.0, 0.0, 0.0], [3.0, np.inf, 0.0]]
    path = write_tum(tmp_path / "traj.txt", [0.0, 1.0, 2.0, 3.0], position)
    t, p, _ = read_tum(path)
    assert t.tolist() == [0.0, 2.0]
    assert p.tolist() == [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]


def test_tum_writer_rejects_bad_input(tmp_path):
    path = tmp_path / "traj.txt"
    with pytest.raises(ValueError, match=r"write_tum: position_m must have shape \(2, 3\) \(got \(2, 2\)\)"):
        write_tum(path, [0.0, 1.0], np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"write_tum: quat_wxyz must have shape \(1, 4\)"):
        write_tum(path, [0.0], np.zeros((1, 3)), [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"write_tum: t_s\[1\] is not finite"):
        write_tum(path, [0.0, np.nan], np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"write_tum: quat_wxyz\[0\] has norm 2"):
        write_tum(path, [0.0], np.zeros((1, 3)), [[2.0, 0.0, 0.0, 0.0]])
    assert not path.exists()


def test_tum_reader_skips_comments_and_blank_lines(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text("# a comment\n\n1 2 3 4 0 0 0 1\n   \n#another\n2 2 3 4 0 0 0 1\n")
    t, p, q = read_tum(path)
    assert t.tolist() == [1.0, 2.0]
    assert p.tolist() == [[2.0, 3.0, 4.0]] * 2
    assert q.tolist() == [[1.0, 0.0, 0.0, 0.0]] * 2


@pytest.mark.parametrize(("text", "message"), [
    ("# header\n1 2 3 4 0 0 0 1\n1 2 3\n", r"line 3: 3 values, expected 8"),
    ("1 2 3 4 0 0 0 1\n2 2 abc 4 0 0 0 1\n", r"line 2, column ty: 'abc' is not a number"),
    ("1 2 3 4 0 0 0 nan\n", r"line 1, column qw: 'nan' is not finite"),
    ("1 2 3 4 0 0 0 0\n", r"line 1, columns qx qy qz qw: the quaternion has norm 0"),
])
def test_tum_reader_names_file_and_line_of_a_bad_row(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=re.escape(str(path)) + " " + message):
        read_tum(path)


def test_tum_reader_of_a_missing_file_raises_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_tum(tmp_path / "missing.txt")


def test_tum_header_georeferences_the_file_and_leaves_the_data_lines_as_they_were(tmp_path):
    t, position = [10.0, 10.05], [[1.0, 2.0, 3.0], [1.5, 2.5, 3.25]]
    origin = LocalFrame(37.123456789012344, -122.98765432101234, -30.125)
    plain = write_tum(tmp_path / "plain.tum", t, position)
    geo = write_tum(tmp_path / "geo.tum", t, position, origin=origin, comments=["time: boot seconds"])
    lines = geo.read_text().splitlines()
    assert lines[0] == "# timestamp tx ty tz qx qy qz qw"
    assert lines[1] == ("# enu_origin: lat_deg=37.123456789012344 lon_deg=-122.98765432101234 alt_m=-30.125 "
                        "datum=WGS-84 height=ellipsoidal")
    assert lines[2].startswith("# frame: tx ty tz are metres in the local ENU frame about enu_origin (x east")
    assert lines[3] == "# time: boot seconds"
    # evo skips the lines starting with "#"; every other line is as without the header.
    assert _data_lines(geo) == _data_lines(plain) == [line for line in lines if not line.startswith("#")]
    for a, b in zip(read_tum(geo), read_tum(plain)):
        np.testing.assert_array_equal(a, b)
    assert read_tum_origin(geo) == origin  # exactly: repr round-trips
    assert read_tum_origin(plain) is None


def test_tum_origin_reader_names_the_line_of_a_bad_origin(tmp_path):
    path = tmp_path / "bad.tum"
    path.write_text("# timestamp tx ty tz qx qy qz qw\n# enu_origin: lat_deg=abc lon_deg=1 alt_m=2\n"
                    "1 2 3 4 0 0 0 1\n")
    with pytest.raises(InputError, match=re.escape(str(path)) + " line 2: expected '# enu_origin: lat_deg=LAT"):
        read_tum_origin(path)
    path.write_text("# enu_origin: lat_deg=91.0 lon_deg=1.0 alt_m=2.0\n")
    with pytest.raises(InputError, match=r"line 1: LocalFrame: lat_deg must be in \[-90, 90\]"):
        read_tum_origin(path)
    with pytest.raises(ValueError, match=r"write_tum: comments\[0\] holds a line break"):
        write_tum(tmp_path / "x.tum", [0.0], [[0.0, 0.0, 0.0]], comments=["two\nlines"])
    with pytest.raises(TypeError, match="write_tum: origin must be a gsvloc.geo.LocalFrame"):
        write_tum(tmp_path / "x.tum", [0.0], [[0.0, 0.0, 0.0]], origin=(1.0, 2.0, 3.0))


# ---------------------------------------------------------------------------------------------
# GeoJSON, GPX, KML


@pytest.fixture()
def tracks():
    return {
        "estimate": Track(lat_deg=[48.1, 48.2, np.nan, 48.4], lon_deg=[11.1, 11.2, 11.3, 11.4]),
        "truth": Track(lat_deg=[48.0, 48.5], lon_deg=[11.0, 11.5], alt_m=[500.0, 510.25], t_s=[0.0, 1.5]),
    }


def test_geojson_is_a_feature_collection_in_lon_lat_order(tmp_path, tracks):
    document = json.loads(write_geojson(tmp_path / "out.geojson", tracks).read_text())
    assert document["type"] == "FeatureCollection"
    estimate, truth = document["features"]
    assert estimate["type"] == "Feature" and estimate["properties"] == {"name": "estimate"}
    assert estimate["geometry"]["type"] == "LineString"
    assert estimate["geometry"]["coordinates"] == [[11.1, 48.1], [11.2, 48.2], [11.4, 48.4]]  # NaN point dropped
    assert truth["geometry"]["coordinates"] == [[11.0, 48.0, 500.0], [11.5, 48.5, 510.25]]


def test_geojson_track_with_fewer_than_two_points_has_null_geometry(tmp_path):
    path = write_geojson(tmp_path / "out.geojson", {"one": Track([48.0, np.nan], [11.0, 11.0]), "none": Track([], [])})
    features = json.loads(path.read_text())["features"]
    assert [f["geometry"] for f in features] == [None, None]
    assert [f["properties"]["name"] for f in features] == ["one", "none"]


def test_any_object_with_the_track_attributes_is_accepted(tmp_path):
    track = types.SimpleNamespace(lat_deg=np.array([1.0, 2.0]), lon_deg=np.array([3.0, 4.0]))
    features = json.loads(write_geojson(tmp_path / "t.geojson", {"x": track}).read_text())["features"]
    assert features[0]["geometry"]["coordinates"] == [[3.0, 1.0], [4.0, 2.0]]


def test_gpx_has_its_namespace_points_and_lat_lon_attributes(tmp_path, tracks):
    root = ET.parse(write_gpx(tmp_path / "out.gpx", tracks)).getroot()
    assert root.tag == GPX + "gpx" and root.get("version") == "1.1"
    trks = root.findall(GPX + "trk")
    assert [t.findtext(GPX + "name") for t in trks] == ["estimate", "truth"]
    estimate = trks[0].findall(f"{GPX}trkseg/{GPX}trkpt")
    assert [(float(p.get("lat")), float(p.get("lon"))) for p in estimate] == [(48.1, 11.1), (48.2, 11.2), (48.4, 11.4)]
    assert all(p.find(GPX + "ele") is None and p.find(GPX + "time") is None for p in estimate)
    truth = trks[1].findall(f"{GPX}trkseg/{GPX}trkpt")
    assert [float(p.findtext(GPX + "ele")) for p in truth] == [500.0, 510.25]
    assert all(p.find(GPX + "time") is None for p in truth)  # no t0_utc, no time


def test_gpx_times_are_utc_iso8601_from_t0(tmp_path, tracks):
    t0 = datetime(2024, 5, 1, 14, 0, 0, tzinfo=timezone(timedelta(hours=2)))  # 12:00 UTC
    root = ET.parse(write_gpx(tmp_path / "out.gpx", tracks, t0_utc=t0)).getroot()
    truth = root.findall(f"{GPX}trk")[1].findall(f"{GPX}trkseg/{GPX}trkpt")
    assert [p.findtext(GPX + "time") for p in truth] == ["2024-05-01T12:00:00.000000Z", "2024-05-01T12:00:01.500000Z"]
    ele = [child.tag for child in truth[0]]
    assert ele == [GPX + "ele", GPX + "time"]  # GPX 1.1 schema order
    estimate = root.findall(f"{GPX}trk")[0].findall(f"{GPX}trkseg/{GPX}trkpt")
    assert all(p.find(GPX + "time") is None for p in estimate)  # that track has no t_s
    with pytest.raises(ValueError, match="write_gpx: t0_utc must be timezone-aware"):
        write_gpx(tmp_path / "naive.gpx", tracks, t0_utc=datetime(2024, 5, 1))


def test_kml_has_its_namespace_and_lon_lat_coordinates_clamped_to_the_ground(tmp_path, tracks):
    root = ET.parse(write_kml(tmp_path / "out.kml", tracks)).getroot()
    assert root.tag == KML + "kml"
    placemarks = root.findall(f"{KML}Document/{KML}Placemark")
    assert [p.findtext(KML + "name") for p in placemarks] == ["estimate", "truth"]
    estimate = placemarks[0].findtext(f"{KML}LineString/{KML}coordinates").split()
    assert estimate == ["11.1,48.1", "11.2,48.2", "11.4,48.4"]
    # Ellipsoidal heights are not heights above the geoid: no height is written, every line is clamped.
    for placemark in placemarks:
        line = placemark.find(KML + "LineString")
        assert line.findtext(KML + "altitudeMode") == "clampToGround" and line.findtext(KML + "tessellate") == "1"
        assert all(len(pair.split(",")) == 2 for pair in line.findtext(KML + "coordinates").split(" "))
    assert placemarks[1].findtext(f"{KML}LineString/{KML}coordinates").split(" ") == ["11.0,48.0", "11.5,48.5"]
    # A NaN height no longer drops the point.
    one = {"t": Track([48.0, 48.1, 48.2], [11.0, 11.1, 11.2], alt_m=[1.0, np.nan, 3.0])}
    line = ET.parse(write_kml(tmp_path / "nan.kml", one)).getroot().find(f"{KML}Document/{KML}Placemark")
    assert len(line.findtext(f"{KML}LineString/{KML}coordinates").split(" ")) == 3


def test_kml_gives_each_track_its_own_line_style(tmp_path):
    tracks = {name: Track([48.0, 48.1], [11.0, 11.1]) for name in ("ground_truth", "gps", "streetview", "fused",
                                                                     "other", "another")}
    root = ET.parse(write_kml(tmp_path / "out.kml", tracks, styles={"another": ("123456", 5)})).getroot()
    document = root.find(KML + "Document")
    styles = {s.get("id"): s for s in document.findall(KML + "Style")}
    placemarks = document.findall(KML + "Placemark")
    assert [child.tag for child in document][:2] == [KML + "name", KML + "Style"]  # styles before the features
    colours = {}
    for placemark in placemarks:
        url = placemark.findtext(KML + "styleUrl")
        assert url.startswith("#") and url[1:] in styles
        style = styles[url[1:]]
        colours[placemark.findtext(KML + "name")] = (style.findtext(f"{KML}LineStyle/{KML}color"),
                                                     float(style.findtext(f"{KML}LineStyle/{KML}width")))
    assert len({c for c, _ in colours.values()}) == len(tracks)  # distinct colours
    assert colours["fused"] == ("ff2ca02c", KML_STYLES["fused"][1])  # RRGGBB 2ca02c in aabbggrr: ff 2c a0 2c
    assert colours["gps"] == ("ff0e7fff", KML_STYLES["gps"][1])  # ff7f0e: aa=ff bb=0e gg=7f rr=ff
    assert colours["another"] == ("ff563412", 5.0)
    assert colours["fused"][1] > colours["gps"][1]
    with pytest.raises(ValueError, match=r"write_kml: styles\['gps'\] must be \(colour 'RRGGBB', width > 0\)"):
        write_kml(tmp_path / "bad.kml", tracks, styles={"gps": ("red", 2.0)})


def test_gpx_segments_split_at_gaps_in_time():
    t = np.concatenate([np.arange(0.0, 5.0, 0.1), np.arange(15.0, 20.0, 0.1)])  # a 10 s outage
    assert gpx_segments(t) == [slice(0, 50), slice(50, 100)]
    # 5 x the median step counts where it exceeds 2 s: a 1 Hz track splits at 6 s, not at 3 s.
    assert gpx_segments([0.0, 1.0, 2.0, 5.0, 6.0, 12.0, 13.0]) == [slice(0, 5), slice(5, 7)]
    assert gpx_segments([0.0, 1.0, 2.0, 3.0]) == [slice(0, 4)]
    # Median step 0.5 s: the threshold is max(2, 2.5) = 2.5 s, and a step must exceed it.
    assert gpx_segments([0.0, 0.5, 1.0, 3.5]) == [slice(0, 4)]
    assert gpx_segments([0.0, 0.5, 1.0, 3.6]) == [slice(0, 3), slice(3, 4)]
    assert gpx_segments([4.0]) == [slice(0, 1)] and gpx_segments([]) == []


def test_gpx_starts_a_new_segment_at_a_gap_and_times_every_point(tmp_path):
    t = np.concatenate([np.arange(0.0, 3.0, 0.1), np.arange(13.0, 16.0, 0.1)])
    lat = 37.0 + 1e-5 * np.arange(len(t))
    tracks = {"gps": Track(lat, np.full(len(t), -122.0), np.full(len(t), 5.0), t),
              "untimed": Track([37.0, 37.1], [-122.0, -122.1])}
    t0 = datetime(2018, 8, 2, 16, 0, 0, tzinfo=timezone.utc)
    root = ET.parse(write_gpx(tmp_path / "out.gpx", tracks, t0_utc=t0)).getroot()
    gps, untimed = root.findall(GPX + "trk")
    segments = gps.findall(GPX + "trkseg")
    assert [len(s.findall(GPX + "trkpt")) for s in segments] == [30, 30]
    times = [p.findtext(GPX + "time") for s in segments for p in s.findall(GPX + "trkpt")]
    assert times[0] == "2018-08-02T16:00:00.000000Z" and times[30] == "2018-08-02T16:00:13.000000Z"
    parsed = [datetime.strptime(x, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=timezone.utc) for x in times]
    assert [(p - t0).total_seconds() for p in parsed] == pytest.approx(t.tolist(), abs=1e-6)
    assert len(untimed.findall(GPX + "trkseg")) == 1
    # Without t0_utc the gap still splits the track; no time is written.
    root = ET.parse(write_gpx(tmp_path / "untimed.gpx", tracks)).getroot()
    assert len(root.findall(f"{GPX}trk")[0].findall(GPX + "trkseg")) == 2
    assert root.find(f".//{GPX}time") is None
    with pytest.raises(ValueError, match="write_gpx: min_gap_s must be > 0 and gap_factor >= 1"):
        write_gpx(tmp_path / "bad.gpx", tracks, min_gap_s=0.0)


def test_kml_track_with_one_point_has_no_line(tmp_path):
    root = ET.parse(write_kml(tmp_path / "out.kml", {"one": Track([48.0], [11.0])})).getroot()
    (placemark,) = root.findall(f"{KML}Document/{KML}Placemark")
    assert placemark.findtext(KML + "name") == "one" and placemark.find(KML + "LineString") is None


@pytest.mark.parametrize("writer", [write_gpx, write_kml, write_geojson])
def test_names_with_markup_characters_are_escaped(tmp_path, writer):
    name = 'a<b> & "c"'
    path = writer(tmp_path / "out", {name: Track([48.0, 48.1], [11.0, 11.1])})
    if writer is write_geojson:
        assert json.loads(path.read_text())["features"][0]["properties"]["name"] == name
        return
    assert "&lt;b&gt; &amp;" in path.read_text()
    root = ET.parse(path).getroot()
    assert [e.text for e in root.iter() if e.tag.endswith("}name")][-1] == name


@pytest.mark.parametrize("writer", [write_gpx, write_kml, write_geojson])
def test_bad_tracks_raise_value_error(tmp_path, writer):
    path = tmp_path / "out"
    with pytest.raises(ValueError, match="equal lengths"):
        writer(path, {"t": Track([48.0, 48.1], [11.0])})
    with pytest.raises(ValueError, match=r"point 1 is \(95.0, 11.1\)"):
        writer(path, {"t": Track([48.0, 95.0], [11.0, 11.1])})
    with pytest.raises(ValueError, match="control character"):
        writer(path, {"bell\x07": Track([48.0], [11.0])})
    with pytest.raises(TypeError, match="must have lat_deg and lon_deg"):
        writer(path, {"t": object()})
    assert not path.exists()


# ---------------------------------------------------------------------------------------------
# CSV


def test_csv_cells(tmp_path):
    rows = [
        [0, 0.1, "ok", True, None],
        [np.int64(7), np.float32(0.5), "a, \"quoted\" cell", False, 1.0 / 3.0],
        [2, np.nan, "", np.bool_(True), math.inf],
    ]
    path = write_csv_atomic(tmp_path / "frames.csv", ["frame", "x_m", "status", "ok", "y_m"], rows)
    with path.open(newline="") as f:
        table = list(csv.reader(f))
    assert table == [
        ["frame", "x_m", "status", "ok", "y_m"],
        ["0", "0.1", "ok", "true", ""],
        ["7", "0.5", "a, \"quoted\" cell", "false", repr(1.0 / 3.0)],
        ["2", "", "", "true", "inf"],
    ]
    assert float(table[2][4]) == 1.0 / 3.0
    assert b"\r" not in path.read_bytes()


def test_csv_rejects_a_row_of_the_wrong_length_and_keeps_the_old_file(tmp_path):
    path = write_csv_atomic(tmp_path / "t.csv", ["a", "b"], [[1, 2]])
    with pytest.raises(ValueError, match=r"write_csv_atomic: row 1 has 1 cells, but there are 2 columns \(a, b\)"):
        write_csv_atomic(path, ["a", "b"], [[3, 4], [5]])
    assert path.read_text() == "a,b\n1,2\n"


# ---------------------------------------------------------------------------------------------
# Atomicity


def _fail(*args, **kwargs):
    raise OSError("simulated failure")


@pytest.mark.parametrize("step", ["fsync", "replace"])
@pytest.mark.parametrize("write", [
    lambda p: write_tum(p, [0.0], [[1.0, 2.0, 3.0]]),
    lambda p: write_geojson(p, {"t": Track([48.0, 48.1], [11.0, 11.1])}),
    lambda p: write_gpx(p, {"t": Track([48.0, 48.1], [11.0, 11.1])}),
    lambda p: write_kml(p, {"t": Track([48.0, 48.1], [11.0, 11.1])}),
    lambda p: write_csv_atomic(p, ["a"], [[1.0]]),
], ids=["tum", "geojson", "gpx", "kml", "csv"])
def test_a_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path, monkeypatch, step, write):
    path = tmp_path / "out.dat"
    path.write_bytes(b"previous content\n")
    # fsync fails after the data went into the temporary file; replace fails at the rename.
    monkeypatch.setattr(gsvloc.io.os, step, _fail)
    with pytest.raises(OSError, match="simulated failure"):
        write(path)
    monkeypatch.undo()
    assert path.read_bytes() == b"previous content\n"
    assert sorted(os.listdir(tmp_path)) == ["out.dat"]
