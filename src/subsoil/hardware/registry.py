"""One registry of the real-time loop's backends: a name -> how to build that machine for a run.

``subsoil run --backend NAME`` looks the name up here and calls the entry's builder with the run's
options (:class:`RunOptions`, typed, not argparse), the machine, the realtime preset and an
:class:`contextlib.ExitStack` that closes whatever the builder opened, in reverse order, however the
run ends. The builder returns a :class:`BuiltBackend`: the backend and everything the loop needs with
it — rate, set point, LVDT conversion, a virtual clock (or real time), the controller to run, the
run's length and the metadata for the log.

Each entry declares the options it reads (:attr:`BackendEntry.options`); an option given to a backend
that does not read it would be silently ignored, so :func:`check_options` refuses it, naming the
backends that do read it. An option's name is the command line's flag without ``--``, with ``_`` for ``-``.

========= ========================================================= ==============================
backend   machine                                                   options (besides the common)
========= ========================================================= ==============================
sim       the digital twin (:mod:`subsoil.hardware.sim`)            field, speed, seed, fast,
                                                                    command_link, sensor_link,
                                                                    sensors
replay    a recorded run log fed back (:mod:`.replay`)              replay
isobus    hitch over ISOBUS (:mod:`.isobus`); ``virtual``: an       interface, channel, sensors
          in-process simulated tractor, else the sensors preset
analog    hitch valve driven by a voltage from an IIO DAC           sensors
          (:mod:`.analog`), sensors from the sensors preset
========= ========================================================= ==============================

Common options (every backend): controller, rate, duration, setpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
from collections.abc import Callable
from dataclasses import dataclass, field

from ..errors import ConfigError, DataError

__all__ = ["RunOptions", "RunContext", "BuiltBackend", "BackendEntry", "BACKENDS", "COMMON_OPTIONS",
           "INTERFACES", "COMMAND_LINKS", "SENSOR_LINKS", "DEFAULT_DURATION_S", "register_backend", "backend_names", "backends_reading",
           "check_options", "open_backend"]

#: Run length when none is given (s): a minute of work.
DEFAULT_DURATION_S = 60.0
#: python-can interfaces the isobus backend opens ("virtual" carries a simulated tractor in-process).
INTERFACES = ("virtual", "socketcan", "slcan")
#: How the sim backend's hitch receives the command: ``direct`` (an analogue valve) or ``isobus``.
COMMAND_LINKS = ("direct", "isobus")
#: How the sim backend's sensors reach the loop: ``direct`` (each cycle, as wired) or ``can`` (the CAN
#: channels of the sensors preset in its sensor module's frames).
SENSOR_LINKS = ("direct", "can")
#: Options every backend reads.
COMMON_OPTIONS = ("controller", "rate", "duration", "setpoint")


@dataclass(frozen=True)
class RunOptions:
    """The options of one run (SI units); ``None`` (``False`` for a switch) is "not given".

    ``controller`` is the controller JSON the user chose (already resolved from a file or designed);
    ``None`` lets the backend choose (a replay runs the log's own, the others hold the nominal set
    point).
    """

    controller: dict | None = None
    rate: float | None = None
    duration: float | None = None
    setpoint: float | None = None
    field: str | None = None
    speed: float | None = None
    seed: int | None = None
    fast: bool = False
    command_link: str | None = None
    sensor_link: str | None = None
    replay: str | None = None
    interface: str | None = None
    channel: str | None = None
    sensors: str | None = None

    def given(self) -> tuple[str, ...]:
        """Names of the options that were given."""
        out = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if (v is True) if isinstance(v, bool) else (v is not None):
                out.append(f.name)
        return tuple(out)


@dataclass
class RunContext:
    """What a builder works with besides the options.

    Parameters
    ----------
    machine : Machine
        The machine preset.
    realtime : RealtimeSettings
        The realtime preset.
    stack : contextlib.ExitStack
        Register here (``stack.callback``) whatever must be closed when the run ends.
    before_threads : callable
        Call before starting any thread (bus notifiers, ECU, sender): real-time scheduling is entered
        there, and threads inherit it.
    progress : callable
        Takes a progress line for the user (stderr).
    """

    machine: object
    realtime: object
    stack: contextlib.ExitStack
    before_threads: Callable[[], None] = lambda: None
    progress: Callable[[str], None] = lambda text: None


@dataclass
class BuiltBackend:
    """A backend ready for the loop, with what the loop needs to drive it."""

    backend: object
    rate_hz: float
    setpoint_m: float
    conversion: object
    #: controller JSON to run (None or {"type": "none"}: hold the nominal set point)
    controller: dict | None
    #: run length (s); None: until the backend ends (a replay's whole log)
    duration_s: float | None
    #: a :class:`~subsoil.hardware.loop.VirtualClock` to run faster than real time, None for real time
    virtual_clock: object | None = None
    #: metadata for the run log
    meta: dict = field(default_factory=dict)
    #: called after the run; what it returns is added to the run's summary
    report: Callable[[], dict] = dict

    @property
    def realtime(self) -> bool:
        return self.virtual_clock is None


@dataclass(frozen=True)
class BackendEntry:
    """One backend: its name, a line of help, the options it reads, and its builder."""

    name: str
    help: str
    options: tuple[str, ...]
    build: Callable[[RunOptions, RunContext], BuiltBackend]


BACKENDS: dict[str, BackendEntry] = {}


def register_backend(entry: BackendEntry) -> BackendEntry:
    """Add ``entry`` to the registry (a name registers once)."""
    known = {f.name for f in dataclasses.fields(RunOptions)}
    unknown = set(entry.options) - known
    if unknown:
        raise ValueError(f"backend {entry.name!r} declares unknown options {sorted(unknown)}")  # a registry bug
    if entry.name in BACKENDS:
        raise ValueError(f"backend {entry.name!r} is registered twice")
    BACKENDS[entry.name] = entry
    return entry


def backend_names() -> tuple[str, ...]:
    return tuple(BACKENDS)


def backends_reading(option: str) -> tuple[str, ...]:
    """The backends that read ``option`` (every backend reads the common options)."""
    return tuple(name for name, e in BACKENDS.items() if option in COMMON_OPTIONS or option in e.options)


def _entry(name: str) -> BackendEntry:
    try:
        return BACKENDS[name]
    except KeyError:
        raise ConfigError(f"unknown backend {name!r} (available: {', '.join(BACKENDS)})") from None


def check_options(name: str, options: RunOptions) -> None:
    """Refuse an option that backend ``name`` would not read: ``--field applies to --backend sim only, not isobus``."""
    entry = _entry(name)
    for option in options.given():
        if option in COMMON_OPTIONS or option in entry.options:
            continue
        readers = " or ".join(backends_reading(option))
        raise ConfigError(f"--{option.replace('_', '-')} applies to --backend {readers} only, not {name}")


def open_backend(name: str, options: RunOptions, ctx: RunContext) -> BuiltBackend:
    """Check the options against backend ``name`` and build it (what it opens is closed by ``ctx.stack``)."""
    check_options(name, options)
    built = _entry(name).build(options, ctx)
    built.meta = {"backend": name, **built.meta, "rate_hz": built.rate_hz, "setpoint_depth_m": built.setpoint_m,
                  "conversion": built.conversion.spec}
    return built


# --- what the machine backends share ---------------------------------------------------------------
def _controller_and_rate(options: RunOptions, ctx: RunContext) -> tuple[dict, float]:
    """The controller to run (default: none) and the loop rate: --rate, else the controller's fs,
    else the realtime preset's."""
    ctrl = options.controller or {"type": "none"}
    rate = options.rate or (ctrl.get("fs") or ctx.realtime.loop.rate)
    return ctrl, float(rate)


