"""Matching a frame against the panoramas' views: features, ratio test and mutual check, K-VLD, the
optional pair check, and the tracks these matches form."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from gsvloc import _core
from gsvloc.io import InputError
from gsvloc.localize.options import LocalizeOptions, PanoramaLike
from gsvloc.localize.result import PanoramaUse
from gsvloc.localize.views import (Nearby, PanoramaSource, View, ViewLookup, first_of_each_location, heading_of,
                                   view_heading, view_window)


@dataclass(frozen=True, eq=False)
class FrameFeatures:
    """The frame's SIFT features (in the index that keeps their FLANN forests for every view) and K-VLD pyramid."""

    index: _core.MatchIndex
    pyramid: _core.KvldPyramid
    first_of_location: np.ndarray  # see first_of_each_location
    extract_ms: float = 0.0  # how long extract took
    digest: bytes = b""  # frame_digest of the grey image they come from
    sift: dict = field(default_factory=dict)  # the SiftOptions they were extracted with, as a dict

    @property
    def features(self) -> _core.Features:
        return self.index.features

    @classmethod
    def extract(cls, grey: np.ndarray, options: LocalizeOptions) -> "FrameFeatures":
        t = time.perf_counter()
        index = _core.MatchIndex(_core.extract_features(grey, options.sift))
        pyramid = _core.KvldPyramid(grey, num_threads=options.num_threads)
        return cls(index, pyramid, first_of_each_location(index.features.xy), (time.perf_counter() - t) * 1e3,
                   frame_digest(grey), options.sift.to_dict())


def frame_digest(grey: np.ndarray) -> bytes:
    """A 128-bit digest of a grey image's shape and pixels: which frame some FrameFeatures come from."""
    digest = hashlib.blake2b(repr(grey.shape).encode(), digest_size=16)
    digest.update(np.ascontiguousarray(grey).data)
    return digest.digest()


@dataclass(frozen=True, eq=False)
class ViewMatch:
    """One panorama's view and the frame's matches with it."""

    view: View | None  # None when the panorama's image could not be read
    num_matches: int  # after the ratio test and the mutual check
    kept: np.ndarray  # (K, 2) int64 (frame feature, view feature) pairs that K-VLD kept


# A view to match: (panorama, view heading in degrees, window in degrees off the view's axis).
ViewRequest = tuple[PanoramaLike, float, tuple[float, float]]


@dataclass(frozen=True, eq=False)
class _Outcome:
    """What one panorama's work (:meth:`ViewMatcher._work`) gives back to the calling thread."""

    match: ViewMatch
    rendered: View | None  # a view rendered here, for the caches
    unreadable: str | None  # why the panorama's image could not be used
    timings: dict[str, float]  # ms of this panorama's "views", "matching" and "kvld"


