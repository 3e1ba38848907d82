"""``NoController`` (type "none"): the uncontrolled machine, the hitch held at its nominal set point."""

from __future__ import annotations

import math

import numpy as np

from .base import ManualMode

__all__ = ["NoController"]


class NoController(ManualMode):
    """Holds ``v_nominal`` (V) whatever the depth; manual mode outputs the manual command.

    ``fault`` latches (until :meth:`reset`) for elements whose input was not finite, like the others.

    It keeps the :class:`~subsoil.controllers.base.Controller` interface so the uncontrolled runs
    go through the same loop as the controlled ones.
    """

    def __init__(self, fs: float, *, v_min: float, v_max: float, v_nominal: float) -> None:
        self.fs = float(fs)
        self.v_min, self.v_max, self.v_nominal = float(v_min), float(v_max), float(v_nominal)
        self.reset()

    def reset(self) -> None:
        self._manual = None
        self.fault = np.asarray(False)


    def step(self, measurement, setpoint, dt: float, *, saturated=None) -> np.ndarray:
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        shape = np.broadcast_shapes(np.shape(measurement), np.shape(setpoint))
        bad = ~(np.isfinite(np.asarray(measurement, float)) & np.isfinite(np.asarray(setpoint, float)))
        self.fault = np.broadcast_to(bad, shape) | (self.fault if np.shape(self.fault) == shape else False)
        level = self.v_nominal if self._manual is None else self._manual
        return np.array(np.broadcast_to(level, shape), float)
