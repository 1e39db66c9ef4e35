"""Fixed-interval smoothing of the error-state EKF: Rauch-Tung-Striebel over the filter's recorded epochs.

A forward filter's state at time t uses the measurements up to t. After a
recorded drive, every state can use all of them: the fixes after t tell where
the vehicle was at t, through the motion the IMU and VO measured in between,
and the panorama offsets estimated later tell how far off the fixes at t were.
:class:`RtsSmoother` records what the filter did and runs the backward pass.

An *epoch* is the filter's state after a group of updates. Between two epochs
the filter only predicts: IMU steps (transition ``phi``), panorama offsets
added (rows of zeros, their prior in the process noise) or marginalised out
(rows dropped), and the covariance inflated by a reset. Together they are one
linear map ``F`` from the earlier epoch's error state to the later one's, and
the covariance just before the later epoch's first update is its prediction
``P_p``. The backward pass, for k = N-1 ... 0, is::

    C_k   = P_f(k) F^T P_p(k+1)^-1
    ds(k) = C_k (ds(k+1) + x_f(k+1) - x_p(k+1))
    P_s(k) = P_f(k) + C_k (P_s(k+1) - P_p(k+1)) C_k^T

with ``ds`` the smoothed correction of the filtered nominal state, in error-state
coordinates (:mod:`gsvloc.fusion.state`), and ``x_f - x_p`` what the epoch's
updates moved its nominal by (the attitude as ``log(R_f R_p^T)``).

The recorder keeps one covariance per epoch, O(N n^2) memory: an epoch per
frame and per IMU-rate constraint update, n = 16 + 2 panorama offsets each
(at most ``InsOptions.max_panorama_states``): 46 KB at 30 offsets. The
prediction's ``F`` is kept as the INS block's transition and noise and where
each panorama entry comes from, and ``P_p = F P_f F^T + Q`` is recomputed.
One filter, one smoother: a restart (:meth:`gsvloc.fusion.InsRunner.reinitialize`)
starts a new filter, and the heading search's bank
(:mod:`gsvloc.fusion.heading_search`) is not recorded.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from gsvloc.fusion.state import (ACCEL_BIAS, ATTITUDE, DIM, GYRO_BIAS, POSITION, VELOCITY, VO_SCALE, inject,
                                 position_covariance)
from gsvloc.geometry import log_so3


@dataclass
class NominalState:
    """A filter's nominal state at one instant (arrays copied; :func:`gsvloc.fusion.state.inject` applies to it)."""

    t_s: float
    rotation: np.ndarray  # (3, 3) enu_from_body
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    panorama_offsets_m: np.ndarray  # (P, 2)
    vo_scale: float

    @classmethod
    def of(cls, ekf) -> NominalState:
        return cls(float(ekf.t_s), ekf.rotation.copy(), ekf.position_m.copy(), ekf.velocity_m_s.copy(),
                   ekf.gyro_bias_rad_s.copy(), ekf.accel_bias_m_s2.copy(), ekf.panorama_offsets_m.copy(),
                   float(ekf.vo_scale))

    def minus(self, other: NominalState) -> np.ndarray:
        """The error-state vector that takes ``other`` to this state (the same layout): ``self - other``."""
        d = np.zeros(DIM + self.panorama_offsets_m.size)
        d[ATTITUDE] = log_so3(self.rotation @ other.rotation.T)
        d[POSITION] = self.position_m - other.position_m
        d[VELOCITY] = self.velocity_m_s - other.velocity_m_s
        d[GYRO_BIAS] = self.gyro_bias_rad_s - other.gyro_bias_rad_s
        d[ACCEL_BIAS] = self.accel_bias_m_s2 - other.accel_bias_m_s2
        d[VO_SCALE] = self.vo_scale - other.vo_scale
        d[DIM:] = (self.panorama_offsets_m - other.panorama_offsets_m).ravel()
        return d

    def plus(self, dx: np.ndarray) -> NominalState:
        """This state corrected by the error-state vector ``dx`` (:func:`gsvloc.fusion.state.inject`)."""
        out = dataclasses.replace(self)
        inject(out, dx)
        return out


