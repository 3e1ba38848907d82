"""Calibration against cores inside the map workflow: a field whose soil is not the illustrative one."""

import dataclasses

import numpy as np
import pytest

from compaction_helpers import small_settings, synthetic_lines
from subsoil.compaction.calibrate import pair_cores, read_cores
from subsoil.compaction.georef import from_utm
from subsoil.compaction.mapping import make_map
from subsoil.compaction.model import load_draught_model
from subsoil.compaction.process import process_log
from subsoil.compaction.study import map_rmse
from subsoil.compaction.survey import realise_truth, records_as_log, simulate_records
from subsoil.errors import DataError

TRUE_SOIL = """[draught_model]
terms = ["1", "rho", "w", "d^2"]
"1" = { value = -5.0, unit = "kN", source = "assumed" }
rho = { value = 4.4, unit = "kN/(Mg m^-3)", source = "assumed" }
w = { value = -0.08, unit = "kN/%", source = "assumed" }
"d^2" = { value = 0.0125, unit = "kN/cm^2", source = "assumed" }
"""


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    d = tmp_path_factory.mktemp("cores")
    (d / "true.toml").write_text(TRUE_SOIL)
    s = small_settings(length=40.0, lines=4)
    s = dataclasses.replace(s, soil=dataclasses.replace(s.soil, draught_model=str(d / "true.toml")))
    truth = realise_truth(s, rng=np.random.default_rng(21))
    rec = simulate_records(s, truth, synthetic_lines(s.survey, amplitude_m=0.04), rng=np.random.default_rng(22),
                           controller_json=None)
    return s, truth, records_as_log(rec), d


def _cores(log, truth, mapping, n, rng):
    # cores dug in the furrow at random logged positions: true density at the tine's depth + 0.02 lab error
    smp = process_log(log, load_draught_model(), mapping.processing)
    i = rng.choice(len(smp), n, replace=False)
    e, nn = smp.points["easting_m"][i], smp.points["northing_m"][i]
    e0, n0 = log.meta["field_origin_utm"]
    rho_ref, grad, _ = truth.at(e - e0, nn - n0)
    rho = rho_ref + grad * (smp.points["depth_true_m"][i] - truth.reference_depth_m) + 0.02 * rng.standard_normal(n)
    lat, lon = from_utm(e, nn, smp.crs)
    return lat, lon, rho


def test_cores_fix_a_wrong_model(field, mapping):
    s, truth, log, d = field
    cores = _cores(log, truth, mapping, 40, np.random.default_rng(23))
    plain = make_map(log, load_draught_model(), mapping, out_dir=None, resolution_m=2.0)
    cal = make_map(log, load_draught_model(), mapping, out_dir=d / "out", resolution_m=2.0, cores=cores)
    origin = log.meta["field_origin_utm"]
    e_plain, e_cal = map_rmse(plain.grid, truth, origin), map_rmse(cal.grid, truth, origin)
    assert cal.calibration.n == 40 and cal.calibration.model.source == "calibrated"
    assert not cal.samples.model.illustrative
    # the illustrative model is off by ~0.1 Mg m^-3 on this soil; calibrated, the map is several times better
    assert e_cal < 0.4 * e_plain, (e_plain, e_cal)
    assert (d / "out" / "calibration.json").is_file()
    # the in-sample density error is of the order of the lab error plus the loggers' noise, and CV is honest
    assert cal.calibration.rmse_bulk_density < cal.calibration.cv_rmse_bulk_density < 0.1


def test_cores_csv(tmp_path):
    p = tmp_path / "cores.csv"
    p.write_text("lat_deg,lon_deg,bulk_density_mg_m3\n50.86,4.68,1.52\n50.8601,4.6801,1.61\n")
    lat, lon, rho = read_cores(p)
    np.testing.assert_array_equal(rho, [1.52, 1.61])
    p.write_text("lat,lon,rho\n1,2,3\n")
    with pytest.raises(DataError, match="cores CSV needs columns lat_deg, lon_deg, bulk_density_mg_m3"):
        read_cores(p)


def test_cores_far_from_the_survey(field, mapping):
    _s, _truth, log, _d = field
    smp = process_log(log, load_draught_model(), mapping.processing)
    with pytest.raises(DataError, match="no core lies within 1 m of a logged sample"):
        pair_cores(smp, np.array([51.0]), np.array([4.0]), np.array([1.5]), max_distance_m=1.0)
