"""``dancegraph doctor``: each tool present or missing, found by the real probes.

The tools are stand-ins (small scripts on a PATH of the test's own), so every case runs
on any machine: present, missing (not on the PATH, and no imageio-ffmpeg), and broken
(on the PATH but failing ``--version``).
"""

from __future__ import annotations

import json
import stat
import sys

import pytest

from dancegraph import data
from dancegraph.cli import main
from dancegraph.web import assets

VERSIONS = {"ffmpeg": "ffmpeg version 9.9-test", "blender": "Blender 9.9.9",
            "chromium": "Chromium 999.0 test build"}
INSTALL = {"ffmpeg": "apt-get install ffmpeg", "blender": "apt-get install blender",
           "chromium": "apt-get install chromium"}


def _tool(bin_dir, name, line, status=0):
    script = bin_dir / name
    script.write_text(f"#!{sys.executable}\nimport sys\nprint({line!r})\nsys.exit({status})\n")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)


@pytest.fixture
def fake_path(tmp_path, monkeypatch):
    """A PATH holding only stand-ins of ffmpeg, blender and chromium; no imageio-ffmpeg."""
    b = tmp_path / "bin"
    b.mkdir()
    for name, line in VERSIONS.items():
        _tool(b, name, line)
    monkeypatch.setenv("PATH", str(b))
    monkeypatch.delenv("DANCEGRAPH_FFMPEG", raising=False)
    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)   # import fails
    return b


def _doctor(capsys, *extra):
    code = main(["doctor", *extra])
    return code, capsys.readouterr().out


def _line(out, name):
    return next(ln for ln in out.splitlines() if ln.split()[1:2] == name.split()[:1])


def test_all_present(fake_path, capsys):
    code, out = _doctor(capsys)
    assert code == 0 and "ready: the main job can run" in out
    for name, line in VERSIONS.items():
        assert _line(out, name).startswith("ok") and line in out
    assert "MISSING" not in out
    assert "embedded CMU subset" in _line(out, "library")
    assert f"three {assets.three_version()} in" in _line(out, "web assets")


@pytest.mark.parametrize("tool", sorted(VERSIONS))
def test_a_missing_tool_is_named_with_its_install_line(fake_path, capsys, tool):
    (fake_path / tool).unlink()
    code, out = _doctor(capsys)
    assert code == 0                       # the main job does not need it
    lines = out.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("MISSING") and tool in ln)
    assert INSTALL[tool] in lines[k + 1] and "needed for" in lines[k + 1]
    others = [t for t in VERSIONS if t != tool]
    for t in others:
        assert _line(out, t).startswith("ok")


def test_no_tools_at_all(tmp_path, fake_path, capsys):
    for name in VERSIONS:
        (fake_path / name).unlink()
    code, out = _doctor(capsys, "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["ready"] is True
    by = {c["name"]: c for c in doc["checks"]}
    assert [n for n, c in by.items() if not c["ok"]] == ["ffmpeg", "blender", "chromium"]
    assert "imageio-ffmpeg" in by["ffmpeg"]["detail"]
    assert "dancegraph[video]" in by["ffmpeg"]["install"]
    assert by["library"]["required"] and by["cache"]["required"]


def test_a_tool_that_fails_its_version_probe_is_reported(fake_path, capsys):
    _tool(fake_path, "blender", "segfault", status=3)
    code, out = _doctor(capsys)
    assert code == 0
    assert _line(out, "blender").startswith("MISSING") and "--version failed" in out


def test_ffmpeg_from_dancegraph_ffmpeg(fake_path, tmp_path, capsys, monkeypatch):
    (fake_path / "ffmpeg").unlink()
    other = tmp_path / "elsewhere"
    other.mkdir()
    _tool(other, "ffmpeg", "ffmpeg version 1.0-custom")
    monkeypatch.setenv("DANCEGRAPH_FFMPEG", str(other / "ffmpeg"))
    code, out = _doctor(capsys)
    assert _line(out, "ffmpeg").startswith("ok") and "1.0-custom" in out


def test_no_library_means_not_ready(fake_path, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_LIBRARY", str(tmp_path / "nowhere"))
    code, out = _doctor(capsys)
    assert code == 1 and _line(out, "library").startswith("MISSING")
    assert "dancegraph fetch" in out and "not ready" in out
    # nothing configured and (as if) no embedded library either
    monkeypatch.delenv("DANCEGRAPH_LIBRARY")
    monkeypatch.setattr(data, "embedded_library_path", lambda: tmp_path / "no-embedded")
    code, out = _doctor(capsys)
    assert code == 1 and "no motion library found" in out


def test_a_folder_library_and_a_fetched_one(fake_path, tmp_path, capsys, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("DANCEGRAPH_LIBRARY", str(empty))
    code, out = _doctor(capsys)
    assert code == 1 and "no .amc or .bvh clips" in out
    (empty / "a.bvh").write_text("HIERARCHY\n")
    code, out = _doctor(capsys)
    assert code == 0 and f"the library folder {empty}: 1 clip files" in out


def test_missing_web_assets_and_an_unwritable_cache(fake_path, tmp_path, capsys,
                                                    monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_WEB_VENDOR", str(tmp_path / "no-vendor"))
    code, out = _doctor(capsys)
    assert code == 0 and _line(out, "web assets").startswith("MISSING")
    assert "force-reinstall" in out
    afile = tmp_path / "a-file"
    afile.write_text("x")
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(afile / "cache"))
    code, out = _doctor(capsys)
    assert code == 1 and _line(out, "cache").startswith("MISSING")
    assert "DANCEGRAPH_CACHE" in out
