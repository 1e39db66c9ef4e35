"""Sensor simulation for the synthetic urban drive: phone IMU, phone GNSS, ARKit, panorama metadata.

Each sensor has an options class with phone-grade (or Street-View-grade) defaults and a
``simulate_*`` function that returns what the sensor reports together with the truth behind
it (biases, errors), so tests and evaluations can check the error statistics. Every function
is deterministic for a given ``numpy.random.Generator`` state.

Convention:
    ENU metres about the dataset's origin (x east, y north, z up); times in seconds on the
    drive's clock. IMU samples are in the device frame x forward, y right, z down (FRD), which
    is the vehicle body frame. ARKit poses use ARKit's axes (world y up, camera x right, y up,
    z backwards). Quaternions are (w, x, y, z). Headings are degrees clockwise from north.
    The ENU frame is treated as inertial: the earth's rotation (7.3e-5 rad/s) is below the
    gyro noise and is left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gsvloc.geo import LocalFrame
from gsvloc.geometry import exp_so3, quat_wxyz_from_rotation
from gsvloc._options import Options, check_generator, check_number
from gsvloc.sim.trajectory import Trajectory, _heading_in_0_360
from gsvloc.types import GpsFixes, ImuSamples, PoseSeries

GRAVITY_ENU_M_S2 = np.array([0.0, 0.0, -9.80665])
"""Gravity in ENU (m/s^2): standard gravity, straight down."""

ARKIT_CAM_FROM_CV_CAM = np.diag([1.0, -1.0, -1.0])
"""Rotation from OpenCV camera axes (x right, y down, z forward) to ARKit's (x right, y up, z backwards)."""

ARKIT_FROM_ENU_NORTH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""ARKit world axes from ENU with no heading offset: x east, y up, z south."""


def _sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """Sample times k / rate_hz from 0 up to duration_s."""
    return np.arange(int(np.floor(duration_s * rate_hz + 1e-9)) + 1) / rate_hz


def _rotation_about_y(angle_rad) -> np.ndarray:
    """(..., 3, 3) right-handed rotations about the y axis (ARKit's up)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    zero, one = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1),
                     np.stack([-s, zero, c], -1)], -2)


# ----------------------------------------------------------------------------------------------
# IMU


@dataclass(frozen=True)
class ImuOptions(Options):
    """Phone IMU: sample rate, white noise, turn-on bias and bias random walk per axis.

    The defaults are consumer MEMS values. White noise: the Bosch BMI160 data sheet
    (BST-BMI160-DS000-07) gives 180 ug/sqrt(Hz) = 1.8e-3 m/s^2/sqrt(Hz) for the accelerometer
    and 0.007 deg/s/sqrt(Hz) = 1.2e-4 rad/s/sqrt(Hz) for the gyroscope; we round up to the
    Kalibr/OpenVINS EuRoC values (2.0e-3 and 1.7e-4), which also cover some vehicle vibration.
    Bias random walks are the same EuRoC values (3.0e-3 m/s^3/sqrt(Hz), 1.94e-5 rad/s^2/sqrt(Hz)).
    Turn-on biases are those left after the phone's own calibration (about 5 mg and 0.3 deg/s).

    Convention:
        Continuous-time densities: per-sample white-noise sigma = density * sqrt(rate_hz);
        bias step sigma per sample = walk * sqrt(1 / rate_hz).
    """

    rate_hz: float = 100.0  # Hz, sample rate
    accel_noise_m_s2_sqrt_hz: float = 2.0e-3  # m/s^2/sqrt(Hz), accelerometer white-noise density
    gyro_noise_rad_s_sqrt_hz: float = 1.7e-4  # rad/s/sqrt(Hz), gyroscope white-noise density
    accel_bias_sigma_m_s2: float = 0.05  # m/s^2, 1-sigma turn-on accelerometer bias per axis
    gyro_bias_sigma_rad_s: float = 5.0e-3  # rad/s, 1-sigma turn-on gyroscope bias per axis
    accel_bias_walk_m_s3_sqrt_hz: float = 3.0e-3  # m/s^3/sqrt(Hz), accelerometer bias random walk
    gyro_bias_walk_rad_s2_sqrt_hz: float = 2.0e-5  # rad/s^2/sqrt(Hz), gyroscope bias random walk

    def check(self) -> None:
        check_number(self, "rate_hz", low=0.0, low_open=True)
        for name in ("accel_noise_m_s2_sqrt_hz", "gyro_noise_rad_s_sqrt_hz", "accel_bias_sigma_m_s2",
                     "gyro_bias_sigma_rad_s", "accel_bias_walk_m_s3_sqrt_hz", "gyro_bias_walk_rad_s2_sqrt_hz"):
            check_number(self, name, low=0.0)


