"""The sim backend's CAN sensor link: the sensor module's frames every DBC cycle time, held in between."""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from subsoil.hardware.settings import load_realtime
from subsoil.hardware.sim import TWIN_CHANNEL_UNITS, SimBackend, SimGnss, channel_values
from subsoil.hardware.sources import ChannelSensors, example_dbc_path, load_sensors
from subsoil.hardware.sources.can_module import HeldReadings, message_period_s
from subsoil.hardware.sources.settings import replace_section
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sim.rng import generator
from subsoil.sim.twin import Twin

RT = load_realtime()
RATE = 30.0
STEP = 1 / 300  # the twin's plant step (simulation preset's plant_rate)
SENSORS = load_sensors("rig-can")
DB = SENSORS.load_dbc()
#: an in-range value of every channel rig-can carries (channel units), none on a DBC step
VALUES = {"lvdt": 3.14159, "hitch_position": 4.56789, "ultrasonic": 0.432109, "draught": 12345.678,
          "moisture": 23.4567, "frame_pitch": 0.0123456}


def _link() -> HeldReadings:
    return HeldReadings(SENSORS, step_s=STEP, fallback_period_s=0.01, supplied=TWIN_CHANNEL_UNITS)


def _cantools_value(channel: str, value: float) -> float:
    """``value`` sent in its DBC signal and read back with cantools itself, then calibrated."""
    ch = SENSORS.channel(channel)
    msg = DB.get_message_by_name(ch.can_message)
    raw = (value - ch.offset) / ch.gain  # rig-can's calibrations are linear
    data = {s.name: 0.0 for s in msg.signals}
    data[ch.can_signal] = min(max(raw, 0.0), 64.255)  # the signal's DBC range
    decoded = DB.decode_message(msg.frame_id, DB.encode_message(msg.frame_id, data, scaling=True))
    return ch.gain * decoded[ch.can_signal] + ch.offset


def test_the_example_module_sends_every_20_ms_and_a_message_without_a_cycle_time_at_the_fallback():
    link = _link()
    assert link.period_s == {"AnalogInputs1": 0.02, "AnalogInputs2": 0.02}
    msg = DB.get_message_by_name("AnalogInputs1")
    assert message_period_s(msg, 0.01) == 0.02
    msg.cycle_time = None
    try:
        assert message_period_s(msg, 0.01) == 0.01
    finally:
        msg.cycle_time = 20


def test_a_30_hz_loop_against_20_ms_frames_sees_each_message_s_newest_frame_held_until_the_next():
    link = _link()
    # every value names the plant step it was sampled at (1 mV a step: on the DBC's grid)
    stamp = lambda k: {**VALUES, "lvdt": 0.001 * k, "moisture": 5.0 * 0.001 * (k + 1)}  # noqa: E731
    assert link.due(-1, 0) == (0,)
    link.send(0, stamp(0))
    seen, ages, dues = [], [], []
    for cycle in range(13):
        k = 10 * cycle  # a 30 Hz cycle is 10 plant steps of 1/300 s
        if cycle:
            due = link.due(k - 10, k)
            dues.append(due)
            for s in due:
                link.send(s, stamp(s))
        values, faults, age = link.read(k)
        assert faults == []
        seen.append(round(values["lvdt_v"] / 0.001))  # the step of the frame this cycle sees
        assert round(values["moisture_pct"] / 0.005) - 1 == seen[-1]  # the other message: the same frame
        ages.append(age)
    # frames at 0, 20, 40, ... ms: cycle c (c/30 s) sees the frame at 20 ms * floor(c * 5/3)
    assert seen == [0, 6, 18, 30, 36, 48, 60, 66, 78, 90, 96, 108, 120]
    assert ages == pytest.approx([0, 4 * STEP, 2 * STEP] * 4 + [0], abs=1e-12)
    assert dues[:3] == [(6,), (12, 18), (24, 30)]
    assert link.sent == 2 * 21  # two messages, frames 0..20


def test_a_frame_not_sent_is_refused_and_a_value_between_frames_is_not_seen():
    link = _link()
    link.send(0, VALUES)
    link.send(3, {**VALUES, "lvdt": 9.0})  # no frame is due at step 3: nothing goes out
    assert link.read(5)[0]["lvdt_v"] == _cantools_value("lvdt", VALUES["lvdt"])
    with pytest.raises(RuntimeError, match="skipped"):
        link.send(12, VALUES)  # the frame of step 6 was never sent


