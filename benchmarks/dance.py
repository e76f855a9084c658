"""Benchmark of the choreography on every shared annotated and MIDI song.

Run: /work/venv/bin/python benchmarks/dance.py [--songs N] [--seed S] [--preset paper|default]
         [--oracle-only]

For each song of ../shared/data/music/annotated and ../shared/data/music/midi, with
the reference beats (``NAME.beats``; MIDI songs also give ``.downbeats``) and with
the beats detected by dancegraph, it choreographs a dance from the shared CMU
library's graph (30 fps) and reports mean |σ-1|, the share of beat sets filled, the
Beat Align Score (FACT and Bailando) against a beat-blind random walk of the same
length, foot skating before and after locking, and *on-boundary*: the share of the beats
(from the first on) within one output frame of a segment boundary of the time map the
motion is sampled with (report.json schema 2). Then the oracle (tests/test_oracle.py: a
constructed library whose weight-0 leaf joint encodes the source frame, the written BVH
parsed by the test's own reader) measures the same share on the output itself, for both
presets and five seeds. Then it times search + warp
(+ foot locking and metrics, without the baseline) of a 3-minute song: the longest
shared song's reference beats repeated to 180 s, with the graph already loaded.
Prints a markdown table.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
SHARED = Path(os.environ.get("DANCEGRAPH_SHARED", ROOT.parent / "shared"))
MUSIC = SHARED / "data" / "music"
CMU = SHARED / "data" / "mocap" / "cmu"


def songs() -> list[tuple[Path, Path]]:
    out = []
    for sub in ("annotated", "midi"):
        for beats in sorted((MUSIC / sub).glob("*.beats")):
            stem = beats.name[: -len(".beats")]
            audio = [p for p in (MUSIC / sub).glob(stem + ".*")
                     if p.suffix in (".wav", ".flac", ".ogg")]
            if audio:
                out.append((audio[0], beats))
    return out


def on_boundary_share(report: dict, fps: float = 30.0) -> float:
    """Share of the beats (from the first on) within one output frame of a segment
    boundary of the played time map (report.json schema 2)."""
    beats = np.asarray(report["beats"])
    bounds = np.array([s["t_start"] for s in report["segments"]]
                      + [report["segments"][-1]["t_end"]])
    near = np.abs(beats[:, None] - bounds[None, :]).min(axis=1) <= 1.0 / fps + 1e-9
    return float(near.mean())


def oracle_shares(seeds: range = range(5)) -> None:
    """The share of beats on segment boundaries measured on the written BVH by the oracle
    of tests/test_oracle.py, per preset (irregular beats, 24 of them, seeds 0-4)."""
    import tempfile

    sys.path.insert(0, str(ROOT / "tests"))
    import test_oracle as o

    from dancegraph.examples import example_library
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.bvh import save_bvh
    from dancegraph.synth.params import preset
    from dancegraph.synth.search import choreograph

    clips = o._with_oracle(example_library())
    sk = clips[0].skeleton
    weights = {n: (0.0 if n == "oracle" else 1.0)
               for n, e in zip(sk.names, sk.end_sites, strict=True) if not e}
    graph = build_graph(clips, fps=o.FPS, cache=False, weights=weights)
    names = list(graph.clip_names)
    print("| preset | seed | beats | on-boundary (oracle, from the BVH) | "
          "on-boundary (report) |")
    print("|---|---:|---:|---:|---:|")
    for name in ("paper", "default"):
        conf = preset(name)
        shares = []
        for seed in seeds:
            beats = o.Beats(o.irregular_beats(seed=seed + 3))
            d = choreograph(beats, graph, rng=np.random.default_rng(seed),
                            duration=float(beats.times[-1] + 0.6), fps=o.FPS,
                            params=conf.search, lock_feet=conf.foot_lock)
            with tempfile.TemporaryDirectory() as tmp:
                text = save_bvh(d.motion, Path(tmp) / "dance.bvh").read_text()
            share = o.beats_on_boundaries(text, d.report, names)
            shares.append(share)
            print(f"| {name} | {seed} | {len(beats.times)} | {share:.3f} | "
                  f"{on_boundary_share(d.report, o.FPS):.3f} |")
        print(f"| {name} | mean | | **{np.mean(shares):.3f}** | |")
    print()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--songs", type=int, default=0, help="only the first N songs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", choices=("default", "paper"), default="default")
    ap.add_argument("--oracle-only", action="store_true", help="only the oracle's shares")
    args = ap.parse_args()
    oracle_shares()
    if args.oracle_only:
        return 0

    from dancegraph.audio.beats import onset_envelope
    from dancegraph.audio.io import load_audio
    from dancegraph.pipeline import _beats_obj, load_graph, song_beats
    from dancegraph.synth.params import preset
    from dancegraph.synth.search import choreograph

    conf = preset(args.preset)
    t0 = time.perf_counter()
    graph = load_graph(CMU)
    print(f"graph: {len(graph.segments)} segments, loaded in {time.perf_counter() - t0:.1f} s",
          file=sys.stderr)
    rows = []
    failures = []
    longest = None
    todo = songs()[: args.songs or None]
    for audio, beats_file in todo:
        y, sr = load_audio(audio)
        dur = len(y) / sr
        env = onset_envelope(y, sr)
        if longest is None or dur > longest[1]:
            longest = (beats_file, dur, env)
        for source in ("reference", "detected"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    beats = song_beats(y, sr, beats_file=beats_file if source == "reference"
                                       else None, envelope=env, audio_name=audio.name,
                                       tracker=conf.tracker, tracker_params=conf.tracker_params)
                except Exception as exc:  # noqa: BLE001 - report and go on
                    failures.append((audio.stem, source, str(exc)))
                    continue
            t1 = time.perf_counter()
            try:
                dance = choreograph(beats, graph, rng=np.random.default_rng(args.seed),
                                    duration=dur, envelope=env, music=audio.name,
                                    params=conf.search, lock_feet=conf.foot_lock)
            except Exception as exc:  # noqa: BLE001
                failures.append((audio.stem, source, str(exc)))
                continue
            sec = time.perf_counter() - t1
            m = dance.report["metrics"]
            b = m["baseline_random_walk"]
            sets = len({s["set"] for s in dance.report["segments"] if s["set"] >= 0})
            m = dict(m, on_boundary=on_boundary_share(dance.report))
            rows.append((audio.stem, source, dance.report["bpm"], sets, m, b, sec))
            print(f"{audio.stem} {source}: |σ-1| {m['mean_abs_sigma_minus_1']:.3f} "
                  f"BAS {m['bas_fact']:.3f}/{b['bas_fact']:.3f}", file=sys.stderr)

    print(f"\npreset {args.preset}, seed {args.seed}\n")
    print("| song | beats | bpm | sets | mean abs(σ-1) | filled | on-boundary | BAS FACT (walk) | "
          "BAS Bailando (walk) | skate before → after (m/s) | distinct | time (s) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    ok = {"sigma": True, "filled": True, "bas": True, "skate": True}
    for stem, source, bpm, sets, m, b, sec in rows:
        ok["sigma"] &= m["mean_abs_sigma_minus_1"] <= 0.10
        ok["filled"] &= m["beat_sets_filled"] == 1.0
        ok["bas"] &= m["bas_fact"] > b["bas_fact"] and m["bas_bailando"] > b["bas_bailando"]
        ok["skate"] &= m["foot_skate"] <= 0.5 * m["foot_skate_before"]
        print(f"| {stem} | {source} | {bpm:.1f} | {sets} | {m['mean_abs_sigma_minus_1']:.3f} | "
              f"{m['beat_sets_filled']:.2f} | {m['on_boundary']:.2f} | "
              f"{m['bas_fact']:.3f} ({b['bas_fact']:.3f}) | "
              f"{m['bas_bailando']:.3f} ({b['bas_bailando']:.3f}) | "
              f"{m['foot_skate_before']:.3f} → {m['foot_skate']:.3f} | "
              f"{m['distinct_segments']:.2f} | {sec:.2f} |")
    if rows:
        sig = [r[4]["mean_abs_sigma_minus_1"] for r in rows]
        fa = np.mean([r[4]["bas_fact"] for r in rows])
        fw = np.mean([r[5]["bas_fact"] for r in rows])
        ba = np.mean([r[4]["bas_bailando"] for r in rows])
        bw = np.mean([r[5]["bas_bailando"] for r in rows])
        onb = np.mean([r[4]["on_boundary"] for r in rows])
        print(f"\n{len(rows)} dances: mean on-boundary share {onb:.3f}; "
              f"mean abs(σ-1) worst {max(sig):.3f}; mean BAS FACT "
              f"{fa:.3f} vs random walk {fw:.3f} (x{fa / fw:.2f}), Bailando {ba:.3f} vs "
              f"{bw:.3f} (x{ba / bw:.2f})")
        print("targets: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in ok.items()))
        ratio = [(r[4]["foot_skate"] / r[4]["foot_skate_before"], f"{r[0]} {r[1]}")
                 for r in rows if r[4]["foot_skate_before"] > 0]
        over = sorted((x for x in ratio if x[0] > 0.5), reverse=True)
        print(f"skate after / before: {len(over)} of {len(ratio)} dances over 0.5, worst "
              f"{max(ratio)[0]:.3f}" + "".join(f"; {n} {x:.3f}" for x, n in over))
    for stem, source, msg in failures:
        print(f"\nFAILED {stem} ({source}): {msg}")

    if longest is not None and args.preset == "default":
        from dancegraph.audio.beats import read_beats_file

        ref = read_beats_file(longest[0])
        dur = longest[1]
        reps = int(np.ceil(180.0 / dur))
        times = np.concatenate([ref + k * dur for k in range(reps)])
        times = times[times <= 180.0]
        env, efps = longest[2]
        env3 = (np.tile(np.asarray(env), reps), efps)
        beats = _beats_obj(times, np.zeros(0), np.ones(len(times)), "file")
        runs = []
        for _ in range(3):
            t1 = time.perf_counter()
            d = choreograph(beats, graph, rng=np.random.default_rng(args.seed), duration=180.0,
                            envelope=env3, baseline=False)
            runs.append((time.perf_counter() - t1, d.timings))
        best = min(runs, key=lambda r: r[1]["search"] + r[1]["warp"])
        sw = [r[1]["search"] + r[1]["warp"] for r in runs]
        tm = best[1]
        print(f"\n3-minute song ({longest[0].name[:-6]} repeated to 180 s, {len(times)} "
              f"beats), graph loaded: **search + warp {min(sw):.2f} s** (best of 3: "
              f"{', '.join(f'{v:.2f}' for v in sw)}; search {tm['search']:.2f}, warp "
              f"{tm['warp']:.2f}); with foot locking {tm['foot_lock']:.2f} s and metrics "
              f"{tm['metrics']:.2f} s the whole choreograph call takes "
              f"{min(r[0] for r in runs):.2f} s; target: search + warp <= 2 s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
