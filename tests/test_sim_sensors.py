"""Synthetic drive: route layout, speed profile and the simulated IMU, GNSS, ARKit and panorama errors.

Every test uses fixed seeds. Statistical tolerances are several standard errors of the
estimate, so they pass for any seed with overwhelming odds but fail for a wrong scale,
a wrong rate or a wrong sign.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gsvloc.geo import LocalFrame, wrap_deg
from gsvloc.sim.sensors import (
    ArkitOptions,
    GpsOptions,
    ImuOptions,
    PanoramaErrorOptions,
    perturb_panoramas,
    simulate_arkit,
    simulate_gps,
    simulate_imu,
)
from gsvloc.sim.trajectory import RouteOptions, drive, enu_from_body, make_route

pytestmark = [pytest.mark.unit]

GRAVITY = 9.80665
FRAME = LocalFrame(25.0478, 121.5170, 10.0)
NOISE_FREE_IMU = ImuOptions(accel_noise_m_s2_sqrt_hz=0.0, gyro_noise_rad_s_sqrt_hz=0.0, accel_bias_sigma_m_s2=0.0,
                            gyro_bias_sigma_rad_s=0.0, accel_bias_walk_m_s3_sqrt_hz=0.0,
                            gyro_bias_walk_rad_s2_sqrt_hz=0.0)
NOISE_FREE_ARKIT = ArkitOptions(position_drift_fraction=0.0, yaw_drift_deg_per_min=0.0, position_noise_m=0.0,
                                rotation_noise_deg=0.0)
CAM_HEIGHT_M = 1.2


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) unit quaternions (w, x, y, z)."""
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


# The default phone mount of docs/dataset-format.md: cam_from_device = [0.5, -0.5, -0.5, -0.5].
DEVICE_FROM_CAM = quat_wxyz_to_matrix(np.array([[0.5, -0.5, -0.5, -0.5]]))[0].T


def camera_poses(trajectory, rate_hz: float = 10.0):
    """Times, ENU centres and enu_from_cam (OpenCV axes) of a forward-looking phone camera."""
    t = np.arange(int(trajectory.duration_s * rate_hz) + 1) / rate_hz
    state = trajectory.state_at(t)
    return t, state.position_enu + [0.0, 0.0, CAM_HEIGHT_M], state.enu_from_body() @ DEVICE_FROM_CAM


