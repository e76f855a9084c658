"""Unit quaternions as numpy arrays, **w first**: ``q[..., 0]`` is w, ``q[..., 1:]`` is xyz.

Every function is vectorised over leading axes. Rotations act on column vectors
(``v' = q v q*``); ``qmul(a, b)`` applies ``b`` first, then ``a``. Euler orders are
written as BVH writes its channels: ``"ZXY"`` means R = Rz · Rx · Ry (intrinsic
rotations about the moving Z, then X, then Y axes).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "identity",
    "qnormalize",
    "qmul",
    "qconj",
    "qrot",
    "from_euler",
    "to_euler",
    "from_matrix",
    "to_matrix",
    "from_axis_angle",
    "qslerp",
    "qangle",
    "yaw_quat",
    "xyzw_to_wxyz",
    "wxyz_to_xyzw",
]


def identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """Identity quaternions of the given leading shape, float64 ``[..., 4]``."""
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def qnormalize(q: np.ndarray) -> np.ndarray:
    """Scale quaternions to unit length (zero quaternions become identity)."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.divide(q, n, out=np.zeros_like(q), where=n > 0)
    out[..., 0] = np.where(n[..., 0] > 0, out[..., 0], 1.0)
    return out


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (rotation ``b`` then ``a``), broadcast over leading axes.

    Examples
    --------
    >>> quarter = from_axis_angle(np.array([0.0, 1.0, 0.0]), np.pi / 2)   # about +Y
    >>> half = qmul(quarter, quarter)
    >>> qrot(half, np.array([0.0, 0.0, 1.0])).round(6) + 0.0             # +Z to -Z
    array([ 0.,  0., -1.])
    """
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.array(q, dtype=np.float64, copy=True)
    q[..., 1:] *= -1.0
    return q


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v[..., 3]`` by unit quaternions ``q[..., 4]`` (broadcast).

    Examples
    --------
    >>> q = yaw_quat(np.array([0.0, np.pi / 2]))       # two headings
    >>> qrot(q, np.array([0.0, 0.0, 1.0])).round(6) + 0.0   # +Z, then +Z turned to +X
    array([[0., 0., 1.],
           [1., 0., 0.]])
    """
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder scipy's scalar-last quaternions to w first."""
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder w-first quaternions to scipy's scalar-last layout."""
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _flat(q: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
    q = np.asarray(q, dtype=np.float64)
    return q.reshape(-1, q.shape[-1]), q.shape[:-1]


def from_euler(angles: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Quaternions from Euler angles ``[..., 3]`` in channel order ``order`` (e.g. ``"ZXY"``).

    ``angles[..., k]`` is the angle about axis ``order[k]``;
    R = R_order[0] · R_order[1] · R_order[2].
    """
    a, shape = _flat(angles)
    if a.shape[0] == 0:
        return identity(shape)
    r = Rotation.from_euler(order.upper(), a, degrees=degrees)
    return xyzw_to_wxyz(r.as_quat()).reshape(*shape, 4)


def to_euler(q: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Euler angles ``[..., 3]`` in channel order ``order`` from quaternions.

    Examples
    --------
    >>> q = from_euler(np.array([30.0, 20.0, 10.0]), "ZXY", degrees=True)
    >>> to_euler(q, "ZXY", degrees=True).round(6)
    array([30., 20., 10.])
    """
    f, shape = _flat(q)
    if f.shape[0] == 0:
        return np.zeros((*shape, 3))
    r = Rotation.from_quat(wxyz_to_xyzw(f))
    return r.as_euler(order.upper(), degrees=degrees).reshape(*shape, 3)


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Quaternions from rotation matrices ``[..., 3, 3]``."""
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    flat = m.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return identity(shape)
    return xyzw_to_wxyz(Rotation.from_matrix(flat).as_quat()).reshape(*shape, 4)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` from unit quaternions."""
    q = qnormalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions rotating by ``angle`` (radians) about unit ``axis[..., 3]``."""
    axis = np.asarray(axis, dtype=np.float64)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def qslerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation, shortest path, broadcast over leading axes.

    ``t`` broadcasts against ``q0[..., 0]``; t=0 gives q0, t=1 gives q1.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where((dot < 0)[..., None], -q1, q1)
    dot = np.abs(dot)
    dot = np.clip(dot, -1.0, 1.0)
    theta = np.arccos(dot)
    sin_t = np.sin(theta)
    small = sin_t < 1e-8
    safe = np.where(small, 1.0, sin_t)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    return qnormalize(w0[..., None] * q0 + w1[..., None] * q1)


def qangle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in radians of the rotation taking ``a`` to ``b`` (0..pi)."""
    d = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def yaw_quat(theta: np.ndarray | float) -> np.ndarray:
    """Quaternions rotating by ``theta`` radians about the vertical (+Y) axis."""
    theta = np.asarray(theta, dtype=np.float64)
    return from_axis_angle(np.broadcast_to([0.0, 1.0, 0.0], (*theta.shape, 3)), theta)
