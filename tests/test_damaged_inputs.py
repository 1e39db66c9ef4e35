"""Damaged inputs in whole runs: truncated frames and panoramas, unreadable panoramas, a locked store.

A run goes on past each of them: a frame whose image is damaged gets the status
"bad_image", a panorama that cannot be read is skipped and named, a store that another
process keeps locked is not cached into and a frame that cannot query it fails with
"store_unavailable".
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import threading

import numpy as np
import pytest

import gsvloc
from gsvloc import cli
from gsvloc.localize import STATUSES
from gsvloc.outputs import BAD_IMAGE
from gsvloc.sequence import localize_sequence
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions
from gsvloc.store import database as store_database

from conftest import SHARED_DATA

pytestmark = [pytest.mark.integration, pytest.mark.cli, pytest.mark.realdata]

# A short drive with small JPEG images (frames at 2 Hz), quick enough for a test.
SMALL = SimulationOptions(seed=7, route=RouteOptions(length_m=200.0), pano_width=512, frame_width=160,
                          frame_height=120, frame_rate_hz=2.0, frame_format=".jpg", pano_format=".jpg")
OPTIONS = {"max_frames": 16, "streetview_every": 2, "localize": {"num_panoramas": 7}}


@pytest.fixture(scope="module")
def small_drive(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "drive"
    simulate(out, SMALL, progress=False, photo_dir=SHARED_DATA)
    return out


@pytest.fixture
def drive(small_drive, tmp_path):
    """A copy of the small drive to damage."""
    return shutil.copytree(small_drive, tmp_path / "drive")


def _truncate(path, fraction: float = 1 / 3) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def _rows(result, frame: int, source: str):
    return [r for r in result.rows if r.frame == frame and r.source == source]


def test_a_truncated_frame_is_a_bad_image_and_the_run_goes_on(drive, tmp_path, capfd):
    dataset = gsvloc.Dataset.open(drive)
    for i in (2, 6):
        _truncate(drive / "frames" / dataset.frames[i].file)
    result = localize_sequence(drive, OPTIONS, out_dir=tmp_path / "run")
    for i in (2, 6):
        for source in ("vo", "streetview"):
            (row,) = _rows(result, i, source)
            assert row.status == BAD_IMAGE, (i, source, row)
            assert "is damaged (truncated JPEG" in row.message and dataset.frames[i].file in row.message
    assert "Corrupt JPEG" not in capfd.readouterr().err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["frames_processed"] == 16
    assert summary["sources"]["streetview"]["statuses"]["bad_image"] == 2
    assert summary["sources"]["streetview"]["statuses"].get("ok", 0) >= 1  # the other frames still localize


def test_unreadable_panoramas_are_skipped_named_and_counted(drive, tmp_path):
    dataset = gsvloc.Dataset.open(drive)
    ids = [p.pano_id for p in dataset.panoramas]
    damaged = {ids[5]: "truncated", ids[6]: "garbage", ids[4]: "empty"}
    _truncate(dataset.panorama_path(ids[5]))
    dataset.panorama_path(ids[6]).write_bytes(b"not a JPEG at all" * 100)
    dataset.panorama_path(ids[4]).write_bytes(b"")
    result = localize_sequence(drive, {**OPTIONS, "max_frames": 20}, out_dir=tmp_path / "run")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    skipped = summary["skipped_panoramas"]
    assert set(damaged) <= set(skipped), skipped
    assert "is damaged (truncated JPEG" in skipped[ids[5]]["reason"]
    assert "cannot decode" in skipped[ids[6]]["reason"] and "cannot decode" in skipped[ids[4]]["reason"]
    streetview = [r for r in result.rows if r.source == "streetview"]
    for pano_id in damaged:
        named = [r for r in streetview if pano_id in r.message]
        assert len(named) == skipped[pano_id]["frames"] >= 1
    ok = [r for r in streetview if r.status == "ok"]
    assert ok and all("unreadable panorama(s)" in r.message and ids[5] in r.message for r in ok)  # ok ones too


def test_a_locked_store_neither_stops_a_run_nor_loses_its_frames(drive, tmp_path, monkeypatch):
    store_path = tmp_path / "panoramas.sqlite"
    assert cli.main(["import", str(store_path), str(drive), "-q"]) == 0
    monkeypatch.setattr(store_database, "BUSY_TIMEOUT_S", 0.2)
    other = sqlite3.connect(store_path, isolation_level=None)  # another process's exclusive transaction
    other.execute("BEGIN EXCLUSIVE")
    try:
        out = tmp_path / "run"
        assert cli.main(["run", str(drive), "--store", str(store_path), "--out", str(out), "--max-frames", "8",
                         "--every", "2", "-q"]) == 0
    finally:
        other.execute("ROLLBACK")
        other.close()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_processed"] == 8
    assert summary["cache_write_failures"] >= 1
    assert sum(summary["sources"]["streetview"]["statuses"].values()) == 4


def test_a_frame_that_cannot_query_the_store_fails_with_the_reason(drive, tmp_path, monkeypatch):
    store_path = tmp_path / "panoramas.sqlite"
    assert cli.main(["import", str(store_path), str(drive), "-q"]) == 0

    def locked(*args, **kwargs):
        raise sqlite3.OperationalError("database is locked")

    monkeypatch.setattr(store_database, "_rtree_candidates", locked)
    monkeypatch.setattr(store_database, "_kdtree_candidates", locked)
    assert "store_unavailable" in STATUSES
    with gsvloc.PanoramaStore(store_path) as store:
        result = localize_sequence(drive, {**OPTIONS, "max_frames": 6}, panoramas=store)
    streetview = result.of("streetview")
    assert len(streetview) == 3 and {r.status for r in streetview} == {"store_unavailable"}
    assert all("PanoramaStore.near" in r.message and "is locked" in r.message for r in streetview)
    assert len(result.of("fused")) == 6


def test_a_panorama_smaller_than_64x32_is_refused_by_localize_frame():
    camera = gsvloc.Camera.from_fov(60.0, 64, 48)
    frame = np.zeros((48, 64), np.uint8)
    tiny = gsvloc.Panorama("tiny", 25.0, 121.5, 0.0, image=np.zeros((1, 2, 3), np.uint8))
    with pytest.raises(ValueError, match=r"localize_frame: panoramas\[0\]\.image \(tiny\) is 2x1 pixels; a panorama "
                                         r"must be at least 64x32"):
        gsvloc.localize_frame(frame, [tiny], camera)


@pytest.fixture(scope="module")
def long_drive(tmp_path_factory):
    """A 400 m drive (about 40 s): room for a 20 s GNSS outage with fixes before and after it."""
    out = tmp_path_factory.mktemp("sim-long") / "drive"
    simulate(out, SimulationOptions(seed=11, route=RouteOptions(length_m=400.0), pano_width=512, frame_width=160,
                                    frame_height=120, frame_rate_hz=2.0, frame_format=".jpg", pano_format=".jpg"),
             progress=False, photo_dir=SHARED_DATA)
    return out


def test_a_drive_with_every_fault_at_once_completes_and_counts_them(long_drive, tmp_path, monkeypatch):
    drive = shutil.copytree(long_drive, tmp_path / "drive")
    dataset = gsvloc.Dataset.open(drive)
    # The store first (it verifies the images), then the damage to what it points at.
    store_path = tmp_path / "panoramas.sqlite"
    assert cli.main(["import", str(store_path), str(drive), "-q"]) == 0
    # 10 % of the frames truncated.
    bad_frames = [i for i in range(dataset.num_frames) if i % 10 == 4]  # street-view frames (every 2nd)
    for i in bad_frames:
        _truncate(drive / "frames" / dataset.frames[i].file)
    # One panorama missing, one corrupt.
    ids = [p.pano_id for p in dataset.panoramas]
    dataset.panorama_path(ids[3]).unlink()
    dataset.panorama_path(ids[4]).write_bytes(b"\xff\xd8 not a JPEG" * 50)
    # One absurd accelerometer sample.
    imu_text = (drive / "imu.csv").read_text().split("\n")
    header = imu_text[0].split(",")
    row = imu_text[400].split(",")
    row[header.index("ax_m_s2")] = "1e6"
    imu_text[400] = ",".join(row)
    (drive / "imu.csv").write_text("\n".join(imu_text))
    # The store locked by another process for the first seconds of the run.
    monkeypatch.setattr(store_database, "BUSY_TIMEOUT_S", 0.2)
    other = sqlite3.connect(store_path, isolation_level=None, check_same_thread=False)
    other.execute("BEGIN EXCLUSIVE")
    release = threading.Timer(4.0, lambda: other.execute("ROLLBACK"))
    release.start()
    out = tmp_path / "run"
    options = {"streetview_every": 2, "gps_outage_s": [8.0, 28.0], "localize": {"num_panoramas": 7}}
    try:
        with gsvloc.PanoramaStore(store_path) as store:
            result = localize_sequence(drive, options, out_dir=out, panoramas=store)
    finally:
        release.join()
        other.close()
    summary = json.loads((out / "summary.json").read_text())
    # The run completes, and every frame carries a status.
    assert summary["frames_processed"] == dataset.num_frames and not summary["interrupted"]
    assert {r.frame for r in result.of("fused")} == set(range(dataset.num_frames))
    assert all(r.status for r in result.rows)
    # No estimate says ok while more than 5 m off (gps rows are the receiver's own fixes, noise and all).
    wrong = [(r.frame, r.source, r.error_m) for r in result.rows
             if r.source != "gps" and r.status == "ok" and r.error_m > 5.0]
    assert not wrong, wrong
    # Every fault met is counted.
    assert summary["sources"]["streetview"]["statuses"]["bad_image"] == len(bad_frames)
    assert summary["sources"]["vo"]["statuses"]["bad_image"] == len(bad_frames)
    assert {ids[3], ids[4]} <= set(summary["skipped_panoramas"])
    assert summary["cleaning"]["imu"]["implausible"] == 1
    assert summary["filter_health"]["imu_samples_rejected"] == 1
    assert summary["cache_write_failures"] >= 1
    assert summary["gps_outage"]["t_from_start_s"] == [8.0, 28.0]
    assert summary["sources"]["gps"]["statuses"]["dropped"] >= 15  # about 1 Hz fixes over 20 s
    assert summary["sources"]["fused"]["statuses"].get("ok", 0) + summary["sources"]["fused"]["statuses"].get(
        "coasting", 0) >= dataset.num_frames // 2
