"""``subsoil design``: root-locus design of a depth controller on a plant model -> controller JSON."""

from __future__ import annotations

import math

from ..controllers.types import CONTROLLER_TYPES
from ..errors import SpecError
from ._common import add_json, add_preset, check_outputs, check_positive, emit, figure_file, progress

__all__ = ["register", "run"]


def register(sub) -> None:
    p = sub.add_parser("design", help="design a P, lead, PID or PIDF depth controller by root locus, or an LQG "
                                      "with preview on the tine-depth estimator")
    p.add_argument("--plant", metavar="MODEL.json", help="plant model JSON (default: GT of the machine preset)")
    p.add_argument("--controller", required=True, choices=CONTROLLER_TYPES, help="controller type")
    p.add_argument("--settling-time", type=float, metavar="S", help="2 %% settling time in s (default 0.78)")
    p.add_argument("--overshoot", type=float, metavar="PCT", help="percent overshoot (default 10)")
    p.add_argument("--zeta", type=float, metavar="Z",
                   help="damping ratio (overrides --overshoot; P default 0.5, or from --overshoot if given)")
    p.add_argument("--fs", type=float, metavar="HZ", help="controller sample rate in Hz (default 30)")
    p.add_argument("--method", choices=("tustin", "zoh", "matched"), default="tustin",
                   help="discretisation of the controller (default tustin)")
    p.add_argument("--filter-time", type=float, metavar="S",
                   help="PIDF derivative filter time constant in s (default: lowest corner >= sensor bandwidth that meets the specs)")
    p.add_argument("--derivative-on", choices=("error", "measurement"), default="error",
                   help="what the run-time PID differentiates (default error)")
    p.add_argument("--anti-windup", choices=("clamp", "back_calculation"), default="clamp",
                   help="run-time PID anti-windup (default clamp = conditional integration)")
    p.add_argument("--design-preset", metavar="FILE", help="design defaults TOML (default: shipped)")
    lqg = p.add_argument_group("lqg", "LQG with preview (--controller lqg): designed for a field and a speed")
    lqg.add_argument("--field", default="field-a", metavar="NAME|FILE", help="field preset (default field-a)")
    lqg.add_argument("--speed", type=float, default=0.5, metavar="M/S", help="pass speed, m/s (default 0.5)")
    lqg.add_argument("--sensors", metavar="LIST",
                     help="estimator inputs besides the valve command, comma-separated from wheel, ultrasonic, "
                          "hitch, imu, gnss (default: the estimation preset's inputs, what 'subsoil trial "
                          "--controller lqg' reads)")
    lqg.add_argument("--speed-weight", type=float, metavar="S2",
                     help="weight of the tool speed in the cost, s^2 (default: the estimation preset's)")
    lqg.add_argument("--target-activity", type=float, metavar="M2_S2",
                     help="design for this mean square tool speed (m^2/s^2) instead of a weight")
    p.add_argument("--out", metavar="CTRL.json", help="write the controller JSON here")
    p.add_argument("--plot", type=figure_file, metavar="FILE.png", help="root locus and step responses figure")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)


