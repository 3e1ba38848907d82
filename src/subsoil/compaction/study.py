"""The paper's point, measured: map error against the true field with and without depth control.

On the same random fields (same soil truth, same terrain), the cases of :data:`CASE_TABLE`:

(a) ``depth_ignored``   no depth control, and the model assumes the set depth;
(b) ``depth_corrected`` no depth control, the measured depth used in the model and the correction to
                        the reference depth;
(c) ``controlled``      depth control (PIDF by default), measured depth used as in (b);
(d) ``lqg_smoothed``    LQG with preview on the tine-depth estimator (the caller's, designed for the
                        survey's machine, field and speed; it reads its sensors as in a trial), the
                        samples mapped at the estimator's fixed-lag smoothed depth
                        (:mod:`subsoil.estimation.smoother`, lag ``[processing] depth_smoothing_lag``);

plus ``noise_free``: a map kriged the same way from the *true* bulk density at the reference depth at the
sample positions of (c): the error of sampling and interpolation alone, the floor for (c).
A study runs (a)-(c) and ``noise_free`` unless asked for more (:data:`PAPER_CASES`); ``subsoil survey
--compare`` runs every case.

The error is the RMSE [Mg m^-3] between the kriged map and the true bulk density at the reference
depth, over the map cells whose centres lie in the field. Beside it, per case, the RMS error [m] of the
depth the processing used (filtered, sinkage-corrected) against the true tine depth over the mapped
samples: what the depth sensor and the processing leave (the set depth in case (a)).

The fields are independent once their lines are driven: each field's soil truth, logger records and
maps depend only on its own seeds and rows. So with ``workers > 1`` the fields run in worker processes
(the truths while the twin drives the lines, then the mapping), each doing what the serial run does
with the same inputs: the results are the serial ones bit for bit (a test holds them so). Processes,
not threads: GSTools' summation and the variogram estimate hold the GIL. The workers import the
caller's main module, as every forkserver or spawn pool's do, so a script that runs a study of several
fields needs the ``if __name__ == "__main__":`` guard (or ``workers=1``).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..threads import cpus, share
from .kriging import MapGrid, krige_grid
from .mapping import check_map_options, map_samples, output_folder, write_products
from .model import DraughtModel
from .plot import plot_compare
from .process import process_log
from .settings import MappingSettings
from .survey import SoilTruth, SurveySettings, drive_lines, realise_truth, records_as_log, simulate_records, \
    write_survey_log

__all__ = ["Case", "CASE_TABLE", "CASES", "PAPER_CASES", "NOISE_FREE", "DRIVES", "map_rmse", "depth_error_rms",
           "FieldResult", "run_study", "summarise", "default_workers"]


@dataclass(frozen=True)
class Case:
    """A map of the study: the drive its log comes from (:data:`DRIVES`), the depth its processing uses
    (``process_log``'s ``depth_source``) and its name in a table."""

    name: str
    drive: str
    depth_source: str
    label: str


#: The drives of the survey lines: no control, the caller's controller, the LQG with preview.
DRIVES = ("uncontrolled", "controlled", "lqg")
#: Every mapped case (the module docstring's (a)-(d)).
CASE_TABLE = (
    Case("depth_ignored", "uncontrolled", "setpoint", "(a) no control, depth ignored"),
    Case("depth_corrected", "uncontrolled", "measured", "(b) no control, measured depth used"),
    Case("controlled", "controlled", "measured", "(c) control, measured depth used"),
    Case("lqg_smoothed", "lqg", "smoothed", "(d) LQG with preview, smoothed estimated depth"),
)
#: The map kriged from the true density at the samples of (c).
NOISE_FREE = "noise_free"
CASES = tuple(c.name for c in CASE_TABLE) + (NOISE_FREE,)
#: The paper's three cases and the floor: what a study runs by default.
PAPER_CASES = ("depth_ignored", "depth_corrected", "controlled", NOISE_FREE)


def map_rmse(grid: MapGrid, truth: SoilTruth, origin_utm: tuple[float, float]) -> float:
    """RMSE [Mg m^-3] of the map against the true reference-depth density over cells inside the field."""
    xx, yy = np.meshgrid(grid.x_m - origin_utm[0], grid.y_m - origin_utm[1])
    inside = (xx >= truth.x_m[0]) & (xx <= truth.x_m[-1]) & (yy >= truth.y_m[0]) & (yy <= truth.y_m[-1])
    true_rho, _, _ = truth.at(xx[inside], yy[inside])
    err = grid.value[inside] - true_rho
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if err.size else float("nan")


def depth_error_rms(samples) -> float:
    """RMS [m] of (depth the processing used - true tine depth) over the mapped samples (NaN if none)."""
    p = samples.points
    if not len(samples) or "depth_true_m" not in p:
        return float("nan")
    err = np.asarray(p["depth_used_m"], float) - np.asarray(p["depth_true_m"], float)
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if err.size else float("nan")


@dataclass(frozen=True)
class FieldResult:
    seed: int
    rmse: dict  # case -> Mg m^-3 (None where the case was not run)
    points: dict  # case -> samples mapped
    outputs: dict  # case -> {kind: path}
    warnings: list
    depth_error_m: dict = dataclasses.field(default_factory=dict)  # case -> RMS depth error [m] (no noise_free)


def _bounds(s: SurveySettings, origin) -> tuple[float, float, float, float]:
    sv = s.survey
    return (origin[0], origin[1], origin[0] + sv.field_length, origin[1] + sv.field_width)


def default_workers(fields: int) -> int:
    """Worker processes of a study of ``fields`` fields: one per CPU this process may run on, at most
    one per field (a single field runs in this process)."""
    return max(1, min(int(fields), cpus()))


class _InThisProcess:
    """The executor interface, running each job at once in this process (the serial study)."""

    def submit(self, fn, *args, **kwargs) -> Future:
        f: Future = Future()
        f.set_result(fn(*args, **kwargs))
        return f

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None


def _executor(workers: int):
    if workers <= 1:
        return _InThisProcess()
    # forkserver: workers forked from a clean server that imported this module once, so they start
    # quickly and inherit no threads (BLAS, a log writer) of the caller; spawn where there is none
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if "forkserver" in methods:
        ctx.set_forkserver_preload([__name__])
    # each worker's threads (kriging, field draws) take its share of the CPUs, not all of them
    return ProcessPoolExecutor(workers, mp_context=ctx, initializer=share, initargs=(max(1, cpus() // workers),))


def _realise_truth(s: SurveySettings, truth_seq: np.random.SeedSequence) -> SoilTruth:
    return realise_truth(s, rng=np.random.default_rng(truth_seq))


def run_study(s: SurveySettings, mapping: MappingSettings, model: DraughtModel, *, seed: int, fields: int = 1,
              controller=None, controller_json: dict | None = None, cases=PAPER_CASES, resolution_m: float | None = None,
              out_dir: str | Path | None = None, machine=None, field=None, progress=None,
              workers: int | None = None, lqg: tuple | None = None) -> list[FieldResult]:
    """Survey ``fields`` random fields in the requested cases and map each (see module docstring).

    All fields' lines are driven as one batch of the twin per drive (one uncontrolled batch for (a) and
    (b), one controlled batch for (c), one under the LQG for (d)); field ``j`` has its own soil truth,
    terrain and logger noise, the same in every case. ``controller`` is the run-time controller of (c);
    ``lqg`` the (run-time controller, controller JSON) of (d), an LQG on the tine-depth estimator
    designed for the survey's machine, field and speed (``subsoil survey`` designs it with
    :func:`subsoil.design.lqg.design_lqg`). With ``out_dir`` the first field's run logs
    and every case's map products are written under it. ``workers`` processes map the fields side by
    side (default :func:`default_workers`; 1: all in this process); the results do not depend on it.
    """
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        raise ValueError(f"unknown study case {unknown[0]!r} (cases: {', '.join(CASES)})")
    check_map_options(resolution_m=resolution_m)  # before driving the lines
    out = output_folder(out_dir) if out_dir is not None else None  # a bad --out fails now, not after the drive
    # the map is given the field's true *mean* depth gradient, as cores at two depths would give it; what
    # it cannot know is how the gradient varies over the field (zones.depth_gradient_sd)
    mapping = dataclasses.replace(mapping, processing=dataclasses.replace(
        mapping.processing, depth_gradient=s.soil.bulk_density_depth_gradient))
    from ..machine import load_machine  # noqa: PLC0415

    machine = machine or load_machine(s.survey.machine_preset)  # once: every drive and every log uses it
    from ..sim.rng import seed_of, sequence  # noqa: PLC0415

    terrain_seed = seed_of("survey terrain", seed)
    seqs = [tuple(sequence(name, seed, j) for name in ("survey truth", "survey loggers", "survey altitude"))
            for j in range(int(fields))]
    need = {c.drive for c in CASE_TABLE if c.name in _mapped(cases)}
    drives = {"uncontrolled": (None, None), "controlled": (controller, controller_json)}
    if "lqg" in need:
        from ..controllers.lqg import EstimatorLoop  # noqa: PLC0415

        if lqg is None or not isinstance(lqg[0], EstimatorLoop):
            raise ValueError("case lqg_smoothed needs lqg=(controller, JSON) of a controller on the tine-depth "
                             "estimator (an LQG)")
        drives["lqg"] = lqg
    n_workers = default_workers(fields) if workers is None else max(1, min(int(workers), int(fields)))
    n_lines = s.survey.lines
    with _executor(n_workers) as pool:
        truths = [pool.submit(_realise_truth, s, truth_seq) for truth_seq, _, _ in seqs]  # while the lines are driven
        driven = {}
        for name in DRIVES:
            if name in need:
                if progress:
                    progress(f"driving {fields} x {s.survey.lines} survey lines {name}")
                driven[name] = drive_lines(s.survey, drives[name][0], seed=terrain_seed, fields=fields,
                                           machine=machine, field=field,
                                           smoothing_lag_s=mapping.processing.depth_smoothing_lag)
        if progress:
            progress(f"mapping {fields} field{'s' if fields > 1 else ''}"
                     + (f" in {n_workers} processes" if n_workers > 1 else ""))
        jobs = [pool.submit(_survey_field, j, s, mapping, model, truths[j].result(),
                            {name: lines.rows(j * n_lines, (j + 1) * n_lines) for name, lines in driven.items()},
                            noise_seq, altitude_seq, {k: v[1] for k, v in drives.items()}, machine, out, fields,
                            cases, resolution_m, seed)
                for j, (_, noise_seq, altitude_seq) in enumerate(seqs)]
        results = []
        for j, job in enumerate(jobs):
            results.append(job.result())
            if progress and fields > 1:
                progress(f"mapped field {j + 1}/{fields}")
    return results


def _survey_field(j: int, s: SurveySettings, mapping: MappingSettings, model: DraughtModel, truth: SoilTruth,
                  rows: dict, noise_seq, altitude_seq, controller_json: dict, machine, out: Path | None, fields: int,
                  cases, resolution_m, seed: int) -> FieldResult:
    """Field ``j`` of a study: its loggers' records from its driven rows, its logs and maps
    (``controller_json``: drive -> the JSON of its controller, None without)."""
    logs = {}
    outputs: dict = {}
    for name, lines in rows.items():
        cj = controller_json.get(name)
        rec = simulate_records(s, truth, lines, rng=np.random.default_rng(noise_seq), controller_json=cj,
                               altitude_rng=np.random.default_rng(altitude_seq), machine=machine)
        if out is not None and j == 0:
            log_path = out / f"survey-{name}.sqlite"
            if log_path.exists():
                log_path.unlink()  # a re-run of the study replaces its own simulated log
            write_survey_log(log_path, rec, {"seed": seed, "field": j, "case": name})
            outputs[f"log_{name}"] = str(log_path)
        logs[name] = records_as_log(rec, f"survey-{name}")
    field_out = out / f"field-{j}" if out is not None and fields > 1 else out
    result, grids = _map_cases(s, mapping, model, truth, logs, cases, resolution_m, field_out, seed, outputs)
    if field_out is not None and grids:
        origin = tuple(next(iter(logs.values())).meta["field_origin_utm"])
        note = f"field {j}, seed {seed}" + (" - illustrative draught model" if model.illustrative else "")
        result.outputs["compare_png"] = str(plot_compare(field_out / "compare.png", truth, grids, result.rmse,
                                                         origin, reference_depth_m=truth.reference_depth_m,
                                                         note=note))
    return result


def _mapped(cases) -> set:
    """The cases whose maps are drawn: those asked for, and (c) when the noise-free map is (it is drawn
    from (c)'s samples)."""
    return set(cases) | ({"controlled"} if NOISE_FREE in cases else set())


def _map_cases(s, mapping, model, truth, logs, cases, resolution_m, out, seed, outputs) -> FieldResult:
    origin = tuple(logs[next(iter(logs))].meta["field_origin_utm"])
    bounds = _bounds(s, origin)
    rmse: dict = {c: None for c in CASES}
    points: dict = {c: None for c in CASES}
    depth_err: dict = {c.name: None for c in CASE_TABLE}
    warnings: list = []
    samples_c = None
    grids = {}
    for case in CASE_TABLE:
        if case.name not in _mapped(cases):
            continue
        samples = process_log(logs[case.drive], model, mapping.processing, reference_depth_m=truth.reference_depth_m,
                              depth_source=case.depth_source)
        grid = map_samples(samples, mapping, resolution_m=resolution_m, bounds=bounds)
        samples_c = samples if case.name == "controlled" else samples_c
        if case.name not in cases:
            continue
        rmse[case.name] = map_rmse(grid, truth, origin)
        points[case.name] = len(samples)
        depth_err[case.name] = depth_error_rms(samples)
        grids[case.name] = grid
        warnings += [f"{case.name}: {w}" for w in ([samples.warning()] if samples.warning() else [])
                     + list(grid.warnings)]
        if out is not None:
            outputs[case.name] = write_products(out / case.name, samples, grid)
    if "noise_free" in cases and samples_c is not None:
        # the true density at every cleaned sample of (c), averaged over the same windows
        true_each, _, _ = truth.at(samples_c.points["easting_m"] - origin[0], samples_c.points["northing_m"] - origin[1])
        px, py, true_at, _n = samples_c.windows(true_each)
        res = mapping.processing.resolution if resolution_m is None else resolution_m
        grid = krige_grid(px, py, true_at, res, mapping.kriging, bounds=bounds)
        rmse["noise_free"] = map_rmse(grid, truth, origin)
        points["noise_free"] = len(samples_c)
    return FieldResult(seed, rmse, points, outputs, warnings, depth_err), grids


def summarise(results: list[FieldResult]) -> dict:
    """Mean, min and max RMSE per case over fields, how often (c) < (b) < (a) held, and under
    ``depth_error_m`` the mean, min and max RMS depth error per case."""
    def spread(values) -> dict | None:
        v = np.array([x for x in values if x is not None], float)
        return None if v.size == 0 else {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max())}

    out: dict = {case: spread(r.rmse[case] for r in results) for case in CASES}
    out["depth_error_m"] = {c.name: spread(r.depth_error_m.get(c.name) for r in results) for c in CASE_TABLE}
    order = [r for r in results if None not in (r.rmse["depth_ignored"], r.rmse["depth_corrected"], r.rmse["controlled"])]
    out["ordered_fraction"] = (float(np.mean([r.rmse["controlled"] < r.rmse["depth_corrected"] < r.rmse["depth_ignored"]
                                              for r in order])) if order else None)
    return out
