"""Side-by-side benchmark of equirectangular -> perspective back-projection.

Renders 1920x1080 views at hfov 90 deg from the real 6656x3328 panorama with a
new pose on every call (py360convert caches its maps for a repeated pose, so a
fixed pose would measure its cache), and compares in one run:

  1. gsvloc.backproject (C++ core: geometry and bilinear gather every call)
  2. NumPy-built maps + cv2.remap (maps rebuilt every call)
  3. py360convert.e2p
  4. cv2.remap with float maps precomputed once: the floor for a plain gather
  5. cv2.remap with fixed-point maps precomputed once (cv2.convertMaps), for reference

Accuracy counter: mean and max absolute difference (8-bit levels) against the
float64 NumPy reference (gsvloc.reference) at the first pose.

Usage: python bench/bench_backproject.py [--pano PATH] [--repeats N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

import gsvloc
from gsvloc import reference

DEFAULT_PANO = Path(__file__).resolve().parents[1].parent / "shared/data/equirect/taipei_street_6656x3328.jpg"
OUT_W, OUT_H, HFOV_DEG = 1920, 1080, 90.0


def poses(n: int) -> list[tuple[float, float]]:
    """Distinct (heading_deg, pitch_deg) per call."""
    return [((17.3 * i) % 360.0 - 180.0, 10.0 * math.sin(i)) for i in range(n)]


def time_calls(fn, pose_list) -> tuple[float, np.ndarray]:
    fn(*pose_list[0])  # warm-up (page faults, thread pool start)
    times = []
    first = None
    for pose in pose_list:
        start = time.perf_counter()
        out = fn(*pose)
        times.append((time.perf_counter() - start) * 1e3)
        if first is None:
            first = out
    return statistics.median(times), first


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pano", type=Path, default=DEFAULT_PANO)
    parser.add_argument("--repeats", type=int, default=21, help="calls per fast method (default 21)")
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    args = parser.parse_args()

    import py360convert

    pano = cv2.imread(str(args.pano), cv2.IMREAD_COLOR)
    if pano is None:
        raise SystemExit(f"cannot read {args.pano}")
    ph, pw = pano.shape[:2]
    camera = gsvloc.Camera.from_fov(HFOV_DEG, OUT_W, OUT_H)
    fast = poses(args.repeats)
    slow = poses(max(3, args.repeats // 4))

    def with_gsvloc(h, p):
        return gsvloc.backproject(pano, camera, h, p)

    def with_numpy_maps(h, p):
        u, v = reference.pano_maps(camera, pw, ph, h, p, dtype=np.float32)
        return cv2.remap(pano, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)

    def with_py360(h, p):
        return py360convert.e2p(pano, fov_deg=(camera.hfov_deg, camera.vfov_deg), u_deg=h, v_deg=p,
                                out_hw=(OUT_H, OUT_W), mode="bilinear")

    u0, v0 = reference.pano_maps(camera, pw, ph, *fast[0], dtype=np.float32)
    fixed1, fixed2 = cv2.convertMaps(u0, v0, cv2.CV_16SC2)

    def floor_float_maps(h, p):
        return cv2.remap(pano, u0, v0, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)

    def floor_fixed_maps(h, p):
        return cv2.remap(pano, fixed1, fixed2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)

    methods = [
        ("1. gsvloc.backproject", with_gsvloc, fast),
        ("2. NumPy maps + cv2.remap", with_numpy_maps, slow),
        ("3. py360convert.e2p", with_py360, slow),
        ("4. cv2.remap, float maps precomputed (floor)", floor_float_maps, fast),
        ("5. cv2.remap, fixed-point maps precomputed", floor_fixed_maps, fast),
    ]
    truth = reference.backproject(pano, camera, *fast[0]).astype(np.float64)
    rows = []
    for name, fn, pose_list in methods:
        median_ms, first = time_calls(fn, pose_list)
        diff = np.abs(first.astype(np.float64) - truth)
        rows.append({"method": name, "median_ms": median_ms, "calls": len(pose_list),
                     "mean_abs_diff": float(diff.mean()), "max_abs_diff": float(diff.max())})

    floor = rows[3]["median_ms"]
    py360 = rows[2]["median_ms"]
    threads = os.environ.get("OMP_NUM_THREADS", f"default ({os.cpu_count()} cpus)")
    print(f"\nback-projection {pw}x{ph} -> {OUT_W}x{OUT_H}, hfov {HFOV_DEG:g} deg, new pose per call, "
          f"OMP_NUM_THREADS={threads}, cv2 {cv2.__version__}, py360convert {py360convert.__version__}\n")
    print("| method | median ms | calls | x floor (4) | speed-up vs py360convert | mean abs diff | max abs diff |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['method']} | {r['median_ms']:.1f} | {r['calls']} | {r['median_ms'] / floor:.2f} | "
              f"{py360 / r['median_ms']:.1f} | {r['mean_abs_diff']:.3f} | {r['max_abs_diff']:.0f} |")
    ours = rows[0]["median_ms"]
    print(f"\ngoals: gsvloc within 1.5x of the floor: {ours / floor:.2f}x "
          f"({'met' if ours <= 1.5 * floor else 'NOT met'}); "
          f"at least 20x faster than py360convert: {py360 / ours:.1f}x "
          f"({'met' if py360 >= 20 * ours else 'NOT met'})")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "floor_ms": floor}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
