"""Options of the INS / error-state EKF: noise densities, initial sigmas, gating."""

from __future__ import annotations

from dataclasses import dataclass

from gsvloc._options import Options, check_number
from gsvloc.types import IMU_MAX_ACCEL_M_S2, IMU_MAX_GYRO_RAD_S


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
    # Physical plausibility of an IMU sample (norms; consumer IMU full scales): a sample beyond either is
    # refused by the reader, the cleaning and the prediction, which coasts over it (0: no limit)
    max_accel_m_s2: float = IMU_MAX_ACCEL_M_S2  # m/s^2, |specific force|, 16 g
    max_gyro_rad_s: float = IMU_MAX_GYRO_RAD_S  # rad/s, |angular rate|, 2000 deg/s
    # Divergence: a state beyond any of these is no estimate; the filter says so and restarts from the next
    # GNSS (or street-view) fix. Non-finite values, an asymmetric covariance or a non-positive variance always are.
    max_speed_m_s: float = 100.0  # m/s, the speed of the state (360 km/h)
    max_position_sigma_m: float = 1000.0  # m, the horizontal position 1-sigma of the covariance
    divergence_innovation_m: float = 250.0  # m, GNSS fixes this far from the state, rejected max(1,
    # max_rejections) times in a row, mean the state diverged (instead of the reset above)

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
        for name in ("max_accel_m_s2", "max_gyro_rad_s"):
            check_number(self, name, low=0.0)
        for name in ("max_speed_m_s", "max_position_sigma_m", "divergence_innovation_m"):
            check_number(self, name, low=0.0, low_open=True)


__all__ = ["InsOptions"]
