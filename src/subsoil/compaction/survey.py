"""The compaction survey on the twin: a 2-D field, survey lines driven by the closed loop, a run log.

The true soil is a 2-D field over ``field_length x field_width`` (x east along the lines, y north
across them), on a grid of ``truth_resolution`` cells:

- dry bulk density at the reference depth: a GSTools random field (``[soil]`` statistics) plus
  compaction zones: headlands (the turning strips at both ends of the lines) and wheel-track lanes of
  earlier traffic crossing the lines, each a smooth raised-cosine excess so the truth is mappable;
- the bulk-density depth gradient: the preset's mean plus a random field, so the soil at another depth
  is *not* exactly the reference-depth soil shifted by a known constant: this is why a map at a fixed
  depth needs the tine kept at that depth, and what the depth correction cannot fully undo;
- moisture: a GSTools random field.

Survey lines are driven back and forth by the closed-loop twin (:func:`subsoil.sim.closed_loop.run_pass`,
one batch row per line), recording at ``log_rate``. At each record the tine's position on the line gives
the true soil, the true depth gives the true draught (draught model of the soil preset), and the
loggers add their noise: load cell (relative), NIR moisture (absolute) and RTK GNSS at the antenna,
``antenna_to_tine`` ahead of the tine, written as GGA and RMC sentences at a real location.
The log is the subsoil run log (:mod:`subsoil.runlog`), the same as the real-time loop writes.
A controller behind the tine-depth estimator (the LQG) is driven as a trial drives it, reading its
sensors through the estimator, and its record is smoothed after the pass
(:mod:`subsoil.estimation.smoother`): the records then carry the smoothed tine depth
(``depth_smoothed_m``, a product of the record, not a logged channel), the depth a map of that survey uses.

The map of a simulated survey is made from the records directly (:func:`records_as_log`), not from
sentences formatted and parsed again: the fixes carry what the sentences say, each number rounded
as its NMEA field writes it (minutes of latitude and longitude to 1e-7, altitude to 1 mm, speed to
1e-3 kn, course to 0.01 deg; :func:`gnss_fixes`), so they are the fixes a parser reads back from the
log, and the sentences themselves are formatted only when a log is written (:meth:`SurveyRecords.nmea`).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, replace
from pathlib import Path

import gstools as gs
import numpy as np
from scipy.interpolate import RegularGridInterpolator

from ..config import build, param
from ..errors import DataError
from ..plant.soil import SoilParams, draught_n, realise_soil_grid
from ..sensors.imu import draw_frame_imu_errors
from .georef import from_utm, to_utm, utm_crs
from ..runlog.gnss import KNOTS_PER_M_S, GnssFixes, NmeaCounts
from .nmea import format_gga, format_rmc
from .settings import read_compaction_preset

_RTK_FIXED = 4  # GGA fix quality of the simulated receiver (NMEA 0183: RTK fixed integer)

__all__ = ["SurveyParams", "ZoneParams", "SurveySettings", "load_survey_settings", "SoilTruth", "realise_truth",
           "LineRecords", "drive_lines", "SurveyRecords", "simulate_records", "write_survey_log", "records_as_log",
           "gnss_fixes", "line_positions", "zone_excess"]


@dataclass(frozen=True)
class SurveyParams:
    """Section ``[survey]`` of the survey preset."""

    field_length: float = param("m", gt=0, doc="along the survey lines (east)")
    field_width: float = param("m", gt=0, doc="across the survey lines (north)")
    lines: int = param("1", gt=0)
    line_spacing: float = param("m", gt=0)
    speed: float = param("m/s", gt=0)
    setpoint_depth: float = param("m", gt=0)
    log_rate: float = param("Hz", gt=0)
    truth_resolution: float = param("m", gt=0, doc="cell size of the true soil field")
    origin_lat: float = param("deg", ge=-80, le=84, doc="south-west corner of the field (UTM range)")
    origin_lon: float = param("deg", ge=-180, le=180)
    gnss_noise: float = param("m", ge=0, doc="RTK position noise, standard deviation per axis")
    gnss_hdop: float = param("1", gt=0, doc="HDOP written in GGA")
    gnss_vertical_noise: float = param("m", ge=0, doc="RTK altitude noise, standard deviation")
    origin_altitude: float = param("m", doc="altitude of the antenna on the field (GGA, above the geoid)")
    gnss_satellites: int = param("1", gt=3)
    antenna_to_tine: float = param("m", doc="true antenna-to-tine distance on the twin")
    depth_checks: int = param("1", ge=0, doc="spade checks of the true depth logged as 'depth_check' events")
    depth_check_sd: float = param("m", ge=0, doc="reading error of a spade check")
    turn_time: float = param("s", ge=0, doc="headland turn between lines (nothing logged)")
    depth_sensor: str = param("", choices=("wheel", "ultrasonic"))
    field_preset: str = param("", doc="field preset of the terrain (surface, clods, ...)")
    machine_preset: str = param("", doc="machine preset")


@dataclass(frozen=True)
class ZoneParams:
    """Section ``[zones]``: compaction zones and depth-gradient variation of the survey field."""

    headland_width: float = param("m", ge=0)
    headland_excess: float = param("Mg/m^3", ge=0)
    lane_spacing: float = param("m", gt=0, doc="distance between wheel-track lanes crossing the lines")
    lane_offset: float = param("m", ge=0, doc="x of the first lane")
    lane_gauge: float = param("m", gt=0, doc="distance between the two wheel tracks of a lane")
    lane_half_width: float = param("m", gt=0, doc="half-width of a wheel track's raised-cosine excess")
    lane_excess: float = param("Mg/m^3", ge=0)
    depth_gradient_sd: float = param("Mg/m^3/m", ge=0, doc="spatial sd of the bulk-density depth gradient")
    depth_gradient_corr_length: float = param("m", gt=0)


@dataclass(frozen=True)
class SurveySettings:
    survey: SurveyParams
    zones: ZoneParams
    soil: SoilParams


def load_survey_settings(name_or_path: str | Path = "survey", *, field_soil: bool = False) -> SurveySettings:
    """The survey preset (default the shipped ``survey``).

    The soil truth is the survey preset's own ``[soil]``; with ``field_soil=True`` the ``[soil]`` of the
    field preset named in ``[survey] field_preset`` replaces it when that preset has one.
    """
    table, where = read_compaction_preset(name_or_path)
    settings = build(SurveySettings, table, where=where)
    if field_soil:
        from ..plant.field import load_field  # noqa: PLC0415

        soil = getattr(load_field(settings.survey.field_preset), "soil", None)
        if soil is not None:
            settings = replace(settings, soil=soil)
    return settings


# --- the true soil ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SoilTruth:
    """True soil on a grid: arrays ``(ny, nx)`` indexed ``[iy, ix]``, x east, y north, from the SW corner."""

    x_m: np.ndarray
    y_m: np.ndarray
    bulk_density_ref: np.ndarray  # Mg m^-3 at the soil's reference depth
    depth_gradient: np.ndarray  # Mg m^-3 per m
    moisture_pct: np.ndarray
    reference_depth_m: float

    def _interp(self, grid: np.ndarray, x, y) -> np.ndarray:
        f = RegularGridInterpolator((self.y_m, self.x_m), grid, bounds_error=False, fill_value=None)
        return f(np.column_stack([np.ravel(y), np.ravel(x)])).reshape(np.shape(x))

    def at(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bilinear (bulk density at the reference depth, depth gradient, moisture) at points."""
        return (self._interp(self.bulk_density_ref, x, y), self._interp(self.depth_gradient, x, y),
                self._interp(self.moisture_pct, x, y))


