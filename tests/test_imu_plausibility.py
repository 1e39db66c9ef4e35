"""Physically impossible IMU samples: refused when read and by the filter; a diverged filter says so and restarts."""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest

import gsvloc
from gsvloc import cli, fusion
from gsvloc.fusion.health import divergence
from gsvloc.fusion.state import DIM, POSITION
from gsvloc.readers import parse_imu_csv, parse_imu_csv_checked
from gsvloc.sequence import FUSED_STATUSES, localize_sequence
from gsvloc.sim.simulate import SimulationOptions
from gsvloc.sim.trajectory import RouteOptions
from gsvloc.types import IMU_MAX_ACCEL_M_S2, IMU_MAX_GYRO_RAD_S, ImuSamples

from conftest import SHARED_DATA, shared_file

pytestmark = [pytest.mark.unit, pytest.mark.integration, pytest.mark.cli, pytest.mark.realdata]

SPIKES = (1e6, 1e12, 1e308)  # m/s^2 in one accelerometer row
NO_LIMITS = {"max_accel_m_s2": 0.0, "max_gyro_rad_s": 0.0}  # let the spike through to the filter
# A short drive with small images: quick to simulate and to run.
DRIVE = SimulationOptions(seed=7, route=RouteOptions(length_m=200.0), pano_width=512, frame_width=160,
                          frame_height=120, frame_rate_hz=2.0, frame_format=".png", pano_format=".png")
SPIKE_T_S = 15.01  # just after a GNSS fix (1 Hz, on whole seconds): the next frame (15.5 s) precedes the next fix
FAST = {"streetview_every": 0, "use_vo": False}


def imu_text(rows: int = 5) -> str:
    lines = ["t_s,ax_m_s2,ay_m_s2,az_m_s2,gx_rad_s,gy_rad_s,gz_rad_s"]
    lines += [f"{0.01 * i!r},0.1,0.0,-9.81,0.0,0.0,0.01" for i in range(rows)]
    return "\n".join(lines) + "\n"


def with_cell(text: str, row: int, column: str, value: str) -> str:
    lines = text.split("\n")
    j = lines[0].split(",").index(column)
    cells = lines[row + 1].split(",")
    cells[j] = value
    lines[row + 1] = ",".join(cells)
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- reader


@pytest.mark.parametrize("value", ["1e6", "1e12", "1e308", "-2e3"])
def test_reader_drops_an_impossible_accel_row_and_names_its_line(value):
    text = with_cell(imu_text(), 2, "ax_m_s2", value)
    imu, dropped = parse_imu_csv_checked(text, "imu.csv")
    assert len(imu) == 4 and 0.02 not in imu.t_s
    assert len(dropped) == 1
    assert dropped[0].startswith("imu.csv line 4, columns ax_m_s2..az_m_s2: |accel| = ")
    assert "156.9 m/s^2" in dropped[0]
    assert len(parse_imu_csv(text, "imu.csv")) == 4


def test_reader_gyro_limit_and_no_limit():
    text = with_cell(imu_text(), 1, "gz_rad_s", "40.0")  # 2292 deg/s
    imu, dropped = parse_imu_csv_checked(text, "imu.csv")
    assert len(imu) == 4 and dropped[0].startswith("imu.csv line 3, columns gx_rad_s..gz_rad_s: |gyro| = 40 rad/s")
    imu, dropped = parse_imu_csv_checked(text, "imu.csv", max_gyro_rad_s=0.0)
    assert len(imu) == 5 and dropped == ()
    assert IMU_MAX_ACCEL_M_S2 == pytest.approx(16 * 9.80665) and IMU_MAX_GYRO_RAD_S == pytest.approx(math.radians(2000))
    with pytest.raises(ValueError, match="parse_imu_csv: max_accel_m_s2 must be a finite number >= 0"):
        parse_imu_csv_checked(text, "imu.csv", max_accel_m_s2=-1.0)


# ---------------------------------------------------------------------------------------------- filter


def level_ekf(**options) -> fusion.InsEkf:
    return fusion.InsEkf.start(0.0, np.zeros(3), np.array([0.0, 10.0, 0.0]), 0.0,
                               options=fusion.InsOptions(**options))


