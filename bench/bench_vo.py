"""Two-frame visual odometry: gsvloc.vo.relative_motion against the plain OpenCV recipe, side by side.

The plain recipe is what a user would write first: FAST with OpenCV's defaults, pyramidal
KLT with OpenCV's defaults (no forward-backward check), findEssentialMat(RANSAC,
prob=0.999, threshold=1.0 px) with the camera matrix, then recoverPose. gsvloc's VO runs
with its defaults and, as an ablation, with each of its two changes over that recipe
undone: the FAST floor back at 20 (``fast_threshold=20``) and no refinement on all
inliers (``max_refine_rounds=0``); both undone are the defaults before the refinement.

Errors against the ground truth, for ``cam_b_from_cam_a``:
  rotation error   the angle of R_est^T R_gt, degrees;
  direction error  the angle between the unit translations, degrees (the scale of one
                   camera is unobservable).

Two data sets, one run:
  (a) KITTI odometry sequence 06, the frames in ../shared/data/kitti06 (ground truth
      poses.txt): every consecutive pair of the grey and the colour camera, the 2-frame
      gap 12 -> 14, and, in a second block, the same pairs played backwards.
  (b) simulated streets (gsvloc.sim.simulate, fixed seeds; the facades are the photographs
      in ../shared/data for --seeds, drawn for --procedural-seeds): every consecutive frame
      pair over which the camera moves at least --min-baseline-m. Medians, 90th and 95th
      percentiles and maxima of the errors, and how many pairs each method answered
      (gsvloc says "no_motion" or "too_few_inliers" rather than guess).

Deterministic: the simulator is seeded, OpenCV's RNG is seeded (cv2.setRNGSeed) and its
RANSAC draws from a fixed generator of its own. Times are medians per pair on this machine,
for comparison within one run only.

Usage: python bench/bench_vo.py [--seeds 3] [--procedural-seeds 11] [--length-m 300] [--photos DIR]
                                [--min-baseline-m 0.1] [--no-ablation] [--no-sim] [--keep DIR]
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

import gsvloc
from gsvloc import vo
from gsvloc.dataset import Dataset
from gsvloc.geometry import rotation_from_quat_wxyz
from gsvloc.sim.simulate import SimulationOptions, simulate
from gsvloc.sim.trajectory import RouteOptions

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
KITTI = SHARED_DATA / "kitti06"
# Rectified intrinsics of KITTI sequences 04-12 (the grey and the colour camera).
KITTI_CAMERA = gsvloc.Camera(707.0912, 707.0912, 601.8873, 183.1104, 1226, 370)
KITTI_PAIRS = [("image_0", 12, 13), ("image_2", 12, 13), ("image_2", 13, 14), ("image_2", 12, 14)]

# The ours-variants: name -> VoOptions fields (the ablation of the two changes over the recipe).
VARIANTS = {
    "gsvloc": {},
    "gsvloc, FAST floor 20": {"fast_threshold": 20},
    "gsvloc, no refinement": {"max_refine_rounds": 0},
    "gsvloc, both (previous defaults)": {"fast_threshold": 20, "max_refine_rounds": 0},
}
PLAIN = "plain OpenCV recipe"


def plain_recipe(image_a: np.ndarray, image_b: np.ndarray, camera: gsvloc.Camera):
    """The recipe as a user writes it: (rotation, unit translation) or None where OpenCV gives no pose."""
    grey_a = image_a if image_a.ndim == 2 else cv2.cvtColor(image_a, cv2.COLOR_BGR2GRAY)
    grey_b = image_b if image_b.ndim == 2 else cv2.cvtColor(image_b, cv2.COLOR_BGR2GRAY)
    keypoints = cv2.FastFeatureDetector.create().detect(grey_a)
    if len(keypoints) < 5:
        return None
    p0 = cv2.KeyPoint_convert(keypoints).reshape(-1, 1, 2).astype(np.float32)
    p1, status, _ = cv2.calcOpticalFlowPyrLK(grey_a, grey_b, p0, None)
    if p1 is None:
        return None
    tracked = status.reshape(-1) == 1
    a = p0.reshape(-1, 2)[tracked].astype(np.float64)
    b = p1.reshape(-1, 2)[tracked].astype(np.float64)
    if len(a) < 5:
        return None
    e, mask = cv2.findEssentialMat(a, b, camera.K, method=cv2.RANSAC, prob=0.999, threshold=1.0)
    if e is None or e.shape != (3, 3):
        return None
    _, r, t, _ = cv2.recoverPose(e, a, b, camera.K, mask=mask)
    return r, t.reshape(3) / np.linalg.norm(t)


def ours(image_a: np.ndarray, image_b: np.ndarray, camera: gsvloc.Camera, options: dict):
    motion = vo.relative_motion(image_a, image_b, camera, options)
    return (motion.rotation, motion.translation_dir) if motion.ok else None


def errors_deg(estimate, r_gt: np.ndarray, t_gt: np.ndarray) -> tuple[float, float]:
    """(rotation error, direction error) in degrees; NaN for no estimate."""
    if estimate is None:
        return math.nan, math.nan
    r, t = estimate
    cos_r = np.clip((np.trace(r.T @ r_gt) - 1.0) / 2.0, -1.0, 1.0)
    cos_t = np.clip(t @ t_gt / (np.linalg.norm(t) * np.linalg.norm(t_gt)), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos_r))), float(np.degrees(np.arccos(cos_t)))


def timed(fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    return out, (time.perf_counter() - start) * 1e3


def methods(ablation: bool = True):
    """(name, fn(image_a, image_b, camera)) for every column."""
    variants = VARIANTS if ablation else {"gsvloc": {}}
    out = [(name, lambda a, b, c, o=options: ours(a, b, c, o)) for name, options in variants.items()]
    return out + [(PLAIN, plain_recipe)]


# ----------------------------------------------------------------------------- KITTI


def kitti_truth():
    return gsvloc.read_kitti_poses(KITTI / "poses.txt", KITTI / "times.txt")


def kitti_cam_b_from_cam_a(truth, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth ``cam_b_from_cam_a`` of KITTI frames a and b (poses map camera i into camera 0)."""
    ra, rb = rotation_from_quat_wxyz(truth.quat_wxyz[a]), rotation_from_quat_wxyz(truth.quat_wxyz[b])
    return rb.T @ ra, rb.T @ (truth.position_m[a] - truth.position_m[b])


