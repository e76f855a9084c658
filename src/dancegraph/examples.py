"""A tiny built-in example: a procedural dancer, its motion graph, a short song and its beats.

Everything here is generated in code (no motion-capture file, no download), small and
deterministic, so that docstring examples and quick experiments run anywhere in well
under a second::

    example_skeleton()  ─ a 20-joint humanoid (Y up, metres, facing +Z)
    example_motion()    ─ one procedural dance clip on it (30 fps)
    example_library()   ─ five clips of march, step-touch, sway, rock and turn phrases
    example_graph()     ─ build_graph(example_library()), built once per process
    example_song()      ─ a 9 s drum-and-bass loop at 120 bpm
    example_beats()     ─ its beats (the exact grid) as a Beats object

The clips step on the beat of their own tempo (0.5 to 0.6 s per step): the feet are
placed by analytic two-bone IK and stay planted between steps, so foot contacts and
the semantic joint finder (:func:`dancegraph.motion.joints.find_joints`) work on them.

Examples
--------
>>> import numpy as np
>>> from dancegraph.examples import example_beats, example_graph
>>> from dancegraph.synth.search import choreograph
>>> dance = choreograph(example_beats(), example_graph(), rng=np.random.default_rng(0))
>>> dance.motion.fps
30.0
"""

from __future__ import annotations

import functools

import numpy as np

from .audio.beats import Beats
from .audio.onset import onset_envelope
from .graph.build import build_graph
from .graph.model import MotionGraph
from .motion import quat
from .motion.skeleton import Motion, Skeleton

__all__ = [
    "example_skeleton",
    "example_motion",
    "example_library",
    "example_graph",
    "example_song",
    "example_beats",
    "CLIP_NAMES",
    "SONG_BPM",
]

#: Tempo of :func:`example_song`, beats per minute.
SONG_BPM = 120.0
_SONG_LEAD = 0.5            # s before the first beat
_SONG_BARS = 4              # bars of 4/4
_SONG_TAIL = 0.5            # s after the last beat interval
_FPS = 30.0
_CLIP_SECONDS = 8.0

# -------------------------------------------------------------------------- skeleton

_THIGH = 0.42
_SHIN = 0.42
_ANKLE_HEIGHT = 0.06        # ankle above the floor when the foot is flat
_HIP_WIDTH = 0.09
_HIP_DROP = 0.05            # hip joints below the root
_STAND = _HIP_DROP + _THIGH + _SHIN + _ANKLE_HEIGHT   # root height, legs straight

_JOINTS: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("hips", None, (0.0, 0.0, 0.0)),
    ("spine", "hips", (0.0, 0.12, 0.0)),
    ("chest", "spine", (0.0, 0.15, 0.0)),
    ("neck", "chest", (0.0, 0.20, 0.0)),
    ("head", "neck", (0.0, 0.10, 0.0)),
    ("head_end", "head", (0.0, 0.15, 0.0)),
    ("left_shoulder", "chest", (0.17, 0.13, 0.0)),
    ("left_elbow", "left_shoulder", (0.0, -0.28, 0.0)),
    ("left_wrist", "left_elbow", (0.0, -0.25, 0.0)),
    ("right_shoulder", "chest", (-0.17, 0.13, 0.0)),
    ("right_elbow", "right_shoulder", (0.0, -0.28, 0.0)),
    ("right_wrist", "right_elbow", (0.0, -0.25, 0.0)),
    ("left_hip", "hips", (_HIP_WIDTH, -_HIP_DROP, 0.0)),
    ("left_knee", "left_hip", (0.0, -_THIGH, 0.0)),
    ("left_ankle", "left_knee", (0.0, -_SHIN, 0.0)),
    ("left_toe", "left_ankle", (0.0, -_ANKLE_HEIGHT, 0.13)),
    ("right_hip", "hips", (-_HIP_WIDTH, -_HIP_DROP, 0.0)),
    ("right_knee", "right_hip", (0.0, -_THIGH, 0.0)),
    ("right_ankle", "right_knee", (0.0, -_SHIN, 0.0)),
    ("right_toe", "right_ankle", (0.0, -_ANKLE_HEIGHT, 0.13)),
)


