"""More motion from a library: mirrored, faster and slower, and slightly perturbed copies.

- :func:`change_speed`: the clip played ``factor`` times as fast (same frame rate, so
  ``1 / factor`` times as many frames; slerp between frames).
- :func:`rotation_noise`: a small constant rotation added to every joint's local
  rotation (random axis, angle drawn per joint), from a seeded generator.
- :func:`variant` / :func:`augment`: copy ``c`` of a library is the original clips
  (``c = 0``), mirrored (odd ``c``, :func:`dancegraph.motion.mirror.mirror`), at speed
  0.9 or 1.1 (``c // 2 % 3``), and from ``c = 6`` on with rotation noise seeded by
  ``(seed, c)``, so every copy is distinct motion (graph builds of ``k`` copies grow
  like ``k`` copies of different clips, not like exact duplicates).

Used by ``benchmarks/scale.py`` to make libraries of 1 to 64 times the CMU clips.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from ..errors import InputError
from . import quat
from .kinematics import resample, sample
from .mirror import mirror
from .skeleton import Motion

__all__ = ["change_speed", "rotation_noise", "variant", "augment", "SPEEDS", "NOISE_DEGREES"]

#: Speeds of the copies, cycled every two copies (original and mirrored).
SPEEDS = (1.0, 0.9, 1.1)
#: Standard deviation of the per-joint noise angle of copies 6 and up, degrees.
NOISE_DEGREES = 2.0


def change_speed(motion: Motion, factor: float) -> Motion:
    """``motion`` played ``factor`` times as fast, at the same frame rate.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()                     # 241 frames
    >>> change_speed(m, 0.5).n_frames, change_speed(m, 1.0) is m
    (481, True)
    """
    if not (np.isfinite(factor) and factor > 0):
        raise InputError(f"speed factor must be positive, got {factor}")
    if factor == 1.0:
        return motion
    frames = np.arange(0.0, motion.n_frames - 1 + 1e-9, float(factor))
    return sample(motion, frames).with_arrays(name=f"{motion.name}-x{factor:g}")


def rotation_noise(motion: Motion, degrees: float, rng: np.random.Generator) -> Motion:
    """Every joint's local rotation turned by a small constant rotation of its own.

    The angle of joint ``j`` is normal with standard deviation ``degrees`` about a
    uniformly random axis; the root and end sites are left alone (the travel and the
    rest offsets are unchanged).
    """
    sk = motion.skeleton
    n = sk.n_joints
    axis = rng.standard_normal((n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.deg2rad(float(degrees)) * rng.standard_normal(n)
    angle[0] = 0.0
    angle[sk.end_sites] = 0.0
    offset = quat.from_axis_angle(axis, angle)                 # [J, 4]
    rot = quat.qnormalize(quat.qmul(motion.rotations, offset[None]))
    return motion.with_arrays(rotations=rot, name=f"{motion.name}-n")


def variant(motion: Motion, copy: int, *, seed: int = 0) -> Motion:
    """Copy number ``copy`` of ``motion`` (see the module docstring); 0 is ``motion``.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()
    >>> [variant(m, c).name for c in (0, 1, 2, 11)]
    ['warmup', 'warmup-mirror', 'warmup-x0.9', 'warmup-mirror-x1.1-n11']
    """
    if copy < 0:
        raise InputError(f"copy must be >= 0, got {copy}")
    out = mirror(motion) if copy % 2 else motion
    out = change_speed(out, SPEEDS[(copy // 2) % len(SPEEDS)])
    if copy >= 2 * len(SPEEDS):
        rng = np.random.default_rng([int(seed), int(copy)])
        out = rotation_noise(out, NOISE_DEGREES, rng).with_arrays(name=f"{out.name}-n{copy}")
    return out


def augment(clips: Iterable[Motion], copies: int, *, fps: float | None = None,
            seed: int = 0) -> Iterator[Motion]:
    """``copies`` distinct copies of every clip (copy 0 is the clip itself).

    Parameters
    ----------
    clips : iterable of Motion
    copies : int
        How many times the library (>= 1).
    fps : float, optional
        Resample each clip to this rate first (then only the resampled clip is held
        while its copies are made).
    seed : int
        Seed of the rotation noise.

    Yields
    ------
    Motion
        Clip by clip, copy by copy.

    Examples
    --------
    >>> from dancegraph.examples import example_library
    >>> lib = list(augment(example_library(), 4))
    >>> len(lib), len({m.name for m in lib})
    (20, 20)
    """
    if int(copies) < 1:
        raise InputError(f"copies must be >= 1, got {copies}")
    for clip in clips:
        base = resample(clip, fps) if fps is not None else clip
        for c in range(int(copies)):
            yield variant(base, c, seed=seed)
