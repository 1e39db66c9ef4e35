"""Sample cleaning: which rows of a raw sensor log the filter may use (finite, times strictly increasing).

Convention:
    Times in seconds; rows are dropped, never reordered or interpolated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gsvloc.types import GnssCourse
from gsvloc.types import GpsFixes, ImuSamples


@dataclass(frozen=True)
class CleaningReport:
    """What :func:`clean_samples` dropped from a raw sensor log."""

    num_input: int
    num_non_finite: int  # rows with a NaN or inf
    num_duplicates: int  # rows with the time of an earlier kept row
    num_out_of_order: int  # rows earlier than the row before them
    kept: np.ndarray  # (num_input,) bool

    @property
    def num_kept(self) -> int:
        return int(self.kept.sum())


def clean_samples(t_s, *columns) -> CleaningReport:
    """Which rows of a raw log to keep so that times strictly increase and every value is finite.

    Rows are dropped, never reordered or interpolated: a row with a non-finite time or
    value; a row whose time equals the last kept time (a duplicate); a row whose time
    is earlier than the last kept time (out of order, e.g. a late packet).

    Args:
        t_s: (N,) times.
        columns: arrays with N rows (e.g. accel (N, 3), gyro (N, 3)).

    Returns:
        A :class:`CleaningReport` whose ``kept`` mask selects the rows.

    Raises:
        ValueError: a column with another number of rows.
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    n = len(t)
    finite = np.isfinite(t)
    for k, c in enumerate(columns):
        a = np.asarray(c, dtype=np.float64)
        if a.shape[:1] != (n,):
            raise ValueError(f"clean_samples: column {k} has {a.shape[:1]} rows, t_s has {n}")
        finite &= np.all(np.isfinite(a.reshape(n, -1)), axis=1)
    kept = np.zeros(n, bool)
    duplicates = out_of_order = 0
    last = -math.inf
    for i in np.flatnonzero(finite):
        if t[i] > last:
            kept[i] = True
            last = t[i]
        elif t[i] == last:
            duplicates += 1
        else:
            out_of_order += 1
    return CleaningReport(n, int(n - finite.sum()), duplicates, out_of_order, kept)


def cleaned_imu(imu: ImuSamples) -> tuple[ImuSamples, CleaningReport]:
    """An IMU log without the rows :func:`clean_samples` drops (the same object when it drops none)."""
    report = clean_samples(imu.t_s, imu.accel_m_s2, imu.gyro_rad_s)
    if report.num_kept == report.num_input:
        return imu, report
    k = report.kept
    return ImuSamples(imu.t_s[k], imu.accel_m_s2[k], imu.gyro_rad_s[k]), report


def cleaned_gps(gps: GpsFixes, course: GnssCourse | None) -> tuple[GpsFixes, GnssCourse | None, CleaningReport]:
    """GNSS fixes (and their row-aligned course, if any) without the rows :func:`clean_samples` drops."""
    report = clean_samples(gps.t_s, gps.lat_deg, gps.lon_deg, gps.alt_m, gps.horizontal_accuracy_m)
    if report.num_kept == report.num_input:
        return gps, course, report
    k = report.kept
    fixes = GpsFixes(gps.t_s[k], gps.lat_deg[k], gps.lon_deg[k], gps.alt_m[k], gps.horizontal_accuracy_m[k])
    if course is not None and len(course.t_s) == report.num_input:
        course = type(course)(course.t_s[k], course.speed_m_s[k], course.bearing_deg[k])
    return fixes, course, report


__all__ = ["CleaningReport", "clean_samples", "cleaned_gps", "cleaned_imu"]
