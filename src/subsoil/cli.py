"""The ``subsoil`` command line: parse, call the library, print.

Each sub-command lives in a module of :mod:`subsoil.commands` exposing ``register(subparsers)``; the
module adds its parser and sets ``func(args) -> int``. Modules are found by listing the package, so
adding a command never edits this file. Every error subsoil raises on purpose, and any
missing file, becomes one line on stderr and exit status 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import __version__
from .errors import SubsoilError

__all__ = ["main", "command_modules"]


def command_modules() -> list[str]:
    """Names of the sub-command modules (``subsoil.commands.*`` not starting with an underscore)."""
    from . import commands

    return sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's usage errors already exit 2; keep one line
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="subsoil", description="Automatic depth control of a subsoiler used as an on-line "
                     "soil compaction sensor, and the compaction maps it makes. Start with 'subsoil demo'.")
    parser.add_argument("--version", action="version", version=f"subsoil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in command_modules():
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; return its exit status (0 ok, 2 bad input or usage, 130 interrupted)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage error (already printed on one line), --help or --version
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SubsoilError as exc:
        print(f"subsoil {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the user named cannot be read or written
        name = f"{exc.filename}: " if exc.filename else ""
        print(f"subsoil {args.command}: error: {name}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except MemoryError:  # a job sized beyond the machine (e.g. --periods 100000): say so, not a traceback
        print(f"subsoil {args.command}: error: not enough memory for a job this large; make it smaller "
              f"(fewer runs or periods, a shorter length)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"subsoil {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
