"""Candidate transitions: the all-pairs node distance over blocks of clips, best targets.

A map::

    clip_blocks(nodes, block)                       row ranges of whole clips
    block_candidates(end_w, start_w, nodes, rows)   one block: distances, masks, best targets,
                                                    a strided sample of the valid distances
    candidate_transitions(...)                      every block, then the threshold and the
                                                    kept (end node, start node) pairs

Each block is a pure function of the windows and the node table, so the blocks can run
in any order or place (one after the other here; on Dask workers in a distributed build)
and give the same arrays. The blocks themselves are part of the recipe: BLAS may round a
row of a matrix product differently in a block of another shape (a one-row block takes
another kernel), so a build computes the same blocks wherever it runs them. A block
covers the end nodes of consecutive clips, at most ``block`` of them (a clip with more
end nodes than that is split), against every start node of the library.

Which pairs are candidates: for each end node, its ``max_out`` nearest start nodes by
``(distance, index)``, excluding its natural successor and start nodes of the same clip
whose lead-in window begins less than ``min_gap`` frames from the end node's continuation
(mere time skips); of those, the ones with distance at most the threshold: the absolute
``threshold`` if given, else the ``threshold_percentile``-th percentile of the valid pair
distances, estimated from at most :data:`SAMPLE_PAIRS` evenly strided pairs of the whole
matrix (each block draws its share from its global position, so the sample does not
depend on the blocks).

References
----------
.. [1] K.-M. Chen, S.-T. Shen, S. D. Prior, "Using music and motion analysis to
   construct 3D animations and visualizations", Digital Creativity 19(2), 2008
   (eq. 3).
.. [2] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002
   (transition points below a threshold).
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .._util import progress as progress_bar
from . import distance as dist
from .params import BuildParams

__all__ = ["NodeTable", "BlockCandidates", "Candidates", "clip_blocks", "block_candidates",
           "candidate_transitions", "smallest", "SAMPLE_PAIRS"]

SAMPLE_PAIRS = 2_000_000
"""Most pair distances sampled for the percentile threshold."""


@dataclass(frozen=True)
class NodeTable:
    """The regular segments, as the distance stage sees them (one row per segment).

    Attributes
    ----------
    clip : ndarray of int (n,)
        Clip of each segment (non-decreasing).
    start, stop : ndarray of int (n,)
        The segment's start node and end node, frames of its clip at graph fps.
    """

    clip: np.ndarray
    start: np.ndarray
    stop: np.ndarray

    def __len__(self) -> int:
        return int(len(self.clip))


@dataclass(frozen=True)
class BlockCandidates:
    """What one block of end nodes contributes.

    Attributes
    ----------
    rows : slice
        The block's end nodes (rows of the distance matrix).
    targets : ndarray of int (r, m)
        Per end node, its ``m = min(max_out, n)`` nearest valid start nodes by
        ``(distance, index)``.
    distance : ndarray (r, m)
        Their distances, m² (inf where fewer than ``m`` start nodes are valid).
    sample : ndarray of float32
        The block's share of the strided sample of valid distances.
    """

    rows: slice
    targets: np.ndarray
    distance: np.ndarray
    sample: np.ndarray


@dataclass(frozen=True)
class Candidates:
    """The candidate transitions below the threshold.

    Attributes
    ----------
    src, dst : ndarray of int (P,)
        End node (segment A) and start node (segment B) of each candidate, by A then rank.
    threshold : float
        The distance threshold used, m².
    pairs : int
        Pairs compared (``n²``).
    blocks : int
        Blocks the distances were computed in.
    peak_mb : float or None
        Peak traced memory of the stage (only while :mod:`tracemalloc` traces, as the
        benchmarks do).
    """

    src: np.ndarray
    dst: np.ndarray
    threshold: float
    pairs: int
    blocks: int
    peak_mb: float | None = None


def clip_blocks(clip: np.ndarray, block: int) -> list[slice]:
    """Row ranges covering whole consecutive clips, at most ``block`` rows each.

    Parameters
    ----------
    clip : ndarray of int (n,)
        Clip of each row, non-decreasing.
    block : int
        Most rows per range; a clip with more rows is split into ranges of ``block``.

    Returns
    -------
    list of slice
        Contiguous, in order, covering ``0 .. n``.

    Examples
    --------
    >>> clip_blocks(np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 2]), 4)
    [slice(0, 3, None), slice(3, 5, None), slice(5, 9, None), slice(9, 10, None)]
    """
    clip = np.asarray(clip)
    block = max(1, int(block))
    bounds = np.flatnonzero(np.diff(clip)) + 1
    edges = np.concatenate([[0], bounds, [len(clip)]]).astype(np.int64)
    out: list[slice] = []
    lo = 0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - lo > block and a > lo:       # the next clip does not fit: close this block
            out.append(slice(int(lo), int(a)))
            lo = a
        while b - lo > block:               # a clip longer than a block: split it
            out.append(slice(int(lo), int(lo + block)))
            lo += block
    if lo < len(clip):
        out.append(slice(int(lo), len(clip)))
    return out


def smallest(d: np.ndarray, m: int) -> np.ndarray:
    """Column indices of the ``m`` smallest values of each row of ``d``, by (value, index).

    ``np.argpartition`` alone orders ties differently across numpy releases, and that
    order becomes the transition ids: ties are broken by the column index here.

    Examples
    --------
    >>> smallest(np.array([[3.0, 1.0, 1.0, 0.5]]), 3).tolist()
    [[3, 1, 2]]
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


