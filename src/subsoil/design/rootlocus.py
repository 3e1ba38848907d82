"""Root-locus tools: the angle and magnitude conditions, and where a locus meets a damping line.

A point ``s`` is on the locus of ``1 + k L(s) = 0`` (``k > 0``) when ``arg L(s) = -180 deg`` (angle
condition); the gain there is ``k = 1 / |L(s)|`` (magnitude condition). The loci themselves come
from :func:`control.root_locus_map`.
"""

from __future__ import annotations

import math

import control
import numpy as np
from scipy.optimize import brentq

from ..errors import SpecError

__all__ = ["evaluate", "angle_deficit", "zero_for_angle", "pole_for_angle", "gain_at",
           "damping_crossing", "locus"]


def evaluate(sys, s: complex) -> complex:
    """``L(s)`` at one complex point."""
    return complex(np.squeeze(sys(s)))


def angle_deficit(sys, s: complex) -> float:
    """Angle (rad, in (-pi, pi]) a compensator factor must add at ``s`` so that ``arg = -180 deg``."""
    phi = -math.pi - np.angle(evaluate(sys, s))
    return float(np.angle(np.exp(1j * phi)))


def zero_for_angle(phi: float, s: complex) -> float | None:
    """Real zero ``-z`` whose factor ``(s + z)`` adds ``phi`` at ``s``; ``None`` if impossible.

    ``arg(s + z) = atan2(wd, z - sigma) = phi`` with ``s = -sigma + j wd`` gives
    ``z = sigma + wd / tan(phi)`` for ``0 < phi < pi``.
    """
    if not 0.0 < phi < math.pi:
        return None
    return -s.real + s.imag / math.tan(phi)


def pole_for_angle(phi: float, s: complex) -> float | None:
    """Real pole ``-p`` whose factor ``1/(s + p)`` adds ``phi`` (< 0) at ``s``; ``None`` if impossible."""
    return zero_for_angle(-phi, s)


def gain_at(sys, s: complex) -> float:
    """Magnitude condition: the gain that puts a closed-loop pole at ``s`` on the locus of ``sys``."""
    return 1.0 / abs(evaluate(sys, s))


def locus(sys, gains=None):
    """``(loci, gains)`` of the root locus of ``sys`` from python-control."""
    data = control.root_locus_map(sys, gains=gains)
    return np.asarray(data.loci), np.asarray(data.gains)


def damping_crossing(sys, zeta: float) -> tuple[complex, float]:
    """Point of lowest gain where the locus of ``sys`` meets the damping line ``zeta``.

    On the ray ``s = r exp(j (pi - acos zeta))`` the angle condition is a scalar equation in ``r``:
    its sign changes are found on a log grid spanning the plant's poles and zeros, each is refined
    with Brent's method, and the crossing with the lowest gain ``1/|L(s)|`` is the one the locus
    reaches first as the gain rises. The result is checked against the closed-loop poles at that
    gain. Returns the point (upper half plane) and the gain.
    """
    direction = complex(np.exp(1j * (math.pi - math.acos(zeta))))

    def angle_error(r: float) -> float:
        return angle_deficit(sys, r * direction)

    tf = control.tf(sys)
    roots = np.concatenate([np.atleast_1d(control.poles(tf)), np.atleast_1d(control.zeros(tf))])
    scale = np.abs(roots[np.abs(roots) > 0])
    lo = 1e-3 * (np.min(scale) if scale.size else 1.0)
    hi = 1e3 * (np.max(scale) if scale.size else 1.0)
    r_grid = np.geomspace(lo, hi, 2000)
    err = np.array([angle_error(r) for r in r_grid])
    # the angle condition holds where the wrapped deficit crosses 0, not where it wraps at +-pi
    idx = np.flatnonzero((np.sign(err[:-1]) != np.sign(err[1:])) & (np.abs(err[:-1] - err[1:]) < math.pi))
    best = None
    for j in idx:
        r = brentq(angle_error, r_grid[j], r_grid[j + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
        s = complex(r * direction)
        k = gain_at(sys, s)
        if best is None or k < best[1]:
            best = (s, k)
    if best is None:
        raise SpecError(f"the root locus never reaches damping {zeta:g}")
    s, k = best
    loci, _ = locus(tf, [k])  # python-control's locus at that gain must pass through s
    if np.min(np.abs(loci[0] - s)) > 1e-6 * abs(s):
        raise SpecError(f"the root locus never reaches damping {zeta:g}")
    return s, k
