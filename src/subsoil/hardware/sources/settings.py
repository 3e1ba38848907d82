"""The sensors preset: where each sensor channel of a tractor comes from, and how it is judged.

A sensors preset (``presets/sensors/<name>.toml`` or a file of the user's) has one table per channel,
``[channels.<name>]``, choosing its hardware (``source = "can"`` or ``"iio"``), the raw signal there
(a DBC message and signal, or an IIO input ``in_voltageK``), the calibration from the raw value to the
channel's unit (``gain`` and ``offset``, or polynomial ``coefficients`` highest power first), a
staleness limit and a plausible range. The hardware sections ``[can]``, ``[iio]`` and ``[gnss]`` say
how to reach the sensor module, the ADC and the GNSS receiver. ``[lvdt_calibration]`` and
``[sinkage]`` hold the wheel sensor's calibration as ``subsoil sensors calibrate-lvdt`` fitted it.

The channels (:data:`CHANNELS`) and their units:

============== ======== ===========================================================
channel        unit     what
============== ======== ===========================================================
lvdt           V        the pendulum wheel's LVDT: the depth channel (required)
draught        N        load cell between frame and tine
moisture       %        soil moisture sensor
ultrasonic     m        ultrasonic frame height (comparison sensor)
frame_pitch    rad      frame IMU pitch (points ahead of the tine rise when positive)
frame_heave    m        frame IMU vertical displacement
hitch_position % or V   the hitch's position sensor
============== ======== ===========================================================

A channel table is checked with a schema made for its unit, so every number must carry the channel's
unit (``min``, ``max``, ``offset``) or the unit of the calibration (``gain`` in channel unit per raw
unit: the raw unit is V for an IIO input and the DBC signal's unit for CAN). A channel's ``unit`` that
is not the channel's is a one-line error; so is a DBC message or signal the DBC does not have, a signed
DBC signal (only unsigned ones, whose all ones is J1939's "not available", are read and sent) and a
``gain`` of 0.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cantools
import numpy as np

from ...config import build, default_preset, param, read_preset
from ...errors import ConfigError

__all__ = ["ChannelKind", "CHANNELS", "ChannelSettings", "CanSettings", "IioSettings", "GnssSettings",
           "LvdtCalibrationSettings", "SinkageSettings", "SensorsSettings", "load_sensors", "example_dbc_path",
           "replace_section", "preset_entry", "section_lines", "DEFAULT_SENSORS", "raw_of"]

DEFAULT_SENSORS = default_preset("sensors")
_SOURCES = ("can", "iio")


@dataclass(frozen=True)
class ChannelKind:
    """One sensor channel: the units a preset may give it and the :class:`SensorFrame` field it fills."""

    name: str
    fields: dict  # unit -> SensorFrame field
    what: str

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(self.fields)


#: Every channel a sensors preset can configure, by name.
CHANNELS: dict[str, ChannelKind] = {c.name: c for c in (
    ChannelKind("lvdt", {"V": "lvdt_v"}, "wheel sensor LVDT (the depth channel)"),
    ChannelKind("draught", {"N": "draught_n"}, "draught load cell"),
    ChannelKind("moisture", {"%": "moisture_pct"}, "soil moisture"),
    ChannelKind("ultrasonic", {"m": "ultrasonic_m"}, "ultrasonic frame height"),
    ChannelKind("frame_pitch", {"rad": "frame_pitch_rad"}, "frame IMU pitch"),
    ChannelKind("frame_heave", {"m": "frame_heave_m"}, "frame IMU heave"),
    ChannelKind("hitch_position", {"%": "hitch_status_pct", "V": "hitch_position_v"}, "hitch position sensor"),
)}


def _optional(default, unit: str, **bounds):
    """A :func:`~subsoil.config.param` a preset may leave out (then ``default``)."""
    return dataclasses.field(default=default, metadata=param(unit, **bounds).metadata)


# --- channels -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _ChannelHead:
    """The two keys that decide a channel table's schema."""

    source: str = param("", choices=_SOURCES, doc="hardware the channel comes from")
    unit: str = param("", doc="the channel's unit")


