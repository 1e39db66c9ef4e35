"""Side-by-side benchmark of PanoramaStore.near against a NumPy brute force.

Builds a store of random panoramas spread uniformly over a city-sized square (default
100k over 30 km x 30 km around Taipei) with fake image paths (no image verification),
then times, over many random query points in the same square, the queries the
localizer makes:

  1. ``near(lat, lon, radius_m=50, k=8)``       (panoramas around a GNSS fix)
  2. ``near(lat, lon, radius_m=None, k=8)``     (k nearest, expanding search)

each answered by the store's R*Tree index, by its k-d tree fallback, and by a NumPy
brute force over the ECEF coordinates of all panoramas held in memory (what a user
would write instead, given the coordinates). Accuracy counter: the fraction of queries
whose result (pano ids, in order) equals the brute force's. The import time is that of
``import_dataset(..., verify_images=False)`` into a new file.

Usage: python bench/bench_store.py [--panoramas N] [--queries N] [--side-km KM] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pymap3d

from gsvloc.geo import LocalFrame
from gsvloc.store import PanoramaStore
from gsvloc.types import PanoramaRecord

ORIGIN = (25.0478, 121.5170)  # Taipei Main Station
TIE_RESOLUTION_M = 1e-6  # as PanoramaStore.near: closer distances are ties, ordered by pano_id


def ecef_ground(lat_deg, lon_deg) -> np.ndarray:
    lat = np.asarray(lat_deg, np.float64)
    return np.stack(pymap3d.geodetic2ecef(lat, np.asarray(lon_deg, np.float64), np.zeros_like(lat), deg=True), -1)


def brute_force(ecef: np.ndarray, pano_ids: np.ndarray, query: np.ndarray, radius_m: float | None, k: int
                ) -> list[str]:
    distance_m = np.sqrt(np.sum((ecef - query) ** 2, axis=1))
    candidates = np.flatnonzero(distance_m <= radius_m) if radius_m is not None else \
        np.argpartition(distance_m, min(k + 8, len(distance_m) - 1))[: k + 8]  # spare for ties at the k-th
    order = np.lexsort((pano_ids[candidates], np.round(distance_m[candidates] / TIE_RESOLUTION_M)))[:k]
    return pano_ids[candidates[order]].tolist()


def time_queries(fn, queries) -> tuple[float, list]:
    fn(*queries[0])  # warm-up (page cache, k-d tree build)
    times_ms, results = [], []
    for query in queries:
        start = time.perf_counter()
        results.append(fn(*query))
        times_ms.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times_ms), results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--panoramas", type=int, default=100_000, help="panoramas in the store (default 100000)")
    parser.add_argument("--queries", type=int, default=2000, help="random query points (default 2000)")
    parser.add_argument("--side-km", type=float, default=30.0, help="side of the square area, km (default 30)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    frame = LocalFrame(*ORIGIN)
    half_m = args.side_km * 500.0
    lat, lon, _ = frame.to_geodetic(rng.uniform(-half_m, half_m, (args.panoramas, 2)))
    panoramas = [PanoramaRecord(f"pano{i:06d}", f"pano{i:06d}.jpg", float(a), float(o), 10.0, float(h))
                 for i, (a, o, h) in enumerate(zip(lat, lon, rng.uniform(0, 360, args.panoramas)))]
    q_lat, q_lon, _ = frame.to_geodetic(rng.uniform(-half_m, half_m, (args.queries, 2)))
    queries = list(zip(q_lat.tolist(), q_lon.tolist()))
    pano_ids = np.array([p.pano_id for p in panoramas])
    ecef = ecef_ground(lat, lon)

    rows, record = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "store.sqlite"
        with PanoramaStore(path) as store:
            start = time.perf_counter()
            store.import_dataset(SimpleNamespace(path=Path(tmp), panoramas=panoramas), verify_images=False)
            import_s = time.perf_counter() - start
        size_mb = sum(f.stat().st_size for f in (path, Path(f"{path}-wal")) if f.exists()) / 1e6
        for label, radius_m, k in (("radius 50 m, k 8", 50.0, 8), ("k 8 nearest", None, 8)):
            median_ms, expected = time_queries(
                lambda a, o: brute_force(ecef, pano_ids, ecef_ground(a, o), radius_m, k), queries)
            sides = [("NumPy brute force (in memory)", median_ms, 1.0)]
            for index in ("rtree", "kdtree"):
                with PanoramaStore(path, index=index) as store:
                    median_ms, got = time_queries(
                        lambda a, o: [p.pano_id for p in store.near(a, o, radius_m=radius_m, k=k)], queries)
                agreement = float(np.mean([g == e for g, e in zip(got, expected)]))
                sides.insert(len(sides) - 1, (f"PanoramaStore.near, {index}", median_ms, agreement))
            mean_results = float(np.mean([len(e) for e in expected]))
            for method, median_ms, agreement in sides:
                rows.append((label, method, median_ms, agreement, mean_results))
                record.setdefault(label, {})[method] = {"median_ms": median_ms, "agreement": agreement,
                                                        "mean_results": mean_results}

    print(f"{args.panoramas} panoramas over {args.side_km:g} km x {args.side_km:g} km, {args.queries} random "
          f"queries; import {import_s:.2f} s ({args.panoramas / import_s:,.0f} panoramas/s), store {size_mb:.1f} MB\n")
    print("| query | method | median ms/query | agreement with brute force | mean results |")
    print("| --- | --- | ---: | ---: | ---: |")
    for label, method, median_ms, agreement, mean_results in rows:
        print(f"| {label} | {method} | {median_ms:.3f} | {agreement:.4f} | {mean_results:.2f} |")
    if args.json:
        args.json.write_text(json.dumps({"panoramas": args.panoramas, "queries": args.queries,
                                         "side_km": args.side_km, "import_s": import_s, "store_mb": size_mb,
                                         "results": record}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
