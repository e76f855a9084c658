"""Time warping and assembly: constructed sources and real graph paths."""

from __future__ import annotations

import numpy as np
import pytest
from test_footlock import legs_skeleton
from test_search import handmade_graph, shared_graph

from dancegraph.examples import example_motion
from dancegraph.graph.walk import assemble, random_walk
from dancegraph.metrics.motion import BAS_SIGMA, motion_beats
from dancegraph.motion import quat
from dancegraph.motion.kinematics import forward_kinematics, root_yaw
from dancegraph.motion.skeleton import Motion
from dancegraph.synth.beam import SearchedPath
from dancegraph.synth.params import SearchParams
from dancegraph.synth.plan import BeatSet
from dancegraph.synth.warp import (
    PlayedSegment,
    Realisation,
    assemble_source,
    beat_anchors,
    kinematic_beat_frames,
    realise,
    time_warp,
)


def ramp_source(f: int = 60, fps: float = 30.0) -> Motion:
    sk = legs_skeleton()
    root = np.zeros((f, 3))
    root[:, 0] = np.arange(f)                 # x = source frame index
    rot = quat.identity((f, sk.n_joints))
    return Motion(sk, fps, root, rot)


def test_time_warp_puts_boundaries_on_their_times():
    src = ramp_source()
    offsets = np.array([0.0, 20.0, 45.0, 60.0])
    bounds = np.array([0.5, 1.0, 2.0, 2.4])
    out = time_warp(src, offsets, bounds, 90, 30.0)
    assert out.n_frames == 90 and out.fps == 30.0
    t = np.arange(90) / 30.0
    x = out.root_positions[:, 0]
    np.testing.assert_allclose(x, np.clip(np.interp(t, bounds, offsets), 0, 59), atol=1e-9)
    # Boundary times that fall on output frames show exactly the segment's first frame.
    assert x[30] == pytest.approx(20.0) and x[60] == pytest.approx(45.0)
    assert np.all(x[:15] == 0.0) and np.all(x[72:] == 59.0)       # held before and after


def test_assembled_path_is_continuous_and_starts_at_the_origin():
    graph = shared_graph()
    path = random_walk(graph, 600, np.random.default_rng(5))
    src, offsets = assemble_source(graph, path)
    assert offsets[-1] == src.n_frames == sum(graph.segments[i].n_frames for i in path)
    assert np.allclose(src.root_positions[0, [0, 2]], 0.0)
    assert abs(root_yaw(src[0:1])[0]) < 1e-9
    step = np.linalg.norm(np.diff(src.root_positions[:, [0, 2]], axis=0), axis=1)
    assert step.max() < 0.1
    # Same motion as the graph's own assembly, up to one rigid floor transform.
    ref = assemble(graph, path)
    d_ref = np.linalg.norm(ref.root_positions[1:, [0, 2]] - ref.root_positions[0, [0, 2]], axis=1)
    d_src = np.linalg.norm(src.root_positions[1:, [0, 2]] - src.root_positions[0, [0, 2]], axis=1)
    np.testing.assert_allclose(d_src, d_ref, atol=1e-9)
    np.testing.assert_allclose(src.root_positions[:, 1], ref.root_positions[:, 1])
    np.testing.assert_allclose(src.rotations[:, 1:], ref.rotations[:, 1:])


def test_beat_anchors_keep_fixed_boundaries_and_respect_sigma():
    graph = shared_graph()
    path = random_walk_path(graph)
    src, offsets = assemble_source(graph, path)
    bounds = offsets / graph.fps
    fixed = np.arange(0, len(offsets), 3)
    if fixed[-1] != len(offsets) - 1:
        fixed = np.r_[fixed, len(offsets) - 1]
    beats = np.arange(0.0, bounds[-1], 0.5)
    frames, times = beat_anchors(src, offsets, bounds, fixed, beats, sigma_min=0.8,
                                 sigma_max=1.25)
    assert np.all(np.diff(frames) > 0) and np.all(np.diff(times) > 0)
    for k in fixed:
        j = np.flatnonzero(frames == offsets[k])
        assert len(j) == 1 and times[j[0]] == pytest.approx(bounds[k])
    rate = np.diff(times) * graph.fps / np.diff(frames)
    assert np.all((rate >= 0.8 - 1e-9) & (rate <= 1.25 + 1e-9))
    moved = np.setdiff1d(frames, offsets[fixed])
    for f in moved:
        t = times[frames == f][0]
        assert np.min(np.abs(beats - t)) < 1e-9         # pinned onto a beat


def random_walk_path(graph):
    return random_walk(graph, 450, np.random.default_rng(11))


