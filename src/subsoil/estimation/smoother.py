"""The tine's depth after the fact: a fixed-lag smoother on the estimator's own model.

While it works, the controller can only know the tine's depth from the readings so far (the Kalman
filter, :mod:`subsoil.estimation.kalman`). A map is made after the pass, when the readings of the next
seconds are known too: the frame's pitch and heave and the hitch's position a moment later say more of
where the tine was, and the wheel's correlated error (its states in the model) is seen from both sides.
This module gives, per control sample ``k``, the depth conditioned on the readings up to ``k + L``
(the lag ``L``), and its variance.

Derivation. Write the filter's state error ``e_k = X_k - X^_k`` (covariance ``P_k``) and the tine's depth
``d_k = r X_k`` (``r`` the model's ``depth_row``). Carry, for each past sample ``k - j``, ``j = 1 .. L``,
its depth's estimate ``m_j``, the variance ``v_j`` of its error ``eps_j = d_(k-j) - m_j`` and the
cross-covariance with the present state error ``s_j = E[e_k eps_j]`` (an ``n``-vector). This is the
Kalman filter of the state augmented with the delayed depths ``d_(k-1) .. d_(k-L)``, which have no
process noise (Anderson & Moore [2]_, section 7.3); only the rows and columns of the augmentation are
new, because the augmented states do not move the present state's estimate. Per scalar measurement row
``y = c X + offset + noise`` (variance ``R``), with the filter's ``P c``, ``S = c P c + R`` and innovation
``nu`` (the filter's own numbers, told by it)::

    q_j = c s_j,   m_j += (q_j / S) nu,   v_j -= q_j^2 / S,   s_j -= (q_j / S) P c

and per prediction ``X_(k+1) = A X_k + B u + G w``, before which the newest depth joins the line::

    (m, v, s) of d_k = (r X^_k, r P_k r, P_k r),   then every s_j -> A s_j

(``w`` is independent of every past error, so the cross-covariances only move through ``A``). The
entry that reaches lag ``L`` leaves the line: its ``m`` is the depth at ``k - L`` given the readings to
``k``. At the end of a record the entries still in the line leave with what they have (the last samples
get shorter lags, the very last none). With ``L`` at least the record's length this is the fixed-interval
smoother, equal to the Rauch-Tung-Striebel recursion [1]_ ``x^s_k = x^_k + J_k (x^s_(k+1) - x^-_(k+1))``,
``J_k = P_k A' (P^-_(k+1))^-1`` (the tests hold it so against the Gaussian conditioning on the whole
record), without storing ``P`` per sample; the cost per row is ``O(L n)`` beside the filter's ``O(n^2)``.
Every smoothed variance is at most the filtered one, since each update only removes ``q_j^2 / S``.

What the filter approximates, the smoother inherits: the hitch's clip at its end stops is not in the
covariances, and a gated row moves the variance if any field of the batch used it (the estimates move
only for the fields that used it). The mean offset the filter starts with (the wheel's sinkage, the
pitch bias at the start) is not a thing more readings remove: a map still takes it out with spade checks.

References
----------
.. [1] H. E. Rauch, F. Tung and C. T. Striebel, "Maximum likelihood estimates of linear dynamic
       systems", AIAA Journal 3(8), 1445-1450, 1965.
.. [2] B. D. O. Anderson and J. B. Moore, *Optimal Filtering*, Prentice-Hall, 1979, chapter 7
       (fixed-lag smoothing by state augmentation, section 7.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np
from scipy import sparse

from ..errors import DataError
from .kalman import TineEstimator
from .model import TineModel

__all__ = ["FixedLagSmoother", "Smoothed", "smooth", "lag_samples"]


def lag_samples(lag_s: float, dt_s: float) -> int:
    """The lag in samples of ``dt_s`` (s) nearest ``lag_s`` (s); 0 is the filter itself."""
    if not (math.isfinite(lag_s) and lag_s >= 0):
        raise DataError(f"the smoother's lag must be >= 0 s, got {lag_s!r}")
    return int(round(lag_s / dt_s))


@dataclass(frozen=True)
class Smoothed:
    """Per sample (in the order the filter ran them): the smoothed tine depth ``depth_m`` (batch,
    samples) and its variance ``variance_m2`` (samples,), beside the filter's ``filtered_m`` and
    ``filtered_variance_m2``; ``lag`` in samples."""

    depth_m: np.ndarray
    variance_m2: np.ndarray
    filtered_m: np.ndarray
    filtered_variance_m2: np.ndarray
    lag: int


class FixedLagSmoother:
    """The fixed-lag smoother of ``estimator``'s tine depth at ``lag`` samples (module docstring).

    Attaches itself to the filter (``estimator.smoother``), which then tells it each update and
    prediction; :meth:`result` gives every sample's depth so far, each with the lag it has reached."""

    def __init__(self, estimator: TineEstimator, lag: int):
        if int(lag) != lag or lag < 0:
            raise DataError(f"the smoother's lag must be a whole number of samples >= 0, got {lag!r}")
        self.estimator, self.lag = estimator, int(lag)
        self._r = estimator.model.depth_row
        self._a = sparse.csr_matrix(estimator.model.A)  # a delay line but the machine's rows, as the filter's
        n, b = estimator.model.n, estimator.batch
        self._s = np.zeros((0, n))  # s_j, newest first
        self._m = np.zeros((b, 0))  # m_j
        self._v = np.zeros(0)  # v_j
        self._done_m: list[np.ndarray] = []
        self._done_v: list[float] = []
        self._filtered_m: list[np.ndarray] = []
        self._filtered_v: list[float] = []
        self._open = False  # an update of a sample not yet predicted from
        estimator.smoother = self

    def row_update(self, row, pc: np.ndarray, s: float, nu: np.ndarray, use: np.ndarray) -> None:
        """One scalar row of the filter's update (its ``P c``, ``S``, innovations and the fields using them)."""
        self._open = True
        if not self._v.size or not use.any():
            return
        q = self._s @ row.c
        g = q / s
        self._m += np.where(use, nu, 0.0)[:, None] * g[None, :]
        if not use.all():  # as the filter: the covariances only take a reading every field used
            return
        self._v = self._v - q * q / s
        self._s = self._s - np.outer(g, pc)

    def predicting(self, x: np.ndarray, P: np.ndarray) -> None:
        """The filter is about to predict from ``x``, ``P`` (this sample's filtered state)."""
        d, pr = x @ self._r, P @ self._r
        v = float(self._r @ pr)
        self._filtered_m.append(d.copy())
        self._filtered_v.append(v)
        self._s = np.vstack([pr[None, :], self._s])
        self._m = np.hstack([d[:, None], self._m])
        self._v = np.concatenate([[v], self._v])
        if self._v.size > self.lag:  # the oldest has reached the lag
            self._done_m.append(self._m[:, -1].copy())
            self._done_v.append(float(self._v[-1]))
            self._s, self._m, self._v = self._s[:-1], self._m[:, :-1], self._v[:-1]
        self._s = (self._a @ self._s.T).T
        self._open = False

    def result(self) -> Smoothed:
        """Every sample so far, oldest first: the ones that reached the lag, then those still in the
        line with what they have, then the last updated sample (if not yet predicted from) as filtered."""
        m = list(self._done_m) + [self._m[:, j] for j in range(self._v.size - 1, -1, -1)]
        v = list(self._done_v) + self._v[::-1].tolist()
        fm, fv = list(self._filtered_m), list(self._filtered_v)
        if self._open:
            est = self.estimator
            d, var = est.x @ self._r, float(self._r @ est.P @ self._r)
            m.append(d)
            v.append(var)
            fm.append(d)
            fv.append(var)
        b = self.estimator.batch
        setpoint = self.estimator.model.setpoint

        def stack(cols):
            return (np.column_stack(cols) if cols else np.zeros((b, 0))) + setpoint

        return Smoothed(stack(m), np.asarray(v, float), stack(fm), np.asarray(fv, float), self.lag)


def smooth(model: TineModel, readings: Iterable[dict], commands, lag: int) -> Smoothed:
    """Run the filter of ``model`` over a record and smooth its tine depth at ``lag`` samples.

    ``readings``: per sample, sensor name -> values, as :meth:`TineEstimator.update` takes them (the
    batch from the first); ``commands``: per sample the command the hitch received (V), (samples,) or
    (samples, batch), as :meth:`TineEstimator.predict` takes it. A record that a filter ran on line
    (an :class:`~subsoil.controllers.lqg.EstimatorLoop`) gives the same filtered depths again."""
    readings = list(readings)
    commands = np.asarray(commands, float)
    if commands.shape[0] != len(readings):
        raise DataError(f"{len(readings)} samples of readings but {commands.shape[0]} commands")
    if not readings:
        raise DataError("no samples to smooth")
    batch = np.asarray(next(iter(readings[0].values()))).shape[0]
    est = TineEstimator(model, batch)
    sm = FixedLagSmoother(est, lag)
    for values, u in zip(readings, commands):
        est.update(values)
        est.predict(u)
    return sm.result()
