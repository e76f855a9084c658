"""Transition blends keep a foot planted on both sides still (graph.blend.plant_shift).

A constructed pair of standing poses whose planted foot lies 10 cm apart after the
alignment: the shifted blend keeps that foot within a few millimetres, the plain linear
root blend (the correction left out) slides it the whole way; a foot not held down
``hold`` frames either side is left alone. On the shared CMU library, the transitions the
build shifts skate less on their blend frames than the plain build's, the others are
unchanged, and no target starts with a root jump.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph.examples import example_library, example_skeleton
from dancegraph.graph.blend import _blend, _smooth_blends, foot_points, plant_shift
from dancegraph.graph.build import build_graph
from dancegraph.graph.model import MotionGraph
from dancegraph.graph.walk import assemble
from dancegraph.motion import quat
from dancegraph.motion.contacts import find_legs, foot_contacts
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import load_library
from dancegraph.motion.skeleton import Motion

K = 10
FRAMES = 40          # per clip
A0, B0 = 15, FRAMES + 15


def _pose(sk, *, knee: float, right_up: bool, yaw: float, at: tuple[float, float]):
    """``FRAMES`` still frames of the rest pose: the left knee bent by ``knee`` rad, the
    right hip flexed 35 degrees (that foot 12 cm up) when ``right_up``, the body yawed by
    ``yaw`` and standing at ``at`` (x, z)."""
    rot = np.zeros((FRAMES, sk.n_joints, 4))
    rot[..., 0] = 1.0
    rot[:, 0] = quat.yaw_quat(yaw)
    rot[:, sk.index("left_knee")] = quat.from_axis_angle(np.array([1.0, 0, 0]), knee)
    if right_up:
        rot[:, sk.index("right_hip")] = quat.from_axis_angle(np.array([1.0, 0, 0]), -0.61)
    root = np.tile(sk.offsets[0], (FRAMES, 1))
    root[:, 0], root[:, 2] = at
    return root, rot


def _library(*, right_up: bool = True, b_moving: bool = False):
    """Clip A (frames 0-39) at the origin facing +Z; clip B (40-79) yawed 0.5 rad at
    (1, 2) with the left knee bent 8 degrees (its left foot 6 cm back from where A's
    would be). ``b_moving``: B glides along x at 1 m/s (too fast for a contact)."""
    sk = example_skeleton()
    ra, qa = _pose(sk, knee=0.0, right_up=right_up, yaw=0.0, at=(0.0, 0.0))
    rb, qb = _pose(sk, knee=0.14, right_up=right_up, yaw=0.5, at=(1.0, 2.0))
    if b_moving:
        rb[:, 0] += np.arange(FRAMES) / 30.0
    root, rot = np.concatenate([ra, rb]), np.concatenate([qa, qb])
    pos = np.concatenate([forward_kinematics(Motion(sk, 30.0, r, q))
                          for r, q in ((ra, qa), (rb, qb))])
    legs = find_legs(sk)
    con = np.concatenate([foot_contacts(p, 30.0, legs) for p in (pos[:FRAMES], pos[FRAMES:])])
    return sk, root, rot, pos, con, legs


def _alignment(miss=(0.09, -0.04)):
    """``T(θ, x0, z0)`` undoing B's yaw and putting B's root ``miss`` (m) off A's."""
    th = -0.5
    c, s = np.cos(th), np.sin(th)
    x0 = miss[0] - (c * 1.0 + s * 2.0)
    z0 = miss[1] - (-s * 1.0 + c * 2.0)
    return np.array([th]), np.array([x0]), np.array([z0])


def _foot_path(sk, root, rot, pos, th, x0, z0, leg):
    """The horizontal path of ``leg``'s ankle and ball: A's frame before the blend, the
    ``K`` blended frames, B's frame after it (aligned), shape (K + 2, 2, 2)."""
    rp, rq = _blend(root, rot, np.array([A0]), np.array([B0]), th, x0, z0, K)
    mid = forward_kinematics(Motion(sk, 30.0, rp[0], rq[0]))
    nxt = pos[B0 + K]
    c, s = np.cos(th[0]), np.sin(th[0])
    nxt = np.stack([c * nxt[:, 0] + s * nxt[:, 2] + x0[0], nxt[:, 1],
                    -s * nxt[:, 0] + c * nxt[:, 2] + z0[0]], axis=-1)
    seq = np.concatenate([pos[A0 - 1][None], mid, nxt[None]])
    return seq[:, [leg.ankle, leg.toe]][..., [0, 2]]


def _drift(path: np.ndarray) -> float:
    """Largest horizontal distance (m) of a foot point from where A planted it."""
    return float(np.linalg.norm(path - path[:1], axis=-1).max())


