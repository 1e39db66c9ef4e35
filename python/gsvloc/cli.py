"""gsvloc: localize a car from one smartphone against Street View panoramas.

Subcommands: demo, simulate, import, precompute, fetch, run, batch, evaluate, table, bench, views.
Exit codes: 0 success, 1 internal failure, 2 user error (bad arguments, a
missing or malformed input file).

Each subcommand parses and checks its arguments here, then calls one library
function (:mod:`gsvloc.commands`, :mod:`gsvloc.pano_views`, :mod:`gsvloc.evaluate`,
...) and prints what it returns.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path

import numpy as np

import gsvloc
from gsvloc.io import InputError, write_json_atomic
from gsvloc.pano_views import DEMO_VIEWS  # re-exported: gsvloc.cli.DEMO_VIEWS

log = logging.getLogger("gsvloc")

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USER_ERROR = 2


def _parse_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return width, height


def _parse_span(text: str) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected T0:T1 in seconds (see --time-base), got {text!r}") from None
    if not (np.isfinite(t0) and np.isfinite(t1)) or t0 > t1:
        raise argparse.ArgumentTypeError(f"expected finite T0 <= T1, got {text!r}")
    return t0, t1


PHOTOS_HELP = ("folder of the real photographs cropped for the unique facades, or 'procedural' to draw them "
               "(a folder of that name: ./procedural); default: $GSVLOC_PHOTO_DIR (a folder or 'procedural'), else "
               "../shared/data when it exists, else procedural")


def _photo_dir(text: str) -> Path | str:
    """--photos: a folder, or gsvloc.sim.world.PROCEDURAL as given."""
    from gsvloc.sim.world import PROCEDURAL

    return PROCEDURAL if text == PROCEDURAL else Path(text)


def _refuse_overwrite(paths: list[Path], force: bool) -> None:
    existing = [str(p) for p in paths if p.exists()]
    if existing and not force:
        raise InputError(f"{', '.join(existing)} exist(s); pass --force to replace, or choose another --out")


def _read_json_object(path: Path, what: str) -> dict:
    try:
        values = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(f"no such file: {path}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path} line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    if not isinstance(values, dict):
        raise InputError(f"{path}: expected a JSON object of {what} fields")
    return values


def cmd_views(args: argparse.Namespace) -> int:
    from gsvloc.pano_views import render_views

    report = render_views(args.pano, args.out, args.size, hfov_deg=args.hfov_deg,
                          pano_heading_deg=args.pano_heading_deg, log=log.info)
    if not args.quiet:
        print(report.describe())
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    from gsvloc.commands import simulate_drive, simulate_line

    values = _read_json_object(args.options, "SimulationOptions") if args.options is not None else {}
    overrides = {"seed": args.seed, "pano_width": args.pano_size, "frame_format": args.frame_format}
    report = simulate_drive(args.out_dir, values, {k: v for k, v in overrides.items() if v is not None},
                            length_m=args.length_m, photo_dir=args.photos, progress=not args.quiet,
                            log=None if args.quiet else log.info)
    if not args.quiet:
        print(simulate_line(report))
    return EXIT_OK


def cmd_import(args: argparse.Namespace) -> int:
    from gsvloc.store import import_source

    if args.source is None and not args.rebuild_index:
        raise InputError("give a SOURCE to import (or --rebuild-index to rebuild the store's spatial index)")
    report = import_source(args.store, args.source, verify_images=not args.no_verify,
                           missing_heading=args.missing_heading, busy_timeout_s=args.busy_timeout_s,
                           rebuild_index=args.rebuild_index)
    if not args.quiet:
        print(report)
    return EXIT_OK


def _parse_cache_limit(text: str) -> float:
    """--cache-limit-mb: megabytes >= 0, or "none" for no limit (infinity)."""
    if text.strip().lower() == "none":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected megabytes >= 0 or 'none', got {text!r}") from None
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected megabytes >= 0 or 'none', got {text!r}")
    return value


def cmd_precompute(args: argparse.Namespace) -> int:
    from gsvloc.store.precompute import localize_options_from, precompute, read_camera

    if args.camera is not None and (args.size is not None or args.hfov_deg is not None):
        raise InputError("give --camera or --size/--hfov-deg, not both")
    if args.camera is not None:
        camera = read_camera(args.camera)
    elif args.size is not None or args.hfov_deg is not None:
        width, height = args.size or (640, 480)
        camera = gsvloc.Camera.from_fov(60.0 if args.hfov_deg is None else args.hfov_deg, width, height)
    else:
        camera = None
    options = localize_options_from(_read_json_object(args.options, "LocalizeOptions")) \
        if args.options is not None else None
    plan = {"headings": args.headings, "heading_spread_deg": args.heading_spread_deg, "along_m": args.along_m}
    limit = "keep" if args.cache_limit_mb is None else \
        None if math.isinf(args.cache_limit_mb) else int(round(args.cache_limit_mb * 1e6))
    report = precompute(args.store, camera, options, plan, workers=args.workers, progress=not args.quiet,
                        cache_limit_bytes=limit, busy_timeout_s=args.busy_timeout_s)
    if not args.quiet:
        print(report)
    return EXIT_OK


def cmd_fetch(args: argparse.Namespace) -> int:
    from gsvloc.commands import fetch_panoramas

    values = {"radius_m": args.radius_m, "spacing_m": args.spacing_m, "source": args.source, "history": args.history,
              "zoom": args.zoom, "depth": not args.no_depth, "rate_hz": args.rate_hz, "max_retries": args.retries}
    try:
        report = fetch_panoramas(args.store, args.along, values, progress=not args.quiet)
    except ImportError as exc:  # the fetch extra is not installed
        print(f"gsvloc fetch: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    if not args.quiet:
        print(report)
    return EXIT_OK


def _sequence_values(args: argparse.Namespace) -> dict:
    """SequenceOptions fields from --options and the flags of _add_sequence_arguments (`gsvloc run` and `batch`)."""
    values = _read_json_object(args.options, "SequenceOptions") if args.options is not None else {}
    localize = dict(values.get("localize") or {})
    for key, value in (("method", args.method), ("min_common_panoramas", args.min_common)):
        if value is not None:
            localize[key] = value
    values["localize"] = localize
    overrides = {"streetview_every": args.every, "gnss": args.gnss, "gps_outage_s": args.gps_outage,
                 "max_frames": args.max_frames}
    values.update({k: v for k, v in overrides.items() if v is not None})
    if args.no_vo:
        values["use_vo"] = False
    if args.no_gps:
        values["use_gps"] = False
    return values


def cmd_run(args: argparse.Namespace) -> int:
    from gsvloc.commands import run_drive, run_lines

    result = run_drive(args.dataset, args.out, _sequence_values(args), store=args.store, progress=not args.quiet,
                       time_base=args.time_base)
    if not args.quiet:
        print("\n".join(run_lines(result.summary, args.out)))
    return EXIT_OK


def cmd_batch(args: argparse.Namespace) -> int:
    from gsvloc.batch import import_ray, localize_batch

    if args.engine == "ray":
        try:
            import_ray()
        except ImportError as exc:  # the ray extra is not installed
            print(f"gsvloc batch: error: {exc}", file=sys.stderr)
            return EXIT_USER_ERROR
    report = localize_batch(args.drives, args.store, args.out, engine=args.engine, workers=args.workers,
                            address=args.address, options=_sequence_values(args), retries=args.retries,
                            time_base=args.time_base, log=None if args.quiet else log.info)
    if not args.quiet:
        print("\n".join(report.lines()))
    return EXIT_OK if report.ok else EXIT_FAILURE


def cmd_evaluate(args: argparse.Namespace) -> int:
    from gsvloc.evaluate import POLYLINE_METRIC, evaluate_run, evaluation_lines
    from gsvloc.readers import read_run_estimates
    from gsvloc.sequence import open_drive

    frames = args.run / "frames.csv" if args.run.is_dir() else args.run
    if not frames.is_file():
        raise InputError(f"no such file: {frames} (give a run folder or its frames.csv)")
    out = args.out or (frames.parent / "evaluation.json")
    if out.resolve() == frames.resolve():
        raise InputError(f"--out {out} is the run's frames.csv")
    _refuse_overwrite([out], args.force)
    drive = open_drive(args.truth)
    if drive.polyline_enu is None:
        raise InputError(f"{args.truth}: no ground truth to evaluate against")
    estimates = read_run_estimates(frames)
    polyline = np.column_stack(drive.frame.to_geodetic(drive.polyline_enu)[:2])
    sources = evaluate_run(estimates, polyline, drive.frame, truth_t=drive.truth_t, truth_enu=drive.truth_enu,
                           alignment=args.align)
    write_json_atomic(out, {"run": str(frames), "truth": str(args.truth), "metric": POLYLINE_METRIC,
                            "sources": sources})
    if not args.quiet:
        print("\n".join(evaluation_lines(sources, args.align) + [f"-> {out}"]))
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from gsvloc.commands import demo_lines
    from gsvloc.demo import demo_simulation, run_demo
    from gsvloc.sequence import SequenceOptions

    simulation = demo_simulation(args.seed, args.length_m, args.pano_size)
    simulation.check()
    sequence = SequenceOptions(streetview_every=args.every)
    sequence.check()  # before minutes of simulation
    report = run_demo(args.out, simulation=simulation, sequence=sequence,
                      photo_dir=args.photos, progress=not args.quiet, log=None if args.quiet else log.info)
    if not args.quiet:
        print("\n".join(demo_lines(report)))
    return EXIT_OK


def cmd_table(args: argparse.Namespace) -> int:
    from gsvloc.commands import run_table

    out = args.out or Path("table")
    _refuse_overwrite([out / "table.md", out / "table.csv", out / "table.json"], args.force)
    result, files = run_table(args.dataset, out, every=args.every, max_n=args.max_n, store=args.store,
                              max_frames=args.max_frames or 0, progress=not args.quiet)
    if not args.quiet:
        print(result.markdown())
        print("-> " + ", ".join(str(p) for p in files.values()))
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    from gsvloc.benchmark import run_benchmark

    out = args.out or Path("bench.json")
    _refuse_overwrite([out], args.force)
    report = run_benchmark(args.dataset, num_frames=args.frames, progress=not args.quiet)
    write_json_atomic(out, report)
    if not args.quiet:
        print("\n".join(report["lines"] + [f"-> {out}"]))
    return EXIT_OK


def _add_sequence_arguments(parser: argparse.ArgumentParser) -> None:
    """The SequenceOptions flags that `gsvloc run` and `gsvloc batch` share (read by _sequence_values)."""
    parser.add_argument("--every", type=int, help="street-view localization on every k-th frame (default 5; 0: never)")
    parser.add_argument("--method", choices=["bundle", "fixed"], help="pose strategy (default bundle)")
    parser.add_argument("--min-common", type=int, help="min common panoramas n (default 2)")
    parser.add_argument("--store", type=Path, help="SQLite panorama store to localize against "
                                                   "(default: the dataset's panoramas)")
    parser.add_argument("--gnss", choices=["ublox", "qcom"], help="comma2k19 receiver (default ublox)")
    parser.add_argument("--gps-outage", type=_parse_span, metavar="T0:T1",
                        help="drop GNSS fixes between T0 and T1 seconds (from the drive's start, or on its clock "
                             "with --time-base drive)")
    parser.add_argument("--time-base", choices=["start", "drive"], default="start",
                        help="how the time arguments (--gps-outage) count: 'start' (default), seconds from the "
                             "drive's start, its first IMU sample (t_from_start_s in frames.csv, the plots' time "
                             "axis); 'drive', seconds on the drive's own clock (t_s in frames.csv and the TUM "
                             "timestamps: device boot seconds for comma2k19). summary.json records t_start_s and the "
                             "clock")
    parser.add_argument("--no-vo", action="store_true", help="no VO velocity updates")
    parser.add_argument("--no-gps", action="store_true", help="no GNSS updates after the filter's start")
    parser.add_argument("--max-frames", type=int, help="process at most this many frames")
    parser.add_argument("--options", type=Path, help="JSON file of SequenceOptions fields (nested groups as objects)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gsvloc", description=__doc__.splitlines()[0],
                                     epilog="Exit codes: 0 success, 1 internal failure, 2 user error, 130 interrupted.")
    parser.add_argument("--version", action="version", version=f"gsvloc {gsvloc.__version__}")
    common = argparse.ArgumentParser(add_help=False)
    verbosity = common.add_mutually_exclusive_group()
    verbosity.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    verbosity.add_argument("-v", "--verbose", action="store_true", help="print progress details")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = sub.add_parser("demo", parents=[common], help="the whole system: simulate, import, localize, evaluate",
                          description="Simulate a city drive, import its panoramas into the SQLite store, localize "
                                      "the whole drive (VO, street view every k-th frame, INS/EKF with GNSS), "
                                      "evaluate it against the ground truth and write the report into the output "
                                      "folder. Prints the RMSE of GPS alone, street view alone and fused.")
    demo.add_argument("--out", type=Path, default=Path("gsvloc-demo"), help="demo folder (default: gsvloc-demo)")
    demo.add_argument("--seed", type=int, default=0, help="the drive's random seed (default 0)")
    demo.add_argument("--length-m", type=float, default=1000.0, help="route length in metres (default 1000)")
    demo.add_argument("--pano-size", type=int, default=4096, help="panorama width in pixels (default 4096)")
    demo.add_argument("--every", type=int, default=5, help="street view on every k-th frame (default 5)")
    demo.add_argument("--photos", type=_photo_dir, metavar="DIR|procedural", help=PHOTOS_HELP)
    demo.set_defaults(func=cmd_demo)

    views = sub.add_parser("views", parents=[common], help="render virtual-camera views of a panorama",
                           description="Render a set of rectilinear views (8 headings, pitched, rolled and "
                                       "across the seam) of an equirectangular panorama, with a contact sheet "
                                       "and views.json.")
    views.add_argument("--pano", required=True, type=Path, help="equirectangular panorama image (2:1)")
    views.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    views.add_argument("--size", type=_parse_size, default=(1280, 720), help="view size WIDTHxHEIGHT (default 1280x720)")
    views.add_argument("--hfov-deg", type=float, default=90.0, help="horizontal field of view, deg (default 90)")
    views.add_argument("--pano-heading-deg", type=float, default=0.0,
                      help="heading of the panorama's centre column, deg (default 0)")
    views.set_defaults(func=cmd_views)

    sim = sub.add_parser("simulate", parents=[common], help="simulate a phone drive with Street View panoramas",
                         description="Simulate a city drive: a procedural street scene rendered by ray casting "
                                     "into phone frames and equirectangular panoramas, with IMU, GNSS, ARKit-style "
                                     "poses, noisy panorama metadata and exact ground truth, written as a "
                                     "dataset folder (docs/dataset-format.md).")
    sim.add_argument("out_dir", type=Path, help="dataset folder to create (must not exist or be empty)")
    sim.add_argument("--seed", type=int, help="random seed (default 0); the same seed gives the same files")
    sim.add_argument("--length-m", type=float, help="route length in metres (default 1000)")
    sim.add_argument("--pano-size", type=int, help="panorama width in pixels, height is half (default 2048)")
    sim.add_argument("--frame-format", choices=[".jpg", ".png"], help="phone frame image format (default .jpg)")
    sim.add_argument("--photos", type=_photo_dir, metavar="DIR|procedural", help=PHOTOS_HELP)
    sim.add_argument("--options", type=Path, help="JSON file of SimulationOptions fields (nested groups as objects)")
    sim.set_defaults(func=cmd_simulate)

    imp = sub.add_parser("import", parents=[common], help="import panoramas into a panorama store",
                         description="Import panoramas into a SQLite panorama store (created if missing): a gsvloc "
                                     "dataset, a folder with panoramas.csv, or a JSON of metadata (gsvloc columns "
                                     "or Street View metadata answers).")
    imp.add_argument("store", type=Path, help="the store file (SQLite)")
    imp.add_argument("source", type=Path, nargs="?", help="dataset folder, panorama folder, or metadata file")
    imp.add_argument("--rebuild-index", action="store_true",
                     help="first rebuild the store's spatial index (R*Tree) from its panorama table; "
                          "SOURCE may then be left out")
    imp.add_argument("--busy-timeout-s", type=float, default=None,
                     help="seconds to wait while another process holds the store's write lock (default 5)")
    imp.add_argument("--no-verify", action="store_true", help="do not decode each image while importing")
    imp.add_argument("--missing-heading", choices=("error", "estimate"), default="error",
                     help="a record without heading is an error (default), or is imported without one and its "
                          "heading estimated by matching it with the panoramas around it")
    imp.set_defaults(func=cmd_import)

    pre = sub.add_parser("precompute", parents=[common], help="render the store's views into its cache, once",
                         description="Render the views that localize_frame looks up for frames driving along each "
                                     "panorama's street (its heading and the opposite way, frames every metre up "
                                     "to --along-m from it) and extract their features, once, into the store's "
                                     "cache, on worker processes. Resumable: a rerun renders only what is missing; "
                                     "views made with other settings (camera, options) are replaced. Prints the "
                                     "throughput and the cache's size per panorama.")
    pre.add_argument("store", type=Path, help="the store file (SQLite)")
    pre.add_argument("--camera", type=Path, help="the phone camera: a dataset folder (its dataset.json), or a JSON "
                                                 "of fx, fy, cx, cy, width, height (or with a 'camera' object)")
    pre.add_argument("--size", type=_parse_size, help="the phone camera's WIDTHxHEIGHT (with --hfov-deg; default "
                                                      "640x480)")
    pre.add_argument("--hfov-deg", type=float, help="the phone camera's horizontal field of view, deg (default 60)")
    pre.add_argument("--options", type=Path, help="JSON of LocalizeOptions fields, or the SequenceOptions file of "
                                                  "gsvloc run (its 'localize' group): the runs' view settings")
    pre.add_argument("--headings", choices=["street", "all"], default="street",
                     help="view headings: along each panorama's street both ways (default), or every heading step")
    pre.add_argument("--heading-spread-deg", type=float, default=3.0,
                     help="also the headings of frames up to this far off the street's direction (default 3)")
    pre.add_argument("--along-m", type=float, default=20.0,
                     help="frames up to this far along the street from a panorama, m (default 20)")
    pre.add_argument("--workers", type=int, help="worker processes (default: the CPU count; 1: in this process)")
    pre.add_argument("--cache-limit-mb", type=_parse_cache_limit, metavar="MB|none",
                     help="first set the store's cache limit, MB (10^6 bytes; 'none': no limit). The least "
                          "recently used views are evicted beyond it; the default limit is 10000 MB")
    pre.add_argument("--busy-timeout-s", type=float, default=None,
                     help="seconds to wait while another process holds the store's write lock (default 5)")
    pre.set_defaults(func=cmd_precompute)

    fetch = sub.add_parser("fetch", parents=[common], help="download Street View panoramas along a route into a store",
                           description="Look up panoramas every --spacing-m metres along a route, keep those within "
                                       "--radius-m of it, download them (equirectangular JPEG, with depth maps) into "
                                       "STORE_panoramas/ beside the store and import them with their metadata. "
                                       "Resumable: what the store or the folder already holds is not fetched again. "
                                       "Writes fetch_report.csv (one row per panorama and per failure). Needs the "
                                       "fetch extra (pip install gsvloc[fetch]); the source's terms of service apply.")
    fetch.add_argument("store", type=Path, help="the store file (SQLite; created if missing)")
    fetch.add_argument("--along", required=True,
                       help="the route: a drive folder (gps.csv), a comma2k19 segment, a .gpx, .geojson or gps .csv "
                            "file, or bbox:S,W,N,E (degrees; a grid at --spacing-m)")
    fetch.add_argument("--radius-m", type=float, default=30.0, help="lookup radius and distance kept from the route, "
                                                                    "m (default 30)")
    fetch.add_argument("--spacing-m", type=float, default=10.0, help="distance between lookups, m (default 10)")
    fetch.add_argument("--source", choices=["streetview"], default="streetview", help="panorama source "
                                                                                      "(default streetview)")
    fetch.add_argument("--history", action="store_true", help="also fetch the other capture dates of each panorama")
    fetch.add_argument("--zoom", type=int, default=3, help="image size level 0..5 (default 3: 3328x1664 for most "
                                                          "Street View panoramas)")
    fetch.add_argument("--no-depth", action="store_true", help="do not fetch and keep depth maps")
    fetch.add_argument("--rate-hz", type=float, default=2.0, help="at most this many requests per second (default 2)")
    fetch.add_argument("--retries", type=int, default=4, help="retries after a network error, with exponential "
                                                              "backoff (default 4)")
    fetch.set_defaults(func=cmd_fetch)

    run = sub.add_parser("run", parents=[common], help="localize a whole drive (VO, street view, INS/EKF)",
                         description="Localize a whole drive: the INS/EKF with GNSS, VO velocities and street-view "
                                     "fixes every k-th frame. Writes frames.csv and updates.csv row by row (an "
                                     "interrupted run keeps them) and summary.json at the end. DATASET is a gsvloc "
                                     "dataset folder or a comma2k19 segment (IMU, GNSS and speed only).")
    run.add_argument("dataset", type=Path, help="dataset folder or comma2k19 segment folder")
    run.add_argument("--out", type=Path, required=True, help="output folder (its outputs are never overwritten)")
    _add_sequence_arguments(run)
    run.set_defaults(func=cmd_run)

    batch = sub.add_parser("batch", parents=[common], help="localize many drives on worker processes or Ray",
                           description="Localize many drives, each as `gsvloc run` does, into its own folder under "
                                       "--out, on local worker processes or Ray tasks. Writes batch.json (every "
                                       "drive's status, metrics and timings), batch.csv and batch.md, and prints the "
                                       "table. A drive that fails is recorded and the others go on; one whose worker "
                                       "dies is retried; a second batch into the same --out skips the drives already "
                                       "done. Workers open the store read-only; on a cluster, the store, the drives "
                                       "and --out must be on a file system every node sees, at the same paths. Exit "
                                       "code 1 when a drive failed.")
    batch.add_argument("drives", type=Path, nargs="+", metavar="DRIVE",
                       help="dataset folder, comma2k19 segment folder, or a text file listing them (one per line, "
                            "# comments; relative paths from the file's folder)")
    batch.add_argument("--out", type=Path, required=True,
                       help="the batch's folder: a run folder per drive (named after its folder), batch.json")
    batch.add_argument("--engine", choices=["processes", "ray"], default="processes",
                       help="local worker processes (default), or Ray tasks (pip install gsvloc[ray])")
    batch.add_argument("--workers", type=int, help="worker processes, or Ray tasks at once (default: the CPU count; "
                                                   "on a Ray cluster, its CPUs)")
    batch.add_argument("--address", help="the Ray cluster to run on (ray.init(address=...): auto, HOST:PORT or "
                                         "ray://HOST:10001); default: a local Ray started for the batch")
    batch.add_argument("--retries", type=int, default=1,
                       help="how many more times a drive runs after its worker died (default 1)")
    _add_sequence_arguments(batch)
    batch.set_defaults(func=cmd_batch)

    ev = sub.add_parser("evaluate", parents=[common], help="evaluate a run against a drive's ground truth",
                        description="The paper's metric (distance from each estimate to the nearest segment of the "
                                    "ground-truth polyline: RMSE, mean, median, std, max) and time-aligned APE as evo "
                                    "computes it, per source of a run's frames.csv. Writes evaluation.json.")
    ev.add_argument("run", type=Path, help="a run folder (of gsvloc run) or its frames.csv")
    ev.add_argument("--truth", type=Path, required=True, help="the dataset or comma2k19 segment with the ground truth")
    ev.add_argument("--align", choices=["none", "se3", "sim3", "origin"], default="none",
                    help="APE alignment (default none; se3/sim3: Umeyama, as evo's --align / --correct_scale)")
    ev.add_argument("--out", type=Path, help="the JSON to write (default: evaluation.json beside frames.csv)")
    ev.add_argument("--force", action="store_true", help="replace an existing evaluation.json")
    ev.set_defaults(func=cmd_evaluate)

    table = sub.add_parser("table", parents=[common], help="the paper's Table II on a dataset",
                           description="RMSE and std of the street-view fixes (distance to the ground-truth "
                                       "polyline) over min common panoramas n = 1..4 for Ceres full BA, Ceres "
                                       "fixed-pose and SciPy fixed-pose, with a GNSS prior per frame. Prints the "
                                       "table and writes table.md, table.csv and table.json.")
    table.add_argument("dataset", type=Path, help="a dataset with frames, panoramas, GNSS and ground truth")
    table.add_argument("--every", type=int, default=10, help="use every k-th frame (default 10)")
    table.add_argument("--max-n", type=int, default=4, help="n = 1..MAX_N (default 4)")
    table.add_argument("--max-frames", type=int, help="use at most this many frames")
    table.add_argument("--store", type=Path, help="SQLite panorama store (default: the dataset's panoramas)")
    table.add_argument("--out", type=Path, help="output folder (default: table)")
    table.add_argument("--force", action="store_true", help="replace existing table files")
    table.set_defaults(func=cmd_table)

    bench = sub.add_parser("bench", parents=[common], help="time each stage on a dataset",
                           description="Median time of each stage on a dataset: localize_frame by stage (fixed and "
                                       "bundle, cold and warm view caches), a VO step, an INS prediction and "
                                       "update, and the real-time factor of a whole run. The C++ microbenchmarks "
                                       "are in build/bench (scripts/dev.sh bench).")
    bench.add_argument("dataset", type=Path, help="a dataset with frames and panoramas")
    bench.add_argument("--frames", type=int, default=20, help="frames to time (default 20)")
    bench.add_argument("--out", type=Path, help="JSON to write (default: bench.json)")
    bench.add_argument("--force", action="store_true", help="replace an existing bench.json")
    bench.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING if args.quiet else logging.DEBUG if args.verbose else logging.INFO
    logging.basicConfig(level=level, format="%(message)s")
    try:
        return args.func(args)
    except (InputError, ValueError, FileExistsError, FileNotFoundError) as exc:
        print(f"gsvloc {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"gsvloc {args.command}: interrupted", file=sys.stderr)
        return 130


__all__ = ["DEMO_VIEWS", "EXIT_FAILURE", "EXIT_OK", "EXIT_USER_ERROR", "build_parser", "main"]


if __name__ == "__main__":
    sys.exit(main())