@functools.lru_cache(maxsize=None)
def _channel_schema(unit: str, raw_unit: str) -> type:
    """The schema of a ``[channels.<name>]`` table in ``unit`` with a raw signal in ``raw_unit``."""
    gain_unit = unit if raw_unit == "1" else f"{unit}/{raw_unit}"
    spec = [
        ("source", str, param("", choices=_SOURCES)),
        ("unit", str, param("")),
        ("staleness", float, param("s", gt=0, doc="a reading older than this is a fault")),
        ("min", float, param(unit, doc="lowest plausible value")),
        ("max", float, param(unit, doc="highest plausible value")),
        ("iio_channel", int, _optional(-1, "1", ge=0, doc="K of in_voltageK_raw")),
        ("can_message", str, _optional("", "", doc="DBC message name")),
        ("can_signal", str, _optional("", "", doc="DBC signal name")),
        ("gain", float, _optional(math.nan, gain_unit, doc="linear calibration: value = gain raw + offset")),
        ("offset", float, _optional(0.0, unit)),
        ("coefficients", tuple[float, ...], _optional((), unit, doc="value as a polynomial of raw, highest power first")),
    ]
    name = re.sub(r"\W", "_", f"Channel_in_{unit}_from_{raw_unit}")
    return dataclasses.make_dataclass(name, spec, frozen=True)


@dataclass(frozen=True)
class ChannelSettings:
    """One configured channel (all units SI as the channel's unit; see the module docstring)."""

    name: str
    source: str
    unit: str
    raw_unit: str
    staleness_s: float
    min: float
    max: float
    iio_channel: int = -1
    can_message: str = ""
    can_signal: str = ""
    gain: float = math.nan
    offset: float = 0.0
    coefficients: tuple[float, ...] = ()

    @property
    def frame_field(self) -> str:
        """The :class:`~subsoil.hardware.backend.SensorFrame` field this channel fills."""
        return CHANNELS[self.name].fields[self.unit]

    def calibrate(self, raw: float) -> float:
        """The channel's value (its unit) of a raw reading (raw unit)."""
        if self.coefficients:
            value = 0.0
            for c in self.coefficients:  # Horner, highest power first
                value = value * raw + c
            return float(value)
        return float(self.gain * raw + self.offset)


def raw_of(channel, value: float, lo: float = -math.inf, hi: float = math.inf) -> float:
    """The raw reading that ``channel`` (ChannelSettings) calibrates to ``value``: the inverse of
    :meth:`ChannelSettings.calibrate`, within ``[lo, hi]`` for a polynomial (its real root there)."""
    if not math.isfinite(value):
        return math.nan
    if not channel.coefficients:
        return (value - channel.offset) / channel.gain
    c = np.array(channel.coefficients, float)
    c[-1] -= value
    roots = np.roots(c)
    real = roots[np.abs(roots.imag) < 1e-9].real
    inside = real[(real >= lo) & (real <= hi)]
    if inside.size == 0:
        return math.nan
    return float(inside[np.argmin(np.abs(inside))])


# --- hardware sections ----------------------------------------------------------------------------
@dataclass(frozen=True)
class CanSettings:
    """Section ``[can]``: the CAN sensor module's DBC, and the bus to open when none is handed over."""

    dbc: str = param("", doc="'example' (the shipped module) or a DBC file, relative to the preset file")
    interface: str = param("", doc="python-can interface (socketcan, slcan, virtual, ...)")
    channel: str = param("", doc="python-can channel (can1, /dev/ttyACM0, ...)")
    bitrate: int = param("bit/s", gt=0, doc="bus bit rate (ignored by interfaces that set it elsewhere)")


@dataclass(frozen=True)
class IioSettings:
    """Section ``[iio]``: the Linux IIO ADC (sysfs)."""

    root: str = param("", doc="directory of the IIO devices (normally /sys/bus/iio/devices)")
    device: str = param("", doc="device directory (iio:device0) or the device's name (its 'name' file)")


@dataclass(frozen=True)
class GnssSettings:
    """Section ``[gnss]``: an NMEA 0183 receiver on a serial port, or gpsd."""

    kind: str = param("", choices=("serial", "gpsd"), doc="where the NMEA comes from")
    staleness: float = param("s", gt=0, doc="no valid fix for this long is a GNSS fault")
    fix_qualities: tuple[int, ...] = param("1", ge=0, le=9, doc="GGA fix qualities accepted")
    speed_min: float = param("m/s", doc="lowest plausible ground speed")
    speed_max: float = param("m/s", gt=0, doc="highest plausible ground speed")
    port: str = _optional("", "", doc="serial device of the receiver (kind serial)")
    baudrate: int = _optional(0, "bit/s", ge=0, doc="serial bit rate (kind serial)")
    host: str = _optional("", "", doc="gpsd host (kind gpsd)")
    tcp_port: int = _optional(0, "1", ge=0, le=65535, doc="gpsd TCP port (kind gpsd)")

    def __post_init__(self) -> None:
        if self.kind == "serial" and not (self.port and self.baudrate > 0):
            raise ConfigError("gnss: kind 'serial' needs 'port' and 'baudrate'")
        if self.kind == "gpsd" and not (self.host and self.tcp_port > 0):
            raise ConfigError("gnss: kind 'gpsd' needs 'host' and 'tcp_port'")
        if not self.speed_min < self.speed_max:
            raise ConfigError(f"gnss: need speed_min < speed_max, got {self.speed_min:g}, {self.speed_max:g} m/s")


