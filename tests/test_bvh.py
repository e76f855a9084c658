"""BVH reading and writing: channel orders, layouts, up axis, units, round trips, bad input."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import MOCAP, require_module, require_path
from scipy.spatial.transform import Rotation

from dancegraph.errors import InputError, OutputExistsError
from dancegraph.motion import quat
from dancegraph.motion.bvh import auto_unit, read_bvh, save_bvh
from dancegraph.motion.io import load_motion
from dancegraph.motion.kinematics import forward_kinematics

DAZ = MOCAP / "bvh" / "cmu_60_10_daz.bvh"

# A small Y-up skeleton in centimetres, mixed rotation orders, a joint with six
# channels, a joint with one rotation channel and End Sites.
HEADER = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 20 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    JOINT Head
    {
      OFFSET 0 60 5
      CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 20 0
      }
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10 -5 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0 -45 0
      CHANNELS 1 Xrotation
      JOINT LeftFoot
      {
        OFFSET 0 -43 0
        CHANNELS 3 Zrotation Yrotation Xrotation
        End Site
        {
          OFFSET 0 -5 12
        }
      }
    }
  }
}
"""
# Joint order and their (offset, channels) as the file states them.
JOINTS = [
    ("Hips", -1, (0, 0, 0), "XYZ", "ZXY"),
    ("Spine", 0, (0, 20, 0), "", "YXZ"),
    ("Head", 1, (0, 60, 5), "XYZ", "XYZ"),
    ("Head_end", 2, (0, 20, 0), "", ""),
    ("LeftUpLeg", 0, (10, -5, 0), "", "XZY"),
    ("LeftLeg", 4, (0, -45, 0), "", "X"),
    ("LeftFoot", 5, (0, -43, 0), "", "ZYX"),
    ("LeftFoot_end", 6, (0, -5, 12), "", ""),
]
N_CHANNELS = 6 + 3 + 6 + 3 + 1 + 3


