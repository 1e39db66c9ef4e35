"""Per-frame latency of gsvloc.localize_frame and its breakdown by stage.

Simulates a short drive (640x480 frames, 4096-wide panoramas), then localizes
its frames against the 4 nearest panoramas, both strategies, twice: once with
cold view caches (each panorama's view rendered and its features extracted)
and once warm (views from the cache, as in a drive where consecutive frames
share panoramas). Prints a Markdown table of median milliseconds per stage and
the median position error against the ground truth. With --accuracy it also
compares the strategies over "min common panoramas" n = 1..4 with exact and
with noisy (default simulator) panorama metadata, as the paper's Table II
does for its strategies.

With --panorama-workers 1,2 it runs the frames under each count of panoramas
matched at once (LocalizeOptions.panorama_workers), frame by frame in turn,
each count with its own view cache, and puts them in one table.

    python bench/bench_localize.py [--frames N] [--threads T] [--panorama-workers 1,2]
                                   [--methods fixed bundle previous] [--accuracy]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

import gsvloc
from gsvloc.localize import views
from gsvloc.localize.views import ViewCache
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

STAGES = ("views", "frame_features", "matching", "kvld", "geometry", "total")

# The options that reproduce the pipeline before views followed the frame's content (views at the prior
# heading with the phone's field of view, plain SIFT, ratio 0.8 without the mutual check, n = 2, one Tukey
# stage, the tighter pano heading prior): the "bundle, previous" rows put today's defaults beside it.
PREVIOUS = {"view_near_m": 0.0, "view_margin_deg": 0.0, "sift": {"root_sift": False},
            "matching": {"cross_check": False, "ratio": 0.8}, "min_common_panoramas": 2, "fallback_tukey_stages": 0,
            "bundle": {"num_stages": 1, "pano_heading_sigma_deg": 2.0, "rotation_bound_deg": 5.0,
                       "max_position_sigma_m": 10.0},
            "min_inlier_ratio": 0.0}


def truth_and_prior(ds, i, rng):
    """The true ENU position of frame i and a GPS-like prior: 3 m and 3 deg errors, 5 m / 5 deg sigmas."""
    gt = ds.ground_truth
    e = ds.enu_origin.to_enu(gt.lat_deg[i], gt.lon_deg[i], gt.alt_m[i])
    lat, lon, _ = ds.enu_origin.to_geodetic(np.r_[e[:2] + rng.normal(0, 3, 2), 0.0])
    return e, gsvloc.Prior(float(lat), float(lon), float(gt.heading_deg[i] + rng.normal(0, 3)), 5.0, 5.0)


def simulate_drive(folder: Path, photo_dir: Path | None) -> gsvloc.Dataset:
    """The bench's drive: 150 m with two turns, 4096x2048 panoramas, 640x480 frames at 1 Hz (seed 3)."""
    options = SimulationOptions(seed=3, route=RouteOptions(length_m=150.0, num_turns=2, min_straight_m=30.0,
                                                           num_stops=0), pano_width=4096, frame_rate_hz=1.0)
    simulate(folder, options, progress=False, photo_dir=photo_dir)
    return gsvloc.Dataset.open(folder)


def frame_priors(ds, frames) -> list[tuple[np.ndarray, gsvloc.Prior]]:
    """The true ENU position and the prior of each of ``frames`` (:func:`truth_and_prior`, seeded 0)."""
    rng = np.random.default_rng(0)
    return [truth_and_prior(ds, i, rng) for i in frames]


def position_error_m(ds, truth_enu: np.ndarray, result) -> float | None:
    """The horizontal distance between a result and the truth; None for a failed frame."""
    if not result.ok:
        return None
    est = ds.enu_origin.to_enu(result.lat_deg, result.lon_deg, result.alt_m)
    return float(np.linalg.norm(est[:2] - truth_enu[:2]))


def localize_frames(ds, frames, panoramas, options, stages=STAGES) -> tuple[dict[str, list[float]], list[float]]:
    """Localize ``frames`` with the priors of :func:`frame_priors`: the milliseconds of each of ``stages`` per
    frame and the horizontal errors (m) of the frames that are ok."""
    timings: dict[str, list[float]] = {s: [] for s in stages}
    errors = []
    for i, (e, prior) in zip(frames, frame_priors(ds, frames)):
        r = gsvloc.localize_frame(ds.frame_image(i), panoramas, ds.camera, prior, options)
        for s in stages:
            timings[s].append(r.timings_ms[s])
        error = position_error_m(ds, e, r)
        if error is not None:
            errors.append(error)
    return timings, errors


