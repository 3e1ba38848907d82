"""NMEA 0183 GGA and RMC sentences: written for the survey twin, parsed (with counts of bad lines) for maps.

Sentences are built and parsed with pynmea2, so the checksums are pynmea2's. Latitude and longitude
are written as ``ddmm.mmmmmmm`` / ``dddmm.mmmmmmm``: 1e-7 minute is 0.2 mm, far below RTK noise.
Parsing keeps what a map needs to judge a fix: GGA fix quality, HDOP and satellites, and RMC speed and
course (joined to the GGA epochs by UTC time of day).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field

import numpy as np
import pynmea2

__all__ = ["FIX_QUALITY", "format_gga", "format_rmc", "GnssFixes", "NmeaCounts", "parse_nmea",
           "KNOTS_PER_M_S"]

#: GGA fix-quality codes.
FIX_QUALITY = {0: "invalid", 1: "GPS", 2: "DGPS", 4: "RTK fixed", 5: "RTK float", 6: "dead reckoning"}
KNOTS_PER_M_S = 3600.0 / 1852.0  # international nautical mile
_SECONDS_PER_DAY = 86400.0


def _lat_field(lat_deg: float) -> tuple[str, str]:
    a = abs(lat_deg)
    deg = int(a)
    return f"{deg:02d}{(a - deg) * 60.0:010.7f}", ("N" if lat_deg >= 0 else "S")


def _lon_field(lon_deg: float) -> tuple[str, str]:
    a = abs(lon_deg)
    deg = int(a)
    return f"{deg:03d}{(a - deg) * 60.0:010.7f}", ("E" if lon_deg >= 0 else "W")


def _time_field(when: _dt.datetime) -> str:
    return when.strftime("%H%M%S.") + f"{when.microsecond // 10000:02d}"


def format_gga(when: _dt.datetime, lat_deg: float, lon_deg: float, *, quality: int = 4, satellites: int = 14,
               hdop: float = 0.7, altitude_m: float = 0.0, geoid_m: float = 0.0, talker: str = "GN") -> str:
    """One GGA sentence (with checksum) for a fix at UTC ``when``."""
    lat, ns = _lat_field(lat_deg)
    lon, ew = _lon_field(lon_deg)
    msg = pynmea2.GGA(talker, "GGA", (_time_field(when), lat, ns, lon, ew, str(int(quality)),
                                      f"{int(satellites):02d}", f"{hdop:.1f}", f"{altitude_m:.3f}", "M",
                                      f"{geoid_m:.3f}", "M", "", ""))
    return str(msg)


def format_rmc(when: _dt.datetime, lat_deg: float, lon_deg: float, *, speed_m_s: float, course_deg: float,
               talker: str = "GN", mode: str = "R") -> str:
    """One RMC sentence (with checksum): position, speed over ground and true course at UTC ``when``.

    ``mode`` is the NMEA 2.3+ mode indicator (``R`` RTK fixed, ``F`` RTK float, ``D`` differential).
    """
    lat, ns = _lat_field(lat_deg)
    lon, ew = _lon_field(lon_deg)
    msg = pynmea2.RMC(talker, "RMC", (_time_field(when), "A", lat, ns, lon, ew,
                                      f"{speed_m_s * KNOTS_PER_M_S:.3f}", f"{course_deg % 360.0:.2f}",
                                      when.strftime("%d%m%y"), "", "", mode))
    return str(msg)


@dataclass(frozen=True)
class NmeaCounts:
    """What the parser did with the sentences of a log."""

    gga: int = 0
    rmc: int = 0
    malformed: int = 0  # not NMEA, bad checksum, or fields that do not parse
    no_fix: int = 0  # GGA with quality 0 or empty position, RMC with status V
    other: int = 0  # valid sentences of other types (GSA, VTG, ...), ignored

    @property
    def skipped(self) -> int:
        return self.malformed + self.no_fix


@dataclass(frozen=True)
class GnssFixes:
    """GNSS epochs from GGA, in time order (times ``t_s`` on the log's clock).

    ``speed_m_s`` and ``course_deg`` come from the RMC of the same UTC epoch (NaN if none).
    """

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    quality: np.ndarray
    hdop: np.ndarray
    satellites: np.ndarray
    altitude_m: np.ndarray
    speed_m_s: np.ndarray
    course_deg: np.ndarray
    counts: NmeaCounts = field(default_factory=NmeaCounts)

    def __len__(self) -> int:
        return int(self.t_s.size)


def _float(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def _seconds_of_day(ts) -> float:
    return ts.hour * 3600.0 + ts.minute * 60.0 + ts.second + ts.microsecond * 1e-6


def parse_nmea(rows) -> GnssFixes:
    """Parse ``(t_s, sentence)`` rows (as a run log keeps them) into :class:`GnssFixes`.

    Malformed sentences (bad checksum, missing checksum, unparsable fields) and fix-less epochs are
    skipped and counted in ``counts``; nothing raises for bad lines. Positions come from GGA (it
    carries the fix quality and HDOP a map is judged by); a log without any GGA falls back to the RMC
    positions, with quality -1 (unknown) and NaN HDOP.
    """
    gga: list[tuple] = []
    rmc: dict[float, tuple[float, float]] = {}
    rmc_fixes: list[tuple] = []
    n = {"gga": 0, "rmc": 0, "malformed": 0, "no_fix": 0, "other": 0}
    for t, text in rows:
        try:
            msg = pynmea2.parse(str(text).strip(), check=True)
            kind = msg.sentence_type
            if kind == "GGA":
                qual = int(msg.gps_qual or 0)
                if qual == 0 or not msg.lat or not msg.lon:
                    n["no_fix"] += 1
                    continue
                row = (float(t), float(msg.latitude), float(msg.longitude), qual, _float(msg.horizontal_dil),
                       _float(msg.num_sats), _float(msg.altitude), _seconds_of_day(msg.timestamp))
                n["gga"] += 1
                gga.append(row)
            elif kind == "RMC":
                if msg.status != "A" or not msg.lat:
                    n["no_fix"] += 1
                    continue
                speed = _float(msg.spd_over_grnd) / KNOTS_PER_M_S
                rmc[round(_seconds_of_day(msg.timestamp), 2)] = (speed, _float(msg.true_course))
                rmc_fixes.append((float(t), float(msg.latitude), float(msg.longitude), -1, np.nan, np.nan, np.nan,
                                  _seconds_of_day(msg.timestamp)))
                n["rmc"] += 1
            else:
                n["other"] += 1
        except (pynmea2.ParseError, pynmea2.ChecksumError, ValueError, TypeError, AttributeError):
            n["malformed"] += 1
    arr = np.array(gga or rmc_fixes, dtype=float).reshape(-1, 8)
    arr = arr[np.argsort(arr[:, 0], kind="stable")]
    spd = np.array([rmc.get(round(s, 2), (np.nan, np.nan)) for s in arr[:, 7]], dtype=float).reshape(-1, 2)
    return GnssFixes(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3].astype(int), arr[:, 4], arr[:, 5], arr[:, 6],
                     spd[:, 0], spd[:, 1], NmeaCounts(**n))
