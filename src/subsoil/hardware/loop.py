"""The fixed-rate real-time loop: read, convert, check, control, write, log.

Scheduling uses absolute deadlines ``t_k = start + k T`` (never ``last + T``), so timing errors do
not accumulate: after N cycles the loop is at ``N T`` however late single wake-ups were. Each wait
sleeps until ``busy_wait_s`` before the deadline and spins the rest, because ``time.sleep`` wakes
0.1-1 ms late on a general-purpose kernel. Jitter is the lateness of each wake-up; an *overrun* is
a cycle that was still busy at the next deadline: the missed slots are skipped (counted), never run
back to back, so the command rate stays bounded.

The controller (the :class:`~subsoil.controllers.base.Controller` protocol, all of it) gets the
nominal period ``T`` as ``dt`` (it was discretised for it) and the frame's ``saturated`` flag as
``saturated=`` (the anti-windup flag of :class:`subsoil.controllers.pid.PID`); out of auto it is put
in manual mode on the command that goes out, so it resumes without a jump.

Two saturations are told apart, in the supervisor and in the log: the frame's ``saturated`` is the
*hitch's* limit report (ISOBUS limit status, an end stop); ``command_saturated`` is the *controller's*
command at its own limits ``v_min``/``v_max`` this cycle. A controller that bang-bangs between 0 and
10 V leaves the first at 0 while the hitch never reaches a stop; the supervisor is told the second
with every command (its command watch makes a fault of a command pinned at a limit or limit-cycling).
The controller's named terms (``components``: a PID's P, I, D) of each command in auto are logged too.

A set-point provider (``setpoint_of``) may plan the set point's motion (a
:class:`~subsoil.controllers.feedforward.SetpointMotion`: depth, rate, acceleration); with a ``feedforward``
the loop turns it into the command that moves the hitch so (two-degree-of-freedom control) and hands it
to the controller as ``feedforward=``, so the controller's anti-windup sees it and its ``ff`` term is
logged. Without a provider or a feed-forward the controller is called as it always was.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..controllers.feedforward import SetpointMotion
from ..controllers.safety import SafetySupervisor, Verdict
from ..runlog.schema import TERM_COLUMNS
from .backend import Backend, SensorFrame
from .convert import DepthConversion

__all__ = ["ControlLoop", "LoopStats", "CycleRecord", "VirtualClock", "realtime_scheduling"]


@contextlib.contextmanager
def realtime_scheduling(priority: int):
    """Real-time scheduling of the calling thread while the block runs; yields what was granted.

    On Linux with permission (root or CAP_SYS_NICE) the thread gets ``SCHED_FIFO`` at ``priority``,
    so other processes no longer delay its wake-ups; threads it starts meanwhile (the ISOBUS sender)
    inherit it. Objects alive at entry are moved out of the garbage collector's reach
    (:func:`gc.freeze`) so a collection pass does not stall a cycle. Both are undone on exit. Never
    raises for lack of permission: it says so in the text it yields.
    """
    gc.freeze()
    before = None
    granted = "normal scheduling"
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            before = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            granted = f"SCHED_FIFO priority {priority}"
        except OSError as exc:
            before = None
            granted = f"normal scheduling (SCHED_FIFO refused: {exc.strerror or exc})"
    try:
        yield granted
    finally:
        if before is not None:
            os.sched_setscheduler(0, before[0], before[1])
        gc.unfreeze()


class VirtualClock:
    """A clock that only moves when slept on: runs the loop as fast as the computer can."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.now_s = float(start_s)

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            self.now_s += duration_s


@dataclass
class CycleRecord:
    """What one cycle did (also what the live display shows)."""

    k: int
    t_s: float
    mode: str
    depth_m: float
    setpoint_m: float
    command_v: float | None
    frame: SensorFrame
    verdict: Verdict
    #: the controller's command was at its limits (None: not in auto, the command was not the controller's)
    command_saturated: bool | None = None


@dataclass
class LoopStats:
    """Timing and outcome of a run."""

    period_s: float
    cycles: int = 0
    overruns: int = 0
    skipped: int = 0
    lateness_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    faults: list = field(default_factory=list)
    #: cycles in auto, and those of them whose command was at the controller's limits
    auto_cycles: int = 0
    command_saturated_cycles: int = 0

    def jitter_percentile_ms(self, q: float) -> float:
        """Percentile ``q`` (0-100) of wake-up lateness (ms); NaN before the first cycle."""
        return float(np.percentile(np.asarray(self.lateness_s) * 1e3, q)) if self.lateness_s else math.nan

    def summary(self) -> dict:
        lat = np.asarray(self.lateness_s) * 1e3
        comp = np.asarray(self.compute_s) * 1e3
        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "skipped_slots": self.skipped,
            "period_ms": self.period_s * 1e3,
            "jitter_p50_ms": float(np.percentile(lat, 50)) if lat.size else None,
            "jitter_p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
            "jitter_max_ms": float(lat.max()) if lat.size else None,
            "compute_p99_ms": float(np.percentile(comp, 99)) if comp.size else None,
            "auto_cycles": self.auto_cycles,
            "command_saturated_cycles": self.command_saturated_cycles,
            "faults": [{"kind": f.kind, "reason": f.reason, "t_s": f.t_s, "cleared_t_s": f.cleared_t_s}
                       for f in self.faults],
        }


