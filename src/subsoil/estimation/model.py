"""The estimator's linear model: the machine, the tyre inputs and the ground ahead of the tine, sampled
at the control rate.

State (deviations from the start of the pass; the twin starts at the static equilibrium, so they are
zero there)::

    X = [ machine (6)      hitch x - v_nominal, xdot, body bounce z, pitch theta, z', theta'
          tyre tracks (2)  the front and rear tyres' tracks' own parts, not shared with the tine's line, d1, d2
          soil force (1)   the vertical soil force on the tine f_s, about its value at the start
          ground (N + 1)   G_0 .. G_N: the soil the tine will meet, every dx = v / fs ahead of it,
                           relative to the set depth (the tine's depth is G_0 - y_tool), on to the
                           front axle and as far beyond it as its tyre's input reaches
          pending (d)      commands computed but not yet acting (computation delay d samples)
          rear track       the front track's own part between the axles, d1 on to d2 (rear_tyre_track
                           "front": the rear tyre runs in the front one's track)
          slopes           the shaping stages of the ground entering at the front and of d1 (and d2) (below)
          wheel error (m)  the wheel's correlated error, when identified for the field (below)
          sensor offsets   IMU pitch bias, heave offset and its drift rate; GNSS altitude offset ]

The machine part is the combined hitch + tractor model (:func:`~subsoil.plant.tractor.combined_state_space`)
by an exact zero-order hold at the control period ``dt`` (the twin's own discretisation, at its control
rate). The ground is a delay line in distance: every sample it shifts one cell towards the tine and a
new cell enters at the front. There the field's ISO 8608 profile, ``Gd(n) = Gd(n0) (n / n0)^-w`` with
``w`` 2.4-2.75 on arable fields, is realised by a shaping filter (:func:`ground_shaping`): the ground's
slope is a sum of first-order Gauss-Markov stages, the ground its sum along the pass with a slow leak::

    G_N[k+1] = a G_N[k] + sum_j s_j[k+1],   s_j[k+1] = b_j s_j[k] + e_j,   a = exp(-dx / l_leak)

A stage ``b_j = exp(-2 pi n_j dx)`` adds a Lorentzian of corner ``n_j`` to the slope's spectrum; with
the corners log-spaced over the field's band (one per decade), their sum approximates the slope's power
law ``n^(2 - w)`` to a fraction of a dB, as a sum of log-spaced Lorentzians approximates any ``1/f^alpha``
of ``0 < alpha < 2`` (Keshner, M. S. (1982). 1/f noise. Proc. IEEE 70(3), 212-218; Kasdin, N. J. (1995).
Discrete simulation of colored noise and stochastic processes and 1/f^alpha power law noise generation.
Proc. IEEE 83(5), 802-827). The stages' variances are the non-negative least squares fit of the
sampled model's exact PSD to the field's (relative error, over the band up to the sampling's Nyquist
frequency). The leak's corner is the field's longest wave ``n_min``: the field has no relief beyond
it, so the model's ground reverts to its mean over ``1 / (2 pi n_min)`` (16 m at 100 m) and its variance
is the band's (37 mm sd on field B), as the field's is. ``ground_model = "random_walk"`` is the earlier
model, one white stage (``w = 2``) matched to the field's PSD at ``n_ref = f_match / v`` (the hitch's
band at the pass speed), ``var e = q dx``, ``q = 2 pi^2 Gd(n_ref) n_ref^2``, with a leak of
``ground_leak_length`` (10 km) only to keep the model stable, as the LQR's Riccati equation needs: it
has far more short waves than the fields, too little power in the long ones, and wanders by metres
over a long pass where the field stays within centimetres.

The tyres roll on the same ground further ahead, on tracks about 0.9 m beside the tine's line that
share its long waves, not its short ones, each tyre enveloping its track over its contact patch
``L`` (as the twin's tyres do). With the spectrum model a tyre's input is ``w_i = sum_m k_m G_(c_i + m)
+ d_i``: the line's cells within ``tyre_coherence_reach`` of the axle's cell ``c_i`` weighted by the
zero-phase kernel whose response is the coherent part of the track through the patch, ``c(n) sinc(n
L)`` (:func:`tyre_kernel`; ``c(n)`` the field's tyre coherence, as the twin draws its tracks), plus
the track's own part ``d_i``, shaped like the ground (:func:`track_shaping`) to the rest of the
enveloped track's PSD, ``Gd(n) (sinc^2(n L) - K(n)^2)``; the line reaches that far beyond the front
axle. The field's ruts lie in the tracks only: shot noise of raised-cosine plateaus (Poisson starts of
rate ``lambda``, exponential depths of mean ``mu_h``, lengths ``2 r + Exp(mu_L)``), whose PSD is
``2 lambda E[h^2] E|P(n)|^2`` [3]_; a plateau is a box of length ``L - r`` smoothed by the ramp's
half-sine kernel of unit area, so ``E|P(n)|^2 = K_r(n)^2 (1 - Re[exp(2 pi i n r) / (1 - 2 pi i n mu_L)])
/ (2 pi^2 n^2)`` with ``K_r(n) = cos(pi n r) / (1 - 4 n^2 r^2)`` (:func:`rut_psd`); with
``track_ruts`` it is added, enveloped by the patch, to the own part's target PSD. On field A (a rut
of 2 cm every 20 m, 3 m long) it is 1-3 times the ISO line between 0.1 and 0.5 1/m, the band in which
the frame IMU's innovations were coloured without it. The rear tyre runs in the front one's track
(``rear_tyre_track = "front"``): its own part is the front's a wheelbase later, read through a delay
line of the front's own part ``d1`` (one cell per sample, ``d2`` its far end) with the weights of
:func:`rear_kernel` about the cell a wheelbase back, the zero-phase filter of response ``sinc(n L_r) /
sinc(n L_f)`` (the front's part, enveloped over ``L_f``, seen through the rear's patch ``L_r``); the
chain's prior is that process's stationary covariance along it. With ``"own"`` (the earlier model)
the two own parts are independent. With the random walk a tyre reads the cell under its axle plus
``d_i``, a first-order process of standard deviation ``track_sd`` over ``track_length``. Tying the
tyres to the line keeps the body's pitch and the hitch's command bounded in the model as they are on
a field. A tyre's rate ``w'`` over a sample is its step divided by ``dt``. The vertical soil force
follows the soil along the pass, a first-order Gauss-Markov process in distance that reverts to its
mean over ``soil_force_length`` (``soil_force_walk`` N per sqrt(m) of increments); being in the state,
a change of it is estimated (from the frame's heave and the hitch) and the LQR takes it out as an
integrator would.

The wheel's reading differs from the ground under it by what it bridges, the clods and stubble it
rolls on and its sinkage: an error correlated along the pass. A Kalman filter's innovations are white
exactly when its model has the second-order statistics of what it reads [1]_, so the error's model is
identified where it shows: on the twin, from the wheel's reading against the ground the tine later
meets (:mod:`subsoil.estimation.noise_id`, seed 101). Two forms:

- :class:`~subsoil.estimation.settings.WheelErrorMA` (the shipped tables): the wheel reads the ground
  through the identified weights ``k_m`` of the cells about its point (``wheel_weights``; the
  least-squares weights of the ground in its reading, so the error is uncorrelated with the ground at
  those cells) plus an error whose autocovariance ``r_j`` at lags ``j dx`` is the identified one: a
  moving average ``e[k] = sum_(j=0..q) h_j w[k - j]`` of unit white noise, its taps the minimum-phase
  factor of the spectrum ``S(f) = r_0 + 2 sum_j r_j cos(2 pi f j)`` (a finite autocovariance with
  ``S >= 0`` has a factor of ``q + 1`` taps, Fejer-Riesz [2]_), computed by the real cepstrum
  (:func:`moving_average`) [4]_. The identified sequence is Hann lag-windowed [5]_, which tapers its
  truncation but does not by itself keep its spectrum non-negative, so the spectrum is floored at 1e-9
  of its peak before it is factored (the shipped tables' minima are positive, 1.1e-8 of the peak on A
  and 1.8e-6 on B, so the floor does not touch them); at a spacing other than the identification's the
  sequence is interpolated in distance. The states are the last ``q + 1`` noises, a shift
  register, read with the taps. On field B the error's autocovariance has compact support (a bridged
  clod's bump, ~0.17 m) and its spectrum a deep trough at the sampling's Nyquist frequency, which
  no few first-order lags reproduce: with them the wheel's innovations had lag-1 correlation +0.29.
- :class:`~subsoil.estimation.settings.WheelErrorParams` (the earlier tables ``[wheel_error_lags]``):
  a Gauss-Markov process in distance, ``m`` first-order lags in series, each ``e_j[k+1] = a e_j[k] +
  (1 - a) e_(j-1)[k]`` with ``a = exp(-dx / length)``, the first driven by white noise scaled so the
  last has the identified standard deviation; the wheel reads ``e_m``.

Either way the wheel's reading adds white noise of ``white_sd`` (the LVDT's). Without an identified
error the wheel's noise is white (``wheel_noise``). These states are stable and cost nothing, so the
LQR leaves them alone; they are part of the filter's steady state that the LQG's predicted
statistics use.

Measurements, ``y = C X + offset + noise`` (with ``F(a)`` the frame point ``a`` ahead of the tine,
``z - (l_t - a) theta + k_h x``):

=============  ===================================================  ==========================
sensor         reading                                              noise
=============  ===================================================  ==========================
wheel          depth ``G_Nw - F(a_w) + d_set`` (``+ e_m``; MA:        ``wheel_noise`` (``white_sd``)
               ``sum_m k_m G_(Nw + m)`` ``- F(a_w) + d_set + h @ e``)
ultrasonic     depth ``G_Nu - F(a_u) + d_set``, ``Nu`` moved back by  ``ultrasonic_noise``
               its lag; gated one-sided (sensors/fusion.py)
hitch          position ``x + v_nominal``                            ``hitch_position_noise``
imu            pitch ``theta + b``; heave ``F(0) + h`` (``h' = r``)  machine ``[frame_imu]``
gnss           altitude of the body at the tine ``+ c``              ``gnss_altitude_noise``
=============  ===================================================  ==========================

Without a wheel or an ultrasonic nothing ties the tine to the soil: :class:`~subsoil.errors.ModelError`.

References
----------
.. [1] Kailath, T. (1968). An innovations approach to least-squares estimation, Part I: linear
   filtering in additive white noise. IEEE Transactions on Automatic Control 13(6), 646-655.
.. [2] Sayed, A. H. and Kailath, T. (2001). A survey of spectral factorization methods. Numerical
   Linear Algebra with Applications 8(6-7), 467-496.
.. [3] Rice, S. O. (1944). Mathematical analysis of random noise. Bell System Technical Journal
   23(3), 282-332.
.. [4] Oppenheim, A. V. and Schafer, R. W. (2010). Discrete-Time Signal Processing, 3rd ed.
   Pearson, Upper Saddle River (the real cepstrum and minimum-phase sequences).
.. [5] Blackman, R. B. and Tukey, J. W. (1958). The Measurement of Power Spectra. Dover, New York.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field

import control
import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from scipy.integrate import trapezoid
from scipy.optimize import nnls

from ..errors import ModelError
from ..machine import Machine
from ..plant.field import FieldParams, RutParams, SurfaceParams
from ..plant.terrain import iso8608_psd
from ..plant.tractor import COMBINED_INPUTS, combined_state_space
from .settings import DEPTH_SENSORS, SENSOR_NAMES, EstimationParams, WheelErrorMA, WheelErrorParams

__all__ = ["SENSOR_NAMES", "DEPTH_SENSORS", "Row", "TineModel", "GroundShaping", "tine_model", "ground_shaping", "track_shaping",
           "tyre_kernel",
           "gauss_markov", "moving_average", "wheel_error_process", "wheel_weights", "rut_psd"]
_DYN = COMBINED_INPUTS[:6]  # w1, dw1, w2, dw2, f_s, v
_FIT_POINTS = 200  # log-spaced frequencies of the ground spectrum's fit: many per stage, a numerical choice
_OWN_FLOOR = 0.05  # least share of the enveloped track's PSD left to a tyre's own part (kernel truncation)
_SPECTRUM_FLOOR = 1e-9  # least share of its peak an identified error spectrum keeps (so its log exists)
_ENVELOPE_EDGE = 0.75  # n L where a contact patch's moving average keeps sinc^2 = 0.09 of the power: fit below


@dataclass(frozen=True)
class Row:
    """One scalar measurement: ``value = c @ X + offset``, noise variance ``r``; ``gate`` (low, high)
    in innovation standard deviations, or None."""

    name: str
    c: np.ndarray
    offset: float
    r: float
    gate: tuple[float, float] | None = None


@dataclass(frozen=True)
class TineModel:
    """The discrete model (module docstring). ``B`` is the command's column (V about ``v_nominal``),
    ``Gw`` maps the process noises (covariance ``W``) onto the states."""

    A: np.ndarray
    B: np.ndarray
    Gw: np.ndarray
    W: np.ndarray
    P0: np.ndarray
    rows: dict[str, tuple[Row, ...]]
    depth_row: np.ndarray          # tine depth = depth_row @ X + setpoint
    tool_row: np.ndarray           # tine height (deviation) = tool_row @ X
    dynamic: np.ndarray            # indices of the states the LQR works on (sensor offsets excluded)
    ground: slice                  # the ground cells G_0 .. G_N
    dx: float                      # m between ground cells
    dt: float                      # s, control period
    speed: float
    setpoint: float
    v_nominal: float
    hitch_bounds: tuple[np.ndarray, np.ndarray]  # (lower, upper) of states 0, 1 (end stops, flow limit)
    sensors: tuple[str, ...]
    labels: tuple[str, ...] = dc_field(default=())

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def process_covariance(self) -> np.ndarray:
        return self.Gw @ self.W @ self.Gw.T

    def to_json(self) -> dict:
        """Plain numbers for a controller JSON (the run-time controller rebuilds the model from them)."""
        return {
            "A": self.A.tolist(), "B": self.B.tolist(), "Gw": self.Gw.tolist(), "W": np.diag(self.W).tolist(),
            "P0": self.P0.tolist(),
            "rows": [{"sensor": s, "name": r.name, "c": r.c.tolist(), "offset": r.offset, "r": r.r,
                      "gate": None if r.gate is None else list(r.gate)} for s, rs in self.rows.items() for r in rs],
            "depth_row": self.depth_row.tolist(), "tool_row": self.tool_row.tolist(),
            "dynamic": self.dynamic.tolist(), "ground": [self.ground.start, self.ground.stop],
            "dx_m": self.dx, "dt_s": self.dt, "speed_m_s": self.speed, "setpoint_m": self.setpoint,
            "v_nominal": self.v_nominal, "hitch_bounds": [b.tolist() for b in self.hitch_bounds],
            "sensors": list(self.sensors), "labels": list(self.labels),
        }

    @classmethod
    def from_json(cls, obj: dict) -> "TineModel":
        rows: dict[str, list[Row]] = {}
        for r in obj["rows"]:
            rows.setdefault(r["sensor"], []).append(Row(r["name"], np.asarray(r["c"], float), float(r["offset"]),
                                                        float(r["r"]), None if r["gate"] is None else tuple(r["gate"])))
        return cls(A=np.asarray(obj["A"], float), B=np.asarray(obj["B"], float), Gw=np.asarray(obj["Gw"], float),
                   W=np.diag(np.asarray(obj["W"], float)), P0=_covariance(obj["P0"]),
                   rows={k: tuple(v) for k, v in rows.items()}, depth_row=np.asarray(obj["depth_row"], float),
                   tool_row=np.asarray(obj["tool_row"], float), dynamic=np.asarray(obj["dynamic"], int),
                   ground=slice(*obj["ground"]), dx=float(obj["dx_m"]), dt=float(obj["dt_s"]),
                   speed=float(obj["speed_m_s"]), setpoint=float(obj["setpoint_m"]), v_nominal=float(obj["v_nominal"]),
                   hitch_bounds=tuple(np.asarray(b, float) for b in obj["hitch_bounds"]),
                   sensors=tuple(obj["sensors"]), labels=tuple(obj["labels"]))


def _covariance(values) -> np.ndarray:
    """A covariance from a controller JSON: a full matrix, or its diagonal (files written before the
    wheel's error state, whose prior is not diagonal)."""
    c = np.asarray(values, float)
    return np.diag(c) if c.ndim == 1 else c


@dataclass(frozen=True)
class GroundShaping:
    """The ground model per cell ``dx`` (module docstring): the front cell ``G_N[k+1] = leak G_N[k] +
    sum_j s_j[k+1]``, each slope stage ``s_j[k+1] = pole_j s_j[k] + e_j``, ``var e_j = step_var_j``
    (the random walk: one stage of pole 0). ``misfit_db``: rms of ``10 log10`` model / field PSD over the
    fitted band (0 for the random walk, matched at one frequency); ``variance``: the field's over the
    band (m^2; 0 for the random walk)."""

    leak: float
    poles: np.ndarray
    step_var: np.ndarray
    band: tuple[float, float]
    misfit_db: float
    variance: float = 0.0

    def psd(self, n, dx_m: float) -> np.ndarray:
        """The model's one-sided displacement PSD (m^3) at spatial frequencies ``n`` (1/m), exact for
        the sampled process: ``2 dx sum_j var_j / |(1 - leak z)(1 - pole_j z)|^2``, ``z = exp(-2 pi i n dx)``."""
        return _stage_psd(np.asarray(n, float), dx_m, self.leak, self.poles) @ self.step_var

    def autocovariance(self, cells: int) -> np.ndarray:
        """Covariance of ``G_(i + m)`` and ``G_i`` for ``m = 0 .. cells`` (m^2) in the stationary
        process: ``(F^m S)_00`` (:meth:`increment_variance`)."""
        F, S = self._recursion()
        out, col = np.empty(int(cells) + 1), S[:, 0].copy()
        for m in range(out.size):
            out[m], col = col[0], F @ col
        return out

    def _recursion(self) -> tuple[np.ndarray, np.ndarray]:
        """``(F, S)``: the recursion of ``(G, s_1 .. s_K)`` per cell and its stationary covariance."""
        k = self.poles.size
        F = np.zeros((k + 1, k + 1))
        F[0, 0], F[0, 1:], F[1:, 1:] = self.leak, self.poles, np.diag(self.poles)
        U = np.vstack([np.ones(k), np.eye(k)])  # e_j enters s_j and, through it, G the same sample
        return F, solve_discrete_lyapunov(F, U @ np.diag(self.step_var) @ U.T)

    def increment_variance(self, cells: np.ndarray) -> np.ndarray:
        """Variance of ``G_(i + m) - G_i`` over ``m`` cells (m^2) in the stationary process: ``2 (S_00 -
        (F^m S)_00)`` with ``F`` the recursion of ``(G, s_1 .. s_K)`` and ``S`` its covariance."""
        F, S = self._recursion()
        m = np.asarray(cells, int)
        out, col, lag = np.empty(m.size), S[:, 0].copy(), 0
        for i in np.argsort(m):
            while lag < m[i]:
                col, lag = F @ col, lag + 1
            out[i] = 2.0 * (S[0, 0] - col[0])
        return out


def _stage_psd(n: np.ndarray, dx_m: float, leak: float, poles: np.ndarray) -> np.ndarray:
    z = np.exp(-2j * math.pi * n * dx_m)[:, None]
    return 2.0 * dx_m / (np.abs(1.0 - leak * z) ** 2 * np.abs(1.0 - poles[None, :] * z) ** 2)


def ground_shaping(surface: SurfaceParams, speed_m_s: float, dx_m: float, params: EstimationParams) -> GroundShaping:
    """The ground model for a field's ``surface`` sampled every ``dx_m`` (module docstring).

    ``spectrum``: ``ground_stages`` first-order stages of the slope, their corners ``1 / (2 pi l_j)``
    log-spaced over the field's band ``[n_min, min(n_max, 1 / (2 dx))]``, their variances the
    non-negative least squares fit of the model's exact sampled PSD to the field's ISO 8608 ``Gd(n)``
    in relative error, on a log-spaced grid of that band. ``random_walk``: one white stage, matched at
    ``ground_match_frequency / speed``."""
    if params.ground_model == "random_walk":
        leak = math.exp(-dx_m / params.ground_leak_length)
        n_ref = params.ground_match_frequency / speed_m_s
        q = 2.0 * math.pi**2 * float(iso8608_psd(n_ref, surface)) * n_ref**2
        return GroundShaping(leak, np.zeros(1), np.array([q * dx_m]), (n_ref, n_ref), 0.0)
    return _fit_stages(lambda n: iso8608_psd(n, surface), surface.n_min, min(surface.n_max, 0.5 / dx_m),
                       dx_m, _band_leak(surface, dx_m), params.ground_stages, surface)


def tyre_kernel(surface: SurfaceParams, contact_length_m: float, dx_m: float, params: EstimationParams) -> np.ndarray:
    """Weights ``k_m``, ``m = -M .. M`` (``M dx`` the preset's ``tyre_coherence_reach``), of the ground
    line's cells in a tyre's input, ``w = sum_m k_m G_(c + m) + d`` (module docstring): the zero-phase
    filter whose response is the coherent part of the track seen through the contact patch,
    ``c(n) sinc(n L)``, by frequency sampling over ``0 .. 1 / (2 dx)``, truncated to the reach: the
    response stays within 0.07 of it above ``n`` 0.1 1/m and falls short of ``c(0)`` in
    the longest waves (the slow tail of ``c``'s Cauchy kernel), which the tyre's own part then carries.
    The random walk model: the point under the axle."""
    if params.ground_model == "random_walk":
        return np.ones(1)
    reach = int(round(params.tyre_coherence_reach / dx_m))
    n = np.linspace(0.0, 0.5 / dx_m, _FIT_POINTS * 8)
    m = np.arange(-reach, reach + 1)
    return trapezoid(_coherent_response(n, surface, contact_length_m)[None, :]
                     * np.cos(2.0 * math.pi * np.outer(m, n) * dx_m), n, axis=1) * 2.0 * dx_m


def _coherent_response(n, surface: SurfaceParams, contact_length_m: float):
    return surface.tyre_coherence * np.exp(-n / surface.tyre_coherence_cutoff) * np.sinc(n * contact_length_m)


def rut_psd(ruts: RutParams | None, n) -> np.ndarray:
    """One-sided PSD (m^3) of a track's ruts at spatial frequencies ``n`` (1/m), as the twin draws
    them: Poisson starts at ``density``, exponential depths of mean ``depth_mean``, raised-cosine
    plateaus of ``2 ramp + Exp(length_mean)``, overlaps neglected (shot noise, module docstring)."""
    n = np.asarray(n, float)
    if ruts is None or ruts.density == 0.0 or ruts.depth_mean == 0.0:
        return np.zeros_like(n)
    r, mu = ruts.edge_length, ruts.length_mean
    w = 2.0 * math.pi * n
    # a plateau is a box of length L - r smoothed by the ramp's half-sine kernel of unit area
    u = 2.0 * n * r
    near = np.abs(1.0 - u) < 1e-6  # the kernel's transform is pi / 4 there (a removable singularity)
    ramp = np.where(near, math.pi / 4.0, np.cos(0.5 * math.pi * u) / np.where(near, 1.0, 1.0 - u**2))
    box = 0.5 * (1.0 - np.real(np.exp(1j * w * r) / (1.0 - 1j * w * mu))) / (math.pi * n) ** 2
    return 2.0 * ruts.density * 2.0 * ruts.depth_mean**2 * ramp**2 * box


def rear_kernel(contact_lengths_m: tuple[float, float], dx_m: float) -> np.ndarray:
    """Weights ``k_m``, ``m = -M .. M`` (``M dx`` the rear contact patch's length), by which the rear
    tyre reads the front one's own track part ``M`` cells either side of a wheelbase back: the
    zero-phase filter of response ``sinc(n L_r) / sinc(n L_f)`` up to the rear patch's first null
    ``n = 1 / L_r`` and zero above (the front's part, enveloped over ``L_f``, seen through the rear's
    ``L_r``), by frequency sampling as :func:`tyre_kernel`."""
    front, back = contact_lengths_m
    if not front < back:  # sinc(n L_f) reaches its null inside the band: the division has no meaning
        raise ModelError(f"the rear tyre in the front one's track needs the rear contact patch longer than the "
                         f"front's (front {front:g} m, rear {back:g} m); set rear_tyre_track = \"own\" for this machine")
    reach = max(1, int(round(back / dx_m)))
    n = np.linspace(0.0, 0.5 / dx_m, _FIT_POINTS * 8)
    inside = n * back < 1.0
    response = np.where(inside, np.sinc(n * back) / np.where(inside, np.sinc(n * front), 1.0), 0.0)
    m = np.arange(-reach, reach + 1)
    return trapezoid(response[None, :] * np.cos(2.0 * math.pi * np.outer(m, n) * dx_m), n, axis=1) * 2.0 * dx_m


def track_shaping(surface: SurfaceParams, contact_length_m: float, dx_m: float,
                  params: EstimationParams, ruts: RutParams | None = None) -> GroundShaping:
    """The part of a tyre's enveloped track the tine's line does not share, per cell ``dx_m`` (module
    docstring). ``spectrum``: the same stages fitted to ``Gd(n) (sinc^2(n L) - K(n)^2)``, ``K`` the
    response of :func:`tyre_kernel` (so the tyre's input has the enveloped track's PSD), over the
    field's band up to where the patch keeps a tenth of the power; ``random_walk``: the first-order
    process of ``track_sd`` over ``track_length``."""
    if params.ground_model == "random_walk":
        a = math.exp(-dx_m / params.track_length)
        return GroundShaping(a, np.zeros(1), np.array([params.track_sd**2 * (1 - a**2)]), (0.0, 0.0), 0.0)
    kernel = tyre_kernel(surface, contact_length_m, dx_m, params)
    m = np.arange(kernel.size) - kernel.size // 2

    def target(n):
        response = np.cos(2.0 * math.pi * np.outer(n, m) * dx_m) @ kernel
        enveloped = np.sinc(n * contact_length_m) ** 2
        # the kernel's truncation may pass a little more than the coherent part: keep a floor of it
        own = iso8608_psd(n, surface) * np.maximum(enveloped - response**2, _OWN_FLOOR * enveloped)
        return own + rut_psd(ruts, n) * enveloped

    hi = min(surface.n_max, 0.5 / dx_m, _ENVELOPE_EDGE / contact_length_m)
    return _fit_stages(target, surface.n_min, hi, dx_m, _band_leak(surface, dx_m), params.ground_stages, surface)


def _band_leak(surface: SurfaceParams, dx_m: float) -> float:
    """The spectrum model's leak: a corner at the field's longest wave ``n_min``, below which the
    field has no relief (its PSD flattens there, and the ground's variance is the band's)."""
    return math.exp(-2.0 * math.pi * surface.n_min * dx_m)


def _fit_stages(target, lo: float, hi: float, dx_m: float, leak: float, stages: int, surface) -> GroundShaping:
    if not lo < hi:
        raise ModelError(f"the field's band {surface.n_min:g}-{surface.n_max:g} 1/m lies above the model's "
                         f"Nyquist frequency {0.5 / dx_m:g} 1/m")
    corners = np.geomspace(lo, hi, int(stages))
    poles = np.exp(-2.0 * math.pi * corners * dx_m)
    n = np.geomspace(lo, hi, _FIT_POINTS)
    psd = target(n)
    basis = _stage_psd(n, dx_m, leak, poles) / psd[:, None]
    var, _ = nnls(basis, np.ones(n.size))
    if not np.any(var > 0):
        raise ModelError("no ground model fits the field's spectrum")
    misfit = float(np.sqrt(np.mean((10.0 * np.log10(np.maximum(basis @ var, 1e-30))) ** 2)))
    keep = var > 0  # a stage the fit leaves at zero carries nothing: no state for it
    return GroundShaping(leak, poles[keep], var[keep], (lo, hi), misfit, float(trapezoid(psd, n)))


def gauss_markov(error: WheelErrorParams, dx_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(F, g, S)`` of the wheel's correlated error sampled every ``dx_m`` (module docstring):
    ``e[k+1] = F e[k] + g w``, ``w`` unit white noise, reading the last state; ``S`` its stationary
    covariance (the last state's variance ``error.sd^2``)."""
    m = int(error.order)
    a = math.exp(-dx_m / error.length)
    F = a * np.eye(m) + (1.0 - a) * np.eye(m, k=-1)
    g = np.zeros(m)
    g[0] = 1.0
    S = solve_discrete_lyapunov(F, np.outer(g, g))
    scale = error.sd / math.sqrt(S[-1, -1])
    return F, scale * g, scale**2 * S


def moving_average(error: WheelErrorMA, dx_m: float) -> np.ndarray:
    """Taps ``h_0 .. h_q`` of the wheel's error as a moving average of unit white noise sampled every
    ``dx_m``, ``e[k] = sum_j h_j w[k - j]``, whose autocovariance at lags ``j dx_m`` is the identified
    one (module docstring): the identified autocovariance interpolated in distance to this spacing
    (zero beyond its last lag), its spectrum (floored where the interpolation made it negative) and
    the minimum-phase factor of that spectrum by the real cepstrum, truncated to ``q + 1`` taps."""
    acov = np.asarray(error.autocovariance, float)
    span = error.lag_spacing * (acov.size - 1)
    q = max(1, int(math.floor(span / dx_m + 1e-9)))
    r = np.interp(dx_m * np.arange(q + 1), error.lag_spacing * np.arange(acov.size), acov, right=0.0)
    size = 1 << max(12, int(math.ceil(math.log2(64 * (q + 1)))))
    two_sided = np.zeros(size)
    two_sided[:q + 1], two_sided[size - q:] = r, r[1:][::-1]
    spectrum = np.fft.fft(two_sided).real
    spectrum = np.maximum(spectrum, _SPECTRUM_FLOOR * spectrum.max())
    cep = np.fft.ifft(np.log(spectrum)).real
    fold = np.zeros(size)  # the causal part of the cepstrum: log of the minimum-phase factor
    fold[0], fold[1:size // 2], fold[size // 2] = 0.5 * cep[0], cep[1:size // 2], 0.5 * cep[size // 2]
    return np.fft.ifft(np.exp(np.fft.fft(fold))).real[:q + 1]


def wheel_weights(error: WheelErrorMA, dx_m: float) -> dict[int, float]:
    """Cell offset -> weight of the ground in the wheel's reading at spacing ``dx_m``: each identified
    weight, a mass at its distance from the wheel's point, shared between the two cells either side of
    that distance in proportion to its nearness (so the weights' sum and centroid are kept at any
    spacing, and they move continuously with it)."""
    k = np.asarray(error.ground_weights, float)
    reach = k.size // 2
    if abs(dx_m - error.lag_spacing) <= 1e-9 * error.lag_spacing:
        return {m - reach: float(w) for m, w in enumerate(k)}
    where = error.lag_spacing * np.arange(-reach, reach + 1) / dx_m  # in cells of dx_m
    low = np.floor(where).astype(int)
    near = where - low
    out: dict[int, float] = {}
    for m, f, w in zip(low, near, k):
        out[int(m)] = out.get(int(m), 0.0) + float(w) * (1.0 - f)
        out[int(m) + 1] = out.get(int(m) + 1, 0.0) + float(w) * f
    return {m: v for m, v in sorted(out.items()) if v != 0.0}


def wheel_error_process(error: WheelErrorParams | WheelErrorMA, dx_m: float):
    """``(F, g, h, S)``: the wheel's correlated error as states ``e[k+1] = F e[k] + g w``, ``w`` unit
    white noise, read as ``h @ e``; ``S`` their stationary covariance (module docstring)."""
    if isinstance(error, WheelErrorMA):
        h = moving_average(error, dx_m)
        m = h.size  # the last m noises, newest first
        g = np.zeros(m)
        g[0] = 1.0
        return np.eye(m, k=-1), g, h, np.eye(m)
    F, g, S = gauss_markov(error, dx_m)
    h = np.zeros(g.size)
    h[-1] = 1.0
    return F, g, h, S


def tine_model(machine: Machine, field: FieldParams, *, speed_m_s: float, fs: float, setpoint_m: float,
               params: EstimationParams, sensors=("wheel",), computation_delay: int = 0,
               preview_m: float | None = None) -> TineModel:
    """The estimator's model for ``sensors`` (a subset of :data:`SENSOR_NAMES`) at ``speed_m_s`` and
    control rate ``fs``; ``preview_m`` extends the ground line that far ahead (default: to the farthest
    depth sensor)."""
    sensors = tuple(dict.fromkeys(sensors))
    unknown = [s for s in sensors if s not in SENSOR_NAMES]
    if unknown:
        raise ModelError(f"unknown estimator input {unknown[0]!r} (choose from {', '.join(SENSOR_NAMES)})")
    if not any(s in DEPTH_SENSORS for s in sensors) and preview_m is None:
        raise ModelError("the tine's depth is not observable without a depth sensor: give the wheel or the ultrasonic")
    if not (math.isfinite(speed_m_s) and speed_m_s > 0):
        raise ModelError(f"speed must be > 0 m/s, got {speed_m_s!r}")
    dt = 1.0 / fs
    dx = speed_m_s * dt
    hp, tp = machine.hitch, machine.tractor
    lag_cells = int(round(machine.ultrasonic.lag / dt))
    cell = {"wheel": int(round(machine.sensor_ahead_of_tine("wheel") / dx)),
            "ultrasonic": max(1, int(round(machine.sensor_ahead_of_tine("ultrasonic") / dx)) - lag_cells)}
    axle = (int(round((tp.tine_behind_rear_axle + tp.wheelbase) / dx)), int(round(tp.tine_behind_rear_axle / dx)))
    spectral = params.ground_model == "spectrum"
    contact = (machine.tyres.contact_length_front, machine.tyres.contact_length_rear)
    # a tyre's input: the line's ground near its axle, weighted by the tracks' coherence and the contact
    # patch (the random walk: the cell under the axle), plus the track's own part d_i
    kernels = [tyre_kernel(field.surface, c, dx, params) for c in contact]
    n_ground = max([cell[s] for s in sensors if s in cell] + [axle[0] + kernels[0].size // 2])
    if preview_m is not None:
        n_ground = max(n_ground, int(math.ceil(preview_m / dx)))
    d = int(computation_delay)
    labels = ["x", "xdot", "z", "theta", "dz", "dtheta", "d1", "d2", "f_s"] + [f"G{i}" for i in range(n_ground + 1)]
    labels += [f"u_pending{i}" for i in range(d)]
    i_f, i_g0 = 8, 9
    i_u = i_g0 + n_ground + 1
    # the rear tyre in the front one's track: its own part is the front's, a wheelbase later (a delay line)
    in_track = params.rear_tyre_track == "front"
    # the rear tyre reads the front's own part through the difference of their contact patches, over
    # the chain's cells about a wheelbase back (rear_kernel); the chain reaches the kernel's far end
    rear = rear_kernel(contact, dx) if in_track else np.zeros(0)
    n_wb = int(round(tp.wheelbase / dx)) + rear.size // 2 if in_track else 0
    # the shaped processes: the ground entering at the front cell, the tyres' track differences
    shapes = [("ground", i_g0 + n_ground, ground_shaping(field.surface, speed_m_s, dx, params))]
    shapes += [(f"track{j + 1}", 6 + j, track_shaping(field.surface, contact[j], dx, params,
                                                                    field.ruts if params.track_ruts else None))
               for j in range(1 if in_track else 2)]
    i_tr = i_u + d
    labels += [f"rear_track{i + 1}" for i in range(n_wb - 1)]
    i_s = i_tr + max(n_wb - 1, 0)
    slope_at, noise_at, n_slopes, n_noise = [], [], 0, 0
    for name, _, shape in shapes:
        slope_at.append(i_s + n_slopes)
        noise_at.append(n_noise)
        k = int(np.sum(shape.poles > 0))  # a white stage (the random walk) needs no state
        labels += [f"{name}_slope{j}" for j in range(k)]
        n_slopes, n_noise = n_slopes + k, n_noise + shape.poles.size
    wheel_error = params.wheel_error if "wheel" in sensors else None
    if wheel_error is not None:
        F_we, g_we, h_we, S_we = wheel_error_process(wheel_error, dx)
    n_we = 0 if wheel_error is None else g_we.size
    i_we = i_s + n_slopes
    labels += [f"wheel_error{j}" for j in range(n_we)]
    offsets = []
    if "imu" in sensors:
        offsets += ["pitch_bias", "heave_offset", "heave_drift"]
    if "gnss" in sensors:
        offsets += ["gnss_offset"]
    labels += offsets
    n = len(labels)
    idx = {name: i for i, name in enumerate(labels)}

    ss = combined_state_space(machine.hitch_model(), machine.tractor_model())
    dyn = control.c2d(ss[:, [COMBINED_INPUTS.index(k) for k in _DYN]], dt, method="zoh")
    phi, gam = np.asarray(dyn.A), np.asarray(dyn.B)
    a = math.exp(-dx / params.soil_force_length)  # the soil force reverts to its mean over this length

    A = np.zeros((n, n))
    B = np.zeros(n)
    i_nf = n_noise  # noises: the shaped processes' stages, the soil force, the wheel's error
    Gw = np.zeros((n, n_noise + 1 + (1 if n_we else 0)))
    A[:6, :6] = phi
    for i in range(n_ground):  # the delay line moves one cell towards the tine per sample
        A[i_g0 + i, i_g0 + i + 1] = 1.0
    stage_var = []
    for (_, out, shape), i_sl, i_n in zip(shapes, slope_at, noise_at):
        # out[k+1] = leak out[k] + sum_j s_j[k+1],  s_j[k+1] = b_j s_j[k] + e_j (a white stage: s_j = e_j)
        A[out, out] = shape.leak
        k = 0
        for j, b in enumerate(shape.poles):
            Gw[out, i_n + j] = 1.0
            if b > 0:
                A[i_sl + k, i_sl + k] = b
                A[out, i_sl + k] = b
                Gw[i_sl + k, i_n + j] = 1.0
                k += 1
        stage_var += list(shape.step_var)
    if in_track:  # d1 -> rear_track1 -> ... -> d2, one cell per sample
        chain = [6] + list(range(i_tr, i_tr + n_wb - 1)) + [7]
        for src, dst in zip(chain[:-1], chain[1:]):
            A[dst, src] = 1.0
    W = np.diag(stage_var + [params.soil_force_walk**2 * dx] + ([1.0] if n_we else []))
    for j, (w, dw) in enumerate(((0, 1), (2, 3))):
        # w_j = the ground's mean over the contact patch + d_j, held over the sample at its start; w' the
        # sample's mean rate (w[k+1] - w[k]) / dt
        reach = kernels[j].size // 2
        rows = [(i_g0 + axle[j] + m, kernels[j][m + reach]) for m in range(-reach, reach + 1)]
        if in_track and j == 1:
            back = int(round(tp.wheelbase / dx))
            rows += [(chain[back + m], rear[m + rear.size // 2]) for m in range(-(rear.size // 2), rear.size // 2 + 1)]
        else:
            rows += [(6 + j, 1.0)]
        for r, weight in rows:
            A[:6, r] += weight * gam[:, w]
            A[:6] += weight * np.outer(gam[:, dw], A[r] - np.eye(n)[r]) / dt
            Gw[:6] += weight * np.outer(gam[:, dw], Gw[r]) / dt
    A[:6, i_f] = gam[:, 4]
    A[i_f, i_f] = a
    Gw[i_f, i_nf] = 1.0
    if d:
        A[:6, i_u] = gam[:, 5]
        for i in range(d - 1):
            A[i_u + i, i_u + i + 1] = 1.0
        B[i_u + d - 1] = 1.0
    else:
        B[:6] = gam[:, 5]
    if n_we:
        A[i_we:i_we + n_we, i_we:i_we + n_we] = F_we
        Gw[i_we:i_we + n_we, -1] = g_we
    if "imu" in sensors:
        A[idx["pitch_bias"], idx["pitch_bias"]] = 1.0
        A[idx["heave_offset"], idx["heave_offset"]] = 1.0
        A[idx["heave_offset"], idx["heave_drift"]] = dt
        A[idx["heave_drift"], idx["heave_drift"]] = 1.0
    if "gnss" in sensors:
        A[idx["gnss_offset"], idx["gnss_offset"]] = 1.0

    # rows of the machine's outputs
    kh = hp.height_per_volt

    def frame(a_m: float) -> np.ndarray:
        c = np.zeros(n)
        c[:6] = [kh, 0.0, 1.0, -(tp.l_tine - a_m), 0.0, 0.0]
        return c

    tool = frame(0.0)
    depth_row = -tool
    depth_row[i_g0] = 1.0
    gate = (machine.sinkage_fusion.gate, machine.sinkage_fusion.gate_echo)
    rows: dict[str, tuple[Row, ...]] = {}
    for s in sensors:
        if s in cell:
            c = -frame(machine.sensor_ahead_of_tine(s))
            c[i_g0 + cell[s]] = 1.0
            if s == "wheel" and n_we:
                c[i_we:i_we + n_we] = h_we
                if isinstance(wheel_error, WheelErrorMA):
                    c[i_g0 + cell[s]] = 0.0
                    for m, k in wheel_weights(wheel_error, dx).items():
                        c[i_g0 + cell[s] + m] += k
                sd = wheel_error.white_sd
            else:
                sd = params.wheel_noise if s == "wheel" else params.ultrasonic_noise
            rows[s] = (Row(s, c, setpoint_m, sd**2, None if s == "wheel" else gate),)
        elif s == "hitch":
            c = np.zeros(n)
            c[0] = 1.0
            rows[s] = (Row("hitch_position", c, hp.v_nominal, params.hitch_position_noise**2),)
        elif s == "imu":
            cp = frame(1.0) - frame(0.0)
            cp[idx["pitch_bias"]] = 1.0
            ch = tool.copy()
            ch[idx["heave_offset"]] = 1.0
            imu = machine.frame_imu
            rows[s] = (Row("pitch", cp, 0.0, imu.pitch_noise**2), Row("heave", ch, 0.0, imu.heave_noise**2))
        elif s == "gnss":
            c = tool.copy()
            c[0] = 0.0  # the antenna rides the tractor: the hitch's stroke is not in its altitude
            c[idx["gnss_offset"]] = 1.0
            rows[s] = (Row("altitude", c, 0.0, params.gnss_altitude_noise**2),)

    # prior: machine at rest (hitch about nominal), ground cells about the set depth, growing ahead
    p0 = np.zeros(n)
    p0[0] = params.initial_hitch_sd**2
    for j in range(2):
        shape = shapes[1 + (0 if in_track else j)][2]
        p0[6 + j] = shape.variance if spectral else params.track_sd**2
    p0[i_f] = params.initial_force_sd**2
    p0[i_g0 + 1:i_g0 + n_ground + 1] = params.initial_depth_sd**2 + shapes[0][2].increment_variance(np.arange(1, n_ground + 1))
    for (_, _, shape), i_sl in zip(shapes, slope_at):
        slope = shape.poles > 0
        p0[i_sl:i_sl + int(slope.sum())] = shape.step_var[slope] / (1.0 - shape.poles[slope] ** 2)
    if "imu" in sensors:
        imu = machine.frame_imu
        # the bias takes the start's static pitch too: it is set from the first reading (TineEstimator)
        p0[idx["pitch_bias"]] = imu.pitch_bias_sd**2 + imu.pitch_noise**2
        p0[idx["heave_offset"]] = imu.heave_noise**2
        p0[idx["heave_drift"]] = imu.heave_drift_sd**2
    if "gnss" in sensors:
        p0[idx["gnss_offset"]] = params.gnss_altitude_noise**2
    P0 = np.diag(p0)
    if in_track:
        # the chain holds one track's own part over a wheelbase and more: its prior is that process's
        # stationary covariance along it (d1 and d2 its ends), not independent cells
        acov = shapes[1][2].autocovariance(n_wb) if spectral else params.track_sd**2 * np.exp(
            -dx * np.arange(n_wb + 1) / params.track_length)
        P0[np.ix_(chain, chain)] = acov[np.abs(np.subtract.outer(np.arange(n_wb + 1), np.arange(n_wb + 1)))]
    if n_we:
        P0[i_we:i_we + n_we, i_we:i_we + n_we] = S_we
    dynamic = np.arange(i_we + n_we)  # all but the sensor offsets (random walks the LQR cannot hold)
    return TineModel(A=A, B=B, Gw=Gw, W=W, P0=P0, rows=rows, depth_row=depth_row, tool_row=tool,
                     dynamic=dynamic, ground=slice(i_g0, i_g0 + n_ground + 1), dx=dx, dt=dt, speed=float(speed_m_s),
                     setpoint=float(setpoint_m), v_nominal=hp.v_nominal,
                     hitch_bounds=machine.hitch_model().limits(hp.v_nominal), sensors=sensors, labels=tuple(labels))
