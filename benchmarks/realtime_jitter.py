"""Real-time jitter of ``subsoil run``'s loop: the twin at 30 Hz for 60 s on the wall clock.

Target (issue #7): zero overruns and p99 wake-up jitter under 2 ms on an idle machine. The run logs
every cycle to a temporary run log, so the commit thread's cost is included.

    .venv/bin/python benchmarks/realtime_jitter.py [--duration S] [--rate HZ] [--controller FILE|none]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

from subsoil.commands.run import _build_controller, _controller_json
from subsoil.controllers.safety import SafetySupervisor
from subsoil.hardware.loop import ControlLoop, realtime_scheduling
from subsoil.hardware.settings import load_realtime
from subsoil.hardware.sim import SimBackend
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.runlog import RunLogWriter
from subsoil.sim.twin import Twin


def main() -> None:
    rt = load_realtime()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=rt.loop.rate)
    ap.add_argument("--controller", default="none")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--priority", type=int, default=rt.loop.realtime_priority,
                    help="SCHED_FIFO priority (0: normal scheduling)")
    args = ap.parse_args()
    machine = load_machine()
    twin = Twin(machine, load_field("field-a"), speed_m_s=rt.sim.speed,
                length_m=rt.sim.speed * (args.duration + 1.0), seed=args.seed)
    backend = SimBackend(twin, 1.0 / args.rate)
    controller = _build_controller(_controller_json(args.controller, None), machine, args.rate)
    # real-time scheduling before the log's commit thread exists, so it inherits it (a normal-priority
    # thread holding the GIL would otherwise stall the loop: priority inversion)
    with tempfile.TemporaryDirectory() as tmp, realtime_scheduling(args.priority) as scheduling:
        with RunLogWriter(os.path.join(tmp, "bench.sqlite"), meta={"benchmark": "realtime_jitter"}) as log:
            loop = ControlLoop(backend, controller, backend.conversion(),
                               SafetySupervisor(rt.safety, hold_command_v=machine.hitch.v_nominal),
                               rate_hz=args.rate, setpoint_m=rt.loop.setpoint_depth, log=log,
                               busy_wait_s=rt.loop.busy_wait, gc_slack_s=rt.loop.gc_slack,
                               gc_full_every=rt.loop.gc_full_every)
            t0 = time.monotonic()
            stats = loop.run(duration_s=args.duration)
            wall = time.monotonic() - t0
    s = stats.summary()
    out = {k: s[k] for k in ("cycles", "overruns", "skipped_slots", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms",
                             "compute_p99_ms")}
    out.update(rate_hz=args.rate, duration_s=args.duration, wall_s=wall, controller=args.controller, scheduling=scheduling,
               faults=len(s["faults"]), cpus=os.cpu_count(), load_avg_1min=os.getloadavg()[0])
    print(json.dumps(out, indent=2))
    ok = out["overruns"] == 0 and out["jitter_p99_ms"] < 2.0
    print(f"target (0 overruns, p99 < 2 ms): {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
