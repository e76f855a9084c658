"""Paths through a motion graph: random walks, world placement, assembly into one motion.

A path is a list of segment indices, each consecutive pair joined by an edge. Each
segment's frames are in its own coordinates (a clip's, or for a transition its source
clip's); :func:`place` composes the edges' floor transforms ``T(θ, x0, z0)`` along the
path so that every segment continues where the previous one ended.

References
----------
.. [1] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002
   (graph walks, the placement of each piece).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..motion.kinematics import concatenate, transform_floor
from ..motion.skeleton import Motion
from .build import MotionGraph

__all__ = ["random_walk", "place", "assemble", "compose"]


def compose(outer: tuple[float, float, float], inner: tuple[float, float, float]
            ) -> tuple[float, float, float]:
    """The floor transform ``outer ∘ inner`` (apply ``inner`` first), as ``(θ, x0, z0)``.

    Parameters
    ----------
    outer, inner : tuple of float
        Floor transforms ``(θ, x0, z0)`` as in
        :func:`~dancegraph.motion.kinematics.transform_floor`: θ radians about +Y, then
        a translation of ``(x0, z0)`` metres.

    Returns
    -------
    tuple of float
        ``(θ, x0, z0)`` with θ wrapped to ``(-π, π]``.

    Examples
    --------
    >>> compose((0.0, 1.0, 0.0), (0.0, 0.0, 2.0))
    (0.0, 1.0, 2.0)
    """
    t1, x1, z1 = outer
    t2, x2, z2 = inner
    c, s = np.cos(t1), np.sin(t1)
    return (float(np.angle(np.exp(1j * (t1 + t2)))), float(c * x2 + s * z2 + x1),
            float(-s * x2 + c * z2 + z1))


def random_walk(graph: MotionGraph, n_frames: int, rng: np.random.Generator, *,
                start: int | None = None) -> list[int]:
    """A uniform random walk along the graph's edges, at least ``n_frames`` frames long.

    Parameters
    ----------
    graph : MotionGraph
    n_frames : int
        Minimum total of the segments' ``n_frames`` (frames at ``graph.fps``).
    rng : numpy.random.Generator
        The only source of randomness: the same seed gives the same walk.
    start : int, optional
        First segment (default: a random regular segment).

    Returns
    -------
    list of int
        Segment indices; consecutive ones are joined by an edge.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> graph = example_graph()
    >>> path = random_walk(graph, 30 * 30, np.random.default_rng(0))
    >>> sum(graph.segments[s].n_frames for s in path) >= 900
    True
    """
    if not graph.segments:
        raise InputError("the motion graph has no segments")
    if start is None:
        regular = [s.index for s in graph.segments if not s.transition]
        start = int(regular[int(rng.integers(len(regular)))])
    path = [int(start)]
    total = graph.segments[start].n_frames
    while total < n_frames:
        out = graph.successors(path[-1])
        if len(out) == 0:      # cannot happen in a pruned graph; stop rather than loop
            break
        e = int(out[int(rng.integers(len(out)))])
        nxt = int(graph.edges.dst[e])
        path.append(nxt)
        total += graph.segments[nxt].n_frames
    return path


def place(graph: MotionGraph, path: Sequence[int]) -> list[tuple[float, float, float]]:
    """World transform ``(θ, x0, z0)`` of each segment of ``path``.

    The first segment stays in its own coordinates; each next one is placed by the
    composed edge transforms, so its first frame continues the previous segment's last.

    Parameters
    ----------
    graph : MotionGraph
    path : sequence of int
        Segment indices, consecutive ones joined by an edge.

    Returns
    -------
    list of tuple of float
        Per segment ``(θ, x0, z0)``: radians about +Y and metres on the floor, to apply
        with :func:`~dancegraph.motion.kinematics.transform_floor`.

    Raises
    ------
    InputError
        If two consecutive segments are not joined by an edge.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> graph = example_graph()
    >>> path = random_walk(graph, 300, np.random.default_rng(0))
    >>> len(place(graph, path)) == len(path) and place(graph, path)[0] == (0.0, 0.0, 0.0)
    True
    """
    out: list[tuple[float, float, float]] = []
    world = (0.0, 0.0, 0.0)
    for i, seg in enumerate(path):
        if i:
            try:
                e = graph.edge(path[i - 1], seg)
            except KeyError:
                raise InputError(f"no edge from segment {path[i - 1]} to {seg}") from None
            world = compose(world, graph.edge_transform(e))
        out.append(world)
    return out


def assemble(graph: MotionGraph, path: Sequence[int], *, name: str = "walk") -> Motion:
    """The frames of ``path`` played one after the other, placed by :func:`place`.

    Parameters
    ----------
    graph : MotionGraph
    path : sequence of int
        Segment indices along edges (from :func:`random_walk`, for example).
    name : str
        Name of the returned motion.

    Returns
    -------
    Motion
        The sum of the segments' ``n_frames`` frames at ``graph.fps``, unwarped, on the
        graph's skeleton, with a continuous root trajectory (metres, Y up).

    Raises
    ------
    InputError
        An empty path, or consecutive segments without an edge.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> graph = example_graph()
    >>> walk = assemble(graph, random_walk(graph, 900, np.random.default_rng(0)))
    >>> walk.n_frames >= 900, walk.fps
    (True, 30.0)
    """
    if not path:
        raise InputError("empty path")
    parts = [transform_floor(graph.segment_motion(s), *w)
             for s, w in zip(path, place(graph, path), strict=True)]
    return concatenate(parts).with_arrays(name=name)