def _raised_cosine(distance: np.ndarray, half_width: float) -> np.ndarray:
    # 1 at the centre, 0 from half_width on, smooth (C1) in between
    u = np.clip(np.abs(distance) / half_width, 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * u))


def zone_excess(x_m: np.ndarray, length_m: float, z: ZoneParams) -> np.ndarray:
    """Compaction excess [Mg m^-3] as a function of x: headlands at both ends plus wheel-track lanes."""
    x = np.asarray(x_m, float)
    out = np.zeros_like(x)
    if z.headland_width > 0:
        # full excess inside the headland, tapering over a quarter of its width into the field
        taper = max(z.headland_width / 4, 1e-9)
        edge = np.minimum(x, length_m - x)
        out += z.headland_excess * np.where(edge <= z.headland_width, 1.0,
                                            _raised_cosine(edge - z.headland_width, taper))
    centres = np.arange(z.lane_offset, length_m, z.lane_spacing)
    for c in centres:
        for track in (c - z.lane_gauge / 2, c + z.lane_gauge / 2):
            out += z.lane_excess * _raised_cosine(x - track, z.lane_half_width)
    return out


def realise_truth(s: SurveySettings, *, rng: np.random.Generator) -> SoilTruth:
    """One random survey field (see module docstring)."""
    sv, z, soil = s.survey, s.zones, s.soil
    res = sv.truth_resolution
    x = np.arange(0.0, sv.field_length + res / 2, res)
    y = np.arange(0.0, sv.field_width + res / 2, res)
    rho, w = realise_soil_grid(soil, x, y, rng=rng)
    rho = rho + zone_excess(x, sv.field_length, z)[None, :]
    if z.depth_gradient_sd > 0:
        model = gs.Gaussian(dim=2, var=z.depth_gradient_sd**2, len_scale=z.depth_gradient_corr_length)
        srf = gs.SRF(model, mean=soil.bulk_density_depth_gradient, seed=int(rng.integers(0, 2**31 - 1)))
        grad = np.asarray(srf((x, y), mesh_type="structured"), float).T
    else:
        grad = np.full_like(rho, soil.bulk_density_depth_gradient)
    return SoilTruth(x, y, rho, grad, w, soil.reference_depth)


