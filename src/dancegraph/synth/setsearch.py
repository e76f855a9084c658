"""The beam search over a dance's beat sets: :func:`search_path`.

One set at a time (:func:`~dancegraph.synth.beam.fill`, or a structured plan's per-set
filler), with its retry and one-set backtrack, the calm start (the lead-in) and the
settle (the tail); the beams that survive are unwound into
:class:`~dancegraph.synth.beam.SearchedPath` objects, cheapest first.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import SearchError
from .beam import Beam, FillQuery, SearchedPath, Uniforms, fill, lead_in, make_beam, select
from .params import SearchParams
from .plan import BeatSet
from .structured import StructuredFill, StructuredPlan
from .tables import GraphTables, graph_tables

__all__ = ["ParamsArg", "search_path"]

ParamsArg = SearchParams | Mapping[str, Any] | None
"""Search parameters as accepted by the API: an object, a mapping of overrides, or None."""


def _default_beat_times(sets: list[BeatSet]) -> np.ndarray:
    """Beat times known from the sets alone: their ends."""
    beat_times = np.zeros(max((s.stop for s in sets), default=0) + 1)
    for s in sets:
        beat_times[s.start], beat_times[s.stop] = s.t0, s.t1
    return beat_times


def _check_lengths(tab: GraphTables, sets: list[BeatSet], smin: float) -> None:
    """Refuse sets that no chain of any segments could fill, whatever the graph's edges.

    The shortest fill is the shortest segment played at the fastest rate,
    ``sigma_min · min_frames / fps`` seconds.
    """
    shortest = smin * tab.min_frames / tab.fps
    short = [i for i, s in enumerate(sets) if s.length < shortest - 1e-9]
    if short:
        shown = ", ".join(f"{i} (beats {sets[i].start}-{sets[i].stop}, {sets[i].length:.3f} s)"
                          for i in short[:8])
        more = f" and {len(short) - 8} more" if len(short) > 8 else ""
        raise SearchError(
            f"beat sets {shown}{more} are too short for the library: the shortest fill is "
            f"{shortest:.3f} s (the shortest segment, {tab.min_frames / tab.fps:.3f} s, played "
            f"at sigma_min={smin})")


def _fill_set(tab: GraphTables, beams: list[Beam], prev: tuple | None, i: int, s: BeatSet,
              q: FillQuery, p: SearchParams, u: Uniforms, fill=fill) -> tuple[list, list[Beam]]:
    """Candidates filling set ``i``: the beam's draw, else exhaustive, else a backtrack.

    The backtrack re-chooses the previous set's chains (``prev``: the candidates and
    the beam of set ``i - 1``) among those from whose end this set can be filled.
    ``fill`` is :func:`~dancegraph.synth.beam.fill` or a structured set's filler
    (:class:`~dancegraph.synth.structured.StructuredFill`).

    Returns
    -------
    cands : list
        :func:`~dancegraph.synth.beam.fill`'s candidates.
    beams : list of Beam
        The beam they extend (``beams``, or the backtrack's).

    Raises
    ------
    SearchError
        Nothing fills the set; the message names it and the σ window.
    """
    cands = fill(tab, beams, q, p, u)
    full = dataclasses.replace(q, exhaustive=True)
    if not cands and p.retry:
        cands = fill(tab, beams, full, p, u)
    if not cands and prev is not None and p.retry:
        prev_cands, prev_beams = prev
        alive: list[Beam] = []
        back = dataclasses.replace(full, starts=None)
        for cost, bi, chain, _n in sorted(prev_cands, key=lambda x: x[0]):
            b = make_beam(prev_beams[bi], cost, chain, p.repeat_window)
            if fill(tab, [b], back, p, u):
                alive.append(b)
                if len(alive) >= p.beam:
                    break
        if alive:
            beams = alive
            cands = fill(tab, beams, back, p, u)
    if not cands:
        lo, hi = s.length / q.sigma_hi, s.length / q.sigma_lo
        raise SearchError(
            f"beat set {i} (beats {s.start}-{s.stop}, {s.length:.2f} s) cannot be filled: "
            f"no chain of segments along the graph's edges from the {len(beams)} paths "
            f"searched has a natural length within {lo:.2f}-{hi:.2f} s "
            f"(sigma in [{q.sigma_lo}, {q.sigma_hi}]) with at most one big action; segments "
            f"last {tab.min_frames / tab.fps:.2f}-{tab.max_frames / tab.fps:.2f} s")
    return cands, beams


def _style_of(plan: StructuredPlan | None, seg: int, entering: bool = False
              ) -> frozenset | None:
    """The segments of the styles whose pool holds ``seg`` (with ``entering``, and the
    transitions entering those styles); None: any segment — no style pools, or ``seg`` is
    in none of them, as in a set filled from the whole graph."""
    if plan is None or not plan.pools:
        return None
    hit = [st for st, pool in plan.pools.items() if seg in pool]
    if not hit:
        return None
    return frozenset().union(*(plan.pools[st] | (plan.entries.get(st, frozenset())
                                                 if entering else frozenset())
                               for st in hit))


def _unwind(tab: GraphTables, beam: Beam, lead_seconds: float, settled: bool,
            p: SearchParams, u: Uniforms, plan: StructuredPlan | None = None) -> SearchedPath:
    """A complete beam path as its chains, with the calm start drawn before them (in the
    style of the first segment, or a transition entering it, as a section's first set may;
    none before a first segment that is itself such a transition).

    Returns
    -------
    SearchedPath
        With ``lead`` when ``lead_seconds >= lead_min`` and a calm start fits, and the
        last chain as ``settle`` when ``settled``.
    """
    chains: list[tuple] = []
    node = beam.node
    while node is not None:
        node, chain = node
        chains.append(chain)
    chains.reverse()
    lead = None
    if p.calm_ends and lead_seconds >= p.lead_min and chains:
        first = chains[0][0][0]
        allowed = _style_of(plan, first, entering=True)
        if allowed is None and plan is not None and plan.pools and tab.trans[first]:
            allowed = frozenset()      # a transition entering a style: nothing of it precedes
        lead = lead_in(tab, first, lead_seconds, p.lead_sigma_max, p.rank_bias, u, allowed)
        if lead:
            chains[0] = ((first, tab.edge_of[(lead[-1][0], first)]),) + chains[0][1:]
    settle = chains.pop() if settled else None
    return SearchedPath(chains=chains, lead=lead, settle=settle, cost=beam.cost)


def _search_sets(tab: GraphTables, sets: list[BeatSet], beat_times: np.ndarray,
                 plan: StructuredPlan | None, p: SearchParams, u: Uniforms, eq5: bool,
                 at: list[int]) -> list[Beam]:
    """The beam after filling every set (``at[0]``: the set being filled, for a caller
    that catches the SearchError)."""
    smin, smax = p.sigma_min, p.sigma_max
    beams = [Beam(0.0, -1, None, ())]
    prev: tuple[list, list[Beam]] | None = None
    for i, s in enumerate(sets):
        at[0] = i
        rel = tuple(float(t) - s.t0 for t in beat_times[s.start:s.stop + 1])
        q = FillQuery(s.length, smin, smax, s.intensity, p.w_sigma, rel_beats=rel,
                      starts=tab.all_starts if beams[0].last < 0 else None,
                      eq5=eq5, tolerance=p.tolerance)
        if plan is None:
            cands, beams = _fill_set(tab, beams, prev, i, s, q, p, u)
        else:
            filler = StructuredFill(plan, i)
            try:
                cands, beams = _fill_set(tab, beams, prev, i, s, q, p, u, filler)
            except SearchError:
                if not plan.pools:
                    raise
                filler.relaxed = True      # feasibility before style
                cands, beams = _fill_set(tab, beams, prev, i, s, q, p, u, filler)
                plan.notes.append(f"beat set {i} (beats {s.start}-{s.stop}): no chain of "
                                  f"{filler.role.style or 'its section' + chr(39) + 's'} "
                                  "style fills it; filled from the whole graph")
        prev = (cands, beams)
        beams = select(cands, beams, p.beam, p.repeat_window)
    return beams


def search_path(graph, sets: list[BeatSet], *, rng: np.random.Generator,
                lead_in: float = 0.0, tail: float = 0.0, beat_times: np.ndarray | None = None,
                n_paths: int = 1, params: ParamsArg = None, plan: StructuredPlan | None = None,
                **overrides: Any) -> list[SearchedPath]:
    """Beam search for the chains of segments that fill each beat set.

    A set of length L filled by segments of natural lengths sᵢ (every frame played,
    blends included) has the rescaling ratio ``σ = L / Σ sᵢ``, which must lie in
    ``[sigma_min, sigma_max]``, and the cost ::

        w_sigma · (log σ / 0.1)² + w_repeat · (segments used in the last repeat_window
        sets) + w_intensity · |z − big| + w_transition · (blended transitions)
        + w_beat · misalignment (kinematic beats [3]_ vs the set's beats, Gaussian of
        width beat_width)

    where ``big`` is 1 when the chain holds a big action (at most one per set) and z
    is the set's music intensity. The beam keeps the ``beam`` cheapest partial paths
    (at most half of them children of one path); chains are drawn by rank-biased
    randomisation (the r-th best with probability ∝ ``rank_bias ** r``). If no beam
    path fills a set the search retries exhaustively and then backtracks one set.

    Parameters
    ----------
    graph : MotionGraph
    sets : list of BeatSet
    rng : numpy.random.Generator
        The only source of randomness.
    lead_in, tail : float
        Seconds before the first beat (a calm start of tiny actions, σ up to
        ``lead_sigma_max``) and after the last beat (a settle), when ``>= lead_min``.
    beat_times : ndarray, optional
        All beat times (s), for the alignment term (default: the sets' ends only).
    n_paths : int
        How many of the cheapest complete paths to return.
    params : SearchParams or mapping, optional
        The search parameters (default: :class:`SearchParams`'s defaults).
    plan : StructuredPlan, optional
        The structure's roles of ``sets`` (:func:`~dancegraph.synth.structured.structured_sets`):
        styles, repeated motifs; the notes of a set whose style had to be relaxed go to
        its ``notes``.
    **overrides
        Fields of :class:`SearchParams` to override; an unknown name is an InputError.

    Returns
    -------
    list of SearchedPath
        Cheapest first; at most ``n_paths`` (at least one).

    Raises
    ------
    SearchError
        If some set cannot be filled within ``[sigma_min, sigma_max]``; the message
        names the sets and why.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> from dancegraph.synth.plan import plan_beat_sets
    >>> times = 0.5 + 0.5 * np.arange(9)
    >>> sets = [BeatSet(a, b, times[a], times[b])
    ...         for a, b in plan_beat_sets(times, set_seconds=1.0)]
    >>> found = search_path(example_graph(), sets, rng=np.random.default_rng(0),
    ...                     beat_times=times, n_paths=3)
    >>> len(found), len(found[0].chains) == len(sets)
    (3, True)
    >>> found[0].cost <= found[1].cost <= found[2].cost
    True
    """
    p = SearchParams.from_kwargs(params, **overrides)
    tab = graph_tables(graph)
    u = Uniforms(rng)
    if beat_times is None:
        beat_times = _default_beat_times(sets)
    smin = p.sigma_min
    eq5 = p.distortion == "eq5"
    if not eq5:     # eq5 keeps the chain of least distortion where none fits
        _check_lengths(tab, sets, smin)
    for attempt in range(4):
        at = [0]
        try:
            beams = _search_sets(tab, sets, beat_times, plan, p, u, eq5, at)
            break
        except SearchError:
            if plan is None or attempt == 3:
                raise
            # repeats and leads into them off around the set that failed, search again
            i = at[0]
            plan.free |= {i - 2, i - 1, i, i + 1}
            plan.notes.append(f"beat set {i}: the repeat's motif led the search into a dead "
                              "end; sets around it were searched freely")
    settled = False
    if p.calm_ends and tail >= p.lead_min:
        # the settle keeps to the style of each beam path's last segment
        keep = [_style_of(plan, b.last) for b in beams]
        union = None if any(k is None for k in keep) else frozenset().union(*keep)
        q = FillQuery(tail, 1.0, p.lead_sigma_max, 0.0, 0.02, tiny_only=True)
        cands = fill(tab, beams, dataclasses.replace(q, allowed=union), p, u)
        cands = [c for c in cands if keep[c[1]] is None or all(d in keep[c[1]] for d, _ in c[2])]
        if cands:
            beams = select(cands, beams, p.beam, p.repeat_window)
            settled = True
        elif plan is not None and plan.pools and fill(tab, beams, q, p, u):
            plan.notes.append(f"the {tail:.1f} s after the last beat: no chain of tiny actions "
                              "in the style fits them; the last pose is held")
    return [_unwind(tab, b, lead_in, settled, p, u, plan)
            for b in sorted(beams, key=lambda b: b.cost)[:max(1, int(n_paths))]]
