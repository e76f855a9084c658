"""load_library on the real CMU folder, library.json, unknown clips, retargeting."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph import data
from dancegraph.errors import InputError, LibraryError
from dancegraph.motion import quat
from dancegraph.motion.asfamc import load_amc, read_asf
from dancegraph.motion.joints import map_roles
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import (
    LibraryWarning,
    leg_length,
    load_library,
    retarget,
)
from dancegraph.motion.retarget_byname import rest_corrections
from dancegraph.motion.skeleton import Motion, Skeleton


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir()}


def _cut_amc(src: Path, dst: Path, n_frames: int, rename: tuple[str, str] | None = None):
    """Copy the first ``n_frames`` frames of an AMC file (optionally renaming a bone)."""
    lines = src.read_text().splitlines(keepends=True)
    out = []
    for line in lines:
        if line.strip() == str(n_frames + 1):
            break
        out.append(line)
    text = "".join(out)
    if rename:
        text = text.replace(f"\n{rename[0]} ", f"\n{rename[1]} ")
    dst.write_text(text)


@pytest.fixture(scope="module")
def cmu_library():
    folder = require_path(CMU)
    before = _snapshot(folder)
    with warnings.catch_warnings():
        warnings.simplefilter("error", LibraryWarning)  # every CMU clip is in the registry
        lib = load_library(folder, progress=True)
    assert _snapshot(folder) == before  # never writes into the library folder
    return lib


def test_shared_library(cmu_library):
    lib = cmu_library
    assert len(lib.files) == len(lib) == len(lib.sha256) == len(lib.clip_frames)
    assert len(lib.sources) >= 35
    stems = {n.split("#")[0] for n in lib.names}
    assert len(lib) >= 38
    assert stems >= {f"05_{t:02d}" for t in range(1, 21)} | {f"60_{t:02d}" for t in
                                                              range(1, 16)}
    # capture glitches: the short ones repaired, the long ones cut (see test_glitch.py)
    cut = sorted({n.split("#")[0] for n in lib.names if "#" in n})
    assert cut == ["05_17", "60_08", "60_15"]
    assert lib.clip_frames[lib.names.index("05_10")] == (253, 817)   # one good part kept
    assert "60_08#1" in lib.names and lib.clip_frames[lib.names.index("60_08#2")][0] > 3000
    assert all(c.skeleton is lib.skeleton for c in lib.clips)  # one skeleton
    # Subject 60 has more frames (31k at 60 fps vs 18k at 120 fps): it is the reference.
    assert lib.reference == "60.asf"
    for clip, f, h, (a, b) in zip(lib.clips, lib.files, lib.sha256, lib.clip_frames,
                                  strict=True):
        entry = data.registry_entry(f.name)
        assert clip.fps == (120.0 if clip.name.startswith("05") else 60.0)
        assert clip.n_frames == b - a and 0 <= a < b <= entry.frames
        if not any(src.left_out for src in lib.sources if src.file == f):
            assert (a, b) == (0, entry.frames)
        assert h == entry.sha256
    for src in lib.sources:
        kept = sum(b - a for a, b in src.glitches.pieces)
        dropped = sum(b - a for _, a, b, _ in src.left_out)
        assert kept + dropped == data.registry_entry(src.file.name).frames
    assert set(lib.fps_sources) == {"registry"}
    assert lib.skeleton_files == {"05.asf": data.registry_entry("05.asf").sha256,
                                  "60.asf": data.registry_entry("60.asf").sha256}
    assert lib.clip_skeletons.count("05.asf") == sum(n.startswith("05") for n in lib.names)
    assert lib.warnings == []
    assert lib.n_frames == sum(e.frames for e in data.registry() if e.kind == "amc") - sum(
        b - a for s in lib.sources for _, a, b, _ in s.left_out)


@pytest.fixture(scope="module")
def pair_dir(tmp_path_factory):
    """A folder with copies of 05_03 and 60_10 and their ASFs."""
    src, d = require_path(CMU), tmp_path_factory.mktemp("pair")
    for e in data.select_entries(["05_03", "60_10"]):
        shutil.copyfile(src / e.file, d / e.file)
    return d


def test_reference_choice_and_retarget_on_real_clips(cmu_library, pair_dir):
    folder = pair_dir
    lib05 = load_library(folder, skeleton="05")
    assert lib05.reference == "05.asf"
    lib60 = load_library(folder)
    assert lib60.reference == "60.asf"  # 1197 frames of 60_10 against 434 of 05_03
    assert lib05.fingerprint != lib60.fingerprint
    assert load_library(folder, skeleton="05.asf").fingerprint == lib05.fingerprint
    a05, a60 = read_asf(folder / "05.asf"), read_asf(folder / "60.asf")
    assert lib05.skeleton is lib05.clip("05_03").skeleton
    assert lib05.skeleton.offsets == pytest.approx(a05.skeleton.offsets)

    # Clips of the reference subject are untouched.
    orig05 = load_amc(folder / "05_03.amc", a05)
    np.testing.assert_array_equal(lib05.clip("05_03").rotations, orig05.rotations)
    np.testing.assert_array_equal(lib05.clip("05_03").root_positions, orig05.root_positions)
    # Clips of subject 60: local rotations corrected for the rest-pose difference
    # (q = C_parent^-1 q C_joint, tests/test_library_rest.py), root path scaled by the
    # leg ratio.
    orig60 = load_amc(folder / "60_10.amc", a60, fps=60)
    ratio = leg_length(a05.skeleton) / leg_length(a60.skeleton)
    assert 0.95 < ratio < 1.0  # subject 05's legs are a little shorter
    got = lib05.clip("60_10")
    np.testing.assert_allclose(got.root_positions, orig60.root_positions * ratio)
    corr = rest_corrections(a60.skeleton, a05.skeleton)
    sk5 = a05.skeleton
    for j in np.flatnonzero(~sk5.end_sites):
        k = a60.skeleton.index(sk5.names[j])
        want = quat.qmul(orig60.rotations[:, k], corr[j])
        if j > 0:
            want = quat.qmul(quat.qconj(corr[sk5.parents[j]]), want)
        assert np.abs(np.abs((got.rotations[:, j] * want).sum(-1)) - 1).max() < 1e-12
    assert got.fps == 60.0
    assert lib05.scales[lib05.names.index("60_10")] == pytest.approx(ratio)
    assert cmu_library.scales[cmu_library.names.index("05_03")] == pytest.approx(1 / ratio)
    # The leg is femur + tibia: hip (joint lfemur) to ankle (joint lfoot).
    sk = a05.skeleton
    femur_tibia = np.linalg.norm(sk.offsets[sk.index("ltibia")]) + np.linalg.norm(
        sk.offsets[sk.index("lfoot")])
    right = np.linalg.norm(sk.offsets[sk.index("rtibia")]) + np.linalg.norm(
        sk.offsets[sk.index("rfoot")])
    assert leg_length(sk) == pytest.approx((femur_tibia + right) / 2)
    # Other spellings of the reference.
    assert load_library(pair_dir, skeleton="60.asf").reference \
        == "60.asf"
    with pytest.raises(LibraryError, match="'77'.*05.asf, 60.asf"):
        load_library(pair_dir, skeleton="77")


def test_renamed_known_clip_found_by_sha256(tmp_path):
    src = require_path(CMU)
    shutil.copyfile(src / "60.asf", tmp_path / "61.asf")
    shutil.copyfile(src / "60_10.amc", tmp_path / "61_01.amc")
    with warnings.catch_warnings():
        warnings.simplefilter("error", LibraryWarning)
        lib = load_library(tmp_path)
    assert lib.clip("61_01").fps == 60.0 and lib.fps_sources == ["registry"]
    assert lib.reference == "61.asf"


def test_unknown_clip_warns_and_library_json_overrides(tmp_path):
    src = require_path(CMU)
    shutil.copyfile(src / "60.asf", tmp_path / "61.asf")
    _cut_amc(src / "60_10.amc", tmp_path / "61_01.amc", 90)
    before = _snapshot(tmp_path)
    with pytest.warns(LibraryWarning, match=r"61_01\.amc: frame rate unknown.*120 fps"):
        lib = load_library(tmp_path)
    clip = lib.clip("61_01")
    assert clip.n_frames == 90 and clip.fps == 120.0
    assert lib.fps_sources == ["default"] and len(lib.warnings) == 1
    seen: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("error", LibraryWarning)
        load_library(tmp_path, on_warning=seen.append)  # the CLI's route: no warnings.warn
    assert seen == lib.warnings
    assert _snapshot(tmp_path) == before

    # library.json gives the rate (and here a skeleton file with another name).
    shutil.move(tmp_path / "61.asf", tmp_path / "partner.asf")
    (tmp_path / "library.json").write_text(json.dumps(
        {"clips": [{"file": "61_01.amc", "skeleton": "partner.asf", "fps": 60}]}))
    with warnings.catch_warnings():
        warnings.simplefilter("error", LibraryWarning)
        lib = load_library(tmp_path)
    assert lib.clip("61_01").fps == 60.0 and lib.fps_sources == ["library.json"]
    assert lib.reference == "partner.asf"
    assert lib.skeleton_files == {"partner.asf": data.registry_entry("60.asf").sha256}

    # library.json wins over the registry too.
    shutil.copyfile(src / "05_03.amc", tmp_path / "05_03.amc")
    shutil.copyfile(src / "05.asf", tmp_path / "05.asf")
    (tmp_path / "library.json").write_text(json.dumps(
        {"fps": 30, "clips": [{"file": "61_01.amc", "skeleton": "partner.asf", "fps": 60}]}))
    lib = load_library(tmp_path)
    assert lib.clip("05_03").fps == 30.0 and lib.clip("61_01").fps == 60.0


@pytest.mark.parametrize("text, match", [
    ('{"clips": [{"file": "a.amc", ', r"library\.json:1: invalid JSON"),
    ('{"clips": [{"file": "x.amc", "fps": 60}]}', r"not in the folder: x\.amc"),
    ('{"clips": [{"file": "05_03.amc", "fps": -1}]}', "fps must be a positive number"),
    ('{"fps": 1e-300}', "top level: fps must be a positive number"),
    ('{"clips": [{"fps": 60}]}', r'clips\[0\]: expected an object with a "file"'),
    ('[1, 2]', "expected an object"),
    # These were ignored without a word (a misspelt key, the second entry winning, a
    # BVH-only option on an AMC clip, an empty style tag).
    ('{"fps": 60, "clip": []}', "top level: unknown key 'clip'"),
    ('{"clips": [{"file": "05_03.amc", "frame_rate": 60}]}', "unknown key 'frame_rate'"),
    ('{"clips": [{"file": "05_03.amc", "fps": 60}, {"file": "05_03.AMC", "fps": 30}]}',
     r"clips\[1\] \(05_03\.AMC\): the clip is listed twice"),
    ('{"clips": [{"file": "05_03.amc", "unit": "cm"}]}', "unit is for BVH and FBX clips"),
    ('{"clips": [{"file": "05_03.amc", "up": "z"}]}', "up is for BVH and FBX clips"),
    ('{"clips": [{"file": "05_03.amc", "style": ""}]}', "style must be a tag"),
    ('{"clips": [{"file": "05_03.amc", "style": []}]}', "style must be a tag"),
])
def test_bad_library_json(tmp_path, text, match):
    src = require_path(CMU)
    shutil.copyfile(src / "05.asf", tmp_path / "05.asf")
    _cut_amc(src / "05_03.amc", tmp_path / "05_03.amc", 20)
    (tmp_path / "library.json").write_text(text)
    with pytest.raises(InputError, match=match):
        load_library(tmp_path)


def test_library_json_saved_with_a_byte_order_mark_is_read(tmp_path):
    # Notepad's UTF-8 starts with a BOM: it was "invalid JSON: Unexpected UTF-8 BOM".
    src = require_path(CMU)
    shutil.copyfile(src / "05.asf", tmp_path / "05.asf")
    _cut_amc(src / "05_03.amc", tmp_path / "05_03.amc", 20)
    (tmp_path / "library.json").write_bytes(
        b"\xef\xbb\xbf" + json.dumps({"clips": [{"file": "05_03.amc", "fps": 60}]}).encode())
    lib = load_library(tmp_path)
    assert lib.clip("05_03").fps == 60.0 and lib.fps_sources == ["library.json"]


def test_renamed_bone_is_retargeted_semantically_and_a_legless_skeleton_refused(tmp_path):
    src = require_path(CMU)
    for name in ("05.asf", "60.asf"):
        shutil.copyfile(src / name, tmp_path / name)
    _cut_amc(src / "05_03.amc", tmp_path / "05_03.amc", 200)
    _cut_amc(src / "60_10.amc", tmp_path / "60_10.amc", 50)
    # Subject "07": subject 60's skeleton with one bone renamed, in ASF and AMC alike.
    asf = (src / "60.asf").read_text().replace("lhumerus", "lupperarm")
    (tmp_path / "07.asf").write_text(asf)
    _cut_amc(src / "60_10.amc", tmp_path / "07_01.amc", 30, rename=("lhumerus", "lupperarm"))
    (tmp_path / "library.json").write_text('{"fps": 60, "reference": "60.asf"}')
    lib = load_library(tmp_path)
    assert lib.reference == "60.asf" and len(lib) == 3
    assert dict(zip(lib.names, lib.retargeting, strict=True)) == {
        "05_03": "by name", "07_01": "semantic", "60_10": "reference"}
    # the same motion on an identical rest pose: the same world positions of the role
    # joints; the others within the roll matched to the reference clips' mean twist
    a = forward_kinematics(lib.clip("07_01"))
    b = forward_kinematics(lib.clip("60_10")[:30])
    roles = list(map_roles(lib.skeleton).joints.values())
    assert np.abs(a[:, roles] - b[:, roles]).max() < 1e-9
    assert np.abs(a - b).max() < 0.02
    # A BVH with no legs cannot be put on a humanoid
    (tmp_path / "arm.bvh").write_text(
        "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
        "Zrotation Xrotation Yrotation\n JOINT b\n {\n  OFFSET 0 10 0\n  CHANNELS 3 "
        "Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\n"
        "MOTION\nFrames: 40\nFrame Time: 0.1\n" + "0 0 0 0 0 0 0 0 0\n" * 40)
    with pytest.raises(LibraryError, match=r"1 clip\(s\) cannot be retargeted.*arm"):
        load_library(tmp_path)


def test_empty_and_missing(tmp_path):
    with pytest.raises(LibraryError, match="no motion clips"):
        load_library(tmp_path)
    shutil.copyfile(require_path(CMU) / "05.asf", tmp_path / "05.asf")
    with pytest.raises(LibraryError, match="no motion clips") as info:
        load_library(tmp_path)
    assert "subfolders" not in str(info.value)
    # clips only in subfolders (CMU's subjects/NN/ layout): the error names them
    for sub in ("subjects/05", "subjects/60", "extra"):
        (tmp_path / sub).mkdir(parents=True)
    _cut_amc(CMU / "60_10.amc", tmp_path / "subjects" / "60" / "60_10.amc", 10)
    _cut_amc(CMU / "60_10.amc", tmp_path / "subjects" / "05" / "05_01.amc", 10)
    with pytest.raises(LibraryError, match=r"no motion clips .* in this folder; 2 are in its "
                       r"subfolders \(subjects/\): a library is one folder, give one of them"):
        load_library(tmp_path)
    shutil.rmtree(tmp_path / "subjects")
    with pytest.raises(LibraryError, match="not found"):
        load_library(tmp_path / "nope")
    _cut_amc(CMU / "60_10.amc", tmp_path / "60_10.amc", 10)
    with pytest.raises(LibraryError, match=r"60_10\.amc: skeleton file 60\.asf not found"):
        load_library(tmp_path, strict=True)
    with pytest.warns(LibraryWarning, match=r"60_10\.amc: skeleton file 60\.asf not found"), \
            pytest.raises(LibraryError, match=r"no usable clips: 1 clip file\(s\) cannot be read "
                          r"\(60_10\.amc: skeleton file 60\.asf not found"):
        load_library(tmp_path)


def test_corrupt_clip_is_input_error(tmp_path):
    src = require_path(CMU)
    shutil.copyfile(src / "05.asf", tmp_path / "05.asf")
    (tmp_path / "05_03.amc").write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 2 x 4 5 6\n")
    with pytest.raises(InputError, match="05_03.amc:4: bone 'root': not a number"):
        load_library(tmp_path, strict=True)
    with pytest.warns(LibraryWarning, match="05_03.amc:4: bone 'root'"), \
            pytest.raises(LibraryError, match="no usable clips"):
        load_library(tmp_path)


# ------------------------------------------------------------ retarget, constructed


def _legs(scale_legs: float = 1.0, scale_all: float = 1.0, extra: bool = False) -> Skeleton:
    names = ["root", "lfemur", "ltibia", "lfoot", "lfoot_end", "rfemur", "rtibia", "rfoot",
             "rfoot_end", "spine", "head_end"]
    parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9]
    leg = scale_legs
    offsets = np.array([
        [0, 0, 0], [0.1, 0, 0], [0, -0.45 * leg, 0], [0, -0.4 * leg, 0], [0, 0, 0.1],
        [-0.1, 0, 0], [0, -0.45 * leg, 0], [0, -0.4 * leg, 0], [0, 0, 0.1],
        [0, 0.5, 0], [0, 0.2, 0]]) * scale_all
    rot3 = ("Zrotation", "Xrotation", "Yrotation")
    channels = [("Xposition", "Yposition", "Zposition", *rot3), rot3, rot3, rot3, (),
                rot3, rot3, rot3, (), rot3, ()]
    if extra:  # a moving joint the others lack
        names.append("tail")
        parents.append(0)
        offsets = np.vstack([offsets, [0, 0, -0.3]])
        channels.append(rot3)
    return Skeleton(names=tuple(names), parents=np.array(parents), offsets=offsets,
                    channels=tuple(channels))


def _random_motion(sk: Skeleton, n: int = 40, seed: int = 0) -> Motion:
    rng = np.random.default_rng(seed)
    rot = quat.from_euler(rng.uniform(-1, 1, (n, sk.n_joints, 3)), "ZXY")
    rot[:, sk.end_sites] = quat.identity()
    root = np.cumsum(rng.normal(0, 0.02, (n, 3)), axis=0) + [0.3, 0.9, -1.2]
    return Motion(skeleton=sk, fps=30, root_positions=root, rotations=rot, name="m")


def test_retarget_scales_root_by_leg_ratio():
    src, tgt = _legs(1.0), _legs(1.5)
    m = _random_motion(src)
    out = retarget(m, tgt)
    assert out.skeleton is tgt and out.fps == 30 and out.name == "m"
    assert leg_length(src) == pytest.approx(0.85) and leg_length(tgt) == pytest.approx(1.275)
    np.testing.assert_allclose(out.root_positions, m.root_positions * 1.5)
    np.testing.assert_array_equal(out.rotations, m.rotations)
    assert retarget(m, src) is m


def test_retarget_uniformly_scaled_body_scales_fk():
    # A body twice as big doing the same rotations: FK positions exactly double.
    src, tgt = _legs(), _legs(scale_all=2.0)
    m = _random_motion(src, seed=3)
    out = retarget(m, tgt)
    np.testing.assert_allclose(forward_kinematics(out), 2 * forward_kinematics(m), atol=1e-12)


def test_retarget_reorders_joints_by_name():
    src = _legs()
    order = [0, 5, 6, 7, 8, 1, 2, 3, 4, 9, 10]  # right leg first
    parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9]
    tgt = Skeleton(names=tuple(src.names[i] for i in order), parents=np.array(parents),
                   offsets=src.offsets[order], channels=tuple(src.channels[i] for i in order))
    m = _random_motion(src, seed=5)
    out = retarget(m, tgt)
    np.testing.assert_allclose(forward_kinematics(out)[:, [order.index(j) for j in range(11)]],
                               forward_kinematics(m), atol=1e-12)


def test_retarget_refuses_other_joint_names():
    m = _random_motion(_legs(extra=True))
    with pytest.raises(LibraryError, match="cannot retarget.*tail"):
        retarget(m, _legs())
    with pytest.raises(LibraryError, match="lacks: tail"):
        retarget(_random_motion(_legs()), _legs(extra=True))


def test_bvh_clips(tmp_path):
    src = require_path(CMU.parent / "bvh" / "cmu_60_10_daz.bvh")
    shutil.copyfile(src, tmp_path / "daz.bvh")
    lib = load_library(tmp_path)
    assert lib.fps_sources == ["header"] and lib.clip("daz").fps == 120.0  # the header's rate
    assert lib.reference == "daz.bvh" and lib.skeleton_files == {}
    assert lib.sha256 == [data.sha256_file(src)]
    (tmp_path / "library.json").write_text('{"clips": [{"file": "daz.bvh", "fps": 60}]}')
    lib = load_library(tmp_path)
    # the leading T-pose frame is a jump of 1.1 m: cut, the clip keeps the file's frames
    assert lib.clip("daz").fps == 60.0 and lib.clip("daz").n_frames == 1197
    assert lib.clip_frames == [(1, 1198)]
    assert lib.sources[0].left_out == [("daz", 0, 1, "too short"), ("daz", 1, 1, "jump")]

    # A CMU clip (ASF bone names) next to the DAZ BVH (hip/lThigh/...): the BVH has the
    # most frames, so it is the reference and the AMC clip is retargeted semantically.
    shutil.copyfile(CMU / "05.asf", tmp_path / "05.asf")
    _cut_amc(CMU / "05_03.amc", tmp_path / "05_03.amc", 100)
    lib = load_library(tmp_path)
    assert lib.reference == "daz.bvh" and lib.retargeting == ["semantic", "reference"]
    assert lib.clip("05_03").skeleton is lib.skeleton


def test_hidden_files_ignored(pair_dir, tmp_path):
    for p in pair_dir.iterdir():
        shutil.copyfile(p, tmp_path / p.name)
    (tmp_path / ".05_03.amc.x1.part.amc").write_text("half a download")
    lib = load_library(tmp_path)
    assert lib.names == ["05_03", "60_10"]
