"""The sensors preset: shipped examples load, and each way a user's copy goes wrong is one exact line."""

import pytest

from subsoil.errors import ConfigError
from subsoil.hardware.sources import CHANNELS, load_sensors
from subsoil.config import preset_names
from subsoil.controllers.safety import SENSOR_CHANNEL_KINDS

from source_helpers import entry, iio_channel, iio_section

CAN = "\n".join(["[can]", entry("dbc", "example"), entry("interface", "virtual"), entry("channel", "x"),
                 entry("bitrate", 250000, "bit/s"), ""])


def can_channel(name, unit, message, signal, gain=1.0, lo=0.0, hi=10.0):
    return "\n".join([f"[channels.{name}]", entry("source", "can"), entry("unit", unit),
                      entry("can_message", message), entry("can_signal", signal),
                      entry("gain", gain, f"{unit}/V"), entry("offset", 0.0, unit), entry("staleness", 0.1, "s"),
                      entry("min", lo, unit), entry("max", hi, unit), ""])


def test_shipped_presets_load_with_every_channel_in_its_unit():
    assert {"can-module", "iio-ads1115"} <= set(preset_names("sensors"))
    for name in preset_names("sensors"):  # every shipped sensors preset loads
        load_sensors(name)
    can = load_sensors("can-module")
    assert [c.name for c in can.sourced("can")] == ["lvdt", "draught", "moisture", "ultrasonic", "frame_pitch",
                                                    "hitch_position"]
    assert can.dbc_path.name == "example_sensor_module.dbc"
    iio = load_sensors("iio-ads1115")
    assert {c.name: c.iio_channel for c in iio.channels} == {"lvdt": 0, "draught": 1, "moisture": 2,
                                                             "hitch_position": 3}
    assert iio.channel("hitch_position").frame_field == "hitch_status_pct"  # unit % fills the percent field
    assert can.channel("hitch_position").frame_field == "hitch_position_v"
    # the moisture polynomial, highest power first: 0.05 v^2 + 9.5 v
    assert iio.channel("moisture").calibrate(2.0) == pytest.approx(0.05 * 4 + 9.5 * 2)


def test_every_channel_has_a_row_in_the_safety_table():
    assert set(CHANNELS) | {"gnss"} == set(SENSOR_CHANNEL_KINDS)


def test_a_unit_other_than_the_channels_is_one_line(write_preset, tmp_path):
    path = write_preset(iio_section(tmp_path), iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0),
                        iio_channel("draught", 1, "kN", 2.0, 0.0, 20.0))
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == f"{path}: 'channels.draught.unit' must be 'N' (the draught channel's unit), got 'kN'"


def test_numbers_must_carry_the_channels_unit(write_preset, tmp_path):
    text = iio_channel("draught", 1, "N", 2000.0, 0.0, 20000.0).replace('max = { value = 20000.0, unit = "N"',
                                                                         'max = { value = 20.0, unit = "kN"')
    path = write_preset(iio_section(tmp_path), iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0), text)
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == f"{path}: 'channels.draught.max' must be in 'N', got 'kN'"


def test_hitch_position_takes_percent_or_volts_only(write_preset, tmp_path):
    path = write_preset(iio_section(tmp_path), iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0),
                        iio_channel("hitch_position", 1, "m", 1.0, 0.0, 1.0))
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == (f"{path}: 'channels.hitch_position.unit' must be '%' or 'V' (the hitch_position "
                              f"channel's unit), got 'm'")


def test_unknown_dbc_message_is_named(write_preset):
    path = write_preset(CAN, can_channel("lvdt", "V", "AnalogInputs9", "Ain1"))
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == (f"{path}: 'channels.lvdt.can_message': the DBC has no message 'AnalogInputs9' "
                              f"(it has AnalogInputs1, AnalogInputs2)")


def test_unknown_dbc_signal_is_named(write_preset):
    path = write_preset(CAN, can_channel("lvdt", "V", "AnalogInputs1", "Ain7"))
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == (f"{path}: 'channels.lvdt.can_signal': message 'AnalogInputs1' has no signal 'Ain7' "
                              f"(it has Ain1, Ain2, Ain3, Ain4)")


