"""Fresh blends inside the search: joins the graph does not hold, for ``--repeats vary``
(and ``mirror``'s entry into its mirrored motif, in
:class:`~dancegraph.synth.structured.StructuredFill`).

A ``vary`` repeat keeps its motif's big action and changes the tiny ones around it; on a
sparse graph (median out-degree 1) the big action often has one predecessor, its own
clip's tiny segment, and no other tiny chain joins it. The graph build keeps at most
``max_out`` blends per node; many more pairs of segments are within its transition
threshold. :class:`FreshJoins` offers them to ``vary``'s variations (and only to them: the
rest of the search never sees them) as *virtual transition segments*, numbered after the
graph's own, that play exactly what a fresh blend of the "⋯" menu plays
(:func:`~dancegraph.synth.alternatives.fresh_joins`: the graph build's rule: a regular
source and target with room for the blend window, no same-clip time skip, the distance
within the graph's transition threshold).

* :class:`FreshJoins` — per dance: the virtual segments registered so far, their tables
  (:attr:`FreshJoins.tab`, the graph's tables extended), and the joins into and out of a
  segment (:meth:`FreshJoins.into`, :meth:`FreshJoins.out_of`), computed in batches and
  kept per graph.
* :class:`FreshRules` — the variations' half that uses them (in
  :class:`~dancegraph.synth.structured.StructuredFill`): tiny chains joined into the kept
  big action, out of it or of the path's end into another tiny segment, and at a set's end
  into the next repeat's motif, each inside one style; and the check that the next set
  can still be filled after a variation.
* :func:`augmented_graph` — the graph with the virtual segments as real transitions (edges
  ``source -> blend`` with the identity transform and ``blend -> target`` with the blend's),
  so that the realisation, the report and the plan play them as the graph's own.
"""

from __future__ import annotations

import copy
import dataclasses
import weakref

import numpy as np

from ..graph.elements import Blends, Edges, Segment
from .alternatives import fresh_joins
from .beam import FillQuery
from .plandata import Blend
from .routes import tiny_chains
from .tables import _TABLES, GraphTables

__all__ = ["MAX_FRESH", "VARY_DEPTH", "FreshJoins", "FreshRules", "augmented_graph"]

#: Fresh joins offered per source (or per target) at most, the closest first.
MAX_FRESH = 6
#: Segments (transitions included) of a ``vary`` chain's tiny part, before and after
#: its big action, at most.
VARY_DEPTH = 6

_PAIRS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _pair_cache(graph) -> dict:
    try:
        return _PAIRS.setdefault(graph, {})
    except TypeError:
        return {}


