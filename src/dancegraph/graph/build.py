"""Building the motion graph: key-pose segments joined by natural succession and blends.

Build, in stages (each a function of arrays and parameters)::

    clips ─ resample to fps ─ FK ─ segment (key poses, big/tiny)
          ─ node windows ─ all-pairs distance (blocks) ─ best targets below threshold
          ─ alignment (θ, x0, z0) ─ transition segments ─ largest strongly connected part

Transitions kept: for each end node, its ``max_out`` nearest start nodes (excluding its
natural successor and start nodes of the same clip whose lead-in window begins less than
``max(k, min_seconds·fps)`` frames from the end node: mere time skips), of those only
the ones with distance at most the threshold: ``threshold`` m² if given, else the
``threshold_percentile``-th percentile of all valid (end, start) pair distances of the
library (estimated from at most 2 million evenly strided pairs). Distances are weighted
mean squared joint distances (weights sum to 1), so ``threshold=0.01`` means 10 cm RMS
after alignment.

The result is a :class:`~dancegraph.graph.model.MotionGraph` (nodes, edges and their
transforms: :mod:`dancegraph.graph.model`); what a transition plays, how it is refined off
its nodes and when a blend is rejected: :mod:`dancegraph.graph.blend`; the graph file and
the cache key: :mod:`dancegraph.graph.store`. ``Segment``, ``Edges``, ``MotionGraph``,
``FORMAT_VERSION`` and ``blend_weights`` are importable from here too.
"""

from __future__ import annotations

import time
import tracemalloc
import warnings
from typing import Any

import numpy as np

from .._util import cache_dir
from .._util import progress as progress_bar
from ..errors import InputError, LibraryError
from ..motion.kinematics import forward_kinematics, resample
from ..motion.skeleton import Motion, Skeleton
from . import distance as dist
from . import segment as seg
from .blend import _blend, _refine, _smooth_blends
from .blend import blend_weights as blend_weights
from .model import Edges, MotionGraph, Segment
from .store import FORMAT_VERSION, _cache_key, _library_inputs

__all__ = ["Segment", "Edges", "MotionGraph", "build_graph", "DEFAULT_PARAMS", "FORMAT_VERSION"]

DEFAULT_PARAMS: dict[str, Any] = {
    "min_seconds": 0.25,
    "max_seconds": 2.0,
    "smooth_seconds": 0.1,
    "blend_seconds": 1.0 / 3.0,
    "weights": None,
    "threshold": None,
    "threshold_percentile": 5.0,
    "max_out": 4,
    "big_percentile": 50.0,
    "block": 256,
    "refine": 0,
}


# -- inputs ------------------------------------------------------------------------------

def _joint_weights(weights: Any, skeleton: Skeleton) -> np.ndarray:
    if weights is None:
        w = (~skeleton.end_sites).astype(np.float64)
        return w if w.sum() > 0 else np.ones(skeleton.n_joints)
    if isinstance(weights, dict):
        unknown = [n for n in weights if n not in skeleton.names]
        if unknown:
            raise InputError(f"weights name unknown joints: {', '.join(unknown)}")
        return np.array([float(weights.get(n, 0.0)) for n in skeleton.names])
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (skeleton.n_joints,):
        raise InputError(f"weights: expected {skeleton.n_joints} values, got {w.shape}")
    return w


# -- build -------------------------------------------------------------------------------

