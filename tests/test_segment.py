"""Key-pose segmentation and the motion-magnitude measures."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph.graph.segment import (
    body_speed,
    energy_threshold,
    find_nodes,
    joint_jerk,
    joint_speed,
    label_segments,
    segment_energy,
)


def test_joint_speed_and_jerk_of_known_trajectories():
    fps = 30.0
    t = np.arange(60) / fps
    p = np.zeros((60, 2, 3))
    p[:, 0, 0] = 2.0 * t                 # 2 m/s along x
    p[:, 1, 2] = t ** 3                  # jerk 6 m/s³
    s = joint_speed(p, fps)
    np.testing.assert_allclose(s[:, 0], 2.0, atol=1e-9)
    np.testing.assert_allclose(joint_jerk(p, fps)[:, 1], 6.0, rtol=1e-9)
    np.testing.assert_allclose(joint_jerk(p, fps)[:, 0], 0.0, atol=1e-6)
    assert joint_jerk(p[:3], fps).shape == (0, 2)


def test_nodes_at_pauses_and_lengths_within_bounds():
    fps = 30.0
    rng = np.random.default_rng(0)
    # pauses at irregular intervals 0.4..1.6 s
    gaps = rng.uniform(0.4, 1.6, 12)
    pauses = np.cumsum(gaps)
    t = np.arange(int((pauses[-1] + 0.5) * fps)) / fps
    speed = 0.05 + np.min(np.abs(t[:, None] - pauses[None, :]), axis=1)
    nodes = find_nodes(speed, fps, min_seconds=0.25, max_seconds=2.0, margin=5)
    lengths = np.diff(nodes) / fps
    assert np.all(lengths >= 0.25 - 1e-9) and np.all(lengths <= 2.0 + 1e-9)
    # every node sits on a pause (within one frame)
    assert np.all(np.min(np.abs(nodes[:, None] / fps - pauses[None, :]), axis=1) <= 1.0 / fps)
    assert nodes[0] >= 5 and nodes[-1] <= len(t) - 5


def test_forced_cut_when_no_key_pose():
    fps = 30.0
    speed = np.linspace(2.0, 1.0, 300)        # slowing down, no local minimum at all
    speed[10] = 0.1                           # one pause near the start
    nodes = find_nodes(speed, fps, min_seconds=0.25, max_seconds=2.0)
    assert nodes[0] == 10
    assert np.all(np.diff(nodes) == 60)       # cut at the slowest frame of each 2 s range


def test_short_clip_has_no_segment():
    assert len(find_nodes(np.ones(12), 30.0, min_seconds=0.25, margin=3)) == 0
    assert len(find_nodes(np.ones(2), 30.0)) == 0


def test_energy_threshold_and_labels():
    speed = np.array([1.0, 1.0, 3.0, 3.0, 0.5, 0.5])
    e = segment_energy(speed, np.array([0, 2, 4]), np.array([2, 4, 6]))
    np.testing.assert_allclose(e, [1.0, 3.0, 0.5])
    thr = energy_threshold(e, 50.0)
    assert thr == pytest.approx(1.0)
    assert label_segments(e, thr) == ["big", "big", "tiny"]
    assert np.isnan(energy_threshold(np.zeros(0)))


def test_body_speed_smooths_and_selects_joints():
    fps = 30.0
    p = np.zeros((90, 2, 3))
    p[:, 1] = np.random.default_rng(0).normal(scale=0.01, size=(90, 3))   # jitter
    raw = body_speed(p, fps, smooth_seconds=0.0)
    smooth = body_speed(p, fps, smooth_seconds=0.1)
    assert smooth[10:-10].std() < 0.5 * raw[10:-10].std()
    only0 = body_speed(p, fps, smooth_seconds=0.0, joints=np.array([True, False]))
    np.testing.assert_allclose(only0, 0.0)


def test_real_clip_segments_are_complete_units():
    cmu = require_path(CMU)
    from dancegraph.motion.io import load_motion
    from dancegraph.motion.kinematics import forward_kinematics, resample

    m = resample(load_motion(cmu / "05_02.amc", fps=120), 30)
    pos = forward_kinematics(m)
    body = ~m.skeleton.end_sites
    speed = body_speed(pos, 30, joints=body)
    nodes = find_nodes(speed, 30, margin=10)
    assert len(nodes) >= 5
    lengths = np.diff(nodes) / 30
    assert lengths.min() >= 0.25 - 1e-9 and lengths.max() <= 2.0 + 1e-9
    # nodes are slower than the clip's typical speed: they are key poses
    assert np.median(speed[nodes]) < np.median(speed)
