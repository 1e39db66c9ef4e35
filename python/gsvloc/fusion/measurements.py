"""The measurement models of the EKF, each written once, each giving a :class:`~gsvloc.fusion.update.Measurement`.

- :func:`position`: an ENU position fix (2 or 3 axes) with its covariance;
- :func:`gnss_position`: a GNSS fix with its horizontal accuracy and logging latency;
- :func:`heading`: the heading of the body x axis;
- :func:`body_velocity`: velocity in body axes, any subset of the three axes;
- :func:`speed`: the vehicle speed (CAN), with the non-holonomic rows when enabled;
- :func:`nonholonomic`: zero lateral and vertical body velocity;
- :func:`vo_velocity`: a VO step as a device velocity (:func:`vo_device_velocity`);
- :func:`zero_velocity`: a standstill;
- :func:`streetview_position`, :func:`streetview_heading`: a street-view fix
  (the camera pose, as the device's through :func:`device_pose_of_camera`).

Each model only linearises; :func:`gsvloc.fusion.update.gated_update` (and,
for position fixes, :func:`gsvloc.fusion.update.update_position_fix`) applies it.

Convention:
    ENU metres and m/s; body (device) axes FRD; headings in degrees clockwise
    from north; ``R_true = Exp(dtheta) R_est`` as in :mod:`gsvloc.fusion.state`.
    OpenCV camera axes for VO (``cam_b_from_cam_a``: ``p_b = R p_a + t``).
"""

from __future__ import annotations

import math

import numpy as np

from gsvloc.fusion.state import ATTITUDE, DIM, PANORAMA_DIM, VELOCITY, VO_SCALE, panorama_slice, position_slice
from gsvloc.fusion.update import Measurement
from gsvloc.geometry import exp_so3, heading_deg_of, log_so3, skew

# ------------------------------------------------------------------ positions


def position(ekf, position_m, covariance_m2, kind: str = "gps") -> Measurement:
    """A position fix (GNSS, or a street-view fix's centre) with its (3, 3) or (2, 2) ENU covariance.

    Raises:
        ValueError: not a (2,) or (3,) position with a matching finite covariance.
    """
    z = np.asarray(position_m, float)
    c = np.asarray(covariance_m2, float)
    n = len(z)
    if n not in (2, 3) or c.shape != (n, n) or not (np.all(np.isfinite(z)) and np.all(np.isfinite(c))):
        raise ValueError(f"InsEkf.update_position: position (2,) or (3,) with a matching finite covariance "
                         f"(got {z.shape} and {c.shape})")
    h = np.zeros((n, DIM))
    h[:, position_slice(n)] = np.eye(n)
    return Measurement(kind, z - ekf.position_m[:n], h, c)


def gnss_position(ekf, position_m, horizontal_accuracy_m: float, latency_s: float = 0.0) -> Measurement:
    """A GNSS fix: ENU position with its 1-sigma horizontal accuracy (vertical: ``vertical_sigma_factor`` times it).

    A fix logged ``latency_s`` after the time it is the position of is carried forward
    with the filter's velocity.
    """
    s = float(horizontal_accuracy_m)
    v = (ekf.options.vertical_sigma_factor * s) ** 2
    z = np.asarray(position_m, float) + ekf.velocity_m_s * latency_s
    return position(ekf, z, np.diag([s * s, s * s, v]), "gps")


# ------------------------------------------------------------------ attitude


def heading(ekf, heading_deg: float, sigma_deg: float, kind: str = "heading") -> Measurement:
    """The heading of the body x axis (e.g. from a street-view fix and the camera mount).

    Raises:
        ValueError: the body x axis is vertical (no heading).
    """
    forward = ekf.rotation[:, 0]
    predicted = heading_deg_of(ekf.rotation)
    y = np.array([math.radians((heading_deg - predicted + 180.0) % 360.0 - 180.0)])
    # A rotation dtheta_z about ENU up turns the heading by -dtheta_z (heading is clockwise).
    h = np.zeros((1, DIM))
    e, n = forward[0], forward[1]
    horizontal = e * e + n * n
    if horizontal < 1e-9:
        raise ValueError("InsEkf.update_heading: the body x axis is vertical")
    # d(heading)/d(dtheta) = d atan2(e, n) / d(forward) . (dtheta x forward)
    grad = np.array([n, -e, 0.0]) / horizontal
    h[0, ATTITUDE] = -grad @ skew(forward)
    return Measurement(kind, y, h, np.array([[math.radians(sigma_deg) ** 2]]))


# ------------------------------------------------------------------ velocities


def body_velocity(ekf, velocity_body_m_s, sigma_m_s, kind: str) -> Measurement:
    """Velocity in body axes, ``z = R^T v``; a NaN component is not measured. ``sigma_m_s``: scalar or (3,)."""
    z = np.asarray(velocity_body_m_s, float)
    sig = np.broadcast_to(np.asarray(sigma_m_s, float), z.shape)
    rows = [i for i in range(3) if math.isfinite(z[i])]
    rt = ekf.rotation.T
    predicted = rt @ ekf.velocity_m_s
    h = np.zeros((3, DIM))
    # R_true^T v = R^T Exp(-dtheta) v ~ R^T v + R^T [v]x dtheta
    h[:, ATTITUDE] = rt @ skew(ekf.velocity_m_s)
    h[:, VELOCITY] = rt
    idx = np.array(rows)
    return Measurement(kind, (z - predicted)[idx], h[idx], np.diag(sig[idx] ** 2))


