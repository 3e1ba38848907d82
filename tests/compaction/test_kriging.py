"""Kriging: the neighbourhood estimator is GSTools' ordinary kriging, the variogram fit finds the range,
the variance behaves, IDW takes over (with a warning) for tiny surveys."""

import dataclasses

import gstools as gs
import numpy as np
import pytest

from subsoil.compaction.kriging import fit_variogram, idw_points, krige_grid, krige_points


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 50, 120), rng.uniform(0, 30, 120)
    model = gs.Exponential(dim=2, var=0.01, len_scale=10.0, nugget=0.002)
    z = gs.SRF(model, mean=1.5, seed=3)((x, y))
    return x, y, z, model


def test_full_neighbourhood_equals_gstools_ordinary(data):
    x, y, z, model = data
    rng = np.random.default_rng(1)
    tx, ty = rng.uniform(0, 50, 40), rng.uniform(0, 30, 40)
    est, var = krige_points(x, y, z, tx, ty, model, neighbours=len(z))
    ref = gs.krige.Ordinary(model, (x, y), z, exact=False, cond_err="nugget")
    ref_est, ref_var = ref((tx, ty))
    np.testing.assert_allclose(est, ref_est, atol=1e-10)
    # GSTools' variance is that of a new *measurement* (adds the nugget); ours is of the smooth field
    np.testing.assert_allclose(var + model.nugget, ref_var, atol=1e-10)


def test_variance_grows_away_from_data_and_is_bounded(data):
    x, y, z, model = data
    _, var_near = krige_points(x, y, z, x[:5] + 0.01, y[:5], model, 32)
    _, var_far = krige_points(x, y, z, np.array([200.0]), np.array([200.0]), model, 32)
    assert np.all(var_near < 0.5 * model.var)
    # far from every sample the estimate is the local mean: variance C(0) + Var(mean) > sill
    assert var_far[0] > model.var


def test_variogram_fit_recovers_range(mapping):
    # one realisation of a 200 m field holds ~100 ranges' worth of information: single fits scatter by
    # tens of percent, so the median of five is held to 35 %
    scales, nuggets = [], []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        x, y = rng.uniform(0, 200, 1500), rng.uniform(0, 200, 1500)
        true = gs.Exponential(dim=2, var=0.01, len_scale=15.0)
        z = gs.SRF(true, seed=seed + 5)((x, y)) + 0.03 * rng.standard_normal(x.size)  # nugget 9e-4
        v = fit_variogram(x, y, z, mapping.kriging)
        assert v.r2 > 0.85
        scales.append(v.model.integral_scale)
        nuggets.append(v.model.nugget)
    assert np.median(scales) == pytest.approx(15.0, rel=0.35)
    assert 3e-4 < np.median(nuggets) < 3e-3


def test_idw_below_threshold_warns_and_is_exact(mapping):
    x = np.array([0.0, 10.0, 0.0, 10.0])
    y = np.array([0.0, 0.0, 10.0, 10.0])
    z = np.array([1.4, 1.5, 1.6, 1.7])
    g = krige_grid(x, y, z, 5.0, mapping.kriging)
    assert g.method == "idw" and "only 4 samples (< 30)" in g.warnings[0]
    assert np.all(np.isnan(g.variance))
    assert idw_points(x, y, z, x[1:2], y[1:2], 2.0, 32)[0] == pytest.approx(1.5)
    # the centre is equidistant from all four: their mean
    assert idw_points(x, y, z, np.array([5.0]), np.array([5.0]), 2.0, 32)[0] == pytest.approx(1.55)


def test_grid_orientation_and_extrapolation_mask(data, mapping):
    x, y, z, model = data
    k = dataclasses.replace(mapping.kriging, max_extrapolation=3.0)
    g = krige_grid(x, y, z, 2.0, k, bounds=(0.0, 0.0, 80.0, 30.0))
    assert g.y_m[0] > g.y_m[-1]  # row 0 is north (GeoTIFF order)
    assert np.all(np.isnan(g.value[:, g.x_m > 60]))  # no data east of 50 m
    # the map returns its own values at cell centres
    iy, ix = 3, 4
    assert g.sample(g.x_m[ix], g.y_m[iy]) == g.value[iy, ix]


def test_the_preset_lists_the_candidate_models(data, mapping):
    x, y, z, _ = data
    only = {name: fit_variogram(x, y, z, dataclasses.replace(mapping.kriging, models=(name,)))
            for name in ("exponential", "spherical", "gaussian")}
    assert all(v.name == name for name, v in only.items())
    every = fit_variogram(x, y, z, dataclasses.replace(mapping.kriging, models=tuple(only)))
    assert every.r2 == max(v.r2 for v in only.values()) and every.name == max(only, key=lambda n: only[n].r2)
    assert "gaussian" not in mapping.kriging.models


def test_default_models_keep_narrow_lanes_that_the_gaussian_model_smooths_away(mapping):
    # survey lines 6 m apart sampled every 0.5 m over a smooth field crossed by 3 m wide wheel-track
    # lanes (the survey twin's zones), mapped from the noise-free values: the Gaussian model takes the
    # lanes for nugget and smooths them out, the rough-at-origin default keeps them
    xs = np.arange(0.25, 100.0, 0.5)
    ys = np.arange(3.0, 60.0, 6.0)
    px, py = (a.ravel() for a in np.meshgrid(xs, ys))
    gx, gy = (a.ravel() for a in np.meshgrid(np.arange(0.5, 100.0, 1.0), np.arange(0.5, 60.0, 1.0)))
    smooth = gs.SRF(gs.Gaussian(dim=2, var=0.08**2, len_scale=20.0), mean=1.5, seed=11)
    lanes = np.array([25.1, 26.9, 49.1, 50.9, 73.1, 74.9])

    def truth(x, y):
        d = np.min(np.abs(np.asarray(x)[:, None] - lanes), axis=1)
        return smooth((x, y)) + 0.08 * np.where(d < 1.5, 0.5 * (1 + np.cos(np.pi * d / 1.5)), 0.0)

    z, want = truth(px, py), truth(gx, gy)
    rmse = {}
    for label, models in (("default", mapping.kriging.models), ("gaussian", ("gaussian",))):
        k = dataclasses.replace(mapping.kriging, models=models)
        est, _ = krige_points(px, py, z, gx, gy, fit_variogram(px, py, z, k).model, k.neighbours)
        rmse[label] = float(np.sqrt(np.mean((est - want) ** 2)))
    assert rmse["default"] < 0.75 * rmse["gaussian"], rmse