def _setpoint(options: RunOptions, ctx: RunContext) -> float:
    return options.setpoint or ctx.realtime.loop.setpoint_depth


def _duration(options: RunOptions) -> float:
    return options.duration or DEFAULT_DURATION_S


# --- sim ----------------------------------------------------------------------------------------------
def _build_sim(options: RunOptions, ctx: RunContext) -> BuiltBackend:
    from ..config import default_preset  # noqa: PLC0415
    from ..plant.field import load_field  # noqa: PLC0415
    from ..sim.rng import generator  # noqa: PLC0415
    from ..sim.trials import fresh_seed  # noqa: PLC0415
    from ..sim.twin import Twin  # noqa: PLC0415
    from .loop import VirtualClock  # noqa: PLC0415
    from .sim import SimBackend, SimGnss, pass_length_m  # noqa: PLC0415

    rt, machine = ctx.realtime, ctx.machine
    ctrl, rate = _controller_and_rate(options, ctx)
    setpoint, duration = _setpoint(options, ctx), _duration(options)
    speed = options.speed or rt.sim.speed
    seed = fresh_seed(options.seed)
    field_name = options.field or default_preset("field")
    sensor_link = _sensor_link(options)  # refused before the twin is built
    fld = load_field(field_name)
    length = pass_length_m(speed, duration, rate)
    ctx.progress(f"subsoil run: building the twin ({field_name}, {length:.1f} m, seed {seed})")
    twin = Twin(machine, fld, speed_m_s=speed, length_m=length, seed=seed, setpoint_depth_m=setpoint)
    start_utc = _dt.datetime.now(_dt.timezone.utc)
    gnss = SimGnss(rt.sim, start_utc, speed, seed)
    backend = SimBackend(twin, 1.0 / rate, gnss=gnss, imu=machine.frame_imu,
                         imu_rng=generator("frame imu", seed), command_link=_command_link(options, ctx),
                         sensor_link=sensor_link)
    ctx.stack.callback(backend.close)
    meta = {"start_time": start_utc.isoformat(), "field": field_name, "speed_m_s": speed, "seed": seed,
            "command_link": options.command_link or "direct", "sensor_link": options.sensor_link or "direct"}
    if options.sensors:
        meta["sensors_preset"] = options.sensors
    return BuiltBackend(backend, rate, setpoint, backend.conversion(), ctrl, duration,
                        virtual_clock=VirtualClock() if options.fast else None, meta=meta)


