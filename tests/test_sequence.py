"""Whole drives: gsvloc.localize_sequence and `gsvloc run` on a simulated drive and on the real comma2k19 segment."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import types
import xml.etree.ElementTree as ET
from datetime import datetime, timezone

import numpy as np
import pytest

import gsvloc
from gsvloc import cli, sequence
from gsvloc.evaluate import ape_summary
from gsvloc.report import GPX_NAMESPACE, KML_NAMESPACE, read_tum, read_tum_origin
from gsvloc.sequence import FRAME_COLUMNS, FUSED_STATUSES, SequenceOptions, localize_sequence
from gsvloc.sim.simulate import SimulationOptions
from gsvloc.sim.trajectory import RouteOptions

from conftest import SHARED_DATA, shared_file

pytestmark = [pytest.mark.integration, pytest.mark.cli, pytest.mark.realdata]

SEGMENT = SHARED_DATA / "comma2k19" / "segment"
# A 250 m drive with two turns, 10 Hz frames for VO and Street View-like panoramas.
DRIVE = SimulationOptions(seed=3, route=RouteOptions(length_m=250.0, num_turns=2, min_straight_m=30.0, num_stops=0),
                          pano_width=4096, frame_rate_hz=10.0)


@pytest.fixture(scope="module")
def drive_path(simulated_drive):
    return simulated_drive(DRIVE)


@pytest.fixture(scope="module")
def drive_run(drive_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("sequence_run")
    return localize_sequence(drive_path, out_dir=out)


@pytest.fixture(scope="module")
def segment():
    shared_file(SEGMENT / "global_pose" / "frame_times")
    return gsvloc.read_comma2k19(SEGMENT)


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_fused_beats_gps_alone_and_street_view_alone(drive_run):
    fused, gps, streetview = (drive_run.rmse_m(s) for s in ("fused", "gps", "streetview"))
    print(f"horizontal RMSE: fused {fused:.2f} m, GPS alone {gps:.2f} m, street view alone {streetview:.2f} m")
    assert fused < gps and fused < streetview, (fused, gps, streetview)
    assert fused < 1.5
    sources = drive_run.summary["sources"]
    assert sources["streetview"]["statuses"].get("ok", 0) >= 20
    assert sources["vo"]["statuses"].get("ok", 0) >= 100
    updates = drive_run.summary["updates"]
    assert updates["vo"]["accepted"] > 100 and updates["streetview"]["accepted"] >= 20


def test_fused_track_is_sub_half_metre_along_and_across_the_track(drive_run):
    """The time-aligned APE, which sees along-track error, not only the distance to the polyline."""
    fused = drive_run.summary["sources"]["fused"]
    ape, track = fused["ape"]["horizontal"], fused["track"]
    print(f"fused: polyline {fused['error']['rmse_m']:.2f} m, APE {ape['rmse_m']:.2f} m (max {ape['max_m']:.2f} m), "
          f"along {track['along']['rmse_m']:.2f} m, across {track['cross']['rmse_m']:.2f} m")
    assert ape["rmse_m"] <= 0.5 and ape["max_m"] <= 2.0
    assert track["along"]["rmse_m"] <= 0.5 and track["cross"]["rmse_m"] <= 0.5
    assert track["cross"]["rmse_m"] == pytest.approx(fused["error"]["rmse_m"], abs=1e-6)  # the polyline distance
    # What the filter was told: the street-view innovations' NIS and the horizontal NEES against the truth.
    consistency = drive_run.summary["consistency"]
    assert consistency["streetview"]["accepted"] >= 20
    nees = consistency["nees_horizontal"]
    assert nees["fused"]["count"] == fused["error"]["count"] and nees["fused"]["in_95_fraction"] >= 0.6


def test_the_smoothed_track_is_closer_to_the_road_and_consistent(drive_run):
    """Given the whole drive, each frame's state also uses the fixes after it (Rauch-Tung-Striebel)."""
    sources = drive_run.summary["sources"]
    fused, smoothed = sources["fused"], sources["smoothed"]
    ape, track = smoothed["ape"]["horizontal"], smoothed["track"]
    print(f"smoothed: polyline {smoothed['error']['rmse_m']:.2f} m, APE {ape['rmse_m']:.2f} m (max "
          f"{ape['max_m']:.2f} m), along {track['along']['rmse_m']:.2f} m, across {track['cross']['rmse_m']:.2f} m")
    assert smoothed["error"]["count"] == fused["error"]["count"]  # every frame the filter had a state at
    assert smoothed["error"]["rmse_m"] <= 0.3
    # Along the track it gains nothing here: a turn without fixes (12-14.5 s) is 0.7 m off either way.
    assert ape["rmse_m"] <= 0.5 and ape["max_m"] <= 2.0
    assert drive_run.summary["smoothing"]["frames_smoothed"] == fused["error"]["count"]
    nees = drive_run.summary["consistency"]["nees_horizontal"]["smoothed"]
    assert nees["count"] == fused["error"]["count"] and nees["in_95_fraction"] >= 0.6
    # Each smoothed state is at least as certain as the filter's at the same frame.
    rows = read_rows(drive_run.out_dir / "frames.csv")
    sigma = {s: np.array([float(r["sigma_m"]) for r in rows if r["source"] == s]) for s in ("fused", "smoothed")}
    assert len(sigma["smoothed"]) == len(sigma["fused"]) and np.all(sigma["smoothed"] <= sigma["fused"] + 1e-9)


