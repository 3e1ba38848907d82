import control
import numpy as np
import pytest

from subsoil.design.verify import screen_step, slow_mode_amplitude, step_metrics


@pytest.mark.parametrize(
    ("num", "den"),
    [
        ([75.2], [1.0, 10.26, 75.2]),                       # zeta 0.59, wn 8.67: 10 % overshoot
        ([6.5, 75.2], [1.0, 10.26, 75.2]),                  # with a zero: more overshoot
        ([0.3, 6.5, 75.2], [1.0, 10.56, 78.2, 75.2]),        # biproper (a PID on a plant with a zero)
    ],
)
def test_screen_agrees_with_step_info(num, den):
    ts, os_ = screen_step(num, den, 1.0)
    ref = step_metrics(control.tf(num, den))
    assert os_ == pytest.approx(ref["overshoot_pct"], abs=0.05)
    assert ts == pytest.approx(ref["settling_time_s"], abs=0.03)


def test_second_order_overshoot_closed_form():
    zeta, wn = 0.5911550337988976, 8.6749
    _, os_ = screen_step([wn**2], [1.0, 2 * zeta * wn, wn**2], 1.0)
    assert os_ == pytest.approx(10.0, abs=0.01)  # 100 exp(-zeta pi / sqrt(1 - zeta^2))


def test_unstable_is_none_and_metrics_say_so():
    assert screen_step([1.0], [1.0, -1.0], 1.0) is None
    m = step_metrics(control.tf([1.0], [1.0, -1.0]))
    assert not m["stable"] and m["settling_time_s"] == np.inf


def test_slow_mode_amplitude_of_a_dipole():
    # T = wn^2 (s + 1.0) / ((s^2 + 2 zeta wn s + wn^2)(s + 1.1)): residue of the slow pole -1.1 is
    # T(s)(s + 1.1) at s = -1.1 = wn^2 (-0.1) / (1.21 - 2.2 zeta wn + wn^2); over p and T(0) = 1/1.1
    zeta, wn = 0.6, 8.0
    den = np.polymul([1.0, 2 * zeta * wn, wn**2], [1.0, 1.1])
    num = wn**2 * np.array([1.0, 1.0])
    r = wn**2 * (-0.1) / (1.21 - 2.2 * zeta * wn + wn**2)
    expected = abs(r / -1.1) / (1.0 / 1.1)
    assert slow_mode_amplitude(num, den, complex(-4.8, 6.4)) == pytest.approx(expected, rel=1e-9)
