"""Semantic joint lookup by name."""

from __future__ import annotations

import numpy as np
from conftest import CMU, MOCAP, require_path

from dancegraph.motion.asfamc import read_asf
from dancegraph.motion.io import load_motion
from dancegraph.motion.joints import ROLES, find_joints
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