def test_each_channel_is_what_cantools_encodes_and_decodes_of_its_value():
    link = _link()
    link.send(0, VALUES)
    values, faults, _ = link.read(0)
    assert faults == []
    fields = {c.name: c.frame_field for c in SENSORS.channels}
    for name, v in VALUES.items():
        assert values[fields[name]] == _cantools_value(name, v)
        assert values[fields[name]] != v  # the DBC's 1 mV steps moved it
    assert abs(values["lvdt_v"] - VALUES["lvdt"]) <= 0.0005


def test_out_of_range_is_clipped_and_nan_is_sent_as_not_available():
    link = _link()
    link.send(0, {**VALUES, "lvdt": -0.2, "draught": math.nan, "frame_pitch": 0.4})
    values, faults, age = link.read(0)
    assert values["lvdt_v"] == 0.0  # the module's converter stops at its range
    assert math.isnan(values["draught_n"])
    assert math.isnan(values["frame_pitch_rad"])  # sent, but outside the preset's plausible range
    reasons = dict(faults)
    assert set(reasons) == {"draught", "frame_pitch"}
    assert "not available" in reasons["draught"]
    assert "outside [-0.3, 0.3] rad" in reasons["frame_pitch"]
    assert age == 0.0  # 0 V is a good LVDT reading


def _backend(seed: int, sensor_link=None) -> SimBackend:
    twin = _twin(seed)
    start = _dt.datetime(2026, 12, 25, tzinfo=_dt.timezone.utc)
    return SimBackend(twin, 1 / RATE, gnss=SimGnss(RT.sim, start, twin.speed, seed), imu=twin.machine.frame_imu,
                      imu_rng=generator("frame imu", seed), sensor_link=sensor_link)


def _twin(seed: int) -> Twin:
    return Twin(load_machine(), load_field("field-a"), speed_m_s=RT.sim.speed, length_m=2.0, seed=seed,
                setpoint_depth_m=RT.loop.setpoint_depth)


CAN_FIELDS = {c.frame_field for c in SENSORS.channels}


