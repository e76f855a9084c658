"""Foot locking with analytic two-bone IK.

* :func:`two_bone_ik` -- move an ankle to a target by hip and knee rotations;
* :func:`foot_lock` -- pin each foot contact run to the floor;
* :func:`foot_lock_range` -- the same, solved again only around an edit;
* :func:`slide_targets` -- the ankle targets pinning each contact frame;
* :func:`lock_reach` -- how far around a frame its locked pose looks.

Contacts and legs come from :mod:`dancegraph.motion.contacts` (re-exported here).
Foot locking moves the contact point of each contact frame (the ball and the ankle,
weighed by their contacts nearby) to its mean horizontal position over the frames of its
run inside the frame's own floor window (±1 s, :func:`slide_targets`): a neighbour is
down when it is near the lowest height over what both frames' floor windows cover (the
part of the neighbour's own local floor the frame sees) and slow, so one window finds the
floor and bounds the run, and a lock point depends only on the frames within that second
(:func:`lock_reach`: the window, the short-run filter's 2 frames and the easing). A run up
to the window's half-width is pinned to one point, a longer one glides slowly with the
foot's drift. The correction is eased out over ``blend`` seconds (default 0.2 s,
smoothstep) beside the run, and the legs are solved by two-bone IK (hip and knee
rotations; the foot keeps its world orientation), so the toes follow the ankle rigidly.
"""

from __future__ import annotations

import numpy as np

from ..motion import quat
from ..motion.contacts import (
    HEIGHT_TOL,
    SPEED_TOL,
    FootWindows,
    Leg,
    contact_reach,
    contact_runs,
    find_legs,
    floor_radius,
    foot_contacts,
    foot_windows,
)
from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion

__all__ = [
    "Leg",
    "find_legs",
    "foot_contacts",
    "foot_windows",
    "FootWindows",
    "contact_runs",
    "two_bone_ik",
    "foot_lock",
    "foot_lock_range",
    "lock_reach",
    "lock_half",
    "lock_frames",
    "slide_targets",
    "POINT_SHARPNESS",
    "FLOOR_WINDOW",
    "HEIGHT_TOL",
    "SPEED_TOL",
]


