"""The ``evgrid`` command line: one module per subcommand, errors as one line.

Each subcommand module exposes ``register(subparsers)``, which adds its parser and sets
``func`` (a callable taking the parsed ``argparse.Namespace`` and returning an exit code).
A user mistake surfaces as :class:`evgrid.errors.EvgridError` (or ``ValueError``) and is
printed as ``error: ...`` with exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from evgrid.errors import EvgridError

# Subcommand modules, in the order ``evgrid --help`` lists them.
_COMMANDS = ("demo", "run", "batch", "thresholds", "replay")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evgrid",
        description="Evidential occupancy grids and dynamic object detection from conflict pairs.",
    )
    from evgrid import __version__

    parser.add_argument("--version", action="version", version=f"evgrid {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module(f"evgrid.cli.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (EvgridError, ValueError, FileNotFoundError, KeyboardInterrupt) as err:
        if isinstance(err, KeyboardInterrupt):
            print("error: interrupted", file=sys.stderr)
            return 130
        message = " ".join(str(err).split()) or type(err).__name__
        print(f"error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
