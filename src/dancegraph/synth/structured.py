"""Choreography that follows the song's structure: bars, phrases, sections, repeats,
energy and style (issue 12; the default preset only).

* :func:`structured_sets` — the beat sets planned phrase by phrase
  (:func:`~dancegraph.synth.plan.plan_beat_sets` inside each phrase, so no set crosses a
  phrase or section boundary; long sets start on downbeats; a 3-beat set is moved to its
  phrase's end; in 3/4, sets of 3 and 6 beats), each with its :class:`SetRole`: its
  section, whether it opens the section (it asks for a big action), the set of the
  section's first occurrence it repeats, its style; the sets' intensity is the rank of
  the music's energy per bar (:attr:`dancegraph.audio.structure.Structure.bar_energy`).
* :func:`style_pools` — per style, the segments of its clips (and the transitions between
  them) that form the largest strongly connected part of the graph; a style without one
  is an error naming it.
* :func:`mirror_map` — each segment's counterpart in the mirrored clips (``NAME~m``).
* :class:`StructuredFill` — the search's per-set filler: the style's segments only, and
  for a repeated set the motif of its first occurrence (``same``: the same chain;
  ``mirror``: its mirror image; ``vary``: its big action kept, the tiny ones around it
  replaced), cheaper than anything else the set could play.

When the goals pull against each other the order is: feasibility (a set the style cannot
fill is filled from the whole graph, with a note), style, repeats, the section's opening
big action, energy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import InputError, SearchError
from ..motion.style import MIRROR_SUFFIX, base_clip, clip_styles
from .beam import Beam, FillQuery, Uniforms, fill
from .params import SearchParams
from .plan import BeatSet, plan_beat_sets
from .tables import GraphTables

__all__ = ["REPEATS", "SetRole", "StructuredPlan", "structured_sets", "style_pools",
           "mirror_map", "StructuredFill", "W_MOTIF", "W_VARY"]

#: The ``--repeats`` modes.
REPEATS = ("same", "mirror", "vary", "off")

#: Cost added to every chain of a repeated set that is not its motif (when the motif can
#: be played), and to a chain before a repeat that does not lead into it.
W_MOTIF = 10.0
#: Cost per tiny action of the motif played again by a ``vary`` repeat.
W_VARY = 3.0


@dataclass(frozen=True)
class SetRole:
    """What the structure asks of one beat set.

    Attributes
    ----------
    section : int
        Index of its section.
    opening : bool
        It starts on its section's first beat (it asks for a big action).
    motif : int or None
        The set of the section's first occurrence this one repeats.
    style : str or None
        The style its segments come from; None: any one of the plan's styles, kept from
        the section's opening set to its end.
    """

    section: int
    opening: bool = False
    motif: int | None = None
    style: str | None = None


@dataclass
class StructuredPlan:
    """The beat sets of a structured dance and what each asks for.

    Attributes
    ----------
    sets : list of BeatSet
    roles : list of SetRole
    sections : list of (int, int, str)
        Per section its first and last beat index and its label.
    pools : dict
        Style -> allowed segment ids.
    styles : dict
        Clip name -> style tags.
    mirror : dict or None
        Segment -> its mirror image (``--repeats mirror`` on a mirrored library).
    repeats : str
        The repeats mode in effect (``mirror`` falls back to ``same`` without mirrored
        clips).
    notes : list of str
    """

    sets: list[BeatSet]
    roles: list[SetRole]
    sections: list[tuple[int, int, str]]
    pools: dict[str, frozenset] = field(default_factory=dict)
    styles: dict[str, tuple[str, ...]] = field(default_factory=dict)
    mirror: dict[int, int] | None = None
    repeats: str = "vary"
    notes: list[str] = field(default_factory=list)
    entries: dict[str, frozenset] = field(default_factory=dict)
    free: set[int] = field(default_factory=set)

    def style_of(self, segment: int) -> str | None:
        """The style whose part of the graph holds ``segment`` (or enters it)."""
        for st, pool in self.pools.items():
            if segment in pool:
                return st
        for st, ent in self.entries.items():
            if segment in ent:
                return st
        return None


# --------------------------------------------------------------------------- styles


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


# --------------------------------------------------------------------------- planning


def _spans(times: np.ndarray, structure) -> list[int]:
    """Beat indices where a phrase or a section starts (with 0 and the last beat)."""
    n = len(times) - 1
    cuts = {0, n}
    for t in [a for a, _ in structure.phrases] + [s.start for s in structure.sections]:
        k = int(np.argmin(np.abs(times - t)))
        ibi = float(np.median(np.diff(times)))
        if abs(times[k] - t) <= 0.25 * ibi and 0 < k < n:
            cuts.add(k)
    return sorted(cuts)


def _three_last(spans: list[tuple[int, int]], t: np.ndarray, min_seconds: float
                ) -> list[tuple[int, int]]:
    """The sets of one phrase with its 3-beat sets moved to the end (when still feasible)."""
    sizes = [b - a for a, b in spans]
    if 3 not in sizes[:-1] or len(set(sizes)) == 1:
        return spans
    order = [k for k in sizes if k != 3] + [k for k in sizes if k == 3]
    out, a = [], spans[0][0]
    for k in order:
        out.append((a, a + k))
        a += k
    if any(t[b] - t[a] < min_seconds - 1e-9 for a, b in out):
        return spans
    return out


def _plan_span(t: np.ndarray, a: int, b: int, set_seconds: float, downbeats, sizes,
               switch_penalty: float, min_seconds: float) -> list[tuple[int, int]]:
    sub = t[a:b + 1]
    spans = plan_beat_sets(sub, set_seconds=set_seconds, downbeats=downbeats, sizes=sizes,
                           switch_penalty=switch_penalty, min_seconds=min_seconds)
    spans = _three_last(spans, sub, min_seconds)
    return [(a + x, a + y) for x, y in spans]


def _bar_intensity(sets: list[tuple[int, int]], times: np.ndarray, structure) -> np.ndarray:
    """Per set the rank (in [0, 1]) of the music energy of the bars it covers."""
    bars = np.asarray(structure.bars, dtype=np.float64)
    energy = np.asarray(structure.bar_energy, dtype=np.float64)
    vals = np.zeros(len(sets))
    for i, (a, b) in enumerate(sets):
        t0, t1 = times[a], times[b]
        k0 = int(np.clip(np.searchsorted(bars, t0 + 1e-6, side="right") - 1, 0, len(bars) - 1))
        k1 = int(np.clip(np.searchsorted(bars, t1 - 1e-6, side="right") - 1, k0, len(bars) - 1))
        vals[i] = float(energy[k0:k1 + 1].mean()) if len(energy) else 0.0
    if len(vals) < 2 or np.ptp(vals) == 0:
        return np.full(len(vals), 0.5)
    order = np.argsort(vals, kind="stable")
    ranks = np.empty(len(vals))
    ranks[order] = np.arange(len(vals))
    return ranks / (len(vals) - 1)


def structured_sets(graph, tab: GraphTables, times: np.ndarray, downbeats: np.ndarray,
                    structure, p: SearchParams) -> StructuredPlan:
    """The beat sets of a dance that follows ``structure``, and their roles.

    Parameters
    ----------
    graph : MotionGraph
    tab : GraphTables
    times, downbeats : ndarray
        The beats danced to and the downbeats (s).
    structure : Structure
        :func:`dancegraph.audio.structure.analyze_structure` of the song.
    p : SearchParams
        ``set_seconds``, ``set_sizes``, ``switch_penalty``, ``sigma_min``, ``style`` and
        ``repeats``.
    Returns
    -------
    StructuredPlan

    Raises
    ------
    InputError
        An unknown style (the message names the library's), or a style without a
        strongly connected part of the graph.
    SearchError
        Beat sets no plan can fill.
    """
    notes: list[str] = []
    set_seconds = p.set_seconds or 1.5 * tab.median_regular
    min_seconds = tab.min_frames / tab.fps * p.sigma_min
    sizes = tuple(p.set_sizes)
    if int(structure.meter) == 3:
        sizes = (3, 6)
    cuts = _spans(times, structure)
    spans: list[tuple[int, int]] = []
    k = 0
    while k < len(cuts) - 1:
        a = cuts[k]
        for j in range(k + 1, len(cuts)):
            b = cuts[j]
            try:
                spans += _plan_span(times, a, b, set_seconds, downbeats, sizes,
                                    p.switch_penalty, min_seconds)
                break
            except (InputError, SearchError):
                if sizes != tuple(p.set_sizes):
                    try:
                        spans += _plan_span(times, a, b, set_seconds, downbeats,
                                            tuple(sorted(set(p.set_sizes) | set(sizes))),
                                            p.switch_penalty, min_seconds)
                        break
                    except (InputError, SearchError):
                        pass
                if j == len(cuts) - 1:
                    raise
                notes.append(f"beats {a}-{b}: no plan fits inside the phrase; planned with "
                             "the next one")
        k = j
    z = _bar_intensity(spans, times, structure)
    sec_start_beat = []
    for s in structure.sections:
        sec_start_beat.append(int(np.argmin(np.abs(times - s.start))))
    sections = []
    for i, s in enumerate(structure.sections):
        a = sec_start_beat[i]
        b = sec_start_beat[i + 1] if i + 1 < len(sec_start_beat) else len(times) - 1
        sections.append((a, b, s.label))
    set_section = [int(np.clip(np.searchsorted(sec_start_beat, a, side="right") - 1, 0,
                               len(sections) - 1)) for a, _ in spans]

    # styles: the wanted ones (or all the library has), one per section label
    styles = clip_styles(graph.clip_names, getattr(graph, "library", None))
    # only clips that kept a segment in the pruned graph offer their styles
    present = {graph.clip_names[s.clip] for s in graph.segments if not s.transition}
    have = sorted({t for name, tags in styles.items() if name in present for t in tags})
    wanted = [s.strip().lower() for s in p.style if s.strip()]
    pools: dict[str, frozenset] = {}
    unknown = [s for s in wanted if s not in have]
    if unknown:
        raise InputError(
            f"unknown style {unknown[0]!r}: the library's styles are "
            + (", ".join(have) if have else "none (its clips carry no style tags)"))
    if not have:
        notes.append("the library's clips carry no style tags: the dance is untagged")
    else:
        pools = style_pools(graph, tab, styles, wanted or have)
    # one wanted style: every set keeps to it; several (or all the library's): each
    # section keeps to the style it opens with (per beam path, in the search)
    label_style: dict[str, str | None] = {}
    if len(wanted) == 1:
        label_style = {lab: wanted[0] for _, _, lab in sections}
    repeats = p.repeats
    mirror = None
    if repeats == "mirror":
        mirror = mirror_map(graph)
        if not mirror:
            notes.append("--repeats mirror: the library has no mirrored clips (build it with "
                         "`dancegraph graph build --mirror`); repeats play the same motif")
            repeats, mirror = "same", None
    first_of: dict[str, int] = {}
    for i, (_, _, lab) in enumerate(sections):
        first_of.setdefault(lab, i)
    by_offset: dict[tuple[int, int, int], int] = {}
    for i, (a, b) in enumerate(spans):
        sec = set_section[i]
        by_offset[(sec, a - sections[sec][0], b - a)] = i
    roles = []
    for i, (a, b) in enumerate(spans):
        sec = set_section[i]
        lab = sections[sec][2]
        src = first_of[lab]
        motif = None
        if repeats != "off" and src != sec:
            motif = by_offset.get((src, a - sections[sec][0], b - a))
        roles.append(SetRole(section=sec, opening=a == sections[sec][0], motif=motif,
                             style=label_style.get(lab)))
    sets = []
    for i, (a, b) in enumerate(spans):
        zi = 1.0 if roles[i].opening else float(z[i])
        sets.append(BeatSet(a, b, float(times[a]), float(times[b]), zi))
    entries = {st: frozenset(sg.index for sg in graph.segments
                             if sg.transition and sg.target in pool)
               for st, pool in pools.items()}
    return StructuredPlan(sets=sets, roles=roles, sections=sections, pools=pools,
                          styles=styles, mirror=mirror, repeats=repeats, notes=notes,
                          entries=entries)


# --------------------------------------------------------------------------- the search


def _history(beam: Beam, back: int) -> tuple | None:
    """The chain ``back`` sets before the beam's last (0: its last chain)."""
    node = beam.node
    for _ in range(back):
        if node is None:
            return None
        node = node[0]
    return None if node is None else node[1]


def _paths(tab: GraphTables, start: int, depth: int, allowed, avoid: set[int],
           max_frames: float) -> list[tuple[tuple, int]]:
    """Tiny chains of up to ``depth`` segments after ``start``: (chain, frames)."""
    out: list[tuple[tuple, int]] = [((), 0)]
    frontier = [((), 0, start)]
    for _ in range(depth):
        nxt = []
        for chain, n, last in frontier:
            if last < 0:
                continue
            for d, e in tab.succ[last]:
                if tab.big[d] or d in avoid or (allowed is not None and d not in allowed):
                    continue
                m = n + tab.frames[d]
                if m > max_frames:
                    continue
                c = chain + ((d, e),)
                out.append((c, m))
                nxt.append((c, m, d))
        frontier = nxt
    return out


class StructuredFill:
    """The search's filler of one beat set under the structure's constraints.

    Called as :func:`~dancegraph.synth.beam.fill` is (``(tab, beams, q, p, u)``) for set
    ``index``; adds the motif's chain (or its mirror, or a variation) of a repeated set
    as a candidate for each beam path that can play it, and makes every other candidate
    of that set ``W_MOTIF`` dearer.
    """

    def __init__(self, plan: StructuredPlan, index: int) -> None:
        self.plan = plan
        self.i = index
        self.role = plan.roles[index]
        nxt = index + 1
        self.next_role = plan.roles[nxt] if nxt < len(plan.roles) else None
        self.relaxed = False

    def _allowed(self, beam: Beam) -> frozenset | None:
        """The segments beam path ``beam`` may play in this set (None: any)."""
        role, plan = self.role, self.plan
        if self.relaxed or not plan.pools:
            return None
        if role.style is not None:
            pool = plan.pools[role.style]
            # a section's first set may enter the style through a transition
            return pool | plan.entries[role.style] if role.opening else pool
        current = plan.style_of(beam.last) if beam.last >= 0 else None
        if role.opening or current is None:
            return self._any
        return plan.pools[current]

    @property
    def _any(self) -> frozenset:
        plan = self.plan
        if not hasattr(plan, "_any"):
            everything = frozenset()
            for st in plan.pools:
                everything |= plan.pools[st] | plan.entries[st]
            plan._any = everything     # type: ignore[attr-defined]
        return plan._any               # type: ignore[attr-defined]

    def _fill_styled(self, tab: GraphTables, beams: list[Beam], q: FillQuery,
                     p: SearchParams, u: Uniforms) -> list:
        """:func:`~dancegraph.synth.beam.fill` with each beam path's allowed segments."""
        groups: dict[frozenset | None, list[int]] = {}
        for bi, beam in enumerate(beams):
            groups.setdefault(self._allowed(beam), []).append(bi)
        out = []
        for allowed, idx in groups.items():
            sub = q
            if allowed is not None:
                sub = replace(q, allowed=allowed, starts=[s for s in q.starts if s[0] in allowed]
                              if q.starts else q.starts)
            for c, bi, ch, n in fill(tab, [beams[i] for i in idx], sub, p, u):
                out.append((c, idx[bi], ch, n))
        return out

    # the motif chain of a beam path
    def _motif_chain(self, beam: Beam, src: int) -> tuple | None:
        return _history(beam, self.i - 1 - src)

    def _mirrored(self, chain: tuple) -> tuple | None:
        m = self.plan.mirror or {}
        out = []
        for d, _e in chain:
            if d not in m:
                return None
            out.append(m[d])
        return tuple(out)

    def _link(self, tab: GraphTables, last: int, segs: tuple) -> tuple | None:
        """``segs`` as a chain entered from ``last`` (None if an edge is missing)."""
        chain = []
        prev = last
        for d in segs:
            if prev < 0:
                e = -1
            else:
                e = tab.edge_of.get((prev, d))
                if e is None:
                    return None
            chain.append((d, e))
            prev = d
        return tuple(chain)

    def _variations(self, tab: GraphTables, last: int, motif: tuple, lo: float, hi: float,
                    allowed) -> list[tuple[float, tuple, int]]:
        """Chains keeping the motif's big action, the tiny ones before and after replaced
        by other tiny chains (scored by the motif tiny actions they still play)."""
        segs = [d for d, _ in motif]
        bigs = [k for k, d in enumerate(segs) if tab.big[d]]
        if not bigs:
            return []
        b = segs[bigs[0]]
        tiny = {d for d in segs if not tab.big[d]}
        out = []
        pre_pool = _paths(tab, last, 3, allowed, set(), hi)
        for pre, n1 in pre_pool:
            end = pre[-1][0] if pre else last
            e = tab.edge_of.get((end, b)) if end >= 0 else -1
            if e is None:
                continue
            n2 = n1 + tab.frames[b]
            if n2 > hi:
                continue
            head = pre + ((b, e),)
            for post, n3 in _paths(tab, b, 3, allowed, set(), hi - n2):
                n = n2 + n3
                if n < lo:
                    continue
                chain = head + post
                reused = sum(1 for d, _ in chain if d in tiny)
                out.append((reused, chain, n))
                if len(out) > 400:
                    break
        return out

    def __call__(self, tab: GraphTables, beams: list[Beam], q: FillQuery, p: SearchParams,
                 u: Uniforms) -> list:
        role, plan = self.role, self.plan
        cands = self._fill_styled(tab, beams, q, p, u)
        nxt = self.next_role
        if (nxt is not None and nxt.opening and nxt.style != role.style
                and nxt.style in plan.pools):
            cands = self._lead_into_style(tab, cands, plan.pools[nxt.style],
                                          plan.entries.get(nxt.style, frozenset()))
        if self.i in plan.free or (
                role.motif is None and (self.next_role is None or self.next_role.motif is None)):
            return cands
        target = q.length * tab.fps
        lo, hi = target / q.sigma_hi, target / q.sigma_lo
        extra: list = []
        penal = set()
        for bi, beam in enumerate(beams):
            if role.motif is not None:
                motif = self._motif_chain(beam, role.motif)
                if motif is None:
                    continue
                found = self._motif_candidates(tab, beam, motif, lo, hi, target, q,
                                                self._allowed(beam))
                if found:
                    penal.add(bi)
                    mine = [(beam.cost + c, bi, ch, n) for c, ch, n in found]
                    if self.next_role is not None and self.next_role.motif is not None:
                        nxt = _history(beam, self.i - 1 - self.next_role.motif)
                        if nxt:
                            mine = self._lead_into(tab, mine, bi, nxt, q)
                    extra.extend(mine)
            elif self.next_role is not None and self.next_role.motif is not None:
                # lead into the next set's motif: its first segment must follow
                nxt = _history(beam, self.i - 1 - self.next_role.motif)
                if nxt:
                    penal.add(bi)
                    extra.extend(self._lead_into(tab, cands, bi, nxt, q))
        if role.motif is None:
            return [c for c in cands if c[1] not in penal] + extra
        tiny: dict[int, set] = {}
        if plan.repeats == "vary":
            for bi in penal:
                motif = self._motif_chain(beams[bi], role.motif) or ()
                tiny[bi] = {d for d, _ in motif if not tab.big[d]}
        out = []
        for c, bi, ch, n in cands:
            if bi in penal:
                c += W_MOTIF + W_VARY * sum(1 for d, _ in ch if d in tiny.get(bi, ()))
            out.append((c, bi, ch, n))
        return out + extra

    @staticmethod
    def _lead_into_style(tab: GraphTables, cands: list, pool: frozenset, entries: frozenset
                         ) -> list:
        """Candidates ``W_MOTIF`` dearer when the next section's style cannot be entered
        from their last segment (by an edge into it or a transition into it)."""
        out = []
        for c, b, ch, n in cands:
            last = ch[-1][0]
            ok = any(d in pool or d in entries for d, _e in tab.succ[last])
            out.append((c if ok else c + W_MOTIF, b, ch, n))
        return out

    def _lead_into(self, tab: GraphTables, cands: list, bi: int, motif: tuple,
                   q: FillQuery) -> list:
        """Beam ``bi``'s candidates, ``W_MOTIF`` dearer when the next set's motif (or, for
        ``vary``, a variation of it) cannot be played after their last segment."""
        nxt = self.plan.sets[self.i + 1]
        target = nxt.length * tab.fps
        lo, hi = target / q.sigma_hi, target / q.sigma_lo
        q2 = replace(q, length=nxt.length)
        playable: dict[int, bool] = {}
        out = []
        for c, b, ch, n in cands:
            if b != bi:
                continue
            last = ch[-1][0]
            if last not in playable:
                playable[last] = bool(self._motif_candidates(
                    tab, Beam(0.0, last, None, ()), motif, lo, hi, target, q2, None))
            out.append((c if playable[last] else c + W_MOTIF, b, ch, n))
        return out

    def _motif_candidates(self, tab: GraphTables, beam: Beam, motif: tuple, lo: float,
                          hi: float, target: float, q: FillQuery, pool
                          ) -> list[tuple[float, tuple, int]]:
        """Chains playing the motif in this set from ``beam``: (cost, chain, frames).

        ``same``/``mirror``: the motif's segments (or their mirror images), when they
        follow the beam's last segment and fit the set; else, as ``vary`` does, chains
        keeping its big action. ``vary``: chains keeping the big action, each tiny action
        of the motif still played costing :data:`W_VARY`; the motif itself (all of it
        tiny actions reused) when no other tiny chain joins them.
        """
        mode = self.plan.repeats
        segs = tuple(d for d, _ in motif)
        if mode == "mirror":
            ms = self._mirrored(motif)
            segs = ms if ms is not None else segs

        def sig(n: float) -> float:
            d = math.log(target / n) / 0.1
            return q.w_sigma * d * d

        n_motif = sum(tab.frames[d] for d in segs)
        exact = self._link(tab, beam.last, segs)
        fits = exact is not None and lo <= n_motif <= hi
        if mode in ("same", "mirror") and fits:
            return [(sig(n_motif), exact, n_motif)]
        var = self._variations(tab, beam.last, tuple((d, -1) for d in segs), lo, hi, pool)
        out = []
        n_tiny = sum(1 for d in segs if not tab.big[d])
        for reused, chain, n in var:
            # vary: reuse is what it avoids; same/mirror: reuse is what it wants
            extra = reused if mode == "vary" else n_tiny - reused
            out.append((sig(n) + W_VARY * extra, chain, n))
        if mode == "vary" and fits and not any(r < n_tiny for r, _, _ in var):
            out.append((sig(n_motif) + W_VARY * n_tiny, exact, n_motif))
        out.sort(key=lambda x: x[0])
        return out[:8]


def filler_for(plan: StructuredPlan | None, index: int) -> Callable | None:
    """The filler of set ``index`` (None without a structured plan)."""
    return None if plan is None else StructuredFill(plan, index)
