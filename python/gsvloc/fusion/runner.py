"""The filter over whole logs: the start from GNSS, prediction at IMU rate, GNSS and speed updates on time.

Convention:
    ENU metres about the :class:`gsvloc.LocalFrame` given; times in seconds on the
    logs' clock; headings clockwise from north; IMU in device FRD axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gsvloc.fusion.ekf import InsEkf
from gsvloc.fusion.heading_search import HeadingSearch, HeadingSearchResult
from gsvloc.fusion.options import InsOptions
from gsvloc.fusion.state import POSITION, VELOCITY
from gsvloc.fusion.update import UpdateReport
from gsvloc.geo import LocalFrame
from gsvloc.geometry import heading_deg_of
from gsvloc.types import GnssCourse, GpsFixes, ImuSamples, SpeedSamples, implausible_imu_rows

MIN_START_SPEED_M_S = 2.0  # a course below this speed gives no heading to start from
REINIT_VELOCITY_SIGMA_M_S = 5.0  # velocity 1-sigma of a re-initialization without a course to take it from


@dataclass(frozen=True)
class FilterEvent:
    """Something that happened to the filter's state: it ``"diverged"`` or was ``"reinitialized"``.

    Attributes:
        t_s: when (the filter's time).
        kind: "diverged" or "reinitialized".
        message: why it diverged (the failed check, with its value), or what it was re-initialized from.
    """

    t_s: float
    kind: str
    message: str


@dataclass(frozen=True)
class FusedTrack:
    """The filter's output at IMU rate.

    Attributes:
        t_s: (N,) times.
        position_m, velocity_m_s: (N, 3) ENU.
        heading_deg: (N,) heading of the body x axis.
        position_sigma_m: (N, 3) 1-sigma of the ENU position.
        reports: every update, accepted or rejected.
        events: every divergence and re-initialization (:class:`FilterEvent`); while
            the filter is diverged, its recorded position, velocity and sigma are NaN.
    """

    t_s: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    heading_deg: np.ndarray
    position_sigma_m: np.ndarray
    reports: list[UpdateReport]
    events: tuple[FilterEvent, ...] = ()

    def position_at(self, t_s) -> np.ndarray:
        """ENU positions at times ``t_s`` (linear interpolation; NaN outside the track)."""
        t = np.asarray(t_s, float)
        out = np.stack([np.interp(t, self.t_s, self.position_m[:, i], left=np.nan, right=np.nan) for i in range(3)],
                       axis=-1)
        return out

    def rejected(self, kind: str | None = None) -> list[UpdateReport]:
        return [r for r in self.reports if not r.accepted and (kind is None or r.kind == kind)]


def course_from_fixes(gps: GpsFixes, frame: LocalFrame, *, min_baseline_m: float = 10.0,
                      max_span_s: float = 10.0) -> GnssCourse:
    """A GNSS course over ground from the fixes themselves, for logs without one.

    Each fix gets the bearing and speed of the displacement from the latest earlier fix
    at least ``min_baseline_m`` away (and at most ``max_span_s`` earlier); fixes without
    one get speed 0 (and bearing 0), which the filter treats as "course unknown".
    Differencing cancels most of a receiver's slowly varying error.

    Returns:
        A :class:`gsvloc.types.GnssCourse` row-aligned with ``gps``.
    """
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


class InsRunner:
    """The filter over an IMU log with GNSS (and speed), advanced in time by the caller.

    :func:`fuse_imu_gnss` runs it over a whole log; :func:`gsvloc.localize_sequence`
    stops it at every camera frame to add street-view and VO updates.

    The filter starts at the first GNSS fix whose course is faster than 2 m/s: position
    from the fix, heading and velocity from the course, roll and pitch from the mean
    specific force of the next second. Without a course, it is derived from the fixes
    (:func:`course_from_fixes`). IMU samples that are not finite, beyond the plausible
    norms (``options.max_accel_m_s2``, ``max_gyro_rad_s``) or not after the previous one
    are skipped (the first two counted in :attr:`num_imu_refused`). ``advance(t)`` predicts
    to exactly ``t`` (with the IMU interpolated there) and applies the GNSS and speed
    data up to ``t``.

    After every step the state's health is checked (:func:`gsvloc.fusion.health.divergence`,
    and GNSS fixes rejected far from the state, ``options.divergence_innovation_m``). A
    state that fails is no estimate: :attr:`diverged` says why, nothing more is predicted or
    updated, and at the first IMU sample after the next kept GNSS fix the filter restarts
    from it (heading and speed from its course, else the last healthy heading), or from
    what :meth:`reinitialize` is given (e.g. a street-view fix). Each is a :class:`FilterEvent`
    in :attr:`events`; the run goes on.

    A heading taken from a course (at the start, and at a restart from a GNSS fix) is
    only good to ``options.init_heading_sigma_deg``. When that is above
    ``options.heading_search_above_deg`` (beyond the EKF's linear range), the filter
    starts as a :class:`gsvloc.fusion.heading_search.HeadingSearch`: a bank of filters
    at heading offsets, each predicted and updated with everything the runner, or its
    caller through :attr:`ekf`, gives it, until it collapses to the hypothesis the
    measurements favour (:attr:`heading_searches` says how each search ended).
    :attr:`ekf` is the bank while it is live, then the kept :class:`InsEkf`.

    Args:
        imu: :class:`gsvloc.types.ImuSamples` (device FRD axes).
        gps: :class:`gsvloc.types.GpsFixes`.
        frame: the :class:`gsvloc.LocalFrame` of the ENU coordinates.
        course: the GNSS course (:class:`gsvloc.types.GnssCourse`), or None.
        speed: the vehicle speed (:class:`gsvloc.types.SpeedSamples`, e.g. CAN), or None.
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

    def __init__(self, imu: ImuSamples, gps: GpsFixes, frame: LocalFrame, *, course: GnssCourse | None = None,
                 speed: SpeedSamples | None = None, options: InsOptions | None = None,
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
        self.good = np.isfinite(self.imu_t)
        self.good[[row for row, _ in implausible_imu_rows(self.accel, self.gyro, options.max_accel_m_s2,
                                                          options.max_gyro_rad_s)]] = False
        self.course = course
        self.num_imu_refused_by_runner = 0
        self.events: list[FilterEvent] = []
        self.diverged = ""  # why the state is no estimate; "" while it is one
        self.num_far_rejections = 0  # GNSS fixes rejected in a row, farther than divergence_innovation_m
        kept = np.flatnonzero(self.gps_keep)
        course_at = self._course_at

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
        self.heading_searches: list[HeadingSearchResult] = []  # how each heading search ended
        ekf = InsEkf.start(t0, position, velocity, heading, self.accel[level] if level.any() else None, options,
                           forward_accel_m_s2=float(v1 - v0))
        # A heading from the course is searched; one given (heading_at) is taken as it is.
        self.ekf: InsEkf | HeadingSearch = self._searched(ekf) if heading_at is None else ekf
        self.last_heading_deg = heading  # of the last healthy state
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

    def _searched(self, ekf: InsEkf) -> InsEkf | HeadingSearch:
        """A heading search about ``ekf`` if init_heading_sigma_deg exceeds heading_search_above_deg, else ``ekf``."""
        above = self.options.heading_search_above_deg
        if above > 0 and self.options.init_heading_sigma_deg > above:
            return HeadingSearch.start(ekf, self.options)
        return ekf

    def _end_heading_search(self, reason: str = "") -> None:
        """Once the heading search has collapsed (or with ``reason``, made to), go on with the filter it kept."""
        bank = self.ekf
        if not isinstance(bank, HeadingSearch):
            return
        if reason:
            bank.collapse(reason)
        if bank.result is not None:
            self.ekf = bank.collapse()
            self.heading_searches.append(bank.result)

    @property
    def searching_heading(self) -> bool:
        """Whether :attr:`ekf` is a heading search still live (a bank of hypotheses)."""
        return isinstance(self.ekf, HeadingSearch)

    def _course_at(self, i: int) -> int | None:
        """The course row of fix i when it is fast enough to give a heading."""
        course, t_fix = self.course, self.gps.t_s[i]
        j = int(np.clip(np.searchsorted(course.t_s, t_fix), 0, len(course.t_s) - 1))
        ok = course.speed_m_s[j] > MIN_START_SPEED_M_S and abs(course.t_s[j] - t_fix) <= 1.0
        return j if ok else None

    def _record(self) -> None:
        e = self.ekf
        if self.diverged:
            nan = np.full(3, np.nan)
            self.track.append((e.t_s, nan, nan, math.nan, nan))
            return
        self.track.append((e.t_s, e.position_m.copy(), e.velocity_m_s.copy(), heading_deg_of(e.rotation),
                           np.sqrt(np.diag(e.covariance)[POSITION])))

    @property
    def num_imu_refused(self) -> int:
        """IMU samples skipped as not finite or implausible, plus intervals the prediction refused."""
        return self.num_imu_refused_by_runner + self.ekf.num_imu_refused

    @property
    def num_divergences(self) -> int:
        return sum(e.kind == "diverged" for e in self.events)

    @property
    def num_reinitializations(self) -> int:
        return sum(e.kind == "reinitialized" for e in self.events)

    def check_health(self) -> bool:
        """Check the state (:func:`gsvloc.fusion.health.divergence`, far rejected fixes); False once diverged.

        A failed check marks the filter diverged (:attr:`diverged`, a :class:`FilterEvent`).
        A heading search that has collapsed (or, diverged, is made to) hands over to the
        filter it kept here: :attr:`ekf` is that filter after.
        """
        if self.diverged:
            return False
        reason = self.ekf.divergence()
        limit = max(1, self.options.max_rejections)
        if not reason and self.num_far_rejections >= limit:
            reason = (f"{self.num_far_rejections} GNSS fixes in a row were rejected more than "
                      f"{self.options.divergence_innovation_m:g} m (divergence_innovation_m) from the state")
        self._end_heading_search("diverged" if reason else "")
        if reason:
            self.diverged = reason
            self.num_far_rejections = 0
            self.events.append(FilterEvent(self.ekf.t_s, "diverged", reason))
            return False
        self.last_heading_deg = heading_deg_of(self.ekf.rotation)
        return True

    def reinitialize(self, t_s: float, position_m, heading_deg: float, speed_m_s: float, source: str, *,
                     velocity_sigma_m_s: float | None = None, search_heading: bool = False) -> None:
        """Restart the filter at ``t_s`` (not before its time) from a position, a heading and a speed.

        Roll and pitch come from the IMU over the next second, as at the start; the
        covariance is the start's (:class:`InsOptions`' initial sigmas), the velocity's
        ``velocity_sigma_m_s`` when given. The updates so far and the counts are kept.

        Args:
            t_s: the time of the new state.
            position_m: (3,) ENU position of the device at ``t_s``.
            heading_deg: heading of the body x axis; speed_m_s: along it.
            source: what the state comes from, in words (for :attr:`events`).
            velocity_sigma_m_s: 1-sigma of each velocity axis, or None for the start's.
            search_heading: the heading is only as good as a course's: search it, as at the
                start, when ``init_heading_sigma_deg`` is above ``heading_search_above_deg``.
        """
        t_s = float(t_s)
        if not math.isfinite(t_s) or t_s < self.ekf.t_s:
            raise ValueError(f"InsRunner.reinitialize: t_s must not go back (from {self.ekf.t_s} to {t_s})")
        for name, value in (("heading_deg", heading_deg), ("speed_m_s", speed_m_s)):
            if not math.isfinite(value):
                raise ValueError(f"InsRunner.reinitialize: {name} must be finite (got {value!r})")
        position = np.asarray(position_m, float).reshape(3)
        if not np.all(np.isfinite(position)):
            raise ValueError(f"InsRunner.reinitialize: position_m must be finite (got {position.tolist()})")
        old = self.ekf
        b = math.radians(heading_deg)
        velocity = float(speed_m_s) * np.array([math.sin(b), math.cos(b), 0.0])
        level = self.good & (self.imu_t >= t_s) & (self.imu_t <= t_s + 1.0)
        ekf = InsEkf.start(t_s, position, velocity, heading_deg, self.accel[level] if level.any() else None,
                           self.options)
        if velocity_sigma_m_s is not None:
            ekf.covariance[VELOCITY, VELOCITY] = np.eye(3) * float(velocity_sigma_m_s) ** 2
        ekf.reports, ekf.num_imu_refused = old.reports, old.num_imu_refused
        if isinstance(old, InsEkf):  # what the old state learnt of the panoramas' metadata is kept, as an estimate
            ekf.panorama_history = old.panorama_estimates()
        self.ekf = self._searched(ekf) if search_heading else ekf
        # The IMU at t_s: the last good sample at or before it.
        before = np.flatnonzero(self.good[:self.next_imu] & (self.imu_t[:self.next_imu] <= t_s))
        k = int(before[-1]) if len(before) else max(self.next_imu - 1, 0)
        self.prev_sample = (self.gyro[k], self.accel[k])
        self.last_constraint = -math.inf
        self.num_far_rejections = 0
        self.diverged = ""
        self.last_heading_deg = float(heading_deg) % 360.0
        self.events.append(FilterEvent(t_s, "reinitialized", source))

    def _reinitialize_from_fix(self, i: int, t_s: float) -> None:
        """Restart from GNSS fix i at ``t_s`` (at or after the fix): heading and speed from its course."""
        j = self._course_at(i)
        if j is not None:
            heading, speed = float(self.course.bearing_deg[j]), float(self.course.speed_m_s[j])
            sigma, how = None, "heading and speed from its course"
        else:  # too slow for a course heading: the last healthy heading, and a speed of its order
            jj = int(np.clip(np.searchsorted(self.course.t_s, self.gps.t_s[i]), 0, len(self.course.t_s) - 1))
            near = abs(self.course.t_s[jj] - self.gps.t_s[i]) <= 1.0 if len(self.course.t_s) else False
            heading = self.last_heading_deg
            speed = float(self.course.speed_m_s[jj]) if near else 0.0
            sigma, how = REINIT_VELOCITY_SIGMA_M_S, "the heading of the last healthy state"
        b = math.radians(heading)
        velocity = speed * np.array([math.sin(b), math.cos(b), 0.0])
        position = self.fix_enu[i] + velocity * (t_s - self.gps.t_s[i] + self.gps_latency_s)
        self.reinitialize(t_s, position, heading, speed, f"the GNSS fix at t_s {float(self.gps.t_s[i])!r} ({how})",
                          velocity_sigma_m_s=sigma, search_heading=True)

    @property
    def t_end(self) -> float:
        """The time of the last IMU sample."""
        return float(self.imu_t[-1])

    def _measurements(self, t_s: float) -> None:
        """GNSS, speed and constraint updates with times up to ``t_s`` (the filter is at ``t_s``)."""
        ekf, gps, options = self.ekf, self.gps, self.options
        while self.gps_i < len(gps.t_s) and gps.t_s[self.gps_i] <= t_s:
            i = self.gps_i
            if self.gps_keep[i]:
                # The innovation's horizontal length (the fix carried forward by the latency, as the update does).
                with np.errstate(over="ignore", invalid="ignore"):
                    offset = self.fix_enu[i][:2] + ekf.velocity_m_s[:2] * self.gps_latency_s - ekf.position_m[:2]
                    distance = float(np.hypot(*offset))
                report = ekf.update_gps(self.fix_enu[i], gps.horizontal_accuracy_m[i], self.gps_latency_s)
                if report.accepted:
                    self.num_far_rejections = 0
                elif not distance <= options.divergence_innovation_m:  # NaN counts as far
                    self.num_far_rejections += 1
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
            if not self.good[k]:
                self.num_imu_refused_by_runner += 1
                continue
            if self.imu_t[k] <= self.ekf.t_s:
                continue
            if self.diverged:
                self._wait_for_fix(k)
            else:
                ekf = self.ekf
                gyro_a, accel_a = self.prev_sample
                ekf.predict(self.imu_t[k], gyro_a, self.gyro[k], accel_a, self.accel[k])
                self.prev_sample = (self.gyro[k], self.accel[k])
                self._measurements(ekf.t_s)
                self.check_health()
            if self.record:
                self._record()
        ekf = self.ekf
        if t_s > ekf.t_s and self.next_imu < len(self.imu_t) and not self.diverged:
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
                self.check_health()

    def _wait_for_fix(self, k: int) -> None:
        """Diverged, at IMU sample k: restart from the latest kept GNSS fix since, if any; else only move on."""
        gps, fix = self.gps, None
        while self.gps_i < len(gps.t_s) and gps.t_s[self.gps_i] <= self.imu_t[k]:
            if self.gps_keep[self.gps_i]:
                fix = self.gps_i
            self.gps_i += 1
        if self.speed is not None:  # speed samples of the diverged span are stale by the restart
            self.speed_i = int(np.searchsorted(self.speed.t_s, self.imu_t[k], side="right"))
        if fix is not None:
            self._reinitialize_from_fix(fix, float(self.imu_t[k]))
        else:
            self.ekf.t_s = float(self.imu_t[k])
        self.prev_sample = (self.gyro[k], self.accel[k])

    def fused_track(self) -> FusedTrack:
        """The recorded states (``record=True``) as a :class:`FusedTrack`."""
        t, p, v, h, s = zip(*self.track) if self.track else ((),) * 5
        return FusedTrack(np.array(t), np.array(p).reshape(-1, 3), np.array(v).reshape(-1, 3), np.array(h),
                          np.array(s).reshape(-1, 3), self.ekf.reports, tuple(self.events))


def fuse_imu_gnss(imu: ImuSamples, gps: GpsFixes, frame: LocalFrame, *, course: GnssCourse | None = None,
                  speed: SpeedSamples | None = None, options: InsOptions | None = None,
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


__all__ = ["FilterEvent", "FusedTrack", "InsRunner", "MIN_START_SPEED_M_S", "course_from_fixes", "fuse_imu_gnss"]
