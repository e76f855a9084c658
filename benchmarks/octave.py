"""End-to-end beat alignment of the dance with detected beats (issue 12's BAS ratio target).

Run: /work/venv/bin/python benchmarks/octave.py [--seed S] [--seeds K] [--songs N]
[--match TEXT] [--no-tracked] [--before]

``--ternary SET_DIR`` prints instead the ternary-level survey of BENCHMARKS.md (``### Ternary
tempo levels``) over the shared annotated songs and the constructed set in SET_DIR (from
``benchmarks/structure_set.py``), no dances.

With ``--seeds K`` every dance is made with seeds S .. S+K-1 and the BAS figures are
means over them (the per-seed ratios go to stderr); ``--match`` keeps the songs whose
name contains TEXT.

For every shared annotated song (../shared/data/music/annotated and midi, each with a
``NAME.beats``), the dance is made as ``dancegraph dance`` makes it: beats detected by the
default tracker with the automatic tempo octave (``tempo_octave="auto"``), a dance
choreographed on the shared CMU library's graph (30 fps, seed 0). From the dance's output
frames its motion beats are found (the local minima of joint speed,
:func:`dancegraph.metrics.motion.motion_beats`) and Bailando's BAS is measured twice:

* against the song's *reference* beats (the annotation);
* against a control grid: as many beats as the reference, at 0.83 × the reference's median
  beat period, starting half a (control) period after the first reference beat.

The target is ``BAS(reference) >= 1.5 x BAS(control)`` on every song. The same is
printed for the tracker's own level (``tempo_octave="tracked"``, the behaviour before the
octave choice) unless ``--no-tracked``, and with ``--before`` for the tracker before the
local swing check (automatic octave, ``swing_local=False``), in the same run. Prints a
markdown table.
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
sys.path.insert(0, str(ROOT / "benchmarks"))
from dance import songs  # noqa: E402  (the same song list as the dance table)

SHARED = Path(os.environ.get("DANCEGRAPH_SHARED", ROOT.parent / "shared"))
CMU = SHARED / "data" / "mocap" / "cmu"
#: Control grid period as a fraction of the reference's median period.
CONTROL_RATIO = 0.83
#: The target ratio BAS(reference) / BAS(control).
TARGET = 1.5


def control_grid(ref: np.ndarray) -> np.ndarray:
    """The control beats: ``len(ref)`` beats at 0.83 x the median period, half a period
    after the first reference beat."""
    period = CONTROL_RATIO * float(np.median(np.diff(ref)))
    return ref[0] + period * (0.5 + np.arange(len(ref)))


def dance_motion_beats(dance) -> np.ndarray:
    """Motion beats (s) of a dance's output frames (end sites excluded, as the metrics)."""
    from dancegraph.metrics.motion import motion_beats
    from dancegraph.motion.kinematics import forward_kinematics

    m = dance.motion
    pos = forward_kinematics(m)
    return motion_beats(pos[:, ~m.skeleton.end_sites], m.fps)


