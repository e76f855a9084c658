"""The ``dancegraph`` command line: git-style subcommands.

Each module in this package registers the subcommands of one part of the
mission (``motion``: convert/info, ``data``: fetch/cache, ``audio``: beats/eval-beats,
``tempo``: stretch,
``graph``: graph build/info/plot/walk, ``dance``: dance/demo, ``render``:
render, ``web``: serve, ``paper``: reproduce-paper, ``doctor``: doctor). Commands parse
arguments, call the library and print; they hold no logic of their own.

Every :class:`~dancegraph.errors.DanceGraphError` is printed as one line on
stderr and the process exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import DanceGraphError

__all__ = ["main", "build_parser"]

_MODULES = ("motion", "data", "audio", "structure", "tempo", "graph", "dance", "render", "web",
            "paper", "batch", "edit", "doctor")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every subcommand registered."""
    parser = argparse.ArgumentParser(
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
    """Run the command line; returns the exit status (0, 1 usage, 2 error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 1
    try:
        status = args.func(args)
    except DanceGraphError as exc:
        print(f"dancegraph: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dancegraph: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
