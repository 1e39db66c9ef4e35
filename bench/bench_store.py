"""The panorama store at city scale: import, near() beside a NumPy brute force, and a small precompute.

Builds a synthetic city: streets every S metres both ways over a square of --side-km (30 km
by default; S follows from --count), a panorama every 10 m along each street, positions
jittered by 1 m, headings along the street (either way, as capture cars drive) with 2 deg
of noise. Metadata only: ``import_dataset(..., verify_images=False)`` into a new file. Then:

1. import: time, panoramas/s, file size, peak memory (``resource.getrusage``);
2. opening the store (``PanoramaStore(path)``, which checks the file and its index);
3. ``near(lat, lon, radius_m=50, k=4)`` at random points of the streets (a GNSS fix, 5 m
   off the street's line), warm (each index answers every query once before it is timed):
   median and 99th percentile per query, by the store's R*Tree, by its k-d tree, and by a
   NumPy brute force over the ECEF points of all panoramas in memory (what a user would
   write instead); accuracy counter: the share of queries whose result (pano ids, in order)
   equals the brute force's;
4. a small precompute (``--precompute N`` panoramas along one street, given synthetic
   textured 2048x1024 images): panoramas/s and cache bytes per panorama for the default
   phone camera (640x480, 60 deg), and the share of the views that frames driving that
   street look up that were precomputed (the "hit rate"; priors 3 m off, heading 2 deg
   off), for the default plan and for wider ones (from their keys, without rendering).

Usage: python bench/bench_store.py [--count N] [--queries N] [--side-km KM] [--precompute N]
                                   [--workers N] [--dir DIR] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pymap3d

from gsvloc.geo import LocalFrame
from gsvloc.localize import Panorama, Prior, frame_view_keys
from gsvloc.store import PanoramaStore
from gsvloc.store.precompute import DEFAULT_CAMERA, plan_views, precompute
from gsvloc.types import PanoramaRecord

ORIGIN = (25.0478, 121.5170)  # Taipei Main Station
SPACING_M = 10.0  # between panoramas along a street
TIE_RESOLUTION_M = 1e-6  # as PanoramaStore.near: closer distances are ties, ordered by pano_id
PLANS = {  # the plans whose hit rate is reported (the first, the default, is the one rendered)
    "default": {},
    "no heading spread": {"heading_spread_deg": 0.0},
    "no heading spread, frames on the panoramas' line only": {"heading_spread_deg": 0.0, "across_m": (0.0,),
                                                              "min_share": 0.2},
    "heading spread 5 deg": {"heading_spread_deg": 5.0},
    "frames up to 30 m along": {"along_m": 30.0},
}
DRIVE_GNSS_SIGMA_M = 3.0  # the priors of the frames whose lookups are counted: position and heading errors
DRIVE_HEADING_SIGMA_DEG = 2.0


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kilobytes on Linux


def ecef_ground(lat_deg, lon_deg) -> np.ndarray:
    lat = np.asarray(lat_deg, np.float64)
    return np.stack(pymap3d.geodetic2ecef(lat, np.asarray(lon_deg, np.float64), np.zeros_like(lat), deg=True), -1)


def city(count: int, side_km: float, rng: np.random.Generator) -> SimpleNamespace:
    """``count`` panoramas every 10 m along a grid of streets over a square of ``side_km``."""
    side_m = side_km * 1000.0
    per_street = int(side_m // SPACING_M)
    streets = int(math.ceil(count / per_street))  # both directions together
    street_spacing_m = side_m / math.ceil(streets / 2)
    along = np.arange(per_street) * SPACING_M - side_m / 2
    lines = np.arange(math.ceil(streets / 2)) * street_spacing_m - side_m / 2 + street_spacing_m / 2
    east = np.concatenate([np.tile(along, len(lines)), np.repeat(lines, per_street)])[:count]
    north = np.concatenate([np.repeat(lines, per_street), np.tile(along, len(lines))])[:count]
    street_heading = np.where(np.arange(count) < len(lines) * per_street, 90.0, 0.0)  # east-west, then north-south
    enu = np.column_stack((east, north)) + rng.normal(0.0, 1.0, (count, 2))
    heading = (street_heading + 180.0 * rng.integers(0, 2, count) + rng.normal(0.0, 2.0, count)) % 360.0
    lat, lon, _ = LocalFrame(*ORIGIN).to_geodetic(np.column_stack((enu, np.zeros(count))))
    return SimpleNamespace(enu=enu, lat=lat, lon=lon, heading=heading, street_heading=street_heading,
                           street_spacing_m=street_spacing_m, pano_ids=np.array([f"pano{i:07d}" for i in range(count)]))


def brute_force(ecef: np.ndarray, pano_ids: np.ndarray, query: np.ndarray, radius_m: float, k: int) -> list[str]:
    distance_m = np.sqrt(np.sum((ecef - query) ** 2, axis=1))
    candidates = np.flatnonzero(distance_m <= radius_m)
    order = np.lexsort((pano_ids[candidates], np.round(distance_m[candidates] / TIE_RESOLUTION_M)))[:k]
    return pano_ids[candidates[order]].tolist()


def time_queries(fn, queries) -> tuple[float, float, float, list]:
    """(median ms, 99th percentile ms, 99th percentile of the thread's CPU time ms, results) of ``fn`` over
    ``queries``, after a warm pass over all of them. On a loaded machine the wall-clock tail holds the
    waits for a CPU; the CPU time does not."""
    for query in queries:
        fn(*query)
    times_ms, cpu_ms, results = [], [], []
    for query in queries:
        start, start_cpu = time.perf_counter(), time.thread_time()
        results.append(fn(*query))
        times_ms.append((time.perf_counter() - start) * 1e3)
        cpu_ms.append((time.thread_time() - start_cpu) * 1e3)
    return statistics.median(times_ms), float(np.percentile(times_ms, 99)), float(np.percentile(cpu_ms, 99)), results


def textured_panorama(rng: np.random.Generator, width: int = 2048) -> np.ndarray:
    """An equirectangular image with structure at several scales, for SIFT to find features in."""
    height = width // 2
    image = np.zeros((height, width, 3), np.float32)
    for cells, weight in ((16, 0.5), (64, 0.3), (256, 0.2)):
        coarse = rng.uniform(0, 255, (cells // 2, cells, 3)).astype(np.float32)
        image += weight * cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(image, 0, 255).astype(np.uint8)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1_000_000, help="panoramas in the store (default 1000000)")
    parser.add_argument("--queries", type=int, default=2000, help="random near() queries (default 2000)")
    parser.add_argument("--brute-force-queries", type=int, default=200,
                        help="of those, compared with (and timed against) the brute force (default 200)")
    parser.add_argument("--side-km", type=float, default=30.0, help="side of the square city, km (default 30)")
    parser.add_argument("--precompute", type=int, default=16, help="panoramas precomputed (default 16; 0: none)")
    parser.add_argument("--workers", type=int, default=None, help="precompute workers (default: the CPU count)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dir", type=Path, help="folder for the store and images (default: a temporary one)")
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    c = city(args.count, args.side_km, rng)
    tmp = Path(tempfile.mkdtemp(prefix="bench_store_", dir=args.dir))
    record: dict = {"count": args.count, "side_km": args.side_km, "street_spacing_m": c.street_spacing_m}
    try:
        path = tmp / "city.sqlite"
        panoramas = [PanoramaRecord(p, f"{p}.jpg", float(a), float(o), 10.0, float(h))
                     for p, a, o, h in zip(c.pano_ids, c.lat, c.lon, c.heading)]
        with PanoramaStore(path) as store:
            start = time.perf_counter()
            store.import_dataset(SimpleNamespace(path=tmp, panoramas=panoramas), verify_images=False)
            record["import_s"] = time.perf_counter() - start
        del panoramas
        record["import_peak_rss_mb"] = peak_rss_mb()
        record["file_mb"] = sum(f.stat().st_size for f in (path, Path(f"{path}-wal")) if f.exists()) / 1e6
        start = time.perf_counter()
        PanoramaStore(path).close()
        record["open_s"] = time.perf_counter() - start
        start = time.perf_counter()
        PanoramaStore(path, check=False).close()
        record["open_unchecked_s"] = time.perf_counter() - start

        # Queries: a point of a random street, 5 m off its line (a GNSS fix).
        picks = rng.integers(0, args.count, args.queries)
        q_enu = c.enu[picks] + rng.uniform(-SPACING_M / 2, SPACING_M / 2, (args.queries, 1)) * np.where(
            c.street_heading[picks, None] == 90.0, [[1.0, 0.0]], [[0.0, 1.0]]) + rng.normal(0.0, 5.0, (args.queries, 2))
        q_lat, q_lon, _ = LocalFrame(*ORIGIN).to_geodetic(np.column_stack((q_enu, np.zeros(args.queries))))
        queries = list(zip(q_lat.tolist(), q_lon.tolist()))
        ecef = ecef_ground(c.lat, c.lon)
        subset = queries[:args.brute_force_queries]
        bf_median, bf_p99, bf_cpu_p99, expected = time_queries(
            lambda a, o: brute_force(ecef, c.pano_ids, ecef_ground(a, o), 50.0, 4), subset)
        rows = []
        for index in ("rtree", "kdtree"):
            with PanoramaStore(path, index=index) as store:
                median_ms, p99_ms, cpu_p99_ms, got = time_queries(
                    lambda a, o: [p.pano_id for p in store.near(a, o, radius_m=50.0, k=4)], queries)
            agreement = float(np.mean([g == e for g, e in zip(got, expected)]))
            rows.append((f"PanoramaStore.near, {index}", median_ms, p99_ms, cpu_p99_ms, agreement,
                         float(np.mean([len(g) for g in got]))))
        rows.append(("NumPy brute force (in memory)", bf_median, bf_p99, bf_cpu_p99, 1.0,
                     float(np.mean([len(e) for e in expected]))))
        record["near"] = {name: {"median_ms": m, "p99_ms": p, "cpu_p99_ms": cp, "agreement": a, "mean_results": n}
                          for name, m, p, cp, a, n in rows}
        record["near_peak_rss_mb"] = peak_rss_mb()

        if args.precompute > 0:
            record.update(run_precompute(path, tmp, c, args, rng))
        record["plans"] = plan_hit_rates(rng)
        record["peak_rss_mb"] = peak_rss_mb()
        record["load_average"] = os.getloadavg()[0]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    print(f"{args.count} panoramas every {SPACING_M:g} m along streets every {c.street_spacing_m:.0f} m over "
          f"{args.side_km:g} km x {args.side_km:g} km (load average {record['load_average']:.1f} on "
          f"{os.cpu_count()} CPUs)\n")
    print("| store | value |\n| --- | ---: |")
    print(f"| import (metadata, verify_images=False) | {record['import_s']:.1f} s "
          f"({args.count / record['import_s']:,.0f} panoramas/s) |")
    print(f"| file size | {record['file_mb']:.0f} MB ({record['file_mb'] * 1e6 / args.count:.0f} bytes per panorama) |")
    print(f"| open with checks / without | {record['open_s']:.2f} s / {record['open_unchecked_s'] * 1e3:.1f} ms |")
    print(f"| peak memory (max RSS): import / all | {record['import_peak_rss_mb']:,.0f} MB / "
          f"{record['peak_rss_mb']:,.0f} MB |\n")
    print(f"near(lat, lon, radius_m=50, k=4), {args.queries} random points of the streets (brute force: the first "
          f"{len(subset)}), warm\n")
    print("| method | median ms | p99 ms | p99 CPU ms | agreement with brute force | mean results |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name, median_ms, p99_ms, cpu_p99_ms, agreement, mean_results in rows:
        print(f"| {name} | {median_ms:.3f} | {p99_ms:.3f} | {cpu_p99_ms:.3f} | {agreement:.4f} | {mean_results:.2f} |")
    if args.precompute > 0:
        p = record["precompute"]
        print(f"\nprecompute of {p['panoramas']} panoramas (2048x1024, camera 640x480 at 60 deg), {p['workers']} "
              f"worker(s): {p['elapsed_s']:.1f} s, {p['panoramas_per_s']:.2f} panoramas/s, {p['views']} views; "
              f"cache {p['bytes_per_panorama'] / 1e6:.2f} MB per panorama ({p['entries_per_panorama']:.1f} views); "
              f"file {p['file_mb_after']:.0f} MB after; {100 * p['cache_hit_rate']:.1f} % of the {p['lookups']} "
              f"views that frames driving that street looked up were in the cache\n")
    lookups = next(iter(record["plans"].values()))["lookups"]
    print(f"plans: streets at 12 directions, frames driving them both ways ({lookups} lookups; priors "
          f"{DRIVE_GNSS_SIGMA_M:g} m and {DRIVE_HEADING_SIGMA_DEG:g} deg off)\n")
    print("| plan | views per panorama | hit rate |")
    print("| --- | ---: | ---: |")
    for name, plan in record["plans"].items():
        print(f"| {name} | {plan['views_per_panorama']:.1f} | {100 * plan['hit_rate']:.1f} % |")
    if args.json:
        args.json.write_text(json.dumps(record, indent=2) + "\n")
    return 0


def run_precompute(path: Path, tmp: Path, c: SimpleNamespace, args, rng: np.random.Generator) -> dict:
    """Images for ``args.precompute`` consecutive panoramas of the first street, their precompute, and the
    hit rates of the plans for frames driving that street."""
    n = args.precompute
    ids = c.pano_ids[:n]  # the first street runs east-west
    image_dir = tmp / "images"
    image_dir.mkdir()
    records = []
    for i, pano_id in enumerate(ids):
        assert cv2.imwrite(str(image_dir / f"{pano_id}.jpg"), textured_panorama(rng), [cv2.IMWRITE_JPEG_QUALITY, 90])
        records.append(PanoramaRecord(pano_id, f"{pano_id}.jpg", float(c.lat[i]), float(c.lon[i]), 10.0,
                                      float(c.heading[i])))
    with PanoramaStore(path, check=False) as store:
        store.import_dataset(SimpleNamespace(path=tmp, panoramas=records,
                                             panorama_path=lambda i: image_dir / records[i].file))
    report = precompute(path, DEFAULT_CAMERA, workers=args.workers, progress=False, pano_ids=list(ids))
    assert report.cache is not None and not report.failed, report
    out = {"precompute": {"panoramas": report.computed, "views": report.views, "workers": report.workers,
                          "elapsed_s": report.elapsed_s, "panoramas_per_s": report.panoramas_per_s,
                          "bytes_per_panorama": report.cache.bytes_per_panorama,
                          "entries_per_panorama": report.cache.entries_per_panorama,
                          "file_mb_after": path.stat().st_size / 1e6}}

    # Frames driving the middle of that street both ways: what they look up in the store.
    frame = LocalFrame(*ORIGIN)
    wanted = set(ids)
    with PanoramaStore(path, check=False) as store:
        lookups = [(p, k) for p, k in drive_lookups(store, frame, c.enu[2:n - 2], 90.0, rng) if p in wanted]
        out["precompute"]["lookups"] = len(lookups)
        out["precompute"]["cache_hit_rate"] = sum(store.has_cached(p, k) for p, k in lookups) / max(len(lookups), 1)
        planned = {p: {v.key for v in plan_views(store.get(p), DEFAULT_CAMERA).views} for p in ids}
    assert out["precompute"]["cache_hit_rate"] == sum(k in planned[p] for p, k in lookups) / max(len(lookups), 1)
    return out


def drive_lookups(panoramas, frame: LocalFrame, street_enu: np.ndarray, street_heading_deg: float,
                  rng: np.random.Generator) -> list[tuple[str, str]]:
    """The (pano_id, key) that localize_frame looks up for frames every metre along a street (both ways)
    whose priors are DRIVE_GNSS_SIGMA_M and DRIVE_HEADING_SIGMA_DEG off."""
    start, end = street_enu[0], street_enu[-1]
    length = float(np.hypot(*(end - start)))
    lookups: list[tuple[str, str]] = []
    for s in np.arange(0.0, length, 1.0):
        for heading in (street_heading_deg, street_heading_deg + 180.0):
            east, north = start + (end - start) * s / length + rng.normal(0.0, DRIVE_GNSS_SIGMA_M, 2)
            lat, lon, _ = frame.to_geodetic(np.array([east, north, 0.0]))
            prior = Prior(float(lat), float(lon), heading + float(rng.normal(0.0, DRIVE_HEADING_SIGMA_DEG)), 3.0, 2.0)
            lookups += frame_view_keys(panoramas, DEFAULT_CAMERA, prior)
    return lookups


def plan_hit_rates(rng: np.random.Generator, num_directions: int = 12) -> dict:
    """Views per panorama and hit rate of each plan of PLANS, in memory: streets of 40 panoramas (every
    10 m, 1 m jitter, headings either way with 2 deg of noise) at ``num_directions`` directions spread over
    90 deg, frames driving the middle 300 m of each both ways."""
    frame = LocalFrame(*ORIGIN)
    streets = []
    for direction in np.arange(num_directions) * 90.0 / num_directions:
        a = math.radians(direction)
        s = np.arange(40) * SPACING_M
        enu = np.column_stack((s * math.sin(a), s * math.cos(a))) + rng.normal(0.0, 1.0, (40, 2))
        heading = (direction + 180.0 * rng.integers(0, 2, 40) + rng.normal(0.0, 2.0, 40)) % 360.0
        lat, lon, _ = frame.to_geodetic(np.column_stack((enu, np.zeros(40))))
        panoramas = [Panorama(f"s{direction:.1f}-{i}", float(a_), float(o), float(h), image_path=Path("none.jpg"))
                     for i, (a_, o, h) in enumerate(zip(lat, lon, heading))]
        streets.append((panoramas, drive_lookups(panoramas, frame, enu[5:35], float(direction), rng)))
    rates = {}
    for name, plan in PLANS.items():
        views = hits = looked = 0
        for panoramas, lookups in streets:
            planned = {p.pano_id: {v.key for v in plan_views(p, DEFAULT_CAMERA, plan=plan).views} for p in panoramas}
            views += sum(len(v) for v in planned.values())
            hits += sum(k in planned[p] for p, k in lookups)
            looked += len(lookups)
        rates[name] = {"views_per_panorama": views / (40 * len(streets)), "hit_rate": hits / looked,
                       "lookups": looked}
    return rates


if __name__ == "__main__":
    raise SystemExit(main())
