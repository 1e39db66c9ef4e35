"""The work behind the ``gsvloc`` subcommands, and the lines they print.

:mod:`gsvloc.cli` parses and checks a command's arguments, calls one library
function (one of these, or e.g. :func:`gsvloc.evaluate.evaluate_run` directly)
and prints what it returns. Options given as JSON objects and flags arrive here
as dicts of :class:`~gsvloc.sequence.SequenceOptions` or
:class:`~gsvloc.sim.simulate.SimulationOptions` fields.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path
from typing import Any, Callable, Mapping

from gsvloc.io import InputError


def _options_from_dict(cls, values: Mapping[str, Any]):
    """``cls.from_dict(values)``; an unknown or misspelt field is the user's error (InputError)."""
    try:
        return cls.from_dict(values)
    except TypeError as exc:
        raise InputError(str(exc)) from None


@contextlib.contextmanager
def open_store(path: Path | None, *, read_only: bool = False, immutable: bool = False):
    """The panorama store at ``path`` (which must exist), open for the block; None without a path.

    ``read_only`` opens it with ``PanoramaStore(read_only=True)``: nothing is written, views are not cached;
    ``immutable`` also without locks or shared memory (``PanoramaStore(immutable=True)``).
    """
    if path is None:
        yield None
        return
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no such panorama store: {path}")
    from gsvloc.store import PanoramaStore

    with PanoramaStore(path, read_only=read_only or immutable, immutable=immutable) as store:
        yield store


def simulate_drive(out_dir: str | os.PathLike, values: Mapping[str, Any], overrides: Mapping[str, Any], *,
                   length_m: float | None = None, photo_dir=None, progress: bool = False,
                   log: Callable[[str], None] | None = None):
    """Simulate a drive into ``out_dir`` (``gsvloc simulate``).

    Args:
        values: SimulationOptions fields (nested groups as dicts), e.g. from a JSON file.
        overrides: top-level fields that replace those of ``values`` (seed, pano_width, ...).
        length_m: the route length, replacing that of ``values`` when given.
        photo_dir, progress, log: as :func:`gsvloc.sim.simulate.simulate`.

    Returns:
        The :class:`~gsvloc.sim.simulate.SimulationReport`.
    """
    from gsvloc.sim.simulate import SimulationOptions, simulate

    options = _options_from_dict(SimulationOptions, values)
    replaced = dict(overrides)
    if length_m is not None:
        replaced["route"] = dataclasses.replace(options.route, length_m=length_m)
    options = dataclasses.replace(options, **replaced)
    return simulate(out_dir, options, progress=progress, photo_dir=photo_dir, log=log)


def simulate_line(report) -> str:
    """What ``gsvloc simulate`` prints of a SimulationReport."""
    t = report.timings_s
    return (f"simulated {report.length_m:.0f} m ({report.duration_s:.0f} s): {report.num_frames} frames, "
            f"{report.num_panoramas} panoramas, {report.num_quads} scene rectangles "
            f"(facade textures: {report.world.texture_source}) -> {report.path} "
            f"in {t['total_s']:.1f} s (panoramas {t['panoramas_s']:.1f} s, frames {t['frames_s']:.1f} s)")


TIME_BASES = ("start", "drive")  # how gsvloc run's time arguments count (--time-base)


def run_drive(dataset, out_dir: str | os.PathLike, values: Mapping[str, Any], *, store: Path | None = None,
              progress: bool = False, time_base: str = "start", store_read_only: bool = False,
              store_immutable: bool = False):
    """Localize a whole drive into ``out_dir`` (``gsvloc run``).

    Args:
        dataset: a dataset folder or a comma2k19 segment folder.
        values: SequenceOptions fields (nested groups as dicts).
        store: a SQLite panorama store to localize against (default: the dataset's panoramas).
        progress: progress bars.
        store_read_only: open the store read-only (``gsvloc batch``'s workers): the
            results are the same, but no view is cached in it.
        store_immutable: read-only and immutable (workers on a cluster's other hosts).
        time_base: how the times in ``values`` (``gps_outage_s``) count: "start",
            seconds from the drive's start (``Drive.t_start_s``, its first IMU
            sample), as :class:`~gsvloc.sequence.SequenceOptions` takes them; or
            "drive", seconds on the drive's own clock (``t_s`` in frames.csv and
            the TUM files), converted here to seconds from the start.

    Returns:
        The :class:`~gsvloc.sequence.SequenceResult`.

    Raises:
        InputError: an unknown option field, or no store at ``store``.
        ValueError: an option out of range, an unknown ``time_base``, or a GNSS
            outage that misses the drive altogether (most likely the other time base).
    """
    from gsvloc.sequence import SequenceOptions, localize_sequence, open_drive

    if time_base not in TIME_BASES:
        raise ValueError(f"run_drive: time_base must be one of {', '.join(TIME_BASES)} (got {time_base!r})")
    options = _options_from_dict(SequenceOptions, values)
    options.check()
    with open_store(store, read_only=store_read_only, immutable=store_immutable) as panoramas:
        drive = open_drive(dataset, options, panoramas=panoramas)
        if options.gps_outage_s is not None:
            t0, t1 = options.gps_outage_s
            if time_base == "drive":
                t0, t1 = t0 - drive.t_start_s, t1 - drive.t_start_s
                options = dataclasses.replace(options, gps_outage_s=(t0, t1))
            _check_outage(drive, (t0, t1), time_base)
        return localize_sequence(drive, options, out_dir=out_dir, progress=progress)