class FreshJoins:
    """The fresh blends one dance's search may play, as virtual transition segments.

    Parameters
    ----------
    graph : MotionGraph
    tab : GraphTables
        Its tables.
    energy : list of float
        The plan's per-segment energies (extended in place with each virtual segment's:
        the mean of its source's and target's).

    Attributes
    ----------
    n0 : int
        The graph's segments; virtual segment ``v`` (``v >= n0``) is blend ``v - n0``.
    tab : GraphTables
        The graph's tables extended with the virtual segments (``n`` stays ``n0``, and no
        graph segment lists one among its successors: only code that asks for a fresh
        join plays one).
    blends : list of (Blend, float)
        Per virtual segment its blend and distance over the threshold.
    """

    def __init__(self, graph, tab: GraphTables, energy: list[float]) -> None:
        self.graph = graph
        self.n0 = tab.n
        t = copy.copy(tab)
        t.frames, t.big, t.trans = list(tab.frames), list(tab.big), list(tab.trans)
        t.minima, t.succ, t.pred = list(tab.minima), list(tab.succ), list(tab.pred)
        t.hops_to_big, t.edge_of = list(tab.hops_to_big), dict(tab.edge_of)
        self.tab = t
        self.base = tab
        self.energy = energy
        self.blends: list[tuple[Blend, float]] = []
        self._vid: dict[tuple[int, int], int] = {}
        self._into: dict[int, dict[int, int]] = {}
        self._out: dict[int, list[tuple[int, int]]] = {}
        self._joined: dict[int, set[int]] = {}
        self._regular = [d for d in range(tab.n) if not tab.trans[d]]

    def ends(self, v: int) -> tuple[int, int] | None:
        """``(source, target)`` of virtual segment ``v`` (None: a graph segment)."""
        if v < self.n0:
            return None
        b = self.blends[v - self.n0][0]
        return b.source, b.target

    def _joined_from(self, a: int) -> set[int]:
        """Regular segments ``a`` already joins by a graph edge or a graph transition."""
        hit = self._joined.get(a)
        if hit is None:
            tab = self.base
            hit = set()
            for d, _e in tab.succ[a]:
                if tab.trans[d]:
                    hit.update(x for x, _ in tab.succ[d])
                else:
                    hit.add(d)
            self._joined[a] = hit
        return hit

    def _lookup(self, pairs: list[tuple[int, int]]) -> list[tuple[Blend, float] | None]:
        cache = _pair_cache(self.graph)
        todo = [p for p in pairs if p not in cache]
        if todo:
            for p, r in zip(todo, fresh_joins(self.graph, todo), strict=True):
                cache[p] = r
        return [cache[p] for p in pairs]

    def _register(self, a: int, b: int, hit: tuple[Blend, float]) -> int:
        v = self._vid.get((a, b))
        if v is not None:
            return v
        v = self.n0 + len(self.blends)
        self.blends.append(hit)
        t = self.tab
        t.frames.append(int(hit[0].k))
        t.big.append(False)
        t.trans.append(True)
        t.minima.append(())
        t.succ.append([(b, -1)])
        t.pred.append([(a, -1)])
        t.hops_to_big.append(0.0 if t.big[b] else t.hops_to_big[b] + 1.0)
        t.edge_of[(v, b)] = -1
        self.energy.append(0.5 * (self.energy[a] + self.energy[b]))
        self._vid[(a, b)] = v
        return v

    def target(self, v: int) -> int:
        """The segment virtual segment ``v`` enters."""
        return self.blends[v - self.n0][0].target

    def pairs(self, pairs: list[tuple[int, int]]) -> list[int | None]:
        """Per ``(source, target)`` the virtual segment of a fresh join (None: none, or
        the pair is already joined by a graph edge or transition)."""
        tab = self.base
        ok = [(a, b) for a, b in pairs if 0 <= a < self.n0 and 0 <= b < self.n0
              and not tab.trans[a] and not tab.trans[b] and a != b
              and b not in self._joined_from(a)]
        found = dict(zip(ok, self._lookup(ok), strict=True)) if ok else {}
        out: list[int | None] = []
        for a, b in pairs:
            r = found.get((a, b))
            out.append(None if r is None else self._register(a, b, r))
        return out

    def into(self, b: int) -> dict[int, int]:
        """Per tiny source ``d`` with a fresh join into ``b`` (not already an edge or a
        graph transition), the virtual segment playing it; the :data:`MAX_FRESH` closest."""
        if not 0 <= b < self.n0:
            return {}
        hit = self._into.get(b)
        if hit is None:
            hit = {}
            if not self.base.trans[b]:
                src = [d for d in self._regular if d != b and not self.base.big[d]
                       and b not in self._joined_from(d)]
                found = self._lookup([(d, b) for d in src])
                ok = sorted((r[1], d, r) for d, r in zip(src, found, strict=True)
                            if r is not None)[:MAX_FRESH]
                hit = {d: self._register(d, b, r) for _x, d, r in ok}
            self._into[b] = hit
        return hit

    def out_of(self, a: int) -> list[tuple[int, int]]:
        """``(virtual segment, target)`` of the fresh joins out of ``a`` into tiny
        segments (not already an edge or a graph transition), the :data:`MAX_FRESH`
        closest first."""
        if not 0 <= a < self.n0:
            return []
        hit = self._out.get(a)
        if hit is None:
            hit = []
            tab = self.base
            if not tab.trans[a]:
                joined = self._joined_from(a)
                dst = [d for d in self._regular if d != a and not tab.big[d]
                       and d not in joined and tab.succ[d]]
                found = self._lookup([(a, d) for d in dst])
                ok = sorted((r[1], d, r) for d, r in zip(dst, found, strict=True)
                            if r is not None)[:MAX_FRESH]
                hit = [(self._register(a, d, r), d) for _x, d, r in ok]
            self._out[a] = hit
        return hit


