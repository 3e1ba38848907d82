import math

import pytest

from subsoil.design.specs import Specs, overshoot_from_zeta, zeta_from_overshoot
from subsoil.errors import SpecError


def test_zeta_of_ten_percent_overshoot():
    # zeta = -ln(0.1) / sqrt(pi^2 + ln(0.1)^2) = 2.302585 / 3.8089 = 0.59116 (Nise, eq. 4.39)
    assert zeta_from_overshoot(10.0) == pytest.approx(0.591155, abs=1e-6)


@pytest.mark.parametrize("os_pct", [0.5, 5.0, 10.0, 16.3, 40.0, 90.0])
def test_overshoot_and_zeta_are_inverse(os_pct):
    assert overshoot_from_zeta(zeta_from_overshoot(os_pct)) == pytest.approx(os_pct, rel=1e-12)


def test_design_point_real_part_and_damping():
    sp = Specs(0.78, 10.0)
    sd = sp.design_point()
    assert sd.real == pytest.approx(-4 / 0.78, rel=1e-12)
    assert -sd.real / abs(sd) == pytest.approx(zeta_from_overshoot(10.0), rel=1e-12)


def test_zeta_overrides_overshoot():
    sp = Specs(0.78, 10.0, zeta=0.6)
    assert sp.damping == 0.6
    assert sp.target_overshoot_pct == pytest.approx(100 * math.exp(-0.6 * math.pi / math.sqrt(1 - 0.36)))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((0.78, 0.0), "overshoot must be between 0 and 100 %, got 0"),
        ((0.78, 120.0), "overshoot must be between 0 and 100 %, got 120"),
        ((-1.0, 10.0), "settling time must be a positive number of seconds, got -1"),
        ((0.78, 10.0, 1.2), "zeta must be between 0 and 1 (an underdamped design point), got 1.2"),
    ],
)
def test_impossible_specs(args, message):
    with pytest.raises(SpecError, match=f"^{message.replace('(', '[(]').replace(')', '[)]')}$"):
        Specs(*args)
