"""The one measurement update of the EKF: chi-square gated, Joseph form.

Every measurement model (:mod:`gsvloc.fusion.measurements`) gives a
:class:`Measurement`: its residual, its Jacobian in the error state and its noise
covariance. :func:`gated_update` tests the residual's normalised innovation
squared (NIS) against a chi-square quantile and, when it passes, applies the
Kalman gain with Joseph's covariance update (symmetrised) and injects the error
into the nominal state. A rejected update is reported, not applied; so is one whose
innovation, innovation covariance, gain or result is not finite. A measurement
may add gates on single directions of its residual (``component_gates``: a
street-view fix along and across the track), each a 1-dof test at the same
probability, and may have Student-t noise (``robust_dof``): an innovation that
passes but fits worse than its dimension is weighed with a larger noise.
Position fixes go through :func:`update_position_fix`, which adds the reset after
repeated rejections.

Convention:
    The error-state layout is :mod:`gsvloc.fusion.state`'s. NIS is
    ``y^T S^-1 y`` with ``S = H P H^T + R``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from gsvloc.fusion.state import DIM, VELOCITY, inject, position_slice


@dataclass(frozen=True)
class Measurement:
    """A linearised measurement: ``y = z - h(x)``, ``H = dh/d(error state)``, noise ``R``.

    Attributes:
        kind: its name in the reports ("gps", "speed", "vo", ...).
        residual: (m,) the innovation ``y``.
        jacobian: (m, N) ``H``, N from DIM to the state's size: columns beyond it are zero
            (the panorama offsets a measurement does not involve).
        noise: (m, m) ``R``.
    """

    kind: str
    residual: np.ndarray
    jacobian: np.ndarray
    noise: np.ndarray
    # Gates on single directions, on top of the joint one: (name, (m,) unit vector u) each, passed when
    # (u.y)^2 / (u^T S u) is within the 1-dof quantile (e.g. a street-view fix along and across the track).
    component_gates: tuple[tuple[str, np.ndarray], ...] = ()
    # The noise the gates test against, when it differs from the noise the gain weighs with: a fix whose
    # errors correlate with earlier fixes' is weighed with an inflated noise, but its innovation is still
    # distributed with its own (None: ``noise``).
    gate_noise: np.ndarray | None = None
    # > 0: the noise is Student-t with this many degrees of freedom, not Gaussian. An innovation that passes
    # the gates with a NIS d^2 above its dimension m is weighed with its noise times (nu + d^2) / (nu + m), the
    # t likelihood's weight (one reweighting step): a fix that fits badly, yet within the gate, pulls less.
    robust_dof: float = 0.0


@dataclass
class UpdateReport:
    """One measurement update: what it was, its Mahalanobis distance squared and whether it was applied."""

    t_s: float
    kind: str
    nis: float
    accepted: bool
    reset: bool = False  # applied after max_rejections rejections in a row, with the covariance inflated
    dof: int = 0  # the measurement's dimension (the NIS's chi-square degrees of freedom)
    reason: str = ""  # why it was rejected ("" when accepted)


@functools.lru_cache(maxsize=None)
def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile of the gate, once per (probability, dof)."""
    if probability >= 1.0:
        return math.inf
    # Wilson-Hilferty approximation, accurate to ~1% for these tails.
    z = NormalDist().inv_cdf(probability)
    return dof * (1.0 - 2.0 / (9.0 * dof) + z * math.sqrt(2.0 / (9.0 * dof))) ** 3