def _command_link(options: RunOptions, ctx: RunContext):
    """The sim hitch's command link: None (direct), or the ISOBUS message model of the realtime preset."""
    link = options.command_link or "direct"
    if link not in COMMAND_LINKS:
        raise ConfigError(f"--command-link {link!r}: must be one of {', '.join(COMMAND_LINKS)}")
    if link == "direct":
        return None
    from .isobus import HeldCommand  # noqa: PLC0415

    return HeldCommand(ctx.realtime.isobus)


def _sensor_link(options: RunOptions):
    """The sim's sensor link: None (direct), or the sensor module's frames of the ``--sensors`` preset's CAN
    channels, on the twin's plant step; a message without a DBC cycle time is sent as often as the rig's
    module sends it (every step of the rig's twin, the rig preset's ``step_rate``). Refuses a link
    without a preset, a preset without the link (it would be ignored), and a CAN channel the twin does
    not supply (:data:`~.sim.TWIN_CHANNEL_UNITS`)."""
    link = options.sensor_link or "direct"
    if link not in SENSOR_LINKS:
        raise ConfigError(f"--sensor-link {link!r}: must be one of {', '.join(SENSOR_LINKS)}")
    if link == "direct":
        if options.sensors:
            raise ConfigError("--sensors has no use with --backend sim without --sensor-link can: the twin's sensors "
                              "are read directly")
        return None
    if not options.sensors:
        raise ConfigError("--sensor-link can needs --sensors PRESET: the sensors preset whose CAN channels the "
                          "sensor module carries (e.g. rig-can, what the rig's module sends)")
    from ..sim.settings import load_sim_settings  # noqa: PLC0415
    from .rig.settings import load_rig  # noqa: PLC0415
    from .sim import TWIN_CHANNEL_UNITS  # noqa: PLC0415
    from .sources import load_sensors  # noqa: PLC0415
    from .sources.can_module import HeldReadings  # noqa: PLC0415

    # the twin steps at the simulation preset's plant rate (SimBackend checks the link has its step)
    return HeldReadings(load_sensors(options.sensors), step_s=1.0 / load_sim_settings().plant_rate,
                        fallback_period_s=1.0 / load_rig().twin.step_rate, supplied=TWIN_CHANNEL_UNITS)


