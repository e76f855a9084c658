"""motion.mirror: left/right pairs by name or topology, the reflection, its involution."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph.errors import InputError
from dancegraph.examples import example_library, example_motion
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.mirror import lateral_axis, mirror, mirror_pairs
from dancegraph.motion.skeleton import Skeleton


def _renamed(sk: Skeleton, names) -> Skeleton:
    return Skeleton(names=tuple(names), parents=sk.parents, offsets=sk.offsets,
                    channels=sk.channels)


def test_example_mirror_is_an_exact_reflection_and_an_involution():
    for m in example_library():
        sk = m.skeleton
        pairs = mirror_pairs(sk)
        mm = mirror(m)
        assert mm.name == f"{m.name}-mirror" and mirror(mm).name == m.name
        back = mirror(mm)
        assert np.abs(back.rotations - m.rotations).max() <= 1e-12
        assert np.abs(back.root_positions - m.root_positions).max() <= 1e-12
        p, q = forward_kinematics(m), forward_kinematics(mm)
        np.testing.assert_allclose(q[:, pairs] * [-1, 1, 1], p, atol=1e-9)
        assert not np.allclose(mm.rotations, m.rotations)   # something moved
        # rotations stay unit quaternions
        np.testing.assert_allclose(np.linalg.norm(mm.rotations, axis=-1), 1.0, atol=1e-12)


def test_pairs_by_topology_when_names_say_nothing():
    sk = example_motion().skeleton
    by_name = mirror_pairs(sk)
    anon = _renamed(sk, [f"j{k}" for k in range(sk.n_joints)])
    np.testing.assert_array_equal(mirror_pairs(anon), by_name)
    assert lateral_axis(anon) == 0


def test_lateral_axis_z_and_refusals():
    m = example_motion()
    sk = m.skeleton
    # the same skeleton turned a quarter about Y: left-right along z
    turned = Skeleton(names=sk.names, parents=sk.parents, offsets=sk.offsets[:, [2, 1, 0]],
                      channels=sk.channels)
    assert lateral_axis(turned) == 2
    mt = m.with_arrays(skeleton=turned)
    back = mirror(mirror(mt))
    assert np.abs(back.rotations - mt.rotations).max() <= 1e-12
    with pytest.raises(InputError, match="axis must be 0"):
        mirror(m, axis=1)
    # one-armed: the right arm renamed and moved to the left side
    names = [n.replace("right_", "other_") if "right_" in n and any(
        k in n for k in ("shoulder", "elbow", "wrist")) else n for n in sk.names]
    offs = sk.offsets.copy()
    for j, n in enumerate(names):
        if n.startswith("other_"):
            offs[j, 0] = abs(offs[j, 0]) + 0.3 * (n == "other_shoulder")
    lopsided = Skeleton(names=tuple(names), parents=sk.parents, offsets=offs,
                        channels=sk.channels)
    with pytest.raises(InputError, match="cannot mirror"):
        mirror(m.with_arrays(skeleton=lopsided))
    plain = Skeleton(names=("root", "spine", "head"), parents=np.array([-1, 0, 1]),
                     offsets=np.array([[0, 0, 0], [0, 0.3, 0], [0, 0.3, 0.0]]),
                     channels=(("Xrotation",),) * 3)
    with pytest.raises(InputError, match="no left and right"):
        lateral_axis(plain)


def test_cmu_clip_mirrors_by_name():
    from dancegraph.motion.library import load_library

    lib = load_library(require_path(CMU))
    sk = lib.skeleton
    pairs = mirror_pairs(sk)
    assert sk.names[pairs[sk.index("lfemur")]] == "rfemur"
    assert sk.names[pairs[sk.index("thorax")]] == "thorax"
    assert lateral_axis(sk, pairs) == 0
    m = lib.clips[3]
    mm = mirror(m)
    assert np.abs(mirror(mm).rotations - m.rotations).max() <= 1e-12
    p, q = forward_kinematics(m), forward_kinematics(mm)
    err = np.linalg.norm(q[:, pairs] * [-1, 1, 1] - p, axis=-1)
    # CMU's two sides differ by a few centimetres of bone length and direction
    assert np.median(err) < 0.03 and err.max() < 0.08
