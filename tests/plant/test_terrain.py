"""Random field surfaces: spectra, coherence, feature statistics, and the sampling the simulator uses."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, signal

from subsoil.errors import ModelError
from subsoil.plant.field import NO_CLODS, NO_STUBBLE, load_field
from subsoil.plant.terrain import FieldSurface, iso8608_psd, realise_field, synthesise_profiles


def _clean(name="field-a"):
    return load_field(name).without("clods", "stubble", "ruts", "steps")


def test_welch_spectrum_matches_iso8608_in_band():
    surface = _clean().surface
    dx = 0.01
    tine, tyre = synthesise_profiles(surface, 40000, dx, batch=24, rng=np.random.default_rng(3))
    n, p_tine = signal.welch(tine, fs=1 / dx, nperseg=4096, axis=1)
    _, p_tyre = signal.welch(tyre, fs=1 / dx, nperseg=4096, axis=1)
    # In band, away from the edges where Welch's window leaks (a few resolution bins 1/(4096 dx)):
    band = (n >= 0.2) & (n <= 0.7 * surface.n_max)
    want = iso8608_psd(n[band], surface)
    for got in (p_tine.mean(axis=0)[band], p_tyre.mean(axis=0)[band]):
        np.testing.assert_allclose(got, want, rtol=0.10, err_msg="Welch PSD vs Gd(n)")


def test_profile_variance_is_the_band_integral_of_gd():
    surface = _clean().surface
    tine, _ = synthesise_profiles(surface, 30000, 0.01, batch=200, rng=np.random.default_rng(4))
    # var z = integral Gd dn over [n_min, n_max] (one-sided; each spectral line carries its cell's integral);
    # and each realisation's variance scatters, so compare the batch mean within 5 %.
    want, _ = integrate.quad(lambda n: iso8608_psd(n, surface), surface.n_min, surface.n_max, limit=200)
    assert np.mean(np.var(tine, axis=1)) == pytest.approx(want, rel=0.05)


def test_tyre_track_coherence_follows_the_mix():
    surface = _clean().surface
    dx = 0.01
    tine, tyre = synthesise_profiles(surface, 60000, dx, batch=16, rng=np.random.default_rng(5))
    # pool the spectra over the batch before forming |Pxy|^2 / (Pxx Pyy), so the estimator's bias
    # (about 1/number of averaged segments) stays far below the tolerance
    n, pxy = signal.csd(tine, tyre, fs=1 / dx, nperseg=8192, axis=1)
    _, pxx = signal.welch(tine, fs=1 / dx, nperseg=8192, axis=1)
    _, pyy = signal.welch(tyre, fs=1 / dx, nperseg=8192, axis=1)
    coh = abs(pxy.mean(axis=0)) ** 2 / (pxx.mean(axis=0) * pyy.mean(axis=0))
    c = surface.tyre_coherence * np.exp(-n / surface.tyre_coherence_cutoff)
    for n_test in (0.1, 0.5, 1.0):
        k = np.argmin(abs(n - n_test))
        sl = slice(k - 3, k + 4)
        assert coh[sl].mean() == pytest.approx((c[sl] ** 2).mean(), abs=0.05), f"coherence at {n_test} 1/m"


def test_clod_coverage_is_the_boolean_model():
    # Equal heights (gsd 1): clods are half-ellipses of length L = k h, Poisson centres of rate lam;
    # the covered fraction of the line is 1 - exp(-lam L) and nothing is higher than h.
    base = _clean("field-b")
    h, k, lam = 0.03, 1.5, 4.0
    clods = dataclasses.replace(NO_CLODS, density=lam, height_median=h, height_gsd=1.0, height_max=0.1,
                                length_per_height=k, length_gsd=1.0)
    surf = realise_field(dataclasses.replace(base, clods=clods), 400.0, batch=4, rng=np.random.default_rng(6))
    covered = (surf.clods > 0).mean()
    assert covered == pytest.approx(1 - math.exp(-lam * k * h), abs=0.02)
    assert surf.clods.max() == pytest.approx(h)
    assert surf.clods.min() == 0.0


def test_clod_lengths_vary_log_normally():
    # with a log-normal aspect ratio the mean clod length is k h exp(ln(gsd)^2 / 2); coverage of the
    # Boolean model follows the mean length: 1 - exp(-lam E[L])
    base = _clean("field-b")
    h, k, gsd, lam = 0.03, 1.5, 1.5, 3.0
    clods = dataclasses.replace(NO_CLODS, density=lam, height_median=h, height_gsd=1.0, height_max=0.1,
                                length_per_height=k, length_gsd=gsd)
    surf = realise_field(dataclasses.replace(base, clods=clods), 400.0, batch=4, rng=np.random.default_rng(16))
    mean_length = k * h * math.exp(math.log(gsd) ** 2 / 2)
    assert (surf.clods > 0).mean() == pytest.approx(1 - math.exp(-lam * mean_length), abs=0.02)


def test_clod_heights_respect_truncation_and_median():
    field = load_field("field-b")
    surf = realise_field(field.without("stubble"), 300.0, batch=4, rng=np.random.default_rng(7))
    peaks = signal.find_peaks(surf.clods[0], height=1e-4)[1]["peak_heights"]
    assert peaks.max() <= field.clods.height_max + 1e-12
    assert np.median(peaks) == pytest.approx(field.clods.height_median, rel=0.2)


def test_stubble_stalks_and_residue_cover():
    base = _clean()
    stalks_only = dataclasses.replace(load_field("field-a").stubble, residue_cover=0.0, row_spacing=0.0)
    surf = realise_field(dataclasses.replace(base, stubble=stalks_only), 500.0, batch=4,
                         rng=np.random.default_rng(8))
    rate = stalks_only.plants_per_m2 * stalks_only.line_width
    # each stalk covers the samples within its diameter (on average diameter/dx of them); Boolean model
    width = stalks_only.stalk_diameter
    assert (surf.stubble > 0).mean() == pytest.approx(1 - math.exp(-rate * width), rel=0.1)
    residue_only = dataclasses.replace(NO_STUBBLE, residue_cover=0.3, residue_thickness=0.02, residue_patch_length=0.3)
    surf = realise_field(dataclasses.replace(base, stubble=residue_only), 500.0, batch=4,
                         rng=np.random.default_rng(9))
    assert (surf.stubble > 0).mean() == pytest.approx(0.3, abs=0.03)
    assert surf.stubble[surf.stubble > 0].mean() == pytest.approx(0.02, rel=0.05)


def test_stubble_rows_are_crossed_every_row_spacing():
    base = _clean()
    rowed = dataclasses.replace(load_field("field-a").stubble, residue_cover=0.0, row_spacing=0.75,
                                stalk_height_sd=0.0)
    surf = realise_field(dataclasses.replace(base, stubble=rowed), 300.0, batch=1, rng=np.random.default_rng(14))
    seen = surf.x[surf.stubble[0] > 0]
    # every stalk stands within a stalk diameter (+ half a sample) of a row line k * 0.75 m + offset
    phase = np.angle(np.mean(np.exp(2j * np.pi * seen / rowed.row_spacing))) / (2 * np.pi) * rowed.row_spacing
    off = (seen - phase + rowed.row_spacing / 2) % rowed.row_spacing - rowed.row_spacing / 2
    assert np.max(np.abs(off)) <= 1.5 * rowed.stalk_diameter + surf.dx
    # crossings hold Poisson(plants_per_m2 * row_spacing * line_width) stalks: the share of crossings
    # with none is exp(-mean)
    k = np.arange(math.ceil((surf.x[0] - phase) / rowed.row_spacing) + 1, math.floor((surf.x[-1] - phase) / rowed.row_spacing))
    crossings = phase + rowed.row_spacing * k
    occupied = np.array([np.any(np.abs(seen - c) < 2 * rowed.stalk_diameter) for c in crossings])
    mean = rowed.plants_per_m2 * rowed.row_spacing * rowed.line_width
    assert 1 - occupied.mean() == pytest.approx(np.exp(-mean), abs=0.06)


def test_ruts_only_lower_the_tyre_tracks_and_steps_raise_both():
    field = _clean()
    deep = dataclasses.replace(load_field("field-a").ruts, density=0.2)
    a = realise_field(field, 100.0, batch=3, rng=np.random.default_rng(10))
    b = realise_field(dataclasses.replace(field, ruts=deep), 100.0, batch=3, rng=np.random.default_rng(10))
    np.testing.assert_array_equal(a.soil, b.soil)
    assert np.all(b.tyre <= a.tyre + 1e-15) and (a.tyre - b.tyre).max() > 0.01
    steps = dataclasses.replace(field.steps, density=0.2, height_sd=0.05, length_mean=2.0, ramp_length=0.05)
    c = realise_field(dataclasses.replace(field, steps=steps), 100.0, batch=3, rng=np.random.default_rng(10))
    np.testing.assert_allclose(c.soil - a.soil, c.tyre - a.tyre, atol=1e-15)
    assert abs(c.soil - a.soil).max() > 0.01


def test_sinkage_statistics():
    field = load_field("field-a")
    surf = realise_field(field.without("stubble", "clods"), 300.0, batch=8, rng=np.random.default_rng(11))
    assert surf.sinkage.mean() == pytest.approx(field.contact.sinkage, rel=0.05)
    assert surf.sinkage.std() == pytest.approx(field.contact.sinkage_sd, rel=0.1)
    assert surf.sinkage.min() >= 0


def test_grid_covers_the_pass_with_lead():
    surf = realise_field(load_field("asphalt"), 70.0, batch=2, rng=np.random.default_rng(0), dx=0.02, lead_m=6.0)
    assert surf.x[0] == pytest.approx(-7.0) and surf.x[-1] == pytest.approx(76.0)
    np.testing.assert_allclose(np.diff(surf.x), 0.02, rtol=1e-9)
    assert surf.soil.shape == surf.tyre.shape == surf.clods.shape == surf.stubble.shape == (2, surf.x.size)


def _ramp_surface(batch=3, n=101):
    x = np.linspace(0.0, 1.0, n)
    soil = np.vstack([np.sin(7 * x + b) for b in range(batch)])
    zeros = np.zeros_like(soil)
    return FieldSurface(x=x, soil=soil, tyre=soil.copy(), clods=zeros, stubble=zeros)


def test_sample_is_row_wise_linear_interpolation_in_every_shape():
    s = _ramp_surface()
    rng = np.random.default_rng(1)
    xq = rng.uniform(0, 1, 3)
    want = np.array([np.interp(xq[b], s.x, s.soil[b]) for b in range(3)])
    np.testing.assert_allclose(s.sample("soil", xq), want, atol=1e-14)
    xm = rng.uniform(0, 1, (3, 5))
    want = np.array([np.interp(xm[b], s.x, s.soil[b]) for b in range(3)])
    np.testing.assert_allclose(s.sample("soil", xm), want, atol=1e-14)
    common = np.array([0.0, 0.25, 1.0, 0.333])
    want = np.array([np.interp(common, s.x, s.soil[b]) for b in range(3)])
    np.testing.assert_allclose(s.sample("soil", common), want, atol=1e-14)
    np.testing.assert_allclose(s.sample_common(s.soil, common[:3]), want[:, :3], atol=1e-14)


@pytest.mark.parametrize(
    "layer, xq, message",
    [
        ("soil", np.array([0.5, 1.2, 0.1]), r"x outside the field surface \[0.000, 1.000\] m \(got 0.100 .. 1.200 m\)"),
        ("soil", np.array([0.5, np.nan, 0.1]), r"x outside the field surface"),
        ("mud", np.array([0.5, 0.5, 0.5]), r"unknown surface layer 'mud'; one of soil, tyre, clods, stubble, sinkage"),
        (np.zeros((2, 101)), np.array([0.5, 0.5, 0.5]), r"layer must be shaped \(3, 101\)"),
        ("soil", np.zeros((2, 4)), r"x_query must be \(batch,\), \(batch, m\) or \(m,\), batch = 3"),
    ],
)
def test_sample_bad_input(layer, xq, message):
    with pytest.raises(ModelError, match=message):
        _ramp_surface().sample(layer, xq)


def test_tyre_envelope_is_the_contact_patch_average():
    # A moving average of length L turns cos(2 pi x / lam) into sinc: amplitude sin(pi L/lam)/(pi L/lam).
    dx, lam, length = 0.001, 0.5, 0.201
    x = np.arange(0, 5, dx)
    tyre = np.cos(2 * np.pi * x / lam)[None, :]
    s = FieldSurface(x=x, soil=tyre, tyre=tyre, clods=0 * tyre, stubble=0 * tyre)
    env = s.tyre_enveloped(length)
    assert s.tyre_enveloped(length) is env  # computed once
    mid = slice(1000, 4000)
    gain = np.sin(np.pi * length / lam) / (np.pi * length / lam)
    np.testing.assert_allclose(env[0, mid], gain * tyre[0, mid], atol=1e-3)
    np.testing.assert_allclose(s.tyre_input(np.array([2.0]), length), gain * np.cos(2 * np.pi * 2.0 / lam), atol=1e-3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(dx=0.1), r"surface.n_max 10 1/m is above the grid's Nyquist frequency 5 1/m; use dx <= 0.05 m"),
        (dict(batch=0), r"batch must be a whole number >= 1, got 0"),
        (dict(length_m=-1.0), r"length_m must be > 0, got -1.0"),
        (dict(rng=1), r"rng must be a numpy.random.Generator, got int"),
    ],
)
def test_realise_field_bad_arguments(kwargs, message):
    args = dict(length_m=10.0, batch=1, rng=np.random.default_rng(0))
    args.update(kwargs)
    length = args.pop("length_m")
    with pytest.raises(ModelError, match=message):
        realise_field(load_field("asphalt"), length, **args)
