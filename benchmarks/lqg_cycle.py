"""The LQG with preview's compute per control cycle: what `subsoil run --controller lqg` spends each 30 Hz
cycle on the estimator (the Kalman update on the cycle's readings and the prediction) and the law.

For each of the paper's trials (field A at 0.5 m/s, field B at 6 km/h) the LQG is designed as
``subsoil trial --controller lqg`` designs it (the estimation preset's inputs and the wheel's error
identified on that field) and driven over a pass of the twin (one field, ``subsoil.sim.trials.run_trial``);
every call of its ``observe`` (the readings into the filter) and ``step`` (the law, then the prediction)
is timed with ``time.perf_counter`` and a cycle's compute is the sum of its two calls. Printed per
field: the model's states, cycles, p50 / p99 / max of a cycle's compute, and the target (p99 <= 5 ms on
this machine) met or not from that measurement. ``--estimation NAME`` times another estimation
preset (e.g. ``earlier``), ``--length`` the pass (default 40 m).

Run: ``.venv/bin/python benchmarks/lqg_cycle.py`` (about half a minute). It times wall-clock calls, so
it wants a quiet machine; the load average before and after is printed.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from subsoil.controllers.factory import from_json  # noqa: E402
from subsoil.controllers.lqg import EstimatorLoop  # noqa: E402
from subsoil.design.lqg import design_lqg  # noqa: E402
from subsoil.estimation.settings import load_estimation  # noqa: E402
from subsoil.machine import load_machine  # noqa: E402
from subsoil.plant.field import load_field  # noqa: E402
from subsoil.sim.paper import load_paper_trials  # noqa: E402
from subsoil.sim.settings import load_sim_settings  # noqa: E402
from subsoil.sim.trials import run_trial  # noqa: E402

TARGET_MS = 5.0  # a cycle's compute, p99, at 30 Hz


class _Timed:
    """Wraps ``EstimatorLoop.observe`` and ``step`` and keeps each call's wall time, in call order."""

    def __init__(self):
        self.calls: list[tuple[str, float]] = []
        self._orig = {name: getattr(EstimatorLoop, name) for name in ("observe", "step")}

    def __enter__(self):
        for name, fn in self._orig.items():
            def timed(loop, *a, _fn=fn, _name=name, **k):
                t = time.perf_counter()
                out = _fn(loop, *a, **k)
                self.calls.append((_name, time.perf_counter() - t))
                return out
            setattr(EstimatorLoop, name, timed)
        return self

    def __exit__(self, *exc):
        for name, fn in self._orig.items():
            setattr(EstimatorLoop, name, fn)

    def cycles_ms(self) -> np.ndarray:
        """A cycle's compute: each ``step`` with the ``observe`` calls since the last one."""
        out, pending = [], 0.0
        for name, dt in self.calls:
            pending += dt
            if name == "step":
                out.append(pending)
                pending = 0.0
        return 1e3 * np.asarray(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimation", default="default", help="estimation preset (default %(default)s)")
    ap.add_argument("--length", type=float, default=40.0, help="pass length, m (default %(default)s)")
    args = ap.parse_args()
    machine, settings = load_machine(), load_sim_settings()
    trials = load_paper_trials()
    print(f"lqg_cycle: estimation preset {args.estimation}, {args.length:g} m passes, "
          f"load average {os.getloadavg()[0]:.2f}")
    met = True
    for name in ("field-a", "field-b"):
        speed = next(t.speed_m_s for t in trials.values() if t.field == name)
        est = load_estimation(args.estimation, field=name)
        obj = design_lqg(machine, load_field(name), speed_m_s=speed, fs=settings.control_rate,
                         setpoint_m=settings.setpoint_depth, computation_delay=settings.computation_delay,
                         estimation=est)
        loop = from_json(obj)
        with _Timed() as timer:
            run_trial(machine, load_field(name), loop, speed_m_s=speed, length_m=args.length, runs=1, seed=1,
                      settings=settings, estimation=est)
        ms = timer.cycles_ms()[1:]  # the first cycle sets the filter up
        p99 = float(np.percentile(ms, 99))
        met &= p99 <= TARGET_MS
        print(f"{name} at {speed:g} m/s: {loop.model.n} states, {ms.size} cycles, compute per cycle "
              f"p50 {np.median(ms):.2f} ms, p99 {p99:.2f} ms, max {ms.max():.2f} ms")
    print(f"target compute per cycle p99 <= {TARGET_MS:g} ms: {'met' if met else 'NOT met'}; "
          f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
