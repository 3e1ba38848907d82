"""ISOBUS end to end on a python-can virtual bus: frames, mapping, following, bus silence, limit status.

The address claim and the tractor's discovery are in test_isobus_network.py, the status semantics in
test_isobus_status.py."""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from pathlib import Path

import cantools
import numpy as np
import pytest
from rt_helpers import LINEAR

import subsoil.hardware as hw_pkg
from subsoil.controllers.safety import SafetySupervisor
from subsoil.hardware.isobus import HeldCommand, HitchCodec, HitchStatus, IsobusBackend, open_bus
from subsoil.hardware.loop import ControlLoop
from subsoil.hardware.settings import load_realtime
from subsoil.hardware.tractor_ecu import HitchWorldSensors, TractorEcuSimulator
from subsoil.errors import ConfigError, HardwareError
from subsoil.machine import load_machine
from subsoil.runlog import RunLogReader, RunLogWriter
from subsoil.controllers.base import ManualMode

RT = load_realtime()
S = RT.isobus
DBC = Path(hw_pkg.__file__).with_name("isobus_hitch.dbc")
_channels = itertools.count()


def _rig(settings):
    channel = f"subsoil-test-{next(_channels)}-{time.monotonic_ns()}"
    ecu = TractorEcuSimulator(load_machine().hitch_model(), settings, open_bus("virtual", channel)).start()
    sensors = HitchWorldSensors(ecu, LINEAR, RT.loop.setpoint_depth, lvdt_noise_v=1e-4,
                                rng=np.random.default_rng(3))
    backend = IsobusBackend(settings, sensors, open_bus("virtual", channel))
    return ecu, backend


@pytest.fixture
def rig():
    """A tractor ECU and our backend on a fresh virtual channel, with the preset's 300 ms status timeout."""
    ecu, backend = _rig(S)
    yield ecu, backend
    backend.close()
    ecu.stop()


@pytest.fixture
def slack_rig():
    """The same with a 1 s status timeout, for tests about something else than the timeout: on the shared
    2-core test box a thread can be starved for half a second, which must not fail them."""
    ecu, backend = _rig(dataclasses.replace(S, status_timeout=1.0))
    yield ecu, backend
    backend.close()
    ecu.stop()


def test_frames_decode_with_cantools_to_the_intended_values():
    db = cantools.database.load_file(DBC)  # the shipped file, read independently of the codec
    codec = HitchCodec(S)
    frame = codec.command_frame(6.0, 0x85)  # 6 V of 0-10 V -> 60 %, from address 0x85
    assert frame.is_extended_id
    assert frame.arbitration_id == (S.priority << 26) | (65090 << 8) | 0x85
    msg = db.get_message_by_name("HitchPtoCommand")
    assert cantools.j1939.pgn_from_frame_id(msg.frame_id) == 65090
    assert msg.cycle_time == round(S.command_period * 1000)  # ms, as the preset sends it
    d = msg.decode(frame.data, decode_choices=False)
    assert d["RearHitchPositionCommand"] == pytest.approx(60.0)
    assert frame.data[1] == 150  # byte 2: 60 % / 0.4 %/bit
    assert frame.data[0] == 0xFF and frame.data[2:] == b"\xff" * 6  # other fields "not available"
    st = codec.status_frame(HitchStatus(position_pct=42.0, in_work=1, limit_status=2, exit_code=0,
                                        link_force_pct=-20.0, draft_n=15_000.0), 0xF0)
    assert st.arbitration_id == (S.priority << 26) | (65093 << 8) | 0xF0
    d = db.get_message_by_name("RearHitchStatus").decode(st.data, decode_choices=False)
    assert d["RearHitchPosition"] == pytest.approx(42.0) and st.data[0] == 105
    fields = ("RearHitchInWorkIndication", "RearHitchPositionLimitStatus", "RearHitchExitReasonCode")
    assert tuple(d[f] for f in fields) == (1, 2, 0)
    # SPN 1881 byte 3: (-20 + 100) / 0.8 = 100; SPN 1879 bytes 4-5: (15000 + 320000) / 10 = 33500
    assert st.data[2] == 100 and int.from_bytes(st.data[3:5], "little") == 33_500
    assert d["RearNominalLowerLinkForce"] == pytest.approx(-20.0) and d["RearDraft"] == pytest.approx(15_000.0)
    back = codec.decode_status(st)
    assert back.saturated and not back.faulty
    assert back.link_force_pct == pytest.approx(-20.0) and back.draft_n == pytest.approx(15_000.0)


