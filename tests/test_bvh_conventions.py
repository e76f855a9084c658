"""BVH conventions found in the wild: six channels everywhere, a static root with the travel
in its child, a rest pose lying along +X, Z up, units, exporters' joint names.

Each file is written from a known motion (tests/humanoid.py) and read back: world positions
equal the known motion's and a plain reference reader's, the unit chosen is the true one and
the standing height is within 2% of the truth.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MOCAP, require_path
from humanoid import STATURE, known_motion, names, reference_read, world_positions, write_bvh

from dancegraph.motion.bvh import UNITS, parse_bvh, read_bvh, save_bvh
from dancegraph.motion.kinematics import forward_kinematics, resample, sample
from dancegraph.motion.units import standing_height

BANDAI = MOCAP / "bvh" / "bandai_namco"

CONVENTIONS = {
    "mixamo-cm": dict(style="mixamo", unit=0.01),
    "bandai-six-static-root-rest-x": dict(style="bandai", unit=0.01, six=True,
                                          static_root=True, rest="x"),
    "daz-inch-z-up": dict(style="daz", unit=0.0254, up="z"),
    "unreal-mm-xyz": dict(style="unreal", unit=0.001, order="XYZ"),
    "unity-m-rest-x": dict(style="unity", unit=1.0, rest="x"),
    "cmu-acclaim": dict(style="cmu", unit=0.0254 / 0.45, order="ZYX"),
    "random-names-m-six": dict(style="random", unit=1.0, six=True),
    "mixamo-z-up-static-root": dict(style="mixamo", unit=0.01, up="z", six=True,
                                    static_root=True),
}


def _file_to_y(v: np.ndarray, up: str) -> np.ndarray:
    return np.stack([v[..., 0], v[..., 2], -v[..., 1]], -1) if up == "z" else v


@pytest.mark.parametrize("conv", sorted(CONVENTIONS))
def test_convention_reads_back_the_known_motion(conv):
    kw = CONVENTIONS[conv]
    km = known_motion(n=90, seed=3)
    truth = world_positions(km)
    text = write_bvh(km, **kw)
    m = parse_bvh(text)
    nm = names(kw["style"])
    pos = forward_kinematics(m)
    height = STATURE
    ref_names, ref = reference_read(text)
    ref_m = _file_to_y(ref * kw["unit"], kw.get("up", "y"))
    for role, joint in nm.items():
        j = m.skeleton.index(joint)
        np.testing.assert_allclose(pos[:, j], truth[role], atol=1e-9 * height, rtol=0)
        np.testing.assert_allclose(pos[:, j], ref_m[:, ref_names.index(joint)],
                                   atol=1e-9 * height, rtol=0)
    # every joint, end sites included, matches the reference reader
    for k, name in enumerate(ref_names):
        if name in m.skeleton.names:
            np.testing.assert_allclose(pos[:, m.skeleton.index(name)], ref_m[:, k],
                                       atol=1e-9 * height, rtol=0)
    assert m.skeleton.unit == kw["unit"]
    assert m.skeleton.up == kw.get("up", "y")
    assert m.skeleton.unit_rule.startswith("standing frame")
    assert m.skeleton.up_rule.startswith("standing frame")
    assert standing_height(m) == pytest.approx(STATURE, rel=0.02)
    # the travel is the root's, whichever joint carried it in the file
    np.testing.assert_allclose(m.root_positions, truth["hips"], atol=1e-9 * height)
    assert m.translation_joints == ()


def test_static_root_is_dropped_exactly_and_the_travel_is_kept():
    km = known_motion(n=40, seed=1)
    m = parse_bvh(write_bvh(km, style="bandai", six=True, static_root=True, rest="x"))
    assert m.skeleton.names[0] == "Hips" and "joint_Root" not in m.skeleton.names
    travel = np.linalg.norm(m.root_positions[-1, [0, 2]] - m.root_positions[0, [0, 2]])
    assert travel == pytest.approx(np.linalg.norm(km["root"][-1, [0, 2]] - km["root"][0, [0, 2]]))


def _moving_head_text() -> tuple[str, np.ndarray]:
    km = known_motion(n=30, seed=2)
    text = write_bvh(km, style="mixamo", unit=0.01, six=True)
    head, _, rows = text.partition("Frame Time: ")
    ft, _, rows = rows.partition("\n")
    data = np.array([r.split() for r in rows.strip().split("\n")], dtype=float)
    # the Neck's Yposition channel: find its column from the channel layout
    col = 0
    for line in head.split("\n"):
        line = line.strip()
        if line.startswith("JOINT mixamorig:Neck") or line.startswith("ROOT"):
            target = line
        if line.startswith("CHANNELS"):
            if target.startswith("JOINT mixamorig:Neck"):
                break
            col += int(line.split()[1])
    data[:, col + 1] += 5 * np.sin(np.arange(len(data)) / 3)  # the neck stretches (cm)
    body = "\n".join(" ".join(f"{v:.12g}" for v in r) for r in data)
    return f"{head}Frame Time: {ft}\n{body}\n", data


def test_varying_translation_of_a_joint_is_a_track_not_thrown_away(tmp_path):
    text, _ = _moving_head_text()
    m = parse_bvh(text)
    neck = m.skeleton.index("mixamorig:Neck")
    assert m.translation_joints == (neck,)
    names_, ref = reference_read(text)
    pos = forward_kinematics(m)
    for k, n in enumerate(names_):
        np.testing.assert_allclose(pos[:, m.skeleton.index(n)], ref[:, k] * 0.01,
                                   atol=1e-9 * STATURE, rtol=0)
    # kept by slicing, sampling, resampling and save_bvh
    assert m[3:7].translations.shape == (4, 1, 3)
    half = sample(m, np.array([2.5]))
    np.testing.assert_allclose(half.translations[0],
                               0.5 * (m.translations[2] + m.translations[3]))
    assert resample(m, 60).translations.shape[0] == resample(m, 60).n_frames
    b = read_bvh(save_bvh(m, tmp_path / "track.bvh"))
    assert b.translation_joints == (neck,)
    np.testing.assert_allclose(forward_kinematics(b), pos, atol=1e-6 * STATURE)


def test_a_copy_with_other_frames_must_carry_the_track():
    m = parse_bvh(_moving_head_text()[0])
    with pytest.raises(ValueError, match="translations"):
        m.with_arrays(m.root_positions[:5], m.rotations[:5])
    assert m.with_arrays(m.root_positions[:5], m.rotations[:5],
                         translation_joints=()).translations is None


@pytest.mark.parametrize("given", ["cm", 0.01, "centimetre"])
def test_unit_and_up_can_be_given(given):
    km = known_motion(n=20)
    m = parse_bvh(write_bvh(km, style="daz", unit=0.01, up="z"), unit=given, up="z")
    assert m.skeleton.unit == 0.01 and m.skeleton.up == "z"
    assert m.skeleton.unit_rule.startswith("given")


def test_unit_from_bones_when_the_clip_never_stands():
    km = known_motion(n=20)
    lying = dict(km)
    local = dict(km["local"])
    from scipy.spatial.transform import Rotation
    local["hips"] = Rotation.from_euler("z", 90, degrees=True) * local["hips"]
    lying["local"] = local
    m = parse_bvh(write_bvh(lying, style="mixamo", unit=0.0254))
    assert m.skeleton.unit == UNITS["inch"]
    assert m.skeleton.unit_rule.startswith("bone lengths")
    assert m.skeleton.up == "y" and m.skeleton.up_rule.startswith("rest pose")


@pytest.mark.parametrize("name", ["dataset-1_bow_happy_001", "dataset-1_walk_normal_001",
                                  "dataset-2_walk_normal_001"])
def test_bandai_namco_clips(name):
    path = require_path(BANDAI / f"{name}.bvh")
    m = read_bvh(path)
    assert m.skeleton.unit == 0.01 and m.skeleton.up == "y"
    assert m.skeleton.names[0] == "Hips"          # the static joint_Root re-rooted away
    h = standing_height(m)
    assert 1.55 < h < 1.75, h
    text = path.read_text()
    names_, ref = reference_read(text)
    pos = forward_kinematics(m)
    for k, n in enumerate(names_):
        if n in m.skeleton.names:
            np.testing.assert_allclose(pos[:, m.skeleton.index(n)], ref[:, k] * 0.01,
                                       atol=1e-9 * h, rtol=0)
    if "walk" in name:
        travel = np.linalg.norm(m.root_positions[-1, [0, 2]] - m.root_positions[0, [0, 2]])
        assert travel > 3.0   # metres: the walk crosses the floor


def test_a_track_survives_retargeting_by_name():
    from dancegraph.motion.library import retarget
    from dancegraph.motion.skeleton import Skeleton

    m = parse_bvh(_moving_head_text()[0])
    sk = m.skeleton
    big = Skeleton(names=sk.names, parents=sk.parents, offsets=sk.offsets * 2,
                   channels=sk.channels)
    r = retarget(m, big)
    assert r.translation_joints == m.translation_joints
    np.testing.assert_allclose(r.translations, 2 * m.translations)
    np.testing.assert_allclose(forward_kinematics(r), 2 * forward_kinematics(m), atol=1e-12)
