"""Foot skating of whole dances locked with lock pieces and windows of several lengths
(issue 13).

For the first ``--songs`` songs of ``benchmarks/dance.py`` (reference beats, seed 0, default
preset) the unlocked dance (``choreograph(lock_feet=False)``) is locked with whole contact
runs, with the old pieces (runs > 3 s cut on a 2 s grid), with 1 s pieces (runs > 1.5 s),
with the former window lock (the mean over the frames of the run within ±1.5 s,
contacts of a ±1 s local floor: it looks 2.77 s around a frame), with a split second
(local floor ±0.5 s, run window ±0.5 s less the contacts' 2 frames: 1.2 s), with the
run window ±1 s on the ±1 s contacts (2.27 s), with each frame's own ±1 s window judging
its neighbours against that frame's floor, and with today's lock (the same, the
neighbours judged against the lowest height over what both frames' windows cover,
:func:`~dancegraph.synth.footlock.slide_targets` with ``windows``: 1.27 s); mean foot
skating (m/s, contacts of the unlocked motion), the largest per-dance ratio after /
before, the dances over 0.5 and the IK miss are printed, then (``--jumps``) the contact
frames of the shared CMU clips (at 30 fps) whose foot point is more than 10 cm above the
clip's lowest height of that point, for the ±1 s and ±0.5 s local floors and for the frames
today's lock counts in a run. Run from the project root::

    PYTHONPATH=src python benchmarks/lock_pieces.py [--songs 8] [--detected] [--seed 0] [--jumps]

(``--detected``: also the dances on the detected beats, as ``benchmarks/dance.py``.)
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
from dancegraph.motion.contacts import (
    FootWindows,
    Leg,
    contact_runs,
    find_legs,
    floor_radius,
    foot_contacts,
    foot_windows,
)
from dancegraph.motion.kinematics import forward_kinematics, resample
from dancegraph.motion.library import load_library
from dancegraph.pipeline import load_graph, song_beats
from dancegraph.synth import footlock as fl
from dancegraph.synth.params import preset
from dancegraph.synth.search import choreograph

#: The lock of today's foot locking is dancegraph.synth.footlock.slide_targets with each
#: frame's own window; the former locks (runs cut into pieces, the ±1.5 s window of the
#: run in the ±1 s contacts) live here for the comparison only.
LOCK_RUN = 1.5
_smoothstep = fl._smoothstep

#: The former lock (:func:`lock_pieces`): longer runs locked piece by piece, cut on a grid
#: of this many seconds (frame
#: ``k * piece * fps`` of the motion), an end piece shorter than half of it merged into
#: its neighbour, so no piece is longer than 1.5 times this (= :data:`LOCK_RUN`). Shorter
#: pieces cost foot skating (the foot moves from one lock point to the next): on the 17
#: shared songs 3 s pieces cost +2.5 % against whole runs, 2.25 s +5.5 %, 1.5 s +11 %
#: (BENCHMARKS.md, *Foot locking made local*); 1.5 s is the locality margin's choice.
LOCK_PIECE = 1.0


def lock_pieces(mask: np.ndarray, fps: float, *, max_run: float = LOCK_RUN,
                piece: float = LOCK_PIECE) -> list[tuple[int, int]]:
    """The frame ranges foot locking pins to one point each: the contact runs of
    ``mask``, a run longer than ``max_run`` seconds cut into pieces.

    The cuts lie on a grid of ``piece`` seconds counted from the motion's first frame,
    so a piece depends only on the frames near it: an edit far from a frame cannot move
    its lock point, even when one long contact run spans both (a whole run's mean
    would). An end piece shorter than half a piece joins its neighbour.

    Returns
    -------
    list of (int, int)
        Half-open ``(start, stop)`` ranges, in order.

    Examples
    --------
    >>> mask = np.zeros(400, bool); mask[10:20] = True; mask[40:130] = True
    >>> lock_pieces(mask, 30.0)
    [(10, 20), (40, 60), (60, 90), (90, 130)]
    >>> mask[130:300] = True
    >>> lock_pieces(mask, 30.0, max_run=3.0, piece=2.0)
    [(10, 20), (40, 120), (120, 180), (180, 240), (240, 300)]
    """
    cell = max(1, int(round(piece * fps)))
    longest = int(round(max_run * fps))
    out: list[tuple[int, int]] = []
    for s, e in contact_runs(mask):
        if e - s <= longest:
            out.append((s, e))
            continue
        bounds = [s] + list(range((s // cell + 1) * cell, e, cell)) + [e]
        if len(bounds) > 2 and 2 * (bounds[1] - bounds[0]) < cell:
            del bounds[1]
        if len(bounds) > 2 and 2 * (bounds[-1] - bounds[-2]) < cell:
            del bounds[-2]
        out.extend(zip(bounds[:-1], bounds[1:], strict=True))
    return out


def lock_targets(positions: np.ndarray, contacts: np.ndarray, li: int, leg: Leg,
                 pieces: list[tuple[int, int]], ramp: int) -> tuple[np.ndarray, np.ndarray]:
    """The ankle targets that pin ``pieces`` of leg ``li``'s contacts to the floor.

    Each piece locks the foot point down for more of it (the ball or the ankle) at its
    mean floor position; the correction is eased in over ``ramp`` frames before the
    piece and out after it (smoothstep), and where pieces' easings overlap their
    corrections are averaged by weight.

    Returns
    -------
    frames : ndarray of int
    targets : ndarray, shape (len(frames), 3)
        World ankle positions for :func:`two_bone_ik`.
    """
    f = len(positions)
    ankle = positions[:, leg.ankle]
    toe = positions[:, leg.toe] if leg.toe >= 0 else ankle
    delta = np.zeros((f, 2))
    weight = np.zeros(f)
    frames_all = np.arange(f)
    for s, e in pieces:
        toe_down = int(contacts[s:e, li, 1].sum()) if leg.toe >= 0 else -1
        point = toe if toe_down > int(contacts[s:e, li, 0].sum()) else ankle
        lock = point[s:e][:, [0, 2]].mean(axis=0)
        lo, hi = max(0, s - ramp), min(f, e + ramp)
        idx = frames_all[lo:hi]
        edge = np.clip(idx, s, e - 1)
        w = np.ones(len(idx))
        before = idx < s
        after = idx >= e
        w[before] = _smoothstep((idx[before] - (s - ramp - 1)) / (ramp + 1))
        w[after] = _smoothstep(((e - 1 + ramp + 1) - idx[after]) / (ramp + 1))
        d = lock[None, :] - point[edge][:, [0, 2]]
        delta[idx] += w[:, None] * d
        weight[idx] += w
    over = weight > 1
    delta[over] /= weight[over][:, None]
    frames = np.flatnonzero(weight > 0)
    target = ankle[frames].copy()
    target[:, [0, 2]] += delta[frames]
    return frames, target


class FrameFloor(FootWindows):
    """Neighbours judged against the frame's own floor (not the overlap of both windows)."""

    def overlap_floors(self, k: int) -> np.ndarray:
        return self.floors


