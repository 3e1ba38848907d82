"""``subsoil demo``: the main job on the built-in simulated tractor and fields, written as a report."""

from __future__ import annotations

from ._common import add_json, add_preset, check_at_least, emit, progress, seed_number


def register(sub) -> None:
    p = sub.add_parser("demo", help="the whole chain on the simulated tractor and fields, as a report")
    add_preset(p)
    p.add_argument("--out", default="out/demo", metavar="DIR", help="report folder (default out/demo)")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="random fields per trial (default 20)")
    p.add_argument("--seed", type=seed_number, default=None, metavar="S", help="repeat a demo (default: fresh, printed)")
    add_json(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..report.demo import run_demo

    check_at_least("--runs", args.runs, 1)
    last = {}

    def show(message: str) -> None:
        # simulation percentages come often: print one every 25 %
        if message.strip().endswith("%"):
            name, pct = message.rsplit(":", 1)
            step = int(float(pct.strip(" %")) // 25)
            if last.get(name) == step:
                return
            last[name] = step
        progress(args, message)

    result = run_demo(args.out, preset=args.preset, runs=args.runs, seed=args.seed, progress=show)
    text = result.report.read_text()
    emit(args, {"report": str(result.report), **result.summary}, f"{text}\nreport: {result.report}")
    return 0
