"""The state feed of the operator page: the control loop's cycles in, JSON snapshots out.

A :class:`Sample` is what the page needs of one control cycle (a
:class:`~subsoil.hardware.loop.CycleRecord` flattened by :func:`sample_of` in the control thread: a
tuple of numbers and the cycle's NMEA sentences, cheap to make and to pickle). The
:class:`DisplayFeed` takes samples in with :meth:`~DisplayFeed.push`, an append to a bounded
:class:`collections.deque` (O(1), no lock of ours: CPython's deque append is atomic); when the page
falls behind by more than ``[feed] buffer`` seconds of cycles the oldest are dropped (counted), so the
writer never waits. :meth:`~DisplayFeed.drain`, at the push rate on the page's side, pops what arrived
and does all the work there — the live bulk density, the GNSS track, the strip chart's rows.

Bulk density is the map's own path (:mod:`subsoil.compaction.process`): the draught model's inverse
(:meth:`~subsoil.compaction.model.DraughtModel.bulk_density`) at the measured depth less the sinkage
correction of the mapping preset, moved to the reference depth by its depth gradient, and NaN where
the map's gates (:func:`~subsoil.compaction.clean.gate_mask`: speed, depth, draught) would leave the
sample out. It is the live reading of one sample, without the map's running median, IMU alignment or
outlier trim: the map made afterwards is the survey's result.

The track is the GNSS antenna's, from the GGA sentences the frames carry (parsed by
:func:`~subsoil.runlog.gnss.parse_nmea`), in metres east and north of the first fix in its UTM zone,
a point kept every ``track_spacing`` metres and coloured by the bulk density of its cycle.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .settings import FeedSettings

__all__ = ["DisplayFeed", "Sample", "sample_of", "CHART_COLUMNS", "tine_estimate"]

#: The strip chart's columns, one row per cycle (NaN is sent as null).
CHART_COLUMNS = ("t_s", "depth_m", "estimate_m", "setpoint_m", "command_v", "hitch_pct", "draught_n",
                 "bulk_density", "speed_m_s")


class Sample(NamedTuple):
    """One control cycle as the page sees it (SI units, NaN where absent)."""

    k: int
    t_s: float
    mode: str
    depth_m: float
    estimate_m: float  # the estimator's tine depth (NaN without one)
    setpoint_m: float
    command_v: float | None
    hitch_pct: float
    hitch_v: float
    draught_n: float
    moisture_pct: float
    speed_m_s: float
    saturated: bool
    gnss_fix_quality: int
    nmea: tuple[str, ...]
    faults: tuple[tuple[str, str, float], ...]  # the active faults: (kind, reason, raised at t_s)
    lost: int = 0  # cycles lost on the way to the page before this one (counted by the sender)


def sample_of(rec, estimate_m: float = math.nan, lost: int = 0) -> Sample:
    """The :class:`Sample` of a :class:`~subsoil.hardware.loop.CycleRecord` (control thread: a few microseconds)."""
    f = rec.frame
    return Sample(rec.k, rec.t_s, rec.mode, rec.depth_m, estimate_m, rec.setpoint_m, rec.command_v,
                  f.hitch_status_pct, f.hitch_position_v, f.draught_n, f.moisture_pct, f.speed_m_s, bool(f.saturated),
                  f.gnss_fix_quality, f.nmea, tuple((x.kind, x.reason, x.t_s) for x in rec.verdict.active), lost)


def tine_estimate(controller) -> Callable[[], float] | None:
    """A reader of the estimated tine depth (m) of a controller that runs an estimator, else None.

    Called by the control thread right after the cycle (a dot product of the estimator's state), so
    the estimate shown is that cycle's.
    """
    from ..controllers.lqg import EstimatorLoop  # noqa: PLC0415

    if not isinstance(controller, EstimatorLoop):
        return None

    def read() -> float:
        est = controller.estimator
        return math.nan if est is None else float(np.asarray(est.depth(), float).reshape(-1)[0])
    return read


@dataclass(frozen=True)
class _Compaction:
    """The map's model and gates (the draught model and the ``[processing]`` section of the mapping preset)."""

    model: Any
    processing: Any

    def bulk_density(self, draught_n, moisture_pct, depth_m, speed_m_s) -> np.ndarray:
        from ..compaction.clean import gate_mask  # noqa: PLC0415
        from ..compaction.process import N_PER_KN  # noqa: PLC0415

        p = self.processing
        d_used = np.asarray(depth_m, float) - p.depth_offset
        with np.errstate(invalid="ignore"):
            rho = self.model.bulk_density(np.asarray(draught_n, float) / N_PER_KN, moisture_pct, d_used)
            rho = rho - p.depth_gradient * (d_used - p.reference_depth)
            ok, _ = gate_mask(speed_m_s, d_used, p, draught_n)
        return np.where(ok & np.isfinite(rho), rho, np.nan)


def _num(x) -> float | None:
    """A JSON number, or null for NaN, infinity and None (JSON has no NaN)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


class DisplayFeed:
    """The samples of a run, turned into the page's messages (module docstring).

    Parameters
    ----------
    settings : FeedSettings
    rate_hz : float
        Control rate (Hz): sizes the buffer and the chart's history in cycles.
    model : DraughtModel
        Draught model of the live bulk density.
    processing : ProcessingParams
        The mapping preset's ``[processing]``: sinkage correction, reference depth, gates.
    info : dict, optional
        What the page shows about the run (backend, rate, controller, whether an estimator runs, ...),
        sent to every browser.
    """

    def __init__(self, settings: FeedSettings, rate_hz: float, *, model, processing, info: dict | None = None) -> None:
        self.settings = settings
        self.rate_hz = float(rate_hz)
        self._compaction = _Compaction(model, processing)
        self._queue: deque = deque(maxlen=max(int(math.ceil(settings.buffer * rate_hz)), 1))
        self._chart: deque = deque(maxlen=max(int(math.ceil(settings.history * rate_hz)), 1))
        self._track: list[list[float | None]] = []
        self._spacing = float(settings.track_spacing)
        self._transformer = None
        self._origin: tuple[float, float] | None = None
        self._last_fix: tuple[float, int] | None = None  # (t_s, GGA quality) of the newest fix
        self._latest: dict | None = None
        self.dropped = 0  # samples the feed's own buffer dropped (written by push only)
        self.cycles = 0
        self.info = {"columns": list(CHART_COLUMNS), "history_s": settings.history, "rate_hz": self.rate_hz,
                     "estimator": False, "model_source": model.source, **(info or {})}

    def push(self, sample: Sample) -> None:
        """Queue one sample (O(1), never blocks)."""
        q = self._queue
        if len(q) == q.maxlen:  # the append drops the oldest: the page loses a cycle, the writer does not wait
            self.dropped += 1
        q.append(sample)

    def drain(self) -> dict | None:
        """The update message of the samples queued since the last drain; None when none arrived."""
        batch: list[Sample] = []
        while True:
            try:
                batch.append(self._queue.popleft())
            except IndexError:
                break
        if not batch:
            return None
        self.cycles += len(batch)
        rho = self._compaction.bulk_density([c.draught_n for c in batch], [c.moisture_pct for c in batch],
                                            [c.depth_m for c in batch], [c.speed_m_s for c in batch])
        rows = []
        for c, density in zip(batch, rho):
            row = [_num(v) for v in (c.t_s, c.depth_m, c.estimate_m, c.setpoint_m, c.command_v, c.hitch_pct,
                                     c.draught_n, density, c.speed_m_s)]
            rows.append(row)
            self._chart.append(row)
        track = self._extend_track(batch, rho)
        self._latest = self._snapshot(batch[-1], float(rho[-1]))
        msg = {"type": "update", "cycles": rows, "latest": self._latest}
        if track is not None:
            msg.update(track)
        return msg

    def hello(self) -> dict:
        """The first message to a new browser: the run's info, the last minute, the whole track."""
        return {"type": "hello", "info": self.info, "cycles": list(self._chart), "track": list(self._track),
                "latest": self._latest}

    # --- internals ----------------------------------------------------------------------------
    def _snapshot(self, c: Sample, rho: float) -> dict:
        return {
            "k": c.k, "t_s": _num(c.t_s), "mode": c.mode, "depth_m": _num(c.depth_m), "estimate_m": _num(c.estimate_m),
            "setpoint_m": _num(c.setpoint_m), "command_v": _num(c.command_v), "hitch_pct": _num(c.hitch_pct),
            "hitch_v": _num(c.hitch_v), "draught_n": _num(c.draught_n), "moisture_pct": _num(c.moisture_pct),
            "bulk_density": _num(rho), "speed_m_s": _num(c.speed_m_s), "saturated": bool(c.saturated),
            "fix": self._fix(c), "faults": [{"kind": k, "reason": r, "t_s": _num(t)} for k, r, t in c.faults],
            "cycles": self.cycles, "dropped": self.dropped + c.lost,
        }

    def _fix(self, c: Sample) -> dict:
        from ..runlog.gnss import FIX_QUALITY  # noqa: PLC0415

        if self._last_fix is None:
            q = c.gnss_fix_quality  # a sensor source reports it without passing the sentences on
            if q is None or q < 0:
                return {"quality": None, "label": "no GNSS", "age_s": None}
            return {"quality": int(q), "label": FIX_QUALITY.get(int(q), f"quality {q}"), "age_s": None}
        t, q = self._last_fix
        age = c.t_s - t
        label = FIX_QUALITY.get(q, f"quality {q}")
        if age > self.settings.fix_timeout:
            label = f"lost ({age:.0f} s since the last fix)"
        return {"quality": q, "label": label, "age_s": _num(age)}

    def _extend_track(self, batch: list[Sample], rho) -> dict | None:
        from ..runlog.gnss import parse_nmea  # noqa: PLC0415

        rows = [(c.t_s, s) for c in batch for s in c.nmea]
        if not rows:
            return None
        fixes = parse_nmea(rows)
        if not len(fixes):
            return None
        if self._transformer is None:
            from pyproj import Transformer  # noqa: PLC0415

            from ..compaction.georef import utm_crs  # noqa: PLC0415

            crs = utm_crs(float(fixes.lat_deg[0]), float(fixes.lon_deg[0]))
            self._transformer = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        e, n = self._transformer.transform(fixes.lon_deg, fixes.lat_deg)
        e, n = np.atleast_1d(np.asarray(e, float)), np.atleast_1d(np.asarray(n, float))
        if self._origin is None:
            self._origin = (float(e[0]), float(n[0]))
        x, y = e - self._origin[0], n - self._origin[1]
        self._last_fix = (float(fixes.t_s[-1]), int(fixes.quality[-1]))
        # each fix takes the bulk density of the newest cycle at or before it
        t_cycles = np.array([c.t_s for c in batch])
        at = np.clip(np.searchsorted(t_cycles, fixes.t_s, side="right") - 1, 0, len(batch) - 1)
        new = []
        for xi, yi, i in zip(x, y, at):
            if self._track:
                px, py = self._track[-1][0], self._track[-1][1]
                if math.hypot(xi - px, yi - py) < self._spacing:
                    continue
            point = [round(float(xi), 3), round(float(yi), 3), _num(rho[i])]
            self._track.append(point)
            new.append(point)
        if len(self._track) > self.settings.track_points:
            # a long day: every second point goes and the spacing doubles, so memory stays bounded
            self._track = self._track[::2]
            self._spacing = max(2 * self._spacing, 1e-3)
            return {"track": list(self._track), "track_reset": True}
        return {"track": new, "track_reset": False}
