"""Beat sets, rank-biased beam search and choreograph: hand-made graphs and the real library."""

from __future__ import annotations

import functools
import gc
import weakref

import numpy as np
import pytest
from conftest import CMU, MUSIC, require_path
from test_footlock import bent_pose, legs_skeleton

from dancegraph.audio.beats import read_beats_file
from dancegraph.errors import InputError, SearchError
from dancegraph.graph.build import Edges, MotionGraph, Segment, build_graph
from dancegraph.motion import quat
from dancegraph.motion.library import load_library
from dancegraph.synth import tables
from dancegraph.synth.beam import Uniforms, rank_biased
from dancegraph.synth.search import (
    BeatSet,
    SearchedPath,
    SearchParams,
    choreograph,
    plan_beat_sets,
    search_path,
    set_intensity,
)

SCHEMA_SEGMENT = {"set", "beat_start", "beat_end", "t_start", "t_end", "clip", "frame_start",
                  "frame_end", "kind", "transition", "sigma"}
SCHEMA_METRICS = {"rescale", "mean_abs_sigma_minus_1", "share_sigma_within_10pct",
                  "beat_sets_filled", "bas_fact", "bas_bailando", "foot_skate_before",
                  "foot_skate", "max_join_jerk_ratio", "distinct_segments"}


@functools.cache
def shared_graph() -> MotionGraph:
    """The shared CMU library's graph at 30 fps, built once per test session."""
    return build_graph(load_library(require_path(CMU)), fps=30.0, cache=False)


@pytest.fixture(scope="module")
def graph() -> MotionGraph:
    return shared_graph()


class FakeBeats:
    def __init__(self, times, downbeats=(), strength=None):
        self.times = np.asarray(times, float)
        self.bpm = float(60 / np.median(np.diff(self.times)))
        self.tempo_curve = np.full(len(self.times), self.bpm)
        self.downbeats = np.asarray(downbeats, float)
        self.strength = np.ones(len(self.times)) if strength is None else np.asarray(strength)


def handmade_graph(lengths: list[int], kinds: list[str], extra_edges=()) -> MotionGraph:
    """One clip cut into segments of ``lengths`` frames (30 fps), joined in a cycle."""
    sk = legs_skeleton()
    f = int(sum(lengths))
    rot = bent_pose(f)
    wiggle = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.3 * np.sin(np.arange(f) / 5))
    rot[:, 0] = wiggle
    root = np.zeros((f, 3))
    root[:, 1] = 0.85
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    segs = [Segment(index=i, clip=0, start=int(a), stop=int(a + n), src_start=int(a),
                    src_stop=int(a + n), kind=k, transition=False, label="clip", n_frames=int(n))
            for i, (a, n, k) in enumerate(zip(starts, lengths, kinds, strict=True))]
    n = len(segs)
    pairs = [(i, (i + 1) % n) for i in range(n)] + list(extra_edges)
    src = np.array([p[0] for p in pairs])
    dst = np.array([p[1] for p in pairs])
    z = np.zeros(len(pairs))
    edges = Edges(src, dst, z, z.copy(), z.copy())
    blend = {"seg": np.zeros(0, np.int64)}
    return MotionGraph(30.0, sk, ["clip"], np.array([30.0]), np.array([0, f]), root, rot, segs,
                       edges, blend, {"jerk_p95": 100.0}, {"k": 10})


def test_plan_beat_sets_fit_slow_and_fast_music():
    slow = np.arange(21) * 1.0                        # 60 bpm
    fast = np.arange(41) * (60 / 180)                 # 180 bpm
    for times in (slow, fast):
        sets = plan_beat_sets(times, set_seconds=1.1)
        assert sets[0][0] == 0 and sets[-1][1] == len(times) - 1
        assert all(b == c for (_, b), (c, _) in zip(sets[:-1], sets[1:], strict=True))
        lengths = np.array([times[b] - times[a] for a, b in sets])
        assert np.all(np.abs(np.log(lengths / 1.1)) < 0.35)
    assert {b - a for a, b in plan_beat_sets(slow, set_seconds=1.1)} == {1}
    assert {b - a for a, b in plan_beat_sets(fast, set_seconds=1.1)} == {4}


