"""Subcommands of the ``graph`` part of dancegraph: ``graph build|info|plot|walk``.

``graph build`` takes the build parameters as ``--fps`` and a repeatable
``--param NAME=VALUE``, both validated by :class:`~dancegraph.graph.params.BuildParams`.
Heavy modules are imported inside the commands, for start-up time.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._util import check_writable
from ..errors import InputError
from ..graph.params import MAX_FPS, BuildParams
from ._common import add_force, add_seed, add_strict, number_arg, print_json, warn
from .batch import add_backend

__all__ = ["register", "MAX_FPS", "MAX_WALK_SECONDS"]

MAX_WALK_SECONDS = 3600.0
"""Longest ``graph walk --seconds`` (an hour)."""

GRAPH_EXTENSIONS = (".graph", ".npz")
"""File names ``graph build -o`` writes (a graph is an npz archive)."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    g = sub.add_parser("graph", help="build and inspect motion graphs",
                       description="Motion graphs: key-pose segments of a mocap library "
                       "joined by natural succession and blended Kovar transitions.")
    gs = g.add_subparsers(dest="graph_command", metavar="SUBCOMMAND")

    p = gs.add_parser("build", help="build the motion graph of a library folder",
                      description="Load LIBRARY (a folder of ASF/AMC or BVH clips), segment "
                      "it at key poses, compute transitions and write one graph file.")
    p.add_argument("library", nargs="?", default=None,
                   help="library folder (default: DANCEGRAPH_LIBRARY, the copy fetched "
                   "by `dancegraph fetch`, else the embedded one)")
    p.add_argument("-o", "--output", required=True, help="output graph file (e.g. lib.graph)")
    p.add_argument("--fps", type=number_arg(0, MAX_FPS, unit="fps"), default=BuildParams.fps,
                   help=f"graph frame rate, at most {MAX_FPS:g} (default {BuildParams.fps:g})")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a build parameter (repeatable), e.g. --param max_out=6; names: "
                   + ", ".join(n for n in BuildParams.names() if n not in ("fps", "weights")))
    p.add_argument("--skeleton", metavar="NAME",
                   help="reference skeleton every clip is retargeted onto (e.g. 05.asf or "
                   "a BVH file name; default: the skeleton with the most frames)")
    p.add_argument("--exact", action="store_true",
                   help="compare every pair of nodes (the all-pairs path, quadratic in the "
                   "library: the reference the default neighbour search is checked against)")
    p.add_argument("--no-cache", action="store_true",
                   help="build from scratch, neither reading nor writing the cache")
    p.add_argument("--mirror", action="store_true",
                   help="double the library with the left-right mirror of every clip "
                   "(named NAME~m; used by `dance --repeats mirror`)")
    add_strict(p)
    add_backend(p)
    add_force(p)
    p.set_defaults(func=cmd_build)

    p = gs.add_parser("info", help="describe a graph file")
    p.add_argument("graph", help="graph file")
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=cmd_info)

    p = gs.add_parser("plot", help="plot the node distances and segment lengths",
                      description="Image of the node distance matrix with the chosen "
                      "transitions marked, and segment-length histograms by kind.")
    p.add_argument("graph", help="graph file")
    p.add_argument("-o", "--output", required=True, help="output image (png, pdf, svg)")
    add_force(p)
    p.set_defaults(func=cmd_plot)

    p = gs.add_parser("walk", help="write a random walk through the graph as BVH",
                      description="A uniform random walk along the graph's edges (the "
                      "beat-blind baseline), assembled and written as BVH.")
    p.add_argument("graph", help="graph file")
    p.add_argument("--seconds", type=number_arg(0, MAX_WALK_SECONDS, unit="s"), default=30.0,
                   help="length, at most 3600 (default 30 s)")
    p.add_argument("-o", "--output", required=True, help="output .bvh file")
    add_seed(p)
    add_force(p)
    p.set_defaults(func=cmd_walk)

    g.set_defaults(func=lambda args: (g.print_help(), 1)[1])


def cmd_build(args: argparse.Namespace) -> int:
    """``dancegraph graph build [LIBRARY] -o lib.graph``."""
    import warnings

    from ..data import find_library
    from ..distributed import check_backend, open_backend
    from ..graph.build import build_graph
    from ..motion.embedded import load as load_library

    if not 0 < args.fps <= MAX_FPS:
        raise InputError(f"--fps must be a frame rate in (0, {MAX_FPS:g}], got {args.fps}")
    params = BuildParams.from_strings(args.param, BuildParams(fps=args.fps))
    if args.exact:
        params = params.replace(exact=True)
    if Path(args.output).suffix.lower() not in GRAPH_EXTENSIONS:   # an archive, not a clip
        raise InputError(f"output must be a {' or '.join(GRAPH_EXTENSIONS)} file",
                         path=args.output)
    check_writable(args.output, args.force)
    check_backend(args.workers, args.scheduler)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            lib = load_library(find_library(args.library), skeleton=args.skeleton,
                               progress=True, **({"strict": True} if args.strict else {}))
            if args.mirror:
                from ..motion.library import with_mirrors
                lib = with_mirrors(lib)
            with open_backend(args.workers, args.scheduler) as backend:
                graph = build_graph(lib, params=params, cache=not args.no_cache,
                                    progress=True, backend=backend)
        finally:   # the warnings (guessed rates, short clips) matter most when it fails
            for w in caught:
                warn(str(w.message))
    graph.save(args.output, force=args.force)
    s = graph.summary()
    print(f"wrote {Path(args.output)}: {s['segments']} segments ({s['big']} big, "
          f"{s['tiny']} tiny, {s['transitions']} transitions), {s['edges']} edges, "
          f"{100 * s['scc_fraction']:.1f}% of the segmented library kept, "
          f"built in {s['build_seconds']:.1f} s")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """``dancegraph graph info lib.graph [--json]``."""
    from ..graph.build import MotionGraph

    s = MotionGraph.load(args.graph).summary()
    if args.json:
        print_json(s)
        return 0
    width = max(len(k) for k in s)
    for k, v in s.items():
        print(f"{k:<{width}}  {v:.4g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """``dancegraph graph plot lib.graph -o graph.png``."""
    from ..graph.build import MotionGraph
    from ..render.plots import check_plot_path, plot_graph

    check_plot_path(args.output, args.force)
    out = plot_graph(MotionGraph.load(args.graph), args.output, force=args.force)
    print(f"wrote {out}")
    return 0


def cmd_walk(args: argparse.Namespace) -> int:
    """``dancegraph graph walk lib.graph --seconds 30 -o walk.bvh [--seed N]``."""
    import numpy as np

    from ..graph.build import MotionGraph
    from ..graph.walk import assemble, random_walk
    from ..motion.bvh import save_bvh

    if not 0 < args.seconds <= MAX_WALK_SECONDS:
        raise InputError(f"--seconds must be in (0, {MAX_WALK_SECONDS:g}], got {args.seconds}")
    if Path(args.output).suffix.lower() != ".bvh":
        raise InputError("output must be a .bvh file", path=args.output)
    check_writable(args.output, args.force)
    graph = MotionGraph.load(args.graph)
    n = max(1, int(round(args.seconds * graph.fps)))
    path = random_walk(graph, n, np.random.default_rng(args.seed))
    motion = assemble(graph, path)[:n]
    save_bvh(motion, args.output, force=args.force)
    print(f"wrote {args.output}: {motion.n_frames} frames at {graph.fps:g} fps, "
          f"{len(path)} segments")
    return 0
