"""gsvloc.store.precompute and the store's cache limit: the views localize_frame looks up, rendered once,
resumed and replaced; least-recently-used eviction and the cache's size; near() at 20,000 panoramas."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pymap3d
import pytest

import gsvloc
from gsvloc.cli import main as cli_main
from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.localize.views import (_view_settings, clear_view_cache, frame_view_keys, view_counts, view_window,
                                   view_windows)
from gsvloc.store import DEFAULT_CACHE_LIMIT_BYTES, SCHEMA_VERSION, PanoramaStore, encode_arrays
from gsvloc.store import precompute as precompute_module
from gsvloc.store.precompute import PrecomputeOptions, plan_views, precompute, read_camera
from gsvloc.types import PanoramaRecord

pytestmark = [pytest.mark.unit, pytest.mark.cli]

ORIGIN = (25.0478, 121.5170)
CAMERA = gsvloc.Camera.from_fov(60.0, 160, 120)  # small views: the tests render dozens
STREET_HEADING_DEG = 3.0  # the panoramas' heading: the street runs north, 3 deg off
# A plan of 4 views per panorama (the default has about 11): frames on the panoramas' line, at the street's heading.
PLAN = {"heading_spread_deg": 0.0, "across_m": (0.0,), "min_share": 0.2}


def street_store(tmp_path: Path, n: int = 4, name: str = "store.sqlite") -> Path:
    """n textured 512x256 panoramas every 10 m along a street running north from ORIGIN."""
    frame = LocalFrame(*ORIGIN)
    rng = np.random.default_rng(0)
    lines = ["pano_id,file,lat_deg,lon_deg,alt_m,heading_deg,pitch_deg,roll_deg,captured"]
    for i in range(n):
        coarse = rng.integers(0, 256, (32, 64, 3), dtype=np.uint8)
        image = cv2.resize(coarse, (512, 256), interpolation=cv2.INTER_CUBIC)
        image = cv2.add(image, rng.integers(0, 40, image.shape, dtype=np.uint8))
        assert cv2.imwrite(str(tmp_path / f"p{i}.png"), image)
        lat, lon, _ = frame.to_geodetic(np.array([0.0, 10.0 * i, 0.0]))
        lines.append(f"p{i},p{i}.png,{float(lat)!r},{float(lon)!r},10.0,{STREET_HEADING_DEG + 0.1 * i},0,0,2024-05")
    (tmp_path / "panoramas.csv").write_text("\n".join(lines) + "\n")
    path = tmp_path / name
    with PanoramaStore(path) as store:
        store.import_folder(tmp_path)
    return path


def prior_at(north_m: float, heading_deg: float = 1.0) -> gsvloc.Prior:
    lat, lon, _ = LocalFrame(*ORIGIN).to_geodetic(np.array([0.0, north_m, 0.0]))
    return gsvloc.Prior(float(lat), float(lon), heading_deg, 3.0, 3.0)


def planned_keys(store: PanoramaStore, options=None, plan=PLAN) -> dict[str, set[str]]:
    return {p.pano_id: {v.key for v in plan_views(p, CAMERA, options, plan).views} for p in store}


def view_keys(store: PanoramaStore) -> dict[str, set[str]]:
    return {p.pano_id: {k for k in store.cached_keys(p.pano_id) if _view_settings(k) is not None} for p in store}


# ------------------------------------------------------------------------------------- precompute


def test_precompute_caches_the_views_that_localize_frame_then_finds(tmp_path):
    path = street_store(tmp_path)
    report = precompute(path, CAMERA, plan=PLAN, workers=1, progress=False)
    assert (report.panoramas, report.computed, report.already_done, report.failed) == (4, 4, 0, {})
    assert report.views == 16 and report.planned_views == 4.0 and 0.9 < report.coverage <= 1.0
    assert report.cache is not None and report.cache.entries == 16 and report.cache.panoramas == 4
    assert "panoramas/s" in str(report) and "per panorama" in str(report)
    with PanoramaStore(path) as store:
        assert view_keys(store) == planned_keys(store)
        # Frames on the street, facing along it either way (panoramas behind and ahead of them).
        frame = np.random.default_rng(1).integers(0, 256, (120, 160, 3), dtype=np.uint8)
        for prior in (prior_at(12.0, 1.0), prior_at(28.0, 182.0)):
            wanted = frame_view_keys(store, CAMERA, prior)
            assert len(wanted) == 4 and all(store.has_cached(p, k) for p, k in wanted)
            clear_view_cache()
            before = view_counts()
            result = gsvloc.localize_frame(frame, store, CAMERA, prior)
            after = view_counts()
            assert [u.pano_id for u in result.panoramas] == [p for p, _ in wanted]
            assert after["rendered"] == before["rendered"]  # no view was rendered ...
            assert after["store"] - before["store"] == 4  # ... each came from the precomputed cache
        # A frame across the street is not in the plan: its views are rendered, as without a precompute.
        clear_view_cache()
        before = view_counts()
        gsvloc.localize_frame(frame, store, CAMERA, prior_at(12.0, 90.0))
        assert view_counts()["rendered"] > before["rendered"]
    clear_view_cache()


def test_a_rerun_does_nothing_and_other_settings_replace_the_stale_views(tmp_path):
    path = street_store(tmp_path, n=3)
    precompute(path, CAMERA, plan=PLAN, workers=1, progress=False)
    with PanoramaStore(path) as store:
        store.put_cached("p0", "raw", b"not a view")  # other cached data is not a view and stays
        clock = store._db.execute("SELECT clock FROM cache_usage").fetchone()[0]
    again = precompute(path, CAMERA, plan=PLAN, workers=1, progress=False)
    assert (again.computed, again.views, again.already_done, again.stale_dropped) == (0, 0, 3, 0)
    with PanoramaStore(path) as store:
        assert store._db.execute("SELECT clock FROM cache_usage").fetchone()[0] == clock  # nothing was written

    options = {"sift": {"max_features": 300}}
    changed = precompute(path, CAMERA, options, PLAN, workers=1, progress=False)
    assert (changed.computed, changed.views, changed.stale_dropped) == (3, 12, 12)
    with PanoramaStore(path) as store:
        assert view_keys(store) == planned_keys(store, options)
        assert not (set().union(*view_keys(store).values()) & set().union(*planned_keys(store).values()))
        assert store.get_cached("p0", "raw") == b"not a view"
        assert all(len(store.get_cached(p, k)["descriptors"]) <= 300
                   for p, keys in view_keys(store).items() for k in keys)
        assert store.cache_stats().entries == 12 + 1
    other_camera = gsvloc.Camera.from_fov(70.0, 160, 120)  # another camera: other keys, the old ones stale
    assert precompute(path, other_camera, options, PLAN, workers=1, progress=False).stale_dropped == 12


def test_an_interrupted_precompute_keeps_what_it_wrote_and_resumes(tmp_path, monkeypatch):
    path = street_store(tmp_path)
    render = precompute_module._render_panorama
    calls = []

    def render_then_fail(task):
        calls.append(task[0])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return render(task)

    monkeypatch.setattr(precompute_module, "_render_panorama", render_then_fail)
    with pytest.raises(KeyboardInterrupt):
        precompute(path, CAMERA, plan=PLAN, workers=1, progress=False)
    with PanoramaStore(path) as store:
        keys, planned = view_keys(store), planned_keys(store)
        assert {p for p in keys if keys[p] == planned[p]} == set(calls[:2])  # whole panoramas, one transaction each
        assert all(not keys[p] for p in keys if p not in calls[:2])
    monkeypatch.undo()
    resumed = precompute(path, CAMERA, plan=PLAN, workers=1, progress=False)
    assert (resumed.computed, resumed.already_done) == (2, 2)
    with PanoramaStore(path) as store:
        assert view_keys(store) == planned_keys(store)


def test_worker_processes_write_the_same_views_and_a_bad_image_is_reported(tmp_path):
    serial = street_store(tmp_path, n=2, name="serial.sqlite")
    pooled = tmp_path / "pooled.sqlite"
    with PanoramaStore(pooled) as store:
        store.import_folder(tmp_path)
    precompute(serial, CAMERA, plan=PLAN, workers=1, progress=False)
    (tmp_path / "p1.png").write_bytes(b"not a png")
    report = precompute(pooled, CAMERA, plan=PLAN, workers=2, progress=False)
    assert report.workers == 2 and report.computed == 1 and list(report.failed) == ["p1"]
    assert "p1" in str(report)
    with PanoramaStore(serial) as a, PanoramaStore(pooled) as b:
        keys = view_keys(a)["p0"]
        assert view_keys(b)["p0"] == keys and not view_keys(b)["p1"]
        for key in keys:
            x, y = a.get_cached("p0", key), b.get_cached("p0", key)
            assert x.keys() == y.keys()
            for name in x:
                np.testing.assert_array_equal(x[name], y[name])


def test_headingless_panoramas_and_plans(tmp_path):
    path = street_store(tmp_path, n=2)
    with PanoramaStore(path) as store:
        store.set_heading("p1", None)
        pano = store.get("p0")
    report = precompute(path, CAMERA, plan=PLAN, workers=1, progress=False, pano_ids=["p1", "p0"])
    assert (report.panoramas, report.computed, report.no_heading) == (2, 1, 1)
    with pytest.raises(gsvloc.io.InputError, match="has no panorama 'nope'"):
        precompute(path, CAMERA, plan=PLAN, workers=1, progress=False, pano_ids=["nope"])
    street = plan_views(pano, CAMERA, plan=PLAN)
    assert sorted({v.heading_deg for v in street.views}) == [0.0, 180.0] and len(street.views) == 4
    assert sorted({v.window_deg for v in street.views}) == [(-70.0, 70.0), (-40.0, 40.0)]
    default = plan_views(pano, CAMERA)  # headings 0 to 6 deg round to 0 or 10; frames off the line too
    assert sorted({v.heading_deg for v in default.views}) == [0.0, 10.0, 180.0, 190.0]
    assert len(default.views) > 8 and {v.key for v in street.views} <= {v.key for v in default.views}
    everywhere = plan_views(pano, CAMERA, plan={"headings": "all"})
    assert len({v.heading_deg for v in everywhere.views}) == 36
    assert plan_views(SimpleNamespace(pano_id="x", heading_deg=None), CAMERA).views == ()
    for bad, name in (({"headings": "some"}, "headings"), ({"along_step_m": 0.0}, "along_step_m"),
                      ({"across_m": ()}, "across_m"), ({"min_share": 2.0}, "min_share")):
        with pytest.raises(ValueError, match=f"PrecomputeOptions.{name}"):
            PrecomputeOptions(**bad).check()
    with pytest.raises(TypeError, match="closest field is 'along_m'"):
        PrecomputeOptions(along=3.0)
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        precompute(path, CAMERA, workers=0)


def test_view_windows_equal_the_per_panorama_formula():
    """The vectorized windows that plans and localize_frame share, against the formula written out per centre."""
    def reference(camera, center, heading_deg, options):
        half = 0.5 * camera.hfov_deg
        angles = [-half, half]
        for off in (-half, 0.0, half):
            a = math.radians(heading_deg + off)
            d = options.view_near_m * np.array([math.sin(a), math.cos(a)]) - center[:2]
            angles.append(float(wrap_deg(math.degrees(math.atan2(d[0], d[1])) - heading_deg)))
        step, limit = options.heading_step_deg, options.max_view_off_axis_deg
        return (max(math.floor((min(angles) - options.view_margin_deg) / step) * step, -limit),
                min(math.ceil((max(angles) + options.view_margin_deg) / step) * step, limit))

    rng = np.random.default_rng(5)
    for trial in range(40):
        options = gsvloc.LocalizeOptions(view_near_m=float(rng.choice([3.0, 6.0, 10.0])),
                                         heading_step_deg=float(rng.choice([5.0, 10.0])))
        camera = gsvloc.Camera.from_fov(float(rng.uniform(30.0, 100.0)), 640, 480)
        heading = float(rng.integers(0, 36) * 10.0)
        centers = np.round(rng.normal(0.0, 12.0, (50, 3)), int(trial % 2))
        windows = view_windows(camera, centers, heading, options)
        assert [tuple(w) for w in windows] == [reference(camera, c, heading, options) for c in centers]
        assert view_window(camera, centers[0], heading, options) == tuple(windows[0])


def test_read_camera_from_a_dataset_or_a_json(tmp_path):
    (tmp_path / "dataset.json").write_text('{"camera": {"fx": 500.0, "fy": 501.0, "cx": 319.5, "cy": 239.5, '
                                           '"width": 640, "height": 480}}')
    assert read_camera(tmp_path).fy == 501.0
    (tmp_path / "cam.json").write_text('{"fx": 500, "fy": 500, "cx": 80, "cy": 60, "width": 160, "height": 120.5}')
    with pytest.raises(gsvloc.io.InputError, match=r"cam\.json, key height: expected an integer"):
        read_camera(tmp_path / "cam.json")


def test_cli_precompute_prints_throughput_and_cache_size(tmp_path, capsys):
    path = street_store(tmp_path, n=2)
    args = ["precompute", str(path), "--workers", "1", "--size", "160x120", "--hfov-deg", "60",
            "--heading-spread-deg", "0"]
    assert cli_main(args + ["--cache-limit-mb", "100"]) == 0
    out = capsys.readouterr().out
    with PanoramaStore(path) as store:
        views = sum(len(plan_views(p, CAMERA, plan={"heading_spread_deg": 0.0}).views) for p in store)
    assert f"2 computed ({views} views)" in out and "panoramas/s" in out and "entries per panorama" in out
    assert "limit 100 MB" in out
    assert cli_main(args) == 0 and "2 already done" in capsys.readouterr().out
    with PanoramaStore(path) as store:
        assert store.cache_limit_bytes == 100_000_000
    assert cli_main(args + ["--cache-limit-mb", "none", "-q"]) == 0
    with PanoramaStore(path) as store:
        assert store.cache_limit_bytes is None
    assert cli_main(["precompute", str(tmp_path / "missing.sqlite")]) == 2
    assert "no such panorama store" in capsys.readouterr().err
    assert cli_main(args + ["--camera", str(tmp_path)]) == 2
    assert "not both" in capsys.readouterr().err


# ----------------------------------------------------------------------------------- cache limit


def small_store(tmp_path: Path, n: int = 3) -> PanoramaStore:
    panoramas = [PanoramaRecord(f"q{i}", f"q{i}.jpg", ORIGIN[0] + 1e-4 * i, ORIGIN[1], 0.0, 0.0) for i in range(n)]
    store = PanoramaStore(tmp_path / "cache.sqlite")
    store.import_dataset(SimpleNamespace(path=tmp_path, panoramas=panoramas), verify_images=False)
    return store


def usage_is_exact(store: PanoramaStore) -> bool:
    """The bookkeeping kept by triggers against a scan of the blobs themselves."""
    db = store._db
    kept = db.execute("SELECT entries, bytes FROM cache_usage").fetchone()
    scanned = db.execute("SELECT count(*), coalesce(sum(length(data)), 0) FROM features").fetchone()
    rows = db.execute("SELECT count(*) FROM cache_entries").fetchone()[0]
    return tuple(kept) == tuple(scanned) and rows == scanned[0]


def test_the_cache_limit_evicts_the_least_recently_used_first(tmp_path):
    with small_store(tmp_path) as store:
        assert store.cache_limit_bytes == DEFAULT_CACHE_LIMIT_BYTES
        assert store.set_cache_limit(5000) == 0
        for i in range(5):
            store.put_cached("q0", f"k{i}", bytes(1000))
        assert store.cache_stats().bytes == 5000 and store.cache_evictions == 0  # at the limit, not over it
        assert store.get_cached("q0", "k0") == bytes(1000)  # k0 is now the most recently used
        store.put_cached("q1", "k5", bytes(1000))  # 6000 > 5000: evicted down to 90 % (4500), oldest use first
        assert store.cached_keys("q0") == ["k0", "k3", "k4"] and store.cached_keys("q1") == ["k5"]
        assert store.cache_evictions == 2 and usage_is_exact(store)
        stats = store.cache_stats()
        assert (stats.entries, stats.bytes, stats.panoramas, stats.largest_panorama_bytes) == (4, 4000, 2, 3000)
        assert stats.bytes_per_panorama == 2000.0 and stats.entries_per_panorama == 2.0
        assert stats.limit_bytes == 5000 and "4 entries" in str(stats) and "limit 0 MB" in str(stats)

        with PanoramaStore(store.path) as other:  # the limit is the file's: another connection keeps to it
            assert other.cache_limit_bytes == 5000
            assert other.get_cached("q0", "k3") is not None  # its reads count too, written when it closes
        store.put_cached("q2", "k6", bytes(1500))  # 5500 > 5000: k4 goes, the least recently used (k3 was read)
        assert store.cached_keys("q0") == ["k0", "k3"] and store.cached_keys("q1") == ["k5"]
        assert store.cache_stats().bytes == 4500 and usage_is_exact(store)
        store.replace_cached("q2", {"big": bytes(6000)}, drop=["k6"])  # larger than the limit: nothing stays
        assert store.cache_stats().entries == 0 and usage_is_exact(store)

        for i in range(3):
            store.put_cached("q0", f"k{i}", bytes(100))
        assert store.set_cache_limit(None) == 0 and store.cache_limit_bytes is None
        store.put_cached("q1", "huge", bytes(10_000))
        assert store.cache_stats().bytes == 10_300
        assert store.set_cache_limit(0) == 4 and store.cache_stats().entries == 0
        for bad in (-1, 1.5, True, "10"):
            with pytest.raises(ValueError, match="limit_bytes must be an integer >= 0 or None"):
                store.set_cache_limit(bad)


def test_cache_bookkeeping_follows_every_write(tmp_path):
    with small_store(tmp_path) as store:
        store.put_cached("q0", "a", bytes(10))
        store.put_cached("q0", "a", {"x": np.zeros(4)})  # replaced
        store.put_cached("q1", "b", encode_arrays({"y": np.ones(3)}))
        assert store.get_cached("q1", "b")["y"].tolist() == [1.0, 1.0, 1.0]
        store.replace_cached("q1", {"c": b"c"}, drop=["b", "absent"])
        assert store.cached_keys("q1") == ["c"] and usage_is_exact(store)
        # An older gsvloc writes with INSERT OR REPLACE, whose implicit delete fires no trigger.
        store._db.execute("INSERT OR REPLACE INTO features VALUES ((SELECT id FROM panoramas WHERE pano_id = 'q1'), "
                          "'c', 'bytes', ?)", (bytes(77),))
        assert usage_is_exact(store)
        store.set_heading("q0", 10.0)  # drops the panorama's views
        assert store.cached_keys("q0") == [] and usage_is_exact(store)
        store._db.execute("DELETE FROM panoramas WHERE pano_id = 'q1'")  # a cascade
        assert store.cache_stats().entries == 0 and usage_is_exact(store)
        with pytest.raises(ValueError, match="replace_cached: key must be a non-empty string"):
            store.replace_cached("q2", {"": b"x"})
        with pytest.raises(ValueError, match="are not an .npz"):
            store.put_cached("q2", "k", gsvloc.store.EncodedArrays(b"plain"))


def test_a_version_2_store_is_upgraded_with_its_cache_counted(tmp_path):
    with small_store(tmp_path) as store:
        store.put_cached("q0", "a", bytes(300))
        store.put_cached("q1", "b", bytes(200))
        path = store.path
    with sqlite3.connect(path) as conn:  # as version 2 wrote it: no bookkeeping
        for name in ("features_insert", "features_update", "features_delete"):
            conn.execute(f"DROP TRIGGER {name}")
        conn.execute("DROP TABLE cache_entries")
        conn.execute("DROP TABLE cache_usage")
        conn.execute("PRAGMA user_version = 2")
    with PanoramaStore(path) as store:
        stats = store.cache_stats()
        assert (stats.entries, stats.bytes, stats.panoramas) == (2, 500, 2) and usage_is_exact(store)
        store.put_cached("q2", "c", bytes(50))
        assert store.cache_stats().bytes == 550
    with sqlite3.connect(path) as conn:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION


def test_iter_panoramas_pages_through_the_store_in_pano_id_order(tmp_path):
    with small_store(tmp_path, n=11) as store:
        assert [p.pano_id for p in store.iter_panoramas(batch_size=3)] == [p.pano_id for p in store.all()]
        assert len(list(store.iter_panoramas(batch_size=11))) == 11
        with pytest.raises(ValueError, match="batch_size must be a positive integer"):
            next(store.iter_panoramas(batch_size=0))


# --------------------------------------------------------------------------- near() at city density


@pytest.fixture(scope="module")
def city(tmp_path_factory) -> SimpleNamespace:
    """20,000 panoramas (metadata only): streets every 250 m both ways over 5 km x 5 km, one every 10 m,
    positions jittered by 1 m."""
    root = tmp_path_factory.mktemp("city")
    rng = np.random.default_rng(2)
    along = np.arange(0.0, 5000.0, 10.0)
    lines = np.arange(0.0, 5000.0, 250.0)
    east = np.concatenate([np.tile(along, len(lines)), np.repeat(lines, len(along))])
    north = np.concatenate([np.repeat(lines, len(along)), np.tile(along, len(lines))])
    enu = np.column_stack((east, north, np.zeros_like(east))) + rng.normal(0.0, 1.0, (len(east), 3))
    lat, lon, _ = LocalFrame(*ORIGIN).to_geodetic(enu)
    panoramas = [PanoramaRecord(f"c{i:05d}", f"c{i:05d}.jpg", float(a), float(o), 0.0, 0.0)
                 for i, (a, o) in enumerate(zip(lat, lon))]
    path = root / "city.sqlite"
    with PanoramaStore(path) as store:
        store.import_dataset(SimpleNamespace(path=root, panoramas=panoramas), verify_images=False)
    return SimpleNamespace(path=path, enu=enu, pano_ids=np.array([p.pano_id for p in panoramas]),
                           ecef=np.stack(pymap3d.geodetic2ecef(lat, lon, np.zeros_like(lat), deg=True), -1))


@pytest.mark.parametrize("index", ["rtree", "kdtree"])
def test_near_on_20000_street_panoramas_equals_brute_force(city, index):
    rng = np.random.default_rng(3)
    # Queries near panoramas (where the results are) and anywhere, 150 of each.
    near = city.enu[rng.choice(len(city.enu), 150)] + rng.normal(0.0, 20.0, (150, 3))
    anywhere = np.column_stack((rng.uniform(-50.0, 5050.0, (150, 2)), np.zeros(150)))
    q_lat, q_lon, _ = LocalFrame(*ORIGIN).to_geodetic(np.concatenate((near, anywhere)))
    found = 0
    with PanoramaStore(city.path, index=index) as store:
        assert len(store) == 20_000
        for a, o in zip(q_lat, q_lon):
            query = np.array(pymap3d.geodetic2ecef(float(a), float(o), 0.0, deg=True))
            distance_m = np.linalg.norm(city.ecef - query, axis=1)
            inside = np.flatnonzero(distance_m <= 50.0)
            order = inside[np.lexsort((city.pano_ids[inside], np.round(distance_m[inside] / 1e-6)))][:4]
            got = store.near(float(a), float(o), radius_m=50.0, k=4)
            assert [p.pano_id for p in got] == city.pano_ids[order].tolist()
            np.testing.assert_allclose([p.distance_m for p in got], distance_m[order], atol=1e-6)
            found += len(got) == 4
    assert found > 100
