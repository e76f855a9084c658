"""Playing a plan: :func:`realise_plan` (placed, warped, foot-locked motion) and its report.

Entries whose ``origin`` continues the previous entry's (``origin + n_frames``) form one
*chunk*, numbered in one source-frame coordinate. Each chunk is played by a monotone
cubic (PCHIP) or linear time map through its anchors, extended by one anchor of each
neighbouring chunk (so its slopes are those of one map over the whole dance), and only
its own time span is taken from it. A plan with one chunk is played exactly as
:func:`dancegraph.synth.warp.realise` plays the path. Every step is per frame or per
anchor interval, so an output frame depends only on the entries and anchors around it;
``realise_plan(previous=...)`` recomputes only the frames an edit changed (assembly,
warp, FK and foot locking) and gives the same bytes as from scratch.

* :func:`realise_plan` -> :class:`Realised`; :func:`plan_report`: ``report.json``.
* :func:`chunk_maps`, :func:`entry_bounds`, :func:`with_derived`: the time maps, the
  entries' times and their derived fields.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from ..motion import quat
from ..motion.contacts import contact_reach, find_legs, foot_windows
from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion
from .anchors import fill_anchors, world_frames
from .footlock import FLOOR_WINDOW, foot_lock_range, lock_reach
from .joinskate import JOIN_RULE, join_note, join_skating
from .plandata import Choreography, Entry, check_graph, chunks, entry_frames, entry_labels
from .report import baseline_walk, dance_report
from .warp import PlayedSegment, Realisation, warp_frames

__all__ = ["FLOOR_WINDOW", "LOCK_BLEND", "Realised", "realise_plan", "warp_plan", "plan_report",
           "chunk_maps", "entry_bounds", "with_derived", "entry_slope", "map_slopes",
           "pchip_slopes", "locality_margin", "locality_statement"]


#: Foot locking's easing (s) beside each contact run. Its window, ``FLOOR_WINDOW``
#: (:data:`dancegraph.synth.footlock.FLOOR_WINDOW`, 1 s each side: the contact
#: detector's local floor and the run a locked frame's target averages over), is
#: re-exported here.
LOCK_BLEND = 0.2


@dataclass(frozen=True)
class ChunkMap:
    idx: list[int]
    origin: int
    n_source: int
    xb: np.ndarray          # anchor times, extended by one neighbour anchor each side
    yf: np.ndarray          # anchor frames
    t_lo: float             # the chunk's own time span [t_lo, t_hi)
    t_hi: float
    own: tuple[int, int]    # xb[own[0]:own[1]] are the chunk's own anchors
    fixed: tuple[tuple[int, float], ...] = ()   # (index into xb, slope) held by entries


def _fixed_slopes(plan: Choreography, graph, idx: list[int], yf: np.ndarray, first: int,
                  next_start: float | None) -> tuple[tuple[int, float], ...]:
    """The slopes the chunk's entries hold (:attr:`Entry.start_slope`/``end_slope``), as
    ``(index into the extended anchors, slope)``; ``next_start``: the next chunk's held
    start slope, which is also this chunk's at its last anchor (the same time)."""
    out: dict[int, float] = {}
    for i in idx:
        e = plan.entries[i]
        for frame, v in ((e.origin, e.start_slope),
                         (e.origin + entry_frames(graph, e), e.end_slope)):
            if v is None:
                continue
            k = np.flatnonzero(yf == float(frame))
            if len(k):
                out[first + int(k[0])] = float(v)
    if next_start is not None and len(yf):
        out[first + len(yf) - 1] = float(next_start)
    return tuple(sorted(out.items()))


def pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The slopes at the knots of scipy's ``PchipInterpolator(x, y)`` (Fritsch--Carlson:
    a weighted harmonic mean inside, a shape-preserving three-point estimate at the ends),
    computed with the same arithmetic, so a :class:`~scipy.interpolate.CubicHermiteSpline`
    through them is the same bytes. Needs at least three knots."""
    h = x[1:] - x[:-1]
    m = (y[1:] - y[:-1]) / h
    d = np.zeros_like(y)
    sm = np.sign(m)
    cond = (sm[1:] != sm[:-1]) | (m[1:] == 0) | (m[:-1] == 0)
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        whmean = (w1 / m[:-1] + w2 / m[1:]) / (w1 + w2)
    d[1:-1][cond] = 0.0
    d[1:-1][~cond] = 1.0 / whmean[~cond]

    def edge(h0, h1, m0, m1):
        e = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
        if np.sign(e) != np.sign(m0):
            return 0.0
        if np.sign(m0) != np.sign(m1) and abs(e) > 3.0 * abs(m0):
            return 3.0 * m0
        return e
    d[0] = edge(h[0], h[1], m[0], m[1])
    d[-1] = edge(h[-1], h[-2], m[-1], m[-2])
    return d


def map_slopes(cm: ChunkMap) -> np.ndarray:
    """Slopes (source frames per second) of a chunk's smooth map at its anchors ``cm.xb``:
    PCHIP's, but those the entries hold. A held slope steeper than three times the secant
    of a new neighbouring interval is capped there (a monotone map: frames never run back)."""
    d = pchip_slopes(cm.xb, cm.yf)
    m = np.diff(cm.yf) / np.diff(cm.xb)
    for k, v in cm.fixed:
        cap = min([3.0 * m[j] for j in (k - 1, k) if 0 <= j < len(m)] or [v])
        d[k] = min(v, cap)
    return d


def chunk_maps(plan: Choreography, graph) -> list[ChunkMap]:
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
        nxt = plan.entries[ch[c + 1][0]] if c + 1 < len(ch) else None
        fixed = _fixed_slopes(plan, graph, idx, yf, len(xl),
                              None if nxt is None else nxt.start_slope)
        maps.append(ChunkMap(idx, plan.entries[idx[0]].origin, n_src, xb, yb, t_lo, t_hi,
                              (len(xl), len(xl) + len(xt)), fixed))
    return maps


def _frame_map(cm: ChunkMap, t: np.ndarray, smooth: bool) -> np.ndarray:
    """Source frames (chunk numbering) of output times ``t``, as ``time_warp`` maps them
    (with the slopes the entries hold, :func:`map_slopes`)."""
    if not (smooth and cm.fixed and len(cm.xb) > 2):
        return warp_frames(t, cm.xb, cm.yf, smooth=smooth)
    t = np.asarray(t, dtype=np.float64)
    frames = np.interp(t, cm.xb, cm.yf)
    inside = (t >= cm.xb[0]) & (t <= cm.xb[-1])
    frames[inside] = CubicHermiteSpline(cm.xb, cm.yf, map_slopes(cm))(t[inside])
    return frames


def entry_slope(plan: Choreography, graph, i: int, *, end: bool) -> float | None:
    """The played smooth map's slope (source frames per second) at the first (``end``:
    last) frame of entry ``i``; None when the map there is linear or the entry has no
    anchors (it is warped again when the plan is realised)."""
    if not plan.search_params.smooth_warp or plan.entries[i].anchors is None:
        return None
    plan = fill_anchors(plan, graph)        # entries spliced in by an earlier run
    e = plan.entries[i]
    frame = float(e.origin + (entry_frames(graph, e) if end else 0))
    for cm in chunk_maps(plan, graph):
        if i not in cm.idx:
            continue
        if len(cm.xb) <= 2:
            return None
        k = np.flatnonzero(cm.yf[cm.own[0]:cm.own[1]] == frame)
        return float(map_slopes(cm)[cm.own[0] + int(k[0])]) if len(k) else None
    return None


def _sample(rp: np.ndarray, rot: np.ndarray, frames: np.ndarray, origin: int, last: int,
            tr: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`~dancegraph.motion.kinematics.sample` of a chunk's source numbered from
    ``origin`` (``rp``/``rot``/``tr`` may hold one more frame: the next chunk's first),
    clamped to source frames ``[origin, last]`` -- the same arithmetic, so the same
    bytes. ``tr``: the translation tracks ``[F, K, 3]``, or None."""
    t = np.clip(np.asarray(frames, dtype=np.float64), origin, last)
    i0 = np.floor(t).astype(np.int64)
    i1 = np.minimum(i0 + 1, origin + len(rp) - 1)
    a = t - i0
    j0, j1 = i0 - origin, i1 - origin
    out_rp = rp[j0] * (1 - a)[:, None] + rp[j1] * a[:, None]
    out_rot = quat.qslerp(rot[j0], rot[j1], a[:, None])
    out_tr = None if tr is None else tr[j0] * (1 - a)[:, None, None] + tr[j1] * a[:, None, None]
    return out_rp, out_rot, out_tr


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


