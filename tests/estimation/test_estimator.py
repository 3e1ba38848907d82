"""The tine-depth Kalman filter on data drawn from its own model: white innovations, honest intervals;
on a wrong model neither holds; no depth sensor is one clear error."""

import dataclasses

import numpy as np
import pytest

from subsoil.errors import ModelError
from subsoil.estimation.kalman import TineEstimator
from subsoil.estimation.model import tine_model
from subsoil.estimation.settings import load_estimation
from subsoil.estimation.whiteness import ljung_box
from subsoil.machine import load_machine
from subsoil.plant.field import load_field

SENSORS = ("wheel", "ultrasonic", "hitch", "imu")


def _model(params=None, sensors=SENSORS, fs=10.0):
    # 10 Hz keeps the ground line short (fast tests); the filter is the same at any rate
    return tine_model(load_machine(), load_field("field-a"), speed_m_s=0.5, fs=fs, setpoint_m=0.15,
                      params=params or load_estimation(), sensors=sensors)


def _simulate(truth, n, batch, rng):
    """States and readings drawn from the model itself, with a random command."""
    x = rng.multivariate_normal(np.zeros(truth.n), truth.P0, size=batch)
    chol = np.linalg.cholesky(truth.W)
    states, readings, commands = [], [], []
    for _ in range(n):
        y = {}
        for name, rows in truth.rows.items():
            vals = [x @ r.c + r.offset + np.sqrt(r.r) * rng.standard_normal(batch) for r in rows]
            y[name] = vals[0] if len(vals) == 1 else np.column_stack(vals)
        u = truth.v_nominal + 0.3 * rng.standard_normal(batch)
        states.append(x.copy()), readings.append(y), commands.append(u)
        x = x @ truth.A.T + (u - truth.v_nominal)[:, None] * truth.B + (rng.standard_normal((batch, chol.shape[0])) @ chol.T) @ truth.Gw.T
    return states, readings, commands


def _run(filter_model, truth, n=600, batch=8, seed=4):
    rng = np.random.default_rng(seed)
    states, readings, commands = _simulate(truth, n, batch, rng)
    est = TineEstimator(filter_model, batch)
    err, sd = [], []
    for x, y, u in zip(states, readings, commands):
        est.update(y)
        err.append(est.depth() - (x @ truth.depth_row + truth.setpoint))
        sd.append(np.sqrt(est.depth_variance()))
        est.predict(u)
    return est, np.array(err), np.array(sd)


def _gate_off(model):
    return dataclasses.replace(model, rows={k: tuple(dataclasses.replace(r, gate=None) for r in v)
                                            for k, v in model.rows.items()})


def test_innovations_white_and_intervals_honest_on_its_own_model():
    model = _gate_off(_model())
    est, err, sd = _run(model, model, batch=16)
    inside = np.abs(err[60:]) <= 1.96 * sd[60:, None]
    assert 0.93 <= inside.mean() <= 0.97
    nu = est.normalised_innovations("wheel")[60:]
    p = np.array([ljung_box(nu[:, i], 20)[1] for i in range(nu.shape[1])])
    # white at the 1 % level: of 16 white fields three or more below 1 % has probability 0.05 %
    assert np.sum(p < 0.01) <= 2 and p.min() > 1e-4, p
    assert abs(np.nanstd(nu) - 1.0) < 0.05


def test_wrong_noise_model_fails_both():
    truth = _gate_off(_model())
    p = load_estimation()
    wrong = _gate_off(_model(dataclasses.replace(p, wheel_noise=p.wheel_noise / 20, ultrasonic_noise=p.ultrasonic_noise / 20)))
    est, err, sd = _run(wrong, truth)
    inside = np.abs(err[60:]) <= 1.96 * sd[60:, None]
    assert inside.mean() < 0.8
    nu = est.normalised_innovations("wheel")[60:]
    assert np.nanstd(nu) > 2.0


def test_imu_makes_the_tine_depth_better_known():
    with_imu = TineEstimator(_model(sensors=("wheel", "imu"), fs=30.0), 1)
    wheel = TineEstimator(_model(sensors=("wheel",), fs=30.0), 1)
    for est in (with_imu, wheel):
        for _ in range(300):  # P does not depend on the values read
            est.update({name: np.zeros((1, len(rows))) for name, rows in est.model.rows.items()})
            est.predict(5.0)
    assert with_imu.depth_variance() < 0.25 * wheel.depth_variance()


