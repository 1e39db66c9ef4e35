"""gsvloc's SIFT, FLANN matching and absolute pose against the peers an expert would pick instead.

Every section gives each method the same input in one process, times them interleaved (one
warm-up call each, then rounds A B C ... A B C), and reports the median time, an accuracy
counter and the ratio of gsvloc's time to the fastest peer's (below 1: gsvloc is faster).
Peers run at 1 thread: cv2.setNumThreads(1); pycolmap with num_threads = 1; PoseLib's
calls are single-threaded. A peer that is not installed is skipped with a note.

SIFT: gsvloc.extract_features with localize_frame's options (gsvloc.LocalizeOptions().sift:
  RootSIFT, 4,000 features) against cv2.SIFT_create(...).detectAndCompute with the same
  parameters (and RootSIFT in NumPy, timed with it) and pycolmap's SIFT FeatureExtractor
  (COLMAP's own SIFT on the CPU, the parameters translated: peak_threshold =
  contrast_threshold / layers, first octave -1, as many octaves as OpenCV builds, L1_ROOT;
  COLMAP cuts at max_num_features before it assigns up to 2 orientations). Input: one grey 2560x1920 crop of the
  Taipei street panorama (the street ahead, about the horizon), resized with INTER_AREA to
  640x480 and 1280x960. "identical": keypoints of the peer with the same x, y and size
  (OpenCV's KeyPoint.size, twice gsvloc's scale) as one of gsvloc's, within 1e-4 px, paired
  one to one; COLMAP's keypoints come from another implementation and are not compared.
  SiftOptions has no thread count: the core's SIFT is OpenCV 4.6's (Debian's build, TBB
  parallel back end), which uses the CPUs the process may run on. So each --threads value
  runs in a child process restricted to that many CPUs (sched_setaffinity), with
  OMP_NUM_THREADS and OPENCV_FOR_THREADS_NUM set to it; cv2 is also timed at that count.

Matching: gsvloc.match_features with localize_frame's matching options (mutual check, 4
  trees, 128 checks) and num_threads = each --threads value, against cv2.FlannBasedMatcher (the same
  trees and checks) knnMatch k=2 + the ratio test + the mutual check done as gsvloc does it
  (the nearest neighbour back from each chosen feature must be the query), cv2.BFMatcher
  (exact, the same rules) and pycolmap.FeatureMatcher (COLMAP's CPU SIFT matcher: its
  ratio test and cross check in both directions, max_distance off; it takes uint8
  descriptors, so it gets round(512 d) as COLMAP stores RootSIFT). Input: the 3,000
  strongest RootSIFT features of churchill 1 and 2 (one facade from two viewpoints, 3,000
  and 2,996 features). "exact" is the same rule on exact distances (NumPy, float64): the
  counts say how many of its matches each method finds, and how many matches it adds that
  the exact rule does not make; "correct" counts the matches whose image-2 point lies within
  5 px of the ground-truth homography applied to the image-1 point. Ratios: --ratios (0.8,
  and localize_frame's 0.9).

Absolute pose: gsvloc.estimate_camera_pose (every minimal solver the installed core offers)
  against poselib.estimate_absolute_pose (RANSAC + Cauchy bundle refinement) and
  pycolmap.estimate_and_refine_absolute_pose (LO-RANSAC + refinement), each peer with its
  own iteration defaults and "at our budget" (gsvloc's max_iterations and confidence, no
  minimum, no multiplier on the adaptive count). Seeded synthetic scenes, identical from run
  to run: a 640x480 pinhole (f = 500 px, principal point at the centre), random orientation,
  points at uniform pixels and depths of 4 to 40 m, 0.5 px Gaussian pixel noise; outliers
  get a uniform random pixel at least 10 px from their point's projection. Every method has
  the same inlier threshold (--threshold-px, gsvloc's default 4 px). A run succeeds when a
  pose with at least 6 inliers is returned, its rotation error is below 1 deg and its centre
  error below 5 % of the scene's median depth. Errors are medians over the runs that
  returned a pose; inlier recall is the share of true inliers marked inlier, precision the
  share of marked inliers that are true. One scene per repeat; pose runs once (in the first
  --threads child): the pose stage is single-threaded.

Usage: python bench/bench_peers.py [--repeats N] [--slow-repeats N] [--threads 1,2]
                                   [--skip sift,matching,pose] [--ratios 0.8,0.9]
                                   [--threshold-px PX] [--json out.json]
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SIFT_IMAGE = DATA / "equirect" / "taipei_street_6656x3328.jpg"
SIFT_CROP = (800, 2720, 2560, 5120)  # rows, columns: 2560x1920, the street ahead about the horizon
SIFT_SIZES = ((640, 480), (1280, 960))
SAME_KEYPOINT_PX = 1e-4
MATCH_IMAGES = (DATA / "pairs" / "churchill" / "1.png", DATA / "pairs" / "churchill" / "2.png")
MATCH_HOMOGRAPHY = DATA / "pairs" / "churchill" / "H_1_2"  # ground truth: image-1 pixels to image 2
MATCH_FEATURES = 3000
MATCH_CORRECT_PX = 5.0
POSE_SCENES = ((200, 0.3), (200, 0.6), (1000, 0.3), (1000, 0.6))  # (points, outlier share)
POSE_CAMERA = {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}
POSE_NOISE_PX = 0.5
POSE_DEPTH_M = (4.0, 40.0)
OUTLIER_MIN_OFFSET_PX = 10.0
SUCCESS_ROTATION_DEG = 1.0
SUCCESS_CENTER_SHARE = 0.05  # of the scene's median depth
MIN_INLIERS = 6  # gsvloc's PnpOptions.min_inliers; a peer's pose with fewer is "not found"
SECTIONS = ("sift", "matching", "pose")
PEERS = ("pycolmap", "poselib")


# ---------------------------------------------------------------------------------------------
# Timing


def interleaved(methods: dict, repeats: int, limits: dict | None = None) -> tuple[dict, dict]:
    """Median ms of each method over interleaved rounds, after one warm-up call each.

    ``methods`` maps a name to a function of no argument; ``limits`` caps the rounds of some
    (slow) methods. Returns (name -> median ms, name -> the last output).
    """
    limits = limits or {}
    out = {name: fn() for name, fn in methods.items()}
    times: dict[str, list[float]] = {name: [] for name in methods}
    for round_index in range(repeats):
        for name, fn in methods.items():
            if round_index >= limits.get(name, repeats):
                continue
            start = time.perf_counter()
            out[name] = fn()
            times[name].append((time.perf_counter() - start) * 1e3)
    return {name: statistics.median(t) for name, t in times.items()}, out


def import_peers(notes: list[str]) -> dict:
    peers = {}
    for name in PEERS:
        try:
            peers[name] = __import__(name)
        except ImportError as exc:
            notes.append(f"{name} is not installed ({exc}); its rows are skipped "
                         f"(pip install 'gsvloc[peers]')")
    return peers


# ---------------------------------------------------------------------------------------------
# SIFT


def root_sift(descriptors: np.ndarray) -> np.ndarray:
    """RootSIFT as gsvloc computes it: L1-normalise, then square-root."""
    l1 = np.abs(descriptors).sum(axis=1, keepdims=True)
    return np.sqrt(np.abs(descriptors) / np.where(l1 > 0, l1, 1.0)).astype(np.float32)


def opencv_octaves(width: int, height: int) -> int:
    """The octaves OpenCV's SIFT builds with the image doubled (first octave -1)."""
    return int(round(math.log2(2 * min(width, height)) - 2)) + 1


