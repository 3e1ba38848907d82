"""Export of run logs: CSV and Parquet read back exactly; GeoPackage points sit on the GNSS track."""

from __future__ import annotations

import csv

import numpy as np
import pyarrow.parquet as pq
import pynmea2
import pyogrio.raw
import pytest
import shapely
from pyproj import Transformer

from subsoil.cli import main
from subsoil.errors import DataError
from subsoil.runlog import CYCLE_COLUMNS, RunLogWriter, export_log

LAT0, LON0 = 50.8640, 4.6790  # Heverlee, Belgium: UTM zone 31N
SPEED_M_S = 0.5
DT = 1 / 30


def gga(lat: float, lon: float, quality: int = 4) -> str:
    def dm(x: float, width: int) -> str:
        d = int(abs(x))
        return f"{d:0{width}d}{(abs(x) - d) * 60:010.7f}"
    msg = pynmea2.GGA("GP", "GGA", ("120000.00", dm(lat, 2), "N" if lat >= 0 else "S", dm(lon, 3),
                                    "E" if lon >= 0 else "W", str(quality), "12", "0.8", "60.0", "M", "47.0", "M", "", ""))
    return str(msg)


def make_log(path, *, gnss: bool = True, n: int = 90):
    """A straight run due north at 0.5 m/s, fixes at 10 Hz, cycles at 30 Hz."""
    fwd = Transformer.from_crs("EPSG:4326", "EPSG:32631", always_xy=True)
    inv = Transformer.from_crs("EPSG:32631", "EPSG:4326", always_xy=True)
    e0, n0 = fwd.transform(LON0, LAT0)
    with RunLogWriter(path, meta={"machine_preset": "nh8160-subsoiler"}, commit_interval_s=0.2) as log:
        for k in range(n):
            t = k * DT
            log.cycle(t_s=t, mode="auto", depth_measured_m=0.15 + 0.001 * k, command_v=5.0,
                      depth_true_m=np.nan, fault=None if k % 10 else "stuck")
            if gnss and k % 3 == 0:
                lon, lat = inv.transform(e0, n0 + SPEED_M_S * t)
                log.nmea(t, gga(lat, lon))
        if gnss:
            log.nmea(0.5, "$GPGGA,garbage*00")  # an unparsable sentence is skipped, not fatal
    return e0, n0


def test_csv_reads_back_bit_identical(tmp_path):
    make_log(tmp_path / "r.sqlite")
    out = tmp_path / "r.csv"
    summary = export_log(tmp_path / "r.sqlite", out, "csv")
    assert summary["rows"] == 90
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == list(CYCLE_COLUMNS)
    assert [float(r["depth_measured_m"]) for r in rows] == [0.15 + 0.001 * k for k in range(90)]
    assert rows[0]["depth_true_m"] == "" and rows[0]["fault"] == "stuck" and rows[1]["fault"] == ""


def test_parquet_has_nulls_and_meta(tmp_path):
    make_log(tmp_path / "r.sqlite")
    export_log(tmp_path / "r.sqlite", tmp_path / "r.parquet", "parquet")
    table = pq.read_table(tmp_path / "r.parquet")
    assert table.column_names == list(CYCLE_COLUMNS)
    assert table.column("depth_true_m").null_count == 90
    np.testing.assert_array_equal(table.column("t_s").to_numpy(), np.arange(90) * DT)
    assert b"nh8160-subsoiler" in table.schema.metadata[b"subsoil_runlog_meta"]


def test_gpkg_points_follow_the_track(tmp_path):
    e0, n0 = make_log(tmp_path / "r.sqlite")
    summary = export_log(tmp_path / "r.sqlite", tmp_path / "r.gpkg", "gpkg")
    assert summary["crs"] == "EPSG:32631"
    # cycles from the first to the last fix (t = 0 .. 87/30 s) are placed; the last two lie beyond it
    assert summary["placed"] == 88
    meta, _, geom, fields = pyogrio.raw.read(str(tmp_path / "r.gpkg"))
    assert "32631" in meta["crs"]
    pts = shapely.from_wkb(geom)
    x, y = shapely.get_x(pts), shapely.get_y(pts)
    t = fields[meta["fields"].tolist().index("t_s")]
    # the run is a straight line at constant speed, so interpolation is exact to projection round-off
    np.testing.assert_allclose(x, e0, atol=1e-3, err_msg="easting (m)")
    np.testing.assert_allclose(y, n0 + SPEED_M_S * t, atol=1e-3, err_msg="northing (m)")


def test_gpkg_without_gnss_says_so(tmp_path):
    make_log(tmp_path / "r.sqlite", gnss=False)
    with pytest.raises(DataError, match="run log has no GNSS"):
        export_log(tmp_path / "r.sqlite", tmp_path / "r.gpkg", "gpkg")


def test_cli_export_and_errors(tmp_path, capsys):
    make_log(tmp_path / "r.sqlite", gnss=False)
    assert main(["log", "export", str(tmp_path / "r.sqlite"), "--format", "csv", "--out", str(tmp_path / "o.csv")]) == 0
    assert "90 cycles" in capsys.readouterr().out
    assert main(["log", "export", str(tmp_path / "r.sqlite"), "--format", "gpkg", "--out", str(tmp_path / "o.gpkg")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("subsoil log: error: run log has no GNSS (no NMEA sentences): cannot write a GeoPackage; "
                   "export csv or parquet instead")
    junk = tmp_path / "junk.sqlite"
    junk.write_text("hello")
    assert main(["log", "export", str(junk), "--format", "csv", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("subsoil log: error: ") and "not a subsoil run log" in err and "\n" not in err


def test_cli_show_json(tmp_path, capsys):
    import json
    make_log(tmp_path / "r.sqlite")
    assert main(["log", "show", str(tmp_path / "r.sqlite"), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["cycles"] == 90 and obj["nmea"] == 31 and obj["meta"]["machine_preset"] == "nh8160-subsoiler"


def test_fixes_skip_invalid_and_fall_back_to_rmc():
    from subsoil.compaction.nmea import format_rmc
    import datetime as dt

    from subsoil.runlog import parse_nmea

    when = dt.datetime(2026, 4, 20, 10, 0, tzinfo=dt.timezone.utc)
    rows = [(0.0, gga(LAT0, LON0, quality=0)), (0.1, "not nmea"), (0.2, gga(LAT0, LON0 + 1e-5))]
    fixes = parse_nmea(rows)
    assert len(fixes) == 1 and fixes.quality[0] == 4  # the no-fix GGA and the junk are skipped
    rmc_only = [(0.0, format_rmc(when, LAT0, LON0, speed_m_s=0.5, course_deg=0.0)),
                (0.1, format_rmc(when, LAT0 + 1e-6, LON0, speed_m_s=0.5, course_deg=0.0))]
    fixes = parse_nmea(rmc_only)
    assert len(fixes) == 2 and fixes.lat_deg[1] == pytest.approx(LAT0 + 1e-6, abs=1e-9)
    with pytest.raises(DataError, match="fewer than two valid NMEA GGA/RMC fixes"):
        from subsoil.runlog import place_cycles
        place_cycles(np.array([0.0]), parse_nmea(rows))