def entry_bounds(plan: Choreography, graph, maps: list[ChunkMap]) -> list[float]:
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


def with_derived(plan: Choreography, graph, bounds: list[float]) -> Choreography:
    entries = []
    for k, e in enumerate(plan.entries):
        nat = entry_frames(graph, e) / graph.fps
        t0, t1 = bounds[k], bounds[k + 1]
        entries.append(dataclasses.replace(e, t_start=t0, t_end=t1,
                                           sigma=round((t1 - t0) / nat, 6)))
    return plan.replace(entries=tuple(entries))


def changed_range(old: Choreography, new: Choreography, graph, maps: list[ChunkMap],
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
    >>> import numpy as np
    >>> real.motion.n_frames == plan.n_frames
    True
    >>> np.array_equal(real.motion.rotations, dance.motion.rotations)
    True
    """

    t_start = time.process_time()
    timings: dict[str, float] = {}
    check_graph(plan, graph)
    plan = fill_anchors(plan, graph)
    fps, n_out = plan.fps, plan.n_frames
    maps = chunk_maps(plan, graph)
    rng_out: tuple[int, int] | None = None
    if previous is not None and previous.unlocked.n_frames == n_out:
        rng_out = changed_range(previous.plan, plan, graph, maps, n_out, fps)
    if rng_out is None or rng_out == (0, n_out):
        rng_out, previous = (0, n_out), None
    unlocked = warp_plan(plan, graph, maps, rng_out, previous)
    timings["warp"] = time.process_time() - t_start
    t1 = time.process_time()
    pos, grot = _fk_changed(unlocked, rng_out, previous)
    timings["fk"] = time.process_time() - t1
    t2 = time.process_time()
    legs = find_legs(graph.skeleton)
    contacts = None
    motion = unlocked
    if lock_feet and legs:
        windows = foot_windows(pos, fps, legs, floor_window=FLOOR_WINDOW)
        contacts = windows.contacts()
        reach = contact_reach(fps, floor_window=FLOOR_WINDOW)   # the contacts' (frames)
        old = previous if previous is not None and previous.contacts is not None else None
        motion = foot_lock_range(unlocked, None if old is None else old.motion, legs, contacts,
                                 None if old is None else old.contacts, pos, grot,
                                 rng_out if old is not None else (0, n_out), reach=reach,
                                 blend=LOCK_BLEND, windows=windows)
    timings["foot_lock"] = time.process_time() - t2
    bounds = entry_bounds(plan, graph, maps)
    plan = with_derived(plan, graph, bounds)
    timings["total"] = time.process_time() - t_start
    return Realised(plan=plan, unlocked=unlocked, motion=motion, positions=pos, grotations=grot,
                    contacts=contacts, bounds=bounds, changed=rng_out, timings=timings)


def warp_plan(plan: Choreography, graph, maps: list[ChunkMap], changed: tuple[int, int],
              previous: Realised | None = None) -> Motion:
    """The unlocked motion of a plan: output frames ``changed`` placed and warped, the
    others copied from ``previous`` (all frames without it).

    Each chunk's frames come from its own time map; only the entries those frames fall
    in (and the next frame after them) are placed (:func:`world_frames`) and sampled.
    """
    i0, i1 = changed
    n_out = plan.n_frames
    smooth = bool(plan.search_params.smooth_warp)
    t = np.arange(i0, i1) / float(plan.fps)
    tracked = tuple(getattr(graph, "translation_joints", ()))
    tr_out = None
    if previous is not None:
        rp_out = previous.unlocked.root_positions.copy()
        rot_out = previous.unlocked.rotations.copy()
        if tracked:
            tr_out = previous.unlocked.translations.copy()  # type: ignore[union-attr]
    else:
        rp_out = np.zeros((n_out, 3))
        rot_out = np.zeros((n_out, len(graph.skeleton.names), 4))
        if tracked:
            tr_out = np.zeros((n_out, len(tracked), 3))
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
        rp, rot, placed = world_frames(graph, plan,
                                       use + ([maps[c + 1].idx[0]] if extra else []))
        tr = placed.translations
        if extra:
            nxt = entry_frames(graph, plan.entries[maps[c + 1].idx[0]])
            rp, rot = rp[:len(rp) - nxt + 1], rot[:len(rot) - nxt + 1]
            tr = None if tr is None else tr[:len(tr) - nxt + 1]
        last = cm.origin + cm.n_source - 1 if c + 1 == len(maps) else cm.origin + cm.n_source
        frames = np.clip(frames, cm.origin, last)
        rp_out[i0 + sel], rot_out[i0 + sel], tr_s = _sample(
            rp, rot, frames, plan.entries[use[0]].origin, last, tr)
        if tr_out is not None:
            tr_out[i0 + sel] = tr_s
    base = graph.segment_motion(0)
    return base.with_arrays(rp_out, rot_out, fps=float(plan.fps), name="dance",
                            translations=tr_out)


def _fk_changed(unlocked: Motion, changed: tuple[int, int], previous: Realised | None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of the changed frames, the others copied from ``previous``."""
    if previous is None:
        return forward_kinematics(unlocked, return_rotations=True)
    i0, i1 = changed
    pos, grot = previous.positions.copy(), previous.grotations.copy()
    if i1 > i0:
        sub = unlocked[i0:i1]
        pos[i0:i1], grot[i0:i1] = forward_kinematics(sub, return_rotations=True)
    return pos, grot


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
    report["locality"] = locality_statement(plan, graph, lock_feet=real.contacts is not None)
    joins = join_skating(plan, graph, real.motion, real.contacts)
    report["locality"]["joins"] = joins
    report["locality"]["join_rule"] = JOIN_RULE
    # A new list: the report's notes may be the plan's or the structure's own list.
    report["notes"] = list(report.get("notes", [])) + [join_note(j) for j in joins
                                                       if not j["within"]]
    return report


def locality_margin(plan: Choreography, graph, *, lock_feet: bool = True) -> float:
    """Seconds beyond the ends of the beat sets an edit changed after which the edited
    dance keeps every byte: every joint's local rotation and the root path.

    ``max(blend window, foot locking's reach, one beat interval) + one source frame``:
    the blend window (``graph.blend_frames``) is where a join's frames come from; foot
    locking's reach (:func:`~dancegraph.synth.footlock.lock_reach`: a frame's own ±1 s
    window, which finds its floor and bounds its lock run, plus the easing, 0.2 s, and
    the short-run filter's 2 frames: 1.267 s at 30 fps); the longest beat
    interval bounds how far the smooth time map's slopes look (the kept neighbours hold
    theirs, so in fact they look no further than the join); and the output frames next to
    a join sample the source frame across it (one source frame at the slowest play,
    ``sigma_max``, plus one output frame).
    """
    ibi = float(np.max(np.diff(np.asarray(plan.beats, dtype=np.float64))))
    blend = graph.blend_frames / float(graph.fps)
    lock = lock_reach(plan.fps, floor_window=FLOOR_WINDOW, blend=LOCK_BLEND) if lock_feet else 0.0
    sample = plan.search_params.sigma_max / float(graph.fps) + 1.0 / float(plan.fps)
    return max(blend, lock, ibi) + sample


def locality_statement(plan: Choreography, graph, *, lock_feet: bool = True) -> dict:
    """``report.json``'s ``"locality"``: what an edit of this plan keeps (see
    :func:`locality_margin`)."""
    return {
        "margin_s": round(locality_margin(plan, graph, lock_feet=lock_feet), 4),
        "rule": "beyond margin_s seconds of the ends of the beat sets an edit changes, every "
                "joint's local rotation and the root path are byte-identical",
        "formula": "max(blend window, foot-lock floor window + easing + 2 frames (the contacts' "
                   "short-run filter), one beat interval) + one source frame at sigma_max + one "
                   "output frame",
        "root": "byte-identical (the placement offset is absorbed inside the new segments)",
    }
