"""Transition blending: the blend weights, the blend itself, its rejection test, refinement.

Transition semantics (Kovar et al. 2002): a transition leaves segment A at its end node
``e`` and enters segment B at its start node ``s``. Over ``k`` frames it blends A's
natural continuation (A's clip frames ``e .. e+k-1``) with B's lead-in (B's clip frames
``s-k .. s-1``, aligned by ``T(θ, x0, z0)`` into A's coordinates): joint rotations are
slerped and the root position (and any joint's translation track) interpolated with
the ease-in/out weight
``β(i) = 3u² − 2u³``, ``u = (i+1)/k`` (β = 1 on the last frame, which is B's lead-in
frame ``s-1`` aligned). The played order is A, transition (k frames, a tiny action, in A's
coordinates), B. The node distance compares exactly those two windows.

Optional refinement (``refine=r``, as Kovar takes local minima of the frame distance):
the blend may start up to ``r`` frames after A's end node (those frames of A are played
first, unblended) and end up to ``r`` frames before B's start node (B's remaining lead-in
frames follow, aligned), at the shift with the smallest window distance; the transition
segment then has ``k + pre + post`` frames. Nodes and regular segments do not move.

Foot plants (``plant_feet``, a build parameter, off by default; Kovar, Gleicher &
Pighin's blending with constraints, Kovar, Schreiner & Gleicher's footskate cleanup): a
leg in contact through the whole blend in both windows
(:func:`dancegraph.motion.contacts.foot_contacts` of the clips) and down for
:data:`PLANT_HOLD` (0.5 s) before and after it is *planted
through*. The best-fit alignment seldom puts that foot's two positions on one spot, so
the linear root blend slides it from A's spot to B's (up to ~15 cm in a third of a
second). :func:`plant_shift` finds that displacement ``d`` (horizontal, weighted by the
blend weight's increments ``β(i) − β(i−1)``, which drive the slide; the mean over the
planted legs) and the transition's alignment becomes ``T(θ, x0 − dx, z0 − dz)``. Blending
A with B so placed is the linear root blend offset by ``−β(i)·d``: the planted foot stays
put, the body carries the difference, and B (its lead-in frames after a refined blend and
every segment after it: the stored edge transform is the shifted one) continues from
where the body is. The window distance (so the threshold and the refinement's choice)
stays that of the best-fit alignment: it measures how alike the two poses are; the shift
only decides where B is put down.

Why only feet held that long: the shift moves the whole body, which moves the dance's
kinematic beats (measured on the same searched paths: shifting every foot in contact on
both sides costs ~0.02 of Beat Align Score). Foot locking pins a short contact run to one
point by itself; what a local lock cannot undo is the glide that blends add to the long
runs of calm dances, and those are the runs held through a blend and 0.5 s either side.
Why off by default: even so, on the fastest shared song (boogi_marabi, 150 bpm) the dance's
Beat Align Score against its beats falls relative to a control grid (ratio 1.55 → 1.42 over
seeds 0–14, lower on 12 of 15), which breaks issue 12's end-to-end target there
(BENCHMARKS.md, ``### Blends that keep planted feet still``).

A blend is rejected when its largest per-frame joint step exceeds twice the largest of
its two source windows plus 2 cm (slerping nearly opposite joint rotations can swing a
limb through the body in one frame although the joint positions matched).

:func:`dancegraph.graph.build.build_graph` uses these on every candidate transition at
once; :meth:`dancegraph.graph.model.MotionGraph.segment_motion` replays one blend.

References
----------
.. [1] L. Kovar, M. Gleicher, F. Pighin, "Motion graphs", ACM Trans. Graphics
   (SIGGRAPH) 21(3), 2002
   (transitions, blending, local minima; blending with constraints).
.. [2] L. Kovar, J. Schreiner, M. Gleicher, "Footskate cleanup for motion capture
   editing", Proc. ACM SIGGRAPH/Eurographics Symposium on Computer Animation, 2002.
"""

