"""Motion metrics: BAS (FACT and Bailando), motion beats, skating, jerk, σ statistics."""

from __future__ import annotations

import numpy as np
import pytest

from dancegraph.metrics.motion import (
    BAS_SIGMA,
    bas_bailando,
    bas_fact,
    distinct_share,
    joint_jerk,
    max_join_jerk,
    mean_joint_speed,
    motion_beats,
    sigma_stats,
)


def pulsing(fps: float, period: float, seconds: float, phase: float = 0.0) -> np.ndarray:
    """Two joints moving back and forth along x, pausing every ``period`` seconds."""
    t = np.arange(int(seconds * fps)) / fps
    x = np.cos(2 * np.pi * (t - phase) / (2 * period))      # speed zero at t = phase + k·period
    p = np.zeros((len(t), 2, 3))
    p[:, 0, 0] = 0.3 * x
    p[:, 1, 0] = 0.3 * x + 1.0
    return p


def test_motion_beats_are_the_pauses():
    fps = 60.0
    p = pulsing(fps, 0.5, 6.0, phase=0.1)
    mb = motion_beats(p, fps)
    expected = 0.1 + 0.5 * np.arange(12)
    assert len(mb) == len(expected)
    # Speed by backward differences puts each minimum within one frame of the pause.
    assert np.max(np.abs(mb - expected)) <= 1.0 / fps + 1e-9


def test_bas_definitions():
    music = np.array([1.0, 2.0, 3.0])
    # FACT averages over motion beats, Bailando over music beats.
    motion = np.array([1.0, 2.0])
    assert bas_fact(motion, music) == pytest.approx(1.0)
    assert bas_bailando(motion, music) == pytest.approx((1 + 1 + np.exp(-0.5 / BAS_SIGMA ** 2))
                                                        / 3)
    off = np.array([1.05])
    assert bas_fact(off, music) == pytest.approx(np.exp(-0.05 ** 2 / (2 * 0.05 ** 2)))
    assert bas_fact(np.array([]), music) == 0.0
    # Music beats after the motion ends are ignored by Bailando's average.
    assert bas_bailando(motion, music, duration=2.5) == pytest.approx(1.0)


def test_bas_aligned_motion_beats_random():
    fps = 60.0
    p = pulsing(fps, 0.5, 10.0, phase=0.0)
    music = 0.5 * np.arange(1, 20)
    mb = motion_beats(p, fps)
    assert bas_fact(mb, music) > 0.9
    shifted = motion_beats(pulsing(fps, 0.5, 10.0, phase=0.25), fps)
    assert bas_fact(shifted, music) < 0.01


def test_speed_and_jerk_units():
    fps = 30.0
    t = np.arange(30) / fps
    p = np.zeros((30, 1, 3))
    p[:, 0, 0] = 2.0 * t                       # 2 m/s
    assert np.allclose(mean_joint_speed(p, fps), 2.0)
    p[:, 0, 0] = t ** 3                        # jerk 6 m/s³
    assert np.allclose(joint_jerk(p, fps), 6.0)
    step = np.zeros((30, 1, 3))
    step[15:, 0, 0] = 0.1                      # a jump at frame 15
    assert max_join_jerk(step, fps, np.array([15])) == pytest.approx(0.2 * fps ** 3)
    assert max_join_jerk(step, fps, np.array([5])) == 0.0


def test_sigma_stats_and_distinct():
    s = sigma_stats(np.array([1.0, 1.2, 0.95]), np.array([1.0, 2.0, 1.0]),
                    np.array([False, True, False]))
    assert s["rescale"] == {"transition": 1.2, "other": pytest.approx(0.975),
                            "average": pytest.approx(3.15 / 3)}
    assert s["mean_abs_sigma_minus_1"] == pytest.approx((0 + 0.4 + 0.05) / 4)
    assert s["share_sigma_within_10pct"] == pytest.approx(0.5)
    assert distinct_share(np.array([1, 2, 3])) == 1.0
    assert distinct_share(np.array([1, 1, 2, 3])) == 0.5
