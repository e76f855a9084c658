"""An oracle that reads the dance that was written, not the plan that made it.

The library is the built-in procedural dancer with one extra leaf joint, ``oracle``, whose
local rotation about Z (the first of its ZXY Euler channels, so no gimbal lock) encodes
where each frame comes from: ``angle = −170° + 60° · clip + 0.1° · native frame``. It has
weight 0 in the frame distance and a 1 mm bone, so it changes
neither the graph nor the search. After choreographing to a known, irregular beat list
and writing ``dance.bvh``, the file is read back with the small BVH parser below (not
``dancegraph.motion.bvh``); decoding the ramp gives the source frame of every output frame,
hence the output time at which each segment starts and ends. Each beat set's start must lie
within ±1 output frame of its beat. A companion test delays the written frames by one frame
and shows that the same check then fails.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from dancegraph.examples import example_library
from dancegraph.graph.build import build_graph
from dancegraph.motion import quat
from dancegraph.motion.bvh import format_bvh, save_bvh
from dancegraph.motion.skeleton import Motion, Skeleton
from dancegraph.synth.params import SearchParams
from dancegraph.synth.search import choreograph

BASE_DEG = -170.0     # the first clip's first frame
CLIP_DEG = 60.0       # degrees between clips (5 clips: -170 ... +100 at most)
FRAME_DEG = 0.1       # degrees per native frame (clips are < 300 frames: < 30 degrees)
FPS = 30.0


# ------------------------------------------------------------------ the constructed library

def _with_oracle(clips: list[Motion]) -> list[Motion]:
    sk = clips[0].skeleton
    head = sk.index("head")
    names = sk.names + ("oracle", "oracle_end")
    parents = np.concatenate([sk.parents, [head, sk.n_joints]])
    offsets = np.vstack([sk.offsets, [[0.0, 0.05, 0.0], [0.0, 0.001, 0.0]]])
    rot_ch = ("Zrotation", "Xrotation", "Yrotation")
    channels = sk.channels + (rot_ch, ())
    new = Skeleton(names=names, parents=parents, offsets=offsets, channels=channels,
                   unit=sk.unit, up=sk.up)
    out = []
    for c, m in enumerate(clips):
        n = m.n_frames
        assert n * FRAME_DEG < CLIP_DEG
        ang = np.deg2rad(BASE_DEG + CLIP_DEG * c + FRAME_DEG * np.arange(n))
        q = np.zeros((n, 4))
        q[:, 0], q[:, 3] = np.cos(ang / 2), np.sin(ang / 2)
        rots = np.concatenate([m.rotations, q[:, None, :], quat.identity((n, 1))], axis=1)
        out.append(Motion(skeleton=new, fps=m.fps, root_positions=m.root_positions,
                          rotations=rots, name=m.name))
    return out


@pytest.fixture(scope="module")
def oracle_graph():
    clips = _with_oracle(example_library())
    sk = clips[0].skeleton
    weights = {n: (0.0 if n == "oracle" else 1.0)
               for n, e in zip(sk.names, sk.end_sites, strict=True) if not e}
    return build_graph(clips, fps=FPS, cache=False, weights=weights)


class Beats:
    def __init__(self, times):
        self.times = np.asarray(times, float)
        self.bpm = 60.0 / float(np.median(np.diff(self.times)))
        self.downbeats = self.times[::4]
        self.strength = np.full(len(self.times), 0.5)


def irregular_beats(n: int = 24, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ibi = 0.5 * (1 + 0.08 * np.sin(np.arange(n) / 2.0)) + rng.uniform(-0.03, 0.03, n)
    return 0.6 + np.concatenate([[0.0], np.cumsum(ibi[:-1])])


# ------------------------------------------------------------------ a BVH reader of our own

def read_channels(text: str) -> tuple[dict[str, list[str]], dict[str, int], np.ndarray, float]:
    """Joint -> channel names, joint -> first column, the frame matrix and the frame time."""
    lines = text.splitlines()
    chans: dict[str, list[str]] = {}
    first: dict[str, int] = {}
    col = 0
    current = None
    k = 0
    while lines[k].strip() != "MOTION":
        tok = lines[k].split()
        if tok and tok[0] in ("ROOT", "JOINT"):
            current = tok[1]
        elif tok and tok[0] == "CHANNELS":
            chans[current] = tok[2:]
            first[current] = col
            col += int(tok[1])
        k += 1
    n = int(re.match(r"Frames:\s*(\d+)", lines[k + 1].strip()).group(1))
    dt = float(lines[k + 2].split(":")[1])
    data = np.array([ln.split() for ln in lines[k + 3:k + 3 + n]], dtype=float)
    return chans, first, data, dt


def decode(text: str, n_clips: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(clip index, native frame) of every output frame, from the oracle's Z angle."""
    chans, first, data, dt = read_channels(text)
    z = first["oracle"] + chans["oracle"].index("Zrotation")
    angle = data[:, z] - BASE_DEG
    clip = np.clip(np.floor((angle + 1e-6) / CLIP_DEG), 0, n_clips - 1).astype(int)
    frame = (angle - CLIP_DEG * clip) / FRAME_DEG
    return clip, frame, dt


