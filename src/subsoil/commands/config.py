"""``subsoil config show``: print a preset with every value's unit and source."""

from __future__ import annotations

from ..config import format_preset, preset_names, read_preset
from ..machine import load_machine
from ._common import add_json, emit

KINDS = ("machine", "field")


def register(sub) -> None:
    p = sub.add_parser("config", help="show presets and their provenance")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True, parser_class=type(p))
    show = verbs.add_parser("show", help="print a preset: value, unit and source of every parameter")
    show.add_argument("--preset", default="nh8160-subsoiler", metavar="NAME|FILE")
    show.add_argument("--kind", choices=KINDS, default="machine", help="machine (default) or field preset")
    add_json(show)
    show.set_defaults(func=run_show)
    lst = verbs.add_parser("list", help="list the presets shipped with subsoil")
    add_json(lst)
    lst.set_defaults(func=run_list)


def run_show(args) -> int:
    table, where = read_preset(args.kind, args.preset)
    if args.kind == "machine":
        load_machine(args.preset)  # validate the whole preset before showing it
    else:
        from ..plant.field import load_field  # noqa: PLC0415 (field presets are optional to import)

        load_field(args.preset)
    emit(args, table, format_preset(table, where))
    return 0


def run_list(args) -> int:
    names = {kind: preset_names(kind) for kind in KINDS}
    text = "\n".join(f"{kind} presets: {', '.join(n) or '(none)'}" for kind, n in names.items())
    emit(args, names, text)
    return 0
