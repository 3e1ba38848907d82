"""The ``sim`` backend: the digital twin (:class:`subsoil.sim.twin.Twin`) as the machine.

Each :meth:`SimBackend.write` holds the command for one control period of simulated time, so the loop
runs in real time with the real clock, or as fast as the computer can with a virtual clock. The
conversion the loop needs is the twin's own wheel calibration, so the loop measures depth exactly as
the simulator's controller path does. The twin has no hitch status: ``saturated`` is reported when
the hitch sits on an end stop. The pass ends (``StopIteration``) when the tine reaches its length.
The twin carries no GNSS, so sim logs have no NMEA (a GeoPackage export says so).
"""

from __future__ import annotations

import math

import numpy as np

from .backend import SensorFrame
from .convert import DepthConversion

__all__ = ["SimBackend"]


class SimBackend:
    """Drive ``twin`` (batch 1) one control period per command.

    Parameters
    ----------
    twin : Twin
    period_s : float
        Control period (s); a whole number of the twin's plant steps.
    """

    name = "sim"

    def __init__(self, twin, period_s: float) -> None:
        if twin.batch != 1:
            raise ValueError("the sim backend drives one field (batch=1)")
        steps = period_s / twin.dt
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            from ..errors import ConfigError  # noqa: PLC0415

            raise ConfigError(f"control period {period_s:g} s is not a whole number of the twin's "
                              f"{twin.dt:g} s plant steps (choose a rate that divides {1 / twin.dt:g} Hz)")
        self.twin, self.period_s = twin, float(period_s)
        self._readings = twin.readings()
        self._last_v = twin.machine.hitch.v_nominal
        hp = twin.machine.hitch
        self._v_min, self._v_max = hp.v_min, hp.v_max
        self.closed = False

    def conversion(self) -> DepthConversion:
        """Volts -> depth with the twin's calibration and wheel geometry."""
        return DepthConversion.from_wheel(self.twin.machine.wheel_sensor, self.twin.calibration)

    def read(self) -> SensorFrame:
        r = self._readings
        if self.twin.x_tine > self.twin.length:
            raise StopIteration  # end of the simulated pass
        pos = float(r.hitch_position_v[0])
        at_stop = pos <= self._v_min or pos >= self._v_max
        return SensorFrame(t_s=float(r.t_s), lvdt_v=float(r.lvdt_v[0]), ultrasonic_m=float(r.ultrasonic_m[0]),
                           draught_n=float(r.draught_n[0]), moisture_pct=float(r.moisture_pct[0]),
                           speed_m_s=self.twin.speed, depth_true_m=float(r.depth_true_m[0]), saturated=at_stop)

    def write(self, command_v: float | None) -> None:
        if self.closed:
            return
        # no command: the hitch valve keeps its last set point (what a real hitch does when the
        # implement stops commanding and the tractor has not yet taken over)
        v = self._last_v if command_v is None or not math.isfinite(command_v) else float(command_v)
        self._last_v = v
        self._readings = self.twin.advance(np.array([v]), self.period_s)

    def close(self) -> None:
        self.closed = True
