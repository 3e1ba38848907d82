"""NMEA 0183 GGA and RMC sentences written for the survey twin and the sim backend.

Sentences are built with pynmea2, so the checksums are pynmea2's. Latitude and longitude are written
as ``ddmm.mmmmmmm`` / ``dddmm.mmmmmmm``: 1e-7 minute is 0.2 mm, far below RTK noise. They are parsed,
for maps and exports alike, by :func:`subsoil.runlog.gnss.parse_nmea`.
"""

from __future__ import annotations

import datetime as _dt

import pynmea2

from ..runlog.gnss import KNOTS_PER_M_S

__all__ = ["format_gga", "format_rmc"]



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


