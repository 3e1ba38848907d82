"""Tine georeferencing: UTM zone, antenna-to-tine offset along the heading, GNSS gaps."""

import numpy as np
import pytest

from subsoil.compaction.georef import from_utm, place_tine, to_utm, track_heading_deg, utm_crs
from subsoil.runlog.gnss import GnssFixes


def _fixes(t, e, n, crs):
    lat, lon = from_utm(e, n, crs)
    k = len(t)
    nan = np.full(k, np.nan)
    return GnssFixes(np.asarray(t, float), lat, lon, np.full(k, 4), np.full(k, 0.8), nan, nan, nan, nan)


def test_heverlee_is_utm_31n():
    assert utm_crs(50.86, 4.68).to_epsg() == 32631
    e, n = to_utm(50.86, 4.68, utm_crs(50.86, 4.68))
    lat, lon = from_utm(e, n, utm_crs(50.86, 4.68))
    assert lat == pytest.approx(50.86, abs=1e-10) and lon == pytest.approx(4.68, abs=1e-10)


@pytest.mark.parametrize("heading, de, dn", [(90.0, 1, 0), (270.0, -1, 0), (0.0, 0, 1), (225.0, -0.7071, -0.7071)])
def test_tine_is_behind_antenna_along_heading(heading, de, dn):
    crs = utm_crs(50.86, 4.68)
    e0, n0 = to_utm(50.86, 4.68, crs)
    t = np.arange(0, 20, 0.1)
    v = 1.5  # m/s along the heading
    e = e0 + de * v * t
    n = n0 + dn * v * t
    p = place_tine(t[50:150], _fixes(t, e, n, crs), antenna_to_tine_m=2.5, max_gap_s=0.5, heading_window_s=1.0)
    np.testing.assert_allclose((p.heading_deg - heading + 180.0) % 360.0 - 180.0, 0.0, atol=1e-6)
    # tine = antenna - 2.5 m along the unit heading vector (positions to 1 mm)
    np.testing.assert_allclose(p.easting_m, e[50:150] - 2.5 * de, atol=1e-3)
    np.testing.assert_allclose(p.northing_m, n[50:150] - 2.5 * dn, atol=1e-3)
    assert p.n_gap == 0


def test_heading_wraps_through_north():
    t = np.arange(0, 4, 0.1)
    ang = np.radians(np.where(t < 2, 350.0, 10.0))
    e = np.cumsum(np.sin(ang)) * 0.15
    n = np.cumsum(np.cos(ang)) * 0.15
    h = track_heading_deg(t, e, n, 0.2)
    assert np.all((h > 340) | (h < 20))


def test_gnss_gap_drops_cycles_inside_it():
    crs = utm_crs(50.86, 4.68)
    e0, n0 = to_utm(50.86, 4.68, crs)
    t = np.r_[np.arange(0, 5, 0.1), np.arange(7, 12, 0.1)]  # a 2 s gap from 4.9 to 7.0
    fixes = _fixes(t, e0 + 1.5 * t, np.full(t.size, n0), crs)
    cyc = np.arange(0, 12, 0.1)
    p = place_tine(cyc, fixes, antenna_to_tine_m=0.0, max_gap_s=0.5, heading_window_s=1.0)
    dropped = np.setdiff1d(np.arange(cyc.size), p.index)
    assert np.all((cyc[dropped] > 4.9) & (cyc[dropped] < 7.0) | (cyc[dropped] > t[-1]))
    assert p.n_gap == dropped.size and p.n_gap >= 20
