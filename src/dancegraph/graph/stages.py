"""The stages of a motion graph build, each a function of arrays and parameters.

A map (:func:`build_stages` runs them in this order)::

    segment_library      clips ─ resample ─ FK ─ key-pose nodes ─ big/tiny energy   → Segmented
    node_windows_of      end-node continuations, start-node lead-ins                 → Windows ×2
    neighbour_search     (default path) facings, descriptor PCA, KD-tree         → NeighbourSearch
    candidate_transitions (graph.candidates) eq. 3 over blocks of clips: the
                         neighbours (default) or all pairs (exact)                   → Candidates
    blend_and_reject     alignment, refinement, blends, jumpy blends dropped         → Transitions
    prune                largest strongly connected part of the graph              → Pruned
    assemble             segments, edges, blends and stats of the kept part          → MotionGraph

Stages read no global state and draw no random numbers: their inputs are the clips, the
:class:`~dancegraph.graph.params.BuildParams` and the joint weights.

References
----------
.. [1] K.-M. Chen, S.-T. Shen, S. D. Prior, "Using music and motion analysis to
   construct 3D animations and visualizations", Digital Creativity 19(2), 2008.
.. [2] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002.
.. [3] R. Tarjan, "Depth-first search and linear graph algorithms", SIAM J. Computing
   1(2), 1972 (strongly connected components, as ``scipy.sparse.csgraph`` finds them).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse.csgraph import connected_components

from .._util import progress as progress_bar
from ..distributed import Backend, InProcess
from ..errors import InputError, LibraryError
from ..motion.contacts import find_legs, foot_contacts
from ..motion.kinematics import forward_kinematics, resample
from ..motion.skeleton import Motion, Skeleton
from ..motion.style import MIRROR_SUFFIX, base_clip
from . import distance as dist
from . import segment as seg
from . import tasks
from .blend import (
    _blend,
    _blend_tracks,
    _refine,
    _smooth_blends,
    foot_points,
    hold_frames,
    plant_shift,
)
from .candidates import Candidates, NodeTable, candidate_transitions, clip_blocks
from .descriptor import NeighbourSearch, hip_joints, window_facing
from .elements import Blends, Edges, Segment, adjacency, csgraph
from .model import MotionGraph
from .params import BuildParams
from .scratch import Appender, scratch_folder

__all__ = ["Segmented", "Transitions", "Pruned", "build_stages", "segment_library",
           "node_windows_of", "neighbour_search", "blend_and_reject", "blend_block", "prune",
           "assemble",
           "joint_weights"]


def joint_weights(weights: Any, skeleton: Skeleton) -> np.ndarray:
    """Per-joint distance weights ``[J]`` from ``BuildParams.weights`` (None, per joint,
    or ``(name, weight)`` pairs)."""
    if weights is None:
        w = (~skeleton.end_sites).astype(np.float64)
        return w if w.sum() > 0 else np.ones(skeleton.n_joints)
    if isinstance(weights, Mapping):
        weights = tuple(weights.items())
    weights = tuple(weights)
    if weights and all(isinstance(x, (tuple, list)) for x in weights):
        named = {str(n): float(v) for n, v in weights}
        unknown = [n for n in named if n not in skeleton.names]
        if unknown:
            raise InputError(f"weights name unknown joints: {', '.join(unknown)}")
        return np.array([named.get(n, 0.0) for n in skeleton.names])
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (skeleton.n_joints,):
        raise InputError(f"weights: expected {skeleton.n_joints} values, got {w.shape}")
    return w


def build_stages(skeleton: Skeleton, clips: list[Motion], ident: dict[str, Any],
                 p: BuildParams, *, progress: bool = False,
                 backend: Backend | None = None) -> MotionGraph:
    """Run the stages in order, timing them (the ``*_seconds`` stats).

    ``ident`` is the library identity stored in the graph (``graph.library``). With a
    Dask ``backend`` (:mod:`dancegraph.distributed`), the candidate blocks and the blend
    blocks run as tasks on its workers (:mod:`dancegraph.graph.tasks`); the blocks are
    the same as in this process, so is the graph.
    """
    with scratch_folder() as scratch:
        t0 = time.perf_counter()
        jw = joint_weights(p.weights, skeleton)
        out_of_core = None if p.exact else scratch
        lib = segment_library(skeleton, clips, p, progress=progress, scratch=out_of_core)
        t1 = time.perf_counter()
        windows = node_windows_of(lib, p, jw, scratch=out_of_core)
        search = None if p.exact else neighbour_search(lib, windows, skeleton, p)
        cand_map = blend_map = None
        if backend is not None and not isinstance(backend, InProcess):
            ctx, windows, lib = tasks.share_library(lib, windows, scratch, skeleton, p, jw,
                                                    search)
            handle = backend.share(ctx)
            cand_map = tasks.block_mapper(backend, tasks.candidate_task, handle)
            blend_map = tasks.block_mapper(backend, tasks.blend_task, handle)
        cand = candidate_transitions(*windows, lib.nodes, p, search=search, progress=progress,
                                     map_blocks=cand_map)
        t2 = time.perf_counter()
        tr = blend_and_reject(lib, cand, windows, skeleton, p, jw, map_blocks=blend_map)
        del windows, search
        pruned = prune(lib.nodes, tr, cand.threshold)
        graph = assemble(skeleton, lib, cand, tr, pruned, p, ident)
        del lib
        t3 = time.perf_counter()
    graph.stats.update(segment_seconds=t1 - t0, distance_seconds=t2 - t1,
                       graph_seconds=t3 - t2, build_seconds=time.perf_counter() - t0)
    return graph


# -- 1. segment --------------------------------------------------------------------------

@dataclass(frozen=True)
class Segmented:
    """The library at graph fps, cut into segments.

    Attributes
    ----------
    names, clip_fps : list
        Per kept clip: its label and native frame rate.
    offsets : ndarray of int (C+1,)
        Start of each clip in the concatenated frame arrays.
    root, rotations, positions : ndarray
        All kept clips at graph fps, concatenated: ``[F, 3]``, ``[F, J, 4]``, ``[F, J, 3]``.
    nodes : NodeTable
        The regular segments (clip, start node, end node).
    energy : ndarray (n,)
        Per segment, mean joint speed, m/s.
    energy_threshold : float
        The big/tiny cut, m/s.
    jerk : ndarray
        Every joint's jerk at graph fps (end sites excluded), m/s³, for the stats.
    skipped : list of str
        Clips too short for one segment (``"name (x.xx s)"``).
    translation_joints : tuple of int
        Joints any kept clip has a translation track for (usually none).
    translations : ndarray, optional
        Their local offsets, ``[F, K, 3]`` concatenated like ``root`` (a clip without a
        track for a joint holds the skeleton's offset); None without tracks.
    contacts : ndarray of bool, optional
        The foot contacts of every frame, ``[F, L, 2]`` (each clip's own
        :func:`~dancegraph.motion.contacts.foot_contacts`, legs of
        :func:`~dancegraph.motion.contacts.find_legs`); None without ``plant_feet``.
    """

    names: list[str]
    clip_fps: list[float]
    offsets: np.ndarray
    root: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray
    nodes: NodeTable
    energy: np.ndarray
    energy_threshold: float
    jerk: np.ndarray
    skipped: list[str]
    translation_joints: tuple[int, ...] = ()
    translations: np.ndarray | None = None
    contacts: np.ndarray | None = None

    def global_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Start and end node of every segment as indices into the concatenated frames."""
        base = self.offsets[self.nodes.clip]
        return base + self.nodes.start, base + self.nodes.stop


def body_joints(skeleton: Skeleton) -> np.ndarray:
    """The joints that count for speed and energy: all but end sites (all if none is)."""
    body = ~skeleton.end_sites
    return body if body.any() else np.ones(skeleton.n_joints, bool)


def segment_library(skeleton: Skeleton, clips: list[Motion], params: BuildParams, *,
                    progress: bool = False, scratch: Path | None = None) -> Segmented:
    """Resample every clip to the graph fps, place its key-pose nodes, measure energies.

    Clips with NaN or infinite frames are left out with a warning naming the first bad
    frame; clips too short for one segment with one warning listing them. Nodes keep
    ``k + refine`` frames free at each end of a clip (the windows and refinement need
    them). See :mod:`dancegraph.graph.segment` for the node rule and the energy.

    Parameters
    ----------
    skeleton : Skeleton
        The reference skeleton (clips sharing its joint names play on it).
    clips : list of Motion
    params : BuildParams
    progress : bool
        A progress bar over the clips.
    scratch : Path, optional
        The build's scratch folder: the positions go there as a memory-mapped file
        (:class:`~dancegraph.graph.scratch.Appender`) instead of the heap.

    Returns
    -------
    Segmented
        Positions and jerk in float64 on the exact path (today's build, bit for bit),
        float32 on the default path (the closed form is checked against the float64
        oracle in the tests). Translation tracks (float64) over the union of the clips'
        tracked joints; a clip without a track for one of them holds the skeleton's
        offset there.

    Raises
    ------
    LibraryError
        If no clip is long enough for one segment.
    """
    fps, k = params.fps, params.k
    body = body_joints(skeleton)
    dtype = np.float64 if params.exact else np.float32
    store = (None if scratch is None
             else Appender(scratch / "positions.raw", dtype, (skeleton.n_joints, 3)))
    names: list[str] = []
    cfps: list[float] = []
    roots, rots, pos_all, jerk_parts = [], [], [], []
    seg_rows: list[tuple[int, int, int]] = []          # (clip, start, stop)
    energies: list[float] = []
    short: list[str] = []
    tracked = tuple(sorted({int(j) for m in clips for j in m.translation_joints}))
    tracks: list[np.ndarray] = []
    legs = find_legs(skeleton) if params.plant_feet else []
    contacts: list[np.ndarray] = []
    cut: dict[str, tuple[np.ndarray, int]] = {}     # clip name -> (nodes, frames)
    for m in progress_bar(clips, total=len(clips), desc="segment",
                          enable=None if progress else False):
        label = m.name or f"clip {len(names)}"
        if not (np.isfinite(m.root_positions).all() and np.isfinite(m.rotations).all()
                and (m.translations is None or np.isfinite(m.translations).all())):
            good = np.isfinite(m.root_positions).all(1) & np.isfinite(m.rotations).all((1, 2))
            if m.translations is not None:
                good &= np.isfinite(m.translations).all((1, 2))
            bad = np.flatnonzero(~good)
            warnings.warn(f"{label}: {len(bad)} frames with NaN or infinite values "
                          f"(first at frame {bad[0]}); clip left out of the graph",
                          stacklevel=4)
            continue
        r = resample(m, fps)
        if r.skeleton is not skeleton:     # same joint names: play on the reference skeleton
            r = r.with_arrays(skeleton=skeleton)
        pos = forward_kinematics(r)
        twin = cut.get(base_clip(label)) if label.endswith(MIRROR_SUFFIX) else None
        if twin is not None and len(pos) == twin[1]:
            # a mirror image NAME~m is cut at NAME's key poses: the skeleton's two sides
            # are not exactly equal, so a cut of its own would fall a few frames off
            nodes = twin[0]
        else:
            speed = seg.body_speed(pos, fps, smooth_seconds=params.smooth_seconds,
                                   joints=body)
            nodes = seg.find_nodes(speed, fps, min_seconds=params.min_seconds,
                                   max_seconds=params.max_seconds, margin=k + params.refine)
        cut[label] = (nodes, len(pos))
        if len(nodes) < 2:
            short.append(f"{label} ({m.duration:.2f} s)")
            continue
        c = len(names)
        names.append(label)
        cfps.append(m.fps)
        roots.append(r.root_positions)
        rots.append(r.rotations)
        if tracked:
            tracks.append(_track_of(r, tracked))
        if legs:
            contacts.append(foot_contacts(pos, fps, legs))
        if store is None:
            pos_all.append(pos.astype(dtype, copy=False))
        else:
            store.append(pos)
        raw = seg.joint_speed(pos, fps)[:, body].mean(axis=1)
        energies.extend(seg.segment_energy(raw, nodes[:-1], nodes[1:]).tolist())
        seg_rows.extend((c, int(a), int(b)) for a, b in zip(nodes[:-1], nodes[1:], strict=True))
        jerk_parts.append(seg.joint_jerk(pos, fps)[:, body].ravel().astype(dtype, copy=False))
        del pos, r
    if short:
        warnings.warn("clips too short for one segment, left out: " + ", ".join(short),
                      stacklevel=4)
    if not names:
        raise LibraryError("no clip of the library is long enough for one segment "
                           f"(need {params.min_seconds} s plus {k} frames at each end)")
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in roots])]).astype(np.int64)
    rows = np.array(seg_rows, dtype=np.int64)
    energy = np.array(energies)
    positions = np.concatenate(pos_all) if store is None else store.open()
    del pos_all
    return Segmented(names, cfps, offsets, np.concatenate(roots), np.concatenate(rots),
                     positions, NodeTable(rows[:, 0], rows[:, 1], rows[:, 2]),
                     energy, seg.energy_threshold(energy, params.big_percentile),
                     np.concatenate(jerk_parts), short, tracked,
                     np.concatenate(tracks) if tracked else None,
                     np.concatenate(contacts) if legs else None)


