"""The hardware-in-the-loop rig: the digital twin in real time, behind the interfaces of a tractor.

One process (``subsoil rig``) steps the twin (:class:`subsoil.sim.twin.Twin`) at the rig preset's
``step_rate`` on an absolute schedule, and serves what a tractor and its sensors would:

- a CAN bus (python-can ``virtual``, inside the rig) carrying the simulated tractor ECU
  (:class:`~subsoil.hardware.tractor_ecu.TractorEcuSimulator`, whose hitch *is* the twin's: its set
  point drives the twin, its status reports the twin's hitch position) and a CAN sensor module
  (:class:`~.devices.CanSensorModule`, the twin's LVDT, hitch position, draught, ... per the ``rig-can``
  sensors preset), reached from outside through an slcan adapter on a pseudo-terminal
  (:class:`~.slcan.SlcanAdapter`);
- an IIO ADC and DAC as a directory tree (:class:`~.devices.IioTree`, per the ``rig-iio`` sensors
  preset and the realtime preset's ``[analog]``); the DAC's output is the hitch set point when the
  rig's hitch input is ``analog``;
- a GNSS receiver's NMEA (GGA, RMC, VTG) on a second pseudo-terminal, from the twin's position on a
  straight pass (:class:`~subsoil.hardware.sim.SimGnss` with the realtime preset's ``[sim]``, seeded as
  the sim backend seeds it).

So ``subsoil run --backend isobus --interface slcan`` or ``--backend analog`` connects to the rig
exactly as to a tractor and exercises the same code. The run's sensors presets are written by the
rig (:meth:`Rig.info`), copies of the shipped ``rig-can``/``rig-iio`` with the rig's port names.

The pass starts when the implement first commands (an ISOBUS hitch command received, or the DAC
written), so a run's pass starts at the field's start as a sim run's does, with the same field and
seed; until then the tractor stands and the sensors report it standing. Faults are injected on a
schedule (:mod:`.faults`), timed from the pass start.
"""

from __future__ import annotations

import datetime as _dt
import itertools
import os
import threading
import time
from pathlib import Path

import can
import numpy as np

from ...errors import ConfigError
from .devices import CanSensorModule, IioTree, NmeaPort, format_vtg
from .faults import Injection
from .settings import HITCH_INPUTS
from .slcan import SlcanAdapter

__all__ = ["Rig", "HITCH_INPUTS"]

_channels = itertools.count()


