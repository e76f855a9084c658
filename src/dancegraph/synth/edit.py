"""Directing a dance: operations on a :class:`~dancegraph.synth.choreography.Choreography`.

Each operation returns a new plan (plans are immutable; a history is a list of plans)
and leaves its input untouched; an edit that cannot be satisfied raises a one-line
:class:`~dancegraph.errors.SearchError` naming the two segments of the join that failed.

* :func:`make_plan`: choreograph a dance and return its plan with the dance.
* :func:`regenerate`: re-search the beat sets overlapping ``[t0, t1]`` (pinned ones
  kept), joined to the kept segments before and after.
* :func:`pin` / :func:`unpin`: pinned segments survive every later regenerate.
* :func:`candidates` / :func:`replace`: what can take entry ``i``'s block (a regular
  segment with its adjacent transition or fresh blend) between the kept neighbours, joined
  by graph edges, graph transitions or fresh blends under the graph build's threshold
  (:mod:`~dancegraph.synth.alternatives`), and putting one there.
* :func:`retime`: new beats (a tempo edit, corrected beats): the chosen segments kept and
  re-warped; only sets without a one-to-one mapping or whose σ leaves the window are
  searched again.

Locality. A changed run of sets keeps the numbering and placement of what precedes it;
the kept segments after it keep theirs (their placement offset is absorbed inside the
changed run as an eased floor correction, see :func:`~dancegraph.synth.splice.splice`),
and the kept neighbours hold the smooth time map's slope at the joins, so the unlocked
motion and the root path are byte-identical beyond one source frame of the changed sets.
The locked motion is byte-identical beyond
:func:`~dancegraph.synth.player.locality_margin` (1.367 s at 30 fps): max(blend window,
foot locking's reach, one beat interval) plus that frame, foot locking's reach
(:func:`~dancegraph.synth.footlock.lock_reach`) being a frame's own ±1 s window (it finds
the frame's local floor and bounds the contact run its lock point averages), the 0.2 s
easing and the contacts' short-run filter (2 frames). The root path is never touched by
foot locking.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, SearchError
from .alternatives import (
    MAX_LISTED,
    CandidateList,
    block_span,
    candidate_entries,
    fresh_joins,
    list_candidates,
)
from .anchors import fill_anchors
from .params import SearchParams
from .plandata import Choreography, Entry, entry_frames, plan_from_dance
from .research import choose_option, search_run, segment_styles, set_runs
from .search import beats_in_song, choose_beat_sets, choreograph
from .splice import describe, first_segment, fresh_blend, splice
from .tables import graph_tables

__all__ = ["make_plan", "regenerate", "pin", "unpin", "candidates", "replace", "retime",
           "fresh_blend", "segment_styles"]


def make_plan(beats, graph, *, seed: int = 0, duration: float | None = None, fps: float = 30.0,
              music: str = "", envelope=None, song: dict | None = None, beats_source: str = "",
              tempo_edits: Sequence[str] = (), params=None, lock_feet: bool = True,
              baseline: bool = True, structure=None, **overrides):
    """Choreograph a dance and return ``(plan, dance)``.

    The arguments are those of :func:`~dancegraph.synth.search.choreograph` (with the
    seed instead of a generator), plus what the plan records of the song.

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_graph
    >>> plan, dance = make_plan(example_beats(), example_graph(), seed=0)
    >>> len(plan.entries) == len(dance.report["segments"])
    True
    """
    p = SearchParams.from_kwargs(params, **overrides)
    times, strength, dur = beats_in_song(beats, duration)
    downbeats = np.asarray(getattr(beats, "downbeats", ()), dtype=np.float64)
    sets = choose_beat_sets(graph_tables(graph), times, strength, downbeats, envelope, p)
    dance = choreograph(beats, graph, rng=np.random.default_rng(int(seed)), duration=dur,
                        fps=fps, music=music, envelope=envelope, lock_feet=lock_feet,
                        baseline=baseline, params=p, structure=structure)
    if dance.sets:      # the structure's sets (synth.structured)
        sets = dance.sets
    song = dict(song or {"path": "", "sha256": "", "duration": dur})
    song["duration"] = float(dur)
    plan = plan_from_dance(dance, graph, beats=beats, sets=sets, seed=int(seed), params=p,
                           fps=fps, duration=dur, song=song, beats_source=beats_source,
                           tempo_edits=tuple(tempo_edits), music=music, times=times)
    return plan, dance


def _check_index(plan: Choreography, i: int) -> int:
    if not -len(plan.entries) <= int(i) < len(plan.entries):
        raise InputError(f"segment index {i} is out of range (the plan has "
                         f"{len(plan.entries)} segments, 0..{len(plan.entries) - 1})")
    return int(i) % len(plan.entries)


def pin(plan: Choreography, *indices: int) -> Choreography:
    """The plan with entries ``indices`` pinned (they survive every regenerate).

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_graph
    >>> plan, _ = make_plan(example_beats(), example_graph(), seed=0)
    >>> pin(plan, 2).entries[2].pinned, plan.entries[2].pinned
    (True, False)
    """
    return _set_pins(plan, indices, True)


def unpin(plan: Choreography, *indices: int) -> Choreography:
    """The plan with entries ``indices`` unpinned.

    Raises
    ------
    InputError
        An index out of range, or an entry that is not pinned (unpinning it would change
        nothing; the message lists the pinned ones).
    """
    for i in indices:
        k = _check_index(plan, i)
        if not plan.entries[k].pinned:
            pinned = [j for j, e in enumerate(plan.entries) if e.pinned]
            raise InputError(f"segment {i} is not pinned (pinned: "
                             f"{', '.join(map(str, pinned[:12])) or 'none'}"
                             f"{', ...' if len(pinned) > 12 else ''})")
    return _set_pins(plan, indices, False)


def _set_pins(plan: Choreography, indices, value: bool) -> Choreography:
    entries = list(plan.entries)
    for i in indices:
        k = _check_index(plan, i)
        entries[k] = dataclasses.replace(entries[k], pinned=value)
    return plan.replace(entries=tuple(entries))


def regenerate(plan: Choreography, t0: float, t1: float, *, seed: int, graph,
               style: str | None = None) -> Choreography:
    """Re-search the beat sets that overlap ``[t0, t1]`` (seconds of the song).

    Sets holding a pinned segment are kept; each run of other sets is searched again
    from the last kept segment's successors, ending on a segment joined to the next kept
    one by a graph edge or a fresh blend. Among the cheapest complete paths the one
    leaving the smallest placement offset at the next kept segment is used, and that
    offset is eased in over the new segments. A range touching the first (last) set
    redraws the calm start (settle) too.

    Parameters
    ----------
    plan : Choreography
    t0, t1 : float
        Seconds, ``t0 < t1``.
    seed : int
        The search's seed (a new seed gives another take).
    graph : MotionGraph
    style : str, optional
        Only segments of this style (the library's style tags). Default: the one style
        the range played, if it played one (a section of a default dance does), else, or
        where that style cannot fill the range, the whole graph.

    Returns
    -------
    Choreography

    Raises
    ------
    InputError
        A bad range, or nothing but pinned sets in it.
    SearchError
        No chain joins the kept segments; the message names the two segments.

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_graph
    >>> graph = example_graph()
    >>> plan, _ = make_plan(example_beats(), graph, seed=0)
    >>> new = regenerate(plan, 3.6, 4.4, seed=7, graph=graph)
    >>> kept = fill_anchors(plan, graph).entries
    >>> new.entries[:3] == kept[:3], new.entries[-1] == kept[-1]
    (True, True)
    """
    if not (math.isfinite(t0) and math.isfinite(t1) and t0 < t1):
        raise InputError(f"regenerate: the range {t0}-{t1} must be START-END with START < END")
    plan = fill_anchors(plan, graph)
    runs = set_runs(plan, t0, t1)
    if not runs:
        raise InputError(f"regenerate {t0:g}-{t1:g}: no unpinned beat set overlaps the range "
                         f"(the sets span {plan.beats[0]:.2f}-{plan.beats[-1]:.2f} s)")
    return regenerate_runs(plan, runs, seed=seed, graph=graph, style=style)


#: How many times a run that cannot join its kept neighbours takes one more set.
GROW_LIMIT = 6


def regenerate_runs(plan: Choreography, runs: list[list[int]], *, seed: int, graph,
                    style: str | None = None, avoid_old: bool = True,
                    search_on: bool = False) -> Choreography:
    """Search runs of consecutive beat sets again (the body of :func:`regenerate`).

    Each run is widened to whole entries (:func:`_run_span`), searched from the last
    kept entry and into the next kept one; when no chain joins, the run takes the set
    after it, then the one before it, alternately (never a pinned one), up to
    :data:`GROW_LIMIT` times. Among the complete paths found, one that plays other
    segments than the range did and leaves the smallest placement offset is spliced in.
    With ``avoid_old`` (a re-roll) the search first avoids the segments the range
    played. With ``search_on`` (:func:`retime`) a run that still cannot be joined is
    searched on to the next pinned set or the end, with a note, instead of failing. The
    kept entries' anchors are kept when present (:func:`regenerate` fills them first, for a
    byte-exact locality); a plan without anchors (:func:`retime`) works too.
    """
    all_sets = plan.beat_sets()
    pinned_sets = {e.set for e in plan.entries if e.pinned}
    tags = segment_styles(graph) if style is None else None
    done_to = -1
    for r, run in enumerate(runs):
        run = [n for n in run if n > done_to]
        if not run:
            continue
        run = _covering_run(plan, graph, run, pinned_sets)
        try:
            options, lo, hi, old = _search_styled(plan, graph, run, all_sets, pinned_sets,
                                                  seed=int(seed) * 1000003 + r, style=style,
                                                  tags=tags, avoid_old=avoid_old)
        except SearchError:
            # With search_on (a retime: the whole plan re-warped, nothing to keep but the
            # segments) the run is searched on to the next pinned set, or the end.
            stop = min((n for n in pinned_sets if n > run[-1]), default=len(all_sets))
            if not search_on or stop - 1 <= run[-1]:
                raise
            run = list(range(run[0], stop))
            options, lo, hi, old = _search_styled(plan, graph, run, all_sets, pinned_sets,
                                                  seed=int(seed) * 1000003 + r, style=style,
                                                  tags=tags, avoid_old=avoid_old)
            done_to = run[-1]
            plan = plan.replace(notes=tuple(plan.notes) + (
                f"retime: no chain joined beat sets {run[0]}-{run[-1]} to the kept segments "
                "after them; they were searched again up to "
                + ("the end" if stop == len(all_sets) else f"the pinned set {stop}"),))
        if style is not None:
            options = [[dataclasses.replace(e, style=style) for e in o] for o in options]
        best = choose_option(plan, graph, lo, hi, options, old if avoid_old else None)
        plan = splice(plan, graph, lo, hi, best)
    return plan


def _search_styled(plan: Choreography, graph, run: list[int], all_sets, pinned_sets: set[int],
                   *, seed: int, style: str | None, tags: list | None, avoid_old: bool
                   ) -> tuple[list[list[Entry]], int, int, tuple[int, ...]]:
    """:func:`_search_growing` in ``style``; without one (``tags`` given), in the one style
    the range played (a section's), and on the whole graph only where that style cannot
    fill it however far the run grows."""
    lo, hi, _, _ = _run_span(plan, run)
    kept = style if tags is None else _played_style(plan, graph, tags, lo, hi)
    try:
        return _search_growing(plan, graph, run, all_sets, pinned_sets, seed=seed,
                               style=kept, avoid_old=avoid_old)
    except SearchError:
        if kept is style:
            raise
        return _search_growing(plan, graph, run, all_sets, pinned_sets, seed=seed,
                               style=style, avoid_old=avoid_old)


def _search_growing(plan: Choreography, graph, run: list[int], all_sets, pinned_sets: set[int],
                    *, seed: int, style: str | None, avoid_old: bool
                    ) -> tuple[list[list[Entry]], int, int, tuple[int, ...]]:
    """The options for ``run`` (:func:`search_run`), the run growing by a set at a time
    (up to :data:`GROW_LIMIT` times) while no chain joins its kept neighbours; with the
    entry range ``lo:hi`` searched and the segments it played. Raises the last SearchError
    when the run cannot grow more."""
    for attempt in range(GROW_LIMIT + 1):
        lo, hi, lead, settle = _run_span(plan, run)
        prev = plan.entries[lo - 1] if lo > 0 else None
        nxt = plan.entries[hi] if hi < len(plan.entries) else None
        old = tuple(e.segment for e in plan.entries[lo:hi])
        grown = None if attempt == GROW_LIMIT else _grow(plan, graph, run, pinned_sets,
                                                         forward=attempt % 2 == 0)
        # A re-roll avoids the segments the range played while the run can still
        # grow; the last try allows them.
        avoids = (old,) if avoid_old and grown is not None else \
            ((old, ()) if avoid_old else ((),))
        for avoid in avoids:
            try:
                options = search_run(graph, plan, [all_sets[i] for i in run], run[0], prev,
                                     nxt, seed=seed + 7919 * attempt, style=style, lead=lead,
                                     settle=settle, avoid=avoid)
                return options, lo, hi, old
            except SearchError as exc:
                if grown is None and avoid is avoids[-1]:
                    raise exc from None
        run = grown
    raise AssertionError("unreachable: the last attempt raises")


def _played_style(plan: Choreography, graph, tags: list, lo: int, hi: int) -> str | None:
    """The one style tag the regular segments of entries ``lo:hi`` play (None: none, or
    several)."""
    played = {tags[e.segment] for e in plan.entries[lo:hi]
              if e.segment >= 0 and not graph.segments[e.segment].transition}
    played.discard(None)
    return next(iter(played)) if len(played) == 1 else None


def _opens_with_transition(plan: Choreography, graph, i: int) -> bool:
    """Entry ``i`` is a blended transition inside a set (only its source leads into it)."""
    e = plan.entries[i]
    return e.set >= 0 and (e.blend is not None or graph.segments[e.segment].transition)


def _covering_run(plan: Choreography, graph, run: list[int], pinned_sets: set[int]
                  ) -> list[int]:
    """``run`` extended over the sets whose first entry is a blended transition right
    after it: a kept part cannot start with one (only its source leads into it)."""
    while True:
        hi = max(i for i, e in enumerate(plan.entries) if e.set == run[-1]) + 1
        if hi >= len(plan.entries) or not _opens_with_transition(plan, graph, hi):
            return run
        if plan.entries[hi].set in pinned_sets:
            there = describe(graph, first_segment(plan.entries[hi]))
            raise SearchError(
                f"cannot regenerate up to the pinned {there} at {hi}: it is a blended "
                f"transition, joined only from "
                f"{describe(graph, first_segment(plan.entries[hi - 1]))}; unpin it")
        run = run + [plan.entries[hi].set]


def _run_span(plan: Choreography, run: list[int]) -> tuple[int, int, bool, bool]:
    """Entries ``lo:hi`` a run of sets replaces, whether it starts the dance (the calm
    start is redrawn when the run opens it) and whether it redraws the settle."""
    lo = min(i for i, e in enumerate(plan.entries) if e.set == run[0])
    hi = max(i for i, e in enumerate(plan.entries) if e.set == run[-1]) + 1
    if run[0] == 0 and all(e.set < 0 for e in plan.entries[:lo]):
        lo = 0
    settle = run[-1] == len(plan.sets) - 1
    if settle:
        hi = len(plan.entries)
    return lo, hi, lo == 0, settle


def _grow(plan: Choreography, graph, run: list[int], pinned_sets: set[int], *,
          forward: bool) -> list[int] | None:
    """``run`` with one more set after it (``forward``) or before it -- the other way
    when that one is pinned or missing; None when neither can be taken."""
    after, before = run[-1] + 1, run[0] - 1
    can_fwd = after < len(plan.sets) and after not in pinned_sets
    can_back = before >= 0 and before not in pinned_sets
    if can_fwd and (forward or not can_back):
        try:
            return _covering_run(plan, graph, run + [after], pinned_sets)
        except SearchError:
            pass
    return [before] + run if can_back else None


def candidates(plan: Choreography, i: int, *, graph, limit: int | None = MAX_LISTED
               ) -> CandidateList:
    """What can play at entry ``i`` between its kept neighbours, best first.

    Entry ``i``'s block is a regular segment together with the graph transition or fresh
    blend right before and after it (a transition's block is itself); a candidate is any
    graph segment that can take the block's place: joined to the kept entries by graph
    edges, by graph transitions (a candidate is then a pair: transition + segment, or
    segment + transition) or by fresh blends within the graph's transition threshold
    (the graph build's rule, :func:`~dancegraph.synth.alternatives.fresh_joins`), with
    every beat set it touches inside the search's σ window. See
    :mod:`dancegraph.synth.alternatives` for the rules and the ranking.

    Parameters
    ----------
    plan : Choreography
    i : int
        The entry (not a fresh blend).
    graph : MotionGraph
    limit : int or None
        How many to list (:data:`~dancegraph.synth.alternatives.MAX_LISTED`, 20); None:
        all of them.

    Returns
    -------
    CandidateList
        Dicts ``segment``, ``clip``, ``kind``, ``sigma`` (of the entry's beat set),
        ``join`` (``"IN / OUT"``: ``edge``, ``transition``, ``fresh blend``, ``start`` or
        ``end``), ``chain`` (the segments played, ``-1`` a fresh blend), ``cost``,
        ``blend``; ranked by cost (σ near 1 first, then the joins' cost); ``.total`` is
        how many fit in all.

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_graph
    >>> graph = example_graph()
    >>> plan, _ = make_plan(example_beats(), graph, seed=0)
    >>> found = candidates(plan, 2, graph=graph)
    >>> found.total >= len(found) and all(c["segment"] != plan.entries[2].segment for c in found)
    True
    """
    return list_candidates(plan, _check_index(plan, i), graph=graph, limit=limit)


def replace(plan: Choreography, i: int, segment: int, *, graph) -> Choreography:
    """The plan with entry ``i``'s block playing ``segment`` (one of :func:`candidates`,
    listed or not: the cap does not apply), joined as that candidate is.

    The beat sets the block touches are re-warped; the entries around them keep their
    placement (:func:`~dancegraph.synth.splice.splice`).

    Raises
    ------
    SearchError
        ``segment`` does not fit between the neighbours; the message names the join.
    """
    plan = fill_anchors(plan, graph)
    k = _check_index(plan, i)
    fit = {c["segment"]: c for c in candidates(plan, k, graph=graph, limit=None)}
    if int(segment) not in fit:
        if not 0 <= int(segment) < len(graph.segments):
            raise InputError(f"segment {segment} is not a segment of the graph "
                             f"(0..{len(graph.segments) - 1})")
        lo, hi = block_span(plan, graph, k)
        prev = plan.entries[lo - 1] if lo > 0 else None
        nxt = plan.entries[hi] if hi < len(plan.entries) else None
        tab = graph_tables(graph)
        if prev is not None and not _reaches(graph, tab, first_segment(prev) if prev.blend
                                             is None else prev.blend.target, int(segment)):
            a, b = describe(graph, first_segment(prev)), describe(graph, int(segment))
        elif nxt is not None:
            a, b = describe(graph, int(segment)), describe(graph, first_segment(nxt))
        else:
            a, b = describe(graph, first_segment(plan.entries[k])), describe(graph, int(segment))
        raise SearchError(f"cannot put segment {segment} at {k}: the join from {a} to {b} "
                          "has no edge, no fresh blend, or sigma leaves its window "
                          f"(see `dancegraph plan PLAN --candidates {k}`)")
    lo, hi, chain = candidate_entries(plan, graph, k, fit[int(segment)])
    return splice(plan, graph, lo, hi, chain)


def _reaches(graph, tab, a: int, b: int) -> bool:
    """``b`` can follow ``a``: an edge, a transition between them, or a fresh blend."""
    if (a, b) in tab.edge_of:
        return True
    if any((t, b) in tab.edge_of for t, _e in tab.succ[a] if tab.trans[t]):
        return True
    return fresh_joins(graph, [(a, b)])[0] is not None


def retime(plan: Choreography, beats: np.ndarray, *, graph, seed: int | None = None,
           downbeats: np.ndarray | None = None, duration: float | None = None,
           song: dict | None = None, tempo_edits: Sequence[str] | None = None) -> Choreography:
    """Keep the chosen segments and re-warp them onto new ``beats``.

    Each set's ends go to the nearest new beats (the first set starts on the first beat,
    the last ends on the last); a set whose ends meet (a halved tempo) is merged into
    its neighbour, and the sets whose σ then leaves the window, or whose mapping is not
    one-to-one, are searched again (:func:`regenerate`'s join rules; pinned ones too,
    since they cannot be kept). The whole plan is re-warped.

    Parameters
    ----------
    plan : Choreography
    beats : ndarray
        The new beat times (s), increasing, at least two.
    graph : MotionGraph
    seed : int, optional
        For the sets searched again (default: the plan's seed).
    downbeats, duration, song, tempo_edits
        What changes with the beats (a tempo edit changes the song and its duration).

    Returns
    -------
    Choreography
    """
    new_t = np.asarray(beats, dtype=np.float64)
    if len(new_t) < 2 or np.any(np.diff(new_t) <= 0):
        raise InputError("retime: the new beats must be at least two increasing times")
    new_sets, origin_of = _map_sets(plan, new_t)
    p = plan.search_params
    dur = float(duration if duration is not None else plan.duration)
    new_song = dict(song or plan.song)
    new_song["duration"] = dur
    entries = _retimed_entries(plan, graph, new_sets, origin_of, len(new_t))
    redo: list[int] = []
    for n, olds in enumerate(origin_of):
        a, b, _z = new_sets[n]
        frames = sum(entry_frames(graph, e) for e in entries if e.set == n)
        sigma = (new_t[b] - new_t[a]) * graph.fps / frames
        if len(olds) > 1 or not p.sigma_min <= sigma <= p.sigma_max:
            redo.append(n)
    out = plan.replace(
        beats=tuple(float(t) for t in new_t), sets=tuple(new_sets), entries=tuple(entries),
        song=new_song,
        downbeats=tuple(float(t) for t in (downbeats if downbeats is not None else ())),
        bpm=float(60.0 / np.median(np.diff(new_t))),
        tempo_edits=tuple(tempo_edits) if tempo_edits is not None else plan.tempo_edits)
    if redo:
        unpinned = list(out.entries)
        for i, e in enumerate(unpinned):
            if e.set in redo and e.pinned:
                unpinned[i] = dataclasses.replace(e, pinned=False)
        out = out.replace(entries=tuple(unpinned))
        runs: list[list[int]] = []
        for n in redo:
            if runs and runs[-1][-1] == n - 1:
                runs[-1].append(n)
            else:
                runs.append([n])
        # No anchors to keep (the whole plan is re-warped): the runs are searched on the
        # plan as it is, and its anchors are computed when it is realised.
        out = regenerate_runs(out, runs, seed=int(plan.seed if seed is None else seed),
                              graph=graph, avoid_old=False, search_on=True)
    return out


def _map_sets(plan: Choreography, new_t: np.ndarray
              ) -> tuple[list[tuple[int, int, float]], list[list[int]]]:
    """The plan's beat sets on new beats: each set's ends go to the nearest new beats
    (the first set starts on the first, the last ends on the last); a set whose ends
    meet is merged into its neighbour.

    Returns
    -------
    sets : list of (int, int, float)
        The new sets (start beat, stop beat, intensity).
    origin_of : list of list of int
        Per new set, the old sets it holds (more than one: merged).
    """
    old_t = np.asarray(plan.beats, dtype=np.float64)
    bounds = [a for a, _b, _z in plan.sets] + [plan.sets[-1][1]]
    mapped = [int(np.argmin(np.abs(new_t - old_t[b]))) for b in bounds]
    mapped[0], mapped[-1] = 0, len(new_t) - 1
    new_sets: list[tuple[int, int, float]] = []
    origin_of: list[list[int]] = []
    pending: list[int] = []
    for k in range(len(plan.sets)):
        a, b = mapped[k], mapped[k + 1]
        if new_sets and a < new_sets[-1][1]:
            a = new_sets[-1][1]
        if b <= a:                           # collapsed: merge into a neighbour set
            if new_sets:
                pa, pb, pz = new_sets[-1]
                new_sets[-1] = (pa, max(pb, b, a), pz)
                origin_of[-1].append(k)
            else:
                pending.append(k)
            continue
        new_sets.append((a, b, plan.sets[k][2]))
        origin_of.append(pending + [k])
        pending = []
    if not new_sets:
        raise InputError("retime: the new beats leave no beat set")
    if new_sets[-1][1] != len(new_t) - 1:
        a, _b, z = new_sets[-1]
        new_sets[-1] = (a, len(new_t) - 1, z)
    if new_sets[0][0] != 0:
        raise InputError("retime: cannot map the first beat set onto the new beats")
    return new_sets, origin_of


def _retimed_entries(plan: Choreography, graph, new_sets: list[tuple[int, int, float]],
                     origin_of: list[list[int]], n_beats: int) -> list[Entry]:
    """The plan's entries on the new sets, renumbered as one chunk, anchors cleared
    (the whole plan is warped again when realised)."""
    index_of = {old: n for n, olds in enumerate(origin_of) for old in olds}
    entries = []
    origin = 0
    for e in plan.entries:
        if e.set >= 0:
            n = index_of[e.set]
            a, b, _z = new_sets[n]
            e = dataclasses.replace(e, set=n, beat_start=a, beat_end=b)
        elif e.beat_start > 0:
            e = dataclasses.replace(e, beat_start=n_beats - 1, beat_end=n_beats - 1)
        e = dataclasses.replace(e, origin=origin, anchors=None)
        origin += entry_frames(graph, e)
        entries.append(e)
    return entries
