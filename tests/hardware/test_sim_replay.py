"""The sim backend drives the twin through the loop; replaying its log reproduces the commands exactly."""

from __future__ import annotations

import numpy as np
import pytest

from subsoil.controllers.safety import SafetySupervisor
from subsoil.hardware.loop import ControlLoop, VirtualClock
from subsoil.hardware.replay import ReplayBackend
from subsoil.hardware.settings import load_realtime
from subsoil.hardware.sim import SimBackend
from subsoil.errors import ConfigError, DataError
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.runlog import RunLogReader, RunLogWriter
from subsoil.sim.twin import Twin
from subsoil.controllers.base import ManualMode

RT = load_realtime()
RATE = RT.loop.rate
SP = RT.loop.setpoint_depth
MACHINE = load_machine()


class PI(ManualMode):
    """A stateful test controller: any drift in its inputs would show in every later command."""

    fs = RATE
    v_min, v_max = 0.0, 10.0

    def __init__(self, kp=30.0, ki=15.0):
        self.kp, self.ki = kp, ki
        self.reset()

    def reset(self):
        self.i = 0.0

    def step(self, measurement, setpoint, dt, *, saturated=False):
        if self.manual:
            return np.asarray(self._manual, float)
        e = float(measurement) - float(setpoint)
        if not saturated:
            self.i += self.ki * e * dt
        return np.clip(5.0 + self.kp * e + self.i, 0.0, 10.0)


def sim_run(tmp_path, seconds=6.0, seed=11, controller=None, imu=None, imu_seed=5):
    twin = Twin(MACHINE, load_field("field-a"), speed_m_s=RT.sim.speed, length_m=RT.sim.speed * (seconds + 0.1),
                seed=seed, setpoint_depth_m=SP)
    backend = SimBackend(twin, 1 / RATE, imu=imu, imu_rng=np.random.default_rng(imu_seed))
    conv = backend.conversion()
    path = tmp_path / "sim.sqlite"
    clock = VirtualClock()
    seen = []
    with RunLogWriter(path, meta={"rate_hz": RATE, "conversion": conv.spec}, commit_interval_s=0.2) as log:
        loop = ControlLoop(backend, controller or PI(), conv, SafetySupervisor(RT.safety, hold_command_v=5.0),
                           rate_hz=RATE, setpoint_m=SP, log=log, clock=clock, sleep=clock.sleep,
                           on_cycle=lambda rec: seen.append(backend._readings))
        stats = loop.run(duration_s=seconds)
    return path, stats, seen


def test_sim_loop_measures_depth_as_the_twin_does(tmp_path):
    path, stats, seen = sim_run(tmp_path, seconds=3.0)
    assert stats.cycles == 90 and stats.overruns == 0
    with RunLogReader(path) as r:
        c = r.cycles()
    # every logged cycle is the twin at k / 30 s ...
    np.testing.assert_allclose(c["t_s"], np.arange(90) / RATE, atol=1e-12)
    assert np.all(np.isfinite(c["depth_true_m"])) and set(c["mode"]) == {"auto"}
    # ... and the loop's depth is bit for bit the twin's own wheel depth (same calibration, geometry,
    # sinkage). on_cycle runs after the write, so seen[k] holds the readings cycle k + 1 acted on.
    twin_depth = np.array([float(r.depth_wheel_m[0]) for r in seen[:-1]])
    np.testing.assert_array_equal(c["depth_measured_m"][1:], twin_depth)
    np.testing.assert_array_equal(c["depth_true_m"][1:], [float(r.depth_true_m[0]) for r in seen[:-1]])


def test_replaying_a_sim_log_reproduces_the_commands_exactly(tmp_path):
    path, stats, _ = sim_run(tmp_path)
    replay = ReplayBackend(path)
    clock = VirtualClock()
    loop = ControlLoop(replay, PI(), replay.conversion(), SafetySupervisor(RT.safety, hold_command_v=5.0),
                       rate_hz=replay.rate_hz(), setpoint_m=replay.setpoint_m(), clock=clock, sleep=clock.sleep)
    st = loop.run()  # to the end of the log
    assert st.cycles == stats.cycles
    logged = replay.logged_commands()
    assert logged.std() > 0.05  # the controller was working, not holding a constant
    np.testing.assert_array_equal(np.array(replay.commands, float), logged)  # bit for bit


