"""Subcommand ``batch``: dance a catalogue of songs, one task per song."""

from __future__ import annotations

import argparse
from typing import Any

from .._util import check_output_dir
from ..errors import InputError
from ..graph.params import MAX_FPS
from ..limits import VIDEO_FPS_RANGE, describe
from ._common import add_seed, number_arg
from .dance import add_param, add_preset, dance_options, search_params

#: Options of ``dancegraph batch`` passed through to every song's ``run_dance``:
#: (flags, run_dance keyword, argparse keywords). An option left unset is not passed, so
#: a new option of run_dance is one line here.
PASS_THROUGH: tuple[tuple[tuple[str, ...], str, dict[str, Any]], ...] = (
    (("--fps",), "fps", {"type": number_arg(0, MAX_FPS, unit="fps"), "default": None,
                         "help": f"output frame rate, at most {MAX_FPS:g} (default 30)"}),
)


def add_backend(parser: argparse.ArgumentParser) -> None:
    """Add ``--workers N`` and ``--scheduler ADDRESS`` (Dask; see dancegraph.distributed)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=1, metavar="N",
                   help="worker processes on this machine (a Dask LocalCluster when N > 1; "
                   "default 1: in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the tasks on the Dask cluster at ADDRESS (e.g. tcp://host:8786)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "batch", help="dance many songs (one task per song, on one or many workers)",
        description="Dance every song (files, or the audio files of folders) into "
        "OUTDIR/<song name>/ with the same seed and options, and write OUTDIR/summary.csv "
        "(song, folder, status, seconds, bpm, mean |sigma-1|, BAS, error). A NAME.beats "
        "file beside a song gives its beats. A finished song (its folder holds done.json) "
        "is skipped on a rerun unless --force; one song's failure does not stop the others "
        "(the exit status is 2 when any song failed).")
    p.add_argument("songs", nargs="+", metavar="SONG_OR_DIR", help="songs or folders of songs")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    p.add_argument("--library", metavar="DIR|GRAPH",
                   help="library folder or graph file (default: DANCEGRAPH_LIBRARY, the "
                   "fetched library, else the embedded one); loaded once and shared with "
                   "every worker")
    add_seed(p, help="random seed of every song (default 0)")
    p.add_argument("--video", action="store_true", help="also render each dance.mp4")
    for flags, dest, kwargs in PASS_THROUGH:
        p.add_argument(*flags, dest=dest, **kwargs)
    add_preset(p)
    add_param(p)
    add_backend(p)
    p.add_argument("--force", action="store_true",
                   help="dance finished songs again and replace existing song folders")
    p.set_defaults(func=cmd_batch)


def cmd_batch(args: argparse.Namespace) -> int:
    """``dancegraph batch SONG_OR_DIR ... -o OUTDIR``."""
    from ..batch import find_songs, run_batch
    from ..distributed import check_backend

    check_output_dir(args.output)
    check_backend(args.workers, args.scheduler)
    options: dict[str, Any] = {"params": search_params(args), **dance_options(args)}
    for _, dest, _ in PASS_THROUGH:
        value = getattr(args, dest)
        if value is not None:
            options[dest] = value
    fps = options.pop("fps", 30.0)
    if args.video and not VIDEO_FPS_RANGE[0] <= fps <= VIDEO_FPS_RANGE[1]:
        raise InputError(f"--fps {fps:g} with --video: a video's frame rate must be in "
                         f"{describe(VIDEO_FPS_RANGE)}")
    songs = find_songs(args.songs)
    result = run_batch(songs, args.output, library=args.library, seed=args.seed,
                       video=args.video, force=args.force, workers=args.workers,
                       scheduler=args.scheduler, fps=fps, options=options, progress=None)
    done, skipped, failed = (result.count(s) for s in ("done", "skipped", "failed"))
    print(f"{len(result.rows)} songs: {done} danced, {skipped} already done, {failed} failed; "
          f"wrote {result.summary}")
    for r in result.rows:
        if r["status"] == "failed":      # an error naming the song's file already says it
            err = r["error"]
            print(f"failed: {err}" if err.startswith(r["song"] + ":")
                  else f"failed: {r['song']}: {err}")
    return 2 if failed else 0
