"""What a run of :func:`gsvloc.localize_sequence` writes: rows, updates, the summary, trajectories, tracks, plots.

``frames.csv`` has one row per source and frame (:class:`SequenceRow`,
:data:`FRAME_COLUMNS`), ``updates.csv`` one row per filter update
(:data:`UPDATE_COLUMNS`). Both are appended and flushed row by row
(:class:`RunWriter`), so an interrupted run keeps every row it wrote.
:func:`run_summary` is the content of ``summary.json``; :func:`write_outputs`
writes the trajectories (TUM), tracks (GeoJSON, GPX, KML) and plots.

Convention:
    Geodetic rows in WGS-84 (lat, lon, alt); ENU metres about the drive's
    frame (its origin is in ``summary.json``'s ``enu_origin`` and in each TUM
    file's header); headings clockwise from north; TUM files hold the camera
    centre and ``enu_from_cam`` (written in TUM's x, y, z, w order by
    :func:`gsvloc.report.write_tum`). Two time bases: ``t_s`` (and TUM's
    timestamps) on the drive's own clock (``summary.json``'s ``clock``: device
    boot seconds for comma2k19), and ``t_from_start_s = t_s - t_start_s``,
    seconds from the drive's start (its first IMU sample), which the plots
    and ``gps_outage_s`` use.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import gsvloc
from gsvloc.drive import Drive, drive_ape
from gsvloc.evaluate import POLYLINE_METRIC, along_cross_track_errors, error_stats
from gsvloc.fusion.update import UpdateReport, chi2_quantile
from gsvloc.io import json_value
from gsvloc.plots import plot_errors, plot_trajectory
from gsvloc.readers import USED_STATUSES  # the statuses whose rows count in the metrics, tracks and plots
from gsvloc.report import Track, write_geojson, write_gpx, write_kml, write_tum

# t_s is on the drive's clock; t_from_start_s = t_s - the drive's t_start_s (written, not a SequenceRow field).
FRAME_COLUMNS = ["frame", "t_s", "t_from_start_s", "source", "status", "lat_deg", "lon_deg", "alt_m", "heading_deg",
                 "sigma_m", "num_inliers", "error_m", "message"]
UPDATE_COLUMNS = ["t_s", "t_from_start_s", "kind", "nis", "dof", "accepted", "reason"]
# Status of a "fused" row: the filter has a state, but no position update (GNSS or street view)
# was accepted within COASTING_AFTER_S.
COASTING_AFTER_S = 2.0
# "diverged": the filter's state failed its health checks (gsvloc.fusion.health); the row has no position.
FUSED_STATUSES = ("ok", "coasting", "not_initialized", "diverged", "no_imu")
MAX_LISTED_ROWS = 20  # summary.json lists at most this many dropped rows per log (it counts them all)
# Everything a run may write into its folder; a run refuses a folder that holds any of them.
OUTPUT_FILES = ("frames.csv", "updates.csv", "summary.json", "trajectory_fused.tum", "trajectory_streetview.tum",
                "trajectory_gps.tum", "trajectory_smoothed.tum", "tracks.geojson", "tracks.gpx", "tracks.kml", "trajectory.png", "errors.png")
# Status of a "vo" or "streetview" row whose frame image could not be used: missing, undecodable, or
# truncated or corrupt (gsvloc.io.read_image); its message says why. A street-view row otherwise has
# one of gsvloc.localize.STATUSES ("store_unavailable": the panorama store could not be queried),
# "rejected" (gated out) or "not_used"; its message also names the panoramas skipped as unreadable.
BAD_IMAGE = "bad_image"


@dataclass(frozen=True)
class SequenceRow:
    """One row of ``frames.csv`` (see :data:`FRAME_COLUMNS`)."""

    frame: int
    t_s: float
    source: str  # "fused", "gps", "streetview", "vo" or "smoothed"
    status: str
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    heading_deg: float = math.nan
    sigma_m: float = math.nan  # horizontal 1-sigma (RMS of the east and north sigmas)
    num_inliers: int = 0
    error_m: float = math.nan  # horizontal distance to the nearest segment of the ground-truth polyline
    message: str = ""


@dataclass
class SequenceResult:
    """What :func:`gsvloc.localize_sequence` computed.

    Attributes:
        rows: every row of ``frames.csv``, in the order written.
        updates: every filter update, accepted or rejected.
        summary: the content of ``summary.json`` (metrics, counts, options, versions).
        out_dir: where it was written, or None.
    """

    rows: list[SequenceRow]
    updates: list[UpdateReport]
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

    def sources(self) -> list[str]:
        """The sources that have rows, in the order they first appear."""
        return list(dict.fromkeys(r.source for r in self.rows))

    def __repr__(self) -> str:
        parts = []
        for source in self.sources():
            rows = self.of(source)
            ok = sum(r.status == "ok" for r in rows)
            rmse = self.rmse_m(source)
            parts.append(f"{source} {ok}/{len(rows)} ok" + (f", RMSE {rmse:.2f} m" if math.isfinite(rmse) else ""))
        where = f", out_dir={str(self.out_dir)!r}" if self.out_dir is not None else ""
        return f"SequenceResult({'; '.join(parts) or 'no rows'}; {len(self.updates)} updates{where})"

    def __str__(self) -> str:
        """A few lines for a person: per source, the rows, the statuses and the RMSE."""
        lines = ["SequenceResult" + (f" in {self.out_dir}" if self.out_dir is not None else "")]
        for source in self.sources():
            statuses = ", ".join(f"{k} {v}" for k, v in sorted(self.statuses(source).items()))
            lines.append(f"  {source:<10} {len(self.of(source))} rows ({statuses}), RMSE {self.rmse_m(source):.3f} m")
        accepted = sum(u.accepted for u in self.updates)
        lines.append(f"  updates    {len(self.updates)}, {accepted} accepted")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """Everything as JSON data (``json.dumps`` takes it; NaN is None): rows, updates, summary, out_dir."""
        return json_value({"rows": [dataclasses.asdict(r) for r in self.rows],
                           "updates": [dataclasses.asdict(u) for u in self.updates],
                           "summary": self.summary, "out_dir": None if self.out_dir is None else str(self.out_dir)})


class CsvAppender:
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


class RunWriter:
    """The rows of a run, kept in memory and, with an output folder, appended to ``frames.csv`` and ``updates.csv``.

    Args:
        out_dir: the run folder, or None to keep the rows in memory only.
        t_start_s: the drive's start on its clock; each written row also gets
            ``t_from_start_s = t_s - t_start_s``.

    Raises:
        FileExistsError: the folder already holds one of :data:`OUTPUT_FILES`.
    """

    def __init__(self, out_dir: Path | None, t_start_s: float = 0.0) -> None:
        self.t_start_s = float(t_start_s)
        self.rows: list[SequenceRow] = []
        self.frames_csv = self.updates_csv = None
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            for name in OUTPUT_FILES:
                if (out_dir / name).exists():
                    raise FileExistsError(f"localize_sequence: {out_dir / name} exists; a run never overwrites "
                                          f"one (choose another output folder)")
            self.frames_csv = CsvAppender(out_dir / "frames.csv", FRAME_COLUMNS)
            self.updates_csv = CsvAppender(out_dir / "updates.csv", UPDATE_COLUMNS)

    def row(self, row: SequenceRow) -> None:
        self.rows.append(row)
        if self.frames_csv is not None:
            self.frames_csv.write([row.t_s - self.t_start_s if c == "t_from_start_s" else getattr(row, c)
                                   for c in FRAME_COLUMNS])

    def update(self, report: UpdateReport) -> None:
        if self.updates_csv is not None:
            self.updates_csv.write([report.t_s, report.t_s - self.t_start_s, report.kind, report.nis, report.dof,
                                    report.accepted, report.reason])

    def close(self) -> None:
        for f in (self.frames_csv, self.updates_csv):
            if f is not None:
                f.close()


def _used(rows: list[SequenceRow], source: str) -> list[SequenceRow]:
    """The rows of ``source`` with a position that counts (:data:`USED_STATUSES`)."""
    return [r for r in rows if r.source == source and r.status in USED_STATUSES and math.isfinite(r.lat_deg)]


def _signed_stats(values: np.ndarray) -> dict:
    """:func:`gsvloc.evaluate.error_stats` of the absolute values, and the mean of the signed ones as ``bias_m``."""
    values = np.asarray(values, float)
    out = error_stats(np.abs(values)).to_dict()
    finite = values[np.isfinite(values)]
    out["bias_m"] = float(np.mean(finite)) if len(finite) else None
    return out


def track_components(enu: np.ndarray, polyline_enu: np.ndarray, t_s: np.ndarray, truth_t: np.ndarray,
                     truth_enu: np.ndarray) -> dict:
    """Errors along and across the track (:func:`gsvloc.evaluate.along_cross_track_errors`), as summary.json holds them.

    ``along``: where along the road the estimate is against where the truth was at its
    time (positive: ahead); ``cross``: the signed distance to the polyline (positive:
    left). Each holds the statistics of the absolute values and ``bias_m``, the signed mean.
    """
    _, cross, along = along_cross_track_errors(enu, polyline_enu, t_s, truth_t, truth_enu)
    return {"description": "along: station on the ground-truth polyline minus the truth's station at the same "
                           "time (+ ahead); cross: signed distance to the polyline (+ left); statistics of the "
                           "absolute values, bias_m the signed mean",
            "along": _signed_stats(along), "cross": _signed_stats(cross)}


CONSISTENCY_PROBABILITY = 0.95  # the two-sided band of the NIS consistency test


def update_consistency(reports: list[UpdateReport]) -> dict:
    """Per kind of update: the normalised innovation squared (NIS) against its chi-square distribution.

    For the accepted updates of each kind (with their dimension known), the NIS sum
    over the sum of the dimensions is 1 on average for a consistent filter; the
    band is the two-sided 95 % interval of ``chi2(D) / D`` for D the summed
    dimensions (white innovations assumed). ``in_gate_fraction`` is the share of
    the accepted updates inside their own 95 % quantile (0.95 when consistent). All
    of a kind's updates, rejected included, are counted in ``rejected``.
    """
    out: dict[str, dict] = {}
    for kind in sorted({r.kind for r in reports}):
        of_kind = [r for r in reports if r.kind == kind]
        used = [r for r in of_kind if r.accepted and r.dof > 0 and math.isfinite(r.nis)]
        entry: dict = {"accepted": len(used), "rejected": sum(not r.accepted for r in of_kind)}
        if used:
            dof = sum(r.dof for r in used)
            low = 1.0 - CONSISTENCY_PROBABILITY
            entry.update({
                "nis_mean": float(np.mean([r.nis for r in used])),
                "nis_per_dof": float(sum(r.nis for r in used) / dof),
                "band_per_dof": [chi2_quantile(0.5 * low, dof) / dof, chi2_quantile(1.0 - 0.5 * low, dof) / dof],
                "in_gate_fraction": float(np.mean([r.nis <= chi2_quantile(CONSISTENCY_PROBABILITY, r.dof)
                                                   for r in used])),
            })
            reasons: dict[str, int] = {}
            for r in of_kind:
                if not r.accepted:
                    key = r.reason.split(":")[0] or "rejected"
                    reasons[key] = reasons.get(key, 0) + 1
            entry["rejected_by"] = reasons
        out[kind] = entry
    return out


def nees_summary(nees) -> dict:
    """Horizontal (2-dof) NEES values against the truth: their mean (2 when consistent) and the share in the 95 % quantile.

    Successive values of a filter's state are correlated, so the share, not a band on
    the mean, is the test: 0.95 when the covariance describes the error.
    """
    values = np.asarray(nees, float)
    return {"count": int(len(values)), "dof": 2, "mean": float(np.mean(values)), "median": float(np.median(values)),
            "in_95_fraction": float(np.mean(values <= chi2_quantile(CONSISTENCY_PROBABILITY, 2))),
            "description": "e^T P^-1 e of the horizontal error against the ground truth, P the horizontal covariance "
                           "(fused: the filter's at each frame; streetview: the fix's as the filter was given it)"}


def run_summary(drive: Drive, rows: list[SequenceRow], reports: list[UpdateReport], options_dict: dict, *,
                elapsed_s: float, interrupted: bool, filter_start_t_s: float | None,
                filter_started_from: str | None, filter_start_error: str) -> dict:
    """The content of ``summary.json``: per-source counts, errors and APE, updates, cleaning, options, versions."""
    sources = {}
    for source in ("fused", "gps", "streetview", "vo", "smoothed"):
        of_source = [r for r in rows if r.source == source]
        counts: dict[str, int] = {}
        for r in of_source:
            counts[r.status] = counts.get(r.status, 0) + 1
        entry = {"rows": len(of_source), "statuses": counts}
        used = _used(rows, source)
        if drive.polyline_enu is not None and source != "vo":
            entry["error"] = error_stats([r.error_m for r in used]).to_dict()
        if drive.truth_t is not None and used:
            enu = drive.frame.to_enu([r.lat_deg for r in used], [r.lon_deg for r in used],
                                     [r.alt_m for r in used]).reshape(-1, 3)
            t_used = np.array([r.t_s for r in used])
            entry["ape"] = drive_ape(drive, t_used, enu)
            if drive.polyline_enu is not None and drive.truth_enu is not None:
                entry["track"] = track_components(enu[:, :2], drive.polyline_enu, t_used, drive.truth_t,
                                                  drive.truth_enu)
        sources[source] = entry
    kinds: dict[str, dict[str, int]] = {}
    for report in reports:
        k = kinds.setdefault(report.kind, {"accepted": 0, "rejected": 0})
        k["accepted" if report.accepted else "rejected"] += 1
    t_start = drive.t_start_s
    outage = options_dict.get("gps_outage_s")
    return {
        "drive": drive.name,
        "num_frames": drive.num_frames,
        "frames_processed": len({r.frame for r in rows if r.source == "fused"}),
        "interrupted": interrupted,
        "elapsed_s": elapsed_s,
        "filter_start_t_s": filter_start_t_s,
        "filter_started_from": filter_started_from,
        "filter_start_error": filter_start_error,
        "clock": f"t_s (frames.csv, updates.csv, TUM timestamps, filter_start_t_s): {drive.clock}",
        "t_start_s": t_start,
        "t_start_definition": "the drive's first IMU sample; t_from_start_s = t_s - t_start_s (plots, gps_outage_s)",
        "utc_minus_t_s": drive.utc_minus_t_s,
        "t_start_utc": _iso_utc(t_start, drive.utc_minus_t_s),
        "gps_outage": None if outage is None else {"t_from_start_s": list(outage),
                                                   "t_s": [t_start + float(v) for v in outage]},
        "enu_origin": enu_origin(drive),
        "error_metric": (f"the paper's (error.*): {POLYLINE_METRIC}, horizontal; ape.horizontal.*: time-aligned "
                         "APE in east/north (evo_ape --project_to_plane xy); ape.3d.*: time-aligned APE in 3-D "
                         "(evo_ape's default)"),
        "sources": sources,
        "updates": kinds,
        "consistency": update_consistency(reports),
        "cleaning": {name: {"input": r.num_input, "non_finite": r.num_non_finite, "duplicates": r.num_duplicates,
                            "out_of_order": r.num_out_of_order, "implausible": r.num_implausible,
                            "implausible_rows": list(r.implausible[:MAX_LISTED_ROWS])}
                     for name, r in drive.cleaning.items()},
        "options": json_value(options_dict),
        "versions": {"gsvloc": gsvloc.__version__, "numpy": np.__version__, "opencv_python": cv2.__version__,
                     "native": json_value(gsvloc.build_info())},
    }


def enu_origin(drive: Drive) -> dict:
    """The drive's ENU origin as ``summary.json`` records it: lat_deg, lon_deg, alt_m (WGS-84, ellipsoidal)."""
    return {"lat_deg": float(drive.frame.lat_deg), "lon_deg": float(drive.frame.lon_deg),
            "alt_m": float(drive.frame.alt_m), "datum": "WGS-84", "height": "ellipsoidal",
            "frame": "local ENU about this origin: x east, y north, z up, metres"}


