"""What a TaskData set holds, as subsoil reads and writes it: frozen dataclasses in SI units, WGS 84.

Geometries are shapely objects in longitude/latitude (x east, y north, degrees); values are keyed by
the DDI table's keys (:mod:`subsoil.isoxml.ddi`) and held in the DDI's SI unit, NaN where a record or
a cell has none. The XML and binary encodings are :mod:`subsoil.isoxml.taskdata`'s and
:mod:`subsoil.isoxml.tlg`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TimeLog", "TreatmentZone", "Grid", "TaskData"]


@dataclass(frozen=True)
class TimeLog:
    """Logged points: one record each.

    Attributes
    ----------
    time : numpy.ndarray of datetime64[ms]
        UTC time of each record.
    lat_deg, lon_deg : numpy.ndarray
        WGS 84 position [deg].
    up_m : numpy.ndarray or None
        Height above the ellipsoid or sea level as the receiver gives it [m]; None when not logged.
    status : numpy.ndarray or None
        Position status (ISO 11783-10 PositionStatus: 0 no fix, 1 GNSS, 2 DGNSS, 4 RTK fixed, 5 RTK float).
    hdop : numpy.ndarray or None
        Horizontal dilution of precision of each record's fix (HDOP, 0.1 resolution); None when not logged.
    satellites : numpy.ndarray or None
        Satellites in use for each record's fix; None when not logged.
    values : dict of str to numpy.ndarray
        Process data by DDI key, SI units, NaN where a record lacks the value.
    """

    time: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    up_m: np.ndarray | None = None
    status: np.ndarray | None = None
    values: dict = field(default_factory=dict)
    hdop: np.ndarray | None = None
    satellites: np.ndarray | None = None

    def __len__(self) -> int:
        return int(np.asarray(self.time).size)


@dataclass(frozen=True)
class TreatmentZone:
    """A treatment zone: its code, outline (lon/lat; None for a zone that only holds values, as a
    grid's does), process data values by DDI key in SI units, and designator."""

    code: int
    geometry: object = None
    values: dict = field(default_factory=dict)
    designator: str = ""


@dataclass(frozen=True)
class Grid:
    """A type-2 grid: cells of a fixed size in degrees from a south-west corner, one value per layer.

    ``values`` maps DDI key to a ``(rows, columns)`` array in SI units with row 0 at the *south* edge
    and column 0 at the west (the order of the grid file), NaN where a cell has no value.
    """

    south_deg: float
    west_deg: float
    cell_north_deg: float
    cell_east_deg: float
    values: dict
    zone_code: int = 0

    @property
    def shape(self) -> tuple[int, int]:
        return np.shape(next(iter(self.values.values())))

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre latitudes (south to north) and longitudes (west to east) [deg]."""
        rows, cols = self.shape
        return (self.south_deg + (np.arange(rows) + 0.5) * self.cell_north_deg,
                self.west_deg + (np.arange(cols) + 0.5) * self.cell_east_deg)


@dataclass(frozen=True)
class TaskData:
    """One task on one partfield, with the device that did (or is to do) it.

    ``origin`` is the DataTransferOrigin (1 from a farm management system: a prescription; 2 from the
    machine: a log); ``task_status`` the TaskStatus (1 planned, 4 completed); ``client_name`` the
    64-bit ISO 11783-5 NAME of the device that logged, needed only with time logs.
    """

    designator: str
    boundary: object = None
    zones: tuple[TreatmentZone, ...] = ()
    timelogs: tuple[TimeLog, ...] = ()
    grid: Grid | None = None
    origin: int = 1
    task_status: int = 1
    client_name: int = 0
    device_designator: str = "subsoiler"
