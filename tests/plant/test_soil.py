"""Soil of the twin: random-field statistics, depth profile, draught and vertical force."""

import tomllib
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest

from subsoil.config import build
from subsoil.errors import ConfigError
from subsoil.plant.soil import (SoilParams, bulk_density_at_depth, draught_n, realise_soil,
                                realise_soil_grid, vertical_force_n)


@pytest.fixture(scope="module")
def soil():
    text = (resources.files("subsoil") / "presets" / "compaction" / "survey.toml").read_bytes()
    return build(SoilParams, tomllib.loads(text.decode())["soil"], where="survey", section="soil")


@pytest.fixture(scope="module")
def long_lines(soil):
    # four 4 km passes: 200 correlation lengths each, one GSTools call per row
    x = np.arange(0.0, 4000.0, 1.0)
    rho, w = realise_soil(soil, x, batch=4, rng=np.random.default_rng(0))
    return x, rho, w


def test_point_statistics(soil, long_lines):
    _x, rho, w = long_lines
    # variance of a 1-D spatial mean over length T with integral scale L: sd^2 * 2 L / T (T = 16 km)
    se = soil.bulk_density_sd * np.sqrt(2 * soil.bulk_density_corr_length / 16000.0)
    assert rho.mean() == pytest.approx(soil.bulk_density_mean, abs=4 * se)
    assert rho.std() == pytest.approx(soil.bulk_density_sd, rel=0.12)
    se_w = soil.moisture_sd * np.sqrt(2 * soil.moisture_corr_length / 16000.0)
    assert w.mean() == pytest.approx(soil.moisture_mean, abs=4 * se_w)


def test_correlation_length(soil, long_lines):
    # Gaussian covariance with integral scale L: rho(r) = exp(-pi/4 (r/L)^2); at r = L -> 0.456
    _x, rho, _w = long_lines
    lag = int(soil.bulk_density_corr_length)  # 1 m spacing
    a = (rho - rho.mean(axis=1, keepdims=True))
    r = np.sum(a[:, :-lag] * a[:, lag:]) / np.sqrt(np.sum(a[:, :-lag] ** 2) * np.sum(a[:, lag:] ** 2))
    assert r == pytest.approx(np.exp(-np.pi / 4), abs=0.1)
    # and the rows are independent realisations
    # (4000 m / 20 m gives ~100 independent pieces: sd of r ~0.1, so 3.5 sigma)
    assert abs(np.corrcoef(rho[0], rho[1])[0, 1]) < 0.35


def test_2d_and_grid_shapes(soil):
    rng = np.random.default_rng(2)
    rho, w = realise_soil(soil, np.arange(5.0), np.arange(5.0), batch=3, rng=rng)
    assert rho.shape == w.shape == (3, 5)
    rho, w = realise_soil_grid(soil, np.arange(10.0), np.arange(4.0), rng=rng)
    assert rho.shape == (4, 10)


def test_zero_variance_gives_mean(soil):
    flat = replace(soil, bulk_density_sd=0.0)
    rho, _ = realise_soil(flat, np.linspace(0, 10, 7), batch=2, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(rho, soil.bulk_density_mean)


def test_draught_closed_form(soil):
    # at the reference depth rho(d) = rho_ref; illustrative model gives 2.4975 kN at (1.5, 15 %, 15 cm)
    assert draught_n(soil, 1.5, 15.0, soil.reference_depth) == pytest.approx(2497.5)
    # 5 cm deeper: rho + 0.5*0.05 = 1.525; D = -6 + 7.625 - 1.5 + 0.0111*400 = 4.565 kN
    assert bulk_density_at_depth(soil, 1.5, 0.20) == pytest.approx(1.525)
    assert draught_n(soil, 1.5, 15.0, 0.20) == pytest.approx(4565.0)
    # out of the soil: no draught
    np.testing.assert_array_equal(draught_n(soil, 1.5, 15.0, np.array([0.0, -0.02, 0.01])), 0.0)
    assert vertical_force_n(np.array([1000.0]), soil)[0] == pytest.approx(300.0)


def test_moisture_sd_check(soil):
    with pytest.raises(ConfigError, match="moisture_sd"):
        replace(soil, moisture_sd=20.0)


def test_line_draws_have_the_field_statistics():
    # Exponential covariance (the preset's): mean, variance and correlation exp(-r / l) at a lag r
    from subsoil.plant.field import load_field
    from subsoil.plant.soil import realise_soil_line

    soil = load_field("field-a").soil
    assert soil.covariance == "exponential"
    rng = np.random.default_rng(7)
    dx, n, lag = 0.5, 41, 10
    draws = np.array([realise_soil_line(soil, 0.0, dx, n, rng=rng)[0] for _ in range(4000)])
    assert draws.mean() == pytest.approx(soil.bulk_density_mean, abs=3 * soil.bulk_density_sd / np.sqrt(4000))
    assert draws.std() == pytest.approx(soil.bulk_density_sd, rel=0.05)
    r = np.corrcoef(draws[:, 0], draws[:, lag])[0, 1]
    assert r == pytest.approx(np.exp(-lag * dx / soil.bulk_density_corr_length), abs=0.05)
    flat = replace(soil, bulk_density_sd=0.0)
    rho, _ = realise_soil_line(flat, 0.0, dx, n, rng=rng)
    np.testing.assert_array_equal(rho, soil.bulk_density_mean)


def test_gaussian_line_draws_and_long_lines():
    from subsoil.plant.field import load_field
    from subsoil.plant.soil import realise_soil_line

    soil = replace(load_field("field-a").soil, covariance="gaussian")
    rng = np.random.default_rng(3)
    draws = np.array([realise_soil_line(soil, 0.0, 0.5, 21, rng=rng)[0] for _ in range(3000)])
    assert draws.std() == pytest.approx(soil.bulk_density_sd, rel=0.05)
    # GSTools' Gaussian with integral scale l: exp(-pi/4 (r/l)^2)
    r = np.corrcoef(draws[:, 0], draws[:, 10])[0, 1]
    assert r == pytest.approx(np.exp(-np.pi / 4 * (5.0 / soil.bulk_density_corr_length) ** 2), abs=0.05)
    # a 10 km pass: linear cost and memory for the exponential covariance
    rho, w = realise_soil_line(load_field("field-a").soil, 0.0, 0.25, 40_000, rng=rng)
    assert rho.shape == w.shape == (40_000,) and np.all(np.isfinite(rho))
