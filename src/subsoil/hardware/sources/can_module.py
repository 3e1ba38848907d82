"""A CAN sensor module (an analogue-to-CAN box): signals decoded with cantools from the user's DBC.

The sensors preset maps channels to DBC messages and signals (checked against the DBC when the preset
is loaded). Frames arrive on a python-can bus handed in by the caller; a :class:`can.Notifier` thread
(its reader blocks on the bus, waking every ``NOTIFIER_POLL_S`` only to see whether it should stop)
calls :meth:`CanSensorReader.on_message`, which decodes the messages the preset uses and keeps the
newest value of each of their signals with its arrival time (:func:`~subsoil.hardware.isobus.received_at`).
A test or a rig may call :meth:`~CanSensorReader.on_message` directly instead.

A decoded value outside the signal's DBC range is a reading with an error: J1939 modules send all
ones for "not available" and the range just below for "error", both above the signal's maximum. A
frame that does not decode (wrong length) is counted in ``malformed`` and otherwise ignored.

The sending side is here too, so a module and its reader share one codec: :func:`encode_frame` is the
frame a module sends of its channels' values (the rig's emulated module sends it), and
:class:`HeldReadings` the module's frames as a run reads them, without a bus or a clock (the sim
backend's ``--sensor-link can``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from fractions import Fraction

import can

from ...errors import ConfigError
from ..isobus import NOTIFIER_POLL_S, received_at
from .composite import ChannelJudge
from .reading import Reading
from .settings import raw_of

__all__ = ["CanSensorReader", "HeldReadings", "channels_by_message", "encode_frame", "message_period_s"]


def channels_by_message(channels) -> dict[str, list]:
    """The ``can`` ``channels`` (ChannelSettings) by the DBC message that carries them: message name ->
    ``[(signal name, channel)]``, in the preset's order."""
    out: dict[str, list] = {}
    for c in channels:
        out.setdefault(c.can_message, []).append((c.can_signal, c))
    return out


def message_period_s(message, fallback_s: float) -> float:
    """How often a module sends ``message`` (cantools Message): its DBC cycle time
    (``GenMsgCycleTime``), else ``fallback_s`` (s)."""
    return message.cycle_time / 1000.0 if message.cycle_time else float(fallback_s)


def encode_frame(message, carried, values: dict[str, float]) -> can.Message:
    """The frame a sensor module sends of ``message`` (cantools Message), encoded with cantools.

    ``carried`` pairs each signal with the channel (ChannelSettings) it carries, ``values`` holds the
    channels' values in their units. A value is turned into the signal's raw unit by inverting the
    channel's calibration and clipped to the signal's DBC range (the module's converter saturates one
    count inside the J1939 error codes); a signal without a value (none given, NaN, no root of the
    calibration in range) is sent as not available, all ones (SAE J1939-71).
    """
    data = {}
    for sig in message.signals:
        hi = sig.maximum if sig.maximum is not None else math.inf
        lo = sig.minimum if sig.minimum is not None else -math.inf
        data[sig.name] = ((1 << sig.length) - 1) * sig.scale + sig.offset  # not available
        for s_name, ch in carried:
            if s_name != sig.name or ch.name not in values:
                continue
            raw = raw_of(ch, values[ch.name], lo, hi)
            if math.isfinite(raw):
                data[sig.name] = min(max(raw, lo), hi)
    payload = message.encode(data, scaling=True, strict=False)
    return can.Message(arbitration_id=message.frame_id, is_extended_id=message.is_extended_frame, data=payload)


