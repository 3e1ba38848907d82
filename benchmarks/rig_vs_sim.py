"""The HIL rig against the sim backend: the same controller, field and seed, 60 s at 30 Hz.

For each hardware backend (``isobus`` over the rig's slcan adapter, ``analog`` through its IIO DAC) a
``subsoil rig`` process serves the twin and ``subsoil run`` drives it in real time; ``subsoil run
--backend sim --fast`` drives the same twin (field, seed, speed) on a virtual clock, as the same
machine: for ``isobus`` a tractor commanded over ISOBUS (``--command-link isobus``: the hitch command
message every 100 ms in 0.4 % steps) whose sensors come from the rig's CAN sensor module
(``--sensor-link can --sensors rig-can``: 20 ms frames in the DBC's steps, held in between), for
``analog`` an analogue valve with its sensors read directly. The sim with the command link alone
(``sim-isobus``) is run too, so the sensor link's own share shows. The depth figures
(range, robust range and SD of the measured depth after the settling time, ``sim/metrics.py``) must
agree within 10 %; each log is then mapped with ``subsoil map`` (GeoTIFF and GeoPackage). The
``isobus`` rig is also shown against the direct sim run: the difference the message itself makes.

    .venv/bin/python benchmarks/rig_vs_sim.py [--duration 60] [--seed 11] [--controller pidf]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from subsoil.runlog import RunLogReader
from subsoil.sim.metrics import depth_metrics
from subsoil.sim.settings import load_sim_settings

FIGURES = ("range_m", "robust_range_m", "std_m")
#: The sim runs: name -> (--command-link, --sensor-link).
SIMS = {"sim": ("direct", "direct"), "sim-isobus": ("isobus", "direct"), "sim-isobus-can": ("isobus", "can")}
#: The sim run of the same machine as each rig backend.
SIM_OF = {"isobus": "sim-isobus-can", "analog": "sim"}


def cli(*argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "subsoil.cli", *argv], capture_output=True, text=True, timeout=timeout)


def _metrics(depth: np.ndarray, rate: float) -> dict:
    s = load_sim_settings()
    d = depth[np.isfinite(depth)]
    m = depth_metrics(d[None, :], rate, skip_s=s.settle_time, f_split=s.band_split, order=s.band_split_order)
    return {k: float(getattr(m, k)[0]) for k in FIGURES}


def figures(log: Path, truth: np.ndarray | None = None, truth_rate: float | None = None) -> dict:
    """Metrics of the measured depth (the log) and of the true depth (the sim log's, or the rig's record)."""
    with RunLogReader(log) as r:
        c = r.cycles()
        rate = r.meta["metadata"]["rate_hz"]
    out = {"measured": _metrics(c["depth_measured_m"], rate)}
    if truth is None:
        truth, truth_rate = c["depth_true_m"], rate
    out["true"] = _metrics(truth, truth_rate)
    d = c["depth_measured_m"]
    out.update(cycles=int(c["t_s"].size), auto=float(np.mean(c["mode"] == "auto")), mean_m=float(np.nanmean(d)))
    return out


def on_rig(tmp: Path, backend: str, args) -> tuple[Path, np.ndarray]:
    info_path = tmp / f"rig-{backend}.json"
    rig = subprocess.Popen([sys.executable, "-m", "subsoil.cli", "rig", "--hitch", backend, "--seed", str(args.seed),
                            "--duration", str(args.duration + 60), "--pass", str(args.duration), "--info", str(info_path), "--dir",
                            str(tmp / f"rig-{backend}")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        while not info_path.exists():
            if rig.poll() is not None:
                raise SystemExit(f"rig did not start: {rig.stderr.read()}")
            time.sleep(0.1)
        info = json.loads(info_path.read_text())
        log = tmp / f"{backend}.sqlite"
        conn = (["--interface", "slcan", "--channel", info["slcan"], "--sensors", info["sensors"]["isobus"]]
                if backend == "isobus" else ["--sensors", info["sensors"]["analog"]])
        out = cli("run", "--backend", backend, *conn, "--realtime", info["realtime"], "--controller", args.controller,
                  "--duration", str(args.duration), "--log", str(log), "--json")
        if out.returncode != 0:
            raise SystemExit(f"run on the rig ({backend}) failed: {out.stderr}")
        summary = json.loads(out.stdout)
        print(f"{backend}: {summary['cycles']} cycles, {summary['overruns']} overruns, jitter p99 "
              f"{summary['jitter_p99_ms']:.2f} ms, faults {[f['kind'] for f in summary['faults']]}")
    finally:
        rig.send_signal(signal.SIGTERM)
        rig.communicate(timeout=60)
    record = json.loads(info_path.read_text())["record"]
    truth = np.array(record["depth_true"], float)
    truth = truth[truth[:, 0] <= args.duration]  # the run's length of the pass
    print(f"{backend}: rig stepped {len(truth)} times, {record['overruns']} late steps")
    return log, truth[:, 1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--controller", default="pidf")
    p.add_argument("--backends", nargs="+", default=["isobus", "analog"], choices=["isobus", "analog"])
    p.add_argument("--keep", default=None, metavar="DIR", help="keep the logs and rig records here")
    args = p.parse_args()
    # the box may be shared: the load the runs had is part of the figures
    began, load_before = _dt.datetime.now(_dt.timezone.utc), os.getloadavg()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(args.keep or d)
        tmp.mkdir(parents=True, exist_ok=True)
        from subsoil.hardware.rig.settings import load_rig

        rig = load_rig()
        step_rate = rig.twin.step_rate
        logs = {}
        for name, (command_link, sensor_link) in SIMS.items():
            logs[name] = tmp / f"{name}.sqlite"
            # the sensor module the rig emulates: its sensors preset's CAN channels
            sensors = ["--sensors", rig.can.sensors] if sensor_link == "can" else []
            out = cli("run", "--fast", "--seed", str(args.seed), "--controller", args.controller, "--duration",
                      str(args.duration), "--command-link", command_link, "--sensor-link", sensor_link, *sensors,
                      "--log", str(logs[name]), "--json")
            if out.returncode != 0:
                raise SystemExit(out.stderr)
        rigs = {b: on_rig(tmp, b, args) for b in args.backends}
        figs = {name: figures(log) for name, log in logs.items()}
        figs.update({b: figures(log, truth, step_rate) for b, (log, truth) in rigs.items()})
        logs.update({b: log for b, (log, _) in rigs.items()})
        print(f"\n{args.duration:g} s, {args.controller}, field-a, seed {args.seed}; depth after the settling time")
        ok = True
        for which in ("measured", "true"):
            print(f"{which} depth:")
            print(f"  {'backend':<14} {'cycles':>6} {'auto':>5} " + " ".join(f"{k[:-2]:>12}" for k in FIGURES)
                  + "   ratio to its sim (range, robust, sd)   ratio to the direct sim")
            for name, f in figs.items():
                m = f[which]
                ratios = {ref: [m[k] / figs[ref][which][k] for k in FIGURES] for ref in (SIM_OF.get(name, name), "sim")}
                ok &= name not in SIM_OF or all(abs(r - 1) <= 0.10 for r in ratios[SIM_OF[name]])
                own = ", ".join(f"{r:.3f}" for r in ratios[SIM_OF.get(name, name)]) if name in SIM_OF else "-"
                print(f"  {name:<14} {f['cycles']:>6} {f['auto']:>5.2f} " + " ".join(f"{m[k] * 1e3:>9.2f} mm" for k in FIGURES)
                      + f"   {own:<37}  " + ", ".join(f"{r:.3f}" for r in ratios["sim"]))
        for name, log in logs.items():
            out = cli("map", str(log), "--out", str(tmp / f"map-{name}"), "--json")
            files = sorted(p.name for p in (tmp / f"map-{name}").iterdir()) if out.returncode == 0 else out.stderr.strip()
            print(f"map {name}: {files}")
        print(f"{began:%Y-%m-%d %H:%M}-{_dt.datetime.now(_dt.timezone.utc):%H:%M} UTC; load average (1, 5, 15 min) "
              f"{', '.join(f'{x:.2f}' for x in load_before)} before, {', '.join(f'{x:.2f}' for x in os.getloadavg())} after")
        print("each rig backend within 10 % of the sim backend of the same machine:", "yes" if ok else "NO")


if __name__ == "__main__":
    main()