def test_sets_of_four_start_on_downbeats():
    times = np.arange(34) * 0.3
    downbeats = times[1::4]                            # a pickup beat before bar 1
    sets = plan_beat_sets(times, set_seconds=1.2, downbeats=downbeats)
    fours = [a for a, b in sets if b - a == 4]
    assert fours and all(times[a] in downbeats for a in fours)


def test_plan_needs_two_beats():
    with pytest.raises(InputError):
        plan_beat_sets(np.array([1.0]), set_seconds=1.0)
    with pytest.raises(InputError, match=r"cannot group 7 beat interval\(s\) into sets of 4 "):
        plan_beat_sets(np.arange(8) * 0.5, set_seconds=1.0, sizes=(4,))


def test_set_intensity_ranks_loudness():
    times = np.arange(9) * 0.5
    sets = [(0, 2), (2, 4), (4, 6), (6, 8)]
    z = set_intensity(sets, times, strength=np.array([0.1, 0.1, 0.9, 0.9, 0.5, 0.5, 0.2, 0.2,
                                                      1.0]))
    assert z.tolist() == [0.0, 1.0, 2 / 3, 1 / 3]
    assert set_intensity(sets, times).tolist() == [0.5] * 4


def test_rank_biased_draws_fall_with_rank():
    u = Uniforms(np.random.default_rng(0))
    counts = np.zeros(6)
    for _ in range(4000):
        counts[rank_biased(list(range(6)), 1, 0.5, u)[0]] += 1
    p = counts / counts.sum()
    expected = 0.5 ** np.arange(6) / np.sum(0.5 ** np.arange(6))
    np.testing.assert_allclose(p, expected, atol=0.03)
    picked = rank_biased(list(range(6)), 3, 0.5, u)
    assert len(set(picked)) == 3                        # without replacement


def _check_chains(graph, sets, chains, smin, smax):
    fps = graph.fps
    prev = None
    for s, chain in zip(sets, chains, strict=True):
        frames = sum(graph.segments[d].n_frames for d, _ in chain)
        sigma = s.length * fps / frames
        assert smin - 1e-9 <= sigma <= smax + 1e-9
        assert sum(graph.segments[d].kind == "big" for d, _ in chain) <= 1
        for d, e in chain:
            if prev is not None:
                assert int(graph.edges.src[e]) == prev and int(graph.edges.dst[e]) == d
            prev = d


def test_search_on_handmade_graph_fills_every_set():
    lengths = [12, 18, 24, 15, 21, 30, 9, 27]
    kinds = ["big", "tiny", "big", "tiny", "tiny", "big", "tiny", "tiny"]
    g = handmade_graph(lengths, kinds, extra_edges=[(0, 3), (2, 6), (5, 1), (7, 4)])
    times = np.cumsum(np.r_[0.3, np.full(24, 0.55)])
    sets = [BeatSet(a, b, times[a], times[b], 0.5) for a, b in
            plan_beat_sets(times, set_seconds=1.1)]
    found = search_path(g, sets, rng=np.random.default_rng(1), lead_in=0.3)
    assert isinstance(found, list) and len(found) == 1
    assert isinstance(found[0], SearchedPath)
    p = SearchParams()
    _check_chains(g, sets, found[0].chains, p.sigma_min, p.sigma_max)
    again = search_path(g, sets, rng=np.random.default_rng(1), lead_in=0.3)
    assert again == found
    several = search_path(g, sets, rng=np.random.default_rng(1), lead_in=0.3, n_paths=4)
    assert 1 <= len(several) <= 4
    assert [f.cost for f in several] == sorted(f.cost for f in several)


def test_search_names_the_sets_it_cannot_fill():
    g = handmade_graph([30] * 6, ["tiny"] * 6)           # every segment lasts 1 s
    sets = [BeatSet(0, 2, 0.0, 1.0, 0.5), BeatSet(2, 4, 1.0, 2.45, 0.5)]
    with pytest.raises(SearchError, match=r"beat set 1 \(beats 2-4, 1.45 s\) cannot be filled"):
        search_path(g, sets, rng=np.random.default_rng(0))
    short = [BeatSet(0, 1, 0.0, 0.5, 0.5)]
    with pytest.raises(SearchError, match=r"too short for the library"):
        search_path(g, short, rng=np.random.default_rng(0))


