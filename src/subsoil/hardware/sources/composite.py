"""One :class:`~subsoil.hardware.backend.SensorFrame` per cycle from a tractor's sensor channels.

:class:`ChannelSensors` is the sensor source of a real machine (the ``SensorSource`` the ISOBUS and
analogue backends take): on each :meth:`~ChannelSensors.read` it takes the newest raw reading of every
configured channel from its hardware source (CAN module, IIO ADC), calibrates it to the channel's
unit, judges it, and adds the GNSS sentences received since the last cycle with the ground speed.

A channel is *faulty* this cycle when it has no reading yet, its reading carries an error (a failed
read, a "not available" code), is older than the channel's staleness limit, or is not finite or
outside the channel's plausible range after calibration. The frame lists each faulty channel with its
reason in ``channel_faults``; the safety supervisor raises a fault of that channel's kind and reacts
as its table says (the depth channel: safe state; the others: logged, control goes on). A faulty
channel's value is NaN in the frame — the log then holds no number for it and the map drops those
samples — except the depth channel (``lvdt``), whose last reading stays in the frame so the log shows
what the sensor said; the supervisor does not let the controller act on it.

The GNSS channel is faulty when no GGA arrived within its staleness limit, the newest fix quality is
not one of the accepted ones, or the ground speed (VTG, else RMC) is missing, stale or implausible;
the speed is NaN then. The sentences themselves always pass through to the log: the map judges each
fix itself.

``t_s`` is the source's clock since it was opened; ``age_s`` the age of the newest good LVDT reading
(the watchdog's input), infinite before the first. :class:`ChannelJudge` keeps that reading's time from
cycle to cycle, so a cycle whose LVDT reading is bad (not available, a failed read) leaves the age
counting from the last good one; the sim's CAN sensor link judges its channels with it too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from ...runlog.gnss import FIX_QUALITY
from ..backend import SensorFrame
from .reading import Reading

__all__ = ["ChannelSensors", "ChannelJudge", "open_sensor_source", "judge", "judge_channels"]


def judge(channel, reading: Reading | None, now: float) -> tuple[float, str | None]:
    """The calibrated value of ``reading`` for ``channel`` (ChannelSettings) at ``now``, and why it is
    faulty (None when it is good). The value is NaN when there is none."""
    if reading is None:
        return math.nan, "no reading received"
    if reading.error:
        return math.nan, reading.error
    value = channel.calibrate(reading.raw) if math.isfinite(reading.raw) else math.nan
    u = channel.unit
    if not math.isfinite(value):
        return value, f"reading {value!r} {u} is not finite"
    age = now - reading.t
    if age > channel.staleness_s:
        return value, f"reading is {age:.3f} s old (> {channel.staleness_s:g} s)"
    if not channel.min <= value <= channel.max:
        return value, f"{value:.4g} {u} outside [{channel.min:g}, {channel.max:g}] {u}"
    return value, None


def judge_channels(channels, latest: dict[str, Reading], now: float) -> tuple[dict, list, float]:
    """The frame's values of ``channels`` (ChannelSettings) from their newest ``latest`` readings at
    ``now``: ``({SensorFrame field: value}, [(channel, why faulty)], when the newest good LVDT reading
    arrived)`` (-inf when none). A faulty channel's value is NaN, except the LVDT's (module docstring)."""
    values, faults, lvdt_t = {}, [], -math.inf
    for ch in channels:
        reading = latest.get(ch.name)
        value, problem = judge(ch, reading, now)
        if ch.name == "lvdt":
            if reading is not None and not reading.error and math.isfinite(value):
                lvdt_t = reading.t
            values[ch.frame_field] = value
        else:
            values[ch.frame_field] = value if problem is None else math.nan
        if problem is not None:
            faults.append((ch.name, problem))
    return values, faults, lvdt_t


class ChannelJudge:
    """The channels of a preset judged cycle after cycle (:func:`judge_channels`), with the watchdog's
    age: the time of the newest good LVDT reading is kept across cycles (a bad reading does not reset
    it), so the age counts from the last good one and is infinite only before the first.

    Parameters
    ----------
    channels : sequence of ChannelSettings
        The channels judged; the LVDT among them.
    """

    def __init__(self, channels) -> None:
        self.channels = tuple(channels)
        self._lvdt_t = -math.inf  # when the newest good LVDT reading arrived

    def judge(self, latest: dict[str, Reading], now: float) -> tuple[dict, list, float]:
        """``({SensorFrame field: value}, [(channel, why faulty)], age of the newest good LVDT reading
        in s)`` of the ``latest`` readings at ``now``."""
        values, faults, lvdt_t = judge_channels(self.channels, latest, now)
        self._lvdt_t = max(self._lvdt_t, lvdt_t)
        return values, faults, now - self._lvdt_t


class ChannelSensors:
    """The sensor source assembled from channel sources.

    Parameters
    ----------
    settings : SensorsSettings
    sources : sequence
        Hardware sources of channel readings: objects with ``latest() -> {channel: Reading}`` and
        ``close()`` (:class:`~.can_module.CanSensorReader`, :class:`~.iio.IioAdcSource`).
    gnss : GnssReceiver, optional
    clock : callable
        Monotonic seconds, the same clock the sources stamp their readings with.
    owned : sequence
        Further things to close with the source (a CAN bus it opened itself).
    """

    def __init__(self, settings, sources=(), *, gnss=None, clock: Callable[[], float] = time.monotonic,
                 owned=()) -> None:
        self.settings, self.sources, self.gnss, self.clock = settings, tuple(sources), gnss, clock
        self._owned = tuple(owned)
        self._t0 = clock()
        self._judge = ChannelJudge(settings.channels)
        self._closed = False

    def _gnss_part(self, now: float) -> tuple[dict, tuple[str, str] | None]:
        g = self.gnss
        s = self.settings.gnss
        out = {"nmea": g.drain()}
        fix, speed = g.fix, g.speed
        if fix is not None:
            out["gnss_fix_quality"] = int(fix.raw)
        problem = None
        if fix is None:
            problem = g.lost or "no GGA fix received"
        elif now - fix.t > s.staleness:
            problem = f"newest GGA is {now - fix.t:.3f} s old (> {s.staleness:g} s)"
            if g.lost:
                problem += f"; {g.lost}"
        elif int(fix.raw) not in s.fix_qualities:
            q = int(fix.raw)
            accepted = ", ".join(str(a) for a in s.fix_qualities)
            problem = f"fix quality {q} ({FIX_QUALITY.get(q, 'unknown')}) is not accepted ({accepted})"
        if speed is None:
            problem = problem or "no ground speed (VTG or RMC) received"
        elif now - speed.t > s.staleness:
            problem = problem or f"newest ground speed is {now - speed.t:.3f} s old (> {s.staleness:g} s)"
        elif not s.speed_min <= speed.raw <= s.speed_max:
            problem = problem or (f"ground speed {speed.raw:.3g} m/s outside [{s.speed_min:g}, "
                                  f"{s.speed_max:g}] m/s")
        else:
            out["speed_m_s"] = float(speed.raw)
        return out, (None if problem is None else ("gnss", problem))

    def read(self) -> SensorFrame:
        """This cycle's frame (never raises for a sensor's state: faults go into ``channel_faults``)."""
        latest: dict[str, Reading] = {}
        for src in self.sources:
            latest.update(src.latest())
        now = self.clock()  # after the reads: the frame's time is when its readings were in
        values, faults, age = self._judge.judge(latest, now)
        values.setdefault("lvdt_v", math.nan)
        if self.gnss is not None:
            extra, fault = self._gnss_part(now)
            values.update(extra)
            if fault is not None:
                faults.append(fault)
        return SensorFrame(t_s=now - self._t0, age_s=age, channel_faults=tuple(faults), **values)

    def close(self) -> None:
        """Stop the readers and release what the source opened (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for part in (*self.sources, *((self.gnss,) if self.gnss is not None else ())):
            part.close()
        for thing in self._owned:
            thing.shutdown()

    def __enter__(self) -> ChannelSensors:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_sensor_source(settings, *, can_bus=None, clock: Callable[[], float] = time.monotonic) -> ChannelSensors:
    """Open every source a sensors preset names and return the :class:`ChannelSensors` over them.

    Parameters
    ----------
    settings : SensorsSettings
        From :func:`~subsoil.hardware.sources.load_sensors`.
    can_bus : can.BusABC, optional
        The bus of the CAN sensor module; it stays the caller's (not shut down on close). Without one,
        the preset's ``[can]`` interface and channel are opened (and closed with the source).
    clock : callable
        Monotonic seconds for every reading's time stamp.

    A missing IIO device or channel file, a CAN bus or GNSS receiver that cannot be opened is a
    one-line :class:`~subsoil.errors.HardwareError`; whatever was opened before is closed again.
    """
    from ..isobus import open_bus  # noqa: PLC0415
    from .can_module import CanSensorReader  # noqa: PLC0415
    from .gnss import open_gnss  # noqa: PLC0415
    from .iio import IioAdcSource  # noqa: PLC0415

    sources, owned, gnss = [], [], None
    try:
        if settings.sourced("iio"):
            sources.append(IioAdcSource(settings.iio, settings.sourced("iio"), clock=clock))
        if settings.sourced("can"):
            bus = can_bus
            if bus is None:
                c = settings.can
                bus = open_bus(c.interface, c.channel, bitrate=c.bitrate)
                owned.append(bus)
            sources.append(CanSensorReader(settings.load_dbc(), settings.sourced("can"), bus=bus, clock=clock))
        if settings.gnss is not None:
            gnss = open_gnss(settings.gnss, clock=clock)
    except BaseException:
        for part in sources:
            part.close()
        for bus in owned:
            bus.shutdown()
        raise
    return ChannelSensors(settings, sources, gnss=gnss, clock=clock, owned=owned)
