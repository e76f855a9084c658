"""Candidate transitions: node distances over blocks of clips, best targets, threshold.

A map::

    clip_blocks(nodes, block)                       row ranges of whole clips
    block_candidates(end_w, start_w, nodes, rows)   exact path, one block: distances to every
                                                    start node, masks, best targets, a strided
                                                    sample of the valid distances
    block_neighbours(..., search)                   default path, one block: the end nodes'
                                                    nearest start nodes by descriptor
                                                    (graph.descriptor), eq. 3 on those only,
                                                    best targets; the same sample, computed
                                                    exactly on its own (block_sample)
    candidate_transitions(...)                      every block, then the threshold and the
                                                    kept (end node, start node) pairs

The default path evaluates eq. 3 on ``neighbours`` (64) start nodes per end node plus
the sample (at most :data:`SAMPLE_PAIRS` pairs), so its cost grows like ``n log n``
(the tree) plus ``64 n``; ``BuildParams(exact=True)`` compares all ``n²`` pairs (float64,
today's graph: the oracle of the tests and the basis of the golden dances).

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
matrix: pair ``(i, j)`` is in it when ``i·n + j`` is a multiple of ``s = ⌈n²/SAMPLE_PAIRS⌉``
(every pair up to ``n = 1414`` nodes, the CMU library's 706 among them). The sample is
fixed (it needs no seed) and the same in both paths: the exact path picks it out of its
blocks, the default path computes just those pairs (:func:`block_sample`), so both get
the same threshold; each block draws its share from its global position, so the sample
does not depend on the blocks.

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
from .descriptor import NeighbourSearch
from .params import BuildParams

__all__ = ["NodeTable", "BlockCandidates", "Candidates", "clip_blocks", "block_candidates",
           "candidate_transitions", "smallest", "SAMPLE_PAIRS", "block_neighbours",
           "block_sample"]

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
    pairs : int
        Pairs whose eq.-3 distance the block computed.
    """

    rows: slice
    targets: np.ndarray
    distance: np.ndarray
    sample: np.ndarray
    pairs: int = 0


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
        Pairs whose eq.-3 distance was computed (``n²`` on the exact path).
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
                           picked[np.isfinite(picked)].astype(np.float32), d.size)


def _time_skip(nodes: NodeTable, ia: np.ndarray, cols: np.ndarray, k: int,
               min_gap: int) -> np.ndarray:
    """Where start nodes ``cols`` (broadcast against end nodes ``ia[:, None]``) are no
    transition: the natural successor, or a same-clip lead-in within ``min_gap`` frames."""
    same = nodes.clip[ia][:, None] == nodes.clip[cols]
    lead = nodes.start[cols] - k - nodes.stop[ia][:, None]
    return same & ((np.abs(lead) < min_gap) | (lead == -k))


def block_sample(end_w: dist.Windows, start_w: dist.Windows, nodes: NodeTable,
                 rows: slice, *, k: int, min_gap: int) -> tuple[np.ndarray, int]:
    """The block's share of the strided sample, computed on the sampled pairs only.

    Row ``i`` samples the columns ``j ≡ -i·n (mod s)``; rows sharing that residue are
    one matrix product. Returns the valid distances (float32, the values the exact
    path's :func:`block_candidates` picks, in another order) and the pairs computed.
    """
    ncol = len(start_w)
    stride = _stride(len(nodes), ncol)
    i = np.arange(rows.start, rows.stop, dtype=np.int64)
    off = (-(i * ncol)) % stride
    out: list[np.ndarray] = []
    pairs = 0
    for r in np.unique(off):
        ia = i[off == r]
        ib = np.arange(r, ncol, stride)
        if not len(ib):
            continue
        d = dist.subset_distance(end_w, start_w, ia, ib)
        d[_time_skip(nodes, ia, ib[None, :], k, min_gap)] = np.inf
        pairs += d.size
        out.append(d[np.isfinite(d)].astype(np.float32))
    return (np.concatenate(out) if out else np.zeros(0, np.float32)), pairs


def block_neighbours(end_w: dist.Windows, start_w: dist.Windows, nodes: NodeTable,
                     rows: slice, search: NeighbourSearch, *, k: int, min_gap: int,
                     max_out: int) -> BlockCandidates:
    """One block of the default path: nearest start nodes by descriptor, eq. 3 on them.

    Each end node of ``rows`` gets ``search.neighbours`` candidate start nodes
    (:meth:`NeighbourSearch.query <dancegraph.graph.descriptor.NeighbourSearch.query>`),
    their exact eq.-3 distances (:func:`dancegraph.graph.distance.row_distance`), the
    same time-skip mask as the exact path, and its ``max_out`` best by
    ``(distance, index)``; plus :func:`block_sample`.

    Returns
    -------
    BlockCandidates
    """
    cols = search.query(end_w, rows)                          # (r, q), sorted by index
    d = dist.row_distance(end_w, start_w, rows, cols)
    ia = np.arange(rows.start, rows.stop, dtype=np.int64)
    d[_time_skip(nodes, ia, cols, k, min_gap)] = np.inf
    m = min(max_out, cols.shape[1])
    best = smallest(d, m)                                      # ties: by column = by index
    sample, sample_pairs = block_sample(end_w, start_w, nodes, rows, k=k, min_gap=min_gap)
    return BlockCandidates(rows, np.take_along_axis(cols, best, axis=1),
                           np.take_along_axis(d, best, axis=1), sample,
                           d.size + sample_pairs)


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
                          params: BuildParams, *, search: NeighbourSearch | None = None,
                          progress: bool = False,
                          map_blocks: Mapper | None = None) -> Candidates:
    """The candidate transitions of a library: every block, the threshold, the kept pairs.

    Parameters
    ----------
    end_w, start_w : Windows
        Continuation windows of the end nodes, lead-in windows of the start nodes.
    nodes : NodeTable
    params : BuildParams
        ``block``, ``max_out``, ``threshold``/``threshold_percentile``, the window and
        ``exact`` (all pairs) or not (the neighbours of ``search``).
    search : NeighbourSearch, optional
        The descriptor index (required unless ``params.exact``).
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

    if not params.exact and search is None:
        raise ValueError("the default (non-exact) path needs a NeighbourSearch")

    def one(rows: slice) -> BlockCandidates:
        if params.exact:
            return block_candidates(end_w, start_w, nodes, rows, k=params.k,
                                    min_gap=params.min_gap, max_out=params.max_out)
        assert search is not None
        return block_neighbours(end_w, start_w, nodes, rows, search, k=params.k,
                                min_gap=params.min_gap, max_out=params.max_out)

    results = (map(one, blocks) if map_blocks is None else map_blocks(one, blocks))
    best_idx = np.zeros((n, params.max_out), np.int64)
    best_d = np.full((n, params.max_out), np.inf)
    sample = []
    pairs = 0
    for r in progress_bar(results, total=len(blocks), desc="distance",
                          enable=None if progress else False):
        m = r.targets.shape[1]
        best_idx[r.rows, :m], best_d[r.rows, :m] = r.targets, r.distance
        sample.append(r.sample)
        pairs += r.pairs
    d_thr = transition_threshold(np.concatenate(sample) if sample else np.zeros(0, np.float32),
                                 params)
    ok = (np.isfinite(best_d) & (best_d <= d_thr)).ravel()
    peak = ((tracemalloc.get_traced_memory()[1] - mem0) / 1e6) if tracing else None
    return Candidates(np.repeat(np.arange(n), params.max_out)[ok], best_idx.ravel()[ok],
                      d_thr, pairs, len(blocks), peak)
