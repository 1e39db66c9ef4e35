"""Readers of the tables of gsvloc's dataset format v1 (docs/dataset-format.md).

Each ``parse_*_csv`` takes the file's text and its name for error messages and
returns gsvloc's types; the checks name the file, line and column of the first
problem (:mod:`gsvloc.readers.table`).

Convention:
    Times ``t_s`` are seconds on the recording's own clock. Geodetic order is
    (lat_deg, lon_deg, alt_m) on WGS-84. Quaternions are (w, x, y, z). IMU axes
    are the device's (x forward, y right, z down). Frames and angles are defined
    in docs/conventions.md and docs/dataset-format.md.
"""

from __future__ import annotations

import math
import re
from pathlib import Path, PurePosixPath
from typing import Any, Sequence

import numpy as np

from gsvloc.io import InputError
from gsvloc.readers.table import QUAT_NORM_TOLERANCE, Table, _first_bad, parse_csv, read_text
from gsvloc.types import (
    IMU_MAX_ACCEL_M_S2,
    IMU_MAX_GYRO_RAD_S,
    PANORAMA_COLUMNS,
    FrameRecord,
    GeoPoses,
    GpsFixes,
    ImuSamples,
    PanoramaRecord,
    PanoramaTruth,
    PoseSeries,
    implausible_imu_rows,
)

# Required columns of each dataset table and the type of their cells (docs/dataset-format.md).
FRAMES_COLUMNS: dict[str, type] = {"frame": int, "t_s": float, "file": str}
IMU_COLUMNS: dict[str, type] = dict.fromkeys(
    ["t_s", "ax_m_s2", "ay_m_s2", "az_m_s2", "gx_rad_s", "gy_rad_s", "gz_rad_s"], float)
GPS_COLUMNS: dict[str, type] = dict.fromkeys(["t_s", "lat_deg", "lon_deg", "alt_m", "horizontal_accuracy_m"], float)
ARKIT_COLUMNS: dict[str, type] = dict.fromkeys(["t_s", "px_m", "py_m", "pz_m", "qw", "qx", "qy", "qz"], float)
GROUND_TRUTH_COLUMNS: dict[str, type] = {
    "frame": int,
    **dict.fromkeys(["t_s", "lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg"], float),
}
POLYLINE_COLUMNS: dict[str, type] = {"lat_deg": float, "lon_deg": float}
PANORAMAS_COLUMNS: dict[str, type] = {
    name: str if name in ("pano_id", "file", "captured") else float for name in PANORAMA_COLUMNS}
PANORAMAS_TRUTH_COLUMNS: dict[str, type] = {**PANORAMAS_COLUMNS, "outlier": int}

_CAPTURED = re.compile(r"([0-9]{4}-(0[1-9]|1[0-2])(-(0[1-9]|[12][0-9]|3[01]))?)?")


def _is_relative_file(name: str) -> bool:
    path = PurePosixPath(name)
    return bool(name) and not path.is_absolute() and ".." not in path.parts


def _require_files(table: Table, folder: Path | None) -> None:
    """Check the ``file`` column: relative names inside the folder, existing when ``folder`` is given."""
    files = table["file"]
    table.require("file", [_is_relative_file(f) for f in files],
                  "is not a file name relative to the folder (it is empty, absolute or has '..')")
    if folder is not None:
        table.require("file", [(folder / f).is_file() for f in files], f"does not exist in {folder}")


def parse_frames_csv(text: str, name: str = "frames.csv", folder: Path | None = None) -> list[FrameRecord]:
    """Parse ``frames.csv``: frame 0, 1, 2, ... in order, increasing t_s, image file names.

    Args:
        text: the file's text; name: its name in error messages.
        folder: the ``frames/`` folder; when given, every file must exist in it
            (whether it decodes is checked when the image is read).

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    table = parse_csv(text, name, FRAMES_COLUMNS)
    table.require("frame", table["frame"] == np.arange(len(table)),
                  "is out of order (frames are numbered 0, 1, 2, ... row by row)")
    table.require_increasing("t_s")
    _require_files(table, folder)
    return [FrameRecord(int(f), float(t), file) for f, t, file in zip(table["frame"], table["t_s"], table["file"])]


def parse_imu_csv(text: str, name: str = "imu.csv", *, max_accel_m_s2: float = IMU_MAX_ACCEL_M_S2,
                  max_gyro_rad_s: float = IMU_MAX_GYRO_RAD_S) -> ImuSamples:
    """Parse ``imu.csv`` (specific force and angular rate in the device frame).

    Rows that no IMU can have measured are dropped (see :func:`parse_imu_csv_checked`,
    which also says which).

    Convention:
        Device axes x forward, y right, z down; accel in m/s^2 (at rest, level:
        (0, 0, -9.81)), gyro in rad/s.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    return parse_imu_csv_checked(text, name, max_accel_m_s2=max_accel_m_s2, max_gyro_rad_s=max_gyro_rad_s)[0]


