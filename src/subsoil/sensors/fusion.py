"""On-line wheel sinkage from the wheel/ultrasonic difference: a gated scalar Kalman filter.

The paper subtracts one mean correction per field. With both sensors on the frame the sinkage can be
followed along the pass instead: on the same ground point the wheel over-measures the frame height by
its sinkage s, so ``d = h_wheel - h_ultrasonic = s + e``. Stubble and residue make the ultrasonic echo
early (``d`` far above s): those samples are outliers, not noise.

Model, per field, indexed by distance travelled (sinkage is a property of the soil, not of time)::

    s(x + dx) = s(x) + w,     var w = q^2 dx                  (random walk, q in m per sqrt(m))
    d         = s + e,        var e = r^2 max(1, l / dx)       (r: rms disagreement on clean soil)

The disagreement ``e`` (frame motion between the two sensors' passages, beam vs rolling envelope) is
correlated over a length l, so samples closer than l carry less than independent information; inflating
the per-sample variance by ``l/dx`` keeps the filter from over-trusting a fast-sampled record.

Gating, one-sided: with the single-sample spread ``sigma = sqrt(P + r^2)`` (not the inflated R: an echo
is an outlier however long it lasts), an innovation ``nu = d - s`` is accepted only if
``-gate sigma <= nu <= gate_echo sigma``. Echoes only ever push ``d`` up, so the upper gate is the tight
one; it trims the upper tail of clean samples too (a bias of about ``-sigma phi(g)/Phi(g)``, under 1 mm
here). A rejected sample is not used (P keeps growing, so a real change of sinkage widens the gate until
it is accepted). Standard linear Kalman update otherwise::

    K = P / (P + R);   s += K nu;   P *= 1 - K
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import param
from ..errors import ModelError

__all__ = ["FusionParams", "SinkageEstimator"]


@dataclass(frozen=True)
class FusionParams:
    """Section ``[sinkage_fusion]`` of a machine preset."""

    process_noise: float = param("m/m^0.5", gt=0, doc="random-walk rate q of the sinkage along the pass")
    disagreement: float = param("m", gt=0, doc="rms wheel-ultrasonic difference on clean soil, r")
    disagreement_length: float = param("m", gt=0, doc="correlation length l of that difference")
    gate: float = param("1", gt=0, doc="innovations below -gate standard deviations are outliers")
    gate_echo: float = param("1", gt=0, doc="innovations above +gate_echo standard deviations are outliers (early echoes)")
    initial_sd: float = param("m", gt=0, doc="standard deviation of the initial sinkage guess")


class SinkageEstimator:
    """Batched gated Kalman filter of the wheel sinkage; state (batch, 2) of (estimate m, variance m^2)."""

    def __init__(self, params: FusionParams):
        self.params = params

    def initial_state(self, batch: int, sinkage_m: np.ndarray | float) -> np.ndarray:
        """Start from ``sinkage_m`` (e.g. the preset's mean correction) with ``initial_sd``."""
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ModelError(f"batch must be a whole number >= 1, got {batch!r}")
        state = np.empty((int(batch), 2))
        state[:, 0] = np.broadcast_to(np.asarray(sinkage_m, dtype=float), (int(batch),))
        state[:, 1] = self.params.initial_sd**2
        return state

    def step(self, state: np.ndarray, wheel_m: np.ndarray, ultrasonic_m: np.ndarray,
             dx_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sample ``dx_m`` (m, > 0) further along: the two frame heights (batch,) of the same ground
        point. Returns ``(state, sinkage_m, accepted)``. Non-finite samples are skipped (not accepted)."""
        if not (math.isfinite(dx_m) and dx_m > 0):
            raise ModelError(f"dx_m must be a finite distance > 0 m, got {dx_m!r}")
        p = self.params
        s, var = state[:, 0], state[:, 1] + p.process_noise**2 * dx_m
        r2 = p.disagreement**2 * max(1.0, p.disagreement_length / dx_m)
        d = np.asarray(wheel_m, dtype=float) - np.asarray(ultrasonic_m, dtype=float)
        nu = d - s
        # the gate is on the spread of one sample (r, not the information-inflated R): an echo off a
        # stalk or a residue patch is an outlier however many samples it lasts
        with np.errstate(invalid="ignore"):
            spread = np.sqrt(var + p.disagreement**2)
            accepted = (nu >= -p.gate * spread) & (nu <= p.gate_echo * spread)  # False for NaN
        gain = np.where(accepted, var / (var + r2), 0.0)
        new = np.empty_like(state)
        new[:, 0] = s + gain * np.where(accepted, nu, 0.0)
        new[:, 1] = var * (1.0 - gain)
        return new, new[:, 0].copy(), accepted
