"""The ``dancegraph`` command line: git-style subcommands.

Each module in this package registers the subcommands of one part of the
mission (``motion``: convert/info, ``data``: fetch/cache, ``audio``: beats/eval-beats,
``tempo``: stretch,
``graph``: graph build/info/plot/walk, ``dance``: dance/demo, ``render``:
render, ``web``: serve, ``paper``: reproduce-paper, ``doctor``: doctor). Commands parse
arguments, call the library and print; they hold no logic of their own.

Every :class:`~dancegraph.errors.DanceGraphError` is printed as one line on
stderr and the process exits with status 2; so is a usage error (an unknown option, a
value out of range), checked before any work, and so is an :class:`OSError` the system
raises on a file (naming it) that the checks before the work could not foresee.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence
from typing import NoReturn

from .. import __version__
from ..errors import DanceGraphError

__all__ = ["main", "build_parser", "UsageError"]

_MODULES = ("motion", "data", "audio", "structure", "tempo", "graph", "dance", "render", "web",
            "paper", "batch", "edit", "doctor")


class UsageError(SystemExit):
    """A bad command line (unknown option, value out of range): its one line is printed
    on stderr; :func:`main` returns 2, ``parse_args`` alone exits with 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (and exit status 2)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise UsageError(2)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line on stderr (the library's warnings name their file)."""
    print(f"dancegraph: warning: {message}", file=sys.stderr if file is None else file)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every subcommand registered."""
    parser = _Parser(
        prog="dancegraph",
        description="Turn a song into a dance: beats, tempo editing, motion-graph choreography.",
    )
    parser.add_argument("--version", action="version", version=f"dancegraph {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _MODULES:
        module = importlib.import_module(f"{__name__}.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0; 1 no command given; 2 a bad
    command line or an error, in one line on stderr)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError:
        return 2
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 1
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            status = args.func(args)
    except DanceGraphError as exc:
        print(f"dancegraph: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dancegraph: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except OSError as exc:       # the system refused a file (a folder /proc will not hold,
        where = f"{exc.filename}: " if exc.filename else ""       # a full disk ...)
        print(f"dancegraph: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
