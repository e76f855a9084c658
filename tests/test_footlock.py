"""Foot contacts and two-bone IK on constructed legs, and foot locking on a real dance."""

from __future__ import annotations

import numpy as np
import pytest

from dancegraph.metrics.motion import foot_skate
from dancegraph.motion import quat
from dancegraph.motion.contacts import (
    Leg,
    contact_runs,
    find_legs,
    foot_contacts,
    horizontal_speed,
)
from dancegraph.motion.kinematics import forward_kinematics, global_rotations
from dancegraph.motion.skeleton import Motion, Skeleton
from dancegraph.synth.footlock import foot_lock, two_bone_ik

NAMES = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToe_end",
         "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToe_end")
PARENTS = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9]
OFFSETS = [[0, 0, 0], [0.1, 0, 0], [0, -0.45, 0], [0, -0.42, 0], [0, -0.06, 0.12],
           [0, 0, 0.05], [-0.1, 0, 0], [0, -0.45, 0], [0, -0.42, 0], [0, -0.06, 0.12],
           [0, 0, 0.05]]
ROT = ("Zrotation", "Xrotation", "Yrotation")
CHANNELS = [("Xposition", "Yposition", "Zposition", *ROT)] + [ROT] * 4 + [()] + [ROT] * 4 + [()]
LEGS = [Leg(1, 2, 3, 4), Leg(6, 7, 8, 9)]


def legs_skeleton() -> Skeleton:
    return Skeleton(NAMES, np.array(PARENTS), np.array(OFFSETS, float), CHANNELS)


def bent_pose(f: int, knee_deg: float = 40.0) -> np.ndarray:
    rot = quat.identity((f, len(NAMES)))
    x = np.array([1.0, 0.0, 0.0])
    for hip, knee, ankle in ((1, 2, 3), (6, 7, 8)):
        rot[:, hip] = quat.from_axis_angle(x, np.radians(-knee_deg / 2))
        rot[:, knee] = quat.from_axis_angle(x, np.radians(knee_deg))
        rot[:, ankle] = quat.from_axis_angle(x, np.radians(-knee_deg / 2))
    return rot


def standing(f: int, fps: float = 30.0, speed: float = 0.0) -> Motion:
    """Bent-knee stance whose root glides forward at ``speed`` m/s (feet slide with it)."""
    sk = legs_skeleton()
    rot = bent_pose(f)
    probe = Motion(sk, fps, np.zeros((1, 3)), rot[:1])
    toe_y = forward_kinematics(probe)[0, 4, 1]
    root = np.zeros((f, 3))
    root[:, 1] = -toe_y + 0.02                       # ball of the foot 2 cm above the floor
    root[:, 2] = speed * np.arange(f) / fps
    return Motion(sk, fps, root, rot)


def test_find_legs_on_common_bvh_names():
    legs = find_legs(legs_skeleton())
    assert legs == LEGS


def test_two_bone_ik_reaches_targets_and_keeps_bones_and_foot_orientation():
    m = standing(5)
    pos = forward_kinematics(m)
    rng = np.random.default_rng(3)
    targets = pos[:, 3] + rng.uniform(-0.08, 0.08, size=(5, 3)) * [1, 0, 1]
    targets[:, 1] += rng.uniform(0.0, 0.08, size=5)          # reachable: not lower
    out = two_bone_ik(m, LEGS[0], targets, np.arange(5))
    pos2 = forward_kinematics(out)
    np.testing.assert_allclose(pos2[:, 3], targets, atol=1e-9)
    # Bone lengths are those of the skeleton (FK guarantees it; check the chain anyway).
    np.testing.assert_allclose(np.linalg.norm(pos2[:, 2] - pos2[:, 1], axis=1), 0.45, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pos2[:, 3] - pos2[:, 2], axis=1), 0.42, atol=1e-9)
    # The foot keeps its world orientation; the other leg and the hips are untouched.
    g1, g2 = global_rotations(m), global_rotations(out)
    assert np.all(quat.qangle(g1[:, 3], g2[:, 3]) < 1e-7)
    np.testing.assert_allclose(pos2[:, 6:], pos[:, 6:], atol=1e-12)
    np.testing.assert_allclose(pos2[:, 1], pos[:, 1], atol=1e-12)
    # The knee stays in front (bends the same way).
    assert np.all(pos2[:, 2, 2] > pos2[:, 1, 2] - 1e-9)


