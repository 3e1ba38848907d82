"""``subsoil sensors``: the paper's sensor test, pendulum wheel against the UC2000 ultrasonic.

For each surface the frame is carried over ``--lines`` clean lines (stubble removed) and, when the field
has stubble, one more line with it; per line the standard deviation and mean of wheel minus ultrasonic
frame height, and per surface the wheel's sinkage correction (mean over the clean lines).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..machine import load_machine
from ..plant.field import load_field
from ..sensors.comparison import compare_sensors, has_stubble
from ._common import add_json, add_preset, check_at_least, check_positive, emit, figure_file, progress, seed_number

DEFAULT_SURFACES = ("asphalt", "soil-road", "field-a")
#: what the paper reports (system.md 2.4): stubble line, and the clean lines' upper figure
PAPER = {"stubble_sd_m": 0.039, "clean_sd_max_m": 0.007}
MM = 1000.0


def register(sub) -> None:
    p = sub.add_parser("sensors", help="sensor test: wheel vs ultrasonic on asphalt, soil road, stubble field")
    p.add_argument("--surface", nargs="+", default=list(DEFAULT_SURFACES), metavar="FIELD",
                   help="field presets or TOML files (default: asphalt soil-road field-a)")
    p.add_argument("--lines", type=int, default=5, metavar="N",
                   help="clean lines per surface (default 5, as in the paper); a stubble line is added on fields with stubble")
    p.add_argument("--seed", type=seed_number, default=0, help="random seed of the fields and sensor noise (default 0)")
    p.add_argument("--speed", type=float, default=0.5, metavar="M_S",
                   help="forward speed, m/s (default 0.5, the paper's survey speed)")
    p.add_argument("--length", type=float, default=30.0, metavar="M", help="length of each line, m (default 30)")
    p.add_argument("--rate", type=float, default=300.0, metavar="HZ", help="simulation rate, Hz (default 300)")
    p.add_argument("--plot", type=figure_file, metavar="PNG", help="also draw both sensors' frame heights along one clean and the stubble line")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)


def _check(args) -> None:
    check_at_least("--lines", args.lines, 1, error=ConfigError)
    for name, unit in (("speed", "m/s"), ("length", "m"), ("rate", "Hz")):
        check_positive(f"--{name}", getattr(args, name), unit, error=ConfigError)


def run(args) -> int:
    _check(args)
    machine = load_machine(args.preset)
    fields = [(name, load_field(name)) for name in args.surface]  # validate all before the long part
    rng = np.random.default_rng(args.seed)
    results = []
    for name, field in fields:
        progress(args, f"sensors: {name} ...")
        results.append(compare_sensors(
            machine, field, name=name, clean_lines=args.lines, stubble_line=has_stubble(field),
            speed_m_s=args.speed, length_m=args.length, rate_hz=args.rate, rng=rng,
        ))
    obj = {
        "settings": {"lines": args.lines, "seed": args.seed, "speed_m_s": args.speed, "length_m": args.length,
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


def _surface_obj(r) -> dict:
    stubble = [line.sd_m for line in r.lines if line.stubble]
    return {
        "surface": r.surface,
        "lines": [{"line": line.line, "stubble": line.stubble, "sd_m": line.sd_m, "mean_m": line.mean_m,
                   "wheel_airborne_fraction": line.wheel_airborne_fraction, "fused_sinkage_m": line.fused_sinkage_m}
                  for line in r.lines],
        "clean_sd_max_m": r.clean_sd_m,
        "stubble_sd_m": stubble[0] if stubble else None,
        "sinkage_correction_m": r.sinkage_correction_m,
        "configured_sinkage_m": r.configured_sinkage_m,
    }


def _mm(value) -> str:
    return "-" if value is None else f"{value * MM:.1f}"


def _text(obj: dict) -> str:
    s = obj["settings"]
    lines = [
        f"sensor test: wheel minus ultrasonic frame height; {s['lines']} clean lines per surface, "
        f"{s['length_m']:g} m at {s['speed_m_s']:g} m/s, seed {s['seed']}",
        "",
        f"{'surface':<12} {'line':>4}  {'cover':<7} {'sd (mm)':>8} {'mean (mm)':>10} {'fused sinkage (mm)':>19} "
        f"{'wheel airborne':>15}",
    ]
    for surf in obj["surfaces"]:
        for line in surf["lines"]:
            lines.append(f"{surf['surface']:<12} {line['line']:>4}  {'stubble' if line['stubble'] else 'clean':<7} "
                         f"{_mm(line['sd_m']):>8} {_mm(line['mean_m']):>10} {_mm(line['fused_sinkage_m']):>19} "
                         f"{100 * line['wheel_airborne_fraction']:>14.1f}%")
    lines += [
        "",
        f"{'surface':<12} {'clean sd max':>13} {'stubble sd':>11} {'sinkage correction':>19} {'field sinkage':>14}   (mm)",
    ]
    for surf in obj["surfaces"]:
        lines.append(f"{surf['surface']:<12} {_mm(surf['clean_sd_max_m']):>13} {_mm(surf['stubble_sd_m']):>11} "
                     f"{_mm(surf['sinkage_correction_m']):>19} {_mm(surf['configured_sinkage_m']):>14}")
    paper = obj["paper"]
    lines += [
        "",
        f"paper: stubble line {_mm(paper['stubble_sd_m'])} mm, clean lines {_mm(paper['clean_sd_max_m'])} mm and smaller; "
        f"machine preset's correction {_mm(s['machine_sinkage_correction_m'])} mm",
    ]
    return "\n".join(lines)


def _plot(results, path: str) -> None:
    """One panel per surface: both sensors' frame height along line 1 and, if any, the stubble line."""
    from ..report.figures import plt, save  # noqa: PLC0415 (matplotlib only when asked)

    fig, axes = plt.subplots(len(results), 1, figsize=(9, 2.6 * len(results)), squeeze=False, sharex=True)
    for ax, r in zip(axes[:, 0], results):
        d = r.driven
        rows = [0] + [line.line - 1 for line in r.lines if line.stubble]
        for b, (c_w, c_u) in zip(rows, (("tab:blue", "tab:orange"), ("navy", "tab:red"))):
            label = "stubble line" if r.lines[b].stubble else f"line {b + 1}"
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
