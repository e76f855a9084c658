"""The command-line frame: --version, --help on every subcommand, error exit codes."""

from __future__ import annotations

import errno
import subprocess
import sys
from pathlib import Path

import pytest

from dancegraph import __version__
from dancegraph.audio.beats import write_beats_file
from dancegraph.audio.io import save_audio
from dancegraph.cli import build_parser, main
from dancegraph.examples import example_beats, example_graph, example_song


def _subcommands(parser) -> list[list[str]]:
    """Every (nested) subcommand path of the parser."""
    out: list[list[str]] = []
    for action in parser._actions:
        choices = getattr(action, "choices", None)
        if isinstance(choices, dict):
            for name, sub in choices.items():
                out.append([name])
                out.extend([name, *rest] for rest in _subcommands(sub))
    return out


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert __version__ in capsys.readouterr().out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 1
    assert "usage" in capsys.readouterr().err


def test_every_subcommand_has_help(capsys):
    paths = _subcommands(build_parser())
    assert paths, "no subcommands registered"
    for path in paths:
        with pytest.raises(SystemExit) as exc:
            main([*path, "--help"])
        assert exc.value.code == 0, path
        assert "usage" in capsys.readouterr().out


def test_error_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT\n")
    proc = subprocess.run([sys.executable, "-m", "dancegraph", "info", str(bad)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert str(bad) in proc.stderr


def test_a_folder_the_system_refuses_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    """An output folder the pre-flight checks pass but the system refuses to make (root
    may "write" in /proc; a read-only mount) was a FileNotFoundError traceback."""
    song = save_audio(tmp_path / "song.wav", *example_song())
    beats = write_beats_file(tmp_path / "song.beats", example_beats().times)
    graph = example_graph().save(tmp_path / "ex.graph")
    out = tmp_path / "out"
    real = Path.mkdir

    def refuse(self, *args, **kwargs):
        if self == out:
            raise OSError(errno.EROFS, "Read-only file system", str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", refuse)
    assert main(["dance", str(song), "--library", str(graph), "--beats", str(beats),
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"dancegraph: error: {out}: Read-only file system\n"
    assert not out.exists()


@pytest.mark.parametrize("command", [["graph", "build"], ["batch"]])
def test_the_default_library_help_names_the_embedded_fallback(command, capsys):
    """Without DANCEGRAPH_LIBRARY or a fetched library, graph build and batch use the
    embedded subset; their help said only "DANCEGRAPH_LIBRARY, else the fetched copy"."""
    with pytest.raises(SystemExit):
        main([*command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "DANCEGRAPH_LIBRARY, the" in text and "else the embedded one" in text
