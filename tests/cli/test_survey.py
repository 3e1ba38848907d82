"""``subsoil survey``: a small --compare run end to end, and bad input as one-line errors."""

import json
import re
from importlib import resources

import pytest

from subsoil.cli import main
from subsoil.runlog import RunLogReader


def _small_preset(tmp_path, length=20.0, lines=2, width=12.0):
    text = (resources.files("subsoil") / "presets" / "compaction" / "survey.toml").read_text()
    text = re.sub(r"field_length = \{ value = [0-9.]+", f"field_length = {{ value = {length}", text)
    text = re.sub(r"field_width = \{ value = [0-9.]+", f"field_width = {{ value = {width}", text)
    text = re.sub(r"\nlines = \{ value = [0-9]+", f"\nlines = {{ value = {lines}", text)
    p = tmp_path / "small.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    d = tmp_path_factory.mktemp("survey")
    preset = _small_preset(d)
    out = d / "out"
    import io
    import contextlib

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["survey", "--survey-preset", str(preset), "--compare", "--out", str(out), "--resolution", "2",
                   "--seed", "3", "--json"])
    return rc, json.loads(buf.getvalue()), out


def test_compare_json(compared):
    rc, obj, out = compared
    assert rc == 0
    assert set(obj["rmse"]) >= {"depth_ignored", "depth_corrected", "controlled"}
    assert all(isinstance(obj["rmse"][k], float) and obj["rmse"][k] > 0 for k in ("depth_ignored", "depth_corrected",
                                                                                 "controlled", "lqg_smoothed",
                                                                                 "noise_free"))
    # one tiny field proves nothing about the ordering (tests/compaction/test_study.py does, over 10);
    # here the numbers must be map errors of the right size: below the field's own spread plus zones
    assert all(obj["rmse"][k] < 0.5 for k in obj["rmse"])
    assert len(obj["rmse_per_field"]) == 1
    # the depth the maps used against the true tine depth: ignoring a depth that wanders by centimetres
    # is far worse than the wheel's millimetres; the wheel's error is millimetres, not zero, not metres
    dep = obj["depth_error_rms_m"]
    assert obj["units"]["depth_error_rms_m"] == "m"
    assert dep["depth_ignored"] > 3 * dep["depth_corrected"]
    assert all(0.001 < dep[k] < 0.02 for k in ("depth_corrected", "controlled", "lqg_smoothed"))
    assert obj["depth_error_rms_per_field_m"][0] == dep
    assert obj["controller"] == "pidf" and obj["illustrative"] is True
    assert obj["points"]["controlled"] > 200
    with open(obj["outputs"]["compare_png"], "rb") as fh:
        assert fh.read(4) == b"\x89PNG"
    for case in ("depth_ignored", "depth_corrected", "controlled", "lqg_smoothed"):
        for kind in ("gpkg", "geotiff", "png", "csv"):
            assert (out / case).exists() and obj["outputs"][case][kind].startswith(str(out))


def test_survey_log_is_a_run_log(compared):
    _rc, obj, _out = compared
    with RunLogReader(obj["outputs"]["log_controlled"]) as log:
        assert log.meta["metadata"]["kind"] == "compaction-survey"
        assert log.meta["controller"]["type"] == "pidf"
        cyc = log.cycles()
        nmea = log.nmea()
        kinds = {e["kind"] for e in log.events()}
    assert len(cyc["t_s"]) == len(nmea) // 2  # one GGA and one RMC per 10 Hz record
    assert nmea[0][1].startswith("$GNGGA") and nmea[1][1].startswith("$GNRMC")
    assert {"line", "depth_check"} <= kinds
    assert set(cyc["mode"]) == {"auto"}


def test_compare_has_case_d_beside_the_others(compared):
    """(d): the lines driven under the LQG (its own run log) and mapped at the smoothed depth, a row of
    the table between (c) and the noise-free map."""
    from subsoil.commands.survey import _text

    _rc, obj, _out = compared
    with RunLogReader(obj["outputs"]["log_lqg"]) as log:
        assert log.meta["controller"]["type"] == "lqg"
        assert set(log.cycles(["mode"])["mode"]) == {"auto"}
    rows = [line.split()[0] for line in _text(obj).splitlines()[3:8]]
    assert rows == ["depth_ignored", "depth_corrected", "controlled", "lqg_smoothed", "noise_free"]
    row = next(line for line in _text(obj).splitlines() if line.startswith("lqg_smoothed"))
    rmse, points, depth_mm = row.split()[1:]
    assert float(rmse) == pytest.approx(obj["rmse"]["lqg_smoothed"], abs=5e-5)
    assert int(points) == obj["points"]["lqg_smoothed"]
    assert float(depth_mm) == pytest.approx(1000 * obj["depth_error_rms_m"]["lqg_smoothed"], abs=0.05)


@pytest.mark.parametrize("argv, message", [
    (["--lines", "0"], "subsoil survey: error: --lines must be >= 1, got 0"),
    (["--lines", "20", "--spacing", "6"], "subsoil survey: error: 20 lines at 6 m spacing (114 m) do not fit the "
                                          "60 m wide field"),
    (["--spacing", "-1"], "subsoil survey: error: --spacing must be > 0 m, got -1"),
    (["--compare", "--controller", "none"], "subsoil survey: error: --compare needs a controller for case (c): "
                                            "give --controller TYPE|FILE or leave it out"),
    (["--controller", "/nonexistent/c.json"], "subsoil survey: error: /nonexistent/c.json: no such controller file"),
    (["--survey-preset", "/nonexistent/s.toml"], "subsoil survey: error: /nonexistent/s.toml: no such compaction preset file"),
    (["--resolution", "0"], "subsoil survey: error: --resolution must be > 0 m, got 0"),  # before driving
    (["--seed", "4294967296"], "subsoil survey: error: argument --seed: must be between 0 and 4294967295, got 4294967296"),
])
def test_bad_input(capsys, tmp_path, argv, message):
    assert main(["survey", "--out", str(tmp_path / "o")] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == message


def test_bad_controller_json(capsys, tmp_path):
    p = tmp_path / "c.json"
    p.write_text("{not json")
    assert main(["survey", "--controller", str(p), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith(f"subsoil survey: error: {p}: not valid JSON")


def test_out_that_is_a_file_is_refused_before_driving(capsys, tmp_path):
    f = tmp_path / "survey-out"
    f.write_text("mine")
    assert main(["survey", "--lines", "1", "--out", str(f)]) == 2
    cap = capsys.readouterr()
    assert cap.err == f"subsoil survey: error: {f}: is a file, expected a folder for the map products\n"  # no "driving"
    assert f.read_text() == "mine"


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("[zones]", "[zone]"), "unknown section '[zone]' (did you mean 'zones'?)"),  # was ignored
    (lambda t: t.split("[zones]")[0], "missing section '[zones]'"),
])
def test_bad_survey_preset_sections(capsys, tmp_path, edit, message):
    from importlib import resources

    p = tmp_path / "s.toml"
    p.write_text(edit((resources.files("subsoil") / "presets" / "compaction" / "survey.toml").read_text()))
    assert main(["survey", "--survey-preset", str(p), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == f"subsoil survey: error: {p}: {message}"


def test_a_design_type_is_accepted_as_trial_and_run_accept_it():
    from subsoil.commands.survey import _controller

    ctrl, obj = _controller("lead", False, "nh8160-subsoiler")
    assert obj["type"] == "lead" and ctrl is not None
    _, default = _controller(None, True, "nh8160-subsoiler")
    assert default["type"] == "pidf"
