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
from scipy.sparse.csgraph import connected_components, dijkstra

from ..errors import InputError, SearchError
from ..motion.style import MIRROR_SUFFIX, base_clip, clip_styles
from .beam import Beam, FillQuery, Uniforms, fill, misalignment
from .params import SearchParams
from .plan import BeatSet, plan_beat_sets
from .tables import GraphTables

__all__ = ["REPEATS", "SetRole", "StructuredPlan", "structured_sets", "style_pools",
           "mirror_map", "mirror_chain", "StructuredFill", "repeat_notes", "W_MOTIF", "W_VARY",
           "W_LATE", "W_ROUTE"]

#: The ``--repeats`` modes.
REPEATS = ("same", "mirror", "vary", "off")

#: Cost added to every chain of a repeated set that is not its motif (when the motif can
#: be played), and to a chain before a repeat that does not lead into it.
W_MOTIF = 10.0
#: Cost per tiny action of the motif played again by a ``vary`` repeat.
W_VARY = 3.0
#: Cost per motif segment skipped by a repeat that joins its motif late.
W_LATE = 1.0
#: Cost per hop to the next repeat's motif beyond what the sets left before it can play.
W_ROUTE = 1.0
#: Hops (segments) one beat set is taken to play at most, for that budget.
HOPS_PER_SET = 2
#: Cost per hop to the next repeat's motif within that budget (a pull towards it).
W_PULL = 0.5
#: Beat sets ahead of a repeat that are steered towards its motif.
LOOKAHEAD = 8
#: Segments of a connecting chain at most.
ROUTE_DEPTH = 5
#: Beat sets before a repeat over which routes into its motif are searched exactly.
JOINT_SETS = 3
#: Cost of a chain from whose end no route into the next repeat's motif was found.
W_MISS = 3.0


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
    graph: object = None

    def hops_to(self, tab: GraphTables, goals: tuple[int, ...]) -> np.ndarray:
        """Per segment, the fewest edges to one of ``goals`` (1: a direct edge; 0 for a
        goal; inf: none), cached per goal set (shortest paths over the reversed edges)."""
        cache = self.__dict__.setdefault("_hops", {})
        key = tuple(sorted(goals))
        hit = cache.get(key)
        if hit is None:
            rev = self.__dict__.get("_rev")
            if rev is None:
                src = [s for s in range(tab.n) for _d, _e in tab.succ[s]]
                dst = [d for s in range(tab.n) for d, _e in tab.succ[s]]
                rev = self.__dict__["_rev"] = csr_matrix(
                    (np.ones(len(src)), (dst, src)), shape=(tab.n, tab.n))
            hit = dijkstra(rev, indices=list(key), unweighted=True, min_only=True)
            if len(cache) > 4096:
                cache.clear()
            cache[key] = hit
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


def _copy_repeats(spans: list[tuple[int, int]], sections: list[tuple[int, int, str]],
                  cuts: list[int], times: np.ndarray, plan_span: Callable,
                  min_seconds: float) -> list[tuple[int, int]]:
    """The beat sets with each repeated section planned as its first occurrence.

    Over the overlap of a repeat with its first occurrence, the repeat's sets take the
    first occurrence's offsets and sizes (so that each set of the motif is played again
    by one set of the repeat, warped to its beats), as long as a set crosses none of the
    repeat's phrase boundaries and stays playable; the rest is planned phrase by phrase.
    A section whose sets cross its own boundaries keeps its plan.
    """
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
        inner = [c for c in cuts if ra < c < rb]
        copy: list[tuple[int, int]] = []
        for a0, b0 in first:
            a, b = ra + a0 - sa, ra + b0 - sa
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
        out = sorted([s for s in out if not ra <= s[0] < rb] + copy + rest)
    return out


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
    sec_start_beat = []
    for s in structure.sections:
        sec_start_beat.append(int(np.argmin(np.abs(times - s.start))))
    sections = []
    for i, s in enumerate(structure.sections):
        a = sec_start_beat[i]
        b = sec_start_beat[i + 1] if i + 1 < len(sec_start_beat) else len(times) - 1
        sections.append((a, b, s.label))
    if p.repeats != "off":
        spans = _copy_repeats(spans, sections, cuts, times, lambda x, y: _plan_span(
            times, x, y, set_seconds, downbeats, sizes, p.switch_penalty, min_seconds),
            min_seconds)
    z = _bar_intensity(spans, times, structure)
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
                          entries=entries, graph=graph)