def test_two_bone_ik_clamps_unreachable_target_along_its_direction():
    m = standing(1)
    pos = forward_kinematics(m)
    hip = pos[0, 1]
    target = hip + np.array([0.0, -2.0, 0.3])
    out = two_bone_ik(m, LEGS[0], target[None], np.array([0]))
    ankle = forward_kinematics(out)[0, 3]
    d = ankle - hip
    assert np.linalg.norm(d) == pytest.approx(0.999 * 0.87, rel=1e-6)
    np.testing.assert_allclose(d / np.linalg.norm(d), (target - hip) / np.linalg.norm(target - hip),
                               atol=1e-6)


def test_contacts_need_floor_and_slowness():
    fps = 30.0
    m = standing(60, fps, speed=0.2)
    pos = forward_kinematics(m)
    c = foot_contacts(pos, fps, LEGS)
    assert c[:, :, 1].all()                       # balls of the feet: low and slow
    # Lift the left foot 10 cm for frames 20..39: no contact there.
    pos2 = pos.copy()
    pos2[20:40, 3:6, 1] += 0.10
    c2 = foot_contacts(pos2, fps, LEGS)
    assert not c2[22:38, 0].any() and c2[22:38, 1, 1].all()
    # A foot gliding faster than the speed threshold is not in contact.
    fast = forward_kinematics(standing(60, fps, speed=1.5))
    assert not foot_contacts(fast, fps, LEGS).any()


def test_contact_runs():
    assert contact_runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert contact_runs(np.zeros(3, bool)) == []


def test_horizontal_speed_ignores_height_and_footlock_reexports_the_contacts():
    from dancegraph.motion import contacts
    from dancegraph.synth import footlock

    fps = 20.0
    p = np.zeros((5, 1, 3))
    p[:, 0, 0] = np.arange(5) * 0.03                   # 0.6 m/s along x
    p[:, 0, 1] = [0.0, 0.5, 0.0, 0.5, 0.0]              # bobbing up and down
    np.testing.assert_allclose(horizontal_speed(p, fps)[:, 0], 0.6, rtol=1e-12)
    assert horizontal_speed(p[:1], fps).tolist() == [[0.0]]
    for name in ("Leg", "find_legs", "foot_contacts", "contact_runs", "HEIGHT_TOL",
                 "SPEED_TOL"):
        assert getattr(footlock, name) is getattr(contacts, name)


def test_foot_lock_removes_sliding_and_blends_out():
    fps = 30.0
    m = standing(30, fps, speed=0.2)               # feet slide 0.2 m/s for a second
    pos = forward_kinematics(m)
    c = foot_contacts(pos, fps, LEGS)
    before = foot_skate(pos, fps, LEGS, c)
    assert before == pytest.approx(0.2, rel=0.05)
    locked, used = foot_lock(m, legs=LEGS, contacts=c)
    after = foot_skate(forward_kinematics(locked), fps, LEGS, used)
    assert after < 0.1 * before
    np.testing.assert_allclose(locked.root_positions, m.root_positions)


def test_foot_lock_eases_in_and_out_around_a_run():
    fps = 30.0
    m = standing(60, fps, speed=0.2)
    pos = forward_kinematics(m)
    c = np.zeros((60, 2, 2), bool)
    c[20:40, 0, 1] = True                           # one contact run of the left ball
    locked, _ = foot_lock(m, legs=LEGS, contacts=c, blend=0.2)
    p2 = forward_kinematics(locked)
    toe = p2[:, 4, [0, 2]]
    assert np.ptp(toe[20:40], axis=0).max() < 1e-6          # pinned during the run
    np.testing.assert_allclose(p2[:10], pos[:10], atol=1e-9)  # untouched far before
    np.testing.assert_allclose(p2[50:], pos[50:], atol=1e-9)  # and far after
    step = np.linalg.norm(np.diff(toe, axis=0), axis=1)
    assert step.max() < 0.03                                # no jump at the run's ends
