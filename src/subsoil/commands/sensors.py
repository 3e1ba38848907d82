"""``subsoil sensors``: the paper's sensor test, pendulum wheel against the UC2000 ultrasonic; and
``subsoil sensors calibrate-lvdt``, the wheel sensor's calibration on a real machine.

For each surface the frame is carried over ``--lines`` clean lines (stubble removed) and, when the field
has stubble, one more line with it; per line the standard deviation and mean of wheel minus ultrasonic
frame height, and per surface the wheel's sinkage correction (mean over the clean lines).

``calibrate-lvdt`` records LVDT volts at known frame heights (``--live`` from the sensors preset's
source, prompting for each height, or a ``--csv`` table ``height_m,lvdt_v``), fits the frame height as
a polynomial of the volts with the order chosen by leave-one-out (:mod:`subsoil.sensors.lvdt`),
reports the residuals, and with ``--out`` writes ``[lvdt_calibration]`` (and, from ``--spade-checks``,
``[sinkage]``) into a copy of the sensors preset — never into the presets installed with subsoil.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ._common import add_json, add_preset, check_at_least, check_positive, emit, figure_file, progress, seed_number

DEFAULT_SURFACES = ("asphalt", "soil-road", "field-a")
#: what the paper reports of its sensor test: the stubble line, and the clean lines' upper figure
PAPER = {"stubble_sd_m": 0.039, "clean_sd_max_m": 0.007}
MM = 1000.0


def register(sub) -> None:
    p = sub.add_parser("sensors", help="sensor test: wheel vs ultrasonic on asphalt, soil road, stubble field")
    p.add_argument("--field", nargs="+", default=list(DEFAULT_SURFACES), metavar="NAME|FILE",
                   help="field presets or TOML files (default: asphalt soil-road field-a)")
    p.add_argument("--lines", type=int, default=5, metavar="N",
                   help="clean lines per surface (default 5, as in the paper); a stubble line is added on fields with stubble")
    p.add_argument("--sets", type=int, default=10, metavar="N",
                   help="repetitions of the paper's set of lines on fresh random lines; the summary is their median "
                        "and 10-90 %% spread (default 10)")
    p.add_argument("--seed", type=seed_number, default=None,
                   help="random seed of the fields and sensor noise (default fresh, printed)")
    p.add_argument("--speed", type=float, default=0.5, metavar="M/S",
                   help="forward speed, m/s (default 0.5, the paper's survey speed)")
    p.add_argument("--length", type=float, default=30.0, metavar="M", help="length of each line, m (default 30)")
    p.add_argument("--rate", type=float, default=300.0, metavar="HZ", help="simulation rate, Hz (default 300)")
    p.add_argument("--plot", type=figure_file, metavar="PNG", help="also draw both sensors' frame heights along one clean and the stubble line")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)
    actions = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    _register_calibrate(actions)


def _check(args) -> None:
    check_at_least("--lines", args.lines, 1, error=ConfigError)
    check_at_least("--sets", args.sets, 1, error=ConfigError)
    for name, unit in (("speed", "m/s"), ("length", "m"), ("rate", "Hz")):
        check_positive(f"--{name}", getattr(args, name), unit, error=ConfigError)


def run(args) -> int:
    _check(args)
    from ..machine import load_machine  # noqa: PLC0415 (the models when the test runs, not at start-up)
    from ..plant.field import load_field  # noqa: PLC0415
    from ..sensors.comparison import compare_sensors, has_stubble  # noqa: PLC0415

    machine = load_machine(args.preset)
    fields = [(name, load_field(name)) for name in args.field]  # validate all before the long part
    from ..sim.rng import generator  # noqa: PLC0415
    from ..sim.trials import fresh_seed  # noqa: PLC0415

    seed = fresh_seed(args.seed)
    rng = generator("sensor comparison", seed)
    results = []
    for name, field in fields:
        progress(args, f"sensors: {name} ...")
        results.append(compare_sensors(
            machine, field, name=name, clean_lines=args.lines, stubble_line=has_stubble(field),
            speed_m_s=args.speed, length_m=args.length, rate_hz=args.rate, rng=rng, sets=args.sets,
        ))
    obj = {
        "settings": {"lines": args.lines, "sets": args.sets, "seed": seed, "speed_m_s": args.speed, "length_m": args.length,
                     "rate_hz": args.rate, "machine": args.preset,
                     "machine_sinkage_correction_m": machine.wheel_sensor.sinkage_correction},
        "surfaces": [_surface_obj(r) for r in results],
        "paper": PAPER,
    }
    if args.plot:
        _plot(results, args.plot)
        obj["plot"] = args.plot
    emit(args, obj, _text(obj))
    return 0


def _spread(values: np.ndarray) -> dict | None:
    """Median and 10-90 % spread of a per-set figure (m), None when no set has it."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None
    return {"median": float(np.median(v)), "p10": float(np.percentile(v, 10)), "p90": float(np.percentile(v, 90))}