def two_bone_ik(motion: Motion, leg: Leg, targets: np.ndarray, frames: np.ndarray,
                positions: np.ndarray | None = None,
                grotations: np.ndarray | None = None) -> Motion:
    """Move the ankle of ``leg`` to ``targets`` on ``frames`` by two-bone IK.

    The knee bends about the leg's own bend axis to give the hip–ankle distance
    asked for (clamped to 0.1 %..99.9 % of the leg's reach), then the hip swings
    the whole leg by the smallest rotation that points it at the target, so the
    knee stays in its plane as far as possible. The foot keeps its world
    orientation (its local rotation is corrected), so the toes move rigidly with
    the ankle. Bone lengths are unchanged; other joints are untouched.

    Parameters
    ----------
    motion : Motion
    leg : Leg
    targets : ndarray, shape (n, 3)
        Desired world ankle positions (metres) on ``frames``.
    frames : ndarray of int, shape (n,)
    positions, grotations : ndarray, optional
        ``forward_kinematics(motion, return_rotations=True)``, if already computed.

    Returns
    -------
    Motion
        A copy with new local rotations for the hip, knee and ankle joints.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()
    >>> leg = find_legs(m.skeleton)[0]
    >>> target = forward_kinematics(m)[0, leg.ankle] + [0.0, 0.05, 0.05]   # 5 cm up and on
    >>> m2 = two_bone_ik(m, leg, target[None], np.array([0]))
    >>> bool(np.abs(forward_kinematics(m2)[0, leg.ankle] - target).max() < 1e-9)
    True
    """
    frames = np.asarray(frames, dtype=np.int64)
    if len(frames) == 0:
        return motion
    if positions is None or grotations is None:
        positions, grotations = forward_kinematics(motion, return_rotations=True)
    sk = motion.skeleton
    a = positions[frames, leg.hip]
    b = positions[frames, leg.knee]
    c = positions[frames, leg.ankle]
    t = np.asarray(targets, dtype=np.float64)
    ga = grotations[frames, leg.hip]
    gb = grotations[frames, leg.knee]
    gc = grotations[frames, leg.ankle]
    parent_a = sk.parents[leg.hip]
    gpa = grotations[frames, parent_a] if parent_a >= 0 else quat.identity((len(frames),))

    lab = np.linalg.norm(b - a, axis=-1)
    lcb = np.linalg.norm(c - b, axis=-1)
    reach = lab + lcb
    lat = np.clip(np.linalg.norm(t - a, axis=-1), 1e-3 * reach + np.abs(lab - lcb),
                  0.999 * reach)

    def _unit(v: np.ndarray) -> np.ndarray:
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / np.maximum(n, 1e-12)

    u_ba = _unit(a - b)
    u_bc = _unit(c - b)
    cos0 = np.clip(np.sum(u_ba * u_bc, axis=-1), -1.0, 1.0)
    ang0 = np.arccos(cos0)
    cos1 = np.clip((lab ** 2 + lcb ** 2 - lat ** 2) / np.maximum(2 * lab * lcb, 1e-12), -1, 1)
    ang1 = np.arccos(cos1)
    axis = np.cross(u_ba, u_bc)
    n_axis = np.linalg.norm(axis, axis=-1)
    # Straight leg: bend about the knee's own local x axis (the usual knee hinge).
    fallback = quat.qrot(gb, np.array([1.0, 0.0, 0.0]))
    axis = np.where((n_axis > 1e-6)[:, None], axis / np.maximum(n_axis, 1e-12)[:, None],
                    fallback)
    r_knee = quat.from_axis_angle(axis, ang1 - ang0)
    c1 = b + quat.qrot(r_knee, c - b)
    # Swing the leg about the hip so that the ankle points at the target.
    d0 = _unit(c1 - a)
    d1 = _unit(t - a)
    cross = np.cross(d0, d1)
    sin_s = np.linalg.norm(cross, axis=-1)
    cos_s = np.sum(d0 * d1, axis=-1)
    swing_axis = np.where((sin_s > 1e-9)[:, None], cross / np.maximum(sin_s, 1e-12)[:, None],
                          axis)
    r_hip = quat.from_axis_angle(swing_axis, np.arctan2(sin_s, cos_s))

    ga_new = quat.qmul(r_hip, ga)
    gb_new = quat.qmul(r_hip, quat.qmul(r_knee, gb))
    rot = motion.rotations.copy()
    rot[frames, leg.hip] = quat.qnormalize(quat.qmul(quat.qconj(gpa), ga_new))
    rot[frames, leg.knee] = quat.qnormalize(quat.qmul(quat.qconj(ga_new), gb_new))
    rot[frames, leg.ankle] = quat.qnormalize(quat.qmul(quat.qconj(gb_new), gc))
    return motion.with_arrays(rotations=rot)


#: Seconds each side of a frame that its local floor covers, and so its lock window (one
#: window serves both: :func:`slide_targets`).
FLOOR_WINDOW = 1.0


def lock_frames(fps: float, *, floor_window: float = FLOOR_WINDOW, blend: float = 0.2) -> int:
    """How far (frames) foot locking looks: the locked pose at a frame depends only on the
    unlocked frames at most this many frames away (:func:`lock_reach` in seconds).

    A contact frame's target depends on the frames of its own floor window
    (:func:`~dancegraph.motion.contacts.floor_radius` frames each side: the heights; the
    speeds one frame more) and on its own contact, which looks 2 frames further (the
    short-run filter, :func:`~dancegraph.motion.contacts.contact_reach`); a frame eased
    beside a run (``blend`` seconds) takes the correction of the run's edge frame.

    Examples
    --------
    >>> lock_frames(30.0)
    38
    """
    ramp = max(1, int(round(blend * fps)))
    radius = floor_radius(fps, floor_window)
    return ramp + max(contact_reach(fps, floor_window=floor_window), radius + 1)


