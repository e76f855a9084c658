"""The foot skating of the joins an edit leaves (issue 13's locality): a batch of regenerates.

Each regenerate keeps the root path of the kept segments byte for byte by absorbing the
placement offset inside the new segments (``synth.splice.splice``); this measures what that
costs the feet there (``synth.joinskate.join_skating``) against the library's 95th
percentile of the same measure over windows of the join's length. Run from the project root::

    PYTHONPATH=src python benchmarks/join_skate.py [--dances 4 --edits 5 --length 15]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from dancegraph.audio.sources import beats_from_times as _beats_obj
from dancegraph.errors import SearchError
from dancegraph.metrics.motion import foot_skate
from dancegraph.motion.contacts import find_legs
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.pipeline import load_graph
from dancegraph.synth.choreography import realise_plan
from dancegraph.synth.edit import make_plan, regenerate
from dancegraph.synth.joinskate import join_skating, library_skate

CMU = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap" / "cmu"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dances", type=int, default=4)
    ap.add_argument("--edits", type=int, default=5)
    ap.add_argument("--length", type=float, default=15.0, help="seconds regenerated")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--library", default=str(CMU))
    args = ap.parse_args()
    graph = load_graph(args.library, fps=30.0)
    legs = find_legs(graph.skeleton)
    lib = library_skate(graph)
    rows = []
    whole = []
    for d in range(args.dances):
        bpm = (96, 108, 116, 126)[d % 4]
        t = 0.4 + 60 / bpm * np.arange(int((args.duration - 1) / (60 / bpm)))
        beats = _beats_obj(t, t[::4], (np.arange(len(t)) % 4 == 0).astype(float), "grid")
        plan, _ = make_plan(beats, graph, seed=d, duration=args.duration, baseline=False)
        real = realise_plan(plan, graph)
        whole.append(foot_skate(forward_kinematics(real.motion), real.motion.fps, legs,
                                real.contacts))
        rng = np.random.default_rng(1000 + d)
        for k in range(args.edits):
            t0 = float(rng.uniform(5.0, args.duration - args.length - 10.0))
            try:
                new = regenerate(real.plan, t0, t0 + args.length, seed=50 + 7 * d + k,
                                 graph=graph)
            except SearchError as exc:
                print(f"dance {d} edit {k}: {exc}")
                continue
            r = realise_plan(new, graph, previous=real)
            for j in join_skating(r.plan, graph, r.motion, r.contacts):
                j.update(dance=d, edit=k, range=(round(t0, 2), round(t0 + args.length, 2)))
                rows.append(j)
                print(j)
    print(f"load average {os.getloadavg()}")
    n = len(rows)
    within = sum(j["within"] for j in rows)
    sk = np.array([j["skate"] for j in rows])
    lm = np.array([j["library_median"] for j in rows])
    p95 = np.array([j["library_p95"] for j in rows])
    print(f"library: {sum(len(s) - 1 for s in lib.speed)} frames; 1 s windows median "
          f"{np.median(lib.windows(30)):.4f}, p95 {np.percentile(lib.windows(30), 95):.4f} m/s")
    print(f"{n} joins of {args.dances * args.edits} edits: {within} within the library's p95 "
          f"({100 * within / max(n, 1):.0f} %)")
    print(f"join skating median {np.median(sk):.4f} m/s (min {sk.min():.4f}, max {sk.max():.4f}); "
          f"library median over windows of the joins' lengths {np.median(lm):.4f}, p95 "
          f"{np.median(p95):.4f}; whole dances (locked) median {np.median(whole):.4f}")
    pk = np.array([j["peak_1s"] for j in rows])
    print(f"worst 1 s window of a join: median {np.median(pk):.4f}, max {pk.max():.4f} m/s; "
          f"{sum(j['peak_1s'] <= j['library_p95_1s'] for j in rows)}/{n} within the library's "
          f"1 s p95 {rows[0]['library_p95_1s']:.4f}" if rows else "")
    within_mean = sum(j["skate"] <= j["library_p95"] for j in rows)
    print(f"mean over the join within the library's p95 (windows of its length): {within_mean}/{n}")
    off = np.array([j["offset_m"] for j in rows])
    deg = np.abs([j["offset_deg"] for j in rows])
    dur = np.array([j["t_end"] - j["t_start"] for j in rows])
    print(f"absorbed offsets: median {np.median(off):.2f} m, {np.median(deg):.0f} deg over "
          f"{np.median(dur):.1f} s; skating vs turn rate corr "
          f"{np.corrcoef(sk, deg / dur)[0, 1]:.2f}, vs shift rate "
          f"{np.corrcoef(sk, off / dur)[0, 1]:.2f}")


if __name__ == "__main__":
    main()
