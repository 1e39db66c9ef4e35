"""Readers: the tables of gsvloc's dataset format and real recording formats, into gsvloc's types.

Two tokenizers feed one cell parser and one :class:`Table`, so every text
file reports problems the same way: ``FILE line L, column C: what is wrong``
(lines are 1-based, a CSV header is line 1).

- CSV tables of docs/dataset-format.md (``parse_*_csv``): a header line,
  required columns in any order, extra columns ignored.
- Whitespace-separated numeric logs with ``#`` comment lines: the ARKit Data
  Logger's ``ARKit_camera_pose.txt`` and KITTI odometry ``poses.txt`` and
  ``times.txt``.
- comma2k19 segments (:func:`read_comma2k19`): extension-less NumPy arrays.

Convention:
    Times ``t_s`` are seconds on the recording's own clock. Geodetic order is
    (lat_deg, lon_deg, alt_m) on WGS-84; local work is ENU (x east, y north,
    z up) about a stated :class:`gsvloc.geo.LocalFrame`. Quaternions are
    (w, x, y, z), Hamilton, unit, and rotate vectors actively:
    ``v_world = R(q) v_sensor`` for a ``world_from_sensor`` pose. IMU axes are
    the device's (x forward, y right, z down). Frames and angles are defined in
    docs/conventions.md and docs/dataset-format.md.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Mapping, Sequence

import numpy as np
import pymap3d

from gsvloc.geo import LocalFrame
from gsvloc.geometry import quat_wxyz_from_rotation, rotation_from_quat_wxyz  # re-exported: gsvloc.readers.*
from gsvloc.io import InputError
from gsvloc.types import (
    PANORAMA_COLUMNS,
    FrameRecord,
    GeoPoses,
    GpsFixes,
    ImuSamples,
    PanoramaRecord,
    PoseSeries,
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

# Fields of the whitespace-separated logs, in file order.
KITTI_POSE_FIELDS = ("r11", "r12", "r13", "tx", "r21", "r22", "r23", "ty", "r31", "r32", "r33", "tz")
ARKIT_LOGGER_FIELDS = ("timestamp_ns", *KITTI_POSE_FIELDS)

QUAT_NORM_TOLERANCE = 1e-3  # |norm - 1| accepted in a file, as by PoseSeries
ROTATION_TOLERANCE = 1e-4  # max |R^T R - I| accepted in a file; logs print 6-7 significant digits

_INTEGER = re.compile(r"[+-]?[0-9]+")
_CAPTURED = re.compile(r"([0-9]{4}-(0[1-9]|1[0-2])(-(0[1-9]|[12][0-9]|3[01]))?)?")


def _parse_float(cell: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        value = None
    if value is None or "_" in cell:  # float() also takes "1_000"
        raise ValueError(f"{cell!r} is not a number")
    if not math.isfinite(value):
        raise ValueError(f"{cell!r} is not finite")
    return value


def _parse_int(cell: str) -> int:
    if not _INTEGER.fullmatch(cell):
        raise ValueError(f"{cell!r} is not an integer")
    value = int(cell)
    if abs(value) >= 2 ** 63:
        raise ValueError(f"{cell!r} is out of the range of a 64-bit integer")
    return value


def _parse_optional_float(cell: str) -> float:
    return math.nan if cell == "" else _parse_float(cell)


_CELL_PARSERS = {float: _parse_float, int: _parse_int, str: str, "optional": _parse_optional_float}


def _first_bad(ok) -> int | None:
    """Index of the first False in ``ok``, or None."""
    bad = np.flatnonzero(~np.asarray(ok, dtype=bool))
    return int(bad[0]) if bad.size else None


@dataclass(frozen=True, eq=False)
class Table:
    """The parsed columns of one text file, with the file line of every row.

    Convention:
        ``columns`` maps a column name to a (N,) float64 or int64 array, or to
        a list of N stripped strings. ``lines[i]`` is the 1-based line of row i.
    """

    name: str
    lines: np.ndarray
    columns: dict

    def __len__(self) -> int:
        return len(self.lines)

    def __getitem__(self, column: str):
        return self.columns[column]

    def stack(self, *columns: str) -> np.ndarray:
        """(N, len(columns)) float64 array of the named columns."""
        return np.column_stack([self.columns[c] for c in columns])

    def error(self, row: int, column: str, message: str) -> InputError:
        """An InputError naming this file, the line of ``row`` and ``column``."""
        return InputError(f"{self.name} line {self.lines[row]}, column {column}: {message}")

    def require(self, column: str, ok, problem: str) -> None:
        """Raise at the first row where ``ok`` is False, quoting the cell: ``'<cell>' <problem>``."""
        row = _first_bad(ok)
        if row is not None:
            value = self.columns[column][row]
            raise self.error(row, column, f"{value if isinstance(value, str) else value.item()!r} {problem}")

    def require_increasing(self, column: str = "t_s") -> None:
        """Raise at the first row whose value is not greater than the row before's."""
        self.require(column, np.r_[True, np.diff(self.columns[column]) > 0],
                     "is not greater than the value on the row before")

    def require_lat_lon(self) -> None:
        """Raise at the first latitude outside [-90, 90] or longitude outside [-180, 180]."""
        for column, limit in (("lat_deg", 90.0), ("lon_deg", 180.0)):
            self.require(column, np.abs(self.columns[column]) <= limit, f"is outside [-{limit:g}, {limit:g}]")


