"""Graph build of a library without translation tracks: this tree against another (issue 14).

Each build runs in a fresh child process (``PYTHONPATH`` = the tree's ``src``), the trees
alternating, ``--repeat`` times each: ``load_library`` of the shared CMU folder, then
``build_graph(cache=False)`` (default path, and ``exact=True`` with ``--exact``). The
child reports the build's wall and CPU seconds, its peak RSS (``ru_maxrss``) and a
sha256 of every array of the graph (frames, segments, edges, blends, array stats), so
the run also checks that the two trees build the same graph.

Usage::

    git archive BASE src | tar -x -C /tmp/base
    python benchmarks/tracks.py --other /tmp/base/src [--repeat 3] [--exact]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import hashlib, json, resource, sys, time
import numpy as np
from dancegraph.motion.library import load_library
from dancegraph.graph.build import build_graph
from dancegraph.graph.fileformat import _segments_to_arrays
lib = load_library(sys.argv[1])
exact = sys.argv[2] == "1"
t0, c0 = time.perf_counter(), time.process_time()
g = build_graph(lib, cache=False, exact=exact)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
h = hashlib.sha256()
arrays = [g.root_positions, g.rotations, g.clip_offsets, g.edges.src, g.edges.dst,
          g.edges.theta, g.edges.x0, g.edges.z0,
          *_segments_to_arrays(g.segments).values(), *g.blend.as_dict().values(),
          *(v for _, v in sorted(g.stats.items()) if isinstance(v, np.ndarray))]
for a in arrays:
    h.update(np.ascontiguousarray(a).tobytes())
print(json.dumps({"wall": wall, "cpu": cpu, "segments": len(g.segments),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "tracks": len(getattr(g, "translation_joints", ())),
                  "sha256": h.hexdigest()[:16]}))
"""


def run(src: Path, library: Path, exact: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", CHILD, str(library), "1" if exact else "0"],
                         env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", type=Path, required=True, help="the other tree's src folder")
    ap.add_argument("--library", type=Path,
                    default=Path(__file__).resolve().parents[1].parent / "shared" / "data"
                    / "mocap" / "cmu")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--exact", action="store_true")
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1] / "src"
    rows: dict[str, list[dict]] = {"this": [], "other": []}
    for _ in range(args.repeat):
        for name, src in (("other", args.other), ("this", here)):
            rows[name].append(run(src, args.library, args.exact))
            print(name, rows[name][-1], flush=True)
    for name, rs in rows.items():
        walls = sorted(r["wall"] for r in rs)
        cpus = sorted(r["cpu"] for r in rs)
        print(f"{name}: build wall median {walls[len(walls) // 2]:.2f} s "
              f"(min {walls[0]:.2f}), CPU median {cpus[len(cpus) // 2]:.2f} s "
              f"(min {cpus[0]:.2f}), peak RSS max {max(r['rss_mb'] for r in rs):.0f} MB, "
              f"graph {sorted({r['sha256'] for r in rs})}")


if __name__ == "__main__":
    main()
