"""The main job end to end on the twin, as a Markdown report with figures.

1. the combined tractor + hitch model and its reduction (paper eqs. 4-5);
2. a multisine experiment on the twin and the identified hitch model;
3. P, lead, PID and PIDF designed on the *identified* model with the paper's specs;
4. the paper's field trials (field A at 0.5 m/s, field B at 6 km/h), every controller on the same
   random fields, medians and 10-90 % spreads beside the paper's figures, each judged against its
   acceptance bounds;
5. field A again with one assumption the paper does not fix changed at a time (clods under the wheel,
   the wheel's position), the surface refitted each time: which predictions rest on it;
6. the compaction survey and its maps in the paper's three cases (no control with the depth ignored
   or used, PIDF control) beside a map of the noise-free density: what the depth control is for.

One function per section; ``run_demo`` strings them together. Section 6 needs nothing from sections 4
and 5 (only section 3's PIDF), so when its survey maps its fields in worker processes it runs on a
thread beside them: the thread mostly drives the twin (compiled, without the GIL) and waits for the
workers, which draw the soil and make the maps, while sections 4 and 5 run here. Every section uses
its own random streams, so the report is the one the sections give one after the other.
"""

from __future__ import annotations

import dataclasses
import json
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..controllers.types import DESIGN_TYPES
from ..lti import dc_gain, factored, poles_list, save_model, to_jsonable
from ..lti import from_json as model_from_json
from ..machine import DEFAULT_MACHINE, load_machine
from ..sim.paper import CONTROLLERS, load_paper_trials
from ..sim.settings import load_sim_settings
from ..sim.trials import fresh_seed, run_trials

__all__ = ["run_demo", "DemoResult"]

DESIGNED = DESIGN_TYPES
SURVEY_FIELDS = 3  # random fields of the demo's survey (each is 10 lines of 100 m, twice: ~7 s a field)


@dataclass(frozen=True)
class DemoResult:
    report: Path
    summary: dict


def _mm(v: float) -> str:
    return f"{1e3 * v:.1f}"


def _cell(s: dict) -> str:
    return f"{_mm(s['median'])} ({_mm(s['p10'])}–{_mm(s['p90'])})"


@dataclass
class _Run:
    """What every section of one demo run shares."""

    out: Path
    preset: str
    machine: object
    settings: object
    runs: int
    seed: int
    progress: object
    summary: dict
    designs: dict = dataclasses.field(default_factory=dict)  # kind -> controller JSON of section 3


def run_demo(out: str | Path, *, preset: str = DEFAULT_MACHINE, runs: int | None = None, seed: int | None = None,
             survey_fields: int = SURVEY_FIELDS, progress=print) -> DemoResult:
    """Run the whole chain; write ``out/report.md`` with its figures and JSON files; return a summary."""
    started = time.monotonic()
    out = Path(out)
    (out / "controllers").mkdir(parents=True, exist_ok=True)
    seed = fresh_seed(seed)
    settings = load_sim_settings()
    runs = settings.runs if runs is None else runs
    run = _Run(out, preset, load_machine(preset), settings, runs, seed, progress, {"seed": seed, "runs": runs})
    md: list[str] = ["# subsoil demo report", "",
                     f"Machine preset `{preset}`; {runs} random fields per trial; seed {seed} "
                     f"(rerun with `subsoil demo --seed {seed}` to repeat it, or leave it out for fresh fields).", ""]
    model_obj, lines = _model_section(run)
    md += lines
    ident, lines = _identification_section(run, model_obj)
    md += lines
    controllers, lines = _design_section(run, ident)
    md += lines
    with ThreadPoolExecutor(1) as beside:
        survey = _start_survey(run, survey_fields, beside)
        md += _trials_and_assumptions(run, controllers, ident)
        survey_md, run.summary["survey"] = survey()
    md += survey_md
    elapsed = time.monotonic() - started
    md += [f"_Run time {elapsed:.0f} s._", ""]
    report = out / "report.md"
    report.write_text("\n".join(md))
    (out / "summary.json").write_text(json.dumps(to_jsonable(run.summary), indent=2) + "\n")
    run.summary["elapsed_s"] = elapsed
    return DemoResult(report=report, summary=run.summary)