# --- replay -------------------------------------------------------------------------------------------
def _build_replay(options: RunOptions, ctx: RunContext) -> BuiltBackend:
    from .loop import VirtualClock  # noqa: PLC0415
    from .replay import ReplayBackend  # noqa: PLC0415

    if not options.replay:
        raise ConfigError("--backend replay needs --replay LOG")
    backend = ReplayBackend(options.replay)
    ctx.stack.callback(backend.close)
    rate = backend.rate_hz()
    if options.rate is not None and abs(options.rate - rate) > 1e-9 * rate:
        # the log holds one reading per recorded cycle: another rate would pair them with the wrong times
        raise DataError(f"--rate {options.rate:g} Hz: a replay runs at the rate the log was recorded at, {rate:g} Hz")
    ctrl = options.controller if options.controller is not None else backend.meta.get("controller")
    return BuiltBackend(backend, rate, options.setpoint or backend.setpoint_m(), backend.conversion(), ctrl,
                        options.duration, virtual_clock=VirtualClock(), meta={"replay_of": str(options.replay)},
                        report=lambda: {"replay": backend.compare()})


# --- isobus -------------------------------------------------------------------------------------------
def _build_isobus(options: RunOptions, ctx: RunContext) -> BuiltBackend:
    from .isobus import IsobusBackend, open_bus  # noqa: PLC0415

    rt = ctx.realtime
    ctrl, rate = _controller_and_rate(options, ctx)
    setpoint, duration = _setpoint(options, ctx), _duration(options)
    interface = options.interface or "virtual"
    if interface not in INTERFACES:
        raise ConfigError(f"--interface {interface!r}: must be one of {', '.join(INTERFACES)}")
    if interface == "virtual":
        backend, conversion, channel = _virtual_tractor(options, ctx, setpoint)
    else:
        if not options.sensors:
            raise ConfigError(f"--interface {interface} needs --sensors PRESET: the sensors preset of the tractor's "
                              f"sensors (LVDT, draught, GNSS; e.g. a copy of can-module or iio-ads1115)")
        if interface == "slcan" and not options.channel:
            raise ConfigError("--interface slcan needs --channel PORT: the adapter's serial port (e.g. /dev/ttyACM0)")
        channel = options.channel or "can0"
        sensors, conversion, shares_bus = _sensors(options, ctx, interface, channel)
        ctx.before_threads()
        if shares_bus and sensors.can.bitrate != rt.isobus.bitrate:
            raise ConfigError(f"the sensor module shares the ISOBUS ({interface}:{channel}) but its preset says "
                              f"{sensors.can.bitrate} bit/s against the ISOBUS's {rt.isobus.bitrate} bit/s: "
                              f"one bus has one bit rate")
        # socketcan takes its bit rate from the kernel (ip link); an adapter is opened at the ISOBUS's
        bus_kwargs = {} if interface == "socketcan" else {"bitrate": rt.isobus.bitrate}
        from .canshare import SharedBus  # noqa: PLC0415

        # the hitch (and the sensor module, when it is on the same adapter) read the bus through views:
        # one reader of the adapter, and an adapter that goes away cannot fail the run's clean-up
        shared = SharedBus(open_bus(interface, channel, **bus_kwargs))
        ctx.stack.callback(shared.close)
        hitch_bus, module_bus = shared.view("isobus"), None
        if shares_bus:
            module_bus = shared.view("sensor module")
            ctx.stack.callback(module_bus.shutdown)
        source = _open_sensors(sensors, module_bus, ctx)
        backend = IsobusBackend(rt.isobus, source, hitch_bus)
        ctx.stack.callback(backend.close)
    backend.wait_for_status()
    meta = {"interface": interface, "channel": channel}
    if options.sensors:
        meta["sensors_preset"] = options.sensors
    return BuiltBackend(backend, rate, setpoint, conversion, ctrl, duration, meta=meta)


