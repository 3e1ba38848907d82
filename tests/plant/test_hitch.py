"""The controlled hitch against closed forms, and its limits as properties."""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from subsoil.machine import load_machine
from subsoil.plant.hitch import Hitch


@pytest.fixture(scope="module")
def hitch():
    return load_machine().hitch_model()


def test_step_response_matches_two_real_poles(hitch):
    # Unit step of x/v = ab/((s+a)(s+b)):  x(t) = 1 - (b e^{-a t} - a e^{-b t}) / (b - a)
    p = hitch.params
    a, b = sorted(-np.real(hitch.poles()))
    dt = 1 / 300
    n = 900
    state = hitch.initial_state(1)
    step = 0.1  # V: small enough that the flow limit is not reached
    x = np.empty(n)
    for k in range(n):
        state, _ = hitch.step(state, np.array([p.v_nominal + step]), dt)
        x[k] = state[0, 0] - p.v_nominal
    t = dt * np.arange(1, n + 1)
    exact = step * (1 - (b * np.exp(-a * t) - a * np.exp(-b * t)) / (b - a))
    np.testing.assert_allclose(x, exact, atol=1e-12, err_msg="ZOH hitch step differs from closed form")


def test_reconstructed_poles_and_gain(hitch):
    np.testing.assert_allclose(sorted(np.real(hitch.poles())), [-3.711, -1.417], rtol=5e-4)
    np.testing.assert_allclose(float(control.dcgain(hitch.tool_height_tf())), 0.0375, rtol=0.01)


def test_flow_limit_binds_on_large_step(hitch):
    p = hitch.params
    state = hitch.initial_state(1, x0=p.v_min)  # full-travel step: unlimited peak speed would be 0.29 m/s
    speeds = []
    for _ in range(300):
        state, _ = hitch.step(state, np.array([p.v_max]), 1 / 300)
        speeds.append(state[0, 1] * p.height_per_volt)
    assert max(speeds) == pytest.approx(p.max_tool_speed, rel=1e-12)


def test_dead_band_holds_position_inside_band():
    m = load_machine()
    import dataclasses

    h = Hitch(dataclasses.replace(m.hitch, dead_band=0.2))
    state = h.initial_state(1)
    for _ in range(300):
        state, _ = h.step(state, np.array([m.hitch.v_nominal + 0.15]), 1 / 300)
    assert state[0, 0] == m.hitch.v_nominal


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(min_value=-1e6, max_value=1e6), st.sampled_from([np.nan, np.inf, -np.inf])),
                min_size=1, max_size=120))
def test_limits_never_exceeded(commands):
    h = load_machine().hitch_model()
    p = h.params
    state = h.initial_state(1)
    vmax = p.max_tool_speed / p.height_per_volt
    for v in commands:
        state, acc = h.step(state, np.array([v]), 1 / 30)
        assert p.v_min <= state[0, 0] <= p.v_max
        assert abs(state[0, 1]) <= vmax * (1 + 1e-12)
        assert np.all(np.isfinite(state)) and np.all(np.isfinite(acc))


def test_matches_python_control_when_unsaturated(hitch):
    p = hitch.params
    dt = 1 / 300
    t = dt * np.arange(600)
    v = p.v_nominal + 0.2 * np.sin(2 * np.pi * 0.3 * t)  # V, slow enough to stay below the flow limit
    state = hitch.initial_state(1)
    x = np.empty_like(t)
    for k, vk in enumerate(v):
        x[k] = state[0, 0]
        state, _ = hitch.step(state, np.array([vk]), dt)
    ref = control.forced_response(control.c2d(control.ss(hitch.position_tf()), dt, "zoh"), t, v - p.v_nominal)
    np.testing.assert_allclose(x - p.v_nominal, ref.outputs, rtol=1e-9, atol=1e-12)