def _start_survey(run: _Run, fields: int, beside: ThreadPoolExecutor):
    """Section 6 started on ``beside`` if its fields go to worker processes (its figures are then drawn
    there, so no two threads of this process draw at once: pyplot is not thread-safe), else deferred;
    call the result for ``(markdown, summary)``."""
    from ..compaction.study import default_workers

    if fields > 1 and default_workers(fields) > 1:
        return beside.submit(_survey_section, run, fields).result
    return lambda: _survey_section(run, fields)


def _trials_and_assumptions(run: _Run, controllers: dict, ident) -> list[str]:
    """Sections 4 and 5."""
    progress = run.progress
    progress("[4/4] the paper's field trials, every controller on the same random fields")
    md = ["## 4. Field trials", "",
          "Depth ranges in mm, median over the random fields with the 10–90 % spread. *measured* is the "
          "depth the pendulum wheel reports (what the paper could see); *true* is the simulated tine depth. "
          "Only the uncontrolled figures marked *calibration* were used to fit the field surface; all "
          "controlled figures are predictions.", ""]
    run.summary["trials"] = {}
    for name, trial in load_paper_trials().items():
        md += _trial_section(run, name, trial, controllers, ident)
    return md + _assumptions_section(run, controllers)


def _model_section(run: _Run):
    from .model import model_summary
    from .figures import bode_compare

    run.progress("[1/4] combined tractor + hitch model and its reduction")
    model_obj, model_text, analysis = model_summary(run.preset)
    bode_compare({"full model (eq. 4)": analysis.full, "reduced GT (eq. 5)": analysis.reduced},
                 run.out / "model_bode.png", mark_hz=analysis.band_max_hz, title="Hitch command to tool height")
    run.summary["model"] = {k: model_obj[k] for k in ("reduced_poles", "reduced_dc_gain", "modes_hz", "rigid_body_hz")}
    return model_obj, ["## 1. The machine model", "", "```", model_text, "```", "",
                       "![Bode: full vs reduced](model_bode.png)", ""]


def _identification_section(run: _Run, model_obj: dict):
    from ..ident import identify_twin
    from ..ident.plot import plot_identification

    run.progress("[2/4] multisine identification of the hitch on the twin")
    ident = identify_twin(run.machine, seed=run.seed % (2**31))
    save_model(run.out / "hitch_model.json", ident.model_json)
    plot_identification(ident, run.out / "identification.png", title="Hitch identified on the twin")
    true_poles = sorted(p[0] for p in model_obj["reduced_poles"])
    fit_poles = sorted(p[0] for p in poles_list(ident.model))
    run.summary["identified"] = {"poles": [p.real for p in fit_poles], "dc_gain": dc_gain(ident.model)}
    return ident, [
        "## 2. Identification (optimised multisine, errors-in-variables FRF, ML fit)", "",
        f"Identified: `{factored(ident.model)}` m/V.", "",
        "| | twin's design model (reconstructed) | identified |", "|---|---|---|",
        f"| poles (1/s) | {', '.join(f'{p:.3f}' for p in true_poles)} | {', '.join(f'{p.real:.3f}' for p in fit_poles)} |",
        f"| DC gain (m/V) | {model_obj['reduced_dc_gain']:.5f} | {dc_gain(ident.model):.5f} |", "",
        "The twin's own response includes the tractor modes and sensor noise; the fit sees only the data.", "",
        "![identification](identification.png)", ""]


