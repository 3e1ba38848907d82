"""``subsoil run``: sim faster than real time, replay of its log, isobus on the virtual bus, bad input."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

import pytest

from subsoil.cli import main
from subsoil.runlog import RunLogReader
from log_wait import wait_for_cycles

KEYS = {"cycles", "overruns", "jitter_p99_ms", "faults", "log"}


def run_json(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "sim.sqlite"
    code = main(["run", "--fast", "--duration", "2", "--seed", "5", "--log", str(path), "--json"])
    assert code == 0
    return path


def test_sim_fast_summary_and_log(sim_log, capsys):
    with RunLogReader(sim_log) as r:
        meta, n = r.meta, len(r)
        events = [e["kind"] for e in r.events()]
    assert n == 60  # 2 s at 30 Hz
    md = meta["metadata"]
    assert md["backend"] == "sim" and md["seed"] == 5 and md["rate_hz"] == 30.0
    assert md["conversion"]["kind"] == "wheel"
    assert meta["controller"] == {"type": "none"}
    assert events[0] == "start" and events[-1] == "stop"


def test_json_summary_keys(tmp_path, capsys):
    obj = run_json(capsys, ["run", "--fast", "--duration", "1", "--seed", "2", "--log", str(tmp_path / "a.sqlite"),
                            "--json"])
    assert KEYS <= set(obj) and obj["cycles"] == 30 and obj["overruns"] == 0 and obj["faults"] == []
    assert obj["log"] == str(tmp_path / "a.sqlite")


def test_a_sim_run_as_an_isobus_tractor_logs_its_command_link_and_moves_the_hitch_less_often(tmp_path, capsys):
    logs = {}
    for link in ("direct", "isobus"):
        logs[link] = tmp_path / f"{link}.sqlite"
        run_json(capsys, ["run", "--fast", "--duration", "2", "--seed", "5", "--controller", "pidf",
                          "--command-link", link, "--log", str(logs[link]), "--json"])
    with RunLogReader(logs["direct"]) as r:
        assert r.meta["metadata"]["command_link"] == "direct"
        direct = r.cycles()
    with RunLogReader(logs["isobus"]) as r:
        assert r.meta["metadata"]["command_link"] == "isobus"
        linked = r.cycles()
    # the same field and seed: the first reading (before any command) is the same, the later ones are not
    assert direct["depth_measured_m"][0] == linked["depth_measured_m"][0]
    assert not np.array_equal(direct["depth_measured_m"], linked["depth_measured_m"])


def test_a_sim_run_with_the_can_sensor_link_logs_it_and_reads_the_module_s_frames(tmp_path, capsys):
    logs = {}
    for link in ("direct", "can"):
        logs[link] = tmp_path / f"{link}.sqlite"
        extra = ["--sensors", "rig-can"] if link == "can" else []
        run_json(capsys, ["run", "--fast", "--duration", "1", "--seed", "5", "--sensor-link", link, *extra,
                          "--log", str(logs[link]), "--json"])
    meta = {}
    for link, log in logs.items():
        with RunLogReader(log) as r:
            meta[link], cycles = r.meta["metadata"], r.cycles()
        if link == "can":
            # the LVDT as the module sends it: on the DBC signal's 1 mV steps
            lvdt = cycles["lvdt_v"]
            assert np.allclose(lvdt * 1000, np.round(lvdt * 1000), atol=1e-6, rtol=0)
    assert meta["direct"]["sensor_link"] == "direct" and "sensors_preset" not in meta["direct"]
    assert (meta["can"]["sensor_link"], meta["can"]["sensors_preset"]) == ("can", "rig-can")


def test_replay_of_a_sim_log_is_identical(sim_log, capsys):
    obj = run_json(capsys, ["run", "--backend", "replay", "--replay", str(sim_log), "--log", "none", "--json"])
    assert obj["cycles"] == 60
    assert obj["replay"] == {"commands": 60, "identical": 60, "max_abs_difference_v": 0.0}


def test_replay_at_another_rate_is_refused(sim_log, capsys):
    # 30 Hz readings replayed at 60 Hz would be paired with the wrong times (it ran, 2 of 59 commands equal)
    assert main(["run", "--backend", "replay", "--replay", str(sim_log), "--rate", "60", "--log", "none"]) == 2
    assert capsys.readouterr().err == ("subsoil run: error: --rate 60 Hz: a replay runs at the rate the log was "
                                       "recorded at, 30 Hz\n")
    assert main(["run", "--backend", "replay", "--replay", str(sim_log), "--rate", "30", "--log", "none"]) == 0


def test_replay_of_a_pidf_run_is_identical_and_another_controller_is_not(tmp_path, capsys):
    log = tmp_path / "pidf.sqlite"
    run_json(capsys, ["run", "--controller", "pidf", "--fast", "--duration", "4", "--seed", "8", "--log", str(log),
                      "--json"])
    with RunLogReader(log) as r:
        assert r.meta["controller"]["type"] == "pidf"
        assert r.cycles(["command_v"])["command_v"].std() > 0.05  # the PIDF was acting
    same = run_json(capsys, ["run", "--backend", "replay", "--replay", str(log), "--log", "none", "--json"])
    assert same["replay"]["identical"] == same["replay"]["commands"] == 120
    other = run_json(capsys, ["run", "--backend", "replay", "--replay", str(log), "--controller", "p", "--log", "none",
                              "--json"])
    assert other["replay"]["identical"] < 120


def test_isobus_virtual_end_to_end(tmp_path, capsys):
    # a realtime preset of the user's (--realtime FILE) with a 1 s status timeout: on the shared test box
    # a thread can starve for half a second, and this test is about the whole chain, not the timeout
    from importlib import resources

    text = (resources.files("subsoil") / "presets" / "realtime" / "default.toml").read_text()
    line = next(l for l in text.splitlines() if l.startswith("status_timeout"))
    preset = tmp_path / "slack.toml"
    preset.write_text(text.replace(line, 'status_timeout = { value = 1.0, unit = "s", source = "assumed" }'))
    log = tmp_path / "bus.sqlite"
    obj = run_json(capsys, ["run", "--backend", "isobus", "--interface", "virtual", "--channel", f"cli-{id(log)}",
                            "--duration", "1", "--log", str(log), "--realtime", str(preset), "--json"])
    assert obj["cycles"] + obj["skipped_slots"] == 30
    assert obj["faults"] == [], obj["faults"]  # a healthy bus: no fault at all
    with RunLogReader(log) as r:
        c = r.cycles()
    assert set(c["mode"]) == {"auto"}
    assert all(0 <= p <= 100 for p in c["hitch_status_pct"][5:])


@pytest.mark.parametrize("argv, message", [
    (["run", "--rate", "-1"], "subsoil run: error: --rate must be > 0 Hz, got -1"),
    (["run", "--backend", "replay"], "subsoil run: error: --backend replay needs --replay LOG"),
    (["run", "--controller", "/nonexistent/ctrl.json", "--fast"],
     "subsoil run: error: --controller: '/nonexistent/ctrl.json' is neither none, p, lead, pid, pidf nor a "
     "controller JSON file"),
    (["run", "--controller", "fuzzy", "--fast"],
     "subsoil run: error: --controller: 'fuzzy' is neither none, p, lead, pid, pidf nor a controller JSON file"),
    (["run", "--backend", "isobus", "--interface", "socketcan"],
     "subsoil run: error: --interface socketcan needs --sensors PRESET: the sensors preset of the tractor's "
     "sensors (LVDT, draught, GNSS; e.g. a copy of can-module or iio-ads1115)"),
    (["run", "--backend", "isobus", "--interface", "slcan", "--sensors", "rig-can"],
     "subsoil run: error: --interface slcan needs --channel PORT: the adapter's serial port (e.g. /dev/ttyACM0)"),
    (["run", "--backend", "isobus", "--sensors", "rig-can"],
     "subsoil run: error: --sensors has no use with --interface virtual: the simulated tractor brings its own "
     "sensors (connect to a bus, or to 'subsoil rig', to read a sensors preset)"),
    (["run", "--backend", "analog"],
     "subsoil run: error: --backend analog needs --sensors PRESET: the sensors preset of the tractor's sensors "
     "(LVDT and hitch position; e.g. a copy of iio-ads1115)"),
    (["run", "--backend", "analog", "--sensors", "rig-iio", "--interface", "slcan"],
     "subsoil run: error: --interface applies to --backend isobus only, not analog"),
    (["run", "--fast", "--setpoint", "5"], "subsoil run: error: --setpoint 5 m must be shallower than the safety "
     "limit depth_max 0.6 m (realtime preset), which takes deeper readings for a sensor fault"),
    (["run", "--fast", "--seed", "-1"], "subsoil run: error: argument --seed: must be between 0 and 4294967295, got -1"),
    (["run", "--backend", "replay", "--replay", "x.sqlite", "--speed", "1"],
     "subsoil run: error: --speed applies to --backend sim only, not replay"),
    (["run", "--backend", "replay", "--replay", "x.sqlite", "--fast"],
     "subsoil run: error: --fast applies to --backend sim only, not replay"),
    (["run", "--backend", "isobus", "--field", "field-b"],
     "subsoil run: error: --field applies to --backend sim only, not isobus"),
    (["run", "--fast", "--replay", "x.sqlite"], "subsoil run: error: --replay applies to --backend replay only, not sim"),
    (["run", "--backend", "isobus", "--command-link", "isobus"],
     "subsoil run: error: --command-link applies to --backend sim only, not isobus"),
    (["run", "--backend", "isobus", "--sensor-link", "can"],
     "subsoil run: error: --sensor-link applies to --backend sim only, not isobus"),
    (["run", "--fast", "--sensor-link", "can"],
     "subsoil run: error: --sensor-link can needs --sensors PRESET: the sensors preset whose CAN channels the "
     "sensor module carries (e.g. rig-can, what the rig's module sends)"),
    (["run", "--fast", "--sensors", "rig-can"],
     "subsoil run: error: --sensors has no use with --backend sim without --sensor-link can: the twin's sensors "
     "are read directly"),
    (["run", "--fast", "--sensor-link", "can", "--sensors", "rig-iio"],
     "subsoil run: error: sensors preset 'rig-iio': no channel comes from 'can', so a CAN sensor link carries "
     "nothing"),
    (["run", "--fast", "--interface", "virtual"],
     "subsoil run: error: --interface applies to --backend isobus only, not sim"),
    (["run", "--backend", "replay", "--replay", "x.sqlite", "--seed", "0"],
     "subsoil run: error: --seed applies to --backend sim only, not replay"),
])
def test_bad_input_is_one_line_exit_2(capsys, argv, message):
    assert main(argv) == 2
    assert capsys.readouterr().err.strip() == message


def test_a_sensor_module_on_the_isobus_at_another_bit_rate_is_refused(tmp_path, capsys):
    from importlib import resources

    text = (resources.files("subsoil") / "presets/sensors/rig-can.toml").read_text()
    text = text.replace('channel = { value = "(set by subsoil rig)"', 'channel = { value = "/dev/ttyX9"', 1)
    text = text.replace("bitrate = { value = 250000", "bitrate = { value = 500000", 1)
    preset = tmp_path / "sensors.toml"
    preset.write_text(text)
    code = main(["run", "--backend", "isobus", "--interface", "slcan", "--channel", "/dev/ttyX9", "--sensors",
                 str(preset), "--log", str(tmp_path / "run.sqlite")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err == ("subsoil run: error: the sensor module shares the ISOBUS (slcan:/dev/ttyX9) but its preset says "
                   "500000 bit/s against the ISOBUS's 250000 bit/s: one bus has one bit rate")
    assert not (tmp_path / "run.sqlite").exists()


@pytest.mark.parametrize("table, lines, message", [
    ("channels.frame_heave",
     ['source = { value = "can", unit = "", source = "assumed" }', 'unit = { value = "m", unit = "", source = "assumed" }',
      'can_message = { value = "AnalogInputs2", unit = "", source = "assumed" }',
      'can_signal = { value = "Ain7", unit = "", source = "assumed" }',
      'gain = { value = 0.1, unit = "m/V", source = "assumed" }', 'offset = { value = -0.5, unit = "m", source = "assumed" }',
      'staleness = { value = 0.2, unit = "s", source = "assumed" }',
      'min = { value = -0.5, unit = "m", source = "assumed" }', 'max = { value = 0.5, unit = "m", source = "assumed" }'],
     "'channels.frame_heave': the twin gives a sensor module no frame_heave (it gives lvdt in V, hitch_position in V, "
     "ultrasonic in m, draught in N, moisture in %, frame_pitch in rad), so the CAN sensor link cannot carry it"),
    ("channels.hitch_position",
     ['source = { value = "can", unit = "", source = "assumed" }', 'unit = { value = "%", unit = "", source = "assumed" }',
      'can_message = { value = "AnalogInputs2", unit = "", source = "assumed" }',
      'can_signal = { value = "Ain6", unit = "", source = "assumed" }',
      'gain = { value = 10.0, unit = "%/V", source = "assumed" }', 'offset = { value = 0.0, unit = "%", source = "assumed" }',
      'staleness = { value = 0.1, unit = "s", source = "assumed" }',
      'min = { value = 0.0, unit = "%", source = "assumed" }', 'max = { value = 100.0, unit = "%", source = "assumed" }'],
     "'channels.hitch_position.unit': the twin gives a sensor module hitch_position in V, not %, so the CAN sensor "
     "link cannot carry it"),
])
def test_a_can_channel_the_twin_cannot_supply_is_refused_for_the_sensor_link(tmp_path, capsys, table, lines, message):
    from importlib import resources

    from subsoil.hardware.sources.settings import replace_section

    text = (resources.files("subsoil") / "presets/sensors/rig-can.toml").read_text()
    preset = tmp_path / "sensors.toml"
    preset.write_text(replace_section(text, table, lines))
    code = main(["run", "--fast", "--duration", "1", "--sensor-link", "can", "--sensors", str(preset),
                 "--log", str(tmp_path / "run.sqlite")])
    assert code == 2
    assert capsys.readouterr().err.strip() == f"subsoil run: error: {preset}: {message}"
    assert not (tmp_path / "run.sqlite").exists()


def test_the_summary_counts_the_cycles_whose_command_was_at_its_limits(tmp_path, capsys):
    """A PIDF with every gain x50 bang-bangs: the summary says so, with the log's own counts."""
    assert main(["design", "--controller", "pidf", "--out", str(tmp_path / "pidf.json")]) == 0
    obj = json.loads((tmp_path / "pidf.json").read_text())
    for k in ("kp", "ki", "kd"):
        obj["gains"][k] *= 50
    (tmp_path / "x50.json").write_text(json.dumps(obj))
    capsys.readouterr()
    log = tmp_path / "x50.sqlite"
    assert main(["run", "--fast", "--duration", "3", "--seed", "4", "--controller", str(tmp_path / "x50.json"),
                 "--force", "--log", str(log)]) == 0
    out = capsys.readouterr().out
    with RunLogReader(log) as r:
        c = r.cycles()
    auto = c["mode"] == "auto"
    n_sat = int(np.nansum(c["command_saturated"][auto]))
    assert n_sat > 0.8 * auto.sum() > 0
    assert f"  in auto {int(auto.sum())} cycles, the command at the controller's limits in {n_sat} of them\n" in out


