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
from gsvloc.geometry import (
    ENU_FROM_NED,
    enu_from_body,
    exp_so3,
    heading_deg_of,
    nearest_rotation,
    quat_wxyz_from_rotation,
    skew,
)

GRAVITY_M_S2 = 9.80665


_exp = exp_so3  # the former private name, still used by tests/test_ins.py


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
    max_rejections: int = 3  # after this many position fixes of one kind rejected with no position fix of any
    # kind accepted in between, the next one resets: the position and velocity covariance is inflated by its
    # innovation first (0: never)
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
        check_number(self, "max_rejections", low=0, integer=True)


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
    reset: bool = False  # applied after max_rejections rejections in a row, with the covariance inflated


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
    rejections_in_a_row: dict[str, int] = field(default_factory=dict)

    @classmethod
    def start(cls, t_s: float, position_m, velocity_m_s, heading_deg: float, accel_m_s2=None,
              options: InsOptions | None = None, forward_accel_m_s2: float = 0.0) -> InsEkf:
        """A filter at rest or moving steadily: roll and pitch from the mean specific force (if given).

        While the vehicle speeds up or brakes, the specific force leans by its forward
        acceleration (about 9 deg at 1.5 m/s^2): give that acceleration (e.g. from the
        change of the GNSS or CAN speed over the samples) as ``forward_accel_m_s2``. It is
        taken off the forward axis before levelling, and half of it is added to the
        roll/pitch sigma, as the uncertainty of that correction.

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
        tilt_sigma = math.radians(options.init_attitude_sigma_deg)
        if accel_m_s2 is not None:
            f = np.mean(np.asarray(accel_m_s2, np.float64).reshape(-1, 3), axis=0)
            f[0] -= forward_accel_m_s2
            tilt_sigma = math.hypot(tilt_sigma, 0.5 * abs(forward_accel_m_s2) / GRAVITY_M_S2)
            # At steady motion f = -g in body axes: FRD (0, 0, -g) when level.
            pitch = math.degrees(math.atan2(f[0], math.hypot(f[1], f[2])))
            roll = math.degrees(math.atan2(-f[1], -f[2]))
        p = np.zeros((15, 15))
        p[0:3, 0:3] = np.diag([tilt_sigma ** 2, tilt_sigma ** 2, math.radians(options.init_heading_sigma_deg) ** 2])
        p[3:6, 3:6] = np.eye(3) * options.init_position_sigma_m ** 2
        p[6:9, 6:9] = np.eye(3) * options.init_velocity_sigma_m_s ** 2
        p[9:12, 9:12] = np.eye(3) * options.init_gyro_bias_sigma_rad_s ** 2
        p[12:15, 12:15] = np.eye(3) * options.init_accel_bias_sigma_m_s2 ** 2
        return cls(options, float(t_s), enu_from_body(heading_deg, pitch, roll), np.asarray(position_m, float).copy(),
                   np.asarray(velocity_m_s, float).copy(), covariance=p)

    @property
    def quat_wxyz(self) -> np.ndarray:
        """The attitude ``enu_from_body`` as a unit quaternion (w, x, y, z), w >= 0.

        The attitude is kept as a rotation matrix, re-orthonormalised after every step
        and update (the matrix form of renormalising the quaternion).
        """
        return quat_wxyz_from_rotation(self.rotation)

    def paper_state(self) -> np.ndarray:
        """The paper's state [q0 q1 q2 q3 pN pE vN vE]: the quaternion of ``ned_from_body``, NED position, velocity."""
        q = quat_wxyz_from_rotation(ENU_FROM_NED @ self.rotation)  # the swap is its own inverse: ned_from_enu
        p, v = self.position_m, self.velocity_m_s
        return np.array([*q, p[1], p[0], v[1], v[0]])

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
            r1 = nearest_rotation(r0 @ exp_so3(d_theta))
            r_mid = r0 @ exp_so3(0.5 * d_theta)  # only used within this step
            v0 = self.velocity_m_s
            v1 = v0 + r_mid @ d_vel + g * dt
            self.position_m = self.position_m + 0.5 * (v0 + v1) * dt
            self.velocity_m_s = v1
            self.rotation = r1
            f_enu = r_mid @ (d_vel / dt)
            a = np.zeros((15, 15))
            a[0:3, 9:12] = -r_mid
            a[3:6, 6:9] = np.eye(3)
            a[6:9, 0:3] = -skew(f_enu)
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
        self.rotation = nearest_rotation(exp_so3(dx[0:3]) @ self.rotation)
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
        y = z - self.position_m[:n]
        limit = self.options.max_rejections
        if limit and self.rejections_in_a_row.get(kind, 0) >= limit:
            # The fixes keep disagreeing with the state: the state is what is wrong. Make room for
            # this fix (and the velocity that led astray), then update as usual.
            self.covariance[3:3 + n, 3:3 + n] += np.outer(y, y) + c
            self.covariance[6:9, 6:9] += np.eye(3) * (float(y @ y) / 4.0 + 1.0)
            report = self._update(kind, y, h, c)
            report.reset = True
        else:
            report = self._update(kind, y, h, c)
        if report.accepted:
            # Any accepted position fix says the state is fine: earlier rejections were the fixes' fault.
            self.rejections_in_a_row.clear()
        else:
            self.rejections_in_a_row[kind] = self.rejections_in_a_row.get(kind, 0) + 1
        return report

    def update_gps(self, position_m, horizontal_accuracy_m: float) -> UpdateReport:
        """A GNSS fix: ENU position with its 1-sigma horizontal accuracy (vertical: a multiple of it)."""
        s = float(horizontal_accuracy_m)
        v = (self.options.vertical_sigma_factor * s) ** 2
        return self.update_position(position_m, np.diag([s * s, s * s, v]), "gps")

    def update_heading(self, heading_deg: float, sigma_deg: float, kind: str = "heading") -> UpdateReport:
        """The heading of the body x axis (e.g. from a street-view fix and the camera mount)."""
        forward = self.rotation[:, 0]
        predicted = heading_deg_of(self.rotation)
        y = np.array([math.radians((heading_deg - predicted + 180.0) % 360.0 - 180.0)])
        # A rotation dtheta_z about ENU up turns the heading by -dtheta_z (heading is clockwise).
        h = np.zeros((1, 15))
        e, n = forward[0], forward[1]
        horizontal = e * e + n * n
        if horizontal < 1e-9:
            raise ValueError("InsEkf.update_heading: the body x axis is vertical")
        # d(heading)/d(dtheta) = d atan2(e, n) / d(forward) . (dtheta x forward)
        grad = np.array([n, -e, 0.0]) / horizontal
        h[0, 0:3] = -grad @ skew(forward)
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
        h[:, 0:3] = rt @ skew(self.velocity_m_s)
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