class CanSensorReader:
    """The ``source = "can"`` channels of a sensors preset, read from their sensor module's frames.

    Parameters
    ----------
    db : cantools Database
        The module's DBC (:meth:`SensorsSettings.load_dbc`).
    channels : sequence of ChannelSettings
        The channels that come from CAN.
    bus : can.BusABC, optional
        Listened to by a :class:`can.Notifier` until :meth:`close`; without one, feed
        :meth:`on_message` yourself. The bus is the caller's: :meth:`close` does not shut it down.
    clock : callable
        Monotonic seconds (the readings' times).
    """

    def __init__(self, db, channels, *, bus: can.BusABC | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._lock = threading.Lock()
        self._wanted: dict[tuple[int, bool], tuple] = {}  # (frame id, extended) -> (message, [(signal, channel)])
        for name, carried in channels_by_message(channels).items():
            msg = db.get_message_by_name(name)
            self._wanted[(msg.frame_id, bool(msg.is_extended_frame))] = (msg, [(s, c.name) for s, c in carried])
        self.channels = tuple(c.name for c in channels)
        self._latest: dict[str, Reading] = {}
        self.received = 0
        self.malformed = 0
        self._notifier = None if bus is None else can.Notifier(bus, [self.on_message], timeout=NOTIFIER_POLL_S)

    def on_message(self, msg: can.Message) -> None:
        """Decode ``msg`` if the preset uses it; keep its signals' values with the arrival time."""
        entry = self._wanted.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if entry is None or msg.is_error_frame or msg.is_remote_frame:
            return
        message, wanted = entry
        t = received_at(msg, self.clock)
        try:
            values = message.decode(bytes(msg.data), decode_choices=False, scaling=True)
        except Exception:  # cantools raises DecodeError and others for a short or garbled frame
            with self._lock:
                self.malformed += 1
            return
        readings = {}
        for sig_name, channel in wanted:
            value = float(values[sig_name])
            sig = message.get_signal_by_name(sig_name)
            lo, hi = sig.minimum, sig.maximum
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                unit = f" {sig.unit}" if sig.unit else ""
                span = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]{unit}"
                readings[channel] = Reading(math.nan, t, f"{message.name}.{sig_name} = {value:g}{unit} is outside "
                                                         f"its DBC range {span} (not available or error)")
            else:
                readings[channel] = Reading(value, t)
        with self._lock:
            self._latest.update(readings)
            self.received += 1

    def latest(self) -> dict[str, Reading]:
        """The newest reading of each channel received so far."""
        with self._lock:
            return dict(self._latest)

    def close(self) -> None:
        if self._notifier is not None:
            self._notifier.stop()
            self._notifier = None