class Window:
    """A window lock (:func:`fl.slide_targets`): ``half`` seconds each side, contacts of a
    ``floor`` s local floor; ``own``: each frame judges its run inside its own floor window
    (:meth:`~dancegraph.motion.contacts.FootWindows.judged`)."""

    def __init__(self, half: float, floor: float = 1.0, own: bool = False, less: int = 0,
                 frame_floor: bool = False):
        self.half, self.floor, self.own, self.less = half, floor, own, less
        self.frame_floor = frame_floor

    def targets(self, pos, fps, legs, li, leg, ramp):
        w = foot_windows(pos, fps, legs, floor_window=self.floor)
        c = w.contacts()
        if self.frame_floor:
            w = FrameFloor(w.heights, w.speeds, w.floors, w.height_tol, w.speed_tol, w.size)
        if self.own:
            return fl.slide_targets(pos, c, li, leg, ramp, w.radius, w)
        if self.half == LOCK_RUN:
            half = int(round(self.half * fps)) - 1          # the former lock_half
        else:
            half = floor_radius(fps, self.half) - self.less
        return fl.slide_targets(pos, c, li, leg, ramp, half)


def lock(m, pieces_of) -> tuple[float, float, float]:
    """Skate before and after locking with ``pieces_of`` (a :class:`Window` or a piece
    rule), and the IK miss (m): the locked ankle's largest distance from its target."""
    pos, grot = forward_kinematics(m, return_rotations=True)
    legs = find_legs(m.skeleton)
    c = foot_contacts(pos, m.fps, legs)
    ramp = max(1, int(round(0.2 * m.fps)))
    out, aims = m, []
    for li, leg in enumerate(legs):
        if isinstance(pieces_of, Window):
            frames, target = pieces_of.targets(pos, m.fps, legs, li, leg, ramp)
        else:
            pieces = pieces_of(c[:, li, :].any(axis=1), m.fps)
            if not pieces:
                continue
            frames, target = lock_targets(pos, c, li, leg, pieces, ramp)
        out = fl.two_bone_ik(out, leg, target, frames, pos, grot)
        aims.append((leg, frames, target))
    p2 = forward_kinematics(out)
    miss = max((float(np.linalg.norm(p2[fr, leg.ankle] - t, axis=1).max())
                for leg, fr, t in aims if len(fr)), default=0.0)
    return foot_skate(pos, m.fps, legs, c), foot_skate(p2, m.fps, legs, c), miss


