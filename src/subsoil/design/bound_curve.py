"""The bound that respects the hitch: the best true-depth variance for each valve activity.

:mod:`subsoil.design.bound` gives the lowest variance of the *measured* output any causal controller
reaches with unlimited command; it knows neither the hitch's cost of moving nor where the tine is.
Here the valve's activity is priced: the LQG of :mod:`subsoil.design.lqg` is optimal for
``sum e^2 + rho s^2`` (``e`` the tine's true depth error, ``s`` the tool speed the hitch makes), so
sweeping ``rho`` traces the lowest true-depth variance reachable at each mean square tool speed with
the given sensors: no controller on those sensors does better on the model's fields (a controller is a
point; above the curve it wastes valve or depth). The same sweep with the state and the ground known
exactly for ``preview_horizon`` seconds ahead (full information) is the ceiling of preview: what any
amount of sensing ahead could give, the non-causal limit as the horizon grows.

Both curves are on the estimator's model (:mod:`subsoil.estimation.model`: with ``ground_model =
"spectrum"`` its ground follows the field's ISO 8608 spectrum over the field's band and the tyres read
it through the field's tyre coherence, as the twin draws its fields; the wheel's error as identified
on the field when the settings are loaded for it): a controller's point from the twin sits on the
model's curve only as far as the model is the twin. Where the twin holds more than the model (the
pendulum wheel's own dynamics beyond its identified error, the soil force's dependence on depth) a
point may lie above the curve, or be more active than any LQG on the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import DataError
from ..estimation.model import tine_model
from ..estimation.settings import EstimationParams, LqgParams, load_estimation, load_lqg_params
from ..machine import Machine
from ..plant.field import FieldParams
from .lqg import _kalman_gain, full_information_statistics, lqg_gain, lqg_statistics

__all__ = ["BoundCurve", "bound_curve", "controller_point"]


@dataclass(frozen=True)
class BoundCurve:
    """Speed weights (s^2) and, for each, the LQG's and the full-information loop's mean square tool
    speed (m^2/s^2) and true-depth variance (m^2); increasing weight, decreasing activity."""

    weights: np.ndarray
    lqg_speed_ms: np.ndarray
    lqg_depth_var: np.ndarray
    ceiling_speed_ms: np.ndarray
    ceiling_depth_var: np.ndarray
    sensors: tuple[str, ...]
    preview_horizon_s: float

    def lqg_at(self, speed_ms: float) -> float:
        """The LQG curve's depth variance (m^2) at a mean square tool speed, interpolated in log-log;
        DataError outside the swept range."""
        return _at(self.lqg_speed_ms, self.lqg_depth_var, speed_ms, "the LQG curve")

    def ceiling_at(self, speed_ms: float) -> float:
        """The same on the ceiling of preview."""
        return _at(self.ceiling_speed_ms, self.ceiling_depth_var, speed_ms, "the ceiling of preview")

    def ratio(self, speed_ms: float, depth_var: float, *, ceiling: bool = False) -> dict:
        """A controller's point (mean square tool speed m^2/s^2, true-depth variance m^2) against the
        curve (or the ceiling): the curve's depth sd at the point's activity and the point's sd over it.
        A point more active than the curve's most active end (or less than its least) is set against
        that end, and ``where`` says so."""
        xs, ys = (self.ceiling_speed_ms, self.ceiling_depth_var) if ceiling else (self.lqg_speed_ms, self.lqg_depth_var)
        if not (math.isfinite(speed_ms) and speed_ms > 0 and math.isfinite(depth_var) and depth_var >= 0):
            raise DataError(f"a controller's point needs a positive activity and a variance, got {speed_ms!r}, {depth_var!r}")
        x = min(max(speed_ms, float(xs.min())), float(xs.max()))
        where = "on" if x == speed_ms else ("beyond its most active end" if speed_ms > x else "below its least active end")
        curve_sd = math.sqrt(_at(xs, ys, x, "the curve"))
        return {"curve_sd_m": curve_sd, "ratio": math.sqrt(depth_var) / curve_sd, "where": where}


def controller_point(passes, machine: Machine, settle_s: float, tail_s: float) -> tuple[float, float]:
    """A controller's point from its passes (:class:`~subsoil.sim.closed_loop.PassResult`): the mean
    square tool speed the hitch made (m^2/s^2, from its position record) and the mean over the fields of
    the true depth's variance (m^2), after ``settle_s`` and before the last ``tail_s`` seconds."""
    k0, k1 = int(settle_s * passes.fs), passes.t_s.size - int(tail_s * passes.fs)
    if k1 - k0 < 3:
        raise DataError(f"the passes are too short for a controller's point after {settle_s:g} s of settling")
    tool = machine.hitch.height_per_volt * np.diff(passes.hitch_position_v[:, k0:k1], axis=1) * passes.fs
    return float(np.mean(tool**2)), float(np.mean(np.var(passes.depth_true_m[:, k0:k1], axis=1)))


def _at(xs: np.ndarray, ys: np.ndarray, x: float, what: str) -> float:
    order = np.argsort(xs)
    lx, ly = np.log(xs[order]), np.log(ys[order])
    if not (math.isfinite(x) and x > 0 and lx[0] <= math.log(x) <= lx[-1]):
        raise DataError(f"valve activity {x:.3g} m^2/s^2 lies outside {what} ({xs.min():.3g}-{xs.max():.3g} m^2/s^2)")
    return float(np.exp(np.interp(math.log(x), lx, ly)))


def bound_curve(machine: Machine, field: FieldParams, *, speed_m_s: float, fs: float, setpoint_m: float,
                sensors=("wheel", "ultrasonic", "hitch", "imu"), computation_delay: int = 0,
                estimation: EstimationParams | None = None, lqg: LqgParams | None = None) -> BoundCurve:
    """The LQG curve with ``sensors`` and the full-information ceiling with the preset's preview
    horizon, over the preset's sweep of speed weights (see the module docstring)."""
    estimation = estimation or load_estimation()
    lqg = lqg or load_lqg_params()
    weights = np.geomspace(lqg.sweep_min, lqg.sweep_max, lqg.sweep_points)
    common = dict(speed_m_s=speed_m_s, fs=fs, setpoint_m=setpoint_m, params=estimation,
                  computation_delay=computation_delay)
    model = tine_model(machine, field, sensors=sensors, **common)
    ahead = tine_model(machine, field, sensors=("wheel",), preview_m=lqg.preview_horizon * speed_m_s, **common)
    kalman = _kalman_gain(model)
    lq = [lqg_statistics(model, *lqg_gain(model, lqg, w), kalman=kalman) for w in weights]
    full = [full_information_statistics(ahead, lqg, w) for w in weights]
    return BoundCurve(weights=weights,
                      lqg_speed_ms=np.array([s["speed_ms"] for s in lq]),
                      lqg_depth_var=np.array([s["depth_variance_m2"] for s in lq]),
                      ceiling_speed_ms=np.array([s["speed_ms"] for s in full]),
                      ceiling_depth_var=np.array([s["depth_variance_m2"] for s in full]),
                      sensors=tuple(model.sensors), preview_horizon_s=lqg.preview_horizon)
