"""Matching stage benchmark: SIFT extraction, FLANN ratio matching and K-VLD filtering.

On the Ace pair (openMVG's own K-VLD sample) and the churchill pairs 1-2, 1-3, 1-4 (ground-truth
homographies), with 1 and 2 threads, it reports median times per stage (matching also with the
mutual check, bare and with both FLANN forests kept in gsvloc.MatchIndex) and, for churchill, the
precision and recall of the kept matches beside the ratio test alone and homography RANSAC
(cv2.findHomography). A match is correct when its image-k point lies within 5 px of H applied
to its image-1 point. Thread counts are set per run in a subprocess (OMP_NUM_THREADS and
OPENCV_FOR_THREADS_NUM), since OpenCV's pool is process-wide.

Usage: python bench/bench_matching.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "pairs"
PAIRS = [("ace", "ace/Ace_0.png", "ace/Ace_1.png", None), ("churchill 1-2", "churchill/1.png", "churchill/2.png", "churchill/H_1_2"),
         ("churchill 1-3", "churchill/1.png", "churchill/3.png", "churchill/H_1_3"),
         ("churchill 1-4", "churchill/1.png", "churchill/4.png", "churchill/H_1_4")]


def median_time(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times), out


def precision_recall(mask: np.ndarray, correct: np.ndarray) -> tuple[float, float]:
    if mask.sum() == 0:
        return float("nan"), 0.0
    return float(correct[mask].mean()), float((mask & correct).sum() / max(correct.sum(), 1))


def run_one(repeats: int) -> list[dict]:
    import cv2

    import gsvloc

    rows = []
    for name, a_path, b_path, h_path in PAIRS:
        a, b = cv2.imread(str(DATA / a_path)), cv2.imread(str(DATA / b_path))
        t_extract, (fa, fb) = median_time(lambda: (gsvloc.extract_features(a), gsvloc.extract_features(b)), repeats)
        t_match, matches = median_time(lambda: gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8)), repeats)
        # The same matching with both forests kept in MatchIndex objects (built by a first call).
        ia, ib = gsvloc.MatchIndex(fa), gsvloc.MatchIndex(fb)
        gsvloc.match_features(ia, ib, gsvloc.MatchOptions(ratio=0.8, cross_check=True))
        t_crossed, crossed = median_time(
            lambda: gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8, cross_check=True)), repeats)
        t_indexed, indexed = median_time(
            lambda: gsvloc.match_features(ia, ib, gsvloc.MatchOptions(ratio=0.8, cross_check=True)), repeats)
        assert np.array_equal(indexed.indices, crossed.indices)
        t_pyramid, (pa, pb) = median_time(lambda: (gsvloc.KvldPyramid(a), gsvloc.KvldPyramid(b)), repeats)
        t_kvld, result = median_time(lambda: gsvloc.kvld_filter(pa, pb, fa, fb, matches), repeats)
        row = {"pair": name, "features": [len(fa), len(fb)], "putative": len(matches), "kept": int(result.kept.sum()),
               "extract_ms": t_extract, "match_ms": t_match,
               "crossed_ms": t_crossed, "indexed_ms": t_indexed, "pyramid_ms": t_pyramid, "kvld_ms": t_kvld}
        if h_path is not None:
            h = np.loadtxt(DATA / h_path).reshape(3, 3)
            pa_xy = fa.xy[matches.indices[:, 0]].astype(np.float64)
            pb_xy = fb.xy[matches.indices[:, 1]].astype(np.float64)
            proj = np.c_[pa_xy, np.ones(len(pa_xy))] @ h.T
            correct = np.linalg.norm(proj[:, :2] / proj[:, 2:] - pb_xy, axis=1) < 5.0
            t_ransac, (_, inliers) = median_time(
                lambda: cv2.findHomography(pa_xy, pb_xy, cv2.RANSAC, 3.0, maxIters=2000, confidence=0.999), repeats)
            row.update(ratio=precision_recall(np.ones(len(correct), bool), correct),
                       kvld=precision_recall(result.kept, correct),
                       ransac=precision_recall(inliers.ravel().astype(bool), correct), ransac_ms=t_ransac)
        rows.append(row)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(run_one(args.repeats)))
        return 0
    results = {}
    for threads in (1, 2):
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "OPENCV_FOR_THREADS_NUM": str(threads)}
        out = subprocess.run([sys.executable, __file__, "--child", "--repeats", str(args.repeats)], env=env,
                             capture_output=True, text=True, check=True)
        results[threads] = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"\nmatching stage, median of {args.repeats} runs per cell (ms); 1 thread / 2 threads\n")
    print("| pair | features | putative | kept | extract (2 images) | match | mutual | mutual, forests kept "
          "| K-VLD pyramids | K-VLD filter |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r1, r2 in zip(results[1], results[2]):
        print(f"| {r1['pair']} | {r1['features'][0]}, {r1['features'][1]} | {r1['putative']} | {r1['kept']} | "
              f"{r1['extract_ms']:.0f} / {r2['extract_ms']:.0f} | {r1['match_ms']:.0f} / {r2['match_ms']:.0f} | "
              f"{r1['crossed_ms']:.0f} / {r2['crossed_ms']:.0f} | {r1['indexed_ms']:.0f} / {r2['indexed_ms']:.0f} | "
              f"{r1['pyramid_ms']:.0f} / {r2['pyramid_ms']:.0f} | {r1['kvld_ms']:.0f} / {r2['kvld_ms']:.0f} |")
    print("\nprecision / recall of the kept matches (correct: within 5 px of the ground-truth homography)\n")
    print("| pair | ratio test alone | K-VLD | homography RANSAC (3 px) | RANSAC ms |")
    print("|---|---|---|---|---:|")
    for r in results[1]:
        if "kvld" not in r:
            continue
        cells = [f"{p:.3f} / {q:.3f}" for p, q in (r["ratio"], r["kvld"], r["ransac"])]
        print(f"| {r['pair']} | {' | '.join(cells)} | {r['ransac_ms']:.1f} |")
    ace = results[1][0]
    print(f"\nreference K-VLD (openMVG, 1 thread) on Ace: about 400-500 ms for 383 putative; ours {ace['kvld_ms']:.0f} ms "
          f"(+{ace['pyramid_ms']:.0f} ms pyramids) for {ace['putative']} putative")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
