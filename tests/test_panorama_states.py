"""Street-view fixes that share panoramas: the panoramas' metadata errors as states of the EKF."""

from __future__ import annotations

import numpy as np
import pytest

from gsvloc.fusion import HeadingSearch, InsEkf, InsOptions
from gsvloc.fusion.state import DIM

pytestmark = [pytest.mark.unit]

SIGMA_M = 1.0  # the panoramas' metadata 1-sigma per axis
NOISE_M = 0.15  # the rest of a fix's error, per axis
# d centre / d metadata of two panoramas that hold a fix between them.
J = (np.diag([0.6, 0.5, 0.5]), np.diag([0.4, 0.5, 0.5]))


def at_rest(**options) -> InsEkf:
    return InsEkf.start(0.0, np.zeros(3), np.zeros(3), 0.0, options=InsOptions(**options))


def covariance_of_fix(j_list) -> np.ndarray:
    """The covariance a bundle reports for such a fix: its panoramas' part and its own."""
    return sum(SIGMA_M ** 2 * j @ j.T for j in j_list) + np.eye(3) * NOISE_M ** 2


def fix(ekf, truth, offsets, rng, ids=("a", "b"), **kwargs):
    """A street-view fix at ``truth`` through panoramas ``ids`` whose metadata are ``offsets`` (east, north) off."""
    js = [J[k % 2] for k in range(len(ids))]
    z = truth + sum(j[:, :2] @ b for j, b in zip(js, offsets)) + rng.normal(0.0, NOISE_M, 3)
    return ekf.update_streetview(z, np.eye(3), covariance_of_fix(js), np.eye(3), np.zeros(3), use_altitude=False,
                                 panoramas=tuple(zip(ids, js)), pano_sigma_m=SIGMA_M, **kwargs)


@pytest.mark.parametrize("states", [30, 0])
def test_fixes_through_the_same_panoramas_do_not_average_their_metadata_error_away(states):
    """Twenty fixes at a standstill through the same two panoramas are worth one panorama pair, not twenty."""
    rng = np.random.default_rng(0)
    nees, nis = [], []
    for _ in range(200):
        ekf = at_rest(max_panorama_states=states)
        offsets = rng.normal(0.0, SIGMA_M, (2, 2))
        for _ in range(20):
            nis.append(fix(ekf, np.zeros(3), offsets, rng).nis)
        e = ekf.position_m[:2]
        nees.append(e @ np.linalg.solve(ekf.covariance[3:5, 3:5], e))
    mean = float(np.mean(nees))
    if states:
        assert ekf.covariance.shape == (DIM + 4, DIM + 4) and ekf.panorama_ids == ["a", "b"]
        assert 1.6 < mean < 2.5, mean  # chi-square with 2 dof: consistent
        assert 1.8 < float(np.mean(nis)) < 2.2  # and so are the innovations
        sigma = np.sqrt(np.diag(ekf.covariance[3:5, 3:5]))
        assert np.all(sigma > 0.6 * SIGMA_M)  # the metadata's part stays
    else:
        assert ekf.covariance.shape == (DIM, DIM) and not ekf.panorama_ids
        assert mean > 8.0, mean  # independent fixes: overconfident by about the number of fixes
        assert float(np.mean(nis)) < 0.5  # the repeats agree with each other far better than their covariance says


def test_an_independent_position_makes_the_offsets_observable():
    """Where the position is known otherwise (a precise fix), the fixes' residuals estimate their panoramas' offsets."""
    rng = np.random.default_rng(1)
    errors, sigmas = [], []
    for _ in range(100):
        ekf = at_rest()
        offsets = rng.normal(0.0, SIGMA_M, (2, 2))
        ekf.update_position(np.zeros(2), np.eye(2) * 0.02 ** 2, kind="survey")
        for _ in range(10):
            fix(ekf, np.zeros(3), offsets, rng)
        # The pair's combined offset, J_a b_a + J_b b_b, is what the fixes see.
        estimate = sum(j[:2, :2] @ ekf.panorama_offset(p)[0] for p, j in zip("ab", J))
        truth = sum(j[:2, :2] @ b for j, b in zip(J, offsets))
        errors.append(estimate - truth)
        sigmas.append(np.linalg.norm(truth))
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert rms < 0.1 * float(np.sqrt(np.mean(np.square(sigmas)))), rms


