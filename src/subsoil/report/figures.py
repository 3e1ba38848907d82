"""Figures a person would rather look at than read. All use matplotlib's Agg backend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["bode_compare", "save"]


def save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def bode_compare(models: dict, path: str | Path, *, f_range_hz=(0.01, 10.0), mark_hz: float | None = None,
                 title: str = "") -> Path:
    """Bode magnitude/phase of several SISO models, one line each; optional vertical marker."""
    f = np.logspace(np.log10(f_range_hz[0]), np.log10(f_range_hz[1]), 600)
    s = 2j * np.pi * f
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 6))
    for (label, sys), style in zip(models.items(), ("-", "--", ":", "-.")):
        h = np.array([complex(sys(x)) for x in s])
        ax_m.semilogx(f, 20 * np.log10(np.abs(h)), style, label=label)
        ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(h))), style, label=label)
    if mark_hz:
        for ax in (ax_m, ax_p):
            ax.axvline(mark_hz, color="grey", lw=0.8)
        ax_m.annotate(f"{mark_hz:g} Hz", (mark_hz, ax_m.get_ylim()[0]), xytext=(3, 5),
                      textcoords="offset points", color="grey")
    ax_m.set_ylabel("magnitude (dB re 1 m/V)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_m.legend()
    ax_m.set_title(title)
    return save(fig, path)