@functools.cache
def _skeleton() -> Skeleton:
    names = [j[0] for j in _JOINTS]
    parents = [-1 if p is None else names.index(p) for _, p, _ in _JOINTS]
    rot = ("Zrotation", "Xrotation", "Yrotation")
    channels = [("Xposition", "Yposition", "Zposition", *rot) if p is None
                else (() if n == "head_end" else rot) for n, p, _ in _JOINTS]
    return Skeleton(tuple(names), np.array(parents), np.array([o for _, _, o in _JOINTS]),
                    tuple(channels))


def example_skeleton() -> Skeleton:
    """A 20-joint humanoid: hips, spine, chest, neck, head, arms and legs.

    The rest pose stands upright facing +Z with the arms hanging down (Y up, metres, 1.67 m
    tall); ``head_end`` is the one end site. The joint names (``left_hip``,
    ``left_knee``, ``left_ankle``, ``left_toe``, ``left_wrist``, ...) are ones
    :func:`dancegraph.motion.joints.find_joints` recognises.

    Returns
    -------
    Skeleton
        The same object on every call.

    Examples
    --------
    >>> from dancegraph.examples import example_skeleton
    >>> sk = example_skeleton()
    >>> sk.n_joints, sk.names[:3]
    (20, ('hips', 'spine', 'chest'))
    >>> round(sk.height(), 2)
    1.67
    """
    return _skeleton()


# -------------------------------------------------------------------------- motion

def _axis(a: np.ndarray, axis: int) -> np.ndarray:
    """Quaternions ``[F, 4]`` rotating by angles ``a[F]`` (radians) about x, y or z."""
    a = np.asarray(a, dtype=np.float64)
    q = np.zeros((*a.shape, 4))
    q[..., 0] = np.cos(a / 2)
    q[..., 1 + axis] = np.sin(a / 2)
    return q


