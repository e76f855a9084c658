"""Searching part of a plan again: beat sets re-filled between kept entries.

* :func:`search_run`: chains for a run of consecutive sets, from the last kept entry's
  successors and into the next kept one (a graph edge or a fresh blend).
* :func:`set_runs`: the runs of unpinned sets a time range touches.
* :func:`segment_styles`, :func:`style_tables`: the search restricted to one style.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import InputError, SearchError
from ..motion.style import clip_styles
from .beam import Beam, FillQuery, Uniforms, fill, lead_in, select
from .plan import BeatSet
from .plandata import Choreography, Entry
from .splice import describe, fresh_blend, fresh_blends, splice
from .tables import GraphTables, graph_tables

__all__ = ["search_run", "set_runs", "choose_option", "segment_styles", "style_tables"]


def segment_styles(graph) -> list[str | None]:
    """Per segment its clip's style tag (``graph.library["styles"]``, per clip, else the
    first tag :func:`dancegraph.motion.style.clip_styles` gives the clip), or None."""
    styles = graph.library.get("styles") if isinstance(graph.library, dict) else None
    if not styles:
        tags = clip_styles(graph.clip_names, getattr(graph, "library", None))
        styles = [(tags.get(n) or (None,))[0] for n in graph.clip_names]
    if not any(styles):
        return [None] * len(graph.segments)
    return [styles[s.clip] if s.clip < len(styles) else None for s in graph.segments]


def style_tables(tab: GraphTables, graph, style: str | None) -> GraphTables:
    """``tab`` restricted to segments of ``style`` (transitions between them kept); cached
    on ``tab`` (the graph's tables, :func:`graph_tables`), since an edit searches its runs
    in one style many times."""
    if style is None:
        return tab
    cache = tab.__dict__.setdefault("_style_tables", {})
    hit = cache.get(style)
    if hit is None:
        hit = cache[style] = _restricted(tab, graph, style)
    return hit


def _restricted(tab: GraphTables, graph, style: str) -> GraphTables:
    tags = segment_styles(graph)
    known = sorted({t for t in tags if t})
    if not known:
        raise InputError(f"style {style!r}: the library's clips carry no style tags")
    if style not in known:
        raise InputError(f"unknown style {style!r}; the library has {', '.join(known)}")
    ok = [t == style or (graph.segments[i].transition
                         and tags[graph.segments[i].source] == style
                         and tags[graph.segments[i].target] == style)
          for i, t in enumerate(tags)]
    new = object.__new__(GraphTables)
    new.__dict__.update(tab.__dict__)
    new.__dict__.pop("_style_tables", None)          # the cache is the full tables' own
    new.succ = [[(d, e) for d, e in tab.succ[i] if ok[d]] for i in range(tab.n)]
    new.all_starts = [(i, -1) for i, _ in tab.all_starts if ok[i]]
    return new


def search_run(graph, plan: Choreography, sets: list[BeatSet], first_set: int,
                prev: Entry | None, nxt: Entry | None, *, seed: int, style: str | None,
                lead: bool, settle: bool, avoid: tuple[int, ...] = ()) -> list[list[Entry]]:
    """Chains for consecutive sets ``first_set ..``, from ``prev`` and into ``nxt``."""
    p = plan.search_params
    tab = style_tables(graph_tables(graph), graph, style)
    rng = np.random.default_rng(int(seed))
    u = Uniforms(rng)
    times = np.asarray(plan.beats, dtype=np.float64)
    start_last = -1 if prev is None else (prev.blend.target if prev.blend is not None
                                          else prev.segment)
    # The segments the range played count as recently used: a re-roll dances anew.
    recent = (tuple(avoid),) if avoid else ()
    if prev is not None and prev.blend is not None:
        beams = [Beam(0.0, -1, None, recent)]
        starts = [(prev.blend.target, -1)]
    else:
        beams = [Beam(0.0, start_last, None, recent)]
        starts = tab.all_starts if start_last < 0 else None
    target = None if nxt is None else (nxt.blend.source if nxt.blend is not None else nxt.segment)
    for k, s in enumerate(sets):
        rel = tuple(float(t) - s.t0 for t in times[s.start:s.stop + 1])
        q = FillQuery(s.length, p.sigma_min, p.sigma_max, s.intensity, p.w_sigma, rel_beats=rel,
                      starts=starts if beams[0].last < 0 else None)
        cands = fill(tab, beams, q, p, u)
        if not cands:
            cands = fill(tab, beams, dataclasses.replace(q, exhaustive=True), p, u)
        if not cands:
            what = describe(graph, start_last) if start_last >= 0 else "the start"
            raise SearchError(f"beat set {first_set + k} ({s.length:.2f} s) cannot be filled "
                              f"after {what}: no chain of segments within sigma "
                              f"[{p.sigma_min}, {p.sigma_max}]")
        last_set = k == len(sets) - 1
        if last_set and target is not None and not settle:
            joined = [c for c in cands if _joins(graph, tab, c[2][-1][0], target)]
            if not joined:
                full = fill(tab, beams, dataclasses.replace(q, exhaustive=True), p, u)
                joined = [c for c in full if _joins(graph, tab, c[2][-1][0], target)]
            if not joined:
                top = sorted(cands, key=lambda c: c[0])[:32]
                fbs = fresh_blends(graph, [c[2][-1][0] for c in top], target)
                joined = [(c[0] + p.w_transition + fb[1], c[1], c[2], c[3])
                          for c, fb in zip(top, fbs, strict=True) if fb is not None]
            if not joined:
                before = describe(graph, start_last) if start_last >= 0 else "the start"
                raise SearchError(
                    f"cannot join the new beat set {first_set + k} to the kept "
                    f"{describe(graph, target)}: no chain from {before} ends on a segment "
                    "with an edge or a fresh blend into it")
            cands = joined
        beams = select(cands, beams, p.beam, p.repeat_window)
    settle_chain = None
    if settle:
        tail = plan.duration - float(times[-1])
        if tail >= p.lead_min:
            cands = fill(tab, beams, FillQuery(tail, 1.0, p.lead_sigma_max, 0.0, 0.02,
                                               tiny_only=True), p, u)
            if cands:
                beams = select(cands, beams, p.beam, p.repeat_window)
                settle_chain = True
    return _complete_paths(graph, tab, plan, beams, sets, first_set, u, lead=lead,
                           settle=settle, settle_chain=settle_chain, target=target)


def _complete_paths(graph, tab: GraphTables, plan: Choreography, beams: list[Beam],
                    sets: list[BeatSet], first_set: int, u: Uniforms, *, lead: bool,
                    settle: bool, settle_chain: bool | None, target: int | None
                    ) -> list[list[Entry]]:
    """The cheapest few beam paths as entries: the calm start drawn before them when the
    run opens the dance, a fresh blend into ``target`` when the last segment has no edge
    to it, the settle after them (placements are left to :func:`splice`)."""
    p = plan.search_params
    times = np.asarray(plan.beats, dtype=np.float64)
    best = sorted(beams, key=lambda b: b.cost)[:8]
    options = []
    for b in best:
        chains = []
        node = b.node
        while node is not None:
            node, chain = node
            chains.append(chain)
        chains.reverse()
        entries = []
        sc = chains.pop() if settle_chain else None
        lead_chain = None
        if lead and float(times[0]) >= p.lead_min and chains:
            lead_chain = lead_in(tab, chains[0][0][0], float(times[0]), p.lead_sigma_max,
                                 p.rank_bias, u)
        if lead_chain:
            for d, _e in lead_chain:
                entries.append(Entry(d, -1, 0, 0, (0.0, 0.0, 0.0), 0))
        for k, ch in enumerate(chains):
            s = sets[k]
            for d, _e in ch:
                entries.append(Entry(d, first_set + k, s.start, s.stop, (0.0, 0.0, 0.0), 0))
        if target is not None and not settle and not _joins(graph, tab, entries[-1].segment,
                                                            target):
            fb = fresh_blend(graph, entries[-1].segment, target)
            if fb is None:
                continue
            last = entries[-1]
            entries.append(Entry(-1, last.set, last.beat_start, last.beat_end, (0.0, 0.0, 0.0),
                                 0, blend=fb[0]))
        if sc:
            n = len(times) - 1
            for d, _e in sc:
                entries.append(Entry(d, -1, n, n, (0.0, 0.0, 0.0), 0))
        options.append((b.cost, entries))
    if not options:
        raise SearchError(f"cannot join the new beat sets to the kept {describe(graph, target)}")
    return [o[1] for o in options]


def choose_option(plan: Choreography, graph, lo: int, hi: int, options: list[list[Entry]],
                  old: tuple[int, ...] | None = None) -> list[Entry]:
    """The option to splice in for entries ``lo:hi``: with ``old`` (a re-roll) one that
    plays other segments than ``old`` and as few of them as it can, then the one leaving
    the smallest placement offset at the next kept entry."""
    if old is None:
        return min(options, key=lambda o: _drift_size(plan, graph, lo, hi, o))
    fresh = [o for o in options if tuple(e.segment for e in o) != old]
    return min(fresh or options, key=lambda o: (_overlap(o, old),
                                                _drift_size(plan, graph, lo, hi, o)))


def _overlap(option: list[Entry], old: tuple[int, ...]) -> int:
    """How many of an option's regular segments the range played before (rounded to
    halves of the range, so that a small placement offset can still win)."""
    olds = set(old)
    n = sum(1 for e in option if e.segment in olds)
    return int(2 * n / max(1, len(option)))


def _joins(graph, tab: GraphTables, a: int, b: int) -> bool:
    return (a, b) in tab.edge_of


def _drift_size(plan: Choreography, graph, lo: int, hi: int, new: list[Entry]) -> float:
    try:
        out = splice(plan, graph, lo, hi, new)
    except SearchError:
        return math.inf
    d = out.entries[lo].drift
    if d is None:
        return 0.0
    return abs(d[0]) + math.hypot(d[1], d[2])


def set_runs(plan: Choreography, t0: float, t1: float) -> list[list[int]]:
    """Runs of consecutive, unpinned beat sets overlapping ``[t0, t1]``."""
    times = plan.beats
    pinned = {e.set for e in plan.entries if e.pinned and e.set >= 0}
    hit = [i for i, (a, b, _z) in enumerate(plan.sets)
           if times[b] > t0 and times[a] < t1 and i not in pinned]
    runs: list[list[int]] = []
    for i in hit:
        if runs and runs[-1][-1] == i - 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs
