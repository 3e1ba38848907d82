import json

import pytest

from subsoil.cli import main


def test_design_json_out_and_plot(capsys, tmp_path):
    out, png = tmp_path / "pidf.json", tmp_path / "pidf.png"
    assert main(["design", "--controller", "pidf", "--json", "--out", str(out), "--plot", str(png)]) == 0
    captured = capsys.readouterr()
    printed = json.loads(captured.out)
    saved = json.loads(out.read_text())
    assert printed == saved
    assert saved["type"] == "pidf" and saved["fs"] == 30.0
    assert saved["predicted"]["steady_state_error"] == pytest.approx(0.0, abs=1e-9)
    assert png.stat().st_size > 20_000
    assert "designing pidf controller" in captured.err


def test_design_table(capsys):
    assert main(["design", "--controller", "p"]) == 0
    out = capsys.readouterr().out
    assert "C(s) = 106.8 / 1  V/m" in out
    assert "static error 20.0 %" in out


def test_design_from_plant_file_and_options(capsys, tmp_path):
    plant = tmp_path / "plant.json"
    plant.write_text(json.dumps({"kind": "tf", "num": [2.0], "den": [1.0, 2.5, 1.0], "dt": 0}))
    assert main(["design", "--plant", str(plant), "--controller", "lead", "--settling-time", "1.0",
                 "--overshoot", "5", "--fs", "50", "--method", "zoh", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["fs"] == 50.0 and obj["method"] == "zoh"
    assert obj["discrete"]["dt"] == pytest.approx(0.02)
    assert obj["design_point"][0] == pytest.approx(-4.0)
    assert obj["predicted"]["overshoot_pct"] <= 5.0 + 2.0


def test_unreachable_specs_exit_2(capsys, tmp_path):
    plant = tmp_path / "slow.json"
    plant.write_text(json.dumps({"kind": "tf", "num": [1e4], "den": [1.0, 36.0, 428.0, 1680.0], "dt": 0}))
    assert main(["design", "--plant", str(plant), "--controller", "lead", "--settling-time", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("subsoil design: error: specs not reachable with lead: ")


def test_p_takes_its_damping_from_an_overshoot_and_refuses_a_settling_time(capsys):
    assert main(["design", "--controller", "p", "--overshoot", "5", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["specs"]["zeta"] == pytest.approx(0.690107, rel=1e-5)  # -ln(0.05)/sqrt(pi^2 + ln(0.05)^2)
    assert obj["predicted"]["overshoot_pct"] < 10.0  # the default zeta 0.5 gives 16 %
    assert main(["design", "--controller", "p", "--settling-time", "0.78"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "subsoil design: error: specs not reachable with p: a P controller has one degree of freedom (its gain), "
        "set by --zeta or --overshoot; the settling time follows from it (use lead, pid or pidf to set it)")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--plant", "missing.json"], "subsoil design: error: missing.json: no such model file"),
        (["--settling-time", "-1"], "subsoil design: error: --settling-time must be > 0 s, got -1"),
        (["--overshoot", "0"], "subsoil design: error: overshoot must be between 0 and 100 %, got 0"),
        (["--zeta", "1.5"], "subsoil design: error: zeta must be between 0 and 1 (an underdamped design point), got 1.5"),
        (["--plot", "locus"], "subsoil design: error: argument --plot: locus: figure file name has no extension; "
                              "use one of .avif, .eps, .gif, .jpeg, .jpg, .pdf, .pgf, .png, .ps, .raw, .rgba, .svg, .svgz, .tif, .tiff, .webp"),
    ],
)
def test_bad_input_one_line(capsys, argv, message):
    assert main(["design", "--controller", "pid", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == message


def test_out_never_overwrites_the_plant(capsys, tmp_path):
    plant = tmp_path / "hitch.json"
    plant.write_text(json.dumps({"kind": "tf", "num": [0.197], "den": [1.0, 5.128, 5.259], "dt": 0}))
    before = plant.read_bytes()
    assert main(["design", "--controller", "p", "--plant", str(plant), "--out", str(plant)]) == 2
    assert capsys.readouterr().err == (f"subsoil design: error: {plant}: --out would overwrite the --plant input; "
                                       "choose another file name\n")
    assert plant.read_bytes() == before
    png = tmp_path / "p.png"
    assert main(["design", "--controller", "p", "--out", str(png), "--plot", str(png)]) == 2
    assert capsys.readouterr().err == f"subsoil design: error: {png}: given as both --out and --plot\n"


def test_unstable_plant_file(capsys, tmp_path):
    plant = tmp_path / "unstable.json"
    plant.write_text(json.dumps({"kind": "tf", "num": [1.0], "den": [1.0, -1.0, 2.0], "dt": 0}))
    assert main(["design", "--plant", str(plant), "--controller", "p"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "subsoil design: error: plant must be stable (every pole in the left half plane)")


def test_runtime_options_reach_the_controller(capsys, tmp_path):
    from subsoil.controllers.factory import load_controller

    out = tmp_path / "c.json"
    assert main(["design", "--controller", "pidf", "--derivative-on", "measurement",
                 "--anti-windup", "back_calculation", "--out", str(out)]) == 0
    c = load_controller(out)
    assert c.derivative_on == "measurement" and c.anti_windup == "back_calculation"


def test_missing_design_preset(capsys):
    assert main(["design", "--controller", "p", "--design-preset", "nope.toml"]) == 2
    assert capsys.readouterr().err.strip() == "subsoil design: error: nope.toml: no such design preset file"
