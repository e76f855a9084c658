"""Choreography that follows the song's structure: bars, phrases, sections, repeats,
energy and style (issue 12; the default preset only).

* :func:`~dancegraph.synth.structplan.structured_sets` (in ``structplan``) — the beat
  sets planned phrase by phrase, each with its :class:`~dancegraph.synth.structplan.SetRole`.
* :func:`~dancegraph.synth.pools.style_pools`, :func:`~dancegraph.synth.pools.mirror_map`
  (in ``pools``) — the segments each style may play, and each segment's mirror image.
* :mod:`dancegraph.synth.routes` — connecting chains into the motif of a repeat ahead.
* :class:`StructuredFill` — the search's per-set filler: the style's segments only, and
  for a repeated set the motif of its first occurrence (``same``: the same chain;
  ``mirror``: its mirror image; ``vary``: its big action kept, the tiny ones around it
  replaced, joined by graph edges or fresh blends), cheaper than anything else the set
  could play.
* :func:`filler_for`; :func:`~dancegraph.synth.structplan.repeat_notes` and
  :func:`~dancegraph.synth.structplan.chain_energy_rank` (in ``structplan``) and
  :class:`~dancegraph.synth.pools.StyleRules` (in ``pools``, the filler's style half)
  are re-exported here.

When the goals pull against each other the order is: feasibility (a set the style cannot
fill is filled from the whole graph, with a note), style, repeats, the section's opening
big action, energy.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from . import mirrorfill
from .beam import Beam, FillQuery, Uniforms
from .fresh import VARY_DEPTH, FreshJoins, FreshRules
from .mirrorfill import MirrorRules
from .params import SearchParams
from .pools import StyleRules, mirror_chain, mirror_map, style_pools
from .routes import (
    ROUTE_DEPTH,
    beam_history,
    chain_cost,
    connectors,
    joint_connectors,
    link_chain,
    tiny_chains,
)
from .structplan import (
    SetRole,
    StructuredPlan,
    _energy_ranks,
    chain_energy_rank,
    repeat_notes,
    structured_sets,
)
from .tables import GraphTables

__all__ = ["REPEATS", "SetRole", "StructuredPlan", "structured_sets", "style_pools",
           "mirror_map", "mirror_chain", "StructuredFill", "repeat_notes", "W_MOTIF", "W_VARY",
           "W_ENERGY", "chain_energy_rank",
           "W_LATE", "W_SKIP", "W_ROUTE", "ROUTE_DEPTH", "LOOKAHEAD", "HORIZON"]

#: The ``--repeats`` modes.
REPEATS = ("same", "mirror", "vary", "off")

#: Cost added to every chain of a repeated set that is not its motif (when the motif can
#: be played), and to a chain before a repeat that does not lead into it.
W_MOTIF = 10.0
#: Cost per tiny action of the motif played again by a ``vary`` repeat.
W_VARY = 2.0
#: Cost per motif segment skipped by a repeat that joins its motif late.
W_LATE = 1.0
#: Cost per repeated set ahead whose motif a route skips (steering towards a later one),
#: for ``vary`` (whose big actions cannot be joined late inside a set, so a skipped set
#: loses its big action); the other modes take :data:`W_LATE`.
W_SKIP = 4.0
#: Cost per hop to the next repeat's motif beyond what the sets left before it can play.
W_ROUTE = 1.0
#: Hops (segments) one beat set is taken to play at most, for that budget.
HOPS_PER_SET = 2
#: Cost per hop to the next repeat's motif within that budget (a pull towards it).
W_PULL = 0.5
#: Beat sets ahead of a repeat that are steered towards its motif.
LOOKAHEAD = 8
#: Beat sets ahead of a repeat that are kept where they can still reach its motif (a
#: cost per hop the sets left cannot play, no pull): without it a section could wander,
#: beyond :data:`LOOKAHEAD`, into a part of the graph whose only ways out pass through
#: segments too long for its beat sets, and its repeat could not start.
HORIZON = 32
#: Beat sets before a repeat over which routes into its motif are searched exactly.
JOINT_SETS = 3
#: Cost of a chain from whose end no route into the next repeat's motif was found.
W_MISS = 3.0

#: Cost per unit of rank between a set's music energy and its chain's motion energy.
W_ENERGY = 4.0

#: Whether ``vary``'s variations may join by fresh blends (:mod:`dancegraph.synth.fresh`).
FRESH = True
class StructuredFill(StyleRules, FreshRules, MirrorRules):
    """The search's filler of one beat set under the structure's constraints.

    Called as :func:`~dancegraph.synth.beam.fill` is (``(tab, beams, q, p, u)``) for set
    ``index``. For each beam path:

    * style is a hard constraint, not a cost: every chain keeps to one of the styles
      the path may play (:meth:`styles`: the set's style, or at a section's first set
      any, later the one the section opened with); candidates that do not are dropped
      after every term is added (:meth:`_in_style`), so neither repeats nor energy can
      buy a style switch inside a section. Only a set no chain of the style fills is
      filled from the whole graph (feasibility first, with a note).
    * a repeated set adds the motif's chain of its first occurrence (``same``), its
      mirror image (``mirror``) or variations keeping its big action (``vary``) as
      candidates, every other candidate :data:`W_MOTIF` dearer (also on a path that
      cannot play the motif: missing a repeat is a cost of the path). When the motif does not
      follow the path's last segment, ``same``/``mirror`` join it late (a connector
      into a later segment of the motif's chain, :data:`W_LATE` per segment skipped);
      ``vary`` falls back to them when no other tiny chain joins the big actions (its
      own, and the next repeated set's). ``vary``'s tiny chains may join by *fresh
      blends* (:mod:`dancegraph.synth.fresh`: joins the graph does not hold, within its
      transition threshold, inside one style): into the kept big action, out of it or
      of the path's last segment into another tiny one, and at the set's end into the
      next repeated set's motif; only variations play them, and only those from whose
      end the next set can still be filled (:meth:`_next_fillable`). ``mirror`` may
      enter its mirrored motif by a fresh blend too
      (:mod:`dancegraph.synth.mirrorfill`, :class:`MirrorRules`): from the path's end into
      the motif, or closing the set before it.
    * the sets before a repeat steer towards its motif: every candidate costs
      :data:`W_ROUTE` per hop to the motif's first segment beyond what the sets left can
      play (:data:`HOPS_PER_SET` each; hops only through segments short enough for those
      sets), up to :data:`HORIZON` sets ahead, with a pull (:data:`W_PULL`, :data:`W_MISS`)
      within :data:`LOOKAHEAD`; the sets just before it add connectors ending on a
      predecessor of that segment.
    * every candidate costs :data:`W_ENERGY` per unit of rank between the set's music
      energy (:attr:`StructuredPlan.energy`) and the chain's motion energy
      (:func:`chain_energy_rank`): quiet sets prefer calm chains, loud ones vigorous.
    """

    def __init__(self, plan: StructuredPlan, index: int) -> None:
        self.plan = plan
        self.i = index
        self.role = plan.roles[index]
        nxt = index + 1
        self.next_role = plan.roles[nxt] if nxt < len(plan.roles) else None
        self.relaxed = False
        #: the repeated sets ahead (within LOOKAHEAD) whose motif this set steers towards
        self.upcoming = [j for j in range(index + 1, min(len(plan.roles), index + 1 + HORIZON))
                         if plan.roles[j].motif is not None and j not in plan.free]
        self.ahead = self.upcoming[0] if self.upcoming else None
        self._w_skip = W_SKIP if plan.repeats == "vary" else W_LATE
        self.w_late = W_LATE

    # the motif of a beam path
    def _motif_segments(self, beam: Beam, j: int) -> tuple | None:
        """The segments set ``j`` repeats on beam path ``beam`` (mirrored for
        ``mirror``), or None (not a repeat, or its first occurrence not yet played)."""
        src = self.plan.roles[j].motif
        if src is None or src >= self.i:
            return None
        chain = self._played(beam, src)
        if not chain:
            return None
        segs = tuple(d for d, _ in chain)
        if self.plan.repeats == "mirror":
            key = ("mirror", segs)
            cache = self.plan.__dict__.setdefault("_mirrored", {})
            if key not in cache:
                cache[key] = self._mirrored(segs)
            segs = cache[key] or segs
        return segs

    def _played(self, beam: Beam, src: int) -> tuple | None:
        """The chain beam path ``beam`` played in set ``src`` (``beam_history``), cached
        on the plan by node: a path's node for set ``src`` is its parent's, so each step
        of the search looks one node back instead of walking back to ``src``, which
        grows with the song (a repeat 20 minutes after its first occurrence)."""
        memo = self.plan.__dict__.setdefault("_played", {})
        node = beam.node
        hit = memo.get((id(node), src))
        if hit is not None and hit[0] is node:
            return hit[1]
        parent = None if node is None else node[0]
        up = memo.get((id(parent), src)) if self.i - 1 > src else None
        if up is not None and up[0] is parent:
            chain = up[1]
        else:
            chain = beam_history(beam, self.i - 1 - src)
        if len(memo) > 200_000:
            memo.clear()
        memo[(id(node), src)] = (node, chain)        # the node kept: its id stays its own
        return chain

    def _goals(self, tab: GraphTables, beam: Beam) -> list[tuple[int, int, int]]:
        """Where the sets before a repeat steer beam path ``beam``: per repeated set
        ahead, ``(set, segment, big)``: the segment its motif starts with, and for
        ``vary`` (only motifs with a big action) that big action (else -1). A path
        reaches such a repeat when it can play the motif from its first segment (as
        is: its big action kept) or, for ``vary``, when the repeat's set can still be
        filled with a chain keeping the big action (:meth:`_joins_next`); a path that
        merely ends on the big action's predecessor may leave the repeat too few frames
        to fill its set (a big action followed only by another big action, say)."""
        out = []
        for j in self.upcoming:
            segs = self._motif_segments(beam, j)
            if not segs:
                continue
            big = -1
            if self.plan.repeats == "vary":
                bigs = [d for d in segs if tab.big[d]]
                if not bigs:
                    continue
                big = bigs[0]
            out.append((j, segs[0], big))
        return out

    def _windows(self, tab: GraphTables, q: FillQuery, k0: int, k1: int
                 ) -> list[tuple[float, float]]:
        """Frames (lo, hi) a chain may have in each of the sets ``k0 .. k1 - 1``."""
        out = []
        for s in self.plan.sets[k0:k1]:
            t = s.length * tab.fps
            out.append((t / q.sigma_hi, t / q.sigma_lo))
        return out

    def _cap(self, tab: GraphTables, q: FillQuery, k0: int, k1: int) -> float | None:
        """The most frames one segment may have to be played in one of the sets
        ``k0 .. k1 - 1`` (None: no set), the cap of :meth:`StructuredPlan.hops_to`."""
        sets = self.plan.sets[max(k0, 0):k1]
        if not sets:
            return None
        return max(s.length for s in sets) * tab.fps / q.sigma_lo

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
                hit = joint_connectors(tab, last, self._windows(tab, q, k0, j), g, allowed,
                                       self.plan.hops_to(tab, (g,), self._cap(tab, q, k0, j)))
            if len(cache) > 200_000:
                cache.clear()
            cache[key] = hit
        return hit

    def _route_cost(self, tab: GraphTables, q: FillQuery, goals: list[tuple[int, int, int]],
                    last: int, allowed) -> float:
        """The cheapest way on from ``last`` (this set's chain's end) to a repeat's motif
        ahead: nothing when the sets before it can reach the motif's first segment, or
        for ``vary`` fill the repeat's set keeping its big action (checked for repeats up
        to :data:`JOINT_SETS` sets ahead), else :data:`W_MISS`
        plus :data:`W_ROUTE` per hop beyond what they can play (:data:`HOPS_PER_SET`
        each), with :data:`W_PULL` per hop within it; :data:`W_LATE` per repeated set
        skipped on the way. Beyond :data:`LOOKAHEAD` sets only the hops beyond what the
        sets left can play cost (no pull). Hops pass only through segments that fit the
        sets between (:meth:`_cap`)."""
        best = math.inf
        skipped = 0
        for j, g, big in goals:
            cap = self._cap(tab, q, self.i + 1, j + 1)
            h = float(self.plan.hops_to(tab, (g,), cap)[last])
            extra = 0.0
            if big >= 0:
                # 2 hops of slack for tiny actions before the big one
                hb = float(self.plan.hops_to(tab, (big,), cap)[last]) - 2.0
                if hb < h:
                    h, extra = hb + 2.0, 2.0
            slack = HOPS_PER_SET * (j - self.i - 1)
            over = h - 1 - slack - extra
            if j - self.i > LOOKAHEAD:
                c = W_ROUTE * min(max(over, 0.0), 2.0 * W_MOTIF)
            elif j - self.i - 1 <= JOINT_SETS and (
                    self._joint(tab, q, last, self.i + 1, j, g, allowed)
                    or (big >= 0 and self._joins_next(tab, q, last, (j, big), allowed))
                    or (j == self.i + 1 and self._enters_fresh(tab, last, g))):
                c = 0.0
            else:
                c = (W_MISS + W_PULL * min(max(h - 1 - extra, 0.0), slack)
                     + W_ROUTE * min(max(over, 0.0), 2.0 * W_MOTIF))
            best = min(best, c + self._w_skip * skipped)
            skipped += 1
            if best == 0.0:
                break
        return 0.0 if best == math.inf else best

    def __call__(self, tab: GraphTables, beams: list[Beam], q: FillQuery, p: SearchParams,
                 u: Uniforms) -> list:
        fj = self._fresh(tab)
        if fj is not None:
            tab = fj.tab          # the graph's tables with the fresh blends registered
        # style is a hard filter on every candidate (style before repeats and energy)
        cands = self._in_style(beams, self._candidates(tab, beams, q, p, u))
        plan = self.plan
        if not W_ENERGY or self.i >= len(plan.energy):
            return cands
        z = plan.energy[self.i]
        ranks = _energy_ranks(plan, tab)
        target = q.length * tab.fps
        frames = tab.frames
        return [(c + W_ENERGY * abs(chain_energy_rank(ranks, frames, ch, n, target) - z),
                 bi, ch, n) for c, bi, ch, n in cands]

    def _candidates(self, tab: GraphTables, beams: list[Beam], q: FillQuery,
                    p: SearchParams, u: Uniforms) -> list:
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
                    # every chain but the motif's costs W_MOTIF more, also on a beam
                    # path that cannot play it: missing a repeat is a cost of the path
                    penal[bi] = (W_MOTIF, tiny if plan.repeats == "vary" else set())
                    extra.extend((beam.cost + c, bi, ch, n) for c, ch, n in found)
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
                        c = chain_cost(tab, ch, n, q, p) + self._w_skip * skipped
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
        out += self._mirror_into(tab, beams, out, goals, q, p)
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

    def _fresh(self, tab: GraphTables) -> FreshJoins | None:
        """The plan's fresh joins (``vary`` with :data:`FRESH`, ``mirror`` with
        :data:`MIRROR_FRESH`; made on first use)."""
        plan = self.plan
        on = FRESH if plan.repeats == "vary" else (
            mirrorfill.MIRROR_FRESH if plan.repeats == "mirror" else False)
        if not on or plan.graph is None:
            return None
        if plan.fresh is None:
            plan.fresh = FreshJoins(plan.graph, tab, _energy_ranks(plan, tab)[0])
        return plan.fresh  # type: ignore[return-value]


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
        each tiny action of the motif still played costing :data:`W_VARY` (a motif
        without a big action: any other tiny chain); the motif itself as ``same`` plays
        it when no other tiny chain joins the big actions (this set's, and the next
        repeated set's: :meth:`_variations`).
        """
        mode = self.plan.repeats
        if mode == "vary":
            var = self._variations(tab, beam, segs, lo, hi, q, p, pool)
            n_tiny = sum(1 for d in segs if not tab.big[d] and not tab.trans[d])
            changed = [v for v in var if v[3] < n_tiny and v[4]]
            if changed:
                changed.sort(key=lambda x: x[0])
                return [(c, ch, n) for c, ch, n, _, _ in changed[:8]]
            fixed = self._same(tab, beam, segs, lo, hi, q, p, pool)
            # else the variations that still join the next big action (reusing tiny
            # ones), before those that do not
            return fixed or [(c, ch, n) for c, ch, n, _, _ in
                             sorted(var, key=lambda x: (not x[4], x[0]))[:8]]
        return self._same(tab, beam, segs, lo, hi, q, p, pool)

    def _same(self, tab: GraphTables, beam: Beam, segs: tuple, lo: float, hi: float,
              q: FillQuery, p: SearchParams, pool) -> list[tuple[float, tuple, int]]:
        """The motif as is, or joined late (see :meth:`_motif_candidates`)."""
        n_motif = sum(tab.frames[d] for d in segs)
        exact = link_chain(tab, beam.last, segs)
        if exact is not None and lo <= n_motif <= hi:
            return [(chain_cost(tab, exact, n_motif, q, p), exact, n_motif)]
        fresh = self._fresh_entries(tab, beam, segs, lo, hi, q, p)
        if beam.last < 0 or len(segs) < 2:
            return fresh
        full = link_chain(tab, -1, segs)
        if full is None:
            return fresh
        goals = {segs[k]: full[k:] for k in range(1, len(segs))}
        skipped = {segs[k]: k for k in range(len(segs) - 1, 0, -1)}
        hops = self.plan.hops_to(tab, tuple(goals), hi)
        out = []
        for ch, n in connectors(tab, beam.last, goals, lo, hi, pool, hops, depth=3):
            k = len(segs) - sum(1 for d, _ in ch if d in skipped)
            out.append((chain_cost(tab, ch, n, q, p) + W_LATE * max(k, 1), ch, n))
        out += fresh
        out.sort(key=lambda x: x[0])
        return out[:8]

    def _variations(self, tab: GraphTables, beam: Beam, segs: tuple, lo: float, hi: float,
                    q: FillQuery, p: SearchParams, allowed
                    ) -> list[tuple[float, tuple, int, int, bool]]:
        """Chains of a ``vary`` repeat: the motif's big action kept (when it has one), the
        tiny actions before and after it replaced by other tiny chains; a motif without a
        big action replaced by any tiny chain. Each is ``(cost, chain, frames, tiny
        actions of the motif reused, joins)``, ``joins`` telling whether the next
        repeated set whose motif holds a big action (:meth:`_next_big`) can still reach
        it from the chain's end (:meth:`_joins_next`); a chain that does not costs
        :data:`W_MOTIF` more (it loses that big action)."""
        last = beam.last
        if last < 0:
            return []
        bigs = [d for d in segs if tab.big[d]]
        tiny = {d for d in segs if not tab.big[d] and not tab.trans[d]}
        chains: list[tuple[tuple, int]] = []
        if bigs:
            b = bigs[0]
            hops = self.plan.hops_to(tab, (b,), hi)
            heads = connectors(tab, last, {b: ((b, -1),)}, 0, hi, allowed, hops, depth=VARY_DEPTH,
                               tiny_only=True)
            heads = list(heads) + self._fresh_heads(tab, last, b, hi, allowed)
            for head, n1 in heads:
                posts = tiny_chains(tab, b, VARY_DEPTH - 1, allowed, set(), hi - n1)
                posts += self._fresh_tails(tab, b, 4, hi - n1, allowed)
                for post, n3 in posts:
                    chains.append((head + post, n1 + n3))
                    if len(chains) > 600:
                        break
        else:
            chains = [(ch, n) for ch, n in tiny_chains(tab, last, VARY_DEPTH, allowed, set(), hi)
                      if ch]
            chains += self._fresh_tails(tab, last, VARY_DEPTH, hi, allowed)
        nxt = self._next_big(tab, beam)
        fj = self.plan.fresh
        into: tuple = ()
        if fj is not None and nxt is not None and nxt[0] == self.i + 1:
            into = tuple(dict.fromkeys(g for g in (nxt[2], nxt[1]) if not tab.trans[g]))
            chains = chains + self._into_next(tab, chains, into, hi)
        out = []
        for chain, n in chains:
            if n < lo:
                continue
            end = chain[-1][0]
            if not self._next_fillable(tab, q, end, allowed):
                continue
            reused = sum(1 for d, _ in chain if d in tiny)
            if fj is not None and end >= fj.n0:  # type: ignore[attr-defined]
                joins = fj.target(end) in into  # type: ignore[attr-defined]
            else:
                joins = nxt is None or self._reaches(tab, q, end, nxt, allowed)
            c = chain_cost(tab, chain, n, q, p) + W_VARY * reused + (0.0 if joins else W_MOTIF)
            out.append((c, chain, n, reused, joins))
        return out

    def _next_big(self, tab: GraphTables, beam: Beam) -> tuple[int, int, int] | None:
        """``(set, big action, first segment)``: the first of the repeated sets after this
        one (in a run of repeated sets of this section) whose motif holds a big action,
        that action and the motif's first segment (None: none)."""
        sec = self.role.section
        for j in range(self.i + 1, min(len(self.plan.roles), self.i + 1 + LOOKAHEAD)):
            r = self.plan.roles[j]
            if r.section != sec or r.motif is None or j in self.plan.free:
                return None
            segs = self._motif_segments(beam, j)
            if not segs:
                return None
            bigs = [d for d in segs if tab.big[d]]
            if bigs:
                return j, bigs[0], segs[0]
        return None

    def _reaches(self, tab: GraphTables, q: FillQuery, end: int, nxt: tuple[int, int, int],
                 allowed) -> bool:
        """Whether, after this set's chain ends on ``end``, repeated set ``j`` (``nxt``:
        :meth:`_next_big`) can still keep its big action: play its motif as is (routes
        through the sets between into its first segment, :meth:`_joint`, up to
        :data:`JOINT_SETS` sets between) or a chain into the big action
        (:meth:`_joins_next`)."""
        j, b, first = nxt
        if j - self.i - 1 <= JOINT_SETS and self._joint(tab, q, end, self.i + 1, j, first,
                                                        allowed):
            return True
        return self._joins_next(tab, q, end, (j, b), allowed)

    def _joins_next(self, tab: GraphTables, q: FillQuery, end: int, nxt: tuple[int, int],
                    allowed) -> bool:
        """Whether repeated set ``j`` can still play its big action ``b`` (``nxt``) after
        this set's chain ends on segment ``end``: for the next set, a chain of tiny
        actions (possibly none) from ``end`` into ``b`` and on, filling its frames (within
        the window its sigma bounds allow); up to
        :data:`JOINT_SETS` sets further, routes through the sets between
        (:meth:`_joint`); beyond, ``b`` within :data:`HOPS_PER_SET` hops per set between
        (and 2 more). Cached on the plan."""
        j, b = nxt
        if j - self.i - 1 > JOINT_SETS:
            h = float(self.plan.hops_to(tab, (b,), self._cap(tab, q, self.i + 1, j + 1))[end])
            return h <= HOPS_PER_SET * (j - self.i - 1) + 2
        cache = self.plan.__dict__.setdefault("_joins", {})
        # the answer depends on the sets between (this one's end to set j), not only on j
        key = (end, b, self.i, j, id(allowed))
        hit = cache.get(key)
        if hit is None:
            if j == self.i + 1:
                t = self.plan.sets[j].length * tab.fps
                lo, hi = t / q.sigma_hi, t / q.sigma_lo
                hit = False
                heads = list(connectors(tab, end, {b: ((b, -1),)}, 0, hi, allowed,
                                        self.plan.hops_to(tab, (b,), hi),
                                        depth=VARY_DEPTH, tiny_only=True, limit=24))
                heads += self._fresh_heads(tab, end, b, hi, allowed)
                for _head, n1 in heads:
                    if any(lo <= n1 + n3 for _p, n3 in
                           tiny_chains(tab, b, VARY_DEPTH - 1, allowed, set(), hi - n1)):
                        hit = True
                        break
            else:
                hit = bool(self._joint(tab, q, end, self.i + 1, j, b, allowed))
                fj = self.plan.fresh
                if not hit and fj is not None and end < fj.n0:  # type: ignore[attr-defined]
                    # or routes to a segment from which set j joins b by a fresh blend
                    hi_j = self.plan.sets[j].length * tab.fps / q.sigma_lo
                    k = fj.graph.blend_frames  # type: ignore[attr-defined]
                    hit = any(self._joint(tab, q, end, self.i + 1, j, d, allowed)
                              for d in fj.into(b)  # type: ignore[attr-defined]
                              if tab.frames[d] + k + tab.frames[b] <= hi_j
                              and self._one_style(d, b))
            if len(cache) > 200_000:
                cache.clear()
            cache[key] = hit
        return hit


def filler_for(plan: StructuredPlan | None, index: int) -> Callable | None:
    """The filler of set ``index`` (None without a structured plan)."""
    return None if plan is None else StructuredFill(plan, index)
