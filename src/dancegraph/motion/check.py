"""``dancegraph library check``: what a library's clips look like once loaded.

:func:`check_library` loads a library folder as :func:`~dancegraph.motion.library.load_library`
does and describes every clip file: format, skeleton, joints mapped to the humanoid roles
(and unmapped), unit and the rule that chose it, standing height, frame rate and where it
came from, duration, up axis, root travel, the share of frames with a foot on the floor,
glitch repairs and cut frames, parts too short to keep, and anything suspicious:

* a standing height outside 1.2–2.2 m (a wrong unit, or not a person);
* a root that never moves (travel under 5 cm and a vertical range under 2 cm: the travel
  is in another joint, or the clip is a still pose);
* feet below the floor (the lowest foot point more than 5 cm under y = 0 in most frames);
* no legs found.

Glitches repaired or cut and parts too short to keep are listed as notes (the clip is
still usable). A clip file that cannot be read at all is listed as unusable with its
one-line error (:attr:`LibraryCheck.unusable`; the library loads without it, unless
strict).

The subfolders: a library without ``"recursive": true`` does not read them, and those
holding clip files are listed as not read (:attr:`LibraryCheck.subfolders`); a recursive
one lists each subfolder read with its clip files (:attr:`LibraryCheck.subfolders_read`)
and any folder link it did not follow again (:attr:`LibraryCheck.not_read`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import quat
from .joints import HUMANOID_ROLES, map_roles
from .kinematics import forward_kinematics
from .library import CLIP_EXTENSIONS, Library, clip_subfolders, load_library
from .retarget_byname import rest_corrections
from .skeleton import Motion
from .units import standing_height

__all__ = ["ClipCheck", "LibraryCheck", "check_library", "HEIGHT_RANGE", "describe_clip"]

HEIGHT_RANGE = (1.2, 2.2)
"""Plausible standing heights in metres; outside is suspicious."""
_CONTACT_HEIGHT = 0.05      # metres above the clip's floor
_CONTACT_SPEED = 0.5        # metres per second, horizontal


@dataclass
class ClipCheck:
    """The check of one clip file; :meth:`to_json` gives the fields of ``--json``."""

    clip: str
    file: str
    format: str
    skeleton: str
    joints: int
    roles_mapped: dict[str, str]
    roles_unmapped: list[str]
    unit_m: float
    unit_rule: str
    up: str
    up_rule: str
    height_m: float | None
    fps: float
    fps_source: str
    seconds: float
    frames: int
    root_travel_m: float
    contact_share: float
    repaired: list[list[int]]
    cut: list[list]
    pieces: list[list[int]]
    retargeting: str
    suspicious: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    too_short_for_a_segment: list[str] = field(default_factory=list)

    @property
    def usable(self) -> bool:
        """True when nothing is suspicious."""
        return not self.suspicious

    def to_json(self) -> dict:
        """A JSON-ready dict of every field."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__} | {
            "usable": self.usable}


@dataclass
class LibraryCheck:
    """All clips of a library folder (see :func:`check_library`)."""

    folder: str
    reference: str
    clips: list[ClipCheck]
    library: Library
    reference_rule: str = ""
    """Why ``reference`` is the reference (:attr:`Library.reference_rule`)."""
    unusable: list[tuple[str, str]] = field(default_factory=list)
    """Clip files that cannot be read: (file name, its one-line error)."""
    subfolders: list[tuple[str, int]] = field(default_factory=list)
    """Subfolders holding motion clip files, which a library without ``"recursive":
    true`` does not read: (folder name, clip files below it). Empty when recursive."""
    recursive: bool = False
    """The library reads its subfolders (``library.json``'s ``"recursive": true``)."""
    subfolders_read: list[tuple[str, int]] = field(default_factory=list)
    """Recursive: each subfolder holding clip files, by relative path, and how many clip
    files directly in it (usable or not)."""
    not_read: list[tuple[str, str]] = field(default_factory=list)
    """Recursive: subfolders not read and why (:attr:`Library.not_read`)."""

    @property
    def status(self) -> int:
        """0 when every clip is usable, 1 when something is suspicious or unreadable."""
        return 0 if all(c.usable for c in self.clips) and not self.unusable else 1

    def to_json(self) -> dict:
        """A JSON-ready dict: folder, reference, status, one object per clip, the
        unreadable clip files (``unusable``: file and error), ``recursive``, the
        subfolders with clips that are not read (``subfolders_not_read``: folder and
        clip files; empty when recursive), and when recursive the subfolders read
        (``subfolders_read``: folder and clip files) and the folder links not followed
        (``links_not_followed``: folder and why)."""
        return {"folder": self.folder, "reference": self.reference,
                "reference_rule": self.reference_rule, "status": self.status,
                "clips": [c.to_json() for c in self.clips],
                "unusable": [{"file": f, "error": e} for f, e in self.unusable],
                "recursive": self.recursive,
                "subfolders_read": [{"folder": d, "clip_files": n}
                                    for d, n in self.subfolders_read],
                "links_not_followed": [{"folder": d, "why": why}
                                       for d, why in self.not_read],
                "subfolders_not_read": [{"folder": d, "clip_files": n}
                                        for d, n in self.subfolders]}


