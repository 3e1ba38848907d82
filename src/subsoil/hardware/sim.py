"""The ``sim`` backend: the digital twin (:class:`subsoil.sim.twin.Twin`) as the machine.

Each :meth:`SimBackend.write` holds the command for one control period of simulated time, so the loop
runs in real time with the real clock, or as fast as the computer can with a virtual clock. The
conversion the loop needs is the twin's own wheel calibration, so the loop measures depth exactly as
the simulator's controller path does. The twin has no hitch status: ``saturated`` is reported when
the hitch sits on an end stop. The pass ends (``StopIteration``) when the tine reaches its length.
With a :class:`SimGnss` the backend also emits NMEA GGA and RMC sentences of the tine's position on a
straight pass (the antenna offset is not modelled: the fixes and their altitude are of the tractor
body at the tine's place; the altitude does not follow the hitch's stroke), so a sim log exports to a GeoPackage like a
survey log does. With :class:`~subsoil.sensors.imu.FrameImuParams` (the machine's ``[frame_imu]``) it reports a frame IMU too: the
twin's frame pitch and the tine's height since the start, with the IMU's errors (one line of
:func:`~subsoil.sensors.imu.draw_frame_imu_errors`, drawn for the whole pass up front), so
``subsoil map`` can move the wheel's reading to the tine on a sim log as on a survey log.

The command reaches the twin's hitch at once, as a voltage to an analogue valve does (the paper's
tractor). With a ``command_link`` (:class:`~subsoil.hardware.isobus.HeldCommand`) the twin is a
tractor commanded over ISOBUS instead: the hitch gets a new set point only when the command message
goes out, every 100 ms, in the message's 0.4 % steps.

The sensors are read from the twin at each cycle, as wired to the computer. With a ``sensor_link``
(:class:`~subsoil.hardware.sources.can_module.HeldReadings`) the channels a sensors preset carries on
CAN come instead as that preset's sensor module sends them: sampled from the twin every DBC cycle time
(20 ms) from the start, in the DBC's steps, and held until the next frame, so a cycle reads values up to
a frame old; the twin's pass is the same number for number (it is only sampled between the cycles).
The values a module's channels take are the twin's (:func:`channel_values`), as the rig sends them (so a
frame pitch on CAN is the twin's, without the frame IMU's errors); the other readings (GNSS, a frame
IMU's heave, the hitch's end-stop report, a channel the preset does not put on CAN) stay direct. A CAN
channel the twin gives no module (frame heave), or not in the twin's unit (hitch position in %), is
refused (:data:`TWIN_CHANNEL_UNITS`).
"""

from __future__ import annotations

import datetime as _dt
import math

import numpy as np
from pyproj import Transformer

from .backend import SensorFrame
from .convert import DepthConversion

__all__ = ["SimBackend", "SimGnss", "TWIN_CHANNEL_UNITS", "channel_values", "pass_length_m"]


def pass_length_m(speed_m_s: float, duration_s: float, rate_hz: float) -> float:
    """The length of field a sim run of ``duration_s`` at ``speed_m_s`` is drawn for (m): a little longer
    than the run (two control periods at ``rate_hz``), so the duration, not the field, ends it. The HIL
    rig draws the same, so a run on the rig drives the field a sim run of that duration drives."""
    return speed_m_s * (duration_s + 2.0 / rate_hz)


#: The sensor channels the twin gives a sensor module: channel -> (unit, field of the twin's readings).
_MODULE_CHANNELS = {"lvdt": ("V", "lvdt_v"), "hitch_position": ("V", "hitch_position_v"),
                    "ultrasonic": ("m", "ultrasonic_m"), "draught": ("N", "draught_n"),
                    "moisture": ("%", "moisture_pct"), "frame_pitch": ("rad", "frame_pitch_rad")}
#: Their units (channel -> unit): the channels, and only those, a CAN sensor link of the twin carries.
TWIN_CHANNEL_UNITS = {name: unit for name, (unit, _) in _MODULE_CHANNELS.items()}


