"""Run-time discrete transfer function (lead compensator, or any ``C(z)``) as second-order sections.

``C(z)`` from the controller JSON is split by :func:`scipy.signal.tf2sos` into biquads, each run in
transposed direct form II (the form with the best round-off for cascaded sections)::

    y = b0 x + s1
    s1 = b1 x - a1 y + s2
    s2 = b2 x - a2 y

so a high-order polynomial is never evaluated as one recursion. Inputs and the command follow
:mod:`subsoil.controllers.base`: ``e = d_meas - d_ref``, ``v = v_nominal + C(z) e`` clipped to the limits.

Edges: a non-finite input holds that element's last command and latches ``fault``; ``dt`` other than
``1/fs`` (beyond ``dt_rtol``) raises ``ValueError``, because fixed coefficients cannot be re-timed (the
PID can, from its continuous gains). Manual mode outputs the given command while the sections keep
filtering the error; on return to automatic the difference between the manual command and the
sections' output is faded out geometrically at the rate of the slowest pole of ``C(z)`` (held if
``C(z)`` has a pole on the unit circle), so nothing jumps. There is no integrator to wind up in a lead
compensator; an integrating ``C(z)`` given here gets output clipping only.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from ..errors import ConfigError
from .base import ManualMode

__all__ = ["DiscreteTF"]


class DiscreteTF(ManualMode):
    """Batched ``C(z)`` in second-order sections.

    Parameters
    ----------
    num, den : sequence of float
        ``C(z)`` coefficients, highest power of ``z`` first (V/m, height convention).
    fs : float
        Sample rate (Hz) the coefficients hold for.
    v_min, v_max, v_nominal : float
        Command limits and operating point (V).
    dt_rtol : float
        Accepted relative deviation of ``dt`` from ``1/fs``.
    """

    def __init__(self, num, den, fs: float, *, v_min: float, v_max: float, v_nominal: float,
                 dt_rtol: float = 1e-6) -> None:
        num = np.atleast_1d(np.asarray(num, float))
        den = np.atleast_1d(np.asarray(den, float))
        if num.size > den.size:
            raise ConfigError("discrete controller is not causal (numerator order above denominator order)")
        if not (math.isfinite(fs) and fs > 0):
            raise ConfigError(f"fs must be a positive sample rate in Hz, got {fs!r}")
        if not v_min < v_max or not v_min <= v_nominal <= v_max:
            raise ConfigError(f"need v_min < v_max and v_nominal within them, got {v_min}, {v_max}, {v_nominal}")
        num = np.trim_zeros(num, "f")
        if not num.size:
            num = np.zeros(1)
        # C(z) = z^-d N(z)/D(z) with d the relative degree: scipy's tf2sos reads (num, den) in powers
        # of z^-1 and would drop that delay, so the sections get N/D of equal degree and a d-sample
        # input delay line runs in front of them
        self.delay = den.size - num.size
        num = np.concatenate([num, np.zeros(self.delay)])
        poles = np.roots(den) if den.size > 1 else np.array([])
        if poles.size and np.max(np.abs(poles)) > 1.0 + 1e-9:
            raise ConfigError("discrete controller is unstable (a pole outside the unit circle)")
        self.num, self.den = num / den[0], den / den[0]
        if den.size > 1:
            self.sos = signal.tf2sos(self.num, self.den)
        else:
            self.sos = np.array([[self.num[0], 0.0, 0.0, 1.0, 0.0, 0.0]])
        self.fade = float(np.max(np.abs(poles))) if poles.size else 0.0
        self.fs, self.dt_rtol = float(fs), float(dt_rtol)
        self.v_min, self.v_max, self.v_nominal = float(v_min), float(v_max), float(v_nominal)
        self.reset()

    def reset(self) -> None:
        """Sections at rest, automatic mode, faults cleared."""
        self._shape = None
        self._state = None
        self._bias = None
        self._line = None
        self.last_command = None
        self.fault = np.asarray(False)
        self._manual = None


    def _ensure(self, shape: tuple) -> None:
        if self._shape is None:
            self._shape = shape
            self._state = np.zeros((len(self.sos), 2) + shape)
            self._line = np.zeros((self.delay,) + shape)
            self._bias = np.zeros(shape)
            self.last_command = np.full(shape, self.v_nominal)
            self.fault = np.zeros(shape, bool)
        elif shape != self._shape:
            raise ValueError(f"batch shape changed from {self._shape} to {shape}; call reset() first")

    def step(self, measurement, setpoint, dt: float, *, saturated=None) -> np.ndarray:
        """Advance one sample; ``dt`` must equal ``1/fs`` within ``dt_rtol``. Returns the command (V).

        ``saturated`` is accepted for interface compatibility; with no integrator it changes nothing.
        """
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        if abs(dt * self.fs - 1.0) > self.dt_rtol:
            raise ValueError(f"this discrete controller holds for dt = {1.0 / self.fs:g} s only, got dt = {dt:g} s")
        meas = np.asarray(measurement, float)
        sp = np.asarray(setpoint, float)
        shape = np.broadcast_shapes(meas.shape, sp.shape)
        self._ensure(shape)
        with np.errstate(all="ignore"):
            x_in = np.broadcast_to(meas - sp, shape)
            if self.delay:
                x, line = self._line[0], np.concatenate([self._line[1:], x_in[None]], axis=0)
                bad_in = ~np.isfinite(x_in)
            else:
                x, line, bad_in = x_in, self._line, np.zeros(shape, bool)
            new = np.empty_like(self._state)
            for i, (b0, b1, b2, _a0, a1, a2) in enumerate(self.sos):
                s1, s2 = self._state[i]
                y = b0 * x + s1
                new[i, 0] = b1 * x - a1 * y + s2
                new[i, 1] = b2 * x - a2 * y
                x = y
            if self._manual is not None:
                v_raw = np.broadcast_to(self._manual, shape)
                bias = v_raw - self.v_nominal - x  # what automatic mode must add to continue from here
            else:
                bias = self._bias * self.fade
                v_raw = self.v_nominal + x + bias
            v = np.clip(v_raw, self.v_min, self.v_max)
            bad = ~(np.isfinite(v) & np.all(np.isfinite(new), axis=(0, 1)) & np.isfinite(bias)) | bad_in
        self._state = np.where(bad, self._state, new)
        if self.delay:
            self._line = np.where(bad, self._line, line)
        self._bias = np.where(bad, self._bias, bias)
        v = np.where(bad, self.last_command, v)
        self.fault = self.fault | bad
        self.last_command = v
        return v.copy()
