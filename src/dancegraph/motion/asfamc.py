"""Acclaim ASF (skeleton) and AMC (motion) files, as the CMU database publishes them.

The ASF describes the rest pose in *global* coordinates: each bone has a unit
``direction``, a ``length`` and an ``axis`` (the orientation ``C`` of the bone's local
frame, with its rotation order). An AMC frame gives, per bone, the rotation ``M``
about that local frame, so the bone's world rotation relative to the rest pose is::

    G_bone = G_parent · C · M · C⁻¹

dancegraph folds the axis frames in at load time: the local (parent-relative)
rotation of the joint is ``q = C · M · C⁻¹`` and the joint offsets are the rest-pose
bone vectors, so the result is a plain :class:`~dancegraph.motion.skeleton.Motion`.

Rotation orders follow Acclaim: the first listed axis is applied first, so ``dof rx ry
rz`` gives ``M = Rz · Ry · Rx`` and ``axis 0 0 20 XYZ`` gives ``C = Rz(20) · Ry(0) ·
Rx(0)`` (the three numbers are always the x, y, z angles).

Each bone becomes a joint at the bone's *start* (``lfemur`` is the hip, ``ltibia`` the
knee); a leaf bone also gets an end site ``<bone>_end`` at its tip. The root joint is
``root``. Units: ``length L`` means one file unit is ``1/L`` inch
(``0.0254 / L`` metres; CMU's ``length 0.45`` is 0.05644 m); ``angle deg|rad``.
The ASF root ``position`` is ignored (AMC root translations are absolute).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import quat
from .skeleton import Motion, Skeleton

__all__ = ["Asf", "read_asf", "load_amc", "parse_amc"]

_ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
_JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
_DOF_NAMES = {"rx", "ry", "rz", "tx", "ty", "tz"}
_INT_RE = re.compile(r"^\s*\d+\s*$")


@dataclass
class _Bone:
    name: str
    line: int
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()


@dataclass
class Asf:
    """A parsed ASF file (see :func:`read_asf`).

    ``skeleton`` is the dancegraph skeleton; ``dofs`` maps each bone (and ``root``)
    to its AMC value order (``("rx", "ry", "rz")``, root: ``("tx", ..., "rz")``);
    ``axes`` maps each bone to its axis-frame quaternion ``C``; ``joint`` maps a bone
    to its joint index; ``degrees`` is the ASF angle unit.
    """

    path: str
    skeleton: Skeleton
    dofs: dict[str, tuple[str, ...]]
    axes: dict[str, np.ndarray]
    joint: dict[str, int]
    degrees: bool
    unit: float


def _axis_quat(angles: np.ndarray, order: str, degrees: bool) -> np.ndarray:
    """``C = R_order[2] · R_order[1] · R_order[0]`` from x, y, z angles."""
    idx = ["XYZ".index(c) for c in order]
    a = np.asarray(angles, dtype=np.float64)[idx]
    return quat.from_euler(a[::-1], order[::-1], degrees=degrees)


def _floats(tokens: list[str], n: int, path: str, line: int, what: str) -> np.ndarray:
    if len(tokens) < n:
        raise InputError(f"{what}: expected {n} numbers, found {len(tokens)}", path=path,
                         line=line)
    try:
        vals = [float(t) for t in tokens[:n]]
    except ValueError:
        raise InputError(f"{what}: not a number in {' '.join(tokens[:n])!r}", path=path,
                         line=line) from None
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f"{what}: NaN or infinite value", path=path, line=line)
    return np.array(vals)


def _read_text(path: str | os.PathLike[str]) -> str:
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}", path=p) from None
    if not data.strip():
        raise InputError("file is empty", path=p, line=1)
    if b"\x00" in data:
        line = data[: data.index(b"\x00")].count(b"\n") + 1
        raise InputError("binary data (NUL byte) in a text file", path=p, line=line)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError("not a text file (invalid UTF-8)", path=p, line=line) from None


def read_asf(path: str | os.PathLike[str]) -> Asf:
    """Read an Acclaim ASF skeleton.

    Parameters
    ----------
    path : path-like
        The ``.asf`` file.

    Returns
    -------
    Asf
        With ``skeleton`` in metres (Y up), joint ``root`` first.

    Raises
    ------
    InputError
        On a malformed file (``path:line: reason``), e.g. one without ``:root``.

    Examples
    --------
    A one-bone skeleton (CMU's ``05.asf`` reads the same way, ``('root', 'lhipjoint',
    'lfemur', ...)``); ``length 0.45`` is CMU's unit, so the 7-unit thigh is 0.395 m:

    >>> from pathlib import Path
    >>> _ = Path("leg.asf").write_text('''
    ... :units
    ...   length 0.45
    ... :root
    ...   order TX TY TZ RX RY RZ
    ... :bonedata
    ...   begin
    ...     name lfemur
    ...     direction 0 -1 0
    ...     length 7.0
    ...     axis 0 0 0 XYZ
    ...     dof rx
    ...   end
    ... :hierarchy
    ...   begin
    ...     root lfemur
    ...   end
    ... ''')
    >>> asf = read_asf("leg.asf")
    >>> asf.skeleton.names
    ('root', 'lfemur', 'lfemur_end')
    >>> asf.skeleton.offsets[2].round(3).tolist()
    [0.0, -0.395, 0.0]
    """
    spath = os.fspath(path)
    text = _read_text(path)
    section = ""
    length_mult, degrees = 1.0, True
    root_order: tuple[str, ...] = ()
    root_axis, root_orient = "XYZ", np.zeros(3)
    root_line = 0
    bones: dict[str, _Bone] = {}
    cur: _Bone | None = None
    in_bone = False
    children: dict[str, list[str]] = {}
    child_line: dict[str, int] = {}
    for ln, raw in enumerate(text.splitlines(), 1):
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        if s.startswith(":"):
            kw, *rest = s.split()
            section = kw.lower()
            if section == ":root":
                root_line = ln
            continue
        tok = s.split()
        key = tok[0].lower()
        if section == ":units":
            if key == "length":
                length_mult = float(_floats(tok[1:], 1, spath, ln, "length unit")[0])
                if length_mult <= 0:
                    raise InputError("length unit must be positive", path=spath, line=ln)
            elif key == "angle":
                if len(tok) < 2 or tok[1].lower() not in ("deg", "rad"):
                    raise InputError("angle unit must be deg or rad", path=spath, line=ln)
                degrees = tok[1].lower() == "deg"
        elif section == ":root":
            if key == "order":
                root_order = tuple(t.lower() for t in tok[1:])
                if not root_order or any(t not in _DOF_NAMES for t in root_order):
                    raise InputError(f"bad root order {' '.join(tok[1:])!r}", path=spath, line=ln)
            elif key == "axis":
                root_axis = tok[1].upper() if len(tok) > 1 else ""
                if sorted(root_axis) != ["X", "Y", "Z"]:
                    raise InputError(f"bad root axis order {root_axis!r}", path=spath, line=ln)
            elif key == "orientation":
                root_orient = _floats(tok[1:], 3, spath, ln, "root orientation")
        elif section == ":bonedata":
            if key == "begin":
                if in_bone:
                    raise InputError("'begin' inside a bone (missing 'end')", path=spath, line=ln)
                in_bone, cur = True, _Bone(name="", line=ln)
                continue
            if not in_bone or cur is None:
                raise InputError(f"{tok[0]!r} outside a begin/end bone block", path=spath,
                                 line=ln)
            if key == "end":
                if not cur.name:
                    raise InputError("bone without a name", path=spath, line=cur.line)
                if cur.name in bones or cur.name == "root":
                    raise InputError(f"duplicate bone {cur.name!r}", path=spath, line=cur.line)
                bones[cur.name] = cur
                in_bone, cur = False, None
            elif key == "name":
                if len(tok) < 2:
                    raise InputError("bone name missing", path=spath, line=ln)
                cur.name = tok[1]
            elif key == "direction":
                d = _floats(tok[1:], 3, spath, ln, "bone direction")
                n = float(np.linalg.norm(d))
                cur.direction = d / n if n > 0 else d
            elif key == "length":
                cur.length = float(_floats(tok[1:], 1, spath, ln, "bone length")[0])
            elif key == "axis":
                cur.axis = _floats(tok[1:], 3, spath, ln, "bone axis")
                order = tok[4].upper() if len(tok) > 4 else "XYZ"
                if sorted(order) != ["X", "Y", "Z"]:
                    raise InputError(f"bad axis order {order!r}", path=spath, line=ln)
                cur.axis_order = order
            elif key == "dof":
                dof = tuple(t.lower() for t in tok[1:])
                bad = [t for t in dof if t not in _DOF_NAMES]
                if bad:
                    raise InputError(f"unsupported dof {bad[0]!r}", path=spath, line=ln)
                if any(t.startswith("t") for t in dof):
                    raise InputError("translation dofs on a bone are not supported",
                                     path=spath, line=ln)
                cur.dof = dof
        elif section == ":hierarchy":
            if key in ("begin", "end"):
                continue
            if tok[0] in children:
                children[tok[0]].extend(tok[1:])
            else:
                children[tok[0]] = list(tok[1:])
            for c in tok[1:]:
                child_line[c] = ln
    if in_bone:
        raise InputError("bone block not closed with 'end'", path=spath,
                         line=cur.line if cur else None)
    if not root_line:
        raise InputError("no :root section (not an ASF skeleton?)", path=spath, line=1)
    if not root_order:
        root_order = ("tx", "ty", "tz", "rx", "ry", "rz")
    if not children:
        raise InputError("no :hierarchy section", path=spath, line=len(text.splitlines()))

    unit = 0.0254 / length_mult
    names, parents, offsets, channels = ["root"], [-1], [np.zeros(3)], [_ROOT_CHANNELS]
    joint = {"root": 0}
    seen = {"root"}

    def visit(parent_name: str, parent_idx: int) -> None:
        for c in children.get(parent_name, []):
            if c not in bones:
                raise InputError(f"hierarchy names unknown bone {c!r}", path=spath,
                                 line=child_line.get(c))
            if c in seen:
                raise InputError(f"bone {c!r} appears twice in the hierarchy", path=spath,
                                 line=child_line.get(c))
            seen.add(c)
            pb = bones.get(parent_name)
            off = pb.direction * pb.length * unit if pb is not None else np.zeros(3)
            joint[c] = len(names)
            names.append(c)
            parents.append(parent_idx)
            offsets.append(off)
            channels.append(_JOINT_CHANNELS)
            if not children.get(c):
                names.append(c + "_end")
                parents.append(joint[c])
                offsets.append(bones[c].direction * bones[c].length * unit)
                channels.append(())
            else:
                visit(c, joint[c])

    try:
        visit("root", 0)
    except RecursionError:
        raise InputError("hierarchy nested too deeply", path=spath, line=1) from None
    skel = Skeleton(names=tuple(names), parents=np.array(parents), offsets=np.array(offsets),
                    channels=tuple(channels), unit=unit, up="y")
    dofs = {"root": root_order}
    axes = {"root": _axis_quat(root_orient, root_axis, degrees)}
    for name in joint:
        if name != "root":
            dofs[name] = bones[name].dof
            axes[name] = _axis_quat(bones[name].axis, bones[name].axis_order, degrees)
    return Asf(path=spath, skeleton=skel, dofs=dofs, axes=axes, joint=joint, degrees=degrees,
               unit=unit)


def _dof_rotation(values: np.ndarray, dof: tuple[str, ...], degrees: bool) -> np.ndarray:
    """``M`` from per-frame values ``[F, len(dof)]``: first dof applied first."""
    rot = [(d[1].upper(), k) for k, d in enumerate(dof) if d.startswith("r")]
    if not rot:
        return quat.identity((values.shape[0],))
    scale = math.pi / 360.0 if degrees else 0.5
    out = None
    for axis, k in rot:
        half = values[:, k] * scale
        q = np.zeros((values.shape[0], 4))
        q[:, 0] = np.cos(half)
        q[:, 1 + "XYZ".index(axis)] = np.sin(half)
        out = q if out is None else quat.qmul(q, out)
    return out


def _header_end(lines: list[str], path: str) -> tuple[int, bool | None]:
    degrees: bool | None = None
    for i, raw in enumerate(lines):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            kw = s.split()[0].upper()
            if kw == ":DEGREES":
                degrees = True
            elif kw == ":RADIANS":
                degrees = False
            continue
        if _INT_RE.match(s):
            return i, degrees
        raise InputError(f"expected a frame number, found {s[:40]!r}", path=path, line=i + 1)
    raise InputError("no frames in AMC file", path=path, line=len(lines))


def _fast_values(lines: list[str], start: int, asf: Asf, allow_nan: bool = False
                 ) -> tuple[list[str], np.ndarray] | None:
    """Parse a regular AMC body (same bone list every frame) in a few numpy calls.

    Each bone's column of lines goes through one ``np.loadtxt`` call (C speed, exact
    value count per line). Returns ``(bone order, values [F, total dofs])`` or None
    when anything is irregular
    (the caller then runs the line-by-line parser, which reports the exact problem).
    """
    body = lines[start:]
    while body and not body[-1].strip():
        body.pop()
    order: list[str] = []
    for raw in body[1:]:
        s = raw.split(None, 1)
        if not s or _INT_RE.match(raw):
            break
        order.append(s[0])
    block = len(order) + 1
    if not order or len(body) % block or len(set(order)) != len(order):
        return None
    if any(b not in asf.dofs for b in order):
        return None
    n_frames = len(body) // block
    grid = np.array(body, dtype=object).reshape(n_frames, block)
    heads = [r.split(None, 1) for r in grid[:, 0]]
    if any(len(h) != 1 for h in heads):
        return None
    try:
        nums = np.array([int(h[0]) for h in heads], dtype=np.int64)
    except (ValueError, OverflowError):
        return None
    if np.any(np.diff(nums) != 1):
        return None
    cols = []
    for k, bone in enumerate(order):
        n = len(asf.dofs[bone])
        joined = "\n" + "\n".join(grid[:, k + 1].tolist())
        name = "\n" + bone + " "
        if joined.count(name) != n_frames:
            return None
        values = joined.replace(name, "\n").split("\n")[1:]
        if n == 0:
            if any(v.strip() for v in values):
                return None
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                v = np.loadtxt(values, dtype=np.float64, comments=None, ndmin=2)
        except ValueError:
            return None
        if v.shape != (n_frames, n):
            return None
        cols.append(v)
    vals = np.concatenate(cols, axis=1) if cols else np.zeros((n_frames, 0))
    if not np.all(np.isfinite(vals)) and not (allow_nan and not np.isinf(vals).any()):
        return None
    return order, vals


def _slow_values(lines: list[str], start: int, asf: Asf, path: str, allow_nan: bool = False
                 ) -> dict[str, np.ndarray]:
    """Line-by-line AMC parser with precise error messages."""
    frames: list[dict[str, list[float]]] = []
    last_num: int | None = None
    frame_line = 0
    required = [b for b, d in asf.dofs.items() if d]

    def close() -> None:
        if frames:
            missing = [b for b in required if b not in frames[-1]]
            if missing:
                raise InputError(f"frame {last_num} lacks bone {missing[0]!r}"
                                 f" ({len(missing)} of {len(required)} bones missing)",
                                 path=path, line=frame_line)

    for i in range(start, len(lines)):
        s = lines[i].strip()
        ln = i + 1
        if not s:
            continue
        tok = s.split()
        if len(tok) == 1 and _INT_RE.match(s):
            num = int(tok[0])
            close()
            if last_num is not None and num != last_num + 1:
                raise InputError(f"frame number {num} does not follow {last_num}", path=path,
                                 line=ln)
            last_num, frame_line = num, ln
            frames.append({})
            continue
        name = tok[0]
        if name not in asf.dofs:
            raise InputError(f"bone {name!r} is not in the skeleton {Path(asf.path).name}",
                             path=path, line=ln)
        n = len(asf.dofs[name])
        if len(tok) - 1 != n:
            raise InputError(f"bone {name!r} has {len(tok) - 1} values, expected {n}",
                             path=path, line=ln)
        if name in frames[-1]:
            raise InputError(f"bone {name!r} twice in frame {last_num}", path=path, line=ln)
        try:
            vals = [float(t) for t in tok[1:]]
        except ValueError:
            bad = next(t for t in tok[1:] if not _is_float(t))
            raise InputError(f"bone {name!r}: not a number: {bad[:30]!r}", path=path,
                             line=ln) from None
        if not all(math.isfinite(v) or (allow_nan and math.isnan(v)) for v in vals):
            raise InputError(f"bone {name!r}: NaN or infinite value", path=path, line=ln)
        frames[-1][name] = vals
    close()
    out: dict[str, np.ndarray] = {}
    for b, d in asf.dofs.items():
        if d:
            out[b] = np.array([f[b] for f in frames], dtype=np.float64).reshape(len(frames),
                                                                               len(d))
    return out


def _is_float(t: str) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


def parse_amc(text: str, asf: Asf, *, path: str = "<amc>", fps: float = 120.0,
              name: str = "", allow_nan: bool = False) -> Motion:
    """Build a :class:`Motion` from AMC text and its parsed ASF (see :func:`load_amc`)."""
    lines = text.splitlines()
    start, amc_degrees = _header_end(lines, path)
    degrees = asf.degrees if amc_degrees is None else amc_degrees
    fast = _fast_values(lines, start, asf, allow_nan)
    if fast is not None and set(b for b, d in asf.dofs.items() if d) <= set(fast[0]):
        order, vals = fast
        values, k = {}, 0
        for b in order:
            n = len(asf.dofs[b])
            values[b] = vals[:, k:k + n]
            k += n
    else:
        values = _slow_values(lines, start, asf, path, allow_nan)
    n_frames = len(next(iter(values.values()))) if values else 0
    if n_frames == 0:
        raise InputError("no frames in AMC file", path=path, line=len(lines))
    sk = asf.skeleton
    rot = quat.identity((n_frames, sk.n_joints))
    root_pos = np.zeros((n_frames, 3))
    for bone, j in asf.joint.items():
        dof = asf.dofs[bone]
        if not dof:
            continue
        v = values[bone]
        m = _dof_rotation(v, dof, degrees)
        c = asf.axes[bone]
        rot[:, j] = quat.qmul(quat.qmul(c, m), quat.qconj(c))
        if bone == "root":
            for k, d in enumerate(dof):
                if d.startswith("t"):
                    root_pos[:, "xyz".index(d[1])] = v[:, k] * asf.unit
    if not allow_nan and not np.all(np.isfinite(rot)):  # pragma: no cover - inputs are finite
        raise InputError("rotations are not finite", path=path)
    return Motion(skeleton=sk, fps=fps, root_positions=root_pos, rotations=rot, name=name)


def load_amc(path: str | os.PathLike[str], asf: str | os.PathLike[str] | Asf, *,
             fps: float | None = None, allow_nan: bool = False) -> Motion:
    """Read an AMC motion with its ASF skeleton.

    Parameters
    ----------
    path : path-like
        The ``.amc`` file (``:FULLY-SPECIFIED``; ``:DEGREES`` or ``:RADIANS``).
    asf : path-like or Asf
        Its skeleton file (or one already read with :func:`read_asf`).
    fps : float, optional
        Frame rate; AMC files carry none. Default 120 (CMU's usual rate; CMU subject 60
        is 60 fps).
    allow_nan : bool
        Accept ``nan`` values (a capture's missing frames) instead of raising; they give
        NaN frames, which :func:`dancegraph.motion.glitch.clean` cuts out (the library
        loader does so).

    Returns
    -------
    Motion
        Y up, metres, axis frames folded into plain parent-relative rotations; named by
        the file stem.

    Examples
    --------
    CMU's ``load_amc("05_02.amc", "05.asf")`` gives 1123 frames at 120 fps; here two
    frames on a one-bone skeleton (the ASF of :func:`read_asf`'s example), the thigh
    swung forward by 90 degrees on the second:

    >>> from pathlib import Path
    >>> _ = Path("leg.asf").write_text(
    ...     ":units\\n length 0.45\\n:root\\n order TX TY TZ RX RY RZ\\n:bonedata\\n begin\\n"
    ...     " name lfemur\\n direction 0 -1 0\\n length 7.0\\n axis 0 0 0 XYZ\\n dof rx\\n end\\n"
    ...     ":hierarchy\\n begin\\n root lfemur\\n end\\n")
    >>> _ = Path("swing.amc").write_text(
    ...     ":FULLY-SPECIFIED\\n:DEGREES\\n1\\nroot 0 17 0 0 0 0\\nlfemur 0\\n"
    ...     "2\\nroot 0 17 0 0 0 0\\nlfemur -90\\n")
    >>> m = load_amc("swing.amc", "leg.asf", fps=60)
    >>> m.name, m.n_frames, m.fps
    ('swing', 2, 60.0)
    >>> from dancegraph.motion.kinematics import forward_kinematics
    >>> forward_kinematics(m)[:, 2].round(3).tolist()      # the knee, Y up, metres
    [[0.0, 0.564, 0.0], [0.0, 0.96, 0.395]]
    """
    a = asf if isinstance(asf, Asf) else read_asf(asf)
    rate = 120.0 if fps is None else float(fps)
    if not rate > 0 or not math.isfinite(rate):
        raise InputError(f"fps must be positive, got {fps}", path=path)
    text = _read_text(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return parse_amc(text, a, path=os.fspath(path), fps=rate, name=Path(path).stem,
                         allow_nan=allow_nan)
