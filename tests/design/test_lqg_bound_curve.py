"""The bound curve: monotone trade-off, the ceiling of preview below the LQG, interpolation limits."""

import dataclasses

import numpy as np
import pytest

from subsoil.design.bound_curve import bound_curve
from subsoil.errors import DataError
from subsoil.estimation.settings import load_lqg_params
from subsoil.machine import load_machine
from subsoil.plant.field import load_field


@pytest.fixture(scope="module")
def curve():
    lqg = dataclasses.replace(load_lqg_params(), sweep_points=5)
    # 10 Hz: a short ground line, fast solutions
    return bound_curve(load_machine(), load_field("field-b"), speed_m_s=6 / 3.6, fs=10.0, setpoint_m=0.15,
                       sensors=("wheel", "imu"), lqg=lqg)


def test_more_weight_less_activity_more_variance(curve):
    assert np.all(np.diff(curve.lqg_speed_ms) < 0) and np.all(np.diff(curve.lqg_depth_var) > 0)
    assert np.all(np.diff(curve.ceiling_speed_ms) < 0) and np.all(np.diff(curve.ceiling_depth_var) > 0)


def test_ceiling_of_preview_lies_below_the_lqg(curve):
    for s in curve.lqg_speed_ms[1:-1]:
        if curve.ceiling_speed_ms.min() <= s <= curve.ceiling_speed_ms.max():
            assert curve.ceiling_at(s) < curve.lqg_at(s)


def test_interpolation_is_exact_at_the_swept_points_and_bounded(curve):
    assert curve.lqg_at(curve.lqg_speed_ms[2]) == pytest.approx(curve.lqg_depth_var[2], rel=1e-9)
    with pytest.raises(DataError, match="lies outside the LQG curve"):
        curve.lqg_at(10 * curve.lqg_speed_ms.max())


def test_a_point_on_the_curve_has_ratio_one_and_twice_its_sd_two(curve):
    s, v = curve.lqg_speed_ms[2], curve.lqg_depth_var[2]
    on = curve.ratio(s, v)
    assert on["where"] == "on" and on["ratio"] == pytest.approx(1.0, rel=1e-9)
    assert on["curve_sd_m"] == pytest.approx(np.sqrt(v), rel=1e-9)
    assert curve.ratio(s, 4 * v)["ratio"] == pytest.approx(2.0, rel=1e-9)


def test_a_point_beyond_the_curve_is_set_against_its_end_and_says_so(curve):
    most = int(np.argmax(curve.lqg_speed_ms))
    beyond = curve.ratio(3 * curve.lqg_speed_ms[most], curve.lqg_depth_var[most])
    assert beyond["where"] == "beyond its most active end" and beyond["ratio"] == pytest.approx(1.0, rel=1e-9)
    least = int(np.argmin(curve.lqg_speed_ms))
    below = curve.ratio(curve.lqg_speed_ms[least] / 3, curve.lqg_depth_var[least], ceiling=False)
    assert below["where"] == "below its least active end"
    with pytest.raises(DataError, match="positive activity"):
        curve.ratio(0.0, 1e-6)


def test_a_controllers_point_is_its_tool_speed_and_true_depth_variance():
    from types import SimpleNamespace

    from subsoil.design.bound_curve import controller_point

    machine = load_machine()
    fs, n = 30.0, 600
    t = np.arange(n) / fs
    kh = machine.hitch.height_per_volt
    # the hitch's position ramps at 0.1 V/s (tool speed 0.1 kh m/s); the depth a sine of amplitude 2 mm
    passes = SimpleNamespace(fs=fs, t_s=t, hitch_position_v=np.tile(5.0 + 0.1 * t, (2, 1)),
                             depth_true_m=np.tile(0.15 + 0.002 * np.sin(2 * np.pi * 0.5 * t), (2, 1)))
    speed_ms, var = controller_point(passes, machine, settle_s=2.0, tail_s=2.0)
    assert speed_ms == pytest.approx((0.1 * kh) ** 2, rel=1e-9)
    assert var == pytest.approx(0.002**2 / 2, rel=1e-3)  # whole periods of the sine: its variance
    with pytest.raises(DataError, match="too short"):
        controller_point(passes, machine, settle_s=19.0, tail_s=1.0)