def speed(ekf, speed_m_s: float) -> Measurement:
    """Vehicle speed (CAN) along the body x axis, with zero lateral/vertical velocity when enabled."""
    o = ekf.options
    if o.nonholonomic_sigma_m_s > 0:
        return body_velocity(ekf, [speed_m_s, 0.0, 0.0],
                             [o.speed_sigma_m_s, o.nonholonomic_sigma_m_s, o.nonholonomic_sigma_m_s], "speed")
    return body_velocity(ekf, [speed_m_s, math.nan, math.nan], o.speed_sigma_m_s, "speed")


def nonholonomic(ekf) -> Measurement:
    """A car does not slide sideways or jump: zero lateral and vertical body velocity."""
    return body_velocity(ekf, [math.nan, 0.0, 0.0], ekf.options.nonholonomic_sigma_m_s, "nonholonomic")


def zero_velocity(ekf, sigma_m_s: float) -> Measurement:
    """A standstill: zero velocity on every body axis, each with ``sigma_m_s``."""
    return body_velocity(ekf, np.zeros(3), sigma_m_s, "zero_velocity")


def vo_device_velocity(cam_b_from_cam_a: np.ndarray, translation_dir: np.ndarray, scale_m: float, dt_s: float,
                       cam_from_device: np.ndarray) -> np.ndarray:
    """The (3,) device-axis velocity of a VO step from frame a to frame b, ``dt_s`` apart.

    Camera b's centre in camera a's axes, taken to the axes half-way between the two
    frames, then to device axes.
    """
    d_a = -cam_b_from_cam_a.T @ (translation_dir * scale_m)
    half = exp_so3(0.5 * log_so3(cam_b_from_cam_a))
    return cam_from_device.T @ (half @ d_a) / dt_s


def forward_angle_deg(velocity_body_m_s: np.ndarray) -> float:
    """The angle between a body-axis velocity and the body x (forward) axis, degrees (0 for no motion)."""
    speed_m_s = float(np.linalg.norm(velocity_body_m_s))
    if speed_m_s <= 0:
        return 0.0
    return math.degrees(math.acos(np.clip(velocity_body_m_s[0] / speed_m_s, -1.0, 1.0)))


def vo_velocity(ekf, velocity_device_m_s: np.ndarray, sigma_m_s: float, sigma_fraction: float) -> Measurement:
    """A VO velocity in device axes, ``z = (1 + scale) R^T v``, the scale error a state (``ekf.vo_scale``).

    Each axis' sigma is ``hypot(sigma_m_s, sigma_fraction * speed)``: the white part of the
    VO velocity's error, its scale drift being the state's.
    """
    z = np.asarray(velocity_device_m_s, float)
    speed_m_s = float(np.linalg.norm(z))
    m = body_velocity(ekf, z, math.hypot(sigma_m_s, sigma_fraction * speed_m_s), "vo")
    rows = np.isfinite(z)
    gain = 1.0 + ekf.vo_scale
    predicted = (ekf.rotation.T @ ekf.velocity_m_s)[rows]
    h = m.jacobian * gain
    h[:, VO_SCALE] = predicted[:, None]
    return Measurement("vo", z[rows] - gain * predicted, h, m.noise)


# ------------------------------------------------------------------ street-view fixes


def enu_from_device(enu_from_cam: np.ndarray, cam_from_device: np.ndarray) -> np.ndarray:
    """The device's attitude of a camera attitude, through the mount ``cam_from_device``."""
    return enu_from_cam @ cam_from_device


