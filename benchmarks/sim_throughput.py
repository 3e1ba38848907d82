"""Closed-loop simulator throughput: the compiled kernel against the Python reference pass, and
(``--python-control``) one pass and a batch of 100 beside the same loop built with python-control's
``input_output_response``.

Kernel against reference (the default): ``run_pass`` with ``kernel="compiled"`` and
``kernel="python"`` on the same arguments, paired and interleaved (the order alternates between
repetitions), medians of CPU time: the whole pass (drawing the fields included) at batch 1, 20 and
1000, and the simulation of ``subsoil trial --runs 20`` (``run_trials`` on field A, 70 m, no control).
Then the kernel's cold start (compiling into an empty numba cache) and warm start (loading it), each
in a fresh process, and the peak memory (VmHWM) of a batch-of-1000 pass in a fresh process. Each
target is printed met / NOT met from these measurements.

"Plant step" = one 1/300 s step of one field's machine (hitch + tractor), with both depth sensors
and the controller at 30 Hz in the loop. The python-control loop is the hitch (saturation and flow
limit, as a NonlinearIOSystem) in series with the linear tractor, a P controller on the true depth
(python-control has no wheel or ultrasonic sensor), driven by the same tyre inputs on the same time
grid; it therefore does less work per step than subsoil's loop.

The subsoil figures are given for the whole pass (drawing the fields and the soil included) and
for the stepping alone (the pass minus building the twin with the same arguments), in wall-clock and
in CPU time of this process: on a shared machine the CPU time is what one core delivers. BLAS runs
on one thread (``OPENBLAS_NUM_THREADS=1`` unless set), so "one core" is what is measured.

The 10x targets are judged on CPU time (what one core delivers, whatever else runs on a shared
machine); the 1e7 target at batch 1000 on wall-clock time (the kernel and the field drawing use both
cores there), so each line also prints the load average before and after its measurement.

Run: ``.venv/bin/python benchmarks/sim_throughput.py`` (a few minutes: the reference at batch 1000
is slow); ``--reps N`` repetitions (default 3); ``--batch-1000`` only the kernel's batch-of-1000 pass,
``--reps`` times, in wall-clock time (for a quiet moment of the machine); ``--python-control`` the older
comparison (about half a minute); ``--profile`` prints a cProfile of the kernel's pass at batch 20 and
1000 (CPU time, one thread, by own time) instead.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import control  # noqa: E402
import numpy as np  # noqa: E402

from subsoil.commands._controllers import controller_from_arg  # noqa: E402
from subsoil.machine import load_machine  # noqa: E402
from subsoil.plant.field import load_field  # noqa: E402
from subsoil.sim import kernel as kmod  # noqa: E402
from subsoil.sim import trials  # noqa: E402
from subsoil.sim.closed_loop import run_pass  # noqa: E402
from subsoil.sim.settings import load_sim_settings  # noqa: E402
from subsoil.sim.twin import Twin  # noqa: E402

KERNELS = ("python", "compiled")
BATCHES = (1, 20, 1000)
TRIAL_SPEED, TRIAL_LENGTH, TRIAL_RUNS = 0.5, 70.0, 20  # subsoil trial's defaults: field A at 0.5 m/s, 70 m

SPEED, LENGTH = 0.5, 20.0  # m/s, m: 40 s of driving, 12 000 plant steps per field


def _setup():
    machine, field, settings = load_machine(), load_field("field-a"), load_sim_settings()
    ctrl, _ = controller_from_arg("p", machine, settings)
    return machine, field, settings, ctrl


def _pass(machine, field, settings, ctrl, batch: int):
    return run_pass(machine, field, ctrl, speed_m_s=SPEED, length_m=LENGTH, batch=batch, seed=1, settings=settings)


def subsoil_rate(batch: int) -> dict[str, float]:
    """Plant steps per second of the whole pass and of the stepping alone (wall and CPU), best of 2."""
    machine, field, settings, ctrl = _setup()
    best = None
    for _ in range(2):
        w0, c0 = time.perf_counter(), time.process_time()
        res = _pass(machine, field, settings, ctrl, batch)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        w0, c0 = time.perf_counter(), time.process_time()
        Twin(machine, field, speed_m_s=SPEED, length_m=LENGTH, batch=batch, seed=1, settings=settings)
        setup_wall, setup_cpu = time.perf_counter() - w0, time.process_time() - c0
        steps = (len(res.t_s) - 1) * settings.steps_per_control * batch
        out = {"wall": wall, "cpu": cpu, "setup_cpu": setup_cpu, "pass": steps / wall, "pass_cpu": steps / cpu,
               "step": steps / max(wall - setup_wall, 1e-9), "step_cpu": steps / max(cpu - setup_cpu, 1e-9)}
        best = out if best is None or out["cpu"] < best["cpu"] else best
    return best


def python_control_rate() -> tuple[float, float]:
    machine, field, settings = load_machine(), load_field("field-a"), load_sim_settings()
    hp = machine.hitch
    kp = 106.8  # V/m: the P design of the reconstructed GT at zeta 0.5 (subsoil design --controller p)
    twin = Twin(machine, field, speed_m_s=SPEED, length_m=LENGTH, batch=1, seed=1)
    n = int(LENGTH / SPEED * settings.plant_rate)
    t = np.arange(n) / settings.plant_rate
    ex = [twin.field_inputs(k) for k in range(n)]
    w = np.array([[e["w1"][0], e["dw1"][0], e["w2"][0], e["dw2"][0]] for e in ex]).T
    soil = np.array([e["soil"][0] for e in ex])
    vmax = hp.max_tool_speed / hp.height_per_volt

    def drive_acc(du, x0, x1):
        v = np.clip(hp.v_nominal + du, hp.v_min, hp.v_max)
        acc = -hp.tau * x1 + hp.k0k * (v - (hp.v_nominal + x0))
        if (x1 >= vmax and acc > 0) or (x1 <= -vmax and acc < 0):
            acc = 0.0  # flow limit
        return acc

    # The hitch's acceleration feeds the tractor directly, so it is a static block of its own: inside
    # the hitch's output function python-control would see an algebraic loop through the controller.
    hitch = control.nlsys(lambda _t, x, u, _p: [x[1], drive_acc(u[0], x[0], x[1])],
                          lambda _t, x, u, _p: hp.height_per_volt * np.array([x[0], x[1]]),
                          inputs=["du"], outputs=["alpha", "dalpha"], states=2, name="hitch")
    accel = control.nlsys(None, lambda _t, _x, u, _p: [hp.height_per_volt * drive_acc(
        u[0], u[1] / hp.height_per_volt, u[2] / hp.height_per_volt)],
        inputs=["du", "alpha", "dalpha"], outputs=["ddalpha"], name="accel")
    tractor = machine.tractor_model().state_space()
    ctrl = control.ss([], [], [], [[kp, -kp]], inputs=["r", "y_tool"], outputs=["du"], name="p")
    loop = control.interconnect(
        [hitch, accel, tractor, ctrl], inplist=["w1", "dw1", "w2", "dw2", "r", "f_s", "s_tool"],
        outlist=["tractor.y_tool"],
        connections=[["p.y_tool", "tractor.y_tool"], ["tractor.alpha", "hitch.alpha"],
                     ["tractor.dalpha", "hitch.dalpha"], ["tractor.ddalpha", "accel.ddalpha"],
                     ["accel.du", "p.du"], ["accel.alpha", "hitch.alpha"], ["accel.dalpha", "hitch.dalpha"],
                     ["hitch.du", "p.du"]])
    u = np.vstack([w, soil - soil[0], np.zeros(n), np.zeros(n)])
    t0 = time.perf_counter()
    control.input_output_response(loop, t, u, solve_ivp_method="RK45", t_eval=t)
    elapsed = time.perf_counter() - t0
    return n / elapsed, elapsed


def _cpu(fn) -> tuple[float, float, object]:
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.process_time() - c0, time.perf_counter() - w0, out


def _paired(run, reps: int) -> dict[str, dict[str, float]]:
    """Median CPU and wall seconds of ``run(kernel)`` for both kernels, interleaved (the order
    alternates between repetitions so drifts in the machine's load fall on both)."""
    times = {k: {"cpu": [], "wall": []} for k in KERNELS}
    for r in range(reps):
        for k in (KERNELS if r % 2 == 0 else KERNELS[::-1]):
            cpu, wall, _ = _cpu(lambda: run(k))
            times[k]["cpu"].append(cpu)
            times[k]["wall"].append(wall)
    return {k: {m: float(np.median(v)) for m, v in t.items()} for k, t in times.items()}


def kernel_against_reference(reps: int) -> None:
    machine, field, settings, ctrl = _setup()
    run_pass(machine, field, ctrl, speed_m_s=SPEED, length_m=1.0, batch=1, seed=1, kernel="compiled")  # load it
    rates, walls = {}, {}
    for batch in BATCHES:
        steps = (round(LENGTH / SPEED * settings.control_rate)) * settings.steps_per_control * batch
        load0 = os.getloadavg()[0]
        t = _paired(lambda k: run_pass(machine, field, ctrl, speed_m_s=SPEED, length_m=LENGTH, batch=batch,
                                       seed=1, settings=settings, kernel=k), reps)
        rates[batch] = {k: steps / t[k]["cpu"] for k in KERNELS}
        walls[batch] = steps / t["compiled"]["wall"]
        print(f"pass, batch {batch:4d} ({steps:.2e} plant steps, whole pass): reference {rates[batch]['python']:9.3g}"
              f" steps/s CPU ({t['python']['cpu']:.2f} s CPU, {t['python']['wall']:.2f} s wall), kernel "
              f"{rates[batch]['compiled']:9.3g} ({t['compiled']['cpu']:.3f} s CPU, {t['compiled']['wall']:.3f} s wall, "
              f"{kmod.set_threads(batch)} thread(s)): {rates[batch]['compiled'] / rates[batch]['python']:.1f}x CPU; "
              f"kernel {walls[batch]:.3g} steps/s wall; load average {load0:.2f} -> {os.getloadavg()[0]:.2f}")
    trial_field = load_field("field-a")
    reference_run_pass = trials.run_pass

    def trial(k):
        trials.run_pass = functools.partial(run_pass, kernel=k)
        try:
            return trials.run_trials(machine, trial_field, {"none": None}, speed_m_s=TRIAL_SPEED,
                                     length_m=TRIAL_LENGTH, runs=TRIAL_RUNS, seed=1, settings=settings)
        finally:
            trials.run_pass = reference_run_pass

    t = _paired(trial, reps)
    print(f"subsoil trial --runs {TRIAL_RUNS} (field A, {TRIAL_LENGTH:g} m), simulation: reference "
          f"{t['python']['cpu']:.2f} s CPU ({t['python']['wall']:.2f} s wall), kernel {t['compiled']['cpu']:.3f} s CPU "
          f"({t['compiled']['wall']:.3f} s wall): {t['python']['cpu'] / t['compiled']['cpu']:.1f}x")
    starts = cold_and_warm_start()
    print(f"kernel start in a fresh process (import numba + compile or load, and a 1 m pass): cold "
          f"{starts['cold']['cpu']:.2f} s CPU ({starts['cold']['wall']:.2f} s wall), warm {starts['warm']['cpu']:.2f} s CPU "
          f"({starts['warm']['wall']:.2f} s wall); reference 1 m pass in a fresh process {starts['python']['cpu']:.2f} s CPU")
    for k in KERNELS:
        print(f"peak memory (VmHWM), batch 1000 pass, kernel={k}: {peak_memory(k):.0f} MiB")
    for batch in (1, 20):
        ratio = rates[batch]["compiled"] / rates[batch]["python"]
        print(f"target batch {batch}: >= 10x the reference: {'met' if ratio >= 10 else 'NOT met'} ({ratio:.1f}x)")
    print(f"target batch 1000: >= 1e7 plant steps/s wall: {'met' if walls[1000] >= 1e7 else 'NOT met'} "
          f"({walls[1000]:.3g} wall, {rates[1000]['compiled']:.3g} CPU)")
    print(f"target trial simulation <= 0.2 s: {'met' if t['compiled']['cpu'] <= 0.2 else 'NOT met'} "
          f"({t['compiled']['cpu']:.3f} s CPU)")


_START = """
import json, sys, time
c0, w0 = time.process_time(), time.perf_counter()
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sim.closed_loop import run_pass
run_pass(load_machine(), load_field("field-a"), None, speed_m_s=0.5, length_m=1.0, seed=1, kernel=sys.argv[1])
print(json.dumps({"cpu": time.process_time() - c0, "wall": time.perf_counter() - w0}))
"""

_MEMORY = """
import sys
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sim.closed_loop import run_pass
run_pass(load_machine(), load_field("field-a"), None, speed_m_s=%r, length_m=%r, batch=1000, seed=1, kernel=sys.argv[1])
print([line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM")][0])
""" % (SPEED, LENGTH)


def cold_and_warm_start() -> dict[str, dict[str, float]]:
    """CPU and wall seconds of a fresh process's first compiled pass into an empty numba cache (cold)
    and again with that cache (warm), and of a reference pass for comparison."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label, kernel in (("cold", "compiled"), ("warm", "compiled"), ("python", "python")):
            done = subprocess.run([sys.executable, "-c", _START, kernel], env=env, capture_output=True, text=True,
                                  check=True)
            out[label] = json.loads(done.stdout.strip().splitlines()[-1])
    return out


def peak_memory(kernel: str) -> float:
    """Peak resident memory (MiB) of a fresh process running one batch-of-1000 pass."""
    done = subprocess.run([sys.executable, "-c", _MEMORY, kernel], capture_output=True, text=True, check=True)
    return int(done.stdout.strip().splitlines()[-1]) / 1024.0


def profile_kernel_pass() -> None:
    """cProfile of the kernel's whole pass at batch 20 and 1000, in CPU time and on one thread (the
    profiler sees only the calling thread), by own time: where a pass's time goes."""
    from subsoil.plant import terrain  # noqa: PLC0415
    from subsoil.sim import rng, twin  # noqa: PLC0415

    kmod.FIELDS_PER_THREAD = terrain._FIELDS_PER_THREAD = rng._FIELDS_PER_THREAD = 10**9
    twin._PREPARE_ON_THREADS = 10**9
    machine, field, settings, ctrl = _setup()
    for batch in (20, 1000):
        run = functools.partial(run_pass, machine, field, ctrl, speed_m_s=SPEED, length_m=LENGTH, batch=batch,
                                seed=1, settings=settings, kernel="compiled")
        run()  # imports, caches and the compiled kernel out of the way
        prof = cProfile.Profile(time.process_time)
        prof.runcall(run)
        print(f"--- kernel pass, batch {batch}, one thread, CPU time; load average {os.getloadavg()[0]:.2f}")
        pstats.Stats(prof).sort_stats("tottime").print_stats(16)


