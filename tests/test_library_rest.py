"""Retargeting by name between skeletons whose rest poses differ (issue 14 §2).

Two CMU subjects share their joint names but not their rest-pose bone directions (nor
their ASF ``axis`` frames, which the reader folds in): copying local rotations by name
turns each bone by its rest-pose difference (up to 14 degrees for the neck of 05 against
60). :func:`retarget` corrects it per joint, so every bone keeps its world direction.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import CMU, require_path
from scipy.spatial.transform import Rotation

from dancegraph import data
from dancegraph.motion import quat
from dancegraph.motion.asfamc import load_amc, read_asf
from dancegraph.motion.check import check_library
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import load_library
from dancegraph.motion.retarget_byname import rest_corrections, retarget, retarget_scale
from dancegraph.motion.skeleton import Motion, Skeleton

# ------------------------------------------------------------------- helpers


def _bone_angles(a: Motion, b: Motion) -> np.ndarray:
    """Per frame and bone (by joint name), the angle (radians) between the world
    directions of a bone in ``a`` and in ``b``: ``[F, B]``."""
    pa, pb = forward_kinematics(a), forward_kinematics(b)
    sa, sb = a.skeleton, b.skeleton
    cols = []
    for j in range(1, sb.n_joints):
        p = int(sb.parents[j])
        if np.linalg.norm(sb.offsets[j]) < 1e-9:
            continue
        ja, pa_ = sa.index(sb.names[j]), sa.index(sb.names[p])
        u, v = pa[:, ja] - pa[:, pa_], pb[:, j] - pb[:, p]
        cols.append(np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), (u * v).sum(axis=1)))
    return np.stack(cols, axis=1)


def _copied(motion: Motion, skeleton: Skeleton) -> Motion:
    """Today's old by-name retarget: local rotations copied unchanged."""
    rot = quat.identity((motion.n_frames, skeleton.n_joints))
    for j, n in enumerate(skeleton.names):
        if n in motion.skeleton.names:
            rot[:, j] = motion.rotations[:, motion.skeleton.index(n)]
    return Motion(skeleton=skeleton, fps=motion.fps, rotations=rot, name=motion.name,
                  root_positions=motion.root_positions * retarget_scale(motion.skeleton,
                                                                       skeleton))


# A small ASF body: (bone, parent, direction, length in file units).
_BONES = [
    ("lhipjoint", "root", (1, -0.5, 0.3), 2.0), ("lfemur", "lhipjoint", (0.2, -1, 0), 7.0),
    ("ltibia", "lfemur", (0, -1, 0.1), 7.0), ("lfoot", "ltibia", (0, -0.3, 1), 2.0),
    ("rhipjoint", "root", (-1, -0.5, 0.3), 2.0), ("rfemur", "rhipjoint", (-0.2, -1, 0), 7.0),
    ("rtibia", "rfemur", (0, -1, 0.1), 7.0), ("rfoot", "rtibia", (0, -0.3, 1), 2.0),
    ("lowerback", "root", (0, 1, -0.1), 3.0), ("upperback", "lowerback", (0, 1, 0.05), 3.0),
    ("head", "upperback", (0, 1, 0.2), 2.0), ("lhumerus", "upperback", (1, -0.2, 0), 5.0),
    ("lradius", "lhumerus", (1, 0, 0.1), 4.0), ("rhumerus", "upperback", (-1, -0.2, 0), 5.0),
    ("rradius", "rhumerus", (-1, 0, 0.1), 4.0),
]


def _asf_text(directions: dict, lengths: dict, axes: dict, root_orientation) -> str:
    lines = [":units", "  length 0.45", "  angle deg", ":root", "  order TX TY TZ RX RY RZ",
             "  axis XYZ", "  position 0 0 0",
             "  orientation " + " ".join(f"{v:.17g}" for v in root_orientation), ":bonedata"]
    for name, _p, _d, _l in _BONES:
        d = directions[name]
        lines += ["  begin", f"    name {name}",
                  "    direction " + " ".join(f"{v:.17g}" for v in d),
                  f"    length {lengths[name]:.17g}",
                  "    axis " + " ".join(f"{v:.17g}" for v in axes[name]) + " XYZ",
                  "    dof rx ry rz", "  end"]
    lines += [":hierarchy", "  begin"]
    kids: dict[str, list[str]] = {}
    for name, p, _d, _l in _BONES:
        kids.setdefault(p, []).append(name)
    lines += [f"    {p} {' '.join(cs)}" for p, cs in kids.items()]
    lines += ["  end", ""]
    return "\n".join(lines)