@dataclass(frozen=True)
class _Transition:
    """The prediction from one epoch to the next, in a compact form of ``F`` and the process noise.

    The INS block goes through ``phi`` with the noise ``q``; each panorama entry after it is
    an entry of the epoch before (``source``, its index after DIM) or a new one (-1), with
    the prior variance ``new_variance`` (0 for kept entries).
    """

    phi: np.ndarray  # (DIM, DIM)
    q: np.ndarray  # (DIM, DIM)
    source: np.ndarray  # (n - DIM,) int
    new_variance: np.ndarray  # (n - DIM,)

    def apply(self, matrix: np.ndarray) -> np.ndarray:
        """``F @ matrix`` for a matrix with the earlier epoch's rows."""
        out = np.zeros((DIM + len(self.source), matrix.shape[1]))
        out[:DIM] = self.phi @ matrix[:DIM]
        kept = self.source >= 0
        out[DIM:][kept] = matrix[DIM + self.source[kept]]
        return out

    def predicted_covariance(self, covariance: np.ndarray) -> np.ndarray:
        """``F P F^T + Q`` of the earlier epoch's covariance ``P``."""
        p_p = self.apply(self.apply(covariance).T)  # F (F P)^T = F P F^T, P symmetric
        p_p[:DIM, :DIM] += self.q
        p_p[DIM:, DIM:] += np.diag(self.new_variance)
        return 0.5 * (p_p + p_p.T)


@dataclass(frozen=True)
class _Epoch:
    filtered: NominalState
    covariance: np.ndarray  # P_f, (n, n)
    panorama_ids: tuple[str, ...]
    # From the epoch before (None for the first): the prediction, and the nominal state it predicted.
    transition: _Transition | None = None
    predicted: NominalState | None = None


@dataclass(frozen=True)
class SmoothedState:
    """One epoch of the smoothed trajectory.

    Attributes:
        state: the smoothed nominal state (:class:`NominalState`).
        covariance: (n, n) its error-state covariance (:mod:`gsvloc.fusion.state`'s layout).
        panorama_ids: the panorama offsets the state holds, in the covariance's order.
    """

    state: NominalState
    covariance: np.ndarray
    panorama_ids: tuple[str, ...]

    @property
    def position_covariance(self) -> np.ndarray:
        """The (3, 3) ENU position block."""
        return position_covariance(self.covariance)


