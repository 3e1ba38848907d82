"""The closed-loop pass compiled: the twin, both depth sensors and the run-time controllers in one loop.

:func:`subsoil.sim.closed_loop.run_pass` steps :class:`~subsoil.sim.twin.Twin` from Python: a few
hundred numpy calls per control sample, which costs ~0.3 ms per sample whatever the batch. This
module runs the same pass as one compiled loop (numba, ``@njit(cache=True)``) over the batch, with no
Python per step. The Python twin stays the reference; the kernel is held to it by
``tests/sim/test_kernel.py`` (1e-12 on every recorded channel).

What the kernel does per plant step and field is what the reference does, written out per element in
the same order of operations (floating-point results then differ from numpy's vectorised and BLAS
sums only by reassociation, ~1e-16 relative):

- the exact-ZOH machine ``x[k+1] = x[k] Phi + Gamma u[k]`` with the hitch's limits (saturated set
  point, dead band, flow limit, end stops) after each step;
- the field under the tyres, the tine and the sensors, interpolated on the surface grid as
  :class:`~subsoil.plant.terrain.FieldSurface` does (``sample_common`` for the field inputs,
  ``sample_steps`` for the sensors' ground);
- the pendulum wheel (unilateral contact, landing with restitution, the arm's stop, the LVDT and its
  ADC) and the ultrasonic (delay line, refresh clock, range clip) of :mod:`subsoil.sensors`;
- the run-time controllers of :mod:`subsoil.controllers`: the PID family (clamp or back-calculation
  anti-windup, derivative on error or measurement, non-finite inputs latching ``fault``) and discrete
  transfer functions in second-order sections (input delay line, bias fade, fault), each field with its
  own controller as in :class:`~subsoil.sim.bank.ControllerBank`;
- the computation delay and the recording at the output rate.

Both cores. The fields are independent but for one thing, so the loop runs field by field over a
stretch of control samples (numba ``prange`` over the fields, on as many threads as pay:
:func:`set_threads`), each field's arithmetic the same whichever thread runs it, so the numbers do not
depend on the threads. The one thing: at a plant step where any wheel of the batch hangs from its arm's
stop, the reference re-tests every wheel's contact with a 1e-12 m tolerance, which changes a field's
contact only if its wheel is within 1e-12 m above the ground. A stretch is run taking the batch's
hanging steps as given (none, at first); a field that meets such a near step records it, and if any
of those steps' hanging differs from what was taken, the stretch is run again from its start with the
hanging steps found (:func:`run_compiled`). Each run settles at least the first step that differed, so
this ends, with the numbers of the batch stepped together.

Random numbers. Every field's noise comes from its own stream (:class:`~subsoil.sim.rng.BatchRNG`):
per plant step one LVDT draw, then one ultrasonic draw at a refresh, the order the reference takes
them in. The draws of a stretch of steps are taken from the stream before the stretch is run (in
takes no larger than the stream's block, so the generators advance exactly as in the reference).

What it does not cover falls back to the reference (:func:`plan`): a ``measurement`` callback,
controller types other than ``PID`` and ``DiscreteTF`` (exactly those classes), a controller in manual
mode, a discrete TF timed for another rate (the reference raises its error), and sensors that would
leave the surface (the reference raises ModelError at the step it happens).
"""

from __future__ import annotations

import importlib.util
import threading
from dataclasses import dataclass

import numpy as np

from ..controllers.discrete_tf import DiscreteTF
from ..controllers.pid import PID
from ..plant.soil import soil_draught_model
from ..threads import cpus, row_blocks
from .bank import ControllerBank


__all__ = ["AVAILABLE", "CHANNELS", "FIELDS_PER_THREAD", "KernelPlan", "cached", "loaded", "plan", "run_compiled",
           "set_threads", "stays_on_surface", "worth_it"]

#: numba is a dependency; without it (a broken install) the reference still runs
AVAILABLE = importlib.util.find_spec("numba") is not None

# controller kinds per field
_HOLD, _PID, _TF = 0, 1, 2
# columns of the PID parameter table
_PID_COLS = ("q0", "qi", "qd", "a", "v_min", "v_max", "v_nominal", "d_on_meas", "back_calc", "kt")
# the recorded channels, in PassResult's order
CHANNELS = ("depth_true_m", "depth_measured_m", "command_v", "surface_m", "lvdt_v", "ultrasonic_m", "draught_n",
            "moisture_pct", "bulk_density", "hitch_position_v", "frame_pitch_rad", "tine_height_m", "body_height_m")


