"""Verification of a design: step metrics and stability margins of the closed loop.

All loops are the unity negative-feedback loop ``T = C G / (1 + C G)`` of the design model. The
discrete loop puts the plant behind a zero-order hold at ``fs`` (``control.c2d(G, 1/fs, 'zoh')``);
"with delay" adds one sample of computation delay ``z^-1`` in front of the plant, the worst case of a
controller that finishes its sums just after the sample instant.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np

__all__ = ["step_metrics", "margins", "closed_loop", "discrete_loop", "is_stable", "screen_step",
           "slow_mode_amplitude"]


def closed_loop(controller, plant) -> control.TransferFunction:
    """``C G / (1 + C G)``."""
    return control.feedback(controller * plant, 1)


def discrete_loop(controller_z, plant, *, delay: bool = False) -> tuple[control.TransferFunction, control.TransferFunction]:
    """Open and closed discrete loops: plant ZOH at the controller's ``dt``, optional one-sample delay."""
    dt = controller_z.dt
    gz = control.c2d(control.tf(plant), dt, method="zoh")
    open_loop = controller_z * gz
    if delay:
        open_loop = open_loop * control.tf([1.0], [1.0, 0.0], dt)
    return open_loop, control.feedback(open_loop, 1)


def is_stable(sys) -> bool:
    p = np.atleast_1d(control.poles(sys))
    if control.tf(sys).isdtime(strict=True):
        return bool(np.all(np.abs(p) < 1.0))
    return bool(np.all(p.real < 0.0))


def step_metrics(closed, *, threshold: float = 0.02) -> dict:
    """Settling time (s, ``threshold`` band), percent overshoot and static error of a unit step.

    ``steady_state_error = 1 - T(0)`` (``T(1)`` in discrete time). An unstable loop gives
    infinite settling time and overshoot, and ``stable = False``.
    """
    if not is_stable(closed):
        return {"settling_time_s": math.inf, "overshoot_pct": math.inf, "steady_state_error": math.nan,
                "rise_time_s": math.inf, "stable": False}
    dc = float(np.real(control.dcgain(closed)))
    try:
        info = control.step_info(closed, SettlingTimeThreshold=threshold)
    except (IndexError, ValueError):  # a response that never rises (e.g. zero DC gain)
        return {"settling_time_s": math.inf, "overshoot_pct": math.inf, "steady_state_error": 1.0 - dc,
                "rise_time_s": math.inf, "stable": True}
    return {
        "settling_time_s": float(info["SettlingTime"]),
        "overshoot_pct": float(info["Overshoot"]),
        "steady_state_error": 1.0 - dc,
        "rise_time_s": float(info["RiseTime"]),
        "stable": True,
    }


def margins(open_loop) -> dict:
    """Gain margin (dB), phase margin (deg) and their crossover frequencies (rad/s) of ``open_loop``."""
    with warnings.catch_warnings():  # python-control notes when it falls back to its FRD method
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, _sm, wpc, wgc, _wms = control.stability_margins(open_loop)
    gm_db = 20.0 * math.log10(gm) if gm is not None and np.isfinite(gm) and gm > 0 else math.inf
    return {
        "gain_margin_db": gm_db,
        "phase_margin_deg": float(pm) if np.isfinite(pm) else math.inf,
        "phase_crossover_rad_s": float(wpc) if np.isfinite(wpc) else None,
        "gain_crossover_rad_s": float(wgc) if np.isfinite(wgc) else None,
    }


def screen_step(num, den, horizon_s: float, *, threshold: float = 0.02, points: int = 1500) -> tuple[float, float] | None:
    """Fast estimate of (settling time s, overshoot %) of a stable continuous ``T = num/den``.

    For searches over many candidates. By partial fractions with distinct poles,
    ``T(s) = sum r_i / (s - p_i)`` with ``r_i = num(p_i) / den'(p_i)``, the unit step response is
    ``y(t) = sum r_i / p_i (exp(p_i t) - 1)``, evaluated on a grid dense up to ``horizon_s`` and
    geometric beyond it, out to eight time constants of the slowest pole. ``None`` if the loop is
    unstable, improper, has repeated poles or no positive final value (a biproper ``T`` adds its
    feedthrough ``D`` to the step response). The designs report
    :func:`step_metrics` (python-control's ``step_info``); this only ranks candidates.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den = np.atleast_1d(np.asarray(den, float))
    if num.size > den.size:
        return None
    feedthrough = 0.0
    if num.size == den.size:  # biproper: T = D + (num - D den)/den, the step starts at D
        feedthrough = num[0] / den[0]
        num = (num - feedthrough * den)[1:]
    p = np.roots(den)
    if np.any(p.real >= 0):
        return None
    if p.size > 1:
        gaps = np.abs(p[:, None] - p[None, :])
        np.fill_diagonal(gaps, np.inf)
        if np.min(gaps) < 1e-6 * max(np.max(np.abs(p)), 1.0):
            return None
    r = np.polyval(num, p) / np.polyval(np.polyder(den), p)
    t_end = max(8.0 / np.min(-p.real), 2.0 * horizon_s)
    t = np.concatenate([np.linspace(0.0, horizon_s, points), np.geomspace(horizon_s, t_end, 300)[1:]])
    w = r / p
    yf = float(np.real(-np.sum(w))) + feedthrough
    if not yf > 0:
        return None
    pt = np.outer(t, p)
    pt.real = np.maximum(pt.real, -60.0)  # exp(-60) ~ 1e-26 is 0 here; avoids slow denormal arithmetic
    y = np.real(np.exp(pt) * w).sum(axis=1) + yf  # elementwise: no BLAS call (thread start-up costs more)
    overshoot = max(0.0, 100.0 * (np.max(y) - yf) / yf)
    outside = np.flatnonzero(np.abs(y - yf) > threshold * yf)
    if not outside.size:
        return 0.0, overshoot
    last = outside[-1]
    return (float(t[last + 1]) if last + 1 < t.size else math.inf), overshoot


def slow_mode_amplitude(num, den, s_d: complex) -> float:
    """Largest step-response amplitude ``|r_i / p_i| / T(0)`` of a closed-loop pole slower than ``s_d``.

    The design pair at ``s_d`` dominates when every slower pole is nearly cancelled by a zero, i.e.
    when this is small (partial fractions of ``T = num/den``, distinct poles). 0 if none is slower.
    """
    num = np.atleast_1d(np.asarray(num, float))
    den = np.atleast_1d(np.asarray(den, float))
    p = np.roots(den)
    slow = p[p.real > 0.99 * s_d.real]
    if not slow.size:
        return 0.0
    dc = abs(np.polyval(num, 0.0) / np.polyval(den, 0.0))
    r = np.polyval(num, slow) / np.polyval(np.polyder(den), slow)
    return float(np.max(np.abs(r / slow)) / dc)
