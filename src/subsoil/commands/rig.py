"""``subsoil rig``: a hardware-in-the-loop rig, the twin in real time behind a tractor's interfaces.

It prints where to connect (an slcan port, an NMEA port, an IIO directory, the sensors presets and
the ``subsoil run`` commands that use them), writes the same to ``--info FILE`` as JSON, and runs for
``--duration`` or until Ctrl-C / SIGTERM, then cleans up. Faults are injected with ``--inject``.

Examples::

    subsoil rig --duration 120 --info rig.json                        # then, in another terminal:
    subsoil run --backend isobus --interface slcan --channel /dev/pts/5 --sensors /tmp/.../rig-can-sensors.toml
    subsoil rig --hitch analog --inject nan:lvdt@25:1 --inject gnss-dropout@15:3
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path

from ._common import add_json, add_preset, check_positive, progress, seed_number

#: How long the rig runs when no --duration is given (s).
DEFAULT_RIG_DURATION_S = 600.0


def register(sub) -> None:
    from ..hardware.rig.faults import KINDS  # noqa: PLC0415
    from ..hardware.rig.settings import HITCH_INPUTS  # noqa: PLC0415

    p = sub.add_parser("rig", help="hardware-in-the-loop rig: the twin in real time behind slcan, NMEA and IIO")
    p.add_argument("--hitch", choices=HITCH_INPUTS, default="isobus",
                   help="what drives the twin's hitch: the ISOBUS hitch command (default) or the IIO DAC "
                        "(subsoil run --backend analog)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help=f"how long the rig runs (default {DEFAULT_RIG_DURATION_S:g} s; Ctrl-C ends it earlier)")
    p.add_argument("--pass", dest="pass_s", type=float, default=None, metavar="S",
                   help="the pass the twin's field is drawn for, in seconds at the preset speed (default --duration): "
                        "with the same --seed, the field 'subsoil run --backend sim --duration S' drives")
    p.add_argument("--seed", type=seed_number, default=None, help="the twin's field and GNSS noise (default fresh)")
    p.add_argument("--inject", action="append", default=[], metavar="KIND[:CHANNEL]@START[:DURATION]",
                   help=f"a fault, seconds into the pass (repeatable); kinds: {', '.join(KINDS)}, "
                        f"e.g. silent-bus@20:5, stale:draught@10:2, claim-loss@30, nan:lvdt@25:1")
    p.add_argument("--info", default=None, metavar="FILE",
                   help="write the ports, IIO root and sensors presets as JSON here (and what happened, at the end)")
    p.add_argument("--dir", default=None, metavar="DIR",
                   help="where the IIO tree and the run's sensors presets go (default a temporary folder, removed)")
    p.add_argument("--rig", default="default", metavar="NAME|FILE", help="rig preset (the pass, the devices)")
    p.add_argument("--realtime", default="default", metavar="NAME|FILE",
                   help="realtime preset (tractor ECU, DAC, GNSS pass)")
    add_preset(p)
    add_json(p)
    p.set_defaults(func=run)


def _write_json(path: Path, obj: dict) -> None:
    # whole or not at all: a reader polling the file never sees half of it
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


def run(args) -> int:
    from ..errors import ConfigError  # noqa: PLC0415
    from ..hardware.rig.faults import parse_injection  # noqa: PLC0415
    from ..hardware.rig.rig import Rig  # noqa: PLC0415
    from ..hardware.rig.settings import load_rig  # noqa: PLC0415
    from ..hardware.settings import load_realtime  # noqa: PLC0415
    from ..machine import load_machine  # noqa: PLC0415
    from ..sim.trials import fresh_seed  # noqa: PLC0415

    check_positive("--duration", args.duration, "s", error=ConfigError)
    check_positive("--pass", args.pass_s, "s", error=ConfigError)
    injections = tuple(parse_injection(s) for s in args.inject)
    settings, rt, machine = load_rig(args.rig), load_realtime(args.realtime), load_machine(args.preset)
    info_path = Path(args.info) if args.info else None
    if info_path is not None and info_path.is_dir():
        raise ConfigError(f"--info {info_path}: is a directory, expected a JSON file name")
    seed = fresh_seed(args.seed)
    duration = args.duration or DEFAULT_RIG_DURATION_S
    with contextlib.ExitStack() as stack:
        if args.dir:
            workdir = Path(args.dir)
            workdir.mkdir(parents=True, exist_ok=True)
        else:
            workdir = Path(tempfile.mkdtemp(prefix="subsoil-rig-"))
            stack.callback(shutil.rmtree, workdir, ignore_errors=True)
        progress(args, f"subsoil rig: building the twin ({settings.twin.field}, "
                       f"{settings.twin.speed * (args.pass_s or duration):.0f} m, seed {seed})")
        rig = stack.enter_context(Rig(settings, rt, machine, workdir=workdir, duration_s=duration, seed=seed,
                                      hitch_input=args.hitch, injections=injections,
                                      realtime_preset=args.realtime, pass_s=args.pass_s))
        interrupted = threading.Event()
        if threading.current_thread() is threading.main_thread():
            def _on_signal(signum, frame):
                interrupted.set()
                rig.stop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                stack.callback(signal.signal, sig, signal.signal(sig, _on_signal))
        rig.start()
        info = rig.info()
        if info_path is not None:
            _write_json(info_path, info)
        if args.json:
            print(json.dumps(info, indent=2), flush=True)
        else:
            print(_text(info), flush=True)
        rig.wait()
        record = rig.record()
        rig.close()
        if info_path is not None:
            _write_json(info_path, {**info, "record": record, "interrupted": interrupted.is_set()})
    progress(args, f"subsoil rig: stopped ({'interrupted' if interrupted.is_set() else 'duration over'}); "
                   f"{len(record['ecu_commands'])} hitch commands received, {record['overruns']} late steps")
    return 130 if interrupted.is_set() else 0


def _text(info: dict) -> str:
    lines = [f"subsoil rig (pid {info['pid']}): {info['field']} at {info['speed_m_s']:g} m/s, seed {info['seed']}, "
             f"hitch from {info['hitch_input']}, up to {info['duration_s']:g} s",
             f"  slcan adapter (ISOBUS + CAN sensor module): {info['slcan']}",
             f"  NMEA (GGA, RMC, VTG): {info['nmea']}",
             f"  IIO devices: {info['iio_root']}",
             f"  sensors presets: {info['sensors']['isobus']} (isobus), {info['sensors']['analog']} (analog)",
             f"  realtime preset (the DAC in the IIO tree): {info['realtime']}",
             "  connect with:",
             f"    {info['run']['isobus']}",
             f"    {info['run']['analog']}  (with subsoil rig --hitch analog)"]
    if info["injections"]:
        lines.append(f"  faults: {', '.join(info['injections'])}")
    return "\n".join(lines)
