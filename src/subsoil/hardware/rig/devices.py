"""The rig's emulated sensor hardware: a CAN sensor module, an IIO ADC and DAC, and a GNSS receiver.

Each device is made from the sensors preset that describes it (the same file a run reads): the rig
takes a channel's value in its unit (from the twin), inverts the preset's calibration to the raw
signal the hardware would carry — a DBC signal in its unit, ADC input volts — and puts that on the
wire: a CAN frame encoded with cantools, a count in ``in_voltageK_raw``, an NMEA sentence on a
pseudo-terminal. So a run that reads the device through the preset gets the twin's values back, up
to the hardware's resolution.

Faults the rig can inject (:mod:`subsoil.hardware.rig.faults`) act here:

- :meth:`CanSensorModule.pause` stops the messages carrying a channel (every channel of those
  messages goes stale), :meth:`CanSensorModule.silence` stops the module altogether;
- ``not available`` (all ones, SAE J1939-71) in a signal for a NaN reading;
- an ADC input that answers ``nan`` (:meth:`IioTree.set_nan`), or repeats its last conversion
  (:meth:`IioTree.freeze`: a hung converter, which a sysfs read cannot tell from a live one);
- GNSS sentences withheld (:meth:`NmeaPort.drop`).

Sysfs files change under a reader in one piece: each count is written to a temporary file that
replaces the attribute (:func:`os.replace`), so a run never reads half a number.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import threading
import time
from pathlib import Path

import can

from ...errors import ConfigError
from ..sources.can_module import channels_by_message, encode_frame, message_period_s
from ..sources.settings import raw_of
from .pty import client_present, discard_input, open_port

__all__ = ["raw_of", "CanSensorModule", "IioTree", "NmeaPort", "format_vtg"]


# --- CAN sensor module ----------------------------------------------------------------------------
class CanSensorModule:
    """The sensor module of a sensors preset's ``can`` channels, sending on ``bus`` at each message's
    DBC cycle time (``GenMsgCycleTime``).

    Parameters
    ----------
    settings : SensorsSettings
    bus : can.BusABC
        The module's connection to the rig's bus (shut down by :meth:`close`).
    period_s : float
        Sending period of messages whose DBC gives no cycle time (s).
    """

    def __init__(self, settings, bus: can.BusABC, *, period_s: float) -> None:
        self.bus = bus
        self.db = settings.load_dbc()
        self._lock = threading.Lock()
        self._values: dict[str, float] = {}
        self._nan: set[str] = set()
        self._paused: set[str] = set()
        self._silent = False
        self.channels = settings.sourced("can")
        self.messages = channels_by_message(self.channels)  # message -> [(signal, channel)]
        self._period = {name: message_period_s(self.db.get_message_by_name(name), period_s) for name in self.messages}
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._send_loop, name="rig-sensor-module", daemon=True)

    def start(self) -> CanSensorModule:
        self._thread.start()
        return self

    def update(self, values: dict[str, float]) -> None:
        """The channels' values now (their units)."""
        with self._lock:
            self._values.update(values)

    def set_nan(self, channel: str, on: bool = True) -> None:
        with self._lock:
            (self._nan.add if on else self._nan.discard)(channel)

    def messages_of(self, channel: str) -> tuple[str, ...]:
        return tuple(m for m, sigs in self.messages.items() if any(c.name == channel for _, c in sigs))

    def pause(self, channel: str, on: bool = True) -> None:
        """Stop (or resume) the messages that carry ``channel``."""
        if not self.messages_of(channel):
            raise ConfigError(f"the rig's CAN sensor module carries no channel '{channel}' "
                              f"(it carries {', '.join(c.name for c in self.channels)})")
        with self._lock:
            for m in self.messages_of(channel):
                (self._paused.add if on else self._paused.discard)(m)

    def silence(self, on: bool = True) -> None:
        self._silent = on

    def frame(self, message_name: str) -> can.Message:
        """The frame of ``message_name`` with the current values (not-available where there is none)."""
        with self._lock:
            values = {c: (math.nan if c in self._nan else v) for c, v in self._values.items()}
        return encode_frame(self.db.get_message_by_name(message_name), self.messages.get(message_name, ()), values)

    def _send_loop(self) -> None:
        start = time.monotonic()
        due = dict.fromkeys(self.messages, start)
        while not self._stop.is_set():
            now = time.monotonic()
            for name, t in due.items():
                if now < t:
                    continue
                due[name] = t + self._period[name] * max(1, math.floor((now - t) / self._period[name]) + 1)
                if self._silent or name in self._paused:
                    continue
                try:
                    self.bus.send(self.frame(name))
                    self.sent += 1
                except can.CanError:
                    pass  # a full queue: the next period sends again
            self._stop.wait(max(min(due.values()) - time.monotonic(), 0.0))

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.bus.shutdown()