@pytest.mark.xfail(raises=AssertionError, strict=True, reason=(
    "the simulator's AR drift is a world-frame vector: the scale error of its translation norms changes in a turn, "
    "which the filter's VO scale state (a scalar, as visual-inertial odometry's scale) does not model, and this "
    "short drive's two turns put the smoothed track 0.19 m from the road against the filter's 0.16 m"))
def test_the_smoothed_track_is_closer_to_the_road_than_the_filter_on_a_drive_with_two_turns(drive_run):
    sources = drive_run.summary["sources"]
    assert sources["smoothed"]["error"]["rmse_m"] < sources["fused"]["error"]["rmse_m"]


def test_the_filter_learns_the_vo_scale_error(drive_run):
    """VO's AR scale drifts (1 % per axis in the simulator): the fixes make its state more certain than its prior."""
    scale = drive_run.summary["vo_scale"]
    prior = SequenceOptions().ins.vo_scale_sigma
    assert 0.0 < scale["sigma"] < prior, scale  # 0.0082 against 0.01 at the end of this drive
    assert abs(scale["estimate"]) <= 3.0 * prior, scale


def test_the_filter_estimates_the_panoramas_metadata_errors(drive_run, drive_path):
    """Fixes share their panoramas' metadata errors: the filter holds them as states and learns them a little."""
    offsets = drive_run.summary["panorama_offsets"]
    dataset = gsvloc.Dataset.open(drive_path)
    truth, o = dataset.panoramas_truth, dataset.enu_origin
    meta = {r.pano_id: r for r in dataset.panoramas}
    sigma = SequenceOptions().streetview_pano_sigma_m
    errors, estimates, sigmas = [], [], []
    for record, outlier in zip(truth.records, truth.outlier):
        if record.pano_id not in offsets or outlier:  # an outlier's metres are the bundle's Cauchy prior's to absorb
            continue
        m = meta[record.pano_id]
        errors.append((o.to_enu(m.lat_deg, m.lon_deg, 0.0) - o.to_enu(record.lat_deg, record.lon_deg, 0.0))[:2])
        estimates.append(offsets[record.pano_id]["offset_m"])
        sigmas.append(offsets[record.pano_id]["sigma_m"])
    errors, estimates, sigmas = np.array(errors), np.array(estimates), np.array(sigmas)
    assert len(errors) >= 15
    assert np.all(sigmas <= sigma + 1e-9)  # the prior's, less what the fixes told
    before, after = np.sqrt(np.mean(errors ** 2)), np.sqrt(np.mean((errors - estimates) ** 2))
    print(f"panorama metadata error per axis: {before:.3f} m, after the filter's estimate {after:.3f} m "
          f"(sigma {np.mean(sigmas):.3f} m, {len(errors)} panoramas)")
    assert after < before
    assert np.mean(((errors - estimates) / sigmas) ** 2) < 2.0  # consistent with the sigmas it gives


