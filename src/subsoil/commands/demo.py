"""``subsoil demo``: the main job on the built-in simulated tractor and field, written as a report."""

from __future__ import annotations

from pathlib import Path

from ._common import add_json, add_preset, emit, progress


def register(sub) -> None:
    p = sub.add_parser("demo", help="the main job on the simulated tractor and fields, as a report")
    add_preset(p)
    p.add_argument("--out", default="out/demo", metavar="DIR", help="report folder (default out/demo)")
    add_json(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from .model import model_summary
    from ..report.figures import bode_compare

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    progress(args, "[1] combined tractor + hitch model and its reduction")
    obj, text, a = model_summary(args.preset)
    bode_compare({"full model (eq. 4)": a.full, "reduced GT (eq. 5)": a.reduced}, out / "model_bode.png",
                 mark_hz=a.band_max_hz, title="Hitch command to tool height")
    report = out / "report.md"
    report.write_text("\n".join([
        "# subsoil demo report", "",
        "## 1. The machine model", "", "```", text, "```", "", "![Bode diagram](model_bode.png)", "",
    ]))
    emit(args, {"report": str(report), "model": obj}, f"{text}\n\nreport: {report}")
    return 0