def identical_keypoints(ours: np.ndarray, theirs: np.ndarray, tol: float = SAME_KEYPOINT_PX) -> int:
    """Keypoints (x, y, size rows) of ``theirs`` within ``tol`` of one of ``ours``, one to one."""
    from scipy.spatial import cKDTree

    if len(ours) == 0 or len(theirs) == 0:
        return 0
    k = min(8, len(theirs))
    dist, idx = cKDTree(theirs).query(ours, k=k, p=np.inf, distance_upper_bound=tol)
    dist, idx = dist.reshape(len(ours), k), idx.reshape(len(ours), k)
    used = np.zeros(len(theirs), bool)
    count = 0
    for row_dist, row_idx in zip(dist, idx):
        for d, j in zip(row_dist, row_idx):
            if np.isfinite(d) and not used[j]:
                used[j] = True
                count += 1
                break
    return count


def sift_section(threads: int, repeats: int, peers: dict) -> list[dict]:
    import cv2

    import gsvloc

    options = gsvloc.LocalizeOptions().sift
    full = cv2.imread(str(SIFT_IMAGE), cv2.IMREAD_GRAYSCALE)
    if full is None:
        raise SystemExit(f"bench_peers: cannot read {SIFT_IMAGE}")
    r0, r1, c0, c1 = SIFT_CROP
    crop = full[r0:r1, c0:c1]
    rows = []
    for width, height in SIFT_SIZES:
        grey = np.ascontiguousarray(cv2.resize(crop, (width, height), interpolation=cv2.INTER_AREA))
        sift = cv2.SIFT_create(nfeatures=options.max_features, nOctaveLayers=options.num_octave_layers,
                               contrastThreshold=options.contrast_threshold, edgeThreshold=options.edge_threshold,
                               sigma=options.sigma)

        def run_cv2(n_threads: int):
            cv2.setNumThreads(n_threads)
            keypoints, descriptors = sift.detectAndCompute(grey, None)
            cv2.setNumThreads(1)
            return keypoints, root_sift(descriptors) if options.root_sift else descriptors

        methods = {"gsvloc": lambda: gsvloc.extract_features(grey, options), "cv2": lambda: run_cv2(1)}
        shown = {"gsvloc": ("gsvloc.extract_features", threads), "cv2": ("cv2 SIFT detectAndCompute", 1)}
        if threads > 1:
            methods["cv2 threads"] = lambda: run_cv2(threads)
            shown["cv2 threads"] = ("cv2 SIFT detectAndCompute", threads)
        if "pycolmap" in peers:
            pycolmap = peers["pycolmap"]
            extraction = pycolmap.FeatureExtractionOptions()
            extraction.num_threads = 1
            extraction.use_gpu = False
            extraction.sift.max_num_features = options.max_features
            extraction.sift.first_octave = -1
            extraction.sift.num_octaves = opencv_octaves(width, height)
            extraction.sift.octave_resolution = options.num_octave_layers
            extraction.sift.peak_threshold = options.contrast_threshold / options.num_octave_layers
            extraction.sift.edge_threshold = options.edge_threshold
            extraction.sift.normalization = (pycolmap.Normalization.L1_ROOT if options.root_sift
                                             else pycolmap.Normalization.L2)
            if hasattr(pycolmap, "FeatureExtractor"):  # pycolmap 4; pycolmap.Sift is deprecated there
                extractor = pycolmap.FeatureExtractor.create(extraction, pycolmap.Device.cpu)
                methods["pycolmap"] = lambda: extractor.extract_from_uint8_array(grey)
                shown["pycolmap"] = ("pycolmap FeatureExtractor SIFT (CPU)", 1)
            else:
                extractor = pycolmap.Sift(extraction, pycolmap.Device.cpu)
                methods["pycolmap"] = lambda: extractor.extract(grey)
                shown["pycolmap"] = ("pycolmap.Sift (CPU)", 1)
        ms, out = interleaved(methods, repeats)
        ours = out["gsvloc"]
        ours_xys = np.c_[ours.xy, 2.0 * ours.scale].astype(np.float64)
        chunk = []
        for key in methods:
            name, n_threads = shown[key]
            row = {"image": f"{width}x{height}", "method": name, "threads": n_threads, "ms": ms[key],
                   "keypoints": len(ours) if key == "gsvloc" else len(out[key][0]), "identical": None}
            if key.startswith("cv2"):
                keypoints = out[key][0]
                theirs = np.array([(k.pt[0], k.pt[1], k.size) for k in keypoints], np.float64).reshape(-1, 3)
                row["identical"] = identical_keypoints(ours_xys, theirs)
            chunk.append(row)
        peer_ms = [r["ms"] for r in chunk[1:] if r["threads"] == 1]
        chunk[0]["vs_best_peer"] = ms["gsvloc"] / min(peer_ms)
        rows.extend(chunk)
    return rows


