"""The set point by position: ramped at the ramp rate, at a deeper zone's depth from its edge, up only
after its end; positions from GGA and RMC carried forward between fixes; another CRS refused."""

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np
import pytest
from shapely.geometry import box

from prescription_helpers import origin_utm
from subsoil.compaction.georef import from_utm
from subsoil.compaction.nmea import format_gga, format_rmc
from subsoil.errors import DataError
from subsoil.prescription.follow import SetpointFollower, check_crs
from subsoil.prescription.outputs import ZoneSet
from subsoil.runlog.gnss import utm_crs

CRS = utm_crs(50.86, 4.68)
E0, N0 = origin_utm()
IDLE, DEEP = 0.08, 0.25
RATE, SPEED, HZ, GNSS_HZ = 0.075, 1.5, 30.0, 10.0
ZONE = (E0 + 20.0, E0 + 30.0)  # the deep zone's west and east edge along an eastward pass


@dataclass
class Frame:
    t_s: float
    speed_m_s: float
    nmea: tuple


def zones():
    return ZoneSet(((box(E0 - 10, N0 - 10, E0 + 60, N0 + 10), IDLE), (box(ZONE[0], N0 - 10, ZONE[1], N0 + 10), DEEP)),
                   CRS, "test")


def drive(follower, seconds=30.0, heading=90.0):
    """Frames of a pass east from the origin at SPEED, fixes of the tine at GNSS_HZ; (x of the tine, set point)."""
    start = dt.datetime(2026, 5, 1, 10, tzinfo=dt.timezone.utc)
    xs, sps = [], []
    every = int(HZ / GNSS_HZ)
    for k in range(int(seconds * HZ)):
        t = k / HZ
        x = E0 + SPEED * t
        nmea = ()
        if k % every == 0:
            lat, lon = from_utm(np.array([x]), np.array([N0]), CRS)
            when = start + dt.timedelta(seconds=t)
            nmea = (format_gga(when, float(lat[0]), float(lon[0])),
                    format_rmc(when, float(lat[0]), float(lon[0]), speed_m_s=SPEED, course_deg=heading))
        xs.append(x)
        sps.append(follower(Frame(t, SPEED, nmea)).depth_m)
    return np.array(xs), np.array(sps)


def follower(**kw):
    kw = {"ramp_rate_m_s": RATE, "setpoint_m": 0.15, "antenna_to_tine_m": 0.0, "rate_hz": HZ, "settle_s": 0.0, **kw}
    return SetpointFollower(zones(), **kw)


def test_the_set_point_is_at_depth_over_the_whole_zone_and_ramps_at_the_rate():
    x, sp = drive(follower())
    assert sp[0] == IDLE  # the tine goes in at the prescribed depth, no ramp from the run's set point
    assert np.all(np.abs(np.diff(sp)) <= RATE / HZ + 1e-12)  # never faster than the ramp
    # at depth from the zone's west edge to its east edge (to the 9 mm the fix's 2 mm rounding leaves)
    in_zone = (x >= ZONE[0]) & (x <= ZONE[1])
    assert sp[in_zone].min() == pytest.approx(DEEP, abs=1e-9)
    # the ramp down starts one ramp length before the edge: (0.25 - 0.08) m / 0.05 m per m = 3.4 m
    ramp = (DEEP - IDLE) * SPEED / RATE
    first_down = x[np.argmax(sp > IDLE + 1e-9)]
    assert first_down == pytest.approx(ZONE[0] - ramp, abs=2 * SPEED / HZ)
    # and up only after the east edge, back at idle one ramp length later
    last_deep = x[np.flatnonzero(sp >= DEEP - 1e-9)[-1]]
    assert last_deep == pytest.approx(ZONE[1], abs=2 * SPEED / HZ)
    back = x[np.flatnonzero(sp > IDLE + 1e-9)[-1]]
    assert back == pytest.approx(ZONE[1] + ramp, abs=2 * SPEED / HZ)


def test_the_antenna_ahead_of_the_tine_delays_the_zone_by_its_distance():
    x, sp = drive(follower(antenna_to_tine_m=2.5))  # the fixes are the tine's: placed 2.5 m back
    x0, sp0 = drive(follower())
    shift = x[np.argmax(sp > IDLE + 1e-9)] - x0[np.argmax(sp0 > IDLE + 1e-9)]
    assert shift == pytest.approx(2.5, abs=2 * SPEED / HZ)


def test_before_the_first_fix_the_run_set_point_holds():
    f = follower(setpoint_m=0.17)
    assert f(Frame(0.0, SPEED, ())).depth_m == 0.17 and f.fixes == 0


def test_depth_at_takes_the_deepest_zone_and_off_zones_the_shallowest():
    f = follower()
    d = f.depth_at(np.array([E0 + 5, E0 + 25, E0 + 500]), np.array([N0, N0, N0]))
    assert np.array_equal(d, [IDLE, DEEP, IDLE])


