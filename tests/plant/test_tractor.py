"""Bounce/pitch multibody against closed forms."""

import dataclasses

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from subsoil.machine import load_machine
from subsoil.plant.analysis import analyse_machine, bode_mismatch
from subsoil.plant.tractor import COMBINED_INPUTS, Tractor


@pytest.fixture(scope="module")
def machine():
    return load_machine()


def test_modes_match_paper(machine):
    f, zeta = machine.tractor_model().modes()
    np.testing.assert_allclose(f, [2.64, 2.87], rtol=0.01, err_msg="tractor modes (Hz)")
    # stiffness-proportional damping: zeta_i = beta omega_i / 2
    beta = machine.tractor.tyre_damping_per_stiffness
    np.testing.assert_allclose(zeta, beta * 2 * np.pi * f / 2, rtol=1e-9)


def test_static_tool_height_under_soil_force(machine):
    # Statics of a rigid tractor on two springs with f_s down at the tine, 1.3 m behind the rear axle:
    # moments about the rear axle give the front load R_f = -f_s c/L, the rear R_r = f_s (1 + c/L);
    # tyres compress R/k, and the tine, c behind the rear axle, drops d_r + (d_r - d_f) c/L.
    p = machine.tractor
    c, L = p.tine_behind_rear_axle, p.wheelbase
    f_s = 1000.0
    d_f = -f_s * c / L / p.tyre_stiffness_front
    d_r = f_s * (1 + c / L) / p.tyre_stiffness_rear
    expected = -(d_r + (d_r - d_f) * c / L)
    ss = machine.tractor_model().state_space()
    dc = control.dcgain(ss)[0, 4] * f_s
    assert dc == pytest.approx(expected, rel=1e-9)
    assert machine.tractor_model().static_tool_height_per_force() * f_s == pytest.approx(expected, rel=1e-9)


def test_free_vibration_conserves_energy(machine):
    undamped = Tractor(dataclasses.replace(machine.tractor, tyre_damping_per_stiffness=0.0))
    m = undamped.matrices()
    a = undamped.state_space().A
    sol = solve_ivp(lambda t, x: a @ x, (0, 5), [0.01, 0.004, 0.0, -0.02], rtol=1e-11, atol=1e-13,
                    t_eval=np.linspace(0, 5, 500))
    q, dq = sol.y[:2], sol.y[2:]
    energy = 0.5 * np.einsum("it,ij,jt->t", dq, m["M"], dq) + 0.5 * np.einsum("it,ij,jt->t", q, m["K"], q)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-7, err_msg="undamped energy drifts")


def test_reduced_model_matches_paper(machine):
    a = analyse_machine(machine)
    poles = np.sort(np.real(control.poles(a.reduced)))
    np.testing.assert_allclose(poles, [-3.711, -1.417], rtol=0.005)
    assert float(control.dcgain(a.reduced)) == pytest.approx(0.0375, rel=0.01)
    mag, phase = bode_mismatch(a.full, a.reduced, 1.1)
    assert mag < 1.0 and phase < 5.0
    assert len(a.reduction.cancelled) == 2  # both body-mode pairs cancelled, found by tolerance


def test_rigid_body_band_below_first_mode(machine):
    a = analyse_machine(machine)
    assert 1.0 < a.rigid_body_hz < a.modes_hz[0]


def test_depth_output_is_surface_minus_height(machine):
    a = analyse_machine(machine)
    dc = control.dcgain(a.machine_ss)
    v, s = COMBINED_INPUTS.index("v"), COMBINED_INPUTS.index("s_tool")
    assert dc[1, v] == pytest.approx(-dc[0, v], rel=1e-12)
    assert dc[1, s] == pytest.approx(1.0, rel=1e-12)