def _surface_obj(r) -> dict:
    per_set = r.per_set()
    return {
        "surface": r.surface,
        "lines": [{"set": line.set + 1, "line": line.line, "stubble": line.stubble, "sd_m": line.sd_m,
                   "mean_m": line.mean_m, "wheel_airborne_fraction": line.wheel_airborne_fraction,
                   "fused_sinkage_m": line.fused_sinkage_m} for line in r.lines],
        "per_set": {k: [None if not np.isfinite(x) else float(x) for x in v] for k, v in per_set.items()},
        "clean_sd_max_m": _spread(per_set["clean_sd_max_m"]),
        "stubble_sd_m": _spread(per_set["stubble_sd_m"]),
        "sinkage_correction_m": r.sinkage_correction_m,
        "configured_sinkage_m": r.configured_sinkage_m,
    }


def _mm(value) -> str:
    return "-" if value is None else f"{value * MM:.1f}"


def _spread_mm(s: dict | None) -> str:
    return "-" if s is None else f"{_mm(s['median'])} ({_mm(s['p10'])}-{_mm(s['p90'])})"


def _text(obj: dict) -> str:
    s = obj["settings"]
    lines = [
        f"sensor test: wheel minus ultrasonic frame height; {s['lines']} clean lines per surface (and a stubble "
        f"line on a field with stubble), {s['sets']} sets of them, {s['length_m']:g} m at {s['speed_m_s']:g} m/s, "
        f"seed {s['seed']}",
        "",
        "the first set, line by line:",
        f"{'surface':<12} {'line':>4}  {'cover':<7} {'sd (mm)':>8} {'mean (mm)':>10} {'fused sinkage (mm)':>19} "
        f"{'wheel airborne':>15}",
    ]
    for surf in obj["surfaces"]:
        for line in (x for x in surf["lines"] if x["set"] == 1):
            lines.append(f"{surf['surface']:<12} {line['line']:>4}  {'stubble' if line['stubble'] else 'clean':<7} "
                         f"{_mm(line['sd_m']):>8} {_mm(line['mean_m']):>10} {_mm(line['fused_sinkage_m']):>19} "
                         f"{100 * line['wheel_airborne_fraction']:>14.1f}%")
    lines += [
        "",
        f"over the {s['sets']} sets, median (10-90 %):",
        f"{'surface':<12} {'largest clean-line sd':>22} {'stubble-line sd':>18} {'sinkage correction':>19} "
        f"{'field sinkage':>14}   (mm)",
    ]
    for surf in obj["surfaces"]:
        lines.append(f"{surf['surface']:<12} {_spread_mm(surf['clean_sd_max_m']):>22} {_spread_mm(surf['stubble_sd_m']):>18} "
                     f"{_mm(surf['sinkage_correction_m']):>19} {_mm(surf['configured_sinkage_m']):>14}")
    paper = obj["paper"]
    lines += [
        "",
        f"paper: stubble line {_mm(paper['stubble_sd_m'])} mm, clean lines {_mm(paper['clean_sd_max_m'])} mm and smaller; "
        f"machine preset's correction {_mm(s['machine_sinkage_correction_m'])} mm",
    ]
    for surf in obj["surfaces"]:
        if surf["stubble_sd_m"] is None:
            continue
        lines.append(f"{surf['surface']}: " + "; ".join(
            f"{what} {_mm(surf[key]['median'])} mm against the paper's {_mm(paper[key])} "
            f"({'within' if surf[key]['p10'] <= paper[key] <= surf[key]['p90'] else 'OUTSIDE'} the 10-90 % spread)"
            for key, what in (("stubble_sd_m", "stubble line"), ("clean_sd_max_m", "largest clean line"))))
    return "\n".join(lines)


