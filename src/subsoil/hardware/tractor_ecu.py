"""A tractor ECU on a python-can bus, for tests and the ``virtual`` interface (a real tractor has its own).

It receives the Hitch and PTO Commands, drives the hitch model :class:`subsoil.plant.hitch.Hitch`
towards the commanded position, and broadcasts the Rear Hitch Status every ``command_period``.
Between messages the hitch is advanced exactly (the model's zero-order-hold step over the elapsed
time, piecewise at each new command), so its motion does not depend on thread timing.

Test hooks: :meth:`TractorEcuSimulator.silence` stops the status messages (bus silence);
``limit_high_pct`` / ``limit_low_pct`` make the ECU refuse positions beyond them and report
"limited high/low"; ``fault = True`` reports a non-recoverable fault.

:class:`HitchWorldSensors` turns the simulated hitch into depth-sensor readings on flat ground, so
the whole loop runs end to end on the virtual bus.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import can
import numpy as np

from ..plant.hitch import Hitch
from .backend import SensorFrame
from .convert import DepthConversion
from .isobus import HitchCodec, HitchStatus, received_at
from .settings import IsobusSettings

__all__ = ["TractorEcuSimulator", "HitchWorldSensors"]


class TractorEcuSimulator:
    """Simulated tractor ECU (module docstring). Start with :meth:`start`, end with :meth:`stop`."""

    def __init__(self, hitch: Hitch, settings: IsobusSettings, bus: can.BusABC, *,
                 clock: Callable[[], float] = time.monotonic, limit_low_pct: float | None = None,
                 limit_high_pct: float | None = None) -> None:
        self.hitch, self.settings, self.bus, self.clock = hitch, settings, bus, clock
        self.codec = HitchCodec(settings)
        self.limit_low_pct, self.limit_high_pct = limit_low_pct, limit_high_pct
        self.fault = False
        self._lock = threading.Lock()
        self._state = hitch.initial_state(1)
        self._set_v = hitch.params.v_nominal
        self._t = clock()
        self._limit = 0
        self._silent = False
        self.commands: list[tuple[float, float]] = []  # (time, commanded %) as received
        self.statuses: list[tuple[float, float]] = []  # (time, reported %) as sent
        self._stop = threading.Event()
        self._notifier: can.Notifier | None = None
        self._thread = threading.Thread(target=self._status_loop, name="tractor-ecu", daemon=True)

    # --- hitch --------------------------------------------------------------------------------
    def _advance(self, now: float) -> None:
        dt = now - self._t
        if dt > 0:
            self._state, _ = self.hitch.step(self._state, np.array([self._set_v]), dt)
            self._t = now

    def position_v(self) -> float:
        """Hitch position now, in volt-equivalents of the set-point scale."""
        with self._lock:
            self._advance(self.clock())
            return float(self._state[0, 0])

    def _on_message(self, msg: can.Message) -> None:
        pct = self.codec.decode_command(msg)
        if pct is None:
            return
        with self._lock:
            now = received_at(msg, self.clock)
            self._advance(max(now, self._t))
            self.commands.append((now, pct))
            limit = 0
            if self.limit_high_pct is not None and pct > self.limit_high_pct:
                pct, limit = self.limit_high_pct, 2
            elif self.limit_low_pct is not None and pct < self.limit_low_pct:
                pct, limit = self.limit_low_pct, 3
            self._limit = limit
            self._set_v = self.codec.volts_from_percent(pct)

    # --- status -------------------------------------------------------------------------------
    def silence(self, silent: bool = True) -> None:
        """Stop (or resume) broadcasting the status."""
        self._silent = silent

    def _status_loop(self) -> None:
        period = self.settings.command_period
        start = self.clock()
        k = 0
        while not self._stop.is_set():
            delay = start + k * period - self.clock()
            if delay > 0 and self._stop.wait(delay):
                break
            k = max(k + 1, int((self.clock() - start) / period) + 1)
            if self._silent:
                continue
            with self._lock:
                self._advance(self.clock())
                pct = self.codec.percent_from_volts(float(self._state[0, 0]))
                status = HitchStatus(pct, 1, 6 if self.fault else self._limit, 0)
            try:
                self.bus.send(self.codec.status_frame(status))
            except can.CanError:
                continue
            self.statuses.append((self.clock(), self.codec.quantise(pct)))

    def start(self) -> TractorEcuSimulator:
        self._notifier = can.Notifier(self.bus, [self._on_message])
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop broadcasting and release the bus (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        if self._notifier is not None:
            self._notifier.stop()
        self.bus.shutdown()


class HitchWorldSensors:
    """Depth-sensor readings of a tine on flat ground, hung from the simulated ECU's hitch.

    Flat ground: tool height follows the hitch exactly (rigid tractor), so the working depth is
    ``depth_at_nominal_m - height_per_volt (x - v_nominal)``; the LVDT volts are those that the
    conversion reads as that depth. The depth is also reported as the truth.
    """

    def __init__(self, ecu: TractorEcuSimulator, conversion: DepthConversion, depth_at_nominal_m: float,
                 *, clock: Callable[[], float] = time.monotonic, speed_m_s: float = math.nan,
                 lvdt_noise_v: float = 0.0, rng: np.random.Generator | None = None) -> None:
        self.ecu, self.conversion, self.depth0 = ecu, conversion, float(depth_at_nominal_m)
        self.clock, self.speed_m_s = clock, speed_m_s
        # a real LVDT is never bit-identical twice; without noise the stuck-sensor check would trip
        self.lvdt_noise_v, self.rng = float(lvdt_noise_v), rng or np.random.default_rng()
        self._start = clock()

    def depth_m(self) -> float:
        p = self.ecu.hitch.params
        return self.depth0 - p.height_per_volt * (self.ecu.position_v() - p.v_nominal)

    def read(self) -> SensorFrame:
        d = self.depth_m()
        v = self.conversion.volts_from_depth(d) + self.lvdt_noise_v * float(self.rng.standard_normal())
        return SensorFrame(t_s=self.clock() - self._start, lvdt_v=v,
                           depth_true_m=d, speed_m_s=self.speed_m_s)
