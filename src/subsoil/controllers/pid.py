"""Run-time PID with filtered derivative (and P, PI, PD as special cases), batched.

Continuous law (height convention of :mod:`subsoil.controllers.base`, ``e = d_meas - d_ref``)::

    C(s) = kp + ki / s + kd s / (tf s + 1)            (tf = 0: ideal derivative)

Discrete form run at every step (``w = z^-1``, ``T = dt``)::

    u[k] = q0 e[k] + I[k] + D[k]
    I[k] = I[k-1] + qi e[k]                           (integrator, anti-windup acts here)
    D[k] = a D[k-1] + qd (x[k] - x[k-1])              (x = e, or d_meas for D on measurement)

    C(z) = q0 + qi / (1 - w) + qd (1 - w) / (1 - a w)

The three basis terms span every proper biquad with poles at ``z = 1`` and ``z = a``, so each
discretisation of ``C(s)`` maps onto ``(q0, qi, qd, a)`` (:func:`pid_coefficients`):

- ``tustin``: ``ki T/2 (1 + w)/(1 - w) = ki T/(1 - w) - ki T/2`` so ``qi = ki T``, ``q0 = kp - ki T/2``;
  ``kd s/(tf s + 1)`` with ``s = 2/T (1 - w)/(1 + w)`` gives ``qd = 2 kd/(2 tf + T)``,
  ``a = (2 tf - T)/(2 tf + T)``.
- ``zoh``: ``ki T w/(1 - w) = ki T/(1 - w) - ki T`` so ``q0 = kp - ki T``; the filtered derivative
  ``kd/tf (1 - 1/(tf s + 1))`` has the ZOH equivalent ``kd/tf (1 - w)/(1 - a w)``, ``a = exp(-T/tf)``.
- ``matched``: poles and zeros of ``C(s)`` mapped by ``exp(sT)``, the gain matched on the integral
  action (``lim (1 - w) C = ki T``) or, without one, at DC; the biquad is then split onto the basis.
- ``tf = 0`` (ideal PID): the derivative is a backward difference ``kd (1 - w)/T`` (``a = 0``) with
  every method — Tustin would put a pole at ``z = -1`` that rings at the Nyquist frequency.

Behaviour at the edges (each one tested):

- The command is ``v = v_nominal + u`` clipped to ``[v_min, v_max]``.
- Anti-windup ``clamp`` (conditional integration): the integrator does not move in the direction
  that pushes a saturated command further. ``back_calculation``: the integrator is pulled back by
  ``T/Tt (v_sat - v)``, ``Tt = sqrt(Ti Td)`` (or ``Ti`` without D, Astrom & Hagglund), at most 1 per
  step. ``saturated=True`` from outside (e.g. the hitch's own limit flag) freezes the integrator in both
  modes, since the direction is unknown. The integrator is always kept within the command range
  ``[v_min - v_nominal, v_max - v_nominal]``: more integral authority than that is never useful.
- A non-finite measurement or set point (or an internal overflow) holds that element's last command,
  leaves its state untouched and latches ``fault`` for it until :meth:`PID.reset`.
- ``dt`` must be positive and finite (``ValueError`` otherwise). If it differs from ``1/fs`` by more
  than ``dt_rtol`` the coefficients are recomputed from the continuous gains for that ``dt``.
- A set-point feed-forward ``feedforward=`` (V, :mod:`subsoil.controllers.feedforward`) is added to
  ``u`` before the limits, so the anti-windup sees the command that goes out: the clamp holds the
  integrator when the sum is saturated, back-calculation pulls it back from the sum. In manual mode
  the integrator tracks the manual command less the feed-forward. Without it (``None``) every
  operation is the feedback law's alone, bit for bit.
- Manual mode (:meth:`PID.set_manual`) outputs the given command and makes the integrator track it,
  so :meth:`PID.set_auto` continues from it without a jump (bumpless transfer). After ``reset()`` the
  state is at rest (``x[-1] = 0``), so a non-zero first error gives the derivative kick of ``C(z)``
  from rest; start in manual mode for a bumpless start. With the derivative on the measurement the
  first measurement primes the derivative instead (a depth is never "at rest" at 0 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from ..errors import ConfigError
from ..lti import tf_coefficients
from .base import ManualMode

__all__ = ["PIDGains", "PIDCoefficients", "pid_coefficients", "pid_discrete_tf", "PID", "METHODS", "ANTI_WINDUP"]

METHODS = ("tustin", "zoh", "matched")
ANTI_WINDUP = ("clamp", "back_calculation")


@dataclass(frozen=True)
class PIDGains:
    """Continuous gains of ``C(s) = kp + ki/s + kd s/(tf s + 1)`` in the height convention.

    kp : V/m; ki : V/(m s); kd : V s/m; tf : derivative filter time constant (s), 0 for ideal D.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    tf: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "tf"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"PID gain '{name}' must be a finite number, got {v!r}")
        if self.ki < 0 or self.kd < 0 or self.tf < 0:
            raise ConfigError("PID gains ki, kd and the filter time tf must be >= 0")

    def continuous_tf(self) -> control.TransferFunction:
        """``C(s)`` as one transfer function (improper for an ideal PID, ``kd > 0, tf = 0``)."""
        # kp + ki/s + kd s/(tf s + 1) = ((kp tf + kd) s^2 + (kp + ki tf) s + ki) / (s (tf s + 1))
        kp, ki, kd, tf = self.kp, self.ki, self.kd, self.tf
        if kd == 0.0:
            return control.tf([kp, ki], [1.0, 0.0]) if ki else control.tf([kp], [1.0])
        num = [kp * tf + kd, kp + ki * tf, ki]
        den = [tf, 1.0, 0.0]
        if ki == 0.0:
            num, den = num[:2], den[:2]
        if tf == 0.0:
            den = den[1:]
        return control.tf(num, den)

    def as_dict(self) -> dict:
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "tf": self.tf}


