"""gsvloc dataset format v1: open and validate a dataset folder, and write one.

The format is specified in docs/dataset-format.md. :meth:`Dataset.open`
checks every file that is present and raises :class:`gsvloc.io.InputError`
naming the file, the 1-based line (the CSV header is line 1) and the column of
the first problem, e.g. ``imu.csv line 17, column gx_rad_s: 'abc' is not a
number``. Images are only checked to exist when the dataset is opened; they
are decoded when read. :class:`DatasetWriter` writes the same layout; it runs
the reader's checks on every table before writing it, so what it writes opens.

Convention:
    Times ``t_s`` are seconds on the dataset's single clock. Geodetic order is
    (lat_deg, lon_deg, alt_m) on WGS-84; ``enu_origin`` is the origin of the
    local ENU frame (x east, y north, z up). ``cam_from_device`` maps device
    vectors (x forward, y right, z down) into the OpenCV camera frame (x right,
    y down, z forward): ``p_cam = R p_device + t``; quaternions in dataset.json
    are (w, x, y, z). Images are NumPy uint8 in OpenCV channel order.
"""

from __future__ import annotations

import json
import math
import operator
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from gsvloc._core import Camera
from gsvloc.geo import LocalFrame
from gsvloc.io import InputError, read_image, write_bytes_atomic, write_image_atomic, write_json_atomic
from gsvloc.readers import (
    ARKIT_COLUMNS,
    FRAMES_COLUMNS,
    GPS_COLUMNS,
    GROUND_TRUTH_COLUMNS,
    IMU_COLUMNS,
    PANORAMAS_COLUMNS,
    PANORAMAS_TRUTH_COLUMNS,
    POLYLINE_COLUMNS,
    QUAT_NORM_TOLERANCE,
    PanoramaTruth,
    parse_arkit_csv,
    parse_frames_csv,
    parse_gps_csv,
    parse_ground_truth_csv,
    parse_imu_csv,
    parse_imu_csv_checked,
    parse_panoramas_csv,
    parse_panoramas_truth_csv,
    parse_polyline_csv,
    read_text,
    rotation_from_quat_wxyz,
)
from gsvloc.types import (IMU_MAX_ACCEL_M_S2, IMU_MAX_GYRO_RAD_S, FrameRecord, GeoPoses, GpsFixes, ImuSamples,
                          PanoramaRecord, PoseSeries)

FORMAT = "gsvloc-dataset"
FORMAT_VERSION = 1
DEFAULT_CAM_FROM_DEVICE_QUAT_WXYZ = (0.5, -0.5, -0.5, -0.5)  # cam x = device y, cam y = device z, cam z = device x

META_FILE = "dataset.json"
FRAMES_DIR = "frames"
PANORAMAS_DIR = "panoramas"
FRAMES_FILE = "frames.csv"
IMU_FILE = "imu.csv"
GPS_FILE = "gps.csv"
ARKIT_FILE = "arkit.csv"
GROUND_TRUTH_FILE = "ground_truth.csv"
POLYLINE_FILE = "ground_truth_polyline.csv"
PANORAMAS_FILE = f"{PANORAMAS_DIR}/panoramas.csv"
PANORAMAS_TRUTH_FILE = "panoramas_truth.csv"

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_FILE_SAFE_ID = re.compile(r"[A-Za-z0-9_-]+")


# ---------------------------------------------------------------------------------------------
# dataset.json


def _is_number(value) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer beyond the range of a double
        return False


def _is_positive_number(value) -> bool:
    return _is_number(value) and value > 0


def _is_positive_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _is_vector(length: int) -> Callable[[Any], bool]:
    return lambda value: isinstance(value, list) and len(value) == length and all(map(_is_number, value))


def _is_object(value) -> bool:
    return isinstance(value, dict)


def _key(meta: dict, path: str, check: Callable[[Any], bool], expected: str):
    """The value at the dotted key ``path`` of ``meta`` if it passes ``check``; else an error naming the key."""
    value = meta
    for key in path.split("."):
        if not isinstance(value, dict) or key not in value:
            raise InputError(f"{META_FILE}: missing key {path}")
        value = value[key]
    if not check(value):
        raise InputError(f"{META_FILE}, key {path}: expected {expected} (got {value!r})")
    return value


