"""Electrohydraulic three-point hitch with its own position controller (paper eqs. 1-2).

The proportional valve turns its drive into oil flow as a first-order system and the cylinder
integrates flow into position, so the open hitch is ``K/(s (s + tau))`` (eq. 1). The tractor's internal
proportional position loop closes it to (eq. 2)::

    x/v = K0K / (s^2 + tau s + K0K)

``x`` is the lower-link position in volt-equivalents of the set-point scale; the tine's height relative
to the tractor is ``alpha = k_h (x - v_nominal)`` with ``k_h`` in m/V, so on a rigid tractor the tool
height transfer is eq. (5)::

    GT(s) = k_h K0K / (s^2 + tau s + K0K)      (= 0.197 / ((s + 1.417)(s + 3.711)) m/V)

Time-stepped model (states ``x`` and lift rate ``xdot``, both in volt-equivalents)::

    xdot' = -tau xdot + K0K * deadband(v_sat - x)        (valve drive, first order)
    x'    = xdot, with |k_h xdot| <= max_tool_speed      (flow limit)
    x     in [v_min, v_max]                              (end stops of the linkage)

Without limits this is exactly the linear model above.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import control
import numpy as np
from scipy.linalg import expm

from ..config import param
from ..errors import ConfigError

__all__ = ["HitchParams", "Hitch"]


@dataclass(frozen=True)
class HitchParams:
    """Parameters of the controlled hitch (section ``[hitch]`` of a machine preset)."""

    tau: float = param("1/s", gt=0, doc="valve pole, eq. (1)")
    k0k: float = param("1/s^2", gt=0, doc="internal position loop gain K0*K, eq. (2)")
    height_per_volt: float = param("m/V", gt=0, doc="tool height change per volt of set point")
    v_min: float = param("V", doc="lowest set point the hitch accepts")
    v_max: float = param("V", doc="highest set point the hitch accepts")
    v_nominal: float = param("V", doc="set point of the nominal working depth")
    max_tool_speed: float = param("m/s", gt=0, doc="flow limit expressed at the tine")
    dead_band: float = param("V", ge=0, doc="valve dead band on the position error")
    engine_speed: float = param("1/min", gt=0, doc="engine speed the model holds for")

    def __post_init__(self) -> None:
        if not self.v_min < self.v_nominal < self.v_max:
            raise ConfigError(
                f"hitch: need v_min < v_nominal < v_max, got {self.v_min:g}, {self.v_nominal:g}, {self.v_max:g}"
            )


@dataclass(frozen=True)
class Hitch:
    """The controlled hitch: LTI views for design, and a batched time-stepped model for simulation."""

    params: HitchParams

    # --- linear views -------------------------------------------------------------------------
    def position_tf(self) -> control.TransferFunction:
        """``x/v`` of eq. (2), volt-equivalents per volt (unit DC gain)."""
        p = self.params
        return control.tf([p.k0k], [1.0, p.tau, p.k0k])

    def tool_height_tf(self) -> control.TransferFunction:
        """``GT(s)`` of eq. (5): tool height per volt on a rigid tractor (m/V)."""
        return self.params.height_per_volt * self.position_tf()

    def state_space(self) -> control.StateSpace:
        """States ``(x, xdot)``; input ``v``; outputs ``(alpha, alpha', alpha'')`` in m, m/s, m/s^2.

        alpha'' has direct feedthrough from v, which is why it is an output rather than derived later.
        """
        p = self.params
        a = np.array([[0.0, 1.0], [-p.k0k, -p.tau]])
        b = np.array([[0.0], [p.k0k]])
        c = p.height_per_volt * np.array([[1.0, 0.0], [0.0, 1.0], [-p.k0k, -p.tau]])
        d = p.height_per_volt * np.array([[0.0], [0.0], [p.k0k]])
        return control.ss(a, b, c, d, inputs=["v"], outputs=["alpha", "dalpha", "ddalpha"],
                          states=["x", "xdot"], name="hitch")

    def poles(self) -> np.ndarray:
        return np.sort(np.real_if_close(control.poles(self.position_tf())))

    # --- nonlinear, time-stepped --------------------------------------------------------------
    def saturate(self, v: np.ndarray) -> np.ndarray:
        """Set point as the hitch takes it: clipped to [v_min, v_max]; NaN becomes v_nominal."""
        p = self.params
        v = np.where(np.isfinite(v), v, p.v_nominal)
        return np.clip(v, p.v_min, p.v_max)

    def initial_state(self, batch: int = 1, x0: float | None = None) -> np.ndarray:
        """State array ``(batch, 2)`` at rest at ``x0`` (default the nominal set point)."""
        p = self.params
        s = np.zeros((batch, 2))
        s[:, 0] = p.v_nominal if x0 is None else x0
        return s

    def drive(self, state: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Position the valve drives towards during a step: the saturated set point, moved towards
        the current position by the dead band (zero drive inside the band, continuous at its edges)."""
        p = self.params
        v = self.saturate(np.asarray(v, float))
        if p.dead_band <= 0:
            return v
        err = v - state[:, 0]
        return state[:, 0] + np.sign(err) * np.maximum(np.abs(err) - p.dead_band, 0.0)

    def limits(self, origin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Per-column bounds ``(lower, upper)`` of the states ``(x - origin, xdot)`` (V, V/s): the end
        stops and the flow limit, for :meth:`clip_states`."""
        p = self.params
        vmax = p.max_tool_speed / p.height_per_volt
        return np.array([p.v_min - origin, -vmax]), np.array([p.v_max - origin, vmax])

    def limit(self, state: np.ndarray, origin: float = 0.0) -> np.ndarray:
        """Apply the flow limit and the end stops to ``state`` (batch, >= 2) in place; return it.

        Columns 0 and 1 are ``x - origin`` and ``xdot`` (default: ``x`` itself).
        """
        lower, upper = self.limits(origin)
        return self.clip_states(state, lower, upper)

    @staticmethod
    def clip_states(state: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """:meth:`limit` with the bounds of :meth:`limits` given: one clip of both columns, and the
        end-stop rule (a hitch on a stop does not keep moving into it) only when a stop is reached."""
        hitch = state[:, :2]
        np.maximum(hitch, lower, out=hitch)
        np.minimum(hitch, upper, out=hitch)
        x = state[:, 0]
        if Hitch.reaches_stop(x, lower, upper):
            at_stop = ((x <= lower[0]) & (state[:, 1] < 0)) | ((x >= upper[0]) & (state[:, 1] > 0))
            state[at_stop, 1] = 0.0
        return state

    @staticmethod
    def clip_flow(state: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """The flow limit of :meth:`clip_states` alone (column 1, in place). While no position
        :meth:`reaches_stop`, this is all :meth:`clip_states` does."""
        rate = state[:, 1]
        np.maximum(rate, lower[1], out=rate)
        np.minimum(rate, upper[1], out=rate)
        return state

    @staticmethod
    def reaches_stop(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
        """Whether any position in ``x`` (any shape, the state's column 0) is on or beyond an end stop."""
        return bool(np.minimum.reduce(x, axis=None) <= lower[0] or np.maximum.reduce(x, axis=None) >= upper[0])

    def step(self, state: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``state`` (batch, 2) by ``dt`` with set point ``v`` held; return (state, xddot).

        The linear part is integrated exactly over the step (zero-order hold: the state transition of
        the constant-input second-order system about the driven position), then :meth:`limit`
        applies the flow limit and end stops. ``xddot`` is the mean lift acceleration over the step.
        """
        p = self.params
        target = self.drive(state, v)
        phi = _transition(p.tau, p.k0k, dt)
        new = np.stack([state[:, 0] - target, state[:, 1]], axis=1) @ phi.T
        new[:, 0] += target
        self.limit(new)
        return new, (new[:, 1] - state[:, 1]) / dt


@lru_cache(maxsize=32)
def _transition(tau: float, k0k: float, dt: float) -> np.ndarray:
    # Homogeneous transition of z' = A z, z = (x - target, xdot): Phi = expm(A dt). With the input
    # held over the step the target is constant, so this is the exact zero-order-hold update.
    return expm(np.array([[0.0, 1.0], [-k0k, -tau]]) * dt)
