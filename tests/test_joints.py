"""Semantic joints: by name for the common exporters, by topology for unknown names."""

from __future__ import annotations

import humanoid
import numpy as np
import pytest
from conftest import CMU, MOCAP, require_path
from humanoid import known_motion, write_bvh

from dancegraph.motion.asfamc import read_asf
from dancegraph.motion.bvh import parse_bvh
from dancegraph.motion.io import load_motion
from dancegraph.motion.joints import HUMANOID_ROLES, ROLES, find_joints, map_roles
from dancegraph.motion.skeleton import Skeleton


def chain(names: list[str]) -> Skeleton:
    n = len(names)
    return Skeleton(names=tuple(names), parents=np.arange(-1, n - 1), offsets=np.ones((n, 3)),
                    channels=tuple(("Zrotation", "Xrotation", "Yrotation") for _ in names))


def named(sk: Skeleton) -> dict[str, str]:
    return {k: sk.names[v] for k, v in find_joints(sk).items()}


def test_cmu_names():
    sk = read_asf(require_path(CMU / "05.asf")).skeleton
    assert named(sk) == {
        "hips": "root", "left_hip": "lfemur", "right_hip": "rfemur", "left_knee": "ltibia",
        "right_knee": "rtibia", "left_ankle": "lfoot", "right_ankle": "rfoot",
        "left_toe": "ltoes", "right_toe": "rtoes", "head": "head", "left_hand": "lhand",
        "right_hand": "rhand"}


def test_daz_names_and_toe_fallback():
    sk = load_motion(require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh"), fps=60).skeleton
    got = named(sk)
    assert got["hips"] == "hip" and got["left_hip"] == "lThigh" and got["right_knee"] == "rShin"
    assert got["left_ankle"] == "lFoot" and got["left_toe"] == "lFoot_end"
    assert got["head"] == "head" and got["left_hand"] == "lHand"
    assert set(got) == set(ROLES)


def test_common_and_prefixed_bvh_names():
    names = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg",
             "RightLeg", "RightFoot", "RightToeBase", "Spine", "Head", "LeftHand", "RightHand"]
    assert named(chain(names)) == {
        "hips": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg",
        "left_knee": "LeftLeg", "right_knee": "RightLeg", "left_ankle": "LeftFoot",
        "right_ankle": "RightFoot", "left_toe": "LeftToeBase", "right_toe": "RightToeBase",
        "head": "Head", "left_hand": "LeftHand", "right_hand": "RightHand"}
    mix = named(chain(["mixamorig:Hips", "mixamorig:LeftUpLeg", "mixamorig:Left_Foot"]))
    assert mix == {"hips": "mixamorig:Hips", "left_hip": "mixamorig:LeftUpLeg",
                   "left_ankle": "mixamorig:Left_Foot"}


def test_missing_roles_are_absent_and_hips_fall_back_to_root():
    got = find_joints(chain(["Pelvis_not", "Torso", "Neck"]))
    assert got == {"hips": 0}
    assert find_joints(chain(["pelvis", "head"])) == {"hips": 0, "head": 1}


# --- the humanoid role set (map_roles) ------------------------------------------------


@pytest.mark.parametrize("style", ["mixamo", "daz", "bandai", "unreal", "unity", "cmu"])
def test_every_exporter_maps_every_role_by_name(style):
    nm = humanoid.names(style)
    m = parse_bvh(write_bvh(known_motion(n=5), style=style))
    rm = map_roles(m.skeleton)
    assert rm.missing == []
    assert set(rm.how.values()) == {"name"}
    for role in HUMANOID_ROLES:
        assert m.skeleton.names[rm.joints[role]] == nm[role], role


@pytest.mark.parametrize("seed", range(5))
def test_random_names_still_find_legs_arms_and_head_by_topology(seed):
    rng = np.random.default_rng(seed)
    nm = humanoid.names("random", rng)
    m = parse_bvh(write_bvh(known_motion(n=5), style="random", joint_names=nm))
    rm = map_roles(m.skeleton)
    assert set(rm.how.values()) == {"topology"}
    for role in HUMANOID_ROLES:
        assert role in rm.joints, role
        assert m.skeleton.names[rm.joints[role]] == nm[role], role
    # find_joints' legs (foot locking) come from the topology too
    fj = find_joints(m.skeleton)
    for side in ("left", "right"):
        assert m.skeleton.names[fj[f"{side}_ankle"]] == nm[f"{side}_ankle"]


def test_real_skeletons_map_every_role():
    for path in (MOCAP / "bvh" / "cmu_60_10_daz.bvh",
                 MOCAP / "bvh" / "bandai_namco" / "dataset-1_bow_happy_001.bvh"):
        m = load_motion(require_path(path))
        assert map_roles(m.skeleton).missing == []
