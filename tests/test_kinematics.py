from __future__ import annotations

import numpy as np
import pytest

from dancegraph.motion import quat
from dancegraph.motion.kinematics import (
    forward_kinematics,
    resample,
    root_yaw,
    transform_floor,
)
from dancegraph.motion.skeleton import Motion, Skeleton


def chain_skeleton() -> Skeleton:
    return Skeleton(
        names=("root", "a", "b", "b_end"),
        parents=np.array([-1, 0, 1, 2]),
        offsets=np.array([[0, 0, 0], [0, 1, 0], [0, 0, 2], [1, 0, 0.0]]),
        channels=(("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation",
                   "Yrotation"), ("Zrotation", "Xrotation", "Yrotation"),
                  ("Zrotation", "Xrotation", "Yrotation"), ()),
    )


def test_quat_euler_round_trip_and_matrix():
    rng = np.random.default_rng(0)
    ang = rng.uniform(-1.4, 1.4, size=(50, 3))
    for order in ("ZXY", "XYZ", "YZX", "ZYX"):
        q = quat.from_euler(ang, order)
        np.testing.assert_allclose(quat.to_euler(q, order), ang, atol=1e-9)
        v = rng.normal(size=(50, 3))
        np.testing.assert_allclose(quat.qrot(q, v),
                                   np.einsum("nij,nj->ni", quat.to_matrix(q), v), atol=1e-12)
    # order semantics: ZXY means Rz @ Rx @ Ry
    a = np.array([0.3, -0.2, 0.7])
    rz, rx, ry = (quat.to_matrix(quat.from_axis_angle(np.eye(3)[k], a[i]))
                  for i, k in enumerate((2, 0, 1)))
    np.testing.assert_allclose(quat.to_matrix(quat.from_euler(a, "ZXY")), rz @ rx @ ry,
                               atol=1e-12)


def test_qmul_composes_like_matrices():
    rng = np.random.default_rng(1)
    a = quat.qnormalize(rng.normal(size=(20, 4)))
    b = quat.qnormalize(rng.normal(size=(20, 4)))
    np.testing.assert_allclose(quat.to_matrix(quat.qmul(a, b)),
                               quat.to_matrix(a) @ quat.to_matrix(b), atol=1e-12)


def test_slerp_endpoints_and_midpoint():
    q0 = quat.identity()
    q1 = quat.from_axis_angle(np.array([0, 1.0, 0]), np.pi / 2)
    np.testing.assert_allclose(quat.qslerp(q0, q1, 0.0), q0, atol=1e-12)
    np.testing.assert_allclose(quat.qslerp(q0, q1, 1.0), q1, atol=1e-12)
    mid = quat.qslerp(q0, q1, 0.5)
    assert quat.qangle(q0, mid) == pytest.approx(np.pi / 4)


def test_fk_of_a_chain():
    sk = chain_skeleton()
    rot = quat.identity((2, 4))
    rot[1, 1] = quat.from_axis_angle(np.array([0, 1.0, 0]), np.pi / 2)  # a: yaw 90°
    m = Motion(sk, 30, np.array([[0, 0, 0], [1, 0, 0.0]]), rot)
    p = forward_kinematics(m)
    np.testing.assert_allclose(p[0], [[0, 0, 0], [0, 1, 0], [0, 1, 2], [1, 1, 2]], atol=1e-12)
    # yaw 90° about Y maps +Z to +X and +X to -Z
    np.testing.assert_allclose(p[1], [[1, 0, 0], [1, 1, 0], [3, 1, 0], [3, 1, -1]], atol=1e-12)


def test_resample_keeps_duration_and_slicing():
    sk = chain_skeleton()
    f = 120
    t = np.arange(f) / 120.0
    rot = quat.identity((f, 4))
    rot[:, 1] = quat.from_axis_angle(np.array([1.0, 0, 0]), t)
    m = Motion(sk, 120, np.c_[t, np.zeros(f), np.zeros(f)], rot)
    r = resample(m, 30)
    assert r.n_frames == 30 and r.fps == 30 and r.duration == pytest.approx(m.duration)
    np.testing.assert_allclose(r.root_positions[:, 0], np.arange(30) / 30.0, atol=1e-12)
    assert quat.qangle(r.rotations[10, 1], quat.identity())[()] == pytest.approx(10 / 30.0)
    assert m[10:20].n_frames == 10 and m[5].n_frames == 1