def test_choreograph_on_handmade_graph_lasts_as_long_as_the_music():
    g = handmade_graph([12, 18, 24, 15, 21, 30, 9, 27],
                       ["big", "tiny", "big", "tiny", "tiny", "big", "tiny", "tiny"],
                       extra_edges=[(0, 3), (2, 6), (5, 1), (7, 4)])
    beats = FakeBeats(0.5 + 0.6 * np.arange(15))
    d = choreograph(beats, g, rng=np.random.default_rng(0), duration=10.0, baseline=False)
    assert d.motion.n_frames == 300 and d.motion.fps == 30.0
    seg = [s for s in d.report["segments"] if s["set"] >= 0]
    starts = {round(s["t_start"], 6) for s in seg}
    for a, _b in {(s["beat_start"], s["beat_end"]) for s in seg}:
        assert round(beats.times[a], 6) in starts
    assert d.report["metrics"]["beat_sets_filled"] == 1.0


def test_choreograph_rejects_too_few_beats(graph):
    with pytest.raises(InputError, match="shorter than two beats"):
        choreograph(FakeBeats([0.5, 1.0]), graph, rng=np.random.default_rng(0), duration=0.8)


def test_real_library_dance_matches_its_beats(graph):
    beats_file = require_path(MUSIC / "midi" / "openmsx_chemistry_lab_0s-30s.beats")
    times = read_beats_file(beats_file)
    down = read_beats_file(beats_file.with_suffix(".downbeats"))
    beats = FakeBeats(times[times < 20], down[down < 20])
    d = choreograph(beats, graph, rng=np.random.default_rng(3), duration=20.0)
    r = d.report
    assert set(r) == {"schema", "music", "bpm", "beats", "downbeats", "segments", "metrics",
                      "structure", "notes"}
    assert r["schema"] == 3
    assert all(set(s) == SCHEMA_SEGMENT for s in r["segments"])
    m = r["metrics"]
    assert set(m) == SCHEMA_METRICS | {"baseline_random_walk"}
    assert set(m["baseline_random_walk"]) == SCHEMA_METRICS
    assert m["beat_sets_filled"] == 1.0
    assert m["mean_abs_sigma_minus_1"] <= 0.10
    assert all(0.8 - 1e-6 <= s["sigma"] <= 1.25 + 1e-6 for s in r["segments"] if s["set"] >= 0)
    assert m["foot_skate"] <= 0.5 * m["foot_skate_before"]
    assert m["bas_fact"] > m["baseline_random_walk"]["bas_fact"]
    assert d.motion.n_frames == 600
    # Every set starts and ends on its beats; sets of four start on downbeats.
    by_set: dict[int, list[dict]] = {}
    for s in r["segments"]:
        by_set.setdefault(s["set"], []).append(s)
    for k, segs in by_set.items():
        if k < 0:
            continue
        a, b = segs[0]["beat_start"], segs[0]["beat_end"]
        assert segs[0]["t_start"] == pytest.approx(beats.times[a], abs=1e-6)
        assert segs[-1]["t_end"] == pytest.approx(beats.times[b], abs=1e-6)
        if b - a == 4:
            assert np.min(np.abs(beats.downbeats - beats.times[a])) < 1e-6
        assert sum(s["kind"] == "big" for s in segs) <= 1
    # The root path is continuous: no jump between frames beyond a fast dancer's step.
    step = np.linalg.norm(np.diff(d.motion.root_positions, axis=0), axis=1)
    assert step.max() < 0.15


def test_same_seed_same_dance_other_seed_other_dance(graph):
    beats = FakeBeats(0.4 + 0.5 * np.arange(20))
    a = choreograph(beats, graph, rng=np.random.default_rng(7), duration=10.5, baseline=False)
    b = choreograph(beats, graph, rng=np.random.default_rng(7), duration=10.5, baseline=False)
    c = choreograph(beats, graph, rng=np.random.default_rng(8), duration=10.5, baseline=False)
    assert a.path == b.path and a.report == b.report
    np.testing.assert_array_equal(a.motion.rotations, b.motion.rotations)
    assert a.path != c.path


