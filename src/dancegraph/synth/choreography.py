"""The plan of a dance as data: :class:`Choreography` (``plan.json``) and its realisation.

A :class:`Choreography` holds the choices that make a dance -- the song, the beats and
their beat sets, the graph's identity, the search parameters and seed, and the played
segments (:class:`Entry`) -- and what is needed to play them again exactly: each entry's
floor placement, its source-frame numbering (``origin``) and the time map's anchors that
fall inside it. It is frozen; every edit (:mod:`dancegraph.synth.edit`) returns a new one.

* :func:`plan_from_dance`: the plan of a dance :func:`~dancegraph.synth.search.choreograph`
  made (its realisation gives the same motion, byte for byte).
* :func:`realise_plan`: plan -> :class:`Realised` (the warped, placed and foot-locked
  motion, with the arrays an incremental realisation reuses); ``previous=`` recomputes
  only the frames an edit changed (assembly, warp, FK and foot locking), splicing them
  into the previous realisation's arrays: the result is the same bytes as from scratch.
* :func:`plan_report`: ``report.json``'s content of a realised plan.
* :meth:`Choreography.to_json` / :func:`load_plan` / :func:`save_plan`: ``plan.json``
  (``"format": "dancegraph-plan"``, ``"version": 1``), validated on load with a one-line
  :class:`~dancegraph.errors.InputError` naming the bad field.

How a plan is played (the locality rule of :mod:`dancegraph.synth.edit` rests on it):
entries whose ``origin`` continues the previous entry's (``origin + n_frames``) form one
*chunk*, numbered in one source-frame coordinate. Each chunk is played by a monotone
cubic (PCHIP) or linear time map through its anchors, extended by one anchor of each
neighbouring chunk (so its slopes are those of one map over the whole dance), and only
its own time span is taken from it. A plan with one chunk is played exactly as
:func:`dancegraph.synth.warp.realise` plays the path. Every step is per frame or per
anchor interval, so an output frame depends only on the entries and anchors around it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator

from .._util import atomic_write_text
from ..errors import InputError
from ..graph.blend import _blend
from ..graph.fileformat import FORMAT_VERSION
from ..graph.store import graph_key
from ..graph.walk import compose, place
from ..motion import quat
from ..motion.contacts import contact_runs, find_legs, foot_contacts
from ..motion.kinematics import forward_kinematics, root_yaw
from ..motion.skeleton import Motion
from .footlock import two_bone_ik
from .params import SearchParams
from .plan import BeatSet
from .report import baseline_walk, dance_report
from .tables import graph_tables
from .warp import (
    PlayedSegment,
    Realisation,
    _segment_motion,
    _uniform,
    _with_knots,
    beat_anchors,
    snap_boundaries,
)

__all__ = ["PLAN_FORMAT", "PLAN_VERSION", "Blend", "Entry", "Choreography", "Realised",
           "graph_identity", "check_graph", "plan_from_dance", "realise_plan", "plan_report",
           "load_plan", "save_plan", "entry_frames", "chunks"]

PLAN_FORMAT = "dancegraph-plan"
PLAN_VERSION = 1

#: Foot locking's reach (frames at 30 fps scale with fps): the contact detector's floor
#: window (1 s each side) plus the speed's central difference, and the easing (0.2 s).
FLOOR_WINDOW = 1.0
LOCK_BLEND = 0.2


# --------------------------------------------------------------------------- the data


@dataclass(frozen=True)
class Blend:
    """A fresh blend: a join that is not a graph edge, with what rebuilds it.

    The blend plays ``k`` frames: the source segment's clip frames ``a0 .. a0+k-1``
    (graph frame arrays) blended with the target's ``b0 .. b0+k-1`` aligned by
    ``T(theta, x0, z0)``, in the source's coordinates (as a graph transition).
    """

    source: int
    target: int
    theta: float
    x0: float
    z0: float
    k: int
    a0: int
    b0: int


@dataclass(frozen=True)
class Entry:
    """One played segment of a plan (or a fresh blend, ``segment == -1``).

    Choice fields: ``segment``, ``set``, ``beat_start``/``beat_end``, ``pinned``,
    ``style``, ``blend``. Realisation fields: ``place`` (its floor transform θ, x, z),
    ``origin`` (its first frame in its chunk's source numbering), ``anchors`` (the time
    map's anchors ``(source frame, seconds)`` inside it; None: computed when realised),
    ``drift`` (a floor correction eased over it, see :func:`_apply_drift`).
    Derived (recomputed when realised): ``t_start``, ``t_end``, ``sigma``.
    """

    segment: int
    set: int
    beat_start: int
    beat_end: int
    place: tuple[float, float, float]
    origin: int
    anchors: tuple[tuple[float, float], ...] | None = None
    pinned: bool = False
    style: str | None = None
    drift: tuple[float, ...] | None = None
    blend: Blend | None = None
    t_start: float = 0.0
    t_end: float = 0.0
    sigma: float = 1.0


@dataclass(frozen=True)
class Choreography:
    """The plan of a dance: every choice that makes it, as data.

    Attributes
    ----------
    song : dict
        ``path``, ``sha256``, ``duration`` (s) of the music danced to (the edited song
        when tempo edits were applied).
    beats : tuple of float
        The beat times in use (s); ``beats_source`` says where they came from.
    downbeats : tuple of float
    bpm : float
    tempo_edits : tuple of str
        ``START-END:RATE`` edits applied to the original song (already in ``song``).
    graph : dict
        ``key`` (:func:`~dancegraph.graph.store.graph_key`) and ``format``
        (the graph file-format version).
    params : dict
        :class:`SearchParams` as a dict.
    seed : int
    fps : float
        Output frame rate.
    sets : tuple of (int, int, float)
        Beat sets: start beat, stop beat, music intensity.
    entries : tuple of Entry
        The played segments, in order (calm start and settle included, ``set == -1``).
    music : str
        The name in the report.
    """

    song: dict
    beats: tuple[float, ...]
    beats_source: str
    downbeats: tuple[float, ...]
    bpm: float
    tempo_edits: tuple[str, ...]
    graph: dict
    params: dict
    seed: int
    fps: float
    sets: tuple[tuple[int, int, float], ...]
    entries: tuple[Entry, ...]
    music: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)

    # -- views -------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Seconds of music."""
        return float(self.song["duration"])

    @property
    def n_frames(self) -> int:
        """Output frames: ``round(duration * fps)`` (at least 1)."""
        return max(1, int(round(self.duration * self.fps)))

    @property
    def search_params(self) -> SearchParams:
        """The :class:`SearchParams` of the plan."""
        return SearchParams.from_kwargs(self.params)

    def beat_sets(self) -> list[BeatSet]:
        """The beat sets as :class:`BeatSet` (times from :attr:`beats`)."""
        t = self.beats
        return [BeatSet(a, b, float(t[a]), float(t[b]), float(z)) for a, b, z in self.sets]

    def replace(self, **changes: Any) -> Choreography:
        """A copy with ``changes`` (plans are immutable)."""
        return dataclasses.replace(self, **changes)

    # -- JSON ---------------------------------------------------------------------------
    def to_json(self) -> dict:
        """The ``plan.json`` content (see :func:`load_plan` for the schema)."""
        segs = []
        for e in self.entries:
            d: dict[str, Any] = {
                "set": e.set, "t_start": round(e.t_start, 6), "t_end": round(e.t_end, 6),
                "beat_start": e.beat_start, "beat_end": e.beat_end,
            }
            d.update({"sigma": round(e.sigma, 6), "segment": e.segment, "style": e.style,
                      "pinned": e.pinned, "place": list(e.place), "origin": e.origin,
                      "anchors": None if e.anchors is None else [list(a) for a in e.anchors]})
            if e.drift is not None:
                d["drift"] = list(e.drift)
            if e.blend is not None:
                d["blend"] = dataclasses.asdict(e.blend)
            segs.append(d)
        return {
            "format": PLAN_FORMAT, "version": PLAN_VERSION,
            "song": dict(self.song), "music": self.music,
            "beats": {"times": list(self.beats), "source": self.beats_source,
                      "downbeats": list(self.downbeats), "bpm": self.bpm},
            "tempo_edits": list(self.tempo_edits),
            "graph": dict(self.graph),
            "search": {"params": _jsonable(self.params), "seed": self.seed},
            "fps": self.fps,
            "sets": [[a, b, z] for a, b, z in self.sets],
            "segments": segs,
            "notes": list(self.notes),
        }


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def entry_labels(graph, e: Entry) -> dict:
    """The report keys of an entry that come from the graph: clip, frames, kind."""
    if e.blend is not None:
        src, dst = graph.segments[e.blend.source], graph.segments[e.blend.target]
        return {"clip": f"{graph.clip_names[src.clip]}->{graph.clip_names[dst.clip]} (fresh)",
                "frame_start": int(src.src_stop), "frame_end": int(dst.src_start),
                "kind": "tiny", "transition": True}
    seg = graph.segments[e.segment]
    return {"clip": seg.label if seg.transition else graph.clip_names[seg.clip],
            "frame_start": int(seg.src_start), "frame_end": int(seg.src_stop),
            "kind": seg.kind, "transition": bool(seg.transition)}


def plan_json(plan: Choreography, graph) -> dict:
    """:meth:`Choreography.to_json` with each segment's clip, frames and kind filled in."""
    out = plan.to_json()
    order = ["set", "t_start", "t_end", "beat_start", "beat_end", "clip", "frame_start",
             "frame_end", "kind", "transition", "sigma"]
    segs = []
    for d0, e in zip(out["segments"], plan.entries, strict=True):
        lab = entry_labels(graph, e)
        d = {k: (lab[k] if k in lab else d0[k]) for k in order}
        d.update({k: v for k, v in d0.items() if k not in order})
        segs.append(d)
    out["segments"] = segs
    return out


# --------------------------------------------------------------------------- identity


def graph_identity(graph) -> dict:
    """``{"key": graph_key, "format": FORMAT_VERSION}`` of a graph."""
    return {"key": graph_key(graph.library, graph.build_params), "format": FORMAT_VERSION}


def check_graph(plan: Choreography, graph) -> None:
    """Refuse a plan made with another graph (a one-line InputError)."""
    have = graph_identity(graph)
    want = plan.graph
    if want.get("format") != have["format"] or want.get("key") != have["key"]:
        raise InputError(
            f"the plan was made with another motion graph (key {want.get('key')}, format "
            f"{want.get('format')}); this library's graph is {have['key']} (format "
            f"{have['format']}): use the library the plan was made with")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_song(plan: Choreography, path: str | Path | None = None) -> Path:
    """The plan's song file, refusing one whose content changed (one-line InputError)."""
    p = Path(path if path is not None else plan.song["path"])
    if not p.is_file():
        raise InputError("the plan's song is missing", path=p)
    if _sha256(p) != plan.song.get("sha256"):
        raise InputError("the song changed since the plan was made (sha256 differs); "
                         "make a new dance", path=p)
    return p


# --------------------------------------------------------------------------- building


def entry_frames(graph, e: Entry) -> int:
    """Frames (at graph fps) an entry plays."""
    return int(e.blend.k) if e.blend is not None else int(graph.segments[e.segment].n_frames)


def _entry_motion(graph, e: Entry) -> Motion:
    """The entry's frames in its own coordinates (a fresh blend rebuilt)."""
    if e.blend is None:
        return _segment_motion(graph, e.segment)
    b = e.blend
    rp, rot = _blend(graph.root_positions, graph.rotations, np.array([b.a0]), np.array([b.b0]),
                     np.array([b.theta]), np.array([b.x0]), np.array([b.z0]), int(b.k))
    return Motion(graph.skeleton, graph.fps, rp[0], rot[0], name="fresh blend")


def start_transform(graph, first: int) -> tuple[float, float, float]:
    """The transform :func:`~dancegraph.synth.warp.assemble_source` starts a path with:
    its first segment's first frame at the floor origin, facing +Z."""
    m = _segment_motion(graph, first)
    yaw0 = float(root_yaw(m[0:1])[0])
    theta0 = -yaw0
    c, s = math.cos(theta0), math.sin(theta0)
    x, z = m.root_positions[0, 0], m.root_positions[0, 2]
    return (theta0, -(c * x + s * z), -(-s * x + c * z))


def path_places(graph, path: list[int]) -> list[tuple[float, float, float]]:
    """Per segment of ``path`` the floor transform ``assemble_source`` gives it."""
    start = start_transform(graph, path[0])
    return [compose(start, w) for w in place(graph, path)]


def plan_from_dance(dance, graph, *, beats, sets: list[BeatSet], seed: int, params: SearchParams,
                    fps: float, duration: float, song: dict, beats_source: str = "",
                    tempo_edits: tuple[str, ...] = (), music: str = "",
                    times: np.ndarray | None = None) -> Choreography:
    """The plan of a dance :func:`~dancegraph.synth.search.choreograph` made.

    Parameters
    ----------
    dance : Dance
        Its ``path`` and ``report["segments"]`` (each segment's set and beats).
    graph : MotionGraph
    beats : Beats
        The beats danced to (``times`` inside the song, ``downbeats``, ``bpm``).
    sets : list of BeatSet
        The beat sets the dance filled.
    seed : int
    params : SearchParams
    fps, duration : float
    song : dict
        ``path``, ``sha256``, ``duration``.
    beats_source, tempo_edits, music
        As recorded in the plan.
    times : ndarray, optional
        The beat times danced to, unrounded (default: the report's, rounded to 1 µs;
        give them to play the plan exactly as the dance).

    Returns
    -------
    Choreography
        With the anchors of its one chunk left to the realisation, which computes them
        exactly as :func:`~dancegraph.synth.warp.realise` does.
    """
    rows = dance.report["segments"]
    path = [int(i) for i in dance.path]
    if len(rows) != len(path):
        raise InputError("the dance's report and path disagree")
    places = path_places(graph, path)
    entries = []
    origin = 0
    for seg, row, pl in zip(path, rows, places, strict=True):
        entries.append(Entry(segment=seg, set=int(row["set"]), beat_start=int(row["beat_start"]),
                             beat_end=int(row["beat_end"]), place=tuple(pl), origin=origin,
                             t_start=float(row["t_start"]), t_end=float(row["t_end"]),
                             sigma=float(row["sigma"])))
        origin += int(graph.segments[seg].n_frames)
    if times is None:
        times = np.asarray(dance.report["beats"], dtype=np.float64)
    return Choreography(
        song=dict(song), beats=tuple(float(t) for t in times), beats_source=beats_source,
        downbeats=tuple(float(t) for t in getattr(beats, "downbeats", ()) if 0 <= t <= duration),
        bpm=float(beats.bpm), tempo_edits=tuple(tempo_edits), graph=graph_identity(graph),
        params=params.as_dict(), seed=int(seed), fps=float(fps),
        sets=tuple((s.start, s.stop, float(s.intensity)) for s in sets), entries=tuple(entries),
        music=music)


# --------------------------------------------------------------------------- chunks


def chunks(plan: Choreography, graph) -> list[list[int]]:
    """Entry indices grouped into chunks (one source-frame numbering each)."""
    out: list[list[int]] = []
    end = None
    for i, e in enumerate(plan.entries):
        if end is None or e.origin != end:
            out.append([])
        out[-1].append(i)
        end = e.origin + entry_frames(graph, e)
    return out


def _spans(plan: Choreography, idx: list[int]) -> list[list[int]]:
    """Entry indices grouped by what they fill (a set, the calm start, the settle)."""
    out: list[list[int]] = []
    prev = None
    for i in idx:
        e = plan.entries[i]
        key = (e.set, e.beat_start) if e.set < 0 else e.set
        if prev is None or key != prev:
            out.append([])
        out[-1].append(i)
        prev = key
    return out


def _world(graph, plan: Choreography, idx: list[int]) -> tuple[np.ndarray, np.ndarray, Motion]:
    """The entries' frames placed in the world (root positions, rotations), as
    :func:`~dancegraph.synth.warp.assemble_source` places them, drift applied."""
    motions = [_entry_motion(graph, plan.entries[i]) for i in idx]
    n = np.array([m.n_frames for m in motions])
    tr = np.repeat(np.asarray([plan.entries[i].place for i in idx], dtype=np.float64), n, axis=0)
    q = quat.yaw_quat(tr[:, 0])
    rp = quat.qrot(q, np.concatenate([m.root_positions for m in motions]))
    rp[:, 0] += tr[:, 1]
    rp[:, 2] += tr[:, 2]
    rot = np.concatenate([m.rotations for m in motions])
    rot[:, 0] = quat.qmul(q, rot[:, 0])
    off = 0
    for i, m in zip(idx, motions, strict=True):
        d = plan.entries[i].drift
        if d is not None:
            _apply_drift(rp[off:off + m.n_frames], rot[off:off + m.n_frames], d)
        off += m.n_frames
    return rp, rot, motions[0]


def _apply_drift(rp: np.ndarray, rot: np.ndarray, drift: tuple[float, ...]) -> None:
    """Ease a floor correction in over the frames, in place.

    ``drift = (dθ, dx, dz, px, pz, a0, a1)``: frame j of n gets the fraction
    ``α = a0 + (a1 - a0) j / n`` of the rigid floor move "turn by dθ about the pivot
    (px, pz), then shift by (dx, dz)".
    """
    dth, dx, dz, px, pz, a0, a1 = drift
    n = len(rp)
    alpha = a0 + (a1 - a0) * np.arange(n) / max(n, 1)
    q = quat.yaw_quat(alpha * dth)
    rel = rp.copy()
    rel[:, 0] -= px
    rel[:, 2] -= pz
    rel[:, 1] = 0.0
    moved = quat.qrot(q, rel)
    rp[:, 0] = moved[:, 0] + px + alpha * dx
    rp[:, 2] = moved[:, 2] + pz + alpha * dz
    rot[:, 0] = quat.qmul(q, rot[:, 0])


def _compute_anchors(graph, plan: Choreography, idx: list[int], times: np.ndarray,
                     p: SearchParams, first_time: float | None) -> list[list]:
    """Anchors of consecutive entries ``idx`` (whole sets), as ``realise`` finds them.

    Returns per entry the list of its anchors ``[frame, time]`` (source frames in the
    entries' numbering, starting at ``plan.entries[idx[0]].origin``); the first entry
    also holds the start anchor.
    """
    tab = graph_tables(graph)
    bounds: list[float] = []
    fixed = [0]
    tail = plan.duration - float(times[-1])
    for span in _spans(plan, idx):
        chain = tuple((plan.entries[i].segment if plan.entries[i].blend is None else -1, -1)
                      for i in span)
        e0 = plan.entries[span[0]]
        snapped = None
        if any(d < 0 for d, _ in chain):
            nat = [entry_frames(graph, plan.entries[i]) for i in span]
            cum = np.concatenate([[0.0], np.cumsum(nat)]).astype(float)
        if e0.set < 0:
            lead = e0.beat_start == 0 and span[0] == 0
            t0, length = (0.0, float(times[0])) if lead else (float(times[-1]), tail)
            b = _uniform(tab, chain, t0, length) if all(d >= 0 for d, _ in chain) \
                else t0 + length * cum / cum[-1]
        else:
            a, s_b, z = plan.sets[e0.set]
            s = BeatSet(a, s_b, float(times[a]), float(times[s_b]), z)
            if any(d < 0 for d, _ in chain):
                b = s.t0 + s.length * cum / cum[-1]
            elif p.snap:
                b = snap_boundaries(tab, chain, times, s, p.sigma_min, p.sigma_max)
                inner = times[s.start + 1:s.stop]
                snapped = [len(inner) > 0 and bool(np.any(np.abs(inner - v) < 1e-12))
                           for v in b]
            else:
                b = _uniform(tab, chain, s.t0, s.length)
        if not bounds:
            bounds.append(float(b[0]) if first_time is None else first_time)
        for k in range(1, len(b)):
            bounds.append(float(b[k]))
            if snapped is not None and k < len(b) - 1 and snapped[k]:
                fixed.append(len(bounds) - 1)      # a boundary snapped onto a beat is fixed
        fixed.append(len(bounds) - 1)
    rp, rot, first = _world(graph, plan, idx)
    source = first.with_arrays(rp, rot, fps=float(graph.fps), name="dance")
    n = [entry_frames(graph, plan.entries[i]) for i in idx]
    offsets = np.concatenate([[0], np.cumsum(n)]).astype(np.float64)
    if p.anchor_beats:
        a_frames, a_times = beat_anchors(source, offsets, np.asarray(bounds), np.asarray(fixed),
                                         times, sigma_min=p.anchor_sigma_min,
                                         sigma_max=p.anchor_sigma_max,
                                         tolerance=p.anchor_tolerance)
    else:
        a_frames, a_times = offsets, np.asarray(bounds)
    if p.smooth_warp and len(a_times) > 2:
        # As realise: every segment boundary is a knot of the smooth map.
        a_frames, a_times = _with_knots(a_frames, a_times, offsets)
    origin = plan.entries[idx[0]].origin
    if origin:
        a_frames = a_frames + origin
        offsets = offsets + origin
    per: list[list] = [[] for _ in idx]
    k = 0
    for f, t in zip(a_frames.tolist(), a_times.tolist(), strict=True):
        while k + 1 < len(idx) and f > offsets[k + 1]:
            k += 1
        per[k].append([f, t])
    return per


def fill_anchors(plan: Choreography, graph) -> Choreography:
    """The plan with every missing anchor computed (runs of entries without anchors)."""
    if all(e.anchors is not None for e in plan.entries):
        return plan
    times = np.asarray(plan.beats, dtype=np.float64)
    p = plan.search_params
    entries = list(plan.entries)
    i = 0
    while i < len(entries):
        if entries[i].anchors is not None:
            i += 1
            continue
        j = i
        while j < len(entries) and entries[j].anchors is None:
            j += 1
        idx = list(range(i, j))
        starts_chunk = i == 0 or entries[i].origin != entries[i - 1].origin + entry_frames(
            graph, entries[i - 1])
        first_time = None if starts_chunk or i == 0 else float(entries[i - 1].anchors[-1][1])
        tmp = plan.replace(entries=tuple(entries))
        per = _compute_anchors(graph, tmp, idx, times, p, first_time)
        if not starts_chunk:
            per[0] = per[0][1:]            # the run's start anchor is the previous entry's
        for k, a in zip(idx, per, strict=True):
            entries[k] = dataclasses.replace(entries[k], anchors=tuple(tuple(x) for x in a))
        i = j
    return plan.replace(entries=tuple(entries))


# --------------------------------------------------------------------------- realising


@dataclass(frozen=True)
class _ChunkMap:
    idx: list[int]
    origin: int
    n_source: int
    xb: np.ndarray          # anchor times, extended by one neighbour anchor each side
    yf: np.ndarray          # anchor frames
    t_lo: float             # the chunk's own time span [t_lo, t_hi)
    t_hi: float
    own: tuple[int, int]    # xb[own[0]:own[1]] are the chunk's own anchors


def _chunk_maps(plan: Choreography, graph) -> list[_ChunkMap]:
    ch = chunks(plan, graph)
    own = []
    for idx in ch:
        a = [x for i in idx for x in plan.entries[i].anchors]
        own.append((np.array([x[1] for x in a]), np.array([x[0] for x in a])))
    maps = []
    for c, idx in enumerate(ch):
        xt, yf = own[c]
        xl, yl, xr, yr = [], [], [], []
        if c > 0:
            pt, pf = own[c - 1]
            if len(pt) >= 2:
                xl, yl = [pt[-2]], [yf[0] - (pf[-1] - pf[-2])]
        if c + 1 < len(ch):
            nt, nf = own[c + 1]
            if len(nt) >= 2:
                xr, yr = [nt[1]], [yf[-1] + (nf[1] - nf[0])]
        xb = np.concatenate([xl, xt, xr]).astype(np.float64)
        yb = np.concatenate([yl, yf, yr]).astype(np.float64)
        n_src = sum(entry_frames(graph, plan.entries[i]) for i in idx)
        t_lo = -math.inf if c == 0 else float(xt[0])
        t_hi = math.inf if c + 1 == len(ch) else float(own[c + 1][0][0])
        maps.append(_ChunkMap(idx, plan.entries[idx[0]].origin, n_src, xb, yb, t_lo, t_hi,
                              (len(xl), len(xl) + len(xt))))
    return maps


def _frame_map(cm: _ChunkMap, t: np.ndarray, smooth: bool) -> np.ndarray:
    """Source frames (chunk numbering) of output times ``t``, as ``time_warp`` maps them."""
    xb, yf = cm.xb, cm.yf
    if smooth and len(xb) > 2:
        inside = (t >= xb[0]) & (t <= xb[-1])
        frames = np.interp(t, xb, yf)
        frames[inside] = PchipInterpolator(xb, yf)(t[inside])
        return frames
    return np.interp(t, xb, yf)


def _sample(rp: np.ndarray, rot: np.ndarray, frames: np.ndarray, origin: int, last: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~dancegraph.motion.kinematics.sample` of a chunk's source numbered from
    ``origin`` (``rp``/``rot`` may hold one more frame: the next chunk's first), clamped
    to source frames ``[origin, last]`` -- the same arithmetic, so the same bytes."""
    t = np.clip(np.asarray(frames, dtype=np.float64), origin, last)
    i0 = np.floor(t).astype(np.int64)
    i1 = np.minimum(i0 + 1, origin + len(rp) - 1)
    a = t - i0
    j0, j1 = i0 - origin, i1 - origin
    out_rp = rp[j0] * (1 - a)[:, None] + rp[j1] * a[:, None]
    out_rot = quat.qslerp(rot[j0], rot[j1], a[:, None])
    return out_rp, out_rot


@dataclass
class Realised:
    """A plan played: the motion and the arrays an incremental realisation reuses.

    Attributes
    ----------
    plan : Choreography
        The plan with its anchors and derived fields (times, σ) filled in.
    unlocked, motion : Motion
        Before and after foot locking.
    positions, grotations : ndarray
        ``forward_kinematics(unlocked, return_rotations=True)``.
    contacts : ndarray or None
        The foot contacts locked (None without locking).
    bounds : list of float
        Entry boundary times (s).
    changed : (int, int)
        Output frames recomputed (everything for a realisation from scratch).
    timings : dict
        Seconds per stage.
    """

    plan: Choreography
    unlocked: Motion
    motion: Motion
    positions: np.ndarray
    grotations: np.ndarray
    contacts: np.ndarray | None
    bounds: list[float]
    changed: tuple[int, int] = (0, 0)
    timings: dict = field(default_factory=dict)


def _bounds(plan: Choreography, graph, maps: list[_ChunkMap]) -> list[float]:
    """Entry boundary times: the anchors' piecewise-linear map at each entry start."""
    out: list[float] = []
    for cm in maps:
        xt = cm.xb[cm.own[0]:cm.own[1]]
        yf = cm.yf[cm.own[0]:cm.own[1]]
        off = [plan.entries[i].origin for i in cm.idx]
        off.append(cm.origin + cm.n_source)
        vals = np.interp(np.asarray(off, dtype=np.float64), yf, xt)
        if out:
            out.pop()
        out.extend(float(v) for v in vals)
    return out


def _with_derived(plan: Choreography, graph, bounds: list[float]) -> Choreography:
    entries = []
    for k, e in enumerate(plan.entries):
        nat = entry_frames(graph, e) / graph.fps
        t0, t1 = bounds[k], bounds[k + 1]
        entries.append(dataclasses.replace(e, t_start=t0, t_end=t1,
                                           sigma=round((t1 - t0) / nat, 6)))
    return plan.replace(entries=tuple(entries))


def _changed_range(old: Choreography, new: Choreography, graph, maps: list[_ChunkMap],
                   n_out: int, fps: float) -> tuple[int, int] | None:
    """Output frames an edit from ``old`` to ``new`` may change (None: all of them)."""
    if (old.beats != new.beats or old.fps != new.fps or old.song != new.song
            or old.params != new.params or old.sets != new.sets
            or len(new.entries) == 0):
        return None
    a = 0
    oe, ne = old.entries, new.entries
    while a < min(len(oe), len(ne)) and oe[a] == ne[a]:
        a += 1
    b = 0
    while b < min(len(oe), len(ne)) - a and _same_tail(oe[-1 - b], ne[-1 - b]):
        b += 1
    if a == len(oe) == len(ne):
        return (0, 0)
    first, last = a, len(ne) - 1 - b          # changed entries of ``new`` (may be empty)
    # Anchor times around the change: two anchors before and after, in ``new``.
    ts = [x[1] for e in ne for x in e.anchors]
    starts = np.cumsum([0] + [len(e.anchors) for e in ne])
    lo_k = max(0, int(starts[max(first, 0)]) - 3)
    hi_k = min(len(ts) - 1, int(starts[min(last + 1, len(ne))]) + 2)
    t_lo = ts[lo_k] if first > 0 else -math.inf
    t_hi = ts[hi_k] if last < len(ne) - 1 else math.inf
    i0 = 0 if t_lo == -math.inf else max(0, int(math.floor(t_lo * fps)) - 1)
    i1 = n_out if t_hi == math.inf else min(n_out, int(math.ceil(t_hi * fps)) + 2)
    return (i0, max(i0, i1))


def _same_tail(a: Entry, b: Entry) -> bool:
    return a == b


def realise_plan(plan: Choreography, graph, *, lock_feet: bool = True,
                 previous: Realised | None = None) -> Realised:
    """Play a plan: placed, warped and foot-locked motion.

    Parameters
    ----------
    plan : Choreography
    graph : MotionGraph
        The plan's graph (:func:`check_graph` refuses another).
    lock_feet : bool
    previous : Realised, optional
        The realisation of the plan this one was edited from: only the output frames
        the edit can change are computed (assembly, warp, FK, foot locking) and spliced
        into ``previous``'s arrays; the result is the same bytes as without it.

    Returns
    -------
    Realised

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_graph
    >>> from dancegraph.synth.edit import make_plan
    >>> graph = example_graph()
    >>> plan, dance = make_plan(example_beats(), graph, seed=0)
    >>> real = realise_plan(plan, graph)
    >>> real.motion.n_frames == plan.n_frames, real.motion == dance.motion
    (True, True)
    """
    import time

    t_start = time.process_time()
    timings: dict[str, float] = {}
    check_graph(plan, graph)
    plan = fill_anchors(plan, graph)
    p = plan.search_params
    fps = plan.fps
    n_out = plan.n_frames
    maps = _chunk_maps(plan, graph)
    smooth = bool(p.smooth_warp)
    rng_out: tuple[int, int] | None = None
    if previous is not None and previous.unlocked.n_frames == n_out:
        rng_out = _changed_range(previous.plan, plan, graph, maps, n_out, fps)
    if rng_out is None:
        rng_out = (0, n_out)
    i0, i1 = rng_out
    t = np.arange(i0, i1) / float(fps)
    J = len(graph.skeleton.names)
    if previous is not None and rng_out != (0, n_out):
        rp_out = previous.unlocked.root_positions.copy()
        rot_out = previous.unlocked.rotations.copy()
    else:
        rp_out = np.zeros((n_out, 3))
        rot_out = np.zeros((n_out, J, 4))
    first_motion = None
    for c, cm in enumerate(maps):
        sel = np.flatnonzero((t >= cm.t_lo) & (t < cm.t_hi))
        if not len(sel):
            continue
        frames = _frame_map(cm, t[sel], smooth)
        idx = list(cm.idx)
        # Only the entries the frames fall in (and the next frame after them).
        lo_f = math.floor(float(np.clip(frames.min(), cm.origin, None)))
        hi_f = math.floor(float(frames.max())) + 1
        ends = np.cumsum([entry_frames(graph, plan.entries[i]) for i in idx]) + cm.origin
        k0 = int(np.searchsorted(ends, lo_f, side="right"))
        k1 = int(np.searchsorted(ends, hi_f, side="left"))
        use = idx[min(k0, len(idx) - 1):min(k1, len(idx) - 1) + 1]
        extra = c + 1 < len(maps) and k1 >= len(idx) - 1
        rp, rot, fm = _world(graph, plan, use + ([maps[c + 1].idx[0]] if extra else []))
        if extra:
            nxt = entry_frames(graph, plan.entries[maps[c + 1].idx[0]])
            rp, rot = rp[:len(rp) - nxt + 1], rot[:len(rot) - nxt + 1]
        first_motion = first_motion or fm
        origin = plan.entries[use[0]].origin
        last = cm.origin + cm.n_source - 1 if c + 1 == len(maps) else cm.origin + cm.n_source
        lo_clamp = cm.origin
        frames = np.clip(frames, lo_clamp, last)
        srp, srot = _sample(rp, rot, frames, origin, last)
        rp_out[i0 + sel] = srp
        rot_out[i0 + sel] = srot
    timings["warp"] = time.process_time() - t_start
    base = graph.segment_motion(0)
    unlocked = base.with_arrays(rp_out, rot_out, fps=float(fps), name="dance")
    t1 = time.process_time()
    # FK of the changed frames only.
    if previous is not None and rng_out != (0, n_out):
        pos = previous.positions.copy()
        grot = previous.grotations.copy()
        if i1 > i0:
            sub = unlocked.with_arrays(rp_out[i0:i1], rot_out[i0:i1])
            pos[i0:i1], grot[i0:i1] = forward_kinematics(sub, return_rotations=True)
    else:
        pos, grot = forward_kinematics(unlocked, return_rotations=True)
    timings["fk"] = time.process_time() - t1
    t2 = time.process_time()
    legs = find_legs(graph.skeleton)
    contacts = None
    motion = unlocked
    if lock_feet and legs:
        contacts = foot_contacts(pos, fps, legs)
        if previous is not None and previous.contacts is not None and rng_out != (0, n_out):
            motion = _lock_range(unlocked, previous.motion, legs, contacts, previous.contacts,
                                 pos, grot, rng_out, fps)
        else:
            motion = _lock_range(unlocked, None, legs, contacts, None, pos, grot, (0, n_out), fps)
    timings["foot_lock"] = time.process_time() - t2
    bounds = _bounds(plan, graph, maps)
    plan = _with_derived(plan, graph, bounds)
    timings["total"] = time.process_time() - t_start
    return Realised(plan=plan, unlocked=unlocked, motion=motion, positions=pos, grotations=grot,
                    contacts=contacts, bounds=bounds, changed=rng_out, timings=timings)


def _lock_range(unlocked: Motion, prev_locked: Motion | None, legs, contacts: np.ndarray,
                prev_contacts: np.ndarray | None, pos: np.ndarray, grot: np.ndarray,
                changed: tuple[int, int], fps: float, blend: float = LOCK_BLEND) -> Motion:
    """:func:`~dancegraph.synth.footlock.foot_lock`, computed only where it can change.

    With ``prev_locked`` only the frames whose contact runs (old or new) reach the
    changed frames (widened by the contact detector's reach) are solved again; the
    others are copied. Same runs, same order, same per-frame IK: the same bytes as
    locking the whole motion.
    """
    f = unlocked.n_frames
    ramp = max(1, int(round(blend * fps)))
    reach = int(round(2 * FLOOR_WINDOW * fps)) + 2
    c0, c1 = changed
    if prev_locked is None:
        lo, hi = 0, f
        rot = unlocked.rotations.copy()
    else:
        lo, hi = max(0, c0 - reach), min(f, c1 + reach)
        rot = prev_locked.rotations.copy()
        rot[c0:c1] = unlocked.rotations[c0:c1]
    if hi <= lo and prev_locked is not None:
        return prev_locked.with_arrays(unlocked.root_positions.copy(), rot)
    # Frames to solve: every run touching [lo, hi) (old or new), with its easing.
    solve_lo, solve_hi = lo, hi
    for li in range(len(legs)):
        for cts in (contacts, prev_contacts):
            if cts is None:
                continue
            for s, e in contact_runs(cts[:, li, :].any(axis=1)):
                if e + ramp > lo and s - ramp < hi:
                    solve_lo, solve_hi = min(solve_lo, s - ramp), max(solve_hi, e + ramp)
    solve_lo, solve_hi = max(0, solve_lo), min(f, solve_hi)
    # Unlocked rotations over the solved frames, then the IK as foot_lock does it.
    rot[solve_lo:solve_hi] = unlocked.rotations[solve_lo:solve_hi]
    out = unlocked.with_arrays(rotations=rot)
    frames_all = np.arange(f)
    for li, leg in enumerate(legs):
        foot = contacts[:, li, :].any(axis=1)
        runs = [r for r in contact_runs(foot) if r[1] + ramp > solve_lo and r[0] - ramp < solve_hi]
        if not runs:
            continue
        ankle = pos[:, leg.ankle]
        toe = pos[:, leg.toe] if leg.toe >= 0 else ankle
        delta = np.zeros((f, 2))
        weight = np.zeros(f)
        for s, e in runs:
            toe_down = int(contacts[s:e, li, 1].sum()) if leg.toe >= 0 else -1
            point = toe if toe_down > int(contacts[s:e, li, 0].sum()) else ankle
            lock = point[s:e][:, [0, 2]].mean(axis=0)
            a, b = max(0, s - ramp), min(f, e + ramp)
            idx = frames_all[a:b]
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
        frames = frames[(frames >= solve_lo) & (frames < solve_hi)]
        target = ankle[frames].copy()
        target[:, [0, 2]] += delta[frames]
        out = two_bone_ik(out, leg, target, frames, pos, grot)
    return out


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


# --------------------------------------------------------------------------- report


def plan_report(real: Realised, graph, *, baseline: bool = True) -> dict:
    """``report.json``'s content for a realised plan (as ``dance`` writes it)."""
    plan = real.plan
    played = []
    path = []
    for e in plan.entries:
        seg = e.segment if e.blend is None else e.blend.source
        path.append(seg)
        played.append(PlayedSegment(seg, e.set, e.beat_start, e.beat_end, e.t_start, e.t_end))
    realisation = Realisation(path=path, segments=played, bounds=real.bounds,
                              motion=real.unlocked)
    times = np.asarray(plan.beats, dtype=np.float64)
    p = plan.search_params
    legs = find_legs(graph.skeleton)

    class _B:
        bpm = plan.bpm
    sets = plan.beat_sets()
    report = dance_report(graph, realisation, real.motion, legs, real.contacts, real.positions,
                          sets, beats=_B, times=times,
                          downbeats=np.asarray(plan.downbeats, dtype=np.float64),
                          duration=plan.duration, music=plan.music,
                          sigma_window=(p.sigma_min, p.sigma_max))
    for row, e in zip(report["segments"], plan.entries, strict=True):
        if e.blend is not None:
            row.update(entry_labels(graph, e))
            row["sigma"] = round((e.t_end - e.t_start) / (e.blend.k / graph.fps), 6)
    if baseline:
        bseed = int(np.random.default_rng(plan.seed).integers(2 ** 63 - 1))
        report["metrics"]["baseline_random_walk"] = baseline_walk(
            graph, plan.n_frames, plan.fps, times, sets, legs, real.contacts is not None,
            np.random.default_rng(bseed))
    return report


# --------------------------------------------------------------------------- plan.json


def save_plan(plan: Choreography, graph, path: str | Path, *, force: bool = False) -> Path:
    """Write ``plan.json`` atomically (OutputExistsError without ``force``)."""
    text = json.dumps(plan_json(plan, graph), indent=1, allow_nan=False) + "\n"
    atomic_write_text(path, text, force=force)
    return Path(path)


def _need(d: Any, key: str, kind, where: str):
    if not isinstance(d, dict) or key not in d:
        raise InputError(f"{where}: missing field {key!r}")
    v = d[key]
    if kind is float:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    elif kind is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
    else:
        ok = isinstance(v, kind)
    if not ok:
        raise InputError(f"{where}: field {key!r} has the wrong type ({type(v).__name__})")
    return v


def plan_from_json(data: Any, *, where: str = "plan.json") -> Choreography:
    """Validate and read ``plan.json``'s content (one-line InputError naming the field)."""
    if not isinstance(data, dict):
        raise InputError(f"{where}: not a JSON object")
    if data.get("format") != PLAN_FORMAT:
        raise InputError(f"{where}: field 'format' is {data.get('format')!r}, "
                         f"not {PLAN_FORMAT!r}")
    if data.get("version") != PLAN_VERSION:
        raise InputError(f"{where}: field 'version' is {data.get('version')!r}; this "
                         f"dancegraph reads version {PLAN_VERSION}")
    song = _need(data, "song", dict, where)
    for k, kind in (("path", str), ("sha256", str), ("duration", float)):
        _need(song, k, kind, f"{where}: song")
    beats = _need(data, "beats", dict, where)
    times = _need(beats, "times", list, f"{where}: beats")
    if len(times) < 2 or not all(isinstance(t, (int, float)) for t in times) or \
            any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise InputError(f"{where}: field 'beats.times' must be at least two increasing times")
    graph = _need(data, "graph", dict, where)
    _need(graph, "key", str, f"{where}: graph")
    _need(graph, "format", int, f"{where}: graph")
    search = _need(data, "search", dict, where)
    params = _need(search, "params", dict, f"{where}: search")
    try:
        p = SearchParams.from_kwargs(params)
    except InputError as exc:
        raise InputError(f"{where}: field 'search.params': {exc}") from None
    seed = _need(search, "seed", int, f"{where}: search")
    fps = _need(data, "fps", float, where)
    if fps <= 0:
        raise InputError(f"{where}: field 'fps' must be positive")
    sets_raw = _need(data, "sets", list, where)
    sets = []
    prev = 0
    for i, s in enumerate(sets_raw):
        if (not isinstance(s, list) or len(s) != 3 or not all(isinstance(v, int) for v in s[:2])
                or s[0] != prev or not s[0] < s[1] <= len(times) - 1):
            raise InputError(f"{where}: field 'sets[{i}]' must be [start, stop, intensity] "
                             f"continuing the previous set (start {prev})")
        sets.append((int(s[0]), int(s[1]), float(s[2])))
        prev = s[1]
    if sets and prev != len(times) - 1:
        raise InputError(f"{where}: field 'sets' must cover every beat interval "
                         f"(they end at beat {prev} of {len(times) - 1})")
    segs = _need(data, "segments", list, where)
    if not segs:
        raise InputError(f"{where}: field 'segments' is empty")
    entries = []
    for i, d in enumerate(segs):
        w = f"{where}: segments[{i}]"
        seg = _need(d, "segment", int, w)
        st = _need(d, "set", int, w)
        if not -1 <= st < len(sets):
            raise InputError(f"{w}: field 'set' is {st}, not a beat set (-1..{len(sets) - 1})")
        pl = _need(d, "place", list, w)
        if len(pl) != 3 or not all(isinstance(v, (int, float)) for v in pl):
            raise InputError(f"{w}: field 'place' must be [theta, x, z]")
        anchors = d.get("anchors")
        if anchors is not None:
            if not isinstance(anchors, list) or not all(
                    isinstance(a, list) and len(a) == 2 and all(
                        isinstance(v, (int, float)) for v in a) for a in anchors):
                raise InputError(f"{w}: field 'anchors' must be a list of [frame, time]")
            anchors = tuple((float(a[0]), float(a[1])) for a in anchors)
        blend = d.get("blend")
        if seg < 0:
            if not isinstance(blend, dict):
                raise InputError(f"{w}: field 'blend' is needed for a fresh blend (segment -1)")
            try:
                blend = Blend(**{k: (int(blend[k]) if k in ("source", "target", "k", "a0", "b0")
                                     else float(blend[k]))
                                 for k in ("source", "target", "theta", "x0", "z0", "k",
                                           "a0", "b0")})
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{w}: field 'blend' must hold source, target, theta, x0, z0, "
                                 "k, a0, b0") from None
        else:
            blend = None
        drift = d.get("drift")
        if drift is not None:
            if not isinstance(drift, list) or len(drift) != 7:
                raise InputError(f"{w}: field 'drift' must be 7 numbers")
            drift = tuple(float(v) for v in drift)
        style = d.get("style")
        if style is not None and not isinstance(style, str):
            raise InputError(f"{w}: field 'style' must be a string or null")
        pinned = d.get("pinned", False)
        if not isinstance(pinned, bool):
            raise InputError(f"{w}: field 'pinned' must be true or false")
        entries.append(Entry(
            segment=seg, set=st, beat_start=_need(d, "beat_start", int, w),
            beat_end=_need(d, "beat_end", int, w), place=tuple(float(v) for v in pl),
            origin=_need(d, "origin", int, w), anchors=anchors, pinned=pinned, style=style,
            drift=drift, blend=blend, t_start=float(_need(d, "t_start", float, w)),
            t_end=float(_need(d, "t_end", float, w)), sigma=float(_need(d, "sigma", float, w))))
    for i, e in enumerate(entries):
        if e.set >= 0 and (e.beat_start, e.beat_end) != sets[e.set][:2]:
            raise InputError(f"{where}: segments[{i}]: field 'beat_start'/'beat_end' "
                             f"({e.beat_start}-{e.beat_end}) disagree with set {e.set}")
    return Choreography(
        song={"path": song["path"], "sha256": song["sha256"],
              "duration": float(song["duration"])},
        beats=tuple(float(t) for t in times), beats_source=str(beats.get("source", "")),
        downbeats=tuple(float(t) for t in beats.get("downbeats", [])),
        bpm=float(beats.get("bpm", 0.0)), tempo_edits=tuple(data.get("tempo_edits", [])),
        graph={"key": graph["key"], "format": graph["format"]}, params=p.as_dict(),
        seed=int(seed), fps=float(fps), sets=tuple(sets), entries=tuple(entries),
        music=str(data.get("music", "")), notes=tuple(data.get("notes", [])))


def load_plan(path: str | Path, graph=None) -> Choreography:
    """Read and validate ``plan.json``.

    With ``graph`` the plan is checked against it (another graph is refused), each
    segment id must exist, and the derived fields (times, σ) are recomputed from the
    anchors: a mismatch is a warning (the recomputed values are used).

    Raises
    ------
    InputError
        A missing file, bad JSON, or a bad field (the message names it).
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text("utf-8"))
    except FileNotFoundError:
        raise InputError("no such file", path=p) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a plan (bad JSON: {exc})", path=p) from None
    plan = plan_from_json(data, where=str(p))
    if graph is not None:
        check_graph(plan, graph)
        for i, e in enumerate(plan.entries):
            if e.blend is None and not 0 <= e.segment < len(graph.segments):
                raise InputError(f"{p}: segments[{i}]: field 'segment' is {e.segment}, not a "
                                 f"segment of the graph (0..{len(graph.segments) - 1})")
        if all(e.anchors is not None for e in plan.entries):
            bounds = _bounds(plan, graph, _chunk_maps(plan, graph))
            fresh = _with_derived(plan, graph, bounds)
            bad = [i for i, (a, b) in enumerate(zip(plan.entries, fresh.entries, strict=True))
                   if abs(a.t_start - b.t_start) > 2e-6 or abs(a.sigma - b.sigma) > 2e-6]
            if bad:
                warnings.warn(f"{p}: the times or sigma of segments {bad[:5]} do not match "
                              "what the plan plays; using the recomputed values", stacklevel=2)
            plan = fresh
    return plan


def _digest(plan: Choreography) -> str:
    """A short hash of the plan's JSON (for logs and tests)."""
    return hashlib.sha256(json.dumps(plan.to_json(), sort_keys=True).encode()).hexdigest()[:16]
