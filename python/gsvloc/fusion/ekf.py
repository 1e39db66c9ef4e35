"""The error-state EKF: the nominal state, its covariance and the update of every measurement model.

:class:`InsEkf` holds the nominal state and the (DIM, DIM) error-state
covariance (:mod:`gsvloc.fusion.state`); :meth:`InsEkf.predict` is the strapdown
prediction (:mod:`gsvloc.fusion.propagation`) and each ``update_*`` method
applies one model of :mod:`gsvloc.fusion.measurements` through the gated
Joseph-form update (:mod:`gsvloc.fusion.update`).

Convention:
    Local ENU (metres) about the drive's origin. Body axes are the device's: x
    forward, y right, z down (FRD). Specific force in m/s^2, rates in rad/s.
    Heading is clockwise from north. Quaternions are (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gsvloc.fusion import measurements
from gsvloc.fusion.health import divergence
from gsvloc.fusion.options import InsOptions
from gsvloc.fusion.propagation import GRAVITY_M_S2, propagate
from gsvloc.fusion.smoother import RtsSmoother
from gsvloc.fusion.state import DIM, PANORAMA_DIM, initial_covariance, panorama_slice
from gsvloc.fusion.update import Measurement, UpdateReport, gated_update, update_position_fix
from gsvloc.geometry import ENU_FROM_NED, enu_from_body, quat_wxyz_from_rotation


@dataclass
class InsEkf:
    """The error-state EKF. Build with :meth:`start`, then :meth:`predict` and the ``update_*`` methods.

    Attributes:
        t_s: time of the state.
        rotation: (3, 3) enu_from_body.
        position_m, velocity_m_s: (3,) ENU.
        gyro_bias_rad_s, accel_bias_m_s2: (3,) body-frame biases.
        vo_scale: the scale error of VO velocities: they are ``1 + vo_scale`` times the true ones.
        covariance: (N, N) error-state covariance, laid out as :mod:`gsvloc.fusion.state` says:
            the 16 INS errors, then 2 per panorama offset (N = 16 + 2 len(panorama_ids)).
        panorama_ids: the street-view panoramas whose metadata error the state holds, in
            the covariance's order (:meth:`update_streetview`).
        panorama_offsets_m: (len(panorama_ids), 2) their estimated metadata errors, east
            and north: metadata minus the true centre.
        reports: every update, accepted or rejected.
        num_imu_refused: IMU intervals the prediction refused (a sample not finite or
            beyond the plausible norms) and coasted over.
        smoother: the :class:`gsvloc.fusion.smoother.RtsSmoother` recording this filter, or None
            (:meth:`gsvloc.fusion.smoother.RtsSmoother.attach`).
    """

    options: InsOptions
    t_s: float
    rotation: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    gyro_bias_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    covariance: np.ndarray = field(default_factory=lambda: np.eye(DIM))
    reports: list[UpdateReport] = field(default_factory=list)
    rejections_in_a_row: dict[str, int] = field(default_factory=dict)
    num_imu_refused: int = 0
    panorama_ids: list[str] = field(default_factory=list)
    panorama_offsets_m: np.ndarray = field(default_factory=lambda: np.zeros((0, PANORAMA_DIM)))
    panorama_used_s: list[float] = field(default_factory=list)  # when each last entered an update
    # The last estimate (offset, (2, 2) covariance) of each panorama that has left the state.
    panorama_history: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    vo_scale: float = 0.0
    smoother: RtsSmoother | None = field(default=None, repr=False, compare=False)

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
        return cls(options, float(t_s), enu_from_body(heading_deg, pitch, roll), np.asarray(position_m, float).copy(),
                   np.asarray(velocity_m_s, float).copy(), covariance=initial_covariance(options, tilt_sigma))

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

    def predict(self, t_s: float, gyro_a, gyro_b, accel_a, accel_b) -> bool:
        """Propagate from ``self.t_s`` to ``t_s`` with two consecutive IMU samples (trapezoid rule).

        A gap longer than ``max_dt_s`` is bridged in equal sub-steps with the same samples.
        A sample no IMU can have measured is refused and coasted over
        (:func:`gsvloc.fusion.propagation.propagate`); returns False then.
        """
        return propagate(self, t_s, gyro_a, gyro_b, accel_a, accel_b)

    def divergence(self) -> str:
        """Why the state is no longer an estimate, or "" (:func:`gsvloc.fusion.health.divergence`)."""
        return divergence(self)

    # ------------------------------------------------------------------ updates

    def update(self, measurement: Measurement, *, position_fix: bool = False) -> UpdateReport:
        """Gate and apply one linearised measurement; every ``update_*`` method goes through here.

        Args:
            measurement: a model of :mod:`gsvloc.fusion.measurements`, linearised at this state.
            position_fix: a position fix, with the reset after repeated rejections
                (:func:`gsvloc.fusion.update.update_position_fix`); else
                :func:`gsvloc.fusion.update.gated_update`.

        Returns:
            The update's report (also appended to :attr:`reports`).
        """
        if position_fix:
            return update_position_fix(self, measurement)
        return gated_update(self, measurement)

    def update_position(self, position_m, covariance_m2, kind: str = "gps") -> UpdateReport:
        """A position fix (GNSS, or a street-view fix's centre) with its (3, 3) or (2, 2) ENU covariance."""
        return self.update(measurements.position(self, position_m, covariance_m2, kind), position_fix=True)

    def update_gps(self, position_m, horizontal_accuracy_m: float, latency_s: float = 0.0) -> UpdateReport:
        """A GNSS fix: ENU position with its 1-sigma horizontal accuracy (vertical: a multiple of it).

        ``latency_s``: the fix was logged this long after the time it is the position of.
        """
        return self.update(measurements.gnss_position(self, position_m, horizontal_accuracy_m, latency_s),
                           position_fix=True)

    def update_heading(self, heading_deg: float, sigma_deg: float, kind: str = "heading") -> UpdateReport:
        """The heading of the body x axis (e.g. from a street-view fix and the camera mount)."""
        return self.update(measurements.heading(self, heading_deg, sigma_deg, kind))

    def update_body_velocity(self, velocity_body_m_s, sigma_m_s, kind: str) -> UpdateReport:
        """Velocity in body axes (e.g. speed along x; zero lateral and vertical): ``z = R^T v``."""
        return self.update(measurements.body_velocity(self, velocity_body_m_s, sigma_m_s, kind))

    def update_speed(self, speed_m_s: float) -> UpdateReport:
        """Vehicle speed (CAN) along the body x axis, with zero lateral/vertical velocity when enabled."""
        return self.update(measurements.speed(self, speed_m_s))

    def update_nonholonomic(self) -> UpdateReport:
        """A car does not slide sideways or jump: zero lateral and vertical body velocity."""
        return self.update(measurements.nonholonomic(self))

    def update_zero_velocity(self, sigma_m_s: float) -> UpdateReport:
        """A standstill: zero velocity on every body axis."""
        return self.update(measurements.zero_velocity(self, sigma_m_s))

    def update_vo_velocity(self, velocity_device_m_s, sigma_m_s: float, sigma_fraction: float) -> UpdateReport:
        """A VO velocity in device axes (:func:`gsvloc.fusion.measurements.vo_device_velocity`); its scale error is
        the state's ``vo_scale``."""
        return self.update(measurements.vo_velocity(self, velocity_device_m_s, sigma_m_s, sigma_fraction))

    # ------------------------------------------------------------------ panorama offsets

    def panorama_offset(self, pano_id: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The state's estimate of a panorama's metadata error: ((2,) east/north m, (2, 2) m^2), or None."""
        if pano_id not in self.panorama_ids:
            return None
        i = self.panorama_ids.index(pano_id)
        block = panorama_slice(i)
        return self.panorama_offsets_m[i].copy(), self.covariance[block, block].copy()

    def panorama_estimates(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every panorama offset estimated so far: pano_id -> ((2,) east/north m, (2, 2) m^2).

        Those in the state now, and the last estimate of those marginalised out
        (:attr:`panorama_history`).
        """
        out = dict(self.panorama_history)
        for p in self.panorama_ids:
            estimate = self.panorama_offset(p)
            assert estimate is not None
            out[p] = estimate
        return out

    def _add_panoramas(self, pano_ids, sigma_m: float) -> list[str]:
        """Add the offsets of the panoramas not yet in the state (prior ``sigma_m`` per axis); returns those added."""
        new = [p for p in dict.fromkeys(pano_ids) if p not in self.panorama_ids]
        n = len(new)
        if n:
            if self.smoother is not None:
                self.smoother.predicting(self)
            size = self.covariance.shape[0]
            grown = np.zeros((size + PANORAMA_DIM * n, size + PANORAMA_DIM * n))
            grown[:size, :size] = self.covariance
            grown[size:, size:] = np.eye(PANORAMA_DIM * n) * float(sigma_m) ** 2
            self.covariance = grown
            self.panorama_ids = [*self.panorama_ids, *new]
            self.panorama_offsets_m = np.vstack([self.panorama_offsets_m, np.zeros((n, PANORAMA_DIM))])
            self.panorama_used_s = [*self.panorama_used_s, *([self.t_s] * n)]
            if self.smoother is not None:
                self.smoother.grown(PANORAMA_DIM * n, float(sigma_m) ** 2)
        return new

    def _limit_panoramas(self) -> None:
        """Beyond ``options.max_panorama_states``, marginalise out the panoramas used longest ago."""
        excess = len(self.panorama_ids) - self.options.max_panorama_states
        if excess > 0:
            oldest = sorted(zip(self.panorama_used_s, range(len(self.panorama_ids))))[:excess]
            self._drop_panoramas([self.panorama_ids[i] for _, i in oldest])

    def _drop_panoramas(self, pano_ids) -> None:
        """Marginalise these panoramas' offsets out of the state."""
        drop = set(pano_ids)
        keep = [i for i, p in enumerate(self.panorama_ids) if p not in drop]
        if len(keep) == len(self.panorama_ids):
            return
        for p in drop & set(self.panorama_ids):
            estimate = self.panorama_offset(p)
            assert estimate is not None
            self.panorama_history[p] = estimate
        rows = np.r_[(slice(0, DIM), *map(panorama_slice, keep))]
        if self.smoother is not None:
            self.smoother.predicting(self)
            self.smoother.selected(rows)
        self.covariance = self.covariance[np.ix_(rows, rows)]
        self.panorama_ids = [self.panorama_ids[i] for i in keep]
        self.panorama_offsets_m = self.panorama_offsets_m[keep].reshape(-1, PANORAMA_DIM)
        self.panorama_used_s = [self.panorama_used_s[i] for i in keep]

    def update_streetview(self, camera_enu, enu_from_cam, covariance_m2, cam_from_device, cam_in_device, *,
                          use_altitude: bool = True, heading_sigma_deg: float = 0.0,
                          track_gates: bool = False, inflation: float = 1.0,
                          panoramas=(), pano_sigma_m: float = 0.0,
                          fix_pano_sigma_m: float | None = None, robust_dof: float = 0.0) -> UpdateReport:
        """A street-view fix of the camera: the device's position and, once that is accepted, its heading.

        Fixes that share a panorama share its metadata error: with ``panoramas`` (and
        ``options.max_panorama_states`` > 0) each panorama's offset is a state, added
        at its first fix with the prior ``pano_sigma_m``, and the fix is
        modelled as ``z = p + sum_i J_i b_i + v``: ``J_i`` the horizontal columns of
        its sensitivity, ``v`` what of the covariance the offsets do not explain.
        Later fixes through the same panorama are then weighed as the correlated
        measurements they are, and the offsets are estimated along the drive.

        Args:
            camera_enu: (3,) the fix's camera centre, ENU.
            enu_from_cam: (3, 3) the fix's camera attitude.
            covariance_m2: (3, 3) the fix's covariance
                (:func:`gsvloc.fusion.measurements.streetview_covariance`).
            cam_from_device, cam_in_device: the camera mount (rotation; centre in device axes).
            use_altitude: the fix has an altitude (else east/north only).
            heading_sigma_deg: 1-sigma of the heading update; 0: no heading update.
            track_gates: also gate the fix along and across the track on its own
                (:func:`gsvloc.fusion.measurements.streetview_position`).
            inflation: the factor of the noise the gain weighs with, for errors that correlate
                with earlier fixes' (:func:`gsvloc.fusion.measurements.correlation_inflation`).
            panoramas: (pano_id, (3, 3) d centre / d that panorama's metadata centre) of each
                panorama the fix used (:attr:`gsvloc.FrameResult.pano_center_sensitivity`).
            pano_sigma_m: the panoramas' metadata 1-sigma per axis: the prior of a new offset state.
            fix_pano_sigma_m: the 1-sigma per axis of the prior on the panoramas' centres in the
                solver that gave ``covariance_m2`` (its part, ``J s^2 J^T`` each, is taken out of the
                fix's noise; :func:`gsvloc.fusion.measurements.streetview_position`), or None:
                ``pano_sigma_m``.
            robust_dof: > 0: the fix's noise is Student-t with this many degrees of freedom: a
                fix that passes the gates but fits worse than its dimension is weighed with a
                larger noise (:class:`gsvloc.fusion.update.Measurement`); 0: Gaussian.

        Raises:
            ValueError: a sensitivity that is not a finite (3, 3), a panorama named twice, or
                panoramas without a finite positive ``pano_sigma_m`` (or ``fix_pano_sigma_m``).

        Returns:
            The report of the position update.
        """
        device, enu_from_device = measurements.device_pose_of_camera(camera_enu, enu_from_cam, cam_from_device,
                                                                    cam_in_device)
        used = [(p, np.asarray(j, float)) for p, j in panoramas] if self.options.max_panorama_states > 0 else []
        for p, j in used:
            if j.shape != (3, 3) or not np.all(np.isfinite(j)):
                raise ValueError(f"InsEkf.update_streetview: panorama {p!r} needs a finite (3, 3) sensitivity "
                                 f"(got shape {j.shape})")
        if len({p for p, _ in used}) != len(used):
            raise ValueError("InsEkf.update_streetview: a panorama is named twice in panoramas")
        used = [(p, j) for p, j in used if np.any(j != 0)]  # a panorama the pose did not use
        if used and not (math.isfinite(pano_sigma_m) and pano_sigma_m > 0):
            raise ValueError(f"InsEkf.update_streetview: pano_sigma_m must be finite and > 0 with panoramas "
                             f"(got {pano_sigma_m!r})")
        if used and fix_pano_sigma_m is not None and not (math.isfinite(fix_pano_sigma_m) and fix_pano_sigma_m > 0):
            raise ValueError(f"InsEkf.update_streetview: fix_pano_sigma_m must be None or finite and > 0 "
                             f"(got {fix_pano_sigma_m!r})")
        if not (math.isfinite(robust_dof) and robust_dof >= 0):
            raise ValueError(f"InsEkf.update_streetview: robust_dof must be finite and >= 0 (got {robust_dof!r})")
        used = used[:self.options.max_panorama_states]
        added = self._add_panoramas([p for p, _ in used], pano_sigma_m)
        offsets = [(self.panorama_ids.index(p), j) for p, j in used]
        report = self.update(measurements.streetview_position(self, device, covariance_m2, use_altitude, track_gates,
                                                              inflation, offsets, pano_sigma_m, fix_pano_sigma_m,
                                                              robust_dof),
                             position_fix=True)
        if report.accepted:
            for p, _ in used:
                self.panorama_used_s[self.panorama_ids.index(p)] = self.t_s
            self._limit_panoramas()
        else:
            self._drop_panoramas(added)  # nothing learnt about them
        if report.accepted and heading_sigma_deg > 0:
            self.update(measurements.streetview_heading(self, enu_from_device, heading_sigma_deg))
        return report


__all__ = ["InsEkf"]