def test_every_frame_carries_a_status_and_rows_are_on_disk(drive_run, drive_path):
    dataset = gsvloc.Dataset.open(drive_path)
    fused = drive_run.of("fused")
    assert [r.frame for r in fused] == list(range(dataset.num_frames))
    assert {r.status for r in fused} <= set(FUSED_STATUSES)
    # A street-view fix with its heading searched starts the filter on the first frame, while the car stands.
    assert drive_run.summary["filter_started_from"] == "streetview"
    assert {r.status for r in fused} <= {"ok", "coasting"}
    for r in fused:
        assert math.isfinite(r.lat_deg) == (r.status in ("ok", "coasting"))
    # Street view on every 5th frame, VO on every frame.
    assert [r.frame for r in drive_run.of("streetview")] == list(range(0, dataset.num_frames, 5))[
        -len(drive_run.of("streetview")):]
    rows = read_rows(drive_run.out_dir / "frames.csv")
    assert list(rows[0]) == FRAME_COLUMNS
    assert len(rows) == len(drive_run.rows)
    for written, row in zip(rows, drive_run.rows):
        assert (int(written["frame"]), written["source"], written["status"]) == (row.frame, row.source, row.status)
        if math.isfinite(row.lat_deg):
            assert float(written["lat_deg"]) == row.lat_deg
    summary = json.loads((drive_run.out_dir / "summary.json").read_text())
    assert not summary["interrupted"] and summary["frames_processed"] == dataset.num_frames
    assert summary["versions"]["gsvloc"] == gsvloc.__version__ and "ceres" in json.dumps(summary["versions"]).lower()
    for name in summary["files"].values():
        assert (drive_run.out_dir / name).is_file(), name
    t, position, _ = gsvloc.report.read_tum(drive_run.out_dir / "trajectory_fused.tum")
    assert len(t) == sum(math.isfinite(r.lat_deg) for r in fused)
    # After the run, a smoothed row per fused row, with its status, and its TUM file.
    smoothed = drive_run.of("smoothed")
    assert [(r.frame, r.t_s, r.status) for r in smoothed] == [(r.frame, r.t_s, r.status) for r in fused]
    t_smoothed, _, _ = gsvloc.report.read_tum(drive_run.out_dir / "trajectory_smoothed.tum")
    assert np.array_equal(t_smoothed, t)
    # The paper's metric, from the polyline: the summary's RMSE is that of the rows.
    assert summary["sources"]["fused"]["error"]["rmse_m"] == pytest.approx(drive_run.rmse_m("fused"))
    assert summary["options"]["streetview_every"] == 5
    updates = read_rows(drive_run.out_dir / "updates.csv")
    assert len(updates) == len(drive_run.updates)
    # Both time bases in the rows; a simulated drive has no UTC, so its GPX has no times.
    t_start = summary["t_start_s"]
    assert t_start == float(dataset.imu.t_s[0]) and summary["utc_minus_t_s"] is None
    for row in rows + updates:
        assert float(row["t_from_start_s"]) == pytest.approx(float(row["t_s"]) - t_start, abs=1e-9)
    assert read_tum_origin(drive_run.out_dir / "trajectory_fused.tum") == dataset.enu_origin
    assert ET.parse(drive_run.out_dir / "tracks.gpx").getroot().find(f".//{{{GPX_NAMESPACE}}}time") is None


def test_the_frames_read_ahead_give_the_same_run(drive_run, drive_path):
    # The default reads frames and computes their VO steps 8 frames ahead on a thread; in turn, the same rows.
    assert SequenceOptions().read_ahead_frames > 0
    count = 150
    in_turn = localize_sequence(drive_path, {"read_ahead_frames": 0, "max_frames": count, "smooth": False})

    def live_rows(rows):  # every field, floats to the last bit (repr), NaN included
        return [tuple(map(repr, dataclasses.astuple(r))) for r in rows if r.frame < count and r.source != "smoothed"]

    expected = live_rows(in_turn.rows)
    assert sum(r[2] == "'vo'" and r[3] == "'ok'" for r in expected) > 100
    assert sum(r[2] == "'streetview'" and r[3] == "'ok'" for r in expected) > 10
    assert live_rows(drive_run.rows) == expected


