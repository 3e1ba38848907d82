"""Polygons as ISO 11783-10 ``PLN`` elements, and a CRS's geometries to WGS 84 and back.

A ``PLN`` holds one polygon: an exterior ring (``LSG`` type 1) and its holes (``LSG`` type 2), each a
list of ``PNT`` (type 2, "other") with latitude ``C`` and longitude ``D`` in degrees to 9 decimals,
the resolution the standard gives them. A MultiPolygon becomes one PLN per part.

A field's own boundary, as a farm management system or QGIS keeps it (GeoPackage, shapefile,
GeoJSON: any polygon layer GDAL reads, with its CRS), is read by :func:`read_boundary`.
"""

from __future__ import annotations

import numpy as np
import shapely
from lxml import etree
from pyproj import CRS, Geod, Transformer
from shapely.geometry import MultiPolygon, Polygon

from ..errors import DataError

__all__ = ["WGS84", "to_wgs84", "from_wgs84", "polygon_parts", "pln_elements", "polygon_from_pln",
           "geodesic_area_m2", "check_polygon", "read_boundary"]

WGS84 = CRS.from_epsg(4326)
_DECIMALS = 9  # PNT C and D: xs:decimal with 9 fraction digits
_PNT_OTHER = 2
_RING_EXTERIOR, _RING_INTERIOR = 1, 2
_GEOD = Geod(ellps="WGS84")


def _transform(geom, src, dst):
    t = Transformer.from_crs(CRS.from_user_input(src), CRS.from_user_input(dst), always_xy=True)
    return shapely.transform(geom, lambda xy: np.column_stack(t.transform(xy[:, 0], xy[:, 1])))


def to_wgs84(geom, crs):
    """``geom`` in ``crs`` as longitude/latitude."""
    return _transform(geom, crs, WGS84)


def from_wgs84(geom, crs):
    """A longitude/latitude ``geom`` in ``crs``."""
    return _transform(geom, WGS84, crs)


def check_polygon(geom, what: str) -> None:
    """Refuse anything but a valid, non-empty Polygon or MultiPolygon."""
    if not isinstance(geom, (Polygon, MultiPolygon)):
        raise DataError(f"{what}: expected a shapely Polygon or MultiPolygon, got {type(geom).__name__}")
    if geom.is_empty:
        raise DataError(f"{what}: polygon is empty")
    if not geom.is_valid:
        raise DataError(f"{what}: polygon is not valid ({shapely.is_valid_reason(geom)})")


def polygon_parts(geom) -> list[Polygon]:
    return list(geom.geoms) if isinstance(geom, MultiPolygon) else [geom]


def _lsg(ring, kind: int) -> etree._Element:
    lsg = etree.Element("LSG", A=str(kind))
    for lon, lat in ring.coords:
        etree.SubElement(lsg, "PNT", A=str(_PNT_OTHER), C=f"{lat:.{_DECIMALS}f}", D=f"{lon:.{_DECIMALS}f}")
    return lsg


def pln_elements(geom_lonlat, kind: int, designator: str = "") -> list[etree._Element]:
    """One ``PLN`` of type ``kind`` per part of a lon/lat polygon, with its area [m^2] in ``C``."""
    out = []
    for part in polygon_parts(geom_lonlat):
        pln = etree.Element("PLN", A=str(kind))
        if designator:
            pln.set("B", designator)
        pln.set("C", str(int(round(geodesic_area_m2(part)))))
        pln.append(_lsg(part.exterior, _RING_EXTERIOR))
        for hole in part.interiors:
            pln.append(_lsg(hole, _RING_INTERIOR))
        out.append(pln)
    return out


def _ring(lsg, where: str) -> list[tuple[float, float]]:
    pts = [(float(p.get("D")), float(p.get("C"))) for p in lsg.iter("PNT")]
    if len(pts) < 3:
        raise DataError(f"{where}: a polygon ring has {len(pts)} points, needs at least 3")
    return pts


def polygon_from_pln(pln: etree._Element, where: str) -> Polygon:
    """The lon/lat polygon of a ``PLN`` (exterior LSG type 1, holes type 2)."""
    rings = pln.findall("LSG")
    outer = [r for r in rings if r.get("A") == str(_RING_EXTERIOR)]
    if len(outer) != 1:
        raise DataError(f"{where}: a polygon needs exactly one exterior ring (LSG A=1), found {len(outer)}")
    holes = [_ring(r, where) for r in rings if r.get("A") == str(_RING_INTERIOR)]
    return Polygon(_ring(outer[0], where), holes)


def geodesic_area_m2(geom_lonlat) -> float:
    """Area on the WGS 84 ellipsoid [m^2]: each part's exterior less its holes, whatever the rings' winding."""
    def ring(r) -> float:
        lon, lat = np.asarray(r.coords).T
        return abs(_GEOD.polygon_area_perimeter(lon, lat)[0])

    return float(sum(ring(p.exterior) - sum(ring(h) for h in p.interiors) for p in polygon_parts(geom_lonlat)))


def read_boundary(path) -> Polygon | MultiPolygon:
    """The field boundary in the first layer of a vector file, as longitude/latitude: the union of its
    polygons, in the layer's CRS taken to WGS 84. A missing or unreadable file, a layer without a CRS or
    without polygons, or an invalid outline is a one-line :class:`DataError`."""
    import pyogrio  # noqa: PLC0415 (GDAL only when a boundary is read)
    import pyogrio.raw  # noqa: PLC0415

    try:
        meta, _fids, geoms, _fields = pyogrio.raw.read(str(path), read_geometry=True, columns=[])
    except (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError) as exc:
        raise DataError(f"{path}: not a readable boundary file (GeoPackage, shapefile, GeoJSON): {exc}") from None
    if not meta.get("crs"):
        raise DataError(f"{path}: the boundary has no CRS: save it with one (e.g. EPSG:4326)")
    shapes = [g for g in shapely.from_wkb(geoms) if g is not None and not g.is_empty] if geoms is not None else []
    polygons = [g for g in shapes if isinstance(g, (Polygon, MultiPolygon))]
    if not polygons or len(polygons) != len(shapes):
        kinds = sorted({g.geom_type for g in shapes}) or ["no geometry"]
        raise DataError(f"{path}: a boundary is a polygon layer, this one holds {', '.join(kinds)}")
    outline = shapely.union_all(polygons)
    check_polygon(outline, f"{path}: boundary")
    return to_wgs84(outline, meta["crs"])