def _check_outage(drive, outage_from_start_s: tuple[float, float], time_base: str) -> None:
    """A GNSS outage must overlap the drive's GNSS log; one that misses it is the other time base's numbers."""
    t = drive.gps.t_s - drive.t_start_s
    if len(t) and (outage_from_start_s[1] < t[0] or outage_from_start_s[0] > t[-1]):
        given = outage_from_start_s if time_base == "start" else tuple(v + drive.t_start_s for v in outage_from_start_s)
        other = "drive" if time_base == "start" else "start"
        raise ValueError(f"gps_outage_s {given[0]:g}:{given[1]:g} (--time-base {time_base}) misses the drive's "
                         f"GNSS fixes, {t[0]:.1f} to {t[-1]:.1f} s from its start (t_s {drive.gps.t_s[0]:.3f} to "
                         f"{drive.gps.t_s[-1]:.3f} on its clock); for the other time base, use --time-base {other}")


def run_lines(summary: Mapping[str, Any], out_dir) -> list[str]:
    """What ``gsvloc run`` prints of a run's summary: frames and time, then per source its statuses and RMSE."""
    lines = [f"{summary['drive']}: {summary['frames_processed']} frames in {summary['elapsed_s']:.1f} s -> {out_dir}/"]
    for source, entry in summary["sources"].items():
        if not entry["rows"]:
            continue
        error = entry.get("error", {})
        rmse = f", horizontal RMSE {error['rmse_m']:.2f} m over {error['count']}" if error.get("count") else ""
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(entry["statuses"].items()))
        lines.append(f"  {source:<10} {statuses}{rmse}")
    return lines


_DEMO_NAMES = {"gps": "GPS alone", "streetview": "street view alone", "fused": "fused",
               "smoothed": "smoothed (offline)"}


def demo_lines(report) -> list[str]:
    """What ``gsvloc demo`` prints of a DemoReport: the stages' times, then the headline RMSE per source."""
    t = report.timings_s
    lines = [f"demo: {report.result.summary['frames_processed']} frames (facade textures: "
             f"{report.texture_source}); simulate {t['simulate_s']:.0f} s, "
             f"import {t['import_s']:.0f} s, localize {t['localize_s']:.0f} s; report in {report.run_dir}/",
             "horizontal RMSE (distance to the ground-truth polyline; time-aligned APE, its max; along and across "
             "the track):"]
    for source, h in report.headline().items():
        if h["rmse_m"] is None:
            lines.append(f"  {_DEMO_NAMES[source]:<18} no estimate")
            continue
        figures = [f"APE {_m(h['ape_rmse_m'])}, max {_m(h['ape_max_m'])}",
                   f"along {_m(h['along_rmse_m'])}, across {_m(h['cross_rmse_m'])}", f"{h['count']} estimates"]
        lines.append(f"  {_DEMO_NAMES[source]:<18} {h['rmse_m']:6.2f} m   ({'; '.join(figures)})")
    return lines


def _m(value) -> str:
    return "n/a" if value is None else f"{value:.2f} m"


def run_table(dataset, out_dir: Path, *, every: int, max_n: int, store: Path | None = None, max_frames: int = 0,
              progress: bool = False):
    """The paper's Table II over n = 1..max_n, written into ``out_dir`` (``gsvloc table``).

    Returns:
        ``(TableResult, files)``: the result and the paths of table.md, table.csv and table.json.
    """
    from gsvloc.table import reproduce_table, write_table

    with open_store(store) as panoramas:
        result = reproduce_table(dataset, every=every, ns=tuple(range(1, max_n + 1)), panoramas=panoramas,
                                 max_frames=max_frames, progress=progress)
    return result, write_table(result, out_dir)


def fetch_panoramas(store: str | os.PathLike, along: str | os.PathLike, values: Mapping[str, Any], *,
                    progress: bool = False):
    """Fetch the panoramas along a route into a store (``gsvloc fetch``).

    Args:
        store: the store file (created when missing); the images go into
            :func:`gsvloc.fetch.panorama_folder` of it.
        along: the route, as :func:`gsvloc.fetch.read_route` reads it.
        values: :class:`~gsvloc.fetch.FetchOptions` fields.
        progress: progress display.

    Returns:
        The :class:`~gsvloc.fetch.FetchReport`.

    Raises:
        InputError: an unknown option field, or an unreadable route or store.
        ValueError: an option out of range.
        ImportError: the source's library is missing (the message says ``pip install gsvloc[fetch]``).
    """
    from gsvloc.fetch import FetchOptions, fetch_along

    options = _options_from_dict(FetchOptions, values)
    options.check()
    return fetch_along(store, along, options, progress=progress)


__all__ = ["demo_lines", "fetch_panoramas", "open_store", "run_drive", "run_lines", "run_table", "simulate_drive",
           "simulate_line"]
