"""Sample cleaning: which rows of a raw sensor log the filter may use (finite, times strictly increasing,
IMU values physically plausible).

Convention:
    Times in seconds; rows are dropped, never reordered or interpolated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gsvloc.types import (IMU_MAX_ACCEL_M_S2, IMU_MAX_GYRO_RAD_S, GnssCourse, GpsFixes, ImuSamples,
                          implausible_imu_rows)


@dataclass(frozen=True)
class CleaningReport:
    """What :func:`clean_samples` dropped from a raw sensor log."""

    num_input: int
    num_non_finite: int  # rows with a NaN or inf
    num_duplicates: int  # rows with the time of an earlier kept row
    num_out_of_order: int  # rows earlier than the row before them
    kept: np.ndarray  # (num_input,) bool
    # IMU rows dropped as physically impossible (|accel| or |gyro| beyond the plausible), here or by the
    # reader before (then not in num_input): one message each, naming the file and line (or row)
    implausible: tuple[str, ...] = ()

    @property
    def num_kept(self) -> int:
        return int(self.kept.sum())

    @property
    def num_implausible(self) -> int:
        return len(self.implausible)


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


def cleaned_imu(imu: ImuSamples, *, max_accel_m_s2: float = IMU_MAX_ACCEL_M_S2,
                max_gyro_rad_s: float = IMU_MAX_GYRO_RAD_S, name: str = "imu",
                implausible: tuple[str, ...] = ()) -> tuple[ImuSamples, CleaningReport]:
    """An IMU log without the rows :func:`clean_samples` drops and without physically impossible rows.

    A row whose specific force has a norm beyond ``max_accel_m_s2`` or whose angular rate
    has a norm beyond ``max_gyro_rad_s`` (0: no limit) is dropped too, with a message
    naming ``name`` and the row (:func:`gsvloc.types.implausible_imu_rows`). The same
    object is returned when nothing is dropped.

    Args:
        imu: the log (:class:`gsvloc.types.ImuSamples`, or any object with its arrays).
        max_accel_m_s2, max_gyro_rad_s: the plausible norms (default 16 g and 2000 deg/s).
        name: the log's name in the messages (e.g. its file).
        implausible: messages of rows the reader already dropped, put first in the report.
    """
    report = clean_samples(imu.t_s, imu.accel_m_s2, imu.gyro_rad_s)
    kept = report.kept.copy()
    messages = list(implausible)
    t = np.asarray(imu.t_s, dtype=np.float64).reshape(-1)
    for row, reason in implausible_imu_rows(imu.accel_m_s2, imu.gyro_rad_s, max_accel_m_s2, max_gyro_rad_s):
        if kept[row]:  # a non-finite row is counted as such already
            kept[row] = False
            messages.append(f"{name} row {row} (t_s {t[row]!r}): {reason}")
    report = CleaningReport(report.num_input, report.num_non_finite, report.num_duplicates,
                            report.num_out_of_order, kept, tuple(messages))
    if report.num_kept == report.num_input:
        return imu, report
    k = report.kept
    return ImuSamples(t[k], np.asarray(imu.accel_m_s2)[k], np.asarray(imu.gyro_rad_s)[k]), report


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
