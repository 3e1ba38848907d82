import math

import control
import numpy as np
import pytest
from scipy.signal import lfilter

from subsoil.controllers.discrete_tf import DiscreteTF
from subsoil.errors import ConfigError

FS = 30.0
DT = 1.0 / FS
LIM = {"v_min": 0.0, "v_max": 10.0, "v_nominal": 5.0}
# the GT lead of this package, Tustin at 30 Hz, and a 6th-order C(z) whose direct form is fragile
LEAD = control.c2d(control.tf([258.7, 258.7 * 1.417], [1.0, 6.546]), DT, "tustin")
HIGH = control.c2d(control.tf([1.0], np.poly([-1, -2, -3, -4, -5, -6])) * 720 * 50, DT, "zoh")


def coeffs(sys):
    return np.squeeze(sys.num[0][0]), np.squeeze(sys.den[0][0])


@pytest.mark.parametrize("sys", [LEAD, HIGH], ids=["lead", "sixth-order"])
def test_sections_equal_the_transfer_function(sys):
    num, den = coeffs(sys)
    c = DiscreteTF(num, den, FS, **LIM)
    e = np.random.default_rng(1).normal(0, 1e-4, 300)
    u = np.array([c.step(x, 0.0, DT) for x in e]) - 5.0
    ref = lfilter(np.concatenate([np.zeros(len(den) - len(num)), num]), den, e)
    assert np.max(np.abs(u)) < 4.9
    np.testing.assert_allclose(u, ref, atol=1e-12, rtol=0)
    if sys is HIGH:
        assert c.sos.shape[0] == 3  # three biquads, no sixth-order recursion


def test_dt_other_than_design_rate_raises():
    c = DiscreteTF(*coeffs(LEAD), FS, **LIM)
    with pytest.raises(ValueError, match=r"^this discrete controller holds for dt = 0.0333333 s only, got dt = 0.05 s$"):
        c.step(0.0, 0.0, 0.05)


def test_limits_non_finite_and_fault():
    c = DiscreteTF(*coeffs(LEAD), FS, **LIM)
    assert c.step(1.0, 0.0, DT) == 10.0  # clipped at v_max
    v1 = c.step(1e-4, 0.0, DT)
    v2 = c.step(math.inf, 0.0, DT)
    assert v2 == v1 and bool(c.fault)
    with pytest.raises(ValueError, match="batch shape changed"):
        c.step(np.zeros(3), 0.0, DT)


def test_bumpless_manual_to_auto_and_fade():
    c = DiscreteTF(*coeffs(LEAD), FS, **LIM)
    c.set_manual(7.0)
    for _ in range(20):
        assert c.step(2e-3, 0.0, DT) == 7.0
    c.set_auto()
    first = c.step(2e-3, 0.0, DT)
    # the bias is carried and decays at the controller's own pole rate: continuous at the switch
    assert abs(first - 7.0) <= (1 - c.fade) * abs(7.0 - 5.0 - 258.7 * 1.417 / 6.546 * 2e-3) + 1e-9
    for _ in range(300):
        v = c.step(2e-3, 0.0, DT)
    assert v == pytest.approx(5.0 + float(np.real(control.dcgain(LEAD))) * 2e-3, abs=1e-6)


def test_unstable_or_noncausal_rejected():
    with pytest.raises(ConfigError, match="^discrete controller is unstable"):
        DiscreteTF([1.0], [1.0, -1.5], FS, **LIM)
    with pytest.raises(ConfigError, match="^discrete controller is not causal"):
        DiscreteTF([1.0, 0.0, 0.0], [1.0, 0.5], FS, **LIM)
