"""ISOBUS (ISO 11783) hitch backend over python-can, and the codec of its two messages.

Messages (``isobus_hitch.dbc``, decoded and encoded with cantools; layout and scaling from the
ISO 11783-7 / J1939-71 SPN tables):

- PGN 65090 Hitch and PTO Commands, implement -> tractor, every ``command_period`` (100 ms; when
  exactly is below): byte 2 is the rear hitch position command, 0.4 %/bit; the other fields are sent
  as "not available".
- PGN 65093 Rear Hitch Status, tractor -> implement: position (byte 1, 0.4 %/bit), limit status
  (byte 2 bits 4-6), in-work indication (bits 7-8), nominal lower link force (byte 3, SPN 1881,
  0.8 %/bit from -100 %), draft (bytes 4-5, SPN 1879, 10 N/bit from -320 kN), exit/reason code
  (byte 6 bits 1-6).

On the bus the backend is a control function of its own (:mod:`subsoil.hardware.isobus_network`):
it claims an address with the preset's NAME before it sends anything, finds the tractor ECU by the
NAME in the tractor's Address Claimed (asking every CF for its claim once it holds an address), and
takes a Rear Hitch Status only by PGN and the tractor's source address; the priority and the rest
of the identifier may differ. Depth commands are volts of the hitch set-point scale (what the
controllers output); the preset maps them to hitch percent linearly (``volts_at_0_pct``,
``volts_at_100_pct``) and back, clamped to 0-100 % and quantised to the message's 0.4 % steps.

What each state of the bus and each value of the status does (a *hitch fault* is a reason text in
the frame's ``hitch_fault``: the sender stops at once, the supervisor goes to ``safe``):

================================= ============================================= ==================================
what                               value                                         reaction
================================= ============================================= ==================================
our address                        claiming (250 ms), lost, cannot claim          hitch fault, nothing sent
tractor ECU                        no claimed NAME matches ``[isobus.tractor]``   hitch fault
Rear Hitch Status                  none yet, or older than ``status_timeout``     hitch fault
Rear Hitch Status                  from another source address                   ignored
position                           0-250 (0-100 %)                               ``hitch_status_pct``
position                           0xFF not available, 0xFB-0xFD reserved        ``hitch_status_pct`` NaN; hitch
                                                                                 fault once it lasts
                                                                                 ``status_timeout``
position                           0xFE error                                    hitch fault
in-work indication                 0 not in work, 1 in work                      reported (``in_work``)
in-work indication                 2 error                                       hitch fault
in-work indication                 3 not available                               none (an optional parameter)
limit status                       0 not limited                                 ``saturated`` False
limit status                       1 operator limited, 2 high, 3 low             ``saturated`` (anti-windup holds)
limit status                       4, 5 reserved, 7 not available                ``saturated`` False (no limit
                                                                                 information)
limit status                       6 non-recoverable fault                       hitch fault
exit/reason code                   0 no reason, 63 not available                 none
exit/reason code                   1-61 (e.g. 3 operator override, 5 remote      hitch fault: the tractor left
                                   command timeout, 21 hitch locked out)         (or refuses) remote control
exit/reason code                   62 error                                      hitch fault
lower link force, draft            valid                                         ``link_force_pct``, ``draft_n``
lower link force, draft            error, not available, reserved                NaN, no reaction
================================= ============================================= ==================================

An exit/reason code stays until the tractor reports 0 again: a tractor that left remote control (for
instance with 5 after our commands stopped during an outage) takes commands again only once the
operator has re-enabled it there, and reports "no reason" from then on, so the fault clears with it.

The rear draft is the tractor's measurement of the implement's whole pull at the hitch (tine, frame
and wheels). When the sensors give no draught reading (``draught_n`` NaN) the frame takes the draft
of a fresh status instead; a draught sensor of the sensor source always wins.

When the command goes out. The loop's write sends the fresh command at once when the previous
command left at least ``command_period - command_early`` ago, so a 30 Hz loop sends on every third
cycle, 100 ms apart, and the hitch gets each command as the controller computed it rather than up
to one period later on a schedule of the backend's own. A repeat thread keeps the message going
when the loop writes less often: it resends the held command once ``command_period +
command_early`` passed without a send. Either sends only while there is no hitch fault, through the
network manager (so never from an address not held), and neither sends a command the loop has not
refreshed for ``status_timeout`` (a stalled loop must not keep the hitch commanded).
"""

