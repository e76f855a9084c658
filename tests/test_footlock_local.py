"""Foot locking is local: a locked frame depends only on the frames within lock_reach
(its own ±1 s floor window, which also bounds its lock run, the easing and 2 frames)."""

from __future__ import annotations

import numpy as np
import pytest
from test_footlock import LEGS, standing

from dancegraph.metrics.motion import foot_skate
from dancegraph.motion.contacts import contact_reach, find_legs, foot_contacts, foot_windows
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.synth.footlock import (
    foot_lock,
    foot_lock_range,
    lock_frames,
    lock_half,
    lock_reach,
    slide_targets,
)


def drifting(f: int, fps: float, seed: int) -> object:
    """A stance whose root wanders slowly (feet slide below the contact speed), with a
    few short hops (contact breaks), so there are long and short contact runs."""
    m = standing(f, fps)
    rng = np.random.default_rng(seed)
    root = m.root_positions.copy()
    vel = np.cumsum(rng.normal(0.0, 0.02, size=(f, 2)), axis=0)
    vel = np.clip(vel, -0.25, 0.25)
    root[:, [0, 2]] = np.cumsum(vel, axis=0) / fps
    for c in (int(f * 0.1), int(f * 0.8)):
        root[c:c + 8, 1] += 0.12                         # a hop: both feet leave the floor
    return m.with_arrays(root_positions=root)


@pytest.mark.parametrize("what", ["slide", "dip"])
def test_locked_frames_ignore_frames_beyond_the_reach(what):
    """An edit (a 3 cm slide of the root, or an 8 cm dip that lowers the local floor) moves
    no locked frame more than lock_frames (38 at 30 fps: 1 s + 0.2 s + 2 frames) away,
    and does move frames just inside that bound."""
    fps = 30.0
    m = drifting(600, fps, seed=4)
    legs = find_legs(m.skeleton)
    assert legs == LEGS
    runs = foot_contacts(forward_kinematics(m), fps, legs)[:, 0, :].any(axis=1)
    assert runs[250:350].all()                           # the edit lands inside a long run
    reach = lock_frames(fps)
    assert reach == round(lock_reach(fps) * fps) == 38
    a0, a1 = 290, 310
    root = m.root_positions.copy()
    if what == "slide":
        root[a0:a1, [0, 2]] += np.linspace(0.0, 0.03, a1 - a0)[:, None]
    else:
        root[a0:a1, 1] -= 0.08                     # the others 8 cm above its floor
    edited = m.with_arrays(root_positions=root)
    la, _ = foot_lock(m, legs=legs)
    lb, _ = foot_lock(edited, legs=legs)
    same = np.all(la.rotations == lb.rotations, axis=(1, 2))
    assert same[:a0 - reach].all() and same[a1 + reach:].all()
    assert not same[a0:a1].all()
    # Frames well beyond the old bounds' reach of 1.5 s... and just inside this one change.
    assert not same[a0 - reach:a0 - reach + 12].all()
    assert not same[a1 + reach - 12:a1 + reach].all()


@pytest.mark.parametrize("windows", [False, True])
def test_foot_lock_range_is_foot_lock_to_the_bit(windows):
    fps = 30.0
    m = drifting(500, fps, seed=5)
    legs = find_legs(m.skeleton)
    pos0, grot0 = forward_kinematics(m, return_rotations=True)
    w_old = foot_windows(pos0, fps, legs) if windows else None
    c_old = foot_contacts(pos0, fps, legs)
    old, _ = foot_lock(m, legs=legs, contacts=c_old, positions=pos0, grotations=grot0,
                       windows=w_old)
    rot = m.rotations.copy()
    rot[200:230] = rot[200:230][::-1]                   # change 1 s of frames
    edited = m.with_arrays(rotations=rot)
    pos, grot = forward_kinematics(edited, return_rotations=True)
    w_new = foot_windows(pos, fps, legs) if windows else None
    c_new = foot_contacts(pos, fps, legs)
    full, _ = foot_lock(edited, legs=legs, contacts=c_new, positions=pos, grotations=grot,
                        windows=w_new)
    reach = contact_reach(fps) if windows else int(round(2 * fps)) + 2
    part = foot_lock_range(edited, old, legs, c_new, c_old, pos, grot, (200, 230),
                           reach=reach, windows=w_new)
    assert np.array_equal(part.rotations, full.rotations)
    if windows:                                          # foot_lock's own detection
        assert np.array_equal(foot_lock(edited, legs=legs)[0].rotations, full.rotations)