class FreshRules:
    """The fresh-blend half of ``vary``'s variations in
    :class:`~dancegraph.synth.structured.StructuredFill` (which sets ``plan``, ``i``,
    ``role`` and, from :class:`~dancegraph.synth.pools.StyleRules`, ``_seg_styles``):
    chains joined by the plan's :class:`FreshJoins` (``plan.fresh``), and the check that
    the next set can still be filled after a variation."""

    plan: object
    i: int
    role: object

    def _one_style(self, a: int, b: int) -> bool:
        """Whether a fresh blend from ``a`` into ``b`` stays inside one style (always,
        without style pools): a blend never switches style."""
        if not self.plan.pools:
            return True
        seg = self._seg_styles()
        return bool(seg.get(a, frozenset()) & seg.get(b, frozenset()))

    def _fresh_heads(self, tab: GraphTables, last: int, b: int, hi: float, allowed
                     ) -> list[tuple[tuple, int]]:
        """Tiny chains from ``last`` (possibly none) joined to big action ``b`` by a fresh
        blend, ``b`` included: ``(chain, frames)``, at most ``hi`` frames."""
        fj = self.plan.fresh
        if fj is None or last < 0:
            return []
        tails = [(ch, n) for ch, n in tiny_chains(tab, last, VARY_DEPTH - 2, allowed, set(), hi)
                 if n + tab.frames[b] + fj.graph.blend_frames <= hi  # type: ignore[attr-defined]
                 and self._one_style(ch[-1][0] if ch else last, b)]
        ends = [ch[-1][0] if ch else last for ch, _n in tails]
        out = []
        for (ch, n), v in zip(tails, fj.pairs([(e, b) for e in ends]),  # type: ignore
                              strict=True):
            if v is not None:
                out.append((ch + ((v, -1), (b, -1)), n + tab.frames[v] + tab.frames[b]))
        return out

    def _into_next(self, tab: GraphTables, chains: list, goals: tuple, hi: float
                   ) -> list[tuple[tuple, int]]:
        """``chains`` (ending on a regular segment) closed by a fresh blend into one of
        ``goals`` (the next set's motif's first segment, its big action), which the next
        set then plays: ``(chain, frames)``, at most ``hi``."""
        fj = self.plan.fresh
        if fj is None or not goals:
            return []
        k = fj.graph.blend_frames  # type: ignore[attr-defined]
        todo = [(ch, n, g) for ch, n in chains if ch and n + k <= hi for g in goals
                if ch[-1][0] != g and self._one_style(ch[-1][0], g)]
        vs = fj.pairs([(ch[-1][0], g) for ch, _n, g in todo])  # type: ignore[attr-defined]
        return [(ch + ((v, -1),), n + tab.frames[v])
                for (ch, n, _g), v in zip(todo, vs, strict=True) if v is not None]

    def _fresh_tails(self, tab: GraphTables, start: int, depth: int, hi: float, allowed
                     ) -> list[tuple[tuple, int]]:
        """Tiny chains after ``start`` that open with a fresh blend into a tiny segment
        (then up to ``depth - 2`` graph edges): ``(chain, frames)``, at most ``hi``."""
        fj = self.plan.fresh
        if fj is None or start < 0 or depth < 2:
            return []
        out = []
        for v, t in fj.out_of(start):  # type: ignore[attr-defined]
            if (allowed is not None and t not in allowed) or not self._one_style(start, t):
                continue
            n0 = tab.frames[v] + tab.frames[t]
            if n0 > hi:
                continue
            head = ((v, -1), (t, -1))
            for ch, n in tiny_chains(tab, t, depth - 2, allowed, set(), hi - n0):
                out.append((head + ch, n0 + n))
        return out

    def _next_fillable(self, tab: GraphTables, q: FillQuery, end: int, allowed) -> bool:
        """Whether the next set can be filled after a chain ending on ``end`` (a chain
        of at most :data:`VARY_DEPTH` segments, one big action at most, within its σ
        window; in this set's style unless the next set opens a section). A variation
        that fails it could leave every beam path stuck. Cached on the plan."""
        j = self.i + 1
        if j >= len(self.plan.sets):
            return True
        if self.plan.roles[j].section != self.role.section:
            allowed = None
        cache = self.plan.__dict__.setdefault("_fillable", {})
        key = (end, j, id(allowed))
        hit = cache.get(key)
        if hit is None:
            t = self.plan.sets[j].length * tab.fps
            lo, hi = t / q.sigma_hi, t / q.sigma_lo
            hit = False
            stack = [(end, 0, 0, False)]
            seen = set()
            while stack and not hit:
                last, n, depth, big = stack.pop()
                if depth >= VARY_DEPTH:
                    continue
                for d, _e in tab.succ[last]:
                    if allowed is not None and d not in allowed and d < tab.n:
                        continue
                    b2 = big or tab.big[d]
                    if big and tab.big[d]:
                        continue
                    m = n + tab.frames[d]
                    if m > hi:
                        continue
                    if m >= lo:
                        hit = True
                        break
                    st = (d, m, b2)
                    if st not in seen:
                        seen.add(st)
                        stack.append((d, m, depth + 1, b2))
            if len(cache) > 200_000:
                cache.clear()
            cache[key] = hit
        return hit


