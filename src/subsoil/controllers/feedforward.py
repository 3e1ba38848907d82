"""Set-point feed-forward: the command that moves the identified hitch along a planned depth trajectory.

Two-degree-of-freedom control. The feedback law ``C`` acts on the depth error; when the set point's own
motion is known ahead (a prescription followed by position plans it), the command that makes the hitch
*itself* follow that motion is added, so the feedback is left with the disturbances only::

    v = v_nominal + C(z) e + v_ff

The hitch with its internal position loop is (paper eq. 5, :mod:`subsoil.plant.hitch`)::

    GT(s) = k_h K0K / (s^2 + tau s + K0K)          (tool height per volt, m/V)

so a height trajectory ``h(t)`` is made exactly by the command ``GT^-1 h``; depth is down, height up
(``h = -d``), and about the depth ``d_0`` the feedback holds when the feed-forward starts::

    v_ff = -( (d - d_0) / k_h  +  d' / g_v  +  d'' / (k_h K0K) ),      g_v = k_h K0K / tau   (m/s per V)

``g_v`` is the hitch's velocity gain: tool speed per volt of set point ahead of the lower links' position
(the valve's drive at steady flow), so a ramp at rate ``r`` needs its set-point voltage ``r / g_v`` ahead of
the position that holds the depth. The position term matters as much: a PI(D) on a position-type hitch is
a type-1 loop, whose integrator can only ramp the command while an error drives it, so a ramp is followed
with the steady lag ``r / (ki k_h)`` (11 mm for the shipped PIDF at 0.075 m/s) whatever constant lead is
added; only the whole inverse, position included, takes that job off the integrator. The acceleration term
needs a set point with bounded acceleration (the follower's shaped ramp), else it is an impulse.

The feed-forward is the open-loop part only: the static depth per volt on a real tractor is not exactly
``k_h`` (tyres, pitch under the draught), and what it misses the feedback's integrator still removes. With
no planned motion there is no feed-forward at all, so a run at one set point is the feedback law alone.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

__all__ = ["SetpointMotion", "HitchInverse", "SetpointFeedForward"]


@dataclass(frozen=True)
class SetpointMotion:
    """The set point of one cycle with its planned rate and acceleration (depth, positive down).

    depth_m : m;  rate_m_s : m/s;  accel_m_s2 : m/s^2
    """

    depth_m: float
    rate_m_s: float = 0.0
    accel_m_s2: float = 0.0


@dataclass(frozen=True)
class HitchInverse:
    """The inverse of the identified hitch ``GT(s) = k_h K0K/(s^2 + tau s + K0K)`` (module docstring).

    height_per_volt : k_h, m/V;  k0k : K0K, 1/s^2;  tau : 1/s
    """

    height_per_volt: float
    k0k: float
    tau: float

    @classmethod
    def of_hitch(cls, hitch) -> HitchInverse:
        """From a machine preset's ``[hitch]`` (:class:`~subsoil.plant.hitch.HitchParams`)."""
        return cls(float(hitch.height_per_volt), float(hitch.k0k), float(hitch.tau))

    @functools.cached_property
    def speed_per_volt(self) -> float:
        """``g_v = k_h K0K / tau``: tool speed per volt of set point ahead of the hitch's position [m/s/V]."""
        return self.height_per_volt * self.k0k / self.tau

    def command_v(self, depth_change_m: float, rate_m_s: float, accel_m_s2: float) -> float:
        """Command [V, about the held one] that moves the tine by ``depth_change_m`` at that rate and
        acceleration (depth down, so deeper is a lower command)."""
        k = self.height_per_volt
        return -(depth_change_m / k + rate_m_s / self.speed_per_volt + accel_m_s2 / (k * self.k0k))


class SetpointFeedForward:
    """The loop's feed-forward: :meth:`HitchInverse.command_v` of each cycle's :class:`SetpointMotion`
    about the first depth it is given (the depth the feedback holds when the planned motion starts).

    Parameters
    ----------
    inverse : HitchInverse
    """

    def __init__(self, inverse: HitchInverse) -> None:
        self.inverse = inverse
        self.reference_m = math.nan

    @classmethod
    def of_hitch(cls, hitch) -> SetpointFeedForward:
        return cls(HitchInverse.of_hitch(hitch))

    def __call__(self, motion: SetpointMotion) -> float:
        """Feed-forward command [V] of this cycle's ``motion``."""
        if not math.isfinite(self.reference_m):
            self.reference_m = float(motion.depth_m)
        return self.inverse.command_v(motion.depth_m - self.reference_m, motion.rate_m_s, motion.accel_m_s2)
