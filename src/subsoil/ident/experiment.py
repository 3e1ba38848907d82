"""The identification experiment: on the digital twin, or read from a measurement file.

Twin. The multisine set-point ``v[n] = v_nominal + r[n]`` reaches the machine through a zero-order
hold at ``fs``, as a DAC does. The full linear machine (hitch in series with the tractor, inputs held
at zero except ``v``) is discretised exactly for that hold (``control.c2d(..., "zoh")``), so its
samples are those of the continuous system driven by the staircase. The measurements carry noise on
both sides (errors in variables): white sensor noise on the tool height and white noise on the
recorded set-point (ADC), neither of which drives the plant. ``y`` is the absolute tool height, the
operating height plus the response.

Before the run, the *nonlinear* hitch (``Hitch.step`` with its flow limit and end stops) is stepped
at a multiple of ``fs`` with the same held input to check the amplitude keeps it linear.

Files. CSV with header ``t,u,y`` (s, V, m) or MATLAB ``.mat`` with variables ``t``, ``u``, ``y``.
:func:`prepare` checks them: columns present, finite, uniform time, whole periods, periodic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import control
import numpy as np

from ..config import build, param, read_preset
from ..csvtable import existing_file, read_table
from ..errors import ConfigError, DataError, SpecError
from ..lti import siso_tf
from ..plant.tractor import combined_state_space
from .multisine import KINDS, PHASES, Multisine, design_multisine

__all__ = [
    "ExcitationParams", "ExperimentParams", "FitParams", "IdentSettings", "load_settings",
    "Experiment", "LimitCheck", "twin_plant", "design_excitation", "check_limits", "run_twin",
    "read_measurement", "write_measurement", "prepare",
]

DEFAULT_SETTINGS = "default"


@dataclass(frozen=True)
class ExcitationParams:
    """Section ``[excitation]``: the multisine."""

    sample_rate: float = param("Hz", gt=0)
    samples_per_period: int = param("1", ge=16)
    f_min: float = param("Hz", gt=0)
    f_max: float = param("Hz", gt=0)
    kind: str = param("", choices=KINDS)
    group_size: int = param("1", ge=2)
    phases: str = param("", choices=PHASES)
    amplitude: float = param("V", gt=0, doc="peak deviation from the operating point")

    def __post_init__(self) -> None:
        if not self.f_min < self.f_max < self.sample_rate / 2:
            raise ConfigError(f"excitation: need f_min < f_max < fs/2, got {self.f_min:g}, {self.f_max:g}, "
                              f"{self.sample_rate / 2:g} Hz")


@dataclass(frozen=True)
class ExperimentParams:
    """Section ``[experiment]``: the twin run."""

    periods: int = param("1", ge=2)
    transient_periods: int = param("1", ge=0)
    plant: str = param("", choices=("combined", "hitch"))
    output_noise_std: float = param("m", ge=0)
    input_noise_std: float = param("V", ge=0)
    operating_tool_height: float = param("m")
    limit_check_oversample: int = param("1", ge=1)


@dataclass(frozen=True)
class FitParams:
    """Section ``[fit]``: model orders and estimator."""

    nb: int = param("1", ge=0)
    na: int = param("1", ge=1)
    cost: str = param("", choices=("ml", "nls"))
    max_iterations: int = param("1", ge=1)
    sk_iterations: int = param("1", ge=1)
    detection_snr: float = param("dB", gt=0)
    periodicity_tolerance: float = param("1", gt=0)


@dataclass(frozen=True)
class IdentSettings:
    excitation: ExcitationParams
    experiment: ExperimentParams
    fit: FitParams


def load_settings(name_or_path: str | Path = DEFAULT_SETTINGS) -> IdentSettings:
    """Identification preset by shipped name (``presets/identification/<name>.toml``) or TOML path."""
    table, where = read_preset("identification", name_or_path)
    return build(IdentSettings, table, where=where)


@dataclass(frozen=True, eq=False)
class Experiment:
    """Measured (or simulated) periodic data: ``t`` s, ``u`` V, ``y`` m, all samples incl. transients.

    ``lines`` are the excited DFT lines when known (twin), else None (found from the data).
    ``u_true``/``y_true`` are the noise-free signals of a twin run (None for a measurement).
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    fs: float
    n_samples: int
    discard: int
    lines: np.ndarray | None = None
    u_true: np.ndarray | None = None
    y_true: np.ndarray | None = None
    multisine: Multisine | None = None
    limits: "LimitCheck | None" = None
    source: str = ""

    @property
    def periods(self) -> int:
        return self.u.size // self.n_samples - self.discard


