"""Subcommands of the ``dance`` part of dancegraph: ``dance`` and ``demo``."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .._util import check_output_dir
from ..errors import InputError
from ..limits import BPM_RANGE, describe
from ..synth.params import PRESETS, REPEAT_MODES, SearchParams, preset
from ._common import add_force, add_seed, add_tempo_octave, add_tracker, number_arg, tracker_choice


def _param_help() -> str:
    """``--param``'s help: every search parameter with its default (from SearchParams)."""
    def text(v: Any) -> str:
        if isinstance(v, tuple):
            return ",".join(str(k) for k in v)
        return str(v).lower() if isinstance(v, bool) or v is None else str(v)

    pairs = ", ".join(f"{n}={text(v)}" for n, v in SearchParams().as_dict().items())
    return ("set a search parameter (repeatable), e.g. --param beam=32 --param "
            f"set_sizes=1,2; defaults: {pairs}")


def add_param(parser: argparse.ArgumentParser) -> None:
    """Add the repeatable ``--param NAME=VALUE`` (validated by :class:`SearchParams`)."""
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help=_param_help())


def search_params(args: argparse.Namespace) -> SearchParams:
    """The :class:`SearchParams` of ``--preset`` and ``--param`` over it (an InputError
    names a bad one)."""
    params = SearchParams.from_strings(args.param, base=preset(args.preset).search)
    style, repeats = getattr(args, "style", None), getattr(args, "repeats", None)
    if (style is not None or repeats is not None) and not params.structure:
        raise InputError("--style and --repeats follow the song's structure, which the "
                         f"{args.preset} preset does not (use --preset default)")
    changes: dict[str, Any] = {}
    if style is not None:
        changes["style"] = tuple(x.strip() for x in style.split(",") if x.strip())
        if not changes["style"]:         # was every style, as without --style
            raise InputError(f"--style {style!r}: no style named (e.g. --style salsa)")
    if repeats is not None:
        changes["repeats"] = repeats
    return SearchParams.from_kwargs(params, **changes) if changes else params


def dance_options(args: argparse.Namespace) -> dict:
    """run_dance's preset, tracker and foot-lock keywords of the parsed options."""
    conf = preset(args.preset)
    tracker, kw = tracker_choice(args, conf.tracker)
    if kw is not None and (tracker or conf.tracker) == conf.tracker:
        kw = {**conf.tracker_params, **kw}
    return {"preset": args.preset, "tracker": tracker, "tracker_params": kw,
            "foot_lock": args.foot_lock, "tempo_octave": args.tempo_octave}


