"""Real-time settings: loop timing, safety limits, ISOBUS mapping and log durability.

Read from ``presets/realtime/<name>.toml`` (shipped) or a TOML file of the user's, one schema
dataclass per section, validated by :func:`subsoil.config.build`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..config import build, param, read_preset
from ..controllers.safety import SafetySettings  # the supervisor's own schema; re-exported here
from ..errors import ConfigError
from ..runlog.settings import LogSettings  # the run log's own schema; re-exported here
from .j1939 import Name, NameFilter

__all__ = ["LoopSettings", "SafetySettings", "IsobusSettings", "SimTractorSettings", "AnalogSettings", "LogSettings", "SimRunSettings",
           "RealtimeSettings", "load_realtime", "DEFAULT_REALTIME"]

DEFAULT_REALTIME = "default"


@dataclass(frozen=True)
class LoopSettings:
    """Section ``[loop]``."""

    rate: float = param("Hz", gt=0, doc="control rate")
    busy_wait: float = param("s", ge=0, doc="final part of each wait spent spinning instead of sleeping")
    setpoint_depth: float = param("m", gt=0, doc="working depth set point")
    realtime_priority: int = param("1", ge=0, le=99, doc="SCHED_FIFO priority asked for on Linux; 0: do not ask")
    gc_slack: float = param("s", ge=0, doc="collect garbage only after a cycle leaving this much time; 0: automatic GC")
    gc_full_every: int = param("cycles", ge=1, doc="full collection at most this often (in slack)")


@dataclass(frozen=True)
class SimTractorSettings:
    """Section ``[isobus.sim_tractor]``: who the simulated tractor ECU is on the bus."""

    preferred_address: int = param("1", ge=0, le=253, doc="address the simulated tractor ECU claims")
    name: Name


@dataclass(frozen=True)
class IsobusSettings:
    """Section ``[isobus]``: network management (ISO 11783-5), timing and the volts <-> hitch percent mapping.

    ``name`` is our NAME (``[isobus.name]``); ``tractor`` the NAME fields that identify the tractor
    ECU among the CFs that claimed an address (``[isobus.tractor]``).
    """

    command_period: float = param("s", gt=0, doc="period of the Rear Hitch Command")
    command_early: float = param("s", ge=0, doc="how much sooner than command_period the loop's write may send")
    bitrate: int = param("bit/s", gt=0, doc="CAN bit rate an adapter is opened at (ISO 11783-2)")
    status_timeout: float = param("s", gt=0, doc="oldest usable Rear Hitch Status")
    connect_timeout: float = param("s", gt=0, doc="longest wait at start for our claim, the tractor's and a status")
    preferred_address: int = param("1", ge=0, le=253, doc="J1939 source address we claim first")
    address_first: int = param("1", ge=0, le=253, doc="first address a self-configurable claim may move to")
    address_last: int = param("1", ge=0, le=253, doc="last address a self-configurable claim may move to")
    claim_wait: float = param("s", ge=0, doc="silence after a claim before normal traffic")
    cannot_claim_delay: float = param("s", ge=0, doc="longest pseudo-random delay before a Cannot Claim")
    priority: int = param("1", ge=0, le=7, doc="J1939 priority of hitch messages")
    volts_at_0_pct: float = param("V", doc="set-point volts at hitch position 0 %")
    volts_at_100_pct: float = param("V", doc="set-point volts at hitch position 100 %")
    name: Name
    tractor: NameFilter
    sim_tractor: SimTractorSettings

    def __post_init__(self) -> None:
        if self.command_early >= self.command_period:
            raise ConfigError(f"isobus: command_early ({self.command_early:g} s) must be shorter than "
                              f"command_period ({self.command_period:g} s)")
        if self.volts_at_0_pct == self.volts_at_100_pct:
            raise ConfigError("isobus: volts_at_0_pct and volts_at_100_pct must differ")
        if self.address_first > self.address_last:
            raise ConfigError(f"isobus: need address_first <= address_last, got {self.address_first}, "
                              f"{self.address_last}")

    @property
    def loop_send_gap(self) -> float:
        """Shortest time after a command that the loop's write sends the next one (s)."""
        return self.command_period - self.command_early

    @property
    def repeat_gap(self) -> float:
        """Time without a send after which the held command is repeated (s)."""
        return self.command_period + self.command_early


@dataclass(frozen=True)
class AnalogSettings:
    """Section ``[analog]``: the IIO DAC of the analogue valve backend and the volts it writes.

    The DAC writes ``offset + volts_per_command_volt * command`` (the command in V of the set-point
    scale), clamped to ``output_min .. output_max`` (:mod:`subsoil.hardware.analog`).
    """

    root: str = param("", doc="directory of the IIO devices (normally /sys/bus/iio/devices)")
    device: str = param("", doc="the DAC's device directory (iio:deviceN) or name")
    channel: int = param("1", ge=0, doc="K of out_voltageK_raw")
    volts_per_command_volt: float = param("V/V", gt=0, doc="DAC volts per volt of hitch command")
    offset: float = param("V", doc="DAC volts at a command of 0 V")
    output_min: float = param("V", doc="lowest DAC output written")
    output_max: float = param("V", doc="highest DAC output written")
    end_stop_margin: float = param("V", ge=0, doc="hitch position this close to an end stop is saturated")

    def __post_init__(self) -> None:
        if not self.output_min < self.output_max:
            raise ConfigError(f"analog: need output_min < output_max, got {self.output_min:g}, {self.output_max:g}")


@dataclass(frozen=True)
class SimRunSettings:
    """Section ``[sim]``: what ``subsoil run`` uses for the simulated machines."""

    speed: float = param("m/s", gt=0, doc="forward speed of a sim run")
    lvdt_noise: float = param("V", ge=0, doc="LVDT noise of the flat-ground virtual tractor")
    gnss_rate: float = param("Hz", gt=0, doc="GNSS fixes per second on the simulated pass")
    gnss_noise: float = param("m", ge=0, doc="rms horizontal noise of each fix, per axis")
    gnss_vertical_noise: float = param("m", ge=0, doc="rms altitude noise of each fix")
    origin_altitude: float = param("m", doc="altitude of the antenna at the pass start (GGA)")
    origin_lat: float = param("deg", ge=-80, le=84, doc="latitude of the pass start (UTM range)")
    origin_lon: float = param("deg", ge=-180, le=180, doc="longitude of the pass start")
    heading: float = param("deg", ge=0, lt=360, doc="pass direction, clockwise from north")


@dataclass(frozen=True)
class RealtimeSettings:
    """Everything a realtime preset holds."""

    loop: LoopSettings
    safety: SafetySettings
    isobus: IsobusSettings
    analog: AnalogSettings
    log: LogSettings
    sim: SimRunSettings


def load_realtime(name_or_path: str | Path = DEFAULT_REALTIME) -> RealtimeSettings:
    """Load a realtime preset by shipped name or TOML path."""
    table, where = read_preset("realtime", name_or_path)
    return build(RealtimeSettings, table, where=where)