class ViewMatcher:
    """Matches the frame against panoramas' views, adding each stage's milliseconds to ``timings``.

    Without a ``pool`` the panoramas are handled one after another. With one (a
    ``ThreadPoolExecutor``), each panorama's view (rendered where no cache holds it),
    its FLANN matching and its K-VLD run in the pool's threads, every native call on
    one thread (``num_threads=1``), so that the panoramas, rather than the loops of one,
    share the cores; ``frame`` may then be a future whose features are still being
    extracted. The caches are read when a panorama is queued and written when its
    result is collected, both in the calling thread and in panorama order (a
    :class:`~gsvloc.PanoramaStore` is one SQLite connection, for the thread that opened
    it). The matches are the same with and without a pool, bit for bit: matching and
    K-VLD are deterministic whatever their thread count.

    ``timings`` holds the sum of the panoramas' times per stage, which with a pool
    exceeds the wall time they took.
    """

    def __init__(self, source: PanoramaSource, camera: _core.Camera, frame: FrameFeatures | Future[FrameFeatures],
                 options: LocalizeOptions, timings: dict[str, float], pool: Executor | None = None) -> None:
        self.source, self.camera, self.options, self.timings, self.pool = source, camera, options, timings, pool
        self._frame = frame
        self.matching_options, self.kvld_options = options.matching_options(), options.kvld_options()
        # The options of each panorama's native calls: one thread each when the panoramas run in parallel.
        self.job_options = options if pool is None else dataclasses.replace(options, num_threads=1)
        self._job_matching, self._job_kvld = self.job_options.matching_options(), self.job_options.kvld_options()
        self.unreadable: dict[str, str] = {}  # pano_id -> why its image could not be used

    @property
    def frame(self) -> FrameFeatures:
        """The frame's features (waiting for them while they are extracted in the pool)."""
        return self._frame.result() if isinstance(self._frame, Future) else self._frame

    def __call__(self, pano: PanoramaLike, heading_deg: float, window_deg: tuple[float, float]) -> ViewMatch:
        """The frame matched with one panorama's view, in the calling thread."""
        found, lookup_ms = self._lookup(pano, heading_deg, window_deg)
        return self._collect(pano, found, lookup_ms, self._work(pano, heading_deg, window_deg, found))

    def match_all(self, requests: Sequence[ViewRequest]) -> list[ViewMatch]:
        """The frame matched with each requested view, in order; in the pool's threads where there is one.

        An exception in a panorama's work is raised here, as without a pool, once the
        panoramas before it are collected; the panoramas not yet started are cancelled.
        """
        if self.pool is None:
            return [self(*request) for request in requests]
        queued: list[tuple[PanoramaLike, ViewLookup | str, float, Future[_Outcome]]] = []
        try:
            for pano, heading_deg, window_deg in requests:
                found, lookup_ms = self._lookup(pano, heading_deg, window_deg)
                queued.append((pano, found, lookup_ms,
                               self.pool.submit(self._work, pano, heading_deg, window_deg, found)))
            return [self._collect(pano, found, lookup_ms, future.result())
                    for pano, found, lookup_ms, future in queued]
        except BaseException:
            for *_, future in queued:
                future.cancel()
            raise

    def _lookup(self, pano: PanoramaLike, heading_deg: float, window_deg: tuple[float, float]
                ) -> tuple[ViewLookup | str, float]:
        """In the calling thread: the caches' answer for a view, or why the panorama cannot be used; and its ms."""
        t = time.perf_counter()
        found: ViewLookup | str
        try:
            found = self.source.lookup(pano, self.camera, heading_deg, window_deg, self.options)
        except (InputError, ValueError) as exc:  # a store that cannot be read: the panorama is skipped
            found = str(exc)
        return found, (time.perf_counter() - t) * 1e3

    def _work(self, pano: PanoramaLike, heading_deg: float, window_deg: tuple[float, float],
              found: ViewLookup | str) -> _Outcome:
        """One panorama's view (rendered unless ``found`` holds it), matching and K-VLD; in any thread."""
        options, none = self.job_options, np.zeros((0, 2), np.int64)
        timings = {"views": 0.0, "matching": 0.0, "kvld": 0.0}
        if isinstance(found, str):
            return _Outcome(ViewMatch(None, 0, none), None, found, timings)
        view, rendered = found.view, None
        if view is None:
            t = time.perf_counter()
            try:
                view = rendered = self.source.render(pano, self.camera, heading_deg, window_deg, options)
            except (InputError, ValueError) as exc:  # a missing or corrupt image: the panorama is skipped
                return _Outcome(ViewMatch(None, 0, none), None, str(exc), timings)
            finally:
                timings["views"] += (time.perf_counter() - t) * 1e3
        frame = self.frame
        # (A frame with too few features is not matched: localize_frame reports it.)
        if len(view.features) < 2 or len(frame.features) < options.min_matches:
            return _Outcome(ViewMatch(view, 0, none), rendered, None, timings)
        t = time.perf_counter()
        matches = _core.match_features(frame.index, view.index, self._job_matching)
        timings["matching"] += (time.perf_counter() - t) * 1e3
        if len(matches) < options.min_matches:
            return _Outcome(ViewMatch(view, len(matches), none), rendered, None, timings)
        t = time.perf_counter()
        kept = _core.kvld_filter(frame.pyramid, view.kvld_pyramid(options.num_threads), frame.features,
                                 view.features, matches, self._job_kvld).kept
        timings["kvld"] += (time.perf_counter() - t) * 1e3
        return _Outcome(ViewMatch(view, len(matches), matches.indices[kept]), rendered, None, timings)

    def _collect(self, pano: PanoramaLike, found: ViewLookup | str, lookup_ms: float, outcome: _Outcome) -> ViewMatch:
        """In the calling thread: a panorama's outcome into the caches, ``timings`` and ``unreadable``."""
        for stage, ms in outcome.timings.items():
            self.timings[stage] += ms
        self.timings["views"] += lookup_ms
        if outcome.unreadable is not None:
            self.unreadable[pano.pano_id] = outcome.unreadable
            return outcome.match
        if outcome.rendered is not None and isinstance(found, ViewLookup):
            t = time.perf_counter()
            try:
                self.source.keep(pano, found, outcome.rendered)
            except (InputError, ValueError) as exc:  # a store that cannot be written: the panorama is skipped
                self.unreadable[pano.pano_id] = str(exc)
                return ViewMatch(None, 0, np.zeros((0, 2), np.int64))
            finally:
                self.timings["views"] += (time.perf_counter() - t) * 1e3
        return outcome.match

    def between_views(self, a: View, b: View) -> np.ndarray:
        """(K, 2) int64 (feature of ``a``, feature of ``b``) matches that K-VLD kept between two views.

        Kept on ``a`` (views are cached, so a pair is matched once while both stay
        in the cache), and timed under "pano_matching".
        """
        cached = a.pair_matches.get(id(b))
        if cached is not None and cached[0] is b:
            return cached[1]
        t = time.perf_counter()
        none = np.zeros((0, 2), np.int64)
        kept = none
        if len(a.features) >= 2 and len(b.features) >= 2:
            matches = _core.match_features(a.index, b.index, self.matching_options)
            if len(matches) >= self.options.min_matches:
                kvld = _core.kvld_filter(a.kvld_pyramid(self.options.num_threads),
                                         b.kvld_pyramid(self.options.num_threads), a.features, b.features, matches,
                                         self.kvld_options).kept
                kept = matches.indices[kvld]
        self.timings["pano_matching"] = self.timings.get("pano_matching", 0.0) + (time.perf_counter() - t) * 1e3
        a.pair_matches[id(b)] = (b, kept)
        return kept


