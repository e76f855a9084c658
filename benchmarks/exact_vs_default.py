"""Dances from the default (sub-quadratic) graph against dances from the exact one.

Run: PYTHONPATH=src python benchmarks/exact_vs_default.py [--seeds 5] [--songs N]

Issue 15 §1 asks that the default build's dances match the exact build's σ, BAS and
foot-skating figures "within noise". Both graphs of the shared CMU library are built (or
read from the cache) with the same BuildParams but ``exact``; for every shared annotated and
MIDI song with its reference beats (``NAME.beats``) and seeds 0..S-1 a dance is made from
each graph, and the mean |σ−1|, BAS (FACT and Bailando) and foot skating after locking are
compared. "Noise" is the spread between seeds: the standard error of the per-seed means of
the exact graph's dances, printed beside each difference.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dance import CMU, songs  # noqa: E402

KEYS = ("mean_abs_sigma_minus_1", "bas_fact", "bas_bailando", "foot_skate")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--songs", type=int, default=0, help="only the first N songs")
    args = ap.parse_args()

    from dancegraph.audio.beats import onset_envelope
    from dancegraph.audio.io import load_audio
    from dancegraph.pipeline import load_graph, song_beats
    from dancegraph.synth.search import choreograph

    if not CMU.is_dir():
        print(f"no shared CMU library at {CMU}", file=sys.stderr)
        return 2
    graphs = {"exact": load_graph(CMU, params={"exact": True}),
              "default": load_graph(CMU)}
    for name, g in graphs.items():
        print(f"{name}: {len(g.segments)} segments, {g.adjacency.nnz} edges", file=sys.stderr)
    todo = songs()[: args.songs or None]
    prepared = []
    for audio, beats_file in todo:
        y, sr = load_audio(audio)
        env = onset_envelope(y, sr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            beats = song_beats(y, sr, beats_file=beats_file, envelope=env,
                               audio_name=audio.name)
        prepared.append((audio, len(y) / sr, env, beats))
    # per[graph][seed] -> list of metric dicts over songs
    per: dict[str, list[list[dict]]] = {g: [] for g in graphs}
    for gname, graph in graphs.items():
        for seed in range(args.seeds):
            rows = []
            for audio, dur, env, beats in prepared:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    d = choreograph(beats, graph, rng=np.random.default_rng(seed),
                                    duration=dur, envelope=env, music=audio.name)
                rows.append(d.report["metrics"])
            per[gname].append(rows)
            print(f"{gname} seed {seed}: done", file=sys.stderr)

    print(f"{len(prepared)} songs (reference beats) x seeds 0-{args.seeds - 1}, default preset, "
          f"shared CMU graph at 30 fps\n")
    print("| metric | exact graph | default graph | difference | seed noise (s.e.) |")
    print("|---|---:|---:|---:|---:|")
    for k in KEYS:
        means = {g: np.array([np.mean([m[k] for m in rows]) for rows in per[g]])
                 for g in graphs}
        se = float(means["exact"].std(ddof=1) / np.sqrt(len(means["exact"]))) \
            if args.seeds > 1 else float("nan")
        diff = means["default"].mean() - means["exact"].mean()
        print(f"| {k} | {means['exact'].mean():.4f} | {means['default'].mean():.4f} | "
              f"{diff:+.4f} | {se:.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
