"""Run-time PID(F): discretisation, linear equivalence with C(z), limits, anti-windup, bumpless transfer."""

import math

import control
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from subsoil.controllers.pid import PID, PIDGains, pid_coefficients, pid_discrete_tf
from subsoil.errors import ConfigError

FS = 30.0
DT = 1.0 / FS
# the GT designs of this package, rounded (V/m); tf = 0 is the ideal PID
PIDF = PIDGains(kp=137.7, ki=157.8, kd=22.55, tf=0.113)
PID_IDEAL = PIDGains(kp=407.8, ki=371.3, kd=32.94)
LIMITS = {"v_min": 0.0, "v_max": 10.0, "v_nominal": 5.0}


def make(gains=PIDF, **kw):
    return PID(gains, FS, **{**LIMITS, **kw})


def freq_resp(sys, w):
    return np.array([complex(np.squeeze(sys(np.exp(1j * wi * sys.dt)))) for wi in w])


@pytest.mark.parametrize("method", ["tustin", "zoh"])
def test_pidf_discretisation_equals_c2d(method):
    # Tustin and ZOH are linear maps, so the term-by-term closed forms must equal c2d of C(s)
    cz = pid_discrete_tf(pid_coefficients(PIDF, DT, method))
    ref = control.c2d(PIDF.continuous_tf(), DT, method=method)
    w = np.geomspace(0.01, 0.99 * math.pi * FS, 50)
    np.testing.assert_allclose(freq_resp(cz, w), freq_resp(ref, w), rtol=1e-9)


def test_matched_maps_poles_and_zeros_and_integral_gain():
    cz = pid_discrete_tf(pid_coefficients(PIDF, DT, "matched"))
    zs = np.sort_complex(np.exp(np.atleast_1d(control.zeros(PIDF.continuous_tf())) * DT))
    np.testing.assert_allclose(np.sort_complex(np.atleast_1d(control.zeros(cz))), zs, rtol=1e-10)
    np.testing.assert_allclose(np.sort(np.real(control.poles(cz))), np.sort([math.exp(-DT / PIDF.tf), 1.0]),
                               rtol=1e-12)
    # lim_{z->1} (1 - 1/z) C(z) = ki T: the integral action is kept
    z = 1.0 + 1e-7
    assert complex(np.squeeze(cz(z))).real * (1 - 1 / z) == pytest.approx(PIDF.ki * DT, rel=1e-5)


def test_ideal_pid_derivative_is_backward_difference():
    c = pid_coefficients(PID_IDEAL, DT, "tustin")
    assert c.a == 0.0 and c.qd == pytest.approx(PID_IDEAL.kd / DT, rel=1e-15)


errors_strategy = st.lists(st.floats(-2e-4, 2e-4, allow_nan=False), min_size=1, max_size=120)


@settings(max_examples=60, deadline=None)
@given(errors=errors_strategy, method=st.sampled_from(["tustin", "zoh", "matched"]),
       gains=st.sampled_from([PIDF, PID_IDEAL, PIDGains(kp=106.8)]))
def test_linear_region_equals_discrete_tf(errors, method, gains):
    pid = make(gains, method=method)
    cz = pid_discrete_tf(pid.coefficients)
    e = np.array(errors)
    u = np.array([pid.step(x, 0.0, DT) for x in e]) - LIMITS["v_nominal"]
    assert np.all(np.abs(u) < 4.9), "test sequence must stay unsaturated"
    ref = lfilter(np.squeeze(cz.num[0][0]), np.squeeze(cz.den[0][0]), e)
    np.testing.assert_allclose(u, ref, atol=1e-12, rtol=0)


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=80, deadline=None)
@given(meas=st.lists(finite, min_size=1, max_size=40), sp=finite,
       aw=st.sampled_from(["clamp", "back_calculation"]), don=st.sampled_from(["error", "measurement"]))
def test_output_within_limits_and_finite_for_any_finite_input(meas, sp, aw, don):
    pid = make(anti_windup=aw, derivative_on=don)
    for m in meas:
        v = pid.step(m, sp, DT)
        assert np.isfinite(v) and LIMITS["v_min"] <= v <= LIMITS["v_max"]
    assert np.all(np.isfinite(pid.integrator))


