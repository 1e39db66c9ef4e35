"""The paper's Table II on a dataset: RMSE and std of street-view fixes over "min common panoramas" n.

For every ``every``-th frame of a drive, the frame is matched once
(:func:`gsvloc.localize.localize_frame_variants`) with a GPS prior (the fix
interpolated at the frame's time, with its reported accuracy, and the heading
of the course derived from the fixes), and each strategy and n solves its own
geometry on those matches:

- "Ceres full BA": ``method="bundle"``;
- "Ceres fixed-pose": ``method="fixed"``;
- "SciPy fixed-pose": ``method="fixed", solver="scipy"`` (least_squares on the
  same problem from the same start).

Each cell holds the RMSE and std of the distance from the "ok" fixes to the
ground-truth polyline (the paper's metric, :mod:`gsvloc.evaluate`), and how
many frames gave a fix. The fixed-pose strategy triangulates from at least two
panoramas, so its n = 1 column is n = 2 (said in the table's notes).

Convention:
    Metres; n is ``LocalizeOptions.min_common_panoramas``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gsvloc.evaluate import distance_to_polyline, error_stats
from gsvloc.io import InputError, write_bytes_atomic, write_json_atomic
from gsvloc.ins import course_from_fixes, enu_from_body
from gsvloc.localize import LocalizeOptions, Prior, localize_frame_variants, virtual_cam_angles
from gsvloc.progress import progress as show_progress
from gsvloc.report import write_csv_atomic

STRATEGIES = (
    ("Ceres full BA", {"method": "bundle", "solver": "ceres"}),
    ("Ceres fixed-pose", {"method": "fixed", "solver": "ceres"}),
    ("SciPy fixed-pose", {"method": "fixed", "solver": "scipy"}),
)
MIN_HEADING_SIGMA_DEG = 5.0  # the prior heading from a course is at least this uncertain


@dataclass(frozen=True)
class TableCell:
    """One strategy at one n: the fixes' errors and how many frames gave one."""

    strategy: str
    n: int
    num_frames: int
    num_ok: int
    rmse_m: float
    std_m: float
    median_m: float
    errors_m: np.ndarray = field(repr=False)
    median_time_ms: float = math.nan


@dataclass(frozen=True)
class TableResult:
    """The table: ``cells[(strategy, n)]``, the frames used and notes."""

    dataset: str
    frames: list[int]
    ns: tuple[int, ...]
    cells: dict[tuple[str, int], TableCell]
    notes: list[str]

    def markdown(self) -> str:
        header = "| strategy | " + " | ".join(f"n = {n}" for n in self.ns) + " |"
        lines = [f"Table II on {self.dataset}: RMSE / std of the distance to the ground-truth polyline (m), "
                 f"and fixes / frames, over {len(self.frames)} frames.", "", header,
                 "|---|" + "---|" * len(self.ns)]
        for strategy, _ in STRATEGIES:
            cells = []
            for n in self.ns:
                c = self.cells[(strategy, n)]
                value = "-" if c.num_ok == 0 else f"{c.rmse_m:.3f} / {c.std_m:.3f}"
                cells.append(f"{value} ({c.num_ok}/{c.num_frames})")
            lines.append(f"| {strategy} | " + " | ".join(cells) + " |")
        lines += [""] + [f"- {note}" for note in self.notes]
        return "\n".join(lines) + "\n"

    def rows(self) -> list[list[Any]]:
        return [[c.strategy, c.n, c.num_frames, c.num_ok, c.rmse_m, c.std_m, c.median_m, c.median_time_ms]
                for c in self.cells.values()]


CSV_COLUMNS = ["strategy", "n", "frames", "ok", "rmse_m", "std_m", "median_m", "median_time_ms"]


def gps_priors(drive, frames: Sequence[int]) -> list[Prior]:
    """A GPS prior per frame: the fix interpolated at its time and the course's heading, as a camera heading."""
    gps = drive.gps
    enu = drive.frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m).reshape(-1, 3)
    course = drive.course if drive.course is not None else course_from_fixes(gps, drive.frame)
    priors = []
    for i in frames:
        t = float(drive.frame_t[i])
        e = np.array([np.interp(t, gps.t_s, enu[:, k]) for k in range(2)])
        accuracy = float(np.interp(t, gps.t_s, gps.horizontal_accuracy_m))
        lat, lon, _ = drive.frame.to_geodetic(np.r_[e, 0.0])
        j = int(np.clip(np.searchsorted(course.t_s, t), 0, len(course.t_s) - 1))
        heading = None
        if course.speed_m_s[j] > 2.0:
            # The camera's heading with the device (level) along the course.
            enu_from_cam = enu_from_body(float(course.bearing_deg[j])) @ drive.cam_from_device.T
            heading = float(virtual_cam_angles(enu_from_cam)[0]) % 360.0
        priors.append(Prior(float(lat), float(lon), heading, max(accuracy, 1.0), MIN_HEADING_SIGMA_DEG))
    return priors


