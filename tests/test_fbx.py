"""FBX through headless Blender: an FBX that Blender writes from a BVH we made reads back
with the same joint positions (no FBX file is committed)."""

from __future__ import annotations

import shutil
import subprocess
import textwrap

import numpy as np
import pytest
from conftest import require_tool
from humanoid import known_motion, write_bvh

from dancegraph.cli import main
from dancegraph.errors import ToolMissingError
from dancegraph.motion.bvh import parse_bvh, read_bvh
from dancegraph.motion.fbx import find_blender
from dancegraph.motion.io import load_motion
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import load_library

# Blender: import our BVH, write it as FBX (every frame baked, no key reduction).
# Debian's Blender 3.4 runs Python 3.11, where its BVH importer's open(path, 'rU') fails;
# the module's open is shadowed by one that drops the 'U' (the README gives the same line).
TO_FBX = textwrap.dedent("""
    import builtins, sys
    import bpy
    import io_anim_bvh.import_bvh as _ib
    _ib.open = lambda f, mode="r", *a, **k: builtins.open(f, mode.replace("U", ""), *a, **k)
    src, dst = sys.argv[sys.argv.index("--") + 1:][:2]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=src, global_scale=1.0, frame_start=1,
                            use_fps_scale=False, update_scene_fps=True,
                            update_scene_duration=True, rotate_mode="NATIVE")
    bpy.ops.export_scene.fbx(filepath=dst, bake_anim=True, add_leaf_bones=False,
                             bake_anim_simplify_factor=0.0)
""")


@pytest.fixture(scope="module")
def made_fbx(tmp_path_factory):
    blender = require_tool("blender")
    folder = tmp_path_factory.mktemp("fbx")
    text = write_bvh(known_motion(n=45, seed=7), style="daz", unit=0.01)
    (folder / "made.bvh").write_text(text)
    fbx = folder / "made.fbx"
    subprocess.run([blender, "-b", "--factory-startup", "--python-expr", TO_FBX, "--",
                    str(folder / "made.bvh"), str(fbx)], check=True, capture_output=True,
                   timeout=300)
    assert fbx.is_file() and fbx.stat().st_size > 0
    return parse_bvh(text), fbx


def _joint_error(a, b) -> float:
    """Largest world-position difference of a's joints (end sites excluded) in b."""
    pa, pb = forward_kinematics(a), forward_kinematics(b)
    keep = [j for j in range(a.skeleton.n_joints) if not a.skeleton.end_sites[j]]
    return max(float(np.abs(pa[:, j] - pb[:, b.skeleton.index(a.skeleton.names[j])]).max())
               for j in keep)


def test_convert_fbx_to_bvh(made_fbx, tmp_path, capsys):
    truth, fbx = made_fbx
    out = tmp_path / "clip.bvh"
    assert main(["convert", str(fbx), str(out)]) == 0
    assert "45 frames" in capsys.readouterr().out
    m = read_bvh(out)
    assert m.n_frames == truth.n_frames and m.fps == truth.fps
    height = 1.7
    assert _joint_error(truth, m) < 1e-3 * height
    # load_motion reads the FBX itself (converted once into the cache)
    again = load_motion(fbx)
    assert again.name == "made" and _joint_error(truth, again) < 1e-3 * height


def test_fbx_in_a_library_folder(made_fbx, tmp_path):
    truth, fbx = made_fbx
    lib_dir = tmp_path / "lib"
    lib_dir.mkdir()
    shutil.copyfile(fbx, lib_dir / "dancer.fbx")
    lib_dir.chmod(0o555)                      # read-only: the conversion goes to the cache
    try:
        lib = load_library(lib_dir)
    finally:
        lib_dir.chmod(0o755)
    assert lib.names == ["dancer"] and lib.sources[0].format == "fbx"
    assert _joint_error(truth, lib.clips[0]) < 1e-3 * 1.7
    assert sorted(p.name for p in lib_dir.iterdir()) == ["dancer.fbx"]


def test_without_blender_a_one_line_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DANCEGRAPH_BLENDER", str(tmp_path / "no-blender"))
    with pytest.raises(ToolMissingError):
        find_blender()
    monkeypatch.delenv("DANCEGRAPH_BLENDER")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ToolMissingError, match="apt-get install blender"):
        find_blender()
    (tmp_path / "x.fbx").write_bytes(b"not an fbx")
    assert main(["convert", str(tmp_path / "x.fbx"), str(tmp_path / "x.bvh")]) == 2
    err = capsys.readouterr().err
    assert "Blender" in err and err.count("\n") == 1


def test_a_broken_fbx_is_an_input_error(tmp_path, capsys):
    require_tool("blender")
    (tmp_path / "bad.fbx").write_bytes(b"Kaydara FBX Binary  \x00 not really")
    assert main(["convert", str(tmp_path / "bad.fbx"), str(tmp_path / "bad.bvh")]) == 2
    err = capsys.readouterr().err
    assert "bad.fbx" in err and err.count("\n") == 1
    assert not (tmp_path / "bad.bvh").exists()