def build_graph(library: Any, *, fps: float = 30.0, cache: bool = True, progress: bool = False,
                **params: Any) -> MotionGraph:
    """Build (or fetch from the cache) the motion graph of a library.

    Parameters
    ----------
    library : Library or sequence of Motion
        A :class:`~dancegraph.motion.library.Library` (clips retargeted onto one
        skeleton), or motions sharing joint names.
    fps : float
        Graph frame rate; every clip is resampled to it.
    cache : bool
        Look up / store the graph in ``cache_dir("graphs")``, keyed by the format
        version, the package version, the build parameters, the library files' sha256,
        each clip's frame rate (``library.json`` can change it) and the reference
        skeleton.
    progress : bool
        Show progress bars on stderr.
    **params
        ``min_seconds`` (0.25), ``max_seconds`` (2.0): segment length; ``smooth_seconds``
        (0.1): speed smoothing; ``blend_seconds`` (1/3): transition window, ``k =
        round(blend_seconds · fps)`` frames; ``weights``: per-joint distance weights
        (array or ``{name: w}``, default 1 for every joint except end sites);
        ``threshold`` (m², absolute) or ``threshold_percentile`` (5): transition
        threshold; ``max_out`` (4): best targets per end node; ``big_percentile`` (50):
        big/tiny energy percentile; ``block`` (256): rows per distance block;
        ``refine`` (0): Kovar's refinement, each transition may move up to ``refine``
        frames off its nodes (see ``_refine``); 0 keeps transitions exactly at the nodes.

    Returns
    -------
    MotionGraph

    Raises
    ------
    LibraryError
        Empty library, clips on other skeletons, nothing long enough, no cycle.
    InputError
        ``fps`` not a positive finite number, bad ``weights`` or ``refine``.

    Examples
    --------
    >>> from dancegraph.motion.library import load_library     # doctest: +SKIP
    >>> g = build_graph(load_library("shared/data/mocap/cmu"))   # doctest: +SKIP
    >>> g.summary()["segments"]                                   # doctest: +SKIP
    1876
    """
    unknown = set(params) - set(DEFAULT_PARAMS)
    if unknown:
        raise TypeError(f"build_graph: unknown parameters {sorted(unknown)}")
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive frame rate, got {fps}")
    p = {**DEFAULT_PARAMS, **params, "fps": float(fps)}
    if isinstance(p["weights"], np.ndarray):
        p["weights"] = p["weights"].tolist()
    skeleton, clips, ident = _library_inputs(library)
    p["k"] = max(2, int(round(p["blend_seconds"] * fps)))
    key = _cache_key(ident, p, skeleton)
    cpath = cache_dir("graphs") / f"{key}.graph" if cache else None
    if cpath is not None and cpath.exists():
        try:
            return MotionGraph.load(cpath)
        except InputError:
            cpath.unlink(missing_ok=True)
    graph = _build(skeleton, clips, ident, p, progress)
    if cpath is not None:
        graph.save(cpath, force=True)
    return graph


def _smallest(d: np.ndarray, m: int) -> np.ndarray:
    """Column indices of the ``m`` smallest values of each row of ``d``, by (value, index).

    ``np.argpartition`` alone orders ties differently across numpy releases, and that
    order becomes the transition ids: ties are broken by the column index here.
    """
    part = np.argpartition(d, m - 1, axis=1)[:, :m]
    kth = np.take_along_axis(d, part, axis=1).max(axis=1)
    rows, cols = np.nonzero(d <= kth[:, None])
    order = np.lexsort((cols, d[rows, cols], rows))
    rows, cols = rows[order], cols[order]
    starts = np.searchsorted(rows, np.arange(d.shape[0]))
    rank = np.arange(len(rows)) - starts[rows]
    keep = rank < m
    out = np.empty((d.shape[0], m), np.int64)
    out[rows[keep], rank[keep]] = cols[keep]
    return out


