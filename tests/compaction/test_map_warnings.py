"""What a map says about its depth calibration: the warnings' closed forms and when they stay silent."""

import dataclasses

import numpy as np
import pytest

from subsoil.commands.map import _offset_text
from subsoil.compaction.mapping import MapResult, map_samples
from subsoil.compaction.model import load_draught_model
from subsoil.compaction.process import process_log
from subsoil.compaction.settings import load_mapping_settings
from subsoil.compaction.survey import realise_truth, records_as_log, simulate_records

from compaction_helpers import small_settings, synthetic_lines


@pytest.fixture(scope="module")
def mapped():
    s = small_settings()
    truth = realise_truth(s, rng=np.random.default_rng(1))
    rec = simulate_records(s, truth, synthetic_lines(s.survey), rng=np.random.default_rng(2), controller_json=None)
    settings = load_mapping_settings()
    samples = process_log(records_as_log(rec), load_draught_model(), settings.processing)
    return samples, map_samples(samples, settings, resolution_m=2.0)


def _result(samples, grid, krige_sd, **changes):
    grid = dataclasses.replace(grid, variance=np.where(np.isfinite(grid.variance), krige_sd**2, np.nan))
    samples = dataclasses.replace(samples, counts={**samples.counts, "depth_checks": 5}, **changes)
    return MapResult(samples, grid, {})


def test_the_calibration_warning_names_the_checks_that_bring_it_level(mapped):
    # the correction's SD on the map is |slope| x se = 8 x 2.5 mm = 0.02, twice the kriging SD of 0.01:
    # its standard error falls as 1/sqrt(n), so 5 checks x 2^2 = 20 checks bring it level
    res = _result(*mapped, 0.01, density_per_depth=-8.0, depth_offset_se_m=0.0025)
    assert res.samples.depth_calibration_sd == pytest.approx(0.02)
    assert res.warnings() == ["the sinkage correction from 5 depth checks is known to +-2.5 mm, i.e. +-0.020 Mg m^-3 "
                              "on the whole map, more than the map's median kriging SD (0.010): about 20 checks "
                              "would bring it level"]
    assert _result(*mapped, 0.01, density_per_depth=-8.0, depth_offset_se_m=0.001).warnings() == []  # 0.008 < 0.01


def test_an_imu_alignment_without_depth_checks_is_warned_about(mapped):
    quiet = {"depth_offset_se_m": float("nan"), "imu_aligned": True}
    warned = _result(*mapped, 0.01, depth_offset_from="preset", **quiet).warnings()
    assert len(warned) == 1 and warned[0].startswith("the depth was moved to the tine with the frame IMU, but the "
                                                     "log has no depth checks")
    for source in ("depth checks", "given"):
        assert _result(*mapped, 0.01, depth_offset_from=source, **quiet).warnings() == []
    assert _result(*mapped, 0.01, depth_offset_from="preset", depth_offset_se_m=float("nan"),
                   imu_aligned=False).warnings() == []


@pytest.mark.parametrize("checks, source, text", [
    (1, "depth checks", " mm (1 depth check: its uncertainty is unknown; take at least 2)"),
    (0, "given", " mm (given)"),
    (0, "preset", " mm (mapping preset; no depth checks)"),
])
def test_the_text_says_where_the_correction_came_from(checks, source, text):
    summary = {"counts": {"depth_checks": checks}, "depth_calibration_sd": None, "depth_offset_from": source}
    assert _offset_text(summary) == text
