"""``--repeats mirror``'s way into its mirrored motif: the motif's mirror image, and fresh
blends into it (:class:`MirrorRules`, a part of
:class:`~dancegraph.synth.structured.StructuredFill`).

A ``mirror`` repeat plays the mirror image of its first occurrence's chain
(:func:`~dancegraph.synth.pools.mirror_chain`). Where no graph edge leads from the path
into that image, the repeat may enter it by a *fresh blend*
(:mod:`dancegraph.synth.fresh`: a join the graph does not hold, within its transition
threshold, inside one style): from the path's end into the image's first segment or a
later one (:meth:`MirrorRules._fresh_entries`), or closing the set before the repeat
(:meth:`MirrorRules._mirror_into`). Only ``mirror`` uses them; ``same``, ``vary`` and
``off`` never call these methods.
"""

from __future__ import annotations

from .beam import Beam, FillQuery
from .params import SearchParams
from .pools import mirror_chain
from .routes import chain_cost, link_chain, tiny_chains
from .tables import GraphTables

__all__ = ["MirrorRules", "MIRROR_FRESH", "MIRROR_HEAD"]

#: Whether a ``mirror`` repeat may enter its (mirrored) motif by a fresh blend: from the
#: path's end into the motif's first segment (or a later one, joined late), and at the
#: end of the set before it (:meth:`MirrorRules._mirror_into`).
MIRROR_FRESH = True
#: Tiny segments a ``mirror`` repeat may play before its fresh blend into the motif.
MIRROR_HEAD = 2


