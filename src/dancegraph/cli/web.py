"""Subcommands of the ``web`` part of dancegraph: ``serve``."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "serve",
        help="run the local web app (pick a song, edit its tempo, dance in 3D)",
        description="Serve the dancegraph web app on this machine (three.js ships with "
                    "dancegraph, no Node needed).",
    )
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks one)")
    p.add_argument("--library", type=Path, default=None,
                   help="motion library folder (default: DANCEGRAPH_LIBRARY, the fetched "
                        "copy, else the embedded one)")
    p.add_argument("--graph", type=Path, default=None,
                   help="a saved motion graph to use instead of building one")
    p.add_argument("--songs", type=Path, default=None,
                   help="a folder of audio files offered as sample songs")
    p.add_argument("--max-upload-mb", type=float, default=50.0,
                   help="largest upload accepted, MiB (default 50)")
    p.add_argument("--max-duration", type=float, default=600.0,
                   help="longest song accepted, seconds (default 600)")
    p.add_argument("--workers", type=int, default=2, help="dance jobs run at once (default 2)")
    p.add_argument("--job-ttl", type=float, default=3600.0,
                   help="seconds finished jobs and uploads are kept (default 3600)")
    p.add_argument("--no-video", action="store_true", help="do not offer MP4 export")
    p.add_argument("--install-assets", action="store_true",
                   help="maintainers: refetch the pinned three.js files with npm if missing")
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    from ..errors import InputError, ToolMissingError
    from ..web import assets
    from ..web.server import ServerConfig, serve

    if args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.max_upload_mb <= 0 or args.max_duration <= 0:
        raise InputError("--max-upload-mb and --max-duration must be positive")
    if args.install_assets and assets.missing_assets():
        try:
            out = assets.install_assets()
        except RuntimeError as exc:
            raise ToolMissingError(str(exc)) from None
        print(f"dancegraph: installed three {assets.three_version()} into {out}", flush=True)
    config = ServerConfig(host=args.host, port=args.port, library=args.library,
                          graph=args.graph, songs_dir=args.songs,
                          max_upload_mb=args.max_upload_mb, max_duration=args.max_duration,
                          workers=args.workers, job_ttl=args.job_ttl,
                          video=False if args.no_video else None)
    serve(config)
    return 0
