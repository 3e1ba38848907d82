"""The compiled loop of :mod:`subsoil.sim.kernel` (numba). Imported only when a pass runs compiled,
so commands that never simulate do not pay for importing numba.

Scalars in, arrays updated in place. Every argument has one type (float64 C arrays, int64 arrays and
scalars, uint8 flag arrays, bools), so there is one compiled signature, cached on disk next to this file.

A call runs a stretch of control samples: first what is common to the fields (grid cells and weights
along the pass, the noise draws' and the delay line's indices per plant step), then each field over the
whole stretch on its own (``prange``: numba's threads share the fields), its states held in locals and
stored at the end. A field touches only its own rows, so the thread that runs it does not change its
numbers.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ...plant.draught import CM_PER_M, N_PER_KN

__all__ = ["refreshes", "steps_kernel"]


@njit(cache=True, nogil=True)
def clip(x, lo, hi):
    # numpy.clip's result, NaN passing through
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True, nogil=True, inline="always")
def zoh_step(nxt, xs, phi_c, n, gam, i_w1, i_dw1, i_w2, i_dw2, i_fs, i_v, w1, dw1, w2, dw2, fb, dv):
    # x[k+1]_s = sum_q x_q Phi[q, s] + (the tyres' part + (the soil force's + the valve's part)) of u Gamma
    for s in range(n):
        acc = 0.0
        for q in range(n):
            acc += xs[q] * phi_c[s, q]
        tyre = w1 * gam[i_w1, s] + dw1 * gam[i_dw1, s] + w2 * gam[i_w2, s] + dw2 * gam[i_dw2, s]
        nxt[s] = acc + (tyre + (fb * gam[i_fs, s] + dv * gam[i_v, s]))


@njit(cache=True, nogil=True, inline="always")
def frame_heights(nxt, w_row, u_row, n):
    # the frame's heights above the wheel and the ultrasonic (before the offsets): rows of the state
    fy_w = 0.0
    fy_u = 0.0
    for s in range(n):
        fy_w += nxt[s] * w_row[s]
        fy_u += nxt[s] * u_row[s]
    return fy_w, fy_u


@njit(cache=True, nogil=True)
def refreshes(clock, dt, period, steps):
    # the ultrasonic's refresh flags over `steps` plant steps from `clock`, and the clock after
    # (UltrasonicSensor.listen's arithmetic)
    out = np.zeros(steps, np.int64)
    edge = period - 1e-12 * period
    for i in range(steps):
        clock = clock + dt
        if clock >= edge:
            out[i] = 1
            clock -= period
    return out, clock


@njit(cache=True, nogil=True, parallel=True)
def steps_kernel(kc0, kc1, n_ctrl, spc, decim, k_start,
                 # machine; Gamma^T's rows of the inputs and the hitch's state columns (Twin.layout)
                 state, phi, gam, i_w1, i_dw1, i_w2, i_dw2, i_fs, i_v, s_x, s_xdot,
                 lo, hi, v0, hv_min, hv_max, dead_band,
                 y_row, w_row, u_row, pitch_row, body_row, y0, force,
                 # field
                 h1, g1, h2, g2, soil, rho, moist, w_ground, b_target,
                 x0, dx, inv_dx, last, x_hold, speed, dtp, ahead,
                 has_soil, dm_c, dm_w, dm_d, dm_r, depth_gradient, reference_depth, vff,
                 # wheel
                 wheel, wp, lvdt_coef, cal_coef, lvdt, last_step,
                 # ultrasonic
                 ring, slot0, us_held, usp, refresh,
                 # noise (per field, the stretch's draws in order from column draw0) and the sensor fed back
                 noise, draw0, use_wheel,
                 # controllers
                 kind, cidx, hold_v, pid, pid_i, pid_d, pid_xp, sos, n_sec, tf_delay, tf, tf_st, tf_line,
                 tf_bias, last_cmd, fault, setpoint, pending, dtc,
                 # record
                 rec, t_rec, x_rec,
                 # the batch's hanging wheels taken per plant step (in), each field's (out), and the
                 # steps at which a field's contact would change if another's wheel hung (out)
                 hang_all, hang, near):
    batch, ns = state.shape
    phi_c = np.ascontiguousarray(phi.T)  # column s of Phi contiguous: x[k+1]_s = sum_q x_q Phi[q, s]
    inv_dtp = 1.0 / dtp
    wf_a0, wf_k, wf_c, restitution = wp[0], wp[1], wp[2], wp[3]
    s_min, s_max, lvdt_noise, adc_min, adc_max, lsb, sink, ftt = wp[4], wp[5], wp[6], wp[7], wp[8], wp[9], wp[10], wp[11]
    hap, r_min, r_max, us_noise = usp[0], usp[1], usp[2], usp[3]
    n_ring = ring.shape[1]
    spd_dt = speed * dtp
    n_pend = pending.shape[0]
    # --- what is common to the fields: grid cells and weights, draws and ring slots, per sample and step ---
    n_kc = kc1 - kc0
    n_run = (min(kc1, n_ctrl - 1) - kc0) if kc0 < n_ctrl - 1 else 0
    n_steps = max(n_run, 0) * spc
    it_a = np.empty(n_kc, np.int64)
    ft_a = np.empty(n_kc)
    k = k_start
    for c in range(n_kc):
        kk = k_start + c * spc
        xt = min(spd_dt * kk, x_hold)
        pos = clip((xt - x0) / dx, 0.0, float(last))
        it_a[c] = min(int(pos), last - 1)
        ft_a[c] = pos - it_a[c]
        if (kc0 + c) % decim == 0:
            j = (kc0 + c) // decim
            t_rec[j] = kk * dtp
            x_rec[j] = speed * (kk * dtp)
    cell = np.empty((max(n_steps, 1), 4), np.int64)   # i1, i2, iw, iu
    frac = np.empty((max(n_steps, 1), 4))             # f1, f2, fw, fu
    draws = np.empty((max(n_steps, 1), 2), np.int64)  # the LVDT's and the ultrasonic's draw
    slots = np.empty((max(n_steps, 1), 2), np.int64)  # the ring's slot written, and the next
    draw = draw0
    slot = slot0
    for si in range(n_steps):
        kk = k_start + si
        xf_ = min(spd_dt * kk, x_hold)
        pf = clip((xf_ + ahead[0] - x0) / dx, 0.0, float(last))
        cell[si, 0] = min(int(pf), last - 1)
        frac[si, 0] = pf - cell[si, 0]
        pr = clip((xf_ + ahead[1] - x0) / dx, 0.0, float(last))
        cell[si, 1] = min(int(pr), last - 1)
        frac[si, 1] = pr - cell[si, 1]
        # the sensors' positions after the step (tine at speed * (k dt))
        xs = speed * ((kk + 1) * dtp)
        pw = (xs + ahead[2] - x0) * inv_dx
        cell[si, 2] = min(int(pw), last - 1)
        frac[si, 2] = pw - cell[si, 2]
        pu = (xs + ahead[3] - x0) * inv_dx
        cell[si, 3] = min(int(pu), last - 1)
        frac[si, 3] = pu - cell[si, 3]
        draws[si, 0] = draw
        if lvdt_noise > 0:
            draw += 1
        draws[si, 1] = draw
        if refresh[si] != 0 and us_noise > 0:
            draw += 1
        slots[si, 0] = slot
        slot = (slot + 1) % n_ring
        slots[si, 1] = slot
    k = k_start + n_steps
    # --- each field over the stretch: independent of the others, so the fields run in parallel ---
    for b in prange(batch):
        # the field's machine, wheel and sensor states held in locals over the stretch, stored after it
        xs = np.empty(ns)
        nxt = np.empty(ns)
        for s in range(ns):
            xs[s] = state[b, s]
        wy, wv, wfp, won = wheel[b, 0], wheel[b, 1], wheel[b, 2], wheel[b, 3] > 0.5
        lv, ush, fb, yb = lvdt[b], us_held[b], force[b], y0[b]
        sec_new = np.empty((sos.shape[1], 2))
        for c in range(n_kc):
            kc = kc0 + c
            # --- readings at the sample's plant step (the field under the tine, the truth, the soil force) ---
            it = it_a[c]
            ft = ft_a[c]
            record = kc % decim == 0
            j = kc // decim
            pslot = kc % n_pend
            soil_k = soil[b, it] * (1.0 - ft) + soil[b, it + 1] * ft
            rho_k = rho[b, it] * (1.0 - ft) + rho[b, it + 1] * ft
            w_k = moist[b, it] * (1.0 - ft) + moist[b, it + 1] * ft
            yt = 0.0
            for s in range(ns):
                yt += xs[s] * y_row[s]
            tine = yb + yt
            depth = soil_k - tine
            draught = np.nan
            if has_soil:
                rho_d = rho_k + depth_gradient * (depth - reference_depth)
                d_cm = depth * CM_PER_M
                a_sum = 0.0
                b_sum = 0.0
                for t in range(dm_c.shape[0]):
                    p = dm_d[t]
                    if p == 0:
                        dp = 1.0
                    elif p == 1:
                        dp = d_cm
                    elif p == 2:
                        dp = d_cm * d_cm
                    else:
                        dp = d_cm ** float(p)
                    value = dm_c[t] * (w_k if dm_w[t] else 1.0) * dp
                    if dm_r[t]:
                        b_sum = b_sum + value
                    else:
                        a_sum = a_sum + value
                kn = a_sum + b_sum * rho_d
                if depth > 0.0:
                    draught = (0.0 if kn < 0.0 else kn) * N_PER_KN
                else:
                    draught = 0.0
                fb = vff * draught
            else:
                fb = 0.0
            # --- what the sensor says, and the controller ---
            if use_wheel:
                hv = 0.0
                for cc in cal_coef:
                    hv = hv * lv + cc
                measured = ftt - (hv - sink)
            else:
                measured = ftt - ((ush - hap) - 0.0)
            kb = kind[b]
            ci = cidx[b]
            if kb == 0:
                cmd = hold_v[b]
            elif kb == 1:
                q0, qi, qd, aa = pid[ci, 0], pid[ci, 1], pid[ci, 2], pid[ci, 3]
                v_min, v_max, v_nom = pid[ci, 4], pid[ci, 5], pid[ci, 6]
                e = measured - setpoint
                xx = measured if pid[ci, 7] > 0.5 else e
                xp = pid_xp[b]
                if np.isnan(xp):
                    xp = xx
                d = aa * pid_d[b] + qd * (xx - xp)
                span_lo = v_min - v_nom
                span_hi = v_max - v_nom
                inc = qi * e
                u_free = q0 * e + pid_i[b] + inc + d
                if pid[ci, 8] < 0.5:
                    hold = (u_free > span_hi and inc > 0) or (u_free < span_lo and inc < 0)
                    integ = pid_i[b] if hold else pid_i[b] + inc
                    u = q0 * e + integ + d
                else:
                    u_sat = clip(u_free, span_lo, span_hi)
                    integ = pid_i[b] + inc + pid[ci, 9] * (u_sat - u_free)
                    u = u_free
                integ = clip(integ, span_lo, span_hi)
                cmd = clip(v_nom + u, v_min, v_max)
                ok = (np.isfinite(measured) and np.isfinite(setpoint) and np.isfinite(u) and np.isfinite(d)
                      and np.isfinite(integ))
                if ok:
                    pid_i[b] = integ
                    pid_d[b] = d
                    pid_xp[b] = xx
                else:
                    cmd = last_cmd[b]
                    fault[b] = 1
                last_cmd[b] = cmd
                last_step[b, 0] = e  # the last step's error and fault, for the controller's components
                last_step[b, 1] = 0.0 if ok else 1.0
            else:
                fade, v_min, v_max, v_nom = tf[ci, 0], tf[ci, 1], tf[ci, 2], tf[ci, 3]
                x_in = measured - setpoint
                nd = tf_delay[ci]
                if nd > 0:
                    xx = tf_line[b, 0]
                    bad = not np.isfinite(x_in)
                else:
                    xx = x_in
                    bad = False
                finite = True
                for i in range(n_sec[ci]):
                    y = sos[ci, i, 0] * xx + tf_st[b, i, 0]
                    sec_new[i, 0] = sos[ci, i, 1] * xx - sos[ci, i, 4] * y + tf_st[b, i, 1]
                    sec_new[i, 1] = sos[ci, i, 2] * xx - sos[ci, i, 5] * y
                    finite = finite and np.isfinite(sec_new[i, 0]) and np.isfinite(sec_new[i, 1])
                    xx = y
                bias = tf_bias[b] * fade
                cmd = clip(v_nom + xx + bias, v_min, v_max)
                bad = bad or not (np.isfinite(cmd) and finite and np.isfinite(bias))
                if bad:
                    cmd = last_cmd[b]
                    fault[b] = 1
                else:
                    for i in range(n_sec[ci]):
                        tf_st[b, i, 0] = sec_new[i, 0]
                        tf_st[b, i, 1] = sec_new[i, 1]
                    for i in range(nd - 1):
                        tf_line[b, i] = tf_line[b, i + 1]
                    if nd > 0:
                        tf_line[b, nd - 1] = x_in
                    tf_bias[b] = bias
                last_cmd[b] = cmd
            # computation delay: the command of sample kc acts from sample kc + n_pend - 1
            pending[pslot, b] = cmd
            applied = pending[(kc + 1) % n_pend, b] if n_pend > 1 else cmd
            if record:
                rec[0, b, j] = depth
                rec[1, b, j] = measured
                rec[2, b, j] = applied
                rec[3, b, j] = soil_k
                rec[4, b, j] = lv
                rec[5, b, j] = ush
                rec[6, b, j] = draught
                rec[7, b, j] = w_k
                rec[8, b, j] = rho_k
                rec[9, b, j] = xs[s_x] + v0
                pp = 0.0
                bb = 0.0
                for s in range(ns):
                    pp += xs[s] * pitch_row[s]
                    bb += xs[s] * body_row[s]
                rec[10, b, j] = pp
                rec[11, b, j] = tine
                rec[12, b, j] = yb + bb
            if kc == n_ctrl - 1:
                break
            # --- the machine and the sensors over one control period (spc plant steps) ---
            vs = applied
            if not np.isfinite(vs):
                vs = v0
            vs = clip(vs, hv_min, hv_max)  # the set point the valve drives towards
            for step in range(spc):
                si = c * spc + step
                i1, i2, iw, iu = cell[si, 0], cell[si, 1], cell[si, 2], cell[si, 3]
                f1, f2, fw, fu = frac[si, 0], frac[si, 1], frac[si, 2], frac[si, 3]
                w1 = h1[b, i1] * (1.0 - f1) + h1[b, i1 + 1] * f1
                dw1 = speed * (g1[b, i1] * (1.0 - f1) + g1[b, i1 + 1] * f1)
                w2 = h2[b, i2] * (1.0 - f2) + h2[b, i2 + 1] * f2
                dw2 = speed * (g2[b, i2] * (1.0 - f2) + g2[b, i2 + 1] * f2)
                if dead_band > 0:
                    xa = xs[s_x] + v0
                    err = vs - xa
                    sgn = 1.0 if err > 0 else (-1.0 if err < 0 else 0.0)
                    drive = xa + sgn * max(abs(err) - dead_band, 0.0)
                else:
                    drive = vs
                dv = drive - v0
                if ns == 6:  # the machine's usual six states: a fixed trip count, which the compiler unrolls
                    zoh_step(nxt, xs, phi_c, 6, gam, i_w1, i_dw1, i_w2, i_dw2, i_fs, i_v, w1, dw1, w2, dw2, fb, dv)
                else:
                    zoh_step(nxt, xs, phi_c, ns, gam, i_w1, i_dw1, i_w2, i_dw2, i_fs, i_v, w1, dw1, w2, dw2, fb, dv)
                # the hitch's flow limit and end stops (lo, hi: the bounds of its (x, xdot))
                nxt[s_x] = clip(nxt[s_x], lo[0], hi[0])
                nxt[s_xdot] = clip(nxt[s_xdot], lo[1], hi[1])
                if (nxt[s_x] <= lo[0] and nxt[s_xdot] < 0) or (nxt[s_x] >= hi[0] and nxt[s_xdot] > 0):
                    nxt[s_xdot] = 0.0
                if ns == 6:  # (as above)
                    fy_w, fy_u = frame_heights(nxt, w_row, u_row, 6)
                else:
                    fy_w, fy_u = frame_heights(nxt, w_row, u_row, ns)
                xs, nxt = nxt, xs
                fy_w = (yb + ftt) + fy_w
                fy_u = (yb + ftt) + fy_u
                # the wheel: one step of the arm with unilateral contact
                ga = w_ground[b, iw]
                ground = ga + (w_ground[b, iw + 1] - ga) * fw
                y, vw, y_fp, was_on = wy, wv, wfp, won
                v_f = (fy_w - y_fp) * inv_dtp
                accel = wf_a0 + wf_k * (fy_w - y) - wf_c * (vw - v_f)
                v_new = vw + accel * dtp
                y_new = y + v_new * dtp
                on = y_new <= ground
                if on:
                    if was_on:
                        v_new = (ground - y) * inv_dtp
                    else:
                        v_new = restitution * max(0.0 - v_new, 0.0) if restitution > 0 else 0.0
                    y_new = ground
                hung = fy_w - y_new > s_max
                if hung:
                    hang[b, si] = 1
                    y_new = fy_w - s_max
                    v_new = max(v_new, v_f)
                # the reference re-tests contact over the batch when any wheel hangs at the step
                retest = y_new <= ground + 1e-12
                if hung or hang_all[si] != 0:
                    on = retest
                elif retest != on:
                    near[b, si] = 1
                wy, wv, wfp, won = y_new, v_new, fy_w, on
                # the ultrasonic: delay line, refreshed output
                ta = b_target[b, iu]
                target = ta + (b_target[b, iu + 1] - ta) * fu
                ring[b, slots[si, 0]] = fy_u + hap - target
                if refresh[si] != 0:
                    delayed = ring[b, slots[si, 1]]
                    reading = delayed + us_noise * noise[b, draws[si, 1]] if us_noise > 0 else delayed
                    ush = min(max(reading, r_min), r_max)
                if step == spc - 1:
                    h = min(max(fy_w - y_new, s_min), s_max)
                    volts = 0.0
                    for cc in lvdt_coef:
                        volts = volts * h + cc
                    if lvdt_noise > 0:
                        volts = volts + lvdt_noise * noise[b, draws[si, 0]]
                    code = np.rint((min(max(volts, adc_min), adc_max) - adc_min) / lsb)
                    lv = adc_min + code * lsb
        for s in range(ns):
            state[b, s] = xs[s]
        wheel[b, 0], wheel[b, 1], wheel[b, 2], wheel[b, 3] = wy, wv, wfp, 1.0 if won else 0.0
        lvdt[b], us_held[b], force[b] = lv, ush, fb
    return k, slot, draw - draw0