@dataclass(frozen=True)
class ImuTruth:
    """What :func:`simulate_imu` added: the noise-free signals and the biases, per sample.

    A reading is ``truth signal + bias + white noise``.

    Convention:
        Device frame FRD; m/s^2 and rad/s; (N, 3) each.
    """

    t_s: np.ndarray  # (N,) s
    accel_m_s2: np.ndarray  # (N, 3) m/s^2, true specific force
    gyro_rad_s: np.ndarray  # (N, 3) rad/s, true angular rate
    accel_bias_m_s2: np.ndarray  # (N, 3) m/s^2
    gyro_bias_rad_s: np.ndarray  # (N, 3) rad/s


def simulate_imu(trajectory: Trajectory, options: ImuOptions,
                 rng: np.random.Generator) -> tuple[ImuSamples, ImuTruth]:
    """Simulate the phone IMU over the whole drive.

    The accelerometer reads the specific force f = body_from_enu (a - g), with g = (0, 0, -9.80665)
    in ENU, so a level phone at rest reads (0, 0, -9.81). The gyroscope reads the body's
    angular rate, (0, 0, yaw rate) for the level vehicle. Each gets a bias (turn-on value plus
    random walk) and white noise.

    Args:
        trajectory: the drive (:func:`gsvloc.sim.trajectory.drive`).
        options: the IMU model.
        rng: random generator.

    Returns:
        The samples, at t = k / rate_hz for 0 <= t <= duration, and their truth.

    Raises:
        ValueError: an option is invalid (named in the message).
        TypeError: rng is not a numpy.random.Generator.

    Convention:
        Device frame FRD = body frame; m/s^2, rad/s; a right turn gives positive gz.
    """
    options.check()
    check_generator("simulate_imu", rng)
    t = _sample_times(trajectory.duration_s, options.rate_hz)
    state = trajectory.state_at(t)
    body_from_enu = np.transpose(state.enu_from_body(), (0, 2, 1))
    accel = np.einsum("nij,nj->ni", body_from_enu, state.acceleration_enu - GRAVITY_ENU_M_S2)
    gyro = np.zeros_like(accel)
    gyro[:, 2] = state.yaw_rate_rad_s
    n, dt = len(t), 1.0 / options.rate_hz

    def bias(sigma: float, walk: float) -> np.ndarray:
        start = rng.normal(0.0, sigma, size=3)
        steps = rng.normal(0.0, walk * np.sqrt(dt), size=(n, 3))
        steps[0] = 0.0
        return start + np.cumsum(steps, axis=0)

    accel_bias = bias(options.accel_bias_sigma_m_s2, options.accel_bias_walk_m_s3_sqrt_hz)
    gyro_bias = bias(options.gyro_bias_sigma_rad_s, options.gyro_bias_walk_rad_s2_sqrt_hz)
    accel_noise = rng.normal(0.0, options.accel_noise_m_s2_sqrt_hz * np.sqrt(options.rate_hz), size=(n, 3))
    gyro_noise = rng.normal(0.0, options.gyro_noise_rad_s_sqrt_hz * np.sqrt(options.rate_hz), size=(n, 3))
    samples = ImuSamples(t_s=t, accel_m_s2=accel + accel_bias + accel_noise, gyro_rad_s=gyro + gyro_bias + gyro_noise)
    return samples, ImuTruth(t_s=t, accel_m_s2=accel, gyro_rad_s=gyro, accel_bias_m_s2=accel_bias,
                             gyro_bias_rad_s=gyro_bias)


# ----------------------------------------------------------------------------------------------
# GNSS


