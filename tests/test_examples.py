"""The built-in example (dancegraph.examples): a procedural dancer, its graph, song and beats."""

from __future__ import annotations

import numpy as np
import pytest

from dancegraph import examples as ex
from dancegraph.audio.beats import detect_beats
from dancegraph.motion.bvh import format_bvh, parse_bvh
from dancegraph.motion.joints import ROLES, find_joints
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.synth.footlock import contact_runs, find_legs, foot_contacts
from dancegraph.synth.search import choreograph


def test_skeleton_has_every_semantic_joint():
    sk = ex.example_skeleton()
    assert sk.n_joints == 20
    roles = find_joints(sk)
    assert set(roles) == set(ROLES)
    assert sk.names[roles["left_ankle"]] == "left_ankle"
    assert sk.names[roles["right_hand"]] == "right_wrist"
    assert sk.end_sites.sum() == 1 and sk.end_sites[sk.index("head_end")]
    rest = sk.rest_positions()
    # standing on the floor: the toes 0.95 m below the hips, left side at +X
    assert rest[sk.index("left_toe"), 1] == pytest.approx(-0.95)
    assert rest[sk.index("left_hip"), 0] > 0 > rest[sk.index("right_hip"), 0]


@pytest.mark.parametrize("name", ex.CLIP_NAMES)
def test_clip_stands_on_the_floor_and_plants_its_feet(name):
    m = ex.example_motion(name)
    assert m.name == name and m.fps == 30.0
    assert np.allclose(np.linalg.norm(m.rotations, axis=-1), 1.0)
    pos = forward_kinematics(m)
    sk = m.skeleton
    toes = pos[:, [sk.index("left_toe"), sk.index("right_toe")], 1]
    assert toes.min() > -1e-6            # never below the floor
    assert np.abs(toes.min(axis=0)).max() < 1e-6   # and each foot touches it
    legs = find_legs(sk)
    assert len(legs) == 2
    contact = foot_contacts(pos, m.fps, legs).any(axis=-1)
    frac = contact.mean(axis=0)
    assert np.all((frac > 0.5) & (frac < 1.0))
    # a planted foot (ankle at its flat-foot height) does not slide: the IK is exact
    for leg_i, leg in enumerate(legs):
        down = np.abs(pos[:, leg.ankle, 1] - pos[:, leg.ankle, 1].min()) < 1e-6
        assert down.mean() > 0.4
        for a, b in contact_runs(down):
            assert contact[a:b, leg_i].all()
            xz = pos[a:b, leg.ankle][:, [0, 2]]
            assert np.ptp(xz, axis=0).max() < 1e-3, (name, leg_i, a, b)
    # the head stays above the hips (no broken IK)
    assert np.all(pos[:, sk.index("head"), 1] > pos[:, 0, 1] + 0.4)


def test_clips_are_deterministic_and_differ():
    a, b = ex.example_motion("groove"), ex.example_motion("groove")
    assert np.array_equal(a.rotations, b.rotations)
    assert np.array_equal(a.root_positions, b.root_positions)
    lib = ex.example_library()
    assert [m.name for m in lib] == list(ex.CLIP_NAMES)
    assert len({m.n_frames for m in lib}) == len(lib)     # five tempos
    assert all(m.skeleton is lib[0].skeleton for m in lib)


def test_turn_clip_turns():
    from dancegraph.motion.kinematics import root_yaw

    yaw = np.unwrap(root_yaw(ex.example_motion("groove")))
    assert np.ptp(yaw) == pytest.approx(np.pi / 2, abs=0.1)


def test_unknown_clip_name():
    with pytest.raises(KeyError, match="warmup"):
        ex.example_motion("tango")


def test_clip_survives_a_bvh_round_trip():
    m = ex.example_motion("chill")[:40]
    back = parse_bvh(format_bvh(m))
    assert back.skeleton.names == m.skeleton.names
    assert np.allclose(forward_kinematics(back), forward_kinematics(m), atol=1e-4)


def test_graph_joins_every_clip_and_is_cached(tmp_path):
    g = ex.example_graph()
    assert ex.example_graph() is g
    s = g.summary()
    assert s["clips_in_graph"] == len(ex.CLIP_NAMES)
    assert s["cross_clip_transitions"] > 10
    assert s["big"] > 0 and s["tiny"] > 0
    for i in range(len(g.segments)):
        assert len(g.successors(i)) >= 1


def test_song_matches_its_beats():
    y, sr = ex.example_song()
    assert y.dtype == np.float32 and sr == 22050
    assert len(y) / sr == pytest.approx(9.0)
    assert np.abs(y).max() == pytest.approx(0.8, abs=1e-6)
    y2, _ = ex.example_song()
    y2[:] = 0                                   # a fresh copy: the cache is untouched
    assert np.abs(ex.example_song()[0]).max() > 0
    b = ex.example_beats()
    assert len(b) == 16 and b.bpm == ex.SONG_BPM
    assert np.allclose(np.diff(b.times), 0.5)
    assert np.all(np.isin(b.downbeats, b.times)) and len(b.downbeats) == 4
    assert b.strength.min() >= 0 and b.strength.max() == 1.0
    # the tracker hears the grid the example claims
    found = detect_beats(y, sr)
    assert found.bpm == pytest.approx(120.0, rel=0.03)
    near = np.abs(found.times[:, None] - b.times[None, :]).min(axis=1)
    assert np.median(near) < 0.05
    with pytest.raises(ValueError):
        ex.example_song(1000)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_choreograph_on_the_example(seed):
    beats, graph = ex.example_beats(), ex.example_graph()
    y, sr = ex.example_song()
    dance = choreograph(beats, graph, rng=np.random.default_rng(seed), duration=len(y) / sr)
    assert dance.motion.n_frames == round(len(y) / sr * 30)
    metrics = dance.report["metrics"]
    assert metrics["beat_sets_filled"] == 1.0
    assert metrics["mean_abs_sigma_minus_1"] < 0.15
    again = choreograph(beats, graph, rng=np.random.default_rng(seed), duration=len(y) / sr)
    assert np.array_equal(again.motion.rotations, dance.motion.rotations)
