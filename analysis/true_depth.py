"""The tine's true depth under control on the estimate: PIDF on the wheel, PIDF on the estimated tine
depth, LQG with preview, and what losing the frame IMU or adding the ultrasonic does; each controller's
point against the bound curve (design/bound_curve.py); how honest the estimator is on the twin.

Every configuration drives the same random fields (field A at 0.5 m/s, field B at 6 km/h, the paper's
trials) with the same sensor errors, through the trial's own path (``subsoil.sim.trials.run_trial``,
what ``subsoil trial`` runs). The estimator's inputs are the valve command and the estimation preset's
``inputs`` (the wheel, the hitch's position feedback, the frame IMU with the machine preset's
[frame_imu] errors), its model holding the wheel's error identified on the field ([wheel_error.*]);
"no IMU" leaves the IMU out, "with the ultrasonic" adds it (gated). Ranges are medians over the fields
after the settling time, of the true depth ("true"), of the wheel's reading ("measured") and of the true
depth below 1.1 Hz ("true < 1.1 Hz"). A point is (mean square tool speed from the hitch's position,
variance of the true depth) averaged over the fields; "curve" is the LQG curve's sd at that
activity (the preset's inputs) and, in brackets, the point's sd over it; "ceiling" the same for the
full-information preview limit. Both are on the estimator's model of the field (its ground with the
field's spectrum); a point more active than the curve's most active end is set against that end. For every estimator:
how many of its 95 % intervals hold the true depth, its error's sd against the sd it reports, and the
share of fields whose wheel innovations pass a Ljung-Box test at 1 % (20 lags), with their standard
deviation (1 if the filter's variance is right), lag-1 autocorrelation (0 if white) and median Q
(the 1 % critical value is 37.6), and the same share for the frame IMU's pitch and heave rows.

    .venv/bin/python analysis/true_depth.py [--runs 20] [--seed S] [--estimation earlier] [--white-wheel] [--ground random_walk]
    .venv/bin/python analysis/true_depth.py --identify --runs 20 --seed 101   # the [wheel_error] tables
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from subsoil.controllers.factory import from_json
from subsoil.controllers.lqg import OnEstimate
from subsoil.design.bound_curve import bound_curve, controller_point
from subsoil.design.for_machine import design_for_machine
from subsoil.design.lqg import design_lqg
from subsoil.estimation.model import tine_model
from subsoil.estimation.noise_id import fit_wheel_autocovariance, fit_wheel_error, ground_weights, wheel_error
from subsoil.estimation.settings import GROUND_MODELS, load_estimation
from subsoil.estimation.whiteness import ljung_box
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sim.metrics import split_tail_s
from subsoil.sim.paper import load_paper_trials
from subsoil.sim.trials import fresh_seed, run_trial

ALL = ("wheel", "ultrasonic", "hitch", "imu")
#: the moving-average identification: ground weights one cell either side of the wheel's point, the
#: error's autocovariance out to 1 m (past the sinkage's 0.5 m correlation length on both fields)
MA_REACH, MA_LAGS_M = 1, 1.0
#: label, kind, the estimator's inputs (None: the wheel's reading alone, no estimator; "inputs": the
#: estimation preset's, as `subsoil trial --controller lqg` reads them)
CONFIGS = [
    ("PIDF on the wheel", "pidf", None),
    ("PIDF on the estimate", "pidf", "inputs"),
    ("PIDF on the estimate, no IMU", "pidf", ("wheel", "hitch")),
    ("PIDF on the estimate, with the ultrasonic", "pidf", ALL),
    ("LQG with preview", "lqg", "inputs"),
    ("LQG, no IMU", "lqg", ("wheel", "hitch")),
    ("LQG, with the ultrasonic", "lqg", ALL),
]


def build_controller(machine, settings, est, field, speed, kind, sensors):
    """The run-time controller of a configuration; ``est`` loaded for the field."""
    sensors = est.inputs if sensors == "inputs" else sensors
    common = dict(speed_m_s=speed, fs=settings.control_rate, setpoint_m=settings.setpoint_depth,
                  computation_delay=settings.computation_delay)
    if kind == "lqg":
        return from_json(design_lqg(machine, field, sensors=sensors, estimation=est, **common))
    if sensors is None:
        return from_json(design_for_machine(kind, machine, settings))
    model = tine_model(machine, field, params=est, sensors=sensors, **common)
    return OnEstimate(from_json(design_for_machine(kind, machine, settings)), model)


def run_config(machine, settings, est, field, speed, length, kind, sensors, *, runs, seed):
    """One configuration through the trial's own path (``subsoil.sim.trials.run_trial``)."""
    loop = build_controller(machine, settings, est, field, speed, kind, sensors)
    res = run_trial(machine, field, loop, speed_m_s=speed, length_m=length, runs=runs, seed=seed,
                    settings=settings, estimation=est)
    p, tail = res.passes, split_tail_s(settings.band_split)
    k0, k1 = int(settings.settle_time * p.fs), p.t_s.size - int(tail * p.fs)
    speed_ms, var = controller_point(p, machine, settings.settle_time, tail)
    out = {"true": np.median(res.true.range_m), "measured": np.median(res.measured.range_m),
           "low": np.median(res.true.range_low_m), "speed_ms": speed_ms, "var": var}
    if res.estimate_m is not None:
        out.update(honesty(res, loop, k0, k1))
    return out