def _track_of(m: Motion, joints: tuple[int, ...]) -> np.ndarray:
    """``m``'s local offsets of ``joints`` per frame, ``[F, K, 3]``: its translation
    track where it has one, the skeleton's constant offset elsewhere."""
    out = np.empty((m.n_frames, len(joints), 3))
    own = {j: k for k, j in enumerate(m.translation_joints)}
    for k, j in enumerate(joints):
        out[:, k] = (m.translations[:, own[j]] if j in own  # type: ignore[index]
                     else m.skeleton.offsets[j])
    return out


# -- 2. windows (the candidate stage itself: dancegraph.graph.candidates) ----------------

WINDOW_CHUNK = 4096
"""Windows prepared at a time on the default path (memory: a chunk's float64 copies)."""


def node_windows_of(lib: Segmented, params: BuildParams, joint_weights: np.ndarray, *,
                    scratch: Path | None = None) -> tuple[dist.Windows, dist.Windows]:
    """Every end node's continuation window and every start node's lead-in window.

    Returns ``(end_windows, start_windows)``, prepared with the joint weights
    (:func:`dancegraph.graph.distance.prepare_windows`; float64). The exact path
    prepares each side at once, as it always has; the default path in chunks of
    :data:`WINDOW_CHUNK` windows, into memory-mapped files of ``scratch`` when given
    (each window is prepared on its own, so the values are the same either way).
    """
    glob_start, glob_end = lib.global_frames()
    k = params.k
    if params.exact:
        return (dist.prepare_windows(dist.node_windows(lib.positions, glob_end, k, "after"),
                                     joint_weights),
                dist.prepare_windows(dist.node_windows(lib.positions, glob_start, k,
                                                       "before"), joint_weights))
    return (_chunked_windows(lib.positions, glob_end, k, "after", joint_weights, scratch),
            _chunked_windows(lib.positions, glob_start, k, "before", joint_weights, scratch))


