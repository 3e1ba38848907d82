"""A run log or a bulk-density map as a TaskData set, the way a farm management system takes them in.

``export_run_log`` and ``write_log_taskdata`` (``subsoil log export --format isoxml``): every cycle
inside the GNSS span is a time-log record at the log's start time plus its ``t_s`` (UTC), placed like
the GeoPackage export
(:func:`subsoil.runlog.gnss.place_cycles`), with the fix quality of the last fix as PositionStatus
(GGA quality and ISO 11783-10 PositionStatus share their codes 0-8; a fix from RMC only is 1, "GNSS
fix"), its HDOP and satellites in use when every fix has them, and the GGA altitude as PositionUp when
every fix has one. Values, in the records where the cycle
has them:

====================  ===========================================  ======
run log column        DDI                                          unit
====================  ===========================================  ======
``setpoint_depth_m``  51 Setpoint Tillage Depth                    mm
``depth_measured_m``  52 Actual Tillage Depth                      mm
``speed_m_s``         397 Actual Speed                             mm/s
``draught_n``         57344 Subsoiler Draught Force (proprietary)  N
====================  ===========================================  ======

``write_map_taskdata`` (``subsoil map --isoxml``): the map as a type-2 grid of 57345 (proprietary)
dry bulk density in kg m^-3 at the map's reference depth, on cells of the map's size in latitude and
longitude, each the value of the map cell its centre falls in (no value: 0), and the mapped samples
as a time log with their depth used (DDI 52), draught and bulk density.

The partfield boundary of both is the field's own when one is given (``--boundary FILE``: a polygon
layer, :func:`~subsoil.isoxml.geometry.read_boundary`), else the convex hull of the positions: the
area that was surveyed, the one outline a log knows (a log along one straight line has no area and so
no boundary). A given boundary that holds none of the positions is refused: it is another field's. The set goes
into ``OUT/TASKDATA/``, the folder a terminal looks for on a USB stick; it is written whole or not at
all, and an earlier one is replaced only when subsoil wrote it.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import shapely
from pyproj import CRS, Transformer

from ..errors import DataError
from ..runlog.gnss import parse_nmea, place_cycles
from ..runlog.reader import RunLogReader
from .geometry import from_wgs84, to_wgs84
from .model import Grid, TaskData, TimeLog
from .taskdata import TASKDATA_NAME, write_taskdata

__all__ = ["TASKDATA_FOLDER", "LOG_VALUES", "MAP_VALUES", "NO_FIXES", "taskdata_folder", "export_run_log",
           "write_log_taskdata", "write_map_taskdata", "lonlat_grid", "check_taskdata_out"]

#: The folder of a TaskData set (ISO 11783-10: TASKDATA on the transfer medium).
TASKDATA_FOLDER = "TASKDATA"
#: DDI key -> run log column, for a log's time log.
LOG_VALUES = {"setpoint_tillage_depth": "setpoint_depth_m", "actual_tillage_depth": "depth_measured_m",
              "actual_speed": "speed_m_s", "draught_force": "draught_n"}
#: DDI key -> map sample column, for a map's time log.
MAP_VALUES = {"actual_tillage_depth": "depth_used_m", "actual_speed": "speed_m_s", "draught_force": "draught_n",
              "dry_bulk_density": "bulk_density_ref"}
#: The message for a log without positions.
NO_FIXES = "no GNSS fixes: ISOXML needs positions"
_COMPLETED, _FROM_MACHINE = 4, 2  # TaskStatus 4 completed; DataTransferOrigin 2 mobile implement control system
_RMC_ONLY = -1  # runlog.gnss quality of a fix from RMC
_GNSS_FIX = 1  # PositionStatus 1: GNSS fix


def taskdata_folder(out: str | Path) -> Path:
    """``OUT/TASKDATA``: where a set written for ``--out OUT`` goes."""
    return Path(out) / TASKDATA_FOLDER


def _start_time(meta: dict, where: str) -> np.datetime64:
    text = (meta or {}).get("start_time")
    try:
        t = dt.datetime.fromisoformat(str(text))
    except ValueError:
        raise DataError(f"{where}: the log's start_time {text!r} is no ISO 8601 time; ISOXML records need "
                        f"the date and time") from None
    if t.tzinfo is None:
        raise DataError(f"{where}: the log's start_time {text!r} has no time zone; ISOXML records are in UTC")
    return np.datetime64(t.astimezone(dt.timezone.utc).replace(tzinfo=None), "ms")


def _times(start: np.datetime64, t_s: np.ndarray) -> np.ndarray:
    return start + np.rint(np.asarray(t_s, float) * 1000).astype("timedelta64[ms]")


def _client_name() -> int:
    from ..hardware.settings import load_realtime  # noqa: PLC0415 (the realtime preset only when a device is written)

    return load_realtime().isobus.name.value


def _hull(easting_m, northing_m, crs: CRS):
    # a hull that rounds to 0 m^2, the resolution of PartfieldArea, is a line the projection made a sliver of
    hull = shapely.convex_hull(shapely.multipoints(np.column_stack([easting_m, northing_m])))
    return to_wgs84(hull, crs) if hull.geom_type == "Polygon" and round(hull.area) > 0 else None


def _boundary(given, easting_m, northing_m, crs: CRS, where: str):
    """The partfield boundary: ``given`` (lon/lat) when it holds any of the positions, else the hull."""
    if given is None:
        return _hull(easting_m, northing_m, crs)
    if not shapely.contains_xy(from_wgs84(given, crs), np.asarray(easting_m), np.asarray(northing_m)).any():
        raise DataError(f"{where}: the boundary holds none of the {np.size(easting_m)} positions: is it this field's?")
    return given


def _values(columns: dict, mapping: dict) -> dict:
    return {k: np.asarray(columns[c], float) for k, c in mapping.items()
            if c in columns and np.isfinite(np.asarray(columns[c], float)).any()}


def check_taskdata_out(out: str | Path) -> Path:
    """Refuse, before any work, a folder ``out`` that cannot receive ``TASKDATA/``: a file in its place, a
    missing parent, or a ``TASKDATA`` there that subsoil did not write. Return the TASKDATA folder."""
    from ..compaction.outputs import check_products_folder  # noqa: PLC0415 (rasterio and GDAL only for a folder)

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DataError(f"{out}: is a file, expected a folder to put {TASKDATA_FOLDER}/ in")
    if not out.exists():
        parent = out.absolute().parent
        if not parent.is_dir():
            raise DataError(f"{out}: its parent folder {parent} does not exist")
        return taskdata_folder(out)
    return check_products_folder(taskdata_folder(out), "TaskData")


def _write(out: str | Path, td: TaskData) -> Path:
    from ..compaction.outputs import products_folder  # noqa: PLC0415 (rasterio and GDAL only for a folder)

    folder = check_taskdata_out(out)
    try:
        Path(out).mkdir(exist_ok=True)
    except OSError as exc:
        raise DataError(f"{out}: cannot make the folder ({exc.strerror})") from None
    with products_folder(folder, "TaskData") as tmp:
        write_taskdata(tmp, td)
    return folder / TASKDATA_NAME


def export_run_log(log: str | Path, out: str | Path, *, force: bool = False, boundary=None) -> dict:
    """``subsoil log export --format isoxml``: the run log ``log`` as ``out/TASKDATA``; return a summary
    (``rows``, and :func:`write_log_taskdata`'s). An existing ``out/TASKDATA`` is replaced only with
    ``force``. ``boundary``: the field's outline (lon/lat polygon), else the track's hull."""
    log, out = Path(log), Path(out)
    if taskdata_folder(out).exists() and not force:
        raise DataError(f"{taskdata_folder(out)}: already exists (give --force to replace it)")
    with RunLogReader(log) as reader:
        if reader.wal_note:
            raise DataError(f"{log}: {reader.wal_note}")
        cycles, meta, nmea = reader.cycles(), reader.meta, reader.nmea()
        undecodable = reader.nmea_undecodable
    summary = {"log": str(log), "out": str(out), "format": "isoxml", "rows": int(cycles["t_s"].size)}
    if undecodable:
        summary["nmea_undecodable"] = undecodable
    summary.update(write_log_taskdata(out, cycles, nmea, meta, where=str(log), boundary=boundary))
    summary["placed"] = summary["records"]
    return summary


def write_log_taskdata(out: str | Path, cycles: dict, nmea: list, meta: dict, *, designator: str = "Subsoiling",
                       client_name: int | None = None, where: str = "run log", boundary=None) -> dict:
    """Write the cycles of a run log as ``out/TASKDATA``; return a summary.

    Parameters
    ----------
    out : folder that receives ``TASKDATA/``.
    cycles : the log's cycle columns (:meth:`subsoil.runlog.RunLogReader.cycles`).
    nmea : its ``(t_s, sentence)`` rows.
    meta : its meta (``start_time`` gives the records' date and time).
    client_name : the 64-bit ISO NAME of the logging ECU (default the realtime preset's ``[isobus.name]``).
    boundary : the field's outline (lon/lat polygon); default the hull of the positions.

    Raises :class:`DataError` (:data:`NO_FIXES`) for a log without GNSS fixes.
    """
    fixes = parse_nmea(nmea)
    if len(fixes) < 2:
        raise DataError(f"{where}: {NO_FIXES}")
    start = _start_time(meta, where)
    placed = place_cycles(cycles["t_s"], fixes)
    keep = placed["index"]
    if keep.size == 0:
        raise DataError(f"{where}: no cycle lies inside the GNSS time span: nothing to place")
    t = np.asarray(cycles["t_s"], float)[keep]
    last_fix = np.clip(np.searchsorted(fixes.t_s, t, side="right") - 1, 0, len(fixes) - 1)
    status = np.where(fixes.quality[last_fix] == _RMC_ONLY, _GNSS_FIX, fixes.quality[last_fix])
    up = np.interp(t, fixes.t_s, fixes.altitude_m) if np.isfinite(fixes.altitude_m).all() else None
    hdop = fixes.hdop[last_fix] if np.isfinite(fixes.hdop).all() else None
    satellites = fixes.satellites[last_fix].astype(int) if np.isfinite(fixes.satellites).all() else None
    values = _values({c: np.asarray(v)[keep] for c, v in cycles.items() if c not in ("mode", "fault")}, LOG_VALUES)
    log = TimeLog(_times(start, t), placed["lat_deg"], placed["lon_deg"], up, status, values, hdop, satellites)
    boundary = _boundary(boundary, placed["easting_m"], placed["northing_m"], placed["crs"], where)
    td = TaskData(designator, boundary, timelogs=(log,), origin=_FROM_MACHINE, task_status=_COMPLETED,
                  client_name=_client_name() if client_name is None else client_name)
    path = _write(out, td)
    return {"taskdata": str(path), "records": int(keep.size), "ddis": sorted(values), "boundary": boundary is not None}


def lonlat_grid(grid, crs, key: str = "dry_bulk_density", zone_code: int = 1) -> Grid:
    """A map grid (:class:`subsoil.compaction.kriging.MapGrid`, square cells in ``crs``) as a latitude/longitude
    grid: cells as tall and wide in degrees as the map's cell is in metres at its centre, covering the map,
    each the value of the map cell its centre falls in (NaN outside the map or where it has none)."""
    crs = CRS.from_user_input(crs)
    inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    res = float(grid.resolution_m)
    x0, x1 = grid.x_m[0] - res / 2, grid.x_m[-1] + res / 2
    y0, y1 = grid.y_m[-1] - res / 2, grid.y_m[0] + res / 2
    lon_c, lat_c = inv.transform([x0, x1, x0, x1], [y0, y0, y1, y1])
    xc, yc = (x0 + x1) / 2, (y0 + y1) / 2
    lons, lats = inv.transform([xc, xc + res, xc], [yc, yc, yc + res])
    d_east, d_north = lons[1] - lons[0], lats[2] - lats[0]
    south, west = min(lat_c), min(lon_c)
    rows = int(np.ceil((max(lat_c) - south) / d_north))
    cols = int(np.ceil((max(lon_c) - west) / d_east))
    lat = south + (np.arange(rows) + 0.5) * d_north
    lon = west + (np.arange(cols) + 0.5) * d_east
    glon, glat = np.meshgrid(lon, lat)
    ex, ny = fwd.transform(glon.ravel(), glat.ravel())
    values = np.asarray(grid.sample(ex, ny), float).reshape(rows, cols)
    return Grid(float(south), float(west), float(d_north), float(d_east), {key: values}, zone_code)


def write_map_taskdata(out: str | Path, samples, grid, *, meta: dict | None = None, designator: str = "Compaction map",
                       client_name: int | None = None, where: str = "map", boundary=None) -> dict:
    """Write a map (:class:`subsoil.compaction.process.Samples` and their kriged grid) as ``out/TASKDATA``.

    The samples become a time log when ``meta`` gives the log's ``start_time`` (a CSV log has none; the
    grid and boundary are written all the same). ``boundary``: the field's outline (lon/lat polygon),
    else the samples' hull. Returns a summary.
    """
    p = samples.points
    if not len(samples):
        raise DataError(f"{where}: {NO_FIXES}")
    g = lonlat_grid(grid, samples.crs)
    timelogs = ()
    if meta and meta.get("start_time"):
        status = np.asarray(p.get("fix_quality", np.full(len(samples), _GNSS_FIX)), float)
        status = np.where(np.isfinite(status) & (status >= 0), status, _GNSS_FIX).astype(int)
        timelogs = (TimeLog(_times(_start_time(meta, where), p["t_s"]), np.asarray(p["lat_deg"], float),
                            np.asarray(p["lon_deg"], float), None, status, _values(p, MAP_VALUES)),)
    boundary = _boundary(boundary, p["easting_m"], p["northing_m"], samples.crs, where)
    td = TaskData(designator, boundary, timelogs=timelogs, grid=g, origin=_FROM_MACHINE, task_status=_COMPLETED,
                  client_name=(_client_name() if timelogs else 0) if client_name is None else client_name)
    path = _write(out, td)
    rows, cols = g.shape
    return {"taskdata": str(path), "grid_rows": rows, "grid_columns": cols,
            "records": len(timelogs[0]) if timelogs else 0, "boundary": boundary is not None}