def test_gate_rejects_an_early_echo_only():
    model = _model(sensors=("wheel", "ultrasonic"))
    est = TineEstimator(model, 3)
    sd = np.sqrt(model.rows["ultrasonic"][0].c @ est.P @ model.rows["ultrasonic"][0].c + model.rows["ultrasonic"][0].r)
    est.update({"wheel": np.full(3, 0.15), "ultrasonic": 0.15 + sd * np.array([0.0, 2.0, -2.0])})
    nu = est.normalised_innovations("ultrasonic")[0]
    assert np.isfinite(nu[0]) and np.isnan(nu[1]) and np.isfinite(nu[2])  # gate_echo 1.5 above, 3 below


def test_no_depth_sensor_is_one_line_error():
    with pytest.raises(ModelError, match="^the tine's depth is not observable without a depth sensor: give the wheel or the ultrasonic$"):
        _model(sensors=("hitch", "imu"))
    with pytest.raises(ModelError, match="unknown estimator input 'sonar'"):
        _model(sensors=("wheel", "sonar"))


def test_ljung_box_rejects_a_coloured_series():
    rng = np.random.default_rng(0)
    e = rng.standard_normal(2000)
    assert ljung_box(e, 20)[1] > 0.01
    assert ljung_box(np.convolve(e, [1.0, 0.6])[:2000], 20)[1] < 1e-6


def test_offsets_from_the_first_reading_and_the_preview():
    model = _model(sensors=("wheel", "imu", "gnss"))
    est = TineEstimator(model, 2)
    est.update({"wheel": np.full(2, 0.15), "imu": np.array([[0.01, 0.0], [-0.02, 0.0]]), "gnss": np.array([123.4, 56.7])})
    lab = model.labels
    np.testing.assert_allclose(est.x[:, lab.index("pitch_bias")], [0.01, -0.02], atol=1e-12)
    np.testing.assert_allclose(est.x[:, lab.index("gnss_offset")], [123.4, 56.7], atol=1e-9)
    assert np.all(est.normalised_innovations("pitch")[0] == 0) and np.all(est.normalised_innovations("altitude")[0] == 0)
    # the preview: one cell per dx from the tine to the front axle, at the set depth on level ground
    ahead, depth = est.preview()
    assert ahead[0] == 0 and np.allclose(np.diff(ahead), model.dx) and depth.shape == (2, ahead.size)
    np.testing.assert_allclose(depth, 0.15, atol=1e-9)


def test_a_reading_takes_its_gain_out_of_the_covariance_and_leaves_the_models_prior_alone():
    model = _gate_off(_model())
    prior = model.P0.copy()
    est = TineEstimator(model, batch=2)  # the first reading updates the prior's copy itself
    P = est.P.copy()
    row = model.rows["wheel"][0]
    pc = P @ row.c
    s = float(row.c @ pc) + row.r
    est.update({"wheel": np.array([0.151, 0.149])})
    want = P - np.outer(pc, pc) / s  # the Kalman update of one scalar row, symmetric
    np.testing.assert_allclose(est.P, 0.5 * (want + want.T), rtol=0, atol=1e-15 * np.abs(P).max())
    np.testing.assert_array_equal(est.P, est.P.T)  # symmetrised at the end of the sample
    np.testing.assert_array_equal(model.P0, prior)  # the in-place update never reaches the prior
    est.reset()
    np.testing.assert_array_equal(est.P, prior)


def test_the_rear_tyre_in_the_front_track_needs_the_longer_rear_patch():
    from subsoil.estimation.model import rear_kernel

    k = rear_kernel((0.30, 0.45), 1.0 / 60)  # the shipped tyres: front 0.30 m, rear 0.45 m
    assert k.sum() == pytest.approx(1.0, abs=0.01)  # a smoothing of the front's part: unit gain at DC
    with pytest.raises(ModelError, match="needs the rear contact patch longer than the front's"):
        rear_kernel((0.45, 0.30), 1.0 / 60)