def _parse_meta(meta) -> tuple[Camera, LocalFrame, tuple[np.ndarray, np.ndarray]]:
    """Check a parsed dataset.json; return its camera, ENU origin and (R, t) cam_from_device."""
    if not isinstance(meta, dict):
        raise InputError(f"{META_FILE}: expected a JSON object (got {type(meta).__name__})")
    _key(meta, "format", lambda v: v == FORMAT, repr(FORMAT))
    _key(meta, "format_version", lambda v: type(v) is int and v == FORMAT_VERSION,
         f"{FORMAT_VERSION}, the only version this reader reads")
    origin = LocalFrame(
        _key(meta, "enu_origin.lat_deg", lambda v: _is_number(v) and abs(v) <= 90, "a number in [-90, 90]"),
        _key(meta, "enu_origin.lon_deg", lambda v: _is_number(v) and abs(v) <= 180, "a number in [-180, 180]"),
        _key(meta, "enu_origin.alt_m", _is_number, "a number"))
    intrinsics = [_key(meta, f"camera.{k}", _is_number, "a number") for k in ("fx", "fy", "cx", "cy")]
    size = [_key(meta, f"camera.{k}", _is_positive_int, "a positive integer") for k in ("width", "height")]
    try:
        camera = Camera(*intrinsics, *size)
    except ValueError as exc:
        raise InputError(f"{META_FILE}, key camera: {exc}") from None
    quat = np.array(_key(meta, "cam_from_device.quat_wxyz", _is_vector(4), "a list of 4 numbers (w, x, y, z)"))
    if abs(np.linalg.norm(quat) - 1.0) > QUAT_NORM_TOLERANCE:
        raise InputError(f"{META_FILE}, key cam_from_device.quat_wxyz: the quaternion has norm "
                         f"{np.linalg.norm(quat):.6g}, not 1")
    translation = np.array(_key(meta, "cam_from_device.translation_m", _is_vector(3), "a list of 3 numbers"),
                           dtype=np.float64)
    for sensor in _key(meta, "rates_hz", _is_object, "an object"):
        _key(meta, f"rates_hz.{sensor}", _is_positive_number, "a positive number")
    for sensor in _key(meta, "noise", _is_object, "an object"):
        _key(meta, f"noise.{sensor}", _is_object, "an object")
    for key, check, expected in (("name", lambda v: isinstance(v, str), "a string"),
                                 ("generator", _is_object, "an object")):
        if key in meta:
            _key(meta, key, check, expected)
    return camera, origin, (rotation_from_quat_wxyz(quat), translation)


def _load_meta(root: Path) -> dict:
    text = read_text(root / META_FILE, META_FILE)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{META_FILE} line {exc.lineno}, column {exc.colno}: {exc.msg}") from None


# ---------------------------------------------------------------------------------------------
# Reading


def _table_line(row: int) -> int:
    """The file line of CSV row ``row``: the header is line 1, and the format has no blank lines."""
    return row + 2


def _check_image_size(image: np.ndarray, camera: Camera, where: str) -> None:
    if image.shape[:2] != (camera.height, camera.width):
        raise InputError(f"{where}: the image is {image.shape[1]}x{image.shape[0]} pixels, but dataset.json's "
                         f"camera is {camera.width}x{camera.height}")


