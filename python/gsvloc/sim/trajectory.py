"""Routes and vehicle trajectories for the synthetic urban drive.

A route is a planar path of straights and turns. Each turn is a circular arc
entered and left through short clothoids (curvature ramping linearly with arc
length), so heading, yaw rate and lateral acceleration are continuous.
:func:`drive` puts a speed profile on a route: accelerations within the
limits, slow enough for each turn's lateral-acceleration limit, standing
still at the stops and at both ends, with the acceleration ramping over
``accel_ramp_s`` (bounded jerk). The result is analytic in time, so its
position, velocity and acceleration are exact derivatives of one another,
which is what the IMU simulation needs.

Convention:
    Local ENU metres (x east, y north, z up) about the dataset's origin; the
    route starts at (0, 0) and lies in the plane z = 0, the ground under the
    vehicle's reference point. ``s`` is arc length along the route in metres.
    Headings in degrees clockwise from north, in [0, 360). Curvature in 1/m,
    signed: positive turns right (heading increasing). Times in seconds from
    the start of the drive. The body frame is the vehicle's, which is also the
    phone's device frame: x forward, y right, z down (FRD); the body stays
    level (pitch and roll zero). Arrays are float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gsvloc._options import Options, check_generator, check_number, fail
from gsvloc.geometry import enu_from_body

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(16)
_POLYLINE_SPACING_M = 0.5
_ARC_LENGTH_TOLERANCE_M = 1e-6
_TIME_TOLERANCE_S = 1e-9
DEFAULT_MIN_STRAIGHT_M = 40.0  # m, the shortest straight of a route long enough for it
SHORTEST_STRAIGHT_M = 10.0  # m, the shortest straight a short route scales down to (room for a stop line)


@dataclass(frozen=True)
class RouteOptions(Options):
    """How to lay out a route and drive it (:func:`make_route`, :func:`drive`).

    Convention:
        Metres, seconds, degrees (clockwise from north for headings).
    """

    length_m: float = 1000.0  # m, total arc length of the route
    num_turns: int = 2  # turns, at least 2; each goes left or right at random
    turn_angle_deg: float = 90.0  # deg, mean magnitude of a turn's heading change
    turn_angle_spread_deg: float = 10.0  # deg, magnitudes are uniform in turn_angle_deg +- this
    turn_radius_m: float = 12.0  # m, radius of each turn's circular arc
    transition_length_m: float = 6.0  # m, clothoid on either side of each arc (0: arcs meet straights)
    # m, shortest straight between (and before and after) the turns; None scales with the route: 40 m where that
    # fits, else half of each straight's share of the length left after the turns, but at least 10 m
    min_straight_m: float | None = None
    start_heading_deg: float | None = None  # deg, initial heading; None draws it uniformly in [0, 360)
    num_stops: int = 1  # stops, each before a different turn (at most num_turns)
    stop_before_turn_m: float = 8.0  # m, from a stop line to the start of the turn after it
    stop_duration_s: float = 5.0  # s, standing still at each stop
    rest_at_start_s: float = 2.0  # s, standing still before moving off
    rest_at_end_s: float = 2.0  # s, standing still after arriving
    cruise_speed_m_s: float = 10.0  # m/s, speed on the straights (36 km/h)
    cruise_speed_spread_m_s: float = 1.0  # m/s, with an rng each straight's speed is cruise +- this (uniform)
    max_accel_m_s2: float = 1.5  # m/s^2, largest forward acceleration
    max_decel_m_s2: float = 2.0  # m/s^2, largest braking deceleration (positive)
    max_lateral_accel_m_s2: float = 2.5  # m/s^2, largest centripetal acceleration in a turn
    accel_ramp_s: float = 1.0  # s, time over which the acceleration builds up (jerk <= accel / ramp)

    def check(self) -> None:
        check_number(self, "length_m", low=0.0, low_open=True)
        check_number(self, "num_turns", low=2, integer=True)
        check_number(self, "turn_angle_spread_deg", low=0.0)
        check_number(self, "turn_angle_deg", low=self.turn_angle_spread_deg, low_open=True,
                     high=180.0 - self.turn_angle_spread_deg, high_open=True)
        check_number(self, "turn_radius_m", low=0.0, low_open=True)
        smallest_turn_m = np.radians(self.turn_angle_deg - self.turn_angle_spread_deg) * self.turn_radius_m
        check_number(self, "transition_length_m", low=0.0, high=smallest_turn_m)
        if self.min_straight_m is not None:
            check_number(self, "min_straight_m", low=0.0, low_open=True)
        if self.start_heading_deg is not None:
            check_number(self, "start_heading_deg")
        check_number(self, "num_stops", low=0, high=self.num_turns, integer=True)
        straight_m = self.effective_min_straight_m()
        if self.num_stops:
            check_number(self, "stop_before_turn_m", low=0.0, high=straight_m, high_open=True)
        else:
            check_number(self, "stop_before_turn_m", low=0.0)
        check_number(self, "stop_duration_s", low=0.0)
        check_number(self, "rest_at_start_s", low=0.0)
        check_number(self, "rest_at_end_s", low=0.0)
        check_number(self, "cruise_speed_spread_m_s", low=0.0)
        check_number(self, "cruise_speed_m_s", low=self.cruise_speed_spread_m_s, low_open=True)
        check_number(self, "max_accel_m_s2", low=0.0, low_open=True)
        check_number(self, "max_decel_m_s2", low=0.0, low_open=True)
        check_number(self, "max_lateral_accel_m_s2", low=0.0, low_open=True)
        check_number(self, "accel_ramp_s", low=0.0, low_open=True)
        shortest_m = self.min_length_m()
        if self.length_m < shortest_m:
            smaller = ["turn_radius_m", "turn_angle_deg"] + (["min_straight_m"] if self.min_straight_m else [])
            change = ("fewer num_turns or " if self.num_turns > 2 else "") + f"a smaller {' or '.join(smaller)}"
            fail(self, "length_m", f"is too short for {self.num_turns} turns of up to {self._largest_turn_m():.1f} m "
                                   f"and {self.num_turns + 1} straights of at least {straight_m:.1f} m: give "
                                   f"length_m >= {math.ceil(shortest_m * 10) / 10:.1f}, or {change}")

    def _largest_turn_m(self) -> float:
        """Arc length of the longest turn the options allow (m)."""
        return float(np.radians(self.turn_angle_deg + self.turn_angle_spread_deg) * self.turn_radius_m
                     + self.transition_length_m)

    def effective_min_straight_m(self) -> float:
        """The shortest straight of the route (m): ``min_straight_m``, or when None, scaled to ``length_m``.

        The scaled floor is :data:`DEFAULT_MIN_STRAIGHT_M` (40 m) wherever the longest possible
        turns and straights that long fit (so every such route is what it always was); on a
        shorter route, half of each straight's share of the length left after the turns (so that
        the straights still differ), but never below :data:`SHORTEST_STRAIGHT_M` (10 m).
        """
        if self.min_straight_m is not None:
            return float(self.min_straight_m)
        share_m = (self.length_m - self.num_turns * self._largest_turn_m()) / (self.num_turns + 1)
        if share_m >= DEFAULT_MIN_STRAIGHT_M:
            return DEFAULT_MIN_STRAIGHT_M
        return float(max(0.5 * share_m, SHORTEST_STRAIGHT_M))

    def min_length_m(self) -> float:
        """The shortest ``length_m`` these options lay out (m): the longest turns and the shortest straights."""
        straight_m = SHORTEST_STRAIGHT_M if self.min_straight_m is None else float(self.min_straight_m)
        return self.num_turns * self._largest_turn_m() + (self.num_turns + 1) * straight_m


class Route:
    """A planar route: straights and clothoid-arc-clothoid turns, tangent and curvature continuous.

    Built by :func:`make_route`. Its arrays are read-only.

    Attributes:
        length_m: total arc length (m).
        start_heading_deg: heading at s = 0 (deg, clockwise from north).
        turn_angles_deg: (T,) signed heading change of each turn (deg, positive right).
        turn_radius_m: (T,) radius of each turn's circular arc (m).
        turn_s: (T, 2) arc length where each turn starts and ends (m).
        straight_s: (T + 1, 2) arc length where each straight starts and ends (m).
        stop_s: (K,) arc length of each stop line, on a straight before a turn (m), increasing.
        polyline_enu: (M, 2) vertices (east, north) along the route, at most 0.5 m apart,
            from (0, 0) to the end.

    Convention:
        ENU metres, start at (0, 0); ``s`` in metres; headings clockwise from north;
        curvature in 1/m, positive turning right.
    """

    def __init__(self, start_heading_deg: float, segment_length_m, segment_curvature, segment_curvature_rate,
                 turn_angles_deg, turn_radius_m, turn_s, straight_s, stop_s):
        """Internal: use :func:`make_route`.

        Args:
            start_heading_deg: heading at s = 0 (deg).
            segment_length_m: (K,) length of each piece of constant curvature rate (m).
            segment_curvature: (K,) curvature at the start of each piece (1/m).
            segment_curvature_rate: (K,) d(curvature)/ds within each piece (1/m^2).
            turn_angles_deg, turn_radius_m, turn_s, straight_s, stop_s: as the attributes.
        """
        lengths = np.asarray(segment_length_m, dtype=np.float64)
        self._kappa0 = np.asarray(segment_curvature, dtype=np.float64)
        self._kappa_rate = np.asarray(segment_curvature_rate, dtype=np.float64)
        self._s0 = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        self.length_m = float(lengths.sum())
        self.start_heading_deg = float(start_heading_deg)
        turning = self._kappa0 * lengths + 0.5 * self._kappa_rate * lengths ** 2
        self._heading0_rad = np.radians(start_heading_deg) + np.concatenate([[0.0], np.cumsum(turning)[:-1]])
        self._p0 = np.zeros((len(lengths), 2))
        steps = self._integrate_tangent(np.arange(len(lengths)), lengths)
        self._p0[1:] = np.cumsum(steps, axis=0)[:-1]
        self.turn_angles_deg = np.asarray(turn_angles_deg, dtype=np.float64)
        self.turn_radius_m = np.asarray(turn_radius_m, dtype=np.float64)
        self.turn_s = np.asarray(turn_s, dtype=np.float64).reshape(-1, 2)
        self.straight_s = np.asarray(straight_s, dtype=np.float64).reshape(-1, 2)
        self.stop_s = np.asarray(stop_s, dtype=np.float64)
        count = int(np.ceil(self.length_m / _POLYLINE_SPACING_M)) + 1
        self.polyline_enu = self.position_at(np.linspace(0.0, self.length_m, count))
        for array in (self._kappa0, self._kappa_rate, self._s0, self._heading0_rad, self._p0, self.turn_angles_deg,
                      self.turn_radius_m, self.turn_s, self.straight_s, self.stop_s, self.polyline_enu):
            array.flags.writeable = False

    def _segment(self, s, function: str) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(s, dtype=np.float64)
        if s.size and (not np.all(np.isfinite(s)) or s.min() < -_ARC_LENGTH_TOLERANCE_M
                       or s.max() > self.length_m + _ARC_LENGTH_TOLERANCE_M):
            raise ValueError(f"Route.{function}: s must be finite and in [0, {self.length_m}] m "
                             f"(got values in [{np.nanmin(s)}, {np.nanmax(s)}])")
        s = np.clip(s, 0.0, self.length_m)
        index = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._s0) - 1)
        return index, s - self._s0[index]

    def _heading_rad(self, index, u):
        return self._heading0_rad[index] + self._kappa0[index] * u + 0.5 * self._kappa_rate[index] * u ** 2

    def _integrate_tangent(self, index, u):
        """Displacement from each segment's start over u metres: 16-point Gauss-Legendre of the unit tangent.

        The heading is quadratic in s and each segment turns by at most ~2 rad, so the rule is exact
        to rounding.
        """
        nodes = u[..., None] * (_GAUSS_NODES + 1.0) / 2.0
        heading = self._heading_rad(index[..., None], nodes)
        east = (np.sin(heading) @ _GAUSS_WEIGHTS) * u / 2.0
        north = (np.cos(heading) @ _GAUSS_WEIGHTS) * u / 2.0
        return np.stack([east, north], axis=-1)

    def position_at(self, s) -> np.ndarray:
        """(east, north) in metres at arc length s; shape s.shape + (2,)."""
        index, u = self._segment(s, "position_at")
        return self._p0[index] + self._integrate_tangent(index, u)

    def heading_deg_at(self, s) -> np.ndarray:
        """Heading of the direction of travel at arc length s (deg clockwise from north, in [0, 360))."""
        return _heading_in_0_360(np.degrees(self._heading_rad(*self._segment(s, "heading_deg_at"))))

    def curvature_at(self, s) -> np.ndarray:
        """Signed curvature at arc length s (1/m, positive turning right)."""
        index, u = self._segment(s, "curvature_at")
        return self._kappa0[index] + self._kappa_rate[index] * u

    def _heading_and_curvature(self, s) -> tuple[np.ndarray, np.ndarray]:
        index, u = self._segment(s, "state")
        return self._heading_rad(index, u), self._kappa0[index] + self._kappa_rate[index] * u


def make_route(options: RouteOptions, rng: np.random.Generator) -> Route:
    """Lay out a random route: straights joined by turns, with stops before some of the turns.

    The route has exactly ``options.length_m`` of arc length. Turn magnitudes are uniform in
    ``turn_angle_deg +- turn_angle_spread_deg``, each left or right with equal odds; the length
    left after the turns is split at random among the straights, each at least
    ``min_straight_m`` (:meth:`RouteOptions.effective_min_straight_m`: by default 40 m, less on a
    short route). Each stop lies ``stop_before_turn_m`` before a different turn, chosen at
    random. The same generator state gives the same route.

    Args:
        options: the layout (its driving fields are used by :func:`drive`).
        rng: the random generator.

    Returns:
        The route.

    Raises:
        ValueError: an option is invalid (named in the message).
        TypeError: rng is not a numpy.random.Generator.

    Convention:
        ENU metres from (0, 0); headings clockwise from north; turn angles positive to the right.
    """
    options.check()
    check_generator("make_route", rng)
    if options.start_heading_deg is None:
        start_heading_deg = rng.uniform(0.0, 360.0)
    else:
        start_heading_deg = float(_heading_in_0_360(options.start_heading_deg))
    n = options.num_turns
    magnitudes_deg = rng.uniform(options.turn_angle_deg - options.turn_angle_spread_deg,
                                 options.turn_angle_deg + options.turn_angle_spread_deg, size=n)
    angles_deg = rng.choice([-1.0, 1.0], size=n) * magnitudes_deg
    transition_m = options.transition_length_m
    turn_lengths_m = np.radians(magnitudes_deg) * options.turn_radius_m + transition_m
    min_straight_m = options.effective_min_straight_m()
    spare_m = options.length_m - turn_lengths_m.sum() - (n + 1) * min_straight_m
    straights_m = min_straight_m + spare_m * rng.dirichlet(np.ones(n + 1))
    stop_turns = np.sort(rng.choice(n, size=options.num_stops, replace=False))

    lengths, kappa0, kappa_rate = [], [], []

    def add(length_m: float, curvature: float, curvature_rate: float) -> None:
        if length_m > 0.0:
            lengths.append(length_m)
            kappa0.append(curvature)
            kappa_rate.append(curvature_rate)

    turn_s: list[tuple[float, float]] = []
    straight_s: list[tuple[float, float]] = []
    s = 0.0
    for i in range(n + 1):
        add(straights_m[i], 0.0, 0.0)
        straight_s.append((s, s + straights_m[i]))
        s += straights_m[i]
        if i == n:
            break
        kappa = np.sign(angles_deg[i]) / options.turn_radius_m
        if transition_m > 0.0:
            add(transition_m, 0.0, kappa / transition_m)
        add(turn_lengths_m[i] - 2.0 * transition_m, kappa, 0.0)
        if transition_m > 0.0:
            add(transition_m, kappa, -kappa / transition_m)
        turn_s.append((s, s + turn_lengths_m[i]))
        s += turn_lengths_m[i]
    turns = np.asarray(turn_s)
    return Route(start_heading_deg, lengths, kappa0, kappa_rate, angles_deg, np.full(n, options.turn_radius_m),
                 turns, straight_s, turns[stop_turns, 0] - options.stop_before_turn_m)


def _heading_in_0_360(heading_deg):
    """Headings reduced into [0, 360) (np.mod alone can round -1e-17 up to 360)."""
    heading = np.mod(heading_deg, 360.0)
    return np.where(heading >= 360.0, 0.0, heading)


@dataclass(frozen=True)
class TrajectoryState:
    """The vehicle's state at N times (:meth:`Trajectory.state_at`).

    Convention:
        ENU metres, m/s, m/s^2; z = 0 is the ground under the reference point. ``heading_deg``
        clockwise from north in [0, 360), ``yaw_rate_rad_s`` its rate (positive turning right,
        equal to the body's angular rate about its down axis). The body is level.
    """

    t_s: np.ndarray  # (N,) s
    s_m: np.ndarray  # (N,) m, arc length along the route
    speed_m_s: np.ndarray  # (N,) m/s, >= 0
    position_enu: np.ndarray  # (N, 3) m
    velocity_enu: np.ndarray  # (N, 3) m/s
    acceleration_enu: np.ndarray  # (N, 3) m/s^2, second derivative of position_enu
    heading_deg: np.ndarray  # (N,) deg
    yaw_rate_rad_s: np.ndarray  # (N,) rad/s

    def enu_from_body(self) -> np.ndarray:
        """(N, 3, 3) rotations from the level body frame (FRD) to ENU (:func:`gsvloc.geometry.enu_from_body`)."""
        return enu_from_body(self.heading_deg)


class Trajectory:
    """A drive along a route, analytic in time (:func:`drive`).

    The speed profile is a sequence of constant-acceleration pieces (0, +max_accel or
    -max_decel) averaged over a sliding window of ``accel_ramp_s``. The window makes the
    acceleration continuous and piecewise linear in time; position, speed and acceleration are
    the exact window averages of the piecewise polynomials, so each is the exact derivative of
    the one before.

    Attributes:
        route: the route driven.
        duration_s: the drive lasts from t = 0 to duration_s, at rest at both ends.
        stop_t_s: (K, 2) start and end time of the standstill at each of ``route.stop_s``.
    """

    def __init__(self, route: Route, piece_t0_s, piece_s0_m, piece_v0_m_s, piece_a_m_s2, ramp_s: float,
                 stop_t_s):
        """Internal: use :func:`drive`.

        Args:
            route: the route.
            piece_t0_s: (P + 1,) start times of the unsmoothed pieces and the end of the last;
                the first is -ramp_s / 2 and the last duration_s + ramp_s / 2.
            piece_s0_m, piece_v0_m_s, piece_a_m_s2: (P,) arc length, speed and acceleration at
                the start of each piece.
            ramp_s: width of the averaging window (s).
            stop_t_s: (K, 2) standstill intervals at the stops (s).
        """
        self.route = route
        self._t0 = np.asarray(piece_t0_s, dtype=np.float64)
        self._s0 = np.asarray(piece_s0_m, dtype=np.float64)
        self._v0 = np.asarray(piece_v0_m_s, dtype=np.float64)
        self._a = np.asarray(piece_a_m_s2, dtype=np.float64)
        self._ramp_s = float(ramp_s)
        dt = np.diff(self._t0)
        area = self._s0 * dt + self._v0 * dt ** 2 / 2.0 + self._a * dt ** 3 / 6.0
        self._area0 = np.concatenate([[0.0], np.cumsum(area)[:-1]])
        self.duration_s = float(self._t0[-1] - self._ramp_s / 2.0)
        self.stop_t_s = np.asarray(stop_t_s, dtype=np.float64).reshape(-1, 2)
        for array in (self._t0, self._s0, self._v0, self._a, self._area0, self.stop_t_s):
            array.flags.writeable = False

    def _raw(self, t):
        """Unsmoothed time integral of s, s and v at times t (within the pieces' span)."""
        k = np.clip(np.searchsorted(self._t0, t, side="right") - 1, 0, len(self._s0) - 1)
        u = t - self._t0[k]
        s0, v0, a = self._s0[k], self._v0[k], self._a[k]
        area = self._area0[k] + s0 * u + v0 * u ** 2 / 2.0 + a * u ** 3 / 6.0
        return area, s0 + v0 * u + a * u ** 2 / 2.0, v0 + a * u

    def state_at(self, t_s) -> TrajectoryState:
        """The vehicle's state at times t_s (scalar or (N,), in [0, duration_s]).

        Raises:
            ValueError: a time is not finite or outside [0, duration_s].
        """
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64)).ravel()
        if t.size and (not np.all(np.isfinite(t)) or t.min() < -_TIME_TOLERANCE_S
                       or t.max() > self.duration_s + _TIME_TOLERANCE_S):
            raise ValueError(f"Trajectory.state_at: t_s must be finite and in [0, {self.duration_s}] s "
                             f"(got values in [{np.nanmin(t)}, {np.nanmax(t)}])")
        t = np.clip(t, 0.0, self.duration_s)
        half = self._ramp_s / 2.0
        area_hi, s_hi, v_hi = self._raw(t + half)
        area_lo, s_lo, v_lo = self._raw(t - half)
        s = np.clip((area_hi - area_lo) / self._ramp_s, 0.0, self.route.length_m)
        speed = (s_hi - s_lo) / self._ramp_s
        accel = (v_hi - v_lo) / self._ramp_s
        heading_rad, curvature = self.route._heading_and_curvature(s)
        forward = np.stack([np.sin(heading_rad), np.cos(heading_rad), np.zeros_like(s)], axis=-1)
        right = np.stack([np.cos(heading_rad), -np.sin(heading_rad), np.zeros_like(s)], axis=-1)
        position = np.concatenate([self.route.position_at(s), np.zeros((len(s), 1))], axis=1)
        return TrajectoryState(
            t_s=t,
            s_m=s,
            speed_m_s=speed,
            position_enu=position,
            velocity_enu=speed[:, None] * forward,
            acceleration_enu=accel[:, None] * forward + (speed ** 2 * curvature)[:, None] * right,
            heading_deg=_heading_in_0_360(np.degrees(heading_rad)),
            yaw_rate_rad_s=curvature * speed,
        )


