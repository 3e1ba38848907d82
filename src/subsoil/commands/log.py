"""``subsoil log export``: a run log's cycles to CSV, Parquet, GeoPackage or ISOXML TaskData; ``subsoil log show``: its summary."""

from __future__ import annotations

from ..errors import ConfigError
from ..runlog import FORMATS, RunLogReader, export_log
from ._common import add_json, emit

#: The run log's own formats, and ISO 11783-10 TaskData, which the isoxml package builds on the log.
EXPORT_FORMATS = (*FORMATS, "isoxml")


def register(sub) -> None:
    p = sub.add_parser("log", help="inspect and export run logs (SQLite)")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True, parser_class=type(p))
    ex = verbs.add_parser("export", help="write the cycles of a run log as CSV, Parquet, GeoPackage or ISO 11783-10 "
                                         "TaskData (isoxml)")
    ex.add_argument("log", metavar="LOG", help="run log file (.sqlite)")
    ex.add_argument("--format", choices=EXPORT_FORMATS, required=True, help="output format")
    ex.add_argument("--out", required=True, metavar="FILE|DIR",
                    help="output file (an existing one only with --force); for isoxml the folder that receives "
                         "TASKDATA/ (the USB stick's root for a terminal)")
    ex.add_argument("--force", action="store_true", help="replace an existing --out file (never a run log)")
    ex.add_argument("--boundary", default=None, metavar="FILE",
                    help="isoxml: the field's boundary (a polygon layer: GeoPackage, shapefile, GeoJSON) as the "
                         "partfield's outline (default: the outline of the track)")
    add_json(ex)
    ex.set_defaults(func=run_export)
    show = verbs.add_parser("show", help="print a run log's meta, cycle count, faults and GNSS count")
    show.add_argument("log", metavar="LOG")
    add_json(show)
    show.set_defaults(func=run_show)


def run_export(args) -> int:
    if args.format == "isoxml":
        from ..isoxml.export import export_run_log  # noqa: PLC0415 (lxml and shapely only for this format)
        from ..isoxml.geometry import read_boundary  # noqa: PLC0415

        boundary = None if args.boundary is None else read_boundary(args.boundary)
        summary = export_run_log(args.log, args.out, force=args.force, boundary=boundary)
    elif args.boundary is not None:
        raise ConfigError(f"--boundary is for --format isoxml (a partfield's outline), not {args.format}")
    else:
        summary = export_log(args.log, args.out, args.format, force=args.force)
    text = f"{summary['rows']} cycles of {args.log} -> {summary.get('taskdata', args.out)} ({args.format})"
    if args.format == "isoxml":
        text += (f"; {summary['records']} time-log records on GNSS positions, DDIs {', '.join(summary['ddis'])}"
                 + ("; the partfield boundary from " + args.boundary if args.boundary
                    else "" if summary["boundary"] else "; no partfield boundary (the track encloses no area)"))
    elif "placed" in summary:
        text += f"; {summary['placed']} placed on GNSS positions, CRS {summary['crs']}"
    if summary.get("nmea_undecodable"):
        text += f"; {summary['nmea_undecodable']} NMEA sentences not UTF-8 text, skipped"
    emit(args, summary, text)
    return 0


def run_show(args) -> int:
    with RunLogReader(args.log) as r:
        meta, n, faults, n_nmea = r.meta, len(r), r.faults(), len(r.nmea())
        t = r.cycles(["t_s"])["t_s"]
        stopped, wal_note, undecodable = r.stopped, r.wal_note, r.nmea_undecodable
    duration = float(t[-1] - t[0]) if t.size else 0.0
    obj = {"log": args.log, "meta": meta, "cycles": n, "duration_s": duration, "nmea": n_nmea,
           "nmea_undecodable": undecodable, "faults": faults, "stopped": stopped, "wal_note": wal_note}
    lines = [f"run log {args.log} (schema {meta['schema_version']}, subsoil {meta['subsoil_version']})",
             f"started {meta['start_time']}, machine preset {meta['machine_preset'] or '-'}",
             f"controller {(meta['controller'] or {}).get('type', 'none')}",
             f"{n} cycles over {duration:.2f} s, {n_nmea} NMEA sentences"
             + (f" ({undecodable} more not UTF-8 text, skipped)" if undecodable else "") + f", {len(faults)} faults"]
    if not stopped:
        lines.append("NOT STOPPED: the log has no stop event; the run was cut short (killed, power lost or "
                     "an error) and the log ends at its last commit")
    if wal_note:
        lines.append(f"WARNING: {wal_note}")
    for f in faults:
        cleared = "active" if f["cleared_t_s"] is None else f"cleared at {f['cleared_t_s']:.3f} s"
        lines.append(f"  fault {f['kind']} at {f['t_s']:.3f} s: {f['reason']} ({cleared})")
    emit(args, obj, "\n".join(lines))
    return 0