@pytest.mark.parametrize("spike", [*SPIKES, math.inf, math.nan])
def test_prediction_refuses_an_impossible_sample_and_coasts(spike):
    rest = np.array([0.0, 0.0, -fusion.GRAVITY_M_S2])
    ekf = level_ekf()
    bad = rest + np.array([spike, 0.0, 0.0])
    assert ekf.predict(0.01, np.zeros(3), np.zeros(3), rest, bad) is False
    assert ekf.predict(0.02, np.zeros(3), np.zeros(3), bad, rest) is False
    assert ekf.predict(0.03, np.zeros(3), [0.0, 0.0, spike], rest, rest) is False
    assert ekf.num_imu_refused == 3
    assert ekf.predict(0.04, np.zeros(3), np.zeros(3), rest, rest) is True
    np.testing.assert_allclose(ekf.velocity_m_s, [0.0, 10.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(ekf.position_m, [0.0, 0.4, 0.0], atol=1e-9)
    assert divergence(ekf) == ""


def test_health_checks_name_what_failed():
    ekf = level_ekf()
    assert divergence(ekf) == ""
    checks = [
        (lambda e: setattr(e, "velocity_m_s", np.array([0.0, 150.0, 0.0])), "the speed is 150 m/s"),
        (lambda e: e.covariance.__setitem__((POSITION, POSITION), np.eye(3) * 2e6), "the position sigma is 1414"),
        (lambda e: e.covariance.__setitem__((0, 1), 1.0), "not symmetric"),
        (lambda e: e.covariance.__setitem__((4, 4), -1.0), "variance <= 0"),
        (lambda e: e.covariance.__setitem__((5, 5), math.nan), "covariance is not finite"),
        (lambda e: setattr(e, "position_m", np.array([math.nan, 0.0, 0.0])), "position_m is not finite"),
    ]
    for spoil, reason in checks:
        e = level_ekf()
        e.covariance = np.eye(DIM)
        spoil(e)
        assert reason in divergence(e)


@pytest.fixture(scope="module")
def segment():
    shared_file(SHARED_DATA / "comma2k19" / "segment" / "global_pose" / "frame_times")
    return gsvloc.read_comma2k19(SHARED_DATA / "comma2k19" / "segment")


def spiked(imu: ImuSamples, row: int, spike: float) -> ImuSamples:
    accel = imu.accel_m_s2.copy()
    accel[row, 0] = spike
    return ImuSamples(imu.t_s, accel, imu.gyro_rad_s)


def fused_error_m(segment, track) -> np.ndarray:
    truth = segment.reference.position_enu(segment.frame)
    t = segment.reference.t_s
    p = track.position_at(t)
    return np.hypot(*(p[:, :2] - truth[:, :2]).T)


@pytest.mark.parametrize("spike", SPIKES)
def test_the_filter_skips_an_impossible_sample_it_is_given(segment, spike):
    """Past the reader (an ImuSamples built in memory): the runner refuses the sample itself."""
    gps = segment.gnss_ublox
    row = 3000
    clean = fusion.fuse_imu_gnss(segment.imu, gps, segment.frame, course=segment.gnss_ublox_course)
    runner = fusion.InsRunner(spiked(segment.imu, row, spike), gps, segment.frame, course=segment.gnss_ublox_course,
                              record=True)
    runner.advance(runner.t_end)
    track = runner.fused_track()
    err, err_clean = fused_error_m(segment, track), fused_error_m(segment, clean)
    assert np.sqrt(np.nanmean(err ** 2)) < np.sqrt(np.nanmean(err_clean ** 2)) + 0.05
    assert runner.num_imu_refused == 1 and not runner.events


@pytest.mark.parametrize("spike", SPIKES)
def test_a_diverged_filter_says_so_and_restarts_from_the_next_fix(segment, spike):
    """No plausibility limits: the spike reaches the state; the health checks catch it, never an exception."""
    gps = segment.gnss_ublox
    row = 3000
    runner = fusion.InsRunner(spiked(segment.imu, row, spike), gps, segment.frame, course=segment.gnss_ublox_course,
                              options=fusion.InsOptions(**NO_LIMITS), record=True)
    runner.advance(runner.t_end)
    track = runner.fused_track()
    kinds = [e.kind for e in runner.events]
    assert kinds == ["diverged", "reinitialized"], runner.events
    diverged, restarted = runner.events
    assert diverged.t_s == segment.imu.t_s[row]
    next_fix = gps.t_s[np.searchsorted(gps.t_s, diverged.t_s, side="right")]
    assert next_fix <= restarted.t_s < next_fix + 0.02 and "GNSS fix" in restarted.message
    # While diverged the track has no position; otherwise it stays on the road.
    gap = (track.t_s >= diverged.t_s) & (track.t_s < restarted.t_s)
    assert gap.any() and np.all(np.isnan(track.position_m[gap]))
    err = fused_error_m(segment, track)
    assert np.nanmax(err) < 20.0


# ---------------------------------------------------------------------------------------------- whole runs


@pytest.fixture(scope="module")
def drive_path(simulated_drive):
    return simulated_drive(DRIVE)


def spiked_drive(drive_path, tmp_path, spike: float, t_s: float = SPIKE_T_S):
    """A copy of the drive with ax = ``spike`` in the IMU row at ``t_s``; returns the folder and the file line."""
    folder = tmp_path / "drive"
    shutil.copytree(drive_path, folder)
    text = (folder / "imu.csv").read_text()
    t = np.array([float(line.split(",")[0]) for line in text.split("\n")[1:] if line])
    row = int(np.argmin(np.abs(t - t_s)))
    (folder / "imu.csv").write_text(with_cell(text, row, "ax_m_s2", repr(spike)))
    return folder, row + 2


def run(folder, out, options) -> dict:
    (out.parent / "options.json").write_text(json.dumps(options))
    assert cli.main(["run", str(folder), "--out", str(out), "--options", str(out.parent / "options.json"), "-q"]) == 0
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def clean_run(drive_path):
    return localize_sequence(drive_path, FAST)


@pytest.mark.parametrize("spike", SPIKES)
def test_a_spike_in_imu_csv_is_dropped_reported_and_costs_no_accuracy(drive_path, clean_run, tmp_path, spike):
    folder, line = spiked_drive(drive_path, tmp_path, spike)
    summary = run(folder, tmp_path / "run", FAST)
    clean_rmse = clean_run.summary["sources"]["fused"]["error"]["rmse_m"]
    assert summary["sources"]["fused"]["error"]["rmse_m"] == pytest.approx(clean_rmse, abs=0.05)
    assert summary["sources"]["fused"]["error"]["max_m"] < 20.0
    imu = summary["cleaning"]["imu"]
    assert imu["implausible"] == 1
    assert imu["implausible_rows"][0].startswith(f"imu.csv line {line}, columns ax_m_s2..az_m_s2: |accel| = ")
    health = summary["filter_health"]
    assert health["imu_samples_rejected"] == 1 and health["divergences"] == 0


@pytest.mark.parametrize("spike", SPIKES)
def test_a_spike_past_the_limits_gives_diverged_rows_never_ok_and_a_restart(drive_path, tmp_path, spike):
    folder, _ = spiked_drive(drive_path, tmp_path, spike)
    summary = run(folder, tmp_path / "run", {**FAST, "ins": NO_LIMITS})
    health = summary["filter_health"]
    assert health["imu_samples_rejected"] == 0
    assert health["divergences"] == 1 and health["reinitializations"] == 1
    assert [e["kind"] for e in health["events"]] == ["diverged", "reinitialized"]
    statuses = summary["sources"]["fused"]["statuses"]
    assert set(statuses) <= set(FUSED_STATUSES) and statuses["diverged"] >= 1
    with open(tmp_path / "run" / "frames.csv", newline="") as f:
        fused = [r for r in csv.DictReader(f) if r["source"] == "fused"]
    diverged = [r for r in fused if r["status"] == "diverged"]
    assert all(r["lat_deg"] == "" and "the filter diverged at t_s" in r["message"] for r in diverged)
    # Every row with a position is on the road: none far off says "ok".
    assert max(float(r["error_m"]) for r in fused if r["status"] in ("ok", "coasting")) < 20.0
    assert summary["sources"]["fused"]["error"]["max_m"] < 20.0
    restart = next(r for r in fused if "re-initialized at t_s" in r["message"])
    assert float(restart["t_s"]) > float(diverged[-1]["t_s"])


@pytest.mark.parametrize("limits", [{}, NO_LIMITS], ids=["default_limits", "no_limits"])
def test_a_spike_with_street_view_on_does_not_abort(drive_path, tmp_path, limits):
    """The street-view prior of a diverged state once aborted the run (``Prior`` refused its sigma)."""
    folder, _ = spiked_drive(drive_path, tmp_path, 1e12, t_s=17.01)  # frame 35 (17.5 s) is a street-view frame
    result = localize_sequence(folder, {"ins": limits, "max_frames": 37, "use_vo": False})
    fused = result.of("fused")
    assert len(fused) == 37
    assert all(r.error_m < 20.0 for r in fused if r.status in ("ok", "coasting"))
    assert fused[-1].status in ("ok", "coasting")
    health = result.summary["filter_health"]
    if limits:  # the spike reached the state: it diverged, and the street-view fix in the gap was not tried
        assert fused[35].status == "diverged"
        assert health["divergences"] == 1 and health["reinitializations"] == 1
        assert [r.status for r in result.of("streetview") if r.frame == 35] == ["not_used"]
    else:
        assert health["imu_samples_rejected"] == 1 and health["divergences"] == 0


def test_without_gnss_updates_a_diverged_filter_restarts_from_a_street_view_fix(drive_path, tmp_path):
    folder, _ = spiked_drive(drive_path, tmp_path, 1e12, t_s=17.01)
    result = localize_sequence(folder, {"ins": NO_LIMITS, "max_frames": 46, "use_vo": False, "use_gps": False})
    events = result.summary["filter_health"]["events"]
    assert [e["kind"] for e in events] == ["diverged", "reinitialized"]
    assert events[1]["message"].startswith("the street-view fix of frame ")
    fused = result.of("fused")
    assert fused[35].status == "diverged"
    restart = next(r for r in fused if "re-initialized" in r.message)
    assert "street-view fix" in restart.message and restart.status == "ok"
    assert all(r.error_m < 20.0 for r in fused if r.status in ("ok", "coasting"))
