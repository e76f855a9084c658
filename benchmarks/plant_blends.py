"""Paired: what keeping planted feet still in the blends does to the same searched paths.

For each song of ``benchmarks/dance.py`` (reference and detected beats, default preset,
``--seed``) the dance is searched on the CMU graph built with ``plant_feet`` (the
default), and every path the search found (all the candidates the Beat Align reranking
compares, not only the one it keeps) is realised twice: on that graph, and on its *plain
twin*, the same graph with each blend's (and its ``T -> B`` edge's) alignment replaced by
the best-fit one of the ``plant_feet=False`` build for the same blend frames. The paths,
the warps and everything else are the same, so the differences are the shift's alone.
Per variant it prints the means over the paths of BAS FACT and Bailando (on the locked
motion, as the table reports them), the foot skating before and after locking, and the
share of paths whose lock leaves more than half the skating.

``--hold N`` builds the graph with a hold of N frames instead of
:func:`dancegraph.graph.blend.hold_frames` (``--hold 0``: every foot planted through the
blend is kept still, however soon it lifts before or after).

Run from the project root::

    PYTHONPATH=src python benchmarks/plant_blends.py [--seed 0] [--hold N]
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings

import numpy as np
from dance import CMU, songs

from dancegraph.audio.beats import onset_envelope
from dancegraph.audio.io import load_audio
from dancegraph.graph import stages
from dancegraph.graph.build import build_graph
from dancegraph.graph.elements import Blends, Edges
from dancegraph.metrics.motion import bas_bailando, bas_fact, foot_skate, motion_beats
from dancegraph.motion.contacts import find_legs
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import load_library
from dancegraph.pipeline import song_beats
from dancegraph.synth import search as se
from dancegraph.synth.params import preset
from dancegraph.synth.report import locked_motion


def plain_twin(plant, plain, played):
    """``played`` (``plant`` or its augmentation by fresh joins) with ``plant``'s blends
    aligned as ``plain`` aligns the same blend frames; also the number left unmatched."""
    at = {(int(a), int(b)): (float(x), float(z)) for a, b, x, z in zip(
        plain.blend.a0, plain.blend.b0, plain.blend.x0, plain.blend.z0, strict=True)}
    bd = {k: np.array(v, copy=True) for k, v in played.blend.as_dict().items()}
    ex = np.array(played.edges.x0, dtype=np.float64)
    ez = np.array(played.edges.z0, dtype=np.float64)
    missing = 0
    for r in range(len(plant.blend.a0)):
        key = (int(bd["a0"][r]), int(bd["b0"][r]))
        if key not in at:
            missing += 1
            continue
        bd["x0"][r], bd["z0"][r] = at[key]
        seg = int(bd["seg"][r])
        e = played.edge(seg, played.segments[seg].target)
        ex[e], ez[e] = at[key]
    edges = Edges(played.edges.src, played.edges.dst, played.edges.theta, ex, ez)
    return dataclasses.replace(played, edges=edges, blend=Blends(**bd)), missing


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hold", type=int, default=-1, help="hold frames (default: 0.5 s)")
    args = ap.parse_args()
    lib = load_library(CMU)
    if args.hold >= 0:
        stages.hold_frames = lambda fps: args.hold         # the build's hold only
    plant = build_graph(lib, cache=False, plant_feet=True)
    plain = build_graph(lib, cache=False, plant_feet=False)
    legs = find_legs(plant.skeleton)
    rows: list[list[tuple[float, ...]]] = []
    unmatched = [0]
    rerank = se._rerank

    def paired(graph, found, sets, times, tail, duration, n_out, fps, p):
        twin, unmatched[0] = plain_twin(plant, plain, graph)
        for cand in found:
            out = []
            for g in (graph, twin):
                real = se.realise(g, cand, sets, times, tail, n_out, fps, p)
                motion, contacts, pos_u = locked_motion(real.motion, legs)
                pos = forward_kinematics(motion)
                mb = motion_beats(pos[:, ~g.skeleton.end_sites], fps)
                before = foot_skate(pos_u, fps, legs, contacts)
                after = foot_skate(pos, fps, legs, contacts)
                out.append((bas_fact(mb, times), bas_bailando(mb, times, duration=duration),
                            before, after, float(after > 0.5 * before)))
            rows.append(out)
        return rerank(graph, found, sets, times, tail, duration, n_out, fps, p)

    se._rerank = paired
    conf = preset("default")
    for audio, beats_file in songs():
        y, sr = load_audio(audio)
        env = onset_envelope(y, sr)
        for source in ("reference", "detected"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                beats = song_beats(y, sr, beats_file=beats_file if source == "reference"
                                   else None, envelope=env, audio_name=audio.name,
                                   tracker=conf.tracker, tracker_params=conf.tracker_params)
            se.choreograph(beats, plant, rng=np.random.default_rng(args.seed),
                           duration=len(y) / sr, envelope=env, music=audio.name,
                           params=conf.search, lock_feet=conf.foot_lock, baseline=False)
    r = np.array(rows)
    st = plant.stats
    print(f"seed {args.seed}, hold {args.hold if args.hold >= 0 else 'default'}: "
          f"{len(r)} paths of {2 * len(songs())} dances; {st['plant_shifted']:.1%} of the "
          f"{len(plant.blend.a0)} transitions shifted (median {100 * st['plant_shift_p50']:.1f}"
          f" cm, p95 {100 * st['plant_shift_p95']:.1f} cm); {unmatched[0]} blends without a "
          "plain twin\n")
    print("| blends | BAS FACT | BAS Bailando | skate before → after (m/s) | "
          "paths over 0.5 |")
    print("|---|---:|---:|---:|---:|")
    for v, name in ((1, "plain"), (0, "plant_feet")):
        m = r[:, v].mean(axis=0)
        print(f"| {name} | {m[0]:.4f} | {m[1]:.4f} | {m[2]:.4f} → {m[3]:.4f} | {m[4]:.3f} |")
    d = r[:, 0] - r[:, 1]
    print(f"| difference (± s.e.) | {d[:, 0].mean():+.4f} ± {d[:, 0].std() / np.sqrt(len(d)):.4f}"
          f" | {d[:, 1].mean():+.4f} ± {d[:, 1].std() / np.sqrt(len(d)):.4f} | "
          f"{d[:, 2].mean():+.4f} → {d[:, 3].mean():+.4f} | {d[:, 4].mean():+.3f} |")


if __name__ == "__main__":
    main()
