"""The one run-log format of subsoil: an SQLite file, its tables and their columns.

A run log is written by the real-time loop (``subsoil run``) and by the compaction survey, and read
by ``subsoil map`` and the replay backend. Version ``SCHEMA_VERSION`` has these tables:

``meta(key TEXT PRIMARY KEY, value TEXT)``
    ``format`` (always ``subsoil-runlog``), ``schema_version``, ``subsoil_version``, ``start_time``
    (ISO 8601 UTC), ``machine_preset``, ``controller`` (controller JSON or ``null``) and
    ``metadata`` (free-form JSON object).
``cycles``
    one row per control cycle, columns :data:`CYCLE_COLUMNS` (SI units; NULL where not measured,
    e.g. ``depth_true_m`` on a real tractor).
``nmea(t_s, sentence)``
    GNSS kept raw (one NMEA sentence per row, as received) and parsed when the log is read.
``faults(id, t_s, kind, reason, cleared_t_s)``
    every fault with the time it was raised and the time its cause cleared (NULL while active).
``events(t_s, kind, detail)``
    anything else worth knowing afterwards (mode changes, operator actions, start/stop); ``detail``
    is text or JSON.

``PRAGMA user_version`` holds the schema version too, so a reader can refuse a newer format before
touching any table. Times ``t_s`` are seconds since the start of the run on the loop's clock.
"""

from __future__ import annotations

__all__ = ["FORMAT", "SCHEMA_VERSION", "MODES", "CYCLE_COLUMNS", "CYCLE_TEXT", "TERM_COLUMNS", "SCHEMA_SQL"]

FORMAT = "subsoil-runlog"
#: 2: frame_pitch_rad, frame_heave_m (a frame IMU); 3: command_saturated and the PID terms term_p_v, term_i_v,
#: term_d_v, and term_ff_v (a set-point feed-forward) added within it. A log of an older version, or of 3
#: without term_ff_v, reads the columns added since as NULL.
SCHEMA_VERSION = 3

#: Operating modes a cycle can be in.
MODES = ("auto", "manual", "fault", "safe")

#: ``cycles`` columns in order, with their SQL types. Units are in the names.
CYCLE_COLUMNS: dict[str, str] = {
    "t_s": "REAL NOT NULL",
    "mode": "TEXT NOT NULL",
    "setpoint_depth_m": "REAL",
    "depth_measured_m": "REAL",
    "depth_true_m": "REAL",
    "lvdt_v": "REAL",
    "ultrasonic_m": "REAL",
    "command_v": "REAL",
    "hitch_status_pct": "REAL",
    "draught_n": "REAL",
    "moisture_pct": "REAL",
    "speed_m_s": "REAL",
    # the hitch's own limit flag (ISOBUS limit status, an end stop): 1 when the hitch reported a limit; the
    # anti-windup flag given to the controller. Not the command's saturation (command_saturated).
    "saturated": "INTEGER",
    "fault": "TEXT",
    "frame_pitch_rad": "REAL",  # frame IMU: pitch, points ahead of the tine rise by distance x pitch
    "frame_heave_m": "REAL",  # frame IMU: vertical displacement of the frame above the tine (m, up; any zero)
    # the controller's command was at its own limits (v_min or v_max) this cycle: 1 or 0 in auto, NULL in
    # the other modes (the command that went out was not the controller's)
    "command_saturated": "INTEGER",
    # the command's P, I and D terms (V; Controller.components), in auto; NULL for a law without them
    "term_p_v": "REAL",
    "term_i_v": "REAL",
    "term_d_v": "REAL",
    # the command's set-point feed-forward (V; a prescription followed with a PID), NULL without one
    "term_ff_v": "REAL",
}

#: Cycle column of each named term of :meth:`subsoil.controllers.base.Controller.components`.
TERM_COLUMNS = {"p": "term_p_v", "i": "term_i_v", "d": "term_d_v", "ff": "term_ff_v"}

#: Columns holding text rather than numbers.
CYCLE_TEXT = ("mode", "fault")

SCHEMA_SQL = f"""
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE cycles (id INTEGER PRIMARY KEY, {", ".join(f"{k} {t}" for k, t in CYCLE_COLUMNS.items())});
CREATE TABLE nmea (id INTEGER PRIMARY KEY, t_s REAL NOT NULL, sentence TEXT NOT NULL);
CREATE TABLE faults (id INTEGER PRIMARY KEY, t_s REAL NOT NULL, kind TEXT NOT NULL, reason TEXT NOT NULL,
                     cleared_t_s REAL);
CREATE TABLE events (id INTEGER PRIMARY KEY, t_s REAL NOT NULL, kind TEXT NOT NULL, detail TEXT);
PRAGMA user_version = {SCHEMA_VERSION};
"""
