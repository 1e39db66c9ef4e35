"""gsvloc.store.precompute: its throughput, and localize_frame cold against a precomputed store.

Simulates the drive of bench_localize.py (640x480 frames at 1 Hz, 4096x2048 panoramas
every 10 m) and imports its panoramas into fresh stores. Then:

1. precompute: ``gsvloc.store.precompute`` of a fresh store with 1 and with 2 workers,
   one store each (panoramas/s, views/s, cache bytes per panorama, the plan's coverage);
2. N frames, each localized twice with the same prior and options (localize_frame's
   defaults, 4 nearest panoramas): cold, against a store whose view cache is empty (the
   views the frame before cached there are deleted between frames), so that the frame
   renders its views and extracts their features; and precomputed, against the store
   of the last precompute, where a view the plan lacks is rendered and deleted again
   after the frame, so that every frame finds only what the precompute wrote. The
   views kept in memory are forgotten before each call. The two runs alternate frame
   by frame (which goes first alternates too), so that their ratio is measured under
   the same load on a shared machine.

Prints a Markdown table of the median milliseconds per stage of both runs and their
ratio, with the views found in the store's cache (``gsvloc.localize.view_counts()``)
and the median position error of each run; the median per-frame saving; the frames
that found every view in the cache; why the views not found were missing (a view
heading or a window the panorama's plan lacks); whether the positions of the two runs
agree; then a table of the precompute runs, with the load average at each step.

On a loaded machine OpenMP's default threads (``--threads 0``) make the stages after
the views vary from frame to frame by a factor of 10; ``--threads 1`` keeps them steady.

    python bench/bench_precompute.py [--frames N] [--threads T] [--workers 1 2] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

import gsvloc
from bench_localize import SHARED_DATA, STAGES, frame_priors, position_error_m, simulate_drive, stage_cells
from gsvloc.localize import LocalizeOptions, frame_view_keys, view_counts
from gsvloc.store import PanoramaStore
from gsvloc.store.precompute import precompute

FRAME_STAGES = ("panoramas", *STAGES)
HEADING_PART = re.compile(r"^h-?[0-9]")  # a view key's heading part (gsvloc.localize.views._view_key)


def fresh_store(path: Path, ds) -> Path:
    """A new store at ``path`` holding the drive's panoramas (metadata and image paths), its cache empty."""
    with PanoramaStore(path) as store:
        store.import_dataset(ds)
    return path


def drop_cached(store: PanoramaStore, keep: dict[str, set[str]]) -> int:
    """Delete every cache entry of ``store`` whose key is not in ``keep[pano_id]``; returns how many."""
    dropped = 0
    for pano in store.all():
        extra = set(store.cached_keys(pano.pano_id)) - keep.get(pano.pano_id, set())
        if extra:
            dropped += store.replace_cached(pano.pano_id, {}, extra)
    return dropped


class Run:
    """Frames localized against one store whose cache holds, at each frame, only the keys of ``keep``."""

    def __init__(self, name: str, store: PanoramaStore, keep: dict[str, set[str]]) -> None:
        self.name, self.store, self.keep = name, store, keep
        self.timings_ms: dict[str, list[float]] = {s: [] for s in FRAME_STAGES}
        self.errors_m: list[float] = []
        self.positions_enu_m: list[list[float] | None] = []
        self.statuses: list[str] = []
        self.views = {"lookups": 0, "in_cache": 0, "store": 0, "rendered": 0, "memory": 0}
        self.found_per_frame: list[int] = []  # views read from the store's cache
        self.rendered_per_frame: list[int] = []
        # views looked up and not in the cache, by why (a heading or a window the plan lacks) and by the
        # panorama's rank (0: nearest the prior)
        self.misses: Counter[str] = Counter()
        self.planned_headings = {p: {part for key in keys for part in key.split("/") if HEADING_PART.match(part)}
                                 for p, keys in keep.items()}
        drop_cached(store, keep)

    def localize(self, ds, i: int, truth_enu: np.ndarray, prior, options: dict) -> None:
        gsvloc.clear_view_cache()
        lookups = frame_view_keys(self.store, ds.camera, prior, LocalizeOptions.from_dict(options))
        self.views["lookups"] += len(lookups)
        for rank, (p, k) in enumerate(lookups):
            if self.store.has_cached(p, k):
                self.views["in_cache"] += 1
            elif self.keep:
                heading = next(part for part in k.split("/") if HEADING_PART.match(part))
                self.misses[f"{'window' if heading in self.planned_headings.get(p, ()) else 'heading'} {rank}"] += 1
        before = view_counts()
        r = gsvloc.localize_frame(ds.frame_image(i), self.store, ds.camera, prior, options)
        after = view_counts()
        for name in ("store", "rendered", "memory"):
            self.views[name] += after[name] - before[name]
        self.found_per_frame.append(after["store"] - before["store"])
        self.rendered_per_frame.append(after["rendered"] - before["rendered"])
        drop_cached(self.store, self.keep)
        for s in FRAME_STAGES:
            self.timings_ms[s].append(r.timings_ms[s])
        error = position_error_m(ds, truth_enu, r)
        if error is not None:
            self.errors_m.append(error)
        self.positions_enu_m.append(ds.enu_origin.to_enu(r.lat_deg, r.lon_deg, r.alt_m).tolist() if r.ok else None)
        self.statuses.append(r.status)

    def record(self) -> dict:
        return {"ok": len(self.errors_m), "timings_ms": self.timings_ms, "errors_m": self.errors_m,
                "positions_enu_m": self.positions_enu_m, "statuses": self.statuses, "views": self.views,
                "found_per_frame": self.found_per_frame,
                "rendered_per_frame": self.rendered_per_frame, "misses": dict(sorted(self.misses.items()))}