@dataclass(frozen=True)
class PIDCoefficients:
    """Discrete coefficients of the module's difference equations at sample time ``dt`` (s)."""

    q0: float
    qi: float
    qd: float
    a: float
    dt: float


def _matched(g: PIDGains, dt: float) -> PIDCoefficients:
    # C(s) = K (s + z1)(s + z2) / (s (tf s + 1)); zeros and poles map as z = exp(s T); a pole at
    # s = -inf (tf = 0) maps to z = 0. With w = 1/z: C(z) = k' (1 - e1 w)(1 - e2 w)/((1 - w)(1 - a w)).
    a = math.exp(-dt / g.tf) if g.tf > 0 else 0.0
    num = tf_coefficients(g.continuous_tf())[0]
    zeros = np.roots(num) if num.size > 1 else np.array([])
    e = np.exp(zeros * dt)
    n = np.real(np.poly(e)) if e.size else np.array([1.0])  # (1 - e1 w)(1 - e2 w) coefficients in w
    n = np.concatenate([n, np.zeros(3 - n.size)])
    if g.ki > 0:
        # lim_{w->1} (1 - w) C = k' n(1) / (1 - a) must equal the integral gain ki T
        k = g.ki * dt * (1.0 - a) / float(np.sum(n))
    elif g.kd > 0:
        k = g.kp * (1.0 - a) / float(np.sum(n))  # DC gain of a PD: kp
    else:
        return PIDCoefficients(g.kp, 0.0, 0.0, a, dt)
    n0, _, n2 = k * n
    if g.kd == 0.0:  # PI: no derivative pole, so C = k'(1 - e1 w)/(1 - w) = k' + k'(1 - e1)/(1 - w) - ...
        qi = k * float(np.sum(n))
        return PIDCoefficients(n0 - qi, qi, 0.0, 0.0, dt)
    # split onto q0 (1 - w)(1 - a w) + qi (1 - a w) + qd (1 - w)^2: at w = 1 only qi survives; the
    # w^0 and w^2 coefficients then give q0 and qd.
    qi = k * float(np.sum(n)) / (1.0 - a) if g.ki > 0 else 0.0
    q0 = (n0 - qi - n2) / (1.0 - a)
    qd = n2 - a * q0
    return PIDCoefficients(q0, qi, qd, a, dt)


