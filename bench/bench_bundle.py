"""Local bundle adjustment: Ceres' linear solvers, and Ceres against SciPy least_squares.

Problems of the simulator's size: 4 panoramas and 100, 200 and 400 tracks on the synthetic
street of gsvloc.baseline.synthetic_bundle (0.5 m / 1 deg metadata errors, 15 % outlier
pixels, fixed seed). Every solver gets the same problem, the same initial values
(LocalBundle.initialize) and the same options: a pano prior (1 m, 1 deg) so that the optimum
is unique, no covariance, and --num-stages Tukey stages (3 by default; see (c)). Three
tables, one run:

  (a) Ceres with each linear solver: dense_schur, sparse_schur, iterative_schur, dense_qr.
  (b) Ceres (dense_schur) against scipy.optimize.least_squares on the same objective
      (gsvloc.baseline.solve_local_bundle_scipy: trf with the box bounds, finite differences)
      with jac_sparsity (grouped differences, LSMR steps) and without (dense differences,
      SVD steps).
  (c) One Tukey stage (num_stages=1) from the same start: the final costs of Ceres and of
      least_squares with jac_sparsity, and the panoramas Ceres keeps. With one stage a
      panorama whose metadata puts all its bearings beyond Tukey's c from the start can be
      dropped whole, and the two solvers then end in different minima: this is why (a) and
      (b) default to three stages, where they agree.

Each row gives the median wall time of its runs (the whole solve call), the iterations (Ceres)
or Jacobian evaluations (SciPy), the residual evaluations (SciPy, finite differences
included) and the final cost in Ceres' definition (1/2 sum rho + priors); (b) adds the cost's
relative difference from Ceres and the time ratio to Ceres. A time ratio means something only
where the costs agree (|rel. cost| <= 1e-4); other rows are marked "differs".

BLAS runs single-threaded (OPENBLAS_NUM_THREADS and OMP_NUM_THREADS default to 1 here) as
Ceres does (num_threads = 1): on small machines OpenBLAS' threads make the dense SVD of
least_squares many times slower, not faster.

Usage: python bench/bench_bundle.py [--tracks 100 200 400] [--repeats N] [--scipy-repeats N]
                                    [--num-stages K] [--seed S] [--no-dense]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before NumPy loads its BLAS

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402

import gsvloc  # noqa: E402
from gsvloc import _core  # noqa: E402
from gsvloc import baseline  # noqa: E402

LINEAR_SOLVERS = ("dense_schur", "sparse_schur", "iterative_schur", "dense_qr")
OPTIONS = dict(pano_position_sigma_m=1.0, pano_heading_sigma_deg=1.0, compute_covariance=False)
SAME_COST_REL = 1e-4


def time_ceres(bundle, init, options, repeats: int):
    """Median ms of LocalBundle.solve over ``repeats`` runs (after one warm-up) and the last result."""
    def solve():
        return bundle.solve(init.enu_from_cam, init.center_enu, init.points_enu, init.valid, options)

    result = solve()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        again = solve()
        times.append((time.perf_counter() - start) * 1e3)
        assert again.final_cost == result.final_cost, "the Ceres solve is deterministic"
    return statistics.median(times), result


def time_scipy(problem, init, options, repeats: int, jac_sparsity: bool):
    """Median ms of solve_local_bundle_scipy over ``repeats`` runs and the last result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = baseline.solve_local_bundle_scipy(problem, init.enu_from_cam, init.center_enu, init.points_enu,
                                                   init.valid, options, jac_sparsity=jac_sparsity)
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times), result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", type=int, nargs="+", default=[100, 200, 400], help="problem sizes")
    parser.add_argument("--repeats", type=int, default=21, help="timed runs per Ceres row (default 21)")
    parser.add_argument("--scipy-repeats", type=int, default=3, help="timed runs per SciPy row (default 3)")
    parser.add_argument("--num-stages", type=int, default=3, help="Tukey stages in (a) and (b) (default 3)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-dense", action="store_true", help="skip least_squares without jac_sparsity")
    args = parser.parse_args()
    if min(args.tracks) < 1 or args.repeats < 1 or args.scipy_repeats < 1 or not 1 <= args.num_stages <= 10:
        parser.error("--tracks, --repeats and --scipy-repeats must be positive, --num-stages in [1, 10]")
    staged = dict(OPTIONS, num_stages=args.num_stages)

    rows_a, rows_b, rows_c, sizes = [], [], [], []
    for num_tracks in args.tracks:
        synthetic = baseline.synthetic_bundle(num_tracks, seed=args.seed)
        problem = synthetic.problem
        bundle = problem.local_bundle()
        init = bundle.initialize()
        if init.status != "ok":
            print(f"{num_tracks} tracks: initialize() failed ({init.status}); skipped")
            continue
        ceres = {}
        for solver in LINEAR_SOLVERS:
            options = _core.BundleOptions(linear_solver=solver, **staged)
            ms, result = time_ceres(bundle, init, options, args.repeats)
            ceres[solver] = (ms, result)
            rows_a.append((num_tracks, solver, ms, result.iterations, result.final_cost, result.status))
        ref_ms, ref = ceres["dense_schur"]
        used = int(ref.used.sum())
        observations = int(np.isin(problem.obs_track, np.flatnonzero(ref.used)).sum())
        sizes.append(f"{num_tracks} tracks: {used} used, {observations} panorama observations, "
                     f"{6 + 24 + 3 * used} parameters, {2 * used + 2 * observations + 24 + 2} residuals")
        rows_b.append((num_tracks, "Ceres dense_schur", ref_ms, f"{ref.iterations}", "", ref.final_cost, 0.0, 1.0))
        variants = [("least_squares, jac_sparsity", True)]
        if not args.no_dense:
            variants.append(("least_squares, dense", False))
        for name, sparse in variants:
            options = _core.BundleOptions(**staged)
            ms, result = time_scipy(problem, init, options, args.scipy_repeats, sparse)
            rel = (result.cost - ref.final_cost) / ref.final_cost
            rows_b.append((num_tracks, name, ms, f"{result.njev}", f"{result.nfev}", result.cost, rel, ms / ref_ms))
        one = _core.BundleOptions(**dict(OPTIONS, num_stages=1))
        ceres_one = bundle.solve(init.enu_from_cam, init.center_enu, init.points_enu, init.valid, one)
        scipy_one = baseline.solve_local_bundle_scipy(problem, init.enu_from_cam, init.center_enu, init.points_enu,
                                                      init.valid, one)
        observed = np.bincount(problem.obs_pano[ceres_one.used[problem.obs_track]], minlength=problem.num_panoramas)
        rows_c.append((num_tracks, ceres_one.final_cost, scipy_one.cost,
                       (scipy_one.cost - ceres_one.final_cost) / ceres_one.final_cost,
                       float(np.linalg.norm(scipy_one.center_enu - ceres_one.center_enu)),
                       ", ".join(f"{i}/{n}" for i, n in zip(ceres_one.pano_inliers, observed))))

    info = gsvloc.build_info()
    print(f"\nlocal bundle, synthetic street (seed {args.seed}), 4 panoramas, num_stages={args.num_stages} in (a) and "
          f"(b), pano prior 1 m / 1 deg; "
          f"Ceres {info['ceres']} num_threads=1, SciPy {scipy.__version__}, "
          f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}, {os.cpu_count()} cpus; "
          f"Ceres {args.repeats} runs, SciPy {args.scipy_repeats} runs per row")
    for line in sizes:
        print(f"  {line}")
    print("\n(a) Ceres linear solvers\n")
    print("| tracks | linear solver | median ms | iterations | final cost | status |")
    print("|---:|---|---:|---:|---:|---|")
    for tracks, solver, ms, iterations, cost, status in rows_a:
        print(f"| {tracks} | {solver} | {ms:.2f} | {iterations} | {cost:.6f} | {status} |")
    print("\n(b) Ceres against SciPy least_squares, same objective, same start\n")
    print("| tracks | solver | median ms | iterations / Jacobians | residual evals | final cost | rel. cost vs Ceres "
          "| time / Ceres |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    for tracks, name, ms, iterations, nfev, cost, rel, ratio in rows_b:
        same = abs(rel) <= SAME_COST_REL
        ratio_text = f"{ratio:.0f}x" if same and ratio >= 10 else f"{ratio:.1f}x" if same else f"{ratio:.0f}x (differs)"
        print(f"| {tracks} | {name} | {ms:.1f} | {iterations} | {nfev} | {cost:.6f} | {rel:+.1e} | {ratio_text} |")
    print("\n(c) One Tukey stage from the same start\n")
    print("| tracks | Ceres final cost | least_squares final cost | rel. cost vs Ceres | centre difference m "
          "| Ceres inlier / observed bearings per panorama |")
    print("|---:|---:|---:|---:|---:|---|")
    for tracks, ceres_cost, scipy_cost, rel, dc, kept in rows_c:
        print(f"| {tracks} | {ceres_cost:.6f} | {scipy_cost:.6f} | {rel:+.1e} | {dc:.3f} | {kept} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