def sample_data(n: int = 40, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    data = rng.uniform(-80, 80, size=(n, N_CHANNELS))
    data[:, :3] = rng.uniform(-50, 50, size=(n, 3)) + [0, 100, 0]
    data[:, 9:12] = [0, 60, 5]  # the Head's translation channels: its offset
    return data


def bvh_text(data: np.ndarray, frame_time: str = "0.0083333", eol: str = "\n") -> str:
    rows = "\n".join(" ".join(f"{v:.6f}" for v in r) for r in data)
    text = f"{HEADER}MOTION\nFrames: {len(data)}\nFrame Time: {frame_time}\n{rows}\n"
    return text.replace("\n", eol)


def reference_fk(data: np.ndarray, unit: float = 0.01) -> np.ndarray:
    """FK straight from the file with scipy matrices: R = R_c1 · R_c2 · R_c3."""
    n = len(data)
    pos = np.zeros((n, len(JOINTS), 3))
    glob = np.zeros((n, len(JOINTS), 3, 3))
    col = 0
    for j, (_, parent, off, tr, rot) in enumerate(JOINTS):
        t = np.broadcast_to(np.array(off, float), (n, 3)).copy()
        for a in tr:
            t[:, "XYZ".index(a)] = data[:, col]
            col += 1
        local = Rotation.from_euler(rot, data[:, col:col + len(rot)], degrees=True).as_matrix() \
            if rot else np.broadcast_to(np.eye(3), (n, 3, 3))
        col += len(rot)
        if parent < 0:
            pos[:, j], glob[:, j] = t, local
        else:
            pos[:, j] = pos[:, parent] + np.einsum("fij,fj->fi", glob[:, parent], t)
            glob[:, j] = glob[:, parent] @ local
    assert col == N_CHANNELS
    return pos * unit


@pytest.fixture()
def sample(tmp_path) -> tuple[Path, np.ndarray]:
    data = np.round(sample_data(), 6)  # as the file stores it
    path = tmp_path / "sample.bvh"
    path.write_text(bvh_text(data))
    return path, data


def test_channel_orders_and_layouts_match_reference(sample):
    path, data = sample
    m = read_bvh(path)
    assert m.skeleton.names == tuple(j[0] for j in JOINTS)
    assert m.fps == 120.0 and m.n_frames == len(data)
    assert m.skeleton.unit == 0.01 and m.skeleton.up == "y"
    np.testing.assert_allclose(forward_kinematics(m), reference_fk(data), atol=1e-12)


@pytest.mark.parametrize("variant", ["tabs", "crlf", "blank_tail", "brace_same_line",
                                     "dot_number", "bom", "root_rotation_first",
                                     "blank_between_frames"])
def test_format_variants_read_the_same(tmp_path, sample, variant):
    path, data = sample
    text = path.read_text()
    if variant == "tabs":
        text = text.replace("  ", "\t").replace(" ", "\t")
    elif variant == "crlf":
        text = text.replace("\n", "\r\n")
    elif variant == "blank_tail":
        text += "\n\n   \n"
    elif variant == "blank_between_frames":   # was "Frames: 40 but more frame lines follow"
        head, _, rows = text.partition("Frame Time: 0.0083333\n")
        text = head + "Frame Time: 0.0083333\n\n" + "\n \n".join(rows.split("\n"))
    elif variant == "brace_same_line":
        text = text.replace("ROOT Hips\n{", "ROOT Hips {").replace("}\n}\nMOTION", "}}\nMOTION")
    elif variant == "dot_number":
        text = text.replace("Frame Time: 0.0083333", "Frame Time:\t.0083333")
    elif variant == "root_rotation_first":
        text = text.replace("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
                            "Yrotation", "CHANNELS 6 Zrotation Xrotation Yrotation Xposition "
                            "Yposition Zposition")
        head, _, rows = text.partition("Frame Time: 0.0083333\n")
        swapped = [" ".join(r.split()[3:6] + r.split()[:3] + r.split()[6:])
                   for r in rows.strip().split("\n")]
        text = head + "Frame Time: 0.0083333\n" + "\n".join(swapped) + "\n"
    other = tmp_path / "variant.bvh"
    other.write_bytes((b"\xef\xbb\xbf" if variant == "bom" else b"") + text.encode())
    a, b = read_bvh(path), read_bvh(other)
    assert b.fps == 120.0
    np.testing.assert_allclose(forward_kinematics(b), forward_kinematics(a), atol=1e-12)


def test_round_trip_keeps_layout_unit_and_kinematics(sample, tmp_path):
    path, _ = sample
    a = read_bvh(path)
    out = save_bvh(a, tmp_path / "out.bvh")
    text = out.read_text()
    assert "CHANNELS 3 Yrotation Xrotation Zrotation" in text
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" in text
    assert "OFFSET 0 -45 0" in text  # still centimetres
    b = read_bvh(out)
    assert b.skeleton.unit == 0.01 and b.skeleton.names == a.skeleton.names
    h = a.skeleton.height()
    assert np.abs(forward_kinematics(a) - forward_kinematics(b)).max() < 1e-6 * h
    assert quat.qangle(a.rotations, b.rotations).max() < 1e-6


def test_root_without_position_channels_and_partial_rotations(tmp_path):
    text = HEADER.replace("CHANNELS 6 Xposition Yposition Zposition Zrotation", "CHANNELS 3 "
                          "Zrotation", 1).replace("OFFSET 0 0 0", "OFFSET 1 90 2", 1)
    data = sample_data(5)[:, 3:]
    rows = "\n".join(" ".join(f"{v:.4f}" for v in r) for r in data)
    path = tmp_path / "noroot.bvh"
    path.write_text(f"{text}MOTION\nFrames: 5\nFrame Time: 0.04\n{rows}\n")
    m = read_bvh(path)
    assert m.fps == 25.0
    np.testing.assert_allclose(m.root_positions, np.tile([0.01, 0.9, 0.02], (5, 1)))
    b = read_bvh(save_bvh(m, tmp_path / "again.bvh"))
    np.testing.assert_allclose(forward_kinematics(b), forward_kinematics(m), atol=1e-8)


def test_varying_joint_translation_is_kept_as_a_track(tmp_path):
    data = sample_data(10)
    data[:, 10] = np.linspace(50, 70, 10)  # Head Yposition moves
    path = tmp_path / "moving.bvh"
    path.write_text(bvh_text(data))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = read_bvh(path)
    assert m.translation_joints == (2,)
    np.testing.assert_allclose(m.translations[:, 0, 1], np.linspace(0.5, 0.7, 10))
    b = read_bvh(save_bvh(m, tmp_path / "again.bvh"))
    np.testing.assert_allclose(forward_kinematics(b), forward_kinematics(m), atol=1e-8)


def zup_copy(m):
    """The same motion declared as coming from a Z-up file."""
    from dataclasses import replace

    return m.with_arrays(skeleton=replace(m.skeleton, up="z"))


def test_z_up_file_is_detected_and_converted(sample, tmp_path):
    path, data = sample
    a = read_bvh(path)
    zpath = save_bvh(zup_copy(a), tmp_path / "zup.bvh")
    text = zpath.read_text()
    # Y-up (x, y, z) is (x, -z, y) in Z-up: the Spine's (0, 20, 0), the Head's (0, 60, 5).
    assert "OFFSET 0 0 20" in text and "OFFSET 0 -5 60" in text
    b = read_bvh(zpath)
    assert b.skeleton.up == "z"
    np.testing.assert_allclose(forward_kinematics(b), forward_kinematics(a), atol=1e-7)
    # Written back, it stays Z-up.
    c = read_bvh(save_bvh(b, tmp_path / "zup2.bvh"))
    assert c.skeleton.up == "z"
    np.testing.assert_allclose(forward_kinematics(c), forward_kinematics(a), atol=1e-7)
    # And the file itself is really Z-up: pybvh's FK of it, turned Y-up, matches
    # (pybvh reads no translation channels on joints, so drop the Head's).
    from dataclasses import replace

    pybvh = require_module("pybvh")
    chans = list(b.skeleton.channels)
    chans[2] = ("Xrotation", "Yrotation", "Zrotation")
    plain = save_bvh(b.with_arrays(skeleton=replace(b.skeleton, channels=tuple(chans))),
                     tmp_path / "zup_plain.bvh")
    ref = pybvh.read_bvh_file(str(plain), world_up="+z").node_positions() * 0.01
    np.testing.assert_allclose(np.stack([ref[..., 0], ref[..., 2], -ref[..., 1]], -1),
                               forward_kinematics(b), atol=1e-7)


def test_up_can_be_forced(sample):
    path, _ = sample
    assert read_bvh(path, up="z").skeleton.up == "z"
    with pytest.raises(InputError, match="up must be"):
        read_bvh(path, up="x")


@pytest.mark.parametrize("unit", [1.0, 0.01, 0.001, 0.0254, 0.0254 / 0.45])
def test_auto_unit_recovers_the_file_unit(sample, tmp_path, unit):
    path, _ = sample
    from dataclasses import replace

    a = read_bvh(path)
    m = a.with_arrays(skeleton=replace(a.skeleton, unit=unit))
    b = read_bvh(save_bvh(m, tmp_path / "u.bvh"))
    assert b.skeleton.unit == unit
    assert b.skeleton.height() == pytest.approx(a.skeleton.height(), rel=1e-6)
    forced = read_bvh(tmp_path / "u.bvh", unit=2 * unit)
    assert forced.skeleton.height() == pytest.approx(2 * a.skeleton.height(), rel=1e-6)


def test_auto_unit_rule():
    assert auto_unit(1.75) == 1.0
    assert auto_unit(172.0) == 0.01
    assert auto_unit(1700.0) == 0.001
    assert auto_unit(68.0) == 0.0254
    assert auto_unit(30.0) == pytest.approx(0.0254 / 0.45)
    assert auto_unit(0.0) == 1.0


@pytest.mark.parametrize("frame_time,fps", [("0.0333333", 30.0), (".0166667", 60.0),
                                            ("0.0333667", 1 / 0.0333667), ("0.01", 100.0)])
def test_frame_time(tmp_path, frame_time, fps):
    path = tmp_path / "ft.bvh"
    path.write_text(bvh_text(sample_data(3), frame_time=frame_time))
    assert read_bvh(path).fps == pytest.approx(fps, rel=1e-12)
    assert read_bvh(path, fps=24).fps == 24.0


def test_daz_file_loads_with_fps_override_and_matches_pybvh():
    path = require_path(DAZ)
    pybvh = require_module("pybvh")
    assert read_bvh(path).fps == 120.0  # what the header claims
    m = load_motion(path, fps=60)
    assert m.n_frames == 1198 and m.fps == 60.0
    assert m.skeleton.n_joints == 57 and int((~m.skeleton.end_sites).sum()) == 43
    assert 1.4 < m.skeleton.height() < 2.0 and m.skeleton.unit == 0.01
    ref = pybvh.read_bvh_file(str(path), world_up="+y")
    names = [n.name for n in ref.nodes]
    ours = [n if not n.endswith("_end") else "EndSite" + n[:-4] for n in m.skeleton.names]
    assert names == ours
    err = np.abs(forward_kinematics(m) - ref.node_positions() * m.skeleton.unit).max()
    assert err < 1e-4 * m.skeleton.height()


def test_daz_round_trip(tmp_path):
    a = load_motion(require_path(DAZ), fps=60)
    out = save_bvh(a, tmp_path / "daz.bvh")
    b = load_motion(out)
    assert b.fps == 60.0 and b.n_frames == a.n_frames
    assert b.skeleton.channels == a.skeleton.channels
    h = a.skeleton.height()
    assert np.abs(forward_kinematics(a) - forward_kinematics(b)).max() < 1e-6 * h
    joints = ~a.skeleton.end_sites
    assert quat.qangle(a.rotations[:, joints], b.rotations[:, joints]).max() < 1e-6


def test_save_refuses_to_overwrite_without_force(sample, tmp_path):
    path, _ = sample
    m = read_bvh(path)
    with pytest.raises(OutputExistsError):
        save_bvh(m, path, force=False)
    save_bvh(m, path, force=True)
    assert [p.name for p in tmp_path.iterdir()] == ["sample.bvh"]  # no temp file left


def lines_of(text: str) -> list[str]:
    return text.split("\n")


def mutate(text: str, kind: str) -> tuple[str, str]:
    """A broken copy of the sample and the pattern its error must match."""
    lines = lines_of(text)
    first = lines.index("MOTION") + 3  # first frame line (0-based)
    if kind == "truncated":
        return "\n".join(lines[:first + 5]) + "\n", "truncated MOTION"
    if kind == "channels":
        lines[first + 2] = " ".join(lines[first + 2].split()[:-1])
        return "\n".join(lines), "has 21 values, expected 22"
    if kind == "token":
        tok = lines[first + 3].split()
        tok[1] = "abc"
        lines[first + 3] = " ".join(tok)
        return "\n".join(lines), "not a number: 'abc'"
    if kind in ("nan", "inf"):
        tok = lines[first + 4].split()
        tok[5] = kind
        lines[first + 4] = " ".join(tok)
        return "\n".join(lines), "NaN or infinite"
    if kind == "end_site_brace":
        i = lines.index("        OFFSET 0 20 0")
        del lines[i + 1]
        return "\n".join(lines), "expected|'}'"
    if kind == "channel_name":
        return text.replace("Xrotation Zrotation Yrotation", "Xrotation Zrot Yrotation"), \
            "unknown channel 'Zrot'"
    if kind == "no_motion":
        return text[:text.index("MOTION")], "no MOTION"
    if kind == "frames":
        return text.replace("Frames: 40", "Frames: forty"), "whole number"
    if kind == "frame_time":
        return text.replace("Frame Time: 0.0083333", "Frame Time: 0"), "Frame Time"
    if kind == "offset":
        return text.replace("OFFSET 0 -45 0", "OFFSET 0 -45"), "not a number: 'CHANNELS'"
    if kind == "not_bvh":
        return "hello world\n", "not a BVH file"
    if kind == "extra_brace":
        return text.replace("}\nMOTION", "}\n}\nMOTION"), "after the root joint"
    raise AssertionError(kind)


KINDS = ["truncated", "channels", "token", "nan", "inf", "end_site_brace", "channel_name",
         "no_motion", "frames", "frame_time", "offset", "not_bvh", "extra_brace"]


@pytest.mark.parametrize("kind", KINDS)
def test_bad_input_gives_located_errors(sample, tmp_path, kind):
    path, _ = sample
    text, pattern = mutate(path.read_text(), kind)
    bad = tmp_path / "bad.bvh"
    bad.write_text(text)
    with pytest.raises(InputError) as info:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            read_bvh(bad)
    err = info.value
    assert str(err).startswith(f"{bad}:{err.line}: "), str(err)
    assert err.line >= 1
    assert re.search(pattern, str(err)), str(err)


def test_bad_data_line_numbers(sample, tmp_path):
    path, _ = sample
    text, _ = mutate(path.read_text(), "token")
    bad = tmp_path / "bad.bvh"
    bad.write_text(text)
    with pytest.raises(InputError) as info:
        read_bvh(bad)
    assert lines_of(text)[info.value.line - 1].split()[1] == "abc"
    spaced = text.replace("\n", "\n\n")          # blank lines move the bad line
    bad.write_text(spaced)
    with pytest.raises(InputError) as info:
        read_bvh(bad)
    assert lines_of(spaced)[info.value.line - 1].split()[1] == "abc"


@pytest.mark.parametrize("content", [b"", b"\n\n  \n", b"\x00\x17\x8f\xff" * 100,
                                     b"HIERARCHY\nROOT \xc3\x28\n"])
def test_empty_and_binary_files(tmp_path, content):
    bad = tmp_path / "bad.bvh"
    bad.write_bytes(content)
    with pytest.raises(InputError, match=rf"^{re.escape(str(bad))}:\d+: "):
        read_bvh(bad)


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_motion(tmp_path / "nope.bvh")
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(InputError, match="unknown motion format"):
        load_motion(tmp_path / "x.txt")


def test_z_up_detected_from_extent_without_known_names(sample, tmp_path):
    path, _ = sample
    a = read_bvh(path)
    text = save_bvh(zup_copy(a), tmp_path / "zup.bvh").read_text()
    for i, name in enumerate(("LeftUpLeg", "LeftLeg", "LeftFoot", "Spine", "Head", "Hips")):
        text = text.replace(f" {name}\n", f" j{i}\n")
    anon = tmp_path / "anon.bvh"
    anon.write_text(text)
    b = read_bvh(anon)
    assert b.skeleton.up == "z" and "j5" in b.skeleton.names
    np.testing.assert_allclose(forward_kinematics(b), forward_kinematics(a), atol=1e-7)


@pytest.mark.parametrize("frame_time", ["1e-300", "1e300", "0.000001", "1000"])
def test_implausible_frame_time_is_located_error(tmp_path, frame_time):
    path = tmp_path / "ft.bvh"
    text = bvh_text(sample_data(3), frame_time=frame_time)
    path.write_text(text)
    line = text.split("\n").index(f"Frame Time: {frame_time}") + 1
    with pytest.raises(InputError, match=rf"^{re.escape(str(path))}:{line}: implausible Frame"):
        read_bvh(path)
    assert read_bvh(path, fps=30).fps == 30.0     # fps= still overrides it


@pytest.mark.parametrize("old, new, pattern", [
    ("Frames: 40", "Frames: 40.0", "Frames: not a whole number: '40.0'"),
    ("Frames: 40", "Frames: -40", "Frames: negative"),
    ("Frame Time: 0.0083333", "Frame Time: 0,0083333", "bad Frame Time '0,0083333'"),
    ("Frame Time: 0.0083333", "Frametime 0.0083333", "expected 'Frame Time:'"),
])
def test_motion_header_errors_name_their_line(sample, tmp_path, old, new, pattern):
    # The Frames:/Frame Time: errors used to count lines from MOTION (line 2 for a bad
    # Frames:), and a Frame Time that is not a number was reported as 'nan'.
    path, _ = sample
    text = path.read_text()
    bad = tmp_path / "bad.bvh"
    bad.write_text(text.replace(old, new))
    with pytest.raises(InputError, match=re.escape(pattern)) as info:
        read_bvh(bad)
    assert lines_of(text)[info.value.line - 1] == old