# --------------------------------------------------------------------------- the search


def _history(beam: Beam, back: int) -> tuple | None:
    """The chain ``back`` sets before the beam's last (0: its last chain)."""
    if back < 0:
        return None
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


def _routes(tab: GraphTables, start: int, goals: dict[int, tuple], lo: float, hi: float,
            allowed, hops: np.ndarray, depth: int = ROUTE_DEPTH, tiny_only: bool = False,
            limit: int = 96) -> list[tuple[tuple, int]]:
    """Connecting chains from segment ``start`` into one of ``goals``.

    Parameters
    ----------
    tab : GraphTables
    start : int
        The segment played last.
    goals : dict
        Goal segment -> its tail: the chain ``((goal, edge), ...)`` played after the
        connector (its first edge is replaced by the connector's), or ``()`` when the
        goal is played by the next set (the connector must then end on a predecessor of
        the goal).
    lo, hi : float
        Frames the whole chain (connector and tail) must have.
    allowed : frozenset or None
        Segments the connector may play.
    hops : ndarray
        Per segment, the fewest edges to a goal (1: a direct edge).
    depth : int
        Segments of the connector at most.
    tiny_only : bool
        The connector plays no big action (else at most one big action in the chain).
    limit : int
        Chains returned at most.

    Returns
    -------
    list of (chain, frames)
        Chains ``((segment, edge), ...)``, connector then tail.
    """
    tails = {g: (t, sum(tab.frames[d] for d, _ in t), sum(tab.big[d] for d, _ in t))
             for g, t in goals.items()}
    out: list[tuple[tuple, int]] = []
    stack: list[tuple[tuple, int, int, int]] = [((), 0, start, 0)]
    while stack and len(out) < limit:
        chain, n, cur, nbig = stack.pop()
        if cur >= 0:
            for g, (tail, tn, tb) in tails.items():
                e = tab.edge_of.get((cur, g))
                if e is None or nbig + tb > 1 or not (chain or tail):
                    continue
                total = n + tn
                if lo <= total <= hi:
                    out.append((chain + (((g, e),) + tail[1:] if tail else ()), total))
        if len(chain) >= depth or cur < 0:
            continue
        left = depth - len(chain)
        for d, e in tab.succ[cur]:
            if allowed is not None and d not in allowed:
                continue
            m = n + tab.frames[d]
            if m > hi or hops[d] > left:
                continue
            b = nbig + tab.big[d]
            if b > (0 if tiny_only else 1):
                continue
            stack.append((chain + ((d, e),), m, d, b))
    return out