def test_a_dbc_path_is_relative_to_the_preset_file(write_preset, tmp_path):
    from subsoil.hardware.sources import example_dbc_path

    (tmp_path / "module.dbc").write_text(example_dbc_path().read_text())
    path = write_preset(CAN.replace('"example"', '"module.dbc"'), can_channel("lvdt", "V", "AnalogInputs2", "Ain8"))
    s = load_sensors(path)
    assert s.dbc_path == tmp_path / "module.dbc" and s.channel("lvdt").raw_unit == "V"
    missing = write_preset(CAN.replace('"example"', '"gone.dbc"'), can_channel("lvdt", "V", "AnalogInputs1", "Ain1"),
                           name="missing.toml")
    with pytest.raises(ConfigError) as exc:
        load_sensors(missing)
    assert str(exc.value) == f"{missing}: 'can.dbc': no such DBC file {tmp_path / 'gone.dbc'}"


@pytest.mark.parametrize("source", ["can", "iio"])
def test_a_gain_of_zero_is_refused_at_load(write_preset, tmp_path, source):
    # a reading that does not move with its signal has no raw value to send for it (raw_of divides by the gain)
    draught = (can_channel("draught", "N", "AnalogInputs1", "Ain2", gain=0.0, lo=-1000.0, hi=20000.0) if source == "can"
               else iio_channel("draught", 1, "N", 0.0, -1000.0, 20000.0))
    lvdt = (can_channel("lvdt", "V", "AnalogInputs1", "Ain1") if source == "can"
            else iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0))
    path = write_preset(CAN if source == "can" else iio_section(tmp_path), lvdt, draught)
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == f"{path}: 'channels.draught.gain' must not be 0 (the reading would not follow its signal)"


def test_a_channel_on_a_signed_dbc_signal_is_refused_at_load(write_preset, tmp_path):
    from subsoil.hardware.sources import example_dbc_path

    text = example_dbc_path().read_text().replace("Ain2 : 16|16@1+ (0.001,0) [0|64.255]",
                                                  "Ain2 : 16|16@1- (0.001,0) [-32.768|32.767]")
    (tmp_path / "signed.dbc").write_text(text)
    dbc = CAN.replace('"example"', '"signed.dbc"')
    fine = write_preset(dbc, can_channel("lvdt", "V", "AnalogInputs1", "Ain1"), name="fine.toml")
    assert load_sensors(fine).channel("lvdt").can_signal == "Ain1"  # the DBC itself is not refused
    path = write_preset(dbc, can_channel("lvdt", "V", "AnalogInputs1", "Ain1"),
                        can_channel("draught", "N", "AnalogInputs1", "Ain2", lo=-1000.0, hi=20000.0))
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == (f"{path}: 'channels.draught.can_signal': AnalogInputs1.Ain2 is signed; only unsigned "
                              f"signals are read (SAE J1939: all ones is 'not available')")


@pytest.mark.parametrize("parts, message", [
    (lambda root: [iio_section(root), iio_channel("draught", 1, "N", 1.0, 0.0, 1.0)],
     "missing section '[channels.lvdt]' (the depth channel)"),
    (lambda root: [iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0)],
     "channel 'lvdt' comes from 'iio' but the preset has no [iio] section"),
    (lambda root: [iio_section(root), iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0), iio_channel("pressure", 1, "V", 1.0, 0.0, 1.0)],
     "unknown channel '[channels.pressure]' (channels: lvdt, draught, moisture, ultrasonic, frame_pitch, "
     "frame_heave, hitch_position)"),
    (lambda root: [iio_section(root), iio_channel("lvdt", 0, "V", 1.0, 5.0, 1.0)],
     "'channels.lvdt' needs min < max, got 5, 1 V"),
    (lambda root: [iio_section(root), iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0).replace("gain = ", "coefficients = { value = [1.0, 0.0], unit = \"V\", source = \"assumed\" }\ngain = ")],
     "'channels.lvdt' needs one calibration: 'gain' (and 'offset') or 'coefficients'"),
    (lambda root: [iio_section(root), iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0).replace("gain = {", "gain_ = {")],
     "unknown key 'channels.lvdt.gain_' (did you mean 'gain'?)"),
    (lambda root: [iio_section(root), iio_channel("lvdt", 0, "V", 1.0, 0.0, 10.0), "[hitch]\n"],
     "unknown section '[hitch]' (sections: channels, can, iio, gnss, lvdt_calibration, sinkage)"),
])
def test_bad_presets_are_one_line(write_preset, tmp_path, parts, message):
    path = write_preset(*parts(tmp_path))
    with pytest.raises(ConfigError) as exc:
        load_sensors(path)
    assert str(exc.value) == f"{path}: {message}"
