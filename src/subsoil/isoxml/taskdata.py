"""TASKDATA.XML and the files it names: write a :class:`~subsoil.isoxml.model.TaskData`, read one back.

The set is a folder holding ``TASKDATA.XML`` (ISO 11783-10, version 4.3) and, per time log,
``TLGnnnnn.XML`` + ``TLGnnnnn.BIN``, and for a grid ``GRD00001.BIN``. Its tree::

    ISO11783_TaskData  VersionMajor 4, VersionMinor 3, DataTransferOrigin 1 (FMIS) or 2 (machine)
      DVC  DVC1  the subsoiler (only with time logs: a DLV names a device element)
        DET  DET1, type 1 (device), with a DOR per DPD
        DPD  one per DDI logged
      PFD  PFD1  the partfield, area D [m^2]; its boundary a PLN type 1
      TSK  TSK1  E=PFD1, status G
        TZN  treatment zones: PLN type 2 and PDV set points
        TLG  TLG00001 ... time logs
        GRD  GRD00001, type 2, referencing the TZN J whose PDVs are the grid's layers

Every file written is checked against the schemas shipped beside this module (:mod:`subsoil.isoxml.schema`)
before the folder is complete, and every file read is checked before it is parsed, so a set this
module accepts is one it would write.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import shapely
from lxml import etree
from shapely.geometry import MultiPolygon

from .. import __version__
from ..errors import DataError
from . import tlg
from .ddi import DDI, ddi, ddi_by_number
from .geometry import check_polygon, geodesic_area_m2, pln_elements, polygon_from_pln
from .model import Grid, TaskData, TimeLog, TreatmentZone
from .schema import parse_checked, validate

__all__ = ["TASKDATA_NAME", "MAX_ZONES", "write_taskdata", "read_taskdata", "find_taskdata"]

TASKDATA_NAME = "TASKDATA.XML"
_VERSION_MINOR = "3"
_MANUFACTURER = "subsoil"
_PLN_BOUNDARY, _PLN_TREATMENT_ZONE = 1, 2
MAX_ZONES = 254  #: treatment zones one task can hold (TreatmentZoneCode is 0-254)
_DESIGNATOR_LENGTH = 32
_DET = "DET1"
_M_PER_MM = 1e-3  # PositionUp is in mm
_GRID_DTYPE = np.dtype("<i4")
# DeviceLocalizationLabel: 7 bytes written last byte first; byte 7 reserved (FF), bytes 3-6 metric units
# and formats (0), bytes 1-2 the language code "en"
_LOCALIZATION = "FF000000006E65"
# DPD property 1: in the device's default set; trigger 1: time interval
_DPD_PROPERTY, _DPD_TRIGGER = 1, 1


def _text(value: str, what: str) -> str:
    if len(value) > _DESIGNATOR_LENGTH:
        raise DataError(f"{what} {value!r} is longer than {_DESIGNATOR_LENGTH} characters (ISO 11783-10)")
    return value


# ---------------------------------------------------------------------------------------------- write

def _timelog_file(log: TimeLog, keys: list[str]) -> tuple[tlg.TimeLogHeader, bytes]:
    """The header and binary of a time log holding the DDIs ``keys``."""
    n = len(log)
    t = np.asarray(log.time, "datetime64[ms]")
    if n and np.isnat(t).any():
        raise DataError("time log: a record has no time")
    ms, day = tlg.counts_of_times(t)
    lat, lon = np.asarray(log.lat_deg, float), np.asarray(log.lon_deg, float)
    if not (np.isfinite(lat).all() and np.isfinite(lon).all()):
        raise DataError("time log: every record needs a position (latitude and longitude)")
    cols = [np.rint(lat / tlg.DEGREE_PER_COUNT), np.rint(lon / tlg.DEGREE_PER_COUNT)]
    position = ["north", "east"]
    if log.up_m is not None:
        up = np.asarray(log.up_m, float)
        if not np.isfinite(up).all():
            raise DataError("time log: PositionUp is logged but some records lack it")
        cols.append(np.rint(up / _M_PER_MM))
        position.append("up")
    if log.status is not None:
        cols.append(np.asarray(log.status))
        position.append("status")
    if log.hdop is not None:
        hdop = np.asarray(log.hdop, float)
        if not np.isfinite(hdop).all():
            raise DataError("time log: HDOP is logged but some records lack it")
        cols.append(np.rint(hdop / tlg.DOP_PER_COUNT))
        position.append("hdop")
    if log.satellites is not None:
        cols.append(np.asarray(log.satellites))
        position.append("satellites")
    counts = [ddi(k).to_counts(log.values[k]) for k in keys]
    header = tlg.TimeLogHeader(tuple(position), tuple((ddi(k).number, _DET) for k in keys))
    data = tlg.encode_arrays(header, ms, day, np.column_stack(cols).astype(np.int64).reshape(n, len(cols)),
                             np.array([c.filled(0) for c in counts], np.int64).reshape(len(keys), n),
                             np.array([~np.ma.getmaskarray(c) for c in counts], bool).reshape(len(keys), n))
    return header, data


def _device(keys: list[str], client_name: int, designator: str) -> etree._Element:
    dpds = [ddi(k) for k in keys]
    label = hashlib.sha256(",".join(d.hex for d in dpds).encode()).digest()[:7]
    label = bytes(min(b, 0xFE) for b in label)  # no byte of the structure label may be FF
    dvc = etree.Element("DVC", A="DVC1", B=_text(designator, "device designator"), C=__version__,
                        D=f"{client_name:016X}", F=label.hex().upper(), G=_LOCALIZATION)
    det = etree.SubElement(dvc, "DET", A=_DET, B="1", C="1", D=_text(designator, "device designator"), E="0", F="0")
    for i, _d in enumerate(dpds):
        etree.SubElement(det, "DOR", A=str(i + 2))
    for i, d in enumerate(dpds):
        etree.SubElement(dvc, "DPD", A=str(i + 2), B=d.hex, C=str(_DPD_PROPERTY), D=str(_DPD_TRIGGER),
                         E=d.name[:_DESIGNATOR_LENGTH])
    return dvc


def _pdv(d: DDI, si: float) -> etree._Element:
    return etree.Element("PDV", A=d.hex, B=str(int(d.to_counts([si]).filled(d.no_value or 0)[0])))


def _zone(zone: TreatmentZone) -> etree._Element:
    tzn = etree.Element("TZN", A=str(zone.code))
    if zone.designator:
        tzn.set("B", _text(zone.designator, "treatment zone designator"))
    if zone.geometry is not None:
        check_polygon(zone.geometry, f"treatment zone {zone.code}")
        for pln in pln_elements(zone.geometry, _PLN_TREATMENT_ZONE, zone.designator):
            tzn.append(pln)
    for key, v in zone.values.items():
        if not np.isfinite(v):
            raise DataError(f"treatment zone {zone.code}: {key} is {v!r}, not a number")
        tzn.append(_pdv(ddi(key), v))
    return tzn


def _grid_bytes(grid: Grid) -> bytes:
    layers = []
    for key, v in grid.values.items():
        d = ddi(key)
        if d.no_value is None and not np.isfinite(v).all():
            raise DataError(f"grid: {key} has cells without a value and DDI {d.number} has no no-value count")
        layers.append(d.to_counts(np.asarray(v, float)).filled(d.no_value if d.no_value is not None else 0))
    cells = np.stack(layers, axis=-1)  # rows (south first), columns (west first), layers
    return cells.astype(_GRID_DTYPE).tobytes()


def _write_file(path: Path, data: bytes) -> None:
    # to a temporary name, then renamed: an earlier file is replaced whole or left as it was
    tmp = path.with_name(f".partial-{path.name}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:
        raise DataError(f"{path}: cannot write ({exc.strerror})") from None
    finally:
        tmp.unlink(missing_ok=True)


def _xml_bytes(root: etree._Element) -> bytes:
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def write_taskdata(directory: str | Path, td: TaskData) -> Path:
    """Write ``td`` into ``directory`` (made if missing); return the path of its TASKDATA.XML.

    Raises :class:`DataError` for what ISO 11783-10 cannot hold (a designator over 32 characters, more
    than 254 zones, a value outside its DDI's range) and when a file cannot be written.
    """
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise DataError(f"{out}: is a file, expected a folder for the TaskData")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"{out}: cannot make the folder ({exc.strerror})") from None
    if len(td.zones) + (td.grid is not None) > MAX_ZONES:
        raise DataError(f"at most {MAX_ZONES} treatment zones fit one task, got {len(td.zones)}")
    root = etree.Element("ISO11783_TaskData", VersionMajor="4", VersionMinor=_VERSION_MINOR,
                         ManagementSoftwareManufacturer=_MANUFACTURER, ManagementSoftwareVersion=__version__,
                         DataTransferOrigin=str(td.origin))
    keys = sorted({k for log in td.timelogs for k in log.values}, key=lambda k: ddi(k).number)
    if td.timelogs:
        root.append(_device(keys, td.client_name, td.device_designator))
    pfd = etree.SubElement(root, "PFD", A="PFD1", C=_text(td.designator, "designator"))
    area_of = td.boundary
    if td.boundary is not None:
        check_polygon(td.boundary, "field boundary")
        for pln in pln_elements(td.boundary, _PLN_BOUNDARY, td.designator):
            pfd.append(pln)
    elif td.zones and all(z.geometry is not None for z in td.zones):
        area_of = shapely.union_all([z.geometry for z in td.zones])
    pfd.set("D", str(int(round(geodesic_area_m2(area_of)))) if area_of is not None else "0")
    tsk = etree.SubElement(root, "TSK", A="TSK1", B=td.designator, E="PFD1", G=str(td.task_status))
    for zone in td.zones:
        tsk.append(_zone(zone))
    for i, log in enumerate(td.timelogs, start=1):
        name = f"TLG{i:05d}"
        header, data = _timelog_file(log, [k for k in keys if k in log.values])
        head = _header_element_checked(header)
        _write_file(out / f"{name}.XML", _xml_bytes(head))
        _write_file(out / f"{name}.BIN", data)
        etree.SubElement(tsk, "TLG", A=name, B=str(len(data)), C="1")
    if td.grid is not None:
        g = td.grid
        codes = {z.code for z in td.zones}
        if g.zone_code in codes:
            raise DataError(f"grid: treatment zone code {g.zone_code} is taken by a zone")
        tzn = etree.SubElement(tsk, "TZN", A=str(g.zone_code), B="grid layers")
        for key, v in g.values.items():
            finite = np.asarray(v, float)[np.isfinite(v)]
            tzn.append(_pdv(ddi(key), float(finite.mean()) if finite.size else np.nan))
        rows, cols = g.shape
        data = _grid_bytes(g)
        _write_file(out / "GRD00001.BIN", data)
        etree.SubElement(tsk, "GRD", A=f"{g.south_deg:.9f}", B=f"{g.west_deg:.9f}", C=repr(g.cell_north_deg),
                         D=repr(g.cell_east_deg), E=str(cols), F=str(rows), G="GRD00001", H=str(len(data)), I="2",
                         J=str(g.zone_code))
    validate(root, "taskdata", TASKDATA_NAME)
    path = out / TASKDATA_NAME
    _write_file(path, _xml_bytes(root))
    return path


def _header_element_checked(header: tlg.TimeLogHeader) -> etree._Element:
    head = tlg.header_element(header)
    validate(head, "timelog", "time log header")
    return head


# ----------------------------------------------------------------------------------------------- read

def find_taskdata(directory: str | Path) -> Path:
    """The TASKDATA.XML of a folder (names are matched without case, as on a terminal's USB stick)."""
    d = Path(directory)
    if not d.is_dir():
        raise DataError(f"{d}: no such folder (expected a folder holding {TASKDATA_NAME})")
    for p in d.iterdir():
        if p.name.upper() == TASKDATA_NAME:
            return p
    raise DataError(f"{d}: holds no {TASKDATA_NAME}")


def _sibling(directory: Path, name: str) -> Path:
    for p in directory.iterdir():
        if p.name.upper() == name.upper():
            return p
    raise DataError(f"{directory}: {name} is named by {TASKDATA_NAME} but missing")


def _values(elements, where: str) -> dict:
    out = {}
    for pdv in elements:
        number = int(pdv.get("A"), 16)
        d = ddi_by_number(number)
        if d is None:
            raise DataError(f"{where}: DDI {number} ({pdv.get('A')}) is not one subsoil knows")
        out[d.key] = float(d.to_si([int(pdv.get("B"))])[0])
    return out


def _read_timelog(directory: Path, name: str) -> TimeLog:
    head_path = _sibling(directory, f"{name}.XML")
    header = tlg.parse_header(parse_checked(head_path, "timelog"), str(head_path))
    bin_path = _sibling(directory, f"{name}.BIN")
    rec = tlg.decode_arrays(header, bin_path.read_bytes(), str(bin_path))
    time = tlg.times_of_counts(rec["ms_of_day"], rec["day"])
    col = {p: rec["position"][:, i] for i, p in enumerate(header.position)}
    if "north" not in col or "east" not in col:
        raise DataError(f"{head_path}: the records carry no position (PTN A and B)")
    values = {}
    for j, (number, _det) in enumerate(header.values):
        d = ddi_by_number(number)
        if d is None:
            raise DataError(f"{head_path}: DDI {number} ({number:04X}) is not one subsoil knows")
        values[d.key] = d.to_si(np.ma.masked_array(rec["counts"][j], mask=~rec["present"][j]))
    return TimeLog(time, col["north"] * tlg.DEGREE_PER_COUNT, col["east"] * tlg.DEGREE_PER_COUNT,
                   col["up"] * _M_PER_MM if "up" in col else None, col.get("status"), values,
                   col["hdop"] * tlg.DOP_PER_COUNT if "hdop" in col else None, col.get("satellites"))


def _read_grid(directory: Path, el: etree._Element, zones: dict, where: str) -> Grid:
    code = int(el.get("J", "-1"))
    if el.get("I") != "2" or code not in zones:
        raise DataError(f"{where}: only type-2 grids naming a treatment zone of the task are read")
    layers = list(zones[code])
    cols, rows = int(el.get("E")), int(el.get("F"))
    path = _sibling(directory, f"{el.get('G')}.BIN")
    data = path.read_bytes()
    want = rows * cols * len(layers) * _GRID_DTYPE.itemsize
    if len(data) != want:
        raise DataError(f"{path}: {len(data)} bytes, the grid needs {want} ({rows} rows x {cols} columns x "
                        f"{len(layers)} layers x 4)")
    cells = np.frombuffer(data, _GRID_DTYPE).reshape(rows, cols, len(layers))
    values = {k: ddi(k).to_si(cells[:, :, i].astype(np.int64)) for i, k in enumerate(layers)}
    return Grid(float(el.get("A")), float(el.get("B")), float(el.get("C")), float(el.get("D")), values, code)


def read_taskdata(directory: str | Path) -> TaskData:
    """Read a TaskData folder written by :func:`write_taskdata` (checked against the schema first)."""
    path = find_taskdata(directory)
    d = path.parent
    root = parse_checked(path, "taskdata")
    pfds, tsks = root.findall("PFD"), root.findall("TSK")
    if len(pfds) != 1 or len(tsks) != 1:
        raise DataError(f"{path}: holds {len(pfds)} partfields and {len(tsks)} tasks; subsoil reads one of each")
    boundary = None
    for pln in pfds[0].findall("PLN"):
        if pln.get("A") == str(_PLN_BOUNDARY):
            if boundary is not None:
                raise DataError(f"{path}: the partfield has more than one boundary polygon")
            boundary = polygon_from_pln(pln, str(path))
    tsk = tsks[0]
    grid_el = tsk.find("GRD")
    grid_code = int(grid_el.get("J", "-1")) if grid_el is not None else None
    zones, zone_values = [], {}
    for tzn in tsk.findall("TZN"):
        code = int(tzn.get("A"))
        values = _values(tzn.findall("PDV"), f"{path}: treatment zone {code}")
        zone_values[code] = values
        if code == grid_code:
            continue
        parts = [polygon_from_pln(p, str(path)) for p in tzn.findall("PLN")]
        geom = None if not parts else parts[0] if len(parts) == 1 else MultiPolygon(parts)
        zones.append(TreatmentZone(code, geom, values, tzn.get("B", "")))
    timelogs = tuple(_read_timelog(d, t.get("A")) for t in tsk.findall("TLG"))
    grid = _read_grid(d, grid_el, zone_values, str(path)) if grid_el is not None else None
    dvc = root.find("DVC")
    return TaskData(pfds[0].get("C"), boundary, tuple(zones), timelogs, grid, int(root.get("DataTransferOrigin")),
                    int(tsk.get("G")), int(dvc.get("D"), 16) if dvc is not None else 0,
                    dvc.get("B", "") if dvc is not None else TaskData.device_designator)
