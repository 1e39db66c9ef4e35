"""Whole drives: the INS/EKF with GNSS, VO and street-view fixes every k-th frame, written as they are computed.

:func:`localize_sequence` runs over a drive (:mod:`gsvloc.drive`) in time
order. The filter (:class:`gsvloc.fusion.InsRunner`) predicts at IMU rate and
takes the GNSS fixes and the vehicle speed. At each camera frame it stops for:

- a VO update: the frame-to-frame motion of :class:`gsvloc.vo.VisualOdometry`,
  scaled by the AR poses, as a velocity in the device's axes (or, at a
  standstill, a zero-velocity update);
- on every ``streetview_every``-th frame, a street-view fix from
  :func:`gsvloc.localize_frame` with the filter's prediction as its prior: the
  camera centre with its covariance, and its heading.

The measurement models are :mod:`gsvloc.fusion.measurements`'; every update is
gated (and reported in ``updates.csv``). Each frame gets one row per source in
``frames.csv``: ``fused`` (the filter's state at the frame), ``vo`` and
``streetview`` (their statuses, and the street-view position), plus a ``gps``
row per fix. The rows are appended and flushed as they are computed, so an
interrupted run keeps every row it wrote; ``summary.json`` is written
(atomically) at the end, also after an interruption (:mod:`gsvloc.outputs`).

Convention:
    Positions in the drive's local ENU frame; the filter tracks the device
    (the phone, whose axes are FRD). The camera centre is the device's plus
    ``cam_from_device``'s offset. Headings clockwise from north. Times in
    seconds on the drive's clock, except ``gps_outage_s``, which counts from
    the drive's start (:attr:`gsvloc.drive.Drive.t_start_s`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from gsvloc._options import Options, check_number, fail
from gsvloc.drive import APE_MAX_DT_S, Drive, drive_ape, open_drive
from gsvloc.evaluate import distance_to_polyline
from gsvloc.fusion import InsEkf, InsOptions, InsRunner, measurements
from gsvloc.fusion.runner import REINIT_VELOCITY_SIGMA_M_S
from gsvloc.fusion.smoother import RtsSmoother, SmoothedState, finite_state
from gsvloc.fusion.state import VO_SCALE, heading_sigma_deg, horizontal_sigma_m, position_covariance
from gsvloc.geometry import heading_deg_of, quat_wxyz_from_rotation
from gsvloc.io import write_json_atomic
from gsvloc.localize import FrameFeatures, FrameResult, LocalizeOptions, Prior, localize_frame, virtual_cam_angles
from gsvloc.outputs import (BAD_IMAGE, COASTING_AFTER_S, FRAME_COLUMNS, FUSED_STATUSES, OUTPUT_FILES, UPDATE_COLUMNS,
                            RunWriter, SequenceResult, SequenceRow, nees_summary, run_summary, write_outputs)
from gsvloc.progress import progress as show_progress
from gsvloc.readers import USED_STATUSES
from gsvloc.lookahead import FrameInputs
from gsvloc.vo import VisualOdometry, VoOptions, VoStep, translation_norm_between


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
    gps_outage_s: tuple[float, float] | None = None  # (t0, t1) s from the drive's start (Drive.t_start_s): no GNSS
    max_frames: int = 0  # process at most this many frames; 0: all
    # Frames read, their VO steps and street-view frames' features computed this many frames ahead of the
    # filter, on a thread (gsvloc.lookahead); the output is the same bit for bit. 0: each in turn, in the
    # calling thread.
    read_ahead_frames: int = 8
    vo_sigma_m_s: float = 0.3  # 1-sigma of each axis of a VO velocity
    # plus this fraction of the speed: VO's white noise (the AR scale's drift is a state: InsOptions.vo_scale_sigma)
    vo_sigma_fraction: float = 0.05
    vo_max_angle_deg: float = 15.0  # a VO step further than this from the device's forward axis is implausible
    standstill_speed_m_s: float = 0.3  # VO "no_motion" and the AR poses slower than this: a standstill
    zero_velocity_sigma_m_s: float = 0.05  # its zero-velocity update's sigma (at least the AR speed); 0: none
    streetview_min_sigma_m: float = 0.3  # floor on a street-view fix's 1-sigma per axis
    streetview_heading_sigma_deg: float = 1.0  # 1-sigma of a street-view fix's heading; 0: no heading update
    streetview_track_gates: bool = True  # gate street-view fixes along and across the track too, each on its own
    # Student-t street-view noise with this many degrees of freedom (0: Gaussian): a fix that passes the gates
    # but fits worse than its dimension is weighed with a larger noise, (nu + NIS) / (nu + dof) times. Fixes
    # through a panorama whose metadata is metres off make the errors heavy-tailed.
    streetview_robust_dof: float = 3.0
    # Street-view fixes share panoramas (and their metadata errors) with the fixes just before them, and so
    # their errors: on the demo drive the correlation is 0.5 at 3-10 m, 0.3 at 10-15 m and 0.1 beyond 25 m. With
    # a length L > 0, a fix d metres after the last accepted one is weighed with its covariance times
    # (1 + rho) / (1 - rho), rho = exp(-d / L) (the gates test its own covariance). L = 10 m makes the fused
    # NEES consistent on the demo drive (95 % quantile: 91 % of frames, against 81 %) but costs accuracy (APE
    # 0.65 m against 0.53 m), so 0. The panorama offset states (InsOptions.max_panorama_states) model the
    # sharing itself, panorama by panorama.
    streetview_correlation_m: float = 0.0
    # The 1-sigma per axis of a panorama's metadata centre, as the filter's prior on that panorama's offset
    # state (InsOptions.max_panorama_states): the error that every fix through it shares. The bundle's own prior
    # (localize.bundle.pano_position_sigma_m, 1 m) is wider on purpose: a solver's robust prior. A fix's
    # covariance holds that prior's part, J (1 m)^2 J^T per panorama; the filter takes it out and puts in its own.
    streetview_pano_sigma_m: float = 0.5
    prior_min_sigma_m: float = 2.0  # the prior given to localize_frame is at least this uncertain
    start_from_streetview: bool = True  # before the course gives a heading, start from a street-view heading search
    start_min_inliers: int = 20  # inliers that fix needs
    prior_min_heading_sigma_deg: float = 2.0
    # After the run, smooth the filter's states over the whole drive (Rauch-Tung-Striebel,
    # gsvloc.fusion.smoother): "smoothed" rows, each frame's state given every measurement of the drive,
    # before and after it. Offline only: the "fused" rows stay the filter's, as they were at each frame.
    smooth: bool = True
    localize: LocalizeOptions = field(default_factory=_default_localize)
    ins: InsOptions = field(default_factory=InsOptions)
    vo: VoOptions = field(default_factory=VoOptions)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> SequenceOptions:
        values = dict(values)
        groups: dict[str, type[Options]] = {"localize": LocalizeOptions, "ins": InsOptions, "vo": VoOptions}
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
        for name in ("use_vo", "use_gps", "use_speed", "start_from_streetview", "streetview_track_gates", "smooth"):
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
        check_number(self, "read_ahead_frames", low=0, high=1000, integer=True)
        check_number(self, "vo_sigma_m_s", low=0.0, low_open=True)
        check_number(self, "vo_sigma_fraction", low=0.0)
        check_number(self, "vo_max_angle_deg", low=0.0, high=180.0, low_open=True)
        check_number(self, "zero_velocity_sigma_m_s", low=0.0)
        check_number(self, "standstill_speed_m_s", low=0.0)
        check_number(self, "streetview_min_sigma_m", low=0.0, low_open=True)
        check_number(self, "streetview_heading_sigma_deg", low=0.0)
        check_number(self, "streetview_correlation_m", low=0.0)
        check_number(self, "streetview_robust_dof", low=0.0)
        check_number(self, "streetview_pano_sigma_m", low=0.0, low_open=True)
        check_number(self, "prior_min_sigma_m", low=0.0, low_open=True)
        check_number(self, "prior_min_heading_sigma_deg", low=0.0, low_open=True)
        for name, kind in (("localize", LocalizeOptions), ("ins", InsOptions), ("vo", VoOptions)):
            value = getattr(self, name)
            if not isinstance(value, kind):
                fail(self, name, f"must be a {kind.__name__}")
            value.check()


class _Sequence:
    """The state of one run of :func:`localize_sequence`."""

    def __init__(self, drive: Drive, options: SequenceOptions, out_dir: Path | None, num_frames: int) -> None:
        self.drive, self.options = drive, options
        self.writer = RunWriter(out_dir, drive.t_start_s)
        self.rows = self.writer.rows
        self.num_updates_written = 0
        t0 = drive.t_start_s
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
        # Each frame's image, VO step and (on street-view frames) features, computed ahead of the filter.
        self.frame_features: FrameFeatures | None = None  # the current frame's, when read ahead
        self.inputs = FrameInputs(drive, self.vo, num_frames, options.read_ahead_frames,
                                  options.streetview_every if drive.panoramas is not None else 0, options.localize)
        self.last_vo_t: float | None = None
        self.last_position_update = -math.inf
        self.events_reported = 0  # the runner's events (divergences, restarts) already in a fused row
        # (t_s, camera centre ENU, quat_wxyz of enu_from_cam) per source, for the TUM files.
        self.poses: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {"fused": [], "streetview": [],
                                                                              "smoothed": []}
        # Panoramas that street-view fixes skipped (unreadable images): pano_id -> [frames, first reason].
        self.skipped_panoramas: dict[str, list] = {}
        self.cache_failures_before = getattr(drive.panoramas, "cache_write_failures", 0)
        # Horizontal NEES against the ground truth, where the drive has one: the fused state at every frame,
        # and every street-view fix with the covariance the filter was given.
        self.nees: dict[str, list[float]] = {"fused": [], "streetview": [], "smoothed": []}
        self.last_fix_m: np.ndarray | None = None  # the device's position at the last accepted street-view fix
        # The smoother of each filter (a restart starts another), and each fused row with where its state is
        # in them: (smoother, epoch), or None where the filter was not recorded (the heading search's bank).
        self.smoothers: list[RtsSmoother] = []
        self.fused_rows: list[tuple[SequenceRow, tuple[int, int] | None]] = []
        self.next_mark: tuple[int, int] | None = None
        self.smoothing: dict = {}

    def _runner(self, heading_at: tuple[float, float] | None = None) -> InsRunner:
        drive, options = self.drive, self.options
        runner = InsRunner(drive.imu, drive.gps, drive.frame, course=drive.course,
                           speed=drive.speed if options.use_speed else None, options=options.ins,
                           gps_outage_s=self.outage, gps_latency_s=drive.gps_latency_s, heading_at=heading_at)
        if not options.use_gps:
            runner.gps_keep[:] = False  # started from a fix, then no GNSS updates
        return runner

    # -------------------------------------------------------------- output

    def emit(self, row: SequenceRow) -> None:
        self.writer.row(row)
        if row.source == "fused":
            self.fused_rows.append((row, self.next_mark))
            self.next_mark = None

    def flush_updates(self) -> None:
        if self.runner is None:
            return
        reports = self.runner.ekf.reports
        for r in reports[self.num_updates_written:]:
            if r.accepted and r.kind in ("gps", "streetview"):
                self.last_position_update = r.t_s
            self.writer.update(r)
        self.num_updates_written = len(reports)

    def note_nees(self, source: str, t_s: float, enu: np.ndarray, covariance_m2: np.ndarray) -> None:
        """The horizontal NEES of an estimate against the truth at ``t_s`` (nothing without a truth)."""
        truth = self.drive.truth_at(t_s)
        e = enu[:2] - truth[:2]
        c = covariance_m2[:2, :2]
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(c))):
            return
        try:
            self.nees[source].append(float(e @ np.linalg.solve(c, e)))
        except np.linalg.LinAlgError:
            pass

    def error_m(self, t_s: float, enu: np.ndarray) -> float:
        """The paper's metric: the horizontal distance to the nearest segment of the ground-truth polyline.

        A drive without a polyline has no timed truth either (the polyline defaults to the
        truth's positions); should it have one, the distance to the truth at ``t_s`` is used.
        """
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

    @property
    def live(self) -> InsRunner:
        """The started filter: the steps that use it run only once it has started."""
        if self.runner is None:
            raise RuntimeError("_Sequence: the filter has not started")
        return self.runner

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The filter's camera centre (ENU) and enu_from_cam."""
        ekf = self.live.ekf
        return self.camera_of(ekf.position_m, ekf.rotation)

    def camera_of(self, device_enu: np.ndarray, enu_from_device: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The camera centre (ENU) and enu_from_cam of a device pose, through the drive's camera mount."""
        return device_enu + enu_from_device @ self.drive.cam_in_device, enu_from_device @ self.drive.cam_from_device.T

    def frame(self, i: int) -> None:
        drive, options = self.drive, self.options
        t = float(drive.frame_t[i])
        runner = self.runner
        frame = self.inputs.get(i)
        image, image_error, step = frame.image, frame.image_error, frame.vo_step
        self.frame_features = frame.features
        k = options.streetview_every
        if (runner is None or t < runner.t_start) and self.can_start_from_streetview and k > 0 and i % k == 0 \
                and image is not None and self._start_from_streetview(i, t, image):
            self.emit_gps_until(i, t)
            if step is not None:
                self._vo_step(i, t, step, update=False)
            self.fused_row(i, t)
            return
        if runner is None or t < runner.t_start:
            status = "not_initialized"
            message = self.start_error or "before the first GNSS fix with a course"
            self.emit_gps_until(i, t)
            if step is not None:
                self._vo_step(i, t, step, update=False)
            elif image is None and drive.image is not None:
                self._bad_image_rows(i, t, image_error)
            self.emit(SequenceRow(i, t, "fused", status, message=message))
            return
        if t > runner.t_end:
            self.emit_gps_until(i, t)
            self.emit(SequenceRow(i, t, "fused", "no_imu", message="after the end of the IMU log"))
            return
        runner.advance(t)
        self.flush_updates()
        self.emit_gps_until(i, t)
        if image is None and drive.image is not None:
            self._bad_image_rows(i, t, image_error)
        else:
            if step is not None:
                self._vo_step(i, t, step, update=True)
            streetview_frame = k > 0 and i % k == 0 and drive.panoramas is not None and drive.camera is not None
            if streetview_frame and image is not None:
                self._streetview(i, t, image)
        self.flush_updates()
        self.fused_row(i, t)

    def _bad_image_rows(self, i: int, t: float, image_error: str) -> None:
        """A frame whose image cannot be used (missing, undecodable, truncated): "bad_image" rows for VO and,
        on a street-view frame, for street view, with the reason."""
        k = self.options.streetview_every
        if self.vo is not None:
            self.emit(SequenceRow(i, t, "vo", BAD_IMAGE, message=image_error))
        if k > 0 and i % k == 0 and self.drive.panoramas is not None and self.drive.camera is not None:
            self.emit(SequenceRow(i, t, "streetview", BAD_IMAGE, message=image_error))

    def note_skipped(self, result: FrameResult) -> None:
        """Count the panoramas that a street-view fix skipped, for summary.json."""
        for pano_id, reason in result.skipped_panoramas.items():
            self.skipped_panoramas.setdefault(pano_id, [0, reason])[0] += 1

    def fused_row(self, i: int, t: float) -> None:
        """The filter's state at frame i as its "fused" row (after writing the frame's updates).

        A diverged filter (:meth:`gsvloc.fusion.InsRunner.check_health`) gives a "diverged" row
        without a position; the first row after a restart names what it restarted from.
        """
        self.flush_updates()
        runner = self.live
        healthy = runner.check_health()  # the frame's VO and street-view updates too
        events = runner.events[self.events_reported:]
        self.events_reported = len(runner.events)
        for event in events:
            if event.kind == "reinitialized":  # a restart puts the state on a fix, as a position update would
                self.last_position_update = max(self.last_position_update, event.t_s)
        if not healthy:
            since = next(e for e in reversed(runner.events) if e.kind == "diverged")
            self.emit(SequenceRow(i, t, "fused", "diverged",
                                  message=f"the filter diverged at t_s {since.t_s!r}: {since.message}; it restarts "
                                          f"from the next GNSS or street-view fix"))
            return
        restarts = [f"re-initialized at t_s {e.t_s!r} from {e.message}" for e in events if e.kind == "reinitialized"]
        ekf = runner.ekf
        cam, enu_from_cam = self.camera_pose()
        sigma = horizontal_sigma_m(position_covariance(ekf.covariance))
        self.note_nees("fused", t, cam, position_covariance(ekf.covariance))
        status = "ok" if t - self.last_position_update <= COASTING_AFTER_S else "coasting"
        if self.options.smooth and isinstance(ekf, InsEkf):
            smoother = ekf.smoother
            if smoother is None:
                smoother = RtsSmoother().attach(ekf)
                self.smoothers.append(smoother)
            self.next_mark = (self.smoothers.index(smoother), smoother.mark(ekf))
        self.emit(self.geodetic_row(i, t, "fused", status, cam, virtual_cam_angles(enu_from_cam)[0], sigma,
                                    message="; ".join(restarts)))
        self.poses["fused"].append((t, cam.copy(), quat_wxyz_from_rotation(enu_from_cam)))

    def _vo_step(self, i: int, t: float, step: VoStep, update: bool) -> None:
        """Frame i's VO step (computed by :attr:`inputs`) as a velocity update, or its status."""
        update = update and not (self.runner is not None and self.runner.diverged)  # no state to update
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
                arkit = self.drive.arkit
                ar_speed = translation_norm_between(arkit, t - dt, t) / dt if arkit is not None else math.inf
            except ValueError:
                ar_speed = math.inf
            if ar_speed < options.standstill_speed_m_s:
                report = self.live.ekf.update_zero_velocity(max(options.zero_velocity_sigma_m_s, ar_speed))
                self.emit(SequenceRow(i, t, "vo", "standing" if report.accepted else "rejected",
                                      num_inliers=motion.num_inliers, message=f"nis {report.nis:.3g}"))
                return
        if step.status != "ok" or not math.isfinite(step.scale_m) or not update:
            self.emit(SequenceRow(i, t, "vo", step.status if step.status != "ok" else "not_used",
                                  num_inliers=motion.num_inliers))
            return
        v_device = measurements.vo_device_velocity(motion.rotation, motion.translation_dir, step.scale_m, dt,
                                                   self.drive.cam_from_device)
        angle = measurements.forward_angle_deg(v_device)
        if angle > options.vo_max_angle_deg:
            # A car moves along its forward axis: a step far off it is a wrong essential matrix.
            self.emit(SequenceRow(i, t, "vo", "implausible", num_inliers=motion.num_inliers,
                                  message=f"{angle:.0f} deg off the forward axis"))
            return
        report = self.live.ekf.update_vo_velocity(v_device, options.vo_sigma_m_s, options.vo_sigma_fraction)
        self.emit(SequenceRow(i, t, "vo", "ok" if report.accepted else "rejected", num_inliers=motion.num_inliers,
                              message=f"nis {report.nis:.3g}"))

    def _streetview(self, i: int, t: float, image: np.ndarray) -> None:
        if not self.live.check_health():
            if not (self.can_start_from_streetview and self._restart_from_streetview(i, t, image)):
                self.emit(SequenceRow(i, t, "streetview", "not_used",
                                      message="the filter diverged: no prior to localize the frame with"))
            return
        drive, options, ekf = self.drive, self.options, self.live.ekf
        if drive.panoramas is None or drive.camera is None:  # not a street-view frame (see frame())
            return
        cam, enu_from_cam = self.camera_pose()
        lat, lon, _ = drive.frame.to_geodetic(cam)
        heading = virtual_cam_angles(enu_from_cam)[0]
        sigma = max(options.prior_min_sigma_m, horizontal_sigma_m(position_covariance(ekf.covariance)))
        heading_sigma = max(options.prior_min_heading_sigma_deg, heading_sigma_deg(ekf.covariance))
        try:
            prior = Prior(float(lat), float(lon), float(heading), sigma, heading_sigma)
        except ValueError as exc:  # a state the health checks let through, yet no prior: a status, not an abort
            self.emit(SequenceRow(i, t, "streetview", "not_used", message=f"no prior from the filter ({exc})"))
            return
        result = localize_frame(image, drive.panoramas, drive.camera, prior, options.localize,
                                features=self.frame_features)
        self.note_skipped(result)
        if not result.ok:
            self.emit(SequenceRow(i, t, "streetview", result.status, message=result.message))
            return
        self._apply_streetview(i, t, result)

    def _apply_streetview(self, i: int, t: float, result: FrameResult) -> None:
        """A street-view fix as a gated position update (and heading, when accepted), with its row."""
        drive, options, ekf = self.drive, self.options, self.live.ekf
        cam, _ = self.camera_pose()
        has_alt = math.isfinite(result.alt_m)
        cam_sv = drive.frame.to_enu(result.lat_deg, result.lon_deg, result.alt_m if has_alt else cam[2])
        # An ambiguous fix (a competing pose, e.g. one facade bay along) holds both poses in its covariance.
        cov = measurements.streetview_covariance(result.ambiguity_covariance(), options.streetview_min_sigma_m)
        moved = (float(np.hypot(*(ekf.position_m[:2] - self.last_fix_m[:2]))) if self.last_fix_m is not None
                 else math.inf)
        inflation = measurements.correlation_inflation(moved, options.streetview_correlation_m)
        # The panoramas the fix moves with: shared by the fixes around it (InsOptions.max_panorama_states).
        used = (tuple((u.pano_id, j) for u, j in zip(result.panoramas, result.pano_center_sensitivity))
                if len(result.pano_center_sensitivity) == len(result.panoramas) else ())
        report = ekf.update_streetview(cam_sv, result.enu_from_cam, cov, drive.cam_from_device, drive.cam_in_device,
                                       use_altitude=has_alt, heading_sigma_deg=options.streetview_heading_sigma_deg,
                                       track_gates=options.streetview_track_gates, inflation=inflation,
                                       panoramas=used, pano_sigma_m=options.streetview_pano_sigma_m,
                                       fix_pano_sigma_m=options.localize.bundle.pano_position_sigma_m,
                                       robust_dof=options.streetview_robust_dof)
        if report.accepted:
            self.last_fix_m = ekf.position_m.copy()
        self.poses["streetview"].append((t, cam_sv.copy(), quat_wxyz_from_rotation(result.enu_from_cam)))
        self.note_nees("streetview", t, cam_sv, cov)
        message = "; ".join(m for m in ("" if report.accepted else f"gated out ({report.reason})",
                                         result.message) if m)  # an ok result's message names skipped panoramas
        self.emit(self.geodetic_row(i, t, "streetview", "ok" if report.accepted else "rejected", cam_sv,
                                    result.heading_deg, horizontal_sigma_m(cov), result.num_inliers, message))

    def _searched_fix(self, i: int, t: float, image: np.ndarray, why: str) -> tuple[FrameResult | None, int]:
        """A street-view fix with its heading searched, about the last usable GNSS fix at ``t``.

        Returns the result when it is ok with ``start_min_inliers`` inliers (and the GNSS
        fix's index), else None after writing the frame's street-view row (``why``: the
        message of a result with too few inliers); (None, -1) when there is no GNSS fix
        or no panoramas to search, with no row written.
        """
        drive, options, gps = self.drive, self.options, self.drive.gps
        kept = np.flatnonzero((gps.t_s <= t + 1.0) & self.gps_usable)
        if not len(kept) or drive.panoramas is None or drive.camera is None:
            return None, -1
        k = int(kept[-1])
        prior = Prior(float(gps.lat_deg[k]), float(gps.lon_deg[k]), None,
                      max(options.prior_min_sigma_m, float(gps.horizontal_accuracy_m[k])), 180.0)
        result = localize_frame(image, drive.panoramas, drive.camera, prior, options.localize,
                                features=self.frame_features)
        self.note_skipped(result)
        if not result.ok or result.num_inliers < options.start_min_inliers:
            self.emit(SequenceRow(i, t, "streetview", result.status if not result.ok else "not_used",
                                  num_inliers=result.num_inliers, message=result.message or why))
            return None, k
        return result, k

    def _start_from_streetview(self, i: int, t: float, image: np.ndarray) -> bool:
        """Before the course gives a heading: a street-view fix with its heading searched starts the filter."""
        drive = self.drive
        result, _ = self._searched_fix(i, t, image, "too few inliers to start the filter from")
        if result is None:
            return False
        heading = heading_deg_of(measurements.enu_from_device(result.enu_from_cam, drive.cam_from_device))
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

    def _restart_from_streetview(self, i: int, t: float, image: np.ndarray) -> bool:
        """A diverged filter: a street-view fix with its heading searched (about the last GNSS fix) restarts it.

        Returns whether the frame's street-view row was written (the fix restarted the filter, or failed).
        """
        drive, gps, runner = self.drive, self.drive.gps, self.runner
        if runner is None:
            return False
        result, k = self._searched_fix(i, t, image, "the filter diverged, and too few inliers to restart it")
        if result is None:
            return k >= 0  # a row was written when a fix was tried
        alt = result.alt_m if math.isfinite(result.alt_m) else float(gps.alt_m[k])
        camera = drive.frame.to_enu(result.lat_deg, result.lon_deg, alt).reshape(3)
        device, enu_from_device = measurements.device_pose_of_camera(camera, result.enu_from_cam,
                                                                    drive.cam_from_device, drive.cam_in_device)
        course = runner.course
        j = int(np.clip(np.searchsorted(course.t_s, t), 0, len(course.t_s) - 1))
        speed = float(course.speed_m_s[j]) if len(course.t_s) and abs(course.t_s[j] - t) <= 1.0 else 0.0
        runner.reinitialize(t, device, heading_deg_of(enu_from_device), speed,
                                 f"the street-view fix of frame {i} ({result.num_inliers} inliers)",
                                 velocity_sigma_m_s=REINIT_VELOCITY_SIGMA_M_S)
        self._apply_streetview(i, t, result)
        return True

    # -------------------------------------------------------------- end

    def emit_smoothed(self) -> None:
        """After the run: a "smoothed" row per fused row (:attr:`SequenceOptions.smooth`).

        A frame the smoother holds gets its smoothed state; one it does not (the heading
        search's bank was live, or the filter diverged before it) gets the fused row's
        values, its message saying so.
        """
        states: list[list[SmoothedState]] = []
        for k, smoother in enumerate(self.smoothers):
            marked = [mark[1] for _, mark in self.fused_rows if mark is not None and mark[0] == k]
            states.append(smoother.smooth(last=max(marked)) if marked else [])
        smoothed, copied = 0, 0
        for row, mark in self.fused_rows:
            state = None
            if mark is not None and mark[1] < len(states[mark[0]]) and finite_state(states[mark[0]][mark[1]]):
                state = states[mark[0]][mark[1]]
            if state is None:
                why = "not smoothed: the filter's own state (no recorded filter at this frame)"
                used = row.status in USED_STATUSES
                copied += used
                self.emit(dataclasses.replace(row, source="smoothed",
                                              message="; ".join(m for m in (row.message, why if used else "") if m)))
                continue
            cam, enu_from_cam = self.camera_of(state.state.position_m, state.state.rotation)
            cov = state.position_covariance
            self.note_nees("smoothed", row.t_s, cam, cov)
            self.emit(self.geodetic_row(row.frame, row.t_s, "smoothed", row.status, cam,
                                        virtual_cam_angles(enu_from_cam)[0], horizontal_sigma_m(cov),
                                        message=row.message))
            self.poses["smoothed"].append((row.t_s, cam.copy(), quat_wxyz_from_rotation(enu_from_cam)))
            smoothed += 1
        self.smoothing = {"filters": len(self.smoothers), "epochs": sum(len(s.epochs) for s in self.smoothers),
                          "frames_smoothed": smoothed, "frames_filtered_only": copied,
                          "description": "Rauch-Tung-Striebel over the filter's epochs (gsvloc.fusion.smoother); "
                                         "frames_filtered_only: rows with the filter's own state, where no "
                                         "filter was recorded (the heading search's bank)"}

    def summary(self, elapsed_s: float, interrupted: bool) -> dict:
        """The content of ``summary.json`` (:func:`gsvloc.outputs.run_summary`)."""
        runner = self.runner
        started = runner is not None
        summary = run_summary(self.drive, self.rows, runner.ekf.reports if runner is not None else [],
                              self.options.to_dict(), elapsed_s=elapsed_s, interrupted=interrupted,
                              filter_start_t_s=runner.t_start if runner is not None else None,
                              filter_started_from=self.started_from if started else None,
                              filter_start_error=self.start_error)
        # Panoramas left out of street-view fixes for an unreadable image: per pano id, the frames and why.
        summary["skipped_panoramas"] = {pano_id: {"frames": n, "reason": reason}
                                        for pano_id, (n, reason) in sorted(self.skipped_panoramas.items())}
        # Views not written to the store's cache because another connection kept it locked.
        summary["cache_write_failures"] = getattr(self.drive.panoramas, "cache_write_failures", 0) - \
            self.cache_failures_before
        if self.options.smooth:
            summary["smoothing"] = self.smoothing
        summary["consistency"]["nees_horizontal"] = {source: nees_summary(values)
                                                     for source, values in self.nees.items() if values}
        # The filter's estimate of each panorama's metadata error (metadata minus the true centre), east/north.
        ekf = runner.ekf if runner is not None else None
        estimates = ekf.panorama_estimates() if isinstance(ekf, InsEkf) else {}
        summary["panorama_offsets"] = {
            pano_id: {"offset_m": offset.tolist(), "sigma_m": np.sqrt(np.diag(cov)).tolist()}
            for pano_id, (offset, cov) in sorted(estimates.items())}
        # The filter's last estimate of the VO velocities' scale error (VO is 1 + estimate times the truth).
        summary["vo_scale"] = None if ekf is None else {
            "estimate": float(ekf.vo_scale), "sigma": float(np.sqrt(ekf.covariance[VO_SCALE, VO_SCALE][0, 0]))}
        return summary

    def filter_health(self) -> dict:
        """``summary.json``'s ``filter_health``: IMU samples rejected, divergences and restarts of the filter."""
        cleaning = self.drive.cleaning.get("imu")
        read = cleaning.num_implausible if cleaning is not None else 0
        runner = self.runner
        refused = runner.num_imu_refused if runner is not None else 0
        events = runner.events if runner is not None else []
        return {
            "imu_samples_rejected": read + refused,
            "imu_samples_rejected_when_read": read,  # by the reader or the cleaning: cleaning.imu.implausible_rows
            "imu_samples_refused_by_filter": refused,
            "divergences": sum(e.kind == "diverged" for e in events),
            "reinitializations": sum(e.kind == "reinitialized" for e in events),
            "events": [{"t_s": e.t_s, "t_from_start_s": e.t_s - self.drive.t_start_s, "kind": e.kind,
                        "message": e.message} for e in events],
        }

    def close(self) -> None:
        self.inputs.close()
        self.writer.close()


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
        (before the filter could start), "diverged" (the filter's state failed its
        health checks, no position; it restarts from the next GNSS fix) or "no_imu"
        (after the IMU log). ``summary["filter_health"]`` counts the IMU samples
        rejected, the divergences and the restarts.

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
    count = drive.num_frames if options.max_frames == 0 else min(drive.num_frames, options.max_frames)
    run = _Sequence(drive, options, out, count)
    start = time.perf_counter()
    interrupted = True
    try:
        for i in show_progress(range(count), drive.name, "frame", enabled=progress):
            run.frame(i)
        interrupted = False
    finally:
        run.flush_updates()
        if options.smooth:
            run.emit_smoothed()
        run.close()
        summary = run.summary(time.perf_counter() - start, interrupted)
        summary["filter_health"] = run.filter_health()
        if out is not None:
            # The summary first, so that a failure (or another interrupt) while plotting cannot lose it.
            summary["files"] = {"frames": "frames.csv", "updates": "updates.csv"}
            write_json_atomic(out / "summary.json", summary)
            summary["files"].update(write_outputs(out, drive, run.rows, run.poses))
            write_json_atomic(out / "summary.json", summary)
    return SequenceResult(run.rows, list(run.runner.ekf.reports) if run.runner is not None else [], summary, out)


__all__ = ["APE_MAX_DT_S", "COASTING_AFTER_S", "Drive", "FRAME_COLUMNS", "FUSED_STATUSES", "OUTPUT_FILES",
           "SequenceOptions", "SequenceResult", "SequenceRow", "UPDATE_COLUMNS", "drive_ape", "localize_sequence",
           "open_drive"]
