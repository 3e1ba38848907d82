"""Moving the wheel's reading back to the tine with a frame IMU (compaction/align.py), against closed forms."""

import numpy as np
import pytest

from subsoil.compaction.align import heave_without_drift, tine_depth

LEAD = 0.5   # m
SPEED = 1.0  # m/s: at 10 Hz the wheel is exactly 5 samples ahead


def ground(x):
    return 0.02 * np.sin(2 * np.pi * x / 7.0) + 0.01 * np.sin(2 * np.pi * x / 1.3)


def _line(n=200, dt=0.1, x0=3.0):
    t = np.arange(n) * dt
    x = x0 + SPEED * t
    tine_height = 0.01 * np.sin(2 * np.pi * 0.7 * t) - 0.15
    pitch = 0.004 * np.sin(2 * np.pi * 1.1 * t + 0.3)
    # the wheel, LEAD ahead on the pitching frame, reads the ground there against the frame's height
    wheel = ground(x + LEAD) - tine_height - LEAD * pitch
    return t, x, tine_height, pitch, wheel


def test_the_tine_depth_is_recovered_exactly_once_the_wheel_has_been_there():
    t, x, y, pitch, wheel = _line()
    heave = y - y[0] + 0.37  # any zero
    got = tine_depth(wheel, pitch, heave, x - x[0], np.zeros(t.size, int), LEAD)
    k = int(round(LEAD / SPEED / 0.1))
    assert np.isnan(got[:k]).all()  # the wheel had not yet been over the tine's first half metre
    np.testing.assert_allclose(got[k:], ground(x[k:]) - y[k:], atol=1e-12)
    # the wheel's own reading is off by the slope over the lead and the pitch: what this removes
    assert np.abs(wheel[k:] - (ground(x[k:]) - y[k:])).max() > 0.01


def test_a_pitch_misalignment_is_a_constant_offset_and_heave_drift_a_small_one():
    t, x, y, pitch, wheel = _line()
    truth = ground(x) - y
    bias, drift = 0.0017, 0.003  # rad, m/s
    got = tine_depth(wheel, pitch + bias, y + drift * t, x - x[0], np.zeros(t.size, int), LEAD)
    k = 5
    # L bias from the pitch, -drift * L / v from the heave difference over the lead's travel time
    np.testing.assert_allclose(got[k:] - truth[k:], LEAD * bias - drift * LEAD / SPEED, atol=1e-12)


def test_tracks_are_not_joined_and_nan_stays_out():
    t, x, y, pitch, wheel = _line(n=100)
    tid = (t >= 5.0).astype(int)
    dist = np.where(tid == 0, x - x[0], x - x[50])  # each track's distance from its own start
    wheel = wheel.copy()
    wheel[70] = np.nan
    got = tine_depth(wheel, pitch, y, dist, tid, LEAD)
    assert np.isnan(got[:5]).all() and np.isnan(got[50:55]).all()  # a fresh half metre on each track
    ok = np.isfinite(got)
    assert ok.sum() == 100 - 10 - 1  # only the sample that needed the NaN reading is lost
    assert np.isnan(got[75])  # 70 + 5: its reading was the NaN one; no neighbour fills it in
    assert np.isfinite(got[70])  # the bad record's own tine depth was read at 65
    np.testing.assert_allclose(got[ok], (ground(x) - y)[ok], atol=1e-12)


def test_a_lead_must_be_positive():
    with pytest.raises(ValueError, match="wheel lead must be > 0 m, got 0"):
        tine_depth([0.1, 0.1], [0, 0], [0, 0], [0, 1], [0, 0], 0.0)


def _track_data(rate, noise=0.0, slope_rate=0.0, seed=0):
    # 60 s of one track: IMU heave at 30 Hz = the frame's motion + the field's rise + a drift; GGA at 10 Hz
    # = the same motion and rise (the antenna rides the same tractor) + RTK noise
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 60.0, 1 / 30)
    ft = np.arange(0.0, 60.0, 0.1)
    def motion(tt):
        return 0.01 * np.sin(2 * np.pi * 0.9 * tt) + slope_rate * tt
    heave = motion(t) + rate * t
    alt = 60.0 + motion(ft) + noise * rng.standard_normal(ft.size)
    return t, heave, ft, alt, motion(t)


