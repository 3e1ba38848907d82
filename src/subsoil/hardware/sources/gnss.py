"""A GNSS receiver's NMEA 0183 stream: from a serial port (pyserial) or from gpsd (TCP, raw NMEA mode).

A reader thread takes the stream line by line and parses each line with pynmea2, checksum required
(IEC 61162-1 / NMEA 0183: ``$...*hh``). GGA (fix and its quality), RMC (position, speed) and VTG
(course and speed) sentences are kept; every other valid sentence is counted and dropped; a line with
a bad or missing checksum, that does not parse, or that is not UTF-8 text is counted and skipped —
never an exception. The kept sentences queue up until the control loop takes them
(:meth:`GnssReceiver.drain`), so each cycle's frame carries the sentences received since the last
one, as received; the run log stores them raw and ``subsoil map`` parses them.

gpsd (https://gpsd.io/gpsd_json.html) is asked for the receiver's own sentences with
``?WATCH={"enable":true,"nmea":true}``; the JSON reports it sends too (lines starting with ``{``)
are ignored. The thread blocks on the port or socket (no polling); :meth:`GnssReceiver.close` wakes
it by cancelling the serial read or shutting the socket down.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import pynmea2

from ...runlog.gnss import KNOTS_PER_M_S
from ...errors import HardwareError
from .reading import Reading

__all__ = ["ReceptionCounts", "NmeaStream", "GnssReceiver", "open_gnss", "GPSD_WATCH"]

#: The gpsd command that turns on raw NMEA pass-through.
GPSD_WATCH = b'?WATCH={"enable":true,"nmea":true}\n'
_KMH_PER_M_S = 3.6
#: NMEA 0183 sentences are at most 82 characters; a stream without line ends is cut here (and the
#: piece counted as garbled) instead of growing without bound.
_LINE_LIMIT = 4096
_KEPT = ("GGA", "RMC", "VTG")


@dataclass(frozen=True)
class ReceptionCounts:
    """What the reader did with the lines it received."""

    kept: int = 0  # valid GGA, RMC and VTG
    bad_checksum: int = 0  # a checksum that does not match, or none
    garbled: int = 0  # not UTF-8, not NMEA, or fields that do not parse
    other: int = 0  # valid sentences of other types (GSA, GSV, ...) and gpsd's JSON reports


def _number(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class NmeaStream:
    """The parser of the reader thread: feed it lines, take out sentences, the fix and the speed.

    Thread-safe: :meth:`feed` runs on the reader thread, the rest on the control loop's.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: list[str] = []
        self._counts = {"kept": 0, "bad_checksum": 0, "garbled": 0, "other": 0}
        self.fix: Reading | None = None  # raw: the GGA fix quality
        self.speed: Reading | None = None  # raw: ground speed (m/s)

    def _count(self, what: str) -> None:
        with self._lock:
            self._counts[what] += 1

    def feed(self, line: bytes, t: float) -> None:
        """One line as received at ``t`` (clock s), with or without its CR LF."""
        try:
            text = line.decode("utf-8").strip()
        except UnicodeDecodeError:
            self._count("garbled")
            return
        if not text:
            return
        if text.startswith("{"):  # a gpsd JSON report
            self._count("other")
            return
        try:
            msg = pynmea2.parse(text, check=True)
        except pynmea2.ChecksumError:
            self._count("bad_checksum")
            return
        except (pynmea2.ParseError, ValueError, TypeError, AttributeError):
            self._count("garbled")
            return
        kind = msg.sentence_type
        if kind not in _KEPT:
            self._count("other")
            return
        try:
            fix = speed = None
            if kind == "GGA":
                fix = Reading(float(int(msg.gps_qual or 0)), t)
            elif kind == "RMC" and msg.status == "A":
                speed = Reading(_number(msg.spd_over_grnd) / KNOTS_PER_M_S, t)
            elif kind == "VTG" and getattr(msg, "faa_mode", "") != "N":
                kmh = _number(msg.spd_over_grnd_kmph)
                speed = Reading(kmh / _KMH_PER_M_S if math.isfinite(kmh) else
                                _number(msg.spd_over_grnd_kts) / KNOTS_PER_M_S, t)
        except (ValueError, TypeError, AttributeError):
            self._count("garbled")
            return
        with self._lock:
            self._pending.append(text)
            self._counts["kept"] += 1
            if fix is not None:
                self.fix = fix
            if speed is not None and math.isfinite(speed.raw):
                self.speed = speed

    def drain(self) -> tuple[str, ...]:
        """The kept sentences received since the last call, in order."""
        with self._lock:
            out, self._pending = tuple(self._pending), []
        return out

    @property
    def counts(self) -> ReceptionCounts:
        with self._lock:
            return ReceptionCounts(**self._counts)