def _joint_routes(tab: GraphTables, start: int, windows: list[tuple[float, float]], goal: int,
                  allowed, hops: np.ndarray, *, depth: int = ROUTE_DEPTH, limit: int = 24,
                  budget: int = 4000) -> list[tuple[tuple, ...]]:
    """Chains for several consecutive beat sets, from ``start`` to a predecessor of ``goal``.

    Parameters
    ----------
    tab : GraphTables
    start : int
        The segment played last.
    windows : list of (float, float)
        Per set, the frames its chain may have (lo, hi).
    goal : int
        The segment the set after the last window starts with.
    allowed : frozenset or None
    hops : ndarray
        Per segment, the fewest edges to ``goal``.
    depth : int
        Segments per set at most.
    limit, budget : int
        Routes returned, and partial routes tried, at most.

    Returns
    -------
    list of tuple
        Per route, one chain ``((segment, edge), ...)`` per window; at most one big
        action per chain. Empty when none is found (within ``budget``).
    """
    out: list[tuple[tuple, ...]] = []
    k_last = len(windows) - 1
    stack: list[tuple[int, tuple, tuple, int, int, int]] = [(0, (), (), 0, start, 0)]
    tried = 0
    while stack and len(out) < limit and tried < budget:
        k, done, chain, n, cur, nbig = stack.pop()
        tried += 1
        lo, hi = windows[k]
        if chain and n >= lo:
            if k < k_last:
                stack.append((k + 1, done + (chain,), (), 0, cur, 0))
            elif (cur, goal) in tab.edge_of:
                out.append(done + (chain,))
        if len(chain) >= depth:
            continue
        left = (k_last - k) * depth + depth - len(chain)
        for d, e in tab.succ[cur]:
            if allowed is not None and d not in allowed:
                continue
            m = n + tab.frames[d]
            if m > hi or hops[d] > left:
                continue
            b = nbig + tab.big[d]
            if b > 1:
                continue
            stack.append((k, done, chain + ((d, e),), m, d, b))
    return out


def _price(tab: GraphTables, chain: tuple, n: int, q: FillQuery, p: SearchParams) -> float:
    """A chain's cost as :func:`~dancegraph.synth.beam.expand` and
    :func:`~dancegraph.synth.beam.rank_completions` price it (σ, transitions,
    intensity, beat alignment; no repeat term: a repeat is what is asked)."""
    target = q.length * tab.fps
    d = math.log(target / n) / 0.1
    big = any(tab.big[s] for s, _ in chain)
    c = (q.w_sigma * d * d + p.w_transition * sum(tab.trans[s] for s, _ in chain)
         + p.w_intensity * ((1.0 - q.intensity) if big else q.intensity))
    if q.rel_beats and p.w_beat:
        rel = q.rel_beats
        c += p.w_beat * misalignment(chain, tab.frames, tab.minima, q.length / n, rel,
                                     rel[1:-1], 1.0 / (2.0 * p.beat_width ** 2))
    return c


