"""Field presets: every shipped preset loads; bad files fail with a message naming the key."""

import dataclasses

import pytest

from subsoil.config import preset_names
from subsoil.errors import ConfigError
from subsoil.plant.field import NO_CLODS, NO_STUBBLE, FieldParams, load_field

SHIPPED = ("asphalt", "soil-road", "field-a", "field-b")


def test_shipped_presets_are_listed_and_load():
    assert set(SHIPPED) <= set(preset_names("field"))
    for name in SHIPPED:
        assert isinstance(load_field(name), FieldParams)


def test_paper_facts_in_presets():
    a, b, asphalt = load_field("field-a"), load_field("field-b"), load_field("asphalt")
    # the field presets' reading of the paper: field A near w = 2.5-3, Gd(n0) of order 1e-3 m^3; n0 = 0.1 cycles/m
    assert 2.5 <= a.surface.waviness <= 3.0
    assert 3e-4 <= a.surface.gd_n0 <= 3e-3
    assert a.surface.n0 == b.surface.n0 == 0.1
    # field A soft (sinks, 10 mm default), stubble; field B hard with many clods; asphalt does not deform
    assert a.contact.sinkage == pytest.approx(0.010)
    assert a.stubble.plants_per_m2 > 0 and b.clods.density > a.clods.density
    assert b.contact.sinkage < a.contact.sinkage and asphalt.contact.sinkage == 0.0
    # optional sections default to "none"; roads have no soil, fields a wet and a dry one
    assert asphalt.clods == NO_CLODS and asphalt.stubble == NO_STUBBLE and asphalt.soil is None
    assert a.soil.moisture_mean > b.soil.moisture_mean and a.soil.bulk_density_mean < b.soil.bulk_density_mean


def _write(tmp_path, text):
    path = tmp_path / "f.toml"
    path.write_text(text)
    return str(path)


def _base_text():
    from importlib import resources

    return (resources.files("subsoil") / "presets" / "fields" / "asphalt.toml").read_text()


def test_calibration_table_is_free_form_and_kept(tmp_path):
    text = _base_text() + '\n[calibration]\nmethod = "range match"\nseeds = [1, 2]\n[calibration.target]\nrange_m = 0.12\n'
    field = load_field(_write(tmp_path, text))
    assert field.calibration["method"] == "range match"
    assert field.calibration["target"]["range_m"] == 0.12
    with pytest.raises(TypeError):
        field.calibration["method"] = "x"  # read-only provenance
    # provenance does not make two otherwise equal fields different
    assert field == dataclasses.replace(field, calibration=None)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t + "\n[mud]\nx = 1\n", r"unknown section '\[mud\]'"),
        (lambda t: t.replace("waviness =", "wavyness ="), r"unknown key 'surface.wavyness' \(did you mean 'waviness'\?\)"),
        (lambda t: t.replace('unit = "m^3"', 'unit = "m^2"'), r"'surface.gd_n0' must be in 'm\^3', got 'm\^2'"),
        (lambda t: t.replace("n_max = { value = 10.0", "n_max = { value = 0.001"), r"need n_min < n_max"),
        (lambda t: t.replace("restitution = { value = 0.5", "restitution = { value = 1.5"), r"'contact.restitution': must be <= 1, got 1.5"),
        (lambda t: "calibration = 3\n" + t, r"'\[calibration\]' must be a table"),
        (lambda t: t + "\n[soil]\nbulk_density_mean = 1.4\n", r"'soil.bulk_density_mean' must be \{ value = ..."),
    ],
)
def test_bad_field_files(tmp_path, edit, message):
    with pytest.raises(ConfigError, match=message):
        load_field(_write(tmp_path, edit(_base_text())))


def test_unknown_preset_names_the_available_ones():
    with pytest.raises(ConfigError, match=r"unknown field preset 'mars' \(available: asphalt, .*field-a"):
        load_field("mars")


def test_without_removes_features():
    a = load_field("field-a").without("stubble", "clods")
    assert a.stubble == NO_STUBBLE and a.clods == NO_CLODS
    with pytest.raises(ValueError, match="unknown field feature 'rocks'"):
        a.without("rocks")
