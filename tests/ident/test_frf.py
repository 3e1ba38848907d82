"""Errors-in-variables FRF: exactness, its variance, the H1 bias under input noise, distortion lines."""

import control
import numpy as np
import pytest

from subsoil.errors import DataError
from subsoil.ident.frf import detect_lines, estimate_frf, h1_estimate, period_spectra
from subsoil.ident.multisine import design_multisine

FS = 30.0
N = 256
# a known discrete system: the ZOH image of 0.197/(s^2 + 5.128 s + 5.259) at 30 Hz
SYS = control.c2d(control.tf([0.197], [1, 5.128, 5.259]), 1 / FS, "zoh")


def periodic_run(periods, ms, nonlinear=None):
    u = ms.signal(1.0, 0.0, periods + 2)
    x = u if nonlinear is None else nonlinear(u)
    y = np.asarray(control.forced_response(SYS, U=x).outputs).ravel()
    # two periods discarded: the slow pole's transient is down to exp(-1.417 * 17 s) = 3e-11 by then
    return u[2 * N:], y[2 * N:]


@pytest.fixture(scope="module")
def ms():
    return design_multisine(FS, N, 0.1, 3.0, kind="full", phases="schroeder")


def true_frf(lines):
    z = np.exp(2j * np.pi * lines / N)
    return np.asarray(SYS(z)).ravel()


def test_noise_free_frf_is_exact(ms):
    u, y = periodic_run(4, ms)
    frf = estimate_frf(u, y + 0.3, N, FS, ms.lines)  # an output offset changes nothing
    np.testing.assert_allclose(frf.G, true_frf(ms.lines), rtol=1e-9)
    assert frf.periods == 4
    np.testing.assert_allclose(frf.f_hz, ms.lines * FS / N)


def test_variance_is_calibrated(ms):
    # normalised error |G - G0|^2 / var_G averages to (P-1)/(P-2): var_G is estimated from P periods
    # (2(P-1) real degrees of freedom), and E[1/chi2_k * k] = k/(k-2)
    u0, y0 = periodic_run(8, ms)
    g0 = true_frf(ms.lines)
    rng = np.random.default_rng(11)
    ratios = []
    for _ in range(200):
        frf = estimate_frf(u0 + 0.05 * rng.standard_normal(u0.size), y0 + 2e-3 * rng.standard_normal(y0.size),
                           N, FS, ms.lines)
        ratios.append(np.abs(frf.G - g0) ** 2 / frf.var_G)
    P = 8
    assert np.mean(ratios) == pytest.approx((P - 1) / (P - 2), rel=0.08)


def test_eiv_unbiased_where_h1_is_biased(ms):
    # Input noise of the same size as the input lines: H1 divides by |U0|^2 + var_U and shrinks by
    # about |U0|^2 / (|U0|^2 + sigma_U^2); the EIV estimate averages U first and stays unbiased.
    u0, y0 = periodic_run(16, ms)
    lines = ms.lines
    g0 = true_frf(lines)
    U0 = period_spectra(u0, N)[0, lines]
    sigma_u = 0.5  # V per sample; per-line amplitude noise std 2 sigma/sqrt(N)
    rng = np.random.default_rng(5)
    eiv, h1 = [], []
    for _ in range(100):
        u = u0 + sigma_u * rng.standard_normal(u0.size)
        y = y0 + 1e-4 * rng.standard_normal(y0.size)
        eiv.append(estimate_frf(u, y, N, FS, lines).G)
        h1.append(h1_estimate(u, y, N, lines))
    eiv, h1 = np.mean(eiv, axis=0), np.mean(h1, axis=0)
    shrink = np.abs(U0) ** 2 / (np.abs(U0) ** 2 + 4 * sigma_u**2 / N)
    np.testing.assert_allclose(np.abs(h1 / g0), shrink, rtol=0.03)
    assert np.min(np.abs(h1 / g0 - 1)) > 0.08  # H1 is biased by over 8 % at every line ...
    np.testing.assert_allclose(eiv / g0, 1, atol=0.03)  # ... the EIV estimate is not


def test_distortion_lines_detect_odd_and_even_nonlinearity():
    ms = design_multisine(FS, N, 0.1, 3.0, kind="random-odd", phases="random", seed=2)
    rng = np.random.default_rng(0)
    for name, f, odd_big, even_big in (
        ("linear", None, False, False),
        ("cubic", lambda x: x + 0.3 * x**3, True, False),
        ("square", lambda x: x + 0.3 * x**2, False, True),
    ):
        u, y = periodic_run(8, ms, f)
        y = y + 1e-5 * rng.standard_normal(y.size)
        s = estimate_frf(u, y, N, FS, ms.lines).distortion.summary()
        assert (s["odd"]["excess_db"] > 20) == odd_big, (name, s)
        assert (s["even"]["excess_db"] > 20) == even_big, (name, s)


def test_detect_lines_finds_the_excitation(ms):
    u, _ = periodic_run(4, ms)
    rng = np.random.default_rng(1)
    U = period_spectra(u + 0.01 * rng.standard_normal(u.size), N)
    np.testing.assert_array_equal(detect_lines(U, 20.0, N), ms.lines)
    np.testing.assert_array_equal(detect_lines(period_spectra(u, N), 20.0, N), ms.lines)  # noise-free too


def test_frf_needs_two_periods(ms):
    u, y = periodic_run(1, ms)
    with pytest.raises(DataError, match="^need at least 2 periods for the noise variances, got 1$"):
        estimate_frf(u, y, N, FS, ms.lines)