def _design_section(run: _Run, ident):
    from ..controllers.factory import from_json
    from ..design.defaults import load_design_defaults
    from ..design.for_machine import design_for_machine
    from ..design.plot import plot_design

    run.progress("[3/4] P, lead, PID and PIDF by root locus on the identified model")
    specs = load_design_defaults().specs
    designs, controllers = {}, {"none": None}
    md = [f"## 3. Controllers (root locus, the design preset's specs: P at zeta {specs.zeta_p:g}; others Ts "
          f"{specs.settling_time:g} s, {specs.overshoot:g} % overshoot)", "",
          "| controller | C(s) (V/m) | Ts (s) cont. / discrete | overshoot (%) cont. / discrete | static error (%) |",
          "|---|---|---|---|---|"]
    for kind in DESIGNED:
        obj = design_for_machine(kind, run.machine, run.settings, plant=ident.model)
        designs[kind] = run.designs[kind] = obj
        save_model(run.out / "controllers" / f"{kind}.json", obj)
        plot_design(obj, run.out / "controllers" / f"{kind}.png")
        controllers[kind] = from_json(obj)
        c, d = obj["predicted"], obj["predicted_discrete"]
        cs = factored(model_from_json(obj["continuous"], allow_improper=True))
        md.append(f"| {kind} | `{cs}` | {c['settling_time_s']:.2f} / {d['settling_time_s']:.2f} | "
                  f"{c['overshoot_pct']:.1f} / {d['overshoot_pct']:.1f} | {100 * c['steady_state_error']:.1f} |")
    md += ["", "Root loci and step responses: " + ", ".join(f"[{k}](controllers/{k}.png)" for k in DESIGNED), ""]
    run.summary["designs"] = {k: {"predicted": v["predicted"], "predicted_discrete": v["predicted_discrete"]}
                              for k, v in designs.items()}
    return controllers, md


def _trial_section(run: _Run, name: str, trial, controllers: dict, ident) -> list[str]:
    from ..plant.field import load_field
    from .figures import pass_figure, ranges_figure

    t0 = time.monotonic()
    results = run_trials(run.machine, load_field(trial.field), controllers, speed_m_s=trial.speed_m_s,
                         length_m=trial.length_m, runs=run.runs, seed=run.seed, settings=run.settings,
                         progress=lambda f: run.progress(f"      {name}: {100 * f:5.1f} %"))
    run.progress(f"      {name}: {len(controllers)} controllers x {run.runs} fields in {time.monotonic() - t0:.0f} s")
    summ = {k: r.summary() for k, r in results.items()}
    run.summary["trials"][name] = summ
    bound = _bound_std(ident.model, results["none"], run.settings)
    summ["bound_std_m"] = bound
    md = [f"### {name} at {trial.speed_m_s:g} m/s over {trial.length_m:g} m", "",
          "| controller | range measured | range true | below 1.1 Hz measured | beyond 1.1 Hz measured | std true |",
          "|---|---|---|---|---|---|"]
    for k in CONTROLLERS:
        s = summ[k]
        md.append(f"| {k} | {_cell(s['range_m']['measured'])} | {_cell(s['range_m']['true'])} | "
                  f"{_cell(s['range_low_m']['measured'])} | {_cell(s['range_high_m']['measured'])} | "
                  f"{_cell(s['std_m']['true'])} |")
    md += ["", f"The bound: no causal controller on the identified hitch, with a perfect "
               f"depth measurement at {run.settings.control_rate:g} Hz, gets the true depth's standard deviation below "
               f"**{1e3 * bound:.2g} mm** against this field's uncontrolled depth variation (median of the fields; "
               f"compare the last column). The sensor, not the hitch, is what keeps the controllers above it.", ""]
    md += _true_depth(run, trial, summ)
    md += _reproduction(trial, summ)
    ranges_figure({k: r.measured.range_m for k, r in results.items()},
                  {k: r.true.range_m for k, r in results.items()}, run.out / f"{name}_ranges.png",
                  paper={f.controller: f.value for f in trial.figures if f.metric == "range_m"},
                  title=f"{name}: depth range per controller ({run.runs} fields)")
    for k in ("none", "pidf"):
        pass_figure(results[k].passes, 0, run.settings, run.out / f"{name}_{k}_pass.png",
                    title=f"{name}, controller {k}, field 1 of {run.runs}")
    return md + ["", f"![ranges]({name}_ranges.png)", "", f"![no control]({name}_none_pass.png)",
                 f"![PIDF]({name}_pidf_pass.png)", ""]