def test_the_oldest_panoramas_leave_the_state_beyond_its_limit_and_a_rejected_fix_adds_none():
    rng = np.random.default_rng(2)
    ekf = at_rest(max_panorama_states=3)
    for k in range(5):
        ekf.t_s = float(k)
        fix(ekf, np.zeros(3), np.zeros((2, 2)), rng, ids=(f"p{k}", f"p{k + 1}"))
    assert ekf.panorama_ids == ["p3", "p4", "p5"]
    assert ekf.covariance.shape == (DIM + 6, DIM + 6) and ekf.panorama_offsets_m.shape == (3, 2)
    assert np.allclose(ekf.covariance, ekf.covariance.T)
    # A fix 50 m off is gated out: its panoramas are not kept.
    report = fix(ekf, np.array([50.0, 0.0, 0.0]), np.zeros((2, 2)), rng, ids=("far1", "far2"))
    assert not report.accepted and ekf.panorama_ids == ["p3", "p4", "p5"]
    # And bad input is refused with a reason.
    cases = [((("q", J[0]),), float("nan"), "pano_sigma_m"),
             ((("q", np.eye(2)),), SIGMA_M, r"finite \(3, 3\)"),
             ((("q", np.full((3, 3), np.nan)),), SIGMA_M, r"finite \(3, 3\)"),
             ((("q", J[0]), ("q", J[1])), SIGMA_M, "twice")]
    for panoramas, sigma, match in cases:
        with pytest.raises(ValueError, match=match):
            ekf.update_streetview(np.zeros(3), np.eye(3), np.eye(3), np.eye(3), np.zeros(3), use_altitude=False,
                                  panoramas=panoramas, pano_sigma_m=sigma)
    assert ekf.panorama_ids == ["p3", "p4", "p5"]


def test_the_heading_search_takes_its_fixes_as_independent():
    """The bank propagates its filters' covariances together: they hold no panorama offsets until it collapses."""
    rng = np.random.default_rng(3)
    bank = HeadingSearch.start(InsEkf.start(0.0, np.zeros(3), np.zeros(3), 0.0,
                                            options=InsOptions(init_heading_sigma_deg=10.0)))
    fix(bank, np.zeros(3), np.zeros((2, 2)), rng)
    assert all(h.covariance.shape == (DIM, DIM) and not h.panorama_ids for h in bank.hypotheses)


@pytest.mark.parametrize("solver_sigma", [None, 2.0 * SIGMA_M])
def test_a_solver_prior_wider_than_the_metadata_error_is_taken_out_of_the_noise(solver_sigma):
    """The bundle's covariance holds J s^2 J^T of its own prior on the panoramas (s = 1 m, wider than the
    metadata's error): the filter takes that out, not its own prior's part, and is consistent."""
    rng = np.random.default_rng(5)
    s = 2.0 * SIGMA_M  # the solver's prior; the metadata errs by SIGMA_M
    nees, nis = [], []
    for _ in range(200):
        ekf = at_rest()
        offsets = rng.normal(0.0, SIGMA_M, (2, 2))
        for _ in range(20):
            z = sum(j[:, :2] @ b for j, b in zip(J, offsets)) + rng.normal(0.0, NOISE_M, 3)
            cov = sum(s ** 2 * j @ j.T for j in J) + np.eye(3) * NOISE_M ** 2
            nis.append(ekf.update_streetview(z, np.eye(3), cov, np.eye(3), np.zeros(3), use_altitude=False,
                                             panoramas=tuple(zip("ab", J)), pano_sigma_m=SIGMA_M,
                                             fix_pano_sigma_m=solver_sigma).nis)
        e = ekf.position_m[:2]
        nees.append(e @ np.linalg.solve(ekf.covariance[3:5, 3:5], e))
    print(f"solver sigma {solver_sigma}: NIS {np.mean(nis):.2f}, NEES {np.mean(nees):.2f} (2 dof)")
    if solver_sigma is None:  # the solver's part left in the noise: the innovations are far inside it
        assert float(np.mean(nis)) < 0.5
    else:
        assert 1.8 < float(np.mean(nis)) < 2.2 and 1.6 < float(np.mean(nees)) < 2.5
    with pytest.raises(ValueError, match="fix_pano_sigma_m"):
        ekf.update_streetview(np.zeros(3), np.eye(3), np.eye(3), np.eye(3), np.zeros(3), use_altitude=False,
                              panoramas=(("a", J[0]),), pano_sigma_m=SIGMA_M, fix_pano_sigma_m=float("nan"))
