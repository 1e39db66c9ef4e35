"""The strapdown INS / error-state EKF: mechanisation, gating, covariance hygiene, real comma2k19 drive."""

from __future__ import annotations

import math

import numpy as np
import pytest

import gsvloc
from gsvloc import fusion
from gsvloc.fusion import heading_search
from gsvloc.fusion.state import (ACCEL_BIAS, ATTITUDE, ATTITUDE_UP, GYRO_BIAS, POSITION, VELOCITY, VO_SCALE,
                                 heading_sigma_deg)
from gsvloc.geometry import exp_so3, heading_deg_of

from conftest import SHARED_DATA, shared_file

pytestmark = [pytest.mark.unit, pytest.mark.realdata]


@pytest.fixture(scope="module")
def segment():
    shared_file(SHARED_DATA / "comma2k19" / "segment" / "global_pose" / "frame_times")
    return gsvloc.read_comma2k19(SHARED_DATA / "comma2k19" / "segment")


def horizontal_rmse(segment, t_s, enu) -> float:
    ref = segment.reference
    ref_enu = segment.frame.to_enu(ref.lat_deg, ref.lon_deg, ref.alt_m)
    ok = (t_s >= ref.t_s[0]) & (t_s <= ref.t_s[-1])
    r = np.stack([np.interp(t_s[ok], ref.t_s, ref_enu[:, i]) for i in range(2)], axis=-1)
    return float(np.sqrt(np.mean(np.sum((enu[ok, :2] - r) ** 2, axis=1))))


def gnss_rmse(segment, gps) -> float:
    return horizontal_rmse(segment, gps.t_s, segment.frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m))


def test_imu_speed_and_phone_gnss_beat_phone_gnss_alone(segment):
    gps = segment.gnss_qcom
    track = fusion.fuse_imu_gnss(segment.imu, gps, segment.frame, course=segment.gnss_qcom_course, speed=segment.speed)
    fused = horizontal_rmse(segment, track.t_s, track.position_m)
    alone = gnss_rmse(segment, gps)
    assert alone == pytest.approx(3.98, abs=0.05)
    assert fused < 0.8 * alone, (fused, alone)


def test_imu_and_ublox_are_not_worse_than_ublox_alone(segment):
    gps = segment.gnss_ublox
    alone = gnss_rmse(segment, gps)
    assert alone == pytest.approx(1.47, abs=0.02)  # the figure, fixes at their logged times
    for speed in (None, segment.speed):
        track = fusion.fuse_imu_gnss(segment.imu, gps, segment.frame, course=segment.gnss_ublox_course, speed=speed,
                                     gps_latency_s=segment.gnss_ublox_latency_s)
        fused = horizontal_rmse(segment, track.t_s, track.position_m)
        assert fused <= alone, (fused, alone)
        assert not track.rejected("gps")


def test_gnss_outage_error_stays_bounded(segment):
    gps = segment.gnss_ublox
    t0 = float(gps.t_s[0]) + 25.0
    track = fusion.fuse_imu_gnss(segment.imu, gps, segment.frame, course=segment.gnss_ublox_course,
                                 speed=segment.speed, gps_outage_s=(t0, t0 + 10.0))
    ref = segment.reference
    ref_enu = segment.frame.to_enu(ref.lat_deg, ref.lon_deg, ref.alt_m)
    inside = (track.t_s >= t0) & (track.t_s <= t0 + 10.0)
    r = np.stack([np.interp(track.t_s[inside], ref.t_s, ref_enu[:, i]) for i in range(2)], axis=-1)
    err = np.linalg.norm(track.position_m[inside, :2] - r, axis=1)
    assert err.max() < 15.0, err.max()  # 10 s at ~30 m/s on speed and IMU alone
    # The filter knows it is uncertain: its sigma grows through the outage.
    assert track.position_sigma_m[inside][-1, 0] > 2 * track.position_sigma_m[inside][0, 0]