@dataclass(frozen=True, eq=False)
class PanoramaMatches:
    """Every nearby panorama's view and matches, at the heading the views were rendered at."""

    heading_deg: float  # the prior's heading, or the best of the search
    searched: bool  # the heading was searched (unknown or too uncertain in the prior)
    view_heading_deg: float  # heading_deg rounded to heading_step_deg
    matches: list[ViewMatch]


def match_panoramas(matcher: ViewMatcher, nearby: Nearby, options: LocalizeOptions) -> PanoramaMatches:
    """Views of the nearby panoramas at the prior's heading, or at the best heading found for the nearest."""
    prior, camera = nearby.prior, matcher.camera
    heading = prior.heading_deg
    searched: dict[float, ViewMatch] = {}
    if heading is None or prior.heading_sigma_deg > options.max_heading_sigma_deg:
        # Unknown heading: try views of the nearest panorama all around, keep the best.
        window = view_window(camera, None, 0.0, options)
        headings = [float(h) for h in np.arange(0.0, 360.0, options.heading_search_step_deg)]
        searched = dict(zip(headings, matcher.match_all([(nearby.panoramas[0][0], h, window) for h in headings])))
        heading = max(searched, key=lambda h: len(searched[h].kept))  # the first of equals
    rounded = view_heading(heading, options)
    reused = rounded in searched  # the nearest panorama's view at this heading was matched by the search
    rest = list(enumerate(nearby.panoramas))[1 if reused else 0:]
    matches = ([searched[rounded]] if reused else []) + matcher.match_all(
        [(pano, rounded, view_window(camera, nearby.centers_enu[i], rounded, options)) for i, (pano, _) in rest])
    return PanoramaMatches(float(heading), bool(searched), rounded, matches)


@dataclass(frozen=True, eq=False)
class Tracks:
    """What the matching stage hands to each variant's geometry: the frame's tracks in the panoramas."""

    camera: _core.Camera
    nearby: Nearby
    uses: tuple[PanoramaUse, ...]  # per panorama; each variant fills in num_tracks and num_inliers
    frame_features: _core.Features
    obs_frame: np.ndarray  # (O,) frame feature of each observation
    obs_pano: np.ndarray  # (O,) panorama index of each observation
    obs_bearing: np.ndarray  # (O, 3) unit bearing in that panorama's own frame
    timings: dict[str, float]
    t_start: float = field(default=0.0)