def pid_coefficients(gains: PIDGains, dt: float, method: str = "tustin") -> PIDCoefficients:
    """Discrete coefficients of ``gains`` at sample time ``dt`` (s) by ``method`` (module docstring)."""
    if method not in METHODS:
        raise ConfigError(f"discretisation method must be one of {', '.join(METHODS)}, got {method!r}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    g = gains
    if method == "matched":
        return _matched(g, dt)
    if method == "tustin":
        q0, qi = g.kp - g.ki * dt / 2.0, g.ki * dt
        if g.tf > 0:
            qd, a = 2.0 * g.kd / (2.0 * g.tf + dt), (2.0 * g.tf - dt) / (2.0 * g.tf + dt)
        else:
            qd, a = g.kd / dt, 0.0
    else:  # zoh
        q0, qi = g.kp - g.ki * dt, g.ki * dt
        if g.tf > 0:
            qd, a = g.kd / g.tf, math.exp(-dt / g.tf)
        else:
            qd, a = g.kd / dt, 0.0
    return PIDCoefficients(q0, qi, qd, a, dt)


def pid_discrete_tf(c: PIDCoefficients) -> control.TransferFunction:
    """``C(z)`` that the difference equations realise (D on error), in powers of ``z``."""
    # q0 + qi/(1 - w) + qd (1 - w)/(1 - a w), written over the common denominator of the terms present
    q0, qi, qd, a = c.q0, c.qi, c.qd, c.a
    if qi == 0.0 and qd == 0.0:
        return control.tf([q0], [1.0], c.dt)
    if qd == 0.0:  # (q0 (1 - w) + qi) / (1 - w)
        return control.tf([q0 + qi, -q0], [1.0, -1.0], c.dt)
    if qi == 0.0:  # (q0 (1 - a w) + qd (1 - w)) / (1 - a w)
        return control.tf([q0 + qd, -(q0 * a + qd)], [1.0, -a], c.dt)
    num = [q0 + qi + qd, -q0 * (1.0 + a) - qi * a - 2.0 * qd, q0 * a + qd]
    return control.tf(num, [1.0, -(1.0 + a), a], c.dt)


class PID(ManualMode):
    """Batched run-time PID(F) (module docstring). Build it from a controller JSON with the factory.

    Parameters
    ----------
    gains : PIDGains
        Continuous gains (height convention, V/m).
    fs : float
        Design sample rate (Hz).
    v_min, v_max, v_nominal : float
        Command limits and operating point (V).
    method : str
        Discretisation, one of :data:`METHODS`.
    derivative_on : {"error", "measurement"}
        What the D-action differentiates; on measurement a set-point step gives no derivative kick.
    anti_windup : {"clamp", "back_calculation"}
    dt_rtol : float
        Relative tolerance on ``dt`` against ``1/fs`` before the coefficients are recomputed.
    """

    #: :meth:`step` takes a set-point feed-forward (``feedforward=``, V)
    accepts_feedforward = True

    def __init__(self, gains: PIDGains, fs: float, *, v_min: float, v_max: float, v_nominal: float,
                 method: str = "tustin", derivative_on: str = "error", anti_windup: str = "clamp",
                 dt_rtol: float = 1e-6) -> None:
        if not (math.isfinite(fs) and fs > 0):
            raise ConfigError(f"fs must be a positive sample rate in Hz, got {fs!r}")
        if not v_min < v_max or not v_min <= v_nominal <= v_max:
            raise ConfigError(f"need v_min < v_max and v_nominal within them, got {v_min}, {v_max}, {v_nominal}")
        if derivative_on not in ("error", "measurement"):
            raise ConfigError(f"derivative_on must be 'error' or 'measurement', got {derivative_on!r}")
        if anti_windup not in ANTI_WINDUP:
            raise ConfigError(f"anti_windup must be one of {', '.join(ANTI_WINDUP)}, got {anti_windup!r}")
        self.gains, self.fs, self.method = gains, float(fs), method
        self.v_min, self.v_max, self.v_nominal = float(v_min), float(v_max), float(v_nominal)
        self.derivative_on, self.anti_windup, self.dt_rtol = derivative_on, anti_windup, float(dt_rtol)
        self.coefficients = pid_coefficients(gains, 1.0 / self.fs, method)
        self._at_fs = self.coefficients
        # tracking time of back-calculation (Astrom & Hagglund): sqrt(Ti Td), or Ti without D
        if gains.ki > 0 and gains.kp > 0:
            ti = gains.kp / gains.ki
            td = gains.kd / gains.kp
            self.tracking_time_s = math.sqrt(ti * td) if td > 0 else ti
        else:
            self.tracking_time_s = math.inf
        self.reset()

    # --- state ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Integrator and derivative filter at rest, automatic mode, faults cleared."""
        self._shape: tuple | None = None
        self.integrator = None
        self._d = None
        self._x_prev = None
        self.last_command = None
        self.fault = np.asarray(False)
        self._manual: np.ndarray | None = None
        self._terms: dict[str, np.ndarray] = {}

    def _ensure(self, shape: tuple) -> None:
        if self._shape is None:
            self._shape = shape
            self.integrator = np.zeros(shape)
            self._d = np.zeros(shape)
            self._x_prev = np.zeros(shape) if self.derivative_on == "error" else np.full(shape, np.nan)
            self.last_command = np.full(shape, self.v_nominal)
            self.fault = np.zeros(shape, bool)
        elif shape != self._shape:
            raise ValueError(f"batch shape changed from {self._shape} to {shape}; call reset() first")


    # --- step -----------------------------------------------------------------------------------
    def _coeffs_for(self, dt: float) -> PIDCoefficients:
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        if abs(dt * self.fs - 1.0) <= self.dt_rtol:
            return self._at_fs
        if abs(self.coefficients.dt - dt) > self.dt_rtol * dt:
            self.coefficients = pid_coefficients(self.gains, float(dt), self.method)
        return self.coefficients

    def step(self, measurement, setpoint, dt: float, *, saturated=None, feedforward=None) -> np.ndarray:
        """Advance by ``dt`` s with the measured depth and the set point (m); return the command (V).

        ``saturated`` (bool or array): the actuator reports it is at a limit; the integrator holds.
        ``feedforward`` (V, scalar or array): the set point's feed-forward, added before the limits.
        """
        c = self._coeffs_for(dt)
        meas = np.asarray(measurement, float)
        sp = np.asarray(setpoint, float)
        shape = np.broadcast_shapes(meas.shape, sp.shape)
        self._ensure(shape)
        meas, sp = np.broadcast_to(meas, shape), np.broadcast_to(sp, shape)
        ff = None if feedforward is None else np.broadcast_to(np.asarray(feedforward, float), shape)
        with np.errstate(all="ignore"):
            e = meas - sp
            x = e if self.derivative_on == "error" else meas
            # D on error starts at rest (x[-1] = 0: exactly C(z) from rest); D on measurement is
            # primed with the first measurement, since a depth of 0 m is not "rest"
            x_prev = np.where(np.isnan(self._x_prev), x, self._x_prev)
            d = c.a * self._d + c.qd * (x - x_prev)
            span_lo, span_hi = self.v_min - self.v_nominal, self.v_max - self.v_nominal
            if self._manual is not None:
                u_man = np.broadcast_to(self._manual, shape) - self.v_nominal
                # track: choose I so that q0 e + I + D equals the manual command
                integ = np.clip(_less(u_man - c.q0 * e - d, ff), span_lo, span_hi)
                u = u_man
            else:
                inc = c.qi * e
                u_free = _plus(c.q0 * e + self.integrator + inc + d, ff)
                ext = np.zeros(shape, bool) if saturated is None else np.broadcast_to(np.asarray(saturated, bool), shape)
                if self.anti_windup == "clamp":
                    # integrate unless the increment drives a saturated command further out
                    hold = ((u_free > span_hi) & (inc > 0)) | ((u_free < span_lo) & (inc < 0)) | ext
                    integ = np.where(hold, self.integrator, self.integrator + inc)
                    u = _plus(c.q0 * e + integ + d, ff)
                else:
                    u_sat = np.clip(u_free, span_lo, span_hi)
                    kt = min(float(dt) / self.tracking_time_s, 1.0)
                    integ = self.integrator + inc + kt * (u_sat - u_free)
                    integ = np.where(ext, self.integrator, integ)
                    u = u_free
                integ = np.clip(integ, span_lo, span_hi)
            v = np.clip(self.v_nominal + u, self.v_min, self.v_max)
            bad = ~(np.isfinite(meas) & np.isfinite(sp) & np.isfinite(u) & np.isfinite(d) & np.isfinite(integ))
            if ff is not None:
                bad = bad | ~np.isfinite(ff)
        v = np.where(bad, self.last_command, v)
        self.integrator = np.where(bad, self.integrator, integ)
        self._d = np.where(bad, self._d, d)
        self._x_prev = np.where(bad, self._x_prev, x)
        self.fault = self.fault | bad
        self.last_command = v
        # the terms of this command (V), as simple-pid's `components`: P on the error, the integrator, D
        with np.errstate(all="ignore"):  # a huge reading is a fault above, not a warning here
            p_term = np.where(bad, np.nan, c.q0 * e)
        self._terms = {"p": p_term, "i": self.integrator.copy(), "d": self._d.copy()}
        if ff is not None:
            self._terms["ff"] = np.where(bad, np.nan, ff)
        return v.copy()

    def components(self) -> dict[str, np.ndarray]:
        """``p``, ``i``, ``d`` of the last command, and ``ff`` when it had a feed-forward (V, before
        clipping; their sum plus ``v_nominal`` is the command within the limits); ``{}`` before the first
        step."""
        return dict(self._terms)


def _plus(u: np.ndarray, ff: np.ndarray | None) -> np.ndarray:
    # without a feed-forward nothing is added, not even 0.0: the feedback law's command bit for bit
    return u if ff is None else u + ff


def _less(u: np.ndarray, ff: np.ndarray | None) -> np.ndarray:
    return u if ff is None else u - ff
