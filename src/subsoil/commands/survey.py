"""``subsoil survey``: the compaction survey on the twin, its run log and maps, and the map errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..errors import DataError
from ._common import (add_json, check_at_least, check_job_size, check_positive, emit, memory_limit_bytes, progress,
                      seed_number)
from .map import load_model_arg


def register(sub) -> None:
    p = sub.add_parser("survey", help="simulate a compaction survey on the twin and map it against the truth")
    p.add_argument("--controller", default=None, metavar="none|p|lead|pid|pidf|FILE.json",
                   help="a design type (designed now for the survey's machine), a controller JSON from "
                        "'subsoil design', or none (default: none; with --compare, pidf)")
    p.add_argument("--lines", type=int, default=None, metavar="N", help="survey lines (default 10)")
    p.add_argument("--spacing", type=float, default=None, metavar="M", help="line spacing in metres (default 6)")
    p.add_argument("--seed", type=seed_number, default=None, metavar="S",
                   help="random seed of fields and noise (default: fresh, printed)")
    p.add_argument("--fields", type=int, default=1, metavar="K", help="random fields to survey (default 1)")
    p.add_argument("--out", default="survey-out", metavar="DIR",
                   help="output directory (default survey-out); a rerun replaces it whole, a folder "
                        "holding files of your own is refused")
    p.add_argument("--compare", action="store_true",
                   help="run (a) no control, depth ignored, (b) no control, depth used, (c) control, "
                        "(d) LQG with preview, mapped at its smoothed depth estimate; beside a map of the "
                        "true density at the samples of (c)")
    p.add_argument("--resolution", type=float, default=None, metavar="M", help="map cell size (default 1 m)")
    p.add_argument("--model", default=None, metavar="FILE", help="draught model used for the maps")
    p.add_argument("--survey-preset", default="survey", metavar="NAME|FILE",
                   help="survey preset: the simulated field, lines and logger (default survey)")
    p.add_argument("--mapping", default="mapping", metavar="NAME|FILE", help="mapping preset")
    add_json(p)
    p.set_defaults(func=run)


def _controller(arg, compare: bool, machine_preset: str):
    """(run-time controller, controller JSON) from the --controller argument: none, a design type (designed
    now for the survey's machine, as trial and run do), or a controller JSON; --compare defaults to pidf."""
    from ..controllers.factory import from_json  # noqa: PLC0415
    from ._controllers import DESIGN_TYPES  # noqa: PLC0415

    if arg is None and compare:
        arg = "pidf"
    if arg is None or arg == "none":
        if compare:
            raise DataError("--compare needs a controller for case (c): give --controller TYPE|FILE or leave it out")
        return None, None
    if arg in DESIGN_TYPES:
        from ..design.for_machine import design_for_machine  # noqa: PLC0415
        from ..machine import load_machine  # noqa: PLC0415
        from ..sim.settings import load_sim_settings  # noqa: PLC0415

        obj = design_for_machine(arg, load_machine(machine_preset), load_sim_settings())
        return from_json(obj, arg), obj
    from ..lti import read_json  # noqa: PLC0415

    obj = read_json(arg, "controller")
    return from_json(obj, str(arg)), obj


def lqg_for_survey(s, machine) -> tuple:
    """(run-time controller, controller JSON) of case (d): the LQG with preview designed for the
    survey's machine and field at its speed and set depth, on the estimation preset's inputs and the
    wheel's error identified on that field."""
    from ..controllers.factory import from_json  # noqa: PLC0415
    from ._controllers import design_lqg_for  # noqa: PLC0415

    sv = s.survey
    obj = design_lqg_for(machine, sv.field_preset, sv.speed, setpoint_m=sv.setpoint_depth)
    return from_json(obj), obj


def _check_size(sv, fields: int, drives: int) -> None:
    """Refuse a survey whose driven lines would not fit in memory (every field's lines are one batch
    per drive)."""
    from ..sim.closed_loop import PassResult  # noqa: PLC0415

    channels = len(dataclasses.fields(PassResult)) - 3  # all but fs and the shared time and position axes
    steps = sv.field_length / sv.speed * sv.log_rate
    batch = fields * sv.lines * drives
    check_job_size(f"{fields} fields x {sv.lines} lines of {sv.field_length:g} m", batch * steps * channels * 8,
                   "give fewer --fields or --lines")


def _text(obj: dict) -> str:
    from ..compaction.study import CASES  # noqa: PLC0415
    s = obj["survey"]
    lines = [f"survey: {s['lines']} lines x {s['length_m']:g} m at {s['spacing_m']:g} m spacing, "
             f"{obj['fields']} field(s), seed {obj['seed']}, controller {obj['controller']}",
             f"draught model: {obj['model']}",
             f"{'case':<16} {'map RMSE [Mg m^-3]':>19} {'samples':>8}"]
    lines[-1] += f" {'depth RMS error [mm]':>21}"
    for case in CASES:
        r = obj["rmse"][case]
        if r is not None:
            d = obj["depth_error_rms_m"].get(case)
            lines.append(f"{case:<16} {r:>19.4f} {obj['points'][case]:>8}"
                         + (f" {d * 1000:>21.1f}" if d is not None else ""))
    if obj.get("ordered_fraction") is not None:
        lines.append(f"(c) < (b) < (a) in {obj['ordered_fraction'] * 100:.0f} % of fields")
    for case, paths in obj["outputs"].items():
        lines += [f"{case}: {paths}"] if isinstance(paths, str) else [f"{case}: {p}" for p in paths.values()]
    return "\n".join(lines)


def run(args) -> int:
    # the library is imported when the survey runs, not when the command line starts
    from ..compaction.mapping import check_cells, check_map_options  # noqa: PLC0415
    from ..compaction.outputs import check_products_folder, products_folder, relocate  # noqa: PLC0415
    from ..compaction.settings import load_mapping_settings  # noqa: PLC0415
    from ..compaction.study import CASES, run_study, summarise  # noqa: PLC0415
    from ..compaction.survey import line_positions, load_survey_settings  # noqa: PLC0415

    s = load_survey_settings(args.survey_preset)
    from ..sim.trials import fresh_seed  # noqa: PLC0415

    seed = fresh_seed(args.seed)
    sv = s.survey
    check_at_least("--lines", args.lines, 1)
    check_positive("--spacing", args.spacing, "m")
    check_at_least("--fields", args.fields, 1)
    if args.lines is not None:
        sv = dataclasses.replace(sv, lines=args.lines)
    if args.spacing is not None:
        sv = dataclasses.replace(sv, line_spacing=args.spacing)
    line_positions(sv)  # the lines must fit the field: fail before driving anything
    s = dataclasses.replace(s, survey=sv)
    mapping = load_mapping_settings(args.mapping)
    check_map_options(resolution_m=args.resolution, processing=mapping.processing)
    if args.resolution is not None:  # the maps cover the field: too coarse a cell is known before the drive
        check_cells(args.resolution, (0.0, 0.0, sv.field_length, sv.field_width), "field",
                    neighbours=mapping.kriging.neighbours, max_bytes=memory_limit_bytes())
    from ..compaction.study import DRIVES  # noqa: PLC0415

    # --compare drives every way; the LQG's drive keeps its estimator's record (every control sample's
    # readings and command, about what the drive itself records) for the smoother: counted twice
    _check_size(sv, args.fields, len(DRIVES) + 1 if args.compare else 1)
    check_products_folder(args.out)  # before the drive, not after it
    model = load_model_arg(args.model)
    controller, cj = _controller(args.controller, args.compare, sv.machine_preset)
    if args.compare:
        cases = CASES
    elif controller is None:
        cases = ("depth_ignored", "depth_corrected")
    else:
        cases = ("controlled", "noise_free")
    lqg = None
    if "lqg_smoothed" in cases:
        from ..machine import load_machine  # noqa: PLC0415

        progress(args, "survey: designing the LQG with preview of case (d) for the survey's field and speed")
        lqg = lqg_for_survey(s, load_machine(sv.machine_preset))
    with products_folder(args.out) as tmp:  # whole, or not at all: no stale case folders
        progress(args, f"survey: seed {seed}")
        results = run_study(s, mapping, model, seed=seed, fields=args.fields, controller=controller,
                            controller_json=cj, cases=cases, resolution_m=args.resolution, out_dir=tmp,
                            progress=lambda m: progress(args, m), lqg=lqg)
    results = [dataclasses.replace(r, outputs=relocate(r.outputs, tmp, Path(args.out))) for r in results]
    summary = summarise(results)
    for w in results[0].warnings:
        progress(args, f"subsoil survey: warning: {w}")
    obj = {
        "rmse": {c: (summary[c]["mean"] if summary[c] else None) for c in CASES},
        "rmse_per_field": [r.rmse for r in results],
        # RMS of (depth the map used - true tine depth) over the mapped samples, mean over fields
        "depth_error_rms_m": {c: (v["mean"] if v else None) for c, v in summary["depth_error_m"].items()},
        "depth_error_rms_per_field_m": [r.depth_error_m for r in results],
        "points": results[0].points,
        "ordered_fraction": summary["ordered_fraction"] if args.compare else None,
        "outputs": results[0].outputs,
        "fields": args.fields, "seed": seed,
        "controller": cj["type"] if cj else "none",
        "model": model.describe(),
        "illustrative": model.illustrative,
        "survey": {"lines": sv.lines, "spacing_m": sv.line_spacing, "length_m": sv.field_length,
                   "width_m": sv.field_width, "speed_m_s": sv.speed, "setpoint_depth_m": sv.setpoint_depth},
        "units": {"rmse": "Mg m^-3", "depth_error_rms_m": "m"},
    }
    emit(args, obj, _text(obj))
    return 0