def _euler_xyz_deg(q: np.ndarray) -> np.ndarray:
    """ASF ``dof rx ry rz`` angles (degrees) of rotations ``M = Rz Ry Rx`` (w first)."""
    return Rotation.from_quat(quat.wxyz_to_xyzw(q)).as_euler("xyz", degrees=True)


def _amc_text(world: dict, root_pos: np.ndarray, axes_q: dict, parents: dict) -> str:
    """AMC frames whose bones have the world rotations ``world[bone]`` ([F, 4])."""
    n = len(root_pos)
    vals: dict[str, np.ndarray] = {}
    for name in ["root"] + [b for b, *_ in _BONES]:
        p = parents.get(name)
        local = world[name] if p is None else quat.qmul(quat.qconj(world[p]), world[name])
        c = axes_q[name]
        m = quat.qmul(quat.qmul(quat.qconj(c), local), c)      # M = C^-1 q C
        vals[name] = _euler_xyz_deg(m)
    out = [":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(n):
        out.append(str(f + 1))
        out.append("root " + " ".join(f"{v:.17g}" for v in (*root_pos[f], *vals["root"][f])))
        for name, *_ in _BONES:
            out.append(f"{name} " + " ".join(f"{v:.17g}" for v in vals[name][f]))
    return "\n".join(out) + "\n"


def _random_rotations(rng, shape, max_deg: float) -> np.ndarray:
    axis = rng.normal(size=(*shape, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    ang = np.radians(rng.uniform(-max_deg, max_deg, shape))
    return quat.from_axis_angle(axis, ang)


def _pair(tmp_path, *, length_scale: dict | float, seed: int = 0):
    """The same world motion on two ASF skeletons A and B: B's rest bones are A's turned
    by up to 40 degrees each, its ASF axis frames (and root orientation) differ, its
    lengths are A's times ``length_scale``. Returns the two motions (as read back)."""
    rng = np.random.default_rng(seed)
    names = [b for b, *_ in _BONES]
    parents = {b: p for b, p, *_ in _BONES}
    dir_a = {b: np.array(d, float) / np.linalg.norm(d) for b, _p, d, _l in _BONES}
    len_a = {b: float(ln) for b, _p, _d, ln in _BONES}
    turn = dict(zip(names, _random_rotations(rng, (len(names),), 40.0), strict=True))
    dir_b = {b: quat.qrot(quat.qconj(turn[b]), dir_a[b]) for b in names}   # R_b^-1 d_A
    scale = length_scale if isinstance(length_scale, dict) else dict.fromkeys(names,
                                                                              length_scale)
    len_b = {b: len_a[b] * scale[b] for b in names}
    ax_a = {b: rng.uniform(-30, 30, 3) for b in names}
    ax_b = {b: rng.uniform(-90, 90, 3) for b in names}
    (tmp_path / "a.asf").write_text(_asf_text(dir_a, len_a, ax_a, (0, 0, 0)))
    (tmp_path / "b.asf").write_text(_asf_text(dir_b, len_b, ax_b, rng.uniform(-40, 40, 3)))
    asf_a, asf_b = read_asf(tmp_path / "a.asf"), read_asf(tmp_path / "b.asf")
    n = 25
    world_a = {"root": _random_rotations(rng, (n,), 60.0)}
    for b in names:
        world_a[b] = quat.qmul(world_a[parents[b]], _random_rotations(rng, (n,), 70.0))
    world_b = {"root": world_a["root"]} | {b: quat.qmul(world_a[b], turn[b]) for b in names}
    root = np.cumsum(rng.normal(0, 0.3, (n, 3)), axis=0) + [0, 17, 0]
    ratio = retarget_scale(asf_a.skeleton, asf_b.skeleton)
    (tmp_path / "a.amc").write_text(_amc_text(world_a, root, asf_a.axes, parents))
    (tmp_path / "b.amc").write_text(_amc_text(world_b, root * ratio, asf_b.axes, parents))
    return (load_amc(tmp_path / "a.amc", asf_a, fps=30),
            load_amc(tmp_path / "b.amc", asf_b, fps=30))


# ------------------------------------------------------------------- constructed


def test_rotated_rest_bones_and_other_asf_axes_keep_world_positions(tmp_path):
    # B is A's skeleton with every rest bone turned, other axis frames, and 1.3 times
    # the size: the same dance retargeted from A onto B lands on B's own recording of it.
    a, b = _pair(tmp_path, length_scale=1.3)
    out = retarget(a, b.skeleton)
    assert out.skeleton is b.skeleton and out.n_frames == a.n_frames
    pos, want = forward_kinematics(out), forward_kinematics(b)
    height = b.skeleton.height()
    assert np.abs(pos - want).max() < 1e-9 * height
    np.testing.assert_allclose(pos, 1.3 * forward_kinematics(a), atol=1e-9 * height)
    assert _bone_angles(a, out).max() < 1e-9
    # Copying the rotations by name (the old retarget) turns bones by up to 40 degrees.
    old = _bone_angles(a, _copied(a, b.skeleton))
    assert np.degrees(old.max()) > 20 and np.degrees(old.mean()) > 5


def test_rotated_rest_bones_with_other_lengths_keep_bone_directions(tmp_path):
    names = [b for b, *_ in _BONES]
    rng = np.random.default_rng(7)
    scale = dict(zip(names, rng.uniform(0.7, 1.4, len(names)), strict=True))
    a, b = _pair(tmp_path, length_scale=scale, seed=1)
    out = retarget(a, b.skeleton)
    assert _bone_angles(a, out).max() < 1e-9
    assert _bone_angles(b, out).max() < 1e-9
    # steps keep their size relative to the legs
    np.testing.assert_allclose(out.root_positions, a.root_positions
                               * retarget_scale(a.skeleton, b.skeleton), rtol=1e-12)
    # and back again
    back = retarget(out, a.skeleton)
    assert _bone_angles(a, back).max() < 1e-9


def test_several_bone_directions_below_a_joint():
    # A BVH-like joint with three children in different directions (hips: two thighs and
    # the spine), all turned alike in the target: the Kabsch fit is exact.
    names = ("hips", "lhip", "lknee", "l_end", "rhip", "rknee", "r_end", "spine", "s_end")
    parents = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7])
    off = np.array([[0, 0, 0], [0.1, -0.05, 0], [0, -0.45, 0], [0, -0.4, 0.05],
                    [-0.1, -0.05, 0], [0, -0.45, 0], [0, -0.4, 0.05], [0, 0.2, 0],
                    [0, 0.3, 0.02]])
    rot3 = ("Zrotation", "Xrotation", "Yrotation")
    ch = (("Xposition", "Yposition", "Zposition", *rot3), rot3, rot3, (), rot3, rot3, (),
          rot3, ())
    src = Skeleton(names=names, parents=parents, offsets=off, channels=ch)
    rng = np.random.default_rng(3)
    turns = _random_rotations(rng, (len(names),), 35.0)
    toff = off.copy()
    for j in range(1, len(names)):
        toff[j] = quat.qrot(quat.qconj(turns[parents[j]]), off[j]) * 1.1
    tgt = Skeleton(names=names, parents=parents, offsets=toff, channels=ch)
    corr = rest_corrections(src, tgt)
    assert quat.qangle(corr[0], turns[0]) < 1e-9      # three directions fix the roll
    n = 30
    m = Motion(skeleton=src, fps=30, root_positions=rng.normal(size=(n, 3)),
               rotations=_random_rotations(rng, (n, len(names)), 90.0))
    out = retarget(m, tgt)
    assert _bone_angles(m, out).max() < 1e-9
    np.testing.assert_allclose(forward_kinematics(out), 1.1 * forward_kinematics(m),
                               atol=1e-9)


def test_same_rest_pose_copies_rotations_unchanged():
    # Bones of other lengths but the same directions: no correction, bit-identical copy.
    names = ("hips", "lhip", "lknee", "l_end", "rhip", "rknee", "r_end")
    parents = np.array([-1, 0, 1, 2, 0, 4, 5])
    off = np.array([[0, 0, 0], [0.1, 0, 0], [0, -0.45, 0], [0, -0.4, 0],
                    [-0.1, 0, 0], [0, -0.45, 0], [0, -0.4, 0]])
    rot3 = ("Zrotation", "Xrotation", "Yrotation")
    ch = (("Xposition", "Yposition", "Zposition", *rot3), rot3, rot3, (), rot3, rot3, ())
    src = Skeleton(names=names, parents=parents, offsets=off, channels=ch)
    tgt = Skeleton(names=names, parents=parents, offsets=off * [[1.0], [1.2], [0.9], [1.1],
                                                              [1.2], [0.9], [1.1]],
                   channels=ch)
    assert rest_corrections(src, tgt) is None
    rng = np.random.default_rng(0)
    rot = _random_rotations(rng, (20, len(names)), 90.0)
    rot[:, [3, 6]] = quat.identity()
    m = Motion(skeleton=src, fps=30, root_positions=rng.normal(size=(20, 3)), rotations=rot)
    np.testing.assert_array_equal(retarget(m, tgt).rotations, m.rotations)


# ------------------------------------------------------------------- real CMU subjects


@pytest.fixture(scope="module")
def two_subjects(tmp_path_factory):
    """A folder with 05_03 and 60_10 and both ASFs."""
    src, d = require_path(CMU), tmp_path_factory.mktemp("rest")
    for e in data.select_entries(["05_03", "60_10"]):
        shutil.copyfile(src / e.file, d / e.file)
    return d


def test_cmu_subjects_keep_their_bone_directions(two_subjects):
    # Subject 05's rest bones differ from 60's by up to 14.3 degrees (the neck): copied
    # by name, a 05 clip on 60's skeleton turns every bone by that much in every frame.
    d = two_subjects
    a05, a60 = read_asf(d / "05.asf"), read_asf(d / "60.asf")
    m05 = load_amc(d / "05_03.amc", a05, fps=120)
    before = np.degrees(_bone_angles(m05, _copied(m05, a60.skeleton)))
    assert before.mean() > 1.5 and before.max() > 14.0      # measured: 1.96, 14.28
    lib = load_library(d)
    assert lib.reference == "60.asf"
    assert lib.retargeting[lib.names.index("05_03")] == "by name"
    got = lib.clip("05_03")
    after = np.degrees(_bone_angles(m05, got))
    assert after.max() < 1e-6 and after.max() < 1e-6 * before.max()
    # steps keep their size: the root path is scaled by the leg ratio, as before
    np.testing.assert_allclose(got.root_positions, m05.root_positions
                               * retarget_scale(a05.skeleton, a60.skeleton), rtol=1e-12)
    # the other way round too, and the reference's own clip is untouched
    lib05 = load_library(d, skeleton="05")
    m60 = load_amc(d / "60_10.amc", a60, fps=60)
    assert np.degrees(_bone_angles(m60, lib05.clip("60_10"))).max() < 1e-6
    np.testing.assert_array_equal(lib05.clip("05_03").rotations, m05.rotations)


def test_library_check_says_which_reference_and_why(two_subjects, tmp_path):
    d = two_subjects
    lib = load_library(d)
    # 60_10's 1197 frames against 05_03's 434; both skeletons map every role
    assert lib.reference_rule == ("best mapped: 21 of 21 roles; the most frames (1197) of 2 "
                                  "skeletons mapped as well")
    assert load_library(d, skeleton="05").reference_rule == "the skeleton option"
    rep = check_library(d)
    js = rep.to_json()
    assert js["reference"] == "60.asf" and js["reference_rule"] == lib.reference_rule
    c05 = next(c for c in rep.clips if c.clip == "05_03")
    assert c05.retargeting == "by name" and c05.usable
    assert any("rest pose differs from the reference's by up to 14.3 degrees (at "
               "upperneck); corrected per joint" in n for n in c05.notes), c05.notes
    assert not any("rest pose" in n for c in rep.clips if c.clip == "60_10" for n in c.notes)
    # library.json's reference
    for f in d.iterdir():
        (tmp_path / f.name).symlink_to(f)
    (tmp_path / "library.json").write_text('{"reference": "05.asf"}')
    lib = load_library(tmp_path)
    assert lib.reference == "05.asf" and lib.reference_rule == "library.json's reference"