def stationary_imu(seconds: float, rate_hz: float = 100.0):
    t = np.arange(0.0, seconds, 1.0 / rate_hz)
    accel = np.tile([0.0, 0.0, -fusion.GRAVITY_M_S2], (len(t), 1))
    return gsvloc.types.ImuSamples(t, accel, np.zeros((len(t), 3)))


def test_mechanisation_at_rest_stays_put_and_level():
    imu = stationary_imu(10.0)
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3), 30.0, imu.accel_m_s2[:100])
    for k in range(1, len(imu.t_s)):
        ekf.predict(imu.t_s[k], imu.gyro_rad_s[k - 1], imu.gyro_rad_s[k], imu.accel_m_s2[k - 1], imu.accel_m_s2[k])
    assert np.linalg.norm(ekf.position_m) < 1e-6
    assert heading_deg_of(ekf.rotation) == pytest.approx(30.0, abs=1e-9)
    np.testing.assert_allclose(ekf.rotation.T @ ekf.rotation, np.eye(3), atol=1e-12)
    # Covariance: symmetric, positive semi-definite, growing.
    c = ekf.covariance
    assert np.allclose(c, c.T) and np.linalg.eigvalsh(c).min() > -1e-12
    assert c[POSITION, POSITION][0, 0] > 5.0 ** 2


def test_turning_at_constant_speed_is_integrated():
    # A circle of radius 50 m at 10 m/s: yaw rate 0.2 rad/s, centripetal force to the right.
    rate, speed, radius = 100.0, 10.0, 50.0
    omega = speed / radius
    t = np.arange(0.0, 20.0, 1.0 / rate)
    gyro = np.tile([0.0, 0.0, omega], (len(t), 1))  # positive z (down): turning right
    accel = np.tile([0.0, speed * omega, -fusion.GRAVITY_M_S2], (len(t), 1))
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.array([0.0, speed, 0.0]), 0.0)
    for k in range(1, len(t)):
        ekf.predict(t[k], gyro[k - 1], gyro[k], accel[k - 1], accel[k])
    angle = omega * t[-1]
    expected = radius * np.array([1.0 - math.cos(angle), math.sin(angle)])
    assert np.linalg.norm(ekf.position_m[:2] - expected) < 0.05
    assert heading_deg_of(ekf.rotation) == pytest.approx(math.degrees(angle) % 360.0, abs=0.01)


def _straight_drive_with_scaled_vo(scale_error: float, vo_scale_sigma: float, seed: int = 0):
    """60 s north at 10 m/s: VO velocities ``1 + scale_error`` times the truth (10 Hz, white noise 0.1 m/s), position
    fixes of 0.5 m each second for 50 s, then 10 s of VO alone. The scale error is a random constant (its
    correlation distance 100 km). Returns the filter and the along-track drift of those last 10 s."""
    rng = np.random.default_rng(seed)
    rate, speed = 100.0, 10.0
    options = fusion.InsOptions(vo_scale_sigma=vo_scale_sigma, vo_scale_correlation_m=1e5, nonholonomic_sigma_m_s=0.0)
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.array([0.0, speed, 0.0]), 0.0, options=options)
    still = np.array([0.0, 0.0, -fusion.GRAVITY_M_S2])
    error_at_last_fix = math.nan
    for k in range(1, int(60 * rate) + 1):
        t = k / rate
        ekf.predict(t, np.zeros(3), np.zeros(3), still, still)
        if k % 10 == 0:
            vo = (1.0 + scale_error) * np.array([speed, 0.0, 0.0]) + rng.normal(0.0, 0.1, 3)
            ekf.update_vo_velocity(vo, 0.1, 0.0)
        if k % 100 == 0 and t <= 50.0:
            ekf.update_position(np.array([0.0, speed * t, 0.0]) + rng.normal(0.0, 0.5, 3), np.eye(3) * 0.25)
            error_at_last_fix = ekf.position_m[1] - speed * t
    return ekf, abs(ekf.position_m[1] - speed * 60.0 - error_at_last_fix)


