"""``subsoil calibrate``: fit a field preset's surface roughness to the paper's uncontrolled figures."""

from __future__ import annotations

from pathlib import Path

from ._common import add_json, add_preset, check_at_least, emit, progress, seed_number


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="fit a field's surface to the paper's uncontrolled figures")
    p.add_argument("--trial", default="field-a", help="trial of presets/trials/paper.toml (default field-a)")
    p.add_argument("--runs", type=int, default=20, metavar="N", help="random fields per evaluation (default 20)")
    p.add_argument("--seed", type=seed_number, default=None, metavar="S", help="common random numbers (default fresh)")
    p.add_argument("--max-evaluations", type=int, default=24, metavar="K")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--out", metavar="FILE.toml", help="write the calibrated field preset here")
    out.add_argument("--write", action="store_true",
                     help="write the calibrated field preset to ./FIELD.toml in the current folder (the shipped "
                          "preset with the fitted values; use it as --field ./FIELD.toml). The installed "
                          "package's presets are never changed")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)


def _check_out(out: Path) -> None:
    from ..errors import DataError  # noqa: PLC0415

    if out.is_dir():
        raise DataError(f"{out}: is a directory, expected a field preset file name (.toml)")
    if not out.parent.is_dir():
        raise DataError(f"{out}: {out.parent} is not an existing folder")
    if out.suffix.lower() != ".toml":
        raise DataError(f"{out}: a field preset is a .toml file")
    existed = out.exists()
    with out.open("a"):  # can we write there at all? (an OSError here costs nothing; after the fit, minutes)
        pass
    if not existed:
        out.unlink()


def run(args) -> int:
    import shutil
    from importlib import resources

    from ..errors import DataError
    from ..machine import load_machine
    from ..plant.field import load_field
    from ..sim.calibrate import calibrate_surface, write_surface_fit
    from ..sim.paper import load_paper_trials
    from ..sim.trials import fresh_seed

    trials = load_paper_trials()
    if args.trial not in trials:
        raise DataError(f"unknown trial {args.trial!r} (available: {', '.join(trials)})")
    check_at_least("--runs", args.runs, 1)
    check_at_least("--max-evaluations", args.max_evaluations, 1)
    trial = trials[args.trial]
    # --write: a user file beside the user, never the installed package (shared, and replaced on upgrade)
    out_path = args.out or (f"{trial.field}.toml" if args.write else None)
    if out_path:
        _check_out(Path(out_path))  # before the fit, which takes minutes
    machine, field = load_machine(args.preset), load_field(trial.field)
    seed = fresh_seed(args.seed)
    progress(args, f"calibrating {trial.field} on {', '.join(trial.calibration_targets())} (seed {seed})")
    fit = calibrate_surface(machine, field, trial, runs=args.runs, seed=seed,
                            max_evaluations=args.max_evaluations, progress=lambda m: progress(args, m))
    target = None
    if out_path:
        shipped = resources.files("subsoil") / "presets" / "fields" / f"{trial.field}.toml"
        target = out_path
        shutil.copyfile(str(shipped), target)
        write_surface_fit(target, fit)
    missed = trial.calibration_misses(fit.achieved)
    obj = {"trial": fit.trial, "parameters": fit.values, "targets_m": fit.targets, "achieved_m": fit.achieved,
           "evaluations": fit.evaluations, "runs": fit.runs, "seed": fit.seed, "written": target, "missed": missed}
    lines = [f"trial {fit.trial}: " + ", ".join(f"{k} = {v:.4g}" for k, v in fit.values.items())
             + f" ({fit.evaluations} evaluations, {fit.runs} fields, seed {fit.seed})"]
    lines += [f"  {m}: target {1e3 * v:.1f} mm, achieved {1e3 * fit.achieved[m]:.1f} mm" for m, v in fit.targets.items()]
    lines += [f"  TARGET MISSED: {m} {text}" for m, text in missed.items()]
    if target:
        lines.append(f"written: {target}")
    emit(args, obj, "\n".join(lines))
    return 1 if missed else 0