def _plot(results, path: str) -> None:
    """One panel per surface: both sensors' frame height along line 1 and, if any, the stubble line."""
    from ..report.figures import plt, save  # noqa: PLC0415 (matplotlib only when asked)

    fig, axes = plt.subplots(len(results), 1, figsize=(9, 2.6 * len(results)), squeeze=False, sharex=True)
    for ax, r in zip(axes[:, 0], results):
        d = r.driven
        # rows of the driven lines: every set's clean lines, then every set's stubble line
        n_clean = sum(not line.stubble for line in r.lines)
        rows = [0] + ([n_clean] if any(line.stubble for line in r.lines) else [])
        for b, (c_w, c_u) in zip(rows, (("tab:blue", "tab:orange"), ("navy", "tab:red"))):
            label = "stubble line" if b == n_clean else f"line {b + 1}"
            ax.plot(d.x_m, d.wheel_m[b] * MM, color=c_w, lw=1.0, label=f"wheel, {label}")
            ax.plot(d.x_m, d.ultrasonic_m[b] * MM, color=c_u, lw=0.8, alpha=0.8, label=f"ultrasonic, {label}")
        ax.set_ylabel("frame height (mm)")
        ax.set_title(f"{r.surface}: clean sd {r.clean_sd_m * MM:.1f} mm, sinkage correction "
                     f"{r.sinkage_correction_m * MM:.1f} mm")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left", fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("wheel position along the line (m)")
    fig.suptitle("Sensor test: pendulum wheel vs ultrasonic frame height")
    save(fig, path)


# --- calibrate-lvdt -------------------------------------------------------------------------------
def _register_calibrate(actions) -> None:
    from ..hardware.sources.settings import DEFAULT_SENSORS  # noqa: PLC0415

    c = actions.add_parser("calibrate-lvdt", help="fit the LVDT calibration (and the sinkage correction) of a real wheel sensor",
                           description="Record LVDT volts at known frame heights (live or from a CSV), fit the "
                                       "frame height as a polynomial of the volts (order by leave-one-out), and "
                                       "write it into a sensors preset file of yours.")
    src = c.add_mutually_exclusive_group()
    src.add_argument("--csv", metavar="FILE", help="calibration table with columns height_m,lvdt_v")
    src.add_argument("--live", action="store_true", help="record from the sensors preset's LVDT, prompting for each height")
    c.add_argument("--sensors", default=DEFAULT_SENSORS, metavar="NAME|FILE",
                   help=f"sensors preset: the LVDT source of --live and the base of --out (default {DEFAULT_SENSORS})")
    c.add_argument("--heights", type=float, nargs="+", metavar="M",
                   help="--live: the frame heights to set, in order (default: type each height at the prompt)")
    c.add_argument("--samples", type=int, default=20, metavar="N", help="--live: readings averaged per height (default 20)")
    c.add_argument("--interval", type=float, default=0.05, metavar="S",
                   help="--live: time between readings, s (default 0.05)")
    c.add_argument("--order", type=int, metavar="K", help="polynomial order (default: chosen by leave-one-out)")
    c.add_argument("--max-order", type=int, default=4, metavar="K", help="highest order tried (default 4)")
    c.add_argument("--spade-checks", metavar="FILE",
                   help="spade-check depths against the wheel's depths (spade_depth_m,measured_depth_m): the sinkage correction")
    c.add_argument("--applied-sinkage", type=float, default=0.0, metavar="M",
                   help="sinkage correction already in measured_depth_m, m (default 0: the wheel's raw depth)")
    c.add_argument("--out", metavar="FILE.toml", help="write the sensors preset with the calibration here")
    add_json(c)
    c.set_defaults(func=run_calibrate)


def _check_calibrate(args) -> None:
    from ..errors import DataError  # noqa: PLC0415

    if not (args.csv or args.live or args.spade_checks):
        raise DataError("give the calibration points (--csv FILE or --live), or --spade-checks FILE, or both")
    if args.heights and not args.live:
        raise DataError("--heights is for --live recording")
    check_at_least("--samples", args.samples, 1)
    check_at_least("--max-order", args.max_order, 1)
    check_at_least("--order", args.order, 1)
    if not (np.isfinite(args.interval) and args.interval >= 0):
        raise DataError(f"--interval must be >= 0 s, got {args.interval:g}")
    for h in args.heights or ():
        check_positive("--heights", h, "m")
    if not np.isfinite(args.applied_sinkage):
        raise DataError(f"--applied-sinkage must be a finite number of m, got {args.applied_sinkage:g}")
    if args.out:
        _check_out(args.out, args.sensors)


def _installed_presets():
    from importlib import resources  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    return Path(str(resources.files("subsoil") / "presets")).resolve()