@pytest.mark.parametrize("aw", ["clamp", "back_calculation"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_integrator_bounded_under_sustained_saturation(aw, sign):
    pid = make(anti_windup=aw)
    history = []
    for _ in range(3000):  # 100 s of a 1 m error: the command is pinned at a limit throughout
        v = pid.step(sign * 1.0, 0.0, DT)
        history.append(float(pid.integrator))
    assert v == (LIMITS["v_max"] if sign > 0 else LIMITS["v_min"])
    # settled, not growing: the last 10 s equal the 10 s before (and within the command range)
    np.testing.assert_allclose(history[-300:], history[-600:-300], atol=1e-9)
    assert abs(history[-1]) <= 5.0
    # and it recovers as soon as the error reverses: the command leaves the limit within 0.5 s
    for k in range(15):
        v = pid.step(-sign * 1e-3, 0.0, DT)
    assert LIMITS["v_min"] < v < LIMITS["v_max"]


def test_clamp_stops_integration_only_towards_the_limit():
    pid = make()
    pid.step(1.0, 0.0, DT)  # saturates high
    i0 = float(pid.integrator)
    pid.step(1.0, 0.0, DT)
    assert float(pid.integrator) == i0


def test_external_saturation_flag_freezes_integrator():
    pid = make()
    pid.step(1e-4, 0.0, DT)
    i0 = float(pid.integrator)
    for _ in range(10):
        v = pid.step(1e-4, 0.0, DT, saturated=True)
    assert float(pid.integrator) == i0
    assert LIMITS["v_min"] < v < LIMITS["v_max"]  # the command itself was not at a limit
    pid.step(1e-4, 0.0, DT, saturated=False)
    assert float(pid.integrator) > i0


@settings(max_examples=40, deadline=None)
@given(manual=st.floats(0.0, 10.0), e=st.floats(-0.05, 0.05), n=st.integers(1, 50),
       aw=st.sampled_from(["clamp", "back_calculation"]))
@example(manual=7.0, e=0.046875, n=1, aw="clamp")  # P + D alone exceed the range: no bumpless promise
def test_bumpless_manual_to_auto(manual, e, n, aw):
    pid = make(anti_windup=aw)
    for _ in range(5):
        pid.step(0.3 * e, 0.0, DT)
    pid.set_manual(manual)
    for _ in range(n):
        assert pid.step(e, 0.0, DT) == pytest.approx(manual, abs=1e-12)
    c = pid.coefficients
    # the integrator tracks manual - P - D; it can only do so while that lies in its range (+-5 V)
    tracking = manual - LIMITS["v_nominal"] - c.q0 * e - float(pid._d)
    pid.set_auto()
    v = pid.step(e, 0.0, DT)
    # with the error held, the first automatic command differs from the manual one only by one
    # integration step and the decay of the filtered derivative (a*D - D): no jump
    bound = abs(c.qi * e) + abs((1 - c.a) * float(pid._d)) + 1e-9
    if LIMITS["v_min"] < manual < LIMITS["v_max"] and abs(tracking) < 5.0:
        assert abs(v - manual) <= bound


def test_derivative_on_measurement_has_no_setpoint_kick():
    on_err, on_meas = make(derivative_on="error"), make(derivative_on="measurement")
    for pid in (on_err, on_meas):
        pid.step(0.15, 0.15, DT)
    kick_err = on_err.step(0.15, 0.16, DT) - 5.0
    kick_meas = on_meas.step(0.15, 0.16, DT) - 5.0
    c = on_meas.coefficients
    assert kick_meas == pytest.approx((c.q0 + c.qi) * (-0.01), rel=1e-12)
    assert kick_err == pytest.approx((c.q0 + c.qi + c.qd) * (-0.01), rel=1e-12)


def test_non_finite_input_holds_last_command_and_faults():
    pid = make()
    good = pid.step(np.array([1e-3, 2e-3]), 0.0, DT)
    held = pid.step(np.array([np.nan, 2e-3]), 0.0, DT)
    assert held[0] == good[0]
    assert list(pid.fault) == [True, False]
    again = pid.step(np.array([1e-3, 2e-3]), 0.0, DT)
    assert np.all(np.isfinite(again)) and pid.fault[0]  # latched until reset
    pid.reset()
    assert not np.any(pid.fault)


def test_batch_equals_scalar_runs():
    rng = np.random.default_rng(3)
    e = rng.normal(0, 1e-3, (50, 4))
    batch = make()
    out = np.array([batch.step(row, 0.0, DT) for row in e])
    for j in range(4):
        single = make()
        np.testing.assert_array_equal(out[:, j], [single.step(x, 0.0, DT) for x in e[:, j]])


def test_other_dt_recomputes_from_continuous_gains():
    pid = make()
    pid.step(0.0, 0.0, 2 * DT)
    expected = pid_coefficients(PIDF, 2 * DT, "tustin")
    assert pid.coefficients == expected
    pid.step(0.0, 0.0, DT * (1 + 1e-9))  # within tolerance: the design coefficients again
    assert pid._coeffs_for(DT) == pid_coefficients(PIDF, DT, "tustin")


@pytest.mark.parametrize("dt", [0.0, -DT, math.nan, math.inf])
def test_degenerate_dt_raises(dt):
    with pytest.raises(ValueError, match="^dt must be a positive finite number of seconds"):
        make().step(0.0, 0.0, dt)


def test_bad_gains():
    with pytest.raises(ConfigError, match="^PID gains ki, kd and the filter time tf must be >= 0$"):
        PIDGains(kp=1.0, ki=-1.0)