def test_transform_floor_rotates_heading_and_translates():
    sk = chain_skeleton()
    m = Motion(sk, 30, np.array([[1.0, 0.5, 0.0]]), quat.identity((1, 4)))
    out = transform_floor(m, np.pi / 2, 2.0, 3.0)
    np.testing.assert_allclose(out.root_positions[0], [2.0, 0.5, 2.0], atol=1e-12)
    assert root_yaw(out)[0] == pytest.approx(np.pi / 2)


@pytest.mark.parametrize("clip,fps", [("05_02", 120.0), ("60_10", 60.0)])
def test_resample_real_clip_to_30_fps_keeps_duration(clip, fps):
    from conftest import CMU, require_path

    from dancegraph.motion.io import load_motion

    m = load_motion(require_path(CMU / f"{clip}.amc"), fps=fps)
    r = resample(m, 30)
    assert r.fps == 30.0 and r.n_frames == round(m.n_frames * 30 / fps)
    assert abs(r.duration - m.duration) <= 0.5 / 30
    step = int(fps // 30)
    np.testing.assert_allclose(r.root_positions, m.root_positions[::step][:r.n_frames],
                               atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(r), forward_kinematics(m)[::step][:r.n_frames],
                               atol=1e-9)


# --------------------------------------------------------------------- kinematic features


def _accelerating(fps: float, n: int = 12) -> np.ndarray:
    """Joint 0 still, joint 1 at x = t² (speed 2t), joint 2 at constant speed 3 m/s in z."""
    t = np.arange(n) / fps
    p = np.zeros((n, 3, 3))
    p[:, 1, 0] = t ** 2
    p[:, 2, 2] = 3.0 * t
    return p


def test_joint_speed_central_and_forward_differences():
    from dancegraph.motion.features import joint_speed

    fps = 10.0
    p = _accelerating(fps)
    t = np.arange(len(p)) / fps
    central = joint_speed(p, fps, scheme="central")
    forward = joint_speed(p, fps, scheme="forward")
    assert central.shape == forward.shape == (len(p), 3)
    # Central differences are exact for a parabola inside; one-sided at the ends.
    np.testing.assert_allclose(central[1:-1, 1], 2 * t[1:-1], atol=1e-12)
    # Forward: frame i has |p[i] - p[i-1]| * fps, the speed half a frame earlier.
    np.testing.assert_allclose(forward[1:, 1], 2 * t[1:] - 1 / fps, atol=1e-12)
    assert forward[0, 1] == forward[1, 1]
    for s in (central, forward):
        np.testing.assert_allclose(s[:, 0], 0.0)
        np.testing.assert_allclose(s[:, 2], 3.0, rtol=1e-12)
    assert joint_speed(p[:1], fps, scheme="central").tolist() == [[0.0, 0.0, 0.0]]
    with pytest.raises(ValueError, match="scheme must be one of 'central', 'forward'"):
        joint_speed(p, fps, scheme="backward")


def test_mean_and_body_speed_select_joints_and_smooth():
    from dancegraph.motion.features import body_speed, mean_joint_speed

    fps = 10.0
    p = _accelerating(fps)
    both = mean_joint_speed(p, fps, scheme="central", joints=np.array([False, False, True]))
    np.testing.assert_allclose(both, 3.0, rtol=1e-12)
    np.testing.assert_allclose(mean_joint_speed(p, fps, scheme="forward", joints=[0, 2]), 1.5,
                               rtol=1e-12)
    assert mean_joint_speed(p[:, :0], fps, scheme="forward").tolist() == [0.0] * len(p)
    raw = body_speed(p, fps, scheme="central", smooth_seconds=0.0)
    np.testing.assert_array_equal(raw, mean_joint_speed(p, fps, scheme="central"))
    step = np.zeros((40, 1, 3))
    step[20:, 0, 0] = 0.1                              # one jump: a one-frame speed spike
    spike = body_speed(step, fps, scheme="forward", smooth_seconds=0.0)
    smooth = body_speed(step, fps, scheme="forward", smooth_seconds=0.3)
    assert spike.max() == pytest.approx(1.0) and smooth.max() < 0.2
    assert smooth.sum() == pytest.approx(spike.sum(), rel=1e-6)  # smoothing keeps the area


def test_local_minima_rule_and_kinematic_beats():
    from dancegraph.motion.features import kinematic_beats, local_minima

    # a two-sample plateau counts once, at its first sample; the ends never count
    assert local_minima(np.array([1.0, 0.0, 2.0, 1.0, 1.0, 3.0, 0.5])).tolist() == [1, 3]
    assert local_minima(np.array([2.0, 1.0])).tolist() == []
    # a pendulum pausing every 0.5 s: beats at the pauses, for both schemes
    fps = 60.0
    t = np.arange(int(4 * fps)) / fps
    p = np.zeros((len(t), 1, 3))
    p[:, 0, 0] = 0.2 * np.cos(2 * np.pi * t)          # speed zero at t = 0, 0.5, 1, ...
    for scheme, lag in (("central", 0.0), ("forward", 0.5 / fps)):
        beats = kinematic_beats(p, fps, scheme=scheme, smooth_seconds=5 / 60)
        np.testing.assert_allclose(beats, np.arange(1, 8) * 0.5 + lag, atol=1.01 / fps)
    assert kinematic_beats(p[:2], fps, scheme="forward", smooth_seconds=0.1).size == 0


def test_jerk_forms_agree_and_measure_the_third_derivative():
    from dancegraph.motion.features import joint_jerk

    fps = 30.0
    t = np.arange(20) / fps
    p = np.zeros((20, 2, 3))
    p[:, 1, 1] = t ** 3                                # jerk 6 m/s³
    for scheme in ("iterated", "stencil"):
        j = joint_jerk(p, fps, scheme=scheme)
        assert j.shape == (17, 2)
        np.testing.assert_allclose(j[:, 1], 6.0, rtol=1e-6)
        np.testing.assert_allclose(j[:, 0], 0.0)
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 4, 3))
    np.testing.assert_allclose(joint_jerk(q, fps, scheme="iterated"),
                               joint_jerk(q, fps, scheme="stencil"), rtol=1e-9)
    assert joint_jerk(q[:3], fps, scheme="stencil").shape == (0, 4)
    with pytest.raises(ValueError, match="scheme"):
        joint_jerk(q, fps, scheme="central")