def kitti_image(camera: str, i: int) -> np.ndarray:
    path = KITTI / f"{camera}_{i:06d}.png"
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise SystemExit(f"bench_vo: cannot read {path} (lay ../shared beside the repository)")
    return image


def run_kitti(columns) -> None:
    truth = kitti_truth()
    for title, pairs in (("forward", KITTI_PAIRS), ("played backwards", [(c, b, a) for c, a, b in KITTI_PAIRS])):
        print(f"\n(a) KITTI 06, {title}: rotation / direction error, degrees\n")
        print("| pair | metres | " + " | ".join(name for name, _ in columns) + " |")
        print("|---|---:|" + "---:|" * len(columns))
        times: dict[str, list[float]] = {name: [] for name, _ in columns}
        per_method: dict[str, list[tuple[float, float]]] = {name: [] for name, _ in columns}
        for camera, a, b in pairs:
            image_a, image_b = kitti_image(camera, a), kitti_image(camera, b)
            r_gt, t_gt = kitti_cam_b_from_cam_a(truth, a, b)
            cells = []
            for name, fn in columns:
                cv2.setRNGSeed(0)
                estimate, ms = timed(fn, image_a, image_b, KITTI_CAMERA)
                err = errors_deg(estimate, r_gt, t_gt)
                per_method[name].append(err)
                times[name].append(ms)
                cells.append(f"{err[0]:.3f} / {err[1]:.3f}")
            print(f"| {camera} {a}->{b} | {np.linalg.norm(t_gt):.2f} | " + " | ".join(cells) + " |")
        med = [f"{np.nanmedian([e[0] for e in per_method[n]]):.3f} / {np.nanmedian([e[1] for e in per_method[n]]):.3f}"
               for n, _ in columns]
        print("| median | | " + " | ".join(med) + " |")
        plain_dir = np.array([e[1] for e in per_method[PLAIN]])
        ratio = [f"{np.nanmedian(np.array([e[1] for e in per_method[n]]) / plain_dir):.2f}" for n, _ in columns]
        print("| direction error / plain's (median of the ratios) | | " + " | ".join(ratio) + " |")
        print("| median ms per pair | | " + " | ".join(f"{statistics.median(times[n]):.0f}" for n, _ in columns) + " |")


# ----------------------------------------------------------------------------- simulated streets


