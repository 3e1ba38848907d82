"""Cleaning: gates, the 3-SD trim and window thinning (averages, restarts per track)."""

import dataclasses

import numpy as np

from subsoil.compaction.clean import gate_mask, thin_windows, trim_mask, window_means


def test_gates(mapping):
    p = dataclasses.replace(mapping.processing, min_speed=0.5, max_speed=3.0, min_depth=0.05, max_depth=0.4)
    speed = np.array([1.0, 0.2, 4.0, np.nan, 1.0, 1.0])
    depth = np.array([0.15, 0.15, 0.15, 0.15, 0.02, np.nan])
    mask, counts = gate_mask(speed, depth, p)
    np.testing.assert_array_equal(mask, [True, False, False, True, False, False])
    assert counts == {"speed_gate": 2, "depth_gate": 2, "draught_gate": 0}
    draught = np.array([2500.0, 2500.0, 2500.0, 150.0, 2500.0, 0.0])
    mask, counts = gate_mask(speed, depth, dataclasses.replace(p, min_draught=200.0), draught)
    np.testing.assert_array_equal(mask, [True, False, False, False, False, False])
    assert counts == {"speed_gate": 2, "depth_gate": 2, "draught_gate": 1}


def test_trim_removes_only_outliers():
    rng = np.random.default_rng(0)
    v = rng.normal(1.5, 0.05, 1000)
    v[[10, 20]] = [3.0, 0.0]
    m = trim_mask(v, 3.0)
    assert not m[10] and not m[20]
    # a normal sample loses ~0.27 % beyond 3 SD: at most a handful of the 998 good ones
    assert m.sum() >= 990


def test_thin_windows_average_and_restart_per_track():
    x = np.arange(0, 3.0, 0.15)  # 20 samples 0.15 m apart on one line ...
    x = np.r_[x, x]  # ... and a second line over the same ground
    y = np.r_[np.zeros(20), np.full(20, 6.0)]
    track = np.r_[np.zeros(20), np.ones(20)]
    w = thin_windows(x, y, 0.5, track)
    # a window holds the samples within 0.5 m of its first: 0, .15, .3, .45 -> 4 per window
    assert np.all(np.bincount(w.astype(int))[:4] == 4)
    assert w[20] == w[19] + 1  # the second line starts a new window
    v = np.r_[np.full(20, 1.4), np.full(20, 1.6)]
    mx, my, mv, n = window_means(w, x, y, v)
    assert mx[0] == np.mean(x[:4]) and np.all(mv[my == 0] == 1.4) and np.all(mv[my == 6.0] == 1.6)
    assert n.sum() == 40
