"""UC2000 ultrasonic sensor: first echo from the highest point in the beam, lag, hold, noise."""

import numpy as np
import pytest

from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.plant.terrain import FieldSurface
from subsoil.sensors.ultrasonic import UltrasonicSensor, beam_top

PARAMS = load_machine().ultrasonic


def _surface(x, soil, stubble=None):
    soil = np.atleast_2d(soil)
    stubble = np.zeros_like(soil) if stubble is None else np.atleast_2d(stubble)
    return FieldSurface(x=x, soil=soil, tyre=soil, clods=np.zeros_like(soil), stubble=stubble)


def test_beam_sees_a_stalk_over_its_footprint():
    dx = 0.01
    x = np.arange(0, 2, dx)
    stalk = np.where(np.abs(x - 1.0) < dx / 2, 0.2, 0.0)
    top = beam_top(stalk[None, :], PARAMS.footprint, dx)[0]
    seen = x[top > 0.1]
    # a point target is seen while it is within half a footprint of the beam centre
    assert seen.min() == pytest.approx(1.0 - PARAMS.footprint / 2, abs=dx / 2)
    assert seen.max() == pytest.approx(1.0 + PARAMS.footprint / 2, abs=dx / 2)


def test_reading_is_late_by_the_lag_and_held_between_updates():
    dx, dt = 0.01, 1 / 300
    x = np.arange(-1, 20, dx)
    surf = _surface(x, np.zeros(x.size))
    p = PARAMS
    sensor = UltrasonicSensor(p.__class__(**{**p.__dict__, "noise": 0.0}), load_field("asphalt"))
    prep = sensor.prepare(surf)
    st = sensor.initial_state(1, 0.45)
    t_jump, out = 0.5, []
    rng = np.random.default_rng(0)
    for k in range(600):
        t = k * dt
        frame = 0.45 + (0.05 if t >= t_jump else 0.0)
        st, d = sensor.step(st, np.array([0.5 * t]), np.array([frame]), prep, dt, rng)
        out.append(d[0])
    out = np.array(out)
    t = np.arange(600) * dt
    first = t[np.argmax(out > 0.47)]
    # the jump shows after the lag, at the next update (within one update period)
    assert t_jump + p.lag - dt / 2 <= first <= t_jump + p.lag + 1 / p.update_rate + dt
    changes = np.count_nonzero(np.diff(out[:150]) != 0) + np.count_nonzero(np.diff(out[150:]) != 0)
    assert changes <= 1
    assert out[-1] == pytest.approx(0.50)


def test_noise_rms_and_stubble_tops():
    dx, dt = 0.01, 1 / 300
    x = np.arange(-1, 60, dx)
    rng = np.random.default_rng(2)
    stubble = np.where(rng.uniform(size=x.size) < 0.05, 0.15, 0.0)
    surf = _surface(x, np.zeros(x.size), stubble)
    sensor = UltrasonicSensor(PARAMS, load_field("field-a"))
    prep = sensor.prepare(surf)
    st = sensor.initial_state(1, 0.45)
    d = []
    for k in range(3000):
        st, di = sensor.step(st, np.array([0.2 * k * dt]), np.array([0.45]), prep, dt, rng)
        d.append(di[0])
    d = np.array(d[60:])
    # stalks in the beam shorten the distance by their height; bare soil reads 0.45 m +- 1 mm (robust
    # spread: the beam's edge passing a stalk gives a few readings in between)
    bare = d[np.abs(d - 0.45) < 0.01]
    mad_sd = 1.4826 * np.median(np.abs(bare - np.median(bare)))
    assert mad_sd == pytest.approx(PARAMS.noise, rel=0.2)
    assert np.median(bare) == pytest.approx(0.45, abs=2e-4)
    assert d.min() == pytest.approx(0.45 - 0.15, abs=5 * PARAMS.noise)
