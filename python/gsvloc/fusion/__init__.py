"""Sensor fusion: a strapdown INS and an error-state EKF over GNSS, speed, VO and street-view fixes.

The nominal state is ``enu_from_body`` (kept as a rotation matrix; quaternion
w, x, y, z on request), position and velocity in a local ENU frame, and gyroscope
and accelerometer biases (the paper's [q0 q1 q2 q3 pN pE vN vE] plus the
vertical channel and the biases), and the scale error of VO velocities. The
error state is 16-dimensional: ENU attitude error (rad), position (m), velocity
(m/s), gyro bias (rad/s), accel bias (m/s^2) and the VO scale error, with
``R_true = Exp(dtheta) R_est``.

Prediction runs at IMU rate from trapezoidal delta-angles and delta-velocities
of consecutive samples. Every update is gated by its Mahalanobis distance
against a chi-square quantile; a rejected update is reported, not applied. The
covariance update is Joseph's form and is symmetrised after every step; the
rotation is re-orthonormalised. An IMU sample no IMU can have measured is
refused; a state that fails its health checks (non-finite, asymmetric, too
uncertain, too fast, far from every fix) is declared diverged and restarted
from the next fix.

Modules, in the order of the filter:

- :mod:`~gsvloc.fusion.options`: :class:`InsOptions`;
- :mod:`~gsvloc.fusion.state`: the error-state layout (``ATTITUDE``, ``POSITION``,
  ``VELOCITY``, ``GYRO_BIAS``, ``ACCEL_BIAS``), the start covariance, the injection;
- :mod:`~gsvloc.fusion.propagation`: the strapdown prediction;
- :mod:`~gsvloc.fusion.update`: the one gated Joseph-form update;
- :mod:`~gsvloc.fusion.health`: whether an IMU sample is plausible and the state still an estimate;
- :mod:`~gsvloc.fusion.measurements`: every measurement model;
- :mod:`~gsvloc.fusion.ekf`: :class:`InsEkf`, the state and its ``update_*`` methods;
- :mod:`~gsvloc.fusion.heading_search`: :class:`HeadingSearch`, a bank of filters at heading
  offsets for a start whose heading is beyond the EKF's linear range;
- :mod:`~gsvloc.fusion.runner`: :class:`InsRunner` and :func:`fuse_imu_gnss` over whole logs;
- :mod:`~gsvloc.fusion.smoother`: :class:`RtsSmoother`, the Rauch-Tung-Striebel smoother over a
  filter's recorded epochs, for a whole recorded drive;
- :mod:`~gsvloc.fusion.cleaning`: :func:`clean_samples`.

Convention:
    Local ENU about the drive's origin (metres). Body axes are the device's: x
    forward, y right, z down (FRD). Specific force in m/s^2 (at rest, level:
    (0, 0, -9.81) in FRD), rates in rad/s. Gravity is (0, 0, -g) in ENU; the
    Earth's rotation is neglected (below the gyro noise of phone-grade IMUs over
    minutes). Heading is clockwise from north.
"""

from gsvloc.fusion import measurements, state
from gsvloc.fusion.cleaning import CleaningReport, clean_samples, cleaned_gps, cleaned_imu
from gsvloc.fusion.ekf import InsEkf
from gsvloc.fusion.heading_search import HeadingSearch, HeadingSearchResult
from gsvloc.fusion.options import InsOptions
from gsvloc.fusion.propagation import GRAVITY_M_S2
from gsvloc.fusion.runner import (MIN_START_SPEED_M_S, FilterEvent, FusedTrack, InsRunner, course_from_fixes,
                                  fuse_imu_gnss)
from gsvloc.fusion.smoother import RtsSmoother, SmoothedState
from gsvloc.fusion.update import Measurement, UpdateReport, gated_update, update_position_fix

__all__ = ["CleaningReport", "FilterEvent", "FusedTrack", "GRAVITY_M_S2", "HeadingSearch", "HeadingSearchResult",
           "InsEkf", "InsOptions", "InsRunner",
           "MIN_START_SPEED_M_S", "Measurement", "RtsSmoother", "SmoothedState", "UpdateReport", "clean_samples", "cleaned_gps", "cleaned_imu", "course_from_fixes",
           "fuse_imu_gnss", "gated_update", "measurements", "state", "update_position_fix"]
