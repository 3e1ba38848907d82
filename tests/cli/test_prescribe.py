"""``subsoil prescribe`` and ``subsoil run --prescription``: a map to zones and the zones followed on the
twin; bad inputs are one line and exit 2 (threshold outside the map, no variance for a probability, a
prescription in another CRS than the run's)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "prescription"))
from prescription_helpers import origin_utm, write_map  # noqa: E402

from subsoil.cli import main  # noqa: E402
from subsoil.machine import load_machine  # noqa: E402
from subsoil.prescription.follow import load_follower  # noqa: E402
from subsoil.runlog import RunLogReader  # noqa: E402
from subsoil.runlog.gnss import parse_nmea, place_cycles, utm_crs  # noqa: E402

BAND = (10.0, 20.0)  # m north of the sim's origin: a compacted band across the pass


def band_map(ny=40, nx=10):
    """A map over the sim's pass (north from its origin): 1.45 Mg m^-3, 1.65 in BAND, small variance."""
    v = np.full((ny, nx), 1.45)
    north = ny - 0.5 - np.arange(ny)  # cell centres, m north of the origin (row 0 at the north edge)
    v[(north > BAND[0]) & (north < BAND[1])] = 1.65
    return v, np.full(v.shape, 0.01**2)


@pytest.fixture(scope="module")
def rx(tmp_path_factory):
    d = tmp_path_factory.mktemp("rx")
    v, var = band_map()
    e, _ = origin_utm()
    tif = write_map(d / "bulk_density.tif", v, var, x0=e - 5.0)
    return tif, d / "rx"