@dataclass(frozen=True)
class GpsOptions(Options):
    """Phone GNSS in a city: correlated error, multipath bursts, dropouts, reported accuracy.

    The error is first-order Gauss-Markov per axis (stationary sigma, correlation time
    ``correlation_time_s``), typical of a phone's filtered fix in a street. Multipath bursts
    start as a Poisson process; each pushes the fix horizontally in a random direction by up to
    its magnitude, with a half-sine profile over its duration. Dropouts start as a Poisson
    process too, and drop every fix within their duration. The reported accuracy is
    ``reported_accuracy_m`` times a log-normal scatter, plus only a fraction of any multipath
    error, as phones under-report multipath.

    Convention:
        Metres, seconds; rates per minute of drive.
    """

    rate_hz: float = 1.0  # Hz, fix rate
    horizontal_sigma_m: float = 3.0  # m, 1-sigma correlated error per horizontal axis (east, north)
    vertical_sigma_m: float = 5.0  # m, 1-sigma correlated error in altitude
    correlation_time_s: float = 60.0  # s, time constant of the Gauss-Markov error
    multipath_rate_per_min: float = 0.5  # 1/min, mean rate of multipath bursts
    multipath_duration_s: float = 10.0  # s, length of each burst
    multipath_min_m: float = 5.0  # m, smallest peak horizontal error of a burst
    multipath_max_m: float = 15.0  # m, largest peak horizontal error (peaks uniform in [min, max])
    multipath_accuracy_fraction: float = 0.3  # fraction of the burst's error added to the reported accuracy
    dropout_rate_per_min: float = 0.3  # 1/min, mean rate of dropouts
    dropout_duration_s: float = 5.0  # s, length of each dropout
    reported_accuracy_m: float = 4.0  # m, median reported horizontal accuracy outside bursts
    reported_accuracy_scatter: float = 0.15  # sigma of the log of the reported accuracy (fraction)

    def check(self) -> None:
        check_number(self, "rate_hz", low=0.0, low_open=True)
        check_number(self, "horizontal_sigma_m", low=0.0)
        check_number(self, "vertical_sigma_m", low=0.0)
        check_number(self, "correlation_time_s", low=0.0, low_open=True)
        check_number(self, "multipath_rate_per_min", low=0.0)
        check_number(self, "multipath_duration_s", low=0.0, low_open=True)
        check_number(self, "multipath_min_m", low=0.0)
        check_number(self, "multipath_max_m", low=self.multipath_min_m)
        check_number(self, "multipath_accuracy_fraction", low=0.0)
        check_number(self, "dropout_rate_per_min", low=0.0)
        check_number(self, "dropout_duration_s", low=0.0, low_open=True)
        check_number(self, "reported_accuracy_m", low=0.0, low_open=True)
        check_number(self, "reported_accuracy_scatter", low=0.0)


@dataclass(frozen=True)
class GpsTruth:
    """Every nominal epoch of :func:`simulate_gps`, received or dropped, with its true error.

    Convention:
        ENU metres; the error is fix minus true antenna position.
    """

    t_s: np.ndarray  # (N,) s, every epoch k / rate_hz
    position_enu: np.ndarray  # (N, 3) m, true antenna position
    error_enu: np.ndarray  # (N, 3) m, total error (Gauss-Markov plus multipath)
    multipath_enu: np.ndarray  # (N, 3) m, the multipath part (horizontal; zero outside bursts)
    received: np.ndarray  # (N,) bool, False where a dropout removed the fix


def _gauss_markov(rng: np.random.Generator, n: int, sigma: float, dt: float, tau: float, axes: int) -> np.ndarray:
    """(n, axes) stationary first-order Gauss-Markov samples at spacing dt."""
    phi = np.exp(-dt / tau)
    kicks = rng.normal(0.0, sigma * np.sqrt(1.0 - phi ** 2), size=(n, axes))
    kicks[0] = rng.normal(0.0, sigma, size=axes)
    out = np.empty_like(kicks)
    out[0] = kicks[0]
    for k in range(1, n):
        out[k] = phi * out[k - 1] + kicks[k]
    return out


def _poisson_starts(rng: np.random.Generator, rate_per_min: float, duration_s: float,
                    event_s: float) -> np.ndarray:
    """Start times of events at rate_per_min, including those begun up to event_s before t = 0."""
    span = duration_s + event_s
    count = rng.poisson(rate_per_min / 60.0 * span)
    return rng.uniform(-event_s, duration_s, size=count)


