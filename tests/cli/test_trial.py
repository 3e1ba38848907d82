import json

import pytest

from subsoil.cli import main


@pytest.mark.parametrize("args, message", [
    (["--field", "moon"], "unknown field preset 'moon'"),
    (["--speed", "-0.5"], "--speed must be > 0 m/s, got -0.5"),
    (["--runs", "0"], "--runs must be >= 1, got 0"),
    (["--length", "nan"], "--length must be > 0 m, got nan"),
    (["--length", "2", "--runs", "1"], "pass too short: 4.0 s of driving, the first 5 s are not scored"),
    (["--controller", "fuzzy"], "--controller: 'fuzzy' is neither none, p, lead, pid, pidf nor a controller JSON file"),
    (["--controller", "none", "--plant", "hitch.json"],
     "--plant is the model a --controller p|lead|pid|pidf is designed on; it has no use with --controller none"),
    (["--seed", "-1"], "argument --seed: must be between 0 and 4294967295, got -1"),
    (["--plot", "pass.txt"], "argument --plot: pass.txt: figure file name has '.txt'; use one of .avif, .eps, .gif, .jpeg, .jpg, .pdf, .pgf, .png, .ps, .raw, .rgba, .svg, .svgz, .tif, .tiff, .webp"),
])
def test_bad_trial_arguments(capsys, args, message):
    assert main(["trial", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("subsoil trial: error: ") and message in err


def test_trial_json_contract(capsys, tmp_path):
    png = tmp_path / "pass.png"
    assert main(["trial", "--field", "field-b", "--speed", "1.5", "--length", "15", "--runs", "2", "--seed", "3",
                 "--controller", "p", "--json", "--plot", str(png)]) == 0
    obj = json.loads(capsys.readouterr().out)
    for key in ("range_m", "robust_range_m", "std_m", "range_low_m", "range_high_m"):
        for basis in ("true", "measured"):
            s = obj[key][basis]
            assert s["p10"] <= s["median"] <= s["p90"]
    assert obj["seed"] == 3 and obj["runs"] == 2
    assert png.stat().st_size > 20_000


def test_identified_model_feeds_a_trial(capsys, tmp_path):
    model = tmp_path / "hitch.json"
    assert main(["identify", "--simulate", "--periods", "4", "--seed", "1", "--out", str(model)]) == 0
    capsys.readouterr()
    assert main(["trial", "--field", "field-b", "--speed", "1.5", "--length", "15", "--runs", "1", "--seed", "2",
                 "--controller", "pidf", "--plant", str(model), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["controller"] == "pidf (on hitch.json)"
    assert obj["range_m"]["true"]["median"] < 0.2


def test_missing_plant_file(capsys, tmp_path):
    assert main(["trial", "--controller", "p", "--plant", str(tmp_path / "nope.json")]) == 2
    assert "no such model file" in capsys.readouterr().err


def test_trial_bound_sets_the_controller_against_the_curve(capsys):
    assert main(["trial", "--field", "field-b", "--speed", "1.6667", "--length", "30", "--runs", "1",
                 "--controller", "pidf", "--seed", "3", "--bound", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    b = obj["bound"]
    assert b["sensors"] == ["wheel", "hitch", "imu"]  # the estimation preset's inputs
    assert b["ratio"] == pytest.approx(b["depth_sd_m"] / b["curve_sd_m"], rel=1e-12)
    # the PIDF on the wheel spends valve for more depth variation than the LQG would, and the ceiling
    # of preview lies below the curve
    assert b["ratio"] > 1 and b["ceiling_sd_m"] < b["curve_sd_m"] and b["ceiling_ratio"] > b["ratio"]
    assert b["where"] in ("on", "beyond its most active end", "below its least active end")


def test_trial_bound_without_valve_activity_is_one_line_exit_2(capsys):
    assert main(["trial", "--field", "field-b", "--speed", "1.6667", "--length", "30", "--runs", "1",
                 "--controller", "none", "--seed", "3", "--bound"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == "subsoil trial: error: --bound sets a controller's valve activity against the curve; " \
                  "with --controller none the hitch did not move"
