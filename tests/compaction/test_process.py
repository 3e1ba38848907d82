"""From a log to samples: exact recovery on a noiseless log, bad records skipped and counted, CSV logs."""

import csv
import dataclasses
import sqlite3

import numpy as np
import pytest

from subsoil.compaction.model import load_draught_model
from subsoil.compaction.process import process_log, read_log
from subsoil.compaction.survey import realise_truth, records_as_log, simulate_records, write_survey_log
from subsoil.errors import DataError

from compaction_helpers import noiseless, small_settings, synthetic_lines

MODEL = load_draught_model()


def _origin(log):
    return log.meta["field_origin_utm"]


def test_noiseless_log_recovers_true_density_at_the_tine():
    # no logger noise, exact depth, known depth gradient: georeferencing (antenna 2.5 m ahead of the tine),
    # inversion and depth correction must give the true reference-depth density at each tine position
    s = noiseless(small_settings())
    truth = realise_truth(s, rng=np.random.default_rng(1))
    lines = synthetic_lines(s.survey, amplitude_m=0.04)
    rec = simulate_records(s, truth, lines, rng=np.random.default_rng(2), controller_json=None)
    log = records_as_log(rec)
    # (no running median of the depth: it clips the crests of a 4 cm wave by ~0.1 mm, test_depth.py)
    smp = process_log(log, MODEL, dataclasses.replace(_proc(s), trim_sd=10.0, depth_median_length=0.0))
    e0, n0 = _origin(log)
    true_rho, _, _ = truth.at(smp.points["easting_m"] - e0, smp.points["northing_m"] - n0)
    # position exact to ~1e-6 m; density error from bilinear truth over a 0.5 m grid is ~0
    np.testing.assert_allclose(smp.points["bulk_density_ref"], true_rho, atol=2e-4)
    assert len(smp) == rec.cycles["t_s"].size  # nothing lost
    # the tine's depth wandered 4 cm: ignoring it must show, using it must not
    ign = process_log(log, MODEL, dataclasses.replace(_proc(s), trim_sd=10.0), depth_source="setpoint")
    assert np.max(np.abs(ign.points["bulk_density_ref"] - true_rho)) > 0.2


def _proc(s=None):
    """The mapping preset's processing, told the soil's mean depth gradient (as cores at two depths would)."""
    from subsoil.compaction.settings import load_mapping_settings

    p = load_mapping_settings().processing
    s = s or small_settings()
    return dataclasses.replace(p, depth_gradient=s.soil.bulk_density_depth_gradient)


def test_spade_checks_remove_a_sinkage_bias():
    s = noiseless(small_settings())
    truth = realise_truth(s, rng=np.random.default_rng(3))
    lines = synthetic_lines(s.survey, sensor_error=0.006)  # the wheel reads 6 mm too deep
    rec = simulate_records(s, truth, lines, rng=np.random.default_rng(4), controller_json=None)
    smp = process_log(records_as_log(rec), MODEL, _proc())
    assert smp.counts["depth_checks"] == s.survey.depth_checks
    assert smp.depth_offset_m == pytest.approx(0.006, abs=1e-9)
    forced = process_log(records_as_log(rec), MODEL, _proc(), depth_offset_m=0.0)
    e0, n0 = _origin(records_as_log(rec))
    true_rho, _, _ = truth.at(smp.points["easting_m"] - e0, smp.points["northing_m"] - n0)
    assert np.sqrt(np.mean((smp.points["bulk_density_ref"] - true_rho) ** 2)) < 1e-3
    # reading 6 mm too deep credits depth with draught that is density's: at 15 cm the model's depth
    # term grows by 0.0111 ((15.6)^2 - 15^2) kN, worth /5 Mg m^-3, and the depth correction takes off
    # another g * 0.006: the density comes out low by their sum
    g = s.soil.bulk_density_depth_gradient
    bias = np.mean(forced.points["bulk_density_ref"] - true_rho[: len(forced)])
    assert bias == pytest.approx(-(0.0111 * (15.6**2 - 15.0**2) / 5.0 + g * 0.006), rel=0.03)