def augmented_graph(graph, fresh: FreshJoins):
    """``graph`` with ``fresh``'s virtual segments as transitions (same frame arrays).

    Segment ``v`` of the result is virtual segment ``v``; edges ``source -> v`` (identity
    transform: a blend is in its source's coordinates) and ``v -> target`` (the blend's
    ``T(θ, x0, z0)``) are appended after the graph's. Its tables are ``fresh``'s, with
    ``n`` counting the virtual segments, registered as the new graph's (no segment
    minima are recomputed).
    """
    if not fresh.blends:
        return graph
    segs = list(graph.segments)
    src, dst = list(np.asarray(graph.edges.src)), list(np.asarray(graph.edges.dst))
    th, x0, z0 = (list(np.asarray(a, dtype=np.float64))
                  for a in (graph.edges.theta, graph.edges.x0, graph.edges.z0))
    bl = {n: list(v) for n, v in graph.blend.as_dict().items()}
    k = graph.blend_frames
    thr = float(graph.stats.get("distance_threshold", 1.0))
    for i, (b, dist) in enumerate(fresh.blends):
        v = fresh.n0 + i
        sa, sb = graph.segments[b.source], graph.segments[b.target]
        r = float(graph.clip_fps[sa.clip]) / float(graph.fps)
        segs.append(Segment(index=v, clip=sa.clip, start=sa.stop, stop=sa.stop + k,
                            src_start=int(round(sa.stop * r)),
                            src_stop=int(round((sa.stop + k) * r)), kind="tiny",
                            transition=True,
                            label=f"{graph.clip_names[sa.clip]}->"
                                  f"{graph.clip_names[sb.clip]} (fresh)",
                            n_frames=int(b.k), energy=fresh.energy[v], source=b.source,
                            target=b.target))
        for s_, d_, t in ((b.source, v, (0.0, 0.0, 0.0)), (v, b.target, (b.theta, b.x0, b.z0))):
            src.append(s_)
            dst.append(d_)
            th.append(t[0])
            x0.append(t[1])
            z0.append(t[2])
        for name, val in (("seg", v), ("a0", b.a0), ("b0", b.b0), ("theta", b.theta),
                          ("x0", b.x0), ("z0", b.z0), ("distance", dist * thr), ("pre", 0),
                          ("post", 0)):
            bl[name].append(val)
    ints = ("seg", "a0", "b0", "pre", "post")
    blends = Blends(**{n: np.asarray(bl[n], dtype=np.int64 if n in ints else np.float64)
                       for n in Blends.names()})
    edges = Edges(np.asarray(src, dtype=np.int64), np.asarray(dst, dtype=np.int64),
                  np.asarray(th), np.asarray(x0), np.asarray(z0))
    out = dataclasses.replace(graph, segments=segs, edges=edges, blend=blends)
    t = copy.copy(fresh.tab)
    t.n = len(segs)
    t.edge_of = dict(fresh.base.edge_of)
    for e in range(len(graph.edges), len(edges)):
        t.edge_of.setdefault((int(edges.src[e]), int(edges.dst[e])), e)
    try:
        _TABLES[out] = t
    except TypeError:
        pass
    return out
