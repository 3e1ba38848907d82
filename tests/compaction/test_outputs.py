"""Map products read back with pyogrio and rasterio: right CRS, right values, every logged field."""

import csv

import numpy as np
import pyogrio
import pytest
import rasterio

from compaction_helpers import small_settings, synthetic_lines
from subsoil.compaction.mapping import make_map
from subsoil.compaction.model import load_draught_model
from subsoil.compaction.survey import realise_truth, simulate_records, write_survey_log


@pytest.fixture(scope="module")
def mapped(tmp_path_factory, mapping):
    d = tmp_path_factory.mktemp("map")
    s = small_settings()
    truth = realise_truth(s, rng=np.random.default_rng(7))
    rec = simulate_records(s, truth, synthetic_lines(s.survey), rng=np.random.default_rng(8), controller_json=None)
    write_survey_log(d / "log.sqlite", rec)
    return make_map(d / "log.sqlite", load_draught_model(), mapping, out_dir=d / "out", resolution_m=2.0)


def test_geopackage_reads_back(mapped):
    info = pyogrio.read_info(mapped.outputs["gpkg"])
    assert info["crs"] == "EPSG:32631" and info["geometry_type"] == "Point"
    assert info["features"] == len(mapped.samples)
    for field in ("t_s", "draught_n", "moisture_pct", "depth_measured_m", "depth_true_m", "setpoint_depth_m",
                  "command_v", "speed_m_s", "fix_quality", "hdop", "heading_deg", "bulk_density_ref"):
        assert field in info["fields"], field
    _meta, _fids, geom, fields = pyogrio.raw.read(mapped.outputs["gpkg"])
    names = list(info["fields"])
    import shapely  # noqa: PLC0415

    pts = shapely.from_wkb(geom)
    np.testing.assert_allclose(shapely.get_x(pts), mapped.samples.points["easting_m"], atol=1e-6)
    np.testing.assert_allclose(fields[names.index("bulk_density_ref")], mapped.samples.points["bulk_density_ref"])


def test_geotiff_reads_back(mapped):
    g = mapped.grid
    with rasterio.open(mapped.outputs["geotiff"]) as src:
        assert src.crs.to_epsg() == 32631 and src.count == 2
        assert src.descriptions == ("bulk_density_mg_m3", "kriging_variance_mg2_m6")
        rho, var = src.read(1), src.read(2)
        # the centre of pixel (row 0, col 0) is the grid's first cell centre
        x, y = src.xy(0, 0)
        assert (x, y) == pytest.approx((g.x_m[0], g.y_m[0]))
        assert src.res == (2.0, 2.0)
    np.testing.assert_allclose(rho, g.value.astype("float32"), equal_nan=True)
    np.testing.assert_allclose(var, g.variance.astype("float32"), equal_nan=True)
    finite = np.isfinite(rho)
    assert finite.mean() > 0.8 and np.all((rho[finite] > 1.0) & (rho[finite] < 2.2))
    assert np.all(var[finite] >= 0)


def test_csv_and_png(mapped):
    with open(mapped.outputs["csv"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(mapped.samples)
    assert float(rows[0]["easting_m"]) == pytest.approx(mapped.samples.points["easting_m"][0], abs=1e-3)
    with open(mapped.outputs["png"], "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