@dataclass(frozen=True, eq=False)
class KernelPlan:
    """The controllers of a pass as the kernel's tables (what :func:`plan` found it can run).

    ``kind`` and ``index`` are per field (kind 0: hold ``hold_v``; 1: PID row ``index``; 2: discrete TF
    ``index``); ``owners`` lists ``(controller, fields slice)`` for writing the final states back.
    """

    kind: np.ndarray
    index: np.ndarray
    hold_v: np.ndarray
    pid: np.ndarray
    sos: np.ndarray
    n_sections: np.ndarray
    tf_delay: np.ndarray
    tf: np.ndarray
    owners: tuple


def _pid_row(c: PID, dt: float) -> list[float]:
    co = c._coeffs_for(dt)  # what c.step(…, dt) would use (recomputed for a dt other than 1/fs)
    kt = min(float(dt) / c.tracking_time_s, 1.0)
    return [co.q0, co.qi, co.qd, co.a, c.v_min, c.v_max, c.v_nominal,
            float(c.derivative_on == "measurement"), float(c.anti_windup == "back_calculation"), kt]


def plan(controller, batch: int, dt: float, v_nominal: float, measurement=None) -> KernelPlan | None:
    """The kernel's tables for ``controller`` over ``batch`` fields at control step ``dt`` (s), or None
    when the kernel does not cover the case (then the reference runs)."""
    if not AVAILABLE or measurement is not None:
        return None
    if isinstance(controller, ControllerBank):
        if len(controller.controllers) * controller.runs != batch:
            return None
        parts = [(c, controller.slice(i)) for i, c in enumerate(controller.controllers)]
        hold = controller.v_nominal
    else:
        parts = [(controller, slice(0, batch))]
        hold = v_nominal
    kind = np.zeros(batch, np.int64)
    index = np.zeros(batch, np.int64)
    pid_rows, tf_rows, soses, owners = [], [], [], []
    for c, s in parts:
        if c is None:
            continue
        if getattr(c, "manual", False):
            return None
        if type(c) is PID:
            kind[s], index[s] = _PID, len(pid_rows)
            pid_rows.append(_pid_row(c, dt))
        elif type(c) is DiscreteTF:
            if abs(dt * c.fs - 1.0) > c.dt_rtol:
                return None  # the reference raises its error on the first step
            kind[s], index[s] = _TF, len(tf_rows)
            tf_rows.append([c.fade, c.v_min, c.v_max, c.v_nominal, float(c.delay)])
            soses.append(np.asarray(c.sos, float))
        else:
            return None
        owners.append((c, s))
    max_sec = max([len(s) for s in soses], default=1)
    sos = np.zeros((max(len(soses), 1), max_sec, 6))
    n_sections = np.zeros(max(len(soses), 1), np.int64)
    for i, s in enumerate(soses):
        sos[i, :len(s)] = s
        n_sections[i] = len(s)
    tf = np.asarray(tf_rows, float).reshape(-1, 5) if tf_rows else np.zeros((1, 5))
    return KernelPlan(kind=kind, index=index, hold_v=np.full(batch, float(hold)),
                      pid=np.asarray(pid_rows, float).reshape(-1, len(_PID_COLS)) if pid_rows else np.zeros((1, 10)),
                      sos=sos, n_sections=n_sections, tf_delay=tf[:, 4].astype(np.int64), tf=np.ascontiguousarray(tf[:, :4]),
                      owners=tuple(owners))


_KERNEL = None
#: One compiled pass at a time per process: numba's own thread pool (its workqueue layer, where OpenMP
#: and TBB are missing) does not take launches from two threads at once.
_LAUNCH = threading.Lock()


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        from ._kernel.loop import steps_kernel  # noqa: PLC0415 (numba is imported when a pass runs compiled)

        _KERNEL = steps_kernel
    return _KERNEL


def _refreshes(clock: float, dt: float, period: float, steps: int) -> tuple[np.ndarray, float]:
    """The ultrasonic's refresh flags over ``steps`` plant steps from ``clock``, and the clock after
    (the arithmetic of :meth:`UltrasonicSensor.listen`, compiled with the kernel)."""
    from ._kernel.loop import refreshes as compiled  # noqa: PLC0415

    flags, after = compiled(float(clock), float(dt), float(period), int(steps))
    return flags, float(after)


