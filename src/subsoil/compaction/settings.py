"""The compaction presets: processing gates, kriging and the survey twin (``presets/compaction/*.toml``).

Read with :mod:`importlib.resources` and validated by :func:`subsoil.config.build`, like the machine and
field presets. A user passes a shipped name or a TOML path of their own.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import build, param, read_preset
from ..errors import ConfigError
from .kriging import KrigingParams

__all__ = ["ProcessingParams", "MappingSettings", "load_mapping_settings", "read_compaction_preset"]


@dataclass(frozen=True)
class ProcessingParams:
    """Section ``[processing]``: from logged cycles to bulk-density samples at the reference depth."""

    reference_depth: float = param("m", gt=0, doc="depth the map is made for")
    depth_offset: float = param("m", doc="sinkage correction subtracted from the measured depth when the "
                                         "log has no depth checks")
    depth_median_length: float = param("m", ge=0, doc="track length of the running median of the measured depth "
                                                      "(0: none); see subsoil.compaction.depth")
    align_to_tine: bool = param("", doc="with a frame IMU in the log, move the wheel's reading to the tine "
                                        "(subsoil.compaction.align)")
    heave_drift_from_gnss: bool = param("", doc="when aligning, take the IMU heave's drift rate out per track "
                                                "against the GGA altitude (subsoil.compaction.align)")
    heave_drift_min_track: float = param("s", ge=0, doc="shorter tracks keep their heave drift (the altitude "
                                                       "noise in a short fit costs more than the drift)")
    depth_smoothing_lag: float = param("s", ge=0, doc="lag of the fixed-lag smoother of the estimated tine depth "
                                                      "(subsoil.estimation.smoother)")
    depth_gradient: float = param("Mg/m^3/m", doc="bulk-density change per metre deeper (depth correction)")
    antenna_to_tine: float = param("m", doc="tine distance behind the GNSS antenna along the heading")
    min_speed: float = param("m/s", ge=0)
    max_speed: float = param("m/s", gt=0)
    min_draught: float = param("N", ge=0, doc="less draught: tine out of the soil or model below its range")
    min_depth: float = param("m", ge=0)
    max_depth: float = param("m", gt=0)
    trim_sd: float = param("1", gt=0, doc="outlier trim in standard deviations")
    thin_spacing: float = param("m", ge=0, doc="least track distance between kept samples")
    max_gnss_gap: float = param("s", gt=0)
    max_hdop: float = param("1", gt=0)
    heading_window: float = param("s", gt=0)
    resolution: float = param("m", gt=0, doc="default map cell size")
    core_match_distance: float = param("m", gt=0, doc="farthest a core may be from the sample it is paired with")
    calibration_folds: int = param("1", ge=2, doc="k of the k-fold cross-validation of a calibration")

    def __post_init__(self) -> None:
        if not self.min_speed < self.max_speed:
            raise ConfigError("processing: need min_speed < max_speed")
        if not self.min_depth < self.max_depth:
            raise ConfigError("processing: need min_depth < max_depth")


@dataclass(frozen=True)
class MappingSettings:
    processing: ProcessingParams
    kriging: KrigingParams


def read_compaction_preset(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    """Table and display name of a compaction preset (shipped name or TOML path)."""
    return read_preset("compaction", name_or_path)


def load_mapping_settings(name_or_path: str | Path = "mapping") -> MappingSettings:
    """Processing and kriging settings (default the shipped ``mapping`` preset)."""
    table, where = read_compaction_preset(name_or_path)
    return build(MappingSettings, table, where=where)