def _arc(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The shortest-arc rotation taking directions ``u[F, 3]`` onto ``v[F, 3]``."""
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    q = np.concatenate([1.0 + np.sum(u * v, axis=-1, keepdims=True), np.cross(u, v)], -1)
    return quat.qnormalize(q)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


_W = _HIP_WIDTH + 0.03      # half the stance width

#: Per move, the step of each beat of its four-beat phrase: (foot, (x, z)) in the
#: phrase's own frame (x to the dancer's left, z forward; foot 0 left, 1 right), or
#: None for no step; every move ends with the feet back at (±_W, 0).
_STEPS: dict[str, tuple[tuple[int, tuple[float, float]] | None, ...]] = {
    "march": ((0, (_W, 0.0)), (1, (-_W, 0.0)), (0, (_W, 0.0)), (1, (-_W, 0.0))),
    "step_touch": ((1, (-_W - 0.3, 0.0)), (0, (_W - 0.3, 0.0)), (0, (_W, 0.0)),
                   (1, (-_W, 0.0))),
    "sway": (None, None, None, None),
    "rock": ((0, (_W, 0.25)), (0, (_W, 0.0)), (1, (-_W, -0.25)), (1, (-_W, 0.0))),
    "turn": ((0, (_W, 0.0)), (1, (-_W, 0.0)), (0, (_W, 0.0)), (1, (-_W, 0.0))),
}
_LIFT = {"march": 0.14, "step_touch": 0.08, "sway": 0.0, "rock": 0.06, "turn": 0.1}
_TURN = {"turn": np.pi / 2}

#: The example clips: seconds per beat (one step per beat) and the order of their
#: four-beat phrases.
_CLIPS: dict[str, tuple[float, tuple[str, ...]]] = {
    "warmup": (0.5, ("march", "step_touch", "sway", "rock")),
    "groove": (0.55, ("step_touch", "turn", "march", "sway")),
    "party": (0.6, ("sway", "rock", "turn", "step_touch")),
    "chill": (0.52, ("rock", "march", "turn", "sway")),
    "finale": (0.58, ("turn", "sway", "step_touch", "march")),
}
#: The names of the example clips, in library order.
CLIP_NAMES: tuple[str, ...] = tuple(_CLIPS)


def _arms(move: str, u: np.ndarray, ph: np.ndarray) -> np.ndarray:
    """Arm angles ``[F, 2, 3]`` (raise, swing, elbow) of ``move`` at phrase phase ``u``
    in [0, 1] and beat phase ``ph`` (radians); neutral at the phrase's ends."""
    z = np.zeros_like(u)
    swing = np.sin(ph / 2)                           # one cycle per two beats
    if move in ("march", "turn"):      # arms pumping against the legs
        left = np.stack([0.15 + z, -0.5 * swing, 0.9 + 0.2 * swing], -1)
        right = np.stack([0.15 + z, 0.5 * swing, 0.9 - 0.2 * swing], -1)
    elif move == "step_touch":         # a clap on every beat
        clap = 0.5 + 0.5 * np.cos(ph)
        left = right = np.stack([0.3 + 0.9 * clap, 0.6 * clap, 0.4 + 0.8 * clap], -1)
    elif move == "sway":               # both arms raised overhead mid-phrase
        up = np.sin(np.pi * u) ** 2
        left = np.stack([0.3 + 2.2 * up, 0.2 * swing, 0.3 + 0.4 * up], -1)
        right = np.stack([0.3 + 2.2 * up, -0.2 * swing, 0.3 + 0.4 * up], -1)
    else:                              # rock: wide forward and back swings
        left = np.stack([0.3 + z, 1.0 * swing, 0.5 + z], -1)
        right = np.stack([0.3 + z, -1.0 * swing, 0.5 + z], -1)
    neutral = np.array([0.15, 0.0, 0.3])
    env = _smoothstep(np.minimum(u, 1 - u) / 0.2)[:, None]
    return neutral + env[:, None] * (np.stack([left, right], 1) - neutral)


def _solve(name: str, t: np.ndarray, feet: np.ndarray, root_xz: np.ndarray,
           height: np.ndarray, yaw: np.ndarray, roll: np.ndarray, torso: np.ndarray,
           arms: np.ndarray) -> Motion:
    """Joint rotations for a root path, ankle targets and upper-body angles (analytic IK).

    ``torso[F, 3]``: spine roll, chest yaw, head nod; ``arms[F, 2, 3]``: per arm (left,
    right) the raise sideways, the swing forward and the elbow bend, radians.
    """
    sk = _skeleton()
    n = len(t)
    rot = np.zeros((n, sk.n_joints, 4))
    rot[..., 0] = 1.0
    root = np.column_stack([root_xz[:, 0], height, root_xz[:, 1]])
    q_yaw = _axis(yaw, 1)
    q_root = quat.qmul(q_yaw, _axis(roll, 2))
    rot[:, 0] = q_root
    j = sk.index
    for f, side in enumerate(("left", "right")):
        hip_world = root + quat.qrot(q_root, sk.offsets[j(f"{side}_hip")])
        v = quat.qrot(quat.qconj(q_root), feet[:, f] - hip_world)
        d = np.clip(np.linalg.norm(v, axis=-1), 0.05, 0.999 * (_THIGH + _SHIN))
        inner = np.arccos(np.clip((_THIGH ** 2 + _SHIN ** 2 - d ** 2) / (2 * _THIGH * _SHIN),
                                  -1.0, 1.0))
        bend = np.pi - inner
        u = np.column_stack([np.zeros(n), -_THIGH - _SHIN * np.cos(bend), -_SHIN * np.sin(bend)])
        q_hip = _arc(u, v)
        q_knee = _axis(bend, 0)
        rot[:, j(f"{side}_hip")] = q_hip
        rot[:, j(f"{side}_knee")] = q_knee
        # the foot stays flat and faces the heading
        above = quat.qmul(q_root, quat.qmul(q_hip, q_knee))
        rot[:, j(f"{side}_ankle")] = quat.qmul(quat.qconj(above), q_yaw)
        sign = 1.0 if side == "left" else -1.0
        a = arms[:, f]
        rot[:, j(f"{side}_shoulder")] = quat.qmul(_axis(sign * a[:, 0], 2), _axis(-a[:, 1], 0))
        rot[:, j(f"{side}_elbow")] = _axis(-a[:, 2], 0)
    rot[:, j("spine")] = _axis(-torso[:, 0] - roll, 2)      # keep the chest upright-ish
    rot[:, j("chest")] = _axis(torso[:, 1], 1)
    rot[:, j("neck")] = _axis(0.5 * torso[:, 2], 0)
    rot[:, j("head")] = _axis(0.5 * torso[:, 2], 0)
    return Motion(sk, _FPS, root, quat.qnormalize(rot), name=name)


def _clip(name: str) -> Motion:
    """One procedural clip of :data:`CLIP_NAMES`: four phrases of four steps."""
    period, order = _CLIPS[name]
    n_beats = 4 * len(order)
    t = np.arange(int(round(n_beats * period * _FPS)) + 1) / _FPS
    beat = np.minimum(np.floor(t / period).astype(int), n_beats - 1)
    bphase = t / period - beat                        # 0..1 within the beat
    uphase = (t / period - 4 * (beat // 4)) / 4       # 0..1 within the phrase
    ph = 2 * np.pi * t / period
    n = len(t)
    feet = np.zeros((n, 2, 3))
    feet[..., 1] = _ANKLE_HEIGHT
    arms = np.zeros((n, 2, 3))
    yaw = np.zeros(n)
    place = [np.array([_W, 0.0]), np.array([-_W, 0.0])]
    heading = 0.0
    for b in range(n_beats):
        rows = beat == b
        move = order[b // 4]
        k = b % 4
        turn = _TURN.get(move, 0.0)
        s = _smoothstep((bphase[rows] - 0.1) / 0.8)
        yaw[rows] = heading + turn * (k + s) / 4
        step = _STEPS[move][k]
        target = None
        if step is not None:
            h = heading + turn * (k + 1) / 4
            x, zf = step[1]
            # x to the dancer's left: facing +Z, left is +X; yaw h turns +Z toward +X
            target = np.array([x * np.cos(h) + zf * np.sin(h), -x * np.sin(h) + zf * np.cos(h)])
        for f in (0, 1):
            if step is not None and f == step[0]:
                xz = place[f] + (target - place[f]) * s[:, None]
                feet[rows, f] = np.column_stack([xz[:, 0], _ANKLE_HEIGHT + _LIFT[move] * np.sin(
                    np.pi * s), xz[:, 1]])
            else:
                feet[rows, f, 0], feet[rows, f, 2] = place[f]
        if step is not None:
            place[step[0]] = target
        if k == 3:
            heading += turn
    for p_ in range(len(order)):
        rows = beat // 4 == p_
        arms[rows] = _arms(order[p_], uphase[rows], ph[rows])
    torso = np.column_stack([0.12 * np.sin(ph / 2) * (np.array(
        [order[b // 4] == "sway" for b in beat])), 0.1 * np.sin(ph / 2), 0.15 * np.cos(ph)])
    # the hips follow the feet, leaning onto the foot that stays down
    lifted = feet[:, :, 1] - _ANKLE_HEIGHT
    stance = 1.0 / (1e-3 + lifted)
    stance = stance / stance.sum(axis=1, keepdims=True)
    mid = feet[:, :, [0, 2]].mean(axis=1)
    lean = np.einsum("fk,fkc->fc", stance, feet[:, :, [0, 2]])
    root_xz = 0.6 * mid + 0.4 * lean
    sway = np.array([order[b // 4] == "sway" for b in beat], dtype=float)
    root_xz[:, 0] += 0.08 * sway * np.sin(ph / 2) * np.cos(yaw)
    root_xz[:, 1] -= 0.08 * sway * np.sin(ph / 2) * np.sin(yaw)
    kernel = np.hanning(int(0.2 * _FPS) | 1)
    kernel /= kernel.sum()
    pad = len(kernel) // 2
    root_xz = np.stack([np.convolve(np.pad(root_xz[:, c], pad, mode="edge"), kernel, "valid")
                        for c in (0, 1)], -1)
    bob = 0.035 * (0.5 + 0.5 * np.cos(ph))            # lowest on the beat
    height = _STAND - 0.03 - bob
    roll = 0.04 * np.sin(ph / 2)
    return _solve(name, t, feet, root_xz, height, yaw, roll, torso, arms)


def example_motion(name: str = "warmup") -> Motion:
    """One procedural dance clip on :func:`example_skeleton`, at 30 fps.

    Each clip is four phrases of four steps, one step per beat of its own tempo; the
    moves are ``march`` (steps in place, arms pumping), ``step_touch`` (a side step and
    a touch each way, clapping), ``sway`` (feet planted, hips swaying, arms raised
    overhead), ``rock`` (forward and back, wide arm swings) and ``turn`` (a quarter
    turn in four steps).

    ========  ============  ==========================================
    name      s per step    phrases
    ========  ============  ==========================================
    warmup    0.50          march, step_touch, sway, rock
    groove    0.55          step_touch, turn, march, sway
    party     0.60          sway, rock, turn, step_touch
    chill     0.52          rock, march, turn, sway
    finale    0.58          turn, sway, step_touch, march
    ========  ============  ==========================================

    Parameters
    ----------
    name : str
        One of :data:`CLIP_NAMES`.

    Returns
    -------
    Motion
        Named ``name``, 16 steps long; between steps the feet are flat on the floor
        (toes at y = 0).

    Raises
    ------
    KeyError
        An unknown clip name.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion("warmup")
    >>> m.n_frames, m.fps, m.duration
    (241, 30.0, 8.033333333333333)
    >>> m[:30].n_frames
    30
    """
    if name not in CLIP_NAMES:
        raise KeyError(f"no example clip {name!r} (have: {', '.join(CLIP_NAMES)})")
    return _clip(name)


def example_library() -> list[Motion]:
    """The five example clips (:data:`CLIP_NAMES`), one skeleton: a library without files.

    :func:`~dancegraph.graph.build.build_graph` accepts this list in place of a
    :class:`~dancegraph.motion.library.Library`.

    Returns
    -------
    list of Motion
        About 44 s of motion in all.

    Examples
    --------
    >>> from dancegraph.examples import example_library
    >>> clips = example_library()
    >>> [m.name for m in clips]
    ['warmup', 'groove', 'party', 'chill', 'finale']
    >>> round(sum(m.duration for m in clips), 1)
    44.2
    """
    return [_clip(n) for n in CLIP_NAMES]


@functools.cache
def _graph() -> MotionGraph:
    return build_graph(example_library(), fps=_FPS, cache=False)


def example_graph() -> MotionGraph:
    """The motion graph of :func:`example_library`, built once per process.

    Built by :func:`~dancegraph.graph.build.build_graph` with its default parameters at
    30 fps, without the on-disk cache.

    Returns
    -------
    MotionGraph
        The same object on every call: treat it as read-only.

    Examples
    --------
    >>> from dancegraph.examples import example_graph
    >>> g = example_graph()
    >>> g.fps, g.clip_names[0]
    (30.0, 'warmup')
    >>> len(g.segments) > 20 and len(g.edges.src) > len(g.segments)
    True
    """
    return _graph()


# -------------------------------------------------------------------------- song

def _song_beats() -> np.ndarray:
    return _SONG_LEAD + (60.0 / SONG_BPM) * np.arange(4 * _SONG_BARS)


@functools.cache
def _song(sr: int) -> np.ndarray:
    period = 60.0 / SONG_BPM
    n = int(round((_SONG_LEAD + 4 * _SONG_BARS * period + _SONG_TAIL) * sr))
    y = np.zeros(n)
    rng = np.random.default_rng(7)

    def add(at: float, sig: np.ndarray) -> None:
        i = int(round(at * sr))
        m = min(len(sig), n - i)
        if m > 0:
            y[i:i + m] += sig[:m]

    t_kick = np.arange(int(0.3 * sr)) / sr
    kick = np.sin(2 * np.pi * np.cumsum(50 + 100 * np.exp(-t_kick / 0.04)) / sr) * np.exp(
        -t_kick / 0.1)
    t_sn = np.arange(int(0.2 * sr)) / sr
    snare = (0.6 * np.diff(rng.standard_normal(len(t_sn) + 1)) + 0.4 * np.sin(
        2 * np.pi * 190 * t_sn)) * np.exp(-t_sn / 0.05)
    t_hat = np.arange(int(0.05 * sr)) / sr
    hat = np.diff(rng.standard_normal(len(t_hat) + 1)) * np.exp(-t_hat / 0.012)
    t_bass = np.arange(int(period * sr)) / sr
    roots = (36, 43, 45, 41)                               # C G A F, one per bar
    for i, t in enumerate(_song_beats()):
        pos = i % 4
        add(t, (1.0 if pos == 0 else 0.75) * kick)
        if pos in (1, 3):
            add(t, 0.45 * snare)
        add(t + period / 2, 0.12 * hat)
        f = 440.0 * 2.0 ** ((roots[i // 4 % 4] - 69) / 12.0)
        add(t, 0.3 * np.sin(2 * np.pi * f * t_bass) * np.exp(-t_bass / 0.25))
    return (0.8 * y / np.max(np.abs(y))).astype(np.float32)


def example_song(sr: int = 22050) -> tuple[np.ndarray, int]:
    """A 9 s song synthesised in code: four bars of kick, snare, hi-hat and bass.

    120 bpm in 4/4, the first beat at 0.5 s: a kick on every beat (loudest on the
    downbeat), snare on 2 and 4, hi-hats on the off-beats and a bass note per beat.
    Deterministic (the noise has a fixed seed).

    Parameters
    ----------
    sr : int
        Sample rate in Hz.

    Returns
    -------
    samples : ndarray of float32
        Mono audio, peak 0.8 (a fresh copy on each call).
    sr : int

    Examples
    --------
    >>> from dancegraph.examples import example_song
    >>> y, sr = example_song()
    >>> sr, len(y) / sr, round(float(abs(y).max()), 3)
    (22050, 9.0, 0.8)
    """
    sr = int(sr)
    if sr < 4000:
        raise ValueError(f"example song: sample rate {sr} is too low (need >= 4000 Hz)")
    return _song(sr).copy(), sr


def example_beats() -> Beats:
    """The beats of :func:`example_song`: its exact 120 bpm grid, 16 beats from 0.5 s.

    Downbeats every four beats; ``strength`` is the song's onset envelope
    (:func:`~dancegraph.audio.beats.onset_envelope`) at each beat, within ±50 ms,
    scaled to [0, 1].

    Returns
    -------
    Beats
        ``method="grid"``, ``meter=4``.

    Examples
    --------
    >>> from dancegraph.examples import example_beats
    >>> b = example_beats()
    >>> len(b), b.bpm, b.times[:3].tolist(), b.downbeats.tolist()
    (16, 120.0, [0.5, 1.0, 1.5], [0.5, 2.5, 4.5, 6.5])
    >>> bool(b.strength.max() == 1.0)
    True
    """
    times = _song_beats()
    y, sr = example_song()
    env, efps = onset_envelope(y, sr)
    env = np.asarray(env, dtype=np.float64)
    w = max(1, int(round(0.05 * efps)))
    idx = np.clip(np.round(times * efps).astype(int), 0, len(env) - 1)
    strength = np.array([env[max(0, i - w):i + w + 1].max() for i in idx])
    strength = strength / strength.max() if strength.max() > 0 else strength
    return Beats(times=times, bpm=SONG_BPM, tempo_curve=np.full(len(times), SONG_BPM),
                 downbeats=times[::4].copy(), strength=strength, method="grid", meter=4)