class RtsSmoother:
    """Records one :class:`gsvloc.fusion.InsEkf`'s epochs; :meth:`smooth` runs the backward pass.

    Attach it to a filter (:meth:`attach`); the filter then reports every
    prediction, structural change and accepted update to it. :meth:`mark` closes
    the current epoch and returns its index, e.g. once per camera frame after the
    frame's updates; :meth:`smooth` returns the smoothed state of every epoch.

    Per epoch it keeps the filtered covariance, the nominal states and the
    prediction's INS transition and noise (16 x 16 each): the predicted covariance
    is recomputed from them in the backward pass.
    """

    def __init__(self) -> None:
        self.epochs: list[_Epoch] = []
        # While the filter predicts after an epoch: the INS transition and noise so far, and where each
        # panorama entry comes from (-1: new) with its prior variance.
        self._phi: np.ndarray | None = None
        self._q = np.zeros((DIM, DIM))
        self._source = np.zeros(0, int)
        self._new_variance = np.zeros(0)
        self._predicted: NominalState | None = None  # the nominal state before the first update since

    def attach(self, ekf) -> RtsSmoother:
        """Start recording ``ekf`` from its current state (epoch 0); returns self."""
        if self.epochs:
            raise ValueError("RtsSmoother.attach: this smoother already records a filter")
        self.epochs.append(_Epoch(NominalState.of(ekf), ekf.covariance.copy(), tuple(ekf.panorama_ids)))
        ekf.smoother = self
        return self

    # ------------------------------------------------------------------ what the filter reports

    def predicting(self, ekf) -> None:
        """The filter is about to predict or change its layout: an epoch that had updates closes first."""
        if self._predicted is not None:
            self._close(ekf)
        self._open(ekf)

    def _open(self, ekf) -> None:
        if self._phi is None:
            self._phi, self._q = np.eye(DIM), np.zeros((DIM, DIM))
            self._source = np.arange(ekf.covariance.shape[0] - DIM)
            self._new_variance = np.zeros(len(self._source))

    def step(self, phi: np.ndarray, q: np.ndarray) -> None:
        """One IMU step: the INS transition ``phi`` and process noise ``q`` (DIM, DIM); offsets are constants."""
        assert self._phi is not None
        self._phi = phi @ self._phi
        self._q = phi @ self._q @ phi.T + q

    def inflated(self, ins_noise: np.ndarray) -> None:
        """The INS block's covariance grew by ``ins_noise`` (DIM, DIM): a reset's inflation."""
        assert self._phi is not None
        self._q = self._q + ins_noise

    def grown(self, count: int, variance: float) -> None:
        """``count`` independent entries appended (new panorama offsets), each of prior ``variance``."""
        assert self._phi is not None
        self._source = np.concatenate([self._source, np.full(count, -1)])
        self._new_variance = np.concatenate([self._new_variance, np.full(count, float(variance))])

    def selected(self, rows: np.ndarray) -> None:
        """Only these error-state entries are kept (the INS block and some panorama offsets)."""
        assert self._phi is not None
        rows = np.asarray(rows)
        if not np.array_equal(rows[:DIM], np.arange(DIM)):
            raise ValueError("RtsSmoother.selected: the INS block is always kept")
        self._source, self._new_variance = self._source[rows[DIM:] - DIM], self._new_variance[rows[DIM:] - DIM]

    def updating(self, ekf) -> None:
        """An accepted update is about to be applied: the first since the epoch began records the prediction."""
        self._open(ekf)
        if self._predicted is None:
            self._predicted = NominalState.of(ekf)

    def mark(self, ekf) -> int:
        """Close the current epoch at the filter's state now; returns its index into :meth:`smooth`'s list."""
        self._close(ekf)
        return len(self.epochs) - 1

    def _close(self, ekf) -> None:
        if self._phi is None:  # nothing happened since the last epoch
            return
        predicted = self._predicted if self._predicted is not None else NominalState.of(ekf)
        transition = _Transition(self._phi, self._q, self._source, self._new_variance)
        self.epochs.append(_Epoch(NominalState.of(ekf), ekf.covariance.copy(), tuple(ekf.panorama_ids),
                                  transition, predicted))
        self._phi, self._predicted = None, None

    # ------------------------------------------------------------------ the backward pass

    def smooth(self, last: int | None = None) -> list[SmoothedState]:
        """The smoothed state of epochs 0 .. ``last`` (default: every closed epoch), given the measurements up to it.

        An epoch whose covariances are not finite (a filter that diverged) ends the
        interval before it.
        """
        epochs = self.epochs if last is None else self.epochs[:last + 1]
        for k, e in enumerate(epochs):
            t = e.transition
            matrices = [e.covariance] + ([t.phi, t.q] if t is not None else [])
            if not all(np.all(np.isfinite(m)) for m in matrices):
                epochs = epochs[:k]
                break
        if not epochs:
            return []
        end = epochs[-1]
        out = [SmoothedState(end.filtered, end.covariance, end.panorama_ids)]
        correction = np.zeros(end.covariance.shape[0])
        p_s = end.covariance
        for k in range(len(epochs) - 2, -1, -1):
            e, after = epochs[k], epochs[k + 1]
            assert after.transition is not None and after.predicted is not None
            p_p = after.transition.predicted_covariance(e.covariance)
            cross = after.transition.apply(e.covariance)  # F P_f(k): cov(x(k+1), x(k)) before the updates
            gain = _solve(p_p, cross).T  # C_k
            correction = gain @ (correction + after.filtered.minus(after.predicted))
            p_s = e.covariance + gain @ (p_s - p_p) @ gain.T
            p_s = 0.5 * (p_s + p_s.T)
            out.append(SmoothedState(e.filtered.plus(correction), p_s, e.panorama_ids))
        out.reverse()
        return out


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for a symmetric positive (semi-)definite ``a``; least squares where it is singular."""
    try:
        x = np.linalg.solve(a, b)
        if np.all(np.isfinite(x)):
            return x
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(a, b, rcond=None)[0]


def finite_state(s: SmoothedState) -> bool:
    """Whether a smoothed state's position and covariance are finite."""
    return bool(np.all(np.isfinite(s.state.position_m)) and np.all(np.isfinite(s.covariance))
                and math.isfinite(float(s.covariance[0, 0])))


__all__ = ["NominalState", "RtsSmoother", "SmoothedState", "finite_state"]