def rotation_from_rotvec(w: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(w)
    if angle < 1e-15:
        return np.eye(3)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / angle
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def strapdown(imu, position, velocity, enu_from_body0):
    """Integrate IMU samples (FRD specific force and angular rate) into ENU positions.

    Attitude by the midpoint angular rate, velocity by the trapezoid rule, position exactly for
    an acceleration linear over each step.
    """
    gravity = np.array([0.0, 0.0, -GRAVITY])
    rotation = enu_from_body0
    positions = [position]
    for k in range(len(imu) - 1):
        dt = imu.t_s[k + 1] - imu.t_s[k]
        rotation_next = rotation @ rotation_from_rotvec(0.5 * (imu.gyro_rad_s[k] + imu.gyro_rad_s[k + 1]) * dt)
        a0 = rotation @ imu.accel_m_s2[k] + gravity
        a1 = rotation_next @ imu.accel_m_s2[k + 1] + gravity
        position = position + velocity * dt + dt ** 2 * (2 * a0 + a1) / 6
        velocity = velocity + 0.5 * (a0 + a1) * dt
        rotation = rotation_next
        positions.append(position)
    return np.array(positions)


@pytest.fixture(scope="module")
def route_options() -> RouteOptions:
    return RouteOptions()


@pytest.fixture(scope="module")
def trajectory(route_options):
    return drive(make_route(route_options, np.random.default_rng(7)), route_options, np.random.default_rng(8))


@pytest.fixture(scope="module")
def long_trajectory():
    """A 150 km drive (about 4 h 10 min), for error statistics over many correlation times."""
    options = RouteOptions(length_m=150_000.0)
    return drive(make_route(options, np.random.default_rng(3)), options)


# ----------------------------------------------------------------------------------------------
# Options


ALL_OPTIONS = [RouteOptions, ImuOptions, GpsOptions, ArkitOptions, PanoramaErrorOptions]


@pytest.mark.parametrize("cls, typo, closest", [
    (RouteOptions, "lenght_m", "length_m"),
    (ImuOptions, "gyro_noise_rad_s", "gyro_noise_rad_s_sqrt_hz"),
    (GpsOptions, "dropout_rate", "dropout_rate_per_min"),
    (ArkitOptions, "yaw_drift_deg_min", "yaw_drift_deg_per_min"),
    (PanoramaErrorOptions, "outlier_prob", "outlier_probability"),
])
def test_unknown_option_names_class_key_and_closest_field(cls, typo, closest):
    for build in (lambda: cls(**{typo: 1.0}), lambda: cls.from_dict({typo: 1.0})):
        with pytest.raises(TypeError) as info:
            build()
        message = str(info.value)
        assert cls.__name__ in message and repr(typo) in message and repr(closest) in message


@pytest.mark.parametrize("cls", ALL_OPTIONS)
def test_options_round_trip_through_json(cls):
    options = cls()
    options.check()
    assert cls.from_dict(json.loads(json.dumps(options.to_dict()))) == options


@pytest.mark.parametrize("options, field", [
    (RouteOptions(length_m=-1.0), "length_m"),
    (RouteOptions(num_turns=1), "num_turns"),
    (RouteOptions(num_turns=2.0), "num_turns"),
    (RouteOptions(length_m=80.0), "length_m"),
    (RouteOptions(length_m=150.0, min_straight_m=40.0), "length_m"),
    (RouteOptions(num_stops=3), "num_stops"),
    (RouteOptions(turn_angle_deg=185.0), "turn_angle_deg"),
    (RouteOptions(transition_length_m=30.0), "transition_length_m"),
    (RouteOptions(max_decel_m_s2=0.0), "max_decel_m_s2"),
    (RouteOptions(cruise_speed_m_s=float("nan")), "cruise_speed_m_s"),
    (RouteOptions(accel_ramp_s=0.0), "accel_ramp_s"),
    (RouteOptions(start_heading_deg="north"), "start_heading_deg"),
    (ImuOptions(rate_hz=0.0), "rate_hz"),
    (ImuOptions(gyro_bias_walk_rad_s2_sqrt_hz=-1e-5), "gyro_bias_walk_rad_s2_sqrt_hz"),
    (GpsOptions(correlation_time_s=0.0), "correlation_time_s"),
    (GpsOptions(multipath_min_m=20.0), "multipath_max_m"),
    (ArkitOptions(drift_correlation_m=0.0), "drift_correlation_m"),
    (PanoramaErrorOptions(outlier_probability=1.5), "outlier_probability"),
    (PanoramaErrorOptions(outlier_max_m=1.0), "outlier_max_m"),
])
def test_bad_option_raises_value_error_naming_the_field(options, field):
    with pytest.raises(ValueError, match=rf"\.{field} "):
        options.check()


# The shortest route of the default options: two turns of at most 100 deg at 12 m radius with 6 m
# clothoids, and three straights of 10 m.
SHORTEST_ROUTE_M = 2 * (np.radians(100.0) * 12.0 + 6.0) + 3 * 10.0


@pytest.mark.parametrize("length_m", [150.0, SHORTEST_ROUTE_M, 173.0, 174.0, 1000.0])
def test_short_routes_scale_their_straights_and_drive(length_m):
    """The default route options lay out any length down to the turns and 10 m straights (150 m once failed)."""
    o = RouteOptions(length_m=length_m, num_stops=1)
    o.check()
    route = make_route(o, np.random.default_rng(5))
    assert route.length_m == pytest.approx(length_m)
    straights = np.diff(route.straight_s, axis=1)[:, 0]
    assert straights.min() >= min(o.effective_min_straight_m(), 40.0) - 1e-9
    assert 10.0 <= o.effective_min_straight_m() <= 40.0
    assert np.all(route.stop_s > route.straight_s[:-1, 0][:len(route.stop_s)] - 1e-9)
    trajectory = drive(route, o, np.random.default_rng(6))
    state = trajectory.state_at(np.linspace(0.0, trajectory.duration_s, 2001))
    assert state.speed_m_s[0] == 0.0 and state.speed_m_s[-1] == 0.0 and state.speed_m_s.max() > 2.0
    # Routes long enough for 40 m straights are laid out as they always were.
    if length_m >= 174.0:
        assert o.effective_min_straight_m() == 40.0


def test_a_route_too_short_names_the_length_it_needs_in_one_line():
    shortest = SHORTEST_ROUTE_M
    assert RouteOptions().min_length_m() == pytest.approx(shortest)
    with pytest.raises(ValueError) as info:
        RouteOptions(length_m=shortest - 1.0).check()
    message = str(info.value)
    assert "\n" not in message and message.startswith("RouteOptions.length_m is too short")
    assert f"give length_m >= {np.ceil(shortest * 10) / 10:.1f}" in message and "turn_radius_m" in message
    with pytest.raises(ValueError, match="or a smaller turn_radius_m or turn_angle_deg or min_straight_m"):
        RouteOptions(length_m=150.0, min_straight_m=40.0).check()


def test_entry_points_check_options_and_generator(trajectory):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="num_turns"):
        make_route(RouteOptions(num_turns=1), rng)
    with pytest.raises(ValueError, match="max_accel_m_s2"):
        drive(trajectory.route, RouteOptions(max_accel_m_s2=-1.0))
    with pytest.raises(ValueError, match="rate_hz"):
        simulate_imu(trajectory, ImuOptions(rate_hz=-100.0), rng)
    with pytest.raises(ValueError, match="horizontal_sigma_m"):
        simulate_gps(trajectory, FRAME, GpsOptions(horizontal_sigma_m=-3.0), rng)
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        simulate_imu(trajectory, ImuOptions(), 0)
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        make_route(RouteOptions(), np.random.RandomState(0))


