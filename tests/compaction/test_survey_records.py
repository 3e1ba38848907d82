"""The survey's map without the NMEA round trip: the fixes made from the records are the fixes a parser
reads back from the sentences the log keeps, and the maps from either are the same map."""

import numpy as np
import pytest

from compaction_helpers import small_settings
from subsoil.compaction.georef import to_utm, utm_crs
from subsoil.compaction.mapping import map_samples
from subsoil.compaction.model import load_draught_model
from subsoil.runlog.gnss import parse_nmea
from subsoil.compaction.process import CompactionLog, process_log, read_log
from subsoil.compaction.survey import (drive_lines, gnss_fixes, realise_truth, records_as_log, simulate_records,
                                       write_survey_log)
from subsoil.machine import load_machine

FIELDS = ("t_s", "lat_deg", "lon_deg", "quality", "hdop", "satellites", "altitude_m", "speed_m_s", "course_deg")


@pytest.fixture(scope="module")
def records():
    s = small_settings()
    machine = load_machine(s.survey.machine_preset)
    lines = drive_lines(s.survey, None, seed=11, machine=machine)
    truth = realise_truth(s, rng=np.random.default_rng(12))
    rec = simulate_records(s, truth, lines, rng=np.random.default_rng(13), controller_json=None, machine=machine)
    return s, truth, rec


def _old_path_log(rec, name):
    """What records_as_log did before: format every sentence and parse it back."""
    log = records_as_log(rec, name)
    return CompactionLog(log.path, log.kind, log.cycles, parse_nmea(rec.nmea()), 0, log.meta, log.depth_checks)


def test_fixes_are_what_the_sentences_say(records):
    _s, _truth, rec = records
    new, old = gnss_fixes(rec), parse_nmea(rec.nmea())
    assert old.counts == new.counts and len(new) == rec.cycles["t_s"].size
    crs = utm_crs(float(old.lat_deg[0]), float(old.lon_deg[0]))
    e_old, n_old = to_utm(old.lat_deg, old.lon_deg, crs)
    e_new, n_new = to_utm(new.lat_deg, new.lon_deg, crs)
    assert np.max(np.hypot(e_new - e_old, n_new - n_old)) <= 1e-9  # m
    for name in FIELDS:  # and in fact number for number
        a, b = getattr(new, name), getattr(old, name)
        assert a.dtype.kind == b.dtype.kind and np.array_equal(a, b, equal_nan=True), name
    # the sentences' rounding is kept: positions moved by up to half a 1e-7 minute step (0.09 mm) from
    # the antenna's simulated position, never more
    g = rec.gnss
    e_sim, n_sim = to_utm(g["lat_deg"], g["lon_deg"], crs)
    moved = np.hypot(e_new - e_sim, n_new - n_sim)
    assert 0 < np.max(moved) < 1.1e-4


def test_map_from_records_equals_map_from_sentences(records, mapping):
    s, truth, rec = records
    model = load_draught_model()
    kw = dict(reference_depth_m=truth.reference_depth_m, depth_source="measured")
    new = process_log(records_as_log(rec, "survey"), model, mapping.processing, **kw)
    old = process_log(_old_path_log(rec, "survey"), model, mapping.processing, **kw)
    assert len(new) == len(old) > 100
    for key in ("easting_m", "northing_m", "bulk_density_ref", "depth_used_m"):
        assert np.array_equal(np.asarray(new.points[key]), np.asarray(old.points[key]), equal_nan=True), key
    g_new = map_samples(new, mapping, resolution_m=2.0)
    g_old = map_samples(old, mapping, resolution_m=2.0)
    assert np.array_equal(g_new.value, g_old.value, equal_nan=True)
    assert np.array_equal(g_new.variance, g_old.variance, equal_nan=True)
    assert np.isfinite(g_new.value).sum() > 50


def test_the_log_keeps_the_sentences(records, tmp_path):
    _s, _truth, rec = records
    path = tmp_path / "survey.sqlite"
    info = write_survey_log(path, rec)
    assert info["nmea"] == 2 * rec.cycles["t_s"].size
    from_file = read_log(path).fixes  # the sentences as subsoil map reads them
    new = gnss_fixes(rec)
    for name in FIELDS:
        assert np.array_equal(getattr(from_file, name), getattr(new, name), equal_nan=True), name
