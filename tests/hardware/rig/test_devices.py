"""The rig's emulated devices, read back through the run's own sensor sources (the real decoders)."""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time

import can
import numpy as np
import pynmea2
import pytest
import serial

from subsoil.errors import ConfigError
from subsoil.hardware.rig.devices import CanSensorModule, IioTree, NmeaPort, format_vtg, raw_of
from subsoil.hardware.rig.faults import parse_injection
from subsoil.hardware.rig.settings import load_rig
from subsoil.hardware.sources import load_sensors
from subsoil.hardware.sources.can_module import CanSensorReader
from subsoil.hardware.sources.iio import IioAdcSource

RIG = load_rig()
CAN = load_sensors("rig-can")
IIO = load_sensors("rig-iio")
VALUES = {"lvdt": 4.321, "hitch_position": 6.5, "ultrasonic": 0.41, "draught": 2750.0, "moisture": 21.3,
          "frame_pitch": -0.012}
_channels = itertools.count()


def test_raw_of_inverts_linear_and_polynomial_calibrations():
    lin = CAN.channel("draught")
    assert lin.calibrate(raw_of(lin, 2750.0)) == pytest.approx(2750.0)
    assert raw_of(lin, 2750.0) == pytest.approx(2750.0 / 2000.0)
    poly = dataclasses.replace(lin, gain=math.nan, offset=0.0, coefficients=(0.05, 9.5, 0.0))  # 0.05 v^2 + 9.5 v
    raw = raw_of(poly, 21.3, 0.0, 10.0)
    assert 0.05 * raw**2 + 9.5 * raw == pytest.approx(21.3) and 0 < raw < 10
    assert math.isnan(raw_of(poly, 21.3, 5.0, 10.0))  # no root in the range
    assert math.isnan(raw_of(lin, math.nan))


def test_the_sensor_module_frames_decode_to_the_twin_values_through_the_run_s_reader():
    channel = f"rig-dev-{os.getpid()}-{next(_channels)}"
    module = CanSensorModule(CAN, can.Bus(interface="virtual", channel=channel), period_s=0.01)
    reader_bus = can.Bus(interface="virtual", channel=channel)
    reader = CanSensorReader(CAN.load_dbc(), CAN.sourced("can"), bus=reader_bus)
    try:
        module.update(VALUES)
        module.start()
        end = time.monotonic() + 3
        while len(reader.latest()) < len(VALUES) and time.monotonic() < end:
            time.sleep(0.01)
        got = {name: CAN.channel(name).calibrate(r.raw) for name, r in reader.latest().items()}
        for name, value in VALUES.items():  # 1 mV per bit, times each channel's gain
            assert got[name] == pytest.approx(value, abs=CAN.channel(name).gain * 0.0006), name
        module.set_nan("lvdt")
        module.pause("draught")  # stops AnalogInputs2: draught, moisture, pitch
        time.sleep(0.1)
        t_pause = time.monotonic()
        time.sleep(0.15)
        latest = reader.latest()
        assert latest["lvdt"].error and "not available" in latest["lvdt"].error
        assert latest["draught"].t < t_pause and latest["moisture"].t < t_pause and latest["hitch_position"].t > t_pause
        with pytest.raises(ConfigError, match="carries no channel 'frame_heave'"):
            module.pause("frame_heave")
    finally:
        reader.close()
        reader_bus.shutdown()
        module.close()


def test_the_iio_tree_reads_back_through_the_run_s_adc_source_and_the_dac_is_read_as_written(tmp_path):
    tree = IioTree(tmp_path, IIO, RIG.iio, dac_name="mcp4725", dac_channel=0, dac_initial_v=2.5)
    tree.update(VALUES)
    source = IioAdcSource(IIO.iio.__class__(root=str(tmp_path), device="ads1115"), IIO.sourced("iio"))
    got = {name: IIO.channel(name).calibrate(r.raw) for name, r in source.latest().items()}
    for c in IIO.sourced("iio"):  # half a count of 0.125 mV, times the divider and the gain
        assert got[c.name] == pytest.approx(VALUES[c.name], abs=c.gain * RIG.iio.adc_scale / 2e3 + 1e-12), c.name
    tree.set_nan("lvdt")
    tree.freeze("draught")
    tree.update({**VALUES, "draught": 9000.0})
    again = source.latest()
    assert math.isnan(again["lvdt"].raw) and IIO.channel("draught").calibrate(again["draught"].raw) == pytest.approx(
        got["draught"])
    assert tree.dac_volts() == pytest.approx(2.5, abs=RIG.iio.dac_scale / 2e3)
    (tree.dac_dir / "out_voltage0_raw").write_text("1000\n")
    assert tree.dac_volts() == pytest.approx(1000 * RIG.iio.dac_scale / 1e3)
    (tree.dac_dir / "out_voltage0_raw").write_text("")  # caught half-written: the last output stands
    assert tree.dac_volts() == pytest.approx(1000 * RIG.iio.dac_scale / 1e3)


def test_nmea_port_sentences_parse_with_their_checksums_and_a_dropout_withholds_them():
    port = NmeaPort()
    ser = serial.Serial(port.path, 115200, timeout=1.0)
    try:
        vtg = format_vtg(0.5, 90.0)
        port.write(["$GNGGA,120000.00,5051.600,N,00440.800,E,4,14,0.7,60.000,M,0.000,M,,*4E", vtg])
        lines = [ser.readline().decode().strip() for _ in range(2)]
        msg = pynmea2.parse(lines[1], check=True)
        assert msg.sentence_type == "VTG" and float(msg.spd_over_grnd_kmph) == pytest.approx(1.8)
        assert float(msg.true_track) == 90.0
        port.drop()
        port.write([vtg])
        port.drop(False)
        port.write([format_vtg(0.25, 0.0)])
        assert float(pynmea2.parse(ser.readline().decode().strip(), check=True).spd_over_grnd_kmph) == pytest.approx(0.9)
    finally:
        ser.close()
        port.close()


@pytest.mark.parametrize("spec, message", [
    ("boom@1", "--inject 'boom@1': unknown fault 'boom' (faults: silent-bus, stale, claim-loss, gnss-dropout, nan)"),
    ("stale@1", "--inject 'stale@1': 'stale' needs a channel, e.g. stale:lvdt@1"),
    ("silent-bus:lvdt@1", "--inject 'silent-bus:lvdt@1': 'silent-bus' takes no channel"),
    ("nan:lvdt@x", "--inject 'nan:lvdt@x': the start must be a number of seconds >= 0, got 'x'"),
    ("nan:lvdt@1:-2", "--inject 'nan:lvdt@1:-2': the duration must be a number of seconds >= 0, got '-2'"),
    ("claim-loss@3:2", "--inject 'claim-loss@3:2': 'claim-loss' happens once and takes no duration"),
    ("nan:lvdt", "--inject 'nan:lvdt': expected KIND[:CHANNEL]@START[:DURATION], e.g. silent-bus@20:5 or "
                 "stale:draught@10:2"),
])
def test_bad_injections_are_one_line(spec, message):
    with pytest.raises(ConfigError) as err:
        parse_injection(spec)
    assert str(err.value) == message


def test_injections_parse_with_their_times():
    inj = parse_injection("stale:draught@10:2")
    assert (inj.kind, inj.channel, inj.start_s, inj.end_s) == ("stale", "draught", 10.0, 12.0)
    assert parse_injection("gnss-dropout@15").end_s == np.inf
    assert parse_injection("claim-loss@30").duration_s == 0.0
