"""BVH (Biovision Hierarchy) files: :func:`read_bvh` and :func:`save_bvh`.

Reading
-------
* Any rotation channel order per joint (``Zrotation Xrotation Yrotation`` means
  R = Rz · Rx · Ry), 1–3 rotation and 0–3 position channels on any joint, End Sites,
  tabs, CRLF, numbers like ``.0083333``, trailing blank lines.
* Position channels give the joint's *absolute* local position (they replace the
  OFFSET, as Blender and pybvh read them), on any joint. Constant ones (varying by less
  than 1e-6 of the sum of the bone lengths: an exporter's print rounding) fold into the
  offset; varying ones become the joint's translation track
  (``Motion.translation_joints`` / ``Motion.translations``), so nothing is thrown away.
* A static root (constant position and rotation over the clip) whose only child carries
  the travel (the Bandai Namco layout: ``joint_Root`` at the origin, travel in ``Hips``)
  is re-rooted: the root is dropped and its constant transform folded into the child,
  exactly, so the root path of the motion is the dancer's travel.
* **Up axis and unit** from the motion (:mod:`dancegraph.motion.units`): a standing
  frame (head above the feet) decides the up axis (Y or Z) and the standing height the
  unit; then limb-bone lengths against a human prior; the rest pose last. The unit
  snaps to metre, centimetre, millimetre, inch or the CMU Acclaim unit (1/0.45 inch).
  ``skeleton.unit_rule`` / ``skeleton.up_rule`` say which rule decided and why. Z-up
  data is rotated by -90° about X into dancegraph's Y-up frame
  (``(x, y, z) → (x, z, -y)``), and the skeleton remembers ``up="z"``. ``unit`` may be a
  number (metres per file unit) or a name (``"cm"``, ``"inch"``, ``"cmu"``, ...).
* ``fps`` overrides ``Frame Time``; a frame time within 0.01 % of a whole frame rate
  is snapped to it (``0.0083333`` → 120 fps).

Writing
-------
:func:`save_bvh` (:mod:`dancegraph.motion.bvh_write`, re-exported here) writes the
skeleton's unit, up axis and channel orders, so read → write → read reproduces FK
positions and rotations to about 1e-9.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import quat, units
from .asfamc import _read_text
from .bvh_write import format_bvh, save_bvh
from .skeleton import Motion, Skeleton

__all__ = ["read_bvh", "parse_bvh", "save_bvh", "format_bvh", "auto_unit", "UNITS"]

UNITS = {"metre": 1.0, "centimetre": 0.01, "millimetre": 0.001, "inch": 0.0254,
         "acclaim": 0.0254 / 0.45}
_CHANNELS = {f"{a}{k}": (k, "XYZ".index(a)) for a in "XYZ" for k in ("position", "rotation")}
_CHANNEL_FIX = {c.lower(): c for c in _CHANNELS}
_MOTION_RE = re.compile(r"^[ \t]*MOTION[ \t]*\r?$", re.M)
_FRAMES_RE = re.compile(r"frames\s*:\s*(.*)$", re.I)
_FRAME_TIME_RE = re.compile(r"frame\s+time\s*:\s*(.*)$", re.I)
#: How a user overrides a clip's frame rate, in error messages.
_FPS_HOW = 'override it: --fps, fps= or "fps" in library.json'
_MIN_FPS, _MAX_FPS = 0.01, 10000.0   # plausible frame rates of a Frame Time


def _z_to_y(v: np.ndarray) -> np.ndarray:
    """Z-up → Y-up, -90° about X, exactly: ``(x, y, z) → (x, z, -y)``; for quaternions
    (the vector part turns like a vector) ``(w, x, y, z) → (w, x, z, -y)``."""
    out = v.copy()
    out[..., -2], out[..., -1] = v[..., -1], -v[..., -2]
    return out


def auto_unit(height: float) -> float:
    """Metres per file unit for a rest skeleton ``height`` file units tall.

    The candidate (metre, centimetre, millimetre, inch, Acclaim 1/0.45 inch) that
    makes the height closest to 1.7 m in log ratio.

    Examples
    --------
    >>> auto_unit(170.0), auto_unit(1.8), auto_unit(68.0)
    (0.01, 1.0, 0.0254)
    """
    if not height > 0 or not math.isfinite(height):
        return 1.0
    return min(UNITS.values(), key=lambda u: abs(math.log(height * u / 1.7)))


class _Tokens:
    """Header tokens with their line numbers."""

    def __init__(self, header: str, path: str) -> None:
        self.toks: list[tuple[str, int]] = []
        for ln, line in enumerate(header.splitlines(), 1):
            for t in line.split():
                if len(t) > 1 and ("{" in t or "}" in t):
                    for part in re.split(r"([{}])", t):
                        if part:
                            self.toks.append((part, ln))
                else:
                    self.toks.append((t, ln))
        self.i = 0
        self.path = path
        self.last_line = max(1, header.count("\n") + 1)

    def next(self, what: str) -> tuple[str, int]:
        if self.i >= len(self.toks):
            raise InputError(f"unexpected end of HIERARCHY, expected {what}", path=self.path,
                             line=self.last_line)
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, word: str) -> int:
        t, ln = self.next(repr(word))
        if t != word:
            raise InputError(f"expected {word!r}, found {t[:40]!r}", path=self.path, line=ln)
        return ln

    def number(self, what: str) -> float:
        t, ln = self.next(what)
        try:
            v = float(t)
        except ValueError:
            raise InputError(f"{what}: not a number: {t[:40]!r}", path=self.path,
                             line=ln) from None
        if not math.isfinite(v):
            raise InputError(f"{what}: NaN or infinite value", path=self.path, line=ln)
        return v


def _parse_hierarchy(tk: _Tokens):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    path = tk.path
    t, ln = tk.next("'HIERARCHY'")
    if t != "HIERARCHY":
        raise InputError(f"not a BVH file: expected 'HIERARCHY', found {t[:40]!r}", path=path,
                         line=ln)
    t, ln = tk.next("'ROOT'")
    if t != "ROOT":
        raise InputError(f"expected 'ROOT', found {t[:40]!r}", path=path, line=ln)

    def node(name: str, parent: int, line: int, end_site: bool) -> None:
        if name in names:
            raise InputError(f"duplicate joint name {name!r}", path=path, line=line)
        j = len(names)
        names.append(name)
        parents.append(parent)
        tk.expect("{")
        tk.expect("OFFSET")
        offsets.append([tk.number("OFFSET") for _ in range(3)])
        chans: tuple[str, ...] = ()
        if not end_site:
            tk.expect("CHANNELS")
            cline = tk.toks[tk.i - 1][1]
            n = tk.number("channel count")
            if n != int(n) or not 0 <= n <= 6:
                raise InputError(f"bad channel count {n:g}", path=path, line=cline)
            got = []
            for _ in range(int(n)):
                c, cl = tk.next("a channel name")
                fixed = _CHANNEL_FIX.get(c.lower())
                if fixed is None:
                    raise InputError(f"unknown channel {c[:40]!r} (CHANNELS {int(n)} expects "
                                     f"{int(n)} names)", path=path, line=cl)
                got.append(fixed)
            if len(set(got)) != len(got):
                raise InputError("a channel is listed twice", path=path, line=cline)
            chans = tuple(got)
        channels.append(chans)
        while True:
            t, tl = tk.next(f"'}}' closing {name!r} (opened at line {line})")
            if t == "}":
                return
            if end_site:
                raise InputError(f"expected '}}' closing the End Site of {names[parent]!r},"
                                 f" found {t[:40]!r}", path=path, line=tl)
            if t == "JOINT":
                cname, cl = tk.next("a joint name")
                node(cname, j, cl, False)
            elif t == "End":
                t2, l2 = tk.next("'Site'")
                if t2 != "Site":
                    raise InputError(f"expected 'End Site', found 'End {t2[:30]}'", path=path,
                                     line=l2)
                base = f"{name}_end"
                ename, k = base, 2
                while ename in names:
                    ename, k = f"{base}{k}", k + 1
                node(ename, j, tl, True)
            else:
                raise InputError(f"expected JOINT, End Site or '}}' in {name!r}, found "
                                 f"{t[:40]!r}", path=path, line=tl)

    rname, rl = tk.next("the root joint name")
    node(rname, -1, rl, False)
    if tk.i < len(tk.toks):
        t, ln = tk.toks[tk.i]
        raise InputError(f"unexpected {t[:40]!r} after the root joint (a second ROOT or "
                         "an extra '}'?)", path=path, line=ln)
    return names, parents, np.array(offsets, dtype=np.float64), channels


def _motion_header(lines: list[str], first: int, path: str,
                   base: int) -> tuple[int, float, int, str]:
    """Parse ``Frames:`` and ``Frame Time:``; returns (frames, frame time, data start, the
    Frame Time text). ``base`` is the file's line number of ``lines[0]``."""
    vals: dict[str, str] = {}
    at: dict[str, int] = {}
    i = first
    for key, pattern in (("Frames:", _FRAMES_RE), ("Frame Time:", _FRAME_TIME_RE)):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise InputError(f"truncated MOTION section: no {key!r} line", path=path,
                             line=base + len(lines) - 1)
        s = lines[i].strip()
        hit = pattern.match(s)
        if hit is None:
            raise InputError(f"expected {key!r}, found {s[:40]!r}", path=path, line=base + i)
        vals[key] = hit.group(1)
        at[key] = base + i
        i += 1
    try:
        n = int(vals["Frames:"])
    except ValueError:
        raise InputError(f"Frames: not a whole number: {vals['Frames:'][:40]!r}", path=path,
                         line=at["Frames:"]) from None
    try:
        ft = float(vals["Frame Time:"])
    except ValueError:
        ft = float("nan")
    if n < 0:
        raise InputError("Frames: negative", path=path, line=at["Frames:"])
    return n, ft, i, vals["Frame Time:"].strip()[:40]