class ControlLoop:
    """Run a controller against a backend at a fixed rate.

    Parameters
    ----------
    backend : Backend
    controller : Controller
        A run-time controller (:class:`~subsoil.controllers.base.Controller`: ``step(measurement,
        setpoint, dt, *, saturated=)`` returning volts, ``set_manual``, ``set_auto``, ``reset``).
    conversion : DepthConversion
        LVDT volts -> depth.
    supervisor : SafetySupervisor
    rate_hz, setpoint_m : float
        Control rate (Hz) and depth set point (m).
    log : RunLogWriter, optional
        Every cycle, fault and clearing is recorded.
    clock, sleep : callables
        Monotonic seconds and sleep; default :func:`time.monotonic` / :func:`time.sleep`. Pass a
        :class:`VirtualClock` and its ``sleep`` (with ``busy_wait_s=0``) to run faster than real time.
    busy_wait_s : float
        Final part of each wait spent spinning (s).
    on_cycle : callable, optional
        Called with each :class:`CycleRecord` (live display); keep it short.
    setpoint_of : callable, optional
        Called with each cycle's frame before the controller; returns that cycle's depth set point (m),
        or a :class:`~subsoil.controllers.feedforward.SetpointMotion` with its planned rate (a prescription
        followed by position: :class:`subsoil.prescription.follow.SetpointFollower`).
    feedforward : callable, optional
        :class:`~subsoil.controllers.feedforward.SetpointFeedForward`: the command (V) of a planned
        set-point motion, passed to the controller (one with ``accepts_feedforward``) each cycle the
        provider plans one.
    gc_slack_s, gc_full_every : float, int
        With ``gc_slack_s > 0`` Python's automatic garbage collection is off during the run (a
        collection pass at an arbitrary allocation can stall a cycle by tens of ms); instead the
        youngest generation is collected after a cycle that leaves at least ``gc_slack_s`` before the
        next deadline, and every generation every ``gc_full_every`` cycles (again only in slack).
        0 (the default) leaves the collector as it is.
    """

    def __init__(self, backend: Backend, controller, conversion: DepthConversion, supervisor: SafetySupervisor,
                 *, rate_hz: float, setpoint_m: float, log=None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, busy_wait_s: float = 0.0,
                 on_cycle: Callable[[CycleRecord], None] | None = None, gc_slack_s: float = 0.0,
                 gc_full_every: int = 300,
                 setpoint_of: Callable[[SensorFrame], float | SetpointMotion] | None = None,
                 feedforward: Callable[[SetpointMotion], float] | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate must be a positive number of Hz, got {rate_hz!r}")
        if feedforward is not None and not getattr(controller, "accepts_feedforward", False):
            raise ValueError(f"{type(controller).__name__} takes no set-point feed-forward")
        self.backend, self.controller, self.conversion = backend, controller, conversion
        self.supervisor, self.log = supervisor, log
        self.period_s = 1.0 / rate_hz
        self.setpoint_m = float(setpoint_m)
        self.clock, self.sleep, self.busy_wait_s = clock, sleep, float(busy_wait_s)
        self.on_cycle = on_cycle
        self.setpoint_of, self.feedforward = setpoint_of, feedforward
        self.gc_slack_s, self.gc_full_every = float(gc_slack_s), max(int(gc_full_every), 1)
        self._stop = threading.Event()
        self._was_auto = True
        self._hitch_fault: str | None = None
        self._faulty_channels: tuple[str, ...] = ()
        self.stats = LoopStats(self.period_s)

    def stop(self) -> None:
        """Ask the loop to end after the current cycle (thread- and signal-safe)."""
        self._stop.set()

    # --- timing -------------------------------------------------------------------------------
    def _wait_until(self, deadline: float) -> float:
        remaining = deadline - self.clock()
        if remaining > self.busy_wait_s:
            self.sleep(remaining - self.busy_wait_s)
        if self.busy_wait_s > 0:
            while self.clock() < deadline:
                pass
        return self.clock()

    # --- one cycle ----------------------------------------------------------------------------
    def _controller_mode(self, auto: bool, hold_v: float | None) -> None:
        # keep the controller bumpless: it tracks the command that goes out while not in auto
        c = self.controller
        if not auto and hold_v is not None:
            c.set_manual(hold_v)
        elif auto and not self._was_auto:
            c.set_auto()
        self._was_auto = auto

    def cycle(self, k: int) -> CycleRecord:
        """Run cycle ``k`` now: read, convert, check, control, write, log."""
        frame = self.backend.read()
        motion = None
        if self.setpoint_of is not None:  # a prescription: the set point by position, asked each cycle
            sp = self.setpoint_of(frame)
            if isinstance(sp, SetpointMotion):
                motion, sp = sp, sp.depth_m
            self.setpoint_m = float(sp)
        depth = self.conversion.depth_from_volts(frame.lvdt_v)
        verdict = self.supervisor.check(frame, depth)
        auto = verdict.mode == "auto"
        self._controller_mode(auto, verdict.command_v)
        kw = {"saturated": bool(frame.saturated)}
        if motion is not None and self.feedforward is not None:  # in every mode: manual tracks it too
            kw["feedforward"] = float(self.feedforward(motion))
        side, terms = None, None
        if auto:
            c = self.controller
            out = c.step(depth, self.setpoint_m, self.period_s, **kw)
            command = float(np.asarray(out, float).reshape(-1)[0])
            side = -1 if command <= c.v_min else (1 if command >= c.v_max else 0)  # limits are exact: clipped
            self.supervisor.accept(command, limit=side)
            terms = c.components()
            self.stats.auto_cycles += 1
            self.stats.command_saturated_cycles += side != 0
        else:
            # the controller tracks the command that goes out (set_manual above) while its input is
            # valid, so auto resumes without a jump; 'safe' sends nothing
            command = verdict.command_v
            if math.isfinite(depth) and command is not None:
                self.controller.step(depth, self.setpoint_m, self.period_s, **kw)
        self.backend.write(command)
        saturated = None if side is None else side != 0
        if self.log is not None:
            self._log(frame, depth, command, verdict, saturated, terms)
        self.stats.faults.extend(verdict.raised)
        rec = CycleRecord(k, frame.t_s, verdict.mode, depth, self.setpoint_m, command, frame, verdict, saturated)
        if self.on_cycle is not None:
            self.on_cycle(rec)
        return rec

    def _log(self, frame: SensorFrame, depth: float, command: float | None, verdict: Verdict,
             command_saturated: bool | None, terms: dict | None) -> None:
        log = self.log
        if frame.hitch_fault != self._hitch_fault:
            # the hitch channel's state changes are events, so a replay can repeat them
            log.event(frame.t_s, "hitch", frame.hitch_fault)
            self._hitch_fault = frame.hitch_fault
        faulty = tuple(ch for ch, _ in frame.channel_faults)
        if faulty != self._faulty_channels:
            # so are the sensor channels' (the reasons as first seen: the supervisor keeps those)
            log.event(frame.t_s, "sensors", [list(f) for f in frame.channel_faults])
            self._faulty_channels = faulty
        for s in frame.nmea:
            log.nmea(frame.t_s, s)
        for f in verdict.raised:
            f.log_id = log.fault(f.t_s, f.kind, f.reason)
        for f in verdict.cleared:
            if f.log_id is not None:
                log.fault_cleared(f.log_id, f.cleared_t_s)
        log.cycle(t_s=frame.t_s, mode=verdict.mode, setpoint_depth_m=self.setpoint_m, depth_measured_m=depth,
                  depth_true_m=frame.depth_true_m, lvdt_v=frame.lvdt_v, ultrasonic_m=frame.ultrasonic_m,
                  command_v=command, hitch_status_pct=frame.hitch_status_pct, draught_n=frame.draught_n,
                  moisture_pct=frame.moisture_pct, speed_m_s=frame.speed_m_s, saturated=int(frame.saturated),
                  frame_pitch_rad=frame.frame_pitch_rad, frame_heave_m=frame.frame_heave_m, fault=verdict.fault_text,
                  command_saturated=command_saturated,
                  **{col: float(np.asarray(terms[name], float).reshape(-1)[0])
                     for name, col in TERM_COLUMNS.items() if terms and name in terms})

    # --- the loop -----------------------------------------------------------------------------
    def run(self, *, duration_s: float | None = None, cycles: int | None = None) -> LoopStats:
        """Run until ``duration_s`` of schedule, ``cycles`` cycles, :meth:`stop`, or the backend ends.

        A backend ends the run by raising :class:`StopIteration` from ``read`` (a replay at its end).
        The command stops (``write(None)``) when the loop ends, however it ends.
        """
        n_max = math.inf if cycles is None else int(cycles)
        if duration_s is not None:
            n_max = min(n_max, int(round(duration_s / self.period_s)))
        T, st = self.period_s, self.stats
        managed_gc = self.gc_slack_s > 0 and gc.isenabled()
        if managed_gc:
            gc.disable()
        start = self.clock()
        k = 0
        try:
            while k < n_max and not self._stop.is_set():
                deadline = start + k * T
                woke = self._wait_until(deadline)
                st.lateness_s.append(max(woke - deadline, 0.0))
                try:
                    self.cycle(k)
                except StopIteration:
                    break
                st.cycles += 1
                done = self.clock()
                st.compute_s.append(done - woke)
                nxt = k + 1
                if done > start + nxt * T:  # still busy at the next deadline: skip the missed slots
                    st.overruns += 1
                    late_slots = int(math.floor((done - start) / T)) + 1
                    st.skipped += min(late_slots, n_max) - nxt  # slots of the run that never ran
                    nxt = late_slots
                elif managed_gc and start + nxt * T - done >= self.gc_slack_s:
                    gc.collect(2 if st.cycles % self.gc_full_every == 0 else 0)
                k = nxt
        finally:
            if managed_gc:
                gc.enable()
            try:
                self.backend.write(None)
            finally:
                if self.log is not None:
                    self.log.flush()
        return st
