"""The loop hands the feed-forward of a planned set-point motion to the controller, and nothing else: a run
without a prescription calls the controller as before (no feed-forward argument, an empty ``term_ff_v``,
the same commands bit for bit); a controller that takes no feed-forward is refused one."""

from __future__ import annotations

import numpy as np
import pytest

from subsoil.controllers.factory import from_json
from subsoil.controllers.feedforward import SetpointFeedForward, SetpointMotion
from subsoil.controllers.safety import SafetySupervisor
from subsoil.design.for_machine import design_for_machine
from subsoil.hardware.loop import ControlLoop, VirtualClock
from subsoil.hardware.settings import load_realtime
from subsoil.hardware.sim import SimBackend, pass_length_m
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.runlog import RunLogReader, RunLogWriter
from subsoil.sim.settings import load_sim_settings
from subsoil.sim.twin import Twin

RT = load_realtime()
MACHINE = load_machine()
SP = RT.loop.setpoint_depth
SECONDS = 4.0


@pytest.fixture(scope="module")
def designs():
    settings = load_sim_settings()
    return {kind: design_for_machine(kind, MACHINE, settings) for kind in ("pidf", "lead")}


class Spy:
    """A controller that records the keyword arguments of every step."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []
        self.accepts_feedforward = getattr(inner, "accepts_feedforward", False)

    def step(self, *args, **kw):
        self.calls.append(dict(kw))
        return self.inner.step(*args, **kw)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def run(path, controller, **loop_kw):
    fs = controller.fs
    twin = Twin(MACHINE, load_field("field-a"), speed_m_s=RT.sim.speed,
                length_m=pass_length_m(RT.sim.speed, SECONDS, fs), seed=4, setpoint_depth_m=SP)
    backend = SimBackend(twin, 1 / fs)
    clock = VirtualClock()
    with RunLogWriter(path, meta={}, commit_interval_s=0.5) as log:
        ControlLoop(backend, controller, backend.conversion(),
                    SafetySupervisor(RT.safety, hold_command_v=MACHINE.hitch.v_nominal), rate_hz=fs, setpoint_m=SP,
                    log=log, clock=clock, sleep=clock.sleep, **loop_kw).run(duration_s=SECONDS)
    with RunLogReader(path) as r:
        return r.cycles()


def test_without_a_planned_motion_the_controller_gets_no_feed_forward(tmp_path, designs):
    plain = Spy(from_json(designs["pidf"]))
    c0 = run(tmp_path / "plain.sqlite", plain)
    # a feed-forward configured, but the set point is a plain number each cycle (nothing planned)
    held = Spy(from_json(designs["pidf"]))
    c1 = run(tmp_path / "held.sqlite", held, setpoint_of=lambda frame: SP,
             feedforward=SetpointFeedForward.of_hitch(MACHINE.hitch))
    assert plain.calls and all("feedforward" not in kw for kw in plain.calls + held.calls)
    assert np.all(np.isnan(c0["term_ff_v"])) and np.all(np.isnan(c1["term_ff_v"]))
    assert np.array_equal(c0["command_v"], c1["command_v"])  # bit for bit
    # a planned motion: the feed-forward goes to the controller every cycle and is logged in auto
    moving = Spy(from_json(designs["pidf"]))
    c2 = run(tmp_path / "moving.sqlite", moving, setpoint_of=lambda frame: SetpointMotion(SP, 0.01),
             feedforward=SetpointFeedForward.of_hitch(MACHINE.hitch))
    lead = -0.01 / SetpointFeedForward.of_hitch(MACHINE.hitch).inverse.speed_per_volt
    assert all(kw["feedforward"] == pytest.approx(lead) for kw in moving.calls)
    auto = c2["mode"] == "auto"
    assert auto.any() and np.all(c2["term_ff_v"][auto] == pytest.approx(lead))


def test_a_controller_without_a_feed_forward_input_is_refused_one(designs):
    with pytest.raises(ValueError, match=r"^DiscreteTF takes no set-point feed-forward$"):
        ControlLoop(None, from_json(designs["lead"]), None, None, rate_hz=30.0, setpoint_m=SP,
                    feedforward=SetpointFeedForward.of_hitch(MACHINE.hitch))
