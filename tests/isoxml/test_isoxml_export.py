"""``subsoil log export --format isoxml`` and ``subsoil map --isoxml``: the exported TaskData validates
and re-imports to the logged points and values within the DDIs' resolution."""

from __future__ import annotations

import csv
import datetime as dt
import json
import sys
from pathlib import Path

import numpy as np
import pynmea2
import pytest
import rasterio
import shapely
from lxml import etree
from pyproj import CRS, Transformer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "compaction"))
from compaction_helpers import small_survey_log  # noqa: E402

from subsoil.cli import main  # noqa: E402
from subsoil.isoxml import ddi, read_taskdata  # noqa: E402
from subsoil.isoxml.schema import schema  # noqa: E402
from subsoil.runlog import RunLogReader, RunLogWriter, parse_nmea, place_cycles  # noqa: E402

LAT0, LON0 = 50.8640, 4.6790  # Heverlee, Belgium: UTM zone 31N
UTM = "EPSG:32631"
START = "2026-12-16T10:00:00+00:00"
DT = 1 / 30
SPEED = 1.0  # m/s
LANE = 20.0  # m
GAP = 6.0  # m between the two lanes


def _gga(lat: float, lon: float, alt: float, hdop: float = 0.8, satellites: int = 12) -> str:
    def dm(x: float, width: int) -> str:
        d = int(abs(x))
        return f"{d:0{width}d}{(abs(x) - d) * 60:010.7f}"
    return str(pynmea2.GGA("GP", "GGA", ("100000.00", dm(lat, 2), "N", dm(lon, 3), "E", "4", f"{satellites:02d}",
                                         f"{hdop:.1f}", f"{alt:.1f}", "M", "47.0", "M", "", "")))


def _hdop(fix: int) -> float:
    return 0.6 + 0.1 * (fix % 7)


def _satellites(fix: int) -> int:
    return 9 + fix % 5


def _track(t: float) -> tuple[float, float]:
    """Up one lane, across, down the next: (east, north) offsets [m] at time t."""
    s = SPEED * t
    if s <= LANE:
        return 0.0, s
    if s <= LANE + GAP:
        return s - LANE, LANE
    return GAP, max(0.0, LANE - (s - LANE - GAP))


