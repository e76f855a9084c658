"""metrics.structure: motif_repeat, energy_corr, diversity, vary and style figures on
constructed motion (exact repeats, unrelated material, mirrored repeats, scaled energy)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from dancegraph.examples import example_motion
from dancegraph.metrics.structure import (
    bar_motion_energy,
    beat_resample,
    diversity,
    energy_corr,
    motif_changes,
    motif_repeat,
    pose_features,
    style_compliance,
    style_switches_within_sections,
)
from dancegraph.motion import quat
from dancegraph.motion.kinematics import concatenate, forward_kinematics
from dancegraph.motion.mirror import mirror

FPS = 30.0
SEC = 60          # frames per section (2 s = 8 beats at 240 bpm... 4 beats at 120 bpm)


def _random_chunk(rng: np.random.Generator, n: int = SEC, amp: float = 0.6, heading=0.0):
    """A smooth random dance chunk on the example skeleton (every joint rotating)."""
    base = example_motion()
    j = base.skeleton.n_joints
    aa = gaussian_filter1d(rng.normal(size=(n, j, 3)), 4.0, axis=0) * amp * 4.0
    ang = np.linalg.norm(aa, axis=-1)
    axis = aa / np.maximum(ang, 1e-12)[..., None]
    rot = quat.from_axis_angle(axis, ang)
    rot[:, 0] = quat.qmul(quat.yaw_quat(np.full(n, heading)), rot[:, 0])
    root = np.zeros((n, 3))
    root[:, 1] = 1.0
    return base.with_arrays(root_positions=root, rotations=rot, name="chunk")


def _beats(n_sections: int) -> np.ndarray:
    return np.arange(0, n_sections * SEC / FPS + 1e-9, 0.5)


def _secs(labels: str):
    d = SEC / FPS
    return [(i * d, (i + 1) * d, lab) for i, lab in enumerate(labels)]


def test_exact_repeat_scores_zero_and_unrelated_scores_one():
    rng = np.random.default_rng(0)
    a, b, c = (_random_chunk(rng) for _ in range(3))
    exact = concatenate([a, b, a, c])
    assert motif_repeat(exact, _beats(4), _secs("ABAC")) == pytest.approx(0.0, abs=1e-9)
    # unrelated material under the same labels: no closer than different sections
    scores = []
    for seed in range(5):
        r = np.random.default_rng(100 + seed)
        parts = [_random_chunk(r) for _ in range(6)]
        scores.append(motif_repeat(concatenate(parts), _beats(6), _secs("ABABAB")))
    assert 0.8 < np.mean(scores) < 1.2


def test_repeat_is_invariant_to_heading_and_position_but_not_to_a_shift():
    rng = np.random.default_rng(1)
    a, b = _random_chunk(rng), _random_chunk(rng)
    root_rot = quat.qmul(quat.yaw_quat(np.full(SEC, 1.3)), a.rotations[:, 0])[:, None]
    turned = a.with_arrays(root_positions=a.root_positions + [2.0, 0.0, -1.0],
                           rotations=np.concatenate([root_rot, a.rotations[:, 1:]], axis=1))
    d = concatenate([a, b, turned])
    assert motif_repeat(d, _beats(3), _secs("ABA")) < 1e-6
    # the repeat played a beat late is no longer a repeat
    late = concatenate([a[15:], a[:15]])
    d2 = concatenate([a, b, late])
    assert motif_repeat(d2, _beats(3), _secs("ABA")) > 0.3


def test_mirrored_repeat_needs_the_mirrored_comparison():
    rng = np.random.default_rng(2)
    a, b = _random_chunk(rng, amp=0.5), _random_chunk(rng, amp=0.5)
    d = concatenate([a, b, mirror(a).with_arrays(name="chunk")])
    beats, secs = _beats(3), _secs("ABA")
    assert motif_repeat(d, beats, secs, mirrored=True) < 1e-6
    assert motif_repeat(d, beats, secs) > 0.2
    # and an exact repeat is not a mirrored one
    d2 = concatenate([a, b, a])
    assert motif_repeat(d2, beats, secs, mirrored=True) > 0.2


def test_motif_repeat_is_undefined_without_repeats_or_without_contrast():
    rng = np.random.default_rng(3)
    d = concatenate([_random_chunk(rng) for _ in range(2)])
    assert motif_repeat(d, _beats(2), _secs("AB")) is None
    assert motif_repeat(d, _beats(2), _secs("AA")) is None


def test_pose_features_remove_root_and_heading():
    rng = np.random.default_rng(4)
    a = _random_chunk(rng, heading=0.0)
    b = _random_chunk(np.random.default_rng(4), heading=2.0)
    np.testing.assert_allclose(pose_features(a), pose_features(b), atol=1e-9)
    assert not np.allclose(forward_kinematics(a), forward_kinematics(b))


def test_beat_resample_follows_the_beats_not_the_frames():
    f = np.arange(100.0)[:, None]
    out = beat_resample(f, 10.0, np.array([0.0, 1.0, 3.0]), samples=4)
    np.testing.assert_allclose(out[0, :, 0], [0, 2.5, 5, 7.5])
    np.testing.assert_allclose(out[1, :, 0], [10, 15, 20, 25])


def test_energy_corr_follows_the_amount_of_movement():
    rng = np.random.default_rng(5)
    amps = [0.1, 0.6, 0.2, 0.9, 0.05, 0.4, 0.7, 0.3]
    base = example_motion()
    j = base.skeleton.n_joints
    # one smooth noise, its angles scaled bar by bar (30 frames a bar): speed follows amp
    env = gaussian_filter1d(np.repeat(amps, 30), 2.0)
    aa = gaussian_filter1d(rng.normal(size=(len(env), j, 3)), 4.0, axis=0) * env[:, None, None]
    ang = np.linalg.norm(aa, axis=-1)
    rot = quat.from_axis_angle(aa / np.maximum(ang, 1e-12)[..., None], ang)
    d = base.with_arrays(root_positions=np.tile([0.0, 1.0, 0.0], (len(env), 1)), rotations=rot)
    bars = np.arange(len(amps)) * 1.0
    end = float(len(amps))
    music = np.array(amps)
    assert energy_corr(d, bars, end, music) > 0.9
    assert energy_corr(d, bars, end, -music) < -0.9
    e = bar_motion_energy(d, bars, end)
    assert np.argmax(e) == 3 and np.argmin(e) == 4
    assert energy_corr(d, bars[:2], end, music[:2]) is None
    assert energy_corr(d, bars, end, np.ones(len(amps))) is None


def test_diversity_is_zero_for_one_repeated_window_and_grows_with_variety():
    rng = np.random.default_rng(6)
    a = _random_chunk(rng, n=150)
    same = concatenate([a, a, a])
    pos = forward_kinematics(same)
    assert diversity(pos, FPS) == pytest.approx(0.0, abs=1e-9)
    varied = concatenate([_random_chunk(rng, n=150, amp=x) for x in (0.1, 0.5, 1.0)])
    assert diversity(forward_kinematics(varied), FPS) > 0.1
    assert diversity(pos[:100], FPS) is None


def test_motif_changes_and_style_figures():
    big = {"B": True, "C": True, "t1": False, "t2": False, "t3": False}
    assert motif_changes([["B", "t1"], ["C", "t2"]], [["B", "t3"], ["t2"]], big) == (0.5, 0.5)
    assert motif_changes([["t1"]], [["t1"]], big) == (None, 0.0)
    styles = {"b": ("ballet",), "s": ("salsa",), "m": ("ballet", "modern")}
    segs = [{"t_start": t, "clip": c, "transition": tr, "set": 0}
            for t, c, tr in [(0, "b", False), (0.5, "x", True), (1, "m", False),
                             (2, "walk", False), (3, "s", False), (5, "s", False)]]
    # b -> m share "ballet"; the untagged walk is skipped; m -> s switches (in section A)
    assert style_switches_within_sections(segs, [(0, 4, "A"), (4, 8, "B")], styles) == 1
    assert style_switches_within_sections(segs, [(0, 2.5, "A"), (2.5, 8, "B")], styles) == 0
    assert style_compliance(segs, styles, ["salsa"]) == pytest.approx(2 / 5)
    assert style_compliance(segs, styles, ["salsa", "ballet"]) == pytest.approx(4 / 5)