def localize_frames_interleaved(ds, frames, panoramas, configs: dict[str, dict], caches: dict[str, ViewCache],
                                stages=STAGES) -> dict[str, tuple[dict[str, list[float]], list[float]]]:
    """:func:`localize_frames` under each of ``configs`` (label -> options), frame by frame in turn (the order
    alternating), each config with its own in-memory view cache: per config, the milliseconds of each of
    ``stages`` per frame and the horizontal errors (m) of the frames that are ok."""
    out: dict[str, tuple[dict[str, list[float]], list[float]]] = {
        label: ({s: [] for s in stages}, []) for label in configs}
    saved = views.VIEWS
    try:
        for k, (i, (e, prior)) in enumerate(zip(frames, frame_priors(ds, frames))):
            image = ds.frame_image(i)
            for label in (list(configs) if k % 2 == 0 else list(configs)[::-1]):
                views.VIEWS = caches[label]
                r = gsvloc.localize_frame(image, panoramas, ds.camera, prior, configs[label])
                timings, errors = out[label]
                for s in stages:
                    timings[s].append(r.timings_ms[s])
                error = position_error_m(ds, e, r)
                if error is not None:
                    errors.append(error)
    finally:
        views.VIEWS = saved
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24, help="frames to localize")
    parser.add_argument("--threads", type=int, default=0, help="threads (0: OpenMP's default)")
    parser.add_argument("--panorama-workers", default=None,
                        help="comma-separated LocalizeOptions.panorama_workers to compare, frame by frame in turn "
                             "(e.g. 1,2); default: the option's default alone")
    parser.add_argument("--methods", nargs="+", choices=("fixed", "bundle", "previous"),
                        default=["fixed", "bundle", "previous"], help="the rows (previous: \"bundle, previous\")")
    parser.add_argument("--accuracy", action="store_true", help="also the strategies over n = 1..4")
    parser.add_argument("--shared", type=Path, default=SHARED_DATA,
                        help="folder of the real photographs used for the simulator's textures")
    args = parser.parse_args()
    workers = [int(w) for w in args.panorama_workers.split(",")] if args.panorama_workers else [None]
    rows = [(m, e) for m, e in (("fixed", {}), ("bundle", {}), ("bundle, previous", PREVIOUS))
            if m.split(", ")[-1] in args.methods]
    with tempfile.TemporaryDirectory() as tmp:
        ds = simulate_drive(Path(tmp) / "drive", args.shared)
        panoramas = [gsvloc.Panorama(r.pano_id, r.lat_deg, r.lon_deg, r.heading_deg, r.alt_m,
                                     image_path=ds.panorama_path(r.pano_id)) for r in ds.panoramas]
        frames = list(range(min(args.frames, ds.num_frames)))
        print(f"{len(frames)} frames {ds.camera.width}x{ds.camera.height}, 4 panoramas of 4096x2048 per frame, "
              f"threads={args.threads or 'default'}, {os.cpu_count()} CPUs, "
              f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
        print("| method | caches | panorama workers | ok | " + " | ".join(f"{s} ms" for s in STAGES) +
              " | total / first | median error m |")
        print("|---|---|---|---|" + "---|" * len(STAGES) + "---|---|")
        for method, extra in rows:
            base = {"method": method.split(",")[0], "num_threads": args.threads, **extra}
            configs = {str(w): base if w is None else {**base, "panorama_workers": w} for w in workers}
            caches = {label: ViewCache() for label in configs}  # each config's views, cold at first
            for cache_state in ("cold", "warm"):
                results = localize_frames_interleaved(ds, frames, panoramas, configs, caches)
                first_total = float(np.median(next(iter(results.values()))[0]["total"]))
                for label, (timings, errors) in results.items():
                    count = gsvloc.LocalizeOptions.from_dict(configs[label]).panorama_worker_count()
                    print(f"| {method} | {cache_state} | {count} | {len(errors)}/{len(frames)} | "
                          f"{stage_cells(timings)} | {np.median(timings['total']) / first_total:.2f} | "
                          f"{f'{np.median(errors):.2f}' if errors else '-'} |")
        print(f"\nload average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        if args.accuracy:
            accuracy_table(ds, frames)


def stage_cells(timings: dict[str, list[float]]) -> str:
    """The median milliseconds of each stage, as Markdown table cells."""
    return " | ".join(f"{np.median(v):.1f}" for v in timings.values())


def accuracy_table(ds, frames) -> None:
    """Horizontal error over frames for each strategy, n and metadata (exact or noisy)."""
    gt = ds.ground_truth
    print("\n| metadata | method | n | ok | median m | p90 m | median heading deg |")
    print("|---|---|---|---|---|---|---|")
    for label, records in (("exact", ds.panoramas_truth.records), ("noisy", ds.panoramas)):
        panoramas = [gsvloc.Panorama(r.pano_id, r.lat_deg, r.lon_deg, r.heading_deg, r.alt_m,
                                     image_path=ds.panorama_path(r.pano_id)) for r in records]
        variants = [("fixed", {}), ("bundle", {}),
                    ("bundle, no pano prior", {"bundle": {"pano_position_sigma_m": 0.0, "pano_heading_sigma_deg": 0.0}})]
        for name, extra in variants:
            for n in (1, 2, 3, 4):
                if name == "fixed" and n == 1:
                    continue  # a point needs two panorama rays when the panoramas are fixed
                rng = np.random.default_rng(0)
                pos, head = [], []
                for i in frames:
                    e, prior = truth_and_prior(ds, i, rng)
                    r = gsvloc.localize_frame(ds.frame_image(i), panoramas, ds.camera, prior,
                                              {"method": name.split(",")[0], "min_common_panoramas": n, **extra})
                    if r.ok:
                        est = ds.enu_origin.to_enu(r.lat_deg, r.lon_deg, r.alt_m)
                        pos.append(np.linalg.norm(est[:2] - e[:2]))
                        head.append(abs(float(gsvloc.geo.wrap_deg(r.heading_deg - gt.heading_deg[i]))))
                if pos:
                    print(f"| {label} | {name} | {n} | {len(pos)}/{len(frames)} | {np.median(pos):.2f} | "
                          f"{np.percentile(pos, 90):.2f} | {np.median(head):.2f} |")
                else:
                    print(f"| {label} | {name} | {n} | 0/{len(frames)} | - | - | - |")


if __name__ == "__main__":
    main()