def device_pose_of_camera(camera_enu: np.ndarray, enu_from_cam: np.ndarray, cam_from_device: np.ndarray,
                          cam_in_device: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The device's ENU position and ``enu_from_device`` of a camera pose (camera centre ``cam_in_device``)."""
    rotation = enu_from_device(enu_from_cam, cam_from_device)
    return camera_enu - rotation @ cam_in_device, rotation


def streetview_covariance(position_covariance_m2, min_sigma_m: float) -> np.ndarray:
    """A street-view fix's (3, 3) covariance: the solver's (metre-level when it has none) plus a floor per axis."""
    cov = np.asarray(position_covariance_m2, float)
    if not np.all(np.isfinite(cov)):
        cov = np.diag([1.0, 1.0, 4.0])  # no covariance from the solver: a metre-level fix
    return cov + np.eye(3) * min_sigma_m ** 2


TRACK_SPEED_M_S = 1.0  # slower than this, the track's direction is the heading's, not the velocity's


def track_axes(ekf) -> tuple[np.ndarray, np.ndarray]:
    """Unit (2,) east/north vectors along and across the track: the velocity's direction, else the heading's.

    The cross vector points to the right of the track.
    """
    v = ekf.velocity_m_s[:2]
    speed = float(np.hypot(*v))
    if math.isfinite(speed) and speed >= TRACK_SPEED_M_S:
        along = v / speed
    else:
        b = math.radians(heading_deg_of(ekf.rotation))
        along = np.array([math.sin(b), math.cos(b)])
    return along, np.array([along[1], -along[0]])


def correlation_inflation(distance_m: float, correlation_m: float) -> float:
    """The noise factor of a fix whose error correlates with the previous fix's, ``distance_m`` before it.

    With errors correlated as ``rho = exp(-distance / correlation_m)`` (a first-order
    Gauss-Markov error along the road), a run of such fixes averages down as
    independent fixes with their variance times ``(1 + rho) / (1 - rho)`` would.
    ``correlation_m`` 0 (or a first fix, ``distance_m`` infinite): 1. The distance is
    floored at 1 % of the correlation length (a factor of about 200 at a standstill).
    """
    if correlation_m <= 0 or not math.isfinite(distance_m):
        return 1.0
    rho = math.exp(-max(distance_m, 0.01 * correlation_m) / correlation_m)
    return (1.0 + rho) / (1.0 - rho)


MIN_NOISE_M2 = 1e-6  # the smallest variance left of a fix's covariance once its panoramas' part is taken out


def streetview_position(ekf, device_enu: np.ndarray, covariance_m2: np.ndarray, use_altitude: bool,
                        track_gates: bool = False, inflation: float = 1.0, panoramas=(),
                        pano_sigma_m: float = 0.0, fix_pano_sigma_m: float | None = None,
                        robust_dof: float = 0.0) -> Measurement:
    """A street-view fix of the device's position: 3D, or east/north only when the fix has no altitude.

    With ``track_gates`` the fix is also gated along and across the track
    (:func:`track_axes`) on its own: a fix off by one facade bay along the street
    can pass a joint gate whose other axes it fits. ``inflation`` multiplies the
    noise the gain weighs with (:func:`correlation_inflation`); the gates test the
    fix's own covariance. ``robust_dof`` > 0 makes the fix's noise Student-t
    (:class:`gsvloc.fusion.update.Measurement`).

    ``panoramas``: (i, (3, 3) J) of each panorama offset in the state that the fix
    depends on (i: its index in ``ekf.panorama_ids``; J: d centre / d metadata
    centre, whose east/north columns enter ``H`` at :func:`panorama_slice` (i)). The
    prediction adds ``J b`` of the offsets' estimates, and the noise keeps what of
    ``covariance_m2`` the solver's own prior on the panoramas did not put there:
    ``C - sum_i J_i s^2 J_i^T`` (eigenvalues floored at :data:`MIN_NOISE_M2`), ``s``
    that prior's 1-sigma per axis (``fix_pano_sigma_m``; None: ``pano_sigma_m``, the
    offsets' prior in the filter). With ``s`` = ``pano_sigma_m``, a panorama's first
    fix has the innovation covariance it would have without the offsets; a solver
    whose prior is wider than the metadata's error gives a covariance that is too
    large by ``J (s^2 - pano_sigma_m^2) J^T``, and this takes that out.
    """
    n = 3 if use_altitude else 2
    m = position(ekf, device_enu[:n], covariance_m2[:n, :n], "streetview")
    residual, jacobian, noise = m.residual, m.jacobian, m.noise
    if len(panoramas):
        jacobian = np.zeros((n, ekf.covariance.shape[0]))
        jacobian[:, :DIM] = m.jacobian
        explained = np.zeros((n, n))
        solver_sigma = pano_sigma_m if fix_pano_sigma_m is None else float(fix_pano_sigma_m)
        residual = residual.copy()
        for i, j in panoramas:
            jh = np.asarray(j, float)[:n, :PANORAMA_DIM]
            jacobian[:, panorama_slice(i)] = jh
            residual -= jh @ ekf.panorama_offsets_m[i]
            explained += solver_sigma ** 2 * (jh @ jh.T)
        w, v = np.linalg.eigh(0.5 * ((noise - explained) + (noise - explained).T))
        noise = (v * np.maximum(w, MIN_NOISE_M2)) @ v.T
    gates: tuple = ()
    if track_gates:
        along, cross = (np.concatenate([u, np.zeros(n - 2)]) for u in track_axes(ekf))
        gates = (("along-track", along), ("cross-track", cross))
    return Measurement(m.kind, residual, jacobian, noise * float(inflation), gates, gate_noise=noise,
                       robust_dof=float(robust_dof))


def streetview_heading(ekf, enu_from_device_fix: np.ndarray, sigma_deg: float) -> Measurement:
    """A street-view fix's heading of the device (its ``enu_from_device``)."""
    return heading(ekf, heading_deg_of(enu_from_device_fix), sigma_deg, "streetview_heading")


__all__ = ["body_velocity", "correlation_inflation", "device_pose_of_camera", "enu_from_device", "forward_angle_deg", "gnss_position",
           "heading", "nonholonomic", "position", "speed", "streetview_covariance", "streetview_heading",
           "streetview_position", "track_axes", "vo_device_velocity", "vo_velocity", "zero_velocity"]
