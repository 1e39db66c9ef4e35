"""Strapdown INS and an error-state EKF that fuses GNSS, street-view fixes, speed and VO/AR motion.

The nominal state is ``enu_from_body`` (quaternion w, x, y, z), position and
velocity in a local ENU frame, and gyroscope and accelerometer biases (the
paper's [q0 q1 q2 q3 pN pE vN vE] plus the vertical channel and the biases).
The filter's error state is 15-dimensional: ENU attitude error (rad),
position (m), velocity (m/s), gyro bias (rad/s), accel bias (m/s^2), with
``R_true = Exp(dtheta) R_est``.

Prediction runs at IMU rate from trapezoidal delta-angles and delta-velocities
of consecutive samples. Every update is gated by its Mahalanobis distance
against a chi-square quantile; a rejected update is reported, not applied.
The covariance update is Joseph's form and is symmetrised after every step;
the quaternion is renormalised.

Convention:
    Local ENU about ``LocalizerOptions``' origin (metres). Body axes are the
    device's: x forward, y right, z down (FRD). Specific force in m/s^2
    (at rest, level: (0, 0, -9.81) in FRD), rates in rad/s. Gravity is
    (0, 0, -g) in ENU; the Earth's rotation is neglected (below the gyro noise
    of phone-grade IMUs over minutes). Heading is clockwise from north.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np

from gsvloc._options import Options, check_number

GRAVITY_M_S2 = 9.80665


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _exp(phi: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(phi))
    k = _skew(phi)
    if angle < 1e-9:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + math.sin(angle) / angle * k + (1.0 - math.cos(angle)) / angle**2 * k @ k


def _orthonormalize(r: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(r)
    return u @ vt


# FRD body axes in an ENU world at heading 0, level: x forward = north, y right = east, z down.
_ENU_FROM_FRD_NORTH = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def enu_from_body(heading_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """The rotation of FRD body axes into ENU for a heading (clockwise from north), pitch (nose up) and roll."""
    h, p, r = np.radians([heading_deg, pitch_deg, roll_deg])
    # NED from body, yaw-pitch-roll (aerospace), then ENU from NED.
    cz, sz, cy, sy, cx, sx = np.cos(h), np.sin(h), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    ned_from_body = np.array([
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx]])
    enu_from_ned = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return enu_from_ned @ ned_from_body


def heading_deg_of(enu_from_body_rotation: np.ndarray) -> float:
    """Heading of the body's x axis, clockwise from north, in [0, 360)."""
    forward = enu_from_body_rotation[:, 0]
    return math.degrees(math.atan2(forward[0], forward[1])) % 360.0


@dataclass(frozen=True)
class InsOptions(Options):
    """Noise and gating of the INS/EKF, in physical units.

    Convention:
        Continuous-time white-noise densities and bias random walks; 1-sigma initial
        uncertainties; gate probabilities of the chi-square test.
    """

    gyro_noise_rad_s_sqrt_hz: float = 2e-3  # angular random walk (phone MEMS)
    accel_noise_m_s2_sqrt_hz: float = 2e-2  # velocity random walk
    gyro_bias_walk_rad_s2_sqrt_hz: float = 2e-5  # gyro bias random walk
    accel_bias_walk_m_s3_sqrt_hz: float = 2e-4  # accel bias random walk
    init_attitude_sigma_deg: float = 2.0  # roll and pitch at start
    init_heading_sigma_deg: float = 10.0  # heading at start
    init_position_sigma_m: float = 5.0
    init_velocity_sigma_m_s: float = 1.0
    init_gyro_bias_sigma_rad_s: float = 5e-3
    init_accel_bias_sigma_m_s2: float = 0.2
    vertical_sigma_factor: float = 3.0  # GNSS vertical sigma = this times the horizontal accuracy
    nonholonomic_sigma_m_s: float = 0.3  # lateral and vertical body velocity of a car; 0 disables the constraint
    speed_sigma_m_s: float = 0.5  # vehicle speed (CAN) sigma (wheel-speed scale errors included)
    max_update_rate_hz: float = 5.0  # speed and constraint updates at most this often: their errors are correlated
    gate_probability: float = 0.999  # chi-square quantile of the gate; 1 disables gating
    max_dt_s: float = 0.1  # a larger gap between IMU samples is bridged in steps no longer than this

    def check(self) -> None:
        for name in ("gyro_noise_rad_s_sqrt_hz", "accel_noise_m_s2_sqrt_hz", "gyro_bias_walk_rad_s2_sqrt_hz",
                     "accel_bias_walk_m_s3_sqrt_hz", "init_attitude_sigma_deg", "init_heading_sigma_deg",
                     "init_position_sigma_m", "init_velocity_sigma_m_s", "init_gyro_bias_sigma_rad_s",
                     "init_accel_bias_sigma_m_s2", "vertical_sigma_factor", "speed_sigma_m_s", "max_dt_s"):
            check_number(self, name, low=0.0, low_open=True)
        check_number(self, "nonholonomic_sigma_m_s", low=0.0)
        check_number(self, "max_update_rate_hz", low=0.0, low_open=True)
        check_number(self, "gate_probability", low=0.0, high=1.0, low_open=True)


