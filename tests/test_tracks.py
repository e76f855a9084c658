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


# -- the real Bandai Namco clips --------------------------------------------------------

def _grid_beats(n: int = 80, ibi: float = 0.5):
    from dancegraph.audio.beats import Beats
    t = 0.5 + ibi * np.arange(n)
    return Beats(times=t, bpm=60.0 / ibi, tempo_curve=np.full(n, 60.0 / ibi),
                 downbeats=t[::4], strength=np.ones(n), method="grid", meter=4)


def _wobbled_root(text: str) -> str:
    """The Bandai file with a small varying yaw of its static ``joint_Root``: the root no
    longer stays put, so the travel stays a translation track of its child ``Hips``."""
    head, _, rest = text.partition("Frame Time:")
    ft, _, rows = rest.partition("\n")
    out = []
    for k, row in enumerate(rows.strip().split("\n")):
        v = row.split()
        v[5] = f"{float(v[5]) + 3.0 * np.sin(k / 9.0):.6f}"     # Yrotation of joint_Root
        out.append(" ".join(v))
    return f"{head}Frame Time:{ft}\n" + "\n".join(out) + "\n"


def _bandai_folder(tmp_path, *, wobble: bool, cmu=("05_01", "05_02", "05_03")):
    import shutil

    from conftest import CMU, MOCAP, require_path
    folder = tmp_path / ("wobbled" if wobble else "plain")
    folder.mkdir()
    for p in sorted(require_path(MOCAP / "bvh" / "bandai_namco").glob("*.bvh")):
        text = p.read_text()
        (folder / p.name).write_text(_wobbled_root(text) if wobble else text)
    cmu_dir = require_path(CMU)
    shutil.copyfile(cmu_dir / "05.asf", folder / "05.asf")
    for n in cmu:
        shutil.copyfile(cmu_dir / f"{n}.amc", folder / f"{n}.amc")
    return folder


def _bandai_dance(lib, graph, tmp_path):
    """Dances (a few seeds) until Bandai segments are played; their played segments, the
    dance, and the dance read back from its BVH (checked against a plain reader)."""
    import warnings

    from humanoid import reference_read
    for seed in range(6):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, dance = make_plan(_grid_beats(), graph, seed=seed, baseline=False)
        played = [s for s in dance.report["segments"]
                  if not s["transition"] and s["clip"].startswith("dataset")]
        if played:
            break
    assert played, "no Bandai segment danced"
    path = save_bvh(dance.motion, tmp_path / f"dance-{seed}.bvh")
    back = read_bvh(path)
    names_, ref = reference_read(path.read_text())
    pos = forward_kinematics(back)
    height = lib.skeleton.height()
    u = back.skeleton.unit
    for k, n in enumerate(names_):
        if n in back.skeleton.names:
            np.testing.assert_allclose(pos[:, back.skeleton.index(n)], ref[:, k] * u,
                                       atol=1e-9 * height, rtol=0)
    np.testing.assert_allclose(pos, forward_kinematics(dance.motion), atol=1e-5 * height)
    return played, dance, back


def _hips_travel_matches(lib, graph, played, motion, fps=30.0):
    """Where a Bandai clip is played, the dance's hips cover the floor as the clip's do."""
    from dancegraph.motion.joints import map_roles
    hips = map_roles(lib.skeleton).joints["hips"]
    out = forward_kinematics(motion)[:, hips][:, [0, 2]]
    checked = 0
    for s in played:
        c = graph.clip_names.index(s["clip"])
        seg = next(g for g in graph.segments if not g.transition and g.clip == c
                   and g.src_start == s["frame_start"] and g.src_stop == s["frame_end"])
        src = forward_kinematics(graph.clip_motion(c))[seg.start:seg.stop, hips][:, [0, 2]]
        i0 = int(np.ceil(s["t_start"] * fps))
        i1 = min(int(np.floor(s["t_end"] * fps)), len(out) - 1)
        if i1 - i0 < 10:
            continue
        d_src = np.linalg.norm(src[-1] - src[0])
        d_out = np.linalg.norm(out[i1] - out[i0])
        assert d_out == pytest.approx(d_src, rel=0.1, abs=0.08), s
        checked += 1
    assert checked


