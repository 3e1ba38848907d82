"""A study's fields mapped in worker processes give the serial study's results bit for bit, every
case of the table included (the LQG's smoothed depth of case (d) too)."""

import dataclasses
import filecmp

import pytest

from compaction_helpers import small_settings
from subsoil.commands.survey import lqg_for_survey
from subsoil.compaction import study
from subsoil.compaction.model import load_draught_model
from subsoil.controllers.factory import from_json
from subsoil.design.for_machine import design_for_machine
from subsoil.errors import DataError
from subsoil.machine import load_machine
from subsoil.sim.settings import load_sim_settings


@pytest.fixture(scope="module")
def pidf_json():
    return design_for_machine("pidf", load_machine(), load_sim_settings())


def test_fields_in_processes_equal_the_serial_study(mapping, pidf_json, tmp_path):
    kw = dict(seed=31, fields=2, controller_json=pidf_json, resolution_m=2.0, cases=study.CASES,
              lqg=lqg_for_survey(small_settings(lines=2), load_machine()))
    runs = {}
    for workers in (1, 2):
        runs[workers] = study.run_study(small_settings(lines=2), mapping, load_draught_model(),
                                        controller=from_json(pidf_json), out_dir=tmp_path / f"w{workers}",
                                        workers=workers, **kw)
    serial, parallel = runs[1], runs[2]
    assert len(serial) == len(parallel) == 2
    assert len({r.rmse["controlled"] for r in serial}) == 2  # two different fields
    assert all(r.rmse["lqg_smoothed"] is not None for r in serial)
    for a, b in zip(serial, parallel):
        assert a.rmse == b.rmse and a.points == b.points and a.depth_error_m == b.depth_error_m
        assert a.warnings == b.warnings and a.seed == b.seed
        assert {k: v.replace("/w1/", "/") for k, v in _flat(a.outputs).items()} == \
            {k: v.replace("/w2/", "/") for k, v in _flat(b.outputs).items()}
    for j in range(2):
        for case in ("depth_ignored", "depth_corrected", "controlled", "lqg_smoothed"):
            for name in ("samples.csv", "bulk_density.tif"):
                one, two = (tmp_path / f"w{w}" / f"field-{j}" / case / name for w in (1, 2))
                assert one.exists() and filecmp.cmp(one, two, shallow=False), (j, case, name)


def _flat(outputs: dict) -> dict:
    flat = {}
    for k, v in outputs.items():
        if isinstance(v, dict):
            flat.update({f"{k}.{kk}": str(vv) for kk, vv in v.items()})
        else:
            flat[k] = str(v)
    return flat


def test_an_error_in_a_worker_is_the_serial_error(mapping, pidf_json):
    # a map that cannot be made fails the same way whether its field was mapped here or in a worker
    too_far = dataclasses.replace(mapping, kriging=dataclasses.replace(mapping.kriging, max_extrapolation=1e-6))
    messages = []
    for workers in (1, 2):
        with pytest.raises(DataError) as err:
            study.run_study(small_settings(lines=2), too_far, load_draught_model(), seed=3, fields=2,
                            controller=from_json(pidf_json), controller_json=pidf_json, resolution_m=2.0,
                            workers=workers)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and messages[0].startswith("nothing to map")


def test_a_studys_workers_each_take_their_share_of_the_cpus():
    from subsoil import threads
    from subsoil.compaction.study import _executor

    workers = 2
    with _executor(workers) as pool:
        seen = {pool.submit(threads.cpus).result() for _ in range(4)}
    assert seen == {max(1, threads.cpus() // workers)}
