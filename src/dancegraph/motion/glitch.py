"""Capture glitches: find them, repair the short ones, cut around the rest.

A *jump* is a frame step in which some joint moves faster than ``JUMP_FACTOR`` times the
clip's own 99th-percentile joint speed (the largest joint step of each frame, end sites
excluded). A *glitch* is a jump out followed, within ``MAX_GLITCH_SECONDS``, by a jump
back to where the motion was heading: the frames between are off the motion.

* A glitch of at most ``MAX_REPAIR_FRAMES`` (2) frames, or of at most
  ``MAX_REPAIR_SECONDS`` (1/30 s) at a high frame rate, is **repaired**: its rotations are
  slerped and its root (and any translation track) interpolated between the good frames
  on either side.
* A longer glitch, and a run of frames with NaN or infinite values, is **cut**: the good
  parts before and after become separate clips ``NAME#1``, ``NAME#2`` … whose frames
  keep the numbers of the original file (:attr:`Piece.start`).
* A jump with no return is a discontinuity; it is reported, and cut when it is more than
  twice the jump threshold (a teleport rather than a fast movement).

:func:`clean` does all of this and returns a :class:`GlitchReport`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import quat
from .kinematics import forward_kinematics
from .skeleton import Motion

__all__ = ["JUMP_FACTOR", "MAX_REPAIR_FRAMES", "MAX_GLITCH_SECONDS", "Piece", "GlitchReport",
           "find_glitches", "clean", "MAX_REPAIR_SECONDS"]

JUMP_FACTOR = 2.5
"""A frame step is a jump above this multiple of the clip's 99th-percentile speed."""
MAX_REPAIR_FRAMES = 2
"""Glitches of at most this many frames are interpolated across; longer ones are cut."""
MAX_REPAIR_SECONDS = 1.0 / 30.0
"""... or of at most this long (3 frames at 120 fps)."""
MAX_GLITCH_SECONDS = 0.5
"""A jump back later than this is not the end of a glitch."""


@dataclass(frozen=True)
class Piece:
    """A good part of a clip: frames ``start`` to ``stop`` (exclusive) of the file."""

    motion: Motion
    start: int
    stop: int


@dataclass
class GlitchReport:
    """What :func:`clean` found and did (frame numbers of the original clip).

    Attributes
    ----------
    threshold : float
        The jump threshold, metres per frame.
    repaired : list of (int, int)
        Frame ranges ``[a, b)`` interpolated across.
    cut : list of (int, int, str)
        Frame ranges removed, with the reason (``"nan"``, ``"glitch"``, ``"jump"``).
    jumps : list of (int, float)
        Every jump: the frame it lands on and its size in metres.
    pieces : list of (int, int)
        The frame ranges kept as clips.
    """

    threshold: float = float("nan")
    repaired: list[tuple[int, int]] = field(default_factory=list)
    cut: list[tuple[int, int, str]] = field(default_factory=list)
    jumps: list[tuple[int, float]] = field(default_factory=list)
    pieces: list[tuple[int, int]] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        """True when anything was repaired or cut."""
        return bool(self.repaired or self.cut)

    def to_json(self) -> dict:
        """A JSON-ready dict."""
        return {"threshold_m_per_frame": self.threshold,
                "repaired": [list(r) for r in self.repaired],
                "cut": [[a, b, why] for a, b, why in self.cut],
                "jumps": [[f, round(d, 4)] for f, d in self.jumps],
                "pieces": [list(p) for p in self.pieces]}


def _finite(motion: Motion) -> np.ndarray:
    ok = np.isfinite(motion.root_positions).all(axis=1) & \
        np.isfinite(motion.rotations).all(axis=(1, 2))
    if motion.translations is not None:
        ok &= np.isfinite(motion.translations).all(axis=(1, 2))
    return ok


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[a, b)`` runs where ``mask`` is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def find_glitches(motion: Motion) -> tuple[float, list[tuple[int, int]], list[tuple[int, int]],
                                           list[tuple[int, float]]]:
    """Glitches of a finite motion.

    Returns
    -------
    threshold : float
        Jump threshold, metres per frame.
    short : list of (int, int)
        ``[a, b)`` glitches short enough to repair (:func:`repair_frames`).
    long : list of (int, int)
        ``[a, b)`` longer glitches and teleports (to cut).
    jumps : list of (int, float)
        Each jump: the frame it lands on and its size (metres).
    """
    n = motion.n_frames
    if n < 4:
        return float("nan"), [], [], []
    keep = ~motion.skeleton.end_sites
    pos = forward_kinematics(motion)[:, keep]
    step = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=1)   # step[f-1]: f-1 -> f
    p99 = float(np.percentile(step, 99))
    thr = JUMP_FACTOR * p99
    if not thr > 0:
        return thr, [], [], []
    jumps = [int(f) + 1 for f in np.flatnonzero(step > thr)]
    sizes = [(f, float(step[f - 1])) for f in jumps]
    max_len = max(MAX_REPAIR_FRAMES, int(round(MAX_GLITCH_SECONDS * motion.fps)))
    repairable = repair_frames(motion.fps)
    short: list[tuple[int, int]] = []
    long: list[tuple[int, int]] = []
    used: set[int] = set()
    for k, a in enumerate(jumps):
        if a in used or a < 1:
            continue
        found = None
        for b1 in jumps[k + 1:]:          # the jump back lands on frame b1
            if b1 - a > max_len:
                break
            if b1 in used or b1 >= n:
                continue
            # the frames a..b1-1 are off the path from a-1 to b1
            span = b1 - a + 1
            gap = float(np.linalg.norm(pos[b1] - pos[a - 1], axis=1).max())
            if gap > 1.5 * p99 * span + 1e-12:
                continue
            t = (np.arange(a, b1) - (a - 1)) / span
            lerp = pos[a - 1][None] * (1 - t)[:, None, None] + pos[b1][None] * t[:, None, None]
            off = float(np.linalg.norm(pos[a:b1] - lerp, axis=2).max())
            if off > 0.5 * thr:
                found = b1
                break
        if found is not None:
            (short if found - a <= repairable else long).append((a, found))
            used.update((a, found))
        elif step[a - 1] > 2 * thr:
            long.append((a, a))            # a teleport: cut between a-1 and a
            used.add(a)
    return thr, short, long, sizes


