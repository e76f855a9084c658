"""Subcommands of the ``data`` part of dancegraph: ``fetch``, ``cache info``, ``cache clear``."""

from __future__ import annotations

import argparse
import sys

from .._util import check_output_dir
from ._common import number_arg, print_json

MAX_TIMEOUT = 3600.0
"""Longest ``fetch --timeout`` (seconds)."""


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "fetch",
        help="download the CMU dance library into the cache (sha256-verified)",
        description="Download the CMU dance clips (subjects 05 and 60, 37 files, ~40 MB) "
                    "and verify every sha256. Files already verified are skipped; a failed "
                    "or corrupt download leaves nothing behind. The data was obtained from "
                    "mocap.cs.cmu.edu (created with funding from NSF EIA-0196217).",
    )
    p.add_argument("--dest", metavar="DIR",
                   help="target folder (default: the user cache, <cache>/library/cmu)")
    p.add_argument("--base-url", metavar="URL", default=None,
                   help="server root in CMU's layout {URL}/{SS}/{SS}_{TT}.amc "
                        "(default http://mocap.cs.cmu.edu/subjects)")
    p.add_argument("--from-dir", metavar="DIR",
                   help="import a local copy (flat 05_02.amc, 05.asf ...) instead of downloading")
    p.add_argument("--clips", metavar="LIST",
                   help="comma-separated subset, e.g. 05_02,05_03 or a subject 60 "
                        "(default: all)")
    p.add_argument("--timeout", type=number_arg(0, MAX_TIMEOUT, unit="s"), default=60.0,
                   metavar="S", help=f"network timeout in seconds, at most {MAX_TIMEOUT:g} "
                   "(default 60)")
    p.add_argument("--force", action="store_true",
                   help="fetch again even files already present and verified")
    p.set_defaults(func=_fetch)

    c = sub.add_parser("cache", help="show or empty the dancegraph cache",
                       description="The cache holds the fetched library, built motion graphs "
                                   "and decoded audio (DANCEGRAPH_CACHE overrides its place).")
    csub = c.add_subparsers(dest="cache_command", metavar="ACTION")
    info = csub.add_parser("info", help="where the cache is, its size and contents")
    info.add_argument("--json", action="store_true", help="print a JSON object")
    info.set_defaults(func=_cache_info)
    clear = csub.add_parser("clear", help="empty the cache")
    clear.add_argument("--keep-library", action="store_true",
                       help="keep the fetched CMU library; delete only derived data")
    clear.set_defaults(func=_cache_clear)
    c.set_defaults(func=lambda args: (c.print_help(sys.stderr), 1)[1])


def _fetch(args: argparse.Namespace) -> int:
    from .. import data

    if args.dest is not None:
        check_output_dir(args.dest)
    clips = args.clips.split(",") if args.clips is not None else None
    result = data.fetch(args.dest, base_url=args.base_url or data.DEFAULT_BASE_URL,
                        from_dir=args.from_dir, force=args.force, clips=clips,
                        timeout=args.timeout)
    verb = "imported" if args.from_dir else "downloaded"
    print(f"{verb} {len(result.fetched)} file(s) ({_mb(result.bytes)}), "
          f"{len(result.skipped)} already verified; library: {result.dest}")
    print("The data was obtained from mocap.cs.cmu.edu; the database was created with "
          "funding from NSF EIA-0196217.")
    return 0


def _cache_info(args: argparse.Namespace) -> int:
    from .. import cache

    info = cache.cache_info()
    if args.json:
        print_json(info)
        return 0
    print(f"cache: {info['path']}")
    print(f"size:  {_mb(info['bytes'])} in {info['files']} file(s)")
    if not info["entries"]:
        print("empty")
    for name, e in info["entries"].items():
        print(f"  {name + '/':<12} {_mb(e['bytes']):>10}  {e['files']} file(s)")
    lib = info["library"]
    n_total = lib["present"] + len(lib["missing"])
    if lib["complete"]:
        state = "complete"
    else:
        state = f"{lib['present']} of {n_total} files; run `dancegraph fetch`"
    print(f"library: {lib['path']} ({state})")
    return 0


def _cache_clear(args: argparse.Namespace) -> int:
    from .. import cache

    out = cache.clear_cache(keep_library=args.keep_library)
    what = ", ".join(out["removed"]) if out["removed"] else "nothing"
    print(f"cleared {out['path']}: removed {what} ({_mb(out['bytes'])})")
    return 0
