import json

import pytest

from subsoil.cli import main


def test_model_json_contract(capsys, tmp_path):
    png = tmp_path / "bode.png"
    assert main(["model", "--json", "--plot", str(png)]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert {"full", "reduced", "reduced_poles", "reduced_dc_gain", "modes_hz", "modes_damping"} <= set(obj)
    assert obj["reduced"]["kind"] == "tf" and obj["reduced"]["dt"] == 0.0
    assert sorted(p[0] for p in obj["reduced_poles"]) == pytest.approx([-3.711, -1.417], rel=0.005)
    assert obj["reduced_dc_gain"] == pytest.approx(0.0375, rel=0.01)
    assert obj["modes_hz"] == pytest.approx([2.64, 2.87], rel=0.01)
    assert png.stat().st_size > 10_000


def test_model_human_output(capsys):
    assert main(["model"]) == 0
    out = capsys.readouterr().out
    assert "0.197 / (s + 3.711) (s + 1.417)" in out
    assert "2.641 Hz" in out


@pytest.mark.parametrize("argv, message", [
    (["--preset", "tractor-x"], "subsoil model: error: unknown machine preset 'tractor-x' (available: nh8160-subsoiler)"),
    (["--plot", "bode.txt"], "subsoil model: error: argument --plot: bode.txt: figure file name has '.txt'; "
                             "use one of .avif, .eps, .gif, .jpeg, .jpg, .pdf, .pgf, .png, .ps, .raw, .rgba, .svg, .svgz, .tif, .tiff, .webp"),
    (["--plot", "bode"], "subsoil model: error: argument --plot: bode: figure file name has no extension; "
                         "use one of .avif, .eps, .gif, .jpeg, .jpg, .pdf, .pgf, .png, .ps, .raw, .rgba, .svg, .svgz, .tif, .tiff, .webp"),
])
def test_bad_input(capsys, argv, message):
    assert main(["model", *argv]) == 2
    assert capsys.readouterr().err.strip() == message


def test_plot_into_a_directory_is_refused(capsys, tmp_path):
    assert main(["model", "--plot", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"subsoil model: error: argument --plot: {tmp_path}: is a directory, expected a figure file name such as "
        f"{tmp_path / 'figure.png'}")
    assert list(tmp_path.iterdir()) == []  # matplotlib would have written a .png beside it


def test_a_job_too_large_for_memory_is_one_line(capsys, monkeypatch):
    import subsoil.commands.model as model_command

    def huge(args):
        raise MemoryError("Unable to allocate 3.05 GiB")  # what numpy raises for --periods 100000

    monkeypatch.setattr(model_command, "run", huge)
    assert main(["model"]) == 2
    assert capsys.readouterr().err == ("subsoil model: error: not enough memory for a job this large; make it "
                                       "smaller (fewer runs or periods, a shorter length)\n")


def test_unknown_command_is_usage_error(capsys):
    assert main(["fly"]) == 2
    assert capsys.readouterr().err.startswith("subsoil: error: argument COMMAND: invalid choice: 'fly'")
