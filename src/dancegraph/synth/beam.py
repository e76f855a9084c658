"""The beam search's steps: filling one beat set from every beam path.

* :class:`FillQuery`: what one set asks for (its length, σ window, intensity, beats).
* :func:`fill`: the candidate chains filling a set, from every beam path
  (:func:`expand` grows one partial chain by one segment, :func:`rank_completions`
  orders the chains that complete the set, with the beat-alignment term).
* :func:`select`: the next beam; :func:`lead_in`: the calm start.
* :func:`rank_biased`, :class:`Uniforms`: rank-biased randomisation from a seeded
  generator. :func:`misalignment`: kinematic beats against music beats.
* :class:`Beam`, :class:`SearchedPath`: a partial path, a complete one.

The cost model and the search's loop over the sets are described in
:mod:`dancegraph.synth.search`.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .params import SearchParams
from .tables import GraphTables

__all__ = ["Beam", "FillQuery", "SearchedPath", "Uniforms", "eq5_distortion", "expand", "fill",
           "lead_in",
           "make_beam", "misalignment", "rank_biased", "rank_completions", "select"]

#: A candidate chain: (total cost, beam index, chain of (segment, edge), frames).
Candidate = tuple[float, int, tuple, int]


class Uniforms:
    """Uniform draws from a Generator, fetched in blocks (deterministic per seed).

    Parameters
    ----------
    rng : numpy.random.Generator
    block : int
        Draws fetched at once.
    """

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self.rng = rng
        self.block = block
        self.buf = rng.random(block).tolist()
        self.i = 0

    def __call__(self) -> float:
        if self.i >= len(self.buf):
            self.buf = self.rng.random(self.block).tolist()
            self.i = 0
        u = self.buf[self.i]
        self.i += 1
        return u


def rank_biased(items: list, k: int, bias: float, u: Uniforms) -> list:
    """Draw up to ``k`` of the ranked ``items`` without replacement, P(rank r) ∝ bias**r.

    Parameters
    ----------
    items : list
        Best first.
    k : int
        Draws.
    bias : float
        In (0, 1]; 1 draws uniformly.
    u : Uniforms

    Returns
    -------
    list
        ``items`` itself when it holds at most ``k`` items, else the draws in order.

    Examples
    --------
    >>> u = Uniforms(np.random.default_rng(0))
    >>> draws = [rank_biased(list("abcd"), 1, 0.5, u)[0] for _ in range(1000)]
    >>> draws.count("a") > draws.count("b") > draws.count("c") > draws.count("d")
    True
    >>> sorted(rank_biased(list("abcd"), 4, 1.0, u))     # without replacement
    ['a', 'b', 'c', 'd']
    """
    if len(items) <= k:
        return items
    pool = list(items)
    out = []
    if bias >= 1.0:
        for _ in range(k):
            out.append(pool.pop(min(len(pool) - 1, int(u() * len(pool)))))
        return out
    lb = math.log(bias)
    for _ in range(k):
        n = len(pool)
        # Inverse CDF of the geometric distribution truncated to n ranks.
        x = 1.0 - u() * (1.0 - bias ** n)
        r = min(n - 1, int(math.log(max(x, 1e-300)) / lb))
        out.append(pool.pop(r))
    return out


@dataclass
class Beam:
    """A partial path of the beam: its cost and the chains of the sets filled so far."""

    cost: float
    last: int                      # last segment played (-1: before the start)
    node: tuple | None             # linked list (parent node, chain) of filled sets
    recent: tuple                  # chains of the last few sets (tuples of segment ids)


@dataclass(frozen=True)
class SearchedPath:
    """A complete path of the search.

    Attributes
    ----------
    chains : list of tuple
        Per beat set, the chain ``((segment, edge), ...)``; ``edge`` is the graph edge
        entering the segment (-1 for the very first segment of the dance).
    lead, settle : tuple or None
        The chains of the calm start and of the settle, when played.
    cost : float
        The path's total cost (the settle included).
    """

    chains: list[tuple]
    lead: tuple | None = None
    settle: tuple | None = None
    cost: float = 0.0


@dataclass(frozen=True)
class FillQuery:
    """One beat set as the search asks to fill it.

    Attributes
    ----------
    length : float
        Seconds to fill.
    sigma_lo, sigma_hi : float
        The σ window of the whole chain.
    intensity : float
        The set's music intensity z in [0, 1].
    w_sigma : float
        Weight of the distortion term.
    rel_beats : tuple of float
        The set's beat times from its start (both ends), for the alignment term;
        empty: no alignment term.
    tiny_only : bool
        Refuse big actions (the settle).
    starts : list of (int, int), optional
        First segments to draw from when a beam path has not started yet.
    exhaustive : bool
        Keep every candidate (the retry after a set nothing filled).
    eq5 : bool
        The paper's distortion and loop (:attr:`SearchParams.distortion` ``"eq5"``).
    tolerance : float
        Its τ.
    allowed : frozenset of int, optional
        The only segments the chain may play (a style's part of the graph,
        :mod:`dancegraph.synth.structured`); None: any.
    """

    length: float
    sigma_lo: float
    sigma_hi: float
    intensity: float
    w_sigma: float
    rel_beats: tuple[float, ...] = ()
    tiny_only: bool = False
    starts: list | None = None
    exhaustive: bool = False
    eq5: bool = False
    tolerance: float = 0.0
    allowed: frozenset | None = None


class _Limits(NamedTuple):
    """The per-query constants of :func:`fill`."""

    target: float          # frames to fill at σ = 1
    lo: float              # fewest frames a chain may have
    hi: float              # most frames
    branch: int            # draws per partial chain
    cap: int               # partial chains kept per beam path and step
    shortlist: int         # completions scored for beat alignment
    w_beat: float
    inv2w: float


def _limits(tab: GraphTables, q: FillQuery, p: SearchParams) -> _Limits:
    target = q.length * tab.fps
    branch = 10 ** 6 if q.exhaustive else p.branch
    # eq5: under the threshold iff sigma_max·Σs >= (1 − τ)·L and sigma_min·Σs <= (1 + τ)·L
    lo = target * (1.0 - q.tolerance) / q.sigma_hi if q.eq5 else target / q.sigma_hi
    hi = target * (1.0 + q.tolerance) / q.sigma_lo if q.eq5 else target / q.sigma_lo
    return _Limits(target=target, lo=lo, hi=hi,
                   branch=branch, cap=64 if q.exhaustive else p.frontier,
                   shortlist=10 ** 6 if q.exhaustive else 2 * branch,
                   w_beat=p.w_beat if q.rel_beats else 0.0,
                   inv2w=1.0 / (2.0 * p.beat_width ** 2))


def fill(tab: GraphTables, beams: list[Beam], q: FillQuery, p: SearchParams,
         u: Uniforms) -> list[Candidate]:
    """Candidate chains filling one set, from every beam path.

    Each beam path grows partial chains one segment at a time (:func:`expand`), for at
    most ``p.max_chain`` segments; the chains that complete the set are ranked
    (:func:`rank_completions`) and ``branch`` of them drawn rank-biased; as many
    continuations are drawn; ``frontier`` partial chains survive each step.

    Parameters
    ----------
    tab : GraphTables
    beams : list of Beam
    q : FillQuery
    p : SearchParams
    u : Uniforms

    Returns
    -------
    list of (float, int, tuple, int)
        (total cost, beam index, chain of (segment, edge), frames).
    """
    lim = _limits(tab, q, p)
    bias = p.rank_bias
    out: list[Candidate] = []
    spare: list[Candidate] | None = [] if q.eq5 else None
    for bi, beam in enumerate(beams):
        recent: set[int] = set()
        for ch in beam.recent:
            recent.update(ch)
        frontier: list[tuple[float, int, bool, tuple]] = [(0.0, 0, False, ())]
        for _depth in range(p.max_chain):
            nxt = []
            for entry in frontier:
                comp, cont, k = expand(tab, beam, entry, recent, q, p, lim, u, spare, bi)
                if comp:
                    for total, n, link in rank_biased(rank_completions(tab, comp, q, lim), k,
                                                      bias, u):
                        out.append((beam.cost + total, bi, link, n))
                if cont:
                    cont.sort(key=lambda x: x[0])
                    nxt.extend(rank_biased(cont, k, bias, u))
            if not nxt:
                break
            nxt.sort(key=lambda x: x[0])
            frontier = nxt[:lim.cap]
    if not out and spare:
        # eq5: no chain under the threshold; each beam path keeps its least distortion.
        best: dict[int, Candidate] = {}
        for c in spare:
            if c[1] not in best or c[0] < best[c[1]][0]:
                best[c[1]] = c
        out = list(best.values())
    return out


def eq5_distortion(natural: float, length: float, sigma_lo: float, sigma_hi: float) -> float:
    """Equation 5 of the paper: ``(σ*·Σs − L)²`` in seconds², σ* = L/Σs clamped to the window.

    Parameters
    ----------
    natural : float
        Σs, the chain's natural length (s).
    length : float
        L, the set's length (s).
    sigma_lo, sigma_hi : float
        The σ window.

    Returns
    -------
    float

    Examples
    --------
    >>> eq5_distortion(1.0, 1.5, 0.5, 2.0), eq5_distortion(0.5, 1.5, 0.5, 2.0)
    (0.0, 0.25)
    """
    sig = min(max(length / natural, sigma_lo), sigma_hi)
    return (sig * natural - length) ** 2


def _first_options(pool: list, n_draws: int, u: Uniforms) -> list:
    """The dance's first segment: a uniform draw of a few candidates, so that different
    seeds start (and so dance) differently."""
    picks = {int(u() * len(pool)) for _ in range(min(len(pool), n_draws))}
    return [pool[j] for j in sorted(picks)]


def expand(tab: GraphTables, beam: Beam, entry: tuple, recent: set[int], q: FillQuery,
           p: SearchParams, lim: _Limits, u: Uniforms, spare: list | None = None,
           bi: int = 0) -> tuple[list, list, int]:
    """Grow one partial chain by each of its possible next segments.

    Parameters
    ----------
    tab : GraphTables
    beam : Beam
        The beam path the chain continues.
    entry : tuple
        The partial chain: (cost so far, frames, holds a big action, chain).
    recent : set of int
        Segments played in the beam path's last ``repeat_window`` sets.
    q, p, lim
        The query, the parameters and their per-query constants.
    u : Uniforms
    spare : list, optional
        With ``q.eq5``: receives ``(cost, bi, chain, frames)`` of the chains that end
        over the threshold (too long, or too short at ``max_chain`` segments), for
        :func:`fill`'s least-distortion fallback.
    bi : int
        The beam path's index, for ``spare``.

    Returns
    -------
    comp : list of (float, int, tuple)
        Chains that complete the set: (cost, frames, chain). With ``q.eq5`` these are
        the chains under the threshold, and they do not continue.
    cont : list of (float, int, bool, tuple)
        Chains that may continue, ranked by their cost so far plus the intensity term
        they head for (a loud set wants a big action within reach, a quiet one none)
        and a small jitter so that ties are fair.
    k : int
        How many of each to draw.
    """
    pc, cons, hb, chain = entry
    frames, big, trans, succ, hops = tab.frames, tab.big, tab.trans, tab.succ, tab.hops_to_big
    w_rep, w_int, w_tr, w_sigma = p.w_repeat, p.w_intensity, p.w_transition, q.w_sigma
    z, target, lo, hi = q.intensity, lim.target, lim.lo, lim.hi
    minf, max_chain, tiny_only = tab.min_frames, p.max_chain, q.tiny_only
    if chain:
        options = succ[chain[-1][0]]
    elif beam.last >= 0:
        options = succ[beam.last]
    else:
        options = _first_options(q.starts or [], 4 * p.beam, u)
    if q.allowed is not None:
        options = [o for o in options if o[0] in q.allowed]
    used = {c[0] for c in chain}
    comp = []
    cont = []
    if q.eq5:
        return _expand_eq5(tab, beam, entry, options, q, p, lim, u, spare, bi)
    for d, e in options:
        n = cons + frames[d]
        if n > hi:
            continue
        bd = big[d]
        if bd and (hb or tiny_only):
            continue
        c = pc
        if d in recent or d in used:
            c += w_rep
        if trans[d]:
            c += w_tr
        nb = hb or bd
        link = chain + ((d, e),)
        if n >= lo:
            dist = math.log(target / n) / 0.1
            total = c + w_sigma * dist * dist + w_int * ((1.0 - z) if nb else z)
            comp.append((total, n, link))
        if n + minf <= hi and len(link) < max_chain:
            if nb:
                h = w_int * (1.0 - z)
            else:
                h = w_int * (z * min(1.0, hops[d] / 3.0) + (1.0 - z) * 0.0)
            cont.append((c + h + 1e-3 * u(), n, nb, link))
    # From the virtual start every segment is a first option: draw more.
    k = lim.branch if (chain or beam.last >= 0) else max(lim.branch, 4 * p.beam)
    return comp, cont, k


def _expand_eq5(tab: GraphTables, beam: Beam, entry: tuple, options: list, q: FillQuery,
                p: SearchParams, lim: _Limits, u: Uniforms, spare: list | None,
                bi: int) -> tuple[list, list, int]:
    """:func:`expand` with the paper's distortion (equation 5) and loop.

    A chain under the threshold completes the set and stops; one still too short grows
    (ranked by its distortion, the paper's "keep the one with smallest distortion");
    one too long, or too short at ``max_chain`` segments, goes to ``spare``.
    """
    _rank, cons, hb, chain = entry      # a partial chain costs nothing: its rank is its distortion
    frames, big, fps = tab.frames, tab.big, tab.fps
    w_sigma, length, lo, hi = q.w_sigma, q.length, q.sigma_lo, q.sigma_hi
    comp, cont = [], []
    for d, e in options:
        if big[d] and (hb or q.tiny_only):
            continue
        n = cons + frames[d]
        link = chain + ((d, e),)
        dist = w_sigma * eq5_distortion(n / fps, length, lo, hi)
        if lim.lo <= n <= lim.hi:
            comp.append((dist, n, link))
        elif n < lim.lo and len(link) < p.max_chain:
            cont.append((dist + 1e-9 * u(), n, hb or big[d], link))
        elif spare is not None:
            spare.append((beam.cost + dist, bi, link, n))
    k = lim.branch if (chain or beam.last >= 0) else max(lim.branch, 4 * p.beam)
    return comp, cont, k


def rank_completions(tab: GraphTables, comp: list, q: FillQuery, lim: _Limits) -> list:
    """Completed chains, cheapest first, the beat-alignment term added to a shortlist.

    Parameters
    ----------
    tab : GraphTables
    comp : list of (float, int, tuple)
        (cost, frames, chain) from :func:`expand`; sorted in place.
    q : FillQuery
    lim : _Limits

    Returns
    -------
    list of (float, int, tuple)
        Sorted by cost; with the alignment term, only the ``shortlist`` otherwise
        cheapest chains.
    """
    comp.sort(key=lambda x: x[0])
    if not lim.w_beat:
        return comp
    frames, minima, rel = tab.frames, tab.minima, q.rel_beats
    inner, w_beat, inv2w = rel[1:-1], lim.w_beat, lim.inv2w
    comp = [(t + w_beat * misalignment(lk, frames, minima, q.length / n, rel, inner, inv2w),
             n, lk) for t, n, lk in comp[:lim.shortlist]]
    comp.sort(key=lambda x: x[0])
    return comp


def misalignment(chain: tuple, frames: list, minima: list, sec_per_frame: float,
                 beats: tuple, inner: tuple, inv2w: float) -> float:
    """Kinematic beats of a warped chain away from the set's beats, and vice versa.

    Each kinematic beat adds ``1 - exp(-d² / 2w²)`` for its distance d to the nearest
    beat of the set; each inner beat of the set adds the same for its nearest
    kinematic beat (1 when there is none).

    Parameters
    ----------
    chain : tuple of (int, int)
    frames, minima : list
        :class:`GraphTables` columns.
    sec_per_frame : float
        The chain's warp: seconds per natural frame.
    beats : tuple of float
        The set's beats from its start (sorted).
    inner : tuple of float
        Its inner beats.
    inv2w : float
        ``1 / (2 w²)``.

    Returns
    -------
    float
    """
    times: list[float] = []
    off = 0
    for d, _e in chain:
        mins = minima[d]
        if mins:
            times.extend((off + m) * sec_per_frame for m in mins)
        off += frames[d]
    pen = _miss_penalty(times, beats, inv2w)
    if inner:
        if not times:
            return pen + len(inner)
        pen += _miss_penalty(inner, times, inv2w)
    return pen


def _miss_penalty(points, refs, inv2w: float) -> float:
    """Sum over ``points`` of 1 - exp(-d²·inv2w), d the distance to the nearest of the
    sorted, non-empty ``refs`` (plain Python: called on short lists in the inner loop)."""
    exp = math.exp
    pen = 0.0
    n = len(refs)
    for x in points:
        i = bisect_left(refs, x)
        if i >= n:
            dm = x - refs[-1]
        elif i == 0:
            dm = refs[0] - x
        else:
            dm = min(refs[i] - x, x - refs[i - 1])
        pen += 1.0 - exp(-dm * dm * inv2w)
    return pen


def lead_in(tab: GraphTables, first: int, length: float, sigma_max: float, bias: float,
            u: Uniforms, allowed: frozenset | None = None) -> tuple | None:
    """The calm start: one or two tiny actions leading into segment ``first``.

    Searched backwards along the edges into ``first`` (its natural predecessor in
    its clip among them), so the start does not constrain the dance; the chain must
    play at σ in ``[1, sigma_max]`` over ``length`` seconds (never faster than
    captured). Chains are ranked by ``|log σ|`` and drawn rank-biased. With
    ``allowed`` (a style's segments) every segment of the chain is one of them.

    Returns
    -------
    tuple or None
        The chain ``((segment, edge), ...)`` (the first edge -1); None when nothing
        fits: the first pose is then held.
    """
    target = length * tab.fps
    lo, hi = target / sigma_max, target
    cands = []
    for p2, _e2 in tab.pred[first]:
        if tab.big[p2] or (allowed is not None and p2 not in allowed):
            continue
        n2 = tab.frames[p2]
        if lo <= n2 <= hi:
            cands.append((abs(math.log(target / n2)), ((p2, -1),)))
        for p1, e1 in tab.pred[p2]:
            n = n2 + tab.frames[p1]
            if not tab.big[p1] and lo <= n <= hi and (allowed is None or p1 in allowed):
                cands.append((abs(math.log(target / n)), ((p1, -1), (p2, e1))))
    if not cands:
        return None
    cands.sort(key=lambda c: (c[0], c[1]))
    return rank_biased(cands, 1, bias, u)[0][1]


def select(cands: list[Candidate], beams: list[Beam], n_keep: int, window: int) -> list[Beam]:
    """The next beam: the ``n_keep`` cheapest candidates, at most half from one parent.

    Parameters
    ----------
    cands : list
        From :func:`fill` (sorted in place).
    beams : list of Beam
        Their parents.
    n_keep : int
    window : int
        ``repeat_window``.

    Returns
    -------
    list of Beam
    """
    cands.sort(key=lambda x: x[0])
    per_parent: dict[int, int] = {}
    limit = max(1, (n_keep + 1) // 2)
    kept: list[Beam] = []
    spill = []
    for cost, bi, chain, _n in cands:
        if per_parent.get(bi, 0) >= limit:
            spill.append((cost, bi, chain))
            continue
        per_parent[bi] = per_parent.get(bi, 0) + 1
        kept.append(make_beam(beams[bi], cost, chain, window))
        if len(kept) == n_keep:
            return kept
    for cost, bi, chain in spill[: n_keep - len(kept)]:
        kept.append(make_beam(beams[bi], cost, chain, window))
    return kept


def make_beam(parent: Beam, cost: float, chain: tuple, window: int) -> Beam:
    """``parent`` extended by ``chain`` at total ``cost`` (remembering ``window`` sets)."""
    segs = tuple(c[0] for c in chain)
    recent = (parent.recent + (segs,))[-window:] if window > 0 else ()
    return Beam(cost, chain[-1][0], (parent.node, chain), recent)