def _chunked_windows(positions: np.ndarray, frames: np.ndarray, k: int, side: str,
                     jw: np.ndarray, scratch: Path | None) -> dist.Windows:
    parts: dict[str, list[np.ndarray] | Appender] = {}
    w = None
    for lo in range(0, max(len(frames), 1), WINDOW_CHUNK):
        win = dist.prepare_windows(dist.node_windows(positions, frames[lo:lo + WINDOW_CHUNK],
                                                     k, side), jw)
        w = win.w
        for f in ("x", "z", "y", "centroid", "norm2"):
            a = getattr(win, f)
            if f not in parts:
                parts[f] = ([] if scratch is None
                            else Appender(scratch / f"{side}.{f}.raw", np.float64, a.shape[1:]))
            parts[f].append(a)
    assert w is not None
    out = {f: (v.open() if isinstance(v, Appender) else np.concatenate(v))
           for f, v in parts.items()}
    return dist.Windows(out["x"], out["z"], out["y"], out["centroid"], out["norm2"], w)


def neighbour_search(lib: Segmented, windows: tuple[dist.Windows, dist.Windows],
                     skeleton: Skeleton, params: BuildParams) -> NeighbourSearch:
    """The descriptor index of the default (non-exact) path: facings, PCA, a KD-tree."""
    glob_start, glob_end = lib.global_frames()
    hips = hip_joints(skeleton)
    k = params.k
    return NeighbourSearch.build(
        *windows, window_facing(lib.positions, glob_end, k, "after", hips),
        window_facing(lib.positions, glob_start, k, "before", hips),
        neighbours=params.neighbours, hips_found=hips is not None)


