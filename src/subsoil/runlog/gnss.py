"""Positions from the raw NMEA kept in a run log, and cycles placed on them.

:func:`parse_nmea` is the one parser of a log's sentences (pynmea2, checksums verified), for maps,
exports and the operator page alike. GGA sentences give position, fix quality, HDOP, satellites and
altitude; RMC the speed and course of the same epoch, and the positions only when a log has no GGA.
Positions are timed by the log's ``t_s`` (when the loop received the sentence), so cycles and fixes
share one clock. Cycles are placed by linear interpolation in a metric projection (the UTM zone of
the first fix, found by pyproj): across a fix interval at 10 Hz and 2 m/s, that is 0.2 m of travel,
well under the wheel's 0.26 m resolution. Cycles outside the span of the fixes are dropped, never
extrapolated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pynmea2

from ..errors import DataError

if TYPE_CHECKING:
    from pyproj import CRS

__all__ = ["FIX_QUALITY", "KNOTS_PER_M_S", "NmeaCounts", "GnssFixes", "parse_nmea", "utm_crs", "place_cycles"]

#: GGA fix-quality codes.
FIX_QUALITY = {0: "invalid", 1: "GPS", 2: "DGPS", 4: "RTK fixed", 5: "RTK float", 6: "dead reckoning"}
KNOTS_PER_M_S = 3600.0 / 1852.0  # international nautical mile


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


def utm_crs(lat_deg: float, lon_deg: float) -> CRS:
    """The WGS 84 UTM zone containing a point."""
    from pyproj import CRS  # noqa: PLC0415 (start-up: pyproj only where positions are projected)
    from pyproj.aoi import AreaOfInterest  # noqa: PLC0415
    from pyproj.database import query_utm_crs_info  # noqa: PLC0415

    info = query_utm_crs_info(datum_name="WGS 84",
                              area_of_interest=AreaOfInterest(lon_deg, lat_deg, lon_deg, lat_deg))
    if not info:
        raise DataError(f"no UTM zone for latitude {lat_deg:g}, longitude {lon_deg:g}")
    return CRS.from_epsg(info[0].code)


def place_cycles(t_cycle_s: np.ndarray, fixes: GnssFixes) -> dict[str, np.ndarray | CRS]:
    """Position of each cycle by time interpolation between fixes.

    Returns ``index`` (cycles kept), ``easting_m``, ``northing_m`` (in ``crs``), ``lat_deg``,
    ``lon_deg`` and ``crs``. Raises :class:`DataError` when there are fewer than two fixes.
    """
    if len(fixes) < 2:
        raise DataError("run log has no GNSS positions (fewer than two valid NMEA GGA/RMC fixes)")
    from pyproj import Transformer  # noqa: PLC0415 (start-up: pyproj only where positions are projected)

    crs = utm_crs(float(fixes.lat_deg[0]), float(fixes.lon_deg[0]))
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    e, n = fwd.transform(fixes.lon_deg, fixes.lat_deg)
    t = np.asarray(t_cycle_s, float)
    keep = np.flatnonzero((t >= fixes.t_s[0]) & (t <= fixes.t_s[-1]))
    ec = np.interp(t[keep], fixes.t_s, e)
    nc = np.interp(t[keep], fixes.t_s, n)
    lon, lat = inv.transform(ec, nc)
    return {"index": keep, "easting_m": ec, "northing_m": nc, "lat_deg": np.asarray(lat),
            "lon_deg": np.asarray(lon), "crs": crs}