# --- the survey lines --------------------------------------------------------------------------
def line_positions(sv: SurveyParams) -> np.ndarray:
    """Northing offsets [m] of the lines: centred in the field at ``line_spacing``."""
    span = (sv.lines - 1) * sv.line_spacing
    if span > sv.field_width:
        raise DataError(f"{sv.lines} lines at {sv.line_spacing:g} m spacing ({span:g} m) do not fit the "
                        f"{sv.field_width:g} m wide field")
    return (sv.field_width - span) / 2 + np.arange(sv.lines) * sv.line_spacing


@dataclass(frozen=True)
class LineRecords:
    """What the twin did on each line: arrays (lines, n) except ``s_m`` (n,), distance along the line."""

    s_m: np.ndarray
    depth_true_m: np.ndarray
    depth_measured_m: np.ndarray
    command_v: np.ndarray
    lvdt_v: np.ndarray | None
    ultrasonic_m: np.ndarray | None
    setpoint_depth_m: float
    frame_pitch_rad: np.ndarray | None = None  # truth, before the IMU's errors
    tine_height_m: np.ndarray | None = None
    body_height_m: np.ndarray | None = None  # the tractor body at the tine (the antenna's ride), truth
    #: behind the tine-depth estimator: its fixed-lag smoothed depth (m) and the filter's own depth
    #: (m), at the records
    depth_smoothed_m: np.ndarray | None = None
    depth_estimated_m: np.ndarray | None = None

    def rows(self, start: int, stop: int) -> "LineRecords":
        """Lines ``start:stop`` only (e.g. one field of a batch driven together)."""
        cut = (lambda a: None if a is None else a[start:stop])
        return LineRecords(self.s_m, self.depth_true_m[start:stop], self.depth_measured_m[start:stop],
                           self.command_v[start:stop], cut(self.lvdt_v), cut(self.ultrasonic_m), self.setpoint_depth_m,
                           cut(self.frame_pitch_rad), cut(self.tine_height_m), cut(self.body_height_m),
                           cut(self.depth_smoothed_m), cut(self.depth_estimated_m))


