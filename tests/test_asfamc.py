"""ASF/AMC reading: the real CMU clips, the Acclaim axis maths, units, bad input."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, MOCAP, require_path

from dancegraph.errors import InputError
from dancegraph.motion import quat
from dancegraph.motion.asfamc import load_amc, read_asf
from dancegraph.motion.io import find_asf, load_motion
from dancegraph.motion.joints import find_joints
from dancegraph.motion.kinematics import forward_kinematics


def manifest_rows() -> list[dict]:
    path = MOCAP / "MANIFEST.csv"
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if r["file"].endswith(".amc")]


@pytest.fixture(scope="module")
def asfs():
    require_path(CMU)
    return {s: read_asf(CMU / f"{s}.asf") for s in ("05", "60")}


def test_manifest_lists_the_clips():
    require_path(MOCAP / "MANIFEST.csv")
    assert len(manifest_rows()) >= 35


@pytest.mark.parametrize("row", manifest_rows(), ids=lambda r: r["clip"])
def test_every_cmu_clip_loads_with_manifest_frames(row, asfs):
    fps = float(row["fps_nominal"])
    m = load_amc(MOCAP / row["file"], asfs[row["clip"][:2]], fps=fps)
    assert m.n_frames == int(row["frames"])
    assert m.fps == fps
    assert m.name == row["clip"]
    assert np.allclose(np.linalg.norm(m.rotations, axis=-1), 1.0)


def test_load_motion_finds_the_asf_and_defaults_to_120():
    amc = require_path(CMU / "05_03.amc")
    assert find_asf(amc) == CMU / "05.asf"
    m = load_motion(amc)
    assert m.fps == 120.0 and m.n_frames == 434


def test_cmu_skeleton_layout(asfs):
    sk = asfs["05"].skeleton
    assert sk.names[0] == "root"
    assert {"lfemur", "ltibia", "lfoot", "ltoes", "ltoes_end", "head_end"} <= set(sk.names)
    assert sk.unit == pytest.approx(0.0254 / 0.45)
    # ltibia sits at the knee: its offset is the femur bone, 6.57749 units long.
    assert np.linalg.norm(sk.offsets[sk.index("ltibia")]) == pytest.approx(6.57749 * sk.unit)
    assert sk.channels[0][:3] == ("Xposition", "Yposition", "Zposition")
    assert all(len(c) == 3 for c, e in zip(sk.channels[1:], sk.end_sites[1:], strict=True) if not e)
    assert int(sk.end_sites.sum()) == 7


@pytest.mark.parametrize("clip,fps", [("05_01", 120), ("05_02", 120), ("60_10", 60)])
def test_poses_are_plausible(clip, fps):
    m = load_motion(require_path(CMU / f"{clip}.amc"), fps=fps)
    pos = forward_kinematics(m)
    r = find_joints(m.skeleton)
    toes = pos[:, [r["left_toe"], r["right_toe"]], 1]
    # Feet touch the floor: the lower toe is within 12 cm of the floor most of the time.
    low = toes.min(axis=1)
    assert np.median(low) < 0.12 and low.min() > -0.1
    # Standing height: head above the toes by about a person's height.
    head_end = pos[:, m.skeleton.index("head_end"), 1]
    assert 1.3 < np.percentile(head_end - low, 90) < 2.0
    # Left and right feet are distinct places.
    gap = np.linalg.norm(pos[:, r["left_ankle"]] - pos[:, r["right_ankle"]], axis=-1)
    assert np.median(gap) > 0.1


def test_matches_an_independent_bvh_conversion():
    """The DAZ BVH of 60_10 was converted by a third party: its joints must land near
    ours (different skeleton proportions, so centimetres, not exact)."""
    amc = load_motion(require_path(CMU / "60_10.amc"), fps=60)
    daz = load_motion(require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh"), fps=60)
    pa, pb = forward_kinematics(amc), forward_kinematics(daz)[1:]  # DAZ: leading T-pose
    ra, rb = find_joints(amc.skeleton), find_joints(daz.skeleton)
    for role, tol in [("left_ankle", 0.05), ("right_ankle", 0.05), ("left_knee", 0.06),
                      ("right_knee", 0.06), ("left_hand", 0.2), ("right_hand", 0.2)]:
        d = np.linalg.norm(pa[:, ra[role]] - pb[:, rb[role]], axis=-1)
        assert np.median(d) < tol, role


ASF = """\
# a tiny skeleton
:version 1.10
:units
  mass 1.0
  length 1.0
  angle {angle}
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name arm
     direction 1 0 0
     length 10
     axis 0 0 {axis}  XYZ
    dof rx
    limits (-180 180)
  end
  begin
     id 2
     name hand
     direction 1 0 0
     length 2
     axis 0 0 0 XYZ
  end
