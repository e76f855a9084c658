"""Where the foot skating left after foot locking comes from, per dance of the dance table.

For each song of ``benchmarks/dance.py`` (reference and detected beats, default preset,
``--seed``) the dance is choreographed as the table does; its unlocked motion is locked
again with :func:`~dancegraph.synth.footlock.foot_lock` (the table's lock, byte for byte)
and the metric's contact samples (a foot point on a frame, contacts of the unlocked
motion, :func:`~dancegraph.metrics.motion.foot_skate`) are split by where they lie:

* ``pinned``: inside a lock run of at most ``lock_half + 1`` frames (one lock point);
* ``glide``: inside a longer run (the lock point follows the window mean of the run);
* ``edge``: a run's first or last frame (its central difference takes an eased frame);
* ``free``: a contact frame the lock does not target (none expected).

Printed per dance: before -> after, the ratio, each class's share of the skating left,
``on blends``: the share of the skating before locking, and of the skating left, on the
frames of blend (transition) segments; ``net``: the foot points' net horizontal
displacement over the contact runs longer than 2 x
:func:`~dancegraph.synth.footlock.lock_frames`, as a share of their path in contact
before locking; ``floor``: the skating those runs' contact samples would keep moving at
their net speed, as a ratio to the skating before. A lock whose point depends only on the
frames within ``lock_frames`` cannot undo a net displacement (far inside a long run it
must follow the foot), so but for the few centimetres its window can hold at either end
of a run, ``floor`` is a floor of what any such lock leaves. Then the largest horizontal
IK miss, the largest per-frame joint jump (m) before and after locking, and the ratios of
the window lock before issue 13's 1 s (the mean over the run within ±1.5 s, contacts of a
±1 s floor: it looks 2.77 s around a frame, ``lock_pieces.Window(1.5)``) and of a
whole-run lock (each contact run pinned to one point, :func:`lock_pieces.lock_targets`;
not local: it looks the whole run).
Run from the project root::

    PYTHONPATH=src python benchmarks/skate_sources.py [--seed 0] [--only gtzan_rock,...]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from dance import CMU, songs
from lock_pieces import Window, lock, lock_targets

from dancegraph.audio.beats import onset_envelope
from dancegraph.audio.io import load_audio
from dancegraph.metrics.motion import foot_skate
from dancegraph.motion.contacts import contact_runs, find_legs, foot_windows
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.pipeline import load_graph, song_beats
from dancegraph.synth import footlock as fl
from dancegraph.synth.params import preset
from dancegraph.synth.search import choreograph

CLASSES = ("pinned", "glide", "edge", "free")


def _speed(p: np.ndarray, fps: float) -> np.ndarray:
    return np.linalg.norm(np.gradient(p[:, [0, 2]], axis=0), axis=-1) * fps


def sources(unlocked, report: dict) -> dict:
    """The split of one dance's skating (see the module docstring)."""
    fps = unlocked.fps
    legs = find_legs(unlocked.skeleton)
    pos, grot = forward_kinematics(unlocked, return_rotations=True)
    windows = foot_windows(pos, fps, legs, floor_window=fl.FLOOR_WINDOW)
    locked, contacts = fl.foot_lock(unlocked, legs=legs, positions=pos, grotations=grot)
    after = forward_kinematics(locked)
    ramp = max(1, int(round(0.2 * fps)))
    half, reach = windows.radius, fl.lock_frames(fps)
    tr = np.zeros(unlocked.n_frames, bool)
    for s in report["segments"]:
        if s["transition"]:
            tr[int(round(s["t_start"] * fps)):int(round(s["t_end"] * fps))] = True
    left = dict.fromkeys(CLASSES, 0.0)
    before_sum = before_tr = after_tr = net = path = floor = 0.0
    miss = 0.0
    whole = locked
    for li, leg in enumerate(legs):
        mask = contacts[:, li].any(axis=1)
        frames, target = fl.slide_targets(pos, contacts, li, leg, ramp, half, windows)
        targeted = np.zeros(len(mask), bool)
        targeted[frames] = True
        err = np.linalg.norm((after[frames, leg.ankle] - target)[:, [0, 2]], axis=-1)
        miss = max(miss, float(err.max()) if len(err) else 0.0)
        cls = np.full(len(mask), "", dtype=object)
        runs = contact_runs(mask)
        for s, e in runs:
            cls[s:e] = "pinned" if e - s <= half + 1 else "glide"
            cls[s] = cls[e - 1] = "edge"
        cls[mask & ~targeted] = "free"
        for k, j in enumerate((leg.ankle, leg.toe)):
            if j < 0:
                continue
            c = contacts[:, li, k]
            vb, va = _speed(pos[:, j], fps), _speed(after[:, j], fps)
            before_sum += vb[c].sum()
            before_tr += vb[c & tr].sum()
            after_tr += va[c & tr].sum()
            for name in CLASSES:
                left[name] += va[c & (cls == name)].sum()
            for s, e in runs:
                if e - s > 2 * reach:
                    p = pos[s:e, j][:, [0, 2]]
                    net += np.linalg.norm(p[-1] - p[0])
                    # The point's contact samples in the run moving at its net speed.
                    floor += np.linalg.norm(p[-1] - p[0]) * fps * c[s:e].sum() / (e - s)
                    path += np.linalg.norm(np.diff(p, axis=0), axis=-1).sum()
        f2, t2 = lock_targets(pos, contacts, li, leg, runs, ramp)
        whole = fl.two_bone_ik(whole if li else unlocked, leg, t2, f2, pos, grot)
    b = foot_skate(pos, fps, legs, contacts)
    a = foot_skate(after, fps, legs, contacts)
    w = foot_skate(forward_kinematics(whole), fps, legs, contacts)
    total = sum(left.values()) or 1.0
    return {"before": b, "after": a, "ratio": a / b if b else 0.0,
            "shares": {k: v / total for k, v in left.items()},
            "transition_before": before_tr / before_sum if before_sum else 0.0,
            "transition_after": after_tr / total,
            "net": net / path if path else 0.0, "ik_miss": miss,
            "floor": floor / before_sum if before_sum else 0.0,
            "jump_before": float(np.linalg.norm(np.diff(pos, axis=0), axis=-1).max()),
            "jump_after": float(np.linalg.norm(np.diff(after, axis=0), axis=-1).max()),
            "whole_run_ratio": w / b if b else 0.0,
            "window_15_ratio": (lambda x: x[1] / x[0] if x[0] else 0.0)(lock(unlocked,
                                                                            Window(1.5)))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="", help="comma-separated song name prefixes")
    args = ap.parse_args()
    conf = preset("default")
    graph = load_graph(CMU)
    only = [s for s in args.only.split(",") if s]
    print(f"seed {args.seed}\n")
    print("| song | beats | before → after | ratio | left: pinned / glide / edge / free | "
          "on blends: before / left | net (long runs) | floor | IK miss (cm) | "
          "max jump before / after (m) | "
          "ratio: ±1.5 s window / whole run |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    misses: list[float] = []
    w15: list[float] = []
    whole: list[float] = []
    for audio, beats_file in songs():
        if only and not any(audio.stem.startswith(o) for o in only):
            continue
        y, sr = load_audio(audio)
        env = onset_envelope(y, sr)
        for source in ("reference", "detected"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                beats = song_beats(y, sr, beats_file=beats_file if source == "reference"
                                   else None, envelope=env, audio_name=audio.name,
                                   tracker=conf.tracker, tracker_params=conf.tracker_params)
            d = choreograph(beats, graph, rng=np.random.default_rng(args.seed),
                            duration=len(y) / sr, envelope=env, music=audio.name,
                            params=conf.search, lock_feet=conf.foot_lock, baseline=False)
            r = sources(d.unlocked, d.report)
            m = d.report["metrics"]
            assert abs(m["foot_skate"] - r["after"]) < 1e-12, "not the table's lock"
            sh = r["shares"]
            w15.append(r["window_15_ratio"])
            whole.append(r["whole_run_ratio"])
            if r["after"] > 0.5 * r["before"]:
                misses.append(r["ratio"])
            print(f"| {audio.stem} | {source} | {r['before']:.4f} → {r['after']:.4f} | "
                  f"{r['ratio']:.3f} | " + " / ".join(f"{sh[k]:.2f}" for k in CLASSES)
                  + f" | {r['transition_before']:.2f} / {r['transition_after']:.2f} | "
                  f"{r['net']:.2f} | {r['floor']:.2f} | "
                  f"{100 * r['ik_miss']:.2f} | {r['jump_before']:.3f} / {r['jump_after']:.3f}"
                  f" | {r['window_15_ratio']:.3f} / {r['whole_run_ratio']:.3f} |")
    print(f"\n{len(misses)} dances over 0.5" + (f" (worst {max(misses):.3f})" if misses else "")
          + f"; with a ±1.5 s window {sum(r > 0.5 for r in w15)}, with whole runs "
          f"{sum(r > 0.5 for r in whole)} (worst {max(whole, default=0):.3f})")


if __name__ == "__main__":
    main()