# ---------------------------------------------------------------------------------------------
# Matching


def mutual_ratio_matches(first: np.ndarray, d1: np.ndarray, d2: np.ndarray, back_of: np.ndarray,
                         ratio: float) -> np.ndarray:
    """(i, j) rows kept by the ratio test on distances and the mutual check, as gsvloc keeps them."""
    i = np.flatnonzero((first >= 0) & (d1 < ratio * d2))
    j = first[i]
    keep = back_of[j] == i
    return np.c_[i[keep], j[keep]]


def exact_matches(da: np.ndarray, db: np.ndarray, ratio: float) -> np.ndarray:
    a, b = da.astype(np.float64), db.astype(np.float64)
    d_sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    np.maximum(d_sq, 0.0, out=d_sq)
    order = np.argpartition(d_sq, 1, axis=1)[:, :2]
    two = np.take_along_axis(d_sq, order, axis=1)
    swap = two[:, 1] < two[:, 0]
    order[swap] = order[swap][:, ::-1]
    two[swap] = two[swap][:, ::-1]
    back_of = np.argmin(d_sq, axis=0)
    return mutual_ratio_matches(order[:, 0], np.sqrt(two[:, 0]), np.sqrt(two[:, 1]), back_of, ratio)


def opencv_matches(matcher, da: np.ndarray, db: np.ndarray, ratio: float) -> np.ndarray:
    """knnMatch k=2 from a to b, the ratio test, then the nearest neighbour in a of each chosen b."""
    knn = matcher.knnMatch(da, db, k=2)
    first = np.array([m[0].trainIdx if len(m) > 1 else -1 for m in knn], np.int64)
    d1 = np.array([m[0].distance if len(m) > 1 else np.inf for m in knn])
    d2 = np.array([m[1].distance if len(m) > 1 else np.inf for m in knn])
    chosen = np.unique(first[(first >= 0) & (d1 < ratio * d2)])
    back_of = np.full(len(db), -1, np.int64)
    if len(chosen):
        back = matcher.knnMatch(np.ascontiguousarray(db[chosen]), da, k=1)
        back_of[chosen] = [m[0].trainIdx for m in back]
    return mutual_ratio_matches(first, d1, d2, back_of, ratio)