def honesty(res, loop, k0: int, k1: int) -> dict:
    """Share of the 95 % intervals holding the true depth, its error's sd against the reported one,
    and the share of fields whose wheel innovations pass Ljung-Box at 1 % (20 lags)."""
    err = res.estimate_m[:, k0:k1] - res.passes.depth_true_m[:, k0:k1]
    err = err - err.mean(axis=1, keepdims=True)  # the offset (sinkage and pitch bias at the start) apart
    sd = res.estimate_sd_m[k0:k1]
    nu = loop.estimator.normalised_innovations("wheel")[k0:k1]
    nu0 = nu - np.nanmean(nu, axis=0)
    out = {"coverage": float(np.mean(np.abs(err) <= 1.96 * sd[None, :])),
           "error_sd": float(np.std(err)), "reported_sd": float(np.sqrt(np.mean(sd**2))),
           "white": white_share(nu), "q": float(np.median([ljung_box(nu[:, i], 20)[0] for i in range(nu.shape[1])])),
           "nu_sd": float(np.nanstd(nu)), "nu_lag1": float(np.nanmean(nu0[1:] * nu0[:-1]) / np.nanmean(nu0**2))}
    if "imu" in loop.model.rows:
        out["imu_white"] = tuple(white_share(loop.estimator.normalised_innovations(r)[k0:k1]) for r in ("pitch", "heave"))
    return out


def white_share(nu) -> float:
    """Share of the fields (columns) whose innovations pass Ljung-Box at 1 % over 20 lags."""
    return float(np.mean([ljung_box(nu[:, i], 20)[1] > 0.01 for i in range(nu.shape[1])]))


def curve_cell(curve, r, *, ceiling: bool = False) -> str:
    """A curve's depth sd (mm) at the point's activity and the point's sd over it; beyond the curve's
    most active end (the model's LQG is never that active), the end's sd and the ratio to it."""
    c = curve.ratio(r["speed_ms"], r["var"], ceiling=ceiling)
    where = "" if c["where"] == "on" else ("beyond its end: " if c["where"].startswith("beyond") else "below its end: ")
    return f"{where}{1e3 * c['curve_sd_m']:.2f} ({c['ratio']:.2f})"


