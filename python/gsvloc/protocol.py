"""Leave-one-out localization on a folder of real panoramas.

A query panorama Q is left out of the database; a phone-like view is rendered from
it, degraded as a phone camera would degrade it, and localized against the other
panoramas nearby with a GNSS-like prior. The truth is Q's own metadata position.
This measures recall and accuracy on real imagery without a phone recording, and
is what ``bench/bench_streetview.py`` and the real-data tests run.

The protocol (defaults of :class:`ProtocolOptions`):

- Q qualifies when at least ``min_neighbours`` other panoramas lie within
  ``neighbour_radius_m``; the database holds every other panorama within
  ``database_radius_m`` of Q.
- The view is ``width`` x ``height`` with ``hfov_deg`` horizontal field of view, at
  heading h = Q's centre heading + offset, level; it is degraded by a gamma curve
  (``gamma``), a Gaussian blur (``blur_sigma_px``), JPEG compression
  (``jpeg_quality``) and Gaussian noise (``noise_sigma``, grey levels).
- The prior is ``prior_offset_m`` from Q in a direction drawn from the seed (one
  random stream per query panorama and offset, so a query is the same in any set), with
  heading h + ``prior_heading_offset_deg`` (or unknown when
  ``heading_known=False``), and sigmas ``prior_sigma_m`` and ``prior_heading_sigma_deg``.

Convention:
    WGS-84 degrees; headings clockwise from true north; errors are horizontal
    distances in metres in a local ENU frame about Q.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import cv2
import numpy as np

from gsvloc import _core
from gsvloc._options import Options, check_number
from gsvloc.geo import LocalFrame
from gsvloc.io import read_image
from gsvloc.localize import FrameResult, LocalizeOptions, Panorama, Prior, localize_frame

# chi-square quantile, 2 degrees of freedom, 99 %
_CHI2_2D_99 = 9.2103


@dataclass(frozen=True)
class ProtocolOptions(Options):
    """The leave-one-out protocol. Build from kwargs or :meth:`from_dict`.

    Convention:
        Metres, degrees, pixels and grey levels as the field names say.
    """

    neighbour_radius_m: float = 25.0  # m, Q qualifies with min_neighbours others this close
    min_neighbours: int = 2
    database_radius_m: float = 60.0  # m, the database holds the other panoramas this close to Q
    width: int = 640  # px, the phone view
    height: int = 480  # px
    hfov_deg: float = 60.0  # deg, horizontal field of view of the phone view
    gamma: float = 1.25  # grey = 255 * (grey / 255) ** gamma
    blur_sigma_px: float = 0.8  # px, Gaussian blur
    jpeg_quality: int = 60  # JPEG re-encoding quality, 1..100
    noise_sigma: float = 3.0  # grey levels, additive Gaussian noise
    prior_offset_m: float = 5.0  # m, distance of the prior from Q
    prior_sigma_m: float = 8.0  # m, the prior's position sigma
    prior_heading_offset_deg: float = 3.0  # deg, error of the prior heading
    prior_heading_sigma_deg: float = 5.0  # deg, the prior's heading sigma
    heading_known: bool = True  # False: the prior has no heading (it is searched)
    seed: int = 0  # draws the prior directions and the noise

    def check(self) -> None:
        check_number(self, "neighbour_radius_m", low=0.0, low_open=True)
        check_number(self, "min_neighbours", low=1, integer=True)
        check_number(self, "database_radius_m", low=0.0, low_open=True)
        check_number(self, "width", low=16, integer=True)
        check_number(self, "height", low=16, integer=True)
        check_number(self, "hfov_deg", low=1.0, high=170.0)
        check_number(self, "gamma", low=0.0, low_open=True)
        check_number(self, "blur_sigma_px", low=0.0)
        check_number(self, "jpeg_quality", low=1, high=100, integer=True)
        check_number(self, "noise_sigma", low=0.0)
        check_number(self, "prior_offset_m", low=0.0)
        check_number(self, "prior_sigma_m", low=0.0, low_open=True)
        check_number(self, "prior_heading_offset_deg", low=-180.0, high=180.0)
        check_number(self, "prior_heading_sigma_deg", low=0.0, low_open=True)
        if not isinstance(self.heading_known, bool):
            raise ValueError(f"ProtocolOptions.heading_known must be a bool (got {self.heading_known!r})")
        check_number(self, "seed", low=0, high=2**32 - 1, integer=True)


def degrade(image: np.ndarray, options: ProtocolOptions, rng: np.random.Generator) -> np.ndarray:
    """A phone-like copy of a rendered view: gamma, blur, JPEG, noise (uint8, same shape)."""
    lut = np.clip(np.round(255.0 * (np.arange(256) / 255.0) ** options.gamma), 0, 255).astype(np.uint8)
    out = cv2.LUT(image, lut)
    if options.blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), options.blur_sigma_px)
    ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, options.jpeg_quality])
    if not ok:  # pragma: no cover - cv2 encodes any uint8 image
        raise RuntimeError("degrade: JPEG encoding failed")
    decoded = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if decoded is None:  # pragma: no cover - cv2 decodes what it encoded
        raise RuntimeError("degrade: JPEG decoding failed")
    out = decoded
    if options.noise_sigma > 0:
        out = np.clip(out + rng.normal(0.0, options.noise_sigma, out.shape), 0, 255).astype(np.uint8)
    return out


@dataclass(frozen=True)
class Query:
    """One leave-one-out query: the view, its truth, its prior and its database."""

    pano_id: str
    offset_deg: float
    heading_deg: float  # deg, heading of the view's optical axis (truth)
    lat_deg: float  # truth: the query panorama's metadata position
    lon_deg: float
    image: np.ndarray = field(repr=False)
    prior: Prior
    database: tuple[Any, ...] = field(repr=False)


def qualifying(panoramas: Sequence[Any], options: ProtocolOptions) -> list[int]:
    """Indices of the panoramas with at least ``min_neighbours`` others within ``neighbour_radius_m``."""
    dist = _distances(panoramas)
    close = (dist <= options.neighbour_radius_m).sum(axis=1) - 1
    return [i for i in range(len(panoramas)) if close[i] >= options.min_neighbours]


def make_queries(panoramas: Sequence[Any], indices: Iterable[int], offsets_deg: Sequence[float],
                 options: ProtocolOptions | Mapping[str, Any] | None = None,
                 database: Sequence[Any] | None = None) -> list[Query]:
    """The queries of the protocol for panoramas ``indices`` at each heading offset.

    Args:
        panoramas: the panoramas with metadata and ``image`` or ``image_path``; a query's
            heading is its ``heading_deg`` + offset (a panorama without heading uses 0,
            its image centre).
        indices: which panoramas to query.
        offsets_deg: heading offsets from each query's centre heading.
        options: :class:`ProtocolOptions`.
        database: the panoramas to localize against (default: ``panoramas``); the query
            itself is always left out, and only those within ``database_radius_m`` are kept.
    """
    options = ProtocolOptions.coerce(options, "make_queries")
    database = list(panoramas if database is None else database)
    camera = _core.Camera.from_fov(options.hfov_deg, options.width, options.height)
    queries = []
    for i in indices:
        q = panoramas[i]
        image = _image(q)
        frame = LocalFrame(q.lat_deg, q.lon_deg)
        centre_heading = float(q.heading_deg) if q.heading_deg is not None else 0.0
        others = []
        for p in database:
            if p.pano_id == q.pano_id:
                continue
            e, n, _ = frame.to_enu(p.lat_deg, p.lon_deg)
            if math.hypot(e, n) <= options.database_radius_m:
                others.append(p)
        for offset in offsets_deg:
            # Each query draws from its own stream: the same query whatever else is asked for.
            rng = np.random.default_rng([options.seed, i, int(round(float(offset) * 1000.0)) % 360000])
            heading = (centre_heading + float(offset)) % 360.0
            view = _core.backproject(image, camera, heading, 0.0, 0.0, centre_heading)
            view = degrade(view, options, rng)
            angle = rng.uniform(0.0, 2.0 * math.pi)
            lat, lon, _ = frame.to_geodetic([options.prior_offset_m * math.sin(angle),
                                             options.prior_offset_m * math.cos(angle), 0.0])
            prior_heading = (heading + options.prior_heading_offset_deg) % 360.0 if options.heading_known else None
            prior = Prior(float(lat), float(lon), prior_heading, options.prior_sigma_m,
                          options.prior_heading_sigma_deg if options.heading_known else 180.0)
            queries.append(Query(q.pano_id, float(offset), heading, float(q.lat_deg), float(q.lon_deg), view, prior,
                                 tuple(others)))
    return queries


@dataclass(frozen=True)
class QueryOutcome:
    """A query's result against its truth."""

    query: Query = field(repr=False)
    result: FrameResult = field(repr=False)
    status: str
    error_m: float  # horizontal distance to the truth (NaN unless ok)
    heading_error_deg: float  # |wrapped heading error| (NaN unless ok)
    inside_99: bool  # the truth lies inside the 99 % ellipse of the horizontal covariance
    seconds: float