def drive_lines(sv: SurveyParams, controller, *, seed: int, fields: int = 1, machine=None, field=None,
                smoothing_lag_s: float | None = None, estimation=None) -> LineRecords:
    """Drive every line of ``fields`` surveys with the closed-loop twin, all as one batch.

    Row ``j * sv.lines + i`` is line ``i`` of field ``j``; each row has its own random terrain.

    A controller behind the tine-depth estimator (:class:`~subsoil.controllers.lqg.EstimatorLoop`, the
    LQG) reads its sensors as in a trial (:class:`~subsoil.sim.trials.EstimatorFeed` of the twin's
    readings, :class:`~subsoil.estimation.sensors.TwinSensors`; ``estimation`` their noise, default the
    estimation preset's for the field), and with ``smoothing_lag_s`` its record (every reading it was
    given, every command it was told) is smoothed afterwards at that lag
    (:func:`subsoil.estimation.smoother.smooth`): the records then hold the smoothed depth.
    """
    from ..machine import load_machine  # noqa: PLC0415 (the simulator is heavy; load only to drive)
    from ..plant.field import load_field  # noqa: PLC0415
    from ..sim.closed_loop import run_pass  # noqa: PLC0415

    machine = machine or load_machine(sv.machine_preset)
    field = field or load_field(sv.field_preset)
    batch = sv.lines * int(fields)
    kwargs = dict(speed_m_s=sv.speed, length_m=sv.field_length, batch=batch, seed=seed,
                  setpoint_depth_m=sv.setpoint_depth, sensor=sv.depth_sensor, output_rate_hz=sv.log_rate)
    from ..controllers.lqg import EstimatorLoop  # noqa: PLC0415

    smoothed = {}
    if isinstance(controller, EstimatorLoop):
        res, smoothed = _drive_estimator_loop(sv, controller, machine, field, batch, seed, kwargs,
                                              smoothing_lag_s, estimation)
    else:
        res = run_pass(machine, field, controller, **kwargs)
    s = np.asarray(res.x_m, float)
    s = s - s[0]
    return LineRecords(s, np.asarray(res.depth_true_m), np.asarray(res.depth_measured_m), np.asarray(res.command_v),
                       getattr(res, "lvdt_v", None), getattr(res, "ultrasonic_m", None), float(res.setpoint_depth_m),
                       np.asarray(res.frame_pitch_rad), np.asarray(res.tine_height_m), np.asarray(res.body_height_m),
                       **smoothed)


class _Recorded:
    """A reading source that keeps what it gave (the estimator's readings, sample by sample)."""

    def __init__(self, source):
        self.source, self.given = source, []

    def reset(self) -> None:
        self.source.reset()
        self.given = []

    def __call__(self, r) -> dict:
        out = {k: np.array(v, float) for k, v in self.source(r).items()}
        self.given.append(out)
        return out


def _drive_estimator_loop(sv, loop, machine, field, batch: int, seed: int, kwargs: dict, lag_s, estimation):
    """The survey driven by ``loop`` as a trial drives it (its sensors through the feed), and its
    record smoothed: (PassResult, LineRecords fields of the estimate at the records)."""
    from ..estimation.sensors import TwinSensors  # noqa: PLC0415
    from ..estimation.settings import load_estimation  # noqa: PLC0415
    from ..estimation.smoother import lag_samples, smooth  # noqa: PLC0415
    from ..sim.bank import ControllerBank  # noqa: PLC0415
    from ..sim.closed_loop import run_pass  # noqa: PLC0415
    from ..sim.rng import generator  # noqa: PLC0415
    from ..sim.trials import EstimatorFeed  # noqa: PLC0415

    estimation = estimation or load_estimation(field=sv.field_preset)
    fs = loop.fs
    n = int(np.floor(sv.field_length / sv.speed * fs)) + 1  # run_pass's control samples
    source = _Recorded(TwinSensors(machine, estimation, loop.model.sensors, batch=batch, n_samples=n,
                                   dt_s=1.0 / fs, rng=generator("estimator sensors", seed)))
    commands = []

    class _Bank(ControllerBank):  # keeps every command the loop gave (and told its estimator)
        def step(self, measurement, setpoint, dt):
            out = super().step(measurement, setpoint, dt)
            commands.append(out.copy())
            return out

        def reset(self):
            super().reset()
            commands.clear()

    bank = _Bank([loop], batch, machine.hitch.v_nominal, fs)
    feed = EstimatorFeed(bank, {0: loop}, sv.depth_sensor)
    kept = loop.source
    loop.source = source
    try:
        res = run_pass(machine, field, bank, measurement=feed, **kwargs)
    finally:
        loop.source = kept
    if lag_s is None:
        return res, {}
    out = smooth(loop.model, source.given, np.array(commands), lag_samples(lag_s, 1.0 / fs))
    decim = round(fs / sv.log_rate)  # run_pass records every decim-th control sample from the first
    return res, {"depth_smoothed_m": out.depth_m[:, ::decim], "depth_estimated_m": out.filtered_m[:, ::decim]}