def simulate_gps(trajectory: Trajectory, frame: LocalFrame, options: GpsOptions, rng: np.random.Generator,
                 antenna_frd_m=(0.0, 0.0, -1.2)) -> tuple[GpsFixes, GpsTruth]:
    """Simulate the phone's GNSS fixes over the whole drive.

    Args:
        trajectory: the drive.
        frame: the local ENU frame the trajectory is in; fixes are converted to WGS-84 with it.
        options: the error model.
        rng: random generator.
        antenna_frd_m: the antenna's offset from the vehicle's reference point on the ground,
            in the body's forward-right-down axes (m). A phone's antenna is the phone's position,
            e.g. the dashboard camera's.

    Returns:
        The received fixes (a dropout is missing rows) and the truth for every epoch.

    Raises:
        ValueError: an option or antenna_frd_m is invalid.
        TypeError: rng is not a numpy.random.Generator.

    Convention:
        Fix epochs t = k / rate_hz; (lat_deg, lon_deg, alt_m) on WGS-84 via ``frame.to_geodetic``;
        ``horizontal_accuracy_m`` is the reported 1-sigma horizontal accuracy in metres.
    """
    options.check()
    check_generator("simulate_gps", rng)
    lever = np.asarray(antenna_frd_m, dtype=np.float64)
    if lever.shape != (3,) or not np.all(np.isfinite(lever)):
        raise ValueError(f"simulate_gps: antenna_frd_m must be 3 finite numbers (got {antenna_frd_m!r})")
    t = _sample_times(trajectory.duration_s, options.rate_hz)
    n, dt = len(t), 1.0 / options.rate_hz
    state = trajectory.state_at(t)
    truth_enu = state.position_enu + state.enu_from_body() @ lever
    correlated = np.concatenate([
        _gauss_markov(rng, n, options.horizontal_sigma_m, dt, options.correlation_time_s, 2),
        _gauss_markov(rng, n, options.vertical_sigma_m, dt, options.correlation_time_s, 1)], axis=1)

    burst_s = options.multipath_duration_s
    starts = _poisson_starts(rng, options.multipath_rate_per_min, trajectory.duration_s, burst_s)
    peaks = rng.uniform(options.multipath_min_m, options.multipath_max_m, size=len(starts))
    bearings = rng.uniform(0.0, 2.0 * np.pi, size=len(starts))
    phase = (t[None, :] - starts[:, None]) / burst_s
    profile = np.where((phase >= 0.0) & (phase <= 1.0), np.sin(np.pi * np.clip(phase, 0.0, 1.0)), 0.0)
    multipath = np.zeros((n, 3))
    multipath[:, 0] = (peaks * np.sin(bearings)) @ profile
    multipath[:, 1] = (peaks * np.cos(bearings)) @ profile

    gap_s = options.dropout_duration_s
    gaps = _poisson_starts(rng, options.dropout_rate_per_min, trajectory.duration_s, gap_s)
    received = ~np.any((t[None, :] >= gaps[:, None]) & (t[None, :] < gaps[:, None] + gap_s), axis=0)

    accuracy = (options.reported_accuracy_m * np.exp(options.reported_accuracy_scatter * rng.normal(size=n))
                + options.multipath_accuracy_fraction * np.linalg.norm(multipath, axis=1))
    error = correlated + multipath
    lat, lon, alt = frame.to_geodetic(truth_enu[received] + error[received])
    fixes = GpsFixes(t_s=t[received], lat_deg=lat, lon_deg=lon, alt_m=alt,
                     horizontal_accuracy_m=accuracy[received])
    return fixes, GpsTruth(t_s=t, position_enu=truth_enu, error_enu=error, multipath_enu=multipath,
                           received=received)


# ----------------------------------------------------------------------------------------------
# ARKit


@dataclass(frozen=True)
class ArkitOptions(Options):
    """ARKit-style visual-inertial odometry: metric, gravity aligned, drifting in position and yaw.

    Poses come at the times of the camera poses given (the frame rate). The position drifts
    by a drift velocity per metre travelled: a 3-D first-order Gauss-Markov process in
    distance (stationary sigma ``position_drift_fraction`` per axis, correlation distance
    ``drift_correlation_m``), so over a short stretch the error grows like 1 % of the distance
    (scale and direction error) and over long ones like a random walk. Yaw drifts at a constant
    rate drawn once per session. Pitch and roll stay gravity aligned up to the white noise.

    Convention:
        Metres, degrees, minutes of drive for the yaw rate.
    """

    position_drift_fraction: float = 0.01  # m per m travelled, 1-sigma drift velocity per axis
    drift_correlation_m: float = 100.0  # m, distance over which the drift velocity decorrelates
    yaw_drift_deg_per_min: float = 1.0  # deg/min, 1-sigma of the session's constant yaw drift rate
    position_noise_m: float = 0.005  # m, 1-sigma white noise per axis on each position
    rotation_noise_deg: float = 0.05  # deg, 1-sigma white noise per axis on each attitude

    def check(self) -> None:
        check_number(self, "position_drift_fraction", low=0.0)
        check_number(self, "drift_correlation_m", low=0.0, low_open=True)
        check_number(self, "yaw_drift_deg_per_min", low=0.0)
        check_number(self, "position_noise_m", low=0.0)
        check_number(self, "rotation_noise_deg", low=0.0)


