"""Throughput of gsvloc batch: local processes and Ray, 1 and 2 workers, against a plain loop over localize_sequence.

Simulates N drives (default 8 of 200 m: 2048x1024 panoramas every 10 m, 320x240 frames at 5 Hz, each drive about
its own origin 1 km from the others) once into a cache folder, imports their panoramas into one store, and then
localizes all of them (street view on every 5th frame, the defaults otherwise) five ways:

- sequential: ``localize_sequence`` on each drive in turn, in this process (the store opened read-only, as the
  workers open it, so that no run caches views for the next);
- ``localize_batch`` with ``engine="processes"``, 1 and 2 workers;
- ``localize_batch`` with ``engine="ray"``, 1 and 2 workers (a local Ray started by the batch, ``num_cpus=workers``).

Prints one table: wall time (engine start-up included), drives per minute, frames per second, the speed-up over the
sequential loop, the overhead of a 1-worker batch over it, the median time of a drive, and how many drives'
frames.csv equal the first run's byte for byte (as they should) and to 1e-9 (gsvloc.batch.compare_runs, which
names the cells that differ). The sequential loop runs first and last: the baseline is their mean, and
the two show how the machine's load drifted (the load average is printed beside each row too). A second table
runs each drive's first frame only, so that what each engine costs on top of the work (starting its workers or
Ray, handing over each drive) is most of the time.

    python bench/bench_batch.py [--drives 8] [--length-m 200] [--configs sequential,processes-2,...] [--json out.json]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import gsvloc
from gsvloc.batch import compare_runs, localize_batch
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions
from gsvloc.sim.world import PROCEDURAL
from gsvloc.store import PanoramaStore

CONFIGS = ("sequential", "processes-1", "processes-2", "ray-1", "ray-2", "sequential")
STARTUP = ("sequential", "processes-1", "processes-2", "ray-1", "ray-2")


def drive_options(k: int, length_m: float, pano_width: int, frame_size: tuple[int, int], rate_hz: float):
    return SimulationOptions(seed=100 + k, origin_lat_deg=25.0478 + 0.01 * k, pano_width=pano_width,
                             frame_width=frame_size[0], frame_height=frame_size[1], frame_rate_hz=rate_hz,
                             route=RouteOptions(length_m=length_m, num_stops=0))


def prepare(cache: Path, options: list[SimulationOptions]) -> tuple[list[Path], Path]:
    """The drives (simulated when missing) and a store of their panoramas, in a folder keyed by the options."""
    key = hashlib.sha1(repr(options).encode()).hexdigest()[:12]
    root = cache / key
    root.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, o in enumerate(options):
        path = root / f"drive{k:02d}"
        if not (path / "dataset.json").is_file():
            shutil.rmtree(path, ignore_errors=True)
            t = time.perf_counter()
            report = simulate(path, o, progress=False, photo_dir=PROCEDURAL)
            print(f"simulated {path.name}: {report.num_frames} frames, {report.num_panoramas} panoramas "
                  f"in {time.perf_counter() - t:.0f} s", flush=True)
        paths.append(path)
    store = root / "panoramas.sqlite"
    if not store.is_file():
        partial = root / "panoramas.sqlite.partial"
        for p in root.glob("panoramas.sqlite.partial*"):
            p.unlink()
        with PanoramaStore(partial) as s:
            for path in paths:
                s.import_dataset(gsvloc.Dataset.open(path))
        os.rename(partial, store)
    return paths, store


def run_sequential(paths: list[Path], store: Path, out: Path, options: dict) -> tuple[int, list[float]]:
    """The plain loop: frames run, and each drive's wall time."""
    frames, times = 0, []
    with PanoramaStore(store, read_only=True) as panoramas:
        for path in paths:
            t = time.perf_counter()
            result = gsvloc.localize_sequence(path, options, out_dir=out / path.name, panoramas=panoramas)
            times.append(time.perf_counter() - t)
            frames += result.summary["frames_processed"]
    return frames, times