def _start_time(sv: SurveyParams) -> _dt.datetime:
    # a fixed, documented epoch: the log is reproducible from its seed
    return _dt.datetime(2004, 5, 4, 10, 0, 0, tzinfo=_dt.timezone.utc)


@dataclass(frozen=True)
class SurveyRecords:
    """A simulated survey as a logger would record it: cycle columns, the GNSS epochs and events.

    ``gnss`` holds one row per epoch (a GGA and an RMC sentence each): ``t_s``, ``lat_deg``,
    ``lon_deg``, ``altitude_m``, ``course_deg`` (arrays), and the constants ``speed_m_s``,
    ``satellites``, ``hdop``, ``quality`` and ``start`` (the UTC time of ``t_s = 0``).
    """

    cycles: dict  # run-log cycle column -> (n,) array (mode as a str array)
    gnss: dict
    events: list  # (t_s, kind, detail)
    meta: dict

    def nmea(self) -> list:
        """``(t_s, sentence)`` rows, GGA then RMC of each epoch, as the receiver would send them."""
        g = self.gnss
        rows = []
        for t, lat, lon, alt, course in zip(g["t_s"].tolist(), g["lat_deg"].tolist(), g["lon_deg"].tolist(),
                                            g["altitude_m"].tolist(), g["course_deg"].tolist()):
            when = g["start"] + _dt.timedelta(seconds=t)
            rows.append((t, format_gga(when, lat, lon, quality=g["quality"], satellites=g["satellites"],
                                       hdop=g["hdop"], altitude_m=alt)))
            rows.append((t, format_rmc(when, lat, lon, speed_m_s=g["speed_m_s"], course_deg=course)))
        return rows