def test_bandai_travel_survives_the_dance(tmp_path):
    """The shared clips as they are (the static root re-rooted away, the travel in the
    root), semantically retargeted onto CMU subject 05."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lib = load_library(_bandai_folder(tmp_path, wobble=False))
        graph = build_graph(lib, cache=False)
    assert graph.translation_joints == ()
    played, dance, _ = _bandai_dance(lib, graph, tmp_path)
    _hips_travel_matches(lib, graph, played, dance.motion)


def test_bandai_travel_in_a_track_survives_the_dance(tmp_path):
    """The same clips with a moving root, so the travel stays the ``Hips`` translation
    track when read: semantic retargeting onto CMU subject 05 makes it the root path
    (exactly the source's hips path, scaled), and the dance keeps it."""
    import warnings

    from dancegraph.motion.joints import map_roles
    folder = _bandai_folder(tmp_path, wobble=True)
    raw = read_bvh(folder / "dataset-2_walk_normal_001.bvh")
    hips_src = raw.skeleton.index("Hips")
    assert raw.skeleton.names[0] == "joint_Root" and raw.translation_joints == (hips_src,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lib = load_library(folder)
        graph = build_graph(lib, cache=False)
    assert lib.reference == "05.asf"
    walk = lib.clip("dataset-2_walk_normal_001")
    i = lib.names.index(walk.name)
    assert lib.retargeting[i] == "semantic" and walk.translation_joints == ()
    hips = map_roles(lib.skeleton).joints["hips"]
    want = forward_kinematics(raw)[:, hips_src] * lib.scales[i]
    got = forward_kinematics(walk)[:, hips]
    np.testing.assert_allclose(got, want, atol=1e-9 * lib.skeleton.height(), rtol=0)
    assert np.linalg.norm(got[-1, [0, 2]] - got[0, [0, 2]]) > 3.0 * lib.scales[i]
    played, dance, _ = _bandai_dance(lib, graph, tmp_path)
    _hips_travel_matches(lib, graph, played, dance.motion)


def test_a_graph_file_of_the_old_layout_asks_for_a_rebuild(tmp_path):
    import io
    import json

    from dancegraph.errors import InputError
    from dancegraph.examples import example_graph
    from dancegraph.graph.fileformat import FORMAT_VERSION

    assert FORMAT_VERSION == 4
    g = example_graph()
    assert g.translation_joints == () and g.translations is None
    z = dict(np.load(g.save(tmp_path / "new.graph")))
    assert z["track_joints"].shape == (0,) and z["translations"].shape == (len(z["rotations"]),
                                                                          0, 3)
    back = MotionGraph.load(tmp_path / "new.graph")
    assert back.translation_joints == () and back.translations is None
    meta = json.loads(bytes(z["meta"]).decode())
    meta["format_version"] = 3
    old = {k: v for k, v in z.items() if k not in ("track_joints", "translations")}
    old["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **old)
    (tmp_path / "old.graph").write_bytes(buf.getvalue())
    with pytest.raises(InputError, match="format 3 is not supported .*reads 4.*rebuild it"):
        MotionGraph.load(tmp_path / "old.graph")


def test_an_edited_plan_replays_the_tracks_incrementally(graph):
    from dancegraph.synth.edit import regenerate
    plan, _ = make_plan(example_beats(), graph, seed=0)
    real = realise_plan(plan, graph)
    edited = regenerate(plan, 3.0, 5.0, seed=7, graph=graph)
    fresh = realise_plan(edited, graph)
    again = realise_plan(edited, graph, previous=real)
    assert fresh.motion.translation_joints == graph.translation_joints
    np.testing.assert_array_equal(again.motion.translations, fresh.motion.translations)
    np.testing.assert_array_equal(again.motion.rotations, fresh.motion.rotations)


def test_mirroring_moves_a_track_to_the_other_side():
    from dancegraph.motion.mirror import mirror
    m = _with_neck_track()
    sk = m.skeleton
    left, right = sk.index("left_elbow"), sk.index("right_elbow")
    tr = np.concatenate([m.translations, (sk.offsets[left] + 0.02 * m.translations[:, :1]
                                          - 0.02 * sk.offsets[sk.index("spine")])], axis=1)
    m = m.with_arrays(translation_joints=(*m.translation_joints, left), translations=tr)
    q = mirror(m)
    assert q.translation_joints == tuple(sorted((*m.translation_joints[:2], right)))
    p_, q_ = forward_kinematics(m), forward_kinematics(q)
    flip = np.array([-1.0, 1.0, 1.0])
    for a in range(sk.n_joints):
        b = int(np.flatnonzero(np.array([n == sk.names[a].replace("left", "right")
                                          if "left" in sk.names[a] else
                                          n == sk.names[a].replace("right", "left")
                                          for n in sk.names]))[0])
        np.testing.assert_allclose(q_[:, a] * flip, p_[:, b], atol=1e-9)
    back = mirror(q)
    assert back.translation_joints == m.translation_joints
    np.testing.assert_allclose(back.translations, m.translations, atol=1e-15)
