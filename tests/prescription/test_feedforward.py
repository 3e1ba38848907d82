"""The set-point feed-forward: the identified hitch's inverse (rate over the velocity gain on a ramp, the
hitch made to follow a planned trajectory without lag), inside the PID's anti-windup, and absent without a
planned motion."""

import math

import control
import numpy as np
import pytest

from subsoil.controllers.feedforward import HitchInverse, SetpointFeedForward, SetpointMotion
from subsoil.controllers.pid import PID, PIDGains
from subsoil.machine import load_machine

HITCH = load_machine().hitch
GAINS = PIDGains(kp=171.7, ki=176.1, kd=20.27, tf=0.0972)  # the shipped machine's PIDF (design_for_machine)
FS = 30.0


def pid(**kw):
    return PID(GAINS, FS, v_min=HITCH.v_min, v_max=HITCH.v_max, v_nominal=HITCH.v_nominal, **kw)


def test_a_constant_rate_ramp_needs_rate_over_the_hitchs_velocity_gain():
    inv = HitchInverse.of_hitch(HITCH)
    g_v = HITCH.height_per_volt * HITCH.k0k / HITCH.tau  # m/s per V of set point ahead of the links
    assert inv.speed_per_volt == pytest.approx(g_v, rel=1e-15)
    for rate in (0.075, -0.03):
        # at the depth the feedback holds, moving at a constant rate: the lead alone (deeper = lower command)
        assert inv.command_v(0.0, rate, 0.0) == pytest.approx(-rate / g_v, rel=1e-15)
    # further along the ramp the lower links' position is added: the depth change over k_h
    ff = SetpointFeedForward(inv)
    assert ff(SetpointMotion(0.08, 0.075)) == pytest.approx(-0.075 / g_v, rel=1e-15)
    assert ff(SetpointMotion(0.18, 0.075)) == pytest.approx(-0.10 / HITCH.height_per_volt - 0.075 / g_v, rel=1e-12)
    assert ff.reference_m == 0.08


def test_the_hitch_driven_by_the_feed_forward_follows_an_s_curve_without_lag():
    # an S-curve 0.08 -> 0.25 m (rate 0.075 m/s, acceleration 0.2 m/s^2) on the identified GT(s) alone
    T, rate, accel, dz = 1 / FS, 0.075, 0.2, 0.17
    t = np.arange(0.0, 8.0, T)
    t1 = rate / accel  # end of the bend into the ramp; the bend out of it mirrors it about the middle
    mid = (dz / rate + t1) / 2
    u = np.abs(t - 1.0 - mid)  # time from the middle of the S-curve
    half = np.clip(mid - u, 0.0, None)  # time since the nearer end of the S-curve
    v = np.where(half < t1, accel * half, rate)
    rise = np.where(half < t1, accel * half**2 / 2, accel * t1**2 / 2 + rate * (half - t1))  # from the nearer end
    d = 0.08 + np.where(t - 1.0 < mid, rise, dz - rise)
    a = np.where(half < t1, accel, 0.0) * np.where(t - 1.0 < mid, 1.0, -1.0) * (half > 0)
    ff = SetpointFeedForward.of_hitch(HITCH)
    cmd = np.array([ff(SetpointMotion(di, vi, ai)) for di, vi, ai in zip(d, v, a)])
    gt = control.tf([HITCH.height_per_volt * HITCH.k0k], [1.0, HITCH.tau, HITCH.k0k])
    height = control.forced_response(gt, t, cmd).outputs
    lag = np.abs(-height - (d - 0.08))
    # the position term alone leaves the hitch lagging by rate tau/K0K (73 mm on the ramp)
    pos_only = control.forced_response(gt, t, -(d - 0.08) / HITCH.height_per_volt).outputs
    assert np.max(np.abs(-pos_only - (d - 0.08))) > 0.05
    assert np.max(lag) < 2e-3  # what is left is the held samples' half-cycle delay
    assert abs(-height[-1] - dz) < 1e-4  # and at the zone's depth at the end


def test_anti_windup_holds_with_the_feed_forward_in_the_command():
    # the tine 2 cm too deep asks for a higher command; a feed-forward of +6 V puts the sum past v_max
    for aw in ("clamp", "back_calculation"):
        c = pid(anti_windup=aw)
        c.step(0.17, 0.15, 1 / FS, feedforward=6.0)
        start = float(c.integrator)
        for _ in range(90):
            v = c.step(0.17, 0.15, 1 / FS, feedforward=6.0)
        assert float(v) == HITCH.v_max
        if aw == "clamp":
            assert float(c.integrator) == start  # the integrator does not move into the saturation
        else:  # pulled back: no more than the command's headroom left in it
            assert float(c.integrator) <= HITCH.v_max - HITCH.v_nominal - 6.0 + 1e-9
        terms = c.components()
        assert float(terms["ff"]) == 6.0
        assert HITCH.v_nominal + float(terms["p"] + terms["i"] + terms["d"] + terms["ff"]) > HITCH.v_max
    # the same error without the feed-forward's 6 V: not saturated, the integrator winds as it should
    c = pid()
    c.step(0.17, 0.15, 1 / FS)
    start = float(c.integrator)
    for _ in range(10):
        c.step(0.17, 0.15, 1 / FS)
    assert float(c.integrator) > start


def test_in_manual_the_integrator_tracks_the_command_less_the_feed_forward():
    c = pid()
    c.set_manual(6.0)
    for _ in range(5):
        c.step(0.16, 0.15, 1 / FS, feedforward=-1.5)
    c.set_auto()
    v = float(c.step(0.16, 0.15, 1 / FS, feedforward=-1.5))
    assert abs(v - 6.0) < 0.3  # bumpless: the feed-forward was part of the command all along


def test_without_a_feed_forward_the_pid_is_the_feedback_law_bit_for_bit():
    rng = np.random.default_rng(7)
    meas = 0.25 + 0.02 * rng.standard_normal(300)
    sat = rng.random(300) < 0.05
    for aw in ("clamp", "back_calculation"):
        a, b = pid(anti_windup=aw), pid(anti_windup=aw)
        out_a = [float(a.step(m, 0.25, 1 / FS, saturated=s)) for m, s in zip(meas, sat)]
        out_b = [float(b.step(m, 0.25, 1 / FS, saturated=s, feedforward=None)) for m, s in zip(meas, sat)]
        assert out_a == out_b and "ff" not in a.components()
        # the commands hit both limits somewhere: the comparison covers the anti-windup paths
        assert min(out_a) == HITCH.v_min and max(out_a) == HITCH.v_max
        # a feed-forward changes them (so the comparison above could fail)
        c = pid(anti_windup=aw)
        assert [float(c.step(m, 0.25, 1 / FS, saturated=s, feedforward=0.5)) for m, s in zip(meas, sat)] != out_a


def test_a_non_finite_feed_forward_holds_the_last_command_and_latches_the_fault():
    c = pid()
    first = float(c.step(0.25, 0.25, 1 / FS, feedforward=0.0))
    assert float(c.step(0.25, 0.25, 1 / FS, feedforward=math.nan)) == first and bool(c.fault)
