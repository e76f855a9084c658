"""Subcommands of the ``motion`` part of dancegraph: ``convert``, ``info`` and
``library check``."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..limits import MOTION_FPS_RANGE
from ._common import add_force, add_strict, number_arg, print_json, warn

SHEET_MAX_CLIPS = 64
"""Clips drawn on a ``library check --sheet``."""


def _add_input(p: argparse.ArgumentParser) -> None:
    p.add_argument("--asf", metavar="ASF",
                   help="ASF skeleton of an AMC file (default: <subject>.asf beside it)")
    p.add_argument("--fps", type=number_arg(*MOTION_FPS_RANGE, low_open=False, unit="fps"),
                   metavar="N",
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
        number = float(value)
    except ValueError:
        number = math.nan
    if not (math.isfinite(number) and number > 0):
        raise InputError(f"--unit must be a positive number, 'auto' or one of "
                         f"{', '.join(sorted(UNIT_NAMES))}; got {value!r}") from None
    return number


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the top-level parser."""
    p = sub.add_parser("convert", help="convert a motion file (AMC, BVH or FBX) to BVH",
                       description="Convert ASF/AMC, BVH or FBX motion to BVH. The BVH keeps "
                       "the source's unit and rotation orders; its forward kinematics equal "
                       "the source's. FBX is read through Blender run headless (Debian: "
                       "apt-get install blender; or set DANCEGRAPH_BLENDER).")
    p.add_argument("input", help="input motion file (.amc, .bvh or .fbx)")
    p.add_argument("output", help="output .bvh file")
    _add_input(p)
    add_force(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("info", help="describe a motion file",
                       description="Print the format, joints, frames, frame rate, duration "
                       "and skeleton height of a motion file.")
    p.add_argument("file", help="motion file (.amc, .bvh or .fbx)")
    _add_input(p)
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=cmd_info)

    g = sub.add_parser("library", help="check a motion library folder",
                       description="Commands on a library folder of motion clips.")
    gs = g.add_subparsers(dest="library_command", metavar="COMMAND")
    p = gs.add_parser("check", help="check every clip of a library folder",
                      description="Load a library folder as a dance would and describe "
                      "every clip: format, skeleton, joints mapped to the humanoid roles, "
                      "unit and the rule that chose it, standing height, fps and where it "
                      "came from, duration, up axis, root travel, foot contact, glitches "
                      "repaired and frames cut, and anything suspicious. Exit status 0 "
                      "when every clip is usable, 1 when something is suspicious or a clip "
                      "cannot be read (it is listed as unusable), 2 on "
                      "error.")
    p.add_argument("folder", help="library folder (.amc with their .asf, .bvh, "
                   "library.json)")
    p.add_argument("--skeleton", metavar="NAME",
                   help="reference skeleton (default: library.json's, else the best "
                   "mapped)")
    p.add_argument("--json", action="store_true", help="print one JSON object per clip")
    add_strict(p)
    p.add_argument("--sheet", metavar="PNG",
                   help="also draw a contact sheet: a few poses of each clip (at most "
                   f"{SHEET_MAX_CLIPS}) at one scale")
    add_force(p)
    p.set_defaults(func=cmd_library_check)
    g.set_defaults(func=lambda _a: (g.print_help(), 1)[1])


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
        "format": Path(path).suffix.lower().lstrip("."),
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


def cmd_library_check(args: argparse.Namespace) -> int:
    """``dancegraph library check DIR``: describe every clip; exit 0, 1 (suspicious) or 2."""
    from .._util import check_writable
    from ..errors import InputError
    from ..motion.check import check_library

    if args.sheet:
        sheet = Path(args.sheet)
        if sheet.suffix.lower() != ".png":
            raise InputError(f"{sheet}: the sheet must be a .png file")
        check_writable(sheet, args.force)
    report = check_library(args.folder, skeleton=args.skeleton, strict=args.strict or None)
    for c, short in zip(report.clips, _unsegmentable(report.library), strict=True):
        c.too_short_for_a_segment = short
        if short:
            c.notes.append("too short for one graph segment (left out of the graph): "
                           + ", ".join(short))
    if args.json:
        print_json(report.to_json())
    else:
        lib = report.library
        print(f"{report.folder}: {len(report.clips) + len(report.unusable)} clip file(s), "
              f"{len(lib)} clip(s) after cuts, reference skeleton {report.reference}"
              + (f" ({report.reference_rule})" if report.reference_rule else "")
              + (f"; {len(report.unusable)} unusable" if report.unusable else ""))
        for name, error in report.unusable:
            print(f"  {name}: UNUSABLE (cannot be read; left out of the library): {error}")
        for name, n in report.subfolders:
            print(f"  {name}/: NOT READ ({n} clip file(s) in a subfolder; a library is one "
                  f"folder: check or use {Path(report.folder) / name} on its own, or add "
                  '"recursive": true to its library.json)')
        for name, n in report.subfolders_read:
            print(f"  {name}/: read ({n} clip file(s); recursive library)")
        for name, why in report.not_read:
            print(f"  {name}/: NOT READ ({why})")
        for c in report.clips:
            flag = "ok" if c.usable else "SUSPICIOUS"
            h = f"{c.height_m:.2f} m" if c.height_m is not None else "?"
            print(f"  {c.clip}: {flag}  {c.format.upper()} {c.joints} joints, "
                  f"{len(c.roles_mapped)}/{len(c.roles_mapped) + len(c.roles_unmapped)} "
                  f"roles; {h} tall, {c.up.upper()} up, unit {c.unit_m:.6g} m; "
                  f"{c.frames} frames at {c.fps:g} fps ({c.fps_source}) = {c.seconds:.1f} s;"
                  f" travel {c.root_travel_m:.2f} m; foot contact "
                  f"{100 * c.contact_share:.0f}%; {c.retargeting}")
            print(f"      unit: {c.unit_rule}")
            for line in c.suspicious:
                print(f"      suspicious: {line}")
            for line in c.notes:
                print(f"      note: {line}")
    if args.sheet:
        drawn = draw_sheet(report, Path(args.sheet), force=args.force)
        more = len(report.clips) - drawn
        print(f"wrote {args.sheet} ({drawn} clip(s)" + (f"; the first {drawn} of "
              f"{len(report.clips)} by name" if more > 0 else "") + ")",
              file=sys.stderr if args.json else sys.stdout)
    return report.status


