"""From LVDT volts to working depth: the wheel sensor's calibration and geometry.

``depth = depth_from_frame_height(height_m(lvdt_v), wheel, sinkage)`` with the calibration polynomial
and the pendulum-wheel geometry of :mod:`subsoil.sensors.wheel`; the sinkage correction (the heavy
wheel sinks on wet soil and over-measures frame height) is applied there. The inverse direction
(depth -> volts) is what a simulated tractor needs to synthesise readings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError

__all__ = ["DepthConversion"]


@dataclass(frozen=True)
class DepthConversion:
    """LVDT volts <-> frame height <-> working depth, for scalars and arrays.

    Parameters
    ----------
    height_m : callable
        LVDT volts -> frame height above the surface (m).
    volts : callable
        Frame height (m) -> LVDT volts (the calibration's inverse).
    depth_m : callable
        Frame height (m) -> working depth (m, positive below the surface), sinkage corrected.
    """

    height_m: Callable[[np.ndarray], np.ndarray]
    volts: Callable[[np.ndarray], np.ndarray]
    depth_m: Callable[[np.ndarray], np.ndarray]

    def depth_from_volts(self, lvdt_v: float) -> float:
        """Measured working depth (m) of one LVDT reading (V); NaN stays NaN."""
        with np.errstate(invalid="ignore"):
            return float(np.asarray(self.depth_m(self.height_m(np.asarray(lvdt_v, float)))))

    def volts_from_depth(self, depth_m: float) -> float:
        """LVDT volts that read as ``depth_m`` (inverse of :meth:`depth_from_volts`)."""
        # depth(h) of a rigid frame is affine in h (the tine hangs a fixed distance below the frame),
        # so two points invert it exactly; checked at a third point.
        h0, h1 = 0.0, 1.0
        d0, d1 = (float(np.asarray(self.depth_m(np.asarray(h)))) for h in (h0, h1))
        slope = d1 - d0
        if slope == 0 or abs(float(np.asarray(self.depth_m(np.asarray(0.5)))) - (d0 + d1) / 2) > 1e-9:
            raise ModelError("depth_from_frame_height is not affine in the frame height: cannot invert it")
        h = h0 + (depth_m - d0) / slope
        return float(np.asarray(self.volts(np.asarray(h))))

    @classmethod
    def from_machine(cls, machine, sinkage_correction_m: float) -> DepthConversion:
        """Build from the machine preset's wheel sensor (``[wheel_sensor]``, :mod:`subsoil.sensors.wheel`)."""
        try:
            from ..sensors import wheel  # noqa: PLC0415 (written by the sensors engineer)
        except ImportError as exc:  # pragma: no cover - only while the sensors package is incomplete
            raise ModelError(f"the wheel sensor model is not available ({exc})") from None
        params = getattr(machine, "wheel_sensor", None)
        if params is None:
            raise ModelError("machine preset has no [wheel_sensor] section: cannot convert LVDT volts to depth")
        cal = wheel.calibration_of(params) if hasattr(wheel, "calibration_of") else params.calibration()
        return cls(height_m=cal.height_m, volts=cal.volts,
                   depth_m=lambda h: wheel.depth_from_frame_height(h, params, sinkage_correction_m))