def _check_out(out: str, sensors: str) -> None:
    from pathlib import Path  # noqa: PLC0415

    from ..errors import DataError  # noqa: PLC0415

    path = Path(out).expanduser()
    if path.suffix != ".toml":
        raise DataError(f"{out}: --out must be a .toml file (a sensors preset)")
    if _installed_presets() in path.resolve().parents:
        raise DataError(f"{out}: --out is inside the presets installed with subsoil; write a file of your own "
                        "(e.g. --out my-sensors.toml) and pass it as --sensors")
    if path.exists() and not (Path(sensors).exists() and path.resolve() == Path(sensors).resolve()):
        raise DataError(f"{out}: exists and is not the --sensors preset; to update it pass it as --sensors too, "
                        "or choose a new file")


def _record_live(args, settings) -> tuple[np.ndarray, np.ndarray]:
    """Prompt for each height on the terminal and average the LVDT there."""
    import sys  # noqa: PLC0415

    from ..errors import DataError  # noqa: PLC0415
    from ..hardware.sources import open_sensor_source  # noqa: PLC0415
    from ..sensors.lvdt import average_lvdt  # noqa: PLC0415

    heights, volts = [], []
    planned = list(args.heights or ())
    source = open_sensor_source(settings)  # missing hardware is reported before any prompt
    try:
        if not sys.stdin.isatty():
            raise DataError("--live prompts for each frame height: run it in a terminal, or give the points with --csv")
        while True:
            if planned:
                if len(heights) == len(planned):
                    break
                h = planned[len(heights)]
                if input(f"set the frame height to {h:.4g} m, then press Enter (q to stop): ").strip().lower() == "q":
                    break
            else:
                text = input("frame height now (m), empty to finish: ").strip()
                if not text:
                    break
                try:
                    h = float(text)
                except ValueError:
                    print(f"  {text!r} is not a number of metres", file=sys.stderr)
                    continue
                if not (np.isfinite(h) and h > 0):
                    print(f"  the height must be > 0 m, got {text}", file=sys.stderr)
                    continue
            mean, sd = average_lvdt(source, args.samples, args.interval)
            heights.append(h)
            volts.append(mean)
            print(f"  {h:.4g} m: {mean:.5g} V (sd {sd * 1e3:.2f} mV over {args.samples} readings)", file=sys.stderr)
    finally:
        source.close()
    return np.asarray(heights), np.asarray(volts)


def run_calibrate(args) -> int:
    import datetime as _dt  # noqa: PLC0415

    from ..hardware.sources import load_sensors  # noqa: PLC0415
    from ..hardware.sources.settings import LvdtCalibrationSettings, SinkageSettings  # noqa: PLC0415
    from ..sensors.lvdt import fit_lvdt, read_lvdt_table, read_spade_checks, sinkage_from_checks  # noqa: PLC0415

    _check_calibrate(args)
    settings = load_sensors(args.sensors)
    obj: dict = {"sensors": settings.where}
    cal = sink = None
    today = _dt.date.today().isoformat()
    if args.csv or args.live:
        h, v = read_lvdt_table(args.csv) if args.csv else _record_live(args, settings)
        fit = fit_lvdt(h, v, order=args.order, max_order=args.max_order)
        obj["lvdt"] = _fit_obj(fit, args.csv or "live")
        c = fit.calibration
        cal = LvdtCalibrationSettings(coefficients=c.coefficients, volts_min=c.volts_range[0], volts_max=c.volts_range[1],
                                      residual_rms=c.residual_rms_m, residual_max=c.residual_max_m,
                                      loo_rms=fit.loo_rms_m, points=int(h.size))
        cal_note = (f"frame height (m) of LVDT volts, highest power first: order {fit.order} "
                    f"({'chosen by leave-one-out' if fit.chosen_by == 'leave-one-out' else 'given'}), "
                    f"{h.size} points from {args.csv or 'a live run'}, {today}")
    if args.spade_checks:
        spade, measured = read_spade_checks(args.spade_checks)
        est = sinkage_from_checks(spade, measured, args.applied_sinkage)
        obj["sinkage"] = {"correction_m": est.correction_m, "checks": est.checks,
                          "standard_error_m": est.standard_error_m, "from": args.spade_checks,
                          "applied_sinkage_m": args.applied_sinkage}
        sink = SinkageSettings(correction=est.correction_m, checks=est.checks, standard_error=est.standard_error_m)
    if args.out:
        notes = {"coefficients": cal_note} if cal is not None else {}
        _write_preset(args.out, args.sensors, cal, sink, notes,
                      sink_note=f"mean spade minus wheel depth of {args.spade_checks}, {today}")
        obj["out"] = args.out
    emit(args, obj, _calibrate_text(obj))
    return 0