def pair_keys(matches: np.ndarray, nb: int) -> np.ndarray:
    return np.unique(matches[:, 0].astype(np.int64) * nb + matches[:, 1].astype(np.int64))


def matching_section(threads: int, repeats: int, slow_repeats: int, ratios: list[float], peers: dict,
                     notes: list[str]) -> list[dict]:
    import cv2

    import gsvloc

    sift = copy.copy(gsvloc.LocalizeOptions().sift)
    sift.max_features = MATCH_FEATURES
    features = []
    for path in MATCH_IMAGES:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise SystemExit(f"bench_peers: cannot read {path}")
        features.append(gsvloc.extract_features(image, sift))
    fa, fb = features
    da, db = np.ascontiguousarray(fa.descriptors), np.ascontiguousarray(fb.descriptors)
    nb = len(db)
    homography = np.loadtxt(MATCH_HOMOGRAPHY).reshape(3, 3)
    projected = np.c_[fa.xy.astype(np.float64), np.ones(len(fa))] @ homography.T
    projected = projected[:, :2] / projected[:, 2:]

    def correct(keys: np.ndarray) -> int:
        i, j = keys // nb, keys % nb
        return int((np.linalg.norm(projected[i] - fb.xy[j].astype(np.float64), axis=1) < MATCH_CORRECT_PX).sum())

    base = gsvloc.LocalizeOptions().matching
    rows = []
    for ratio in ratios:
        options = copy.copy(base)
        options.ratio = ratio
        options.num_threads = threads
        exact = pair_keys(exact_matches(da, db, ratio), nb)
        flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": options.num_trees}, {"checks": options.checks})
        brute = cv2.BFMatcher(cv2.NORM_L2)
        methods = {"gsvloc.match_features": lambda: gsvloc.match_features(fa, fb, options).indices}
        methods["cv2 FlannBasedMatcher"] = lambda: opencv_matches(flann, da, db, ratio)
        methods["cv2 BFMatcher (exact)"] = lambda: opencv_matches(brute, da, db, ratio)
        limits = {}
        if "pycolmap" in peers:
            pycolmap = peers["pycolmap"]
            matching = pycolmap.FeatureMatchingOptions()
            matching.num_threads = 1
            matching.use_gpu = False
            matching.sift.max_ratio = ratio
            matching.sift.cross_check = options.cross_check
            matching.sift.max_distance = 1e9  # no distance cut: gsvloc and cv2 have none
            matcher = pycolmap.FeatureMatcher.create(matching, pycolmap.Device.cpu)
            kind = pycolmap.FeatureExtractorType.SIFT
            ua = pycolmap.FeatureDescriptors(kind, np.clip(np.round(512.0 * da), 0, 255).astype(np.uint8))
            ub = pycolmap.FeatureDescriptors(kind, np.clip(np.round(512.0 * db), 0, 255).astype(np.uint8))
            methods["pycolmap.FeatureMatcher (CPU)"] = lambda: np.asarray(matcher.match(None, ua, None, ub))
            limits["pycolmap.FeatureMatcher (CPU)"] = slow_repeats
        ms, out = interleaved(methods, repeats, limits)
        ours = pair_keys(np.asarray(out["gsvloc.match_features"]), nb)
        chunk = []
        for name in methods:
            keys = ours if name.startswith("gsvloc") else pair_keys(np.asarray(out[name]).reshape(-1, 2), nb)
            chunk.append({"ratio": ratio, "method": name, "threads": threads if name.startswith("gsvloc") else 1,
                          "ms": ms[name], "runs": limits.get(name, repeats), "matches": len(keys),
                          "correct": correct(keys), "common_with_gsvloc": int(np.intersect1d(keys, ours).size),
                          "in_exact": int(np.intersect1d(keys, exact).size),
                          "not_in_exact": int(np.setdiff1d(keys, exact).size), "exact": len(exact),
                          "exact_correct": correct(exact), "features": [len(fa), len(fb)]})
        peer_ms = [r["ms"] for r in chunk[1:]]
        chunk[0]["vs_best_peer"] = ms["gsvloc.match_features"] / min(peer_ms) if peer_ms else None
        rows.extend(chunk)
    if "pycolmap" in peers:
        notes.append("pycolmap's matcher takes uint8 descriptors: it matched round(512 d) clipped to 255 "
                     "(COLMAP's storage of RootSIFT), the others the float32 descriptors")
    return rows


# ---------------------------------------------------------------------------------------------
# Absolute pose