def test_a_vo_scale_error_is_estimated_and_does_not_drag_the_dead_reckoning():
    # VO 2 % too fast (the AR poses' scale error): with the scale in the state, it is estimated from the fixes,
    # and 100 m on VO alone drift by less than 0.3 m; without it (a sigma of 1e-6) the filter believes VO and
    # drifts by about 2 m.
    ekf, drift = _straight_drive_with_scaled_vo(0.02, vo_scale_sigma=0.02)
    scale_sigma = math.sqrt(ekf.covariance[VO_SCALE, VO_SCALE][0, 0])
    assert scale_sigma < 0.003 and abs(ekf.vo_scale - 0.02) < 3 * scale_sigma, (ekf.vo_scale, scale_sigma)
    assert abs(ekf.velocity_m_s[1] - 10.0) < 0.05 and drift < 0.3, (ekf.velocity_m_s, drift)
    unmodelled, unmodelled_drift = _straight_drive_with_scaled_vo(0.02, vo_scale_sigma=1e-6)
    assert abs(unmodelled.vo_scale) < 1e-4
    assert abs(unmodelled.velocity_m_s[1] - 10.0) > 0.1 and unmodelled_drift > 1.5, \
        (unmodelled.velocity_m_s, unmodelled_drift)
    # With no scale error, the state stays near zero and costs nothing.
    exact, exact_drift = _straight_drive_with_scaled_vo(0.0, vo_scale_sigma=0.02)
    assert abs(exact.vo_scale) < 3 * math.sqrt(exact.covariance[VO_SCALE, VO_SCALE][0, 0]) and exact_drift < 0.3


def test_the_vo_scale_error_is_a_gauss_markov_process_in_distance():
    # Without VO, its variance stays at the prior's, and its estimate decays by exp(-d / L).
    options = fusion.InsOptions(vo_scale_sigma=0.02, vo_scale_correlation_m=100.0)
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.array([10.0, 0.0, 0.0]), 90.0, options=options)
    ekf.vo_scale = 0.03
    still = np.array([0.0, 0.0, -fusion.GRAVITY_M_S2])
    for k in range(1, 1001):  # 10 s at 10 m/s: 100 m
        ekf.predict(k / 100.0, np.zeros(3), np.zeros(3), still, still)
    assert ekf.vo_scale == pytest.approx(0.03 * math.exp(-1.0), rel=1e-6)
    assert ekf.covariance[VO_SCALE, VO_SCALE][0, 0] == pytest.approx(0.02 ** 2, rel=1e-6)


def test_gating_rejects_an_outlier_fix_and_reports_it():
    imu = stationary_imu(2.0)
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3), 0.0, options=fusion.InsOptions(init_position_sigma_m=1.0))
    for k in range(1, len(imu.t_s)):
        ekf.predict(imu.t_s[k], imu.gyro_rad_s[k - 1], imu.gyro_rad_s[k], imu.accel_m_s2[k - 1], imu.accel_m_s2[k])
        if k % 10 == 0:
            assert ekf.update_gps(np.zeros(3), 1.0).accepted
    before = ekf.position_m.copy()
    report = ekf.update_gps(np.array([40.0, 0.0, 0.0]), 1.0)
    assert not report.accepted and report.nis > 100
    np.testing.assert_array_equal(ekf.position_m, before)
    assert ekf.reports[-1] is report
    assert ekf.update_gps(np.array([0.5, 0.0, 0.0]), 1.0).accepted


def test_paper_state_is_the_ned_quaternion_position_and_velocity():
    ekf = fusion.InsEkf.start(0.0, np.array([3.0, 4.0, 1.0]), np.array([1.0, 2.0, 0.0]), 90.0)
    q0, q1, q2, q3, pn, pe, vn, ve = ekf.paper_state()
    assert (pn, pe, vn, ve) == (4.0, 3.0, 2.0, 1.0)
    # Heading 90 (east) in NED: a rotation of 90 deg about down.
    np.testing.assert_allclose([q0, q1, q2, q3], [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], atol=1e-12)
    assert np.linalg.norm(ekf.quat_wxyz) == pytest.approx(1.0)


