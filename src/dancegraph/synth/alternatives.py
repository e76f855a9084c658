"""What can replace one entry of a plan between its kept neighbours (the "⋯" menu).

* :func:`list_candidates`: every graph segment that can play at entry ``i``, each with
  the joins that take it there from the kept entry before and into the kept entry after,
  its σ and a cost; ranked, capped, the total stated.
* :func:`candidate_entries`: a listed candidate as the entries that replace the span.
* :func:`fresh_joins`: fresh blends for many (source, target) pairs in one batch, under
  the graph's own transition rule.

The span an entry stands for. A regular segment's block is the segment together with the
joins that bring it in and take it out: a graph transition or a fresh blend right before
it (into it) and right after it (out of it) belong to the block, and the kept neighbours
are the entries beyond them. A transition's block is the transition alone. Pinned joins
are never absorbed (they are kept neighbours).

A candidate is a segment ``d`` (not the entry's own) with an in-join from the kept entry
before and an out-join into the kept entry after. For a regular ``d`` and a regular
neighbour each join is one of: a graph edge (``d`` follows the neighbour in its clip), a
graph transition (a pair: transition + ``d``, or ``d`` + transition), or a fresh blend whose
distance is within the graph's transition threshold and that is no same-clip time skip
(the rule the graph build applies, so the join is as good as a graph transition; the
build keeps only ``max_out`` of them per node). A transition ``d``, or a neighbour that is a
transition or a fresh blend, joins by a graph edge only. Every beat set the span touches
keeps its σ (played over natural length, the joins' frames counted) inside the search's σ
window (a calm start or settle: ``[1, lead_sigma_max]``, tiny segments only). Of the
joins that fit, the cheapest is taken; the cost is the search's:
``w_sigma · Σ (log σ / 0.1)²`` over the touched sets, ``w_transition`` per blended join,
plus each fresh blend's distance over the threshold.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..graph.distance import align_pairs, prepare_windows
from ..graph.stages import joint_weights
from .plandata import Blend, Choreography, Entry, entry_frames
from .splice import _blend_frames, _join_windows
from .tables import graph_tables

__all__ = ["MAX_LISTED", "CandidateList", "list_candidates", "candidate_entries",
           "fresh_joins"]

#: Candidates listed at most (the total is stated beside them).
MAX_LISTED = 20


class CandidateList(list):
    """The listed candidates (best first, at most the cap) and ``total``: how many fit."""

    total: int = 0


@dataclass(frozen=True)
class _Join:
    kind: str                      # "edge", "transition", "fresh blend", "start", "end"
    transition: int = -1           # the graph transition played, when kind == "transition"
    blend: Blend | None = None
    distance: float = 0.0          # a fresh blend's distance over the threshold

    def frames(self, tab) -> int:
        if self.blend is not None:
            return int(self.blend.k)
        return tab.frames[self.transition] if self.transition >= 0 else 0


_WINDOWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _windows(graph):
    """Prepared join windows of every regular segment's end and start (memoised)."""
    try:
        memo = _WINDOWS.get(graph)
    except TypeError:
        memo = None
    if memo is not None:
        return memo
    segs = graph.segments
    k = graph.blend_frames
    ends, starts = {}, {}
    for s in segs:
        if s.transition or k <= 0:
            continue
        base, end = int(graph.clip_offsets[s.clip]), int(graph.clip_offsets[s.clip + 1])
        if base + s.stop + k <= end:
            ends[s.index] = base + s.stop
        if base + s.start - k >= base:
            starts[s.index] = base + s.start - k
    frames = sorted(set(ends.values()) | set(starts.values()))
    pos = _join_windows(graph, frames) if frames else {}
    jw = joint_weights(graph.build_params.weights, graph.skeleton)
    e_ids, s_ids = sorted(ends), sorted(starts)
    we = prepare_windows(np.stack([pos[ends[i]] for i in e_ids]), jw) if e_ids else None
    ws = prepare_windows(np.stack([pos[starts[i]] for i in s_ids]), jw) if s_ids else None
    memo = ({i: n for n, i in enumerate(e_ids)}, we, {i: n for n, i in enumerate(s_ids)}, ws)
    try:
        _WINDOWS[graph] = memo
    except TypeError:
        pass
    return memo