from __future__ import annotations

import numpy as np

from ..motion import quat
from ..motion.contacts import Leg
from . import distance as dist

__all__ = ["blend_weights", "plant_shift", "foot_points", "hold_frames", "PLANT_HOLD"]


def blend_weights(k: int) -> np.ndarray:
    """Ease-in/out weight of the target, ``β(i) = 3u² − 2u³`` with ``u = (i+1)/k``."""
    u = (np.arange(k) + 1.0) / k
    return 3 * u * u - 2 * u ** 3


def foot_points(legs: list[Leg]) -> np.ndarray:
    """The foot points of ``legs`` as ``[L, 2]`` joint indices: ankle, ball (-1: none)."""
    return np.array([[leg.ankle, leg.toe] for leg in legs], dtype=np.int64).reshape(-1, 2)


PLANT_HOLD = 0.5
"""Seconds a foot must stay down before and after a blend for the blend to keep it put."""


def plant_shift(positions: np.ndarray, contacts: np.ndarray, feet: np.ndarray,
                a0: np.ndarray, b0: np.ndarray, theta: np.ndarray, x0: np.ndarray,
                z0: np.ndarray, k: int, *, clips: np.ndarray | None = None,
                hold: int = 0) -> np.ndarray:
    """The horizontal displacement ``d`` of the feet planted through ``T`` blends.

    Frame ``i`` of a blend takes A's frame ``a0+i`` and B's frame ``b0+i`` (aligned by
    ``T(θ, x0, z0)``). A leg is *planted through* the blend when one of its foot points
    is in contact on both frames, on every blended frame, and the leg is down (either
    point in contact) on the ``hold`` frames of A before the blend and on the ``hold``
    frames of B after it. Its displacement on a frame is the mean over its points in
    contact on both of (aligned B position − A position); ``d`` is the mean over the
    planted legs of their displacements weighted by ``β(i) − β(i−1)`` (which sum to 1):
    the least-squares shift cancelling the slide ``(β(i) − β(i−1))·(pB − pA)`` the
    linear root blend gives the foot. The caller aligns B by ``T(θ, x0 − d_x, z0 − d_z)``
    (see the module docstring).

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions of the concatenated clip frames.
    contacts : ndarray of bool, shape (F, L, 2)
        Their foot contacts (:func:`dancegraph.motion.contacts.foot_contacts`, per clip).
    feet : ndarray of int, shape (L, 2)
        :func:`foot_points` of the legs (joint indices into ``positions``).
    a0, b0, theta, x0, z0 : ndarray, shape (T,)
    k : int
    clips : ndarray of int, shape (F,), optional
        Each frame's clip: the ``hold`` frames must lie in A's (B's) clip. Default: one
        clip.
    hold : int
        Frames (``>= 0``) the leg must be down before and after the blend.

    Returns
    -------
    ndarray, shape (T, 2)
        ``(d_x, d_z)`` in metres (zeros where no leg is planted through).

    Examples
    --------
    A foot standing at x = 0 in A and at x = 0.1 in B (after the alignment): the whole
    0.1 m is the shift.

    >>> pos = np.zeros((20, 2, 3)); pos[10:, 1, 0] = 0.1
    >>> con = np.ones((20, 1, 2), bool)
    >>> plant_shift(pos, con, np.array([[1, -1]]), np.array([0]), np.array([10]),
    ...             np.zeros(1), np.zeros(1), np.zeros(1), 10).round(6).tolist()
    [[0.1, 0.0]]
    """
    n_tr = len(a0)
    out = np.zeros((n_tr, 2))
    feet = np.asarray(feet, dtype=np.int64).reshape(-1, 2)
    n_legs = len(feet)
    if not n_tr or not n_legs:
        return out
    a0, b0 = np.asarray(a0, dtype=np.int64), np.asarray(b0, dtype=np.int64)
    idx = np.arange(k)
    ia, ib = a0[:, None] + idx, b0[:, None] + idx                # [T, k]
    cols = feet.ravel()
    have = cols >= 0
    jj = np.where(have, cols, 0)
    pa = np.asarray(positions[ia[..., None], jj], dtype=np.float64)[..., [0, 2]]  # [T,k,P,2]
    pb = np.asarray(positions[ib[..., None], jj], dtype=np.float64)[..., [0, 2]]
    c, s = np.cos(theta)[:, None, None], np.sin(theta)[:, None, None]
    bx = c * pb[..., 0] + s * pb[..., 1] + np.asarray(x0)[:, None, None]
    bz = -s * pb[..., 0] + c * pb[..., 1] + np.asarray(z0)[:, None, None]
    delta = (np.stack([bx, bz], axis=-1) - pa).reshape(n_tr, k, n_legs, 2, 2)
    n_f = len(contacts)
    flat = np.asarray(contacts, dtype=bool).reshape(n_f, -1)
    both = (flat[ia] & flat[ib] & have).reshape(n_tr, k, n_legs, 2)
    n_pts = both.sum(axis=-1)                                    # [T, k, L]
    leg_d = (delta * both[..., None]).sum(axis=3) / np.maximum(n_pts, 1)[..., None]
    planted = (n_pts > 0).all(axis=1)                            # [T, L]
    if hold > 0:
        down = flat.reshape(n_f, n_legs, 2).any(axis=-1)         # [F, L]
        clip = np.zeros(n_f, np.int64) if clips is None else np.asarray(clips)
        for first, side in ((a0 - hold, a0), (b0 + k, b0)):
            fr = first[:, None] + np.arange(hold)                # [T, hold]
            inside = (fr >= 0) & (fr < n_f)
            fr = np.clip(fr, 0, n_f - 1)
            same = inside & (clip[fr] == clip[side][:, None])
            planted &= (down[fr] & same[..., None]).all(axis=1)
    beta = blend_weights(k)
    w = np.diff(np.concatenate([[0.0], beta]))                   # sums to 1
    leg_shift = (leg_d * w[None, :, None, None]).sum(axis=1)     # [T, L, 2]
    n_planted = planted.sum(axis=1)
    out = (leg_shift * planted[..., None]).sum(axis=1) / np.maximum(n_planted, 1)[:, None]
    return out