def test_repeated_rejections_reset_only_when_no_fix_agrees():
    options = fusion.InsOptions(init_position_sigma_m=1.0, max_rejections=3)

    def settled():
        ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3), 0.0, options=options)
        for _ in range(5):
            ekf.update_gps(np.zeros(3), 1.0)
        return ekf

    # Outlier street-view fixes while GNSS agrees with the state: never a reset.
    ekf = settled()
    for _ in range(6):
        assert not ekf.update_position(np.array([30.0, 0.0, 0.0]), np.eye(3) * 0.25, "streetview").accepted
        assert ekf.update_gps(np.zeros(3), 1.0).accepted
    assert np.linalg.norm(ekf.position_m) < 0.5
    # Every fix disagrees with the state (it is what is wrong): the fourth one resets.
    ekf = settled()
    reports = [ekf.update_position(np.array([30.0, 0.0, 0.0]), np.eye(3) * 0.25, "streetview") for _ in range(4)]
    assert [r.accepted for r in reports] == [False, False, False, True] and reports[-1].reset
    assert abs(ekf.position_m[0] - 30.0) < 1.0


def test_heading_update_pulls_the_heading():
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3), 10.0)
    ekf.update_heading(14.0, 1.0)
    assert 13.0 < heading_deg_of(ekf.rotation) <= 14.0


def test_bad_input_raises():
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="time must increase"):
        ekf.predict(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="covariance"):
        ekf.update_position(np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match="covariance"):
        ekf.update_position(np.array([np.nan, 0, 0]), np.eye(3))
    with pytest.raises(TypeError, match="closest field is 'speed_sigma_m_s'"):
        fusion.InsOptions(speed_sigma=1.0)
    with pytest.raises(ValueError, match="gate_probability"):
        fusion.InsOptions(gate_probability=0.0).check()


def test_the_former_module_name_gives_the_same_objects():
    from gsvloc import geometry, ins

    for name in ins.__all__:
        assert getattr(ins, name) is getattr(fusion, name, getattr(geometry, name, None)), name
    assert ins._exp is exp_so3


def test_raw_logs_with_nan_duplicate_and_out_of_order_rows_are_cleaned(segment):
    imu = segment.imu
    t = imu.t_s.copy()
    accel, gyro = imu.accel_m_s2.copy(), imu.gyro_rad_s.copy()
    accel[100] = np.nan                      # a corrupt sample
    t = np.insert(t, 201, t[200])            # a duplicated packet
    accel = np.insert(accel, 201, accel[200], axis=0)
    gyro = np.insert(gyro, 201, gyro[200], axis=0)
    t = np.insert(t, 301, t[250])            # a late packet
    accel = np.insert(accel, 301, accel[250], axis=0)
    gyro = np.insert(gyro, 301, gyro[250], axis=0)
    report = fusion.clean_samples(t, accel, gyro)
    assert (report.num_non_finite, report.num_duplicates, report.num_out_of_order) == (1, 1, 1)
    assert report.num_kept == len(imu.t_s) - 1
    cleaned = gsvloc.types.ImuSamples(t[report.kept], accel[report.kept], gyro[report.kept])
    clean = fusion.fuse_imu_gnss(cleaned, segment.gnss_qcom, segment.frame, course=segment.gnss_qcom_course,
                                 speed=segment.speed)
    reference = fusion.fuse_imu_gnss(imu, segment.gnss_qcom, segment.frame, course=segment.gnss_qcom_course,
                                     speed=segment.speed)
    # One dropped sample in 6000 changes the fused track by millimetres.
    assert np.max(np.abs(clean.position_at(reference.t_s[500:-500]) - reference.position_m[500:-500])) < 0.05
    with pytest.raises(ValueError, match="column 0"):
        fusion.clean_samples(t, accel[:-1])


NAVIGATION = slice(ATTITUDE.start, VELOCITY.stop)  # attitude, position and velocity
# The strapdown states: all but the VO scale error, which a drive without VO leaves at its prior
STRAPDOWN = slice(ATTITUDE.start, ACCEL_BIAS.stop)


