"""``subsoil run``: the depth controller in real time against the twin, a tractor, or a log.

The machine is a backend of :mod:`subsoil.hardware.registry` (sim, isobus, analog, replay): this
command parses the options, builds the backend through the registry, runs the loop and prints.

Examples::

    subsoil run --controller ctrl.json --duration 60 --log run.sqlite            # twin, real time
    subsoil run --controller none --fast --duration 120 --log sim.sqlite --json   # twin, flat out
    subsoil run --fast --command-link isobus --sensor-link can --sensors rig-can  # twin as the rig's machine
    subsoil run --backend isobus --interface virtual --controller ctrl.json --duration 10
    subsoil run --backend isobus --interface socketcan --channel can0 --sensors my-sensors.toml
    subsoil run --backend analog --sensors my-iio-sensors.toml --controller ctrl.json
    subsoil run --backend replay --replay sim.sqlite --controller other.json     # offline what-if
    subsoil run --controller pidf --display --duration 600   # operator page at http://127.0.0.1:8642/
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import math
import signal
import sys
import threading
import time
from array import array
from pathlib import Path

from ..config import default_preset
from ..errors import ConfigError, DataError, SpecError
from ..hardware.registry import BACKENDS, COMMAND_LINKS, INTERFACES, SENSOR_LINKS, RunOptions
from ._common import add_json, add_preset, check_positive, emit, progress, seed_number


def register(sub) -> None:
    p = sub.add_parser("run", help="run a depth controller in real time (sim, ISOBUS, analogue valve or replay)")
    p.add_argument("--backend", choices=tuple(BACKENDS), default="sim",
                   help="machine to drive: " + "; ".join(f"{e.name}: {e.help}" for e in BACKENDS.values())
                        + " (default sim)")
    p.add_argument("--controller", default=None, metavar="none|p|lead|pid|pidf|FILE.json",
                   help="controller JSON from 'subsoil design', a type designed now with the paper's specs, or "
                        "'none' to hold the nominal set point (default none; replay: the log's own)")
    p.add_argument("--interface", choices=INTERFACES, default=None,
                   help="python-can interface of the isobus backend (default virtual: a simulated tractor ECU "
                        "in this process; slcan: a serial CAN adapter, e.g. the rig's)")
    p.add_argument("--channel", default=None, metavar="NAME",
                   help="CAN channel (default: 'subsoil' virtual, can0 socketcan; slcan: the serial port)")
    p.add_argument("--sensors", default=None, metavar="NAME|FILE",
                   help="sensors preset of the machine's sensors (isobus on a real bus, analog; sim with "
                        "--sensor-link can: the channels its sensor module carries)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="control rate (default: the controller's fs, else the realtime preset)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="run length in seconds (default 60; replay: the whole log)")
    p.add_argument("--log", default=None, metavar="FILE",
                   help="run log to write (default subsoil-run-<UTC time>.sqlite; 'none' for no log)")
    p.add_argument("--setpoint", type=float, default=None, metavar="M", help="depth set point in m (default preset)")
    p.add_argument("--field", default=None, metavar="NAME|FILE",
                   help=f"field preset of the sim backend (default {default_preset('field')})")
    p.add_argument("--speed", type=float, default=None, metavar="M/S", help="forward speed of the sim backend")
    p.add_argument("--seed", type=seed_number, default=None, help="sim backend: repeat a field (default fresh, logged)")
    p.add_argument("--fast", action="store_true", help="sim: run faster than real time (virtual clock)")
    p.add_argument("--command-link", default=None, choices=COMMAND_LINKS,
                   help="sim: how the twin's hitch gets the command: direct (an analogue valve, the default) or "
                        "isobus (an ISOBUS tractor: the hitch command message every 100 ms, in 0.4 %% steps)")
    p.add_argument("--sensor-link", default=None, choices=SENSOR_LINKS,
                   help="sim: how the twin's sensors reach the loop: direct (read every cycle, the default) or can "
                        "(the --sensors preset's CAN channels as its sensor module sends them: every DBC cycle time, "
                        "20 ms, in the DBC signal's steps, held until the next frame)")
    p.add_argument("--replay", default=None, metavar="LOG", help="replay backend: the run log to feed back")
    p.add_argument("--realtime", default="default", metavar="NAME|FILE", help="realtime preset (loop, safety, bus)")
    p.add_argument("--force", action="store_true",
                   help="sim and replay only: run a controller whose loop around this machine's hitch is unstable")
    p.add_argument("--prescription", default=None, metavar="FILE",
                   help="follow a prescription of 'subsoil prescribe' by position (its GeoPackage, shapefile, TASKDATA "
                        "folder or products folder): the set point ramps to each zone's working depth (bending into and out "
                        "of each ramp); a PID adds the command that moves the machine's hitch along it")
    # the live operator page (subsoil.display)
    p.add_argument("--display", action=argparse.BooleanOptionalAction, default=None,
                   help="serve the live operator page (readings, last minute, track, raise/hold/auto/stop) on "
                        "127.0.0.1 (default: on when standard output is a terminal)")
    p.add_argument("--display-port", type=int, default=None, metavar="PORT",
                   help="TCP port of the page (default the display preset's, 8642; 0: any free port, printed)")
    p.add_argument("--display-bind", default=None, metavar="ADDRESS",
                   help="listen on ADDRESS instead of 127.0.0.1 (the page has no authentication: whoever reaches "
                        "ADDRESS can raise or stop the hitch)")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)


# --- building the pieces ---------------------------------------------------------------------------
def _controller_json(arg: str | None, machine) -> dict | None:
    """The controller JSON of ``--controller`` (None when not given: the backend chooses)."""
    if arg is None:
        return None
    if arg == "none":
        return {"type": "none"}
    from ._controllers import DESIGN_TYPES, design_for_machine  # noqa: PLC0415

    if arg in DESIGN_TYPES:  # designed now on the machine's reduced model with the paper's specs
        from ..sim.settings import load_sim_settings  # noqa: PLC0415

        return design_for_machine(arg, machine, load_sim_settings())
    from ..lti import read_json  # noqa: PLC0415 (python-control when a file is read, not at start-up)

    path = Path(arg)
    if not path.is_file():
        raise DataError(f"--controller: {arg!r} is neither none, {', '.join(DESIGN_TYPES)} nor a controller JSON file")
    obj = read_json(path, "controller")
    if not isinstance(obj, dict) or "type" not in obj:
        raise DataError(f"{path}: not a controller JSON (no 'type')")
    return obj


def _build_controller(obj: dict | None, machine, rate_hz: float):
    hp = machine.hitch
    if obj is None or obj.get("type") == "none":
        from ..controllers.none import NoController  # noqa: PLC0415

        return NoController(rate_hz, v_min=hp.v_min, v_max=hp.v_max, v_nominal=hp.v_nominal)
    from ..controllers.factory import from_json  # noqa: PLC0415

    return from_json(obj)


def _default_log() -> str:
    return f"subsoil-run-{_dt.datetime.now(_dt.timezone.utc).strftime('%Y%m%dT%H%M%SZ')}.sqlite"


class _Display:
    """Live terminal view (rich) of depth, set point, command and faults, refreshed a few times a second."""

    def __init__(self, rate_hz: float, backend: str) -> None:
        from rich.live import Live  # noqa: PLC0415

        self.every = max(1, int(rate_hz / 4))  # ~4 refreshes per second keep the loop's jitter down
        self.backend = backend
        self.live = Live(self._table(None), auto_refresh=False, transient=False)

    def _table(self, rec):
        from rich.table import Table  # noqa: PLC0415

        t = Table(title=f"subsoil run ({self.backend})", show_header=True)
        for col in ("t (s)", "mode", "depth (mm)", "set point (mm)", "command (V)", "faults"):
            t.add_column(col)
        if rec is not None:
            d = "-" if not math.isfinite(rec.depth_m) else f"{rec.depth_m * 1e3:.1f}"
            cmd = "stopped" if rec.command_v is None else f"{rec.command_v:.3f}"
            t.add_row(f"{rec.t_s:.2f}", rec.mode, d, f"{rec.setpoint_m * 1e3:.1f}", cmd, rec.verdict.fault_text or "-")
        return t

    def __call__(self, rec) -> None:
        if rec.k % self.every == 0 or rec.verdict.raised or rec.verdict.cleared:
            self.live.update(self._table(rec), refresh=True)


def run(args) -> int:
    # what has been opened is closed in reverse order, however the run ends
    with contextlib.ExitStack() as stack:
        return _run(args, stack)


_OPTION_NAMES = ("rate", "duration", "setpoint", "field", "speed", "seed", "fast", "command_link", "sensor_link",
                 "replay", "interface", "channel", "sensors")


def _options(args, controller: dict | None) -> RunOptions:
    return RunOptions(controller=controller, **{k: getattr(args, k) for k in _OPTION_NAMES})


def _run(args, stack: contextlib.ExitStack) -> int:
    from ..controllers.safety import SafetySupervisor  # noqa: PLC0415
    from ..hardware.loop import ControlLoop, realtime_scheduling  # noqa: PLC0415
    from ..hardware.registry import RunContext, check_options, open_backend  # noqa: PLC0415
    from ..hardware.settings import load_realtime  # noqa: PLC0415
    from ..machine import load_machine  # noqa: PLC0415
    from ..runlog import RunLogWriter  # noqa: PLC0415

    for value, name, unit in ((args.rate, "rate", "Hz"), (args.duration, "duration", "s"),
                              (args.setpoint, "setpoint", "m"), (args.speed, "speed", "m/s")):
        check_positive(f"--{name}", value, unit, error=ConfigError)
    # an option the backend would ignore is refused before any work (presets, designing a controller)
    check_options(args.backend, _options(args, None))
    rt = load_realtime(args.realtime)
    if args.setpoint is not None and args.setpoint >= rt.safety.depth_max:
        # the supervisor would call every reading at that depth a sensor fault (and the twin diverges)
        raise SpecError(f"--setpoint {args.setpoint:g} m must be shallower than the safety limit depth_max "
                        f"{rt.safety.depth_max:g} m (realtime preset), which takes deeper readings for a sensor fault")
    page_wanted = _check_display_options(args)
    if args.force and args.backend in ("isobus", "analog"):
        raise SpecError(f"--force is for the twin (sim, replay): --backend {args.backend} drives a real hitch, "
                        "which never gets a controller whose loop fails the check")
    machine = load_machine(args.preset)
    granted: list = []

    def enter_scheduling(realtime: bool = True) -> None:
        # before any thread of the run exists (log commit, ISOBUS sender and notifier): threads inherit
        # the policy, and a normal-priority thread holding the GIL would stall the real-time loop
        if not granted:
            granted.append(stack.enter_context(realtime_scheduling(rt.loop.realtime_priority) if realtime
                                               else contextlib.nullcontext("virtual clock")))

    ctx = RunContext(machine=machine, realtime=rt, stack=stack, before_threads=enter_scheduling,
                     progress=lambda text: progress(args, text))
    built = open_backend(args.backend, _options(args, _controller_json(args.controller, machine)), ctx)
    backend, rate, setpoint, clock = built.backend, built.rate_hz, built.setpoint_m, built.virtual_clock
    check_positive("--rate", rate, "Hz", error=ConfigError)
    controller = _build_controller(built.controller, machine, rate)
    if built.controller is not None:  # before the first command: the loop it would close must be stable
        from ..design.loop_check import check_loop, refuse_unsafe  # noqa: PLC0415

        refuse_unsafe(check_loop(built.controller, machine), "--controller", force=args.force)
    follower = _follower(args, built, machine, rt, rate) if args.prescription else None
    supervisor = SafetySupervisor(rt.safety, hold_command_v=machine.hitch.v_nominal)

    enter_scheduling(built.realtime)
    scheduling = granted[0]
    log_path = None if args.log == "none" else (args.log or _default_log())
    log = None
    if log_path:
        log = RunLogWriter(log_path, meta={"machine_preset": args.preset, "controller": built.controller,
                                           "realtime_preset": args.realtime, **built.meta},
                           commit_interval_s=rt.log.commit_interval)
        stack.callback(log.close)
    display = page = None
    last: dict = {"t_s": 0.0, "command_v": None}
    # the measured depth of the cycles in auto after the settling time, for the summary's figures: 8 bytes
    # a cycle (a day at 30 Hz is 20 MB), nothing kept of the cycles the figures leave out
    from ..sim.settings import load_sim_settings  # noqa: PLC0415

    settle_s = load_sim_settings().settle_time
    depths = array("d")

    def on_cycle(rec) -> None:
        last["t_s"], last["command_v"] = rec.t_s, rec.command_v
        if follower is not None:
            follower.record(rec)
        if rec.mode == "auto" and rec.t_s >= settle_s and math.isfinite(rec.depth_m):
            depths.append(rec.depth_m)
        if display is not None:
            display(rec)
        if page is not None:
            page.push(rec)  # one non-blocking write: the page's own process does the rest

    if sys.stdout.isatty() and not args.json:
        display = _Display(rate, args.backend)
    loop = ControlLoop(backend, controller, built.conversion, supervisor, rate_hz=rate, setpoint_m=setpoint, log=log,
                       clock=clock or time.monotonic, sleep=clock.sleep if clock else time.sleep,
                       busy_wait_s=0.0 if clock else rt.loop.busy_wait,
                       on_cycle=on_cycle, gc_slack_s=0.0 if clock else rt.loop.gc_slack,
                       gc_full_every=rt.loop.gc_full_every, setpoint_of=follower,
                       feedforward=_feedforward(follower, controller, machine))
    if display is not None or page_wanted:  # operator override: keyboard next to the live view, and the page
        from ..hardware.operator import HELP, OperatorKeys  # noqa: PLC0415

        keys = OperatorKeys(supervisor, rt.safety.raise_command, lambda: last["command_v"], loop.stop,
                            on_event=(lambda key, text: log.event(last["t_s"], "operator", text)) if log else None)
        if display is not None and keys.start():
            stack.callback(keys.stop)
            progress(args, f"subsoil run: {HELP}")
        if page_wanted:
            page = _open_page(args, rate, controller, keys, built.controller)
            if page is not None:
                stack.callback(page.stop)
    # Ctrl-C or SIGTERM: finish the cycle, stop commanding, close the log (the loop's finally does the first two)
    interrupted = threading.Event()
    old_handlers: dict = {}
    if threading.current_thread() is threading.main_thread():
        def _on_signal(signum, frame):
            interrupted.set()
            loop.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, _on_signal)
    try:
        if log is not None:
            log.event(0.0, "start", {"backend": args.backend, "rate_hz": rate, "scheduling": scheduling})
        if display is not None:
            display.live.start()
        stats = loop.run(duration_s=built.duration_s)
    finally:
        if page is not None:  # before the log closes: no action from the page may come after it
            page.stop()
        if display is not None:
            display.live.stop()
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
        backend.close()
        if log is not None:
            log.event(last["t_s"], "stop", {"interrupted": interrupted.is_set()})
            log.close()
    summary = stats.summary()
    summary.update(log=log_path, backend=args.backend, rate_hz=rate, interrupted=interrupted.is_set(),
                   scheduling=scheduling)
    summary.update(built.report())
    # with a prescription the set point moves: its figures are the depth's error against it, not these
    summary["depth"] = _depth_figures(depths, setpoint, settle_s) if follower is None else None
    if follower is not None:
        summary["prescription"] = {**follower.report(), "feedforward": loop.feedforward is not None}
    emit(args, summary, _text(summary, args.backend, rate, log_path))
    return 130 if interrupted.is_set() else 0


def _check_display_options(args) -> bool:
    """Whether the run serves the operator page; refuses a port or address given with ``--no-display``."""
    given = [o for o, v in (("--display-port", args.display_port), ("--display-bind", args.display_bind))
             if v is not None]
    if args.display is False and given:
        raise ConfigError(f"{given[0]} is for the operator page, which --no-display turns off")
    if args.display_port is not None and not 0 <= args.display_port <= 65535:
        raise ConfigError(f"--display-port must be 0-65535, got {args.display_port}")
    if args.display is None:
        return bool(given) or (sys.stdout.isatty() and not args.json)
    return args.display


def _open_page(args, rate: float, controller, keys, controller_json: dict | None):
    from ..display.page import LOCALHOST, OperatorPage  # noqa: PLC0415

    host = args.display_bind or LOCALHOST
    if host != LOCALHOST:
        progress(args, f"subsoil run: warning: the operator page listens on {host}: it has no authentication, "
                       "so anyone who can reach that address can raise, hold or stop the hitch")
    from ..errors import HardwareError  # noqa: PLC0415

    kind = (controller_json or {"type": "none"}).get("type")
    try:
        page = OperatorPage(rate_hz=rate, controller=controller, operator=keys, host=host, port=args.display_port,
                            info={"backend": args.backend, "controller": kind})
    except HardwareError as exc:
        if args.display or args.display_port is not None or args.display_bind is not None:
            raise  # asked for: the run does not start without it
        progress(args, f"subsoil run: warning: {exc}; running without the page (the terminal view and keys work)")
        return None
    progress(args, f"subsoil run: operator page at {page.url}")
    return page


def _feedforward(follower, controller, machine):
    """The prescription's set-point feed-forward (the identified hitch's inverse) for a controller that takes
    one (a PID); None without a prescription."""
    if follower is None or not getattr(controller, "accepts_feedforward", False):
        return None
    from ..controllers.feedforward import SetpointFeedForward  # noqa: PLC0415

    return SetpointFeedForward.of_hitch(machine.hitch)


def _follower(args, built, machine, rt, rate: float):
    """The set-point provider of ``--prescription``: refused without a controller, or (sim, whose positions'
    UTM zone is known before the run) in another CRS than the run's."""
    from ..prescription.follow import check_crs, load_follower  # noqa: PLC0415
    from ..sim.settings import load_sim_settings  # noqa: PLC0415

    if (built.controller or {"type": "none"}).get("type") == "none":
        raise SpecError("--prescription needs a depth controller (--controller TYPE|FILE): 'none' holds the hitch "
                        "where it is")
    follower = load_follower(args.prescription, machine=machine, setpoint_m=built.setpoint_m, rate_hz=rate,
                             settle_s=load_sim_settings().settle_time, fixes_at_tine=args.backend == "sim")
    if args.backend == "sim":
        from ..runlog.gnss import utm_crs  # noqa: PLC0415

        check_crs(follower.zones, utm_crs(rt.sim.origin_lat, rt.sim.origin_lon))
    return follower