def _iso_utc(t_s: float, utc_minus_t_s: float | None) -> str | None:
    """ISO 8601 UTC of a drive time, or None without a UTC reference."""
    if utc_minus_t_s is None:
        return None
    moment = datetime(1970, 1, 1, tzinfo=timezone.utc) + timedelta(seconds=float(t_s) + float(utc_minus_t_s))
    return moment.strftime("%Y-%m-%dT%H:%M:%S.") + f"{moment.microsecond:06d}Z"


def _tum_comments(drive: Drive, pose: str) -> list[str]:
    """The header lines of a run's TUM file after the origin: what the pose is, and the clock."""
    lines = [f"pose: {pose}",
             f"time: timestamp is t_s, seconds on the drive's clock ({drive.clock}); the drive starts at "
             f"t_start_s={drive.t_start_s!r} (its first IMU sample)"]
    if drive.utc_minus_t_s is not None:
        lines.append(f"utc: POSIX UTC seconds = timestamp + {float(drive.utc_minus_t_s)!r}")
    return lines


def write_outputs(out: Path, drive: Drive, rows: list[SequenceRow],
                  poses: dict[str, list[tuple[float, np.ndarray, np.ndarray]]]) -> dict[str, str]:
    """Trajectories (TUM), tracks (GeoJSON, GPX, KML) and plots of what was computed; returns the files.

    - ``trajectory_{source}.tum``: evo's TUM format, with the ENU origin, the
      pose and the clock in its ``#`` header (:func:`gsvloc.report.write_tum`).
    - ``tracks.geojson``, ``tracks.gpx``, ``tracks.kml``: the ``ground_truth``
      (the drive's timestamped truth with its heights where it has one, else
      the polyline) and the gps, streetview and fused estimates. GPX points
      carry UTC ``<time>`` where the drive has a UTC reference
      (``Drive.utc_minus_t_s``), and a track splits into ``<trkseg>`` at gaps
      in time (:func:`gsvloc.report.gpx_segments`).
    - ``trajectory.png``: the map, and the signed cross-track and along-track
      errors against the polyline (:func:`gsvloc.evaluate.along_cross_track_errors`);
      ``errors.png``: the distance to the polyline over time from the start.

    Args:
        out: the output folder.
        drive: the :class:`Drive`.
        rows: the run's rows.
        poses: per source, ``(t_s, camera centre ENU, quat_wxyz of enu_from_cam)`` for its TUM file.
    """
    files = {}
    camera = "the camera centre and enu_from_cam (camera axes x right, y down, z forward: OpenCV's)"
    for source, source_poses in poses.items():
        if source_poses:
            t, p, q = (np.array(v) for v in zip(*source_poses))
            files[f"{source}_tum"] = write_tum(out / f"trajectory_{source}.tum", t, p, q, origin=drive.frame,
                                               comments=_tum_comments(drive, camera)).name
    gps_rows = [r for r in rows if r.source == "gps" and r.status == "ok"]
    if gps_rows:
        t = np.array([r.t_s for r in gps_rows])
        p = drive.frame.to_enu([r.lat_deg for r in gps_rows], [r.lon_deg for r in gps_rows],
                               [r.alt_m for r in gps_rows]).reshape(-1, 3)
        comments = _tum_comments(drive, "the GNSS fix; the rotation is the identity (a fix has no orientation)")
        files["gps_tum"] = write_tum(out / "trajectory_gps.tum", t, p, origin=drive.frame, comments=comments).name
    tracks, enu_tracks, errors, track_errors = {}, {}, {}, {}
    t_start = drive.t_start_s
    if drive.truth_t is not None and len(drive.truth_t):
        lat, lon, alt = drive.frame.to_geodetic(drive.truth_enu)
        tracks["ground_truth"] = Track(np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(alt),
                                       np.asarray(drive.truth_t, float))
    elif drive.polyline_enu is not None:
        lat, lon, _ = drive.frame.to_geodetic(np.column_stack([drive.polyline_enu, np.zeros(len(drive.polyline_enu))]))
        tracks["ground_truth"] = Track(np.atleast_1d(lat), np.atleast_1d(lon))
    for source in ("gps", "streetview", "fused", "smoothed"):
        used = _used(rows, source)
        if not used:
            continue
        lat, lon, alt, t = (np.array([getattr(r, k) for r in used]) for k in ("lat_deg", "lon_deg", "alt_m", "t_s"))
        tracks[source] = Track(lat, lon, alt, t)
        enu_tracks[source] = drive.frame.to_enu(lat, lon, alt).reshape(-1, 3)[:, :2]
        errors[source] = (t - t_start, np.array([r.error_m for r in used]))
        if drive.polyline_enu is not None:
            timed = drive.truth_t is not None and len(drive.truth_t) > 0
            track_errors[source] = along_cross_track_errors(
                enu_tracks[source], drive.polyline_enu, t if timed else None, drive.truth_t if timed else None,
                drive.truth_enu if timed else None)
    if tracks:
        t0_utc = None
        if drive.utc_minus_t_s is not None:
            t0_utc = datetime(1970, 1, 1, tzinfo=timezone.utc) + timedelta(seconds=float(drive.utc_minus_t_s))
        files["geojson"] = write_geojson(out / "tracks.geojson", tracks).name
        files["gpx"] = write_gpx(out / "tracks.gpx", tracks, t0_utc=t0_utc).name
        files["kml"] = write_kml(out / "tracks.kml", tracks, name=drive.name).name
    if enu_tracks:
        files["trajectory_plot"] = plot_trajectory(out / "trajectory.png", enu_tracks, drive.polyline_enu,
                                                   title=drive.name, track_errors=track_errors or None).name
        if drive.polyline_enu is not None:
            files["error_plot"] = plot_errors(out / "errors.png", errors, xlabel="time from the start (s)",
                                              title=f"{drive.name}: distance to the ground-truth polyline").name
    return files


__all__ = ["BAD_IMAGE", "COASTING_AFTER_S", "FRAME_COLUMNS", "FUSED_STATUSES", "OUTPUT_FILES", "UPDATE_COLUMNS", "CsvAppender",
           "RunWriter", "SequenceResult", "SequenceRow", "enu_origin", "run_summary", "write_outputs"]