def loaded() -> bool:
    """Whether the kernel has been compiled or loaded from its cache in this process."""
    return _KERNEL is not None and bool(getattr(_KERNEL, "signatures", ()))


# What a pass costs either way, in CPU seconds on one core of the development machine (measured by
# benchmarks/sim_throughput.py; benchmarks/README.md, "Kernel or reference"): the reference pays per
# control sample and per plant step of one field, the kernel per plant step after importing numba and
# loading its cached machine code once per process, or compiling it when there is no cache yet. The
# kernel is compiled for both cores (numba's parfor over the fields), which costs about twice the
# compile and a little more to load than the one-core loop did (0.5 s, 6 s), measured in fresh
# processes with an empty and a filled cache.
REFERENCE_S_PER_SAMPLE = 3e-4
REFERENCE_S_PER_STEP = 4.6e-6
KERNEL_S_PER_STEP = 1.5e-7
KERNEL_LOAD_S = 0.6
KERNEL_COMPILE_S = 13.0
#: Fields a thread is given at least: below it the threads' start and join cost more than they save.
FIELDS_PER_THREAD = 32


def cached() -> bool:
    """Whether numba's on-disk cache holds the kernel compiled from the current source (numba's own
    index, checked against the source's stamp as numba checks it). Imports numba."""
    try:
        from ._kernel.loop import steps_kernel  # noqa: PLC0415

        return bool(steps_kernel._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 (a numba without this internal: take it as not cached)
        return False


def worth_it(samples: int, field_steps: int) -> bool:
    """Whether the kernel is the quicker way to run a pass of ``samples`` control samples and
    ``field_steps`` plant steps summed over the fields, counting what loading or compiling it costs
    in a process that has not loaded it yet."""
    reference = samples * REFERENCE_S_PER_SAMPLE + field_steps * REFERENCE_S_PER_STEP
    kernel = field_steps * KERNEL_S_PER_STEP
    if loaded():
        return kernel < reference
    if kernel + KERNEL_LOAD_S >= reference:
        return False  # not even a cached kernel would pay (and looking for the cache imports numba)
    return kernel + (KERNEL_LOAD_S if cached() else KERNEL_COMPILE_S) < reference


def stays_on_surface(twin, steps: int) -> bool:
    """Whether both sensors stay on ``twin``'s surface over plant steps 0 .. ``steps`` (else the
    reference runs, and raises ModelError where they leave it)."""
    s = twin.surface
    x_end = twin.speed * (steps * twin.dt)
    for name in ("wheel", "ultrasonic"):
        for xs in (twin._ahead[name], x_end + twin._ahead[name]):
            pos = (xs - s.x[0]) * s._inv_dx
            if not (pos >= -1e-9 and pos <= s.x.size - 1 + 1e-9):
                return False
    return True


def set_threads(batch: int) -> int:
    """Run the next pass of ``batch`` fields on as many threads as pay (at least
    :data:`FIELDS_PER_THREAD` fields each, at most numba's thread count); returns that number."""
    import numba  # noqa: PLC0415 (loaded with the kernel)

    threads = len(row_blocks(batch, FIELDS_PER_THREAD, min(numba.config.NUMBA_NUM_THREADS, cpus())))
    numba.set_num_threads(threads)
    return threads


def _noise(rng, count: int) -> tuple[np.ndarray, int]:
    """``count`` standard normals per field from the pass's streams, as (array, first column), in
    takes of at most one block (so each generator is drawn exactly as the reference's one-step takes
    draw it): within a block the stream's own buffer, uncopied."""
    stream = rng._normal
    block = max(stream._block, 1)
    if count <= block:
        return stream.span(count)
    parts = [rng.standard_normal((rng.batch, min(block, count - i))) for i in range(0, count, block)]
    return np.ascontiguousarray(np.concatenate(parts, axis=1)), 0


def _row(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, float).ravel())


