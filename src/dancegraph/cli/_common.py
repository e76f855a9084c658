"""Helpers shared by the subcommand modules."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import Any

from ..errors import InputError
from ..limits import SEED_RANGE

#: The beat trackers of ``--tracker``.
TRACKERS = ("default", "paper")


def seed_arg(text: str) -> int:
    """argparse ``type`` of ``--seed``: a whole number in :data:`dancegraph.limits.SEED_RANGE`.

    Examples
    --------
    >>> seed_arg("7")
    7
    >>> seed_arg("-1")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: must be a whole number from 0 to 4294967295, got '-1'
    """
    lo, hi = SEED_RANGE
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"must be a whole number from {lo} to {hi}, "
                                         f"got {text!r}")
    return value


def count_arg(text: str) -> int:
    """argparse ``type`` of a count (``--sequences``, ``--workers``): a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return value


def number_arg(low: float, high: float = math.inf, *, low_open: bool = True,
               unit: str = "") -> Callable[[str], float]:
    """An argparse ``type`` for a finite number in ``(low, high]`` (``[low, high]`` when
    not ``low_open``): frame rates, durations, timeouts, sizes.

    Examples
    --------
    >>> fps = number_arg(0, 240, unit="fps")
    >>> fps("30")
    30.0
    >>> fps("nan")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: must be a number in (0, 240] fps, got 'nan'
    """
    span = (f"in {'(' if low_open else '['}{low:g}, {high:g}]" if math.isfinite(high)
            else f"{'>' if low_open else '>='} {low:g}")
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        ok = math.isfinite(value) and (value > low if low_open else value >= low) \
            and value <= high
        if not ok:
            raise argparse.ArgumentTypeError(f"must be a number {span}{suffix}, "
                                             f"got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def add_seed(parser: argparse.ArgumentParser, help: str = "random seed (default 0)",
             default: int | None = 0) -> None:
    """Add ``--seed`` (validated by :func:`seed_arg`)."""
    parser.add_argument("--seed", type=seed_arg, default=default, metavar="N", help=help)


def add_strict(parser: argparse.ArgumentParser) -> None:
    """Add ``--strict``: refuse a library with an unreadable clip
    (``DANCEGRAPH_STRICT_LIBRARY=1``)."""
    parser.add_argument("--strict", action="store_true",
                        help="refuse a library with a clip that cannot be read, instead of "
                        "leaving the clip out with a warning (default: on when "
                        "DANCEGRAPH_STRICT_LIBRARY=1)")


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
    g.add_argument("--order", type=count_arg, metavar="N",
                   help="Butterworth low-pass order (default 4)")
    g.add_argument("--cutoff", type=number_arg(0, unit="Hz"), metavar="HZ",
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
