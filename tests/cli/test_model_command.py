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


def test_unknown_command_is_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["fly"])
    assert info.value.code == 2