def test_volts_percent_mapping_round_trips_within_half_a_bit():
    codec = HitchCodec(S)
    half_bit_v = 0.5 * 0.4 / 100 * abs(S.volts_at_100_pct - S.volts_at_0_pct)  # 0.02 V on 0-10 V
    for v in np.linspace(S.volts_at_0_pct, S.volts_at_100_pct, 37):
        pct = codec.quantise(codec.percent_from_volts(v))
        assert abs(codec.volts_from_percent(pct) - v) <= half_bit_v + 1e-12
    assert codec.percent_from_volts(S.volts_at_100_pct + 5) == 100.0  # clamped, never wraps the byte
    assert codec.percent_from_volts(S.volts_at_0_pct - 5) == 0.0


def test_unknown_interface_is_a_one_line_hardware_error():
    with pytest.raises(HardwareError, match=r"cannot open CAN bus nosuchbus:can0"):
        open_bus("nosuchbus", "can0")


def test_simulated_hitch_follows_the_commands(slack_rig):
    ecu, backend = slack_rig
    backend.wait_for_status()  # claims done, tractor found
    target_v = 6.5
    codec = HitchCodec(S)
    expected = codec.volts_from_percent(codec.quantise(codec.percent_from_volts(target_v)))
    _write_at_30_hz(backend, lambda k: target_v, 3.5)  # the loop refreshes the command every cycle
    for _ in range(10):  # a loaded machine runs the tractor's simulated hitch slower than real time
        if abs(ecu.position_v() - expected) <= 0.02:
            break
        _write_at_30_hz(backend, lambda k: target_v, 0.5)
    # 1.5 V step: hitch poles 1.4 and 3.7 1/s settle within 3 s to well under one 0.04 V bit
    assert ecu.position_v() == pytest.approx(expected, abs=0.02)
    assert backend.status.position_pct == pytest.approx(codec.percent_from_volts(expected), abs=0.4)
    times = np.array([t for t, _ in ecu.commands])
    gaps = np.diff(times)
    # one command every 100 ms: every third cycle of the loop's absolute schedule
    assert np.median(gaps) == pytest.approx(S.command_period, abs=0.01)
    assert (times[-1] - times[0]) / (times.size - 1) == pytest.approx(S.command_period, rel=0.05)
    assert all(p == pytest.approx(codec.quantise(codec.percent_from_volts(target_v))) for _, p in ecu.commands)


def _write_at_30_hz(backend, command_v, duration_s):
    """Write ``command_v(k)`` on a 30 Hz absolute schedule, as the control loop does; the write times."""
    period = 1 / 30
    start = time.monotonic()
    times = []
    k = 0
    while (now := time.monotonic()) < start + duration_s:
        times.append(now)
        backend.write(command_v(k))
        k += 1
        time.sleep(max(start + k * period - time.monotonic(), 0.0))
    return np.array(times)


class _StoppableClock:
    """The monotonic clock until frozen; then it moves only when the test moves it."""

    def __init__(self):
        self.frozen = None

    def __call__(self):
        return time.monotonic() if self.frozen is None else self.frozen


def test_the_loops_write_sends_the_fresh_command_at_once():
    """On the loop's 30 Hz schedule the write of every third cycle sends, with that cycle's command: the
    tractor gets the command as the controller computed it, not one held by a schedule of the backend's
    own. The backend's clock is stopped and stepped by 1/30 s per write, so no thread's timing on a loaded
    machine can blur which write sent what."""
    clock = _StoppableClock()
    settings = dataclasses.replace(S, status_timeout=1.0)
    channel = f"subsoil-test-{next(_channels)}-{time.monotonic_ns()}"
    ecu = TractorEcuSimulator(load_machine().hitch_model(), settings, open_bus("virtual", channel)).start()
    backend = IsobusBackend(settings, None, open_bus("virtual", channel), clock=clock)
    try:
        backend.wait_for_status()  # claims done, tractor found (on the running clock)
        time.sleep(2 * S.command_period)  # the repeat thread's commands, if any, are in
        before = len(ecu.commands)
        clock.frozen = time.monotonic()
        codec = HitchCodec(S)
        commands_v = [3.0 + 0.25 * k for k in range(13)]
        for v in commands_v:
            backend.write(v)
            clock.frozen += 1 / 30
            time.sleep(0.01)  # the frame crosses the virtual bus
        deadline = time.monotonic() + 2.0
        while len(ecu.commands) < before + 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        got = [pct for _, pct in ecu.commands[before:]]
        # every third write from the first: 0, 3, 6, 9, 12 (each one 100 ms after the previous send)
        assert got == [codec.quantise(codec.percent_from_volts(commands_v[k])) for k in (0, 3, 6, 9, 12)]
        # the sim backend's model of the message sends by the same rule, and holds what the tractor got
        link = HeldCommand(settings)
        held = [link.hold(v, k / 30) for k, v in enumerate(commands_v)]
        assert [codec.percent_from_volts(h) for h in held[::3]] == pytest.approx(got, abs=1e-9)
    finally:
        backend.close()
        ecu.stop()