def add_preset(parser: argparse.ArgumentParser) -> None:
    """Add ``--preset``, ``--foot-lock/--no-foot-lock`` and the tracker options."""
    parser.add_argument("--preset", choices=tuple(PRESETS), default="default",
                        help="'paper': the paper's system as published (its tracker, causal "
                        "filter, one beat per set, equation 5, linear warp, no foot "
                        "locking; README table); 'default': ours (default: %(default)s)")
    parser.add_argument("--foot-lock", action=argparse.BooleanOptionalAction, default=None,
                        help="lock the feet in place during contacts (default: on; off in "
                        "the paper preset)")
    parser.add_argument("--style", metavar="STYLE[,STYLE]",
                        help="dance only with clips of these styles (e.g. salsa or "
                        "salsa,ballet; default: every style of the library, one per section)")
    parser.add_argument("--repeats", choices=REPEAT_MODES, default=None,
                        help="a repeated section plays the motif of its first occurrence "
                        "again (same), its mirror image (mirror: needs a library built with "
                        "`graph build --mirror`), a variation keeping its big actions (vary), "
                        "or new material (off) (default: vary)")
    add_tracker(parser)
    add_tempo_octave(parser)


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "dance", help="choreograph a dance to a song",
        description="Find the beats of AUDIO, search the motion graph for segments that "
        "fill the beats, warp them onto the beats, lock the feet, and write "
        "OUTDIR/dance.bvh and OUTDIR/report.json.")
    p.add_argument("audio", nargs="?", help="the song (wav, flac, ogg, mp3)")
    p.add_argument("--plan", metavar="PLAN.json",
                   help="play this plan (written by dance or edit) without searching; the "
                   "song comes from the plan")
    p.add_argument("--library", metavar="DIR|GRAPH",
                   help="library folder or graph file (default: DANCEGRAPH_LIBRARY, the "
                   "fetched library, else the embedded one)")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    add_seed(p)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--beats", metavar="FILE", help="beat times file (one time per line)")
    src.add_argument("--bpm", type=number_arg(*BPM_RANGE, low_open=False, unit="bpm"),
                     metavar="B",
                     help="skip beat detection: a steady grid at B bpm from the first strong "
                     f"onset ({describe(BPM_RANGE)})")
    p.add_argument("--edit", action="append", default=[], metavar="START-END:RATE|START-END@BPM",
                   help="stretch a part of the song first (repeatable); the dance follows "
                   "the edited song, written beside the dance")
    p.add_argument("--video", action="store_true", help="also render OUTDIR/dance.mp4")
    add_preset(p)
    add_param(p)
    add_force(p)
    p.set_defaults(func=cmd_dance)

    p = sub.add_parser(
        "demo", help="dance to the built-in demo song",
        description="Write a dance (BVH, report, and a video when ffmpeg is available) to a "
        "demo song synthesised in code (drums, bass, chords, a tempo change), or to "
        "--music.")
    p.add_argument("--music", metavar="AUDIO", help="dance to this song instead")
    p.add_argument("--library", metavar="DIR|GRAPH", help="library folder or graph file")
    p.add_argument("-o", "--output", default="dancegraph-demo", metavar="DIR",
                   help="output folder (default ./dancegraph-demo)")
    add_seed(p)
    add_preset(p)
    add_param(p)
    add_force(p)
    p.set_defaults(func=cmd_demo)


def _say(message: str) -> None:
    print(f"dancegraph: {message}", file=sys.stderr)


def _progress(args: argparse.Namespace):
    """One tqdm bar per stage on a terminal (the video's frames with rate and ETA)."""
    from .._util import StageProgress

    bars = StageProgress()
    return bars if bars.enable else None


def _close(bars) -> None:
    """End the stage under way's bar line, so an error (or a note) starts a line of its
    own instead of running on after ``finding the beats: 0.0 s``."""
    if bars is not None:
        bars.close()


def _notes(result: dict[str, Any]) -> None:
    for note in result["report"].get("notes") or ():
        _say(f"note: {note}")


def _fmt(v: Any, spec: str = ".2f") -> str:
    return "n/a" if v is None else format(v, spec)


def summary(result: dict[str, Any]) -> str:
    """The short summary ``dance`` and ``demo`` print."""
    rep = result["report"]
    m = rep["metrics"]
    base = m.get("baseline_random_walk") or {}
    sets = {s["set"] for s in rep["segments"] if s["set"] >= 0}
    sig = [s["sigma"] for s in rep["segments"] if s["set"] >= 0]
    lines = [
        f"music: {rep['music']}  bpm {rep['bpm']:.1f}  beats {len(rep['beats'])}  "
        f"beat sets {len(sets)} (filled {100 * m['beat_sets_filled']:.0f}%)",
        f"segments {len(rep['segments'])}  mean sigma {_fmt(sum(sig) / len(sig) if sig else None)}"
        f"  mean |sigma-1| {_fmt(m['mean_abs_sigma_minus_1'], '.3f')}",
        f"BAS (FACT) {_fmt(m['bas_fact'], '.3f')} vs random walk "
        f"{_fmt(base.get('bas_fact'), '.3f')};  BAS (Bailando) {_fmt(m['bas_bailando'], '.3f')} vs "
        f"{_fmt(base.get('bas_bailando'), '.3f')}",
        f"foot skating {_fmt(m['foot_skate'], '.3f')} m/s (before locking "
        f"{_fmt(m['foot_skate_before'], '.3f')})",
    ]
    if "library" in rep:
        lines.append(f"library: {rep['library']['name']}")
    for key, label in (("bvh", "dance"), ("report_json", "report"), ("plan_json", "plan"),
                       ("audio", "edited song"),
                       ("video", "video")):
        if key in result:
            lines.append(f"wrote {label}: {result[key]}")
    return "\n".join(lines)


