"""``formplan scenarios``: list the built-in scenarios."""

from __future__ import annotations

import argparse

from formplan.scenario import builtin_names, builtin_path, read_yaml


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help="list the built-in scenarios",
                       description="List the scenarios shipped with formplan (usable by name anywhere a "
                                   "SCENARIO argument is taken) and the files they live in.")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for name in builtin_names():
        doc = read_yaml(builtin_path(name))
        print(f"{name:<14} {doc.get('description', '')}")
        print(f"{'':<14} {builtin_path(name)}")
    return 0
