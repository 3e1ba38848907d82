"""``subsoil identify``: multisine identification of the hitch, from a measurement or on the twin.

    subsoil identify DATA.csv|DATA.mat --period N [--discard P] [--fs HZ] [--order NB,NA]
                     [--cost nls|ml] [--out model.json] [--plot bode.png] [--json]
    subsoil identify --simulate [--preset P] [--periods P] [--seed S] [--save-data FILE.csv] ...
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from ..errors import DataError
from ._common import (add_json, add_preset, check_at_least, check_job_size, check_outputs, emit, figure_file,
                      progress, seed_number)


def register(sub) -> None:
    p = sub.add_parser("identify", help="identify the hitch from a multisine experiment (file or twin)")
    p.add_argument("data", nargs="?", metavar="DATA.csv|DATA.mat", help="measurement with t,u,y (s, V, m)")
    p.add_argument("--simulate", action="store_true", help="run the multisine experiment on the twin instead")
    add_preset(p)
    p.add_argument("--ident-preset", default="default", metavar="NAME|FILE",
                   help="identification preset: excitation, twin noise, fit defaults (default 'default')")
    p.add_argument("--periods", type=int, metavar="P", help="twin: measured periods (default from the preset)")
    p.add_argument("--seed", type=seed_number, default=None, metavar="S",
                   help="twin: seed of the measurement noise (default: fresh, printed); the multisine is "
                        "the identification preset's design")
    p.add_argument("--save-data", metavar="FILE", help="twin: write the measured t,u,y as CSV (or .mat)")
    p.add_argument("--period", type=int, metavar="N", help="samples per excitation period (data file)")
    p.add_argument("--discard", type=int, default=1, metavar="P", help="transient periods to drop (default 1)")
    p.add_argument("--fs", type=float, metavar="HZ", help="sample rate; checked against the time column")
    p.add_argument("--order", metavar="NB,NA", help="numerator and denominator orders (default 0,2)")
    p.add_argument("--cost", choices=("ml", "nls"), help="ml: errors-in-variables ML (default); nls: paper")
    p.add_argument("--integrator", action="store_true", help="model has a pure integrator 1/s")
    p.add_argument("--delay", action="store_true", help="fit a dead time as well")
    p.add_argument("--hold", choices=("zoh", "zoh-approx", "none"), default="zoh",
                   help="u reached the plant through a zero-order hold: exact (default), as a half-sample "
                        "delay and sinc (zoh-approx), or u is continuous (none)")
    p.add_argument("--out", metavar="model.json", help="write the model JSON that design and trial read")
    p.add_argument("--plot", type=figure_file, metavar="bode.png", help="write the Bode figure of FRF and fit")
    add_json(p)
    p.set_defaults(func=run)


def _order(text: str | None, default: tuple[int, int]) -> tuple[int, int]:
    if text is None:
        return default
    parts = text.split(",")
    try:
        nb, na = (int(v) for v in parts)
    except ValueError:
        raise DataError(f"--order must be NB,NA (two whole numbers), got {text!r}") from None
    return nb, na


#: Arrays of one sample each the twin experiment holds: time, command, response, the two noisy
#: measurements and the noise-free pair (see :func:`subsoil.ident.experiment.run_twin`).
_TWIN_CHANNELS = 7


def check_experiment_size(settings, periods: int | None) -> None:
    """Refuse, before the twin runs, a multisine experiment whose records would not fit in memory."""
    ex, exc = settings.experiment, settings.excitation
    n = ((ex.periods if periods is None else periods) + ex.transient_periods) * exc.samples_per_period
    check_job_size(f"{n} samples of the twin experiment", n * _TWIN_CHANNELS * 8, "give fewer --periods")


def twin_experiment(machine, settings, periods: int | None, seed: int):
    """The multisine experiment on the twin with the measurement noise of ``seed``.

    The multisine is a design, the same every run (its optimised phases come from the disk cache), as
    a machine is excited with one designed signal; what a run draws is the noise on the command and the
    tool height, the ``identification noise`` stream of ``seed`` (:data:`subsoil.sim.rng.STREAMS`),
    independent of the design's draws. The seed is written into the experiment's source: the table, the
    JSON and the model file's ``meta.data`` say how to draw the same experiment again (``--seed``).
    """
    from ..ident.experiment import run_twin  # noqa: PLC0415

    exp = run_twin(machine, settings, periods=periods, noise_seed=seed)
    return dataclasses.replace(exp, source=f"{exp.source}, seed {seed}")


def file_experiment(path: str, period: int, discard: int, settings, fs: float | None = None):
    """The measurement file ``path`` as an experiment of ``period`` samples a period, ``discard``
    transient periods dropped, its time column checked against ``fs`` (Hz) when given."""
    from ..ident import read_measurement  # noqa: PLC0415
    from ..ident.experiment import prepare  # noqa: PLC0415

    t, u, y = read_measurement(path)
    exp = prepare(t, u, y, period, discard=discard, fs=fs, periodicity_tolerance=settings.fit.periodicity_tolerance)
    return dataclasses.replace(exp, source=str(path))


def run(args) -> int:
    from ..ident import identify_experiment, load_settings, write_measurement  # noqa: PLC0415

    settings = load_settings(args.ident_preset)
    order = _order(args.order, (settings.fit.nb, settings.fit.na))
    cost = args.cost or settings.fit.cost
    if args.simulate == bool(args.data):
        raise DataError("give either a DATA file or --simulate")
    check_outputs({"DATA": args.data, "--preset": args.preset, "--ident-preset": args.ident_preset},
                  {"--out": args.out, "--plot": args.plot, "--save-data": args.save_data})
    if args.simulate:
        from ..machine import load_machine  # noqa: PLC0415

        if args.fs is not None:  # silently unused, the user would think the twin ran at that rate
            raise DataError(f"--fs checks a DATA file's time column; the twin samples at the identification "
                            f"preset's sample_rate ({settings.excitation.sample_rate:g} Hz)")
        check_at_least("--periods", args.periods, 2)
        check_experiment_size(settings, args.periods)

        from ..sim.trials import fresh_seed  # noqa: PLC0415

        machine = load_machine(args.preset)
        seed = fresh_seed(args.seed)
        progress(args, f"identify: designing the multisine and running the twin experiment (seed {seed})")
        exp = twin_experiment(machine, settings, args.periods, seed)
        if args.save_data:
            write_measurement(args.save_data, exp.t, exp.u, exp.y)
    else:
        if args.period is None:
            raise DataError("--period N (samples per excitation period) is required with a data file")
        exp, seed = file_experiment(args.data, args.period, args.discard, settings, args.fs), None
    res = identify_experiment(exp, order=order, cost=cost, integrator=args.integrator, delay=args.delay,
                              hold=args.hold, settings=settings)
    if args.out:
        from ..lti import save_model  # noqa: PLC0415 (python-control at output time, not at start-up)

        save_model(args.out, res.model_json)
    if args.plot:
        from ..ident.plot import plot_identification  # noqa: PLC0415

        plot_identification(res, args.plot)
    summary = res.summary()
    if seed is not None:
        summary["seed"] = seed
    if args.save_data:
        summary["data_file"] = str(args.save_data)
    emit(args, summary, _table(res, args))
    return 0


def _pm(value: float, std: float, unit: str = "") -> str:
    return f"{value:.5g} +- {std:.2g}{(' ' + unit) if unit else ''}"


def _table(res, args) -> str:
    from ..lti import factored  # noqa: PLC0415

    fit, frf, exp = res.fit, res.frf, res.experiment
    lines = [
        f"data: {exp.source or 'measurement'}; {frf.periods} periods x {frf.n_samples} samples at {frf.fs:g} Hz "
        f"(discarded {exp.discard}), {frf.lines.size} excited lines {frf.f_hz.min():.3f}-{frf.f_hz.max():.3f} Hz",
        f"model (m/V): {factored(fit.model)}" + (f" * exp(-{fit.delay_s:.4g} s)" if fit.delay_s else ""),
        f"fit: cost {fit.cost_kind}, hold {fit.hold}, {fit.iterations} Levenberg-Marquardt iterations "
        f"after {fit.start_iterations} Sanathanan-Koerner",
    ]
    if not math.isfinite(fit.expected_cost):
        lines.append(f"cost {fit.cost:.4g}: expected value not defined for {frf.periods} periods (need >= 3)")
    else:
        verdict = "consistent with noise" if fit.cost_consistent else (
            f"ABOVE: the data resolve a model error of {100 * fit.model_error_rel_rms:.2g} % rms of |G| "
            "(or nonlinear distortion: see the detection lines)" if fit.cost > fit.cost_band[1]
            else "below: noise overestimated")
        lines.append(f"cost {fit.cost:.4g}, expected {fit.expected_cost:.4g} (95 % band {fit.cost_band[0]:.4g}-"
                     f"{fit.cost_band[1]:.4g}, {fit.dof} dof): {verdict}")
    if not all(math.isfinite(v) for v in fit.param_std):
        lines.append(f"standard deviations of the ML fit need >= 4 periods, got {frf.periods}")
    lines.append(f"{'parameter':<10} {'value':>13} {'std':>11} {'rel std':>8}")
    for name, v, s in zip(fit.param_names, fit.params, fit.param_std):
        rel = f"{abs(s / v) * 100:.2f} %" if v else "-"
        lines.append(f"{name:<10} {v:>13.6g} {s:>11.3g} {rel:>8}")
    for p, s in zip(fit.poles, fit.pole_std):
        im = f" {p.imag:+.4f}j (+- {s.imag:.2g})" if abs(p.imag) > 0 else ""
        lines.append(f"pole       {p.real:.4f} +- {s.real:.2g} 1/s{im}")
    for z in fit.zeros:
        lines.append(f"zero       {z.real:.4f}{f' {z.imag:+.4f}j' if z.imag else ''} 1/s")
    if fit.dc_gain is not None:
        lines.append(f"DC gain    {_pm(fit.dc_gain, fit.dc_gain_std, 'm/V')}")
    if not fit.stable:
        lines.append("WARNING: the fitted model has unstable poles; try lower orders (--order)")
    w = fit.whiteness
    lines.append(f"residuals: portmanteau Q {w['portmanteau_q']:.3g} over {w['lags']} lags (95 % bound "
                 f"{w['bound_95']:.3g}; largest |autocorrelation| {w['max_abs_r']:.3f}, {w['lags_over']} lag(s) over "
                 f"{w['lag_bound_95']:.3f}): {'white' if w['white'] else 'NOT white'}")
    if frf.distortion is not None:
        for name, d in frf.distortion.summary().items():
            if d:
                ex = f"{d['excess_db']:+.1f} dB" if d["excess_db"] is not None else "-"
                lines.append(f"{name} detection lines ({d['lines']}): level {d['level_rms']:.3g} m, "
                             f"noise {d['noise_rms']:.3g} m, excess {ex}")
    if exp.limits is not None:
        lm = exp.limits
        lines.append(f"nonlinear hitch: peak tool speed {lm.peak_tool_speed:.3f} m/s (flow limit "
                     f"{lm.max_tool_speed:g} m/s), position {lm.position_range_v[0]:.2f}-{lm.position_range_v[1]:.2f} V")
    for flag, label in ((args.out, "model"), (args.plot, "figure"), (args.save_data, "data")):
        if flag:
            lines.append(f"{label}: {Path(flag)}")
    return "\n".join(lines)
