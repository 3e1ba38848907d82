"""Nonparametric errors-in-variables FRF from P periods of a periodic excitation.

Both the input ``u`` and the output ``y`` are measured with noise. With ``P`` whole periods of ``N``
samples (transients already discarded), the DFT of period ``p`` at line ``k`` is ``U_p[k], Y_p[k]``,
scaled to sine amplitudes (``2/N``). At each excited line (Pintelon & Schoukens 2001, sect. 2.5)::

    Ubar = mean_p U_p,  Ybar = mean_p Y_p
    var_U = sum_p |U_p - Ubar|^2 / (P (P-1))          (variance of the mean)
    var_Y = sum_p |Y_p - Ybar|^2 / (P (P-1))
    cov_YU = sum_p (Y_p - Ybar) conj(U_p - Ubar) / (P (P-1))
    G = Ybar / Ubar
    var_G = |G|^2 (var_Y/|Ybar|^2 + var_U/|Ubar|^2 - 2 Re(cov_YU / (Ybar conj(Ubar))))

Averaging the spectra *before* dividing keeps the estimate consistent when the input is noisy: the
noise on ``Ubar`` has zero mean, whereas the H1 estimator ``sum Y_p conj(U_p) / sum |U_p|^2`` divides
by the input power *plus* the input noise power and is biased towards zero.

At the lines that are not excited, the output still shows nonlinear distortion (a linear system
puts nothing there); with an odd multisine, odd nonlinearities fall on the unexcited odd lines and
even ones on the even lines. Their level is compared with the noise level there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError

__all__ = ["FRF", "Distortion", "period_spectra", "detect_lines", "estimate_frf", "h1_estimate"]


@dataclass(frozen=True, eq=False)
class Distortion:
    """Output level at unexcited lines inside the band (m amplitude), odd and even lines apart."""

    odd_f_hz: np.ndarray
    odd_level: np.ndarray
    odd_noise: np.ndarray
    even_f_hz: np.ndarray
    even_level: np.ndarray
    even_noise: np.ndarray

    def summary(self) -> dict:
        """RMS levels per class, and the excess of distortion over noise in dB."""
        out = {}
        for name in ("odd", "even"):
            lev, noise = getattr(self, f"{name}_level"), getattr(self, f"{name}_noise")
            if lev.size == 0:
                out[name] = None
                continue
            rl, rn = float(np.sqrt(np.mean(lev**2))), float(np.sqrt(np.mean(noise**2)))
            # E|Ybar|^2 = |distortion|^2 + var_Y at a detection line: the excess is what noise does not explain
            excess = 10 * np.log10(rl**2 / rn**2) if rn > 0 and rl > 0 else None
            out[name] = {"lines": int(lev.size), "level_rms": rl, "noise_rms": rn, "excess_db": excess}
        return out


@dataclass(frozen=True, eq=False)
class FRF:
    """Errors-in-variables FRF at the excited lines (see module docstring for every quantity).

    ``G`` is in output units per input unit (m/V for the hitch); spectra are sine amplitudes in the
    signals' units; variances are those of the period means.
    """

    fs: float
    n_samples: int
    periods: int
    lines: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    var_U: np.ndarray
    var_Y: np.ndarray
    cov_YU: np.ndarray
    G: np.ndarray
    var_G: np.ndarray
    distortion: Distortion | None

    @property
    def f_hz(self) -> np.ndarray:
        return self.lines * self.fs / self.n_samples

    @property
    def omega(self) -> np.ndarray:
        """Angular frequencies, rad/s."""
        return 2 * np.pi * self.f_hz

    @property
    def std_G(self) -> np.ndarray:
        return np.sqrt(self.var_G)

    @property
    def noise_u(self) -> np.ndarray:
        """Standard deviation of the mean input spectrum, V amplitude."""
        return np.sqrt(self.var_U)

    @property
    def noise_y(self) -> np.ndarray:
        """Standard deviation of the mean output spectrum, m amplitude."""
        return np.sqrt(self.var_Y)


def period_spectra(x: np.ndarray, n_samples: int) -> np.ndarray:
    """DFT of each period, ``(P, N//2 + 1)``, as sine amplitudes; the mean per period removed."""
    x = np.asarray(x, float)
    if x.size % n_samples:
        raise DataError(f"{x.size} samples are not a whole number of {n_samples}-sample periods")
    frames = x.reshape(-1, n_samples)
    frames = frames - frames.mean(axis=1, keepdims=True)  # the operating-point offset, per period
    return np.fft.rfft(frames, axis=1) * (2.0 / n_samples)


def _moments(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    P = S.shape[0]
    mean = S.mean(axis=0)
    var = np.sum(np.abs(S - mean) ** 2, axis=0) / (P * (P - 1))
    return mean, var


def detect_lines(U: np.ndarray, snr_db: float, n_samples: int) -> np.ndarray:
    """Excited lines of a measured periodic input: mean spectrum ``snr_db`` above its own noise.

    ``U`` is ``(P, N//2 + 1)``. A line counts when ``|Ubar|^2 > 10^(snr/10) var_Ubar``; lines whose
    level is below 1e-6 of the strongest (round-off of an exact, noise-free input) never count.
    DC and Nyquist are never excitation lines.
    """
    mean, var = _moments(U)
    power = np.abs(mean) ** 2
    power[0] = 0.0
    if n_samples % 2 == 0:
        power[-1] = 0.0
    top = power.max()
    if top == 0:
        return np.array([], int)
    keep = (power > 10 ** (snr_db / 10) * var) & (power > 1e-12 * top)
    return np.flatnonzero(keep)


def estimate_frf(
    u: np.ndarray,
    y: np.ndarray,
    n_samples: int,
    fs: float,
    lines: np.ndarray,
    *,
    band: tuple[float, float] | None = None,
) -> FRF:
    """Errors-in-variables FRF at ``lines`` from whole periods of ``u`` (V) and ``y`` (m).

    ``band`` (Hz) limits where unexcited lines are read as nonlinear distortion; it defaults to the
    span of the excited lines.
    """
    U = period_spectra(u, n_samples)
    Y = period_spectra(y, n_samples)
    P = U.shape[0]
    if P < 2:
        raise DataError(f"need at least 2 periods for the noise variances, got {P}")
    lines = np.asarray(lines, int)
    Ubar, var_U = _moments(U)
    Ybar, var_Y = _moments(Y)
    cov = np.sum((Y - Ybar) * np.conj(U - Ubar), axis=0) / (P * (P - 1))
    Uk, Yk = Ubar[lines], Ybar[lines]
    if np.any(Uk == 0):
        raise DataError("input has no power at an excited line")
    G = Yk / Uk
    rel = var_Y[lines] / np.abs(Yk) ** 2 + var_U[lines] / np.abs(Uk) ** 2 - 2 * np.real(cov[lines] / (Yk * np.conj(Uk)))
    var_G = np.abs(G) ** 2 * np.maximum(rel, 0.0)
    distortion = _distortion(Ybar, var_Y, lines, n_samples, fs, band)
    return FRF(fs=float(fs), n_samples=int(n_samples), periods=P, lines=lines, U=Uk, Y=Yk, var_U=var_U[lines],
               var_Y=var_Y[lines], cov_YU=cov[lines], G=G, var_G=var_G, distortion=distortion)


def _distortion(Ybar, var_Y, lines, n_samples, fs, band) -> Distortion | None:
    df = fs / n_samples
    lo, hi = (lines.min(), lines.max()) if band is None else (int(np.ceil(band[0] / df)), int(np.floor(band[1] / df)))
    all_k = np.arange(max(lo, 1), hi + 1)
    free = np.setdiff1d(all_k, lines)
    if free.size == 0:
        return None  # a full multisine leaves no line to look at
    odd, even = free[free % 2 == 1], free[free % 2 == 0]
    return Distortion(odd_f_hz=odd * df, odd_level=np.abs(Ybar[odd]), odd_noise=np.sqrt(var_Y[odd]),
                      even_f_hz=even * df, even_level=np.abs(Ybar[even]), even_noise=np.sqrt(var_Y[even]))


def h1_estimate(u: np.ndarray, y: np.ndarray, n_samples: int, lines: np.ndarray) -> np.ndarray:
    """H1 estimator ``sum_p Y_p conj(U_p) / sum_p |U_p|^2`` at ``lines`` (biased by input noise)."""
    U = period_spectra(u, n_samples)[:, lines]
    Y = period_spectra(y, n_samples)[:, lines]
    return np.sum(Y * np.conj(U), axis=0) / np.sum(np.abs(U) ** 2, axis=0)
