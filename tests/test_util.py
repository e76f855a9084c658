from __future__ import annotations

import pytest

from dancegraph._util import atomic_path, atomic_write_text, check_writable
from dancegraph.errors import InputError, OutputExistsError


def test_input_error_prefixes_path_and_line():
    e = InputError("bad token 'x'", path="a.bvh", line=12)
    assert str(e) == "a.bvh:12: bad token 'x'"
    assert e.reason == "bad token 'x'" and e.line == 12
    assert str(InputError("plain")) == "plain"


def test_refuses_overwrite_without_force(tmp_path):
    p = tmp_path / "out.txt"
    atomic_write_text(p, "one", force=False)
    with pytest.raises(OutputExistsError):
        atomic_write_text(p, "two", force=False)
    assert p.read_text() == "one"
    atomic_write_text(p, "three", force=True)
    assert p.read_text() == "three"
    assert check_writable(tmp_path / "new") == tmp_path / "new"


def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path):
    p = tmp_path / "keep.txt"
    p.write_text("precious")
    with pytest.raises(RuntimeError), atomic_path(p, force=True) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert p.read_text() == "precious"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["keep.txt"]


def test_atomic_output_has_ordinary_permissions(tmp_path):
    import os

    p = tmp_path / "perm.txt"
    atomic_write_text(p, "x")
    mask = os.umask(0)
    os.umask(mask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask


def test_cache_dir_that_cannot_be_created_is_a_one_line_input_error(tmp_path, monkeypatch,
                                                                    capsys):
    from dancegraph._util import cache_dir
    from dancegraph.cli import main

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(blocker))
    with pytest.raises(InputError, match="cannot create the cache folder.*DANCEGRAPH_CACHE"):
        cache_dir("graphs")
    assert main(["cache", "info"]) == 2
    err = capsys.readouterr().err
    assert str(blocker) in err and err.count("\n") == 1
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(tmp_path / "fresh"))
    assert cache_dir("graphs") == tmp_path / "fresh" / "graphs"
    assert (tmp_path / "fresh" / "graphs").is_dir()


def test_unwritable_destinations_are_input_errors_and_leave_nothing(tmp_path):
    folder = tmp_path / "out.bvh"
    folder.mkdir()
    for force in (False, True):
        with pytest.raises(InputError, match="is a folder"):
            check_writable(folder, force=force)
        with pytest.raises(InputError, match="is a folder"):
            atomic_write_text(folder, "x", force=force)
    assert list(folder.iterdir()) == []
    blocker = tmp_path / "a-file"
    blocker.write_text("keep")
    with pytest.raises(InputError, match=r"a-file/x\.txt: cannot write here"):
        atomic_write_text(blocker / "x.txt", "x")
    assert blocker.read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "out.bvh"]
