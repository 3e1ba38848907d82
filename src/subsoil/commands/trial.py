"""``subsoil trial``: one controller over many random fields; depth metrics as median and spread."""

from __future__ import annotations

from ..errors import DataError
from ._common import (add_json, add_preset, check_at_least, check_job_size, check_positive, check_range, emit,
                      figure_file, progress, seed_number)
from ._controllers import add_controller, add_plant, controller_from_arg


def register(sub) -> None:
    p = sub.add_parser("trial", help="closed-loop passes over random fields: depth-variation metrics")
    p.add_argument("--field", default="field-a", metavar="NAME|FILE", help="field preset (default field-a)")
    p.add_argument("--speed", type=float, default=0.5, metavar="M/S", help="forward speed, m/s (default 0.5)")
    p.add_argument("--length", type=float, default=70.0, metavar="M", help="pass length, m (default 70)")
    add_controller(p)
    add_plant(p)
    p.add_argument("--sensor", choices=("wheel", "ultrasonic"), default="wheel", help="depth sensor the controller uses")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="random fields (default 20)")
    p.add_argument("--seed", type=seed_number, default=None, metavar="S", help="repeat a run (default: fresh, printed)")
    p.add_argument("--plot", type=figure_file, metavar="FILE.png", help="figure of one pass with the band split")
    p.add_argument("--force", action="store_true",
                   help="run a controller JSON even when its loop around this machine's hitch is unstable")
    p.add_argument("--bound", action="store_true",
                   help="also set the controller against the bound that respects the hitch: the lowest true-depth "
                        "sd any causal controller reaches at its valve activity with the estimation preset's "
                        "sensors, on the estimator's model (the LQG swept over its speed weight: seconds on "
                        "field B, about a minute on field A)")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)


def check_trial_args(speed: float, length: float, runs: int | None, settings, *, controllers: int = 1) -> None:
    """The one place trial-like commands validate their numbers, before anything is simulated.

    ``settings`` is the simulation preset (settling time, control rate, default runs); ``controllers``
    the number of controllers driven over the same fields (one batch of ``runs x controllers`` passes).
    The speed must lie within the mapping preset's speed gates (slower is turning, faster is road
    transport), and the batch must fit in memory.
    """
    import dataclasses  # noqa: PLC0415

    from ..compaction.settings import load_mapping_settings  # noqa: PLC0415
    from ..sim.closed_loop import PassResult  # noqa: PLC0415
    from ..sim.metrics import split_tail_s  # noqa: PLC0415

    check_positive("--speed", speed, "m/s")
    check_positive("--length", length, "m")
    check_at_least("--runs", runs, 1)
    gates = load_mapping_settings().processing
    check_range("--speed", speed, gates.min_speed, gates.max_speed, "m/s",
                f"a speed in m/s: {speed / 3.6:.3g} for {speed:g} km/h" if speed > gates.max_speed else "")
    if length / speed <= settings.settle_time:
        raise DataError(f"pass too short: {length / speed:.1f} s of driving, the first {settings.settle_time:g} s "
                        f"are not scored")
    # the recorder keeps every channel of PassResult but fs and the shared time and position axes
    channels = len(dataclasses.fields(PassResult)) - 3
    steps = (length / speed + split_tail_s(settings.band_split)) * settings.control_rate
    batch = (settings.runs if runs is None else runs) * controllers
    check_job_size(f"{batch} passes of {length:g} m at {speed:g} m/s", batch * steps * channels * 8,
                   "give fewer --runs or a shorter --length")


def format_summary(summary: dict, title: str) -> str:
    """Human table of a trial summary, in mm."""
    def cell(d: dict) -> str:
        return f"{1e3 * d['median']:9.1f}  ({1e3 * d['p10']:.1f}-{1e3 * d['p90']:.1f})"

    from ..sim.metrics import METRIC_NAMES  # noqa: PLC0415 (scipy.signal when the table is printed, not at start-up)

    lines = [title, f"{'metric':<14}{'true depth, mm: median (p10-p90)':>34}{'measured depth, mm':>30}"]
    for name in METRIC_NAMES:
        lines.append(f"{name[:-2]:<14}{cell(summary[name]['true']):>34}{cell(summary[name]['measured']):>30}")
    return "\n".join(lines)


