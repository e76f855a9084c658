"""Subcommands of the directing part of dancegraph: ``edit`` and ``plan``."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from .._util import check_output_dir
from ..errors import InputError
from ._common import add_force, add_seed, print_json


def _range(text: str) -> tuple[float, float]:
    try:
        a, b = text.split("-", 1)
        t0, t1 = float(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START-END in seconds, got {text!r}") from None
    if not (math.isfinite(t0) and math.isfinite(t1) and t0 >= 0):
        raise argparse.ArgumentTypeError(f"START and END must be seconds from 0 on, got {text!r}")
    if not t0 < t1:
        raise argparse.ArgumentTypeError(f"START must be before END in {text!r}")
    return t0, t1


def _ints(text: str) -> list[int]:
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        out = []
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"expected segment indices I[,J...] (0 or more), "
                                         f"got {text!r}")
    return out


def _pair(text: str) -> tuple[int, int]:
    try:
        a, b = text.split("=", 1)
        i, seg = int(a), int(b)
    except ValueError:
        i = seg = -1
    if i < 0 or seg < 0:
        raise argparse.ArgumentTypeError(f"expected I=SEGMENT (indices 0 or more), got {text!r}")
    return i, seg


def _index(text: str) -> int:
    try:
        i = int(text)
    except ValueError:
        i = -1
    if i < 0:
        raise argparse.ArgumentTypeError(f"expected a segment index (0 or more), got {text!r}")
    return i


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "edit", help="edit a dance's plan: re-roll a range, pin, replace, retime",
        description="Apply edits to PLAN.json (written by `dancegraph dance`) and write "
        "OUTDIR/plan.json, dance.bvh and report.json. Order: the new beats or tempo edit "
        "(retime), then --pin/--unpin (indices of the input plan), then each --regenerate "
        "(seconds of the resulting song), then each --replace. An edit that cannot be "
        "satisfied writes nothing and names the join that failed.")
    p.add_argument("plan", metavar="PLAN.json", help="the plan to edit")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    p.add_argument("--library", metavar="DIR|GRAPH",
                   help="library folder or graph file: the one the plan was made with "
                        "(default: as for dance)")
    p.add_argument("--regenerate", action="append", default=[], type=_range,
                   metavar="START-END", help="re-search the beat sets overlapping this range "
                   "(seconds; repeatable; pinned segments are kept)")
    p.add_argument("--pin", action="append", default=[], type=_ints, metavar="I,J",
                   help="pin segments (indices as `dancegraph plan` lists them)")
    p.add_argument("--unpin", action="append", default=[], type=_ints, metavar="I",
                   help="unpin segments")
    p.add_argument("--replace", action="append", default=[], type=_pair, metavar="I=SEGMENT",
                   help="play graph SEGMENT at index I (see `dancegraph plan --candidates I`)")
    p.add_argument("--style", metavar="S", help="regenerate with segments of style S only")
    add_seed(p, default=None,
             help="seed of the regenerated parts (default: the plan's seed + 1)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--beats", metavar="FILE", help="retime onto these beat times")
    src.add_argument("--edit", action="append", default=[], metavar="START-END:RATE",
                     help="stretch a part of the song and retime the dance onto it")
    p.add_argument("--video", action="store_true", help="also render OUTDIR/dance.mp4")
    add_force(p)
    p.set_defaults(func=cmd_edit)

    p = sub.add_parser(
        "plan", help="show a dance's plan",
        description="Print PLAN.json as a table (time, beats, segment, clip, kind, style, "
        "sigma, pinned), or with --candidates I the segments that fit at index I.")
    p.add_argument("plan", metavar="PLAN.json")
    p.add_argument("--library", metavar="DIR|GRAPH", help="library folder or graph file")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--candidates", type=_index, metavar="I",
                   help="list the segments that fit at index I")
    p.set_defaults(func=cmd_plan)


def cmd_edit(args: argparse.Namespace) -> int:
    """``dancegraph edit PLAN.json -o OUTDIR ...``."""
    from ..pipeline import run_edit
    from .dance import summary

    if not (args.regenerate or args.pin or args.unpin or args.replace or args.beats
            or args.edit):
        raise InputError("nothing to edit: give --regenerate, --pin, --unpin, --replace, "
                         "--beats or --edit")
    if args.style is not None and not args.style.strip():
        raise InputError("--style: no style named (e.g. --style salsa)")
    if args.seed is not None and not (args.regenerate or args.beats or args.edit):
        raise InputError("--seed applies to --regenerate and to a retime (--beats/--edit): "
                         "nothing else is searched")
    if args.style is not None and not args.regenerate:
        raise InputError("--style applies to --regenerate (the style of the re-searched "
                         "parts)")
    check_output_dir(args.output)
    if args.edit:
        from ..audio.tsm import parse_edit

        for text in args.edit:
            parse_edit(text)
    result = run_edit(args.plan, args.output, library=args.library,
                      regenerate=args.regenerate, pin=[i for g in args.pin for i in g],
                      unpin=[i for g in args.unpin for i in g], replace=args.replace,
                      style=args.style, seed=args.seed, beats_file=args.beats,
                      edits=tuple(args.edit), video=args.video, force=args.force)
    print(summary(result))
    return 0


def _table(rows: list[dict[str, Any]]) -> str:
    head = ["#", "time", "beats", "segment", "clip", "kind", "style", "sigma", "pinned"]
    body = []
    for i, r in enumerate(rows):
        body.append([str(i), f"{r['t_start']:.2f}-{r['t_end']:.2f}",
                     "lead/tail" if r["set"] < 0 else f"{r['beat_start']}-{r['beat_end']}",
                     "fresh" if r["segment"] < 0 else str(r["segment"]), str(r["clip"]),
                     str(r["kind"]) + (" (t)" if r["transition"] else ""),
                     r.get("style") or "-", f"{r['sigma']:.3f}", "pin" if r["pinned"] else ""])
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in body]
    return "\n".join(lines)


def cmd_plan(args: argparse.Namespace) -> int:
    """``dancegraph plan PLAN.json [--json] [--candidates I]``."""
    from ..pipeline import load_graph
    from ..synth.choreography import fill_anchors, load_plan, plan_json
    from ..synth.edit import candidates

    graph = load_graph(args.library, fps=load_plan(args.plan).fps)
    plan = load_plan(args.plan, graph)
    if args.candidates is not None:
        found = candidates(fill_anchors(plan, graph), args.candidates, graph=graph)
        rows = [{k: v for k, v in c.items() if k not in ("blend", "_joins")} for c in found]
        if args.json:
            print_json({"total": found.total, "candidates": rows})
        elif not rows:
            print(f"nothing else fits at {args.candidates}", file=sys.stderr)
        else:
            print(f"{found.total} fit at {args.candidates}"
                  + (f", the best {len(rows)} listed" if found.total > len(rows) else ""))
            for c in rows:
                print(f"{c['segment']:>6}  {c['clip']:<24} {c['kind']:<5} sigma "
                      f"{c['sigma']:.3f}  {c['join']:<26} {c['chain']}")
        return 0
    data = plan_json(plan, graph)
    if args.json:
        print_json(data)
        return 0
    print(f"music: {data['music']}  {len(data['beats']['times'])} beats  "
          f"{len(data['sets'])} sets  seed {data['search']['seed']}")
    print(_table(data["segments"]))
    return 0
