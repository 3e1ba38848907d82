"""Acceptance of the root-locus designs on the reconstructed GT and on other plants."""

import math

import control
import numpy as np
import pytest

from subsoil.design.designs import check_plant, design, design_lead, design_p
from subsoil.design.rootlocus import damping_crossing, evaluate
from subsoil.design.specs import Specs, zeta_from_overshoot
from subsoil.errors import ModelError, SpecError
from subsoil.machine import load_machine

GT = load_machine().hitch_model().tool_height_tf()
SPECS = Specs(0.78, 10.0)
TS_MAX = 0.78 * 1.10
OS_MAX = 10.0 + 2.0


def _dominant(closed, s_d):
    poles = np.atleast_1d(control.poles(closed))
    return poles[np.argmin(np.abs(poles - s_d))]


def test_p_on_gt_paper_figures():
    d = design_p(GT, 0.5)
    # vertical locus through the midpoint -(a + b)/2 = -2.564: at zeta 0.5, wn = 2.564/0.5 and
    # K kp = wn^2 - ab, static error ab / wn^2 = 5.259 / 26.30 = 20.0 %
    num, den = control.tf(GT).num[0][0], control.tf(GT).den[0][0]
    k_plant, (_, a_plus_b, ab) = float(num[-1]), den
    wn = a_plus_b / 2 / 0.5
    assert d.gain == pytest.approx((wn**2 - ab) / k_plant, rel=1e-9)
    assert d.metrics["steady_state_error"] == pytest.approx(0.20, abs=0.01)
    assert d.metrics["settling_time_s"] == pytest.approx(1.56, rel=0.05)


@pytest.mark.parametrize("kind", ["lead", "pid", "pidf"])
def test_dominant_poles_at_design_point_and_step_specs(kind):
    d = design(GT, kind, SPECS, nyquist_hz=15.0)
    closed = control.feedback(d.controller * GT, 1)
    p = _dominant(closed, SPECS.design_point())
    sigma, zeta = 4 / 0.78, zeta_from_overshoot(10.0)
    assert -p.real == pytest.approx(sigma, rel=0.05), f"{kind}: real part {p.real}"
    assert -p.real / abs(p) == pytest.approx(zeta, rel=0.05), f"{kind}: damping {-p.real / abs(p)}"
    info = control.step_info(closed, SettlingTimeThreshold=0.02)
    assert info["SettlingTime"] <= TS_MAX
    assert info["Overshoot"] <= OS_MAX
    # the design pair dominates: every slower pole is nearly cancelled by a zero, so its mode's
    # amplitude in the unit step, |r_i / p_i| (partial fractions), is a few per cent at most
    num = np.squeeze(control.tf(closed).num[0][0])
    den = np.squeeze(control.tf(closed).den[0][0])
    for q in np.atleast_1d(control.poles(closed)):
        if q.real > 0.99 * p.real:
            amplitude = abs(np.polyval(num, q) / np.polyval(np.polyder(den), q) / q)
            assert amplitude < 0.06, f"{kind}: slow pole {q} has step amplitude {amplitude:.3f}"


@pytest.mark.parametrize("kind", ["pid", "pidf"])
def test_integral_action_zero_static_error(kind):
    d = design(GT, kind, SPECS, nyquist_hz=15.0)
    assert d.metrics["steady_state_error"] == pytest.approx(0.0, abs=1e-9)
    assert d.gains.ki > 0


def test_lead_meets_angle_and_magnitude_conditions():
    d = design_lead(GT, SPECS)
    sd = d.design_point
    loop = evaluate(d.controller * GT, sd)
    assert abs(loop) == pytest.approx(1.0, rel=1e-9)
    assert abs(np.angle(loop)) == pytest.approx(math.pi, abs=1e-9)
    (z,), (p,) = d.zeros, d.poles
    assert p > z  # a lead, not a lag
    # of the zeros that meet the specs the lead takes the least static error, and that is below the
    # P controller's 20 %: the paper's "no trade-off between overshoot and static error"
    assert d.metrics["steady_state_error"] < design_p(GT, 0.5).metrics["steady_state_error"]
    s = control.tf("s")
    for z_other in (1.417, 2.5):  # e.g. cancelling the slow plant pole: more static error
        p_other = -(d.design_point.real) + d.design_point.imag / math.tan(
            -float(np.angle(np.exp(1j * (-math.pi - np.angle(evaluate(GT * (s + z_other), d.design_point)))))))
        c = (s + z_other) / (s + p_other)
        k = 1 / abs(evaluate(c * GT, d.design_point))
        err = 1 / (1 + k * control.dcgain(c * GT))
        assert d.metrics["steady_state_error"] < err


