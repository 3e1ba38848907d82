"""The wheel's error identified from passes: its reading against the ground the tine later meets.

On a machine the wheel's error is measured with spade checks: the tine's true depth at marked places,
against what the wheel read there when it passed over them ``a_w`` (its lead) earlier. The twin's
records hold the same: the wheel reads, at time ``t``, the depth the tine would have at the point
``a_w`` ahead with the frame as it is then, ``surface(x + a_w) - (tine height + a_w pitch)``; the soil
surface at that point is known from the tine's record when it gets there (``surface_m`` against
``x_m``). Their difference is the wheel's error, sampled every ``dx = v / fs`` along the pass.

Its autocovariance over the fields (each field's mean apart: a standing offset is the sinkage
calibration's, not noise) is fitted by the model of :func:`~subsoil.estimation.model.gauss_markov`,
white noise plus ``order`` first-order lags in series: ``c(0) = sd^2 + white_sd^2``, ``c(k) = sd^2
rho_k`` with ``rho_k`` that model's autocorrelation, by least squares over lags out to
``max_lag_m``. The result is the preset's ``[wheel_error.<field>]`` table.

Where those lags leave the filter's innovations coloured (a clod bridged by the wheel makes a bump of
compact support, a spectrum no few lags match near the sampling's Nyquist frequency),
:func:`fit_wheel_autocovariance` keeps the autocovariance itself, out to ``max_lag_m``: the biased
estimate (positive semi-definite), the LVDT's white variance taken from lag 0, times a Hann lag window
that tapers the truncation (Blackman, R. B. and Tukey, J. W. (1958). The Measurement of Power Spectra.
Dover, New York). Neither step guarantees a non-negative spectrum (the Hann window's own spectrum has
small negative sidelobes, and taking the white part off lowers it everywhere): where it dips below zero
the model floors it before factoring it; the model realises it as a moving average
(:func:`~subsoil.estimation.model.moving_average`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..errors import DataError
from .model import gauss_markov
from .settings import WheelErrorMA, WheelErrorParams

__all__ = ["wheel_error", "WheelErrorFit", "fit_wheel_error", "fit_wheel_autocovariance", "ground_weights"]


def wheel_error(passes, ahead_m: float, skip_s: float = 0.0) -> np.ndarray:
    """The wheel's depth reading minus the depth of the ground under it (m), (fields, samples) after
    ``skip_s`` and as long as the tine's record reaches the wheel's point; ``passes`` a
    :class:`~subsoil.sim.closed_loop.PassResult` whose ``depth_measured_m`` is the wheel's."""
    x = passes.x_m
    keep = (passes.t_s >= skip_s) & (x + ahead_m <= x[-1])
    if keep.sum() < 2:
        raise DataError(f"the pass is too short to see the tine reach the wheel's point {ahead_m:g} m ahead")
    ground = np.array([np.interp(x[keep] + ahead_m, x, s) for s in passes.surface_m])
    under_wheel = ground - passes.tine_height_m[:, keep] - ahead_m * passes.frame_pitch_rad[:, keep]
    return passes.depth_measured_m[:, keep] - under_wheel


@dataclass(frozen=True)
class WheelErrorFit:
    """The fitted error model and what it was fitted to: ``lags_m`` and ``autocovariance_m2``."""

    params: WheelErrorParams
    lags_m: np.ndarray
    autocovariance_m2: np.ndarray
    model_m2: np.ndarray


def _autocorrelation(order: int, length_m: float, dx_m: float, lags: np.ndarray) -> np.ndarray:
    F, g, S = gauss_markov(WheelErrorParams(sd=1.0, length=length_m, order=order, white_sd=1.0), dx_m)
    out, v = np.empty(lags.size), S[:, -1].copy()  # cov(e_k, e_0[last]) = F^k S[:, last]
    k = 0
    for i, lag in enumerate(lags):
        while k < lag:
            v, k = F @ v, k + 1
        out[i] = v[-1]
    return out


