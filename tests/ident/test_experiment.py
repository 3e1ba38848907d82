"""Twin experiment (hold, offsets, limits) and measurement files (CSV/.mat, checks)."""

import dataclasses
import re

import control
import numpy as np
import pytest

from subsoil.errors import ConfigError, DataError, SpecError
from subsoil.ident import identify_data
from subsoil.ident.experiment import (load_settings, prepare, read_measurement, run_twin, twin_plant,
                                      write_measurement)


@pytest.fixture(scope="module")
def twin(machine, small):
    return run_twin(machine, small(n=512, kind="odd", plant="combined", periods=4), seed=3)


def test_twin_offsets_and_periodicity(twin, machine, settings):
    n = twin.n_samples
    assert twin.periods == 4 and twin.discard == 1 and twin.u.size == 5 * n
    np.testing.assert_allclose(twin.u_true.reshape(-1, n).mean(axis=1), machine.hitch.v_nominal, atol=1e-12)
    steady = twin.y_true[n:].reshape(-1, n)
    # zero-mean excitation -> the steady tool height oscillates about the operating height
    np.testing.assert_allclose(steady.mean(axis=1), settings.experiment.operating_tool_height, atol=1e-9)
    np.testing.assert_allclose(steady[0], steady[-1], atol=1e-9)  # periodic after the transient period
    # the noise is what the preset says (errors in variables: on u and on y)
    assert np.std(twin.u - twin.u_true) == pytest.approx(settings.experiment.input_noise_std, rel=0.05)
    assert np.std(twin.y - twin.y_true) == pytest.approx(settings.experiment.output_noise_std, rel=0.05)


def test_twin_output_is_the_continuous_plant_behind_a_zero_order_hold(twin, machine):
    # independent check: hold each set-point for 1/fs and integrate the continuous model 16x finer
    fine = 16
    sys = control.c2d(control.ss(twin_plant(machine, "combined")), 1 / (twin.fs * fine), "zoh")
    held = np.repeat(twin.u_true - machine.hitch.v_nominal, fine)
    y_fine = np.asarray(control.forced_response(sys, U=held).outputs).ravel()
    np.testing.assert_allclose(twin.y_true - twin.y_true[0], y_fine[::fine] - y_fine[0], atol=1e-9)


def test_amplitude_limits(machine, small):
    base = small(n=512, kind="full")
    loud = dataclasses.replace(base, excitation=dataclasses.replace(base.excitation, amplitude=4.0))
    with pytest.raises(SpecError, match=r"^excitation amplitude 4 V drives the tool at 0\.150 m/s, at the flow "
                                        r"limit 0\.15 m/s; lower it$"):
        run_twin(machine, loud)
    huge = dataclasses.replace(base, excitation=dataclasses.replace(base.excitation, amplitude=6.0))
    with pytest.raises(SpecError, match="^excitation amplitude 6 V around 5 V leaves the valve range 0-10 V$"):
        run_twin(machine, huge)


def test_shipped_amplitude_keeps_the_nonlinear_hitch_linear(machine, settings):
    exp = run_twin(machine, settings)
    lim = exp.limits
    assert lim.within_limits and lim.peak_tool_speed < 0.5 * lim.max_tool_speed


