"""The Rauch-Tung-Striebel smoother over the EKF's recorded epochs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gsvloc.fusion import InsEkf, InsOptions
from gsvloc.fusion.smoother import RtsSmoother
from gsvloc.fusion.state import DIM, POSITION
from gsvloc.fusion.update import chi2_quantile

pytestmark = [pytest.mark.unit]

RATE_HZ = 50.0
SPEED_M_S = 5.0
PANO_SPACING_M = 10.0
PANO_SIGMA_M = 0.5  # the panoramas' metadata 1-sigma per axis
NOISE_M = 0.2  # the rest of a fix's error, per axis
J = np.diag([0.5, 0.5, 0.5])  # each of a fix's two panoramas moves it by half its metadata error
G = 9.80665


def drive(rng, *, duration_s=20.0, max_panorama_states=30):
    """A filter driven east at 5 m/s by a noisy IMU, with a street-view fix every second through the two
    nearest panoramas; a mark at every 0.1 s. Returns (ekf, smoother, marks, truths, offsets)."""
    options = InsOptions(max_panorama_states=max_panorama_states)
    velocity = np.array([SPEED_M_S, 0.0, 0.0])
    ekf = InsEkf.start(0.0, rng.normal(0.0, options.init_position_sigma_m, 3), velocity, 90.0, options=options)
    smoother = RtsSmoother().attach(ekf)
    sigma_gyro = options.gyro_noise_rad_s_sqrt_hz * math.sqrt(RATE_HZ)
    sigma_accel = options.accel_noise_m_s2_sqrt_hz * math.sqrt(RATE_HZ)

    def sample():
        return rng.normal(0.0, sigma_gyro, 3), np.array([0.0, 0.0, -G]) + rng.normal(0.0, sigma_accel, 3)

    offsets: dict[str, np.ndarray] = {}
    marks, truths = [], []
    previous = sample()
    steps = int(round(duration_s * RATE_HZ))
    for k in range(1, steps + 1):
        t = k / RATE_HZ
        current = sample()
        ekf.predict(t, previous[0], current[0], previous[1], current[1])
        previous = current
        truth = velocity * t
        if k % int(RATE_HZ) == 0:  # a fix through the two panoramas around the vehicle
            first = int(truth[0] // PANO_SPACING_M)
            ids = (f"p{first}", f"p{first + 1}")
            for p in ids:
                offsets.setdefault(p, rng.normal(0.0, PANO_SIGMA_M, 2))
            z = truth + sum(J[:, :2] @ offsets[p] for p in ids) + rng.normal(0.0, NOISE_M, 3)
            cov = 2 * PANO_SIGMA_M ** 2 * J @ J.T + np.eye(3) * NOISE_M ** 2
            ekf.update_streetview(z, np.eye(3), cov, np.eye(3), np.zeros(3), use_altitude=False,
                                  panoramas=tuple((p, J) for p in ids), pano_sigma_m=PANO_SIGMA_M)
        if k % int(RATE_HZ / 10) == 0:
            marks.append(smoother.mark(ekf))
            truths.append(truth)
    return ekf, smoother, marks, np.array(truths), offsets


def test_the_last_epoch_is_the_filters_and_every_epoch_is_at_least_as_certain():
    rng = np.random.default_rng(0)
    ekf, smoother, marks, _, _ = drive(rng)
    states = smoother.smooth()
    assert len(states) == len(smoother.epochs) and marks[-1] == len(states) - 1
    end = states[-1]
    assert np.array_equal(end.state.position_m, ekf.position_m) and np.array_equal(end.covariance, ekf.covariance)
    for state, epoch in zip(states, smoother.epochs):
        assert state.covariance.shape == epoch.covariance.shape
        assert np.allclose(state.covariance, state.covariance.T)
        # Smoothing adds information: P_f - P_s is positive semi-definite.
        assert np.linalg.eigvalsh(epoch.covariance - state.covariance).min() > -1e-9


def test_the_recorded_prediction_is_the_filters(monkeypatch):
    """F P_f F^T + Q, recomputed from the compact record, is the covariance the filter updated from."""
    seen = {}
    updating = RtsSmoother.updating

    def spy(self, ekf):
        if self._predicted is None:
            seen[len(self.epochs)] = ekf.covariance.copy()
        updating(self, ekf)

    monkeypatch.setattr(RtsSmoother, "updating", spy)
    rng = np.random.default_rng(4)
    _, smoother, _, _, _ = drive(rng, duration_s=8.0, max_panorama_states=3)  # offsets added and dropped
    sizes = {e.covariance.shape[0] for e in smoother.epochs}
    assert len(seen) == 8 and len(sizes) >= 2  # a fix a second
    for k, p_p in seen.items():
        before, epoch = smoother.epochs[k - 1], smoother.epochs[k]
        assert np.allclose(epoch.transition.predicted_covariance(before.covariance), p_p, rtol=1e-9, atol=1e-12)


def test_a_random_constant_is_smoothed_to_its_final_estimate_at_every_epoch():
    """A panorama's offset does not change: given every fix, its estimate is the same at every epoch."""
    rng = np.random.default_rng(1)
    ekf, smoother, _, _, _ = drive(rng)
    states = smoother.smooth()
    for p in ekf.panorama_ids:
        final, final_cov = ekf.panorama_offset(p)
        for state in states:
            if p in state.panorama_ids:
                i = state.panorama_ids.index(p)
                assert np.allclose(state.state.panorama_offsets_m[i], final, atol=2e-3), p
                block = slice(DIM + 2 * i, DIM + 2 * i + 2)
                assert np.allclose(state.covariance[block, block], final_cov, atol=2e-4), p


