"""Compact pose-window descriptors and the neighbour search of the sub-quadratic build.

Eq. 3 compares two windows after the floor transformation that best aligns them, so it
is no Euclidean distance and no tree can index it directly. A descriptor puts every
window in a frame of its own first: its weighted floor centroid at the origin (the
translation of eq. 3's optimum, exactly) and its *facing* along +X, the facing being
the direction of the left-to-right hip vector (the hips from
:func:`dancegraph.motion.joints.find_joints`) averaged over the window. In that frame
the squared Euclidean distance of the ``sqrt(w)``-weighted joint coordinates is eq. 3's
sum at one rotation instead of the best one, so it bounds the eq.-3 distance from above
and equals it when the two facings differ by the optimal angle. Principal component
analysis (fitted on a strided subsample of the windows) keeps :data:`DIMS` dimensions
(about 97 % of the variance on the CMU library), float32: ``n × 96`` bytes.

The hips are a rough facing: a twisting torso, a raised leg or a wide stance puts the
optimal eq.-3 angle up to ~60° from the facing difference, and such pairs fall out of
the nearest neighbours. So each end window is queried at :data:`ROTATIONS` offsets of
its facing (0°, ±15°, ±30°, ±45°; ``neighbours`` at 0°, :data:`OFFSET_NEIGHBOURS` at
the others) and a start window ranks by its best offset; the ``neighbours`` best of
the union are the candidates, on which eq. 3 is then computed
exactly. (A skeleton without both hips has no facing: its windows are queried every
30° round the circle.)

The tree queries are approximate (``cKDTree.query(..., eps=QUERY_EPS)``): the
``k``-th neighbour returned is within ``1 + eps`` times the true ``k``-th neighbour's
descriptor distance. In 24 dimensions an exact query must visit a share of the tree's
leaves that shrinks only slowly as the tree grows (the tree is too shallow to split
every dimension more than once at these sizes), so its cost grows almost like ``n``
and the stage like ``n²``: 0.10 s for the zero-offset queries at ×4 of the CMU
library, 1.5 s at ×16. With ``eps = 1`` a branch is skipped unless it could hold a
point twice as close as the current ``k``-th, which cuts the queries about threefold
at ×16 and their growth from ×15 to ×9 per quadrupling, while eq. 3 still ranks the
neighbours exactly: recall of the exact build's candidates 0.997–0.998 on ×1, ×4 and
×16 (0.9995–0.9999 with exact queries; docs/SCALING.md).

References
----------
.. [1] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002 (the node distance the descriptors stand in for).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh
from scipy.spatial import cKDTree

from ..motion.joints import find_joints
from ..motion.skeleton import Skeleton
from . import distance as dist

__all__ = ["DIMS", "ROTATIONS", "OFFSET_NEIGHBOURS", "QUERY_EPS", "FIT_ROWS", "window_facing",
           "Descriptors", "fit_descriptors", "NeighbourSearch", "rank_union"]

DIMS = 24
"""Dimensions the descriptors keep."""

ROTATIONS = tuple(np.radians([0.0, -15.0, 15.0, -30.0, 30.0, -45.0, 45.0]).tolist())
"""Offsets of an end window's facing it is queried at, radians."""

OFFSET_NEIGHBOURS = 16
"""Neighbours queried at each non-zero facing offset (the zero offset gets all of them:
most of the best candidates come from it, and a tree query costs more with every
neighbour). With exact queries, 24 gave recall 0.9986 on CMU x1 against 0.9991 with 64
at every offset; with the approximate ones (:data:`QUERY_EPS`), 16 instead of 24 costs
~25 % less tree time at x16 for candidate recall 0.9981 / 0.9975 / 0.9974 at x1 / x4 /
x16 instead of 0.9981 / 0.9979 / 0.9981."""

QUERY_EPS = 1.0
"""Approximation of the tree queries (``cKDTree.query(eps=...)``): a neighbour returned
is at most ``1 + eps`` times farther than the true one of its rank."""

FULL_CIRCLE = tuple(np.radians(np.arange(0.0, 360.0, 30.0)).tolist())
"""The offsets when the skeleton has no hips to face by."""

FIT_ROWS = 4096
"""Most windows the PCA is fitted on (an evenly strided subset)."""