def reproduce_table(dataset, *, every: int = 10, ns: Sequence[int] = (1, 2, 3, 4), panoramas=None,
                    options: LocalizeOptions | Mapping[str, Any] | None = None, max_frames: int = 0,
                    progress: bool = False) -> TableResult:
    """Table II of the paper on a drive with images, panoramas, GNSS and a ground-truth route.

    Args:
        dataset: a :class:`gsvloc.Dataset` or its folder.
        every: localize every k-th frame.
        ns: the "min common panoramas" values.
        panoramas: a :class:`gsvloc.PanoramaStore` or list instead of the dataset's panoramas.
        options: base :class:`LocalizeOptions` (method, solver and n are set per cell).
        max_frames: use at most this many frames (0: all).
        progress: show a progress bar.

    Raises:
        InputError: the drive lacks images, panoramas, GNSS or ground truth.
        ValueError: bad arguments.
    """
    from gsvloc.sequence import open_drive

    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        raise ValueError(f"reproduce_table: every must be an integer >= 1 (got {every!r})")
    if not isinstance(max_frames, int) or isinstance(max_frames, bool) or max_frames < 0:
        raise ValueError(f"reproduce_table: max_frames must be an integer >= 0 (got {max_frames!r})")
    ns = tuple(int(n) for n in ns)
    if not ns or any(n < 1 for n in ns):
        raise ValueError(f"reproduce_table: ns must be integers >= 1 (got {ns!r})")
    base = LocalizeOptions.coerce(options, "reproduce_table")
    if max(ns) > base.num_panoramas:
        raise ValueError(f"reproduce_table: n = {max(ns)} exceeds num_panoramas = {base.num_panoramas}")
    drive = open_drive(dataset, panoramas=panoramas)
    if drive.image is None or drive.camera is None:
        raise InputError(f"reproduce_table: {drive.name} has no camera frames")
    if drive.panoramas is None:
        raise InputError(f"reproduce_table: {drive.name} has no panoramas")
    if drive.polyline_enu is None:
        raise InputError(f"reproduce_table: {drive.name} has no ground truth")
    frames = list(range(0, drive.num_frames, every))
    if max_frames:
        frames = frames[:max_frames]
    priors = gps_priors(drive, frames)
    cells_order = [(strategy, n) for strategy, _ in STRATEGIES for n in ns]
    cell_options = [LocalizeOptions.from_dict({**base.to_dict(), **fields, "min_common_panoramas": n})
                    for _, fields in STRATEGIES for n in ns]
    errors: dict[tuple[str, int], list[float]] = {(s, n): [] for s, _ in STRATEGIES for n in ns}
    times: dict[tuple[str, int], list[float]] = {key: [] for key in errors}
    for i, prior in show_progress(list(zip(frames, priors)), "table", "frame", enabled=progress):
        # One matching stage per frame; each cell solves its own geometry on the same matches.
        results = localize_frame_variants(drive.image(i), drive.panoramas, drive.camera, prior, cell_options)
        for key, result in zip(cells_order, results):
            times[key].append(result.timings_ms.get("geometry", math.nan))
            if result.ok:
                enu = drive.frame.to_enu(result.lat_deg, result.lon_deg, 0.0)
                errors[key].append(float(distance_to_polyline(enu[None, :2], drive.polyline_enu)[0][0]))
    cells = {}
    for (strategy, n), e in errors.items():
        stats = error_stats(e)
        cells[(strategy, n)] = TableCell(strategy, n, len(frames), stats.count, stats.rmse_m, stats.std_m,
                                         stats.median_m, np.array(e), float(np.nanmedian(times[(strategy, n)])))
    notes = ["prior: the GNSS fix interpolated at the frame's time (its reported accuracy) and the heading of the "
             "course from the fixes",
             "fixed-pose triangulates from at least 2 panoramas, so its n = 1 is n = 2",
             "std is the population std (ddof 0) of the errors; RMSE = sqrt(mean(err^2))"]
    return TableResult(drive.name, frames, ns, cells, notes)


def write_table(result: TableResult, out_dir: str | os.PathLike) -> dict[str, Path]:
    """``table.md``, ``table.csv`` and ``table.json`` in ``out_dir`` (each written atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"markdown": write_bytes_atomic(out / "table.md", result.markdown().encode()),
             "csv": write_csv_atomic(out / "table.csv", CSV_COLUMNS, result.rows())}
    files["json"] = write_json_atomic(out / "table.json", {
        "dataset": result.dataset, "frames": result.frames, "ns": list(result.ns), "notes": result.notes,
        "cells": [dict(zip(CSV_COLUMNS, [None if isinstance(v, float) and math.isnan(v) else v for v in row]))
                  for row in result.rows()]})
    return files


__all__ = ["CSV_COLUMNS", "STRATEGIES", "TableCell", "TableResult", "gps_priors", "reproduce_table", "write_table"]
