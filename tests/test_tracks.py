"""Per-joint translation tracks carried from the clips to the dance (issue 14 §1).

A library of BVH clips whose spine joint (a child of the root) has varying position
channels: the track must survive the library, the graph build (exact and default), the
graph file, the blends, the warp, foot locking and ``save_bvh``. The track used encodes
the clip and the clip time it was played from (x: which clip, z: a ramp over the clip),
so the dance's BVH says which source frame each output frame plays, and that is checked
against the played segments of the report.
"""

from __future__ import annotations

import numpy as np
import pytest

from dancegraph.examples import example_beats, example_library, example_skeleton
from dancegraph.graph.build import build_graph
from dancegraph.graph.model import MotionGraph
from dancegraph.motion.bvh import read_bvh, save_bvh
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import load_library
from dancegraph.synth.choreography import realise_plan
from dancegraph.synth.edit import make_plan

JOINT = "spine"
X_STEP = 0.01          # m: clip c's track is offset + (X_STEP * (c + 1), 0, RAMP * t / T)
RAMP = 0.04            # m over the clip
CODES = [m.name for m in example_library()]     # clip c of this list has code c


def _tracked(m, c: int):
    """Clip ``m`` with a varying local translation of its spine (the clip's code)."""
    j = m.skeleton.index(JOINT)
    t = np.arange(m.n_frames) / (m.n_frames - 1)
    tr = np.broadcast_to(m.skeleton.offsets[j], (m.n_frames, 3)).copy()
    tr[:, 0] += X_STEP * (c + 1)
    tr[:, 2] += RAMP * t
    return m.with_arrays(translation_joints=(j,), translations=tr[:, None])


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("tracklib")
    for c, m in enumerate(example_library()):
        save_bvh(_tracked(m, c), d / f"{m.name}.bvh")
    return d


@pytest.fixture(scope="module")
def library(folder):
    return load_library(folder)


def test_library_keeps_the_tracks(library):
    j = library.skeleton.index(JOINT)
    for c in library.clips:
        assert c.translation_joints == (j,), c.name
        assert np.ptp(c.translations[:, 0, 2]) == pytest.approx(RAMP, rel=1e-4)


def _decode(values):
    """(clip index, clip time fraction, distance from a clip code) of track values
    ``[F, 3]``."""
    d = values - example_skeleton().offsets[example_skeleton().index(JOINT)]
    clip = np.rint(d[:, 0] / X_STEP).astype(int) - 1
    return clip, d[:, 2] / RAMP, np.abs(d[:, 0] / X_STEP - np.rint(d[:, 0] / X_STEP))


@pytest.fixture(scope="module", params=[True, False], ids=["exact", "default"])
def graph(request, library):
    return build_graph(library, cache=False, exact=request.param)


def test_graph_holds_the_tracks(graph, library, tmp_path):
    j = library.skeleton.index(JOINT)
    assert graph.translation_joints == (j,)
    assert graph.translations.shape == (graph.root_positions.shape[0], 1, 3)
    for c, name in enumerate(graph.clip_names):
        m = graph.clip_motion(c)
        assert m.translation_joints == (j,)
        code, frac, _ = _decode(m.translations[:, 0])
        assert (code == CODES.index(name)).all()
        assert np.all(np.diff(frac) > 0)
    g2 = MotionGraph.load(graph.save(tmp_path / "t.graph"))
    assert g2.translation_joints == graph.translation_joints
    np.testing.assert_array_equal(g2.translations, graph.translations)
    for i in range(len(graph.segments)):
        a, b = graph.segment_motion(i), g2.segment_motion(i)
        assert a.translation_joints == (j,)
        np.testing.assert_array_equal(a.translations, b.translations)