def test_bad_arrays_and_times_raise_value_error(trajectory):
    rng = np.random.default_rng(0)
    t, position, rotation = camera_poses(trajectory)
    with pytest.raises(ValueError, match="shapes"):
        simulate_arkit(t, position[:, :2], rotation, ArkitOptions(), rng)
    skewed = rotation.copy()
    skewed[5] *= 1.1
    with pytest.raises(ValueError, match=r"enu_from_cam\[5\]"):
        simulate_arkit(t, position, skewed, ArkitOptions(), rng)
    with pytest.raises(ValueError, match="shapes"):
        perturb_panoramas(np.zeros((4, 3)), np.zeros(3), PanoramaErrorOptions(), rng)
    with pytest.raises(ValueError, match="t_s"):
        trajectory.state_at([0.0, trajectory.duration_s + 1.0])
    with pytest.raises(ValueError, match="position_at"):
        trajectory.route.position_at(-5.0)


# ----------------------------------------------------------------------------------------------
# Route and trajectory


def test_same_seed_gives_identical_drive_and_sensors(route_options):
    def run(seed):
        route = make_route(route_options, np.random.default_rng(seed))
        trajectory = drive(route, route_options, np.random.default_rng(seed + 1))
        rng = np.random.default_rng(seed + 2)
        imu, _ = simulate_imu(trajectory, ImuOptions(), rng)
        gps, _ = simulate_gps(trajectory, FRAME, GpsOptions(), rng)
        t, position, rotation = camera_poses(trajectory)
        arkit, _ = simulate_arkit(t, position, rotation, ArkitOptions(), rng)
        pano = perturb_panoramas(position[::50], np.zeros(len(position[::50])), PanoramaErrorOptions(), rng)
        return [route.polyline_enu, trajectory.state_at(t).position_enu, imu.accel_m_s2, imu.gyro_rad_s,
                gps.t_s, gps.lat_deg, gps.horizontal_accuracy_m, arkit.position_m, arkit.quat_wxyz, *pano]

    first, again, other = run(11), run(11), run(12)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], other[0]) and not np.array_equal(first[2], other[2])


def test_route_is_smooth_with_turns_and_requested_length(route_options):
    route = make_route(route_options, np.random.default_rng(7))
    poly = route.polyline_enu
    step = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    np.testing.assert_array_equal(poly[0], [0.0, 0.0])
    assert step.max() <= 1.0
    assert abs(step.sum() - route_options.length_m) <= 0.05 * route_options.length_m
    assert abs(route.length_m - route_options.length_m) < 1e-6

    # Heading agrees with the direction of the polyline everywhere (tangent continuity, sign).
    s = np.linspace(0.0, route.length_m, len(poly))
    chord_heading = np.degrees(np.arctan2(np.diff(poly[:, 0]), np.diff(poly[:, 1])))
    mid_heading = route.heading_deg_at(0.5 * (s[1:] + s[:-1]))
    assert np.abs(wrap_deg(chord_heading - mid_heading)).max() < 0.01

    # Turns: regions of non-zero curvature, each turning about 90 deg one way or the other.
    dense = np.linspace(0.0, route.length_m, 200_001)
    curving = route.curvature_at(dense) != 0.0
    starts = np.flatnonzero(np.diff(curving.astype(int)) == 1)
    ends = np.flatnonzero(np.diff(curving.astype(int)) == -1)
    assert route_options.num_turns >= 2
    assert len(starts) == len(ends) == route_options.num_turns
    for a, b, expected in zip(starts, ends, route.turn_angles_deg):
        turned = wrap_deg(route.heading_deg_at(dense[b + 1]) - route.heading_deg_at(dense[a]))
        assert abs(turned - expected) < 0.01
        assert 80.0 <= abs(turned) <= 100.0
    assert np.abs(route.curvature_at(dense)).max() == pytest.approx(1.0 / route_options.turn_radius_m)
    # Curvature is continuous (clothoid transitions): no jump larger than its slope allows.
    assert np.abs(np.diff(route.curvature_at(dense))).max() < 1e-3

    # Each stop is on a straight, just before a turn.
    assert len(route.stop_s) == route_options.num_stops
    for stop in route.stop_s:
        assert route.curvature_at(stop) == 0.0
        gap = route.turn_s[:, 0] - stop
        assert np.isclose(gap, route_options.stop_before_turn_m).any()


