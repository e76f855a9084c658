"""Joining new entries to kept ones: fresh blends and the splice of a plan.

* :func:`fresh_blends` / :func:`fresh_blend`: blended joins the graph does not hold.
* :func:`join_transform`: how one entry's coordinates continue another's.
* :func:`splice`: entries replaced, the placement offset left at the next kept entry
  absorbed inside the new ones (an eased floor correction), so every kept entry keeps
  its placement byte for byte; the kept neighbours hold the time map's slope at the join
  (:attr:`~dancegraph.synth.plandata.Entry.start_slope`), so they keep their timing too.
"""

from __future__ import annotations

import dataclasses
import math
import weakref

import numpy as np

from ..errors import SearchError
from ..graph.distance import align_pairs, prepare_windows
from ..graph.stages import joint_weights
from ..graph.walk import compose
from ..motion.kinematics import forward_kinematics
from .plandata import Blend, Choreography, Entry, entry_frames, start_transform
from .player import entry_slope
from .warp import segment_motion

__all__ = ["FRESH_SLACK", "fresh_blend", "fresh_blends", "join_transform", "splice",
           "describe", "first_segment", "prev_anchor_time"]


#: A candidate's fresh blend may be this many times the graph's transition threshold
#: (the graph keeps at most ``max_out`` blends per node, so the best joins below the
#: threshold are mostly edges already).
FRESH_SLACK = 2.0


_WINDOWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _join_windows(graph, starts: list[int]) -> dict[int, np.ndarray]:
    """World joint positions ``[k, J, 3]`` of the ``k`` graph frames from each of
    ``starts`` (memoised per graph; the missing ones computed in one FK call)."""
    k = graph.blend_frames
    try:
        memo = _WINDOWS.setdefault(graph, {})
    except TypeError:          # a graph object that cannot be weakly referenced
        memo = {}
    todo = sorted({s for s in starts if s not in memo})
    if todo:
        idx = (np.asarray(todo)[:, None] + np.arange(k)[None, :]).reshape(-1)
        m = graph.frames(idx)
        pos = forward_kinematics(m).reshape(len(todo), k, -1, 3)
        for s, p in zip(todo, pos, strict=True):
            memo[s] = p
    return {s: memo[s] for s in starts}


def _blend_frames(graph, source: int, target: int) -> tuple[int, int] | None:
    """The graph frames a blend from ``source``'s end into ``target``'s start plays
    (``a0`` after the source's end node, ``b0`` before the target's start node), or None
    when either is a transition or a clip has no room for the blend window."""
    segs = graph.segments
    a, b = segs[source], segs[target]
    k = graph.blend_frames
    if a.transition or b.transition or k <= 0:
        return None
    base_a, end_a = int(graph.clip_offsets[a.clip]), int(graph.clip_offsets[a.clip + 1])
    base_b = int(graph.clip_offsets[b.clip])
    a0 = base_a + a.stop
    b0 = base_b + b.start - k
    if a0 + k > end_a or b0 < base_b:
        return None
    return a0, b0


def fresh_blends(graph, sources: list[int], target: int, *, slack: float = 1.0
                 ) -> list[tuple[Blend, float] | None]:
    """:func:`fresh_blend` from each of ``sources`` into ``target``, in one batch.

    The windows' forward kinematics are computed once per graph frame window and kept
    (per graph), so a search trying many joins into one kept segment pays one FK call.

    Returns
    -------
    list
        Per source, ``(Blend, distance)`` or None.
    """
    frames = [_blend_frames(graph, s, target) for s in sources]
    ok = [i for i, f in enumerate(frames) if f is not None]
    out: list[tuple[Blend, float] | None] = [None] * len(sources)
    if not ok:
        return out
    k = graph.blend_frames
    pos = _join_windows(graph, [frames[i][0] for i in ok] + [frames[ok[0]][1]])
    jw = joint_weights(graph.build_params.weights, graph.skeleton)
    wa = prepare_windows(np.stack([pos[frames[i][0]] for i in ok]), jw)
    wb = prepare_windows(pos[frames[ok[0]][1]][None], jw)
    d, th, x0, z0 = align_pairs(wa, wb, np.arange(len(ok)), np.zeros(len(ok), dtype=np.int64))
    x0, z0 = graph.plant_alignment(np.array([frames[i][0] for i in ok]),
                                   np.array([frames[i][1] for i in ok]), th, x0, z0)
    limit = float(graph.stats.get("distance_threshold", math.inf)) * slack
    for n, i in enumerate(ok):
        if float(d[n]) <= limit:
            a0, b0 = frames[i]
            out[i] = (Blend(int(sources[i]), int(target), float(th[n]), float(x0[n]),
                            float(z0[n]), int(k), int(a0), int(b0)), float(d[n]))
    return out