@dataclass(frozen=True)
class LimitCheck:
    """The nonlinear hitch under the experiment's input: peak tool speed against the flow limit."""

    peak_tool_speed: float
    max_tool_speed: float
    position_range_v: tuple[float, float]
    within_limits: bool
    #: which nonlinearity acted first: "flow limit", "end stop", "dead band", or "" for none
    reason: str = ""

    def record(self) -> dict:
        return {"peak_tool_speed_m_s": self.peak_tool_speed, "max_tool_speed_m_s": self.max_tool_speed,
                "position_range_v": list(self.position_range_v), "within_limits": self.within_limits,
                "reason": self.reason}


def twin_plant(machine, plant: str = "combined") -> control.TransferFunction:
    """Linear ``v -> y_tool`` of the twin (m/V): the combined machine, or the hitch's GT(s) alone."""
    hitch = machine.hitch_model()
    if plant == "hitch":
        return siso_tf(hitch.tool_height_tf())
    full = combined_state_space(hitch, machine.tractor_model())
    return full[full.output_labels.index("y_tool"), full.input_labels.index("v")]


@lru_cache(maxsize=8)
def design_excitation(exc: ExcitationParams, seed: int = 0) -> Multisine:
    """The multisine of an ``[excitation]`` section (cached: phase optimisation takes about a second)."""
    return design_multisine(exc.sample_rate, exc.samples_per_period, exc.f_min, exc.f_max, kind=exc.kind,
                            phases=exc.phases, group_size=exc.group_size, seed=seed)


#: samples per block of :func:`_discrete_response` (its cost: one (n/L x L) by (L x L states) product)
_BLOCK = 64