def _true_depth(run: _Run, trial, summ: dict) -> list[str]:
    """What the true-depth column shows: the tine's range against what the wheel reported."""
    ahead = run.machine.sensor_ahead_of_tine("wheel")
    controlled = [k for k in CONTROLLERS if k != "none"]
    ratio = {k: summ[k]["range_m"]["true"]["median"] / summ[k]["range_m"]["measured"]["median"] for k in controlled}
    pidf = summ["pidf"]["range_m"]
    return [f"What the wheel reports is not the tine's depth. It reads the ground {ahead:g} m ahead of the tine "
            f"({ahead / trial.speed_m_s:.1f} s ahead at {trial.speed_m_s:g} m/s) from a frame that pitches with the "
            "tractor, and the controllers regulate that reading. Under control the tine's true range is "
            f"{min(ratio.values()):.1f}-{max(ratio.values()):.1f} times what the wheel reports (PIDF: "
            f"{_mm(pidf['measured']['median'])} mm measured, {_mm(pidf['true']['median'])} mm true). This is a "
            "finding about the paper's machine, not a flaw of the twin: the paper's figures are the wheel's, and "
            "the draught behind a compaction map is the tine's, at its true depth.", ""]


def _reproduction(trial, summ: dict) -> list[str]:
    """The paper's figures beside the twin's (measured by the wheel, as the paper's were), each judged
    against its acceptance bounds (``presets/trials/paper.toml``); records the verdicts in ``summ``."""
    md = ["", "| paper's figure | paper (mm) | accepted (mm) | twin measured median (mm) | twin true (mm) | |",
          "|---|---|---|---|---|---|"]
    verdicts = []
    for fig in trial.figures:
        s = summ[fig.controller][fig.metric]
        twin = s["measured"]["median"]
        tag = " (calibration)" if fig.calibrate else ""
        md.append(f"| {fig.controller} {fig.metric[:-2]}{tag}: {fig.note} | {_mm(fig.value)} | {fig.bounds_text()} | "
                  f"{_mm(twin)} | {_mm(s['true']['median'])} | {fig.verdict(twin)} |")
        verdicts.append({"controller": fig.controller, "metric": fig.metric, "paper_m": fig.value,
                         "accept_min_m": fig.accept_min, "accept_max_m": fig.accept_max, "twin_measured_m": twin,
                         "calibration": fig.calibrate, "reproduced": fig.accepts(twin)})
    if trial.best is not None:
        ranges = {k: summ[k]["range_m"]["measured"]["median"] for k in CONTROLLERS if k != "none"}
        lowest = min(ranges, key=ranges.get)
        ok = lowest == trial.best
        md += ["", f"The paper found **{trial.best}** best; in the twin the lowest measured range is **{lowest}** "
                   f"({_mm(ranges[lowest])} mm){'' if ok else f', {trial.best} has {_mm(ranges[trial.best])} mm'}: "
                   f"{'reproduced' if ok else 'not reproduced'}."]
        verdicts.append({"best": trial.best, "twin_lowest": lowest, "reproduced": ok})
    predicted = [v for v in verdicts if not v.get("calibration")]
    md += ["", f"Predictions reproduced: {sum(v['reproduced'] for v in predicted)} of {len(predicted)}.", ""]
    summ["reproduction"] = verdicts
    return md


def _bound_std(plant, uncontrolled, settings) -> float:
    """Median over the fields of the minimum-variance bound's standard deviation (m), each field's
    disturbance being its uncontrolled true depth deviation (Welch PSD)."""
    from scipy.signal import welch

    from ..design.bound import variance_bound

    fs = uncontrolled.passes.fs
    start = int(settings.settle_time * fs)
    stds = []
    for d in uncontrolled.passes.depth_true_m:
        f, psd = welch(d[start:] - d[start:].mean(), fs=fs, nperseg=min(1024, d.size - start))
        keep = f > 0
        stds.append(variance_bound(plant, (f[keep], np.maximum(psd[keep], 1e-16)), fs)["std_m"])
    return float(np.median(stds))


