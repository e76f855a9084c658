"""Foot skating of whole dances locked with lock pieces of several lengths (issue 13).

For the first ``--songs`` songs of ``benchmarks/dance.py`` (reference beats, seed 0, default
preset) the unlocked dance (``choreograph(lock_feet=False)``) is locked with whole contact
runs, with the old pieces (runs > 3 s cut on a 2 s grid), with 1 s pieces (runs > 1.5 s)
and with today's lock (the mean over a window of +-LOCK_RUN in the run,
:func:`~dancegraph.synth.footlock.slide_targets`); mean foot skating (m/s, contacts of the
unlocked motion), the largest per-dance ratio after / before and the IK miss are printed.
Run from the project root::

    PYTHONPATH=src python benchmarks/lock_pieces.py [--songs 8]
"""

from __future__ import annotations

import argparse
import os
import warnings

import numpy as np
from dance import CMU, songs

from dancegraph.audio.beats import onset_envelope
from dancegraph.audio.io import load_audio
from dancegraph.metrics.motion import foot_skate
from dancegraph.motion.contacts import find_legs, foot_contacts
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.pipeline import load_graph, song_beats
from dancegraph.synth import footlock as fl
from dancegraph.synth.params import preset
from dancegraph.synth.search import choreograph


def lock(m, pieces_of) -> tuple[float, float, float]:
    """Skate before and after locking with ``pieces_of`` (None: :func:`fl.foot_lock`),
    and the IK miss (m): the locked ankle's largest distance from its target."""
    pos, grot = forward_kinematics(m, return_rotations=True)
    legs = find_legs(m.skeleton)
    c = foot_contacts(pos, m.fps, legs)
    ramp = max(1, int(round(0.2 * m.fps)))
    out, aims = m, []
    for li, leg in enumerate(legs):
        if pieces_of is None:
            frames, target = fl.slide_targets(pos, c, li, leg, ramp, fl.lock_half(m.fps))
        else:
            pieces = pieces_of(c[:, li, :].any(axis=1), m.fps)
            if not pieces:
                continue
            frames, target = fl.lock_targets(pos, c, li, leg, pieces, ramp)
        out = fl.two_bone_ik(out, leg, target, frames, pos, grot)
        aims.append((leg, frames, target))
    p2 = forward_kinematics(out)
    miss = max((float(np.linalg.norm(p2[fr, leg.ankle] - t, axis=1).max())
                for leg, fr, t in aims if len(fr)), default=0.0)
    return foot_skate(pos, m.fps, legs, c), foot_skate(p2, m.fps, legs, c), miss


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--songs", type=int, default=8)
    args = ap.parse_args()
    conf = preset("default")
    graph = load_graph(CMU)
    ways = {"whole run": lambda mk, f: fl.lock_pieces(mk, f, max_run=1e9),
            "3 s / 2 s (before)": lambda mk, f: fl.lock_pieces(mk, f, max_run=3.0, piece=2.0),
            f"{fl.LOCK_RUN:g} s / {fl.LOCK_PIECE:g} s pieces (before)": fl.lock_pieces,
            f"window of ±{fl.LOCK_RUN:g} s in the run (now)": None}
    rows = {k: [] for k in ["unlocked", *ways]}
    ratio = {k: [] for k in ways}
    misses = {k: [] for k in ways}
    for audio, beats_file in songs()[:args.songs]:
        y, sr = load_audio(audio)
        env = onset_envelope(y, sr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            beats = song_beats(y, sr, beats_file=beats_file, envelope=env, audio_name=audio.name,
                               tracker=conf.tracker, tracker_params=conf.tracker_params)
        d = choreograph(beats, graph, rng=np.random.default_rng(0), duration=len(y) / sr,
                        envelope=env, music=audio.name, params=conf.search, lock_feet=False,
                        baseline=False)
        for k, f in ways.items():
            before, after, miss = lock(d.motion, f)
            rows[k].append(after)
            ratio[k].append(after / before)
            misses[k].append(miss)
        rows["unlocked"].append(before)
    print(f"load average {os.getloadavg()}; {args.songs} songs, mean foot skating (m/s), "
          "largest after / before, dances over 0.5, largest IK miss (cm)")
    for k, v in rows.items():
        if k == "unlocked":
            print(f"| {k} | {np.mean(v):.4f} | | | |")
        else:
            r = np.array(ratio[k])
            print(f"| {k} | {np.mean(v):.4f} | {r.max():.3f} | {int((r > 0.5).sum())} | "
                  f"{100 * max(misses[k]):.2f} |")


if __name__ == "__main__":
    main()
