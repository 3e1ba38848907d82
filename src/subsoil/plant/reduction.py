"""Model reduction by cancelling near pole/zero pairs, and the rigid-body band of the tractor.

The full transfer from hitch command to tool height (paper eq. 4) carries the two lightly damped body
modes as poles and, close to them, complex zeros; far above the hitch band they nearly cancel, which
is what justifies the paper's design model (eq. 5). Pairs are found by a tolerance, not by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy.optimize import brentq

from ..lti import coefficients, dc_gain
from .tractor import COMBINED_INPUTS

__all__ = ["Reduction", "cancel_near_pairs", "rigid_body_frequency_hz"]


@dataclass(frozen=True)
class Reduction:
    """Result of :func:`cancel_near_pairs`."""

    reduced: control.TransferFunction
    cancelled: tuple[tuple[complex, complex], ...]  # (pole, zero) pairs removed, upper half plane


def cancel_near_pairs(sys, tolerance: float) -> Reduction:
    """Remove every pole/zero pair with ``|p - z| <= tolerance |p|``; keep the DC gain.

    Complex roots are paired with their conjugates, so the reduced model stays real. Each pole is
    matched to its nearest remaining zero, closest pairs first, so a zero cannot be used twice.
    """
    num, den = coefficients(sys)
    zeros = list(np.roots(num)) if len(num) > 1 else []
    poles = list(np.roots(den)) if len(den) > 1 else []
    candidates = sorted(
        ((abs(p - z) / abs(p), i, j) for i, p in enumerate(poles) for j, z in enumerate(zeros)
         if p.imag >= 0 and abs(p) > 0 and (p.imag > 0) == (z.imag > 0)),
    )
    used_p, used_z, pairs = set(), set(), []
    for rel, i, j in candidates:
        if rel > tolerance or i in used_p or j in used_z:
            continue
        p, z = poles[i], zeros[j]
        used_p.add(i), used_z.add(j)
        if p.imag > 0:  # drop the conjugates too
            used_p.add(min((k for k in range(len(poles)) if k not in used_p),
                           key=lambda k: abs(poles[k] - p.conjugate())))
            used_z.add(min((k for k in range(len(zeros)) if k not in used_z),
                           key=lambda k: abs(zeros[k] - z.conjugate())))
        pairs.append((complex(p), complex(z)))
    keep_p = [p for k, p in enumerate(poles) if k not in used_p]
    keep_z = [z for k, z in enumerate(zeros) if k not in used_z]
    shape = control.tf(np.real(np.poly(keep_z)) if keep_z else [1.0], np.real(np.poly(keep_p)))
    reduced = shape * (dc_gain(sys) / dc_gain(shape))
    return Reduction(reduced=reduced, cancelled=tuple(pairs))


def rigid_body_frequency_hz(machine_ss: control.StateSpace, tolerance_db: float, f_max_hz: float = 20.0) -> float:
    """Highest frequency below which every tyre-to-tool transfer stays within ``tolerance_db`` of its
    static (rigid-body) value.

    A tyre displacement ``w`` enters with its rate, so the transfer of one tyre is
    ``H(s) = G_w(s) + s G_dw(s)``; its static value is the lever-arm geometry of a rigid tractor.
    """
    y = 0  # output y_tool
    limits = []
    for w, dw in (("w1", "dw1"), ("w2", "dw2")):
        gw = machine_ss[y, COMBINED_INPUTS.index(w)]
        gdw = machine_ss[y, COMBINED_INPUTS.index(dw)]

        def deviation_db(f: float, gw=gw, gdw=gdw) -> float:
            s = 2j * np.pi * f
            h = complex(gw(s)) + s * complex(gdw(s))
            h0 = complex(gw(0.0))
            return abs(20 * np.log10(abs(h) / abs(h0))) - tolerance_db

        grid = np.logspace(-3, np.log10(f_max_hz), 400)
        values = np.array([deviation_db(f) for f in grid])
        above = np.flatnonzero(values > 0)
        if not above.size:
            limits.append(f_max_hz)
            continue
        k = above[0]
        limits.append(brentq(deviation_db, grid[k - 1], grid[k]) if k else grid[0])
    return float(min(limits))