def fresh_joins(graph, pairs: Sequence[tuple[int, int]]) -> list[tuple[Blend, float] | None]:
    """A fresh blend for each ``(source, target)`` pair, under the graph build's rule.

    Accepted when both are regular segments with room for the blend window, the pair is
    no same-clip time skip (the target's lead-in within ``min_gap`` frames of the
    source's continuation, or its natural successor) and the distance is at most the
    graph's transition threshold (``graph.stats["distance_threshold"]``).

    Returns
    -------
    list
        Per pair ``(Blend, distance over the threshold)`` or None.
    """
    out: list[tuple[Blend, float] | None] = [None] * len(pairs)
    if not pairs:
        return out
    e_of, we, s_of, ws = _windows(graph)
    thr = float(graph.stats.get("distance_threshold", math.inf))
    bp = graph.build_params
    min_gap = int(getattr(bp, "min_gap", graph.blend_frames))
    k = graph.blend_frames
    ok, frames = [], []
    for n, (a, b) in enumerate(pairs):
        if a not in e_of or b not in s_of:
            continue
        f = _blend_frames(graph, int(a), int(b))
        if f is None:
            continue
        sa, sb = graph.segments[a], graph.segments[b]
        if sa.clip == sb.clip and (abs(f[1] - f[0]) < min_gap or sb.start == sa.stop):
            continue                  # a time skip inside one clip, not a transition
        ok.append(n)
        frames.append(f)
    if not ok:
        return out
    ia = np.array([e_of[pairs[n][0]] for n in ok], dtype=np.int64)
    ib = np.array([s_of[pairs[n][1]] for n in ok], dtype=np.int64)
    d, th, x0, z0 = align_pairs(we, ws, ia, ib)
    x0, z0 = graph.plant_alignment(np.array([f[0] for f in frames]),
                                   np.array([f[1] for f in frames]), th, x0, z0)
    for m, n in enumerate(ok):
        if float(d[m]) <= thr:
            a0, b0 = frames[m]
            out[n] = (Blend(int(pairs[n][0]), int(pairs[n][1]), float(th[m]), float(x0[m]),
                            float(z0[m]), int(k), int(a0), int(b0)),
                      float(d[m]) / thr if thr > 0 else 0.0)
    return out


def _is_join(graph, e: Entry) -> bool:
    return e.blend is not None or bool(graph.segments[e.segment].transition)


def _group(e: Entry) -> tuple[int, int]:
    """A beat set, or the calm start / the settle (``set == -1``, told apart by beat)."""
    return (e.set, 0 if e.set >= 0 else e.beat_start)


def block_span(plan: Choreography, graph, k: int) -> tuple[int, int]:
    """Entries ``lo:hi`` entry ``k``'s block covers (a regular segment with the unpinned
    transition or fresh blend right before and after it)."""
    ents = plan.entries
    lo, hi = k, k + 1
    if not _is_join(graph, ents[k]):
        if lo > 0 and _is_join(graph, ents[lo - 1]) and not ents[lo - 1].pinned:
            lo -= 1
        if hi < len(ents) and _is_join(graph, ents[hi]) and not ents[hi].pinned:
            hi += 1
    return lo, hi


def _joins(graph, tab, kept: Entry | None, ds: list[int], *, into: bool
           ) -> dict[int, list[_Join]]:
    """Per segment of ``ds`` the ways to join the kept entry: from ``kept`` into it
    (``into``: ``kept`` is the entry before) or from it into ``kept`` (the entry after).
    A graph edge, a graph transition between, or a fresh blend; with no kept entry, the
    dance's start (a regular segment with a way on) or its end."""
    out: dict[int, list[_Join]] = {d: [] for d in ds}
    if kept is None:
        for d in ds:
            if not into:
                out[d].append(_Join("end"))
            elif not tab.trans[d] and tab.succ[d]:
                out[d].append(_Join("start"))
        return out
    if kept.blend is not None:
        end = kept.blend.target if into else kept.blend.source
        if end in out:
            out[end].append(_Join("edge"))
        return out
    k = kept.segment
    near = tab.succ if into else tab.pred          # from k's side towards the candidates
    for d, _e in near[k]:
        if d in out:
            out[d].append(_Join("edge"))
        if tab.trans[d] and not tab.trans[k]:
            for r, _e2 in near[d]:
                if r in out and not tab.trans[r]:
                    out[r].append(_Join("transition", transition=d))
    if not tab.trans[k]:
        reg = [d for d in ds if not tab.trans[d]]
        pairs = [(k, d) if into else (d, k) for d in reg]
        for d, pair, fb in zip(reg, pairs, fresh_joins(graph, pairs), strict=True):
            if fb is not None and pair not in tab.edge_of:
                out[d].append(_Join("fresh blend", blend=fb[0], distance=fb[1]))
    return out


def _groups(plan: Choreography, graph, lo: int, hi: int, k: int):
    """The beat sets (groups) the span touches: per group its length (s), the frames of
    its entries outside the span, and its σ window."""
    p = plan.search_params
    ents = plan.entries
    touched = list(dict.fromkeys([_group(ents[j]) for j in range(lo, hi)] + [_group(ents[k])]))
    info = {}
    for g in touched:
        members = [j for j, e in enumerate(ents) if _group(e) == g]
        if g[0] >= 0:
            a, b, _z = plan.sets[g[0]]
            length = plan.beats[b] - plan.beats[a]
            window = (p.sigma_min, p.sigma_max)
        else:
            length = ents[members[-1]].t_end - ents[members[0]].t_start
            window = (1.0, p.lead_sigma_max)
        kept = sum(entry_frames(graph, ents[j]) for j in members if not lo <= j < hi)
        info[g] = (length, kept, window, members)
    return info


