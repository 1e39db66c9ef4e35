"""Stage timings on a dataset (``gsvloc bench``): medians and the real-time factor of a whole run.

Timings are medians over frames in one process; compare them as ratios
within one run, not as absolute figures across machines. The C++
microbenchmarks (Google Benchmark) are in ``build/bench``.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from gsvloc import ins
from gsvloc.localize import clear_view_cache, localize_frame
from gsvloc.sequence import localize_sequence, open_drive
from gsvloc.table import gps_priors
from gsvloc.vo import VisualOdometry

STAGES = ("panoramas", "views", "frame_features", "matching", "kvld", "geometry", "total")


def _medians(timings: list[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.median([t.get(k, math.nan) for t in timings])) for k in STAGES}


def run_benchmark(dataset: str | os.PathLike, *, num_frames: int = 20, progress: bool = False) -> dict:
    """Time localize_frame by stage, a VO step, the INS, and a whole run over ``num_frames`` frames.

    Returns:
        A JSON-ready dict: ``localize`` (per method and cache state, median ms per stage
        and frames ok), ``vo_step_ms``, ``ins_predict_us`` (per IMU sample, GNSS and
        constraint updates included), ``run`` (wall time, drive time and their ratio,
        the real-time factor) and ``lines`` (a readable summary).
    """
    if not isinstance(num_frames, int) or num_frames < 2:
        raise ValueError(f"run_benchmark: num_frames must be an integer >= 2 (got {num_frames!r})")
    drive = open_drive(dataset)
    if drive.image is None or drive.camera is None or drive.panoramas is None:
        raise ValueError(f"run_benchmark: {drive.name} needs frames, their camera and panoramas")
    count = min(num_frames, drive.num_frames)
    frames = list(np.linspace(0, drive.num_frames - 1, count).round().astype(int))
    priors = gps_priors(drive, frames)
    images = [drive.image(i) for i in frames]
    report: dict = {"dataset": drive.name, "frames": [int(i) for i in frames], "localize": {}}
    lines = [f"{drive.name}: {count} frames, medians"]
    for method in ("fixed", "bundle"):
        clear_view_cache()
        for cache in ("cold", "warm"):
            results = [localize_frame(image, drive.panoramas, drive.camera, prior, {"method": method})
                       for image, prior in zip(images, priors)]
            medians = _medians([r.timings_ms for r in results])
            ok = sum(r.ok for r in results)
            report["localize"][f"{method}_{cache}"] = {"median_ms": medians, "ok": ok}
            lines.append(f"  localize_frame {method:<6} {cache}: total {medians['total']:.1f} ms (views "
                         f"{medians['views']:.1f}, features {medians['frame_features']:.1f}, matching "
                         f"{medians['matching']:.1f}, K-VLD {medians['kvld']:.1f}, geometry "
                         f"{medians['geometry']:.1f}); {ok}/{count} ok")
    consecutive = list(range(min(count + 1, drive.num_frames)))
    vo = VisualOdometry(drive.camera)
    steps = []
    for i in consecutive:
        image = drive.image(i)
        start = time.perf_counter()
        vo.add(image, float(drive.frame_t[i]))
        steps.append((time.perf_counter() - start) * 1e3)
    report["vo_step_ms"] = float(np.median(steps[1:]))
    lines.append(f"  VO step (FAST, KLT, 5-point RANSAC): {report['vo_step_ms']:.1f} ms")
    runner = ins.InsRunner(drive.imu, drive.gps, drive.frame, course=drive.course, speed=drive.speed)
    start = time.perf_counter()
    runner.advance(runner.t_end)
    samples = max(1, int(np.count_nonzero(drive.imu.t_s > runner.t_start)))
    report["ins_predict_us"] = (time.perf_counter() - start) / samples * 1e6
    lines.append(f"  INS/EKF per IMU sample (with GNSS and constraint updates): {report['ins_predict_us']:.0f} us")
    clear_view_cache()
    start = time.perf_counter()
    result = localize_sequence(drive, {"max_frames": len(consecutive)}, progress=progress)
    wall = time.perf_counter() - start
    span = float(drive.frame_t[consecutive[-1]] - drive.frame_t[0])
    report["run"] = {"frames": len(consecutive), "wall_s": wall, "drive_s": span,
                     "real_time_factor": span / wall if wall > 0 else math.nan,
                     "statuses": result.statuses("fused")}
    lines.append(f"  whole run, {len(consecutive)} consecutive frames: {wall:.1f} s for {span:.1f} s of drive "
                 f"(real-time factor {report['run']['real_time_factor']:.2f})")
    report["lines"] = lines
    return report


__all__ = ["STAGES", "run_benchmark"]