def fresh_blend(graph, source: int, target: int, *, slack: float = 1.0
                ) -> tuple[Blend, float] | None:
    """A blended join from the end of ``source`` to the start of ``target`` that the
    graph does not hold, when the library allows one.

    It is built as the graph builds its transitions (``k`` frames of the source clip
    after its end node, blended with the ``k`` frames before the target's start node,
    aligned on the floor), and accepted when its distance is within ``slack`` times the
    graph's transition threshold.

    Returns
    -------
    (Blend, float) or None
        The blend and its distance (m²); None when the clips have no room for the
        blend window, either side is a transition, or the poses are too far apart.
    """
    return fresh_blends(graph, [source], target, slack=slack)[0]


def _inverse(t: tuple[float, float, float]) -> tuple[float, float, float]:
    th, x, z = t
    c, s = math.cos(-th), math.sin(-th)
    return (-th, -(c * x + s * z), -(-s * x + c * z))


def _apply(t: tuple[float, float, float], x: float, z: float) -> tuple[float, float]:
    th, tx, tz = t
    c, s = math.cos(th), math.sin(th)
    return (c * x + s * z + tx, -s * x + c * z + tz)


def join_transform(graph, prev: Entry, seg: int) -> tuple[float, float, float] | None:
    """How ``seg``'s coordinates go into ``prev``'s (an edge, or a fresh blend's target)."""
    if prev.blend is not None:
        b = prev.blend
        return (b.theta, b.x0, b.z0) if b.target == seg else None
    try:
        return graph.edge_transform(graph.edge(prev.segment, seg))
    except KeyError:
        return None


def describe(graph, seg: int) -> str:
    s = graph.segments[seg]
    name = s.label if s.transition else graph.clip_names[s.clip]
    return f"segment {seg} ({name} frames {s.src_start}-{s.src_stop})"