def _table(name: str, header: Sequence[str], rows: Sequence[tuple[int, Sequence[str]]],
           columns: Mapping[str, type]) -> Table:
    """Parse the required ``columns`` out of tokenized ``rows`` of (line, cells), in file order."""
    for column in columns:
        if column not in header:
            raise InputError(f"{name} line 1, column {column}: missing (the header has {', '.join(header)})")
    parsers = [(column, header.index(column), _CELL_PARSERS[kind]) for column, kind in columns.items()]
    values: dict[str, list] = {column: [] for column in columns}
    for line, cells in rows:
        for column, j, parse in parsers:
            try:
                values[column].append(parse(cells[j]))
            except ValueError as exc:
                raise InputError(f"{name} line {line}, column {column}: {exc}") from None
    arrays = {column: values[column] if kind is str else
              np.array(values[column], dtype=np.float64 if kind == "optional" else np.dtype(kind))
              for column, kind in columns.items()}
    return Table(name, np.array([line for line, _ in rows], dtype=np.int64), arrays)


def parse_csv(text: str, name: str, columns: Mapping[str, type]) -> Table:
    """Parse a dataset CSV table: one header line, comma separated, no quoting.

    Args:
        text: the file's text.
        name: the file's name in error messages (e.g. ``imu.csv``).
        columns: required column names and their cell type (float, int or str).
            Other columns of the file are ignored.

    Raises:
        InputError: naming the file, the line and the column of the first problem:
            an empty file, a duplicate or missing column, a row with the wrong
            number of fields (blank lines included), a cell that is not a
            number, not finite or not an integer.
    """
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    lines = [line[:-1] if line.endswith("\r") else line for line in lines]
    if not lines:
        raise InputError(f"{name} line 1: the file is empty (expected a header with {', '.join(columns)})")
    header = [cell.strip() for cell in lines[0].split(",")]
    for j, column in enumerate(header):
        if column in header[:j]:
            raise InputError(f"{name} line 1, column {column}: the column appears twice")
    rows = []
    for line, row_text in enumerate(lines[1:], start=2):
        cells = [cell.strip() for cell in row_text.split(",")]
        if len(cells) != len(header):
            raise InputError(f"{name} line {line}: {len(cells)} fields, but the header has {len(header)}")
        rows.append((line, cells))
    return _table(name, header, rows, columns)


def _parse_whitespace(text: str, name: str, fields: Sequence[str]) -> Table:
    """Parse numeric rows separated by whitespace; blank lines and ``#`` lines are skipped."""
    rows = []
    for line, row_text in enumerate(text.split("\n"), start=1):
        cells = row_text.split()
        if not cells or cells[0].startswith("#"):
            continue
        if len(cells) != len(fields):
            raise InputError(f"{name} line {line}: {len(cells)} values, expected {len(fields)} "
                             f"({' '.join(fields)})")
        rows.append((line, cells))
    return _table(name, list(fields), rows, dict.fromkeys(fields, float))