def identify(machine, settings, trials, runs: int, seed: int) -> None:
    """The wheel's error on each field under PIDF on the wheel, fitted (the preset's [wheel_error.*])."""
    for name in ("field-a", "field-b"):
        trial = trials[name]
        field = load_field(trial.field)
        res = run_trial(machine, field, from_json(design_for_machine("pidf", machine, settings)),
                        speed_m_s=trial.speed_m_s, length_m=trial.length_m, runs=runs, seed=seed, settings=settings)
        ahead, dx = machine.sensor_ahead_of_tine("wheel"), trial.speed_m_s / res.passes.fs
        e = wheel_error(res.passes, ahead, settings.settle_time)
        weights, rest = ground_weights(res.passes, ahead, dx, MA_REACH, settings.settle_time)
        ma = fit_wheel_autocovariance(rest, dx, white_sd=load_estimation(field=trial.field).wheel_error.white_sd, max_lag_m=MA_LAGS_M,
                                      weights=weights)
        print(f"{trial.field}: moving average: ground_weights {[round(k, 4) for k in ma.ground_weights]}, "
              f"lag_spacing {dx:.6g} m, white_sd {ma.white_sd:.6g} m, error sd {1e3 * np.std(rest):.2f} mm, "
              f"autocovariance (m^2) {[float(f'{c:.4g}') for c in ma.autocovariance]}")
        for order in (1, 2):
            fit = fit_wheel_error(e, dx, order=order)
            miss = np.sqrt(np.mean((fit.model_m2 - fit.autocovariance_m2) ** 2)) / fit.autocovariance_m2[0]
            q = fit.params
            print(f"{trial.field}: order {order}: sd {1e3 * q.sd:.2f} mm, length {q.length:.3f} m, white "
                  f"{1e3 * q.white_sd:.3f} mm; misfit {100 * miss:.1f} % of the variance "
                  f"(error sd {1e3 * np.std(e):.2f} mm)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=None, help="default: fresh, printed")
    ap.add_argument("--fields", default="field-a,field-b", help="paper trials to run (default both)")
    ap.add_argument("--only", default=None, help="configurations to run, by number in CONFIGS (e.g. 0,4)")
    ap.add_argument("--estimation", default="default",
                    help="estimation preset (default the shipped one; earlier: the estimator before its "
                         "innovations were made white, the 'before')")
    ap.add_argument("--white-wheel", action="store_true",
                    help="the estimator without the wheel's identified error (white wheel_noise): the 'before'")
    ap.add_argument("--ground", choices=GROUND_MODELS, default=None,
                    help="the estimator's ground model (default the preset's; random_walk: the 'before')")
    ap.add_argument("--identify", action="store_true", help="fit the wheel's error instead (the preset's tables)")
    args = ap.parse_args()
    seed = fresh_seed() if args.seed is None else args.seed
    from subsoil.sim.settings import load_sim_settings  # noqa: PLC0415

    machine, settings = load_machine(), load_sim_settings()
    trials = load_paper_trials()
    if args.identify:
        print(f"seed {seed}, {args.runs} fields under PIDF on the wheel")
        identify(machine, settings, trials, args.runs, seed)
        return
    configs = CONFIGS if args.only is None else [CONFIGS[int(i)] for i in args.only.split(",")]
    print(f"seed {seed}, {args.runs} fields; ranges in mm (median over fields); point: rms tool speed mm/s, "
          f"true depth sd mm; curve/ceiling: sd mm at that activity; estimator: 95 % coverage, error sd / "
          f"reported sd (mm), share of fields with white wheel innovations (their sd and lag-1 autocorrelation)")
    for name in args.fields.split(","):
        trial = trials[name]
        field = load_field(trial.field)
        est = load_estimation(args.estimation, field=trial.field)
        if args.white_wheel:
            est = dataclasses.replace(est, wheel_error=None)
        if args.ground is not None:
            est = dataclasses.replace(est, ground_model=args.ground)
        curve = bound_curve(machine, field, speed_m_s=trial.speed_m_s, fs=settings.control_rate,
                            setpoint_m=settings.setpoint_depth, sensors=est.inputs,
                            computation_delay=settings.computation_delay, estimation=est)
        print(f"\n{name} at {trial.speed_m_s:g} m/s")
        print("controller | true | measured | true < 1.1 Hz | point | curve | ceiling | estimator")
        for label, kind, sensors in configs:
            r = run_config(machine, settings, est, field, trial.speed_m_s, trial.length_m, kind, sensors,
                           runs=args.runs, seed=seed)
            cells = [curve_cell(curve, r, ceiling=ceiling) for ceiling in (False, True)]
            extra = (f"{100 * r['coverage']:.0f} %, {1e3 * r['error_sd']:.2f} / {1e3 * r['reported_sd']:.2f}, "
                     f"{100 * r['white']:.0f} % (sd {r['nu_sd']:.2f}, lag 1 {r['nu_lag1']:.2f}, median Q {r['q']:.0f})"
                     + ("" if "imu_white" not in r else
                        f"; IMU pitch / heave white {100 * r['imu_white'][0]:.0f} / {100 * r['imu_white'][1]:.0f} %")
                     if "coverage" in r else "-")
            print(f"{label} | {1e3 * r['true']:.1f} | {1e3 * r['measured']:.1f} | {1e3 * r['low']:.1f} | "
                  f"{1e3 * np.sqrt(r['speed_ms']):.1f}, {1e3 * np.sqrt(r['var']):.2f} | {cells[0]} | {cells[1]} | "
                  f"{extra}", flush=True)


if __name__ == "__main__":
    main()
