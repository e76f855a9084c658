"""The closed-form all-pairs node distance against a brute-force per-pair oracle."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from dancegraph.graph.distance import (
    align_pairs,
    block_distance,
    distance_blocks,
    node_windows,
    pairwise_distances,
    prepare_windows,
)


def _apply(theta: float, x0: float, z0: float, p: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty_like(p)
    out[..., 0] = c * p[..., 0] + s * p[..., 2] + x0
    out[..., 1] = p[..., 1]
    out[..., 2] = -s * p[..., 0] + c * p[..., 2] + z0
    return out


def oracle_distance(p: np.ndarray, q: np.ndarray, w: np.ndarray | None = None
                    ) -> tuple[float, float, float, float]:
    """Eq. 3 for one pair by brute force: a dense search over θ, refined by Brent.

    For each θ the best floor translation is the weighted least-squares one (the weighted
    mean of ``p - R_θ q`` in x and z). Returns ``(D, θ, x0, z0)`` with weights summing 1.
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 3)
    w = np.ones(len(p)) if w is None else np.asarray(w, dtype=np.float64).reshape(-1)
    w = w / w.sum()

    def cost(theta: float) -> tuple[float, float, float]:
        r = _apply(theta, 0.0, 0.0, q)
        x0 = float(w @ (p[:, 0] - r[:, 0]))
        z0 = float(w @ (p[:, 2] - r[:, 2]))
        diff = p - _apply(theta, x0, z0, q)
        return float(w @ np.sum(diff * diff, axis=1)), x0, z0

    grid = np.linspace(-np.pi, np.pi, 721)
    vals = [cost(t)[0] for t in grid]
    i = int(np.argmin(vals))
    res = minimize_scalar(lambda t: cost(t)[0], bounds=(grid[max(i - 1, 0)],
                          grid[min(i + 1, len(grid) - 1)]), method="bounded",
                          options={"xatol": 1e-12})
    theta = float(res.x)
    d, x0, z0 = cost(theta)
    return d, theta, x0, z0


def _random_windows(rng: np.random.Generator, n: int, k: int, j: int) -> np.ndarray:
    # A body-like cloud: heights 0..1.8 m, spread 0.5 m, placed anywhere on a 10 m floor
    # and turned to any heading.
    base = rng.normal(size=(n, k, j, 3)) * [0.3, 0.5, 0.3] + [0.0, 0.9, 0.0]
    theta = rng.uniform(-np.pi, np.pi, n)
    out = np.stack([_apply(t, *rng.uniform(-5, 5, 2), b) for t, b in zip(theta, base,
                                                                           strict=True)])
    return out


