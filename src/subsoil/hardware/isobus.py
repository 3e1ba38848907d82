"""ISOBUS (ISO 11783) hitch backend over python-can, and the codec of its two messages.

Messages (``isobus_hitch.dbc``, decoded and encoded with cantools):

- PGN 65090 Hitch and PTO Commands, implement -> tractor, every ``command_period`` (100 ms): byte 2
  is the rear hitch position command, 0.4 %/bit; the other fields are sent as "not available".
- PGN 65093 Rear Hitch Status, tractor -> implement: position (0.4 %/bit), in-work indication, limit
  status, exit/reason code.

Depth commands are volts of the hitch set-point scale (what the controllers output); the preset
maps them to hitch percent linearly (``volts_at_0_pct``, ``volts_at_100_pct``) and back, clamped to
0-100 % and quantised to the message's 0.4 % steps.

Safety on the bus:

- A limit status of "limited high/low" or "operator limited" is reported as ``saturated`` (the
  controller's anti-windup holds its integrator); "non-recoverable fault" is a hitch fault.
- No command is sent while the newest status is older than ``status_timeout`` (300 ms) or before
  the first status arrived; the frame then carries ``hitch_fault`` and the loop goes to ``safe``.
- The command sender is its own thread at a fixed period; it also stops when the loop has not
  refreshed the command for ``status_timeout`` (a stalled loop must not keep the hitch commanded).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from importlib import resources
from typing import Protocol

import can
import cantools

from ..errors import HardwareError
from .backend import SensorFrame
from .settings import IsobusSettings

__all__ = ["HitchCodec", "HitchStatus", "received_at", "IsobusBackend", "SensorSource", "LIMIT_STATUS", "load_dbc",
           "open_bus"]

#: Rear hitch position limit status values (3 bits).
LIMIT_STATUS = {0: "not limited", 1: "operator limited", 2: "limited high", 3: "limited low",
                6: "non-recoverable fault", 7: "not available"}
_SATURATING = (1, 2, 3)
_FAULTY = (6,)
_PCT_PER_BIT = 0.4


def load_dbc() -> cantools.database.can.Database:
    """The shipped DBC of the hitch messages."""
    text = (resources.files("subsoil") / "hardware" / "isobus_hitch.dbc").read_text()
    return cantools.database.load_string(text, database_format="dbc")


def open_bus(interface: str, channel: str, **kwargs) -> can.BusABC:
    """Open a python-can bus; a missing device or driver is a one-line :class:`HardwareError`."""
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        raise HardwareError(f"cannot open CAN bus {interface}:{channel} ({exc})") from None


def received_at(msg: can.Message, clock: Callable[[], float]) -> float:
    """When ``msg`` arrived, on ``clock``: now, minus how long it waited for the notifier thread.

    python-can stamps each message on arrival (``timestamp``, wall-clock seconds); the notifier may
    hand it over later on a loaded machine. Taking that wait off keeps a status from looking fresher
    than it is. Stamps that are missing, in the future or older than a second are not trusted.
    """
    now = clock()
    waited = time.time() - msg.timestamp if msg.timestamp else 0.0
    return now - waited if 0.0 < waited < 1.0 else now


@dataclass(frozen=True)
class HitchStatus:
    """A decoded Rear Hitch Status."""

    position_pct: float
    in_work: int
    limit_status: int
    exit_code: int

    @property
    def saturated(self) -> bool:
        return self.limit_status in _SATURATING

    @property
    def faulty(self) -> bool:
        return self.limit_status in _FAULTY


class HitchCodec:
    """Encode and decode the hitch messages with the addresses and mapping of the preset."""

    def __init__(self, settings: IsobusSettings) -> None:
        self.settings = settings
        db = load_dbc()
        self.command_msg = db.get_message_by_name("HitchPtoCommand")
        self.status_msg = db.get_message_by_name("RearHitchStatus")
        s = settings
        self.command_pgn = cantools.j1939.pgn_from_frame_id(self.command_msg.frame_id)
        self.status_pgn = cantools.j1939.pgn_from_frame_id(self.status_msg.frame_id)
        # PDU2 (PF >= 240): the ID is priority | PGN | source address, no destination
        self.command_id = self._frame_id(s.priority, self.command_pgn, s.source_address)
        self.status_id = self._frame_id(s.priority, self.status_pgn, s.tractor_address)

    @staticmethod
    def _frame_id(priority: int, pgn: int, source: int) -> int:
        dp, pf, ps = cantools.j1939.pgn_unpack(pgn)[1:]
        return cantools.j1939.frame_id_pack(priority, 0, dp, pf, ps, source)

    # --- mapping ------------------------------------------------------------------------------
    def percent_from_volts(self, volts: float) -> float:
        """Hitch percent of a set-point voltage, clamped to 0-100 % (not quantised)."""
        s = self.settings
        pct = 100.0 * (volts - s.volts_at_0_pct) / (s.volts_at_100_pct - s.volts_at_0_pct)
        return min(max(pct, 0.0), 100.0)

    def volts_from_percent(self, pct: float) -> float:
        s = self.settings
        return s.volts_at_0_pct + pct / 100.0 * (s.volts_at_100_pct - s.volts_at_0_pct)

    @staticmethod
    def quantise(pct: float) -> float:
        """The percent the 0.4 %/bit byte actually carries."""
        return round(pct / _PCT_PER_BIT) * _PCT_PER_BIT

    # --- frames -------------------------------------------------------------------------------
    def command_frame(self, volts: float) -> can.Message:
        """Hitch and PTO Commands carrying ``volts`` as the rear hitch position; the rest "not available".

        J1939 marks a field not available with all ones (0xFF, 0xFFFF), which lies above the signals'
        ranges, hence ``strict=False``.
        """
        scale = self.command_msg.get_signal_by_name("FrontPtoSpeedCommand").scale
        data = self.command_msg.encode({
            "FrontHitchPositionCommand": 0xFF * _PCT_PER_BIT,
            "RearHitchPositionCommand": self.quantise(self.percent_from_volts(volts)),
            "FrontPtoSpeedCommand": 0xFFFF * scale,
            "RearPtoSpeedCommand": 0xFFFF * scale,
            "CommandReserved": 0xFFFF,
        }, scaling=True, strict=False)
        return can.Message(arbitration_id=self.command_id, is_extended_id=True, data=data)

    def decode_command(self, msg: can.Message) -> float | None:
        """Rear hitch position command (%) of a command frame, None if it is another frame."""
        if not msg.is_extended_id or msg.arbitration_id != self.command_id:
            return None
        return float(self.command_msg.decode(msg.data, decode_choices=False)["RearHitchPositionCommand"])

    def status_frame(self, status: HitchStatus) -> can.Message:
        data = self.status_msg.encode({
            "RearHitchPosition": self.quantise(status.position_pct),
            "StatusReserved1": 7, "StatusReserved2": 0xFFFFFF, "StatusReserved3": 0x3FFFF,
            "RearHitchPositionLimitStatus": status.limit_status,
            "RearHitchInWorkIndication": status.in_work,
            "RearHitchExitReasonCode": status.exit_code,
        }, scaling=True, strict=False)
        return can.Message(arbitration_id=self.status_id, is_extended_id=True, data=data)

    def decode_status(self, msg: can.Message) -> HitchStatus | None:
        """A status frame's content, None if it is another frame."""
        if not msg.is_extended_id or msg.arbitration_id != self.status_id:
            return None
        d = self.status_msg.decode(msg.data, decode_choices=False)
        return HitchStatus(float(d["RearHitchPosition"]), int(d["RearHitchInWorkIndication"]),
                           int(d["RearHitchPositionLimitStatus"]), int(d["RearHitchExitReasonCode"]))