@functools.lru_cache(maxsize=None)
def _chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile of the gate, once per (probability, dof)."""
    if probability >= 1.0:
        return math.inf
    # Wilson-Hilferty approximation, accurate to ~1% for these tails.
    z = NormalDist().inv_cdf(probability)
    return dof * (1.0 - 2.0 / (9.0 * dof) + z * math.sqrt(2.0 / (9.0 * dof))) ** 3


@dataclass
class UpdateReport:
    """One measurement update: what it was, its Mahalanobis distance squared and whether it was applied."""

    t_s: float
    kind: str
    nis: float
    accepted: bool


@dataclass
class InsEkf:
    """The error-state EKF. Build with :meth:`start`, then :meth:`predict` and the ``update_*`` methods.

    Attributes:
        t_s: time of the state.
        rotation: (3, 3) enu_from_body.
        position_m, velocity_m_s: (3,) ENU.
        gyro_bias_rad_s, accel_bias_m_s2: (3,) body-frame biases.
        covariance: (15, 15) error-state covariance.
        reports: every update, accepted or rejected.
    """

    options: InsOptions
    t_s: float
    rotation: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    gyro_bias_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    covariance: np.ndarray = field(default_factory=lambda: np.eye(15))
    reports: list[UpdateReport] = field(default_factory=list)

    @classmethod
    def start(cls, t_s: float, position_m, velocity_m_s, heading_deg: float, accel_m_s2=None,
              options: InsOptions | None = None) -> InsEkf:
        """A filter at rest or moving steadily: roll and pitch from the mean specific force (if given).

        Args:
            t_s: the start time.
            position_m, velocity_m_s: (3,) initial ENU position and velocity.
            heading_deg: initial heading of the body x axis (e.g. the GNSS course).
            accel_m_s2: (N, 3) specific-force samples around the start (levelling), or None (level).
            options: :class:`InsOptions`.
        """
        options = options or InsOptions()
        options.check()
        pitch = roll = 0.0
        if accel_m_s2 is not None:
            f = np.mean(np.asarray(accel_m_s2, np.float64).reshape(-1, 3), axis=0)
            # At steady motion f = -g in body axes: FRD (0, 0, -g) when level.
            pitch = math.degrees(math.atan2(f[0], math.hypot(f[1], f[2])))
            roll = math.degrees(math.atan2(-f[1], -f[2]))
        p = np.zeros((15, 15))
        att = math.radians(options.init_attitude_sigma_deg) ** 2
        p[0:3, 0:3] = np.diag([att, att, math.radians(options.init_heading_sigma_deg) ** 2])
        p[3:6, 3:6] = np.eye(3) * options.init_position_sigma_m ** 2
        p[6:9, 6:9] = np.eye(3) * options.init_velocity_sigma_m_s ** 2
        p[9:12, 9:12] = np.eye(3) * options.init_gyro_bias_sigma_rad_s ** 2
        p[12:15, 12:15] = np.eye(3) * options.init_accel_bias_sigma_m_s2 ** 2
        return cls(options, float(t_s), enu_from_body(heading_deg, pitch, roll), np.asarray(position_m, float).copy(),
                   np.asarray(velocity_m_s, float).copy(), covariance=p)

    # ------------------------------------------------------------------ prediction

    def predict(self, t_s: float, gyro_a, gyro_b, accel_a, accel_b) -> None:
        """Propagate from ``self.t_s`` to ``t_s`` with two consecutive IMU samples (trapezoid rule).

        A gap longer than ``max_dt_s`` is bridged in equal sub-steps with the same samples.
        """
        dt_total = float(t_s) - self.t_s
        if not math.isfinite(dt_total) or dt_total <= 0.0:
            raise ValueError(f"InsEkf.predict: time must increase (from {self.t_s} to {t_s})")
        wa, wb = np.asarray(gyro_a, float), np.asarray(gyro_b, float)
        fa, fb = np.asarray(accel_a, float), np.asarray(accel_b, float)
        steps = max(1, math.ceil(dt_total / self.options.max_dt_s))
        dt = dt_total / steps
        o = self.options
        q = np.zeros((15, 15))
        q[0:3, 0:3] = np.eye(3) * o.gyro_noise_rad_s_sqrt_hz ** 2 * dt
        q[6:9, 6:9] = np.eye(3) * o.accel_noise_m_s2_sqrt_hz ** 2 * dt
        q[9:12, 9:12] = np.eye(3) * o.gyro_bias_walk_rad_s2_sqrt_hz ** 2 * dt
        q[12:15, 12:15] = np.eye(3) * o.accel_bias_walk_m_s3_sqrt_hz ** 2 * dt
        g = np.array([0.0, 0.0, -GRAVITY_M_S2])
        for _ in range(steps):
            d_theta = 0.5 * (wa + wb) * dt - self.gyro_bias_rad_s * dt
            d_vel = 0.5 * (fa + fb) * dt - self.accel_bias_m_s2 * dt
            r0 = self.rotation
            r1 = _orthonormalize(r0 @ _exp(d_theta))
            r_mid = r0 @ _exp(0.5 * d_theta)  # only used within this step
            v0 = self.velocity_m_s
            v1 = v0 + r_mid @ d_vel + g * dt
            self.position_m = self.position_m + 0.5 * (v0 + v1) * dt
            self.velocity_m_s = v1
            self.rotation = r1
            f_enu = r_mid @ (d_vel / dt)
            a = np.zeros((15, 15))
            a[0:3, 9:12] = -r_mid
            a[3:6, 6:9] = np.eye(3)
            a[6:9, 0:3] = -_skew(f_enu)
            a[6:9, 12:15] = -r_mid
            phi = np.eye(15) + a * dt + 0.5 * (a @ a) * dt * dt
            self.covariance = phi @ self.covariance @ phi.T + q
            self.covariance = 0.5 * (self.covariance + self.covariance.T)
        self.t_s = float(t_s)

    # ------------------------------------------------------------------ updates

    def _update(self, kind: str, y: np.ndarray, h: np.ndarray, r: np.ndarray) -> UpdateReport:
        s = h @ self.covariance @ h.T + r
        s = 0.5 * (s + s.T)
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            report = UpdateReport(self.t_s, kind, math.inf, False)
            self.reports.append(report)
            return report
        nis = float(y @ s_inv @ y)
        gate = _chi2_quantile(self.options.gate_probability, len(y))
        if not math.isfinite(nis) or nis > gate:
            report = UpdateReport(self.t_s, kind, nis, False)
            self.reports.append(report)
            return report
        k = self.covariance @ h.T @ s_inv
        dx = k @ y
        i_kh = np.eye(15) - k @ h
        self.covariance = i_kh @ self.covariance @ i_kh.T + k @ r @ k.T  # Joseph form
        self.covariance = 0.5 * (self.covariance + self.covariance.T)
        self.rotation = _orthonormalize(_exp(dx[0:3]) @ self.rotation)
        self.position_m = self.position_m + dx[3:6]
        self.velocity_m_s = self.velocity_m_s + dx[6:9]
        self.gyro_bias_rad_s = self.gyro_bias_rad_s + dx[9:12]
        self.accel_bias_m_s2 = self.accel_bias_m_s2 + dx[12:15]
        report = UpdateReport(self.t_s, kind, nis, True)
        self.reports.append(report)
        return report

    def update_position(self, position_m, covariance_m2, kind: str = "gps") -> UpdateReport:
        """A position fix (GNSS, or a street-view fix's centre) with its (3, 3) or (2, 2) ENU covariance."""
        z = np.asarray(position_m, float)
        c = np.asarray(covariance_m2, float)
        n = len(z)
        if n not in (2, 3) or c.shape != (n, n) or not (np.all(np.isfinite(z)) and np.all(np.isfinite(c))):
            raise ValueError(f"InsEkf.update_position: position (2,) or (3,) with a matching finite covariance "
                             f"(got {z.shape} and {c.shape})")
        h = np.zeros((n, 15))
        h[:, 3:3 + n] = np.eye(n)
        return self._update(kind, z - self.position_m[:n], h, c)

    def update_gps(self, position_m, horizontal_accuracy_m: float) -> UpdateReport:
        """A GNSS fix: ENU position with its 1-sigma horizontal accuracy (vertical: a multiple of it)."""
        s = float(horizontal_accuracy_m)
        v = (self.options.vertical_sigma_factor * s) ** 2
        return self.update_position(position_m, np.diag([s * s, s * s, v]), "gps")

    def update_heading(self, heading_deg: float, sigma_deg: float, kind: str = "heading") -> UpdateReport:
        """The heading of the body x axis (e.g. from a street-view fix and the camera mount)."""
        forward = self.rotation[:, 0]
        predicted = math.degrees(math.atan2(forward[0], forward[1]))
        y = np.array([math.radians((heading_deg - predicted + 180.0) % 360.0 - 180.0)])
        # A rotation dtheta_z about ENU up turns the heading by -dtheta_z (heading is clockwise).
        h = np.zeros((1, 15))
        e, n = forward[0], forward[1]
        horizontal = e * e + n * n
        if horizontal < 1e-9:
            raise ValueError("InsEkf.update_heading: the body x axis is vertical")
        # d(heading)/d(dtheta) = d atan2(e, n) / d(forward) . (dtheta x forward)
        grad = np.array([n, -e, 0.0]) / horizontal
        h[0, 0:3] = -grad @ _skew(forward)
        return self._update(kind, y, h, np.array([[math.radians(sigma_deg) ** 2]]))

    def update_body_velocity(self, velocity_body_m_s, sigma_m_s, kind: str) -> UpdateReport:
        """Velocity in body axes (e.g. speed along x; zero lateral and vertical): ``z = R^T v``."""
        z = np.asarray(velocity_body_m_s, float)
        sig = np.broadcast_to(np.asarray(sigma_m_s, float), z.shape)
        rows = [i for i in range(3) if math.isfinite(z[i])]
        rt = self.rotation.T
        predicted = rt @ self.velocity_m_s
        h = np.zeros((3, 15))
        # R_true^T v = R^T Exp(-dtheta) v ~ R^T v + R^T [v]x dtheta
        h[:, 0:3] = rt @ _skew(self.velocity_m_s)
        h[:, 6:9] = rt
        idx = np.array(rows)
        return self._update(kind, (z - predicted)[idx], h[idx], np.diag(sig[idx] ** 2))

    def update_speed(self, speed_m_s: float) -> UpdateReport:
        """Vehicle speed (CAN) along the body x axis, with zero lateral/vertical velocity when enabled."""
        o = self.options
        if o.nonholonomic_sigma_m_s > 0:
            return self.update_body_velocity([speed_m_s, 0.0, 0.0],
                                             [o.speed_sigma_m_s, o.nonholonomic_sigma_m_s, o.nonholonomic_sigma_m_s],
                                             "speed")
        return self.update_body_velocity([speed_m_s, math.nan, math.nan], o.speed_sigma_m_s, "speed")

    def update_nonholonomic(self) -> UpdateReport:
        """A car does not slide sideways or jump: zero lateral and vertical body velocity."""
        s = self.options.nonholonomic_sigma_m_s
        return self.update_body_velocity([math.nan, 0.0, 0.0], s, "nonholonomic")


@dataclass(frozen=True)
class FusedTrack:
    """The filter's output at IMU rate.

    Attributes:
        t_s: (N,) times.
        position_m, velocity_m_s: (N, 3) ENU.
        heading_deg: (N,) heading of the body x axis.
        position_sigma_m: (N, 3) 1-sigma of the ENU position.
        reports: every update, accepted or rejected.
    """

    t_s: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    heading_deg: np.ndarray
    position_sigma_m: np.ndarray
    reports: list[UpdateReport]

    def position_at(self, t_s) -> np.ndarray:
        """ENU positions at times ``t_s`` (linear interpolation; NaN outside the track)."""
        t = np.asarray(t_s, float)
        out = np.stack([np.interp(t, self.t_s, self.position_m[:, i], left=np.nan, right=np.nan) for i in range(3)],
                       axis=-1)
        return out

    def rejected(self, kind: str | None = None) -> list[UpdateReport]:
        return [r for r in self.reports if not r.accepted and (kind is None or r.kind == kind)]


def fuse_imu_gnss(imu, gps, frame, *, course=None, speed=None, options: InsOptions | None = None,
                  gps_outage_s: tuple[float, float] | None = None, gps_latency_s: float = 0.0) -> FusedTrack:
    """Run the INS/EKF over an IMU log with GNSS fixes (and optionally vehicle speed).

    The filter starts at the first GNSS fix: position from the fix, heading and
    velocity from the GNSS course at that time (when given and faster than 2 m/s),
    roll and pitch from the mean specific force of the first second. IMU samples that
    are not finite or not after the previous one are skipped.

    Args:
        imu: :class:`gsvloc.types.ImuSamples` (device FRD axes).
        gps: :class:`gsvloc.types.GpsFixes`.
        frame: the :class:`gsvloc.LocalFrame` of the ENU coordinates.
        course: an object with ``t_s``, ``speed_m_s`` and ``bearing_deg`` (GNSS course), or None.
        speed: an object with ``t_s`` and ``speed_m_s`` (e.g. CAN speed), or None.
        options: :class:`InsOptions`.
        gps_outage_s: ``(t0, t1)``: GNSS fixes in this time span are dropped.
        gps_latency_s: a fix logged at ``t`` is the position at ``t - gps_latency_s``; it is
            carried forward with the filter's velocity before the update (0: none).

    Returns:
        A :class:`FusedTrack` from the first fix to the end of the IMU log.
    """
    options = options or InsOptions()
    options.check()
    fix_enu = frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m)
    keep = np.ones(len(gps.t_s), bool)
    if gps_outage_s is not None:
        keep &= ~((gps.t_s >= gps_outage_s[0]) & (gps.t_s <= gps_outage_s[1]))
    t_imu = np.asarray(imu.t_s, float)
    good = np.all(np.isfinite(imu.accel_m_s2), axis=1) & np.all(np.isfinite(imu.gyro_rad_s), axis=1) & \
        np.isfinite(t_imu)
    first = int(np.searchsorted(t_imu, gps.t_s[0]))
    if first >= len(t_imu) - 1:
        raise ValueError("fuse_imu_gnss: no IMU samples after the first GNSS fix")
    t0 = float(t_imu[first])
    heading, velocity = 0.0, np.zeros(3)
    if course is not None and len(course.t_s):
        j = int(np.clip(np.searchsorted(course.t_s, t0), 0, len(course.t_s) - 1))
        if course.speed_m_s[j] > 2.0:
            heading = float(course.bearing_deg[j])
            b = math.radians(heading)
            velocity = course.speed_m_s[j] * np.array([math.sin(b), math.cos(b), 0.0])
    level = good & (t_imu >= t0) & (t_imu <= t0 + 1.0)
    ekf = InsEkf.start(t0, fix_enu[0], velocity, heading, imu.accel_m_s2[level] if level.any() else None, options)
    gps_i = int(np.searchsorted(gps.t_s, t0, side="right"))
    speed_i = 0 if speed is None else int(np.searchsorted(speed.t_s, t0, side="right"))
    ts, pos, vel, head, sig = [t0], [ekf.position_m.copy()], [ekf.velocity_m_s.copy()], \
        [heading_deg_of(ekf.rotation)], [np.sqrt(np.diag(ekf.covariance)[3:6])]
    prev = first
    last_constraint = -math.inf
    for k in range(first + 1, len(t_imu)):
        if not good[k] or t_imu[k] <= ekf.t_s:
            continue
        ekf.predict(t_imu[k], imu.gyro_rad_s[prev], imu.gyro_rad_s[k], imu.accel_m_s2[prev], imu.accel_m_s2[k])
        prev = k
        while gps_i < len(gps.t_s) and gps.t_s[gps_i] <= t_imu[k]:
            if keep[gps_i]:
                ekf.update_gps(fix_enu[gps_i] + ekf.velocity_m_s * gps_latency_s, gps.horizontal_accuracy_m[gps_i])
            gps_i += 1
        due = ekf.t_s >= last_constraint + 1.0 / options.max_update_rate_hz
        if speed is not None:
            latest = math.nan
            while speed_i < len(speed.t_s) and speed.t_s[speed_i] <= t_imu[k]:
                latest = float(speed.speed_m_s[speed_i])
                speed_i += 1
            if due and math.isfinite(latest):
                ekf.update_speed(latest)
                last_constraint = ekf.t_s
        elif options.nonholonomic_sigma_m_s > 0 and due:
            ekf.update_nonholonomic()
            last_constraint = ekf.t_s
        ts.append(ekf.t_s)
        pos.append(ekf.position_m.copy())
        vel.append(ekf.velocity_m_s.copy())
        head.append(heading_deg_of(ekf.rotation))
        sig.append(np.sqrt(np.diag(ekf.covariance)[3:6]))
    return FusedTrack(np.array(ts), np.array(pos), np.array(vel), np.array(head), np.array(sig), ekf.reports)