def gated_update(ekf, measurement: Measurement) -> UpdateReport:
    """Gate ``measurement`` on its NIS (``ekf.options.gate_probability``) and, if it passes, apply it to ``ekf``.

    The report is appended to ``ekf.reports`` and returned; a singular innovation
    covariance or a NIS beyond the gate leaves the filter as it was.
    """
    kind, y, h, r = measurement.kind, measurement.residual, measurement.jacobian, measurement.noise
    dof = len(y)
    size = ekf.covariance.shape[0]
    if h.shape[1] < size:  # no panorama offsets in this model
        h = np.hstack([h, np.zeros((dof, size - h.shape[1]))])

    def refused(nis: float, reason: str) -> UpdateReport:
        report = UpdateReport(ekf.t_s, kind, nis, False, dof=dof, reason=reason)
        ekf.reports.append(report)
        return report

    gate_r = r if measurement.gate_noise is None else measurement.gate_noise
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged state is refused below, not warned about
        hph = h @ ekf.covariance @ h.T
        s, s_gate = hph + r, hph + gate_r
        s, s_gate = 0.5 * (s + s.T), 0.5 * (s_gate + s_gate.T)
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(s_gate)) and np.all(np.isfinite(y))):
        # A non-finite innovation or innovation covariance: nothing to gate on (the state is diverged).
        return refused(math.inf, "not finite")
    try:
        s_inv = np.linalg.inv(s)
        nis = float(y @ np.linalg.solve(s_gate, y))
    except np.linalg.LinAlgError:
        return refused(math.inf, "singular innovation covariance")
    probability = ekf.options.gate_probability
    gate = chi2_quantile(probability, dof)
    if not math.isfinite(nis) or nis > gate:
        return refused(nis, f"gate: nis {nis:.3g} > {gate:.3g}")
    for name, u in measurement.component_gates:
        with np.errstate(over="ignore", invalid="ignore"):
            nis_u = float((u @ y) ** 2 / (u @ s_gate @ u))
        if not nis_u <= chi2_quantile(probability, 1):
            return refused(nis, f"{name} gate: nis {nis_u:.3g} > {chi2_quantile(probability, 1):.3g}")
    if measurement.robust_dof > 0 and nis > dof:
        nu = float(measurement.robust_dof)
        r = r * ((nu + nis) / (nu + dof))
        with np.errstate(over="ignore", invalid="ignore"):
            s = hph + r
            s = 0.5 * (s + s.T)
        try:
            s_inv = np.linalg.inv(s)
        except np.linalg.LinAlgError:
            return refused(math.inf, "singular innovation covariance")
    with np.errstate(over="ignore", invalid="ignore"):
        k = ekf.covariance @ h.T @ s_inv
        dx = k @ y
        i_kh = np.eye(size) - k @ h
        covariance = i_kh @ ekf.covariance @ i_kh.T + k @ r @ k.T  # Joseph form
    if not (np.all(np.isfinite(dx)) and np.all(np.isfinite(covariance))):
        return refused(math.inf, "not finite")
    if ekf.smoother is not None:
        ekf.smoother.updating(ekf)
    ekf.covariance = 0.5 * (covariance + covariance.T)
    inject(ekf, dx)
    report = UpdateReport(ekf.t_s, kind, nis, True, dof=dof)
    ekf.reports.append(report)
    return report


def update_position_fix(ekf, measurement: Measurement) -> UpdateReport:
    """A position fix through :func:`gated_update`, with the reset after ``max_rejections`` rejections.

    When ``ekf.options.max_rejections`` fixes of this kind were rejected with no
    position fix of any kind accepted since, the fixes keep disagreeing with the
    state and the state is what is wrong: the position covariance is inflated by
    this fix's innovation and noise, the velocity covariance by a quarter of its
    squared length plus 1 m^2/s^2, and the fix is then gated as usual.
    """
    kind, y, c = measurement.kind, measurement.residual, measurement.noise
    limit = ekf.options.max_rejections
    if limit and ekf.rejections_in_a_row.get(kind, 0) >= limit:
        # Make room for this fix (and the velocity that led astray), then update as usual.
        pos = position_slice(len(y))
        inflation = np.zeros((DIM, DIM))
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged state: the health check says so
            inflation[pos, pos] = np.outer(y, y) + c
            inflation[VELOCITY, VELOCITY] = np.eye(3) * (float(y @ y) / 4.0 + 1.0)
        if ekf.smoother is not None:  # to the smoother, an inflation is process noise
            ekf.smoother.predicting(ekf)
            ekf.smoother.inflated(inflation)
        with np.errstate(over="ignore", invalid="ignore"):
            ekf.covariance[:DIM, :DIM] += inflation
        report = gated_update(ekf, measurement)
        report.reset = True
    else:
        report = gated_update(ekf, measurement)
    if report.accepted:
        # Any accepted position fix says the state is fine: earlier rejections were the fixes' fault.
        ekf.rejections_in_a_row.clear()
    else:
        ekf.rejections_in_a_row[kind] = ekf.rejections_in_a_row.get(kind, 0) + 1
    return report


__all__ = ["Measurement", "UpdateReport", "chi2_quantile", "gated_update", "update_position_fix"]