def test_a_planted_foot_stays_put_through_the_blend():
    sk, root, rot, pos, con, legs = _library()
    left = legs[0]
    assert con[A0:A0 + K, 0].all() and con[B0:B0 + K, 0].all()      # planted both sides
    assert not con[A0:A0 + K, 1].any() and not con[B0:B0 + K, 1].any()   # right foot up
    th, x0, z0 = _alignment()
    d = plant_shift(pos, con, foot_points(legs), np.array([A0]), np.array([B0]), th, x0, z0,
                    K)
    # the displacement: the 9.8 cm the alignment misses by, plus the bent knee's
    assert 0.1 < np.linalg.norm(d) < 0.2
    path = _foot_path(sk, root, rot, pos, th, x0 - d[:, 0], z0 - d[:, 1], left)
    # still within a few millimetres: the bent knee tilts B's foot by 8 degrees, so its
    # ankle and ball disagree by 1 cm and each keeps half of that; their mean stays put
    assert _drift(path) < 0.006
    assert _drift(path.mean(axis=1, keepdims=True)) < 0.001
    # the body carries the difference: the root moves by |d| over the blend
    rp, _ = _blend(root, rot, np.array([A0]), np.array([B0]), th, x0 - d[:, 0],
                   z0 - d[:, 1], K)
    plain, _ = _blend(root, rot, np.array([A0]), np.array([B0]), th, x0, z0, K)
    assert np.linalg.norm((plain - rp)[0, -1, [0, 2]]) == pytest.approx(np.linalg.norm(d))
    # and the blend still passes the rejection test
    mid = forward_kinematics(Motion(sk, 30.0, rp[0], _blend(
        root, rot, np.array([A0]), np.array([B0]), th, x0 - d[:, 0], z0 - d[:, 1], K)[1][0]))
    assert _smooth_blends(pos, mid[None], np.array([A0]), np.array([B0]), th,
                          x0 - d[:, 0], z0 - d[:, 1], K).all()


def test_the_plain_linear_root_blend_slides_the_planted_foot():
    """The companion: the same check fails without the correction (d left out)."""
    sk, root, rot, pos, con, legs = _library()
    th, x0, z0 = _alignment()
    path = _foot_path(sk, root, rot, pos, th, x0, z0, legs[0])
    assert _drift(path) > 0.1
    # most of it in one third of a second: the mid-blend frames slide fastest
    step = np.linalg.norm(np.diff(path[:, 0], axis=0), axis=-1)
    assert step.max() > 0.015


def test_no_plant_no_shift():
    """B's feet move too fast for a contact: nothing is planted on both sides, so the
    blend is the plain one; and with both feet planted the shift is their mean."""
    _, _, _, pos, con, legs = _library(b_moving=True)
    th, x0, z0 = _alignment()
    assert not con[B0:B0 + K].any()
    d = plant_shift(pos, con, foot_points(legs), np.array([A0]), np.array([B0]), th, x0, z0,
                    K)
    assert np.array_equal(d, np.zeros((1, 2)))
    _, _, _, pos, con, legs = _library(right_up=False)
    assert con[A0:A0 + K].all() and con[B0:B0 + K].all()
    feet = foot_points(legs)
    both = plant_shift(pos, con, feet, np.array([A0]), np.array([B0]), th, x0, z0, K)
    one = [plant_shift(pos, con[:, [i]], feet[[i]], np.array([A0]), np.array([B0]), th, x0,
                       z0, K) for i in range(2)]
    np.testing.assert_allclose(both, (one[0] + one[1]) / 2, atol=1e-12)
    assert np.linalg.norm(one[0] - one[1]) > 0.03          # the bent knee: feet disagree


def test_only_feet_held_either_side_are_kept_put():
    """The foot must be down on the ``hold`` frames before and after the blend, inside
    A's and B's clips: lifted on one frame before it, or with the hold reaching past a
    clip's end, the blend is left plain."""
    _, _, _, pos, con, legs = _library()
    th, x0, z0 = _alignment()
    feet = foot_points(legs)
    clips = np.repeat([0, 1], FRAMES)

    def shift(c, hold):
        return plant_shift(pos, c, feet, np.array([A0]), np.array([B0]), th, x0, z0, K,
                           clips=clips, hold=hold)

    full = shift(con, 0)
    assert np.linalg.norm(full) > 0.1
    np.testing.assert_array_equal(shift(con, 15), full)       # A0 - 15 = frame 0
    assert not shift(con, 16).any()                           # frame -1: before A's clip
    assert not shift(con, FRAMES - (B0 - FRAMES + K) + 1).any()   # past B's last frame
    lifted = con.copy()
    lifted[A0 - 5, 0] = False                                 # the left foot up once
    np.testing.assert_array_equal(shift(lifted, 4), full)
    assert not shift(lifted, 5).any()
    gap = con.copy()
    gap[A0 + 3, 0, 0] = False                   # the ankle lifts mid-blend, the ball stays
    assert np.linalg.norm(shift(gap, 0)) > 0.1
    gap[A0 + 3, 0, 1] = False                   # both points up on one blended frame
    assert not shift(gap, 0).any()


