"""LQG with preview: the LQR gain against python-control, the predicted statistics, the weight for a
target activity, the controller JSON round trip and the errors."""

import dataclasses
import json

import control
import numpy as np
import pytest

from subsoil.cli import main
from subsoil.controllers.factory import from_json
from subsoil.controllers.lqg import LQGController
from subsoil.design.lqg import (design_lqg, full_information_statistics, lqg_gain, lqg_statistics, lqr_gain,
                                weight_for_activity)
from subsoil.errors import ModelError, SpecError
from subsoil.estimation.model import tine_model
from subsoil.estimation.settings import load_estimation, load_lqg_params
from subsoil.machine import load_machine
from subsoil.plant.field import load_field


def _model_b(sensors=("wheel", "hitch", "imu"), fs=10.0):
    # 10 Hz: a short ground line, so the Riccati and Lyapunov solutions take milliseconds
    return tine_model(load_machine(), load_field("field-b"), speed_m_s=6 / 3.6, fs=fs, setpoint_m=0.15,
                      params=load_estimation(), sensors=sensors)


@pytest.fixture(scope="module")
def setup():
    return load_machine(), load_field("field-b"), _model_b()


def test_lqr_gain_matches_dlqr():
    A = np.array([[1.0, 0.1], [0.0, 0.9]])
    B = np.array([0.0, 0.1])
    Q = np.diag([1.0, 0.1])
    K = lqr_gain(A, B, Q, 0.5)
    K_ref, _, _ = control.dlqr(A, B.reshape(-1, 1), Q, 0.5)
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)


def test_weights_that_are_not_positive_or_leave_the_loop_unstable():
    A = np.array([[1.0, 0.1], [0.0, 0.9]])
    B = np.array([0.0, 0.1])
    with pytest.raises(SpecError, match="^the input weight must be a positive number, got 0.0$"):
        lqr_gain(A, B, np.eye(2), 0.0)
    with pytest.raises(SpecError, match="^the speed weight must be a positive number of s\\^2, got -1.0$"):
        lqg_gain(_model_b(), load_lqg_params(), -1.0)
    # an unstable mode the input cannot reach: no stabilising gain for any weight
    with pytest.raises(ModelError, match="^no LQR gain for input weight 1"):
        lqr_gain(np.diag([1.2, 0.5]), np.array([0.0, 1.0]), np.eye(2), 1.0)


def test_more_speed_weight_less_activity_more_variance(setup):
    _, _, model = setup
    p = load_lqg_params()
    soft, stiff = (lqg_statistics(model, *lqg_gain(model, p, w)) for w in (1.0, 0.01))
    assert soft["speed_ms"] < stiff["speed_ms"]
    assert soft["depth_variance_m2"] > stiff["depth_variance_m2"]
    # the filter's error does not depend on the gain (separation)
    assert soft["estimate_variance_m2"] == pytest.approx(stiff["estimate_variance_m2"], rel=1e-6)
    # perfect knowledge of state and ground is the better limit at the same weight
    full = full_information_statistics(model, p, 0.01)
    assert full["depth_variance_m2"] < stiff["depth_variance_m2"]


def test_weight_for_a_target_activity():
    model = _model_b(("wheel",))
    p = load_lqg_params()
    target = 0.02**2  # inside the sweep's range on field B with the wheel alone (13-63 mm/s)
    rho = weight_for_activity(model, target, p)
    got = lqg_statistics(model, *lqg_gain(model, p, rho))["speed_ms"]
    assert got == pytest.approx(target, rel=1e-3)
    with pytest.raises(SpecError, match="outside what speed weights"):
        weight_for_activity(model, 10.0, p)


