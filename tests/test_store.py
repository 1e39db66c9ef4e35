"""gsvloc.store.PanoramaStore: imports, spatial queries, concurrency, crash consistency, feature cache."""

from __future__ import annotations

import json
import math
import re
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pymap3d
import pytest
from pymap3d.vincenty import vdist

from gsvloc.cli import main as cli_main
from gsvloc.geo import LocalFrame
from gsvloc.io import InputError
from gsvloc.store import APPLICATION_ID, SCHEMA_VERSION, PanoramaStore, import_source
from gsvloc.store import database as store_database
from gsvloc.types import PANORAMA_COLUMNS, PanoramaRecord

pytestmark = [pytest.mark.unit, pytest.mark.cli, pytest.mark.realdata]

TAIPEI = (25.0478, 121.5170)


# ------------------------------------------------------------------------------------ helpers


def write_image(path: Path, width: int = 64, height: int = 32, seed: int = 0) -> np.ndarray:
    image = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), image)
    return image


def record(i: int, lat_deg: float = TAIPEI[0], lon_deg: float = TAIPEI[1], **overrides) -> dict:
    values = {"pano_id": f"p{i}", "file": f"p{i}.png", "lat_deg": lat_deg + 1e-4 * i, "lon_deg": lon_deg,
              "alt_m": 10.0, "heading_deg": 5.0 * i, "pitch_deg": 0.0, "roll_deg": 0.0, "captured": "2024-05"}
    values.update(overrides)
    return values


def write_csv(path: Path, records: list[dict], columns=PANORAMA_COLUMNS) -> Path:
    lines = [",".join(columns)] + [",".join(str(r[c]) for c in columns) for r in records]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def make_folder(folder: Path, n: int = 4) -> list[dict]:
    """A folder of n small 2:1 PNG panoramas and their panoramas.csv."""
    records = [record(i) for i in range(n)]
    for i, r in enumerate(records):
        write_image(folder / r["file"], seed=i)
    write_csv(folder / "panoramas.csv", records)
    return records


def fake_dataset(root: Path, lat_deg, lon_deg, prefix: str = "q") -> SimpleNamespace:
    """A duck-typed dataset whose images do not exist (import with verify_images=False)."""
    panoramas = [PanoramaRecord(f"{prefix}{i}", f"{prefix}{i}.jpg", float(a), float(o), 0.0, 0.0)
                 for i, (a, o) in enumerate(zip(lat_deg, lon_deg))]
    return SimpleNamespace(path=root, panoramas=panoramas)


def ecef_ground(lat_deg, lon_deg) -> np.ndarray:
    """Independent of the store: pymap3d ECEF at zero ellipsoidal height."""
    lat = np.asarray(lat_deg, np.float64)
    return np.stack(pymap3d.geodetic2ecef(lat, np.asarray(lon_deg, np.float64), np.zeros_like(lat), deg=True), -1)


def assert_matches_brute_force(result, pano_ids, distance_m, radius_m, k, tol_m):
    """``result`` is what sorting every panorama by ``distance_m`` gives, up to ties within ``tol_m``.

    Every panorama clearly inside the cut-off (radius, or the k-th distance) is returned,
    none clearly outside; the count is right; and the reported order is by ``distance_m``.
    """
    got = [p.pano_id for p in result]
    by_id = dict(zip(pano_ids, distance_m))
    limit = math.inf if radius_m is None else radius_m
    inside_lo, inside_hi = int(np.sum(distance_m < limit - tol_m)), int(np.sum(distance_m <= limit + tol_m))
    cutoff = limit
    if k is not None:
        inside_lo, inside_hi = min(k, inside_lo), min(k, inside_hi)
        if k <= len(distance_m):
            cutoff = min(limit, float(np.partition(distance_m, k - 1)[k - 1]))
    assert inside_lo <= len(got) <= inside_hi
    assert len(set(got)) == len(got)
    must = {pid for pid, d in by_id.items() if d < cutoff - tol_m}
    may = {pid for pid, d in by_id.items() if d <= cutoff + tol_m}
    assert must <= set(got) <= may
    ordered = [by_id[pid] for pid in got]
    assert all(b >= a - tol_m for a, b in zip(ordered, ordered[1:]))


# ------------------------------------------------------------------------ opening and schema


def test_new_store_is_versioned_wal_and_reopens(tmp_path):
    path = tmp_path / "store.sqlite"
    with PanoramaStore(path) as store:
        assert len(store) == 0 and store.all() == [] and store.near(*TAIPEI, radius_m=100) == []
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    store = PanoramaStore(path)
    store.close()
    store.close()
    with pytest.raises(ValueError, match="closed"):
        len(store)


def test_non_sqlite_file_is_refused_naming_it(tmp_path):
    path = tmp_path / "notes.sqlite"
    path.write_bytes(b"these are not the panoramas you are looking for\n" * 100)
    with pytest.raises(InputError, match=r"notes\.sqlite.*not a readable SQLite database"):
        PanoramaStore(path)
    assert path.read_bytes().startswith(b"these are not")


def test_foreign_sqlite_database_is_refused(tmp_path):
    path = tmp_path / "other.sqlite"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE accounts (name TEXT)")
    conn.commit()
    conn.close()
    with pytest.raises(InputError, match=r"other\.sqlite.*not a gsvloc panorama store"):
        PanoramaStore(path)


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "store.sqlite"
    PanoramaStore(path).close()
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    with pytest.raises(InputError, match=rf"store\.sqlite has schema version {SCHEMA_VERSION + 1}.*newer"):
        PanoramaStore(path)


def test_unopenable_path_is_reported(tmp_path):
    with pytest.raises(InputError, match=r"cannot open .*missing"):
        PanoramaStore(tmp_path / "missing" / "store.sqlite")
    with pytest.raises(ValueError, match="index"):
        PanoramaStore(tmp_path / "store.sqlite", index="octree")