class SensorSource(Protocol):
    """Where the ISOBUS backend gets the depth-sensor readings (the hitch bus carries only the hitch)."""

    def read(self) -> SensorFrame:
        ...


class IsobusBackend:
    """The real tractor: hitch over ISOBUS, sensors from a :class:`SensorSource`.

    Parameters
    ----------
    settings : IsobusSettings
    sensors : SensorSource
        LVDT, ultrasonic, draught, ... readings (the frame's hitch fields are filled in here).
    bus : can.BusABC
        An open python-can bus (see :func:`open_bus`); closed by :meth:`close`.
    clock : callable
        Monotonic seconds (status ages and the sender's schedule).
    """

    name = "isobus"

    def __init__(self, settings: IsobusSettings, sensors: SensorSource, bus: can.BusABC, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.settings, self.sensors, self.bus, self.clock = settings, sensors, bus, clock
        self.codec = HitchCodec(settings)
        self._lock = threading.Lock()
        self.status: HitchStatus | None = None
        self.status_time: float | None = None
        self._command_v: float | None = None
        self._command_time = -math.inf
        self.sent = 0
        self.last_sent_time: float | None = None
        self._closed = False
        self._stop = threading.Event()
        self._notifier = can.Notifier(bus, [self._on_message])
        self._sender = threading.Thread(target=self._send_loop, name="isobus-command", daemon=True)
        self._sender.start()

    # --- bus side -----------------------------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        status = self.codec.decode_status(msg)
        if status is not None:
            with self._lock:
                self.status, self.status_time = status, received_at(msg, self.clock)

    def status_age_s(self) -> float:
        """Age of the newest status (s); infinite before the first one."""
        with self._lock:
            return math.inf if self.status_time is None else self.clock() - self.status_time

    def _may_command(self, now: float) -> float | None:
        with self._lock:
            cmd, cmd_t, st_t = self._command_v, self._command_time, self.status_time
        timeout = self.settings.status_timeout
        if cmd is None or st_t is None or now - st_t > timeout or now - cmd_t > timeout:
            return None
        return cmd

    def _send_loop(self) -> None:
        period = self.settings.command_period
        start = self.clock()
        k = 1
        while not self._stop.is_set():
            # absolute schedule, like the control loop
            delay = start + k * period - self.clock()
            if delay > 0 and self._stop.wait(delay):
                break
            k = max(k + 1, int((self.clock() - start) / period) + 1)
            cmd = self._may_command(self.clock())
            if cmd is None:
                continue
            try:
                self.bus.send(self.codec.command_frame(cmd))
            except can.CanError:
                continue  # a full TX queue: the next period tries again; the status watchdog decides
            self.sent += 1
            self.last_sent_time = self.clock()

    def wait_for_status(self, timeout_s: float | None = None) -> HitchStatus:
        """Block until the first Rear Hitch Status (default: up to ``status_timeout``).

        Raises :class:`HardwareError` when none arrives: the tractor is not on the bus or not talking.
        """
        timeout = self.settings.status_timeout if timeout_s is None else timeout_s
        end = self.clock() + timeout
        while self.clock() < end:
            with self._lock:
                if self.status is not None:
                    return self.status
            self._stop.wait(min(self.settings.command_period / 10, max(end - self.clock(), 0)))
        raise HardwareError(f"no Rear Hitch Status (PGN {self.codec.status_pgn}) from the tractor within "
                            f"{timeout:g} s: is the bus connected and the tractor ECU on?")

    # --- loop side ----------------------------------------------------------------------------
    def read(self) -> SensorFrame:
        frame = self.sensors.read()
        with self._lock:
            status, st_t = self.status, self.status_time
        now = self.clock()
        if status is None:
            return replace(frame, hitch_fault="no Rear Hitch Status received yet")
        age = now - st_t
        fault = None
        if age > self.settings.status_timeout:
            fault = f"Rear Hitch Status is {age:.3f} s old (> {self.settings.status_timeout:g} s)"
        elif status.faulty:
            fault = "hitch reports a non-recoverable fault (limit status 6)"
        return replace(frame, hitch_status_pct=status.position_pct, saturated=status.saturated, hitch_fault=fault)

    def write(self, command_v: float | None) -> None:
        with self._lock:
            if command_v is None or not math.isfinite(command_v):
                self._command_v = None
            else:
                self._command_v, self._command_time = float(command_v), self.clock()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.write(None)
        self._stop.set()
        self._sender.join()
        self._notifier.stop()
        self.bus.shutdown()