def run_compiled(twin, kp: KernelPlan, *, n: int, spc: int, decim: int, dtc: float, setpoint: float,
                 sensor: str, computation_delay: int, progress=None, chunk: int = 300) -> dict:
    """Drive ``twin`` (just built, at step 0) for ``n`` control samples of ``spc`` plant steps each under
    the controllers of ``kp``; returns the records (``t_s``, ``x_m`` and the :data:`CHANNELS`)."""
    kernel = _kernel()
    m, f, s = twin.machine, twin.field, twin.surface
    batch = twin.batch
    hp = m.hitch
    wpar, upar = m.wheel_sensor, m.ultrasonic
    wheel_s = twin.wheel
    lower, upper = twin._bounds
    (h1, g1), (h2, g2) = twin._tyres["front"], twin._tyres["rear"]
    ahead = np.array([twin._ahead[k] for k in ("front", "rear", "wheel", "ultrasonic")], float)
    x_hold = float(s.x[-1] - twin._ahead["front"])
    # row-major float64 layers (one layout, so one compiled signature; a copy only if one is not)
    layers = [np.ascontiguousarray(a, float) for a in (h1, g1, h2, g2, s.soil, twin._rho, twin._moisture,
                                                        twin._wheel_ground.ground, twin._us_ground.target)]
    if f.soil is not None:
        dm = soil_draught_model(f.soil)
        dm_c = _row(dm.coefficients)
        dm_w = np.array([t.w_power for t in dm.parsed], np.int64)
        dm_d = np.array([t.depth_power for t in dm.parsed], np.int64)
        dm_r = np.array([t.rho_power for t in dm.parsed], np.int64)
        soil_par = (True, dm_c, dm_w, dm_d, dm_r, float(f.soil.bulk_density_depth_gradient),
                    float(f.soil.reference_depth), float(f.soil.vertical_force_fraction))
    else:
        z = np.zeros(1, np.int64)
        soil_par = (False, np.zeros(1), z, z, z, 0.0, 0.0, 0.0)
    wp = np.array([wheel_s._a0, wheel_s._k_m, wheel_s._c_m, float(wheel_s.restitution), wpar.stroke_min,
                   wpar.stroke_max, wpar.lvdt_noise, wpar.adc_min, wpar.adc_max, wheel_s._lsb,
                   wpar.sinkage_correction, wpar.frame_to_tine_tip], float)
    usp = np.array([upar.height_above_pivot, upar.range_min, upar.range_max, upar.noise], float)
    # sensor states as the twin's reset left them
    wheel = np.ascontiguousarray(twin._wheel_state[:, :4], float)
    us = twin._us_state
    ring = np.ascontiguousarray(us[:, 3:])
    slot = int(us[0, 2])
    clock = float(us[0, 1])
    us_held = np.ascontiguousarray(twin._us, float)
    lvdt = np.ascontiguousarray(twin._lvdt, float)
    state = np.ascontiguousarray(twin.state, float)
    force = np.zeros(batch)
    # controllers at rest (run_pass has reset them)
    pid_i, pid_d = np.zeros(batch), np.zeros(batch)
    pid_row = np.where(kp.kind == _PID, kp.index, 0)
    tf_row = np.where(kp.kind == _TF, kp.index, 0)
    pid_xp = np.where((kp.kind == _PID) & (kp.pid[pid_row, 7] > 0.5), np.nan, 0.0)
    max_line = max(int(kp.tf_delay.max()), 1)
    tf_st = np.zeros((batch, kp.sos.shape[1], 2))
    tf_line = np.zeros((batch, max_line))
    tf_bias = np.zeros(batch)
    last_cmd = np.where(kp.kind == _PID, kp.pid[pid_row, 6], np.where(kp.kind == _TF, kp.tf[tf_row, 3], 0.0))
    fault = np.zeros(batch, np.int64)
    pending = np.full((computation_delay + 1, batch), float(hp.v_nominal))
    n_rec = (n + decim - 1) // decim
    rec = np.empty((len(CHANNELS), batch, n_rec))
    t_rec, x_rec = np.empty(n_rec), np.empty(n_rec)
    last_step = np.zeros((batch, 2))  # each PID field's last error and whether that step faulted
    period = 1.0 / upar.update_rate
    dtp = float(twin.dt)
    k = 0
    kc = 0
    # one chunk's draws must fit a block of the noise streams when the noise is on
    draws_per_step = int(wpar.lvdt_noise > 0) + int(upar.noise > 0)
    # what a stretch changes, to run it again from its start (below)
    mutable = (state, force, wheel, lvdt, last_step, ring, us_held, pid_i, pid_d, pid_xp, tf_st, tf_line, tf_bias,
               last_cmd, fault, pending)
    indices = twin.layout.kernel_indices()
    rows = (_row(lower), _row(upper), float(hp.v_nominal), float(hp.v_min), float(hp.v_max), float(hp.dead_band),
            _row(twin._y_row), _row(twin._frame_rows["wheel"]), _row(twin._frame_rows["ultrasonic"]),
            _row(twin._pitch_row), _row(twin._body_row), _row(twin._y0), force)
    grid = (float(s.x[0]), float(s.dx), float(s._inv_dx), int(s.x.size - 1), x_hold, float(twin.speed), dtp, ahead)
    lvdt_coef, cal_coef = _row(wheel_s._lvdt), _row(twin.calibration.coefficients)
    while kc < n:
        if progress is not None and kc % 300 == 0:
            progress(kc / n)
        kc1 = min(n, kc + chunk, (kc // 300 + 1) * 300)
        steps = (min(kc1, n - 1) - kc) * spc
        flags, clock_after = _refreshes(clock, dtp, period, max(steps, 0))
        count = steps * int(wpar.lvdt_noise > 0) + int(flags.sum()) * int(upar.noise > 0)
        noise, draw0 = _noise(twin.rng, count) if draws_per_step else (np.zeros((batch, 1)), 0)
        if flags.size == 0:
            flags = np.zeros(1, np.int64)
        # The fields run independently, but the reference re-tests every wheel's contact at a step where
        # any wheel of the batch hangs from its arm's stop, which changes a field's contact only when its
        # wheel is within 1e-12 m above the ground. The stretch is run taking the batch's hanging steps
        # as ``hang_all``; if a field met such a step whose hanging differs from what it took, it is run
        # again from its start with the steps found. Each run settles at least the first such step, so
        # this ends, with the numbers of a batch stepped together.
        hang_all = np.zeros(flags.size, np.uint8)
        start = [a.copy() for a in mutable]
        while True:
            hang = np.zeros((batch, flags.size), np.uint8)
            near = np.zeros((batch, flags.size), np.uint8)
            with _LAUNCH:
                set_threads(batch)
                k_after, slot_after, used = kernel(
                    kc, kc1, n, spc, decim, k, state, twin._phi_t, twin._gam_t, *indices, *rows, *layers, *grid,
                    *soil_par, wheel, wp, lvdt_coef, cal_coef, lvdt, last_step, ring, slot, us_held, usp, flags,
                    noise, draw0, sensor == "wheel",
                    kp.kind, kp.index, kp.hold_v, kp.pid, pid_i, pid_d, pid_xp, kp.sos, kp.n_sections, kp.tf_delay,
                    kp.tf, tf_st, tf_line, tf_bias, last_cmd, fault, float(setpoint), pending, float(dtc),
                    rec, t_rec, x_rec, hang_all, hang, near)
            found = hang.any(axis=0).astype(np.uint8)
            if not np.any(near.any(axis=0) & (found != hang_all)):
                break
            hang_all = found
            for a, a0 in zip(mutable, start):
                a[...] = a0
        k, slot = k_after, slot_after
        if draws_per_step and used != count:
            raise RuntimeError(f"kernel drew {used} normals per field, expected {count}")
        clock = clock_after
        kc = kc1
    _write_back(kp, pid_i, pid_d, pid_xp, tf_st, tf_line, tf_bias, last_cmd, fault, last_step)
    out = {name: rec[i] for i, name in enumerate(CHANNELS)}
    out["t_s"], out["x_m"] = t_rec, x_rec
    return out


def _write_back(kp: KernelPlan, pid_i, pid_d, pid_xp, tf_st, tf_line, tf_bias, last_cmd, fault, last_step) -> None:
    """Leave each controller in the state its own ``step`` calls would have left it in (``last_step``:
    each field's last error and whether that step faulted)."""
    for c, s in kp.owners:
        shape = (s.stop - s.start,)
        c._shape = shape
        c.last_command = last_cmd[s].copy()
        c.fault = fault[s] != 0
        if isinstance(c, PID):
            c.integrator, c._d, c._x_prev = pid_i[s].copy(), pid_d[s].copy(), pid_xp[s].copy()
            if hasattr(c, "_terms"):  # the last command's p, i, d terms (PID.components)
                with np.errstate(all="ignore"):
                    p_term = np.where(last_step[s, 1] != 0, np.nan, kp.pid[kp.index[s.start], 0] * last_step[s, 0])
                c._terms = {"p": p_term, "i": c.integrator.copy(), "d": c._d.copy()}
        else:
            nsec = len(c.sos)
            c._state = np.ascontiguousarray(tf_st[s, :nsec].transpose(1, 2, 0))
            c._line = np.ascontiguousarray(tf_line[s, :c.delay].T).reshape((c.delay,) + shape)
            c._bias = tf_bias[s].copy()