def _log_so3(r: np.ndarray) -> np.ndarray:
    angle = math.acos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    if angle < 1e-12:
        return np.zeros(3)
    return angle / (2.0 * math.sin(angle)) * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])


def _monte_carlo_nees(init_heading_sigma_deg: float, search: bool, runs: int = 10) -> np.ndarray:
    """(epochs, 5) NEES of attitude, position, velocity, navigation and strapdown state at each GNSS update, run mean.

    Simulated drives with the filter's noise model equal to the simulator's; each run's start error
    is drawn from the start covariance. ``search``: the filter is a :class:`fusion.HeadingSearch`
    about the erroneous start.
    """
    from gsvloc.sim import sensors, trajectory

    frame = gsvloc.LocalFrame(25.0, 121.5, 10.0)
    imu_options = sensors.ImuOptions()
    gps_options = sensors.GpsOptions(horizontal_sigma_m=2.0, vertical_sigma_m=6.0, correlation_time_s=1e-3,
                                     multipath_rate_per_min=0.0, dropout_rate_per_min=0.0, reported_accuracy_m=2.0,
                                     reported_accuracy_scatter=0.0)
    options = fusion.InsOptions(
        gyro_noise_rad_s_sqrt_hz=imu_options.gyro_noise_rad_s_sqrt_hz,
        accel_noise_m_s2_sqrt_hz=imu_options.accel_noise_m_s2_sqrt_hz,
        gyro_bias_walk_rad_s2_sqrt_hz=imu_options.gyro_bias_walk_rad_s2_sqrt_hz,
        accel_bias_walk_m_s3_sqrt_hz=imu_options.accel_bias_walk_m_s3_sqrt_hz,
        init_gyro_bias_sigma_rad_s=imu_options.gyro_bias_sigma_rad_s,
        init_accel_bias_sigma_m_s2=imu_options.accel_bias_sigma_m_s2,
        init_heading_sigma_deg=init_heading_sigma_deg,
        vertical_sigma_factor=3.0, nonholonomic_sigma_m_s=0.0, gate_probability=1.0, max_rejections=0)
    nees = []  # per run: (epochs, [attitude, position, velocity, navigation, full]) at each GNSS update
    for seed in range(runs):
        rng = np.random.default_rng(seed)
        route_options = trajectory.RouteOptions(length_m=400.0, num_stops=0)
        drive = trajectory.drive(trajectory.make_route(route_options, rng), route_options, rng)
        imu, imu_truth = sensors.simulate_imu(drive, imu_options, rng)
        gps, _ = sensors.simulate_gps(drive, frame, gps_options, rng, antenna_frd_m=(0.0, 0.0, 0.0))
        truth = drive.state_at(imu.t_s)
        rotation = trajectory.enu_from_body(truth.heading_deg)
        p0 = fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3), 0.0, options=options).covariance
        # the start's error, drawn from its covariance
        dx = rng.multivariate_normal(np.zeros(STRAPDOWN.stop), p0[STRAPDOWN, STRAPDOWN])
        ekf = fusion.InsEkf(options, float(imu.t_s[0]), exp_so3(-dx[ATTITUDE]) @ rotation[0],
                            truth.position_enu[0] - dx[POSITION], truth.velocity_enu[0] - dx[VELOCITY],
                            imu_truth.gyro_bias_rad_s[0] - dx[GYRO_BIAS], imu_truth.accel_bias_m_s2[0] - dx[ACCEL_BIAS],
                            covariance=p0.copy())
        if search:
            ekf = fusion.HeadingSearch.start(ekf)
        fixes = frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m)
        g, run = 1, []
        for k in range(1, len(imu.t_s)):
            ekf.predict(imu.t_s[k], imu.gyro_rad_s[k - 1], imu.gyro_rad_s[k], imu.accel_m_s2[k - 1], imu.accel_m_s2[k])
            if g < len(gps.t_s) and gps.t_s[g] <= imu.t_s[k] + 1e-9:
                ekf.update_gps(fixes[g], gps.horizontal_accuracy_m[g])
                g += 1
                e = np.concatenate([_log_so3(rotation[k] @ ekf.rotation.T), truth.position_enu[k] - ekf.position_m,
                                    truth.velocity_enu[k] - ekf.velocity_m_s,
                                    imu_truth.gyro_bias_rad_s[k] - ekf.gyro_bias_rad_s,
                                    imu_truth.accel_bias_m_s2[k] - ekf.accel_bias_m_s2])
                c = ekf.covariance
                run.append([e[b] @ np.linalg.solve(c[b, b], e[b]) for b in (ATTITUDE, POSITION, VELOCITY)]
                           + [e[NAVIGATION] @ np.linalg.solve(c[NAVIGATION, NAVIGATION], e[NAVIGATION]),
                              e @ np.linalg.solve(c[STRAPDOWN, STRAPDOWN], e)])
        if search:
            assert ekf.result is not None, "the heading search never collapsed"
        nees.append(np.array(run))
    epochs = min(len(r) for r in nees)
    return np.stack([r[:epochs] for r in nees]).mean(axis=0)  # (epochs, 5), averaged over the runs