def simulate_records(s: SurveySettings, truth: SoilTruth, lines: LineRecords, *, rng: np.random.Generator,
                     controller_json: dict | None, altitude_rng: np.random.Generator | None = None,
                     machine=None) -> SurveyRecords:
    """Sample the truth along the lines and add the loggers' noise (see module docstring).

    Line ``i`` runs east for even ``i`` and west for odd ``i`` (back and forth), at northing
    ``line_positions(sv)[i]`` from the field's south-west corner; lines follow each other in time
    with ``turn_time`` between them. ``altitude_rng`` draws the GNSS altitude's noise (default: a
    stream spawned from ``rng``, which leaves ``rng``'s own draws as they were; a caller that maps
    the same noise seed in several cases passes its own, so every case gets the same altitude).
    ``machine`` (default: the survey's ``machine_preset``) gives the frame IMU's errors and the depth
    sensor's lead.
    """
    from ..machine import load_machine  # noqa: PLC0415 (only the IMU and the sensor's lead)

    machine = machine or load_machine(s.survey.machine_preset)

    sv, soil = s.survey, s.soil
    ys = line_positions(sv)
    crs = utm_crs(sv.origin_lat, sv.origin_lon)
    e0, n0 = (float(v) for v in to_utm(sv.origin_lat, sv.origin_lon, crs))
    n_lines, n = lines.depth_true_m.shape
    if n_lines != sv.lines:
        raise DataError(f"twin drove {n_lines} lines, survey has {sv.lines}")
    dt = 1.0 / sv.log_rate
    duration = (n - 1) * dt
    start = _start_time(sv)
    cols: dict[str, list] = {k: [] for k in ("t_s", "setpoint_depth_m", "depth_measured_m", "depth_true_m",
                                             "command_v", "draught_n", "moisture_pct", "speed_m_s")}
    if lines.lvdt_v is not None:
        cols["lvdt_v"] = []
    if lines.ultrasonic_m is not None:
        cols["ultrasonic_m"] = []
    if lines.depth_smoothed_m is not None:
        cols["depth_smoothed_m"] = []
    gnss: dict[str, list] = {k: [] for k in ("t_s", "lat_deg", "lon_deg", "altitude_m", "course_deg")}
    events: list = []
    # the antenna's altitude: the field's, plus the tractor body's vertical motion at the antenna
    # (``antenna_to_tine`` ahead of the tine; the hitch's stroke moves the implement, not the cab), plus
    # RTK noise. A stream of its own (spawned: the parent's draws stay as they were)
    alt_rng = rng.spawn(1)[0] if altitude_rng is None else altitude_rng
    for i in range(n_lines):
        east = i % 2 == 0
        x_tine = lines.s_m if east else sv.field_length - lines.s_m
        y_tine = np.full(n, ys[i])
        heading = 90.0 if east else 270.0
        rho_ref, grad, w = truth.at(x_tine, y_tine)
        depth = lines.depth_true_m[i]
        d_true = draught_n(soil, rho_ref, w, depth, depth_gradient=grad)
        h = np.radians(heading)
        ant_e = e0 + x_tine + sv.antenna_to_tine * np.sin(h) + sv.gnss_noise * rng.standard_normal(n)
        ant_n = n0 + y_tine + sv.antenna_to_tine * np.cos(h) + sv.gnss_noise * rng.standard_normal(n)
        lat, lon = from_utm(ant_e, ant_n, crs)
        motion = 0.0
        if lines.body_height_m is not None and lines.frame_pitch_rad is not None:
            body = lines.body_height_m[i] + sv.antenna_to_tine * lines.frame_pitch_rad[i]
            motion = body - body[0]
        alt = sv.origin_altitude + motion + sv.gnss_vertical_noise * alt_rng.standard_normal(n)
        t = i * (duration + sv.turn_time) + np.arange(n) * dt
        events.append((float(t[0]), "line", {"index": i, "northing_m": float(ys[i]),
                                              "direction": "east" if east else "west"}))
        for key, v in (("t_s", t), ("lat_deg", lat), ("lon_deg", lon), ("altitude_m", alt),
                       ("course_deg", np.full(n, heading))):
            gnss[key].append(np.asarray(v, float))
        cols["t_s"].append(t)
        cols["setpoint_depth_m"].append(np.full(n, lines.setpoint_depth_m))
        cols["depth_measured_m"].append(lines.depth_measured_m[i])
        cols["depth_true_m"].append(depth)
        cols["command_v"].append(lines.command_v[i])
        cols["draught_n"].append(d_true * (1.0 + soil.load_cell_noise * rng.standard_normal(n)))
        cols["moisture_pct"].append(w + soil.moisture_sensor_noise * rng.standard_normal(n))
        cols["speed_m_s"].append(np.full(n, sv.speed))
        if lines.lvdt_v is not None:
            cols["lvdt_v"].append(lines.lvdt_v[i])
        if lines.ultrasonic_m is not None:
            cols["ultrasonic_m"].append(lines.ultrasonic_m[i])
        if lines.depth_smoothed_m is not None:
            cols["depth_smoothed_m"].append(lines.depth_smoothed_m[i])
    cycles = {k: np.concatenate(v) for k, v in cols.items()}
    # spade checks: the operator stops, digs out the tine's furrow and reads its true depth (with ruler
    # error) at random moments; logged as events, they give the map its per-field sinkage correction
    if sv.depth_checks:
        picks = np.sort(rng.choice(cycles["t_s"].size, size=min(sv.depth_checks, cycles["t_s"].size), replace=False))
        for i in picks:
            read = cycles["depth_true_m"][i] + sv.depth_check_sd * rng.standard_normal()
            events.append((float(cycles["t_s"][i]), "depth_check", {"depth_m": float(read)}))
    if lines.frame_pitch_rad is not None:
        cycles.update(_frame_imu(machine.frame_imu, lines, dt, rng))
    cycles["mode"] = np.full(cycles["t_s"].size, "auto" if controller_json is not None else "manual", dtype=object)
    meta = {"kind": "compaction-survey", "field_origin_utm": [e0, n0], "crs": f"EPSG:{crs.to_epsg()}",
            "field_size_m": [sv.field_length, sv.field_width], "line_northings_m": ys.tolist(),
            "machine_preset": sv.machine_preset, "field_preset": sv.field_preset, "controller": controller_json,
            "depth_sensor": sv.depth_sensor,
            "depth_sensor_ahead_of_tine_m": machine.sensor_ahead_of_tine(sv.depth_sensor),
            "start_time": start.isoformat()}
    fixes = {k: np.concatenate(v) for k, v in gnss.items()}
    fixes.update(speed_m_s=sv.speed, satellites=sv.gnss_satellites, hdop=sv.gnss_hdop, quality=_RTK_FIXED,
                 start=start)
    return SurveyRecords(cycles, fixes, events, meta)



