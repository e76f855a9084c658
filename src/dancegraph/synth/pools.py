"""The parts of the motion graph a structured dance may play: style pools and mirror images.

* :func:`style_pools` — per style, the segments of its clips (and the transitions between
  them) that form the largest strongly connected part of the graph; a style without one
  is an error naming it.
* :func:`mirror_map` — each segment's counterpart in the mirrored clips (``NAME~m``).
* :func:`mirror_chain` — the mirror image of a chain of segments (exact counterparts, or
  the mirrored clip's segments over the same frames).
* :class:`StyleRules` — style as a hard constraint of a structured set's filler: the
  styles a beam path may play, its pool, and the candidates that keep to one style.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
from ..motion.style import MIRROR_SUFFIX, base_clip
from .beam import Beam, FillQuery, Uniforms, fill
from .params import SearchParams
from .tables import GraphTables

__all__ = ["style_pools", "mirror_map", "mirror_chain", "StyleRules"]


def style_pools(graph, tab: GraphTables, styles: dict[str, tuple[str, ...]],
                wanted: list[str]) -> dict[str, frozenset]:
    """Per wanted style, the segments of the largest strongly connected part of its clips.

    The part: the style's regular segments and the transitions whose source and target
    are among them, with the graph's edges between them.

    Raises
    ------
    InputError
        A style whose clips hold no cycle of the graph (no strongly connected part of
        two segments or more), naming it.
    """
    out = {}
    segs = graph.segments
    src = np.asarray(graph.edges.src)
    dst = np.asarray(graph.edges.dst)
    for st in wanted:
        reg = np.array([not s.transition and st in styles.get(graph.clip_names[s.clip], ())
                        for s in segs], dtype=bool)
        mem = reg.copy()
        for s in segs:
            if s.transition and s.source >= 0 and s.target >= 0:
                mem[s.index] = reg[s.source] and reg[s.target]
        keep = mem[src] & mem[dst]
        n = len(segs)
        adj = csr_matrix((np.ones(int(keep.sum())), (src[keep], dst[keep])), shape=(n, n))
        _, lab = connected_components(adj, directed=True, connection="strong")
        lab = np.where(mem, lab, -1)
        ids, counts = np.unique(lab[lab >= 0], return_counts=True)
        if not len(ids) or counts.max() < 2:
            raise InputError(
                f"style {st!r}: its clips ({int(reg.sum())} segments) do not form a strongly "
                "connected part of the motion graph, so no dance can stay in it")
        best = ids[np.argmax(counts)]
        out[st] = frozenset(int(i) for i in np.flatnonzero(lab == best))
    return out


def mirror_map(graph) -> dict[int, int]:
    """Segment -> the same movement in the mirrored clip (``NAME`` <-> ``NAME~m``).

    Regular segments pair by clip and frame range; a transition pairs with the transition
    between the mirror images of its source and target. Segments without a counterpart
    are left out (empty without mirrored clips).
    """
    names = {n: i for i, n in enumerate(graph.clip_names)}
    by_range: dict[tuple[int, int, int], int] = {}
    for s in graph.segments:
        if not s.transition:
            by_range[(s.clip, s.start, s.n_frames)] = s.index
    out: dict[int, int] = {}
    for s in graph.segments:
        if s.transition:
            continue
        name = graph.clip_names[s.clip]
        other = base_clip(name) if name.endswith(MIRROR_SUFFIX) else name + MIRROR_SUFFIX
        c = names.get(other)
        if c is not None and (c, s.start, s.n_frames) in by_range:
            out[s.index] = by_range[(c, s.start, s.n_frames)]
    trans = {(s.source, s.target): s.index for s in graph.segments if s.transition}
    for (a, b), t in trans.items():
        if a in out and b in out and (out[a], out[b]) in trans:
            out[t] = trans[(out[a], out[b])]
    return out


def mirror_chain(graph, segs: tuple[int, ...], exact: dict[int, int]) -> tuple | None:
    """The mirror image of a chain of segments, in the mirrored clips.

    Where every segment has an exact counterpart (:func:`mirror_map`) those are taken.
    Else each run of consecutive segments of one clip becomes the segments of the
    mirrored clip whose middle frame lies in the run's frame range (a mirrored clip is
    segmented on its own, so its key poses can fall a few frames off), and each
    transition the one between the mirrored runs' ends.

    Returns
    -------
    tuple of int or None
        None when a run has no mirrored segment or no transition joins two runs.
    """
    if all(d in exact for d in segs):
        return tuple(exact[d] for d in segs)
    cache = graph.__dict__.setdefault("_mirror_index", {})
    if not cache:
        names = {n: i for i, n in enumerate(graph.clip_names)}
        by_clip: dict[int, list] = {}
        for sg in graph.segments:
            if not sg.transition:
                by_clip.setdefault(sg.clip, []).append(sg)
        other = {}
        for c, n in enumerate(graph.clip_names):
            o = base_clip(n) if n.endswith(MIRROR_SUFFIX) else n + MIRROR_SUFFIX
            if o in names:
                other[c] = names[o]
        cache["by_clip"] = {c: sorted(v, key=lambda x: x.start) for c, v in by_clip.items()}
        cache["other"] = other
        cache["trans"] = {(sg.source, sg.target): sg.index for sg in graph.segments
                          if sg.transition}
    by_clip, other, trans = cache["by_clip"], cache["other"], cache["trans"]
    seg = graph.segments
    runs: list[list] = []          # [clip, start, stop] of regular runs; None: a transition
    for d in segs:
        sg = seg[d]
        if sg.transition:
            runs.append(None)
        elif runs and runs[-1] is not None and runs[-1][0] == sg.clip \
                and runs[-1][2] == sg.start:
            runs[-1][2] = sg.stop
        else:
            runs.append([sg.clip, sg.start, sg.stop])
    mapped: list = []
    for r in runs:
        if r is None:
            mapped.append(None)
            continue
        c = other.get(r[0])
        if c is None:
            return None
        inside = [x.index for x in by_clip.get(c, []) if r[1] <= (x.start + x.stop) / 2 < r[2]]
        if not inside:
            return None
        mapped.append(inside)
    out: list[int] = []
    for k, r in enumerate(mapped):
        if r is not None:
            out.extend(r)
            continue
        prev = mapped[k - 1] if k > 0 else None
        nxt = mapped[k + 1] if k + 1 < len(mapped) else None
        if prev is None or nxt is None:
            d = exact.get(segs[len(out)] if len(out) < len(segs) else -1)
            if d is None:
                return None
            out.append(d)
            continue
        t = trans.get((prev[-1], nxt[0]))
        if t is None:
            return None
        out.append(t)
    return tuple(out)


class StyleRules:
    """Style as a hard constraint of a structured set's filler (the style half of
    :class:`~dancegraph.synth.structured.StructuredFill`, which sets ``plan``
    (a :class:`~dancegraph.synth.structplan.StructuredPlan`), ``role``, ``i`` (the set's
    index) and ``relaxed`` (the set is filled from the whole graph))."""

    plan: object
    role: object
    i: int
    relaxed: bool

    def _seg_styles(self) -> dict[int, frozenset]:
        """Segment -> the styles whose pool holds it (cached on the plan)."""
        plan = self.plan
        hit = plan.__dict__.get("_seg_styles")
        if hit is None:
            acc: dict[int, set] = {}
            for st, pool in plan.pools.items():
                for d in pool:
                    acc.setdefault(d, set()).add(st)
            hit = plan.__dict__["_seg_styles"] = {d: frozenset(v) for d, v in acc.items()}
        return hit

    def styles(self, beam: Beam) -> frozenset | None:
        """The styles beam path ``beam`` may play in this set (None: any segment).

        A set with a style (``--style`` with one style) keeps to it. Else a section's
        first set may open any of the library's styles, and every later set of the
        section keeps to the styles its chains so far all belong to (a clip tagged with
        two styles leaves both open); after a set that had to be filled from the whole
        graph (feasibility first) the section goes on in the style of its latest chains.
        """
        role, plan = self.role, self.plan
        if self.relaxed or not plan.pools:
            return None
        if role.style is not None:
            return frozenset((role.style,))
        every = frozenset(plan.pools)
        if role.opening or beam.last < 0:
            return every
        seg = self._seg_styles()
        cur = every
        node = beam.node          # the chain k sets back (beam_history(beam, k)), walked once
        for k in range(self.i):
            j = self.i - 1 - k
            if plan.roles[j].section != role.section or node is None:
                break
            chain, node = node[1], node[0]
            for d, _e in reversed(chain):
                tags = seg.get(d)
                if tags is None:          # an entering transition, or relaxed material
                    continue
                both = cur & tags
                if not both:
                    return cur
                cur = both
        return cur

    def _style_pool(self, st: str) -> frozenset:
        """The segments this set may play in style ``st`` (a section's first set may
        enter it through a transition); cached on the plan."""
        plan = self.plan
        cache = plan.__dict__.setdefault("_style_pool", {})
        key = (st, self.role.opening)
        hit = cache.get(key)
        if hit is None:
            pool = plan.pools[st]
            hit = cache[key] = pool | plan.entries[st] if self.role.opening else pool
        return hit

    def _allowed(self, beam: Beam) -> frozenset | None:
        """The segments beam path ``beam`` may play in this set (None: any): the union
        over its :meth:`styles` (a chain must keep to one of them: :meth:`_in_style`)."""
        sts = self.styles(beam)
        if sts is None:
            return None
        if len(sts) == 1:
            return self._style_pool(next(iter(sts)))
        cache = self.plan.__dict__.setdefault("_style_union", {})
        key = (sts, self.role.opening)
        hit = cache.get(key)
        if hit is None:
            hit = frozenset()
            for st in sts:
                hit |= self._style_pool(st)
            cache[key] = hit
        return hit

    def _in_style(self, beams: list[Beam], cands: list) -> list:
        """The candidates whose chain keeps to one style of its beam path's
        :meth:`styles`: every segment in that style's pool (at a section's first set,
        a transition entering it too). A hard constraint, applied after every term:
        no cost (repeats, energy) can buy a style switch inside a section; where it
        leaves nothing the search relaxes the set (feasibility first, with a note)."""
        plan = self.plan
        if self.relaxed or not plan.pools:
            return cands
        seg = self._seg_styles()
        opening = self.role.opening
        entries = plan.entries
        fresh = getattr(plan, "fresh", None)
        of: dict[int, frozenset | None] = {}
        out = []
        for c, bi, ch, n in cands:
            if bi not in of:
                of[bi] = self.styles(beams[bi])
            ok = of[bi]
            if ok is None:
                out.append((c, bi, ch, n))
                continue
            for d, _e in ch:
                tags = seg.get(d)
                ends = fresh.ends(d) if tags is None and fresh is not None else None
                if ends is not None:      # a fresh blend: the styles of both its ends
                    tags = seg.get(ends[0], frozenset()) & seg.get(ends[1], frozenset())
                if tags is None:
                    tags = (frozenset(st for st in ok if d in entries[st]) if opening
                            else frozenset())
                ok = ok & tags
                if not ok:
                    break
            if ok:
                out.append((c, bi, ch, n))
        return out

    def _fill_styled(self, tab: GraphTables, beams: list[Beam], q: FillQuery,
                     p: SearchParams, u: Uniforms) -> list:
        """:func:`~dancegraph.synth.beam.fill` per beam path and style it may play (each
        chain drawn inside one style's segments)."""
        groups: dict[frozenset | None, list[int]] = {}
        for bi, beam in enumerate(beams):
            sts = self.styles(beam)
            if sts is None:
                groups.setdefault(None, []).append(bi)
                continue
            for st in sorted(sts):
                groups.setdefault(self._style_pool(st), []).append(bi)
        out = []
        seen: set = set()
        for allowed, idx in groups.items():
            sub = q
            if allowed is not None:
                sub = replace(q, allowed=allowed, starts=[s for s in q.starts if s[0] in allowed]
                              if q.starts else q.starts)
            for c, bi, ch, n in fill(tab, [beams[i] for i in idx], sub, p, u):
                key = (idx[bi], ch)
                if key in seen:           # a chain of a clip tagged with both styles
                    continue
                seen.add(key)
                out.append((c, idx[bi], ch, n))
        return out