def batch_1000_wall(reps: int) -> None:
    """The batch-of-1000 pass of the kernel alone, ``reps`` times: wall and CPU seconds and the load
    average around each (the 1e7 target is wall-clock, so it wants a quiet machine)."""
    machine, field, settings, ctrl = _setup()
    run_pass(machine, field, ctrl, speed_m_s=SPEED, length_m=1.0, batch=1, seed=1, kernel="compiled")  # load it
    steps = (round(LENGTH / SPEED * settings.control_rate)) * settings.steps_per_control * 1000
    walls = []
    for _ in range(reps):
        load0 = os.getloadavg()[0]
        cpu, wall, _ = _cpu(lambda: run_pass(machine, field, ctrl, speed_m_s=SPEED, length_m=LENGTH, batch=1000,
                                             seed=1, settings=settings, kernel="compiled"))
        walls.append(wall)
        print(f"pass, batch 1000, kernel ({kmod.set_threads(1000)} threads): {wall:.3f} s wall, {cpu:.3f} s CPU: "
              f"{steps / wall:.3g} steps/s wall, {steps / cpu:.3g} CPU; load average {load0:.2f} -> "
              f"{os.getloadavg()[0]:.2f}")
    best, median = steps / min(walls), steps / float(np.median(walls))
    print(f"target batch 1000: >= 1e7 plant steps/s wall: {'met' if median >= 1e7 else 'NOT met'} "
          f"(median of {reps}: {median:.3g}; best {best:.3g})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", action="store_true",
                    help="cProfile the kernel's pass at batch 20 and 1000 (CPU time, one thread) instead")
    ap.add_argument("--python-control", action="store_true", help="the comparison with a python-control loop")
    ap.add_argument("--reps", type=int, default=3, help="paired repetitions per figure (default 3)")
    ap.add_argument("--batch-1000", action="store_true",
                    help="only the kernel's batch-of-1000 pass, --reps times, in wall-clock time")
    args = ap.parse_args()
    if args.batch_1000:
        batch_1000_wall(args.reps)
        return
    if args.profile:
        profile_kernel_pass()
        return
    if not args.python_control:
        kernel_against_reference(args.reps)
        return
    one = subsoil_rate(1)
    many = subsoil_rate(100)
    pc, tpc = python_control_rate()
    for name, r in (("one pass", one), ("batch of 100", many)):
        print(f"subsoil, {name + ':':14s} whole pass {r['pass']:10.0f} plant steps/s wall, {r['pass_cpu']:10.0f} CPU "
              f"({r['wall']:.1f} s wall, {r['cpu']:.1f} s CPU of which {r['setup_cpu']:.1f} s drawing the fields)")
        print(f"{'':24s} stepping   {r['step']:10.0f} plant steps/s wall, {r['step_cpu']:10.0f} CPU")
    print(f"python-control loop:     {pc:12.0f} plant steps/s  ({tpc:.1f} s)")
    print(f"ratio batch / python-control: whole pass {many['pass'] / pc:.0f}x, stepping {many['step'] / pc:.0f}x; "
          f"one pass / python-control: {one['pass'] / pc:.0f}x")
    for label, rate in (("whole pass", many["pass"]), ("stepping", many["step"])):
        print(f"target ({label}, wall): batch >= 1e6 steps/s: {'met' if rate >= 1e6 else 'NOT met'}; "
              f">= 100x python-control: {'met' if rate >= 100 * pc else 'NOT met'}")


if __name__ == "__main__":
    main()