@pytest.mark.parametrize("transition_m", [6.0, 0.0])
def test_drive_stops_rests_and_respects_limits(transition_m):
    o = RouteOptions(transition_length_m=transition_m, num_turns=3, num_stops=2)
    trajectory = drive(make_route(o, np.random.default_rng(7)), o, np.random.default_rng(8))
    t = np.linspace(0.0, trajectory.duration_s, 100_001)
    state = trajectory.state_at(t)
    body_from_enu = np.transpose(state.enu_from_body(), (0, 2, 1))
    accel_body = np.einsum("nij,nj->ni", body_from_enu, state.acceleration_enu)

    assert state.speed_m_s[0] == 0.0 and state.speed_m_s[-1] == 0.0
    np.testing.assert_allclose(state.position_enu[[0, -1], :2], trajectory.route.polyline_enu[[0, -1]], atol=1e-9)
    assert np.all(accel_body[:, 0] <= o.max_accel_m_s2 + 1e-9)
    assert np.all(accel_body[:, 0] >= -o.max_decel_m_s2 - 1e-9)
    assert np.all(np.abs(accel_body[:, 1]) <= o.max_lateral_accel_m_s2 + 1e-9)
    assert np.all(np.abs(accel_body[:, 2]) == 0.0)
    assert state.speed_m_s.max() <= o.cruise_speed_m_s + o.cruise_speed_spread_m_s
    # The profile uses its limits (so the bounds above are not vacuous).
    assert accel_body[:, 0].max() > 0.99 * o.max_accel_m_s2
    assert accel_body[:, 0].min() < -0.99 * o.max_decel_m_s2
    assert np.abs(accel_body[:, 1]).max() > 0.9 * o.max_lateral_accel_m_s2
    # Jerk is bounded by the acceleration ramp.
    jerk = np.diff(accel_body[:, 0]) / np.diff(t)
    assert np.abs(jerk).max() <= (o.max_accel_m_s2 + o.max_decel_m_s2) / o.accel_ramp_s + 1e-6

    # At each stop: standing still on the stop line for the configured duration, moving just outside.
    assert trajectory.stop_t_s.shape == (o.num_stops, 2)
    for (begin, end), stop in zip(trajectory.stop_t_s, trajectory.route.stop_s):
        assert end - begin == pytest.approx(o.stop_duration_s)
        inside = trajectory.state_at(np.linspace(begin, end, 501))
        assert np.all(inside.speed_m_s == 0.0)
        np.testing.assert_allclose(inside.s_m, stop, atol=1e-9)
        around = trajectory.state_at([begin - 0.05, end + 0.05])
        assert np.all(around.speed_m_s > 0.0)
    # Independently of stop_t_s: the longest standstill away from the ends lasts the stop duration.
    dt = t[1] - t[0]
    still = (state.speed_m_s == 0.0) & (t > o.rest_at_start_s + 1.0) & (t < t[-1] - o.rest_at_end_s - 1.0)
    edges = np.diff(np.concatenate([[0], still.astype(int), [0]]))
    runs = (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)) * dt
    assert runs.max() == pytest.approx(o.stop_duration_s, abs=2 * dt)


# ----------------------------------------------------------------------------------------------
# IMU


