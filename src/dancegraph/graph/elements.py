"""The motion graph's parts: :class:`Segment` (a node), :class:`Edges`, :class:`Blends`,
and the one CSR adjacency (:func:`adjacency`) with its ``scipy.sparse.csgraph`` form.

Graph nodes are segments; edges are ``A → A+1`` (natural successor in the clip, always
present), ``A → T`` and ``T → B`` for each transition segment T. An edge's ``(θ, x0, z0)``
places the destination's coordinates into the source's (identity except ``T → B``).
:class:`~dancegraph.graph.model.MotionGraph` holds them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np
from scipy.sparse import csr_array

__all__ = ["Segment", "Edges", "Blends", "adjacency", "csgraph"]


@dataclass(frozen=True)
class Segment:
    """One node of the motion graph.

    Attributes
    ----------
    index : int
        Position in ``graph.segments``.
    clip : int
        Index into ``graph.clip_names`` (for a transition: the source clip A).
    start, stop : int
        Half-open frame range at ``graph.fps`` in the clip's resampled motion; for a
        transition, the range of A's clip after its end node that the blend covers.
    src_start, src_stop : int
        The same range at the clip's native fps.
    kind : str
        ``"big"`` or ``"tiny"`` (transitions are tiny).
    transition : bool
    label : str
        Clip name, or ``"A->B"`` for a transition.
    n_frames : int
        Frames played at ``graph.fps``.
    energy : float
        Mean joint speed over the played frames, m/s (see :mod:`dancegraph.graph.segment`).
    source, target : int
        For a transition: the segment it leaves and the segment it enters; else -1.
    """

    index: int
    clip: int
    start: int
    stop: int
    src_start: int
    src_stop: int
    kind: str
    transition: bool
    label: str
    n_frames: int
    energy: float = 0.0
    source: int = -1
    target: int = -1

    @property
    def big(self) -> bool:
        """True for a big action."""
        return self.kind == "big"


@dataclass(frozen=True)
class Edges:
    """Edge arrays: ``src[e] → dst[e]`` with the transform ``(theta, x0, z0)``."""

    src: np.ndarray
    dst: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray

    def __len__(self) -> int:
        return int(len(self.src))


@dataclass(frozen=True)
class Blends:
    """Per transition segment, what its blend plays (one entry per transition).

    Attributes
    ----------
    seg : ndarray of int
        The transition segment's index in ``graph.segments``.
    a0, b0 : ndarray of int
        First blended frame of A's continuation and of B's lead-in, indices into the
        graph's concatenated frame arrays.
    theta, x0, z0 : ndarray
        The floor transform ``T(θ, x0, z0)`` placing B's lead-in onto A's continuation.
    distance : ndarray
        The window distance of the blended pair, m².
    pre, post : ndarray of int
        Refinement: frames of A played before the blend, frames of B's aligned lead-in
        after it (0 without ``refine``).
    """

    seg: np.ndarray
    a0: np.ndarray
    b0: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    distance: np.ndarray
    pre: np.ndarray
    post: np.ndarray

    def __len__(self) -> int:
        return int(len(self.seg))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in the order the graph file lists them."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_mapping(cls, m: Mapping[str, np.ndarray]) -> Blends:
        """From ``{field: array}``; with no transitions (``seg`` empty) missing fields
        are empty arrays."""
        seg = np.asarray(m["seg"], dtype=np.int64)
        empty = {n: np.zeros(0, np.int64 if n in ("a0", "b0", "pre", "post") else np.float64)
                 for n in cls.names()} if len(seg) == 0 else {}
        return cls(**{n: (m[n] if n in m else empty[n]) for n in cls.names()})

    def as_dict(self) -> dict[str, np.ndarray]:
        """``{field: array}`` (the graph file's ``blend_*`` members)."""
        return {n: getattr(self, n) for n in self.names()}

    @cached_property
    def _row_of(self) -> dict[int, int]:
        return {int(s): i for i, s in enumerate(self.seg)}

    def row(self, seg: int) -> int:
        """The entry of transition segment ``seg`` (KeyError if it is none)."""
        return self._row_of[int(seg)]


def adjacency(src: np.ndarray, dst: np.ndarray, n: int) -> csr_array:
    """The graph's one CSR adjacency: ``A[s, d]`` is the index of the edge ``s → d``.

    Row ``s`` lists the edges leaving ``s`` in edge order (``indices``: destinations,
    ``data``: edge indices, 0 stored explicitly). Read it through the
    :class:`MotionGraph` methods, or hand :func:`csgraph` of it to
    ``scipy.sparse.csgraph``.

    Examples
    --------
    >>> a = adjacency(np.array([0, 1, 0]), np.array([1, 0, 2]), 3)
    >>> a.indptr.tolist(), a.indices.tolist(), a.data.tolist()
    ([0, 2, 3, 3], [1, 2, 0], [0, 2, 1])
    """
    src = np.asarray(src, dtype=np.int64)
    dst = np.asarray(dst, dtype=np.int64)
    order = np.argsort(src, kind="stable")
    indptr = np.searchsorted(src[order], np.arange(n + 1)).astype(np.int64)
    return csr_array((order.astype(np.int64), dst[order], indptr), shape=(n, n))


def csgraph(adj: csr_array, weights: np.ndarray | None = None, *,
            reverse: bool = False) -> csr_array:
    """``adj`` as a canonical ``scipy.sparse.csgraph`` input: ``weights[e]`` on edge ``e``.

    Parameters
    ----------
    adj : csr_array
        From :func:`adjacency`.
    weights : ndarray, optional
        One weight per edge (default 1.0 everywhere).
    reverse : bool
        The transposed graph (every edge ``d → s``), to search towards a set of nodes.

    Returns
    -------
    csr_array
        float64, sorted indices, duplicate edges summed.
    """
    w = np.ones(adj.nnz) if weights is None else np.asarray(weights, np.float64)[adj.data]
    rows = np.repeat(np.arange(adj.shape[0]), np.diff(adj.indptr))
    cols = adj.indices
    if reverse:
        rows, cols = cols, rows
    out = csr_array((w, (rows, cols)), shape=adj.shape)
    out.sum_duplicates()
    return out