@dataclass(frozen=True, eq=False)
class Dataset:
    """A dataset folder in format v1, validated on :meth:`open`; images are read lazily.

    Attributes:
        path: the dataset folder.
        meta: the parsed dataset.json.
        camera: the phone camera (OpenCV pinhole, pixels) of dataset.json.
        enu_origin: the WGS-84 origin of the dataset's local ENU frame.
        cam_from_device: ``(R, t_m)``: (3, 3) rotation and (3,) translation in
            metres with ``p_cam = R p_device + t_m``.
        frames: one FrameRecord per row of frames.csv (``[]`` when absent).
        imu, gps, arkit, ground_truth: the tables of imu.csv, gps.csv,
            arkit.csv (``PoseSeries(frame="arkit")``) and ground_truth.csv, or
            None when the file is absent.
        polyline: (M, 2) float64 (lat_deg, lon_deg) of ground_truth_polyline.csv, or None.
        panoramas: one PanoramaRecord per row of panoramas/panoramas.csv (``[]`` when absent).
        panoramas_truth: panoramas_truth.csv (records and outlier flags), or None.
        imu_implausible: one message per row of imu.csv dropped as physically
            impossible, naming the file, the line and the columns
            (:func:`gsvloc.readers.parse_imu_csv_checked`).
        missing_panoramas: one message per row of panoramas/panoramas.csv whose
            image file is missing, naming the line and the file. Such a panorama
            stays in ``panoramas``: localization skips it and names it, as it does
            any panorama whose image cannot be read.

    Convention:
        See the module docstring and docs/dataset-format.md. Frame files are
        relative to ``path/frames``, panorama files (of both panorama tables)
        to ``path/panoramas``.
    """

    path: Path
    meta: dict
    camera: Camera
    enu_origin: LocalFrame
    cam_from_device: tuple[np.ndarray, np.ndarray]
    frames: list[FrameRecord]
    imu: ImuSamples | None
    gps: GpsFixes | None
    arkit: PoseSeries | None
    ground_truth: GeoPoses | None
    polyline: np.ndarray | None
    panoramas: list[PanoramaRecord]
    panoramas_truth: PanoramaTruth | None
    _pano_index: dict[str, int] = field(repr=False)
    imu_implausible: tuple[str, ...] = ()
    missing_panoramas: tuple[str, ...] = ()

    @classmethod
    def open(cls, path: str | Path, *, max_accel_m_s2: float = IMU_MAX_ACCEL_M_S2,
             max_gyro_rad_s: float = IMU_MAX_GYRO_RAD_S) -> Dataset:
        """Open and validate the dataset folder ``path``.

        Checks dataset.json (format, version, required keys and their types),
        then every table that is present: required columns, numbers that parse
        and are finite, strictly increasing ``t_s``, frames numbered 0..N-1 in
        order, referenced image files that exist, positive GPS accuracy,
        latitude/longitude ranges, unit quaternions, unique panorama ids,
        ground-truth frames and truth panorama ids that exist. Extra columns
        are ignored. Rows of imu.csv that no IMU can have measured (a norm of the
        specific force beyond ``max_accel_m_s2`` or of the angular rate beyond
        ``max_gyro_rad_s``; 0: no limit) are dropped and listed in
        ``imu_implausible`` with their lines.

        Args:
            path: the dataset folder.
            max_accel_m_s2: plausible |accel| in imu.csv, m/s^2 (default 16 g).
            max_gyro_rad_s: plausible |gyro| in imu.csv, rad/s (default 2000 deg/s).

        Raises:
            InputError: naming the file, line and column of the first problem.
        """
        root = Path(path)
        if not root.is_dir():
            raise InputError(f"Dataset.open: {root} is not a folder")
        meta = _load_meta(root)
        camera, enu_origin, cam_from_device = _parse_meta(meta)

        def table(name: str, parse: Callable[[str, str], Any]):
            return parse(read_text(root / name, name), name) if (root / name).exists() else None

        frames = table(FRAMES_FILE, lambda text, name: parse_frames_csv(text, name, root / FRAMES_DIR))
        # A missing panorama image is reported, not fatal: a run skips that panorama (and names it).
        panoramas = table(PANORAMAS_FILE, lambda text, name: parse_panoramas_csv(text, name))
        missing = tuple(f"{PANORAMAS_FILE} line {line}, column file: {record.file!r} does not exist in "
                        f"{root / PANORAMAS_DIR}" for line, record in enumerate(panoramas or [], start=2)
                        if not (root / PANORAMAS_DIR / record.file).is_file())
        imu_read = table(IMU_FILE, lambda text, name: parse_imu_csv_checked(
            text, name, max_accel_m_s2=max_accel_m_s2, max_gyro_rad_s=max_gyro_rad_s))
        num_frames = None if frames is None else len(frames)
        pano_ids = None if panoramas is None else [record.pano_id for record in panoramas]
        return cls(
            path=root, meta=meta, camera=camera, enu_origin=enu_origin, cam_from_device=cam_from_device,
            frames=frames or [],
            imu=None if imu_read is None else imu_read[0],
            gps=table(GPS_FILE, parse_gps_csv),
            arkit=table(ARKIT_FILE, parse_arkit_csv),
            ground_truth=table(GROUND_TRUTH_FILE,
                               lambda text, name: parse_ground_truth_csv(text, name, num_frames)),
            polyline=table(POLYLINE_FILE, parse_polyline_csv),
            panoramas=panoramas or [],
            panoramas_truth=table(PANORAMAS_TRUTH_FILE, lambda text, name: parse_panoramas_truth_csv(
                text, name, None, pano_ids)),
            _pano_index={pano_id: i for i, pano_id in enumerate(pano_ids or [])},
            imu_implausible=() if imu_read is None else imu_read[1],
            missing_panoramas=missing,
        )

    @property
    def num_frames(self) -> int:
        """The number of rows of frames.csv (0 when absent)."""
        return len(self.frames)

    def _frame_index(self, i, caller: str) -> int:
        index = operator.index(i)
        if not 0 <= index < self.num_frames:
            raise IndexError(f"Dataset.{caller}: frame {i} is out of range (the dataset has {self.num_frames} frames)")
        return index

    def frame_path(self, i: int) -> Path:
        """The image file of frame ``i`` (0 <= i < num_frames; IndexError otherwise)."""
        return self.path / FRAMES_DIR / self.frames[self._frame_index(i, "frame_path")].file

    def frame_image(self, i: int) -> np.ndarray:
        """Read frame ``i``: uint8, (height, width) or (height, width, C) in OpenCV channel order.

        Raises:
            IndexError: when ``i`` is not a frame index.
            InputError: naming frames.csv, the frame's line and the file when the
                image does not decode or its size is not the camera's.
        """
        index = self._frame_index(i, "frame_image")
        where = f"{FRAMES_FILE} line {_table_line(index)}, column file"
        try:
            image = read_image(self.path / FRAMES_DIR / self.frames[index].file)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        _check_image_size(image, self.camera, f"{where} ({self.frames[index].file})")
        return image

    def _pano_position(self, key: int | str, caller: str) -> int:
        if isinstance(key, str):
            if key not in self._pano_index:
                raise KeyError(f"Dataset.{caller}: no panorama has pano_id {key!r}")
            return self._pano_index[key]
        index = operator.index(key)
        if not 0 <= index < len(self.panoramas):
            raise IndexError(f"Dataset.{caller}: panorama {key} is out of range "
                             f"(the dataset has {len(self.panoramas)} panoramas)")
        return index

    def panorama_path(self, key: int | str) -> Path:
        """The image file of a panorama, by row index in panoramas.csv or by ``pano_id``."""
        return self.path / PANORAMAS_DIR / self.panoramas[self._pano_position(key, "panorama_path")].file

    def panorama_image(self, key: int | str) -> np.ndarray:
        """Read a panorama (by row index or ``pano_id``): uint8, OpenCV channel order.

        Raises:
            IndexError or KeyError: for an unknown index or id.
            InputError: naming panoramas.csv, the line and the file when it does not decode.
        """
        index = self._pano_position(key, "panorama_image")
        try:
            return read_image(self.path / PANORAMAS_DIR / self.panoramas[index].file)
        except InputError as exc:
            raise InputError(f"{PANORAMAS_FILE} line {_table_line(index)}, column file: {exc}") from None


