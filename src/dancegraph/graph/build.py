"""Building the motion graph: :func:`build_graph` runs the stages, :func:`graph_windows`.

A map::

    build_graph(library, **params)      BuildParams, the cache (graph.store), then _build:
      segment_library                   clips ─ resample ─ FK ─ key-pose segments
      node_windows_of                   end-node continuations, start-node lead-ins
      neighbour_search                  (default) pose-window descriptors, a KD-tree
      candidate_transitions             eq. 3 on each end node's 64 neighbours (or, exact,
                                        on all pairs) over blocks of clips, threshold
      blend_and_reject                  alignment, (refinement), blends, jumpy ones dropped
      prune                             largest strongly connected part
      assemble                          the MotionGraph

The stages live in :mod:`dancegraph.graph.stages` and :mod:`dancegraph.graph.candidates`;
the parameters in :mod:`dancegraph.graph.params`; the data model in
:mod:`dancegraph.graph.model`; what a transition plays in :mod:`dancegraph.graph.blend`;
the graph file and the cache in :mod:`dancegraph.graph.store`. ``Segment``, ``Edges``,
``Blends``, ``MotionGraph``, ``BuildParams``, ``FORMAT_VERSION`` and ``blend_weights``
are importable from here too.

Distances are weighted mean squared joint distances (weights sum to 1), so
``threshold=0.01`` means 10 cm RMS after alignment.

References
----------
.. [1] K.-M. Chen, S.-T. Shen, S. D. Prior, "Using music and motion analysis to
   construct 3D animations and visualizations", Digital Creativity 19(2), 2008.
.. [2] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..distributed import Backend
from ..motion.kinematics import forward_kinematics
from . import distance as dist
from .blend import blend_weights as blend_weights
from .elements import Blends, Edges, Segment
from .model import MotionGraph
from .params import BuildParams
from .stages import joint_weights
from .store import FORMAT_VERSION, build_cached

__all__ = ["Segment", "Edges", "Blends", "MotionGraph", "BuildParams", "build_graph",
           "graph_windows", "FORMAT_VERSION"]


def build_graph(library: Any, *, params: BuildParams | Mapping[str, Any] | None = None,
                cache: bool = True, progress: bool = False, backend: Backend | None = None,
                **kwargs: Any) -> MotionGraph:
    """Build (or fetch from the cache) the motion graph of a library.

    Parameters
    ----------
    library : Library or sequence of Motion
        A :class:`~dancegraph.motion.library.Library` (clips retargeted onto one
        skeleton), or motions sharing joint names.
    params : BuildParams or mapping, optional
        The build parameters (default: :class:`BuildParams` defaults).
    cache : bool
        Look up / store the graph in the graph cache (:func:`dancegraph.graph.store.
        graph_key`: format and package version, the parameters, the library's files and
        their sha256, each clip's frame rate and the reference skeleton).
    progress : bool
        Show progress bars on stderr.
    backend : Backend, optional
        Run the candidate and blend blocks on Dask workers
        (:func:`dancegraph.distributed.open_backend`); the graph is the same as in
        this process (default).
    **kwargs
        Overrides of ``params`` fields, for example ``fps`` (30), ``max_out`` (4),
        ``threshold_percentile`` (5), ``refine`` (0); see :class:`BuildParams`. An
        unknown name is an :class:`InputError` suggesting the nearest valid one.

    Returns
    -------
    MotionGraph

    Raises
    ------
    LibraryError
        Empty library, clips on other skeletons, nothing long enough, no cycle.
    InputError
        An unknown or invalid parameter, ``weights`` naming unknown joints.

    Examples
    --------
    >>> from dancegraph.examples import example_library
    >>> g = build_graph(example_library(), cache=False, max_out=4)
    >>> g.summary()["segments"], g.summary()["transitions"]
    (151, 105)
    >>> build_graph(example_library(), max_outs=4)
    Traceback (most recent call last):
        ...
    dancegraph.errors.InputError: unknown build parameter 'max_outs' (did you mean 'max_out'?)

    A library folder's graph: ``build_graph(load_library("shared/data/mocap/cmu"))``
    (:func:`dancegraph.motion.library.load_library`), or
    :func:`dancegraph.graph.store.load_graph` with the folder.
    """
    return build_cached(library, BuildParams.from_kwargs(params, **kwargs), cache=cache,
                        progress=progress, backend=backend)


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
    jw = joint_weights(graph.params.get("weights") if weights is None else weights,
                        graph.skeleton)
    return (dist.prepare_windows(dist.node_windows(pos, ends, k, "after"), jw),
            dist.prepare_windows(dist.node_windows(pos, starts, k, "before"), jw), regular)