# -- 3. blend and reject -----------------------------------------------------------------

@dataclass(frozen=True)
class Transitions:
    """The transitions that survived blending (one entry each, in candidate order).

    ``src``/``dst`` are regular segments (rows of the node table), ``distance``,
    ``theta``, ``x0``, ``z0`` the (refined) alignment, ``pre``/``post`` the refinement
    shifts, ``a0``/``b0`` the first blended frames (global), ``energy`` the blend's mean
    joint speed (m/s), ``shift`` the length (m) of the planted-foot shift folded into
    ``x0``/``z0`` (:func:`~dancegraph.graph.blend.plant_shift`; 0 without ``plant_feet``);
    ``rejected`` counts the jumpy blends dropped.
    """

    src: np.ndarray
    dst: np.ndarray
    distance: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    pre: np.ndarray
    post: np.ndarray
    a0: np.ndarray
    b0: np.ndarray
    energy: np.ndarray
    shift: np.ndarray
    rejected: int = 0

    def __len__(self) -> int:
        return int(len(self.src))

    def take(self, keep: np.ndarray, rejected: int) -> Transitions:
        """The entries where ``keep`` is true, with ``rejected`` recorded."""
        return Transitions(**{f.name: getattr(self, f.name)[keep] for f in fields(self)
                              if f.name != "rejected"}, rejected=rejected)


