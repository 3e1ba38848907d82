"""The pendulum wheel depth sensor (docs/theory/terrain-and-sensors.md): rolling geometry, pendulum dynamics, LVDT.

A heavy steel wheel (radius 0.2 m, 175 N) on a swinging arm under the frame; an LVDT between the frame
and the wheel shaft measures the *frame height* ``h``: the height of the arm's pivot on the frame above
the wheel's lowest point. On the soil that point is the contact point, so ``h`` is the frame height above
the surface the wheel rolls on.

Geometry. A rigid wheel of radius r on a profile ``p(x)`` cannot follow it into hollows narrower than its
chord: its centre rides on the upper envelope of circles of radius r centred on the profile, so its lowest
point is at::

    c(x) = max_{|u| <= r} ( p(x + u) + sqrt(r^2 - u^2) ) - r

A pit of depth h is bridged unless it is wider than the chord ``2 sqrt(r^2 - (r - h)^2)`` (0.26 m for
h = 0.05 m). The wheel rolls on soil + the part of the clods and of the stubble it does not crush, sunk
by the soil's sinkage (wet clods are plastic and flatten under 175 N; the paper's dry clods of field B
"were not broken by the wheel sensor").

Dynamics. The pendulum experiment gives the arm a natural frequency f_n and damping ratio zeta about its
working point. Linearised there, the arm pushes the wheel down with gravity plus an equivalent spring
``k = m w_n^2`` preloaded so that at the nominal frame height ``h_nom`` the wheel presses on the ground with
its weight W (``m = W / g``)::

    m y'' = -(W + k (h_nom - h)) - c (y' - y_f') + N,   h = y_f - y,   c = 2 zeta m w_n,   N >= 0

``y`` is the height of the wheel's lowest point, ``y_f`` that of the pivot. Contact is unilateral: N acts
only while the wheel is on the ground ``g(x)``; the wheel leaves it when the ground falls away faster
than the arm can push the wheel down, and lands again with the soil's coefficient of restitution (plastic
wet soil ~0: the energy is dissipated, so it does not bounce). In contact the wheel is held on the ground
(a holonomic constraint, no penalty stiffness, so 300 Hz steps are stable on asphalt too). The arm's end
stops bound ``h`` to the LVDT stroke.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import constants

from ..config import param
from ..errors import ConfigError, DataError, ModelError
from ..plant.field import FieldParams
from ..plant.terrain import FieldSurface

__all__ = [
    "WheelParams",
    "WheelSensor",
    "WheelTrack",
    "LvdtCalibration",
    "fit_calibration",
    "depth_from_frame_height",
    "rolling_envelope",
    "chord_length",
]

# state columns of WheelSensor
_Y, _V, _YF, _CONTACT, _H0 = range(5)


@dataclass(frozen=True)
class WheelParams:
    """Section ``[wheel_sensor]`` of a machine preset."""

    radius: float = param("m", gt=0, doc="wheel radius (paper: diameter 0.4 m)")
    weight: float = param("N", gt=0, doc="load of the wheel on the ground at the nominal frame height")
    natural_frequency: float = param("Hz", gt=0, doc="pendulum experiment")
    damping_ratio: float = param("1", ge=0, lt=1, doc="free damping of the arm (value lost)")
    ahead_of_tine: float = param("m", doc="wheel contact point ahead of the tine tip along the pass")
    frame_to_tine_tip: float = param("m", gt=0, doc="vertical distance from the arm pivot down to the tine tip")
    nominal_frame_height: float = param("m", gt=0, doc="pivot height above the soil at the set depth")
    stroke_min: float = param("m", gt=0, doc="smallest frame height the arm and LVDT allow")
    stroke_max: float = param("m", gt=0, doc="largest frame height (arm hangs on its stop)")
    lvdt_coefficients: tuple[float, ...] = param("V", doc="true LVDT volts as a polynomial of h (m), highest power first")
    lvdt_noise: float = param("V", ge=0, doc="rms noise of the LVDT signal")
    adc_bits: int = param("1", gt=0, le=32)
    adc_min: float = param("V")
    adc_max: float = param("V")
    sinkage_correction: float = param("m", ge=0, doc="mean correction subtracted from the measured frame height")

    def __post_init__(self) -> None:
        if not self.stroke_min < self.nominal_frame_height < self.stroke_max:
            raise ConfigError(
                "wheel_sensor: need stroke_min < nominal_frame_height < stroke_max, got "
                f"{self.stroke_min:g}, {self.nominal_frame_height:g}, {self.stroke_max:g} m"
            )
        if not self.adc_min < self.adc_max:
            raise ConfigError(f"wheel_sensor: need adc_min < adc_max, got {self.adc_min:g}, {self.adc_max:g} V")
        if not self.lvdt_coefficients:
            raise ConfigError("wheel_sensor: lvdt_coefficients must not be empty")
        h = np.linspace(self.stroke_min, self.stroke_max, 257)
        slope = np.polyval(np.polyder(np.asarray(self.lvdt_coefficients)), h)
        if not (np.all(slope > 0) or np.all(slope < 0)):
            raise ConfigError("wheel_sensor: the LVDT polynomial must be monotonic over the stroke")

    @property
    def mass(self) -> float:
        """Effective mass at the wheel (kg): its weight over standard gravity."""
        return self.weight / constants.g

    @property
    def stiffness(self) -> float:
        """Equivalent arm stiffness at the wheel, ``m w_n^2`` (N/m)."""
        return self.mass * (2.0 * math.pi * self.natural_frequency) ** 2

    @property
    def damping(self) -> float:
        """Free arm damping ``2 zeta m w_n`` (N s/m)."""
        return 2.0 * self.damping_ratio * self.mass * 2.0 * math.pi * self.natural_frequency

    def lvdt_volts(self, frame_height_m: np.ndarray) -> np.ndarray:
        """The true (noise-free, continuous) LVDT characteristic at frame height ``h`` (m)."""
        return np.polyval(np.asarray(self.lvdt_coefficients), frame_height_m)


def chord_length(radius_m: float, height_m: float) -> float:
    """Chord ``2 sqrt(r^2 - (r - h)^2)`` of a wheel of radius r at depth h below its lowest point (m)."""
    h = min(max(height_m, 0.0), radius_m)
    return 2.0 * math.sqrt(radius_m**2 - (radius_m - h) ** 2)


#: Profiles enveloped at once (a block of a few hundred kB stays in cache over the offsets).
_ENVELOPE_ROWS = 8


def rolling_envelope(profile: np.ndarray, radius_m: float, dx: float) -> np.ndarray:
    """Height of the lowest point of a rigid wheel rolling on ``profile`` (..., n) sampled at ``dx``.

    ``c(x) = max_{|u| <= r} (p(x + u) + sqrt(r^2 - u^2)) - r``, evaluated at the grid offsets
    ``u = j dx`` (exact on the grid; one vectorised maximum per offset and side). Near the ends only the
    available samples take part.
    """
    p = np.asarray(profile, dtype=float)
    if not (radius_m > 0 and dx > 0):
        raise ModelError(f"rolling_envelope: radius and dx must be > 0, got {radius_m!r}, {dx!r}")
    out = p.copy()
    reach = min(int(math.floor(radius_m / dx)), p.shape[-1] - 1)
    lifts = [math.sqrt(radius_m**2 - (j * dx) ** 2) - radius_m for j in range(1, reach + 1)]  # <= 0 off-centre
    # a few profiles at a time, so the passes over the offsets run in cache (the rows are independent)
    rows_p, rows_out = p.reshape(-1, p.shape[-1]), out.reshape(-1, p.shape[-1])
    for r in range(0, rows_p.shape[0], _ENVELOPE_ROWS):
        pb, ob = rows_p[r:r + _ENVELOPE_ROWS], rows_out[r:r + _ENVELOPE_ROWS]
        for j, lift in enumerate(lifts, start=1):
            np.maximum(ob[:, :-j], pb[:, j:] + lift, out=ob[:, :-j])
            np.maximum(ob[:, j:], pb[:, :-j] + lift, out=ob[:, j:])
    return out


@dataclass(frozen=True)
class LvdtCalibration:
    """Polynomial ``h = P(volts)`` fitted to a calibration run, with its residuals.

    ``coefficients`` are highest power first (numpy.polyval); ``residual_rms_m``/``residual_max_m`` are
    the fit residuals in metres; ``volts_range`` the calibrated span (the inverse is searched in it).
    """

    coefficients: tuple[float, ...]
    residual_rms_m: float
    residual_max_m: float
    volts_range: tuple[float, float]

    def height_m(self, volts):
        """Frame height (m) from LVDT volts; scalar in, float out."""
        out = np.polyval(np.asarray(self.coefficients), np.asarray(volts, dtype=float))
        return float(out) if np.ndim(out) == 0 else out

    def volts(self, height_m):
        """Volts that read as ``height_m``: the inverse of :meth:`height_m` on the calibrated span.

        Newton's method from the linear interpolation between the span's ends; the calibration
        polynomial is monotonic on its span (checked at fit time), so it converges.
        """
        h = np.asarray(height_m, dtype=float)
        coef = np.asarray(self.coefficients)
        deriv = np.polyder(coef)
        v0, v1 = self.volts_range
        h0, h1 = np.polyval(coef, v0), np.polyval(coef, v1)
        v = v0 + (h - h0) * (v1 - v0) / (h1 - h0)
        for _ in range(50):
            step = (np.polyval(coef, v) - h) / np.polyval(deriv, v)
            v = v - step
            if np.all(np.abs(step) < 1e-12 * max(1.0, abs(v1 - v0))):
                break
        return float(v) if np.ndim(v) == 0 else v


def fit_calibration(heights_m, volts, degree: int = 2) -> LvdtCalibration:
    """Least-squares polynomial ``h = P(volts)`` of ``degree`` through a calibration run.

    ``heights_m`` are the known frame heights (m), ``volts`` the LVDT readings there. Raises DataError on
    mismatched, non-finite, too few or non-monotonic data.
    """
    h = np.asarray(heights_m, dtype=float).reshape(-1)
    v = np.asarray(volts, dtype=float).reshape(-1)
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 1:
        raise DataError(f"calibration: degree must be a whole number >= 1, got {degree!r}")
    if h.size != v.size:
        raise DataError(f"calibration: {h.size} heights but {v.size} voltages")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(v))):
        raise DataError("calibration: heights and voltages must be finite")
    if np.unique(v).size < degree + 1:
        raise DataError(f"calibration: a degree-{degree} fit needs at least {degree + 1} distinct voltages, got {np.unique(v).size}")
    coef = np.polyfit(v, h, degree)
    span = (float(v.min()), float(v.max()))
    slope = np.polyval(np.polyder(coef), np.linspace(*span, 257))
    if not (np.all(slope > 0) or np.all(slope < 0)):
        raise DataError("calibration: the fitted polynomial is not monotonic over the calibrated voltages")
    resid = h - np.polyval(coef, v)
    return LvdtCalibration(
        coefficients=tuple(float(c) for c in coef),
        residual_rms_m=float(np.sqrt(np.mean(resid**2))),
        residual_max_m=float(np.max(np.abs(resid))),
        volts_range=span,
    )


def depth_from_frame_height(frame_height_m, params: WheelParams, sinkage_correction_m=None):
    """Working depth (m, positive down) from the measured frame height (m).

    The tine tip is ``frame_to_tine_tip`` below the pivot and the soil is ``h - s`` below it (the wheel
    sinks by s and over-measures h by s), so ``depth = frame_to_tine_tip - (h - s)``. ``s`` defaults to
    the preset's ``sinkage_correction``. Scalars give a float.
    """
    s = params.sinkage_correction if sinkage_correction_m is None else sinkage_correction_m
    depth = params.frame_to_tine_tip - (np.asarray(frame_height_m, dtype=float) - s)
    return float(depth) if np.ndim(depth) == 0 else depth


@dataclass(frozen=True, eq=False)
class WheelTrack:
    """What :meth:`WheelSensor.prepare` precomputes: the height of the wheel's lowest point on the ground.

    ``ground`` is (batch, n) on ``surface.x``: the rolling envelope of soil + clods + uncrushed stubble,
    minus sinkage.
    """

    surface: FieldSurface
    ground: np.ndarray


def _last_of_draws(rng, batch: int, steps: int) -> np.ndarray:
    """The last of ``steps`` consecutive (batch,) standard normal draws from ``rng``.

    A per-field generator (:class:`subsoil.sim.rng.BatchRNG`, which has ``batch``) gives them in one
    (batch, steps) call, column j being draw j; any other generator is called once per step.
    """
    if steps > 1 and getattr(rng, "batch", None) == batch:
        return rng.standard_normal((batch, steps))[:, -1]
    for _ in range(steps):
        z = rng.standard_normal((batch,))
    return z


def _check_dt(dt: float) -> float:
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise ModelError(f"dt must be a finite time step > 0 s, got {dt!r}")
    return float(dt)


class WheelSensor:
    """The pendulum wheel with its LVDT on one field, batched.

    ``step`` advances the wheel by ``dt`` and returns the LVDT volts (noise and ADC quantisation
    included). The state is an opaque (batch, 5) array from :meth:`initial_state`.
    """

    def __init__(self, params: WheelParams, field: FieldParams):
        self.params = params
        self.field = field
        self.restitution = field.contact.restitution
        self._lvdt = tuple(float(c) for c in params.lvdt_coefficients)
        self._lsb = (params.adc_max - params.adc_min) / (2**params.adc_bits - 1)
        # m a = -(W + k h_nom) + k h - c (v - v_f): constants of the step, per unit mass
        self._a0 = -(params.weight + params.stiffness * params.nominal_frame_height) / params.mass
        self._k_m = params.stiffness / params.mass
        self._c_m = params.damping / params.mass

    # --- surface --------------------------------------------------------------------------------
    def rolling_profile(self, surface: FieldSurface) -> np.ndarray:
        """What the wheel rolls on before enveloping: soil + uncrushed clods and stubble - sinkage."""
        clods, stubble = self.field.clods, self.field.stubble
        on_top = np.maximum((1.0 - clods.crushability) * surface.clods, (1.0 - stubble.crushability) * surface.stubble)
        return surface.soil + on_top - surface.sinkage

    def prepare(self, surface: FieldSurface) -> WheelTrack:
        """Precompute the envelope the wheel rolls on (once per surface)."""
        ground = rolling_envelope(self.rolling_profile(surface), self.params.radius, surface.dx)
        return WheelTrack(surface=surface, ground=ground)

    # --- dynamics -------------------------------------------------------------------------------
    def initial_state(self, batch: int, frame_height_m: np.ndarray | float) -> np.ndarray:
        """Wheel at rest ``frame_height_m`` below the pivot (m); placed on the ground at the first step."""
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ModelError(f"batch must be a whole number >= 1, got {batch!r}")
        state = np.full((int(batch), 5), np.nan)
        state[:, _V] = 0.0
        state[:, _CONTACT] = 1.0
        state[:, _H0] = np.broadcast_to(np.asarray(frame_height_m, dtype=float), (int(batch),))
        return state

    def step(
        self,
        state: np.ndarray,
        x_m: np.ndarray,
        frame_y_m: np.ndarray,
        prepared: WheelTrack,
        dt: float,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt`` (s). ``x_m`` (batch,) wheel position along the line (m); ``frame_y_m`` (batch,)
        absolute pivot height (m, up, surface datum). Returns ``(state, lvdt_volts)``."""
        dt = _check_dt(dt)
        ground = prepared.surface.sample_rows(prepared.ground, x_m)
        y_f = frame_y_m if isinstance(frame_y_m, np.ndarray) else np.asarray(frame_y_m, dtype=float)
        return self.roll(state, ground[None], np.broadcast_to(y_f, ground.shape)[None], dt, rng)

    def roll(
        self,
        state: np.ndarray,
        ground_m: np.ndarray,
        frame_y_m: np.ndarray,
        dt: float,
        rng: np.random.Generator | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``m`` steps of ``dt`` (s) over given ground: what :meth:`step` does ``m`` times.

        ``ground_m`` (m, batch) is the height of the ground under the wheel at each step (the track of
        :meth:`prepare` sampled at the wheel's positions), ``frame_y_m`` (m, batch) the pivot heights.
        Returns ``(state, lvdt_volts)`` after the last step; the LVDT noise of every step is drawn (one
        standard normal per field and step, in step order) but only the last reading is formed.
        """
        dt = _check_dt(dt)
        ground = np.asarray(ground_m, dtype=float)
        frame_y = np.asarray(frame_y_m, dtype=float)
        if frame_y.shape != ground.shape:
            frame_y = np.broadcast_to(frame_y, ground.shape)
        m = ground.shape[0]
        y, v, y_f_prev = state[:, _Y], state[:, _V], state[:, _YF]
        was_on = state[:, _CONTACT] > 0.5
        inv_dt = 1.0 / dt
        # the pivot's speed over each step (the damper's reference)
        frame_v = np.concatenate([frame_y[:1] - y_f_prev, frame_y[1:] - frame_y[:-1]]) * inv_dt
        # Rolling on: while every wheel stays on the ground its path is the ground itself, so those
        # steps are computed at once and checked (_on_ground_steps); a step where a wheel would lift
        # off, fly or hang on its stop is taken on its own (_free_step), and once every wheel is on the
        # ground again the rest is tried at once again. Same arithmetic either way, same numbers.
        j = 0
        rolling = was_on.all() and not np.isnan(y).any()
        while j < m:
            if rolling and m - j > 1:
                done, v_ground = self._on_ground_steps(y, v, ground[j:], frame_y[j:], frame_v[j:], dt, inv_dt)
                if done:
                    y, v = ground[j + done - 1], v_ground[done - 1]
                    j += done
                    if j == m:
                        break
            y, v, was_on = self._free_step(state if j == 0 else None, y, v, was_on, ground[j], frame_y[j],
                                           frame_v[j], dt, inv_dt)
            j += 1
            rolling = was_on.all()
        new = np.empty_like(state)
        new[:, _Y] = y
        new[:, _V] = v
        new[:, _YF] = frame_y[-1]
        new[:, _CONTACT] = was_on
        new[:, _H0] = state[:, _H0]
        noise = None
        if rng is not None and self.params.lvdt_noise > 0:
            noise = _last_of_draws(rng, state.shape[0], m)
        return new, self._lvdt_volts(frame_y[-1] - y, noise)

    def _accel(self, y, v, y_f, v_f):
        # arm force (gravity + equivalent spring, preloaded to W at h_nom) and relative damping, per
        # unit mass: m a = -(W + k (h_nom - h)) - c (v - v_f),  h = y_f - y
        return self._a0 + self._k_m * (y_f - y) - self._c_m * (v - v_f)

    def _on_ground_steps(self, y, v, ground, frame_y, frame_v, dt, inv_dt):
        """Steps (from the first) over which every wheel stays on the ground, and its speeds (m, batch).

        On the ground the wheel's height is the ground's and its speed the ground's over the step, so
        each step's free motion (the arm's pull) is known in advance and checked against the ground.
        """
        y_prev = np.concatenate([y[None], ground[:-1]])
        v_ground = (ground - y_prev) * inv_dt
        v_prev = np.concatenate([v[None], v_ground[:-1]])
        v_free = v_prev + self._accel(y_prev, v_prev, frame_y, frame_v) * dt
        stays = (y_prev + v_free * dt <= ground) & ~(frame_y - ground > self.params.stroke_max)
        ok = stays.all(axis=1)
        return (ground.shape[0] if ok.all() else int(np.argmin(ok))), v_ground

    def _free_step(self, state, y, v, was_on, ground, y_f, v_f, dt, inv_dt):
        """One step of the arm with unilateral contact; returns the new (y, v, on_ground).

        ``state`` (the state the run started from) is given for the run's first step only: a wheel
        that has not been placed yet (NaN height) is hung ``frame_height`` below the pivot, at rest.
        """
        p = self.params
        if state is not None and np.isnan(y).any():
            fresh = np.isnan(y)
            y = np.where(fresh, y_f - state[:, _H0], y)
            v_f = np.where(fresh, 0.0, v_f)  # no pivot motion before the first step
            v = np.where(fresh, 0.0, v)
            was_on = was_on & ~fresh
            ground_prev = np.where(fresh, ground, y)
        else:
            ground_prev = y  # on the ground last step => its height was y (used only where was_on)
        # semi-implicit (symplectic) Euler: w_n dt << 1 at plant rates, energy-neutral for the free arm
        v_new = v + self._accel(y, v, y_f, v_f) * dt
        y_new = y + v_new * dt
        # unilateral contact: the wheel cannot be below the ground. Rolling on (was on, still on): it
        # moves with the ground. Landing: it bounces off with the restitution times its approach
        # speed (a ground that was not under the wheel has no speed of its own).
        on_ground = y_new <= ground
        landing = on_ground & ~was_on
        v_ground = np.where(on_ground, (ground - ground_prev) * inv_dt, v_new)
        if landing.any():
            bounce = self.restitution * np.maximum(0.0 - v_new, 0.0) if self.restitution > 0 else 0.0
            v_ground = np.where(landing, bounce, v_ground)
        v_new = v_ground
        y_new = np.where(on_ground, ground, y_new)
        # arm end stops: the frame drags the hanging wheel up at stroke_max
        hanging = y_f - y_new > p.stroke_max
        if hanging.any():
            y_new = np.where(hanging, y_f - p.stroke_max, y_new)
            v_new = np.where(hanging, np.maximum(v_new, v_f), v_new)
            on_ground = y_new <= ground + 1e-12
        return y_new, v_new, on_ground

    @staticmethod
    def frame_height(state: np.ndarray) -> np.ndarray:
        """True pivot height above the wheel's lowest point (m), what a perfect LVDT would read."""
        return state[:, _YF] - state[:, _Y]

    @staticmethod
    def in_contact(state: np.ndarray) -> np.ndarray:
        """Whether each wheel is on the ground."""
        return state[:, _CONTACT] > 0.5

    # --- LVDT -----------------------------------------------------------------------------------
    def lvdt_reading(self, frame_height_m: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """LVDT volts: the true characteristic (stroke-limited) + noise, quantised by the ADC."""
        noise = None
        if rng is not None and self.params.lvdt_noise > 0:
            noise = rng.standard_normal(np.shape(frame_height_m))
        return self._lvdt_volts(frame_height_m, noise)

    def _lvdt_volts(self, frame_height_m: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        """:meth:`lvdt_reading` with the standard normal draws given (None: no noise)."""
        p = self.params
        h = np.minimum(np.maximum(frame_height_m, p.stroke_min), p.stroke_max)
        volts = np.zeros_like(h)
        for c in self._lvdt:  # Horner: the true characteristic p.lvdt_volts(h)
            volts = volts * h + c
        if noise is not None:
            volts = volts + p.lvdt_noise * noise
        lsb = self._lsb
        codes = np.rint((np.minimum(np.maximum(volts, p.adc_min), p.adc_max) - p.adc_min) / lsb)
        return p.adc_min + codes * lsb

    def calibrate(self, rng: np.random.Generator, points: int = 21, degree: int = 2) -> LvdtCalibration:
        """Simulate the paper's calibration: LVDT volts at ``points`` known frame heights over the
        stroke, then the polynomial fit."""
        p = self.params
        heights = np.linspace(p.stroke_min, p.stroke_max, points)
        return fit_calibration(heights, self.lvdt_reading(heights, rng), degree=degree)
