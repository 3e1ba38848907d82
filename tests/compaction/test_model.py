"""Draught model: closed-form values, exact inversion, term parsing and preset checks."""

import re

import numpy as np
import pytest

from subsoil.compaction.model import DraughtModel, load_draught_model, parse_term, term_unit
from subsoil.errors import ConfigError, ModelError


def test_illustrative_operating_point():
    # the shipped illustrative model at its operating point: D = -6 + 5*1.5 - 0.1*15 + 0.0111*15^2 = 2.4975 kN (~2.5 kN)
    m = load_draught_model()
    assert m.illustrative and m.source == "illustrative"
    assert m.draught_kn(1.5, 15.0, 0.15) == pytest.approx(2.4975, abs=1e-12)
    assert "illustrative" in m.describe()


def test_inverse_is_exact_and_vectorised():
    m = load_draught_model()
    rng = np.random.default_rng(3)
    rho = rng.uniform(1.2, 1.8, (4, 50))
    w = rng.uniform(8, 25, (4, 50))
    d = rng.uniform(0.05, 0.4, (4, 50))
    back = m.bulk_density(m.draught_kn(rho, w, d), w, d)
    assert back.shape == rho.shape
    np.testing.assert_allclose(back, rho, rtol=0, atol=1e-12)


def test_interaction_term_inverse_and_sensitivity():
    # D = 1 + rho*(2 + 0.1 d): dD/drho = 2 + 0.1 d (d in cm)
    m = DraughtModel(("1", "rho", "rho*d"), (1.0, 2.0, 0.1), "assumed")
    assert m.draught_kn(1.5, 10.0, 0.2) == pytest.approx(1 + 1.5 * (2 + 0.1 * 20))
    assert m.bulk_density(m.draught_kn(1.3, 10.0, 0.2), 10.0, 0.2) == pytest.approx(1.3)


@pytest.mark.parametrize("text, powers, unit", [
    ("1", (0, 0, 0), "kN"), ("rho", (1, 0, 0), "kN/(Mg m^-3)"), ("w*d", (0, 1, 1), "kN/% cm"),
    ("d^2", (0, 0, 2), "kN/cm^2"), ("rho*d^2", (1, 0, 2), "kN/(Mg m^-3) cm^2"),
])
def test_parse_term(text, powers, unit):
    t = parse_term(text)
    assert (t.rho_power, t.w_power, t.depth_power) == powers
    assert term_unit(t) == unit


@pytest.mark.parametrize("text, msg", [
    ("rho^2", "rho and w may appear at most to the first power"),
    ("clay", "unknown factor 'clay'"),
    ("d^x", "unknown factor 'd^x'"),
])
def test_bad_terms(text, msg):
    with pytest.raises(ConfigError, match=re.escape(msg)):
        parse_term(text)


def test_model_needs_rho():
    with pytest.raises(ModelError, match="no term contains rho"):
        DraughtModel(("1", "w"), (1.0, 2.0), "assumed")
    with pytest.raises(ModelError, match="2 terms but 1 coefficients"):
        DraughtModel(("1", "rho"), (1.0,), "assumed")


def test_preset_unit_checked(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text('[draught_model]\nterms = ["1", "rho"]\n"1" = { value = 1.0, unit = "kN", source = "assumed" }\n'
                 'rho = { value = 5.0, unit = "kN", source = "assumed" }\n')
    with pytest.raises(ConfigError, match=r"'draught_model.rho' must be in 'kN/\(Mg m\^-3\)', got 'kN'"):
        load_draught_model(p)


def test_dict_roundtrip():
    m = load_draught_model().with_coefficients((-5.0, 4.0, -0.1, 0.01), source="calibrated",
                                               standard_errors=(0.1, 0.1, 0.01, 0.001))
    assert DraughtModel.from_dict(m.to_dict()) == m
