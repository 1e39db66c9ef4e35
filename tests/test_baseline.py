"""The Ceres local bundle against the same objective in SciPy least_squares (gsvloc.baseline).

Both solvers start from LocalBundle.initialize's values on a fixed-seed synthetic street and
solve one Tukey stage; where the optimum is unique they must reach the same one. Tukey's c is 8
here: the metadata's 1 deg heading errors are 5 bearing sigmas, so with c = 3 whole panoramas
start beyond Tukey's support and each solver keeps or drops them along its own path (two
different local minima of one objective; bench/bench_bundle.py, table (c)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gsvloc import _core
from gsvloc import baseline as bl

pytestmark = [pytest.mark.bindings]

TUKEY = {"tukey_c": 8.0}
PRIOR = {"pano_position_sigma_m": 1.0, "pano_heading_sigma_deg": 1.0, **TUKEY}


def rotation_angle_rad(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(np.clip((np.trace(a.T @ b) - 1.0) / 2.0, -1.0, 1.0))


def bounds6(options: _core.BundleOptions) -> np.ndarray:
    return np.r_[[math.radians(options.rotation_bound_deg)] * 3, [options.position_bound_m] * 3]


@pytest.fixture(scope="module")
def street():
    """120 tracks, 4 panoramas with 0.5 m / 1 deg metadata errors, 15 % outlier pixels."""
    synthetic = bl.synthetic_bundle(120, seed=0)
    bundle = synthetic.problem.local_bundle()
    init = bundle.initialize()
    assert init.status == "ok"
    return synthetic, bundle, init


@pytest.fixture(scope="module")
def accurate_street():
    """The same street with 5 cm / 0.05 deg metadata errors (where fixed panoramas make sense)."""
    synthetic = bl.synthetic_bundle(120, seed=0, pano_position_noise_m=0.05, pano_heading_noise_deg=0.05)
    bundle = synthetic.problem.local_bundle()
    init = bundle.initialize()
    assert init.status == "ok"
    return synthetic, bundle, init


def solve_both(case, options, **scipy_kwargs):
    synthetic, bundle, init = case
    options = _core.BundleOptions(compute_covariance=False, **options)
    ceres = bundle.solve(init.enu_from_cam, init.center_enu, init.points_enu, init.valid, options)
    assert ceres.status == "ok"
    scipy = bl.solve_local_bundle_scipy(synthetic.problem, init.enu_from_cam, init.center_enu, init.points_enu,
                                        init.valid, options, **scipy_kwargs)
    assert scipy.status in (1, 2, 3, 4), scipy.message  # converged, not stopped at max_nfev
    np.testing.assert_array_equal(scipy.used, ceres.used)
    return options, ceres, scipy


def assert_same_optimum(ceres, scipy):
    assert scipy.cost == pytest.approx(ceres.final_cost, rel=1e-4)
    assert np.linalg.norm(scipy.center_enu - ceres.center_enu) < 0.01
    assert rotation_angle_rad(scipy.enu_from_cam, ceres.enu_from_cam) < 1e-4
    np.testing.assert_allclose(scipy.pano_deltas, ceres.pano_deltas, atol=1e-3)


@pytest.mark.parametrize("cauchy", [0.0, 1.0])
def test_objective_is_the_ceres_objective(street, cauchy):
    """The Python cost at Ceres' initial and final values is Ceres' initial_cost and final_cost
    (the panorama position prior Gaussian, and under a Cauchy loss)."""
    synthetic, _, init = street
    options, ceres, _ = solve_both(street, dict(PRIOR, pano_position_cauchy_sigmas=cauchy))
    at_start = bl.local_bundle_cost(synthetic.problem, init.enu_from_cam, init.center_enu, np.zeros((4, 6)),
                                    init.points_enu, ceres.used, options)
    at_end = bl.local_bundle_cost(synthetic.problem, ceres.enu_from_cam, ceres.center_enu, ceres.pano_deltas,
                                  ceres.points_enu, ceres.used, options)
    assert at_start == pytest.approx(ceres.initial_cost, rel=1e-9)
    assert at_end == pytest.approx(ceres.final_cost, rel=1e-9)
    assert ceres.final_cost < 0.1 * ceres.initial_cost  # the solve did something


@pytest.mark.parametrize("num_stages, cauchy", [(1, 0.0), (3, 0.0), (1, 1.0)])
def test_same_optimum_with_a_pano_prior(street, num_stages, cauchy):
    synthetic, _, _ = street
    _, ceres, scipy = solve_both(street, dict(PRIOR, num_stages=num_stages, pano_position_cauchy_sigmas=cauchy))
    assert_same_optimum(ceres, scipy)
    assert np.linalg.norm(ceres.center_enu - synthetic.center_enu) < 0.5


def test_same_optimum_with_fixed_panoramas(accurate_street):
    synthetic, _, _ = accurate_street
    _, ceres, scipy = solve_both(accurate_street, dict(TUKEY, fix_panoramas=True))
    assert_same_optimum(ceres, scipy)
    assert not ceres.pano_deltas.any() and not scipy.pano_deltas.any()
    assert np.linalg.norm(ceres.center_enu - synthetic.center_enu) < 0.1


def test_dense_finite_differences_reach_the_same_optimum():
    synthetic = bl.synthetic_bundle(40, seed=0)
    bundle = synthetic.problem.local_bundle()
    init = bundle.initialize()
    options, ceres, dense = solve_both((synthetic, bundle, init), PRIOR, jac_sparsity=False)
    assert_same_optimum(ceres, dense)
    sparse = bl.solve_local_bundle_scipy(synthetic.problem, init.enu_from_cam, init.center_enu, init.points_enu,
                                         init.valid, options)
    assert sparse.cost == pytest.approx(dense.cost, rel=1e-6)
    assert sparse.nfev < dense.nfev  # grouped finite differences need far fewer evaluations


# Metadata errors reach 1.0 m; 0.2 m bounds must bind.
BOUND = dict(PRIOR, position_bound_m=0.2)


def test_bounds_hold_and_bind(street):
    options, ceres, scipy = solve_both(street, BOUND)
    bound = bounds6(options)
    for deltas in (ceres.pano_deltas, scipy.pano_deltas):
        assert np.all(np.abs(deltas) <= bound + 1e-9)
        assert np.any(np.abs(deltas[:, 3:]) > options.position_bound_m - 1e-6)  # a bound is active
    # Same function, same box, same start: the same constrained minimum (Ceres' projected LM
    # alone stalls on an active bound; SolveLocalBundle finishes on the bound's face).
    assert_same_optimum(ceres, scipy)


def test_bad_inputs_raise(street):
    synthetic, _, init = street
    problem = synthetic.problem
    args = (init.enu_from_cam, init.center_enu, init.points_enu, init.valid)
    solve = bl.solve_local_bundle_scipy
    with pytest.raises(ValueError, match=r"solve_local_bundle_scipy: points_enu must be \(120, 3\)"):
        solve(problem, init.enu_from_cam, init.center_enu, init.points_enu[:5], init.valid)
    with pytest.raises(ValueError, match="valid must be a .120,. bool array"):
        solve(problem, *args[:3], init.valid.astype(int))
    with pytest.raises(ValueError, match="enu_from_cam must be a rotation matrix"):
        solve(problem, 2.0 * init.enu_from_cam, *args[1:])
    with pytest.raises(ValueError, match="center_enu is not finite"):
        solve(problem, init.enu_from_cam, np.full(3, np.nan), *args[2:])
    with pytest.raises(ValueError, match="no track is usable"):
        solve(problem, *args[:3], np.zeros(120, dtype=bool))
    with pytest.raises(ValueError, match="tukey_c"):
        solve(problem, *args, {"tukey_c": -1.0})
    with pytest.raises(TypeError, match="tukey_cc"):
        solve(problem, *args, {"tukey_cc": 3.0})
    with pytest.raises(ValueError, match="problem must be a gsvloc.baseline.BundleProblem"):
        solve(problem.local_bundle(), *args)
    fields = dict(camera=problem.camera, pano_centers_enu=problem.pano_centers_enu,
                  enu_from_pano=problem.enu_from_pano, pixels=problem.pixels, obs_track=problem.obs_track,
                  obs_pano=problem.obs_pano, obs_bearings=problem.obs_bearings,
                  prior_center_enu=problem.prior_center_enu)
    with pytest.raises(ValueError, match=r"obs_bearings\[0\] is not a unit vector"):
        bl.BundleProblem(**dict(fields, obs_bearings=2.0 * problem.obs_bearings))
    with pytest.raises(ValueError, match=r"obs_pano\[0\] = 4 is out of range \[0, 4\)"):
        bl.BundleProblem(**dict(fields, obs_pano=np.full_like(problem.obs_pano, 4)))
    with pytest.raises(ValueError, match=r"enu_from_pano\[1\] must be a rotation matrix"):
        bl.BundleProblem(**dict(fields, enu_from_pano=problem.enu_from_pano * [[[1.0]], [[1.1]], [[1.0]], [[1.0]]]))
    with pytest.raises(ValueError, match="names panorama 0 twice"):
        bl.BundleProblem(**dict(fields, obs_track=np.zeros_like(problem.obs_track),
                                obs_pano=np.zeros_like(problem.obs_pano)))