def run_query(query: Query, camera: _core.Camera | None = None,
              options: LocalizeOptions | Mapping[str, Any] | None = None,
              protocol: ProtocolOptions | None = None) -> QueryOutcome:
    """Localize one query against its database and compare with the truth."""
    protocol = protocol or ProtocolOptions()
    if camera is None:
        camera = _core.Camera.from_fov(protocol.hfov_deg, protocol.width, protocol.height)
    t0 = time.perf_counter()
    result = localize_frame(query.image, list(query.database), camera, query.prior, options)
    seconds = time.perf_counter() - t0
    error, heading_error, inside = math.nan, math.nan, False
    if result.ok and result.enu_origin is not None:  # an ok result always has its frame
        truth = result.enu_origin.to_enu(query.lat_deg, query.lon_deg)
        d = result.center_enu[:2] - truth[:2]
        error = float(np.hypot(*d))
        heading_error = abs((result.heading_deg - query.heading_deg + 180.0) % 360.0 - 180.0)
        cov = result.position_covariance[:2, :2]
        if np.all(np.isfinite(cov)):
            try:
                inside = bool(d @ np.linalg.solve(cov, d) <= _CHI2_2D_99)
            except np.linalg.LinAlgError:
                inside = False
    return QueryOutcome(query, result, result.status, error, heading_error, inside, seconds)


