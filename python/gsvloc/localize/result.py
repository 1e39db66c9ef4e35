"""What :func:`gsvloc.localize_frame` returns: a :class:`FrameResult` per frame."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from gsvloc import _core
from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.io import json_value

STATUSES = ("ok", "no_panorama_in_range", "too_few_matches", "too_few_tracks", "initialization_failed",
            "degenerate_geometry", "solver_failed", "too_few_inliers", "implausible_solution", "store_unavailable")



@dataclass(frozen=True)
class PanoramaUse:
    """What one panorama contributed to a frame's result."""

    pano_id: str
    distance_m: float  # m, from the prior
    view_heading_deg: float  # deg, heading of its virtual view
    num_matches: int  # putative matches (ratio test)
    num_kvld: int  # matches K-VLD kept
    num_tracks: int  # tracks of the geometry that it observes
    num_inliers: int  # of those, inliers of the final pose
    num_verified: int = 0  # K-VLD matches that its pair's relative pose kept (all of them without pair_check)
    num_chained: int = 0  # matches through another panorama's view (pano_tracks)


@dataclass(frozen=True)
class FrameResult:
    """The localization of one frame.

    Attributes:
        status: one of :data:`STATUSES`; the pose fields are NaN unless it is "ok";
            "store_unavailable": the store could not be queried (locked or damaged).
        message: why a frame failed; for every status it also names the panoramas
            skipped because their image could not be read ("" when ok and none was).
        lat_deg, lon_deg, alt_m: camera centre, WGS-84 (alt_m NaN when no panorama
            had an altitude).
        heading_deg, pitch_deg, roll_deg: camera orientation, virtual-camera convention.
        center_enu: (3,) camera centre in the local frame ``enu_origin``, metres.
        enu_from_cam: (3, 3) camera rotation (OpenCV axes) in that frame.
        position_covariance: (3, 3) ENU covariance of the centre, m^2 (Ceres covariance
            estimation; NaN where it could not be computed). With the pano prior it
            includes the panoramas' uncertainty; otherwise it is conditional on them.
        enu_origin: the local ENU frame of ``center_enu``.
        method, min_common_panoramas: what was run.
        panoramas: per panorama used, its matches and inliers.
        num_tracks, num_inliers: tracks in the geometry and inliers of the pose.
        rms_reprojection_px: phone-frame RMS reprojection error of the inliers.
        timings_ms: per stage ("panoramas", "views", "frame_features", "matching",
            "kvld", "geometry", "total"), milliseconds. "views", "matching" and "kvld"
            are sums over the panoramas; where they run in parallel
            (``LocalizeOptions.panorama_workers``), these and "frame_features" overlap,
            and their sum may exceed "total", which is always the call's wall time.
        skipped_panoramas: pano_id -> why, for each nearby panorama whose image could not
            be read or used (missing, undecodable, truncated, too small); it was left out.
        competing_center_enu: (3,) the centre of a second pose that the tracks this pose
            left out support, in ``enu_origin`` (NaN when there is none): an ambiguity, such
            as repeated facades one bay apart (``LocalizeOptions.competing_pose``).
        competing_num_inliers: that pose's inliers (0 when there is none).
        pano_center_sensitivity: (P, 3, 3), one per entry of ``panoramas``: how the centre
            moves with that panorama's metadata centre, ``d center_enu / d metadata``,
            linearised at the solution (zero for a panorama the pose did not use). Empty
            (0, 3, 3) when it was not computed: no position prior on the panoramas
            (``method="fixed"``), the SciPy solver, no covariance, or a failed frame.
            Fixes that share a panorama share its metadata error through it
            (:meth:`gsvloc.InsEkf.update_streetview`).
        variance_factor: the variance of unit weight of the pose's image observations,
            from its inliers' residuals over the redundancy (1 when the noise is as
            ``bundle.pixel_sigma_px`` says; ``gsvloc.BundleResult.variance_factor``). With
            ``bundle.scale_covariance`` (the default) ``position_covariance`` weighs the
            image observations by it; NaN for the SciPy solver or a failed frame.
    """

    status: str
    message: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    center_enu: np.ndarray
    enu_from_cam: np.ndarray
    position_covariance: np.ndarray
    enu_origin: LocalFrame | None
    method: str
    min_common_panoramas: int
    panoramas: tuple[PanoramaUse, ...]
    num_tracks: int
    num_inliers: int
    rms_reprojection_px: float
    timings_ms: dict[str, float]
    skipped_panoramas: dict[str, str] = dataclasses.field(default_factory=dict)
    competing_center_enu: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, np.nan))
    competing_num_inliers: int = 0
    pano_center_sensitivity: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3, 3)))
    variance_factor: float = math.nan

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def ambiguous(self) -> bool:
        """Whether a second, competing pose was found (:attr:`competing_center_enu`)."""
        return self.ok and bool(np.all(np.isfinite(self.competing_center_enu)))

    def ambiguity_covariance(self) -> np.ndarray:
        """The (3, 3) position covariance that holds both poses of an ambiguous result, m^2.

        ``position_covariance`` plus ``d d^T``, with ``d`` the offset to the competing
        centre: a fix that cannot tell the two apart says nothing along ``d``, and keeps
        its cross-``d`` information. Without a competing pose: ``position_covariance``.
        """
        if not self.ambiguous:
            return self.position_covariance.copy()
        d = self.competing_center_enu - self.center_enu
        return self.position_covariance + np.outer(d, d)

    def position_sigma_m(self) -> float:
        """Horizontal 1-sigma uncertainty, m: sqrt of the mean of the E and N variances (NaN if unknown)."""
        return float(math.sqrt(0.5 * (self.position_covariance[0, 0] + self.position_covariance[1, 1])))

    def __repr__(self) -> str:
        used = f"n={self.min_common_panoramas}, {len(self.panoramas)} panoramas"
        total = self.timings_ms.get("total", math.nan)
        if not self.ok:
            return f"FrameResult(status={self.status!r}, {used}, {total:.0f} ms, message={self.message!r})"
        return (f"FrameResult(status='ok', lat_deg={self.lat_deg:.7f}, lon_deg={self.lon_deg:.7f}, "
                f"heading_deg={self.heading_deg:.2f}, sigma_m={self.position_sigma_m():.2f}, "
                f"inliers={self.num_inliers}/{self.num_tracks}, {used}, {total:.0f} ms)")

    def summary(self) -> str:
        """A few lines for a person: the status or the pose, its uncertainty, each panorama's part, the timings."""
        lines = [f"FrameResult: {self.status}" + (f" ({self.message})" if self.message else "")]
        if self.ok:
            lines.append(f"  position   {self.lat_deg:.7f}, {self.lon_deg:.7f} deg, alt {self.alt_m:.2f} m, "
                         f"1-sigma {self.position_sigma_m():.2f} m")
            lines.append(f"  rotation   heading {self.heading_deg:.2f}, pitch {self.pitch_deg:.2f}, "
                         f"roll {self.roll_deg:.2f} deg")
            lines.append(f"  fit        {self.num_inliers} of {self.num_tracks} tracks inliers, "
                         f"RMS {self.rms_reprojection_px:.2f} px")
            if self.ambiguous:
                d = float(np.linalg.norm(self.competing_center_enu - self.center_enu))
                lines.append(f"  ambiguous  a second pose {d:.2f} m away holds {self.competing_num_inliers} inliers")
        lines.append(f"  method     {self.method}, n = {self.min_common_panoramas}")
        for use in self.panoramas:
            lines.append(f"  panorama   {use.pano_id} at {use.distance_m:.1f} m: {use.num_matches} matches, "
                         f"{use.num_kvld} after K-VLD, {use.num_tracks} tracks, {use.num_inliers} inliers")
        lines.append("  timings    " + ", ".join(f"{k} {v:.0f} ms" for k, v in self.timings_ms.items()))
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """Every field as JSON data (``json.dumps`` takes it; NaN is None); :meth:`from_dict` reads it back.

        Convention:
            Arrays are nested lists, rows first; ``enu_origin`` is ``{lat_deg, lon_deg,
            alt_m}`` or None; ``panoramas`` a list of :class:`PanoramaUse` fields.
        """
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        values["enu_origin"] = (None if self.enu_origin is None else
                                {"lat_deg": self.enu_origin.lat_deg, "lon_deg": self.enu_origin.lon_deg,
                                 "alt_m": self.enu_origin.alt_m})
        values["panoramas"] = [dataclasses.asdict(use) for use in self.panoramas]
        return json_value(values)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> FrameResult:
        """The result that :meth:`to_dict` described (None read back as NaN).

        Raises:
            ValueError: a field is missing or unknown, or an array has the wrong shape.
        """
        names = [f.name for f in dataclasses.fields(cls)]
        optional = {"skipped_panoramas", "competing_center_enu", "competing_num_inliers", "pano_center_sensitivity",
                    "variance_factor"}
        missing, unknown = set(names) - set(values) - optional, set(values) - set(names)
        if missing or unknown:
            raise ValueError(f"FrameResult.from_dict: missing fields {sorted(missing)}, unknown {sorted(unknown)}")
        out = dict(values)
        for name in ("lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg", "rms_reprojection_px",
                     "variance_factor"):
            if name in out:
                out[name] = math.nan if out[name] is None else float(out[name])
        for name, shape in (("center_enu", (3,)), ("enu_from_cam", (3, 3)), ("position_covariance", (3, 3)),
                            ("competing_center_enu", (3,))):
            if name not in out:
                continue
            array = np.array(out[name], dtype=object)
            array = np.where(array == None, np.nan, array).astype(np.float64)  # noqa: E711 (elementwise)
            if array.shape != shape:
                raise ValueError(f"FrameResult.from_dict: {name} must have shape {shape} (got {array.shape})")
            out[name] = array
        if "pano_center_sensitivity" in out:
            sensitivity = np.array(out["pano_center_sensitivity"], dtype=np.float64).reshape(-1, 3, 3)
            if len(sensitivity) not in (0, len(out["panoramas"])):
                raise ValueError(f"FrameResult.from_dict: pano_center_sensitivity needs one (3, 3) per panorama "
                                 f"or none (got {len(sensitivity)} for {len(out['panoramas'])})")
            out["pano_center_sensitivity"] = sensitivity
        origin = out["enu_origin"]
        out["enu_origin"] = None if origin is None else LocalFrame(origin["lat_deg"], origin["lon_deg"], origin["alt_m"])
        out["panoramas"] = tuple(PanoramaUse(**use) for use in out["panoramas"])
        out["timings_ms"] = {k: math.nan if v is None else float(v) for k, v in out["timings_ms"].items()}
        return cls(**out)