def build_tracks(matched: PanoramaMatches, nearby: Nearby, matcher: ViewMatcher,
                 options: LocalizeOptions, t_start: float) -> Tracks:
    """Tracks: each frame feature with the panoramas it was matched in, as unit bearings on their spheres.

    SIFT repeats a keypoint once per dominant orientation: one track per frame
    location, one frame feature per view location. A panorama with fewer than
    ``min_matches`` matches left contributes nothing. ``obs_*`` are empty when no
    panorama does.
    """
    camera, frame, prior = matcher.camera, matcher.frame, nearby.prior
    # The heading's uncertainty that a pair's rotation may show, on top of pair_max_rotation_deg.
    heading_slack = 0.5 * options.heading_search_step_deg if matched.searched else 3.0 * prior.heading_sigma_deg
    enu_from_frame = _core.enu_from_virtual_cam(matched.heading_deg, 0.0, 0.0)
    direct: list[np.ndarray] = []
    for p, ((pano, distance), m) in enumerate(zip(nearby.panoramas, matched.matches)):
        view, kept = m.view, m.kept
        if view is not None and len(kept):  # (an unreadable panorama's view is None, with no matches)
            kept = kept[frame.first_of_location[kept[:, 0]] == kept[:, 0]]
            kept = kept[np.unique(view.first_of_location[kept[:, 1]], return_index=True)[1]]
        if view is not None and options.pair_check and len(kept) >= options.min_matches:
            kept = kept[pair_inliers(camera, frame.features.xy[kept[:, 0]], view, view.xy[kept[:, 1]],
                                     enu_from_frame, options.pair_max_rotation_deg + heading_slack, options)]
        direct.append(kept if len(kept) >= options.min_matches else kept[:0])
    chained = _chained_matches(matcher, matched, direct, options) if options.pano_tracks else [d[:0] for d in direct]
    uses, obs_frame, obs_pano, obs_bearing = [], [], [], []
    for p, ((pano, distance), m) in enumerate(zip(nearby.panoramas, matched.matches)):
        view = m.view
        kept = np.concatenate([direct[p], chained[p]]) if len(chained[p]) else direct[p]
        uses.append(PanoramaUse(pano.pano_id, float(distance), matched.view_heading_deg, m.num_matches,
                                len(m.kept), 0, 0, len(direct[p]), len(chained[p])))
        if view is None or len(kept) < options.min_matches:
            continue
        xy, vc = view.xy[kept[:, 1]], view.camera
        rays = np.c_[(xy[:, 0] - vc.cx) / vc.fx, (xy[:, 1] - vc.cy) / vc.fy, np.ones(len(xy))]
        # The view was rendered from the panorama's heading alone, so this maps its rays onto the sphere
        # (the bundle turns the sphere by the full rotation, tilt included).
        pano_from_view = _core.enu_from_pano(heading_of(pano)).T @ _core.enu_from_virtual_cam(
            view.heading_deg, 0.0, 0.0)
        bearings = rays @ pano_from_view.T
        obs_frame.append(kept[:, 0])
        obs_pano.append(np.full(len(kept), p))
        obs_bearing.append(bearings / np.linalg.norm(bearings, axis=1, keepdims=True))
    if not obs_frame:
        return Tracks(camera, nearby, tuple(uses), frame.features, np.zeros(0, np.int64), np.zeros(0, np.int64),
                      np.zeros((0, 3)), matcher.timings, t_start)
    return Tracks(camera, nearby, tuple(uses), frame.features, np.concatenate(obs_frame), np.concatenate(obs_pano),
                  np.concatenate(obs_bearing), matcher.timings, t_start)