@pytest.mark.parametrize("suffix", [".csv", ".mat"])
def test_file_round_trip_and_identification(twin, tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    write_measurement(path, twin.t, twin.u, twin.y)
    t, u, y = read_measurement(path)
    np.testing.assert_allclose(u, twin.u, rtol=1e-9)
    np.testing.assert_allclose(y, twin.y, rtol=1e-9)
    res = identify_data(t, u, y, twin.n_samples, discard=1)
    np.testing.assert_array_equal(res.frf.lines, twin.lines)  # excited lines found from the data alone
    np.testing.assert_allclose(np.sort(res.fit.poles.real), [-3.711, -1.417], rtol=0.03)


def _prepare_msg(t, u, y, period=64, **kw):
    with pytest.raises(DataError) as info:
        prepare(t, u, y, period, **kw)
    return str(info.value)


def test_prepare_rejects_bad_data():
    rng = np.random.default_rng(0)
    n = 64
    t = np.arange(4 * n) / 30.0
    u = np.tile(np.sin(2 * np.pi * 3 * np.arange(n) / n), 4)
    y = 0.01 * u
    bad = u.copy()
    bad[70] = np.nan
    assert _prepare_msg(t, bad, y) == "column 'u' has a non-finite value (NaN or inf) at sample 70"
    tj = t.copy()
    tj[10] += 0.01
    assert re.match(r"^time column 't' is not uniformly sampled \(steps vary by 30 % of 0\.0333333 s\)$",
                    _prepare_msg(tj, u, y))
    assert _prepare_msg(t, u, y, fs=25.0) == "time column says 30 Hz, but --fs is 25 Hz"
    assert _prepare_msg(t, u, y, discard=3) == "need at least 2 periods of 64 samples after discarding 3, got 1"
    assert _prepare_msg(t, np.full_like(u, 5.0), y) == "input 'u' is constant: it does not excite the system"
    assert _prepare_msg(t, u + rng.standard_normal(u.size), y, period=50) .startswith(
        "data are not periodic with --period 50: periods of 'u' differ by ")
    assert _prepare_msg(t[:-1], u, y) == "t, u, y must have the same length, got 255, 256, 256"


def test_unexciting_input_is_named(settings):
    # a periodic input whose lines stay below the noise: nothing is excited (the periodicity check
    # is relaxed so that the line detection is what speaks)
    rng = np.random.default_rng(1)
    n = 64
    u = 5.0 + np.tile(1e-9 * rng.standard_normal(n), 6) + 1e-6 * rng.standard_normal(6 * n)
    t = np.arange(u.size) / 30.0
    s = dataclasses.replace(settings, fit=dataclasses.replace(settings.fit, periodicity_tolerance=1e9))
    with pytest.raises(DataError, match="^input 'u' does not excite the system: no line stands 20 dB above its noise$"):
        identify_data(t, u, 0.01 * u, n, settings=s)


def test_missing_files_and_columns(tmp_path):
    with pytest.raises(DataError, match="no such data file$"):
        read_measurement(tmp_path / "none.csv")
    p = tmp_path / "a.csv"
    p.write_text("t,u,z\n0,1,2\n")
    with pytest.raises(DataError, match=r"a\.csv: missing column 'y' \(header must name t,u,y\)$"):
        read_measurement(p)
    from scipy.io import savemat

    savemat(tmp_path / "b.mat", {"t": np.arange(3.0), "u": np.ones(3)})
    with pytest.raises(DataError, match=r"b\.mat: missing variable 'y' \(need t, u, y\)$"):
        read_measurement(tmp_path / "b.mat")


def test_a_mat_file_that_crashes_scipy_s_reader_is_one_line(tmp_path, capfd):
    """One garbled byte, the first matrix's class (double 6 -> sparse 5), makes scipy's C reader crash the
    interpreter: the file is read apart, so the command says so and exits 2."""
    from scipy.io import savemat

    from subsoil.cli import main

    savemat(tmp_path / "good.mat", {"t": np.arange(64) / 30.0, "u": np.ones(64), "y": np.zeros(64)})
    data = bytearray((tmp_path / "good.mat").read_bytes())
    assert data[144] == 6  # the class byte of t's array flags (after the 128-byte header and two tags)
    data[144] = 5
    (tmp_path / "bad.mat").write_bytes(bytes(data))
    assert main(["identify", str(tmp_path / "bad.mat"), "--period", "4"]) == 2
    err = capfd.readouterr().err  # the file descriptor: nothing of the crashed child reaches the terminal
    assert err.startswith(f"subsoil identify: error: {tmp_path / 'bad.mat'}: not a readable MATLAB file (")
    assert err.count("\n") == 1
    t, u, y = read_measurement(tmp_path / "good.mat")  # and a good file still reads, through the child
    assert np.array_equal(t, np.arange(64) / 30.0) and np.array_equal(u, np.ones(64)) and not y.any()


def test_settings_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"^unknown identification preset 'nope' \(available: default\)$"):
        load_settings("nope")
    from importlib import resources

    text = (resources.files("subsoil") / "presets" / "identification" /
            "default.toml").read_text().replace('unit = "Hz", source = "paper", note = "highest',
                                                'unit = "kHz", source = "paper", note = "highest')
    f = tmp_path / "x.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=r"^.*x\.toml: 'excitation\.f_max' must be in 'Hz', got 'kHz'$"):
        load_settings(f)


def test_dead_band_is_reported_by_the_limit_check(machine, small):
    from subsoil.ident.experiment import check_limits

    banded = dataclasses.replace(machine, hitch=dataclasses.replace(machine.hitch, dead_band=0.05))
    s = small(n=512, kind="full")
    v = machine.hitch.v_nominal + 1.5 * np.sin(2 * np.pi * 0.2 * np.arange(2 * 512) / 30.0)
    assert check_limits(machine, v, 30.0, 4).reason == ""
    lim = check_limits(banded, v, 30.0, 4)
    assert (lim.within_limits, lim.reason) == (False, "dead band")
    with pytest.raises(SpecError, match="^the hitch's valve dead band distorts the response"):
        run_twin(banded, s)
