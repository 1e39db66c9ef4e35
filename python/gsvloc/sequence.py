"""Whole drives: the INS/EKF with GNSS, VO and street-view fixes every k-th frame, written as they are computed.

:func:`localize_sequence` runs over a drive in time order. The filter
(:class:`gsvloc.ins.InsRunner`) predicts at IMU rate and takes the GNSS fixes
and the vehicle speed. At each camera frame it stops for:

- a VO update: the frame-to-frame motion of :class:`gsvloc.vo.VisualOdometry`,
  scaled by the AR poses, as a velocity in the device's axes;
- on every ``streetview_every``-th frame, a street-view fix from
  :func:`gsvloc.localize_frame` with the filter's prediction as its prior: the
  camera centre with its covariance, and its heading.

Every update is gated (and reported in ``updates.csv``). Each frame gets one
row per source in ``frames.csv``: ``fused`` (the filter's state at the frame),
``vo`` and ``streetview`` (their statuses, and the street-view position), plus
a ``gps`` row per fix. The rows are appended and flushed as they are computed,
so an interrupted run keeps every row it wrote; ``summary.json`` is written
(atomically) at the end, also after an interruption.

Drives: a :class:`gsvloc.Dataset` (a simulated or recorded drive in gsvloc's
format), a :class:`gsvloc.readers.Comma2k19Segment` (IMU, GNSS and speed, no
images), or a folder holding either.

Convention:
    Positions in the drive's local ENU frame; the filter tracks the device
    (the phone, whose axes are FRD). The camera centre is the device's plus
    ``cam_from_device``'s offset. Headings clockwise from north. Times in
    seconds on the drive's clock.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import cv2
import numpy as np

import gsvloc
from gsvloc import ins
from gsvloc._options import Options, check_number, fail
from gsvloc.dataset import Dataset
from gsvloc.evaluate import ape, distance_to_polyline, error_stats
from gsvloc.geo import LocalFrame
from gsvloc.geometry import exp_so3, log_so3, quat_wxyz_from_rotation
from gsvloc.io import InputError, write_json_atomic
from gsvloc.plots import plot_errors, plot_trajectory
from gsvloc.report import Track, write_geojson, write_gpx, write_kml, write_tum
from gsvloc.localize import LocalizeOptions, Panorama, Prior, localize_frame, virtual_cam_angles
from gsvloc.readers import Comma2k19Segment, read_comma2k19
from gsvloc.types import GpsFixes, ImuSamples
from gsvloc.vo import VisualOdometry, VoOptions, translation_norm_between

FRAME_COLUMNS = ["frame", "t_s", "source", "status", "lat_deg", "lon_deg", "alt_m", "heading_deg", "sigma_m",
                 "num_inliers", "error_m", "message"]
UPDATE_COLUMNS = ["t_s", "kind", "nis", "accepted"]
# Status of a "fused" row: the filter has a state, but no position update (GNSS or street view)
# was accepted within COASTING_AFTER_S.
COASTING_AFTER_S = 2.0
FUSED_STATUSES = ("ok", "coasting", "not_initialized", "no_imu")
APE_MAX_DT_S = 0.01  # nearest-timestamp association of the APE, as evo's default
# Everything a run may write into its folder; a run refuses a folder that holds any of them.
OUTPUT_FILES = ("frames.csv", "updates.csv", "summary.json", "trajectory_fused.tum", "trajectory_streetview.tum",
                "trajectory_gps.tum", "tracks.geojson", "tracks.gpx", "tracks.kml", "trajectory.png", "errors.png")


def _default_localize() -> LocalizeOptions:
    # The filter's prior stays out of the BA, so that a fix is independent of the state it updates.
    return LocalizeOptions(use_prior_position=False)


@dataclass(frozen=True)
class SequenceOptions(Options):
    """Options of :func:`localize_sequence`. Build from kwargs or :meth:`from_dict` (nested groups as dicts).

    Convention:
        Metres, seconds and degrees as the field names say.
    """

    streetview_every: int = 5  # street-view localization on every k-th frame; 0: never
    use_vo: bool = True  # VO velocity updates (needs images and AR poses for the scale)
    use_gps: bool = True  # GNSS updates (the filter still starts from the first fix)
    use_speed: bool = True  # vehicle speed updates, where the drive has them
    gnss: str = "ublox"  # comma2k19 only: the receiver, "ublox" or "qcom"
    gps_outage_s: tuple[float, float] | None = None  # (t0, t1) in seconds from the drive's start: GNSS dropped
    max_frames: int = 0  # process at most this many frames; 0: all
    vo_sigma_m_s: float = 0.3  # 1-sigma of each axis of a VO velocity
    vo_sigma_fraction: float = 0.05  # plus this fraction of the speed (AR scale error)
    vo_max_angle_deg: float = 15.0  # a VO step further than this from the device's forward axis is implausible
    standstill_speed_m_s: float = 0.3  # VO "no_motion" and the AR poses slower than this: a standstill
    zero_velocity_sigma_m_s: float = 0.05  # its zero-velocity update's sigma (at least the AR speed); 0: none
    streetview_min_sigma_m: float = 0.3  # floor on a street-view fix's 1-sigma per axis
    streetview_heading_sigma_deg: float = 1.0  # 1-sigma of a street-view fix's heading; 0: no heading update
    prior_min_sigma_m: float = 2.0  # the prior given to localize_frame is at least this uncertain
    start_from_streetview: bool = True  # before the course gives a heading, start from a street-view heading search
    start_min_inliers: int = 20  # inliers that fix needs
    prior_min_heading_sigma_deg: float = 2.0
    localize: LocalizeOptions = field(default_factory=_default_localize)
    ins: ins.InsOptions = field(default_factory=ins.InsOptions)
    vo: VoOptions = field(default_factory=VoOptions)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> SequenceOptions:
        values = dict(values)
        groups = {"localize": LocalizeOptions, "ins": ins.InsOptions, "vo": VoOptions}
        for name, kind in groups.items():
            if isinstance(values.get(name), Mapping):
                base = _default_localize().to_dict() if name == "localize" else {}
                values[name] = kind.from_dict({**base, **values[name]})
        if values.get("gps_outage_s") is not None:
            values["gps_outage_s"] = tuple(values["gps_outage_s"])
        return cls(**values)

    def check(self) -> None:
        check_number(self, "streetview_every", low=0, integer=True)
        check_number(self, "start_min_inliers", low=0, integer=True)
        for name in ("use_vo", "use_gps", "use_speed", "start_from_streetview"):
            if not isinstance(getattr(self, name), bool):
                fail(self, name, "must be a bool")
        if self.gnss not in ("ublox", "qcom"):
            fail(self, "gnss", "must be 'ublox' or 'qcom'")
        outage = self.gps_outage_s
        if outage is not None:
            ok = isinstance(outage, tuple) and len(outage) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in outage)
            if not ok or outage[0] > outage[1]:
                fail(self, "gps_outage_s", "must be None or (t0, t1) with finite t0 <= t1")
        check_number(self, "max_frames", low=0, integer=True)
        check_number(self, "vo_sigma_m_s", low=0.0, low_open=True)
        check_number(self, "vo_sigma_fraction", low=0.0)
        check_number(self, "vo_max_angle_deg", low=0.0, high=180.0, low_open=True)
        check_number(self, "zero_velocity_sigma_m_s", low=0.0)
        check_number(self, "standstill_speed_m_s", low=0.0)
        check_number(self, "streetview_min_sigma_m", low=0.0, low_open=True)
        check_number(self, "streetview_heading_sigma_deg", low=0.0)
        check_number(self, "prior_min_sigma_m", low=0.0, low_open=True)
        check_number(self, "prior_min_heading_sigma_deg", low=0.0, low_open=True)
        for name, kind in (("localize", LocalizeOptions), ("ins", ins.InsOptions), ("vo", VoOptions)):
            value = getattr(self, name)
            if not isinstance(value, kind):
                fail(self, name, f"must be a {kind.__name__}")
            value.check()


@dataclass
class Drive:
    """A drive as :func:`localize_sequence` sees it, whatever its source.

    Attributes:
        name: what it is called in the outputs.
        frame: the local ENU frame.
        imu, gps: the logs (GNSS dropouts are missing rows).
        course, speed: GNSS course and vehicle speed, or None.
        gps_latency_s: the GNSS logging latency.
        frame_t: (N,) camera frame times (the reference's times when there are no images).
        image: ``image(i)`` reads frame i, or None (no images).
        camera: the intrinsics, or None.
        cam_from_device: (3, 3) rotation; ``cam_in_device``: (3,) camera centre in device axes, metres.
        arkit: AR poses for the VO scale, or None.
        truth_t, truth_enu: ground truth of the camera centre at those times, or None.
        panoramas: what :func:`gsvloc.localize_frame` searches (a store or a list), or None.
        cleaning: what :func:`gsvloc.ins.clean_samples` dropped from each log.
        polyline_enu: (M, 2) the ground-truth route (the dataset's polyline, or the
            reference positions), or None.
    """

    name: str
    frame: LocalFrame
    imu: ImuSamples
    gps: GpsFixes
    course: Any
    speed: Any
    gps_latency_s: float
    frame_t: np.ndarray
    image: Callable[[int], np.ndarray] | None
    camera: Any
    cam_from_device: np.ndarray
    cam_in_device: np.ndarray
    arkit: Any
    truth_t: np.ndarray | None
    truth_enu: np.ndarray | None
    panoramas: Any
    cleaning: dict[str, ins.CleaningReport] = field(default_factory=dict)
    polyline_enu: np.ndarray | None = None  # (M, 2) the ground-truth route, east/north metres

    @property
    def num_frames(self) -> int:
        return len(self.frame_t)

    def truth_at(self, t_s) -> np.ndarray:
        """(..., 3) ground truth of the camera centre at ``t_s`` (NaN outside it or without one)."""
        t = np.asarray(t_s, float)
        if self.truth_t is None or len(self.truth_t) == 0:
            return np.full(t.shape + (3,), np.nan)
        return np.stack([np.interp(t, self.truth_t, self.truth_enu[:, i], left=np.nan, right=np.nan)
                         for i in range(3)], axis=-1)


def drive_ape(drive: Drive, t_s: np.ndarray, enu: np.ndarray, alignment: str = "none") -> dict:
    """Horizontal APE of estimates against the drive's timestamped ground truth, as a JSON-ready dict.

    Nearest-timestamp association within :data:`APE_MAX_DT_S` (evo's default). When no
    estimate has a ground-truth time that near, the dict holds ``error`` instead of figures.
    """
    try:
        result = ape(t_s, enu[:, :2], drive.truth_t, drive.truth_enu[:, :2], alignment=alignment,
                     max_dt_s=APE_MAX_DT_S)
    except ValueError as exc:  # e.g. no estimate within max_dt_s of a ground-truth time
        return {"error": str(exc)}
    return {"description": result.describe(), **result.stats.to_dict()}


def _cleaned_imu(imu: ImuSamples) -> tuple[ImuSamples, ins.CleaningReport]:
    report = ins.clean_samples(imu.t_s, imu.accel_m_s2, imu.gyro_rad_s)
    if report.num_kept == report.num_input:
        return imu, report
    k = report.kept
    return ImuSamples(imu.t_s[k], imu.accel_m_s2[k], imu.gyro_rad_s[k]), report


def _cleaned_gps(gps: GpsFixes, course) -> tuple[GpsFixes, Any, ins.CleaningReport]:
    report = ins.clean_samples(gps.t_s, gps.lat_deg, gps.lon_deg, gps.alt_m, gps.horizontal_accuracy_m)
    if report.num_kept == report.num_input:
        return gps, course, report
    k = report.kept
    fixes = GpsFixes(gps.t_s[k], gps.lat_deg[k], gps.lon_deg[k], gps.alt_m[k], gps.horizontal_accuracy_m[k])
    if course is not None and len(course.t_s) == report.num_input:
        course = type(course)(course.t_s[k], course.speed_m_s[k], course.bearing_deg[k])
    return fixes, course, report


def open_drive(source, options: SequenceOptions | None = None, *, panoramas=None) -> Drive:
    """The :class:`Drive` of a dataset, a comma2k19 segment, or a folder holding either.

    Args:
        source: a :class:`gsvloc.Dataset`, a :class:`Comma2k19Segment`, or a path.
        options: :class:`SequenceOptions` (``gnss`` picks the comma2k19 receiver).
        panoramas: a :class:`gsvloc.PanoramaStore` (or a list) to localize against
            instead of the dataset's own panoramas.

    Raises:
        InputError: a folder that is neither, or a dataset without IMU or GNSS.
    """
    options = SequenceOptions.coerce(options, "open_drive")
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if (path / "dataset.json").is_file():
            source = Dataset.open(path)
        elif (path / "processed_log").is_dir() and (path / "global_pose").is_dir():
            source = read_comma2k19(path)
        elif not path.exists():
            raise InputError(f"{path}: no such folder")
        else:
            raise InputError(f"{path}: neither a gsvloc dataset (dataset.json) nor a comma2k19 segment "
                             f"(processed_log/ and global_pose/)")
    if isinstance(source, Dataset):
        return _drive_of_dataset(source, panoramas)
    if isinstance(source, Comma2k19Segment):
        return _drive_of_comma2k19(source, options.gnss, panoramas)
    raise TypeError(f"open_drive: source must be a Dataset, a Comma2k19Segment or a path "
                    f"(got {type(source).__name__})")


def _drive_of_dataset(ds: Dataset, panoramas) -> Drive:
    if ds.imu is None or len(ds.imu) < 2:
        raise InputError(f"{ds.path}: the drive needs imu.csv with at least 2 samples")
    if ds.gps is None or len(ds.gps) == 0:
        raise InputError(f"{ds.path}: the drive needs gps.csv with at least one fix")
    imu, imu_report = _cleaned_imu(ds.imu)
    gps, _, gps_report = _cleaned_gps(ds.gps, None)
    rotation, translation = ds.cam_from_device
    truth_t = truth_enu = None
    if ds.ground_truth is not None and len(ds.ground_truth):
        gt = ds.ground_truth
        truth_t, truth_enu = gt.t_s, ds.enu_origin.to_enu(gt.lat_deg, gt.lon_deg, gt.alt_m).reshape(-1, 3)
    if panoramas is None and ds.panoramas:
        panoramas = [Panorama(r.pano_id, r.lat_deg, r.lon_deg, r.heading_deg, r.alt_m,
                              image_path=ds.panorama_path(r.pano_id)) for r in ds.panoramas]
    polyline = None
    if ds.polyline is not None and len(ds.polyline):
        polyline = ds.enu_origin.to_enu(ds.polyline[:, 0], ds.polyline[:, 1], 0.0).reshape(-1, 3)[:, :2]
    elif truth_enu is not None:
        polyline = truth_enu[:, :2]
    return Drive(
        polyline_enu=polyline, name=str(ds.meta.get("name", ds.path.name)), frame=ds.enu_origin, imu=imu, gps=gps, course=None, speed=None,
        gps_latency_s=0.0, frame_t=np.array([f.t_s for f in ds.frames], float),
        image=ds.frame_image if ds.frames else None, camera=ds.camera, cam_from_device=np.asarray(rotation, float),
        cam_in_device=-np.asarray(rotation, float).T @ np.asarray(translation, float), arkit=ds.arkit,
        truth_t=truth_t, truth_enu=truth_enu, panoramas=panoramas, cleaning={"imu": imu_report, "gps": gps_report})


def _drive_of_comma2k19(seg: Comma2k19Segment, receiver: str, panoramas) -> Drive:
    imu, imu_report = _cleaned_imu(seg.imu)
    gps, course, gps_report = _cleaned_gps(getattr(seg, f"gnss_{receiver}"), getattr(seg, f"gnss_{receiver}_course"))
    ref = seg.reference
    # The default mount of docs/dataset-format.md: cam x = device y, cam y = device z, cam z = device x.
    cam_from_device = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    return Drive(
        name=f"comma2k19:{seg.path.name}:{receiver}", frame=seg.frame, imu=imu, gps=gps, course=course,
        speed=seg.speed, gps_latency_s=float(getattr(seg, f"gnss_{receiver}_latency_s")), frame_t=ref.t_s.copy(),
        image=None, camera=None, cam_from_device=cam_from_device, cam_in_device=np.zeros(3), arkit=None,
        truth_t=ref.t_s, truth_enu=ref.position_enu(seg.frame), panoramas=panoramas,
        cleaning={"imu": imu_report, "gps": gps_report}, polyline_enu=ref.position_enu(seg.frame)[:, :2])


@dataclass(frozen=True)
class SequenceRow:
    """One row of ``frames.csv`` (see :data:`FRAME_COLUMNS`)."""

    frame: int
    t_s: float
    source: str  # "fused", "gps", "streetview" or "vo"
    status: str
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    heading_deg: float = math.nan
    sigma_m: float = math.nan  # horizontal 1-sigma (RMS of the east and north sigmas)
    num_inliers: int = 0
    error_m: float = math.nan  # horizontal distance to the ground truth at t_s
    message: str = ""


class _CsvAppender:
    """A CSV file written row by row, each row flushed as soon as it is complete."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        self.path = path
        self._file = open(path, "x", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(columns)
        self._file.flush()

    def write(self, values) -> None:
        self._writer.writerow([_cell(v) for v in values])
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


def _cell(value) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value).replace(",", ";").replace("\n", " ")


@dataclass
class SequenceResult:
    """What :func:`localize_sequence` computed.

    Attributes:
        rows: every row of ``frames.csv``, in the order written.
        updates: every filter update, accepted or rejected.
        summary: the content of ``summary.json`` (metrics, counts, options, versions).
        out_dir: where it was written, or None.
    """

    rows: list[SequenceRow]
    updates: list[ins.UpdateReport]
    summary: dict
    out_dir: Path | None

    def of(self, source: str) -> list[SequenceRow]:
        """The rows of one source."""
        return [r for r in self.rows if r.source == source]

    def rmse_m(self, source: str) -> float:
        """Horizontal RMSE against the ground truth of one source's rows that have an error (NaN if none)."""
        err = np.array([r.error_m for r in self.of(source) if math.isfinite(r.error_m)])
        return float(np.sqrt(np.mean(err ** 2))) if len(err) else math.nan

    def statuses(self, source: str) -> dict[str, int]:
        counts: dict[str, int] = {}
        for r in self.of(source):
            counts[r.status] = counts.get(r.status, 0) + 1
        return counts


class _Sequence:
    """The state of one run of :func:`localize_sequence`."""

    def __init__(self, drive: Drive, options: SequenceOptions, out_dir: Path | None) -> None:
        self.drive, self.options = drive, options
        self.rows: list[SequenceRow] = []
        self.frames_csv = self.updates_csv = None
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            for name in OUTPUT_FILES:
                if (out_dir / name).exists():
                    raise FileExistsError(f"localize_sequence: {out_dir / name} exists; a run never overwrites "
                                          f"one (choose another output folder)")
            self.frames_csv = _CsvAppender(out_dir / "frames.csv", FRAME_COLUMNS)
            self.updates_csv = _CsvAppender(out_dir / "updates.csv", UPDATE_COLUMNS)
        self.num_updates_written = 0
        t0 = float(drive.imu.t_s[0])
        outage = None
        if options.gps_outage_s is not None:
            outage = (t0 + options.gps_outage_s[0], t0 + options.gps_outage_s[1])
        self.outage = outage
        gps = drive.gps
        self.gps_usable = np.ones(len(gps.t_s), bool)
        if outage is not None:
            self.gps_usable &= ~((gps.t_s >= outage[0]) & (gps.t_s <= outage[1]))
        self.runner = None
        self.start_error = ""
        self.started_from = "course"
        try:
            self.runner = self._runner()
        except ValueError as exc:
            self.start_error = str(exc)
        self.can_start_from_streetview = (options.start_from_streetview and drive.panoramas is not None
                                          and drive.camera is not None and drive.image is not None)
        self.gps_enu = drive.frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m).reshape(-1, 3)
        self.gps_written = 0
        self.vo = None
        if options.use_vo and drive.image is not None and drive.camera is not None and drive.arkit is not None:
            self.vo = VisualOdometry(drive.camera, scale=drive.arkit, options=options.vo)
        self.last_vo_t: float | None = None
        self.last_position_update = -math.inf
        # (t_s, camera centre ENU, quat_wxyz of enu_from_cam) per source, for the TUM files.
        self.poses: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {"fused": [], "streetview": []}

    def _runner(self, heading_at=None) -> ins.InsRunner:
        drive, options = self.drive, self.options
        runner = ins.InsRunner(drive.imu, drive.gps, drive.frame, course=drive.course,
                               speed=drive.speed if options.use_speed else None, options=options.ins,
                               gps_outage_s=self.outage, gps_latency_s=drive.gps_latency_s, heading_at=heading_at)
        if not options.use_gps:
            runner.gps_keep[:] = False  # started from a fix, then no GNSS updates
        return runner

    # -------------------------------------------------------------- output

    def emit(self, row: SequenceRow) -> None:
        self.rows.append(row)
        if self.frames_csv is not None:
            self.frames_csv.write([getattr(row, c) for c in FRAME_COLUMNS])

    def flush_updates(self) -> None:
        if self.runner is None:
            return
        reports = self.runner.ekf.reports
        for r in reports[self.num_updates_written:]:
            if r.accepted and r.kind in ("gps", "streetview"):
                self.last_position_update = r.t_s
            if self.updates_csv is not None:
                self.updates_csv.write([r.t_s, r.kind, r.nis, r.accepted])
        self.num_updates_written = len(reports)

    def error_m(self, t_s: float, enu: np.ndarray) -> float:
        """The paper's metric: the distance to the ground-truth polyline (else to the truth at ``t_s``)."""
        if self.drive.polyline_enu is not None:
            return float(distance_to_polyline(enu[None, :2], self.drive.polyline_enu)[0][0])
        truth = self.drive.truth_at(t_s)
        return float(np.hypot(*(enu[:2] - truth[:2]))) if np.all(np.isfinite(truth[:2])) else math.nan

    def geodetic_row(self, frame: int, t_s: float, source: str, status: str, enu: np.ndarray, heading: float,
                     sigma: float, num_inliers: int = 0, message: str = "") -> SequenceRow:
        lat, lon, alt = self.drive.frame.to_geodetic(enu)
        return SequenceRow(frame, float(t_s), source, status, float(lat), float(lon), float(alt), float(heading),
                           float(sigma), int(num_inliers), self.error_m(t_s, enu), message)

    def emit_gps_until(self, frame: int, t_s: float) -> None:
        gps = self.drive.gps
        while self.gps_written < len(gps.t_s) and gps.t_s[self.gps_written] <= t_s:
            k = self.gps_written
            dropped = self.outage is not None and self.outage[0] <= gps.t_s[k] <= self.outage[1]
            acc = float(gps.horizontal_accuracy_m[k])
            self.emit(self.geodetic_row(frame, gps.t_s[k], "gps", "dropped" if dropped else "ok", self.gps_enu[k],
                                        math.nan, acc))
            self.gps_written += 1

    # -------------------------------------------------------------- one frame

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The filter's camera centre (ENU) and enu_from_cam."""
        ekf = self.runner.ekf
        return ekf.position_m + ekf.rotation @ self.drive.cam_in_device, ekf.rotation @ self.drive.cam_from_device.T

    def frame(self, i: int) -> None:
        drive, options = self.drive, self.options
        t = float(drive.frame_t[i])
        runner = self.runner
        image, image_error = None, ""
        if drive.image is not None:
            try:
                image = drive.image(i)
            except (InputError, OSError, ValueError) as exc:
                image_error = str(exc)
        k = options.streetview_every
        if (runner is None or t < runner.t_start) and self.can_start_from_streetview and k > 0 and i % k == 0 \
                and image is not None and self._start_from_streetview(i, t, image):
            self.emit_gps_until(i, t)
            if self.vo is not None:
                self._vo_step(i, t, image, update=False)
            self.fused_row(i, t)
            return
        if runner is None or t < runner.t_start:
            status = "not_initialized"
            message = self.start_error or "before the first GNSS fix with a course"
            self.emit_gps_until(i, t)
            if self.vo is not None and image is not None:
                self._vo_step(i, t, image, update=False)
            self.emit(SequenceRow(i, t, "fused", status, message=message))
            return
        if t > runner.t_end:
            self.emit_gps_until(i, t)
            self.emit(SequenceRow(i, t, "fused", "no_imu", message="after the end of the IMU log"))
            return
        runner.advance(t)
        self.flush_updates()
        self.emit_gps_until(i, t)
        if self.vo is not None:
            if image is not None:
                self._vo_step(i, t, image, update=True)
            else:
                self.emit(SequenceRow(i, t, "vo", "bad_image", message=image_error))
        if k > 0 and i % k == 0 and drive.panoramas is not None and drive.camera is not None:
            if image is not None:
                self._streetview(i, t, image)
            elif drive.image is not None:
                self.emit(SequenceRow(i, t, "streetview", "bad_image", message=image_error))
        self.flush_updates()
        self.fused_row(i, t)

    def fused_row(self, i: int, t: float) -> None:
        """The filter's state at frame i as its "fused" row (after writing the frame's updates)."""
        self.flush_updates()
        ekf = self.runner.ekf
        cam, enu_from_cam = self.camera_pose()
        sigma = float(np.sqrt(0.5 * (ekf.covariance[3, 3] + ekf.covariance[4, 4])))
        status = "ok" if t - self.last_position_update <= COASTING_AFTER_S else "coasting"
        self.emit(self.geodetic_row(i, t, "fused", status, cam, virtual_cam_angles(enu_from_cam)[0], sigma))
        self.poses["fused"].append((t, cam.copy(), quat_wxyz_from_rotation(enu_from_cam)))

    def _vo_step(self, i: int, t: float, image: np.ndarray, update: bool) -> None:
        step = self.vo.add(image, t)
        dt = math.nan if self.last_vo_t is None else t - self.last_vo_t
        self.last_vo_t = t
        if step.motion is None:
            self.emit(SequenceRow(i, t, "vo", "first_frame"))
            return
        options = self.options
        motion = step.motion
        if step.status == "no_motion" and update and options.zero_velocity_sigma_m_s > 0:
            # The image does not move and the AR poses barely do (their noise is about 1 cm per frame):
            # the vehicle stands still, or creeps at most at the AR speed, which becomes the sigma.
            try:
                ar_speed = translation_norm_between(self.drive.arkit, t - dt, t) / dt
            except ValueError:
                ar_speed = math.inf
            if ar_speed < options.standstill_speed_m_s:
                report = self.runner.ekf.update_body_velocity(
                    np.zeros(3), max(options.zero_velocity_sigma_m_s, ar_speed), "zero_velocity")
                self.emit(SequenceRow(i, t, "vo", "standing" if report.accepted else "rejected",
                                      num_inliers=motion.num_inliers, message=f"nis {report.nis:.3g}"))
                return
        if step.status != "ok" or not math.isfinite(step.scale_m) or not update:
            self.emit(SequenceRow(i, t, "vo", step.status if step.status != "ok" else "not_used",
                                  num_inliers=motion.num_inliers))
            return
        # Camera b's centre in camera a's axes, in the axes half-way between the two frames, as device axes.
        d_a = -motion.rotation.T @ (motion.translation_dir * step.scale_m)
        half = exp_so3(0.5 * log_so3(motion.rotation))
        v_device = self.drive.cam_from_device.T @ (half @ d_a) / dt
        speed = float(np.linalg.norm(v_device))
        angle = math.degrees(math.acos(np.clip(v_device[0] / speed, -1.0, 1.0))) if speed > 0 else 0.0
        if angle > options.vo_max_angle_deg:
            # A car moves along its forward axis: a step far off it is a wrong essential matrix.
            self.emit(SequenceRow(i, t, "vo", "implausible", num_inliers=motion.num_inliers,
                                  message=f"{angle:.0f} deg off the forward axis"))
            return
        sigma = math.hypot(options.vo_sigma_m_s, options.vo_sigma_fraction * speed)
        report = self.runner.ekf.update_body_velocity(v_device, sigma, "vo")
        self.emit(SequenceRow(i, t, "vo", "ok" if report.accepted else "rejected", num_inliers=motion.num_inliers,
                              message=f"nis {report.nis:.3g}"))

    def _streetview(self, i: int, t: float, image: np.ndarray) -> None:
        drive, options, ekf = self.drive, self.options, self.runner.ekf
        cam, enu_from_cam = self.camera_pose()
        lat, lon, _ = drive.frame.to_geodetic(cam)
        heading = virtual_cam_angles(enu_from_cam)[0]
        sigma = max(options.prior_min_sigma_m, float(np.sqrt(0.5 * (ekf.covariance[3, 3] + ekf.covariance[4, 4]))))
        heading_sigma = max(options.prior_min_heading_sigma_deg, math.degrees(math.sqrt(ekf.covariance[2, 2])))
        prior = Prior(float(lat), float(lon), float(heading), sigma, heading_sigma)
        result = localize_frame(image, drive.panoramas, drive.camera, prior, options.localize)
        if not result.ok:
            self.emit(SequenceRow(i, t, "streetview", result.status, message=result.message))
            return
        self._apply_streetview(i, t, result)

    def _apply_streetview(self, i: int, t: float, result) -> None:
        """A street-view fix as a gated position update (and heading, when accepted), with its row."""
        drive, options, ekf = self.drive, self.options, self.runner.ekf
        cam, _ = self.camera_pose()
        has_alt = math.isfinite(result.alt_m)
        cam_sv = drive.frame.to_enu(result.lat_deg, result.lon_deg, result.alt_m if has_alt else cam[2])
        enu_from_body = result.enu_from_cam @ drive.cam_from_device
        device = cam_sv - enu_from_body @ drive.cam_in_device
        cov = np.asarray(result.position_covariance, float)
        if not np.all(np.isfinite(cov)):
            cov = np.diag([1.0, 1.0, 4.0])  # no covariance from the solver: a metre-level fix
        cov = cov + np.eye(3) * options.streetview_min_sigma_m ** 2
        if has_alt:
            report = ekf.update_position(device, cov, "streetview")
        else:
            report = ekf.update_position(device[:2], cov[:2, :2], "streetview")
        if report.accepted and options.streetview_heading_sigma_deg > 0:
            ekf.update_heading(ins.heading_deg_of(enu_from_body), options.streetview_heading_sigma_deg,
                               "streetview_heading")
        sv_sigma = float(np.sqrt(0.5 * (cov[0, 0] + cov[1, 1])))
        self.poses["streetview"].append((t, cam_sv.copy(), quat_wxyz_from_rotation(result.enu_from_cam)))
        self.emit(self.geodetic_row(i, t, "streetview", "ok" if report.accepted else "rejected", cam_sv,
                                    result.heading_deg, sv_sigma, result.num_inliers,
                                    "" if report.accepted else f"gated out (nis {report.nis:.3g})"))

    def _start_from_streetview(self, i: int, t: float, image: np.ndarray) -> bool:
        """Before the course gives a heading: a street-view fix with its heading searched starts the filter."""
        drive, options = self.drive, self.options
        gps = drive.gps
        kept = np.flatnonzero((gps.t_s <= t + 1.0) & self.gps_usable)
        if not len(kept):
            return False
        k = int(kept[-1])
        prior = Prior(float(gps.lat_deg[k]), float(gps.lon_deg[k]), None,
                      max(options.prior_min_sigma_m, float(gps.horizontal_accuracy_m[k])), 180.0)
        result = localize_frame(image, drive.panoramas, drive.camera, prior, options.localize)
        if not result.ok or result.num_inliers < options.start_min_inliers:
            self.emit(SequenceRow(i, t, "streetview", result.status if not result.ok else "not_used",
                                  num_inliers=result.num_inliers,
                                  message=result.message or "too few inliers to start the filter from"))
            return False
        heading = ins.heading_deg_of(result.enu_from_cam @ drive.cam_from_device)
        try:
            runner = self._runner(heading_at=(t, heading))
        except ValueError:
            return False
        if runner.t_start > t:
            return False
        self.runner, self.start_error = runner, ""
        self.started_from = "streetview"
        runner.advance(t)
        self.flush_updates()
        self._apply_streetview(i, t, result)
        return True

    # -------------------------------------------------------------- end

    def summary(self, elapsed_s: float, interrupted: bool) -> dict:
        drive = self.drive
        sources = {}
        for source in ("fused", "gps", "streetview", "vo"):
            rows = [r for r in self.rows if r.source == source]
            counts: dict[str, int] = {}
            for r in rows:
                counts[r.status] = counts.get(r.status, 0) + 1
            entry = {"rows": len(rows), "statuses": counts}
            used = [r for r in rows if r.status in ("ok", "coasting") and math.isfinite(r.lat_deg)]
            if drive.polyline_enu is not None and source != "vo":
                entry["error"] = error_stats([r.error_m for r in used]).to_dict()
            if drive.truth_t is not None and used:
                enu = drive.frame.to_enu([r.lat_deg for r in used], [r.lon_deg for r in used],
                                         [r.alt_m for r in used]).reshape(-1, 3)
                entry["ape"] = drive_ape(drive, np.array([r.t_s for r in used]), enu)
            sources[source] = entry
        kinds: dict[str, dict[str, int]] = {}
        for r in (self.runner.ekf.reports if self.runner is not None else []):
            k = kinds.setdefault(r.kind, {"accepted": 0, "rejected": 0})
            k["accepted" if r.accepted else "rejected"] += 1
        return {
            "drive": drive.name,
            "num_frames": drive.num_frames,
            "frames_processed": len({r.frame for r in self.rows if r.source == "fused"}),
            "interrupted": interrupted,
            "elapsed_s": elapsed_s,
            "filter_start_t_s": None if self.runner is None else self.runner.t_start,
            "filter_started_from": None if self.runner is None else self.started_from,
            "filter_start_error": self.start_error,
            "error_metric": ("the paper's: horizontal distance from each estimate to the nearest segment of the "
                             "ground-truth polyline, metres (error.*); ape.*: time-aligned horizontal APE"),
            "sources": sources,
            "updates": kinds,
            "cleaning": {name: {"input": r.num_input, "non_finite": r.num_non_finite, "duplicates": r.num_duplicates,
                                "out_of_order": r.num_out_of_order} for name, r in drive.cleaning.items()},
            "options": _jsonable(self.options.to_dict()),
            "versions": {"gsvloc": gsvloc.__version__, "numpy": np.__version__, "opencv_python": cv2.__version__,
                         "native": _jsonable(gsvloc.build_info())},
        }

    def write_outputs(self, out: Path) -> dict[str, str]:
        """Trajectories (TUM), tracks (GeoJSON, GPX, KML) and plots of what was computed; returns the files."""
        drive, files = self.drive, {}
        for source, poses in self.poses.items():
            if poses:
                t, p, q = (np.array(v) for v in zip(*poses))
                files[f"{source}_tum"] = write_tum(out / f"trajectory_{source}.tum", t, p, q).name
        gps_rows = [r for r in self.rows if r.source == "gps" and r.status == "ok"]
        if gps_rows:
            t = np.array([r.t_s for r in gps_rows])
            p = drive.frame.to_enu([r.lat_deg for r in gps_rows], [r.lon_deg for r in gps_rows],
                                   [r.alt_m for r in gps_rows]).reshape(-1, 3)
            files["gps_tum"] = write_tum(out / "trajectory_gps.tum", t, p).name
        tracks, enu_tracks, errors = {}, {}, {}
        if drive.polyline_enu is not None:
            lat, lon, _ = drive.frame.to_geodetic(np.column_stack([drive.polyline_enu, np.zeros(len(drive.polyline_enu))]))
            tracks["ground_truth"] = Track(np.atleast_1d(lat), np.atleast_1d(lon))
        for source in ("gps", "streetview", "fused"):
            rows = [r for r in self.rows if r.source == source and math.isfinite(r.lat_deg)
                    and r.status in ("ok", "coasting")]
            if not rows:
                continue
            lat, lon, alt, t = (np.array([getattr(r, k) for r in rows]) for k in ("lat_deg", "lon_deg", "alt_m", "t_s"))
            tracks[source] = Track(lat, lon, alt, t)
            enu_tracks[source] = drive.frame.to_enu(lat, lon, alt).reshape(-1, 3)[:, :2]
            errors[source] = (t - float(drive.imu.t_s[0]), np.array([r.error_m for r in rows]))
        if tracks:
            files["geojson"] = write_geojson(out / "tracks.geojson", tracks).name
            files["gpx"] = write_gpx(out / "tracks.gpx", tracks).name
            files["kml"] = write_kml(out / "tracks.kml", tracks, name=drive.name).name
        if enu_tracks:
            files["trajectory_plot"] = plot_trajectory(out / "trajectory.png", enu_tracks, drive.polyline_enu,
                                                       title=drive.name).name
            if drive.polyline_enu is not None:
                files["error_plot"] = plot_errors(out / "errors.png", errors, xlabel="time from the start (s)",
                                                  title=f"{drive.name}: distance to the ground-truth polyline").name
        return files

    def close(self) -> None:
        for f in (self.frames_csv, self.updates_csv):
            if f is not None:
                f.close()


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def localize_sequence(dataset, options: SequenceOptions | Mapping[str, Any] | None = None, *,
                      out_dir: str | os.PathLike | None = None, panoramas=None,
                      progress: bool = False) -> SequenceResult:
    """Localize a whole drive: the INS/EKF with GNSS, VO and street-view fixes.

    Args:
        dataset: a :class:`gsvloc.Dataset`, a comma2k19 segment
            (:func:`gsvloc.read_comma2k19`), a :class:`Drive`, or a folder holding
            a dataset or a segment.
        options: :class:`SequenceOptions`, a dict of its fields, or None.
        out_dir: where ``frames.csv``, ``updates.csv`` and ``summary.json`` go (rows
            are appended as they are computed), or None to keep them in memory only.
            Existing outputs there are never overwritten (``FileExistsError``).
        panoramas: a :class:`gsvloc.PanoramaStore` or list to localize against
            instead of the dataset's panoramas.
        progress: show a progress bar (tqdm).

    Returns:
        A :class:`SequenceResult`. Every frame has a ``fused`` row whose status is
        "ok", "coasting" (no position update accepted for 2 s), "not_initialized"
        (before the filter could start) or "no_imu" (after the IMU log).

    Raises:
        InputError: a drive that cannot be read.
        ValueError, TypeError: bad options.
        FileExistsError: outputs already in ``out_dir``.
    """
    options = SequenceOptions.coerce(options, "localize_sequence")
    drive = dataset if isinstance(dataset, Drive) else open_drive(dataset, options, panoramas=panoramas)
    if panoramas is not None and isinstance(dataset, Drive):
        drive = dataclasses.replace(drive, panoramas=panoramas)
    out = Path(out_dir) if out_dir is not None else None
    run = _Sequence(drive, options, out)
    count = drive.num_frames if options.max_frames == 0 else min(drive.num_frames, options.max_frames)
    start = time.perf_counter()
    interrupted = True
    try:
        from tqdm import tqdm

        for i in tqdm(range(count), desc=drive.name, unit="frame", disable=not progress, dynamic_ncols=True):
            run.frame(i)
        interrupted = False
    finally:
        run.flush_updates()
        run.close()
        summary = run.summary(time.perf_counter() - start, interrupted)
        if out is not None:
            # The summary first, so that a failure (or another interrupt) while plotting cannot lose it.
            summary["files"] = {"frames": "frames.csv", "updates": "updates.csv"}
            write_json_atomic(out / "summary.json", summary)
            summary["files"].update(run.write_outputs(out))
            write_json_atomic(out / "summary.json", summary)
    return SequenceResult(run.rows, list(run.runner.ekf.reports) if run.runner is not None else [], summary, out)


__all__ = ["Drive", "FRAME_COLUMNS", "FUSED_STATUSES", "SequenceOptions", "SequenceResult", "SequenceRow",
           "localize_sequence", "open_drive"]