def parse_imu_csv_checked(text: str, name: str = "imu.csv", *, max_accel_m_s2: float = IMU_MAX_ACCEL_M_S2,
                          max_gyro_rad_s: float = IMU_MAX_GYRO_RAD_S) -> tuple[ImuSamples, tuple[str, ...]]:
    """Parse ``imu.csv`` and drop the rows that no IMU can have measured, saying which.

    A row whose specific force has a norm beyond ``max_accel_m_s2`` or whose angular
    rate has a norm beyond ``max_gyro_rad_s`` is a corrupt record (a bit flip, a unit
    slip), not a measurement: the row is dropped, and reported, rather than failing
    the whole log or reaching the filter. The times of all rows, dropped ones
    included, must still increase.

    Args:
        text: the file's text; name: its name in the reports and errors.
        max_accel_m_s2: the largest plausible norm of the specific force, m/s^2
            (default 16 g, the largest range of phone accelerometers); 0: no limit.
        max_gyro_rad_s: the largest plausible norm of the angular rate, rad/s
            (default 2000 deg/s, the largest range of phone gyroscopes); 0: no limit.

    Returns:
        The samples kept, and one message per dropped row naming the file, its line
        and the columns, e.g. ``imu.csv line 1502, columns ax_m_s2..az_m_s2:
        |accel| = 1e+06 m/s^2 is beyond the plausible 156.9 m/s^2``.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    for limit_name, limit in (("max_accel_m_s2", max_accel_m_s2), ("max_gyro_rad_s", max_gyro_rad_s)):
        if isinstance(limit, bool) or not (isinstance(limit, (int, float)) and math.isfinite(limit) and limit >= 0):
            raise ValueError(f"parse_imu_csv: {limit_name} must be a finite number >= 0, 0 for no limit "
                             f"(got {limit!r})")
    table = parse_csv(text, name, IMU_COLUMNS)
    table.require_increasing("t_s")
    accel = table.stack("ax_m_s2", "ay_m_s2", "az_m_s2")
    gyro = table.stack("gx_rad_s", "gy_rad_s", "gz_rad_s")
    keep = np.ones(len(table), bool)
    messages = []
    for row, reason in implausible_imu_rows(accel, gyro, max_accel_m_s2, max_gyro_rad_s):
        columns = "ax_m_s2..az_m_s2" if reason.startswith(("accel", "|accel|")) else "gx_rad_s..gz_rad_s"
        if ";" in reason:
            columns = "ax_m_s2..gz_rad_s"
        messages.append(f"{name} line {table.lines[row]}, columns {columns}: {reason}")
        keep[row] = False
    return ImuSamples(table["t_s"][keep], accel[keep], gyro[keep]), tuple(messages)


def parse_gps_csv(text: str, name: str = "gps.csv") -> GpsFixes:
    """Parse ``gps.csv``: increasing t_s, lat/lon in range, positive horizontal accuracy.

    Convention:
        WGS-84 (lat_deg, lon_deg, alt_m); ``horizontal_accuracy_m`` is a 1-sigma
        horizontal accuracy in metres.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    table = parse_csv(text, name, GPS_COLUMNS)
    table.require_increasing("t_s")
    table.require_lat_lon()
    table.require("horizontal_accuracy_m", table["horizontal_accuracy_m"] > 0, "is not positive")
    return GpsFixes(table["t_s"], table["lat_deg"], table["lon_deg"], table["alt_m"], table["horizontal_accuracy_m"])


def parse_arkit_csv(text: str, name: str = "arkit.csv") -> PoseSeries:
    """Parse ``arkit.csv`` into ``PoseSeries(frame="arkit")`` (``world_from_camera``).

    Convention:
        ARKit axes: world y up (gravity aligned, heading arbitrary), camera x
        right, y up, z backwards. Quaternion (qw, qx, qy, qz) must be unit to
        QUAT_NORM_TOLERANCE; PoseSeries normalises it.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    table = parse_csv(text, name, ARKIT_COLUMNS)
    table.require_increasing("t_s")
    quat = table.stack("qw", "qx", "qy", "qz")
    norm = np.linalg.norm(quat, axis=1)
    row = _first_bad(np.abs(norm - 1.0) <= QUAT_NORM_TOLERANCE)
    if row is not None:
        raise table.error(row, "qw..qz", f"the quaternion has norm {norm[row]:.6g}, not 1 "
                                         f"(tolerance {QUAT_NORM_TOLERANCE:g})")
    return PoseSeries(table["t_s"], table.stack("px_m", "py_m", "pz_m"), quat, frame="arkit")


def parse_ground_truth_csv(text: str, name: str = "ground_truth.csv", num_frames: int | None = None) -> GeoPoses:
    """Parse ``ground_truth.csv``: the true phone-camera pose at each frame.

    Args:
        text: the file's text; name: its name in error messages.
        num_frames: the number of frames in ``frames.csv``; when given, every
            ``frame`` must be one of them.

    Convention:
        ``enu_from_cam = gsvloc.enu_from_virtual_cam(heading_deg, pitch_deg, roll_deg)``;
        position of the camera centre in WGS-84.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    table = parse_csv(text, name, GROUND_TRUTH_COLUMNS)
    table.require("frame", table["frame"] >= 0, "is negative")
    if num_frames is not None:
        table.require("frame", table["frame"] < num_frames, f"is not a frame of frames.csv (it has {num_frames})")
    table.require_increasing("t_s")
    table.require_lat_lon()
    return GeoPoses(**{column: table[column] for column in GROUND_TRUTH_COLUMNS})