def sim_options(seed: int, length_m: float) -> SimulationOptions:
    """A street drive with two turns and one stop; small panoramas (VO reads only the 640x480 frames)."""
    return SimulationOptions(seed=seed, route=RouteOptions(length_m=length_m, num_turns=2, min_straight_m=30.0,
                                                           num_stops=1), pano_width=512)


def sim_truth(drive: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(enu_from_cam (N, 3, 3), camera centres (N, 3) ENU metres) of a simulated drive's ground truth."""
    truth = drive.ground_truth
    assert truth is not None
    centre = drive.enu_origin.to_enu(truth.lat_deg, truth.lon_deg, truth.alt_m)
    rotation = np.stack([gsvloc.enu_from_virtual_cam(h, p, r)
                         for h, p, r in zip(truth.heading_deg, truth.pitch_deg, truth.roll_deg)])
    return rotation, centre


def percentiles(values: list[float]) -> str:
    v = np.array(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return "- | - | - | -"
    return " | ".join(f"{x:.2f}" for x in (np.median(v), np.percentile(v, 90), np.percentile(v, 95), v.max()))


def run_sim(drive_path: Path, label: str, min_baseline_m: float, columns) -> None:
    drive = Dataset.open(drive_path)
    enu_from_cam, centre = sim_truth(drive)
    rot: dict[str, list[float]] = {name: [] for name, _ in columns}
    direction: dict[str, list[float]] = {name: [] for name, _ in columns}
    times: dict[str, list[float]] = {name: [] for name, _ in columns}
    pairs = 0
    image_b = drive.frame_image(0)
    for i in range(drive.num_frames - 1):
        image_a, image_b = image_b, drive.frame_image(i + 1)
        r_gt = enu_from_cam[i + 1].T @ enu_from_cam[i]
        t_gt = enu_from_cam[i + 1].T @ (centre[i] - centre[i + 1])
        if np.linalg.norm(t_gt) < min_baseline_m:
            continue
        pairs += 1
        for name, fn in columns:
            cv2.setRNGSeed(0)
            estimate, ms = timed(fn, image_a, image_b, drive.camera)
            err = errors_deg(estimate, r_gt, t_gt)
            rot[name].append(err[0])
            direction[name].append(err[1])
            times[name].append(ms)
    print(f"\n(b) {label}: {drive.num_frames} frames {drive.camera.width}x{drive.camera.height}, {pairs} consecutive "
          f"pairs moving >= {min_baseline_m} m\n")
    print("| method | answered | direction median | p90 | p95 | max | rotation median | p90 | p95 | max | ms |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, _ in columns:
        answered = int(np.count_nonzero(np.isfinite(direction[name])))
        print(f"| {name} | {answered}/{pairs} | {percentiles(direction[name])} | {percentiles(rot[name])} | "
              f"{statistics.median(times[name]):.0f} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="*", default=[3], help="simulated drives with photo facades")
    parser.add_argument("--procedural-seeds", type=int, nargs="*", default=[11],
                        help="simulated drives with procedural facades")
    parser.add_argument("--length-m", type=float, default=300.0, help="route length of each simulated drive")
    parser.add_argument("--photos", default=str(SHARED_DATA), help="the folder of facade photographs")
    parser.add_argument("--no-ablation", action="store_true", help="only gsvloc's defaults and the plain recipe")
    parser.add_argument("--min-baseline-m", type=float, default=0.1, help="skip simulated pairs moving less")
    parser.add_argument("--no-sim", action="store_true", help="KITTI only")
    parser.add_argument("--keep", type=Path, help="simulate into this folder (reused when it holds the drive)")
    args = parser.parse_args()
    cv2.setRNGSeed(0)
    columns = methods(not args.no_ablation)
    print(f"OpenCV {cv2.__version__}; gsvloc {gsvloc.__version__}; VoOptions defaults: {vo.VoOptions().to_dict()}")
    run_kitti(columns)
    if args.no_sim:
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        drives = [(seed, args.photos, "photo") for seed in args.seeds]
        drives += [(seed, "procedural", "procedural") for seed in args.procedural_seeds]
        for seed, photos, textures in drives:
            path = root / f"drive-seed{seed}-{args.length_m:.0f}m-{textures}"
            if not (path / "dataset.json").is_file():
                simulate(path, sim_options(seed, args.length_m), progress=False, photo_dir=photos)
            run_sim(path, f"simulated street, seed {seed}, {args.length_m:.0f} m, {textures} facades",
                    args.min_baseline_m, columns)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