class _TwinHitch:
    """The twin's hitch as the simulated ECU's hitch model: its state is the twin's hitch position."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.params = rig.machine.hitch

    def initial_state(self, batch: int) -> np.ndarray:
        return np.full((batch, 1), self.rig.hitch_position_v)

    def step(self, state, u, dt):  # the twin moves the hitch; the ECU only reads where it is
        return np.full_like(np.asarray(state, float), self.rig.hitch_position_v), None


def write_preset(kind: str, template: str, path: Path, overrides: dict[str, dict[str, object]]) -> Path:
    """Write a copy of the ``kind`` preset ``template`` to ``path`` with ``overrides`` ({section: {key: value}},
    sections dotted as in the file); the example DBC of a sensors preset is named by its full path."""
    from ...config import read_preset  # noqa: PLC0415
    from ..sources.settings import example_dbc_path, preset_entry  # noqa: PLC0415

    table, where = read_preset(kind, template)
    lines = [f"# Written by subsoil rig from the {kind} preset {where}, with the rig's ports and paths filled in.", ""]

    def section(name: str, entries: dict) -> None:
        subs = {k: v for k, v in entries.items() if isinstance(v, dict) and "value" not in v}
        keys = {k: v for k, v in entries.items() if k not in subs}
        if keys:
            lines.append(f"[{name}]")
            for key, entry in keys.items():
                value = overrides.get(name, {}).get(key, entry["value"])
                if kind == "sensors" and (name, key, value) == ("can", "dbc", "example"):
                    value = str(example_dbc_path())
                lines.append(preset_entry(key, value, entry.get("unit", ""), entry.get("source", "assumed"),
                                          entry.get("note", "")))
            lines.append("")
        for sub, sub_entries in subs.items():
            section(f"{name}.{sub}", sub_entries)

    for name, entries in table.items():
        section(name, entries)
    path.write_text("\n".join(lines))
    return path


class Rig:
    """The rig (module docstring). Start with :meth:`start`, end with :meth:`close` (idempotent).

    Parameters
    ----------
    settings : RigSettings
    realtime : RealtimeSettings
        ``[isobus]`` (the ECU), ``[analog]`` (the DAC), ``[sim]`` (GNSS), ``[loop]`` (the depth the
        tine starts at).
    machine : Machine
    workdir : Path
        Where the IIO tree and the run's sensors presets go.
    duration_s : float
        How long the rig runs (s).
    pass_s : float, optional
        The pass (s at the preset speed) the twin's field is drawn for, as ``subsoil run --backend sim
        --duration`` draws it (default ``duration_s``); at its end the tractor stops.
    seed : int
        The twin's field and the GNSS noise (as the sim backend seeds them).
    hitch_input : str
        ``isobus`` (the ECU's set point drives the hitch) or ``analog`` (the DAC's output).
    injections : sequence of Injection
    realtime_preset : str
        Name or path of ``realtime`` (the run's copy, :meth:`info`, is written from it).
    """

    def __init__(self, settings, realtime, machine, *, workdir: Path, duration_s: float, seed: int,
                 hitch_input: str = "isobus", injections: tuple[Injection, ...] = (),
                 realtime_preset: str = "default", pass_s: float | None = None) -> None:
        from ...plant.field import load_field  # noqa: PLC0415
        from ...sim.twin import Twin  # noqa: PLC0415
        from ..sim import SimGnss, pass_length_m  # noqa: PLC0415
        from ..sources import load_sensors  # noqa: PLC0415
        from ..tractor_ecu import TractorEcuSimulator  # noqa: PLC0415

        if hitch_input not in HITCH_INPUTS:
            raise ConfigError(f"hitch input must be one of {', '.join(HITCH_INPUTS)}, got {hitch_input!r}")
        self.settings, self.realtime, self.machine = settings, realtime, machine
        self.workdir, self.duration_s, self.seed = Path(workdir), float(duration_s), int(seed)
        self.hitch_input, self.injections = hitch_input, tuple(injections)
        tw = settings.twin
        self.period_s = 1.0 / tw.step_rate
        # the field a sim run of pass_s draws (same seed, same length): a run on the rig drives that field
        self.pass_s = self.duration_s if pass_s is None else float(pass_s)
        self.twin = Twin(machine, load_field(tw.field), speed_m_s=tw.speed,
                         length_m=pass_length_m(tw.speed, self.pass_s, realtime.loop.rate), seed=self.seed,
                         setpoint_depth_m=realtime.loop.setpoint_depth)
        steps = self.period_s / self.twin.dt
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ConfigError(f"rig step_rate {tw.step_rate:g} Hz is not a whole number of the twin's "
                              f"{self.twin.dt:g} s plant steps")
        self.readings = self.twin.readings()
        self.hitch_position_v = float(self.readings.hitch_position_v[0])
        self.can_sensors = load_sensors(settings.can.sensors)
        self.iio_sensors = load_sensors(settings.iio.sensors)
        for inj in self.injections:
            if inj.channel and not (self.can_sensors.channel(inj.channel) or self.iio_sensors.channel(inj.channel)):
                raise ConfigError(f"--inject {inj.text!r}: the rig has no channel '{inj.channel}'")
        self.start_utc = _dt.datetime.now(_dt.timezone.utc)
        self.gnss = SimGnss(realtime.sim, self.start_utc, tw.speed, self.seed)
        self._opened: list = []
        try:
            channel = f"subsoil-rig-{os.getpid()}-{next(_channels)}"
            self.adapter = self._keep(SlcanAdapter(can.Bus(interface="virtual", channel=channel),
                                                   bus_bitrate=settings.can.bitrate), "close")
            self.ecu = self._keep(TractorEcuSimulator(_TwinHitch(self), realtime.isobus,
                                                      can.Bus(interface="virtual", channel=channel)), "stop")
            self.module = self._keep(CanSensorModule(self.can_sensors, can.Bus(interface="virtual", channel=channel),
                                                     period_s=self.period_s), "close")
            a = realtime.analog
            self.iio = IioTree(self.workdir / "iio", self.iio_sensors, settings.iio, dac_name=a.device,
                               dac_channel=a.channel,
                               dac_initial_v=a.offset + a.volts_per_command_volt * machine.hitch.v_nominal)
            self._dac_mtime = self.iio.dac_raw.stat().st_mtime_ns
            self.nmea = self._keep(NmeaPort(), "close")
        except BaseException:
            self._close_opened()
            raise
        self.presets = {
            "isobus": write_preset("sensors", settings.can.sensors, self.workdir / "rig-can-sensors.toml",
                                   {"can": {"channel": self.adapter.path}, "gnss": {"port": self.nmea.path}}),
            "analog": write_preset("sensors", settings.iio.sensors, self.workdir / "rig-iio-sensors.toml",
                                   {"iio": {"root": str(self.iio.root)}, "gnss": {"port": self.nmea.path}}),
            # the run's realtime preset: the rig's own, with the DAC in the rig's IIO tree
            "realtime": write_preset("realtime", realtime_preset, self.workdir / "rig-realtime.toml",
                                     {"analog": {"root": str(self.iio.root)}}),
        }
        self.started_at: float | None = None  # monotonic time the pass started
        self.events: list[dict] = []
        self.dac_log: list[tuple[float, float]] = []  # (monotonic time, command V) when it changed
        self.truth: list[tuple[float, float]] = []  # (pass time, true working depth m) each step
        self.overruns = 0
        self._fault_state: dict[str, str] = {}
        self._body_start = float(self.readings.body_height_m[0])
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="rig-twin", daemon=True)

    def _keep(self, thing, close: str):
        self._opened.append(getattr(thing, close))
        return thing

    def _close_opened(self) -> None:
        for close in reversed(self._opened):
            try:
                close()
            except Exception:  # noqa: BLE001 (closing everything else matters more)
                pass
        self._opened.clear()

    # --- what a user connects to ------------------------------------------------------------------
    def info(self) -> dict:
        """Ports, IIO root, the sensors presets and the commands to connect (JSON-able)."""
        can_preset, iio_preset, rt_preset = (str(self.presets[k]) for k in ("isobus", "analog", "realtime"))
        return {
            "pid": os.getpid(),
            "slcan": self.adapter.path,
            "nmea": self.nmea.path,
            "iio_root": str(self.iio.root),
            "sensors": {"isobus": can_preset, "analog": iio_preset},
            "realtime": rt_preset,
            "hitch_input": self.hitch_input,
            "field": self.settings.twin.field,
            "speed_m_s": self.settings.twin.speed,
            "seed": self.seed,
            "duration_s": self.duration_s,
            "pass_s": self.pass_s,
            "injections": [i.text for i in self.injections],
            "run": {
                "isobus": f"subsoil run --backend isobus --interface slcan --channel {self.adapter.path} "
                          f"--sensors {can_preset} --realtime {rt_preset}",
                "analog": f"subsoil run --backend analog --sensors {iio_preset} --realtime {rt_preset}",
            },
        }

    def record(self) -> dict:
        """What happened (monotonic times, s): pass start, faults, hitch commands received, DAC outputs, and
        the twin's true working depth at each step (pass time, m), which no sensor of a run reports."""
        return {"started_at": self.started_at, "events": list(self.events),
                "ecu_commands": [list(c) for c in self.ecu.commands], "ecu_command_sources": list(self.ecu.command_sources),
                "dac_commands": [list(c) for c in self.dac_log],
                "overruns": self.overruns, "twin_x_m": float(self.twin.x_tine),
                "depth_true": [list(p) for p in self.truth],
                "slcan": {"to_bus": self.adapter.to_bus, "from_bus": self.adapter.from_bus,
                          "errors": self.adapter.errors, "dropped": self.adapter.dropped},
                "nmea_written": self.nmea.written}

    # --- running ----------------------------------------------------------------------------------
    def start(self) -> Rig:
        self.ecu.start()
        self.module.start()
        self._t0 = time.monotonic()
        self._publish(0.0)
        self._thread.start()
        return self

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the rig's duration is over or :meth:`stop`; True if it ended."""
        return self._done.wait(timeout_s)

    def stop(self) -> None:
        self._stop.set()

    def _command_v(self) -> float:
        if self.hitch_input == "isobus":
            return self.ecu.set_point_v
        a = self.realtime.analog
        return (self.iio.dac_volts() - a.offset) / a.volts_per_command_volt

    def _commanded_yet(self) -> bool:
        if self.hitch_input == "isobus":
            return bool(self.ecu.commands)
        return self.iio.dac_raw.stat().st_mtime_ns != self._dac_mtime

    def _run(self) -> None:
        T = self.period_s
        k = 0
        try:
            while not self._stop.is_set():
                deadline = self._t0 + k * T
                delay = deadline - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    break
                now = time.monotonic()
                if now - self._t0 >= self.duration_s:
                    break
                nxt = max(k + 1, int((now - self._t0) / T) + 1)
                if nxt > k + 1:
                    self.overruns += 1
                self._tick(now, (nxt - k) * T)
                k = nxt
        finally:
            self._done.set()

    def _tick(self, now: float, step_s: float) -> None:
        if self.started_at is None and (not self.settings.twin.start_on_command or self._commanded_yet()):
            self.started_at = now
            self.events.append({"t": now, "event": "pass started"})
        cmd = self._command_v()
        if self.hitch_input == "analog" and (not self.dac_log or self.dac_log[-1][1] != cmd):
            self.dac_log.append((now, cmd))
        if self.started_at is not None and self.twin.x_tine <= self.twin.length:
            self.readings = self.twin.advance(np.array([cmd]), step_s)
            self.hitch_position_v = float(self.readings.hitch_position_v[0])
            self.truth.append((float(self.readings.t_s), float(self.readings.depth_true_m[0])))
        self._inject(now)
        self._publish(now - self._t0)

    def _publish(self, t_rig: float) -> None:
        from ..sim import channel_values  # noqa: PLC0415

        values = channel_values(self.readings)
        self.module.update(values)
        self.iio.update(values)
        twin, speed = self.twin, self.settings.twin.speed
        t_pass = None if self.started_at is None else self.started_at - self._t0
        x_now = float(self.readings.x_m[0])

        def x_of_t(t: float) -> float:  # standing until the pass starts, then at the twin's speed
            return x_now if t_pass is None else x_now - speed * (t_rig - max(t, t_pass))
        moving = t_pass is not None and twin.x_tine <= twin.length
        motion = float(self.readings.body_height_m[0]) - self._body_start  # the antenna rides the tractor
        sentences = []
        for s in self.gnss.sentences(t_rig, x_of_t, motion):
            sentences.append(s)
            if s[3:6] == "RMC":
                sentences.append(format_vtg(speed if moving else 0.0, self.realtime.sim.heading))
        self.nmea.write(sentences)

    # --- faults -----------------------------------------------------------------------------------
    def _inject(self, now: float) -> None:
        if self.started_at is None:
            return
        t = now - self.started_at
        for inj in self.injections:
            state = self._fault_state.get(inj.text, "pending")
            if state == "pending" and t >= inj.start_s:
                if inj.kind == "claim-loss":
                    try:
                        self.ecu.claim_contending()
                    except RuntimeError as exc:  # nobody has claimed an address to contend for
                        self._fault_state[inj.text] = "done"
                        self.events.append({"t": now, "event": "failed", "fault": inj.text, "why": str(exc)})
                        continue
                    self._fault_state[inj.text] = "done"
                else:
                    self._apply(inj, True)
                    self._fault_state[inj.text] = "on"
                self.events.append({"t": now, "event": "on", "fault": inj.text})
            elif state == "on" and t >= inj.end_s:
                self._apply(inj, False)
                self._fault_state[inj.text] = "done"
                self.events.append({"t": now, "event": "off", "fault": inj.text})

    def _apply(self, inj: Injection, on: bool) -> None:
        ch = inj.channel
        if inj.kind == "silent-bus":
            self.ecu.silence(on)
            self.module.silence(on)
        elif inj.kind == "gnss-dropout":
            self.nmea.drop(on)
        elif inj.kind == "stale":
            if self.can_sensors.channel(ch) and self.can_sensors.channel(ch).source == "can":
                self.module.pause(ch, on)
            if self.iio_sensors.channel(ch) and self.iio_sensors.channel(ch).source == "iio":
                self.iio.freeze(ch, on)
        elif inj.kind == "nan":
            if self.can_sensors.channel(ch) and self.can_sensors.channel(ch).source == "can":
                self.module.set_nan(ch, on)
            if self.iio_sensors.channel(ch) and self.iio_sensors.channel(ch).source == "iio":
                self.iio.set_nan(ch, on)

    # --- end ----------------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the twin and every device (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._close_opened()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
