"""The beat sets of a structured dance and what each asks for (issue 12).

* :func:`structured_sets` — the beat sets planned phrase by phrase
  (:func:`~dancegraph.synth.plan.plan_beat_sets` inside each phrase, so no set crosses a
  phrase or section boundary; long sets start on downbeats; a 3-beat set is moved to its
  phrase's end; in 3/4, sets of 3 and 6 beats), each with its :class:`SetRole`: its
  section, whether it opens the section (it asks for a big action), the set of the
  section's first occurrence it repeats, its style; the sets' intensity is the rank of
  the music's energy per bar (:attr:`dancegraph.audio.structure.Structure.bar_energy`).
* :class:`StructuredPlan` — those sets, their roles, the style pools
  (:func:`~dancegraph.synth.pools.style_pools`) and the mirror map; its
  :meth:`StructuredPlan.hops_to` (fewest edges to a goal, optionally only through
  segments short enough for the sets between).
* :func:`chain_energy_rank` — a chain's motion energy as a rank among the graph's segments.
* :func:`repeat_notes` — report notes on how the repeats were played.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix, diags
from scipy.sparse.csgraph import dijkstra

from ..errors import InputError, SearchError
from ..motion.style import clip_styles
from .params import SearchParams
from .plan import BeatSet, on_downbeats, plan_beat_sets
from .pools import mirror_map, style_pools
from .tables import GraphTables

__all__ = ["SetRole", "StructuredPlan", "structured_sets", "chain_energy_rank", "repeat_notes",
           "library_styles", "check_styles"]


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
    energy : list of float
        Per set the rank in [0, 1] of the music energy its motion should have: its bars'
        rank (:func:`_bar_intensity`), for a set that a later section repeats the mean
        over it and its repeats (the motif is chosen once for all of them).
    fresh : FreshJoins or None
        The fresh blends ``vary``'s variations may play
        (:class:`~dancegraph.synth.fresh.FreshJoins`, made by the search's first repeat).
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
    graph: object = None
    energy: list[float] = field(default_factory=list)
    fresh: object = None

    def hops_to(self, tab: GraphTables, goals: tuple[int, ...], cap: float | None = None
                ) -> np.ndarray:
        """Per segment, the fewest edges to one of ``goals`` (1: a direct edge; 0 for a
        goal; inf: none), cached per goal set and cap (shortest paths over the reversed
        edges).

        With ``cap``, the path passes only through segments of at most ``cap`` frames (a
        longer segment fits no beat set the path is for; the segment it starts from and
        the goals may be longer): without it, a route through one long segment counts
        as short although no set can play it."""
        cache = self.__dict__.setdefault("_hops", {})
        key = (tuple(sorted(goals)), None if cap is None else int(cap))
        hit = cache.get(key)
        if hit is None:
            rev = self.__dict__.get("_rev")
            if rev is None:
                src = [s for s in range(tab.n) for _d, _e in tab.succ[s]]
                dst = [d for s in range(tab.n) for d, _e in tab.succ[s]]
                rev = self.__dict__["_rev"] = csr_matrix(
                    (np.ones(len(src)), (dst, src)), shape=(tab.n, tab.n))
            if cap is not None:
                # a reversed edge leaves segment d (the original edge enters it): keep
                # it only where d fits a set (or is a goal)
                keep = np.asarray(tab.frames[:tab.n], dtype=np.float64) <= int(cap)
                keep[list(key[0])] = True
                rev = (diags(keep.astype(np.float64)) @ rev).tocsr()
                rev.eliminate_zeros()
            hit = dijkstra(rev, indices=list(key[0]), unweighted=True, min_only=True)
            if len(cache) > 4096:
                cache.clear()
            cache[key] = hit
        fresh = self.fresh
        if fresh is not None and len(hit) < len(tab.frames):
            # fresh blends (virtual segments after the graph's): one hop before their target
            ext = [0.0 if v in key[0] else float(hit[fresh.target(v)]) + 1.0  # type: ignore
                   for v in range(len(hit), len(tab.frames))]
            hit = cache[key] = np.concatenate([hit, np.asarray(ext)])
        return hit

    def style_of(self, segment: int) -> str | None:
        """The style whose part of the graph holds ``segment`` (or enters it)."""
        for st, pool in self.pools.items():
            if segment in pool:
                return st
        for st, ent in self.entries.items():
            if segment in ent:
                return st
        return None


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


def _first_down(on_down: np.ndarray, a: int, b: int) -> int:
    """The first beat in ``[a, b)`` on a downbeat (``on_down``:
    :func:`~dancegraph.synth.plan.on_downbeats`), or ``a`` if none is."""
    k = np.flatnonzero(on_down[a:b])
    return a + int(k[0]) if len(k) else a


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


def _copy_repeats(spans: list[tuple[int, int]], sections: list[tuple[int, int, str]],
                  cuts: list[int], times: np.ndarray, plan_span: Callable,
                  min_seconds: float, anchors: list[int] | None = None
                  ) -> list[tuple[int, int]]:
    """The beat sets with each repeated section planned as its first occurrence.

    Over the overlap of a repeat with its first occurrence, the repeat's sets take the
    first occurrence's offsets and sizes (so that each set of the motif is played again
    by one set of the repeat, warped to its beats), as long as a set crosses none of the
    repeat's phrase boundaries and stays playable; the rest is planned phrase by phrase.
    A section whose sets cross its own boundaries keeps its plan. Offsets count from each
    section's ``anchors`` (its first bar line: a pickup before it is not part of the
    motif, and a repeat's own pickup is one set of its own); default the section starts.
    """
    anchors = anchors or [a for a, _, _ in sections]
    first_of: dict[str, int] = {}
    for i, (_, _, lab) in enumerate(sections):
        first_of.setdefault(lab, i)

    def inside(lst, a0, b0):
        own = [(a, b) for a, b in lst if a0 <= a < b0]
        ok = bool(own) and own[0][0] == a0 and own[-1][1] == b0
        return own if ok else None

    out = list(spans)
    for sec, (ra, rb, lab) in enumerate(sections):
        src = first_of[lab]
        if src == sec or inside(out, ra, rb) is None:
            continue
        sa, sb, _ = sections[src]
        first = inside(out, sa, sb)
        if first is None:
            continue
        fa, qa = anchors[src], anchors[sec]
        first = [(a0, b0) for a0, b0 in first if a0 >= fa]
        if not first or first[0][0] != fa:
            continue
        head = [(ra, qa)] if qa > ra else []
        if head and times[qa] - times[ra] < min_seconds - 1e-9:
            continue
        inner = [c for c in cuts if ra < c < rb]
        copy: list[tuple[int, int]] = []
        for a0, b0 in first:
            a, b = qa + a0 - fa, qa + b0 - fa
            if b > rb or any(a < c < b for c in inner) or times[b] - times[a] < min_seconds - 1e-9:
                break
            copy.append((a, b))
        if not copy:
            continue
        pts = [copy[-1][1]] + [c for c in inner if c > copy[-1][1]] + [rb]
        try:
            rest = [s for x, y in zip(pts[:-1], pts[1:], strict=False) if y > x
                    for s in plan_span(x, y)]
        except (InputError, SearchError):
            continue
        out = sorted([s for s in out if not ra <= s[0] < rb] + head + copy + rest)
    return out


def library_styles(graph, styles: dict[str, tuple[str, ...]] | None = None) -> list[str]:
    """The style tags a dance with ``graph`` can use, sorted: those of the clips that kept a
    segment in the pruned graph (:func:`~dancegraph.motion.style.clip_styles`, given or
    read from the graph's library)."""
    if styles is None:
        styles = clip_styles(graph.clip_names, getattr(graph, "library", None))
    present = {graph.clip_names[s.clip] for s in graph.segments if not s.transition}
    return sorted({t for name, tags in styles.items() if name in present for t in tags})


def check_styles(graph, wanted, have: list[str] | None = None) -> list[str]:
    """The wanted styles (``--style``), normalised; an unknown one is an InputError
    naming the library's styles, so a batch or a server can refuse before any work.
    ``have``: the library's styles when the caller has them (:func:`library_styles`).

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> try:
    ...     check_styles(example_graph(), ("nope",))
    ... except InputError as exc:
    ...     print(exc)
    unknown style 'nope': the library's styles are none (its clips carry no style tags)
    """
    names = [s.strip().lower() for s in (wanted or ()) if s.strip()]
    if have is None:
        have = library_styles(graph)
    unknown = [s for s in names if s not in have]
    if unknown:
        raise InputError(
            f"unknown style {unknown[0]!r}: the library's styles are "
            + (", ".join(have) if have else "none (its clips carry no style tags)"))
    return names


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
    on_down = on_downbeats(times, downbeats)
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
                # bars that do not fill the span: a pickup before its first bar line and
                # what is left after its last whole bar are one set each, the bars between
                # them sets of the meter's sizes
                d = _first_down(on_down, a, b) if sizes != tuple(p.set_sizes) else a
                d = d if d < a + min(sizes) else a
                e = d + (b - d) // min(sizes) * min(sizes)
                ends = [(x, y) for x, y in ((a, d), (e, b)) if y > x]
                if (ends and e > d and all(times[y] - times[x] >= min_seconds - 1e-9
                                           for x, y in ends)):
                    try:
                        spans += ([(a, d)] if d > a else []) + _plan_span(
                            times, d, e, set_seconds, downbeats, sizes, p.switch_penalty,
                            min_seconds) + ([(e, b)] if b > e else [])
                        break
                    except (InputError, SearchError):
                        pass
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
    sec_start_beat = []
    for s in structure.sections:
        sec_start_beat.append(int(np.argmin(np.abs(times - s.start))))
    sections = []
    for i, s in enumerate(structure.sections):
        a = sec_start_beat[i]
        b = sec_start_beat[i + 1] if i + 1 < len(sec_start_beat) else len(times) - 1
        sections.append((a, b, s.label))
    # each section's first bar line (a pickup before it is not part of a motif)
    anchors = []
    for a, b, _ in sections:
        d = _first_down(on_down, a, b)
        anchors.append(d if d - a < int(structure.meter or 4) else a)
    if p.repeats != "off":
        spans = _copy_repeats(spans, sections, cuts, times, lambda x, y: _plan_span(
            times, x, y, set_seconds, downbeats, sizes, p.switch_penalty, min_seconds),
            min_seconds, anchors)
    z = _bar_intensity(spans, times, structure)
    set_section = [int(np.clip(np.searchsorted(sec_start_beat, a, side="right") - 1, 0,
                               len(sections) - 1)) for a, _ in spans]

    # styles: the wanted ones (or all the library has), one per section label
    styles = clip_styles(graph.clip_names, getattr(graph, "library", None))
    have = library_styles(graph, styles)
    wanted = check_styles(graph, p.style, have)
    pools: dict[str, frozenset] = {}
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
        by_offset[(sec, a - anchors[sec], b - a)] = i
    roles = []
    for i, (a, b) in enumerate(spans):
        sec = set_section[i]
        lab = sections[sec][2]
        src = first_of[lab]
        motif = None
        if repeats != "off" and src != sec:
            motif = by_offset.get((src, a - anchors[sec], b - a))
        roles.append(SetRole(section=sec, opening=a == sections[sec][0], motif=motif,
                             style=label_style.get(lab)))
    want = [float(x) for x in z]
    copies: dict[int, list[float]] = {}
    for i, r in enumerate(roles):
        if r.motif is not None:
            copies.setdefault(r.motif, [float(z[r.motif])]).append(float(z[i]))
    for i, zs in copies.items():
        want[i] = float(np.mean(zs))
    sets = []
    for i, (a, b) in enumerate(spans):
        zi = 1.0 if roles[i].opening else float(z[i])
        sets.append(BeatSet(a, b, float(times[a]), float(times[b]), zi))
    entries = {st: frozenset(sg.index for sg in graph.segments
                             if sg.transition and sg.target in pool)
               for st, pool in pools.items()}
    return StructuredPlan(sets=sets, roles=roles, sections=sections, pools=pools,
                          styles=styles, mirror=mirror, repeats=repeats, notes=notes,
                          entries=entries, graph=graph, energy=want)


def _energy_ranks(plan: StructuredPlan, tab: GraphTables) -> tuple:
    """The graph's per-segment energies (mean joint speed, m/s) and, sorted, those of
    its regular segments (the scale a chain's energy is ranked on); cached on the plan."""
    hit = plan.__dict__.get("_energy_ranks")
    if hit is None:
        segs = plan.graph.segments  # type: ignore[attr-defined]
        e = [float(s.energy) for s in segs]
        ref = sorted(float(s.energy) for s in segs if not s.transition) or sorted(e)
        hit = plan.__dict__["_energy_ranks"] = (e, ref)
    return hit


def chain_energy_rank(ranks: tuple, frames: list, chain: tuple, n: int,
                      target: float) -> float:
    """Rank in [0, 1] of a chain's motion energy among the graph's regular segments.

    The chain's energy is the frame-weighted mean of its segments' mean joint speeds,
    scaled by the warp that fits its ``n`` natural frames to ``target`` frames (a chain
    played slower moves slower); its kinetic energy per second grows with the square of
    that speed, so both rank alike.

    Parameters
    ----------
    ranks : tuple
        :func:`_energy_ranks`: per-segment energies and the sorted reference ones.
    frames : list of int
        Natural frames per segment (:attr:`GraphTables.frames`).
    chain : tuple of (int, int)
    n : int
        The chain's natural frames.
    target : float
        Frames it is warped to.
    """
    e, ref = ranks
    if not chain or not ref:
        return 0.5
    tot = 0.0
    played = 0
    for d, _e in chain:
        tot += e[d] * frames[d]
        played += frames[d]
    speed = tot / max(played, 1) * (n / target if target > 0 else 1.0)
    return bisect_left(ref, speed) / len(ref)


def repeat_notes(plan: StructuredPlan, tab: GraphTables, played: list) -> list[str]:
    """Notes on how the repeats were played: per repeated section, the sets that play
    their motif exactly, late, or not at all, and ``vary``'s fallbacks to ``same``.

    Parameters
    ----------
    plan : StructuredPlan
    tab : GraphTables
    played : list
        The played segments (objects with ``segment`` and ``set``).

    Returns
    -------
    list of str
    """
    per_set: dict[int, list[int]] = {}
    for s in played:
        if s.set >= 0:
            per_set.setdefault(s.set, []).append(int(s.segment))
    if plan.repeats == "off":
        return []
    by_sec: dict[int, list[int]] = {}
    for i, r in enumerate(plan.roles):
        if r.motif is not None:
            by_sec.setdefault(r.section, []).append(i)
    notes = []
    m = plan.mirror or {}
    for sec, idx in by_sec.items():
        exact = kept = fallback = with_big = 0
        for i in idx:
            a = per_set.get(plan.roles[i].motif, [])
            if plan.repeats == "mirror":
                a = [m.get(d, d) for d in a]
            b = per_set.get(i, [])
            if a == b:
                exact += 1
            bigs = [d for d in a if tab.big[d]]
            with_big += bool(bigs)
            if bigs and all(d in b for d in bigs):
                kept += 1
            if plan.repeats == "vary" and a == b and any(
                    not tab.big[d] and not tab.trans[d] for d in a):
                fallback += 1
        label = plan.sections[sec][2]
        text = (f"section {sec} ({label}) repeats section "
                f"{plan.roles[plan.roles[idx[0]].motif].section}: {exact} of {len(idx)} "
                f"beat sets play the motif exactly")
        if plan.repeats == "vary":
            text += (f"; of the {with_big} whose motif holds a big action, {kept} keep it"
                     f"; {fallback} fall back to the motif as is "
                     "(as --repeats same would: no other tiny chain joins the big actions around "
                     "them)")
        notes.append(text)
    return notes
