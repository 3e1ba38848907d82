"""From LVDT volts to working depth: the wheel sensor's calibration and geometry.

``depth = depth_from_frame_height(calibration.height_m(lvdt_v), wheel)`` with the calibration
polynomial and the pendulum-wheel geometry of :mod:`subsoil.sensors.wheel` (the sinkage correction
— the heavy wheel sinks on wet soil and over-measures frame height — is applied there). A conversion
is described by a JSON-able ``spec`` that goes into the run log's metadata, so a replay converts the
logged volts with exactly the same numbers. The inverse direction (depth -> volts) is what a
simulated tractor needs to synthesise readings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError, ModelError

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
    spec : dict
        JSON description from which :meth:`from_spec` rebuilds the same conversion (empty for ad hoc
        conversions, which then cannot be replayed from a log).
    """

    height_m: Callable[[np.ndarray], np.ndarray]
    volts: Callable[[np.ndarray], np.ndarray]
    depth_m: Callable[[np.ndarray], np.ndarray]
    spec: dict = field(default_factory=dict)

    def depth_from_volts(self, lvdt_v: float) -> float:
        """Measured working depth (m) of one LVDT reading (V); NaN stays NaN."""
        with np.errstate(invalid="ignore"):
            return float(np.asarray(self.depth_m(self.height_m(np.asarray(lvdt_v, float)))))

    def volts_from_depth(self, depth_m: float) -> float:
        """LVDT volts that read as ``depth_m`` (inverse of :meth:`depth_from_volts`)."""
        # depth(h) of a rigid frame is affine in h (the tine hangs a fixed distance below the frame),
        # so two points invert it exactly; checked at a third point.
        d0, d1, dm = (float(np.asarray(self.depth_m(np.asarray(h)))) for h in (0.0, 1.0, 0.5))
        slope = d1 - d0
        if slope == 0 or abs(dm - (d0 + d1) / 2) > 1e-9:
            raise ModelError("depth_from_frame_height is not affine in the frame height: cannot invert it")
        return float(np.asarray(self.volts(np.asarray((depth_m - d0) / slope))))

    # --- from the wheel sensor ----------------------------------------------------------------
    @classmethod
    def from_wheel(cls, wheel_params, calibration) -> DepthConversion:
        """The conversion of a wheel sensor (``WheelParams``) with an ``LvdtCalibration``."""
        from ..sensors.wheel import depth_from_frame_height  # noqa: PLC0415

        spec = {"kind": "wheel",
                "calibration": {"coefficients": list(calibration.coefficients),
                                "volts_range": list(calibration.volts_range),
                                "residual_rms_m": calibration.residual_rms_m,
                                "residual_max_m": calibration.residual_max_m},
                "wheel": _params_dict(wheel_params)}
        return cls(height_m=calibration.height_m, volts=calibration.volts,
                   depth_m=lambda h: depth_from_frame_height(h, wheel_params), spec=spec)

    @classmethod
    def from_machine(cls, machine) -> DepthConversion:
        """Conversion from the machine preset alone: the calibration is a fit of the preset's own LVDT
        characteristic (``lvdt_coefficients``) over the stroke — use a measured calibration when you
        have one."""
        from ..sensors.wheel import fit_calibration  # noqa: PLC0415

        wp = getattr(machine, "wheel_sensor", None)
        if wp is None:
            raise ModelError("machine preset has no [wheel_sensor] section: cannot convert LVDT volts to depth")
        h = np.linspace(wp.stroke_min, wp.stroke_max, len(wp.lvdt_coefficients) * 8 + 1)
        return cls.from_wheel(wp, fit_calibration(h, wp.lvdt_volts(h), degree=max(1, len(wp.lvdt_coefficients) - 1)))

    @classmethod
    def from_spec(cls, spec: dict) -> DepthConversion:
        """Rebuild the conversion a log's metadata describes."""
        from ..sensors.wheel import LvdtCalibration, WheelParams  # noqa: PLC0415

        try:
            if spec.get("kind") != "wheel":
                raise KeyError("kind")
            c = spec["calibration"]
            cal = LvdtCalibration(tuple(float(x) for x in c["coefficients"]), float(c["residual_rms_m"]),
                                  float(c["residual_max_m"]), tuple(float(x) for x in c["volts_range"]))
            w = dict(spec["wheel"])
            w["lvdt_coefficients"] = tuple(w["lvdt_coefficients"])
            params = WheelParams(**w)
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"run log's depth conversion is unusable (bad or missing {exc})") from None
        return cls.from_wheel(params, cal)


def _params_dict(params) -> dict:
    import dataclasses  # noqa: PLC0415

    out = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out
