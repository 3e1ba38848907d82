"""Settings of the simulator (``presets/simulation/*.toml``), validated like every preset."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..config import build, param, read_preset
from ..errors import ConfigError

__all__ = ["SimSettings", "load_sim_settings"]


@dataclass(frozen=True)
class SimSettings:
    """Section ``[simulation]``."""

    plant_rate: float = param("Hz", gt=0)
    control_rate: float = param("Hz", gt=0)
    computation_delay: int = param("samples", ge=0, le=10)
    setpoint_depth: float = param("m", gt=0, lt=1)
    settle_time: float = param("s", ge=0)
    band_split: float = param("Hz", gt=0)
    band_split_order: int = param("1", ge=1, le=8)
    runs: int = param("1", ge=1)
    noise_buffer: int = param("samples", ge=16)
    soil_spacing: float = param("m", gt=0)

    def __post_init__(self) -> None:
        ratio = self.plant_rate / self.control_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError("simulation: plant_rate must be a whole multiple of control_rate")

    @property
    def steps_per_control(self) -> int:
        return round(self.plant_rate / self.control_rate)


def load_sim_settings(name_or_path: str | Path = "default") -> SimSettings:
    """Shipped defaults (``presets/simulation/default.toml``), or a user's TOML with ``[simulation]``."""
    table, where = read_preset("simulation", name_or_path)
    if "simulation" not in table:
        raise ConfigError(f"{where}: missing section '[simulation]'")
    return build(SimSettings, table["simulation"], where=where, section="simulation")
