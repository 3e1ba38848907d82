"""``subsoil calibrate``: bad input is refused in one line before the (minutes long) fit starts."""

from pathlib import Path

import pytest

from subsoil.cli import main


@pytest.mark.parametrize("argv, message", [
    (["--trial", "field-z"], "unknown trial 'field-z' (available: field-a, field-b)"),
    (["--runs", "0"], "--runs must be >= 1, got 0"),
    (["--max-evaluations", "0"], "--max-evaluations must be >= 1, got 0"),
    (["--preset", "tractor-x"], "unknown machine preset 'tractor-x' (available: nh8160-subsoiler)"),
    (["--out", "{tmp}"], "{tmp}: is a directory, expected a field preset file name (.toml)"),
    (["--out", "{tmp}/no/f.toml"], "{tmp}/no/f.toml: {tmp}/no is not an existing folder"),
    (["--out", "{tmp}/f.txt"], "{tmp}/f.txt: a field preset is a .toml file"),
    (["--seed", "-2"], "argument --seed: must be between 0 and 4294967295, got -2"),
])
def test_bad_input(capsys, tmp_path, argv, message):
    assert main(["calibrate", "--runs", "1", *(a.format(tmp=tmp_path) for a in argv)]) == 2
    err = capsys.readouterr().err
    assert err == f"subsoil calibrate: error: {message.format(tmp=tmp_path)}\n"  # one line, no progress first
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs a read-only /proc (Linux)")
def test_unwritable_out_is_refused_before_the_fit(capsys):
    # /proc refuses new files even to root: the fit would have run for minutes and then been lost
    assert main(["calibrate", "--runs", "1", "--out", "/proc/subsoil-field.toml"]) == 2
    assert capsys.readouterr().err == "subsoil calibrate: error: /proc/subsoil-field.toml: No such file or directory\n"
