"""A subsoiling prescription on the twin's survey, driven: what it saves against uniform deep loosening,
what it treats, and how well the tine follows it.

For each realisation (a fresh seed, printed; the realisations' seeds are spawned from it):

1. the default survey (presets/compaction/survey.toml) driven under PIDF and mapped, as
   ``subsoil survey --controller pidf`` does (:func:`subsoil.compaction.study.run_study`, case
   "controlled"); the soil truth is realised again from the same seed and checked against the study's
   own map error, so the truth scored against is the one surveyed;
2. ``subsoil prescribe`` on the controlled map (the prescription preset's criterion and probability);
3. every survey line driven by ``subsoil run --backend sim --fast --controller pidf --prescription``
   (a realtime preset per line puts the pass's start and heading on the line), and again with the
   uniform set point of the prescription's deepest zone and no prescription (same seed: same terrain).

Scored against the truth at the reference depth (true density > the criterion's threshold = truly
compacted):

- loosened area: share of the field's cells in a zone deeper than the idle depth (uniform: all);
- fuel proxy: sum over the driven lines of the true draught (the survey soil's draught model at the true
  tine depth) x distance, prescription over uniform;
- recall and precision over the field's cells (treated = in a loosening zone) and along the driven lines
  by distance (treated = the true tine depth reached the shallowest working depth); the cells also for
  the same map prescribed at other probability levels (``LEVELS``, not driven);
- tracking: the run's measured and true depth minus the set point (cycles in auto after the settling
  time), all cycles and those with the set point held; beside it the uniform runs' measured depth
  figures and the paper's field A PIDF range (trials preset);
- the ramps: how far the true depth trails the set point while it moves (mean along the motion);
- the same ground: on the cycles the prescription holds its deepest zone's depth (the uniform run's set
  point), the measured depth's robust range of both runs and the share of those cycles whose command was
  at the controller's limits (same seed and speed: cycle k is at the same place in both runs).

The median over realisations is printed, with each realisation's row.

    .venv/bin/python analysis/prescription.py [--realisations 5] [--seed S] [--out DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from subsoil.cli import main as cli
from subsoil.compaction import study
from subsoil.config import read_preset
from subsoil.compaction.georef import from_utm, to_utm, utm_crs
from subsoil.compaction.model import load_draught_model
from subsoil.compaction.settings import load_mapping_settings
from subsoil.compaction.survey import line_positions, load_survey_settings, realise_truth
from subsoil.controllers.factory import from_json
from subsoil.design.for_machine import design_for_machine
from subsoil.machine import load_machine
from subsoil.plant.soil import draught_n
from subsoil.prescription.follow import SetpointFollower
from subsoil.prescription.outputs import read_prescription
from subsoil.prescription.settings import load_prescription_settings
from subsoil.runlog import RunLogReader
from subsoil.runlog.gnss import parse_nmea, place_cycles
from subsoil.sim.settings import load_sim_settings
from subsoil.sim.trials import fresh_seed

#: probability levels the map is also prescribed at (cells scored, not driven); the preset's level is driven
LEVELS = (0.5, 0.65, 0.95)


def _cli(argv: list[str]) -> dict:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli(argv + ["--json"])
    if rc != 0:
        raise SystemExit(f"subsoil {' '.join(argv)} failed ({rc}): {err.getvalue().strip()}")
    return json.loads(out.getvalue())


def _realtime_for_line(path: Path, lat: float, lon: float, heading: float) -> Path:
    """The shipped realtime preset with the sim pass's start and heading put on a survey line."""
    text = (resources.files("subsoil") / "presets" / "realtime" / "default.toml").read_text()
    for key, value in (("origin_lat", lat), ("origin_lon", lon), ("heading", heading)):
        text, n = re.subn(rf"^{key} = {{ value = [-0-9.e]+", f"{key} = {{ value = {value:.10f}", text, flags=re.M)
        assert n == 1, key
    path.write_text(text)
    return path


def _track(log: Path) -> dict:
    with RunLogReader(log) as r:
        cyc = r.cycles(["t_s", "mode", "depth_true_m", "setpoint_depth_m", "speed_m_s"])
        fixes = parse_nmea(r.nmea())
    placed = place_cycles(cyc["t_s"], fixes)
    keep = placed["index"]
    return {"e": placed["easting_m"], "n": placed["northing_m"], "depth": cyc["depth_true_m"][keep],
            "speed": cyc["speed_m_s"][keep], "t": cyc["t_s"][keep]}


