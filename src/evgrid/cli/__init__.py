"""The ``evgrid`` command line: one module per subcommand, errors as one line.

Each subcommand module exposes ``register(subparsers)``, which adds its parser and sets
``func`` (a callable taking the parsed ``argparse.Namespace`` and returning an exit code).

:func:`main` is the one place that decides which failures are anticipated: a user mistake
(:class:`evgrid.errors.EvgridError`), a file the OS refuses (permissions, a path through a file,
a full or read-only disk), too little memory, or an image too large to decode is printed as
``error: ...`` with exit status 2. Ctrl-C, SIGTERM and SIGHUP stop a run the same way (every
output is left as it was before the run) with exit status 128 + the signal's number. Anything else
is a bug in evgrid and keeps its traceback.
"""

from __future__ import annotations

import argparse
import difflib
import errno
import importlib
import signal
import sys
from collections.abc import Sequence

from evgrid.errors import EvgridError

# Subcommand modules, in the order ``evgrid --help`` lists them.
_COMMANDS = ("demo", "run", "batch", "thresholds", "replay")

#: OS errors a user can cause or fix (anything else from the OS is reported as a bug).
_ANTICIPATED_ERRNO = {
    errno.EACCES, errno.EPERM, errno.EEXIST, errno.ENOENT, errno.ENOTDIR, errno.EISDIR,
    errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.ENAMETOOLONG, errno.ELOOP, errno.EMFILE,
}


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is so that it stops as it does on Ctrl-C."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum, frame) -> None:
    raise Stopped(signum)


class _StopSignals:
    """Turn SIGTERM and SIGHUP into :class:`Stopped` for the length of one command.

    A signal the parent process set to be ignored (``nohup`` ignores SIGHUP) stays ignored.
    """

    def __enter__(self) -> _StopSignals:
        self._saved = {}
        import threading

        if threading.current_thread() is not threading.main_thread():
            return self
        for name in ("SIGTERM", "SIGHUP"):
            signum = getattr(signal, name, None)
            if signum is None:
                continue
            current = signal.getsignal(signum)
            if current is signal.SIG_IGN:
                continue
            self._saved[signum] = current
            signal.signal(signum, _raise_stopped)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._saved.items():
            signal.signal(signum, handler)


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return None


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


def _reject_unknown(parser: argparse.ArgumentParser, command: str | None, extras) -> None:
    """Report unknown arguments with the subcommand's usage and the nearest known option."""
    action = _subparsers(parser)
    sub = action.choices.get(command) if action is not None and command else None
    target = sub or parser
    known = [o for a in target._actions for o in a.option_strings]
    hints = []
    for extra in extras:
        if extra.startswith("-"):
            close = difflib.get_close_matches(extra.split("=", 1)[0], known, n=1, cutoff=0.6)
            if close:
                hints.append(f"did you mean {close[0]}?")
    message = f"unrecognized arguments: {' '.join(extras)}"
    target.error(message + (f" ({'; '.join(hints)})" if hints else ""))


def describe_error(err: BaseException) -> str | None:
    """The one-line message of an anticipated failure, or None for a bug (keep its traceback).

    Parameters
    ----------
    err : BaseException

    Returns
    -------
    str or None
    """
    if isinstance(err, EvgridError):
        return " ".join(str(err).split()) or type(err).__name__
    if isinstance(err, MemoryError):
        detail = " ".join(str(err).split())
        return (
            "not enough memory" + (f" ({detail})" if detail else "") + "; use a smaller --size "
            "or a coarser --resolution, or process fewer steps"
        )
    bomb = getattr(sys.modules.get("PIL.Image"), "DecompressionBombError", None)
    if bomb is not None and isinstance(err, bomb):
        return f"image too large to decode safely: {' '.join(str(err).split())}"
    if isinstance(err, OSError) and err.errno in _ANTICIPATED_ERRNO:
        reason = err.strerror or str(err)
        paths = [p for p in (err.filename, getattr(err, "filename2", None)) if p is not None]
        return f"{reason}: " + " -> ".join(repr(str(p)) for p in paths) if paths else reason
    return None


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extras = parser.parse_known_args(argv)
    if extras:
        _reject_unknown(parser, getattr(args, "command", None), extras)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with _StopSignals():
            return int(args.func(args) or 0)
    except KeyboardInterrupt as err:
        signum = err.signum if isinstance(err, Stopped) else signal.SIGINT
        name = signal.Signals(signum).name
        print("error: interrupted" if name == "SIGINT" else f"error: stopped by {name}",
              file=sys.stderr)
        return 128 + int(signum)
    except Exception as err:
        message = describe_error(err)
        if message is None:
            raise  # a bug in evgrid: keep the traceback
        print(f"error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
