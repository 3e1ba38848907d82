"""Crash-safe run logs (SQLite, WAL) and their export: the one run-log format of subsoil.

>>> from subsoil.runlog import RunLogWriter, RunLogReader
>>> with RunLogWriter("run.sqlite", meta={"machine_preset": "nh8160-subsoiler"}) as log:  # doctest: +SKIP
...     log.cycle(t_s=0.0, mode="auto", depth_measured_m=0.15, command_v=5.0)
>>> RunLogReader("run.sqlite").cycles()["depth_measured_m"]  # doctest: +SKIP
"""

from .export import FORMATS, export_log
from .gnss import GnssFixes, parse_nmea, place_cycles
from .reader import RunLogReader
from .schema import CYCLE_COLUMNS, MODES, SCHEMA_VERSION
from .writer import MAX_COMMIT_INTERVAL_S, RunLogWriter

__all__ = ["RunLogWriter", "RunLogReader", "export_log", "FORMATS", "CYCLE_COLUMNS", "MODES", "SCHEMA_VERSION",
           "MAX_COMMIT_INTERVAL_S", "GnssFixes", "parse_nmea", "place_cycles"]