def virtual_cam_angles(enu_from_cam: np.ndarray) -> tuple[float, float, float]:
    """(heading_deg, pitch_deg, roll_deg) with ``enu_from_virtual_cam(h, p, r) == enu_from_cam``.

    Convention:
        The inverse of :func:`gsvloc.enu_from_virtual_cam`; heading in [0, 360), pitch in
        [-90, 90], roll in [-180, 180).
    """
    r = np.asarray(enu_from_cam, dtype=np.float64)
    forward = r[:, 2]
    heading = math.degrees(math.atan2(forward[0], forward[1])) % 360.0
    pitch = math.degrees(math.asin(float(np.clip(forward[2], -1.0, 1.0))))
    level = _core.enu_from_virtual_cam(heading, pitch, 0.0)
    m = level.T @ r
    roll = float(wrap_deg(math.degrees(math.atan2(m[1, 0], m[0, 0]))))
    return heading, pitch, roll



def skipped_message(skipped: Mapping[str, str]) -> str:
    """The part of a frame's message that names its skipped panoramas ("" for none)."""
    if not skipped:
        return ""
    return f"skipped {len(skipped)} unreadable panorama(s): " + "; ".join(f"{k}: {v}" for k, v in skipped.items())


def with_skipped(result: FrameResult, skipped: Mapping[str, str]) -> FrameResult:
    """``result`` with the skipped panoramas in its field and named in its message."""
    if not skipped:
        return result
    note = skipped_message(skipped)
    message = note if not result.message else result.message if note in result.message else \
        f"{result.message}; {note}"
    return dataclasses.replace(result, message=message, skipped_panoramas=dict(skipped))


def failed_result(options, timings: dict[str, float], t_start: float, status: str, message: str,
                  origin: LocalFrame | None = None, uses=(), num_tracks: int = 0, n: int | None = None) -> FrameResult:
    """A FrameResult without a pose (its "total" timing is the time since ``t_start``)."""
    if n is None:
        n = options.min_common_panoramas if options.min_common_panoramas != "auto" else 0
    return FrameResult(
        status=status, message=message, lat_deg=math.nan, lon_deg=math.nan, alt_m=math.nan, heading_deg=math.nan,
        pitch_deg=math.nan, roll_deg=math.nan, center_enu=np.full(3, np.nan), enu_from_cam=np.full((3, 3), np.nan),
        position_covariance=np.full((3, 3), np.nan), enu_origin=origin, method=options.method,
        min_common_panoramas=n, panoramas=tuple(uses), num_tracks=num_tracks, num_inliers=0,
        rms_reprojection_px=math.nan, timings_ms={**timings, "total": (time.perf_counter() - t_start) * 1e3})