def _stride(n_rows: int, n_cols: int) -> int:
    return max(1, -(-(n_rows * n_cols) // SAMPLE_PAIRS))


def block_candidates(end_w: dist.Windows, start_w: dist.Windows, nodes: NodeTable,
                     rows: slice, *, k: int, min_gap: int, max_out: int) -> BlockCandidates:
    """Distances of one block of end nodes to every start node, and its best targets.

    Parameters
    ----------
    end_w, start_w : Windows
        Every end node's continuation window and every start node's lead-in window.
    nodes : NodeTable
    rows : slice
        The block (from :func:`clip_blocks`).
    k : int
        Window frames.
    min_gap : int
        Same-clip start nodes whose lead-in begins fewer frames than this from the end
        node's continuation are time skips, not transitions.
    max_out : int
        Targets kept per end node.

    Returns
    -------
    BlockCandidates
    """
    d = dist.block_distance(end_w, start_w, rows)
    same = nodes.clip[rows, None] == nodes.clip[None, :]
    # same clip: the natural successor, and start nodes whose lead-in window is
    # within min_gap frames of the end node's continuation window (a time skip)
    lead = nodes.start[None, :] - k - nodes.stop[rows, None]
    d[same & ((np.abs(lead) < min_gap) | (lead == -k))] = np.inf
    stride = _stride(len(nodes), len(start_w))
    flat = d.ravel()
    picked = flat[(-(rows.start * d.shape[1])) % stride::stride]
    m = min(max_out, d.shape[1])
    targets = smallest(d, m)
    return BlockCandidates(rows, targets, np.take_along_axis(d, targets, axis=1),
                           picked[np.isfinite(picked)].astype(np.float32))


def transition_threshold(sample: np.ndarray, params: BuildParams) -> float:
    """The distance threshold: ``params.threshold``, else the percentile of the sample."""
    if params.threshold is not None:
        return float(params.threshold)
    if sample.size:
        return float(np.percentile(sample.astype(np.float64), params.threshold_percentile))
    return 0.0


Mapper = Callable[[Callable[[slice], BlockCandidates], Sequence[slice]],
                  Iterable[BlockCandidates]]


def candidate_transitions(end_w: dist.Windows, start_w: dist.Windows, nodes: NodeTable,
                          params: BuildParams, *, progress: bool = False,
                          map_blocks: Mapper | None = None) -> Candidates:
    """The candidate transitions of a library: every block, the threshold, the kept pairs.

    Parameters
    ----------
    end_w, start_w : Windows
        Continuation windows of the end nodes, lead-in windows of the start nodes.
    nodes : NodeTable
    params : BuildParams
        ``block``, ``max_out``, ``threshold``/``threshold_percentile`` and the window.
    progress : bool
        A progress bar over the blocks.
    map_blocks : callable, optional
        ``map_blocks(fn, blocks)`` returns ``fn(b)`` for each block, in order (default:
        in this process, one after the other); a distributed build passes its own.

    Returns
    -------
    Candidates
    """
    tracing = tracemalloc.is_tracing()
    if tracing:                       # benchmarks: the distance stage's own peak memory
        tracemalloc.reset_peak()
        mem0 = tracemalloc.get_traced_memory()[0]
    n = len(nodes)
    blocks = clip_blocks(nodes.clip, params.block)

    def one(rows: slice) -> BlockCandidates:
        return block_candidates(end_w, start_w, nodes, rows, k=params.k,
                                min_gap=params.min_gap, max_out=params.max_out)

    results = (map(one, blocks) if map_blocks is None else map_blocks(one, blocks))
    best_idx = np.zeros((n, params.max_out), np.int64)
    best_d = np.full((n, params.max_out), np.inf)
    sample = []
    for r in progress_bar(results, total=len(blocks), desc="distance",
                          enable=None if progress else False):
        m = r.targets.shape[1]
        best_idx[r.rows, :m], best_d[r.rows, :m] = r.targets, r.distance
        sample.append(r.sample)
    d_thr = transition_threshold(np.concatenate(sample) if sample else np.zeros(0, np.float32),
                                 params)
    ok = (np.isfinite(best_d) & (best_d <= d_thr)).ravel()
    peak = ((tracemalloc.get_traced_memory()[1] - mem0) / 1e6) if tracing else None
    return Candidates(np.repeat(np.arange(n), params.max_out)[ok], best_idx.ravel()[ok],
                      d_thr, n * n, len(blocks), peak)
