"""A dance opens in Blender: headless import of our BVH, checked against our FK.

``blender -b --factory-startup --python-expr ...`` imports ``dance.bvh`` with
``bpy.ops.import_anim.bvh`` (scale 1, frame 1, no fps scaling, the importer's
default axes ``axis_forward='-Z', axis_up='Y'``) and prints the action's frame range,
the armature's bones and every bone's head position at every frame. Blender is Z up,
so a BVH point ``(x, y, z)`` (Y up, file units) lands at ``(x, -z, y)``; BVH end
sites become bone tails, not bones.

Debian's Blender 3.4 runs on Python 3.11, where its BVH importer's
``open(path, 'rU')`` fails ("invalid mode: 'rU'"); the script shadows ``open`` in
that module with one that drops the ``U`` (the README gives the same line).
"""

from __future__ import annotations

import json
import subprocess
import textwrap

import numpy as np
import pytest
from conftest import CMU, MUSIC, require_path, require_tool

SONG = "annotated/gtzan_hiphop.00003.wav"

BLENDER_SCRIPT = textwrap.dedent("""
    import builtins, json, sys
    import bpy
    import io_anim_bvh.import_bvh as _ib
    # Debian's Blender 3.4 + Python 3.11: the importer opens files with mode 'rU'
    _ib.open = lambda f, mode="r", *a, **k: builtins.open(f, mode.replace("U", ""), *a, **k)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=sys.argv[sys.argv.index("--") + 1], global_scale=1.0,
                            frame_start=1, use_fps_scale=False, update_scene_fps=True,
                            update_scene_duration=True, rotate_mode="NATIVE",
                            axis_forward="-Z", axis_up="Y")
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    first, last = (int(round(v)) for v in obj.animation_data.action.frame_range)
    names = [b.name for b in obj.data.bones]
    heads = []
    for f in range(first, last + 1):
        scene.frame_set(f)
        heads.append([list(obj.matrix_world @ obj.pose.bones[n].head) for n in names])
    print("DANCEGRAPH-JSON " + json.dumps({
        "first": first, "last": last, "fps": scene.render.fps / scene.render.fps_base,
        "names": names, "roots": [b.name for b in obj.data.bones if b.parent is None],
        "heads": heads}))
""")


@pytest.fixture(scope="module")
def dance_bvh(tmp_path_factory):
    """dance.bvh from the real pipeline: a shared song, a nine-clip CMU library (05_02-05_10)."""
    from dancegraph import pipeline
    from dancegraph.graph.build import build_graph
    from dancegraph.motion.library import load_library

    lib = tmp_path_factory.mktemp("lib9")
    for name in ("05.asf", *(f"05_{i:02d}.amc" for i in range(2, 11))):
        (lib / name).symlink_to(require_path(CMU / name))
    graph = build_graph(load_library(lib), cache=False)
    out = tmp_path_factory.mktemp("dance")
    result = pipeline.run_dance(require_path(MUSIC / SONG), out, graph=graph, seed=1)
    return result["bvh"]


def _blender(bvh) -> dict:
    blender = require_tool("blender")
    proc = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "3",
                           "--python-expr", BLENDER_SCRIPT, "--", str(bvh)],
                          capture_output=True, text=True, timeout=300)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("DANCEGRAPH-JSON ")]
    assert proc.returncode == 0 and lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(lines[-1].split(" ", 1)[1])


def test_blender_imports_the_dance(dance_bvh):
    from dancegraph.motion.io import load_motion
    from dancegraph.motion.kinematics import forward_kinematics

    motion = load_motion(dance_bvh)
    sk = motion.skeleton
    got = _blender(dance_bvh)

    # frame count and rate
    assert got["first"] == 1
    assert got["last"] - got["first"] + 1 == motion.n_frames
    assert got["fps"] == pytest.approx(motion.fps, rel=1e-3)

    # bones: every joint but the end sites (which become tails), same names
    joints = [n for n, end in zip(sk.names, sk.end_sites, strict=True) if not end]
    assert len(got["names"]) == len(joints) == sk.n_joints - int(sk.end_sites.sum())
    assert sorted(got["names"]) == sorted(joints)
    assert got["roots"] == [sk.names[0]]

    # the root path (and every joint) against our FK, in file units, Y up -> Z up
    fk = forward_kinematics(motion) / sk.unit           # [F, J, 3] BVH file units
    idx = [sk.names.index(n) for n in got["names"]]
    heads = np.asarray(got["heads"])                     # [F, B, 3] Blender world
    ours = fk[:, idx][..., [0, 2, 1]] * np.array([1.0, -1.0, 1.0])
    scale = float(np.abs(fk).max())
    np.testing.assert_allclose(heads[:, 0], ours[:, 0], atol=1e-4 * scale)
    np.testing.assert_allclose(heads, ours, atol=1e-3 * scale)
    # a real dance, so the comparison is not trivial: the root travels, the limbs move
    height = sk.height() / sk.unit
    assert np.ptp(heads[:, 0], axis=0).max() > 0.02 * height
    assert np.ptp(heads, axis=0).max() > 0.2 * height
