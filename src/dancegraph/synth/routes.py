"""Chains that connect a structured dance's sets to the motif of a repeat ahead.

* :func:`beam_history` — the chain a beam played some sets back.
* :func:`tiny_chains` — short chains of tiny actions after a segment.
* :func:`connectors` — chains from a segment into one of several goals, within a frame
  window.
* :func:`joint_connectors` — chains for several consecutive sets at once, ending where
  the next set can start a goal.
* :func:`chain_cost` — a chain's cost as the beam search prices it.
* :func:`link_chain` — a list of segments as a chain entered from a given segment.
"""

from __future__ import annotations

import math

import numpy as np

from .beam import Beam, FillQuery, misalignment
from .params import SearchParams
from .tables import GraphTables

__all__ = ["ROUTE_DEPTH", "beam_history", "tiny_chains", "connectors", "joint_connectors",
           "chain_cost", "link_chain"]

#: Segments of a connecting chain at most.
ROUTE_DEPTH = 5


def beam_history(beam: Beam, back: int) -> tuple | None:
    """The chain ``back`` sets before the beam's last (0: its last chain)."""
    if back < 0:
        return None
    node = beam.node
    for _ in range(back):
        if node is None:
            return None
        node = node[0]
    return None if node is None else node[1]


def tiny_chains(tab: GraphTables, start: int, depth: int, allowed, avoid: set[int],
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


def connectors(tab: GraphTables, start: int, goals: dict[int, tuple], lo: float, hi: float,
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


def joint_connectors(tab: GraphTables, start: int, windows: list[tuple[float, float]], goal: int,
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


def chain_cost(tab: GraphTables, chain: tuple, n: int, q: FillQuery, p: SearchParams) -> float:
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


def link_chain(tab: GraphTables, last: int, segs: tuple) -> tuple | None:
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