def hip_joints(skeleton: Skeleton) -> tuple[int, int] | None:
    """The left and right hip joints of a skeleton (None if either is missing)."""
    roles = find_joints(skeleton)
    if "left_hip" in roles and "right_hip" in roles and roles["left_hip"] != roles["right_hip"]:
        return roles["left_hip"], roles["right_hip"]
    return None


def window_facing(positions: np.ndarray, frames: np.ndarray, k: int, side: str,
                  hips: tuple[int, int] | None) -> np.ndarray:
    """Facing angle of each window: the hip vector (left minus right) averaged over it.

    Parameters
    ----------
    positions : ndarray (F, J, 3)
        Joint positions (Y up).
    frames : ndarray of int (N,)
        Node frames; the windows are those of :func:`dancegraph.graph.distance.node_windows`.
    k : int
        Window frames.
    side : {"after", "before"}
    hips : (int, int) or None
        Left and right hip joints; None gives 0 for every window.

    Returns
    -------
    ndarray (N,)
        ``atan2(z, x)`` of the mean hip vector, radians.
    """
    frames = np.asarray(frames, dtype=np.int64)
    if hips is None:
        return np.zeros(len(frames))
    offs = np.arange(k) if side == "after" else np.arange(-k, 0)
    idx = frames[:, None] + offs[None, :]
    v = (positions[idx, hips[0]] - positions[idx, hips[1]]).mean(axis=1)
    return np.arctan2(v[:, 2], v[:, 0])


