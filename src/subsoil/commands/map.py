"""``subsoil map LOG``: bulk-density map at a fixed depth from a run log or a CSV log."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError
from ._common import add_json, emit, memory_limit_bytes, progress

if TYPE_CHECKING:  # the library is imported when the command runs, not at start-up
    from ..compaction.model import DraughtModel


def register(sub) -> None:
    p = sub.add_parser("map", help="bulk-density map (GeoPackage, GeoTIFF, PNG, CSV) from a compaction log")
    p.add_argument("log", metavar="LOG", help="subsoil run log (.sqlite) or CSV log (columns in the README)")
    p.add_argument("--reference-depth", type=float, default=None, metavar="M",
                   help="map depth in metres (default from the mapping preset, 0.15)")
    p.add_argument("--resolution", type=float, default=None, metavar="M", help="cell size in metres (default 1)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory (default LOG-map next to the log); a rerun replaces it whole, a folder "
                        "holding files of your own is refused")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="draught model: TOML preset or calibration JSON (default: illustrative coefficients)")
    p.add_argument("--mapping", default="mapping", metavar="NAME|FILE",
                   help="mapping preset: gates, processing, kriging (default mapping)")
    p.add_argument("--depth-offset", type=float, default=None, metavar="M",
                   help="sinkage correction subtracted from the measured depth (default: from the log's "
                        "depth checks, else the preset)")
    p.add_argument("--cores", default=None, metavar="CSV",
                   help="calibrate the draught model first against core samples (columns lat_deg, lon_deg, "
                        "bulk_density_mg_m3; cores taken in the tine furrow at its working depth)")
    p.add_argument("--isoxml", default=None, metavar="DIR",
                   help="also write the map as ISO 11783-10 TaskData in DIR/TASKDATA/ (a type-2 grid of bulk density, "
                        "the samples as a time log, the surveyed area as the partfield boundary)")
    p.add_argument("--boundary", default=None, metavar="FILE",
                   help="with --isoxml: the field's boundary (a polygon layer: GeoPackage, shapefile, GeoJSON) as the "
                        "partfield's outline instead of the surveyed area")
    p.add_argument("--ignore-depth", action="store_true",
                   help="assume the set depth instead of the measured one (to see what depth costs)")
    add_json(p)
    p.set_defaults(func=run)


def load_model_arg(path: str | None) -> DraughtModel:
    """The draught model named on the command line: None -> illustrative; .json -> calibration; else TOML."""
    from ..compaction.model import DraughtModel, load_draught_model  # noqa: PLC0415
    from ..lti import read_json  # noqa: PLC0415

    if path is None:
        return load_draught_model()
    if str(path).endswith(".json"):
        obj = read_json(path, "draught model")
        return DraughtModel.from_dict(obj.get("model", obj) if isinstance(obj, dict) else obj, where=str(path))
    return load_draught_model(path)


def _offset_text(summary: dict) -> str:
    """How the sinkage correction was found and what its uncertainty is worth on the map."""
    n = summary["counts"].get("depth_checks", 0)
    if summary.get("depth_calibration_sd") is not None:
        return (f" +- {summary['depth_offset_se_m'] * 1000:.1f} mm ({n} depth checks; "
                f"+-{summary['depth_calibration_sd']:.3f} Mg m^-3 on the whole map)")
    if summary.get("depth_offset_from") == "depth checks":
        return " mm (1 depth check: its uncertainty is unknown; take at least 2)" if n == 1 else f" mm ({n} depth checks)"
    return {"given": " mm (given)", "preset": " mm (mapping preset; no depth checks)",
            "none": " mm"}[summary.get("depth_offset_from", "preset")]


def _text(summary: dict) -> str:
    c = summary["counts"]
    m = summary["model"]
    g = summary["grid"]
    lines = [
        f"map of {summary['points']} samples ({c.get('windows', 0)} windows) at "
        f"{summary['reference_depth_m'] * 100:.0f} cm, {summary['crs']}, {summary['method']}",
        f"draught model: {'ILLUSTRATIVE coefficients (not calibrated)' if m['illustrative'] else m['source']}"
        f" ({', '.join(f'{t} {c:+.4g}' for t, c in zip(m['terms'], m['coefficients']))})",
        f"depth: {summary['depth_source']}"
        + (f", {summary['depth_method']}" if summary.get("depth_method") else "")
        + f", sinkage correction {summary['depth_offset_m'] * 1000:.1f}" + _offset_text(summary),
        f"cycles {c['cycles']}: gnss gap {c['gnss_gap']}, NaN {c['nan_values']}, hdop {c['hdop']}, "
        + (f"before the sensor's lead {c['before_sensor']}, " if c.get("before_sensor") else "")
        + f"speed gate {c['speed_gate']}, depth gate {c['depth_gate']}, draught gate {c['draught_gate']}, "
        f"trimmed {c['trimmed']}",
    ]
    if summary["calibration"]:
        cal = summary["calibration"]
        lines.append(f"calibrated on {cal['n']} cores: R^2 {cal['r2_draught']:.3f}, draught RMSE "
                     f"{cal['rmse_draught_kn']:.3f} kN, bulk density RMSE {cal['rmse_bulk_density_mg_m3']:.3f} "
                     f"(CV {cal['cv_rmse_bulk_density_mg_m3']:.3f}) Mg m^-3, r {cal['r_bulk_density']:.2f}")
        mm = cal["model"]
        lines += [f"  {t:>8} = {c:+.5g} +- {e:.2g} {u}" for t, c, e, u in
                  zip(mm["terms"], mm["coefficients"], mm["standard_errors"], mm["units"])]
    if summary["variogram"]:
        v = summary["variogram"]
        lines.append(f"variogram: {v['model']}, sill {v['sill']:.4g}, nugget {v['nugget']:.3g} (Mg m^-3)^2, "
                     f"integral scale {v['integral_scale_m']:.1f} m, R^2 {v['r2']:.2f}")
    if g["bulk_density_mean"] is not None:
        lines.append(f"grid {g['nx']} x {g['ny']} at {g['resolution_m']:g} m: bulk density "
                     f"{g['bulk_density_min']:.3f}..{g['bulk_density_max']:.3f}, mean {g['bulk_density_mean']:.3f} Mg m^-3")
    lines += [f"{kind:8s} {path}" for kind, path in summary["outputs"].items()]
    return "\n".join(lines)


def run(args) -> int:
    log = Path(args.log)
    from ..compaction.calibrate import read_cores  # noqa: PLC0415
    from ..compaction.mapping import check_map_options, make_map  # noqa: PLC0415
    from ..compaction.settings import load_mapping_settings  # noqa: PLC0415

    settings = load_mapping_settings(args.mapping)
    check_map_options(reference_depth_m=args.reference_depth, resolution_m=args.resolution,
                      depth_offset_m=args.depth_offset, processing=settings.processing)  # before reading the log
    model = load_model_arg(args.model)
    cores = read_cores(args.cores) if args.cores else None
    out = Path(args.out) if args.out else log.with_name(f"{log.stem}-map")
    data, boundary = log, None
    if args.boundary and not args.isoxml:
        raise ConfigError("--boundary is the TaskData's partfield outline: give it with --isoxml DIR")
    if args.isoxml:
        from ..compaction.process import read_log  # noqa: PLC0415 (start-up: the library when the command runs)
        from ..isoxml.export import check_taskdata_out, write_map_taskdata  # noqa: PLC0415 (lxml only with --isoxml)
        from ..isoxml.geometry import read_boundary  # noqa: PLC0415

        check_taskdata_out(args.isoxml)  # before the work
        boundary = read_boundary(args.boundary) if args.boundary else None
        data = read_log(log)  # read once: the TaskData's time log needs the log's start time
    result = make_map(data, model, settings, out_dir=out, reference_depth_m=args.reference_depth,
                      resolution_m=args.resolution, depth_source="setpoint" if args.ignore_depth else "measured",
                      depth_offset_m=args.depth_offset, cores=cores, max_bytes=memory_limit_bytes())
    summary = result.summary()
    if args.isoxml:
        iso = write_map_taskdata(args.isoxml, result.samples, result.grid, meta=data.meta, where=str(log),
                                 boundary=boundary)
        summary["outputs"]["isoxml"] = iso["taskdata"]
        summary["isoxml"] = iso
    for w in summary["warnings"]:
        progress(args, f"subsoil map: warning: {w}")
    emit(args, summary, _text(summary))
    return 0
