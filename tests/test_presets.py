"""The paper preset and the default, the planner's hard feasibility, the played time map."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import MUSIC, require_path
from scipy.interpolate import PchipInterpolator
from test_search import FakeBeats, shared_graph

from dancegraph.audio.io import load_audio, save_audio
from dancegraph.cli import main
from dancegraph.errors import InputError, SearchError
from dancegraph.examples import example_beats, example_graph
from dancegraph.pipeline import run_dance
from dancegraph.synth.beam import eq5_distortion
from dancegraph.synth.params import SearchParams
from dancegraph.synth.plan import BeatSet, plan_beat_sets
from dancegraph.synth.search import choreograph, search_path
from dancegraph.synth.tables import graph_tables
from dancegraph.synth.warp import assemble_source, realise

SONG = MUSIC / "annotated" / "gtzan_pop.00001.wav"
SONG_BEATS = MUSIC / "annotated" / "gtzan_pop.00001.beats"


def covers_once(sets: list[tuple[int, int]], n_beats: int) -> bool:
    """Every interval between the first and the last beat in exactly one set."""
    hits = np.zeros(n_beats - 1, int)
    for a, b in sets:
        hits[a:b] += 1
    return bool(np.all(hits == 1))


# ------------------------------------------------------------------ the planner

@pytest.mark.parametrize("n_intervals", [98, 99, 100, 101, 102])
def test_fast_songs_plan_feasibly_at_any_parity(n_intervals):
    times = 0.2 * np.arange(n_intervals + 1)               # 300 bpm
    sets = plan_beat_sets(times, set_seconds=0.8, min_seconds=0.213)
    sizes = [b - a for a, b in sets]
    assert covers_once(sets, len(times))
    assert min(sizes) >= 2                                 # no 0.2 s set: none can be filled
    assert sizes.count(3) == n_intervals % 2               # a 3-beat set only where needed


def test_a_three_beat_set_only_where_needed():
    times = 0.5 * np.arange(41)
    assert 3 not in [b - a for a, b in plan_beat_sets(times, set_seconds=1.5)]
    odd = 0.5 * np.arange(42)
    assert 3 not in [b - a for a, b in plan_beat_sets(odd, set_seconds=1.0)]  # a 1-set will do


def test_an_infeasible_plan_names_the_set_and_the_shortest_fill():
    times = 0.05 * np.arange(30)
    with pytest.raises(SearchError, match=r"beat set at beats 0-4 .*lasts 0\.200 s.*"
                       r"shortest fill is 0\.300 s"):
        plan_beat_sets(times, set_seconds=1.0, min_seconds=0.3)


def test_a_library_of_long_segments_names_the_set_it_cannot_fill():
    # The example library's segments last 8-27 frames at 30 fps: at sigma_min 0.8 the
    # shortest fill is 0.213 s, longer than four beats at 1200 bpm.
    graph = example_graph()
    tab = graph_tables(graph)
    shortest = 0.8 * tab.min_frames / tab.fps
    beats = FakeBeats(1.0 + 0.05 * np.arange(40))
    with pytest.raises(SearchError) as err:
        choreograph(beats, graph, rng=np.random.default_rng(0), baseline=False)
    msg = str(err.value)
    assert "beat set at beats 0-4" in msg and "lasts 0.200 s" in msg
    assert f"shortest fill is {shortest:.3f} s" in msg


# ------------------------------------------------------------------ equation 5

def test_eq5_is_zero_inside_the_window_and_squared_seconds_outside():
    assert eq5_distortion(1.0, 1.9, 0.5, 2.0) == 0.0
    assert eq5_distortion(0.5, 1.5, 0.5, 2.0) == pytest.approx(0.25)      # 2·0.5 − 1.5
    assert eq5_distortion(4.0, 1.0, 0.5, 2.0) == pytest.approx(1.0)       # 0.5·4 − 1


def test_the_paper_search_stops_at_the_first_chain_under_the_threshold():
    graph = example_graph()
    tab = graph_tables(graph)
    times = 0.5 + 0.6 * np.arange(13)
    sets = [BeatSet(a, b, times[a], times[b]) for a, b in
            plan_beat_sets(times, set_seconds=1.0, sizes=(1,))]
    p = SearchParams.paper()
    found = search_path(graph, sets, rng=np.random.default_rng(1), beat_times=times,
                        params=p)[0]
    assert found.lead is None and found.settle is None
    for s, chain in zip(sets, found.chains, strict=True):
        nat = [tab.frames[d] / tab.fps for d, _ in chain]
        lo, hi = p.sigma_min, p.sigma_max
        tol = (p.tolerance * s.length) ** 2
        assert eq5_distortion(sum(nat), s.length, lo, hi) <= tol + 1e-12
        # the loop: every shorter prefix was still over the threshold, too short
        for k in range(1, len(chain)):
            assert hi * sum(nat[:k]) < (1 - p.tolerance) * s.length
        assert sum(tab.big[d] for d, _ in chain) <= 1


def test_paper_and_default_presets_stay_apart():
    beats, graph = example_beats(), example_graph()
    paper = choreograph(beats, graph, rng=np.random.default_rng(0), params=SearchParams.paper(),
                        lock_feet=False, baseline=False)
    default = choreograph(beats, graph, rng=np.random.default_rng(0), baseline=False)
    rp, rd = paper.report, default.report
    assert all(s["beat_end"] - s["beat_start"] == 1 for s in rp["segments"])
    assert all(s["set"] >= 0 for s in rp["segments"])                 # no calm start, no settle
    assert rp["segments"][0]["t_start"] == pytest.approx(rp["beats"][0])
    first = int(round(rp["beats"][0] * 30))
    assert np.allclose(paper.motion.rotations[:first], paper.motion.rotations[0])  # held pose
    sig = [s["sigma"] for s in rp["segments"]]
    p = SearchParams.paper()
    assert min(sig) >= p.sigma_min / (1 + p.tolerance) - 1e-6
    assert max(sig) <= p.sigma_max / (1 - p.tolerance) + 1e-6
    assert rp["metrics"]["beat_sets_filled"] <= 1.0
    assert any(s["set"] < 0 for s in rd["segments"])                  # the calm start
    assert all(0.8 - 1e-6 <= s["sigma"] <= 1.25 + 1e-6 for s in rd["segments"] if s["set"] >= 0)


# ------------------------------------------------------------------ the played map

def test_report_times_are_those_of_the_smooth_map_the_motion_plays():
    graph, times = example_graph(), 0.5 + np.array([0, 0.52, 1.0, 1.55, 2.0, 2.49, 3.0, 3.5, 4.0])
    sets = [BeatSet(a, b, times[a], times[b]) for a, b in
            plan_beat_sets(times, set_seconds=1.0, sizes=(2, 4))]
    found = search_path(graph, sets, rng=np.random.default_rng(2), beat_times=times)[0]
    p = SearchParams()
    real = realise(graph, found, sets, times, 0.0, 150, 30.0, p)
    assert real.smooth
    _src, offsets = assemble_source(graph, real.path)
    pp = PchipInterpolator(real.anchor_times, real.anchor_frames)
    # the map the motion is sampled with sends each reported boundary time to its frame
    assert np.allclose(pp(np.asarray(real.bounds)), offsets, atol=1e-6)
    for s in sets:              # set ends lie on their beats in the played map
        assert min(abs(b - s.t0) for b in real.bounds) < 1e-9
    # every boundary is a knot, so each segment keeps its window's σ ...
    assert np.all(np.isin(offsets, real.anchor_frames))
    rows = [r for r in real.segments if r.set >= 0]
    sig = [(r.t_end - r.t_start) * 30.0 / graph.segments[r.segment].n_frames for r in rows]
    assert min(sig) >= p.sigma_min - 1e-9 and max(sig) <= p.sigma_max + 1e-9
    # ... and the map between the knots is the smooth one, not straight lines
    t = np.linspace(real.anchor_times[0], real.anchor_times[-1], 400)
    assert np.max(np.abs(pp(t) - np.interp(t, real.anchor_times, real.anchor_frames))) > 1e-3


def test_snap_is_a_real_choice():
    beats, graph = example_beats(), example_graph()
    on = choreograph(beats, graph, rng=np.random.default_rng(3), baseline=False,
                     anchor_beats=False, snap=True)
    off = choreograph(beats, graph, rng=np.random.default_rng(3), baseline=False,
                      anchor_beats=False, snap=False)
    b = np.asarray(on.report["beats"])

    def inner_on_beats(rep):        # segments of a set that start on a beat
        return sum(1 for s in rep["segments"]
                   if s["set"] >= 0 and np.min(np.abs(b - s["t_start"])) < 1e-6)

    assert inner_on_beats(on.report) > inner_on_beats(off.report)


# ------------------------------------------------------------------ the pipeline and the CLI

@pytest.fixture(scope="module")
def song20(tmp_path_factory):
    require_path(SONG)
    y, sr = load_audio(SONG)
    d = tmp_path_factory.mktemp("song")
    path = save_audio(d / "song20.wav", y[:20 * sr], sr)
    b = np.loadtxt(SONG_BEATS)
    b = b[b < 20]
    double = np.sort(np.concatenate([b, 0.5 * (b[:-1] + b[1:])]))
    beats = d / "double.beats"
    beats.write_text("".join(f"{t:.4f}\n" for t in double))
    return path, beats


@pytest.fixture(scope="module")
def graph():
    return shared_graph()


@pytest.mark.parametrize("source", ["bpm300", "bpm290", "double"])
def test_fast_beats_dance_on_a_20s_song(source, song20, graph, tmp_path):
    path, double = song20
    kw = {"bpm": 300.0} if source == "bpm300" else {"bpm": 290.0} if source == "bpm290" else {
        "beats_file": double}
    out = run_dance(path, tmp_path / "out", graph=graph, **kw)
    rep = out["report"]
    assert rep["metrics"]["beat_sets_filled"] == 1.0
    sets = sorted({(s["beat_start"], s["beat_end"]) for s in rep["segments"] if s["set"] >= 0})
    assert covers_once(sets, len(rep["beats"]))


def test_run_dance_paper_preset_uses_the_papers_tracker(song20, graph, tmp_path):
    path, _ = song20
    out = run_dance(path, tmp_path / "p", graph=graph, preset="paper")
    rep = json.loads(out["report_json"].read_text())
    assert rep["schema"] == 3
    from dancegraph.audio.beats import detect_beats

    y, sr = load_audio(path)
    causal = detect_beats(y, sr, method="paper", zero_phase=False).times
    causal = causal[causal <= 20.0]
    assert np.allclose(rep["beats"], np.round(causal, 6))
    assert all(s["beat_end"] - s["beat_start"] == 1 for s in rep["segments"])
    with pytest.raises(InputError, match="paper tracker"):
        run_dance(path, tmp_path / "q", graph=graph, tracker_params={"order": 2})


def test_cli_paper_tracker_options_belong_to_the_paper_tracker(song20, tmp_path, capsys):
    path, _ = song20
    assert main(["dance", str(path), "-o", str(tmp_path / "o"), "--order", "2"]) == 2
    err = capsys.readouterr().err
    assert "--order" in err and "--tracker paper" in err and "Traceback" not in err
    assert main(["beats", str(path), "--cutoff", "100"]) == 2
    assert main(["beats", str(path), "--tracker", "paper", "--order", "2", "--cutoff", "120",
                 "--no-zero-phase", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    from dancegraph.audio.beats import detect_beats

    y, sr = load_audio(path)
    ref = detect_beats(y, sr, method="paper", order=2, cutoff_hz=120.0, zero_phase=False)
    assert got["method"] == "paper" and np.allclose(got["beats"], np.round(ref.times, 4))