def channel_values(readings, i: int = 0) -> dict[str, float]:
    """Field ``i`` of the twin's ``readings`` as the sensor channels of a sensors preset (channel -> value
    in its unit, :data:`TWIN_CHANNEL_UNITS`): what a sensor module wired to the twin's sensors sends (the
    rig's devices and the sim's CAN link). The frame pitch is the twin's own, without a frame IMU's
    errors; the twin has no channel for the others (the rig's module sends them as not available, the
    sim's link refuses them)."""
    return {name: float(getattr(readings, field)[i]) for name, (_, field) in _MODULE_CHANNELS.items()}


class SimGnss:
    """RTK fixes of a straight pass: ``x`` m along ``heading`` from the origin, with noise, as NMEA.

    Parameters
    ----------
    settings : SimRunSettings
        ``gnss_rate``, ``gnss_noise``, ``origin_lat``, ``origin_lon``, ``heading``.
    start_utc : datetime
        UTC time of ``t = 0`` (the sentences carry time of day).
    speed_m_s : float
        Forward speed reported in RMC.
    seed : int
        The run's root seed: the positions' and the altitude's noise are its ``gnss`` and ``gnss
        altitude`` streams (:data:`subsoil.sim.rng.STREAMS`).
    """

    def __init__(self, settings, start_utc: _dt.datetime, speed_m_s: float, seed: int) -> None:
        from ..runlog.gnss import utm_crs  # noqa: PLC0415
        from ..sim.rng import generator  # noqa: PLC0415

        self.s, self.start, self.speed_m_s = settings, start_utc, float(speed_m_s)
        self.rng, self._alt_rng = generator("gnss", seed), generator("gnss altitude", seed)
        crs = utm_crs(settings.origin_lat, settings.origin_lon)
        self._fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self._inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
        self.e0, self.n0 = self._fwd.transform(settings.origin_lon, settings.origin_lat)
        h = math.radians(settings.heading)
        self._dir = (math.sin(h), math.cos(h))
        self._next = 0  # index of the next fix

    def sentences(self, t_s: float, x_of_t, motion_m: float = 0.0) -> tuple[str, ...]:
        """GGA + RMC of every fix due by ``t_s``; ``x_of_t(t)`` gives the distance travelled (m),
        ``motion_m`` the machine's vertical motion since the start (m, up), added to the altitude."""
        from ..compaction.nmea import format_gga, format_rmc  # noqa: PLC0415

        out = []
        period = 1.0 / self.s.gnss_rate
        while self._next * period <= t_s + 1e-9:
            t = self._next * period
            x = x_of_t(t)
            ne = self.rng.standard_normal(2) * self.s.gnss_noise
            alt = self.s.origin_altitude + motion_m + self.s.gnss_vertical_noise * self._alt_rng.standard_normal()
            e = self.e0 + x * self._dir[0] + ne[0]
            n = self.n0 + x * self._dir[1] + ne[1]
            lon, lat = self._inv.transform(e, n)
            when = self.start + _dt.timedelta(seconds=t)
            out.append(format_gga(when, lat, lon, altitude_m=alt))
            out.append(format_rmc(when, lat, lon, speed_m_s=self.speed_m_s, course_deg=self.s.heading))
            self._next += 1
        return tuple(out)