def run(args) -> int:
    from ..machine import load_machine
    from ..plant.field import load_field
    from ..sim.settings import load_sim_settings
    from ..sim.trials import run_trial

    settings = load_sim_settings()
    check_trial_args(args.speed, args.length, args.runs, settings)
    machine = load_machine(args.preset)
    field = load_field(args.field)
    controller, label = controller_from_arg(args.controller, machine, settings, args.plant, field=field,
                                            speed_m_s=args.speed, sensor=args.sensor, force=args.force,
                                            field_name=args.field)
    result = run_trial(machine, field, controller, speed_m_s=args.speed, length_m=args.length, runs=args.runs,
                       seed=args.seed, sensor=args.sensor, settings=settings,
                       progress=lambda f: progress(args, f"  simulating {100 * f:5.1f} %"))
    summary = result.summary()
    obj = {**summary, "field": args.field, "speed_m_s": args.speed, "length_m": args.length,
           "controller": label, "sensor": args.sensor, "runs": result.passes.depth_true_m.shape[0],
           "seed": result.seed}
    text = format_summary(summary, f"trial: {args.field}, {args.speed:g} m/s, {args.length:g} m, controller {label}, "
                                   f"sensor {args.sensor}, {obj['runs']} fields, seed {result.seed}")
    if args.bound:
        obj["bound"] = _against_the_bound(args, machine, field, settings, result.passes)
        b = obj["bound"]
        text += (f"\nbound: valve activity {1e3 * b['tool_speed_rms_m_s']:.1f} mm/s rms, true depth sd "
                 f"{1e3 * b['depth_sd_m']:.2f} mm; the curve {1e3 * b['curve_sd_m']:.2f} mm there ({b['where']}): "
                 f"ratio {b['ratio']:.2f}; the ceiling of preview {1e3 * b['ceiling_sd_m']:.2f} mm (ratio "
                 f"{b['ceiling_ratio']:.2f}); sensors {', '.join(b['sensors'])}")
    if args.plot:
        from ..report.figures import pass_figure

        pass_figure(result.passes, 0, settings, args.plot, title=f"{args.field}, controller {label}")
        obj["plot"] = args.plot
        text += f"\nfigure: {args.plot}"
    emit(args, obj, text)
    return 0


def _against_the_bound(args, machine, field, settings, passes) -> dict:
    """The controller's point (valve activity, true-depth variance) against the bound curve."""
    from ..design.bound_curve import bound_curve, controller_point
    from ..estimation.settings import load_estimation
    from ..sim.metrics import split_tail_s

    speed_ms, var = controller_point(passes, machine, settings.settle_time, split_tail_s(settings.band_split))
    if not speed_ms > 0:  # checked before the sweep, which takes up to a minute
        raise DataError(f"--bound sets a controller's valve activity against the curve; with --controller "
                        f"{args.controller} the hitch did not move")
    est = load_estimation(field=args.field)
    progress(args, "bound: the LQG swept over its speed weight on the estimator's model ...")
    curve = bound_curve(machine, field, speed_m_s=args.speed, fs=settings.control_rate,
                        setpoint_m=settings.setpoint_depth, sensors=est.inputs,
                        computation_delay=settings.computation_delay, estimation=est)
    lqg, ceiling = curve.ratio(speed_ms, var), curve.ratio(speed_ms, var, ceiling=True)
    return {"tool_speed_rms_m_s": speed_ms ** 0.5, "depth_sd_m": var ** 0.5, "curve_sd_m": lqg["curve_sd_m"],
            "ratio": lqg["ratio"], "where": lqg["where"], "ceiling_sd_m": ceiling["curve_sd_m"],
            "ceiling_ratio": ceiling["ratio"], "sensors": list(curve.sensors)}
