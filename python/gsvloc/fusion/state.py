"""The error state of the INS/EKF: its layout, its initial covariance and how an estimated error is applied.

The nominal state (kept by :class:`gsvloc.fusion.InsEkf`) is ``enu_from_body``,
ENU position and velocity, the body-frame gyroscope and accelerometer biases and
the scale error of the VO velocities. The error state is 16-dimensional, in the
order of the slices below, with ``R_true = Exp(dtheta) R_est`` and every other
block additive. Every index into the error state or its covariance goes through
these names.

Convention:
    ATTITUDE: rad, about the ENU axes (its third element, about up, is minus the
    heading error: heading is clockwise). POSITION: m, ENU. VELOCITY: m/s, ENU.
    GYRO_BIAS: rad/s, body axes (FRD). ACCEL_BIAS: m/s^2, body axes (FRD).
    VO_SCALE: dimensionless, a VO velocity is ``(1 + scale)`` times the true one.
"""

from __future__ import annotations

import math

import numpy as np

from gsvloc.geometry import exp_so3, nearest_rotation

ATTITUDE = slice(0, 3)
POSITION = slice(3, 6)
VELOCITY = slice(6, 9)
GYRO_BIAS = slice(9, 12)
ACCEL_BIAS = slice(12, 15)
# The scale error of VO velocities (their metric scale from AR poses): a first-order Gauss-Markov process in the
# distance travelled, as visual-inertial odometry's scale drifts (InsOptions.vo_scale_sigma, vo_scale_correlation_m)
VO_SCALE = slice(15, 16)
DIM = 16  # the size of the INS error state
# Street-view panoramas' metadata errors may follow it (InsEkf.panorama_ids): each an (east, north) offset,
# metadata minus the true centre, a random constant, at DIM + PANORAMA_DIM * i.
PANORAMA_DIM = 2
ATTITUDE_UP = ATTITUDE.start + 2  # the attitude error about ENU up (minus the heading error)


def position_slice(n: int) -> slice:
    """The first ``n`` position errors: east, north (n = 2), and up (n = 3)."""
    return slice(POSITION.start, POSITION.start + n)


def panorama_slice(i: int) -> slice:
    """The error-state entries of the i-th panorama offset (east, north)."""
    return slice(DIM + PANORAMA_DIM * i, DIM + PANORAMA_DIM * (i + 1))


def initial_covariance(options, tilt_sigma_rad: float) -> np.ndarray:
    """The (DIM, DIM) covariance of a filter's start: roll/pitch ``tilt_sigma_rad``, the rest from ``options``.

    Args:
        options: :class:`gsvloc.fusion.InsOptions`.
        tilt_sigma_rad: 1-sigma of roll and pitch.
    """
    p = np.zeros((DIM, DIM))
    p[ATTITUDE, ATTITUDE] = np.diag([tilt_sigma_rad ** 2, tilt_sigma_rad ** 2,
                                     math.radians(options.init_heading_sigma_deg) ** 2])
    p[POSITION, POSITION] = np.eye(3) * options.init_position_sigma_m ** 2
    p[VELOCITY, VELOCITY] = np.eye(3) * options.init_velocity_sigma_m_s ** 2
    p[GYRO_BIAS, GYRO_BIAS] = np.eye(3) * options.init_gyro_bias_sigma_rad_s ** 2
    p[ACCEL_BIAS, ACCEL_BIAS] = np.eye(3) * options.init_accel_bias_sigma_m_s2 ** 2
    p[VO_SCALE, VO_SCALE] = options.vo_scale_sigma ** 2
    return p


def scale_decay(options, distance_m):
    """The VO scale error's transition and process noise over ``distance_m`` (scalar or array) travelled.

    A first-order Gauss-Markov process in distance: ``exp(-d / L)`` and
    ``sigma^2 (1 - exp(-2 d / L))``, L = ``options.vo_scale_correlation_m``, sigma =
    ``options.vo_scale_sigma``, so that its variance stays at sigma^2 without measurements. A distance
    that is not finite (a diverged velocity, which the health check reports) holds it: 1 and 0.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        decay = np.exp(-np.abs(distance_m) / options.vo_scale_correlation_m)
    finite = np.isfinite(decay)
    decay = np.where(finite, decay, 1.0)
    return decay, np.where(finite, options.vo_scale_sigma ** 2 * (1.0 - decay * decay), 0.0)


def inject(ekf, dx: np.ndarray) -> None:
    """Apply an estimated error ``dx`` to the nominal state of ``ekf`` (the rotation re-orthonormalised).

    ``dx`` is (DIM,), or longer by the panorama offsets the state holds
    (``ekf.panorama_offsets_m``, PANORAMA_DIM each).
    """
    ekf.rotation = nearest_rotation(exp_so3(dx[ATTITUDE]) @ ekf.rotation)
    ekf.position_m = ekf.position_m + dx[POSITION]
    ekf.velocity_m_s = ekf.velocity_m_s + dx[VELOCITY]
    ekf.gyro_bias_rad_s = ekf.gyro_bias_rad_s + dx[GYRO_BIAS]
    ekf.accel_bias_m_s2 = ekf.accel_bias_m_s2 + dx[ACCEL_BIAS]
    ekf.vo_scale = float(ekf.vo_scale + dx[VO_SCALE][0])
    if len(dx) > DIM:
        ekf.panorama_offsets_m = ekf.panorama_offsets_m + dx[DIM:].reshape(-1, PANORAMA_DIM)


def propagate_covariance(covariance: np.ndarray, phi: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``phi P phi^T + q`` over the INS block, symmetrised; panorama offsets (random constants) keep theirs.

    Args:
        covariance: (N, N), N >= DIM: the INS error state first, then any panorama offsets.
        phi, q: (DIM, DIM) the step's transition and process noise.
    """
    p = covariance
    if p.shape[0] == DIM:
        out = phi @ p @ phi.T + q
        return 0.5 * (out + out.T)
    out = p.copy()
    ins = phi @ p[:DIM, :DIM] @ phi.T + q
    out[:DIM, :DIM] = 0.5 * (ins + ins.T)
    out[:DIM, DIM:] = phi @ p[:DIM, DIM:]
    out[DIM:, :DIM] = out[:DIM, DIM:].T
    return out


def horizontal_sigma_m(position_covariance_m2: np.ndarray) -> float:
    """RMS of the east and north 1-sigmas of a (2, 2) or (3, 3) ENU position covariance."""
    c = position_covariance_m2
    return float(np.sqrt(0.5 * (c[0, 0] + c[1, 1])))


def position_covariance(covariance: np.ndarray) -> np.ndarray:
    """The (3, 3) ENU position block of a (DIM, DIM) error-state covariance."""
    return covariance[POSITION, POSITION]


def heading_sigma_deg(covariance: np.ndarray) -> float:
    """The 1-sigma of the heading of a (DIM, DIM) error-state covariance, degrees."""
    return math.degrees(math.sqrt(covariance[ATTITUDE_UP, ATTITUDE_UP]))


__all__ = ["ACCEL_BIAS", "ATTITUDE", "ATTITUDE_UP", "DIM", "GYRO_BIAS", "PANORAMA_DIM", "POSITION", "VELOCITY",
           "VO_SCALE", "heading_sigma_deg", "horizontal_sigma_m", "initial_covariance", "inject",
           "position_covariance", "panorama_slice", "position_slice", "propagate_covariance", "scale_decay"]