def test_the_sinkage_correction_carries_its_standard_error_onto_the_map():
    # the wheel reads 6 mm too deep everywhere and the checks are read with 4 mm of ruler error: the
    # correction's standard error is the checks' spread over sqrt(n), and what it puts on the map is
    # that times d(rho_ref)/dd, which for D = ... + 5 rho + 0.0111 d_cm^2 is -0.0111 * 2 d_cm / 5 per cm
    # (-44.4 d per m) minus the depth correction's gradient g
    s = noiseless(small_settings())
    s = dataclasses.replace(s, survey=dataclasses.replace(s.survey, depth_check_sd=0.004))
    truth = realise_truth(s, rng=np.random.default_rng(3))
    lines = synthetic_lines(s.survey, sensor_error=0.006)
    rec = simulate_records(s, truth, lines, rng=np.random.default_rng(4), controller_json=None)
    log = records_as_log(rec)
    smp = process_log(log, MODEL, _proc(s))
    diffs = []
    for tc, dc in log.depth_checks:  # the wheel's reading at a check is true + 6 mm: exact here
        i = int(np.argmin(np.abs(np.asarray(log.cycles["t_s"]) - tc)))
        diffs.append(log.cycles["depth_true_m"][i] + 0.006 - dc)
    assert smp.depth_offset_se_m == pytest.approx(np.std(diffs, ddof=1) / np.sqrt(len(diffs)), rel=1e-9)
    g = s.soil.bulk_density_depth_gradient
    assert smp.density_per_depth == pytest.approx(-44.4 * np.mean(smp.points["depth_used_m"]) - g, rel=1e-6)
    assert smp.depth_calibration_sd == pytest.approx(abs(smp.density_per_depth) * smp.depth_offset_se_m)
    # and it is the slope the map really has: leaving the correction out moves the samples by about
    # the correction times it (linearised: the model's depth term is quadratic)
    forced = process_log(log, MODEL, _proc(s), depth_offset_m=0.0)
    assert len(forced) == len(smp)
    shift = np.mean(forced.points["bulk_density_ref"] - smp.points["bulk_density_ref"])
    assert shift == pytest.approx(smp.density_per_depth * smp.depth_offset_m, rel=0.05)
    assert np.isnan(forced.depth_offset_se_m) and np.isnan(forced.depth_calibration_sd)  # a given offset has none


@pytest.fixture()
def survey_log(tmp_path):
    s = small_settings()
    truth = realise_truth(s, rng=np.random.default_rng(5))
    rec = simulate_records(s, truth, synthetic_lines(s.survey), rng=np.random.default_rng(6), controller_json=None)
    path = tmp_path / "survey.sqlite"
    write_survey_log(path, rec)
    return path, rec


def test_damaged_log_is_mapped_with_bad_records_counted(survey_log, tmp_path):
    path, rec = survey_log
    clean = process_log(read_log(path), MODEL, _proc())
    db = sqlite3.connect(path)
    # malformed NMEA: 5 sentences corrupted; a GNSS gap: all sentences of 3 s removed; NaN draught: 7 cycles
    ids = [r[0] for r in db.execute("SELECT id FROM nmea ORDER BY id LIMIT 5 OFFSET 300")]
    db.executemany("UPDATE nmea SET sentence = substr(sentence, 1, 20) || 'XX*00' WHERE id = ?", [(i,) for i in ids])
    db.execute("DELETE FROM nmea WHERE t_s > 5.0 AND t_s < 8.0")
    db.execute("UPDATE cycles SET draught_n = NULL WHERE id IN (SELECT id FROM cycles ORDER BY id LIMIT 7 OFFSET 300)")
    db.commit()
    db.close()
    smp = process_log(read_log(path), MODEL, _proc())
    c = smp.counts
    assert c["nmea_malformed"] == 5 and c["nan_values"] == 7
    assert c["gnss_gap"] >= 29  # 10 Hz cycles strictly inside the 3 s hole
    warning = smp.warning()
    assert warning.startswith(f"skipped {smp.bad_records} bad records (5 malformed NMEA lines")
    assert f"mapped the other {len(smp)}" in warning
    # the rest is all there
    assert len(smp) == len(clean) - c["gnss_gap"] - 7 + (clean.counts["trimmed"] - c["trimmed"])