def _contact_share(motion: Motion, pos: np.ndarray, feet: list[int]) -> float:
    if not feet or motion.n_frames < 2:
        return 0.0
    y = pos[:, feet, 1]
    floor = float(np.percentile(y.min(axis=1), 5))
    vel = np.zeros(y.shape)
    vel[1:] = np.linalg.norm(np.diff(pos[:, feet][..., [0, 2]], axis=0), axis=2) * motion.fps
    vel[0] = vel[1] if len(vel) > 1 else 0.0
    contact = (y - floor < _CONTACT_HEIGHT) & (vel < _CONTACT_SPEED)
    return float(contact.any(axis=1).mean())


def describe_clip(motion: Motion) -> dict:
    """Standing height, root travel, foot contact and floor facts of one loaded clip.

    Returns
    -------
    dict
        ``height_m`` (None without a head and feet), ``root_travel_m`` (path length of
        the root on the floor), ``root_range_y`` (vertical range, m), ``contact_share``
        and ``floor_m`` (median lowest foot height, m).
    """
    roles = map_roles(motion.skeleton).joints
    feet = sorted({roles[r] for r in ("left_ankle", "right_ankle", "left_toe", "right_toe")
                   if r in roles})
    pos = forward_kinematics(motion)
    floor_xz = motion.root_positions[:, [0, 2]]
    travel = float(np.linalg.norm(np.diff(floor_xz, axis=0), axis=1).sum()) \
        if motion.n_frames > 1 else 0.0
    floor = float(np.median(pos[:, feet, 1].min(axis=1))) if feet else float("nan")
    return {"height_m": standing_height(motion), "root_travel_m": travel,
            "root_range_y": float(np.ptp(motion.root_positions[:, 1])) if motion.n_frames
            else 0.0,
            "contact_share": _contact_share(motion, pos, feet), "floor_m": floor}