def test_intensity_puts_big_actions_on_loud_sets(graph):
    times = 0.5 + 0.5 * np.arange(65)
    strength = np.where((np.arange(65) // 8) % 2 == 0, 0.05, 1.0)   # quiet and loud bars
    beats = FakeBeats(times, strength=strength)
    d = choreograph(beats, graph, rng=np.random.default_rng(0), duration=33.0, baseline=False)
    has_big: dict[int, list[bool]] = {}
    for s in d.report["segments"]:
        if s["set"] >= 0:
            loud = bool(strength[s["beat_start"]] > 0.5)
            entry = has_big.setdefault(s["set"], [loud, False])
            entry[1] |= s["kind"] == "big"
    loud = [b for is_loud, b in has_big.values() if is_loud]
    quiet = [b for is_loud, b in has_big.values() if not is_loud]
    assert np.mean(loud) > np.mean(quiet) + 0.25


def test_rank_bias_one_is_a_uniform_draw():
    u = Uniforms(np.random.default_rng(2))
    counts = np.zeros(5)
    for _ in range(5000):
        counts[rank_biased(list(range(5)), 1, 1.0, u)[0]] += 1
    np.testing.assert_allclose(counts / counts.sum(), 0.2, atol=0.025)
    assert sorted(rank_biased(list(range(5)), 5, 1.0, u)) == list(range(5))
    assert len(set(rank_biased(list(range(9)), 4, 1.0, u))) == 4


def _small_case():
    g = handmade_graph([12, 18, 24, 15, 21, 30, 9, 27],
                       ["big", "tiny", "big", "tiny", "tiny", "big", "tiny", "tiny"],
                       extra_edges=[(0, 3), (2, 6), (5, 1), (7, 4)])
    return g, FakeBeats(0.5 + 0.6 * np.arange(15))


def test_unknown_and_invalid_parameters_are_refused_everywhere():
    g, beats = _small_case()
    sets = [BeatSet(0, 2, 0.5, 1.7, 0.5)]
    with pytest.raises(InputError, match=r"unknown search parameter 'w_beats' "
                                         r"\(did you mean 'w_beat'\?\)"):
        choreograph(beats, g, rng=np.random.default_rng(0), w_beats=2)
    with pytest.raises(InputError, match="did you mean 'beam'"):
        search_path(g, sets, rng=np.random.default_rng(0), **{"beams": 3})
    with pytest.raises(InputError, match="beam=0: must be >= 1"):
        search_path(g, sets, rng=np.random.default_rng(0), beam=0)
    with pytest.raises(InputError, match=r"set_sizes=\(0, 1\)"):
        choreograph(beats, g, rng=np.random.default_rng(0), set_sizes=(0, 1))


def test_params_object_and_keywords_give_the_same_dance():
    g, beats = _small_case()
    kw = {"beam": 8, "w_beat": 0.5}
    a = choreograph(beats, g, rng=np.random.default_rng(5), duration=10.0, baseline=False, **kw)
    b = choreograph(beats, g, rng=np.random.default_rng(5), duration=10.0, baseline=False,
                    params=SearchParams(**kw))
    c = choreograph(beats, g, rng=np.random.default_rng(5), duration=10.0, baseline=False,
                    params=SearchParams(beam=8), w_beat=0.5)
    assert a.path == b.path == c.path and a.report == b.report == c.report
    d = choreograph(beats, g, rng=np.random.default_rng(5), duration=10.0, baseline=False,
                    rank_bias=1.0)
    assert d.report["metrics"]["beat_sets_filled"] == 1.0


def test_graph_tables_are_cached_per_graph_object_and_released_with_it():
    g, _ = _small_case()
    t = tables.graph_tables(g)
    assert tables.graph_tables(g) is t and t.n == len(g.segments)
    other, _ = _small_case()
    assert tables.graph_tables(other) is not t
    ref = weakref.ref(g)
    del g, t
    gc.collect()
    assert ref() is None
    assert other in tables._TABLES                      # the cache holds no strong key