def read_text(path: str | Path, name: str | None = None) -> str:
    """The UTF-8 text of ``path`` (a leading BOM is dropped).

    Raises:
        InputError: naming ``name`` (default: the path) when the file cannot be
            read or is not UTF-8 (with the line of the first bad byte).
    """
    name = str(path) if name is None else name
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"{name}: cannot read {path} ({exc.strerror})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(f"{name} line {line}: not UTF-8 text ({exc.reason})") from None


def _require_rotations(table: Table, rotation: np.ndarray) -> None:
    """Raise at the first row whose 3x3 block is not a proper rotation to ROTATION_TOLERANCE."""
    error = np.abs(np.swapaxes(rotation, -1, -2) @ rotation - np.eye(3)).max(axis=(-2, -1), initial=0.0)
    row = _first_bad(error <= ROTATION_TOLERANCE)
    if row is not None:
        raise table.error(row, "r11..r33", f"the rotation is not orthonormal (max |R^T R - I| = {error[row]:.3g}, "
                                           f"tolerance {ROTATION_TOLERANCE:g})")
    row = _first_bad(np.linalg.det(rotation) > 0)
    if row is not None:
        raise table.error(row, "r11..r33", "the rotation has determinant -1 (a reflection)")


# ---------------------------------------------------------------------------------------------
# Dataset format v1 tables (docs/dataset-format.md)


@dataclass(frozen=True, eq=False)
class PanoramaTruth:
    """The true panorama metadata of a simulated dataset (``panoramas_truth.csv``).

    Convention:
        ``records[i]`` has the columns of ``panoramas.csv`` with true values;
        ``outlier`` is a (N,) bool array, True where the simulator injected a
        metre-scale metadata error into ``panoramas.csv``.
    """

    records: list[PanoramaRecord]
    outlier: np.ndarray

    def __post_init__(self):
        outlier = np.asarray(self.outlier, dtype=bool)
        if outlier.shape != (len(self.records),):
            raise ValueError(f"PanoramaTruth: outlier must have shape ({len(self.records)},) (got {outlier.shape})")
        object.__setattr__(self, "outlier", outlier)

    def __len__(self) -> int:
        return len(self.records)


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


def parse_imu_csv(text: str, name: str = "imu.csv") -> ImuSamples:
    """Parse ``imu.csv`` (specific force and angular rate in the device frame).

    Convention:
        Device axes x forward, y right, z down; accel in m/s^2 (at rest, level:
        (0, 0, -9.81)), gyro in rad/s.

    Raises:
        InputError: naming the file, line and column of the first problem.
    """
    table = parse_csv(text, name, IMU_COLUMNS)
    table.require_increasing("t_s")
    return ImuSamples(table["t_s"], table.stack("ax_m_s2", "ay_m_s2", "az_m_s2"),
                      table.stack("gx_rad_s", "gy_rad_s", "gz_rad_s"))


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
    return [PanoramaRecord(**{column: table[column][i] if kind is str else float(table[column][i])
                              for column, kind in PANORAMAS_COLUMNS.items()})
            for i in range(len(table))]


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


# ---------------------------------------------------------------------------------------------
# ARKit Data Logger and KITTI odometry


def _read_pose_rows(path: str | Path, fields: Sequence[str]) -> tuple[Table, np.ndarray, np.ndarray]:
    """Parse a whitespace log of row-major 3x4 ``[R | t]`` rows: (table, rotations, translations)."""
    table = _parse_whitespace(read_text(path), str(path), fields)
    matrix = table.stack(*KITTI_POSE_FIELDS).reshape(-1, 3, 4)
    _require_rotations(table, matrix[:, :, :3])
    return table, matrix[:, :, :3], matrix[:, :, 3]