def test_heave_drift_is_taken_out_against_the_altitude():
    t, heave, ft, alt, motion = _track_data(rate=0.004)
    out, n = heave_without_drift(heave, t, np.zeros(t.size), ft, alt)
    assert n == 1
    # without altitude noise exact but for the altitude's straight-line interpolation between fixes
    np.testing.assert_allclose(out - motion, 0.0, atol=2e-5)


def test_a_field_slope_is_kept_and_rtk_noise_averages_out():
    # a 2 % slope at 1.5 m/s raises both by 0.03 m/s: that is terrain, not drift, and must stay (the
    # alignment's L pitch term pairs with it); 3 cm altitude noise leaves a rate error of ~ 0.03 /
    # (60 s sqrt(600 / 12)) = 7e-5 m/s
    t, heave, ft, alt, motion = _track_data(rate=0.003, noise=0.03, slope_rate=0.03, seed=4)
    out, _ = heave_without_drift(heave, t, np.zeros(t.size), ft, alt)
    residual_rate = np.polyfit(t, out - motion, 1)[0]
    assert abs(residual_rate) < 3 * 7e-5


@pytest.mark.parametrize("spoil", ["constant", "nan", "few"])
def test_without_a_usable_altitude_the_heave_is_left_as_is(spoil):
    t, heave, ft, alt, _ = _track_data(rate=0.004)
    if spoil == "constant":
        alt = np.zeros_like(alt)  # a logger that writes 0.0 for every fix
    elif spoil == "nan":
        alt = np.full_like(alt, np.nan)
    else:
        ft, alt = ft[:9], alt[:9]
    out, n = heave_without_drift(heave, t, np.zeros(t.size), ft, alt)
    assert n == 0 and np.array_equal(out, heave)


def test_each_track_gets_its_own_drift():
    t, heave, ft, alt, motion = _track_data(rate=0.004)
    t2, heave2, ft2, alt2, motion2 = _track_data(rate=-0.002)
    t2, ft2 = t2 + 100.0, ft2 + 100.0
    tid = np.r_[np.zeros(t.size), np.ones(t2.size)]
    out, n = heave_without_drift(np.r_[heave, heave2 + 0.05], np.r_[t, t2], tid, np.r_[ft, ft2], np.r_[alt, alt2])
    assert n == 2
    np.testing.assert_allclose(out[: t.size] - motion, 0.0, atol=2e-5)
    np.testing.assert_allclose(out[t.size:] - motion2, 0.05, atol=2e-5)  # its zero is its own


def test_float_fixes_short_altitude_jumps_and_lifts_do_not_carry_the_fit():
    # true drift 3 mm/s; the fit must not be carried by (i) 15 s of float fixes 3 m off (quality 5,
    # left out), (ii) 2 s of RTK-fixed altitude 0.3 m off (the Huber loss), (iii) the implement lifted
    # 0.35 m in the last 10 s of the track (those cycles are not in work and are left out)
    t, heave, ft, alt, motion = _track_data(rate=0.003, noise=0.03, seed=2)
    quality = np.full(ft.size, 4)
    alt = alt.copy()
    quality[(ft > 10) & (ft < 25)] = 5
    alt[(ft > 10) & (ft < 25)] += 3.0
    alt[(ft > 40) & (ft < 42)] += 0.3
    lift = np.clip((t - 50.0) / 2.0, 0.0, 1.0) * 0.35
    in_work = t < 50.0
    out, n = heave_without_drift(heave + lift, t, np.zeros(t.size), ft, alt, fix_quality=quality, use=in_work)
    assert n == 1
    left = np.polyfit(t[in_work], (out - lift - motion)[in_work], 1)[0]
    assert abs(left) < 6e-4, left  # a fifth of the drift (0.6-4e-4 over seeds); plain least squares on all of it is far off
    naive, _ = heave_without_drift(heave + lift, t, np.zeros(t.size), ft, alt)
    assert abs(np.polyfit(t, naive - lift - motion, 1)[0]) > 10 * abs(left)


def test_a_track_shorter_than_the_minimum_keeps_its_heave():
    t, heave, ft, alt, _ = _track_data(rate=0.003, noise=0.03)
    short = t < 15.0
    out, n = heave_without_drift(heave[short], t[short], np.zeros(short.sum()), ft, alt, min_duration_s=20.0)
    assert n == 0 and np.array_equal(out, heave[short])
