"""Controllers on the estimated tine depth: any controller on the estimate, and LQG with preview.

The pendulum wheel reads the ground ahead of the tine from a pitching frame, so regulating its reading
regulates neither the tine's depth nor its timing. :class:`EstimatorLoop` puts a
:class:`~subsoil.estimation.kalman.TineEstimator` in front of a control law:

- :class:`OnEstimate`: any run-time controller (a PIDF, ...) given the estimated tine depth instead of
  the reading;
- :class:`LQGController`: ``u = -K X`` on the estimated state, with ``K`` the discrete LQR gain of the
  estimator's own model (:func:`subsoil.design.lqg.design_lqg`); the ground cells between the sensors
  and the tine are in the state, so ``K`` holds the preview feed-forward.

Each sample the loop takes its readings one of two ways. With ``observe(readings)`` (the measurement
callable of :func:`~subsoil.sim.closed_loop.run_pass`, which a trial gives every estimator loop
(:class:`~subsoil.sim.trials.EstimatorFeed`), or a logger's sample) it gets every sensor the estimator
was built with; otherwise ``step``'s own measurement is taken as the estimator's first depth sensor
(the wheel), so the loop also runs where only the depth reading reaches the controller. The command is saturated to the hitch's range and the estimator is told that
command, so the estimate follows the machine when the hitch saturates or hits its flow limit (the
observer is the anti-windup: nothing in the loop integrates what the hitch did not do).
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from ..estimation.kalman import TineEstimator
from ..estimation.model import DEPTH_SENSORS, TineModel
from .base import Controller, ManualMode

__all__ = ["EstimatorLoop", "OnEstimate", "LQGController"]


class EstimatorLoop(ManualMode):
    """A control law behind the tine-depth estimator of ``model`` (module docstring).

    ``source(readings) -> {sensor: values}`` turns what :meth:`observe` is given into the estimator's
    readings (e.g. :class:`~subsoil.estimation.sensors.TwinSensors`); None: :meth:`observe` takes the
    dict itself.
    """

    def __init__(self, model: TineModel, fs: float, *, v_min: float, v_max: float, v_nominal: float, source=None):
        if abs(model.dt * fs - 1.0) > 1e-6:
            raise DataError(f"estimator model sampled at {1 / model.dt:g} Hz, controller at {fs:g} Hz")
        self.model, self.fs = model, float(fs)
        self.v_min, self.v_max, self.v_nominal = float(v_min), float(v_max), float(v_nominal)
        self.source = source
        self.given_sensor = next(s for s in model.sensors if s in DEPTH_SENSORS)
        self.estimator: TineEstimator | None = None
        self._observed = False

    def reset(self) -> None:
        self.estimator = None
        self._observed = False
        self._manual = None
        if self.source is not None and hasattr(self.source, "reset"):
            self.source.reset()

    def _estimator(self, batch: int) -> TineEstimator:
        if self.estimator is None or self.estimator.batch != batch:
            self.estimator = TineEstimator(self.model, batch)
        return self.estimator

    def observe(self, readings) -> np.ndarray:
        """Fold in a sample of readings; return the estimated tine depth (m) that :meth:`step` then uses."""
        values = readings if self.source is None else self.source(readings)
        batch = np.asarray(next(iter(values.values()))).shape[0]
        est = self._estimator(batch)
        est.update(values)
        self._observed = True
        return est.depth()

    def step(self, measurement, setpoint, dt: float, *, saturated=None) -> np.ndarray:
        """One sample: fold in the reading, run the law, tell the estimator the command (V).

        ``saturated`` is not needed: the estimator is told the command that went out, so it follows
        what the hitch did. In manual mode the operator's command goes out and the estimator is told
        that one, so automatic resumes from the machine's real state.
        """
        meas = np.atleast_1d(np.asarray(measurement, float))
        if not self._observed:
            self._estimator(meas.shape[0]).update({self.given_sensor: meas})
        self._observed = False
        est = self.estimator
        if self._manual is not None:
            command = np.broadcast_to(self._manual, meas.shape).astype(float)
            self.track(est, setpoint, dt)
        else:
            command = np.clip(self.law(est, setpoint, dt), self.v_min, self.v_max)
        est.predict(command)
        return command if np.ndim(measurement) else command[0]

    def law(self, est: TineEstimator, setpoint, dt: float) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def track(self, est: TineEstimator, setpoint, dt: float) -> None:
        """In manual mode: keep the law's own state with the command that goes out (nothing to keep by
        default: the estimator is told the command)."""


class OnEstimate(EstimatorLoop):
    """``inner`` (any run-time controller) given the estimated tine depth."""

    def __init__(self, inner: Controller, model: TineModel, *, source=None):
        super().__init__(model, inner.fs, v_min=inner.v_min, v_max=inner.v_max, v_nominal=inner.v_nominal,
                         source=source)
        self.inner = inner

    def reset(self) -> None:
        super().reset()
        self.inner.reset()

    def law(self, est, setpoint, dt):
        return np.asarray(self.inner.step(est.depth(), setpoint, dt), float) * np.ones(est.batch)

    def set_manual(self, command) -> None:
        super().set_manual(command)
        self.inner.set_manual(command)

    def set_auto(self) -> None:
        super().set_auto()
        self.inner.set_auto()

    def track(self, est, setpoint, dt) -> None:
        self.inner.step(est.depth(), setpoint, dt)  # in manual, the inner controller tracks the command

    def components(self) -> dict[str, np.ndarray]:
        return self.inner.components()


class LQGController(EstimatorLoop):
    """``v = v_nominal - K X - k_q q`` on the estimate, ``q`` the integral of the estimated depth error
    (held while the command is saturated); ``gain`` over all of the model's states (zero on the sensor
    offsets). A set point other than the model's shifts every ground cell by the difference."""

    def __init__(self, model: TineModel, gain, integral_gain: float, fs: float, *, v_min: float, v_max: float,
                 v_nominal: float, source=None):
        super().__init__(model, fs, v_min=v_min, v_max=v_max, v_nominal=v_nominal, source=source)
        self.gain = np.asarray(gain, float).ravel()
        if self.gain.shape != (model.n,) or not np.all(np.isfinite(self.gain)):
            raise DataError(f"LQG gain must be {model.n} finite numbers, one per state")
        self.integral_gain = float(integral_gain)
        if not np.isfinite(self.integral_gain):
            raise DataError("LQG integral gain must be a finite number")
        self._ground_gain = float(self.gain[model.ground].sum())
        self._q = 0.0
        self._resume = None

    def reset(self) -> None:
        super().reset()
        self._q = 0.0
        self._resume = None

    def set_auto(self) -> None:
        # bumpless at the switch itself: the first automatic sample starts from the last manual command
        # (the estimate moves between the last manual sample and the first automatic one, and the
        # preview's gains on the ground's slope make that move worth volts with the wheel alone)
        if self._manual is not None:
            self._resume = self._manual
        super().set_auto()

    def _free(self, est, setpoint) -> np.ndarray:
        """The law's command without its integral term: state feedback and the set point's shift of
        every ground cell."""
        shift = self.model.setpoint - np.asarray(setpoint, float)
        return self.v_nominal - est.x @ self.gain - self._ground_gain * shift

    def _hold_integral(self, est, setpoint, command) -> None:
        """Bumpless: the integral with which the law gives ``command`` now (as a PID's integrator tracks
        the command going out)."""
        if self.integral_gain != 0.0:
            free = self._free(est, setpoint)
            self._q = (free - np.broadcast_to(command, free.shape)) / self.integral_gain

    def law(self, est, setpoint, dt):
        if self._resume is not None:
            self._hold_integral(est, setpoint, self._resume)
        self._resume = None
        v = self._free(est, setpoint) - self.integral_gain * self._q
        inside = (v > self.v_min) & (v < self.v_max)
        self._q = self._q + np.where(inside, (est.depth() - setpoint) * self.model.dt, 0.0)
        return v

    def track(self, est, setpoint, dt) -> None:
        self._hold_integral(est, setpoint, self._manual)
