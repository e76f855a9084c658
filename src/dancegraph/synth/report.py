"""What a dance reports: ``report.json``'s content, its metrics and the random-walk baseline.

* :func:`locked_motion`: the foot-locked motion and its contacts (used by the dance and
  the baseline alike).
* :func:`segment_rows`: the report's ``segments``.
* :func:`sets_filled`: the share of beat sets filled on their beats within σ bounds.
* :func:`dance_report`: the whole report (beats, segments, metrics).
* :func:`baseline_walk`: the metrics of a beat-blind random walk of the same length,
  the peer every dance is compared with.
"""

from __future__ import annotations

import math

import numpy as np

from ..graph.walk import random_walk
from ..metrics.motion import dance_metrics
from ..metrics.structure import (
    DEFINITIONS,
    diversity,
    energy_corr,
    motif_changes,
    motif_repeat,
    style_compliance,
    style_switches_within_sections,
)
from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion
from .footlock import foot_lock
from .plan import BeatSet
from .tables import graph_tables
from .warp import PlayedSegment, Realisation, assemble_source, time_warp

#: ``report.json``'s schema. 2: ``t_start``/``t_end``, ``sigma`` and ``beat_sets_filled``
#: come from the time map the motion is sampled with (the smooth one included), not from
#: the plan's straight lines.
#: 3: ``structure`` (bars, meter, phrases, sections; None when the dance does not follow
#: the song's structure), the structure metrics (:mod:`dancegraph.metrics.structure`),
#: ``definitions`` of them and ``notes``.
REPORT_SCHEMA = 3

__all__ = ["REPORT_SCHEMA", "locked_motion", "segment_rows", "sets_filled", "dance_report",
           "baseline_walk", "structure_report"]


def locked_motion(unlocked: Motion, legs, enabled: bool = True):
    """Foot-lock ``unlocked`` (when ``enabled`` and the skeleton has legs).

    Parameters
    ----------
    unlocked : Motion
    legs : list
        From :func:`dancegraph.synth.footlock.find_legs` (empty: nothing to lock).
    enabled : bool

    Returns
    -------
    motion : Motion
        Locked (or ``unlocked`` itself).
    contacts : ndarray or None
        The contacts found (None when not locked).
    positions : ndarray
        Joint positions of ``unlocked``.
    """
    pos_u, grot_u = forward_kinematics(unlocked, return_rotations=True)
    if enabled and legs:
        motion, contacts = foot_lock(unlocked, legs=legs, positions=pos_u, grotations=grot_u)
        return motion, contacts, pos_u
    return unlocked, None, pos_u


def segment_rows(graph, played: list[PlayedSegment]) -> list[dict]:
    """The report's ``segments``: per played segment its set, beats, times, clip and σ.

    Parameters
    ----------
    graph : MotionGraph
    played : list of PlayedSegment

    Returns
    -------
    list of dict
        Keys ``set``, ``beat_start``, ``beat_end``, ``t_start``, ``t_end``, ``clip``,
        ``frame_start``, ``frame_end``, ``kind``, ``transition``, ``sigma``.
    """
    segments = []
    for r in played:
        seg = graph.segments[r.segment]
        natural = seg.n_frames / graph.fps
        segments.append({
            "set": r.set, "beat_start": r.beat_start, "beat_end": r.beat_end,
            "t_start": round(r.t_start, 6), "t_end": round(r.t_end, 6),
            "clip": seg.label if seg.transition else graph.clip_names[seg.clip],
            "frame_start": int(seg.src_start), "frame_end": int(seg.src_stop),
            "kind": seg.kind, "transition": bool(seg.transition),
            "sigma": round((r.t_end - r.t_start) / natural, 6),
        })
    return segments


def sets_filled(sets: list[BeatSet], played: list[PlayedSegment], segments: list[dict],
                smin: float, smax: float) -> float:
    """Share of beat sets whose segments start and end on the set's beats, σ in bounds.

    ``played`` holds the times of the time map the motion is sampled with
    (:func:`dancegraph.synth.warp.realise`), so a set counts only when the motion
    itself plays its first segment's start and its last segment's end on the beats.

    Parameters
    ----------
    sets : list of BeatSet
    played : list of PlayedSegment
    segments : list of dict
        :func:`segment_rows` of ``played`` (for the rounded σ).
    smin, smax : float
        The σ window.

    Returns
    -------
    float
        In [0, 1] (0 without sets).
    """
    if not sets:
        return 0.0
    ok = 0
    for i, s in enumerate(sets):
        mine = [k for k, r in enumerate(played) if r.set == i]
        if not mine:
            continue
        t0, t1 = played[mine[0]].t_start, played[mine[-1]].t_end
        sig = [segments[k]["sigma"] for k in mine]
        if (abs(t0 - s.t0) < 1e-6 and abs(t1 - s.t1) < 1e-6
                and all(smin - 1e-6 <= g <= smax + 1e-6 for g in sig)):
            ok += 1
    return ok / len(sets)


