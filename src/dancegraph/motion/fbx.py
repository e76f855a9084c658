"""FBX motion through Blender: :func:`fbx_to_bvh` and :func:`read_fbx`.

dancegraph does not parse FBX itself. It runs Blender headless
(``blender -b --factory-startup``; ``$DANCEGRAPH_BLENDER`` or ``blender`` on the
``PATH``, Debian's ``blender`` package for instance) with a timeout, imports the FBX with
``bpy.ops.import_scene.fbx``, and exports the animation of its (largest) armature with
``bpy.ops.export_anim.bvh`` over the action's frame range at the scene's frame rate. The
BVH is then read as any other (:func:`dancegraph.motion.bvh.read_bvh`: Blender writes it
Z up, in the armature's units; the unit and the up axis are found from the motion).

A library folder is read-only, so :func:`cached_bvh` converts a library's ``.fbx`` into
the cache, keyed by the FBX file's sha256, once.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import textwrap
from pathlib import Path

from .._util import atomic_path, cache_dir
from ..data import sha256_file
from ..errors import InputError, ToolMissingError
from .bvh import read_bvh
from .skeleton import Motion

__all__ = ["find_blender", "fbx_to_bvh", "read_fbx", "cached_bvh", "BLENDER_TIMEOUT"]

BLENDER_TIMEOUT = 300.0
"""Seconds a Blender conversion may take before it is stopped."""

_SCRIPT = textwrap.dedent("""
    import sys
    import bpy
    src, dst = sys.argv[sys.argv.index("--") + 1:][:2]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        bpy.ops.import_scene.fbx(filepath=src, automatic_bone_orientation=False)
    except Exception as exc:
        print("DANCEGRAPH-ERROR cannot import the FBX: " + str(exc).splitlines()[-1])
        sys.exit(3)
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if not arms:
        print("DANCEGRAPH-ERROR the FBX has no armature (skeleton)")
        sys.exit(3)
    arm = max(arms, key=lambda o: len(o.data.bones))
    act = arm.animation_data.action if arm.animation_data else None
    if act is None:
        print("DANCEGRAPH-ERROR the armature " + arm.name + " has no animation")
        sys.exit(3)
    first, last = (int(round(v)) for v in act.frame_range)
    scene = bpy.context.scene
    for o in list(bpy.context.selected_objects):
        o.select_set(False)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.export_anim.bvh(filepath=dst, frame_start=first, frame_end=last,
                            global_scale=1.0, rotate_mode="NATIVE", root_transform_only=False)
    fps = scene.render.fps / scene.render.fps_base
    print("DANCEGRAPH-OK %d %d %r %s" % (first, last, fps, arm.name))
""")


def find_blender() -> str:
    """Path of a Blender executable: ``$DANCEGRAPH_BLENDER``, else ``blender`` on the PATH.

    Raises
    ------
    ToolMissingError
        If there is none (the message says how to install it).
    """
    env = os.environ.get("DANCEGRAPH_BLENDER")
    if env:
        if Path(env).is_file() and os.access(env, os.X_OK):
            return env
        raise ToolMissingError(f"DANCEGRAPH_BLENDER={env} is not an executable file")
    found = shutil.which("blender")
    if found:
        return found
    raise ToolMissingError(
        "reading FBX needs Blender, which was not found: install it (Debian/Ubuntu: "
        "apt-get install blender; or from blender.org) and put 'blender' on the PATH, or "
        "set DANCEGRAPH_BLENDER to its executable")


def fbx_to_bvh(fbx: str | os.PathLike[str], bvh: str | os.PathLike[str], *,
               timeout: float = BLENDER_TIMEOUT, force: bool = True) -> Path:
    """Convert an FBX file's armature animation to BVH with headless Blender.

    Parameters
    ----------
    fbx : path-like
        The ``.fbx`` file.
    bvh : path-like
        The BVH file to write (atomically).
    timeout : float
        Seconds before Blender is stopped.
    force : bool
        Overwrite an existing ``bvh``.

    Returns
    -------
    Path
        ``bvh``.

    Raises
    ------
    ToolMissingError
        No Blender.
    InputError
        The FBX cannot be imported, has no armature or no animation, or Blender fails or
        times out (the message names the file).

    Examples
    --------
    >>> fbx_to_bvh("clip.fbx", "clip.bvh")   # doctest: +SKIP
    """
    src = Path(fbx)
    if not src.is_file():
        raise InputError("no such file" if not src.exists() else "not a file", path=src)
    exe = find_blender()
    with atomic_path(bvh, force=force) as tmp:
        out = Path(tmp)
        cmd = [exe, "-b", "--factory-startup", "--python-exit-code", "4", "--python-expr",
               _SCRIPT, "--", str(src.resolve()), str(out)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                                  env={**os.environ, "PYTHONNOUSERSITE": "1"})
        except subprocess.TimeoutExpired:
            raise InputError(f"Blender did not convert the FBX within {timeout:g} s",
                             path=src) from None
        except OSError as exc:
            raise ToolMissingError(f"cannot run Blender ({exe}): {exc}") from None
        lines = (proc.stdout or "").splitlines()
        err = [ln.split("DANCEGRAPH-ERROR ", 1)[1] for ln in lines if "DANCEGRAPH-ERROR " in ln]
        if err:
            raise InputError(err[0], path=src)
        if proc.returncode != 0 or not out.is_file() or out.stat().st_size == 0:
            tail = [ln for ln in (proc.stderr or "").splitlines() + lines if ln.strip()][-1:]
            raise InputError(f"Blender could not convert the FBX (exit {proc.returncode}"
                             + (f": {tail[0][:200]}" if tail else "") + ")", path=src)
    return Path(bvh)


def cached_bvh(fbx: str | os.PathLike[str], *, timeout: float = BLENDER_TIMEOUT) -> Path:
    """The BVH conversion of ``fbx`` in the cache (``fbx-bvh/<sha256>.bvh``), made once."""
    src = Path(fbx)
    if not src.is_file():
        raise InputError("no such file" if not src.exists() else "not a file", path=src)
    try:
        digest = sha256_file(src)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=src) from None
    out = cache_dir("fbx-bvh") / f"{digest}.bvh"
    if not out.is_file():
        fbx_to_bvh(src, out, timeout=timeout, force=True)
    return out


def read_fbx(path: str | os.PathLike[str], *, fps: float | None = None,
             unit: float | str | None = "auto", up: str | None = None,
             allow_nan: bool = False) -> Motion:
    """Read an FBX file's animation (through Blender and the cache, see :func:`cached_bvh`).

    Parameters are as for :func:`dancegraph.motion.bvh.read_bvh`; the motion is named by
    the FBX file's stem.
    """
    bvh = cached_bvh(path)
    m = read_bvh(bvh, fps=fps, unit=unit, up=up, allow_nan=allow_nan)
    return m.with_arrays(name=Path(path).stem)
