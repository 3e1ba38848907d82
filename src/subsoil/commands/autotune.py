"""``subsoil autotune``: identify the hitch, design every controller type, verify on the twin, deploy one.

    subsoil autotune --simulate [--preset P] [--periods P] ...
    subsoil autotune --data DATA.csv|DATA.mat --period N [--discard P] ...
        [--field field-a] [--speed M_PER_S] [--length M] [--runs N] [--seed S] [--types p,lead,pid,pidf]
        [--settling-time S] [--overshoot PCT] [--autotune-preset FILE] [--out DIR] [--json]

Writes ``DIR/hitch_model.json``, ``DIR/<type>.json`` per design and ``DIR/controller.json`` (the pick),
the folder whole or not at all: a failed run leaves an earlier run's folder as it was, a rerun replaces it
(never a folder of the user's own files).
Exit status 0 with a pick, 1 when every candidate was rejected (nothing deployed), 2 on bad input.
The verification always runs on the twin of ``--preset``, also when the model comes from ``--data``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from ..errors import DataError, SpecError
from ._common import add_json, add_preset, check_at_least, check_positive, emit, progress, seed_number
from ._controllers import DESIGN_TYPES
from .trial import check_trial_args

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser("autotune", help="identify, design every controller type, verify on the twin, pick one")
    p.add_argument("--data", metavar="DATA.csv|DATA.mat", help="multisine measurement with t,u,y (s, V, m)")
    p.add_argument("--period", type=int, metavar="N", help="samples per excitation period (with --data)")
    p.add_argument("--discard", type=int, default=1, metavar="P", help="transient periods to drop (default 1)")
    p.add_argument("--simulate", action="store_true", help="run the identification experiment on the twin")
    p.add_argument("--periods", type=int, metavar="P", help="twin: measured periods (default from the ident preset)")
    add_preset(p)
    p.add_argument("--field", default="field-a", metavar="NAME|FILE", help="field preset of the verification (default field-a)")
    p.add_argument("--speed", type=float, default=0.5, metavar="M/S", help="forward speed, m/s (default 0.5)")
    p.add_argument("--length", type=float, default=70.0, metavar="M", help="pass length, m (default 70)")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="random fields (default 20)")
    p.add_argument("--seed", type=seed_number, default=None, metavar="S",
                   help="seed of the twin experiment's noise and of the fields (default: fresh, printed)")
    p.add_argument("--types", default=",".join(DESIGN_TYPES), metavar="p,lead,pid,pidf",
                   help="controller types to design and compare (default all)")
    p.add_argument("--settling-time", type=float, metavar="S", help="2 %% settling time in s (default 0.78)")
    p.add_argument("--overshoot", type=float, metavar="PCT", help="percent overshoot (default 10)")
    p.add_argument("--autotune-preset", metavar="FILE", help="margin limits TOML (default: shipped autotune.toml)")
    p.add_argument("--out", default="autotune", metavar="DIR",
                   help="output directory (default ./autotune); a rerun replaces it whole, a folder holding "
                        "files of your own is refused")
    add_json(p)
    p.set_defaults(func=run)


#: What the products folder holds, in its error messages.
_PRODUCTS = "autotune products"


def _check_out(args) -> None:
    """Refuse, before the work, an --out folder the run could not or must not replace whole.

    A rerun replaces the folder (:func:`~subsoil.compaction.outputs.products_folder`), so an input
    kept inside it would be deleted by the run that reads it.
    """
    from ..compaction.outputs import check_products_folder  # noqa: PLC0415

    out = check_products_folder(args.out, _PRODUCTS).absolute()
    for flag, path in (("--data", args.data), ("--preset", args.preset), ("--field", args.field),
                       ("--autotune-preset", args.autotune_preset)):
        if path and Path(path).exists() and out in Path(path).absolute().parents:
            raise DataError(f"{path}: the {flag} input lies inside --out {args.out}, which the run replaces "
                            f"whole; choose another --out")


def _types(text: str) -> list[str]:
    kinds = []
    for word in (w.strip() for w in text.split(",")):
        if word not in DESIGN_TYPES:
            raise DataError(f"--types: unknown controller type {word!r} (choose from {', '.join(DESIGN_TYPES)})")
        if word not in kinds:
            kinds.append(word)
    return kinds


def _check_specs(settling_time, overshoot) -> None:
    check_positive("--settling-time", settling_time, "s", error=SpecError)
    if overshoot is not None and not (math.isfinite(overshoot) and 0 < overshoot < 100):
        raise SpecError(f"--overshoot must lie between 0 and 100 %, got {overshoot:g}")


def _identify(args, machine, seed: int):
    """IdentResult from the data file (the identify command's reader) or the twin experiment."""
    from ..ident import identify_experiment, load_settings  # noqa: PLC0415

    from .identify import file_experiment, twin_experiment  # noqa: PLC0415

    settings = load_settings()
    if args.simulate:
        progress(args, f"autotune: running the multisine experiment on the twin (seed {seed})")
        exp = twin_experiment(machine, settings, args.periods, seed)
    else:
        exp = file_experiment(args.data, args.period, args.discard, settings)
        progress(args, f"autotune: identifying the hitch from {args.data}")
    return identify_experiment(exp, order=(settings.fit.nb, settings.fit.na), cost=settings.fit.cost,
                               settings=settings)


def run(args) -> int:
    from .. import lti  # noqa: PLC0415
    from ..compaction.outputs import products_folder  # noqa: PLC0415
    from ..design.autotune import autotune, load_autotune_limits, ranked  # noqa: PLC0415
    from ..design.defaults import load_design_defaults  # noqa: PLC0415
    from ..machine import load_machine  # noqa: PLC0415
    from ..plant.field import load_field  # noqa: PLC0415
    from ..sim.settings import load_sim_settings  # noqa: PLC0415

    if args.simulate == bool(args.data):
        raise DataError("give either --data FILE or --simulate")
    if args.data and args.period is None:
        raise DataError("--period N (samples per excitation period) is required with --data")
    kinds = _types(args.types)
    _check_specs(args.settling_time, args.overshoot)
    settings = load_sim_settings()
    check_trial_args(args.speed, args.length, args.runs, settings, controllers=len(kinds) + 1)
    check_at_least("--periods", args.periods, 2)
    if args.simulate:
        from ..ident import load_settings  # noqa: PLC0415

        from .identify import check_experiment_size  # noqa: PLC0415

        check_experiment_size(load_settings(), args.periods)
    _check_out(args)
    limits = load_autotune_limits(args.autotune_preset)
    dd = load_design_defaults()
    machine = load_machine(args.preset)
    field = load_field(args.field)

    from ..sim.trials import fresh_seed  # noqa: PLC0415

    seed = fresh_seed(args.seed)
    ident = _identify(args, machine, seed)
    if not ident.fit.stable:
        raise SpecError("the identified model has unstable poles; check the experiment (see subsoil identify)")
    ts = args.settling_time if args.settling_time is not None else dd.specs.settling_time
    os_pct = args.overshoot if args.overshoot is not None else dd.specs.overshoot
    cands, chosen, ver = autotune(ident.model, machine, field, args.field, kinds, settling_time_s=ts,
                                  overshoot_pct=os_pct, speed_m_s=args.speed, length_m=args.length,
                                  runs=args.runs, seed=seed, limits=limits, settings=settings, defaults=dd,
                                  progress=lambda m: progress(args, m))

    out = Path(args.out)
    why = _why(chosen, cands, ver, limits)
    # the paths the files will have, written into them (the deployed controller names its model)
    outputs = {"model": str(out / "hitch_model.json"),
               "designs": {c.kind: str(out / f"{c.kind}.json") for c in cands if c.controller is not None},
               "controller": None if chosen is None else str(out / "controller.json")}
    with products_folder(out, _PRODUCTS) as tmp:  # whole or not at all: no stale design of an earlier run
        lti.save_model(tmp / "hitch_model.json", ident.model_json)
        for c in cands:
            if c.controller is not None:
                lti.save_model(tmp / f"{c.kind}.json", c.controller)
        if chosen is not None:
            deployed = {**chosen.controller, "autotune": {
                "model": outputs["model"], "reason": why, "verification": ver.record(),
                "range_measured_m": chosen.range_measured_m, "range_true_m": chosen.range_true_m}}
            lti.save_model(tmp / "controller.json", deployed)
    designs = outputs["designs"]
    for path in (outputs["model"], *designs.values(), *([outputs["controller"]] if chosen else [])):
        progress(args, f"wrote {path}")

    obj = {"model": ident.model_json, "candidates": [c.record() for c in ranked(cands)],
           "chosen": None if chosen is None else chosen.kind, "reason": why, "seed": seed,
           "limits": dataclasses.asdict(limits), "specs": {"settling_time_s": ts, "overshoot_pct": os_pct},
           "verification": ver.record(), "outputs": outputs,
           "spec_check": {c.kind: c.controller["spec_check"] for c in cands if c.controller is not None}}
    emit(args, obj, _text(ident, cands, chosen, ver, limits, why, outputs))
    return 0 if chosen is not None else 1


def _mm(d: dict | None) -> str:
    return "-" if d is None else f"{1e3 * d['median']:.1f}"


def _num(x, digits: int = 3) -> str:
    return "inf" if x is None else f"{x:.{digits}g}"


def _why(chosen, cands, ver, limits) -> str:
    lim = f"{limits.loop} loop stable, GM >= {limits.gain_margin_db:g} dB, PM >= {limits.phase_margin_deg:g} deg"
    eligible = sorted((c for c in cands if c.eligible), key=lambda c: c.range_measured_m["median"])
    if chosen is None:
        return f"no candidate passed ({lim}); nothing deployed"
    ref = ver.reference_measured_m["median"]
    text = (f"{chosen.kind}: lowest median measured range {_mm(chosen.range_measured_m)} mm of the "
            f"{len(eligible)} candidate(s) with {lim}")
    if len(eligible) > 1:
        from ..design.autotune import paired_wins  # noqa: PLC0415

        wins, n = paired_wins(chosen, eligible[1])
        text += (f"; next {eligible[1].kind} {_mm(eligible[1].range_measured_m)} mm "
                 f"({chosen.kind} lower on {wins} of the {n} same fields)")
    change = 100.0 * (chosen.range_measured_m["median"] / ref - 1.0)
    text += f"; no control {1e3 * ref:.1f} mm ({change:+.0f} %)"
    return text


def _text(ident, cands, chosen, ver, limits, why, outputs) -> str:
    from .. import lti  # noqa: PLC0415
    from ..design.autotune import ranked  # noqa: PLC0415

    src = ident.experiment.source or "twin experiment"
    lines = [f"model (m/V, from {src}): {lti.factored(ident.model)}",
             f"verification: {ver.field}, {ver.speed_m_s:g} m/s, {ver.length_m:g} m, {ver.runs} fields, seed {ver.seed}; "
             f"margins of the {limits.loop} loop",
             "",
             f"{'rank':<5}{'type':<6}{'Ts (s)':>8}{'OS (%)':>8}{'GM (dB)':>9}{'PM (deg)':>9}"
             f"{'measured range (mm)':>21}{'true range (mm)':>17}  verdict"]
    rank = 0
    for c in ranked(cands):
        if c.controller is not None:
            pd, m = c.controller["predicted_discrete"], c.controller["margins"][limits.loop]
            cells = (f"{_num(pd['settling_time_s'])}", f"{_num(pd['overshoot_pct'])}",
                     f"{_num(m['gain_margin_db'])}", f"{_num(m['phase_margin_deg'])}")
        else:
            cells = ("-", "-", "-", "-")
        if c.eligible:
            rank += 1
        verdict = ("CHOSEN" if c is chosen else "ok") if c.eligible else f"rejected: {c.rejected}"
        lines.append(f"{(str(rank) if c.eligible else '-'):<5}{c.kind:<6}{cells[0]:>8}{cells[1]:>8}{cells[2]:>9}{cells[3]:>9}"
                     f"{_mm(c.range_measured_m):>21}{_mm(c.range_true_m):>17}  {verdict}")
    lines.append(f"{'-':<5}{'none':<6}{'-':>8}{'-':>8}{'-':>9}{'-':>9}{_mm(ver.reference_measured_m):>21}"
                 f"{_mm(ver.reference_true_m):>17}  reference (no control)")
    from ..design.controller_json import spec_miss_line  # noqa: PLC0415

    misses = [(c.kind, spec_miss_line(c.controller)) for c in ranked(cands) if c.controller is not None]
    lines += [f"{kind} specs not met: {line}" for kind, line in misses if line]
    lines += ["", f"why: {why}", f"model: {outputs['model']}"]
    if outputs["designs"]:
        lines.append(f"designs: {', '.join(outputs['designs'].values())}")
    lines.append(f"controller: {outputs['controller'] or '-- none (no candidate passed)'}")
    return "\n".join(lines)