def test_each_layer_keeps_its_convention_bit_for_bit():
    """The graph's and the metrics' names give exactly the bytes of the formulas they had
    before the features moved to motion.features (so no dance, report or graph changes)."""
    from scipy.ndimage import gaussian_filter1d

    from dancegraph.graph import segment
    from dancegraph.metrics import motion as mm

    rng = np.random.default_rng(7)
    p = np.cumsum(rng.normal(scale=0.01, size=(400, 9, 3)), axis=0)
    fps = 30.0
    body = np.array([True] * 6 + [False] * 3)
    # the graph: central differences, stencil jerk
    old_speed = np.linalg.norm(np.gradient(p, axis=0) * fps, axis=-1)
    np.testing.assert_array_equal(segment.joint_speed(p, fps), old_speed)
    old_body = gaussian_filter1d(old_speed[:, body].mean(axis=1), 0.1 * fps, mode="nearest")
    np.testing.assert_array_equal(segment.body_speed(p, fps, joints=body), old_body)
    d3 = p[3:] - 3.0 * p[2:-1] + 3.0 * p[1:-2] - p[:-3]
    np.testing.assert_array_equal(segment.joint_jerk(p, fps),
                                  np.linalg.norm(d3, axis=-1) * fps ** 3)
    # the metrics: forward differences averaged before scaling, iterated jerk
    v = np.linalg.norm(np.diff(p, axis=0), axis=-1).mean(axis=1) * fps
    old_mean = np.concatenate([v[:1], v])
    np.testing.assert_array_equal(mm.mean_joint_speed(p, fps), old_mean)
    s = gaussian_filter1d(old_mean, sigma=5.0 / 60.0 * fps, mode="nearest")
    idx = np.flatnonzero((s[1:-1] < s[:-2]) & (s[1:-1] <= s[2:])) + 1
    np.testing.assert_array_equal(mm.motion_beats(p, fps), idx / fps)
    np.testing.assert_array_equal(mm.motion_beats(p, fps, smooth=0.0),
                                  (np.flatnonzero((old_mean[1:-1] < old_mean[:-2])
                                                  & (old_mean[1:-1] <= old_mean[2:])) + 1) / fps)
    np.testing.assert_array_equal(mm.joint_jerk(p, fps),
                                  np.linalg.norm(np.diff(p, n=3, axis=0) * fps ** 3, axis=-1))