def _build(skeleton: Skeleton, clips: list[Motion], ident: dict[str, Any], p: dict[str, Any],
           show: bool) -> MotionGraph:
    t0 = time.perf_counter()
    fps, k = p["fps"], p["k"]
    refine = int(p["refine"])
    if refine < 0:
        raise InputError(f"refine must be a non-negative number of frames, got {refine}")
    timings: dict[str, float] = {}
    jw = _joint_weights(p["weights"], skeleton)
    body = ~skeleton.end_sites if (~skeleton.end_sites).any() else np.ones(skeleton.n_joints,
                                                                           bool)
    # 1. resample, FK, segment
    names, cfps, roots, rots, pos_all = [], [], [], [], []
    seg_rows: list[tuple[int, int, int]] = []          # (clip, start, stop)
    energies: list[float] = []
    jerk_parts = []
    short = []
    for m in progress_bar(clips, total=len(clips), desc="segment", enable=None if show else False):
        label = m.name or f"clip {len(names)}"
        if not (np.isfinite(m.root_positions).all() and np.isfinite(m.rotations).all()):
            bad = np.flatnonzero(~(np.isfinite(m.root_positions).all(1)
                                   & np.isfinite(m.rotations).all((1, 2))))
            warnings.warn(f"{label}: {len(bad)} frames with NaN or infinite values "
                          f"(first at frame {bad[0]}); clip left out of the graph",
                          stacklevel=3)
            continue
        r = resample(m, fps)
        if r.skeleton is not skeleton:     # same joint names: play on the reference skeleton
            r = r.with_arrays(skeleton=skeleton)
        pos = forward_kinematics(r)
        speed = seg.body_speed(pos, fps, smooth_seconds=p["smooth_seconds"], joints=body)
        nodes = seg.find_nodes(speed, fps, min_seconds=p["min_seconds"],
                               max_seconds=p["max_seconds"], margin=k + refine)
        if len(nodes) < 2:
            short.append(f"{label} ({m.duration:.2f} s)")
            continue
        c = len(names)
        names.append(label)
        cfps.append(m.fps)
        roots.append(r.root_positions)
        rots.append(r.rotations)
        pos_all.append(pos)
        raw = seg.joint_speed(pos, fps)[:, body].mean(axis=1)
        energies.extend(seg.segment_energy(raw, nodes[:-1], nodes[1:]).tolist())
        seg_rows.extend((c, int(a), int(b)) for a, b in zip(nodes[:-1], nodes[1:], strict=True))
        jerk_parts.append(seg.joint_jerk(pos, fps)[:, body].ravel())
    if short:
        warnings.warn("clips too short for one segment, left out: " + ", ".join(short),
                      stacklevel=3)
    if not names:
        raise LibraryError("no clip of the library is long enough for one segment "
                           f"(need {p['min_seconds']} s plus {k} frames at each end)")
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in roots])]).astype(np.int64)
    root_all = np.concatenate(roots)
    rot_all = np.concatenate(rots)
    pos_cat = np.concatenate(pos_all)
    del roots, rots, pos_all          # the concatenated arrays are the only copies
    rows = np.array(seg_rows, dtype=np.int64)
    energy = np.array(energies)
    e_thr = seg.energy_threshold(energy, p["big_percentile"])
    timings["segment"] = time.perf_counter() - t0

    # 2. node windows and all-pairs distance
    t1 = time.perf_counter()
    tracing = tracemalloc.is_tracing()
    if tracing:                       # benchmarks: the distance stage's own peak memory
        tracemalloc.reset_peak()
        mem0 = tracemalloc.get_traced_memory()[0]
    n = len(rows)
    glob_start = offsets[rows[:, 0]] + rows[:, 1]
    glob_end = offsets[rows[:, 0]] + rows[:, 2]
    end_w = dist.prepare_windows(dist.node_windows(pos_cat, glob_end, k, "after"), jw)
    start_w = dist.prepare_windows(dist.node_windows(pos_cat, glob_start, k, "before"), jw)
    min_gap = max(k, int(round(p["min_seconds"] * fps)))
    max_out = int(p["max_out"])
    total_pairs = n * n
    stride = max(1, -(-total_pairs // 2_000_000))
    sample, best_idx, best_d = [], np.zeros((n, max_out), np.int64), np.full((n, max_out), np.inf)
    clip_of, s_frame, e_frame = rows[:, 0], rows[:, 1], rows[:, 2]
    pos_counter = 0
    blocks = dist.distance_blocks(end_w, start_w, block=p["block"])
    n_blocks = -(-n // max(1, int(p["block"])))
    for rs, d in progress_bar(blocks, total=n_blocks, desc="distance",
                              enable=None if show else False):
        same = clip_of[rs, None] == clip_of[None, :]
        # same clip: the natural successor, and start nodes whose lead-in window is
        # within min_gap frames of the end node's continuation window (a time skip)
        lead = s_frame[None, :] - k - e_frame[rs, None]
        near = same & ((np.abs(lead) < min_gap) | (lead == -k))
        d[near] = np.inf
        flat = d.ravel()
        first = (-pos_counter) % stride
        picked = flat[first::stride]
        sample.append(picked[np.isfinite(picked)].astype(np.float32))
        pos_counter += flat.size
        m_out = min(max_out, d.shape[1])
        part = _smallest(d, m_out)
        pd = np.take_along_axis(d, part, axis=1)
        best_idx[rs, :m_out], best_d[rs, :m_out] = part, pd
    sample_all = np.concatenate(sample) if sample else np.zeros(0, np.float32)
    if p["threshold"] is not None:
        d_thr = float(p["threshold"])
    elif sample_all.size:
        d_thr = float(np.percentile(sample_all.astype(np.float64), p["threshold_percentile"]))
    else:
        d_thr = 0.0
    timings["distance"] = time.perf_counter() - t1
    if tracing:
        timings["distance_peak_mb"] = (tracemalloc.get_traced_memory()[1] - mem0) / 1e6

    # 3. transitions
    t2 = time.perf_counter()
    ok = np.isfinite(best_d) & (best_d <= d_thr)
    src_seg = np.repeat(np.arange(n), max_out)[ok.ravel()]
    dst_seg = best_idx.ravel()[ok.ravel()]
    td, theta, x0, z0 = dist.align_pairs(end_w, start_w, src_seg, dst_seg)
    n_tr = len(src_seg)
    pre = np.zeros(n_tr, np.int64)
    post = np.zeros(n_tr, np.int64)
    if refine and n_tr:
        pre, post, td, theta, x0, z0 = _refine(pos_cat, glob_end[src_seg], glob_start[dst_seg],
                                               k, refine, jw, td, theta, x0, z0)
    a0 = glob_end[src_seg] + pre               # blend covers A frames e+pre .. e+pre+k-1
    b0 = glob_start[dst_seg] - post - k        # and B frames s-post-k .. s-post-1
    tr_energy = np.zeros(n_tr)
    n_rejected = 0
    if n_tr:
        brp, brot = _blend(root_all, rot_all, a0, b0, theta, x0, z0, k)
        bm = Motion(skeleton, fps, brp.reshape(-1, 3), brot.reshape(-1, *brot.shape[2:]))
        bpos = forward_kinematics(bm).reshape(n_tr, k, skeleton.n_joints, 3)
        bsp = np.linalg.norm(np.gradient(bpos, axis=1), axis=-1)[..., body] * fps
        tr_energy = bsp.mean(axis=(1, 2))
        smooth = _smooth_blends(pos_cat, bpos, a0, b0, theta, x0, z0, k)
        if not smooth.all():
            src_seg, dst_seg, td, theta, x0, z0, pre, post, a0, b0, tr_energy = (
                v[smooth] for v in (src_seg, dst_seg, td, theta, x0, z0, pre, post, a0, b0,
                                    tr_energy))
        n_rejected = int((~smooth).sum())
        n_tr = len(src_seg)

    # graph over n regular + n_tr transition nodes
    nat = np.flatnonzero((clip_of[:-1] == clip_of[1:]) & (e_frame[:-1] == s_frame[1:]))
    t_ids = n + np.arange(n_tr)
    e_src = np.concatenate([nat, src_seg, t_ids])
    e_dst = np.concatenate([nat + 1, t_ids, dst_seg])
    zeros = np.zeros(len(nat) + n_tr)
    e_th = np.concatenate([zeros, theta])
    e_x0 = np.concatenate([zeros, x0])
    e_z0 = np.concatenate([zeros, z0])

    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    total = n + n_tr
    adj = coo_matrix((np.ones(len(e_src)), (e_src, e_dst)), shape=(total, total)).tocsr()
    n_comp, lab = connected_components(adj, directed=True, connection="strong")
    sizes = np.bincount(lab[:n], minlength=n_comp)       # regular frames per component
    frames_per = np.bincount(lab[:n], weights=(e_frame - s_frame), minlength=n_comp)
    best = int(np.argmax(frames_per))
    keep = lab == best
    if sizes[best] < 2 or not keep[n:].any():
        raise LibraryError(
            "the motion graph has no cycle: no transition is close enough "
            f"(threshold {d_thr:.4g} m²); add clips or raise threshold/threshold_percentile")
    new_id = np.full(total, -1, np.int64)
    new_id[keep] = np.arange(int(keep.sum()))
    ekeep = keep[e_src] & keep[e_dst]

    segments: list[Segment] = []
    for i in np.flatnonzero(keep[:n]):
        c, a, b = (int(v) for v in rows[i])
        r_ = cfps[c] / fps
        segments.append(Segment(
            index=len(segments), clip=c, start=a, stop=b, src_start=int(round(a * r_)),
            src_stop=int(round(b * r_)), kind="big" if energy[i] >= e_thr else "tiny",
            transition=False, label=names[c], n_frames=b - a, energy=float(energy[i])))
    kept_tr = np.flatnonzero(keep[n:])
    for t in kept_tr:
        si, di = int(src_seg[t]), int(dst_seg[t])
        c, a = int(clip_of[si]), int(e_frame[si])
        r_ = cfps[c] / fps
        stop = a + int(pre[t]) + k
        segments.append(Segment(
            index=len(segments), clip=c, start=a, stop=stop, src_start=int(round(a * r_)),
            src_stop=int(round(stop * r_)), kind="tiny", transition=True,
            label=f"{names[c]}->{names[int(clip_of[di])]}",
            n_frames=k + int(pre[t]) + int(post[t]),
            energy=float(tr_energy[t]), source=int(new_id[si]), target=int(new_id[di])))
    edges = Edges(new_id[e_src[ekeep]], new_id[e_dst[ekeep]], e_th[ekeep], e_x0[ekeep],
                  e_z0[ekeep])
    blend = {"seg": new_id[n + kept_tr], "a0": a0[kept_tr], "b0": b0[kept_tr],
             "theta": theta[kept_tr], "x0": x0[kept_tr], "z0": z0[kept_tr],
             "distance": td[kept_tr], "pre": pre[kept_tr], "post": post[kept_tr]}
    timings["graph"] = time.perf_counter() - t2

    seg_frames = float((e_frame - s_frame).sum())
    kept_frames = float((e_frame - s_frame)[keep[:n]].sum())
    jerk = np.concatenate(jerk_parts) if jerk_parts else np.zeros(1)
    stats: dict[str, Any] = {
        "jerk_p95": float(np.percentile(jerk, 95)),
        "jerk_p50": float(np.percentile(jerk, 50)),
        "energy_threshold": e_thr,
        "distance_threshold": d_thr,
        "scc_fraction": kept_frames / seg_frames,
        "library_fraction": kept_frames / float(offsets[-1]),
        "segments_before_pruning": int(n),
        "transitions_before_pruning": int(n_tr),
        "transitions_rejected_jumpy": n_rejected,
        "nodes_compared": int(n),
        "pairs_compared": int(total_pairs),
        "distance_seconds": timings["distance"],
        "segment_seconds": timings["segment"],
        "graph_seconds": timings["graph"],
        "distance_block": int(p["block"]),
        "skipped_clips": short,
        "segment_energy": np.array([s.energy for s in segments]),
        "segment_seconds_hist": np.array([s.n_frames / fps for s in segments]),
    }
    if "distance_peak_mb" in timings:
        stats["distance_peak_mb"] = timings["distance_peak_mb"]
    stats["build_seconds"] = time.perf_counter() - t0
    return MotionGraph(fps, skeleton, names, np.asarray(cfps, dtype=np.float64), offsets,
                       root_all, rot_all, segments, edges, blend, stats, p, ident)


def graph_windows(graph: MotionGraph, weights: Any = None
                  ) -> tuple[dist.Windows, dist.Windows, list[int]]:
    """End and start windows of the graph's regular segments (for plots and checks).

    Returns ``(end_windows, start_windows, segment_indices)``.
    """
    k = graph.blend_frames
    regular = [s.index for s in graph.segments if not s.transition]
    pos = np.concatenate([forward_kinematics(graph.clip_motion(c))
                          for c in range(len(graph.clip_names))])
    off = graph.clip_offsets
    ends = np.array([off[graph.segments[i].clip] + graph.segments[i].stop for i in regular])
    starts = np.array([off[graph.segments[i].clip] + graph.segments[i].start for i in regular])
    jw = _joint_weights(graph.params.get("weights") if weights is None else weights,
                        graph.skeleton)
    return (dist.prepare_windows(dist.node_windows(pos, ends, k, "after"), jw),
            dist.prepare_windows(dist.node_windows(pos, starts, k, "before"), jw), regular)