@dataclass(frozen=True)
class LvdtCalibrationSettings:
    """Section ``[lvdt_calibration]``: frame height as a polynomial of LVDT volts (a calibration run)."""

    coefficients: tuple[float, ...] = param("m", doc="frame height (m) of LVDT volts, highest power first")
    volts_min: float = param("V", doc="lowest calibrated LVDT reading")
    volts_max: float = param("V", doc="highest calibrated LVDT reading")
    residual_rms: float = param("m", ge=0, doc="rms residual of the fit")
    residual_max: float = param("m", ge=0, doc="largest residual of the fit")
    loo_rms: float = _optional(math.nan, "m", ge=0, doc="leave-one-out rms residual (the order's choice)")
    points: int = _optional(0, "1", ge=0, doc="calibration points")

    def __post_init__(self) -> None:
        if not self.coefficients:
            raise ConfigError("lvdt_calibration: coefficients must not be empty")
        if not self.volts_min < self.volts_max:
            raise ConfigError(f"lvdt_calibration: need volts_min < volts_max, got {self.volts_min:g}, "
                              f"{self.volts_max:g} V")
        slope = np.polyval(np.polyder(np.asarray(self.coefficients)), np.linspace(self.volts_min, self.volts_max, 257))
        if not (np.all(slope > 0) or np.all(slope < 0)):
            raise ConfigError("lvdt_calibration: the polynomial must be monotonic over volts_min..volts_max")

    def calibration(self):
        """As the :class:`~subsoil.sensors.wheel.LvdtCalibration` a depth conversion takes."""
        from ...sensors.wheel import LvdtCalibration  # noqa: PLC0415

        return LvdtCalibration(self.coefficients, self.residual_rms, self.residual_max,
                               (self.volts_min, self.volts_max))


@dataclass(frozen=True)
class SinkageSettings:
    """Section ``[sinkage]``: the wheel's mean sinkage correction (spade checks against the wheel)."""

    correction: float = param("m", ge=0, doc="mean over-measured frame height, subtracted")
    checks: int = _optional(0, "1", ge=0, doc="spade checks it was measured from")
    standard_error: float = _optional(math.nan, "m", ge=0, doc="standard error of the mean")


@dataclass(frozen=True)
class SensorsSettings:
    """Everything a sensors preset holds. Build with :func:`load_sensors`."""

    where: str
    channels: tuple[ChannelSettings, ...]
    can: CanSettings | None = None
    dbc_path: Path | None = None
    iio: IioSettings | None = None
    gnss: GnssSettings | None = None
    lvdt_calibration: LvdtCalibrationSettings | None = None
    sinkage: SinkageSettings | None = None

    def channel(self, name: str) -> ChannelSettings | None:
        return next((c for c in self.channels if c.name == name), None)

    def sourced(self, source: str) -> tuple[ChannelSettings, ...]:
        """The channels that come from ``source`` ('can' or 'iio')."""
        return tuple(c for c in self.channels if c.source == source)

    def depth_conversion(self, machine):
        """LVDT volts -> depth for ``machine``'s wheel with this preset's calibration.

        ``[lvdt_calibration]`` replaces the fit of the machine preset's nominal LVDT characteristic and
        ``[sinkage]`` its ``sinkage_correction``; without them the machine preset's are used. The
        result's ``spec`` goes into the run log, so a replay converts with the same numbers.
        """
        from ..convert import DepthConversion  # noqa: PLC0415

        wheel = machine.wheel_sensor
        if self.sinkage is not None:
            wheel = dataclasses.replace(wheel, sinkage_correction=self.sinkage.correction)
        if self.lvdt_calibration is None:
            machine = dataclasses.replace(machine, wheel_sensor=wheel)
            return DepthConversion.from_machine(machine)
        return DepthConversion.from_wheel(wheel, self.lvdt_calibration.calibration())

    def load_dbc(self) -> cantools.database.can.Database:
        """The sensor module's DBC (the preset's ``[can] dbc``)."""
        return _load_dbc(self.dbc_path, self.where)


def example_dbc_path() -> Path:
    """The shipped DBC of a generic analogue-to-CAN module (eight 0-10 V inputs)."""
    return Path(str(resources.files("subsoil") / "hardware" / "sources" / "example_sensor_module.dbc"))


