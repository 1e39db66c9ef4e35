"""Headings of panoramas whose metadata has none, from the panoramas around them.

Some sources give a panorama's position but not the heading of its centre column
(the Singapore junction in ``shared/data``, many crowd-sourced 360 images). Two
panoramas of the same place determine each other's heading: their relative pose
(a rotation about the vertical and the direction of the baseline, both in the first
panorama's own frame) has to agree with the baseline between their metadata
positions. :func:`estimate_pano_headings` does this for every panorama without a
heading:

1. Each panorama is seen through ``num_views`` level pinhole views all around
   (``backproject``), whose SIFT keypoints become unit bearings on its sphere.
2. Bearings of the two panoramas are matched (RootSIFT, ratio test, mutual check).
3. A level relative pose is searched: for each relative yaw (1 deg, then 0.05 deg
   steps) a RANSAC over pairs of matches finds the baseline direction most
   coplanarity constraints agree with; the pose with the most inliers wins, its
   sign fixed by the points lying in front of both panoramas.
4. The heading follows from the baseline's azimuth in ENU, or from the
   neighbour's own heading where it has one. With several neighbours the largest
   consensus wins, combined by the inlier-weighted circular mean.

The estimate is a start: ``localize_frame``'s bundle adjustment refines every
panorama's heading within ``rotation_bound_deg`` of it.

Convention:
    Panoramas are taken as level (pitch and roll as given, else 0). Headings in
    degrees clockwise from true north, of the centre column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from gsvloc import _core
from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.io import grey_image, read_image


@dataclass(frozen=True)
class HeadingEstimate:
    """The heading of one panorama, or why there is none.

    Attributes:
        pano_id: the panorama.
        heading_deg: the estimate (NaN when none was found).
        num_inliers: matches that agree with the relative poses used.
        neighbours: the pano ids it was estimated from.
        spread_deg: the largest disagreement between the estimates kept.
        message: why there is no estimate ("" when there is one).
    """

    pano_id: str
    heading_deg: float
    num_inliers: int
    neighbours: tuple[str, ...]
    spread_deg: float
    message: str = ""

    @property
    def ok(self) -> bool:
        return math.isfinite(self.heading_deg)


@dataclass(frozen=True)
class RelativeYaw:
    """The level relative pose of panorama B seen from panorama A.

    ``yaw_deg`` is how far B's centre column is turned clockwise from A's (so
    heading_B = heading_A + yaw_deg); ``baseline_azimuth_deg`` is the direction from A
    to B in A's frame, clockwise from A's centre column.
    """

    yaw_deg: float
    baseline_azimuth_deg: float
    baseline_elevation_deg: float
    num_matches: int
    num_inliers: int


def _sphere_features(image: np.ndarray, num_views: int, max_features: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit bearings (pano frame with heading 0, ENU axes) and RootSIFT descriptors of a panorama."""
    width = 640
    camera = _core.Camera.from_fov(360.0 / num_views + 20.0, width, 480)
    bearings, descriptors = [], []
    for k in range(num_views):
        h = 360.0 * k / num_views
        view = grey_image(_core.backproject(image, camera, h, 0.0, 0.0, 0.0))
        f = _core.extract_features(view, _core.SiftOptions(max_features=max_features, root_sift=True))
        if len(f) == 0:
            continue
        xy = f.xy.astype(np.float64)
        # Keep each view's own sector, so a point seen by two views counts once.
        az = np.degrees(np.arctan2(xy[:, 0] - camera.cx, camera.fx))
        keep = np.abs(az) <= 180.0 / num_views
        rays = np.c_[(xy[keep, 0] - camera.cx) / camera.fx, (xy[keep, 1] - camera.cy) / camera.fy,
                     np.ones(int(keep.sum()))]
        b = rays @ _core.enu_from_virtual_cam(h, 0.0, 0.0).T
        bearings.append(b / np.linalg.norm(b, axis=1, keepdims=True))
        descriptors.append(f.descriptors[keep])
    if not bearings:
        return np.zeros((0, 3)), np.zeros((0, 128), np.float32)
    return np.concatenate(bearings), np.concatenate(descriptors)