def _frame_imu(imu, lines: LineRecords, dt: float, rng: np.random.Generator) -> dict:
    """What a frame IMU above the tine logs (:mod:`subsoil.sensors.imu`), heave zero at each line's
    start. Drawn after every other logger noise, so adding the IMU left those draws as they were."""
    n_lines, n = lines.frame_pitch_rad.shape
    pitch_err, heave_err = draw_frame_imu_errors(imu, n_lines, n, dt, rng)
    pitch = lines.frame_pitch_rad + pitch_err
    heave = lines.tine_height_m - lines.tine_height_m[:, :1] + heave_err
    return {"frame_pitch_rad": pitch.ravel(), "frame_heave_m": heave.ravel()}


def write_survey_log(path: str | Path, rec: SurveyRecords, meta: dict | None = None) -> dict:
    """Write simulated records as a subsoil run log (SQLite); return a summary."""
    from ..runlog import CYCLE_COLUMNS, RunLogWriter  # noqa: PLC0415

    info = dict(rec.meta)
    info.update(meta or {})
    # what the loggers wrote: the smoothed depth is made from the record afterwards, not logged
    names = [k for k in rec.cycles if k in CYCLE_COLUMNS]
    n = rec.cycles["t_s"].size
    nmea = rec.nmea()
    by_time = sorted(nmea, key=lambda r: r[0])
    j = 0
    ev = sorted(rec.events, key=lambda r: r[0])
    e = 0
    with RunLogWriter(path, meta=info) as log:
        for i in range(n):
            t = rec.cycles["t_s"][i]
            while e < len(ev) and ev[e][0] <= t:
                log.event(*ev[e])
                e += 1
            while j < len(by_time) and by_time[j][0] <= t:
                log.nmea(*by_time[j])
                j += 1
            log.cycle(**{k: rec.cycles[k][i] for k in names})
        for row in by_time[j:]:
            log.nmea(*row)
    return {"path": str(path), "cycles": int(n), "nmea": len(nmea), "crs": rec.meta["crs"]}


def _as_written(values: np.ndarray, fmt: str) -> np.ndarray:
    # the number a parser reads back from an NMEA field written with ``fmt``: Python's correctly
    # rounded decimal formatting, which numpy's own rounding does not reproduce at ties
    return np.array([float(format(v, fmt)) for v in values.tolist()], float)


def _degrees_as_written(deg: np.ndarray) -> np.ndarray:
    # ddmm.mmmmmmm as nmea.format_gga/format_rmc write it, read back as degrees + minutes / 60
    a = np.abs(deg)
    whole = np.trunc(a)
    return np.sign(deg) * (whole + _as_written((a - whole) * 60.0, "010.7f") / 60.0)


def gnss_fixes(rec: SurveyRecords) -> GnssFixes:
    """The fixes a parser reads from the records' GGA and RMC sentences, without formatting them.

    Equal, number for number, to :func:`~subsoil.runlog.gnss.parse_nmea` of :meth:`SurveyRecords.nmea`
    (a test holds them so); about 20 times quicker.
    """
    g = rec.gnss
    n = g["t_s"].size
    speed_kn = float(format(g["speed_m_s"] * KNOTS_PER_M_S, ".3f"))
    return GnssFixes(np.asarray(g["t_s"], float), _degrees_as_written(g["lat_deg"]), _degrees_as_written(g["lon_deg"]),
                     np.full(n, int(g["quality"])), np.full(n, float(format(g["hdop"], ".1f"))),
                     np.full(n, float(int(g["satellites"]))), _as_written(g["altitude_m"], ".3f"),
                     np.full(n, speed_kn / KNOTS_PER_M_S), _as_written(np.mod(g["course_deg"], 360.0), ".2f"),
                     NmeaCounts(gga=n, rmc=n))


def records_as_log(rec: SurveyRecords, name: str = "<survey>"):
    """The records as a :class:`~subsoil.compaction.process.CompactionLog`, without a file."""
    from .process import CompactionLog  # noqa: PLC0415

    cyc = {k: np.asarray(v, float) for k, v in rec.cycles.items() if k != "mode"}
    checks = tuple((t, d["depth_m"]) for t, kind, d in rec.events if kind == "depth_check")
    return CompactionLog(name, "runlog", cyc, gnss_fixes(rec), 0, dict(rec.meta), checks)