def course_from_fixes(gps, frame, *, min_baseline_m: float = 10.0, max_span_s: float = 10.0):
    """A GNSS course over ground from the fixes themselves, for logs without one.

    Each fix gets the bearing and speed of the displacement from the latest earlier fix
    at least ``min_baseline_m`` away (and at most ``max_span_s`` earlier); fixes without
    one get speed 0 (and bearing 0), which the filter treats as "course unknown".
    Differencing cancels most of a receiver's slowly varying error.

    Returns:
        A :class:`gsvloc.readers.GnssCourse` row-aligned with ``gps``.
    """
    from gsvloc.readers import GnssCourse

    enu = frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m)[:, :2]
    t = np.asarray(gps.t_s, float)
    speed, bearing = np.zeros(len(t)), np.zeros(len(t))
    j = 0
    for i in range(len(t)):
        # the latest earlier fix far enough away: scan back from i
        k = i - 1
        while k >= j and np.hypot(*(enu[i] - enu[k])) < min_baseline_m:
            k -= 1
        while j < i and t[i] - t[j] > max_span_s:
            j += 1
        if k >= j and t[i] - t[k] <= max_span_s:
            d = enu[i] - enu[k]
            speed[i] = float(np.hypot(*d)) / (t[i] - t[k])
            bearing[i] = math.degrees(math.atan2(d[0], d[1])) % 360.0
    return GnssCourse(t.copy(), speed, bearing)


MIN_START_SPEED_M_S = 2.0  # a course below this speed gives no heading to start from