def _rot_z(yaw_deg: float) -> np.ndarray:
    """Rotation of directions clockwise (seen from above) by ``yaw_deg`` about the up axis."""
    a = math.radians(yaw_deg)
    return np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def relative_yaw(bearings_a: np.ndarray, bearings_b: np.ndarray, *, threshold_rad: float = 0.004,
                 min_parallax: float = 0.05, iterations: int = 300, seed: int = 0) -> RelativeYaw | None:
    """The level relative pose of two panoramas from matched bearings (rows correspond).

    Coplanarity: ``b_a``, the baseline ``t`` and ``R b_b`` (B's bearing in A's frame,
    R a rotation about the vertical) lie in one plane, so ``t`` is orthogonal to
    ``n = b_a x R b_b``. For each yaw, RANSAC on pairs (t = n_i x n_j, from matches
    whose rays are at least ``min_parallax`` (sine) apart) counts the matches with
    ``|t . n| < threshold_rad``. ``num_inliers`` counts the inliers with parallax.
    None when fewer than 12 matches agree.
    """
    m = len(bearings_a)
    if m < 12:
        return None
    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, m, size=(iterations, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]

    def score(yaw: float) -> tuple[int, np.ndarray]:
        # |t . (b_a x R b_b)| is about the angular epipolar error of a match; a match
        # without parallax fits any baseline, so samples come from those with parallax.
        n = np.cross(bearings_a, bearings_b @ _rot_z(yaw).T)
        norm = np.linalg.norm(n, axis=1)
        unit = n / np.maximum(norm, 1e-12)[:, None]
        usable = (norm[pairs[:, 0]] > min_parallax) & (norm[pairs[:, 1]] > min_parallax)
        t = np.cross(unit[pairs[usable, 0]], unit[pairs[usable, 1]])
        tn = np.linalg.norm(t, axis=1)
        good = tn > 1e-6
        t = t[good] / tn[good, None]
        if len(t) == 0:
            return 0, np.zeros(3)
        counts = (np.abs(n @ t.T) < threshold_rad).sum(axis=0)
        best = int(np.argmax(counts))
        return int(counts[best]), t[best]

    coarse = [(score(float(y))[0], float(y)) for y in np.arange(0.0, 360.0, 1.0)]
    _, yaw0 = max(coarse)
    fine = [(score(float(y)), float(y)) for y in np.arange(yaw0 - 1.0, yaw0 + 1.0001, 0.05)]
    (count, t), yaw = max(fine, key=lambda item: (item[0][0], -abs(item[1] - yaw0)))
    if count < 12:
        return None
    # Refine the baseline on the inliers (smallest singular vector of their normals) and fix its sign
    # by the points in front of both panoramas: s b_a - u R b_b = t with s, u > 0.
    rb = bearings_b @ _rot_z(yaw).T
    n = np.cross(bearings_a, rb)
    inliers = np.abs(n @ t) < threshold_rad
    t = np.linalg.svd(n[inliers])[2][-1]
    inliers = inliers & (np.linalg.norm(n, axis=1) > min_parallax)  # only these tell the baseline
    in_front = 0
    for a, b in zip(bearings_a[inliers], rb[inliers]):
        (s, u), *_ = np.linalg.lstsq(np.c_[a, -b], t, rcond=None)
        in_front += 1 if (s > 0 and u > 0) else -1 if (s < 0 and u < 0) else 0
    if in_front < 0:
        t = -t
    azimuth = math.degrees(math.atan2(t[0], t[1]))
    elevation = math.degrees(math.asin(float(np.clip(t[2], -1.0, 1.0))))
    return RelativeYaw(float(wrap_deg(yaw)), float(azimuth), elevation, m, int(inliers.sum()))


def match_bearings(desc_a: np.ndarray, desc_b: np.ndarray, ratio: float = 0.85) -> np.ndarray:
    """(K, 2) mutual nearest neighbours that pass the ratio test (FLANN, in C++)."""
    n = lambda d: _core.Features(np.zeros((len(d), 2), np.float32), np.ones(len(d), np.float32),  # noqa: E731
                                 np.zeros(len(d), np.float32), np.ones(len(d), np.float32),
                                 np.ascontiguousarray(d, np.float32))
    if len(desc_a) < 2 or len(desc_b) < 2:
        return np.zeros((0, 2), np.int64)
    return _core.match_features(n(desc_a), n(desc_b), _core.MatchOptions(ratio=ratio, cross_check=True)).indices