def _blend_skate(graph, sample: np.ndarray) -> tuple[dict, dict]:
    """Per sampled transition (keyed by its blend frames ``a0, b0``): the foot skating
    (sum of speeds, count) on its blend frames in ``source, transition, target`` played
    one after the other (contacts of that motion, as the metric finds them), and the
    largest root step into the target over the target's own first step."""
    legs = find_legs(graph.skeleton)
    trans = [s for s in graph.segments if s.transition]
    skate, join = {}, {}
    for s in (trans[i] for i in sample if i < len(trans)):
        r = graph.blend.row(s.index)
        key = (int(graph.blend.a0[r]), int(graph.blend.b0[r]))
        a, b = graph.segments[s.source], graph.segments[s.target]
        pos = forward_kinematics(assemble(graph, [s.source, s.index, s.target]))
        con = foot_contacts(pos, graph.fps, legs)
        lo, hi = a.n_frames, a.n_frames + s.n_frames
        tot = cnt = 0.0
        for li, leg in enumerate(legs):
            for k, j in enumerate((leg.ankle, leg.toe)):
                v = np.linalg.norm(np.gradient(pos[:, j][:, [0, 2]], axis=0), axis=-1)
                c = con[lo:hi, li, k]
                tot += float(v[lo:hi][c].sum()) * graph.fps
                cnt += int(c.sum())
        skate[key] = (tot, cnt)
        if b.n_frames > 1:
            step = np.linalg.norm(pos[hi, 0] - pos[hi - 1, 0])
            join[key] = step - np.linalg.norm(pos[hi + 1, 0] - pos[hi, 0])
    return skate, join


def test_blend_frames_skate_less_on_the_shared_library():
    lib = load_library(require_path(CMU))
    plant = build_graph(lib, cache=False, plant_feet=True)
    plain = build_graph(lib, cache=False, plant_feet=False)
    assert plant.build_params.plant_feet and not plain.build_params.plant_feet
    st = plant.stats
    assert 0.1 < st["plant_shifted"] < 0.5
    assert 0.01 < st["plant_shift_p50"] < 0.1 < st["plant_shift_p95"] < 0.3
    px, pz = _plain_alignment(plain, plant)
    moved = (plant.blend.x0 != px) | (plant.blend.z0 != pz)
    shifted = {(int(a), int(b)): bool(m) for a, b, m in zip(plant.blend.a0, plant.blend.b0,
                                                            moved, strict=True)}
    sample = np.arange(0, 2000, 3)
    got, join = _blend_skate(plant, sample)
    ref, _ = _blend_skate(plain, sample)
    keys = sorted(set(got) & set(ref))
    assert len(keys) > 500
    mean = {}
    for name, t in (("plant", got), ("plain", ref)):
        for part, sel in (("all", keys), ("shifted", [k for k in keys if shifted.get(k)]),
                          ("kept", [k for k in keys if not shifted.get(k)])):
            mean[name, part] = sum(t[k][0] for k in sel) / sum(t[k][1] for k in sel)
    assert mean["plant", "shifted"] < 0.7 * mean["plain", "shifted"], mean
    assert mean["plant", "kept"] == pytest.approx(mean["plain", "kept"], rel=1e-9)
    assert mean["plant", "all"] < 0.95 * mean["plain", "all"], mean
    # The target continues from where the body is: no root jump into it (the offset
    # rides on the stored T→B edge transform).
    assert max(join.values()) < 0.01


def _plain_alignment(plain, plant) -> tuple[np.ndarray, np.ndarray]:
    """The plain build's ``x0``, ``z0`` of each of ``plant``'s blends (matched by their
    frames; ``plant``'s own where the plain build has no such blend)."""
    at = {(int(a), int(b)): (float(x), float(z)) for a, b, x, z in zip(
        plain.blend.a0, plain.blend.b0, plain.blend.x0, plain.blend.z0, strict=True)}
    xz = np.array([at.get((int(a), int(b)), (float(x), float(z))) for a, b, x, z in zip(
        plant.blend.a0, plant.blend.b0, plant.blend.x0, plant.blend.z0, strict=True)])
    return xz[:, 0], xz[:, 1]


def test_a_graph_file_from_before_plant_feet_reads_as_plain(tmp_path):
    """A file written before ``plant_feet`` existed holds plain alignments: it says so."""
    path = build_graph(example_library(), fps=30.0, cache=False,
                       plant_feet=True).save(tmp_path / "g.graph")
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(bytes(data["meta"]).decode())
    assert meta["params"]["plant_feet"] is True
    assert MotionGraph.load(path).build_params.plant_feet
    del meta["params"]["plant_feet"]
    data["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    old = tmp_path / "old.graph"
    with open(old, "wb") as f:
        np.savez(f, **data)
    g = MotionGraph.load(old)
    assert not g.build_params.plant_feet
    # its fresh joins are left plain too
    x0, z0 = g.plant_alignment(g.blend.a0[:3], g.blend.b0[:3], g.blend.theta[:3],
                               g.blend.x0[:3], g.blend.z0[:3])
    np.testing.assert_array_equal(x0, g.blend.x0[:3])
