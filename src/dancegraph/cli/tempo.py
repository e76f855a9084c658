"""Subcommands of the ``tempo`` part of dancegraph: ``stretch``."""

from __future__ import annotations

import argparse

from ..limits import RATE_RANGE, describe
from ._common import add_force, number_arg, print_json


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "stretch",
        help="change the tempo of a song or of parts of it (WSOLA, pitch kept)",
        description=(
            "Change the tempo of IN without changing its pitch (WSOLA) and write OUT "
            "(format from its extension: .wav, .flac, .ogg, .mp3). Either the whole song "
            "(--rate) or segments (--edit START-END:RATE or START-END@BPM, seconds of the "
            "original; repeatable). --beats-out writes the beats of --beats-in moved "
            "through the tempo map."),
    )
    p.add_argument("input", metavar="IN", help="input audio file")
    p.add_argument("output", metavar="OUT", help="output audio file")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--rate", type=number_arg(*RATE_RANGE, low_open=False), metavar="R",
                   help=f"tempo factor for the whole song, in {describe(RATE_RANGE)} (1.25 = "
                   "25%% faster)")
    g.add_argument("--edit", action="append", metavar="START-END:RATE|START-END@BPM",
                   help="tempo edit of a segment (seconds of the original); repeatable")
    p.add_argument("--beats-in", metavar="FILE",
                   help="beat times of IN (one time in seconds per line)")
    p.add_argument("--beats-out", metavar="FILE",
                   help="write the --beats-in times mapped to the edited song")
    add_force(p)
    p.set_defaults(func=run_stretch)


def run_stretch(args: argparse.Namespace) -> int:
    """``dancegraph stretch``: load, stretch or edit, save audio (and mapped beats)."""
    from .._util import check_distinct, check_writable
    from ..audio.beats import read_beats_file, write_beats_file
    from ..audio.io import check_audio_extension, check_audio_output, load_audio, save_audio
    from ..audio.tsm import TimeMap, edit_tempo, parse_edit, stretch
    from ..errors import InputError

    if args.beats_out and not args.beats_in:
        raise InputError("--beats-out needs --beats-in (the beats to map)")
    if args.beats_in and not args.beats_out:
        raise InputError("--beats-in needs --beats-out (the file for the mapped beats)")
    out = check_audio_extension(args.output)        # before the work, not after it
    check_distinct({"OUT": out, "--beats-out": args.beats_out},
                   {"IN": args.input, "--beats-in": args.beats_in})
    check_writable(out, args.force)
    if args.beats_out:
        check_writable(args.beats_out, args.force)
    edits = [parse_edit(e) for e in args.edit] if args.edit else []

    y, sr = load_audio(args.input, mono=False)
    check_audio_output(out, sr, 1 if y.ndim == 1 else y.shape[1])   # before the stretching
    beats = read_beats_file(args.beats_in, end=y.shape[0] / sr) if args.beats_in else None
    if y.ndim == 2 and y.shape[1] == 1:
        y = y[:, 0]
    if args.rate is not None:
        edited = stretch(y, sr, args.rate)
        tmap = TimeMap.constant(args.rate, y.shape[0] / sr)
    else:
        edited, tmap = edit_tempo(y, sr, edits)
    save_audio(out, edited, sr, force=args.force)
    report = {"input": str(args.input), "output": str(out), "sr": sr,
              "duration_in": round(y.shape[0] / sr, 6),
              "duration_out": round(edited.shape[0] / sr, 6),
              "breakpoints_original": [round(float(t), 6) for t in tmap.original],
              "breakpoints_edited": [round(float(t), 6) for t in tmap.edited]}
    if beats is not None and args.beats_out:
        write_beats_file(args.beats_out, tmap.to_edited(beats), force=args.force)
        report["beats_out"] = str(args.beats_out)
        report["n_beats"] = int(beats.size)
    print_json(report)
    return 0