class MirrorRules:
    """The ``mirror`` methods of :class:`~dancegraph.synth.structured.StructuredFill`
    (which provides ``plan``, ``i``, ``w_late``, ``_one_style``, ``_allowed`` and
    ``_next_fillable``)."""

    def _mirrored(self, segs: tuple) -> tuple | None:
        """The mirror image of chain ``segs`` (:func:`~dancegraph.synth.pools.mirror_chain`);
        where a transition at either end has none (no mirrored transition joins what it
        joins) and :data:`MIRROR_FRESH` is on, the image of the chain without it (the
        repeat then enters or leaves its motif by whatever join the search finds); a
        fresh blend the motif played (a virtual segment) becomes a fresh blend between
        the images of what it joined (None: none within the threshold)."""
        fj = self.plan.fresh
        n0 = len(self.plan.graph.segments)
        if fj is not None and any(d >= n0 for d in segs):
            # a fresh blend inside the motif: its ends' images joined by a fresh blend
            parts: list[list[int]] = [[]]
            for d in segs:
                if d >= n0:
                    parts.append([])
                else:
                    parts[-1].append(d)
            out: list[int] = []
            for part in parts:
                if not part:
                    continue
                m = self._mirrored_plain(tuple(part))
                if m is None:
                    return None
                if out:
                    v = fj.pairs([(out[-1], m[0])])[0]  # type: ignore[attr-defined]
                    if v is None:
                        return None
                    out.append(v)
                out.extend(m)
            return tuple(out) or None
        return self._mirrored_plain(segs)

    def _mirrored_plain(self, segs: tuple) -> tuple | None:
        """:meth:`_mirrored` of a chain of graph segments."""
        graph, exact = self.plan.graph, self.plan.mirror or {}
        out = mirror_chain(graph, segs, exact)
        if out is not None or not MIRROR_FRESH:
            return out
        seg = graph.segments
        a, b = 0, len(segs)
        while a < b and seg[segs[a]].transition:
            a += 1
        while b > a and seg[segs[b - 1]].transition:
            b -= 1
        if (a, b) == (0, len(segs)) or a >= b:
            return None
        return mirror_chain(graph, segs[a:b], exact)

    def _enters_fresh(self, tab: GraphTables, last: int, g: int) -> bool:
        """``mirror`` only: whether a fresh blend joins ``last`` (this set's chain's end)
        into ``g`` (the next set's motif's first segment), which the next set can then
        play (:meth:`_fresh_entries`)."""
        fj = self.plan.fresh
        if (self.plan.repeats != "mirror" or fj is None or last >= fj.n0  # type: ignore
                or tab.trans[last] or tab.trans[g] or not self._one_style(last, g)):
            return False
        return fj.pairs([(last, g)])[0] is not None  # type: ignore[attr-defined]

    def _mirror_into(self, tab: GraphTables, beams: list[Beam], cands: list, goals: dict,
                     q: FillQuery, p: SearchParams) -> list:
        """``mirror`` only: the cheapest candidates closed by a fresh blend into the next
        set's motif's first segment, which that set then plays as is (the blend within
        this set's frames; only where the next set can still be filled after it,
        :meth:`_next_fillable`): ``(cost, beam, chain, frames)``."""
        fj = self.plan.fresh
        if self.plan.repeats != "mirror" or fj is None or not MIRROR_FRESH:
            return []
        into = {bi: gl[0][1] for bi, gl in goals.items()
                if gl and gl[0][0] == self.i + 1 and not tab.trans[gl[0][1]]}
        if not into:
            return []
        k = fj.graph.blend_frames  # type: ignore[attr-defined]
        hi = q.length * tab.fps / q.sigma_lo
        todo = []
        per: dict[int, int] = {}
        for c, bi, ch, n in sorted(cands, key=lambda x: x[0]):
            g = into.get(bi)
            end = ch[-1][0]
            if (g is None or per.get(bi, 0) >= 32 or n + k > hi or end >= fj.n0  # type: ignore
                    or tab.trans[end] or end == g or (end, g) in tab.edge_of
                    or not self._one_style(end, g)):
                continue
            per[bi] = per.get(bi, 0) + 1
            todo.append((c, bi, ch, n, g))
        vs = fj.pairs([(ch[-1][0], g) for _c, _b, ch, _n, g in todo])  # type: ignore
        out = []
        for (c, bi, ch, n, _g), v in zip(todo, vs, strict=True):
            if v is None:
                continue
            if not self._next_fillable(tab, q, v, self._allowed(beams[bi])):
                continue
            ch2 = ch + ((v, -1),)
            n2 = n + tab.frames[v]
            out.append((c - chain_cost(tab, ch, n, q, p) + chain_cost(tab, ch2, n2, q, p),
                        bi, ch2, n2))
        return out

    def _fresh_entries(self, tab: GraphTables, beam: Beam, segs: tuple, lo: float, hi: float,
                       q: FillQuery, p: SearchParams) -> list[tuple[float, tuple, int]]:
        """``mirror`` only (with :data:`MIRROR_FRESH`): the motif entered from the path's
        end by a fresh blend into its first segment, or into its k-th (joined late,
        :data:`~dancegraph.synth.structured.W_LATE` per segment skipped), the rest played
        by graph edges and fitting the set (and the next set still fillable after it,
        :meth:`_next_fillable`); up to :data:`MIRROR_HEAD` tiny segments may come before
        the blend (each costs
        :data:`~dancegraph.synth.structured.W_LATE`): ``(cost, chain, frames)``."""
        fj = self.plan.fresh
        last = beam.last
        if (self.plan.repeats != "mirror" or fj is None or last < 0
                or last >= fj.n0 or tab.trans[last]):  # type: ignore[attr-defined]
            return []
        ks = [k for k in range(len(segs)) if not tab.trans[segs[k]]]
        heads = [(h, n) for h, n in tiny_chains(tab, last, MIRROR_HEAD, self._allowed(beam),
                                                set(), hi)
                 if not h or not tab.trans[h[-1][0]]]
        todo = [(h, n, k) for h, n in heads for k in ks
                if self._one_style(h[-1][0] if h else last, segs[k])]
        vs = fj.pairs([(h[-1][0] if h else last, segs[k])  # type: ignore[attr-defined]
                       for h, _n, k in todo])
        out = []
        for (h, n0, k), v in zip(todo, vs, strict=True):
            if v is None:
                continue
            rest = link_chain(tab, v, segs[k:])
            if rest is None:
                continue
            ch = h + ((v, -1),) + rest
            n = n0 + sum(tab.frames[d] for d, _ in ch[len(h):])
            if lo <= n <= hi and self._next_fillable(tab, q, ch[-1][0], self._allowed(beam)):
                out.append((chain_cost(tab, ch, n, q, p) + self.w_late * (k + len(h)), ch, n))
        return out
