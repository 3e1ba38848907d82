"""The twin's fast stepping equals the straightforward per-step formulation it replaces.

``Twin.advance`` precomputes what is constant over a call (held command and soil force), what the
field fixes in advance (tyre part of the input term, ground under the sensors) and steps the
sensors in runs. Here the same twin is also stepped the plain way -- per plant step: valve drive,
``x Phi + u Gamma``, hitch limits on the absolute states, then each sensor's ``step`` -- and both must
give the same depths, readings and hitch positions to floating-point reassociation (1e-12), on a case
that drives the hitch into its flow limit and end stops and lets the wheel leave the ground.
"""

import dataclasses

import numpy as np
import pytest

from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.plant.terrain import realise_field
from subsoil.sensors.ultrasonic import UltrasonicSensor
from subsoil.sensors.wheel import WheelSensor
from subsoil.sim.rng import BatchRNG, field_generators
from subsoil.sim.twin import Twin

# reassociation of sums of a few O(1) terms: far below the 1e-6 m the sensors resolve
TOL_M = 1e-12
TOL_V = 1e-11


def _plain_advance(tw: Twin, command, duration_s: float):
    """One call of ``Twin.advance`` written out per plant step, with the public per-step pieces."""
    steps = round(duration_s / tw.dt)
    hitch, hp = tw._hitch, tw.machine.hitch
    v0 = hp.v_nominal
    v = np.broadcast_to(np.asarray(command, float), (tw.batch,))
    f2t = tw.machine.wheel_sensor.frame_to_tine_tip
    lvdt = us = None
    vmax = tw.machine.hitch.max_tool_speed / tw.machine.hitch.height_per_volt
    hit = {"stop": False, "flow": False, "airborne": False}
    for _ in range(steps):
        ex = tw._exogenous(tw.k)
        absolute = tw.state[:, :2].copy()
        absolute[:, 0] += v0
        u = np.column_stack([ex[0], ex[1], ex[2], ex[3], tw._force, hitch.drive(absolute, v) - v0])
        tw.state = tw.state @ tw._phi_t + u @ tw._gam_t
        absolute = tw.state[:, :2].copy()
        absolute[:, 0] += v0
        hit["stop"] |= bool(np.any((absolute[:, 0] < hp.v_min) | (absolute[:, 0] > hp.v_max)))
        hit["flow"] |= bool(np.any(np.abs(absolute[:, 1]) > vmax))
        hitch.limit(absolute)
        tw.state[:, 0] = absolute[:, 0] - v0
        tw.state[:, 1] = absolute[:, 1]
        tw.k += 1
        frame = {n: tw._y0 + f2t + tw.state @ tw._frame_rows[n] for n in ("wheel", "ultrasonic")}
        at = {n: np.full(tw.batch, tw.x_tine + tw._ahead[n]) for n in ("wheel", "ultrasonic")}
        tw._wheel_state, lvdt = tw.wheel.step(tw._wheel_state, at["wheel"], frame["wheel"],
                                              tw._wheel_ground, tw.dt, tw.rng)
        tw._us_state, us = tw.ultrasonic.step(tw._us_state, at["ultrasonic"], frame["ultrasonic"],
                                              tw._us_ground, tw.dt, tw.rng)
        hit["airborne"] |= not WheelSensor.in_contact(tw._wheel_state).all()
    ex = tw._exogenous(tw.k)
    tw._force = tw._soil_force(ex, tw._depth(ex))
    return tw._depth(ex), lvdt, us, tw.state[:, 0] + v0, hit


@pytest.mark.parametrize("dead_band_v", [0.0, 0.05])
def test_advance_equals_the_per_step_formulation(dead_band_v):
    base = load_machine()
    # an under-damped hitch (tau lowered) overshoots a saturated command into its end stops
    machine = dataclasses.replace(base, hitch=dataclasses.replace(base.hitch, dead_band=dead_band_v, tau=1.0))
    hp = machine.hitch
    field = load_field("field-b")  # hard, cloddy, bouncy: the wheel leaves the ground now and then
    kw = dict(speed_m_s=1.5, length_m=15.0, batch=5, seed=7)
    fast, plain = Twin(machine, field, **kw), Twin(machine, field, **kw)
    rng = np.random.default_rng(3)
    # commands beyond the range held for 2.5 s (saturation, flow limit, overshoot into the end stops),
    # then random jumps across it; calls of 10 steps and some odd ones, one longer than a sampling
    # window (300 steps)
    n = kw["batch"]
    schedule = ([(np.full(n, hp.v_max + 1.0), 1 / 30)] * 75 + [(np.full(n, hp.v_min - 1.0), 1 / 30)] * 75
                + [(rng.uniform(hp.v_min - 1.0, hp.v_max + 1.0, size=n), d)
                   for d in [1 / 30] * 40 + [1 / 300, 7 / 300, 1.0, 13 / 300] + [1 / 30] * 20])
    seen = {"stop": False, "flow": False, "airborne": False}
    for command, duration in schedule:
        r = fast.advance(command, duration)
        depth, lvdt, us, position, hit = _plain_advance(plain, command, duration)
        assert fast.k == plain.k
        np.testing.assert_allclose(r.depth_true_m, depth, rtol=0, atol=TOL_M)
        np.testing.assert_allclose(r.hitch_position_v, position, rtol=0, atol=TOL_V)
        np.testing.assert_allclose(r.lvdt_v, lvdt, rtol=0, atol=TOL_V)
        np.testing.assert_allclose(r.ultrasonic_m, us, rtol=0, atol=TOL_M)
        np.testing.assert_allclose(fast.state, plain.state, rtol=0, atol=TOL_V)
        seen = {k: seen[k] or hit[k] for k in seen}
    assert all(seen.values()), f"the case must exercise every limit: {seen}"


