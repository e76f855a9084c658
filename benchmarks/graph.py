"""Benchmark of the motion-graph build: time, peak memory, and the all-pairs distance
against the per-pair brute-force oracle of tests/test_distance.py.

Run: /work/venv/bin/python benchmarks/graph.py [--library DIR]

Every measured build runs in a fresh child process with an empty cache folder, so the
peak memory (``ru_maxrss`` of the child) and the time are those of a cold start. Cases:
the shared CMU library at 30 fps; the same clips doubled and quadrupled (duplicated
clips, renamed), with the default distance block (256 rows); then the distance stage's
own peak memory (tracemalloc, which numpy reports to) for block sizes 32..4096.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LIBRARY = ROOT.parent / "shared" / "data" / "mocap" / "cmu"


def child(library: str, copies: int, block: int) -> dict:
    t0 = time.perf_counter()
    import dataclasses

    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library

    t_import = time.perf_counter() - t0
    t1 = time.perf_counter()
    lib = load_library(library)
    t_load = time.perf_counter() - t1
    if copies > 1:
        clips = [c.with_arrays(name=f"{c.name}#{i}") for i in range(copies) for c in lib.clips]
        lib = dataclasses.replace(
            lib, clips=clips, files=[f for _ in range(copies) for f in lib.files],
            sha256=[f"{h}#{i}" for i in range(copies) for h in lib.sha256])
    trace = bool(os.environ.get("DG_BENCH_TRACEMALLOC"))
    if trace:
        import tracemalloc

        tracemalloc.start()
    t2 = time.perf_counter()
    c2 = time.process_time()
    g = build_graph(lib, fps=30.0, block=block)
    t_graph = time.perf_counter() - t2
    cpu_graph = time.process_time() - c2
    if trace:
        tracemalloc.stop()
    t3 = time.perf_counter()
    g2 = build_graph(lib, fps=30.0, block=block)          # cached
    t_cached = time.perf_counter() - t3
    assert len(g2.segments) == len(g.segments)
    s = g.summary()
    return {
        "copies": copies, "block": block, "frames": int(g.clip_offsets[-1]),
        "nodes": g.stats["nodes_compared"], "segments": s["segments"], "edges": s["edges"],
        "import_s": t_import, "load_s": t_load, "graph_s": t_graph,
        "segment_s": g.stats["segment_seconds"], "distance_s": g.stats["distance_seconds"],
        "transitions_s": g.stats["graph_seconds"], "cached_s": t_cached,
        "total_s": time.perf_counter() - t0,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "cpu_s": sum(resource.getrusage(resource.RUSAGE_SELF)[:2]),
        "graph_cpu_s": cpu_graph,
        "distance_peak_mb": g.stats.get("distance_peak_mb", float("nan")),
    }


def run_child(library: str, copies: int, block: int, trace: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "DANCEGRAPH_CACHE": cache, "DANCEGRAPH_NO_PROGRESS": "1",
               "PYTHONWARNINGS": "ignore"}
        if trace:
            env["DG_BENCH_TRACEMALLOC"] = "1"
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, __file__, "--child", library, str(copies),
                              str(block)], env=env, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["wall_s"] = wall
    return res


def distance_speed(library: str, n_oracle: int = 20) -> dict:
    """All-pairs closed form vs the brute-force oracle (and a per-pair closed-form loop)
    on the node windows of the real library graph."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "tests"))
    from test_distance import oracle_distance

    from dancegraph.graph.build import build_graph, graph_windows
    from dancegraph.graph.distance import align_pairs, pairwise_distances
    from dancegraph.motion.library import load_library

    with tempfile.TemporaryDirectory() as cache:
        os.environ["DANCEGRAPH_CACHE"] = cache
        g = build_graph(load_library(library))
    end_w, start_w, regular = graph_windows(g)
    n = len(regular)
    pairwise_distances(end_w, start_w)             # warm up
    reps = 3
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(reps):
        d = pairwise_distances(end_w, start_w)
    t_all = (time.perf_counter() - t0) / reps
    c_all = (time.process_time() - c0) / reps
    # the oracle needs the raw windows (uncentred points): rebuild them from the graph
    from dancegraph.graph.distance import node_windows
    from dancegraph.motion.kinematics import forward_kinematics

    pos = np.concatenate([forward_kinematics(g.clip_motion(c))
                          for c in range(len(g.clip_names))])
    off = g.clip_offsets
    ends = np.array([off[g.segments[i].clip] + g.segments[i].stop for i in regular])
    starts = np.array([off[g.segments[i].clip] + g.segments[i].start for i in regular])
    k = g.blend_frames
    wa, wb = node_windows(pos, ends, k, "after"), node_windows(pos, starts, k, "before")
    w = np.broadcast_to((~g.skeleton.end_sites).astype(float), (k, g.skeleton.n_joints))
    rng = np.random.default_rng(0)
    pairs = rng.integers(0, n, size=(n_oracle, 2))
    t1, c1 = time.perf_counter(), time.process_time()
    worst = 0.0
    for i, j in pairs:
        od = oracle_distance(wa[i], wb[j], w)[0]
        worst = max(worst, abs(od - d[i, j]) / (1e-6 * od + 1e-9))
    t_oracle = (time.perf_counter() - t1) / n_oracle
    c_oracle = (time.process_time() - c1) / n_oracle
    t2, c2 = time.perf_counter(), time.process_time()
    loop_pairs = rng.integers(0, n, size=(2000, 2))
    for i, j in loop_pairs:
        align_pairs(end_w, start_w, [i], [j])
    t_loop = (time.perf_counter() - t2) / len(loop_pairs)
    c_loop = (time.process_time() - c2) / len(loop_pairs)
    return {"nodes": n, "pairs": n * n, "all_pairs_s": t_all, "oracle_pair_s": t_oracle,
            "all_pairs_cpu": c_all, "oracle_cpu": c_oracle * n * n, "loop_cpu": c_loop * n * n,
            "oracle_pairs_timed": n_oracle, "oracle_total_s": t_oracle * n * n,
            "loop_pair_s": t_loop, "loop_total_s": t_loop * n * n,
            "worst_error_in_tolerance_units": worst}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--library", default=str(DEFAULT_LIBRARY))
    ap.add_argument("--child", nargs=3, metavar=("LIB", "COPIES", "BLOCK"))
    args = ap.parse_args()
    if args.child:
        lib, copies, block = args.child
        print(json.dumps(child(lib, int(copies), int(block))))
        return
    rows = [run_child(args.library, c, 256) for c in (1, 2, 4)]
    mem = [run_child(args.library, c, b, trace=True) for c in (1, 4)
           for b in (32, 256, 1024, 4096)]
    print("### Whole build, cold cache (fresh process each)\n")
    print("| library | block | frames @30fps | nodes | segments | edges | load s | "
          "graph s wall (CPU) | (segment / distance / transitions+SCC) | cached rebuild s | "
          "process wall s (CPU) | peak RSS MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        name = {1: "CMU shared (35 clips)", 2: "doubled", 4: "quadrupled"}[r["copies"]]
        print(f"| {name} | {r['block']} | {r['frames']} | {r['nodes']} | {r['segments']} | "
              f"{r['edges']} | {r['load_s']:.2f} | {r['graph_s']:.2f} "
              f"({r['graph_cpu_s']:.2f}) | "
              f"{r['segment_s']:.2f} / {r['distance_s']:.2f} / {r['transitions_s']:.2f} | "
              f"{r['cached_s']:.2f} | {r['wall_s']:.1f} ({r['cpu_s']:.1f}) | "
              f"{r['peak_mb']:.0f} |")
    print("\n### Distance stage memory against the block size (tracemalloc)\n")
    print("| library | nodes | block (rows) | distance-stage peak MB | block matrix MB "
          "(block × nodes × 8 B) |")
    print("|---|---|---|---|---|")
    for r in mem:
        name = {1: "CMU shared", 4: "quadrupled"}[r["copies"]]
        rows_ = min(r["block"], r["nodes"])
        print(f"| {name} | {r['nodes']} | {r['block']} | {r['distance_peak_mb']:.0f} | "
              f"{rows_ * r['nodes'] * 8 / 1e6:.1f} |")
    d = distance_speed(args.library)
    print("\n### Distance stage vs the per-pair oracle (same nodes)\n")
    print("| method | wall time, all pairs | per pair | CPU time, all pairs | "
          "all-pairs speed-up, wall (CPU) |")
    print("|---|---|---|---|---|")
    print(f"| all-pairs closed form, matrix products (measured, mean of 3) | "
          f"{d['all_pairs_s'] * 1e3:.1f} ms | {d['all_pairs_s'] / d['pairs'] * 1e9:.0f} ns "
          f"| {d['all_pairs_cpu'] * 1e3:.1f} ms | 1x |")
    print(f"| per-pair oracle, brute-force θ search (timed on {d['oracle_pairs_timed']} "
          f"pairs, extrapolated) | {d['oracle_total_s']:.0f} s | "
          f"{d['oracle_pair_s'] * 1e3:.1f} ms | {d['oracle_cpu']:.0f} s | "
          f"{d['oracle_total_s'] / d['all_pairs_s']:.0f}x "
          f"({d['oracle_cpu'] / d['all_pairs_cpu']:.0f}x) |")
    print(f"| per-pair closed form, Python loop (timed on 2000 pairs, extrapolated) | "
          f"{d['loop_total_s']:.1f} s | {d['loop_pair_s'] * 1e6:.0f} µs | "
          f"{d['loop_cpu']:.1f} s | {d['loop_total_s'] / d['all_pairs_s']:.0f}x "
          f"({d['loop_cpu'] / d['all_pairs_cpu']:.0f}x) |")
    print(f"\n{d['nodes']} end nodes × {d['nodes']} start nodes = {d['pairs']} pairs; "
          f"largest oracle disagreement {d['worst_error_in_tolerance_units']:.2g} of the "
          "tolerance (1e-6 relative + 1e-9 m²).")


if __name__ == "__main__":
    main()
