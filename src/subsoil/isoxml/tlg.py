"""The time log of ISO 11783-10 (annex on ``TLG`` files): an XML header and a binary file of records.

The header ``TLGnnnnn.XML`` is a ``TIM`` element that says what every record holds: a ``PTN`` whose
attributes present but empty are position fields stored in each record, and one ``DLV`` per process
data value that records may carry, each with its DDI and device element; a DLV's position in the
header is its index in the records. The binary ``TLGnnnnn.BIN`` is the records one after another,
little-endian, without padding::

    uint32  TimeStart, milliseconds since midnight
    uint16  TimeStart, days since 1980-01-01
    -- then the position fields the header's PTN lists, in this order --
    int32   PositionNorth, 1e-7 degree         (PTN A)
    int32   PositionEast, 1e-7 degree          (PTN B)
    int32   PositionUp, mm                     (PTN C)
    uint8   PositionStatus (0 no fix ... 5 RTK float, as the NMEA GGA fix quality)   (PTN D)
    uint16  PDOP, 0.1                          (PTN E)
    uint16  HDOP, 0.1                          (PTN F)
    uint8   NumberOfSatellites                 (PTN G)
    uint32  GpsUtcTime, ms since midnight      (PTN H)
    uint16  GpsUtcDate, days since 1980-01-01  (PTN I)
    -- then --
    uint8   number of values in this record, n
    n x (uint8 DLV index, int32 value in the DDI's resolution)

A value absent from a record (not measured in that cycle) is simply not listed in it. This module
reads and writes both parts and nothing else; what the values mean is :mod:`subsoil.isoxml.ddi`'s.
"""

from __future__ import annotations

import datetime as dt
import struct
from dataclasses import dataclass, field

import numpy as np
from lxml import etree

from ..errors import DataError

__all__ = ["POSITION_FIELDS", "DEGREE_PER_COUNT", "DOP_PER_COUNT", "TimeLogHeader", "TimeLogRecord", "encode_record", "encode",
           "decode", "encode_arrays", "decode_arrays", "header_element", "parse_header", "time_counts", "counts_of_times",
           "times_of_counts", "MS_PER_DAY"]

#: Position fields of a record: (name, PTN attribute, struct code), in the order a record holds them.
POSITION_FIELDS = (("north", "A", "i"), ("east", "B", "i"), ("up", "C", "i"), ("status", "D", "B"),
                   ("pdop", "E", "H"), ("hdop", "F", "H"), ("satellites", "G", "B"), ("gps_time", "H", "I"),
                   ("gps_date", "I", "H"))
_CODE = {name: code for name, _a, code in POSITION_FIELDS}

#: Resolution of PositionNorth and PositionEast in a record (ISO 11783-10): 1e-7 degree.
DEGREE_PER_COUNT = 1e-7
#: Resolution of PDOP and HDOP in a record (ISO 11783-10): 0.1.
DOP_PER_COUNT = 0.1

_EPOCH64 = np.datetime64("1980-01-01T00:00:00", "ms")  # ISO 11783-10: dates are days since 1980-01-01
MS_PER_DAY = 86_400_000
_VALUE = struct.Struct("<Bi")
_MAX_VALUES = 255  # the count byte and the DLV index are one byte each


@dataclass(frozen=True)
class TimeLogHeader:
    """What each record of a time log holds.

    Attributes
    ----------
    position : tuple of str
        Names of :data:`POSITION_FIELDS` present in every record (any order; records use the standard's).
    values : tuple of (int, str)
        ``(DDI, device element id)`` of each DLV; its position is the DLV index.
    """

    position: tuple[str, ...] = ()
    values: tuple[tuple[int, str], ...] = ()

    def __post_init__(self) -> None:
        unknown = [p for p in self.position if p not in _CODE]
        if unknown:
            raise DataError(f"time log: unknown position field {unknown[0]!r}")
        order = [name for name, _a, _c in POSITION_FIELDS if name in self.position]
        object.__setattr__(self, "position", tuple(order))
        if len(self.values) > _MAX_VALUES:
            raise DataError(f"time log: at most {_MAX_VALUES} DLVs, got {len(self.values)}")


@dataclass(frozen=True)
class TimeLogRecord:
    """One record: time (ms since midnight, days since 1980-01-01), position counts in the header's
    order, and ``(DLV index, value)`` pairs."""

    ms_of_day: int
    day: int
    position: tuple[int, ...] = ()
    values: tuple[tuple[int, int], ...] = field(default=())


def time_counts(t: dt.datetime) -> tuple[int, int]:
    """(milliseconds since midnight, days since 1980-01-01) of an aware datetime, in UTC."""
    if t.tzinfo is None:
        raise DataError("time log: a time without a time zone cannot be placed on the UTC day")
    ms, day = counts_of_times(np.datetime64(t.astimezone(dt.timezone.utc).replace(tzinfo=None), "ms"))
    return int(ms), int(day)