def _moving(run: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """The frames of ``run`` that play the source on, not a held pose (a frame equal to
    a neighbour is held: before the first beat, after the last)."""
    prev = np.concatenate([[np.nan], frame[:-1]])
    nxt = np.concatenate([frame[1:], [np.nan]])
    held = (np.abs(frame - prev) < 1e-6) | (np.abs(frame - nxt) < 1e-6)
    kept = run[~held[run]]
    kept = kept if len(kept) >= 2 else run
    if len(kept) < 4:
        return kept
    # Blended frames next to the segment decode to a mix: their steps are off the
    # segment's own steady step, so only frames whose steps both sides are steady stay.
    d = np.diff(frame[kept])
    med = float(np.median(d))
    if med <= 0:
        return kept
    ok = (d > 0.75 * med) & (d < 1.0 / 0.75 * med)
    good = np.concatenate([[ok[0]], ok[:-1] & ok[1:], [ok[-1]]])
    steady = kept[good]
    return steady if len(steady) >= 2 else kept


def _crossing(frames_t: np.ndarray, src: np.ndarray, target: float) -> float:
    """Output time at which the played source frame reaches ``target`` (linear fit)."""
    a, b = np.polyfit(src, frames_t, 1) if len(src) > 1 else (0.0, frames_t[0])
    return float(a * target + b)


def set_start_times(text: str, report: dict, clip_names: list[str]) -> dict[int, float]:
    """Each beat set's start time, measured from the decoded motion.

    A set starts where its first segment starts; when that segment is a transition (a
    blend, whose frames decode to a mix), where the segment before it ends. Each time is
    the output time at which the decoded source frame of a plain segment reaches the
    segment's first (or end) frame, fitted over that segment's own output frames.
    """
    clip, frame, dt = decode(text, len(clip_names))
    t = np.arange(len(frame)) * dt
    segs = report["segments"]
    out: dict[int, float] = {}
    for i, s in enumerate(segs):
        if s["set"] < 0 or (i > 0 and segs[i - 1]["set"] == s["set"]):
            continue
        use, edge = (s, "frame_start") if not s["transition"] else (segs[i - 1], "frame_end")
        c = clip_names.index(use["clip"])
        lo, hi = use["frame_start"], use["frame_end"]
        # output frames playing this plain segment: its clip and source frames inside it
        inside = (clip == c) & (frame >= lo - 0.5) & (frame <= hi + 0.5)
        idx = np.nonzero(inside)[0]
        # keep the run of frames nearest the segment's nominal output span
        centre = 0.5 * (use["t_start"] + use["t_end"]) / dt
        runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
        run = _moving(min(runs, key=lambda r: abs(r.mean() - centre) if len(r) else 1e9), frame)
        out[s["set"]] = _crossing(t[run], frame[run], use[edge])
    return out


def boundary_errors(text: str, report: dict, clip_names: list[str]) -> np.ndarray:
    """Measured set start − its beat, in output frames, one per set (signed)."""
    beats = np.asarray(report["beats"])
    starts = set_start_times(text, report, clip_names)
    first_beat = {s["set"]: s["beat_start"] for s in report["segments"] if s["set"] >= 0}
    fps = FPS
    return np.array([(starts[k] - beats[first_beat[k]]) * fps for k in sorted(starts)])


def on_beats(err: np.ndarray) -> bool:
    """The oracle's verdict: every set start within ±1 output frame of its beat, and no
    systematic lag or lead of half a frame or more."""
    return bool(np.all(np.abs(err) <= 1.0) and abs(float(np.mean(err))) < 0.5)


def _dance(graph, tmp_path, seed: int = 5, beat_seed: int = 3, **params):
    beats = Beats(irregular_beats(seed=beat_seed))
    d = choreograph(beats, graph, rng=np.random.default_rng(seed), duration=float(
        beats.times[-1] + 0.6), fps=FPS, **params)
    path = save_bvh(d.motion, tmp_path / "dance.bvh", force=True)
    return path.read_text(), d.report


# ------------------------------------------------------------------ tests

def test_decoder_reads_the_library_it_encodes():
    clips = _with_oracle(example_library())
    names = [m.name for m in clips]
    for c, m in enumerate(clips):
        text = format_bvh(m[:50])
        clip, frame, _ = decode(text, len(names))
        assert np.all(clip == c)
        assert np.allclose(frame, np.arange(50), atol=1e-3)


def test_every_set_starts_on_its_beat_in_the_written_bvh(oracle_graph, tmp_path):
    text, report = _dance(oracle_graph, tmp_path)
    err = boundary_errors(text, report, list(oracle_graph.clip_names))
    assert len(err) >= 8
    assert on_beats(err), f"set starts off their beats by {np.round(err, 2)} frames"


def test_the_oracle_catches_a_dance_played_one_frame_late(oracle_graph, tmp_path):
    text, report = _dance(oracle_graph, tmp_path)
    lines = text.splitlines()
    k = lines.index("MOTION") + 3
    frames = lines[k:]
    late = "\n".join(lines[:k] + [frames[0]] + frames[:-1]) + "\n"
    err = boundary_errors(late, report, list(oracle_graph.clip_names))
    assert not on_beats(err), f"a one-frame delay went unnoticed: {np.round(err, 2)}"


# ------------------------------------------------------------------ every beat a boundary?

def boundary_times(text: str, report: dict, clip_names: list[str]) -> list[float]:
    """Output times of the dance's segment boundaries, measured from the decoded motion.

    A boundary is where a plain segment starts (the crossing of its first frame, fitted
    over its own output frames) or, before a transition, where the plain segment before
    it ends; the last segment's end counts too. Boundaries between two transitions are
    not measurable and are left out.
    """
    clip, frame, dt = decode(text, len(clip_names))
    t = np.arange(len(frame)) * dt
    segs = report["segments"]

    def crossing(s: dict, edge: str) -> float:
        c = clip_names.index(s["clip"])
        idx = np.nonzero((clip == c) & (frame >= s["frame_start"] - 0.5)
                         & (frame <= s["frame_end"] + 0.5))[0]
        centre = 0.5 * (s["t_start"] + s["t_end"]) / dt
        runs = np.split(idx, np.nonzero(np.diff(idx) > 1)[0] + 1)
        run = _moving(min(runs, key=lambda r: abs(r.mean() - centre) if len(r) else 1e9), frame)
        return _crossing(t[run], frame[run], s[edge])

    out = []
    for i, s in enumerate(segs):
        if not s["transition"]:
            out.append(crossing(s, "frame_start"))
        elif i > 0 and not segs[i - 1]["transition"]:
            out.append(crossing(segs[i - 1], "frame_end"))
    if segs and not segs[-1]["transition"]:
        out.append(crossing(segs[-1], "frame_end"))
    elif len(segs) > 1 and not segs[-2]["transition"]:
        # A blend ends the dance: its end is one natural frame after the first frame of
        # the pose held after it (the map reaches the last frame one frame early), at the
        # rate measured from the blend's own start to that hold.
        moving = np.abs(np.diff(frame)) > 1e-6
        if len(moving) and not moving[-1] and moving.any():
            hold = float(t[np.nonzero(moving)[0][-1] + 1]) - 0.5 * dt    # frame-quantised
            start = crossing(segs[-2], "frame_end")
            n = segs[-1]["frame_end"] - segs[-1]["frame_start"]
            out.append(start + (hold - start) * n / (n - 1))
    return sorted(out)


def beats_on_boundaries(text: str, report: dict, clip_names: list[str]) -> float:
    """Share of the beats (from the first on) with a measured segment boundary within
    ±1 output frame."""
    beats = np.asarray(report["beats"])
    bt = np.asarray(boundary_times(text, report, clip_names))
    near = np.abs(beats[:, None] - bt[None, :]).min(axis=1) <= 1.0 / FPS + 1e-9
    return float(near.mean())


@pytest.mark.parametrize("seed", range(5))
def test_the_paper_preset_puts_every_beat_on_a_segment_boundary(oracle_graph, tmp_path, seed):
    text, report = _dance(oracle_graph, tmp_path, seed=seed, beat_seed=seed + 3,
                          params=SearchParams.paper(), lock_feet=False)
    names = list(oracle_graph.clip_names)
    assert {s["beat_end"] - s["beat_start"] for s in report["segments"]} == {1}
    assert beats_on_boundaries(text, report, names) == 1.0
    err = boundary_errors(text, report, names)
    assert len(err) == len(report["beats"]) - 1 and on_beats(err)


def test_the_boundary_share_catches_a_late_paper_dance(oracle_graph, tmp_path):
    text, report = _dance(oracle_graph, tmp_path, params=SearchParams.paper(),
                          lock_feet=False)
    lines = text.splitlines()
    k = lines.index("MOTION") + 3
    names = list(oracle_graph.clip_names)
    late = "\n".join(lines[:k] + [lines[k]] * 2 + lines[k:-2]) + "\n"     # two frames late
    assert beats_on_boundaries(late, report, names) < 0.5
    late1 = "\n".join(lines[:k] + [lines[k]] + lines[k:-1]) + "\n"        # one frame late
    assert not on_beats(boundary_errors(late1, report, names))


def test_the_default_preset_puts_some_beats_off_boundaries(oracle_graph, tmp_path):
    # Measured the same way; the share is in BENCHMARKS.md (benchmarks/dance.py).
    text, report = _dance(oracle_graph, tmp_path)
    share = beats_on_boundaries(text, report, list(oracle_graph.clip_names))
    sets = {s["set"] for s in report["segments"] if s["set"] >= 0}
    assert (len(sets) + 1) / len(report["beats"]) - 0.01 <= share <= 1.0
