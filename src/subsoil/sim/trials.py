"""Field trials: many random passes of one controller, scored by the depth metrics.

A controller behind the tine-depth estimator (:class:`~subsoil.controllers.lqg.EstimatorLoop`: the LQG,
a PIDF on the estimate) reads every sensor its estimator was built with, as it would on the machine:
the trial gives it the twin's readings of them (:class:`~subsoil.estimation.sensors.TwinSensors`, the
sensor errors drawn from the trial's seed, the same for every such controller of the trial) through
``run_pass``'s measurement callable (:class:`EstimatorFeed`); the other controllers of the same trial
get the depth sensor's reading. The estimate each sample and its standard deviation are kept.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..controllers.base import Controller
from ..controllers.lqg import EstimatorLoop
from ..estimation.sensors import TwinSensors
from ..estimation.settings import EstimationParams, load_estimation
from ..machine import Machine
from ..plant.field import FieldParams
from .bank import ControllerBank
from .closed_loop import PassResult, run_pass
from .rng import field_generators, generator
from .metrics import METRIC_NAMES, DepthMetrics, depth_metrics, split_tail_s, summarise
from .settings import SimSettings, load_sim_settings

__all__ = ["TrialResult", "EstimatorFeed", "run_trial", "run_trials", "fresh_seed"]



def fresh_seed(seed: int | None = None) -> int:
    """``seed`` when one is given, else a seed from the operating system's entropy (printed by commands
    so a run can be repeated)."""
    return int(np.random.SeedSequence().entropy % (2**32)) if seed is None else seed


@dataclass(frozen=True)
class TrialResult:
    seed: int
    speed_m_s: float
    length_m: float
    passes: PassResult
    true: DepthMetrics
    measured: DepthMetrics
    #: behind the estimator: the estimated tine depth (m) each control sample, (runs, n), and its
    #: standard deviation (m), (n,); None for other controllers
    estimate_m: np.ndarray | None = None
    estimate_sd_m: np.ndarray | None = None

    def summary(self) -> dict:
        """``{metric: {"true": {median, p10, p90}, "measured": {...}}}`` over the random fields."""
        return {name: {"true": summarise(getattr(self.true, name)),
                       "measured": summarise(getattr(self.measured, name))} for name in METRIC_NAMES}


class EstimatorFeed:
    """``run_pass``'s measurement callable for the controllers of a :class:`ControllerBank`: each
    :class:`EstimatorLoop` of ``loops`` (bank index -> loop) observes its own fields' readings and is
    given its estimate; the others get ``sensor``'s depth. Keeps each loop's estimate and variance."""

    def __init__(self, bank: ControllerBank, loops: dict[int, EstimatorLoop], sensor: str = "wheel"):
        self.bank, self.loops, self.sensor = bank, dict(loops), sensor
        self.estimates: dict[int, list] = {i: [] for i in self.loops}
        self.variances: dict[int, list] = {i: [] for i in self.loops}

    def __call__(self, r) -> np.ndarray:
        given = np.array(r.depth_wheel_m if self.sensor == "wheel" else r.depth_ultrasonic_m, float)
        for i, loop in self.loops.items():
            s = self.bank.slice(i)
            part = dataclasses.replace(r, **{f.name: getattr(r, f.name)[s] for f in dataclasses.fields(r)
                                             if isinstance(getattr(r, f.name), np.ndarray)})
            given[s] = loop.observe(part)
            self.estimates[i].append(given[s].copy())
            self.variances[i].append(loop.estimator.depth_variance())
        return given


def run_trials(machine: Machine, field: FieldParams, controllers: dict[str, Controller | None], *,
               speed_m_s: float, length_m: float, runs: int | None = None, seed: int | None = None,
               sensor: str = "wheel", settings: SimSettings | None = None, progress=None,
               estimation: EstimationParams | None = None) -> dict[str, TrialResult]:
    """Every controller of ``controllers`` (label -> controller, None for no control) over the same
    ``runs`` random fields, in one batch; metrics after the settling time.

    Parameters
    ----------
    machine : Machine
        The machine preset (:func:`~subsoil.machine.load_machine`).
    field : FieldParams
        The field preset (:func:`~subsoil.plant.field.load_field`).
    controllers : dict
        Label -> run-time controller (:func:`subsoil.controllers.factory.from_json`), or None for no
        control. Every controller runs on the same fields and noise (a paired comparison).
    speed_m_s, length_m : float
        Forward speed (m/s) and scored pass length (m).
    runs : int, optional
        Random fields (default the simulation preset's ``runs``).
    seed : int, optional
        Seed of the fields and noise (default fresh, :func:`fresh_seed`).
    sensor : str
        Depth sensor the controllers see: "wheel" or "ultrasonic".
    settings : SimSettings, optional
        Simulation preset (default ``presets/simulation/default.toml``).
    progress : callable, optional
        Takes a progress line.
    estimation : EstimationParams, optional
        The noise of the sensors the twin does not model (hitch position, GNSS) for a controller behind
        the estimator (module docstring); default ``presets/estimation/default.toml``.

    Returns
    -------
    dict
        Label -> :class:`TrialResult`: the passes, and the depth metrics of the true tine depth and of
        the measured depth, one value per field.
    """
    settings = settings or load_sim_settings()
    runs = settings.runs if runs is None else runs
    seed = fresh_seed(seed)
    labels = list(controllers)
    bank = ControllerBank([controllers[k] for k in labels], runs, machine.hitch.v_nominal, settings.control_rate)
    # Fresh copies of the same per-field streams for every controller: identical fields and noise.
    generators = [g for _ in labels for g in field_generators(seed, runs)]
    # Drive on past the scored length so the band split's end transient falls off the record.
    tail_s = split_tail_s(settings.band_split)
    driven_m = length_m + tail_s * speed_m_s
    loops = {i: c for i, c in enumerate(bank.controllers) if isinstance(c, EstimatorLoop)}
    feed, attached = None, []
    if loops:
        estimation = estimation or load_estimation()
        n = int(np.floor(driven_m / speed_m_s * settings.control_rate)) + 1  # run_pass's samples
        for loop in loops.values():
            # every loop the same errors (a paired comparison); a source of the caller's own is kept
            if loop.source is None:
                loop.source = TwinSensors(machine, estimation, loop.model.sensors, batch=runs, n_samples=n,
                                          dt_s=1.0 / settings.control_rate,
                                          rng=generator("estimator sensors", seed))
                attached.append(loop)
        feed = EstimatorFeed(bank, loops, sensor)
    try:
        res = run_pass(machine, field, bank, speed_m_s=speed_m_s, length_m=driven_m,
                       batch=runs * len(labels), seed=seed, generators=generators, sensor=sensor,
                       settings=settings, progress=progress, measurement=feed)
    finally:
        for loop in attached:  # this trial's sensors, not the next one's
            loop.source = None

    def score(d):
        return depth_metrics(d, res.fs, skip_s=settings.settle_time, f_split=settings.band_split,
                             order=settings.band_split_order, tail_s=tail_s)

    out = {}
    for i, label in enumerate(labels):
        part = res.rows(bank.slice(i))
        est = {}
        if i in loops:
            est = {"estimate_m": np.array(feed.estimates[i]).T, "estimate_sd_m": np.sqrt(feed.variances[i])}
        out[label] = TrialResult(seed=seed, speed_m_s=speed_m_s, length_m=length_m, passes=part,
                                 true=score(part.depth_true_m), measured=score(part.depth_measured_m), **est)
    return out


def run_trial(machine: Machine, field: FieldParams, controller: Controller | None, *, speed_m_s: float,
              length_m: float, runs: int | None = None, seed: int | None = None, sensor: str = "wheel",
              settings: SimSettings | None = None, progress=None,
              estimation: EstimationParams | None = None) -> TrialResult:
    """One controller (None: no control) over ``runs`` random fields; see :func:`run_trials`."""
    return run_trials(machine, field, {"controller": controller}, speed_m_s=speed_m_s, length_m=length_m,
                      runs=runs, seed=seed, sensor=sensor, settings=settings, progress=progress,
                      estimation=estimation)["controller"]
