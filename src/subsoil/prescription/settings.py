"""The prescription preset (``presets/prescription/*.toml``): criterion, working depths, smoothing.

The criterion is a bulk density from the literature for the soil's texture, not a number of ours:
``[textures.<name>]`` holds the root-growth densities of the USDA-NRCS (2008) Soil Quality Indicator
sheet *Bulk Density* (ideal below, may affect root growth, restricts root growth), and ``[criterion]``
picks the texture, which of the two limits, and the exceedance probability asked of the map. Read with
:func:`subsoil.config.build`, like every preset.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from ..config import build, param, read_preset
from ..errors import ConfigError

__all__ = ["RootGrowthDensity", "Textures", "CriterionParams", "DepthParams", "SmoothingParams", "FollowParams",
           "PrescriptionSettings", "load_prescription_settings", "TRAVEL", "LIMITS", "TEXTURES"]

#: Directions of travel the zones are smoothed along: the map's rows or its columns.
TRAVEL = ("east-west", "north-south")
#: Which root-growth density of the texture is the limit.
LIMITS = ("affect", "restrict")


@dataclass(frozen=True)
class RootGrowthDensity:
    """One texture's row of the USDA-NRCS (2008) table [Mg m^-3]."""

    ideal: float = param("Mg/m^3", gt=0, doc="ideal for plant growth below this")
    affect: float = param("Mg/m^3", gt=0, doc="may affect root growth")
    restrict: float = param("Mg/m^3", gt=0, doc="restricts root growth above this")

    def __post_init__(self) -> None:
        if not self.ideal < self.affect < self.restrict:
            raise ConfigError(f"root-growth densities must rise ideal < affect < restrict, got "
                              f"{self.ideal:g}, {self.affect:g}, {self.restrict:g}")


@dataclass(frozen=True)
class Textures:
    """Section ``[textures]``: the table's rows, by texture group."""

    sands_loamy_sands: RootGrowthDensity
    sandy_loams_loams: RootGrowthDensity
    sandy_clay_loams_loams_clay_loams: RootGrowthDensity
    silts_silt_loams: RootGrowthDensity
    silt_loams_silty_clay_loams: RootGrowthDensity
    sandy_clays_silty_clays_clay_loams: RootGrowthDensity
    clays: RootGrowthDensity


#: Texture names a preset's ``[criterion] texture`` (and ``--texture``) may take.
TEXTURES = tuple(f.name for f in dataclasses.fields(Textures))


@dataclass(frozen=True)
class CriterionParams:
    """Section ``[criterion]``."""

    texture: str = param("", choices=TEXTURES)
    limit: str = param("", choices=LIMITS)
    probability: float = param("1", gt=0, lt=1, doc="exceedance probability a cell needs to be loosened")


@dataclass(frozen=True)
class DepthParams:
    """Section ``[depths]``."""

    working: tuple[float, ...] = param("m", gt=0, doc="working depths to choose from")
    below_layer: float = param("m", ge=0, doc="how far below the deepest compacted map depth the tine works")
    idle: float = param("m", gt=0, doc="depth between zones (loosens nothing)")

    def __post_init__(self) -> None:
        if not self.working or list(self.working) != sorted(set(self.working)):
            raise ConfigError("depths: 'working' must list depths once each, shallowest first")
        if not self.idle < self.working[0]:
            raise ConfigError(f"depths: idle {self.idle:g} m must be shallower than the shallowest working depth "
                              f"{self.working[0]:g} m")


@dataclass(frozen=True)
class SmoothingParams:
    """Section ``[smoothing]``."""

    travel: str = param("", choices=TRAVEL)
    min_zone_length: float = param("m", gt=0)
    speed: float = param("m/s", gt=0, doc="working speed")
    ramp_fraction: float = param("1", gt=0, le=1, doc="share of the hitch's max_tool_speed the set point ramps at")


@dataclass(frozen=True)
class FollowParams:
    """Section ``[follow]``: following a prescription in ``subsoil run``."""

    antenna_to_tine: float = param("m", doc="GNSS antenna ahead of the tine along the heading")
    ramp_acceleration: float = param("m/s^2", gt=0, doc="largest acceleration of the set point on a ramp")


@dataclass(frozen=True)
class PrescriptionSettings:
    criterion: CriterionParams
    textures: Textures
    depths: DepthParams
    smoothing: SmoothingParams
    follow: FollowParams

    def limit_density(self, texture: str | None = None, limit: str | None = None) -> float:
        """The criterion's bulk density [Mg m^-3] for ``texture`` and ``limit`` (default the preset's)."""
        row = getattr(self.textures, texture or self.criterion.texture)
        return float(getattr(row, limit or self.criterion.limit))


def load_prescription_settings(name_or_path: str | Path = "default") -> PrescriptionSettings:
    """The prescription preset (a shipped name or a TOML path; default the shipped ``default``)."""
    table, where = read_preset("prescription", name_or_path)
    return build(PrescriptionSettings, table, where=where)