def test_prescribe_writes_the_zones(capsys, rx):
    tif, out = rx
    assert main(["prescribe", str(tif), "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["crs"] == "EPSG:32631" and s["threshold_mg_m3"] == 1.55 and s["probability_level"] == 0.8
    assert "USDA-NRCS (2008)" in s["criterion"] and s["texture"] == "silt_loams_silty_clay_loams"
    assert s["compacted_cells"] == s["loosened_cells"] == 100  # 10 rows of 10 cells, nothing smoothed away
    assert [(z["depth_m"], z["loosen"]) for z in s["zones"]] == [(0.08, False), (0.25, True)]
    assert {Path(p).name for p in s["outputs"].values()} == {"prescription.gpkg", "prescription.shp", "TASKDATA.XML",
                                                              "prescription.json"}


def _prescription(capsys, rx) -> Path:
    tif, out = rx
    if not out.exists():
        assert main(["prescribe", str(tif), "--out", str(out)]) == 0
        capsys.readouterr()  # the prescription's summary, not the run's
    return out


def _run(capsys, rx, log: Path, seconds: float = 20.0) -> dict:
    assert main(["run", "--backend", "sim", "--fast", "--controller", "pidf", "--duration", f"{seconds:g}",
                 "--speed", "1.5", "--seed", "5", "--prescription", str(_prescription(capsys, rx)), "--log", str(log),
                 "--json"]) == 0
    return json.loads(capsys.readouterr().out)["prescription"]


def test_run_follows_the_prescription_on_the_twin(capsys, rx, tmp_path):
    log = tmp_path / "run.sqlite"
    s = _run(capsys, rx, log)
    assert s["zones"] == 2 and s["depths_m"] == [0.08, 0.25] and s["fixes"] > 150
    assert s["feedforward"] is True and s["ramp_accel_m_s2"] == 0.4  # a PIDF takes the hitch's inverse
    with RunLogReader(log) as r:
        cyc = r.cycles(["t_s", "setpoint_depth_m", "depth_measured_m", "command_v", "term_p_v", "term_i_v",
                        "term_d_v", "term_ff_v"])
        placed = place_cycles(cyc["t_s"], parse_nmea(r.nmea()))
    north = placed["northing_m"] - origin_utm()[1]
    sp = cyc["setpoint_depth_m"][placed["index"]]
    inside = (north > BAND[0] + 0.2) & (north < BAND[1] - 0.2)  # GNSS noise 2 cm, a cycle's travel 5 cm
    assert inside.sum() > 150 and np.all(sp[inside] == pytest.approx(0.25))
    ramp = (0.25 - 0.08) * 1.5 / 0.075  # m: the set point's ramp at half the hitch's 0.15 m/s
    # and the shaped ramp's bend into it: the window's travel (the preset's acceleration limit)
    follower = load_follower(_prescription(capsys, rx), machine=load_machine(), setpoint_m=0.15, rate_hz=30.0,
                             settle_s=0.0, fixes_at_tine=True)
    bend = 1.5 * (follower.window - 1) / 30.0
    assert 0 < bend < ramp
    assert np.all(sp[north < BAND[0] - ramp - bend - 0.3] == pytest.approx(0.08))
    assert np.all(np.abs(np.diff(cyc["setpoint_depth_m"])) <= 0.075 / 30 + 1e-12)
    # the tine follows: its measured depth within 2 cm of the set point over the zone's steady part
    steady = (north > BAND[0] + 1.5) & (north < BAND[1] - 0.2)
    assert np.all(np.abs(cyc["depth_measured_m"][placed["index"]][steady] - 0.25) < 0.02)
    # the command is its terms, the set point's feed-forward among them, wherever it is within the limits
    total = 5.0 + cyc["term_p_v"] + cyc["term_i_v"] + cyc["term_d_v"] + cyc["term_ff_v"]
    within = (total > 0.0) & (total < 10.0)
    assert within.mean() > 0.5
    np.testing.assert_allclose(cyc["command_v"][within], total[within], atol=1e-9)
    # the feed-forward holds the depth change from the first set point: 0.17 m / k_h in the zone
    ff = cyc["term_ff_v"][placed["index"]]
    assert np.all(ff[inside] == pytest.approx(-0.17 / load_machine().hitch.height_per_volt))


def _ramp_lag(log: Path) -> float:
    """Mean of the true depth behind the set point along its motion [m], over the cycles it ramps."""
    with RunLogReader(log) as r:
        c = r.cycles(["setpoint_depth_m", "depth_true_m"])
    rate = np.gradient(c["setpoint_depth_m"])
    moving = np.abs(rate) > 1e-9
    assert moving.sum() > 100  # the ramps down into the zone and up out of it
    return float(np.mean(((c["setpoint_depth_m"] - c["depth_true_m"]) * np.sign(rate))[moving]))


def test_the_feed_forward_takes_the_lag_off_the_ramps(capsys, rx, tmp_path, monkeypatch):
    assert _run(capsys, rx, tmp_path / "ff.sqlite")["feedforward"] is True
    with_ff = _ramp_lag(tmp_path / "ff.sqlite")
    import subsoil.commands.run as run_command

    monkeypatch.setattr(run_command, "_feedforward", lambda *a: None)  # the same run, the PIDF alone
    assert _run(capsys, rx, tmp_path / "no-ff.sqlite")["feedforward"] is False
    without = _ramp_lag(tmp_path / "no-ff.sqlite")
    # the PIDF alone lags a ramp at 0.075 m/s by about rate / (ki k_h) = 11 mm (a type-1 loop)
    assert 0.006 < without < 0.016
    assert abs(with_ff) < 0.25 * without


def _err(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    return lines[-1]


def test_threshold_outside_the_map_is_one_line_exit_2(capsys, rx, tmp_path):
    tif, _ = rx
    assert main(["prescribe", str(tif), "--out", str(tmp_path / "o"), "--threshold", "1.9"]) == 2
    assert _err(capsys) == ("subsoil prescribe: error: threshold 1.9 Mg m^-3 (given) is outside the map's range "
                            "1.450-1.650 Mg m^-3: no cell would be compacted; give another --threshold or --texture")
    assert main(["prescribe", str(tif), "--out", str(tmp_path / "o"), "--texture", "clays"]) == 2
    assert "threshold 1.39 Mg m^-3 (USDA-NRCS (2008) root growth 'affect' density of clays)" in _err(capsys)
    assert not (tmp_path / "o").exists()


def test_a_map_without_variance_and_a_probability_is_one_line_exit_2(capsys, tmp_path):
    v, _ = band_map()
    tif = write_map(tmp_path / "idw.tif", v, None)  # an IDW map: the variance band is all NaN
    assert main(["prescribe", str(tif), "--out", str(tmp_path / "o")]) == 2
    assert _err(capsys) == (f"subsoil prescribe: error: {tif}: the map has no kriging variance (band 2), so no "
                            "probability of exceeding the threshold; give --probability none to prescribe on the "
                            "map's values alone")
    assert main(["prescribe", str(tif), "--out", str(tmp_path / "o"), "--probability", "none"]) == 0


@pytest.mark.parametrize("argv, message", [
    (["--probability", "1.5"], "--probability must be between 0 and 1 (exclusive), got 1.5"),
    (["--probability", "high"], "--probability must be a number 0-1 or none, got 'high'"),
    (["--map-depth", "0.15", "0.25"], "--map-depth gives 2 depths for 1 maps"),
    (["--speed", "0"], "--speed must be > 0 m/s, got 0"),
    (["--texture", "peat"], "--texture 'peat': must be one of sands_loamy_sands, sandy_loams_loams, "
                            "sandy_clay_loams_loams_clay_loams, silts_silt_loams, silt_loams_silty_clay_loams, "
                            "sandy_clays_silty_clays_clay_loams, clays"),
])
def test_bad_options_are_one_line_exit_2(capsys, rx, tmp_path, argv, message):
    tif, _ = rx
    assert main(["prescribe", str(tif), "--out", str(tmp_path / "o"), *argv]) == 2
    assert _err(capsys) == f"subsoil prescribe: error: {message}"


def test_a_missing_map_is_one_line_exit_2(capsys, tmp_path):
    assert main(["prescribe", str(tmp_path / "none.tif"), "--out", str(tmp_path / "o")]) == 2
    assert _err(capsys).endswith("none.tif: no such map (a GeoTIFF of 'subsoil map', or its products folder)")


def test_a_prescription_in_another_crs_than_the_run_is_one_line_exit_2(capsys, tmp_path):
    crs = utm_crs(50.86, 7.5)  # the next UTM zone east
    v, var = band_map()
    tif = write_map(tmp_path / "far.tif", v, var, crs=crs)
    assert main(["prescribe", str(tif), "--out", str(tmp_path / "far")]) == 0
    capsys.readouterr()
    assert main(["run", "--backend", "sim", "--fast", "--controller", "pidf", "--duration", "2", "--log", "none",
                 "--prescription", str(tmp_path / "far")]) == 2
    assert _err(capsys) == (f"subsoil run: error: {tmp_path / 'far' / 'prescription.gpkg'}: the prescription is in "
                            "EPSG:32632, the run's positions in EPSG:32631; make the prescription from a map of this "
                            "field")


def test_run_prescription_without_a_controller_is_one_line_exit_2(capsys, rx, tmp_path):
    tif, out = rx
    if not out.exists():
        assert main(["prescribe", str(tif), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["run", "--backend", "sim", "--fast", "--duration", "2", "--log", "none", "--prescription",
                 str(out)]) == 2
    assert _err(capsys) == ("subsoil run: error: --prescription needs a depth controller (--controller TYPE|FILE): "
                            "'none' holds the hitch where it is")