def blend_and_reject(lib: Segmented, cand: Candidates, windows: tuple[dist.Windows,
                     dist.Windows], skeleton: Skeleton, params: BuildParams,
                     joint_weights: np.ndarray, *, map_blocks: Any = None) -> Transitions:
    """Align each candidate, refine it (``params.refine``), blend it, drop jumpy blends.

    The alignment is the closed form of :func:`dancegraph.graph.distance.align_pairs`;
    refinement, the blend and the rejection test are those of
    :mod:`dancegraph.graph.blend`. The candidates are blended in blocks: those of one
    block of end nodes (:func:`~dancegraph.graph.candidates.clip_blocks`) at a time, so
    memory is a block's blends whatever the library (each transition is computed on its
    own, so the blocks change no value).

    Parameters
    ----------
    map_blocks : callable, optional
        ``map_blocks(fn, blocks)`` returns ``fn(b)`` per block of candidates (a pair of
        ``src``, ``dst`` arrays), in order; default: one after the other in this process.

    Returns
    -------
    Transitions
    """
    src = cand.src
    bounds = [slice(int(a), int(b)) for a, b in
              ((np.searchsorted(src, r.start), np.searchsorted(src, r.stop))
               for r in clip_blocks(lib.nodes.clip, params.block)) if b > a]

    items = [(cand.src[sel], cand.dst[sel]) for sel in bounds]

    def one(item: tuple[np.ndarray, np.ndarray]) -> tuple[Transitions, np.ndarray]:
        return blend_block(lib, windows, *item, skeleton, params, joint_weights)

    parts = list(map(one, items) if map_blocks is None else map_blocks(one, items))
    if not parts:
        e = np.zeros(0, np.int64)
        z = np.zeros(0)
        return Transitions(e, e, z, z, z, z, e, e, e, e, z, z)
    tr = Transitions(**{f.name: np.concatenate([getattr(t, f.name) for t, _ in parts])
                        for f in fields(Transitions) if f.name != "rejected"})
    smooth = np.concatenate([m for _, m in parts])
    return tr.take(smooth, int((~smooth).sum())) if not smooth.all() else tr