def read_arkit_logger(path: str | Path) -> PoseSeries:
    """Read ``ARKit_camera_pose.txt`` of the ARKit Data Logger (PyojinKim/ARKit-Data-Logger).

    Each non-comment line is ``timestamp_ns r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz``:
    the row-major 3x4 ``world_from_camera`` transform (``ARCamera.transform``).
    Lines starting with ``#`` and blank lines are skipped.

    Args:
        path: the log file.

    Returns:
        ``PoseSeries(frame="arkit")``: ``t_s = timestamp_ns / 1e9`` (the device's
        clock), camera centres in metres and unit quaternions of the rotations.

    Convention:
        ARKit axes: world y up (gravity aligned, heading arbitrary), camera x
        right, y up, z backwards. Quaternions (w, x, y, z), w >= 0.

    Raises:
        InputError: naming the file, line and column of the first problem: a
            wrong number of values, a value that is not a finite number, a
            non-increasing timestamp, or a rotation that is not orthonormal to
            ROTATION_TOLERANCE or is a reflection.
    """
    table, rotation, translation = _read_pose_rows(path, ARKIT_LOGGER_FIELDS)
    table.require_increasing("timestamp_ns")
    return PoseSeries(table["timestamp_ns"] / 1e9, translation, quat_wxyz_from_rotation(rotation), frame="arkit")


def read_kitti_poses(poses_path: str | Path, times_path: str | Path | None = None, *,
                     rate_hz: float = 10.0) -> PoseSeries:
    """Read KITTI odometry ground truth (``poses/NN.txt``, optionally ``times.txt``).

    Args:
        poses_path: one row-major 3x4 ``[R | t]`` per line (12 values), mapping
            camera-frame points of frame i into the frame-0 camera frame.
        times_path: one time in seconds per line, as many as poses. Without it,
            ``t_s = i / rate_hz``.
        rate_hz: the nominal frame rate used when ``times_path`` is None.

    Returns:
        ``PoseSeries(frame="kitti")``: ``cam0_from_cam_i`` positions (metres) and
        unit quaternions (w, x, y, z), w >= 0.

    Convention:
        KITTI camera axes = OpenCV: x right, y down, z forward; the world is the
        first camera frame.

    Raises:
        InputError: naming the file and line of the first problem (see
            :func:`read_arkit_logger`), or when the two files disagree in length.
    """
    _, rotation, translation = _read_pose_rows(poses_path, KITTI_POSE_FIELDS)
    if times_path is None:
        t_s = np.arange(len(rotation)) / rate_hz
    else:
        times = _parse_whitespace(read_text(times_path), str(times_path), ("t_s",))
        times.require_increasing("t_s")
        if len(times) != len(rotation):
            raise InputError(f"{times_path}: {len(times)} times for {len(rotation)} poses in {poses_path}")
        t_s = times["t_s"]
    return PoseSeries(t_s, translation, quat_wxyz_from_rotation(rotation), frame="kitti")


# ---------------------------------------------------------------------------------------------
# comma2k19


@dataclass(frozen=True, eq=False)
class SpeedSamples:
    """Scalar speeds over time (e.g. the CAN vehicle speed), as read by :func:`read_comma2k19`.

    Convention:
        ``t_s`` (N,) increasing seconds; ``speed_m_s`` (N,) metres per second.
    """

    t_s: np.ndarray
    speed_m_s: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True, eq=False)
class GnssCourse:
    """A GNSS receiver's course over ground, row-aligned with its fixes.

    Convention:
        ``t_s`` (N,) seconds; ``speed_m_s`` (N,) horizontal speed; ``bearing_deg``
        (N,) direction of travel, clockwise from true north.
    """

    t_s: np.ndarray
    speed_m_s: np.ndarray
    bearing_deg: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)


def _enu_from_ecef(lat_deg, lon_deg) -> np.ndarray:
    """(..., 3, 3) rotations taking ECEF vectors to the local ENU axes at (lat_deg, lon_deg)."""
    lat, lon = np.broadcast_arrays(np.radians(lat_deg), np.radians(lon_deg))
    return np.stack([
        np.stack([-np.sin(lon), np.cos(lon), np.zeros_like(lat)], axis=-1),
        np.stack([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)], axis=-1),
        np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1),
    ], axis=-2)