def _close(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert np.all(np.abs(a - b) <= 1e-6 * np.abs(b) + 1e-9), (a, b)


def test_all_pairs_match_oracle_random_clouds():
    rng = np.random.default_rng(1)
    a_raw = _random_windows(rng, 5, 4, 6)
    b_raw = _random_windows(rng, 4, 4, 6)
    weights = rng.uniform(0.1, 2.0, size=6)
    a, b = prepare_windows(a_raw, weights), prepare_windows(b_raw, weights)
    d, theta, x0, z0 = pairwise_distances(a, b, block=2, return_transform=True)
    wpts = np.broadcast_to(weights, (4, 6))
    for i in range(5):
        for j in range(4):
            od, ot, ox, oz = oracle_distance(a_raw[i], b_raw[j], wpts)
            _close(d[i, j], od)
            # the alignment itself reproduces the distance
            moved = _apply(theta[i, j], x0[i, j], z0[i, j], b_raw[j].reshape(-1, 3))
            diff = a_raw[i].reshape(-1, 3) - moved
            w = wpts.reshape(-1) / wpts.sum()
            _close(w @ np.sum(diff ** 2, axis=1), od)
            assert abs(np.angle(np.exp(1j * (theta[i, j] - ot)))) < 1e-4


def test_known_transform_is_recovered_exactly():
    rng = np.random.default_rng(2)
    p = _random_windows(rng, 1, 3, 8)[0]
    # q is p moved by the inverse of T(0.7, 1.5, -2.0): aligning q onto p recovers it
    c, s = np.cos(0.7), np.sin(0.7)
    shifted = p.reshape(-1, 3) - [1.5, 0.0, -2.0]
    q = np.empty_like(shifted)
    q[:, 0] = c * shifted[:, 0] - s * shifted[:, 2]
    q[:, 1] = shifted[:, 1]
    q[:, 2] = s * shifted[:, 0] + c * shifted[:, 2]
    a, b = prepare_windows(p[None]), prepare_windows(q.reshape(1, 3, 8, 3))
    d, theta, x0, z0 = align_pairs(a, b, [0], [0])
    assert d[0] < 1e-20
    np.testing.assert_allclose([theta[0], x0[0], z0[0]], [0.7, 1.5, -2.0], atol=1e-12)


def test_quadrant_beyond_half_turn():
    # θ near π: arctan without atan2 would pick the maximiser
    rng = np.random.default_rng(3)
    p = _random_windows(rng, 1, 2, 7)[0]
    q = _apply(-3.0, 0.2, 0.1, p.reshape(-1, 3)).reshape(1, 2, 7, 3)
    a, b = prepare_windows(p[None]), prepare_windows(q)
    d, theta, _, _ = align_pairs(a, b, [0], [0])
    assert d[0] < 1e-20
    assert abs(abs(theta[0]) - 3.0) < 1e-9


def test_blocks_agree_with_full_matrix_and_pairs():
    rng = np.random.default_rng(4)
    a = prepare_windows(_random_windows(rng, 23, 3, 5))
    b = prepare_windows(_random_windows(rng, 17, 3, 5))
    full = pairwise_distances(a, b, block=1000)
    parts = np.vstack([d for _, d in distance_blocks(a, b, block=4)])
    np.testing.assert_allclose(parts, full, rtol=1e-12, atol=1e-14)
    ia, ib = np.meshgrid(np.arange(23), np.arange(17), indexing="ij")
    d, *_ = align_pairs(a, b, ia.ravel(), ib.ravel())
    np.testing.assert_allclose(d.reshape(23, 17), full, rtol=1e-10, atol=1e-13)


def test_invariance_and_symmetry():
    rng = np.random.default_rng(5)
    raw = _random_windows(rng, 6, 4, 5)
    w = prepare_windows(raw)
    d = pairwise_distances(w, w)
    np.testing.assert_allclose(d, d.T, rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(np.diag(d)) < 1e-12)
    moved = np.stack([_apply(rng.uniform(-3, 3), *rng.uniform(-9, 9, 2), r) for r in raw])
    np.testing.assert_allclose(pairwise_distances(prepare_windows(moved), w), d,
                               rtol=1e-9, atol=1e-12)


def test_node_windows_sides_and_bounds():
    pos = np.arange(10 * 2 * 3, dtype=float).reshape(10, 2, 3)
    after = node_windows(pos, np.array([2, 5]), 3, "after")
    before = node_windows(pos, np.array([3, 9]), 3, "before")
    np.testing.assert_array_equal(after[1], pos[5:8])
    np.testing.assert_array_equal(before[1], pos[6:9])
    with pytest.raises(ValueError):
        node_windows(pos, np.array([8]), 3, "after")
    with pytest.raises(ValueError):
        node_windows(pos, np.array([2]), 3, "before")


def test_bad_weights_refused():
    rng = np.random.default_rng(6)
    with pytest.raises(ValueError):
        prepare_windows(rng.normal(size=(2, 3, 4, 3)), np.array([1.0, -1.0, 1.0, 1.0]))
    with pytest.raises(ValueError):
        prepare_windows(rng.normal(size=(2, 3, 4, 3)), np.ones(5))


def test_block_distance_is_rows_of_the_matrix():
    rng = np.random.default_rng(3)
    a = prepare_windows(rng.normal(size=(9, 3, 4, 3)))
    b = prepare_windows(rng.normal(size=(7, 3, 4, 3)))
    full = pairwise_distances(a, b)
    for rows in (slice(0, 9), slice(2, 5), slice(8, 9)):
        # (a one-row block may round differently: BLAS takes another kernel for it)
        np.testing.assert_allclose(block_distance(a, b, rows), full[rows], rtol=1e-12,
                                   atol=1e-14)
    other = prepare_windows(rng.normal(size=(7, 3, 4, 3)), np.arange(1.0, 5.0))
    with pytest.raises(ValueError, match="same weights"):
        block_distance(a, other, slice(0, 2))
