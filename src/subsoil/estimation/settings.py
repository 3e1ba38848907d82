"""Settings of the tine-depth estimator and the LQG design (``presets/estimation/*.toml``).

Besides ``[estimation]`` and ``[lqg]`` a preset may hold, per field preset, the wheel's error as it was
identified on that field (``[wheel_error.<field preset>]``, :class:`WheelErrorParams`): the pendulum
wheel's reading differs from the ground under it by what it bridges, the clods and stubble it rolls on
and its sinkage, an error correlated along the pass over a length that depends on the field (tenths of
a metre under maize stubble, a clod's size on a cloddy field). :func:`load_estimation` given a field
name returns the settings with that field's table, or without one (the white ``wheel_noise``) when the
preset has none for it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from ..config import build, param, read_preset, suggestion
from ..errors import ConfigError

__all__ = ["SENSOR_NAMES", "DEPTH_SENSORS", "GROUND_MODELS", "REAR_TYRE_TRACKS", "WheelErrorParams", "WheelErrorMA", "EstimationParams", "LqgParams",
           "load_estimation", "load_lqg_params"]

#: Inputs the estimator can take, besides the valve command it always has.
SENSOR_NAMES = ("wheel", "ultrasonic", "hitch", "imu", "gnss")
#: The inputs that read the ground: at least one is needed for the tine's depth to be observable.
DEPTH_SENSORS = ("wheel", "ultrasonic")
#: Ground models of the estimator (:func:`subsoil.estimation.model.ground_shaping`): the field's
#: ISO 8608 spectrum over its band, or the random walk matched to it at ``ground_match_frequency``.
GROUND_MODELS = ("spectrum", "random_walk")
#: The rear tyre's track in the estimator's model: the front tyre's (it runs in it, a wheelbase later) or
#: a track difference of its own, independent of the front's.
REAR_TYRE_TRACKS = ("front", "own")


@dataclass(frozen=True)
class WheelErrorParams:
    """Section ``[wheel_error.<field>]``: the wheel's depth reading minus the ground under it, as a
    Gauss-Markov process in distance (``order`` first-order lags of correlation length ``length`` in
    series, standard deviation ``sd``) plus white noise of ``white_sd`` per reading."""

    sd: float = param("m", gt=0, doc="standard deviation of the correlated part")
    length: float = param("m", gt=0, doc="correlation length of each of its first-order lags")
    order: int = param("1", ge=1, le=2, doc="first-order lags in series (2: a smooth error)")
    white_sd: float = param("m", gt=0, doc="white part per reading")

    def describe(self) -> str:
        return f"{1e3 * self.sd:.2f} mm over {self.order} x {self.length:g} m lags"


@dataclass(frozen=True)
class WheelErrorMA:
    """Section ``[wheel_error.<field>]`` with an ``autocovariance``: the wheel's depth reading minus the
    ground under it as a moving average in distance whose autocovariance at lags ``0, lag_spacing, 2
    lag_spacing, ...`` is the identified one (lag-windowed), plus white noise of ``white_sd``."""

    autocovariance: tuple[float, ...] = param("m^2", doc="of the correlated part, lag 0 first")
    lag_spacing: float = param("m", gt=0, le=1.0, doc="distance between its lags (the identification's sampling)")
    white_sd: float = param("m", gt=0, doc="white part per reading")
    ground_weights: tuple[float, ...] = param("1", doc="of the ground lag_spacing apart about the wheel's point "
                                                       "in its reading, an odd number centred there")

    def __post_init__(self) -> None:
        if len(self.ground_weights) % 2 != 1:
            raise ConfigError("wheel_error: 'ground_weights' needs an odd number of weights, centred on the wheel's point")
        if not 0.5 <= sum(self.ground_weights) <= 1.5:  # the wheel reads the ground: about all of it
            raise ConfigError(f"wheel_error: 'ground_weights' sum to {sum(self.ground_weights):g}; the wheel reads "
                              "the ground under it, so they sum to about 1 (0.5-1.5)")
        acov = self.autocovariance
        if len(acov) < 2 or not acov[0] > 0 or any(abs(c) > acov[0] for c in acov[1:]):
            raise ConfigError("wheel_error: 'autocovariance' needs lag 0 > 0 and at least one more lag, none "
                              "larger in size than lag 0")

    def describe(self) -> str:
        return (f"{1e3 * self.autocovariance[0] ** 0.5:.2f} mm, a moving average over "
                f"{self.lag_spacing * (len(self.autocovariance) - 1):.2f} m")


@dataclass(frozen=True)
class EstimationParams:
    """Section ``[estimation]``: what the Kalman filter assumes of the field and the sensors."""

    ground_model: str = param("", choices=GROUND_MODELS, doc="the ground ahead: the field's ISO 8608 spectrum "
                                                             "by shaping stages, or a random walk matched at one frequency")
    ground_stages: int = param("1", ge=1, le=8, doc="first-order stages of the ground's slope (spectrum model)")
    tyre_coherence_reach: float = param("m", gt=0, doc="ground either side of an axle that shares the tyre's track (spectrum model)")
    ground_match_frequency: float = param("Hz", gt=0, doc="the random-walk model matches the ISO 8608 PSD here")
    ground_leak_length: float = param("m", gt=0, doc="length over which the random-walk ground and its tracks revert to their mean")
    rear_tyre_track: str = param("", choices=REAR_TYRE_TRACKS, doc="the rear tyre's track: the front one's, a "
                                                                    "wheelbase later, or one of its own")
    track_ruts: bool = param("", doc="the tyre tracks' own part carries the field preset's ruts (their PSD)")
    track_sd: float = param("m", gt=0, doc="difference of a tyre's track from the tine's line")
    track_length: float = param("m", gt=0, doc="its correlation length along the pass")
    wheel_noise: float = param("m", gt=0, doc="wheel depth reading vs the soil the tine meets")
    ultrasonic_noise: float = param("m", gt=0, doc="ultrasonic depth reading on clean soil")
    hitch_position_noise: float = param("V", gt=0, doc="lower-link position feedback")
    gnss_altitude_noise: float = param("m", gt=0, doc="GNSS altitude per fix")
    soil_force_length: float = param("m", gt=0, doc="length over which the vertical soil force reverts to its mean")
    soil_force_walk: float = param("N/m^0.5", gt=0, doc="random-walk rate of the vertical soil force along the pass")
    initial_force_sd: float = param("N", gt=0, doc="vertical soil force at the start, about the model's")
    initial_depth_sd: float = param("m", gt=0, doc="ground between sensors and tine at the start")
    initial_hitch_sd: float = param("V", gt=0, doc="hitch position at the start")
    inputs: tuple[str, ...] = param("", choices=SENSOR_NAMES, doc="the sensors the LQG of a trial reads")
    #: the wheel's identified error on the field the settings were loaded for (None: white ``wheel_noise``)
    wheel_error: WheelErrorParams | WheelErrorMA | None = None
    #: the field preset ``wheel_error`` was identified on
    field: str | None = None

    def __post_init__(self) -> None:
        if not any(s in DEPTH_SENSORS for s in self.inputs):
            raise ConfigError(f"estimation: 'inputs' must name a depth sensor ({' or '.join(DEPTH_SENSORS)}): "
                              f"without one the tine's depth is not observable")


@dataclass(frozen=True)
class LqgParams:
    """Section ``[lqg]``: the cost's weights and the bound curve's sweep."""

    speed_weight: float = param("s^2", gt=0, doc="rho in sum(depth error^2 + rho tool speed^2 + eps u^2)")
    command_weight: float = param("m^2/V^2", gt=0, doc="eps: regularising cost of the command about nominal")
    integral_weight: float = param("1/s^2", gt=0, doc="w_i: cost of the depth error's integral (LQI)")
    preview_horizon: float = param("s", gt=0, doc="ground known this far ahead for the non-causal limit")
    sweep_min: float = param("s^2", gt=0, doc="smallest speed weight of the bound curve")
    sweep_max: float = param("s^2", gt=0, doc="largest speed weight of the bound curve")
    sweep_points: int = param("1", ge=2, le=200, doc="speed weights on the bound curve")

    def __post_init__(self) -> None:
        if not self.sweep_min < self.sweep_max:
            raise ConfigError("lqg: need sweep_min < sweep_max")


def _section(cls, name: str, name_or_path: str | Path):
    table, where = read_preset("estimation", name_or_path)
    if name not in table:
        raise ConfigError(f"{where}: missing section '[{name}]'")
    return build(cls, table[name], where=where, section=name)


#: the tables of an estimation preset
_TABLES = ("estimation", "wheel_error", "lqg")


def load_estimation(name_or_path: str | Path = "default", field: str | None = None) -> EstimationParams:
    """Shipped defaults (``presets/estimation/default.toml``) or a user's TOML with ``[estimation]``;
    with ``field`` (a field preset's name) the wheel's error identified on that field, if the preset has
    a ``[wheel_error.<field>]`` table (module docstring)."""
    params = _section(EstimationParams, "estimation", name_or_path)
    table, where = read_preset("estimation", name_or_path)
    unknown = sorted(set(table) - set(_TABLES))
    if unknown:  # a misspelt table would leave the wheel's error out without a word
        raise ConfigError(f"{where}: unknown section '[{unknown[0]}]'{suggestion(unknown[0], list(_TABLES))}")
    errors = table.get("wheel_error", {})
    if not isinstance(errors, dict) or not all(isinstance(v, dict) for v in errors.values()):
        raise ConfigError(f"{where}: 'wheel_error' must hold one table per field preset, [wheel_error.<field>]")
    # every field's table is checked, so a bad one is found whichever field is driven; an identified
    # autocovariance is a moving average (WheelErrorMA), else Gauss-Markov lags (WheelErrorParams)
    wheel = {k: build(WheelErrorMA if "autocovariance" in v else WheelErrorParams, v, where=where,
                      section=f"wheel_error.{k}") for k, v in errors.items()}
    if field is None:
        return params
    name = Path(str(field)).stem if str(field).endswith(".toml") else str(field)
    return dataclasses.replace(params, wheel_error=wheel.get(name), field=name)


def load_lqg_params(name_or_path: str | Path = "default") -> LqgParams:
    """Shipped defaults or a user's TOML with ``[lqg]``."""
    return _section(LqgParams, "lqg", name_or_path)