def counts_of_times(t) -> tuple[np.ndarray, np.ndarray]:
    """(milliseconds since midnight, days since 1980-01-01) of UTC times (datetime64)."""
    day, ms = np.divmod((np.asarray(t, "datetime64[ms]") - _EPOCH64).astype(np.int64), MS_PER_DAY)
    return ms, day


def times_of_counts(ms_of_day, day) -> np.ndarray:
    """UTC times (datetime64[ms]) of records' TimeStart."""
    return _EPOCH64 + (np.asarray(day, np.int64) * MS_PER_DAY + np.asarray(ms_of_day, np.int64)).astype("timedelta64[ms]")


_DTYPE = {"i": "<i4", "B": "u1", "H": "<u2", "I": "<u4"}


def _fixed_dtype(header: TimeLogHeader) -> np.dtype:
    """The part of a record every record has: time, position fields, value count (packed, no alignment)."""
    return np.dtype([("ms", "<u4"), ("day", "<u2"), *[(p, _DTYPE[_CODE[p]]) for p in header.position],
                     ("count", "u1")])


def _check_range(name: str, values: np.ndarray, dtype: str) -> None:
    info = np.iinfo(np.dtype(dtype))
    if values.size and (values.min() < info.min or values.max() > info.max):
        bad = values[(values < info.min) | (values > info.max)][0]
        raise DataError(f"time log: {name} {bad} does not fit its field ({info.min}..{info.max})")


def encode_arrays(header: TimeLogHeader, ms_of_day, day, position, counts, present) -> bytes:
    """The binary file of ``n`` records given as arrays.

    Parameters
    ----------
    ms_of_day, day : (n,) integer arrays
        TimeStart of each record.
    position : (n, len(header.position)) integer array
        Position counts in the header's order.
    counts, present : (len(header.values), n) arrays
        Each DLV's value and whether the record carries it; a record lists its values in DLV order.
    """
    ms, day = np.asarray(ms_of_day, np.int64), np.asarray(day, np.int64)
    n, k = ms.size, len(header.values)
    position = np.asarray(position, np.int64).reshape(n, len(header.position))
    counts = np.asarray(counts, np.int64).reshape(k, n)
    present = np.asarray(present, bool).reshape(k, n)
    if n and ((ms < 0) | (ms >= MS_PER_DAY) | (day < 0) | (day > 0xFFFF)).any():
        i = int(np.flatnonzero((ms < 0) | (ms >= MS_PER_DAY) | (day < 0) | (day > 0xFFFF))[0])
        raise DataError(f"time log: time {ms[i]} ms, day {day[i]} is not a time of a day since 1980")
    for j, p in enumerate(header.position):
        _check_range(p, position[:, j], _DTYPE[_CODE[p]])
    _check_range("value", counts[present], "<i4")
    fixed = np.zeros(n, _fixed_dtype(header))
    fixed["ms"], fixed["day"] = ms, day
    for j, p in enumerate(header.position):
        fixed[p] = position[:, j]
    m = present.sum(axis=0)
    fixed["count"] = m
    base = fixed.dtype.itemsize
    length = base + _VALUE.size * m
    offsets = (np.cumsum(length) - length).astype(np.int64)
    buf = np.zeros(int(length.sum()), np.uint8)
    buf[offsets[:, None] + np.arange(base)] = fixed.view(np.uint8).reshape(n, base)
    slot = np.cumsum(present, axis=0) - 1  # where each present value sits among its record's values
    for j in range(k):
        recs = np.flatnonzero(present[j])
        at = offsets[recs] + base + _VALUE.size * slot[j, recs]
        buf[at] = j
        buf[at[:, None] + np.arange(1, _VALUE.size)] = counts[j, recs].astype("<i4").view(np.uint8).reshape(-1, 4)
    return buf.tobytes()


