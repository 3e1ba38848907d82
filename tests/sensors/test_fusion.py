"""On-line sinkage fusion: tracks a sinkage step, ignores stubble echoes, exact Kalman algebra."""

import numpy as np
import pytest

from subsoil.errors import ModelError
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.plant.terrain import FieldSurface, realise_field
from subsoil.sensors.comparison import drive_sensors, surface_lead_m
from subsoil.sensors.fusion import FusionParams, SinkageEstimator

MACHINE = load_machine()


def _run_filter(driven, start_m):
    est = SinkageEstimator(MACHINE.sinkage_fusion)
    st = est.initial_state(driven.wheel_m.shape[0], start_m)
    dx = float(np.diff(driven.x_m).mean())
    out, acc = [], []
    for k in range(driven.x_m.size):
        st, s, a = est.step(st, driven.wheel_m[:, k], driven.ultrasonic_m[:, k], dx)
        out.append(s)
        acc.append(a)
    return np.array(out), np.array(acc)


def test_tracks_a_sinkage_step_change():
    field = load_field("field-a").without("stubble")
    rng = np.random.default_rng(21)
    surf = realise_field(field, 30.0, batch=4, rng=rng, lead_m=surface_lead_m(MACHINE))
    # sinkage 5 mm, then 15 mm from x = 15 m (wetter patch), with the field's own variation on top
    truth = np.where(surf.x < 15.0, 0.005, 0.015)
    sinkage = np.clip(truth + (surf.sinkage - field.contact.sinkage), 0.0, None)
    surf = FieldSurface(x=surf.x, soil=surf.soil, tyre=surf.tyre, clods=surf.clods, stubble=surf.stubble,
                        sinkage=sinkage)
    driven = drive_sensors(MACHINE, field, surf, length_m=30.0, speed_m_s=0.5, rate_hz=300.0, rng=rng)
    est, accepted = _run_filter(driven, MACHINE.wheel_sensor.sinkage_correction)
    x = driven.x_m
    before = est[(x > 9.0) & (x < 14.8)].mean(axis=0)
    after = est[(x > 22.0)].mean(axis=0)
    # within 3 mm of the truth on both sides (a mean correction factor would be 5 mm off on each); the
    # sensors disagree by ~5 mm rms over ~1 m on this soil, which is what limits the estimate
    np.testing.assert_allclose(before, 0.005, atol=0.003)
    np.testing.assert_allclose(after, 0.015, atol=0.003)
    assert accepted.mean() > 0.8  # clean soil: the one-sided echo gate trims only the upper tail


def test_stubble_echoes_are_gated_out():
    field = load_field("field-a")
    rng = np.random.default_rng(22)
    surf = realise_field(field, 25.0, batch=3, rng=rng, lead_m=surface_lead_m(MACHINE))
    driven = drive_sensors(MACHINE, field, surf, length_m=25.0, speed_m_s=0.5, rate_hz=300.0, rng=rng)
    est, accepted = _run_filter(driven, MACHINE.wheel_sensor.sinkage_correction)
    plain_mean = (driven.wheel_m - driven.ultrasonic_m).mean(axis=1)
    truth = field.contact.sinkage
    assert np.all(plain_mean > truth + 0.008)  # stalk tops bias the plain mean by about a centimetre or more
    # the estimate over the second half of the line stays within 4 mm of the truth
    np.testing.assert_allclose(est[driven.x_m > 12.0].mean(axis=0), truth, atol=0.004)
    assert 0.4 < accepted.mean() < 0.9


def test_kalman_update_closed_form():
    # one accepted sample: P' = P + q^2 dx, R = r^2 max(1, l/dx), K = P'/(P'+R), s = s0 + K (d - s0)
    p = FusionParams(process_noise=0.01, disagreement=0.004, disagreement_length=0.5, gate=3.0, gate_echo=1.5,
                     initial_sd=0.005)
    est = SinkageEstimator(p)
    st = est.initial_state(2, 0.010)
    dx = 0.1
    var = 0.005**2 + 0.01**2 * dx
    r2 = 0.004**2 * 0.5 / dx
    k = var / (var + r2)
    st2, s, acc = est.step(st, np.array([0.462, 0.9]), np.array([0.45, 0.45]), dx)
    assert acc.tolist() == [True, False]  # a 0.44 m innovation is far outside the echo gate
    assert s[0] == pytest.approx(0.010 + k * (0.012 - 0.010), rel=1e-12)
    assert st2[0, 1] == pytest.approx(var * (1 - k), rel=1e-12)
    assert s[1] == 0.010 and st2[1, 1] == pytest.approx(var, rel=1e-12)  # rejected: predict only
    _, _, acc = est.step(st2, np.array([np.nan, 0.46]), np.array([0.45, 0.45]), dx)
    assert acc.tolist() == [False, True]
    # one-sided: -2 sigma is accepted, +2 sigma (an early echo) is not
    spread = np.sqrt(var + 0.004**2)
    _, _, acc = est.step(st, 0.45 + 0.010 + np.array([-2.0, 2.0]) * spread,
                         np.array([0.45, 0.45]), dx)
    assert acc.tolist() == [True, False]
    with pytest.raises(ModelError, match=r"dx_m must be a finite distance > 0 m, got 0.0"):
        est.step(st2, np.zeros(2), np.zeros(2), 0.0)