def test_controller_json_round_trip_and_level_ground(setup):
    machine, field, _ = setup
    obj = json.loads(json.dumps(design_lqg(machine, field, speed_m_s=6 / 3.6, fs=10.0, setpoint_m=0.15,
                                           sensors=("wheel",), speed_weight=0.05)))
    c = from_json(obj)
    assert isinstance(c, LQGController)
    # at the set depth on level ground nothing moves: the command stays nominal
    for _ in range(50):
        v = c.step(np.full(4, 0.15), 0.15, 0.1)
    np.testing.assert_allclose(v, machine.hitch.v_nominal, atol=1e-9)
    # reading 20 mm deep for a while: the hitch is lifted (above nominal), within its range
    for _ in range(60):
        v = c.step(np.full(4, 0.17), 0.15, 0.1)
    assert np.all(v > machine.hitch.v_nominal) and np.all(v <= machine.hitch.v_max)


def test_bad_lqg_json_is_exit_2(tmp_path, capsys):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"type": "lqg", "fs": 30.0, "limits": {"v_min": 0.0, "v_max": 10.0}}))
    assert main(["trial", "--controller", str(path), "--runs", "1", "--length", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("an 'lqg' controller needs 'model' (the estimator's) and 'gain'")


def test_lqg_on_its_own_model_meets_its_prediction():
    """The run-time LQG (estimator, gain, integrator, hitch limits) on data drawn from its design model:
    the true depth's variance and the tool speed's mean square are the Lyapunov predictions.

    The prediction takes the offsets as known; with the rear tyre in the front one's track (the shipped
    model) the tyres' heights at the start are offsets the filter learns over the pass, and its tool
    speed runs ~10 % under the prediction (0.89-0.91 on seeds 2-3), so the model here has the rear
    tyre on a track of its own, whose offsets are the IMU's and GNSS's only."""
    machine, field = load_machine(), load_field("field-b")
    obj = design_lqg(machine, field, speed_m_s=6 / 3.6, fs=10.0, setpoint_m=0.15, sensors=("wheel", "hitch"),
                     speed_weight=0.2, estimation=dataclasses.replace(load_estimation(), rear_tyre_track="own"))
    c = from_json(obj)
    model = c.model
    rng = np.random.default_rng(2)
    batch, n, skip = 10, 3000, 100
    x = np.zeros((batch, model.n))
    chol = np.linalg.cholesky(model.W)
    lower, upper = model.hitch_bounds
    depth, speed = [], []
    for _ in range(n):
        c.observe({name: x @ r.c + r.offset + np.sqrt(r.r) * rng.standard_normal(batch)
                   for name, (r,) in model.rows.items()})
        u = c.step(np.zeros(batch), 0.15, 0.1)
        depth.append(x @ model.depth_row)
        speed.append(model.tool_row[0] * x[:, 1])
        x = x @ model.A.T + (u - model.v_nominal)[:, None] * model.B + (rng.standard_normal((batch, chol.shape[0])) @ chol.T) @ model.Gw.T
        x[:, :2] = np.clip(x[:, :2], lower, upper)
    predicted = lqg_statistics(model, np.array(obj["gain"]), obj["integral_gain"])
    assert np.var(np.array(depth)[skip:]) == pytest.approx(predicted["depth_variance_m2"], rel=0.1)
    assert np.mean(np.array(speed)[skip:] ** 2) == pytest.approx(predicted["speed_ms"], rel=0.1)


def test_design_command_lqg(tmp_path, capsys):
    out = tmp_path / "lqg.json"
    assert main(["design", "--controller", "lqg", "--field", "field-b", "--speed", "1.6667", "--fs", "10",
                 "--sensors", "wheel,hitch", "--out", str(out)]) == 0
    from subsoil.controllers.factory import load_controller

    c = load_controller(out)
    assert isinstance(c, LQGController) and c.model.sensors == ("wheel", "hitch") and c.fs == 10.0
    capsys.readouterr()
    assert main(["design", "--controller", "lqg", "--sensors", "hitch,imu"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "subsoil design: error: the tine's depth is not observable without a depth sensor: give the wheel or the ultrasonic")


def test_design_command_lqg_models_the_wheel_error_identified_on_the_field(tmp_path, capsys):
    out = tmp_path / "lqg.json"
    assert main(["design", "--controller", "lqg", "--field", "field-b", "--speed", "1.6667", "--fs", "10",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    from subsoil.controllers.factory import load_controller

    c = load_controller(out)
    # the preset's inputs by default (what the trial's LQG reads), with field B's identified moving
    # average: its 1 m of lags at this 0.167 m spacing, 7 taps
    assert c.model.sensors == tuple(load_estimation().inputs)
    assert [s for s in c.model.labels if s.startswith("wheel_error")] == [f"wheel_error{j}" for j in range(7)]
    wheel = load_estimation(field="field-b").wheel_error
    assert c.model.rows["wheel"][0].r == pytest.approx(wheel.white_sd**2, rel=1e-12)
    assert f"wheel error as identified on field-b: {wheel.describe()}" in text
    assert "5.64 mm, a moving average over 1.00 m" in text
    # a field the preset holds no table for: the white wheel noise, no error state
    assert main(["design", "--controller", "lqg", "--field", "asphalt", "--speed", "1.6667", "--fs", "10",
                 "--out", str(out)]) == 0
    c = load_controller(out)
    assert not [s for s in c.model.labels if s.startswith("wheel_error")]
    assert c.model.rows["wheel"][0].r == pytest.approx(load_estimation().wheel_noise**2, rel=1e-12)


def test_design_command_lqg_weight_out_of_reach_is_one_line_exit_2(capsys):
    assert main(["design", "--controller", "lqg", "--field", "field-b", "--speed", "1.6667", "--fs", "10",
                 "--speed-weight", "1e300"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("subsoil design: error: speed weight 1e+300 s^2 (integral weight 0.25 1/s^2): "
                              "no LQR gain for input weight 1e-07")
    assert not any("Warning" in line for line in err)
    assert main(["design", "--controller", "lqg", "--speed-weight", "0"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "subsoil design: error: the speed weight must be a positive number of s^2, got 0.0")


def test_a_gain_that_leaves_the_loop_unstable_is_refused(monkeypatch):
    # a Riccati solution lost to round-off (here: none at all) gives a gain that does not stabilise
    import subsoil.design.lqg as lqg_module

    monkeypatch.setattr(lqg_module, "solve_discrete_are", lambda A, B, Q, R: np.zeros_like(A))
    with pytest.raises(ModelError, match=r"^input weight 1 leaves the loop unstable \(spectral radius 1\.200000\)$"):
        lqr_gain(np.diag([1.2, 0.5]), np.array([0.0, 1.0]), np.eye(2), 1.0)


def test_doubling_solves_the_filter_riccati_equation_as_scipy_does():
    from scipy.linalg import solve_discrete_are

    from subsoil.design.lqg import _dynamic, doubling_dare

    rng = np.random.default_rng(3)
    A = rng.standard_normal((6, 6))
    A *= 1.3 / np.max(np.abs(np.linalg.eigvals(A)))  # an unstable mode the input reaches
    B, Q, R = rng.standard_normal((6, 2)), np.eye(6), np.diag([0.5, 2.0])
    np.testing.assert_allclose(doubling_dare(A, B, Q, R), solve_discrete_are(A, B, Q, R), rtol=1e-9, atol=1e-9)
    model = _model_b()  # the filter's equation: slow ground modes, millimetre noises
    A, _, G, _ = _dynamic(model)
    C = np.array([r.c[model.dynamic] for rs in model.rows.values() for r in rs])
    R = np.diag([r.r for rs in model.rows.values() for r in rs])
    P = doubling_dare(A.T, C.T, G @ model.W @ G.T, R)
    np.testing.assert_allclose(P, solve_discrete_are(A.T, C.T, G @ model.W @ G.T, R), rtol=1e-5,
                               atol=1e-6 * np.abs(P).max())
