"""Georeferencing the tine: GNSS fixes to UTM, placed on the cycles' clock, shifted from antenna to tine.

The antenna sits on the tractor cab; the tine is ``antenna_to_tine_m`` behind it along the direction
of travel. With heading ``h`` measured clockwise from grid north, the unit vector of travel in
(easting, northing) is ``(sin h, cos h)``, so::

    tine = antenna - L (sin h, cos h)

The heading is taken from the projected track itself over a short baseline (``heading_window_s``,
centred), not from RMC course, which is noisy at walking speeds: RTK noise of 2 cm over a 1 m baseline
is about 1 degree, i.e. 3 cm of tine offset error at L = 2 m. Cycles are placed by linear
interpolation between fixes; a cycle in a fix interval longer than ``max_gap_s`` or outside the fixes
is dropped (a GNSS gap), never extrapolated.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from pyproj import CRS, Transformer
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info

from ..errors import DataError
from ..runlog.gnss import GnssFixes

__all__ = ["utm_crs", "to_utm", "from_utm", "track_heading_deg", "Placement", "place_tine"]


def utm_crs(lat_deg: float, lon_deg: float) -> CRS:
    """The WGS 84 UTM zone containing a point (e.g. EPSG:32631 for Heverlee, 50.86 N 4.68 E)."""
    # the database query takes ~0.2 s; a field's fixes all ask about the same 100 m, so cache on that
    return _utm_crs(round(float(lat_deg), 3), round(float(lon_deg), 3))


@lru_cache(maxsize=64)
def _utm_crs(lat_deg: float, lon_deg: float) -> CRS:
    info = query_utm_crs_info(datum_name="WGS 84",
                              area_of_interest=AreaOfInterest(lon_deg, lat_deg, lon_deg, lat_deg))
    if not info:
        raise DataError(f"no UTM zone for latitude {lat_deg:g}, longitude {lon_deg:g}")
    return CRS.from_epsg(int(info[0].code))


def to_utm(lat_deg, lon_deg, crs: CRS) -> tuple[np.ndarray, np.ndarray]:
    """WGS 84 latitude/longitude [deg] to (easting, northing) [m] in ``crs``."""
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    e, n = fwd.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
    return np.asarray(e, float), np.asarray(n, float)


def from_utm(easting_m, northing_m, crs: CRS) -> tuple[np.ndarray, np.ndarray]:
    """(easting, northing) [m] in ``crs`` to WGS 84 (latitude, longitude) [deg]."""
    inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    lon, lat = inv.transform(np.asarray(easting_m, float), np.asarray(northing_m, float))
    return np.asarray(lat, float), np.asarray(lon, float)


def track_heading_deg(t_s, easting_m, northing_m, window_s: float, max_gap_s: float = np.inf) -> np.ndarray:
    """Heading [deg clockwise from grid north] at each fix from the track over a centred window.

    The window is clipped to the fix's own track segment (fixes no more than ``max_gap_s`` apart), so
    the heading at the end of a survey line is not pulled towards the start of the next one.
    """
    t = np.asarray(t_s, float)
    seg = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])
    first = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    last = np.r_[first[1:] - 1, t.size - 1]
    seg_start, seg_end = t[first][seg], t[last][seg]
    half = 0.5 * window_s
    lo = np.clip(t - half, seg_start, seg_end)
    hi = np.clip(t + half, seg_start, seg_end)
    de = np.interp(hi, t, easting_m) - np.interp(lo, t, easting_m)
    dn = np.interp(hi, t, northing_m) - np.interp(lo, t, northing_m)
    return np.degrees(np.arctan2(de, dn)) % 360.0


@dataclass(frozen=True)
class Placement:
    """Tine positions of the cycles that could be placed.

    ``index`` are the kept cycles (into the log's cycle arrays); ``n_gap`` cycles were dropped because
    they fell in a GNSS gap or outside the fixes.
    """

    index: np.ndarray
    easting_m: np.ndarray
    northing_m: np.ndarray
    heading_deg: np.ndarray
    quality: np.ndarray
    hdop: np.ndarray
    crs: CRS
    n_gap: int


def place_tine(t_cycle_s, fixes: GnssFixes, *, antenna_to_tine_m: float, max_gap_s: float,
               heading_window_s: float, crs: CRS | None = None) -> Placement:
    """Tine position of each cycle from the GNSS fixes (see module docstring)."""
    if len(fixes) < 2:
        raise DataError("log has no GNSS track (fewer than two valid GGA fixes)")
    crs = crs or utm_crs(float(fixes.lat_deg[0]), float(fixes.lon_deg[0]))
    e, n = to_utm(fixes.lat_deg, fixes.lon_deg, crs)
    heading = track_heading_deg(fixes.t_s, e, n, heading_window_s, max_gap_s)
    t = np.asarray(t_cycle_s, float)
    # interval k holds t in [t_k, t_k+1]; a cycle is kept only if that interval is short enough
    k = np.searchsorted(fixes.t_s, t, side="right") - 1
    inside = (k >= 0) & (k < len(fixes) - 1)
    k = np.clip(k, 0, len(fixes) - 2)
    gap = fixes.t_s[k + 1] - fixes.t_s[k]
    # a cycle at the very time of a fix needs no interpolation, whatever gap follows it
    on_fix = (t == fixes.t_s[k]) | (t == fixes.t_s[k + 1])
    keep = np.flatnonzero(((inside & (gap <= max_gap_s)) | on_fix) & np.isfinite(t))
    tk = t[keep]
    ea = np.interp(tk, fixes.t_s, e)
    na = np.interp(tk, fixes.t_s, n)
    # heading interpolated through its unit vector so 359 -> 1 degree does not pass through 180
    hr = np.radians(heading)
    h = np.degrees(np.arctan2(np.interp(tk, fixes.t_s, np.sin(hr)), np.interp(tk, fixes.t_s, np.cos(hr)))) % 360
    hrad = np.radians(h)
    nearest = np.clip(np.searchsorted(fixes.t_s, tk), 0, len(fixes) - 1)
    return Placement(
        index=keep,
        easting_m=ea - antenna_to_tine_m * np.sin(hrad),
        northing_m=na - antenna_to_tine_m * np.cos(hrad),
        heading_deg=h,
        quality=fixes.quality[nearest],
        hdop=fixes.hdop[nearest],
        crs=crs,
        n_gap=int(t.size - keep.size),
    )
