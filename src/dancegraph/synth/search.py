"""Beat-matched choreography: the paper's section 5.4 [1]_, made sound.

* :func:`choreograph`: a song's beats and a motion graph in, a :class:`Dance` out: the
  beat sets (:mod:`~dancegraph.synth.plan`), the search, the warp
  (:func:`~dancegraph.synth.warp.realise`) of the cheapest paths and the rerank by Beat
  Align Score, foot locking and the report (:mod:`~dancegraph.synth.report`).
* :func:`search_path`: the beam search over the sets, one set at a time
  (:func:`~dancegraph.synth.beam.fill`), with its retry and one-set backtrack, the calm
  start and the settle.
* :class:`SearchParams` (:mod:`~dancegraph.synth.params`) holds every knob; the graph's
  tables come from :func:`~dancegraph.synth.tables.graph_tables`.

Re-exported here: :class:`BeatSet`, :func:`plan_beat_sets`, :func:`set_intensity`,
:class:`SearchedPath`.

Examples
--------
A dance of the built-in example graph (every set filled, σ within its window); an
unknown search parameter is refused by name:

>>> from dancegraph.examples import example_beats, example_graph
>>> beats, graph = example_beats(), example_graph()
>>> dance = choreograph(beats, graph, rng=np.random.default_rng(0))
>>> dance.report["metrics"]["beat_sets_filled"], dance.motion.n_frames
(1.0, 255)
>>> all(0.8 <= s["sigma"] <= 1.25 for s in dance.report["segments"] if s["set"] >= 0)
True
>>> choreograph(beats, graph, rng=np.random.default_rng(0), w_beats=2)
Traceback (most recent call last):
    ...
dancegraph.errors.InputError: unknown search parameter 'w_beats' (did you mean 'w_beat'?)

References
----------
.. [1] K.-M. Chen, S.-T. Shen, S. D. Prior, "Using music and motion analysis to
   construct 3D animations and visualizations", Digital Creativity 19(2), 2008.
.. [2] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002.
.. [3] T. Kim, S. I. Park, S. Y. Shin, "Rhythmic-motion synthesis based on motion-beat
   analysis", ACM Trans. Graphics (SIGGRAPH) 22(3), 2003.
.. [4] R. Li, S. Yang, D. A. Ross, A. Kanazawa, "AI choreographer: music conditioned 3D
   dance generation with AIST++" (FACT), ICCV 2021.
.. [5] L. Siyao et al., "Bailando: 3D dance generation by actor-critic GPT with
   choreographic memory", CVPR 2022.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError, SearchError
from ..metrics.motion import bas_bailando, bas_fact, motion_beats
from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion
from .beam import Beam, FillQuery, SearchedPath, Uniforms, fill, lead_in, make_beam, select
from .footlock import find_legs
from .params import SearchParams
from .plan import BeatSet, plan_beat_sets, set_intensity
from .report import baseline_walk, dance_report, locked_motion, structure_report
from .structured import W_MOTIF, StructuredFill, StructuredPlan, structured_sets
from .tables import GraphTables, graph_tables
from .warp import Realisation, realise

__all__ = [
    "Dance",
    "BeatSet",
    "SearchParams",
    "SearchedPath",
    "plan_beat_sets",
    "set_intensity",
    "search_path",
    "choreograph",
]

ParamsArg = SearchParams | Mapping[str, Any] | None


@dataclass(frozen=True)
class Dance:
    """A choreography: the motion and its report.

    Attributes
    ----------
    motion : Motion
        The foot-locked dance at the output fps, as long as the music.
    report : dict
        ``report.json``'s content (``schema``, ``music``, ``bpm``, ``beats``,
        ``downbeats``, ``segments``, ``metrics``).
    path : list of int
        Segment indices played, in order (lead-in and tail included).
    unlocked : Motion
        The motion before foot locking.
    sets : list of BeatSet
        The beat sets danced, when they follow the song's structure (else empty).
    timings : dict
        Seconds spent in ``search``, ``warp``, ``foot_lock``, ``metrics`` and
        ``baseline``.
    """

    motion: Motion
    report: dict
    path: list[int] = field(default_factory=list)
    unlocked: Motion | None = None
    timings: dict = field(default_factory=dict)
    sets: list = field(default_factory=list)


# --------------------------------------------------------------------------- search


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


def _unwind(tab: GraphTables, beam: Beam, lead_seconds: float, settled: bool,
            p: SearchParams, u: Uniforms) -> SearchedPath:
    """A complete beam path as its chains, with the calm start drawn before them.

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
        lead = lead_in(tab, first, lead_seconds, p.lead_sigma_max, p.rank_bias, u)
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
        cands = fill(tab, beams, FillQuery(tail, 1.0, p.lead_sigma_max, 0.0, 0.02,
                                           tiny_only=True), p, u)
        if cands:
            beams = select(cands, beams, p.beam, p.repeat_window)
            settled = True
    return [_unwind(tab, b, lead_in, settled, p, u)
            for b in sorted(beams, key=lambda b: b.cost)[:max(1, int(n_paths))]]