@dataclass(frozen=True)
class CleaningReport:
    """What :func:`clean_samples` dropped from a raw sensor log."""

    num_input: int
    num_non_finite: int  # rows with a NaN or inf
    num_duplicates: int  # rows with the time of an earlier kept row
    num_out_of_order: int  # rows earlier than the row before them
    kept: np.ndarray  # (num_input,) bool

    @property
    def num_kept(self) -> int:
        return int(self.kept.sum())


def clean_samples(t_s, *columns) -> CleaningReport:
    """Which rows of a raw log to keep so that times strictly increase and every value is finite.

    Rows are dropped, never reordered or interpolated: a row with a non-finite time or
    value; a row whose time equals the last kept time (a duplicate); a row whose time
    is earlier than the last kept time (out of order, e.g. a late packet).

    Args:
        t_s: (N,) times.
        columns: arrays with N rows (e.g. accel (N, 3), gyro (N, 3)).

    Returns:
        A :class:`CleaningReport` whose ``kept`` mask selects the rows.

    Raises:
        ValueError: a column with another number of rows.
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    n = len(t)
    finite = np.isfinite(t)
    for i, c in enumerate(columns):
        a = np.asarray(c, dtype=np.float64)
        if a.shape[:1] != (n,):
            raise ValueError(f"clean_samples: column {i} has {a.shape[:1]} rows, t_s has {n}")
        finite &= np.all(np.isfinite(a.reshape(n, -1)), axis=1)
    kept = np.zeros(n, bool)
    duplicates = out_of_order = 0
    last = -math.inf
    for i in np.flatnonzero(finite):
        if t[i] > last:
            kept[i] = True
            last = t[i]
        elif t[i] == last:
            duplicates += 1
        else:
            out_of_order += 1
    return CleaningReport(n, int(n - finite.sum()), duplicates, out_of_order, kept)


__all__ = ["CleaningReport", "GRAVITY_M_S2", "FusedTrack", "InsEkf", "InsOptions", "UpdateReport", "clean_samples", "enu_from_body",
           "fuse_imu_gnss", "heading_deg_of"]