# ---------------------------------------------------------------------------------------------
# Writing


def _csv_text(columns: Mapping[str, type], values: Sequence[Iterable[Any]]) -> str:
    """CSV text with a header of ``columns`` and one column per entry of ``values``.

    Floats are written as ``repr(float)``, the shortest text that reads back to
    the same double, so a write/read round trip is exact.
    """
    format_cell: dict[type, Callable[[Any], str]] = {float: lambda v: repr(float(v)), int: lambda v: str(int(v)),
                                                     str: str}
    cells = [[format_cell[kind](v) for v in column] for kind, column in zip(columns.values(), values)]
    return "\n".join([",".join(columns), *(",".join(row) for row in zip(*cells))]) + "\n"


def _image_name(stem: str, suffix: str) -> str:
    if suffix.lower() not in IMAGE_SUFFIXES:
        raise ValueError(f"DatasetWriter: image suffix must be one of {IMAGE_SUFFIXES} (got {suffix!r})")
    return stem + suffix


class DatasetWriter:
    """Write a dataset folder in format v1.

    ``dataset.json`` is written when the writer is made. Every table is then
    written whole, atomically (a temporary file renamed into place), when its
    ``write_*`` method is called, and each call replaces that table. So an
    interrupted run loses nothing it already wrote: every file on disk is
    complete, and the folder opens with :meth:`Dataset.open` showing the tables
    written so far. A long run can checkpoint frames.csv by calling
    :meth:`write_frames` with all frames so far every so often. Images are
    written one by one with :meth:`write_frame_image` and
    :meth:`write_panorama_image` before the table that lists them (the table's
    check requires the files to exist).

    Before writing a table the writer runs the reader's checks on the text it
    is about to write, so a table that is written opens. Checks that need
    another table (ground-truth frames in frames.csv, truth ids in
    panoramas.csv) happen in :meth:`Dataset.open`.

    Args:
        path: the dataset folder; it must not exist or be empty.
        camera: the phone camera.
        enu_origin: WGS-84 origin of the local ENU frame.
        rates_hz: nominal rate of each sensor, e.g. ``{"frames": 10.0, "imu": 100.0}``.
        cam_from_device_quat_wxyz: rotation (w, x, y, z) of ``p_cam = R p_device + t``.
        cam_from_device_translation_m: ``t`` in metres.
        noise: the noise settings, one JSON object per sensor.
        name: the dataset's name (default: the folder's name).
        generator: what wrote the dataset and with which options (JSON object), or None.

    Raises:
        FileExistsError: when ``path`` is a file or a folder that is not empty.
        InputError: when the metadata would not pass the reader's checks.

    Convention:
        As for :class:`Dataset`; all floats are written at full precision
        (``repr``), quaternions as (w, x, y, z).
    """

    def __init__(self, path: str | os.PathLike[str], *, camera: Camera, enu_origin: LocalFrame,
                 rates_hz: Mapping[str, float],
                 cam_from_device_quat_wxyz: Sequence[float] | np.ndarray = DEFAULT_CAM_FROM_DEVICE_QUAT_WXYZ,
                 cam_from_device_translation_m: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
                 noise: Mapping[str, Mapping] | None = None, name: str | None = None,
                 generator: Mapping | None = None):
        root = Path(path)
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise FileExistsError(f"DatasetWriter: {root} exists and is not an empty folder")
        meta = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "name": root.name if name is None else name,
            "enu_origin": {"lat_deg": float(enu_origin.lat_deg), "lon_deg": float(enu_origin.lon_deg),
                           "alt_m": float(enu_origin.alt_m)},
            "camera": {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy,
                       "width": camera.width, "height": camera.height},
            "cam_from_device": {"quat_wxyz": [float(v) for v in cam_from_device_quat_wxyz],
                                "translation_m": [float(v) for v in cam_from_device_translation_m]},
            "rates_hz": {str(k): float(v) for k, v in rates_hz.items()},
            "noise": {str(k): dict(v) for k, v in (noise or {}).items()},
        }
        if generator is not None:
            meta["generator"] = dict(generator)
        self.camera, _, _ = _parse_meta(meta)
        self.path = root
        self.meta = meta
        write_json_atomic(root / META_FILE, meta)

    def _write_table(self, name: str, columns: Mapping[str, type], values: Sequence[Iterable[Any]],
                     parse: Callable[[str, str], Any]) -> Path:
        text = _csv_text(columns, values)
        parse(text, name)
        return write_bytes_atomic(self.path / name, text.encode())

    def write_frame_image(self, i: int, image: np.ndarray, suffix: str = ".png") -> str:
        """Write frame ``i``'s image atomically as ``frames/{i:06d}{suffix}``; return that name relative to frames/.

        Raises:
            InputError: when the image is not the camera's size or cannot be encoded.
        """
        index = operator.index(i)
        if index < 0:
            raise ValueError(f"DatasetWriter.write_frame_image: i must be >= 0 (got {i})")
        name = _image_name(f"{index:06d}", suffix)
        _check_image_size(image, self.camera, f"DatasetWriter.write_frame_image: frame {index}")
        write_image_atomic(self.path / FRAMES_DIR / name, image)
        return name

    def write_panorama_image(self, pano_id: str, image: np.ndarray, suffix: str = ".jpg") -> str:
        """Write a panorama image atomically as ``panoramas/{pano_id}{suffix}``; return that name.

        ``pano_id`` must consist of letters, digits, ``_`` and ``-`` (as Street
        View ids do), so that it is a safe file name.
        """
        if not isinstance(pano_id, str) or not _FILE_SAFE_ID.fullmatch(pano_id):
            raise ValueError(f"DatasetWriter.write_panorama_image: pano_id must consist of letters, digits, '_' "
                             f"and '-' to name a file (got {pano_id!r})")
        name = _image_name(pano_id, suffix)
        write_image_atomic(self.path / PANORAMAS_DIR / name, image)
        return name

    def write_frames(self, frames: Sequence[FrameRecord]) -> Path:
        """Write frames.csv; frames must be numbered 0..N-1 and their files exist in frames/."""
        return self._write_table(FRAMES_FILE, FRAMES_COLUMNS,
                                 [[f.frame for f in frames], [f.t_s for f in frames], [f.file for f in frames]],
                                 lambda text, name: parse_frames_csv(text, name, self.path / FRAMES_DIR))

    def write_imu(self, imu: ImuSamples) -> Path:
        """Write imu.csv (device frame: x forward, y right, z down)."""
        return self._write_table(IMU_FILE, IMU_COLUMNS, [imu.t_s, *imu.accel_m_s2.T, *imu.gyro_rad_s.T],
                                 parse_imu_csv)

    def write_gps(self, gps: GpsFixes) -> Path:
        """Write gps.csv."""
        return self._write_table(GPS_FILE, GPS_COLUMNS, [gps.t_s, gps.lat_deg, gps.lon_deg, gps.alt_m,
                                                         gps.horizontal_accuracy_m], parse_gps_csv)

    def write_arkit(self, poses: PoseSeries) -> Path:
        """Write arkit.csv from ``PoseSeries(frame="arkit")`` (``world_from_camera``, ARKit axes)."""
        if poses.frame != "arkit":
            raise ValueError(f"DatasetWriter.write_arkit: poses must be in ARKit's frame \"arkit\" "
                             f"(got {poses.frame!r})")
        return self._write_table(ARKIT_FILE, ARKIT_COLUMNS, [poses.t_s, *poses.position_m.T, *poses.quat_wxyz.T],
                                 parse_arkit_csv)

    def write_ground_truth(self, poses: GeoPoses) -> Path:
        """Write ground_truth.csv: the true phone-camera pose (virtual-camera angles) at each frame."""
        return self._write_table(GROUND_TRUTH_FILE, GROUND_TRUTH_COLUMNS,
                                 [getattr(poses, column) for column in GROUND_TRUTH_COLUMNS], parse_ground_truth_csv)

    def write_polyline(self, lat_lon_deg: np.ndarray) -> Path:
        """Write ground_truth_polyline.csv from a (M, 2) array of (lat_deg, lon_deg), M >= 2."""
        vertices = np.asarray(lat_lon_deg, dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] != 2:
            raise ValueError(f"DatasetWriter.write_polyline: lat_lon_deg must have shape (M, 2) "
                             f"(got {vertices.shape})")
        return self._write_table(POLYLINE_FILE, POLYLINE_COLUMNS, list(vertices.T), parse_polyline_csv)

    def write_panoramas(self, records: Sequence[PanoramaRecord]) -> Path:
        """Write panoramas/panoramas.csv; every record's file must exist in panoramas/."""
        return self._write_table(PANORAMAS_FILE, PANORAMAS_COLUMNS,
                                 [[getattr(r, column) for r in records] for column in PANORAMAS_COLUMNS],
                                 lambda text, name: parse_panoramas_csv(text, name, self.path / PANORAMAS_DIR))

    def write_panoramas_truth(self, truth: PanoramaTruth) -> Path:
        """Write panoramas_truth.csv (true metadata and outlier flags); files must exist in panoramas/."""
        values = [[getattr(r, column) for r in truth.records] for column in PANORAMAS_COLUMNS]
        return self._write_table(PANORAMAS_TRUTH_FILE, PANORAMAS_TRUTH_COLUMNS, [*values, truth.outlier.astype(int)],
                                 lambda text, name: parse_panoramas_truth_csv(text, name, self.path / PANORAMAS_DIR))