def _raw(w: dist.Windows, rows: slice | np.ndarray, phi: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The facing-frame coordinates ``(x', z', y)`` of windows ``rows``, ``sqrt(w)``-weighted."""
    sw = np.sqrt(w.w)
    x, z, y = w.x[rows], w.z[rows], w.y[rows]
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    # rotate by -phi: the facing goes to +X
    return (c * x + s * z) * sw, (-s * x + c * z) * sw, y * sw


@dataclass(frozen=True)
class Descriptors:
    """The PCA of the descriptors: ``project(raw) = (raw - mean) @ basis``.

    Attributes
    ----------
    mean : ndarray (3n,)
    basis : ndarray (3n, d)
        Columns: the leading principal directions, blocks of x', z', y rows.
    """

    mean: np.ndarray
    basis: np.ndarray

    @property
    def dims(self) -> int:
        return int(self.basis.shape[1])

    def project(self, w: dist.Windows, rows: slice | np.ndarray, phi: np.ndarray,
                offsets: tuple[float, ...] = (0.0,)) -> np.ndarray:
        """Descriptors of windows ``rows`` with facings ``phi``, at each facing offset.

        Returns
        -------
        ndarray of float32 (len(offsets), N, d)
            The descriptor of the window turned so that ``phi + offset`` faces +X.
        """
        n = w.x.shape[1]
        bx, bz, by = self.basis[:n], self.basis[n:2 * n], self.basis[2 * n:]
        x, z, y = _raw(w, rows, np.zeros(len(phi)))
        c0, s0 = np.cos(phi)[:, None], np.sin(phi)[:, None]
        # turning by -(phi + o): x' = cos(o) X + sin(o) Z, z' = -sin(o) X + cos(o) Z with
        # X, Z the coordinates turned by -phi; so two projections serve every offset
        xr, zr = c0 * x + s0 * z, -s0 * x + c0 * z
        p1 = xr @ bx + zr @ bz
        p2 = zr @ bx - xr @ bz
        p0 = y @ by - self.mean @ self.basis
        return np.stack([(np.cos(o) * p1 + np.sin(o) * p2 + p0) for o in offsets]
                        ).astype(np.float32)


def fit_descriptors(end_w: dist.Windows, start_w: dist.Windows, end_phi: np.ndarray,
                    start_phi: np.ndarray, dims: int = DIMS) -> Descriptors:
    """The PCA of the end and start windows' descriptors (on at most :data:`FIT_ROWS`).

    The subset is every ``s``-th end and start window, ``s`` the smallest stride that
    keeps it within :data:`FIT_ROWS`, so the fit depends on the windows only.
    """
    total = len(end_w) + len(start_w)
    step = max(1, -(-total // FIT_ROWS))
    ie = np.arange(0, len(end_w), step)
    i_s = np.arange(0, len(start_w), step)
    parts = [np.concatenate(_raw(end_w, ie, end_phi[ie]), axis=1),
             np.concatenate(_raw(start_w, i_s, start_phi[i_s]), axis=1)]
    a = np.concatenate(parts)
    mean = a.mean(axis=0)
    a -= mean
    cov = a.T @ a
    d = int(min(dims, len(a), cov.shape[0]))
    _, vecs = eigh(cov, subset_by_index=[cov.shape[0] - d, cov.shape[0] - 1])  # ascending
    basis = vecs[:, ::-1]
    # a fixed sign per direction (eigh may return either)
    basis = basis * np.where(basis[np.abs(basis).argmax(axis=0), np.arange(d)] < 0, -1, 1)
    return Descriptors(mean, np.ascontiguousarray(basis))


def rank_union(dist2: np.ndarray, idx: np.ndarray, m: int) -> np.ndarray:
    """Per row, the ``m`` distinct indices of ``idx`` with the smallest ``dist2``.

    ``dist2``/``idx`` are ``(r, q)``: several queries' neighbours side by side (an index
    may appear more than once; it ranks by its smallest distance, ties by index). Each
    row must hold at least ``m`` distinct indices. The result is sorted by index.

    Examples
    --------
    >>> rank_union(np.array([[0.5, 0.1, 0.2, 0.1]]), np.array([[4, 4, 7, 2]]), 2).tolist()
    [[2, 4]]
    """
    r, q = idx.shape
    row = np.repeat(np.arange(r), q)
    d, ix = dist2.ravel(), idx.ravel()
    o = np.lexsort((d, ix, row))                   # by row, index, distance
    row, d, ix = row[o], d[o], ix[o]
    first = np.ones(len(o), bool)
    first[1:] = (row[1:] != row[:-1]) | (ix[1:] != ix[:-1])
    row, d, ix = row[first], d[first], ix[first]
    o = np.lexsort((ix, d, row))                   # by row, distance, index
    row, ix = row[o], ix[o]
    starts = np.searchsorted(row, np.arange(r))
    rank = np.arange(len(row)) - starts[row]
    keep = rank < m
    out = np.empty((r, m), np.int64)
    out[row[keep], rank[keep]] = ix[keep]
    out.sort(axis=1)
    return out


@dataclass(frozen=True)
class NeighbourSearch:
    """What a block of the default build needs to find its end nodes' neighbours.

    Attributes
    ----------
    descriptors : Descriptors
    tree : cKDTree
        Over the start windows' descriptors.
    end_phi : ndarray (n,)
        Facing of every end window.
    offsets : tuple of float
        Facing offsets each end window is queried at.
    neighbours : int
        Start nodes kept per end node (``min(neighbours, n)``).
    """

    descriptors: Descriptors
    tree: cKDTree
    end_phi: np.ndarray
    offsets: tuple[float, ...]
    neighbours: int

    @classmethod
    def build(cls, end_w: dist.Windows, start_w: dist.Windows, end_phi: np.ndarray,
              start_phi: np.ndarray, *, neighbours: int, hips_found: bool = True
              ) -> NeighbourSearch:
        """Fit the descriptors and index the start windows."""
        desc = fit_descriptors(end_w, start_w, end_phi, start_phi)
        start_d = desc.project(start_w, slice(None), start_phi)[0]
        return cls(desc, cKDTree(start_d), np.asarray(end_phi, np.float64),
                   ROTATIONS if hips_found else FULL_CIRCLE,
                   int(min(neighbours, len(start_w))))

    def query(self, end_w: dist.Windows, rows: slice) -> np.ndarray:
        """The candidate start nodes of end nodes ``rows``: ``(r, neighbours)``, sorted."""
        m = self.neighbours
        q = self.descriptors.project(end_w, rows, self.end_phi[rows], self.offsets)
        ds, ixs = [], []
        for j, qo in enumerate(q):
            kk = m if j == 0 else min(OFFSET_NEIGHBOURS, m)
            d_, i_ = self.tree.query(qo, k=kk, eps=QUERY_EPS)
            ds.append(np.asarray(d_).reshape(len(qo), kk))
            ixs.append(np.asarray(i_).reshape(len(qo), kk))
        return rank_union(np.concatenate(ds, axis=1), np.concatenate(ixs, axis=1), m)
