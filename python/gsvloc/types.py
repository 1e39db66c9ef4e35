"""In-memory tables shared by the dataset readers, the simulator and later stages.

Every table is a frozen dataclass of NumPy arrays (and lists of strings),
one row per sample, validated on construction: equal lengths, the documented
shapes, finite values where they must be finite. Readers of other formats
(the ARKit logger, comma2k19, KITTI) bring their data into these same types;
comma2k19's reference trajectory and segment have their own containers.

Convention:
    Times ``t_s`` are seconds on the recording's clock, increasing.
    Geodetic order is (lat_deg, lon_deg, alt_m) on WGS-84. Quaternions are
    (w, x, y, z). Device axes for IMU data are documented in
    docs/dataset-format.md (forward, right, down).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pymap3d

from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.geometry import rotation_from_quat_wxyz
from gsvloc.localize.result import virtual_cam_angles


def _as_array(name: str, owner: str, value, shape_tail: tuple[int, ...], dtype=np.float64) -> np.ndarray:
    array = np.asarray(value, dtype=dtype)
    if array.ndim != 1 + len(shape_tail) or array.shape[1:] != shape_tail:
        want = "(N" + "".join(f", {k}" for k in shape_tail) + ")"
        raise ValueError(f"{owner}: {name} must have shape {want} (got {array.shape})")
    return array


def _check_same_length(owner: str, obj) -> int:
    lengths = {f.name: len(getattr(obj, f.name)) for f in fields(obj) if not f.name.startswith("_")}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"{owner}: columns must have equal lengths (got {lengths})")
    return next(iter(lengths.values()), 0)


def _check_finite(owner: str, name: str, array: np.ndarray) -> None:
    if array.size and not np.all(np.isfinite(array)):
        bad = int(np.argwhere(~np.isfinite(array.reshape(len(array), -1)).all(axis=1))[0][0])
        raise ValueError(f"{owner}: {name}[{bad}] is not finite")


def _check_increasing(owner: str, t_s: np.ndarray, strict: bool = True) -> None:
    d = np.diff(t_s)
    bad = np.flatnonzero(d <= 0 if strict else d < 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(f"{owner}: t_s must increase (t_s[{i}] = {t_s[i]} after {t_s[i - 1]})")


@dataclass(frozen=True)
class ImuSamples:
    """IMU samples in the device frame (x forward, y right, z down).

    ``accel_m_s2`` is specific force (at rest, level: (0, 0, -9.81)); ``gyro_rad_s`` the
    angular rate about the device axes.
    """

    t_s: np.ndarray
    accel_m_s2: np.ndarray
    gyro_rad_s: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "t_s", _as_array("t_s", "ImuSamples", self.t_s, ()))
        object.__setattr__(self, "accel_m_s2", _as_array("accel_m_s2", "ImuSamples", self.accel_m_s2, (3,)))
        object.__setattr__(self, "gyro_rad_s", _as_array("gyro_rad_s", "ImuSamples", self.gyro_rad_s, (3,)))
        _check_same_length("ImuSamples", self)
        for name in ("t_s", "accel_m_s2", "gyro_rad_s"):
            _check_finite("ImuSamples", name, getattr(self, name))
        _check_increasing("ImuSamples", self.t_s)

    def __len__(self) -> int:
        return len(self.t_s)


# Physical plausibility of an IMU sample: the full scales of consumer MEMS IMUs (phones, dashcams).
# A car never comes near either; a sample beyond them is a corrupt record, not a measurement.
IMU_MAX_ACCEL_M_S2 = 16.0 * 9.80665  # m/s^2, 16 g: the largest accelerometer range of phone IMUs
IMU_MAX_GYRO_RAD_S = float(np.radians(2000.0))  # rad/s, 2000 deg/s: the largest gyroscope range


def implausible_imu_rows(accel_m_s2, gyro_rad_s, max_accel_m_s2: float = IMU_MAX_ACCEL_M_S2,
                         max_gyro_rad_s: float = IMU_MAX_GYRO_RAD_S) -> list[tuple[int, str]]:
    """The rows of an IMU log that no IMU can have measured, each with the reason.

    Args:
        accel_m_s2: (N, 3) specific force; gyro_rad_s: (N, 3) angular rate.
        max_accel_m_s2: the largest plausible norm of the specific force; 0: no limit.
        max_gyro_rad_s: the largest plausible norm of the angular rate; 0: no limit.

    Returns:
        ``(row, reason)`` for every row with a value that is not finite or whose norm
        is beyond its limit, in row order; the reason quotes the value and the limit.

    Convention:
        Norms over the three axes; limits in m/s^2 and rad/s (defaults
        :data:`IMU_MAX_ACCEL_M_S2`, 16 g, and :data:`IMU_MAX_GYRO_RAD_S`, 2000 deg/s).
    """
    accel = np.asarray(accel_m_s2, dtype=np.float64).reshape(-1, 3)
    gyro = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
    bad: list[tuple[int, str]] = []
    for name, unit, values, limit in (("accel", "m/s^2", accel, max_accel_m_s2), ("gyro", "rad/s", gyro,
                                                                                   max_gyro_rad_s)):
        finite = np.all(np.isfinite(values), axis=1)
        with np.errstate(over="ignore", invalid="ignore"):
            norm = np.where(finite, np.max(np.abs(values), axis=1), np.inf)
            # the norm without overflow: scale by the largest component first
            scale = np.where(norm > 0, norm, 1.0)
            norm = np.where(finite, scale * np.linalg.norm(values / scale[:, None], axis=1), np.inf)
        over = ~finite | ((norm > limit) if limit > 0 else np.zeros(len(values), bool))
        for index in np.flatnonzero(over):
            if not finite[index]:
                bad.append((int(index), f"{name} {values[index].tolist()} is not finite"))
            else:
                bad.append((int(index), f"|{name}| = {norm[index]:.4g} {unit} is beyond the plausible {limit:.4g} "
                                        f"{unit}"))
    bad.sort(key=lambda item: item[0])
    merged: dict[int, str] = {}
    for row, reason in bad:
        merged[row] = f"{merged[row]}; {reason}" if row in merged else reason
    return list(merged.items())


@dataclass(frozen=True)
class GpsFixes:
    """GNSS fixes. A dropout is a missing row, never a NaN."""

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    horizontal_accuracy_m: np.ndarray

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _as_array(f.name, "GpsFixes", getattr(self, f.name), ()))
            _check_finite("GpsFixes", f.name, getattr(self, f.name))
        _check_same_length("GpsFixes", self)
        _check_increasing("GpsFixes", self.t_s)
        if np.any(self.horizontal_accuracy_m <= 0):
            raise ValueError("GpsFixes: horizontal_accuracy_m must be positive")

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class PoseSeries:
    """Timestamped 6-DoF poses ``world_from_sensor``: position and (w, x, y, z) quaternion.

    ``frame`` names the convention of the world and sensor axes, e.g. "arkit" (world y up,
    gravity aligned; camera x right, y up, z backwards), "enu_cam" (ENU world, OpenCV
    camera) or "kitti" (first camera frame; OpenCV camera).
    """

    t_s: np.ndarray
    position_m: np.ndarray
    quat_wxyz: np.ndarray
    frame: str = "arkit"

    def __post_init__(self):
        object.__setattr__(self, "t_s", _as_array("t_s", "PoseSeries", self.t_s, ()))
        object.__setattr__(self, "position_m", _as_array("position_m", "PoseSeries", self.position_m, (3,)))
        q = _as_array("quat_wxyz", "PoseSeries", self.quat_wxyz, (4,))
        for name, array in (("t_s", self.t_s), ("position_m", self.position_m), ("quat_wxyz", q)):
            _check_finite("PoseSeries", name, array)
        norms = np.linalg.norm(q, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            i = int(np.argmax(np.abs(norms - 1.0)))
            raise ValueError(f"PoseSeries: quat_wxyz[{i}] is not a unit quaternion (norm {norms[i]:.6f})")
        # Normalise only what is not unit already, so that a written and re-read series
        # keeps its exact values.
        unit = np.abs(norms - 1.0) <= 4 * np.finfo(np.float64).eps
        object.__setattr__(self, "quat_wxyz", np.where(unit[:, None], q, q / norms[:, None]))
        lengths = {len(self.t_s), len(self.position_m), len(self.quat_wxyz)}
        if len(lengths) > 1:
            raise ValueError("PoseSeries: columns must have equal lengths")
        _check_increasing("PoseSeries", self.t_s)

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class GeoPoses:
    """Timestamped geodetic poses: position and heading/pitch/roll.

    For a camera, heading, pitch and roll are those of the virtual-camera convention
    (docs/conventions.md): ``enu_from_cam = gsvloc.enu_from_virtual_cam(heading, pitch, roll)``.
    ``frame`` holds each row's frame index (or -1).
    """

    frame: np.ndarray
    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    heading_deg: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "frame", _as_array("frame", "GeoPoses", self.frame, (), dtype=np.int64))
        for f in fields(self)[1:]:
            object.__setattr__(self, f.name, _as_array(f.name, "GeoPoses", getattr(self, f.name), ()))
            _check_finite("GeoPoses", f.name, getattr(self, f.name))
        _check_same_length("GeoPoses", self)
        _check_increasing("GeoPoses", self.t_s)

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class PanoramaRecord:
    """One panorama's metadata. ``heading_deg`` is the heading of its centre column."""

    pano_id: str
    file: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    captured: str = ""

    def __post_init__(self):
        if not self.pano_id or any(c in self.pano_id for c in "\n\r,"):
            raise ValueError(f"PanoramaRecord: pano_id must be non-empty without commas or newlines "
                             f"(got {self.pano_id!r})")
        for name in ("lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise ValueError(f"PanoramaRecord {self.pano_id}: {name} must be finite (got {value})")
            object.__setattr__(self, name, value)
        if not -90.0 <= self.lat_deg <= 90.0 or not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"PanoramaRecord {self.pano_id}: lat/lon out of range "
                             f"({self.lat_deg}, {self.lon_deg})")