def _virtual_cam_angles_deg(enu_from_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(heading, pitch, roll) in degrees with ``enu_from_virtual_cam(h, p, r) == enu_from_cam``."""
    right, forward = enu_from_cam[..., :, 0], enu_from_cam[..., :, 2]
    heading = np.arctan2(forward[..., 0], forward[..., 1])
    pitch = np.arctan2(forward[..., 2], np.hypot(forward[..., 0], forward[..., 1]))
    level_right = np.stack([np.cos(heading), -np.sin(heading), np.zeros_like(heading)], axis=-1)
    level_down = -np.cross(level_right, forward)
    roll = np.arctan2(np.sum(level_down * right, axis=-1), np.sum(level_right * right, axis=-1))
    return np.degrees(heading), np.degrees(pitch), np.degrees(roll)


@dataclass(frozen=True, eq=False)
class Comma2k19Reference:
    """comma2k19's reference trajectory (``global_pose/``): the device pose at each video frame.

    Convention:
        ``t_s`` (N,) device boot seconds, the clock of the segment's logs.
        ``ecef_m`` (N, 3) device position in WGS-84 ECEF metres; ``lat_deg``,
        ``lon_deg``, ``alt_m`` (N,) the same in geodetic coordinates (ellipsoidal
        height). ``quat_ecef_from_device_wxyz`` (N, 4) maps device-frame vectors
        (x forward, y right, z down) to ECEF. ``velocity_ecef_m_s`` (N, 3).
    """

    t_s: np.ndarray
    ecef_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    quat_ecef_from_device_wxyz: np.ndarray
    velocity_ecef_m_s: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def position_enu(self, frame: LocalFrame) -> np.ndarray:
        """(N, 3) device positions in metres in ENU about ``frame``."""
        return frame.to_enu(self.lat_deg, self.lon_deg, self.alt_m)

    def velocity_enu(self, frame: LocalFrame) -> np.ndarray:
        """(N, 3) device velocities in m/s along the ENU axes of ``frame``."""
        return self.velocity_ecef_m_s @ _enu_from_ecef(frame.lat_deg, frame.lon_deg).T

    def enu_from_device(self, frame: LocalFrame) -> np.ndarray:
        """(N, 3, 3) rotations taking device vectors (forward, right, down) to the ENU axes of ``frame``."""
        return _enu_from_ecef(frame.lat_deg, frame.lon_deg) @ rotation_from_quat_wxyz(self.quat_ecef_from_device_wxyz)

    def geo_poses(self) -> GeoPoses:
        """The trajectory as GeoPoses, ``frame`` = video frame index 0..N-1.

        Convention:
            heading/pitch/roll are those of a camera looking along the device's
            x axis with the default mount of docs/dataset-format.md (cam x =
            device y, cam y = device z, cam z = device x), in the virtual-camera
            convention at each position's own ENU axes:
            ``enu_from_virtual_cam(h, p, r) = enu_from_device[:, [1, 2, 0]]``.
            This equals the usual yaw (clockwise from north), pitch (nose up)
            and roll (right side down) of the forward-right-down device.
        """
        enu_from_device = _enu_from_ecef(self.lat_deg, self.lon_deg) @ rotation_from_quat_wxyz(
            self.quat_ecef_from_device_wxyz)
        heading, pitch, roll = _virtual_cam_angles_deg(enu_from_device[..., [1, 2, 0]])
        return GeoPoses(np.arange(len(self)), self.t_s, self.lat_deg, self.lon_deg, self.alt_m, heading, pitch, roll)


@dataclass(frozen=True, eq=False)
class Comma2k19Segment:
    """One comma2k19 segment, in gsvloc's types (see :func:`read_comma2k19`).

    Convention:
        Every ``t_s`` is device boot seconds (shared by all logs). IMU in the
        device frame (x forward, y right, z down). ``frame`` is the LocalFrame
        at the first reference position.
    """

    path: Path
    imu: ImuSamples
    gnss_ublox: GpsFixes
    gnss_qcom: GpsFixes
    gnss_ublox_course: GnssCourse
    gnss_qcom_course: GnssCourse
    speed: SpeedSamples
    reference: Comma2k19Reference
    frame: LocalFrame
    gnss_ublox_latency_s: float = 0.0  # a fix logged at t is the position at t - latency
    gnss_qcom_latency_s: float = 0.0


def _load_array(segment: Path, name: str, shape_tail: tuple[int, ...]) -> np.ndarray:
    """Load the extension-less NumPy array ``segment/name`` as finite float64 (N, *shape_tail)."""
    path = segment / name
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot load as a NumPy array ({exc})") from None
    if array.ndim != 1 + len(shape_tail) or array.shape[1:] != shape_tail or array.dtype.kind not in "fiu":
        want = "(N" + "".join(f", {k}" for k in shape_tail) + ")"
        raise InputError(f"{path}: expected a numeric array of shape {want} (got {array.dtype} {array.shape})")
    array = array.astype(np.float64)
    row = _first_bad(np.isfinite(array).all(axis=tuple(range(1, array.ndim))))
    if row is not None:
        raise InputError(f"{path} index {row}: not finite ({array[row]})")
    return array


def _load_times(segment: Path, name: str) -> np.ndarray:
    """The (N,) strictly increasing times of ``segment/name``."""
    t = _load_array(segment, name, ())
    row = _first_bad(np.diff(t) > 0)
    if row is not None:
        raise InputError(f"{segment / name} index {row + 1}: {float(t[row + 1])!r} is not greater than "
                         f"{float(t[row])!r}")
    return t


def _load_rows(segment: Path, name: str, width: int, times: np.ndarray) -> np.ndarray:
    """The (N, width) array ``segment/name``, one row per entry of ``times``."""
    value = _load_array(segment, name, (width,))
    if len(value) != len(times):
        raise InputError(f"{segment / name}: {len(value)} rows, but its times have {len(times)}")
    return value


def _load_series(segment: Path, folder: str, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(t (N,), value (N, width)) of a ``folder/{t,value}`` log, t strictly increasing."""
    t = _load_times(segment, f"{folder}/t")
    return t, _load_rows(segment, f"{folder}/value", width, t)


def _read_gnss(segment: Path, receiver: str, horizontal_accuracy_m: float) -> tuple[GpsFixes, GnssCourse]:
    folder = f"processed_log/GNSS/live_gnss_{receiver}"
    t, value = _load_series(segment, folder, 6)
    row = _first_bad((np.abs(value[:, 0]) <= 90) & (np.abs(value[:, 1]) <= 180))
    if row is not None:
        raise InputError(f"{segment / folder}/value index {row}: latitude/longitude out of range ({value[row, :2]})")
    fixes = GpsFixes(t, value[:, 0], value[:, 1], value[:, 4], np.full(len(t), float(horizontal_accuracy_m)))
    return fixes, GnssCourse(t, value[:, 2], value[:, 5])


def read_comma2k19(segment_dir: str | Path, *, ublox_horizontal_accuracy_m: float = 1.5,
                   qcom_horizontal_accuracy_m: float = 4.0, ublox_latency_s: float = 0.08,
                   qcom_latency_s: float = 0.0) -> Comma2k19Segment:
    """Read one comma2k19 segment (``processed_log/`` and ``global_pose/``) into gsvloc's types.

    - ``imu``: ``IMU/accelerometer`` (specific force) and ``IMU/gyro`` (the
      bias-corrected rate; ``gyro_uncalibrated`` minus ``gyro_bias``). The two
      logs carry their own ``t``; the gyro is linearly interpolated onto the
      accelerometer's times, and accelerometer samples outside the gyro's time
      span are dropped (nothing is extrapolated). On the shared segment both
      logs have identical times, so the interpolation returns them unchanged.
    - ``gnss_ublox``/``gnss_qcom``: ``value`` columns are latitude deg,
      longitude deg, speed m/s, UTC ms, altitude m, bearing deg. ``t_s`` is the
      log's ``t``: against the reference the u-blox fixes lie 1.47 m away
      (horizontal RMSE) at ``t``, but 2.1 m away at the epoch given by the UTC
      column, so the UTC column is not used. ``alt_m`` is as logged; it agrees
      with the reference's ellipsoidal height to about 1 m (u-blox) and 5 m
      (qcom). The logs have no accuracy column: every fix gets the nominal
      ``*_horizontal_accuracy_m``, whose defaults are the horizontal RMSE
      measured against the reference on the shared segment, rounded up
      (u-blox 1.47 m, qcom 3.98 m).
    - ``gnss_*_latency_s``: how late each receiver's fixes are logged, a property
      of the logger like the accuracies above. The u-blox fixes match the
      reference best 0.08 s before their ``t`` (horizontal RMSE 0.46 m instead of
      1.47 m on the shared segment); the qcom fixes show no clear shift (3.91 m
      at -0.04 s against 3.98 m at 0), so their default is 0.
    - ``gnss_*_course``: speed and bearing of the same rows.
    - ``speed``: ``CAN/speed`` in m/s.
    - ``reference``: ``global_pose/`` (frame_times, frame_positions (ECEF),
      frame_orientations (ECEF from device, w x y z), frame_velocities (ECEF)).

    Args:
        segment_dir: the segment folder (holding ``processed_log`` and ``global_pose``).
        ublox_horizontal_accuracy_m, qcom_horizontal_accuracy_m: the 1-sigma
            horizontal accuracy to put on every fix of each receiver (metres, > 0).
        ublox_latency_s, qcom_latency_s: each receiver's logging latency (seconds,
            >= 0), passed on as ``gnss_*_latency_s`` (``fuse_imu_gnss(gps_latency_s=)``).

    Convention:
        Every ``t_s`` is device boot seconds, shared by all logs. IMU axes x
        forward, y right, z down; accel m/s^2 (at rest, level: about (0, 0, -9.8)),
        gyro rad/s. Geodetic WGS-84 (lat_deg, lon_deg, alt_m).

    Raises:
        InputError: naming the file (and the index of the row) of the first
            problem: a missing or unreadable array, a wrong shape, a value that
            is not finite, non-increasing times, lat/lon out of range.
    """
    for name, value in (("ublox_latency_s", ublox_latency_s), ("qcom_latency_s", qcom_latency_s)):
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                           and 0.0 <= value < 5.0):
            raise ValueError(f"read_comma2k19: {name} must be a number in [0, 5) s (got {value!r})")
    segment = Path(segment_dir)
    accel_t, accel = _load_series(segment, "processed_log/IMU/accelerometer", 3)
    gyro_t, gyro = _load_series(segment, "processed_log/IMU/gyro", 3)
    keep = (accel_t >= gyro_t[:1]) & (accel_t <= gyro_t[-1:])  # empty when the gyro log is
    if not keep.any():
        raise InputError(f"{segment}: no accelerometer sample lies within the gyro log's time span")
    gyro_on_accel = np.column_stack([np.interp(accel_t[keep], gyro_t, gyro[:, k]) for k in range(3)])
    imu = ImuSamples(accel_t[keep], accel[keep], gyro_on_accel)

    ublox, ublox_course = _read_gnss(segment, "ublox", ublox_horizontal_accuracy_m)
    qcom, qcom_course = _read_gnss(segment, "qcom", qcom_horizontal_accuracy_m)
    speed_t, speed = _load_series(segment, "processed_log/CAN/speed", 1)

    t_s = _load_times(segment, "global_pose/frame_times")
    if len(t_s) == 0:
        raise InputError(f"{segment / 'global_pose/frame_times'}: empty")
    ecef = _load_rows(segment, "global_pose/frame_positions", 3, t_s)
    quat = _load_rows(segment, "global_pose/frame_orientations", 4, t_s)
    norm = np.linalg.norm(quat, axis=1)
    row = _first_bad(np.abs(norm - 1.0) <= QUAT_NORM_TOLERANCE)
    if row is not None:
        raise InputError(f"{segment / 'global_pose/frame_orientations'} index {row}: "
                         f"the quaternion has norm {norm[row]:.6g}, not 1")
    velocity = _load_rows(segment, "global_pose/frame_velocities", 3, t_s)
    lat, lon, alt = (np.asarray(a, dtype=np.float64) for a in pymap3d.ecef2geodetic(*ecef.T, deg=True))
    reference = Comma2k19Reference(t_s, ecef, lat, lon, alt, quat / norm[:, None], velocity)
    return Comma2k19Segment(segment, imu, ublox, qcom, ublox_course, qcom_course, SpeedSamples(speed_t, speed[:, 0]),
                            reference, LocalFrame(float(lat[0]), float(lon[0]), float(alt[0])),
                            float(ublox_latency_s), float(qcom_latency_s))