def run_config(config: str, paths: list[Path], store: Path, out: Path, options: dict) -> dict:
    """One run of ``config`` ("sequential", "processes-N", "ray-N"): its wall time, frames and per-drive times."""
    load = os.getloadavg()[0]
    t = time.perf_counter()
    if config == "sequential":
        frames, times = run_sequential(paths, store, out, options)
        workers = 1
    else:
        engine, count = config.rsplit("-", 1)
        workers = int(count)
        report = localize_batch(paths, store, out, engine=engine, workers=workers, options=options)
        if not report.ok:
            raise SystemExit(f"{config}: {report.counts()}: " + "; ".join(
                f"{d.name} {d.reason}" for d in report.drives if d.status != "ok"))
        frames = report.throughput()["frames"]
        times = [d.timings["wall_s"] for d in report.drives]
    wall_s = time.perf_counter() - t
    return {"config": config, "workers": workers, "drives": len(paths), "frames": frames, "wall_s": wall_s,
            "drive_median_s": statistics.median(times), "drives_per_min": 60.0 * len(paths) / wall_s,
            "frames_per_s": frames / wall_s, "load_before": load, "load_after": os.getloadavg()[0]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=8, help="simulated drives (default 8)")
    parser.add_argument("--length-m", type=float, default=200.0, help="length of each drive, m (default 200)")
    parser.add_argument("--pano-size", type=int, default=2048, help="panorama width, px (default 2048)")
    parser.add_argument("--frame-size", default="320x240", help="phone frames WIDTHxHEIGHT (default 320x240)")
    parser.add_argument("--frame-rate-hz", type=float, default=5.0, help="phone frames per second (default 5)")
    parser.add_argument("--configs", default=",".join(CONFIGS),
                        help=f"which runs, in order (default {','.join(CONFIGS)})")
    parser.add_argument("--no-startup", action="store_true",
                        help="leave out the start-up runs (each drive's first frame only)")
    parser.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "gsvloc-bench-batch",
                        help="where the simulated drives and their store are kept between runs")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = parser.parse_args()
    width, height = (int(v) for v in args.frame_size.lower().split("x"))
    configs = [c for c in args.configs.split(",") if c]
    unknown = sorted(c for c in set(configs) if c != "sequential" and not re.fullmatch(r"(processes|ray)-[1-9]\d*", c))
    if unknown:
        parser.error(f"unknown configs {unknown}; choose from sequential, processes-N, ray-N")
    options = [drive_options(k, args.length_m, args.pano_size, (width, height), args.frame_rate_hz)
               for k in range(args.drives)]
    paths, store = prepare(args.cache, options)
    rows, startup = [], []
    with tempfile.TemporaryDirectory(prefix="gsvloc-bench-batch-") as tmp:
        reference: Path | None = None
        for index, config in enumerate(configs):
            out = Path(tmp) / f"{index}-{config}"
            row = run_config(config, paths, store, out, {})
            reference = reference or out
            row["identical_frames_csv"] = sum(
                (out / p.name / "frames.csv").read_bytes() == (reference / p.name / "frames.csv").read_bytes()
                for p in paths)
            row["agreeing_runs"] = sum(not compare_runs(out / p.name, reference / p.name) for p in paths)
            rows.append(row)
            print(f"{config}: {row['wall_s']:.1f} s, {row['drives_per_min']:.2f} drives/min, "
                  f"{row['frames_per_s']:.2f} frames/s, frames.csv identical {row['identical_frames_csv']}/"
                  f"{len(paths)}, agreeing {row['agreeing_runs']}/{len(paths)}", flush=True)
        # What an engine costs on top of the work: every drive opened, its first frame localized and its outputs
        # written, so that the start-up (processes, Ray) and the hand-over of each drive are most of the time.
        for index, config in enumerate(() if args.no_startup else STARTUP):
            startup.append(run_config(config, paths, store, Path(tmp) / f"startup-{index}-{config}",
                                      {"max_frames": 1}))
            print(f"start-up {config}: {startup[-1]['wall_s']:.1f} s", flush=True)
    # The baseline: the sequential runs' mean (list "sequential" first and last to see the load drift).
    sequential_s = [r["wall_s"] for r in rows if r["config"] == "sequential"]
    baseline = sum(sequential_s) / len(sequential_s) if sequential_s else None
    for row in rows:
        row["speedup"] = baseline / row["wall_s"] if baseline else None
        row["overhead_s"] = row["wall_s"] - baseline if baseline and row["workers"] == 1 else None
    frames_note = f"{rows[0]['frames']} frames" if rows else ""
    print(f"\n{len(paths)} drives of {args.length_m:.0f} m ({frames_note}; {args.pano_size} px panoramas, "
          f"{width}x{height} frames at {args.frame_rate_hz:g} Hz), {os.cpu_count()} CPUs\n")
    print("| run | workers | wall s | drives/min | frames/s | speed-up | overhead (1 worker) | median s per drive "
          "| identical frames.csv | agreeing to 1e-9 | load avg before, after |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        overhead = "" if r["overhead_s"] is None else \
            f"{r['overhead_s']:+.1f} s ({100 * r['overhead_s'] / baseline:+.1f} %)"
        speedup = "" if r["speedup"] is None else f"{r['speedup']:.2f}x"
        print(f"| {r['config']} | {r['workers']} | {r['wall_s']:.1f} | {r['drives_per_min']:.2f} | "
              f"{r['frames_per_s']:.2f} | {speedup} | {overhead} | {r['drive_median_s']:.1f} | "
              f"{r['identical_frames_csv']}/{r['drives']} | {r['agreeing_runs']}/{r['drives']} | "
              f"{r['load_before']:.1f}, {r['load_after']:.1f} |")
    if startup:
        first = startup[0]["wall_s"]
        print(f"\nstart-up: the same {len(paths)} drives, each only its first frame (open, localize, write)\n")
        print("| run | workers | wall s | over the sequential loop |")
        print("| --- | --- | --- | --- |")
        for r in startup:
            print(f"| {r['config']} | {r['workers']} | {r['wall_s']:.1f} | {r['wall_s'] - first:+.1f} s |")
    if args.json is not None:
        args.json.write_text(json.dumps({"drives": len(paths), "length_m": args.length_m, "baseline_s": baseline,
                                         "rows": rows, "startup": startup}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