def _depth_figures(depths: array, setpoint_m: float, after_s: float) -> dict | None:
    """Range, robust range (1-99 %), SD and mean error of the measured depths (m) of the cycles in auto
    after ``after_s``, as the trials score them; None with fewer than two."""
    import numpy as np  # noqa: PLC0415

    d = np.frombuffer(depths, float)
    if d.size < 2:
        return None
    lo, hi = np.percentile(d, [1, 99])
    return {"after_s": after_s, "cycles": int(d.size), "range_m": float(d.max() - d.min()),
            "robust_range_m": float(hi - lo), "std_m": float(d.std()), "mean_error_m": float(d.mean() - setpoint_m)}


def _text(summary: dict, backend: str, rate: float, log_path: str | None) -> str:
    """The human summary of a run."""
    lines = [f"subsoil run ({backend}) at {rate:g} Hz: {summary['cycles']} cycles, {summary['overruns']} overruns, "
             f"jitter p99 {summary['jitter_p99_ms']:.3f} ms" if summary["jitter_p99_ms"] is not None else
             f"subsoil run ({backend}): no cycles"]
    if summary.get("auto_cycles"):
        lines.append(f"  in auto {summary['auto_cycles']} cycles, the command at the controller's limits in "
                     f"{summary['command_saturated_cycles']} of them")
    for f in summary["faults"]:
        cleared = "still active" if f["cleared_t_s"] is None else f"cleared at {f['cleared_t_s']:.2f} s"
        lines.append(f"  fault {f['kind']} at {f['t_s']:.2f} s: {f['reason']} ({cleared})")
    d = summary.get("depth")
    if d:
        lines.append(f"  measured depth in auto after {d['after_s']:g} s ({d['cycles']} cycles): range "
                     f"{1e3 * d['range_m']:.1f} mm, robust range {1e3 * d['robust_range_m']:.1f} mm, sd "
                     f"{1e3 * d['std_m']:.1f} mm, mean {1e3 * d['mean_error_m']:+.1f} mm from the set point")
    p = summary.get("prescription")
    if p and p["error_measured"]["all"]:
        e = p["error_measured"]["all"]
        lines.append(f"  prescription {p['source']}: {p['zones']} zones at {', '.join(f'{d:g}' for d in p['depths_m'])} m; "
                     f"measured depth - set point: range {1e3 * e['range_m']:.1f} mm, sd {1e3 * e['std_m']:.1f} mm, "
                     f"mean {1e3 * e['mean_m']:+.1f} mm; "
                     + ("the hitch's inverse fed forward" if p["feedforward"] else "no feed-forward (the controller takes none)"))
    if "replay" in summary:
        r = summary["replay"]
        lines.append(f"  replay: {r['identical']} of {r['commands']} commands identical to the log "
                     f"(max difference {r['max_abs_difference_v']:.3g} V)")
    lines.append(f"  log: {log_path or 'none'}")
    return "\n".join(lines)
