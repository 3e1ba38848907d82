"""The pass on both cores gives the numbers of the pass on one, bit for bit.

The compiled kernel steps each field on its own (numba ``prange`` over the fields); the fields of a
large batch are drawn on two threads, the noise streams refilled on two, the wheel's envelope computed
beside the rest of the twin. Held here: the kernel on two threads equals it on one; a stretch run again
(the batch's contact re-test at a hanging wheel) starts from exactly where it started; the threaded
draws equal the one-thread draws and the fields drawn one by one; the envelope computed in blocks of
profiles equals its definition.
"""

import dataclasses
import math
import os

import numba
import numpy as np
import pytest

from subsoil.controllers.pid import PID, PIDGains
from subsoil.machine import load_machine
from subsoil.plant import terrain
from subsoil.plant.field import load_field
from subsoil.plant.terrain import LAYERS, realise_field, realise_fields
from subsoil.sensors.wheel import rolling_envelope
from subsoil.sim import kernel as kmod
from subsoil.sim import rng as rng_module
from subsoil.sim import twin as twin_module
from subsoil.sim.bank import ControllerBank
from subsoil.sim.closed_loop import run_pass
from subsoil.sim.rng import BatchRNG, field_generators
from subsoil.sim.settings import load_sim_settings
from subsoil.sim.twin import Twin
from subsoil.threads import row_blocks

ONE_THREAD = 10**9  # fields per thread: never a second thread


def _hard_case():
    """A bank on field B that drives the hitch into its limits (the case of tests/sim/test_kernel.py's
    limits test), on a wheel arm whose stroke ends just below the frame's working height, so wheels
    hang from the arm's stop now and then."""
    base, settings = load_machine(), load_sim_settings()
    machine = dataclasses.replace(base, hitch=dataclasses.replace(base.hitch, tau=1.0),
                                  wheel_sensor=dataclasses.replace(base.wheel_sensor, stroke_max=0.5))
    hp = machine.hitch

    def pid(v_nominal, kp):
        return PID(PIDGains(kp=kp, ki=kp / 2, kd=kp / 100, tf=0.02), settings.control_rate, v_min=hp.v_min,
                   v_max=hp.v_max, v_nominal=v_nominal)

    def bank():
        return ControllerBank([pid(hp.v_nominal, 1000.0), pid(hp.v_max, 0.0), pid(hp.v_min, 0.0)], 2,
                              hp.v_nominal, settings.control_rate)

    kw = dict(speed_m_s=1.5, length_m=8.0, batch=6, seed=7, settings=settings, setpoint_depth_m=0.12)
    return machine, load_field("field-b"), bank, kw


def _records(res):
    return {name: getattr(res, name) for name in (*kmod.CHANNELS, "t_s", "x_m")}


def _assert_identical(a, b):
    for name, value in _records(a).items():
        np.testing.assert_array_equal(_records(b)[name], value, err_msg=name)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two threads")
def test_the_kernel_on_two_threads_equals_it_on_one(monkeypatch):
    machine, field, bank, kw = _hard_case()
    used = {}
    for fields_per_thread in (ONE_THREAD, 1):
        monkeypatch.setattr(kmod, "FIELDS_PER_THREAD", fields_per_thread)
        c = bank()
        res = run_pass(machine, field, c, kernel="compiled", **kw)
        used[fields_per_thread] = res, numba.get_num_threads(), [(p.integrator.copy(), p.last_command.copy())
                                                                 for p in c.controllers]
    (one, t1, s1), (two, t2, s2) = used[ONE_THREAD], used[1]
    assert (t1, t2) == (1, 2)
    _assert_identical(one, two)
    for (i1, c1), (i2, c2) in zip(s1, s2):
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(c1, c2)