def _discrete_response(sysd, u: np.ndarray, x0=None) -> tuple[np.ndarray, np.ndarray]:
    """States ``(n_states, n)`` and outputs ``(n_outputs, n)`` of ``x[k+1] = A x[k] + B u[k]``,
    ``y = C x + D u`` for a single-input discrete system, from ``x0`` (default rest).

    The same recursion as ``control.forced_response`` (scipy's ``dlsim``), whose Python loop costs
    about 8 us a sample (0.4 s for the twin's 45 000), evaluated a block of ``L`` samples at a time:
    inside a block ``x[k+i] = A^i x[k] + sum_{j<i} A^(i-1-j) B u[k+j]``, one matrix product for every
    block's forced part, and the recursion runs over the block starts only. Agrees with the sample
    loop to round-off (1e-14 relative on the twin's plant).
    """
    a, b = np.asarray(sysd.A, float), np.asarray(sysd.B, float)[:, 0]
    c, d = np.asarray(sysd.C, float), np.asarray(sysd.D, float)[:, 0]
    u = np.asarray(u, float)
    ns, n, L = a.shape[0], u.size, _BLOCK
    powers = np.empty((L + 1, ns, ns))  # A^i
    powers[0] = np.eye(ns)
    for i in range(L):
        powers[i + 1] = a @ powers[i]
    g = powers[:L] @ b  # (L, ns): A^j B
    # T[j, i, s] = (A^(i-1-j) B)_s for j < i: the forced part of x[k+i] from u[k+j]
    lag = np.arange(L)[None, :] - 1 - np.arange(L)[:, None]
    t = np.where((lag >= 0)[..., None], g[np.clip(lag, 0, L - 1)], 0.0)
    blocks = -(-n // L)
    uu = np.zeros(blocks * L)
    uu[:n] = u
    uu = uu.reshape(blocks, L)
    forced = (uu @ t.reshape(L, L * ns)).reshape(blocks, L, ns)
    last = uu @ g[::-1]  # sum_j A^(L-1-j) B u[k+j]: what a whole block adds to the next start
    starts = np.empty((blocks, ns))
    x = np.zeros(ns) if x0 is None else np.asarray(x0, float).ravel()
    for k in range(blocks):
        starts[k] = x
        x = powers[L] @ x + last[k]
    states = (np.einsum("ist,kt->kis", powers[:L], starts) + forced).reshape(blocks * L, ns)[:n].T
    return states, c @ states + d[:, None] * u[None, :]


def check_limits(machine, v: np.ndarray, fs: float, oversample: int, *, chunk: int = 64) -> LimitCheck:
    """Step the nonlinear hitch with ``v`` held for ``1/fs`` s, at ``oversample`` sub-steps per sample.

    Stepping 10^5 sub-steps one by one is slow in Python, so the record is cut into chunks of
    ``chunk`` samples that run side by side as one batch of :meth:`Hitch.step`. Each chunk starts
    from the *linear* hitch's state at its first sample (exact ZOH discretisation). While no limit
    acts the nonlinear hitch is exactly that linear system, so every chunk reproduces the true
    trajectory; the first limit that acts shows up in its chunk (as a speed at the flow limit, a
    position at an end stop, or a departure from the linear trajectory at the chunk's end).
    """
    hitch = machine.hitch_model()
    p = hitch.params
    v = np.asarray(v, float)
    # position_tf's realisation is not (x, xdot): simulate the explicit one, x' = xdot,
    # xdot' = -K0K x - tau xdot + K0K v, from rest at v_nominal
    a = np.array([[0.0, 1.0], [-p.k0k, -p.tau]])
    b = np.array([[0.0], [p.k0k]])
    lin = control.c2d(control.ss(a, b, np.eye(2), np.zeros((2, 1))), 1.0 / fs, method="zoh")
    x_lin, _ = _discrete_response(lin, v, x0=[p.v_nominal, 0.0])  # (2, n)
    n_chunks = int(np.ceil(v.size / chunk))
    pad = n_chunks * chunk - v.size
    vv = np.concatenate([v, np.full(pad, v[-1])]).reshape(n_chunks, chunk)
    state = x_lin[:, ::chunk].T.copy()  # (n_chunks, 2) start of each chunk
    dt = 1.0 / (fs * oversample)
    peak, lo, hi = 0.0, math.inf, -math.inf
    for j in range(chunk):
        for _ in range(oversample):
            state, _acc = hitch.step(state, vv[:, j], dt)
            peak = max(peak, float(np.max(np.abs(state[:, 1]))) * p.height_per_volt)
            lo, hi = min(lo, float(state[:, 0].min())), max(hi, float(state[:, 0].max()))
    ends = np.arange(1, n_chunks) * chunk  # where each chunk but the last should have arrived
    drift = float(np.max(np.abs(state[:-1, 0] - x_lin[0, ends]))) if n_chunks > 1 else 0.0
    # the limiter clips at exactly the flow limit: reaching it (to round-off) means it acted
    if peak >= p.max_tool_speed * (1 - 1e-9):
        reason = "flow limit"
    elif lo <= p.v_min or hi >= p.v_max:
        reason = "end stop"
    elif drift > 1e-6 * max(1.0, abs(p.v_nominal)):
        reason = "dead band"  # the only other way the stepped hitch leaves the linear one
    else:
        reason = ""
    return LimitCheck(peak_tool_speed=float(peak), max_tool_speed=p.max_tool_speed,
                      position_range_v=(float(lo), float(hi)), within_limits=not reason, reason=reason)


@lru_cache(maxsize=8)
def _clean_run(machine, settings: IdentSettings, periods: int, seed: int):
    exc, ex = settings.excitation, settings.experiment
    ms = design_excitation(exc, seed)
    v_nom, v_min, v_max = machine.hitch.v_nominal, machine.hitch.v_min, machine.hitch.v_max
    if not (v_min <= v_nom - exc.amplitude and v_nom + exc.amplitude <= v_max):
        raise SpecError(f"excitation amplitude {exc.amplitude:g} V around {v_nom:g} V leaves the valve range "
                        f"{v_min:g}-{v_max:g} V")
    total = periods + ex.transient_periods
    v = ms.signal(exc.amplitude, v_nom, total)
    fs = exc.sample_rate
    # the nonlinear check needs the steady state only: transient plus one period is enough
    limits = check_limits(machine, v[: (ex.transient_periods + 1) * ms.n_samples], fs, ex.limit_check_oversample)
    sysd = control.c2d(control.ss(twin_plant(machine, ex.plant)), 1.0 / fs, method="zoh")
    # deviations from the operating point: the linear model is written about it, at rest at n = 0
    _, out = _discrete_response(sysd, v - v_nom)
    y = ex.operating_tool_height + out[0]
    t = np.arange(v.size) / fs
    return t, v, y, ms, limits


def run_twin(machine, settings: IdentSettings, *, periods: int | None = None, seed: int = 0,
             noise_seed: int | None = None) -> Experiment:
    """The multisine experiment on the twin: ``transient_periods + periods`` periods, noisy measurements.

    ``seed`` fixes the multisine (left-out lines, random phases) and, unless ``noise_seed`` is given,
    the measurement noise: the ``identification noise`` stream of that seed
    (:data:`subsoil.sim.rng.STREAMS`), not the multisine's own generator, so the noise never repeats
    the design's numbers. The noise-free run is cached, so repeated noise realisations are cheap.
    """
    from ..sim.rng import generator  # noqa: PLC0415
    ex = settings.experiment
    periods = ex.periods if periods is None else int(periods)
    if periods < 2:
        raise DataError(f"need at least 2 periods, got {periods}")
    t, v, y, ms, limits = _clean_run(machine, settings, periods, seed)
    amp = settings.excitation.amplitude
    if limits.reason == "flow limit":
        raise SpecError(f"excitation amplitude {amp:g} V drives the tool at {limits.peak_tool_speed:.3f} m/s, "
                        f"at the flow limit {limits.max_tool_speed:g} m/s; lower it")
    if limits.reason == "end stop":
        raise SpecError(f"excitation amplitude {amp:g} V drives the hitch to an end stop "
                        f"(position {limits.position_range_v[0]:.2f}-{limits.position_range_v[1]:.2f} V); lower it")
    if limits.reason:
        raise SpecError(f"the hitch's valve dead band distorts the response to the {amp:g} V excitation; "
                        f"the linear twin would not match the machine (raise the amplitude or set dead_band = 0)")
    rng = generator("identification noise", seed if noise_seed is None else noise_seed)
    u_meas = v + ex.input_noise_std * rng.standard_normal(v.size)
    y_meas = y + ex.output_noise_std * rng.standard_normal(y.size)
    return Experiment(t=t, u=u_meas, y=y_meas, fs=settings.excitation.sample_rate, n_samples=ms.n_samples,
                      discard=ex.transient_periods, lines=ms.lines, u_true=v, y_true=y, multisine=ms,
                      limits=limits, source=f"twin ({ex.plant})")


# --- measurement files ------------------------------------------------------------------------

_COLUMNS = ("t", "u", "y")


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    header, lines = read_table(path, what="data", columns=_COLUMNS)
    missing = [c for c in _COLUMNS if c not in header]
    if missing:
        raise DataError(f"{path}: missing column '{missing[0]}' (header must name t,u,y)")
    idx = [header.index(c) for c in _COLUMNS]
    rows = []
    for lineno, row in lines:
        try:
            rows.append([float(row[i]) for i in idx])
        except (ValueError, IndexError):
            raise DataError(f"{path}: line {lineno} is not three numbers t,u,y") from None
    data = np.array(rows, float).reshape(-1, 3)
    return {c: data[:, i] for i, c in enumerate(_COLUMNS)}


#: Longest a MATLAB file may take to read [s]: a garbled size field can send the reader after
#: gigabytes; a real identification record reads in well under a second.
MAT_READ_TIMEOUT_S = 60.0


def _mat_variables(path: str, conn) -> None:
    """In a child process: read ``path`` with scipy and send back ``("ok", {t, u, y})`` or ``("error", text)``."""
    import faulthandler  # noqa: PLC0415
    import os  # noqa: PLC0415

    # a crash here is reported by the parent in one line: no dump of the child's stack on the terminal
    faulthandler.disable()
    os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    from scipy.io import loadmat  # noqa: PLC0415 (only .mat users pay the import)
    from scipy.io.matlab import MatReadError  # noqa: PLC0415

    try:
        mat = loadmat(path)
    except (MatReadError, ValueError, NotImplementedError, TypeError) as exc:
        conn.send(("error", f"not a readable MATLAB file ({exc})"))
        return
    except Exception:  # noqa: BLE001 - scipy's reader fails in its own ways on a cut or garbled file
        # (IndexError past the end of a text file renamed .mat, struct.error, UnboundLocalError, ...):
        # whatever it raises, the file is not one it can read
        conn.send(("error", "not a readable MATLAB file (truncated or garbled)"))
        return
    missing = [c for c in _COLUMNS if c not in mat]
    if missing:
        conn.send(("error", f"missing variable '{missing[0]}' (need t, u, y)"))
        return
    out = {}
    for c in _COLUMNS:
        try:
            out[c] = np.asarray(mat[c], float).ravel()
        except (TypeError, ValueError):
            conn.send(("error", f"variable '{c}' is not numeric"))
            return
    conn.send(("ok", out))


def _read_mat(path: Path) -> dict[str, np.ndarray]:
    """The ``t``, ``u``, ``y`` of a MATLAB file, read in a child process.

    scipy's MAT reader runs C code that trusts the file's own element sizes and classes: some single
    garbled bytes (a matrix's class byte, a name's size) crash the interpreter. Read apart, a crash
    or a hang is this file's fault and one line, not the end of the command.
    """
    import multiprocessing  # noqa: PLC0415

    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    ctx = multiprocessing.get_context(method)
    here, there = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_mat_variables, args=(str(path), there), daemon=True)
    child.start()
    there.close()
    got, timed_out = None, False
    try:
        if here.poll(MAT_READ_TIMEOUT_S):
            got = here.recv()
        else:
            timed_out = True
    except EOFError:  # the child died without a word
        pass
    finally:
        here.close()
        if child.is_alive():
            child.kill()
        child.join()
    if got is None:
        why = (f"not read within {MAT_READ_TIMEOUT_S:g} s" if timed_out
               else f"its reader stopped, exit status {child.exitcode}")
        raise DataError(f"{path}: not a readable MATLAB file (truncated or garbled: {why})")
    status, value = got
    if status == "error":
        raise DataError(f"{path}: {value}")
    return value


