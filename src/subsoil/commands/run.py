"""``subsoil run``: the depth controller in real time against the twin, a tractor over ISOBUS, or a log.

Examples::

    subsoil run --controller ctrl.json --duration 60 --log run.sqlite            # twin, real time
    subsoil run --controller none --fast --duration 120 --log sim.sqlite --json   # twin, flat out
    subsoil run --backend isobus --interface virtual --controller ctrl.json --duration 10
    subsoil run --backend replay --replay sim.sqlite --controller other.json     # offline what-if
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataError, SpecError
from ..lti import read_json
from ._common import add_json, add_preset, check_positive, emit, progress, seed_number

BACKENDS = ("sim", "isobus", "replay")
INTERFACES = ("virtual", "socketcan")


def register(sub) -> None:
    p = sub.add_parser("run", help="run a depth controller in real time (sim, ISOBUS or replay backend)")
    p.add_argument("--backend", choices=BACKENDS, default="sim", help="machine to drive (default sim)")
    p.add_argument("--controller", default=None, metavar="none|p|lead|pid|pidf|FILE.json",
                   help="controller JSON from 'subsoil design', a type designed now with the paper's specs, or "
                        "'none' to hold the nominal set point (default none; replay: the log's own)")
    p.add_argument("--interface", choices=INTERFACES, default=None,
                   help="python-can interface of the isobus backend (default virtual: a simulated tractor ECU)")
    p.add_argument("--channel", default=None, metavar="NAME", help="CAN channel (default: 'subsoil' virtual, can0)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="control rate (default: the controller's fs, else the realtime preset)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="run length in seconds (default 60; replay: the whole log)")
    p.add_argument("--log", default=None, metavar="FILE",
                   help="run log to write (default subsoil-run-<UTC time>.sqlite; 'none' for no log)")
    p.add_argument("--setpoint", type=float, default=None, metavar="M", help="depth set point in m (default preset)")
    p.add_argument("--field", default=None, metavar="NAME|FILE", help="field preset of the sim backend (default field-a)")
    p.add_argument("--speed", type=float, default=None, metavar="M/S", help="forward speed of the sim backend")
    p.add_argument("--seed", type=seed_number, default=None, help="sim backend: repeat a field (default fresh, logged)")
    p.add_argument("--fast", action="store_true", help="sim: run faster than real time (virtual clock)")
    p.add_argument("--replay", default=None, metavar="LOG", help="replay backend: the run log to feed back")
    p.add_argument("--realtime", default="default", metavar="NAME|FILE", help="realtime preset (loop, safety, bus)")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)


# --- building the pieces ---------------------------------------------------------------------------
def _controller_json(arg: str | None, fallback: dict | None, machine=None) -> dict | None:
    if arg is None:
        return fallback
    if arg == "none":
        return {"type": "none"}
    from ._controllers import DESIGN_TYPES, design_for_machine  # noqa: PLC0415

    if arg in DESIGN_TYPES:  # designed now on the machine's reduced model with the paper's specs
        from ..sim.settings import load_sim_settings  # noqa: PLC0415

        return design_for_machine(arg, machine, load_sim_settings())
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
    try:
        from ..controllers.factory import from_json  # noqa: PLC0415
    except ImportError as exc:
        raise ConfigError(f"controller JSON needs subsoil.controllers.factory, which is not available ({exc})") from None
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


# options that only one backend reads: given to another they would be silently ignored
# (unset is None, or False for a switch)
_BACKEND_OPTIONS = {"--field": ("field", "sim"), "--speed": ("speed", "sim"), "--seed": ("seed", "sim"),
                    "--fast": ("fast", "sim"), "--replay": ("replay", "replay"), "--channel": ("channel", "isobus"),
                    "--interface": ("interface", "isobus")}


def _check_backend_options(args) -> None:
    for flag, (attr, backend) in _BACKEND_OPTIONS.items():
        value = getattr(args, attr)
        given = value is True if isinstance(value, bool) else value is not None
        if given and args.backend != backend:
            raise ConfigError(f"{flag} applies to --backend {backend} only, not {args.backend}")


def _run(args, stack: contextlib.ExitStack) -> int:
    from ..controllers.safety import SafetySupervisor  # noqa: PLC0415
    from ..hardware.loop import ControlLoop, VirtualClock, realtime_scheduling  # noqa: PLC0415
    from ..hardware.settings import load_realtime  # noqa: PLC0415
    from ..machine import load_machine  # noqa: PLC0415
    from ..runlog import RunLogWriter  # noqa: PLC0415

    for value, name, unit in ((args.rate, "rate", "Hz"), (args.duration, "duration", "s"),
                              (args.setpoint, "setpoint", "m"), (args.speed, "speed", "m/s")):
        check_positive(f"--{name}", value, unit, error=ConfigError)
    _check_backend_options(args)
    rt = load_realtime(args.realtime)
    if args.setpoint is not None and args.setpoint >= rt.safety.depth_max:
        # the supervisor would call every reading at that depth a sensor fault (and the twin diverges)
        raise SpecError(f"--setpoint {args.setpoint:g} m must be shallower than the safety limit depth_max "
                        f"{rt.safety.depth_max:g} m (realtime preset), which takes deeper readings for a sensor fault")
    machine = load_machine(args.preset)
    meta_extra: dict = {"backend": args.backend, "realtime_preset": args.realtime}
    realtime = not (args.backend == "replay" or (args.backend == "sim" and args.fast))
    granted: list = []

    def enter_realtime() -> None:
        # before any thread of the run exists (log commit, ISOBUS sender and notifier): threads inherit
        # the policy, and a normal-priority thread holding the GIL would stall the real-time loop
        if not granted:
            granted.append(stack.enter_context(realtime_scheduling(rt.loop.realtime_priority) if realtime
                                               else contextlib.nullcontext("virtual clock")))
    virtual_clock = None

    if args.backend == "replay":
        if not args.replay:
            raise ConfigError("--backend replay needs --replay LOG")
        from ..hardware.replay import ReplayBackend  # noqa: PLC0415

        backend = ReplayBackend(args.replay)
        ctrl_obj = _controller_json(args.controller, backend.meta.get("controller"), machine)
        rate = backend.rate_hz()
        if args.rate is not None and abs(args.rate - rate) > 1e-9 * rate:
            # the log holds one reading per recorded cycle: another rate would pair them with the wrong times
            raise DataError(f"--rate {args.rate:g} Hz: a replay runs at the rate the log was recorded at, "
                            f"{rate:g} Hz")
        setpoint = args.setpoint or backend.setpoint_m()
        conversion = backend.conversion()
        virtual_clock = VirtualClock()
        meta_extra["replay_of"] = str(args.replay)
    else:
        ctrl_obj = _controller_json(args.controller or "none", None, machine)
        rate = args.rate or (ctrl_obj.get("fs") if ctrl_obj and ctrl_obj.get("fs") else rt.loop.rate)
        setpoint = args.setpoint or rt.loop.setpoint_depth
        duration = args.duration or 60.0
        if args.backend == "sim":
            from ..hardware.sim import SimBackend  # noqa: PLC0415
            from ..plant.field import load_field  # noqa: PLC0415
            from ..sim.trials import fresh_seed  # noqa: PLC0415
            from ..sim.twin import Twin  # noqa: PLC0415

            speed = args.speed or rt.sim.speed
            seed = fresh_seed() if args.seed is None else args.seed
            field_name = args.field or "field-a"
            field = load_field(field_name)
            # the pass is a little longer than the run so the duration, not the field, ends it
            length = speed * (duration + 2.0 / rate)
            progress(args, f"subsoil run: building the twin ({field_name}, {length:.1f} m, seed {seed})")
            twin = Twin(machine, field, speed_m_s=speed, length_m=length, seed=seed, setpoint_depth_m=setpoint)
            from ..hardware.sim import SimGnss  # noqa: PLC0415

            start_utc = _dt.datetime.now(_dt.timezone.utc)
            gnss = SimGnss(rt.sim, start_utc, speed, np.random.default_rng(np.random.SeedSequence([seed, 1])))
            backend = SimBackend(twin, 1.0 / rate, gnss=gnss, imu=machine.frame_imu,
                                 imu_rng=np.random.default_rng(np.random.SeedSequence([seed, 2])))
            meta_extra["start_time"] = start_utc.isoformat()
            conversion = backend.conversion()
            meta_extra.update(field=field_name, speed_m_s=speed, seed=seed)
            if args.fast:
                virtual_clock = VirtualClock()
        else:
            from ..hardware.convert import DepthConversion  # noqa: PLC0415
            from ..hardware.isobus import IsobusBackend, open_bus  # noqa: PLC0415

            interface = args.interface or "virtual"
            channel = args.channel or ("subsoil" if interface == "virtual" else "can0")
            if interface != "virtual":
                from ..errors import HardwareError  # noqa: PLC0415

                raise HardwareError("a real tractor needs a sensor source (LVDT ADC) for the isobus backend, "
                                    "which subsoil does not drive yet; use --interface virtual")
            from ..hardware.tractor_ecu import HitchWorldSensors, TractorEcuSimulator  # noqa: PLC0415

            conversion = DepthConversion.from_machine(machine)
            enter_realtime()
            ecu = TractorEcuSimulator(machine.hitch_model(), rt.isobus, open_bus("virtual", channel)).start()
            stack.callback(ecu.stop)
            sensors = HitchWorldSensors(ecu, conversion, setpoint, lvdt_noise_v=rt.sim.lvdt_noise)
            backend = IsobusBackend(rt.isobus, sensors, open_bus(interface, channel))
            stack.callback(backend.close)
            backend.wait_for_status()
            meta_extra.update(interface=interface, channel=channel)
    check_positive("--rate", rate, "Hz", error=ConfigError)
    controller = _build_controller(ctrl_obj, machine, rate)
    supervisor = SafetySupervisor(rt.safety, hold_command_v=machine.hitch.v_nominal)
    meta_extra.update(rate_hz=rate, setpoint_depth_m=setpoint, conversion=conversion.spec)

    enter_realtime()
    scheduling = granted[0]
    log_path = None if args.log == "none" else (args.log or _default_log())
    log = None
    if log_path:
        log = RunLogWriter(log_path, meta={"machine_preset": args.preset, "controller": ctrl_obj, **meta_extra},
                           commit_interval_s=rt.log.commit_interval)
        stack.callback(log.close)
    display = None
    last: dict = {"t_s": 0.0, "command_v": None}

    def on_cycle(rec) -> None:
        last["t_s"], last["command_v"] = rec.t_s, rec.command_v
        if display is not None:
            display(rec)

    if sys.stdout.isatty() and not args.json:
        display = _Display(rate, args.backend)
    loop = ControlLoop(backend, controller, conversion, supervisor, rate_hz=rate, setpoint_m=setpoint, log=log,
                       clock=virtual_clock or time.monotonic,
                       sleep=virtual_clock.sleep if virtual_clock else time.sleep,
                       busy_wait_s=0.0 if virtual_clock else rt.loop.busy_wait,
                       on_cycle=on_cycle, gc_slack_s=0.0 if virtual_clock else rt.loop.gc_slack,
                       gc_full_every=rt.loop.gc_full_every)
    if display is not None:  # operator override from the keyboard, next to the live view
        from ..hardware.operator import HELP, OperatorKeys  # noqa: PLC0415

        keys = OperatorKeys(supervisor, rt.safety.raise_command, lambda: last["command_v"], loop.stop,
                            on_event=(lambda key, text: log.event(last["t_s"], "operator", text)) if log else None)
        if keys.start():
            stack.callback(keys.stop)
            progress(args, f"subsoil run: {HELP}")
    # Ctrl-C: finish the cycle, stop commanding, close the log (the loop's finally does the first two)
    interrupted = threading.Event()
    old_handler = None
    if threading.current_thread() is threading.main_thread():
        def _on_sigint(signum, frame):
            interrupted.set()
            loop.stop()
        old_handler = signal.signal(signal.SIGINT, _on_sigint)
    try:
        if log is not None:
            log.event(0.0, "start", {"backend": args.backend, "rate_hz": rate, "scheduling": scheduling})
        if display is not None:
            display.live.start()
        duration = None if args.backend == "replay" and args.duration is None else (args.duration or 60.0)
        stats = loop.run(duration_s=duration)
    finally:
        if display is not None:
            display.live.stop()
        if old_handler is not None:
            signal.signal(signal.SIGINT, old_handler)
        backend.close()
        if log is not None:
            log.event(last["t_s"], "stop", {"interrupted": interrupted.is_set()})
            log.close()
    summary = stats.summary()
    summary.update(log=log_path, backend=args.backend, rate_hz=rate, interrupted=interrupted.is_set(),
                   scheduling=scheduling)
    if args.backend == "replay":
        logged = backend.logged_commands()[:len(backend.commands)]
        mine = np.array([np.nan if c is None else c for c in backend.commands], float)
        same = (mine == logged) | (np.isnan(mine) & np.isnan(logged))
        diff = np.abs(mine - logged)
        diff = diff[np.isfinite(diff)]  # commands both sides sent (None/NaN mismatches count as not identical)
        summary["replay"] = {"commands": int(mine.size), "identical": int(same.sum()),
                             "max_abs_difference_v": float(diff.max()) if diff.size else 0.0}
    lines = [f"subsoil run ({args.backend}) at {rate:g} Hz: {summary['cycles']} cycles, {summary['overruns']} overruns, "
             f"jitter p99 {summary['jitter_p99_ms']:.3f} ms" if summary["jitter_p99_ms"] is not None else
             f"subsoil run ({args.backend}): no cycles"]
    for f in summary["faults"]:
        cleared = "still active" if f["cleared_t_s"] is None else f"cleared at {f['cleared_t_s']:.2f} s"
        lines.append(f"  fault {f['kind']} at {f['t_s']:.2f} s: {f['reason']} ({cleared})")
    if "replay" in summary:
        r = summary["replay"]
        lines.append(f"  replay: {r['identical']} of {r['commands']} commands identical to the log "
                     f"(max difference {r['max_abs_difference_v']:.3g} V)")
    lines.append(f"  log: {log_path or 'none'}")
    emit(args, summary, "\n".join(lines))
    return 130 if interrupted.is_set() else 0