def test_a_stretch_run_again_starts_where_it_started(monkeypatch):
    # Claim a wheel near the ground at every step of the first run of each stretch where some wheel
    # hung: the stretch is run again from its start with the batch's hanging steps, which must give the
    # numbers of the run that was not repeated (no wheel was really that near) and the reference's.
    machine, field, bank, kw = _hard_case()
    plain = run_pass(machine, field, bank(), kernel="compiled", **kw)
    real = kmod._kernel()
    runs = []

    def claims_a_near_wheel(*args):
        out = real(*args)
        hang_all, hang, near = args[-3:]
        runs.append((args[0], bool(hang_all.any()), bool(hang.any())))
        if not hang_all.any() and hang.any():
            near[...] = 1
        return out

    monkeypatch.setattr(kmod, "_KERNEL", claims_a_near_wheel)
    again = run_pass(machine, field, bank(), kernel="compiled", **kw)
    repeated = [kc for kc, taken, _ in runs if taken]
    assert repeated, "the case must let a wheel hang from the arm's stop"
    assert all(any(kc == k and not taken and hung for k, taken, hung in runs) for kc in repeated)
    _assert_identical(plain, again)
    monkeypatch.setattr(kmod, "_KERNEL", real)
    ref = run_pass(machine, field, bank(), kernel="python", **kw)
    for name in ("depth_true_m", "lvdt_v", "ultrasonic_m", "hitch_position_v"):
        np.testing.assert_allclose(getattr(again, name), getattr(ref, name), rtol=0, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("cpus", [2, 3])
def test_fields_drawn_on_threads_are_the_fields_drawn_one_by_one(monkeypatch, cpus):
    field = load_field("field-a")
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cpus)))  # as many threads, whatever the box
    batch = cpus * terrain._FIELDS_PER_THREAD + 3
    cuts = [a for a, _ in row_blocks(batch, terrain._FIELDS_PER_THREAD)]
    assert len(cuts) == cpus
    threaded = realise_fields(field, 2.0, field_generators(9, batch))
    monkeypatch.setattr(terrain, "_FIELDS_PER_THREAD", ONE_THREAD)
    serial = realise_fields(field, 2.0, field_generators(9, batch))
    gens = field_generators(9, batch)
    for layer in LAYERS:
        np.testing.assert_array_equal(getattr(threaded, layer), getattr(serial, layer), err_msg=layer)
    for i in sorted({0, batch - 1, *cuts, *(c - 1 for c in cuts[1:])}):  # either side of every threads' cut
        one = realise_field(field, 2.0, batch=1, rng=gens[i])
        for layer in LAYERS:
            np.testing.assert_array_equal(getattr(threaded, layer)[i], getattr(one, layer)[0], err_msg=layer)


@pytest.mark.parametrize("cpus", [2, 3])
def test_noise_refilled_on_threads_is_each_fields_own_stream(monkeypatch, cpus):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cpus)))
    batch = cpus * rng_module._FIELDS_PER_THREAD + 1
    r = BatchRNG(field_generators(4, batch), 50)
    got = np.concatenate([r.standard_normal((batch, k)) for k in (30, 40, 90, 1)], axis=1)
    want = np.stack([g.standard_normal(161) for g in field_generators(4, batch)])
    np.testing.assert_array_equal(got, want)


def test_the_twins_preparations_on_threads_are_the_same(monkeypatch):
    machine, field = load_machine(), load_field("field-b")
    kw = dict(speed_m_s=1.0, length_m=1.0, batch=4, seed=5)
    monkeypatch.setattr(twin_module, "_PREPARE_ON_THREADS", 1)
    threaded = Twin(machine, field, **kw)
    monkeypatch.setattr(twin_module, "_PREPARE_ON_THREADS", ONE_THREAD)
    serial = Twin(machine, field, **kw)
    np.testing.assert_array_equal(threaded._wheel_ground.ground, serial._wheel_ground.ground)
    np.testing.assert_array_equal(threaded._us_ground.target, serial._us_ground.target)
    for name in ("front", "rear"):
        for a, b in zip(threaded._tyres[name], serial._tyres[name]):
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(threaded._rho, serial._rho)
    np.testing.assert_array_equal(threaded._moisture, serial._moisture)
    np.testing.assert_array_equal(threaded.state, serial.state)
    # the tyres' slopes are numpy's gradient of their envelope
    height, slope = serial._tyres["front"]
    np.testing.assert_array_equal(slope, np.gradient(height, serial.surface.dx, axis=1))


def test_the_envelope_in_blocks_of_profiles_is_its_definition():
    # c(x) = max over grid offsets |j dx| <= r of p(x + j dx) + sqrt(r^2 - (j dx)^2) - r, ends clipped,
    # on more profiles than a block holds (a partial block at the end)
    p = np.random.default_rng(3).normal(0.0, 0.01, size=(19, 41))
    r, dx = 0.057, 0.01
    reach = math.floor(r / dx)
    want = np.array([[max(row[i + j] + (math.sqrt(r**2 - (j * dx) ** 2) - r if j else 0.0)
                          for j in range(-reach, reach + 1) if 0 <= i + j < row.size)
                      for i in range(row.size)] for row in p])
    np.testing.assert_array_equal(rolling_envelope(p, r, dx), want)
    np.testing.assert_array_equal(rolling_envelope(p[4], r, dx), want[4])


def test_passes_from_two_threads_at_once_are_each_their_own():
    # two threads driving compiled passes together (numba's thread pool takes one launch at a time:
    # the kernel's lock) give each the numbers it gives alone
    from concurrent.futures import ThreadPoolExecutor

    machine, field = load_machine(), load_field("soil-road")

    def one(seed):
        return run_pass(machine, field, None, speed_m_s=1.0, length_m=3.0, batch=3, seed=seed, kernel="compiled")

    alone = [one(s) for s in (1, 2)]
    with ThreadPoolExecutor(2) as pool:
        together = list(pool.map(one, (1, 2)))
    for a, b in zip(alone, together):
        _assert_identical(a, b)
