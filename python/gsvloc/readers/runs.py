"""Reader of a run's ``frames.csv`` (written by :func:`gsvloc.localize_sequence`) into estimates per source.

Convention:
    Rows are the run's estimates: ``t_s`` seconds on the drive's clock,
    WGS-84 (lat_deg, lon_deg, alt_m); an empty cell is NaN.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from gsvloc.io import InputError
from gsvloc.types import GeoPositions

RUN_FRAMES_COLUMNS = ("t_s", "source", "status", "lat_deg", "lon_deg", "alt_m")  # required, any order
USED_STATUSES = ("ok", "coasting")  # rows whose position is an estimate


def read_run_estimates(path: str | Path) -> dict[str, GeoPositions]:
    """The estimates of each source of a run's ``frames.csv``.

    Args:
        path: the run's ``frames.csv``.

    Returns:
        ``{source: GeoPositions}``, sources in alphabetical order, each with its
        rows of status "ok" or "coasting" and a finite latitude, in file order.
        A source without such a row is left out.

    Raises:
        InputError: naming the file for a missing column, and its line for a
            cell of ``t_s``, ``lat_deg``, ``lon_deg`` or ``alt_m`` that is not a number.
    """
    rows = []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = set(RUN_FRAMES_COLUMNS) - set(reader.fieldnames or [])
        if missing:
            raise InputError(f"{path}: missing column(s) {', '.join(sorted(missing))}")
        for row in reader:
            try:
                rows.append((row["source"], row["status"], float(row["t_s"]), float(row["lat_deg"] or "nan"),
                             float(row["lon_deg"] or "nan"), float(row["alt_m"] or "nan")))
            except ValueError as exc:
                raise InputError(f"{path} line {reader.line_num}: {exc}") from None
    estimates = {}
    for source in sorted({r[0] for r in rows}):
        kept = [r for r in rows if r[0] == source and r[1] in USED_STATUSES and np.isfinite(r[3])]
        if kept:
            estimates[source] = GeoPositions(*(np.array(v) for v in list(zip(*kept))[2:]))
    return estimates
