"""The digital twin: one machine driven over a batch of random fields, stepped at the plant rate.

The linear part (hitch + tractor, :func:`~subsoil.plant.tractor.combined_state_space`) is discretised
once by an exact zero-order hold at the plant step: with the inputs ``u`` held over a step of length
``h``::

    x[k+1] = Phi x[k] + Gamma u[k],   [Phi Gamma; 0 I] = expm([A B; 0 0] h)

(python-control's ``c2d(..., "zoh")``). The hitch's limits act between steps: its input is the
position the valve drives towards (:meth:`Hitch.drive`: saturation and dead band) and its states are
clipped after each step (:meth:`Hitch.limit`: flow limit and end stops). With no limit active the twin
is exactly the linear model.

Geometry (heights in m, up, on the datum of the field surface): the tine tip is at
``y0 + y_tool`` where ``y_tool`` is the model output and ``y0`` puts the tip at the set depth at the
start; the true working depth is ``soil(x_tine) - (y0 + y_tool)``. Sensors sit on the implement frame,
``frame_to_tip`` above the tip, ``ahead_of_tine`` ahead of it; a frame point ``a`` ahead of the tine
rises by ``z - (l_t - a) theta + alpha``.

Every field of the batch has its own random stream (:mod:`subsoil.sim.rng`), so a batch gives the
numbers its fields give one by one.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from ..machine import Machine
from ..plant.field import FieldParams
from ..plant.soil import draught_n, realise_soil, vertical_force_n
from ..plant.terrain import FieldSurface, realise_field
from ..plant.tractor import COMBINED_INPUTS, combined_state_space
from ..sensors.ultrasonic import UltrasonicSensor
from ..sensors.wheel import WheelSensor, depth_from_frame_height
from .rng import BatchRNG, field_generators
from .settings import SimSettings, load_sim_settings

__all__ = ["Readings", "Twin", "SENSORS"]

SENSORS = ("wheel", "ultrasonic")
_DYNAMIC_INPUTS = COMBINED_INPUTS[:6]  # w1, dw1, w2, dw2, f_s, v (s_tool only enters the depth output)


@dataclass(frozen=True)
class Readings:
    """What the sensors and the simulation truth say at one instant; arrays of shape (batch,)."""

    t_s: float
    x_m: np.ndarray               # tine position along the line
    depth_true_m: np.ndarray      # simulation truth
    lvdt_v: np.ndarray            # wheel sensor's LVDT
    ultrasonic_m: np.ndarray      # ultrasonic distance frame to first echo
    depth_wheel_m: np.ndarray     # depth from the wheel (calibration + sinkage correction)
    depth_ultrasonic_m: np.ndarray
    draught_n: np.ndarray         # true draught (sensor noise is the logger's business)
    moisture_pct: np.ndarray
    bulk_density: np.ndarray      # Mg m^-3 at the reference depth, truth
    hitch_position_v: np.ndarray  # lower-link position, volt-equivalents


class Twin:
    """The machine on ``batch`` random realisations of ``field`` at constant speed.

    Parameters
    ----------
    machine, field : presets (``load_machine``, ``load_field``).
    speed_m_s : forward speed (m/s), > 0.
    length_m : length of the pass (m) the fields are drawn for.
    batch : number of fields simulated at once.
    seed : seeds the per-field streams (None: fresh entropy).
    settings : simulator settings (default: the shipped preset).
    setpoint_depth_m : depth the tine starts at (default from settings).
    """

    def __init__(self, machine: Machine, field: FieldParams, *, speed_m_s: float, length_m: float,
                 batch: int = 1, seed: int | None = None, settings: SimSettings | None = None,
                 setpoint_depth_m: float | None = None, generators: list[np.random.Generator] | None = None):
        from ..errors import DataError

        if not np.isfinite(speed_m_s) or speed_m_s <= 0:
            raise DataError(f"speed must be a positive number of m/s, got {speed_m_s!r}")
        if not np.isfinite(length_m) or length_m <= 0:
            raise DataError(f"length must be a positive number of metres, got {length_m!r}")
        self.machine, self.field = machine, field
        self.settings = settings or load_sim_settings()
        self.speed = float(speed_m_s)
        self.length = float(length_m)
        self.batch = int(batch)
        self.dt = 1.0 / self.settings.plant_rate
        self.setpoint_depth = self.settings.setpoint_depth if setpoint_depth_m is None else float(setpoint_depth_m)
        gens = generators or field_generators(seed, self.batch)
        if len(gens) != self.batch:
            raise ValueError("one generator per field is needed")
        self._hitch = machine.hitch_model()
        tractor = machine.tractor_model()
        tp = machine.tractor
        # Field realisations, one per generator so the batch does not change them.
        surfaces = [realise_field(field, self.length, batch=1, rng=g) for g in gens]
        self.surface = _stack_surfaces(surfaces)
        soils = [realise_soil(field.soil, self.surface.x, batch=1, rng=g) for g in gens]
        self._rho = np.concatenate([s[0] for s in soils])
        self._moisture = np.concatenate([s[1] for s in soils])
        self.rng = BatchRNG(gens, self.settings.noise_buffer)
        # Sensors and what they roll on / look at.
        self.wheel = WheelSensor(machine.wheel_sensor, field)
        self.ultrasonic = UltrasonicSensor(machine.ultrasonic, field)
        self._wheel_ground = self.wheel.prepare(self.surface)
        self._us_ground = self.ultrasonic.prepare(self.surface)
        self._front_tyre = self.surface.tyre_input_profile(machine.tyres.contact_length_front)
        self._rear_tyre = self.surface.tyre_input_profile(machine.tyres.contact_length_rear)
        # Positions along the line relative to the tine (m ahead).
        self._ahead = {
            "front": tp.tine_behind_rear_axle + tp.wheelbase,
            "rear": tp.tine_behind_rear_axle,
            "wheel": machine.wheel_sensor.ahead_of_tine,
            "ultrasonic": machine.wheel_sensor.ahead_of_tine + machine.ultrasonic.ahead_of_wheel,
        }
        # Exact ZOH of the linear machine.
        ss = combined_state_space(self._hitch, tractor)
        dyn = ss[:, [COMBINED_INPUTS.index(n) for n in _DYNAMIC_INPUTS]]
        d = control.c2d(dyn, self.dt, method="zoh")
        self._phi_t = np.ascontiguousarray(d.A.T)
        self._gam_t = np.ascontiguousarray(d.B.T)
        kh = machine.hitch.height_per_volt
        self._y_row = np.asarray(ss.C[0]).ravel()  # y_tool = row @ state (no feedthrough)
        lt = tp.l_tine
        self._frame_rows = {
            name: np.array([kh, 0.0, 1.0, -(lt - self._ahead[name]), 0.0, 0.0]) for name in ("wheel", "ultrasonic")
        }
        self.reset()

    # ------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start of the pass, tine at the set depth, everything at rest."""
        hp = self.machine.hitch
        self.k = 0
        self.t = 0.0
        self._x0 = 0.0
        u = self._inputs(0, np.zeros(self.batch), np.full(self.batch, hp.v_nominal))
        # static equilibrium of the discrete system for the first inputs: x = (I - Phi)^-1 Gamma u
        eye = np.eye(self._phi_t.shape[0])
        self.state = np.linalg.solve(eye - self._phi_t.T, self._gam_t.T @ u.T).T
        y_tool = self.state @ self._y_row
        self._y0 = self._at("soil", 0.0) - self.setpoint_depth - y_tool
        frame_h = {n: self._frame_height(n) for n in ("wheel", "ultrasonic")}
        self._wheel_state = self.wheel.initial_state(self.batch, frame_h["wheel"])
        self._us_state = self.ultrasonic.initial_state(self.batch, frame_h["ultrasonic"])
        self._lvdt = np.full(self.batch, np.nan)
        self._us = np.full(self.batch, np.nan)
        self._sense(self.dt)
        self._force = self._soil_force(self.depth_true())

    @property
    def x_tine(self) -> float:
        return self._x0 + self.speed * self.t

    def _at(self, layer, ahead: float) -> np.ndarray:
        return self.surface.sample(layer, np.full(self.batch, self.x_tine + ahead))

    def _inputs(self, k: int, force: np.ndarray, drive: np.ndarray) -> np.ndarray:
        """Rows of (w1, dw1, w2, dw2, f_s, v - v_nominal) at plant step ``k`` (batch, 6)."""
        x = np.full(self.batch, self._x0 + self.speed * k * self.dt)
        xf, xr = x + self._ahead["front"], x + self._ahead["rear"]
        w1, s1 = self.surface.sample_with_slope(self._front_tyre, xf)
        w2, s2 = self.surface.sample_with_slope(self._rear_tyre, xr)
        return np.column_stack([w1, s1 * self.speed, w2, s2 * self.speed, force, drive - self.machine.hitch.v_nominal])

    def _frame_height(self, sensor: str) -> np.ndarray:
        """Absolute height of the sensor's frame point (m, up)."""
        return self._y0 + self.machine.wheel_sensor.frame_to_tip + self.state @ self._frame_rows[sensor]

    def depth_true(self) -> np.ndarray:
        return self._at("soil", 0.0) - (self._y0 + self.state @ self._y_row)

    def _soil_force(self, depth: np.ndarray) -> np.ndarray:
        rho, w = self._soil_here()
        return vertical_force_n(draught_n(self.field.soil, rho, w, depth), self.field.soil)

    def _soil_here(self) -> tuple[np.ndarray, np.ndarray]:
        x = np.full(self.batch, self.x_tine)
        return self.surface.sample(self._rho, x), self.surface.sample(self._moisture, x)

    def _sense(self, dt: float) -> None:
        x = self.x_tine
        self._wheel_state, self._lvdt = self.wheel.step(
            self._wheel_state, np.full(self.batch, x + self._ahead["wheel"]), self._frame_height("wheel"),
            self._wheel_ground, dt, self.rng)
        self._us_state, self._us = self.ultrasonic.step(
            self._us_state, np.full(self.batch, x + self._ahead["ultrasonic"]), self._frame_height("ultrasonic"),
            self._us_ground, dt, self.rng)

    # ------------------------------------------------------------------------------------------
    def advance(self, command_v: np.ndarray | float, duration_s: float) -> Readings:
        """Hold ``command_v`` (V, per field) for ``duration_s`` (a whole number of plant steps)."""
        steps = int(round(duration_s / self.dt))
        if steps < 1 or abs(steps * self.dt - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"duration {duration_s!r} s is not a whole number of plant steps of {self.dt:g} s")
        v = np.broadcast_to(np.asarray(command_v, float), (self.batch,))
        hitch = self._hitch
        v0 = self.machine.hitch.v_nominal
        for _ in range(steps):
            absolute = self.state[:, :2].copy()
            absolute[:, 0] += v0
            drive = hitch.drive(absolute, v)
            u = self._inputs(self.k, self._force, drive)
            self.state = self.state @ self._phi_t + u @ self._gam_t
            absolute = self.state[:, :2].copy()
            absolute[:, 0] += v0
            hitch.limit(absolute)
            self.state[:, 0] = absolute[:, 0] - v0
            self.state[:, 1] = absolute[:, 1]
            self.k += 1
            self.t = self.k * self.dt
            self._sense(self.dt)
            self._force = self._soil_force(self.depth_true())
        return self.readings()

    def readings(self) -> Readings:
        """Sensor outputs and truth now."""
        wp = self.machine.wheel_sensor
        rho, w = self._soil_here()
        depth = self.depth_true()
        return Readings(
            t_s=self.t,
            x_m=np.full(self.batch, self.x_tine),
            depth_true_m=depth,
            lvdt_v=self._lvdt.copy(),
            ultrasonic_m=self._us.copy(),
            depth_wheel_m=depth_from_frame_height(self.wheel.calibration.height_m(self._lvdt), wp,
                                                  self.field.contact.sinkage_correction),
            depth_ultrasonic_m=depth_from_frame_height(self._us, wp, 0.0),
            draught_n=draught_n(self.field.soil, rho, w, depth),
            moisture_pct=w,
            bulk_density=rho,
            hitch_position_v=self.state[:, 0] + self.machine.hitch.v_nominal,
        )


def _stack_surfaces(surfaces: list[FieldSurface]) -> FieldSurface:
    """One batch surface from single-field realisations on the same grid."""
    first = surfaces[0]
    layers = {name: np.concatenate([getattr(s, name) for s in surfaces]) for name in ("soil", "tyre", "clods", "stubble")}
    return type(first)(x=first.x, **layers, **{k: v for k, v in vars(first).items()
                                                   if k not in ("x", "soil", "tyre", "clods", "stubble")})
