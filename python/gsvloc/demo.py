"""The whole system in one call: simulate a drive, import its panoramas, localize it, evaluate, report.

``gsvloc demo`` runs :func:`run_demo`. Into one folder (default ``./gsvloc-demo``):

1. ``drive/``: a simulated drive (:func:`gsvloc.sim.simulate.simulate`);
2. ``panoramas.sqlite``: its panoramas in the SQLite store;
3. ``run/`` (``run-2/``, ... when one exists): :func:`gsvloc.localize_sequence`
   against the store, with its report (``frames.csv``, ``summary.json``, TUM,
   GeoJSON, GPX, KML, ``trajectory.png``, ``errors.png``);
4. the headline: RMSE of GPS alone, street view alone, fused (the filter, frame
   by frame) and smoothed (offline, given the whole drive), by the paper's
   metric (distance to the ground-truth polyline) and as time-aligned APE.

An existing complete ``drive/`` made with the same options and the same
kind of facade textures (photographs or procedural), and a store that holds
exactly its panoramas, are reused, so a second demo only localizes again. A
store that holds anything else is rebuilt from ``drive/``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from gsvloc.dataset import Dataset
from gsvloc.io import InputError
from gsvloc.sequence import SequenceOptions, SequenceResult, localize_sequence
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.world import texture_source
from gsvloc.store import PanoramaStore, import_source

DEMO_SOURCES = ("gps", "streetview", "fused", "smoothed")


def demo_simulation(seed: int = 0, length_m: float = 1000.0, pano_width: int = 4096) -> SimulationOptions:
    """The demo's drive: the simulator's default city drive with Street View-like 4096 px panoramas."""
    base = SimulationOptions()
    return dataclasses.replace(base, seed=seed, pano_width=pano_width,
                               route=dataclasses.replace(base.route, length_m=float(length_m)))


@dataclass(frozen=True)
class DemoReport:
    """What :func:`run_demo` did: the folders, the run's result and its headline numbers."""

    out_dir: Path
    dataset_dir: Path
    store_path: Path
    run_dir: Path
    result: SequenceResult
    timings_s: dict[str, float]
    texture_source: str = "photos"  # the drive's unique facades: "photos" or "procedural"

    def headline(self) -> dict[str, dict[str, float | int | None]]:
        """Per source (gps, streetview, fused, smoothed): count, RMSE to the polyline, time-aligned horizontal APE (RMSE
        and max), and the RMSE along and across the track."""
        out = {}
        for source in DEMO_SOURCES:
            entry = self.result.summary["sources"].get(source, {})
            error, ape = entry.get("error", {}), entry.get("ape", {}).get("horizontal", {})
            track = entry.get("track", {})
            out[source] = {"count": error.get("count", 0), "rmse_m": error.get("rmse_m"),
                           "ape_rmse_m": ape.get("rmse_m"), "ape_max_m": ape.get("max_m"),
                           "along_rmse_m": track.get("along", {}).get("rmse_m"),
                           "cross_rmse_m": track.get("cross", {}).get("rmse_m")}
        return out


def _drive_texture_source(dataset: Dataset) -> str:
    """The kind of facade textures a simulated drive was made with (drives from before it was recorded: photos)."""
    return dataset.meta.get("generator", {}).get("textures", {}).get("source", "photos")


def _reusable_drive(path: Path, options: SimulationOptions, source: str) -> bool:
    """Whether ``path`` holds a complete drive simulated with ``options`` and ``source`` textures.

    Raises:
        FileExistsError: it holds another drive, or an incomplete one (an interrupted simulation).
    """
    try:
        dataset = Dataset.open(path)
    except InputError as exc:
        raise FileExistsError(f"run_demo: {path} holds no complete drive ({exc}); remove it") from None
    if dataset.meta.get("generator", {}).get("options") != json.loads(json.dumps(options.to_dict())):
        raise FileExistsError(f"run_demo: {path} holds another drive; remove it or choose another folder")
    if _drive_texture_source(dataset) != source:
        raise FileExistsError(f"run_demo: {path} holds the drive with {_drive_texture_source(dataset)} facade "
                              f"textures, not {source}; remove it or choose another folder")
    # The simulator writes these last: without them the simulation was interrupted.
    if dataset.imu is None or dataset.gps is None or dataset.arkit is None or dataset.ground_truth is None:
        raise FileExistsError(f"run_demo: {path} holds an incomplete drive (an interrupted simulation); remove it")
    return True