def dance_report(graph, real: Realisation, motion: Motion, legs, contacts,
                 positions_before: np.ndarray, sets: list[BeatSet], *, beats, times: np.ndarray,
                 downbeats: np.ndarray, duration: float, music: str, sigma_window: tuple,
                 ) -> dict:
    """``report.json``'s content (without the baseline): beats, segments and metrics.

    Parameters
    ----------
    graph : MotionGraph
    real : Realisation
        The dance before foot locking.
    motion : Motion
        The foot-locked dance.
    legs, contacts, positions_before
        From :func:`locked_motion`.
    sets : list of BeatSet
    beats : Beats
        For its ``bpm``.
    times, downbeats : ndarray
        The beats danced to, the downbeats (s).
    duration : float
        Seconds of music.
    music : str
        Its name.
    sigma_window : (float, float)
        ``(sigma_min, sigma_max)``.

    Returns
    -------
    dict
        ``schema``, ``music``, ``bpm``, ``beats``, ``downbeats``, ``segments``, ``metrics``.
    """
    segments = segment_rows(graph, real.segments)
    in_sets = [i for i, r in enumerate(real.segments) if r.set >= 0]
    rows = real.segments
    metrics = dance_metrics(
        real.motion, motion, legs, contacts, times, graph,
        sigmas=np.array([segments[i]["sigma"] for i in in_sets]),
        durations=np.array([rows[i].t_end - rows[i].t_start for i in in_sets]),
        transition=np.array([segments[i]["transition"] for i in in_sets], dtype=bool),
        join_times=np.asarray(real.bounds[1:-1]), segment_ids=np.asarray(real.path),
        sets_filled=sets_filled(sets, rows, segments, *sigma_window),
        positions_before=positions_before)
    return {
        "schema": REPORT_SCHEMA,
        "music": music,
        "bpm": float(beats.bpm),
        "beats": [round(float(t), 6) for t in times],
        "downbeats": [round(float(t), 6) for t in downbeats if 0 <= t <= duration],
        "segments": segments,
        "metrics": metrics,
        "structure": None,
        "notes": [],
    }


def baseline_walk(graph, n_out: int, fps: float, times: np.ndarray, sets: list[BeatSet], legs,
                  lock: bool, rng: np.random.Generator) -> dict:
    """Metrics of a beat-blind random walk of the same length on the same song.

    The walk (:func:`dancegraph.graph.walk.random_walk`) plays every segment at its
    natural speed, foot-locked as the dance is; a beat set counts as filled when
    both its beats fall on segment boundaries (within half an output frame).

    Parameters
    ----------
    graph : MotionGraph
    n_out : int
        Output frames.
    fps : float
        Output frame rate.
    times : ndarray
        Beat times (s).
    sets : list of BeatSet
    legs : list
    lock : bool
        Lock the feet.
    rng : numpy.random.Generator

    Returns
    -------
    dict
        As :func:`dancegraph.metrics.motion.dance_metrics`.
    """
    tab = graph_tables(graph)
    n_graph = int(math.ceil(n_out / fps * graph.fps)) + 1
    path = [int(i) for i in random_walk(graph, n_graph, rng)]
    source, offsets = assemble_source(graph, path)
    bounds = offsets / graph.fps
    unlocked = time_warp(source, offsets, bounds, n_out, fps)
    motion, contacts, pos_u = locked_motion(unlocked, legs, lock)
    duration = n_out / fps
    keep = bounds[:-1] < duration
    nat = np.diff(bounds)[keep]
    seg_ids = np.asarray(path)[keep]
    trans = np.array([tab.trans[i] for i in seg_ids], dtype=bool)
    half = 0.5 / fps
    filled = 0
    for s in sets:
        near0 = np.min(np.abs(bounds - s.t0)) <= half
        near1 = np.min(np.abs(bounds - s.t1)) <= half
        filled += int(near0 and near1)
    return dance_metrics(
        unlocked, motion, legs, contacts, times, graph,
        sigmas=np.ones(len(nat)), durations=nat, transition=trans,
        join_times=bounds[1:][bounds[1:] < duration], segment_ids=seg_ids,
        sets_filled=filled / len(sets) if sets else 0.0, positions_before=pos_u)


