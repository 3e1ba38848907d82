"""The backend registry: what each backend reads, the refusal of options it would ignore, and building one."""

from __future__ import annotations

import contextlib

import pytest

from subsoil.errors import ConfigError
from subsoil.hardware import registry
from subsoil.hardware.registry import (BACKENDS, BackendEntry, BuiltBackend, RunContext, RunOptions, backends_reading,
                                       check_options, open_backend, register_backend)
from subsoil.hardware.settings import load_realtime
from subsoil.machine import load_machine


def test_options_given_are_the_set_ones_and_a_switch_only_when_on():
    assert RunOptions().given() == ()
    assert RunOptions(fast=False, seed=0, field="field-b").given() == ("field", "seed")  # seed 0 is given
    assert RunOptions(fast=True).given() == ("fast",)


def test_every_declared_option_is_a_run_option_and_the_common_ones_reach_every_backend():
    assert set(BACKENDS) >= {"sim", "replay", "isobus"}
    for name in BACKENDS:
        assert backends_reading("rate") == tuple(BACKENDS)
        assert name in backends_reading("duration")
    assert backends_reading("field") == ("sim",)
    assert backends_reading("replay") == ("replay",)


@pytest.mark.parametrize("backend, options, message", [
    ("isobus", RunOptions(field="field-b"), "--field applies to --backend sim only, not isobus"),
    ("sim", RunOptions(replay="x.sqlite"), "--replay applies to --backend replay only, not sim"),
    ("replay", RunOptions(fast=True), "--fast applies to --backend sim only, not replay"),
    ("isobus", RunOptions(command_link="isobus"), "--command-link applies to --backend sim only, not isobus"),
    ("analog", RunOptions(sensor_link="can"), "--sensor-link applies to --backend sim only, not analog"),
    ("replay", RunOptions(sensors="rig-can"), "--sensors applies to --backend sim or isobus or analog only, not replay"),
])
def test_an_option_the_backend_does_not_read_is_refused(backend, options, message):
    with pytest.raises(ConfigError) as err:
        check_options(backend, options)
    assert str(err.value) == message


def test_the_refusal_names_every_backend_that_reads_the_option(monkeypatch):
    # the message comes from the declarations: a new backend that reads --seed joins it
    monkeypatch.setattr(registry, "BACKENDS", dict(BACKENDS))
    register_backend(BackendEntry("bench", "a test bench", ("seed",), lambda o, c: None))
    with pytest.raises(ConfigError) as err:
        check_options("replay", RunOptions(seed=3))
    assert str(err.value) == "--seed applies to --backend sim or bench only, not replay"
    with pytest.raises(ValueError, match="unknown options"):
        register_backend(BackendEntry("typo", "", ("sed",), lambda o, c: None))
    with pytest.raises(ValueError, match="registered twice"):
        register_backend(BackendEntry("sim", "", (), lambda o, c: None))


def test_an_unknown_backend_is_one_line():
    with pytest.raises(ConfigError) as err:
        check_options("tractor", RunOptions())
    assert str(err.value).startswith("unknown backend 'tractor' (available: sim, ")


def test_sim_builds_with_the_rate_of_the_controller_and_closes_with_the_stack():
    rt = load_realtime()
    with contextlib.ExitStack() as stack:
        ctx = RunContext(machine=load_machine(), realtime=rt, stack=stack)
        built = open_backend("sim", RunOptions(controller={"type": "none", "fs": 60.0}, duration=1.0, seed=4,
                                               fast=True), ctx)
        assert isinstance(built, BuiltBackend)
        assert built.rate_hz == 60.0 and built.setpoint_m == rt.loop.setpoint_depth and built.duration_s == 1.0
        assert not built.realtime
        assert built.meta["backend"] == "sim" and built.meta["seed"] == 4 and built.meta["rate_hz"] == 60.0
        assert built.meta["conversion"]["kind"] == "wheel"
        assert built.backend.period_s == pytest.approx(1 / 60)
        assert not built.backend.closed
    assert built.backend.closed


def test_replay_without_a_log_is_refused():
    with contextlib.ExitStack() as stack:
        ctx = RunContext(machine=load_machine(), realtime=load_realtime(), stack=stack)
        with pytest.raises(ConfigError, match=r"^--backend replay needs --replay LOG$"):
            open_backend("replay", RunOptions(), ctx)