def test_long_runs_glide_without_steps_and_short_runs_are_pinned():
    fps = 30.0
    m = standing(300, fps, speed=0.2)                   # both feet slide 0.2 m/s for 10 s
    pos = forward_kinematics(m)
    c = np.zeros((300, 2, 2), bool)
    c[10:40, 0, 1] = True                                # a 1 s run of the left ball
    c[60:290, 1, 1] = True                               # a 7.7 s run of the right ball
    locked, _ = foot_lock(m, legs=LEGS, contacts=c)
    p2 = forward_kinematics(locked)
    assert np.ptp(p2[10:40, 4, [0, 2]], axis=0).max() < 1e-6     # short run: one point
    step = np.linalg.norm(np.diff(p2[60:290, 9, [0, 2]], axis=0), axis=1) * fps
    assert step.max() < 0.2 + 1e-9                       # never faster than the drift
    # The glide keeps the drift of the run less the window's share at either end:
    # (7.67 s - 1.47 s) at 0.2 m/s, against 0.2 m/s unlocked.
    after = foot_skate(p2, fps, LEGS, c)
    half = lock_half(fps) / fps
    assert after < 0.2 * (230 / fps - half) / (230 / fps) * (230 / 260) + 0.01
    frames, target = slide_targets(pos, c, 1, LEGS[1], 6, lock_half(fps))
    miss = np.linalg.norm(p2[frames, 8] - target, axis=1).max()
    assert miss < 1e-6


@pytest.mark.parametrize("fps", [30.0, 25.0, 24.5])
def test_windows_judge_a_neighbour_against_the_overlap_of_both_floor_windows(fps):
    """FootWindows.judged(k)[t]: frame t + k is near the lowest height over the frames both
    floor windows (t's and t + k's) cover, and slow; judged(0) + the short-run filter is
    foot_contacts. Checked by brute force on noisy feet, also at the motion's ends and
    for an even window (24.5 fps: 50 frames)."""
    rng = np.random.default_rng(3)
    f = 120
    pos = forward_kinematics(standing(f, fps))
    pos = pos + rng.normal(0.0, 0.03, size=pos.shape)
    w = foot_windows(pos, fps, LEGS)
    assert np.array_equal(w.contacts(), foot_contacts(pos, fps, LEGS))
    a = w.size // 2
    b = w.size - 1 - a
    low = w.heights.min(axis=1)
    for k in range(-a, a + 1):
        got = w.judged(k)
        for t in range(f):
            s = t + k
            if not 0 <= s < f:
                assert not got[t].any()
                continue
            floor = low[max(0, t - a, s - a):min(f, t + b + 1, s + b + 1)].min(axis=0)
            want = (w.heights[s] - floor <= w.height_tol) & (w.speeds[s] <= w.speed_tol)
            assert np.array_equal(got[t], want), (k, t)
    assert w.judged(5).any() and not w.judged(5).all()       # the test is not vacuous
    # A slice keeps the whole motion's judgement wherever both windows lie inside it.
    lo, hi = 10, 110
    part = w.sliced(lo, hi)
    for k in (-a, -3, 0, 7, a):
        inner = slice(a + max(0, -k), hi - lo - b - max(0, k))
        assert inner.start < inner.stop
        assert np.array_equal(part.judged(k)[inner],
                              w.judged(k)[lo + inner.start:lo + inner.stop])
