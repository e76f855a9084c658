"""Subcommands of the ``paper`` part of dancegraph: ``reproduce-paper``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .._util import check_output_dir
from ._common import add_force, count_arg


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "reproduce-paper", help="re-run the paper's section 6 (Tables 2-4)",
        description="Re-run the experiments of the paper's section 6 on stand-ins for its "
        "three songs (chosen by the rule in the README) and write Tables 2, 3 and 4 as "
        "Markdown and CSV beside the paper's figures, with histograms of the rescaling "
        "ratios. Without the shared music folder the songs are synthesised in code, and "
        "the tables say so.")
    p.add_argument("output", metavar="OUTDIR", help="output folder")
    p.add_argument("--sequences", type=count_arg, default=30, metavar="N",
                   help="dances per song and preset for Table 4, seeds 0..N-1 (default 30)")
    p.add_argument("--music", metavar="DIR",
                   help="the shared music folder (default: DANCEGRAPH_MUSIC, else "
                   "../shared/data/music when it exists, else synthesised songs); a "
                   "folder given here or in DANCEGRAPH_MUSIC must hold the songs")
    p.add_argument("--library", metavar="DIR|GRAPH", help="library folder or graph file")
    add_force(p)
    p.set_defaults(func=cmd_reproduce)


def _music_dir(arg: str | None) -> Path | None:
    from ..errors import InputError

    env = os.environ.get("DANCEGRAPH_MUSIC")
    given, where = (arg, "--music") if arg else (env, "DANCEGRAPH_MUSIC")
    if given:
        # A folder asked for by name must hold the songs: it is not replaced by the
        # synthesised ones (a misspelt --music gave synthetic tables).
        ann = Path(given) / "annotated"
        if not (ann.is_dir() and any(ann.glob("tutorial_easy_pop*"))
                and any(ann.glob("gtzan_disco*"))):
            raise InputError(f"{where}: not the shared music folder (it needs annotated/ "
                             "with the tutorial pop song and the GTZAN disco excerpt)",
                             path=given)
        return Path(given)
    guess = Path("..") / "shared" / "data" / "music"
    return guess if guess.is_dir() else None


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``dancegraph reproduce-paper OUTDIR``."""
    from ..pipeline import load_graph
    from ..reproduce import check_tables, reproduce_paper

    check_output_dir(args.output)   # before the graph is loaded (or built)
    check_tables(args.output, force=args.force)
    music = _music_dir(args.music)

    def show(fraction: float, message: str) -> None:
        if sys.stderr.isatty():
            print(f"\r[{100 * fraction:3.0f}%] {message:<50}", end="", file=sys.stderr,
                  flush=True)

    graph = load_graph(args.library)
    res = reproduce_paper(args.output, graph, music_dir=music,
                          sequences=args.sequences, force=args.force, progress=show)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    for s in res["songs"]:
        print(f"song {s.key}: {s.name} ({s.duration:.2f} s)")
    for r in res["table4"]:
        print(f"table 4, song {r['song']}, {r['preset']}: transition {r['transition']:.2f}, "
              f"other {r['other']:.2f}, average {r['average']:.2f} (paper "
              f"{r['paper_transition']:.2f} / {r['paper_other']:.2f} / "
              f"{r['paper_average']:.2f})")
    for f in res["files"]:
        print(f"wrote {f}")
    return 0