def splice(plan: Choreography, graph, lo: int, hi: int, new: list[Entry]) -> Choreography:
    """Replace entries ``lo:hi`` by ``new`` (their ``segment``/``blend``/``set`` chosen).

    The new entries continue the numbering and placement of entry ``lo - 1`` (or start
    the dance); the placement offset they leave at entry ``hi`` (kept) is absorbed inside
    them as an eased floor correction, so the kept entries keep every byte of their
    placement. Their anchors are computed when the plan is realised.
    """
    entries = list(plan.entries)
    prev = entries[lo - 1] if lo > 0 else None
    nxt = entries[hi] if hi < len(entries) else None
    origin = prev.origin + entry_frames(graph, prev) if prev is not None else 0
    places = []
    for k, e in enumerate(new):
        first = e.segment if e.blend is None else e.blend.source
        if k == 0:
            if prev is None:
                t = start_transform(graph, first)
            elif e.blend is not None and prev.blend is None and e.blend.source == prev.segment:
                t = compose(prev.place, (0.0, 0.0, 0.0))   # a fresh blend out of the kept
            else:                                          # entry before
                j = join_transform(graph, prev, first)
                if j is None:
                    raise SearchError(f"cannot join {describe(graph, first_segment(prev))} to "
                                      f"{describe(graph, first)}: no edge or fresh blend")
                t = compose(prev.place, j)
        else:
            pe = dataclasses.replace(new[k - 1], place=places[-1])
            j = (0.0, 0.0, 0.0) if e.blend is not None and pe.blend is None \
                and e.blend.source == pe.segment else join_transform(graph, pe, first)
            if j is None:
                raise SearchError(f"cannot join {describe(graph, first_segment(new[k - 1]))} to "
                                  f"{describe(graph, first)}: no edge or fresh blend")
            t = compose(places[-1], j)
        places.append(t)
    drift = None
    if nxt is not None:
        last = dataclasses.replace(new[-1], place=places[-1])
        j = join_transform(graph, last, first_segment(nxt))
        if nxt.blend is not None and last.blend is None and nxt.blend.source == last.segment:
            j = (0.0, 0.0, 0.0)
        if j is None:
            raise SearchError(f"cannot join {describe(graph, first_segment(new[-1]))} to the kept "
                              f"{describe(graph, first_segment(nxt))}: no edge or fresh blend")
        natural = compose(places[-1], j)
        delta = compose(nxt.place, _inverse(natural))
        m0 = segment_motion(graph, first_segment(nxt)) if nxt.blend is None else None
        cx, cz = (float(m0.root_positions[0, 0]), float(m0.root_positions[0, 2])) \
            if m0 is not None else (0.0, 0.0)
        px, pz = _apply(natural, cx, cz)
        qx, qz = _apply(nxt.place, cx, cz)
        dth = float(np.angle(np.exp(1j * delta[0])))
        if abs(dth) > 1e-12 or abs(qx - px) > 1e-12 or abs(qz - pz) > 1e-12:
            drift = (dth, qx - px, qz - pz, px, pz)
    total = sum(entry_frames(graph, e) for e in new)
    out = []
    done = 0
    for e, t in zip(new, places, strict=True):
        n = entry_frames(graph, e)
        d = None if drift is None else drift + (done / total, (done + n) / total)
        out.append(dataclasses.replace(e, place=tuple(float(v) for v in t), origin=origin,
                                       anchors=None, drift=d, start_slope=None, end_slope=None))
        origin += n
        done += n
    # The kept neighbours hold the smooth map's slope they had at the join, so their frames
    # do not depend on the new entries' anchors (PCHIP's slope at a knot depends on both
    # neighbouring anchor intervals).
    if prev is not None and prev.end_slope is None:
        v = entry_slope(plan, graph, lo - 1, end=True)
        if v is not None:
            entries[lo - 1] = dataclasses.replace(prev, end_slope=v)
    if nxt is not None and nxt.start_slope is None:
        v = entry_slope(plan, graph, hi, end=False)
        if v is not None:
            nxt = dataclasses.replace(nxt, start_slope=v)
    if nxt is not None:
        if nxt.origin != origin and nxt.anchors is not None:
            # The kept entry now starts a chunk: it takes the start anchor it shared.
            start = prev_anchor_time(plan, hi)
            if start is not None and (not nxt.anchors or nxt.anchors[0][0] != nxt.origin):
                nxt = dataclasses.replace(nxt, anchors=((float(nxt.origin), start),)
                                          + nxt.anchors)
        elif nxt.anchors and nxt.anchors[0][0] == nxt.origin and lo > 0:
            nxt = dataclasses.replace(nxt, anchors=nxt.anchors[1:])
        entries[hi] = nxt
        if nxt.anchors is None and nxt.origin != origin:
            # No anchors to keep (a retimed plan): the kept entries of the chunk continue
            # the new entries' numbering, or their frames would overlap the new ones'.
            shift, expect, k = origin - nxt.origin, nxt.origin, hi
            while k < len(entries) and entries[k].anchors is None \
                    and entries[k].origin == expect:
                expect += entry_frames(graph, entries[k])
                entries[k] = dataclasses.replace(entries[k], origin=entries[k].origin + shift)
                k += 1
    return plan.replace(entries=tuple(entries[:lo] + out + entries[hi:]))


def prev_anchor_time(plan: Choreography, i: int) -> float | None:
    """The time of the last anchor before entry ``i`` (the start anchor it shares)."""
    for e in reversed(plan.entries[:i]):
        if e.anchors:
            return float(e.anchors[-1][1])
    return None


def first_segment(e: Entry) -> int:
    return e.segment if e.blend is None else e.blend.source
