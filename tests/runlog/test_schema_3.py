"""Schema 3 adds the command's own saturation and the PID terms; a log of schema 2 (without them) still
reads, maps and exports, with those columns empty."""

from __future__ import annotations

import csv
import json
import shutil
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "compaction"))
from compaction_helpers import small_survey_log  # noqa: E402

from subsoil.cli import main  # noqa: E402
from subsoil.runlog import CYCLE_COLUMNS, SCHEMA_VERSION, RunLogReader  # noqa: E402
from subsoil.runlog.schema import TERM_COLUMNS  # noqa: E402

ADDED_IN_3 = ("command_saturated", "term_p_v", "term_i_v", "term_d_v", "term_ff_v")


def as_version_2_log(path) -> None:
    """What a schema-2 writer made: no command saturation or term columns, user_version 2."""
    db = sqlite3.connect(path)
    for col in ADDED_IN_3:
        db.execute(f"ALTER TABLE cycles DROP COLUMN {col}")
    db.execute("PRAGMA user_version = 2")
    db.commit()
    db.close()


def test_the_hitch_flag_and_the_command_saturation_are_two_columns():
    assert SCHEMA_VERSION == 3
    assert {"saturated", *ADDED_IN_3} <= set(CYCLE_COLUMNS)
    assert tuple(TERM_COLUMNS.values()) == ADDED_IN_3[1:]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("v2")
    new, old = d / "v3.sqlite", d / "v2.sqlite"
    small_survey_log(new)
    shutil.copyfile(new, old)
    as_version_2_log(old)
    return new, old


def test_a_version_2_log_reads_the_new_columns_as_null(logs):
    new, old = logs
    with RunLogReader(old) as r_old, RunLogReader(new) as r_new:
        c_old, c_new = r_old.cycles(), r_new.cycles()
    for col in ADDED_IN_3:
        assert np.all(np.isnan(c_old[col])), col
    for col in set(CYCLE_COLUMNS) - set(ADDED_IN_3) - {"mode", "fault"}:
        np.testing.assert_array_equal(c_old[col], c_new[col], err_msg=col)


def test_a_version_2_log_maps_as_before_and_exports_with_empty_cells(capsys, logs, tmp_path):
    new, old = logs
    outs = {}
    for name, log in (("v3", new), ("v2", old)):
        assert main(["map", str(log), "--out", str(tmp_path / name), "--resolution", "2", "--json"]) == 0
        outs[name] = json.loads(capsys.readouterr().out)
    assert outs["v2"]["points"] == outs["v3"]["points"] and outs["v2"]["grid"] == outs["v3"]["grid"]
    out = tmp_path / "v2.csv"
    assert main(["log", "export", str(old), "--format", "csv", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["columns"] == list(CYCLE_COLUMNS)
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == summary["rows"] > 0
    assert all(row[col] == "" for row in rows for col in ADDED_IN_3)
