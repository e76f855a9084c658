"""A mixed library: CMU subject 05 (ASF/AMC), the DAZ BVH of CMU 60_10 and the six-channel
Bandai Namco clips, retargeted onto one skeleton, in one graph, dancing."""

from __future__ import annotations

import collections
import shutil
import warnings

import numpy as np
import pytest
from conftest import CMU, MOCAP, require_path

from dancegraph.graph.build import build_graph
from dancegraph.motion.joints import map_roles
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import load_library
from dancegraph.motion.units import standing_height
from dancegraph.pipeline import run_dance

SONG = MOCAP.parent / "music" / "annotated" / "gtzan_pop.00001.wav"


def _source(name: str) -> str:
    return "bandai" if name.startswith("dataset") else "daz" if "daz" in name else "cmu"


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mixed")
    cmu = require_path(CMU)
    for p in sorted(cmu.glob("05*")):
        shutil.copyfile(p, folder / p.name)
    shutil.copyfile(require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh"), folder / "daz.bvh")
    for p in sorted(require_path(MOCAP / "bvh" / "bandai_namco").glob("*.bvh")):
        shutil.copyfile(p, folder / p.name)
    (folder / "library.json").write_text(
        '{"clips": [{"file": "daz.bvh", "fps": 60, "style": "salsa"},'
        ' {"file": "dataset-1_walk_normal_001.bvh", "style": ["walk", "normal"],'
        ' "mirror": true}]}')
    return load_library(folder)


def test_mixed_library_loads_onto_one_skeleton(mixed):
    lib = mixed
    assert lib.reference == "05.asf"              # every skeleton maps all roles; most frames
    assert all(c.skeleton is lib.skeleton for c in lib.clips)
    how = dict(zip(lib.names, lib.retargeting, strict=True))
    assert how["daz"] == "semantic" and how["dataset-2_walk_normal_001"] == "semantic"
    assert how["05_02"] == "reference"
    i = lib.names.index("dataset-1_walk_normal_001")
    assert lib.styles[i] == ("walk", "normal") and lib.mirror[i]
    assert lib.styles[lib.names.index("daz")] == ("salsa",)
    assert lib.clip("daz").fps == 60.0
    # retargeted clips stand at the reference's size and keep their travel
    ref_h = standing_height(lib.clip("05_01"))
    for name in ("daz", "dataset-1_walk_normal_001"):
        assert standing_height(lib.clip(name)) == pytest.approx(ref_h, rel=0.05)
    walk = lib.clip("dataset-1_walk_normal_001")
    travel = np.linalg.norm(walk.root_positions[-1, [0, 2]] - walk.root_positions[0, [0, 2]])
    assert travel > 3.0
    # feet on the floor, head up
    roles = map_roles(lib.skeleton).joints
    pos = forward_kinematics(walk)
    assert np.median(pos[:, roles["head"], 1]) > 1.3
    assert abs(np.median(pos[:, [roles["left_toe"], roles["right_toe"]], 1].min(axis=1))) < 0.1


def test_mixed_graph_has_cross_source_transitions_and_dances(mixed, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # clips too short for one segment
        graph = build_graph(mixed, fps=30.0, cache=False)
    cross = collections.Counter()
    for s in graph.segments:
        if s.transition:
            a, b = s.label.split("->")
            if _source(a) != _source(b):
                cross[(_source(a), _source(b))] += 1
    assert cross[("bandai", "cmu")] > 0 and cross[("cmu", "bandai")] > 0, cross
    out = run_dance(require_path(SONG), tmp_path / "dance", graph=graph, seed=0)
    m = out["report"]["metrics"]
    walk = m["baseline_random_walk"]
    assert m["mean_abs_sigma_minus_1"] <= 0.10
    assert m["beat_sets_filled"] == 1.0
    assert m["bas_fact"] > walk["bas_fact"] and m["bas_bailando"] > walk["bas_bailando"]
    # foot locking at least about halves the skating (0.52 with the piecewise locks of
    # issue 13, 0.4-0.5 with whole-run locks before them)
    assert m["foot_skate"] <= 0.6 * m["foot_skate_before"]
