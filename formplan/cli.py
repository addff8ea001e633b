"""The ``formplan`` command line.

Each subcommand lives in its own module under :mod:`formplan.commands` with two functions:
``register(subparsers)`` adds its parser (and sets ``func``), ``run(args) -> int`` does the work.
A user's mistake raises :class:`formplan.errors.FormplanError`; :func:`main` prints its one line
and exits with code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from formplan.errors import FormplanError

#: Subcommands in the order ``--help`` lists them; a module that is not there yet is skipped.
COMMANDS = ("scenarios", "check", "stress", "plan", "run", "bench", "table1")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own usage errors: exit 2, one line
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available subcommand."""
    parser = _Parser(
        prog="formplan",
        description="Plan and control formations of spherical robots searching for a radiation leak.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"formplan.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"formplan.commands.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code (0 ok, 1 mission failed, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except FormplanError as exc:
        print(f"formplan {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("formplan: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
