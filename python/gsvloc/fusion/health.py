"""The health of the filter: is its state still an estimate, or has it diverged?

A chi-square gate only keeps bad measurements out; it cannot tell that the state
itself has gone (after a corrupt IMU record, say, every fix is gated out because
the state is kilometres away). :func:`divergence` checks what a sane state
must satisfy, and :func:`plausible_imu_sample` what a sane IMU sample must.

Convention:
    The error-state layout is :mod:`gsvloc.fusion.state`'s; limits are
    :class:`gsvloc.fusion.InsOptions`' (metres, m/s, m/s^2, rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from gsvloc.fusion.state import horizontal_sigma_m, position_covariance

SYMMETRY_TOLERANCE = 1e-6  # |P - P^T| allowed, relative to the largest variance


def plausible_imu_sample(options, gyro_rad_s, accel_m_s2) -> bool:
    """Whether one IMU sample is finite and within ``options``' plausible norms (0: no limit).

    Args:
        options: :class:`gsvloc.fusion.InsOptions` (``max_accel_m_s2``, ``max_gyro_rad_s``).
        gyro_rad_s, accel_m_s2: (3,) the sample, body axes.
    """
    for values, limit in ((gyro_rad_s, options.max_gyro_rad_s), (accel_m_s2, options.max_accel_m_s2)):
        v = np.asarray(values, dtype=np.float64)
        if not np.all(np.isfinite(v)):
            return False
        if limit > 0 and float(np.max(np.abs(v))) > limit:  # the cheap test first, and no overflow
            return False
        if limit > 0 and math.sqrt(float(v @ v)) > limit:
            return False
    return True


def divergence(ekf) -> str:
    """Why the state of ``ekf`` is no longer an estimate, or "" while it is.

    The state has diverged when any of these fails: the nominal state (attitude,
    position, velocity, biases) is finite; the covariance is finite and symmetric
    (to :data:`SYMMETRY_TOLERANCE` of its largest variance) with a positive
    diagonal; the horizontal position sigma is at most
    ``options.max_position_sigma_m``; the speed is at most ``options.max_speed_m_s``.

    Args:
        ekf: a :class:`gsvloc.fusion.InsEkf`.

    Returns:
        The first failed check in words, with the value found, or "".
    """
    options = ekf.options
    for name in ("rotation", "position_m", "velocity_m_s", "gyro_bias_rad_s", "accel_bias_m_s2", "vo_scale"):
        if not np.all(np.isfinite(getattr(ekf, name))):
            return f"the state's {name} is not finite"
    p = ekf.covariance
    if not np.all(np.isfinite(p)):
        return "the covariance is not finite"
    diagonal = np.diag(p)
    if np.any(diagonal <= 0.0):
        return f"the covariance has a variance <= 0 (index {int(np.argmax(diagonal <= 0.0))})"
    asymmetry = float(np.max(np.abs(p - p.T)))
    if asymmetry > SYMMETRY_TOLERANCE * float(np.max(diagonal)):
        return f"the covariance is not symmetric (|P - P^T| = {asymmetry:.3g})"
    sigma = horizontal_sigma_m(position_covariance(p))
    if sigma > options.max_position_sigma_m:
        return f"the position sigma is {sigma:.4g} m (max_position_sigma_m {options.max_position_sigma_m:g})"
    speed = float(np.linalg.norm(ekf.velocity_m_s))
    if speed > options.max_speed_m_s:
        return f"the speed is {speed:.4g} m/s (max_speed_m_s {options.max_speed_m_s:g})"
    return ""


__all__ = ["SYMMETRY_TOLERANCE", "divergence", "plausible_imu_sample"]