class GnssReceiver:
    """A reader thread over a line transport, feeding an :class:`NmeaStream`.

    Parameters
    ----------
    readline : callable
        Returns the next line (bytes; ``b""`` when the stream ended); blocks until one is there.
    wake : callable
        Makes a blocked ``readline`` return (cancel the read, shut the socket down); then the stream is
        released.
    describe : str
        The transport, for messages ("serial /dev/ttyACM0", "gpsd 127.0.0.1:2947").
    clock : callable
        Monotonic seconds; each line is stamped when it arrived.
    """

    def __init__(self, readline: Callable[[], bytes], wake: Callable[[], None], describe: str, *,
                 clock: Callable[[], float] = time.monotonic, release: Callable[[], None] | None = None) -> None:
        self.stream = NmeaStream()
        self.describe, self.clock = describe, clock
        self._readline, self._wake, self._release = readline, wake, release
        self._stop = threading.Event()
        #: why the reader stopped before :meth:`close` (the port vanished, gpsd went away), else None
        self.lost: str | None = None
        self._thread = threading.Thread(target=self._run, name="gnss-reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                line = self._readline()
            except Exception as exc:  # serial.SerialException, OSError: the port or socket went away
                if not self._stop.is_set():
                    self.lost = f"{self.describe}: {exc}"
                return
            if not line:
                if not self._stop.is_set():
                    self.lost = f"{self.describe}: stream ended"
                return
            self.stream.feed(line, self.clock())

    def drain(self) -> tuple[str, ...]:
        return self.stream.drain()

    @property
    def fix(self) -> Reading | None:
        return self.stream.fix

    @property
    def speed(self) -> Reading | None:
        return self.stream.speed

    @property
    def counts(self) -> ReceptionCounts:
        return self.stream.counts

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake()
        self._thread.join()
        if self._release is not None:
            self._release()


def _open_serial(port: str, baudrate: int, clock) -> GnssReceiver:
    import serial  # noqa: PLC0415 (pyserial only when a receiver is on a serial port)

    try:
        ser = serial.Serial(port, baudrate, timeout=None)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise HardwareError(f"cannot open GNSS serial port {port} ({exc})") from None
    return GnssReceiver(lambda: ser.read_until(b"\n", _LINE_LIMIT), ser.cancel_read, f"serial {port}",
                        clock=clock, release=ser.close)


def _open_gpsd(host: str, port: int, clock) -> GnssReceiver:
    try:
        sock = socket.create_connection((host, port))
        sock.sendall(GPSD_WATCH)
    except OSError as exc:
        raise HardwareError(f"cannot reach gpsd at {host}:{port} ({exc.strerror or exc})") from None
    reader = sock.makefile("rb")

    def wake() -> None:
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # already disconnected

    def release() -> None:
        reader.close()
        sock.close()

    return GnssReceiver(lambda: reader.readline(_LINE_LIMIT), wake, f"gpsd {host}:{port}", clock=clock,
                        release=release)


def open_gnss(settings, *, clock: Callable[[], float] = time.monotonic) -> GnssReceiver:
    """Start reading the receiver of a ``[gnss]`` section (a one-line HardwareError if it cannot)."""
    if settings.kind == "serial":
        return _open_serial(settings.port, settings.baudrate, clock)
    return _open_gpsd(settings.host, settings.tcp_port, clock)
