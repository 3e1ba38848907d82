"""Map products in the formats agricultural GIS users open: GeoPackage, GeoTIFF, PNG and CSV.

- points GeoPackage (pyogrio, shapely point geometries): one feature per mapped sample, every logged
  field as an attribute;
- GeoTIFF (rasterio), two float32 bands: 1 dry bulk density at the reference depth [Mg m^-3],
  2 its kriging variance [(Mg m^-3)^2]; NaN is nodata;
- PNG map (matplotlib Agg) with colour bar, units and the sample track;
- CSV of the points, same columns as the GeoPackage plus the coordinates.

All carry the CRS of the survey (UTM), so QGIS places them without asking.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pyogrio.raw
import rasterio
import shapely
from pyproj import CRS
from rasterio.transform import from_origin

from .kriging import MapGrid

__all__ = ["write_points_gpkg", "write_points_csv", "write_geotiff", "write_png", "BANDS"]

#: GeoTIFF band descriptions, in band order.
BANDS = ("bulk_density_mg_m3", "kriging_variance_mg2_m6")


def _columns(points: dict[str, np.ndarray]) -> tuple[list[str], list[np.ndarray]]:
    names = [k for k in points if k not in ("easting_m", "northing_m")]
    arrays = []
    for k in names:
        a = np.asarray(points[k])
        arrays.append(a.astype(str) if a.dtype == object else a)
    return names, arrays


def write_points_gpkg(path: str | Path, points: dict[str, np.ndarray], crs: CRS, layer: str = "samples") -> Path:
    """Write the samples as a point layer; ``points`` needs ``easting_m`` and ``northing_m``."""
    path = Path(path)
    geom = shapely.to_wkb(shapely.points(np.asarray(points["easting_m"], float),
                                         np.asarray(points["northing_m"], float)))
    names, arrays = _columns(points)
    pyogrio.raw.write(str(path), geom, arrays, names, layer=layer, driver="GPKG", geometry_type="Point",
                  crs=crs.to_wkt())
    return path


def write_points_csv(path: str | Path, points: dict[str, np.ndarray]) -> Path:
    """Write the samples as CSV with a header; NaN is written as an empty field."""
    path = Path(path)
    names = list(points)
    cols = [np.asarray(points[k]) for k in names]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*cols):
            w.writerow(["" if isinstance(v, float) and v != v else
                        (f"{v:.9g}" if isinstance(v, (float, np.floating)) else v) for v in row])
    return path


def write_geotiff(path: str | Path, grid: MapGrid, crs: CRS) -> Path:
    """Write the map as a two-band float32 GeoTIFF (bulk density, kriging variance), NaN nodata."""
    path = Path(path)
    res = grid.resolution_m
    transform = from_origin(grid.x_m[0] - res / 2, grid.y_m[0] + res / 2, res, res)
    ny, nx = grid.value.shape
    with rasterio.open(path, "w", driver="GTiff", height=ny, width=nx, count=2, dtype="float32",
                       crs=crs.to_wkt(), transform=transform, nodata=np.nan, compress="deflate") as dst:
        dst.write(grid.value.astype("float32"), 1)
        dst.write(grid.variance.astype("float32"), 2)
        for i, name in enumerate(BANDS, start=1):
            dst.set_band_description(i, name)
        dst.update_tags(method=grid.method, resolution_m=str(res))
    return path


def write_png(path: str | Path, grid: MapGrid, crs: CRS, *, points_x=None, points_y=None,
              reference_depth_m: float, model_note: str = "") -> Path:
    """PNG map of bulk density with colour bar, axis units and the sample track."""
    import matplotlib  # noqa: PLC0415 (only the PNG needs matplotlib; Agg before pyplot)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    path = Path(path)
    res = grid.resolution_m
    x0, y0 = grid.x_m[0] - res / 2, grid.y_m[-1] - res / 2
    extent = (x0 - x0, grid.x_m[-1] + res / 2 - x0, 0.0, grid.y_m[0] + res / 2 - y0)
    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=120)
    im = ax.imshow(grid.value, extent=extent, origin="upper", cmap="viridis", interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, shrink=0.85)
    cb.set_label(f"dry bulk density at {reference_depth_m * 100:.0f} cm [Mg m$^{{-3}}$]")
    if points_x is not None and len(points_x):
        ax.plot(np.asarray(points_x) - x0, np.asarray(points_y) - y0, ".", ms=0.8, color="white", alpha=0.6,
                label="samples (tine track)")
        ax.legend(loc="upper right", fontsize=8, markerscale=8)
    epsg = crs.to_epsg()
    ax.set_xlabel(f"easting - {x0:.0f} m [m] (EPSG:{epsg})")
    ax.set_ylabel(f"northing - {y0:.0f} m [m]")
    title = f"Bulk density map ({grid.method}, {res:g} m cells)"
    if model_note:
        title += f"\n{model_note}"
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