def test_an_interrupted_run_keeps_what_it_wrote(drive_path, tmp_path, monkeypatch):
    original = sequence._Sequence.frame

    def frame(self, i):
        if i == 120:
            raise KeyboardInterrupt
        original(self, i)

    monkeypatch.setattr(sequence._Sequence, "frame", frame)
    with pytest.raises(KeyboardInterrupt):
        localize_sequence(drive_path, {"streetview_every": 0, "use_vo": False}, out_dir=tmp_path)
    rows = read_rows(tmp_path / "frames.csv")
    assert [int(r["frame"]) for r in rows if r["source"] == "fused"] == list(range(120))
    # What the filter recorded up to the interruption is smoothed too.
    assert [int(r["frame"]) for r in rows if r["source"] == "smoothed"] == list(range(120))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] and summary["frames_processed"] == 120
    assert not list(tmp_path.glob(".*.tmp"))  # every atomic write completed or left nothing
    t, _, _ = gsvloc.report.read_tum(tmp_path / "trajectory_fused.tum")
    assert len(t) == sum(r["status"] in ("ok", "coasting") for r in rows if r["source"] == "fused")
    # A second run never overwrites the first one's outputs.
    monkeypatch.setattr(sequence._Sequence, "frame", original)
    with pytest.raises(FileExistsError, match="never overwrites"):
        localize_sequence(drive_path, out_dir=tmp_path)
    assert len(read_rows(tmp_path / "frames.csv")) == len(rows)


