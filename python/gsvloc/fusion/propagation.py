"""Strapdown INS prediction: the nominal state and the error-state covariance from one IMU interval.

The interval between two consecutive IMU samples is integrated with the trapezoid
rule on the delta-angle and delta-velocity; the attitude uses the mid-step rotation
for the specific force. The covariance goes through the second-order transition
matrix of the error state and the discrete process noise, and is symmetrised. A
sample no IMU can have measured is refused, and the interval coasted over.

Convention:
    Body axes FRD; specific force in m/s^2 (at rest, level: (0, 0, -9.81)), rates
    in rad/s. Gravity is (0, 0, -g) in ENU; the Earth's rotation is neglected.
    The error-state layout is :mod:`gsvloc.fusion.state`'s.
"""

from __future__ import annotations

import math

import numpy as np

from gsvloc.fusion.health import plausible_imu_sample
from gsvloc.fusion.state import (ACCEL_BIAS, ATTITUDE, DIM, GYRO_BIAS, POSITION, VELOCITY, VO_SCALE,
                                 propagate_covariance, scale_decay)
from gsvloc.geometry import exp_so3, nearest_rotation, skew

GRAVITY_M_S2 = 9.80665


def process_noise(options, dt_s: float) -> np.ndarray:
    """The (DIM, DIM) discrete process noise of a step of ``dt_s`` (:class:`gsvloc.fusion.InsOptions`' densities).

    The VO scale's entry depends on the distance travelled: :func:`gsvloc.fusion.state.scale_decay` gives it.
    """
    q = np.zeros((DIM, DIM))
    q[ATTITUDE, ATTITUDE] = np.eye(3) * options.gyro_noise_rad_s_sqrt_hz ** 2 * dt_s
    q[VELOCITY, VELOCITY] = np.eye(3) * options.accel_noise_m_s2_sqrt_hz ** 2 * dt_s
    q[GYRO_BIAS, GYRO_BIAS] = np.eye(3) * options.gyro_bias_walk_rad_s2_sqrt_hz ** 2 * dt_s
    q[ACCEL_BIAS, ACCEL_BIAS] = np.eye(3) * options.accel_bias_walk_m_s3_sqrt_hz ** 2 * dt_s
    return q


def transition(enu_from_body_mid: np.ndarray, specific_force_enu_m_s2: np.ndarray, dt_s: float) -> np.ndarray:
    """The (DIM, DIM) error-state transition of a step: ``I + A dt + (A dt)^2 / 2``.

    Args:
        enu_from_body_mid: (3, 3) the attitude half-way through the step.
        specific_force_enu_m_s2: (3,) the step's mean specific force, ENU.
        dt_s: the step's length.
    """
    a = np.zeros((DIM, DIM))
    a[ATTITUDE, GYRO_BIAS] = -enu_from_body_mid
    a[POSITION, VELOCITY] = np.eye(3)
    a[VELOCITY, ATTITUDE] = -skew(specific_force_enu_m_s2)
    a[VELOCITY, ACCEL_BIAS] = -enu_from_body_mid
    return np.eye(DIM) + a * dt_s + 0.5 * (a @ a) * dt_s * dt_s


def propagate(ekf, t_s: float, gyro_a, gyro_b, accel_a, accel_b) -> bool:
    """Propagate ``ekf`` from ``ekf.t_s`` to ``t_s`` with two consecutive IMU samples (trapezoid rule).

    A gap longer than ``ekf.options.max_dt_s`` is bridged in equal sub-steps with the same samples.

    A sample that is not finite or beyond the plausible norms (``ekf.options.max_accel_m_s2``,
    ``max_gyro_rad_s``; :func:`gsvloc.fusion.health.plausible_imu_sample`) is refused: the
    interval uses the other sample alone, or, when both are refused, coasts (attitude held,
    velocity constant, the process noise still added). So does an interval whose
    delta-angle or delta-velocity comes out non-finite. Each refused interval is counted in
    ``ekf.num_imu_refused``.

    Returns:
        Whether the interval's samples were used (False: refused, coasted over).

    Raises:
        ValueError: ``t_s`` is not after the filter's time.
    """
    dt_total = float(t_s) - ekf.t_s
    if not math.isfinite(dt_total) or dt_total <= 0.0:
        raise ValueError(f"InsEkf.predict: time must increase (from {ekf.t_s} to {t_s})")
    wa, wb = np.asarray(gyro_a, float), np.asarray(gyro_b, float)
    fa, fb = np.asarray(accel_a, float), np.asarray(accel_b, float)
    good_a, good_b = (plausible_imu_sample(ekf.options, w, f) for w, f in ((wa, fa), (wb, fb)))
    used = good_a and good_b
    if not used:
        ekf.num_imu_refused += 1
        if good_a or good_b:  # the plausible sample for the whole interval
            wa, fa = (wa, fa) if good_a else (wb, fb)
            wb, fb = wa, fa
    steps = max(1, math.ceil(dt_total / ekf.options.max_dt_s))
    dt = dt_total / steps
    q = process_noise(ekf.options, dt)
    recorder = ekf.smoother
    if recorder is not None:
        recorder.predicting(ekf)
    g = np.array([0.0, 0.0, -GRAVITY_M_S2])
    for _ in range(steps):
        if good_a or good_b:
            d_theta = 0.5 * (wa + wb) * dt - ekf.gyro_bias_rad_s * dt
            d_vel = 0.5 * (fa + fb) * dt - ekf.accel_bias_m_s2 * dt
        if not (good_a or good_b) or not (np.all(np.isfinite(d_theta)) and np.all(np.isfinite(d_vel))):
            if used:
                ekf.num_imu_refused += 1
                used = False
            # Coast: no rotation, and the specific force that holds the velocity (-g in ENU).
            d_theta = np.zeros(3)
            d_vel = ekf.rotation.T @ -g * dt
        r0 = ekf.rotation
        r1 = r0 @ exp_so3(d_theta)
        r1 = nearest_rotation(r1) if np.all(np.isfinite(r1)) else r1  # (SVD refuses NaN)
        r_mid = r0 @ exp_so3(0.5 * d_theta)  # only used within this step
        v0 = ekf.velocity_m_s
        v1 = v0 + r_mid @ d_vel + g * dt
        ekf.position_m = ekf.position_m + 0.5 * (v0 + v1) * dt
        ekf.velocity_m_s = v1
        ekf.rotation = r1
        phi = transition(r_mid, r_mid @ (d_vel / dt), dt)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged velocity: the health check says so
            decay, q_scale = scale_decay(ekf.options, float(np.linalg.norm(0.5 * (v0 + v1))) * dt)
        phi[VO_SCALE, VO_SCALE] = decay
        q[VO_SCALE, VO_SCALE] = q_scale  # q is this call's own; the recorder keeps no reference to it
        ekf.vo_scale = float(decay * ekf.vo_scale)
        if recorder is not None:
            recorder.step(phi, q)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged covariance: the health check says so
            ekf.covariance = propagate_covariance(ekf.covariance, phi, q)
    ekf.t_s = float(t_s)
    return used


__all__ = ["GRAVITY_M_S2", "process_noise", "propagate", "transition"]