def ternary_survey(set_dir: Path) -> None:
    """Per song: the chosen beats' two- and three-phase accent contrasts, the onset ratio
    at the midpoints of every third beat, and beat F of the chosen beats, of every third
    of them (x1/3) and of those with their midpoints (x2/3)."""
    import json

    from dancegraph.audio.beats import detect_beats, read_beats_file
    from dancegraph.audio.io import load_audio
    from dancegraph.audio.octave import _at, _peaks, accent_curve, double_times, halve_times
    from dancegraph.audio.onset import LOW_SPLIT_HZ, onset_features
    from dancegraph.metrics.beats import beat_scores

    items = [(a.stem, a, read_beats_file(b), "") for a, b in songs()]
    for d in json.loads((set_dir / "index.json").read_text()):
        meta = json.loads((set_dir / f"{d['name']}.json").read_text())
        items.append((d["name"], set_dir / f"{d['name']}.wav", np.asarray(meta["beats"]),
                      f"{d['split']}, {meta['meter']}/4"))
    print("| song | set | ref bpm | bpm | c2 | c3 | r3 | F | F x1/3 | F x2/3 |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, audio, ref, tag in items:
        if np.sum(ref >= 5.0) == 0:
            continue
        y, sr = load_audio(audio)
        f = onset_features(y, sr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = detect_beats(y, sr, features=f).times
        fps = f.fps
        acc = accent_curve(f.envelope, fps, f.flux[:, f.centres < LOW_SPLIT_HZ].sum(axis=1), t)
        c2 = halve_times(t, acc, fps)[2]
        m = sorted(float(_at(acc, t[p::3] * fps).mean()) for p in range(3))
        c3 = 1.0 - (m[0] + m[1]) / 2.0 / m[2] if m[2] > 0 else 0.0
        a = _at(acc, t * fps)
        t3 = t[int(np.argmax([a[p::3].mean() for p in range(3)]))::3]
        env = _peaks(f.envelope, fps)
        r3 = float(_at(env, 0.5 * (t3[:-1] + t3[1:]) * fps).mean() / _at(env, t3 * fps).mean())
        fm = [beat_scores(ref, x)["f_measure"] for x in (t, t3, double_times(t3))]
        print(f"| {name} | {tag or 'shared'} | {60 / np.median(np.diff(ref)):.1f} | "
              f"{60 / np.median(np.diff(t)):.1f} | {c2:.2f} | {c3:.2f} | {r3:.2f} | "
              + " | ".join(f"{x:.2f}" for x in fm) + " |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", type=int, default=1, help="seeds per dance (mean BAS)")
    ap.add_argument("--match", default="", help="only songs whose name contains this")
    ap.add_argument("--songs", type=int, default=0, help="only the first N songs")
    ap.add_argument("--no-tracked", action="store_true",
                    help="skip the tracker's own level (before the octave choice)")
    ap.add_argument("--before", action="store_true",
                    help="also the tracker before the local swing check (swing_local off)")
    ap.add_argument("--ternary", type=Path, default=None, metavar="SET_DIR",
                    help="print the ternary-level survey instead (constructed set dir)")
    args = ap.parse_args()
    if args.ternary is not None:
        ternary_survey(args.ternary)
        return 0

    from dancegraph.audio.beats import read_beats_file
    from dancegraph.audio.io import load_audio
    from dancegraph.audio.onset import onset_features
    from dancegraph.audio.sources import song_beats
    from dancegraph.metrics.motion import bas_bailando
    from dancegraph.pipeline import load_graph
    from dancegraph.synth.search import choreograph

    t0 = time.perf_counter()
    graph = load_graph(CMU)
    print(f"graph loaded in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    modes = ("auto",) if args.no_tracked else ("auto", "tracked")
    if args.before:
        modes = modes + ("before",)
    rows = []
    for audio, ref_file in [s for s in songs() if args.match in s[0].name][: args.songs or None]:
        ref = read_beats_file(ref_file)
        ctrl = control_grid(ref)
        y, sr = load_audio(audio)
        dur = len(y) / sr
        feats = onset_features(y, sr)
        row = {"song": audio.stem, "ref_bpm": 60.0 / float(np.median(np.diff(ref)))}
        for mode in modes:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                beats = song_beats(y, sr, features=feats, audio_name=audio.name,
                                   tempo_octave="auto" if mode == "before" else mode,
                                   tracker_params=({"swing_local": False}
                                                   if mode == "before" else None))
            refs, ctls, ratios = [], [], []
            for seed in range(args.seed, args.seed + max(1, args.seeds)):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    dance = choreograph(beats, graph, rng=np.random.default_rng(seed),
                                        duration=dur, envelope=feats.onset, music=audio.name,
                                        baseline=False)
                mb = dance_motion_beats(dance)
                d = dance.motion.n_frames / dance.motion.fps
                refs.append(bas_bailando(mb, ref, duration=d))
                ctls.append(bas_bailando(mb, ctrl, duration=d))
                ratios.append(refs[-1] / ctls[-1] if ctls[-1] > 0 else float("inf"))
            b_ref, b_ctl = float(np.mean(refs)), float(np.mean(ctls))
            if args.seeds > 1:
                print(f"{audio.stem} {mode}: per-seed ratios "
                      f"{' '.join(f'{r:.2f}' for r in ratios)}", file=sys.stderr)
            row[mode] = {"bpm": beats.bpm, "octave": beats.octave, "ref": b_ref, "ctl": b_ctl,
                         "ratio": b_ref / b_ctl if b_ctl > 0 else float("inf")}
            print(f"{audio.stem} {mode}: bpm {beats.bpm:.1f} BAS ref {b_ref:.3f} "
                  f"control {b_ctl:.3f}", file=sys.stderr)
        rows.append(row)

    head = "| song | ref bpm | bpm (octave) | BAS ref | BAS control | ratio |"
    sep = "|---|---:|---:|---:|---:|---:|"
    for extra in modes[1:]:
        head += f" {extra} bpm | {extra} ratio |"
        sep += "---:|---:|"
    print(head)
    print(sep)
    for r in rows:
        a = r["auto"]
        line = (f"| {r['song']} | {r['ref_bpm']:.1f} | {a['bpm']:.1f} ({a['octave']:+d}) | "
                f"{a['ref']:.3f} | {a['ctl']:.3f} | {a['ratio']:.2f} |")
        for extra in modes[1:]:
            line += f" {r[extra]['bpm']:.1f} | {r[extra]['ratio']:.2f} |"
        print(line)
    for mode in modes:
        ratios = [r[mode]["ratio"] for r in rows]
        ok = sum(x >= TARGET for x in ratios)
        print(f"\n{mode}: {ok}/{len(rows)} songs reach BAS(ref) >= {TARGET} x BAS(control); "
              f"min ratio {min(ratios):.2f}, median {np.median(ratios):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
