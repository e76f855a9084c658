"""The sub-quadratic default build against the exact all-pairs oracle (issue 15)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph.examples import example_library
from dancegraph.graph import candidates as cand_mod
from dancegraph.graph import descriptor, stages
from dancegraph.graph import distance as dist
from dancegraph.graph.build import build_graph
from dancegraph.graph.candidates import (
    block_candidates,
    block_sample,
    candidate_transitions,
    clip_blocks,
)
from dancegraph.graph.params import BuildParams
from dancegraph.graph.store import library_inputs


def _prepared(library, p: BuildParams):
    sk, clips, _ = library_inputs(library)
    lib = stages.segment_library(sk, clips, p)
    windows = stages.node_windows_of(lib, p, stages.joint_weights(None, sk))
    return sk, lib, windows


def _pairs(c) -> set[tuple[int, int]]:
    return set(zip(c.src.tolist(), c.dst.tolist(), strict=True))


@pytest.fixture(scope="module")
def example():
    p = BuildParams()
    return (p, *_prepared(example_library(), p))


def test_default_path_recalls_the_exact_candidates_on_the_example(example):
    p, sk, lib, windows = example
    exact = candidate_transitions(*windows, lib.nodes, p.replace(exact=True))
    search = stages.neighbour_search(lib, windows, sk, p)
    assert search.neighbours == min(64, len(lib.nodes))
    fast = candidate_transitions(*windows, lib.nodes, p, search=search)
    assert fast.threshold == exact.threshold            # the same sample, the same threshold
    assert len(_pairs(exact) & _pairs(fast)) >= 0.98 * len(_pairs(exact))
    n = len(lib.nodes)             # 64 n pairs plus the sample (every pair when n² is small)
    assert fast.pairs == n * min(64, n) + exact.pairs


def test_the_neighbours_are_where_eq3_is_computed(example):
    p, sk, lib, windows = example
    search = stages.neighbour_search(lib, windows, sk, p.replace(neighbours=8))
    rows = clip_blocks(lib.nodes.clip, p.block)[0]
    cols = search.query(windows[0], rows)
    assert cols.shape == (rows.stop - rows.start, 8)
    assert all(len(set(r)) == 8 and list(r) == sorted(r) for r in cols.tolist())
    # row_distance is eq. 3 on those pairs, as the exact all-pairs matrix has it
    d = dist.row_distance(*windows, rows, cols)
    full = dist.pairwise_distances(*windows)
    np.testing.assert_allclose(d, np.take_along_axis(full[rows], cols, axis=1),
                               rtol=1e-9, atol=1e-12)


def test_block_sample_is_the_exact_paths_sample(example, monkeypatch):
    p, sk, lib, windows = example
    n = len(lib.nodes)
    for pairs in (n * n, n * n // 3, n * n // 7 + 5, 1000):   # stride 1, 3, 7ish, large
        monkeypatch.setattr(cand_mod, "SAMPLE_PAIRS", pairs)
        for rows in clip_blocks(lib.nodes.clip, 37):
            ref = block_candidates(*windows, lib.nodes, rows, k=p.k, min_gap=p.min_gap,
                                   max_out=p.max_out).sample
            got, computed = block_sample(*windows, lib.nodes, rows, k=p.k, min_gap=p.min_gap)
            np.testing.assert_allclose(np.sort(got), np.sort(ref), rtol=1e-6, atol=1e-9)
            assert computed >= len(got)


def test_descriptor_distance_bounds_eq3_from_above(example):
    p, sk, lib, (end_w, start_w) = example
    gs, ge = lib.global_frames()
    hips = descriptor.hip_joints(sk)
    assert hips is not None
    pe = descriptor.window_facing(lib.positions, ge, p.k, "after", hips)
    ps = descriptor.window_facing(lib.positions, gs, p.k, "before", hips)
    rng = np.random.default_rng(0)
    ia, ib = rng.integers(0, len(end_w), 300), rng.integers(0, len(start_w), 300)
    ea = np.concatenate(descriptor._raw(end_w, ia, pe[ia]), axis=1)
    sb = np.concatenate(descriptor._raw(start_w, ib, ps[ib]), axis=1)
    canon = ((ea - sb) ** 2).sum(axis=1)          # eq. 3's sum at the facings' rotation
    d, *_ = dist.align_pairs(end_w, start_w, ia, ib)
    assert np.all(canon >= d - 1e-9)
    assert np.median(canon / np.maximum(d, 1e-12)) < 2.0   # and not a loose bound


def test_rank_union_keeps_each_index_once_by_its_best_distance():
    d = np.array([[0.3, 0.1, 0.2, 0.05, 0.4], [1.0, 2.0, 3.0, 0.5, 0.5]])
    i = np.array([[5, 5, 2, 9, 1], [0, 1, 2, 3, 0]])
    np.testing.assert_array_equal(descriptor.rank_union(d, i, 3), [[2, 5, 9], [0, 1, 3]])


def test_exact_is_a_build_parameter_with_its_own_graph(example):
    lib = example_library()
    g_exact = build_graph(lib, cache=False, exact=True)
    g_fast = build_graph(lib, cache=False)
    assert g_exact.params["exact"] is True and g_fast.params["exact"] is False
    assert g_exact.stats["pairs_compared"] == g_exact.stats["nodes_compared"] ** 2
    a = set(zip(g_exact.blend.a0.tolist(), g_exact.blend.b0.tolist(), strict=True))
    b = set(zip(g_fast.blend.a0.tolist(), g_fast.blend.b0.tolist(), strict=True))
    assert len(a & b) >= 0.98 * len(a)


def test_cmu_recall_at_least_098():
    require_path(CMU)
    from dancegraph.motion.library import load_library

    p = BuildParams()
    sk, lib, windows = _prepared(load_library(CMU), p)
    exact = candidate_transitions(*windows, lib.nodes, p.replace(exact=True))
    fast = candidate_transitions(*windows, lib.nodes, p,
                                 search=stages.neighbour_search(lib, windows, sk, p))
    assert fast.threshold == exact.threshold
    recall = len(_pairs(exact) & _pairs(fast)) / len(_pairs(exact))
    assert recall >= 0.98, recall
    assert fast.pairs < 1.2 * exact.pairs         # 64 n + the sample (every pair at x1)