def _load_dbc(path: Path, where: str) -> cantools.database.can.Database:
    try:
        return cantools.database.load_file(str(path), database_format="dbc")
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the DBC {path} ({exc.strerror or exc})") from None
    except Exception as exc:  # cantools raises its own ParseError and others for a file that is not a DBC
        raise ConfigError(f"{where}: {path} is not a readable DBC ({type(exc).__name__}: {exc})") from None


def _dbc_path(can: CanSettings, where: str, base_dir: Path | None) -> Path:
    if can.dbc == "example":
        return example_dbc_path()
    path = Path(can.dbc).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.is_file():
        raise ConfigError(f"{where}: 'can.dbc': no such DBC file {path}")
    return path


def _raw_unit(head: _ChannelHead, table: dict, name: str, where: str, db) -> str:
    """The unit of a channel's raw reading; checks the DBC names on the way."""
    if head.source == "iio":
        return "V"  # the kernel's (raw + offset) * scale is mV; the source gives volts
    if db is None:
        raise ConfigError(f"{where}: channel '{name}' comes from 'can' but the preset has no [can] section")
    msg_name, sig_name = (table[k].get("value") if isinstance(table.get(k), dict) else None
                          for k in ("can_message", "can_signal"))
    if not (isinstance(msg_name, str) and msg_name and isinstance(sig_name, str) and sig_name):
        raise ConfigError(f"{where}: channel '{name}' comes from 'can': give 'can_message' and 'can_signal'")
    try:
        message = db.get_message_by_name(msg_name)
    except KeyError:
        names = ", ".join(m.name for m in db.messages)
        raise ConfigError(f"{where}: 'channels.{name}.can_message': the DBC has no message '{msg_name}' "
                          f"(it has {names})") from None
    try:
        signal = message.get_signal_by_name(sig_name)
    except KeyError:
        names = ", ".join(s.name for s in message.signals)
        raise ConfigError(f"{where}: 'channels.{name}.can_signal': message '{msg_name}' has no signal "
                          f"'{sig_name}' (it has {names})") from None
    if signal.is_signed:
        # all ones, the J1939 "not available" both sides rely on, is -1 in a signed signal: a module
        # could not send a missing value and a reader would take it for a reading
        raise ConfigError(f"{where}: 'channels.{name}.can_signal': {msg_name}.{sig_name} is signed; only unsigned "
                          f"signals are read (SAE J1939: all ones is 'not available')")
    return signal.unit or "1"


def _channel(name: str, table, where: str, db) -> ChannelSettings:
    section = f"channels.{name}"
    if name not in CHANNELS:
        known = ", ".join(CHANNELS)
        raise ConfigError(f"{where}: unknown channel '[{section}]' (channels: {known})")
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: '{section}' must be a table")
    kind = CHANNELS[name]
    head = build(_ChannelHead, {k: table[k] for k in ("source", "unit") if k in table}, where=where, section=section)
    if head.unit not in kind.units:
        want = " or ".join(f"'{u}'" for u in kind.units)
        raise ConfigError(f"{where}: '{section}.unit' must be {want} (the {name} channel's unit), got '{head.unit}'")
    raw = _raw_unit(head, table, name, where, db)
    c = build(_channel_schema(head.unit, raw), table, where=where, section=section)
    linear, poly = math.isfinite(c.gain), bool(c.coefficients)
    if linear == poly:
        raise ConfigError(f"{where}: '{section}' needs one calibration: 'gain' (and 'offset') or 'coefficients'")
    if c.gain == 0.0:
        raise ConfigError(f"{where}: '{section}.gain' must not be 0 (the reading would not follow its signal)")
    if not c.min < c.max:
        raise ConfigError(f"{where}: '{section}' needs min < max, got {c.min:g}, {c.max:g} {head.unit}")
    if c.source == "iio" and (c.iio_channel < 0 or c.can_message or c.can_signal):
        raise ConfigError(f"{where}: '{section}' comes from 'iio': give 'iio_channel' (K of in_voltageK_raw) "
                          "and no can_message/can_signal")
    if c.source == "can" and c.iio_channel >= 0:
        raise ConfigError(f"{where}: '{section}' comes from 'can': 'iio_channel' does not apply")
    return ChannelSettings(name=name, source=c.source, unit=c.unit, raw_unit=raw, staleness_s=c.staleness,
                           min=c.min, max=c.max, iio_channel=c.iio_channel, can_message=c.can_message,
                           can_signal=c.can_signal, gain=c.gain, offset=c.offset, coefficients=c.coefficients)


