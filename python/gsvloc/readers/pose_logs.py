"""Readers of whitespace-separated pose logs: the ARKit Data Logger and KITTI odometry.

Each non-comment line holds a row-major 3x4 ``[R | t]`` (after a timestamp for
the ARKit logger); ``#`` lines and blank lines are skipped. Rotations must be
orthonormal to :data:`ROTATION_TOLERANCE` and proper.

Convention:
    Quaternions are (w, x, y, z), Hamilton, unit, w >= 0, and rotate vectors
    actively: ``v_world = R(q) v_sensor`` for a ``world_from_sensor`` pose.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from gsvloc.geometry import quat_wxyz_from_rotation
from gsvloc.io import InputError
from gsvloc.readers.table import Table, _first_bad, _parse_whitespace, read_text
from gsvloc.types import PoseSeries

# Fields of the whitespace-separated logs, in file order.
KITTI_POSE_FIELDS = ("r11", "r12", "r13", "tx", "r21", "r22", "r23", "ty", "r31", "r32", "r33", "tz")
ARKIT_LOGGER_FIELDS = ("timestamp_ns", *KITTI_POSE_FIELDS)

ROTATION_TOLERANCE = 1e-4  # max |R^T R - I| accepted in a file; logs print 6-7 significant digits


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