@pytest.mark.parametrize("max_panorama_states", [30, 3])
def test_smoothed_positions_are_better_and_consistent(max_panorama_states):
    """Over 24 drives the smoothed track is closer to the truth than the filter's, and its NEES is chi-square."""
    rng = np.random.default_rng(2)
    filtered_sq, smoothed_sq, nees = [], [], []
    for _ in range(24):
        ekf, smoother, marks, truths, _ = drive(rng, max_panorama_states=max_panorama_states)
        states = smoother.smooth()
        for k, truth in zip(marks, truths):
            if truth[0] < 10.0:  # before the first fixes the start's sigma dominates both
                continue
            filtered = smoother.epochs[k].filtered.position_m[:2] - truth[:2]
            s = states[k]
            e = s.state.position_m[:2] - truth[:2]
            filtered_sq.append(filtered @ filtered)
            smoothed_sq.append(e @ e)
            nees.append(e @ np.linalg.solve(s.covariance[POSITION, POSITION][:2, :2], e))
    filtered_rms, smoothed_rms = math.sqrt(np.mean(filtered_sq)), math.sqrt(np.mean(smoothed_sq))
    print(f"horizontal RMS: filtered {filtered_rms:.3f} m, smoothed {smoothed_rms:.3f} m; smoothed NEES "
          f"{np.mean(nees):.2f}")
    assert smoothed_rms < 0.85 * filtered_rms
    assert 1.4 < float(np.mean(nees)) < 2.6
    assert float(np.mean(np.array(nees) <= chi2_quantile(0.95, 2))) > 0.88


def test_an_epoch_that_is_not_finite_ends_the_interval():
    rng = np.random.default_rng(3)
    ekf, smoother, marks, _, _ = drive(rng, duration_s=3.0)
    ekf.covariance = np.full_like(ekf.covariance, np.nan)  # as a diverged filter's
    ekf.update_position(ekf.position_m, np.eye(3))  # refused: nothing is recorded
    ekf.predict(ekf.t_s + 0.01, np.zeros(3), np.zeros(3), [0, 0, -G], [0, 0, -G])
    last = smoother.mark(ekf)
    assert last == marks[-1] + 1
    states = smoother.smooth()
    assert len(states) == last and all(np.all(np.isfinite(s.covariance)) for s in states)
    with pytest.raises(ValueError, match="already records"):
        smoother.attach(ekf)
