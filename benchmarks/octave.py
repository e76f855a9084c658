"""End-to-end beat alignment of the dance with detected beats (issue 12's BAS ratio target).

Run: /work/venv/bin/python benchmarks/octave.py [--seed S] [--seeds K] [--songs N]
[--match TEXT] [--no-tracked] [--before]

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
SHARED = Path(os.environ.get("DANCEGRAPH_SHARED", ROOT.parent / "shared"))
MUSIC = SHARED / "data" / "music"
CMU = SHARED / "data" / "mocap" / "cmu"
#: Control grid period as a fraction of the reference's median period.
CONTROL_RATIO = 0.83
#: The target ratio BAS(reference) / BAS(control).
TARGET = 1.5


def songs() -> list[tuple[Path, Path]]:
    """(audio, reference beats) of every shared annotated and MIDI song."""
    out = []
    for sub in ("annotated", "midi"):
        for beats in sorted((MUSIC / sub).glob("*.beats")):
            stem = beats.name[: -len(".beats")]
            audio = [p for p in (MUSIC / sub).glob(stem + ".*")
                     if p.suffix in (".wav", ".flac", ".ogg")]
            if audio:
                out.append((audio[0], beats))
    return out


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
    args = ap.parse_args()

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
