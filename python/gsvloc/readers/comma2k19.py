"""Reader of comma2k19 segments: extension-less NumPy arrays into gsvloc's types.

Convention:
    Every ``t_s`` is device boot seconds, shared by all logs of a segment. IMU axes
    x forward, y right, z down. Geodetic WGS-84 (lat_deg, lon_deg, alt_m).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pymap3d

from gsvloc.geo import LocalFrame
from gsvloc.io import InputError
from gsvloc.readers.table import QUAT_NORM_TOLERANCE, _first_bad
from gsvloc.types import Comma2k19Reference, Comma2k19Segment, GnssCourse, GpsFixes, ImuSamples, SpeedSamples

UTC_MIN_S = 946_684_800.0  # 2000-01-01T00:00:00Z: a GNSS UTC column earlier than this is an unset clock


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


def _read_gnss(segment: Path, receiver: str,
               horizontal_accuracy_m: float) -> tuple[GpsFixes, GnssCourse, float | None]:
    folder = f"processed_log/GNSS/live_gnss_{receiver}"
    t, value = _load_series(segment, folder, 6)
    row = _first_bad((np.abs(value[:, 0]) <= 90) & (np.abs(value[:, 1]) <= 180))
    if row is not None:
        raise InputError(f"{segment / folder}/value index {row}: latitude/longitude out of range ({value[row, :2]})")
    fixes = GpsFixes(t, value[:, 0], value[:, 1], value[:, 4], np.full(len(t), float(horizontal_accuracy_m)))
    # UTC of each fix (ms) minus its boot time; a UTC before 2000 (an unset receiver clock) is not a reference.
    utc_minus_t = value[:, 3] / 1000.0 - t
    usable = value[:, 3] / 1000.0 > UTC_MIN_S
    offset = float(np.median(utc_minus_t[usable])) if usable.any() else None
    return fixes, GnssCourse(t, value[:, 2], value[:, 5]), offset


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
    - ``utc_minus_t_s``: the UTC clock of the segment, ``utc = t_s +
      utc_minus_t_s`` in POSIX seconds: the median over the u-blox fixes (else
      the qcom fixes) of their UTC column minus their ``t``. On the shared
      segment the u-blox fixes scatter about it by +-0.03 s. None when neither
      receiver logged a UTC after 2000.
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

    ublox, ublox_course, ublox_utc = _read_gnss(segment, "ublox", ublox_horizontal_accuracy_m)
    qcom, qcom_course, qcom_utc = _read_gnss(segment, "qcom", qcom_horizontal_accuracy_m)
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
                            float(ublox_latency_s), float(qcom_latency_s),
                            ublox_utc if ublox_utc is not None else qcom_utc)