@dataclass(frozen=True)
class ArkitTruth:
    """The alignment and drift behind :func:`simulate_arkit`'s poses.

    Without noise, ``p_arkit = yaw_drift @ arkit_from_enu @ (p_enu - origin_enu) + drift``
    accumulated along the way; ``position_drift_m`` is the accumulated drift term.

    Convention:
        ARKit world axes (y up); degrees about ARKit's +y axis; metres.
    """

    arkit_from_enu: np.ndarray  # (3, 3) rotation from ENU to the ARKit world at session start
    origin_enu: np.ndarray  # (3,) m, ENU position of the ARKit world origin (the first camera centre)
    yaw_drift_deg: np.ndarray  # (N,) deg, accumulated yaw error about ARKit's +y axis
    position_drift_m: np.ndarray  # (N, 3) m, accumulated position drift in ARKit world axes


def simulate_arkit(t_s, position_enu, enu_from_cam, options: ArkitOptions,
                   rng: np.random.Generator) -> tuple[PoseSeries, ArkitTruth]:
    """Simulate ARKit's world_from_camera poses from the true phone camera poses.

    The ARKit world has its origin at the first camera centre, y up and a heading drawn
    uniformly at random. Each step's true camera displacement is rotated into it (with the
    yaw drift so far) and the drift velocity times the step length is added, so translations
    keep metric scale up to the drift.

    Args:
        t_s: (N,) times of the camera poses (s), increasing.
        position_enu: (N, 3) true camera centres in ENU (m).
        enu_from_cam: (N, 3, 3) true camera rotations, OpenCV camera axes (x right, y down,
            z forward) to ENU.
        options: the drift and noise model.
        rng: random generator.

    Returns:
        ``PoseSeries(frame="arkit")`` of world_from_camera in ARKit axes, and the truth.

    Raises:
        ValueError: an option or an input array is invalid.
        TypeError: rng is not a numpy.random.Generator.

    Convention:
        ARKit world: y up (gravity aligned), x and z horizontal; camera: x right, y up,
        z backwards, i.e. the OpenCV camera turned 180 deg about x. Quaternions (w, x, y, z).
    """
    options.check()
    check_generator("simulate_arkit", rng)
    t = np.asarray(t_s, dtype=np.float64)
    position = np.asarray(position_enu, dtype=np.float64)
    rotation = np.asarray(enu_from_cam, dtype=np.float64)
    n = len(t)
    if t.ndim != 1 or n == 0 or position.shape != (n, 3) or rotation.shape != (n, 3, 3):
        raise ValueError(f"simulate_arkit: t_s, position_enu and enu_from_cam must have shapes (N,), (N, 3) and "
                         f"(N, 3, 3) with N >= 1 (got {t.shape}, {position.shape} and {rotation.shape})")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(position)) and np.all(np.isfinite(rotation))):
        raise ValueError("simulate_arkit: t_s, position_enu and enu_from_cam must be finite")
    not_orthonormal = np.abs(np.transpose(rotation, (0, 2, 1)) @ rotation - np.eye(3)).max(axis=(1, 2)) > 1e-6
    bad = not_orthonormal | (np.linalg.det(rotation) < 0.0)
    if np.any(bad):
        raise ValueError(f"simulate_arkit: enu_from_cam[{int(np.argmax(bad))}] is not a rotation matrix")

    arkit_from_enu = _rotation_about_y(rng.uniform(0.0, 2.0 * np.pi)) @ ARKIT_FROM_ENU_NORTH
    yaw_rate_rad_s = np.radians(rng.normal(0.0, options.yaw_drift_deg_per_min)) / 60.0
    yaw_drift = yaw_rate_rad_s * (t - t[0])
    drifted_from_enu = _rotation_about_y(yaw_drift) @ arkit_from_enu

    step = np.diff(position, axis=0)
    step_m = np.linalg.norm(step, axis=1)
    sigma = options.position_drift_fraction
    phi = np.exp(-step_m / options.drift_correlation_m)
    drift_velocity = np.empty((n, 3))
    drift_velocity[0] = rng.normal(0.0, sigma, size=3)
    kicks = rng.normal(0.0, 1.0, size=(n - 1, 3)) * (sigma * np.sqrt(1.0 - phi ** 2))[:, None]
    for k in range(1, n):
        drift_velocity[k] = phi[k - 1] * drift_velocity[k - 1] + kicks[k - 1]
    drift = np.zeros((n, 3))
    drift[1:] = np.cumsum(drift_velocity[1:] * step_m[:, None], axis=0)
    arkit_step = np.einsum("nij,nj->ni", drifted_from_enu[1:], step)
    arkit_position = np.zeros((n, 3))
    arkit_position[1:] = np.cumsum(arkit_step, axis=0)
    arkit_position += drift + rng.normal(0.0, options.position_noise_m, size=(n, 3))

    world_from_cam = drifted_from_enu @ rotation @ ARKIT_CAM_FROM_CV_CAM
    jitter = exp_so3(rng.normal(0.0, np.radians(options.rotation_noise_deg), size=(n, 3)))
    poses = PoseSeries(t_s=t, position_m=arkit_position, quat_wxyz=quat_wxyz_from_rotation(world_from_cam @ jitter),
                       frame="arkit")
    return poses, ArkitTruth(arkit_from_enu=arkit_from_enu, origin_enu=position[0].copy(),
                             yaw_drift_deg=np.degrees(yaw_drift), position_drift_m=drift)