def _store_of(tmp_path: Path, n: int = 40) -> Path:
    path = tmp_path / "store.sqlite"
    with PanoramaStore(path) as store:
        store.import_dataset(fake_dataset(tmp_path, TAIPEI[0] + 1e-5 * np.arange(n), [TAIPEI[1]] * n),
                             verify_images=False)
        store.put_cached("q1", "k", b"x" * 20000)
    return path


def test_a_store_with_a_damaged_page_is_refused_saying_to_reimport(tmp_path, capsys):
    path = _store_of(tmp_path)
    size = path.stat().st_size  # the WAL was checkpointed into the file on closing
    with open(path, "r+b") as f:  # the last page overwritten with garbage
        f.seek(size - 4096)
        f.write(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] != "ok"
    conn.close()
    with pytest.raises(store_database.StoreCorruptError, match=r"store\.sqlite is damaged \(PRAGMA quick_check: "
                                                                r".*\); .*import its sources into a new store"):
        PanoramaStore(path)
    folder = tmp_path / "panos"
    make_folder(folder)
    assert cli_main(["import", str(path), str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is damaged" in err and "Traceback" not in err
    assert path.stat().st_size == size  # nothing was written into it


def test_a_store_whose_spatial_index_disagrees_is_refused_and_rebuilt(tmp_path, capsys):
    path = _store_of(tmp_path)
    conn = sqlite3.connect(path)
    conn.execute("DELETE FROM panorama_rtree WHERE id = (SELECT id FROM panoramas WHERE pano_id = 'q7')")
    conn.commit()
    conn.close()
    with pytest.raises(store_database.StoreCorruptError,
                       match=r"spatial index of .*store\.sqlite disagrees with its panoramas \(39 index entries for "
                             r"40 panoramas\); rebuild it .*gsvloc import .*--rebuild-index"):
        PanoramaStore(path)
    conn = sqlite3.connect(path)  # a box moved away from its panorama
    conn.execute("UPDATE panorama_rtree SET min_x_m = min_x_m + 100, max_x_m = max_x_m + 100 WHERE id = 1")
    conn.commit()
    conn.close()
    assert cli_main(["import", str(path), "--rebuild-index"]) == 0
    assert capsys.readouterr().out.strip() == f"{path}: spatial index rebuilt (40 panoramas)"
    with PanoramaStore(path) as store:
        assert "q7" in [p.pano_id for p in store.near(TAIPEI[0] + 7e-5, TAIPEI[1], radius_m=0.5)]
        assert store.get_cached("q1", "k") == b"x" * 20000  # the cache is kept
        assert store_database._index_problem(store._db) is None
    conn = sqlite3.connect(path)
    conn.execute("UPDATE panorama_rtree SET min_x_m = min_x_m + 100, max_x_m = max_x_m + 100 WHERE id = 1")
    conn.commit()
    conn.close()
    with pytest.raises(store_database.StoreCorruptError, match=r"the index box of panorama 'q0' is not at its"):
        PanoramaStore(path)


def test_a_locked_store_fails_an_import_quickly_with_one_line(tmp_path, capsys, monkeypatch):
    path = _store_of(tmp_path)
    folder = tmp_path / "panos"
    make_folder(folder)
    other = sqlite3.connect(path, isolation_level=None)  # another process's exclusive transaction
    other.execute("BEGIN EXCLUSIVE")
    try:
        start = time.monotonic()
        assert cli_main(["import", str(path), str(folder), "--busy-timeout-s", "0.5"]) == 2
        assert time.monotonic() - start < 30
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert re.match(r"gsvloc import: error: PanoramaStore\._import: .*store\.sqlite is locked by another "
                        r"connection \(waited 0\.5 s", err), err
        monkeypatch.setattr(store_database, "BUSY_TIMEOUT_S", 0.2)
        with PanoramaStore(path) as store:
            assert store.busy_timeout_s == 0.2
            assert len(store.near(*TAIPEI, radius_m=5.0)) > 0  # readers go on (write-ahead log)
            with pytest.raises(store_database.StoreLockedError, match=r"PanoramaStore\.put_cached: .* is locked"):
                store.put_cached("q1", "k2", b"y")
            assert store.try_put_cached("q1", "k2", b"y") is False
            assert store.try_put_cached("q1", "k3", b"y") is False  # skipped without waiting again
            assert store.cache_write_failures == 2
    finally:
        other.execute("ROLLBACK")
        other.close()
    with PanoramaStore(path) as store:
        assert store.try_put_cached("q1", "k2", b"y") and store.get_cached("q1", "k2") == b"y"
    assert store_database.BUSY_TIMEOUT_S <= 10.0  # a few seconds by default, not a minute
    with pytest.raises(ValueError, match="busy_timeout_s must be a finite number >= 0"):
        PanoramaStore(path, busy_timeout_s=-1.0)


# ----------------------------------------------------------------------- import and round trip


def test_folder_round_trip(tmp_path):
    folder = tmp_path / "panos"
    records = make_folder(folder)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        report = store.import_folder(folder)
        assert (report.imported, report.updated, report.unchanged, report.skipped) == (4, 0, 0, {})
        assert report.source == str((folder / "panoramas.csv").absolute())
        assert len(store) == 4 and "p2" in store and "nope" not in store
        p2 = store.get("p2")
        assert p2.image_path == (folder / "p2.png").absolute() and p2.image_path.is_absolute()
        assert (p2.lat_deg, p2.lon_deg, p2.alt_m, p2.heading_deg) == (records[2]["lat_deg"], TAIPEI[1], 10.0, 10.0)
        assert (p2.pitch_deg, p2.roll_deg, p2.captured, p2.width_px, p2.height_px) == (0.0, 0.0, "2024-05", 64, 32)
        assert p2.distance_m is None and p2.source == report.source
        np.testing.assert_array_equal(store.image("p2"), cv2.imread(str(folder / "p2.png"), cv2.IMREAD_UNCHANGED))
        assert [p.pano_id for p in store] == [p.pano_id for p in store.all()] == ["p0", "p1", "p2", "p3"]
        with pytest.raises(KeyError, match="nope"):
            store.get("nope")

        nearest = store.near(records[1]["lat_deg"], TAIPEI[1], radius_m=15.0)
        assert [p.pano_id for p in nearest] == ["p1", "p0", "p2"]  # 1e-4 deg of latitude is 11.07 m
        assert nearest[0].distance_m == pytest.approx(0.0, abs=1e-6)
        assert nearest[1].distance_m == pytest.approx(11.07, abs=0.01)
        assert [p.pano_id for p in store.near(records[1]["lat_deg"], TAIPEI[1], radius_m=None, k=2)] == ["p1", "p0"]
    with PanoramaStore(tmp_path / "store.sqlite") as reopened:
        assert reopened.get("p2") == p2


def test_reimport_updates_changed_records_and_says_so(tmp_path):
    folder = tmp_path / "panos"
    records = make_folder(folder)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        store.import_folder(folder)
        records[1]["heading_deg"] = 123.5
        records.append(record(9))
        write_image(folder / "p9.png", seed=9)
        write_csv(folder / "panoramas.csv", records)
        report = store.import_folder(folder)
        assert (report.imported, report.updated, report.unchanged) == (1, 1, 3)
        assert "1 imported, 1 updated, 3 unchanged" in str(report)
        assert store.get("p1").heading_deg == 123.5 and len(store) == 5


def test_import_dataset_duck_types_paths(tmp_path):
    root = tmp_path / "dataset"
    records = [PanoramaRecord(f"d{i}", f"d{i}.jpg", TAIPEI[0], TAIPEI[1] + 1e-4 * i, 3.0, 90.0, 1.0, -2.0, "2024-05-17")
               for i in range(3)]
    for r in records:
        write_image(root / "panoramas" / r.file, 64, 32)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        report = store.import_dataset(SimpleNamespace(path=root, panoramas=records))
        assert report.imported == 3 and report.source == str(root.absolute())
        d1 = store.get("d1")
        assert d1.image_path == (root / "panoramas" / "d1.jpg").absolute()
        assert (d1.pitch_deg, d1.roll_deg, d1.captured, d1.width_px) == (1.0, -2.0, "2024-05-17", 64)

        other = tmp_path / "elsewhere"
        write_image(other / "x.png")
        moved = SimpleNamespace(panoramas=records[:1], panorama_path=lambda i: other / "x.png")
        assert store.import_dataset(moved).updated == 1
        assert store.get("d0").image_path == (other / "x.png").absolute()
        with pytest.raises(TypeError, match="panoramas"):
            store.import_dataset(SimpleNamespace(records=records))


def test_import_source_takes_a_dataset_folder(tmp_path):
    root = tmp_path / "dataset"
    (root / "panoramas").mkdir(parents=True)
    (root / "dataset.json").write_text(json.dumps({"format": "gsvloc-dataset", "format_version": 1}))
    make_folder(root / "panoramas", n=3)
    assert import_source(tmp_path / "store.sqlite", root).imported == 3
    report = import_source(tmp_path / "store.sqlite", root / "panoramas" / "panoramas.csv")
    assert (report.imported, report.unchanged) == (0, 3)


# ------------------------------------------------------------------------- Street View JSON


def test_street_view_json_shapes_tilt_and_status(tmp_path):
    folder = tmp_path / "sv"
    answers = [
        # Street View Static API metadata answer, with heading/tilt/roll added at top level.
        {"copyright": "© Google", "date": "2019-05", "location": {"lat": 25.04, "lng": 121.51}, "pano_id": "svA",
         "status": "OK", "heading": 30.0, "tilt": 92.5, "roll": -1.0},
        {"status": "ZERO_RESULTS"},
        {"status": "ZERO_RESULTS"},
        {"status": "NOT_FOUND"},
        # Maps JavaScript StreetViewPanoramaData: heading and pitch under "tiles".
        {"location": {"lat": 25.0401, "lng": 121.5101, "pano": "svB", "description": "Zhongshan Rd"},
         "copyright": "© 2019 Google", "imageDate": "2017-07",
         "tiles": {"centerHeading": 297.25, "originHeading": 297.25, "originPitch": 0.5,
                   "tileSize": {"width": 512, "height": 512}, "worldSize": {"width": 13312, "height": 6656}}},
        {"location": {"lat": 25.0402, "lng": 121.5102, "pano": "svC"}, "tiles": {"originHeading": 12.5}},
        # Map Tiles API metadata: flat keys, and an explicit file.
        {"panoId": "svD", "lat": 25.0403, "lng": 121.5103, "heading": 94.25, "tilt": 88.5, "roll": 1.75,
         "date": "2023-10", "file": "tiles/svD_stitched.png"},
    ]
    (folder / "metadata.json").parent.mkdir(parents=True)
    (folder / "metadata.json").write_text(json.dumps(answers))
    for name in ("svA.jpg", "svB.png", "svC.jpeg", "tiles/svD_stitched.png"):
        write_image(folder / name, 64, 32)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        report = store.import_folder(folder)
        assert report.imported == 4
        assert report.skipped == {"status ZERO_RESULTS": 2, "status NOT_FOUND": 1}
        assert "3 skipped (status NOT_FOUND: 1, status ZERO_RESULTS: 2)" in str(report)
        a, b, c, d = (store.get(p) for p in ("svA", "svB", "svC", "svD"))
        assert (a.lat_deg, a.lon_deg, a.heading_deg, a.pitch_deg, a.roll_deg) == (25.04, 121.51, 30.0, 2.5, -1.0)
        assert (a.captured, a.alt_m, a.image_path.name) == ("2019-05", None, "svA.jpg")
        assert (b.heading_deg, b.pitch_deg, b.captured, b.image_path.name) == (297.25, 0.5, "2017-07", "svB.png")
        assert (c.heading_deg, c.pitch_deg, c.roll_deg, c.image_path.name) == (12.5, 0.0, 0.0, "svC.jpeg")
        assert (d.heading_deg, d.pitch_deg, d.roll_deg) == (94.25, -1.5, 1.75)
        assert d.image_path == (folder / "tiles" / "svD_stitched.png").absolute()


def test_single_json_answer_and_our_column_names(tmp_path):
    folder = tmp_path / "one"
    write_image(folder / "solo.jpg", 64, 32)
    (folder / "solo.json").write_text(json.dumps(
        {"pano_id": "solo", "lat_deg": 1.5, "lon_deg": 2.5, "alt_m": 7.0, "heading_deg": 45.0, "pitch_deg": -3.0}))
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        assert store.import_folder(folder / "solo.json").imported == 1
        solo = store.get("solo")
        assert (solo.alt_m, solo.heading_deg, solo.pitch_deg, solo.captured) == (7.0, 45.0, -3.0, "")


@pytest.mark.parametrize("answer, files, message", [
    ({"pano_id": "x", "location": {"lat": 1.0, "lng": 2.0}, "status": "OK"}, ["x.jpg"],
     r"record 1: no heading_deg \(looked for keys heading_deg, heading, tiles\.centerHeading"),
    ({"pano_id": "x", "location": {"lat": 1.0, "lng": 2.0}, "heading": 0, "tilt": 200}, ["x.jpg"],
     r"record 1, key 'tilt': must be in \[0, 180\]"),
    ({"pano_id": "x", "location": {"lat": "north", "lng": 2.0}, "heading": 0}, ["x.jpg"],
     r"record 1, key 'location\.lat': expected a number \(got 'north'\)"),
    ({"pano_id": "x", "location": {"lat": 1.0, "lng": 2.0}, "heading": 0}, [],
     r"record 1 \(pano_id 'x'\): no image: .*x\.jpg, x\.jpeg, x\.png"),
])
def test_bad_street_view_json_names_record_and_key(tmp_path, answer, files, message):
    folder = tmp_path / "sv"
    folder.mkdir()
    (folder / "meta.json").write_text(json.dumps([answer]))
    for name in files:
        write_image(folder / name, 64, 32)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        with pytest.raises(InputError, match=r"meta\.json: " + message):
            store.import_folder(folder)
        assert len(store) == 0


def test_invalid_json_and_ambiguous_folders(tmp_path):
    folder = tmp_path / "sv"
    folder.mkdir()
    (folder / "meta.json").write_text('[\n  {"pano_id": "x",\n   "lat": }\n]\n')
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        with pytest.raises(InputError, match=r"meta\.json: line 3, column 11: invalid JSON"):
            store.import_folder(folder)
        (folder / "other.json").write_text("[]")
        with pytest.raises(InputError, match=r"not exactly one \.json .*meta\.json, other\.json"):
            store.import_folder(folder)
        with pytest.raises(InputError, match="no such folder"):
            store.import_folder(tmp_path / "nowhere")


# --------------------------------------------------------------------------- bad CSV content


def _truncated_jpeg(recs: list[dict], folder: Path) -> None:
    assert cv2.imwrite(str(folder / "p3.jpg"), np.full((32, 64, 3), 128, np.uint8))
    data = (folder / "p3.jpg").read_bytes()
    (folder / "p3.jpg").write_bytes(data[: len(data) // 2])
    recs[3]["file"] = "p3.jpg"


@pytest.mark.parametrize("change, message", [
    pytest.param(lambda recs, folder: recs[1].update(lat_deg="25.0x"),
                 r"panoramas\.csv line 3, column lat_deg: '25\.0x' is not a number", id="not-a-number"),
    pytest.param(lambda recs, folder: recs[2].update(heading_deg="nan"),
                 r"panoramas\.csv line 4, column heading_deg: 'nan' is not finite", id="nan"),
    pytest.param(lambda recs, folder: recs[0].update(lat_deg=91.0),
                 r"panoramas\.csv line 2, column lat_deg: 91\.0 is outside \[-90, 90\]", id="latitude-range"),
    pytest.param(lambda recs, folder: recs[0].update(lat_deg=""),
                 r"panoramas\.csv line 2, column lat_deg: '' is not a number", id="empty-cell"),
    pytest.param(lambda recs, folder: recs[1].update(heading_deg=""),
                 r"panoramas\.csv line 3, column heading_deg: '' is not a number", id="empty-heading"),
    pytest.param(lambda recs, folder: recs[3].update(captured="May 2024"),
                 r"panoramas\.csv line 5, column captured: 'May 2024' is not an ISO 8601 date", id="bad-date"),
    pytest.param(lambda recs, folder: recs[2].update(pano_id="p0"),
                 r"panoramas\.csv line 4, column pano_id: 'p0' appears on an earlier row", id="duplicate"),
    pytest.param(lambda recs, folder: recs[1].update(captured="2024-05,extra"),
                 r"panoramas\.csv line 3: 10 fields, but the header has 9", id="field-count"),
    pytest.param(lambda recs, folder: (folder / "p2.png").unlink(),
                 r"line 4 \(pano_id 'p2'\): image file not found: .*p2\.png", id="missing-image"),
    pytest.param(lambda recs, folder: (folder / "p1.png").write_bytes(b"\x89PNG not really" * 20),
                 r"line 3 \(pano_id 'p1'\): image .*p1\.png does not decode", id="corrupt-image"),
    pytest.param(_truncated_jpeg, r"line 5 \(pano_id 'p3'\): image .*p3\.jpg does not decode", id="truncated-jpeg"),
])
def test_bad_csv_content_names_file_line_and_column_and_imports_nothing(tmp_path, change, message):
    folder = tmp_path / "panos"
    records = make_folder(folder)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        change(records, folder)
        write_csv(folder / "panoramas.csv", records)
        with pytest.raises(InputError, match=message):
            store.import_folder(folder)
        assert len(store) == 0


def test_missing_columns_are_reported(tmp_path):
    folder = tmp_path / "panos"
    records = make_folder(folder)
    write_csv(folder / "panoramas.csv", records, [c for c in PANORAMA_COLUMNS if c not in ("alt_m", "heading_deg")])
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        # alt_m may be left out (Street View has no altitude); the heading may not, by default.
        with pytest.raises(InputError, match=r"panoramas\.csv line 1, column heading_deg: missing"):
            store.import_folder(folder)
        (folder / "panoramas.csv").write_text("")
        with pytest.raises(InputError, match=r"panoramas\.csv line 1: the file is empty"):
            store.import_folder(folder)
        assert len(store) == 0


def test_non_2to1_images_are_kept_with_one_line_of_warning(tmp_path, caplog, capsys):
    folder = tmp_path / "panos"
    make_folder(folder)
    write_image(folder / "p1.png", 96, 64)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        with caplog.at_level("WARNING", logger="gsvloc"):
            report = store.import_folder(folder)
        assert report.imported == 4 and report.not_2to1 == ("p1",)
        assert (store.get("p1").width_px, store.get("p1").height_px) == (96, 64)
    assert [r.getMessage() for r in caplog.records] == [
        f"{folder / 'panoramas.csv'}: 1 panorama image(s) are not 2:1 (first: {folder / 'p1.png'}); they are "
        "imported and sampled with the equirectangular formulas"]
    # The command prints that one line, not a warning with a line of Python source.
    script = "import sys; from gsvloc.cli import main; sys.exit(main(sys.argv[1:]))"
    done = subprocess.run([sys.executable, "-c", script, "import", str(tmp_path / "other.sqlite"), str(folder)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines() == [caplog.records[0].getMessage()]


def test_panoramas_smaller_than_64x32_are_refused(tmp_path):
    folder = tmp_path / "panos"
    make_folder(folder)
    write_image(folder / "p2.png", 2, 1)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        with pytest.raises(InputError, match=r"line 4 \(pano_id 'p2'\): image .*p2\.png is 2x1 pixels; a panorama "
                                             r"must be at least 64x32"):
            store.import_folder(folder)
        assert len(store) == 0


def test_unverified_import_trusts_paths_and_image_reports_later(tmp_path):
    folder = tmp_path / "panos"
    make_folder(folder)
    (folder / "p0.png").unlink()
    (folder / "p1.png").write_bytes(b"garbage")
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        assert store.import_folder(folder, verify_images=False).imported == 4
        assert store.get("p0").width_px is None
        with pytest.raises(InputError, match=r"panorama 'p0': read_image: no such file: .*p0\.png"):
            store.image("p0")
        with pytest.raises(InputError, match=r"panorama 'p1': read_image: cannot decode .*p1\.png"):
            store.image("p1")
        assert store.image("p2").shape == (32, 64, 3)


# ------------------------------------------------------------------------ near vs brute force

CLUSTERS = {  # name: (lat_deg, lon_deg) of the cluster centre; points spread over a 3 km radius
    "antimeridian": (0.0, 180.0),
    "north_pole": (89.995, 0.0),
    "tromso": (69.65, 18.96),
    "taipei": TAIPEI,
    "ross_sea_antimeridian": (-77.85, -179.999),
}
CLUSTER_SIZE = 1000
SPREAD_M = 3000.0


def _disc(rng, n: int, radius_m: float) -> np.ndarray:
    r = radius_m * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack((r * np.sin(a), r * np.cos(a)))


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A store of 5000 random panoramas in five clusters, plus the arrays to brute-force against."""
    rng = np.random.default_rng(7)
    lat, lon, cluster = [], [], []
    for name, centre in CLUSTERS.items():
        a, o, _ = LocalFrame(*centre).to_geodetic(_disc(rng, CLUSTER_SIZE, SPREAD_M))
        lat.append(a)
        lon.append(o)
        cluster += [name] * CLUSTER_SIZE
    lat, lon = np.concatenate(lat), np.concatenate(lon)
    dup = rng.choice(len(lat), 50, replace=False)  # panoramas at the very same spot (e.g. other dates)
    lat, lon = np.concatenate((lat, lat[dup])), np.concatenate((lon, lon[dup]))
    cluster += [cluster[i] for i in dup]
    root = tmp_path_factory.mktemp("world")
    dataset = fake_dataset(root, lat, lon)
    path = root / "store.sqlite"
    with PanoramaStore(path) as store:
        assert store.import_dataset(dataset, verify_images=False).imported == len(lat)
    pano_ids = np.array([p.pano_id for p in dataset.panoramas])
    return SimpleNamespace(path=path, lat=lat, lon=lon, cluster=np.array(cluster), pano_ids=pano_ids,
                           ecef=ecef_ground(lat, lon), dup=dup)


QUERIES = [  # (radius_m, k)
    (150.0, None),
    (400.0, 5),
    (None, 7),
    (None, 1),
    (0.0, None),
]


@pytest.mark.parametrize("index", ["rtree", "kdtree"])
def test_near_equals_brute_force_by_chord_and_geodesic(world, index):
    rng = np.random.default_rng(11)
    checked = 0
    with PanoramaStore(world.path, index=index) as store:
        for name, centre in CLUSTERS.items():
            members = np.flatnonzero(world.cluster == name)
            frame = LocalFrame(*centre)
            q_lat, q_lon, _ = frame.to_geodetic(_disc(rng, 24, SPREAD_M * 1.15))
            # Queries exactly at panoramas, two of them at panoramas that have a twin at the same spot.
            on_spot = np.concatenate((rng.choice(members, 4, replace=False), np.intersect1d(world.dup, members)[:2]))
            q_lat = np.concatenate((q_lat, world.lat[on_spot]))
            q_lon = np.concatenate((q_lon, world.lon[on_spot]))
            for lat, lon in zip(q_lat, q_lon):
                chord_m = np.linalg.norm(world.ecef - ecef_ground(lat, lon), axis=1)
                geodesic_m = vdist(float(lat), float(lon), world.lat[members], world.lon[members])[0]
                for radius_m, k in QUERIES:
                    result = store.near(float(lat), float(lon), radius_m=radius_m, k=k)
                    assert_matches_brute_force(result, world.pano_ids, chord_m, radius_m, k, tol_m=1e-6)
                    # All results lie in this cluster, so the geodesic brute force runs over it; chord and
                    # geodesic differ by at most s^3 / (24 R^2) = 4e-4 m here (s < 7 km).
                    assert_matches_brute_force(result, world.pano_ids[members], geodesic_m, radius_m, k,
                                               tol_m=1e-3)
                    for p in result:
                        assert p.distance_m == pytest.approx(chord_m[int(p.pano_id[1:])], abs=1e-6)
                    checked += bool(result)
    assert checked > 500


def test_near_distance_is_the_geodesic_up_to_1km(world):
    """Chord and geodesic differ by 1e-6 m at 1 km; pymap3d's Vincenty converges to about 5e-6 m."""
    with PanoramaStore(world.path) as store:
        for name in CLUSTERS:
            members = np.flatnonzero(world.cluster == name)
            i = members[0]
            result = store.near(float(world.lat[i]), float(world.lon[i]), radius_m=1000.0)
            assert len(result) > 20
            for p in result:
                j = int(p.pano_id[1:])
                geodesic_m = vdist(world.lat[i], world.lon[i], world.lat[j], world.lon[j])[0]
                assert p.distance_m == pytest.approx(float(geodesic_m), abs=1e-5)


def test_near_ties_are_ordered_by_pano_id(world):
    first_twin = len(world.lat) - len(world.dup)  # panorama first_twin + j stands where panorama dup[j] does
    pairs = [(f"q{i}", f"q{first_twin + j}") for j, i in enumerate(world.dup)]
    pairs = [pair for pair in pairs if pair[0] > pair[1]]  # pano_id order differs from insertion order
    assert len(pairs) >= 5
    with PanoramaStore(world.path) as store:
        for original, twin in pairs:
            p = store.get(original)
            first_two = store.near(p.lat_deg, p.lon_deg, radius_m=None, k=2)
            assert [q.pano_id for q in first_two] == [twin, original]
            assert all(q.distance_m == pytest.approx(0.0, abs=1e-6) for q in first_two)


@pytest.mark.parametrize("index", ["rtree", "kdtree"])
def test_k_nearest_far_from_everything_expands_to_the_whole_earth(world, index):
    with PanoramaStore(world.path, index=index) as store:
        for lat, lon, k in ((0.0, 0.0, 5), (-45.0, -60.0, 3), (10.0, 100.0, 2)):
            chord_m = np.linalg.norm(world.ecef - ecef_ground(lat, lon), axis=1)
            result = store.near(lat, lon, radius_m=None, k=k)
            assert_matches_brute_force(result, world.pano_ids, chord_m, None, k, tol_m=1e-6)
            assert store.near(lat, lon, radius_m=50.0) == []
        everything = store.near(0.0, 0.0, radius_m=None, k=len(world.lat) + 10)
        assert len(everything) == len(world.lat)


@pytest.mark.parametrize("kwargs, name", [
    ({"lat_deg": math.nan}, "lat_deg"),
    ({"lat_deg": 90.5}, "lat_deg"),
    ({"lon_deg": -180.01}, "lon_deg"),
    ({"lon_deg": math.inf}, "lon_deg"),
    ({"lon_deg": "121.5"}, "lon_deg"),
    ({"radius_m": -1.0}, "radius_m"),
    ({"radius_m": math.nan}, "radius_m"),
    ({"k": 0}, "k"),
    ({"k": 2.0}, "k"),
    ({"k": True}, "k"),
    ({"radius_m": None, "k": None}, "radius_m, k or both"),
])
def test_near_rejects_bad_arguments_naming_them(tmp_path, kwargs, name):
    args = {"lat_deg": TAIPEI[0], "lon_deg": TAIPEI[1], **kwargs}
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        with pytest.raises(ValueError, match=rf"near: (give )?{name}"):
            store.near(**args)


# ---------------------------------------------------------------- R*Tree missing: k-d tree fallback


def test_store_without_rtree_module_falls_back_and_heals(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    lat_a, lon_a, _ = LocalFrame(*TAIPEI).to_geodetic(_disc(rng, 600, 2000.0))
    lat_b, lon_b, _ = LocalFrame(*TAIPEI).to_geodetic(_disc(rng, 300, 2000.0))
    path = tmp_path / "store.sqlite"

    def check(store, lat, lon, pano_ids):
        chord_m = np.linalg.norm(ecef_ground(lat, lon) - ecef_ground(*TAIPEI), axis=1)
        for radius_m, k in QUERIES:
            assert_matches_brute_force(store.near(*TAIPEI, radius_m=radius_m, k=k), pano_ids, chord_m, radius_m, k,
                                       tol_m=1e-6)

    def has_rtree_table():
        conn = sqlite3.connect(path)
        try:
            return conn.execute("SELECT count(*) FROM sqlite_master WHERE name = 'panorama_rtree'").fetchone()[0]
        finally:
            conn.close()

    monkeypatch.setattr(store_database, "_rtree_available", lambda: False)
    with PanoramaStore(path) as store:  # created where SQLite lacks the module
        store.import_dataset(fake_dataset(tmp_path, lat_a, lon_a, "a"), verify_images=False)
        check(store, lat_a, lon_a, [f"a{i}" for i in range(600)])
        with pytest.raises(ValueError, match="no R\\*Tree module"):
            PanoramaStore(path, index="rtree")
    assert not has_rtree_table()
    monkeypatch.undo()
    with PanoramaStore(path, index="rtree") as store:  # opened where it has it: the index is built
        check(store, lat_a, lon_a, [f"a{i}" for i in range(600)])
    assert has_rtree_table()

    monkeypatch.setattr(store_database, "_rtree_available", lambda: False)
    moved = fake_dataset(tmp_path, lat_b, lon_b, "a")  # moves a0..a299, which leaves the R*Tree stale
    with PanoramaStore(path) as store:
        assert store.import_dataset(moved, verify_images=False).updated == 300
    monkeypatch.undo()
    lat, lon = np.concatenate((lat_b, lat_a[300:])), np.concatenate((lon_b, lon_a[300:]))
    with PanoramaStore(path, index="rtree") as store:
        check(store, lat, lon, [f"a{i}" for i in range(600)])


# ------------------------------------------------------------ concurrency and crash consistency


def test_reader_works_while_an_import_transaction_is_open(tmp_path):
    path = tmp_path / "store.sqlite"
    with PanoramaStore(path) as store:
        store.import_dataset(fake_dataset(tmp_path, [TAIPEI[0]] * 3, [TAIPEI[1]] * 3, "old"), verify_images=False)
    in_transaction, may_commit = threading.Event(), threading.Event()
    outcome = []

    def writer():
        def progress(phase, done, total):
            in_transaction.set()
            may_commit.wait(60)
        try:
            with PanoramaStore(path) as store:
                new = fake_dataset(tmp_path, [TAIPEI[0]] * 5, [TAIPEI[1]] * 5, "new")
                outcome.append(store.import_dataset(new, verify_images=False, progress=progress).imported)
        except BaseException as exc:  # reported by the main thread
            outcome.append(exc)

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        assert in_transaction.wait(60)
        with PanoramaStore(path) as reader:  # opens and reads without waiting for the writer
            assert len(reader) == 3
            assert [p.pano_id for p in reader.near(*TAIPEI, radius_m=1.0)] == ["old0", "old1", "old2"]
            assert reader.get("old1").pano_id == "old1" and "new0" not in reader
    finally:
        may_commit.set()
        thread.join(60)
    assert outcome == [5]
    with PanoramaStore(path) as reader:
        assert len(reader) == 8


def _fake_csv(folder: Path, n: int, prefix: str) -> Path:
    return write_csv(folder / "panoramas.csv", [record(i, pano_id=f"{prefix}{i}", file=f"{prefix}{i}.jpg")
                                                for i in range(n)])


def test_interrupted_import_rolls_back_completely(tmp_path):
    path = tmp_path / "store.sqlite"
    with PanoramaStore(path) as store:
        store.import_folder(_fake_csv(tmp_path / "first", 10, "a"), verify_images=False)
        writes = []

        def interrupt(phase, done, total):
            writes.append(done)
            if done >= 1000:  # rows 0..999 are written, the transaction is open
                raise KeyboardInterrupt

        big = _fake_csv(tmp_path / "second", 2500, "b")
        with pytest.raises(KeyboardInterrupt):
            store.import_folder(big, verify_images=False, progress=interrupt)
        assert writes == [1000] and len(store) == 10 and "b0" not in store
        assert store.import_folder(big, verify_images=False).imported == 2500  # the store is still usable
        assert len(store) == 2510


def test_killed_import_leaves_the_store_as_it_was(tmp_path):
    path = tmp_path / "store.sqlite"
    with PanoramaStore(path) as store:
        store.import_folder(_fake_csv(tmp_path / "first", 10, "a"), verify_images=False)
    big = _fake_csv(tmp_path / "second", 2500, "b")
    script = textwrap.dedent("""
        import os, signal, sys
        from gsvloc.store import PanoramaStore

        def die(phase, done, total):
            if done >= 2000:  # two batches written inside the open transaction
                os.kill(os.getpid(), signal.SIGKILL)

        with PanoramaStore(sys.argv[1]) as store:
            store.import_folder(sys.argv[2], verify_images=False, progress=die)
    """)
    killed = subprocess.run([sys.executable, "-c", script, str(path), str(big)], capture_output=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()
    with PanoramaStore(path) as store:
        assert len(store) == 10 and "b0" not in store
        assert [p.pano_id for p in store.near(TAIPEI[0], TAIPEI[1], radius_m=0.5)] == ["a0"]
        assert store.import_folder(big, verify_images=False).imported == 2500


# ---------------------------------------------------------------------------- feature cache


def test_feature_cache_round_trip(tmp_path):
    folder = tmp_path / "panos"
    make_folder(folder)
    key = "sift-v1/heading=75/640x480/hfov60"
    arrays = {"keypoints_px": np.arange(12, dtype=np.float32).reshape(6, 2),
              "descriptors": np.arange(6 * 128, dtype=np.uint8).reshape(6, 128), "count": np.int64(6)}
    path = tmp_path / "store.sqlite"
    with PanoramaStore(path) as store:
        store.import_folder(folder)
        assert not store.has_features("p0", key) and store.get_features("p0", key) is None
        store.put_features("p0", key, arrays)
        store.put_features("p0", "raw", b"\x00\x01bytes")
        store.put_features("p1", key, bytearray(b"other"))
    with PanoramaStore(path) as store:
        got = store.get_features("p0", key)
        assert set(got) == set(arrays)
        for name, array in arrays.items():
            assert got[name].dtype == np.asarray(array).dtype
            np.testing.assert_array_equal(got[name], array)
        assert store.get_features("p0", "raw") == b"\x00\x01bytes"
        assert store.get_features("p1", key) == b"other"
        assert store.has_features("p0", key) and not store.has_features("p2", key)
        assert not store.has_features("nope", key)
        store.put_features("p0", "raw", b"replaced")
        assert store.get_features("p0", "raw") == b"replaced"
        with pytest.raises(KeyError, match="nope"):
            store.put_features("nope", key, b"x")
        with pytest.raises(KeyError, match="nope"):
            store.get_features("nope", key)
        with pytest.raises(ValueError, match="key must be a non-empty string"):
            store.put_features("p0", "", b"x")
        with pytest.raises(ValueError, match="'labels' must map a string to a numeric array"):
            store.put_features("p0", key, {"labels": np.array(["a", None], dtype=object)})
        with pytest.raises(ValueError, match="got list"):
            store.put_features("p0", key, [1, 2, 3])


def test_cache_names_and_the_old_feature_names_share_one_cache(tmp_path):
    folder = tmp_path / "panos"
    make_folder(folder)
    view = {"image": np.arange(12, dtype=np.uint8).reshape(3, 4), "xy": np.zeros((0, 2), np.float32)}
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        store.import_folder(folder)
        assert not store.has_cached("p0", "view") and store.get_cached("p0", "view") is None
        store.put_cached("p0", "view", view)
        store.put_features("p1", "raw", b"old name")
        assert store.has_features("p0", "view") and store.has_cached("p1", "raw")
        np.testing.assert_array_equal(store.get_features("p0", "view")["image"], view["image"])
        assert store.get_cached("p1", "raw") == b"old name"
        with pytest.raises(ValueError, match="put_cached: key must be a non-empty string"):
            store.put_features("p0", "", b"x")
        with pytest.raises(KeyError, match="nope"):
            store.get_cached("nope", "view")


def test_features_are_dropped_when_the_image_changes(tmp_path):
    folder = tmp_path / "panos"
    records = make_folder(folder)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        store.import_folder(folder)
        for pano_id in ("p0", "p1", "p2"):
            store.put_features(pano_id, "a", b"A")
            store.put_features(pano_id, "b", b"B")

        report = store.import_folder(folder)
        assert (report.unchanged, report.features_dropped) == (4, 0)

        write_image(folder / "p0.png", seed=100)  # same path, other content
        report = store.import_folder(folder)
        assert (report.updated, report.features_dropped) == (1, 2)
        assert not store.has_features("p0", "a") and store.get_features("p1", "a") == b"A"

        write_image(folder / "p1_v2.png", seed=1)  # same content, other path
        records[1]["file"] = "p1_v2.png"
        records[2]["heading_deg"] = 200.0  # metadata only: the features stay
        write_csv(folder / "panoramas.csv", records)
        report = store.import_folder(folder)
        assert (report.updated, report.features_dropped) == (2, 2)
        assert not store.has_features("p1", "b") and store.has_features("p2", "b")

        write_image(folder / "p2.png", seed=200)  # unverified: the same path counts as the same image
        report = store.import_folder(folder, verify_images=False)
        assert (report.unchanged, report.features_dropped) == (4, 0)
        assert store.has_features("p2", "a") and store.get("p2").width_px == 64


# --------------------------------------------------------------------------- real Street View metadata


def test_csv_without_altitude_tilt_or_date_imports_them_as_unknown(tmp_path):
    folder = tmp_path / "sv"
    records = [record(i) for i in range(3)]
    records[1]["alt_m"] = ""  # an empty cell: no altitude for this one
    for i, r in enumerate(records):
        write_image(folder / r["file"], seed=i)
    write_csv(folder / "panoramas.csv", records)
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        store.import_folder(folder)
        assert [store.get(f"p{i}").alt_m for i in range(3)] == [10.0, None, 10.0]
    columns = ["pano_id", "file", "lat_deg", "lon_deg", "heading_deg"]  # no alt_m, pitch, roll, captured
    write_csv(folder / "panoramas.csv", records, columns)
    with PanoramaStore(tmp_path / "store2.sqlite") as store:
        store.import_folder(folder)
        p = store.get("p2")
        assert (p.alt_m, p.pitch_deg, p.roll_deg, p.captured, p.heading_deg) == (None, 0.0, 0.0, "", 10.0)


def test_missing_heading_is_an_error_unless_it_is_to_be_estimated(tmp_path):
    folder = tmp_path / "sv"
    records = [record(i) for i in range(3)]
    for i, r in enumerate(records):
        write_image(folder / r["file"], seed=i)
    write_csv(folder / "panoramas.csv", records, ["pano_id", "file", "lat_deg", "lon_deg"])
    (folder / "meta.json").write_text(json.dumps([{"pano_id": "j0", "lat": 1.0, "lng": 2.0, "file": "p0.png"}]))
    with PanoramaStore(tmp_path / "store.sqlite") as store:
        with pytest.raises(InputError, match=r"column heading_deg: missing"):
            store.import_folder(folder / "panoramas.csv")
        with pytest.raises(InputError, match=r"record 1: no heading_deg .*missing_heading='estimate'"):
            store.import_folder(folder / "meta.json")
        with pytest.raises(ValueError, match="missing_heading must be 'error' or 'estimate'"):
            store.import_folder(folder / "meta.json", missing_heading="guess")
        store.import_folder(folder / "panoramas.csv", missing_heading="estimate")
        store.import_folder(folder / "meta.json", missing_heading="estimate")
        assert {p.pano_id: p.heading_deg for p in store} == {"p0": None, "p1": None, "p2": None, "j0": None}
        store.set_heading("p1", 370.0)
        assert store.get("p1").heading_deg == 10.0
        with pytest.raises(ValueError, match="heading_deg must be a finite number or None"):
            store.set_heading("p1", float("nan"))


def test_version_1_store_is_upgraded_in_place_keeping_its_features(tmp_path):
    path = tmp_path / "v1.sqlite"
    folder = tmp_path / "sv"
    make_folder(folder)
    with PanoramaStore(path) as store:
        store.import_folder(folder)
        store.put_features("p1", "k", b"cached")
    with sqlite3.connect(path) as conn:  # rewrite it as version 1 wrote it: heading NOT NULL
        conn.execute("PRAGMA foreign_keys = OFF")
        sql = conn.execute("SELECT sql FROM sqlite_master WHERE name = 'panoramas'").fetchone()[0]
        conn.execute(sql.replace("panoramas", "old", 1).replace("heading_deg REAL,", "heading_deg REAL NOT NULL,"))
        conn.execute("INSERT INTO old SELECT * FROM panoramas")
        conn.execute("DROP TABLE panoramas")
        conn.execute("ALTER TABLE old RENAME TO panoramas")
        conn.execute("PRAGMA user_version = 1")
    with PanoramaStore(path) as store:
        assert len(store) == 4 and store.get_features("p1", "k") == b"cached"
        store.set_heading("p2", None)
        assert store.get("p2").heading_deg is None
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
