"""The prescribed depth by position: the set point the real-time loop asks for each cycle.

:class:`SetpointFollower` is the loop's set-point provider (``ControlLoop(setpoint_of=...)``): called
with each cycle's :class:`~subsoil.hardware.backend.SensorFrame`, it returns the depth set point [m].

Position. The frame's NMEA sentences (pynmea2) give the fixes: GGA the position, RMC the course over
ground. Each fix is projected into the prescription's CRS (pyproj) and moved back along the course by
the antenna-to-tine distance; between fixes the tine is carried forward at the frame's speed, so the
set point moves every cycle, not every fix. Before the first fix the run's own set point holds.

Ramp. The set point moves at no more than the ramp rate ``r`` (a share of the hitch's max tool speed)
and reaches a deeper zone *at its edge*: at travel speed ``v`` a depth change ``dz`` needs ``dz v / r``
metres, so the target is the deepest prescribed depth ahead less what the ramp still covers::

    target = max over s in [0, L] of ( depth(tine + s * heading) - s * r / v )

with ``L`` the ramp length of the prescription's largest step (sampled every cycle's travel). The
rate-limited *plan* follows the target at rate ``r`` both ways: down early enough to be at depth at a
zone's start, up only after its end. Off every zone the target is the prescription's shallowest depth.

Shaped ramp (an S-curve). A linear ramp's corners are steps of the set point's rate, which a hitch with
poles at 1.4 and 3.7 rad/s cannot make; the feed-forward's acceleration term (below) would be an
impulse there. The set point is therefore the plan averaged over its last ``N`` cycles (a moving average,
i.e. the plan convolved with a box of ``N T`` seconds): its rate is ``(p[k] - p[k-N]) / (N T)``, within
``r`` since the plan's is; its acceleration ``(p'[k] - p'[k-N]) / (N T)`` is within ``2 r / (N T)``
(the bound is reached only when the plan turns from +r to -r, a zone shorter than the window; a single
ramp bends at half of it), so ``N = ceil(2 r / (a T))`` keeps it within the limit ``a``. The average
trails the plan by ``N - 1`` cycles, so the plan is made for the tine ``(N - 1) T`` seconds on: the
target holds the deepest depth over the next ``hold = v (N - 1) T`` metres and ramps only beyond it::

    target = max over s in [0, hold + L] of ( depth(tine + s * heading) - max(s - hold, 0) * r / v )

Every plan sample in the window then covers the tine's position: the set point is at the zone's depth
(exactly) from its edge to its end, the bend into a ramp starts ``hold`` metres before a linear ramp would,
and the bend out of it ends at the edge. ``N = 1`` (no acceleration limit) is the linear ramp.

Two-degree-of-freedom following. Each cycle's set point comes with its planned rate and acceleration
(:class:`~subsoil.controllers.feedforward.SetpointMotion`, backward differences of the set point), which
the loop turns into the command that moves the identified hitch along it (the inverse of ``GT(s)``,
:mod:`subsoil.controllers.feedforward`) and adds inside the PID's anti-windup. Why the whole inverse and
not a lead ``r / g_v`` alone, nor a PIDF with the derivative on the measurement: the PIDF on the
position-type hitch is a type-1 loop, so a ramp is followed with the steady lag ``r / (ki k_h)`` (11 mm at
0.075 m/s with the shipped PIDF; 10 mm measured on the twin), which a constant lead does not change (the
integrator must still ramp, and only an error ramps it) and the derivative's placement does not either;
the position term ``dz / k_h`` takes that ramp off the integrator. Measured on the twin's survey (one
prescription, its 10 lines, median): robust range (1-99 %) of the true depth less the set point over all
cycles 40.6 mm with the PIDF alone, 45.4 mm with its derivative on the measurement (the derivative on the
error helped: it sees the ramp), 35.3 mm with the feed-forward, the same with the shaped ramp at 0.1-0.4
m/s^2; measured depth less the set point while it is held 27.8, 27.6, 27.4 mm, and 26.9-27.0 mm with the
shaped ramp. The shaped ramp's limit is the largest of those (0.4 m/s^2): no worse, and its bend starts
least early (``hold`` 0.55 m at 1.5 m/s).

A prescription whose CRS is not the run's (the UTM zone of the run's positions, as
:mod:`subsoil.runlog.gnss` projects them) is refused, before the run for the sim backend and at the
first fix otherwise.
"""