def pose_scene(num_points: int, outlier_share: float, index: int) -> dict:
    """One seeded scene; the seed depends only on (points, outlier share, index)."""
    rng = np.random.default_rng([num_points, int(round(100 * outlier_share)), index])
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    enu_from_cam = q * np.sign(np.diag(r))
    if np.linalg.det(enu_from_cam) < 0:
        enu_from_cam[:, 0] *= -1.0
    center_enu = rng.uniform(-20.0, 20.0, 3)
    cam = POSE_CAMERA
    size = np.array([cam["width"], cam["height"]], float)
    principal = np.array([cam["cx"], cam["cy"]])
    focal = np.array([cam["fx"], cam["fy"]])
    true_px = rng.uniform(0.0, 1.0, (num_points, 2)) * size
    depth_m = rng.uniform(*POSE_DEPTH_M, num_points)
    rays = np.c_[(true_px - principal) / focal, np.ones(num_points)]
    points_enu = (rays * depth_m[:, None]) @ enu_from_cam.T + center_enu
    pixels = true_px + rng.normal(0.0, POSE_NOISE_PX, (num_points, 2))
    inlier = np.ones(num_points, bool)
    outliers = rng.choice(num_points, int(round(outlier_share * num_points)), replace=False)
    inlier[outliers] = False
    todo = outliers
    while len(todo):
        pixels[todo] = rng.uniform(0.0, 1.0, (len(todo), 2)) * size
        todo = todo[np.linalg.norm(pixels[todo] - true_px[todo], axis=1) < OUTLIER_MIN_OFFSET_PX]
    return {"points_enu": points_enu, "pixels": pixels, "enu_from_cam": enu_from_cam, "center_enu": center_enu,
            "inlier": inlier, "depth_m": float(np.median(depth_m))}


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def gsvloc_pose_methods(threshold_px: float, notes: list[str]) -> dict:
    """Name -> (PnpOptions, setting text): one per minimal solver the installed core has."""
    import gsvloc

    base = gsvloc.PnpOptions(ransac_threshold_px=threshold_px)
    budget = f"max_iterations={base.max_iterations}, confidence={base.confidence}"
    if not hasattr(base, "minimal_solver"):
        return {"gsvloc.estimate_camera_pose": (base, budget)}
    methods = {}
    default = str(base.minimal_solver)
    for solver in ("p3p", "epnp"):
        options = copy.copy(base)
        try:
            options.minimal_solver = solver
        except (TypeError, ValueError) as exc:
            notes.append(f"gsvloc PnpOptions.minimal_solver={solver!r} refused ({exc}); row skipped")
            continue
        tag = " (default)" if str(options.minimal_solver) == default else ""
        methods[f"gsvloc.estimate_camera_pose {solver}{tag}"] = (options, budget)
    return methods