def _cycles(log: Path) -> dict:
    with RunLogReader(log) as r:
        return r.cycles(["t_s", "mode", "setpoint_depth_m", "depth_measured_m", "depth_true_m", "command_v"])


def _ramps_and_same_ground(p: dict, u: dict, deep: float, after_s: float, v_min: float, v_max: float) -> dict:
    """The prescription run ``p`` against the uniform run ``u`` (cycle columns): the true depth's lag behind
    the moving set point [m], and on the cycles ``p`` holds ``deep`` the measured errors and command limits."""
    n = min(p["t_s"].size, u["t_s"].size)
    p, u = {k: v[:n] for k, v in p.items()}, {k: v[:n] for k, v in u.items()}
    keep = (p["mode"] == "auto") & (u["mode"] == "auto") & (p["t_s"] >= after_s)
    sp = p["setpoint_depth_m"]
    rate = np.r_[0.0, np.diff(sp)]
    moving = keep & (rate != 0)
    lag = (sp - p["depth_true_m"]) * np.sign(rate)
    held_deep = keep & (rate == 0) & (sp == deep)
    out = {"lag_sum_m": float(np.nansum(lag[moving])), "moving": int(moving.sum()), "deep_cycles": int(held_deep.sum())}
    for name, c in (("p", p), ("u", u)):
        out[f"{name}_err_deep"] = (c["depth_measured_m"] - c["setpoint_depth_m"])[held_deep]
        out[f"{name}_limit_deep"] = int(((c["command_v"] <= v_min) | (c["command_v"] >= v_max))[held_deep].sum())
    return out


def _robust(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.subtract(*np.percentile(e, [99, 1]))) if e.size > 1 else float("nan")


def _line_score(tr: dict, truth, origin, soil, threshold: float, treated_depth: float) -> dict:
    x, y = tr["e"] - origin[0], tr["n"] - origin[1]
    inside = (x >= 0) & (x <= truth.x_m[-1]) & (y >= 0) & (y <= truth.y_m[-1])
    rho, grad, w = truth.at(x[inside], y[inside])
    dist = np.gradient(tr["t"])[inside] * tr["speed"][inside]  # m of travel per cycle
    depth = tr["depth"][inside]
    work = draught_n(soil, rho, w, depth, depth_gradient=grad) * dist
    compacted, treated = rho > threshold, depth >= treated_depth
    return {"work_j": float(work.sum()), "tp_m": float(dist[compacted & treated].sum()),
            "compacted_m": float(dist[compacted].sum()), "treated_m": float(dist[treated].sum())}


def _recall_precision(treated: np.ndarray, compacted: np.ndarray) -> dict:
    hit = (treated & compacted).sum()
    return {"recall": float(hit / max(compacted.sum(), 1)), "precision": float(hit / max(treated.sum(), 1))}


