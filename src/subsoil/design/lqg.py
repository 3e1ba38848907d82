"""LQG depth control with preview: a discrete LQR on the estimator's model, and its predicted statistics.

The model (:mod:`subsoil.estimation.model`) holds the hitch, the tractor body, the tyre inputs and the
ground the tine will meet, cell by cell from the tine to the farthest depth sensor. The cost is the
tine's true depth error and the valve's activity, measured as the tool speed the hitch makes (its oil
flow; the flow limit caps it)::

    J = sum_k e_k^2 + rho s_k^2 + w_i q_k^2 + eps u_k^2,   e = G_0 - y_tool (depth - set depth),
        s = k_h x',  u = v - v_nominal,  q_{k+1} = q_k + dt e_k

The integral ``q`` of the depth error (LQI) holds the depth where the model is wrong at low frequency
(the hitch's gain, the soil's force, the start's equilibrium); at run time it integrates the estimated
depth error and stops while the command is saturated (anti-windup).

Weighting the speed rather than the command leaves slow ground free to follow: a cost on the command
itself (eps) trades a standing offset ``e = k_h u`` against ``eps u^2`` and tracks only
``k_h^2 / (k_h^2 + eps)`` of it, so eps is kept far below ``k_h^2`` (it only makes the problem regular).
The discrete algebraic Riccati equation of the model's dynamic part (the sensor offsets neither
move nor cost anything) gives ``u = -K X`` (scipy's ``solve_discrete_are``; ``control.dlqr`` gives the
same). The ground ahead is part of ``X``, so the gain on it is the optimal preview feed-forward for the
model's ground; the uncontrollable states (ground, tyres) are stable, as the equation needs.

Predicted statistics (:func:`lqg_statistics`): with the steady-state Kalman gain ``L`` and the filter's
error ``e~ = X - X^`` and ``u = -K X^ - k_q q`` the loop is::

    [X; q; e~]+ = [[A - BK, -B k_q, BK], [dt c, 1, -dt c], [0, 0, (I - LC) A]] [X; q; e~]
                  + [[G, 0], [0, 0], [(I - LC) G, -L]] [w; v]

whose stationary covariance (a discrete Lyapunov equation) gives the variance of the true depth and
the mean square command. With perfect knowledge of the state and the ground a long way ahead
(``e~ = 0``, the ground line ``preview_horizon`` long) the same gives the non-causal limit of preview.

The speed weight is the preset's, or found so the predicted mean square tool speed meets a target
valve activity (Brent's method in log rho). A weight that is not positive and finite is a :class:`SpecError`;
a gain that does not stabilise the model (a Riccati solution lost to round-off) is a :class:`ModelError`.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.linalg import LinAlgError, solve_discrete_are, solve_discrete_lyapunov
from scipy.optimize import brentq

from ..errors import ModelError, SpecError
from ..estimation.model import TineModel, tine_model
from ..estimation.settings import EstimationParams, LqgParams, load_estimation, load_lqg_params
from ..machine import Machine
from ..plant.field import FieldParams

__all__ = ["lqr_gain", "lqg_gain", "doubling_dare", "lqg_statistics", "full_information_statistics", "design_lqg", "weight_for_activity"]


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
    """Discrete LQR gain ``K`` (1, n) of ``x+ = A x + B u``, cost ``sum x'Qx + R u^2``; ``A - BK`` stable."""
    if not (isinstance(R, (int, float)) and math.isfinite(R) and R > 0):
        raise SpecError(f"the input weight must be a positive number, got {R!r}")
    B = np.asarray(B, float).reshape(-1, 1)
    # a weight far out of scale makes the solver's arithmetic overflow: its warnings are the error's cause
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            X = solve_discrete_are(A, B, Q, np.array([[R]]))
        except (LinAlgError, ValueError) as exc:
            raise ModelError(f"no LQR gain for input weight {R:g}: {exc}") from None
        K = np.linalg.solve(B.T @ X @ B + R, B.T @ X @ A)
        rho = float(np.max(np.abs(np.linalg.eigvals(A - B @ K)))) if np.all(np.isfinite(K)) else math.inf
    if not np.all(np.isfinite(K)) or rho >= 1.0:
        raise ModelError(f"input weight {R:g} leaves the loop unstable (spectral radius {rho:.6f})")
    return K


