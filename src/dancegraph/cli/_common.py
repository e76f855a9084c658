"""Helpers shared by the subcommand modules."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..errors import InputError

#: The beat trackers of ``--tracker``.
TRACKERS = ("default", "paper")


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


def add_tracker(parser: argparse.ArgumentParser, *, preset_default: bool = True) -> None:
    """Add ``--tracker`` and the paper tracker's ``--order``, ``--cutoff``, ``--zero-phase``."""
    parser.add_argument("--tracker", choices=TRACKERS, default=None,
                        help="beat tracker: 'default' (spectral flux, tempo prior, HMM) or "
                        "'paper' (the paper's low-pass volume peaks; section 4.1) (default: "
                        + ("the preset's" if preset_default else "default") + ")")
    g = parser.add_argument_group("paper tracker (--tracker paper)")
    g.add_argument("--order", type=int, metavar="N",
                   help="Butterworth low-pass order (default 4)")
    g.add_argument("--cutoff", type=float, metavar="HZ",
                   help="Butterworth low-pass cutoff in Hz (default 150)")
    g.add_argument("--zero-phase", action=argparse.BooleanOptionalAction, default=None,
                   help="filter forwards and backwards (no delay; order N acts as 2N) "
                   "instead of the paper's causal filter (default: causal in the paper "
                   "preset, zero-phase otherwise)")


def tracker_choice(args: argparse.Namespace, default: str = "default"
                   ) -> tuple[str | None, dict | None]:
    """``(tracker, tracker_params)`` of the parsed options; paper options with the other
    tracker are an InputError. ``tracker_params`` is None when none was given."""
    tracker = args.tracker
    kw: dict = {}
    if args.order is not None:
        kw["order"] = args.order
    if args.cutoff is not None:
        kw["cutoff_hz"] = args.cutoff
    if args.zero_phase is not None:
        kw["zero_phase"] = args.zero_phase
    effective = tracker or default
    if kw and effective != "paper":
        given = [o for o, k in (("--order", "order"), ("--cutoff", "cutoff_hz"),
                                ("--zero-phase", "zero_phase")) if k in kw]
        raise InputError(f"{', '.join(given)}: an option of the paper tracker, not of the "
                         f"{effective!r} one (add --tracker paper)")
    if kw and args.order is not None and args.order < 1:
        raise InputError(f"--order must be at least 1, got {args.order}")
    if kw and args.cutoff is not None and not args.cutoff > 0:
        raise InputError(f"--cutoff must be > 0 Hz, got {args.cutoff}")
    return tracker, (kw or None)
