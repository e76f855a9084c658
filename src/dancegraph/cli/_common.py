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


def add_tempo_octave(parser: argparse.ArgumentParser) -> None:
    """Add ``--tempo-octave half|double|tracked`` (the user's override of the automatic
    dancing tempo octave, :mod:`dancegraph.audio.octave`)."""
    parser.add_argument("--tempo-octave", choices=("half", "double", "tracked"), default=None,
                        help="halve the beats (keeping the phase with the stronger onsets) "
                        "or double them (midpoints) after the automatic tempo octave "
                        "choice; 'tracked' keeps the tracker's own level")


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