def fit_wheel_error(error: np.ndarray, dx_m: float, *, order: int = 2, max_lag_m: float = 2.0) -> WheelErrorFit:
    """Fit white noise plus ``order`` Gauss-Markov lags to ``error`` (fields, samples ``dx_m`` apart)."""
    e = np.asarray(error, float)
    if e.ndim != 2 or not np.all(np.isfinite(e)):
        raise DataError("the wheel's error must be finite samples, one row per field")
    n_lags = min(int(round(max_lag_m / dx_m)), e.shape[1] // 4)
    if n_lags < 3:
        raise DataError(f"too few samples ({e.shape[1]}) for an autocovariance out to {max_lag_m:g} m")
    e = e - e.mean(axis=1, keepdims=True)
    n = e.shape[1]
    lags = np.arange(n_lags + 1)
    cov = np.array([np.mean(e[:, :n - k] * e[:, k:]) for k in lags])

    def model(p):
        sd2, white2, length = np.exp(p)
        rho = _autocorrelation(order, length, dx_m, lags)
        return sd2 * rho + np.where(lags == 0, white2, 0.0)

    guess = np.log([0.8 * cov[0], 0.2 * cov[0], max(dx_m, dx_m * np.argmax(cov < cov[0] / math.e))])
    fit = least_squares(lambda p: (model(p) - cov) / cov[0], guess)
    sd2, white2, length = np.exp(fit.x)
    params = WheelErrorParams(sd=math.sqrt(sd2), length=float(length), order=int(order), white_sd=math.sqrt(white2))
    return WheelErrorFit(params, lags * dx_m, cov, model(fit.x))


def ground_weights(passes, ahead_m: float, dx_m: float, reach: int, skip_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(weights, error)``: the least-squares weights ``k_m``, ``m = -reach .. reach``, of the ground
    ``m dx_m`` beyond the wheel's point in its reading (the frame taken out, each field's mean apart),
    and the wheel's error against that weighted ground, (fields, samples), as :func:`wheel_error`'s."""
    x = passes.x_m
    keep = (passes.t_s >= skip_s) & (x + ahead_m + reach * dx_m <= x[-1])
    if keep.sum() < 4 * (2 * reach + 1):
        raise DataError(f"the pass is too short to see the tine reach the wheel's point {ahead_m:g} m ahead")
    reading = passes.depth_measured_m[:, keep] + passes.tine_height_m[:, keep] + ahead_m * passes.frame_pitch_rad[:, keep]
    offsets = dx_m * np.arange(-reach, reach + 1)
    ground = np.stack([np.array([np.interp(x[keep] + ahead_m + o, x, s) for s in passes.surface_m]) for o in offsets], -1)
    reading = reading - reading.mean(axis=1, keepdims=True)
    ground = ground - ground.mean(axis=1, keepdims=True)
    weights = np.linalg.lstsq(ground.reshape(-1, offsets.size), reading.ravel(), rcond=None)[0]
    return weights, reading - ground @ weights


def fit_wheel_autocovariance(error: np.ndarray, dx_m: float, *, white_sd: float, max_lag_m: float,
                             weights=(1.0,)) -> WheelErrorMA:
    """The autocovariance of ``error`` (fields, samples ``dx_m`` apart; each field's mean apart) out to
    ``max_lag_m``, less ``white_sd^2`` at lag 0, times a Hann lag window (module docstring); the
    wheel reads the ground with ``weights`` (:func:`ground_weights`; one: the point under it)."""
    e = np.asarray(error, float)
    if e.ndim != 2 or not np.all(np.isfinite(e)):
        raise DataError("the wheel's error must be finite samples, one row per field")
    q = int(round(max_lag_m / dx_m))
    if not 1 <= q <= e.shape[1] // 4:
        raise DataError(f"{e.shape[1]} samples {dx_m:g} m apart cannot give an autocovariance out to {max_lag_m:g} m")
    e = e - e.mean(axis=1, keepdims=True)
    n = e.shape[1]
    cov = np.array([np.sum(e[:, :n - k] * e[:, k:]) / (e.shape[0] * n) for k in range(q + 1)])
    cov[0] -= white_sd**2
    if not cov[0] > 0:
        raise DataError(f"the error's variance is not above the white part's {white_sd:g} m")
    window = 0.5 * (1.0 + np.cos(math.pi * np.arange(q + 1) / (q + 1)))
    return WheelErrorMA(autocovariance=tuple(float(c) for c in cov * window), lag_spacing=float(dx_m),
                        white_sd=float(white_sd), ground_weights=tuple(float(k) for k in weights))
