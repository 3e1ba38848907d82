"""Field trials: many random passes of one controller, scored by the depth metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers.base import Controller
from ..machine import Machine
from ..plant.field import FieldParams
from .closed_loop import PassResult, run_pass
from .metrics import METRIC_NAMES, DepthMetrics, depth_metrics, split_tail_s, summarise
from .settings import SimSettings, load_sim_settings

__all__ = ["TrialResult", "run_trial", "fresh_seed"]


def fresh_seed() -> int:
    """A seed from the operating system's entropy (printed by commands so a run can be repeated)."""
    return int(np.random.SeedSequence().entropy % (2**32))


@dataclass(frozen=True)
class TrialResult:
    seed: int
    speed_m_s: float
    length_m: float
    passes: PassResult
    true: DepthMetrics
    measured: DepthMetrics

    def summary(self) -> dict:
        """``{metric: {"true": {median, p10, p90}, "measured": {...}}}`` over the random fields."""
        return {name: {"true": summarise(getattr(self.true, name)),
                       "measured": summarise(getattr(self.measured, name))} for name in METRIC_NAMES}


def run_trial(machine: Machine, field: FieldParams, controller: Controller | None, *, speed_m_s: float,
              length_m: float, runs: int | None = None, seed: int | None = None, sensor: str = "wheel",
              settings: SimSettings | None = None, progress=None) -> TrialResult:
    """``runs`` random fields (default from settings) driven at once; metrics after the settling time."""
    settings = settings or load_sim_settings()
    runs = settings.runs if runs is None else runs
    seed = fresh_seed() if seed is None else seed
    # Drive on past the scored length so the band split's end transient falls off the record.
    tail_s = split_tail_s(settings.band_split)
    res = run_pass(machine, field, controller, speed_m_s=speed_m_s, length_m=length_m + tail_s * speed_m_s,
                   batch=runs, seed=seed, sensor=sensor, settings=settings, progress=progress)
    score = lambda d: depth_metrics(d, res.fs, skip_s=settings.settle_time, f_split=settings.band_split,  # noqa: E731
                                    order=settings.band_split_order, tail_s=tail_s)
    return TrialResult(seed=seed, speed_m_s=speed_m_s, length_m=length_m, passes=res,
                       true=score(res.depth_true_m), measured=score(res.depth_measured_m))