class StructuredFill:
    """The search's filler of one beat set under the structure's constraints.

    Called as :func:`~dancegraph.synth.beam.fill` is (``(tab, beams, q, p, u)``) for set
    ``index``. For each beam path:

    * a repeated set adds the motif's chain of its first occurrence (``same``), its
      mirror image (``mirror``) or variations keeping its big action (``vary``) as
      candidates, every other candidate :data:`W_MOTIF` dearer. When the motif does not
      follow the path's last segment, ``same``/``mirror`` join it late (a connector
      into a later segment of the motif's chain, :data:`W_LATE` per segment skipped);
      ``vary`` falls back to them when no other tiny chain joins the big action.
    * the sets before a repeat steer towards its motif: every candidate costs
      :data:`W_ROUTE` per hop to the motif's first segment beyond what the sets left can
      play (:data:`HOPS_PER_SET` each), and the set just before it adds connectors
      ending on a predecessor of that segment.
    """

    def __init__(self, plan: StructuredPlan, index: int) -> None:
        self.plan = plan
        self.i = index
        self.role = plan.roles[index]
        nxt = index + 1
        self.next_role = plan.roles[nxt] if nxt < len(plan.roles) else None
        self.relaxed = False
        #: the repeated sets ahead (within LOOKAHEAD) whose motif this set steers towards
        self.upcoming = [j for j in range(index + 1, min(len(plan.roles), index + 1 + LOOKAHEAD))
                         if plan.roles[j].motif is not None and j not in plan.free]
        self.ahead = self.upcoming[0] if self.upcoming else None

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

    # the motif of a beam path
    def _motif_segments(self, beam: Beam, j: int) -> tuple | None:
        """The segments set ``j`` repeats on beam path ``beam`` (mirrored for
        ``mirror``), or None (not a repeat, or its first occurrence not yet played)."""
        src = self.plan.roles[j].motif
        if src is None or src >= self.i:
            return None
        chain = _history(beam, self.i - 1 - src)
        if not chain:
            return None
        segs = tuple(d for d, _ in chain)
        if self.plan.repeats == "mirror":
            key = ("mirror", segs)
            cache = self.plan.__dict__.setdefault("_mirrored", {})
            if key not in cache:
                cache[key] = mirror_chain(self.plan.graph, segs, self.plan.mirror or {})
            segs = cache[key] or segs
        return segs

    def _goals(self, tab: GraphTables, beam: Beam) -> list[tuple[int, int, int]]:
        """Where the sets before a repeat steer beam path ``beam``: per repeated set
        ahead, ``(set, segment, slack)``: the segment its motif starts with (``vary``:
        its big action, with 2 hops of slack for the tiny actions before it)."""
        out = []
        for j in self.upcoming:
            segs = self._motif_segments(beam, j)
            if not segs:
                continue
            if self.plan.repeats == "vary":
                bigs = [d for d in segs if tab.big[d]]
                if bigs:
                    out.append((j, bigs[0], 2))
            else:
                out.append((j, segs[0], 0))
        return out

    def _windows(self, tab: GraphTables, q: FillQuery, k0: int, k1: int
                 ) -> list[tuple[float, float]]:
        """Frames (lo, hi) a chain may have in each of the sets ``k0 .. k1 - 1``."""
        out = []
        for s in self.plan.sets[k0:k1]:
            t = s.length * tab.fps
            out.append((t / q.sigma_hi, t / q.sigma_lo))
        return out

    def _joint(self, tab: GraphTables, q: FillQuery, last: int, k0: int, j: int, g: int,
               allowed) -> list[tuple[tuple, ...]]:
        """:func:`_joint_routes` from ``last`` through sets ``k0 .. j - 1`` to a
        predecessor of ``g`` (cached on the plan)."""
        cache = self.plan.__dict__.setdefault("_joint", {})
        key = (last, k0, j, g, id(allowed))
        hit = cache.get(key)
        if hit is None:
            if k0 >= j:
                hit = [()] if (last, g) in tab.edge_of else []
            else:
                hit = _joint_routes(tab, last, self._windows(tab, q, k0, j), g, allowed,
                                    self.plan.hops_to(tab, (g,)))
            if len(cache) > 200_000:
                cache.clear()
            cache[key] = hit
        return hit

    def _route_cost(self, tab: GraphTables, q: FillQuery, goals: list[tuple[int, int, int]],
                    last: int, allowed) -> float:
        """The cheapest way on from ``last`` (this set's chain's end) to a repeat's motif
        ahead: nothing when the sets before it can reach the motif's first segment
        (checked for repeats up to :data:`JOINT_SETS` sets ahead), else :data:`W_MISS`
        plus :data:`W_ROUTE` per hop beyond what they can play (:data:`HOPS_PER_SET`
        each), with :data:`W_PULL` per hop within it; :data:`W_LATE` per repeated set
        skipped on the way."""
        best = math.inf
        skipped = 0
        for j, g, extra in goals:
            h = float(self.plan.hops_to(tab, (g,))[last])
            slack = HOPS_PER_SET * (j - self.i - 1)
            if j - self.i - 1 <= JOINT_SETS and self._joint(tab, q, last, self.i + 1, j, g,
                                                            allowed):
                c = 0.0
            else:
                over = h - 1 - slack - extra
                c = (W_MISS + W_PULL * min(max(h - 1 - extra, 0.0), slack)
                     + W_ROUTE * min(max(over, 0.0), 2.0 * W_MOTIF))
            best = min(best, c + W_LATE * skipped)
            skipped += 1
            if best == 0.0:
                break
        return 0.0 if best == math.inf else best

    def __call__(self, tab: GraphTables, beams: list[Beam], q: FillQuery, p: SearchParams,
                 u: Uniforms) -> list:
        role, plan = self.role, self.plan
        cands = self._fill_styled(tab, beams, q, p, u)
        nxt = self.next_role
        if (nxt is not None and nxt.opening and nxt.style != role.style
                and nxt.style in plan.pools):
            cands = self._lead_into_style(tab, cands, plan.pools[nxt.style],
                                          plan.entries.get(nxt.style, frozenset()))
        if self.i in plan.free or plan.repeats == "off" or (
                role.motif is None and self.ahead is None):
            return cands
        target = q.length * tab.fps
        lo, hi = target / q.sigma_hi, target / q.sigma_lo
        extra: list = []
        penal: dict[int, tuple[float, set]] = {}
        goals: dict[int, list] = {}
        for bi, beam in enumerate(beams):
            allowed = self._allowed(beam)
            goals[bi] = self._goals(tab, beam)
            if role.motif is not None:
                segs = self._motif_segments(beam, self.i)
                if segs:
                    tiny = {d for d in segs if not tab.big[d] and not tab.trans[d]}
                    found = self._motif_candidates(tab, beam, segs, lo, hi, q, p, allowed)
                    if found:
                        penal[bi] = (W_MOTIF, tiny if plan.repeats == "vary" else set())
                        extra.extend((beam.cost + c, bi, ch, n) for c, ch, n in found)
                    elif plan.repeats == "vary":
                        penal[bi] = (0.0, tiny)
            if beam.last >= 0:
                # routes into the motif of a repeat a few sets ahead: their first chain
                seen = set()
                for skipped, (j, g, _x) in enumerate(goals[bi]):
                    if j - self.i > JOINT_SETS + 1:
                        break
                    for route in self._joint(tab, q, beam.last, self.i, j, g, allowed):
                        ch = route[0]
                        if ch in seen:
                            continue
                        seen.add(ch)
                        n = sum(tab.frames[d] for d, _ in ch)
                        c = _price(tab, ch, n, q, p) + W_LATE * skipped
                        if bi in penal:
                            w, tiny = penal[bi]
                            c += w + W_VARY * sum(1 for d, _ in ch if d in tiny)
                        extra.append((beam.cost + c, bi, ch, n))
        out = []
        for c, bi, ch, n in cands:
            if bi in penal:
                w, tiny = penal[bi]
                c += w + W_VARY * sum(1 for d, _ in ch if d in tiny)
            out.append((c, bi, ch, n))
        out += extra
        if not self.upcoming:
            return out
        # steer towards the motif of the repeats ahead
        memo: dict[tuple[int, int], float] = {}
        routed = []
        for c, bi, ch, n in out:
            key = (bi, ch[-1][0])
            if key not in memo:
                memo[key] = (self._route_cost(tab, q, goals[bi], ch[-1][0],
                                              self._allowed(beams[bi])) if goals[bi] else 0.0)
            routed.append((c + memo[key], bi, ch, n))
        return routed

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

    def _motif_candidates(self, tab: GraphTables, beam: Beam, segs: tuple, lo: float,
                          hi: float, q: FillQuery, p: SearchParams, pool
                          ) -> list[tuple[float, tuple, int]]:
        """Chains playing the motif ``segs`` in this set from ``beam``: (cost, chain, frames).

        ``same``/``mirror``: the motif's segments when they follow the beam's last
        segment and fit the set; else joined late (a connector into its k-th segment,
        :data:`W_LATE` per segment skipped). ``vary``: chains keeping the big action,
        each tiny action of the motif still played costing :data:`W_VARY`; the motif
        itself as ``same`` plays it when no other tiny chain joins them.
        """
        mode = self.plan.repeats
        if mode == "vary":
            var = self._variations(tab, beam.last, segs, lo, hi, q, p, pool)
            n_tiny = sum(1 for d in segs if not tab.big[d] and not tab.trans[d])
            if any(r < n_tiny for r, _, _, _ in var):
                var.sort(key=lambda x: x[0])
                return [(c, ch, n) for c, ch, n, _ in var[:8]]
            fixed = self._same(tab, beam, segs, lo, hi, q, p, pool)
            return fixed or [(c, ch, n) for c, ch, n, _ in sorted(var)[:8]]
        return self._same(tab, beam, segs, lo, hi, q, p, pool)

    def _same(self, tab: GraphTables, beam: Beam, segs: tuple, lo: float, hi: float,
              q: FillQuery, p: SearchParams, pool) -> list[tuple[float, tuple, int]]:
        """The motif as is, or joined late (see :meth:`_motif_candidates`)."""
        n_motif = sum(tab.frames[d] for d in segs)
        exact = self._link(tab, beam.last, segs)
        if exact is not None and lo <= n_motif <= hi:
            return [(_price(tab, exact, n_motif, q, p), exact, n_motif)]
        if beam.last < 0 or len(segs) < 2:
            return []
        full = self._link(tab, -1, segs)
        if full is None:
            return []
        goals = {segs[k]: full[k:] for k in range(1, len(segs))}
        skipped = {segs[k]: k for k in range(len(segs) - 1, 0, -1)}
        hops = self.plan.hops_to(tab, tuple(goals))
        out = []
        for ch, n in _routes(tab, beam.last, goals, lo, hi, pool, hops, depth=3):
            k = len(segs) - sum(1 for d, _ in ch if d in skipped)
            out.append((_price(tab, ch, n, q, p) + W_LATE * max(k, 1), ch, n))
        out.sort(key=lambda x: x[0])
        return out[:8]

    @staticmethod
    def _link(tab: GraphTables, last: int, segs: tuple) -> tuple | None:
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

    def _variations(self, tab: GraphTables, last: int, segs: tuple, lo: float, hi: float,
                    q: FillQuery, p: SearchParams, allowed
                    ) -> list[tuple[float, tuple, int, int]]:
        """Chains keeping the motif's big action, the tiny ones before and after it
        replaced by other tiny chains: (cost, chain, frames, tiny actions reused)."""
        bigs = [d for d in segs if tab.big[d]]
        if not bigs or last < 0:
            return []
        b = bigs[0]
        tiny = {d for d in segs if not tab.big[d] and not tab.trans[d]}
        hops = self.plan.hops_to(tab, (b,))
        heads = _routes(tab, last, {b: ((b, -1),)}, 0, hi, allowed, hops, depth=4,
                         tiny_only=True)
        out = []
        for head, n1 in heads:
            for post, n3 in _paths(tab, b, 3, allowed, set(), hi - n1):
                n = n1 + n3
                if n < lo:
                    continue
                chain = head + post
                reused = sum(1 for d, _ in chain if d in tiny)
                out.append((_price(tab, chain, n, q, p) + W_VARY * reused, chain, n, reused))
                if len(out) > 400:
                    return out
        return out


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
        exact = kept = fallback = 0
        for i in idx:
            a = per_set.get(plan.roles[i].motif, [])
            if plan.repeats == "mirror":
                a = [m.get(d, d) for d in a]
            b = per_set.get(i, [])
            if a == b:
                exact += 1
            bigs = [d for d in a if tab.big[d]]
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
            text += (f", {kept} keep its big actions; {fallback} fall back to the motif as is "
                     "(repeats=same: no other tiny chain joins their big action)")
        notes.append(text)
    return notes


def filler_for(plan: StructuredPlan | None, index: int) -> Callable | None:
    """The filler of set ``index`` (None without a structured plan)."""
    return None if plan is None else StructuredFill(plan, index)
