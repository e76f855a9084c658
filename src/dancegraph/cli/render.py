"""Subcommands of the ``render`` part of dancegraph: ``dancegraph render``."""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

from ..limits import MOTION_FPS_RANGE, VIDEO_FPS_RANGE, VIDEO_SIZE_RANGE, describe
from ._common import add_force, number_arg


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser(
        "render",
        help="render a dance (BVH/AMC) as an MP4 video with its music",
        description="Render a motion as a video: a shaded 3D figure on a floor grid with a "
                    "soft shadow, a following camera, a beat indicator, and the music "
                    "muxed in (needs ffmpeg).",
    )
    p.add_argument("motion", help="the dance: a .bvh (or .amc) file")
    p.add_argument("--music", required=True, help="the song (wav, flac, mp3, ...)")
    p.add_argument("-o", "--output", required=True,
                   help="output video (.mp4; .m4v, .mov or .mkv also work)")
    p.add_argument("--report", help="report.json of `dancegraph dance`: its beats are used "
                                    "(else the beats are tracked in the song)")
    p.add_argument("--size", default="1280x720", type=_parse_size,
                   help="WIDTHxHEIGHT in pixels, even numbers (default 1280x720)")
    p.add_argument("--fps", type=number_arg(*VIDEO_FPS_RANGE, low_open=False), default=30.0,
                   help=f"video frame rate, {describe(VIDEO_FPS_RANGE)} (default 30)")
    p.add_argument("--motion-fps", type=number_arg(*MOTION_FPS_RANGE, low_open=False),
                   default=None,
                   help="frame rate of the motion file, overriding a BVH header (or the "
                        "AMC default of 120)")
    add_force(p)
    p.set_defaults(func=_cmd_render)


def _parse_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    (w0, h0), (w1, h1) = VIDEO_SIZE_RANGE
    if w % 2 or h % 2 or not (w0 <= w <= w1 and h0 <= h <= h1):
        raise argparse.ArgumentTypeError(f"must be even numbers from {w0}x{h0} to {w1}x{h1}, "
                                         f"got {text!r}")
    return w, h


def report_beats(path: str | Path) -> dict[str, Any]:
    """Beat times (and downbeats, if any) from a report.json's ``"beats"`` entry.

    ``"beats"`` may be a list of seconds or an object with ``"times"`` (and optionally
    ``"downbeats"``); a top-level ``"downbeats"`` list is used too.
    """
    import numpy as np

    from ..errors import InputError

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("report not found", path=p) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a readable JSON report ({exc})", path=p) from None
    if not isinstance(data, dict) or "beats" not in data:
        raise InputError('no "beats" in the report', path=p)
    beats = data["beats"]
    down = data.get("downbeats")
    if isinstance(beats, dict):
        down = beats.get("downbeats", down)
        beats = beats.get("times")
    try:
        times = np.asarray(beats, dtype=np.float64).ravel()
        downs = None if down is None else np.asarray(down, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError('"beats" must be a list of times in seconds', path=p) from None
    if not np.all(np.isfinite(times)) or (downs is not None and not np.all(np.isfinite(downs))):
        raise InputError('"beats" holds non-finite times', path=p)
    return {"times": np.sort(times), "downbeats": downs}


def _cmd_render(args: argparse.Namespace) -> int:
    from .._util import StageProgress, check_distinct, check_writable
    from ..errors import InputError
    from ..motion.io import load_motion
    from ..render.video import check_video_path, render

    check_distinct({"-o": args.output},
                   {"MOTION": args.motion, "--music": args.music, "--report": args.report})
    check_video_path(args.output)
    check_writable(args.output, args.force)
    motion = load_motion(args.motion, fps=args.motion_fps)
    if motion.n_frames < 1:
        raise InputError("the motion has no frames (Frames: 0)", path=args.motion)
    beats = report_beats(args.report) if args.report else None
    frames: dict[str, Any] = {"n": 0, "n0": 0, "t0": None}
    t0 = time.perf_counter()
    with StageProgress() as bars:   # closed on an error too: it starts a line of its own

        def on_progress(fraction: float, message: str) -> None:
            bars(fraction, message)
            if message.startswith("frame "):
                frames["n"] = int(message.split()[1].split("/")[0])
                if frames["t0"] is None:    # the rate is timed from the first report on
                    frames["t0"], frames["n0"] = time.perf_counter(), frames["n"]

        out = render(motion, args.music, args.output, beats=beats, size=args.size,
                     fps=args.fps, force=args.force, on_progress=on_progress)
    t1 = time.perf_counter()
    print(out)
    n = frames["n"]
    timed = t1 - frames["t0"] if frames["t0"] is not None else 0.0
    rate = (n - frames["n0"]) / timed if timed > 0 and n > frames["n0"] else n / (t1 - t0)
    print(f"dancegraph: rendered {n} frames ({args.size[0]}x{args.size[1]}) in "
          f"{t1 - t0:.1f} s: {rate:.1f} frames/s", file=sys.stderr)
    return 0