def _lanes_log(path: Path, *, gnss: bool = True) -> None:
    fwd = Transformer.from_crs("EPSG:4326", UTM, always_xy=True)
    inv = Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    e0, n0 = fwd.transform(LON0, LAT0)
    n = int((2 * LANE + GAP) / SPEED / DT)
    with RunLogWriter(path, meta={"machine_preset": "nh8160-subsoiler", "start_time": START}) as log:
        for k in range(n):
            t = k * DT
            depth = np.nan if k % 17 == 5 else 0.30 + 0.02 * np.sin(t)  # a dropped depth reading now and then
            log.cycle(t_s=t, mode="auto", setpoint_depth_m=0.30, depth_measured_m=depth, command_v=5.0,
                      draught_n=15_000 + 3_000 * np.cos(0.7 * t), speed_m_s=SPEED + 0.01 * np.sin(3 * t))
            if gnss and k % 3 == 0:
                de, dn = _track(t)
                lon, lat = inv.transform(e0 + de, n0 + dn)
                log.nmea(t, _gga(lat, lon, 60.0 + 0.01 * k, _hdop(k // 3), _satellites(k // 3)))


@pytest.fixture(scope="module")
def lanes(tmp_path_factory):
    path = tmp_path_factory.mktemp("isoxml") / "lanes.sqlite"
    _lanes_log(path)
    return path


def test_log_export_reimports_to_the_same_points_and_values(lanes, tmp_path, capsys):
    out = tmp_path / "stick"
    assert main(["log", "export", str(lanes), "--format", "isoxml", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    folder = out / "TASKDATA"
    assert summary["taskdata"] == str(folder / "TASKDATA.XML")
    assert {p.name for p in folder.iterdir()} >= {"TASKDATA.XML", "TLG00001.XML", "TLG00001.BIN"}
    assert schema("taskdata").validate(etree.parse(str(folder / "TASKDATA.XML")))
    assert schema("timelog").validate(etree.parse(str(folder / "TLG00001.XML")))

    with RunLogReader(lanes) as r:
        cycles, nmea = r.cycles(), r.nmea()
    placed = place_cycles(cycles["t_s"], parse_nmea(nmea))
    keep = placed["index"]
    td = read_taskdata(folder)
    log = td.timelogs[0]
    assert len(log) == keep.size == summary["records"] and keep.size > 1000
    start = np.datetime64(dt.datetime.fromisoformat(START).replace(tzinfo=None), "ms")
    assert np.array_equal(log.time, start + np.rint(cycles["t_s"][keep] * 1000).astype("timedelta64[ms]"))
    assert np.max(np.abs(log.lat_deg - placed["lat_deg"])) <= 0.5e-7 + 1e-12
    assert np.max(np.abs(log.lon_deg - placed["lon_deg"])) <= 0.5e-7 + 1e-12
    assert set(log.status) == {4}  # GGA quality 4 is PositionStatus 4, RTK fixed
    # each record carries the HDOP and satellites of the fix it was placed after (every third cycle)
    fix = np.asarray(keep) // 3
    assert np.allclose(log.hdop, [_hdop(f) for f in fix], atol=1e-9)
    assert np.array_equal(log.satellites, [_satellites(f) for f in fix])
    for key, column in (("setpoint_tillage_depth", "setpoint_depth_m"), ("actual_tillage_depth", "depth_measured_m"),
                        ("actual_speed", "speed_m_s"), ("draught_force", "draught_n")):
        want, got = cycles[column][keep], log.values[key]
        assert np.array_equal(np.isnan(got), np.isnan(want)), key
        ok = np.isfinite(want)
        assert np.max(np.abs(got[ok] - want[ok])) <= ddi(key).si_per_count / 2 + 1e-12, key
    # the partfield boundary is the surveyed area: the lanes' hull, 6 m x 20 m
    pts = shapely.points(log.lon_deg, log.lat_deg)
    assert td.boundary.buffer(1e-7).contains(pts).all()
    fwd = Transformer.from_crs("EPSG:4326", UTM, always_xy=True)
    area = shapely.transform(td.boundary, lambda xy: np.column_stack(fwd.transform(xy[:, 0], xy[:, 1]))).area
    assert area == pytest.approx(GAP * LANE, rel=0.02)


def test_log_without_gnss_is_one_line_and_exit_2(tmp_path, capsys):
    _lanes_log(tmp_path / "r.sqlite", gnss=False)
    assert main(["log", "export", str(tmp_path / "r.sqlite"), "--format", "isoxml", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == f"subsoil log: error: {tmp_path / 'r.sqlite'}: no GNSS fixes: ISOXML needs positions\n"
    assert not (tmp_path / "o" / "TASKDATA").exists()


def test_an_earlier_taskdata_is_replaced_only_with_force_and_only_ours(lanes, tmp_path, capsys):
    args = ["log", "export", str(lanes), "--format", "isoxml", "--out", str(tmp_path)]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 2
    assert capsys.readouterr().err.strip().endswith("TASKDATA: already exists (give --force to replace it)")
    assert main([*args, "--force"]) == 0
    capsys.readouterr()
    theirs = tmp_path / "theirs"
    (theirs / "TASKDATA").mkdir(parents=True)
    (theirs / "TASKDATA" / "TASKDATA.XML").write_text("<a tractor's own task/>")
    assert main(["log", "export", str(lanes), "--format", "isoxml", "--out", str(theirs), "--force"]) == 2
    assert "folder holds files subsoil did not write" in capsys.readouterr().err
    assert (theirs / "TASKDATA" / "TASKDATA.XML").read_text() == "<a tractor's own task/>"


def test_map_isoxml_grid_and_samples_match_the_map(tmp_path, capsys):
    small_survey_log(tmp_path / "run.sqlite")
    assert main(["map", str(tmp_path / "run.sqlite"), "--out", str(tmp_path / "m"), "--resolution", "2",
                 "--isoxml", str(tmp_path / "iso"), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["outputs"]["isoxml"] == str(tmp_path / "iso" / "TASKDATA" / "TASKDATA.XML")
    td = read_taskdata(tmp_path / "iso" / "TASKDATA")
    g = td.grid
    lat, lon = g.centres()
    glon, glat = np.meshgrid(lon, lat)
    with rasterio.open(tmp_path / "m" / "bulk_density.tif") as tif:
        fwd = Transformer.from_crs("EPSG:4326", tif.crs.to_wkt(), always_xy=True)
        x, y = fwd.transform(glon.ravel(), glat.ravel())
        band = tif.read(1)
        t = tif.transform  # north-up: x = c + a col, y = f + e row
        col = np.floor((np.asarray(x) - t.c) / t.a).astype(int)
        row = np.floor((np.asarray(y) - t.f) / t.e).astype(int)
        inside = (row >= 0) & (row < tif.height) & (col >= 0) & (col < tif.width)
        want = np.full(row.size, np.nan)
        want[inside] = band[row[inside], col[inside]]
    got = g.values["dry_bulk_density"].ravel()
    assert np.array_equal(np.isnan(got), np.isnan(want)) and np.isfinite(got).sum() > 50
    ok = np.isfinite(want)
    assert np.max(np.abs(got[ok] - want[ok])) <= 0.0005 + 1e-6  # 1 kg m^-3; the GeoTIFF is float32
    # the samples as a time log: each with its bulk density at the reference depth
    with open(tmp_path / "m" / "samples.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    log = td.timelogs[0]
    assert len(log) == len(rows) == obj["points"]
    rho = np.array([float(r["bulk_density_ref"]) for r in rows])
    assert np.max(np.abs(log.values["dry_bulk_density"] - rho)) <= 0.0005 + 1e-9
    assert np.max(np.abs(log.lat_deg - np.array([float(r["lat_deg"]) for r in rows]))) <= 0.5e-7 + 1e-9
    assert td.boundary.buffer(1e-7).contains(shapely.points(log.lon_deg, log.lat_deg)).all()


def test_map_isoxml_into_a_file_is_refused_before_the_work(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert main(["map", str(tmp_path / "nothing.sqlite"), "--isoxml", str(tmp_path / "f")]) == 2
    assert capsys.readouterr().err.strip() == f"subsoil map: error: {tmp_path / 'f'}: is a file, expected a folder to put TASKDATA/ in"


class _Samples:
    """The part of compaction.process.Samples the TaskData export reads."""

    def __init__(self, points, crs):
        self.points, self.crs = points, crs

    def __len__(self):
        return len(self.points["easting_m"])


def test_a_map_without_a_start_time_is_a_grid_and_a_boundary_only(tmp_path):
    # a CSV log has no start time: no time log (and so no device), the grid and the boundary all the same
    from subsoil.compaction.kriging import MapGrid
    from subsoil.isoxml.export import write_map_taskdata

    res = 5.0
    x = 665_000 + (np.arange(8) + 0.5) * res
    y = 5_636_040 - (np.arange(6) + 0.5) * res  # row 0 at the north edge
    value = 1.3 + 0.01 * np.arange(48).reshape(6, 8)
    value[0, 0] = np.nan
    grid = MapGrid(x, y, res, value, np.zeros_like(value), "idw", None)
    e, n = np.meshgrid(x, y)
    samples = _Samples({"easting_m": e.ravel(), "northing_m": n.ravel()}, CRS.from_user_input(UTM))
    summary = write_map_taskdata(tmp_path, samples, grid, meta=None)
    td = read_taskdata(tmp_path / "TASKDATA")
    assert td.timelogs == () and td.client_name == 0 and summary["records"] == 0
    assert not (tmp_path / "TASKDATA" / "TLG00001.BIN").exists()
    assert etree.parse(str(tmp_path / "TASKDATA" / "TASKDATA.XML")).find("DVC") is None
    # each lat/lon cell holds the value of the map cell its centre falls in, to 1 kg m^-3
    lat, lon = td.grid.centres()
    glon, glat = np.meshgrid(lon, lat)
    ex, ny = Transformer.from_crs("EPSG:4326", UTM, always_xy=True).transform(glon.ravel(), glat.ravel())
    want = grid.sample(ex, ny)
    got = td.grid.values["dry_bulk_density"].ravel()
    assert np.array_equal(np.isnan(got), np.isnan(want)) and np.isfinite(got).sum() >= 40
    assert np.nanmax(np.abs(got - want)) <= 0.0005 + 1e-12
    # cells as tall as the map's: 5 m is 4.5e-5 deg of latitude (about 111.25 km a degree at 50.9 N)
    assert td.grid.cell_north_deg == pytest.approx(res / 111_250, rel=0.01)


def _vector(path: Path, geoms, crs: str | None, driver: str = "GPKG") -> Path:
    import pyogrio.raw

    kind = geoms[0].geom_type
    pyogrio.raw.write(str(path), shapely.to_wkb(geoms), [], [], driver=driver, geometry_type=kind, crs=crs)
    return path


def _field_outline(de: float = 0.0) -> shapely.Polygon:
    """A field around the lanes (UTM), its corner ``de`` m east of theirs."""
    e0, n0 = Transformer.from_crs("EPSG:4326", UTM, always_xy=True).transform(LON0, LAT0)
    return shapely.box(e0 - 10 + de, n0 - 10, e0 + GAP + 10 + de, n0 + LANE + 10)


def test_a_boundary_file_is_the_partfield_outline(lanes, tmp_path, capsys):
    path = _vector(tmp_path / "field.gpkg", [_field_outline()], UTM)
    out = tmp_path / "stick"
    assert main(["log", "export", str(lanes), "--format", "isoxml", "--out", str(out), "--boundary", str(path)]) == 0
    assert f"the partfield boundary from {path}" in capsys.readouterr().out
    td = read_taskdata(out / "TASKDATA")
    fwd = Transformer.from_crs("EPSG:4326", UTM, always_xy=True)
    back = shapely.transform(td.boundary, lambda xy: np.column_stack(fwd.transform(xy[:, 0], xy[:, 1])))
    # the field's outline to the PNT's 1e-9 degree (0.1 mm), not the lanes' hull
    assert back.hausdorff_distance(_field_outline()) < 1e-3
    assert back.area == pytest.approx((GAP + 20) * (LANE + 20), rel=1e-6)


@pytest.mark.parametrize("case, message", [
    ("elsewhere", "the boundary holds none of the {n} positions: is it this field's?"),
    ("points", "a boundary is a polygon layer, this one holds Point"),
    ("no crs", "the boundary has no CRS: save it with one (e.g. EPSG:4326)"),
    ("missing", "not a readable boundary file (GeoPackage, shapefile, GeoJSON)"),
])
def test_a_bad_boundary_is_one_line_and_exit_2(lanes, tmp_path, capsys, case, message):
    if case == "elsewhere":
        path = _vector(tmp_path / "b.gpkg", [_field_outline(de=500.0)], UTM)
    elif case == "points":
        path = _vector(tmp_path / "b.gpkg", [shapely.Point(0, 0)], UTM)
    elif case == "no crs":
        path = _vector(tmp_path / "b.shp", [_field_outline()], None, driver="ESRI Shapefile")
    else:
        path = tmp_path / "nowhere.gpkg"
    out = tmp_path / "stick"
    assert main(["log", "export", str(lanes), "--format", "isoxml", "--out", str(out), "--boundary", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("subsoil log: error: ")
    with RunLogReader(lanes) as r:
        n = place_cycles(r.cycles()["t_s"], parse_nmea(r.nmea()))["index"].size
    assert message.format(n=n) in err
    assert not (out / "TASKDATA").exists()


def test_a_boundary_is_refused_for_the_log_s_own_formats(lanes, tmp_path, capsys):
    assert main(["log", "export", str(lanes), "--format", "csv", "--out", str(tmp_path / "a.csv"),
                 "--boundary", "field.gpkg"]) == 2
    assert capsys.readouterr().err == ("subsoil log: error: --boundary is for --format isoxml (a partfield's outline), "
                                       "not csv\n")
    assert not (tmp_path / "a.csv").exists()


def test_map_isoxml_takes_the_field_s_boundary(tmp_path, capsys):
    small_survey_log(tmp_path / "run.sqlite")
    with RunLogReader(tmp_path / "run.sqlite") as r:
        fixes = parse_nmea(r.nmea())
    field = shapely.box(fixes.lon_deg.min() - 1e-4, fixes.lat_deg.min() - 1e-4, fixes.lon_deg.max() + 1e-4,
                        fixes.lat_deg.max() + 1e-4)
    path = _vector(tmp_path / "field.gpkg", [field], "EPSG:4326")
    assert main(["map", str(tmp_path / "run.sqlite"), "--out", str(tmp_path / "m"), "--resolution", "2",
                 "--isoxml", str(tmp_path / "iso"), "--boundary", str(path)]) == 0
    capsys.readouterr()
    td = read_taskdata(tmp_path / "iso" / "TASKDATA")
    assert td.boundary.hausdorff_distance(field) < 1e-9  # degrees, as written to 9 decimals


def test_map_boundary_without_isoxml_is_refused(tmp_path, capsys):
    assert main(["map", str(tmp_path / "run.sqlite"), "--boundary", "field.gpkg"]) == 2
    assert capsys.readouterr().err == ("subsoil map: error: --boundary is the TaskData's partfield outline: give it "
                                       "with --isoxml DIR\n")