def pose_section(repeats: int, threshold_px: float, peers: dict, notes: list[str]) -> tuple[list[dict], dict]:
    import gsvloc

    cam = POSE_CAMERA
    camera = gsvloc.Camera(cam["fx"], cam["fy"], cam["cx"], cam["cy"], cam["width"], cam["height"])
    ours = gsvloc_pose_methods(threshold_px, notes)
    settings = {name: text for name, (_, text) in ours.items()}

    def run_gsvloc(options):
        def run(scene):
            result = gsvloc.estimate_camera_pose(scene["points_enu"], scene["pixels"], camera, options)
            mask = np.zeros(len(scene["pixels"]), bool)
            mask[np.asarray(result.inliers, np.int64)] = True
            if result.status != "ok":
                return None, mask
            return (np.asarray(result.enu_from_cam), np.asarray(result.center_enu).ravel()), mask
        return run

    methods = {name: run_gsvloc(options) for name, (options, _) in ours.items()}
    if "poselib" in peers:
        poselib = peers["poselib"]
        cam_dict = {"model": "PINHOLE", "width": cam["width"], "height": cam["height"],
                    "params": [cam["fx"], cam["fy"], cam["cx"], cam["cy"]]}
        defaults = dict(poselib.RansacOptions())
        budget_options = {"max_iterations": ours[next(iter(ours))][0].max_iterations, "min_iterations": 0,
                          "success_prob": ours[next(iter(ours))][0].confidence, "dyn_num_trials_mult": 1.0}

        def run_poselib(ransac):
            def run(scene):
                pose, info = poselib.estimate_absolute_pose(scene["pixels"], scene["points_enu"], cam_dict, ransac, {})
                mask = np.asarray(info["inliers"], bool)
                if info["num_inliers"] < MIN_INLIERS:
                    return None, mask
                cam_from_world = np.asarray(pose.R)
                return (cam_from_world.T, -cam_from_world.T @ np.asarray(pose.t)), mask
            return run

        for label, extra in (("defaults", {}), ("at our budget", budget_options)):
            ransac = {"max_reproj_error": threshold_px, **extra}
            name = f"poselib.estimate_absolute_pose, {label}"
            methods[name] = run_poselib(ransac)
            shown = {**defaults, **ransac}
            settings[name] = ", ".join(f"{k}={shown[k]}" for k in
                                       ("min_iterations", "max_iterations", "success_prob", "dyn_num_trials_mult"))
    if "pycolmap" in peers:
        pycolmap = peers["pycolmap"]
        colmap_camera = pycolmap.Camera(model="PINHOLE", width=cam["width"], height=cam["height"],
                                        params=[cam["fx"], cam["fy"], cam["cx"], cam["cy"]])
        first = ours[next(iter(ours))][0]

        def colmap_options(budget: bool):
            options = pycolmap.AbsolutePoseEstimationOptions()
            options.ransac.max_error = threshold_px
            options.ransac.random_seed = 0
            if budget:
                options.ransac.min_num_trials = 0
                options.ransac.max_num_trials = first.max_iterations
                options.ransac.confidence = first.confidence
                options.ransac.dyn_num_trials_multiplier = 1.0
            return options

        refinement = pycolmap.AbsolutePoseRefinementOptions()

        def run_pycolmap(options):
            def run(scene):
                answer = pycolmap.estimate_and_refine_absolute_pose(scene["pixels"], scene["points_enu"],
                                                                    colmap_camera, options, refinement)
                if answer is None:
                    return None, np.zeros(len(scene["pixels"]), bool)
                mask = np.asarray(answer["inlier_mask"], bool)
                if mask.sum() < MIN_INLIERS:
                    return None, mask
                cam_from_world = answer["cam_from_world"]
                rotation = np.asarray(cam_from_world.rotation.matrix())
                return (rotation.T, -rotation.T @ np.asarray(cam_from_world.translation)), mask
            return run

        for label, budget in (("defaults", False), ("at our budget", True)):
            options = colmap_options(budget)
            name = f"pycolmap.estimate_and_refine_absolute_pose, {label}"
            methods[name] = run_pycolmap(options)
            r = options.ransac
            settings[name] = (f"min_num_trials={r.min_num_trials}, max_num_trials={r.max_num_trials}, "
                              f"confidence={r.confidence}, dyn_num_trials_multiplier={r.dyn_num_trials_multiplier}, "
                              f"random_seed={r.random_seed}")

    rows = []
    for num_points, outlier_share in POSE_SCENES:
        scenes = [pose_scene(num_points, outlier_share, i) for i in range(repeats)]
        for fn in methods.values():  # warm-up
            fn(scenes[0])
        records: dict[str, list] = {name: [] for name in methods}
        for scene in scenes:
            for name, fn in methods.items():
                start = time.perf_counter()
                pose, mask = fn(scene)
                ms = (time.perf_counter() - start) * 1e3
                true = scene["inlier"]
                recall = float((mask & true).sum() / true.sum())
                precision = float((mask & true).sum() / mask.sum()) if mask.sum() else float("nan")
                if pose is None:
                    records[name].append((ms, False, None, None, recall, precision))
                    continue
                rot = rotation_error_deg(pose[0], scene["enu_from_cam"])
                pos = float(np.linalg.norm(pose[1] - scene["center_enu"]))
                ok = rot < SUCCESS_ROTATION_DEG and pos < SUCCESS_CENTER_SHARE * scene["depth_m"]
                records[name].append((ms, ok, rot, pos, recall, precision))
        chunk = []
        for name, rec in records.items():
            found = [r for r in rec if r[2] is not None]
            chunk.append({"points": num_points, "outliers": outlier_share, "method": name, "setting": settings[name],
                          "ms": statistics.median(r[0] for r in rec), "runs": len(rec),
                          "found": len(found), "success": sum(r[1] for r in rec),
                          "rotation_error_deg": statistics.median(r[2] for r in found) if found else None,
                          "position_error_m": statistics.median(r[3] for r in found) if found else None,
                          "inlier_recall": statistics.median(r[4] for r in rec),
                          "inlier_precision": statistics.median(r[5] for r in rec)})
        peer_ms = [r["ms"] for r in chunk if not r["method"].startswith("gsvloc")]
        for r in chunk:
            if r["method"].startswith("gsvloc"):
                r["vs_best_peer"] = r["ms"] / min(peer_ms) if peer_ms else None
        rows.extend(chunk)
    return rows, {name: str(options) for name, (options, _) in ours.items()}


# ---------------------------------------------------------------------------------------------
# Child process: one thread count


def child(args) -> int:
    threads = args.child_threads
    # Before OpenCV's and FLANN's thread pools start: they size themselves from these CPUs.
    os.sched_setaffinity(0, [int(c) for c in args.child_cpus.split(",")])
    notes: list[str] = []
    peers = import_peers(notes)
    import cv2

    import gsvloc

    cv2.setNumThreads(1)
    if "pycolmap" in peers:
        peers["pycolmap"].logging.minloglevel = 2  # no INFO lines on stderr
    first_child = args.first_child
    out: dict = {"threads": threads, "notes": notes, "cpus": sorted(os.sched_getaffinity(0))}
    if "sift" not in args.skip:
        out["sift"] = sift_section(threads, args.repeats, peers)
    if "matching" not in args.skip:
        out["matching"] = matching_section(threads, args.repeats, args.slow_repeats, args.ratios, peers, notes)
    if "pose" not in args.skip and first_child:
        out["pose"], out["pnp_options"] = pose_section(args.repeats, args.threshold_px, peers, notes)
    core = Path(gsvloc._core.__file__)
    versions = {"gsvloc": gsvloc.build_info(), "cv2": cv2.__version__, "numpy": np.__version__,
                "core": {"path": str(core), "sha256": hashlib.sha256(core.read_bytes()).hexdigest()[:12],
                         "mtime": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(core.stat().st_mtime))}}
    for name, module in peers.items():
        versions[name] = getattr(module, "__version__", "?")
    out["versions"] = versions
    Path(args.child_out).write_text(json.dumps(out))
    return 0