from __future__ import annotations

import math
import random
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
from .isobus_network import AddressClaimer, NetworkManager, frame_id, parse_frame
from .j1939 import Name, value_range
from .settings import IsobusSettings

__all__ = ["HitchCodec", "HitchStatus", "HeldCommand", "received_at", "IsobusBackend", "SensorSource", "LIMIT_STATUS",
           "IN_WORK", "EXIT_REASON", "NOTIFIER_POLL_S", "load_dbc", "open_bus"]

#: Rear hitch position limit status values (3 bits, SPN 5151).
LIMIT_STATUS = {0: "not limited", 1: "operator limited", 2: "limited high", 3: "limited low", 4: "reserved",
                5: "reserved", 6: "non-recoverable fault", 7: "not available"}
#: Rear hitch in-work indication values (2 bits, SPN 1877).
IN_WORK = {0: "not in work", 1: "in work", 2: "error", 3: "not available"}
#: Rear hitch exit/reason code values (6 bits, SPN 5819); 10-19 and 22-48 are reserved, 49-61 the maker's.
EXIT_REASON = {0: "no reason", 1: "required level of operator presence not detected",
               2: "implement released control of function", 3: "operator override of function",
               4: "operator control not in valid position", 5: "remote command timeout",
               6: "remote command out of range or invalid", 7: "function not calibrated", 8: "operator control fault",
               9: "function fault", 20: "hydraulic oil level too low", 21: "hitch locked out", 62: "error",
               63: "not available"}
_SATURATING = (1, 2, 3)
_EXIT_NONE = (0, 63)
_NAN = math.nan
#: How long a notifier's reader blocks on an idle bus (s): the wait of :meth:`IsobusBackend.close`.
NOTIFIER_POLL_S = 0.1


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
    """A decoded Rear Hitch Status (module docstring for what each value means).

    ``position_pct``, ``link_force_pct`` and ``draft_n`` are NaN when the tractor sends no usable value;
    ``position_range`` then says why ('error', 'not available' or 'reserved'; 'valid' otherwise).
    ``in_work``, ``limit_status`` and ``exit_code`` are the raw codes.
    """

    position_pct: float
    in_work: int
    limit_status: int
    exit_code: int
    link_force_pct: float = _NAN
    draft_n: float = _NAN
    position_range: str = "valid"

    @property
    def saturated(self) -> bool:
        """The hitch cannot follow the command further (limit status 1-3): hold the integrator."""
        return self.limit_status in _SATURATING

    @property
    def fault(self) -> str | None:
        """Why this status alone makes the hitch channel unusable, or None."""
        if self.position_range == "error":
            return "tractor reports an error for the rear hitch position"
        if self.in_work == 2:
            return "tractor reports an error for the rear hitch in-work indication"
        if self.limit_status == 6:
            return "hitch reports a non-recoverable fault (limit status 6)"
        if self.exit_code not in _EXIT_NONE:
            reason = EXIT_REASON.get(self.exit_code, "manufacturer specific" if 49 <= self.exit_code <= 61
                                     else "reserved")
            return f"tractor left remote control of the rear hitch: exit/reason code {self.exit_code} ({reason})"
        return None

    @property
    def faulty(self) -> bool:
        return self.fault is not None