:hierarchy
  begin
    root arm
    arm hand
  end
"""

AMC = """\
:FULLY-SPECIFIED
{unit}
1
root 1 2 3 0 0 0
arm {rx}
2
root 1 2 3 0 {ry} 0
arm 0
"""


def write_tiny(tmp_path: Path, *, angle="deg", axis="90", unit=":DEGREES", rx="90", ry="90"):
    (tmp_path / "t.asf").write_text(ASF.format(angle=angle, axis=axis))
    (tmp_path / "t_01.amc").write_text(AMC.format(unit=unit, rx=rx, ry=ry))
    return tmp_path / "t_01.amc", tmp_path / "t.asf"


@pytest.mark.parametrize("angle,axis,unit,rx,ry", [
    ("deg", "90", ":DEGREES", "90", "90"),
    ("rad", str(np.pi / 2), ":RADIANS", str(np.pi / 2), str(np.pi / 2)),
    ("rad", str(np.pi / 2), "", str(np.pi / 2), str(np.pi / 2)),
])
def test_axis_frame_is_folded_into_the_rotation(tmp_path, angle, axis, unit, rx, ry):
    amc, asf = write_tiny(tmp_path, angle=angle, axis=axis, unit=unit, rx=rx, ry=ry)
    m = load_amc(amc, asf)
    sk = m.skeleton
    assert sk.names == ("root", "arm", "hand", "hand_end")
    inch = 0.0254
    np.testing.assert_allclose(m.root_positions[0], np.array([1, 2, 3]) * inch)
    pos = forward_kinematics(m)
    # The arm's local x axis is world y (axis rz = 90): rx = 90 turns the arm about
    # world y, taking the +x bone to -z.
    np.testing.assert_allclose(pos[0, 2] - pos[0, 1], [0, 0, -10 * inch], atol=1e-12)
    np.testing.assert_allclose(pos[0, 3] - pos[0, 2], [0, 0, -2 * inch], atol=1e-12)
    # Frame 2: the root turns 90 degrees about y, arm straight.
    np.testing.assert_allclose(pos[1, 3] - pos[1, 0], [0, 0, -12 * inch], atol=1e-12)
    expect = quat.from_axis_angle(np.array([0, 1.0, 0]), np.pi / 2)
    assert quat.qangle(m.rotations[0, 1], expect) < 1e-9


def test_length_unit_scales_offsets(tmp_path):
    amc, asf = write_tiny(tmp_path)
    asf.write_text(asf.read_text().replace("length 1.0", "length 0.45"))
    sk = read_asf(asf).skeleton
    assert sk.offsets[2, 0] == pytest.approx(10 * 0.0254 / 0.45)


def error_of(fn, *args, **kw) -> InputError:
    with pytest.raises(InputError) as info:
        fn(*args, **kw)
    return info.value


def assert_located(err: InputError, path: Path, pattern: str) -> None:
    assert err.path == str(path)
    assert err.line is not None and err.line >= 1
    assert str(err).startswith(f"{path}:{err.line}: ")
    assert re.search(pattern, str(err)), str(err)


@pytest.mark.parametrize("bad_amc,line,pattern", [
    ("1\nroot 1 2 3 0 0 0\narm\n", 5, "0 values, expected 1"),
    ("1\nroot 1 2 3 0 0 0\narm 1 2\n", 5, "2 values, expected 1"),
    ("1\nroot 1 2 3 0 0 0\narm abc\n", 5, "not a number: 'abc'"),
    ("1\nroot 1 2 3 0 0 0\narm nan\n", 5, "NaN or infinite"),
    ("1\nroot 1 2 inf 0 0 0\narm 0\n", 4, "NaN or infinite"),
    ("1\nroot 1 2 3 0 0 0\nleg 0\n", 5, "bone 'leg' is not in the skeleton"),
    ("1\nroot 1 2 3 0 0 0\narm 0\n2\nroot 1 2 3 0 0 0\n", 6, "frame 2 lacks bone 'arm'"),
    ("1\nroot 1 2 3 0 0 0\narm 0\n3\nroot 1 2 3 0 0 0\narm 0\n", 6, "3 does not follow 1"),
    ("garbage line\n", 3, "expected a frame number"),
])
def test_bad_amc(tmp_path, bad_amc, line, pattern):
    amc, asf = write_tiny(tmp_path)
    amc.write_text(":FULLY-SPECIFIED\n:DEGREES\n" + bad_amc)
    err = error_of(load_amc, amc, asf)
    assert_located(err, amc, pattern)
    assert err.line == line


def test_empty_and_binary_files(tmp_path):
    amc, asf = write_tiny(tmp_path)
    amc.write_bytes(b"")
    assert_located(error_of(load_amc, amc, asf), amc, "empty")
    amc.write_bytes(b":FULLY-SPECIFIED\n\x00\x01\x02garbage\xff")
    assert_located(error_of(load_amc, amc, asf), amc, "binary")
    amc.write_bytes(b"1\nroot \xff\xfe 2\n")
    assert_located(error_of(load_amc, amc, asf), amc, "UTF-8")
    asf.write_bytes(b"   \n\n")
    assert_located(error_of(read_asf, asf), asf, "empty")


@pytest.mark.parametrize("old,new,pattern", [
    (":root", ":notroot", "no :root section"),
    ("direction 1 0 0", "direction 1 x 0", "not a number"),
    ("length 10", "length nan", "NaN"),
    ("    dof rx", "    dof rq", "unsupported dof 'rq'"),
    ("    arm hand", "    arm finger", "unknown bone 'finger'"),
    ("axis 0 0 90  XYZ", "axis 0 0 90 XYQ", "bad axis order"),
    ("  end\n  begin\n     id 2", "  begin\n     id 2", "'begin' inside a bone"),
    ("angle deg", "angle grad", "deg or rad"),
])
def test_bad_asf(tmp_path, old, new, pattern):
    _, asf = write_tiny(tmp_path)
    text = asf.read_text()
    assert old in text
    asf.write_text(text.replace(old, new, 1))
    assert_located(error_of(read_asf, asf), asf, pattern)


def test_missing_asf_is_reported(tmp_path):
    amc, asf = write_tiny(tmp_path)
    asf.unlink()
    err = error_of(load_motion, amc)
    assert "t.asf" in str(err)


def test_root_order_permutes_the_amc_root_values(tmp_path):
    """``order`` in :root says which AMC root value is which; rotations apply in the
    listed order (first listed first), as for a bone's ``dof``."""
    _, asf = write_tiny(tmp_path, axis="0")
    asf.write_text(asf.read_text().replace("order TX TY TZ RX RY RZ", "order RZ TX RY TY RX TZ"))
    amc = tmp_path / "t_01.amc"
    az, ay, ax = 30.0, -50.0, 70.0
    amc.write_text(f":FULLY-SPECIFIED\n:DEGREES\n1\nroot {az} 1 {ay} 2 {ax} 3\narm 0\n")
    m = load_amc(amc, asf)
    np.testing.assert_allclose(m.root_positions[0], np.array([1, 2, 3]) * 0.0254)
    expect = quat.from_euler(np.array([ax, ay, az]), "XYZ", degrees=True)   # Rx · Ry · Rz
    assert quat.qangle(m.rotations[0, 0], expect) < 1e-7
    asf.write_text(asf.read_text().replace("order RZ TX RY TY RX TZ", "order TX TY TQ"))
    assert_located(error_of(read_asf, asf), asf, "bad root order")
