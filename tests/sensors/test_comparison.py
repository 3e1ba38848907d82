"""The sensor test: the sinkage correction from the clean lines recovers the field's sinkage."""

import dataclasses

import numpy as np
import pytest

from subsoil.errors import ModelError
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sensors.comparison import compare_sensors, has_stubble

MACHINE = load_machine()


@pytest.mark.parametrize("sinkage", [0.004, 0.010, 0.020])
def test_sinkage_correction_recovers_the_configured_sinkage(sinkage):
    field = load_field("field-a")
    field = dataclasses.replace(field, contact=dataclasses.replace(field.contact, sinkage=sinkage))
    r = compare_sensors(MACHINE, field, name="a", clean_lines=5, stubble_line=False, speed_m_s=0.5,
                        length_m=20.0, rate_hz=300.0, rng=np.random.default_rng(12))
    # the wheel over-measures frame height by its sinkage; what else differs between the sensors
    # (beam maximum vs rolling envelope, frame motion between their passages) averages out to < 2 mm
    assert r.sinkage_correction_m == pytest.approx(sinkage, abs=0.002)
    assert r.configured_sinkage_m == sinkage


def test_stubble_line_is_the_odd_one_out():
    field = load_field("field-a")
    assert has_stubble(field) and not has_stubble(load_field("soil-road"))
    r = compare_sensors(MACHINE, field, name="a", clean_lines=2, stubble_line=True, speed_m_s=0.5,
                        length_m=15.0, rate_hz=300.0, rng=np.random.default_rng(13))
    assert [line.stubble for line in r.lines] == [False, False, True]
    stubble = r.lines[-1]
    # ultrasonic echoes from stalk tops (~0.15 m) that the 175 N wheel flattens: large and positive
    assert stubble.sd_m > 3 * r.clean_sd_m and stubble.mean_m > r.sinkage_correction_m + 0.005


def test_bad_settings():
    with pytest.raises(ModelError, match=r"sensor test: speed must be > 0, got 0.0"):
        compare_sensors(MACHINE, load_field("asphalt"), name="x", clean_lines=1, stubble_line=False,
                        speed_m_s=0.0, length_m=5.0, rate_hz=300.0, rng=np.random.default_rng(0))