def realisation(seed: int, work: Path, s, mapping, model, machine, controller_json: dict, pres) -> dict:
    sv = s.survey
    out = work / f"r{seed}"
    res = study.run_study(s, mapping, model, seed=seed, controller=from_json(controller_json),
                          controller_json=controller_json, cases=("controlled",), out_dir=out / "survey",
                          machine=machine)[0]
    # the truth as run_study drew it (its seed tree), checked against its own map error
    _terrain, field_seq = np.random.SeedSequence(seed).spawn(2)
    truth = realise_truth(s, rng=np.random.default_rng(field_seq.spawn(3)[0]))
    crs = utm_crs(sv.origin_lat, sv.origin_lon)
    origin = tuple(float(v) for v in to_utm(sv.origin_lat, sv.origin_lon, crs))
    import rasterio  # noqa: PLC0415

    map_dir = out / "survey" / "controlled"
    from subsoil.compaction.kriging import MapGrid  # noqa: PLC0415

    with rasterio.open(map_dir / "bulk_density.tif") as src:
        v = src.read(1).astype(float)
        t = src.transform
    xs = t.c + (np.arange(v.shape[1]) + 0.5) * t.a
    ys = t.f + (np.arange(v.shape[0]) + 0.5) * t.e
    grid = MapGrid(xs, ys, t.a, v, v, "check", None)
    rmse = study.map_rmse(grid, truth, origin)
    if not np.isclose(rmse, res.rmse["controlled"], rtol=1e-4):
        raise SystemExit(f"seed {seed}: truth re-realised does not match the survey's (RMSE {rmse} vs "
                         f"{res.rmse['controlled']})")
    rx = out / "rx"
    summ = _cli(["prescribe", str(map_dir), "--out", str(rx)])
    threshold, idle = summ["threshold_mg_m3"], summ["idle_depth_m"]
    zones = read_prescription(rx)
    deep = float(zones.depths.max())
    # cells of the field: truly compacted against treated (in a zone deeper than idle)
    fx = np.arange(0.5, sv.field_length, 1.0)
    fy = np.arange(0.5, sv.field_width, 1.0)
    xx, yy = np.meshgrid(fx, fy)
    true_rho, _, _ = truth.at(xx, yy)
    f = SetpointFollower(zones, ramp_rate_m_s=1.0, setpoint_m=idle, antenna_to_tine_m=0.0, rate_hz=30.0,
                         settle_s=0.0)
    treated = f.depth_at(xx.ravel() + origin[0], yy.ravel() + origin[1]).reshape(xx.shape) > idle
    compacted = true_rho > threshold
    cells = {"loosened_fraction": float(treated.mean()), "compacted_fraction": float(compacted.mean()),
             **_recall_precision(treated, compacted)}
    # the same map prescribed at other probability levels (cells only: not driven)
    for level in LEVELS:
        rx_l = out / f"rx-{level:g}"
        _cli(["prescribe", str(map_dir), "--out", str(rx_l), "--probability", f"{level:g}"])
        f_l = SetpointFollower(read_prescription(rx_l), ramp_rate_m_s=1.0, setpoint_m=idle, antenna_to_tine_m=0.0,
                               rate_hz=30.0, settle_s=0.0)
        t_l = f_l.depth_at(xx.ravel() + origin[0], yy.ravel() + origin[1]).reshape(xx.shape) > idle
        rp = _recall_precision(t_l, compacted)
        cells.update({f"p{level:g}_loosened": float(t_l.mean()), f"p{level:g}_recall": rp["recall"],
                      f"p{level:g}_precision": rp["precision"]})
    # drive every line with the prescription and uniformly at the deepest zone's depth
    lines, uniform, tracking, tracking_u, same = [], [], [], [], []
    duration = sv.field_length / sv.speed
    for i, northing in enumerate(line_positions(sv)):
        east = i % 2 == 0
        x0 = 0.0 if east else sv.field_length
        lat, lon = from_utm(np.array([origin[0] + x0]), np.array([origin[1] + northing]), crs)
        rt = _realtime_for_line(out / f"rt{i}.toml", float(lat[0]), float(lon[0]), 90.0 if east else 270.0)
        base = ["run", "--backend", "sim", "--fast", "--controller", "pidf", "--speed", f"{sv.speed}",
                "--duration", f"{duration}", "--seed", str(seed + i), "--realtime", str(rt)]
        p = _cli(base + ["--prescription", str(rx), "--log", str(out / f"p{i}.sqlite")])
        u = _cli(base + ["--setpoint", f"{deep}", "--log", str(out / f"u{i}.sqlite")])
        tracking.append(p["prescription"])
        tu = _track(out / f"u{i}.sqlite")
        err_u = (tu["depth"] - deep)[tu["t"] >= u["depth"]["after_s"]]  # true depth, as the prescription's
        tracking_u.append({**u["depth"], "true_robust_range_m": float(np.subtract(*np.percentile(err_u, [99, 1]))),
                           "true_rms_m": float(np.sqrt(np.mean(err_u**2)))})
        same.append(_ramps_and_same_ground(_cycles(out / f"p{i}.sqlite"), _cycles(out / f"u{i}.sqlite"), deep,
                                           u["depth"]["after_s"], machine.hitch.v_min, machine.hitch.v_max))
        for logs, name in ((lines, "p"), (uniform, "u")):
            logs.append(_line_score(_track(out / f"{name}{i}.sqlite"), truth, origin, s.soil, threshold,
                                    pres.depths.working[0]))
    tot = {k: sum(r[k] for r in lines) for k in lines[0]}
    deep_n = max(sum(q["deep_cycles"] for q in same), 1)
    tot_u = sum(r["work_j"] for r in uniform)

    def med(key, part, group="all"):
        vals = [t[key][group][part] for t in tracking if t[key][group]]
        return float(np.median(vals)) if vals else float("nan")

    return {
        "seed": seed, "map_rmse": rmse, "threshold": threshold, "deep_m": deep, **cells,
        "fuel_ratio": tot["work_j"] / tot_u, "fuel_saving": 1 - tot["work_j"] / tot_u,
        "track_recall": tot["tp_m"] / max(tot["compacted_m"], 1e-9),
        "track_precision": tot["tp_m"] / max(tot["treated_m"], 1e-9),
        "true_range_all_mm": 1e3 * med("error_true", "range_m"),
        "true_robust_all_mm": 1e3 * med("error_true", "robust_range_m"),
        "meas_range_all_mm": 1e3 * med("error_measured", "range_m"),
        "meas_range_steady_mm": 1e3 * med("error_measured", "range_m", "steady"),
        "meas_robust_steady_mm": 1e3 * med("error_measured", "robust_range_m", "steady"),
        "meas_sd_steady_mm": 1e3 * med("error_measured", "std_m", "steady"),
        "true_rms_all_mm": 1e3 * med("error_true", "rms_m"),
        "true_robust_steady_mm": 1e3 * med("error_true", "robust_range_m", "steady"),
        "true_rms_steady_mm": 1e3 * med("error_true", "rms_m", "steady"),
        "uniform_range_mm": 1e3 * float(np.median([t["range_m"] for t in tracking_u])),
        "uniform_robust_mm": 1e3 * float(np.median([t["robust_range_m"] for t in tracking_u])),
        "uniform_sd_mm": 1e3 * float(np.median([t["std_m"] for t in tracking_u])),
        "uniform_true_robust_mm": 1e3 * float(np.median([t["true_robust_range_m"] for t in tracking_u])),
        "uniform_true_rms_mm": 1e3 * float(np.median([t["true_rms_m"] for t in tracking_u])),
        # over the lines together: the ramps' lag, and the deepest zone's held cycles in both runs
        "ramp_lag_mm": 1e3 * sum(q["lag_sum_m"] for q in same) / max(sum(q["moving"] for q in same), 1),
        "deep_meas_robust_mm": 1e3 * _robust(np.concatenate([q["p_err_deep"] for q in same])),
        "deep_uniform_robust_mm": 1e3 * _robust(np.concatenate([q["u_err_deep"] for q in same])),
        "deep_limit_share": sum(q["p_limit_deep"] for q in same) / deep_n,
        "deep_uniform_limit_share": sum(q["u_limit_deep"] for q in same) / deep_n,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=5)
    ap.add_argument("--seed", type=int, default=None, help="master seed (default fresh, printed)")
    ap.add_argument("--out", default=None, help="work folder (default a temporary one)")
    args = ap.parse_args()
    master = fresh_seed() if args.seed is None else args.seed
    seeds = [int(q.generate_state(1)[0]) for q in np.random.SeedSequence(master).spawn(args.realisations)]
    s, mapping, model = load_survey_settings(), load_mapping_settings(), load_draught_model()
    machine = load_machine(s.survey.machine_preset)
    cj = design_for_machine("pidf", machine, load_sim_settings())
    pres = load_prescription_settings()
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="prescription-"))
    work.mkdir(parents=True, exist_ok=True)
    table, _ = read_preset("trials", "paper")
    paper = next(f for f in table["field-a"]["figure"] if f["controller"] == "pidf" and f["metric"] == "range_m")
    print(f"master seed {master}; {args.realisations} realisations; work in {work}", flush=True)
    print(f"paper, field A at {table['field-a']['speed']['value']:g} m/s, PIDF depth range {paper['value']:g} m "
          f"(accepted to {paper['accept_max']:g} m); the survey drives at {s.survey.speed:g} m/s", flush=True)
    rows = []
    for seed in seeds:
        r = realisation(seed, work, s, mapping, model, machine, cj, pres)
        rows.append(r)
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()}), flush=True)
    keys = [k for k in rows[0] if k != "seed"]
    print("median over realisations:")
    for k in keys:
        print(f"  {k:24s} {np.median([r[k] for r in rows]):.4g}")


if __name__ == "__main__":
    sys.exit(main())