def test_realise_plays_each_set_on_its_beats():
    g = handmade_graph([30, 30, 30, 30], ["tiny"] * 4)
    times = np.array([0.5, 1.5, 2.6, 3.6])
    sets = [BeatSet(0, 1, 0.5, 1.5), BeatSet(1, 3, 1.5, 3.6)]
    found = SearchedPath(chains=[((1, 0),), ((2, 1), (3, 2))], lead=((0, -1),),
                         settle=None)
    for p in (SearchParams(), SearchParams(snap=False, anchor_beats=False, smooth_warp=False)):
        real = realise(g, found, sets, times, 0.4, 120, 30.0, p)
        assert isinstance(real, Realisation)
        assert real.path == [0, 1, 2, 3]
        assert real.motion.n_frames == 120 and real.motion.fps == 30.0
        assert len(real.bounds) == 5
        assert all(isinstance(r, PlayedSegment) for r in real.segments)
        assert [r.set for r in real.segments] == [-1, 0, 1, 1]
        # The set ends stay on their beats; the lead-in starts at 0.
        assert real.bounds[0] == pytest.approx(0.0)
        assert real.bounds[1] == pytest.approx(0.5) and real.bounds[2] == pytest.approx(1.5)
        assert real.bounds[4] == pytest.approx(3.6)
        for r, (a, b) in zip(real.segments, zip(real.bounds[:-1], real.bounds[1:],
                                                strict=True), strict=True):
            assert r.t_start == pytest.approx(a) and r.t_end == pytest.approx(b)
    # Without snapping, set 1's two equal segments split it evenly (at 2.55 s, not 2.6).
    assert real.bounds[3] == pytest.approx(2.55)
    snapped = realise(g, found, sets, times, 0.4, 120, 30.0, SearchParams(anchor_beats=False,
                                                                          snap=True))
    assert snapped.bounds[3] == pytest.approx(2.6)


def _played_hits(src: Motion, frames: np.ndarray, times: np.ndarray, beats: np.ndarray,
                 n_out: int, smooth: bool) -> np.ndarray:
    """Per beat, whether the *played* motion (time-warped, read back from its frames)
    has a speed minimum within BAS_SIGMA of it (benchmarks/bas_grid.py's hit share)."""
    out = time_warp(src, frames, times, n_out, 30.0, smooth=smooth)
    mb = motion_beats(forward_kinematics(out)[:, ~out.skeleton.end_sites], out.fps)
    return np.array([np.min(np.abs(mb - b)) <= BAS_SIGMA for b in beats])


def _jittered_steps():
    """The warm-up clip (a step, so a speed minimum, every 0.5 s) and beats 4% slower with
    every other beat 0.07 s late: a uniform stretch leaves half the minima > σ off."""
    src = example_motion("warmup")
    kb = kinematic_beat_frames(src)
    n = src.n_frames
    scale = 1.04
    beats = scale * kb / src.fps + np.where(np.arange(len(kb)) % 2 == 1, 0.07, 0.0)
    beats = beats[(kb > 3) & (kb < n - 4)]
    offsets = np.array([0.0, n - 1.0])
    bounds = scale * offsets / src.fps
    n_out = int(bounds[-1] * 30.0) + 1
    return src, offsets, bounds, beats, n_out


def test_pinned_kinematic_beats_are_speed_minima_of_the_played_motion():
    # What BAS reads is the written motion, not the plan: after beat_anchors the played
    # motion's own speed minima sit on the beats.
    src, offsets, bounds, beats, n_out = _jittered_steps()
    frames, times = beat_anchors(src, offsets, bounds, np.array([0, 1]), beats,
                                 sigma_min=0.8, sigma_max=1.25)
    pinned = np.array([np.min(np.abs(times - b)) < 1e-9 for b in beats])
    assert pinned.sum() >= len(beats) - 1 and pinned[1::2].sum() >= len(beats) // 2 - 1
    # A rate step at a pinned minimum moves the smoothed minimum of the played speed by
    # up to ~2 output frames (σ is 1.5 frames at 30 fps), less on the smooth map.
    assert _played_hits(src, frames, times, beats, n_out, True)[pinned].mean() >= 0.9
    assert _played_hits(src, frames, times, beats, n_out, False)[pinned].mean() >= 0.8


def test_without_anchors_the_jittered_beats_are_missed():
    # The companion: the same source stretched uniformly onto the same span misses the
    # late beats, so the test above measures the anchoring, not the material.
    src, offsets, bounds, beats, n_out = _jittered_steps()
    hits = _played_hits(src, offsets, bounds, beats, n_out, False)
    assert hits[::2].mean() >= 0.8 and hits[1::2].mean() <= 0.2
    frames, times = beat_anchors(src, offsets, bounds, np.array([0, 1]), beats,
                                 sigma_min=0.8, sigma_max=1.25, tolerance=0.0)
    assert not any(np.min(np.abs(times - b)) < 1e-9 for b in beats[1::2])   # none moved
    assert _played_hits(src, frames, times, beats, n_out, True)[1::2].mean() <= 0.2
