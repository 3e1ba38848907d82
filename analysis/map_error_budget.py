"""Where the controlled map's error over the noise-free map comes from: the default survey with one
error source at a time taken away (an oracle), the ratio (c)/noise-free of mean RMSEs per variant.

Variants (each on the same sets of random fields):

- ``as surveyed``: the default survey and map (presets/compaction/survey.toml, mapping.toml);
- ``sinkage offset known``: the map subtracts the true mean depth error of the survey instead of
  the one measured by its 20 spade checks (what a perfect calibration would give);
- ``no draught/moisture noise``: load cell and NIR sensor without noise;
- ``true depth``: the map uses the true tine depth (every depth error gone; what is left is the
  draught and moisture noise).

The oracles replace functions of ``subsoil.compaction.process`` for the run; nothing of the product
is changed.

    .venv/bin/python analysis/map_error_budget.py [--sets 2] [--fields 10] [--seed S]
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np

from subsoil.compaction import process, study
from subsoil.compaction.model import load_draught_model
from subsoil.compaction.settings import load_mapping_settings
from subsoil.compaction.survey import load_survey_settings
from subsoil.controllers.factory import from_json

from survey_sets import survey_sets  # this folder's shared set-up (run as a script)


def _true_depth(log, p):
    return process.MeasuredDepth(np.asarray(log.cycles["depth_true_m"], float), "true depth (oracle)", 0, False)


def _known_offset(log, depth_m=None):
    d = np.asarray(log.cycles["depth_measured_m"] if depth_m is None else depth_m, float)
    t = np.asarray(log.cycles["depth_true_m"], float)
    ok = np.isfinite(d) & np.isfinite(t)
    return float(np.mean(d[ok] - t[ok])), 1, 0.0


@contextlib.contextmanager
def _replaced(**functions):
    saved = {k: getattr(process, k) for k in functions}
    try:
        for k, f in functions.items():
            setattr(process, k, f)
        yield
    finally:
        for k, f in saved.items():
            setattr(process, k, f)


def main() -> None:
    args, seed, seeds, obj = survey_sets(__doc__.splitlines()[0], default_sets=2)
    survey, model, mapping = load_survey_settings(), load_draught_model(), load_mapping_settings()
    quiet = dataclasses.replace(survey, soil=dataclasses.replace(survey.soil, load_cell_noise=0.0,
                                                                 moisture_sensor_noise=0.0))
    variants = {"as surveyed": (survey, {}), "sinkage offset known": (survey, {"sinkage_offset": _known_offset}),
                "no draught/moisture noise": (quiet, {}), "true depth": (survey, {"measured_depth": _true_depth})}
    print(f"seed {seed}: {args.sets} sets of {args.fields} fields; RMSE in Mg m^-3")
    print("set seed | variant | (c) | noise-free | c/nf | depth error (c) mm")
    pooled: dict = {k: [] for k in variants}
    for s in seeds:
        for name, (settings, oracle) in variants.items():
            with _replaced(**oracle):
                res = study.run_study(settings, mapping, model, seed=int(s), fields=args.fields,
                                      controller=from_json(obj), controller_json=obj, cases=("controlled", "noise_free"))
            pooled[name] += res
            m = study.summarise(res)
            c, nf = m["controlled"]["mean"], m["noise_free"]["mean"]
            print(f"{s} | {name} | {c:.4f} | {nf:.4f} | {c / nf:.2f} | {1e3 * m['depth_error_m']['controlled']['mean']:.2f}",
                  flush=True)
    for name, res in pooled.items():
        m = study.summarise(res)
        print(f"all {len(res)} fields, {name}: c/nf {m['controlled']['mean'] / m['noise_free']['mean']:.3f}")


if __name__ == "__main__":
    main()
