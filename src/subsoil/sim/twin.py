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

Stepping (the hot path, :meth:`Twin.advance`). Per plant step the work is the same as written out
above, but what does not change within a call is computed once: the command and the soil force are
held, so (without dead band) the valve and soil-force part of ``u Gamma`` is one array per call; the
tyre part depends only on the field and is computed for a window of steps at a time, with the ground
under the sensors. The loop then only does ``x Phi + term``, the flow limit, and (after the call, and
only if a hitch reached an end stop) a redo with the end-stop rule. The sensors are stepped after the
machine, over the whole call, in runs that end at the ultrasonic's refreshes so the noise is drawn in
the order of one step at a time. The numbers are those of the per-step formulation to floating-point
reassociation (``tests/sim/test_hot_path.py``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import MappingProxyType

import control
import numpy as np

from ..errors import DataError, ModelError
from ..machine import Machine
from ..plant.field import FieldParams
from ..plant.soil import draught_n, realise_soil_lines, vertical_force_n
from ..plant.terrain import FieldSurface, realise_fields
from ..plant.tractor import COMBINED_INPUTS, combined_state_space
from ..sensors.ultrasonic import UltrasonicSensor
from ..sensors.wheel import WheelSensor, depth_from_frame_height
from ..threads import cpus, run_tasks
from .rng import BatchRNG, field_generators, generator
from .settings import SimSettings, load_sim_settings

__all__ = ["Readings", "Twin", "Layout", "SENSORS", "FIELD_ROWS"]

SENSORS = ("wheel", "ultrasonic")
#: The combined model's inputs the machine's dynamics take (``s_tool`` only enters the depth output).
_DYNAMIC_INPUTS = tuple(n for n in COMBINED_INPUTS if n != "s_tool")
#: Of those, what the field imposes through the tyres: the heights under the axles and their rates.
_TYRE_INPUTS = ("w1", "dw1", "w2", "dw2")
#: What the field imposes at a plant step, the rows of ``Twin._exogenous``: the tyre inputs, then the
#: soil surface under the tine and the soil's bulk density and moisture there.
FIELD_ROWS = (*_TYRE_INPUTS, "soil", "bulk_density", "moisture")
_SOIL, _RHO, _MOIST = (FIELD_ROWS.index(n) for n in ("soil", "bulk_density", "moisture"))
_EX_TYRES = [FIELD_ROWS.index(n) for n in _TYRE_INPUTS]
#: The combined model's states the twin reads by name (python-control's labels: subsystem_state).
_HITCH_X, _HITCH_XDOT, _BODY_Z, _BODY_PITCH = "hitch_x", "hitch_xdot", "tractor_z", "tractor_theta"
_CHUNK = 256                            # plant steps sampled from the field at once
_PREPARE_ON_THREADS = 128               # fields from which the twin's preparations run on threads


@dataclass(frozen=True)
class Layout:
    """Where the combined model's named inputs and states sit in the twin's arrays, looked up once by
    their labels (:func:`~subsoil.plant.tractor.combined_state_space`).

    ``inputs``: the row of ``Gamma^T`` (the twin steps ``x Phi^T + u Gamma^T``) of each input the
    dynamics take; ``states``: the column of each state, e.g. ``hitch_x``, ``tractor_theta``; both
    in that order. The
    compiled kernel takes the same numbers (:meth:`kernel_indices`), so the two cannot disagree.
    """

    inputs: MappingProxyType
    states: MappingProxyType

    @classmethod
    def of(cls, input_labels, state_labels) -> Layout:
        layout = cls(MappingProxyType({n: i for i, n in enumerate(input_labels)}),
                     MappingProxyType({n: i for i, n in enumerate(state_labels)}))
        missing = [n for n in _DYNAMIC_INPUTS if n not in layout.inputs] + \
                  [n for n in (_HITCH_X, _HITCH_XDOT, _BODY_Z, _BODY_PITCH) if n not in layout.states]
        if missing:
            raise ModelError(f"the machine model has no {', '.join(missing)} (inputs {list(input_labels)}, "
                             f"states {list(state_labels)})")
        # the hitch's limits (Hitch.clip_states, clip_flow) act on its (x, xdot) as the first two columns
        if (layout.states[_HITCH_X], layout.states[_HITCH_XDOT]) != (0, 1):
            raise ModelError(f"the hitch's states must lead the machine's, got {list(state_labels)}")
        return layout

    def kernel_indices(self) -> tuple[int, ...]:
        """Rows of ``Gamma^T`` of w1, dw1, w2, dw2, f_s, v and the columns of hitch_x, hitch_xdot, in
        the order :func:`subsoil.sim._kernel.loop.steps_kernel` takes them (its parameters' order,
        whatever the model's)."""
        return (*(self.inputs[n] for n in ("w1", "dw1", "w2", "dw2", "f_s", "v")),
                self.states[_HITCH_X], self.states[_HITCH_XDOT])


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
    frame_pitch_rad: np.ndarray   # pitch of the frame (points ahead of the tine rise by a * pitch), truth
    tine_height_m: np.ndarray     # absolute height of the tine tip on the field's datum (m, up), truth
    body_height_m: np.ndarray     # the same without the hitch's stroke: the tractor body at the tine (m, up)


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
    generators : one random generator per field, instead of ``seed``.
    surface : a given surface (e.g. a measured profile) instead of random ones; it must cover the pass
        from ``-1 - lead`` m to ``length_m + lead`` m like :func:`~subsoil.plant.terrain.realise_fields`.
    """

    def __init__(self, machine: Machine, field: FieldParams, *, speed_m_s: float, length_m: float,
                 batch: int = 1, seed: int | None = None, settings: SimSettings | None = None,
                 setpoint_depth_m: float | None = None, generators: list[np.random.Generator] | None = None,
                 surface: FieldSurface | None = None):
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
        if not 0.0 < self.setpoint_depth < machine.wheel_sensor.frame_to_tine_tip:
            raise DataError(f"set depth must lie between 0 and the tine's length below the frame "
                            f"({machine.wheel_sensor.frame_to_tine_tip:g} m), got {self.setpoint_depth:g} m")
        gens = generators or field_generators(seed, self.batch)
        if len(gens) != self.batch:
            raise ValueError("one generator per field is needed")
        self._hitch = machine.hitch_model()
        tp = machine.tractor
        # Field realisations, one per generator so the batch does not change them.
        if surface is None:
            surface = realise_fields(field, self.length, gens)
        elif surface.batch != self.batch:
            raise ValueError(f"surface holds {surface.batch} fields, batch is {self.batch}")
        self.surface = surface
        self.wheel = WheelSensor(machine.wheel_sensor, field)
        self.ultrasonic = UltrasonicSensor(machine.ultrasonic, field)
        # Soil varies over metres: draw it on a coarse grid and interpolate linearly to the surface grid.
        # A field without soil (a road) has no draught and no soil force.
        if field.soil is not None:
            step = self.settings.soil_spacing
            n = int(np.ceil((self.surface.x[-1] - self.surface.x[0]) / step)) + 1
            coarse = self.surface.x[0] + step * np.arange(n)
            lines = realise_soil_lines(field.soil, float(coarse[0]), step, n, gens)
        self.rng = BatchRNG(gens, self.settings.noise_buffer)
        # Sensors and what they roll on / look at; the LVDT is calibrated once per machine, as in the
        # paper, from a stream of its own (not a field's), so the calibration does not depend on the batch.
        self.calibration = self.wheel.calibrate(generator("wheel calibration", seed))
        # What the sensors and tyres run on and the soil along the line, each from the surface (and the
        # soil lines) alone: for a large batch on threads (numpy releases the interpreter).
        dx = self.surface.dx

        def tyre(contact: float) -> tuple[np.ndarray, np.ndarray]:
            height = self.surface.tyre_enveloped(contact)
            return height, _gradient_rows(height, dx)

        tasks = {"wheel": lambda: self.wheel.prepare(self.surface),
                 "beam": lambda: self.ultrasonic.prepare(self.surface),
                 "front": lambda: tyre(machine.tyres.contact_length_front),
                 "rear": lambda: tyre(machine.tyres.contact_length_rear)}
        if field.soil is not None:
            tasks["rho"] = lambda: _interp_rows(self.surface.x, coarse, lines[0])
            tasks["moisture"] = lambda: _interp_rows(self.surface.x, coarse, lines[1])
        done = run_tasks(tasks, cpus() if self.batch >= _PREPARE_ON_THREADS else 1)
        self._wheel_ground, self._us_ground = done["wheel"], done["beam"]
        self._tyres = {name: done[name] for name in ("front", "rear")}
        if field.soil is None:
            self._rho = self._moisture = np.full_like(self.surface.soil, np.nan)
        else:
            self._rho, self._moisture = done["rho"], done["moisture"]
        # Positions along the line relative to the tine (m ahead).
        self._ahead = {
            "front": tp.tine_behind_rear_axle + tp.wheelbase,
            "rear": tp.tine_behind_rear_axle,
            "wheel": machine.sensor_ahead_of_tine("wheel"),
            "ultrasonic": machine.sensor_ahead_of_tine("ultrasonic"),
        }
        # Exact ZOH of the linear machine (once per machine and step: python-control's interconnection
        # and linearisation cost more than drawing a few fields).
        ss, d = _machine_zoh(machine, self.dt, _DYNAMIC_INPUTS)
        # (indexing the inputs keeps the states' order but not their labels: those are the whole model's)
        self.layout = Layout.of(d.input_labels, ss.state_labels)
        st = self.layout.states
        self._phi_t = np.ascontiguousarray(d.A.T)
        self._gam_t = np.ascontiguousarray(d.B.T)
        kh = machine.hitch.height_per_volt
        self._y_row = np.array(ss.C[ss.output_labels.index("y_tool")], float).ravel()  # y_tool = row @ state
        lt = tp.l_tine

        def frame_row(a: float) -> np.ndarray:
            # height of the frame point a ahead of the tine: z - (l_t - a) theta + alpha (alpha = kh x)
            row = np.zeros(len(st))
            row[st[_HITCH_X]], row[st[_BODY_Z]], row[st[_BODY_PITCH]] = kh, 1.0, -(lt - a)
            return row

        self._frame_rows = {name: frame_row(self._ahead[name]) for name in ("wheel", "ultrasonic")}
        self._pitch_row = frame_row(1.0) - frame_row(0.0)  # a frame point 1 m ahead rises by the pitch
        self._body_row = self._y_row.copy()
        self._body_row[st[_HITCH_X]] = 0.0  # the hitch's stroke moves the implement, not the tractor
        # the hitch's limits on the states (x - v_nominal, xdot) the linear model uses
        self._bounds = self._hitch.limits(machine.hitch.v_nominal)
        self.reset()

    # ------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start of the pass, tine at the set depth, everything at rest."""
        hp = self.machine.hitch
        self.k = 0
        self._win0, self._win_len = 0, 0
        ex = self._exogenous(0)
        self._force = np.zeros(self.batch)
        u = self._inputs(ex, np.full(self.batch, hp.v_nominal))
        # static equilibrium of the discrete system for the first inputs: x = (I - Phi)^-1 Gamma u
        eye = np.eye(self._phi_t.shape[0])
        self.state = np.linalg.solve(eye - self._phi_t.T, self._gam_t.T @ u.T).T
        self._y0 = ex[_SOIL] - self.setpoint_depth - self.state @ self._y_row
        self._force = self._soil_force(ex, self._depth(ex))
        above = {n: self._frame_height(n) - self.surface.sample(g, np.full(self.batch, self._ahead[n]))
                 for n, g in (("wheel", self._wheel_ground.ground), ("ultrasonic", self._us_ground.target))}
        self._wheel_state = self.wheel.initial_state(self.batch, above["wheel"])
        self._us_state = self.ultrasonic.initial_state(self.batch, above["ultrasonic"])
        self._sense(0, self.state[None])

    @property
    def t(self) -> float:
        return self.k * self.dt

    @property
    def x_tine(self) -> float:
        return self.speed * self.t

    def _exogenous(self, k: int) -> np.ndarray:
        """What the field imposes at plant step ``k``, whatever the machine does: (7, batch), rows
        :data:`FIELD_ROWS` (w1, dw1, w2, dw2, soil under the tine, bulk density, moisture).

        The speed is constant, so every position is known in advance; they are sampled a window of
        steps at a time (one vectorised call per layer instead of one per step, see :meth:`_fill`).
        """
        if not 0 <= k - self._win0 < self._win_len:
            self._fill(k, _CHUNK)
        return self._ex[:, :, k - self._win0]

    def _fill(self, k0: int, length: int) -> None:
        """Sample everything the field imposes at plant steps ``k0 .. k0 + length - 1``.

        Besides :meth:`_exogenous`'s rows: the tyre part of the input term ``u Gamma`` of each step
        (``_tyre_term``, (length, batch, nstates)), and the ground under the wheel and the echo target
        under the beam at the positions the sensors have after each step (``_wheel_ground_m``,
        ``_beam_target_m``, (length, batch)); ``_sensed_len`` is how many of those steps lie on the
        surface (a call that would take the sensors off it raises ModelError before it starts).
        """
        ks = np.arange(k0, k0 + length)
        x = self.speed * self.dt * ks
        x = np.minimum(x, self.surface.x[-1] - self._ahead["front"])  # past the end: hold the last point
        xf, xr = x + self._ahead["front"], x + self._ahead["rear"]
        sample = self.surface.sample_common
        (h1, g1), (h2, g2) = self._tyres["front"], self._tyres["rear"]
        rows = {"w1": sample(h1, xf), "dw1": self.speed * sample(g1, xf), "w2": sample(h2, xr),
                "dw2": self.speed * sample(g2, xr), "soil": sample("soil", x), "bulk_density": sample(self._rho, x),
                "moisture": sample(self._moisture, x)}
        self._ex = np.stack([rows[n] for n in FIELD_ROWS])
        # Gamma's rows of the four tyre inputs, weighted by them: the part of u Gamma fixed by the field
        # (one (length, 4) @ (4, nstates) product per field, so a field's numbers do not depend on the batch)
        tyre_rows = [self.layout.inputs[n] for n in _TYRE_INPUTS]
        self._tyre_term = np.matmul(self._ex[_EX_TYRES].transpose(1, 2, 0), self._gam_t[tyre_rows]).transpose(1, 0, 2)
        # sensor positions as the per-step code has them: tine at speed * (k dt)
        x_tine = self.speed * (ks * self.dt)
        surf = self.surface
        sensed = []
        for name, layer in (("wheel", self._wheel_ground.ground), ("ultrasonic", self._us_ground.target)):
            xs = x_tine + self._ahead[name]
            pos = (xs - surf.x[0]) / surf.dx
            on = (pos >= -1e-9) & (pos <= surf.x.size - 1 + 1e-9)
            sensed.append(surf.sample_steps(layer, np.where(on, xs, surf.x[0])))
            if not on.all():
                length = min(length, int(np.argmin(on)))
        self._wheel_ground_m, self._beam_target_m = sensed
        self._sensed_len = length
        self._win0, self._win_len = k0, ks.size

    def field_inputs(self, k: int) -> dict[str, np.ndarray]:
        """The field-imposed inputs at plant step ``k`` (for checks against other simulators)."""
        return dict(zip(FIELD_ROWS, self._exogenous(k).copy()))

    def _inputs(self, ex: np.ndarray, drive: np.ndarray) -> np.ndarray:
        """The dynamic inputs (w1, dw1, w2, dw2, f_s, v - v_nominal) in Gamma's order, (batch, 6)."""
        u = {n: ex[FIELD_ROWS.index(n)] for n in _TYRE_INPUTS}
        u["f_s"], u["v"] = self._force, drive - self.machine.hitch.v_nominal
        return np.column_stack([u[n] for n in self.layout.inputs])  # (its keys run in Gamma's row order)

    def _frame_height(self, sensor: str, states: np.ndarray | None = None) -> np.ndarray:
        """Absolute height of the frame (the wheel arm's pivot level) above the sensor (m, up), now or
        for given machine states (..., batch, nstates)."""
        states = self.state if states is None else states
        return (self._y0 + self.machine.wheel_sensor.frame_to_tine_tip) + states @ self._frame_rows[sensor]

    def _depth(self, ex: np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
        """The tine's depth under the soil of ``ex`` with the machine at ``state`` (default now)."""
        return ex[_SOIL] - (self._y0 + (self.state if state is None else state) @ self._y_row)

    def depth_true(self) -> np.ndarray:
        """True working depth of the tine now (m)."""
        return self._depth(self._exogenous(self.k))

    def surface_under_tine(self) -> np.ndarray:
        """Soil surface height under the tine now (m)."""
        return self._exogenous(self.k)[_SOIL].copy()

    def _draught(self, ex: np.ndarray, depth: np.ndarray) -> np.ndarray:
        if self.field.soil is None:
            return np.full(self.batch, np.nan)
        return draught_n(self.field.soil, ex[_RHO], ex[_MOIST], depth)

    def _soil_force(self, ex: np.ndarray, depth: np.ndarray) -> np.ndarray:
        return self._force_from(self._draught(ex, depth))

    def _force_from(self, draught: np.ndarray) -> np.ndarray:
        if self.field.soil is None:
            return np.zeros(self.batch)
        return vertical_force_n(draught, self.field.soil)

    def _check_sensed(self, end: int) -> None:
        """Raise ModelError (as sampling off the surface does) unless the sensors are on the surface at
        the window rows before ``end``."""
        if end > self._sensed_len:
            x = self.speed * ((self._win0 + self._sensed_len) * self.dt)
            for name, track in (("wheel", self._wheel_ground), ("ultrasonic", self._us_ground)):
                layer = track.ground if name == "wheel" else track.target
                self.surface.sample_rows(layer, np.full(self.batch, x + self._ahead[name]))  # raises
            raise ModelError(f"the sensors leave the field surface at x = {x:.3f} m")

    def _sense(self, j0: int, states: np.ndarray) -> None:
        """Step both sensors over the steps whose machine states (after the step) are ``states``
        (m, batch, nstates); ``j0`` is the window row of the first.

        The ultrasonic's refreshes draw noise from the same per-field streams as the LVDT, so the
        steps are taken in runs that end at a refresh: the draws come in the order of one step at a time.
        """
        self._check_sensed(j0 + states.shape[0])
        frame_w = self._frame_height("wheel", states)
        frame_u = self._frame_height("ultrasonic", states)
        dt, m, done = self.dt, states.shape[0], 0
        while done < m:
            run = min(m - done, self.ultrasonic.steps_to_refresh(self._us_state, dt))
            rows = slice(j0 + done, j0 + done + run)
            self._wheel_state, self._lvdt = self.wheel.roll(
                self._wheel_state, self._wheel_ground_m[rows], frame_w[done:done + run], dt, self.rng)
            self._us_state, self._us = self.ultrasonic.listen(
                self._us_state, self._beam_target_m[rows], frame_u[done:done + run], dt, self.rng)
            done += run

    # ------------------------------------------------------------------------------------------
    def advance(self, command_v: np.ndarray | float, duration_s: float) -> Readings:
        """Hold ``command_v`` (V, per field) for ``duration_s`` (a whole number of plant steps).

        The vertical soil force is held over the call (it moves the tine by about 1.5 um per N, so a
        control period's change does not matter), everything else is updated every plant step.
        """
        return self.advance_sampled(command_v, duration_s, ())[0]

    def advance_sampled(self, command_v: np.ndarray | float, duration_s: float,
                        at_steps=()) -> tuple[Readings, list[Readings]]:
        """:meth:`advance`, and the readings after each of ``at_steps`` (plant steps into the call, 1 to
        the call's steps, increasing): what a sensor sampled between two commands saw. The pass is the
        same as without them, number for number (the sensors are stepped in the same order; only their
        runs are cut at those steps)."""
        steps = int(round(duration_s / self.dt))
        if steps < 1 or abs(steps * self.dt - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"duration {duration_s!r} s is not a whole number of plant steps of {self.dt:g} s")
        v = np.broadcast_to(np.asarray(command_v, float), (self.batch,))
        hitch = self._hitch
        v0 = self.machine.hitch.v_nominal
        if not self._win0 <= self.k <= self.k + steps < self._win0 + self._win_len:  # need steps k .. k + steps
            self._fill(self.k, max(_CHUNK, steps + 1))
        j0 = self.k - self._win0
        self._check_sensed(j0 + 1 + steps)  # before anything moves
        tyre = self._tyre_term[j0:j0 + steps]
        # u Gamma = tyre part (field) + soil force part (held) + valve part (held unless dead band)
        g = self._gam_t
        i_force, i_valve, x = self.layout.inputs["f_s"], self.layout.inputs["v"], self.layout.states[_HITCH_X]
        held = self._force[:, None] * g[i_force]
        states = np.empty((steps + 1,) + self.state.shape)
        states[0] = self.state
        if self.machine.hitch.dead_band <= 0:
            # the valve drives towards the saturated command itself: constant over the call
            term = tyre + (held + (hitch.saturate(v) - v0)[:, None] * g[i_valve])
            self._integrate(states, lambda i: term[i], hitch.clip_flow)
            if hitch.reaches_stop(states[1:, :, x], *self._bounds):  # rare: redo with the end stops
                self._integrate(states, lambda i: term[i], hitch.clip_states)
        else:
            absolute = np.empty((self.batch, 2))  # the hitch's (x, xdot), x absolute, as Hitch.drive takes it
            xdot = self.layout.states[_HITCH_XDOT]

            def term(i):
                absolute[:, 0], absolute[:, 1] = states[i, :, x], states[i, :, xdot]
                absolute[:, 0] += v0
                return tyre[i] + (held + (hitch.drive(absolute, v) - v0)[:, None] * g[i_valve])

            self._integrate(states, term, hitch.clip_states)
        cuts = [int(s) for s in at_steps]
        if any(not 1 <= s <= steps for s in cuts) or any(b <= a for a, b in zip(cuts, cuts[1:])):
            raise ValueError(f"sample steps {cuts} must increase within 1..{steps}")
        samples, done = [], 0
        for s in cuts:
            if s > done:
                self._sense(j0 + 1 + done, states[1 + done:1 + s])
                done = s
            ex = self._ex[:, :, j0 + s]
            depth = self._depth(ex, states[s])
            samples.append(self._readings(ex, depth, self._draught(ex, depth), k=self.k + s, state=states[s]))
        if done < steps:
            self._sense(j0 + 1 + done, states[1 + done:])
        self.state = states[steps].copy()
        self.k += steps
        ex = self._exogenous(self.k)
        depth = self._depth(ex)
        draught = self._draught(ex, depth)
        self._force = self._force_from(draught)
        return self._readings(ex, depth, draught), samples

    def _integrate(self, states: np.ndarray, term, clip) -> None:
        """``states[i + 1] = clip(states[i] Phi + term(i))`` for the call's steps, in place."""
        lower, upper = self._bounds
        for i in range(states.shape[0] - 1):
            nxt = states[i + 1]
            np.matmul(states[i], self._phi_t, out=nxt)
            nxt += term(i)
            clip(nxt, lower, upper)

    def readings(self) -> Readings:
        """Sensor outputs and truth now."""
        ex = self._exogenous(self.k)
        depth = self._depth(ex)
        return self._readings(ex, depth, self._draught(ex, depth))

    def _readings(self, ex: np.ndarray, depth: np.ndarray, draught: np.ndarray, *, k: int | None = None,
                  state: np.ndarray | None = None) -> Readings:
        """The readings now, or at plant step ``k`` with machine ``state`` (the sensors as last stepped)."""
        wp = self.machine.wheel_sensor
        k = self.k if k is None else k
        state = self.state if state is None else state
        return Readings(
            t_s=k * self.dt,
            x_m=np.full(self.batch, self.speed * (k * self.dt)),
            depth_true_m=depth,
            lvdt_v=self._lvdt.copy(),
            ultrasonic_m=self._us.copy(),
            depth_wheel_m=depth_from_frame_height(self.calibration.height_m(self._lvdt), wp),
            depth_ultrasonic_m=depth_from_frame_height(self.ultrasonic.frame_height(self._us), wp, 0.0),
            draught_n=draught,
            moisture_pct=ex[_MOIST].copy(),
            bulk_density=ex[_RHO].copy(),
            hitch_position_v=state[:, self.layout.states[_HITCH_X]] + self.machine.hitch.v_nominal,
            frame_pitch_rad=state @ self._pitch_row,
            tine_height_m=self._y0 + state @ self._y_row,
            body_height_m=self._y0 + state @ self._body_row,
        )


@functools.lru_cache(maxsize=8)
def _machine_zoh(machine: Machine, dt: float, inputs: tuple[str, ...]):
    """The combined state space of ``machine`` and its exact ZOH at step ``dt`` (s) for ``inputs``
    (neither is changed by the twin, so twins of one machine share them)."""
    ss = combined_state_space(machine.hitch_model(), machine.tractor_model())
    dyn = ss[:, [COMBINED_INPUTS.index(n) for n in inputs]]
    return ss, control.c2d(dyn, dt, method="zoh")


def _gradient_rows(f: np.ndarray, dx: float) -> np.ndarray:
    """``numpy.gradient(f, dx, axis=1)`` (central differences inside, one-sided at the ends), its
    arithmetic written into one array without its temporaries."""
    out = np.empty_like(f)
    np.subtract(f[:, 2:], f[:, :-2], out=out[:, 1:-1])
    out[:, 1:-1] /= 2.0 * dx
    out[:, 0] = (f[:, 1] - f[:, 0]) / dx
    out[:, -1] = (f[:, -1] - f[:, -2]) / dx
    return out


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``numpy.interp(x, xp, fp[i])`` for every row i of ``fp`` at once (its formula: the slope of
    the knot interval times the distance from its left knot, plus that knot's value; ``fp[:, -1]``
    at and beyond the last knot, ``fp[:, 0]`` before the first)."""
    j = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, xp.size - 2)
    slopes = (fp[:, 1:] - fp[:, :-1]) / (xp[1:] - xp[:-1])  # each knot interval's (the point's, gathered)
    if np.all(x[1:] >= x[:-1]):
        # x in order (a surface grid): each interval's slope and left value repeated over its points,
        # the numbers of gathering them point by point copied in blocks
        per_knot = np.bincount(j, minlength=xp.size - 1)
        out = np.repeat(slopes, per_knot, axis=1) * (x - xp[j])
        out += np.repeat(fp[:, :-1], per_knot, axis=1)
    else:
        out = np.take(slopes, j, axis=1) * (x - xp[j])
        out += np.take(fp, j, axis=1)
    out[:, x >= xp[-1]] = fp[:, -1:]
    out[:, x < xp[0]] = fp[:, :1]
    return out
