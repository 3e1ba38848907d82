"""Typed, validated configuration from TOML presets.

Every physical number of subsoil lives in a preset, written as an inline table that carries its unit
and where it comes from::

    [hitch]
    gain = { value = 0.197, unit = "m/(V s^2)", source = "paper", note = "eq. (5): 197 mm/V" }

``source`` is one of :data:`SOURCES`. A section's schema is a frozen dataclass whose fields are declared
with :func:`param` (unit and bounds) or are themselves such dataclasses (sub-sections). :func:`build`
is the one place where a table is checked against its schema: missing and unknown keys, wrong types,
wrong units and out-of-range values all raise :class:`~subsoil.errors.ConfigError` naming the key and
the file.

Presets ship inside the package under ``presets/<kind>s/<name>.toml``; a user passes either such a
name or a path to a file of their own.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from .errors import ConfigError

__all__ = [
    "SOURCES",
    "param",
    "build",
    "read_preset",
    "suggestion",
    "preset_names",
    "preset_kinds",
    "DEFAULT_PRESETS",
    "default_preset",
    "provenance",
    "format_preset",
]

#: Allowed values of a parameter's ``source``: ``paper`` is the Saeys et al. paper this system implements;
#: ``literature`` another publication, cited in the note; ``reconstructed`` a value the paper lost,
#: rebuilt from its own design facts.
SOURCES = ("paper", "literature", "reconstructed", "assumed", "calibrated", "measured", "illustrative")

T = TypeVar("T")
#: Preset kinds whose folder under ``presets/`` is the plural; every other kind's folder is its name
#: (``identification``, ``design``, ``realtime``, ``compaction``, ``simulation``, ``trials``).
_PLURAL = {"machine": "machines", "field": "fields"}
#: the shipped preset each kind is read from when the user names none ("default" for the kinds not listed)
DEFAULT_PRESETS = {"machine": "nh8160-subsoiler", "field": "field-a", "trials": "paper", "compaction": "mapping",
                   "sensors": "can-module"}


def default_preset(kind: str) -> str:
    """Name of the shipped preset of ``kind`` used when none is given."""
    return DEFAULT_PRESETS.get(kind, "default")


def param(
    unit: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
) -> Any:
    """Declare a configuration field with its unit and admissible range.

    ``unit`` is the unit the preset must state ("1" for dimensionless, "" for text and flags).
    ``gt/ge/lt/le`` bound numeric values (and every element of a list).
    """
    meta = {"unit": unit, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "doc": doc}
    return dataclasses.field(metadata={"subsoil": meta})


def suggestion(key: str, known: list[str]) -> str:
    """A message's tail naming the entry of ``known`` nearest a misspelt ``key`` (empty if none is near)."""
    close = difflib.get_close_matches(key, known, n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _check_number(value: Any, where: str, meta: dict, want: type) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    if want is int and not isinstance(value, int):
        raise ConfigError(f"{where}: expected a whole number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{where}: must be finite, got {value!r}")
    for bound, test, word in (
        ("gt", lambda v, b: v > b, ">"),
        ("ge", lambda v, b: v >= b, ">="),
        ("lt", lambda v, b: v < b, "<"),
        ("le", lambda v, b: v <= b, "<="),
    ):
        b = meta.get(bound)
        if b is not None and not test(value, b):
            raise ConfigError(f"{where}: must be {word} {b:g}, got {value:g}")
    return want(value)


def _check_value(value: Any, where: str, meta: dict, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected text, got {type(value).__name__} {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(f"{where}: must be one of {', '.join(meta['choices'])}, got {value!r}")
        return value
    if hint in (float, int):
        return _check_number(value, where, meta, hint)
    if origin is tuple:
        (elem, *_rest) = typing.get_args(hint)
        if not isinstance(value, list):
            what = "names" if elem is str else "numbers"
            raise ConfigError(f"{where}: expected a list of {what}, got {type(value).__name__}")
        if elem is str and not value:
            raise ConfigError(f"{where}: must name at least one of {', '.join(meta['choices'] or ())}")
        # "file: 'key'" -> "file: 'key[i]'": the element named as the user would index it
        at = (lambda i: f"{where[:-1]}[{i}]'") if where.endswith("'") else (lambda i: f"{where}[{i}]")
        items = tuple(_check_value(v, at(i), meta, elem) for i, v in enumerate(value))
        if elem is str and len(set(items)) < len(items):
            raise ConfigError(f"{where}: names an entry twice: {', '.join(value)}")
        return items
    raise TypeError(f"unsupported configuration type {hint!r} at {where}")  # a schema bug, not input


def build(cls: type[T], table: Any, *, where: str, section: str = "") -> T:
    """Check ``table`` against the dataclass schema ``cls`` and return the frozen instance.

    ``where`` names the file for messages; ``section`` is the dotted key of ``table`` in it.
    """
    prefix = f"{section}." if section else ""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: '{section}' must be a table")
    hints = typing.get_type_hints(cls)
    # what a preset may set: the param() fields and the sections; the others (filled in by the loader,
    # e.g. a field's identified tables) keep their defaults and are unknown keys to a preset
    fields = {f.name: f for f in dataclasses.fields(cls)
              if f.metadata.get("subsoil") is not None or dataclasses.is_dataclass(hints[f.name])
              or f.default is dataclasses.MISSING}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        key = unknown[0]
        # a TOML table that is not a { value = ... } entry is a section: say so, as the file shows it
        what = "section '[{}]'" if isinstance(table[key], dict) and "value" not in table[key] else "key '{}'"
        raise ConfigError(f"{where}: unknown {what.format(prefix + key)}{suggestion(key, list(fields))}")
    values = {}
    for name, f in fields.items():
        key = f"{prefix}{name}"
        hint = hints[name]
        if name not in table:
            if f.default is not dataclasses.MISSING:
                continue
            what = f"section '[{key}]'" if dataclasses.is_dataclass(hint) else f"key '{key}'"
            raise ConfigError(f"{where}: missing {what}")
        entry = table[name]
        if dataclasses.is_dataclass(hint):
            values[name] = build(hint, entry, where=where, section=key)
            continue
        meta = f.metadata.get("subsoil")
        if meta is None:
            raise TypeError(f"{cls.__name__}.{name} is not declared with param()")
        if not isinstance(entry, dict) or "value" not in entry:
            raise ConfigError(
                f"{where}: '{key}' must be {{ value = ..., unit = \"{meta['unit']}\", source = ... }}"
            )
        extra = sorted(set(entry) - {"value", "unit", "source", "note"})
        if extra:
            raise ConfigError(f"{where}: '{key}' has unknown field '{extra[0]}'")
        unit = entry.get("unit", "")
        if unit != meta["unit"]:
            raise ConfigError(f"{where}: '{key}' must be in '{meta['unit']}', got '{unit}'")
        source = entry.get("source")
        if source not in SOURCES:
            raise ConfigError(f"{where}: '{key}' needs a source, one of {', '.join(SOURCES)}")
        values[name] = _check_value(entry["value"], f"{where}: '{key}'", meta, hint)
    try:
        return cls(**values)
    except ConfigError as exc:  # cross-field checks in __post_init__ do not know the file
        raise ConfigError(f"{where}: {exc}") from None


def _preset_dir(kind: str) -> Any:
    folder = resources.files("subsoil") / "presets" / _PLURAL.get(kind, kind)
    if not folder.is_dir():
        raise ValueError(f"no preset kind {kind!r}")  # a programming error, not user input
    return folder


def preset_kinds() -> list[str]:
    """Every preset kind shipped with subsoil: one per folder under ``presets/``."""
    singular = {folder: kind for kind, folder in _PLURAL.items()}
    root = resources.files("subsoil") / "presets"
    return sorted(singular.get(p.name, p.name) for p in root.iterdir() if p.is_dir() and not p.name.startswith("_"))


def preset_names(kind: str) -> list[str]:
    """Names of the presets of ``kind`` ('machine', 'field', 'realtime', ...) shipped with subsoil."""
    return sorted(p.name[:-5] for p in _preset_dir(kind).iterdir() if p.name.endswith(".toml"))


def read_preset(kind: str, name_or_path: str | Path) -> tuple[dict, str]:
    """Read a preset by shipped name or file path; return its table and a name for messages.

    The one reader of every preset kind: a shipped name is looked up in ``presets/<kind>s`` (machine,
    field) or ``presets/<kind>``; anything ending in ``.toml`` or holding a ``/`` is a file path.
    """
    text_path = str(name_or_path)
    if text_path.endswith(".toml") or "/" in text_path or Path(text_path).exists():
        path = Path(text_path)
        if path.is_dir():
            article = "an" if kind[0] in "aeiou" else "a"
            raise ConfigError(f"{path}: is a directory, expected {article} {kind} preset file (.toml)")
        if not path.is_file():
            raise ConfigError(f"{path}: no such {kind} preset file")
        where, data = str(path), path.read_bytes()
    else:
        res = _preset_dir(kind) / f"{text_path}.toml"
        if not res.is_file():
            names = ", ".join(preset_names(kind))
            raise ConfigError(f"unknown {kind} preset '{text_path}' (available: {names})")
        where, data = f"{kind} preset '{text_path}'", res.read_bytes()
    try:
        # utf-8-sig: an editor's byte-order mark is not a TOML syntax error
        return tomllib.loads(data.decode("utf-8-sig")), where
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: not valid TOML ({exc})") from None


def provenance(table: dict, prefix: str = "") -> list[tuple[str, Any, str, str, str]]:
    """Flatten a preset table into ``(key, value, unit, source, note)`` rows, in file order."""
    rows = []
    for key, entry in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(entry, dict) and "value" in entry:
            rows.append(
                (dotted, entry["value"], entry.get("unit", ""), entry.get("source", ""), entry.get("note", ""))
            )
        elif isinstance(entry, dict):
            rows.extend(provenance(entry, f"{dotted}."))
        else:
            rows.append((dotted, entry, "", "", ""))
    return rows


def format_preset(table: dict, where: str) -> str:
    """Human table of a preset: key, value, unit, source and note."""
    rows = provenance(table)
    width = max((len(r[0]) for r in rows), default=10)
    lines = [f"# {where}", f"{'key':<{width}}  {'value':>14}  {'unit':<12} {'source':<13} note"]
    for key, value, unit, source, note in rows:
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        lines.append(f"{key:<{width}}  {shown:>14}  {unit:<12} {source:<13} {note}")
    return "\n".join(lines)
