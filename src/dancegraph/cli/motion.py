"""Subcommands of the ``motion`` part of dancegraph: ``convert`` and ``info``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_force, print_json, warn


def _add_input(p: argparse.ArgumentParser) -> None:
    p.add_argument("--asf", metavar="ASF",
                   help="ASF skeleton of an AMC file (default: <subject>.asf beside it)")
    p.add_argument("--fps", type=float, metavar="N",
                   help="frame rate (overrides a BVH's Frame Time; AMC default: the CMU "
                   "registry's rate for a known clip, e.g. 60 for subject 60, else 120)")
    p.add_argument("--unit", metavar="U",
                   help="BVH input: metres per file unit, a unit (m, cm, mm, inch, cmu), "
                   "or 'auto' (default: from the motion's standing height)")
    p.add_argument("--up", choices=("y", "z"),
                   help="BVH input: the file's up axis (default: from the motion)")


def _unit(value: str | None) -> float | str | None:
    from ..errors import InputError
    from ..motion.units import UNIT_NAMES

    if value is None or value == "auto":
        return value
    if value.lower() in UNIT_NAMES:
        return value.lower()
    try:
        return float(value)
    except ValueError:
        raise InputError(f"--unit must be a number, 'auto' or one of "
                         f"{', '.join(sorted(UNIT_NAMES))}; got {value!r}") from None


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser("convert", help="convert a motion file (AMC or BVH) to BVH",
                       description="Convert ASF/AMC or BVH motion to BVH. The BVH keeps the "
                       "source's unit and rotation orders; its forward kinematics equal the "
                       "source's.")
    p.add_argument("input", help="input motion file (.amc or .bvh)")
    p.add_argument("output", help="output .bvh file")
    _add_input(p)
    add_force(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("info", help="describe a motion file",
                       description="Print the format, joints, frames, frame rate, duration "
                       "and skeleton height of a motion file.")
    p.add_argument("file", help="motion file (.amc or .bvh)")
    _add_input(p)
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=cmd_info)


def cmd_convert(args: argparse.Namespace) -> int:
    """``dancegraph convert IN OUT``: read any motion file, write BVH."""
    from .._util import check_writable
    from ..errors import InputError
    from ..motion.bvh import save_bvh
    from ..motion.io import load_motion

    out = Path(args.output)
    if out.suffix.lower() != ".bvh":
        raise InputError(f"{out}: output must be a .bvh file")
    check_writable(out, args.force)
    fps, source = clip_fps(args.input, args.fps)
    if source == "default":
        warn(f"{Path(args.input).name}: frame rate unknown (not a CMU clip of the registry); "
             "assuming 120 fps (pass --fps)")
    motion = load_motion(args.input, asf=args.asf, fps=fps, unit=_unit(args.unit), up=args.up)
    save_bvh(motion, out, force=args.force)
    ends = int(motion.skeleton.end_sites.sum())
    print(f"wrote {out} ({motion.n_frames} frames at {motion.fps:g} fps, "
          f"{motion.skeleton.n_joints - ends} joints + {ends} end sites)")
    return 0


def clip_fps(path: str | Path, fps: float | None) -> tuple[float | None, str]:
    """The frame rate to read ``path`` at, and where it comes from.

    Parameters
    ----------
    path : path-like
        A motion file.
    fps : float or None
        The ``--fps`` option (frames per second), which always wins.

    Returns
    -------
    fps : float or None
        ``fps`` if given; for an AMC file (which stores no rate) the rate of the CMU
        registry entry with the same sha256 or file name (subject 05: 120, subject 60:
        60); None otherwise (BVH: the header's ``Frame Time``; an unknown AMC: 120).
    source : str
        ``"option"``, ``"registry"``, ``"header"`` (BVH) or ``"default"`` (AMC, 120 fps).

    Examples
    --------
    >>> clip_fps("cmu/60_10.amc", None)   # doctest: +SKIP
    (60.0, 'registry')
    """
    p = Path(path)
    if fps is not None:
        return fps, "option"
    if p.suffix.lower() != ".amc":
        return None, "header"
    if p.is_file():
        from ..data import registry_by_sha256, registry_entry, sha256_file

        try:
            e = registry_by_sha256(sha256_file(p))
        except OSError:
            e = None
        if e is None or e.kind != "amc":
            e = registry_entry(p.name)
        if e is not None and e.fps:
            return float(e.fps), "registry"
    return None, "default"


def describe(path: str | Path, *, asf: str | None = None, fps: float | None = None,
             unit: float | str | None = None, up: str | None = None) -> dict:
    """The facts ``dancegraph info`` prints, as a dict (JSON-ready).

    Parameters
    ----------
    path : path-like
        A ``.bvh`` or ``.amc`` file.
    asf, fps, unit
        As for :func:`dancegraph.motion.io.load_motion`; without ``fps`` an AMC clip
        known to the CMU registry gets its registry rate (see :func:`clip_fps`).

    Returns
    -------
    dict
        ``file``, ``format``, ``joints`` (without end sites), ``end_sites``, ``frames``,
        ``fps``, ``fps_source``, ``seconds``, ``height_m`` (standing height over the
        clip, metres; the rest pose's if no head and feet are found), ``rest_height_m``,
        ``unit_m`` (metres per file unit), ``unit_rule`` (which rule chose it and why),
        ``up``, ``up_rule``, ``root``, ``translation_joints`` (joints with a varying
        translation), ``roles`` (humanoid role → ``"joint (name|topology)"``) and
        ``unmapped_roles``.
    """
    from ..motion.io import load_motion
    from ..motion.joints import map_roles
    from ..motion.units import standing_height

    fps, source = clip_fps(path, fps)
    m = load_motion(path, asf=asf, fps=fps, unit=unit, up=up)
    sk = m.skeleton
    ends = int(sk.end_sites.sum())
    roles = map_roles(sk)
    stand = standing_height(m)
    is_amc = Path(path).suffix.lower() == ".amc"
    return {
        "file": str(path),
        "format": "amc" if Path(path).suffix.lower() == ".amc" else "bvh",
        "joints": sk.n_joints - ends,
        "end_sites": ends,
        "frames": m.n_frames,
        "fps": m.fps,
        "fps_source": source,
        "seconds": m.duration,
        "height_m": stand if stand is not None else sk.height(),
        "rest_height_m": sk.height(),
        "unit_m": sk.unit,
        "unit_rule": sk.unit_rule or ("the ASF file's units section" if is_amc else ""),
        "up": sk.up,
        "up_rule": sk.up_rule or ("ASF/AMC is Y up" if is_amc else ""),
        "root": sk.names[0] if sk.n_joints else None,
        "translation_joints": [sk.names[j] for j in m.translation_joints],
        "roles": roles.describe(),
        "unmapped_roles": roles.missing,
    }


def cmd_info(args: argparse.Namespace) -> int:
    """``dancegraph info FILE``: format, joints, frames, fps, duration, height."""
    info = describe(args.file, asf=args.asf, fps=args.fps, unit=_unit(args.unit), up=args.up)
    if args.json:
        print_json(info)
        return 0
    print(f"{info['file']}: {info['format'].upper()}")
    print(f"  joints   {info['joints']} (+{info['end_sites']} end sites, root "
          f"{info['root']!r})")
    where = {"registry": " (CMU registry rate)", "default": " (assumed; pass --fps)"}
    print(f"  frames   {info['frames']} at {info['fps']:g} fps = {info['seconds']:.2f} s"
          f"{where.get(info['fps_source'], '')}")
    print(f"  height   {info['height_m']:.3f} m standing (rest pose {info['rest_height_m']:.3f} m)")
    print(f"  unit     {info['unit_m']:.6g} m per file unit: {info['unit_rule']}")
    print(f"  up       {info['up'].upper()}: {info['up_rule']}")
    if info["translation_joints"]:
        print(f"  tracks   varying translation on {', '.join(info['translation_joints'])}")
    print(f"  roles    {len(info['roles'])} of {len(info['roles']) + len(info['unmapped_roles'])}"
          + (f" (unmapped: {', '.join(info['unmapped_roles'])})" if info['unmapped_roles']
             else ""))
    for role, joint in info["roles"].items():
        print(f"    {role:15s} {joint}")
    return 0
