"""A frame IMU's errors (an addition to the paper's machine): a MEMS attitude and heave unit on the
subsoiler frame above the tine, whose pitch and heave let the map move the wheel's reading back to the
tine (:mod:`subsoil.compaction.align`).

What it reports of the frame's true pitch ``theta`` and heave ``z`` (vertical displacement, zero at the
start of each line) at ``t`` seconds into a line::

    pitch(t) = theta(t) + b + n_p(t)          b ~ N(0, pitch_bias_sd^2)  once: the mounting error
    heave(t) = z(t) + r t + n_h(t)            r ~ N(0, heave_drift_sd^2) per line: an accelerometer
                                              bias integrated over the line
    n_p, n_h white, of standard deviations pitch_noise and heave_noise per reading

Its standard deviations are the machine preset's ``[frame_imu]`` (one place for the survey and the
``sim`` backend of ``subsoil run``). The survey logs every line at once; the sim backend draws one line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import param

__all__ = ["FrameImuParams", "draw_frame_imu_errors"]


@dataclass(frozen=True)
class FrameImuParams:
    """Section ``[frame_imu]`` of a machine preset: the error model's standard deviations."""

    pitch_noise: float = param("rad", ge=0, doc="white noise on each pitch reading")
    pitch_bias_sd: float = param("rad", ge=0, doc="mounting misalignment (one per survey or run)")
    heave_noise: float = param("m", ge=0, doc="white noise on each heave reading")
    heave_drift_sd: float = param("m/s", ge=0, doc="heave drift rate (one per line)")


def draw_frame_imu_errors(errors: FrameImuParams, n_lines: int, n: int, dt_s: float,
                          rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Pitch [rad] and heave [m] errors of ``n`` readings ``dt_s`` apart on each of ``n_lines`` lines,
    both ``(n_lines, n)``: one mounting error for all lines, one drift rate per line. Drawn in that
    order (mounting, drifts, pitch noise, heave noise), so a caller's earlier draws are untouched."""
    t = np.arange(int(n)) * float(dt_s)
    mount = errors.pitch_bias_sd * rng.standard_normal()
    drift = errors.heave_drift_sd * rng.standard_normal((int(n_lines), 1))
    pitch = mount + errors.pitch_noise * rng.standard_normal((int(n_lines), int(n)))
    heave = drift * t + errors.heave_noise * rng.standard_normal((int(n_lines), int(n)))
    return pitch, heave
