"""The depth the processing uses: a running median over track distance, per track."""

import dataclasses

import numpy as np
import pytest

from subsoil.compaction.depth import (median_window_samples, running_median_depth, track_distance, track_ids)
from subsoil.compaction.model import load_draught_model
from subsoil.compaction.process import process_log
from subsoil.compaction.settings import load_mapping_settings
from subsoil.compaction.survey import realise_truth, records_as_log, simulate_records

from compaction_helpers import noiseless, small_settings, synthetic_lines

DS = 0.15  # m of track per sample at 1.5 m/s and 10 Hz


def _line(n, ds=DS):
    s = ds * np.arange(n)
    return s, np.zeros(n, int)


def _median(d, s, tid, length):
    dt = 0.1
    return running_median_depth(d, s, tid, length, median_window_samples(length, 0.5, dt))


def test_a_ramp_passes_exactly_and_short_jumps_vanish():
    # a depth ramp (the hitch moving) is its own running median, ends included (the window shrinks
    # symmetrically); one-sample jumps of the wheel over stalk remnants are removed whole on level
    # depth, and on a ramp replaced by a neighbour (off by at most the ramp over one sample)
    s, tid = _line(200)
    slope = 0.01
    ramp = 0.15 + slope * s
    np.testing.assert_allclose(_median(ramp, s, tid, 0.4), ramp, atol=1e-15)
    hit = np.arange(5, 195, 9)
    for base, tol in ((np.full(200, 0.15), 0.0), (ramp, slope * DS)):
        jumps = base.copy()
        jumps[hit] += 0.015
        assert np.max(np.abs(_median(jumps, s, tid, 0.4) - base)) <= tol + 1e-15


def test_an_event_as_long_as_half_the_window_stays():
    # what a median can and cannot remove: with 5 samples (0.6 m) a 2-sample event goes, a 3-sample one
    # (longer than half the window: a real depth change) stays at its centre
    s, tid = _line(60)
    d = np.full(60, 0.15)
    d[20:22] += 0.01
    d[40:43] += 0.01
    out = _median(d, s, tid, 0.6)
    assert np.all(out[15:30] == 0.15)
    assert out[41] == pytest.approx(0.16)


def test_window_is_track_distance_not_samples():
    # 0.15 m long jumps (a stalk remnant under the wheel) are one sample at 1.5 m/s and two at 0.75 m/s
    # (10 Hz): a 0.45 m window of track removes both; a window of 3 samples would keep the slow ones
    for speed in (1.5, 0.75):
        n = int(round(60 / speed))
        t = 0.1 * np.arange(n)
        tid = np.zeros(n, int)
        s = track_distance(t, np.full(n, speed), tid)
        assert s[-1] == pytest.approx(speed * t[-1])
        d = np.full(n, 0.15)
        d[(s % 1.05 >= 0.5) & (s % 1.05 < 0.65 - 1e-9) & (s > 1) & (s < s[-1] - 1)] += 0.012
        assert d.max() > 0.15
        out = running_median_depth(d, s, tid, 0.45, median_window_samples(0.45, 0.5, 0.1))
        np.testing.assert_array_equal(out, np.full(n, 0.15))


def test_tracks_are_not_bridged_and_nan_is_skipped():
    t = np.concatenate([0.1 * np.arange(50), 30.0 + 0.1 * np.arange(50)])  # a 25 s headland turn
    tid = track_ids(t, 0.5)
    assert tid[49] == 0 and tid[50] == 1
    s = track_distance(t, np.full(100, 1.5), tid)
    assert s[50] == 0.0 and s[49] == pytest.approx(49 * DS)
    d = np.where(tid == 0, 0.14, 0.17)
    d[10] = np.nan
    out = running_median_depth(d, s, tid, 0.4, median_window_samples(0.4, 0.5, 0.1))
    want = np.where(tid == 0, 0.14, 0.17)
    want[10] = np.nan  # a bad record stays bad (skipped and counted by the processing)
    np.testing.assert_array_equal(out, want)
    d[11] = 0.30  # NaN takes no part: the 3-sample window of sample 11 is (0.30, 0.14), median 0.22
    assert running_median_depth(d, s, tid, 0.4, 4)[11] == pytest.approx(0.22)
    lone = np.full(5, np.nan)
    assert np.all(np.isnan(running_median_depth(lone, DS * np.arange(5), np.zeros(5, int), 0.4, 3)))