#: the key rows of the assumptions table (analysis/field_sensitivity.py has the whole of it): the two
#: assumptions that move field A's controlled predictions most, each at the other end of its range
KEY_ASSUMPTIONS = (
    ("field:clods.crushability", 0.0, "clods not flattened by the wheel"),
    ("machine:wheel_sensor.ahead_of_tine", 0.0, "wheel beside the tine"),
)
#: trial runs the refit of each key row may take: the level is one parameter and the range is nearly
#: linear in it on log scales, so a few Gauss-Newton steps from the preset's level are enough
KEY_ROW_EVALUATIONS = 4


def _assumptions_section(run: _Run, controllers: dict) -> list[str]:
    """Field A again with one assumption changed at a time, the surface refitted to the uncontrolled
    range each time (:mod:`subsoil.sim.sensitivity`): which predictions rest on the assumption."""
    from ..plant.field import load_field
    from ..sim.sensitivity import current_value, sensitivity_row

    trial = load_paper_trials()["field-a"]
    field = load_field(trial.field)
    designs = {k: (None if c is None else run.designs[k]) for k, c in controllers.items()}
    shipped = run.summary["trials"]["field-a"]
    rows, table = [], {}
    for key, value, label in KEY_ASSUMPTIONS:
        run.progress(f"      assumptions: field A, {label}")
        row = sensitivity_row(run.machine, field, trial, key, value, designs, runs=run.runs,
                              calibration_seed=run.seed, trial_seed=run.seed,
                              max_evaluations=KEY_ROW_EVALUATIONS, settings=run.settings)
        table[label] = {"key": key, "value": value, "preset_value": current_value(run.machine, field, key),
                        "refitted": row.calibrated,
                        "range_m": {k: {d: row.median(k, depth=d) for d in ("measured", "true")} for k in CONTROLLERS}}
        rows.append((f"{label} ({key.split(':')[1]} = {value:g}, preset {table[label]['preset_value']:g})",
                     table[label]["range_m"]))
    run.summary["assumptions_field_a"] = table
    preset_cells = {k: {d: shipped[k]["range_m"][d]["median"] for d in ("measured", "true")} for k in CONTROLLERS}
    md = ["## 5. Which predictions rest on an assumption: field A, one assumption changed at a time", "",
          "The paper does not say how much of a clod the wheel flattens, nor where the wheel runs relative to "
          "the tine; the presets carry a reasoned value for each (their notes say what it rests on). Each row "
          "below changes one of them, refits the field's ISO 8608 level to the uncontrolled range as "
          "`subsoil calibrate` does, and runs every controller on the same random fields as section 4. "
          "Depth range in mm, median over the fields, measured by the wheel / true at the tine. The whole table "
          "(stalk and clod crushability, wheel position, ISO exponent, pendulum damping, fields A and B) is "
          "`analysis/field_sensitivity.py`, recorded in `analysis/README.md`.", "",
          "| case | " + " | ".join(CONTROLLERS) + " |", "|---" * (len(CONTROLLERS) + 1) + "|"]
    for label, cells in [("as the presets say (section 4)", preset_cells)] + rows:
        md.append(f"| {label} | " + " | ".join(f"{_mm(cells[k]['measured'])} / {_mm(cells[k]['true'])}"
                                               for k in CONTROLLERS) + " |")
    clods, beside = (table[label]["range_m"]["pidf"] for _, _, label in KEY_ASSUMPTIONS)
    md += ["", f"A wheel that reads the clods as steps is answered by every controller: PIDF measures "
               f"{_mm(clods['measured'])} mm instead of {_mm(preset_cells['pidf']['measured'])} mm. Within this "
               "twin, then, the paper's controlled figures hold only if field A's wet clods gave way under the "
               "wheel, which the paper does not state (its sensor test agrees weakly; see the field preset's note). "
               "With the wheel beside the tine, what it measures is the depth at the tine "
               f"(PIDF {_mm(beside['measured'])} / {_mm(beside['true'])} mm).", ""]
    return md


