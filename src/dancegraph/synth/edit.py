"""Directing a dance: operations on a :class:`~dancegraph.synth.choreography.Choreography`.

Each operation returns a new plan (plans are immutable; a history is a list of plans)
and leaves its input untouched; an edit that cannot be satisfied raises a one-line
:class:`~dancegraph.errors.SearchError` naming the two segments of the join that failed.

* :func:`make_plan`: choreograph a dance and return its plan with the dance.
* :func:`regenerate`: re-search the beat sets overlapping ``[t0, t1]`` (pinned ones
  kept), joined to the kept segments before and after.
* :func:`pin` / :func:`unpin`: pinned segments survive every later regenerate.
* :func:`candidates` / :func:`replace`: what fits at entry ``i`` between its neighbours
  (graph edges or a fresh blend), and putting one there.
* :func:`retime`: new beats (a tempo edit, corrected beats): the chosen segments kept and
  re-warped; only sets without a one-to-one mapping or whose σ leaves the window are
  searched again.

Locality. A changed run of sets keeps the numbering and placement of what precedes it;
the kept segments after it keep theirs (their placement offset is absorbed inside the
changed run as an eased floor correction, see :func:`_splice`), so beyond a margin of
one anchor interval of the time map plus foot locking's reach (the contact detector's
±1 s floor window and the 0.2 s easing) every output frame is byte-identical. Anchors
of a kept chunk's first set are kept, but its kinematic-beat anchors near the cut are
fixed as they were.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, SearchError
from ..graph.distance import align_pairs, node_windows, prepare_windows
from ..graph.stages import joint_weights
from ..graph.walk import compose
from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion
from ..motion.style import clip_styles
from .beam import Beam, FillQuery, Uniforms, fill, lead_in, select
from .choreography import (
    Blend,
    Choreography,
    Entry,
    entry_frames,
    fill_anchors,
    plan_from_dance,
    start_transform,
)
from .params import SearchParams
from .plan import BeatSet
from .search import _beat_sets, _song_beats, choreograph
from .tables import GraphTables, graph_tables

__all__ = ["make_plan", "regenerate", "pin", "unpin", "candidates", "replace", "retime",
           "fresh_blend", "segment_styles"]


# --------------------------------------------------------------------------- making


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
    times, strength, dur = _song_beats(beats, duration)
    downbeats = np.asarray(getattr(beats, "downbeats", ()), dtype=np.float64)
    sets = _beat_sets(graph_tables(graph), times, strength, downbeats, envelope, p)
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


# --------------------------------------------------------------------------- pins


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
    """The plan with entries ``indices`` unpinned."""
    return _set_pins(plan, indices, False)


def _set_pins(plan: Choreography, indices, value: bool) -> Choreography:
    entries = list(plan.entries)
    for i in indices:
        k = _check_index(plan, i)
        entries[k] = dataclasses.replace(entries[k], pinned=value)
    return plan.replace(entries=tuple(entries))


# --------------------------------------------------------------------------- styles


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


def _style_tables(tab: GraphTables, graph, style: str | None) -> GraphTables:
    """``tab`` restricted to segments of ``style`` (transitions between them kept)."""
    if style is None:
        return tab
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
    new.succ = [[(d, e) for d, e in tab.succ[i] if ok[d]] for i in range(tab.n)]
    new.all_starts = [(i, -1) for i, _ in tab.all_starts if ok[i]]
    return new


# --------------------------------------------------------------------------- fresh blends

#: A candidate's fresh blend may be this many times the graph's transition threshold
#: (the graph keeps at most ``max_out`` blends per node, so the best joins below the
#: threshold are mostly edges already).
FRESH_SLACK = 2.0


def fresh_blend(graph, source: int, target: int, *, slack: float = 1.0
                ) -> tuple[Blend, float] | None:
    """A blended join from the end of ``source`` to the start of ``target`` that the
    graph does not hold, when the library allows one.

    It is built as the graph builds its transitions (``k`` frames of the source clip
    after its end node, blended with the ``k`` frames before the target's start node,
    aligned on the floor), and accepted when its distance is within ``slack`` times the
    graph's transition threshold.

    Returns
    -------
    (Blend, float) or None
        The blend and its distance (m²); None when the clips have no room for the
        blend window, either side is a transition, or the poses are too far apart.
    """
    segs = graph.segments
    a, b = segs[source], segs[target]
    if a.transition or b.transition:
        return None
    k = graph.blend_frames
    if k <= 0:
        return None
    base_a, end_a = int(graph.clip_offsets[a.clip]), int(graph.clip_offsets[a.clip + 1])
    base_b = int(graph.clip_offsets[b.clip])
    a0 = base_a + a.stop
    b0 = base_b + b.start - k
    if a0 + k > end_a or b0 < base_b:
        return None
    jw = joint_weights(graph.build_params.weights, graph.skeleton)
    pos = []
    for lo in (a0, b0):
        m = Motion(graph.skeleton, graph.fps, graph.root_positions[lo:lo + k],
                   graph.rotations[lo:lo + k])
        pos.append(forward_kinematics(m))
    wa = prepare_windows(node_windows(pos[0], np.array([0]), k, "after"), jw)
    wb = prepare_windows(node_windows(pos[1], np.array([k]), k, "before"), jw)
    d, th, x0, z0 = align_pairs(wa, wb, np.array([0]), np.array([0]))
    limit = float(graph.stats.get("distance_threshold", math.inf)) * slack
    if not float(d[0]) <= limit:
        return None
    return Blend(source, target, float(th[0]), float(x0[0]), float(z0[0]), k, a0, b0 - 0), \
        float(d[0])


# --------------------------------------------------------------------------- splicing


def _inverse(t: tuple[float, float, float]) -> tuple[float, float, float]:
    th, x, z = t
    c, s = math.cos(-th), math.sin(-th)
    return (-th, -(c * x + s * z), -(-s * x + c * z))


def _apply(t: tuple[float, float, float], x: float, z: float) -> tuple[float, float]:
    th, tx, tz = t
    c, s = math.cos(th), math.sin(th)
    return (c * x + s * z + tx, -s * x + c * z + tz)


def _join_transform(graph, prev: Entry, seg: int) -> tuple[float, float, float] | None:
    """How ``seg``'s coordinates go into ``prev``'s (an edge, or a fresh blend's target)."""
    if prev.blend is not None:
        b = prev.blend
        return (b.theta, b.x0, b.z0) if b.target == seg else None
    try:
        return graph.edge_transform(graph.edge(prev.segment, seg))
    except KeyError:
        return None


def _describe(graph, seg: int) -> str:
    s = graph.segments[seg]
    name = s.label if s.transition else graph.clip_names[s.clip]
    return f"segment {seg} ({name} frames {s.src_start}-{s.src_stop})"


def _splice(plan: Choreography, graph, lo: int, hi: int, new: list[Entry]) -> Choreography:
    """Replace entries ``lo:hi`` by ``new`` (their ``segment``/``blend``/``set`` chosen).

    The new entries continue the numbering and placement of entry ``lo - 1`` (or start
    the dance); the placement offset they leave at entry ``hi`` (kept) is absorbed inside
    them as an eased floor correction, so the kept entries keep every byte of their
    placement. Their anchors are computed when the plan is realised.
    """
    entries = list(plan.entries)
    prev = entries[lo - 1] if lo > 0 else None
    nxt = entries[hi] if hi < len(entries) else None
    origin = prev.origin + entry_frames(graph, prev) if prev is not None else 0
    places = []
    for k, e in enumerate(new):
        first = e.segment if e.blend is None else e.blend.source
        if k == 0:
            if prev is None:
                t = start_transform(graph, first)
            else:
                j = _join_transform(graph, prev, first)
                if j is None:
                    raise SearchError(f"cannot join {_describe(graph, _seg_of(prev))} to "
                                      f"{_describe(graph, first)}: no edge or fresh blend")
                t = compose(prev.place, j)
        else:
            pe = dataclasses.replace(new[k - 1], place=places[-1])
            j = (0.0, 0.0, 0.0) if e.blend is not None and pe.blend is None \
                and e.blend.source == pe.segment else _join_transform(graph, pe, first)
            if j is None:
                raise SearchError(f"cannot join {_describe(graph, _seg_of(new[k - 1]))} to "
                                  f"{_describe(graph, first)}: no edge or fresh blend")
            t = compose(places[-1], j)
        places.append(t)
    drift = None
    if nxt is not None:
        last = dataclasses.replace(new[-1], place=places[-1])
        j = _join_transform(graph, last, _seg_of(nxt) if nxt.blend is None else nxt.blend.source)
        if nxt.blend is not None and last.blend is None and nxt.blend.source == last.segment:
            j = (0.0, 0.0, 0.0)
        if j is None:
            raise SearchError(f"cannot join {_describe(graph, _seg_of(new[-1]))} to the kept "
                              f"{_describe(graph, _seg_of(nxt))}: no edge or fresh blend")
        natural = compose(places[-1], j)
        delta = compose(nxt.place, _inverse(natural))
        m0 = graph.segment_motion(_seg_of(nxt)) if nxt.blend is None else None
        cx, cz = (float(m0.root_positions[0, 0]), float(m0.root_positions[0, 2])) \
            if m0 is not None else (0.0, 0.0)
        px, pz = _apply(natural, cx, cz)
        qx, qz = _apply(nxt.place, cx, cz)
        dth = float(np.angle(np.exp(1j * delta[0])))
        if abs(dth) > 1e-12 or abs(qx - px) > 1e-12 or abs(qz - pz) > 1e-12:
            drift = (dth, qx - px, qz - pz, px, pz)
    total = sum(entry_frames(graph, e) for e in new)
    out = []
    done = 0
    for e, t in zip(new, places, strict=True):
        n = entry_frames(graph, e)
        d = None if drift is None else drift + (done / total, (done + n) / total)
        out.append(dataclasses.replace(e, place=tuple(float(v) for v in t), origin=origin,
                                       anchors=None, drift=d))
        origin += n
        done += n
    if nxt is not None:
        if nxt.origin != origin and nxt.anchors is not None:
            # The kept entry now starts a chunk: it takes the start anchor it shared.
            start = prev_anchor_time(plan, hi)
            if start is not None and (not nxt.anchors or nxt.anchors[0][0] != nxt.origin):
                nxt = dataclasses.replace(nxt, anchors=((float(nxt.origin), start),)
                                          + nxt.anchors)
        elif nxt.anchors and nxt.anchors[0][0] == nxt.origin and lo > 0:
            nxt = dataclasses.replace(nxt, anchors=nxt.anchors[1:])
        entries[hi] = nxt
    return plan.replace(entries=tuple(entries[:lo] + out + entries[hi:]))


def prev_anchor_time(plan: Choreography, i: int) -> float | None:
    """The time of the last anchor before entry ``i`` (the start anchor it shares)."""
    for e in reversed(plan.entries[:i]):
        if e.anchors:
            return float(e.anchors[-1][1])
    return None


def _seg_of(e: Entry) -> int:
    return e.segment if e.blend is None else e.blend.source


# --------------------------------------------------------------------------- searching


def _search_run(graph, plan: Choreography, sets: list[BeatSet], first_set: int,
                prev: Entry | None, nxt: Entry | None, *, seed: int, style: str | None,
                lead: bool, settle: bool, avoid: tuple[int, ...] = ()) -> list[list[Entry]]:
    """Chains for consecutive sets ``first_set ..``, from ``prev`` and into ``nxt``."""
    p = plan.search_params
    tab = _style_tables(graph_tables(graph), graph, style)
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
            what = _describe(graph, start_last) if start_last >= 0 else "the start"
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
                blended = []
                for c in sorted(cands, key=lambda c: c[0])[:32]:
                    fb = fresh_blend(graph, c[2][-1][0], target)
                    if fb is not None:
                        blended.append((c[0] + p.w_transition + fb[1], c[1], c[2], c[3]))
                joined = blended
            if not joined:
                before = _describe(graph, start_last) if start_last >= 0 else "the start"
                raise SearchError(
                    f"cannot join the new beat set {first_set + k} to the kept "
                    f"{_describe(graph, target)}: no chain from {before} ends on a segment "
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
    # The cheapest few complete paths; keep the one leaving the smallest placement offset.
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
        raise SearchError(f"cannot join the new beat sets to the kept {_describe(graph, target)}")
    return [o[1] for o in options]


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
        out = _splice(plan, graph, lo, hi, new)
    except SearchError:
        return math.inf
    d = out.entries[lo].drift
    if d is None:
        return 0.0
    return abs(d[0]) + math.hypot(d[1], d[2])


def _set_runs(plan: Choreography, t0: float, t1: float) -> list[list[int]]:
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
        Only segments of this style (the library's style tags).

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
    >>> new = regenerate(plan, 3.0, 5.0, seed=7, graph=graph)
    >>> new.entries[0] == fill_anchors(plan, graph).entries[0]
    True
    """
    if not (math.isfinite(t0) and math.isfinite(t1) and t0 < t1):
        raise InputError(f"regenerate: the range {t0}-{t1} must be START-END with START < END")
    plan = fill_anchors(plan, graph)
    runs = _set_runs(plan, t0, t1)
    if not runs:
        raise InputError(f"regenerate {t0:g}-{t1:g}: no unpinned beat set overlaps the range "
                         f"(the sets span {plan.beats[0]:.2f}-{plan.beats[-1]:.2f} s)")
    all_sets = plan.beat_sets()
    for r, run in enumerate(runs):
        lo = min(i for i, e in enumerate(plan.entries) if e.set == run[0])
        hi = max(i for i, e in enumerate(plan.entries) if e.set == run[-1]) + 1
        # A kept part cannot start with a blended transition (only its source leads into
        # it): the set it opens is searched again too.
        while hi < len(plan.entries) and plan.entries[hi].set >= 0 and (
                plan.entries[hi].blend is not None
                or graph.segments[plan.entries[hi].segment].transition):
            if plan.entries[hi].pinned:
                raise SearchError(
                    f"cannot regenerate up to the pinned "
                    f"{_describe(graph, _seg_of(plan.entries[hi]))}"
                    f" at {hi}: it is a blended transition, joined only from "
                    f"{_describe(graph, _seg_of(plan.entries[hi - 1]))}; unpin it")
            run = run + [plan.entries[hi].set]
            hi = max(i for i, e in enumerate(plan.entries) if e.set == run[-1]) + 1
        lead = lo > 0 and all(e.set < 0 for e in plan.entries[:lo]) and run[0] == 0
        if lead:
            lo = 0
        settle = run[-1] == len(plan.sets) - 1
        if settle:
            hi = len(plan.entries)
        prev = plan.entries[lo - 1] if lo > 0 else None
        nxt = plan.entries[hi] if hi < len(plan.entries) else None
        pinned_sets = {e.set for e in plan.entries if e.pinned}
        for attempt in range(5):
            old = tuple(e.segment for e in plan.entries[lo:hi])
            try:
                options = _search_run(graph, plan, [all_sets[i] for i in run], run[0], prev,
                                      nxt, seed=int(seed) * 1000003 + r + 7919 * attempt,
                                      style=style, lead=lead or lo == 0, settle=settle,
                                      avoid=old)
                break
            except SearchError:
                # No chain reaches a predecessor of the next kept segment: take the set
                # after it too (while it is not pinned), then try again.
                if attempt == 4:
                    raise
                nxt_set, before = run[-1] + 1, run[0] - 1
                grow_fwd = nxt_set < len(plan.sets) and nxt_set not in pinned_sets
                grow_back = before >= 0 and before not in pinned_sets
                if not (grow_fwd or grow_back):
                    raise
                if grow_back:
                    run = [before] + run
                    lo = 0 if before == 0 else min(
                        i for i, e in enumerate(plan.entries) if e.set == before)
                    prev = plan.entries[lo - 1] if lo > 0 else None
                    lead = lo == 0
                if not grow_fwd:
                    continue
                run = run + [nxt_set]
                settle = run[-1] == len(plan.sets) - 1
                hi = len(plan.entries) if settle else max(
                    i for i, e in enumerate(plan.entries) if e.set == run[-1]) + 1
                while hi < len(plan.entries) and plan.entries[hi].set >= 0 and (
                        plan.entries[hi].blend is not None
                        or graph.segments[plan.entries[hi].segment].transition):
                    if plan.entries[hi].set in pinned_sets:
                        raise
                    run = run + [plan.entries[hi].set]
                    hi = max(i for i, e in enumerate(plan.entries) if e.set == run[-1]) + 1
                nxt = plan.entries[hi] if hi < len(plan.entries) else None
        if style is not None:
            options = [[dataclasses.replace(e, style=style) for e in o] for o in options]
        fresh = [o for o in options if tuple(e.segment for e in o) != old]
        best = min(fresh or options, key=lambda o: (_overlap(o, old),
                                                    _drift_size(plan, graph, lo, hi, o)))
        plan = _splice(plan, graph, lo, hi, best)
    return plan


# --------------------------------------------------------------------------- replace


def candidates(plan: Choreography, i: int, *, graph) -> list[dict]:
    """The segments that fit at entry ``i`` between its neighbours, with their σ.

    A candidate follows entry ``i - 1`` along a graph edge and leads into entry ``i + 1``
    along an edge (``"join": "edge"``) or a fresh blend (``"join": "fresh blend"``, the
    blend's frames counted in σ); σ is the set's length over its chain's natural length
    and must lie within the plan's σ window.

    Returns
    -------
    list of dict
        ``segment``, ``clip``, ``kind``, ``sigma``, ``join``; sorted by ``|log σ|``.
    """
    k = _check_index(plan, i)
    e = plan.entries[k]
    if e.blend is not None:
        raise InputError(f"segment {k} is a fresh blend; replace its neighbours instead")
    tab = graph_tables(graph)
    p = plan.search_params
    prev = plan.entries[k - 1] if k > 0 else None
    nxt = plan.entries[k + 1] if k + 1 < len(plan.entries) else None
    if prev is None:
        options = [d for d, _ in tab.all_starts]
    elif prev.blend is not None:
        options = [prev.blend.target]
    else:
        options = [d for d, _ in tab.succ[prev.segment]]
    mine = [j for j, x in enumerate(plan.entries) if x.set == e.set and
            (e.set >= 0 or x.beat_start == e.beat_start)]
    others = sum(entry_frames(graph, plan.entries[j]) for j in mine if j != k)
    times = plan.beats
    if e.set >= 0:
        a, b, _z = plan.sets[e.set]
        length = times[b] - times[a]
    else:
        length = plan.entries[mine[-1]].t_end - plan.entries[mine[0]].t_start
    out = []
    target = None if nxt is None else (nxt.blend.source if nxt.blend is not None else nxt.segment)
    for d in dict.fromkeys(options):
        if d == e.segment:
            continue
        join = "edge"
        extra = 0
        blend = None
        if target is not None and nxt is not None and nxt.blend is not None:
            if d != nxt.blend.source:
                continue
        elif target is not None and (d, target) not in tab.edge_of:
            fb = fresh_blend(graph, d, target, slack=FRESH_SLACK)
            if fb is None:
                continue
            join, blend, extra = "fresh blend", fb[0], fb[0].k
        sigma = length * graph.fps / (others + tab.frames[d] + extra)
        lo, hi = (p.sigma_min, p.sigma_max) if e.set >= 0 else (1.0, p.lead_sigma_max)
        if not lo <= sigma <= hi:
            continue
        s = graph.segments[d]
        out.append({"segment": int(d), "clip": s.label if s.transition else
                    graph.clip_names[s.clip], "kind": s.kind, "sigma": round(sigma, 4),
                    "join": join, "blend": blend})
    out.sort(key=lambda c: (abs(math.log(c["sigma"])), c["segment"]))
    return out


def replace(plan: Choreography, i: int, segment: int, *, graph) -> Choreography:
    """The plan with entry ``i`` playing ``segment`` (one of :func:`candidates`).

    Raises
    ------
    SearchError
        ``segment`` does not fit between the neighbours; the message names the join.
    """
    plan = fill_anchors(plan, graph)
    k = _check_index(plan, i)
    fit = {c["segment"]: c for c in candidates(plan, k, graph=graph)}
    if int(segment) not in fit:
        e = plan.entries[k]
        prev = plan.entries[k - 1] if k > 0 else None
        nxt = plan.entries[k + 1] if k + 1 < len(plan.entries) else None
        if not 0 <= int(segment) < len(graph.segments):
            raise InputError(f"segment {segment} is not a segment of the graph "
                             f"(0..{len(graph.segments) - 1})")
        tab = graph_tables(graph)
        if prev is not None and prev.blend is None and \
                (prev.segment, int(segment)) not in tab.edge_of:
            a, b = _describe(graph, prev.segment), _describe(graph, int(segment))
        elif nxt is not None:
            a, b = _describe(graph, int(segment)), _describe(graph, _seg_of(nxt))
        else:
            a, b = _describe(graph, _seg_of(e)), _describe(graph, int(segment))
        raise SearchError(f"cannot put segment {segment} at {k}: the join from {a} to {b} "
                          "has no edge, no fresh blend, or sigma leaves its window "
                          f"(see `dancegraph plan PLAN --candidates {k}`)")
    c = fit[int(segment)]
    e = plan.entries[k]
    new = [dataclasses.replace(e, segment=int(segment))]
    if c["blend"] is not None:
        new.append(Entry(-1, e.set, e.beat_start, e.beat_end, (0.0, 0.0, 0.0), 0,
                         blend=c["blend"]))
    # The whole set is re-warped: its entries lose their anchors.
    mine = [j for j, x in enumerate(plan.entries) if x.set == e.set and
            (e.set >= 0 or x.beat_start == e.beat_start)]
    lo, hi = mine[0], mine[-1] + 1
    chain = [plan.entries[j] for j in range(lo, k)] + new + [plan.entries[j]
                                                             for j in range(k + 1, hi)]
    return _splice(plan, graph, lo, hi, chain)


# --------------------------------------------------------------------------- retime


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
    old_t = np.asarray(plan.beats, dtype=np.float64)
    bounds = [a for a, _b, _z in plan.sets] + [plan.sets[-1][1]]
    mapped = [int(np.argmin(np.abs(new_t - old_t[b]))) for b in bounds]
    mapped[0], mapped[-1] = 0, len(new_t) - 1
    new_sets: list[tuple[int, int, float]] = []
    origin_of: list[list[int]] = []          # new set -> old sets
    pending: list[int] = []
    for k in range(len(plan.sets)):
        a, b = mapped[k], mapped[k + 1]
        if new_sets and a < new_sets[-1][1]:
            a = new_sets[-1][1]
        if b <= a:                           # collapsed: merge into a neighbour set
            if new_sets:
                pa, _pb, pz = new_sets[-1]
                new_sets[-1] = (pa, max(_pb, b, a), pz)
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
    p = plan.search_params
    dur = float(duration if duration is not None else plan.duration)
    new_song = dict(song or plan.song)
    new_song["duration"] = dur
    index_of = {old: n for n, olds in enumerate(origin_of) for old in olds}
    entries = []
    origin = 0
    redo: list[int] = []
    for e in plan.entries:
        if e.set >= 0:
            n = index_of[e.set]
            a, b, _z = new_sets[n]
            e2 = dataclasses.replace(e, set=n, beat_start=a, beat_end=b)
        elif e.beat_start > 0:
            last = len(new_t) - 1
            e2 = dataclasses.replace(e, beat_start=last, beat_end=last)
        else:
            e2 = e
        e2 = dataclasses.replace(e2, origin=origin, anchors=None)
        origin += entry_frames(graph, e2)
        entries.append(e2)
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
        out = fill_anchors(out, graph)
        s = int(plan.seed if seed is None else seed)
        for n in redo:
            a, b, _z = out.sets[n]
            t0, t1 = out.beats[a], out.beats[b]
            mid = 0.5 * (t0 + t1)
            out = regenerate(out, mid - 1e-6, mid + 1e-6, seed=s + n, graph=graph)
    return out