def test_transition_blends_the_tracks_linearly(graph, library):
    j = library.skeleton.index(JOINT)
    trans = [s for s in graph.segments if s.transition]
    assert trans
    bl = graph.blend
    k = graph.blend_frames
    from dancegraph.graph.blend import blend_weights
    beta = blend_weights(k)
    for s in trans[:20]:
        r = bl.row(s.index)
        m = graph.segment_motion(s.index)
        pre = int(bl.pre[r])
        a0, b0 = int(bl.a0[r]), int(bl.b0[r])
        ta = graph.translations[a0:a0 + k, 0]
        tb = graph.translations[b0:b0 + k, 0]
        np.testing.assert_allclose(m.translations[pre:pre + k, 0],
                                   ta * (1 - beta)[:, None] + tb * beta[:, None], atol=1e-12)
        assert m.translation_joints == (j,)


def _check_dance(motion, report, graph, library, fps):
    """The dance's spine track plays each regular segment's source frames in order."""
    j = library.skeleton.index(JOINT)
    assert motion.translation_joints == (j,)
    tr = motion.translations[:, 0]
    assert np.ptp(tr[:, 2]) > 0.3 * RAMP             # it varies over the dance
    names = [c.name for c in library.clips]
    checked = 0
    for seg in report["segments"]:
        if seg["transition"]:
            continue
        # inside the segment: its last source frame plays up to a σ (≤ 2) frames before
        # t_end, the frames after blend into the next segment's first
        i0 = int(np.ceil(seg["t_start"] * fps)) + 1
        i1 = int(np.floor(seg["t_end"] * fps)) - 3
        if i1 - i0 < 3:
            continue
        code, frac, err = _decode(tr[i0:i1 + 1])
        assert (err < 1e-3).all()
        assert (code == CODES.index(seg["clip"])).all(), seg
        n = library.clips[names.index(seg["clip"])].n_frames
        lo, hi = seg["frame_start"] / (n - 1), seg["frame_end"] / (n - 1)
        slack = 2.0 / (n - 1)
        assert np.all(np.diff(frac) >= -1e-9), seg          # played forwards
        assert frac.min() >= lo - slack and frac.max() <= hi + slack, (seg, frac)
        checked += 1
    assert checked >= 2


def test_dance_plays_the_tracks_into_its_bvh(graph, library, tmp_path):
    plan, dance = make_plan(example_beats(), graph, seed=0)
    _check_dance(dance.motion, dance.report, graph, library, 30.0)
    # foot locking leaves the track alone
    np.testing.assert_array_equal(dance.motion.translations, dance.unlocked.translations)
    out = read_bvh(save_bvh(dance.motion, tmp_path / "dance.bvh"))
    j = library.skeleton.index(JOINT)
    assert out.translation_joints == (j,)
    np.testing.assert_allclose(out.translations, dance.motion.translations, atol=2e-6)
    np.testing.assert_allclose(forward_kinematics(out), forward_kinematics(dance.motion),
                               atol=1e-5)
    # the plan player plays the same frames
    real = realise_plan(plan, graph)
    np.testing.assert_array_equal(real.motion.translations, dance.motion.translations)
    np.testing.assert_array_equal(real.motion.rotations, dance.motion.rotations)


def test_mixed_library_untracked_clips_hold_the_offset(tmp_path):
    clips = example_library()
    for c, m in enumerate(clips):
        save_bvh(_tracked(m, c) if c % 2 == 0 else m, tmp_path / f"{m.name}.bvh")
    lib = load_library(tmp_path)
    g = build_graph(lib, cache=False, exact=True)
    j = lib.skeleton.index(JOINT)
    assert g.translation_joints == (j,)
    for c, name in enumerate(g.clip_names):
        m = g.clip_motion(c)
        src = [x for x in lib.clips if x.name == name][0]
        if src.translation_joints:
            assert np.ptp(m.translations[:, 0, 2]) > 0.5 * RAMP
        else:
            np.testing.assert_array_equal(m.translations[:, 0],
                                          np.broadcast_to(lib.skeleton.offsets[j],
                                                          (m.n_frames, 3)))


# -- retargeting by semantic joints ----------------------------------------------------

