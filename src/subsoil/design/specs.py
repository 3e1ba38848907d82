"""Time-domain specifications as an s-plane region (Nise ch. 4 and 8; Franklin et al. 3.4).

For a dominant pole pair ``s = -zeta wn +- j wn sqrt(1 - zeta^2)``:

- percent overshoot ``OS = 100 exp(-zeta pi / sqrt(1 - zeta^2))``, inverted as
  ``zeta = -ln(OS/100) / sqrt(pi^2 + ln^2(OS/100))``: the poles lie on or inside the damping line;
- 2 % settling time ``Ts ~= 4 / (zeta wn)`` (the envelope ``exp(-sigma t)`` falls to 2 % at
  ``ln 50 ~= 3.9``, rounded to 4 as in Nise), so the real part satisfies ``sigma >= 4 / Ts``.

The design point is the corner of that region: ``s_d = -sigma + j sigma tan(acos zeta)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import SpecError

__all__ = ["Specs", "zeta_from_overshoot", "overshoot_from_zeta"]


def zeta_from_overshoot(overshoot_pct: float) -> float:
    """Damping ratio of a second-order pair with ``overshoot_pct`` (%) step overshoot."""
    if not (0.0 < overshoot_pct < 100.0):
        raise SpecError(f"overshoot must be between 0 and 100 %, got {overshoot_pct:g}")
    ln = math.log(overshoot_pct / 100.0)
    return -ln / math.sqrt(math.pi**2 + ln**2)


def overshoot_from_zeta(zeta: float) -> float:
    """Percent overshoot of a second-order pair of damping ``zeta`` (0 for ``zeta >= 1``)."""
    if zeta >= 1.0:
        return 0.0
    return 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))


@dataclass(frozen=True)
class Specs:
    """Step-response specifications of the closed loop.

    Parameters
    ----------
    settling_time_s : float or None
        2 % settling time (s); ``None`` for a P design, whose settling time is not free.
    overshoot_pct : float
        Percent overshoot; sets ``zeta`` unless ``zeta`` is given.
    zeta : float or None
        Damping ratio of the dominant poles, overriding the overshoot.
    """

    settling_time_s: float | None
    overshoot_pct: float
    zeta: float | None = None

    def __post_init__(self) -> None:
        ts = self.settling_time_s
        if ts is not None and not (math.isfinite(ts) and ts > 0):
            raise SpecError(f"settling time must be a positive number of seconds, got {ts:g}")
        if self.zeta is not None and not (0.0 < self.zeta < 1.0):
            raise SpecError(f"zeta must be between 0 and 1 (an underdamped design point), got {self.zeta:g}")
        zeta_from_overshoot(self.overshoot_pct)  # range check

    @property
    def damping(self) -> float:
        """Damping ratio of the design point (from ``zeta`` if given, else from the overshoot)."""
        return self.zeta if self.zeta is not None else zeta_from_overshoot(self.overshoot_pct)

    @property
    def target_overshoot_pct(self) -> float:
        """Overshoot the design is checked against (that of ``zeta`` when ``zeta`` is given)."""
        return overshoot_from_zeta(self.zeta) if self.zeta is not None else self.overshoot_pct

    @property
    def sigma(self) -> float:
        """Required real part magnitude ``4 / Ts`` (1/s)."""
        if self.settling_time_s is None:
            raise SpecError("no settling time given")
        return 4.0 / self.settling_time_s

    def design_point(self, sigma_scale: float = 1.0, zeta_scale: float = 1.0) -> complex:
        """Upper design point ``-sigma + j wd`` (rad/s); the scales move it deeper into the region
        (``sigma`` and ``zeta`` times their scale, ``zeta`` at most 0.999)."""
        zeta = min(self.damping * zeta_scale, 0.999)
        sigma = self.sigma * sigma_scale
        return complex(-sigma, sigma * math.sqrt(1.0 - zeta**2) / zeta)

    def as_dict(self) -> dict:
        return {
            "settling_time_s": self.settling_time_s,
            "overshoot_pct": self.target_overshoot_pct,
            "zeta": self.damping,
            "sigma": self.sigma if self.settling_time_s is not None else None,
        }
