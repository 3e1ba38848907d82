"""Autotune library: limits preset, unreachable designs kept with reasons, margin screen, the pick."""

import re
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from subsoil.design.autotune import (AutotuneLimits, Candidate, choose, design_candidates, load_autotune_limits,
                                     paired_wins, ranked, screen, verify_candidates)
from subsoil.errors import ConfigError
from subsoil.machine import load_machine
from subsoil.plant.analysis import analyse_machine
from subsoil.plant.field import load_field
from subsoil.sim.settings import load_sim_settings
from subsoil.sim.trials import run_trial

MACHINE = load_machine("nh8160-subsoiler")
HP = MACHINE.hitch
PLANT = analyse_machine(MACHINE).reduced
FS = load_sim_settings().control_rate
LIMITS = load_autotune_limits()


def _design(kinds, settling_time_s=0.78, overshoot_pct=10.0):
    return design_candidates(PLANT, kinds, settling_time_s=settling_time_s, overshoot_pct=overshoot_pct, fs=FS,
                             limits={"v_min": HP.v_min, "v_max": HP.v_max}, v_nominal=HP.v_nominal)


def test_shipped_limits_are_the_classical_rules():
    assert (LIMITS.gain_margin_db, LIMITS.phase_margin_deg, LIMITS.loop) == (6.0, 30.0, "discrete")


@pytest.mark.parametrize("entry, message", [
    ('gain_margin_db = { value = 6.0, unit = "1", source = "assumed" }', "'acceptance.gain_margin_db' must be in 'dB'"),
    ('loop = { value = "analog", unit = "", source = "assumed" }',
     "'acceptance.loop': must be one of discrete, delay, got 'analog'"),
])
def test_bad_limits_file_names_the_key(tmp_path, entry, message):
    base = {"gain_margin_db": 'gain_margin_db = { value = 6.0, unit = "dB", source = "assumed" }',
            "phase_margin_deg": 'phase_margin_deg = { value = 30.0, unit = "deg", source = "assumed" }',
            "loop": 'loop = { value = "discrete", unit = "", source = "assumed" }'}
    base[entry.split(" ")[0]] = entry
    path = tmp_path / "limits.toml"
    path.write_text("[acceptance]\n" + "\n".join(base.values()) + "\n")
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_autotune_limits(str(path))


def test_unreachable_type_is_kept_with_its_reason_and_the_others_designed():
    # A slow, well damped spec: the plant already has the phase, so a lead (phase advance) cannot place it.
    cands = _design(["p", "lead", "pid", "pidf"], settling_time_s=3.0, overshoot_pct=2.0)
    by = {c.kind: c for c in cands}
    assert [c.kind for c in cands] == ["p", "lead", "pid", "pidf"]
    assert by["lead"].controller is None
    assert by["lead"].rejected.startswith("specs not reachable with lead")
    for kind in ("p", "pid", "pidf"):
        assert by[kind].rejected is None and by[kind].controller["type"] == kind
    assert screen(by["lead"], LIMITS) is by["lead"]


def test_screen_rejects_exactly_below_the_margin_limits():
    (cand,) = _design(["pidf"])
    m = cand.controller["margins"]["discrete"]
    gm, pm = m["gain_margin_db"], m["phase_margin_deg"]
    assert screen(cand, AutotuneLimits(gm - 0.01, pm - 0.01, "discrete")).rejected is None
    r = screen(cand, AutotuneLimits(gm + 0.01, pm - 0.01, "discrete")).rejected
    assert r == f"discrete loop: gain margin {gm:.1f} dB < {gm + 0.01:g} dB"
    r = screen(cand, AutotuneLimits(gm - 0.01, pm + 0.01, "discrete")).rejected
    assert r.endswith(f"phase margin {pm:.1f} deg < {pm + 0.01:g} deg")
    # one sample of delay costs margin: limits between the two loops separate them
    md = cand.controller["margins"]["delay"]
    assert md["phase_margin_deg"] < pm
    mid = AutotuneLimits(1.0, 0.5 * (pm + md["phase_margin_deg"]), "delay")
    assert "delay" in screen(cand, mid).rejected
    assert screen(cand, replace(mid, loop="discrete")).rejected is None


def test_screen_rejects_an_unstable_discrete_loop():
    (cand,) = _design(["p"])
    obj = {**cand.controller, "predicted_discrete": {**cand.controller["predicted_discrete"], "stable": False}}
    assert screen(Candidate("p", obj), LIMITS).rejected == "discrete loop unstable"


def _stats(v):
    return {"median": v, "p10": v, "p90": v}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.001, 0.2), st.booleans(), st.booleans()), min_size=1, max_size=6))
def test_choose_is_the_minimum_measured_range_among_eligible(rows):
    cands = [Candidate(f"c{i}", {}, rejected="low margin" if rej else None,
                       range_measured_m=None if undriven else _stats(r), range_true_m=None if undriven else _stats(r))
             for i, (r, rej, undriven) in enumerate(rows)]
    eligible = [c for c in cands if c.rejected is None and c.range_measured_m is not None]
    pick = choose(cands)
    if not eligible:
        assert pick is None
    else:
        assert pick in eligible
        assert all(pick.range_measured_m["median"] <= c.range_measured_m["median"] for c in eligible)
    order = ranked(cands)
    assert sorted(map(id, order)) == sorted(map(id, cands))
    assert order[:len(eligible)] == sorted(eligible, key=lambda c: c.range_measured_m["median"])
    if pick is not None:
        assert order[0] is pick


def test_verification_drives_every_candidate_on_the_same_fields_as_a_trial():
    field = load_field("field-a")
    cands = _design(["p", "lead"], settling_time_s=3.0, overshoot_pct=2.0)  # lead unreachable: not driven
    out, ver = verify_candidates(cands, MACHINE, field, "field-a", speed_m_s=1.5, length_m=15.0, runs=2, seed=4)
    by = {c.kind: c for c in out}
    assert by["lead"].range_measured_m is None and by["lead"].range_true_m is None
    assert ver.runs == 2 and ver.seed == 4
    # the no-control reference of the batch is the no-control trial on the same seed: same fields
    alone = run_trial(MACHINE, field, None, speed_m_s=1.5, length_m=15.0, runs=2, seed=4).summary()["range_m"]
    assert ver.reference_measured_m["median"] == pytest.approx(alone["measured"]["median"], rel=1e-9)
    assert ver.reference_true_m["median"] == pytest.approx(alone["true"]["median"], rel=1e-9)
    p = by["p"].range_measured_m
    assert p["p10"] <= p["median"] <= p["p90"]
    assert len(by["p"].field_ranges_measured_m) == 2
    assert np.median(by["p"].field_ranges_measured_m) == pytest.approx(p["median"], rel=1e-12)
    assert choose(out) is by["p"]


def test_paired_wins_count_fields_both_ways():
    a = Candidate("a", {}, field_ranges_measured_m=(0.05, 0.06, 0.07, 0.04))
    b = Candidate("b", {}, field_ranges_measured_m=(0.06, 0.06, 0.05, 0.03))
    assert paired_wins(a, b) == (1, 4) and paired_wins(b, a) == (2, 4)  # one tie counts for neither
