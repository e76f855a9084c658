"""Beat-matched choreography: the paper's section 5.4 [1]_, made sound.

* :func:`choreograph`: a song's beats and a motion graph in, a :class:`Dance` out: the
  beat sets (:mod:`~dancegraph.synth.plan`), the search, the warp
  (:func:`~dancegraph.synth.warp.realise`) of the cheapest paths and the rerank by Beat
  Align Score, foot locking and the report (:mod:`~dancegraph.synth.report`).
* :func:`search_path` (:mod:`~dancegraph.synth.setsearch`): the beam search over the
  sets, one set at a time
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

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..metrics.motion import bas_bailando, bas_fact, motion_beats
from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion
from .beam import SearchedPath
from .footlock import find_legs
from .fresh import augmented_graph
from .params import SearchParams
from .plan import BeatSet, plan_beat_sets, set_intensity
from .report import baseline_walk, dance_report, locked_motion, structure_report
from .setsearch import ParamsArg, search_path
from .structured import W_MOTIF, StructuredPlan, repeat_notes, structured_sets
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
    played_graph : MotionGraph or None
        When ``--repeats vary`` played fresh blends (joins the graph does not hold,
        :mod:`~dancegraph.synth.fresh`): the graph with them as transitions, numbered
        after the graph's own segments (``path`` refers to it); else None.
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
    played_graph: Any = None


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
            f"a dance needs two beats or more: {len(times)} beat(s) in {duration:.2f} s of "
            "music (a song shorter than two beats, or too few beats given); give a longer "
            "song, --beats or --bpm")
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
    beats, graph : Beats (``times`` s, ``bpm``, ``downbeats``, ``strength``), MotionGraph
    rng : numpy.random.Generator
        The only source of randomness (the search's draws, the baseline walk).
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
    lap, tail = _Laps(), float(duration - times[-1])
    found = _search_paths(graph, sets, plan, rng, times, tail, duration, p)
    lap("search")
    played, n_out = _played_graph(graph, plan), max(1, int(round(duration * fps)))
    real = _rerank(played, found, sets, times, tail, duration, n_out, fps, p)
    legs = find_legs(graph.skeleton)
    lap("warp")
    motion, contacts, pos_u = locked_motion(real.motion, legs, lock_feet)
    lap("foot_lock")
    report = dance_report(played, real, motion, legs, contacts, pos_u, sets, beats=beats,
                          times=times, downbeats=downbeats, duration=duration, music=music,
                          sigma_window=(p.sigma_min, p.sigma_max))
    if plan is not None:
        plan.notes.extend(repeat_notes(plan, graph_tables(played), real.segments))
        report.update(structure_report(played, plan, structure, motion, report, p))
    lap("metrics")
    if baseline:
        report["metrics"]["baseline_random_walk"] = baseline_walk(
            graph, n_out, fps, times, sets, legs, lock_feet, np.random.default_rng(baseline_seed))
    lap("baseline")
    return Dance(motion=motion, report=report, path=real.path, unlocked=real.motion,
                 timings=lap.timings, sets=list(plan.sets) if plan is not None else [],
                 played_graph=None if played is graph else played)


def _played_graph(graph, plan: StructuredPlan | None):
    """The graph the dance is played on: with the fresh blends of ``--repeats vary`` and
    ``mirror`` as transitions (:func:`~dancegraph.synth.fresh.augmented_graph`), else ``graph``."""
    if plan is None or plan.fresh is None:
        return graph
    return augmented_graph(graph, plan.fresh)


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
