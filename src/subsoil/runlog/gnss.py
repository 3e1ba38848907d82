"""Positions from the raw NMEA kept in a run log, and cycles placed on them.

GGA sentences give position and fix quality; RMC sentences are used only when a log has no GGA.
Positions are timed by the log's ``t_s`` (when the loop received the sentence), so cycles and fixes
share one clock. Cycles are placed by linear interpolation in a metric projection (the UTM zone of
the first fix, found by pyproj): across a fix interval at 10 Hz and 2 m/s, that is 0.2 m of travel,
well under the wheel's 0.26 m resolution. Cycles outside the span of the fixes are dropped, never
extrapolated.
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import TYPE_CHECKING

import numpy as np
import pynmea2

from ..errors import DataError

if TYPE_CHECKING:
    from pyproj import CRS

__all__ = ["Fixes", "parse_fixes", "utm_crs", "place_cycles"]


@dataclass(frozen=True)
class Fixes:
    """GNSS fixes: times (s, log clock), latitude/longitude (deg), altitude (m, NaN if absent), and the
    receiver's own account of each fix: horizontal dilution of precision (NaN if absent) and satellites
    in use (-1 if absent); a fix from RMC has neither."""

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    quality: np.ndarray  # GGA fix quality (0 none, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float); -1 from RMC
    hdop: np.ndarray
    satellites: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.size)


def parse_fixes(rows: list[tuple[float, str]]) -> Fixes:
    """Parse ``(t_s, sentence)`` rows; unparsable or fix-less sentences are skipped."""
    gga, rmc = [], []
    for t, text in rows:
        try:
            msg = pynmea2.parse(text)
        except (pynmea2.ParseError, ValueError, AttributeError):
            continue
        kind = getattr(msg, "sentence_type", "")
        try:
            if kind == "GGA" and int(msg.gps_qual or 0) > 0 and msg.lat:
                gga.append((t, msg.latitude, msg.longitude, _number(msg.altitude), int(msg.gps_qual),
                            _number(msg.horizontal_dil), _number(msg.num_sats, -1.0)))
            elif kind == "RMC" and msg.status == "A" and msg.lat:
                rmc.append((t, msg.latitude, msg.longitude, np.nan, -1, np.nan, -1.0))
        except (TypeError, ValueError):
            continue
    chosen = gga or rmc
    arr = np.array(chosen, dtype=float).reshape(-1, 7)
    order = np.argsort(arr[:, 0], kind="stable")
    arr = arr[order]
    return Fixes(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4].astype(int), arr[:, 5], arr[:, 6].astype(int))


def _number(field, missing: float = np.nan) -> float:
    """A numeric NMEA field; an empty one is ``missing``."""
    return float(field) if field not in (None, "") else missing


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


def place_cycles(t_cycle_s: np.ndarray, fixes: Fixes) -> dict[str, np.ndarray | CRS]:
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