def _unsegmentable(lib) -> list[list[str]]:
    """Per clip file of ``lib``, its clips the motion graph's segmentation (default
    build parameters) finds no segment in."""
    from ..graph.params import BuildParams
    from ..graph.segment import body_speed, find_nodes
    from ..motion.kinematics import forward_kinematics, resample

    params = BuildParams()            # the defaults a dance's graph is built with
    fps = params.fps
    body = ~lib.skeleton.end_sites
    short: dict[str, list[str]] = {}
    for m, f in zip(lib.clips, lib.files, strict=True):
        pos = forward_kinematics(resample(m, fps))
        speed = body_speed(pos, fps, smooth_seconds=params.smooth_seconds, joints=body)
        nodes = find_nodes(speed, fps, min_seconds=params.min_seconds,
                           max_seconds=params.max_seconds, margin=params.k + params.refine)
        if len(nodes) < 2:
            short.setdefault(f.name, []).append(f"{m.name} ({m.duration:.2f} s)")
    return [short.get(s.file.name, []) for s in lib.sources]


def draw_sheet(report, path: Path, *, force: bool = False, poses: int = 4,
               cell: tuple[int, int] = (150, 190)) -> int:
    """Draw a contact sheet of ``report``'s clips (at most :data:`SHEET_MAX_CLIPS`).

    One row per clip file: ``poses`` evenly spaced frames of the clip as read (its own
    skeleton, metres), drawn by the renderer with one camera scale for all clips (a
    1.75 m person fills a cell), so a dancer at the wrong size or lying down stands out;
    each row is labelled with the clip's name, height and any suspicion.

    Returns
    -------
    int
        The number of clips drawn.
    """
    import numpy as np
    from PIL import Image, ImageDraw

    from .._util import atomic_path
    from ..motion.skeleton import Skeleton
    from ..render.raster import Scene

    class _OneScale(Skeleton):
        def height(self) -> float:   # one camera scale for every clip
            return 1.75

    clips = report.clips[:SHEET_MAX_CLIPS]
    by_file = {s.file.name: s for s in report.library.sources}
    label_w = 260
    w, h = cell
    img = Image.new("RGB", (label_w + poses * w, max(1, len(clips)) * h), (20, 22, 30))
    draw = ImageDraw.Draw(img)
    for row, c in enumerate(clips):
        m = by_file[c.file].motion
        sk = m.skeleton
        one = _OneScale(names=sk.names, parents=sk.parents, offsets=sk.offsets,
                        channels=sk.channels, unit=sk.unit, up=sk.up)
        n = m.n_frames
        kept = np.zeros(n, dtype=bool)
        for a, b in by_file[c.file].glitches.pieces:   # the frames kept as clips
            kept[a:b] = True
        ok = np.flatnonzero(kept & np.isfinite(m.rotations).all(axis=(1, 2))
                            & np.isfinite(m.root_positions).all(axis=1))
        if len(ok) == 0:
            continue
        frames = ok[np.linspace(0, len(ok) - 1, poses).round().astype(int)]
        shown = m[frames]
        rp = shown.root_positions.copy()
        rp[:, [0, 2]] = 0.0             # each pose centred under the camera
        shown = shown.with_arrays(rp, skeleton=one)
        scene = Scene(shown, (w, h), np.zeros(0))
        for k in range(len(frames)):
            img.paste(Image.fromarray(scene.frame(k)), (label_w + k * w, row * h))
        colour = (120, 220, 140) if c.usable else (255, 120, 100)
        hh = f"{c.height_m:.2f} m" if c.height_m is not None else "height ?"
        lines = [c.clip[:36], f"{c.format.upper()}  {hh}  {c.up.upper()} up",
                 f"{n} frames @ {c.fps:g} fps", f"travel {c.root_travel_m:.1f} m"]
        lines += [s[:38] for s in c.suspicious[:3]]
        for i, text in enumerate(lines):
            draw.text((8, row * h + 8 + 16 * i), text,
                      fill=colour if i == 0 or i >= 4 else (200, 204, 220))
    with atomic_path(path, force=force) as tmp:
        img.save(tmp, format="PNG")
    return len(clips)