def test_speed_from_gnss_when_not_logged():
    t = 0.1 * np.arange(100)
    tid = np.zeros(100, int)
    logged = track_distance(t, np.full(100, 1.2), tid)
    from_fixes = track_distance(t, np.full(100, np.nan), tid, fix_t_s=t[::5], fix_speed_m_s=np.full(20, 1.2))
    np.testing.assert_allclose(from_fixes[:96], logged[:96], rtol=1e-12)


def test_gnss_speed_from_the_fixes_positions_when_rmc_has_none():
    # a CSV log's fixes carry no RMC speed: 1.2 m/s north-east at 5 Hz, from the positions alone
    from subsoil.compaction.depth import fix_speed_m_s
    from subsoil.compaction.georef import from_utm, to_utm, utm_crs
    from subsoil.runlog.gnss import GnssFixes

    crs = utm_crs(50.86, 4.68)
    e0, n0 = to_utm(50.86, 4.68, crs)
    t = 0.2 * np.arange(50)
    step = 1.2 * t / np.sqrt(2)
    lat, lon = from_utm(e0 + step, n0 + step, crs)
    nan = np.full(t.size, np.nan)
    fixes = GnssFixes(t, lat, lon, np.full(t.size, 4), nan, nan, nan, nan.copy(), nan)
    np.testing.assert_allclose(fix_speed_m_s(fixes, crs), 1.2, rtol=1e-6)
    rmc = GnssFixes(t, lat, lon, np.full(t.size, 4), nan, nan, nan, np.full(t.size, 1.5), nan)
    assert np.all(fix_speed_m_s(rmc) == 1.5)  # RMC's own speed is used where given


def test_a_parked_tractor_does_not_widen_the_window():
    # 0.4 m of track at the slowest mapped speed (0.5 m/s) at 10 Hz: at most 4 samples either side
    assert median_window_samples(0.4, 0.5, 0.1) == 4
    assert median_window_samples(0.0, 0.5, 0.1) == 0


def test_a_log_whose_wheel_jumped_over_stalks_maps_as_if_it_had_not():
    # noiseless survey log, the wheel 6 mm too deep (sinkage) and jumping 15 mm deeper for one sample
    # at about one stalk a metre: with the running median the spade checks find the 6 mm and the map
    # samples are those of the clean log; without it the jumps reach the bulk density
    s = noiseless(small_settings())
    truth = realise_truth(s, rng=np.random.default_rng(5))
    clean = synthetic_lines(s.survey, amplitude_m=0.0, sensor_error=0.006)
    jumps = np.zeros_like(clean.depth_true_m)
    jumps[:, 3::7] = 0.015
    stalky = dataclasses.replace(clean, depth_measured_m=clean.depth_measured_m + jumps)
    p = dataclasses.replace(load_mapping_settings().processing, trim_sd=10.0,
                            depth_gradient=s.soil.bulk_density_depth_gradient)
    model = load_draught_model()

    def samples(lines, proc):
        rec = simulate_records(s, truth, lines, rng=np.random.default_rng(6), controller_json=None)
        return process_log(records_as_log(rec), model, proc)

    ref = samples(clean, p)
    got = samples(stalky, p)
    assert got.depth_offset_m == pytest.approx(0.006, abs=1e-12)
    np.testing.assert_allclose(got.points["bulk_density_ref"], ref.points["bulk_density_ref"], atol=1e-12)
    raw = samples(stalky, dataclasses.replace(p, depth_median_length=0.0))
    # 15 mm deeper at 15 cm: d^2 term 0.0111 kN/cm^2 * (16.5^2 - 15^2) / 5 kN per Mg m^-3, less the
    # 0.5 Mg m^-3/m gradient correction: about 0.09 Mg m^-3 too dense at every jump
    assert np.max(np.abs(raw.points["bulk_density_ref"] - ref.points["bulk_density_ref"])) > 0.05