def _write_preset(out: str, sensors: str, cal, sink, notes: dict, *, sink_note: str) -> None:
    """The --sensors preset's text with the calibration sections replaced, checked by loading it back."""
    import os  # noqa: PLC0415
    import tempfile  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    from ..config import read_preset  # noqa: PLC0415
    from ..hardware.sources import load_sensors  # noqa: PLC0415
    from ..hardware.sources.settings import replace_section, section_lines  # noqa: PLC0415

    _, where = read_preset("sensors", sensors)  # already loaded whole by the caller
    is_file = where == str(Path(sensors))  # read_preset names a file by its path, a shipped preset by name
    base = Path(sensors) if is_file else _installed_presets() / "sensors" / f"{sensors}.toml"
    text = base.read_text(encoding="utf-8-sig")
    if cal is not None:
        text = replace_section(text, "lvdt_calibration", section_lines(cal, "calibrated", notes))
    if sink is not None:
        text = replace_section(text, "sinkage", section_lines(sink, "measured", {"correction": sink_note}))
    path = Path(out).expanduser()
    fd, tmp = tempfile.mkstemp(suffix=".toml", dir=path.parent if str(path.parent) else ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        load_sensors(tmp)  # what is written must load (relative paths resolve from the same folder)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _fit_obj(fit, where: str) -> dict:
    c = fit.calibration
    return {
        "from": where, "points": int(fit.heights_m.size), "order": fit.order, "chosen_by": fit.chosen_by,
        "coefficients": list(c.coefficients), "volts_range": list(c.volts_range),
        "residual_rms_m": c.residual_rms_m, "residual_max_m": c.residual_max_m, "loo_rms_m": fit.loo_rms_m,
        "orders": [{"order": s.order, "loo_rms_m": s.loo_rms_m, "fit_rms_m": s.fit_rms_m, "monotonic": s.monotonic,
                    "chosen": s.order == fit.order} for s in fit.scores],
        "table": [{"height_m": float(h), "lvdt_v": float(v), "fitted_m": float(f), "residual_m": float(h - f)}
                  for h, v, f in zip(fit.heights_m, fit.volts, fit.fitted_m)],
    }


def _calibrate_text(obj: dict) -> str:
    lines = []
    lv = obj.get("lvdt")
    if lv:
        rows = lv["table"]
        hs = [r["height_m"] for r in rows]
        lines += [f"LVDT calibration from {lv['from']}: {lv['points']} points, {min(hs):.3f}-{max(hs):.3f} m, "
                  f"{lv['volts_range'][0]:.4g}-{lv['volts_range'][1]:.4g} V",
                  "",
                  f"{'order':>5}  {'leave-one-out rms (mm)':>22}  {'fit rms (mm)':>12}  monotonic"]
        for s in lv["orders"]:
            mark = " *" if s["chosen"] else "  "
            lines.append(f"{s['order']:>5}{mark}{s['loo_rms_m'] * MM:>22.3f}  {s['fit_rms_m'] * MM:>12.3f}  "
                         f"{'yes' if s['monotonic'] else 'no'}")
        how = ("the lowest order within one standard error of the best leave-one-out error"
               if lv["chosen_by"] == "leave-one-out" else "as given")
        lines += [f"chosen: order {lv['order']} ({how}); residuals rms {lv['residual_rms_m'] * MM:.3f} mm, "
                  f"max {lv['residual_max_m'] * MM:.3f} mm",
                  "",
                  f"{'height (m)':>10}  {'LVDT (V)':>9}  {'fitted (m)':>10}  {'residual (mm)':>13}"]
        for r in rows:
            lines.append(f"{r['height_m']:>10.4f}  {r['lvdt_v']:>9.4f}  {r['fitted_m']:>10.4f}  "
                         f"{r['residual_m'] * MM:>13.3f}")
    sk = obj.get("sinkage")
    if sk:
        se = "" if not np.isfinite(sk["standard_error_m"]) else f", standard error {sk['standard_error_m'] * MM:.1f} mm"
        if lines:
            lines.append("")
        lines.append(f"sinkage correction: {sk['correction_m'] * MM:.1f} mm from {sk['checks']} spade checks{se}")
    if obj.get("out"):
        written = [f"[{section}]" for key, section in (("lvdt", "lvdt_calibration"), ("sinkage", "sinkage")) if key in obj]
        lines += ["", f"wrote {obj['out']} ({', '.join(written)} on {obj['sensors']}); use it with --sensors {obj['out']}"]
    return "\n".join(lines)
