"""Operator keys: each key's action on the supervisor, and the event it reports."""

from __future__ import annotations

from subsoil.controllers.safety import SafetySupervisor
from subsoil.hardware.backend import SensorFrame
from subsoil.hardware.operator import OperatorKeys
from subsoil.hardware.settings import load_realtime

S = load_realtime().safety


def test_keys_drive_the_supervisor():
    sup = SafetySupervisor(S, hold_command_v=5.0)
    events, stopped = [], []
    keys = OperatorKeys(sup, S.raise_command, lambda: 6.125, lambda: stopped.append(True),
                        on_event=lambda k, t: events.append((k, t)))
    frame = SensorFrame(t_s=0.0, lvdt_v=4.5)
    assert keys.handle("r") == f"operator: manual, raise ({S.raise_command:g} V)"
    assert (sup.check(frame, 0.15).mode, sup.check(frame, 0.15).command_v) == ("manual", S.raise_command)
    keys.handle("H")
    assert sup.check(frame, 0.15).command_v == 6.125
    keys.handle("a")
    assert sup.check(frame, 0.15).mode == "auto"
    assert keys.handle("x") is None
    keys.handle("q")
    assert stopped == [True] and [k for k, _ in events] == ["r", "h", "a", "q"]


def test_hold_with_nothing_commanded_does_nothing():
    sup = SafetySupervisor(S, hold_command_v=5.0)
    keys = OperatorKeys(sup, S.raise_command, lambda: None, lambda: None)
    assert keys.handle("h") == "operator: nothing is being commanded, nothing to hold"
    assert sup.manual_command_v is None


def test_no_terminal_no_thread(monkeypatch):
    import io
    import sys

    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    keys = OperatorKeys(SafetySupervisor(S, hold_command_v=5.0), S.raise_command, lambda: None, lambda: None)
    assert keys.start() is False
    keys.stop()