def lock_reach(fps: float, *, floor_window: float = FLOOR_WINDOW, blend: float = 0.2) -> float:
    """How far (s) foot locking looks: the locked pose at a frame depends only on the
    unlocked frames within this many seconds of it: the floor window, the easing and the
    short-run filter's 2 frames (:func:`lock_frames`).

    Examples
    --------
    >>> round(lock_reach(30.0), 4)
    1.2667
    """
    return lock_frames(fps, floor_window=floor_window, blend=blend) / float(fps)


def lock_half(fps: float, floor_window: float = FLOOR_WINDOW) -> int:
    """Half-width (frames) of the window a locked frame's foot target averages over
    (:func:`slide_targets`): the frame's floor window.

    Examples
    --------
    >>> lock_half(30.0)
    30
    """
    return floor_radius(fps, floor_window)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


#: How sharply the lock point leans to the ball or the ankle: the share of ball contacts
#: in a frame's window, moved away from one half by this factor and clipped to 0..1, weighs
#: the ball's correction against the ankle's (1: the plain share; a hard choice jumps).
POINT_SHARPNESS = 2.0


def slide_targets(positions: np.ndarray, contacts: np.ndarray, li: int, leg: Leg,
                  ramp: int, half: int,
                  windows: FootWindows | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ankle targets that pin leg ``li``'s contact runs to the floor, frame by frame.

    On a contact frame the foot point is moved to its mean horizontal position over the
    frames of its run within ``half`` frames of it: with ``windows``
    (:func:`~dancegraph.motion.contacts.foot_windows`), the neighbours that are down as
    judged inside the frame's own floor window (:meth:`FootWindows.judged`: against the
    lowest height over what both frames' windows cover), contiguous with it (so the window
    that finds the floor also bounds the run); without, the frames of its run in ``contacts``
    (for hand-made contacts). A run up to ``half + 1`` frames long is pinned to one point
    (its mean), a longer one follows a slow glide whose total is the foot's drift less
    what the window absorbs, with no step anywhere. The point is the ball and the ankle
    weighed by the share of their contacts in the same window (:data:`POINT_SHARPNESS`).
    Beside a run the correction of its edge frame is eased out over ``ramp`` frames
    (smoothstep); where two runs' easings overlap they are averaged by weight. Each
    frame's window is summed in a fixed order, so a frame's target depends on the frames
    within ``half + ramp`` of it only (and on ``contacts`` within ``ramp``), to the bit.

    Returns
    -------
    frames : ndarray of int
    targets : ndarray, shape (len(frames), 3)
        World ankle positions for :func:`two_bone_ik`.
    """
    f = len(positions)
    ankle = positions[:, leg.ankle]
    toe = positions[:, leg.toe] if leg.toe >= 0 else ankle
    mask = contacts[:, li, :].any(axis=1)
    pa, pt = ankle[:, [0, 2]], toe[:, [0, 2]]
    ar = np.arange(f)

    def shifted(x: np.ndarray, k: int, fill) -> np.ndarray:
        out = np.full_like(x, fill)
        if abs(k) >= f:
            return out
        if k >= 0:
            out[:f - k] = x[k:]
        else:
            out[-k:] = x[:f + k]
        return out

    def down(k: int) -> tuple[np.ndarray, np.ndarray]:
        """Ankle and ball of frame t + k down, for each frame t (its run's test)."""
        if windows is not None:
            j = windows.judged(k)[:, li, :]
            return j[:, 0], (j[:, 1] if leg.toe >= 0 else np.zeros(f, bool))
        a = shifted(contacts[:, li, 0], k, False)
        t = shifted(contacts[:, li, 1], k, False) if leg.toe >= 0 else np.zeros(f, bool)
        return a, t

    # member[k][t]: frame t + k lies in t's run (every frame between them is down).
    member, dn = {0: mask}, {0: tuple(d & mask for d in down(0))}
    for sign in (1, -1):
        run = mask
        for k in range(1, half + 1):
            da, dt = down(sign * k)
            run = run & (da | dt)
            member[sign * k], dn[sign * k] = run, (da, dt)
    # Each frame's window summed in one fixed order (k = -half .. half).
    sa, st = np.zeros((f, 2)), np.zeros((f, 2))
    n, na, nt = np.zeros(f, np.int64), np.zeros(f, np.int64), np.zeros(f, np.int64)
    for k in range(-half, half + 1):
        m = member[k]
        da, dt = dn[k]
        idx = np.clip(ar + k, 0, f - 1)
        sa += np.where(m[:, None], pa[idx], 0.0)
        st += np.where(m[:, None], pt[idx], 0.0)
        n += m
        na += m & da
        nt += m & dt
    cnt = np.maximum(n, 1)[:, None]
    share = nt / np.maximum(na + nt, 1)
    a = np.clip(0.5 + POINT_SHARPNESS * (share - 0.5), 0.0, 1.0)[:, None]
    core = a * (st / cnt - pt) + (1.0 - a) * (sa / cnt - pa)
    delta = np.where(mask[:, None], core, 0.0)
    weight = mask.astype(np.float64)
    # Easing beside the runs: frame t - k after a run's last frame t (ease out) and t + k
    # before a run's first frame (ease in), no contact between.
    for sign in (1, -1):
        gap = ~mask
        for k in range(1, ramp + 1):
            edge = shifted(mask, -sign * k, False) & gap
            w = float(_smoothstep(np.array((ramp + 1 - k) / (ramp + 1))))
            src = np.clip(ar - sign * k, 0, f - 1)
            delta[edge] += w * core[src[edge]]
            weight[edge] += w
            gap = gap & ~shifted(mask, -sign * k, False)
    over = weight > 1
    delta[over] /= weight[over][:, None]
    frames = np.flatnonzero(weight > 0)
    target = ankle[frames].copy()
    target[:, [0, 2]] += delta[frames]
    return frames, target


def foot_lock(motion: Motion, *, legs: list[Leg] | None = None,
              contacts: np.ndarray | None = None, blend: float = 0.2,
              positions: np.ndarray | None = None, grotations: np.ndarray | None = None,
              windows: FootWindows | None = None,
              **contact_params: float) -> tuple[Motion, np.ndarray]:
    """Remove foot sliding during contacts with two-bone IK, blended in and out.

    Parameters
    ----------
    motion : Motion
    legs : list of Leg, optional
        Default: :func:`find_legs` of the motion's skeleton.
    contacts : ndarray of bool, shape (F, len(legs), 2), optional
        Default: :func:`foot_contacts` of the motion (with ``windows``).
    blend : float
        Seconds over which the correction eases in before and out after each run.
    positions, grotations : ndarray, optional
        ``forward_kinematics(motion, return_rotations=True)``, if already computed.
    windows : FootWindows, optional
        :func:`foot_windows` of the motion, which judge each frame's run inside its floor
        window (:func:`slide_targets`). Found with the contacts when ``contacts`` is not
        given; with given ``contacts`` and no ``windows`` the runs are those of
        ``contacts`` (hand-made contacts).
    **contact_params
        Passed to :func:`foot_windows` and :func:`foot_contacts` (``floor_window``
        also sets the lock window).

    Returns
    -------
    motion : Motion
        The locked motion (same frames, skeleton and root path).
    contacts : ndarray of bool
        The contacts used (detected on the input motion).

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> from dancegraph.metrics.motion import foot_skate
    >>> m = example_motion()
    >>> locked, contacts = foot_lock(m)
    >>> legs = find_legs(m.skeleton)
    >>> before = foot_skate(forward_kinematics(m), m.fps, legs, contacts)
    >>> after = foot_skate(forward_kinematics(locked), m.fps, legs, contacts)
    >>> bool(after < 0.5 * before)
    True
    """
    if legs is None:
        legs = find_legs(motion.skeleton)
    if positions is None or grotations is None:
        positions, grotations = forward_kinematics(motion, return_rotations=True)
    params = dict(contact_params)
    min_frames = int(params.pop("min_frames", 3))
    if contacts is None:
        if windows is None:
            windows = foot_windows(positions, motion.fps, legs, **params)
        contacts = windows.contacts(min_frames)
    if motion.n_frames == 0 or not legs:
        return motion, contacts
    ramp = max(1, int(round(blend * motion.fps)))
    half = windows.radius if windows is not None else lock_half(
        motion.fps, params.get("floor_window", FLOOR_WINDOW))
    out = motion
    for li, leg in enumerate(legs):
        frames, target = slide_targets(positions, contacts, li, leg, ramp, half, windows)
        out = two_bone_ik(out, leg, target, frames, positions, grotations)
        # Later legs use the same FK; legs do not share joints, so this stays exact.
    return out, contacts


def foot_lock_range(unlocked: Motion, prev_locked: Motion | None, legs: list[Leg],
                    contacts: np.ndarray, prev_contacts: np.ndarray | None,
                    positions: np.ndarray, grotations: np.ndarray, changed: tuple[int, int],
                    *, reach: int, blend: float = 0.2,
                    windows: FootWindows | None = None) -> Motion:
    """:func:`foot_lock` of ``unlocked``, solved again only where an edit can change it.

    ``prev_locked`` is the locked motion before the edit, which changed the unlocked
    frames ``changed`` (and so the contacts up to ``reach`` frames around them:
    :func:`~dancegraph.motion.contacts.contact_reach`). A frame's target depends on the
    contacts within the easing (``blend``) of it and on the positions (and ``windows``)
    within :func:`lock_half` + easing, to the bit, so only the frames that close to a
    change are solved again (with ``windows``: :func:`lock_frames` of ``changed``); the
    others are copied. Same targets, same per-frame IK: the same bytes as
    :func:`foot_lock` of the whole motion with ``contacts`` and ``windows``
    (``prev_contacts`` is not needed and kept for callers). Without ``prev_locked`` the
    whole motion is locked.
    """
    f = unlocked.n_frames
    fps = unlocked.fps
    ramp = max(1, int(round(blend * fps)))
    c0, c1 = changed
    half = windows.radius if windows is not None else lock_half(fps)
    if prev_locked is None:
        solve_lo, solve_hi = 0, f
        rot = unlocked.rotations.copy()
    else:
        rot = prev_locked.rotations.copy()
        rot[c0:c1] = unlocked.rotations[c0:c1]
        if windows is not None:
            # Changed contacts (reach) and changed windows (half + the speed's frame),
            # each taken by the frames eased beside them.
            pad = max(reach, half + 1) + ramp
        else:
            pad = reach + half + ramp
        solve_lo, solve_hi = max(0, c0 - pad), min(f, c1 + pad)
    if solve_hi <= solve_lo and prev_locked is not None:
        return prev_locked.with_arrays(unlocked.root_positions.copy(), rot,
                                       translations=unlocked.translations)
    rot[solve_lo:solve_hi] = unlocked.rotations[solve_lo:solve_hi]
    out = unlocked.with_arrays(rotations=rot)
    # A solved frame's target looks half + ramp frames around it.
    ctx_lo, ctx_hi = max(0, solve_lo - half - ramp), min(f, solve_hi + half + ramp)
    win = windows.sliced(ctx_lo, ctx_hi) if windows is not None else None
    for li, leg in enumerate(legs):
        frames, target = slide_targets(positions[ctx_lo:ctx_hi], contacts[ctx_lo:ctx_hi], li,
                                       leg, ramp, half, win)
        frames = frames + ctx_lo
        keep = (frames >= solve_lo) & (frames < solve_hi)
        out = two_bone_ik(out, leg, target[keep], frames[keep], positions, grotations)
    return out