def cmd_dance(args: argparse.Namespace) -> int:
    """``dancegraph dance AUDIO -o OUTDIR``."""
    check_output_dir(args.output)          # before any work, as every option below
    if args.edit:
        from ..audio.tsm import parse_edit

        for text in args.edit:
            parse_edit(text)
    params = search_params(args)
    tracking = [o for o, v in (("--tracker", args.tracker), ("--order", args.order),
                               ("--cutoff", args.cutoff), ("--zero-phase", args.zero_phase))
                if v is not None]
    if args.plan is not None:
        from ..pipeline import run_plan

        if args.audio is not None:
            raise InputError("give AUDIO or --plan, not both (the plan names its song)")
        ignored = [o for o, v in (
            ("--seed", args.seed != 0), ("--beats", args.beats is not None),
            ("--bpm", args.bpm is not None), ("--edit", bool(args.edit)),
            ("--preset", args.preset != "default"), ("--foot-lock", args.foot_lock is not None),
            ("--style", args.style is not None), ("--repeats", args.repeats is not None),
            ("--tempo-octave", args.tempo_octave is not None), ("--param", bool(args.param)))
            if v] + tracking
        if ignored:
            raise InputError(f"--plan plays the plan as it was made: {', '.join(ignored)} "
                             "cannot change it (use `dancegraph edit PLAN.json`, or dance "
                             "the song again)")
        bars = _progress(args)
        try:
            result = run_plan(args.plan, args.output, library=args.library, video=args.video,
                              force=args.force, on_progress=bars)
        finally:
            _close(bars)
        print(summary(result))
        return 0
    if args.audio is None:
        raise InputError("give the song AUDIO (or --plan PLAN.json)")
    if tracking and (args.beats is not None or args.bpm is not None):
        raise InputError(f"{', '.join(tracking)}: no beats are tracked with "
                         f"{'--beats' if args.beats is not None else '--bpm'}")
    options = dance_options(args)
    from ..pipeline import run_dance

    bars = _progress(args)
    try:
        result = run_dance(args.audio, args.output, library=args.library, seed=args.seed,
                           beats_file=args.beats, bpm=args.bpm, edits=tuple(args.edit),
                           video=args.video, force=args.force, on_progress=bars,
                           params=params, **options)
    finally:
        _close(bars)
    _notes(result)
    print(summary(result))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``dancegraph demo [--music AUDIO] [--library DIR] [-o DIR]``."""
    check_output_dir(args.output)
    params = search_params(args)
    options = dance_options(args)
    from ..batch import _DANCE_REMEDY
    from ..errors import DanceGraphError
    from ..pipeline import run_demo

    bars = _progress(args)
    try:
        result = run_demo(args.music, library=args.library, out_dir=args.output,
                          force=args.force, seed=args.seed, on_progress=bars, notify=_say,
                          params=params, **options)
    except DanceGraphError as exc:
        if not exc.reason.endswith(_DANCE_REMEDY):
            raise
        # dance's remedy names --bpm and --beats, which demo does not have
        new = type(exc)(exc.reason[:-len(_DANCE_REMEDY)] + "; give the tempo with "
                        f"`dancegraph dance {args.music} --bpm B` (or beat times with "
                        "--beats FILE)", path=exc.path, line=exc.line)
        if "remedy" in exc.__dict__:
            new.remedy = exc.remedy
        raise new from None
    finally:
        _close(bars)
    _notes(result)
    print(summary(result))
    print(f"music: {result['music']}")
    if "video_skipped" in result:
        print(f"no video: {result['video_skipped']}")
    return 0
