"""MotionGraph: build, transitions, pruning, save/load, cache, walks, bad input."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from conftest import CMU, require_path
from scipy.sparse import coo_matrix, csr_array
from scipy.sparse.csgraph import connected_components
from test_distance import oracle_distance

from dancegraph._util import cache_dir
from dancegraph.errors import InputError, LibraryError
from dancegraph.graph import stages, store
from dancegraph.graph.blend import _smooth_blends
from dancegraph.graph.build import (
    FORMAT_VERSION,
    MotionGraph,
    blend_weights,
    build_graph,
    graph_windows,
)
from dancegraph.graph.candidates import candidate_transitions, clip_blocks
from dancegraph.graph.distance import node_windows, pairwise_distances
from dancegraph.graph.elements import Blends, adjacency, csgraph
from dancegraph.graph.params import BuildParams
from dancegraph.graph.store import graph_key, library_inputs, load_graph
from dancegraph.graph.walk import assemble, compose, place, random_walk
from dancegraph.motion import quat
from dancegraph.motion.kinematics import forward_kinematics, transform_floor
from dancegraph.motion.skeleton import Motion, Skeleton

FPS = 30.0


def dancer(names: tuple[str, ...] = ("hips", "spine", "head", "head_end", "larm", "lhand",
                                     "rarm", "rhand", "lleg", "lfoot", "rleg", "rfoot")
           ) -> Skeleton:
    parents = np.array([-1, 0, 1, 2, 1, 4, 1, 6, 0, 8, 0, 10])
    offsets = np.array([[0, 0, 0], [0, .3, 0], [0, .3, 0], [0, .15, 0], [.2, .25, 0],
                        [.3, 0, 0], [-.2, .25, 0], [-.3, 0, 0], [.1, -.05, 0], [0, -.85, 0],
                        [-.1, -.05, 0], [0, -.85, 0.0]])
    ch = tuple(("Zrotation", "Xrotation", "Yrotation") if i else
               ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
               for i in range(12))
    ch = tuple(() if n.endswith("_end") else c for n, c in zip(names, ch, strict=True))
    return Skeleton(names, parents, offsets, ch)


_POSES = np.random.default_rng(42).uniform(-1.2, 1.2, size=(6, 5))   # shared key poses
_SWING = ((4, 2), (6, 2), (8, 0), (10, 0), (1, 0))                     # (joint, axis)


def dance_clip(sk: Skeleton, seconds: float, seed: int, name: str, fps: float = 60.0) -> Motion:
    """Moves between key poses of a shared vocabulary (eased, so speed is zero at each
    pose), in a random order with random timing, while walking slowly round a circle."""
    rng = np.random.default_rng(seed)
    f = int(seconds * fps)
    t = np.arange(f) / fps
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.4, 1.0, int(seconds / 0.4) + 2))])
    order = rng.integers(0, len(_POSES), len(times))
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    u = (t - times[i]) / (times[i + 1] - times[i])
    u = 3 * u * u - 2 * u ** 3
    angles = _POSES[order[i]] * (1 - u)[:, None] + _POSES[order[i + 1]] * u[:, None]
    rot = quat.identity((f, sk.n_joints))
    for c, (j, axis) in enumerate(_SWING):
        rot[:, j] = quat.from_axis_angle(np.eye(3)[axis], angles[:, c])
    heading = rng.uniform(-3, 3) + 0.2 * t
    rot[:, 0] = quat.yaw_quat(heading)
    root = np.stack([np.sin(0.2 * t) * 2, 0.95 + 0.03 * angles[:, 2], np.cos(0.2 * t) * 2],
                    axis=1)
    return Motion(sk, fps, root, rot, name=name)


@pytest.fixture(scope="module")
def clips() -> list[Motion]:
    sk = dancer()
    return [dance_clip(sk, 12.0, s, f"clip{s}") for s in range(4)]


@pytest.fixture(scope="module")
def graph(clips) -> MotionGraph:
    return build_graph(clips, cache=False, threshold_percentile=10.0)


def test_structure_and_invariants(graph: MotionGraph):
    segs = graph.segments
    assert len(graph.clip_names) == 4 and graph.fps == FPS
    assert all(s.index == i for i, s in enumerate(segs))
    regular = [s for s in segs if not s.transition]
    trans = [s for s in segs if s.transition]
    assert trans, "expected transitions"
    for s in regular:
        assert 0.25 - 1e-9 <= s.n_frames / FPS <= 2.0 + 1e-9
        assert s.n_frames == s.stop - s.start
        assert s.src_start == round(s.start * 2) and s.src_stop == round(s.stop * 2)
    assert all(s.kind == "tiny" and s.n_frames == graph.blend_frames for s in trans)
    assert {s.kind for s in regular} == {"big", "tiny"}
    thr = graph.stats["energy_threshold"]
    assert all((s.kind == "big") == (s.energy >= thr) for s in regular)
    # natural successors are edges with the identity transform
    for a, b in zip(regular[:-1], regular[1:], strict=True):
        if a.clip == b.clip and a.stop == b.start:
            e = graph.edge(a.index, b.index)
            assert graph.edge_transform(e) == (0.0, 0.0, 0.0)
    # a transition has exactly one way in and out: source -> T -> target
    for t in trans:
        assert [int(graph.edges.dst[e]) for e in graph.successors(t.index)] == [t.target]
        assert t.index in [int(graph.edges.dst[e]) for e in graph.successors(t.source)]
        assert t.label == f"{graph.clip_names[t.clip]}->{graph.clip_names[segs[t.target].clip]}"
        assert t.start == segs[t.source].stop
    # pruned to one strongly connected component
    n = len(segs)
    adj = coo_matrix((np.ones(len(graph.edges)), (graph.edges.src, graph.edges.dst)),
                     shape=(n, n))
    assert connected_components(adj, directed=True, connection="strong")[0] == 1
    assert 0 < graph.stats["scc_fraction"] <= 1
    summary = graph.summary()
    assert summary["segments"] == n and summary["big"] + summary["tiny"] == n
    assert summary["cross_clip_transitions"] > 0
    assert graph.stats["jerk_p95"] > graph.stats["jerk_p50"] > 0


def test_transition_blend_and_alignment(graph: MotionGraph):
    k = graph.blend_frames
    beta = blend_weights(k)
    assert beta[-1] == pytest.approx(1.0) and np.all(np.diff(beta) > 0)
    for t in [s for s in graph.segments if s.transition][:20]:
        a, b = graph.segments[t.source], graph.segments[t.target]
        blend = graph.segment_motion(t.index)
        assert blend.n_frames == k
        e = graph.edge(t.index, b.index)
        theta, x0, z0 = graph.edge_transform(e)
        clip_b = transform_floor(graph.clip_motion(b.clip), theta, x0, z0)
        # the last blended frame is B's lead-in frame s-1, aligned into A's coordinates
        np.testing.assert_allclose(blend.root_positions[-1], clip_b.root_positions[b.start - 1],
                                   atol=1e-9)
        # the first blended frame is mostly A's continuation frame e
        clip_a = graph.clip_motion(a.clip)
        step = np.linalg.norm(blend.root_positions[0] - clip_a.root_positions[a.stop])
        gap = np.linalg.norm(clip_b.root_positions[b.start - k] - clip_a.root_positions[a.stop])
        assert step <= beta[0] * gap + 1e-9
        # the recorded alignment is the closed-form optimum of the two windows
        pa = forward_kinematics(clip_a)
        pb = forward_kinematics(graph.clip_motion(b.clip))
        wa = node_windows(pa, np.array([a.stop]), k, "after")[0]
        wb = node_windows(pb, np.array([b.start]), k, "before")[0]
        w = np.broadcast_to((~graph.skeleton.end_sites).astype(float), (k, 12))
        od, *_ = oracle_distance(wa, wb, w)
        r = graph.blend.row(t.index)
        assert abs(graph.blend.distance[r] - od) <= 1e-6 * od + 1e-9
        assert graph.blend.distance[r] <= graph.stats["distance_threshold"] + 1e-12


def test_walk_is_continuous_and_deterministic(graph: MotionGraph):
    path = random_walk(graph, 600, np.random.default_rng(7))
    assert path == random_walk(graph, 600, np.random.default_rng(7))
    assert sum(graph.segments[i].n_frames for i in path) >= 600
    for a, b in zip(path[:-1], path[1:], strict=True):
        graph.edge(a, b)  # raises if not an edge
    m = assemble(graph, path)
    assert m.n_frames == sum(graph.segments[i].n_frames for i in path)
    steps = np.linalg.norm(np.diff(m.root_positions[:, [0, 2]], axis=0), axis=1)
    # the clips walk at 0.4 m/s (0.013 m per frame); no jump at any segment boundary
    assert steps.max() < 0.05
    world = place(graph, path)
    assert world[0] == (0.0, 0.0, 0.0) and len(world) == len(path)
    with pytest.raises(InputError):
        place(graph, [path[0], path[0] + 10_000])


def test_compose_matches_sequential_transforms():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(5, 3))
    t1, t2 = (0.4, 1.0, -2.0), (-2.5, 0.3, 0.7)

    def apply(t, v):
        c, s = np.cos(t[0]), np.sin(t[0])
        return np.stack([c * v[:, 0] + s * v[:, 2] + t[1], v[:, 1],
                         -s * v[:, 0] + c * v[:, 2] + t[2]], axis=1)

    np.testing.assert_allclose(apply(compose(t1, t2), p), apply(t1, apply(t2, p)), atol=1e-12)


def test_save_load_round_trip(graph: MotionGraph, tmp_path):
    path = graph.save(tmp_path / "lib.graph", force=False)
    g2 = MotionGraph.load(path)
    assert g2.segments == graph.segments
    assert g2.clip_names == graph.clip_names
    for k in ("src", "dst", "theta", "x0", "z0"):
        np.testing.assert_array_equal(getattr(g2.edges, k), getattr(graph.edges, k))
    np.testing.assert_array_equal(g2.rotations, graph.rotations)
    assert g2.skeleton.names == graph.skeleton.names
    np.testing.assert_array_equal(g2.stats["segment_energy"], graph.stats["segment_energy"])
    assert g2.stats["jerk_p95"] == graph.stats["jerk_p95"]
    t = next(s.index for s in graph.segments if s.transition)
    np.testing.assert_array_equal(g2.segment_motion(t).rotations,
                                  graph.segment_motion(t).rotations)
    assert g2.summary() == graph.summary()
    from dancegraph.errors import OutputExistsError
    with pytest.raises(OutputExistsError):
        graph.save(path, force=False)
    (tmp_path / "junk.graph").write_bytes(b"not a graph")
    with pytest.raises(InputError, match="junk.graph"):
        MotionGraph.load(tmp_path / "junk.graph")
    with pytest.raises(InputError):
        MotionGraph.load(tmp_path / "missing.graph")


def test_load_refuses_other_files_with_input_error(graph: MotionGraph, tmp_path):
    import io
    import json as json_mod

    good = graph.save(tmp_path / "good.graph")
    npy = io.BytesIO()
    np.save(npy, np.zeros(3))
    other = io.BytesIO()
    np.savez(other, x=np.zeros(3))
    z = dict(np.load(good))
    wrong_meta = io.BytesIO()
    np.savez(wrong_meta, **{**z, "meta": np.frombuffer(b"[1, 2]", np.uint8)})
    meta = json_mod.loads(bytes(z["meta"]).decode())
    missing = io.BytesIO()
    np.savez(missing, **{k: v for k, v in z.items() if k != "rotations"})
    cases = {
        "npy": (npy.getvalue(), "not an npz archive"),
        "truncated": (good.read_bytes()[:2000], "not a dancegraph motion graph"),
        "other_npz": (other.getvalue(), "no metadata"),
        "meta_list": (wrong_meta.getvalue(), "no metadata"),
        "missing_array": (missing.getvalue(), "damaged motion graph.*rotations"),
    }
    assert meta["format_version"] == FORMAT_VERSION
    for name, (blob, pattern) in cases.items():
        bad = tmp_path / f"{name}.graph"
        bad.write_bytes(blob)
        with pytest.raises(InputError, match=pattern) as info:
            MotionGraph.load(bad)
        assert str(info.value).startswith(f"{bad}:"), name


def test_cache_second_build_is_a_lookup(clips, monkeypatch):
    g1 = build_graph(clips[:2], threshold_percentile=10.0)
    def rebuilt(*args, **kwargs):
        raise RuntimeError("rebuilt")

    monkeypatch.setattr(stages, "build_stages", rebuilt)
    g2 = build_graph(clips[:2], threshold_percentile=10.0)     # no rebuild: from the cache
    assert g2.segments == g1.segments
    assert g2.stats["build_seconds"] == g1.stats["build_seconds"]
    # other parameters or other data: a new build
    with pytest.raises(RuntimeError, match="rebuilt"):
        build_graph(clips[:2], threshold_percentile=11.0)
    with pytest.raises(RuntimeError, match="rebuilt"):
        build_graph(clips[1:3], threshold_percentile=10.0)
    with pytest.raises(InputError, match="unknown build parameter 'max_outs' "
                       r"\(did you mean 'max_out'\?\)"):
        build_graph(clips[:2], max_outs=1)


def test_cache_key_sees_clip_rates(clips, monkeypatch):
    """Same files (same sha256) but other frame rates, as library.json can set: rebuilt."""
    from types import SimpleNamespace

    def library(fps: float) -> SimpleNamespace:
        return SimpleNamespace(clips=[c.with_arrays(fps=fps) for c in clips[:2]],
                               skeleton=clips[0].skeleton, folder="lib",
                               files=["a.amc", "b.amc"], sha256=["a" * 64, "b" * 64],
                               skeleton_files={"a.asf": "c" * 64})

    g60 = build_graph(library(60.0), threshold_percentile=10.0)
    assert g60.clip_fps.tolist() == [60.0, 60.0]

    def rebuilt(*args, **kwargs):
        raise RuntimeError("rebuilt")

    monkeypatch.setattr(stages, "build_stages", rebuilt)
    assert build_graph(library(60.0), threshold_percentile=10.0).segments == g60.segments
    with pytest.raises(RuntimeError, match="rebuilt"):
        build_graph(library(120.0), threshold_percentile=10.0)


def test_bad_input(clips):
    with pytest.raises(LibraryError, match="empty"):
        build_graph([], cache=False)
    other = dancer(("root", "spine", "head", "head_end", "larm", "lhand", "rarm", "rhand",
                    "lleg", "lfoot", "rleg", "rfoot"))
    odd = dance_clip(other, 5.0, 9, "odd_one")
    with pytest.raises(LibraryError, match="odd_one"):
        build_graph([clips[0], odd], cache=False)
    tiny = clips[1][:20].with_arrays(name="tiny_clip")
    with pytest.warns(UserWarning, match="tiny_clip"):
        g = build_graph([clips[0], tiny], cache=False, threshold_percentile=10.0)
    assert g.clip_names == ["clip0"]
    with pytest.raises(LibraryError, match="long enough"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        build_graph([tiny], cache=False)
    rp = clips[2].root_positions.copy()
    rp[100] = np.nan
    nan_clip = clips[2].with_arrays(root_positions=rp, name="nan_clip")
    with pytest.warns(UserWarning, match="nan_clip.*frame 100"):
        g = build_graph([clips[0], nan_clip], cache=False, threshold_percentile=10.0)
    assert "nan_clip" not in g.clip_names


def test_bad_fps_refused(clips):
    for fps in (0.0, -30.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="fps"):
            build_graph(clips[:1], fps=fps, cache=False)


def test_single_clip_builds(clips):
    g = build_graph(clips[:1], cache=False, threshold_percentile=10.0)
    assert g.summary()["cross_clip_transitions"] == 0 and g.summary()["transitions"] > 0


def test_no_cycle_is_refused(clips):
    with pytest.raises(LibraryError, match="no cycle"):
        build_graph(clips[:1], cache=False, threshold=0.0)


def test_real_library_graph(tmp_path):
    cmu = require_path(CMU)
    from dancegraph.motion.library import load_library

    lib = load_library(cmu)
    g = build_graph(lib)
    s = g.summary()
    assert s["clips"] == len(lib) >= 35   # 35 files; 05_17, 60_08, 60_15 cut around glitches
    assert s["cross_clip_transitions"] > 50 and s["big"] > 50 and s["tiny"] > s["transitions"]
    assert 0.5 < g.stats["scc_fraction"] <= 1.0
    # 450 m/s³ on the 35 shared clips at 30 fps: a regression doubling it or halving it fails
    assert 300 < g.stats["jerk_p95"] < 700
    assert g.library["sha256"] == list(lib.sha256)
    # the blocked all-pairs distance equals the oracle on real node windows
    end_w, start_w, regular = graph_windows(g)
    d = pairwise_distances(end_w, start_w)
    k = g.blend_frames
    w = np.broadcast_to((~g.skeleton.end_sites).astype(float), (k, g.skeleton.n_joints))
    rng = np.random.default_rng(0)
    fk = {}
    for i, j in rng.integers(0, len(regular), size=(6, 2)):
        a, b = g.segments[regular[i]], g.segments[regular[j]]
        for c in (a.clip, b.clip):
            if c not in fk:
                fk[c] = forward_kinematics(g.clip_motion(c))
        pa, pb = fk[a.clip], fk[b.clip]
        od, *_ = oracle_distance(node_windows(pa, np.array([a.stop]), k, "after")[0],
                                 node_windows(pb, np.array([b.start]), k, "before")[0], w)
        assert abs(d[i, j] - od) <= 1e-6 * od + 1e-9
    # a 10 s walk of the real graph: continuous root (no jump over 10 cm between frames)
    m = assemble(g, random_walk(g, 300, np.random.default_rng(1)))
    assert np.linalg.norm(np.diff(m.root_positions, axis=0), axis=1).max() < 0.1


def test_refinement_moves_transitions_off_nodes(clips):
    g0 = build_graph(clips, cache=False, threshold_percentile=10.0)
    g = build_graph(clips, cache=False, threshold_percentile=10.0, refine=3)
    k = g.blend_frames
    trans = [s for s in g.segments if s.transition]
    bl = g.blend
    assert np.any(bl.pre > 0) and np.any(bl.post > 0)
    assert bl.pre.max() <= 3 and bl.post.max() <= 3
    # refined distances never exceed the node distance of the same pair
    node_d = {(g0.segments[t.source].clip, g0.segments[t.source].stop,
               g0.segments[t.target].start): g0.blend.distance[g0.blend.row(t.index)]
              for t in g0.segments if t.transition}
    for t in trans:
        r = bl.row(t.index)
        a, b = g.segments[t.source], g.segments[t.target]
        pre, post = int(bl.pre[r]), int(bl.post[r])
        assert t.n_frames == k + pre + post and t.stop - t.start == k + pre
        m = g.segment_motion(t.index)
        assert m.n_frames == t.n_frames
        clip_a = g.clip_motion(a.clip)
        np.testing.assert_allclose(m.root_positions[:pre], clip_a.root_positions[a.stop:
                                                                                 a.stop + pre])
        theta, x0, z0 = g.edge_transform(g.edge(t.index, b.index))
        clip_b = transform_floor(g.clip_motion(b.clip), theta, x0, z0)
        np.testing.assert_allclose(m.root_positions[-1], clip_b.root_positions[b.start - 1],
                                   atol=1e-9)
        key = (a.clip, a.stop, b.start)
        if key in node_d:
            assert bl.distance[r] <= node_d[key] + 1e-12
    m = assemble(g, random_walk(g, 600, np.random.default_rng(2)))
    assert np.linalg.norm(np.diff(m.root_positions[:, [0, 2]], axis=0), axis=1).max() < 0.05
    with pytest.raises(InputError):
        build_graph(clips, cache=False, refine=-1)


def test_jumpy_blends_are_rejected():
    k = 4
    # one joint moving 1 cm per frame along x in both source windows
    pos = np.zeros((40, 1, 3))
    pos[:, 0, 0] = 0.01 * np.arange(40)
    a0, b0 = np.array([10, 10]), np.array([20, 20])
    zero = np.zeros(2)
    # blends continuing A's motion: frames 10..13 (B aligned so that its next frame,
    # frame 24, lands where A's frame 14 is)
    bpos = np.repeat(pos[None, 10:14], 2, axis=0).copy()
    bpos[1, 2, 0, 1] += 0.5                      # a limb swinging 50 cm in one frame
    ok = _smooth_blends(pos, bpos, a0, b0, zero, zero - 0.10, zero, k)
    assert ok.tolist() == [True, False]


# -- the one CSR adjacency ---------------------------------------------------------------

def test_csr_adjacency_is_the_edges(graph: MotionGraph):
    adj = graph.adjacency
    n = len(graph.segments)
    assert isinstance(adj, csr_array) and adj.shape == (n, n) and adj.nnz == len(graph.edges)
    src, dst = graph.edges.src, graph.edges.dst
    for i in range(n):
        out = graph.successors(i)
        assert out.tolist() == np.flatnonzero(src == i).tolist()      # in edge order
        assert graph.predecessors(i).tolist() == np.flatnonzero(dst == i).tolist()
        for e in out:
            assert graph.edge(i, int(dst[e])) == e
    with pytest.raises(KeyError):
        graph.edge(0, 0)
    # the csgraph form: one strongly connected component; reverse is the transpose
    assert connected_components(graph.csgraph(), connection="strong")[0] == 1
    assert graph.build_params == BuildParams(threshold_percentile=10.0)
    dense = graph.csgraph().toarray()
    np.testing.assert_array_equal(graph.csgraph(reverse=True).toarray(), dense.T)
    w = np.arange(len(graph.edges), dtype=float) + 1
    weighted = graph.csgraph(w).toarray()
    assert all(weighted[s, d] == w[e] for e, (s, d) in enumerate(zip(src, dst, strict=True)))


def test_adjacency_of_constructed_edges():
    # duplicate edge 0 -> 1 (ids 0 and 3): successors keep both in edge order, edge() the first
    adj = adjacency(np.array([0, 1, 2, 0]), np.array([1, 2, 0, 1]), 3)
    assert adj.indptr.tolist() == [0, 2, 3, 4] and adj.data.tolist() == [0, 3, 1, 2]
    g = csgraph(adj)
    assert g.toarray().tolist() == [[0, 2, 0], [0, 0, 1], [1, 0, 0]]


def test_blends_dataclass(graph: MotionGraph):
    bl = graph.blend
    assert isinstance(bl, Blends) and len(bl) == sum(s.transition for s in graph.segments)
    assert set(bl.as_dict()) == set(Blends.names())
    with pytest.raises(dataclasses.FrozenInstanceError):
        bl.seg = bl.seg                                       # type: ignore[misc]
    for i, s in enumerate(bl.seg):
        assert bl.row(int(s)) == i and graph.segments[int(s)].transition
    empty = Blends.from_mapping({"seg": np.zeros(0, np.int64)})
    assert len(empty) == 0 and empty.pre.dtype == np.int64


# -- blocks of clips ---------------------------------------------------------------------

def test_clip_blocks_cover_whole_clips():
    clip = np.repeat(np.arange(6), [5, 1, 7, 2, 2, 12])
    for block in (1, 3, 4, 7, 8, 100):
        blocks = clip_blocks(clip, block)
        assert blocks[0].start == 0 and blocks[-1].stop == len(clip)
        assert all(a.stop == b.start for a, b in zip(blocks[:-1], blocks[1:], strict=True))
        assert all(0 < b.stop - b.start <= block for b in blocks)
        for b in blocks[1:]:   # a boundary inside a clip only splits a clip too long for one
            if clip[b.start - 1] == clip[b.start]:
                assert (clip == clip[b.start]).sum() > block
    assert clip_blocks(clip, 100) == [slice(0, len(clip))]


@pytest.mark.parametrize("exact", [True, False])
def test_candidates_do_not_depend_on_the_blocks(clips, exact):
    p = BuildParams(threshold_percentile=10.0, exact=exact)
    _, cl, _ = library_inputs(clips)
    lib = stages.segment_library(cl[0].skeleton, cl, p)
    windows = stages.node_windows_of(lib, p, stages.joint_weights(None, cl[0].skeleton))
    search = None if exact else stages.neighbour_search(lib, windows, cl[0].skeleton, p)
    ref = candidate_transitions(*windows, lib.nodes, p, search=search)

    def backwards(fn, blocks):               # another order, as a distributed map may run
        return list(reversed([fn(b) for b in reversed(blocks)]))

    for q, mapper in ((p.replace(block=1), None), (p.replace(block=13), backwards),
                      (p.replace(block=10_000), None)):
        c = candidate_transitions(*windows, lib.nodes, q, search=search, map_blocks=mapper)
        assert c.blocks == len(clip_blocks(lib.nodes.clip, q.block))
        np.testing.assert_array_equal(c.src, ref.src)
        np.testing.assert_array_equal(c.dst, ref.dst)
        assert c.threshold == pytest.approx(ref.threshold, rel=1e-12)


# -- one graph cache ---------------------------------------------------------------------

def test_one_cache_for_build_graph_and_load_graph(tmp_path, monkeypatch):
    from dancegraph.motion.bvh import save_bvh
    from dancegraph.motion.library import load_library

    folder = tmp_path / "lib"
    folder.mkdir()
    for s in range(3):
        save_bvh(dance_clip(dancer(), 8.0, s, f"c{s}", fps=30.0), folder / f"c{s}.bvh")
    g1 = load_graph(folder, params={"threshold_percentile": 10.0})
    graphs = sorted(cache_dir("graphs").glob("*.graph"))
    assert len(graphs) == 1
    # build_graph of the loaded library finds the same entry (no second copy, no build)
    monkeypatch.setattr(stages, "build_stages", lambda *a, **k: pytest.fail("rebuilt"))
    g2 = build_graph(load_library(folder), threshold_percentile=10.0)
    assert g2.segments == g1.segments and sorted(cache_dir("graphs").glob("*.graph")) == graphs
    # unchanged files: found without parsing the clips
    monkeypatch.setattr(store, "load_library", lambda *a, **k: pytest.fail("parsed"))
    assert load_graph(folder, params={"threshold_percentile": 10.0}).segments == g1.segments
    # other parameters: another key
    ident = g1.library
    assert graph_key(ident, BuildParams(threshold_percentile=10.0)) != graph_key(
        ident, BuildParams(threshold_percentile=10.0, max_out=3))
    assert graph_key(ident, BuildParams()) != graph_key({**ident, "sha256": ["0" * 64] * 3},
                                                        BuildParams())


def test_a_graph_names_the_folder_it_was_asked_for_not_a_relative_or_first_one(
        tmp_path, monkeypatch):
    # a graph built from "lib" (relative) kept "lib": run elsewhere, the report said
    # 'the library folder lib' and its library.json (the styles) was looked up in the
    # cwd; a copy of the library found the cached graph naming the first folder
    from dancegraph.motion.bvh import save_bvh
    from dancegraph.motion.style import clip_styles

    folder = tmp_path / "lib"
    folder.mkdir()
    for s in range(3):
        save_bvh(dance_clip(dancer(), 8.0, s, f"c{s}", fps=30.0), folder / f"c{s}.bvh")
    (folder / "library.json").write_text('{"clips": [{"file": "c0.bvh", "style": "party"}]}')
    monkeypatch.chdir(tmp_path)
    g1 = load_graph("lib", params={"threshold_percentile": 10.0})
    monkeypatch.chdir(tmp_path.parent)
    assert g1.library["folder"] == str(folder.resolve())
    assert clip_styles(g1.clip_names, g1.library)["c0"] == ("party",)
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in folder.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    g2 = load_graph(copy, params={"threshold_percentile": 10.0})     # the cached graph
    assert g2.segments == g1.segments and g2.library["folder"] == str(copy.resolve())
    # a copy with its own library.json: another folder note, the same graph key; its
    # styles were looked up in the first folder
    other = tmp_path / "other"
    other.mkdir()
    for f in folder.glob("*.bvh"):
        (other / f.name).write_bytes(f.read_bytes())
    (other / "library.json").write_text('{"clips": [{"file": "c0.bvh", "style": "calm"}]}')
    g3 = load_graph(other, params={"threshold_percentile": 10.0})
    assert g3.segments == g1.segments and g3.library["folder"] == str(other.resolve())
    assert clip_styles(g3.clip_names, g3.library)["c0"] == ("calm",)
