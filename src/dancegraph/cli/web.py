"""Subcommands of the ``web`` part of dancegraph: ``serve``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import count_arg, number_arg

_HOST_HELP = (
    "address to listen on (default 127.0.0.1: this machine only). Listening beyond "
    "loopback (e.g. 0.0.0.0) lets anyone who can reach the port upload audio and run "
    "dances on this machine's CPU and disk; the server then requires an access token "
    "(printed in its URL) from every client and accepts only IP addresses and the "
    "--allow-host names in the Host header")


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"must be in 0-65535, got {text!r}")
    return port


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "serve",
        help="run the local web app (pick a song, edit its tempo, dance in 3D)",
        description="Serve the dancegraph web app on this machine (three.js ships with "
                    "dancegraph, no Node needed). "
                    "Memory is bounded: decoded audio is kept in an LRU cache of "
                    "--audio-cache-mb, heavy work (analysis, tempo edits, dances, videos) "
                    "runs --jobs at a time, and at most --max-pending tasks wait.",
    )
    p.add_argument("--host", default="127.0.0.1", help=_HOST_HELP)
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="a host name clients may use to reach the server (repeatable; "
                        "needed with --host 0.0.0.0 to use a name rather than an IP)")
    p.add_argument("--port", type=_port, default=8000, help="port (default 8000; 0 picks one)")
    p.add_argument("--library", type=Path, default=None,
                   help="motion library folder (default: DANCEGRAPH_LIBRARY, the fetched "
                        "copy, else the embedded one)")
    p.add_argument("--graph", type=Path, default=None,
                   help="a saved motion graph to use instead of building one")
    p.add_argument("--songs", type=Path, default=None,
                   help="a folder of audio files offered as sample songs")
    p.add_argument("--max-upload-mb", type=number_arg(0), default=50.0,
                   help="largest upload accepted, MiB (default 50)")
    p.add_argument("--max-duration", type=number_arg(0), default=600.0,
                   help="longest song accepted or made by a tempo edit, seconds (default 600)")
    p.add_argument("--jobs", type=count_arg, default=2,
                   help="heavy tasks (analyses, tempo edits, dances, videos) run at once "
                        "(default 2)")
    # the old name: --workers now means Dask worker processes (graph build, batch)
    p.add_argument("--workers", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--max-pending", type=count_arg, default=32,
                   help="heavy tasks waiting or running at once; more get HTTP 503 (default 32)")
    p.add_argument("--audio-cache-mb", type=number_arg(0, low_open=False), default=256.0,
                   help="decoded audio kept in memory at most, MiB; least recently used "
                        "songs are dropped first (default 256)")
    p.add_argument("--max-connections", type=count_arg, default=64,
                   help="connections served at once; more get HTTP 503 (default 64)")
    p.add_argument("--job-ttl", type=number_arg(0), default=3600.0,
                   help="seconds finished jobs and unused uploads are kept (default 3600)")
    p.add_argument("--no-video", action="store_true", help="do not offer MP4 export")
    p.add_argument("--install-assets", action="store_true",
                   help="maintainers: refetch the pinned three.js files with npm if missing")
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    from ..errors import InputError, ToolMissingError
    from ..web import assets
    from ..web.server import ServerConfig, serve

    if args.workers is not None:
        raise InputError("serve --workers is now --jobs (concurrent heavy tasks; --workers "
                         f"means Dask worker processes elsewhere): use --jobs {args.workers}")
    if args.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {args.jobs}")
    if args.max_pending < 1 or args.max_connections < 1:
        raise InputError("--max-pending and --max-connections must be at least 1")
    if args.max_upload_mb <= 0 or args.max_duration <= 0 or args.audio_cache_mb < 0:
        raise InputError("--max-upload-mb and --max-duration must be positive, "
                         "--audio-cache-mb not negative")
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port must be in 0-65535, got {args.port}")
    # the graph loads on first use: a path that is not there would only fail every dance
    if args.graph is not None and not Path(args.graph).is_file():
        raise InputError("--graph: no such graph file", path=args.graph)
    graph = args.graph
    if graph is None and args.library is not None and Path(args.library).is_file():
        graph = args.library                 # --library lib.graph
    if graph is not None:  # read now: a file that is not a graph would fail every dance
        from ..graph.model import MotionGraph

        graph = MotionGraph.load(graph)
    if args.library is not None and not Path(args.library).exists():
        raise InputError("--library: no such library folder or graph file", path=args.library)
    if args.install_assets and assets.missing_assets():
        try:
            out = assets.install_assets()
        except RuntimeError as exc:
            raise ToolMissingError(str(exc)) from None
        print(f"dancegraph: installed three {assets.three_version()} into {out}", flush=True)
    config = ServerConfig(host=args.host, port=args.port, library=args.library,
                          graph=graph, songs_dir=args.songs,
                          allow_hosts=tuple(args.allow_host),
                          max_upload_mb=args.max_upload_mb, max_duration=args.max_duration,
                          jobs=args.jobs, max_pending=args.max_pending,
                          audio_cache_mb=args.audio_cache_mb,
                          max_connections=args.max_connections, job_ttl=args.job_ttl,
                          video=False if args.no_video else None)
    serve(config)
    return 0
