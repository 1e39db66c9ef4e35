"""A heading search at the filter's start: a bank of error-state filters, one per heading hypothesis.

An EKF started with a heading error of 10 deg or more is outside its linear range:
its corrections overshoot and its covariance claims more than it knows (the
Monte Carlo NEES of the 15 strapdown states is then about 19 for 15 degrees of freedom).
:class:`HeadingSearch` instead starts a bank of :class:`~gsvloc.fusion.InsEkf`
hypotheses at heading offsets over ``+-heading_search_span_sigmas`` start sigmas,
each with a heading sigma small enough to be linear. Every hypothesis is
predicted with the same IMU samples and updated with the same measurements, and
adds up the Gaussian log-likelihood of their innovations,
``-0.5 * (y^T S^-1 y + log det(2 pi S))``. Once the best hypothesis holds
``heading_search_weight`` of the (normalised) weight, or after
``heading_search_max_s``, the bank collapses to it.

While the bank is live, its state is the best hypothesis' and its covariance is
the bank's about that state, ``sum_i w_i (P_i + d_i d_i^T)`` with ``d_i`` the
error state from the best hypothesis to hypothesis i: the heading is as
uncertain as the hypotheses still alive say. With ``heading_search_inflate`` the
collapsed filter keeps that covariance (the spread of the hypotheses left);
else the kept hypothesis' own.

Convention:
    Headings clockwise from north, degrees; the error state and its layout are
    :mod:`gsvloc.fusion.state`'s (``R_true = Exp(dtheta) R_est``). A heading offset
    ``o`` turns the body about ENU up: ``R_i = Exp((0, 0, -o)) R``. Weights are
    probabilities summing to 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from gsvloc.fusion.ekf import InsEkf
from gsvloc.fusion.health import plausible_imu_sample
from gsvloc.fusion.options import HEADING_SEARCH_SIGMA_FRACTION, InsOptions
from gsvloc.fusion.state import (ACCEL_BIAS, ATTITUDE, ATTITUDE_UP, DIM, GYRO_BIAS, POSITION, VELOCITY, VO_SCALE,
                                 heading_sigma_deg, scale_decay)
from gsvloc.fusion.propagation import GRAVITY_M_S2, process_noise
from gsvloc.fusion.update import Measurement, UpdateReport
from gsvloc.geometry import exp_so3, heading_deg_of, log_so3, nearest_rotation, skew


def heading_offsets_deg(sigma_deg: float, options: InsOptions) -> tuple[np.ndarray, float]:
    """The heading offsets of a search about a start with heading sigma ``sigma_deg``, and each one's sigma.

    The offsets are evenly spaced over ``+-heading_search_span_sigmas * sigma_deg`` (the
    whole circle at most), at most ``heading_search_spacing_deg`` apart; each
    hypothesis' heading sigma is ``HEADING_SEARCH_SIGMA_FRACTION`` of the spacing.

    Returns:
        (K,) offsets in degrees, with 0 among them, and the hypotheses' heading sigma in degrees.
    """
    half = min(options.heading_search_span_sigmas * float(sigma_deg), 180.0)
    n = max(1, math.ceil(half / options.heading_search_spacing_deg - 1e-9))
    spacing = half / n
    offsets = spacing * np.arange(-n, n + 1)
    if half >= 180.0:  # the whole circle: +180 is -180
        offsets = offsets[:-1]
    return offsets, HEADING_SEARCH_SIGMA_FRACTION * spacing


def log_likelihood(covariance: np.ndarray, measurement: Measurement) -> float:
    """The Gaussian log-likelihood of a measurement's innovation: ``-0.5 * (y^T S^-1 y + log det(2 pi S))``.

    Args:
        covariance: (DIM, DIM) the error-state covariance the measurement is linearised at.
        measurement: its residual ``y``, Jacobian ``H`` and noise ``R`` (``S = H P H^T + R``; the
            noise its gates test, ``gate_noise``, where it has one: the innovation's own distribution).

    Returns:
        The log-likelihood; -inf for a non-finite or singular innovation.
    """
    y, h = measurement.residual, measurement.jacobian
    with np.errstate(over="ignore", invalid="ignore"):
        noise = measurement.noise if measurement.gate_noise is None else measurement.gate_noise
        s = h @ covariance @ h.T + noise
        s = 0.5 * (s + s.T)
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(y))):
        return -math.inf
    try:
        lower = np.linalg.cholesky(s)
    except np.linalg.LinAlgError:
        return -math.inf
    white = np.linalg.solve(lower, y)
    log_det = 2.0 * float(np.sum(np.log(np.diag(lower))))
    return -0.5 * (float(white @ white) + log_det + len(y) * math.log(2.0 * math.pi))


def state_differences(filters: list[InsEkf], reference: InsEkf) -> np.ndarray:
    """(K, DIM) the error states that take the state of ``reference`` to each filter's.

    Row i is ``d`` with ``R_i = Exp(d[ATTITUDE]) R_ref`` and every other block ``x_i - x_ref``;
    the attitude of a filter whose rotation is not finite is NaN.
    """
    d = np.full((len(filters), DIM), math.nan)
    with np.errstate(over="ignore", invalid="ignore"):
        relative = np.stack([f.rotation for f in filters]) @ reference.rotation.T
    finite = np.all(np.isfinite(relative), axis=(1, 2))
    d[finite, ATTITUDE] = log_so3(relative[finite])
    for block, name in ((POSITION, "position_m"), (VELOCITY, "velocity_m_s"), (GYRO_BIAS, "gyro_bias_rad_s"),
                        (ACCEL_BIAS, "accel_bias_m_s2")):
        d[:, block] = np.stack([getattr(f, name) for f in filters]) - getattr(reference, name)
    d[:, VO_SCALE.start] = np.array([f.vo_scale for f in filters]) - reference.vo_scale
    return d


def _transitions(enu_from_body_mid: np.ndarray, specific_force_enu_m_s2: np.ndarray, dt_s: float) -> np.ndarray:
    """(K, DIM, DIM) :func:`gsvloc.fusion.propagation.transition` of K steps at once."""
    k = len(enu_from_body_mid)
    a = np.zeros((k, DIM, DIM))
    a[:, ATTITUDE, GYRO_BIAS] = -enu_from_body_mid
    a[:, POSITION, VELOCITY] = np.eye(3)
    a[:, VELOCITY, ATTITUDE] = -skew(specific_force_enu_m_s2)
    a[:, VELOCITY, ACCEL_BIAS] = -enu_from_body_mid
    return np.eye(DIM) + a * dt_s + 0.5 * (a @ a) * dt_s * dt_s


def predict_together(filters: list[InsEkf], t_s: float, gyro_a, gyro_b, accel_a, accel_b) -> bool:
    """:func:`gsvloc.fusion.propagation.propagate` of several filters with the same IMU samples, at once.

    The same steps as :meth:`InsEkf.predict`, on the filters' states stacked. Where
    that would refuse a sample or meet a non-finite value (the filters' time differs,
    a sample is implausible, a state or a delta is not finite), each filter is
    predicted on its own instead, as :meth:`InsEkf.predict` does.

    Returns:
        Whether the interval's samples were used (of the first filter, on its own).
    """
    first = filters[0]
    options = first.options
    wa, wb = np.asarray(gyro_a, float), np.asarray(gyro_b, float)
    fa, fb = np.asarray(accel_a, float), np.asarray(accel_b, float)
    dt_total = float(t_s) - first.t_s
    rotation = np.stack([f.rotation for f in filters])
    position = np.stack([f.position_m for f in filters])
    velocity = np.stack([f.velocity_m_s for f in filters])
    gyro_bias = np.stack([f.gyro_bias_rad_s for f in filters])
    accel_bias = np.stack([f.accel_bias_m_s2 for f in filters])
    scale = np.array([f.vo_scale for f in filters])
    alone = not (math.isfinite(dt_total) and dt_total > 0.0 and all(f.t_s == first.t_s for f in filters)
                 and plausible_imu_sample(options, wa, fa) and plausible_imu_sample(options, wb, fb))
    if not alone:
        steps = max(1, math.ceil(dt_total / options.max_dt_s))
        dt = dt_total / steps
        d_theta = 0.5 * (wa + wb) * dt - gyro_bias * dt  # (K, 3), the same at every step
        d_vel = 0.5 * (fa + fb) * dt - accel_bias * dt
        alone = not all(np.all(np.isfinite(v)) for v in (rotation, position, velocity, scale, d_theta, d_vel))
    if alone:
        return [f.predict(t_s, gyro_a, gyro_b, accel_a, accel_b) for f in filters][0]
    covariance = np.stack([f.covariance for f in filters])
    q = np.repeat(process_noise(options, dt)[None], len(filters), axis=0)
    g = np.array([0.0, 0.0, -GRAVITY_M_S2])
    step, half_step = exp_so3(d_theta), exp_so3(0.5 * d_theta)
    for _ in range(steps):
        r_mid = rotation @ half_step
        v1 = velocity + np.einsum("kij,kj->ki", r_mid, d_vel) + g * dt
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged velocity: the health check says so
            decay, q[:, VO_SCALE.start, VO_SCALE.start] = scale_decay(
                options, np.linalg.norm(0.5 * (velocity + v1), axis=1) * dt)
        position = position + 0.5 * (velocity + v1) * dt
        velocity = v1
        scale = decay * scale
        rotation = nearest_rotation(rotation @ step)
        phi = _transitions(r_mid, np.einsum("kij,kj->ki", r_mid, d_vel / dt), dt)
        phi[:, VO_SCALE.start, VO_SCALE.start] = decay
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged covariance: the health check says so
            covariance = phi @ covariance @ np.swapaxes(phi, 1, 2) + q
            covariance = 0.5 * (covariance + np.swapaxes(covariance, 1, 2))
    for i, f in enumerate(filters):
        f.rotation, f.position_m, f.velocity_m_s, f.covariance = rotation[i], position[i], velocity[i], covariance[i]
        f.vo_scale = float(scale[i])
        f.t_s = float(t_s)
    return True


@dataclass
class _Hypothesis(InsEkf):
    """One heading hypothesis: an :class:`InsEkf` that also scores every measurement it takes."""

    offset_deg: float = 0.0
    # (log-likelihood, accepted) of each measurement since the bank last read them
    scores: list[tuple[float, bool]] = field(default_factory=list)

    def update(self, measurement: Measurement, *, position_fix: bool = False) -> UpdateReport:
        score = log_likelihood(self.covariance, measurement)
        report = super().update(measurement, position_fix=position_fix)
        self.scores.append((score, report.accepted))
        return report


def _sigma_deg(variance_rad2: float) -> float:
    """The 1-sigma in degrees of a variance in rad^2 (NaN for a negative or non-finite one)."""
    v = float(variance_rad2)
    return math.degrees(math.sqrt(v)) if 0.0 <= v < math.inf else math.nan


def _copy_filter(ekf: InsEkf, kind: type[InsEkf] = InsEkf, **changes) -> InsEkf:
    """A copy of ``ekf``'s state (arrays and counters copied) as a ``kind``, with ``changes``."""
    values = {}
    for f in fields(InsEkf):
        value = getattr(ekf, f.name)
        if isinstance(value, (np.ndarray, list, dict)):
            value = value.copy()
        values[f.name] = value
    values["smoother"] = None  # a smoother records one filter
    values.update(changes)
    return kind(**values)


def _of_best(name: str) -> property:
    """A read-only attribute of the search that is its best hypothesis' attribute ``name``."""
    return property(lambda self: getattr(self.best, name), doc=f"The best hypothesis' ``{name}``.")


@dataclass(frozen=True)
class HeadingSearchResult:
    """How a heading search ended.

    Attributes:
        t_start_s: when it started; t_s: when it collapsed.
        start_heading_deg: the heading it searched about.
        offset_deg: the kept hypothesis' start offset from ``start_heading_deg``.
        heading_deg: the kept state's heading at the collapse.
        heading_sigma_deg: the collapsed filter's heading 1-sigma.
        weight: the kept hypothesis' weight at the collapse.
        num_hypotheses: how many the search started with; num_left: how many were still alive.
        reason: "weight" (the best holds ``heading_search_weight``), "time limit"
            (``heading_search_max_s``), "diverged" (every hypothesis did) or "collapsed"
            (:meth:`HeadingSearch.collapse` called from outside).
    """

    t_start_s: float
    t_s: float
    start_heading_deg: float
    offset_deg: float
    heading_deg: float
    heading_sigma_deg: float
    weight: float
    num_hypotheses: int
    num_left: int
    reason: str


class HeadingSearch:
    """A bank of :class:`InsEkf` heading hypotheses with the interface of one filter, until it collapses to one.

    It offers what :class:`InsEkf` offers to :class:`gsvloc.fusion.InsRunner` and
    :func:`gsvloc.localize_sequence`: :meth:`predict`, every ``update_*`` method (each
    applied to every hypothesis, each returning the report of the best one),
    :meth:`divergence`, and the state (``t_s``, ``rotation``, ``position_m``,
    ``velocity_m_s``, the biases: the best hypothesis'), its ``covariance`` (the bank's
    about that state, read-only) and ``reports`` (one per update: the best
    hypothesis'). It collapses by itself after an update or a prediction
    (:attr:`result` then says how, and :attr:`filter` is the one filter left, a plain
    :class:`InsEkf` holding the same ``reports`` list); it goes on working as that
    filter after.

    Build with :meth:`start` from a started filter.

    Attributes:
        options: :class:`InsOptions` (the ``heading_search_*`` fields).
        hypotheses: the filters still alive.
        log_weights: (len(hypotheses),) their normalised log-weights.
        reports: every update, accepted or rejected (the best hypothesis' report of each).
        result: None while the search is live, else a :class:`HeadingSearchResult`.
    """

    def __init__(self, hypotheses: list[InsEkf], log_weights: np.ndarray, options: InsOptions,
                 start_heading_deg: float, reports: list[UpdateReport]) -> None:
        if not hypotheses or len(hypotheses) != len(log_weights):
            raise ValueError(f"HeadingSearch: one log-weight per hypothesis, at least one "
                             f"(got {len(hypotheses)} hypotheses and {len(log_weights)} weights)")
        self.options = options
        self.hypotheses = list(hypotheses)
        self.log_weights = np.asarray(log_weights, float) - np.logaddexp.reduce(log_weights)
        self.reports = reports
        self.t_start_s = float(hypotheses[0].t_s)
        self.start_heading_deg = float(start_heading_deg)
        self.num_hypotheses = len(hypotheses)
        self.result: HeadingSearchResult | None = None
        self._best = int(np.argmax(self.log_weights))

    @classmethod
    def start(cls, ekf: InsEkf, options: InsOptions | None = None) -> HeadingSearch:
        """A search about the heading of a started filter, with the heading sigma of its covariance.

        Hypothesis i turns the start's attitude by ``offset_i`` about up
        (:func:`heading_offsets_deg`), keeps its position, velocity and biases, and takes
        the start's covariance with the heading's row and column scaled to its own
        heading sigma ``sigma_h``. Its prior weight is the start's Gaussian over the
        offsets, narrowed by ``sigma_h`` so that the bank's mixture has the start's
        heading variance: ``w_i ~ exp(-0.5 offset_i^2 / (sigma^2 - sigma_h^2))``. Each
        starts with the start's counters and no reports; the bank holds the start's
        ``reports`` list.

        Args:
            ekf: the started filter (left as it is).
            options: :class:`InsOptions`, or None for ``ekf.options``.

        Raises:
            ValueError: the start's heading sigma is not above the hypotheses' (nothing to search).
        """
        options = options or ekf.options
        options.check()
        sigma_deg = heading_sigma_deg(ekf.covariance)
        offsets, sigma_h_deg = heading_offsets_deg(sigma_deg, options)
        if not sigma_deg > sigma_h_deg:
            raise ValueError(f"HeadingSearch.start: the start's heading sigma ({sigma_deg:.3g} deg) must be above the "
                             f"hypotheses' ({sigma_h_deg:.3g} deg, heading_search_spacing_deg)")
        scale = sigma_h_deg / sigma_deg
        hypotheses = []
        for offset in offsets:
            covariance = ekf.covariance.copy()
            covariance[ATTITUDE_UP, :] *= scale
            covariance[:, ATTITUDE_UP] *= scale
            rotation = exp_so3(np.array([0.0, 0.0, -math.radians(offset)])) @ ekf.rotation
            hypotheses.append(_copy_filter(ekf, _Hypothesis, rotation=rotation, covariance=covariance, reports=[],
                                           offset_deg=float(offset)))
        log_weights = -0.5 * offsets ** 2 / (sigma_deg ** 2 - sigma_h_deg ** 2)
        return cls(hypotheses, log_weights, options, heading_deg_of(ekf.rotation), ekf.reports)

    # ------------------------------------------------------------------ the bank

    @property
    def weights(self) -> np.ndarray:
        """(len(hypotheses),) the hypotheses' weights, summing to 1."""
        return np.exp(self.log_weights)

    @property
    def best(self) -> InsEkf:
        """The hypothesis of the largest weight (the one filter left once collapsed)."""
        return self.hypotheses[self._best]

    @property
    def filter(self) -> InsEkf | None:
        """The one filter left once the search has collapsed (a plain :class:`InsEkf`), else None."""
        return self.hypotheses[0] if self.result is not None else None

    def bank_covariance(self) -> np.ndarray:
        """(DIM, DIM) the bank's covariance about the best state: ``sum_i w_i (P_i + d_i d_i^T)``.

        ``d_i`` is the error state from the best hypothesis to hypothesis i
        (:func:`state_differences`).
        """
        best = self.best
        if len(self.hypotheses) == 1:
            return best.covariance.copy()
        w = self.weights
        d = state_differences(self.hypotheses, best)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged hypothesis: the health check says so
            total = np.einsum("k,kij->ij", w, np.stack([h.covariance for h in self.hypotheses])) + (d.T * w) @ d
            return 0.5 * (total + total.T)

    def _heading_variance(self) -> float:
        """The bank's heading variance about the best state (rad^2): the up entry of :meth:`bank_covariance`."""
        d = state_differences(self.hypotheses, self.best)[:, ATTITUDE_UP]
        own = np.array([h.covariance[ATTITUDE_UP, ATTITUDE_UP] for h in self.hypotheses])
        with np.errstate(over="ignore", invalid="ignore"):
            return float(self.weights @ (own + d * d))

    def collapse(self, reason: str = "collapsed") -> InsEkf:
        """Keep only the best hypothesis (with the bank's covariance with ``heading_search_inflate``); its filter.

        After a divergence of every hypothesis (``reason`` "diverged") the best keeps its own covariance.

        Returns:
            The one filter left, a plain :class:`InsEkf` with this bank's ``reports``
            (also :attr:`filter`). Once collapsed, calling this again returns it.
        """
        if self.result is not None:
            return self.hypotheses[0]
        best = self.best
        inflate = self.options.heading_search_inflate and reason != "diverged"
        covariance = self.bank_covariance() if inflate else best.covariance.copy()
        kept = _copy_filter(best, InsEkf, covariance=covariance, reports=self.reports)
        self.result = HeadingSearchResult(
            self.t_start_s, float(best.t_s), self.start_heading_deg, float(getattr(best, "offset_deg", 0.0)),
            heading_deg_of(best.rotation), _sigma_deg(covariance[ATTITUDE_UP, ATTITUDE_UP]),
            float(self.weights[self._best]), self.num_hypotheses, len(self.hypotheses), reason)
        self.hypotheses, self.log_weights, self._best = [kept], np.zeros(1), 0
        return kept

    def _settle(self) -> None:
        """Drop hypotheses of negligible weight; collapse once the search is over."""
        if self.result is not None:
            return
        keep = self.log_weights >= math.log(self.options.heading_search_prune_weight)
        keep[self._best] = True
        if not keep.all():
            self.hypotheses = [h for h, k in zip(self.hypotheses, keep) if k]
            self.log_weights = self.log_weights[keep] - np.logaddexp.reduce(self.log_weights[keep])
            self._best = int(np.argmax(self.log_weights))
        options = self.options
        if self.log_weights[self._best] >= math.log(options.heading_search_weight):
            self.collapse("weight")
        elif options.heading_search_spread_ratio > 1.0 and \
                self._heading_variance() <= options.heading_search_spread_ratio ** 2 * \
                self.best.covariance[ATTITUDE_UP, ATTITUDE_UP]:
            self.collapse("agreement")
        elif self.best.t_s - self.t_start_s >= self.options.heading_search_max_s:
            self.collapse("time limit")

    def _each(self, method: str, *args, **kwargs):
        """Apply ``method`` to every hypothesis and reweight them by the measurements' log-likelihoods.

        A measurement every hypothesis rejects (an outlier to all of them) leaves the
        weights as they were. Returns the best hypothesis' result; its reports are
        appended to :attr:`reports`, the others' dropped.
        """
        if self.result is not None:
            return getattr(self.hypotheses[0], method)(*args, **kwargs)
        best = self._best
        results, scores = [], np.zeros(len(self.hypotheses))
        accepted = False
        for i, h in enumerate(self.hypotheses):
            assert isinstance(h, _Hypothesis)  # until the collapse
            results.append(getattr(h, method)(*args, **kwargs))
            for score, ok in h.scores:
                scores[i] += score
                accepted |= ok
            h.scores.clear()
        self.reports.extend(self.hypotheses[best].reports)
        for h in self.hypotheses:
            h.reports.clear()
        scores[~np.isfinite(scores)] = -math.inf
        if accepted and np.any(np.isfinite(scores)):
            log_weights = self.log_weights + scores
            self.log_weights = log_weights - np.logaddexp.reduce(log_weights)
            self._best = int(np.argmax(self.log_weights))
        self._settle()
        return results[best]

    # ------------------------------------------------------------------ InsEkf's interface

    @property
    def t_s(self) -> float:
        return self.best.t_s

    @t_s.setter
    def t_s(self, t_s: float) -> None:
        """Move every hypothesis to ``t_s`` without predicting (as a diverged filter is moved on)."""
        for h in self.hypotheses:
            h.t_s = float(t_s)

    rotation = _of_best("rotation")
    position_m = _of_best("position_m")
    velocity_m_s = _of_best("velocity_m_s")
    gyro_bias_rad_s = _of_best("gyro_bias_rad_s")
    accel_bias_m_s2 = _of_best("accel_bias_m_s2")
    vo_scale = _of_best("vo_scale")

    @property
    def covariance(self) -> np.ndarray:
        """(DIM, DIM) the bank's covariance about the best state (:meth:`bank_covariance`), read-only."""
        if self.result is not None:
            return self.hypotheses[0].covariance
        covariance = self.bank_covariance()
        covariance.setflags(write=False)
        return covariance

    @property
    def quat_wxyz(self) -> np.ndarray:
        return self.best.quat_wxyz

    def paper_state(self) -> np.ndarray:
        return self.best.paper_state()

    @property
    def rejections_in_a_row(self) -> dict[str, int]:
        return self.best.rejections_in_a_row

    @property
    def num_imu_refused(self) -> int:
        return self.best.num_imu_refused

    def predict(self, t_s: float, gyro_a, gyro_b, accel_a, accel_b) -> bool:
        """:meth:`InsEkf.predict` for every hypothesis (the same samples, :func:`predict_together`)."""
        if self.result is not None:
            return self.hypotheses[0].predict(t_s, gyro_a, gyro_b, accel_a, accel_b)
        used = predict_together(self.hypotheses, t_s, gyro_a, gyro_b, accel_a, accel_b)
        if self.best.t_s - self.t_start_s >= self.options.heading_search_max_s:
            self.collapse("time limit")
        return used

    def divergence(self) -> str:
        """Why every hypothesis has diverged (the best one's reason), or ""; drops those that have.

        Hypotheses that diverged (:func:`gsvloc.fusion.health.divergence`) leave the
        bank while others are healthy; once none is, the bank collapses to the best
        one ("diverged") and its reason is returned.
        """
        if self.result is not None:
            return self.hypotheses[0].divergence()
        reasons = [h.divergence() for h in self.hypotheses]
        healthy = np.array([not r for r in reasons])
        if not healthy.any():
            reason = reasons[self._best]
            self.collapse("diverged")
            return reason
        if not healthy.all():
            self.hypotheses = [h for h, ok in zip(self.hypotheses, healthy) if ok]
            self.log_weights = self.log_weights[healthy] - np.logaddexp.reduce(self.log_weights[healthy])
            self._best = int(np.argmax(self.log_weights))
            self._settle()
        return ""

    def update_position(self, position_m, covariance_m2, kind: str = "gps") -> UpdateReport:
        """:meth:`InsEkf.update_position` for every hypothesis."""
        return self._each("update_position", position_m, covariance_m2, kind)

    def update_gps(self, position_m, horizontal_accuracy_m: float, latency_s: float = 0.0) -> UpdateReport:
        """:meth:`InsEkf.update_gps` for every hypothesis."""
        return self._each("update_gps", position_m, horizontal_accuracy_m, latency_s)

    def update_heading(self, heading_deg: float, sigma_deg: float, kind: str = "heading") -> UpdateReport:
        """:meth:`InsEkf.update_heading` for every hypothesis."""
        return self._each("update_heading", heading_deg, sigma_deg, kind)

    def update_body_velocity(self, velocity_body_m_s, sigma_m_s, kind: str) -> UpdateReport:
        """:meth:`InsEkf.update_body_velocity` for every hypothesis."""
        return self._each("update_body_velocity", velocity_body_m_s, sigma_m_s, kind)

    def update_speed(self, speed_m_s: float) -> UpdateReport:
        """:meth:`InsEkf.update_speed` for every hypothesis."""
        return self._each("update_speed", speed_m_s)

    def update_nonholonomic(self) -> UpdateReport:
        """:meth:`InsEkf.update_nonholonomic` for every hypothesis."""
        return self._each("update_nonholonomic")

    def update_zero_velocity(self, sigma_m_s: float) -> UpdateReport:
        """:meth:`InsEkf.update_zero_velocity` for every hypothesis."""
        return self._each("update_zero_velocity", sigma_m_s)

    def update_vo_velocity(self, velocity_device_m_s, sigma_m_s: float, sigma_fraction: float) -> UpdateReport:
        """:meth:`InsEkf.update_vo_velocity` for every hypothesis."""
        return self._each("update_vo_velocity", velocity_device_m_s, sigma_m_s, sigma_fraction)

    def update_streetview(self, *args, **kwargs) -> UpdateReport:
        """:meth:`InsEkf.update_streetview` (the same arguments) for every hypothesis.

        While the search is live, the bank's filters hold no panorama offsets (their
        covariances are propagated together): its fixes are taken as independent.
        """
        if self.result is None:
            kwargs.pop("panoramas", None)
        return self._each("update_streetview", *args, **kwargs)


__all__ = ["HeadingSearch", "HeadingSearchResult", "heading_offsets_deg", "log_likelihood", "predict_together",
           "state_differences"]