def parse_polyline_csv(text: str, name: str = "ground_truth_polyline.csv") -> np.ndarray:
    """Parse ``ground_truth_polyline.csv`` into a (M, 2) float64 array of (lat_deg, lon_deg), M >= 2.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    table = parse_csv(text, name, POLYLINE_COLUMNS)
    if len(table) < 2:
        raise InputError(f"{name}: a polyline needs at least 2 vertices (got {len(table)})")
    table.require_lat_lon()
    return table.stack("lat_deg", "lon_deg")


def parse_panorama_table(text: str, name: str, optional: Sequence[str] = ()) -> Table:
    """Parse a panorama metadata CSV (the columns of ``panoramas.csv``) into a checked Table.

    The checks and messages are those of :func:`parse_panoramas_csv`, except that the
    float columns named in ``optional`` may be absent or have empty cells, which
    become NaN (e.g. ``alt_m``: Street View metadata has no altitude), and that a
    missing ``captured`` column means no date is known.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    header = {cell.strip() for cell in text.split("\n", 1)[0].rstrip("\r").split(",")}
    columns = {c: k for c, k in PANORAMAS_COLUMNS.items()
               if (c not in optional and c != "captured") or c in header}
    table = parse_csv(text, name, {c: ("optional" if c in optional else k) for c, k in columns.items()})
    for column in optional:
        if column not in table.columns:
            table.columns[column] = np.full(len(table), np.nan)
    if "captured" not in table.columns:  # no capture dates: unknown
        table.columns["captured"] = [""] * len(table)
    _panorama_records(table, None, validate_only=True)
    return table


def _panorama_records(table: Table, folder: Path | None, validate_only: bool = False) -> list[PanoramaRecord]:
    ids = table["pano_id"]
    table.require("pano_id", [bool(i) for i in ids], "is empty")
    seen: set[str] = set()
    first = []
    for pano_id in ids:
        first.append(pano_id not in seen)
        seen.add(pano_id)
    table.require("pano_id", first, "appears on an earlier row")
    _require_files(table, folder)
    table.require_lat_lon()
    table.require("captured", [_CAPTURED.fullmatch(c) is not None for c in table["captured"]],
                  "is not an ISO 8601 date (YYYY-MM or YYYY-MM-DD) or empty")
    if validate_only:
        return []
    rows: list[dict[str, Any]] = [{column: table[column][i] if kind is str else float(table[column][i])
                                   for column, kind in PANORAMAS_COLUMNS.items()} for i in range(len(table))]
    return [PanoramaRecord(**row) for row in rows]


def parse_panoramas_csv(text: str, name: str = "panoramas/panoramas.csv",
                        folder: Path | None = None) -> list[PanoramaRecord]:
    """Parse ``panoramas/panoramas.csv``: the panorama metadata the localizer sees.

    Args:
        text: the file's text; name: its name in error messages.
        folder: the ``panoramas/`` folder; when given, every file must exist in it.

    Convention:
        WGS-84 position of the panorama's camera centre; ``heading_deg`` of its
        centre column, clockwise from north; ``pitch_deg``/``roll_deg`` the tilt
        of the sphere (docs/dataset-format.md).

    Raises:
        InputError: naming the file, line and column of the first problem: an
            empty or repeated pano_id, a bad file, lat/lon out of range, a
            ``captured`` that is not YYYY-MM[-DD].
    """
    return _panorama_records(parse_csv(text, name, PANORAMAS_COLUMNS), folder)


def parse_panoramas_truth_csv(text: str, name: str = "panoramas_truth.csv", folder: Path | None = None,
                              pano_ids: Sequence[str] | None = None) -> PanoramaTruth:
    """Parse ``panoramas_truth.csv``: the columns of panoramas.csv plus ``outlier`` (0 or 1).

    Args:
        text: the file's text; name: its name in error messages.
        folder: the ``panoramas/`` folder; when given, every file must exist in it.
        pano_ids: the ids of ``panoramas.csv``; when given, every id must be one of them.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    table = parse_csv(text, name, PANORAMAS_TRUTH_COLUMNS)
    records = _panorama_records(table, folder)
    table.require("outlier", np.isin(table["outlier"], (0, 1)), "is not 0 or 1")
    if pano_ids is not None:
        known = set(pano_ids)
        table.require("pano_id", [i in known for i in table["pano_id"]], "is not a pano_id of panoramas.csv")
    return PanoramaTruth(records, table["outlier"] == 1)


def read_arkit_csv(path: str | Path) -> PoseSeries:
    """Read a dataset's ``arkit.csv`` (see :func:`parse_arkit_csv`); errors name ``path``."""
    return parse_arkit_csv(read_text(path), str(path))