def blend_block(lib: Segmented, windows: tuple[dist.Windows, dist.Windows], src: np.ndarray,
                dst: np.ndarray, skeleton: Skeleton, params: BuildParams,
                joint_weights: np.ndarray) -> tuple[Transitions, np.ndarray]:
    """One block of candidates: alignment, refinement, blend, and which blends are smooth.

    Returns the block's :class:`Transitions` (every candidate) and the smooth mask.
    """
    end_w, start_w = windows
    k, fps = params.k, params.fps
    glob_start, glob_end = lib.global_frames()
    td, theta, x0, z0 = dist.align_pairs(end_w, start_w, src, dst)
    n_tr = len(src)
    pre = np.zeros(n_tr, np.int64)
    post = np.zeros(n_tr, np.int64)
    if params.refine and n_tr:
        pre, post, td, theta, x0, z0 = _refine(lib.positions, glob_end[src], glob_start[dst],
                                               k, params.refine, joint_weights, td, theta,
                                               x0, z0)
    a0 = glob_end[src] + pre               # blend covers A frames e+pre .. e+pre+k-1
    b0 = glob_start[dst] - post - k        # and B frames s-post-k .. s-post-1
    if lib.contacts is not None and n_tr:  # keep the planted feet still (graph.blend)
        clips = np.repeat(np.arange(len(lib.offsets) - 1), np.diff(lib.offsets))
        d = plant_shift(lib.positions, lib.contacts, foot_points(find_legs(skeleton)),
                        a0, b0, theta, x0, z0, k, clips=clips, hold=hold_frames(fps))
        x0, z0 = x0 - d[:, 0], z0 - d[:, 1]
        shift = np.linalg.norm(d, axis=1)
    else:
        shift = np.zeros(n_tr)
    if not n_tr:
        return Transitions(src, dst, td, theta, x0, z0, pre, post, a0, b0,
                           np.zeros(n_tr), shift), np.zeros(0, bool)
    brp, brot = _blend(lib.root, lib.rotations, a0, b0, theta, x0, z0, k)
    btr = (None if lib.translations is None else
           _blend_tracks(lib.translations, a0, b0, k).reshape(-1, *lib.translations.shape[1:]))
    bm = Motion(skeleton, fps, brp.reshape(-1, 3), brot.reshape(-1, *brot.shape[2:]),
                translation_joints=lib.translation_joints if btr is not None else (),
                translations=btr)
    bpos = forward_kinematics(bm).reshape(n_tr, k, skeleton.n_joints, 3)
    bsp = np.linalg.norm(np.gradient(bpos, axis=1), axis=-1)[..., body_joints(skeleton)] * fps
    tr = Transitions(src, dst, td, theta, x0, z0, pre, post, a0, b0, bsp.mean(axis=(1, 2)),
                     shift)
    return tr, _smooth_blends(lib.positions, bpos, a0, b0, theta, x0, z0, k)


# -- 4. prune ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Pruned:
    """The graph over ``n`` regular and ``T`` transition nodes, and the part kept.

    Attributes
    ----------
    edges : Edges
        Every edge before pruning: natural successors, then ``A → T``, then ``T → B``
        (transition node ``t`` is ``n + t``).
    keep : ndarray of bool (n + T,)
        Nodes of the largest strongly connected part (by regular frames).
    new_id : ndarray of int (n + T,)
        Index of each kept node in the pruned graph (-1 if dropped).
    """

    edges: Edges
    keep: np.ndarray
    new_id: np.ndarray


def prune(nodes: NodeTable, tr: Transitions, threshold: float) -> Pruned:
    """Keep the strongly connected component with the most regular frames.

    Every segment of it can reach every other, so a search or a walk never dead-ends.

    Raises
    ------
    LibraryError
        If that component holds fewer than two regular segments or no transition.
    """
    n, n_tr = len(nodes), len(tr)
    clip, start, stop = nodes.clip, nodes.start, nodes.stop
    nat = np.flatnonzero((clip[:-1] == clip[1:]) & (stop[:-1] == start[1:]))
    t_ids = n + np.arange(n_tr)
    zeros = np.zeros(len(nat) + n_tr)
    edges = Edges(np.concatenate([nat, tr.src, t_ids]), np.concatenate([nat + 1, t_ids, tr.dst]),
                  np.concatenate([zeros, tr.theta]), np.concatenate([zeros, tr.x0]),
                  np.concatenate([zeros, tr.z0]))
    total = n + n_tr
    n_comp, lab = connected_components(csgraph(adjacency(edges.src, edges.dst, total)),
                                       directed=True, connection="strong")
    sizes = np.bincount(lab[:n], minlength=n_comp)       # regular segments per component
    frames_per = np.bincount(lab[:n], weights=(stop - start), minlength=n_comp)
    best = int(np.argmax(frames_per))
    keep = lab == best
    if sizes[best] < 2 or not keep[n:].any():
        raise LibraryError(
            "the motion graph has no cycle: no transition is close enough "
            f"(threshold {threshold:.4g} m²); add clips or raise threshold/threshold_percentile")
    new_id = np.full(total, -1, np.int64)
    new_id[keep] = np.arange(int(keep.sum()))
    return Pruned(edges, keep, new_id)


# -- 5. assemble -------------------------------------------------------------------------