def test_imu_at_rest_reads_minus_gravity(trajectory, route_options):
    imu, _ = simulate_imu(trajectory, NOISE_FREE_IMU, np.random.default_rng(0))
    rest = imu.t_s < route_options.rest_at_start_s
    np.testing.assert_allclose(imu.accel_m_s2[rest], np.tile([0.0, 0.0, -GRAVITY], (rest.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(imu.gyro_rad_s[rest], 0.0, atol=1e-12)

    noisy, truth = simulate_imu(trajectory, ImuOptions(), np.random.default_rng(1))
    options = ImuOptions()
    mean = noisy.accel_m_s2[rest].mean(axis=0)
    assert np.all(np.abs(mean - [0.0, 0.0, -GRAVITY]) < 4 * options.accel_bias_sigma_m_s2)
    noise_of_mean = options.accel_noise_m_s2_sqrt_hz * np.sqrt(options.rate_hz) / np.sqrt(rest.sum())
    np.testing.assert_allclose(mean, [0.0, 0.0, -GRAVITY] + truth.accel_bias_m_s2[rest].mean(axis=0),
                               atol=5 * noise_of_mean)


def test_gyro_z_is_positive_on_a_right_turn(trajectory):
    route = trajectory.route
    imu, _ = simulate_imu(trajectory, NOISE_FREE_IMU, np.random.default_rng(0))
    s = trajectory.state_at(imu.t_s).s_m
    assert np.any(route.turn_angles_deg > 0) or np.any(route.turn_angles_deg < 0)
    for (begin, end), angle in zip(route.turn_s, route.turn_angles_deg):
        # Geometry, independent of the sign convention: clockwise seen from above is a right turn.
        d_in = route.position_at(begin) - route.position_at(begin - 5.0)
        d_out = route.position_at(end + 5.0) - route.position_at(end)
        right_turn = d_in[0] * d_out[1] - d_in[1] * d_out[0] < 0.0
        assert right_turn == (angle > 0)
        middle = np.abs(s - 0.5 * (begin + end)) < 2.0
        assert middle.any()
        gz = imu.gyro_rad_s[middle, 2]
        assert np.all(gz > 0.1) if right_turn else np.all(gz < -0.1)
        np.testing.assert_allclose(imu.gyro_rad_s[middle, :2], 0.0, atol=1e-12)
    # In a right turn the centripetal acceleration points right: +y in FRD.
    right = route.turn_angles_deg > 0
    for (begin, end) in route.turn_s[right]:
        middle = np.abs(s - 0.5 * (begin + end)) < 2.0
        assert np.all(imu.accel_m_s2[middle, 1] > 0.5)


def test_noise_free_imu_integrates_back_to_the_trajectory(trajectory):
    imu, _ = simulate_imu(trajectory, NOISE_FREE_IMU, np.random.default_rng(0))
    truth = trajectory.state_at(imu.t_s)
    integrated = strapdown(imu, truth.position_enu[0], truth.velocity_enu[0], truth.enu_from_body()[0])
    error = np.linalg.norm(integrated - truth.position_enu, axis=1)
    travelled = np.sum(np.linalg.norm(np.diff(truth.position_enu, axis=0), axis=1))
    assert travelled > 900.0 and trajectory.duration_s > 100.0
    assert error.max() < 0.02, f"strapdown drifts {error.max():.4f} m over {travelled:.0f} m"


def test_imu_noise_and_bias_statistics(trajectory):
    options = ImuOptions()
    imu, truth = simulate_imu(trajectory, options, np.random.default_rng(5))
    dt = 1.0 / options.rate_hz
    assert np.allclose(np.diff(imu.t_s), dt)
    cases = [
        (imu.accel_m_s2 - truth.accel_m_s2 - truth.accel_bias_m_s2, truth.accel_bias_m_s2,
         options.accel_noise_m_s2_sqrt_hz, options.accel_bias_walk_m_s3_sqrt_hz),
        (imu.gyro_rad_s - truth.gyro_rad_s - truth.gyro_bias_rad_s, truth.gyro_bias_rad_s,
         options.gyro_noise_rad_s_sqrt_hz, options.gyro_bias_walk_rad_s2_sqrt_hz),
    ]
    for white, bias, density, walk in cases:
        n = len(white)  # ~13 000 samples per axis: the std is known to about 0.6 %
        np.testing.assert_allclose(white.std(axis=0), density * np.sqrt(options.rate_hz), rtol=0.03)
        assert np.abs(white.mean(axis=0)).max() < 4 * density * np.sqrt(options.rate_hz) / np.sqrt(n)
        np.testing.assert_allclose(np.diff(bias, axis=0).std(axis=0), walk * np.sqrt(dt), rtol=0.03)

    # Turn-on biases, across 400 sessions (1 Hz keeps them cheap): the std is known to about 2 %.
    starts = [simulate_imu(trajectory, ImuOptions(rate_hz=1.0), np.random.default_rng(100 + i))[1]
              for i in range(400)]
    accel0 = np.array([s.accel_bias_m_s2[0] for s in starts])
    gyro0 = np.array([s.gyro_bias_rad_s[0] for s in starts])
    assert accel0.std() == pytest.approx(options.accel_bias_sigma_m_s2, rel=0.08)
    assert gyro0.std() == pytest.approx(options.gyro_bias_sigma_rad_s, rel=0.08)


# ----------------------------------------------------------------------------------------------
# GNSS


def autocorrelation(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_gps_correlated_error_statistics(long_trajectory):
    options = GpsOptions(correlation_time_s=10.0, multipath_rate_per_min=0.0, dropout_rate_per_min=0.0,
                         reported_accuracy_scatter=0.0)
    fixes, truth = simulate_gps(long_trajectory, FRAME, options, np.random.default_rng(21),
                                 antenna_frd_m=(1.0, 0.0, -1.5))
    assert len(fixes) == len(truth.t_s) and np.all(truth.received)
    assert len(fixes) > 14_000  # ~1500 correlation times
    # The fixes are the truth plus the reported error (geodetic round trip).
    measured = FRAME.to_enu(fixes.lat_deg, fixes.lon_deg, fixes.alt_m) - truth.position_enu
    np.testing.assert_allclose(measured, truth.error_enu, atol=1e-3)
    np.testing.assert_allclose(truth.position_enu[:, 2], 1.5)
    # The antenna is 1 m ahead of the reference point, along the heading.
    state = long_trajectory.state_at(truth.t_s)
    h = np.radians(state.heading_deg)
    np.testing.assert_allclose(truth.position_enu[:, :2] - state.position_enu[:, :2],
                               np.column_stack([np.sin(h), np.cos(h)]), atol=1e-9)
    # Stationary sigma: each axis's estimate has a std of about 2 %.
    np.testing.assert_allclose(measured[:, :2].std(axis=0), options.horizontal_sigma_m, rtol=0.1)
    assert measured[:, 2].std() == pytest.approx(options.vertical_sigma_m, rel=0.1)
    # Correlation time, from both horizontal axes: the autocorrelation at lag tau is exp(-1)
    # (std of the estimate ~0.015), and tau from the lag-1 value (std ~3 %).
    lag = int(options.correlation_time_s * options.rate_hz)
    at_tau = np.mean([autocorrelation(measured[:, axis], lag) for axis in range(2)])
    assert at_tau == pytest.approx(np.exp(-1.0), abs=0.06)
    lag1 = np.mean([autocorrelation(measured[:, axis], 1) for axis in range(2)])
    assert -1.0 / options.rate_hz / np.log(lag1) == pytest.approx(options.correlation_time_s, rel=0.15)
    np.testing.assert_allclose(fixes.horizontal_accuracy_m, options.reported_accuracy_m)


def test_gps_dropouts_and_multipath(long_trajectory):
    options = GpsOptions(dropout_rate_per_min=2.0, dropout_duration_s=5.0, multipath_rate_per_min=1.0,
                         multipath_duration_s=10.0)
    fixes, truth = simulate_gps(long_trajectory, FRAME, options, np.random.default_rng(22))
    # Dropouts are missing rows; the fraction missing is 1 - exp(-rate * duration) (~440 gaps).
    assert np.all(np.isfinite(fixes.lat_deg)) and np.all(np.diff(fixes.t_s) > 0)
    np.testing.assert_array_equal(fixes.t_s, truth.t_s[truth.received])
    missing = 1.0 - len(fixes) / len(truth.t_s)
    assert missing == pytest.approx(1.0 - np.exp(-options.dropout_rate_per_min / 60 * options.dropout_duration_s),
                                    abs=0.035)
    gaps = np.diff(fixes.t_s)
    assert gaps.max() >= options.dropout_duration_s
    # Multipath: bursts cover 1 - exp(-rate * duration) of the epochs; peaks within [min, max].
    magnitude = np.linalg.norm(truth.multipath_enu, axis=1)
    in_burst = magnitude > 0.0
    assert in_burst.mean() == pytest.approx(
        1.0 - np.exp(-options.multipath_rate_per_min / 60 * options.multipath_duration_s), abs=0.03)
    assert np.all(truth.multipath_enu[:, 2] == 0.0)
    # A half-sine burst of peak P averages 2 P / pi; peaks are uniform in [min, max] (~250 bursts).
    mean_peak = 0.5 * (options.multipath_min_m + options.multipath_max_m)
    assert magnitude[in_burst].mean() == pytest.approx(2.0 / np.pi * mean_peak, rel=0.15)
    # The reported accuracy grows in a burst, but only by a fraction of the multipath error.
    accuracy = np.full(len(truth.t_s), np.nan)
    accuracy[truth.received] = fixes.horizontal_accuracy_m
    big = truth.received & (magnitude > options.multipath_min_m)
    quiet = truth.received & ~in_burst
    assert np.median(accuracy[big]) > np.median(accuracy[quiet]) + 1.0
    np.testing.assert_allclose(np.median(accuracy[quiet]), options.reported_accuracy_m, rtol=0.05)
    assert np.median(accuracy[big] / np.linalg.norm(truth.error_enu[big, :2], axis=1)) < 1.0


# ----------------------------------------------------------------------------------------------
# ARKit


def test_arkit_without_drift_is_a_rigid_gravity_aligned_copy(trajectory):
    t, position, rotation = camera_poses(trajectory)
    poses, truth = simulate_arkit(t, position, rotation, NOISE_FREE_ARKIT, np.random.default_rng(4))
    assert poses.frame == "arkit" and len(poses) == len(t)
    np.testing.assert_array_equal(poses.t_s, t)
    world_from_cam = quat_wxyz_to_matrix(poses.quat_wxyz)
    # Origin at the first camera centre; metric, distance-preserving translations.
    np.testing.assert_allclose(poses.position_m[0], 0.0, atol=1e-12)
    pick = np.arange(0, len(t), 37)
    d_arkit = np.linalg.norm(poses.position_m[pick, None] - poses.position_m[None, pick], axis=-1)
    d_true = np.linalg.norm(position[pick, None] - position[None, pick], axis=-1)
    np.testing.assert_allclose(d_arkit, d_true, atol=1e-9)
    # World y is up: heights agree with ENU heights, and gravity in the camera frame agrees.
    np.testing.assert_allclose(poses.position_m[:, 1], position[:, 2] - position[0, 2], atol=1e-9)
    gravity_arkit_cam = np.einsum("nji,j->ni", world_from_cam, [0.0, -1.0, 0.0])
    gravity_cv_cam = np.einsum("nji,j->ni", rotation, [0.0, 0.0, -1.0])
    np.testing.assert_allclose(gravity_arkit_cam, gravity_cv_cam * [1.0, -1.0, -1.0], atol=1e-9)
    # The level, forward-looking camera: its y axis is up and its z axis points backwards.
    np.testing.assert_allclose(world_from_cam[:, :, 1], np.tile([0.0, 1.0, 0.0], (len(t), 1)), atol=1e-9)
    step = np.diff(poses.position_m, axis=0)
    moving = np.linalg.norm(step, axis=1) > 0.1
    backwards = np.einsum("ni,ni->n", step[moving], world_from_cam[1:][moving, :, 2])
    assert np.all(backwards < -0.99 * np.linalg.norm(step[moving], axis=1))
    # ARKit's y is ENU's up; its heading is arbitrary and changes with the seed.
    np.testing.assert_allclose(truth.arkit_from_enu @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], atol=1e-12)
    other, _ = simulate_arkit(t, position, rotation, NOISE_FREE_ARKIT, np.random.default_rng(5))
    assert np.abs(other.position_m - poses.position_m).max() > 1.0


def test_arkit_with_drift_keeps_metric_scale_and_gravity(trajectory):
    options = ArkitOptions()
    t, position, rotation = camera_poses(trajectory)
    poses, truth = simulate_arkit(t, position, rotation, options, np.random.default_rng(6))
    true_step = np.linalg.norm(np.diff(position, axis=0), axis=1)
    arkit_step = np.linalg.norm(np.diff(poses.position_m, axis=0), axis=1)
    travelled = true_step.sum()
    # Path length and distances over ~20 m windows: true up to the few-percent drift.
    assert arkit_step.sum() == pytest.approx(travelled, rel=0.03)
    window = 20
    far = np.linalg.norm(position[window:] - position[:-window], axis=1)
    far_arkit = np.linalg.norm(poses.position_m[window:] - poses.position_m[:-window], axis=1)
    long = far > 10.0
    ratio = far_arkit[long] / far[long]
    assert np.median(ratio) == pytest.approx(1.0, abs=0.03) and np.abs(ratio - 1.0).max() < 0.1
    # Gravity alignment: the camera's tilt from ARKit's y agrees with the truth to the noise.
    world_from_cam = quat_wxyz_to_matrix(poses.quat_wxyz)
    cos_tilt_arkit = world_from_cam[:, 1, 1]
    cos_tilt_true = -rotation[:, 2, 1]
    tilt_error_deg = np.degrees(np.abs(np.arccos(np.clip(cos_tilt_arkit, -1, 1))
                                       - np.arccos(np.clip(cos_tilt_true, -1, 1))))
    assert tilt_error_deg.max() < 10 * options.rotation_noise_deg
    # The end point is off the rigid copy by the drift: a few percent of the distance.
    rigid_end = truth.arkit_from_enu @ (position[-1] - truth.origin_enu)
    assert 0.0 < np.linalg.norm(poses.position_m[-1] - rigid_end) < 0.05 * travelled


def test_arkit_drift_statistics():
    """Over many sessions, drift after 100 m and yaw drift rate match their configured sigmas."""
    n = 1001
    t = np.arange(n) / 10.0  # 100 s at 1 m/s, heading east, camera looking east
    position = np.stack([t, np.zeros(n), np.full(n, CAM_HEIGHT_M)], axis=1)
    rotation = np.tile(enu_from_body(90.0) @ DEVICE_FROM_CAM, (n, 1, 1))
    drift_only = ArkitOptions(yaw_drift_deg_per_min=0.0, position_noise_m=0.0, rotation_noise_deg=0.0)
    yaw_only = ArkitOptions(position_drift_fraction=0.0, position_noise_m=0.0, rotation_noise_deg=0.0)
    drift, yaw_rate = [], []
    for seed in range(400):
        poses, truth = simulate_arkit(t, position, rotation, drift_only, np.random.default_rng(1000 + seed))
        drift.append(poses.position_m[-1] - truth.arkit_from_enu @ (position[-1] - position[0]))
        poses, _ = simulate_arkit(t, position, rotation, yaw_only, np.random.default_rng(5000 + seed))
        first, last = quat_wxyz_to_matrix(poses.quat_wxyz[[0, -1]])
        turn = last @ first.T  # the camera does not turn, so this is the yaw drift about ARKit's y
        np.testing.assert_allclose(turn[1], [0.0, 1.0, 0.0], atol=1e-12)
        yaw_rate.append(np.degrees(np.arctan2(turn[0, 2], turn[0, 0])) / (t[-1] / 60.0))
    # Gauss-Markov drift velocity over D = ell: variance 2 sigma^2 ell^2 (D/ell - 1 + exp(-D/ell)).
    # 1200 samples: the std is known to about 2 %.
    distance, ell, sigma = 100.0, drift_only.drift_correlation_m, drift_only.position_drift_fraction
    expected_std = sigma * ell * np.sqrt(2.0 * (distance / ell - 1.0 + np.exp(-distance / ell)))
    assert np.std(drift) == pytest.approx(expected_std, rel=0.1)
    # 400 samples: the std is known to about 3.5 %.
    assert np.std(yaw_rate) == pytest.approx(yaw_only.yaw_drift_deg_per_min, rel=0.15)


# ----------------------------------------------------------------------------------------------
# Panoramas


def test_panorama_errors_match_configuration():
    options = PanoramaErrorOptions()
    rng = np.random.default_rng(9)
    n = 20_000
    true_enu = rng.uniform(-500.0, 500.0, size=(n, 3))
    true_heading = rng.uniform(0.0, 360.0, size=n)
    noisy_enu, noisy_heading, is_outlier = perturb_panoramas(true_enu, true_heading, options,
                                                             np.random.default_rng(10))
    assert noisy_enu.shape == (n, 3) and is_outlier.dtype == bool
    # Outlier fraction: binomial std 0.0015.
    assert is_outlier.mean() == pytest.approx(options.outlier_probability, abs=0.006)
    error = noisy_enu - true_enu
    np.testing.assert_array_equal(error[:, 2], 0.0)
    np.testing.assert_allclose(error[~is_outlier, :2].std(axis=0), options.position_sigma_m, rtol=0.03)
    outlier_distance = np.linalg.norm(error[is_outlier, :2], axis=1)
    assert outlier_distance.min() >= options.outlier_min_m and outlier_distance.max() <= options.outlier_max_m
    assert np.mean(outlier_distance) == pytest.approx(0.5 * (options.outlier_min_m + options.outlier_max_m), rel=0.05)
    assert np.all((noisy_heading >= 0.0) & (noisy_heading < 360.0))
    heading_error = wrap_deg(noisy_heading - true_heading)
    assert heading_error.std() == pytest.approx(options.heading_sigma_deg, rel=0.03)
    assert abs(heading_error.mean()) < 0.03
