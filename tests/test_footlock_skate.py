"""Foot locking against the skating metric on a dance of the shared CMU library.

The dance table (``benchmarks/dance.py``) asks that locking at least halve the skating
(``foot_skate <= 0.5 * foot_skate_before``). Where it does not, the skating left is not
contact frames the lock leaves alone nor an IK that does not reach: every contact frame the
metric counts is one the lock targets, and the locked ankle lands on its target. What is
left is the glide of long runs (BENCHMARKS.md, *dance*, "Why locking leaves more than half
the skating on a few dances"). These tests check that agreement on real data, and that the
check sees a lock which leaves contact frames out.
"""

from __future__ import annotations

import functools

import numpy as np
from conftest import CMU, require_path

from dancegraph.audio.sources import beats_from_times
from dancegraph.metrics.motion import foot_skate
from dancegraph.motion.contacts import contact_runs, find_legs, foot_contacts, foot_windows
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.pipeline import load_graph
from dancegraph.synth.footlock import foot_lock, slide_targets
from dancegraph.synth.search import choreograph

RAMP = 6                                    # foot_lock's 0.2 s easing at 30 fps


@functools.cache
def _dance():
    graph = load_graph(require_path(CMU), fps=30.0)
    t = 0.4 + 60 / 96 * np.arange(int(29 / (60 / 96)))
    beats = beats_from_times(t, t[::4], (np.arange(len(t)) % 4 == 0).astype(float), "grid")
    return choreograph(beats, graph, rng=np.random.default_rng(4), duration=30.0,
                       baseline=False)


@functools.cache
def _unlocked():
    """The dance, its unlocked motion, legs, joint positions and the metric's contacts."""
    d = _dance()
    un = d.unlocked
    legs = find_legs(un.skeleton)
    pos = forward_kinematics(un)
    return d, un, legs, pos, foot_contacts(pos, un.fps, legs)


def lock_gaps(unlocked, locked, contacts, tol: float = 0.01) -> tuple[int, float]:
    """Contact frames (leg, frame) the lock of ``locked`` leaves unlocked, and the largest
    horizontal distance (m) of a locked ankle from its target on the others.

    The target is the one foot locking aims the ankle at on that frame
    (:func:`slide_targets`); a contact frame counts as unlocked when there is none, or
    when the locked ankle lies more than ``tol`` from it.
    """
    legs = find_legs(unlocked.skeleton)
    pos = forward_kinematics(unlocked)
    after = forward_kinematics(locked)
    windows = foot_windows(pos, unlocked.fps, legs)
    left, miss = 0, 0.0
    for li, leg in enumerate(legs):
        down = contacts[:, li].any(axis=1)
        frames, target = slide_targets(pos, contacts, li, leg, RAMP, windows.radius, windows)
        err = np.full(len(down), np.inf)
        err[frames] = np.linalg.norm((after[frames, leg.ankle] - target)[:, [0, 2]], axis=1)
        left += int((down & (err > tol)).sum())
        miss = max(miss, float(err[down & (err <= tol)].max(initial=0.0)))
    return left, miss


def test_every_contact_the_metric_counts_is_locked_and_reached():
    d, un, legs, pos, contacts = _unlocked()
    m = d.report["metrics"]
    assert np.isclose(foot_skate(pos, un.fps, legs, contacts), m["foot_skate_before"])
    assert np.isclose(foot_skate(forward_kinematics(d.motion), un.fps, legs, contacts),
                      m["foot_skate"])
    assert m["foot_skate"] < m["foot_skate_before"]
    left, miss = lock_gaps(un, d.motion, contacts)
    assert left == 0
    assert miss < 0.01                     # the IK reaches (within 1 cm, horizontally)


def test_the_check_sees_a_lock_that_leaves_short_runs_out():
    d, un, legs, _pos, contacts = _unlocked()
    # A broken lock: runs of a leg's contacts shorter than 20 frames are not locked.
    thin = contacts.copy()
    dropped = 0
    for li in range(len(legs)):
        for s, e in contact_runs(contacts[:, li].any(axis=1)):
            if e - s < 20:
                thin[s:e, li] = False
                dropped += e - s
    assert dropped > 0
    broken, _ = foot_lock(un, legs=legs, contacts=thin)
    left, _ = lock_gaps(un, broken, contacts)
    assert left > 0.25 * dropped         # the dropped frames whose correction exceeds 1 cm
    after = foot_skate(forward_kinematics(broken), un.fps, legs, contacts)
    assert after > d.report["metrics"]["foot_skate"]