def test_tracking_figures_from_the_cycles():
    f = follower()

    @dataclass
    class Rec:
        t_s: float
        mode: str
        depth_m: float
        setpoint_m: float
        frame: object

    for k in range(100):
        f.record(Rec(k / 30, "auto", 0.25 + (0.01 if k % 2 else -0.01), 0.25, Frame(0, 0, ())))
    rep = f.report()["error_measured"]
    assert rep["all"]["range_m"] == pytest.approx(0.02) and rep["all"]["mean_m"] == pytest.approx(0.0)
    assert rep["steady"]["cycles"] == 99  # the first cycle's set point had no predecessor
    assert f.report()["error_true"]["all"] is None  # frames without a true depth


def test_a_prescription_in_another_crs_is_refused_at_the_first_fix():
    z = zones()
    other = ZoneSet(z.zones, utm_crs(50.86, 7.5), "rx.gpkg")
    with pytest.raises(DataError, match=r"^rx.gpkg: the prescription is in EPSG:32632, the run's positions in "
                                        r"EPSG:32631; make the prescription from a map of this field$"):
        drive(SetpointFollower(other, ramp_rate_m_s=RATE, setpoint_m=0.15, antenna_to_tine_m=0.0, rate_hz=HZ,
                               settle_s=0.0), seconds=1.0)
    check_crs(z, CRS)  # the same CRS passes
    assert math.isclose(RATE, 0.075)


ACCEL = 0.4  # m/s^2


def test_the_shaped_ramp_never_accelerates_past_its_limit_and_is_at_depth_from_the_zones_edge():
    f = follower(ramp_accel_m_s2=ACCEL)
    x, sp = drive(f)
    rate, accel = np.diff(sp) * HZ, np.diff(sp, 2) * HZ**2
    assert np.max(np.abs(rate)) <= RATE + 1e-9 and np.max(np.abs(accel)) <= ACCEL + 1e-9
    assert np.max(np.abs(accel)) > 0.4 * ACCEL  # it does bend (a linear ramp's corner is 0.075 * 30 = 2.25 m/s^2)
    in_zone = (x >= ZONE[0]) & (x <= ZONE[1])
    assert np.all(sp[in_zone] == DEEP)  # at depth over the whole zone, exactly: the zone's number
    # the bend into the ramp starts the window's travel before the linear ramp would
    bend = SPEED * (f.window - 1) / HZ
    assert f.window == math.ceil(2 * RATE / (ACCEL / HZ))
    first_down = x[np.argmax(sp > IDLE + 1e-9)]
    assert first_down == pytest.approx(ZONE[0] - (DEEP - IDLE) * SPEED / RATE - bend, abs=2 * SPEED / HZ)
    last_deep = x[np.flatnonzero(sp == DEEP)[-1]]
    assert last_deep == pytest.approx(ZONE[1], abs=2 * SPEED / HZ)  # up only after the zone's end


def test_the_motion_is_the_set_points_own_rate_and_acceleration():
    f = follower(ramp_accel_m_s2=ACCEL)
    start = dt.datetime(2026, 5, 1, 10, tzinfo=dt.timezone.utc)
    motions = []
    for k in range(int(20 * HZ)):
        t = k / HZ
        nmea = ()
        if k % int(HZ / GNSS_HZ) == 0:
            lat, lon = from_utm(np.array([E0 + SPEED * t]), np.array([N0]), CRS)
            when = start + dt.timedelta(seconds=t)
            nmea = (format_gga(when, float(lat[0]), float(lon[0])),
                    format_rmc(when, float(lat[0]), float(lon[0]), speed_m_s=SPEED, course_deg=90.0))
        motions.append(f(Frame(t, SPEED, nmea)))
    d = np.array([m.depth_m for m in motions])
    r = np.array([m.rate_m_s for m in motions])
    a = np.array([m.accel_m_s2 for m in motions])
    np.testing.assert_allclose(r[1:], np.diff(d) * HZ, atol=1e-12)
    np.testing.assert_allclose(a[2:], np.diff(d, 2) * HZ**2, atol=1e-9)
    assert r.max() == pytest.approx(RATE) and r[0] == 0.0 and a[0] == 0.0


def test_a_zone_shorter_than_the_window_still_keeps_the_acceleration_limit():
    short = ZoneSet(((box(E0 - 10, N0 - 10, E0 + 60, N0 + 10), IDLE), (box(E0 + 20, N0 - 10, E0 + 20.3, N0 + 10), DEEP)),
                    CRS, "test")
    f = SetpointFollower(short, ramp_rate_m_s=RATE, setpoint_m=0.15, antenna_to_tine_m=0.0, rate_hz=HZ, settle_s=0.0,
                         ramp_accel_m_s2=ACCEL)
    x, sp = drive(f)
    assert np.max(np.abs(np.diff(sp, 2))) * HZ**2 <= ACCEL + 1e-9
    # a reversal at the top: down, then up at once (1 cm in from the ends: the fixes' rounding)
    assert np.all(sp[(x >= E0 + 20.01) & (x <= E0 + 20.29)] == DEEP)


def test_a_non_positive_acceleration_limit_is_refused():
    with pytest.raises(DataError, match=r"^the set point's acceleration limit must be > 0 m/s\^2, got 0$"):
        follower(ramp_accel_m_s2=0)