from __future__ import annotations

import math
from array import array
from collections import deque

import numpy as np

from ..controllers.feedforward import SetpointMotion
from ..errors import DataError
from .outputs import ZoneSet

__all__ = ["SetpointFollower", "check_crs", "load_follower"]

_KNOTS = 1852.0 / 3600.0  # m/s per knot (RMC speed over ground)


def check_crs(zones: ZoneSet, run_crs) -> None:
    """Refuse a prescription whose CRS is not ``run_crs`` (one line, :class:`DataError`)."""
    if not zones.crs.equals(run_crs, ignore_axis_order=True):
        raise DataError(f"{zones.source}: the prescription is in {_name(zones.crs)}, the run's positions in "
                        f"{_name(run_crs)}; make the prescription from a map of this field")


def _name(crs) -> str:
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg else crs.name


class SetpointFollower:
    """Set point by position along a prescription (see module docstring).

    Parameters
    ----------
    zones : ZoneSet
        The prescription (:func:`~subsoil.prescription.outputs.read_prescription`).
    ramp_rate_m_s : float
        Fastest change of the set point [m/s].
    ramp_accel_m_s2 : float
        Largest acceleration of the set point [m/s^2] (``inf``: the ramp's rate changes at once).
    setpoint_m : float
        The run's set point, held until the first fix [m].
    antenna_to_tine_m : float
        GNSS antenna ahead of the tine along the course [m] (0 when the fixes are the tine's).
    rate_hz : float
        Loop rate [Hz]: one cycle's travel is the look-ahead's sample spacing.
    settle_s : float
        Cycles before this time are left out of the tracking figures [s].
    """

    def __init__(self, zones: ZoneSet, *, ramp_rate_m_s: float, setpoint_m: float, antenna_to_tine_m: float,
                 rate_hz: float, settle_s: float, ramp_accel_m_s2: float = math.inf) -> None:
        import shapely  # noqa: PLC0415

        if not zones.zones:
            raise DataError(f"{zones.source}: the prescription has no zone")
        self.zones, self.rate, self.period = zones, float(ramp_rate_m_s), 1.0 / float(rate_hz)
        self.antenna_to_tine, self.settle_s = float(antenna_to_tine_m), float(settle_s)
        self._geoms = [g for g, _ in zones.zones]
        for g in self._geoms:
            shapely.prepare(g)
        self._depths = zones.depths
        self.outside_m = float(self._depths.min())
        self._span = float(self._depths.max() - self.outside_m)
        self.accel_limit = float(ramp_accel_m_s2)
        if not self.accel_limit > 0:
            raise DataError(f"the set point's acceleration limit must be > 0 m/s^2, got {ramp_accel_m_s2!r}")
        # the shaping window: N cycles of the rate-limited plan averaged (module docstring)
        self.window = max(1, math.ceil(2.0 * self.rate / (self.accel_limit * self.period) - 1e-9))
        self._plan: deque[float] = deque(maxlen=self.window)
        self.motion = SetpointMotion(float(setpoint_m))
        self._fwd = None  # WGS 84 -> the prescription's CRS, made at the first fix
        self._fix = None  # (t_s, easting, northing) of the tine at the last fix
        self._course = None  # unit vector (east, north)
        self._started = False
        self.fixes = 0
        self._err_measured, self._err_true, self._steady = array("d"), array("d"), array("b")
        self._last_sp = math.nan

    @property
    def setpoint_m(self) -> float:
        """The set point of the last cycle [m] (its motion's depth)."""
        return self.motion.depth_m

    # --- the prescription ---------------------------------------------------------------------

    def depth_at(self, x, y) -> np.ndarray:
        """Prescribed depth [m] at points (the deepest zone holding each; the shallowest depth off them)."""
        import shapely  # noqa: PLC0415

        x, y = np.asarray(x, float), np.asarray(y, float)
        out = np.full(x.shape, self.outside_m)
        for g, d in zip(self._geoms, self._depths):
            out = np.where(shapely.contains_xy(g, x, y), np.maximum(out, d), out)
        return out

    def target(self, x: float, y: float, course: tuple[float, float], speed_m_s: float, hold_m: float = 0.0) -> float:
        """The ramp-aware target depth at the tine's ``(x, y)`` heading ``course`` at ``speed_m_s``: the
        deepest depth over the next ``hold_m`` [m], and beyond it the ramp's cone."""
        if not (speed_m_s > 0 and self._span > 0):
            return float(self.depth_at(np.array([x]), np.array([y]))[0])
        reach = self._span * speed_m_s / self.rate + hold_m  # ramp length of the largest step
        step = max(speed_m_s * self.period, reach / 1000)
        s = np.arange(0.0, reach + step, step)
        d = self.depth_at(x + s * course[0], y + s * course[1])
        # one sample of margin: the zone's edge lies up to a sample beyond the first one inside it
        return float(np.max(d - np.maximum(s - hold_m - step, 0.0) * self.rate / speed_m_s))

    # --- position -----------------------------------------------------------------------------
    def _read_fixes(self, frame) -> None:
        import pynmea2  # noqa: PLC0415

        for text in frame.nmea:
            try:
                msg = pynmea2.parse(text)
            except (pynmea2.ParseError, ValueError, AttributeError):
                continue
            kind = getattr(msg, "sentence_type", "")
            try:  # a garbled field skips the sentence (the CRS check below must not be swallowed with it)
                if kind == "RMC" and msg.status == "A" and msg.true_course not in (None, ""):
                    h = math.radians(float(msg.true_course))
                    self._course = (math.sin(h), math.cos(h))
                    continue
                fix = (float(msg.latitude), float(msg.longitude)) if (
                    kind == "GGA" and int(msg.gps_qual or 0) > 0 and msg.lat) else None
            except (TypeError, ValueError):
                continue
            if fix is not None:
                self._place(frame.t_s, *fix)

    def _place(self, t_s: float, lat: float, lon: float) -> None:
        from pyproj import Transformer  # noqa: PLC0415

        if self._fwd is None:
            from ..runlog.gnss import utm_crs  # noqa: PLC0415

            check_crs(self.zones, utm_crs(lat, lon))  # a backend without a known CRS: at its first fix
            self._fwd = Transformer.from_crs("EPSG:4326", self.zones.crs, always_xy=True)
        e, n = self._fwd.transform(lon, lat)
        if self._fix is not None and self._course is None:
            de, dn = e - self._fix[1], n - self._fix[2]
            if math.hypot(de, dn) > 0:
                self._course = (de / math.hypot(de, dn), dn / math.hypot(de, dn))
        c = self._course or (0.0, 0.0)
        self._fix = (float(t_s), e - self.antenna_to_tine * c[0], n - self.antenna_to_tine * c[1])
        self.fixes += 1

    def tine_position(self, t_s: float, speed_m_s: float) -> tuple[float, float] | None:
        """The tine's position now: the last fix carried forward along the course (None before a fix)."""
        if self._fix is None:
            return None
        c = self._course or (0.0, 0.0)
        ahead = speed_m_s * max(t_s - self._fix[0], 0.0)
        return self._fix[1] + ahead * c[0], self._fix[2] + ahead * c[1]

    # --- the loop's call ----------------------------------------------------------------------
    def __call__(self, frame) -> SetpointMotion:
        """The set point for this cycle's ``frame``, with its rate and acceleration (backward differences
        over the cycle: the plan's own, not the tine's)."""
        self._read_fixes(frame)
        speed = float(frame.speed_m_s) if math.isfinite(frame.speed_m_s) else 0.0
        pos = self.tine_position(frame.t_s, speed)
        if pos is None:
            return self.motion
        # the plan is for the tine (N - 1) cycles on: the window averages it over the travel until then
        hold = speed * (self.window - 1) * self.period
        goal = self.target(pos[0], pos[1], self._course or (0.0, 0.0), speed, hold)
        if not self._started:  # the tine goes in at the prescribed depth: no ramp from the run's set point
            self._plan.extend([goal] * self.window)
            self._started = True
            self.motion = SetpointMotion(goal)
            return self.motion
        step = self.rate * self.period
        last = self._plan[-1]
        self._plan.append(min(max(goal, last - step), last + step))
        lo, hi = min(self._plan), max(self._plan)
        # a held plan is the zone's depth exactly (a mean of equal numbers need not be)
        sp = lo if lo == hi else math.fsum(self._plan) / self.window
        rate = (sp - self.motion.depth_m) / self.period
        self.motion = SetpointMotion(sp, rate, (rate - self.motion.rate_m_s) / self.period)
        return self.motion

    # --- how well the tine followed -----------------------------------------------------------
    def record(self, rec) -> None:
        """Note a cycle's depth error against its set point (auto cycles after ``settle_s`` only)."""
        steady = math.isclose(rec.setpoint_m, self._last_sp, abs_tol=1e-12)
        self._last_sp = rec.setpoint_m
        if rec.mode != "auto" or rec.t_s < self.settle_s or not math.isfinite(rec.depth_m):
            return
        self._err_measured.append(rec.depth_m - rec.setpoint_m)
        true = getattr(rec.frame, "depth_true_m", math.nan)
        self._err_true.append(true - rec.setpoint_m if true is not None and math.isfinite(true) else math.nan)
        self._steady.append(int(steady))

    def report(self) -> dict:
        """The prescription followed: fixes used and the depth errors [m] (measured, and true where the
        backend knows it), over every auto cycle after the settling time and over those whose set point
        held still (inside a zone)."""
        steady = np.frombuffer(self._steady, np.int8).astype(bool)
        out = {"source": self.zones.source, "crs": _name(self.zones.crs), "zones": len(self._geoms),
               "depths_m": sorted(set(self._depths.tolist())), "ramp_rate_m_s": self.rate,
               "ramp_accel_m_s2": self.accel_limit if math.isfinite(self.accel_limit) else None, "fixes": self.fixes,
               "after_s": self.settle_s}
        for name, buf in (("measured", self._err_measured), ("true", self._err_true)):
            e = np.frombuffer(buf, float)
            out[f"error_{name}"] = {"all": _figures(e), "steady": _figures(e[steady])}
        return out


