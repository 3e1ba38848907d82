"""From a log to bulk-density samples at the reference depth: read, georeference, invert, clean.

Two log formats are read:

- the subsoil run log (SQLite, :mod:`subsoil.runlog`): cycles with ``draught_n``, ``moisture_pct``,
  ``depth_measured_m``, ``setpoint_depth_m``, ``speed_m_s``, ...; GNSS as raw NMEA sentences;
- a plain CSV from another logger, one row per sample, header with (at least) the columns of
  :data:`CSV_REQUIRED` and optionally :data:`CSV_OPTIONAL` (units in the names)::

      t_s,lat_deg,lon_deg,depth_m,draught_n,moisture_pct[,speed_m_s,fix_quality,hdop,altitude_m,
          setpoint_depth_m,depth_check_m,frame_pitch_rad,frame_heave_m]

The measured depth first goes through a running median over ``[processing] depth_median_length`` of
track (:mod:`subsoil.compaction.depth`: it removes the short jumps of the wheel over stalk remnants
and clods), then the sinkage correction is subtracted. Bulk density at that depth comes from inverting
the draught model; it is corrected to the
reference depth along the assumed linear profile ``rho_ref = rho(d) - g (d - d_ref)``. With
``depth_source="setpoint"`` the logged depth is ignored and the set depth is assumed (what a survey
without a depth sensor would do; case (a) of the paper's point). With ``depth_source="smoothed"`` the
depth is the tine-depth estimator's, smoothed after the pass (:mod:`subsoil.estimation.smoother`;
the ``depth_smoothed_m`` of a simulated survey's records), with the sinkage correction as for the
measured depth.

Bad records (malformed NMEA, GNSS gaps, NaN or unparsable values) are skipped and counted; the counts
go into :attr:`Samples.counts` and one warning line (:meth:`Samples.warning`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from pyproj import CRS

from ..csvtable import existing_file, read_table
from ..errors import DataError
from .align import heave_without_drift, tine_depth
from .clean import gate_mask, thin_windows, trim_mask, window_means
from .depth import fix_speed_m_s, median_window_samples, running_median_depth, track_distance, track_ids
from .georef import from_utm, place_tine
from .model import N_PER_KN, DraughtModel
from ..runlog.gnss import GnssFixes, NmeaCounts, parse_nmea
from .settings import ProcessingParams

__all__ = ["CSV_REQUIRED", "CSV_OPTIONAL", "CompactionLog", "read_log", "Samples", "process_log",
           "DEPTH_SOURCES", "sinkage_offset", "depth_checks_from_events", "filtered_depth", "measured_depth",
           "has_frame_imu", "IMU_COLUMNS", "MeasuredDepth"]

CSV_REQUIRED = ("t_s", "lat_deg", "lon_deg", "depth_m", "draught_n", "moisture_pct")
CSV_OPTIONAL = ("speed_m_s", "fix_quality", "hdop", "altitude_m", "setpoint_depth_m", "depth_check_m",
                "frame_pitch_rad", "frame_heave_m")
IMU_COLUMNS = ("frame_pitch_rad", "frame_heave_m")
DEPTH_SOURCES = ("measured", "setpoint", "smoothed")
_SQLITE_MAGIC = b"SQLite format 3\x00"
_RUNLOG_SUFFIXES = (".sqlite", ".sqlite3", ".db")
# run-log cycle columns carried into the samples (every logged number)
_RUNLOG_COLUMNS = ("t_s", "setpoint_depth_m", "depth_measured_m", "depth_true_m", "lvdt_v", "ultrasonic_m",
                   "command_v", "hitch_status_pct", "draught_n", "moisture_pct", "speed_m_s", "saturated",
                   *IMU_COLUMNS)


@dataclass(frozen=True)
class CompactionLog:
    """A log as arrays: ``cycles`` (name -> (n,) float array, depth in ``depth_measured_m``) and GNSS."""

    path: str
    kind: str  # "runlog" or "csv"
    cycles: dict
    fixes: GnssFixes
    malformed_rows: int = 0
    meta: dict = field(default_factory=dict)
    depth_checks: tuple = ()  # (t_s, true tine depth read by a spade check [m])


_DEPTH_STEP_M = 1e-3  # numerical step of the depth sensitivity (not a physical quantity)


def _fixes_from_rows(t, lat, lon, quality, hdop, altitude) -> GnssFixes:
    ok = np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon) & (quality != 0)
    nan = np.full(int(ok.sum()), np.nan)
    return GnssFixes(t[ok], lat[ok], lon[ok], np.where(np.isfinite(quality[ok]), quality[ok], 1).astype(int),
                     hdop[ok], nan, altitude[ok], nan.copy(), nan.copy(),
                     NmeaCounts(gga=int(ok.sum()), no_fix=int((~ok & np.isfinite(t)).sum())))


def _read_csv(path: Path) -> CompactionLog:
    # a serial glitch in one record must cost that record only: its bytes fail the number parse below
    header, lines = read_table(path, what="log", columns=CSV_REQUIRED, undecodable="keep")
    rows = [row for _, row in lines]
    missing = [c for c in CSV_REQUIRED if c not in header]
    if missing:
        raise DataError(f"{path}: CSV log lacks column '{missing[0]}' (needs {', '.join(CSV_REQUIRED)})")
    cols = [c for c in CSV_REQUIRED + CSV_OPTIONAL if c in header]
    where = [header.index(c) for c in cols]
    data = np.full((len(rows), len(cols)), np.nan)
    bad = np.zeros(len(rows), bool)
    for i, row in enumerate(rows):
        try:
            data[i] = [float(row[j]) if row[j].strip() else np.nan for j in where]
        except (ValueError, IndexError):
            bad[i] = True
    data = data[~bad]
    c = {name: data[:, k] for k, name in enumerate(cols)}
    n = data.shape[0]
    quality = c.get("fix_quality", np.ones(n))
    hdop = c.get("hdop", np.full(n, np.nan))
    fixes = _fixes_from_rows(c["t_s"], c["lat_deg"], c["lon_deg"], quality, hdop, c.get("altitude_m", np.full(n, np.nan)))
    cycles = {"t_s": c["t_s"], "depth_measured_m": c["depth_m"], "draught_n": c["draught_n"],
              "moisture_pct": c["moisture_pct"], "speed_m_s": c.get("speed_m_s", np.full(n, np.nan)),
              "setpoint_depth_m": c.get("setpoint_depth_m", np.full(n, np.nan)),
              **{k: c[k] for k in IMU_COLUMNS if k in c}}  # a frame IMU, when the logger has one
    check = c.get("depth_check_m", np.full(n, np.nan))
    checks = tuple((float(t), float(d)) for t, d in zip(c["t_s"], check) if np.isfinite(t) and np.isfinite(d))
    return CompactionLog(str(path), "csv", cycles, fixes, int(bad.sum()), {}, checks)


def _read_runlog(path: Path) -> CompactionLog:
    from ..runlog import RunLogReader  # noqa: PLC0415

    with RunLogReader(path) as log:
        if log.wal_note:  # "no cycles" would hide where they are
            raise DataError(f"{path}: {log.wal_note}")
        cyc = log.cycles(list(_RUNLOG_COLUMNS))
        fixes = parse_nmea(log.nmea())
        if log.nmea_undecodable:  # bytes that are not text: malformed lines, like a bad checksum
            fixes = dataclasses.replace(fixes, counts=dataclasses.replace(
                fixes.counts, malformed=fixes.counts.malformed + log.nmea_undecodable))
        meta = dict(log.meta)
        checks = depth_checks_from_events(log.events())
    return CompactionLog(str(path), "runlog", cyc, fixes, 0, meta, checks)


def depth_checks_from_events(events) -> tuple:
    """``(t_s, depth_m)`` of the ``depth_check`` events of a run log (detail ``{"depth_m": ...}``)."""
    out = []
    for ev in events:
        if ev.get("kind") != "depth_check":
            continue
        try:
            detail = ev["detail"] if isinstance(ev["detail"], dict) else json.loads(ev["detail"])
            depth = float(detail["depth_m"])
        except (TypeError, ValueError, KeyError):
            continue  # a damaged check is no check
        if np.isfinite(depth):
            out.append((float(ev["t_s"]), depth))
    return tuple(out)


def sinkage_offset(log: CompactionLog, depth_m=None) -> tuple[float, int, float]:
    """Mean (measured - checked) depth at the spade checks [m], the number of checks used, and the
    mean's standard error [m] (sample SD / sqrt(n); NaN under two checks).

    The measured depth of a check is that of the logged cycle nearest in time (``depth_m``, one per
    cycle, instead of the logged ``depth_measured_m`` when given: the filtered depth the map uses, so
    the correction is of that depth). This is the paper's per-field mean correction of the wheel's sinkage.
    The standard error holds both the ruler's reading error and the depth error of the cycles checked.
    """
    t = np.asarray(log.cycles["t_s"], float)
    d = np.asarray(log.cycles["depth_measured_m"] if depth_m is None else depth_m, float)
    ok = np.isfinite(t) & np.isfinite(d)
    if not log.depth_checks or not ok.any():
        return 0.0, 0, float("nan")
    t, d = t[ok], d[ok]
    diffs = []
    for tc, dc in log.depth_checks:
        i = int(np.argmin(np.abs(t - tc)))
        diffs.append(d[i] - dc)
    se = float(np.std(diffs, ddof=1) / np.sqrt(len(diffs))) if len(diffs) >= 2 else float("nan")
    return float(np.mean(diffs)), len(diffs), se


def _track(log: CompactionLog, p: ProcessingParams):
    """Per cycle: track ids (a track ends at a time gap over ``p.max_gnss_gap``), track distance (m)
    from the logged speed, else the GNSS speed (RMC, else the fixes' positions), and the median log step
    (s); None when the log has no usable time steps."""
    c = log.cycles
    t = np.asarray(c["t_s"], float)
    steps = np.diff(t)
    steps = steps[np.isfinite(steps) & (steps > 0) & (steps <= p.max_gnss_gap)]
    if t.size < 2 or not steps.size:
        return None
    tid = track_ids(t, p.max_gnss_gap)
    speed = np.asarray(c.get("speed_m_s", np.full(t.size, np.nan)), float)
    fixes = log.fixes
    fix_v = fix_speed_m_s(fixes) if len(fixes) >= 2 and not np.all(np.isfinite(speed)) else None
    dist = track_distance(t, speed, tid, fixes.t_s if fix_v is not None else None, fix_v)
    return tid, dist, float(np.median(steps))


def filtered_depth(log: CompactionLog, p: ProcessingParams, track=None) -> np.ndarray:
    """The logged depth through the running median of ``p.depth_median_length`` of track, per cycle [m].

    See :func:`_track` for the tracks and their distance (``track``: already computed, else computed
    here), :mod:`subsoil.compaction.depth` for the median.
    """
    d = np.asarray(log.cycles["depth_measured_m"], float)
    if p.depth_median_length > 0 and track is None:
        track = _track(log, p)
    if p.depth_median_length <= 0 or track is None:
        return d.copy()
    tid, dist, step = track
    half = median_window_samples(p.depth_median_length, p.min_speed, step)
    return running_median_depth(d, dist, tid, p.depth_median_length, half)


def has_frame_imu(log: CompactionLog) -> bool:
    """Whether the log carries a frame IMU's pitch and heave (some finite values of both)."""
    return all(k in log.cycles and np.isfinite(np.asarray(log.cycles[k], float)).any() for k in IMU_COLUMNS)


def sensor_lead_m(log: CompactionLog) -> float:
    """How far ahead of the tine the logged depth was read (m): the log's own record
    (``depth_sensor_ahead_of_tine_m``, written by the survey), else the pendulum wheel of the machine
    preset the log names, else of the default machine preset (a CSV log names none)."""
    from ..errors import ConfigError  # noqa: PLC0415
    from ..machine import DEFAULT_MACHINE, load_machine  # noqa: PLC0415

    if log.meta.get("depth_sensor_ahead_of_tine_m") is not None:
        return float(log.meta["depth_sensor_ahead_of_tine_m"])
    name = log.meta.get("machine_preset") or DEFAULT_MACHINE
    try:
        return load_machine(name).sensor_ahead_of_tine("wheel")
    except (ConfigError, OSError) as exc:
        raise ConfigError(f"{log.path}: the log has a frame IMU but its machine preset '{name}' cannot be read "
                          f"({exc}); set [processing] align_to_tine = false to map it as logged") from None


class MeasuredDepth(NamedTuple):
    """What :func:`measured_depth` made of the logged depth."""

    depth_m: np.ndarray  # per cycle, before the sinkage correction
    method: str  # how it was made, for the user
    before_sensor: int  # cycles without a depth only because the sensor had not been over the tine's place
    imu_aligned: bool  # moved to the tine with the frame IMU


def measured_depth(log: CompactionLog, p: ProcessingParams) -> MeasuredDepth:
    """The depth the map uses before the sinkage correction. The logged depth goes through the
    running median (:func:`filtered_depth`), then, with a frame IMU in the log and ``p.align_to_tine``,
    is moved from the sensor to the tine (:mod:`subsoil.compaction.align`)."""
    align = p.align_to_tine and has_frame_imu(log)
    track = _track(log, p) if align or p.depth_median_length > 0 else None  # once for both
    d = filtered_depth(log, p, track)
    how = f"running median over {p.depth_median_length:g} m of track" if p.depth_median_length > 0 else ""
    if not align or track is None:
        return MeasuredDepth(d, how, 0, False)
    tid, dist, _ = track
    lead = sensor_lead_m(log)
    c = log.cycles
    heave, dedrifted = c["frame_heave_m"], 0
    if p.heave_drift_from_gnss and len(log.fixes):
        # the fit uses the cycles with the tine in work: the map's speed and depth gates, on the logged depth
        raw = np.asarray(c["depth_measured_m"], float)
        in_work, _ = gate_mask(c.get("speed_m_s", np.full(raw.size, np.nan)), raw, p)
        heave, dedrifted = heave_without_drift(heave, c["t_s"], tid, log.fixes.t_s, log.fixes.altitude_m,
                                               fix_quality=log.fixes.quality, use=in_work,
                                               min_duration_s=p.heave_drift_min_track)
    aligned = tine_depth(d, c["frame_pitch_rad"], heave, dist, tid, lead)
    moved = f"moved {lead:g} m back to the tine with the frame IMU"
    if dedrifted:
        moved += f" (its heave drift taken out against the GNSS altitude on {dedrifted} tracks)"
    before = int(np.sum(np.isfinite(d) & np.isnan(aligned) & np.isfinite(np.asarray(c["frame_pitch_rad"], float))
                        & np.isfinite(np.asarray(c["frame_heave_m"], float))))
    return MeasuredDepth(aligned, f"{how}, {moved}" if how else moved, before, True)


def read_log(path: str | Path) -> CompactionLog:
    """Read a subsoil run log (SQLite) or a CSV log; unreadable files raise :class:`DataError`."""
    path = existing_file(path, "log")
    with path.open("rb") as fh:
        head = fh.read(16)
    if head == _SQLITE_MAGIC:
        return _read_runlog(path)
    if b"\x00" in head or path.suffix.lower() in _RUNLOG_SUFFIXES:
        # a damaged or foreign file named like a run log is not read as a CSV log
        raise DataError(f"{path}: neither a subsoil run log nor a CSV log")
    return _read_csv(path)


@dataclass(frozen=True)
class Samples:
    """Cleaned samples: ``points`` (name -> (n,) array, UTM ``easting_m``/``northing_m`` of the tine).

    Every cleaned sample is kept with every logged field; ``window`` numbers the thinning windows whose
    means (:meth:`windows`) are what gets kriged.
    """

    points: dict
    crs: CRS
    counts: dict
    reference_depth_m: float
    depth_source: str
    model: DraughtModel
    depth_offset_m: float = 0.0
    depth_median_length_m: float = 0.0  # running median applied to the measured depth (0: none)
    depth_method: str = ""  # how the measured depth was made (median, moved to the tine), for the user
    depth_offset_se_m: float = float("nan")  # standard error of the spade-check sinkage correction (NaN: none)
    density_per_depth: float = float("nan")  # mean d(bulk_density_ref)/d(depth used) [Mg m^-3 per m]
    depth_offset_from: str = "preset"  # "depth checks", "given" (by the caller), "preset", "none" (set depth)
    imu_aligned: bool = False  # the depth was moved to the tine with a frame IMU

    @property
    def depth_calibration_sd(self) -> float:
        """Standard deviation [Mg m^-3] that the sinkage correction's standard error puts on the whole
        map alike (one error for every sample: kriging cannot average it out); NaN when unknown."""
        return abs(self.density_per_depth) * self.depth_offset_se_m

    def __len__(self) -> int:
        return int(self.points["easting_m"].size)

    def windows(self, values=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(easting, northing, value, samples) averaged over each thinning window: the kriging input.

        ``values`` defaults to ``bulk_density_ref``; pass another per-sample array to average it the same way.
        """
        p = self.points
        v = p["bulk_density_ref"] if values is None else values
        if not len(self):
            empty = np.zeros(0)
            return empty, empty, empty, empty
        return window_means(p["window"], p["easting_m"], p["northing_m"], v)

    @property
    def bad_records(self) -> int:
        c = self.counts
        return c["malformed_rows"] + c["nmea_malformed"] + c["gnss_gap"] + c["nan_values"] + c["hdop"]

    def warning(self) -> str | None:
        """One line about the skipped bad records, or None when there were none."""
        if not self.bad_records:
            return None
        c = self.counts
        parts = [f"{c[k]} {label}" for k, label in (("nmea_malformed", "malformed NMEA lines"),
                                                    ("malformed_rows", "malformed CSV rows"),
                                                    ("gnss_gap", "samples in GNSS gaps"),
                                                    ("hdop", "samples with poor HDOP"),
                                                    ("nan_values", "samples with NaN values")) if c[k]]
        return f"skipped {self.bad_records} bad records ({', '.join(parts)}); mapped the other {len(self)}"


def process_log(log: CompactionLog, model: DraughtModel, p: ProcessingParams, *,
                reference_depth_m: float | None = None, depth_source: str = "measured",
                depth_offset_m: float | None = None) -> Samples:
    """Bulk-density samples at the reference depth from a log (see module docstring).

    The measured depth is filtered (:func:`filtered_depth`) and corrected by ``depth_offset_m`` [m]
    (subtracted); by default the offset is measured from the log's spade checks on the filtered depth
    (:func:`sinkage_offset`) or, without checks, taken from ``p.depth_offset``.
    """
    if depth_source not in DEPTH_SOURCES:
        raise ValueError(f"depth_source must be one of {DEPTH_SOURCES}, got {depth_source!r}")
    d_ref = p.reference_depth if reference_depth_m is None else float(reference_depth_m)
    if not d_ref > 0:
        raise DataError(f"reference depth must be > 0 m, got {d_ref:g}")
    cyc = {k: np.asarray(v, float) for k, v in log.cycles.items()}
    n_total = cyc["t_s"].size
    if depth_source == "measured":
        measured, depth_how, n_before, imu_aligned = measured_depth(log, p)
    elif depth_source == "smoothed":
        if not np.isfinite(cyc.get("depth_smoothed_m", np.zeros(0))).any():
            raise DataError(f"{log.path}: log has no smoothed tine depth (depth_smoothed_m) to map at")
        measured, depth_how, n_before, imu_aligned = MeasuredDepth(
            cyc["depth_smoothed_m"], "the tine-depth estimator's, fixed-lag smoothed", 0, False)
    else:
        measured, depth_how, n_before, imu_aligned = MeasuredDepth(cyc["depth_measured_m"], "", 0, False)
    offset, n_checks, offset_se = sinkage_offset(log, measured)
    offset_from = "depth checks"
    if depth_offset_m is not None:
        offset, n_checks, offset_se, offset_from = float(depth_offset_m), 0, float("nan"), "given"
    elif not n_checks:
        offset, offset_from = p.depth_offset, "preset"
    if depth_source != "setpoint":
        depth = measured - offset
    else:
        depth, offset, n_checks, offset_se, offset_from = cyc["setpoint_depth_m"], 0.0, 0, float("nan"), "none"
    counts = {"cycles": n_total, "depth_checks": n_checks, "malformed_rows": log.malformed_rows,
              "nmea_malformed": log.fixes.counts.malformed, "nmea_no_fix": log.fixes.counts.no_fix}
    finite = np.isfinite(cyc["t_s"]) & np.isfinite(cyc["draught_n"]) & np.isfinite(cyc["moisture_pct"]) \
        & np.isfinite(depth)
    counts["before_sensor"] = n_before  # the first lead of each track: no reading over the tine's place yet
    counts["nan_values"] = int(n_total - finite.sum()) - n_before
    if depth_source == "setpoint" and counts["nan_values"] == n_total and n_total:
        raise DataError(f"{log.path}: log has no set depth, so depth cannot be ignored")
    idx = np.flatnonzero(finite)
    if len(log.fixes) < 2:
        raise DataError(f"{log.path}: no GNSS track (fewer than two valid GGA fixes)")
    place = place_tine(cyc["t_s"][idx], log.fixes, antenna_to_tine_m=p.antenna_to_tine,
                       max_gap_s=p.max_gnss_gap, heading_window_s=p.heading_window)
    counts["gnss_gap"] = place.n_gap
    idx = idx[place.index]
    e, n, head, qual, hdop = place.easting_m, place.northing_m, place.heading_deg, place.quality, place.hdop
    hdop_ok = ~(hdop > p.max_hdop)
    counts["hdop"] = int((~hdop_ok).sum())
    gate, gcounts = gate_mask(cyc["speed_m_s"][idx], depth[idx], p, cyc["draught_n"][idx])
    counts.update(gcounts)
    keep = hdop_ok & gate
    idx, e, n, head, qual, hdop = idx[keep], e[keep], n[keep], head[keep], qual[keep], hdop[keep]

    d_used = depth[idx]
    rho_at_depth = model.bulk_density(cyc["draught_n"][idx] / N_PER_KN, cyc["moisture_pct"][idx], d_used)
    rho_ref = rho_at_depth - p.depth_gradient * (d_used - d_ref)
    trim = trim_mask(rho_ref, p.trim_sd)
    counts["trimmed"] = int((~trim).sum())
    idx, e, n, head, qual, hdop = idx[trim], e[trim], n[trim], head[trim], qual[trim], hdop[trim]
    rho_at_depth, rho_ref, d_used = rho_at_depth[trim], rho_ref[trim], d_used[trim]
    # how the mapped density moves with the depth used, d(rho_ref)/dd: a sinkage correction wrong by e
    # moves every sample by about -slope e. Central difference of the inverted model, exact for the
    # polynomial-in-depth family up to quadratic terms (and to O(h^2) beyond)
    draught_kn, w = cyc["draught_n"][idx] / N_PER_KN, cyc["moisture_pct"][idx]
    h = _DEPTH_STEP_M
    slope = (model.bulk_density(draught_kn, w, d_used + h) - model.bulk_density(draught_kn, w, d_used - h)) / (2 * h) \
        - p.depth_gradient
    window = thin_windows(e, n, p.thin_spacing, track_ids(cyc["t_s"][idx], p.max_gnss_gap))
    lat, lon = from_utm(e, n, place.crs)
    points = {"easting_m": e, "northing_m": n, "lat_deg": lat, "lon_deg": lon}
    for k, v in cyc.items():
        points[k] = v[idx]
    points.update({"heading_deg": head, "fix_quality": qual.astype(float), "hdop": hdop,
                   "depth_used_m": d_used, "bulk_density_at_depth": rho_at_depth,
                   "bulk_density_ref": rho_ref, "window": window.astype(float)})
    counts["mapped"] = int(idx.size)
    counts["windows"] = int(window.max()) + 1 if window.size else 0
    median_m = p.depth_median_length if depth_source == "measured" else 0.0
    per_depth = float(np.mean(slope[np.isfinite(slope)])) if np.isfinite(slope).any() else float("nan")
    return Samples(points, place.crs, counts, d_ref, depth_source, model, offset, median_m, depth_how,
                   offset_se, per_depth, offset_from, imu_aligned)