def _store_matches(store_path: Path, dataset: Dataset) -> bool:
    """Whether the store holds exactly the dataset's panoramas (ids and positions)."""
    with PanoramaStore(store_path) as store:
        stored = {p.pano_id: (p.lat_deg, p.lon_deg, p.heading_deg) for p in store}
    wanted = {r.pano_id: (r.lat_deg, r.lon_deg, r.heading_deg) for r in dataset.panoramas}
    return stored == wanted


def _free_run_dir(out: Path) -> Path:
    candidate, k = out / "run", 2
    while candidate.exists():
        candidate, k = out / f"run-{k}", k + 1
    return candidate


def run_demo(out_dir: str | os.PathLike = "gsvloc-demo", *, simulation: SimulationOptions | None = None,
             sequence: SequenceOptions | None = None, photo_dir: str | os.PathLike | None = None,
             progress: bool = True, log: Callable[[str], None] | None = None) -> DemoReport:
    """Simulate, import, localize, evaluate and report (see the module docstring).

    Args:
        out_dir: the demo folder (created).
        simulation: the drive (default :func:`demo_simulation`).
        sequence: options of :func:`gsvloc.localize_sequence` (default: its defaults).
        photo_dir: the real photographs for the simulator's textures, or "procedural"
            (default: :func:`gsvloc.sim.world.texture_source`'s search, procedural when
            it finds none).
        progress: progress bars.
        log: called with one line per stage, or None.

    Raises:
        FileExistsError: ``drive/`` exists but holds another or an incomplete drive.
        ValueError: bad options, or a photo folder given that holds no photographs.
    """
    say = log or (lambda line: None)
    source, _ = texture_source(photo_dir)  # a bad photo folder fails before anything is written
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    simulation = simulation or demo_simulation()
    timings: dict[str, float] = {}

    dataset_dir = out / "drive"
    t0 = time.perf_counter()
    if dataset_dir.exists() and any(dataset_dir.iterdir()) and _reusable_drive(dataset_dir, simulation, source):
        say(f"1/4 reusing the simulated drive in {dataset_dir}")
    else:
        say(f"1/4 simulating a {simulation.route.length_m:.0f} m drive into {dataset_dir}")
        simulate(dataset_dir, simulation, progress=progress, photo_dir=photo_dir)
    timings["simulate_s"] = time.perf_counter() - t0

    store_path = out / "panoramas.sqlite"
    t0 = time.perf_counter()
    dataset = Dataset.open(dataset_dir)
    if store_path.exists() and _store_matches(store_path, dataset):
        say(f"2/4 reusing the panorama store {store_path} ({len(dataset.panoramas)} panoramas)")
    else:
        # The store is derived from drive/ alone: one that holds anything else is rebuilt.
        for stale in (store_path, store_path.with_name(store_path.name + "-wal"),
                      store_path.with_name(store_path.name + "-shm")):
            stale.unlink(missing_ok=True)
        say(f"2/4 importing {len(dataset.panoramas)} panoramas into {store_path}")
        say(f"    {import_source(store_path, dataset_dir)}")
    timings["import_s"] = time.perf_counter() - t0

    run_dir = _free_run_dir(out)
    say(f"3/4 localizing the drive ({dataset.num_frames} frames) into {run_dir}")
    t0 = time.perf_counter()
    with PanoramaStore(store_path) as store:
        result = localize_sequence(dataset, sequence, out_dir=run_dir, panoramas=store, progress=progress)
    timings["localize_s"] = time.perf_counter() - t0
    say(f"4/4 evaluated against the ground truth; report in {run_dir}")
    return DemoReport(out, dataset_dir, store_path, run_dir, result, timings, _drive_texture_source(dataset))


__all__ = ["DEMO_SOURCES", "DemoReport", "demo_simulation", "run_demo"]
