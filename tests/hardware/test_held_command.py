"""The sim backend as an ISOBUS tractor: the hitch holds each command message's value until the next one."""

from __future__ import annotations

import numpy as np
import pytest

from subsoil.hardware.isobus import HeldCommand, HitchCodec
from subsoil.hardware.settings import load_realtime
from subsoil.hardware.sim import SimBackend
from subsoil.machine import load_machine
from subsoil.plant.field import load_field
from subsoil.sim.twin import Twin

RT = load_realtime()
S = RT.isobus
RATE = 30.0


def test_a_30_hz_loop_sends_on_every_third_cycle_and_the_hitch_holds_that_command_in_between():
    link, codec = HeldCommand(S), HitchCodec(S)
    commands_v = [3.0 + 0.137 * k for k in range(13)]
    held = [link.hold(v, k / RATE) for k, v in enumerate(commands_v)]
    assert held == [codec.received_volts(commands_v[3 * (k // 3)]) for k in range(13)]


def test_the_held_value_is_the_message_byte_read_back():
    codec = HitchCodec(S)
    step_v = 0.4 / 100 * (S.volts_at_100_pct - S.volts_at_0_pct)  # one bit of the 0.4 %/bit byte in volts
    v = S.volts_at_0_pct + 37.3 * step_v  # between two steps: the nearer one is held
    assert codec.received_volts(v) == pytest.approx(S.volts_at_0_pct + 37 * step_v, abs=1e-12)
    assert codec.received_volts(S.volts_at_100_pct + 5.0) == pytest.approx(S.volts_at_100_pct)  # 100 % at most
    assert codec.received_volts(S.volts_at_0_pct - 5.0) == pytest.approx(S.volts_at_0_pct)


def _backend(command_link=None):
    twin = Twin(load_machine(), load_field("field-a"), speed_m_s=RT.sim.speed, length_m=2.0, seed=4,
                setpoint_depth_m=RT.loop.setpoint_depth)
    return SimBackend(twin, 1 / RATE, command_link=command_link)


def test_the_sim_backend_with_the_link_drives_the_twin_with_the_held_commands_and_nothing_else():
    commands_v = 5.0 + np.sin(np.arange(40) / 4.0)
    linked, link = _backend(HeldCommand(S)), HeldCommand(S)
    direct = _backend()
    for k, v in enumerate(commands_v):
        a, b = linked.read(), direct.read()
        assert a == b
        linked.write(float(v))
        direct.write(link.hold(float(v), k / RATE))
    assert linked.read() == direct.read()
    # and the link made a difference: without it the hitch would be elsewhere
    plain = _backend()
    for v in commands_v:
        plain.read()
        plain.write(float(v))
    assert plain.read().hitch_position_v != linked.read().hitch_position_v
