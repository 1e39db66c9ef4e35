"""Options of the INS / error-state EKF: noise densities, initial sigmas, gating."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gsvloc._options import Options, check_number, fail
from gsvloc.types import IMU_MAX_ACCEL_M_S2, IMU_MAX_GYRO_RAD_S

# A heading hypothesis' heading 1-sigma as a fraction of the spacing of the search: that of a uniform
# distribution over its share of the span, 1 / sqrt(12).
HEADING_SEARCH_SIGMA_FRACTION = 1.0 / math.sqrt(12.0)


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
    # The scale error of VO velocities (state.VO_SCALE): the AR poses that scale VO drift by about 1 % of the
    # distance travelled, correlated over tens of metres; a first-order Gauss-Markov process in distance
    vo_scale_sigma: float = 0.01  # its stationary 1-sigma (a fraction of the speed)
    vo_scale_correlation_m: float = 100.0  # m, the distance over which it decorrelates
    max_update_rate_hz: float = 5.0  # speed and constraint updates at most this often: their errors are correlated
    gate_probability: float = 0.999  # chi-square quantile of the gate; 1 disables gating
    max_rejections: int = 3  # after this many position fixes of one kind rejected with no position fix of any
    # kind accepted in between, the next one resets: the position and velocity covariance is inflated by its
    # innovation first (0: never)
    # Street-view fixes that share a panorama share its metadata error: each panorama's offset is a state
    # (InsEkf.update_streetview), at most this many, those used longest ago marginalised out (0: none, every fix
    # is independent of the others)
    max_panorama_states: int = 30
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
    # Heading search (gsvloc.fusion.heading_search): a start from a course with a heading sigma beyond the EKF's
    # linear range runs a bank of filters at heading offsets and keeps the one the measurements favour
    heading_search_above_deg: float = 3.0  # deg, init_heading_sigma_deg above this searches the heading; 0: never
    heading_search_spacing_deg: float = 6.0  # deg, at most this between neighbouring hypotheses
    heading_search_span_sigmas: float = 3.0  # the hypotheses span +- this many init_heading_sigma_deg (360 at most)
    heading_search_weight: float = 0.99  # the bank collapses once its best hypothesis holds this share of the weight,
    heading_search_spread_ratio: float = 1.05  # or the hypotheses agree: the bank's heading sigma about the best
    # state is within this factor of the best's own (1: only by weight)
    heading_search_max_s: float = 30.0  # s, or once it has run this long
    heading_search_prune_weight: float = 1e-6  # hypotheses with a smaller weight leave the bank
    heading_search_inflate: bool = True  # collapse with the bank's covariance about the kept state (its spread)

    def check(self) -> None:
        for name in ("gyro_noise_rad_s_sqrt_hz", "accel_noise_m_s2_sqrt_hz", "gyro_bias_walk_rad_s2_sqrt_hz",
                     "accel_bias_walk_m_s3_sqrt_hz", "init_attitude_sigma_deg", "init_heading_sigma_deg",
                     "init_position_sigma_m", "init_velocity_sigma_m_s", "init_gyro_bias_sigma_rad_s",
                     "init_accel_bias_sigma_m_s2", "vertical_sigma_factor", "speed_sigma_m_s", "max_dt_s",
                     "vo_scale_sigma", "vo_scale_correlation_m"):
            check_number(self, name, low=0.0, low_open=True)
        check_number(self, "nonholonomic_sigma_m_s", low=0.0)
        check_number(self, "max_update_rate_hz", low=0.0, low_open=True)
        check_number(self, "gate_probability", low=0.0, high=1.0, low_open=True)
        check_number(self, "max_rejections", low=0, integer=True)
        check_number(self, "max_panorama_states", low=0, integer=True)
        for name in ("max_accel_m_s2", "max_gyro_rad_s"):
            check_number(self, name, low=0.0)
        for name in ("max_speed_m_s", "max_position_sigma_m", "divergence_innovation_m"):
            check_number(self, name, low=0.0, low_open=True)
        check_number(self, "heading_search_above_deg", low=0.0)
        for name in ("heading_search_spacing_deg", "heading_search_span_sigmas", "heading_search_max_s"):
            check_number(self, name, low=0.0, low_open=True)
        check_number(self, "heading_search_weight", low=0.0, high=1.0, low_open=True)
        check_number(self, "heading_search_spread_ratio", low=1.0)
        check_number(self, "heading_search_prune_weight", low=0.0, high=self.heading_search_weight, high_open=True)
        if not isinstance(self.heading_search_inflate, bool):
            fail(self, "heading_search_inflate", "must be a bool")
        if self.heading_search_above_deg > 0 and \
                HEADING_SEARCH_SIGMA_FRACTION * self.heading_search_spacing_deg >= self.heading_search_above_deg:
            fail(self, "heading_search_spacing_deg", f"must give hypotheses narrower than heading_search_above_deg "
                 f"({self.heading_search_above_deg!r} deg): each one's heading sigma is "
                 f"{HEADING_SEARCH_SIGMA_FRACTION:.3g} times the spacing")


__all__ = ["HEADING_SEARCH_SIGMA_FRACTION", "InsOptions"]
