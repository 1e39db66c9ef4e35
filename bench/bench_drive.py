"""Whole-drive speed: localize_sequence with the frames read ahead (SequenceOptions.read_ahead_frames) and in turn.

Takes a dataset folder and its store (as `gsvloc demo` leaves them: DRIVE/ and panoramas.sqlite), or simulates a
drive and imports it into a store in a temporary folder. One run first fills the store's view cache, so that
every timed run is warm. Then it runs the drive under each read_ahead_frames value, --repeats times, the order
alternating, and prints the median wall time, the real-time factor (the drive's duration over the wall time) and
whether every run's live rows (frames.csv but the smoothed rows) equal the first's to the last bit.

    python bench/bench_drive.py [--drive DIR --store STORE] [--length-m 300] [--read-ahead 0,8] [--repeats 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import tempfile
import time
from pathlib import Path

import gsvloc
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def live_rows(result) -> list[tuple[str, ...]]:
    """Every row but the smoothed ones, each field as repr (floats to the last bit)."""
    return [tuple(map(repr, dataclasses.astuple(r))) for r in result.rows if r.source != "smoothed"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drive", type=Path, help="a dataset folder (default: simulate one)")
    parser.add_argument("--store", type=Path, help="its panorama store (default: import the drive into a new one)")
    parser.add_argument("--length-m", type=float, default=300.0, help="the simulated drive's length")
    parser.add_argument("--read-ahead", default="0,8", help="comma-separated read_ahead_frames values")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    values = [int(v) for v in args.read_ahead.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        drive = args.drive
        if drive is None:
            drive = Path(tmp) / "drive"
            options = SimulationOptions(seed=1, route=RouteOptions(length_m=args.length_m))
            simulate(drive, options, progress=False, photo_dir=SHARED_DATA if SHARED_DATA.exists() else None)
        dataset = gsvloc.Dataset.open(drive)
        store_path = args.store
        if store_path is None:
            store_path = Path(tmp) / "panoramas.sqlite"
            with gsvloc.PanoramaStore(store_path) as store:
                store.import_dataset(dataset)
        duration_s = float(dataset.frames[-1].t_s - dataset.frames[0].t_s)
        with gsvloc.PanoramaStore(store_path) as store:
            localize = lambda v: gsvloc.localize_sequence(dataset, {"read_ahead_frames": v}, panoramas=store)
            localize(max(values))  # fills the store's view cache
            walls: dict[int, list[float]] = {v: [] for v in values}
            first, same = None, {v: True for v in values}
            for k in range(args.repeats):
                for v in values if k % 2 == 0 else values[::-1]:
                    t = time.perf_counter()
                    rows = live_rows(localize(v))
                    walls[v].append(time.perf_counter() - t)
                    first = rows if first is None else first
                    same[v] &= rows == first
        print(f"{dataset.num_frames} frames, {duration_s:.1f} s of drive, {os.cpu_count()} CPUs, load average "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}, median of {args.repeats}\n")
        print("| read_ahead_frames | wall s | real time | same rows as the first run |")
        print("| ---: | ---: | ---: | --- |")
        for v in values:
            wall = statistics.median(walls[v])
            print(f"| {v} | {wall:.1f} | {duration_s / wall:.2f}x | {'yes' if same[v] else 'NO'} |")


if __name__ == "__main__":
    main()