def structure_report(graph, plan, structure, motion: Motion, report: dict, p) -> dict:
    """The report's structure part: ``structure``, the structure metrics, their
    ``definitions`` and ``notes``.

    Parameters
    ----------
    graph : MotionGraph
    plan : StructuredPlan
        :func:`dancegraph.synth.structured.structured_sets`' plan.
    structure : Structure
    motion : Motion
        The dance as played (foot-locked).
    report : dict
        The report so far (its ``segments`` and ``metrics``).
    p : SearchParams

    Returns
    -------
    dict
        ``structure`` (``bars``, ``meter``, ``phrases``, ``sections``, ``repeats``,
        ``styles``: each section's style, ``library_styles``), ``metrics`` (the existing
        ones plus ``motif_repeat``, ``energy_corr``, ``diversity``, ``big_kept``,
        ``tiny_changed``, ``style_switches_within_sections``, ``style_compliance``),
        ``definitions`` and ``notes``.
    """
    pos = forward_kinematics(motion)
    keep = ~graph.skeleton.end_sites
    secs = [(s.start, s.end, s.label) for s in structure.sections]
    beats = np.asarray(report["beats"], dtype=np.float64)
    segs = report["segments"]
    sec_tags: dict[int, dict[str, int]] = {}
    for r in segs:
        if r["set"] < 0 or r["transition"] or r["set"] >= len(plan.roles):
            continue
        counts = sec_tags.setdefault(plan.roles[r["set"]].section, {})
        for t in plan.styles.get(r["clip"], ()):
            counts[t] = counts.get(t, 0) + 1
    sec_style = {k: max(c, key=lambda t: (c[t], t)) if c else None
                 for k, c in sec_tags.items()}
    per_set: dict[int, list] = {}
    big: dict = {}
    for r in segs:
        if r["set"] < 0 or r["transition"]:
            continue
        ident = (r["clip"].removesuffix("~m"), r["frame_start"], r["frame_end"])
        per_set.setdefault(r["set"], []).append(ident)
        big[ident] = r["kind"] == "big"
    firsts, repeats = [], []
    for i, role in enumerate(plan.roles):
        if role.motif is not None:
            firsts.append(per_set.get(role.motif, []))
            repeats.append(per_set.get(i, []))
    big_kept, tiny_changed = motif_changes(firsts, repeats, big) if firsts else (None, None)
    lib_styles = sorted({t for tags in plan.styles.values() for t in tags})
    metrics = dict(report["metrics"])
    metrics.update({
        "motif_repeat": motif_repeat(motion, beats, secs, mirrored=plan.repeats == "mirror",
                                     positions=pos),
        "energy_corr": energy_corr(motion, structure.bars, structure.end,
                                   structure.bar_energy, positions=pos),
        "diversity": diversity(pos[:, keep], motion.fps),
        "big_kept": big_kept,
        "tiny_changed": tiny_changed,
        "style_switches_within_sections": style_switches_within_sections(segs, secs,
                                                                         plan.styles),
        "style_compliance": style_compliance(segs, plan.styles, list(p.style) or lib_styles)
        if lib_styles else None,
    })
    st = {
        "bars": [round(float(t), 6) for t in structure.bars],
        "meter": int(structure.meter),
        "phrases": [{"start": round(a, 6), "end": round(b, 6)} for a, b in structure.phrases],
        "sections": [{"start": round(s.start, 6), "end": round(s.end, 6), "label": s.label,
                      "style": sec_style.get(k)} for k, s in enumerate(structure.sections)],
        "repeats": plan.repeats,
        "style": list(p.style),
        "library_styles": lib_styles,
    }
    defs = {k: DEFINITIONS[k] for k in ("motif_repeat", "energy_corr", "diversity",
                                        "big_kept", "tiny_changed",
                                        "style_switches_within_sections")}
    defs["style_compliance"] = DEFINITIONS["style_compliance"] + (
        " (--style, else any style of the library)")
    notes = list(structure.notes) + list(plan.notes)
    return {"structure": st, "metrics": metrics, "definitions": defs, "notes": notes}
