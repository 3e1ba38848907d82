"""Bad configuration gives the documented error and message."""

import re
import tomllib
from importlib import resources

import pytest

from subsoil.cli import main
from subsoil.errors import ConfigError
from subsoil.machine import load_machine


def _preset_text() -> str:
    return (resources.files("subsoil") / "presets/machines/nh8160-subsoiler.toml").read_text()


def _write(tmp_path, text):
    path = tmp_path / "machine.toml"
    path.write_text(text)
    return path


CASES = [
    # (edit of the shipped preset, message regex)
    (lambda t: t.replace('mass = { value = 5500.0, unit = "kg", source = "reconstructed", note = "whole machine; gives 2.64/2.87 Hz" }\n', ""),
     r"missing key 'tractor\.mass'"),
    (lambda t: t.replace("value = 5500.0", 'value = "heavy"'), r"'tractor\.mass': expected a number, got str 'heavy'"),
    (lambda t: t.replace("value = 5500.0", "value = -5500.0"), r"'tractor\.mass': must be > 0, got -5500"),
    (lambda t: t.replace('unit = "kg", source = "reconstructed", note = "whole', 'unit = "t", source = "reconstructed", note = "whole'),
     r"'tractor\.mass' must be in 'kg', got 't'"),
    (lambda t: t.replace("tau = {", "tua = {"), r"unknown key 'hitch\.tua' \(did you mean 'tau'\?\)"),
    (lambda t: t.replace('tau = { value = 5.128, unit = "1/s", source = "reconstructed"', 'tau = { value = 5.128, unit = "1/s", source = "folklore"'),
     r"'hitch\.tau' needs a source"),
    (lambda t: t.replace("[model]", "[modle]"), r"unknown section '\[modle\]' \(did you mean 'model'\?\)"),
    (lambda t: t.split("[sinkage_fusion]")[0], r"missing section '\[sinkage_fusion\]'"),
    (lambda t: t.replace('v_nominal = { value = 5.0', 'v_nominal = { value = 12.0'), r"need v_min < v_nominal < v_max"),
    (lambda t: t + "\n[broken\n", r"not valid TOML"),
    (lambda t: t.replace("value = [-6.0, 27.0, -6.2]", 'value = [-6.0, "27", -6.2]'),
     r"'wheel_sensor\.lvdt_coefficients\[1\]': expected a number, got str '27'"),
]


@pytest.mark.parametrize("edit, message", CASES)
def test_bad_machine_preset(tmp_path, edit, message):
    path = _write(tmp_path, edit(_preset_text()))
    with pytest.raises(ConfigError, match=message) as info:
        load_machine(path)
    assert str(path) in str(info.value), "the message names the file"
    assert isinstance(info.value, ValueError)


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown machine preset 'nope' \(available: .*nh8160-subsoiler"):
        load_machine("nope")


def test_cli_turns_config_errors_into_one_line(tmp_path, capsys):
    path = _write(tmp_path, _preset_text().replace("value = 5500.0", "value = -1.0"))
    assert main(["model", "--preset", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(r"^subsoil model: error: .*must be > 0", err)


def test_every_shipped_parameter_has_unit_and_source():
    table = tomllib.loads(_preset_text())
    for section, entries in table.items():
        for key, entry in entries.items():
            assert {"value", "unit", "source"} <= set(entry), f"{section}.{key}"


def test_config_show_prints_sources(capsys):
    assert main(["config", "show"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"tractor\.mass\s+5500\s+kg\s+reconstructed", out)


@pytest.mark.parametrize("kind", ["machine", "field", "simulation", "identification", "design", "realtime",
                                  "compaction", "trials"])
def test_every_shipped_preset_kind_shows_and_validates(capsys, kind):
    assert main(["config", "show", "--kind", kind]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"# {kind} preset '")


def test_unknown_preset_of_another_kind(capsys):
    assert main(["config", "show", "--kind", "realtime", "--preset", "tractor9"]) == 2
    assert "unknown realtime preset 'tractor9' (available: default)" in capsys.readouterr().err


def test_each_depth_sensor_reads_the_ground_at_its_own_lead():
    m = load_machine()
    assert m.sensor_ahead_of_tine("wheel") == m.wheel_sensor.ahead_of_tine
    assert m.sensor_ahead_of_tine("ultrasonic") == m.wheel_sensor.ahead_of_tine + m.ultrasonic.ahead_of_wheel
    with pytest.raises(ValueError, match="unknown depth sensor 'lidar'"):
        m.sensor_ahead_of_tine("lidar")


def _mapping_with_models(tmp_path, value: str):
    from subsoil.compaction.settings import load_mapping_settings  # noqa: PLC0415

    text = (resources.files("subsoil") / "presets/compaction/mapping.toml").read_text()
    text = re.sub(r'^models = \{ value = \[[^]]*\]', f"models = {{ value = {value}", text, count=1, flags=re.M)
    path = tmp_path / "mapping.toml"
    path.write_text(text)
    return lambda: load_mapping_settings(path)


@pytest.mark.parametrize("value, message", [
    ('["exponential", "sphericl"]',
     r"'kriging\.models\[1\]': must be one of exponential, gaussian, spherical, got 'sphericl'"),
    ("[]", r"'kriging\.models': must name at least one of exponential, gaussian, spherical"),
    ('["spherical", "spherical"]', r"'kriging\.models': names an entry twice: spherical, spherical"),
    ('"spherical"', r"'kriging\.models': expected a list of names, got str"),
    ("[1.0]", r"'kriging\.models\[0\]': expected text, got float 1.0"),
])
def test_a_list_of_names_is_checked_name_by_name(tmp_path, value, message):
    load = _mapping_with_models(tmp_path, value)
    with pytest.raises(ConfigError, match=message):
        load()


def test_a_list_of_names_reads_as_a_tuple_in_order(tmp_path):
    assert _mapping_with_models(tmp_path, '["gaussian", "exponential"]')().kriging.models == ("gaussian", "exponential")