def _fmt(x, unit: str = "", digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf"
    return f"{x:.{digits}g}{unit}"


def _text(obj: dict) -> str:
    from .. import lti  # noqa: PLC0415
    from ..design.controller_json import spec_miss_line  # noqa: PLC0415

    lines = [f"controller: {obj['type']}  (fs {obj['fs']:g} Hz, {obj.get('method', '-')})"]
    if obj["type"] == "none":
        lines.append(f"holds v_nominal = {obj['operating_point']['v_nominal']:g} V")
        return "\n".join(lines)
    improper = len(obj["continuous"]["num"]) > len(obj["continuous"]["den"])
    lines.append(f"C(s) = {obj['continuous_factored']}  V/m" + ("  (ideal PID: improper)" if improper else ""))
    lines.append(f"C(z) = {lti.factored(lti.from_json(obj['discrete']))}")
    if "gains" in obj:
        g = obj["gains"]
        lines.append(f"gains: kp {_fmt(g['kp'])} V/m, ki {_fmt(g['ki'])} V/(m s), kd {_fmt(g['kd'])} V s/m, "
                     f"tf {_fmt(g['tf'])} s")
    sd = obj["design_point"]
    lines.append(f"design point: {sd[0]:.4g} {'+' if sd[1] >= 0 else '-'} {abs(sd[1]):.4g}j  "
                 f"(zeta {obj['specs']['zeta']:.3g})")
    lines.append("")
    lines.append(f"{'loop':<22} {'settling (s)':>12} {'overshoot (%)':>14} {'static error (%)':>17} "
                 f"{'GM (dB)':>8} {'PM (deg)':>9}")
    for name, key, mkey in (("continuous", "predicted", "continuous"), ("discrete (ZOH plant)", "predicted_discrete", "discrete"),
                            ("discrete + 1 delay", "predicted_delay", "delay")):
        m, mg = obj[key], obj["margins"][mkey]
        lines.append(f"{name:<22} {_fmt(m['settling_time_s']):>12} {_fmt(m['overshoot_pct']):>14} "
                     f"{_fmt(100 * m['steady_state_error'] if m['steady_state_error'] is not None else None):>17} "
                     f"{_fmt(mg['gain_margin_db']):>8} {_fmt(mg['phase_margin_deg']):>9}")
    for note in obj.get("notes", []):
        lines.append(f"note: {note}")
    miss = spec_miss_line(obj)
    lines.append(f"specs not met: {miss}" if miss else "specs met on the continuous, discrete and delayed loops")
    return "\n".join(lines)


def _run_lqg(args) -> int:
    from .. import lti  # noqa: PLC0415
    from ..machine import load_machine  # noqa: PLC0415
    from ..estimation.settings import load_estimation  # noqa: PLC0415
    from ..sim.settings import load_sim_settings  # noqa: PLC0415
    from ._controllers import design_lqg_for  # noqa: PLC0415

    if args.plot:
        raise SpecError("--plot draws a root locus; an lqg design has none")
    check_positive("--speed", args.speed, "m/s", error=SpecError)
    check_positive("--fs", args.fs, "Hz", error=SpecError)
    check_outputs({"--preset": args.preset}, {"--out": args.out})
    machine, settings = load_machine(args.preset), load_sim_settings()
    progress(args, "designing lqg controller ...")
    # the wheel's error as identified on this field (the preset's [wheel_error.<field>]), as the trial's LQG
    estimation = load_estimation(field=args.field)
    sensors = None if args.sensors is None else tuple(s.strip() for s in args.sensors.split(","))
    obj = design_lqg_for(machine, args.field, args.speed, setpoint_m=settings.setpoint_depth, settings=settings,
                         fs=args.fs, estimation=estimation, sensors=sensors, speed_weight=args.speed_weight, target_activity=args.target_activity)
    if args.out:
        lti.save_model(args.out, obj)
        progress(args, f"wrote {args.out}")
    pred = obj["predicted"]
    wheel = estimation.wheel_error if "wheel" in obj["model"]["sensors"] else None
    noise = "" if wheel is None else f"wheel error as identified on {estimation.field}: {wheel.describe()}\n"
    text = (f"controller: lqg  (fs {obj['fs']:g} Hz, {args.field} at {args.speed:g} m/s, sensors "
            f"{', '.join(obj['model']['sensors'])})\n{noise}"
            f"weights: tool speed {obj['weights']['speed_s2']:.4g} s^2, depth integral {obj['weights']['integral_1_s2']:.4g} 1/s^2\n"
            f"predicted on the model: true depth sd {1e3 * pred['depth_sd_m']:.2f} mm, tool speed rms "
            f"{1e3 * pred['tool_speed_rms_m_s']:.1f} mm/s, estimate sd {1e3 * pred['estimate_sd_m']:.2f} mm")
    emit(args, {k: v for k, v in obj.items() if k not in ("model", "gain")} if not args.out else obj, text)
    return 0


def run(args) -> int:
    # the design library (python-control) when a design runs, not when the command line starts
    from .. import lti  # noqa: PLC0415
    from ..design.controller_json import design_controller  # noqa: PLC0415
    from ..design.defaults import load_design_defaults  # noqa: PLC0415
    from ..design.specs import zeta_from_overshoot  # noqa: PLC0415
    from ..machine import load_machine  # noqa: PLC0415

    if args.controller == "lqg":
        return _run_lqg(args)
    dd = load_design_defaults(args.design_preset)
    for value, name, unit in ((args.settling_time, "--settling-time", "s"), (args.fs, "--fs", "Hz"),
                              (args.filter_time, "--filter-time", "s")):
        check_positive(name, value, unit, error=SpecError)
    check_outputs({"--plant": args.plant, "--preset": args.preset, "--design-preset": args.design_preset},
                  {"--out": args.out, "--plot": args.plot})
    machine = load_machine(args.preset)
    hp = machine.hitch
    if args.plant:
        plant, _raw = lti.load_model(args.plant)
    else:
        plant = machine.hitch_model().tool_height_tf()
    zeta = args.zeta
    if args.controller == "p":
        # one degree of freedom, the gain: the damping picks it, so an overshoot asked for sets the damping
        if args.settling_time is not None:
            raise SpecError("specs not reachable with p: a P controller has one degree of freedom (its gain), set by "
                            "--zeta or --overshoot; the settling time follows from it (use lead, pid or pidf to set it)")
        if zeta is None and args.overshoot is not None:
            zeta = zeta_from_overshoot(args.overshoot)
    progress(args, f"designing {args.controller} controller ...")
    obj = design_controller(
        plant, args.controller,
        settling_time_s=args.settling_time if args.settling_time is not None else dd.specs.settling_time,
        overshoot_pct=args.overshoot if args.overshoot is not None else dd.specs.overshoot,
        zeta=zeta, fs=args.fs if args.fs is not None else dd.specs.fs, method=args.method,
        limits={"v_min": hp.v_min, "v_max": hp.v_max}, v_nominal=hp.v_nominal,
        filter_time_s=args.filter_time, derivative_on=args.derivative_on, anti_windup=args.anti_windup,
        defaults=dd,
    )
    if args.out:
        lti.save_model(args.out, obj)
        progress(args, f"wrote {args.out}")
    if args.plot and obj["type"] == "none":
        progress(args, "no figure for type none (nothing was designed)")
    elif args.plot:
        from ..design.plot import plot_design  # noqa: PLC0415 (matplotlib only when asked)

        plot_design(obj, args.plot)
        progress(args, f"wrote {args.plot}")
    emit(args, obj, _text(obj))
    return 0
