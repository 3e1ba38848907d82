"""A frame IMU's errors (an addition to the paper's machine): a MEMS attitude and heave unit on the
subsoiler frame above the tine, whose pitch and heave let the map move the wheel's reading back to the
tine (:mod:`subsoil.compaction.align`).

What it reports of the frame's true pitch ``theta`` and heave ``z`` (vertical displacement, zero at the
start of each line) at ``t`` seconds into a line::

    pitch(t) = theta(t) + b + n_p(t)          b ~ N(0, pitch_bias_sd^2)  once: the mounting error
    heave(t) = z(t) + r t + n_h(t)            r ~ N(0, heave_drift_sd^2) per line: an accelerometer
                                              bias integrated over the line
    n_p, n_h white, of standard deviations pitch_noise and heave_noise per reading

The survey logs it for every line at once; the ``sim`` backend of ``subsoil run`` draws one line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FrameImuErrors", "draw_frame_imu_errors"]


@dataclass(frozen=True)
class FrameImuErrors:
    """The error model's standard deviations (see the module docstring)."""

    pitch_noise_rad: float
    pitch_bias_sd_rad: float
    heave_noise_m: float
    heave_drift_sd_m_s: float


def draw_frame_imu_errors(errors: FrameImuErrors, n_lines: int, n: int, dt_s: float,
                          rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Pitch [rad] and heave [m] errors of ``n`` readings ``dt_s`` apart on each of ``n_lines`` lines,
    both ``(n_lines, n)``: one mounting error for all lines, one drift rate per line. Drawn in that
    order (mounting, drifts, pitch noise, heave noise), so a caller's earlier draws are untouched."""
    t = np.arange(int(n)) * float(dt_s)
    mount = errors.pitch_bias_sd_rad * rng.standard_normal()
    drift = errors.heave_drift_sd_m_s * rng.standard_normal((int(n_lines), 1))
    pitch = mount + errors.pitch_noise_rad * rng.standard_normal((int(n_lines), int(n)))
    heave = drift * t + errors.heave_noise_m * rng.standard_normal((int(n_lines), int(n)))
    return pitch, heave