def test_the_sim_with_the_link_is_the_direct_sim_with_its_can_readings_held_reading_for_reading():
    seed, n = 6, 60
    commands_v = 5.0 + 1.5 * np.sin(np.arange(n) / 5.0)
    linked, direct = _backend(seed, _link()), _backend(seed)
    # the direct sim's twin once more, sampled at every plant step: what a frame at any step would carry
    probe = _twin(seed)
    samples = {0: probe.readings()}
    for k, v in enumerate(commands_v):
        end, got = probe.advance_sampled(np.array([v]), 1 / RATE, range(1, 11))
        samples.update({10 * k + i + 1: r for i, r in enumerate(got)})
        assert all(np.array_equal(getattr(got[-1], f.name), getattr(end, f.name)) for f in dataclasses.fields(end))
    fields = {c.name: c.frame_field for c in SENSORS.channels}
    for k, v in enumerate(commands_v):
        a, b = linked.read(), direct.read()
        frame_step = 6 * (10 * k // 6)  # the newest 20 ms frame at or before the cycle
        held = channel_values(samples[frame_step])
        expected = {fields[c]: _cantools_value(c, held[c]) for c in fields}
        assert {f: getattr(a, f) for f in CAN_FIELDS} == expected
        assert a.age_s == pytest.approx((10 * k - frame_step) * STEP, abs=1e-12)
        assert a.channel_faults == ()
        # everything else is the direct sim's, and so is the pass itself
        others = {f.name for f in dataclasses.fields(a)} - CAN_FIELDS - {"age_s", "channel_faults"}
        for f in others:
            x, y = getattr(a, f), getattr(b, f)
            assert x == y or (x != x and y != y), f  # NaN where the sim has no such sensor
        assert b.lvdt_v == float(samples[10 * k].lvdt_v[0])  # the probe is the direct sim's twin
        linked.write(float(v))
        direct.write(float(v))
    assert linked.twin.state.tobytes() == direct.twin.state.tobytes()
    # and the link made a difference: the held readings are not the direct ones
    assert linked.read().lvdt_v != direct.read().lvdt_v


def test_advance_sampled_leaves_the_pass_as_it_is_and_samples_the_steps_asked():
    a, b = _twin(3), _twin(3)
    rng = np.random.default_rng(0)
    for k in range(60):
        v = 5.0 + np.cos(k / 3.0)
        cuts = sorted(set(rng.integers(1, 11, size=rng.integers(0, 4)).tolist()))
        ra = a.advance(v, 1 / RATE)
        rb, got = b.advance_sampled(v, 1 / RATE, cuts)
        assert [r.t_s for r in got] == [(10 * k + c) * STEP for c in cuts]
        for f in dataclasses.fields(ra):
            assert np.array_equal(getattr(ra, f.name), getattr(rb, f.name)), f.name
    with pytest.raises(ValueError, match="must increase"):
        b.advance_sampled(5.0, 1 / RATE, [4, 4])
    with pytest.raises(ValueError, match="must increase"):
        b.advance_sampled(5.0, 1 / RATE, [11])


# --- presets the link must read as a tractor does, or refuse --------------------------------------
RIG_CAN_TEXT = (resources.files("subsoil") / "presets/sensors/rig-can.toml").read_text()


def _rig_can_variant(tmp_path, *, dbc_text: str | None = None, sections: dict | None = None) -> Path:
    """rig-can with its DBC replaced by ``dbc_text`` and tables replaced by ``sections`` (name -> the
    table's lines without its header; appended when rig-can has no such table)."""
    text = RIG_CAN_TEXT
    if dbc_text is not None:
        (tmp_path / "module.dbc").write_text(dbc_text)
        text = text.replace('dbc = { value = "example"', 'dbc = { value = "module.dbc"', 1)
    for name, lines in (sections or {}).items():
        text = replace_section(text, name, lines)
    path = tmp_path / "sensors.toml"
    path.write_text(text)
    return path


def test_after_a_not_available_lvdt_frame_the_age_counts_from_the_last_good_one_as_on_a_tractor():
    link = _link()
    now = [0.0]
    tractor = ChannelSensors(SENSORS, [link.decoder], clock=lambda: now[0])  # the same readings, read as a run does
    link.send(0, VALUES)
    assert link.read(0)[2] == tractor.read().age_s == 0.0
    link.send(6, {**VALUES, "lvdt": math.nan})  # the module sends "not available" in the next frame
    values, faults, age = link.read(10)
    now[0] = 10 * STEP
    assert "not available" in dict(faults)["lvdt"]
    assert age == pytest.approx(10 * STEP, abs=1e-12)  # since the frame of step 0, not infinite
    assert tractor.read().age_s == age


def test_an_lvdt_not_on_can_is_read_as_the_direct_sim_reads_it(tmp_path):
    iio = ['root = { value = "/sys/bus/iio/devices", unit = "", source = "assumed" }',
           'device = { value = "ads1115", unit = "", source = "assumed" }']
    lvdt = ['source = { value = "iio", unit = "", source = "assumed" }',
            'unit = { value = "V", unit = "", source = "assumed" }',
            'iio_channel = { value = 0, unit = "1", source = "assumed" }',
            'gain = { value = 1.0, unit = "V/V", source = "assumed" }',
            'staleness = { value = 0.1, unit = "s", source = "assumed" }',
            'min = { value = 0.0, unit = "V", source = "assumed" }', 'max = { value = 10.0, unit = "V", source = "assumed" }']
    settings = load_sensors(_rig_can_variant(tmp_path, sections={"iio": iio, "channels.lvdt": lvdt}))
    assert [c.name for c in settings.sourced("iio")] == ["lvdt"]
    linked = _backend(4, HeldReadings(settings, step_s=STEP, fallback_period_s=0.01, supplied=TWIN_CHANNEL_UNITS))
    direct = _backend(4)
    for k in range(12):
        a, b = linked.read(), direct.read()
        assert a.age_s == b.age_s == 0.0  # not the infinite age of an LVDT that never comes on CAN
        assert a.lvdt_v == b.lvdt_v
        assert a.channel_faults == ()
        linked.write(5.0 + 0.1 * k)
        direct.write(5.0 + 0.1 * k)


def test_a_message_sent_faster_than_the_plant_step_is_read_at_every_step(tmp_path):
    dbc = example_dbc_path().read_text().replace("BO_ 2566852736 20;", "BO_ 2566852736 2;")
    settings = load_sensors(_rig_can_variant(tmp_path, dbc_text=dbc))
    link = HeldReadings(settings, step_s=STEP, fallback_period_s=0.01, supplied=TWIN_CHANNEL_UNITS)
    assert link.period_s["AnalogInputs1"] == 0.002  # 2 ms against the plant's 3.33 ms
    stamp = lambda k: {**VALUES, "lvdt": 0.001 * k}  # noqa: E731
    link.send(0, stamp(0))
    for k in range(1, 31):
        due = link.due(k - 1, k)
        assert due == (k,)  # a 2 ms message has a frame on every plant step
        link.send(k, stamp(k))
        values, faults, age = link.read(k)
        assert round(values["lvdt_v"] / 0.001) == k
        assert age == 0.0 and faults == []