def check_library(folder: str | os.PathLike[str], *, skeleton: str | None = None,
                  strict: bool | None = None) -> LibraryCheck:
    """Load and check every clip of a library folder.

    Parameters
    ----------
    folder : path-like
    skeleton : str, optional
        The reference skeleton (as :func:`~dancegraph.motion.library.load_library`).
    strict : bool, optional
        Refuse a library with an unreadable clip (as ``load_library``'s ``strict``).

    Returns
    -------
    LibraryCheck
        One :class:`ClipCheck` per clip file, in file order.

    Raises
    ------
    LibraryError, InputError
        When the library cannot be loaded at all, or (strict) a clip cannot be read (the
        message names the file).
    """
    lib = load_library(folder, skeleton=skeleton, on_warning=lambda _m: None, strict=strict)

    def name_of(f: Path) -> str:      # the relative path when recursive, else the name
        return f.relative_to(lib.folder).as_posix() if lib.recursive else f.name

    out = []
    for src in lib.sources:
        m = src.motion
        sk = m.skeleton
        rm = map_roles(sk)
        facts = describe_clip(m)
        ends = int(sk.end_sites.sum())
        idx = [k for k, f in enumerate(lib.files) if f == src.file]
        how = sorted({lib.retargeting[k] for k in idx}) if idx else ["left out"]
        sus: list[str] = []
        h = facts["height_m"]
        if h is None:
            sus.append("no head and feet found: cannot tell the standing height")
        elif not HEIGHT_RANGE[0] <= h <= HEIGHT_RANGE[1]:
            sus.append(f"standing height {h:.2f} m is outside {HEIGHT_RANGE[0]:g}-"
                       f"{HEIGHT_RANGE[1]:g} m (wrong unit? pass unit in library.json)")
        if facts["root_travel_m"] < 0.05 and facts["root_range_y"] < 0.02:
            sus.append("the root never moves (is the travel in another joint, or is it a "
                       "still pose?)")
        if np.isfinite(facts["floor_m"]) and facts["floor_m"] < -0.05:
            sus.append(f"feet below the floor: the lowest foot is {-facts['floor_m']:.2f} m "
                       "under y = 0 in most frames")
        missing = [r for r in rm.missing if r in HUMANOID_ROLES]
        if any(r.endswith(("_hip", "_knee", "_ankle")) for r in missing):
            sus.append(f"legs not found ({', '.join(missing[:4])})")
        g = src.glitches
        notes: list[str] = []
        if g.repaired:
            notes.append(f"{len(g.repaired)} glitch(es) repaired by interpolation at frames "
                       + ", ".join(f"{a}-{b - 1}" if b - a > 1 else f"{a}"
                                   for a, b in g.repaired))
        cuts = [c for c in g.cut if c[2] != "too short"]
        if cuts:
            notes.append(f"{len(cuts)} part(s) cut: " + ", ".join(
                f"{why} at frames {a}-{b - 1}" if b > a else f"{why} at frame {a}"
                for a, b, why in cuts))
        short = [c for c in g.cut if c[2] == "too short"]
        if short:
            notes.append(f"{len(short)} part(s) too short for a segment left out: " + ", ".join(
                f"frames {a}-{b - 1}" for a, b, _ in short))
        if "by name" in how and (corr := rest_corrections(sk, lib.skeleton,
                                                            m.translation_joints)) is not None:
            ang = np.degrees(quat.qangle(corr, quat.identity()))
            k = int(np.argmax(ang))
            notes.append(f"rest pose differs from the reference's by up to {ang[k]:.1f} "
                         f"degrees (at {lib.skeleton.names[k]}); corrected per joint")
        if translation := [sk.names[j] for j in m.translation_joints]:
            notes.append(f"varying translation on {', '.join(translation[:3])} (kept as a "
                       "translation track, carried to the reference skeleton)")
        out.append(ClipCheck(
            clip=src.file.stem, file=name_of(src.file), format=src.format,
            skeleton=src.skeleton,
            joints=sk.n_joints - ends, roles_mapped=rm.describe(), roles_unmapped=missing,
            unit_m=sk.unit, unit_rule=sk.unit_rule or ("the ASF's units section"
                                                      if src.format == "amc" else ""),
            up=sk.up, up_rule=sk.up_rule or ("ASF/AMC is Y up" if src.format == "amc"
                                             else ""),
            height_m=h, fps=m.fps, fps_source=src.fps_source or "option",
            seconds=m.duration, frames=m.n_frames,
            root_travel_m=facts["root_travel_m"], contact_share=facts["contact_share"],
            repaired=[list(r) for r in g.repaired], cut=[list(c) for c in g.cut],
            pieces=[list(p) for p in g.pieces], retargeting=", ".join(how),
            suspicious=sus, notes=notes))
    per_folder: dict[str, int] = {}
    if lib.recursive:
        for f in sorted({s.file for s in lib.sources} | {f for f, _ in lib.skipped},
                        key=lambda f: f.relative_to(lib.folder).parts):
            sub = f.parent.relative_to(lib.folder).as_posix()
            if sub != "." and f.suffix.lower() in CLIP_EXTENSIONS:
                per_folder[sub] = per_folder.get(sub, 0) + 1
    return LibraryCheck(folder=str(Path(folder)), reference=lib.reference, clips=out,
                        library=lib, unusable=[(name_of(f), why) for f, why in lib.skipped],
                        reference_rule=lib.reference_rule, recursive=lib.recursive,
                        subfolders=[] if lib.recursive
                        else clip_subfolders(Path(folder).expanduser()),
                        subfolders_read=sorted(per_folder.items(),
                                               key=lambda x: x[0].split("/")),
                        not_read=list(lib.not_read))