def run_members(pos, fps, legs) -> np.ndarray:
    """Frames (F, L) that today's lock counts in some contact frame's run (judged inside
    that frame's own floor window)."""
    w = foot_windows(pos, fps, legs)
    c = w.contacts()
    f = len(pos)
    out = c.any(axis=2).copy()
    for li in range(len(legs)):
        mask = c[:, li, :].any(axis=1)
        for sign in (1, -1):
            run = mask
            for k in range(1, w.radius + 1):
                run = run & w.judged(sign * k)[:, li, :].any(axis=1)
                t = np.flatnonzero(run) + sign * k
                out[t[(t >= 0) & (t < f)], li] = True
    return out


def jumps() -> None:
    """Feet in contact (per frame and leg) whose ankle and ball are both more than 10 cm
    above the clip's lowest ankle and ball, per local floor window."""
    lib = load_library(CMU)
    rows = {"±1 s floor (contacts, both)": 0, "±0.5 s floor (contacts, split)": 0,
            "today's runs (±1 s own window)": 0}
    total = {k: 0 for k in rows}
    worst = {k: ("", 0) for k in rows}
    for clip in lib.clips:
        m = resample(clip, 30.0)
        pos = forward_kinematics(m)
        legs = find_legs(m.skeleton)
        pts = [(li, k, getattr(leg, a)) for li, leg in enumerate(legs)
               for k, a in enumerate(("ankle", "toe")) if getattr(leg, a) >= 0]
        low = {k: min(pos[:, j, 1].min() for _, kk, j in pts if kk == k) for k in (0, 1)}
        high = np.zeros((len(pos), len(legs), 2), bool)
        for li, k, j in pts:
            high[:, li, k] = pos[:, j, 1] > low[k] + 0.10
        high = high.all(axis=2)               # the foot's lowest point 10 cm up
        for name, cts in (("±1 s floor (contacts, both)", foot_contacts(pos, 30.0, legs)),
                          ("±0.5 s floor (contacts, split)",
                           foot_contacts(pos, 30.0, legs, floor_window=0.5))):
            cts = cts.any(axis=2)
            n = int((cts & high).sum())
            rows[name] += n
            total[name] += int(cts.sum())
            if n > worst[name][1]:
                worst[name] = (m.name, n)
        mem = run_members(pos, 30.0, legs)
        n = int((mem & high).sum())
        rows["today's runs (±1 s own window)"] += n
        total["today's runs (±1 s own window)"] += int(mem.sum())
        if n > worst["today's runs (±1 s own window)"][1]:
            worst["today's runs (±1 s own window)"] = (m.name, n)
    print(f"{len(lib.clips)} CMU clips at 30 fps: contact frames > 10 cm above the clip's floor")
    for k in rows:
        print(f"| {k} | {rows[k]} of {total[k]} | worst {worst[k][0]}: {worst[k][1]} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--songs", type=int, default=8)
    ap.add_argument("--jumps", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--detected", action="store_true",
                    help="also the dances on dancegraph's detected beats")
    args = ap.parse_args()
    conf = preset("default")
    graph = load_graph(CMU)
    ways = {"whole run": lambda mk, f: lock_pieces(mk, f, max_run=1e9),
            "3 s / 2 s (before)": lambda mk, f: lock_pieces(mk, f, max_run=3.0, piece=2.0),
            f"{LOCK_RUN:g} s / {LOCK_PIECE:g} s pieces (before)": lock_pieces,
            f"window of ±{LOCK_RUN:g} s in the run, ±1 s floor (before; 2.77 s)":
                Window(LOCK_RUN),
            "window ±1 s in the run, ±1 s floor (2.27 s)": Window(1.0),
            "split: ±0.5 s floor, run ±0.5 s - 2 frames (1.2 s)": Window(0.5, 0.5, less=2),
            "own ±1 s window, neighbours against the frame's floor (1.27 s)":
                Window(1.0, own=True, frame_floor=True),
            "own ±1 s window: floor and run (now; 1.27 s)": Window(1.0, own=True)}
    rows = {k: [] for k in ["unlocked", *ways]}
    ratio = {k: [] for k in ways}
    misses = {k: [] for k in ways}
    names: list[str] = []
    cases = [(a, b) for a, b in songs()[:args.songs]]
    if args.detected:
        cases += [(a, None) for a, _ in songs()[:args.songs]]
    for audio, beats_file in cases:
        y, sr = load_audio(audio)
        env = onset_envelope(y, sr)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            beats = song_beats(y, sr, beats_file=beats_file, envelope=env, audio_name=audio.name,
                               tracker=conf.tracker, tracker_params=conf.tracker_params)
        d = choreograph(beats, graph, rng=np.random.default_rng(args.seed), duration=len(y) / sr,
                        envelope=env, music=audio.name, params=conf.search, lock_feet=False,
                        baseline=False)
        for k, f in ways.items():
            before, after, miss = lock(d.motion, f)
            rows[k].append(after)
            ratio[k].append(after / before)
            misses[k].append(miss)
        rows["unlocked"].append(before)
        names.append(f"{audio.stem} {'reference' if beats_file else 'detected'}")
        # Today's lock is foot_lock itself (the dance's own lock).
        now = fl.foot_lock(d.motion)[0]
        legs = find_legs(d.motion.skeleton)
        pos = forward_kinematics(d.motion)
        p2 = forward_kinematics(now)
        assert np.isclose(foot_skate(p2, d.motion.fps, legs, foot_contacts(pos, d.motion.fps,
                                                                           legs)),
                          rows["own ±1 s window: floor and run (now; 1.27 s)"][-1])
    print(f"load average {os.getloadavg()}; {len(cases)} dances, mean foot skating (m/s), "
          "largest after / before, dances over 0.5, largest IK miss (cm)")
    for k, v in rows.items():
        if k == "unlocked":
            print(f"| {k} | {np.mean(v):.4f} | | | |")
        else:
            r = np.array(ratio[k])
            print(f"| {k} | {np.mean(v):.4f} | {r.max():.3f} | {int((r > 0.5).sum())} | "
                  f"{100 * max(misses[k]):.2f} |")
    for k in list(ways)[3:]:
        over = [f"{n} {r:.3f}" for n, r in zip(names, ratio[k], strict=True) if r > 0.5]
        print(f"over 0.5 with {k}: {', '.join(over) or 'none'}")
    if args.jumps:
        jumps()


if __name__ == "__main__":
    main()
