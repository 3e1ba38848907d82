"""Cleaning compaction samples: validity, speed and depth gates, a +-k SD trim and thinning.

Each step removes samples and is counted, so a map says how much of the log it used and why the rest
was not. The order matters: gates first (they remove turns and lifted tine, which would otherwise
widen the SD used by the trim), the trim on the bulk density itself, thinning last (it is not a
quality judgement, just spacing: samples 0.15 m apart at 10 Hz are closer than the wheel's 0.26 m
resolution and only slow the kriging down). Thinning *averages* the samples of each window of track
rather than dropping all but one: the mean of m samples keeps the signal and divides the variance of
the white part of the sensor noise by m, and it keeps a moving neighbourhood of k points spanning k
windows rather than k raw samples.
"""

from __future__ import annotations

import numpy as np

from .settings import ProcessingParams

__all__ = ["gate_mask", "trim_mask", "thin_mask", "thin_windows", "window_means"]


def gate_mask(speed_m_s, depth_m, p: ProcessingParams, draught_n=None) -> tuple[np.ndarray, dict[str, int]]:
    """Samples within the speed, depth and draught gates; returns (mask, rejections of each gate).

    A NaN speed passes the speed gate (a logger without speed is not a reason to lose the data);
    a NaN depth fails the depth gate. Each sample is counted at the first gate it fails.
    """
    speed = np.asarray(speed_m_s, float)
    depth = np.asarray(depth_m, float)
    speed_ok = ~((speed < p.min_speed) | (speed > p.max_speed))
    depth_ok = (depth >= p.min_depth) & (depth <= p.max_depth)
    draught_ok = np.ones_like(speed_ok) if draught_n is None else np.asarray(draught_n, float) >= p.min_draught
    counts = {"speed_gate": int(np.sum(~speed_ok)), "depth_gate": int(np.sum(speed_ok & ~depth_ok)),
              "draught_gate": int(np.sum(speed_ok & depth_ok & ~draught_ok))}
    return speed_ok & depth_ok & draught_ok, counts


def trim_mask(values, k_sd: float) -> np.ndarray:
    """Samples within ``k_sd`` standard deviations of the mean (one pass; NaN fails)."""
    v = np.asarray(values, float)
    good = np.isfinite(v)
    if good.sum() < 3:
        return good
    mean, sd = v[good].mean(), v[good].std()
    return good & (np.abs(v - mean) <= k_sd * sd)


def thin_mask(x_m, y_m, spacing_m: float, track_id=None) -> np.ndarray:
    """Keep a sample only if it is at least ``spacing_m`` from the last kept one of its track.

    Samples are taken in order; ``track_id`` (e.g. the survey line) restarts the spacing, so the first
    sample of every line is kept.
    """
    x = np.asarray(x_m, float)
    y = np.asarray(y_m, float)
    keep = np.zeros(x.size, bool)
    if spacing_m <= 0:
        keep[:] = True
        return keep
    tid = np.zeros(x.size) if track_id is None else np.asarray(track_id)
    last_x = last_y = np.nan
    last_t = None
    s2 = spacing_m * spacing_m
    for i in range(x.size):
        if tid[i] != last_t or (x[i] - last_x) ** 2 + (y[i] - last_y) ** 2 >= s2:
            keep[i] = True
            last_x, last_y, last_t = x[i], y[i], tid[i]
    return keep


def thin_windows(x_m, y_m, spacing_m: float, track_id=None) -> np.ndarray:
    """Window index of each sample: a window starts where :func:`thin_mask` keeps a sample."""
    return np.cumsum(thin_mask(x_m, y_m, spacing_m, track_id)) - 1


def window_means(window: np.ndarray, *values) -> tuple[np.ndarray, ...]:
    """Mean of each array over each window (windows numbered 0..m-1), plus the sample count last."""
    w = np.asarray(window, int)
    m = int(w.max()) + 1 if w.size else 0
    count = np.bincount(w, minlength=m).astype(float)
    means = tuple(np.bincount(w, weights=np.asarray(v, float), minlength=m) / count for v in values)
    return (*means, count)
