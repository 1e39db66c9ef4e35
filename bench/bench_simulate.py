"""Time to simulate the default drive: 1 km, 2048x1024 panoramas every 10 m, 640x480 frames at 10 Hz.

Runs the simulator --repeats times into a temporary folder and prints the median of each stage
(scene building, panoramas, frames, sensors, total) in one table, with the sizes involved.
Optionally keeps the last dataset (--keep DIR) and writes a contact sheet of one panorama and
two frames (--sheet PNG).

Usage: python bench/bench_simulate.py [--repeats N] [--keep DIR] [--sheet docs/sim_contact_sheet.png]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
from pathlib import Path

import cv2
import numpy as np

from gsvloc.dataset import Dataset
from gsvloc.sim.simulate import SimulationOptions, simulate

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def contact_sheet(ds: Dataset, path: Path) -> None:
    """One panorama over two frames, labelled, written as PNG."""
    frames = [ds.frame_image(i).copy() for i in (ds.num_frames // 3, 2 * ds.num_frames // 3)]
    pano = ds.panorama_image(len(ds.panoramas) // 2)
    width = sum(f.shape[1] for f in frames)
    pano = cv2.resize(pano, (width, width // 2), interpolation=cv2.INTER_AREA)
    sheet = np.vstack([pano, np.hstack(frames)])
    sheet = cv2.resize(sheet, (sheet.shape[1] // 2, sheet.shape[0] // 2), interpolation=cv2.INTER_AREA)
    top = pano.shape[0] // 2
    for text, xy in ((f"panorama {ds.panoramas[len(ds.panoramas) // 2].pano_id}", (6, 16)),
                     (f"frame {ds.num_frames // 3}", (6, top + 16)),
                     (f"frame {2 * ds.num_frames // 3}", (frames[0].shape[1] // 2 + 6, top + 16))):
        cv2.rectangle(sheet, (xy[0] - 4, xy[1] - 13), (xy[0] + 8 * len(text), xy[1] + 5), (0, 0, 0), -1)
        cv2.putText(sheet, text, xy, cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, help="keep the last dataset here")
    parser.add_argument("--sheet", type=Path, help="write a contact sheet PNG of the last dataset")
    args = parser.parse_args()
    options = SimulationOptions(seed=args.seed)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            out = Path(tmp) / f"run{k}"
            report = simulate(out, options, progress=False, photo_dir=SHARED_DATA)
            rows.append(report.timings_s)
            last = report
            if k + 1 < args.repeats:
                shutil.rmtree(out)
        size_mb = sum(p.stat().st_size for p in last.path.rglob("*") if p.is_file()) / 1e6
        if args.sheet:
            contact_sheet(Dataset.open(last.path), args.sheet)
        if args.keep:
            shutil.rmtree(args.keep, ignore_errors=True)
            shutil.copytree(last.path, args.keep)
    print(f"\nsimulate, default options (seed {args.seed}): {last.length_m:.0f} m, {last.duration_s:.0f} s drive, "
          f"{last.num_frames} frames 640x480, {last.num_panoramas} panoramas 2048x1024, {last.num_quads} rectangles, "
          f"{size_mb:.0f} MB; OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', f'default ({os.cpu_count()} cpus)')}"
          f", {args.repeats} run(s)\n")
    print("| stage | median s |")
    print("|---|---:|")
    for key in ("scene_s", "panoramas_s", "frames_s", "sensors_s", "total_s"):
        print(f"| {key[:-2]} | {statistics.median(r[key] for r in rows):.1f} |")
    per_frame = statistics.median(r["frames_s"] for r in rows) / last.num_frames * 1e3
    per_pano = statistics.median(r["panoramas_s"] for r in rows) / last.num_panoramas * 1e3
    total = statistics.median(r["total_s"] for r in rows)
    print(f"\nper frame {per_frame:.1f} ms, per panorama {per_pano:.0f} ms; goal under 120 s: "
          f"{'met' if total < 120 else 'NOT met'} ({total:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
