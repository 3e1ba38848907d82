"""The tine's depth from a wheel that runs ahead of it, with a frame IMU (an addition to the paper's machine).

The pendulum wheel runs ``L`` = ``ahead_of_tine`` in front of the tine on the same rigid frame. At a
time ``t'`` it reads, with ``s`` the ground and ``y`` the tine's height (the wheel's pivot is ``L pitch``
higher than the frame above the tine)::

    d_w(t') = s(x + L) - y(t') - L pitch(t')            (x: the tine's place at t')

so the ground under the wheel is ``s = d_w + y + L pitch``. When the tine reaches that place, at ``t``
with track distance ``D(t) = D(t') + L``, its depth is::

    d(t) = s - y(t) = d_w(t') + L pitch(t') + (heave(t') - heave(t))

where the IMU gives the pitch and the frame's heave (vertical displacement, any zero: only a
difference over the ``L / v`` seconds between the two instants enters). A heave drift rate ``r`` is
then an offset ``r L / v`` on every sample of a line (1 mm at 0.003 m/s over 0.5 m at 1.5 m/s, 3 mm
at 0.5 m/s), and a constant pitch error (mounting) an offset ``L b``: the spade-check sinkage
correction takes out their mean with the wheel's sinkage, not their spread from line to line, and a
log without checks keeps them (``subsoil map`` warns). The first ``L`` of each track, where the wheel had not
yet been over the tine's place, has no such reading and is NaN (skipped and counted downstream).

The drift can be taken out line by line where the log's GGA carries a real altitude
(:func:`heave_without_drift`): the antenna rides the same tractor, so over a track the heave and the
altitude rise at the same mean rate (the field's slope times the speed), and the least-squares slope
of ``heave - altitude`` against time is the drift rate. RTK's centimetre altitude noise averages out
over a line if it is white (3 cm at 10 Hz over 60 s: ~7e-5 m/s, 0.07 mm over a 1 s lead; real RTK
altitude errors are correlated over minutes, so expect more). The antenna rides the tractor, the
IMU the implement: the hitch's stroke is in the heave and not in the altitude (the simulated survey
and sim backend model that), so a controller that trends the hitch over a line leaves its trend in
the fitted rate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["tine_depth", "heave_without_drift"]

_MIN_FIXES = 10  # fixes with altitude a track needs before its drift is estimated (fewer: left as is)
_RTK_FIXED = 4  # GGA fix quality of an RTK fixed solution


def tine_depth(wheel_depth_m, pitch_rad, heave_m, distance_m, track_id, lead_m: float) -> np.ndarray:
    """Depth of the tine (m) per sample from the wheel's ``wheel_depth_m`` read ``lead_m`` earlier along
    the same track (``track_id``, ``distance_m`` its track distance), ``pitch_rad`` and ``heave_m`` of a
    frame IMU; see the module docstring. A NaN reading (depth, pitch or heave) makes NaN the tine depths
    that needed it (the interpolation across it), so a bad record is still skipped, not filled in."""
    d = np.asarray(wheel_depth_m, float)
    pitch, heave = np.asarray(pitch_rad, float), np.asarray(heave_m, float)
    dist, tid = np.asarray(distance_m, float), np.asarray(track_id)
    if not lead_m > 0:
        raise ValueError(f"wheel lead must be > 0 m, got {lead_m!r}")
    out = np.full(d.shape, np.nan)
    for track in np.unique(tid):
        rows = np.flatnonzero(tid == track)
        ok = rows[np.isfinite(dist[rows])]
        if ok.size < 2:
            continue
        xp = dist[ok]
        order = np.argsort(xp, kind="stable")
        ok, xp = ok[order], xp[order]
        back = dist[rows] - lead_m  # where the wheel was when it read the tine's ground now
        have = np.isfinite(back) & (back >= xp[0]) & (back <= xp[-1]) & np.isfinite(heave[rows])
        q = back[have]
        # the wheel's reading of the ground under the tine's place, carried by the frame's motion since
        ground = (np.interp(q, xp, d[ok]) + lead_m * np.interp(q, xp, pitch[ok]) + np.interp(q, xp, heave[ok]))
        out[rows[have]] = ground - heave[rows[have]]
    return out


def heave_without_drift(heave_m, t_s, track_id, fix_t_s, fix_altitude_m, *, fix_quality=None, use=None,
                        min_duration_s: float = 0.0) -> tuple[np.ndarray, int]:
    """The frame IMU's heave with its drift rate taken out per track against the GNSS altitude (see the
    module docstring); returns (heave, number of tracks corrected).

    The fit takes the cycles ``use`` marks (e.g. the tine in work: an implement lifted inside a track
    moves the frame and not the cab's antenna), the altitude interpolated at them from the RTK-fixed
    fixes (``fix_quality`` 4; a float or plain fix can sit decimetres to metres off) inside the track's
    time span, and is robust (Huber loss scaled by the residuals' MAD: a short altitude jump does not
    carry it). A track is corrected only if the fit spans at least ``min_duration_s`` with at least
    ``_MIN_FIXES`` fixes whose altitude varies (a logger writing a constant altitude, e.g. 0, gives
    none): on a short track the noise in the rate would cost more than the drift. Only the slope is
    removed: the heave's zero does not enter the alignment."""
    from scipy.optimize import least_squares  # noqa: PLC0415

    heave = np.asarray(heave_m, float).copy()
    t, tid = np.asarray(t_s, float), np.asarray(track_id)
    ft, fa = np.asarray(fix_t_s, float), np.asarray(fix_altitude_m, float)
    have = np.isfinite(ft) & np.isfinite(fa)
    if fix_quality is not None:
        have &= np.asarray(fix_quality) == _RTK_FIXED
    ft, fa = ft[have], fa[have]
    usable = np.isfinite(t) & np.isfinite(heave) & (True if use is None else np.asarray(use, bool))
    corrected = 0
    for track in np.unique(tid):
        rows = np.flatnonzero(tid == track)
        fit = rows[usable[rows]]
        if fit.size < 2:
            continue
        span = (ft >= t[fit[0]]) & (ft <= t[fit[-1]])
        if span.sum() < _MIN_FIXES or np.ptp(fa[span]) == 0.0:
            continue
        fix_t, fix_alt = ft[span], fa[span]
        # only cycles next to a kept fix: the altitude is interpolated between neighbouring fixes, never
        # across a stretch of dropped (float) fixes nor beyond the ends
        step = np.median(np.diff(fix_t))  # the fix interval (at least _MIN_FIXES fixes here)
        k = np.clip(np.searchsorted(fix_t, t[fit]), 1, fix_t.size - 1)
        near = np.minimum(np.abs(t[fit] - fix_t[k - 1]), np.abs(fix_t[k] - t[fit])) <= step
        fit = fit[near & (t[fit] >= fix_t[0]) & (t[fit] <= fix_t[-1]) & (fix_t[k] - fix_t[k - 1] <= 2 * step)]
        if fit.size < 2 or t[fit[-1]] - t[fit[0]] < min_duration_s:
            continue
        tt = t[fit] - t[fit[0]]
        diff = heave[fit] - np.interp(t[fit], fix_t, fix_alt)
        rate, offset = np.polyfit(tt, diff, 1)
        scale = 1.4826 * np.median(np.abs(diff - (rate * tt + offset)))
        if scale > 0:
            sol = least_squares(lambda q: q[0] * tt + q[1] - diff, [rate, offset], loss="huber", f_scale=scale)
            rate = sol.x[0]
        good = rows[np.isfinite(t[rows])]
        heave[good] -= rate * (t[good] - t[fit[0]])
        corrected += 1
    return heave, corrected
