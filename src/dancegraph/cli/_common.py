"""Helpers shared by the subcommand modules."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def add_force(parser: argparse.ArgumentParser) -> None:
    """Add the standard ``--force`` flag (overwrite existing outputs)."""
    parser.add_argument("--force", action="store_true",
                        help="overwrite existing output files")


def print_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout."""
    json.dump(obj, sys.stdout, indent=2, sort_keys=False, default=_default)
    sys.stdout.write("\n")


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def warn(message: str) -> None:
    """Print a one-line warning on stderr."""
    print(f"dancegraph: warning: {message}", file=sys.stderr)
