"""The graph build on a 2-worker Dask LocalCluster gives the in-process graph (issue 15)."""

from __future__ import annotations

import collections

import numpy as np
import pytest
from conftest import require_module

from dancegraph.distributed import open_backend
from dancegraph.examples import example_library
from dancegraph.graph.build import build_graph
from dancegraph.motion.bvh import save_bvh
from dancegraph.motion.library import load_library


def _same_graph(a, b) -> None:
    for name in ("root_positions", "rotations", "clip_offsets", "clip_fps"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.segments == b.segments
    for f in ("src", "dst", "theta", "x0", "z0"):
        np.testing.assert_array_equal(getattr(a.edges, f), getattr(b.edges, f))
    for k, v in a.blend.as_dict().items():
        np.testing.assert_array_equal(v, b.blend.as_dict()[k])
    timing = {k for k in a.stats if k.endswith("_seconds")}
    assert set(a.stats) == set(b.stats)
    for k in set(a.stats) - timing:
        if isinstance(a.stats[k], np.ndarray):
            np.testing.assert_array_equal(a.stats[k], b.stats[k])
        else:
            assert a.stats[k] == b.stats[k], k
    assert a.params == b.params and a.library == b.library


@pytest.mark.parametrize("exact", [False, True])
def test_two_worker_build_is_the_in_process_build(exact):
    require_module("distributed")
    lib = example_library()
    params = {"block": 8, "exact": exact}           # ~10 blocks of clips: tasks to share
    ref = build_graph(lib, cache=False, **params)
    with open_backend(2) as backend:
        got = build_graph(lib, cache=False, backend=backend, **params)
        workers = collections.Counter(backend.task_workers)
    _same_graph(ref, got)
    assert len(workers) == 2, workers
    total = sum(workers.values())
    assert min(workers.values()) >= 0.3 * total, workers


def test_two_worker_build_carries_translation_tracks(tmp_path):
    """A library whose spine has varying position channels: the Dask build keeps the
    tracks exactly as the in-process build does (issue 14's tracks on issue 15's cluster)."""
    require_module("distributed")
    for c, m in enumerate(example_library()):
        j = m.skeleton.index("spine")
        tr = np.broadcast_to(m.skeleton.offsets[j], (m.n_frames, 3)).copy()
        tr[:, 0] += 0.01 * (c + 1)
        tr[:, 2] += 0.04 * np.arange(m.n_frames) / (m.n_frames - 1)
        save_bvh(m.with_arrays(translation_joints=(j,), translations=tr[:, None]),
                 tmp_path / f"{m.name}.bvh")
    lib = load_library(tmp_path)
    params = {"block": 8, "exact": False}
    ref = build_graph(lib, cache=False, **params)
    assert ref.translation_joints and np.ptp(ref.translations) > 0
    with open_backend(2) as backend:
        got = build_graph(lib, cache=False, backend=backend, **params)
    _same_graph(ref, got)
    assert got.translation_joints == ref.translation_joints
    np.testing.assert_array_equal(got.translations, ref.translations)
    for i in range(len(ref.segments)):
        np.testing.assert_array_equal(got.segment_motion(i).translations,
                                      ref.segment_motion(i).translations)