def test_pidf_filter_corner_at_or_above_sensor_bandwidth():
    d = design(GT, "pidf", SPECS, nyquist_hz=15.0)
    corner_hz = 1.0 / (2 * math.pi * d.gains.tf)
    assert 1.3 <= corner_hz < 15.0
    # the D filter is the controller's non-integrator pole
    assert d.poles[1] == pytest.approx(1.0 / d.gains.tf, rel=1e-12)


def test_pidf_with_given_filter_time():
    auto = design(GT, "pidf", SPECS, nyquist_hz=15.0)
    fixed = design(GT, "pidf", SPECS, filter_time_s=auto.gains.tf)
    assert fixed.gains == auto.gains
    # an 8 Hz corner lets the zeros' overshoot through: no dominant-pole design meets 12 % (the
    # reason the default looks for the lowest corner above the sensor bandwidth)
    with pytest.raises(SpecError, match=r"^specs not reachable with pidf: .*overshoot"):
        design(GT, "pidf", SPECS, filter_time_s=0.02)


def test_damping_crossing_on_third_order_plant():
    g = GT * control.tf([10.0], [1.0, 10.0])
    s, k = damping_crossing(g, 0.5)
    assert -s.real / abs(s) == pytest.approx(0.5, abs=1e-9)
    poles = control.poles(control.feedback(k * g, 1))
    assert np.min(np.abs(poles - s)) < 1e-6 * abs(s)


# Other plants: stable, real poles, with and without a third pole. Each design meets the specs or
# says why not with the documented message.
PLANTS = [
    control.tf([2.0], np.poly([-0.5, -2.0])),
    control.tf([30.0], np.poly([-3.0, -8.0])),
    control.tf([1.0], np.poly([-1.0, -1.5])),
    control.tf([40.0], np.poly([-1.417, -3.711, -12.0])),
    control.tf([5.0], np.poly([-0.8, -2.5, -20.0])),
]


@pytest.mark.parametrize("plant", PLANTS, ids=[f"plant{i}" for i in range(len(PLANTS))])
@pytest.mark.parametrize("kind", ["lead", "pid", "pidf"])
def test_other_plants_meet_specs_or_say_why(plant, kind):
    try:
        d = design(plant, kind, SPECS, nyquist_hz=15.0)
    except SpecError as exc:
        assert str(exc).startswith(f"specs not reachable with {kind}: ")
        return
    closed = control.feedback(d.controller * plant, 1)
    info = control.step_info(closed, SettlingTimeThreshold=0.02)
    assert info["SettlingTime"] <= TS_MAX and info["Overshoot"] <= OS_MAX
    p = _dominant(closed, SPECS.design_point())
    assert abs(p - SPECS.design_point()) <= 0.05 * abs(SPECS.design_point())


def test_lead_cannot_add_two_quadrants_of_phase():
    # three poles near -12 at a design point -40 + 54.6j lag about 3 x 125 deg: one lead adds < 90
    plant = control.tf([1e4], np.poly([-10.0, -12.0, -14.0]))
    with pytest.raises(SpecError, match=r"^specs not reachable with lead: "):
        design(plant, "lead", Specs(0.1, 10.0))


@pytest.mark.parametrize(
    ("plant", "message"),
    [
        (control.tf([1.0], [1.0, -1.0]), "plant must be stable (every pole in the left half plane)"),
        (control.tf([1.0, 1.0], [1.0, 2.0]), "plant must be strictly proper (more poles than zeros)"),
        (control.tf([-1.0], [1.0, 2.0]), "plant must have a positive static gain (output rises with the command)"),
        (control.tf([1.0], [1.0, 2.0], 0.1), "design needs a continuous-time plant model (dt = 0)"),
    ],
)
def test_bad_plants(plant, message):
    with pytest.raises(ModelError) as info:
        check_plant(plant)
    assert str(info.value) == message