@dataclass(frozen=True)
class FrameRecord:
    """One phone frame: index, time and image file (relative to the dataset's frames/)."""

    frame: int
    t_s: float
    file: str


PANORAMA_COLUMNS = ["pano_id", "file", "lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg",
                    "captured"]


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


@dataclass(frozen=True)
class GeoPositions:
    """Timestamped WGS-84 positions: one source of estimates (e.g. the fused rows of a run).

    Convention:
        ``t_s``, ``lat_deg``, ``lon_deg``, ``alt_m`` are (N,) float64, one row per
        estimate; ``alt_m`` is NaN where the height is unknown. The times are not
        checked here: the evaluation reports a clock problem as a result
        (:func:`gsvloc.evaluate.evaluate_run`).
    """

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _as_array(f.name, "GeoPositions", getattr(self, f.name), ()))
        _check_same_length("GeoPositions", self)

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True, eq=False)
class SpeedSamples:
    """Scalar speeds over time (e.g. the CAN vehicle speed), as read by :func:`gsvloc.readers.read_comma2k19`.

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


def _along_enu_axes(vectors_ecef: np.ndarray, lat_deg, lon_deg) -> np.ndarray:
    """(..., 3) ECEF vectors along the ENU axes at (lat_deg, lon_deg), which broadcast against ``vectors[..., 0]``."""
    east, north, up = pymap3d.ecef2enuv(vectors_ecef[..., 0], vectors_ecef[..., 1], vectors_ecef[..., 2],
                                        lat_deg, lon_deg, deg=True)
    return np.stack(np.broadcast_arrays(east, north, up), axis=-1)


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
        return _along_enu_axes(self.velocity_ecef_m_s, frame.lat_deg, frame.lon_deg)

    def _enu_from_device_at(self, lat_deg, lon_deg) -> np.ndarray:
        """(N, 3, 3) ``enu_from_device`` for the ENU axes at (lat_deg, lon_deg), scalars or (N, 1)."""
        device_axes_ecef = np.swapaxes(rotation_from_quat_wxyz(self.quat_ecef_from_device_wxyz), -1, -2)
        return np.swapaxes(_along_enu_axes(device_axes_ecef, lat_deg, lon_deg), -1, -2)

    def enu_from_device(self, frame: LocalFrame) -> np.ndarray:
        """(N, 3, 3) rotations taking device vectors (forward, right, down) to the ENU axes of ``frame``."""
        return self._enu_from_device_at(frame.lat_deg, frame.lon_deg)

    def geo_poses(self) -> GeoPoses:
        """The trajectory as GeoPoses, ``frame`` = video frame index 0..N-1.

        Convention:
            heading/pitch/roll are those of a camera looking along the device's
            x axis with the default mount of docs/dataset-format.md (cam x =
            device y, cam y = device z, cam z = device x), in the virtual-camera
            convention at each position's own ENU axes:
            ``enu_from_virtual_cam(h, p, r) = enu_from_device[:, [1, 2, 0]]``
            (:func:`gsvloc.virtual_cam_angles`). This equals the usual yaw
            (clockwise from north), pitch (nose up) and roll (right side down) of
            the forward-right-down device. Heading and roll are in [-180, 180).
        """
        enu_from_device = self._enu_from_device_at(self.lat_deg[:, None], self.lon_deg[:, None])
        angles = np.array([virtual_cam_angles(r) for r in enu_from_device[..., [1, 2, 0]]]).reshape(-1, 3)
        return GeoPoses(np.arange(len(self)), self.t_s, self.lat_deg, self.lon_deg, self.alt_m,
                        wrap_deg(angles[:, 0]), angles[:, 1], angles[:, 2])


@dataclass(frozen=True, eq=False)
class Comma2k19Segment:
    """One comma2k19 segment, in gsvloc's types (see :func:`gsvloc.readers.read_comma2k19`).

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
    # POSIX UTC seconds (since 1970-01-01T00:00:00Z) minus boot seconds: utc = t_s + utc_minus_t_s; None: unknown
    utc_minus_t_s: float | None = None