def _locate_bad(rows: list[str], linenos: list[int], width: int, path: str,
                allow_nan: bool = False) -> None:
    """Raise an InputError naming the first bad data line (``linenos``: each row's)."""
    for k, (at, line) in enumerate(zip(linenos, rows, strict=True)):
        tok = line.split()
        if len(tok) != width:
            raise InputError(f"frame {k + 1} has {len(tok)} values, expected {width} channels",
                             path=path, line=at)
        for t in tok:
            try:
                v = float(t)
            except ValueError:
                raise InputError(f"frame {k + 1}: not a number: {t[:40]!r}", path=path,
                                 line=at) from None
            if not math.isfinite(v) and not (allow_nan and math.isnan(v)):
                raise InputError(f"frame {k + 1}: NaN or infinite value {t!r}", path=path,
                                 line=at)
    if allow_nan:
        return
    raise InputError("malformed MOTION data", path=path,
                     line=linenos[0] if linenos else 1)  # pragma: no cover


def _euler_quats(angles: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """``q = R_axes[0] · R_axes[1] · R_axes[2]`` for angles ``[3, F, J]`` (radians).

    ``axes[j]`` is a permutation of (0, 1, 2) (X, Y, Z); returns ``[F, J, 4]``. Closed
    form per order, with ``e = ±1`` the parity of the permutation (``e_a × e_b = e e_c``)::

        w   = ca cb cc - e sa sb sc        x_a = sa cb cc + e ca sb sc
        x_b = ca sb cc - e sa cb sc        x_c = ca cb sc + e sa sb cc
    """
    _, f, j = angles.shape
    half = 0.5 * angles
    c, s = np.cos(half), np.sin(half)
    q = np.empty((f, j, 4))
    keys = [tuple(int(v) for v in r) for r in axes]
    for key in set(keys):
        idx = [k for k, kk in enumerate(keys) if kk == key]
        sel = slice(idx[0], idx[-1] + 1) if idx == list(range(idx[0], idx[-1] + 1)) else idx
        ca, cb, cc = c[:, :, sel]
        sa, sb, sc = s[:, :, sel]
        e = 1.0 if key in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
        a, b, cx = key
        cacb, sasb = ca * cb, sa * sb
        q[:, sel, 0] = cacb * cc - e * sasb * sc
        q[:, sel, 1 + a] = sa * cb * cc + e * ca * sb * sc
        q[:, sel, 1 + b] = ca * sb * cc - e * sa * cb * sc
        q[:, sel, 1 + cx] = cacb * sc + e * sasb * cc
    return q


def parse_bvh(text: str, *, path: str = "<bvh>", fps: float | None = None,
              unit: float | str | None = "auto", up: str | None = None,
              name: str = "", allow_nan: bool = False) -> Motion:
    """Build a :class:`Motion` from BVH text (see :func:`read_bvh`)."""
    m = _MOTION_RE.search(text)
    if m is None:
        if not text.lstrip().startswith("HIERARCHY"):
            raise InputError("not a BVH file: no HIERARCHY", path=path, line=1)
        raise InputError("truncated file: no MOTION section", path=path,
                         line=text.count("\n") + 1)
    header = text[:m.start()]
    motion_line = header.count("\n") + 1
    try:
        names, parents, offsets, channels = _parse_hierarchy(_Tokens(header, path))
    except RecursionError:
        raise InputError("HIERARCHY nested too deeply", path=path, line=1) from None
    lines = text[m.end():].split("\n")
    n, ft, start, ft_text = _motion_header(lines, 1, path, motion_line)
    start_line = motion_line + start
    if fps is None:
        if not (ft > 0 and math.isfinite(ft)):
            raise InputError(f"bad Frame Time {ft_text!r} ({_FPS_HOW})", path=path,
                             line=start_line - 1)
        rate = 1.0 / ft
        if not math.isfinite(rate):
            raise InputError(f"bad Frame Time {ft_text!r} ({_FPS_HOW})", path=path,
                             line=start_line - 1)
        if not _MIN_FPS <= rate <= _MAX_FPS:
            raise InputError(f"implausible Frame Time {ft_text!r} ({rate:.3g} fps, outside "
                             f"{_MIN_FPS:g}-{_MAX_FPS:g}; {_FPS_HOW})", path=path,
                             line=start_line - 1)
        if abs(rate - round(rate)) <= 1e-4 * rate:
            rate = float(round(rate))
    else:
        rate = float(fps)
    # Blank lines between frames are whitespace, not frames; keep each row's line number.
    numbered = [(start_line + k, r) for k, r in enumerate(lines[start:]) if r.strip()]
    rows = [r for _, r in numbered]
    linenos = [k for k, _ in numbered]
    width = sum(len(c) for c in channels)
    if len(rows) < n:
        raise InputError(f"truncated MOTION section: Frames: {n} but {len(rows)} frame lines",
                         path=path, line=linenos[-1] + 1 if linenos else start_line)
    if len(rows) > n:
        raise InputError(f"Frames: {n} but more frame lines follow", path=path,
                         line=linenos[n])
    if n and width:
        data = None
        try:
            data = np.loadtxt(rows, dtype=np.float64, comments=None, ndmin=2)
        except ValueError:
            pass
        if data is None or data.shape != (n, width) or not (
                np.isfinite(data).all() or (allow_nan and not np.isinf(data).any())):
            _locate_bad(rows, linenos, width, path, allow_nan)
            if data is None or data.shape != (n, width):
                raise InputError("malformed MOTION data", path=path, line=start_line)
    else:
        if width == 0 and any(r.strip() for r in rows):
            _locate_bad(rows, linenos, width, path)
        data = np.zeros((n, width))
    return _build(names, parents, offsets, channels, data, rate, unit, up, path, name)


def _reroot(names, parents, offsets, channels, root_t, rot, tracks):
    """Drop a static root whose only child carries the travel (exact).

    The root's constant rotation ``R0`` and position ``p0`` fold into the child:
    world rotation ``R0 · R_c(f)``, world position ``p0 + R0 · t_c(f)``.
    """
    n = rot.shape[0]
    kids = [j for j in range(1, len(names)) if parents[j] == 0]
    if n < 2 or len(kids) != 1 or kids[0] not in tracks or not channels[kids[0]]:
        return None
    if np.ptp(root_t, axis=0).max() != 0 or np.ptp(rot[:, 0], axis=0).max() != 0:
        return None
    c = kids[0]
    r0 = rot[0, 0]
    new_root = root_t[0] + quat.qrot(np.broadcast_to(r0, (n, 4)), tracks.pop(c))
    rot = rot.copy()
    rot[:, c] = quat.qmul(np.broadcast_to(r0, (n, 4)), rot[:, c])
    keep = list(range(1, len(names)))
    parents = np.array([-1] + [int(parents[j]) - 1 for j in keep[1:]])
    tracks = {j - 1: t for j, t in tracks.items()}
    return ([names[j] for j in keep], parents, offsets[keep], [channels[j] for j in keep],
            new_root, rot[:, keep], tracks)


def _build(names, parents, offsets, channels, data, rate, unit, up, path, name) -> Motion:
    n = data.shape[0]
    j_count = len(names)
    parents = np.array(parents)
    col, c0 = [], 0
    for ch in channels:
        col.append(c0)
        c0 += len(ch)
    # Positions: channel values replace the offset (file units). Constant ones fold
    # into the offset; varying ones become the joint's translation track.
    root_t = np.broadcast_to(offsets[0], (n, 3)).copy()
    offsets = offsets.copy()
    tracks: dict[int, np.ndarray] = {}
    for j, ch in enumerate(channels):
        pos = [(ci, _CHANNELS[c][1]) for ci, c in enumerate(ch, col[j]) if c.endswith("position")]
        if not pos:
            continue
        t = np.broadcast_to(offsets[j], (n, 3)).copy()
        for c, ax in pos:
            t[:, ax] = data[:, c]
        if j == 0:
            root_t = t
        elif n:
            tracks[j] = t
    # A track that varies by less than 1e-6 of the skeleton's size is print rounding (an
    # exporter's 6 decimals, Blender's for one): it folds into the offset as its mean.
    size = float(np.linalg.norm(offsets[1:], axis=1).sum()) or 1.0   # all bone lengths
    for j in list(tracks):
        t = tracks[j]
        spread = float(np.ptp(t, axis=0).max())
        if spread <= 1e-6 * size:
            offsets[j] = t.mean(axis=0) if spread else t[0]
            del tracks[j]
        else:
            offsets[j] = t[0]
    # Rotations, all joints at once.
    axes = np.tile(np.arange(3), (j_count, 1))
    angles = np.zeros((3, n, j_count))
    for j, ch in enumerate(channels):
        rch = [(c, _CHANNELS[ch_][1]) for c, ch_ in enumerate(ch, col[j])
               if ch_.endswith("rotation")]
        if not rch:
            continue
        # Missing axes (1 or 2 rotation channels) follow with zero angles.
        used = [ax for _, ax in rch]
        axes[j] = used + [ax for ax in range(3) if ax not in used]
        for k, (c, _) in enumerate(rch):
            angles[k, :, j] = data[:, c]
    rot = _euler_quats(np.deg2rad(angles), axes)
    end = np.array([len(c) == 0 for c in channels])
    rot[:, end] = quat.identity()
    rerooted = _reroot(names, parents, offsets, channels, root_t, rot, tracks)
    if rerooted is not None:
        names, parents, offsets, channels, root_t, rot, tracks = rerooted
    tj = tuple(sorted(tracks))
    tr = np.stack([tracks[j] for j in tj], axis=1) if tj else None
    sk = Skeleton(names=tuple(names), parents=parents, offsets=offsets,
                  channels=tuple(channels), unit=1.0, up="y")
    raw = Motion(skeleton=sk, fps=rate, root_positions=root_t, rotations=rot, name=name,
                 translation_joints=tj, translations=tr)
    if up is not None and up not in ("y", "z"):
        raise InputError(f"up must be 'y' or 'z', got {up!r}", path=path)
    given: float | None = None
    if unit is not None and unit != "auto":
        if isinstance(unit, str):
            key = units.UNIT_NAMES.get(unit.lower())
            if key is None:
                raise InputError(f"unit must be a number (metres per file unit), 'auto' or "
                                 f"one of {', '.join(sorted(units.UNIT_NAMES))}, got {unit!r}",
                                 path=path)
            given = units.UNITS[key]
        else:
            given = float(unit)
            if not (given > 0 and math.isfinite(given)):
                raise InputError(f"unit must be positive, got {unit!r}", path=path)
    conv = units.detect(raw, up=up, unit=given)
    u, up = conv.unit, conv.up
    offsets_m = offsets * u
    root_m = root_t * u
    tr_m = tr * u if tr is not None else None
    if up == "z":
        offsets_m, root_m, rot = _z_to_y(offsets_m), _z_to_y(root_m), _z_to_y(rot)
        if tr_m is not None:
            tr_m = _z_to_y(tr_m)
    sk = Skeleton(names=tuple(names), parents=parents, offsets=offsets_m,
                  channels=tuple(channels), unit=u, up=up, unit_rule=conv.unit_rule,
                  up_rule=conv.up_rule)
    return Motion(skeleton=sk, fps=rate, root_positions=root_m, rotations=rot, name=name,
                  translation_joints=tj, translations=tr_m)


def read_bvh(path: str | os.PathLike[str], *, fps: float | None = None,
             unit: float | str | None = "auto", up: str | None = None,
             allow_nan: bool = False) -> Motion:
    """Read a BVH file.

    Parameters
    ----------
    path : path-like
    fps : float, optional
        Frames per second, overriding the file's ``Frame Time``.
    unit : float, str or "auto"
        Metres per file unit, a unit name (``"m"``, ``"cm"``, ``"mm"``, ``"inch"``,
        ``"cmu"``), or ``"auto"`` (or None) to infer it from the motion (see
        :mod:`dancegraph.motion.units`).
    up : {"y", "z"}, optional
        The file's up axis; default: detected from the motion (standing frame), else
        from the rest pose.
    allow_nan : bool
        Accept ``nan`` frame values (missing frames) instead of raising; they give NaN
        frames, which :func:`dancegraph.motion.glitch.clean` cuts out.

    Returns
    -------
    Motion
        Y up, metres; ``skeleton.unit``, ``skeleton.up`` and ``skeleton.channels``
        record the file's layout for :func:`save_bvh`.

    Examples
    --------
    >>> m = read_bvh("cmu_60_10_daz.bvh", fps=60)     # doctest: +SKIP
    >>> m.n_frames                                     # doctest: +SKIP
    1198
    """
    if fps is not None and not (float(fps) > 0 and math.isfinite(float(fps))):
        raise InputError(f"fps must be positive, got {fps}", path=path)
    text = _read_text(path)
    return parse_bvh(text, path=os.fspath(path), fps=fps, unit=unit, up=up,
                     name=Path(path).stem, allow_nan=allow_nan)
