"""Plain-Python tables of a motion graph for the search's inner loops, cached per graph.

* :class:`GraphTables`: per segment its frames, kind, successors and predecessors
  (``(segment, edge)`` pairs), kinematic beats and hops to the nearest big action.
* :func:`graph_tables`: the tables of a graph, built once and kept while the graph
  lives (a :class:`weakref.WeakKeyDictionary` keyed on the graph object).
* :func:`segment_minima`, :func:`hops_to_big`: the two derived columns.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..metrics.motion import mean_joint_speed
from ..motion.kinematics import forward_kinematics

__all__ = ["GraphTables", "graph_tables", "segment_minima", "hops_to_big"]


class GraphTables:
    """Plain-Python views of a graph for the inner loops.

    Attributes
    ----------
    fps : float
    n : int
        Number of segments.
    frames : list of int
        Natural length of each segment (frames).
    big, trans : list of bool
        Whether each segment is a big action, a blended transition.
    succ, pred : list of list of (int, int)
        Per segment, its ``(successor, edge)`` and ``(predecessor, edge)`` pairs.
    edge_of : dict
        ``(src, dst) -> edge`` (the first such edge).
    median_regular : float
        Median length (s) of the segments that are not transitions.
    min_frames, max_frames : int
    tiny_starts, all_starts : list of (int, int)
        ``(segment, -1)`` for segments a dance may start with (tiny ones; any).
    minima : list of tuple of float
        :func:`segment_minima`.
    hops_to_big : list of float
        :func:`hops_to_big`.
    """

    def __init__(self, graph) -> None:
        segs = graph.segments
        self.fps = float(graph.fps)
        self.n = len(segs)
        self.frames = [int(s.n_frames) for s in segs]
        self.big = [s.kind == "big" for s in segs]
        self.trans = [bool(s.transition) for s in segs]
        src = np.asarray(graph.edges.src)
        dst = np.asarray(graph.edges.dst)
        self.succ: list[list[tuple[int, int]]] = []
        for i in range(self.n):
            es = [int(e) for e in np.asarray(graph.successors(i))]
            self.succ.append([(int(dst[e]), e) for e in es])
        self.edge_of: dict[tuple[int, int], int] = {}
        self.pred: list[list[tuple[int, int]]] = [[] for _ in range(self.n)]
        for e in range(len(src)):
            self.edge_of.setdefault((int(src[e]), int(dst[e])), e)
            self.pred[int(dst[e])].append((int(src[e]), e))
        regular = [f for f, t in zip(self.frames, self.trans, strict=True) if not t] or self.frames
        self.median_regular = float(np.median(regular)) / self.fps
        self.min_frames = min(self.frames)
        self.max_frames = max(self.frames)
        self.tiny_starts = [(i, -1) for i in range(self.n)
                            if not self.big[i] and not self.trans[i] and self.succ[i]]
        self.all_starts = [(i, -1) for i in range(self.n) if not self.trans[i] and self.succ[i]]
        self.minima = segment_minima(graph)
        self.hops_to_big = hops_to_big(self.n, src, dst, self.big)


_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def graph_tables(graph) -> GraphTables:
    """The :class:`GraphTables` of ``graph``, built on first use and cached with it.

    Parameters
    ----------
    graph : MotionGraph

    Returns
    -------
    GraphTables
        The same object for as long as ``graph`` lives; a graph that cannot be weakly
        referenced gets fresh tables on each call.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> tab = graph_tables(example_graph())
    >>> tab is graph_tables(example_graph()), tab.n == len(example_graph().segments)
    (True, True)
    """
    try:
        hit = _TABLES.get(graph)
    except TypeError:          # not weakly referenceable
        return GraphTables(graph)
    if hit is None:
        hit = _TABLES[graph] = GraphTables(graph)
    return hit


def hops_to_big(n: int, src: np.ndarray, dst: np.ndarray, big: list[bool]) -> list[float]:
    """Per segment, the fewest edges to a big action (0 for a big action; inf if none).

    Parameters
    ----------
    n : int
        Number of segments.
    src, dst : ndarray of int
        The edges.
    big : list of bool
        Which segments are big actions.

    Returns
    -------
    list of float
    """
    bigs = np.flatnonzero(np.asarray(big, dtype=bool))
    if not len(bigs) or not len(src):
        return [math.inf] * n
    # Distances *to* the big actions: search from them along the reversed edges.
    rev = csr_matrix((np.ones(len(src)), (dst, src)), shape=(n, n))
    d = dijkstra(rev, indices=bigs, min_only=True, unweighted=True)
    return [float(v) for v in d]


def segment_minima(graph) -> list[tuple[float, ...]]:
    """Per segment, the frames (from its start) of its kinematic beats.

    The kinematic beats are the local minima of the smoothed mean joint speed of
    the clip (as :func:`dancegraph.metrics.motion.motion_beats` measures them), taken
    inside the segment's frame range; a segment boundary counts as a beat when a
    minimum lies within one frame of it. A transition uses its source clip's frames
    after the end node (its blend's first half follows them).

    Parameters
    ----------
    graph : MotionGraph

    Returns
    -------
    list of tuple of float
        Frame offsets, increasing, per segment.
    """
    keep = ~graph.skeleton.end_sites
    minima_by_clip = []
    for c in range(len(graph.clip_names)):
        m = graph.clip_motion(c)
        if m.n_frames < 3:
            minima_by_clip.append(np.zeros(0))
            continue
        speed = mean_joint_speed(forward_kinematics(m)[:, keep], graph.fps)
        speed = gaussian_filter1d(speed, sigma=5.0 / 60.0 * graph.fps, mode="nearest")
        idx = np.flatnonzero((speed[1:-1] < speed[:-2]) & (speed[1:-1] <= speed[2:])) + 1
        minima_by_clip.append(idx.astype(np.float64))
    out = []
    for s in graph.segments:
        mins = minima_by_clip[s.clip]
        a, b = s.start, s.start + s.n_frames
        inside = mins[(mins >= a - 1) & (mins < b - 1)] - a
        out.append(tuple(float(max(v, 0.0)) for v in inside))
    return out