def hold_frames(fps: float) -> int:
    """:data:`PLANT_HOLD` in frames at ``fps``.

    Examples
    --------
    >>> hold_frames(30.0)
    15
    """
    return int(round(PLANT_HOLD * fps))


def _blend(root: np.ndarray, rot: np.ndarray, a0: np.ndarray, b0: np.ndarray,
           theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, k: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """Blend ``T`` transitions at once: frames ``a0+i`` with aligned frames ``b0+i``.

    ``a0``/``b0`` index the concatenated frame arrays. Returns root ``[T, k, 3]`` and
    rotations ``[T, k, J, 4]``.
    """
    idx = np.arange(k)
    ia = np.asarray(a0)[:, None] + idx
    ib = np.asarray(b0)[:, None] + idx
    q = quat.yaw_quat(np.asarray(theta, dtype=np.float64))[:, None]       # [T, 1, 4]
    ra, rb = root[ia], quat.qrot(q, root[ib])
    rb[..., 0] += np.asarray(x0)[:, None]
    rb[..., 2] += np.asarray(z0)[:, None]
    qa, qb = rot[ia], rot[ib].copy()
    qb[:, :, 0] = quat.qmul(q, qb[:, :, 0])
    beta = blend_weights(k)
    rp = ra * (1 - beta)[None, :, None] + rb * beta[None, :, None]
    rq = quat.qslerp(qa, qb, np.broadcast_to(beta[None, :, None], qa.shape[:3]))
    return rp, rq


def _blend_tracks(tracks: np.ndarray, a0: np.ndarray, b0: np.ndarray, k: int) -> np.ndarray:
    """The translation tracks (``[F, K, 3]``, local offsets of non-root joints) of ``T``
    blends, ``[T, k, K, 3]``: interpolated linearly with the blend weight, like the root
    (a joint's local offset is in its parent's frame, so the floor transform leaves it)."""
    idx = np.arange(k)
    ta = tracks[np.asarray(a0)[:, None] + idx]
    tb = tracks[np.asarray(b0)[:, None] + idx]
    beta = blend_weights(k)[None, :, None, None]
    return ta * (1 - beta) + tb * beta


def _smooth_blends(pos: np.ndarray, bpos: np.ndarray, a0: np.ndarray, b0: np.ndarray,
                   theta: np.ndarray, x0: np.ndarray, z0: np.ndarray, k: int,
                   factor: float = 2.0, slack: float = 0.02) -> np.ndarray:
    """Which blends move no faster than their sources (a rejection test).

    Slerping two poses whose joint rotations are nearly opposite can swing a limb
    through the body in one frame, although the joint positions of the two windows are
    close. A blend is kept when its largest per-frame joint step, including the steps
    in from A's previous frame and out to B's next frame, is at most ``factor`` times
    the largest step of A's continuation and B's lead-in plus ``slack`` metres.
    """
    n_tr = len(a0)
    idx = np.arange(-1, k)
    pa = pos[a0[:, None] + idx]                                 # A frames a0-1 .. a0+k-1
    pb = pos[b0[:, None] + np.arange(k + 1)]                    # B frames b0 .. b0+k
    natural = np.maximum(np.linalg.norm(np.diff(pa, axis=1), axis=-1).max(axis=(1, 2)),
                         np.linalg.norm(np.diff(pb, axis=1), axis=-1).max(axis=(1, 2)))
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    nxt = pos[b0 + k]                                           # B's next frame, aligned
    nxt_al = np.stack([c * nxt[..., 0] + s * nxt[..., 2] + x0[:, None], nxt[..., 1],
                       -s * nxt[..., 0] + c * nxt[..., 2] + z0[:, None]], axis=-1)
    seq = np.concatenate([pa[:, :1], bpos, nxt_al[:, None]], axis=1)
    blend_step = np.linalg.norm(np.diff(seq, axis=1), axis=-1).reshape(n_tr, -1).max(axis=1)
    return blend_step <= factor * natural + slack


def _refine(pos: np.ndarray, ends: np.ndarray, starts: np.ndarray, k: int, r: int,
            jw: np.ndarray, d: np.ndarray, theta: np.ndarray, x0: np.ndarray, z0: np.ndarray):
    """Kovar's refinement: move each transition up to ``r`` frames off its nodes.

    The blend may start ``pre`` ∈ [0, r] frames after A's end node (A plays those frames
    itself first) and end ``post`` ∈ [0, r] frames before B's start node (B's lead-in
    frames ``s-post .. s-1`` follow it, aligned), whichever of the ``(r+1)²`` shifts has
    the smallest window distance. Shifting only that way keeps every segment intact.
    """
    pre = np.zeros(len(ends), np.int64)
    post = np.zeros(len(ends), np.int64)
    d, theta, x0, z0 = d.copy(), theta.copy(), x0.copy(), z0.copy()
    for da in range(r + 1):
        wa = dist.prepare_windows(dist.node_windows(pos, ends + da, k, "after"), jw)
        for db in range(r + 1):
            if da == 0 and db == 0:
                continue
            wb = dist.prepare_windows(dist.node_windows(pos, starts - db, k, "before"), jw)
            idx = np.arange(len(ends))
            dd, th, xx, zz = dist.align_pairs(wa, wb, idx, idx)
            better = dd < d
            pre[better], post[better] = da, db
            d[better], theta[better], x0[better], z0[better] = (
                dd[better], th[better], xx[better], zz[better])
    return pre, post, d, theta, x0, z0