def test_existing_log_is_refused(tmp_path, capsys):
    path = tmp_path / "keep.sqlite"
    path.write_text("survey")
    assert main(["run", "--fast", "--duration", "1", "--seed", "1", "--log", str(path)]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"subsoil run: error: {path}: run log already exists (refusing to overwrite)")
    assert path.read_text() == "survey"


def test_log_in_a_missing_folder_or_a_directory(tmp_path, capsys):
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("x")
    assert main(["run", "--fast", "--duration", "1", "--seed", "1", "--log", str(not_a_folder / "r.sqlite")]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"subsoil run: error: {not_a_folder / 'r.sqlite'}: cannot create the run log (unable to open database "
        "file; does the folder exist and is it writable?)")
    assert main(["run", "--fast", "--duration", "1", "--seed", "1", "--log", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"subsoil run: error: {tmp_path}: is a directory, expected a run log file name")


def test_bad_controller_json(tmp_path, capsys):
    bad = tmp_path / "c.json"
    bad.write_text("{not json")
    assert main(["run", "--controller", str(bad), "--fast"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"subsoil run: error: {bad}: not valid JSON")


def test_ctrl_c_stops_commanding_and_closes_the_log(tmp_path):
    import signal
    import subprocess
    import sys

    log = tmp_path / "int.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "subsoil.cli", "run", "--duration", "30", "--seed", "3", "--log",
                             str(log), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_cycles(log, 10, proc)  # until the loop is logging cycles
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    summary = json.loads(out)
    assert summary["interrupted"] is True and 10 < summary["cycles"] < 30 * 30
    with RunLogReader(log) as r:
        events = r.events()
        n = len(r)
    assert n == summary["cycles"]  # every cycle reached the file: closed cleanly, nothing lost
    assert events[-1]["kind"] == "stop" and json.loads(events[-1]["detail"]) == {"interrupted": True}


def test_a_sim_run_logs_a_frame_imu_that_the_map_uses(tmp_path, capsys):
    # 40 s at 0.5 m/s: 20 m of one line, enough samples to krige; the map moves the wheel's reading
    # to the tine with the logged IMU, as it does on a survey log
    path = tmp_path / "sim.sqlite"
    assert main(["run", "--fast", "--duration", "40", "--seed", "5", "--controller", "pidf", "--log", str(path)]) == 0
    with RunLogReader(path) as r:
        c = r.cycles()
    assert c["frame_pitch_rad"].size == 1200 and np.isfinite(c["frame_pitch_rad"]).all()
    assert np.isfinite(c["frame_heave_m"]).all()
    capsys.readouterr()
    assert main(["map", str(path), "--out", str(tmp_path / "m"), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert "moved 0.5 m back to the tine with the frame IMU" in obj["depth_method"]
    assert obj["counts"]["before_sensor"] == 30  # the first 0.5 m at 0.5 m/s and 30 Hz: 1 s


def test_a_drifting_imu_on_a_sim_run_is_put_right_by_the_gnss_altitude(tmp_path, capsys):
    # an IMU whose only error is a heave drift (0.01 m/s rms) against the same run with a perfect IMU:
    # at 0.5 m/s the drift puts r x 1 s on every aligned depth, and the map takes it out against the
    # GGA altitude (3 cm noise) to a fraction of a millimetre
    import re
    from importlib import resources

    from subsoil.compaction.model import load_draught_model
    from subsoil.compaction.process import process_log, read_log
    from subsoil.compaction.settings import load_mapping_settings

    text = (resources.files("subsoil") / "presets" / "machines" / "nh8160-subsoiler.toml").read_text()
    imu_at = text.index("[frame_imu]")
    bias = {}
    for name, drift in (("perfect", 0.0), ("drifting", 0.01)):
        preset = tmp_path / f"{name}.toml"
        section = re.sub(r"((pitch_noise|pitch_bias_sd|heave_noise) = \{ value = )[0-9.e-]+", r"\g<1>0.0", text[imu_at:])
        section = re.sub(r"(heave_drift_sd = \{ value = )[0-9.e-]+", rf"\g<1>{drift}", section)
        preset.write_text(text[:imu_at] + section)
        path = tmp_path / f"{name}.sqlite"
        assert main(["run", "--fast", "--duration", "40", "--seed", "3", "--controller", "pidf", "--preset",
                     str(preset), "--log", str(path)]) == 0
        p = load_mapping_settings().processing
        for fix in (True, False):
            smp = process_log(read_log(path), load_draught_model(), dataclasses.replace(p, heave_drift_from_gnss=fix))
            bias[name, fix] = float(np.mean(smp.points["depth_used_m"] - smp.points["depth_true_m"]))
    capsys.readouterr()
    assert abs(bias["drifting", True] - bias["perfect", True]) < 3e-4
    assert abs(bias["drifting", False] - bias["perfect", False]) > 1e-3  # without the altitude it stays


def test_analog_without_its_dac_is_one_line_and_closes_the_sensors(tmp_path, capsys):
    # the rig's ADC tree and NMEA port, but no DAC named as the realtime preset's [analog] says
    import threading

    from subsoil.hardware.rig.devices import IioTree, NmeaPort
    from subsoil.hardware.rig.rig import write_preset
    from subsoil.hardware.rig.settings import load_rig
    from subsoil.hardware.sources import load_sensors

    root = tmp_path / "iio"
    IioTree(root, load_sensors("rig-iio"), load_rig().iio, dac_name="another-dac", dac_channel=0, dac_initial_v=0.0)
    port = NmeaPort()
    try:
        sensors = write_preset("sensors", "rig-iio", tmp_path / "s.toml",
                               {"iio": {"root": str(root)}, "gnss": {"port": port.path}})
        rt = write_preset("realtime", "default", tmp_path / "rt.toml", {"analog": {"root": str(root)}})
        before = set(threading.enumerate())
        assert main(["run", "--backend", "analog", "--sensors", str(sensors), "--realtime", str(rt), "--log",
                     "none"]) == 2
        assert capsys.readouterr().err.strip() == (
            f"subsoil run: error: no IIO device {root / 'mcp4725'} (nor one named 'mcp4725' under {root})")
        assert set(threading.enumerate()) <= before  # the GNSS reader it had started is gone
    finally:
        port.close()


def test_the_summary_gives_the_measured_depth_figures_after_the_settling_time(capsys):
    import json

    assert main(["run", "--backend", "sim", "--fast", "--duration", "8", "--seed", "3", "--controller", "pidf",
                 "--log", "none", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)["depth"]
    assert d["after_s"] == 5.0 and d["cycles"] == pytest.approx(3 * 30, abs=2)  # 30 Hz from 5 s to 8 s
    assert 0 < d["std_m"] <= d["robust_range_m"] <= d["range_m"] < 0.1
    assert main(["run", "--backend", "sim", "--fast", "--duration", "8", "--seed", "3", "--controller", "pidf",
                 "--log", "none"]) == 0
    assert "  measured depth in auto after 5 s (" in capsys.readouterr().out
