"""Mutated real motion files: only :class:`InputError` may escape the readers.

Real files are cut to a few hundred frames so that each case is fast; hypothesis
then deletes, duplicates and swaps lines and garbles, deletes and inserts bytes.
Three tests of 400 examples each, and 200 each on the BVH conventions of the wild (the
six-channel Bandai Namco layout with its static root; a constructed Z-up inch file with
DAZ names and a varying joint translation), read strictly and with NaN frames allowed
and cleaned (glitch repair and cuts): 2,000 cases per run.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from conftest import CMU, MOCAP, require_path
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dancegraph.errors import InputError
from dancegraph.motion.asfamc import load_amc, read_asf
from dancegraph.motion.bvh import read_bvh
from dancegraph.motion.glitch import clean

EXAMPLES = 400
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])


def cut_bvh(text: str, frames: int) -> bytes:
    head, _, body = text.partition("MOTION")
    lines = body.strip("\n").split("\n")
    rows = lines[2:2 + frames]
    return f"{head}MOTION\nFrames: {len(rows)}\n{lines[1]}\n" \
        .encode() + ("\n".join(rows) + "\n").encode()


def _constructed() -> bytes:
    """A Z-up, inch, DAZ-named BVH with six channels everywhere and a stretching neck."""
    import numpy as np
    from humanoid import known_motion, write_bvh

    text = write_bvh(known_motion(n=40, seed=9), style="daz", unit=0.0254, up="z", six=True)
    head, _, rows = text.partition("MOTION\n")
    lines = rows.split("\n")
    data = np.array([r.split() for r in lines[2:] if r.strip()], dtype=float)
    data[:, 6 * 3 + 2] += np.linspace(0, 2, len(data))     # the neck's Zposition moves
    body = "\n".join(" ".join(f"{v:.6f}" for v in r) for r in data)
    return f"{head}MOTION\n{lines[0]}\n{lines[1]}\n{body}\n".encode()


def cut_amc(text: str, frames: int) -> bytes:
    marker = f"\n{frames + 1}\n"
    return text[:text.index(marker) + 1].encode()


@pytest.fixture(scope="module")
def originals() -> dict[str, bytes]:
    daz = require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh").read_text()
    bandai = require_path(MOCAP / "bvh" / "bandai_namco" / "dataset-1_walk_normal_001.bvh")
    return {
        "bvh": cut_bvh(daz, 150),
        "bandai": cut_bvh(bandai.read_text(), 60),
        "zup_track": _constructed(),
        "amc": cut_amc(require_path(CMU / "05_02.amc").read_text(), 120),
        "amc_short": cut_amc(require_path(CMU / "05_02.amc").read_text(), 10),
        "asf": require_path(CMU / "05.asf").read_bytes(),
    }


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


position = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
junk = st.binary(min_size=1, max_size=12) | st.sampled_from(
    [b"nan", b"inf", b"-", b"{", b"}", b"\n", b"\r\n", b"\t", b" ", b"1e999", b"End Site",
     b"JOINT x", b"CHANNELS 7", b"\x00", b"\xff", b"root", b"MOTION", b"Frames: 3", b":root",
     b"begin", b"end", b"dof rx", b"0", b"e", b"."])
op = st.one_of(
    st.tuples(st.just("del_line"), position),
    st.tuples(st.just("dup_line"), position),
    st.tuples(st.just("swap_lines"), position, position),
    st.tuples(st.just("garble"), position, junk),
    st.tuples(st.just("del_bytes"), position, st.integers(1, 40)),
    st.tuples(st.just("insert"), position, junk),
    st.tuples(st.just("truncate"), position),
)
mutations = st.tuples(st.booleans(), st.lists(op, min_size=1, max_size=4))


def mutate(data: bytes, spec: tuple[bool, list[tuple]]) -> bytes:
    """Apply the operations; ``head`` biases positions towards the file's start."""
    head, ops = spec

    def at(f: float, n: int) -> int:
        f = f ** 4 if head else f
        return min(int(f * n), max(n - 1, 0))

    for o in ops:
        kind = o[0]
        if kind in ("del_line", "dup_line", "swap_lines"):
            lines = data.split(b"\n")
            i = at(o[1], len(lines))
            if kind == "del_line":
                del lines[i]
            elif kind == "dup_line":
                lines.insert(i, lines[i])
            else:
                j = at(o[2], len(lines))
                lines[i], lines[j] = lines[j], lines[i]
            data = b"\n".join(lines)
        elif kind == "garble":
            i = at(o[1], len(data))
            data = data[:i] + o[2] + data[i + len(o[2]):]
        elif kind == "del_bytes":
            i = at(o[1], len(data))
            data = data[:i] + data[i + o[2]:]
        elif kind == "insert":
            i = at(o[1], len(data))
            data = data[:i] + o[2] + data[i:]
        else:
            data = data[:at(o[1], len(data))]
    return data


def only_input_errors(fn, *args, **kw) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            fn(*args, **kw)
        except InputError as exc:
            assert exc.path is not None
            assert str(exc).startswith(exc.path)


@SETTINGS
@given(spec=mutations)
def test_mutated_bvh(originals, workdir, spec):
    path = workdir / "m.bvh"
    path.write_bytes(mutate(originals["bvh"], spec))
    only_input_errors(read_bvh, path)


CONVENTION_SETTINGS = settings(SETTINGS, max_examples=EXAMPLES // 2)


def _read_and_clean(path: Path) -> None:
    m = read_bvh(path, allow_nan=True)
    clean(m)


@CONVENTION_SETTINGS
@given(spec=mutations, which=st.sampled_from(["bandai", "zup_track"]),
       nan=st.booleans())
def test_mutated_bvh_conventions(originals, workdir, spec, which, nan):
    path = workdir / "c.bvh"
    path.write_bytes(mutate(originals[which], spec))
    only_input_errors(_read_and_clean if nan else read_bvh, path)


@SETTINGS
@given(spec=mutations)
def test_mutated_amc(originals, workdir, spec):
    (workdir / "05.asf").write_bytes(originals["asf"])
    path = workdir / "05_02.amc"
    path.write_bytes(mutate(originals["amc"], spec))
    only_input_errors(load_amc, path, workdir / "05.asf")


@SETTINGS
@given(spec=mutations)
def test_mutated_asf(originals, workdir, spec):
    asf = workdir / "x.asf"
    asf.write_bytes(mutate(originals["asf"], spec))
    amc = workdir / "x_02.amc"
    amc.write_bytes(originals["amc_short"])

    def both():
        load_amc(amc, read_asf(asf))

    only_input_errors(both)


def test_originals_load(originals, workdir):
    """The unmutated cuts are valid, so the mutations start from good files."""
    (workdir / "o.bvh").write_bytes(originals["bvh"])
    assert read_bvh(workdir / "o.bvh").n_frames == 150
    (workdir / "b.bvh").write_bytes(originals["bandai"])
    b = read_bvh(workdir / "b.bvh")
    assert b.n_frames == 60 and b.skeleton.names[0] == "Hips" and b.skeleton.unit == 0.01
    (workdir / "z.bvh").write_bytes(originals["zup_track"])
    z = read_bvh(workdir / "z.bvh")
    assert z.skeleton.up == "z" and z.skeleton.unit == 0.0254
    assert [z.skeleton.names[j] for j in z.translation_joints] == ["neck"]
    (workdir / "05.asf").write_bytes(originals["asf"])
    (workdir / "05_09.amc").write_bytes(originals["amc"])
    assert load_amc(workdir / "05_09.amc", workdir / "05.asf").n_frames == 120