def _figures(e: np.ndarray) -> dict | None:
    e = e[np.isfinite(e)]
    if e.size < 2:
        return None
    lo, hi = np.percentile(e, [1, 99])
    return {"cycles": int(e.size), "range_m": float(e.max() - e.min()), "robust_range_m": float(hi - lo),
            "std_m": float(e.std()), "mean_m": float(e.mean()), "rms_m": float(np.sqrt(np.mean(e**2)))}


def load_follower(path, *, machine, setpoint_m: float, rate_hz: float, settle_s: float, fixes_at_tine: bool,
                  preset: str = "default") -> SetpointFollower:
    """The follower of the prescription at ``path`` for a run of ``machine``: ramp rate from the hitch's max
    tool speed and the prescription preset's ``ramp_fraction``; the antenna-to-tine distance from its
    ``[follow]`` section unless ``fixes_at_tine`` (the sim backend's fixes are the tine's place)."""
    from .outputs import read_prescription  # noqa: PLC0415
    from .settings import load_prescription_settings  # noqa: PLC0415

    s = load_prescription_settings(preset)
    ramp = s.smoothing.ramp_fraction * machine.hitch.max_tool_speed
    return SetpointFollower(read_prescription(path), ramp_rate_m_s=ramp, setpoint_m=setpoint_m,
                            antenna_to_tine_m=0.0 if fixes_at_tine else s.follow.antenna_to_tine,
                            rate_hz=rate_hz, settle_s=settle_s, ramp_accel_m_s2=s.follow.ramp_acceleration)