@pytest.mark.parametrize(("init_heading_sigma_deg", "search"), [
    (2.0, False),  # a start within the linear range
    (10.0, True),  # beyond it, with the heading searched
    # Beyond it without the search: the full-state NEES averages about 19 for 15, outside the band for 40 % of
    # the epochs. Kept to show that the checks tell a consistent filter from this one.
    pytest.param(10.0, False, marks=pytest.mark.xfail(raises=AssertionError, strict=True,
                                                      reason="a 10 deg heading start is beyond the linear range")),
], ids=["2deg", "10deg_searched", "10deg_not_searched"])
def test_filter_is_consistent_on_simulated_drives(init_heading_sigma_deg, search):
    """NEES over Monte Carlo runs of simulated drives, with the filter's noise model equal to the simulator's."""
    from scipy.stats import chi2

    runs = 10
    average = _monte_carlo_nees(init_heading_sigma_deg, search, runs)
    for column, dof in enumerate((3, 3, 3, 9, 15)):
        low, high = chi2.ppf([0.005, 0.995], runs * dof) / runs
        inside = np.mean((average[:, column] >= low) & (average[:, column] <= high))
        assert inside >= 0.9, (column, inside, average[:, column])
        # Over all epochs: not overconfident (that breaks the gates) by more than 15 %, nor conservative by 25 %.
        assert 0.75 < average[:, column].mean() / dof < 1.15, (column, average[:, column].mean())


# ------------------------------------------------------------------ heading search at the start


def test_heading_search_spans_three_sigmas_with_hypotheses_in_the_linear_range():
    options = fusion.InsOptions()
    offsets, sigma = heading_search.heading_offsets_deg(10.0, options)
    np.testing.assert_allclose(offsets, np.arange(-30.0, 31.0, 6.0))
    assert sigma == pytest.approx(6.0 / math.sqrt(12.0))  # within the linear range (a 2 deg start is consistent)
    circle, _ = heading_search.heading_offsets_deg(90.0, options)  # +-270 deg: the whole circle, once
    assert circle[0] == -180.0 and circle[-1] == 174.0 and np.allclose(np.diff(circle), 6.0)
    ekf = fusion.InsEkf.start(0.0, np.zeros(3), np.array([0.0, 10.0, 0.0]), 350.0, options=options)
    bank = fusion.HeadingSearch.start(ekf)
    headings = [heading_deg_of(h.rotation) for h in bank.hypotheses]
    np.testing.assert_allclose(headings, (350.0 + offsets) % 360.0, atol=1e-9)
    assert bank.weights.sum() == pytest.approx(1.0) and np.argmax(bank.weights) == 5
    # The bank as a whole is as uncertain as the start: the mixture of the hypotheses has its heading sigma.
    assert heading_sigma_deg(bank.covariance) == pytest.approx(10.0, rel=0.02)
    np.testing.assert_allclose(np.delete(np.diag(bank.covariance), ATTITUDE_UP),
                               np.delete(np.diag(ekf.covariance), ATTITUDE_UP), rtol=1e-9)
    with pytest.raises(ValueError, match="read-only"):
        bank.covariance[0, 0] = 1.0
    with pytest.raises(ValueError, match="must be above the hypotheses'"):
        fusion.HeadingSearch.start(fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3), 0.0,
                                                       options=fusion.InsOptions(init_heading_sigma_deg=1.0,
                                                                                 heading_search_span_sigmas=4.0)))


