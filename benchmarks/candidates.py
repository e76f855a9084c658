"""What fits at each entry of a dance on the CMU library (issue 13's "⋯ Alternatives").

For every entry of a 105 s dance (a 112 bpm beat grid, and a 90 bpm one) this lists
``candidates(plan, i)`` and reports the share of entries (all, regular, transitions)
with at least one, the median count (``total``, uncapped) and the CPU time per call
(median and 95th percentile over the entries; the first call, which prepares the
graph's join windows, separately)::

    PYTHONPATH=src python benchmarks/candidates.py [--library DIR] [--seconds 105]

It runs on older trees too (a plain list without ``total``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from dancegraph.audio.sources import beats_from_times
from dancegraph.pipeline import load_graph
from dancegraph.synth.choreography import realise_plan
from dancegraph.synth.edit import candidates, make_plan


def run(graph, bpm: float, seconds: float, seed: int) -> dict:
    t = 0.4 + 60 / bpm * np.arange(int((seconds - 1) / (60 / bpm)))
    beats = beats_from_times(t, t[::4], (np.arange(len(t)) % 4 == 0).astype(float), "grid")
    plan, _ = make_plan(beats, graph, seed=seed, duration=seconds, baseline=False)
    plan = realise_plan(plan, graph).plan
    counts: dict[str, list[int]] = {"regular": [], "transition": []}
    ms = []
    for i, e in enumerate(plan.entries):
        if e.blend is not None:
            continue
        c0 = time.process_time()
        try:
            found = candidates(plan, i, graph=graph, limit=None)
        except TypeError:           # an older tree: no limit
            found = candidates(plan, i, graph=graph)
        ms.append(1000 * (time.process_time() - c0))
        kind = "transition" if graph.segments[e.segment].transition else "regular"
        counts[kind].append(int(getattr(found, "total", len(found))))
    return {"entries": len(plan.entries), "counts": counts, "ms": ms}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", default=os.path.join(os.path.dirname(__file__), "..", "..",
                                                      "shared", "data", "mocap", "cmu"))
    ap.add_argument("--seconds", type=float, default=105.0)
    args = ap.parse_args()
    graph = load_graph(args.library, fps=30.0)
    print(f"load average {os.getloadavg()[0]:.1f}")
    first = True
    for bpm, seed in ((112.0, 0), (90.0, 1)):
        r = run(graph, bpm, args.seconds, seed)
        allc = np.array(r["counts"]["regular"] + r["counts"]["transition"])
        ms = np.array(r["ms"])
        cold = ms[0] if first else float("nan")
        first = False
        line = [f"{bpm:.0f} bpm seed {seed}: {r['entries']} entries"]
        for name, v in (("all", allc), ("regular", np.array(r["counts"]["regular"])),
                        ("transitions", np.array(r["counts"]["transition"]))):
            line.append(f"{name} {np.sum(v > 0)}/{len(v)} ({100 * np.mean(v > 0):.0f}%) "
                        f"median {np.median(v):.0f} (of those with any "
                        f"{np.median(v[v > 0]) if np.any(v > 0) else 0:.0f})")
        line.append(f"ms/call median {np.median(ms[1:]):.1f} p95 {np.percentile(ms[1:], 95):.1f} "
                    f"max {ms[1:].max():.1f}"
                    + (f", first call {cold:.0f}" if cold == cold else ""))
        print("\n  ".join(line))


if __name__ == "__main__":
    main()