def list_candidates(plan: Choreography, i: int, *, graph, limit: int | None = MAX_LISTED
                    ) -> CandidateList:
    """The candidates for entry ``i`` (see the module docstring), best first.

    Returns
    -------
    CandidateList
        Dicts ``segment``, ``clip``, ``kind``, ``sigma`` (of the entry's beat set),
        ``join`` (``"IN / OUT"``: ``edge``, ``transition``, ``fresh blend``, ``start``,
        ``end``), ``chain`` (the graph segments played, ``-1`` a fresh blend), ``cost``,
        ``blend`` (the fresh blends, :class:`Blend`) and the private ``_joins``; at most
        ``limit`` of them, ``total`` how many fit.
    """
    ents = plan.entries
    k = i
    e = ents[k]
    if e.blend is not None:
        raise InputError(f"segment {k} is a fresh blend (a join); replace its neighbours instead")
    tab = graph_tables(graph)
    p = plan.search_params
    lo, hi = block_span(plan, graph, k)
    prev = ents[lo - 1] if lo > 0 else None
    nxt = ents[hi] if hi < len(ents) else None
    info = _groups(plan, graph, lo, hi, k)
    g_e = _group(e)
    g_in = _group(ents[lo]) if lo < k else g_e
    g_out = _group(ents[hi - 1]) if hi - 1 > k else g_e
    length_e, kept_e, (s_lo, s_hi), _m = info[g_e]
    # σ can only fit when the segment's frames, with at most two joins, land in the window.
    most = 2 * max(graph.blend_frames, max((tab.frames[d] for d in range(tab.n) if tab.trans[d]),
                                           default=0))
    ds = [d for d in range(tab.n) if d != e.segment
          and length_e * graph.fps / s_hi - most <= kept_e + tab.frames[d]
          <= length_e * graph.fps / s_lo]
    if g_e[0] < 0:
        ds = [d for d in ds if not tab.big[d] and not tab.trans[d]]
    ins = _joins(graph, tab, prev, ds, into=True)
    outs = _joins(graph, tab, nxt, ds, into=False)
    thr_w = p.w_transition
    found = []
    for d in ds:
        best = None
        for a, b in itertools.product(ins[d], outs[d]):
            add = {g: 0 for g in info}
            add[g_e] += tab.frames[d]
            add[g_in] += a.frames(tab)
            add[g_out] += b.frames(tab)
            cost, sig, fits = 0.0, 1.0, True
            for g, (length, kept, (wlo, whi), _mem) in info.items():
                n = kept + add[g]
                s = length * graph.fps / n if n > 0 else math.inf
                if not wlo <= s <= whi:
                    fits = False
                    break
                cost += p.w_sigma * (math.log(s) / 0.1) ** 2
                if g == g_e:
                    sig = s
            if not fits:
                continue
            for j in (a, b):
                if j.kind in ("transition", "fresh blend"):
                    cost += thr_w + j.distance
            if tab.trans[d]:
                cost += thr_w
            if best is None or cost < best[0]:
                best = (cost, sig, a, b)
        if best is not None:
            found.append((best[0], d, best[1], best[2], best[3]))
    found.sort(key=lambda c: (c[0], c[1]))
    out = CandidateList()
    out.total = len(found)
    for cost, d, sig, a, b in found[:limit] if limit is not None else found:
        s = graph.segments[d]
        chain = ([a.transition] if a.transition >= 0 else [-1] if a.blend else []) + [d] + \
            ([b.transition] if b.transition >= 0 else [-1] if b.blend else [])
        out.append({"segment": int(d), "clip": s.label if s.transition else
                    graph.clip_names[s.clip], "kind": s.kind, "sigma": round(sig, 4),
                    "join": f"{a.kind} / {b.kind}", "chain": chain, "cost": round(cost, 4),
                    "blend": tuple(j.blend for j in (a, b) if j.blend is not None),
                    "_joins": (a, b)})
    return out


def candidate_entries(plan: Choreography, graph, k: int, cand: dict
                      ) -> tuple[int, int, list[Entry]]:
    """The entries ``lo:hi`` that splicing ``cand`` in at entry ``k`` replaces, and the
    chain that replaces them (the whole beat sets it touches, re-warped)."""
    ents = plan.entries
    e = ents[k]
    lo_r, hi_r = block_span(plan, graph, k)
    a, b = cand["_joins"]
    g_in = ents[lo_r] if lo_r < k else e
    g_out = ents[hi_r - 1] if hi_r - 1 > k else e

    def join_entry(j: _Join, like: Entry) -> list[Entry]:
        base = dataclasses.replace(like, segment=-1, blend=None, pinned=e.pinned,
                                   style=e.style, anchors=None, drift=None)
        if j.blend is not None:
            return [dataclasses.replace(base, blend=j.blend)]
        if j.transition >= 0:
            return [dataclasses.replace(base, segment=int(j.transition))]
        return []

    new = join_entry(a, g_in) + [dataclasses.replace(e, segment=int(cand["segment"]),
                                                     blend=None)] + join_entry(b, g_out)
    groups = {_group(x) for x in ents[lo_r:hi_r]} | {_group(e)}
    members = [j for j, x in enumerate(ents) if _group(x) in groups]
    lo, hi = min(members), max(members) + 1
    return lo, hi, list(ents[lo:lo_r]) + new + list(ents[hi_r:hi])