# --------------------------------------------------------------------------- the dance


def beats_in_song(beats, duration: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """The beats inside ``[0, duration]``, their strengths, and the duration (s).

    Returns
    -------
    times, strength : ndarray
        ``strength`` is empty when ``beats`` has none per beat.
    duration : float
        As given, or the last beat plus one beat interval.

    Raises
    ------
    InputError
        Fewer than two beats, or beats out of order.
    """
    times = np.asarray(beats.times, dtype=np.float64)
    if duration is None:
        duration = float(times[-1] + (np.median(np.diff(times)) if len(times) > 1 else 0.0))
    inside = (times >= 0) & (times <= duration)
    times = times[inside]
    strength = np.asarray(getattr(beats, "strength", ()), dtype=np.float64)
    strength = strength[inside] if len(strength) == len(inside) else np.zeros(0)
    if len(times) < 2:
        raise InputError(
            f"the music is shorter than two beats ({len(times)} beat(s) in {duration:.2f} s); "
            "nothing to dance to (give a longer song, --beats or --bpm)")
    if np.any(np.diff(times) <= 0):
        raise InputError("beat times must be strictly increasing")
    return times, strength, duration


def choose_beat_sets(tab: GraphTables, times: np.ndarray, strength: np.ndarray,
               downbeats: np.ndarray, envelope, p: SearchParams) -> list[BeatSet]:
    """The song's beat sets with their intensities (:mod:`dancegraph.synth.plan`).

    Returns
    -------
    list of BeatSet
        Covering every beat interval; set lengths near ``p.set_seconds`` (default 1.5 x
        the graph's median regular segment).
    """
    shortest = 0.0 if p.distortion == "eq5" else p.sigma_min * tab.min_frames / tab.fps
    spans = plan_beat_sets(times, set_seconds=p.set_seconds or 1.5 * tab.median_regular,
                           downbeats=downbeats, sizes=tuple(p.set_sizes),
                           switch_penalty=p.switch_penalty, min_seconds=shortest)
    z = set_intensity(spans, times, strength=strength if len(strength) == len(times) else None,
                      envelope=envelope)
    return [BeatSet(a, b, float(times[a]), float(times[b]), float(z[i]))
            for i, (a, b) in enumerate(spans)]


def _rerank(graph, found: list[SearchedPath], sets: list[BeatSet], times: np.ndarray,
            tail: float, duration: float, n_out: int, fps: float,
            p: SearchParams) -> Realisation:
    """Warp every found path and keep the best Beat Align Score (FACT [4]_ + Bailando [5]_).

    Returns
    -------
    Realisation
        Of the best-scoring path (ties keep the cheaper one); with one path, that path
        unscored.
    """
    best: tuple[float, Realisation] | None = None
    for cand in found:
        real = realise(graph, cand, sets, times, tail, n_out, fps, p)
        score = 0.0
        if len(found) > 1:
            mb = motion_beats(forward_kinematics(real.motion)[:, ~graph.skeleton.end_sites], fps)
            score = bas_fact(mb, times) + bas_bailando(mb, times, duration=duration)
        if best is None or score > best[0] + 1e-12:
            best = (score, real)
    assert best is not None
    return best[1]


class _Laps:
    """Seconds between calls: ``lap("search")`` records the time since the last lap."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self.clock = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name], self.clock = now - self.clock, now


def choreograph(beats, graph, *, rng: np.random.Generator, duration: float | None = None,
                fps: float = 30.0, music: str = "",
                envelope: tuple[np.ndarray, float] | None = None, lock_feet: bool = True,
                baseline: bool = True, params: ParamsArg = None, structure: Any = None,
                **overrides: Any) -> Dance:
    """Choreograph a dance to ``beats`` from the motion ``graph`` (see the module's examples).

    Parameters
    ----------
    beats : Beats
        ``times`` (s), ``bpm``, ``downbeats`` and ``strength`` (both may be empty).
    graph : MotionGraph
    rng : numpy.random.Generator
        The only source of randomness (the search's draws and the baseline walk).
    duration, fps, music, envelope, lock_feet, baseline
        Seconds of music (default: last beat plus one interval); output frame rate; the
        music's name (report); onset envelope and its frame rate (set intensity); apply
        foot locking; also score a beat-blind random walk.
    structure : Structure, optional
        The song's structure, followed when ``params.structure`` (:func:`dance_sets`).
    params : SearchParams or mapping, optional; **overrides
        Search parameters (:class:`SearchParams`; an unknown name is an InputError).

    Returns
    -------
    Dance of ``round(duration * fps)`` frames at ``fps``.

    Raises
    ------
    InputError, SearchError
        Fewer than two beats, a bad or unknown parameter; beat sets the graph cannot fill.
    """
    p = SearchParams.from_kwargs(params, **overrides)
    times, strength, duration = beats_in_song(beats, duration)
    downbeats = np.asarray(getattr(beats, "downbeats", ()), dtype=np.float64)
    sets, plan = dance_sets(graph, times, strength, downbeats, envelope, structure, p)
    baseline_seed = int(rng.integers(2 ** 63 - 1))
    lap = _Laps()
    tail = float(duration - times[-1])
    found = _search_paths(graph, sets, plan, rng, times, tail, duration, p)
    lap("search")
    n_out = max(1, int(round(duration * fps)))
    real = _rerank(graph, found, sets, times, tail, duration, n_out, fps, p)
    legs = find_legs(graph.skeleton)
    lap("warp")
    motion, contacts, pos_u = locked_motion(real.motion, legs, lock_feet)
    lap("foot_lock")
    report = dance_report(graph, real, motion, legs, contacts, pos_u, sets, beats=beats,
                          times=times, downbeats=downbeats, duration=duration, music=music,
                          sigma_window=(p.sigma_min, p.sigma_max))
    if plan is not None:
        report.update(structure_report(graph, plan, structure, motion, report, p))
    lap("metrics")
    if baseline:
        report["metrics"]["baseline_random_walk"] = baseline_walk(
            graph, n_out, fps, times, sets, legs, lock_feet, np.random.default_rng(baseline_seed))
    lap("baseline")
    return Dance(motion=motion, report=report, path=real.path, unlocked=real.motion,
                 timings=lap.timings, sets=list(plan.sets) if plan is not None else [])


def dance_sets(graph, times: np.ndarray, strength: np.ndarray, downbeats: np.ndarray,
               envelope, structure: Any, p: SearchParams
               ) -> tuple[list[BeatSet], StructuredPlan | None]:
    """The beat sets a dance fills, and the structure's plan of them.

    With a ``structure`` and ``p.structure`` the sets follow bars, phrases and sections,
    with repeated motifs (``repeats``), energy per bar and one style per section
    (:func:`~dancegraph.synth.structured.structured_sets`); else they are
    :func:`choose_beat_sets`'s and the plan is None.
    """
    tab = graph_tables(graph)
    if structure is not None and p.structure:
        plan = structured_sets(graph, tab, times, downbeats, structure, p)
        return plan.sets, plan
    return choose_beat_sets(tab, times, strength, downbeats, envelope, p), None


def _search_paths(graph, sets: list[BeatSet], plan: StructuredPlan | None,
                  rng: np.random.Generator, times: np.ndarray, tail: float, duration: float,
                  p: SearchParams) -> list[SearchedPath]:
    """The cheapest paths the rerank chooses from (one for a long song); with repeated
    motifs only those within half a motif's cost of the cheapest, so that the rerank by
    Beat Align Score cannot trade a repeat's motif away."""
    n_paths = max(1, int(p.rerank)) if duration <= p.rerank_max_seconds else 1
    found = search_path(graph, sets, rng=rng, lead_in=float(times[0]), tail=tail,
                        beat_times=times, n_paths=n_paths, params=p, plan=plan)
    if plan is not None and plan.repeats != "off" and any(r.motif is not None
                                                          for r in plan.roles):
        found = [f for f in found if f.cost <= found[0].cost + W_MOTIF / 2] or found[:1]
    return found