# ----------------------------------------------------------------------------------------------
# Panorama metadata


@dataclass(frozen=True)
class PanoramaErrorOptions(Options):
    """Errors of Street View panorama metadata: small Gaussian errors and a few metre-scale outliers.

    An outlier's horizontal position error has a magnitude uniform in
    [outlier_min_m, outlier_max_m] in a uniformly random direction, in place of the Gaussian
    error; its heading error is Gaussian like the others'. Altitudes are left as they are.

    Convention:
        Metres, degrees.
    """

    position_sigma_m: float = 0.5  # m, 1-sigma position error per horizontal axis
    heading_sigma_deg: float = 1.0  # deg, 1-sigma heading error
    outlier_probability: float = 0.05  # probability that a panorama's position is an outlier
    outlier_min_m: float = 2.0  # m, smallest outlier position error
    outlier_max_m: float = 5.0  # m, largest outlier position error

    def check(self) -> None:
        check_number(self, "position_sigma_m", low=0.0)
        check_number(self, "heading_sigma_deg", low=0.0)
        check_number(self, "outlier_probability", low=0.0, high=1.0)
        check_number(self, "outlier_min_m", low=0.0)
        check_number(self, "outlier_max_m", low=self.outlier_min_m)


def perturb_panoramas(true_enu, true_heading_deg, options: PanoramaErrorOptions,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Add metadata errors to true panorama poses.

    Args:
        true_enu: (N, 3) true panorama camera centres in ENU (m).
        true_heading_deg: (N,) true headings of the panoramas' centre columns (deg).
        options: the error model.
        rng: random generator.

    Returns:
        ``(noisy_enu (N, 3), noisy_heading_deg (N,) in [0, 360), is_outlier (N,) bool)``.

    Raises:
        ValueError: an option or an input array is invalid.
        TypeError: rng is not a numpy.random.Generator.

    Convention:
        ENU metres; headings clockwise from north.
    """
    options.check()
    check_generator("perturb_panoramas", rng)
    enu = np.asarray(true_enu, dtype=np.float64)
    heading = np.asarray(true_heading_deg, dtype=np.float64)
    if enu.ndim != 2 or enu.shape[1] != 3 or heading.shape != (len(enu),):
        raise ValueError(f"perturb_panoramas: true_enu and true_heading_deg must have shapes (N, 3) and (N,) "
                         f"(got {enu.shape} and {heading.shape})")
    if not (np.all(np.isfinite(enu)) and np.all(np.isfinite(heading))):
        raise ValueError("perturb_panoramas: true_enu and true_heading_deg must be finite")
    n = len(enu)
    error = rng.normal(0.0, options.position_sigma_m, size=(n, 2))
    is_outlier = rng.random(n) < options.outlier_probability
    magnitude = rng.uniform(options.outlier_min_m, options.outlier_max_m, size=n)
    bearing = rng.uniform(0.0, 2.0 * np.pi, size=n)
    outlier_error = magnitude[:, None] * np.stack([np.sin(bearing), np.cos(bearing)], axis=1)
    error = np.where(is_outlier[:, None], outlier_error, error)
    noisy_enu = enu.copy()
    noisy_enu[:, :2] += error
    noisy_heading = _heading_in_0_360(heading + rng.normal(0.0, options.heading_sigma_deg, size=n))
    return noisy_enu, noisy_heading, is_outlier
