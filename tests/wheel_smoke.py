"""Smoke test of an installed gsvloc wheel (run by scripts/wheel_cleanroom.sh; not a pytest module).

    python wheel_smoke.py                 every stage on a tiny simulated street
    python wheel_smoke.py --native-only   gsvloc._core alone, without NumPy or the package
    python wheel_smoke.py --build system  the same checks on a development (Debian-linked) build

Each check prints one line and the script exits non-zero at the first failure.
"""

from __future__ import annotations

import argparse
import importlib.machinery
import importlib.util
import sys
import tempfile
import time
from pathlib import Path


def check(name: str, ok: bool, detail: str) -> None:
    print(f"[smoke] {'ok  ' if ok else 'FAIL'} {name}: {detail}", flush=True)
    if not ok:
        sys.exit(1)


def native_only(build: str) -> None:
    """Load gsvloc._core from the installed package without running gsvloc/__init__.py (which needs NumPy)."""
    spec = importlib.util.find_spec("gsvloc")
    assert spec is not None and spec.submodule_search_locations, "gsvloc is not installed"
    (path,) = Path(spec.submodule_search_locations[0]).glob("_core*.so")
    loader = importlib.machinery.ExtensionFileLoader("gsvloc._core", str(path))
    core_spec = importlib.util.spec_from_file_location("gsvloc._core", path, loader=loader)
    assert core_spec is not None
    core = importlib.util.module_from_spec(core_spec)
    loader.exec_module(core)
    info = core.build_info()
    check("native module", info.get("build") == build, f"{path.name}, {info}")
    camera = core.Camera.from_fov(60.0, 640, 480)
    check("camera", abs(camera.fx - 320.0 / 0.5773502691896258) < 1e-6, repr(camera))
    try:
        core.Camera(-1.0, 1.0, 0.0, 0.0, 640, 480)
    except ValueError as exc:  # a C++ exception through the statically linked runtime
        check("C++ exception becomes ValueError", True, str(exc)[:80])
    else:
        check("C++ exception becomes ValueError", False, "no error for fx < 0")


def mapped_libraries() -> list[str]:
    """The system's shared libraries this process has mapped (not the venv's, not Python's own modules)."""
    libs = set()
    for line in Path("/proc/self/maps").read_text().splitlines():
        parts = line.split(maxsplit=5)
        if len(parts) == 6 and ".so" in parts[5] and parts[5].startswith(("/usr/lib/x86_64-linux-gnu/", "/lib")):
            libs.add(parts[5])
    return sorted(libs)


def full(build: str) -> None:
    import numpy as np

    import gsvloc
    from gsvloc.sim.simulate import SimulationOptions, simulate
    from gsvloc.sim.trajectory import RouteOptions

    info = gsvloc.build_info()
    check("import gsvloc", info["build"] == build, f"gsvloc {gsvloc.__version__}: {info}")

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        options = SimulationOptions(seed=5, route=RouteOptions(length_m=150.0, num_turns=2, min_straight_m=30.0, num_stops=0),
                                    pano_width=2048, frame_rate_hz=1.0)
        simulate(Path(tmp) / "drive", options, progress=False)
        dataset = gsvloc.Dataset.open(Path(tmp) / "drive")
        check("simulated street", len(dataset.panoramas) >= 4,
              f"{len(dataset.panoramas)} panoramas, {dataset.num_frames} frames "
              f"in {time.perf_counter() - start:.1f} s")

        frame_index = dataset.num_frames // 2
        frame = dataset.frame_image(frame_index)
        gt = dataset.ground_truth
        record = min(dataset.panoramas_truth.records,
                     key=lambda r: (r.lat_deg - gt.lat_deg[frame_index]) ** 2 + (r.lon_deg - gt.lon_deg[frame_index]) ** 2)
        pano = gsvloc.io.read_image(dataset.panorama_path(record.pano_id))
        view = gsvloc.backproject(pano, dataset.camera, float(gt.heading_deg[frame_index]),
                                  pano_heading_deg=record.heading_deg)
        check("back-projection", view.shape[:2] == frame.shape[:2] and view.std() > 10,
              f"{pano.shape} -> {view.shape}")

        features_frame = gsvloc.extract_features(frame)
        features_view = gsvloc.extract_features(view)
        check("SIFT", len(features_frame) > 200 and len(features_view) > 200,
              f"{len(features_frame)} and {len(features_view)} keypoints")
        matches = gsvloc.match_features(features_frame, features_view)
        kvld = gsvloc.kvld_filter(frame, view, features_frame, features_view, matches)
        check("FLANN + K-VLD", kvld.num_kept >= 20,
              f"{len(matches)} matches, K-VLD kept {kvld.num_kept}")

        panoramas = [gsvloc.Panorama(r.pano_id, r.lat_deg, r.lon_deg, r.heading_deg, r.alt_m,
                                     image_path=dataset.panorama_path(r.pano_id))
                     for r in dataset.panoramas_truth.records]
        errors = []
        for i in (frame_index - 2, frame_index, frame_index + 2):
            prior = gsvloc.Prior(float(gt.lat_deg[i]), float(gt.lon_deg[i]), float(gt.heading_deg[i]), 5.0, 5.0)
            result = gsvloc.localize_frame(dataset.frame_image(i), panoramas, dataset.camera, prior,
                                           {"method": "bundle"})
            if result.ok:
                truth = dataset.enu_origin.to_enu(gt.lat_deg[i], gt.lon_deg[i], gt.alt_m[i])
                estimate = dataset.enu_origin.to_enu(result.lat_deg, result.lon_deg, result.alt_m)
                errors.append(float(np.linalg.norm(estimate[:2] - truth[:2])))
            print(f"[smoke]      frame {i}: {result}", flush=True)
        check("localize_frame (Ceres local bundle)", len(errors) >= 2 and max(errors) < 1.0,
              f"{len(errors)} of 3 frames ok, errors {[round(e, 3) for e in errors]} m")

    libs = mapped_libraries()
    print("[smoke] system libraries mapped: " + ", ".join(Path(p).name for p in libs), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--native-only", action="store_true", help="load gsvloc._core alone (no NumPy)")
    parser.add_argument("--build", default="portable", choices=("portable", "system"),
                        help="the build kind gsvloc.build_info() must report (default: portable, the wheel's)")
    args = parser.parse_args()
    native_only(args.build) if args.native_only else full(args.build)


if __name__ == "__main__":
    main()