def test_a_loop_slower_than_the_message_rate_still_gets_the_message_repeated(slack_rig):
    """Writes every 250 ms (below 10 Hz): the repeat thread resends the held command once
    command_period + command_early passed without a send, so no gap is longer than that."""
    ecu, backend = slack_rig
    backend.wait_for_status()
    start = time.monotonic()
    for k in range(8):
        backend.write(5.0)
        time.sleep(max(start + (k + 1) * 0.25 - time.monotonic(), 0.0))
    times = np.array([t for t, _ in ecu.commands])
    gaps = np.diff(times)
    assert times.size >= 12  # a 250 ms loop alone would give 8
    assert np.median(gaps) <= S.command_period + S.command_early + 0.01


def test_command_early_must_be_shorter_than_the_period():
    with pytest.raises(ConfigError, match=r"^isobus: command_early \(0.1 s\) must be shorter than "
                                          r"command_period \(0.1 s\)$"):
        dataclasses.replace(S, command_early=0.1)


def test_bus_silence_stops_commands_within_300_ms_and_logs_the_fault(rig, tmp_path):
    ecu, backend = rig
    sup = SafetySupervisor(RT.safety, hold_command_v=5.0)

    class Hold(ManualMode):
        fs = RT.loop.rate
        v_min, v_max = 0.0, 10.0

        def step(self, measurement, setpoint, dt, *, saturated=None):
            return np.asarray(self._manual if self.manual else 5.5, float)

    silenced_at = {}

    def silence_later():
        time.sleep(1.0)
        silenced_at["t"] = time.monotonic()
        ecu.silence()

    with RunLogWriter(tmp_path / "bus.sqlite", commit_interval_s=0.2) as log:
        loop = ControlLoop(backend, Hold(), LINEAR, sup, rate_hz=RT.loop.rate, setpoint_m=RT.loop.setpoint_depth,
                           log=log, busy_wait_s=RT.loop.busy_wait)
        th = threading.Thread(target=silence_later)
        th.start()
        loop.run(duration_s=2.0)
        th.join()
    last_status = max(t for t, _ in ecu.statuses)  # the status timeout runs from here
    assert last_status <= silenced_at["t"] + S.command_period  # a status already on its way may still go out
    last_command = max(t for t, _ in ecu.commands)
    assert last_command > silenced_at["t"] - S.command_period - 0.02  # it was commanding until then
    assert last_command - last_status <= S.status_timeout + 0.01, "commands went on after the status timeout"
    with RunLogReader(tmp_path / "bus.sqlite") as r:
        faults, c = r.faults(), r.cycles()
    bus = [f for f in faults if f["kind"] == "bus"]
    assert bus and "Rear Hitch Status is" in bus[-1]["reason"] and bus[-1]["cleared_t_s"] is None
    after = c["t_s"] >= bus[-1]["t_s"]  # every cycle from the fault on (a loaded machine runs fewer)
    assert after.sum() >= 5 and set(c["mode"][after]) == {"safe"} and np.all(np.isnan(c["command_v"][after]))


def test_limit_status_is_reported_as_saturation(slack_rig):
    ecu, backend = slack_rig
    backend.wait_for_status()
    ecu.limit_high_pct = 55.0
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        backend.write(8.0)  # 80 %: beyond the tractor's 55 % limit
        time.sleep(0.03)
    frame = backend.read()
    assert frame.saturated and frame.hitch_fault is None
    assert backend.status.limit_status == 2
    ecu.limit_high_pct = None
    t_end = time.monotonic() + 0.4
    while time.monotonic() < t_end:
        backend.write(5.0)
        time.sleep(0.03)
    assert not backend.read().saturated


def test_no_command_before_the_first_status(rig):
    ecu, backend = rig
    ecu.silence()
    time.sleep(S.status_timeout + 0.05)  # statuses sent before silence are now stale
    n0 = len(ecu.commands)
    for _ in range(10):
        backend.write(6.0)
        time.sleep(0.03)
    assert len(ecu.commands) == n0
    assert backend.read().hitch_fault is not None