def read_measurement(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, u, y)`` from a CSV (header ``t,u,y``) or ``.mat`` file; checked by :func:`prepare` later."""
    path = existing_file(path, "data")
    data = _read_mat(path) if path.suffix.lower() == ".mat" else _read_csv(path)
    return data["t"], data["u"], data["y"]


def write_measurement(path: str | Path, t: np.ndarray, u: np.ndarray, y: np.ndarray) -> None:
    """Write ``t,u,y`` as CSV, or as a ``.mat`` file when the name ends in .mat."""
    path = Path(path)
    if path.suffix.lower() == ".mat":
        from scipy.io import savemat  # noqa: PLC0415

        savemat(str(path), {"t": np.asarray(t, float), "u": np.asarray(u, float), "y": np.asarray(y, float)})
        return
    arr = np.column_stack([t, u, y])
    np.savetxt(path, arr, delimiter=",", header="t,u,y", comments="", fmt="%.10g")


def prepare(t, u, y, period: int, *, discard: int = 1, fs: float | None = None,
            periodicity_tolerance: float = 0.3) -> Experiment:
    """Check measured ``t, u, y`` and cut them to whole periods after ``discard`` transient periods.

    Raises :class:`DataError` naming the problem: unequal lengths, non-finite values, non-uniform
    time, a sample rate that disagrees with ``fs``, fewer than 2 periods, or an input that does not
    repeat with ``period`` (period-to-period rms change above ``periodicity_tolerance`` of its rms).
    Trailing samples of an incomplete period are dropped.
    """
    t, u, y = (np.asarray(a, float).ravel() for a in (t, u, y))
    if not (t.size == u.size == y.size):
        raise DataError(f"t, u, y must have the same length, got {t.size}, {u.size}, {y.size}")
    for name, a in (("t", t), ("u", u), ("y", y)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise DataError(f"column '{name}' has a non-finite value (NaN or inf) at sample {bad[0]}")
    if period < 2:
        raise DataError(f"--period must be at least 2 samples, got {period}")
    if discard < 0:
        raise DataError(f"--discard must be >= 0 periods, got {discard}")
    if fs is not None and not (math.isfinite(fs) and fs > 0):
        raise DataError(f"--fs must be a positive sample rate in Hz, got {fs:g}")
    if t.size < 2:
        raise DataError(f"need at least 2 periods of {period} samples, got {t.size} samples")
    dt = np.diff(t)
    step = float(np.median(dt))
    if step <= 0 or np.max(np.abs(dt - step)) > 1e-3 * step:
        worst = float(np.max(np.abs(dt - step)) / abs(step) * 100) if step else math.inf
        raise DataError(f"time column 't' is not uniformly sampled (steps vary by {worst:.3g} % of {step:.6g} s)")
    rate = 1.0 / step
    if fs is not None and abs(rate - fs) > 1e-3 * fs:
        raise DataError(f"time column says {rate:.6g} Hz, but --fs is {fs:g} Hz")
    fs = rate if fs is None else float(fs)
    whole = t.size // period
    if whole - discard < 2:
        raise DataError(f"need at least 2 periods of {period} samples after discarding {discard}, "
                        f"got {max(whole - discard, 0)}")
    n = whole * period
    frames = u[discard * period: n].reshape(-1, period)
    frames = frames - frames.mean(axis=1, keepdims=True)
    mean = frames.mean(axis=0)
    rms = float(np.sqrt(np.mean(mean**2)))
    spread = float(np.sqrt(np.mean((frames - mean) ** 2)))
    if rms == 0 or np.sqrt(np.mean(frames**2)) == 0:
        raise DataError("input 'u' is constant: it does not excite the system")
    if spread > periodicity_tolerance * rms:
        raise DataError(f"data are not periodic with --period {period}: periods of 'u' differ by "
                        f"{spread / rms * 100:.0f} % of its rms")
    return Experiment(t=t[:n], u=u[:n], y=y[:n], fs=fs, n_samples=int(period), discard=int(discard))
