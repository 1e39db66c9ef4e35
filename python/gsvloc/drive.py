"""Drives as :func:`gsvloc.localize_sequence` sees them, whatever their source.

:func:`open_drive` adapts a :class:`gsvloc.Dataset` (a simulated or recorded
drive in gsvloc's format), a :class:`gsvloc.types.Comma2k19Segment` (IMU, GNSS
and speed, no images), or a folder holding either, into a :class:`Drive`, with
its logs cleaned (:func:`gsvloc.fusion.clean_samples`).

Convention:
    Positions in the drive's local ENU frame, metres; times in seconds on the
    drive's clock (:attr:`Drive.clock`: device boot seconds for comma2k19, the
    dataset's seconds for a gsvloc dataset). "From the start" counts from
    :attr:`Drive.t_start_s`, the first IMU sample. ``cam_from_device`` maps device (FRD) axes into the camera's
    (OpenCV) axes; ``cam_in_device`` is the camera centre in device axes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from gsvloc._core import Camera
from gsvloc.dataset import Dataset
from gsvloc.evaluate import APE_MAX_DT_S, ape_summary
from gsvloc.fusion.cleaning import CleaningReport, cleaned_gps, cleaned_imu
from gsvloc.geo import LocalFrame
from gsvloc.io import InputError
from gsvloc.localize import Panorama
from gsvloc.readers import read_comma2k19
from gsvloc.store import PanoramaStore
from gsvloc.types import Comma2k19Segment, GnssCourse, GpsFixes, ImuSamples, PoseSeries, SpeedSamples

if TYPE_CHECKING:
    from gsvloc.sequence import SequenceOptions



@dataclass
class Drive:
    """A drive as :func:`gsvloc.localize_sequence` sees it, whatever its source.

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
        cleaning: what :func:`gsvloc.fusion.clean_samples` dropped from each log.
        polyline_enu: (M, 2) the ground-truth route (the dataset's polyline, or the
            reference positions), or None.
        clock: what the drive's ``t_s`` count, in words (e.g. "device boot seconds").
        utc_minus_t_s: UTC as POSIX seconds minus ``t_s`` (``utc = t_s + utc_minus_t_s``),
            or None where the drive has no UTC reference.
    """

    name: str
    frame: LocalFrame
    imu: ImuSamples
    gps: GpsFixes
    course: GnssCourse | None
    speed: SpeedSamples | None
    gps_latency_s: float
    frame_t: np.ndarray
    image: Callable[[int], np.ndarray] | None
    camera: Camera | None
    cam_from_device: np.ndarray
    cam_in_device: np.ndarray
    arkit: PoseSeries | None
    truth_t: np.ndarray | None
    truth_enu: np.ndarray | None
    panoramas: PanoramaStore | Sequence[Panorama] | None
    cleaning: dict[str, CleaningReport] = field(default_factory=dict)
    polyline_enu: np.ndarray | None = None  # (M, 2) the ground-truth route, east/north metres
    clock: str = "the dataset's seconds (the t_s of its tables)"
    utc_minus_t_s: float | None = None  # utc (POSIX seconds) = t_s + utc_minus_t_s; None: no UTC reference

    @property
    def num_frames(self) -> int:
        return len(self.frame_t)

    @property
    def t_start_s(self) -> float:
        """The drive's start on its own clock, seconds: its first IMU sample.

        ``gps_outage_s``, ``t_from_start_s`` and the plots count from it.
        """
        return float(self.imu.t_s[0])

    def truth_at(self, t_s) -> np.ndarray:
        """(..., 3) ground truth of the camera centre at ``t_s`` (NaN outside it or without one)."""
        t = np.asarray(t_s, float)
        if self.truth_t is None or self.truth_enu is None or len(self.truth_t) == 0:
            return np.full(t.shape + (3,), np.nan)
        return np.stack([np.interp(t, self.truth_t, self.truth_enu[:, i], left=np.nan, right=np.nan)
                         for i in range(3)], axis=-1)


def drive_ape(drive: Drive, t_s: np.ndarray, enu: np.ndarray, alignment: str = "none") -> dict:
    """APE of estimates against the drive's timestamped ground truth, horizontal and 3-D, as a JSON-ready dict.

    :func:`gsvloc.evaluate.ape_summary` on the drive's truth (``"horizontal"``:
    ``evo_ape --project_to_plane xy``; ``"3d"``: evo's default): nearest-timestamp
    association within :data:`APE_MAX_DT_S` (evo's default); when no estimate has a
    ground-truth time that near, the dict holds ``error`` instead of figures.

    Args:
        drive: the drive, with ``truth_t`` and ``truth_enu``.
        t_s: (N,) times of the estimates on the drive's clock, seconds.
        enu: (N, 3) estimated positions in the drive's ENU frame, metres.
        alignment: one of :data:`gsvloc.evaluate.ALIGNMENTS`.
    """
    return ape_summary(t_s, enu, drive.truth_t, drive.truth_enu, alignment=alignment, max_dt_s=APE_MAX_DT_S)


def open_drive(source: Dataset | Comma2k19Segment | str | os.PathLike, options: SequenceOptions | None = None, *,
               panoramas: PanoramaStore | Sequence[Panorama] | None = None) -> Drive:
    """The :class:`Drive` of a dataset, a comma2k19 segment, or a folder holding either.

    Args:
        source: a :class:`gsvloc.Dataset`, a :class:`Comma2k19Segment`, or a path.
        options: :class:`gsvloc.sequence.SequenceOptions` (``gnss`` picks the comma2k19 receiver).
        panoramas: a :class:`gsvloc.PanoramaStore` (or a list) to localize against
            instead of the dataset's own panoramas.

    Raises:
        InputError: a folder that is neither, or a dataset without IMU or GNSS.
    """
    from gsvloc.sequence import SequenceOptions  # the run's options, whose module imports this one

    options = SequenceOptions.coerce(options, "open_drive")
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if (path / "dataset.json").is_file():
            source = Dataset.open(path, max_accel_m_s2=options.ins.max_accel_m_s2,
                                  max_gyro_rad_s=options.ins.max_gyro_rad_s)
        elif (path / "processed_log").is_dir() and (path / "global_pose").is_dir():
            source = read_comma2k19(path)
        elif not path.exists():
            raise InputError(f"{path}: no such folder")
        else:
            raise InputError(f"{path}: neither a gsvloc dataset (dataset.json) nor a comma2k19 segment "
                             f"(processed_log/ and global_pose/)")
    limits = (options.ins.max_accel_m_s2, options.ins.max_gyro_rad_s)  # |accel| m/s^2, |gyro| rad/s
    if isinstance(source, Dataset):
        return _drive_of_dataset(source, panoramas, limits)
    if isinstance(source, Comma2k19Segment):
        return _drive_of_comma2k19(source, options.gnss, panoramas, limits)
    raise TypeError(f"open_drive: source must be a Dataset, a Comma2k19Segment or a path "
                    f"(got {type(source).__name__})")


def _drive_of_dataset(ds: Dataset, panoramas: PanoramaStore | Sequence[Panorama] | None,
                      limits: tuple[float, float]) -> Drive:
    if ds.imu is None or len(ds.imu) < 2:
        raise InputError(f"{ds.path}: the drive needs imu.csv with at least 2 samples")
    if ds.gps is None or len(ds.gps) == 0:
        raise InputError(f"{ds.path}: the drive needs gps.csv with at least one fix")
    # The reader dropped (and listed) the physically impossible rows of imu.csv already.
    imu, imu_report = cleaned_imu(ds.imu, max_accel_m_s2=limits[0], max_gyro_rad_s=limits[1], name="imu.csv",
                                  implausible=ds.imu_implausible)
    gps, _, gps_report = cleaned_gps(ds.gps, None)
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
        polyline_enu=polyline, name=str(ds.meta.get("name", ds.path.name)), frame=ds.enu_origin, imu=imu, gps=gps,
        course=None, speed=None, gps_latency_s=0.0, frame_t=np.array([f.t_s for f in ds.frames], float),
        image=ds.frame_image if ds.frames else None, camera=ds.camera, cam_from_device=np.asarray(rotation, float),
        cam_in_device=-np.asarray(rotation, float).T @ np.asarray(translation, float), arkit=ds.arkit,
        truth_t=truth_t, truth_enu=truth_enu, panoramas=panoramas, cleaning={"imu": imu_report, "gps": gps_report})


def _drive_of_comma2k19(seg: Comma2k19Segment, receiver: str,
                        panoramas: PanoramaStore | Sequence[Panorama] | None, limits: tuple[float, float]) -> Drive:
    imu, imu_report = cleaned_imu(seg.imu, max_accel_m_s2=limits[0], max_gyro_rad_s=limits[1],
                                  name=f"{seg.path.name}/processed_log/IMU")
    gps, course, gps_report = cleaned_gps(getattr(seg, f"gnss_{receiver}"), getattr(seg, f"gnss_{receiver}_course"))
    ref = seg.reference
    # The default mount of docs/dataset-format.md: cam x = device y, cam y = device z, cam z = device x.
    cam_from_device = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    return Drive(
        name=f"comma2k19:{seg.path.name}:{receiver}", frame=seg.frame, imu=imu, gps=gps, course=course,
        speed=seg.speed, gps_latency_s=float(getattr(seg, f"gnss_{receiver}_latency_s")), frame_t=ref.t_s.copy(),
        image=None, camera=None, cam_from_device=cam_from_device, cam_in_device=np.zeros(3), arkit=None,
        truth_t=ref.t_s, truth_enu=ref.position_enu(seg.frame), panoramas=panoramas,
        cleaning={"imu": imu_report, "gps": gps_report}, polyline_enu=ref.position_enu(seg.frame)[:, :2],
        clock="device boot seconds, shared by all logs of the comma2k19 segment",
        utc_minus_t_s=getattr(seg, "utc_minus_t_s", None))


__all__ = ["APE_MAX_DT_S", "Drive", "drive_ape", "open_drive"]