def summarize(outcomes: Sequence[QueryOutcome], wrong_m: float = 3.0) -> dict[str, Any]:
    """Ok rate, error percentiles, confident wrong answers, covariance consistency, statuses, timings."""
    ok = [o for o in outcomes if o.status == "ok"]
    errors = np.array([o.error_m for o in ok])
    n = len(outcomes)
    summary: dict[str, Any] = {
        "queries": n,
        "ok": len(ok),
        "ok_rate": len(ok) / n if n else math.nan,
        "median_m": float(np.median(errors)) if len(ok) else math.nan,
        "p90_m": float(np.percentile(errors, 90)) if len(ok) else math.nan,
        "max_m": float(np.max(errors)) if len(ok) else math.nan,
        f"wrong_over_{wrong_m:g}m": int(np.sum(errors > wrong_m)),
        "wrong_rate": float(np.mean(errors > wrong_m)) if len(ok) else math.nan,
        "inside_99_rate": float(np.mean([o.inside_99 for o in ok])) if len(ok) else math.nan,
        "median_heading_error_deg": float(np.median([o.heading_error_deg for o in ok])) if len(ok) else math.nan,
        "statuses": dict(Counter(o.status for o in outcomes)),
        "n_used": dict(Counter(o.result.min_common_panoramas for o in ok)),
        "median_seconds": float(np.median([o.seconds for o in outcomes])) if n else math.nan,
    }
    stages: dict[str, list[float]] = {}
    for o in outcomes:
        for key, value in o.result.timings_ms.items():
            stages.setdefault(key, []).append(value)
    summary["median_timings_ms"] = {k: float(np.median(v)) for k, v in stages.items()}
    counts: dict[str, list[int]] = {"matches": [], "kvld": [], "verified": [], "chained": [], "tracks": [],
                                    "inliers": []}
    for o in outcomes:
        for use in o.result.panoramas:
            counts["matches"].append(use.num_matches)
            counts["kvld"].append(use.num_kvld)
            counts["verified"].append(use.num_verified)
            counts["chained"].append(use.num_chained)
            counts["tracks"].append(use.num_tracks)
            counts["inliers"].append(use.num_inliers)
    summary["median_per_panorama"] = {k: float(np.median(v)) if v else math.nan for k, v in counts.items()}
    return summary


def load_folder(path) -> list[Panorama]:
    """The panoramas of a folder in any import format, via a temporary in-memory store.

    Panoramas whose metadata has no heading get ``heading_deg = None``.
    """
    from gsvloc.store import read_metadata

    return [Panorama(r.pano_id, r.lat_deg, r.lon_deg, r.heading_deg, r.alt_m, r.pitch_deg, r.roll_deg,
                     image_path=r.image_path) for r in read_metadata(path, missing_heading="estimate")]


def _image(pano) -> np.ndarray:
    image = getattr(pano, "image", None)
    return np.asarray(image) if image is not None else read_image(pano.image_path)


def _distances(panoramas: Sequence[Any]) -> np.ndarray:
    if not panoramas:
        return np.zeros((0, 0))
    frame = LocalFrame(panoramas[0].lat_deg, panoramas[0].lon_deg)
    enu = frame.to_enu([p.lat_deg for p in panoramas], [p.lon_deg for p in panoramas])[:, :2]
    return np.linalg.norm(enu[:, None, :] - enu[None, :, :], axis=2)