def repair_frames(fps: float) -> int:
    """The longest glitch (frames) repaired at ``fps``: ``max(2, floor(fps / 30))``."""
    return max(MAX_REPAIR_FRAMES, int(math.floor(fps * MAX_REPAIR_SECONDS + 1e-9)))


def _interpolate(motion: Motion, a: int, b: int) -> Motion:
    """Frames ``a..b-1`` replaced by interpolation between frames ``a-1`` and ``b``."""
    span = b - a + 1
    t = (np.arange(a, b) - (a - 1)) / span
    rp = motion.root_positions.copy()
    rot = motion.rotations.copy()
    rp[a:b] = rp[a - 1][None] * (1 - t)[:, None] + rp[b][None] * t[:, None]
    q0 = np.broadcast_to(rot[a - 1], (b - a,) + rot.shape[1:])
    q1 = np.broadcast_to(rot[b], (b - a,) + rot.shape[1:])
    rot[a:b] = quat.qslerp(q0, q1, t[:, None])
    kw: dict = {}
    if motion.translations is not None:
        tr = motion.translations.copy()
        tr[a:b] = tr[a - 1][None] * (1 - t)[:, None, None] + tr[b][None] * t[:, None, None]
        kw["translations"] = tr
    return motion.with_arrays(rp, rot, **kw)


def clean(motion: Motion, *, min_frames: int = 2) -> tuple[list[Piece], GlitchReport]:
    """Repair short glitches and cut NaN runs and long glitches out of ``motion``.

    Parameters
    ----------
    motion : Motion
    min_frames : int
        Parts of a cut clip shorter than this are dropped (and listed in ``report.cut``);
        a clip with nothing cut is kept whatever its length.

    Returns
    -------
    pieces : list of Piece
        The good parts, ``NAME#1``, ``NAME#2`` … in order; a single good part keeps the
        name ``NAME``.
    report : GlitchReport

    Examples
    --------
    >>> pieces, report = clean(load_motion("60_08.amc", fps=60))   # doctest: +SKIP
    >>> report.repaired                                           # doctest: +SKIP
    [(430, 431)]
    """
    report = GlitchReport()
    ok = _finite(motion)
    segments = _runs(ok)
    for a, b in _runs(~ok):
        report.cut.append((a, b, "nan"))
    kept: list[tuple[int, int, Motion]] = []
    thresholds = []
    for s0, s1 in segments:
        seg = motion[s0:s1]
        thr, short, long, sizes = find_glitches(seg)
        thresholds.append(thr)
        report.jumps.extend((s0 + f, d) for f, d in sizes)
        for a, b in short:
            seg = _interpolate(seg, a, b)
            report.repaired.append((s0 + a, s0 + b))
        cuts = sorted(long)
        start = 0
        for a, b in cuts:
            if a > start:
                kept.append((s0 + start, s0 + a, seg[start:a]))
            if b > a:
                report.cut.append((s0 + a, s0 + b, "glitch"))
            else:
                report.cut.append((s0 + a, s0 + a, "jump"))
            start = max(start, b)
        if start < s1 - s0:
            kept.append((s0 + start, s1, seg[start:]))
    finite = [t for t in thresholds if np.isfinite(t)]
    report.threshold = float(max(finite)) if finite else float("nan")
    whole = len(kept) == 1 and kept[0][:2] == (0, motion.n_frames)
    good = [(a, b, m) for a, b, m in kept if whole or b - a >= min_frames]
    for a, b, _ in kept:
        if not whole and b - a < min_frames:
            report.cut.append((a, b, "too short"))
    report.cut.sort()
    report.repaired.sort()
    if len(good) == 1:     # one good part keeps the clip's name (its frames say where)
        a, b, m = good[0]
        report.pieces = [(a, b)]
        return [Piece(m.with_arrays(name=motion.name), a, b)], report
    pieces = [Piece(m.with_arrays(name=f"{motion.name}#{k}"), a, b)
              for k, (a, b, m) in enumerate(good, 1)]
    report.pieces = [(p.start, p.stop) for p in pieces]
    return pieces, report
