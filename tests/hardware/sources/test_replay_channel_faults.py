"""A run on a sensor source whose channels fault replays to the same faults and commands: the loop
logs each change of the faulty channels as an event, and the replay puts them back into its frames."""

import json

import can
import cantools
import numpy as np

from subsoil.controllers.safety import SafetySupervisor
from subsoil.hardware.convert import DepthConversion
from subsoil.hardware.loop import ControlLoop, VirtualClock
from subsoil.hardware.replay import ReplayBackend
from subsoil.hardware.settings import load_realtime
from subsoil.hardware.sources import ChannelSensors, example_dbc_path, load_sensors
from subsoil.hardware.sources.can_module import CanSensorReader
from subsoil.machine import load_machine
from subsoil.runlog import RunLogReader, RunLogWriter
from subsoil.controllers.base import ManualMode

RT = load_realtime()
RATE = RT.loop.rate
# cycles in which the module sends no frame: the LVDT goes stale (> 0.1 s), though not for the
# watchdog's 0.3 s (a replay has no sample ages to repeat it by)
SILENT = range(30, 37)
OVERLOAD = range(60, 70)  # cycles in which the draught reads beyond its range


class PI(ManualMode):
    v_min, v_max = 0.0, 10.0

    def __init__(self):
        self.i = 0.0

    def step(self, measurement, setpoint, dt, *, saturated=False):
        if self.manual:
            return float(self._manual)
        e = float(measurement) - float(setpoint)
        self.i += 10.0 * e * dt
        return float(np.clip(5.0 + 20.0 * e + self.i, 0.0, 10.0))


class ModuleBackend:
    """The CAN module's frames arrive between cycles (one per write), the hitch is not modelled."""

    name = "test-module"

    def __init__(self, clock):
        self.db = cantools.database.load_file(str(example_dbc_path()))
        settings = load_sensors("can-module")
        chans = settings.sourced("can")[:2]  # lvdt, draught
        self.module = CanSensorReader(self.db, chans, clock=clock)
        self.sensors = ChannelSensors(settings.__class__(where="test", channels=chans), [self.module], clock=clock)
        self.k = 0
        self.rng = np.random.default_rng(4)
        self._send()

    def _send(self):
        msg = self.db.get_message_by_name("AnalogInputs1")
        volts = 4.5 + 0.01 * float(self.rng.standard_normal())
        draught = 12.0 if self.k in OVERLOAD else 1.2  # V: 24 kN is beyond the 20 kN load cell
        if self.k not in SILENT:
            data = msg.encode({"Ain1": volts, "Ain2": draught, "Ain3": 0.0, "Ain4": 0.0})
            self.module.on_message(can.Message(arbitration_id=msg.frame_id, is_extended_id=True, data=data))

    def read(self):
        return self.sensors.read()

    def write(self, command_v):
        self.k += 1
        self._send()

    def close(self):
        self.sensors.close()


def test_channel_faults_replay_to_the_same_faults_and_commands(tmp_path):
    conv = DepthConversion.from_machine(load_machine())
    clock = VirtualClock()
    backend = ModuleBackend(clock)
    path = tmp_path / "run.sqlite"
    sup = SafetySupervisor(RT.safety, hold_command_v=5.0)
    with RunLogWriter(path, meta={"rate_hz": RATE, "conversion": conv.spec}, commit_interval_s=0.2) as log:
        ControlLoop(backend, PI(), conv, sup, rate_hz=RATE, setpoint_m=0.15, log=log, clock=clock,
                    sleep=clock.sleep).run(cycles=100)
    with RunLogReader(path) as r:
        modes = r.cycles()["mode"]
        events = [e for e in r.events() if e["kind"] == "sensors"]
    # the stale LVDT sent the safe state (after 0.1 s without a frame); the overloaded load cell did not
    assert {f.kind for f in sup.history} == {"lvdt", "draught"}
    # the newest frame is a period old at each read; four periods without one are 0.13 s
    assert set(modes[SILENT.start + 3:SILENT.stop]) == {"fault"} and set(modes[OVERLOAD]) == {"auto"}
    # one event per change of the faulty channels: the silent module's draught goes stale after its 0.2 s too
    assert [[ch for ch, _ in json.loads(e["detail"])] for e in events] == [
        ["lvdt"], ["lvdt", "draught"], [], ["draught"], []]

    replay = ReplayBackend(path)
    clock = VirtualClock()
    sup2 = SafetySupervisor(RT.safety, hold_command_v=5.0)
    ControlLoop(replay, PI(), replay.conversion(), sup2, rate_hz=replay.rate_hz(), setpoint_m=replay.setpoint_m(),
                clock=clock, sleep=clock.sleep).run()
    assert replay.compare()["identical"] == 100
    assert [(f.kind, f.reason, f.t_s, f.cleared_t_s) for f in sup2.history] == \
        [(f.kind, f.reason, f.t_s, f.cleared_t_s) for f in sup.history]