class HitchCodec:
    """Encode and decode the hitch messages (signals and scaling from the DBC, IDs from the preset)."""

    def __init__(self, settings: IsobusSettings) -> None:
        self.settings = settings
        db = load_dbc()
        self.command_msg = db.get_message_by_name("HitchPtoCommand")
        self.status_msg = db.get_message_by_name("RearHitchStatus")
        self.command_pgn = cantools.j1939.pgn_from_frame_id(self.command_msg.frame_id)
        self.status_pgn = cantools.j1939.pgn_from_frame_id(self.status_msg.frame_id)
        sig = self.status_msg.get_signal_by_name
        self._position, self._force, self._draft = sig("RearHitchPosition"), sig("RearNominalLowerLinkForce"), \
            sig("RearDraft")
        self._command = self.command_msg.get_signal_by_name("RearHitchPositionCommand")

    # --- mapping ------------------------------------------------------------------------------
    def percent_from_volts(self, volts: float) -> float:
        """Hitch percent of a set-point voltage, clamped to 0-100 % (not quantised)."""
        s = self.settings
        pct = 100.0 * (volts - s.volts_at_0_pct) / (s.volts_at_100_pct - s.volts_at_0_pct)
        return min(max(pct, 0.0), 100.0)

    def volts_from_percent(self, pct: float) -> float:
        s = self.settings
        return s.volts_at_0_pct + pct / 100.0 * (s.volts_at_100_pct - s.volts_at_0_pct)

    def quantise(self, pct: float) -> float:
        """The percent the 0.4 %/bit byte actually carries."""
        scale = self._position.scale
        return round(pct / scale) * scale

    def _command_raw(self, volts: float) -> int:
        return round(self.percent_from_volts(volts) / self._command.scale)

    def received_volts(self, volts: float) -> float:
        """The set point a tractor holds for a command of ``volts``: the command frame's byte (clamped
        to 0-100 %, in the message's steps) read back into volts, as the tractor's ECU reads it."""
        return self.volts_from_percent(self._command_raw(volts) * self._command.scale)

    # --- commands -----------------------------------------------------------------------------
    def command_frame(self, volts: float, source: int) -> can.Message:
        """Hitch and PTO Commands from ``source`` with ``volts`` as the rear hitch position; the rest "not available".

        J1939 marks a field not available with all ones, written here as raw values.
        """
        raw = {s.name: (1 << s.length) - 1 for s in self.command_msg.signals}
        raw["RearHitchPositionCommand"] = self._command_raw(volts)
        data = self.command_msg.encode(raw, scaling=False, strict=False)
        return can.Message(arbitration_id=frame_id(self.settings.priority, self.command_pgn, source),
                           is_extended_id=True, data=data)

    def decode_command(self, msg: can.Message) -> float | None:
        """Rear hitch position command (%) of a Hitch and PTO Commands frame from any source, else None."""
        info = parse_frame(msg)
        if info is None or info.pgn != self.command_pgn or len(msg.data) != 8:
            return None
        return float(self.command_msg.decode(msg.data, decode_choices=False)["RearHitchPositionCommand"])

    # --- status -------------------------------------------------------------------------------
    @staticmethod
    def _physical(signal, raw: int) -> float:
        return signal.scale * raw + signal.offset

    @staticmethod
    def _raw(signal, value: float) -> int:
        if not math.isfinite(value):
            return (1 << signal.length) - 1  # not available
        return round((value - signal.offset) / signal.scale)

    def status_raw(self, status: HitchStatus) -> dict[str, int]:
        """The raw signal values of ``status`` (NaN -> not available, position_range 'error' -> 0xFE)."""
        position = 0xFE if status.position_range == "error" else self._raw(self._position, status.position_pct)
        return {"RearHitchPosition": position, "StatusReserved1": 7,
                "RearHitchPositionLimitStatus": status.limit_status, "RearHitchInWorkIndication": status.in_work,
                "RearNominalLowerLinkForce": self._raw(self._force, status.link_force_pct),
                "RearDraft": self._raw(self._draft, status.draft_n),
                "RearHitchExitReasonCode": status.exit_code, "StatusReserved2": (1 << 18) - 1}

    def status_frame_raw(self, raw: dict[str, int], source: int, *, priority: int | None = None) -> can.Message:
        """A Rear Hitch Status from raw signal values (for a simulated tractor and its fault injection)."""
        data = self.status_msg.encode(raw, scaling=False, strict=False)
        prio = self.settings.priority if priority is None else priority
        return can.Message(arbitration_id=frame_id(prio, self.status_pgn, source), is_extended_id=True, data=data)

    def status_frame(self, status: HitchStatus, source: int) -> can.Message:
        return self.status_frame_raw(self.status_raw(status), source)

    def decode_status(self, msg: can.Message) -> HitchStatus | None:
        """A Rear Hitch Status frame's content (any source, any priority), None if it is another frame."""
        info = parse_frame(msg)
        if info is None or info.pgn != self.status_pgn or len(msg.data) != 8:
            return None
        d = self.status_msg.decode(msg.data, decode_choices=False, scaling=False)
        pos_raw = int(d["RearHitchPosition"])
        pos_range = value_range(pos_raw, self._position.length)
        return HitchStatus(
            position_pct=self._physical(self._position, pos_raw) if pos_range == "valid" else _NAN,
            in_work=int(d["RearHitchInWorkIndication"]), limit_status=int(d["RearHitchPositionLimitStatus"]),
            exit_code=int(d["RearHitchExitReasonCode"]),
            link_force_pct=self._measured(self._force, int(d["RearNominalLowerLinkForce"])),
            draft_n=self._measured(self._draft, int(d["RearDraft"])), position_range=pos_range)

    def _measured(self, signal, raw: int) -> float:
        return self._physical(signal, raw) if value_range(raw, signal.length) == "valid" else _NAN