def test_predicting_hypotheses_together_equals_predicting_each():
    rng = np.random.default_rng(3)
    filters = []
    for heading in (0.0, 40.0, 200.0):
        ekf = fusion.InsEkf.start(0.0, rng.normal(size=3), rng.normal(size=3), heading)
        ekf.gyro_bias_rad_s, ekf.accel_bias_m_s2 = rng.normal(0.0, 1e-3, 3), rng.normal(0.0, 0.05, 3)
        ekf.vo_scale = float(rng.normal(0.0, 0.02))
        filters.append(ekf)
    alone = [heading_search._copy_filter(f) for f in filters]
    t, used = 0.0, []
    for k in range(300):
        gyro_a, gyro_b = rng.normal(0.0, 0.2, (2, 3))
        accel_a, accel_b = np.array([0.5, 0.2, -9.8]) + rng.normal(0.0, 0.5, (2, 3))
        if k == 100:
            gyro_b = np.array([np.nan, 0.0, 0.0])  # refused: each filter coasts on its own
        t += 0.35 if k % 60 == 59 else 0.01  # a gap bridged in sub-steps
        used.append(heading_search.predict_together(filters, t, gyro_a, gyro_b, accel_a, accel_b))
        for f in alone:
            f.predict(t, gyro_a, gyro_b, accel_a, accel_b)
    assert used.count(False) == 1
    for together, f in zip(filters, alone):
        assert together.t_s == f.t_s and together.num_imu_refused == f.num_imu_refused == 1
        for name in ("rotation", "position_m", "velocity_m_s", "vo_scale", "covariance"):
            np.testing.assert_allclose(getattr(together, name), getattr(f, name), rtol=1e-10, atol=1e-10,
                                       err_msg=name)


def test_every_update_reaches_every_hypothesis_and_reports_once():
    # Every update an InsEkf offers, the bank offers (a new measurement model must be added to both).
    updates = {name for name in vars(fusion.InsEkf) if name.startswith("update_")}
    assert updates <= set(vars(fusion.HeadingSearch)), updates - set(vars(fusion.HeadingSearch))
    options = fusion.InsOptions(gate_probability=1.0)  # nothing gated out
    mount = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # cam_from_device: camera z forward
    calls = {
        "update_position": (np.array([1.0, 2.0, 0.0]), np.eye(3)),
        "update_gps": (np.array([1.0, 2.0, 0.0]), 3.0),
        "update_heading": (3.0, 1.0),
        "update_body_velocity": ([10.0, 0.0, 0.0], [0.5, 0.3, 0.3], "can"),
        "update_speed": (10.0,),
        "update_nonholonomic": (),
        "update_zero_velocity": (0.5,),
        "update_vo_velocity": (np.array([10.0, 0.1, 0.0]), 0.3, 0.05),
        "update_streetview": (np.array([1.0, 2.0, 1.5]), fusion.InsEkf.start(0.0, np.zeros(3), np.zeros(3),
                                                                           2.0).rotation @ mount.T,
                              np.eye(3), mount, np.zeros(3)),
    }
    assert set(calls) == updates
    for name, args in calls.items():
        kwargs = {"heading_sigma_deg": 1.0} if name == "update_streetview" else {}
        plain = fusion.InsEkf.start(0.0, np.zeros(3), np.array([0.0, 10.0, 0.0]), 0.0, options=options)
        bank = fusion.HeadingSearch.start(heading_search._copy_filter(plain))  # the bank takes its start's reports
        before = [h.covariance.copy() for h in bank.hypotheses]
        report = getattr(bank, name)(*args, **kwargs)
        getattr(plain, name)(*args, **kwargs)
        assert report.accepted, name
        changed = [not np.array_equal(b, h.covariance) for b, h in zip(before, bank.hypotheses)]
        assert all(changed) or bank.result is not None, (name, changed)
        assert bank.reports is not plain.reports
        assert [r.kind for r in bank.reports] == [r.kind for r in plain.reports], name  # not once per hypothesis
        assert bank.reports[0] is report