class InsRunner:
    """The filter over an IMU log with GNSS (and speed), advanced in time by the caller.

    :func:`fuse_imu_gnss` runs it over a whole log; :func:`gsvloc.localize_sequence`
    stops it at every camera frame to add street-view and VO updates.

    The filter starts at the first GNSS fix whose course is faster than 2 m/s: position
    from the fix, heading and velocity from the course, roll and pitch from the mean
    specific force of the next second. Without a course, it is derived from the fixes
    (:func:`course_from_fixes`). IMU samples that are not finite or not after the
    previous one are skipped. ``advance(t)`` predicts to exactly ``t`` (with the IMU
    interpolated there) and applies the GNSS and speed data up to ``t``.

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
        record: keep the state after every IMU sample (for :class:`FusedTrack`).
        heading_at: ``(t_s, heading_deg)``: a heading known at ``t_s`` (e.g. from a
            street-view fix while the vehicle stands). The filter then starts at the last
            fix at or before ``t_s`` with that heading, and at rest unless the course there
            is faster than 2 m/s.
    """

    def __init__(self, imu, gps, frame, *, course=None, speed=None, options: InsOptions | None = None,
                 gps_outage_s: tuple[float, float] | None = None, gps_latency_s: float = 0.0,
                 record: bool = False, heading_at: tuple[float, float] | None = None) -> None:
        options = options or InsOptions()
        options.check()
        if len(gps.t_s) == 0:
            raise ValueError("InsRunner: no GNSS fix to start from")
        if not math.isfinite(gps_latency_s) or not 0.0 <= gps_latency_s < 5.0:
            raise ValueError(f"InsRunner: gps_latency_s must be in [0, 5) s (got {gps_latency_s!r})")
        self.options = options
        self.gps, self.speed, self.gps_latency_s = gps, speed, float(gps_latency_s)
        self.fix_enu = frame.to_enu(gps.lat_deg, gps.lon_deg, gps.alt_m).reshape(-1, 3)
        self.gps_keep = np.ones(len(gps.t_s), bool)
        if gps_outage_s is not None:
            t0, t1 = (float(v) for v in gps_outage_s)
            if not (math.isfinite(t0) and math.isfinite(t1) and t0 <= t1):
                raise ValueError(f"InsRunner: gps_outage_s must be (t0, t1) with t0 <= t1 (got {gps_outage_s!r})")
            self.gps_keep &= ~((gps.t_s >= t0) & (gps.t_s <= t1))
        if course is None or len(course.t_s) == 0:
            k = self.gps_keep  # fixes dropped by the outage give no course either
            course = course_from_fixes(type(gps)(gps.t_s[k], gps.lat_deg[k], gps.lon_deg[k], gps.alt_m[k],
                                                 gps.horizontal_accuracy_m[k]), frame)
        self.imu_t = np.asarray(imu.t_s, float)
        self.gyro, self.accel = np.asarray(imu.gyro_rad_s, float), np.asarray(imu.accel_m_s2, float)
        self.good = np.all(np.isfinite(self.accel), axis=1) & np.all(np.isfinite(self.gyro), axis=1) & \
            np.isfinite(self.imu_t)
        kept = np.flatnonzero(self.gps_keep)

        def course_at(i: int) -> int | None:
            """The course row of fix i when it is fast enough to give a heading."""
            j = int(np.clip(np.searchsorted(course.t_s, gps.t_s[i]), 0, len(course.t_s) - 1))
            ok = course.speed_m_s[j] > MIN_START_SPEED_M_S and abs(course.t_s[j] - gps.t_s[i]) <= 1.0
            return j if ok else None

        if heading_at is not None:
            # The last kept fix at or before the heading's time (else the first after it).
            t_heading, heading = float(heading_at[0]), float(heading_at[1])
            if not (math.isfinite(t_heading) and math.isfinite(heading)):
                raise ValueError(f"InsRunner: heading_at must be (t_s, heading_deg), finite (got {heading_at!r})")
            if not len(kept):
                raise ValueError("InsRunner: no GNSS fix to start the filter from")
            before = kept[gps.t_s[kept] <= t_heading]
            i = int(before[-1] if len(before) else kept[0])
            j = course_at(i)
            speed0 = float(course.speed_m_s[j]) if j is not None else 0.0  # slower than 2 m/s: at rest
        else:
            # The first usable fix: kept, with a course fast enough for a heading.
            start = next(((int(i), j) for i in kept if (j := course_at(int(i))) is not None), None)
            if start is None:
                raise ValueError("InsRunner: no GNSS fix with a course faster than 2 m/s to start the filter from")
            i, j = start
            heading, speed0 = float(course.bearing_deg[j]), float(course.speed_m_s[j])
        first = int(np.searchsorted(self.imu_t, gps.t_s[i]))
        while first < len(self.imu_t) and not self.good[first]:
            first += 1
        if first >= len(self.imu_t) - 1:
            raise ValueError("InsRunner: no IMU samples after the first usable GNSS fix")
        t0 = float(self.imu_t[first])
        b = math.radians(heading)
        velocity = speed0 * np.array([math.sin(b), math.cos(b), 0.0])
        level = self.good & (self.imu_t >= t0) & (self.imu_t <= t0 + 1.0)
        # The forward acceleration over the levelling second, from the speed log or else the course.
        speed_log = speed if speed is not None and len(speed.t_s) > 1 else course
        v0, v1 = np.interp([t0, t0 + 1.0], speed_log.t_s, speed_log.speed_m_s)
        position = self.fix_enu[i] + velocity * (t0 - gps.t_s[i] + self.gps_latency_s)
        self.ekf = InsEkf.start(t0, position, velocity, heading, self.accel[level] if level.any() else None, options,
                                forward_accel_m_s2=float(v1 - v0))
        self.t_start = t0
        self.gps_i = i + 1
        self.speed_i = 0 if speed is None else int(np.searchsorted(speed.t_s, t0, side="right"))
        self.next_imu = first + 1
        self.prev_sample = (self.gyro[first], self.accel[first])
        self.last_constraint = -math.inf
        self.record = record
        self.track: list[tuple] = []
        if record:
            self._record()

    def _record(self) -> None:
        e = self.ekf
        self.track.append((e.t_s, e.position_m.copy(), e.velocity_m_s.copy(), heading_deg_of(e.rotation),
                           np.sqrt(np.diag(e.covariance)[3:6])))

    @property
    def t_end(self) -> float:
        """The time of the last IMU sample."""
        return float(self.imu_t[-1])

    def _measurements(self, t_s: float) -> None:
        """GNSS, speed and constraint updates with times up to ``t_s`` (the filter is at ``t_s``)."""
        ekf, gps, options = self.ekf, self.gps, self.options
        while self.gps_i < len(gps.t_s) and gps.t_s[self.gps_i] <= t_s:
            if self.gps_keep[self.gps_i]:
                ekf.update_gps(self.fix_enu[self.gps_i] + ekf.velocity_m_s * self.gps_latency_s,
                               gps.horizontal_accuracy_m[self.gps_i])
            self.gps_i += 1
        due = ekf.t_s >= self.last_constraint + 1.0 / options.max_update_rate_hz
        if self.speed is not None:
            latest = math.nan
            while self.speed_i < len(self.speed.t_s) and self.speed.t_s[self.speed_i] <= t_s:
                latest = float(self.speed.speed_m_s[self.speed_i])
                self.speed_i += 1
            if due and math.isfinite(latest):
                ekf.update_speed(latest)
                self.last_constraint = ekf.t_s
        elif options.nonholonomic_sigma_m_s > 0 and due:
            ekf.update_nonholonomic()
            self.last_constraint = ekf.t_s

    def advance(self, t_s: float) -> None:
        """Predict to ``t_s`` (not before the state's time) and apply the measurements up to it."""
        t_s = float(t_s)
        ekf = self.ekf
        if not math.isfinite(t_s) or t_s < ekf.t_s:
            raise ValueError(f"InsRunner.advance: t_s must not go back (from {ekf.t_s} to {t_s})")
        while self.next_imu < len(self.imu_t) and self.imu_t[self.next_imu] <= t_s:
            k = self.next_imu
            self.next_imu += 1
            if not self.good[k] or self.imu_t[k] <= ekf.t_s:
                continue
            gyro_a, accel_a = self.prev_sample
            ekf.predict(self.imu_t[k], gyro_a, self.gyro[k], accel_a, self.accel[k])
            self.prev_sample = (self.gyro[k], self.accel[k])
            self._measurements(ekf.t_s)
            if self.record:
                self._record()
        if t_s > ekf.t_s and self.next_imu < len(self.imu_t):
            # Between two samples: predict to t_s with the sample interpolated there.
            k = self.next_imu
            while k < len(self.imu_t) and not self.good[k]:
                k += 1
            if k < len(self.imu_t):
                gyro_a, accel_a = self.prev_sample
                u = (t_s - ekf.t_s) / (self.imu_t[k] - ekf.t_s)
                sample = (gyro_a + u * (self.gyro[k] - gyro_a), accel_a + u * (self.accel[k] - accel_a))
                ekf.predict(t_s, gyro_a, sample[0], accel_a, sample[1])
                self.prev_sample = sample
                self._measurements(ekf.t_s)

    def fused_track(self) -> FusedTrack:
        """The recorded states (``record=True``) as a :class:`FusedTrack`."""
        t, p, v, h, s = zip(*self.track) if self.track else ((),) * 5
        return FusedTrack(np.array(t), np.array(p).reshape(-1, 3), np.array(v).reshape(-1, 3), np.array(h),
                          np.array(s).reshape(-1, 3), self.ekf.reports)


def fuse_imu_gnss(imu, gps, frame, *, course=None, speed=None, options: InsOptions | None = None,
                  gps_outage_s: tuple[float, float] | None = None, gps_latency_s: float = 0.0) -> FusedTrack:
    """Run the INS/EKF over an IMU log with GNSS fixes (and optionally vehicle speed).

    See :class:`InsRunner` for the start, the arguments and what is skipped.

    Returns:
        A :class:`FusedTrack` at IMU rate from the filter's start to the end of the IMU log.
    """
    runner = InsRunner(imu, gps, frame, course=course, speed=speed, options=options, gps_outage_s=gps_outage_s,
                       gps_latency_s=gps_latency_s, record=True)
    runner.advance(runner.t_end)
    return runner.fused_track()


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


__all__ = ["CleaningReport", "GRAVITY_M_S2", "FusedTrack", "InsEkf", "InsOptions", "InsRunner", "UpdateReport",
           "clean_samples", "course_from_fixes", "enu_from_body", "fuse_imu_gnss", "heading_deg_of"]
