"""Forward kinematics, resampling and the floor-plane (heading) helpers.

Everything is vectorised over frames; the only Python loop is over joints.
"""

from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import Motion

__all__ = [
    "forward_kinematics",
    "global_rotations",
    "resample",
    "sample",
    "root_yaw",
    "floor_position",
    "transform_floor",
    "concatenate",
]


def global_rotations(motion: Motion) -> np.ndarray:
    """World rotation of every joint, ``[F, J, 4]`` unit quaternions (w first)."""
    sk = motion.skeleton
    g = np.empty_like(motion.rotations)
    g[:, 0] = motion.rotations[:, 0]
    for j in range(1, sk.n_joints):
        g[:, j] = quat.qmul(g[:, sk.parents[j]], motion.rotations[:, j])
    return g


def forward_kinematics(motion: Motion, *, return_rotations: bool = False
                       ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Global joint positions of every frame.

    Parameters
    ----------
    motion : Motion
    return_rotations : bool
        Also return the global rotations ``[F, J, 4]``.

    Returns
    -------
    positions : ndarray of float64, shape (F, J, 3)
        World positions in metres, Y up.
    rotations : ndarray of float64, shape (F, J, 4)
        Only with ``return_rotations``: world rotations, unit quaternions, w first.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()
    >>> pos = forward_kinematics(m)
    >>> pos.shape
    (241, 20, 3)
    >>> toe = m.skeleton.index("left_toe")
    >>> round(float(pos[:, toe, 1].min()), 6)            # on the floor
    0.0
    """
    sk = motion.skeleton
    f, j_count = motion.n_frames, sk.n_joints
    pos = np.empty((f, j_count, 3))
    g = np.empty_like(motion.rotations)
    pos[:, 0] = motion.root_positions
    g[:, 0] = motion.rotations[:, 0]
    parents = sk.parents
    track = {j: k for k, j in enumerate(motion.translation_joints)}
    for j in range(1, j_count):
        p = parents[j]
        g[:, j] = quat.qmul(g[:, p], motion.rotations[:, j])
        k = track.get(j)
        off = sk.offsets[j] if k is None else motion.translations[:, k]  # type: ignore[index]
        pos[:, j] = pos[:, p] + quat.qrot(g[:, p], off)
    if return_rotations:
        return pos, g
    return pos


def _sample_times(n_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    duration = n_frames / fps_in
    n_out = max(1, int(round(duration * fps_out)))
    return np.arange(n_out) * (fps_in / fps_out)


def sample(motion: Motion, frames: np.ndarray) -> np.ndarray | Motion:
    """Motion at fractional frame indices ``frames`` (slerp rotations, lerp positions).

    Parameters
    ----------
    motion : Motion
    frames : array_like of float, shape (N,)
        Fractional frame indices into ``motion`` (frame ``i`` is at ``i / fps`` s);
        clamped to ``[0, n_frames - 1]``.

    Returns
    -------
    Motion
        ``N`` frames; keeps ``motion.fps``, skeleton and name; a translation track
        is linearly interpolated like the root.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()
    >>> half = sample(m, np.arange(0, m.n_frames - 1, 0.5))    # twice the frames
    >>> half.n_frames, half.fps
    (480, 30.0)
    >>> bool(np.allclose(half.root_positions[::2], m.root_positions[:-1]))
    True
    """
    t = np.clip(np.asarray(frames, dtype=np.float64), 0, motion.n_frames - 1)
    i0 = np.floor(t).astype(np.int64)
    i1 = np.minimum(i0 + 1, motion.n_frames - 1)
    a = t - i0
    rp = motion.root_positions[i0] * (1 - a)[:, None] + motion.root_positions[i1] * a[:, None]
    rot = quat.qslerp(motion.rotations[i0], motion.rotations[i1], a[:, None])
    if motion.translations is None:
        return motion.with_arrays(rp, rot)
    tr = (motion.translations[i0] * (1 - a)[:, None, None]
          + motion.translations[i1] * a[:, None, None])
    return motion.with_arrays(rp, rot, translations=tr)


def resample(motion: Motion, fps: float) -> Motion:
    """Resample to ``fps`` frames per second, keeping the duration.

    The output has ``round(n_frames * fps / motion.fps)`` frames; frame k is taken at
    time ``k / fps``. Rotations are slerped, positions linearly interpolated.

    Parameters
    ----------
    motion : Motion
    fps : float
        Target frame rate, frames per second (> 0).

    Returns
    -------
    Motion
        At ``fps``; ``motion`` itself when the rate is already ``fps``.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()                 # 241 frames at 30 fps
    >>> resample(m, 60).n_frames, resample(m, 15).n_frames
    (482, 120)
    >>> resample(m, 30) is m
    True
    """
    if fps <= 0:
        raise ValueError("fps must be positive")
    if abs(fps - motion.fps) < 1e-9:
        return motion
    t = _sample_times(motion.n_frames, motion.fps, fps)
    out = sample(motion, t)
    return out.with_arrays(fps=float(fps))


def _forward_dir(g_root: np.ndarray) -> np.ndarray:
    # The root's local +Z axis, projected on the floor.
    fwd = quat.qrot(g_root, np.array([0.0, 0.0, 1.0]))
    return fwd


def root_yaw(motion: Motion) -> np.ndarray:
    """Heading of the root per frame, radians about +Y (0 = facing +Z, atan2(x, z)).

    The heading is the root's local +Z axis projected onto the floor.
    """
    fwd = _forward_dir(motion.rotations[:, 0])
    return np.arctan2(fwd[:, 0], fwd[:, 2])


def floor_position(motion: Motion) -> np.ndarray:
    """Root position on the floor per frame, ``[F, 2]`` as (x, z) in metres."""
    return motion.root_positions[:, [0, 2]].copy()


def transform_floor(motion: Motion, theta: float, x0: float, z0: float) -> Motion:
    """Rotate the motion by ``theta`` about the vertical axis through the origin,
    then translate it by ``(x0, 0, z0)``.

    This is the transformation ``T_{θ,x0,z0}`` of the motion-graph alignment.

    Parameters
    ----------
    motion : Motion
    theta : float
        Rotation about +Y, radians (right-handed: θ = π/2 turns +Z into +X).
    x0, z0 : float
        Floor translation, metres.

    Returns
    -------
    Motion
        The root path and root rotation transformed; other joints unchanged.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()
    >>> turned = transform_floor(m, np.pi / 2, 1.0, 0.0)
    >>> float(np.degrees(root_yaw(turned)[0]).round(1))     # was facing +Z (0 degrees)
    90.0
    >>> turned.root_positions[0].round(3).tolist()
    [1.0, 0.885, 0.002]
    """
    q = quat.yaw_quat(np.float64(theta))
    rp = quat.qrot(q, motion.root_positions) + np.array([x0, 0.0, z0])
    rot = motion.rotations.copy()
    rot[:, 0] = quat.qmul(q, rot[:, 0])
    return motion.with_arrays(rp, rot)


def concatenate(motions: list[Motion]) -> Motion:
    """Join motions of one skeleton and fps end to end (no alignment)."""
    if not motions:
        raise ValueError("nothing to concatenate")
    first = motions[0]
    if any(m.translation_joints != first.translation_joints for m in motions):
        raise ValueError("concatenate: the motions have different translation tracks")
    tr = (np.concatenate([m.translations for m in motions])  # type: ignore[misc]
          if first.translation_joints else None)
    return first.with_arrays(
        np.concatenate([m.root_positions for m in motions]),
        np.concatenate([m.rotations for m in motions]),
        translations=tr,
    )
