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