def _renamed(sk, scale: float = 1.0):
    """``sk`` with other joint names (so only semantic retargeting applies), offsets
    scaled."""
    from dancegraph.motion.skeleton import Skeleton
    return Skeleton(tuple(f"mixamorig:{n}" for n in sk.names), sk.parents, sk.offsets * scale,
                    sk.channels)


def _with_neck_track():
    from dancegraph.examples import example_motion
    m = example_motion()
    sk = m.skeleton
    js = (sk.index("spine"), sk.index("neck"))
    t = np.arange(m.n_frames) / m.fps
    tr = np.stack([sk.offsets[j] + 0.03 * np.stack([np.sin(2 * t + k), np.cos(3 * t),
                                                    np.sin(5 * t - k)], -1)
                   for k, j in enumerate(js)], axis=1)
    return m.with_arrays(translation_joints=js, translations=tr)


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_semantic_retargeting_carries_a_track_exactly_when_rest_poses_agree(scale):
    from dancegraph.motion.joints import map_roles
    from dancegraph.motion.retarget import retarget_semantic, twist_means
    from dancegraph.motion.retarget_byname import retarget_incompatibility

    m = _with_neck_track()
    target = _renamed(m.skeleton, scale)
    assert retarget_incompatibility(m.skeleton, target) is not None
    assert map_roles(target).joints == map_roles(m.skeleton).joints
    twist = twist_means([m.with_arrays(skeleton=target)], target)
    r = retarget_semantic(m, target, twist=twist)
    assert r.translation_joints == m.translation_joints
    height = m.skeleton.height()
    np.testing.assert_allclose(forward_kinematics(r), scale * forward_kinematics(m),
                               atol=1e-9 * height * scale, rtol=0)
    np.testing.assert_allclose(r.translations, scale * m.translations, atol=1e-12)


def test_semantic_retargeting_refuses_a_track_it_cannot_place():
    from dancegraph.errors import LibraryError
    from dancegraph.motion.retarget import retarget_semantic

    m = _with_neck_track()
    sk = m.skeleton
    end = sk.index("head_end")           # no role, and the target calls it otherwise
    tr = np.concatenate([m.translations, np.broadcast_to(sk.offsets[end],
                                                         (m.n_frames, 1, 3))], axis=1)
    bad = m.with_arrays(translation_joints=(*m.translation_joints, end), translations=tr)
    with pytest.raises(LibraryError, match="head_end.*no counterpart"):
        retarget_semantic(bad, _renamed(sk))


def test_a_track_of_the_hips_is_the_root_path():
    """A static root with the travelling hips below it (Bandai's layout, not re-rooted):
    the hips' track is in the retargeted root path, exactly."""
    from dancegraph.motion.retarget import retarget_semantic, twist_means
    from dancegraph.motion.skeleton import Motion, Skeleton

    m = _with_neck_track()
    sk = m.skeleton
    names = ("joint_Root",) + sk.names
    parents = np.concatenate([[-1], sk.parents + 1])
    parents[1] = 0
    offsets = np.concatenate([np.zeros((1, 3)), sk.offsets])
    channels = (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation",
                 "Yrotation"),) + sk.channels
    src_sk = Skeleton(names, parents, offsets, channels)
    rot = np.concatenate([np.broadcast_to([1.0, 0, 0, 0], (m.n_frames, 1, 4)), m.rotations],
                         axis=1)
    tj = (1,) + tuple(j + 1 for j in m.translation_joints)
    tr = np.concatenate([m.root_positions[:, None], m.translations], axis=1)
    src = Motion(src_sk, m.fps, np.zeros((m.n_frames, 3)), rot, name="static root",
                 translation_joints=tj, translations=tr)
    target = _renamed(sk)
    r = retarget_semantic(src, target,
                          twist=twist_means([m.with_arrays(skeleton=target)], target))
    np.testing.assert_allclose(r.root_positions, m.root_positions, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(r), forward_kinematics(m),
                               atol=1e-9 * sk.height(), rtol=0)