def _chained_matches(matcher: ViewMatcher, matched: PanoramaMatches, direct: list[np.ndarray],
                     options: LocalizeOptions) -> list[np.ndarray]:
    """Frame-to-panorama matches through another panorama: frame f - view p (direct) - view q.

    A panorama 10 m along the street sees a facade that the frame faces at 45 to 60
    deg, too obliquely to match the frame, but a panorama beside it on the same side
    sees it at an angle 15 to 25 deg closer, and the two views match. Each panorama
    with direct matches is matched to every other panorama's view (ratio test, mutual
    check, K-VLD); a frame feature matched in p whose view feature is matched in q
    gains an observation in q. The views all have the frame's orientation, so a
    facade looks alike in each. A frame feature that q matched directly, or a
    feature of q claimed twice, keeps its direct match or the first chain only.

    Returns:
        For each panorama, (K, 2) int64 (frame feature, view feature) chained matches,
        disjoint from ``direct``.
    """
    views = [m.view for m in matched.matches]
    chained: list[list[np.ndarray]] = [[] for _ in views]
    for p, kept in enumerate(direct):
        view_p = views[p]
        if not len(kept) or view_p is None:  # (a panorama with direct matches has a view)
            continue
        for q, view_q in enumerate(views):
            if q == p or view_q is None:
                continue
            pair = matcher.between_views(view_p, view_q)
            if not len(pair):
                continue
            # Each feature of view p by its location's first feature, as the frame's matches are.
            to_q = dict(zip(view_p.first_of_location[pair[:, 0]].tolist(), pair[:, 1].tolist()))
            first_p = view_p.first_of_location
            hits = [(f, to_q[first_p[a]]) for f, a in kept.tolist() if first_p[a] in to_q]
            if hits:
                chained[q].append(np.array(hits, np.int64))
    out = []
    for q, parts in enumerate(chained):
        view_q = views[q]
        if not parts or view_q is None:  # (only a panorama with a view gains chained matches)
            out.append(np.zeros((0, 2), np.int64))
            continue
        cand = np.concatenate(parts)
        taken_frame = set(direct[q][:, 0].tolist())
        taken_view = set(view_q.first_of_location[direct[q][:, 1]].tolist()) if len(direct[q]) else set()
        keep = []
        for f, b in cand.tolist():
            loc = int(view_q.first_of_location[b])
            if f in taken_frame or loc in taken_view:
                continue
            taken_frame.add(f)
            taken_view.add(loc)
            keep.append((f, loc))
        out.append(np.array(keep, np.int64).reshape(-1, 2))
    return out


def pair_inliers(camera: _core.Camera, frame_xy: np.ndarray, view: View, view_xy: np.ndarray,
                  enu_from_frame: np.ndarray, max_rotation_deg: float, options: LocalizeOptions) -> np.ndarray:
    """The matches of one frame-view pair that agree on one relative pose (a boolean mask).

    5-point RANSAC (OpenCV) on normalised coordinates at ``pair_threshold_px`` in the
    frame and ``recoverPose`` give the pose; the matches kept are those within
    ``pair_keep_px`` (Sampson distance, frame pixels) of it. On planar facades a
    minimal-sample model fits the dominant plane best, so the model is found at the
    strict threshold and the matches are judged at the loose one (the bundle's robust
    loss then weighs them). All False when fewer than ``min_matches`` agree, or when the
    pose turns the view more than ``max_rotation_deg`` away from the rotation that the
    prior heading (``enu_from_frame``, level) and the view's heading imply: on repeated
    facades K-VLD passes whole groups of matches one window over, whose consensus is
    small or rotated.
    """
    none = np.zeros(len(frame_xy), bool)
    if len(frame_xy) < max(options.min_matches, 5):
        return none
    vc = view.camera
    a = np.c_[(frame_xy[:, 0] - camera.cx) / camera.fx, (frame_xy[:, 1] - camera.cy) / camera.fy]
    b = np.c_[(view_xy[:, 0] - vc.cx) / vc.fx, (view_xy[:, 1] - vc.cy) / vc.fy]
    essential, inliers = cv2.findEssentialMat(a, b, np.eye(3), method=cv2.RANSAC, prob=0.999,
                                              threshold=options.pair_threshold_px / camera.fx, maxIters=2000)
    if essential is None or inliers is None or inliers.sum() < options.min_matches:
        return none
    # Several solutions come stacked: the first is the one with the most inliers.
    good, view_from_cam, t, _ = cv2.recoverPose(essential[:3], a, b, np.eye(3), mask=inliers.copy())
    if good < options.min_matches:
        return none
    # x_view = R x_frame + t. Expected R: the view's camera from the frame's, both level.
    expected = _core.enu_from_virtual_cam(view.heading_deg, 0.0, 0.0).T @ enu_from_frame
    cos_angle = (np.trace(view_from_cam.T @ expected) - 1.0) / 2.0
    if math.degrees(math.acos(float(np.clip(cos_angle, -1.0, 1.0)))) > max_rotation_deg:
        return none
    t = t.reshape(3)
    e = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ view_from_cam
    x1, x2 = np.c_[a, np.ones(len(a))], np.c_[b, np.ones(len(b))]
    e1, et2 = x1 @ e.T, x2 @ e  # E x1 and E^T x2, per row
    sampson = np.sum(x2 * e1, axis=1) ** 2 / (e1[:, 0] ** 2 + e1[:, 1] ** 2 + et2[:, 0] ** 2 + et2[:, 1] ** 2)
    kept = np.sqrt(sampson) * camera.fx < options.pair_keep_px
    return kept if kept.sum() >= options.min_matches else none