def _survey_section(run: _Run, fields: int) -> tuple[list[str], dict]:
    """The compaction survey of ``fields`` random fields in the paper's three cases, mapped, beside a
    map kriged from the true density at the same samples; every field's map products and the first
    field's run logs are kept. Returns the markdown and the summary of the maps."""
    from ..compaction.model import load_draught_model
    from ..compaction.settings import load_mapping_settings
    from ..compaction.study import run_study, summarise
    from ..compaction.survey import load_survey_settings
    from ..controllers.factory import from_json

    run.progress(f"      the compaction survey: {fields} random fields, three cases, mapped")
    s, mapping, model = load_survey_settings(), load_mapping_settings(), load_draught_model()
    pidf = run.designs["pidf"]  # section 3's design; from_json below gives it fresh run-time state
    results = run_study(s, mapping, model, seed=run.seed, fields=fields, controller=from_json(pidf),
                        controller_json=pidf, out_dir=run.out / "survey", machine=run.machine)
    m = summarise(results)
    sv, p = s.survey, mapping.processing
    rows = (("depth_ignored", "(a) no control, depth ignored"), ("depth_corrected", "(b) no control, measured depth used"),
            ("controlled", "(c) PIDF control, measured depth used"), ("noise_free", "noise-free density at the samples of (c)"))

    def rmse(case):
        r = m[case]
        return f"{r['mean']:.4f} ({r['min']:.4f}–{r['max']:.4f})"

    def depth(case):
        r = m["depth_error_m"].get(case)
        return f"{_mm(r['mean'])}" if r else "–"

    ratio = m["controlled"]["mean"] / m["noise_free"]["mean"]
    figure = Path(results[0].outputs["compare_png"]).relative_to(run.out)
    ordered = round(m["ordered_fraction"] * len(results))
    md = ["## 6. The compaction map: what the depth control is for", "",
          f"A survey of {fields} random fields of {sv.field_length:g} m x {sv.field_width:g} m ({sv.lines} lines "
          f"{sv.line_spacing:g} m apart at {sv.speed:g} m/s, logged at {sv.log_rate:g} Hz; soil truth from "
          f"`presets/compaction/survey.toml`, terrain of {sv.field_preset}), bulk density mapped at "
          f"{100 * p.reference_depth:.0f} cm from draught, depth and moisture with the **illustrative** draught "
          "model (the paper's coefficients were lost; calibrate against cores before real use). The three cases "
          "drive the same fields with the same logger noise. The last row is a map kriged from the true density "
          "at the samples of (c): the error of sampling and interpolation alone. RMSE of the map against the "
          "true density at the reference depth in Mg m^-3, mean over the fields (min–max); depth error: RMS "
          "of the depth the map used minus the true tine depth, mm.", "",
          "| case | map RMSE | depth error |", "|---|---|---|"]
    md += [f"| {label} | {rmse(case)} | {depth(case) if case != 'noise_free' else '–'} |" for case, label in rows]
    md += ["", f"(c) < (b) < (a) on {ordered} of {len(results)} fields. The controlled map is {ratio:.2f} times "
           "the noise-free one; within 1.5 times would leave the map's error mostly to sampling and "
           "interpolation, and `analysis/README.md` (map_error_budget.py) shows which sensor errors keep it above "
           "that. Field 0, the true density and the three maps:", "", f"![survey]({figure.as_posix()})", "",
           "Its run logs (`survey/survey-*.sqlite`) and map products (GeoPackage, GeoTIFF, PNG, CSV per case, "
           f"under `{figure.parent.as_posix()}/`) open in QGIS; `subsoil map survey/survey-controlled.sqlite` "
           "(from the report folder) maps a log again.", ""]
    return md, m
