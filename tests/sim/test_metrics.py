"""Depth metrics against closed forms."""

import numpy as np
import pytest

from subsoil.errors import DataError
from subsoil.sim.metrics import depth_metrics, split_tail_s, summarise

FS = 30.0


def _t(seconds=60.0):
    return np.arange(0, seconds, 1 / FS)


def test_sine_metrics():
    # A sine of amplitude A: range 2A, standard deviation A / sqrt(2), all of it below the split.
    t = _t()
    a = 0.02
    d = 0.15 + a * np.sin(2 * np.pi * 0.2 * t)
    m = depth_metrics(d[None], FS, skip_s=5.0, f_split=1.1, order=4)
    assert m.range_m[0] == pytest.approx(2 * a, rel=1e-3)
    assert m.std_m[0] == pytest.approx(a / np.sqrt(2), rel=1e-2)
    assert m.range_low_m[0] == pytest.approx(2 * a, rel=1e-2)
    assert m.range_high_m[0] < 1e-3 * a * 10


def test_band_split_separates_slow_and_fast_parts():
    t = _t()
    slow, fast = 0.03, 0.005
    d = 0.15 + slow * np.sin(2 * np.pi * 0.25 * t) + fast * np.sin(2 * np.pi * 4.0 * t)
    m = depth_metrics(d[None], FS, skip_s=5.0, f_split=1.1, order=4, tail_s=split_tail_s(1.1))
    assert m.range_low_m[0] == pytest.approx(2 * slow, rel=0.01)
    assert m.range_high_m[0] == pytest.approx(2 * fast, rel=0.02)


def test_robust_range_ignores_a_spike():
    t = _t()
    d = 0.15 + 0.01 * np.sin(2 * np.pi * 0.1 * t)
    d[len(t) // 2] += 0.2
    m = depth_metrics(d[None], FS, skip_s=5.0, f_split=1.1, order=4)
    assert m.range_m[0] > 0.2 and m.robust_range_m[0] < 0.021


def test_settling_time_is_skipped():
    t = _t(30.0)
    d = np.where(t < 5.0, 0.5, 0.15)
    m = depth_metrics(d[None], FS, skip_s=5.0, f_split=1.1, order=4)
    assert m.range_m[0] == 0.0


def test_summary_percentiles():
    s = summarise(np.arange(11.0))
    assert s == {"median": 5.0, "p10": 1.0, "p90": 9.0}


@pytest.mark.parametrize("depth, message", [
    (np.full((1, 100), 0.15), "record too short"),
    (np.where(np.arange(3000) == 7, np.nan, 0.15)[None], "non-finite"),
])
def test_bad_records(depth, message):
    with pytest.raises(DataError, match=message):
        depth_metrics(depth, FS, skip_s=5.0, f_split=1.1, order=4)
