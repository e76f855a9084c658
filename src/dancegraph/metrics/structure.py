"""Structure metrics of a dance: repetition, energy, diversity and style.

Measured on the *output* frames (what is played) and, for style, on the plan:

* :func:`motif_repeat` — how faithfully repeated sections repeat their movement;
* :func:`energy_corr` — Spearman correlation of music energy and motion energy per bar;
* :func:`kinetic_features`, :func:`diversity` — FACT/AIST++ kinetic features and their
  mean pairwise distance over windows of the dance;
* :func:`motif_changes` — for ``--repeats vary``: big actions kept, tiny ones changed;
* :func:`style_switches_within_sections`, :func:`style_compliance` — from the segments.

Definitions (also those named in ``report.json``):

* **Pose features**: joint positions relative to the root, rotated about the vertical
  so that the root's heading is 0 (heading removed), end sites included; each beat
  interval resampled to :data:`SAMPLES_PER_BEAT` evenly spaced instants (linear
  interpolation of the frames), so two sections are compared beat by beat whatever
  their tempo.
* **motif_repeat**: for every pair of sections, the mean joint distance (m) between
  their pose features over the beats they overlap (beat k of one against beat k of the
  other, from their starts); the mean over pairs with the same label divided by the mean
  over pairs with different labels. 0: a repeat plays exactly the same movement; about 1:
  no more alike than unrelated sections. With ``mirrored=True`` the later section of a
  repeated pair is mirrored (left and right joints swapped, lateral axis reflected) before
  the comparison.
* **energy_corr**: Spearman's rank correlation between the music's energy per bar (given)
  and the motion's kinetic energy per bar: the mean over the bar's frames of
  ``Σ_j ½ |v_j|²`` (unit mass per joint, world velocities, central differences).
* **Kinetic features** (FACT/AIST++ [1]_): per joint, the mean horizontal kinetic
  energy ``½ (v_x² + v_z²)``, the mean vertical kinetic energy ``½ v_y²`` and the mean
  energy expenditure ``|a|`` (acceleration magnitude), over a window; unit mass, world
  positions, joints that are not end sites.
* **diversity**: the mean Euclidean distance between the kinetic features of every pair
  of non-overlapping :data:`DIVERSITY_WINDOW`-second windows of the dance (raw units,
  not normalised: comparable across dances of one skeleton).

References
----------
.. [1] R. Li, S. Yang, D. A. Ross, A. Kanazawa, "AI choreographer: music conditioned 3D
   dance generation with AIST++", ICCV 2021 (the kinetic features of its AIST++ API).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.stats import spearmanr

from ..motion.kinematics import forward_kinematics, root_yaw
from ..motion.mirror import lateral_axis, mirror_pairs
from ..motion.skeleton import Motion

__all__ = ["SAMPLES_PER_BEAT", "DIVERSITY_WINDOW", "DEFINITIONS", "pose_features",
           "beat_resample", "motif_repeat", "bar_motion_energy", "energy_corr",
           "kinetic_features", "diversity", "motif_changes", "style_switches_within_sections",
           "style_compliance"]

#: Instants per beat interval of the beat-by-beat resampling.
SAMPLES_PER_BEAT = 8
#: Window (s) of the diversity figure.
DIVERSITY_WINDOW = 5.0

#: One-line definitions, as ``report.json`` names them.
DEFINITIONS: dict[str, str] = {
    "motif_repeat": "mean joint distance (root-relative, heading removed, resampled beat by "
                    "beat) between sections with the same label, divided by the same between "
                    "sections with different labels; 0 = exact repeats, ~1 = unrelated "
                    "(for --repeats mirror the later one is mirrored first)",
    "energy_corr": "Spearman correlation, over bars, of the music's energy (z loudness + "
                   "z onset density) and the motion's mean kinetic energy (sum over joints "
                   "of |v|^2/2) of the frames played",
    "diversity": "mean pairwise Euclidean distance of the FACT/AIST++ kinetic features "
                 "(per joint: mean horizontal and vertical kinetic energy, mean |a|) of "
                 "non-overlapping 5 s windows",
    "big_kept": "share of the big actions of a repeated section's first occurrence played "
                "again in the same beat set of the repeat",
    "tiny_changed": "share of the tiny actions of a repeated section's first occurrence "
                    "not played in the same beat set of the repeat",
    "style_switches_within_sections": "changes between disjoint style tags of consecutive "
                                      "non-transition segments inside one section",
    "style_compliance": "share of non-transition segments inside beat sets whose clip "
                        "carries one of the requested styles",
}


# --------------------------------------------------------------------------- poses


def pose_features(motion: Motion, positions: np.ndarray | None = None) -> np.ndarray:
    """Joint positions relative to the root with the heading removed, ``[F, J, 3]``.

    Parameters
    ----------
    motion : Motion
    positions : ndarray, optional
        Its world joint positions (computed when not given).

    Returns
    -------
    ndarray
        Per frame, each joint's position minus the root's, rotated by minus the root's
        heading (:func:`dancegraph.motion.kinematics.root_yaw`) about the vertical.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> pose_features(example_motion()).shape
    (241, 20, 3)
    """
    pos = forward_kinematics(motion) if positions is None else np.asarray(positions)
    rel = pos - pos[:, :1]
    yaw = root_yaw(motion)
    c, s = np.cos(-yaw)[:, None], np.sin(-yaw)[:, None]
    x, z = rel[..., 0], rel[..., 2]
    out = rel.copy()
    # Rotation about +Y by -yaw: x' = x cos + z sin, z' = -x sin + z cos (yaw = atan2(x, z)).
    out[..., 0] = c * x + s * z
    out[..., 2] = -s * x + c * z
    return out


def beat_resample(feats: np.ndarray, fps: float, beats: np.ndarray,
                  samples: int = SAMPLES_PER_BEAT) -> np.ndarray:
    """Per-frame features resampled beat by beat: ``[len(beats) - 1, samples, ...]``.

    Beat interval k is sampled at ``beats[k] + (i / samples) (beats[k+1] - beats[k])``,
    ``i = 0 .. samples - 1``, by linear interpolation between frames (clamped at the ends).

    Examples
    --------
    >>> f = np.arange(10.0)[:, None]            # frame i holds i
    >>> beat_resample(f, 1.0, np.array([0.0, 2.0, 4.0]), samples=2)[..., 0]
    array([[0., 1.],
           [2., 3.]])
    """
    b = np.asarray(beats, dtype=np.float64)
    if len(b) < 2:
        return np.zeros((0, samples) + feats.shape[1:])
    frac = np.arange(samples) / samples
    t = b[:-1, None] + frac[None, :] * np.diff(b)[:, None]
    x = np.clip(t * fps, 0, len(feats) - 1)
    i0 = np.floor(x).astype(int)
    i1 = np.minimum(i0 + 1, len(feats) - 1)
    w = (x - i0).reshape(x.shape + (1,) * (feats.ndim - 1))
    return feats[i0] * (1.0 - w) + feats[i1] * w


def _beat_span(beats: np.ndarray, t0: float, t1: float) -> tuple[int, int]:
    """Beat intervals ``[a, b)`` whose start lies in ``[t0, t1)`` (half a beat's slack)."""
    b = np.asarray(beats)
    a = int(np.searchsorted(b, t0 - 1e-6))
    e = int(np.searchsorted(b, t1 - 1e-6))
    return a, max(a, min(e, len(b) - 1))


def motif_repeat(motion: Motion, beats: np.ndarray, sections: Sequence, *,
                 mirrored: bool = False, positions: np.ndarray | None = None) -> float | None:
    """Repetition fidelity: same-label section distance over different-label distance.

    Parameters
    ----------
    motion : Motion
        The dance as played.
    beats : ndarray
        Beat times (s).
    sections : sequence of (start, end, label)
        Section spans (s) and labels (objects with ``start``, ``end``, ``label`` work too).
    mirrored : bool
        Mirror the later section of each same-label pair first (``--repeats mirror``).
    positions : ndarray, optional
        World joint positions of ``motion``.

    Returns
    -------
    float or None
        None when there is no pair of sections with the same label, or none with
        different labels, or they overlap by no beat.

    Examples
    --------
    A dance that plays the same 8 beats twice, with something else in between:

    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()                      # 241 frames at 30 fps
    >>> a, b = m[0:60], m[60:120]
    >>> from dancegraph.motion.kinematics import concatenate
    >>> d = concatenate([a, b, a])
    >>> beats = np.arange(0, 6.01, 0.25)
    >>> secs = [(0, 2, "A"), (2, 4, "B"), (4, 6, "A")]
    >>> round(motif_repeat(d, beats, secs), 3)
    0.0
    """
    secs = [_as_section(s) for s in sections]
    feats = pose_features(motion, positions)
    flat_pairs = mirror_pairs(motion.skeleton) if mirrored else None
    flip = np.ones(3)
    if mirrored:
        flip[lateral_axis(motion.skeleton, flat_pairs)] = -1.0
    per_beat = beat_resample(feats, motion.fps, beats)
    spans = [_beat_span(beats, s0, s1) for s0, s1, _ in secs]
    same, diff = [], []
    for i in range(len(secs)):
        for j in range(i + 1, len(secs)):
            (a0, a1), (b0, b1) = spans[i], spans[j]
            n = min(a1 - a0, b1 - b0)
            if n <= 0:
                continue
            x, y = per_beat[a0:a0 + n], per_beat[b0:b0 + n]
            is_same = secs[i][2] == secs[j][2]
            if is_same and mirrored:
                y = y[..., flat_pairs, :] * flip
            d = float(np.linalg.norm(x - y, axis=-1).mean())
            (same if is_same else diff).append(d)
    if not same or not diff:
        return None
    den = float(np.mean(diff))
    if den <= 0:
        return None
    return float(np.mean(same)) / den


def _as_section(s) -> tuple[float, float, str]:
    if hasattr(s, "label"):
        return float(s.start), float(s.end), str(s.label)
    if isinstance(s, Mapping):
        return float(s["start"]), float(s["end"]), str(s["label"])
    return float(s[0]), float(s[1]), str(s[2])


# --------------------------------------------------------------------------- energy


def _velocity(pos: np.ndarray, fps: float) -> np.ndarray:
    if len(pos) < 2:
        return np.zeros_like(pos)
    return np.gradient(pos, 1.0 / fps, axis=0)


def bar_motion_energy(motion: Motion, bars: np.ndarray, end: float, *,
                      positions: np.ndarray | None = None) -> np.ndarray:
    """Mean kinetic energy per bar, ``Σ_j ½ |v_j|²`` over the bar's frames (J/kg).

    Parameters
    ----------
    motion : Motion
    bars : ndarray
        Bar start times (s); bar i ends at ``bars[i + 1]``, the last at ``end``.
    end : float
    positions : ndarray, optional

    Returns
    -------
    ndarray
        ``[len(bars)]``; a bar with no frame gets the energy of its nearest frame.
    """
    pos = forward_kinematics(motion) if positions is None else np.asarray(positions)
    ke = 0.5 * (_velocity(pos, motion.fps) ** 2).sum(axis=-1).sum(axis=-1)
    edges = np.append(np.asarray(bars, dtype=np.float64), float(end))
    out = np.zeros(len(bars))
    for i in range(len(bars)):
        lo = int(np.ceil(edges[i] * motion.fps - 1e-9))
        hi = int(np.ceil(edges[i + 1] * motion.fps - 1e-9))
        lo, hi = min(max(lo, 0), len(ke) - 1), min(max(hi, 0), len(ke))
        out[i] = float(ke[lo:hi].mean()) if hi > lo else float(ke[lo])
    return out


def energy_corr(motion: Motion, bars: np.ndarray, end: float, music_energy: np.ndarray, *,
                positions: np.ndarray | None = None) -> float | None:
    """Spearman correlation of music energy and motion kinetic energy per bar.

    Returns
    -------
    float or None
        None with fewer than three bars or when either side is constant.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()
    >>> bars = np.arange(0, 8.0, 1.0)
    >>> e = bar_motion_energy(m, bars, 8.0)
    >>> energy_corr(m, bars, 8.0, e)           # against itself
    1.0
    """
    music = np.asarray(music_energy, dtype=np.float64)
    motion_e = bar_motion_energy(motion, bars, end, positions=positions)
    n = min(len(music), len(motion_e))
    if n < 3 or np.ptp(music[:n]) == 0 or np.ptp(motion_e[:n]) == 0:
        return None
    rho = spearmanr(music[:n], motion_e[:n]).statistic
    return float(rho) if np.isfinite(rho) else None


# --------------------------------------------------------------------------- diversity


def kinetic_features(positions: np.ndarray, fps: float) -> np.ndarray:
    """FACT/AIST++ kinetic features of a window: ``[3 J]``.

    Per joint the mean horizontal kinetic energy ``½ (v_x² + v_z²)``, the mean vertical
    kinetic energy ``½ v_y²`` and the mean acceleration magnitude (unit mass).

    Examples
    --------
    >>> t = np.arange(30)[:, None, None] / 30.0
    >>> p = np.concatenate([t * [1.0, 0.0, 0.0], t * [0.0, 2.0, 0.0]], axis=1)
    >>> np.round(kinetic_features(p, 30.0), 6).tolist()   # 1 m/s sideways, 2 m/s up
    [0.5, 0.0, 0.0, 0.0, 2.0, 0.0]
    """
    v = _velocity(np.asarray(positions, dtype=np.float64), fps)
    a = _velocity(v, fps)
    h = 0.5 * (v[..., 0] ** 2 + v[..., 2] ** 2).mean(axis=0)
    vert = 0.5 * (v[..., 1] ** 2).mean(axis=0)
    acc = np.linalg.norm(a, axis=-1).mean(axis=0)
    return np.stack([h, vert, acc], axis=-1).reshape(-1)


def diversity(positions: np.ndarray, fps: float, *, window: float = DIVERSITY_WINDOW
              ) -> float | None:
    """Mean pairwise distance of the kinetic features of non-overlapping windows.

    Parameters
    ----------
    positions : ndarray
        World positions ``[F, J, 3]`` of the joints to use (end sites left out by the
        caller).
    fps : float
    window : float
        Seconds per window.

    Returns
    -------
    float or None
        None when fewer than two whole windows fit.
    """
    n = int(round(window * fps))
    k = len(positions) // max(n, 1)
    if n < 3 or k < 2:
        return None
    feats = np.stack([kinetic_features(positions[i * n:(i + 1) * n], fps) for i in range(k)])
    d = np.linalg.norm(feats[:, None] - feats[None, :], axis=-1)
    iu = np.triu_indices(k, 1)
    return float(d[iu].mean())


# --------------------------------------------------------------------------- the plan


def motif_changes(first: Sequence[Sequence], repeat: Sequence[Sequence],
                  is_big: Mapping) -> tuple[float | None, float | None]:
    """Big actions kept and tiny ones changed by a repeat, set by set.

    Parameters
    ----------
    first, repeat : sequence of sequence
        Per beat set of the section (first occurrence, its repeat), the identities of
        its non-transition segments; compared set k with set k over the sets both have.
    is_big : mapping
        Identity -> whether it is a big action.

    Returns
    -------
    big_kept, tiny_changed : float or None
        Shares (None when the first occurrence has no big, or no tiny, action).

    Examples
    --------
    >>> motif_changes([["b1", "t1", "t2"]], [["b1", "t3", "t2"]],
    ...               {"b1": True, "t1": False, "t2": False, "t3": False})
    (1.0, 0.5)
    """
    kept = n_big = changed = n_tiny = 0
    for a, b in zip(first, repeat, strict=False):
        bs = set(b)
        for x in a:
            if is_big.get(x, False):
                n_big += 1
                kept += x in bs
            else:
                n_tiny += 1
                changed += x not in bs
    return (kept / n_big if n_big else None, changed / n_tiny if n_tiny else None)


def _tags(clip_styles: Mapping, clip: str) -> frozenset:
    return frozenset(clip_styles.get(clip, ()))


def style_switches_within_sections(segments: Sequence[Mapping], sections: Sequence,
                                   clip_styles: Mapping) -> int:
    """Style changes inside sections: consecutive tagged non-transition segments of one
    section whose clips share no style tag.

    Parameters
    ----------
    segments : sequence of dict
        ``report.json``'s segments (``t_start``, ``clip``, ``transition``).
    sections : sequence of (start, end, label)
    clip_styles : mapping
        Clip name -> style tags (untagged clips are skipped).

    Examples
    --------
    >>> segs = [{"t_start": t, "clip": c, "transition": False}
    ...         for t, c in [(0, "b"), (1, "s"), (2, "s"), (3, "b")]]
    >>> style_switches_within_sections(segs, [(0, 2.5, "A"), (2.5, 4, "B")],
    ...                                {"b": ("ballet",), "s": ("salsa",)})
    1
    """
    secs = [_as_section(s) for s in sections]
    starts = np.array([s[0] for s in secs])
    last: dict[int, frozenset] = {}
    switches = 0
    for r in segments:
        if r.get("transition"):
            continue
        tags = _tags(clip_styles, r["clip"])
        if not tags:
            continue
        k = int(np.clip(np.searchsorted(starts, float(r["t_start"]) + 1e-6, side="right") - 1,
                        0, len(secs) - 1))
        if k in last and not (last[k] & tags):
            switches += 1
        last[k] = tags
    return switches


def style_compliance(segments: Sequence[Mapping], clip_styles: Mapping,
                     styles: Sequence[str]) -> float | None:
    """Share of the non-transition segments inside beat sets from a clip of ``styles``.

    Returns
    -------
    float or None
        None when no segment lies in a beat set.

    Examples
    --------
    >>> segs = [{"set": 0, "clip": "s", "transition": False},
    ...         {"set": 0, "clip": "x~s", "transition": True},
    ...         {"set": 1, "clip": "b", "transition": False}]
    >>> style_compliance(segs, {"b": ("ballet",), "s": ("salsa",)}, ["salsa"])
    0.5
    """
    want = frozenset(styles)
    rows = [r for r in segments if r.get("set", 0) >= 0 and not r.get("transition")]
    if not rows:
        return None
    return sum(bool(_tags(clip_styles, r["clip"]) & want) for r in rows) / len(rows)
