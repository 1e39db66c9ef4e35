"""Readers: the tables of gsvloc's dataset format and real recording formats, into gsvloc's types.

One module per job:

- :mod:`~gsvloc.readers.table`: the CSV and whitespace tokenizers, the cell
  parser and :class:`Table`, so every text file reports problems the same way:
  ``FILE line L, column C: what is wrong`` (lines are 1-based, a CSV header is line 1).
- :mod:`~gsvloc.readers.dataset_tables`: the CSV tables of docs/dataset-format.md
  (``parse_*_csv``): a header line, required columns in any order, extra columns ignored.
- :mod:`~gsvloc.readers.pose_logs`: whitespace-separated numeric logs with ``#``
  comment lines: the ARKit Data Logger's ``ARKit_camera_pose.txt`` and KITTI
  odometry ``poses.txt`` and ``times.txt``.
- :mod:`~gsvloc.readers.comma2k19`: comma2k19 segments (:func:`read_comma2k19`),
  extension-less NumPy arrays.
- :mod:`~gsvloc.readers.runs`: a run's ``frames.csv`` into estimates per source.

The types they return are in :mod:`gsvloc.types` and are importable from here too.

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

from gsvloc.geo import LocalFrame
from gsvloc.geometry import quat_wxyz_from_rotation, rotation_from_quat_wxyz  # re-exported: gsvloc.readers.*
from gsvloc.io import InputError
from gsvloc.readers.comma2k19 import read_comma2k19
from gsvloc.readers.dataset_tables import (
    ARKIT_COLUMNS,
    FRAMES_COLUMNS,
    GPS_COLUMNS,
    GROUND_TRUTH_COLUMNS,
    IMU_COLUMNS,
    PANORAMAS_COLUMNS,
    PANORAMAS_TRUTH_COLUMNS,
    POLYLINE_COLUMNS,
    parse_arkit_csv,
    parse_frames_csv,
    parse_gps_csv,
    parse_ground_truth_csv,
    parse_imu_csv,
    parse_imu_csv_checked,
    parse_panorama_table,
    parse_panoramas_csv,
    parse_panoramas_truth_csv,
    parse_polyline_csv,
    read_arkit_csv,
)
from gsvloc.readers.pose_logs import (
    ARKIT_LOGGER_FIELDS,
    KITTI_POSE_FIELDS,
    ROTATION_TOLERANCE,
    read_arkit_logger,
    read_kitti_poses,
)
from gsvloc.readers.runs import RUN_FRAMES_COLUMNS, USED_STATUSES, read_run_estimates
from gsvloc.readers.table import QUAT_NORM_TOLERANCE, Table, _parse_whitespace, parse_csv, read_text
from gsvloc.types import (
    PANORAMA_COLUMNS,
    Comma2k19Reference,
    Comma2k19Segment,
    FrameRecord,
    GeoPoses,
    GeoPositions,
    GnssCourse,
    GpsFixes,
    ImuSamples,
    PanoramaRecord,
    PanoramaTruth,
    PoseSeries,
    SpeedSamples,
)

__all__ = [
    "ARKIT_COLUMNS", "ARKIT_LOGGER_FIELDS", "FRAMES_COLUMNS", "GPS_COLUMNS", "GROUND_TRUTH_COLUMNS", "IMU_COLUMNS",
    "KITTI_POSE_FIELDS", "PANORAMAS_COLUMNS", "PANORAMAS_TRUTH_COLUMNS", "PANORAMA_COLUMNS", "POLYLINE_COLUMNS",
    "QUAT_NORM_TOLERANCE", "ROTATION_TOLERANCE", "RUN_FRAMES_COLUMNS", "USED_STATUSES",
    "Comma2k19Reference", "Comma2k19Segment", "FrameRecord", "GeoPoses", "GeoPositions", "GnssCourse", "GpsFixes",
    "ImuSamples", "InputError", "LocalFrame", "PanoramaRecord", "PanoramaTruth", "PoseSeries", "SpeedSamples",
    "Table",
    "parse_arkit_csv", "parse_csv", "parse_frames_csv", "parse_gps_csv", "parse_ground_truth_csv", "parse_imu_csv",
    "parse_imu_csv_checked",
    "parse_panorama_table", "parse_panoramas_csv", "parse_panoramas_truth_csv", "parse_polyline_csv",
    "quat_wxyz_from_rotation", "read_arkit_csv", "read_arkit_logger", "read_comma2k19", "read_kitti_poses",
    "read_run_estimates", "read_text", "rotation_from_quat_wxyz",
    "_parse_whitespace",  # gsvloc.report reads TUM files with it
]