def _drive_with_course(seed: int, course_offset_deg: float):
    """A simulated 400 m drive: IMU, phone GNSS and a course whose bearing is ``course_offset_deg`` off the truth."""
    from gsvloc.sim import sensors, trajectory

    frame = gsvloc.LocalFrame(25.0, 121.5, 10.0)
    rng = np.random.default_rng(seed)
    route_options = trajectory.RouteOptions(length_m=400.0, num_stops=0)
    drive = trajectory.drive(trajectory.make_route(route_options, rng), route_options, rng)
    imu, _ = sensors.simulate_imu(drive, sensors.ImuOptions(), rng)
    gps, _ = sensors.simulate_gps(drive, frame, sensors.GpsOptions(), rng, antenna_frd_m=(0.0, 0.0, 0.0))
    truth = drive.state_at(gps.t_s)
    course = gsvloc.types.GnssCourse(gps.t_s.copy(), np.hypot(truth.velocity_enu[:, 0], truth.velocity_enu[:, 1]),
                                     (truth.heading_deg + course_offset_deg) % 360.0)
    return drive, imu, gps, course, frame


@pytest.mark.parametrize("course_offset_deg", [20.0, -20.0])
def test_the_runner_finds_a_heading_20_deg_off_with_one_report_per_update(course_offset_deg):
    drive, imu, gps, course, frame = _drive_with_course(0, course_offset_deg)
    runner = fusion.InsRunner(imu, gps, frame, course=course)  # the default 10 deg start sigma is searched
    plain = fusion.InsRunner(imu, gps, frame, course=course, options=fusion.InsOptions(heading_search_above_deg=0.0))
    assert runner.searching_heading and not plain.searching_heading
    for t in [*np.arange(runner.t_start, runner.t_end, 0.1)[1:], runner.t_end]:  # both stopped at the same times
        runner.advance(t)
        plain.advance(t)
    (result,) = runner.heading_searches
    assert isinstance(runner.ekf, fusion.InsEkf) and result.reason in ("weight", "agreement"), result
    # The kept hypothesis is the one nearest the course's error (6 deg apart), its heading within a few degrees.
    assert abs(result.offset_deg + course_offset_deg) <= 3.0, result
    truth = float(drive.state_at(np.array([result.t_s])).heading_deg[0])
    error = (result.heading_deg - truth + 180.0) % 360.0 - 180.0
    assert abs(error) < 4.0 and abs(error) < 3.0 * result.heading_sigma_deg, (error, result)
    reports = runner.ekf.reports
    # One report per update, as without the search: every GNSS fix after the start once, no update repeated.
    assert [r.kind for r in reports] == [r.kind for r in plain.ekf.reports]
    assert sum(r.kind == "gps" for r in reports) == np.sum(gps.t_s > runner.t_start)
    assert len({id(r) for r in reports}) == len(reports)
    assert all(a.t_s <= b.t_s for a, b in zip(reports, reports[1:]))


def test_heading_search_options_are_checked():
    for name, value in (("heading_search_above_deg", -1.0), ("heading_search_spacing_deg", 0.0),
                        ("heading_search_spacing_deg", 12.0), ("heading_search_span_sigmas", math.inf),
                        ("heading_search_weight", 1.5), ("heading_search_spread_ratio", 0.9),
                        ("heading_search_max_s", 0.0), ("heading_search_prune_weight", 0.995),
                        ("heading_search_inflate", 1)):
        with pytest.raises(ValueError, match=name):
            fusion.InsOptions(**{name: value}).check()
    fusion.InsOptions(heading_search_above_deg=0.0, heading_search_spacing_deg=12.0).check()  # never searched