def test_comma2k19_runs_with_imu_and_gnss_only_through_the_cli(segment, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["run", str(SEGMENT), "--out", str(out), "--gps-outage", "25:35", "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    rows = read_rows(out / "frames.csv")
    fused = [r for r in rows if r["source"] == "fused"]
    assert len(fused) == len(segment.reference.t_s)  # a row per reference (video) frame
    gps = [r for r in rows if r["source"] == "gps"]
    t0 = float(segment.imu.t_s[0])
    dropped = [float(r["t_s"]) - t0 for r in gps if r["status"] == "dropped"]
    assert dropped and min(dropped) >= 25.0 and max(dropped) <= 35.0
    assert len(dropped) == np.count_nonzero((segment.gnss_ublox.t_s - t0 >= 25) & (segment.gnss_ublox.t_s - t0 <= 35))
    # The filter bridges the outage: better than the u-blox fixes alone over the run, bounded inside it.
    # Time-aligned APE, which counts the along-track error that the distance to the polyline does not.
    fused_ape = summary["sources"]["fused"]["ape"]
    assert "nearest-timestamp association" in fused_ape["description"]
    assert fused_ape["horizontal"]["rmse_m"] < summary["sources"]["gps"]["ape"]["horizontal"]["rmse_m"]
    inside = [float(r["error_m"]) for r in fused if 25.0 <= float(r["t_s"]) - t0 <= 35.0]
    assert max(inside) < 10.0
    coasting = {r["status"] for r in fused if 27.0 <= float(r["t_s"]) - t0 <= 35.0}
    assert coasting == {"coasting"}
    assert summary["cleaning"]["imu"]["input"] == len(segment.imu.t_s)
    # `gsvloc evaluate` recomputes both metrics from frames.csv alone.
    assert cli.main(["evaluate", str(out), "--truth", str(SEGMENT), "-q"]) == 0
    evaluation = json.loads((out / "evaluation.json").read_text())
    for source in ("fused", "gps"):
        assert evaluation["sources"][source]["polyline"]["rmse_m"] == pytest.approx(
            summary["sources"][source]["error"]["rmse_m"], rel=1e-6)
        for figure in ("horizontal", "3d"):
            assert evaluation["sources"][source]["ape"][figure]["rmse_m"] == pytest.approx(
                summary["sources"][source]["ape"][figure]["rmse_m"], rel=1e-6)
    assert cli.main(["evaluate", str(out), "--truth", str(SEGMENT), "-q"]) == 2  # never replaces silently
    assert cli.main(["evaluate", str(out), "--truth", str(SEGMENT), "--force", "-q"]) == 0
    assert cli.main(["evaluate", str(out), "--truth", str(SEGMENT), "--out", str(out / "frames.csv"),
                     "--force", "-q"]) == 2
    assert cli.main(["evaluate", str(out), "--truth", str(SEGMENT), "--align", "se3", "--out",
                     str(tmp_path / "se3.json"), "-q"]) == 0
    aligned = json.loads((tmp_path / "se3.json").read_text())["sources"]["fused"]["ape"]
    assert "se3" in aligned["description"]
    for figure in ("horizontal", "3d"):
        assert aligned[figure]["rmse_m"] <= fused_ape[figure]["rmse_m"]


GPX = "{" + GPX_NAMESPACE + "}"
KML = "{" + KML_NAMESPACE + "}"


def test_comma2k19_run_folder_is_georeferenced_timed_and_agrees_with_evo(segment, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["run", str(SEGMENT), "--out", str(out), "--gps-outage", "25:35", "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    t_start = float(segment.imu.t_s[0])

    # Time bases: t_s on the boot clock, t_from_start_s from the first IMU sample; both in the summary.
    assert summary["t_start_s"] == t_start and "boot" in summary["clock"]
    assert summary["gps_outage"] == {"t_from_start_s": [25.0, 35.0], "t_s": [t_start + 25.0, t_start + 35.0]}
    rows, updates = read_rows(out / "frames.csv"), read_rows(out / "updates.csv")
    for row in rows + updates:
        assert float(row["t_from_start_s"]) == pytest.approx(float(row["t_s"]) - t_start, abs=1e-9)
    # --time-base drive takes the same outage on the boot clock: the same fixes are dropped.
    same = tmp_path / "drive_clock"
    assert cli.main(["run", str(SEGMENT), "--out", str(same), "--gps-outage",
                     f"{t_start + 25.0!r}:{t_start + 35.0!r}", "--time-base", "drive", "-q"]) == 0
    dropped = [[r["t_s"] for r in read_rows(folder / "frames.csv") if r["status"] == "dropped"]
               for folder in (out, same)]
    assert dropped[0] and dropped[0] == dropped[1]
    assert json.loads((same / "summary.json").read_text())["gps_outage"]["t_from_start_s"] == pytest.approx([25, 35])
    # Boot-clock numbers without --time-base drive miss the drive: a clear error, not a run without an outage.
    assert cli.main(["run", str(SEGMENT), "--out", str(tmp_path / "x"), "--gps-outage",
                     f"{t_start + 25.0}:{t_start + 35.0}", "-q"]) == 2
    assert "use --time-base drive" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    assert "--time-base {start,drive}" in capsys.readouterr().out

    # TUM: the ENU origin in the header, as in the summary; the data lines read as before.
    origin = read_tum_origin(out / "trajectory_fused.tum")
    assert origin == segment.frame == read_tum_origin(out / "trajectory_gps.tum")
    assert summary["enu_origin"] == {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": origin.alt_m,
                                     "datum": "WGS-84", "height": "ellipsoidal",
                                     "frame": summary["enu_origin"]["frame"]}
    text = (out / "trajectory_fused.tum").read_text().splitlines()
    assert text[0] == "# timestamp tx ty tz qx qy qz qw" and any("boot" in line for line in text if line[0] == "#")
    assert all(len(line.split(" ")) == 8 for line in text if not line.startswith("#"))
    t_est, p_est, _ = read_tum(out / "trajectory_fused.tum")
    fused = [r for r in rows if r["source"] == "fused" and r["status"] in ("ok", "coasting")]
    geodetic = origin.to_geodetic(p_est)
    assert geodetic[0] == pytest.approx([float(r["lat_deg"]) for r in fused], abs=1e-9)

    # APE: the summary's figures are those of evo_ape on the TUM files (see test_evaluate for evo's procedure),
    # horizontal (--project_to_plane xy) and 3-D (evo's default).
    truth = segment.reference
    from_files = ape_summary(t_est, p_est, truth.t_s, truth.position_enu(origin))
    ape = summary["sources"]["fused"]["ape"]
    for figure in ("horizontal", "3d"):
        assert ape[figure]["rmse_m"] == pytest.approx(from_files[figure]["rmse_m"], abs=1e-6)
    assert ape["3d"]["rmse_m"] > ape["horizontal"]["rmse_m"]  # the heights add to the 3-D figure
    smoothed = summary["sources"]["smoothed"]["ape"]["horizontal"]
    print(f"comma2k19: horizontal APE fused {ape['horizontal']['rmse_m']:.2f} m (max {ape['horizontal']['max_m']:.2f}), "
          f"smoothed {smoothed['rmse_m']:.2f} m (max {smoothed['max_m']:.2f})")
    assert smoothed["rmse_m"] < ape["horizontal"]["rmse_m"]  # the fixes after each frame help it too
    assert "horizontal" in summary["error_metric"] and "ape.3d" in summary["error_metric"]

    # GPX: UTC on every point, from the receiver's UTC column; the GNSS track splits at the outage.
    root = ET.parse(out / "tracks.gpx").getroot()
    tracks = {t.findtext(GPX + "name"): t.findall(GPX + "trkseg") for t in root.findall(GPX + "trk")}
    assert set(tracks) == {"ground_truth", "gps", "fused", "smoothed"}
    assert [len(s) for s in tracks["fused"]] == [len(fused)] and len(tracks["ground_truth"]) == 1
    assert [len(s) for s in tracks["smoothed"]] == [len(fused)]
    gps_segments = tracks["gps"]
    assert len(gps_segments) == 2

    def utc(point):
        moment = datetime.strptime(point.findtext(GPX + "time"), "%Y-%m-%dT%H:%M:%S.%fZ")
        return moment.replace(tzinfo=timezone.utc).timestamp()

    gap = utc(gps_segments[1][0]) - utc(gps_segments[0][-1])
    assert 10.0 <= gap < 10.5
    points = [p for seg in gps_segments for p in seg]
    kept = [r for r in rows if r["source"] == "gps" and r["status"] == "ok"]
    assert len(points) == len(kept)
    logged_utc_s = np.load(SEGMENT / "processed_log/GNSS/live_gnss_ublox/value")[:, 3] / 1000.0
    log_t = segment.gnss_ublox.t_s
    for point, row in zip(points[::50], kept[::50]):
        k = int(np.argmin(np.abs(log_t - float(row["t_s"]))))
        assert abs(utc(point) - logged_utc_s[k]) < 0.1  # the receiver's own UTC for that fix
    assert summary["t_start_utc"].startswith("2018-08-02T16:14:48.")

    # KML: clamped to the ground, one style per track.
    document = ET.parse(out / "tracks.kml").getroot().find(KML + "Document")
    placemarks = document.findall(KML + "Placemark")
    assert {p.findtext(f"{KML}LineString/{KML}altitudeMode") for p in placemarks} == {"clampToGround"}
    urls = [p.findtext(KML + "styleUrl") for p in placemarks]
    assert len(set(urls)) == len(placemarks) == len(document.findall(KML + "Style"))

    # trajectory.png has the map and the cross-/along-track panel beside it.
    import cv2

    height, width = cv2.imread(str(out / "trajectory.png")).shape[:2]
    assert width > 1.8 * height


def test_injected_outlier_fixes_are_gated_out(segment):
    gps = segment.gnss_ublox
    lat = gps.lat_deg.copy()
    bad = np.arange(200, 206)
    lat[bad] += 40.0 / 111_000.0  # 40 m north, for 0.6 s
    corrupted = dataclasses.replace(segment, gnss_ublox=gsvloc.types.GpsFixes(
        gps.t_s, lat, gps.lon_deg, gps.alt_m, gps.horizontal_accuracy_m))
    clean = localize_sequence(segment, {"ins": {"max_rejections": 10}})
    result = localize_sequence(corrupted, {"ins": {"max_rejections": 10}})
    rejected = [u for u in result.updates if u.kind == "gps" and not u.accepted]
    assert len(rejected) == len(bad)
    for u, t in zip(rejected, gps.t_s[bad]):
        assert 0.0 <= u.t_s - t < 0.02  # applied (and refused) at the first IMU sample after the fix
    assert result.rmse_m("fused") < clean.rmse_m("fused") + 0.05


def test_raw_logs_with_bad_samples_are_cleaned_and_reported(segment):
    imu = segment.imu
    t = np.insert(imu.t_s, 101, imu.t_s[100])  # a duplicated packet
    accel = np.insert(imu.accel_m_s2, 101, imu.accel_m_s2[100], axis=0)
    gyro = np.insert(imu.gyro_rad_s, 101, imu.gyro_rad_s[100], axis=0)
    raw = types.SimpleNamespace(t_s=t, accel_m_s2=accel, gyro_rad_s=gyro)  # a raw log, not validated
    drive = sequence.open_drive(dataclasses.replace(segment, imu=raw))
    assert drive.cleaning["imu"].num_duplicates == 1 and len(drive.imu.t_s) == len(imu.t_s)


def test_bad_input_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(gsvloc.io.InputError, match="neither a gsvloc dataset"):
        localize_sequence(tmp_path)
    assert cli.main(["run", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    assert "neither a gsvloc dataset" in capsys.readouterr().err
    assert cli.main(["run", str(tmp_path / "missing"), "--out", str(tmp_path / "out")]) == 2
    with pytest.raises(SystemExit):
        cli.main(["run", str(tmp_path), "--out", str(tmp_path / "out"), "--gps-outage", "30:20"])
    with pytest.raises(TypeError, match="closest field is 'streetview_every'"):
        SequenceOptions(streetview_evry=3)
    with pytest.raises(ValueError, match="gps_outage_s"):
        SequenceOptions(gps_outage_s=(5.0, 1.0)).check()


def test_a_run_against_the_sqlite_store(drive_path, tmp_path):
    store_path = tmp_path / "panoramas.sqlite"
    assert cli.main(["import", str(store_path), str(drive_path), "-q"]) == 0
    out = tmp_path / "run"
    assert cli.main(["run", str(drive_path), "--store", str(store_path), "--out", str(out), "--max-frames", "120",
                     "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_processed"] == 120
    streetview = summary["sources"]["streetview"]
    assert streetview["statuses"].get("ok", 0) >= 5 and streetview["error"]["rmse_m"] < 1.0
    assert cli.main(["run", str(drive_path), "--store", str(tmp_path / "missing.sqlite"), "--out",
                     str(tmp_path / "other")]) == 2


def test_table_ii_on_the_drive(drive_path, tmp_path, capsys):
    out = tmp_path / "table"
    assert cli.main(["table", str(drive_path), "--every", "60", "--max-n", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for strategy in ("Ceres full BA", "Ceres fixed-pose", "SciPy fixed-pose"):
        assert strategy in printed
    rows = read_rows(out / "table.csv")
    assert [(r["strategy"], int(r["n"])) for r in rows] == [(s, n) for s in ("Ceres full BA", "Ceres fixed-pose",
                                                                               "SciPy fixed-pose") for n in (1, 2)]
    cells = {(r["strategy"], int(r["n"])): r for r in rows}
    assert all(int(r["frames"]) == 8 for r in rows)  # frames 0, 60, ..., 420 of 459
    # The fixed-pose strategy needs two rays: its n = 1 is its n = 2.
    assert cells[("Ceres fixed-pose", 1)]["rmse_m"] == cells[("Ceres fixed-pose", 2)]["rmse_m"]
    # SciPy solves the same problems from the same starts, but the Tukey objective has more than one minimum:
    # on this drive's frame 180 (the P3P start) its sparse trust region stops at max_nfev, and converged (dense
    # steps, 62 iterations) it still ends where 3 of the 32 tracks' phone residuals exceed c: 29 inlier tracks of
    # 104 where Ceres keeps 32, so the 30 % inlier ratio rejects its fix. It never finds more fixes than Ceres,
    # and where both find as many their errors agree.
    ceres, scipy_ = cells[("Ceres fixed-pose", 2)], cells[("SciPy fixed-pose", 2)]
    assert int(scipy_["ok"]) <= int(ceres["ok"])
    assert int(scipy_["ok"]) >= int(ceres["ok"]) - 1
    if int(ceres["ok"]) and scipy_["ok"] == ceres["ok"]:
        assert float(scipy_["rmse_m"]) == pytest.approx(float(ceres["rmse_m"]), abs=0.05)
    assert int(cells[("Ceres full BA", 1)]["ok"]) >= 3
    assert json.loads((out / "table.json").read_text())["ns"] == [1, 2]
    assert cli.main(["table", str(drive_path), "--out", str(out), "-q"]) == 2  # never replaces silently
    markdown = (out / "table.md").read_text().splitlines()
    assert "| strategy | n = 1 | n = 2 |" in markdown
    assert sum(line.startswith(("| Ceres", "| SciPy")) for line in markdown) == 3


def test_bench_times_each_stage(drive_path, tmp_path):
    out = tmp_path / "bench.json"
    assert cli.main(["bench", str(drive_path), "--frames", "3", "--out", str(out), "-q"]) == 0
    report = json.loads(out.read_text())
    for key in ("fixed_cold", "fixed_warm", "bundle_cold", "bundle_warm"):
        assert report["localize"][key]["median_ms"]["total"] > 0
    assert report["vo_step_ms"] > 0 and report["ins_predict_us"] > 0
    assert report["run"]["frames"] == 4 and report["run"]["real_time_factor"] > 0
