"""Benchmark of directing (issue 13): regenerate a 15 s range and retime a 3-minute plan.

CPU time (``time.process_time``), median of ``--repeats`` runs, warm graph and caches;
the load average is printed. Run from the project root::

    PYTHONPATH=src python benchmarks/edit.py [--repeats 10]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from dancegraph.audio.sources import beats_from_times as _beats_obj
from dancegraph.pipeline import load_graph
from dancegraph.synth.choreography import fill_anchors, plan_report, realise_plan
from dancegraph.synth.edit import make_plan, regenerate, retime

CMU = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap" / "cmu"


def cpu(f):
    t = time.process_time()
    out = f()
    return time.process_time() - t, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--library", default=str(CMU))
    args = ap.parse_args()
    graph = load_graph(args.library, fps=30.0)
    t = 0.4 + 60 / 116 * np.arange(int(179 / (60 / 116)))
    beats = _beats_obj(t, t[::4], (np.arange(len(t)) % 4 == 0).astype(float), "grid")
    plan, _dance = make_plan(beats, graph, seed=0, duration=180.0, baseline=False)
    real = realise_plan(plan, graph)
    base = fill_anchors(real.plan, graph)
    rows = {k: [] for k in ("regen_plan", "regen_realised", "regen_metrics", "retime_plan",
                            "retime_realised")}
    for r in range(args.repeats):
        dt, new = cpu(lambda r=r: regenerate(base, 80.0, 95.0, seed=100 + r, graph=graph))
        rows["regen_plan"].append(dt)
        dr, rn = cpu(lambda new=new: realise_plan(new, graph, previous=real))
        rows["regen_realised"].append(dt + dr)
        dm, _ = cpu(lambda rn=rn: plan_report(rn, graph, baseline=False))
        rows["regen_metrics"].append(dm)
        slower = np.asarray(base.beats) * 1.01
        dt, rt = cpu(lambda slower=slower: retime(base, slower, graph=graph, duration=180.0 * 1.01))
        rows["retime_plan"].append(dt)
        dr, _ = cpu(lambda rt=rt: realise_plan(rt, graph))
        rows["retime_realised"].append(dt + dr)
    print(f"load average {os.getloadavg()}")
    print(f"3-minute plan: {len(base.entries)} segments, {len(base.sets)} sets, "
          f"{real.motion.n_frames} frames; median of {args.repeats} (CPU ms)")
    for k, v in rows.items():
        print(f"{k:18s} {1000 * statistics.median(v):8.1f} ms  (min {1000 * min(v):.1f}, "
              f"max {1000 * max(v):.1f})")


if __name__ == "__main__":
    main()