def _dynamic(model: TineModel):
    d = model.dynamic
    return model.A[np.ix_(d, d)], model.B[d], model.Gw[d], model.depth_row[d]


def _speed_row(model: TineModel) -> np.ndarray:
    """Tool speed from the hitch (m/s) = row @ X: k_h x' (``tool_row[0]`` is k_h)."""
    row = np.zeros(model.n)
    row[1] = model.tool_row[0]
    return row[model.dynamic]


def _positive(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise SpecError(f"the {name} must be a positive number of {unit}, got {value!r}")
    return float(value)


def _augmented(model: TineModel, speed_weight: float, integral_weight: float):
    """(A, B, G, Q, depth row, speed row) of the dynamic part with the depth error's integral appended."""
    A, B, G, c = _dynamic(model)
    s = _speed_row(model)
    nd = A.shape[0]
    Aa = np.zeros((nd + 1, nd + 1))
    Aa[:nd, :nd] = A
    Aa[nd, :nd] = model.dt * c
    Aa[nd, nd] = 1.0
    Q = np.zeros((nd + 1, nd + 1))
    Q[:nd, :nd] = np.outer(c, c) + _positive("speed weight", speed_weight, "s^2") * np.outer(s, s)
    Q[nd, nd] = _positive("integral weight", integral_weight, "1/s^2")
    pad = np.zeros(1)
    return (Aa, np.concatenate([B, pad]), np.vstack([G, np.zeros((1, G.shape[1]))]), Q,
            np.concatenate([c, pad]), np.concatenate([s, pad]))


def lqg_gain(model: TineModel, lqg: LqgParams, speed_weight: float | None = None) -> tuple[np.ndarray, float]:
    """LQR gain over all of ``model``'s states (zero on the sensor offsets) and on the depth error's
    integral, for the module's cost (``speed_weight`` default the preset's)."""
    rho = lqg.speed_weight if speed_weight is None else speed_weight
    A, B, _, Q, _, _ = _augmented(model, rho, lqg.integral_weight)
    try:
        Ka = lqr_gain(A, B, Q, lqg.command_weight).ravel()
    except ModelError as exc:  # the weights the user chose, not only the command's
        raise ModelError(f"speed weight {rho:g} s^2 (integral weight {lqg.integral_weight:g} 1/s^2): {exc}") from None
    K = np.zeros(model.n)
    K[model.dynamic] = Ka[:-1]
    return K, float(Ka[-1])


def _kalman_gain(model: TineModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steady-state (L, C, R) of the dynamic part with every row read each sample, offsets known."""
    A, _, G, _ = _dynamic(model)
    rows = [r for rs in model.rows.values() for r in rs]
    C = np.array([r.c[model.dynamic] for r in rows])
    R = np.diag([r.r for r in rows])
    Q = G @ model.W @ G.T
    try:
        P = doubling_dare(A.T, C.T, Q, R)
    except (LinAlgError, ValueError) as exc:
        raise ModelError(f"no steady-state Kalman filter for sensors {', '.join(model.sensors)}: {exc}") from None
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    return L, C, R


def doubling_dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, *, tol: float = 1e-12,
                  max_iter: int = 100) -> np.ndarray:
    """Stabilising solution ``X`` of ``X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q`` by the structured
    doubling algorithm (Chu, E. K.-W., Fan, H.-Y. and Lin, W.-W. (2005). A structure-preserving doubling
    algorithm for continuous-time algebraic Riccati equations. Linear Algebra Appl. 396, 55-80; its
    discrete form): ``A_(k+1) = A_k W^-1 A_k``, ``G_(k+1) = G_k + A_k W^-1 G_k A_k'``, ``H_(k+1) = H_k +
    A_k' H_k W^-1 A_k``, ``W = I + G_k H_k``, from ``G_0 = B R^-1 B'``, ``H_0 = Q``; ``H_k`` converges to
    ``X`` quadratically, each step doubling the horizon. Here for the filter's equation, whose slow
    ground and tyre modes (poles within 1e-3 of the unit circle) and millimetre noises make scipy's QZ
    solution (``solve_discrete_are``) several times slower at the same answer."""
    n = A.shape[0]
    Ak, Gk, Hk = np.array(A, float), B @ np.linalg.solve(R, B.T), np.array(Q, float)
    eye = np.eye(n)
    for _ in range(max_iter):
        W = eye + Gk @ Hk
        WA, WG = np.hsplit(np.linalg.solve(W, np.hstack([Ak, Gk])), 2)  # W^-1 A_k, W^-1 G_k: one factorisation
        H_next = Hk + Ak.T @ Hk @ WA
        Gk = Gk + Ak @ WG @ Ak.T
        Ak = Ak @ WA
        Gk, H_next = 0.5 * (Gk + Gk.T), 0.5 * (H_next + H_next.T)
        done = np.linalg.norm(H_next - Hk, 1) <= tol * max(1.0, np.linalg.norm(H_next, 1))
        Hk = H_next
        if done:
            if not np.all(np.isfinite(Hk)):
                break
            return Hk
    raise LinAlgError(f"the doubling algorithm did not converge in {max_iter} steps")


def lqg_statistics(model: TineModel, gain: np.ndarray, integral_gain: float, *, kalman=None) -> dict:
    """Predicted ``depth_variance_m2`` (true tine depth), ``speed_ms`` (mean square tool speed from the
    hitch, m^2/s^2), ``command_ms_v2`` (mean square command about nominal) and ``estimate_variance_m2``
    (the filter's depth error) of the LQG loop, its integrator acting on the estimated depth error.
    ``kalman``: the filter's steady state ``_kalman_gain(model)`` when already at hand (a sweep)."""
    A, B, G, c = _dynamic(model)
    K = np.asarray(gain, float)[model.dynamic].reshape(1, -1)
    L, C, R = _kalman_gain(model) if kalman is None else kalman
    n, m, p = A.shape[0], C.shape[0], G.shape[1]
    B = B.reshape(-1, 1)
    ilc = np.eye(n) - L @ C
    kq, dt = float(integral_gain), model.dt
    # Z = [X; q; e~]: u = -K (X - e~) - kq q,  q+ = q + dt c (X - e~)
    M = np.block([[A - B @ K, -kq * B, B @ K],
                  [dt * c[None, :], np.ones((1, 1)), -dt * c[None, :]],
                  [np.zeros((n, n)), np.zeros((n, 1)), ilc @ A]])
    N = np.block([[G, np.zeros((n, m))], [np.zeros((1, p + m))], [ilc @ G, -L]])
    V = np.block([[model.W, np.zeros((p, m))], [np.zeros((m, p)), R]])
    S = solve_discrete_lyapunov(M, N @ V @ N.T)
    z = np.zeros
    sel_x = np.concatenate([c, z(1), z(n)])
    sel_u = np.concatenate([-K.ravel(), [-kq], K.ravel()])
    sel_e = np.concatenate([z(n), z(1), c])
    sel_s = np.concatenate([_speed_row(model), z(1), z(n)])
    return {"depth_variance_m2": float(sel_x @ S @ sel_x), "speed_ms": float(sel_s @ S @ sel_s),
            "command_ms_v2": float(sel_u @ S @ sel_u), "estimate_variance_m2": float(sel_e @ S @ sel_e)}


def full_information_statistics(model: TineModel, lqg: LqgParams, speed_weight: float | None = None) -> dict:
    """The same with the state and the ground on ``model``'s whole line known exactly (no filter)."""
    rho = lqg.speed_weight if speed_weight is None else speed_weight
    A, B, G, Q, c, s = _augmented(model, rho, lqg.integral_weight)
    K = lqr_gain(A, B, Q, lqg.command_weight)
    S = solve_discrete_lyapunov(A - B.reshape(-1, 1) @ K, G @ model.W @ G.T)
    return {"depth_variance_m2": float(c @ S @ c), "speed_ms": float(s @ S @ s),
            "command_ms_v2": float((K @ S @ K.T).item())}


def weight_for_activity(model: TineModel, target_ms: float, lqg: LqgParams) -> float:
    """The speed weight whose predicted mean square tool speed is ``target_ms`` (m^2/s^2): a root of
    log activity in log rho (Brent's method) over the preset's sweep range; SpecError if out of reach."""
    if not (math.isfinite(target_ms) and target_ms > 0):
        raise SpecError(f"target valve activity must be a positive mean square tool speed (m^2/s^2), got {target_ms!r}")
    kalman = _kalman_gain(model)

    def miss(log_rho):
        stats = lqg_statistics(model, *lqg_gain(model, lqg, math.exp(log_rho)), kalman=kalman)
        return math.log(stats["speed_ms"] / target_ms)

    lo, hi = math.log(lqg.sweep_min), math.log(lqg.sweep_max)
    m_lo, m_hi = miss(lo), miss(hi)
    if not m_hi <= 0.0 <= m_lo:
        raise SpecError(f"target valve activity {target_ms:g} m^2/s^2 is outside what speed weights "
                        f"{lqg.sweep_min:g}-{lqg.sweep_max:g} s^2 give ({target_ms * math.exp(m_hi):.3g}-"
                        f"{target_ms * math.exp(m_lo):.3g} m^2/s^2)")
    return math.exp(brentq(miss, lo, hi, xtol=1e-4))


def design_lqg(machine: Machine, field: FieldParams, *, speed_m_s: float, fs: float, setpoint_m: float,
               sensors=None, computation_delay: int = 0, speed_weight: float | None = None,
               target_activity: float | None = None, estimation: EstimationParams | None = None,
               lqg: LqgParams | None = None) -> dict:
    """Controller JSON of type "lqg" for ``machine`` on ``field`` at ``speed_m_s``.

    Parameters
    ----------
    machine, field : presets
    speed_m_s : float
        Pass speed (m/s): the ground model and the preview cells are laid out for it.
    fs : float
        Control rate (Hz).
    setpoint_m : float
        Set depth (m) the model is linearised about.
    sensors : sequence of str, optional
        The estimator's inputs (:data:`~subsoil.estimation.model.SENSOR_NAMES`), at least one depth
        sensor; default the estimation preset's ``inputs``.
    computation_delay : int
        Control samples before a command acts.
    speed_weight : float, optional
        rho (s^2); default the preset's, or the one meeting ``target_activity``.
    target_activity : float, optional
        Mean square tool speed (m^2/s^2) the design is to reach instead of a given weight.
    estimation : EstimationParams, optional
        The estimator's settings, loaded for the field (``load_estimation(field=name)``) to model the
        wheel's error identified there; default the preset's without a field (white wheel noise).
    lqg : LqgParams, optional
        The cost's weights; default the preset's.

    Returns
    -------
    dict
        The controller JSON: ``model`` and ``gain`` (what the run-time controller needs), the weights
        and ``predicted`` (depth standard deviation, rms tool speed and command of the linear loop).
    """
    estimation = estimation or load_estimation()
    lqg = lqg or load_lqg_params()
    if speed_weight is not None and target_activity is not None:
        raise SpecError("give a speed weight or a target valve activity, not both")
    sensors = estimation.inputs if sensors is None else sensors
    model = tine_model(machine, field, speed_m_s=speed_m_s, fs=fs, setpoint_m=setpoint_m, params=estimation,
                       sensors=sensors, computation_delay=computation_delay)
    if target_activity is not None:
        rho = weight_for_activity(model, target_activity, lqg)
    else:
        rho = lqg.speed_weight if speed_weight is None else speed_weight
    gain, integral_gain = lqg_gain(model, lqg, rho)
    stats = lqg_statistics(model, gain, integral_gain)
    hp = machine.hitch
    return {
        "type": "lqg",
        "fs": float(fs),
        "limits": {"v_min": hp.v_min, "v_max": hp.v_max},
        "operating_point": {"v_nominal": hp.v_nominal},
        "weights": {"speed_s2": float(rho), "command_m2_v2": lqg.command_weight, "integral_1_s2": lqg.integral_weight},
        "model": model.to_json(),
        "gain": gain.tolist(),
        "integral_gain": integral_gain,
        "predicted": {"depth_sd_m": math.sqrt(stats["depth_variance_m2"]),
                      "tool_speed_rms_m_s": math.sqrt(stats["speed_ms"]),
                      "command_rms_v": math.sqrt(stats["command_ms_v2"]),
                      "estimate_sd_m": math.sqrt(stats["estimate_variance_m2"])},
    }