def _shift_stats(shift: np.ndarray) -> dict[str, float]:
    """``plant_shifted``: the share of the transitions whose feet the blend keeps planted;
    ``plant_shift_p50`` / ``plant_shift_p95``: their shifts' percentiles (m)."""
    moved = shift[shift > 0]
    return {"plant_shifted": float(len(moved) / len(shift)) if len(shift) else 0.0,
            "plant_shift_p50": float(np.percentile(moved, 50)) if len(moved) else 0.0,
            "plant_shift_p95": float(np.percentile(moved, 95)) if len(moved) else 0.0}


def assemble(skeleton: Skeleton, lib: Segmented, cand: Candidates, tr: Transitions,
             pruned: Pruned, params: BuildParams, ident: dict[str, Any]) -> MotionGraph:
    """The :class:`MotionGraph` of the kept part: segments, edges, blends, stats.

    Regular segments come first (in clip and frame order), then the transitions (in
    candidate order). The stats hold the build's figures; the caller adds its timings.
    """
    fps, k = params.fps, params.k
    nodes, keep, new_id = lib.nodes, pruned.keep, pruned.new_id
    n = len(nodes)
    segments: list[Segment] = []
    for i in np.flatnonzero(keep[:n]):
        c, a, b = int(nodes.clip[i]), int(nodes.start[i]), int(nodes.stop[i])
        r_ = lib.clip_fps[c] / fps
        segments.append(Segment(
            index=len(segments), clip=c, start=a, stop=b, src_start=int(round(a * r_)),
            src_stop=int(round(b * r_)),
            kind="big" if lib.energy[i] >= lib.energy_threshold else "tiny",
            transition=False, label=lib.names[c], n_frames=b - a,
            energy=float(lib.energy[i])))
    kept_tr = np.flatnonzero(keep[n:])
    for t in kept_tr:
        si, di = int(tr.src[t]), int(tr.dst[t])
        c, a = int(nodes.clip[si]), int(nodes.stop[si])
        r_ = lib.clip_fps[c] / fps
        stop = a + int(tr.pre[t]) + k
        segments.append(Segment(
            index=len(segments), clip=c, start=a, stop=stop, src_start=int(round(a * r_)),
            src_stop=int(round(stop * r_)), kind="tiny", transition=True,
            label=f"{lib.names[c]}->{lib.names[int(nodes.clip[di])]}",
            n_frames=k + int(tr.pre[t]) + int(tr.post[t]),
            energy=float(tr.energy[t]), source=int(new_id[si]), target=int(new_id[di])))
    e = pruned.edges
    ekeep = keep[e.src] & keep[e.dst]
    edges = Edges(new_id[e.src[ekeep]], new_id[e.dst[ekeep]], e.theta[ekeep], e.x0[ekeep],
                  e.z0[ekeep])
    blends = Blends(new_id[n + kept_tr], tr.a0[kept_tr], tr.b0[kept_tr], tr.theta[kept_tr],
                    tr.x0[kept_tr], tr.z0[kept_tr], tr.distance[kept_tr], tr.pre[kept_tr],
                    tr.post[kept_tr])
    seg_len = nodes.stop - nodes.start
    seg_frames, kept_frames = float(seg_len.sum()), float(seg_len[keep[:n]].sum())
    jerk = lib.jerk if lib.jerk.size else np.zeros(1)
    out: dict[str, Any] = {
        "jerk_p95": float(np.percentile(jerk, 95)),
        "jerk_p50": float(np.percentile(jerk, 50)),
        "energy_threshold": lib.energy_threshold,
        "distance_threshold": cand.threshold,
        "scc_fraction": kept_frames / seg_frames,
        "library_fraction": kept_frames / float(lib.offsets[-1]),
        "segments_before_pruning": int(n),
        "transitions_before_pruning": int(len(tr)),
        "transitions_rejected_jumpy": tr.rejected,
        **_shift_stats(tr.shift[kept_tr]),
        "nodes_compared": int(n),
        "pairs_compared": int(cand.pairs),
        "distance_block": int(params.block),
        "skipped_clips": lib.skipped,
        "segment_energy": np.array([s.energy for s in segments]),
        "segment_seconds_hist": np.array([s.n_frames / fps for s in segments]),
    }
    if cand.peak_mb is not None:
        out["distance_peak_mb"] = cand.peak_mb
    return MotionGraph(fps, skeleton, lib.names, np.asarray(lib.clip_fps, dtype=np.float64),
                       lib.offsets, lib.root, lib.rotations, segments, edges, blends, out,
                       {**params.as_dict(), "k": k}, ident, lib.translation_joints,
                       lib.translations)