def decode_arrays(header: TimeLogHeader, data: bytes, where: str = "time log") -> dict[str, np.ndarray]:
    """Records of a binary file as arrays: ``ms_of_day``, ``day``, ``position`` (n, p), ``counts`` and
    ``present`` (k, n). A file cut short, a DLV index the header lacks or a time past midnight is a
    :class:`DataError` naming the record."""
    dtype = _fixed_dtype(header)
    base, total, k = dtype.itemsize, len(data), len(header.values)
    starts, off = [], 0
    while off < total:  # the records' lengths chain: each is known only from its own count byte
        if off + base > total or off + base + _VALUE.size * data[off + base - 1] > total:
            raise DataError(f"{where}: record {len(starts) + 1} is cut short at byte {off} of {total}")
        starts.append(off)
        off += base + _VALUE.size * data[off + base - 1]
    buf = np.frombuffer(data, np.uint8)
    offsets = np.asarray(starts, np.int64)
    n = offsets.size
    fixed = buf[offsets[:, None] + np.arange(base)].copy().view(dtype).reshape(n)
    late = np.flatnonzero(fixed["ms"] >= MS_PER_DAY)
    if late.size:
        i = int(late[0])
        raise DataError(f"{where}: record {i + 1} (byte {offsets[i]}) has time {fixed['ms'][i]} ms, past midnight")
    counts, present = np.zeros((k, n), np.int64), np.zeros((k, n), bool)
    m = fixed["count"].astype(np.int64)
    for s in range(int(m.max()) if n else 0):
        recs = np.flatnonzero(m > s)
        at = offsets[recs] + base + _VALUE.size * s
        index = buf[at].astype(np.int64)
        if (index >= k).any():
            i = int(recs[np.flatnonzero(index >= k)[0]])
            raise DataError(f"{where}: record {i + 1} (byte {offsets[i]}) has DLV index {int(buf[at][index >= k][0])}; "
                            f"the header declares {k}")
        counts[index, recs] = buf[at[:, None] + np.arange(1, _VALUE.size)].copy().view("<i4").reshape(-1)
        present[index, recs] = True
    position = np.column_stack([fixed[p].astype(np.int64) for p in header.position]) if header.position \
        else np.zeros((n, 0), np.int64)
    return {"ms_of_day": fixed["ms"].astype(np.int64), "day": fixed["day"].astype(np.int64), "position": position,
            "counts": counts, "present": present}


def encode_record(header: TimeLogHeader, rec: TimeLogRecord) -> bytes:
    """The bytes of one record."""
    return encode(header, [rec])


def encode(header: TimeLogHeader, records) -> bytes:
    """The binary file of ``records``."""
    records = list(records)
    n, k = len(records), len(header.values)
    if any(len(r.position) != len(header.position) for r in records):
        raise DataError(f"time log: a record's position fields are not the header's {len(header.position)}")
    counts, present = np.zeros((k, n), np.int64), np.zeros((k, n), bool)
    for i, r in enumerate(records):
        for index, value in r.values:
            if not 0 <= index < k:
                raise DataError(f"time log: DLV index {index} is not in the header's {k}")
            counts[index, i], present[index, i] = value, True
    return encode_arrays(header, [r.ms_of_day for r in records], [r.day for r in records],
                         [r.position for r in records], counts, present)


def decode(header: TimeLogHeader, data: bytes, where: str = "time log") -> list[TimeLogRecord]:
    """Records of a binary file (values in DLV order); see :func:`decode_arrays`."""
    a = decode_arrays(header, data, where)
    return [TimeLogRecord(int(a["ms_of_day"][i]), int(a["day"][i]), tuple(int(v) for v in a["position"][i]),
                          tuple((j, int(a["counts"][j, i])) for j in range(len(header.values)) if a["present"][j, i]))
            for i in range(a["ms_of_day"].size)]


def header_element(header: TimeLogHeader) -> etree._Element:
    """The ``TIM`` root of a time log's XML header: start time and every listed field from the records."""
    tim = etree.Element("TIM", A="", D="4")  # D 4: effective (working) time
    if header.position:
        ptn = etree.SubElement(tim, "PTN")
        for name, attr, _code in POSITION_FIELDS:
            if name in header.position:
                ptn.set(attr, "")
    for number, det in header.values:
        etree.SubElement(tim, "DLV", A=f"{number:04X}", B="", C=det)
    return tim


def parse_header(root: etree._Element, where: str = "time log header") -> TimeLogHeader:
    """The header a ``TIM`` element describes. Fixed values in the header (an attribute with a value
    rather than empty) are not written by subsoil and are refused rather than misread."""
    if root.tag != "TIM":
        raise DataError(f"{where}: root element is {root.tag!r}, expected TIM")
    if root.get("A") != "":
        raise DataError(f"{where}: TIM A (start) must be empty: times are in the records")
    position: list[str] = []
    values: list[tuple[int, str]] = []
    for child in root:
        if child.tag == "PTN":
            for name, attr, _code in POSITION_FIELDS:
                v = child.get(attr)
                if v is None:
                    continue
                if v != "":
                    raise DataError(f"{where}: PTN {attr}={v!r} is a fixed value; only fields in the records are read")
                position.append(name)
        elif child.tag == "DLV":
            if child.get("B") != "":
                raise DataError(f"{where}: DLV {child.get('A')} has a fixed value; only values in the records are read")
            try:
                values.append((int(child.get("A", ""), 16), child.get("C", "")))
            except ValueError:
                raise DataError(f"{where}: DLV A={child.get('A')!r} is not a hex DDI") from None
    return TimeLogHeader(tuple(position), tuple(values))