def precompute_run(path: Path, ds, options: dict, workers: int) -> dict:
    """``precompute`` of the store at ``path`` with ``workers`` processes, as numbers."""
    report = precompute(path, ds.camera, options, workers=workers, progress=False)
    assert report.cache is not None and not report.failed, report
    return {"workers": workers, "panoramas": report.panoramas, "computed": report.computed, "views": report.views,
            "elapsed_s": report.elapsed_s, "panoramas_per_s": report.panoramas_per_s,
            "views_per_s": report.views / report.elapsed_s if report.elapsed_s > 0 else 0.0,
            "views_per_panorama": report.views / max(report.computed, 1),
            "bytes_per_panorama": report.cache.bytes_per_panorama,
            "bytes_per_view": report.cache.bytes / max(report.cache.entries, 1),
            "coverage": report.coverage, "load_average": os.getloadavg()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24, help="frames to localize")
    parser.add_argument("--threads", type=int, default=0, help="localize_frame's threads (0: OpenMP's default)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="precompute workers, one run each")
    parser.add_argument("--shared", type=Path, default=SHARED_DATA,
                        help="folder of the real photographs used for the simulator's textures")
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    args = parser.parse_args()
    options = {"num_threads": args.threads}  # localize_frame's defaults otherwise; precompute plans for them
    record: dict = {"load_average_start": os.getloadavg(), "cpus": os.cpu_count(), "threads": args.threads}
    with tempfile.TemporaryDirectory() as tmp:
        ds = simulate_drive(Path(tmp) / "drive", args.shared)
        frames = list(range(min(args.frames, ds.num_frames)))
        height, width = ds.panorama_image(0).shape[:2]
        record.update(frames=len(frames), panoramas=len(ds.panoramas), panorama_size=[width, height])

        runs = [precompute_run(fresh_store(Path(tmp) / f"precomputed-{w}.sqlite", ds), ds, options, w)
                for w in args.workers]
        keys = [_keys(Path(tmp) / f"precomputed-{w}.sqlite") for w in args.workers]
        same = all(k == keys[-1] for k in keys)
        record["load_average_localize_start"] = os.getloadavg()
        with PanoramaStore(fresh_store(Path(tmp) / "cold.sqlite", ds)) as cold_store, \
                PanoramaStore(Path(tmp) / f"precomputed-{args.workers[-1]}.sqlite") as precomputed_store:
            pair = [Run("cold", cold_store, {}), Run("precomputed", precomputed_store, keys[-1])]
            for n, (i, (e, prior)) in enumerate(zip(frames, frame_priors(ds, frames))):
                for run in (pair if n % 2 == 0 else pair[::-1]):
                    run.localize(ds, i, e, prior, options)
        cold, warm = (run.record() for run in pair)
        record.update(cold=cold, precomputed=warm, precompute=runs, same_keys_for_all_workers=same,
                      load_average_end=os.getloadavg())

    differ = [(i, c, w) for i, c, w in zip(frames, cold["positions_enu_m"], warm["positions_enu_m"])
              if (c is None) != (w is None) or (c is not None and np.linalg.norm(np.subtract(c, w)) > 1e-6)]
    record["frames_that_differ"] = [{"frame": i, "cold": c, "precomputed": w} for i, c, w in differ]

    print(f"{len(frames)} frames {ds.camera.width}x{ds.camera.height}, {len(ds.panoramas)} panoramas of "
          f"{width}x{height} (4 per frame), localize_frame's defaults, threads={args.threads or 'default'}; "
          f"load average "
          f"{_load(record['load_average_localize_start'])} before the frames, {_load(record['load_average_end'])} "
          f"after\n")
    print("| store | ok | views found in cache | " + " | ".join(f"{s} ms" for s in FRAME_STAGES)
          + " | median error m |")
    print("|---|---|---|" + "---:|" * len(FRAME_STAGES) + "---:|")
    for name, run in (("cold", cold), ("precomputed", warm)):
        v = run["views"]
        error = f"{np.median(run['errors_m']):.3f}" if run["errors_m"] else "-"
        print(f"| {name} | {run['ok']}/{len(frames)} | {v['store']}/{v['store'] + v['rendered']} | "
              f"{stage_cells(run['timings_ms'])} | {error} |")
    ratios = {s: float(np.median(cold["timings_ms"][s]) / max(np.median(warm["timings_ms"][s]), 1e-9))
              for s in FRAME_STAGES}
    record["cold_over_precomputed"] = ratios
    if args.json:
        args.json.write_text(json.dumps(record, indent=2) + "\n")
    print("| cold / precomputed | | | " + " | ".join(f"{ratios[s]:.2f}" for s in FRAME_STAGES) + " | |")
    saved = {s: float(np.median(np.subtract(cold["timings_ms"][s], warm["timings_ms"][s]))) for s in FRAME_STAGES}
    record["median_saving_ms"] = saved
    print(f"\nMedian of the per-frame differences cold - precomputed: views {saved['views']:.0f} ms, total "
          f"{saved['total']:.0f} ms.")
    full = [n for n, (found, rendered) in enumerate(zip(warm["found_per_frame"], warm["rendered_per_frame"]))
            if found and not rendered]
    if full:
        print(f"{len(full)} frames found every view in the cache: their median views stage is "
              f"{np.median([warm['timings_ms']['views'][n] for n in full]):.0f} ms precomputed, "
              f"{np.median([cold['timings_ms']['views'][n] for n in full]):.0f} ms cold; total "
              f"{np.median([warm['timings_ms']['total'][n] for n in full]):.0f} ms against "
              f"{np.median([cold['timings_ms']['total'][n] for n in full]):.0f} ms.")
    v = warm["views"]
    misses = Counter(key.split()[0] for key, n in warm["misses"].items() for _ in range(n))
    by_rank = Counter(key.split()[1] for key, n in warm["misses"].items() for _ in range(n))
    print(f"Precomputed: {v['in_cache']} of the {v['lookups']} views that frame_view_keys says the frames look up "
          f"were in the cache; {v['store']} were read from it, {v['rendered']} rendered, {v['memory']} from memory. "
          f"Of those not in the cache, {misses['heading']} were at a view heading the panorama's plan lacks and "
          f"{misses['window']} at a planned heading with a window it lacks; by the panorama's rank from the prior "
          f"(0: nearest): " + ", ".join(f"{rank}: {by_rank[rank]}" for rank in sorted(by_rank)) + ".")
    print("Position errors: " + ("the same in both runs (every frame within 1e-6 m)." if not differ else
                                 f"{len(differ)} frames differ: " + ", ".join(
                                     f"{i} ({_diff(c, w)})" for i, c, w in differ[:8])))

    print("\n| precompute workers | panoramas | views | s | panoramas/s | views/s | views per panorama | "
          "MB per panorama | MB per view | plan coverage | load average |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in runs:
        print(f"| {r['workers']} | {r['computed']} | {r['views']} | {r['elapsed_s']:.1f} | {r['panoramas_per_s']:.3f} "
              f"| {r['views_per_s']:.2f} | {r['views_per_panorama']:.1f} | {r['bytes_per_panorama'] / 1e6:.2f} | "
              f"{r['bytes_per_view'] / 1e6:.2f} | {100 * r['coverage']:.0f} % | {_load(r['load_average'])} |")
    if not same:
        print("\nthe precomputes with different worker counts wrote different keys")


def _keys(path: Path) -> dict[str, set[str]]:
    with PanoramaStore(path) as store:
        return {p.pano_id: set(store.cached_keys(p.pano_id)) for p in store}


def _load(values) -> str:
    return " ".join(f"{v:.2f}" for v in values)


def _diff(cold, warm) -> str:
    if cold is None or warm is None:
        return f"cold {'failed' if cold is None else 'ok'}, precomputed {'failed' if warm is None else 'ok'}"
    return f"{np.linalg.norm(np.subtract(cold, warm)):.3g} m apart"


if __name__ == "__main__":
    main()