# --- IIO ADC and DAC ------------------------------------------------------------------------------
def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class IioTree:
    """An IIO ADC (the ``iio`` channels of a sensors preset) and a DAC as directories under ``root``.

    Parameters
    ----------
    root : Path
        The directory the run's preset names as ``[iio] root`` (created).
    settings : SensorsSettings
        Whose ``[iio] device`` is the ADC's name and whose ``iio`` channels its inputs.
    rig : RigIioSettings
        ADC and DAC scales and ranges.
    dac_name, dac_channel : str, int
        The DAC the analogue valve backend writes (its ``name`` file and K of ``out_voltageK_raw``).
    dac_initial_v : float
        DAC output (V) before anybody writes it.
    """

    def __init__(self, root: Path, settings, rig, *, dac_name: str, dac_channel: int, dac_initial_v: float) -> None:
        self.root, self.rig = Path(root), rig
        self.channels = settings.sourced("iio")
        self.adc_dir = self.root / "iio:device0"
        self.dac_dir = self.root / "iio:device1"
        for d, name in ((self.adc_dir, settings.iio.device if settings.iio else "adc"), (self.dac_dir, dac_name)):
            d.mkdir(parents=True, exist_ok=True)
            (d / "name").write_text(f"{name}\n")
        self._lock = threading.Lock()
        self._nan: set[str] = set()
        self._frozen: set[str] = set()
        for c in self.channels:
            (self.adc_dir / f"in_voltage{c.iio_channel}_scale").write_text(f"{rig.adc_scale!r}\n")
            _write_atomic(self.adc_dir / f"in_voltage{c.iio_channel}_raw", "0\n")
        self.dac_raw = self.dac_dir / f"out_voltage{dac_channel}_raw"
        (self.dac_dir / f"out_voltage{dac_channel}_scale").write_text(f"{rig.dac_scale!r}\n")
        _write_atomic(self.dac_raw, f"{self._dac_code(dac_initial_v)}\n")
        self._dac_v = float(dac_initial_v)
        self.dac_reads = 0

    def _dac_code(self, volts: float) -> int:
        return int(min(max(round(volts * 1000.0 / self.rig.dac_scale), 0), self.rig.dac_max_code))

    def update(self, values: dict[str, float]) -> None:
        """Convert the channels' values (their units) and write the counts."""
        limit = self.rig.adc_max_code
        with self._lock:
            nan, frozen = set(self._nan), set(self._frozen)
        for c in self.channels:
            if c.name in frozen or c.name not in values:
                continue
            path = self.adc_dir / f"in_voltage{c.iio_channel}_raw"
            if c.name in nan:
                _write_atomic(path, "nan\n")
                continue
            volts = raw_of(c, values[c.name], -limit * self.rig.adc_scale / 1000.0, limit * self.rig.adc_scale / 1000.0)
            code = 0 if not math.isfinite(volts) else int(min(max(round(volts * 1000.0 / self.rig.adc_scale), -limit), limit))
            _write_atomic(path, f"{code}\n")

    def _channel(self, channel: str) -> None:
        if not any(c.name == channel for c in self.channels):
            raise ConfigError(f"the rig's IIO ADC carries no channel '{channel}' "
                              f"(it carries {', '.join(c.name for c in self.channels)})")

    def set_nan(self, channel: str, on: bool = True) -> None:
        self._channel(channel)
        with self._lock:
            (self._nan.add if on else self._nan.discard)(channel)

    def freeze(self, channel: str, on: bool = True) -> None:
        self._channel(channel)
        with self._lock:
            (self._frozen.add if on else self._frozen.discard)(channel)

    def dac_volts(self) -> float:
        """The DAC's output now (V): the count last written, the previous output if the file does not
        parse (caught while being written)."""
        try:
            code = int(self.dac_raw.read_text().strip())
        except (OSError, ValueError):
            return self._dac_v
        self.dac_reads += 1
        self._dac_v = min(max(code, 0), self.rig.dac_max_code) * self.rig.dac_scale / 1000.0
        return self._dac_v


# --- GNSS -----------------------------------------------------------------------------------------
def format_vtg(speed_m_s: float, course_deg: float, *, talker: str = "GN", mode: str = "R") -> str:
    """One VTG sentence (with checksum): true course and speed over ground in knots and km/h."""
    import pynmea2  # noqa: PLC0415

    from ...runlog.gnss import KNOTS_PER_M_S  # noqa: PLC0415

    msg = pynmea2.VTG(talker, "VTG", (f"{course_deg % 360.0:.2f}", "T", "", "M", f"{speed_m_s * KNOTS_PER_M_S:.3f}",
                                      "N", f"{speed_m_s * 3.6:.3f}", "K", mode))
    return str(msg)


class NmeaPort:
    """A GNSS receiver's serial port on a pseudo-terminal: sentences written as CR LF lines.

    Writes are non-blocking: when nobody reads the port, or the port's buffer is full, sentences are
    dropped (a receiver does not wait for its host). :attr:`path` is the port to give the run (``[gnss] port``).
    """

    def __init__(self) -> None:
        self._master, self.path = open_port()
        self._client = False
        self._dropping = False
        self.written = 0
        self.dropped = 0
        self._closed = False

    def drop(self, on: bool = True) -> None:
        """Withhold (or resume) the sentences: a GNSS dropout."""
        self._dropping = on

    def write(self, sentences) -> None:
        if self._closed:
            return
        present = client_present(self._master)
        if self._client and not present:
            discard_input(self.path)  # the next client must not read sentences from before it opened
        self._client = present
        if self._dropping or not present:
            return
        for s in sentences:
            try:
                os.write(self._master, (s + "\r\n").encode("ascii"))
                self.written += 1
            except (BlockingIOError, OSError):
                self.dropped += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self._master)


def utc_now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)