def test_steps_sampled_at_once_equal_one_point_at_a_time():
    field = load_field("field-a")
    surface = realise_field(field, 5.0, batch=3, rng=np.random.default_rng(0))
    x = np.random.default_rng(1).uniform(surface.x[0], surface.x[-1], size=40)
    x[:2] = surface.x[0], surface.x[-1]  # both ends of the grid
    block = surface.sample_steps("soil", x)
    assert block.shape == (x.size, 3)
    for j, xj in enumerate(x):
        np.testing.assert_array_equal(block[j], surface.sample_rows("soil", np.full(3, xj)))


def _runs(sensor, prepared, state, x0, frame, dt, steps, rng_factory, runs):
    """Sensor stepped ``steps`` times, either one step at a time or in the given runs."""
    surface = prepared.surface
    layer = prepared.ground if isinstance(sensor, WheelSensor) else prepared.target
    x = x0 + 0.5 * dt * np.arange(1, steps + 1)  # 0.5 m/s along the line
    rng = rng_factory()
    airborne = False
    if runs is None:
        out = None
        for j in range(steps):
            state, out = sensor.step(state, np.full(surface.batch, x[j]), frame[j], prepared, dt, rng)
            airborne |= isinstance(sensor, WheelSensor) and not WheelSensor.in_contact(state).all()
        return state, out, rng, airborne
    go = sensor.roll if isinstance(sensor, WheelSensor) else sensor.listen
    done = 0
    for m in runs:
        block = slice(done, done + m)
        state, out = go(state, surface.sample_steps(layer, x[block]), frame[block], dt, rng)
        done += m
    return state, out, rng, airborne


@pytest.mark.parametrize("kind", ["wheel", "ultrasonic"])
@pytest.mark.parametrize("per_field_streams", [True, False])
def test_sensor_runs_equal_single_steps(kind, per_field_streams):
    # A run of m steps over pre-sampled ground is m calls of ``step``: same state, same last reading,
    # same random numbers consumed (the next draw agrees too).
    machine, field = load_machine(), load_field("field-b")
    batch, dt, steps = 4, 1 / 300, 60
    surface = realise_field(field, 4.0, batch=batch, rng=np.random.default_rng(5))
    if kind == "wheel":
        sensor = WheelSensor(machine.wheel_sensor, field)
        h0 = machine.wheel_sensor.nominal_frame_height
    else:
        sensor = UltrasonicSensor(machine.ultrasonic, field)
        h0 = 0.4
    prepared = sensor.prepare(surface)
    x0 = 0.5
    ground0 = surface.sample_rows(prepared.ground if kind == "wheel" else prepared.target, np.full(batch, x0))
    # the pivot goes down, then up by centimetres: the wheels are pressed on the ground, then some
    # leave it in the middle of the last run
    t = dt * np.arange(1, steps + 1)
    frame = (ground0 + h0)[None, :] - 0.03 * np.sin(2 * np.pi * 4.0 * t)[:, None] * np.linspace(0.5, 1.5, batch)

    def rng_factory():
        return BatchRNG(field_generators(9, batch), 64) if per_field_streams else np.random.default_rng(9)

    state0 = sensor.initial_state(batch, h0)
    one_state, one_out, one_rng, airborne = _runs(sensor, prepared, state0, x0, frame, dt, steps, rng_factory, None)
    runs = [1, 9, 1, 17, 2, 30]
    assert sum(runs) == steps
    run_state, run_out, run_rng, _ = _runs(sensor, prepared, state0, x0, frame, dt, steps, rng_factory, runs)
    np.testing.assert_array_equal(run_state, one_state)
    np.testing.assert_array_equal(run_out, one_out)
    np.testing.assert_array_equal(run_rng.standard_normal((batch,)), one_rng.standard_normal((batch,)))
    if kind == "wheel":
        assert airborne, "the case must let a wheel leave the ground"


def test_driving_off_the_surface_raises_before_anything_moves():
    from subsoil.errors import ModelError

    tw = Twin(load_machine(), load_field("field-a"), speed_m_s=2.0, length_m=2.0, batch=2, seed=1)
    with pytest.raises(ModelError, match="x outside the field surface"):
        for _ in range(2000):
            k, state, wheel = tw.k, tw.state.copy(), tw._wheel_state.copy()
            tw.advance(5.0, 1 / 30)
    assert tw.k == k
    np.testing.assert_array_equal(tw.state, state)
    np.testing.assert_array_equal(tw._wheel_state, wheel)
    # the sensors ahead of the tine leave the surface first (it ends lead_m past the pass)
    assert tw.x_tine < tw.surface.x[-1]


def test_looking_ahead_at_the_field_does_not_disturb_the_pass():
    machine, field = load_machine(), load_field("field-a")
    kw = dict(speed_m_s=0.5, length_m=6.0, batch=2, seed=4)
    quiet, curious = Twin(machine, field, **kw), Twin(machine, field, **kw)
    for i in range(40):
        curious.field_inputs(curious.k + 700 if i % 2 else max(curious.k - 300, 0))  # move its sampling window
        looked, plain = curious.advance(5.5, 1 / 30), quiet.advance(5.5, 1 / 30)
        np.testing.assert_array_equal(looked.depth_true_m, plain.depth_true_m)
        np.testing.assert_array_equal(looked.lvdt_v, plain.lvdt_v)