class HeldReadings:
    """The ``can`` channels of a sensors preset as its sensor module delivers them, modelled without a bus.

    The sim backend as the machine the rig emulates (:class:`~subsoil.hardware.rig.devices.CanSensorModule`):
    each message the preset uses goes out every DBC cycle time from the run's start (:func:`message_period_s`;
    frame ``j`` at ``j`` periods, sampled at the last plant step at or before that time), carrying its
    channels' values encoded with cantools as the rig's module encodes them (:func:`encode_frame`), and
    is decoded as a run reads it (:class:`CanSensorReader`). A read at a time takes each message's newest
    frame at or before it, held until the next, and judges the channels as a tractor's sensor source
    does (:class:`~subsoil.hardware.sources.composite.ChannelJudge`: calibration, not available,
    staleness, plausible range, and the LVDT's age counted from its last good reading). Left out, as
    small against a 20 ms frame: the frame's time on the bus (about 0.5 ms at 250 kbit/s) and the
    adapter's latency. A message whose cycle time is shorter than the plant step has a frame on every
    step; the frames of one step carry that step's sample, so the newest is the one decoded.

    An LVDT the preset does not put on CAN (on an ADC, say) is not this link's: it is wired to the
    computer and read each cycle, as the direct sim reads it, so :meth:`read` gives no age for it and
    the backend's direct reading (age 0) stands. Refusing such a preset would refuse a machine the rig
    emulates (its CAN module and its ADC side by side) for no gain: what the link models, the frames'
    sampling and holding, applies only to what goes over CAN.

    Parameters
    ----------
    settings : SensorsSettings
        The preset whose ``can`` channels are carried (at least one).
    step_s : float
        The plant step (s): frames are sampled on its grid, and times are counted in steps.
    fallback_period_s : float
        Sending period of a message whose DBC gives no cycle time (s).
    supplied : dict
        The channels the twin gives a sensor module, with their units (channel -> unit,
        :data:`~subsoil.hardware.sim.TWIN_CHANNEL_UNITS`): a ``can`` channel not among them, or in
        another unit, is refused (a module would send it as not available for ever, or the twin's
        value in the wrong unit).
    """

    def __init__(self, settings, *, step_s: float, fallback_period_s: float, supplied: dict[str, str]) -> None:
        self.channels = settings.sourced("can")
        if not self.channels:
            raise ConfigError(f"{settings.where}: no channel comes from 'can', so a CAN sensor link carries nothing")
        for c in self.channels:
            if c.name not in supplied:
                gives = ", ".join(f"{name} in {unit}" for name, unit in supplied.items())
                raise ConfigError(f"{settings.where}: 'channels.{c.name}': the twin gives a sensor module no {c.name} "
                                  f"(it gives {gives}), so the CAN sensor link cannot carry it")
            if c.unit != supplied[c.name]:
                raise ConfigError(f"{settings.where}: 'channels.{c.name}.unit': the twin gives a sensor module "
                                  f"{c.name} in {supplied[c.name]}, not {c.unit}, so the CAN sensor link cannot carry it")
        db = settings.load_dbc()
        self.step_s = float(step_s)
        self._now_s = 0.0
        self.decoder = CanSensorReader(db, self.channels, clock=lambda: self._now_s)
        self._judge = ChannelJudge(self.channels)
        self.carries_lvdt = any(c.name == "lvdt" for c in self.channels)
        self.carried = channels_by_message(self.channels)  # message name -> [(signal, channel)]
        self.messages = {name: db.get_message_by_name(name) for name in self.carried}
        self.period_s = {name: message_period_s(m, fallback_period_s) for name, m in self.messages.items()}
        # each period in plant steps as an exact fraction: frame j's step is floor(j * ratio), no rounding drift
        step = Fraction(self.step_s).limit_denominator(10**6)
        self._ratio = {name: Fraction(p).limit_denominator(10**6) / step for name, p in self.period_s.items()}
        self._next = dict.fromkeys(self.messages, 0)  # index of each message's next frame
        self.sent = 0

    def frame_step(self, message: str, j: int) -> int:
        """The plant step frame ``j`` of ``message`` is sampled at."""
        r = self._ratio[message]
        return (j * r.numerator) // r.denominator

    def due(self, after_step: int, until_step: int) -> tuple[int, ...]:
        """The plant steps in ``(after_step, until_step]`` at which a frame not yet sent goes out."""
        out = set()
        for name, j in self._next.items():
            while (k := self.frame_step(name, j)) <= until_step:
                if k > after_step:
                    out.add(k)
                j += 1
        return tuple(sorted(out))

    def send(self, step: int, values: dict[str, float]) -> None:
        """Send the frames due at plant ``step`` with ``values`` (channel -> value in its unit, then)."""
        self._now_s = step * self.step_s
        for name, message in self.messages.items():
            k = self.frame_step(name, self._next[name])
            if k < step:
                raise RuntimeError(f"{name}: frame of step {k} skipped (sending step {step})")  # a caller's bug
            if k > step:
                continue
            while self.frame_step(name, self._next[name]) == step:  # more than one when sent faster than the steps
                self._next[name] += 1
                self.sent += 1
            self.decoder.on_message(encode_frame(message, self.carried[name], values))

    def read(self, step: int) -> tuple[dict, list, float | None]:
        """At plant ``step``: ``({SensorFrame field: value}, [(channel, why faulty)], age of the newest
        good LVDT reading in s)`` from the newest frames sent; the age is None when the LVDT is not on CAN."""
        now = step * self.step_s
        values, faults, age = self._judge.judge(self.decoder.latest(), now)
        return values, faults, (age if self.carries_lvdt else None)