def _virtual_tractor(options: RunOptions, ctx: RunContext, setpoint: float):
    """The in-process simulated tractor ECU on a python-can virtual bus, with flat-ground sensors."""
    from .convert import DepthConversion  # noqa: PLC0415
    from .isobus import IsobusBackend, open_bus  # noqa: PLC0415
    from .tractor_ecu import HitchWorldSensors, TractorEcuSimulator  # noqa: PLC0415

    if options.sensors:
        raise ConfigError("--sensors has no use with --interface virtual: the simulated tractor brings its own "
                          "sensors (connect to a bus, or to 'subsoil rig', to read a sensors preset)")
    rt, machine = ctx.realtime, ctx.machine
    channel = options.channel or "subsoil"
    conversion = DepthConversion.from_machine(machine)
    ctx.before_threads()
    ecu = TractorEcuSimulator(machine.hitch_model(), rt.isobus, open_bus("virtual", channel)).start()
    ctx.stack.callback(ecu.stop)
    sensors = HitchWorldSensors(ecu, conversion, setpoint, lvdt_noise_v=rt.sim.lvdt_noise)
    backend = IsobusBackend(rt.isobus, sensors, open_bus("virtual", channel))
    ctx.stack.callback(backend.close)
    return backend, conversion, channel


def _sensors(options: RunOptions, ctx: RunContext, interface: str | None = None, channel: str | None = None):
    """The sensors preset of ``--sensors``, its depth conversion, and whether its CAN sensor module is on
    the hitch's bus (``interface``/``channel``: the preset's ``[can]`` names the same adapter)."""
    from .sources import load_sensors  # noqa: PLC0415

    sensors = load_sensors(options.sensors)
    shared = bool(sensors.sourced("can")) and sensors.can is not None and (
        sensors.can.interface, sensors.can.channel) == (interface, channel)
    return sensors, sensors.depth_conversion(ctx.machine), shared


def _open_sensors(sensors, can_bus, ctx: RunContext):
    from .sources import open_sensor_source  # noqa: PLC0415

    source = open_sensor_source(sensors, can_bus=can_bus)
    ctx.stack.callback(source.close)
    return source


# --- analog -------------------------------------------------------------------------------------------
def _build_analog(options: RunOptions, ctx: RunContext) -> BuiltBackend:
    from .analog import AnalogValveBackend  # noqa: PLC0415

    rt = ctx.realtime
    if not options.sensors:
        raise ConfigError("--backend analog needs --sensors PRESET: the sensors preset of the tractor's sensors "
                          "(LVDT and hitch position; e.g. a copy of iio-ads1115)")
    ctrl, rate = _controller_and_rate(options, ctx)
    setpoint, duration = _setpoint(options, ctx), _duration(options)
    sensors, conversion, _ = _sensors(options, ctx)
    ctx.before_threads()
    source = _open_sensors(sensors, None, ctx)
    backend = AnalogValveBackend(rt.analog, rt.safety, source, hitch=ctx.machine.hitch)
    ctx.stack.callback(backend.close)
    return BuiltBackend(backend, rate, setpoint, conversion, ctrl, duration,
                        meta={"sensors_preset": options.sensors, "dac": backend.describe()})


register_backend(BackendEntry("sim", "the digital twin, in real time or faster (--fast)",
                              ("field", "speed", "seed", "fast", "command_link", "sensor_link", "sensors"),
                              _build_sim))
register_backend(BackendEntry("isobus", "a tractor's hitch over ISOBUS (CAN)", ("interface", "channel", "sensors"),
                              _build_isobus))
register_backend(BackendEntry("analog", "a hitch valve driven by a voltage from an IIO DAC", ("sensors",),
                              _build_analog))
register_backend(BackendEntry("replay", "a recorded run log fed back to another controller", ("replay",),
                              _build_replay))