def estimate_pano_headings(panoramas: Sequence[Any], *, radius_m: float = 40.0, max_neighbours: int = 3,
                           num_views: int = 8, max_features: int = 1500, min_inliers: int = 20,
                           max_spread_deg: float = 10.0, max_passes: int = 3) -> dict[str, HeadingEstimate]:
    """Estimate the heading of every panorama whose ``heading_deg`` is None.

    Args:
        panoramas: objects with ``pano_id``, ``lat_deg``, ``lon_deg``, ``heading_deg``
            (None where unknown) and ``image`` or ``image_path``
            (:class:`gsvloc.Panorama`, :class:`gsvloc.StoredPanorama`).
        radius_m: neighbours further away are not used.
        max_neighbours: the nearest this many neighbours (known headings first).
        num_views: pinhole views per panorama for its features.
        max_features: SIFT features per view.
        min_inliers: a neighbour's relative pose needs this many inliers.
        max_passes: panoramas estimated in one pass serve as neighbours with a heading
            in the next, for those still without one.
        max_spread_deg: estimates within this of each other form a consensus; the one
            with the most inliers wins. Without any consensus (each neighbour alone) the
            neighbour with twice the inliers of every other wins, else there is no estimate.

    Returns:
        pano_id -> :class:`HeadingEstimate` for each panorama without a heading. A
        neighbour without a heading contributes through the baseline; one with a
        heading, through the relative yaw (and is checked by the baseline).
    """
    panoramas = list(panoramas)
    unknown = [p for p in panoramas if p.heading_deg is None]
    if not unknown:
        return {}
    origin = LocalFrame(float(np.mean([p.lat_deg for p in panoramas])), float(np.mean([p.lon_deg for p in panoramas])))
    enu = origin.to_enu([p.lat_deg for p in panoramas], [p.lon_deg for p in panoramas])[:, :2]
    index = {p.pano_id: i for i, p in enumerate(panoramas)}
    cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def features(p) -> tuple[np.ndarray, np.ndarray]:
        if p.pano_id not in cache:
            image = getattr(p, "image", None)
            image = np.asarray(image) if image is not None else read_image(p.image_path)
            cache[p.pano_id] = _sphere_features(image, num_views, max_features)
        return cache[p.pano_id]

    def estimate_one(p, headings: dict[str, float | None]) -> HeadingEstimate:
        i = index[p.pano_id]
        d = np.linalg.norm(enu - enu[i], axis=1)
        order = [j for j in np.argsort(d, kind="stable") if j != i and 1.0 < d[j] <= radius_m]
        order.sort(key=lambda j: (headings[panoramas[j].pano_id] is None, d[j]))
        estimates, weights, used, rejected, inliers = [], [], [], [], 0
        ba, da = features(p)
        for j in order[:max_neighbours]:
            q = panoramas[j]
            bb, db = features(q)
            pairs = match_bearings(da, db)
            rel = relative_yaw(ba[pairs[:, 0]], bb[pairs[:, 1]]) if len(pairs) else None
            if rel is None or rel.num_inliers < min_inliers:
                continue
            baseline = enu[j] - enu[i]
            from_baseline = math.degrees(math.atan2(baseline[0], baseline[1])) - rel.baseline_azimuth_deg
            known = headings[q.pano_id]
            if known is not None:
                from_yaw = known - rel.yaw_deg
                if abs(float(wrap_deg(from_yaw - from_baseline))) > max_spread_deg:
                    rejected.append(q.pano_id)  # the pose disagrees with the metadata: a wrong match set
                    continue
                estimate = from_yaw
            else:
                estimate = from_baseline
            estimates.append(estimate)
            weights.append(rel.num_inliers)
            used.append(q.pano_id)
            inliers += rel.num_inliers
        if not estimates:
            why = f"; the baseline of {', '.join(rejected)} disagreed with its heading" if rejected else ""
            return HeadingEstimate(p.pano_id, math.nan, 0, (), math.nan,
                                   f"no neighbour within {radius_m:g} m gave {min_inliers} inliers{why}")
        # The consensus: the estimate whose neighbours within max_spread_deg carry the most inliers, then the
        # inlier-weighted circular mean of that cluster (a wrong pair, e.g. across years, drops out).
        w = np.asarray(weights, np.float64)
        e = np.asarray(estimates, np.float64)
        close = np.abs(wrap_deg(e[:, None] - e[None, :])) <= max_spread_deg
        cluster = close[int(np.argmax(close @ w))]
        a = np.radians(e[cluster])
        mean = math.degrees(math.atan2(float(np.sum(w[cluster] * np.sin(a))),
                                       float(np.sum(w[cluster] * np.cos(a))))) % 360.0
        spread = float(np.ptp(wrap_deg(e[cluster] - mean)))
        if len(e) > 1 and cluster.sum() == 1 and w[cluster][0] < 2 * np.max(w[~cluster]):
            return HeadingEstimate(p.pano_id, math.nan, inliers, tuple(used), float(np.ptp(wrap_deg(e - e[0]))),
                                   "neighbours disagree and none dominates")
        return HeadingEstimate(p.pano_id, mean, int(w[cluster].sum()), tuple(u for u, c in zip(used, cluster) if c),
                               spread)

    # Passes: a panorama estimated in one pass is a neighbour with a heading in the next (its relative yaw,
    # checked by the baseline, is a stronger constraint than a baseline alone).
    headings = {p.pano_id: (float(p.heading_deg) if p.heading_deg is not None else None) for p in panoramas}
    results: dict[str, HeadingEstimate] = {}
    for _ in range(max_passes):
        todo = [p for p in unknown if p.pano_id not in results or not results[p.pano_id].ok]
        if not todo:
            break
        found = {p.pano_id: estimate_one(p, headings) for p in todo}
        results.update(found)
        if not any(e.ok for e in found.values()):
            break
        headings.update({pano_id: e.heading_deg for pano_id, e in found.items() if e.ok})
    return results
