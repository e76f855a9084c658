"""Node distance of the motion graph: eq. 3 of the paper, after Kovar et al. (2002).

Two windows of ``k`` frames are compared as weighted point clouds of joint positions
after the floor transformation ``T(θ, x0, z0)`` (rotate by θ about +Y through the
origin, then translate by ``(x0, 0, z0)``) that brings the second closest to the first::

    D(P, P') = min_{θ, x0, z0}  Σ_i w_i ‖p_i − T(θ, x0, z0) p'_i‖²        (Σ_i w_i = 1)

Closed form (derived here; the paper's printed version has sign slips)
------------------------------------------------------------------------
With ``R_θ (x, y, z) = (x cosθ + z sinθ, y, −x sinθ + z cosθ)`` and ``t = (x0, 0, z0)``,
the objective is quadratic in ``t``; setting its gradient to zero gives
``t = m − R_θ m'`` where ``m = Σ w (x, z)`` and ``m'`` are the weighted floor centroids
(y is not translated). Substituting, with centred floor coordinates
``x̃ = x − m_x``, ``z̃ = z − m_z`` (and likewise for the primed cloud)::

    Σ w ‖p − R p' − t‖² = Σ w (x̃² + z̃² + y²) + Σ w (x̃'² + z̃'² + y'²) − 2 Σ w y y'
                          − 2 (a cosθ + b sinθ)
    a = Σ w (x̃ x̃' + z̃ z̃'),          b = Σ w (x̃ z̃' − z̃ x̃')

so the minimiser is ``θ = atan2(b, a)`` (the quadrant matters: plain ``arctan`` may
return the maximiser) and the minimum is the same sum with ``√(a² + b²)`` in place of
``a cosθ + b sinθ``. Written with uncentred sums ``X = Σ w x`` (and Σ w = W), this is
Kovar's ``θ = atan2(Σ w (x z' − x' z) − (X Z' − X' Z)/W, Σ w (x x' + z z') − (X X' + Z Z')/W)``,
``x0 = (X − X' cosθ − Z' sinθ)/W``, ``z0 = (Z + X' sinθ − Z' cosθ)/W``; the paper prints
``+ X̄' Z̄`` in the numerator, ``− X̄' sinθ`` in ``z0`` and ``x`` for ``X̄`` in ``x0``.

All pairs at once
-----------------
Every quantity above is a sum of products of one coordinate of the first window and
one of the second, so for ``N`` end windows and ``M`` start windows, flattened to
``n = k·J`` weighted points, ``a``, ``b`` and ``Σ w y y'`` are three matrix products
of ``(N, n)`` by ``(n, M)`` arrays. :func:`distance_blocks` evaluates them in row blocks
(float64), so memory is ``O(block · M + (N + M) · n)`` whatever the size of the library.

References
----------
.. [1] K.-M. Chen, S.-T. Shen, S. D. Prior, "Using music and motion analysis to
   construct 3D animations and visualizations", Digital Creativity 19(2), 2008
   (eq. 3, the node distance).
.. [2] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002
   (the closed form of the alignment).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Windows",
    "prepare_windows",
    "node_windows",
    "block_distance",
    "distance_blocks",
    "pairwise_distances",
    "align_pairs",
    "subset_distance",
    "row_distance",
    "normalise_weights",
]


def normalise_weights(weights: np.ndarray | None, k: int, n_joints: int) -> np.ndarray:
    """Point weights ``[k, J]`` summing to 1.

    ``weights`` may be None (uniform), per joint ``[J]`` or per window point ``[k, J]``.
    """
    if weights is None:
        w = np.ones((k, n_joints))
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape == (n_joints,):
            w = np.broadcast_to(w, (k, n_joints))
        if w.shape != (k, n_joints):
            raise ValueError(f"weights must have shape ({n_joints},) or ({k}, {n_joints}), "
                             f"got {w.shape}")
        if np.any(w < 0) or not np.isfinite(w).all() or w.sum() <= 0:
            raise ValueError("weights must be finite, non-negative and not all zero")
    return np.ascontiguousarray(w / w.sum())


@dataclass(frozen=True)
class Windows:
    """Windows prepared for the all-pairs distance.

    Attributes
    ----------
    x, z, y : ndarray (N, n)
        Floor-centred x, z and raw y of the ``n ≤ k·J`` points of each window with a
        non-zero weight.
    centroid : ndarray (N, 2)
        Weighted floor centroid ``(x, z)`` of each window, metres.
    norm2 : ndarray (N,)
        ``Σ w (x̃² + z̃² + y²)``.
    w : ndarray (n,)
        Point weights (the non-zero ones), summing to 1.
    """

    x: np.ndarray
    z: np.ndarray
    y: np.ndarray
    centroid: np.ndarray
    norm2: np.ndarray
    w: np.ndarray

    def __len__(self) -> int:
        return int(self.x.shape[0])


def prepare_windows(windows: np.ndarray, weights: np.ndarray | None = None) -> Windows:
    """Centre windows ``[N, k, J, 3]`` (metres, Y up) on their floor centroids.

    Parameters
    ----------
    windows : ndarray, shape (N, k, J, 3)
        Joint positions of N windows of k frames.
    weights : ndarray, optional
        Per joint ``[J]`` or per point ``[k, J]``; normalised to sum 1.
    """
    p = np.asarray(windows, dtype=np.float64)
    if p.ndim != 4 or p.shape[-1] != 3:
        raise ValueError(f"windows must have shape (N, k, J, 3), got {p.shape}")
    n_win, k, j = p.shape[:3]
    w = normalise_weights(weights, k, j).reshape(-1)
    flat = p.reshape(n_win, k * j, 3)
    used = w > 0                      # zero-weight points (end sites by default) drop out
    if not used.all():
        w, flat = w[used], flat[:, used]
    x, y, z = flat[..., 0], flat[..., 1], flat[..., 2]
    cx = x @ w
    cz = z @ w
    xc = x - cx[:, None]
    zc = z - cz[:, None]
    norm2 = (xc * xc + zc * zc + y * y) @ w
    return Windows(np.ascontiguousarray(xc), np.ascontiguousarray(zc),
                   np.ascontiguousarray(y), np.stack([cx, cz], axis=1), norm2, w)


def node_windows(positions: np.ndarray, frames: np.ndarray, k: int, side: str) -> np.ndarray:
    """Windows of ``k`` frames at node ``frames`` of one clip's positions ``[F, J, 3]``.

    ``side="after"``: frames ``f .. f+k-1`` (the natural continuation after an end node);
    ``side="before"``: frames ``f-k .. f-1`` (the lead-in of a start node). The caller
    guarantees the frames exist.
    """
    frames = np.asarray(frames, dtype=np.int64)
    offs = np.arange(k) if side == "after" else np.arange(-k, 0)
    if side not in ("after", "before"):
        raise ValueError("side must be 'after' or 'before'")
    idx = frames[:, None] + offs[None, :]
    if idx.size and (idx.min() < 0 or idx.max() >= len(positions)):
        raise ValueError("node window outside the clip")
    return positions[idx]


def _block(a: Windows, b: Windows, rows: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = a.w
    xa = a.x[rows] * w
    za = a.z[rows] * w
    ya = a.y[rows] * w
    cos_term = xa @ b.x.T + za @ b.z.T          # a = Σ w (x̃ x̃' + z̃ z̃')
    sin_term = xa @ b.z.T - za @ b.x.T          # b = Σ w (x̃ z̃' − z̃ x̃')
    yy = ya @ b.y.T
    d = a.norm2[rows, None] + b.norm2[None, :] - 2.0 * yy - 2.0 * np.hypot(cos_term, sin_term)
    np.maximum(d, 0.0, out=d)
    return d, cos_term, sin_term


def block_distance(a: Windows, b: Windows, rows: slice) -> np.ndarray:
    """``D[rows, :]``: the distance of end windows ``a[rows]`` to every start window, m².

    Both window sets must use the same weights (:func:`prepare_windows` with equal
    weights).
    """
    if a.w.shape != b.w.shape or not np.array_equal(a.w, b.w):
        raise ValueError("both window sets must use the same weights")
    return _block(a, b, rows)[0]


def distance_blocks(a: Windows, b: Windows, *, block: int = 256
                    ) -> Iterator[tuple[slice, np.ndarray]]:
    """Yield ``(rows, D[rows, :])``: the distance of each end window to every start window.

    Each block costs ``O(block · len(b))`` memory; distances are in m² (weights sum 1,
    so D is the weighted mean squared point distance after alignment).
    """
    if a.w.shape != b.w.shape or not np.array_equal(a.w, b.w):
        raise ValueError("both window sets must use the same weights")
    block = max(1, int(block))
    for start in range(0, len(a), block):
        rows = slice(start, min(start + block, len(a)))
        d, _, _ = _block(a, b, rows)
        yield rows, d


def pairwise_distances(a: Windows, b: Windows, *, block: int = 256,
                       return_transform: bool = False):
    """The full ``[len(a), len(b)]`` distance matrix (m²), optionally with the alignment.

    Parameters
    ----------
    a, b : Windows
        End-node windows and start-node windows from :func:`prepare_windows`.
    return_transform : bool
        Also return ``theta, x0, z0`` arrays: ``T(θ, x0, z0)`` maps ``b``'s window onto
        ``a``'s.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> w = prepare_windows(rng.normal(size=(3, 4, 5, 3)))
    >>> d = pairwise_distances(w, w)
    >>> bool(np.allclose(np.diag(d), 0.0, atol=1e-12))
    True
    """
    d = np.empty((len(a), len(b)))
    if return_transform:
        theta = np.empty_like(d)
    for start in range(0, len(a), max(1, int(block))):
        rows = slice(start, min(start + int(block), len(a)))
        d[rows], c, s = _block(a, b, rows)
        if return_transform:
            theta[rows] = np.arctan2(s, c)
    if not return_transform:
        return d
    ct, st = np.cos(theta), np.sin(theta)
    mb_x, mb_z = b.centroid[:, 0][None, :], b.centroid[:, 1][None, :]
    x0 = a.centroid[:, 0][:, None] - (ct * mb_x + st * mb_z)
    z0 = a.centroid[:, 1][:, None] - (-st * mb_x + ct * mb_z)
    return d, theta, x0, z0


def align_pairs(a: Windows, b: Windows, ia: np.ndarray, ib: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distance and alignment of chosen pairs ``(a[ia[p]], b[ib[p]])``, vectorised.

    Returns
    -------
    d, theta, x0, z0 : ndarray (P,)
        Distance (m²) and the transform ``T(θ, x0, z0)`` taking window ``b[ib]`` onto
        ``a[ia]`` (θ radians about +Y, x0/z0 metres).
    """
    ia = np.asarray(ia, dtype=np.int64)
    ib = np.asarray(ib, dtype=np.int64)
    w = a.w
    xa, za, ya = a.x[ia] * w, a.z[ia] * w, a.y[ia] * w
    xb, zb, yb = b.x[ib], b.z[ib], b.y[ib]
    c = np.einsum("pn,pn->p", xa, xb) + np.einsum("pn,pn->p", za, zb)
    s = np.einsum("pn,pn->p", xa, zb) - np.einsum("pn,pn->p", za, xb)
    yy = np.einsum("pn,pn->p", ya, yb)
    d = np.maximum(a.norm2[ia] + b.norm2[ib] - 2 * yy - 2 * np.hypot(c, s), 0.0)
    theta = np.arctan2(s, c)
    ct, st = np.cos(theta), np.sin(theta)
    mb = b.centroid[ib]
    ma = a.centroid[ia]
    x0 = ma[:, 0] - (ct * mb[:, 0] + st * mb[:, 1])
    z0 = ma[:, 1] - (-st * mb[:, 0] + ct * mb[:, 1])
    return d, theta, x0, z0


