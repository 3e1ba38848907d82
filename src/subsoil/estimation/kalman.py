"""The tine-depth Kalman filter on :mod:`subsoil.estimation.model`, for a batch of fields at once.

Per control sample, in the loop's order (the sensors are read, then the command is computed and
held for the next sample)::

    update   X += K nu,  nu = y - c X - offset,  K = P c / S,  S = c P c + r   (one scalar row at a time)
    ... the controller reads X (depth, preview) and commands u ...
    predict  X = A X + B sat(u),  hitch states clipped to the flow limit and end stops;  P = A P A' + G W G'

The hitch's limits make the prediction follow the hydraulics the way the twin does; the command the
filter is given is the one the hitch receives (saturated), so an LQG built on the estimate needs no
other anti-windup: its state never runs away from what the machine does.

The covariance ``P`` does not depend on the readings, so it is one matrix for the whole batch. A gated
row (the ultrasonic, one-sided as :mod:`subsoil.sensors.fusion` does: an early echo off a stalk only
ever makes the depth read deeper) moves the estimate only of the fields whose innovation passes
``-low sqrt(S) <= nu <= high sqrt(S)``; ``P`` takes the update only if every field used it, which
makes the variance of a field that used it a little pessimistic until the next reading all use (with
one field, the machine's case, ``P`` is that field's exactly). The earlier rule, ``P`` updated if any
field used the reading, made a rejected field's variance optimistic, and with the wheel's error as a
moving average some fields whose echoes the gate kept rejecting diverged (field B, 20 fields, the
ultrasonic among the inputs: the estimate's error 118 m sd). A non-finite reading is skipped for its
field the same way. The offsets of the IMU's pitch and the GNSS altitude are set
from their first reading (they absorb the start's static pitch and the datum).

A ``smoother`` (:class:`~subsoil.estimation.smoother.FixedLagSmoother`) attached to the filter is told
each scalar update (its row, ``P c``, ``S``, the innovations and which fields used them) and each
prediction (the filtered state and covariance before it), in order: it carries the past depths'
estimates from those quantities, so it needs nothing of the filter stored and repeats none of its algebra.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.linalg import blas

from ..errors import DataError
from .model import TineModel

__all__ = ["TineEstimator"]

_FIRST_READING = {"pitch": "pitch_bias", "altitude": "gnss_offset"}


class TineEstimator:
    """Batched Kalman filter of :class:`TineModel` ``model`` over ``batch`` fields."""

    def __init__(self, model: TineModel, batch: int = 1):
        if batch < 1:
            raise DataError(f"need at least one field, got {batch}")
        self.model = model
        self.batch = int(batch)
        self._lower, self._upper = model.hitch_bounds
        self._q = model.process_covariance()
        self._a = sparse.csr_matrix(model.A)  # a delay line: one entry per row but the machine's
        self.smoother = None  # told every update and prediction (module docstring)
        self.reset()

    def reset(self) -> None:
        """Back to the start: every deviation zero, prior covariance ``P0``."""
        self.x = np.zeros((self.batch, self.model.n))
        self.P = self.model.P0.copy()
        self._asymmetric = False
        self._started = False
        self.innovations: dict[str, list[np.ndarray]] = {}

    # ------------------------------------------------------------------------------------------
    def update(self, readings: dict[str, np.ndarray]) -> None:
        """Fold in one sample of readings: sensor name -> (batch,) values (``imu``: (batch, 2) of pitch
        rad and heave m). Sensors the model does not have are an error; a sensor left out is skipped."""
        m = self.model
        for name, value in readings.items():
            if name not in m.rows:
                raise DataError(f"the estimator was built without {name!r} (it has {', '.join(m.rows)})")
            y = np.asarray(value, float).reshape(self.batch, -1)
            for j, row in enumerate(m.rows[name]):
                self._update_row(row, y[:, j])
        if self._asymmetric:  # the rank-one updates' round-off, taken out once per sample
            self.P = 0.5 * (self.P + self.P.T)
            self._asymmetric = False
        self._started = True

    def _update_row(self, row, y: np.ndarray) -> None:
        c = row.c
        if not self._started and row.name in _FIRST_READING:
            i = self.model.labels.index(_FIRST_READING[row.name])
            ok = np.isfinite(y)
            self.x[ok, i] = y[ok] - (self.x[ok] @ c - self.x[ok, i] * c[i]) - row.offset
        pc = self.P @ c
        s = float(c @ pc) + row.r
        nu = y - self.x @ c - row.offset
        use = np.isfinite(nu)
        if row.gate is not None:
            sd = np.sqrt(s)
            with np.errstate(invalid="ignore"):
                use &= (nu >= -row.gate[0] * sd) & (nu <= row.gate[1] * sd)
        self.innovations.setdefault(row.name, []).append(np.where(use, nu / np.sqrt(s), np.nan))
        if self.smoother is not None:
            self.smoother.row_update(row, pc, s, nu, use)
        if not use.any():
            return
        k = pc / s
        self.x += np.where(use, nu, 0.0)[:, None] * k[None, :]
        if not use.all():
            return  # the batch's P keeps what a field that did not use the reading has (module docstring)
        # P - k pc' = P - pc pc' / s, in place: BLAS's rank-one update of P's transpose (the Fortran
        # order of a C-ordered P); a Fortran-ordered P (a prediction's result) is copied once, and its
        # transpose back is C-ordered, so the next rows update it in place
        self.P = blas.dger(-1.0 / s, pc, pc, a=self.P.T, overwrite_a=True).T
        self._asymmetric = True

    def predict(self, command_v: np.ndarray | float) -> None:
        """One control sample ahead with the command the hitch receives (V, absolute)."""
        m = self.model
        u = np.broadcast_to(np.asarray(command_v, float), (self.batch,)) - m.v_nominal
        if self.smoother is not None:
            self.smoother.predicting(self.x, self.P)
        self.x = (self._a @ self.x.T).T + u[:, None] * m.B[None, :]
        hitch = self.x[:, :2]
        np.maximum(hitch, self._lower, out=hitch)
        np.minimum(hitch, self._upper, out=hitch)
        ap = self._a @ self.P
        self.P = (self._a @ ap.T).T + self._q

    # ------------------------------------------------------------------------------------------
    def depth(self) -> np.ndarray:
        """The tine's working depth now (m, positive down), per field."""
        return self.x @ self.model.depth_row + self.model.setpoint

    def depth_variance(self) -> float:
        """Its variance (m^2), the same for every field."""
        r = self.model.depth_row
        return float(r @ self.P @ r)

    def preview(self) -> tuple[np.ndarray, np.ndarray]:
        """The ground between the tine and the sensors: distances ahead of the tine (m) and, per field,
        the depth the tine would work at there if it stayed at its present height (batch, cells)."""
        m = self.model
        ahead = m.dx * np.arange(m.ground.stop - m.ground.start)
        return ahead, self.x[:, m.ground] - (self.x @ m.tool_row)[:, None] + m.setpoint

    def normalised_innovations(self, name: str) -> np.ndarray:
        """The innovations of row ``name`` over the samples so far, each over its standard deviation
        (samples, batch); NaN where the reading was skipped or gated out."""
        return np.array(self.innovations.get(name, []))