def test_replay_with_another_controller_differs(tmp_path):
    path, _, _ = sim_run(tmp_path, seconds=2.0)
    replay = ReplayBackend(path)
    clock = VirtualClock()
    ControlLoop(replay, PI(kp=60.0), replay.conversion(), SafetySupervisor(RT.safety, hold_command_v=5.0),
                rate_hz=RATE, setpoint_m=SP, clock=clock, sleep=clock.sleep).run()
    assert not np.array_equal(np.array(replay.commands, float), replay.logged_commands())


def test_replay_refuses_a_log_without_conversion(tmp_path):
    with RunLogWriter(tmp_path / "bare.sqlite", commit_interval_s=0.2) as log:
        log.cycle(t_s=0.0, mode="auto", lvdt_v=4.0)
    with pytest.raises(DataError, match="does not record its depth conversion"):
        ReplayBackend(tmp_path / "bare.sqlite").conversion()


def test_sim_rate_must_divide_the_plant_rate():
    twin = Twin(MACHINE, load_field("field-a"), speed_m_s=0.5, length_m=2.0, seed=1)
    with pytest.raises(ConfigError, match="not a whole number of the twin's"):
        SimBackend(twin, 1 / 7.0)


def test_sim_gnss_fixes_follow_the_pass():
    import datetime as dt

    from subsoil.hardware.sim import SimGnss
    from subsoil.runlog.gnss import parse_nmea, place_cycles

    s = RT.sim
    gnss = SimGnss(s, dt.datetime(2026, 4, 20, 10, 0, tzinfo=dt.timezone.utc), 0.5, 0)
    rows = []
    for k in range(301):  # 10 s of cycles at 30 Hz
        t = k / RATE
        rows += [(t, line) for line in gnss.sentences(t, lambda tt: 0.5 * tt)]
    fixes = parse_nmea(rows)
    assert len(fixes) == int(10 * s.gnss_rate) + 1  # GGA at 10 Hz, t = 0 included
    placed = place_cycles(fixes.t_s, fixes)
    e, n = placed["easting_m"] - placed["easting_m"][0], placed["northing_m"] - placed["northing_m"][0]
    # heading 0: due north at 0.5 m/s; the fit recovers the speed to well within the RTK noise over 5 m
    slope = np.polyfit(fixes.t_s, n, 1)[0]
    assert slope == pytest.approx(0.5, abs=3 * s.gnss_noise / 5.0)
    assert np.std(e) == pytest.approx(s.gnss_noise, rel=0.25)  # cross-track scatter is the RTK noise (101 fixes)


@pytest.mark.parametrize("field, speed_m_s", [("field-a", 0.5), ("field-b", 6 / 3.6), ("soil-road", 6 / 3.6)])
def test_no_false_alarms_on_the_twins_fields(field, speed_m_s):
    """The plausibility limits pass every real signal of the twin: clods, stubble, wheel bounce at 6 km/h."""
    from subsoil.controllers.none import NoController

    seconds = 10.0
    twin = Twin(MACHINE, load_field(field), speed_m_s=speed_m_s, length_m=speed_m_s * (seconds + 0.1), seed=21)
    backend = SimBackend(twin, 1 / RATE)
    clock = VirtualClock()
    hp = MACHINE.hitch
    loop = ControlLoop(backend, NoController(RATE, v_min=hp.v_min, v_max=hp.v_max, v_nominal=hp.v_nominal),
                       backend.conversion(), SafetySupervisor(RT.safety, hold_command_v=hp.v_nominal),
                       rate_hz=RATE, setpoint_m=SP, clock=clock, sleep=clock.sleep)
    stats = loop.run(duration_s=seconds)
    assert stats.cycles == 300 and stats.faults == [], stats.faults