class SensorSource(Protocol):
    """Where the ISOBUS backend gets the depth-sensor readings (the hitch bus carries only the hitch)."""

    def read(self) -> SensorFrame:
        ...


class HeldCommand:
    """The hitch set point an ISOBUS tractor holds, modelled without a bus (the twin as that tractor).

    The command goes out by :class:`IsobusBackend`'s rule: a write sends when the previous command
    left at least ``loop_send_gap`` ago (every third cycle of a 30 Hz loop). The tractor then holds
    what the frame carries (:meth:`HitchCodec.received_volts`: 0-100 %, 0.4 % steps) until the next
    one. Left out, as small against a 100 ms period: the frame's time on the bus (about 0.5 ms at
    250 kbit/s) and the receiving ECU's latency; and the repeat of a loop slower than 10 Hz.
    """

    def __init__(self, settings: IsobusSettings) -> None:
        self.codec, self.gap = HitchCodec(settings), settings.loop_send_gap
        self.sent_at: float | None = None
        self.held_v: float | None = None

    def hold(self, command_v: float, t_s: float) -> float:
        """The set point [V] the tractor holds after the loop writes ``command_v`` at time ``t_s`` [s]."""
        if self.sent_at is None or t_s - self.sent_at >= self.gap:
            self.held_v, self.sent_at = self.codec.received_volts(command_v), t_s
        return self.held_v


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
        Monotonic seconds (status ages, the claim's timing and the sender's schedule).
    iso_name : Name, optional
        Our ISO 11783 NAME; default the preset's ``[isobus.name]``.
    rng : random.Random, optional
        Source of the Cannot Claim delay.
    """

    name = "isobus"

    def __init__(self, settings: IsobusSettings, sensors: SensorSource, bus: can.BusABC, *,
                 clock: Callable[[], float] = time.monotonic, iso_name: Name | None = None,
                 rng: random.Random | None = None) -> None:
        self.settings, self.sensors, self.bus, self.clock = settings, sensors, bus, clock
        self.codec = HitchCodec(settings)
        s = settings
        claimer = AddressClaimer(iso_name or s.name, s.preferred_address,
                                 address_range=(s.address_first, s.address_last), claim_wait_s=s.claim_wait,
                                 cannot_claim_delay_s=s.cannot_claim_delay, rng=rng)
        self.network = NetworkManager(bus, claimer, clock=clock)
        self._lock = threading.Lock()
        self.status: HitchStatus | None = None
        self.status_time: float | None = None
        self._no_position_since: float | None = None
        self._command_v: float | None = None
        self._command_time = -math.inf
        self.sent = 0
        self.ignored = 0  # hitch statuses from another source than the tractor ECU
        self.last_sent_time: float | None = None
        self._closed = False
        self._stop = threading.Event()
        self._notifier = can.Notifier(bus, [self._on_message], timeout=NOTIFIER_POLL_S)
        self.network.start()  # our Address Claimed is the first frame we send
        self._send_lock = threading.Lock()
        self._sender = threading.Thread(target=self._repeat_loop, name="isobus-command-repeat", daemon=True)
        self._sender.start()

    # --- bus side -----------------------------------------------------------------------------
    @property
    def address(self) -> int | None:
        """Our source address now, None while we hold none (claiming, lost, cannot claim)."""
        return self.network.address

    @property
    def tractor_address(self) -> int | None:
        """The tractor ECU's source address, from its Address Claimed; None while none is known."""
        found = self.network.find(self.settings.tractor)
        return None if found is None else found[0]

    def _on_message(self, msg: can.Message) -> None:
        self.network.on_message(msg)
        status = self.codec.decode_status(msg)
        if status is None:
            return
        if parse_frame(msg).source != self.tractor_address:
            self.ignored += 1
            return
        t = received_at(msg, self.clock)
        with self._lock:
            self.status, self.status_time = status, t
            if status.position_range == "valid":
                self._no_position_since = None
            elif self._no_position_since is None:
                self._no_position_since = t

    def status_age_s(self) -> float:
        """Age of the newest status (s); infinite before the first one."""
        with self._lock:
            return math.inf if self.status_time is None else self.clock() - self.status_time

    def hitch_fault(self, now: float | None = None) -> str | None:
        """Why the hitch cannot be commanded now (module docstring's table), or None."""
        now = self.clock() if now is None else now
        state = self.network.state
        if self.network.address is None:
            return f"no source address on the bus (address claim: {state})"
        if self.tractor_address is None:
            t = self.settings.tractor
            return (f"no tractor ECU on the bus (no Address Claimed with industry group {t.industry_group}, "
                    f"device class {t.device_class}, function {t.function})")
        with self._lock:
            status, st_t, no_pos = self.status, self.status_time, self._no_position_since
        timeout = self.settings.status_timeout
        if status is None:
            return "no Rear Hitch Status received yet"
        if now - st_t > timeout:
            return f"Rear Hitch Status is {now - st_t:.3f} s old (> {timeout:g} s)"
        if status.fault:
            return status.fault
        if no_pos is not None and now - no_pos > timeout:
            return (f"no usable rear hitch position for {now - no_pos:.3f} s (> {timeout:g} s): "
                    f"{status.position_range}")
        return None

    def _command_to_send(self, now: float) -> float | None:
        with self._lock:
            cmd, cmd_t = self._command_v, self._command_time
        if cmd is None or now - cmd_t > self.settings.status_timeout or self.hitch_fault(now) is not None:
            return None
        return cmd

    def _send_due(self, min_gap_s: float) -> None:
        """Send the held command if the previous one left at least ``min_gap_s`` ago (either thread)."""
        with self._send_lock:
            now = self.clock()
            if self.last_sent_time is not None and now - self.last_sent_time < min_gap_s:
                return
            cmd = self._command_to_send(now)
            # through the network manager: never from an address we do not hold (False: nothing sent)
            if cmd is not None and self.network.send(lambda source: self.codec.command_frame(cmd, source)):
                self.sent += 1
                self.last_sent_time = now

    def _repeat_loop(self) -> None:
        gap = self.settings.repeat_gap
        while not self._stop.is_set():
            with self._send_lock:
                last = self.last_sent_time
            wait = gap if last is None else max(last + gap - self.clock(), 0.0)
            if wait > 0 and self._stop.wait(wait):
                break
            self._send_due(gap)

    def wait_for_status(self, timeout_s: float | None = None) -> HitchStatus:
        """Block until the first Rear Hitch Status from the tractor ECU (default: up to ``connect_timeout``).

        Raises :class:`HardwareError` when none arrives, saying what is missing (our address, the
        tractor's claim, its status).
        """
        timeout = self.settings.connect_timeout if timeout_s is None else timeout_s
        end = self.clock() + timeout
        while self.clock() < end:
            with self._lock:
                if self.status is not None:
                    return self.status
            self._stop.wait(min(self.settings.command_period / 10, max(end - self.clock(), 0)))
        raise HardwareError(f"no Rear Hitch Status (PGN {self.codec.status_pgn}) from the tractor within "
                            f"{timeout:g} s ({self.hitch_fault()}): is the bus connected and the tractor ECU on?")

    # --- loop side ----------------------------------------------------------------------------
    def read(self) -> SensorFrame:
        frame = self.sensors.read()
        now = self.clock()
        fault = self.hitch_fault(now)
        with self._lock:
            status, st_t = self.status, self.status_time
        if status is None or now - st_t > self.settings.status_timeout:
            return replace(frame, hitch_fault=fault)
        draught = frame.draught_n if math.isfinite(frame.draught_n) else status.draft_n
        return replace(frame, hitch_status_pct=status.position_pct, saturated=status.saturated, hitch_fault=fault,
                       draught_n=draught)

    def write(self, command_v: float | None) -> None:
        with self._lock:
            if command_v is None or not math.isfinite(command_v):
                self._command_v = None
            else:
                self._command_v, self._command_time = float(command_v), self.clock()
        if command_v is not None and math.isfinite(command_v):
            self._send_due(self.settings.loop_send_gap)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.write(None)
        self._stop.set()
        self._sender.join()
        self._notifier.stop()
        self.network.stop()
        self.bus.shutdown()
