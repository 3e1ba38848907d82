"""Design defaults (section tables of ``presets/design/default.toml``), read and validated once."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from ..config import build, param, read_preset

__all__ = ["DesignDefaults", "SpecDefaults", "AcceptanceDefaults", "PIDFDefaults", "SearchDefaults",
           "RuntimeDefaults", "load_design_defaults"]


@dataclass(frozen=True)
class SpecDefaults:
    settling_time: float = param("s", gt=0)
    overshoot: float = param("%", gt=0, lt=100)
    zeta_p: float = param("1", gt=0, lt=1)
    fs: float = param("Hz", gt=0)


@dataclass(frozen=True)
class AcceptanceDefaults:
    settling_time_rel: float = param("1", ge=0)
    overshoot_abs: float = param("%", ge=0)
    design_point_rel: float = param("1", ge=0, lt=0.5)
    slow_mode_amplitude: float = param("1", gt=0, le=1)


@dataclass(frozen=True)
class PIDFDefaults:
    sensor_bandwidth: float = param("Hz", gt=0)
    filter_corner_max_factor: float = param("1", ge=1)
    filter_corner_steps: int = param("1", gt=1)


@dataclass(frozen=True)
class SearchDefaults:
    zero_min_rel: float = param("1", gt=0)
    zero_max_rel: float = param("1", gt=0)
    zero_count: int = param("1", gt=1)
    point_steps: int = param("1", ge=0)


@dataclass(frozen=True)
class RuntimeDefaults:
    dt_rtol: float = param("1", gt=0, lt=0.5)


@dataclass(frozen=True)
class DesignDefaults:
    specs: SpecDefaults
    acceptance: AcceptanceDefaults
    pidf: PIDFDefaults
    search: SearchDefaults
    runtime: RuntimeDefaults


def _read(path: str | None) -> tuple[dict, str]:
    return read_preset("design", "default" if path is None else path)


@lru_cache(maxsize=8)
def load_design_defaults(path: str | None = None) -> DesignDefaults:
    """The shipped design defaults, or those of the TOML file ``path``."""
    table, where = _read(path)
    return build(DesignDefaults, table, where=where)