def test_sim_frame_imu_is_the_twins_frame_plus_the_imu_errors(tmp_path):
    # the frame IMU the sim backend reports is the twin's frame pitch and the tine's height since the
    # start, plus one line of the IMU error model drawn up front: exactly, cycle by cycle
    from subsoil.sensors.imu import draw_frame_imu_errors

    errors = MACHINE.frame_imu
    path, stats, seen = sim_run(tmp_path, seconds=3.0, imu=errors, imu_seed=5)
    with RunLogReader(path) as r:
        c = r.cycles()
    n = int(np.ceil(RT.sim.speed * 3.1 / RT.sim.speed * RATE)) + 2
    pitch_err, heave_err = draw_frame_imu_errors(errors, 1, n, 1 / RATE, np.random.default_rng(5))
    readings = seen[:-1]  # seen[k] holds the readings cycle k + 1 acted on
    pitch = np.array([float(r.frame_pitch_rad[0]) for r in readings])
    y = np.array([float(r.tine_height_m[0]) for r in readings])
    k = np.arange(1, stats.cycles)
    np.testing.assert_allclose(c["frame_pitch_rad"][1:], pitch + pitch_err[0, k], rtol=0, atol=1e-15)
    assert c["frame_heave_m"][0] == heave_err[0, 0]  # the heave's zero is the first cycle's tine height
    offset = c["frame_heave_m"][1:] - heave_err[0, k] - y  # = minus that first height, on every cycle
    np.testing.assert_allclose(offset, offset[0], rtol=0, atol=1e-15)
    assert offset[0] == pytest.approx(-y[0], abs=0.01)
    assert np.std(c["frame_pitch_rad"] - np.r_[c["frame_pitch_rad"][0], pitch]) > 0  # the errors are there


def test_a_replay_replays_the_frame_imu(tmp_path):
    path, _, _ = sim_run(tmp_path, seconds=2.0, imu=MACHINE.frame_imu)
    replay = ReplayBackend(path)
    clock = VirtualClock()
    with RunLogWriter(tmp_path / "again.sqlite", meta={"rate_hz": RATE}, commit_interval_s=0.2) as log:
        ControlLoop(replay, PI(), replay.conversion(), SafetySupervisor(RT.safety, hold_command_v=5.0),
                    rate_hz=RATE, setpoint_m=SP, log=log, clock=clock, sleep=clock.sleep).run()
    with RunLogReader(path) as a, RunLogReader(tmp_path / "again.sqlite") as b:
        ca, cb = a.cycles(), b.cycles()
    assert np.all(np.isfinite(ca["frame_pitch_rad"]))
    for k in ("frame_pitch_rad", "frame_heave_m"):
        np.testing.assert_array_equal(cb[k], ca[k])


def test_without_an_imu_the_sim_log_has_none(tmp_path):
    path, _, _ = sim_run(tmp_path, seconds=1.0)
    with RunLogReader(path) as r:
        c = r.cycles()
    assert np.all(np.isnan(c["frame_pitch_rad"])) and np.all(np.isnan(c["frame_heave_m"]))


def test_a_perfect_frame_imu_moves_the_sim_wheel_reading_to_the_tine(tmp_path):
    # with the IMU's errors zeroed the aligned depth follows the tine better than the wheel as read
    # (a wrong sign of pitch or heave in the backend would make it worse)
    from subsoil.compaction.align import tine_depth
    from subsoil.sensors.imu import FrameImuParams

    path, _, _ = sim_run(tmp_path, seconds=30.0, imu=FrameImuParams(0.0, 0.0, 0.0, 0.0))
    with RunLogReader(path) as r:
        c = r.cycles()
    aligned = tine_depth(c["depth_measured_m"], c["frame_pitch_rad"], c["frame_heave_m"], RT.sim.speed * c["t_s"],
                         np.zeros(c["t_s"].size), MACHINE.sensor_ahead_of_tine("wheel"))
    ok = np.isfinite(aligned)
    raw_err = c["depth_measured_m"][ok] - c["depth_true_m"][ok]
    aligned_err = aligned[ok] - c["depth_true_m"][ok]
    assert np.std(aligned_err) < 0.85 * np.std(raw_err), (np.std(aligned_err), np.std(raw_err))


def test_a_version_1_log_replays_without_an_imu(tmp_path, as_version_1_log):
    path, stats, _ = sim_run(tmp_path, seconds=1.0, imu=MACHINE.frame_imu)
    as_version_1_log(path)
    replay = ReplayBackend(path)
    clock = VirtualClock()
    with RunLogWriter(tmp_path / "again.sqlite", meta={"rate_hz": RATE}, commit_interval_s=0.2) as log:
        st = ControlLoop(replay, PI(), replay.conversion(), SafetySupervisor(RT.safety, hold_command_v=5.0),
                         rate_hz=RATE, setpoint_m=SP, log=log, clock=clock, sleep=clock.sleep).run()
    assert st.cycles == stats.cycles
    np.testing.assert_array_equal(np.array(replay.commands, float), replay.logged_commands())
    with RunLogReader(tmp_path / "again.sqlite") as r:
        c = r.cycles()
    assert np.isnan(c["frame_pitch_rad"]).all() and np.isnan(c["frame_heave_m"]).all()
