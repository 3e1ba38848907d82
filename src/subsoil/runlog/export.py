"""Export a run log's cycles to CSV, Parquet or GeoPackage.

CSV and Parquet hold every cycle with the columns of :data:`~subsoil.runlog.schema.CYCLE_COLUMNS`
(empty cell / null where NULL); Parquet also carries the log's meta in its schema metadata. The
GeoPackage holds one point per cycle inside the GNSS span (UTM of the first fix), with the cycle
columns plus ``lat_deg``, ``lon_deg``; a log without GNSS is refused with a clear message.
ISO 11783-10 TaskData is :func:`subsoil.isoxml.export.export_run_log`'s: ISOXML builds on the run log,
not the other way round.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..errors import DataError
from .gnss import parse_nmea, place_cycles
from .reader import RunLogReader
from .schema import CYCLE_COLUMNS, CYCLE_TEXT

__all__ = ["FORMATS", "export_log"]

FORMATS = ("csv", "parquet", "gpkg")


def export_log(log: str | Path, out: str | Path, fmt: str, *, force: bool = False) -> dict:
    """Write the cycles of ``log`` to ``out`` as ``fmt``; return a summary (rows, columns, ...).

    An existing ``out`` is replaced only with ``force`` (and never when it is a run log): an export
    name mistyped onto someone's file must not silently destroy it.
    """
    if fmt not in FORMATS:
        raise DataError(f"export format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    out = Path(out)
    _refuse_overwriting_a_log(Path(log), out)
    if out.is_file() and not force:
        raise DataError(f"{out}: already exists (give --force to replace it)")
    with RunLogReader(log) as reader:
        if reader.wal_note:  # an empty export would look like a run that logged nothing
            raise DataError(f"{log}: {reader.wal_note}")
        cycles = reader.cycles()
        meta = reader.meta
        nmea = reader.nmea() if fmt == "gpkg" else []
        undecodable = reader.nmea_undecodable
    summary = {"log": str(log), "out": str(out), "format": fmt, "rows": int(cycles["t_s"].size)}
    if undecodable:
        summary["nmea_undecodable"] = undecodable
    if fmt == "csv":
        _write_csv(out, cycles)
    elif fmt == "parquet":
        _write_parquet(out, cycles, meta)
    else:
        summary.update(_write_gpkg(out, cycles, nmea))
    summary["columns"] = list(cycles) + (["lat_deg", "lon_deg"] if fmt == "gpkg" else [])
    return summary


def _refuse_overwriting_a_log(log: Path, out: Path) -> None:
    # an export is a copy; the run log is the recording, so writing over one would lose the run
    if out.exists() and log.exists() and out.samefile(log):
        raise DataError(f"{out}: --out is the run log being exported; choose another file name")
    if out.is_file():
        try:
            with RunLogReader(out):
                pass
        except DataError:
            return  # not a run log: an earlier export, free to replace
        raise DataError(f"{out}: is a subsoil run log (refusing to overwrite it with an export)")


def _write_csv(out: Path, cycles: dict[str, np.ndarray]) -> None:
    cols = list(cycles)
    n = cycles["t_s"].size
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(n):
            w.writerow([_cell(cycles[c][i]) for c in cols])


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    f = float(v)
    return "" if math.isnan(f) else repr(f)  # repr: shortest text that reads back bit-identical


def _arrow_columns(cycles: dict[str, np.ndarray]) -> dict:
    import pyarrow as pa  # noqa: PLC0415 (start-up: pyarrow only when Parquet is written)

    cols = {}
    for c, v in cycles.items():
        if c in CYCLE_TEXT:
            cols[c] = pa.array(list(v), type=pa.string())
        else:
            cols[c] = pa.array(v, type=pa.float64(), mask=np.isnan(v))
    return cols


def _write_parquet(out: Path, cycles: dict[str, np.ndarray], meta: dict) -> None:
    import pyarrow as pa  # noqa: PLC0415 (start-up: pyarrow only when Parquet is written)
    import pyarrow.parquet as pq  # noqa: PLC0415

    table = pa.table(_arrow_columns(cycles))
    table = table.replace_schema_metadata({"subsoil_runlog_meta": json.dumps(meta)})
    pq.write_table(table, out)


def _write_gpkg(out: Path, cycles: dict[str, np.ndarray], nmea: list) -> dict:
    import pyogrio.errors  # noqa: PLC0415 (start-up: GDAL and shapely only when a GeoPackage is written)
    import pyogrio.raw  # noqa: PLC0415
    import shapely  # noqa: PLC0415

    if not nmea:
        raise DataError("run log has no GNSS (no NMEA sentences): cannot write a GeoPackage; "
                        "export csv or parquet instead")
    placed = place_cycles(cycles["t_s"], parse_nmea(nmea))
    keep = placed["index"]
    if keep.size == 0:
        raise DataError("run log has no cycles inside the GNSS time span: nothing to place on the map")
    geom = shapely.to_wkb(shapely.points(placed["easting_m"], placed["northing_m"]))
    fields, data = [], []
    for c in CYCLE_COLUMNS:
        v = cycles[c][keep]
        fields.append(c)
        data.append(np.array([x if x is not None else "" for x in v], dtype=object) if c in CYCLE_TEXT else v)
    fields += ["lat_deg", "lon_deg"]
    data += [placed["lat_deg"], placed["lon_deg"]]
    if out.exists():
        out.unlink()  # GDAL would add a layer to an existing GeoPackage rather than replace it
    try:
        pyogrio.raw.write(str(out), geom, data, fields, layer="cycles", driver="GPKG", geometry_type="Point",
                          crs=placed["crs"].to_wkt())
    except pyogrio.errors.DataSourceError as exc:  # GDAL's words for a folder that is missing or read-only
        raise DataError(f"{out}: cannot write the GeoPackage ({exc})") from None
    return {"placed": int(keep.size), "crs": placed["crs"].to_string()}