class SimBackend:
    """Drive ``twin`` (batch 1) one control period per command.

    Parameters
    ----------
    twin : Twin
    period_s : float
        Control period (s); a whole number of the twin's plant steps.
    command_link : HeldCommand, optional
        What the hitch holds of each command (module docstring); None: the command itself.
    sensor_link : HeldReadings, optional
        The sensor module's frames of the channels it carries (module docstring), made with the twin's
        plant step; None: every reading straight from the twin.
    """

    name = "sim"

    def __init__(self, twin, period_s: float, *, gnss: SimGnss | None = None, imu=None,
                 imu_rng: np.random.Generator | None = None, command_link=None, sensor_link=None) -> None:
        if twin.batch != 1:
            raise ValueError("the sim backend drives one field (batch=1)")
        steps = period_s / twin.dt
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            from ..errors import ConfigError  # noqa: PLC0415

            raise ConfigError(f"control period {period_s:g} s is not a whole number of the twin's "
                              f"{twin.dt:g} s plant steps (choose a rate that divides {1 / twin.dt:g} Hz)")
        self.twin, self.period_s = twin, float(period_s)
        self._readings = twin.readings()
        self._last_v = twin.machine.hitch.v_nominal
        self.command_link = command_link
        self.sensor_link = sensor_link
        if sensor_link is not None:
            if abs(sensor_link.step_s - twin.dt) > 1e-12 * twin.dt:
                raise ValueError(f"the sensor link counts steps of {sensor_link.step_s:g} s, the twin's are {twin.dt:g} s")
            sensor_link.send(twin.k, channel_values(self._readings))  # every message's first frame, at the start
        self._steps = int(round(self.period_s / twin.dt))
        hp = twin.machine.hitch
        self._v_min, self._v_max = hp.v_min, hp.v_max
        self.gnss = gnss
        self.closed = False
        self._y_start = float(self._readings.tine_height_m[0])
        self._body_start = float(self._readings.body_height_m[0])
        self._imu = None
        if imu is not None:
            from ..sensors.imu import draw_frame_imu_errors  # noqa: PLC0415

            if imu_rng is None:
                raise ValueError("a frame IMU needs imu_rng, the stream of its errors (a run must be repeatable)")
            # one reading per control period for the whole pass (and the cycle the tine passes its end)
            n = int(math.ceil(twin.length / twin.speed / self.period_s)) + 2
            pitch, heave = draw_frame_imu_errors(imu, 1, n, self.period_s, imu_rng)
            self._imu = (pitch[0], heave[0])

    def conversion(self) -> DepthConversion:
        """Volts -> depth with the twin's calibration and wheel geometry."""
        return DepthConversion.from_wheel(self.twin.machine.wheel_sensor, self.twin.calibration)

    def read(self) -> SensorFrame:
        r = self._readings
        if self.twin.x_tine > self.twin.length:
            raise StopIteration  # end of the simulated pass
        pos = float(r.hitch_position_v[0])
        at_stop = pos <= self._v_min or pos >= self._v_max
        x0 = float(r.x_m[0]) - self.twin.speed * float(r.t_s)  # constant speed: x(t) = x0 + v t
        motion = float(r.body_height_m[0]) - self._body_start  # the antenna rides the tractor, not the hitch
        nmea = () if self.gnss is None else self.gnss.sentences(float(r.t_s), lambda t: x0 + self.twin.speed * t, motion)
        imu = {}
        if self._imu is not None:
            pitch_err, heave_err = self._imu
            k = int(round(float(r.t_s) / self.period_s))
            if k >= pitch_err.size:
                raise RuntimeError(f"frame IMU errors drawn for {pitch_err.size} cycles, asked for cycle {k}")
            imu = {"frame_pitch_rad": float(r.frame_pitch_rad[0]) + pitch_err[k],
                   "frame_heave_m": float(r.tine_height_m[0]) - self._y_start + heave_err[k]}
        values = {"lvdt_v": float(r.lvdt_v[0]), "ultrasonic_m": float(r.ultrasonic_m[0]),
                  "draught_n": float(r.draught_n[0]), "moisture_pct": float(r.moisture_pct[0]),
                  "hitch_position_v": pos, **imu}
        link = {}
        if self.sensor_link is not None:
            held, faults, age = self.sensor_link.read(self.twin.k)
            values.update(held)
            link = {"channel_faults": tuple(faults)}
            if age is not None:  # None: the LVDT is not on CAN, read directly as above
                link["age_s"] = age
        return SensorFrame(t_s=float(r.t_s), speed_m_s=self.twin.speed, depth_true_m=float(r.depth_true_m[0]),
                           saturated=at_stop, nmea=nmea, **values, **link)

    def write(self, command_v: float | None) -> None:
        if self.closed:
            return
        # no command: the hitch valve keeps its last set point (what a real hitch does when the
        # implement stops commanding and the tractor has not yet taken over)
        if command_v is None or not math.isfinite(command_v):
            v = self._last_v
        elif self.command_link is None:
            v = float(command_v)
        else:
            v = self.command_link.hold(float(command_v), float(self._readings.t_s))
        self._last_v = v
        if self.sensor_link is None:
            self._readings = self.twin.advance(np.array([v]), self.period_s)
            return
        k0 = self.twin.k
        due = self.sensor_link.due(k0, k0 + self._steps)
        self._readings, samples = self.twin.advance_sampled(np.array([v]), self.period_s, [k - k0 for k in due])
        for k, sample in zip(due, samples):
            self.sensor_link.send(k, channel_values(sample))

    def close(self) -> None:
        self.closed = True
