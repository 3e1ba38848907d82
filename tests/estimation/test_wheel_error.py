"""The wheel's correlated error: its Gauss-Markov model, its identification from passes, its preset
tables, and the filter on a model that has it (white innovations, honest intervals)."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov
from scipy.stats import chi2

from importlib import resources
from subsoil.errors import ConfigError, DataError
from subsoil.estimation.kalman import TineEstimator
from subsoil.estimation.model import TineModel, gauss_markov, tine_model
from subsoil.estimation.noise_id import fit_wheel_error, wheel_error
from subsoil.estimation.settings import WheelErrorMA, WheelErrorParams, load_estimation
from subsoil.estimation.whiteness import ljung_box
from subsoil.machine import load_machine
from subsoil.plant.field import load_field


def _draw(params: WheelErrorParams, dx, n, fields, rng):
    F, g, S = gauss_markov(params, dx)
    e = rng.multivariate_normal(np.zeros(len(g)), S, size=fields)
    out = np.empty((fields, n))
    for k in range(n):
        out[:, k] = e[:, -1]
        e = e @ F.T + rng.standard_normal((fields, 1)) * g
    return out + params.white_sd * rng.standard_normal((fields, n))


@pytest.mark.parametrize("order", [1, 2])
def test_gauss_markov_has_the_identified_sd_and_correlation(order):
    p = WheelErrorParams(sd=0.002, length=0.2, order=order, white_sd=1e-4)
    F, g, S = gauss_markov(p, 0.02)
    assert math.isclose(math.sqrt(S[-1, -1]), 0.002, rel_tol=1e-12)
    np.testing.assert_allclose(solve_discrete_lyapunov(F, np.outer(g, g)), S, rtol=1e-10, atol=1e-18)
    if order == 1:  # the first-order process's autocorrelation is exp(-lag / length)
        np.testing.assert_allclose(np.linalg.matrix_power(F, 10)[0, 0], math.exp(-0.2 / 0.2), rtol=1e-12)


@pytest.mark.parametrize("order", [1, 2])
def test_fit_recovers_the_parameters_of_a_drawn_error(order):
    true = WheelErrorParams(sd=0.002, length=0.15, order=order, white_sd=0.0008)
    e = _draw(true, 0.0167, 4000, 12, np.random.default_rng(3))
    fit = fit_wheel_error(e, 0.0167, order=order)
    assert fit.params.order == order
    assert fit.params.sd == pytest.approx(0.002, rel=0.1)
    assert fit.params.length == pytest.approx(0.15, rel=0.15)
    assert fit.params.white_sd == pytest.approx(0.0008, rel=0.15)


def test_wheel_error_is_reading_minus_the_ground_the_tine_meets():
    # a synthetic pass: the tine's record gives the surface; the frame pitches; the wheel reads 1 mm high
    fs, v, ahead = 30.0, 0.5, 0.5
    t = np.arange(900) / fs
    x = v * t
    surface = 0.01 * np.sin(2 * np.pi * x / 3.0)[None, :]
    pitch = 0.002 * np.cos(t)[None, :]
    tine = (-0.15 + 0.003 * np.sin(0.7 * t))[None, :]
    truth = 0.01 * np.sin(2 * np.pi * (x + ahead) / 3.0) - tine - ahead * pitch
    passes = SimpleNamespace(t_s=t, x_m=x, surface_m=surface, tine_height_m=tine, frame_pitch_rad=pitch,
                             depth_measured_m=truth + 0.001)
    e = wheel_error(passes, ahead, skip_s=5.0)
    assert e.shape == (1, int(np.sum((t >= 5.0) & (x + ahead <= x[-1]))))
    np.testing.assert_allclose(e, 0.001, atol=1e-12)
    with pytest.raises(DataError, match="too short to see the tine reach the wheel's point 40 m ahead"):
        wheel_error(passes, 40.0)


def test_preset_tables_per_field_and_checked_whole(tmp_path):
    a = load_estimation(field="field-a")
    assert a.wheel_error is not None and a.field == "field-a"
    assert load_estimation(field="my-field").wheel_error is None  # no table: the white wheel_noise
    assert load_estimation().wheel_error is None
    text = str(resources.files("subsoil") / "presets" / "estimation" / "default.toml")
    lags_text = str(resources.files("subsoil") / "presets" / "estimation" / "earlier.toml")
    bad = tmp_path / "est.toml"
    src = open(lags_text).read().replace('order = { value = 2, unit = "1"', 'order = { value = 3, unit = "1"', 1)
    bad.write_text(src)
    with pytest.raises(ConfigError, match=r"'wheel_error\.field-a\.order': must be <= 2, got 3"):
        load_estimation(bad)
    # the shipped tables are moving averages, the earlier preset's Gauss-Markov lags
    assert isinstance(a.wheel_error, WheelErrorMA) and len(a.wheel_error.ground_weights) == 3
    lags = load_estimation("earlier", field="field-a").wheel_error
    assert isinstance(lags, WheelErrorParams) and lags.order == 2
    even = tmp_path / "even.toml"
    even.write_text(open(text).read().replace("ground_weights = { value = [0.0957, 0.858, 0.0453]",
                                              "ground_weights = { value = [0.0957, 0.858]", 1))
    with pytest.raises(ConfigError, match="'ground_weights' needs an odd number"):
        load_estimation(even)
    none = tmp_path / "none.toml"
    none.write_text(open(text).read().replace('inputs = { value = ["wheel", "hitch", "imu"]',
                                              'inputs = { value = ["hitch", "imu"]'))
    with pytest.raises(ConfigError, match="'inputs' must name a depth sensor"):
        load_estimation(none)


def _gate_off(model):
    return dataclasses.replace(model, rows={k: tuple(dataclasses.replace(r, gate=None) for r in v)
                                            for k, v in model.rows.items()})


def test_filter_with_the_error_state_is_white_and_honest_on_its_own_model():
    params = dataclasses.replace(load_estimation(), wheel_error=WheelErrorParams(sd=0.005, length=0.5, order=2,
                                                                                 white_sd=0.0005))
    model = _gate_off(tine_model(load_machine(), load_field("field-a"), speed_m_s=0.5, fs=10.0, setpoint_m=0.15,
                                 params=params, sensors=("wheel", "hitch", "imu")))
    assert [lab for lab in model.labels if lab.startswith("wheel_error")] == ["wheel_error0", "wheel_error1"]
    assert set(model.dynamic) >= {model.labels.index("wheel_error1")}
    # the JSON round trip keeps the error state's full prior covariance
    again = TineModel.from_json(model.to_json())
    np.testing.assert_array_equal(again.P0, model.P0)
    rng = np.random.default_rng(12)
    batch, n = 32, 600  # 32 fields: the errors are correlated over many samples, 16 leave the share loose (0.95-0.97)
    x = rng.multivariate_normal(np.zeros(model.n), model.P0, size=batch)
    chol = np.linalg.cholesky(model.W)
    est = TineEstimator(model, batch)
    err, sd, ys, us = [], [], [], []
    for _ in range(n):
        y = {}
        for name, rows in model.rows.items():
            vals = [x @ r.c + r.offset + np.sqrt(r.r) * rng.standard_normal(batch) for r in rows]
            y[name] = vals[0] if len(vals) == 1 else np.column_stack(vals)
        u = model.v_nominal + 0.3 * rng.standard_normal(batch)
        ys.append(y), us.append(u)
        est.update(y)
        err.append(est.depth() - (x @ model.depth_row + model.setpoint))
        sd.append(np.sqrt(est.depth_variance()))
        est.predict(u)
        x = x @ model.A.T + (u - model.v_nominal)[:, None] * model.B + (rng.standard_normal((batch, chol.shape[0])) @ chol.T) @ model.Gw.T
    inside = np.abs(np.array(err)[60:]) <= 1.96 * np.array(sd)[60:, None]
    assert 0.93 <= inside.mean() <= 0.97
    nu = est.normalised_innovations("wheel")[60:]
    p = np.array([ljung_box(nu[:, i], 20)[1] for i in range(batch)])
    assert np.sum(p < 0.01) <= 1 and p.min() > 1e-3, p
    # the same data through a filter that takes the error for white noise: coloured innovations
    white = _gate_off(tine_model(load_machine(), load_field("field-a"), speed_m_s=0.5, fs=10.0, setpoint_m=0.15,
                                 params=dataclasses.replace(params, wheel_error=None,
                                                            wheel_noise=math.hypot(0.005, 0.0005)),
                                 sensors=("wheel", "hitch", "imu")))
    assert white.n == model.n - 2
    other = TineEstimator(white, batch)
    for y, u in zip(ys, us):
        other.update(y)
        other.predict(u)
    nu = other.normalised_innovations("wheel")[60:]
    # pooled over the fields: the sum of their Q is chi^2 with 20 x batch degrees of freedom if white
    q = sum(ljung_box(nu[:, i], 20)[0] for i in range(batch))
    assert chi2.sf(q, 20 * batch) < 1e-6


def _default_text() -> str:
    return (resources.files("subsoil") / "presets" / "estimation" / "default.toml").read_text()


def test_the_grounds_weights_keep_their_sum_and_centroid_at_any_spacing_and_move_continuously():
    from subsoil.estimation.model import wheel_weights

    err = load_estimation(field="field-b").wheel_error
    k = np.asarray(err.ground_weights)
    centroid = float(np.dot(np.arange(-1, 2) * err.lag_spacing, k))  # m, the wheel's effective point

    def moments(dx):
        w = wheel_weights(err, dx)
        return sum(w.values()), sum(m * dx * v for m, v in w.items()), w

    for factor in (0.3, 0.5, 0.99, 1.0001, 1.01, 1.7, 3.0):
        total, c, _ = moments(factor * err.lag_spacing)
        assert total == pytest.approx(k.sum(), rel=1e-12) and c == pytest.approx(centroid, abs=1e-12)
    # a hair either side of the identification's spacing: the same weights, not a point reading
    _, _, exact = moments(err.lag_spacing)
    _, _, above = moments(1.0001 * err.lag_spacing)
    for m, v in exact.items():
        assert above.get(m, 0.0) == pytest.approx(v, abs=1e-3)


@pytest.mark.parametrize(("old", "new", "message"), [
    ("ground_weights = { value = [0.0957, 0.858, 0.0453]", "ground_weights = { value = [0.0, 0.0, 0.0]",
     "'ground_weights' sum to 0"),
    ("ground_weights = { value = [0.0957, 0.858, 0.0453]", "ground_weights = { value = [1.0, -2.0, 1.0]",
     "'ground_weights' sum to 0"),
    ("[wheel_error.field-a]", "[wheel_eror.field-a]", r"unknown section '\[wheel_eror\]' \(did you mean 'wheel_error'\?\)"),
    ("[estimation]", "[estimation]\nfield = { value = 1, unit = \"\", source = \"assumed\" }", "unknown key 'estimation.field'"),
])
def test_an_estimation_preset_that_would_mislead_the_filter_is_refused_in_one_line(tmp_path, old, new, message):
    text = _default_text()
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=message):
        load_estimation(bad)


def test_a_lag_spacing_in_the_wrong_unit_is_refused(tmp_path):
    text = _default_text()
    i = text.index("lag_spacing = { value = ") + len("lag_spacing = { value = ")
    j = text.index(",", i)
    bad = tmp_path / "mm.toml"
    bad.write_text(text[:i] + "16.6667" + text[j:])  # millimetres written as metres: 60 000 states
    with pytest.raises(ConfigError, match=r"lag_spacing'.*must be <= 1"):
        load_estimation(bad)


@pytest.mark.parametrize("field", ["field-a", "field-b"])
def test_the_moving_average_has_the_identified_autocovariance_and_is_minimum_phase(field):
    from subsoil.estimation.model import moving_average

    err = load_estimation(field=field).wheel_error
    h = moving_average(err, err.lag_spacing)
    r = np.asarray(err.autocovariance)
    got = np.array([h[: h.size - j] @ h[j:] for j in range(r.size)])  # e = h * w: its autocovariance
    np.testing.assert_allclose(got, r, rtol=0, atol=1e-9 * r[0])
    # minimum phase: every zero of h(z) inside the unit circle (the causal factor the filter can run)
    assert np.all(np.abs(np.roots(h)) < 1.0 + 1e-6)