# ---------------------------------------------------------------------------------------------
# Report


def fmt_ratio(value) -> str:
    return "" if value is None else f"{value:.2f}x"


def fmt(value, spec: str) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def first_child_peers(children: list[dict], section: str) -> list[dict]:
    """Every child's gsvloc rows and multi-thread rows; 1-thread peer rows from the first child only."""
    return [r for position, c in enumerate(children) for r in c[section]
            if position == 0 or r["method"].startswith("gsvloc") or r["threads"] > 1]


def report(children: list[dict], args, load_before, load_after) -> None:
    first = children[0]
    v = first["versions"]
    print(f"\ngsvloc {v['gsvloc']['gsvloc']} (OpenCV {v['gsvloc']['opencv']}, FLANN {v['gsvloc']['flann']}), "
          f"cv2 {v['cv2']}, " + "".join(f"{p} {v[p]}, " for p in PEERS if p in v) +
          f"NumPy {v['numpy']}; {os.cpu_count()} cpus; {args.repeats} rounds per cell")
    cores = {(c["versions"]["core"]["sha256"], c["versions"]["core"]["mtime"]) for c in children}
    print("gsvloc._core: " + "; ".join(f"sha256 {h}..., built {m}" for h, m in sorted(cores))
          + ("  (it changed between the thread counts' processes)" if len(cores) > 1 else ""))
    print(f"load average before: {' '.join(f'{x:.2f}' for x in load_before)}; "
          f"after: {' '.join(f'{x:.2f}' for x in load_after)}")
    notes = []
    for c in children:
        notes.extend(n for n in c["notes"] if n not in notes)
    for note in notes:
        print(f"note: {note}")

    if "sift" in first:
        print("\n## SIFT (Taipei street crop, grey; gsvloc at --threads CPUs, peers at 1 thread unless stated)\n")
        print("| image | method | threads | median ms | keypoints | identical to gsvloc (1e-4 px) "
              "| gsvloc / best peer |")
        print("|---|---|---:|---:|---:|---:|---:|")
        rows = first_child_peers(children, "sift")
        rows.sort(key=lambda r: (r["image"] != "640x480", not r["method"].startswith("gsvloc"), r["method"],
                                 r["threads"]))
        for r in rows:
            ident = ("" if r["identical"] is None
                     else f"{r['identical']} ({100 * r['identical'] / max(r['keypoints'], 1):.1f} %)")
            print(f"| {r['image']} | {r['method']} | {r['threads']} | {r['ms']:.1f} | {r['keypoints']} | {ident} | "
                  f"{fmt_ratio(r.get('vs_best_peer'))} |")
        print("\ngsvloc / best peer: gsvloc's time over the fastest 1-thread peer's, timed in the same process "
              "(each thread count runs in its own process; 1-thread peer rows are shown from the first)")

    if "matching" in first:
        print(f"\n## Matching (churchill 1-2, {first['matching'][0]['features'][0]} x "
              f"{first['matching'][0]['features'][1]} RootSIFT; ratio test + mutual check)\n")
        print("| ratio | method | threads | median ms | runs | matches | correct (H, 5 px) | common with gsvloc "
              "| of the exact matches | not exact | gsvloc / best peer |")
        print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        rows = first_child_peers(children, "matching")
        rows.sort(key=lambda r: (r["ratio"], not r["method"].startswith("gsvloc"), r["method"], r["threads"]))
        for r in rows:
            print(f"| {r['ratio']} | {r['method']} | {r['threads']} | {r['ms']:.1f} | {r['runs']} | {r['matches']} | "
                  f"{r['correct']} | {r['common_with_gsvloc']} | {r['in_exact']} / {r['exact']} | "
                  f"{r['not_in_exact']} | {fmt_ratio(r.get('vs_best_peer'))} |")
        refs = {r["ratio"]: (r["exact"], r["exact_correct"]) for r in first["matching"]}
        print("\nexact: the ratio test and the mutual check on exact float64 distances ("
              + "; ".join(f"ratio {k}: {n} matches, {c} correct" for k, (n, c) in refs.items()) + ")")

    if "pose" in first:
        print(f"\n## Absolute pose (synthetic, 640x480, f = 500 px, {POSE_NOISE_PX} px noise, inlier threshold "
              f"{args.threshold_px} px, {args.repeats} seeded scenes per row)\n")
        print(f"success: a pose with >= {MIN_INLIERS} inliers, rotation error < {SUCCESS_ROTATION_DEG} deg and centre "
              f"error < {100 * SUCCESS_CENTER_SHARE:.0f} % of the scene's median depth (about 1.1 m); errors are "
              f"medians over the poses returned\n")
        print("| points | outliers | method | median ms | success | rot. err deg | pos. err m | inlier recall "
              "| inlier precision | gsvloc / best peer |")
        print("|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|")
        for r in first["pose"]:
            print(f"| {r['points']} | {100 * r['outliers']:.0f} % | {r['method']} | {r['ms']:.2f} | "
                  f"{r['success']}/{r['runs']} | {fmt(r['rotation_error_deg'], '.3f')} | "
                  f"{fmt(r['position_error_m'], '.3f')} | {r['inlier_recall']:.3f} | {r['inlier_precision']:.3f} | "
                  f"{fmt_ratio(r.get('vs_best_peer'))} |")
        print("\niteration settings:")
        seen = {}
        for r in first["pose"]:
            seen.setdefault(r["method"], r["setting"])
        for name, setting in seen.items():
            print(f"  {name}: {setting}")
        for name, text in first.get("pnp_options", {}).items():
            print(f"  {name}: {text}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="rounds per cell, scenes per pose row (default 20)")
    parser.add_argument("--slow-repeats", type=int, default=5,
                        help="rounds of pycolmap's matcher, the slowest row (default 5)")
    parser.add_argument("--threads", default="1,2", help="gsvloc's thread counts, one child process each")
    parser.add_argument("--skip", default="", help=f"comma-separated sections to skip: {','.join(SECTIONS)}")
    parser.add_argument("--ratios", default="0.8,0.9", help="matching ratios (default 0.8 and localize's 0.9)")
    parser.add_argument("--threshold-px", type=float, default=4.0, help="every PnP method's inlier threshold")
    parser.add_argument("--json", type=Path, help="also write every row here")
    parser.add_argument("--child-threads", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--child-cpus", help=argparse.SUPPRESS)
    parser.add_argument("--child-out", help=argparse.SUPPRESS)
    parser.add_argument("--first-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    try:
        thread_counts = [int(t) for t in args.threads.split(",") if t.strip()]
        args.ratios = [float(r) for r in args.ratios.split(",") if r.strip()]
    except ValueError:
        parser.error("--threads and --ratios take comma-separated numbers")
    args.skip = [s.strip() for s in args.skip.split(",") if s.strip()]
    unknown = set(args.skip) - set(SECTIONS)
    if unknown:
        parser.error(f"--skip: unknown section(s) {sorted(unknown)}; choose from {','.join(SECTIONS)}")
    if args.repeats < 1 or args.slow_repeats < 1 or not thread_counts or min(thread_counts) < 1:
        parser.error("--repeats, --slow-repeats and every --threads value must be positive")
    if not all(0.0 < r <= 1.0 for r in args.ratios) or not args.threshold_px > 0:
        parser.error("--ratios must be in (0, 1], --threshold-px positive")
    if args.child_threads is not None:
        return child(args)

    cpus = sorted(os.sched_getaffinity(0))
    load_before = os.getloadavg()
    children = []
    with tempfile.TemporaryDirectory() as tmp:
        for threads in thread_counts:
            if threads > len(cpus):
                print(f"note: {threads} threads asked, {len(cpus)} cpus here; skipped")
                continue
            out = Path(tmp) / f"child{threads}.json"
            env = {**os.environ, "OMP_NUM_THREADS": str(threads), "OPENCV_FOR_THREADS_NUM": str(threads)}
            cmd = [sys.executable, __file__, "--child-threads", str(threads),
                   "--child-cpus", ",".join(str(c) for c in cpus[:threads]), "--child-out", str(out),
                   "--repeats", str(args.repeats),
                   "--slow-repeats", str(args.slow_repeats), "--ratios", ",".join(map(str, args.ratios)),
                   "--threshold-px", str(args.threshold_px), "--skip", ",".join(args.skip) or ""]
            if not children:
                cmd.append("--first-child")
            done = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if done.returncode != 0:
                sys.stderr.write(done.stderr)
                raise SystemExit(f"bench_peers: the {threads}-thread child failed (exit {done.returncode})")
            children.append(json.loads(out.read_text()))
    load_after = os.getloadavg()
    if not children:
        raise SystemExit("bench_peers: no thread count could run")
    report(children, args, load_before, load_after)
    if args.json is not None:
        args.json.write_text(json.dumps({"load_average_before": load_before, "load_average_after": load_after,
                                         "threads": thread_counts, "repeats": args.repeats, "children": children},
                                        indent=1))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
