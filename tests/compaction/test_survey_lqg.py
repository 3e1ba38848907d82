"""Case (d): the survey driven by the LQG with preview through the trial's estimator path, its record
smoothed after the pass and mapped at the smoothed depth."""

import dataclasses

import numpy as np
import pytest

from compaction_helpers import small_settings
from subsoil.compaction import study
from subsoil.compaction.model import load_draught_model
from subsoil.compaction.process import process_log
from subsoil.commands.survey import lqg_for_survey
from subsoil.compaction.survey import drive_lines, realise_truth, records_as_log, simulate_records
from subsoil.errors import DataError
from subsoil.machine import load_machine
from subsoil.sim import trials

LAG_S = 0.1


@pytest.fixture(scope="module")
def lqg_drive():
    """Four 40 m lines under the LQG, every estimate the loop was given kept (through the feed)."""
    s = small_settings(length=40.0, lines=4)
    machine = load_machine(s.survey.machine_preset)
    given = []
    real = trials.EstimatorFeed

    class Feed(real):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            given.append(self)

    trials.EstimatorFeed = Feed
    try:
        controller, obj = lqg_for_survey(s, machine)
        lines = drive_lines(s.survey, controller, seed=2027, machine=machine, smoothing_lag_s=LAG_S)
    finally:
        trials.EstimatorFeed = real
    return s, lines, given[0], obj


def test_the_smoother_runs_the_loops_own_filter(lqg_drive):
    """Replayed from the loop's record, the smoother's filter gives the estimates the controller was
    given sample by sample (one filter, not a second one beside it)."""
    s, lines, feed, _ = lqg_drive
    decim = round(feed.bank.fs / s.survey.log_rate)
    online = np.array(feed.estimates[0]).T[:, ::decim]
    np.testing.assert_array_equal(lines.depth_estimated_m, online)
    assert lines.depth_smoothed_m.shape == lines.depth_true_m.shape


def test_smoothed_depth_is_closer_to_the_tine_than_the_filtered(lqg_drive):
    """On the twin, the depth smoothed with the next readings is nearer the true tine depth than the
    filter's, line by line about each line's mean (the start's offset is the filter's, not the
    smoother's to remove), and its reported sd is below the filter's."""
    s, lines, _, _ = lqg_drive
    k0 = int(2.0 * s.survey.log_rate)  # past the ground between the tine and the wheel at the start

    def spread(depth):
        e = (depth - lines.depth_true_m)[:, k0:]
        return np.sqrt(np.mean((e - e.mean(axis=1, keepdims=True)) ** 2, axis=1))

    smoothed, filtered = spread(lines.depth_smoothed_m), spread(lines.depth_estimated_m)
    assert np.all(smoothed < filtered), (smoothed, filtered)
    assert 0.0005 < np.mean(smoothed) < 0.005  # millimetres, as the filter's error sd is on the twin


def test_records_carry_the_smoothed_depth_and_the_map_uses_it(lqg_drive, mapping):
    s, lines, _, obj = lqg_drive
    truth = realise_truth(s, rng=np.random.default_rng(5))
    rec = simulate_records(s, truth, lines, rng=np.random.default_rng(6), controller_json=obj)
    np.testing.assert_array_equal(rec.cycles["depth_smoothed_m"], lines.depth_smoothed_m.ravel())
    log = records_as_log(rec, "lqg")
    samples = process_log(log, load_draught_model(), mapping.processing, depth_source="smoothed")
    p = samples.points
    # the depth used is the smoothed one less the spade checks' sinkage correction
    np.testing.assert_allclose(p["depth_used_m"], p["depth_smoothed_m"] - samples.depth_offset_m, rtol=0, atol=1e-15)
    assert samples.depth_offset_from == "depth checks" and "smoothed" in samples.depth_method
    # the same log at its measured depth: another depth, so another map input
    measured = process_log(log, load_draught_model(), mapping.processing, depth_source="measured")
    assert not np.allclose(measured.points["depth_used_m"][:50], p["depth_used_m"][:50])


def test_a_log_without_a_smoothed_depth_cannot_be_mapped_at_one(lqg_drive, mapping):
    s, lines, _, _ = lqg_drive
    plain = dataclasses.replace(lines, depth_smoothed_m=None)
    rec = simulate_records(s, realise_truth(s, rng=np.random.default_rng(5)), plain, rng=np.random.default_rng(6),
                           controller_json=None)
    with pytest.raises(DataError, match=r"^plain: log has no smoothed tine depth \(depth_smoothed_m\) to map at$"):
        process_log(records_as_log(rec, "plain"), load_draught_model(), mapping.processing, depth_source="smoothed")


def test_case_d_in_the_study_table(mapping):
    """(d) is a row of the study: its map error and depth error beside (a)-(c) and the noise-free map;
    a study asked for the paper's cases alone does not drive the LQG."""
    kw = dict(seed=9, fields=1, resolution_m=2.0, workers=1)
    s = small_settings(lines=2)
    from subsoil.controllers.factory import from_json
    from subsoil.design.for_machine import design_for_machine
    from subsoil.sim.settings import load_sim_settings

    pidf = design_for_machine("pidf", load_machine(), load_sim_settings())
    lqg = lqg_for_survey(s, load_machine())
    every = study.run_study(s, mapping, load_draught_model(), controller=from_json(pidf), controller_json=pidf,
                            cases=study.CASES, lqg=lqg, **kw)[0]
    assert every.rmse["lqg_smoothed"] > every.rmse["noise_free"] > 0
    assert 0.0005 < every.depth_error_m["lqg_smoothed"] < 0.02
    assert every.points["lqg_smoothed"] > 100
    summary = study.summarise([every])
    assert summary["lqg_smoothed"]["mean"] == every.rmse["lqg_smoothed"]
    assert summary["depth_error_m"]["lqg_smoothed"]["mean"] == every.depth_error_m["lqg_smoothed"]
    paper = study.run_study(s, mapping, load_draught_model(), controller=from_json(pidf), controller_json=pidf, **kw)[0]
    assert paper.rmse["lqg_smoothed"] is None and paper.rmse["controlled"] == every.rmse["controlled"]
    with pytest.raises(ValueError, match="unknown study case 'lqg'"):
        study.run_study(s, mapping, load_draught_model(), cases=("lqg",), **kw)
    with pytest.raises(ValueError, match=r"^case lqg_smoothed needs lqg=\(controller, JSON\)"):
        study.run_study(s, mapping, load_draught_model(), cases=("lqg_smoothed",),
                        lqg=(from_json(pidf), pidf), **kw)