_SECTIONS = {"can": CanSettings, "iio": IioSettings, "gnss": GnssSettings,
             "lvdt_calibration": LvdtCalibrationSettings, "sinkage": SinkageSettings}


def load_sensors(name_or_path: str | Path = DEFAULT_SENSORS) -> SensorsSettings:
    """Load and check a sensors preset by shipped name or TOML path (a one-line ConfigError if wrong).

    The DBC of the ``[can]`` section is read here, so a DBC message or signal the preset names but the
    DBC lacks is refused before anything is opened. Devices themselves are checked when opened
    (:func:`~subsoil.hardware.sources.open_sensor_source`).
    """
    table, where = read_preset("sensors", name_or_path)
    is_file = where == str(Path(str(name_or_path)))  # read_preset names a file by its path
    base_dir = Path(where).resolve().parent if is_file else None
    unknown = sorted(set(table) - set(_SECTIONS) - {"channels"})
    if unknown:
        raise ConfigError(f"{where}: unknown section '[{unknown[0]}]' (sections: channels, {', '.join(_SECTIONS)})")
    sections = {key: build(cls, table[key], where=where, section=key) for key, cls in _SECTIONS.items() if key in table}
    dbc_path = db = None
    if "can" in sections:
        dbc_path = _dbc_path(sections["can"], where, base_dir)
        db = _load_dbc(dbc_path, where)
    chans = table.get("channels")
    if not isinstance(chans, dict) or "lvdt" not in chans:
        raise ConfigError(f"{where}: missing section '[channels.lvdt]' (the depth channel)")
    channels = tuple(_channel(name, t, where, db) for name, t in chans.items())
    for source, section in (("iio", "iio"), ("can", "can")):
        user = next((c.name for c in channels if c.source == source), None)
        if user is not None and section not in sections:
            raise ConfigError(f"{where}: channel '{user}' comes from '{source}' but the preset has no [{section}] section")
    return SensorsSettings(where=where, channels=channels, dbc_path=dbc_path, **sections)


# --- writing a preset back ------------------------------------------------------------------------
def preset_entry(key: str, value, unit: str, source: str, note: str = "") -> str:
    """One ``key = { value = ..., unit = ..., source = ..., note = ... }`` line of a preset."""
    def toml(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return repr(v)  # shortest round-tripping text
        if isinstance(v, str):
            return _toml_string(v)
        return "[" + ", ".join(toml(x) for x in v) + "]"

    note_part = f", note = {_toml_string(note)}" if note else ""
    return f"{key} = {{ value = {toml(value)}, unit = {_toml_string(unit)}, source = {_toml_string(source)}{note_part} }}"


def section_lines(obj, source: str, notes: dict[str, str] | None = None) -> list[str]:
    """The preset lines of a section's schema instance ``obj``: every field set, with its unit.

    Fields still at a default that means "not given" (NaN, an empty tuple) are left out, so the file
    reads back to the same object.
    """
    notes = notes or {}
    lines = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if (isinstance(value, float) and math.isnan(value)) or value == ():
            continue
        meta = f.metadata["subsoil"]
        lines.append(preset_entry(f.name, value, meta["unit"], source, notes.get(f.name, meta["doc"])))
    return lines


def _toml_string(text: str) -> str:
    out = text.replace("\\", "\\\\").replace('"', '\\"')
    return '"' + re.sub(r"[\x00-\x1f\x7f]", lambda m: f"\\u{ord(m.group()):04x}", out) + '"'


def replace_section(text: str, section: str, lines: list[str]) -> str:
    """``text`` (a TOML file) with table ``[section]`` replaced by ``lines`` (appended if absent).

    The table runs from its header to the next header; comments just above the next header stay with
    it. Only top-level tables written one ``key = ...`` a line are handled, as presets are written.
    """
    rows = text.splitlines()
    header = re.compile(r"^\s*\[\s*" + re.escape(section) + r"\s*\]\s*(#.*)?$")
    start = next((i for i, r in enumerate(rows) if header.match(r)), None)
    block = [f"[{section}]", *lines]
    if start is None:
        while rows and not rows[-1].strip():
            rows.pop()
        return "\n".join([*rows, "", *block]) + "\n"
    end = next((i for i in range(start + 1, len(rows)) if re.match(r"^\s*\[", rows[i])), len(rows))
    while end > start + 1 and (not rows[end - 1].strip() or rows[end - 1].lstrip().startswith("#")):
        end -= 1
    rest = rows[end:]
    gap = [""] if rest and rest[0].strip() else []
    return "\n".join([*rows[:start], *block, *gap, *rest]) + "\n"
