"""NMEA GGA/RMC: written with valid checksums, parsed back exactly, bad lines counted not raised."""

import datetime as dt

import numpy as np
import pynmea2
import pytest

from subsoil.compaction.nmea import format_gga, format_rmc
from subsoil.runlog.gnss import parse_nmea

WHEN = dt.datetime(2004, 5, 4, 10, 0, 1, 230000, tzinfo=dt.timezone.utc)


def test_sentences_have_valid_checksums_and_fields():
    gga = format_gga(WHEN, 50.86123456, 4.68765432, quality=4, hdop=0.8, satellites=14)
    rmc = format_rmc(WHEN, 50.86123456, 4.68765432, speed_m_s=1.5, course_deg=270.0)
    g = pynmea2.parse(gga, check=True)  # raises on a bad checksum
    r = pynmea2.parse(rmc, check=True)
    assert gga.startswith("$GNGGA,100001.23,") and rmc.startswith("$GNRMC,100001.23,A,")
    # 1e-7 minute resolution = 1.7e-9 degree
    assert g.latitude == pytest.approx(50.86123456, abs=2e-9) and g.longitude == pytest.approx(4.68765432, abs=2e-9)
    assert int(g.gps_qual) == 4 and float(g.horizontal_dil) == 0.8
    assert float(r.spd_over_grnd) == pytest.approx(1.5 * 3600 / 1852, abs=1e-3)
    assert r.datestamp == dt.date(2004, 5, 4)


def test_southern_western_hemisphere():
    g = pynmea2.parse(format_gga(WHEN, -33.9, -70.65), check=True)
    assert g.latitude == pytest.approx(-33.9, abs=1e-9) and g.longitude == pytest.approx(-70.65, abs=1e-9)


def test_parse_joins_rmc_and_counts_bad_lines():
    good = [(0.0, format_gga(WHEN, 50.86, 4.68)), (0.0, format_rmc(WHEN, 50.86, 4.68, speed_m_s=2.0, course_deg=90))]
    later = WHEN + dt.timedelta(seconds=0.1)
    bad_sum = format_gga(later, 50.86, 4.68)[:-2] + "00"
    rows = good + [
        (0.1, bad_sum),                                   # checksum wrong
        (0.1, "$GNGGA,100001.33,5051.6,N,00440.8,E"),     # no checksum
        (0.2, "not nmea at all"),
        (0.3, format_gga(later, 50.86, 4.68, quality=0)),  # no fix
        (0.4, "$GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1*39"),  # other type
    ]
    f = parse_nmea(rows)
    assert len(f) == 1
    assert f.speed_m_s[0] == pytest.approx(2.0, abs=1e-3) and f.course_deg[0] == 90.0
    assert (f.counts.gga, f.counts.rmc, f.counts.malformed, f.counts.no_fix, f.counts.other) == (1, 1, 3, 1, 1)


def test_parse_orders_by_time():
    rows = [(t, format_gga(WHEN + dt.timedelta(seconds=t), 50.86 + t * 1e-5, 4.68)) for t in (0.2, 0.0, 0.1)]
    f = parse_nmea(rows)
    np.testing.assert_array_equal(f.t_s, [0.0, 0.1, 0.2])
    assert np.all(np.diff(f.lat_deg) > 0)


def test_rmc_only_log_falls_back_to_rmc_positions():
    rows = [(0.1 * k, format_rmc(WHEN + dt.timedelta(seconds=0.1 * k), 50.86 + k * 1e-6, 4.68, speed_m_s=1.5,
                                 course_deg=0.0)) for k in range(5)]
    f = parse_nmea(rows)
    assert len(f) == 5 and np.all(f.quality == -1) and np.all(np.isnan(f.hdop))
    np.testing.assert_allclose(f.lat_deg, 50.86 + np.arange(5) * 1e-6, atol=2e-9)
    np.testing.assert_allclose(f.speed_m_s, 1.5, atol=1e-3)