def subset_distance(a: Windows, b: Windows, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """``D[ia][:, ib]``: the distance of end windows ``a[ia]`` to start windows ``b[ib]``, m².

    Three matrix products of the gathered rows (as :func:`block_distance`, which is
    this with ``ia`` a slice and ``ib`` every start window).
    """
    w = a.w
    xa, za, ya = a.x[ia] * w, a.z[ia] * w, a.y[ia] * w
    xb, zb, yb = b.x[ib], b.z[ib], b.y[ib]
    c = xa @ xb.T + za @ zb.T
    s = xa @ zb.T - za @ xb.T
    d = (a.norm2[ia, None] + b.norm2[None, ib] - 2.0 * (ya @ yb.T)
         - 2.0 * np.hypot(c, s))
    return np.maximum(d, 0.0, out=d)


def row_distance(a: Windows, b: Windows, rows: slice, cols: np.ndarray, *,
                 chunk: int = 32) -> np.ndarray:
    """``D[i, cols[i - rows.start, q]]``: each end window of ``rows`` to its own start windows.

    Parameters
    ----------
    a, b : Windows
    rows : slice
        End windows.
    cols : ndarray of int (r, q)
        Per end window, the start windows to compare it with.
    chunk : int
        End windows per step (memory: ``chunk · q · n`` values of each coordinate).

    Returns
    -------
    ndarray (r, q)
        Distances, m² (float64; float32 windows are widened per step).
    """
    w = a.w
    r0 = rows.start or 0
    out = np.empty(cols.shape)
    for lo in range(0, cols.shape[0], chunk):
        hi = min(lo + chunk, cols.shape[0])
        ia = np.arange(r0 + lo, r0 + hi)
        cb = cols[lo:hi]
        xa = np.asarray(a.x[ia], np.float64) * w
        za = np.asarray(a.z[ia], np.float64) * w
        ya = np.asarray(a.y[ia], np.float64) * w
        xb, zb, yb = (np.asarray(v[cb], np.float64) for v in (b.x, b.z, b.y))
        c = np.einsum("rn,rqn->rq", xa, xb) + np.einsum("rn,rqn->rq", za, zb)
        s = np.einsum("rn,rqn->rq", xa, zb) - np.einsum("rn,rqn->rq", za, xb)
        yy = np.einsum("rn,rqn->rq", ya, yb)
        d = a.norm2[ia, None] + b.norm2[cb] - 2.0 * yy - 2.0 * np.hypot(c, s)
        out[lo:hi] = np.maximum(d, 0.0)
    return out
