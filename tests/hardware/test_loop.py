"""The fixed-rate loop on a virtual clock: no drift, overruns, closed loop, logging, safe end."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rt_helpers import LINEAR, FlatHitchPlant, PController

from subsoil.controllers.safety import SafetySupervisor
from subsoil.hardware.loop import ControlLoop, VirtualClock
from subsoil.hardware.settings import load_realtime
from subsoil.runlog import RunLogReader, RunLogWriter

RT = load_realtime()
RATE = RT.loop.rate
T = 1 / RATE
SP = RT.loop.setpoint_depth


def make_loop(backend, controller=None, *, clock=None, sleep=None, log=None, safety=None):
    clock = clock or VirtualClock()
    return ControlLoop(backend, controller or PController(), LINEAR,
                       SafetySupervisor(safety or RT.safety, hold_command_v=5.0), rate_hz=RATE, setpoint_m=SP,
                       log=log, clock=clock, sleep=sleep or clock.sleep, busy_wait_s=0.0)


class LateSleeper(VirtualClock):
    """Every sleep overshoots by a random 0-3 ms, like a loaded kernel."""

    def __init__(self, seed=0):
        super().__init__(100.0)
        self.rng = np.random.default_rng(seed)
        self.wakes = []

    def sleep(self, d):
        super().sleep(d + self.rng.uniform(0, 3e-3))
        self.wakes.append(self.now_s)


def test_absolute_deadlines_do_not_drift():
    clock = LateSleeper()
    plant = FlatHitchPlant(T)
    loop = make_loop(plant, clock=clock, sleep=clock.sleep)
    st = loop.run(cycles=600)
    assert st.cycles == 600 and st.overruns == 0
    wakes = np.array(clock.wakes)
    k = np.arange(1, wakes.size + 1)
    late = wakes - (100.0 + k * T)
    # each wake-up is late by its own overshoot only (<= 3 ms), never the sum of earlier ones
    assert late.min() >= 0 and late.max() <= 3e-3 + 1e-9
    assert st.jitter_percentile_ms(100) <= 3.0 + 1e-6


def test_overrun_is_counted_and_missed_slots_skipped():
    clock = VirtualClock()

    class SlowAtFive(FlatHitchPlant):
        calls = 0

        def read(self):
            self.calls += 1
            if self.calls == 5:
                clock.sleep(2.5 * T)  # this cycle takes 2.5 periods
            return super().read()

    plant = SlowAtFive(T)
    st = make_loop(plant, clock=clock).run(duration_s=1.0)
    assert st.overruns == 1 and st.skipped == 2
    assert st.cycles == int(round(1.0 / T)) - 2


def test_closed_loop_settles_at_the_setpoint_and_is_logged(tmp_path):
    plant = FlatHitchPlant(T, depth_at_nominal_m=SP + 0.05)  # starts 5 cm too deep
    with RunLogWriter(tmp_path / "run.sqlite", commit_interval_s=0.2) as log:
        st = make_loop(plant, log=log).run(duration_s=10.0)
    # P control of a type-0 plant: static error e = d0_err / (1 + kp * k_h) with kp = 20 V/m
    k_h = plant.hitch.params.height_per_volt
    expected = SP + 0.05 / (1 + 20.0 * k_h)
    assert plant.depth_m() == pytest.approx(expected, abs=2e-4)
    assert plant.writes[-1] is None  # the command stops when the loop ends
    with RunLogReader(tmp_path / "run.sqlite") as r:
        c = r.cycles()
    assert c["t_s"].size == st.cycles == 300
    assert set(c["mode"]) == {"auto"}
    np.testing.assert_allclose(c["depth_measured_m"], c["depth_true_m"], atol=5e-5)  # 5 sigma of 1e-4 V noise * 0.1 m/V
    np.testing.assert_array_equal(c["command_v"], np.array([w for w in plant.writes[:-1]]))


def test_fault_goes_to_the_safe_state_and_is_logged(tmp_path):
    class NanBurst(FlatHitchPlant):
        def read(self):
            f = super().read()
            if 1.0 <= f.t_s < 1.2:
                from dataclasses import replace
                return replace(f, lvdt_v=math.nan)
            return f

    plant = NanBurst(T)
    with RunLogWriter(tmp_path / "run.sqlite", commit_interval_s=0.2) as log:
        make_loop(plant, log=log).run(duration_s=3.0)
    with RunLogReader(tmp_path / "run.sqlite") as r:
        c, faults = r.cycles(), r.faults()
    assert [f["kind"] for f in faults] == ["nan"]
    assert faults[0]["t_s"] == pytest.approx(1.0, abs=T)
    # cleared clear_time after the cause went away at 1.2 s
    assert faults[0]["cleared_t_s"] == pytest.approx(1.2 + RT.safety.clear_time, abs=T + 1e-9)
    bad = c["mode"] == "fault"
    assert np.all(c["command_v"][bad] == RT.safety.raise_command)
    assert all("nan" in f for f in c["fault"][bad])
    assert c["mode"][-1] == "auto"


def test_limit_status_reaches_the_controller_as_saturation():
    from dataclasses import replace

    class Limited(FlatHitchPlant):
        def read(self):
            f = super().read()
            return replace(f, saturated=15 <= self.k < 30)  # 0.5 s to 1.0 s

    ctrl = PController()
    make_loop(Limited(T), ctrl).run(duration_s=1.5)
    flags = np.array(ctrl.saturated)
    k = np.arange(flags.size)
    np.testing.assert_array_equal(flags, (k >= 15) & (k < 30))


def test_stop_from_outside_ends_the_run_and_stops_commanding():
    plant = FlatHitchPlant(T)
    loop = make_loop(plant)
    loop.on_cycle = lambda rec: loop.stop() if rec.k == 9 else None
    st = loop.run(duration_s=10.0)
    assert st.cycles == 10 and plant.writes[-1] is None


def test_limit_status_freezes_the_pid_integrator():
    """Anti-windup end to end: while the hitch reports a limit, the PID's integral does not move."""
    from dataclasses import replace

    from subsoil.controllers.pid import PID, PIDGains

    class LimitedDeep(FlatHitchPlant):
        def read(self):
            f = super().read()
            return replace(f, saturated=30 <= self.k < 60)

    pid = PID(PIDGains(kp=20.0, ki=20.0), RATE, v_min=0.0, v_max=10.0, v_nominal=5.0)
    integ = []
    loop = make_loop(LimitedDeep(T, depth_at_nominal_m=SP + 0.05), pid)
    loop.on_cycle = lambda rec: integ.append(float(pid.integrator))
    loop.run(duration_s=3.0)
    integ = np.array(integ)
    assert np.ptp(integ[30:60]) == 0.0  # held while saturated
    assert abs(integ[29] - integ[0]) > 1e-3 and abs(integ[89] - integ[60]) > 1e-3  # integrating otherwise


def test_managed_garbage_collection_runs_in_slack_and_is_restored(monkeypatch):
    import gc

    calls = []
    monkeypatch.setattr(gc, "collect", lambda generation=2: calls.append(generation) or 0)
    clock = VirtualClock()
    loop = ControlLoop(FlatHitchPlant(T), PController(), LINEAR, SafetySupervisor(RT.safety, hold_command_v=5.0),
                       rate_hz=RATE, setpoint_m=SP, clock=clock, sleep=clock.sleep, gc_slack_s=0.001,
                       gc_full_every=5)
    assert gc.isenabled()
    seen = []
    loop.on_cycle = lambda rec: seen.append(gc.isenabled())
    loop.run(cycles=12)
    assert gc.isenabled(), "automatic collection is back after the run"
    assert not any(seen), "no automatic collection during the run"
    assert calls.count(2) == 2 and calls.count(0) == 10  # full after cycles 5 and 10, young otherwise
