"""The paper's field trials and the figures it reports (``presets/trials/paper.toml``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import build, param, read_preset
from ..errors import ConfigError
from .metrics import METRIC_NAMES

__all__ = ["TrialSpec", "PaperFigure", "FreeParameter", "load_paper_trials", "CONTROLLERS"]

CONTROLLERS = ("none", "p", "lead", "pid", "pidf")


@dataclass(frozen=True)
class PaperFigure:
    """One reported figure: a depth metric (m) of one controller, measured by the wheel."""

    controller: str
    metric: str
    value: float
    calibrate: bool
    note: str


@dataclass(frozen=True)
class FreeParameter:
    """A field-preset parameter the calibration may move: ``section.key`` within [min, max]."""

    section: str
    key: str
    low: float
    high: float
    note: str


@dataclass(frozen=True)
class _TrialTable:
    field: str = param("")
    speed: float = param("m/s", gt=0)
    length: float = param("m", gt=0)


@dataclass(frozen=True)
class TrialSpec:
    name: str
    field: str
    speed_m_s: float
    length_m: float
    figures: tuple[PaperFigure, ...]
    free: tuple[FreeParameter, ...] = ()

    def calibration_targets(self) -> dict[str, float]:
        return {f.metric: f.value for f in self.figures if f.calibrate}


def _figure(entry: dict, where: str) -> PaperFigure:
    known = {"controller", "metric", "value", "calibrate", "note"}
    if not isinstance(entry, dict) or set(entry) - known or not {"controller", "metric", "value"} <= set(entry):
        raise ConfigError(f"{where}: a figure has keys controller, metric, value[, calibrate, note]")
    if entry["controller"] not in CONTROLLERS:
        raise ConfigError(f"{where}: controller must be one of {', '.join(CONTROLLERS)}, got {entry['controller']!r}")
    if entry["metric"] not in METRIC_NAMES:
        raise ConfigError(f"{where}: metric must be one of {', '.join(METRIC_NAMES)}, got {entry['metric']!r}")
    value = entry["value"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ConfigError(f"{where}: figure value must be a depth range >= 0 m, got {value!r}")
    return PaperFigure(entry["controller"], entry["metric"], float(value), bool(entry.get("calibrate", False)),
                       str(entry.get("note", "")))


def _free(entry: dict, where: str) -> FreeParameter:
    if not isinstance(entry, dict) or set(entry) - {"key", "min", "max", "note"} or not {"key", "min", "max"} <= set(entry):
        raise ConfigError(f"{where}: a free parameter has keys key, min, max[, note]")
    section, _, key = str(entry["key"]).partition(".")
    lo, hi = entry["min"], entry["max"]
    if not key or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (lo, hi)) or not 0 < lo < hi:
        raise ConfigError(f"{where}: free parameter needs key 'section.name' and 0 < min < max, got {entry!r}")
    return FreeParameter(section, key, float(lo), float(hi), str(entry.get("note", "")))


def load_paper_trials() -> dict[str, TrialSpec]:
    """The shipped trials, by name."""
    table, where = read_preset("trials", "paper")
    out = {}
    for name, t in table.items():
        figures = tuple(_figure(e, f"{where} [{name}]") for e in t.get("figure", []))
        free = tuple(_free(e, f"{where} [{name}]") for e in t.get("free", []))
        body = build(_TrialTable, {k: v for k, v in t.items() if k not in ("figure", "free")}, where=where, section=name)
        spec = TrialSpec(name, body.field, body.speed, body.length, figures, free)
        if spec.calibration_targets() and len(free) != len(spec.calibration_targets()):
            raise ConfigError(f"{where} [{name}]: as many free parameters as calibration figures are needed")
        out[name] = spec
    return out
