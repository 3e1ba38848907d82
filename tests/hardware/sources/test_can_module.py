"""The CAN sensor module on python-can's virtual bus, frames encoded from the shipped example DBC."""

import math
import time

import can
import cantools
import pytest

from subsoil.hardware.sources import example_dbc_path, load_sensors, open_sensor_source
from subsoil.hardware.sources.can_module import CanSensorReader, channels_by_message

from source_helpers import entry


def _preset(write_preset, channel_name):
    can_section = "\n".join(["[can]", entry("dbc", "example"), entry("interface", "virtual"),
                             entry("channel", channel_name), entry("bitrate", 250000, "bit/s"), ""])

    def ch(name, unit, msg, sig, gain, offset, lo, hi):
        return "\n".join([f"[channels.{name}]", entry("source", "can"), entry("unit", unit), entry("can_message", msg),
                          entry("can_signal", sig), entry("gain", gain, f"{unit}/V"), entry("offset", offset, unit),
                          entry("staleness", 0.1, "s"), entry("min", lo, unit), entry("max", hi, unit), ""])

    return write_preset(can_section, ch("lvdt", "V", "AnalogInputs1", "Ain1", 1.0, 0.0, 0.0, 10.0),
                        ch("draught", "N", "AnalogInputs1", "Ain2", 2000.0, -50.0, -1000.0, 20000.0),
                        ch("frame_pitch", "rad", "AnalogInputs2", "Ain5", 0.1, -0.5, -0.3, 0.3))


@pytest.fixture
def db():
    return cantools.database.load_file(str(example_dbc_path()))


def _frame(db, name, **volts):
    msg = db.get_message_by_name(name)
    signals = {s.name: volts.get(s.name, 0.0) for s in msg.signals}
    return can.Message(arbitration_id=msg.frame_id, is_extended_id=True, data=msg.encode(signals, strict=False))


def _wait_for(pred, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.002)
    return False


def test_signals_from_the_bus_are_calibrated_into_the_frame(write_preset, db):
    settings = load_sensors(_preset(write_preset, "sources-a"))
    rx = can.Bus(interface="virtual", channel="sources-a")
    tx = can.Bus(interface="virtual", channel="sources-a")
    src = open_sensor_source(settings, can_bus=rx)
    try:
        tx.send(_frame(db, "AnalogInputs1", Ain1=4.321, Ain2=1.5))
        tx.send(_frame(db, "AnalogInputs2", Ain5=6.0))
        assert _wait_for(lambda: src.sources[0].received == 2)
        f = src.read()
        assert f.lvdt_v == pytest.approx(4.321)
        assert f.draught_n == pytest.approx(2000.0 * 1.5 - 50.0)
        assert f.frame_pitch_rad == pytest.approx(0.1)
        assert f.channel_faults == ()
        assert 0.0 <= f.age_s < 1.0
        src.close()
        # the bus stays the caller's: still open after the source closed, and no listener is left on it
        tx.send(_frame(db, "AnalogInputs1", Ain1=1.0))
        assert rx.recv(timeout=1.0) is not None
        assert src.sources[0].received == 2
    finally:
        src.close()
        tx.shutdown()
        rx.shutdown()


def test_channels_are_grouped_by_the_message_that_carries_them_in_the_preset_s_order(write_preset):
    settings = load_sensors(_preset(write_preset, "sources-group"))
    grouped = channels_by_message(settings.sourced("can"))
    assert {m: [(sig, c.name) for sig, c in carried] for m, carried in grouped.items()} == {
        "AnalogInputs1": [("Ain1", "lvdt"), ("Ain2", "draught")], "AnalogInputs2": [("Ain5", "frame_pitch")]}
    assert all(c is settings.channel(c.name) for carried in grouped.values() for _, c in carried)


def test_a_not_available_code_is_a_fault_naming_the_signal(db, clock):
    settings = load_sensors("can-module")
    module = CanSensorReader(db, settings.sourced("can"), clock=clock)
    module.on_message(_frame(db, "AnalogInputs1", Ain1=65.535, Ain2=1.0))  # 0xFFFF: J1939 "not available"
    r = module.latest()
    assert r["lvdt"].error == ("AnalogInputs1.Ain1 = 65.535 V is outside its DBC range [0, 64.255] V "
                               "(not available or error)")
    assert math.isnan(r["lvdt"].raw) and r["draught"].raw == pytest.approx(1.0)


def test_a_short_frame_is_counted_and_ignored(db, clock):
    settings = load_sensors("can-module")
    module = CanSensorReader(db, settings.sourced("can"), clock=clock)
    good = _frame(db, "AnalogInputs1", Ain1=2.0)
    module.on_message(can.Message(arbitration_id=good.arbitration_id, is_extended_id=True, data=good.data[:3]))
    module.on_message(can.Message(arbitration_id=0x123, data=b"\x00" * 8))  # someone else's frame
    assert module.malformed == 1 and module.latest() == {}
    module.on_message(good)
    assert module.latest()["lvdt"].raw == pytest.approx(2.0)


def test_a_module_that_stops_sending_goes_stale(db, clock):
    from subsoil.hardware.sources import ChannelSensors

    settings = load_sensors("can-module")
    module = CanSensorReader(db, settings.sourced("can"), clock=clock)
    src = ChannelSensors(settings.__class__(where=settings.where, channels=settings.sourced("can")[:2]),
                         [module], clock=clock)
    module.on_message(_frame(db, "AnalogInputs1", Ain1=5.0, Ain2=1.0))
    assert src.read().channel_faults == ()
    clock.advance(0.25)
    f = src.read()
    assert f.channel_faults == (("lvdt", "reading is 0.250 s old (> 0.1 s)"),
                                ("draught", "reading is 0.250 s old (> 0.2 s)"))
    assert math.isnan(f.draught_n) and f.lvdt_v == 5.0
