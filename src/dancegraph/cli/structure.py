"""Subcommands of the ``structure`` part of dancegraph: ``structure``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_force, add_tempo_octave, print_json, warn


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "structure", help="bars, phrases and sections of a song",
        description="Find the beats (or read --beats), then the bars, phrases and labelled "
        "sections (A, B, A, C ...) of a song. Prints a table, or JSON with --json.")
    p.add_argument("audio", metavar="AUDIO", help="wav, flac, ogg or mp3 file")
    p.add_argument("--beats", metavar="FILE", help="beat times file instead of detection")
    p.add_argument("--json", action="store_true", help="print the structure as JSON (seconds)")
    p.add_argument("--plot", metavar="PNG",
                   help="save waveform, beats, downbeats, self-similarity and sections")
    add_tempo_octave(p)
    add_force(p)
    p.set_defaults(func=cmd_structure)


def cmd_structure(args: argparse.Namespace) -> int:
    """``dancegraph structure AUDIO [--json] [--plot PNG] [--beats FILE]``."""
    import warnings

    from .._util import StageProgress, check_distinct
    from ..audio.io import load_audio
    from ..audio.onset import onset_features
    from ..audio.structure import analyze_structure
    from ..errors import InputError
    from ..pipeline import song_beats

    check_distinct({"--plot": args.plot}, {"AUDIO": args.audio, "--beats": args.beats})
    if args.plot:
        from ..render.plots import check_plot_path

        check_plot_path(args.plot, args.force)
    st = None
    with StageProgress() as bars:   # a bar line per stage, on a terminal only
        bars(0.0, "reading the song")
        y, sr = load_audio(args.audio)
        bars(0.2, "finding the beats")
        # one onset analysis (with its chromagram) for the beats and the sections
        features = onset_features(y, sr, chroma=True)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            beats = song_beats(y, sr, beats_file=args.beats, audio_name=str(args.audio),
                               tempo_octave=args.tempo_octave, require=False,
                               features=features)
        if len(beats.times) >= 2:
            bars(0.7, "finding the sections")
            st = analyze_structure(y, sr, beats, features=features)
    for w in caught:
        warn(f"{args.audio}: {w.message}")
    if st is None:
        raise InputError("no beats found (give --beats FILE)", path=args.audio)
    for note in st.notes:
        warn(f"{args.audio}: {note}")
    if args.json:
        print_json(st.to_json())
    else:
        print(f"bpm {st.bpm:.1f}  meter {st.meter}  bars {len(st.bars)}  "
              f"phrases of {st.phrase_bars} bars: {len(st.phrases)}")
        for s in st.sections:
            n = sum(1 for a, _ in st.phrases if s.start <= a < s.end)
            print(f"{s.start:8.2f} - {s.end:8.2f} s  section {s.label}  ({n} phrases)")
    if args.plot:
        from ..render.plots import plot_structure

        with StageProgress() as bars:
            bars(0.9, "plotting")
            plot_structure(y, sr, st, args.plot, force=args.force,
                           title=Path(args.audio).name)
    return 0
