"""Discretisation of a continuous design for a controller sampled at ``fs``.

P, PID and PIDF are discretised by the same closed forms that the run-time PID uses
(:func:`subsoil.controllers.pid.pid_coefficients`), so the ``discrete`` model of the controller
JSON is exactly what runs on the tractor; for Tustin and ZOH they equal ``control.c2d`` of ``C(s)``
(tested). The ideal PID's derivative is a backward difference with every method (see
:mod:`subsoil.controllers.pid`). A lead (any proper ``C(s)``) goes through ``control.c2d``.
"""

from __future__ import annotations

import control

from ..controllers.pid import METHODS, pid_coefficients, pid_discrete_tf
from ..errors import SpecError
from .designs import Design

__all__ = ["discretise", "METHODS"]


def discretise(design: Design, fs: float, method: str = "tustin") -> control.TransferFunction:
    """``C(z)`` of ``design`` at sample rate ``fs`` (Hz) by ``method`` (tustin, zoh or matched)."""
    if method not in METHODS:
        raise SpecError(f"discretisation method must be one of {', '.join(METHODS)}, got {method!r}")
    if not fs > 0:
        raise SpecError(f"sample rate must be > 0 Hz, got {fs:g}")
    dt = 1.0 / fs
    if design.gains is not None:
        return pid_discrete_tf(pid_coefficients(design.gains, dt, method))
    return control.c2d(design.controller, dt, method=method)