def test_a_stalled_loop_stops_the_commands(rig):
    """The sender is a watchdog on the loop: a command not refreshed for status_timeout is not resent."""
    ecu, backend = rig
    backend.wait_for_status()
    backend.write(6.0)  # one write, then the loop "hangs"
    t_write = time.monotonic()
    time.sleep(S.status_timeout + 3 * S.command_period)
    times = [t for t, _ in ecu.commands]
    assert times, "the command was sent while fresh"
    assert max(times) - t_write <= S.status_timeout + 0.01


def test_wait_for_status_without_a_tractor_says_what_is_missing():
    channel = f"subsoil-empty-{time.monotonic_ns()}"
    backend = IsobusBackend(S, None, open_bus("virtual", channel))
    try:
        with pytest.raises(HardwareError, match=r"^no Rear Hitch Status \(PGN 65093\) from the tractor within 0.1 s "
                                                r"\(no source address on the bus \(address claim: claiming\)\): "
                                                r"is the bus connected and the tractor ECU on\?$"):
            backend.wait_for_status(0.1)  # within the 250 ms claim wait
        with pytest.raises(HardwareError, match=r"within 0.4 s \(no tractor ECU on the bus \(no Address Claimed with "
                                                r"industry group 2, device class 0, function 134\)\)"):
            backend.wait_for_status(0.4)
    finally:
        backend.close()


def test_bus_outage_recovers_after_the_cause_clears_and_replays_exactly(tmp_path):
    """Silence, then status again: 'safe' while silent, auto only clear_time after the status is back;
    the log of it replays through the same PID to the same commands (None while not commanding)."""
    from subsoil.controllers.pid import PID, PIDGains
    from subsoil.hardware.convert import DepthConversion
    from subsoil.hardware.loop import VirtualClock
    from subsoil.hardware.replay import ReplayBackend

    machine = load_machine()
    conv = DepthConversion.from_machine(machine)
    channel = f"subsoil-outage-{time.monotonic_ns()}"
    ecu = TractorEcuSimulator(machine.hitch_model(), S, open_bus("virtual", channel)).start()
    sensors = HitchWorldSensors(ecu, conv, RT.loop.setpoint_depth + 0.03, lvdt_noise_v=1e-3,
                                rng=np.random.default_rng(5))
    backend = IsobusBackend(S, sensors, open_bus("virtual", channel))
    hp = machine.hitch

    def pid():
        return PID(PIDGains(kp=20.0, ki=10.0), RT.loop.rate, v_min=hp.v_min, v_max=hp.v_max, v_nominal=hp.v_nominal)

    def outage():
        time.sleep(0.8)
        ecu.silence()
        time.sleep(0.6)
        ecu.silence(False)

    path = tmp_path / "outage.sqlite"
    try:
        backend.wait_for_status()
        with RunLogWriter(path, meta={"rate_hz": RT.loop.rate, "conversion": conv.spec}, commit_interval_s=0.2) as log:
            loop = ControlLoop(backend, pid(), conv, SafetySupervisor(RT.safety, hold_command_v=hp.v_nominal),
                               rate_hz=RT.loop.rate, setpoint_m=RT.loop.setpoint_depth, log=log,
                               busy_wait_s=RT.loop.busy_wait)
            th = threading.Thread(target=outage)
            th.start()
            loop.run(duration_s=2.6)
            th.join()
    finally:
        backend.close()
        ecu.stop()
    with RunLogReader(path) as r:
        c, faults = r.cycles(), r.faults()
    bus = [f for f in faults if f["kind"] == "bus"]
    # (one fault from the outage; a starved test box may add a short spurious one, also cleared)
    assert bus and all(f["cleared_t_s"] is not None for f in bus)
    safe = c["mode"] == "safe"
    assert safe.any() and np.all(np.isnan(c["command_v"][safe]))
    assert c["mode"][-1] == "auto"
    # auto resumed no earlier than clear_time after the first fresh status
    first_auto_after = c["t_s"][np.flatnonzero(safe)[-1] + 1]
    assert first_auto_after >= bus[-1]["cleared_t_s"] - 1e-9
    # replay: same PID, same frames (hitch events give the outage back) -> same commands
    replay = ReplayBackend(path)
    clock = VirtualClock()
    ControlLoop(replay, pid(), replay.conversion(), SafetySupervisor(RT.safety, hold_command_v=hp.v_nominal),
                rate_hz=replay.rate_hz(), setpoint_m=replay.setpoint_m(), clock=clock, sleep=clock.sleep).run()
    np.testing.assert_array_equal(np.array([np.nan if v is None else v for v in replay.commands]), c["command_v"])
