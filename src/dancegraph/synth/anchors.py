"""The time map's anchors of a plan's entries, found as :func:`~dancegraph.synth.warp.realise` does.

* :func:`world_frames`: the entries' frames placed in the world (drift eased in).
* :func:`apply_drift`: an entry's floor correction, eased over its frames.
* :func:`fill_anchors`: a plan with every missing anchor computed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..motion import quat
from ..motion.skeleton import Motion
from .params import SearchParams
from .plan import BeatSet
from .plandata import Choreography, entry_frames, entry_motion, entry_spans
from .tables import graph_tables
from .warp import join_bounds, map_anchors, set_bounds, uniform_bounds

__all__ = ["world_frames", "apply_drift", "fill_anchors"]


def world_frames(graph, plan: Choreography, idx: list[int]
                 ) -> tuple[np.ndarray, np.ndarray, Motion]:
    """The entries' frames placed in the world (root positions, rotations), as
    :func:`~dancegraph.synth.warp.assemble_source` places them, drift applied; and the
    same frames as a Motion (with the graph's translation tracks, if any)."""
    motions = [entry_motion(graph, plan.entries[i]) for i in idx]
    n = np.array([m.n_frames for m in motions])
    tr = np.repeat(np.asarray([plan.entries[i].place for i in idx], dtype=np.float64), n, axis=0)
    q = quat.yaw_quat(tr[:, 0])
    rp = quat.qrot(q, np.concatenate([m.root_positions for m in motions]))
    rp[:, 0] += tr[:, 1]
    rp[:, 2] += tr[:, 2]
    rot = np.concatenate([m.rotations for m in motions])
    rot[:, 0] = quat.qmul(q, rot[:, 0])
    off = 0
    for i, m in zip(idx, motions, strict=True):
        d = plan.entries[i].drift
        if d is not None:
            apply_drift(rp[off:off + m.n_frames], rot[off:off + m.n_frames], d)
        off += m.n_frames
    tr = (np.concatenate([m.translations for m in motions])  # type: ignore[misc]
          if motions[0].translation_joints else None)
    return rp, rot, motions[0].with_arrays(rp, rot, translations=tr)


def apply_drift(rp: np.ndarray, rot: np.ndarray, drift: tuple[float, ...]) -> None:
    """Ease a floor correction in over the frames, in place.

    ``drift = (dθ, dx, dz, px, pz, a0, a1)``: frame j of n gets the fraction
    ``α = a0 + (a1 - a0) j / n`` of the rigid floor move "turn by dθ about the pivot
    (px, pz), then shift by (dx, dz)".
    """
    dth, dx, dz, px, pz, a0, a1 = drift
    n = len(rp)
    alpha = a0 + (a1 - a0) * np.arange(n) / max(n, 1)
    q = quat.yaw_quat(alpha * dth)
    rel = rp.copy()
    rel[:, 0] -= px
    rel[:, 2] -= pz
    rel[:, 1] = 0.0
    moved = quat.qrot(q, rel)
    rp[:, 0] = moved[:, 0] + px + alpha * dx
    rp[:, 2] = moved[:, 2] + pz + alpha * dz
    rot[:, 0] = quat.qmul(q, rot[:, 0])


def _compute_anchors(graph, plan: Choreography, idx: list[int], times: np.ndarray,
                     p: SearchParams, first_time: float | None) -> list[list]:
    """Anchors of consecutive entries ``idx`` (whole sets), as ``realise`` finds them.

    Returns per entry the list of its anchors ``[frame, time]`` (source frames in the
    entries' numbering, starting at ``plan.entries[idx[0]].origin``); the first entry
    also holds the start anchor.
    """
    tab = graph_tables(graph)
    spans: list[tuple[np.ndarray, np.ndarray | None]] = []
    tail = plan.duration - float(times[-1])
    for span in entry_spans(plan, idx):
        e0 = plan.entries[span[0]]
        if e0.set < 0:
            lead = e0.beat_start == 0 and span[0] == 0
            t0, length = (0.0, float(times[0])) if lead else (float(times[-1]), tail)
        else:
            a, s_b, z = plan.sets[e0.set]
            s = BeatSet(a, s_b, float(times[a]), float(times[s_b]), z)
            t0, length = s.t0, s.length
        if any(plan.entries[i].blend is not None for i in span):
            # A fresh blend is no graph segment: the span is filled at one sigma.
            nat = [entry_frames(graph, plan.entries[i]) for i in span]
            cum = np.concatenate([[0.0], np.cumsum(nat)]).astype(float)
            spans.append((t0 + length * cum / cum[-1], None))
            continue
        chain = tuple((plan.entries[i].segment, -1) for i in span)
        spans.append(set_bounds(tab, chain, times, s, p) if e0.set >= 0
                     else (uniform_bounds(tab, chain, t0, length), None))
    bounds, fixed = join_bounds(spans, first_time)
    rp, rot, first = world_frames(graph, plan, idx)
    source = first.with_arrays(rp, rot, fps=float(graph.fps), name="dance")
    n = [entry_frames(graph, plan.entries[i]) for i in idx]
    offsets = np.concatenate([[0], np.cumsum(n)]).astype(np.float64)
    a_frames, a_times, _smooth = map_anchors(source, offsets, bounds, fixed, times, p)
    origin = plan.entries[idx[0]].origin
    if origin:
        a_frames = a_frames + origin
        offsets = offsets + origin
    per: list[list] = [[] for _ in idx]
    k = 0
    for f, t in zip(a_frames.tolist(), a_times.tolist(), strict=True):
        while k + 1 < len(idx) and f > offsets[k + 1]:
            k += 1
        per[k].append([f, t])
    return per


def fill_anchors(plan: Choreography, graph) -> Choreography:
    """The plan with every missing anchor computed (runs of entries without anchors)."""
    if all(e.anchors is not None for e in plan.entries):
        return plan
    times = np.asarray(plan.beats, dtype=np.float64)
    p = plan.search_params
    entries = list(plan.entries)
    i = 0
    while i < len(entries):
        if entries[i].anchors is not None:
            i += 1
            continue
        j = i
        while j < len(entries) and entries[j].anchors is None:
            j += 1
        idx = list(range(i, j))
        starts_chunk = i == 0 or entries[i].origin != entries[i - 1].origin + entry_frames(
            graph, entries[i - 1])
        first_time = None if starts_chunk or i == 0 else float(entries[i - 1].anchors[-1][1])
        tmp = plan.replace(entries=tuple(entries))
        per = _compute_anchors(graph, tmp, idx, times, p, first_time)
        if not starts_chunk:
            per[0] = per[0][1:]            # the run's start anchor is the previous entry's
        for k, a in zip(idx, per, strict=True):
            entries[k] = dataclasses.replace(entries[k], anchors=tuple(tuple(x) for x in a))
        i = j
    return plan.replace(entries=tuple(entries))