def test_csv_log_of_another_logger(survey_log, tmp_path):
    # the same survey written by "another logger" as CSV (no spade checks: no sinkage correction)
    path, rec = survey_log
    ref = process_log(read_log(path), MODEL, _proc(), depth_offset_m=0.0)
    log = read_log(path)
    csv_path = tmp_path / "other.csv"
    fixes = log.fixes
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "lat_deg", "lon_deg", "depth_m", "draught_n", "moisture_pct", "speed_m_s", "hdop"])
        for i, t in enumerate(log.cycles["t_s"]):
            w.writerow([t, fixes.lat_deg[i], fixes.lon_deg[i], log.cycles["depth_measured_m"][i],
                        log.cycles["draught_n"][i], log.cycles["moisture_pct"][i], 1.5, 0.8])
        w.writerow(["oops", "x", "", "", "", "", "", ""])
    got = read_log(csv_path)
    assert got.kind == "csv" and got.malformed_rows == 1
    smp = process_log(got, MODEL, dataclasses.replace(_proc(), depth_offset=0.0))
    assert smp.counts["malformed_rows"] == 1
    assert len(smp) == len(ref)
    np.testing.assert_allclose(smp.points["bulk_density_ref"], ref.points["bulk_density_ref"], atol=1e-9)
    # CSV positions carry 1e-9 degree (0.1 mm); NMEA 1e-7 minute
    np.testing.assert_allclose(smp.points["easting_m"], ref.points["easting_m"], atol=1e-3)


@pytest.mark.parametrize("content, message", [
    (b"SQLite format 3\x00" + b"\x00" * 200, "not a subsoil run log"),
    (b"\x89PNG\r\n\x1a\n\x00\x00", "neither a subsoil run log nor a CSV log"),
    (b"a,b\n1,2\n", "CSV log lacks column 't_s'"),
])
def test_unreadable_logs(tmp_path, content, message):
    p = tmp_path / "bad.log"
    p.write_bytes(content)
    with pytest.raises(DataError, match=message):
        read_log(p)


def test_a_csv_log_with_a_frame_imu_and_altitude_is_aligned_like_the_run_log(tmp_path):
    # a survey with its IMU, written by "another logger": the CSV's frame_pitch_rad, frame_heave_m and
    # altitude_m columns must move the depth to the tine (and take the heave drift out) as the run log does
    from subsoil.compaction.survey import drive_lines

    s = small_settings()
    truth = realise_truth(s, rng=np.random.default_rng(5))
    lines = drive_lines(s.survey, None, seed=6, fields=1)
    rec = simulate_records(s, truth, lines, rng=np.random.default_rng(7), controller_json=None)
    log = records_as_log(rec)
    ref = process_log(log, MODEL, _proc(s), depth_offset_m=0.0)
    assert "moved" in ref.depth_method and "GNSS altitude" in ref.depth_method
    c, f = log.cycles, log.fixes
    assert np.array_equal(f.t_s, c["t_s"])  # one fix per cycle: a row carries both
    csv_path = tmp_path / "imu.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "lat_deg", "lon_deg", "fix_quality", "altitude_m", "depth_m", "draught_n", "moisture_pct",
                    "speed_m_s", "frame_pitch_rad", "frame_heave_m"])
        for i, t in enumerate(c["t_s"]):
            w.writerow([repr(float(v)) for v in (t, f.lat_deg[i], f.lon_deg[i], f.quality[i], f.altitude_m[i],
                                                 c["depth_measured_m"][i],
                                                 c["draught_n"][i], c["moisture_pct"][i], c["speed_m_s"][i],
                                                 c["frame_pitch_rad"][i], c["frame_heave_m"][i])])
    got = process_log(read_log(csv_path), MODEL, _proc(s), depth_offset_m=0.0)
    assert got.depth_method == ref.depth_method
    assert len(got) == len(ref)
    np.testing.assert_allclose(got.points["depth_used_m"], ref.points["depth_used_m"], atol=1e-9)


def test_written_log_processes_like_the_records(survey_log):
    # the study maps in-memory records; the file a user keeps must give the same samples
    path, rec = survey_log
    a = process_log(read_log(path), MODEL, _proc())
    b = process_log(records_as_log(rec), MODEL, _proc())
    assert a.counts == b.counts and a.depth_offset_m == b.depth_offset_m
    for k in ("easting_m", "northing_m", "bulk_density_ref", "draught_n", "depth_measured_m"):
        np.testing.assert_array_equal(a.points[k], b.points[k], err_msg=k)
