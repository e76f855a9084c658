"""``dancegraph doctor``: what is present and what is missing, with how to install it.

Each item is found by the probe the program itself uses: the library finder
(:func:`dancegraph.data.find_library`, then reading it), the cache folder, the check of
the shipped three.js files (:func:`dancegraph.web.assets.check_assets`), the ffmpeg
finder of the video renderer (:func:`dancegraph.render.video.find_ffmpeg`, then
``ffmpeg -version``), ``blender --version`` and ``chromium --version``. The exit status
is 0 when the main job (``dancegraph demo`` / ``dance``) can run: a motion library is
found (the embedded one counts) and the cache is writable; 1 otherwise.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
from typing import Any

from ._common import print_json

#: per optional tool: what it is for, and its install line
_TOOLS: dict[str, tuple[str, str]] = {
    "blender": ("opening dances in Blender (and FBX export from there), the Blender "
                "import test", "apt-get install blender (or https://www.blender.org)"),
    "chromium": ("the browser tests of the web app (with Playwright)",
                 "apt-get install chromium; pip install playwright (uses the system browser)"),
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``doctor`` to the top-level parser."""
    p = sub.add_parser(
        "doctor", help="check what is installed and what is missing",
        description="List the motion library, the cache, the web app's three.js files, "
                    "ffmpeg, Blender and chromium: present or missing, with the install "
                    "line of each. Exit 0 when the main job can run (a library is found "
                    "or can be fetched), 1 otherwise.")
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=cmd_doctor)


def _item(name: str, ok: bool, detail: str, needed_for: str, install: str,
          required: bool = False) -> dict[str, Any]:
    return {"name": name, "ok": ok, "detail": detail, "needed_for": needed_for,
            "install": install, "required": required}


def _version(exe: str, flag: str) -> tuple[bool, str]:
    """Run ``exe flag``; (worked, its first output line or the failure)."""
    try:
        proc = subprocess.run([exe, flag], capture_output=True, text=True, timeout=120,
                              stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError) as exc:
        return False, f"{exe} {flag} failed: {exc}"
    lines = [ln.strip() for ln in (proc.stdout or "").splitlines() if ln.strip()]
    if proc.returncode != 0 or not lines:
        err = (proc.stderr or "").strip().splitlines()
        why = err[-1] if err else f"exit status {proc.returncode}"
        return False, f"{exe} {flag} failed: {why}"
    return True, lines[0]


def check_library() -> dict[str, Any]:
    """The motion library the main job would use (found and readable)."""
    from ..data import describe_library, find_library
    from ..errors import DanceGraphError
    from ..motion.embedded import is_embedded, load_embedded

    install = ("`dancegraph fetch` (the full CMU library, 40 MB), or set DANCEGRAPH_LIBRARY "
               "to a folder of AMC/ASF or BVH files")
    need = "every dance (demo, dance, serve)"
    try:
        folder = find_library()
        if is_embedded(folder):
            lib = load_embedded()
            detail = f"{describe_library(folder)}: {len(lib)} clips, {lib.seconds:.0f} s"
        else:
            clips = [p for p in folder.iterdir()
                     if p.suffix.lower() in (".amc", ".bvh") and not p.name.startswith(".")]
            if not clips:
                return _item("library", False, f"{folder}: no .amc or .bvh clips", need,
                             install, True)
            detail = f"{describe_library(folder)}: {len(clips)} clip files"
    except DanceGraphError as exc:
        return _item("library", False, str(exc), need, install, True)
    return _item("library", True, detail, need, install, True)


def check_cache() -> dict[str, Any]:
    """The cache folder exists (or can be made) and takes a file."""
    import os
    import tempfile

    from .._util import cache_dir
    from ..errors import DanceGraphError

    need = "the motion graph cache and the fetched library"
    install = "set DANCEGRAPH_CACHE to a writable folder"
    try:
        root = cache_dir()
        fd, tmp = tempfile.mkstemp(prefix=".doctor-", dir=root)
        os.close(fd)
        os.unlink(tmp)
    except (DanceGraphError, OSError) as exc:
        return _item("cache", False, f"not writable: {exc}", need, install, True)
    return _item("cache", True, str(root), need, install, True)


def check_assets() -> dict[str, Any]:
    """The three.js files shipped for the web app match their manifest."""
    from ..web import assets

    need = "the web app (dancegraph serve)"
    install = "pip install --force-reinstall dancegraph (the files ship with it)"
    try:
        problems = assets.check_assets()
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        problems = [f"cannot check: {exc}"]
    if problems:
        more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
        return _item("web assets", False, problems[0] + more, need, install)
    return _item("web assets", True, f"three {assets.three_version()} in {assets.vendor_dir()}",
                 need, install)


def check_ffmpeg() -> dict[str, Any]:
    """An ffmpeg the video renderer finds, and that runs."""
    from ..errors import ToolMissingError
    from ..render.video import find_ffmpeg

    need = "videos (dance --video, render, the demo's dance.mp4, the web app's MP4)"
    install = "apt-get install ffmpeg (or brew install ffmpeg), or pip install 'dancegraph[video]'"
    try:
        exe = find_ffmpeg()
    except ToolMissingError:
        return _item("ffmpeg", False, "not found (PATH, DANCEGRAPH_FFMPEG, imageio-ffmpeg)",
                     need, install)
    ok, line = _version(exe, "-version")
    return _item("ffmpeg", ok, f"{exe}: {line}" if ok else line, need, install)


def check_tool(name: str) -> dict[str, Any]:
    """``name --version`` of a tool on the PATH (``blender``, ``chromium``)."""
    need, install = _TOOLS[name]
    exe = shutil.which(name)
    if exe is None:
        return _item(name, False, "not found on PATH", need, install)
    ok, line = _version(exe, "--version")
    return _item(name, ok, f"{exe}: {line}" if ok else line, need, install)


def diagnose() -> list[dict[str, Any]]:
    """Every check, in the order ``doctor`` prints them."""
    return [check_library(), check_cache(), check_assets(), check_ffmpeg(),
            check_tool("blender"), check_tool("chromium")]


def cmd_doctor(args: argparse.Namespace) -> int:
    """``dancegraph doctor [--json]``."""
    items = diagnose()
    ready = all(i["ok"] for i in items if i["required"])
    if args.json:
        print_json({"ready": ready, "checks": items})
        return 0 if ready else 1
    width = max(len(i["name"]) for i in items)
    for i in items:
        mark = "ok     " if i["ok"] else "MISSING"
        print(f"{mark}  {i['name']:<{width}}  {i['detail']}")
        if not i["ok"]:
            print(f"{'':7}  {'':<{width}}  needed for {i['needed_for']}; install: "
                  f"{i['install']}")
    if ready:
        print("ready: the main job can run (dancegraph demo)")
    else:
        print("not ready: the main job cannot run until the items marked required are fixed: "
              + ", ".join(i["name"] for i in items if i["required"] and not i["ok"]))
    return 0 if ready else 1
