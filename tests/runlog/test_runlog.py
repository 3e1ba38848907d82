"""Run log: round trip, durability (WAL, commit interval, SIGKILL), refusal of foreign files."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from subsoil.errors import DataError
from subsoil.runlog import CYCLE_COLUMNS, MAX_COMMIT_INTERVAL_S, SCHEMA_VERSION, RunLogReader, RunLogWriter

CTRL = {"type": "pid", "fs": 30.0, "limits": {"v_min": 0, "v_max": 10}}


def _row(k: int) -> dict:
    return dict(t_s=k / 30.0, mode="auto", setpoint_depth_m=0.15, depth_measured_m=0.15 + 1e-3 * math.sin(k),
                depth_true_m=0.149 + k * 1e-6, lvdt_v=4.0 + 0.01 * k, ultrasonic_m=0.45, command_v=5.0 + 0.1 * k,
                hitch_status_pct=50.0, draught_n=2500.0 + k, moisture_pct=15.0, speed_m_s=0.5, saturated=0,
                fault=None, frame_pitch_rad=1e-3 * math.cos(k), frame_heave_m=-2e-3 * k, command_saturated=k % 2,
                term_p_v=0.01 * k, term_i_v=-0.02 * math.sin(k), term_d_v=1e-3 * k * k, term_ff_v=-0.3 * math.cos(k))


def test_round_trip_preserves_every_value(tmp_path):
    path = tmp_path / "run.sqlite"
    rows = [_row(k) for k in range(50)]
    rows[7]["depth_true_m"] = float("nan")  # a real tractor has no truth: NaN -> NULL -> NaN
    rows[9].update(mode="fault", fault="lvdt: not a number")
    with RunLogWriter(path, meta={"machine_preset": "nh8160-subsoiler", "controller": CTRL, "operator": "jan"},
                      commit_interval_s=0.2) as log:
        for r in rows:
            log.cycle(**r)
        log.nmea(0.1, "$GPGGA,120000.00,5052.0000,N,00441.0000,E,4,12,0.8,60.0,M,47.0,M,,*4F\r\n")
        fid = log.fault(0.3, "nan", "lvdt reading is NaN")
        log.fault_cleared(fid, 0.9)
        log.event(0.0, "start", {"backend": "sim"})
    with RunLogReader(path) as r:
        assert r.meta["schema_version"] == SCHEMA_VERSION
        assert r.meta["controller"] == CTRL
        assert r.meta["machine_preset"] == "nh8160-subsoiler"
        assert r.meta["metadata"] == {"operator": "jan"}
        assert len(r) == 50
        c = r.cycles()
        assert list(c) == list(CYCLE_COLUMNS)
        for key in CYCLE_COLUMNS:
            want = [row[key] for row in rows]
            if key in ("mode", "fault"):
                assert list(c[key]) == want
            else:  # bit-identical: replay relies on it
                np.testing.assert_array_equal(c[key], np.array(want, float), err_msg=key)
        assert r.nmea()[0][1].endswith("*4F")  # stored stripped of the line end
        assert r.faults() == [{"id": 1, "t_s": 0.3, "kind": "nan", "reason": "lvdt reading is NaN",
                               "cleared_t_s": 0.9}]
        assert json.loads(r.events()[0]["detail"]) == {"backend": "sim"}


def test_file_is_wal_and_versioned(tmp_path):
    path = tmp_path / "run.sqlite"
    with RunLogWriter(path, commit_interval_s=0.2) as log:
        log.cycle(t_s=0.0, mode="manual")
        db = sqlite3.connect(path)
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        db.close()


def test_a_version_1_log_reads_the_imu_columns_as_null(tmp_path, as_version_1_log):
    path = tmp_path / "v1.sqlite"
    with RunLogWriter(path, commit_interval_s=0.2) as log:
        log.cycle(**_row(0))
    as_version_1_log(path)
    with RunLogReader(path) as r:
        c = r.cycles(["t_s", "frame_pitch_rad", "fault", "frame_heave_m"])
    assert c["t_s"].tolist() == [0.0] and np.isnan(c["frame_pitch_rad"]).all() and np.isnan(c["frame_heave_m"]).all()


def test_a_finished_log_is_one_file_and_reading_it_leaves_none_beside_it(tmp_path):
    path = tmp_path / "run.sqlite"
    with RunLogWriter(path, commit_interval_s=0.2) as log:
        log.cycle(t_s=0.0, mode="manual")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.sqlite"]
    with RunLogReader(path) as r:
        assert r.cycles()["t_s"].tolist() == [0.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.sqlite"]
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    db.close()


def test_a_reader_open_at_the_end_leaves_the_log_in_wal_and_complete(tmp_path):
    path = tmp_path / "run.sqlite"
    log = RunLogWriter(path, commit_interval_s=0.2)
    log.cycle(t_s=0.0, mode="manual")
    log.flush()
    with RunLogReader(path) as r:
        r.cycles()  # holds a read snapshot open while the writer finishes
        log.close()  # must not raise: the rows are committed
        db = sqlite3.connect(path)
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"  # it could not leave WAL mode
        db.close()
    with RunLogReader(path) as r:
        assert r.cycles()["t_s"].tolist() == [0.0]


def test_rows_are_committed_within_the_interval_while_running(tmp_path):
    path = tmp_path / "run.sqlite"
    interval = 0.2
    with RunLogWriter(path, commit_interval_s=interval) as log:
        log.cycle(t_s=0.0, mode="auto", command_v=5.0)
        with RunLogReader(path) as r:
            assert len(r) == 0  # batched, not yet committed
        time.sleep(2.5 * interval)  # at least two commit ticks have passed
        with RunLogReader(path) as r:  # another connection sees only committed data
            assert len(r) == 1


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "killed.sqlite"
    # The child logs a cycle every 10 ms stamped with the wall clock, on the shipped preset's commit
    # interval; it is killed without any chance to flush.
    child = textwrap.dedent(f"""
        import sys, time
        from subsoil.runlog import RunLogWriter
        log = RunLogWriter({str(path)!r})
        k = 0
        while True:
            log.cycle(t_s=time.time(), mode="auto", command_v=float(k))
            k += 1
            if k == 1:
                print("started", flush=True)
            time.sleep(0.01)
    """)
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "started"
        time.sleep(2.3)
        t_kill = time.time()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    with RunLogReader(path) as r:
        c = r.cycles(["t_s", "command_v"])
    assert c["t_s"].size > 100
    assert t_kill - c["t_s"][-1] <= MAX_COMMIT_INTERVAL_S, f"lost {t_kill - c['t_s'][-1]:.3f} s"
    # what survived is a gap-free prefix of what was written
    np.testing.assert_array_equal(c["command_v"], np.arange(c["t_s"].size, dtype=float))


def test_existing_file_is_never_overwritten(tmp_path):
    path = tmp_path / "survey.sqlite"
    path.write_bytes(b"precious")
    with pytest.raises(DataError, match="already exists"):
        RunLogWriter(path, commit_interval_s=0.2)
    assert path.read_bytes() == b"precious"


@pytest.mark.parametrize("fields, message", [
    ({"t_s": 0.0, "mode": "auto", "depth_m": 0.1}, "run log cycle: unknown column 'depth_m'"),
    ({"t_s": 0.0, "mode": "cruise"}, "run log cycle: mode must be one of auto, manual, fault, safe, got 'cruise'"),
    ({"mode": "auto"}, "run log cycle: 't_s' and 'mode' are required"),
])
def test_bad_cycle_rows_are_refused(tmp_path, fields, message):
    with RunLogWriter(tmp_path / "r.sqlite", commit_interval_s=0.2) as log:
        with pytest.raises(DataError) as info:
            log.cycle(**fields)
        assert str(info.value) == message


def test_commit_interval_above_one_second_is_refused(tmp_path):
    with pytest.raises(DataError, match=r"commit interval must be in \(0, 1\] s, got 2"):
        RunLogWriter(tmp_path / "r.sqlite", commit_interval_s=2.0)


def test_foreign_files_give_one_line_data_errors(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(os.urandom(4096))
    with pytest.raises(DataError, match=r"junk.sqlite: not a subsoil run log \(file is not a database\)"):
        RunLogReader(junk)
    other = tmp_path / "other.sqlite"
    db = sqlite3.connect(other)
    db.execute("CREATE TABLE t (x)")
    db.commit()
    db.close()
    with pytest.raises(DataError, match=r"other.sqlite: not a subsoil run log \(no subsoil tables\)"):
        RunLogReader(other)
    with pytest.raises(DataError, match="missing.sqlite: no such run log"):
        RunLogReader(tmp_path / "missing.sqlite")


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "future.sqlite"
    with RunLogWriter(path, commit_interval_s=0.2):
        pass
    db = sqlite3.connect(path)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.commit()
    db.close()
    with pytest.raises(DataError, match=f"schema {SCHEMA_VERSION + 1} is newer than this subsoil reads"):
        RunLogReader(path)