def _speed_limit_squared(s, zone_lo, zone_hi, zone_v2, accel, decel):
    """Largest feasible speed squared at s given speed limits on zones [lo, hi].

    Accelerating at most ``accel`` after a zone and braking at most ``decel`` before it,
    v(s)^2 <= v_k^2 + 2 accel max(0, s - hi_k) + 2 decel max(0, lo_k - s) for every zone k;
    the profile is the minimum over the zones.
    """
    s = np.asarray(s)[:, None]
    bound = zone_v2 + 2.0 * accel * np.maximum(0.0, s - zone_hi) + 2.0 * decel * np.maximum(0.0, zone_lo - s)
    return bound.min(axis=1)


def drive(route: Route, options: RouteOptions, rng: np.random.Generator | None = None) -> Trajectory:
    """Drive a route: the fastest speed profile within the limits, with the stops.

    On each straight the target speed is ``cruise_speed_m_s`` (with ``rng``, uniform in
    cruise +- ``cruise_speed_spread_m_s``, one draw per straight). Through each turn, and over
    ``accel_ramp_s`` times the top speed before and after it, the speed is at most
    sqrt(max_lateral_accel_m_s2 * turn radius), and at most the neighbouring straights' speeds.
    The vehicle rests ``rest_at_start_s`` at the start, ``stop_duration_s`` at each stop and
    ``rest_at_end_s`` at the end. Between these limits it accelerates and brakes as hard as
    allowed; averaging over ``accel_ramp_s`` then bounds the jerk without breaking any limit.

    Args:
        route: the route (from :func:`make_route`).
        options: the driving fields are used; the layout fields are ignored.
        rng: random generator for the per-straight speeds; None drives every straight at
            ``cruise_speed_m_s``.

    Returns:
        The trajectory.

    Raises:
        ValueError: an option is invalid (named in the message).
        TypeError: rng is neither None nor a numpy.random.Generator.

    Convention:
        Speeds m/s, accelerations m/s^2, times s from the start of the drive.
    """
    options.check()
    n_straights = len(route.straight_s)
    if rng is None:
        speeds = np.full(n_straights, float(options.cruise_speed_m_s))
    else:
        check_generator("drive", rng)
        speeds = rng.uniform(options.cruise_speed_m_s - options.cruise_speed_spread_m_s,
                             options.cruise_speed_m_s + options.cruise_speed_spread_m_s, size=n_straights)
    ramp = float(options.accel_ramp_s)
    accel, decel = float(options.max_accel_m_s2), float(options.max_decel_m_s2)
    length = route.length_m
    # A turn's limit covers the distance the averaging window can span, so the averaged speed
    # obeys it wherever the averaged position is in the turn.
    margin = ramp * speeds.max()
    turn_v = np.minimum(np.sqrt(options.max_lateral_accel_m_s2 * route.turn_radius_m),
                        np.minimum(speeds[:-1], speeds[1:]))
    points = np.concatenate([[0.0, length], route.stop_s])
    zone_lo = np.concatenate([route.straight_s[:, 0], np.maximum(route.turn_s[:, 0] - margin, 0.0), points])
    zone_hi = np.concatenate([route.straight_s[:, 1], np.minimum(route.turn_s[:, 1] + margin, length), points])
    zone_v2 = np.concatenate([speeds, turn_v, np.zeros(len(points))]) ** 2

    # The profile in v^2 is piecewise linear; it can bend only at a zone edge or where two of
    # the zones' lines (flat, rising at 2 accel, falling at 2 decel) cross.
    slopes = np.concatenate([np.zeros_like(zone_v2), np.full_like(zone_v2, 2.0 * accel),
                             np.full_like(zone_v2, -2.0 * decel)])
    offsets = np.concatenate([zone_v2, zone_v2 - 2.0 * accel * zone_hi, zone_v2 + 2.0 * decel * zone_lo])
    ds = slopes[:, None] - slopes[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        crossings = (offsets[None, :] - offsets[:, None]) / ds
    crossings = crossings[(ds != 0.0) & (crossings > 0.0) & (crossings < length)]
    knots = np.unique(np.concatenate([zone_lo, zone_hi, crossings]))
    knots = knots[np.min(np.abs(knots[:, None] - points[None, :]), axis=1) > 1e-6]
    knots = np.unique(np.concatenate([knots, points]))
    knots = knots[np.concatenate([[True], np.diff(knots) > 1e-9])]
    v = np.sqrt(_speed_limit_squared(knots, zone_lo, zone_hi, zone_v2, accel, decel))
    is_stop = np.isin(knots, route.stop_s)

    durations = [options.rest_at_start_s + ramp]
    s0, v0, a = [0.0], [0.0], [0.0]
    stop_starts = []
    for i in range(len(knots) - 1):
        dt = 2.0 * (knots[i + 1] - knots[i]) / (v[i] + v[i + 1])
        durations.append(dt)
        s0.append(knots[i])
        v0.append(v[i])
        a.append((v[i + 1] - v[i]) / dt)
        if is_stop[i + 1]:
            stop_starts.append(len(durations))
            durations.append(options.stop_duration_s + ramp)
            s0.append(knots[i + 1])
            v0.append(0.0)
            a.append(0.0)
    durations.append(options.rest_at_end_s + ramp)
    s0.append(length)
    v0.append(0.0)
    a.append(0.0)
    t0 = np.concatenate([[0.0], np.cumsum(durations)]) - ramp / 2.0
    stop_begin = t0[stop_starts] + ramp / 2.0
    stop_t_s = np.stack([stop_begin, stop_begin + options.stop_duration_s], axis=-1)
    return Trajectory(route, t0, s0, v0, a, ramp, stop_t_s)
